"""The policy's observation, rebuilt on the robot from sensor readings, driven by ``deploy.json``.

``deploy.json`` (format 2) lists the observation the policy reads as groups of named fields with
their slices. :class:`ObservationBuilder` writes each field from what the robot measures; the field
names it knows (those of :class:`~wlocomotion.envs.GaitTrotEnv`'s ``"policy"`` group and of
:class:`~wlocomotion.envs.TrotEnv`'s) are:

| Field               | Size | On the robot                                                              |
|---------------------|------|---------------------------------------------------------------------------|
| ``joint_pos_rel``   | N    | encoder angles − ``default_joint_pos`` [rad]                              |
| ``joint_vel``       | N    | :class:`JointVelocityEstimator` on the encoder angles [rad/s]             |
| ``base_ang_vel``    | 3    | bias-corrected gyro, base frame [rad/s] (attitude filter)                 |
| ``projected_gravity`` | 3  | unit gravity direction, base frame (attitude filter's roll and pitch)     |
| ``command_vel``     | 3    | operator command (v_x, v_y [m/s], ω_z [rad/s]), :attr:`ObservationBuilder.command` |
| ``gait_params``     | 3    | (f [Hz], h_com [m], h_foot [m]); ``deploy.json``'s ``command_fixed`` unless set |
| ``gait_phase``      | 1    | the gait clock's global phase t [cycles]                                  |
| ``gait_clock``      | 2L   | sin(2π φ_leg) for the L legs, then cos(2π φ_leg)                          |
| ``last_action``     | A    | the previous policy action, clipped to ±``action_clip`` (as the env does) |

Any other field name (``friction``, ``foot_contact_force``, ``base_lin_vel``, ...) is simulator-only
state: the bundle is refused when the builder is made, naming the fields.

**Timing, as in the env.** The env's observation after ``k`` steps holds the state after the
physics step, the clock phase ``t_k = (t_{k-1} + f / f_update) mod 1`` (``t_0 = 0`` at reset) and the
action of step ``k − 1``. So each control cycle calls :meth:`ObservationBuilder.build` (observation of
cycle ``k``), runs the policy, then :meth:`ObservationBuilder.advance` with the action (stores it as
``last_action`` and steps the clock). :meth:`ObservationBuilder.reset` is the env's reset: ``t = 0``,
``last_action = 0``. The clock uses the same float32 torch operations as
:mod:`wlocomotion.gait.cpg`, so its values are bit-identical to the simulator's.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
import torch

__all__ = ["GAIT_PARAM_NAMES", "ROBOT_FIELDS", "GaitPhaseClock", "JointVelocityEstimator", "ObservationBuilder"]

ROBOT_FIELDS = (
    "joint_pos_rel",
    "joint_vel",
    "base_ang_vel",
    "projected_gravity",
    "command_vel",
    "gait_params",
    "gait_phase",
    "gait_clock",
    "last_action",
)
"""Observation fields a robot can provide (everything else is privileged)."""
GAIT_PARAM_NAMES = ("f", "h_com", "h_foot")
"""Order of ``gait_params``: stepping frequency [Hz], CoM height offset [m], swing height [m]."""
_CLOCK_FIELDS = ("gait_phase", "gait_clock")


class GaitPhaseClock:
    """The env's CPG clock for one robot (:class:`wlocomotion.gait.GaitClock` without the batch).

    ``t ← (t + f / update_rate_hz) mod 1`` per :meth:`step`; leg ``i`` is at
    ``φ_i = (t + δ_i / 2π) mod 1`` with ``δ = (0, θ_1, θ_2, θ_3)``. Computed with the same float32
    torch operations as the simulator's clock, so phases match bit for bit.

    Args:
        theta_rad: ``(L − 1,)`` phase lags of the other legs behind the first [rad] (``deploy.json``'s
            ``gait.theta_rad``).
        update_rate_hz: Rate of :meth:`step` calls [Hz] (the control rate).
    """

    def __init__(self, theta_rad: Sequence[float], update_rate_hz: float):
        if not (math.isfinite(update_rate_hz) and update_rate_hz > 0):
            raise ValueError(f"update_rate_hz={update_rate_hz} must be a positive number of Hz")
        theta = torch.tensor([float(v) for v in theta_rad])
        if theta.ndim != 1 or not torch.isfinite(theta).all():
            raise ValueError(f"theta_rad={list(theta_rad)} must be a list of finite angles")
        self.update_rate_hz = float(update_rate_hz)
        self._delta = torch.cat([torch.zeros(1), theta])
        self.t = torch.zeros(1)
        """``(1,)`` global phase [cycles] in [0, 1) (float32)."""

    @property
    def num_legs(self) -> int:
        """Number of legs L."""
        return int(self._delta.numel())

    def reset(self) -> None:
        """Phase back to 0 (the env's reset)."""
        self.t.zero_()

    def step(self, frequency: float) -> float:
        """Advance by one update at ``frequency`` [Hz]; returns the new phase."""
        f = torch.tensor([float(frequency)])
        self.t.copy_(torch.remainder(self.t + f / self.update_rate_hz, 1.0))
        return float(self.t)

    def leg_phases(self) -> torch.Tensor:
        """``(L,)`` leg phases in [0, 1)."""
        return torch.remainder(self.t[:, None] + self._delta / (2 * math.pi), 1.0)[0]

    def features(self) -> torch.Tensor:
        """``(2L,)`` sin(2π φ) for each leg, then cos(2π φ) (the ``gait_clock`` field)."""
        phases = self.leg_phases()
        return torch.cat([torch.sin(2 * math.pi * phases), torch.cos(2 * math.pi * phases)], dim=-1)


class JointVelocityEstimator:
    """Joint velocities from successive encoder angles: a finite difference, then a first-order low-pass.

    For each JOINT_STATE sample ``k`` (angles ``q_k``, driver time stamp ``s_k``):

        Δt_k = s_k − s_{k−1},   v_raw = (q_k − q_{k−1}) / Δt_k,   v_k = v_{k−1} + α_k (v_raw − v_{k−1}),
        α_k = 1 − exp(−2π f_c Δt_k)

    (an exponential filter with cutoff ``f_c``, exact for any sample spacing). Using the drivers' time
    stamps rather than arrival times keeps UART and scheduling jitter out of the derivative. The
    filter delays the estimate by about ``1 / (2π f_c)`` (6.4 ms at 25 Hz) and divides white encoder
    noise by ``√((2 − α) / α)``: with 12-bit potentiometers over 360° (1.53 mrad per count) at
    200 Hz, quantisation alone gives ≈ 0.13 rad/s raw and ≈ 0.08 rad/s filtered (std).
    A repeated or backwards time stamp is ignored; a gap longer than ``max_gap_s`` (lost frames)
    restarts the filter from zero velocity at the new sample.

    Args:
        num_joints: N.
        cutoff_hz: ``f_c`` [Hz]; ``None`` gives the raw finite difference.
        max_gap_s: Longest sample spacing still differentiated [s].
    """

    def __init__(self, num_joints: int, *, cutoff_hz: float | None = 25.0, max_gap_s: float = 0.05):
        if cutoff_hz is not None and not (math.isfinite(cutoff_hz) and cutoff_hz > 0):
            raise ValueError(f"cutoff_hz={cutoff_hz} must be > 0 Hz or None")
        if not (math.isfinite(max_gap_s) and max_gap_s > 0):
            raise ValueError(f"max_gap_s={max_gap_s} must be > 0 s")
        self.num_joints, self.cutoff_hz, self.max_gap_s = int(num_joints), cutoff_hz, float(max_gap_s)
        self.velocity = np.zeros(self.num_joints)
        """``(N,)`` current estimate [rad/s]."""
        self.restart_count = 0
        """Times a gap restarted the filter."""
        self._last_q: np.ndarray | None = None
        self._last_stamp = 0

    def reset(self) -> None:
        """Forget the previous sample; velocity back to zero."""
        self.velocity[:] = 0.0
        self._last_q = None

    def update(self, angles, timestamp_us: int) -> np.ndarray:
        """Add one sample: ``(N,)`` angles [rad] at driver time ``timestamp_us`` [µs, uint32, wraps]."""
        q = np.asarray(angles, dtype=np.float64)
        if q.shape != (self.num_joints,):
            raise ValueError(f"angles has shape {q.shape}, expected ({self.num_joints},)")
        stamp = int(timestamp_us) & 0xFFFFFFFF
        if self._last_q is None:
            self._last_q, self._last_stamp = q.copy(), stamp
            return self.velocity
        dt_us = (stamp - self._last_stamp) & 0xFFFFFFFF
        if dt_us == 0 or dt_us >= 0x80000000:  # repeated or older sample
            return self.velocity
        dt = dt_us * 1e-6
        if dt > self.max_gap_s:
            self.velocity[:] = 0.0
            self.restart_count += 1
        else:
            raw = (q - self._last_q) / dt
            alpha = 1.0 if self.cutoff_hz is None else 1.0 - math.exp(-2.0 * math.pi * self.cutoff_hz * dt)
            self.velocity += alpha * (raw - self.velocity)
        self._last_q[:], self._last_stamp = q, stamp
        return self.velocity


def _field_size(name: str, meta: dict, num_legs: int | None) -> int:
    n = len(meta["joint_names"])
    return {
        "joint_pos_rel": n,
        "joint_vel": n,
        "base_ang_vel": 3,
        "projected_gravity": 3,
        "command_vel": 3,
        "gait_params": 3,
        "gait_phase": 1,
        "gait_clock": 2 * (num_legs or 0),
        "last_action": int(meta.get("action_dim", n)),
    }[name]


def _layout(meta: dict) -> list[tuple[str, int, int]]:
    """``[(field, start, size)]`` in the flat input; refuses privileged or undescribed inputs."""
    groups = meta.get("observation")
    if not isinstance(groups, list) or not groups:
        raise ValueError("deploy.json has no 'observation' layout (a list of groups)")
    fields, privileged, undescribed, offset = [], [], [], 0
    for group in groups:
        key, size = group.get("key"), int(group.get("size", -1))
        if int(group.get("start", offset)) != offset or size <= 0:
            raise ValueError(
                f"observation group {key!r}: start {group.get('start')} / size {group.get('size')} "
                f"do not follow the previous groups (expected start {offset}, size > 0)"
            )
        described = group.get("fields")
        if not described:
            undescribed.append(key)
        else:
            covered = 0
            for f in described:
                if int(f["start"]) != covered:
                    raise ValueError(
                        f"observation group {key!r}: field {f['name']!r} starts at {f['start']}, "
                        f"expected {covered} (fields must tile the group)"
                    )
                covered += int(f["size"])
                if f["name"] in ROBOT_FIELDS:
                    fields.append((f["name"], offset + int(f["start"]), int(f["size"])))
                else:
                    privileged.append(f"{key}.{f['name']}")
            if covered != size:
                raise ValueError(f"observation group {key!r}: fields cover {covered} of {size} entries")
        offset += size
    if privileged or undescribed:
        parts = []
        if privileged:
            parts.append(f"fields {privileged}")
        if undescribed:
            parts.append(f"groups {undescribed} without named fields")
        raise ValueError(
            f"this bundle needs privileged inputs ({'; '.join(parts)}) that only the simulator "
            f"knows: it cannot run on a robot. Export a policy that reads only robot-measurable "
            f"fields {list(ROBOT_FIELDS)} (e.g. observation={{'policy': 57}} of GaitTrotEnv)"
        )
    names = [f[0] for f in fields]
    duplicated = sorted({n for n in names if names.count(n) > 1})
    if duplicated:
        raise ValueError(f"observation fields {duplicated} appear more than once")
    return fields


class ObservationBuilder:
    """Writes the flat ``(obs_dim,)`` policy input from sensor readings (field table: module docstring).

    Args:
        meta: The parsed ``deploy.json``.
        gait_params: ``(f [Hz], h_com [m], h_foot [m])``; default: ``meta["command_fixed"]``.

    Raises:
        ValueError: The bundle reads privileged (simulator-only) or undescribed inputs, a field has
            the wrong size, or the gait clock it needs is missing or runs at another rate than the
            control loop.
    """

    def __init__(self, meta: dict, *, gait_params: Sequence[float] | None = None):
        self.fields = _layout(meta)
        """``[(name, start, size)]``: where each field sits in the policy input."""
        names = {f[0] for f in self.fields}
        self.num_joints = len(meta["joint_names"])
        self.default_joint_pos = np.asarray(meta["default_joint_pos"], dtype=np.float64)
        self.action_clip = float(meta["action_clip"])
        self.obs_dim = sum(int(g["size"]) for g in meta["observation"])
        """Length of the policy input."""
        self.clock: GaitPhaseClock | None = None
        """The gait clock, or ``None`` if the policy reads no clock field."""
        if names & {*_CLOCK_FIELDS, "gait_params"}:
            gait = meta.get("gait")
            if not gait or "theta_rad" not in gait or "update_rate_hz" not in gait:
                raise ValueError(
                    "the policy reads the gait clock but deploy.json has no 'gait' {theta_rad, update_rate_hz} entry"
                )
            rate = float(meta["control_rate_hz"])
            if abs(float(gait["update_rate_hz"]) - rate) > 1e-9 * rate:
                raise ValueError(
                    f"gait.update_rate_hz={gait['update_rate_hz']} differs from control_rate_hz={rate}: "
                    f"the runtime steps the clock once per control cycle"
                )
            self.clock = GaitPhaseClock(gait["theta_rad"], gait["update_rate_hz"])
        for name, _, size in self.fields:
            want = _field_size(name, meta, self.clock.num_legs if self.clock else None)
            if size != want:
                raise ValueError(f"observation field {name!r} has size {size}, expected {want} for this robot")
        if gait_params is None:
            fixed = meta.get("command_fixed", {})
            missing = [k for k in GAIT_PARAM_NAMES if k not in fixed]
            if missing and names & {*_CLOCK_FIELDS, "gait_params"}:
                raise ValueError(f"deploy.json's command_fixed lacks {missing}; pass gait_params=(f, h_com, h_foot)")
            gait_params = [float(fixed.get(k, 0.0)) for k in GAIT_PARAM_NAMES]
        self.gait_params = np.zeros(3)
        """``(3,)`` (f [Hz], h_com [m], h_foot [m]) in use (set with :meth:`set_gait_params`)."""
        self.set_gait_params(**dict(zip(GAIT_PARAM_NAMES, gait_params, strict=True)))
        self.command = np.zeros(3)
        """``(3,)`` velocity command (v_x [m/s], v_y [m/s], ω_z [rad/s]), heading frame; write in place or assign."""
        self.last_action = np.zeros(int(meta.get("action_dim", self.num_joints)), dtype=np.float32)
        """``(A,)`` the previous action, clipped (float32, as the env stores it)."""
        self._obs = np.zeros(self.obs_dim, dtype=np.float32)
        self.tensor = torch.from_numpy(self._obs).view(1, self.obs_dim)
        """``(1, obs_dim)`` float32 torch view of the observation buffer (the policy's input, no copy)."""
        self._slices = {name: slice(start, start + size) for name, start, size in self.fields}

    def set_gait_params(
        self, *, f: float | None = None, h_com: float | None = None, h_foot: float | None = None
    ) -> None:
        """Change some of (f [Hz], h_com [m], h_foot [m]); ``None`` keeps a value (e.g. an estimator's h_com)."""
        for i, (name, value) in enumerate(zip(GAIT_PARAM_NAMES, (f, h_com, h_foot))):
            if value is None:
                continue
            value = float(value)
            if not math.isfinite(value) or (name == "f" and value <= 0):
                raise ValueError(f"gait parameter {name}={value} must be finite{' and > 0 Hz' if name == 'f' else ''}")
            self.gait_params[i] = value

    def reset(self) -> None:
        """The env's reset: clock phase 0, previous action 0."""
        if self.clock is not None:
            self.clock.reset()
        self.last_action[:] = 0.0

    def build(self, *, joint_pos, joint_vel, base_ang_vel, projected_gravity) -> np.ndarray:
        """Write the observation of this cycle.

        Args:
            joint_pos: ``(N,)`` joint angles [rad], joint order.
            joint_vel: ``(N,)`` joint velocities [rad/s].
            base_ang_vel: ``(3,)`` base angular velocity, base frame [rad/s].
            projected_gravity: ``(3,)`` unit gravity direction, base frame.

        Returns:
            The ``(obs_dim,)`` float32 buffer (shared with :attr:`tensor`; overwritten by the next call).
        """
        obs, s = self._obs, self._slices
        values = {
            "joint_pos_rel": (np.asarray(joint_pos, dtype=np.float64) - self.default_joint_pos),
            "joint_vel": joint_vel,
            "base_ang_vel": base_ang_vel,
            "projected_gravity": projected_gravity,
            "command_vel": self.command,
            "gait_params": self.gait_params,
            "last_action": self.last_action,
        }
        for name, value in values.items():
            if name in s:
                obs[s[name]] = value
        if self.clock is not None:
            if "gait_phase" in s:
                obs[s["gait_phase"]] = self.clock.t.numpy()
            if "gait_clock" in s:
                obs[s["gait_clock"]] = self.clock.features().numpy()
        return obs

    def advance(self, action) -> np.ndarray:
        """End of the cycle: remember the clipped ``(A,)`` action and step the gait clock.

        Returns:
            The clipped action (float32), what ``last_action`` now holds.
        """
        a = np.asarray(action, dtype=np.float32).reshape(-1)
        if a.shape != self.last_action.shape:
            raise ValueError(f"action has {a.size} entries, expected {self.last_action.size}")
        finite = np.isfinite(a).all()
        np.clip(a if finite else np.zeros_like(a), -self.action_clip, self.action_clip, out=self.last_action)
        if self.clock is not None:
            self.clock.step(self.gait_params[0])
        return self.last_action

    def field(self, name: str) -> np.ndarray:
        """The current values of one field (a view into the buffer)."""
        if name not in self._slices:
            raise KeyError(f"the policy reads no field {name!r}; it reads {[f[0] for f in self.fields]}")
        return self._obs[self._slices[name]]

    def update_command(self, command: Mapping[str, float] | Sequence[float]) -> None:
        """Set (v_x, v_y, ω_z) from a 3-sequence or a ``{"vx", "vy", "wz"}`` mapping (missing keys kept)."""
        if isinstance(command, Mapping):
            vals = [command.get(k, self.command[i]) for i, k in enumerate(("vx", "vy", "wz"))]
        else:
            vals = list(command)
        arr = np.asarray(vals, dtype=np.float64)
        if arr.shape != (3,) or not np.isfinite(arr).all():
            raise ValueError(f"command={command!r} must be 3 finite numbers (v_x m/s, v_y m/s, w_z rad/s)")
        self.command[:] = arr
