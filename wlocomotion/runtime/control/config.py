"""Options and hook types of :class:`~wlocomotion.runtime.control.controller.Controller` (SI units)."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from ..io.messages import DriveMode
from ..sensing.attitude import AttitudeFilterConfig
from ..sensing.imu import Mpu6050Scale
from .deployment import DEFAULT_IMU_SCALE

__all__ = ["ControllerConfig", "EstimatorHook", "EstimatorInput", "Phase"]


class Phase(IntEnum):
    """Where the controller is (see the module docstring)."""

    WAITING = 0
    RAMP = 1
    STAND = 2
    POLICY = 3
    STOPPED = 4


@dataclass
class ControllerConfig:
    """Options of :class:`Controller` (SI units)."""

    ramp_s: float = 2.0
    """Start-up ramp from the measured pose to the default pose [s]."""
    settle_s: float = 1.0
    """Time the default pose is held after the ramp, before the policy starts [s] (the soft PD needs
    about a second to bring the body to rest; the policy was trained from a robot at rest)."""
    stand_only: bool = False
    """After the ramp, keep standing at the default pose; the policy never runs (bring-up)."""
    max_target_step: float = 0.2
    """Largest joint-target change per cycle [rad] (0.2 rad at 100 Hz = 20 rad/s)."""
    joint_lower: tuple[float, ...] | None = None
    """Lowest joint targets [rad]; ``None``: deploy.json's, else ``<ROBOTS_DIR>/<robot>/constants.py``."""
    joint_upper: tuple[float, ...] | None = None
    """Highest joint targets [rad]; as ``joint_lower``."""
    sensor_timeout_s: float = 0.03
    """A sensor stream silent this long → HOLD [s]."""
    limp_timeout_s: float = 0.5
    """Still silent this long → LIMP [s]."""
    startup_timeout_s: float = 2.0
    """No sensor data this long after the start → LIMP (stopped) [s]."""
    reject_repeated_stamps: bool = True
    """A JOINT_STATE or IMU_SAMPLE that repeats the time stamp of the previous one of its stream is not
    fresh data and does not feed the sensor watchdog: a driver (or IMU board) stuck re-sending its
    last sample stops the robot like a silent stream — HOLD after ``sensor_timeout_s`` (30 ms, 6
    frames at 200 Hz) of repeats, LIMP after ``limp_timeout_s``. Every sender stamps each sample with
    its free-running µs clock, so two samples with one stamp are the same sample; a single repeat
    (a retransmission) is tolerated while a fresh sample follows within the timeout."""
    reject_zero_imu: bool = True
    """An IMU_SAMPLE whose six raw readings (accelerometer and gyro) are all exactly 0 is not fresh
    data: an MPU6050 at rest reads ≈ 4096 counts of gravity (±8 g) plus noise on the accelerometer,
    so an all-zero sample is the IMU board sending a buffer it never read (I²C failure); such
    samples neither feed the attitude filter nor the watchdog, which stops the robot after
    ``sensor_timeout_s`` / ``limp_timeout_s`` of them (reason: "... all-zero IMU samples")."""
    accel_tilt_timeout_s: float = 1.0
    """The accelerometer's own tilt (low-passed, below) beyond ``tilt_limit_rad`` while the attitude
    filter reads a tilt within it, continuously this long → ``tilt_action`` [s]. Foot impacts and
    trotting push the accelerometer tilt past the limit for tens of milliseconds; a disagreement
    lasting 1 s is not motion but a filter that ignores its accelerometer (its gate rejects every
    reading of a mis-scaled or failing accelerometer, or a stuck gyro integrates a wrong angle), so
    the tilt stop could not be trusted."""
    accel_tilt_smoothing_s: float = 0.1
    """Time constant of the first-order low-pass on the accelerometer used for that check [s]."""
    stop_hold_s: float = 0.5
    """Safe stop after an error, a link failure, Ctrl-C or the end of a command-line run: HOLD at
    once, HOLD re-sent every cycle for this long, then LIMP [s] — the sensor watchdog's HOLD → LIMP
    sequence (``limp_timeout_s``); the joints brake and hold the pose before the motors are switched
    off. When the link cannot write, LIMP is tried at once (each write best-effort)."""
    tilt_limit_rad: float = 0.7
    """|roll| or |pitch| beyond this stops the robot [rad] (0.7 ≈ 40°)."""
    tilt_action: DriveMode = DriveMode.LIMP
    """Mode of a tilt stop."""
    fault_action: DriveMode = DriveMode.LIMP
    """Mode of a stop on a driver fault, an encoder out of range or a non-finite action."""
    gyro_calibration_s: float = 0.2
    """Still IMU samples collected before the ramp to calibrate the gyro bias and tilt [s] (0: none)."""
    velocity_cutoff_hz: float | None = 25.0
    """Cutoff of the joint-velocity low-pass [Hz] (:class:`JointVelocityEstimator`)."""
    use_driver_angles: bool = False
    """Use the angles the drivers send (if any) instead of converting the ADC counts."""
    max_command: tuple[float, float, float] = (2.0, 0.5, 1.0)
    """Largest |v_x| [m/s], |v_y| [m/s], |ω_z| [rad/s] the command setter accepts."""
    spin_s: float = 0.0005
    """Busy-wait before each cycle start (sleep/select until then) [s]."""
    attitude: AttitudeFilterConfig = field(
        default_factory=lambda: AttitudeFilterConfig(r_measure=math.radians(2.0) ** 2)
    )
    """Attitude filter noise model (R raised to (2°)² for a walking body)."""
    imu_scale: Mpu6050Scale = DEFAULT_IMU_SCALE
    """IMU full-scale ranges (must match the IMU board)."""
    log_path: str | None = None
    """Per-cycle log (``.npz`` or ``.jsonl``), or ``None``."""


@dataclass
class EstimatorInput:
    """What an estimator hook sees (arrays are copies)."""

    time_s: float
    """Seconds since the controller started."""
    observation: np.ndarray
    """``(obs_dim,)`` the policy input of this cycle."""
    joint_pos: np.ndarray
    joint_vel: np.ndarray
    base_ang_vel: np.ndarray
    projected_gravity: np.ndarray
    command: np.ndarray
    """``(3,)`` (v_x, v_y, ω_z)."""
    gait_params: np.ndarray
    """``(3,)`` (f, h_com, h_foot) in use."""


EstimatorHook = Callable[[EstimatorInput], Mapping[str, float] | None]
