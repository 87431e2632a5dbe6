"""Attitude Kalman filter against known signals (all random noise seeded, so the numbers are fixed)."""

import math

import numpy as np
import pytest

from wlocomotion.runtime import AttitudeFilterConfig, AttitudeKalmanFilter
from wlocomotion.runtime.sensing.attitude import (
    accel_tilt,
    body_rates_from_euler_rates,
    euler_rates_from_body_rates,
    specific_force_at_rest,
)

DT = 0.01  # 100 Hz IMU


def _simulate(kf, roll, pitch, yaw_rate, *, bias=(0.0, 0.0, 0.0), accel_noise=0.0, gyro_noise=0.0, seed=0, dt=DT):
    """Feed the filter an IMU on the Euler-angle trajectory ``roll(t)``, ``pitch(t)``, ``yaw_rate(t)``.

    Returns ``(t, truth (T, 2), estimates (T, 3))``.
    """
    rng = np.random.default_rng(seed)
    r, p = np.asarray(roll, dtype=float), np.asarray(pitch, dtype=float)
    t = np.arange(len(r)) * dt
    euler_rates = np.stack([np.gradient(r, dt), np.gradient(p, dt), np.broadcast_to(yaw_rate, t.shape)], -1)
    gyro = body_rates_from_euler_rates(r, p, euler_rates) + np.asarray(bias) + rng.normal(0, gyro_noise, (len(t), 3))
    accel = specific_force_at_rest(r, p) + rng.normal(0, accel_noise, (len(t), 3))
    est = np.array([kf.update(a, g, dt) for a, g in zip(accel, gyro, strict=True)])
    return t, np.stack([r, p], -1), est


def test_constant_tilt_with_noisy_accel_converges():
    kf = AttitudeKalmanFilter(AttitudeFilterConfig(r_measure=(0.3 / 9.81) ** 2))  # matched to the noise
    n = 1000  # 10 s
    _, truth, est = _simulate(kf, np.full(n, 0.3), np.full(n, -0.2), 0.0, accel_noise=0.3, gyro_noise=0.005)
    # raw accelerometer tilt is off by ~0.03 rad per sample; the filter's last second is within 0.01 rad
    assert np.max(np.abs(est[-100:, :2] - truth[-100:])) < 0.01
    assert np.abs(est[-100:, :2].mean(0) - truth[-1]).max() < 0.005


def test_first_update_initialises_from_accelerometer():
    kf = AttitudeKalmanFilter()
    assert not kf.initialized
    roll, pitch, yaw = kf.update(specific_force_at_rest(0.4, -0.1), np.zeros(3), DT)
    assert kf.initialized and (roll, pitch, yaw) == pytest.approx((0.4, -0.1, 0.0), abs=1e-9)


def test_gyro_bias_is_estimated():
    bias = (0.02, -0.015, 0.0)  # rad/s, ~1 °/s
    kf = AttitudeKalmanFilter()
    n = 2000  # 20 s
    _, truth, est = _simulate(
        kf, np.full(n, 0.1), np.full(n, 0.05), 0.0, bias=bias, accel_noise=0.05, gyro_noise=0.005, seed=1
    )
    np.testing.assert_allclose(kf.gyro_bias[:2], bias[:2], atol=0.002)
    assert np.max(np.abs(est[-1, :2] - truth[-1])) < 0.003
    # the estimate explains the gyro: corrected rates ≈ 0 at rest
    assert np.all(np.abs(kf.covariance[:, 1, 1]) < kf.config.initial_bias_std**2 / 10)


def test_sinusoidal_roll_tracked_with_bounded_error():
    kf = AttitudeKalmanFilter()
    t = np.arange(1000) * DT
    roll = 0.3 * np.sin(2 * np.pi * 0.5 * t)  # ±17°, 0.5 Hz
    _, truth, est = _simulate(kf, roll, np.zeros_like(t), 0.0, accel_noise=0.1, gyro_noise=0.005, seed=2)
    err = np.abs(est[200:, :2] - truth[200:])  # after 2 s
    assert err.max() < 0.01  # < 0.6° everywhere
    assert np.sqrt(np.mean(err[:, 0] ** 2)) < 0.005


def test_combined_motion_tracked():
    kf = AttitudeKalmanFilter()
    t = np.arange(1000) * DT
    roll, pitch = 0.3 * np.sin(2 * np.pi * 0.5 * t), 0.2 * np.cos(2 * np.pi * 0.3 * t)
    _, truth, est = _simulate(kf, roll, pitch, 0.5, accel_noise=0.1, gyro_noise=0.005, seed=3)
    assert np.abs(est[200:, :2] - truth[200:]).max() < 0.02


def _gyro_only_error(dt: float) -> tuple[float, float, np.ndarray, np.ndarray]:
    """Max roll/pitch error and final yaw of pure gyro propagation over 3 s of tumbling at step ``dt``."""
    kf = AttitudeKalmanFilter(AttitudeFilterConfig(r_measure=1e9))  # accelerometer effectively ignored
    t = np.arange(round(3.0 / dt)) * dt
    roll, pitch = 0.5 + 0.4 * np.sin(2 * np.pi * t), 0.3 * np.sin(2 * np.pi * 0.7 * t)
    kf.reset(roll=roll[0], pitch=pitch[0])
    _, truth, est = _simulate(kf, roll, pitch, 1.0, dt=dt)  # yaw rate 1 rad/s
    # started at the truth of t[0], update k (gyro at t[k]) brings the state to t[k + 1]
    return float(np.abs(est[:-1, :2] - truth[1:]).max()), float(est[-1, 2]), roll, pitch


def test_gyro_only_propagation_uses_exact_euler_kinematics():
    err, yaw, roll, pitch = _gyro_only_error(0.001)
    assert err < 5e-3
    assert yaw == pytest.approx(math.remainder(3.0, 2 * math.pi), abs=5e-3)
    err_half, _, _, _ = _gyro_only_error(0.0005)
    assert err_half < 0.6 * err  # what is left is first-order integration error, not a model error
    # the small-angle model (Euler rates = gyro) would be far off: pitch from ∫q dt misses by > 0.3 rad
    dt = 0.001
    rates = np.stack([np.gradient(roll, dt), np.gradient(pitch, dt), np.ones_like(roll)], -1)
    q = body_rates_from_euler_rates(roll, pitch, rates)[:, 1]
    assert abs(np.sum(q) * dt - (pitch[-1] - pitch[0])) > 0.3


def test_yaw_integrates_constant_rate():
    kf = AttitudeKalmanFilter()
    still_gyro = np.tile([0.01, -0.02, 0.005], (200, 1))
    kf.calibrate_still(np.tile(specific_force_at_rest(0.0, 0.0), (200, 1)), still_gyro)
    np.testing.assert_allclose(kf.gyro_bias, [0.01, -0.02, 0.005])
    rate = 0.5
    for _ in range(1000):  # 10 s level turn
        kf.update(specific_force_at_rest(0.0, 0.0), np.array([0.01, -0.02, 0.005 + rate]), DT)
    expected = math.remainder(rate * 10.0, 2 * math.pi)
    assert kf.attitude.yaw == pytest.approx(expected, abs=1e-9)
    assert -math.pi < kf.attitude.yaw <= math.pi
    np.testing.assert_allclose(kf.angular_velocity, [0, 0, rate], atol=1e-12)


def test_yaw_drifts_with_an_uncalibrated_z_bias():
    kf = AttitudeKalmanFilter()  # z bias unknown (0)
    for _ in range(1000):
        kf.update(specific_force_at_rest(0.0, 0.0), np.array([0.0, 0.0, 0.01]), DT)
    assert kf.attitude.yaw == pytest.approx(0.01 * 10.0, rel=1e-6)  # drift = bias × time, no correction
    assert kf.attitude.roll == pytest.approx(0.0, abs=1e-9)


def test_accelerometer_gate_rejects_impacts():
    kf = AttitudeKalmanFilter()
    kf.reset(roll=0.0, pitch=0.0)
    kf.update(np.array([0.0, 3 * 9.81, 9.81]), np.zeros(3), DT)  # 3.2 g impact with a bogus 72° tilt
    assert kf.rejected_measurement_count == 1 and kf.attitude.roll == 0.0
    kf.update(specific_force_at_rest(0.01, 0.0), np.zeros(3), DT)
    assert kf.rejected_measurement_count == 1 and kf.attitude.roll > 0


def test_projected_gravity_matches_simulator_convention():
    kf = AttitudeKalmanFilter()
    kf.reset(roll=0.0, pitch=0.0)
    np.testing.assert_allclose(kf.projected_gravity, [0, 0, -1])
    kf.reset(roll=0.3, pitch=-0.2)
    g = kf.projected_gravity
    np.testing.assert_allclose(g, -specific_force_at_rest(0.3, -0.2) / 9.80665)
    assert np.linalg.norm(g) == pytest.approx(1.0)


def test_kinematics_helpers_are_inverse():
    rng = np.random.default_rng(4)
    roll, pitch = rng.uniform(-1, 1, 20), rng.uniform(-1.2, 1.2, 20)
    rates = rng.normal(size=(20, 3))
    back = euler_rates_from_body_rates(roll, pitch, body_rates_from_euler_rates(roll, pitch, rates))
    np.testing.assert_allclose(back, rates, atol=1e-12)
    r, p = accel_tilt(specific_force_at_rest(roll, pitch))
    np.testing.assert_allclose(r, roll, atol=1e-12)
    np.testing.assert_allclose(p, pitch, atol=1e-12)


def test_input_validation():
    kf = AttitudeKalmanFilter()
    with pytest.raises(ValueError, match="dt=-0.01"):
        kf.update(np.zeros(3), np.zeros(3), -0.01)
    with pytest.raises(ValueError, match="non-finite"):
        kf.update([0, 0, math.nan], np.zeros(3), DT)
    with pytest.raises(ValueError, match="r_measure=0"):
        AttitudeFilterConfig(r_measure=0.0)
    with pytest.raises(ValueError, match=r"samples, 3"):
        kf.calibrate_still(np.zeros((5, 2)), np.zeros((5, 2)))
