"""Semi-elliptical foot trajectories for SpotDog's five-bar legs (the thesis, section 2.2, eq 16).

Each leg's foot follows, in its leg frame (:mod:`wlocomotion.gait.fivebar`: x forward, y up, origin
at the rear servo), a closed path made of a flat stance line and an elliptical swing arc (eq 16,
``x = x_C + R sin(·)``, ``y = y_C + R cos(·)``, with the radius split into the half step length
along x and the swing height along y). With the leg phase φ ∈ [0, 1) and duty factor β (0.5 for the
thesis' trot, section 2.2.1):

* stance, φ < β, s = φ / β:                 x = x_C + l/2 − l s,            y = y_C;
* swing,  φ ≥ β, s = (φ − β) / (1 − β):     x = x_C − (l/2) cos(π s),       y = y_C + h sin(π s).

The path is continuous (x = x_C ∓ l/2 at the stance/swing switches) and the foot moves backwards
relative to the body during stance, so a positive step length l walks forwards at about
``l · f / β`` (f the gait frequency).

The 12-dim action ``a = [l_t, x_t, z_t]`` (eq 25, each ∈ [−1, 1]⁴ in the order LF, RF, LH, RH) sets
per leg: step length ``l = l_c + l_h · a_l``; ellipse centre ``x_C = x_0 + x_max · a_x`` and
``y_C = y_0 + z_max · a_z`` around the nominal foot (x_0, y_0). The trot phases are LF = RH = t and
RF = LH = t + ½ (diagonal pairs), t the global phase advanced by f·Δt per control step. The five-bar
IK (eqs 14–15) turns the foot targets into the 8 crank angles (leg-major: rear then front servo);
targets outside the workspace are clamped onto it and reported.

Everything here is TorchScript-compatible, so the exported TD3 actor contains it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from .fivebar import FiveBarGeometry, inverse_kinematics

__all__ = ["LONG_STEPS", "TrajectoryConfig", "TrajectoryGenerator", "TROT_PHASE_OFFSETS", "foot_path"]

TROT_PHASE_OFFSETS = (0.0, 0.5, 0.5, 0.0)
"""Leg phase offsets [cycles] of the trot, LF RF LH RH (diagonal pairs in phase)."""


@dataclass
class TrajectoryConfig:
    """Foot-trajectory parameters (SI units); the thesis fixes only the trot and β = 0.5."""

    frequency: float = 2.0
    """Gait frequency f [Hz] (one stance + one swing per cycle)."""
    duty_factor: float = 0.5
    """Stance fraction β of the cycle (section 2.2.1: 0.5)."""
    swing_height: float = 0.04
    """Apex height h of the swing arc above the stance line [m]."""
    step_length_center: float = 0.04
    """l_c: step length at a_l = 0 [m]."""
    step_length_half_range: float = 0.06
    """l_h: step length = l_c + l_h · a_l, so l ∈ [−0.02, 0.10] m by default."""
    x_shift_max: float = 0.03
    """x_max: ellipse-centre shift along x at |a_x| = 1 [m]."""
    z_shift_max: float = 0.03
    """z_max: ellipse-centre shift along the leg's y (vertical) at |a_z| = 1 [m]."""

    def __post_init__(self):
        if not self.frequency > 0:
            raise ValueError(f"frequency must be > 0 Hz, got {self.frequency}")
        if not 0.0 < self.duty_factor < 1.0:
            raise ValueError(f"duty_factor must be in (0, 1), got {self.duty_factor}")
        for name in ("swing_height", "step_length_half_range", "x_shift_max", "z_shift_max"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")


LONG_STEPS = dict(step_length_center=0.10, step_length_half_range=0.08)
"""Step lengths l ∈ [0.02, 0.18] m around 0.10 m (the default's longest step): the ``TrajectoryConfig`` fields of
the ``cuda`` TD3 preset. Constant full-length steps of the default range (a_l = 1, l = 0.10 m) outscore every
policy trained in it, and longer constant steps (0.12–0.18 m) score higher still, so the default puts the best
gait on the bound of the action, where a tanh actor cannot hold it; here it is inside. SpotDog's five-bar
reaches the whole path at a_z ≥ 0 (targets are clamped only for a lowered ellipse, a_z = −1, at long steps)."""


def foot_path(
    phase: torch.Tensor, length: torch.Tensor, x_c: torch.Tensor, y_c: torch.Tensor, duty: float, height: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Foot position on the semi-elliptical path (module docstring); all tensors the same shape.

    Args:
        phase: Leg phase φ in [0, 1).
        length: Step length l [m].
        x_c: Ellipse centre x [m] (leg frame).
        y_c: Ellipse centre y = stance-line height [m] (leg frame, y up).
        duty: Duty factor β.
        height: Swing apex height h [m].

    Returns:
        ``(x, y)`` [m] in the leg frame.
    """
    stance = phase < duty
    s_st = phase / duty
    s_sw = ((phase - duty) / (1.0 - duty)).clamp(0.0, 1.0)
    x = torch.where(stance, x_c + 0.5 * length - length * s_st, x_c - 0.5 * length * torch.cos(math.pi * s_sw))
    y = torch.where(stance, y_c, y_c + height * torch.sin(math.pi * s_sw))
    return x, y


class TrajectoryGenerator(nn.Module):
    """Action ``(N, 12)`` + global phase ``(N,)`` → crank joint targets ``(N, 8)`` through eq 16 and the IK.

    Args:
        geometry: Five-bar link lengths (:meth:`FiveBarGeometry.from_robot`).
        crank_angles_at_zero: Absolute (q1, q2) [rad] at joint angle 0 (the robot's ``crank_angles_at_zero``).
        nominal_foot: (x_0, y_0) [m], the foot at joint angle 0 in the leg frame.
        config: Trajectory parameters.
    """

    def __init__(
        self,
        geometry: FiveBarGeometry,
        crank_angles_at_zero: tuple[float, float],
        nominal_foot: tuple[float, float],
        config: TrajectoryConfig | None = None,
    ):
        super().__init__()
        cfg = config or TrajectoryConfig()
        self.l1, self.l2, self.l3, self.l4, self.l5 = geometry.as_tuple()
        self.q1_zero, self.q2_zero = float(crank_angles_at_zero[0]), float(crank_angles_at_zero[1])
        self.x0, self.y0 = float(nominal_foot[0]), float(nominal_foot[1])
        self.frequency, self.duty, self.height = float(cfg.frequency), float(cfg.duty_factor), float(cfg.swing_height)
        self.l_c, self.l_h = float(cfg.step_length_center), float(cfg.step_length_half_range)
        self.x_max, self.z_max = float(cfg.x_shift_max), float(cfg.z_shift_max)
        self.register_buffer("offsets", torch.tensor(TROT_PHASE_OFFSETS))

    def leg_phases(self, t: torch.Tensor) -> torch.Tensor:
        """``(N, 4)`` leg phases from the global phase ``t`` ``(N,)`` [cycles]."""
        return torch.remainder(t.unsqueeze(-1) + self.offsets, 1.0)

    def foot_targets(self, action: torch.Tensor, t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Foot targets ``(x, y)`` each ``(N, 4)`` [m] in the leg frames for ``action`` ``(N, 12)``."""
        a = action.clamp(-1.0, 1.0)
        length = self.l_c + self.l_h * a[:, 0:4]
        x_c = self.x0 + self.x_max * a[:, 4:8]
        y_c = self.y0 + self.z_max * a[:, 8:12]
        return foot_path(self.leg_phases(t), length, x_c, y_c, self.duty, self.height)

    def forward(self, action: torch.Tensor, t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Joint targets ``(N, 8)`` [rad] (LF rear, LF front, RF rear, …) and ``clamped`` ``(N, 4)`` bool."""
        x, y = self.foot_targets(action, t)
        q1, q2, clamped = inverse_kinematics(x, y, self.l1, self.l2, self.l3, self.l4, self.l5)
        joints = torch.stack([q1 - self.q1_zero, _wrap(q2 - self.q2_zero)], dim=-1)  # (N, 4, 2)
        return joints.reshape(joints.shape[0], 8), clamped


def _wrap(angle: torch.Tensor) -> torch.Tensor:
    return torch.remainder(angle + math.pi, 2.0 * math.pi) - math.pi
