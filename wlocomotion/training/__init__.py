"""Training algorithms on TorchRL: PPO (teacher).

``PPOConfig`` and ``PPOTrainer`` load on first use, so that the light modules of this package
(:mod:`.config`, :mod:`.checkpoint`, :mod:`.logging`) import without torch and TorchRL: the recipes
check their arguments before those imports.
"""

__all__ = ["PPOConfig", "PPOTrainer"]


def __getattr__(name: str):
    if name in __all__:
        from . import ppo

        return getattr(ppo, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
