"""Sim-to-sim check: the same exported policy in Newton (MuJoCo-Warp) and in native MuJoCo, side by side.

Usage::

    python recipes/sim2sim.py --deploy docs/results/models/trot_blind_cpu --vx 0.5 --seconds 10

Newton: ``make_tracking_env`` + ``evaluate_tracking`` (``--num-envs`` standing robots, the
acceptance metric of :mod:`wlocomotion.eval.evaluate`). Native MuJoCo:
:func:`wlocomotion.eval.sim2sim.rollout_native` (the bundle checked against the MJCF and the native model,
the runtime's ``ObservationBuilder``, PD and timestep from ``deploy.json``, the solver options read
from the Newton world), once with MuJoCo's joint velocities and once with the runtime's joint-velocity
estimator. Prints a markdown table of the metrics and writes ``sim2sim.json`` and ``sim2sim.png``
(forward speed, roll and pitch over time in both simulators) into ``--out``.

``--kp-scale``, ``--kd-scale``, ``--timestep``, ``--permute`` break the native model on purpose;
with ``--no-check`` the rollout runs anyway and the table shows what the fault does.
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

os.environ.setdefault("WARP_CACHE_PATH", str(Path(__file__).resolve().parent.parent / ".warp_cache"))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from wlocomotion.training.run_dir import UsageError

_ROWS = [
    ("speed_error", "speed error: mean abs(v_x − v_cmd) [m/s]", 3),
    ("mean_speed", "mean speed [m/s]", 3),
    ("mean_speed_error", "abs(mean speed − v_cmd) [m/s]", 3),
    ("falls", "falls", 0),
    ("yaw_rate", "yaw rate: mean abs(ω_z) [rad/s]", 3),
    ("roll_mean_deg", "roll mean [deg]", 2),
    ("roll_std_deg", "roll std [deg]", 2),
    ("roll_abs_max_deg", "max abs(roll) [deg]", 2),
    ("pitch_mean_deg", "pitch mean [deg]", 2),
    ("pitch_std_deg", "pitch std [deg]", 2),
    ("pitch_abs_max_deg", "max abs(pitch) [deg]", 2),
    ("base_height_mean", "base height mean [m]", 3),
    ("base_height_std", "base height std [m]", 4),
]


def run_newton(meta: dict, *, vx: float, seconds: float, settle_s: float, num_envs: int, friction: float, policy):
    """``evaluate_tracking`` in Newton, recording the state each time the policy is called.

    Returns:
        ``(metrics, trace, world)``: the tracking metrics plus attitude statistics over all envs
        after ``settle_s``; ``(T + 1, num_envs)`` arrays ``t``, ``forward_speed``, ``roll``/``pitch``/``yaw``
        [deg], ``base_height`` from the reset state on; the env's :class:`BatchedWorld`.
    """
    import numpy as np
    import torch

    from wlocomotion.eval.evaluate import evaluate_tracking, make_tracking_env
    from wlocomotion.eval.sim2sim import attitude_metrics
    from wlocomotion.sim.kinematics import quat_rotate_inv, quat_to_euler_xyz

    env = make_tracking_env(num_envs, vx, friction=friction, robot=meta["robot"])
    if list(env.robot.joint_names) != meta["joint_names"]:
        raise SystemExit(f"joint order of the bundle does not match robot {meta['robot']}")
    w, rec = env.world, {"forward_speed": [], "rpy": [], "base_height": []}

    def sample():  # the state after the previous step (the policy sees its observation)
        rec["forward_speed"].append(quat_rotate_inv(w.base_quat, w.base_lin_vel)[:, 0].clone())
        rec["rpy"].append(torch.rad2deg(quat_to_euler_xyz(w.base_quat)))
        rec["base_height"].append(w.base_pos[:, 2].clone())

    first = []

    def recording_policy(obs):
        if not first:
            first.append(obs[0].clone().numpy())
        sample()
        return policy(obs)

    keys = [o["key"] for o in meta["observation"]]
    metrics = evaluate_tracking(env, recording_policy, keys, vx=vx, seconds=seconds, settle_s=settle_s)
    sample()  # state after the last step
    rpy = torch.stack(rec["rpy"]).numpy()
    trace = {
        "t": np.arange(len(rpy)) * w.control_dt,
        "forward_speed": torch.stack(rec["forward_speed"]).numpy(),
        "roll": rpy[..., 0],
        "pitch": rpy[..., 1],
        "yaw": rpy[..., 2],
        "base_height": torch.stack(rec["base_height"]).numpy(),
    }
    after = slice(round(settle_s / w.control_dt) + 1, None)
    metrics.update(attitude_metrics(trace["roll"][after], trace["pitch"][after], trace["base_height"][after]))
    metrics["env_spread_speed"] = float(trace["forward_speed"].std(axis=1).max())
    trace["first_observation"] = first[0]
    return metrics, trace, w


def first_observation_diff(meta: dict, newton_obs, native_obs) -> dict[str, float]:
    """Max abs difference per observation field between the two simulators' policy inputs at reset."""
    import numpy as np

    out = {}
    for group in meta["observation"]:
        for f in group.get("fields", []):
            s = slice(group["start"] + f["start"], group["start"] + f["start"] + f["size"])
            out[f["name"]] = float(np.abs(np.asarray(newton_obs)[s] - np.asarray(native_obs)[s]).max())
    return out


def trace_rms_diff(newton_trace: dict, native_trace: dict, *, settle_s: float) -> dict[str, float]:
    """RMS over time (after ``settle_s``) of native − Newton env 0, for forward speed [m/s], roll and pitch [deg]."""
    import numpy as np

    n = min(len(newton_trace["t"]), len(native_trace["t"]))
    keep = newton_trace["t"][:n] >= settle_s
    out = {}
    for key in ("forward_speed", "roll", "pitch"):
        a = newton_trace[key][:n, 0] if newton_trace[key].ndim == 2 else newton_trace[key][:n]
        out[key] = float(np.sqrt(np.mean((native_trace[key][:n][keep] - a[keep]) ** 2)))
    return out


def markdown_table(columns: dict[str, dict]) -> str:
    """A markdown table: one row per metric of :data:`_ROWS`, one column per run, plus native − Newton."""
    names = list(columns)
    head = "| metric | " + " | ".join(names) + " | native − Newton |"
    lines = [head, "|---" + "|---:" * (len(names) + 1) + "|"]
    for key, label, digits in _ROWS:
        vals = [columns[n].get(key) for n in names]
        cells = [("—" if v is None else (f"{int(v)}" if digits == 0 else f"{v:.{digits}f}")) for v in vals]
        delta = vals[1] - vals[0] if None not in vals[:2] else None
        cells.append("—" if delta is None else (f"{int(delta):+d}" if digits == 0 else f"{delta:+.{digits}f}"))
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot(path: Path, newton_trace: dict, native_trace: dict, vx: float) -> None:
    """Forward speed and roll/pitch over time, Newton (env 0) and native MuJoCo."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from wlocomotion.utils.figures import save_figure

    fig, ax = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for trace, name, style in ((newton_trace, "Newton (MuJoCo-Warp)", "-"), (native_trace, "native MuJoCo", "--")):
        t = trace["t"]
        pick = (lambda x: x[:, 0]) if trace["forward_speed"].ndim == 2 else (lambda x: x)
        ax[0].plot(t, pick(trace["forward_speed"]), style, lw=1.0, label=name)
        ax[1].plot(t, pick(trace["roll"]), style, lw=1.0, label=name)
        ax[2].plot(t, pick(trace["pitch"]), style, lw=1.0, label=name)
    ax[0].axhline(vx, color="k", lw=0.8, label="command")
    ax[0].set_ylabel("forward speed [m/s]")
    ax[1].set_ylabel("roll [deg]")
    ax[2].set_ylabel("pitch [deg]")
    ax[2].set_xlabel("time [s]")
    ax[0].legend(ncol=3, fontsize=8)
    ax[0].set_title(f"sim-to-sim, v_cmd = {vx:g} m/s")
    fig.tight_layout()
    save_figure(fig, path, dpi=100)


def _jsonable(trace: dict, env: int | None = None) -> dict:
    out = {}
    for k, v in trace.items():
        v = v[:, env] if (env is not None and v.ndim == 2) else v
        out[k] = [round(float(x), 5) for x in v]
    return out


def run_ablation(args, options, newton: dict, robot_name: str) -> dict:
    """Native rollouts with other solver settings and with broken models (checks off); prints a table."""
    from dataclasses import replace

    from wlocomotion.eval.sim2sim import Perturbation, rollout_native
    from wlocomotion.robots import load_robot

    n = load_robot(robot_name).num_joints
    swap = list(range(n))
    swap[0:3], swap[3:6] = swap[3:6], swap[0:3]  # LF and RF legs swapped
    variants = {
        "native, Newton's solver options (as above)": (options, Perturbation()),
        "native, MuJoCo default solver options (100 it., 50 ls, tol 1e-8)": (
            replace(options, iterations=100, ls_iterations=50, tolerance=1e-8),
            Perturbation(),
        ),
        "native, elliptic friction cone": (replace(options, cone="elliptic"), Perturbation()),
        "native, Euler integrator": (replace(options, integrator="euler"), Perturbation()),
        "broken: Kp × 1.5": (options, Perturbation(kp_scale=1.5)),
        "broken: Kd × 2": (options, Perturbation(kd_scale=2.0)),
        "broken: timestep 2.5 ms (4 substeps)": (options, Perturbation(timestep=0.0025)),
        "broken: timestep 10 ms (1 substep)": (options, Perturbation(timestep=0.01)),
        "broken: LF and RF legs swapped": (options, Perturbation(joint_permutation=tuple(swap))),
    }
    rows = {"Newton (reference)": newton}
    for name, (opts, pert) in variants.items():
        rows[name] = rollout_native(
            args.deploy,
            vx=args.vx,
            seconds=args.seconds,
            settle_s=args.settle,
            friction=args.friction,
            options=opts,
            perturbation=pert,
            check=False,
        ).metrics
    keys = ("speed_error", "mean_speed", "falls", "yaw_rate", "roll_std_deg", "pitch_std_deg")
    lines = ["| run | " + " | ".join(keys) + " |", "|---" + "|---:" * len(keys) + "|"]
    for name, m in rows.items():
        lines.append(f"| {name} | " + " | ".join(f"{m[k]:.0f}" if k == "falls" else f"{m[k]:.3f}" for k in keys) + " |")
    table = "\n".join(lines)
    print(table)
    return {"rows": rows, "table_markdown": table}


@dataclass
class Options:
    """The same exported policy in Newton (MuJoCo-Warp) and in native MuJoCo, side by side."""

    deploy: Path
    """Folder with ``policy.pt`` and ``deploy.json``."""
    vx: float = 0.5
    """Forward speed command [m/s]."""
    seconds: float = 10.0
    """Simulated time per rollout [s]."""
    settle: float = 1.0
    """Start-up excluded from the metrics [s]."""
    friction: float = 1.0
    """Foot/ground friction coefficient."""
    num_envs: int = 2
    """Newton envs (identical starts; keep small on the CPU)."""
    out: Path = Path("runs/sim2sim")
    """Output folder."""
    no_estimator: bool = False
    """Skip the rollout with the runtime's joint-velocity estimator."""
    kp_scale: float = 1.0
    """Perturbation: native Kp × this."""
    kd_scale: float = 1.0
    """Perturbation: native Kd × this."""
    timestep: float | None = None
    """Perturbation: native timestep [s]."""
    permute: str | None = None
    """Perturbation: joint wiring, e.g. ``3,4,5,0,1,2,6,7,8,9,10,11``."""
    no_check: bool = False
    """Roll out a mismatched bundle/model anyway."""
    ablation: bool = False
    """Also run native variants (MuJoCo's default solver options, elliptic cone, Euler) and deliberately broken
    models (unchecked) and print a second table."""

    def check(self) -> None:
        if not (self.deploy / "deploy.json").is_file():
            raise UsageError(f"--deploy {self.deploy}: no deploy.json (an exported bundle folder)")
        if not self.seconds > self.settle:
            raise UsageError(f"--seconds {self.seconds:g}: must exceed --settle {self.settle:g}")


def main(argv=None) -> dict:
    from wlocomotion.tasks.cli import parse_options, quiet_warp

    args = parse_options(
        Options,
        argv,
        prog=Path(__file__).name,
        description=__doc__.splitlines()[0],
        non_negative=("settle", "friction"),
        outputs=("out",),
    )
    import mujoco
    import torch

    quiet_warp()
    from wlocomotion.eval.sim2sim import Perturbation, SolverOptions, rollout_native
    from wlocomotion.export import load_deployment

    perm = tuple(int(i) for i in args.permute.split(",")) if args.permute else None
    perturbation = Perturbation(
        kp_scale=args.kp_scale, kd_scale=args.kd_scale, timestep=args.timestep, joint_permutation=perm
    )
    policy, meta = load_deployment(args.deploy)
    with torch.no_grad():
        newton, newton_trace, world = run_newton(
            meta,
            vx=args.vx,
            seconds=args.seconds,
            settle_s=args.settle,
            num_envs=args.num_envs,
            friction=args.friction,
            policy=policy,
        )
    options = SolverOptions.from_newton(world)
    mjcf_dt = float(mujoco.MjModel.from_xml_path(str(world.robot.mjcf_path)).opt.timestep)
    if abs(world.sim_dt - mjcf_dt) > 1e-9:
        print(
            f"warning: the Newton env steps sim_dt={world.sim_dt:g} s but the MJCF says timestep={mjcf_dt:g} s; "
            f"the native model uses the MJCF's"
        )
    common = dict(
        vx=args.vx,
        seconds=args.seconds,
        settle_s=args.settle,
        friction=args.friction,
        options=options,
        perturbation=perturbation,
        check=not args.no_check,
    )
    native = rollout_native(args.deploy, **common)
    columns = {f"Newton (MuJoCo-Warp, {args.num_envs} envs)": newton, "native MuJoCo": native.metrics}
    estimated = None
    if not args.no_estimator:
        estimated = rollout_native(args.deploy, joint_velocity="estimated", **common)
        columns["native MuJoCo + runtime joint-velocity estimator"] = estimated.metrics
    table = markdown_table(columns)
    print(table)
    obs_diff = first_observation_diff(meta, newton_trace.pop("first_observation"), native.first_observation)
    print(
        "first observation, max abs(native − Newton) per field: "
        + ", ".join(f"{k} {v:.1e}" for k, v in obs_diff.items())
    )
    rms = trace_rms_diff(newton_trace, native.trace, settle_s=args.settle)
    print(
        "time series after the start-up, RMS(native − Newton env 0): "
        f"forward speed {rms['forward_speed']:.3f} m/s, roll {rms['roll']:.2f} deg, pitch {rms['pitch']:.2f} deg"
    )

    ablation = run_ablation(args, options, newton, meta["robot"]) if args.ablation else None
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    result = {
        "deploy": str(args.deploy),
        "vx": args.vx,
        "seconds": args.seconds,
        "settle_s": args.settle,
        "friction": args.friction,
        "num_envs": args.num_envs,
        "newton": {"metrics": newton, "sim_dt": world.sim_dt, "substeps": world.substeps},
        "native": {"metrics": native.metrics, "timestep": native.timestep, "substeps": native.substeps},
        "native_estimated_joint_vel": None if estimated is None else {"metrics": estimated.metrics},
        "first_observation_max_abs_diff": obs_diff,
        "trace_rms_diff": rms,
        "solver_options": asdict(options),
        "perturbation": asdict(perturbation),
        "checked": not args.no_check,
        "table_markdown": table,
        "ablation": ablation,
        "trace": {"newton_env0": _jsonable(newton_trace, env=0), "native": _jsonable(native.trace)},
    }
    (out / "sim2sim.json").write_text(json.dumps(result, indent=1))
    plot(out / "sim2sim.png", newton_trace, native.trace, args.vx)
    print(f"wrote {out / 'sim2sim.json'} and {out / 'sim2sim.png'}")
    return result


if __name__ == "__main__":
    main()
