"""Training algorithms on TorchRL: PPO (teacher)."""

from .ppo import PPOConfig, PPOTrainer

__all__ = ["PPOConfig", "PPOTrainer"]
