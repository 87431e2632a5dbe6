"""TorchRL environments over :class:`~wlocomotion.sim.BatchedWorld`."""

from .locomotion import LocomotionEnv
from .trot import TrotEnv, TrotEnvConfig

__all__ = ["LocomotionEnv", "TrotEnv", "TrotEnvConfig"]
