"""The trainers' metric logs (TorchRL's loggers: CSV, TensorBoard, W&B) and learning-curve plots.

:func:`make_logger` builds the logger a trainer writes to (``torchrl.record.loggers.get_logger``).
The default, ``"csv"``, appends one ``step,value`` row per logged value to
``<run_dir>/<exp>/scalars/<metric>.csv`` (PPO: step = iteration, TD3: step = env steps);
``"tensorboard"`` writes ``<run_dir>/<exp>/events.out.tfevents.*`` (``tensorboard --logdir <run_dir>``);
``"wandb"`` writes a W&B run under ``<run_dir>/wandb/`` (``WANDB_MODE=offline``: no network, upload
later with ``wandb sync``).
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["LOGGERS", "make_logger", "plot_history", "metric_files", "truncate_metrics"]

LOGGERS = ("csv", "tensorboard", "wandb")
"""The metric loggers a trainer can write to."""


def make_logger(kind: str, exp_name: str, run_dir: Path, *, config: dict | None = None):
    """A TorchRL logger writing the metrics of experiment ``exp_name`` into ``run_dir``.

    Args:
        kind: One of :data:`LOGGERS`.
        exp_name: The experiment's name (its sub-folder, e.g. ``"ppo"``).
        run_dir: The run folder.
        config: The run's settings, recorded as the W&B run's config (ignored by the other loggers).

    Raises:
        ValueError: On an unknown ``kind``.
    """
    if kind not in LOGGERS:
        raise ValueError(f"logger {kind!r}: expected one of {', '.join(LOGGERS)}")
    from torchrl.record.loggers import get_logger

    extra = {}
    if kind == "wandb":  # W&B's own switches (WANDB_MODE, WANDB_PROJECT ...) apply
        extra["wandb_kwargs"] = {"project": os.environ.get("WANDB_PROJECT", "wlocomotion"), "config": config or {}}
    return get_logger(kind, str(run_dir), exp_name, **extra)


def metric_files(run_dir: Path) -> list[Path]:
    """The metric logs of the runs in ``run_dir``, of every logger: ``<exp>/scalars/*.csv``,
    ``<exp>/events.out.tfevents.*``, ``wandb/*/*.wandb``, and the same one folder down for a nested
    run (e.g. distill_student's ``finetune/``)."""
    run_dir = Path(run_dir)
    patterns = ("*/scalars/*.csv", "*/events.out.tfevents.*", "wandb/*/*.wandb")
    return sorted({p for pattern in patterns for p in [*run_dir.glob(pattern), *run_dir.glob("*/" + pattern)]})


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

    from ..utils.figures import save_figure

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
    save_figure(fig, path, dpi=100)
    return Path(path)
