"""TD3 actor and twin-critic networks (thesis Table 2) and the deployable SpotDog policy.

Actor: observation → 600 → 400 → action, ReLU hidden layers and a tanh output in [−1, 1]. Critic:
[observation, action] → 600 → 400 → Q, ReLU. :class:`TrajectoryPolicy` wraps a trained actor with
the trajectory generator and the five-bar IK so that one TorchScript module maps the 11-dim
observation to the 8 crank-angle targets, holding the gait phase inside (``reset()`` zeroes it).
"""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.modules import MLP, ValueOperator

from ..gait.trajectory import TrajectoryGenerator

__all__ = ["make_td3_actor", "make_td3_critic", "action_mask", "TanhActor", "Critic", "TrajectoryPolicy"]


class TanhActor(nn.Module):
    """MLP with ReLU hidden layers and a tanh output (the deterministic TD3 policy).

    Args:
        obs_dim: Observation size.
        action_dim: Action size.
        hidden: Hidden layer widths.
        output_init: If given, the output layer's weights are scaled by this and its bias zeroed, so
            the initial policy outputs ≈ 0: with a trajectory generator underneath that is the nominal
            gait, and learning starts from it instead of from a random constant action (the
            residual-policy initialisation of Silver et al. 2018, also used for policies modulating
            trajectory generators, Iscen et al. 2018). None keeps PyTorch's default initialisation.
        obs_scale: The observation is multiplied by this before the first layer (a fixed input
            normalisation, part of the exported actor).
        action_dims: The action dimensions the actor controls (empty: all); the others are output as 0,
            the trajectory generator's nominal value (a fixed mask, part of the exported actor).
        prior: A fixed controller (observation → action in [−1, 1], no parameters trained) that the
            network corrects: the action is ``clip(prior(obs) + tanh(·) ⊙ mask, −1, 1)``, residual policy
            learning (Silver et al. 2018; Johannink et al. 2019). With ``output_init`` ≈ 0 the untrained
            actor is the prior. None: the action is the network's own.
    """

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        hidden: tuple[int, ...],
        output_init: float | None = None,
        obs_scale: float = 1.0,
        action_dims: tuple[int, ...] = (),
        prior: nn.Module | None = None,
    ):
        super().__init__()
        self.obs_scale = float(obs_scale)
        self.register_buffer("action_mask", action_mask(action_dim, action_dims), persistent=False)
        self.mlp = MLP(in_features=obs_dim, out_features=action_dim, num_cells=list(hidden), activation_class=nn.ReLU)
        self.prior = prior.requires_grad_(False) if prior is not None else None
        if output_init is not None:
            last = [m for m in self.mlp.modules() if isinstance(m, nn.Linear)][-1]
            with torch.no_grad():
                last.weight.mul_(float(output_init))
                last.bias.zero_()

    def pre_activation(self, obs: torch.Tensor) -> torch.Tensor:
        """The output before the tanh ``(B, action_dim)`` (masked like the action)."""
        return self.mlp(obs * self.obs_scale) * self.action_mask

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        action = torch.tanh(self.mlp(obs * self.obs_scale)) * self.action_mask
        if self.prior is None:
            return action
        return (self.prior(obs) + action).clamp(-1.0, 1.0)


def action_mask(action_dim: int, action_dims: tuple[int, ...], name: str = "action_dims") -> torch.Tensor:
    """``(action_dim,)`` 1 at ``action_dims`` and 0 elsewhere (all ones if empty).

    Raises:
        ValueError: Naming ``name``, if the indices are not distinct or not in ``[0, action_dim)``.
    """
    dims = tuple(int(d) for d in action_dims)
    if any(not 0 <= d < action_dim for d in dims) or len(set(dims)) != len(dims):
        raise ValueError(f"{name}={dims} must be distinct action indices in [0, {action_dim})")
    if not dims:
        return torch.ones(action_dim)
    return torch.zeros(action_dim).index_fill_(0, torch.tensor(dims), 1.0)


class Critic(nn.Module):
    """``Q(s, a)``: an MLP with ReLU hidden layers on ``[obs_scale · s, a ⊙ mask]``.

    With ``action_dims`` the critic sees only those action dimensions (the others are zeroed), so the
    target-policy smoothing noise that TD3 adds to every dimension cannot move Q through dimensions the
    actor does not control.
    """

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        hidden: tuple[int, ...],
        obs_scale: float = 1.0,
        action_dims: tuple[int, ...] = (),
    ):
        super().__init__()
        self.obs_scale = float(obs_scale)
        self.register_buffer("action_mask", action_mask(action_dim, action_dims), persistent=False)
        self.mlp = MLP(
            in_features=obs_dim + action_dim, out_features=1, num_cells=list(hidden), activation_class=nn.ReLU
        )

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.mlp(torch.cat([obs * self.obs_scale, action * self.action_mask], dim=-1))


def make_td3_actor(
    obs_dim: int,
    action_dim: int,
    hidden: tuple[int, ...] = (600, 400),
    obs_key: str = "observation",
    output_init: float | None = None,
    obs_scale: float = 1.0,
    action_dims: tuple[int, ...] = (),
    prior: nn.Module | None = None,
) -> TensorDictSequential:
    """The TD3 actor as a TensorDict module reading ``obs_key`` and writing ``"action"`` (see :class:`TanhActor`)."""
    actor = TanhActor(obs_dim, action_dim, hidden, output_init, obs_scale, action_dims, prior)
    return TensorDictSequential(TensorDictModule(actor, in_keys=[obs_key], out_keys=["action"]))


def make_td3_critic(
    obs_dim: int,
    action_dim: int,
    hidden: tuple[int, ...] = (600, 400),
    obs_key: str = "observation",
    obs_scale: float = 1.0,
    action_dims: tuple[int, ...] = (),
) -> ValueOperator:
    """A Q-network ``Q(s, a)`` writing ``"state_action_value"`` (TD3Loss makes the twin copies)."""
    return ValueOperator(Critic(obs_dim, action_dim, hidden, obs_scale, action_dims), in_keys=[obs_key, "action"])


class TrajectoryPolicy(nn.Module):
    """Observation ``(B, obs_dim)`` → crank targets ``(B, 8)`` [rad]: actor, trot clock, eq 16, IK.

    Each call advances the gait phase by ``frequency · control_dt`` first, exactly as
    :class:`~wlocomotion.envs.SpotDogSlopeEnv` does, then evaluates the generator at the new phase.

    Args:
        actor: The :class:`TanhActor` (its weights are copied by TorchScript export).
        trajectory: The env's :class:`~wlocomotion.gait.trajectory.TrajectoryGenerator`.
        control_dt: Control period [s].
        batch: Number of robots served (the phase buffer has one entry per robot).
    """

    def __init__(self, actor: nn.Module, trajectory: TrajectoryGenerator, control_dt: float, batch: int = 1):
        super().__init__()
        self.actor = actor
        self.trajectory = trajectory
        self.dphase = float(trajectory.frequency * control_dt)
        self.register_buffer("phase", torch.zeros(batch))

    @torch.jit.export
    def reset(self) -> None:
        """Restart the gait cycle (phase 0), as the env does at reset."""
        self.phase.zero_()

    @torch.jit.export
    def step_at(self, obs: torch.Tensor, phase: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Stateless: crank targets ``(B, 8)`` and ``clamped`` ``(B, 4)`` at the given phase ``(B,)``."""
        return self.trajectory(self.actor(obs), phase)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        self.phase.copy_(torch.remainder(self.phase + self.dphase, 1.0))
        joints, _ = self.trajectory(self.actor(obs), self.phase)
        return joints
