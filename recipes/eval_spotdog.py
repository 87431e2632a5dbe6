"""SpotDog's baseline table: the best constant action of a grid against learned TD3 bundles, per terrain (eq 26).

Usage::

    # the full protocol (64 envs x 20 s per terrain and grid point, observation noise on, first second excluded;
    # the default grid: 375 constant actions, step lengths 0.10-0.18 m, 24,000 worlds per terrain)
    python recipes/eval_spotdog.py --device cuda --policies docs/results/models/spotdog_td3_gpu \\
        --out docs/results/spotdog_baseline_gpu.md
    # a reduced CPU run: fewer grid points, worlds and seconds (the table header states them)
    python recipes/eval_spotdog.py --num-envs 4 --grid-envs 1 --seconds 10 --step-length 0 0.5 1 \\
        --step-length-center 0.04 --step-length-half-range 0.06 \\
        --x-shift -1 0 1 --z-shift -1 0 1 --turn -0.1 0 0.1 --out docs/results/spotdog_baseline_cpu.md

For every terrain (``--terrains``: a slope in degrees, ``0`` = flat, or ``hill<deg>``, the hill
course ``Terrain.hill``), every constant action of the grid (``--step-length``, ``--x-shift``,
``--z-shift`` for all four legs, ``--turn`` added to the left legs' step length and taken from the
right legs') walks in ``--grid-envs`` worlds of one batched env; the zero action (the trajectory
generator's nominal gait) is always among them. Each ``--policies`` bundle walks in ``--num-envs``
worlds, and so does each heading-hold baseline (``--heading-gain``: the step length
``--heading-step-length`` steered by the observed yaw, the feedback a learned policy should at least
match). Metrics (:mod:`wlocomotion.eval.spotdog`): eq 26 reward per step, forward speed, mean |roll|
and |pitch − slope| (true state), yaw drift in 10 s, falls. The best constant action is the one with
the highest reward per step. Prints the table; ``--out`` writes it (markdown), every grid point's
results beside it (``.json``) and a plot of reward and yaw drift against the step length (``.png``).
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

os.environ.setdefault("WARP_CACHE_PATH", str(Path(__file__).resolve().parent.parent / ".warp_cache"))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


@dataclass
class EvalSpotDogConfig:
    """Options of the SpotDog baseline evaluation (times in s, angles in degrees)."""

    terrains: tuple[str, ...] = ("0", "5", "9", "hill9")
    """Terrains: a slope [deg] (0 = flat ground) or ``hill<deg>`` (flat, ascent, top, descent)."""
    policies: tuple[Path, ...] = ()
    """TD3 bundles (folders with policy.pt and deploy.json), each evaluated on every terrain."""
    num_envs: int = 64
    """Worlds per policy (and per grid point unless ``grid_envs`` is set)."""
    grid_envs: int | None = None
    """Worlds per grid point (default: ``num_envs``)."""
    seconds: float = 20.0
    """Rollout length [s]."""
    settle_s: float = 1.0
    """Start-up excluded from the metrics [s] (falls are counted from the start)."""
    obs_noise_deg: float = 1.0
    """Half-width of the uniform observation noise [deg] (SpotDogSlopeEnvConfig.obs_noise_deg)."""
    reset_joint_noise: float | None = None
    """Crank-angle randomisation at reset [rad] (default: the env's, 0.05); 0 makes constant actions deterministic."""
    step_length: tuple[float, ...] = (0.0, 0.25, 0.5, 0.75, 1.0)
    """Grid values of a_l, all legs (step length l = l_c + l_h · a_l: 0.10–0.18 m by default)."""
    step_length_center: float = 0.10
    """l_c [m] of the grid's trajectory generator (TrajectoryConfig.step_length_center). Default: the ``cuda``
    TD3 preset's ``LONG_STEPS``, whose range holds the constant steps that score best (0.04 is the generator's
    default, l ∈ [−0.02, 0.10] m). Each policy walks through the generator saved in its bundle."""
    step_length_half_range: float = 0.08
    """l_h [m] of the grid's trajectory generator (TrajectoryConfig.step_length_half_range; its default 0.06)."""
    x_shift: tuple[float, ...] = (-1.0, -0.5, 0.0, 0.5, 1.0)
    """Grid values of a_x, all legs (ellipse centre shift of ±0.03 m along the leg's x)."""
    z_shift: tuple[float, ...] = (-1.0, 0.0, 1.0)
    """Grid values of a_z, all legs (ellipse centre shift of ±0.03 m, vertical)."""
    turn: tuple[float, ...] = (-0.1, -0.05, 0.0, 0.05, 0.1)
    """Grid values of Δ: left legs a_l + Δ, right legs a_l − Δ."""
    heading_gain: tuple[float, ...] = (3.0, 8.0)
    """Gains [1/rad] of the heading-hold baselines (``HeadingHold``: a_l at ``--heading-step-length``, Δ =
    gain · yaw), each a row of the table through the grid's generator; none to leave them out."""
    heading_step_length: float = 1.0
    """a_l of the heading-hold baselines before the yaw correction."""
    max_worlds: int = 8192
    """Largest batched env of the grid search (whole grid points per env)."""
    device: str = "cpu"
    """``cpu``, ``cuda`` or ``cuda:N``."""
    seed: int = 0
    """Env seed."""
    out: Path | None = None
    """Markdown file of the table (the results of every grid point go to the same name with .json)."""

    def check(self) -> None:
        """Refuse combinations and values the evaluation cannot run with (UsageError names the flag)."""
        from wlocomotion.eval.spotdog import terrain_options
        from wlocomotion.modules.heading import HeadingHold
        from wlocomotion.training.run_dir import UsageError, check_output_dir

        if not self.seconds > self.settle_s >= 0:
            raise UsageError(f"--seconds {self.seconds}: must exceed --settle-s {self.settle_s} (>= 0)")
        if (self.grid_envs or self.num_envs) > self.max_worlds:
            raise UsageError(
                f"--max-worlds {self.max_worlds}: must hold one grid point ({self.grid_envs or self.num_envs} worlds)"
            )
        for name in ("step_length", "x_shift", "z_shift", "turn"):
            values = getattr(self, name)
            if not values or not all(-1.0 <= v <= 1.0 for v in values):
                raise UsageError(f"--{name.replace('_', '-')} {' '.join(map(str, values))}: need values in [-1, 1]")
        for gain in self.heading_gain:
            try:
                HeadingHold(self.heading_step_length, gain)
            except ValueError as e:
                raise UsageError(
                    f"--heading-step-length {self.heading_step_length} --heading-gain {gain}: {e}"
                ) from None
        for terrain in self.terrains:
            try:
                terrain_options(terrain)
            except ValueError as e:
                raise UsageError(f"--terrains {terrain}: {e}") from None
        for path in self.policies:
            meta = path / "deploy.json"
            if not meta.is_file():
                raise UsageError(f"--policies {path}: no deploy.json there")
            kind = json.loads(meta.read_text()).get("output", {}).get("kind")
            if kind != "joint_targets":
                raise UsageError(f"--policies {path}: not a SpotDog TD3 bundle (output kind {kind!r})")
        if self.out is not None:
            check_output_dir(self.out.parent, "--out")


def main(argv: list[str] | None = None) -> dict:
    from wlocomotion.tasks.cli import parse_options, quiet_warp

    cfg = parse_options(
        EvalSpotDogConfig,
        argv,
        prog=Path(__file__).name,
        description=__doc__.splitlines()[0],
        positive=("num_envs", "grid_envs", "max_worlds"),
        non_negative=("obs_noise_deg", "reset_joint_noise", "step_length_half_range"),
    )
    import torch

    quiet_warp()
    from wlocomotion.eval.spotdog import constant_action_grid, evaluate_constant_actions, evaluate_policies
    from wlocomotion.export import load_deployment
    from wlocomotion.gait.trajectory import TrajectoryConfig
    from wlocomotion.modules.heading import HeadingHold

    actions, points = constant_action_grid(cfg.step_length, cfg.x_shift, cfg.z_shift, cfg.turn)
    zero = next((g for g, p in enumerate(points) if not any(p.values())), None)
    if zero is None:  # the nominal gait is always evaluated
        actions = torch.cat([actions, torch.zeros(1, 12)])
        points.append(dict.fromkeys(points[0], 0.0))
        zero = len(points) - 1
    grid_trajectory = TrajectoryConfig(
        step_length_center=cfg.step_length_center, step_length_half_range=cfg.step_length_half_range
    )
    actors, trained_with = {}, {}  # trained_with: the policies by their bundle's generator (one env per generator)
    for path in cfg.policies:
        policy, meta = load_deployment(path)
        actors[path.name] = policy.actor.to(cfg.device)
        saved = tuple(sorted(meta.get("trajectory", {}).items()))
        trained_with.setdefault(saved, []).append(path.name)
    holds = {
        f"heading hold (a_l {cfg.heading_step_length:g}, gain {k:g}/rad)": HeadingHold(cfg.heading_step_length, k).to(
            cfg.device
        )
        for k in cfg.heading_gain
    }
    common = dict(
        seconds=cfg.seconds,
        settle_s=cfg.settle_s,
        device=cfg.device,
        seed=cfg.seed,
        obs_noise_deg=cfg.obs_noise_deg,
        reset_joint_noise=cfg.reset_joint_noise,
        progress=True,
    )
    grid_envs = cfg.grid_envs or cfg.num_envs
    results = {"config": asdict(cfg), "terrains": {}}
    for terrain in cfg.terrains:
        print(
            f"{terrain}: {len(points)} constant actions x {grid_envs} worlds, {len(actors)} policies x {cfg.num_envs}"
        )
        grid = evaluate_constant_actions(
            actions,
            terrain=terrain,
            envs_per_action=grid_envs,
            max_worlds=cfg.max_worlds,
            trajectory=grid_trajectory,
            **common,
        )
        best = max(range(len(grid)), key=lambda g: grid[g]["reward_per_step"])
        held = evaluate_policies(
            list(holds.values()), terrain=terrain, envs_per_policy=cfg.num_envs, trajectory=grid_trajectory, **common
        )
        learned = {}
        for saved, names in trained_with.items():
            summaries = evaluate_policies(
                [actors[n] for n in names],
                terrain=terrain,
                envs_per_policy=cfg.num_envs,
                trajectory=TrajectoryConfig(**dict(saved)),
                **common,
            )
            learned.update(zip(names, summaries))
        results["terrains"][terrain] = {
            "best": {"action": points[best], **grid[best]},
            "zero": {"action": points[zero], **grid[zero]},
            "heading_hold": dict(zip(holds, held)),
            "policies": {name: learned[name] for name in actors},
            "grid": [{"action": p, **r} for p, r in zip(points, grid)],
        }
    command = "python recipes/eval_spotdog.py " + " ".join(sys.argv[1:] if argv is None else argv)
    table = f"`{command.strip()}`\n\n" + _table(cfg, results, len(points), grid_envs)
    print(table)
    if cfg.out is not None:
        cfg.out.parent.mkdir(parents=True, exist_ok=True)
        cfg.out.write_text(table)
        cfg.out.with_suffix(".json").write_text(json.dumps(results, indent=2, default=str))
        _plot(cfg, results, cfg.out.with_suffix(".png"))
        print(f"wrote {cfg.out}, {cfg.out.with_suffix('.json')} and {cfg.out.with_suffix('.png')}")
    return results


def _plot(cfg: EvalSpotDogConfig, results: dict, path: Path) -> None:
    """Reward per step and yaw drift against the step length [m] of the grid points with a_x = a_z = 0, one
    line per turn, per terrain; each policy as a dashed line at its own value."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from wlocomotion.utils.figures import save_figure

    terrains = list(results["terrains"])
    fig, axes = plt.subplots(2, len(terrains), figsize=(4.2 * len(terrains), 6.4), squeeze=False, sharex=True)
    for col, terrain in enumerate(terrains):
        r = results["terrains"][terrain]
        flat = [g for g in r["grid"] if g["action"]["x_shift"] == 0 and g["action"]["z_shift"] == 0]
        for row, key, label in (
            (0, "reward_per_step", "reward / step (eq 26)"),
            (1, "yaw_drift_deg", "yaw drift in 10 s [°]"),
        ):
            ax = axes[row, col]
            for turn in sorted({g["action"]["turn"] for g in flat}):
                points = sorted(
                    (g for g in flat if g["action"]["turn"] == turn), key=lambda g: g["action"]["step_length"]
                )
                length = [
                    cfg.step_length_center + cfg.step_length_half_range * g["action"]["step_length"] for g in points
                ]
                ax.plot(length, [g[key] for g in points], "o-", label=f"constant, turn {turn:+g}")
            for c, (name, p) in enumerate({**r["heading_hold"], **r["policies"]}.items()):
                ax.axhline(p[key], color=f"C{c + 5}", ls="--" if name in r["policies"] else ":", label=name)
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
        axes[0, col].set_title(_label(terrain))
        axes[1, col].set_xlabel("step length l [m]")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path, dpi=90)


def _label(terrain: str) -> str:
    return f"hill {terrain[4:]}°" if terrain.startswith("hill") else f"{float(terrain):g}°"


def _action(p: dict) -> str:
    return f"({p['step_length']:g}, {p['x_shift']:g}, {p['z_shift']:g}, {p['turn']:g})"


def _row(terrain: str, name: str, action: str, r: dict, best: dict | None) -> str:
    falls = f"{r['falls']}, {r['completed']} completed" if "completed" in r else f"{r['falls']}"
    versus = (
        f"{r['reward_per_step'] - best['reward_per_step']:+.3f} | {r['forward_speed'] / best['forward_speed']:.2f}"
        if best is not None and best["forward_speed"] > 0
        else "– | –"
    )
    return (
        f"| {_label(terrain)} | {name} | {action} | {r['reward_per_step']:.3f} | {r['forward_speed']:.3f} | "
        f"{r['roll_error_deg']:.2f} | {r['pitch_error_deg']:.2f} | {r['yaw_drift_deg']:.1f} | {falls} | {versus} |"
    )


def _table(cfg: EvalSpotDogConfig, results: dict, grid_points: int, grid_envs: int) -> str:
    from wlocomotion.eval.spotdog import COURSE_FINISH_M

    lines = [
        f"{cfg.num_envs} envs per policy and {grid_envs} per grid point × {cfg.seconds:g} s per terrain, first "
        f"{cfg.settle_s:g} s excluded, observation noise ±{cfg.obs_noise_deg:g}°, {grid_points} constant actions "
        f"(a_l {list(cfg.step_length)}, a_x {list(cfg.x_shift)}, a_z {list(cfg.z_shift)}, turn {list(cfg.turn)}; "
        f"step length l = {cfg.step_length_center:g} + {cfg.step_length_half_range:g} a_l m), device {cfg.device}. "
        "Each policy walks through the trajectory generator of its bundle. On a hill course a world's metrics stop "
        f"where it passes the end of the descent + {COURSE_FINISH_M:g} m (completed; the heightfield ends past it).",
        "",
        "| terrain | controller | action (a_l, a_x, a_z, turn) | reward / step | speed [m/s] | mean \\|roll\\| [°] "
        "| mean \\|pitch − slope\\| [°] | yaw drift in 10 s [°] | falls | reward − best | speed / best |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for terrain, r in results["terrains"].items():
        best = r["best"]
        lines.append(_row(terrain, "best constant action", _action(best["action"]), best, None))
        lines.append(_row(terrain, "zero action (nominal gait)", _action(r["zero"]["action"]), r["zero"], best))
        lines += [_row(terrain, name, "feedback", h, best) for name, h in r["heading_hold"].items()]
        lines += [_row(terrain, f"`{name}`", "policy", p, best) for name, p in r["policies"].items()]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
