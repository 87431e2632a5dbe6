"""``SensorState``: what the controller knows about the robot, updated frame by frame.

- JOINT_STATE → joint angles (ADC counts through the :class:`~wlocomotion.runtime.sensing.sensors.EncoderCalibration`,
  or the drivers' own angles) → :class:`~wlocomotion.runtime.sensing.observation.JointVelocityEstimator`.
  A reading with the wrong joint count or outside the calibration's valid ADC range is rejected
  (the caller stops the robot).
- IMU_SAMPLE → SI units (:class:`~wlocomotion.runtime.sensing.imu.Mpu6050Scale`) → the
  :class:`~wlocomotion.runtime.sensing.attitude.AttitudeKalmanFilter` with Δt from the IMU time stamps
  (capped at 50 ms after lost frames). The first ``gyro_calibration_s`` of samples (by time stamp)
  are only collected; then :meth:`AttitudeKalmanFilter.calibrate_still` sets roll, pitch and the
  three gyro biases from their means, so the robot must be still while the controller starts.
  The accelerometer also feeds a first-order low-pass (:attr:`SensorState.accel_tilt`): the tilt the
  accelerometer alone reports, which the controller compares with the filter's.
"""

from __future__ import annotations

import math

import numpy as np

from ..io.messages import ImuSample, JointState
from ..io.protocol import elapsed_us
from .attitude import AttitudeFilterConfig, AttitudeKalmanFilter, accel_tilt
from .imu import Mpu6050Scale
from .observation import JointVelocityEstimator
from .sensors import EncoderCalibration

__all__ = ["SensorState"]

_MAX_IMU_DT = 0.05
"""Longest Δt [s] integrated in one attitude update (longer gaps are lost frames)."""


class SensorState:
    """Joint and attitude state from the sensor streams (see the module docstring).

    Args:
        calibration: Encoder calibration, in the bundle's joint order.
        imu_scale: IMU full-scale ranges.
        attitude: Attitude filter noise model.
        velocity_cutoff_hz: Joint-velocity low-pass cutoff [Hz] (``None``: raw finite difference).
        gyro_calibration_s: Still time used to calibrate the IMU before filtering [s] (0: none).
        use_driver_angles: Prefer the angles in JOINT_STATE (when sent) to converting the ADC counts.
        accel_smoothing_s: Time constant of the accelerometer low-pass behind :attr:`accel_tilt` [s].
    """

    def __init__(
        self,
        calibration: EncoderCalibration,
        imu_scale: Mpu6050Scale,
        attitude: AttitudeFilterConfig,
        *,
        velocity_cutoff_hz: float | None = 25.0,
        gyro_calibration_s: float = 0.2,
        use_driver_angles: bool = False,
        accel_smoothing_s: float = 0.1,
    ):
        self.calibration, self.imu_scale = calibration, imu_scale
        self.attitude = AttitudeKalmanFilter(attitude)
        """Roll/pitch/yaw filter (its ``projected_gravity`` and ``angular_velocity`` feed the policy)."""
        self.velocity = JointVelocityEstimator(calibration.num_joints, cutoff_hz=velocity_cutoff_hz)
        """Joint-velocity estimator (its ``velocity`` feeds the policy)."""
        self.joint_pos: np.ndarray | None = None
        """``(N,)`` latest joint angles [rad] (``None`` before the first JOINT_STATE)."""
        self.gyro_calibration_s = float(gyro_calibration_s)
        self.use_driver_angles = bool(use_driver_angles)
        self.calibrated = self.gyro_calibration_s <= 0
        """Whether the IMU calibration is done (the attitude is valid)."""
        if not (math.isfinite(accel_smoothing_s) and accel_smoothing_s > 0):
            raise ValueError(f"accel_smoothing_s={accel_smoothing_s} must be > 0 s")
        self.accel_smoothing_s = float(accel_smoothing_s)
        self.accel_lowpass: np.ndarray | None = None
        """``(3,)`` low-passed specific force [m/s²] (``None`` before the first IMU sample)."""
        self._imu_stamp: int | None = None
        self._samples: list[tuple[np.ndarray, np.ndarray, int]] = []

    def on_joint_state(self, msg: JointState) -> str | None:
        """Take one JOINT_STATE; returns why it was rejected, or ``None``."""
        names = self.calibration.joint_names
        if len(msg.adc) != len(names):
            return f"JOINT_STATE has {len(msg.adc)} joints, expected {len(names)}"
        ok = self.calibration.adc_in_range(np.asarray(msg.adc))
        if not ok.all():
            i = int(np.flatnonzero(~ok)[0])
            return f"encoder out of range: {names[i]} adc={msg.adc[i]}"
        if self.use_driver_angles and msg.angles is not None:
            q = np.asarray(msg.angles, dtype=np.float64)
        else:
            q = self.calibration.adc_to_angle(msg.adc)
        self.joint_pos = q
        self.velocity.update(q, msg.timestamp_us)
        return None

    @property
    def accel_tilt(self) -> tuple[float, float]:
        """(roll, pitch) [rad] of the low-passed accelerometer alone (NaN before the first sample)."""
        if self.accel_lowpass is None:
            return math.nan, math.nan
        roll, pitch = accel_tilt(self.accel_lowpass)
        return float(roll), float(pitch)

    def on_imu(self, msg: ImuSample) -> str | None:
        """Take one IMU_SAMPLE; returns a note when it completed the calibration, else ``None``."""
        reading = self.imu_scale.convert(msg)
        dt = 0.0 if self._imu_stamp is None else min(elapsed_us(msg.timestamp_us, self._imu_stamp) * 1e-6, _MAX_IMU_DT)
        self._imu_stamp = msg.timestamp_us
        if self.accel_lowpass is None:
            self.accel_lowpass = reading.accel.copy()
        else:
            self.accel_lowpass += (1.0 - math.exp(-dt / self.accel_smoothing_s)) * (reading.accel - self.accel_lowpass)
        if self.calibrated:
            self.attitude.update(reading.accel, reading.gyro, dt)
            return None
        self._samples.append((reading.accel, reading.gyro, msg.timestamp_us))
        if elapsed_us(self._samples[-1][2], self._samples[0][2]) * 1e-6 < self.gyro_calibration_s:
            return None
        self.attitude.calibrate_still(np.array([s[0] for s in self._samples]), np.array([s[1] for s in self._samples]))
        self.calibrated = True
        return (
            f"{len(self._samples)} IMU samples, gyro bias {np.round(self.attitude.gyro_bias, 5).tolist()} rad/s, "
            f"roll/pitch {np.round(self.attitude.attitude[:2], 4).tolist()} rad"
        )
