"""Roll out TrotEnv (the first tutorial's rollout) and save what happened as plots and a CSV.

Usage::

    python recipes/rollout.py                       # 8 CPU envs, 3 s, zero action
    python recipes/rollout.py --device cuda --num-envs 4096 --terrain slope --friction 0.05

Writes ``<run-dir>/rollout.png`` (base height, forward velocity and foot contact forces of env 0,
plus the mean over envs) and ``<run-dir>/rollout.csv``.
"""

from __future__ import annotations

import csv
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

os.environ.setdefault("WARP_CACHE_PATH", str(Path(__file__).resolve().parent.parent / ".warp_cache"))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


@dataclass
class Options:
    """Roll out TrotEnv and plot base height, velocity and foot forces."""

    num_envs: int = 8
    """Parallel envs."""
    seconds: float = 3.0
    """Simulated time [s]."""
    device: str = "cpu"
    """Torch device: ``cpu``, ``cuda`` or ``cuda:N``."""
    seed: int = 0
    """Env and action-noise seed."""
    terrain: Literal["flat", "slope", "rough"] = "flat"
    """Ground: flat, a 9° slope or a rough heightfield."""
    friction: float = 1.0
    """Foot/ground friction coefficient."""
    action_noise: float = 0.0
    """Std of random actions (0: stand still)."""
    run_dir: Path = Path("runs/rollout")
    """Output folder."""


def main(argv=None) -> Path:
    from wlocomotion.tasks.cli import parse_options, quiet_warp

    args = parse_options(
        Options,
        argv,
        prog=Path(__file__).name,
        description=__doc__.splitlines()[0],
        positive=("seconds",),
        non_negative=("friction", "action_noise"),
        outputs=("run_dir",),
    )
    import torch
    from tqdm import tqdm

    quiet_warp()
    from wlocomotion.envs import TrotEnv

    env = TrotEnv(args.num_envs, device=args.device, seed=args.seed, terrain=args.terrain, friction=args.friction)
    steps = round(args.seconds / env.world.control_dt)
    g = torch.Generator(device=env.device).manual_seed(args.seed)
    td = env.reset()
    rows, heights, vx, fz = [], [], [], []
    t0 = time.perf_counter()
    for i in tqdm(range(steps), desc="rollout", unit="step"):
        action = args.action_noise * torch.randn(args.num_envs, 12, generator=g, device=env.device)
        stepped, td = env.step_and_maybe_reset(td.set("action", action))  # td: root of the next step
        priv = stepped["next", "privileged"].cpu()  # layout: see wlocomotion.envs.trot
        heights.append(priv[:, 16])
        vx.append(priv[:, 13])  # base-frame forward velocity
        fz.append(priv[:, 1:13].view(-1, 4, 3)[..., 2])
        t = (i + 1) * env.world.control_dt
        rows.append((t, float(heights[-1].mean()), float(vx[-1].mean()), float(fz[-1].sum(-1).mean())))
    rate = steps * args.num_envs / (time.perf_counter() - t0)
    args.run_dir.mkdir(parents=True, exist_ok=True)
    with open(args.run_dir / "rollout.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time_s", "mean_base_height_m", "mean_vx_mps", "mean_total_normal_force_N"])
        w.writerows(rows)
    _plot(args.run_dir / "rollout.png", env, torch.stack(heights), torch.stack(vx), torch.stack(fz))
    print(
        f"{steps} steps x {args.num_envs} envs at {rate:,.0f} env-steps/s; "
        f"mean base height {rows[-1][1]:.3f} m (nominal {env.robot.nominal_base_height:.3f} m)"
    )
    print(f"wrote {args.run_dir / 'rollout.png'} and {args.run_dir / 'rollout.csv'}")
    return args.run_dir


def _plot(path: Path, env, heights, vx, fz) -> None:
    import matplotlib
    import torch

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from wlocomotion.utils.figures import save_figure

    t = torch.arange(heights.shape[0]) * env.world.control_dt
    fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    ax[0].plot(t, heights[:, 0], label="env 0")
    ax[0].plot(t, heights.mean(1), "--", label="mean over envs")
    ax[0].axhline(env.robot.nominal_base_height, color="k", lw=0.8, label="nominal")
    ax[0].set_ylabel("base height [m]")
    ax[0].legend()
    ax[1].plot(t, vx[:, 0], label="env 0")
    ax[1].plot(t, vx.mean(1), "--", label="mean")
    ax[1].set_ylabel("base forward velocity [m/s]")
    for k, leg in enumerate(("LF", "RF", "LH", "RH")):
        ax[2].plot(t, fz[:, 0, k], label=leg)
    ax[2].axhline(env.robot.total_mass * 9.81 / 4, color="k", lw=0.8, label="weight / 4")
    ax[2].set_ylabel("foot normal force [N]")
    ax[2].set_xlabel("time [s]")
    ax[2].legend(ncol=5)
    fig.suptitle(f"TrotEnv rollout: {env.num_envs} envs on {env.world.terrain.kind} ground")
    fig.tight_layout()
    save_figure(fig, path, dpi=100)


if __name__ == "__main__":
    main()
