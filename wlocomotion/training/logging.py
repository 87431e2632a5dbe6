"""The trainers' metric logs: the CSV files of TorchRL's ``CSVLogger`` and learning-curve plots.

``CSVLogger(exp_name=<exp>, log_dir=<run_dir>)`` appends one ``step,value`` row per logged value to
``<run_dir>/<exp>/scalars/<metric>.csv`` (PPO: step = iteration, TD3: step = env steps).
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["plot_history", "metric_csvs", "truncate_metrics"]


def metric_csvs(run_dir: Path) -> list[Path]:
    """The metric CSVs of the runs in ``run_dir``: ``<exp>/scalars/*.csv`` and, for a nested run (e.g.
    distill_student's ``finetune/``), ``*/<exp>/scalars/*.csv``."""
    run_dir = Path(run_dir)
    return sorted([*run_dir.glob("*/scalars/*.csv"), *run_dir.glob("*/*/scalars/*.csv")])


def _row_step(line: str) -> float | None:
    """The step of a complete ``step,value`` row (newline included), else None."""
    if not line.endswith("\n"):
        return None
    step, _, value = line[:-1].partition(",")
    try:
        float(value)
        return float(step)
    except ValueError:
        return None


def truncate_metrics(log_dir: Path, last_step: int) -> int:
    """Drop the rows after ``last_step`` (and any partly written row) from every ``log_dir/scalars/*.csv``.

    On resume from a checkpoint, the iterations logged after it (a run killed between two saves) are
    trained and logged again; without this they would appear twice. Each file is rewritten through a
    temporary file and ``os.replace``, so an interrupted truncation leaves the old file.

    Returns:
        The number of rows dropped.
    """
    dropped = 0
    for path in sorted((Path(log_dir) / "scalars").glob("*.csv")):
        lines = path.read_text().splitlines(keepends=True)
        kept = [line for line in lines if (step := _row_step(line)) is not None and step <= last_step]
        if len(kept) == len(lines):
            continue
        dropped += len(lines) - len(kept)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_text("".join(kept))
        os.replace(tmp, path)
    return dropped


def plot_history(
    history: list[dict], path: Path, keys=("reward", "lin_vel_error", "done_fraction", "learning_rate")
) -> Path:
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
        ax.plot(
            [h["env_steps"] for h in rows], [h[k] for h in rows], marker="o" if len(rows) < len(history) else None, ms=3
        )
        ax.set_ylabel(k)
        ax.grid(alpha=0.3)
        if k == "learning_rate":
            ax.set_yscale("log")
    axes[-1, 0].set_xlabel("env steps")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)
