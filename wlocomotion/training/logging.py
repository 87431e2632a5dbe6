"""Learning-curve plots from a trainer's metric history."""

from __future__ import annotations

from pathlib import Path

__all__ = ["plot_history"]


def plot_history(history: list[dict], path: Path, keys=("reward", "lin_vel_error", "done_fraction", "learning_rate")) -> Path:
    """Save one panel per metric (against env steps) as a PNG and return its path.

    A metric logged only at some iterations (e.g. a periodic evaluation) is drawn with markers at
    those iterations; metrics never logged are skipped.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [k for k in keys if any(k in h for h in history)]
    fig, axes = plt.subplots(len(keys), 1, figsize=(7, 2.2 * len(keys)), sharex=True, squeeze=False)
    for ax, k in zip(axes[:, 0], keys):
        rows = [h for h in history if k in h]
        ax.plot([h["env_steps"] for h in rows], [h[k] for h in rows], marker="o" if len(rows) < len(history) else None, ms=3)
        ax.set_ylabel(k)
        ax.grid(alpha=0.3)
        if k == "learning_rate":
            ax.set_yscale("log")
    axes[-1, 0].set_xlabel("env steps")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)
