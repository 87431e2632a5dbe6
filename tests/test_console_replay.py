"""A cycle log replayed in the console: the twin, the traces and the state panel follow the log (no browser)."""

import json
import socket
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("viser", reason="the console extra is not installed (pip install -e '.[console]')")

from wlocomotion.console.feed import OPERATOR_STOP_REASON  # noqa: E402
from wlocomotion.console.replay import load_cycle_log, run_cli  # noqa: E402
from wlocomotion.runtime.control.controller import Controller, ControllerConfig  # noqa: E402
from wlocomotion.runtime.control.deployment import DEFAULT_IMU_SCALE, load_bundle, mid_travel_calibration  # noqa: E402
from wlocomotion.runtime.io.loopback import LoopbackRobot  # noqa: E402

BLIND = Path(__file__).resolve().parent.parent / "docs/results/models/trot_blind_cpu"


class FakeClock:
    t = 50.0

    def __call__(self) -> float:
        return self.t


def _record(path: Path) -> None:
    """2.5 s of a dry run on a fake clock (ramp, policy, the operator's stop at 1.5 s) logged to ``path``."""
    policy, meta = load_bundle(BLIND)
    clock = FakeClock()
    cal = mid_travel_calibration(meta["joint_names"])
    drivers = LoopbackRobot(cal, DEFAULT_IMU_SCALE, np.asarray(meta["default_joint_pos"]), clock=clock)
    config = ControllerConfig(ramp_s=0.4, settle_s=0.2, log_path=str(path))
    ctl = Controller(drivers, policy, meta, config=config, calibration=cal, clock=clock)
    for k in range(250):
        clock.t += 0.01
        if k == 150:
            ctl.request_safe_stop(OPERATOR_STOP_REASON)
        ctl.step(scheduled=clock.t)
    ctl.close()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_replay_drives_twin_traces_and_state(tmp_path):
    from wlocomotion.console.server import ConsoleServer

    torch.set_num_threads(1)
    _record(tmp_path / "run.jsonl")
    meta = json.loads((BLIND / "deploy.json").read_text())
    log = load_cycle_log(tmp_path / "run.jsonl", meta)
    server = ConsoleServer(meta, port=_free_port(), replay=True)
    try:
        summary = server.serve_replay(log, speed=20.0, keep_open_s=0.05)
        text = server.state_text()
    finally:
        server.close()
    run = np.isfinite(log["mode"]) & (log["mode"] >= 0) & np.isfinite(log["target"]).all(1)
    assert server.page.joints.count == int(run.sum()) > 120  # a command-vs-measured sample per RUN command
    assert server.page.attitude.count == len(log["t"]) == 250
    assert server.page.period.count == 249
    assert summary["commands"] >= 230  # the shadow stepped on every cycle from the first command on
    assert [e["kind"] for e in server.events] == [e["kind"] for e in log["events"]]
    print(text)
    assert "replay ended" in text and "**phase:** stopped" in text
    assert "STOPPED, LIMP" in text and f"last stop: {OPERATOR_STOP_REASON}" in text
    assert "link counters: not in a cycle log" in text


def _without_rpy(item: dict) -> dict:
    """A log line without the attitude field (a header: the schema without it)."""
    item = {k: v for k, v in item.items() if k != "rpy"}
    if "schema" in item:
        item["schema"] = {k: v for k, v in item["schema"].items() if k != "rpy"}
    return item


def test_replay_refuses_files_that_are_not_cycle_logs(tmp_path, capsys):
    _record(tmp_path / "run.jsonl")
    rows = (tmp_path / "run.jsonl").read_text().splitlines()
    cases = {
        "notes.txt": ("hello", "not a controller cycle log"),
        "notes.jsonl": ('{"hello": 1}', "not a controller cycle log (KeyError: 'type')"),
        "text.jsonl": ("hello", "not a controller cycle log (JSONDecodeError"),
        "header_only.jsonl": (rows[0], "the cycle log holds no cycles"),
        "no_rpy.jsonl": (
            "\n".join(json.dumps(_without_rpy(json.loads(r))) for r in rows[:5]),
            "lacks the fields ['rpy']",
        ),
    }
    for name, (content, message) in cases.items():
        (tmp_path / name).write_text(content + "\n")
        argv = ["--log", str(tmp_path / name), "--deploy", str(BLIND), "--port", str(_free_port()), "--keep-open", "1"]
        assert run_cli(argv) == 2
        err = capsys.readouterr().err
        assert f"{tmp_path / name}: " in err and message in err, (name, err)
    assert run_cli(["--log", str(tmp_path / "missing.npz"), "--deploy", str(BLIND)]) == 2
    assert "missing.npz: no such file" in capsys.readouterr().err


def test_trace_buffer_keeps_the_window_of_its_ring_oldest_first():
    from wlocomotion.console.page import TraceBuffer

    trace = TraceBuffer(2, window_s=1.0, capacity=5)
    assert [a.tolist() for a in trace.arrays()] == [[0.0]] * 3 and np.isnan(trace.last_t)
    trace.add(0.0, 1.0, float("nan"))  # a non-finite sample is not a point
    for i in range(8):  # 0.0 .. 2.1 s: the ring wraps once and keeps the last 5 samples
        trace.add(0.3 * i, i, -i)
    t, a, b = trace.arrays()
    assert t.tolist() == pytest.approx([1.2, 1.5, 1.8, 2.1])  # the samples of the last second
    assert a.tolist() == [4, 5, 6, 7] and b.tolist() == [-4, -5, -6, -7]
    assert trace.count == 8 and trace.last_t == pytest.approx(2.1)
