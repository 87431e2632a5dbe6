"""Checkpoint writing and resuming shared by the trainers (PPO, TD3)."""

from __future__ import annotations

from pathlib import Path

import torch

__all__ = ["Checkpointing", "resume"]


class Checkpointing:
    """Mixin: ``save()`` writes ``state_dict()`` to ``run_dir/checkpoint.pt`` (rank 0 only in data-parallel runs).

    The class using it provides ``state_dict()``, ``run_dir`` and ``is_main``.
    """

    def save(self, path: Path | None = None) -> Path:
        """Write a checkpoint (default ``run_dir/checkpoint.pt``) and return its path."""
        path = Path(path or self.run_dir / "checkpoint.pt")
        if self.is_main:
            torch.save(self.state_dict(), path)
        return path


def resume(trainer, run_dir: Path) -> Path:
    """Load ``run_dir/checkpoint.pt`` into ``trainer`` (the ``--resume`` of the recipes); returns its path.

    Raises:
        SystemExit: If there is no checkpoint (a recipe-level error with the path in the message).
    """
    ckpt = Path(run_dir) / "checkpoint.pt"
    if not ckpt.is_file():
        raise SystemExit(f"--resume: no checkpoint at {ckpt}")
    trainer.load(ckpt)
    return ckpt
