"""Sensor plausibility: streams that arrive but carry no fresh data, and a tilt only the accelerometer sees.

On a fake clock (10 ms cycles) against the LoopbackRobot, whose frames a :class:`Tamper` link rewrites:
an IMU board streaming all zeros, a driver re-sending the same JOINT_STATE (same time stamp), and an
accelerometer the attitude filter ignores (the controller's IMU range set to ±2 g while the board
sends ±8 g, so every reading is 4× too small and fails the filter's 1 g gate).
"""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from wlocomotion.runtime import DriveMode, ImuSample, JointState
from wlocomotion.runtime.control.controller import Controller, ControllerConfig, Phase
from wlocomotion.runtime.control.deployment import DEFAULT_IMU_SCALE, load_bundle, mid_travel_calibration
from wlocomotion.runtime.io.loopback import LoopbackRobot
from wlocomotion.runtime.sensing.imu import Mpu6050Scale

BLIND = Path(__file__).resolve().parent.parent / "docs/results/models/trot_blind_cpu"


class FakeClock:
    def __init__(self, t: float = 50.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


class Tamper:
    """Forwards to the LoopbackRobot; rewrites what it receives as the test says."""

    def __init__(self, robot: LoopbackRobot):
        self.robot, self.zero_imu, self.stuck_joint_state, self.duplicate_joint_state = robot, False, False, False
        self._last_state: JointState | None = None

    def send(self, message):
        return self.robot.send(message)

    def fileno(self):
        return None

    def poll(self):
        out = []
        for msg in self.robot.poll():
            if isinstance(msg, ImuSample) and self.zero_imu:
                msg = dataclasses.replace(msg, accel=(0, 0, 0), gyro=(0, 0, 0))
            if isinstance(msg, JointState):
                if self.stuck_joint_state and self._last_state is not None:
                    msg = self._last_state  # the very same frame again
                self._last_state = msg
                if self.duplicate_joint_state:
                    out.append(msg)
            out.append(msg)
        return out


@pytest.fixture(scope="module")
def blind():
    return load_bundle(BLIND)


def _standing(blind, **config):
    policy, meta = blind
    clock = FakeClock()
    cal = mid_travel_calibration(meta["joint_names"])
    robot = LoopbackRobot(cal, DEFAULT_IMU_SCALE, np.asarray(meta["default_joint_pos"]), clock=clock)
    link = Tamper(robot)
    cfg = ControllerConfig(**{"ramp_s": 0.2, "settle_s": 0.1, "stand_only": True, **config})
    ctl = Controller(link, policy, meta, config=cfg, calibration=cal, clock=clock)
    _advance(ctl, clock, 0.8)
    assert ctl.phase is Phase.STAND
    return ctl, robot, link, clock


def _advance(ctl, clock, seconds, dt=0.01):
    for _ in range(round(seconds / dt)):
        clock.t += dt
        ctl.step()


def _stop_times(robot, after):
    return robot.first_command_time(DriveMode.HOLD, after) - after, robot.first_command_time(
        DriveMode.LIMP, after
    ) - after


def test_all_zero_imu_stream_holds_after_30_ms_then_limps(blind):
    ctl, robot, link, clock = _standing(blind)
    t0 = clock.t
    link.zero_imu = True
    _advance(ctl, clock, 0.7)
    hold, limp = _stop_times(robot, t0)
    assert 0.03 < hold <= 0.045 and 0.5 < limp <= 0.515, (hold, limp)
    assert ctl.stop_mode == DriveMode.LIMP and "all-zero IMU samples" in ctl.stop_reason, ctl.stop_reason
    assert ctl.implausible["imu_all_zero"] >= 0.69 * 200  # every sample of the 0.7 s (200 Hz) was refused
    assert "imu" in ctl.stop_reason and ctl.implausible["joint_state_repeated"] == 0


def test_driver_resending_the_same_joint_state_holds_after_30_ms_then_limps(blind):
    ctl, robot, link, clock = _standing(blind)
    t0 = clock.t
    link.stuck_joint_state = True
    _advance(ctl, clock, 0.7)
    hold, limp = _stop_times(robot, t0)
    assert 0.03 < hold <= 0.045 and 0.5 < limp <= 0.515, (hold, limp)
    assert "joint_state frames repeating time stamp" in ctl.stop_reason, ctl.stop_reason
    assert ctl.implausible["joint_state_repeated"] >= 0.69 * 200


def test_a_repeated_frame_among_fresh_ones_is_tolerated(blind):
    ctl, robot, link, clock = _standing(blind)
    link.duplicate_joint_state = True  # every JOINT_STATE arrives twice
    _advance(ctl, clock, 1.0)
    assert ctl.phase is Phase.STAND and ctl.stop_reason is None
    assert 195 <= ctl.implausible["joint_state_repeated"] <= 205  # the 200 repeats of 1 s, counted


def test_accelerometer_tilt_ignored_by_the_filter_stops_after_1_s(blind):
    ctl, robot, link, clock = _standing(blind, imu_scale=Mpu6050Scale(2, 1000))  # the board sends ±8 g
    t0 = clock.t
    robot.set_tilt(0.0, 0.9)  # the body is at 0.9 rad pitch at once; the gyro saw nothing
    _advance(ctl, clock, 0.8)
    assert ctl.phase is Phase.STAND  # a disagreement shorter than accel_tilt_timeout_s: no stop
    assert abs(ctl.attitude.attitude.pitch) < 0.05 and ctl.attitude.rejected_measurement_count > 100
    _advance(ctl, clock, 1.0)
    assert ctl.stop_mode == DriveMode.LIMP and ctl.stop_reason.startswith("tilt (accelerometer)"), ctl.stop_reason
    # 1 s after the low-passed accelerometer (tau 0.1 s) passed 0.7 rad, about 0.1-0.2 s after the tilt
    assert 1.05 <= ctl.stop_time - t0 <= 1.3, ctl.stop_time - t0
    assert robot.commands[-1][1].mode == DriveMode.LIMP


def test_a_short_accelerometer_excursion_does_not_stop(blind):
    ctl, robot, link, clock = _standing(blind, imu_scale=Mpu6050Scale(2, 1000))
    for _ in range(3):  # 0.6 s tilted, 0.3 s level: never 1 s in a row
        robot.set_tilt(0.0, 0.9)
        _advance(ctl, clock, 0.6)
        robot.set_tilt(0.0, 0.0)
        _advance(ctl, clock, 0.3)
    assert ctl.phase is Phase.STAND and ctl.stop_reason is None
