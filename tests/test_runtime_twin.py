"""DigitalTwin: the Controller drives the VirtualRobot over a real pty, the twin taps the link.

The mirror is checked against the virtual robot's true state (joint angles from ``snapshot()``,
roll/pitch from ``trace()``) matched by the device time stamp; then the recorded cycle log goes
through the offline path (``python -m wlocomotion.hil.twin``).
"""

import json
import os
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from wlocomotion.hil.virtual_process import VirtualRobotProcess
from wlocomotion.hil.virtual_robot import VirtualRobotConfig
from wlocomotion.runtime import SerialLink
from wlocomotion.runtime.control.controller import Controller, ControllerConfig, Phase
from wlocomotion.runtime.control.deployment import load_bundle

pytestmark = pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs a POSIX pty")

REPO = Path(__file__).resolve().parent.parent
BLIND = REPO / "docs/results/models/trot_blind_cpu"
NOISE_COUNTS = 1.0  # encoder noise of the virtual robot [ADC counts, std]
LATENCY_P99_BOUND_S = 0.050  # the target is 20 ms (reported); the shared 2-core CI box gets a margin


def _stamp(sim_time: float) -> int:
    return round(sim_time * 1e6) & 0xFFFFFFFF  # VirtualRobot._stamp


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    """Stand up from lying for 3.5 s with the twin attached; snapshots of the truth every ~0.15 s."""
    from wlocomotion.hil.twin import DigitalTwin

    policy, meta = load_bundle(BLIND)
    log_path = tmp_path_factory.mktemp("twin") / "run.npz"
    robot = VirtualRobotProcess(
        VirtualRobotConfig(joint_noise_counts=NOISE_COUNTS, gyro_noise_std=0.01, accel_noise_std=0.1)
    )
    try:
        calibration = robot.calibration
        for _attempt in range(2):  # a run the shared 2-core box starves into a safety stop is repeated once
            twin = DigitalTwin(meta, calibration=calibration)
            robot.stop()
            robot.reset()
            robot.start()
            snaps, done = [], threading.Event()

            def sample(snaps=snaps, done=done):
                while not done.wait(0.15):
                    snaps.append(robot.snapshot())

            with SerialLink(robot.port) as link:
                ctl = Controller(
                    twin.tap(link),
                    policy,
                    meta,
                    calibration=calibration,
                    config=ControllerConfig(stand_only=True, ramp_s=1.5, settle_s=0.5, log_path=str(log_path)),
                )
                sampler = threading.Thread(target=sample)
                with twin:
                    sampler.start()
                    ctl.run(3.5, hold_at_end=False)
                    done.set()
                    sampler.join()
                ctl.close()
            trace = robot.trace()
            assert robot.error is None, robot.error
            if ctl.stop_reason is None:
                break
    finally:
        robot.close()
    return {
        "ctl": ctl,
        "twin": twin,
        "snaps": snaps,
        "trace": trace,
        "log": log_path,
        "meta": meta,
        "resolution": calibration.resolution,
    }


def test_mirror_joint_angles_match_the_robot(live):
    ctl, twin = live["ctl"], live["twin"]
    assert ctl.phase is Phase.STAND and ctl.stop_reason is None  # the tap did not disturb the controller
    history = {stamp: q for stamp, _, q in twin.joint_history}
    pairs = [(history[_stamp(s.sim_time)], s.joint_pos) for s in live["snaps"] if _stamp(s.sim_time) in history]
    assert len(pairs) >= 10, f"only {len(pairs)} of {len(live['snaps'])} snapshots matched a mirrored sample"
    err = np.abs(np.array([m - t for m, t in pairs]))
    # quantisation (half a count) + 4.5 sigma of the encoder noise, float32 model state
    tol = live["resolution"] * (0.5 + 4.5 * NOISE_COUNTS) + 1e-5
    print(
        f"mirror joints vs truth: {len(pairs)} samples, max |error| {err.max():.5f} rad "
        f"(tolerance {tol.max():.5f} rad), RMS {np.sqrt((err**2).mean()):.5f} rad"
    )
    assert (err <= tol).all()
    moved = np.ptp(np.array([t for _, t in pairs]), axis=0).max()
    assert moved > 0.5  # it compared a moving robot (stand-up ramp), not a still one


def test_mirror_attitude_matches_the_robot(live):
    twin, trace = live["twin"], live["trace"]
    history = {stamp: (r, p) for stamp, _, r, p in twin.attitude_history}
    rows = [(history[_stamp(t)], (r, p)) for t, _, _, _, r, p in trace if _stamp(t) in history]
    assert len(rows) > 30
    err = np.degrees(np.abs(np.array([np.subtract(m, tr) for m, tr in rows])))
    true_tilt = np.degrees(np.abs(np.array([tr for _, tr in rows]))).max(0)
    print(
        f"mirror roll/pitch vs truth: {len(rows)} samples, max |error| {err.max(0).round(2).tolist()} deg "
        f"(true |roll|, |pitch| up to {true_tilt.round(2).tolist()} deg)"
    )
    assert err.max() < 3.0


def test_mirroring_latency(live):
    twin = live["twin"]
    s = twin.summary()
    lat, dev = s["latency_ms"], s["latency_from_device_stamp_ms"]
    print(
        f"mirroring latency over the pty: p50 {lat['p50']:.3f} ms, p99 {lat['p99']:.3f} ms, max {lat['max']:.2f} ms "
        f"({lat['count']} samples); from the device stamp (fastest = 0): p50 {dev['p50']:.3f}, p99 {dev['p99']:.3f} ms; "
        f"tracking {s['tracking']['rms_rad']:.4f} rad RMS, roll/pitch {s['tracking']['roll_rms_deg']:.2f}/"
        f"{s['tracking']['pitch_rms_deg']:.2f} deg RMS; loop {live['ctl'].timing()}"
    )
    assert lat["count"] > 1000  # ~400 samples/s for ~3 s
    assert lat["p99"] < 1e3 * LATENCY_P99_BOUND_S
    assert s["commands"] > 200 and s["tracking"]["max_rad"] < 0.5  # the shadow follows the same stand-up


def test_offline_log_replay_writes_summary_and_plot(live, tmp_path):
    from wlocomotion.hil.twin import main

    summary = main(["--log", str(live["log"]), "--deploy", str(BLIND), "--out", str(tmp_path)])
    assert (tmp_path / "twin.png").stat().st_size > 10_000
    saved = json.loads((tmp_path / "twin_summary.json").read_text())
    assert saved["commands"] == summary["commands"] > 200
    tr = saved["tracking"]
    assert len(tr["joint_rms_rad"]) == 12 and tr["rms_rad"] < 0.1 and tr["pitch_max_deg"] < 10
    assert saved["latency_ms"]["p99"] < 20.0


def test_twin_rejects_bad_options(live):
    from wlocomotion.hil.twin import DigitalTwin, TwinConfig

    meta = live["meta"]
    with pytest.raises(ValueError, match="base_height='floor' must be 'shadow' or 'standing'"):
        DigitalTwin(meta, config=TwinConfig(base_height="floor"))
    with pytest.raises(ValueError, match="physics_dt=0.003 must divide the control period"):
        DigitalTwin(meta, config=TwinConfig(physics_dt=0.003))
    twin = DigitalTwin(meta, config=TwinConfig(shadow=False))
    with pytest.raises(ValueError, match="log lacks fields"):
        twin.replay({"t": np.zeros(3)})
    t0 = time.perf_counter()
    twin.replay(live["log"])
    assert twin.summary()["commands"] == 0 and time.perf_counter() - t0 < 10
