"""Gaussian MLP actor and MLP critic as TensorDict modules (rsl_rl-style, for PPO).

The actor reads one or more flat observation groups (e.g. ``("policy", "privileged")`` for a
privileged teacher), normalises them with running statistics, and outputs the mean ``loc`` and a
state-independent ``scale`` of a Normal over the action; ``ProbabilisticActor`` samples ``"action"``
and records ``"action_log_prob"``. The critic reads its own groups and writes ``"state_value"``.
"""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import MLP, ProbabilisticActor, ValueOperator
from torchrl.modules.distributions import IndependentNormal

__all__ = ["GaussianHead", "RunningNorm", "ValueHead", "make_actor_critic", "update_normalizers"]


class RunningNorm(nn.Module):
    """Observation normaliser with running mean/variance held in buffers.

    Written here rather than using torchrl's ``VecNorm`` transform because the statistics must
    travel *inside* the policy network, so that the exported TorchScript policy normalises exactly
    as in training. ``forward`` only normalises; the trainer calls :meth:`update` with each batch.

    Args:
        size: Feature size.
        clip: Normalised values are clipped to ±clip.
    """

    def __init__(self, size: int, clip: float = 10.0):
        super().__init__()
        self.clip = clip
        self.register_buffer("mean", torch.zeros(size))
        self.register_buffer("var", torch.ones(size))
        self.register_buffer("count", torch.tensor(1e-4))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Fold the samples ``x`` ``(..., size)`` into the running statistics (Chan et al. merge)."""
        from ..utils.distributed import merged_moments  # all ranks' samples when data-parallel

        n, mean, var = merged_moments(x.reshape(-1, x.shape[-1]))
        total = self.count + n
        delta = mean - self.mean
        self.mean.add_(delta * n / total)
        self.var.copy_((self.var * self.count + var * n + delta**2 * self.count * n / total) / total)
        self.count.copy_(total)

    @torch.no_grad()
    def discount(self, count: float) -> None:
        """Keep the statistics only as a prior worth at most ``count`` samples, so that new data (a new
        task when fine-tuning) takes them over within a few batches; features that never varied
        (variance 0) then get their scale from the new data instead of staying clipped at ±clip."""
        self.count.clamp_(max=float(count))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return ((x - self.mean) / torch.sqrt(self.var + 1e-8)).clamp(-self.clip, self.clip)


class GaussianHead(nn.Module):
    """Normalise → MLP → (loc, scale) with a learned, state-independent log-std."""

    def __init__(self, in_size: int, action_dim: int, hidden: tuple[int, ...], init_std: float):
        super().__init__()
        self.norm = RunningNorm(in_size)
        self.mlp = MLP(in_features=in_size, out_features=action_dim, num_cells=list(hidden), activation_class=nn.ELU)
        self.log_std = nn.Parameter(torch.full((action_dim,), float(torch.log(torch.tensor(init_std)))))

    def forward(self, *obs: torch.Tensor):
        loc = self.mlp(self.norm(torch.cat(obs, dim=-1)))
        return loc, self.log_std.exp().expand_as(loc)


class ValueHead(nn.Module):
    """Normalise → MLP → scalar value."""

    def __init__(self, in_size: int, hidden: tuple[int, ...]):
        super().__init__()
        self.norm = RunningNorm(in_size)
        self.mlp = MLP(in_features=in_size, out_features=1, num_cells=list(hidden), activation_class=nn.ELU)

    def forward(self, *obs: torch.Tensor) -> torch.Tensor:
        return self.mlp(self.norm(torch.cat(obs, dim=-1)))


def update_normalizers(actor, critic, batch) -> None:
    """Update the running statistics of the actor's and critic's :class:`RunningNorm` from ``batch``."""
    for net in (actor.module[0], critic):
        keys = [k for k in net.in_keys]
        net.module.norm.update(torch.cat([batch[k] for k in keys], dim=-1))


def make_actor_critic(
    observation_sizes: dict[str, int],
    action_dim: int,
    *,
    actor_keys: tuple[str, ...] = ("policy",),
    critic_keys: tuple[str, ...] = ("policy", "privileged"),
    actor_hidden: tuple[int, ...] = (512, 256, 128),
    critic_hidden: tuple[int, ...] = (512, 256, 128),
    init_std: float = 1.0,
    action_spec=None,
):
    """Build a ``ProbabilisticActor`` (Normal over actions) and a ``ValueOperator``.

    Args:
        observation_sizes: Size of every observation group by key.
        action_dim: Action size.
        actor_keys: Groups the actor reads (concatenated in this order).
        critic_keys: Groups the critic reads.
        actor_hidden: Hidden layer sizes of the actor MLP.
        critic_hidden: Hidden layer sizes of the critic MLP.
        init_std: Initial action standard deviation.
        action_spec: The env's action spec (stored on the actor).

    Returns:
        ``(actor, critic)``. ``actor.module[0].module`` is the :class:`GaussianHead` (its ``loc``
        is the deterministic policy that gets exported).
    """
    a_in = sum(observation_sizes[k] for k in actor_keys)
    c_in = sum(observation_sizes[k] for k in critic_keys)
    head = TensorDictModule(
        GaussianHead(a_in, action_dim, actor_hidden, init_std), in_keys=list(actor_keys), out_keys=["loc", "scale"]
    )
    actor = ProbabilisticActor(
        head,
        in_keys=["loc", "scale"],
        out_keys=["action"],
        distribution_class=IndependentNormal,
        return_log_prob=True,
        spec=action_spec,
    )
    critic = ValueOperator(ValueHead(c_in, critic_hidden), in_keys=list(critic_keys))
    return actor, critic
