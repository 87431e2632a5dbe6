"""Centre-of-mass height adaptation of the decision layer (the paper).

At every decision step (10 Hz), from the predicted slide ``d_slid``:

* ``d_avg`` — mean of the last ``window`` (50) predictions of this robot (fewer right after a reset);
* ``Δh = |d_slid − d_avg| / d_avg · c`` (``d_avg`` floored at ``min_slide`` to avoid dividing by ~0);
* ``h_des = clip(h_base − Δh, h_min, h_max)`` — the paper clips to ``[0, h_max]`` for a height measured
  from the lowest posture; here heights are the env's ``h_com`` *command offsets* [m] relative to the
  nominal standing height, so the bounds are the env's ``h_com`` command range;
* ``h_cmd = h_prev + clip(h_des − h_prev, −ḣ_max Δt, ḣ_max Δt)`` — rate-limited.

``rule="friction"`` is an alternative to the paper's rule, not from the paper: ``Δh = c · clip(1 − μ_est /
μ_ref, 0, 1)`` from the estimator's friction. The paper's rule reacts to the *relative* deviation of the
predicted slide, which we measured to be 4.5× larger on μ = 1 than on μ = 0.05 (the foot slides in
bursts on good ground, steadily on ice; ``docs/results/table4.md``), so it lowers the body most where
lowering helps least. Everything after ``Δh`` (clip, rate limit) is the same.

TorchScript-compatible; per-robot state lives in buffers, ``reset(mask)`` clears selected robots.
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["CentroidAdapter"]


class CentroidAdapter(nn.Module):
    """Batched h_com rule (module docstring).

    Args:
        batch: Number of robots.
        h_base: Height command with no sliding [m] (offset from nominal; 0 = nominal).
        h_min: Lower clip of ``h_des`` [m] (the env's lowest ``h_com`` command).
        h_max: Upper clip of ``h_des`` [m].
        gain: ``c`` [m per unit relative deviation].
        rate_max: ``ḣ_max`` [m/s].
        dt: Decision period Δt [s] (0.1 at 10 Hz).
        window: Length of the slide average (paper: 50 steps).
        min_slide: Floor of ``d_avg`` [m].
        rule: ``"slide"`` (the paper's, from the slide deviation) or ``"friction"`` (from μ_est; module
            docstring). With ``"friction"``, ``gain`` is the lowering [m] at μ_est = 0.
        mu_ref: μ_ref of the friction rule: no lowering at μ_est >= mu_ref.
    """

    def __init__(
        self,
        batch: int,
        *,
        h_base: float = 0.0,
        h_min: float = -0.08,
        h_max: float = 0.0,
        gain: float = 0.02,
        rate_max: float = 0.1,
        dt: float = 0.1,
        window: int = 50,
        min_slide: float = 1e-4,
        rule: str = "slide",
        mu_ref: float = 0.5,
    ):
        super().__init__()
        if rule not in ("slide", "friction"):
            raise ValueError(f"rule must be 'slide' or 'friction', got {rule!r}")
        if mu_ref <= 0:
            raise ValueError(f"mu_ref must be > 0, got {mu_ref}")
        if not h_min <= h_base <= h_max:
            raise ValueError(f"need h_min <= h_base <= h_max, got {h_min}, {h_base}, {h_max}")
        if rate_max <= 0 or dt <= 0 or window < 1 or min_slide <= 0:
            raise ValueError(
                f"rate_max, dt, min_slide must be > 0 and window >= 1; got {rate_max}, {dt}, {min_slide}, {window}"
            )
        self.h_base, self.h_min, self.h_max = float(h_base), float(h_min), float(h_max)
        self.gain, self.step_max = float(gain), float(rate_max * dt)
        self.window, self.min_slide = int(window), float(min_slide)
        self.rule, self.mu_ref = rule, float(mu_ref)
        self.register_buffer("history", torch.zeros(batch, window))
        self.register_buffer("count", torch.zeros(batch, dtype=torch.long))
        self.register_buffer("h_cmd", torch.full((batch,), float(h_base)))

    @torch.jit.export
    def reset(self, mask: torch.Tensor) -> None:
        """Forget the slide history and return ``h_cmd`` to ``h_base`` for the robots in ``mask`` ``(B,)``."""
        self.history.masked_fill_(mask.unsqueeze(-1), 0.0)
        self.count.masked_fill_(mask, 0)
        self.h_cmd.masked_fill_(mask, self.h_base)

    def forward(
        self, slide: torch.Tensor, update: torch.Tensor | None = None, mu: torch.Tensor | None = None
    ) -> torch.Tensor:
        """One decision step from ``d_slid`` ``(B,)`` [m]; returns ``h_cmd`` ``(B,)`` [m] (also kept in the buffer).

        ``update`` ``(B,)`` bool limits the step to some robots (the others keep their state). ``mu``
        ``(B,)`` is μ_est, needed by ``rule="friction"`` (the slide history is kept with either rule).
        """
        rows = torch.ones_like(slide, dtype=torch.bool) if update is None else update
        history = torch.cat([self.history[:, 1:], slide.unsqueeze(-1)], dim=-1)
        count = (self.count + 1).clamp(max=self.window)
        n = count.clamp(min=1).to(slide.dtype)
        avg = (history.sum(-1) / n).clamp(min=self.min_slide)  # zeros before the first entries are not counted
        if self.rule == "friction":
            if mu is None:
                raise ValueError("CentroidAdapter(rule='friction') needs mu (the estimated friction)")
            delta = (1.0 - mu / self.mu_ref).clamp(0.0, 1.0) * self.gain
        else:
            delta = (slide - avg).abs() / avg * self.gain
        h_des = (self.h_base - delta).clamp(self.h_min, self.h_max)
        h_cmd = self.h_cmd + (h_des - self.h_cmd).clamp(-self.step_max, self.step_max)
        self.history.copy_(torch.where(rows.unsqueeze(-1), history, self.history))
        self.count.copy_(torch.where(rows, count, self.count))
        self.h_cmd.copy_(torch.where(rows, h_cmd, self.h_cmd))
        return self.h_cmd.clone()
