"""Safety building blocks of the :class:`~wlocomotion.runtime.control.controller.Controller` (pure, clock-free).

- :class:`StartupRamp` — joint targets from the measured pose to the default pose (smoothstep), then held.
- :class:`TargetLimiter` — per-cycle rate clamp, then joint-limit clamp, on every RUN target.
- :class:`SensorWatchdog` — ages of the JOINT_STATE and IMU_SAMPLE streams → HOLD, then LIMP.
- :class:`TiltGuard` — roll or pitch beyond a limit.

Each takes the time as an argument (seconds on any monotonic clock), so it is tested without
sleeping; the controller feeds it ``time.perf_counter()``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..io.messages import DriveMode

__all__ = ["SensorWatchdog", "StartupRamp", "TargetLimiter", "TiltGuard", "smoothstep"]


def smoothstep(x: float) -> float:
    """``3x² − 2x³`` on [0, 1] (zero slope at both ends), 0 below and 1 above."""
    x = min(max(float(x), 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


def _positive(name: str, value: float, *, allow_zero: bool = False) -> float:
    value = float(value)
    if not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        raise ValueError(f"{name}={value} must be a finite number {'>= 0' if allow_zero else '> 0'}")
    return value


class StartupRamp:
    """Joint targets that move from ``start`` to ``goal`` in ``duration`` seconds, then stay at ``goal``.

    ``target(t) = start + smoothstep(t / duration) · (goal − start)``: the targets start and end
    with zero velocity; the largest target speed is ``1.5 · |goal − start| / duration``.

    Args:
        start: ``(N,)`` measured joint angles when the ramp begins [rad].
        goal: ``(N,)`` the default pose [rad].
        duration: Ramp time [s] (0: jump to the goal, left to the rate clamp).
    """

    def __init__(self, start, goal, duration: float):
        self.start = np.asarray(start, dtype=np.float64).copy()
        self.goal = np.asarray(goal, dtype=np.float64).copy()
        if self.start.shape != self.goal.shape or self.start.ndim != 1:
            raise ValueError(f"start {self.start.shape} and goal {self.goal.shape} must be equal 1-D shapes")
        if not (np.isfinite(self.start).all() and np.isfinite(self.goal).all()):
            raise ValueError(f"ramp start {self.start.tolist()} / goal {self.goal.tolist()} must be finite")
        self.duration = _positive("ramp duration", duration, allow_zero=True)

    def target(self, elapsed: float) -> np.ndarray:
        """``(N,)`` targets [rad] ``elapsed`` seconds after the ramp began."""
        s = 1.0 if self.duration == 0 else smoothstep(elapsed / self.duration)
        return self.start + s * (self.goal - self.start)

    def done(self, elapsed: float) -> bool:
        """Whether the goal has been reached."""
        return elapsed >= self.duration


class TargetLimiter:
    """Clamp each new target to ``previous ± max_step``, then to ``[lower, upper]``.

    In this order both bounds hold together: if the previous target is inside the limits, the
    limit clamp only moves a target back towards it. The previous target is what was last sent.

    Args:
        lower: ``(N,)`` lowest allowed target per joint [rad].
        upper: ``(N,)`` highest [rad].
        max_step: Largest target change per cycle [rad] (scalar or ``(N,)``); ``inf`` disables.
    """

    def __init__(self, lower, upper, max_step):
        self.lower = np.asarray(lower, dtype=np.float64).copy()
        self.upper = np.asarray(upper, dtype=np.float64).copy()
        if self.lower.shape != self.upper.shape or self.lower.ndim != 1:
            raise ValueError(
                f"joint limits must be two equal 1-D arrays, got {self.lower.shape} and {self.upper.shape}"
            )
        bad = np.flatnonzero(~(self.lower < self.upper))
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"joint {i}: lower limit {self.lower[i]} is not below upper limit {self.upper[i]}")
        self.max_step = np.broadcast_to(np.asarray(max_step, dtype=np.float64), self.lower.shape).copy()
        if np.any(np.isnan(self.max_step)) or np.any(self.max_step <= 0):
            raise ValueError(f"max_step={np.asarray(max_step).tolist()} must be > 0 rad per cycle")
        self.previous: np.ndarray | None = None
        """``(N,)`` last target returned, or ``None`` (then only the limits apply)."""

    def reset(self, previous=None) -> None:
        """Set the reference of the rate clamp (``None``: the next target is limit-clamped only)."""
        self.previous = (
            None if previous is None else np.clip(np.asarray(previous, dtype=np.float64), self.lower, self.upper)
        )

    def apply(self, target) -> tuple[np.ndarray, int, int]:
        """Clamp one ``(N,)`` target.

        Returns:
            ``(clamped target, joints rate-clamped, joints limit-clamped)``: a joint is limit-clamped
            if its target is outside the limits, rate-clamped if the step bound moved it further.
        """
        target = np.asarray(target, dtype=np.float64)
        if target.shape != self.lower.shape:
            raise ValueError(f"target has shape {target.shape}, expected {self.lower.shape}")
        if not np.isfinite(target).all():  # never send a non-finite target: keep the previous one
            if self.previous is None:
                raise ValueError(f"target {target.tolist()} is not finite and there is no previous target to keep")
            target = self.previous.copy()
        in_limits = np.clip(target, self.lower, self.upper)
        out = in_limits
        if self.previous is not None:
            stepped = np.clip(target, self.previous - self.max_step, self.previous + self.max_step)
            out = np.clip(stepped, self.lower, self.upper)
        self.previous = out
        # a joint counts as rate-clamped only where the step bound changed what the limits alone give
        return out, int(np.count_nonzero(out != in_limits)), int(np.count_nonzero(in_limits != target))


class SensorWatchdog:
    """Ages of the sensor streams; too old → HOLD, much too old → LIMP.

    Args:
        streams: Names of the streams watched (e.g. ``("joint_state", "imu")``).
        hold_timeout: Age [s] beyond which the robot must HOLD.
        limp_timeout: Age [s] beyond which it must go LIMP (> ``hold_timeout``).
    """

    def __init__(self, streams: Sequence[str], hold_timeout: float, limp_timeout: float):
        self.hold_timeout = _positive("hold_timeout", hold_timeout)
        self.limp_timeout = _positive("limp_timeout", limp_timeout)
        if self.limp_timeout <= self.hold_timeout:
            raise ValueError(f"limp_timeout={limp_timeout} must be longer than hold_timeout={hold_timeout}")
        self.last_seen: dict[str, float | None] = {s: None for s in streams}
        """Time each stream last delivered a message [s], ``None`` before the first."""

    def feed(self, stream: str, now: float) -> None:
        """A message of ``stream`` arrived at ``now``."""
        if stream not in self.last_seen:
            raise KeyError(f"unknown stream {stream!r}; watched: {list(self.last_seen)}")
        self.last_seen[stream] = now

    @property
    def started(self) -> bool:
        """Whether every stream has delivered at least once."""
        return all(t is not None for t in self.last_seen.values())

    def age(self, now: float) -> float:
        """Age of the stalest stream [s] (``inf`` before every stream started)."""
        if not self.started:
            return math.inf
        return now - min(self.last_seen.values())

    def ages(self, now: float) -> dict[str, float]:
        """Age of each stream [s] (``inf`` for one that never delivered)."""
        return {s: (math.inf if t is None else now - t) for s, t in self.last_seen.items()}

    def deadline(self) -> float:
        """Time [s] at which :meth:`check` first demands HOLD (``inf`` before the streams started)."""
        return math.inf if not self.started else min(self.last_seen.values()) + self.hold_timeout

    def check(self, now: float) -> DriveMode | None:
        """``None`` while every stream is fresh, else the mode the robot must take (HOLD or LIMP)."""
        age = self.age(now)
        if age > self.limp_timeout:
            return DriveMode.LIMP
        if age > self.hold_timeout:
            return DriveMode.HOLD
        return None


class TiltGuard:
    """Trips when ``|roll|`` or ``|pitch|`` exceeds ``limit`` [rad]."""

    def __init__(self, limit: float):
        self.limit = _positive("tilt limit", limit)
        if self.limit >= math.pi:
            raise ValueError(f"tilt limit={limit} rad must be below π")

    def check(self, roll: float, pitch: float) -> bool:
        """Whether the attitude is beyond the limit (NaN counts as beyond)."""
        return not (abs(roll) <= self.limit and abs(pitch) <= self.limit)
