"""MPU6050 raw register values ↔ SI units (and back, for simulating the IMU board).

Scale factors are those of the MPU-6000/MPU-6050 Product Specification (rev. 3.4, tables 6.1–6.2)
and Register Map (rev. 4.2, registers 27–28 and 65–66):

| Quantity      | Full-scale range (register field)                         | Sensitivity                         |
|---------------|-----------------------------------------------------------|-------------------------------------|
| accelerometer | ±2 / ±4 / ±8 / ±16 g (ACCEL_CONFIG.AFS_SEL = 0–3)          | 16384 / 8192 / 4096 / 2048 LSB/g    |
| gyroscope     | ±250 / ±500 / ±1000 / ±2000 °/s (GYRO_CONFIG.FS_SEL = 0–3) | 131 / 65.5 / 32.8 / 16.4 LSB/(°/s)  |
| temperature   | —                                                         | T [°C] = raw / 340 + 36.53          |

Axes are the chip's, assumed mounted with x forward, y left, z up (the base frame of the simulator);
at rest and level the accelerometer reads +1 g on z (it measures specific force, i.e. minus gravity).
Roll/pitch/yaw estimation from these readings is in :mod:`wlocomotion.runtime.sensing.attitude`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..io.messages import ImuSample

__all__ = [
    "ACCEL_LSB_PER_G",
    "GYRO_LSB_PER_DPS",
    "STANDARD_GRAVITY",
    "TEMP_LSB_PER_DEG_C",
    "TEMP_OFFSET_DEG_C",
    "ImuReading",
    "Mpu6050Scale",
]

STANDARD_GRAVITY = 9.80665
"""g_n [m/s²]; the MPU6050's "g" in LSB/g."""
ACCEL_LSB_PER_G = {2: 16384.0, 4: 8192.0, 8: 4096.0, 16: 2048.0}
"""Accelerometer sensitivity [LSB/g] per full-scale range [±g]."""
GYRO_LSB_PER_DPS = {250: 131.0, 500: 65.5, 1000: 32.8, 2000: 16.4}
"""Gyroscope sensitivity [LSB/(°/s)] per full-scale range [±°/s]."""
TEMP_LSB_PER_DEG_C = 340.0
"""Temperature sensitivity [LSB/°C]."""
TEMP_OFFSET_DEG_C = 36.53
"""Temperature at raw value 0 [°C]."""

_INT16_MIN, _INT16_MAX = -32768, 32767


def _to_int16(values: np.ndarray, name: str) -> np.ndarray:
    if not np.all(np.isfinite(values)):
        raise ValueError(f"{name} has non-finite values: {values}")
    return np.clip(np.rint(values), _INT16_MIN, _INT16_MAX).astype(np.int16)


@dataclass(frozen=True, eq=False)
class ImuReading:
    """One IMU sample in SI units."""

    timestamp_us: int
    """IMU board clock [µs] (uint32, wraps)."""
    accel: np.ndarray
    """``(3,)`` specific force [m/s²], IMU axes."""
    gyro: np.ndarray
    """``(3,)`` angular velocity [rad/s], IMU axes (still containing the gyro's bias)."""
    temperature: float
    """Die temperature [°C]."""


@dataclass(frozen=True)
class Mpu6050Scale:
    """Conversion of MPU6050 register values, for the configured full-scale ranges.

    Every conversion is vectorised: raw inputs ``(..., 3)`` for accel/gyro, any shape for temperature.
    The inverse conversions round to the nearest count and saturate at the int16 limits, as the chip does.
    """

    accel_range_g: int = 2
    """Accelerometer full-scale range [±g]: 2, 4, 8 or 16 (ACCEL_CONFIG.AFS_SEL 0–3)."""
    gyro_range_dps: int = 250
    """Gyroscope full-scale range [±°/s]: 250, 500, 1000 or 2000 (GYRO_CONFIG.FS_SEL 0–3)."""
    gravity: float = STANDARD_GRAVITY
    """Value of 1 g [m/s²]."""

    def __post_init__(self):
        if self.accel_range_g not in ACCEL_LSB_PER_G:
            raise ValueError(f"accel_range_g={self.accel_range_g} must be one of {sorted(ACCEL_LSB_PER_G)}")
        if self.gyro_range_dps not in GYRO_LSB_PER_DPS:
            raise ValueError(f"gyro_range_dps={self.gyro_range_dps} must be one of {sorted(GYRO_LSB_PER_DPS)}")
        if not (math.isfinite(self.gravity) and self.gravity > 0):
            raise ValueError(f"gravity={self.gravity} must be a positive number of m/s²")

    @property
    def accel_lsb_per_g(self) -> float:
        """Accelerometer sensitivity [LSB/g]."""
        return ACCEL_LSB_PER_G[self.accel_range_g]

    @property
    def gyro_lsb_per_dps(self) -> float:
        """Gyroscope sensitivity [LSB/(°/s)]."""
        return GYRO_LSB_PER_DPS[self.gyro_range_dps]

    @property
    def accel_scale(self) -> float:
        """One accelerometer count [m/s²]."""
        return self.gravity / self.accel_lsb_per_g

    @property
    def gyro_scale(self) -> float:
        """One gyroscope count [rad/s]."""
        return math.radians(1.0 / self.gyro_lsb_per_dps)

    # --- raw → SI --------------------------------------------------------------------------------
    def accel_to_si(self, raw) -> np.ndarray:
        """``(..., 3)`` raw accelerometer counts → specific force [m/s²] (float64)."""
        return np.asarray(raw, dtype=np.float64) * self.accel_scale

    def gyro_to_si(self, raw) -> np.ndarray:
        """``(..., 3)`` raw gyroscope counts → angular velocity [rad/s] (float64)."""
        return np.asarray(raw, dtype=np.float64) * self.gyro_scale

    @staticmethod
    def temperature_to_celsius(raw):
        """Raw temperature counts → °C (``raw / 340 + 36.53``); float for a scalar, array otherwise."""
        out = np.asarray(raw, dtype=np.float64) / TEMP_LSB_PER_DEG_C + TEMP_OFFSET_DEG_C
        return float(out) if out.ndim == 0 else out

    def convert(self, sample: ImuSample) -> ImuReading:
        """An IMU_SAMPLE message in SI units."""
        return ImuReading(
            sample.timestamp_us,
            self.accel_to_si(sample.accel),
            self.gyro_to_si(sample.gyro),
            self.temperature_to_celsius(sample.temperature),
        )

    # --- SI → raw (simulating the chip) ----------------------------------------------------------
    def accel_to_raw(self, accel) -> np.ndarray:
        """``(..., 3)`` specific force [m/s²] → int16 counts (rounded, saturated at the range)."""
        return _to_int16(np.asarray(accel, dtype=np.float64) / self.accel_scale, "accel")

    def gyro_to_raw(self, gyro) -> np.ndarray:
        """``(..., 3)`` angular velocity [rad/s] → int16 counts (rounded, saturated at the range)."""
        return _to_int16(np.asarray(gyro, dtype=np.float64) / self.gyro_scale, "gyro")

    @staticmethod
    def celsius_to_raw(celsius) -> np.ndarray:
        """Temperature [°C] → int16 counts."""
        return _to_int16(
            (np.asarray(celsius, dtype=np.float64) - TEMP_OFFSET_DEG_C) * TEMP_LSB_PER_DEG_C, "temperature"
        )

    def make_sample(self, timestamp_us: int, accel, gyro, temperature: float = 25.0, *, seq: int = 0) -> ImuSample:
        """The IMU_SAMPLE message a chip with this configuration would send.

        Args:
            timestamp_us: Board clock [µs] (taken modulo 2**32).
            accel: ``(3,)`` specific force [m/s²].
            gyro: ``(3,)`` angular velocity [rad/s].
            temperature: Die temperature [°C].
            seq: Frame sequence number.
        """
        return ImuSample(
            int(timestamp_us) & 0xFFFFFFFF,
            tuple(int(v) for v in self.accel_to_raw(accel)),
            tuple(int(v) for v in self.gyro_to_raw(gyro)),
            int(self.celsius_to_raw(temperature)),
            seq=seq,
        )
