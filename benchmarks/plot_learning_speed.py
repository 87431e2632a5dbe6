"""Learning curves of PPO runs against iterations and against wall-clock seconds, on one figure.

Same learning in less time shows as curves that coincide against iterations and separate against
seconds. Each run is a run folder (its ``checkpoint.pt`` holds the metric history) or a JSON file
holding that history (a list of per-iteration dicts with ``iteration``, ``wall_s``, ``reward``,
``lin_vel_error`` and, every few iterations, ``eval/speed_error``). The first evaluation that meets
the tracking target (``--target-error``, no fall) is marked.

Usage::

    python benchmarks/plot_learning_speed.py runs/eager runs/fast --labels eager fast \\
        --out docs/results/img/learning_speed_h100.png
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def load_history(path: Path) -> list[dict]:
    """The per-iteration metrics of a run folder, a ``checkpoint.pt`` or a history JSON file."""
    if path.suffix == ".json":
        return json.loads(path.read_text())
    import torch

    ckpt = path / "checkpoint.pt" if path.is_dir() else path
    return torch.load(ckpt, map_location="cpu", weights_only=False)["history"]


def time_to_target(history: list[dict], target_error: float) -> dict | None:
    """The first iteration whose evaluation tracks within ``target_error`` m/s without a fall."""
    return next(
        (h for h in history if h.get("eval/speed_error", float("inf")) <= target_error and h.get("eval/falls", 1) == 0),
        None,
    )


def plot(histories: dict[str, list[dict]], out: Path, target_error: float = 0.1) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from wlocomotion.utils.figures import save_figure

    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharey="row")
    for (label, hist), color in zip(histories.items(), ("tab:blue", "tab:orange", "tab:green", "tab:red")):
        hit = time_to_target(hist, target_error)
        for col, xkey in enumerate(("iteration", "wall_s")):
            x = [h[xkey] for h in hist]
            axes[0, col].plot(x, [h["reward"] for h in hist], color=color, label=label)
            axes[1, col].plot(
                x,
                [h.get("lin_vel_error", float("nan")) for h in hist],
                color=color,
                alpha=0.5,
                label=f"{label}: training batch",
            )
            ev = [h for h in hist if "eval/speed_error" in h]
            axes[1, col].plot(
                [h[xkey] for h in ev],
                [h["eval/speed_error"] for h in ev],
                "o-",
                color=color,
                label=f"{label}: evaluation at the target speed",
            )
            if hit is not None:
                for row in (0, 1):
                    axes[row, col].axvline(hit[xkey], color=color, ls=":", lw=1)
    axes[0, 0].set_ylabel("mean reward per step")
    axes[1, 0].set_ylabel("tracking error [m/s]")
    axes[1, 0].axhline(target_error, color="gray", ls="--", lw=1)
    axes[1, 1].axhline(target_error, color="gray", ls="--", lw=1)
    axes[1, 0].set_yscale("log")
    axes[1, 0].set_xlabel("PPO iteration")
    axes[1, 1].set_xlabel("training wall-clock [s] (evaluations excluded)")
    axes[0, 0].legend()
    axes[1, 1].legend(fontsize=7)
    fig.suptitle(
        f"same learning per iteration, less time per iteration (dotted: tracking target ≤ {target_error} m/s met)"
    )
    fig.tight_layout()
    return save_figure(fig, out, dpi=110)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", type=Path, nargs="+", help="run folders, checkpoint.pt files or history JSON files")
    p.add_argument("--labels", nargs="+", default=None, help="one label per run (default: the file names)")
    p.add_argument("--target-error", type=float, default=0.1, help="tracking target [m/s]")
    p.add_argument("--out", type=Path, required=True, help="the PNG to write")
    args = p.parse_args(argv)
    labels = args.labels or [r.stem if r.suffix else r.name for r in args.runs]
    if len(labels) != len(args.runs):
        p.error(f"--labels has {len(labels)} entries for {len(args.runs)} runs")
    for r in args.runs:
        if not r.exists():
            p.error(f"no run at {r}")
    histories = {label: load_history(r) for label, r in zip(labels, args.runs)}
    for label, hist in histories.items():
        hit = time_to_target(hist, args.target_error)
        print(
            f"{label}: {len(hist)} iterations, {hist[-1]['wall_s']:.1f} s; target at "
            + ("-" if hit is None else f"iteration {hit['iteration']}, {hit['wall_s']:.1f} s")
        )
    print(f"wrote {plot(histories, args.out, args.target_error)}")


if __name__ == "__main__":
    main()
