"""``DigitalTwin``: the robot mirrored into a simulator in real time, beside a shadow simulation of its commands.

Sources: a live link — wrap it with :meth:`DigitalTwin.tap` and give the tap to the
:class:`~wlocomotion.runtime.control.controller.Controller` (the tap forwards ``poll``/``send``/everything else
unchanged and copies each decoded message to the twin; the controller behaves as without it) — or a
cycle log of the controller (:meth:`DigitalTwin.replay`, :func:`~wlocomotion.runtime.io.cyclelog.load_log`).

- **Mirror** (kinematic, no dynamics): every JOINT_STATE (ADC counts → angles through the encoder
  calibration) and IMU_SAMPLE (→ the twin's own :class:`~wlocomotion.runtime.sensing.attitude.AttitudeKalmanFilter`,
  calibrated still over its first ``gyro_calibration_s`` as the controller's) sets the joint angles and the
  base orientation of a 1-world :class:`~wlocomotion.sim.BatchedWorld` (``reset`` with explicit state:
  forward kinematics, no stepping). Base x, y = 0; height from the shadow (``base_height="shadow"``) or
  the robot's nominal standing height (``"standing"``).
- **Shadow** (dynamics): every JOINT_COMMAND steps a second BatchedWorld one control period with the
  drive semantics of the drivers (RUN: the targets; HOLD: the angles at entry; LIMP: the current
  angles, damping only). It starts at the first command from the mirrored pose, feet on the ground,
  settled ``shadow_settle_s`` holding that pose.
- **Reports** (:meth:`DigitalTwin.summary`): per-joint tracking error mirror − shadow (RMS, max [rad]) and
  roll/pitch error [deg], compared when each command arrives (before it is simulated); the end-to-end
  mirroring latency per sensor sample, ``time.perf_counter`` from its arrival (just before the ``poll``
  that decoded it, or the replay reading it) to the mirrored model holding it (p50/p99/max [ms]); the
  same from the device time stamp, relative to the fastest sample (the link's constant offset removed).
  :meth:`DigitalTwin.write_report` writes ``twin.png`` and ``twin_summary.json``.

Live, :meth:`DigitalTwin.start` processes messages in a background thread (the control loop only
appends to a queue); without it each message is processed inside ``poll``. Newton is imported when a
twin is made, not when this module is imported (the robot-side package imports without the simulator).

Offline: ``python -m wlocomotion.hil.twin --log run.npz --deploy docs/results/models/trot_blind_cpu --out twin/``.
"""

from __future__ import annotations

import argparse
import json
import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..runtime.control.deployment import DEFAULT_IMU_SCALE, mid_travel_calibration
from ..runtime.io.messages import DriveMode, ImuSample, JointCommand, JointState
from ..runtime.sensing.attitude import AttitudeFilterConfig
from ..runtime.sensing.imu import Mpu6050Scale
from ..runtime.sensing.sensors import EncoderCalibration
from ..runtime.sensing.state import SensorState

__all__ = ["DigitalTwin", "TwinConfig", "TwinTap", "main", "quat_from_rpy", "rpy_from_quat"]


@dataclass
class TwinConfig:
    """Options of :class:`DigitalTwin` (SI units)."""

    robot: str | None = None
    """Robot folder of :data:`wlocomotion.assets.ROBOTS_DIR` (default: deploy.json's ``robot``)."""
    physics_dt: float = 0.005
    """Shadow physics step [s]; must divide the control period."""
    base_height: str = "shadow"
    """Mirror base height: ``"shadow"`` (the shadow's, once it runs) or ``"standing"`` (nominal height)."""
    shadow: bool = True
    """Run the shadow simulation."""
    shadow_settle_s: float = 0.1
    """Simulated time the shadow settles on the ground, holding the mirrored pose, before its first command [s]."""
    gyro_calibration_s: float = 0.2
    """Still time calibrating the twin's attitude filter [s] (as the controller's)."""
    attitude: AttitudeFilterConfig = field(
        default_factory=lambda: AttitudeFilterConfig(r_measure=math.radians(2.0) ** 2)
    )
    """Attitude filter noise model (the controller's default)."""
    imu_scale: Mpu6050Scale = DEFAULT_IMU_SCALE
    """IMU full-scale ranges."""


def rpy_from_quat(q) -> tuple[float, float, float]:
    """Z-Y-X (roll, pitch, yaw) [rad] of the xyzw quaternion ``q``."""
    x, y, z, w = (float(v) for v in q)
    return (
        math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
        math.asin(min(max(2 * (w * y - z * x), -1.0), 1.0)),
        math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)),
    )


def quat_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """``(4,)`` xyzw quaternion of the Z-Y-X angles [rad]."""
    cr, sr, cp, sp = math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array(
        [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ]
    )


def _stats_ms(values) -> dict[str, float]:
    v = np.asarray(values, dtype=np.float64) * 1e3
    if not v.size:
        return {"count": 0, "p50": math.nan, "p99": math.nan, "max": math.nan, "mean": math.nan}
    return {
        "count": int(v.size),
        "p50": float(np.percentile(v, 50)),
        "p99": float(np.percentile(v, 99)),
        "max": float(v.max()),
        "mean": float(v.mean()),
    }


class TwinTap:
    """A link that copies what passes through it to a :class:`DigitalTwin` (see :meth:`DigitalTwin.tap`).

    ``poll`` returns the wrapped link's messages unchanged; ``send`` sends first, then copies JOINT_COMMANDs;
    every other attribute (``fileno``, ``decoder_stats``, ``close``, ...) is the wrapped link's.
    """

    def __init__(self, link, twin: DigitalTwin):
        self._link, self._twin = link, twin

    def poll(self):
        arrival = self._twin.clock()
        messages = self._link.poll()
        if messages:
            self._twin.feed(messages, arrival=arrival)
        return messages

    def send(self, message) -> None:
        self._link.send(message)
        if isinstance(message, JointCommand):
            self._twin.feed([message], arrival=self._twin.clock())

    def __getattr__(self, name):
        if name in ("_link", "_twin"):  # not set yet (copy, unpickling): no recursion
            raise AttributeError(name)
        return getattr(self._link, name)


class DigitalTwin:
    """Mirror + shadow of the robot described by ``meta`` (see the module docstring).

    Args:
        meta: The parsed ``deploy.json`` (joint names, control rate, robot).
        calibration: Encoder calibration of the live stream; default
            :func:`~wlocomotion.runtime.control.deployment.mid_travel_calibration`.
        config: Options.
        clock: Time source [s] (``time.perf_counter``).

    Raises:
        ValueError: An unknown ``base_height``, a ``physics_dt`` that does not divide the control period,
            or joints that differ between the bundle, the calibration and the robot model.
    """

    def __init__(
        self,
        meta: dict,
        *,
        calibration: EncoderCalibration | None = None,
        config: TwinConfig | None = None,
        clock=time.perf_counter,
    ):
        self.config = cfg = config or TwinConfig()
        self.clock = clock
        self.joint_names = list(meta["joint_names"])
        self.control_dt = 1.0 / float(meta["control_rate_hz"])
        if cfg.base_height not in ("shadow", "standing"):
            raise ValueError(f"base_height={cfg.base_height!r} must be 'shadow' or 'standing'")
        substeps = self.control_dt / cfg.physics_dt if cfg.physics_dt > 0 else math.nan
        if not (substeps >= 1 and abs(substeps - round(substeps)) < 1e-6):
            raise ValueError(f"physics_dt={cfg.physics_dt} must divide the control period {self.control_dt} s")
        self.calibration = calibration or mid_travel_calibration(self.joint_names)
        if list(self.calibration.joint_names) != self.joint_names:
            raise ValueError(
                f"calibration joints {list(self.calibration.joint_names)} differ from the bundle's {self.joint_names}"
            )
        self.sensors = SensorState(
            self.calibration,
            cfg.imu_scale,
            cfg.attitude,
            velocity_cutoff_hz=None,
            gyro_calibration_s=cfg.gyro_calibration_s,
        )
        """The twin's own joint/attitude state from the stream (its filter, not the controller's)."""
        import torch

        from ..robots import load_robot
        from ..sim import BatchedWorld  # the simulator is imported only here

        self._torch = torch
        self.spec = spec = load_robot(cfg.robot or meta.get("robot") or "trot12")
        if list(spec.joint_names) != self.joint_names:
            raise ValueError(
                f"robot {spec.name} joints {list(spec.joint_names)} differ from the bundle's {self.joint_names}"
            )
        self.mirror = BatchedWorld(spec, 1, device="cpu", sim_dt=cfg.physics_dt, substeps=1)
        """The kinematic mirror (1 world, only ``reset`` with explicit state)."""
        self.shadow = (
            BatchedWorld(spec, 1, device="cpu", sim_dt=cfg.physics_dt, substeps=round(substeps)) if cfg.shadow else None
        )
        """The shadow simulation (1 world stepped once per command), or ``None``."""
        self._q = torch.zeros(1, spec.num_joints)
        self._pos = torch.tensor([[0.0, 0.0, spec.nominal_base_height]])
        self._quat = torch.tensor([[0.0, 0.0, 0.0, 1.0]])
        self._queue: deque = deque()
        self._wake = threading.Condition()
        self._thread: threading.Thread | None = None
        self._running = False
        self.error: BaseException | None = None
        """Exception that ended the background thread, if any."""
        self.latency: list[float] = []
        """Per sensor sample: arrival → mirrored model updated [s]."""
        self._stamp_lag: list[tuple[float, float]] = []  # (updated - stamp, arrival - stamp) [s]
        self.joint_history: list[tuple[int, float, np.ndarray]] = []
        """``(device stamp [µs], updated [s], mirrored joint angles (N,) [rad])`` per mirror update: the stamp is the
        newest JOINT_STATE of the batch, whose angles the mirror shows (a lagging twin skips the older ones)."""
        self.attitude_history: list[tuple[int, float, float, float]] = []
        """``(device stamp [µs], updated [s], roll, pitch [rad])`` per mirror update, stamped by its newest IMU sample."""
        self.tracking: list[tuple] = []
        """``(t [s], mode, mirror q (N,), shadow q (N,), mirror (roll, pitch), shadow (roll, pitch))`` per command."""
        self._shadow_mode, self._shadow_targets, self._hold = DriveMode.LIMP, None, None
        self._shadow_started = False
        self._rpy, self._commanded = (0.0, 0.0, 0.0), False
        self._replay_command: tuple[DriveMode, np.ndarray] | None = None  # the drivers' last command in a replay

    # --- live input ----------------------------------------------------------------------------------
    def tap(self, link) -> TwinTap:
        """Wrap ``link`` (give the result to the Controller): its messages are copied to this twin."""
        return TwinTap(link, self)

    def start(self) -> DigitalTwin:
        """Process fed messages in a background thread from now on."""
        if self._thread is None:
            self._running = True
            self._thread = threading.Thread(target=self._loop, name="DigitalTwin", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread and process what is still queued."""
        if self._thread is not None:
            with self._wake:
                self._running = False
                self._wake.notify()
            self._thread.join(timeout=5.0)
            self._thread = None
        self._process(self._take())
        if self.error is not None:
            raise RuntimeError(f"digital twin thread failed: {self.error!r}") from self.error

    def __enter__(self) -> DigitalTwin:  # noqa: PYI034
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def feed(self, messages, *, arrival: float | None = None) -> None:
        """Take decoded messages that arrived at ``arrival`` (clock time; default now); thread-safe."""
        arrival = self.clock() if arrival is None else arrival
        if self._thread is None:
            self._process([(arrival, m) for m in messages])
            return
        with self._wake:
            self._queue.extend((arrival, m) for m in messages)
            self._wake.notify()

    def feed_timed(self, items) -> None:
        """Take ``(arrival, message)`` pairs, each with its own arrival (clock time [s]), as one batch: the
        mirror is written once for the batch's sensor samples (and before each command); thread-safe."""
        if self._thread is None:
            self._process(list(items))
            return
        with self._wake:
            self._queue.extend(items)
            self._wake.notify()

    def _take(self) -> list:
        items = []
        while self._queue:
            items.append(self._queue.popleft())
        return items

    def _loop(self) -> None:
        try:
            while True:
                with self._wake:
                    while self._running and not self._queue:
                        self._wake.wait(0.05)
                    if not self._running:
                        return
                    items = self._take()
                self._process(items)
        except BaseException as err:  # noqa: BLE001 — surfaced by stop()
            self.error = err

    def _process(self, items) -> None:
        """Sensor samples update the state; the mirror is written once per batch (and before each command)."""
        pending: list[tuple[float, int, bool]] = []  # (arrival, stamp, is_joint_state)
        for arrival, msg in items:
            if isinstance(msg, JointState):
                if self.sensors.on_joint_state(msg) is None:
                    pending.append((arrival, msg.timestamp_us, True))
            elif isinstance(msg, ImuSample):
                self.sensors.on_imu(msg)
                if self.sensors.calibrated:
                    pending.append((arrival, msg.timestamp_us, False))
            elif isinstance(msg, JointCommand):
                self._flush(pending)
                pending = []
                self._on_command(msg.mode, msg.targets, arrival)
        self._flush(pending)

    def _flush(self, pending) -> None:
        if not pending or self.sensors.joint_pos is None:
            return
        rpy = self.sensors.attitude.attitude if self.sensors.calibrated else (0.0, 0.0, 0.0)
        updated = self._write_mirror(self.sensors.joint_pos, rpy)
        q = self.mirror.joint_pos[0].double().numpy().copy()
        for arrival, stamp, _ in pending:
            self.latency.append(updated - arrival)
            self._stamp_lag.append((updated - stamp * 1e-6, arrival - stamp * 1e-6))
        # the mirror shows the newest sample of each kind; older ones in the batch were superseded, never shown
        joint_stamps = [stamp for _, stamp, is_joint in pending if is_joint]
        imu_stamps = [stamp for _, stamp, is_joint in pending if not is_joint]
        if joint_stamps:
            self.joint_history.append((joint_stamps[-1], updated, q))
        if imu_stamps:
            self.attitude_history.append((imu_stamps[-1], updated, float(rpy[0]), float(rpy[1])))
        self._ensure_shadow()

    # --- the two simulations ---------------------------------------------------------------------------
    def _write_mirror(self, q, rpy) -> float:
        """Set the mirror's joint angles and base orientation; returns the clock time it holds them."""
        torch = self._torch
        self._q[0] = torch.as_tensor(q, dtype=torch.float32)
        self._quat[0] = torch.as_tensor(quat_from_rpy(*rpy), dtype=torch.float32)
        if self.config.base_height == "shadow" and self._shadow_started:
            self._pos[0, 2] = self.shadow.base_pos[0, 2]
        self.mirror.reset(joint_pos=self._q, base_pos=self._pos, base_quat=self._quat)
        self._rpy = tuple(float(v) for v in rpy)
        return self.clock()

    def _ensure_shadow(self) -> None:
        """At the first mirrored pose (after its latency is taken): the shadow there, lowest foot on the ground,
        settled holding that pose. Its joints are set to the mirror's again at the first command."""
        if self.shadow is None or self._shadow_started:
            return
        torch, sh = self._torch, self.shadow
        q = self._q.clone()
        quat = torch.as_tensor(quat_from_rpy(self._rpy[0], self._rpy[1], 0.0), dtype=torch.float32).view(1, 4)
        pos = torch.tensor([[0.0, 0.0, self.spec.nominal_base_height]])
        sh.reset(joint_pos=q, base_pos=pos, base_quat=quat)
        pos[0, 2] -= float(sh.foot_pos[0, :, 2].min()) - self.spec.foot_radius - 0.002
        sh.reset(joint_pos=q, base_pos=pos, base_quat=quat)
        for _ in range(round(self.config.shadow_settle_s / self.control_dt)):
            sh.step(q)
        self._shadow_started = True

    def _on_command(self, mode, targets, t: float) -> None:
        if self.shadow is None or not self._shadow_started:
            return
        torch, sh = self._torch, self.shadow
        if not self._commanded:  # the robot may have moved since the shadow settled: take its joints again
            sh.reset(joint_pos=self._q.clone(), base_pos=sh.base_pos.clone(), base_quat=sh.base_quat.clone())
            self._commanded = True
        sq = sh.joint_pos[0].double().numpy().copy()
        s_rpy = rpy_from_quat(sh.base_quat[0])
        mode = DriveMode(mode)
        self.tracking.append(
            (t, int(mode), self.mirror.joint_pos[0].double().numpy().copy(), sq, self._rpy[:2], s_rpy[:2])
        )
        if (
            mode == DriveMode.RUN
            and targets is not None
            and len(targets) == self.spec.num_joints
            and np.isfinite(targets).all()
        ):
            self._shadow_targets = np.asarray(targets, dtype=np.float64)
        elif mode == DriveMode.HOLD and self._shadow_mode != DriveMode.HOLD:
            self._hold = sq
        self._shadow_mode = mode
        target = {DriveMode.RUN: self._shadow_targets, DriveMode.HOLD: self._hold}.get(mode)
        sh.step(torch.as_tensor(sq if target is None else target, dtype=torch.float32).view(1, -1))

    # --- offline input ---------------------------------------------------------------------------------
    def replay(self, log) -> dict:
        """Run a cycle log (path or :func:`load_log` dict) through the twin as fast as it goes; returns :meth:`summary`.

        Each cycle's logged ``joint_pos`` and ``rpy`` (the controller's own estimates) set the mirror; its
        command (``mode``, ``target``; cycles that sent nothing repeat the drivers' last command) steps the
        shadow. Latency here is the processing time from reading the record to the mirror holding it.

        Raises:
            ValueError: The log lacks a field the twin needs, or its joint count differs from the bundle's.
        """
        if not isinstance(log, dict):
            from ..runtime.io.cyclelog import load_log

            log = load_log(log)
        missing = [k for k in ("t", "mode", "target", "joint_pos", "rpy") if k not in log]
        if missing:
            raise ValueError(f"log lacks fields {missing} (a Controller cycle log has them)")
        if log["joint_pos"].shape[1:] != (len(self.joint_names),):
            raise ValueError(
                f"log joint_pos has shape {log['joint_pos'].shape[1:]}, the bundle has {len(self.joint_names)} joints"
            )
        for i in range(len(log["t"])):
            self.replay_cycle(log["t"][i], log["joint_pos"][i], log["rpy"][i], log["mode"][i], log["target"][i])
        return self.summary()

    def replay_cycle(self, t: float, joint_pos, rpy, mode: float, target) -> bool:
        """One cycle of a log (see :meth:`replay`): ``t`` [s], ``joint_pos`` ``(N,)`` [rad], ``rpy`` ``(3,)`` [rad],
        ``mode`` (the :class:`DriveMode` sent, NaN or < 0 for none: the drivers' last command repeats) and
        ``target`` ``(N,)`` [rad]. Returns whether the mirror was updated (``joint_pos`` finite)."""
        arrival = self.clock()
        q, rpy = np.asarray(joint_pos, dtype=np.float64), np.asarray(rpy, dtype=np.float64)
        if not np.isfinite(q).all():
            return False
        rpy = rpy if np.isfinite(rpy).all() else np.zeros(3)
        updated = self._write_mirror(q, rpy)
        self.latency.append(updated - arrival)
        self._ensure_shadow()
        m = int(mode) if np.isfinite(mode) else -1
        if m >= 0:
            self._replay_command = (DriveMode(m), np.asarray(target, dtype=np.float64))
        if self._replay_command is not None:
            mode, target = self._replay_command
            self._on_command(mode, target if mode == DriveMode.RUN else None, float(t))
        return True

    def trim_history(self, keep: int) -> None:
        """Keep only the latest ``keep`` entries of every history (latency, joints, attitude, tracking):
        a twin that runs for hours (a live console) then holds bounded memory; :meth:`summary` covers what is kept."""
        for history in (self.latency, self._stamp_lag, self.joint_history, self.attitude_history, self.tracking):
            del history[: max(len(history) - int(keep), 0)]

    # --- results -----------------------------------------------------------------------------------------
    def summary(self) -> dict:
        """Latency and tracking statistics (see the module docstring); JSON-serialisable."""
        out = {
            "joint_names": self.joint_names,
            "sensor_samples": len(self.latency),
            "commands": len(self.tracking),
            "latency_ms": _stats_ms(self.latency),
        }
        if self._stamp_lag:
            lag = np.array(self._stamp_lag)
            out["latency_from_device_stamp_ms"] = _stats_ms(lag[:, 0] - lag[:, 1].min())
        if self.tracking:
            dq = np.array([r[2] - r[3] for r in self.tracking])
            drp = np.degrees(np.array([np.subtract(r[4], r[5]) for r in self.tracking]))
            out["tracking"] = {
                "joint_rms_rad": np.sqrt((dq**2).mean(0)).round(5).tolist(),
                "joint_max_rad": np.abs(dq).max(0).round(5).tolist(),
                "rms_rad": float(np.sqrt((dq**2).mean())),
                "max_rad": float(np.abs(dq).max()),
                "roll_rms_deg": float(np.sqrt((drp[:, 0] ** 2).mean())),
                "roll_max_deg": float(np.abs(drp[:, 0]).max()),
                "pitch_rms_deg": float(np.sqrt((drp[:, 1] ** 2).mean())),
                "pitch_max_deg": float(np.abs(drp[:, 1]).max()),
            }
        return out

    def write_report(self, out_dir, *, joints=(1, 2, 7), prefix: str = "twin") -> dict[str, Path]:
        """Write ``<prefix>.png`` (joints mirror vs shadow, attitude, latency histogram) and ``<prefix>_summary.json``.

        Args:
            out_dir: Folder (created).
            joints: Indices of the joints plotted.
            prefix: File name stem.

        Returns:
            ``{"plot": path, "summary": path}``.
        """
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from ..utils.figures import save_figure

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        summary = self.summary()
        fig, axes = plt.subplots(3, 1, figsize=(9, 9))
        if self.tracking:
            t = np.array([r[0] for r in self.tracking])
            t = t - t[0]
            for j, color in zip(joints, ("C0", "C1", "C2", "C3")):
                axes[0].plot(t, [r[2][j] for r in self.tracking], color=color, label=f"{self.joint_names[j]} mirror")
                axes[0].plot(t, [r[3][j] for r in self.tracking], color=color, ls="--", label="shadow")
            for k, (name, color) in enumerate((("roll", "C0"), ("pitch", "C1"))):
                axes[1].plot(t, np.degrees([r[4][k] for r in self.tracking]), color=color, label=f"{name} mirror")
                axes[1].plot(t, np.degrees([r[5][k] for r in self.tracking]), color=color, ls="--", label="shadow")
            for ax in axes[:2]:
                ax.legend(fontsize=7, ncol=3)
        axes[0].set(
            xlabel="t [s]", ylabel="joint angle [rad]", title="joints: mirror (robot) vs shadow (simulated commands)"
        )
        axes[1].set(xlabel="t [s]", ylabel="[deg]", title="base attitude")
        lat = summary["latency_ms"]
        axes[2].hist(np.asarray(self.latency) * 1e3, bins=60, color="C2")
        axes[2].set(
            xlabel="arrival → mirror updated [ms]",
            ylabel="samples",
            yscale="log",
            title=f"mirroring latency: p50 {lat['p50']:.3f} ms, p99 {lat['p99']:.3f} ms, max {lat['max']:.2f} ms",
        )
        fig.tight_layout()
        paths = {"plot": out / f"{prefix}.png", "summary": out / f"{prefix}_summary.json"}
        save_figure(fig, paths["plot"], dpi=90)
        paths["summary"].write_text(json.dumps(summary, indent=2) + "\n")
        return paths


def main(argv=None) -> dict:
    """Run a recorded controller log through the twin; write ``twin.png`` and ``twin_summary.json`` to ``--out``."""
    p = argparse.ArgumentParser(prog="python -m wlocomotion.hil.twin", description=main.__doc__)
    p.add_argument("--log", required=True, help="controller cycle log (.npz or .jsonl, ControllerConfig.log_path)")
    p.add_argument("--deploy", required=True, help="exported bundle folder (deploy.json)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--base-height", default="shadow", choices=("shadow", "standing"))
    p.add_argument("--no-shadow", action="store_true", help="mirror only")
    args = p.parse_args(argv)
    meta = json.loads((Path(args.deploy) / "deploy.json").read_text())
    twin = DigitalTwin(meta, config=TwinConfig(base_height=args.base_height, shadow=not args.no_shadow))
    twin.replay(args.log)
    paths = twin.write_report(args.out)
    summary = twin.summary()
    print(json.dumps({k: v for k, v in summary.items() if k != "joint_names"}, indent=1))
    print(f"wrote {paths['plot']} and {paths['summary']}")
    return summary


if __name__ == "__main__":
    main()
