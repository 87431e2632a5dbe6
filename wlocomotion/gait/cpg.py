"""CPG-style gait clock of the paper (its Table 1).

A global phase ``t`` (in gait cycles, kept in [0, 1)) advances every control step by
``t_new = t_old + f_cmd / f_pi`` with ``f_cmd`` the commanded stepping frequency [Hz] and ``f_pi`` the
update (control) rate [Hz]. Each leg runs at ``t`` plus a fixed offset. The paper gives three
offsets θ = (θ1, θ2, θ3) [rad] per gait; they are the phase lags of the other three legs relative to
the left-front leg, in the leg order LF, RF, LH, RH:

    δ_LF = 0,   δ_RF = θ1,   δ_LH = θ2,   δ_RH = θ3,     φ_leg = (t + δ_leg / 2π) mod 1.

This is the only assignment under which Table 1's rows are the gaits they are named after: trot
(π, π, 0) pairs the diagonals LF+RH and RF+LH, pace (π, 0, π) the sides LF+LH and RF+RH, bound
(0, π, π) the front and hind pairs, pronk (0, 0, 0) moves all four legs together.
"""

from __future__ import annotations

import math

import torch

__all__ = ["GAIT_OFFSETS", "GaitClock", "leg_phases", "leg_offsets"]

LEGS = ("LF", "RF", "LH", "RH")

GAIT_OFFSETS: dict[str, tuple[float, float, float]] = {
    "pronk": (0.0, 0.0, 0.0),
    "trot": (math.pi, math.pi, 0.0),
    "pace": (math.pi, 0.0, math.pi),
    "bound": (0.0, math.pi, math.pi),
}
"""Table 1: (θ1, θ2, θ3) [rad] per gait; θ1, θ2, θ3 are the RF, LH and RH phase lags behind LF."""


def leg_offsets(theta: torch.Tensor) -> torch.Tensor:
    """Per-leg phase offsets δ [rad] ``(..., 4)`` (LF, RF, LH, RH) from θ ``(..., 3)``."""
    return torch.cat([torch.zeros_like(theta[..., :1]), theta], dim=-1)


def leg_phases(t: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
    """Phase of each leg in [0, 1) ``(N, 4)`` from the global phase ``t`` ``(N,)`` and θ ``(N, 3)`` or ``(3,)``."""
    return torch.remainder(t[:, None] + leg_offsets(theta) / (2 * math.pi), 1.0)


class GaitClock:
    """Batched gait clock: one global phase per env, advanced at ``f_cmd / f_pi`` cycles per step.

    Args:
        num_envs: N.
        update_rate: ``f_pi``, the rate at which :meth:`step` is called [Hz] (the 100 Hz control rate).
        device: Torch device.
    """

    def __init__(self, num_envs: int, *, update_rate: float, device="cpu"):
        if update_rate <= 0:
            raise ValueError(f"update_rate must be > 0 Hz, got {update_rate}")
        self.update_rate = float(update_rate)
        self.t = torch.zeros(num_envs, device=device)
        """``(N,)`` global phase in cycles, in [0, 1)."""

    def step(self, frequency: torch.Tensor) -> torch.Tensor:
        """Advance by one update at ``frequency`` ``(N,)`` [Hz]; returns the new phase (in place)."""
        self.t.copy_(torch.remainder(self.t + frequency / self.update_rate, 1.0))
        return self.t

    def reset(self, mask: torch.Tensor, phase: torch.Tensor | None = None) -> None:
        """Set the phase of the envs in ``mask`` ``(N,)`` to ``phase`` ``(N,)`` (default 0)."""
        new = torch.zeros_like(self.t) if phase is None else phase
        self.t.copy_(torch.where(mask, new, self.t))

    def phases(self, theta: torch.Tensor) -> torch.Tensor:
        """``(N, 4)`` leg phases for offsets θ ``(N, 3)`` or ``(3,)``."""
        return leg_phases(self.t, theta)
