"""Planar five-bar leg kinematics of SpotDog (the thesis, eqs 10–15), batched torch.

Leg frame (the leg's sagittal plane): motor 1 at the origin, motor 2 at (l5, 0), x along the line
from motor 1 to motor 2, y *up* (the foot works at y < 0). All angles q1..q4 are absolute link angles
measured from +x, counter-clockwise positive, as in the thesis: crank 1 (length l1) turns about
motor 1, crank 2 (l2) about motor 2, the lower links l3 (from the end of crank 1) and l4 (from the end
of crank 2) meet at the foot. Eqs 10–11 are the foot as the mean of the two chains' endpoints,

    x = ½ Σ_i l_i cos q_i + l5 / 2,      y = ½ Σ_i l_i sin q_i,

which equals each chain's endpoint when the loop is closed. Eqs 12–13 give the passive angles from
the active ones through a = −l1 cos q1 + l2 cos q2 + l5, b = l2 sin q2 − l1 sin q1 (the vector from
elbow 1 to elbow 2); eqs 14–15 are the inverse kinematics. The thesis draws y *down*; mirrored into
this y-up frame every angle changes sign, which flips the sign in front of each arccos of eqs 12–15
(e.g. eq 14 becomes q1 = atan2(y, x) − arccos(...)). ``atan2`` replaces ``atan`` so that every
quadrant is right. These branches are the foot-below, elbows-outside ("knees out") assembly.

Targets outside the workspace (the intersection of the two annuli |X − M1| ∈ [|l3 − l1|, l1 + l3],
|X − M2| ∈ [|l4 − l2|, l2 + l4]) are moved radially onto its boundary and flagged; nothing returns
NaN. All functions are TorchScript-compatible (``torch.jit.script``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

__all__ = ["FiveBarGeometry", "forward_kinematics", "inverse_kinematics", "clamp_to_workspace", "passive_angles"]


@dataclass(frozen=True)
class FiveBarGeometry:
    """Link lengths [m]: cranks l1 (motor 1), l2 (motor 2); lower links l3 (on crank 1), l4 (on crank 2);
    motor spacing l5."""

    l1: float
    l2: float
    l3: float
    l4: float
    l5: float

    def __post_init__(self):
        for name in ("l1", "l2", "l3", "l4"):
            if not getattr(self, name) > 0:
                raise ValueError(f"five-bar length {name} must be > 0, got {getattr(self, name)}")
        if self.l5 < 0:
            raise ValueError(f"five-bar motor spacing l5 must be >= 0, got {self.l5}")

    @staticmethod
    def from_robot(robot) -> FiveBarGeometry:
        """The geometry of a five-bar robot's legs (its ``fivebar_lengths``), e.g. ``load_robot("spotdog")``.

        Raises:
            ValueError: If the robot has no five-bar legs.
        """
        if len(getattr(robot, "fivebar_lengths", ())) != 5:
            raise ValueError(f"robot {robot.name!r} has no five-bar legs (no FIVEBAR_LENGTHS in its constants)")
        return FiveBarGeometry(*robot.fivebar_lengths)

    def as_tuple(self) -> tuple[float, float, float, float, float]:
        return (self.l1, self.l2, self.l3, self.l4, self.l5)


def _acos(x: torch.Tensor) -> torch.Tensor:
    return torch.acos(torch.clamp(x, -1.0, 1.0))


def passive_angles(q1: torch.Tensor, q2: torch.Tensor, l1: float, l2: float, l3: float, l4: float, l5: float):
    """Eqs 12–13: passive link angles (q3, q4) [rad] of the foot-below assembly, same shape as q1."""
    a = -l1 * torch.cos(q1) + l2 * torch.cos(q2) + l5
    b = l2 * torch.sin(q2) - l1 * torch.sin(q1)
    d = torch.sqrt(a * a + b * b).clamp_min(1e-6)
    base = torch.atan2(b, a)
    q3 = base - _acos((l3 * l3 + d * d - l4 * l4) / (2.0 * l3 * d))
    q4 = base - math.pi + _acos((l4 * l4 + d * d - l3 * l3) / (2.0 * l4 * d))
    return q3, q4


def forward_kinematics(q1: torch.Tensor, q2: torch.Tensor, l1: float, l2: float, l3: float, l4: float, l5: float):
    """Eqs 10–13: foot position ``(x, y)`` [m] in the leg frame from the active crank angles [rad]."""
    q3, q4 = passive_angles(q1, q2, l1, l2, l3, l4, l5)
    x = 0.5 * (l1 * torch.cos(q1) + l2 * torch.cos(q2) + l3 * torch.cos(q3) + l4 * torch.cos(q4)) + 0.5 * l5
    y = 0.5 * (l1 * torch.sin(q1) + l2 * torch.sin(q2) + l3 * torch.sin(q3) + l4 * torch.sin(q4))
    return x, y


def clamp_to_workspace(
    x: torch.Tensor, y: torch.Tensor, l1: float, l2: float, l3: float, l4: float, l5: float, margin: float = 1e-4
):
    """Move ``(x, y)`` radially (about motor 1, then motor 2, twice) into the workspace.

    Returns:
        ``(x, y, clamped)`` with ``clamped`` a bool tensor marking the points that were moved.
    """
    r1_lo, r1_hi = abs(l3 - l1) + margin, l1 + l3 - margin
    r2_lo, r2_hi = abs(l4 - l2) + margin, l2 + l4 - margin
    clamped = torch.zeros_like(x, dtype=torch.bool)
    for _ in range(2):
        r1 = torch.sqrt(x * x + y * y).clamp_min(1e-6)
        out1 = (r1 < r1_lo) | (r1 > r1_hi)
        s1 = torch.where(out1, torch.clamp(r1, r1_lo, r1_hi) / r1, torch.ones_like(r1))
        x, y = x * s1, y * s1
        dx = x - l5
        r2 = torch.sqrt(dx * dx + y * y).clamp_min(1e-6)
        out2 = (r2 < r2_lo) | (r2 > r2_hi)
        s2 = torch.where(out2, torch.clamp(r2, r2_lo, r2_hi) / r2, torch.ones_like(r2))
        x, y = l5 + dx * s2, y * s2
        clamped = clamped | out1 | out2
    return x, y, clamped


def inverse_kinematics(x: torch.Tensor, y: torch.Tensor, l1: float, l2: float, l3: float, l4: float, l5: float):
    """Eqs 14–15: active crank angles ``(q1, q2)`` [rad] that put the foot at ``(x, y)`` [m].

    Out-of-workspace targets are first clamped (:func:`clamp_to_workspace`).

    Returns:
        ``(q1, q2, clamped)``; ``clamped`` marks targets that had to be moved.
    """
    x, y, clamped = clamp_to_workspace(x, y, l1, l2, l3, l4, l5)
    r1 = torch.sqrt(x * x + y * y).clamp_min(1e-6)
    q1 = torch.atan2(y, x) - _acos((l1 * l1 + r1 * r1 - l3 * l3) / (2.0 * l1 * r1))
    dx = l5 - x
    r2 = torch.sqrt(dx * dx + y * y).clamp_min(1e-6)
    q2 = math.pi - torch.atan2(y, dx) + _acos((l2 * l2 + r2 * r2 - l4 * l4) / (2.0 * l2 * r2))
    q2 = torch.remainder(q2 + math.pi, 2.0 * math.pi) - math.pi  # wrap to [-pi, pi)
    return q1, q2, clamped
