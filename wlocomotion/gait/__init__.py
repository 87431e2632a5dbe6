"""Gait generation: CPG phase clock (Table 1 offsets) and contact schedules (tanh-smoothed and discrete)."""

from .contact import contact_schedule, discrete_contact_schedule, psi
from .cpg import GAIT_OFFSETS, GaitClock, leg_phases

__all__ = ["GAIT_OFFSETS", "GaitClock", "leg_phases", "psi", "contact_schedule", "discrete_contact_schedule"]
