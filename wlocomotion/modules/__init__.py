"""TensorDict modules: policies and critics."""

from .policies import GaussianHead, RunningNorm, ValueHead, make_actor_critic, update_normalizers

__all__ = ["GaussianHead", "RunningNorm", "ValueHead", "make_actor_critic", "update_normalizers"]
