"""``LoopbackRobot``: fake joint drivers and IMU board inside the process — no serial port, no simulator.

It offers the link interface the :class:`~wlocomotion.runtime.control.controller.Controller` uses
(``send(message)``, ``poll()``, ``fileno()``), and every message goes through the real wire format:
commands are encoded to bytes and decoded by a :class:`~wlocomotion.runtime.io.framing.FrameDecoder`
on the "driver" side, sensor frames the other way. The mechanics are kinematic, not physical:

- joints: in RUN each joint angle follows its target with a first-order lag ``tau`` (no gravity,
  no contacts); HOLD and LIMP freeze the joints where they are;
- IMU: a body at rest at the roll/pitch of :meth:`LoopbackRobot.set_tilt` (accelerometer = gravity's
  specific force), or rotating towards it at a set rate (gyro = the matching body rates);
- JOINT_STATE and IMU_SAMPLE at fixed rates on the loopback's clock; :meth:`pause_sensors` stops
  both streams (watchdog tests).

This is what ``python -m wlocomotion.runtime --dry-run`` runs against: the bundle, observation
builder, policy, safety logic, logging and loop timing all run as on the robot, and the commands
that would go to the drivers are recorded (:attr:`LoopbackRobot.commands`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from ..sensing.attitude import body_rates_from_euler_rates, specific_force_at_rest
from ..sensing.imu import Mpu6050Scale
from ..sensing.sensors import EncoderCalibration
from .framing import FrameDecoder
from .messages import DriveMode, JointCommand, JointState, Message

__all__ = ["LoopbackRobot"]

_MAX_SAMPLES_PER_POLL = 50
"""A poll after a long pause produces at most this many samples per stream (older ones are skipped)."""


class LoopbackRobot:
    """Kinematic stand-in for the drivers and IMU board (see the module docstring).

    Args:
        calibration: Encoder calibration (angles → ADC counts it reports).
        imu_scale: IMU ranges (SI → register values it reports).
        start_pose: ``(N,)`` initial joint angles [rad].
        joint_state_rate_hz: JOINT_STATE rate [Hz].
        imu_rate_hz: IMU_SAMPLE rate [Hz].
        tau: Joint time constant in RUN [s].
        clock: Time source [s] (``time.perf_counter``; tests may pass a fake clock).
    """

    def __init__(
        self,
        calibration: EncoderCalibration,
        imu_scale: Mpu6050Scale,
        start_pose,
        *,
        joint_state_rate_hz: float = 200.0,
        imu_rate_hz: float = 200.0,
        tau: float = 0.02,
        clock: Callable[[], float] = time.perf_counter,
    ):
        for name, v in (("joint_state_rate_hz", joint_state_rate_hz), ("imu_rate_hz", imu_rate_hz), ("tau", tau)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}={v} must be > 0")
        self.calibration, self.imu_scale, self._clock = calibration, imu_scale, clock
        self.joint_pos = np.asarray(start_pose, dtype=np.float64).copy()
        """``(N,)`` current joint angles [rad]."""
        if self.joint_pos.shape != (calibration.num_joints,):
            raise ValueError(f"start_pose has shape {self.joint_pos.shape}, expected ({calibration.num_joints},)")
        self.mode = DriveMode.LIMP
        """The drivers' mode (LIMP until the first command)."""
        self.targets = self.joint_pos.copy()
        self.roll = self.pitch = 0.0
        self._tilt_goal, self._tilt_rate = (0.0, 0.0), None
        self._euler_rates = np.zeros(3)
        self.commands: list[tuple[float, JointCommand]] = []
        """``(time, command)`` of every JOINT_COMMAND received, decoded from its bytes."""
        self.tau = float(tau)
        self.paused_at: float | None = None
        """Clock time of :meth:`pause_sensors`, or ``None`` while streaming."""
        self._periods = {"joint_state": 1.0 / joint_state_rate_hz, "imu": 1.0 / imu_rate_hz}
        now = clock()
        self._next = {"joint_state": now, "imu": now}
        self._last_update = now
        self._rx, self._tx = FrameDecoder(), FrameDecoder()
        self._seq = 0

    # --- link interface ------------------------------------------------------------------------
    def send(self, message: Message) -> Message:
        """Receive one command (through its bytes); returns it as sent."""
        now = self._clock()
        self._advance(now)
        for msg in self._rx.feed(message.encode()):
            if isinstance(msg, JointCommand):
                self.commands.append((now, msg))
                if msg.mode != self.mode:
                    self.targets = self.joint_pos.copy()
                self.mode = msg.mode
                if msg.mode == DriveMode.RUN:
                    self.targets = np.asarray(msg.targets, dtype=np.float64)
        return message

    def poll(self) -> list[Message]:
        """The sensor frames due up to now, decoded from their bytes."""
        now = self._clock()
        self._advance(now)
        if self.paused_at is not None:
            return []
        data = bytearray()
        for stream in ("joint_state", "imu"):
            period = self._periods[stream]
            due = int((now - self._next[stream]) // period) + 1 if now >= self._next[stream] else 0
            if due > _MAX_SAMPLES_PER_POLL:
                self._next[stream] += (due - _MAX_SAMPLES_PER_POLL) * period
                due = _MAX_SAMPLES_PER_POLL
            for _ in range(due):
                data += self._frame(stream, self._next[stream])
                self._next[stream] += period
        return self._tx.feed(bytes(data)) if data else []

    def fileno(self) -> None:
        """No file descriptor: the controller sleeps in short slices and polls."""
        return

    def close(self) -> None:
        """Nothing to release."""

    # --- test controls -------------------------------------------------------------------------
    def pause_sensors(self) -> float:
        """Stop both sensor streams; returns the clock time."""
        self.paused_at = self._clock()
        return self.paused_at

    def resume_sensors(self) -> None:
        """Restart both streams from now."""
        now = self._clock()
        self.paused_at = None
        self._next = {k: now for k in self._next}

    def set_tilt(self, roll: float, pitch: float, *, rate: float | None = None) -> None:
        """Tilt the body to ``(roll, pitch)`` [rad]: at once, or at ``rate`` [rad/s] (then the gyro
        reports the matching body rates, so the attitude filter sees a physical motion)."""
        self._tilt_goal, self._tilt_rate = (float(roll), float(pitch)), rate
        if rate is None:
            self.roll, self.pitch = self._tilt_goal

    def first_command_time(self, mode: DriveMode, after: float = -math.inf) -> float | None:
        """Clock time of the first command of ``mode`` received at or after ``after``, or ``None``."""
        return next((t for t, cmd in self.commands if cmd.mode == mode and t >= after), None)

    # --- internals -----------------------------------------------------------------------------
    def _advance(self, now: float) -> None:
        dt = max(now - self._last_update, 0.0)
        self._last_update = now
        if self.mode == DriveMode.RUN and dt > 0:
            self.joint_pos += (self.targets - self.joint_pos) * (1.0 - math.exp(-dt / self.tau))

    def _tilt_step(self, dt: float) -> None:
        """Move roll/pitch towards the goal at the set rate over ``dt``; remember the Euler rates."""
        self._euler_rates[:] = 0.0
        if self._tilt_rate is None or dt <= 0:
            return
        for i, name in enumerate(("roll", "pitch")):
            cur, goal = getattr(self, name), self._tilt_goal[i]
            step = float(np.clip(goal - cur, -self._tilt_rate * dt, self._tilt_rate * dt))
            setattr(self, name, cur + step)
            self._euler_rates[i] = step / dt

    def _frame(self, stream: str, t: float) -> bytes:
        stamp = round(t * 1e6) & 0xFFFFFFFF
        seq, self._seq = self._seq, (self._seq + 1) & 0xFF
        if stream == "joint_state":
            adc = self.calibration.angle_to_adc(self.joint_pos)
            return JointState(stamp, tuple(int(a) for a in adc), seq=seq).encode()
        self._tilt_step(self._periods["imu"])
        accel = specific_force_at_rest(self.roll, self.pitch, self.imu_scale.gravity)
        gyro = body_rates_from_euler_rates(self.roll, self.pitch, self._euler_rates)
        return self.imu_scale.make_sample(stamp, accel, gyro, seq=seq).encode()
