"""TorchRL environments over :class:`~wlocomotion.sim.BatchedWorld`."""

from .gait_trot import GaitTrotEnv, GaitTrotEnvConfig
from .locomotion import LocomotionEnv
from .spotdog import SpotDogSlopeEnv, SpotDogSlopeEnvConfig
from .trot import TrotEnv, TrotEnvConfig

__all__ = [
    "GaitTrotEnv",
    "GaitTrotEnvConfig",
    "LocomotionEnv",
    "SpotDogSlopeEnv",
    "SpotDogSlopeEnvConfig",
    "TrotEnv",
    "TrotEnvConfig",
]
