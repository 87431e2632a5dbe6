"""Joint encoders: potentiometer ADC counts ↔ joint angles, with a per-joint calibration.

Each joint's potentiometer is read by its STM32 driver's ADC. The potentiometer angle is
(thesis) ``p = travel · R / R_max``, ``R`` the ADC count, ``R_max`` the ADC full scale and ``travel``
the potentiometer's electrical travel (360° in the thesis). The joint angle is

    q = sign · (p − offset)

with ``sign`` = ±1 (direction of the pot relative to the joint axis) and ``offset`` the potentiometer
angle at joint zero [rad]. The inverse, for simulating the drivers, is
``R = round(R_max · (sign · q + offset) / travel)``, clipped to ``[0, R_max]``. No unwrapping is done:
each joint's range of motion must stay inside one travel of its potentiometer.
IMU conversions live in :mod:`wlocomotion.runtime.sensing.imu`.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

__all__ = ["EncoderCalibration"]


def _per_joint(name: str, values, n: int, dtype) -> tuple:
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name} has shape {arr.shape}, expected ({n},) (one per joint)")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}={arr.tolist()} has non-finite values")
    return tuple(dtype(v) for v in arr)


@dataclass(frozen=True)
class EncoderCalibration:
    """Potentiometer calibration of all joints (JSON-serialisable); per-joint fields are in joint order.

    Scalars given for a per-joint field are broadcast to every joint.
    """

    joint_names: tuple[str, ...]
    """Joint names, in the order of the JOINT_STATE ADC counts."""
    offset: tuple[float, ...] | float = 0.0
    """Potentiometer angle ``p`` at joint angle zero [rad]."""
    sign: tuple[int, ...] | int = 1
    """+1 if the joint angle grows with the ADC count, −1 if it shrinks."""
    adc_full_scale: tuple[int, ...] | int = 4095
    """``R_max``: the ADC count at the end of the potentiometer's travel (4095 for 12 bits)."""
    travel_deg: tuple[float, ...] | float = 360.0
    """Electrical travel of the potentiometer over ``0 … R_max`` [deg]."""
    adc_valid_min: tuple[int, ...] | int = 0
    """Readings below this mean a fault (shorted pot, broken wiper) [counts]."""
    adc_valid_max: tuple[int, ...] | int | None = None
    """Readings above this mean a fault [counts]; ``None`` means ``adc_full_scale``."""
    notes: str = field(default="", compare=False)
    """Free text: who calibrated, when, how."""

    def __post_init__(self):
        names = tuple(str(n) for n in self.joint_names)
        n = len(names)
        if n == 0 or len(set(names)) != n:
            raise ValueError(f"joint_names={names} must be non-empty and unique")
        object.__setattr__(self, "joint_names", names)
        set_ = object.__setattr__
        set_(self, "offset", _per_joint("offset", self.offset, n, float))
        set_(self, "travel_deg", _per_joint("travel_deg", self.travel_deg, n, float))
        for name, dtype in (("sign", int), ("adc_full_scale", int), ("adc_valid_min", int)):
            raw = getattr(self, name)
            vals = _per_joint(name, raw, n, float)
            if any(v != round(v) for v in vals):
                raise ValueError(f"{name}={list(vals)} must be integers")
            set_(self, name, tuple(dtype(v) for v in vals))
        if self.adc_valid_max is None:
            set_(self, "adc_valid_max", self.adc_full_scale)
        else:
            vals = _per_joint("adc_valid_max", self.adc_valid_max, n, float)
            if any(v != round(v) for v in vals):
                raise ValueError(f"adc_valid_max={list(vals)} must be integers")
            set_(self, "adc_valid_max", tuple(int(v) for v in vals))
        for i, name in enumerate(names):
            if self.sign[i] not in (-1, 1):
                raise ValueError(f"sign[{i}]={self.sign[i]} (joint {name!r}) must be +1 or -1")
            if not 0 < self.adc_full_scale[i] <= 0xFFFF:
                raise ValueError(f"adc_full_scale[{i}]={self.adc_full_scale[i]} (joint {name!r}) must be in 1…65535")
            if not 0 < self.travel_deg[i] <= 3600:
                raise ValueError(f"travel_deg[{i}]={self.travel_deg[i]} (joint {name!r}) must be in (0, 3600]")
            if not 0 <= self.adc_valid_min[i] <= self.adc_valid_max[i] <= self.adc_full_scale[i]:
                raise ValueError(
                    f"joint {name!r}: need 0 <= adc_valid_min ({self.adc_valid_min[i]}) <= "
                    f"adc_valid_max ({self.adc_valid_max[i]}) <= adc_full_scale "
                    f"({self.adc_full_scale[i]})"
                )

    # --- arrays ----------------------------------------------------------------------------------
    @property
    def num_joints(self) -> int:
        """Number of joints."""
        return len(self.joint_names)

    def _arrays(self):
        return (
            np.asarray(self.offset),
            np.asarray(self.sign, dtype=np.float64),
            np.asarray(self.adc_full_scale, dtype=np.float64),
            np.radians(np.asarray(self.travel_deg)),
        )

    def _check_last_dim(self, name: str, arr: np.ndarray) -> None:
        if arr.ndim == 0 or arr.shape[-1] != self.num_joints:
            raise ValueError(f"{name} has shape {arr.shape}; the last axis must be the {self.num_joints} joints")

    # --- conversions -----------------------------------------------------------------------------
    def adc_to_angle(self, adc) -> np.ndarray:
        """ADC counts → joint angles.

        Args:
            adc: ``(..., num_joints)`` ADC counts (any numeric dtype; fractional counts allowed).

        Returns:
            ``(..., num_joints)`` float64 joint angles [rad].
        """
        adc = np.asarray(adc, dtype=np.float64)
        self._check_last_dim("adc", adc)
        offset, sign, full_scale, travel = self._arrays()
        return sign * (travel * adc / full_scale - offset)

    def angle_to_adc(self, angle, *, clip: bool = True) -> np.ndarray:
        """Joint angles → the ADC counts a driver would read (for simulating the drivers).

        Args:
            angle: ``(..., num_joints)`` joint angles [rad].
            clip: Clip to ``[0, adc_full_scale]`` (a real ADC saturates); if False, out-of-range
                angles raise ``ValueError``.

        Returns:
            ``(..., num_joints)`` uint16 counts, rounded to nearest.
        """
        angle = np.asarray(angle, dtype=np.float64)
        self._check_last_dim("angle", angle)
        if not np.all(np.isfinite(angle)):
            raise ValueError(f"angle has non-finite values: {angle}")
        offset, sign, full_scale, travel = self._arrays()
        counts = np.rint(full_scale * (sign * angle + offset) / travel)
        if not clip and np.any((counts < 0) | (counts > full_scale)):
            bad = np.argwhere((counts < 0) | (counts > full_scale))[0]
            raise ValueError(
                f"angle{tuple(int(b) for b in bad)}={angle[tuple(bad)]} rad is outside the "
                f"potentiometer's travel (would read {counts[tuple(bad)]:.0f} counts)"
            )
        return np.clip(counts, 0, full_scale).astype(np.uint16)

    def adc_in_range(self, adc) -> np.ndarray:
        """``(..., num_joints)`` bool: readings inside ``[adc_valid_min, adc_valid_max]``."""
        adc = np.asarray(adc)
        self._check_last_dim("adc", adc)
        return (adc >= np.asarray(self.adc_valid_min)) & (adc <= np.asarray(self.adc_valid_max))

    @property
    def resolution(self) -> np.ndarray:
        """``(num_joints,)`` joint angle per ADC count [rad]."""
        _, _, full_scale, travel = self._arrays()
        return travel / full_scale

    def with_zero_at(self, adc, angle=0.0) -> EncoderCalibration:
        """A copy whose offsets make the reading ``adc`` mean joint angles ``angle``.

        Put the robot in a known pose (e.g. a calibration jig), read the counts, call this.

        Args:
            adc: ``(num_joints,)`` or ``(samples, num_joints)`` counts at the known pose (averaged).
            angle: ``(num_joints,)`` joint angles of that pose [rad] (scalar: same for all).
        """
        adc = np.asarray(adc, dtype=np.float64)
        self._check_last_dim("adc", adc)
        adc = adc.reshape(-1, self.num_joints).mean(axis=0)
        angle = np.broadcast_to(np.asarray(angle, dtype=np.float64), (self.num_joints,))
        _, sign, full_scale, travel = self._arrays()
        offset = travel * adc / full_scale - sign * angle
        return replace(self, offset=tuple(float(o) for o in offset))

    # --- serialisation ---------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """Plain JSON-compatible dict (lists for per-joint fields)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict) -> EncoderCalibration:
        """Inverse of :meth:`to_dict`; unknown keys are an error (catches typos in hand-edited files)."""
        known = set(cls.__dataclass_fields__)
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown calibration keys {sorted(unknown)}; known: {sorted(known)}")
        return cls(**data)

    def save(self, path: str | Path) -> Path:
        """Write the calibration as JSON; returns the path."""
        path = Path(path)
        path.write_text(json.dumps(self.to_dict(), indent=2) + "\n")
        return path

    @classmethod
    def load(cls, path: str | Path) -> EncoderCalibration:
        """Read a calibration written by :meth:`save`."""
        return cls.from_dict(json.loads(Path(path).read_text()))

    @classmethod
    def uniform(cls, joint_names, *, adc_full_scale: int = 4095, travel_deg: float = 360.0) -> EncoderCalibration:
        """All joints alike, zero offset, sign +1 (a starting point before calibrating)."""
        return cls(tuple(joint_names), adc_full_scale=adc_full_scale, travel_deg=travel_deg)
