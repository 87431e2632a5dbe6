"""Every failure of the control loop ends in the safe stop, on the wire: a policy that raises mid-run,
a serial device that vanishes (pty closed), a read side that fails, Ctrl-C on the command line.

The "drivers" are :class:`PtyDrivers`: a thread on the master side of a pseudo-terminal that streams
JOINT_STATE and IMU_SAMPLE at 200 Hz (a still, level robot whose joints jump to their RUN targets)
and decodes every JOINT_COMMAND the controller writes to the slave side, through the real
:class:`~wlocomotion.runtime.io.link.SerialLink` — no simulator.
"""

import hashlib
import json
import os
import select
import shutil
import signal
import subprocess
import sys
import threading
import time
import tty
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from wlocomotion.runtime import DriveMode, FrameDecoder, JointCommand, JointState
from wlocomotion.runtime.cli import run_cli
from wlocomotion.runtime.control.controller import Controller, ControllerConfig, Phase
from wlocomotion.runtime.control.deployment import DEFAULT_IMU_SCALE, load_bundle, mid_travel_calibration
from wlocomotion.runtime.io.link import SerialLink

REPO = Path(__file__).resolve().parent.parent
BLIND = REPO / "docs/results/models/trot_blind_cpu"
FAST = ["--ramp", "0.2", "--settle", "0.1", "--echo", "0"]


class PtyDrivers:
    """Fake joint drivers + IMU board on a pty master (see the module docstring).

    Args:
        pose: ``(N,)`` initial joint angles [rad].
        vanish_after: Number of commands after which the master is closed (the device disappears).
    """

    def __init__(self, pose, *, vanish_after: int | None = None):
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self.master, False)
        self.port = os.ttyname(self._slave)
        self.pose = np.asarray(pose, dtype=np.float64).copy()
        self.cal = mid_travel_calibration([f"j{i}" for i in range(len(self.pose))])
        self.commands: list[tuple[float, JointCommand]] = []
        self.vanish_after, self.vanished_at = vanish_after, None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def start(self):
        self._t0 = time.perf_counter()
        self._thread.start()
        return self

    def _loop(self):
        dec, k, seq = FrameDecoder(), 0, 0
        while not self._stop.is_set():
            now = time.perf_counter()
            if self.vanish_after is not None and len(self.commands) >= self.vanish_after:
                os.close(self.master)
                self.vanished_at = now
                return
            stamp = round((now - self._t0) * 1e6) + 1
            adc = tuple(int(a) for a in self.cal.angle_to_adc(self.pose))
            frames = JointState(stamp, adc, seq=seq).encode()
            frames += DEFAULT_IMU_SCALE.make_sample(
                stamp, (0.0, 0.0, 9.80665), (0.0, 0.0, 0.0), seq=(seq + 1) & 0xFF
            ).encode()
            seq = (seq + 2) & 0xFF
            try:
                os.write(self.master, frames)
            except (BlockingIOError, OSError):
                pass
            deadline = self._t0 + (k + 1) * 0.005
            while (left := deadline - time.perf_counter()) > 0:
                select.select([self.master], [], [], left)
                try:
                    data = os.read(self.master, 4096)
                except (BlockingIOError, OSError):
                    data = b""
                for msg in dec.feed(data):
                    if isinstance(msg, JointCommand):
                        self.commands.append((time.perf_counter(), msg))
                        if msg.mode == DriveMode.RUN:
                            self.pose[:] = msg.targets
            k += 1

    def modes(self) -> list[DriveMode]:
        return [c.mode for _, c in self.commands]

    def close(self):
        self._stop.set()
        self._thread.join(timeout=2)
        for fd in ((self.master,) if self.vanished_at is None else ()) + (self._slave,):
            try:
                os.close(fd)
            except OSError:
                pass


def _default_pose():
    return np.asarray(json.loads((BLIND / "deploy.json").read_text())["default_joint_pos"])


class RaiseAfter(nn.Module):
    """Zeros for ``calls`` calls, then ``RuntimeError`` (a policy failing mid-run)."""

    def __init__(self, calls: int):
        super().__init__()
        self.limit = calls
        self.register_buffer("count", torch.zeros(1))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        self.count.add_(1.0)
        if bool(self.count[0] > self.limit):
            raise RuntimeError("policy failed on purpose")
        return torch.zeros(obs.shape[0], 12)


def _bundle_with(policy: nn.Module, folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    torch.jit.script(policy).save(str(folder / "policy.pt"))
    meta = json.loads((BLIND / "deploy.json").read_text())
    meta["policy_sha256"] = hashlib.sha256((folder / "policy.pt").read_bytes()).hexdigest()
    (folder / "deploy.json").write_text(json.dumps(meta))
    return folder


def _summary(out: str) -> dict:
    return json.loads(out.strip().splitlines()[-1])


def test_policy_raising_mid_run_ends_in_hold_then_limp_on_the_wire(tmp_path, capsys):
    # 3 dry calls at load + 3 in the controller, then 25 policy cycles; the 26th raises
    bundle = _bundle_with(RaiseAfter(6 + 25), tmp_path / "raising")
    drivers = PtyDrivers(_default_pose()).start()
    try:
        status = run_cli(["--deploy", str(bundle), "--port", drivers.port, "--seconds", "6", *FAST])
        time.sleep(0.05)
    finally:
        drivers.close()
    out, err = capsys.readouterr()
    summary = _summary(out)
    assert status == 1
    assert summary["error"] == "controller error: RuntimeError: policy failed on purpose"
    assert "policy failed on purpose" in err and "Traceback" not in out + err
    modes = drivers.modes()
    first_hold = modes.index(DriveMode.HOLD)
    assert modes[first_hold - 1] == DriveMode.RUN and set(modes[:first_hold]) == {DriveMode.RUN}
    # 25 policy cycles sent RUN after the ramp (0.2 s) and settle (0.1 s): ≈ 30 + 25 RUN commands in all
    assert 45 <= first_hold <= 70, first_hold
    assert modes[-1] == DriveMode.LIMP and set(modes[first_hold:-1]) <= {DriveMode.HOLD, DriveMode.LIMP}
    t_hold = drivers.commands[first_hold][0]
    t_limp = next(t for t, c in drivers.commands if c.mode == DriveMode.LIMP)
    assert 0.45 <= t_limp - t_hold <= 0.7, t_limp - t_hold  # HOLD for stop_hold_s = 0.5 s, then LIMP
    assert modes[first_hold:].count(DriveMode.HOLD) >= 40  # HOLD re-sent every cycle meanwhile
    assert summary["stop_mode"] == "LIMP" and summary["send_errors"] == 0


def test_vanished_serial_device_ends_in_a_best_effort_safe_stop(capsys):
    drivers = PtyDrivers(_default_pose(), vanish_after=60).start()  # gone during the policy phase (after 0.6 s)
    try:
        t0 = time.perf_counter()
        status = run_cli(["--deploy", str(BLIND), "--port", drivers.port, "--seconds", "6", *FAST])
        elapsed = time.perf_counter() - t0
    finally:
        drivers.close()
    out, err = capsys.readouterr()
    summary = _summary(out)
    assert status == 1 and elapsed < 4.0, (elapsed, summary["stop_reason"], drivers.vanished_at, drivers.modes()[-3:])
    assert summary["error"] == "link error: OSError: [Errno 5] Input/output error", summary["error"]
    assert "link error" in err and "Traceback" not in out + err
    # the drivers saw RUN until they vanished; the stop writes were tried (HOLD, LIMP) and failed: no wire left
    assert drivers.modes().count(DriveMode.RUN) >= 55 and len(drivers.modes()) == 60, summary
    assert summary["send_errors"] >= 2 and summary["stop_mode"] == "LIMP"
    assert summary["phase"] == "STOPPED"


def test_read_side_failure_sends_hold_then_limp_over_the_pty():
    """``link.poll`` raises EIO while the write side still works: the stop reaches the drivers."""
    policy, meta = load_bundle(BLIND)
    drivers = PtyDrivers(_default_pose()).start()
    link = SerialLink(drivers.port)
    ctl = Controller(
        link,
        policy,
        meta,
        config=ControllerConfig(ramp_s=0.2, settle_s=0.1),
        calibration=mid_travel_calibration(meta["joint_names"]),
    )
    real_poll, t_fail = link.poll, []

    def poll():
        if ctl.phase is Phase.POLICY and ctl._policy_cycles >= 10:
            t_fail.append(time.perf_counter())
            raise OSError(5, "Input/output error")
        return real_poll()

    link.poll = poll
    try:
        summary = ctl.run(5.0)
        time.sleep(0.05)
    finally:
        link.close()
        drivers.close()
    assert summary["error"] == "link error: OSError: [Errno 5] Input/output error"
    modes = drivers.modes()
    first_hold = modes.index(DriveMode.HOLD)
    assert set(modes[:first_hold]) == {DriveMode.RUN} and modes[-1] == DriveMode.LIMP
    assert drivers.commands[first_hold][0] - t_fail[0] < 0.02  # HOLD leaves at once
    t_limp = next(t for t, c in drivers.commands if c.mode == DriveMode.LIMP)
    assert 0.45 <= t_limp - drivers.commands[first_hold][0] <= 0.7
    assert [e["kind"] for e in ctl.events][-3:] == ["error", "stop_hold", "stop_limp"]


def test_ctrl_c_sends_the_safe_stop_prints_one_summary_and_exits_0(tmp_path):
    drivers = PtyDrivers(_default_pose()).start()
    try:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "wlocomotion.runtime",
                "--deploy",
                str(BLIND),
                "--port",
                drivers.port,
                "--vx",
                "0.5",
                "--status-every",
                "0.5",
                *FAST,
            ],
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        deadline = time.perf_counter() + 60
        while not any(c.mode == DriveMode.RUN for _, c in drivers.commands[-1:]) and time.perf_counter() < deadline:
            time.sleep(0.05)
        time.sleep(1.5)  # in the policy phase
        n_before = len(drivers.commands)
        t_int = time.perf_counter()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
        drivers.close()
    assert proc.returncode == 0, err
    assert "Traceback" not in out + err and "KeyboardInterrupt" not in out + err
    lines = out.strip().splitlines()
    summary = json.loads(lines[-1])
    assert summary["stop_reason"] == "interrupted (Ctrl-C)" and summary["interrupted"] and summary["error"] is None
    assert lines[-2].startswith("stopped: interrupted (Ctrl-C) -- STOPPED LIMP")
    assert sum(line.startswith("t ") for line in lines) >= 2  # status lines while it ran
    after = [(t, c.mode) for t, c in drivers.commands[n_before:]]
    first_hold = next(t for t, m in after if m == DriveMode.HOLD)
    assert first_hold - t_int < 0.1
    assert after[-1][1] == DriveMode.LIMP and 0.45 <= after[-1][0] - first_hold <= 0.8


@pytest.mark.parametrize("case", ["list", "truncated"])
def test_refusals_exit_2_without_traceback_and_send_nothing(tmp_path, case):
    bundle = tmp_path / "b"
    shutil.copytree(BLIND, bundle)
    if case == "list":
        (bundle / "deploy.json").write_text("[1, 2]")
    else:
        data = (bundle / "policy.pt").read_bytes()[:5000]
        (bundle / "policy.pt").write_bytes(data)
        meta = json.loads((BLIND / "deploy.json").read_text())
        meta["policy_sha256"] = hashlib.sha256(data).hexdigest()
        (bundle / "deploy.json").write_text(json.dumps(meta))
    drivers = PtyDrivers(_default_pose()).start()
    try:
        result = subprocess.run(
            [sys.executable, "-m", "wlocomotion.runtime", "--deploy", str(bundle), "--port", drivers.port],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=60,
        )
    finally:
        drivers.close()
    assert result.returncode == 2 and "Traceback" not in result.stderr + result.stdout
    expected = {
        "list": f"{bundle / 'deploy.json'}: holds a JSON list",
        "truncated": f"{bundle / 'policy.pt'}: cannot be loaded as TorchScript",
    }[case]
    assert result.stderr.startswith(f"error: {expected}"), result.stderr
    assert drivers.commands == []
