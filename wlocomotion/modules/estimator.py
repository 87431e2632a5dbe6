"""The decision layer's terrain estimator (LSTM + self-attention) and its loss (the paper).

:class:`TerrainEstimator` reads the last ``L = 50`` paper states ``s_{t−49} … s_t`` (each the 37-dim
``s_t`` of :class:`~wlocomotion.envs.GaitTrotEnv`: joint angles and velocities, base angular
velocity, gravity direction, velocity command, control parameters) and the velocity command, and
outputs the friction estimate ``μ_est`` and the predicted foot-slide distance ``d_slid`` [m] over the
next decision interval (see :func:`wlocomotion.training.estimation.future_slide`).

Architecture: LSTM (128 hidden units) over the sequence → multi-head self-attention over the LSTM
outputs (with a key-padding mask for history entries from before the episode start) → masked mean
over time, concatenated with the command → MLP → two heads, ``μ_est = softplus(·)`` (friction is
positive) and ``d_slid = softplus(·)`` [m].
"""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torch.nn import functional as F

__all__ = ["TerrainEstimator", "estimator_loss", "make_estimator_module", "ALPHA", "BETA"]

ALPHA, BETA = 0.2, 0.8
"""Loss weights of the friction and the slide terms (the paper's α and β)."""


class TerrainEstimator(nn.Module):
    """``(history (B, L, state_dim), mask (B, L) bool, command (B, 3))`` → ``(μ_est (B, 1), d_slid (B, 1))``.

    Args:
        state_dim: Size of one history entry (37 for the paper state).
        command_dim: Size of the velocity command (3: v_x, v_y, ω_z).
        hidden: LSTM hidden units (paper: 128).
        heads: Attention heads.
        slide_scale: ``d_slid`` is predicted in units of this [m] (keeps the head's output O(1)).

    ``mask[b, k]`` is True where history entry ``k`` is valid (recorded in the current episode). At
    least one entry per row must be valid (the newest always is).
    """

    def __init__(
        self, state_dim: int = 37, command_dim: int = 3, hidden: int = 128, heads: int = 4, slide_scale: float = 0.01
    ):
        super().__init__()
        self.lstm = nn.LSTM(state_dim, hidden, batch_first=True)
        self.attention = nn.MultiheadAttention(hidden, heads, batch_first=True)
        self.norm = nn.LayerNorm(hidden)
        self.mlp = nn.Sequential(
            nn.Linear(hidden + command_dim, 128), nn.ELU(), nn.Linear(128, 64), nn.ELU(), nn.Linear(64, 2)
        )
        self.slide_scale = float(slide_scale)

    def forward(
        self, history: torch.Tensor, mask: torch.Tensor, command: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        # Invalid (pre-episode) entries are zeroed before the LSTM and excluded as attention keys and
        # from the pooling, so they cannot change the estimate.
        valid = mask.unsqueeze(-1).to(history.dtype)
        out, _ = self.lstm(history * valid)
        return self.head(out, mask, command)

    @torch.jit.export
    def head(self, out: torch.Tensor, mask: torch.Tensor, command: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Attention, pooling and heads over LSTM outputs ``out (B, L, hidden)`` (the part after the LSTM;
        :class:`~wlocomotion.modules.student.StudentPolicy` runs the LSTM itself, spread over the control steps)."""
        valid = mask.unsqueeze(-1).to(out.dtype)
        attended, _ = self.attention(out, out, out, key_padding_mask=~mask, need_weights=False)
        h = self.norm(out + attended)
        pooled = (h * valid).sum(1) / valid.sum(1).clamp_min(1.0)
        y = self.mlp(torch.cat([pooled, command], dim=-1))
        return F.softplus(y[:, 0:1]), F.softplus(y[:, 1:2]) * self.slide_scale


def make_estimator_module(
    estimator: TerrainEstimator | None = None,
    *,
    history_key: str = "history",
    mask_key: str = "history_mask",
    command_key: str = "command",
) -> TensorDictModule:
    """The estimator as a TensorDict module: in ``history``, ``history_mask``, ``command``; out ``mu_est``, ``slide_est``."""
    return TensorDictModule(
        estimator or TerrainEstimator(), in_keys=[history_key, mask_key, command_key], out_keys=["mu_est", "slide_est"]
    )


def estimator_loss(
    mu_est: torch.Tensor,
    mu_true: torch.Tensor,
    slide_est: torch.Tensor,
    slide_true: torch.Tensor,
    alpha: float = ALPHA,
    beta: float = BETA,
    slide_unit: float = 0.01,
) -> tuple[torch.Tensor, dict]:
    """``α ‖μ_est − μ_true‖² + β ‖d_slid − d_true‖²`` (means over the batch).

    The slide error is measured in units of ``slide_unit`` [m] (1 cm by default) so that both terms
    are O(1); the paper does not give its units. Returns the loss and its two (unweighted) parts.
    """
    mu_term = ((mu_est - mu_true) ** 2).mean()
    slide_term = (((slide_est - slide_true) / slide_unit) ** 2).mean()
    return alpha * mu_term + beta * slide_term, {"mu_mse": mu_term.detach(), "slide_mse": slide_term.detach()}
