"""Batched simulation: :class:`BatchedWorld` (Newton + MuJoCo-Warp) and :class:`Terrain`."""

from .terrain import Terrain
from .world import CONTACT_FORCE_THRESHOLD, BatchedWorld

__all__ = ["BatchedWorld", "Terrain", "CONTACT_FORCE_THRESHOLD"]
