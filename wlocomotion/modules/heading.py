"""A heading-holding SpotDog controller: the feedback baseline of the slope evaluation and a TD3 actor's prior.

Through the trajectory generator (eq 25: ``[a_l × 4, a_x × 4, z × 4]``, legs LF RF LH RH) a constant action
walks but drifts off its heading; lengthening one side's steps turns the robot. :class:`HeadingHold` closes
that loop on the observed yaw with one gain.
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["HeadingHold", "LEFT_LEGS", "YAW_NOW"]

LEFT_LEGS = (1.0, -1.0, 1.0, -1.0)
"""+1 for the left legs, −1 for the right (LF RF LH RH): a turn Δ lengthens the left steps, shortens the right."""
YAW_NOW = 8
"""SpotDogSlopeEnv's observation entry of the current yaw [rad] (after roll, pitch, yaw at t−2 and t−1, roll, pitch)."""


class HeadingHold(nn.Module):
    """A hand-written feedback baseline: every leg's a_l at ``step_length``, steered by the observed yaw.

    ``Δ = clip(gain · yaw, ±max_turn)`` is added to the left legs' a_l and taken from the right legs' (then
    clipped to [−1, 1]): a heading turned left (yaw > 0) lengthens the left steps, which turns the robot
    back right. The ellipse shifts stay 0. Observation ``(N, 11)`` (SpotDogSlopeEnv's) → action ``(N, 12)``.

    Args:
        step_length: a_l of all legs before the correction, in [−1, 1].
        gain: Δ per radian of yaw [1/rad], ≥ 0.
        max_turn: Largest |Δ|, in [0, 1].

    Raises:
        ValueError: On a value outside those ranges.
    """

    def __init__(self, step_length: float = 1.0, gain: float = 8.0, max_turn: float = 0.5):
        super().__init__()
        if not (-1.0 <= step_length <= 1.0 and gain >= 0.0 and 0.0 <= max_turn <= 1.0):
            raise ValueError(
                f"HeadingHold(step_length={step_length}, gain={gain}, max_turn={max_turn}): need step_length in "
                "[-1, 1], gain >= 0, max_turn in [0, 1]"
            )
        self.step_length, self.gain, self.max_turn = step_length, gain, max_turn
        self.register_buffer("left", torch.tensor(LEFT_LEGS), persistent=False)

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        turn = (self.gain * observation[:, YAW_NOW]).clamp(-self.max_turn, self.max_turn)
        lengths = (self.step_length + turn[:, None] * self.left).clamp(-1.0, 1.0)
        return torch.cat([lengths, lengths.new_zeros(lengths.shape[0], 8)], dim=-1)
