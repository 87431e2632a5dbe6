"""Roll/pitch/yaw from the IMU: a Kalman filter per tilt axis, yaw by integrating the gyro.

Conventions: body axes x forward, y left, z up; Z-Y-X (yaw ψ, pitch θ, roll φ) Euler angles,
body-to-world rotation ``R = Rz(ψ) Ry(θ) Rx(φ)``; world z up. The accelerometer measures specific
force, which at rest is ``f = g · (−sin θ, sin φ cos θ, cos φ cos θ)``, so

    φ_acc = atan2(f_y, f_z),    θ_acc = atan2(−f_x, √(f_y² + f_z²)).

**Model.** Each tilt axis ``a ∈ {roll, pitch}`` has the classic two-state filter (angle ``α`` [rad],
gyro bias ``b`` [rad/s]) with the gyro as the process input and ``α_acc`` as the measurement:

    predict   α ← α + Δt · α̇(ω − b),     b ← b,       P ← F P Fᵀ + diag(Q_angle, Q_bias) · Δt
    update    y = wrap(α_acc − α),  S = P₀₀ + R,  K = P[:, 0] / S,  (α, b) += K y,  P ← (I − K H) P

with the exact Euler-rate kinematics (not the small-angle ``α̇ = ω``) for the prediction, using the
bias-corrected body rates ``(p, q, r) = ω − (b_x, b_y, b_z)``:

    φ̇ = p + (q sin φ + r cos φ) tan θ,    θ̇ = q cos φ − r sin φ,    ψ̇ = (q sin φ + r cos φ) / cos θ.

The roll filter's bias is the x-gyro bias (``∂φ̇/∂b_x = −1``: ``F = [[1, −Δt], [0, 1]]``), the pitch
filter's the y-gyro bias (``∂θ̇/∂b_y = −cos φ``: ``F = [[1, −Δt cos φ], [0, 1]]``). The two filters are
decoupled: the cross terms (one axis's bias in the other's rate, ∝ sin φ tan θ, and the angle
Jacobian ``∂α̇/∂α``, ∝ Δt·rate) are kept in the state prediction but left out of the covariance,
which is accurate for the moderate tilts of a walking robot. ``tan θ`` and ``1/cos θ`` are evaluated
with ``|θ|`` clamped to ``max_pitch`` (the Z-Y-X angles are singular at ±90°). The roll measurement's
variance grows as ``R / cos² θ`` (its lever ``√(f_y² + f_z²)`` shrinks); an accelerometer reading far
from 1 g (impacts, free fall) is not used as a measurement (``accel_gate``).

Noise parameters are continuous-time spectral densities (multiplied by Δt), as in the widely used
TKJ Electronics filter; the defaults are its values (0.001 deg²/s, 0.003 deg²/s³, 0.03 deg²)
converted to radians. For a walking robot, raise ``r_measure`` (its body accelerations corrupt
``α_acc``): e.g. (2°)² ≈ 1.2e-3 rad².

**Yaw** integrates ``ψ̇`` from the bias-corrected rates; the z-gyro bias is not observable from the
accelerometer, so it is taken from :meth:`AttitudeKalmanFilter.calibrate_still` (or given). Without a
magnetometer, yaw drifts at the rate of the residual z-bias error (and gyro scale errors), unboundedly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .imu import STANDARD_GRAVITY

__all__ = [
    "Attitude",
    "AttitudeFilterConfig",
    "AttitudeKalmanFilter",
    "accel_tilt",
    "body_rates_from_euler_rates",
    "euler_rates_from_body_rates",
    "specific_force_at_rest",
]

_DEG2 = (math.pi / 180.0) ** 2


class Attitude(NamedTuple):
    """Euler angles [rad] (Z-Y-X): roll about x, pitch about y, yaw about z, yaw in (−π, π]."""

    roll: float
    pitch: float
    yaw: float


@dataclass(frozen=True)
class AttitudeFilterConfig:
    """Noise model and options of :class:`AttitudeKalmanFilter`."""

    q_angle: float = 0.001 * _DEG2
    """Q_angle: angle random-walk spectral density of the gyro-integrated angle [rad²/s]."""
    q_bias: float = 0.003 * _DEG2
    """Q_bias: gyro-bias random-walk spectral density [(rad/s)²/s]."""
    r_measure: float = 0.03 * _DEG2
    """R_measure: variance of the accelerometer-derived angle [rad²]."""
    initial_angle_std: float = math.radians(5.0)
    """Prior standard deviation of roll and pitch when initialised from one accelerometer reading [rad]."""
    initial_bias_std: float = math.radians(3.0)
    """Prior standard deviation of the x/y gyro biases [rad/s] (MPU6050 zero-rate offset: up to ±20 °/s)."""
    accel_gate: float | None = 0.5
    """Skip the measurement when ``| |f| / g − 1 |`` exceeds this (``None``: never skip)."""
    max_pitch: float = math.radians(85.0)
    """``|θ|`` clamp for ``tan θ`` and ``1/cos θ`` in the kinematics [rad]."""
    gravity: float = STANDARD_GRAVITY
    """Gravity magnitude [m/s²] (for the gate)."""

    def __post_init__(self):
        for name in ("q_angle", "q_bias", "r_measure", "initial_angle_std", "initial_bias_std", "gravity"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0) or (name in ("r_measure", "gravity") and value == 0):
                raise ValueError(
                    f"{name}={value} must be finite and {'> 0' if name in ('r_measure', 'gravity') else '>= 0'}"
                )
        if self.accel_gate is not None and not (math.isfinite(self.accel_gate) and self.accel_gate > 0):
            raise ValueError(f"accel_gate={self.accel_gate} must be > 0 or None")
        if not 0 < self.max_pitch < math.pi / 2:
            raise ValueError(f"max_pitch={self.max_pitch} rad must be in (0, π/2)")


def _wrap(angle: float) -> float:
    """Angle wrapped to (−π, π]."""
    wrapped = math.remainder(angle, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def accel_tilt(accel) -> tuple[np.ndarray, np.ndarray]:
    """Roll and pitch [rad] from specific force ``(..., 3)`` (valid at rest or steady motion)."""
    f = np.asarray(accel, dtype=np.float64)
    return np.arctan2(f[..., 1], f[..., 2]), np.arctan2(-f[..., 0], np.hypot(f[..., 1], f[..., 2]))


def specific_force_at_rest(roll, pitch, gravity: float = STANDARD_GRAVITY) -> np.ndarray:
    """``(..., 3)`` accelerometer reading [m/s²] of a body at rest with this roll and pitch [rad]."""
    roll, pitch = np.asarray(roll, dtype=np.float64), np.asarray(pitch, dtype=np.float64)
    return gravity * np.stack([-np.sin(pitch), np.sin(roll) * np.cos(pitch), np.cos(roll) * np.cos(pitch)], -1)


def body_rates_from_euler_rates(roll, pitch, euler_rates) -> np.ndarray:
    """``(..., 3)`` body angular velocity (p, q, r) [rad/s] from Z-Y-X Euler rates (φ̇, θ̇, ψ̇) [rad/s]."""
    roll, pitch = np.asarray(roll, dtype=np.float64), np.asarray(pitch, dtype=np.float64)
    d = np.asarray(euler_rates, dtype=np.float64)
    sr, cr, sp, cp = np.sin(roll), np.cos(roll), np.sin(pitch), np.cos(pitch)
    return np.stack(
        [d[..., 0] - d[..., 2] * sp, d[..., 1] * cr + d[..., 2] * sr * cp, -d[..., 1] * sr + d[..., 2] * cr * cp], -1
    )


def euler_rates_from_body_rates(roll, pitch, body_rates) -> np.ndarray:
    """``(..., 3)`` Z-Y-X Euler rates (φ̇, θ̇, ψ̇) [rad/s] from body rates (p, q, r) [rad/s] (|θ| < 90°)."""
    roll, pitch = np.asarray(roll, dtype=np.float64), np.asarray(pitch, dtype=np.float64)
    w = np.asarray(body_rates, dtype=np.float64)
    sr, cr, cp, tp = np.sin(roll), np.cos(roll), np.cos(pitch), np.tan(pitch)
    s = w[..., 1] * sr + w[..., 2] * cr
    return np.stack([w[..., 0] + s * tp, w[..., 1] * cr - w[..., 2] * sr, s / cp], -1)


class AttitudeKalmanFilter:
    """Roll/pitch Kalman filters with gyro-bias estimation, plus integrated yaw (model: module docstring).

    Call :meth:`update` once per IMU sample with SI readings (see :class:`~wlocomotion.runtime.sensing.imu.Mpu6050Scale`).
    Plain Python floats inside: a step costs a few microseconds, no allocation.

    Args:
        config: Noise model and options.
    """

    def __init__(self, config: AttitudeFilterConfig | None = None):
        self.config = config or AttitudeFilterConfig()
        self.reset()

    def reset(
        self, roll: float | None = None, pitch: float | None = None, yaw: float = 0.0, gyro_bias=(0.0, 0.0, 0.0)
    ) -> None:
        """Restart. With ``roll``/``pitch`` None, the next :meth:`update` initialises them from its accelerometer.

        Args:
            roll: Initial roll [rad], or None.
            pitch: Initial pitch [rad], or None.
            yaw: Initial yaw [rad].
            gyro_bias: ``(3,)`` initial gyro bias estimate [rad/s]; its z part is used for yaw.
        """
        c = self.config
        bias = [float(b) for b in np.asarray(gyro_bias, dtype=np.float64).reshape(3)]
        self._roll = 0.0 if roll is None else float(roll)
        self._pitch = 0.0 if pitch is None else float(pitch)
        self._yaw = _wrap(float(yaw))
        self._bias = bias
        self._rates = (0.0, 0.0, 0.0)
        angle_var, bias_var = c.initial_angle_std**2, c.initial_bias_std**2
        self._p_roll = [angle_var, 0.0, bias_var]  # P00, P01 (= P10), P11
        self._p_pitch = [angle_var, 0.0, bias_var]
        self.initialized = roll is not None and pitch is not None
        """Whether roll and pitch have been set (by ``reset`` or the first accelerometer reading)."""
        self.update_count = 0
        """Calls of :meth:`update`."""
        self.rejected_measurement_count = 0
        """Accelerometer readings skipped by the gate."""

    def calibrate_still(self, accel, gyro) -> None:
        """Initialise from samples taken while the robot stands still: tilt from the mean accelerometer
        reading, all three gyro biases from the mean gyro reading (yaw is set to 0).

        Args:
            accel: ``(samples, 3)`` specific force [m/s²].
            gyro: ``(samples, 3)`` angular velocity [rad/s].
        """
        accel, gyro = np.asarray(accel, dtype=np.float64), np.asarray(gyro, dtype=np.float64)
        if accel.ndim != 2 or accel.shape[1] != 3 or gyro.shape != accel.shape or len(accel) == 0:
            raise ValueError(f"accel {accel.shape} and gyro {gyro.shape} must both be (samples, 3), samples >= 1")
        if not (np.all(np.isfinite(accel)) and np.all(np.isfinite(gyro))):
            raise ValueError("calibration samples contain non-finite values")
        roll, pitch = accel_tilt(accel.mean(axis=0))
        self.reset(float(roll), float(pitch), 0.0, gyro.mean(axis=0))
        n = len(gyro)
        bias_var = gyro[:, :2].var(axis=0) / n if n > 1 else np.full(2, self.config.initial_bias_std**2)
        self._p_roll = [self.config.r_measure / n, 0.0, max(float(bias_var[0]), 1e-12)]
        self._p_pitch = [self.config.r_measure / n, 0.0, max(float(bias_var[1]), 1e-12)]

    # --- estimates -------------------------------------------------------------------------------
    @property
    def attitude(self) -> Attitude:
        """Current (roll, pitch, yaw) [rad]."""
        return Attitude(self._roll, self._pitch, self._yaw)

    @property
    def gyro_bias(self) -> np.ndarray:
        """``(3,)`` gyro bias estimate [rad/s] (x, y estimated; z as calibrated)."""
        return np.array(self._bias)

    @property
    def angular_velocity(self) -> np.ndarray:
        """``(3,)`` bias-corrected body rates of the last update [rad/s] (the policy's ``base_ang_vel``)."""
        return np.array(self._rates)

    @property
    def projected_gravity(self) -> np.ndarray:
        """``(3,)`` unit gravity direction in the body frame (level: (0, 0, −1)), as in the simulator."""
        sr, cr = math.sin(self._roll), math.cos(self._roll)
        sp, cp = math.sin(self._pitch), math.cos(self._pitch)
        return np.array([sp, -sr * cp, -cr * cp])

    @property
    def covariance(self) -> np.ndarray:
        """``(2, 2, 2)``: the (angle, bias) covariance of the roll filter, then of the pitch filter."""
        return np.array([[[p[0], p[1]], [p[1], p[2]]] for p in (self._p_roll, self._p_pitch)])

    # --- filter ----------------------------------------------------------------------------------
    def update(self, accel, gyro, dt: float) -> Attitude:
        """Advance by ``dt`` with a gyro reading, then correct with an accelerometer reading.

        Args:
            accel: ``(3,)`` specific force [m/s²], body axes.
            gyro: ``(3,)`` angular velocity [rad/s], body axes (raw, bias included).
            dt: Time since the previous update [s] (≥ 0; from the IMU timestamps).

        Returns:
            The new (roll, pitch, yaw) [rad].
        """
        c = self.config
        dt = float(dt)
        if not (math.isfinite(dt) and dt >= 0):
            raise ValueError(f"dt={dt} must be finite and >= 0")
        fx, fy, fz = (float(v) for v in accel)
        wx, wy, wz = (float(v) for v in gyro)
        if not all(map(math.isfinite, (fx, fy, fz, wx, wy, wz))):
            raise ValueError(f"non-finite IMU reading: accel={tuple(accel)}, gyro={tuple(gyro)}")
        self.update_count += 1
        norm = math.sqrt(fx * fx + fy * fy + fz * fz)
        usable = norm > 0 and (c.accel_gate is None or abs(norm / c.gravity - 1.0) <= c.accel_gate)
        roll_acc = math.atan2(fy, fz)
        pitch_acc = math.atan2(-fx, math.hypot(fy, fz))
        if not self.initialized:
            if not usable:
                self.rejected_measurement_count += 1
                return self.attitude
            self._roll, self._pitch, self.initialized = roll_acc, pitch_acc, True

        # predict with the exact Z-Y-X kinematics
        bx, by, bz = self._bias
        p, q, r = wx - bx, wy - by, wz - bz
        self._rates = (p, q, r)
        sr, cr = math.sin(self._roll), math.cos(self._roll)
        pitch_c = min(max(self._pitch, -c.max_pitch), c.max_pitch)
        cp, tp = math.cos(pitch_c), math.tan(pitch_c)
        s = q * sr + r * cr
        self._roll = _wrap(self._roll + dt * (p + s * tp))
        self._pitch = self._pitch + dt * (q * cr - r * sr)
        self._yaw = _wrap(self._yaw + dt * s / cp)
        _predict_cov(self._p_roll, -dt, dt, c)
        _predict_cov(self._p_pitch, -dt * cr, dt, c)

        # correct with the accelerometer tilt
        if not usable:
            self.rejected_measurement_count += 1
            return self.attitude
        cp_meas = max(math.cos(pitch_acc), math.cos(c.max_pitch))
        self._roll, self._bias[0] = _correct(
            self._p_roll, self._roll, self._bias[0], roll_acc, c.r_measure / (cp_meas * cp_meas)
        )
        self._roll = _wrap(self._roll)
        self._pitch, self._bias[1] = _correct(self._p_pitch, self._pitch, self._bias[1], pitch_acc, c.r_measure)
        return self.attitude


def _predict_cov(P: list[float], f01: float, dt: float, c: AttitudeFilterConfig) -> None:
    """``P ← F P Fᵀ + diag(Q_angle, Q_bias)·dt`` for ``F = [[1, f01], [0, 1]]``, in place."""
    p00, p01, p11 = P
    P[0] = p00 + 2.0 * f01 * p01 + f01 * f01 * p11 + c.q_angle * dt
    P[1] = p01 + f01 * p11
    P[2] = p11 + c.q_bias * dt


def _correct(P: list[float], angle: float, bias: float, measured: float, r: float) -> tuple[float, float]:
    """Measurement update with ``H = [1, 0]``; returns the corrected (angle, bias), updates ``P`` in place."""
    p00, p01, p11 = P
    innovation = _wrap(measured - angle)
    s = p00 + r
    k0, k1 = p00 / s, p01 / s
    P[0] = p00 - k0 * p00
    P[1] = p01 - k0 * p01
    P[2] = p11 - k1 * p01
    return angle + k0 * innovation, bias + k1 * innovation
