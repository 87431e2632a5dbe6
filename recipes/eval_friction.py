"""The paper's Table 4: sliding, centroid height and speed over friction × speed × adaptive/fixed centroid.

Usage::

    python recipes/eval_friction.py --student runs/student                     # adaptive and fixed, one student
    python recipes/eval_friction.py --policy docs/results/models/trot_teacher   # a plain bundle: fixed only

For every μ in ``--frictions`` and commanded speed in ``--speeds``, ``--num-envs`` robots start
standing and run the command for ``--seconds`` (metrics of
:func:`wlocomotion.eval.evaluate.evaluate_friction`: centroid height change [m], foot sliding
distance per stance [cm, mean ± std over stances], the contact point's path per stance [cm], the mean
stance time [s], the friction the stance feet use (median / 95th percentile of |friction| / |normal force|),
actual speed [m/s], falls). A student is run
twice: with its centroid adapter (adaptive) and with the adapter off (fixed height, the paper's
baseline). For a student the table also gives the terrain estimator's friction estimate on the
rollout (μ_est mean ± std over robots and steps, and its RMSE against the true μ), so
``--frictions 0.1 0.5 0.9`` measures the estimator on held-out friction under the student's own gait.
Writes ``table4.md``, ``table4.csv`` and ``table4.png`` (bar plots) to ``--out``; with ``--slip-profile`` also
``slip_breakdown.md`` (each cell's path length per stance split into touchdown/lift-off transients, creep and
jitter) and ``slip_profile.png`` (slip speed over the normalised stance time), see :mod:`wlocomotion.eval.foot_slip`.
"""

from __future__ import annotations

import csv
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

os.environ.setdefault("WARP_CACHE_PATH", str(Path(__file__).resolve().parent.parent / ".warp_cache"))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from wlocomotion.training.run_dir import UsageError

SETTLE_S = 2.0  # start-up excluded from every metric [s]
PAPER = {  # Table 4 of the paper, 1.5 m/s rows: (height change m, slide cm, speed m/s)
    ("adaptive", 1.0): None,
    ("fixed", 1.0): (0.0, "0.316 ± 0.0500", 1.5039),
    ("adaptive", 0.2): (-0.038, "0.312 ± 0.0040", 1.5020),
    ("adaptive", 0.05): (-0.061, "0.308 ± 0.0050", 1.4284),
    ("fixed", 0.05): (0.0, "0.343 ± 0.0800", 1.4550),
}


@dataclass
class Options:
    """The paper's Table 4: sliding, centroid height and speed over friction × speed × adaptive/fixed centroid."""

    student: Path | None = None
    """A distill_student run folder (``student.pt`` + ``deploy.json``): adaptive and fixed rows."""
    policy: Path | None = None
    """A plain exported bundle (evaluated with a fixed centroid); give it or ``--student``."""
    frictions: tuple[float, ...] = (0.05, 0.2, 1.0)
    """Friction coefficients."""
    speeds: tuple[float, ...] = (1.5, 2.0)
    """Commanded forward speeds [m/s]."""
    h_com: float | None = None
    """Hold the h_com command at this offset [m] in the fixed-centroid rows (default: the env's 0); checks that
    the execution layer follows h_com at all."""
    adapter_rule: Literal["slide", "friction"] | None = None
    """Override the student's adapter rule (see CentroidAdapter); default: the student's own."""
    adapter_gain: float | None = None
    """Override the student's adapter gain c."""
    adapter_mu_ref: float | None = None
    """Override mu_ref of the friction rule."""
    num_envs: int = 16
    """Parallel robots per row."""
    obs_noise: float = 1.0
    """Observation noise scale (1: the training noise). With 0 the simulation is deterministic and all envs run
    the same episode (copies, not samples)."""
    seconds: float = 10.0
    """Length of each rollout [s]."""
    seed: int = 0
    """Seed of the observation noise (another seed than a reported table's: a screen that picks a student
    then does not pick on that table's noise)."""
    slip_profile: bool = False
    """Also write slip_breakdown.md and slip_profile.png: where in the stance the feet slip."""
    device: str = "cpu"
    """Torch device: ``cpu``, ``cuda`` or ``cuda:N``."""
    out: Path = Path("runs/table4")
    """Output folder."""

    def overrides(self) -> dict:
        """The adapter fields given on the command line, by ``CentroidAdapter`` attribute name."""
        given = {n: getattr(self, f"adapter_{n}") for n in ("rule", "gain", "mu_ref")}
        return {n: v for n, v in given.items() if v is not None}

    def check(self) -> None:
        if (self.student is None) == (self.policy is None):
            raise UsageError("give one of --student (a distill_student run) and --policy (a plain bundle)")
        if self.seconds <= SETTLE_S:
            raise UsageError(
                f"--seconds {self.seconds:g}: must exceed the {SETTLE_S:g} s start-up every metric excludes"
            )
        source = self.student or self.policy
        if not (source / "deploy.json").is_file():
            raise UsageError(f"{'--student' if self.student else '--policy'} {source}: no deploy.json")
        overrides = self.overrides()
        if overrides and not self.student:
            raise UsageError("--adapter-* options need --student (a plain bundle has no adapter)")
        if overrides.get("mu_ref", 1.0) <= 0 or overrides.get("gain", 0.0) < 0:
            raise UsageError(
                f"need --adapter-mu-ref > 0 and --adapter-gain >= 0, got {self.adapter_mu_ref}, {self.adapter_gain}"
            )


def main(argv=None) -> list[dict]:
    from wlocomotion.tasks.cli import parse_options, quiet_warp

    args = parse_options(
        Options,
        argv,
        prog=Path(__file__).name,
        description=__doc__.splitlines()[0],
        positive=("seconds",),
        non_negative=("frictions", "obs_noise"),
        outputs=("out",),
    )
    import torch

    quiet_warp()
    from wlocomotion.eval.evaluate import evaluate_friction, make_tracking_env
    from wlocomotion.eval.foot_slip import StanceSlip
    from wlocomotion.export import load_deployment
    from wlocomotion.modules.student import load_student

    modes = ["adaptive", "fixed"] if args.student else ["fixed"]
    fixed_h = None if args.h_com is None else torch.full((args.num_envs,), args.h_com, device=args.device)
    rows, profiles = [], []
    for mu in args.frictions:
        for vx in args.speeds:
            for mode in modes:
                env = make_tracking_env(
                    args.num_envs, vx, device=args.device, friction=mu, obs_noise=args.obs_noise, seed=args.seed
                )
                if args.student:
                    student = load_student(args.student, args.num_envs, args.device)
                    student.adaptive = mode == "adaptive"
                    for name, value in args.overrides().items():
                        setattr(student.adapter, name, value)
                    student.reset(torch.ones(args.num_envs, dtype=torch.bool, device=args.device))
                    mu_log: list = []

                    def controller(td, s=student, log=mu_log):
                        action = s(td["policy"])
                        log.append(s.estimate[:, 0].clone())  # the estimator's mu_est, held between decisions
                        return action, s.height_command() if s.adaptive else fixed_h
                else:
                    policy, meta = load_deployment(args.policy)
                    policy = policy.to(args.device)
                    keys = [o["key"] for o in meta["observation"]]

                    def controller(td, pol=policy, keys=keys):
                        return pol(torch.cat([td[k] for k in keys], dim=-1)), fixed_h

                slip = StanceSlip(args.num_envs, env.robot.num_feet, env.world.control_dt, device=args.device)
                with torch.no_grad():
                    r = evaluate_friction(
                        env,
                        controller,
                        vx=vx,
                        seconds=args.seconds,
                        settle_s=SETTLE_S,
                        slip=slip,
                        reset=student.reset if args.student else None,
                    )
                profiles.append(slip.profile().cpu())
                if args.student:  # the estimator on this (unseen) rollout, after the same settling time
                    est = torch.stack(mu_log[round(SETTLE_S / env.world.control_dt) :])
                    r.update(
                        mu_est_mean=float(est.mean()),
                        mu_est_std=float(est.std()),
                        mu_rmse=float((est - mu).square().mean().sqrt()),
                    )
                rows.append({"adaptive": mode, "mu": mu, "vx_cmd": vx, **r})
                print(
                    f"mu {mu:<5g} v {vx:<4g} {mode:8s} height {r['height_change']:+.3f} m, slide "
                    f"{r['slide_mean_cm']:.3f} ± {r['slide_std_cm']:.3f} cm, speed {r['mean_speed']:.3f} m/s, falls {r['falls']}"
                    + (f", mu_est {r['mu_est_mean']:.3f} (RMSE {r['mu_rmse']:.3f})" if args.student else "")
                )
    args.out.mkdir(parents=True, exist_ok=True)
    _write(rows, args)
    if args.slip_profile:
        _write_slip(rows, profiles, args.out)
    return rows


def _write(rows: list[dict], args) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from wlocomotion.utils.figures import save_figure

    with open(args.out / "table4.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    src = f"--student {args.student}" if args.student else f"--policy {args.policy}"
    if args.h_com is not None:
        src += f" --h-com {args.h_com:g}"
    for name, value in args.overrides().items():
        src += f" --adapter-{name.replace('_', '-')} {value:g}" if name != "rule" else f" --adapter-rule {value}"
    if args.seed:
        src += f" --seed {args.seed}"
    lines = [
        f"Command: `python recipes/eval_friction.py {src} --num-envs {args.num_envs} --seconds {args.seconds:g} "
        f"--obs-noise {args.obs_noise:g} --frictions {' '.join(f'{m:g}' for m in args.frictions)} "
        f"--speeds {' '.join(f'{v:g}' for v in args.speeds)}`",
        "",
        "| adaptive | μ | v_cmd [m/s] | centroid height change [m] | foot sliding [cm] | path [cm] "
        "| stance [s] | friction used, p50 / p95 "  # short taps slide little per stance; μ above the use is unseen
        "| slip path at the cone "
        "| actual speed [m/s] | falls "
        + ("| μ_est: mean ± std (RMSE) " if args.student else "")
        + "| paper (1.5 m/s): height, sliding, speed |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|" + ("---:|" if args.student else "") + "---|",
    ]
    for r in rows:
        paper = PAPER.get((r["adaptive"], r["mu"])) if r["vx_cmd"] == 1.5 else None
        ref = f"{paper[0]:+.3f}, {paper[1]}, {paper[2]:.4f}" if paper else ""
        est = f"{r['mu_est_mean']:.3f} ± {r['mu_est_std']:.3f} ({r['mu_rmse']:.3f}) | " if args.student else ""
        lines.append(
            f"| {'yes' if r['adaptive'] == 'adaptive' else 'no'} | {r['mu']:g} | {r['vx_cmd']:g} | "
            f"{r['height_change']:+.4f} | {r['slide_mean_cm']:.3f} ± {r['slide_std_cm']:.3f} | {r['slip_path_cm']:.3f} | "
            f"{r['slip_stance_s']:.3f} | {r['friction_use_p50']:.3f} / {r['friction_use_p95']:.3f} | "
            f"{100 * r['slip_at_cone']:.0f} % | {r['mean_speed']:.4f} | {r['falls']} | {est}{ref} |"
        )
    (args.out / "table4.md").write_text("\n".join(lines) + "\n")
    fig, ax = plt.subplots(1, 3, figsize=(12, 3.5))
    labels = [f"μ={r['mu']:g}, {r['vx_cmd']:g} m/s" for r in rows]
    x = list(range(len(rows)))
    colors = ["C0" if r["adaptive"] == "adaptive" else "0.6" for r in rows]  # adaptive blue, fixed grey
    ax[0].bar(x, [r["slide_mean_cm"] for r in rows], yerr=[r["slide_std_cm"] for r in rows], color=colors)
    ax[0].set_ylabel("foot sliding per stance [cm]")
    ax[1].bar(x, [r["height_change"] for r in rows], color=colors)
    ax[1].set_ylabel("centroid height change [m]")
    ax[2].bar(x, [r["mean_speed"] for r in rows], color=colors)
    ax[2].scatter(
        x, [0.95 * r["vx_cmd"] for r in rows], marker="_", s=120, color="k", zorder=3, label="95 % of command"
    )
    ax[2].set_ylabel("actual speed [m/s]")
    ax[2].legend(fontsize=7, loc="upper left")
    if any(r["adaptive"] == "adaptive" for r in rows):
        ax[0].legend(
            handles=[plt.Rectangle((0, 0), 1, 1, color="C0"), plt.Rectangle((0, 0), 1, 1, color="0.6")],
            labels=["adaptive", "fixed"],
            fontsize=7,
        )
    for a in ax:
        a.set_xticks(x, labels, fontsize=7, rotation=60, ha="right")
        a.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    save_figure(fig, args.out / "table4.png", dpi=100)


def _write_slip(rows: list[dict], profiles: list, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import torch

    from wlocomotion.utils.figures import save_figure

    lines = [
        "Per stance [cm]: net displacement and path length of the contact point; the path split into "
        "touchdown/lift-off transients (first and last 2 samples), creep (net displacement in between) and jitter "
        "(the rest of the path in between).",
        "",
        "| adaptive | μ | v_cmd [m/s] | net | path | transients | creep | jitter | stances | stance [s] |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {'yes' if r['adaptive'] == 'adaptive' else 'no'} | {r['mu']:g} | {r['vx_cmd']:g} | {r['slip_net_cm']:.3f} "
            f"| {r['slip_path_cm']:.3f} | {r['slip_edges_cm']:.3f} | {r['slip_creep_cm']:.3f} | "
            f"{r['slip_jitter_cm']:.3f} | {r['stances']} | {r['slip_stance_s']:.3f} |"
        )
    (out / "slip_breakdown.md").write_text("\n".join(lines) + "\n")
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for r, prof in zip(rows, profiles):
        x = (torch.arange(len(prof)) + 0.5) / len(prof)
        style = "-" if r["adaptive"] == "adaptive" else "--"
        ax.plot(x, prof.numpy(), style, label=f"{r['adaptive']}, μ={r['mu']:g}, {r['vx_cmd']:g} m/s")
    ax.set_xlabel("stance time (0 = touchdown, 1 = lift-off)")
    ax.set_ylabel("mean slip speed [m/s]")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, out / "slip_profile.png", dpi=100)


if __name__ == "__main__":
    main()
