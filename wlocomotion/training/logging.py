"""Learning-curve plots from a trainer's metric history."""

from __future__ import annotations

from pathlib import Path

__all__ = ["plot_history"]


def plot_history(history: list[dict], path: Path, keys=("reward", "lin_vel_error", "done_fraction", "learning_rate")) -> Path:
    """Save one panel per metric (against env steps) as a PNG and return its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [k for k in keys if history and k in history[0]]
    fig, axes = plt.subplots(len(keys), 1, figsize=(7, 2.2 * len(keys)), sharex=True, squeeze=False)
    steps = [h["env_steps"] for h in history]
    for ax, k in zip(axes[:, 0], keys):
        ax.plot(steps, [h[k] for h in history])
        ax.set_ylabel(k)
        ax.grid(alpha=0.3)
        if k == "learning_rate":
            ax.set_yscale("log")
    axes[-1, 0].set_xlabel("env steps")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)
