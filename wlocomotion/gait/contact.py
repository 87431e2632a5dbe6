"""Desired foot-contact schedules over a gait cycle (the paper).

With the leg phase ``t`` in [0, 1) (stance first, swing second half of the cycle):

* smooth:   Ψ(x, σ) = ½ (1 + tanh(x / σ)),
            C_foot(t) = Ψ(t, σ)(1 − Ψ(t − 0.5, σ)) + Ψ(t − 1, σ)(1 − Ψ(t − 1.5, σ));
  the second term is the next cycle's stance, so C is continuous across the wrap t = 1 → 0
  (C(0) = C(1⁻) = ½, the middle of the touchdown transition);
* discrete: C = 1 for t < 0.5 (stance), 0 otherwise — the binary schedule the paper compares with.

Both have a duty factor of 0.5 (the cycle-average of C). ``σ`` sets the transition width in cycles.
"""

from __future__ import annotations

import torch

__all__ = ["psi", "contact_schedule", "discrete_contact_schedule", "DEFAULT_SIGMA"]

DEFAULT_SIGMA = 0.02
"""Transition width of the smooth schedule [cycles]."""


def psi(x: torch.Tensor, sigma: float) -> torch.Tensor:
    """Ψ(x, σ) = ½(1 + tanh(x/σ)), elementwise."""
    if sigma <= 0:
        raise ValueError(f"sigma must be > 0, got {sigma}")
    return 0.5 * (1.0 + torch.tanh(x / sigma))


def contact_schedule(phase: torch.Tensor, sigma: float = DEFAULT_SIGMA) -> torch.Tensor:
    """Smooth desired contact state C_foot in [0, 1] for leg phases ``phase`` in [0, 1), any shape."""
    t = torch.remainder(phase, 1.0)
    return psi(t, sigma) * (1 - psi(t - 0.5, sigma)) + psi(t - 1.0, sigma) * (1 - psi(t - 1.5, sigma))


def discrete_contact_schedule(phase: torch.Tensor) -> torch.Tensor:
    """Binary desired contact state (1 = stance) for leg phases in [0, 1), any shape, float."""
    return (torch.remainder(phase, 1.0) < 0.5).to(phase.dtype)
