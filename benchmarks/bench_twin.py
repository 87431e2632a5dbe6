"""Digital-twin benchmark on the CPU: end-to-end mirroring latency over a pty, tracking error, cost to the loop.

    python benchmarks/bench_twin.py [--seconds 6] [--write]

The :class:`~wlocomotion.runtime.control.controller.Controller` drives the
:class:`~wlocomotion.hil.virtual_robot.VirtualRobot` (child process, 200 Hz JOINT_STATE + IMU_SAMPLE,
encoder/IMU noise) over a real pty: stand-up ramp, then the blind policy walking at v_x = 0.5 m/s for
``--seconds``. The :class:`~wlocomotion.hil.twin.DigitalTwin` taps the link; three runs:

1. no twin (the loop's baseline timing),
2. twin in its background thread (the default: the loop only queues messages),
3. twin inline (each message mirrored inside the controller's ``poll``).

Mirroring latency = ``time.perf_counter`` from a sample's arrival (just before the ``poll`` that decoded
it) to the mirrored model holding it; also from the device time stamp relative to the fastest sample
(this adds the virtual robot's own scheduling lag). Tracking = mirror − shadow (the same commands
simulated with dynamics). Prints a markdown table; ``--write`` writes ``docs/results/bench_twin_cpu.md``
and the threaded run's plot ``docs/results/img/twin_pty.png``.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
os.environ.setdefault("WARP_CACHE_PATH", str(REPO / ".warp_cache"))

from wlocomotion.runtime import SerialLink
from wlocomotion.runtime.control.controller import Controller, ControllerConfig
from wlocomotion.runtime.control.deployment import load_bundle

BLIND = REPO / "docs/results/models/trot_blind_cpu"
OUT_MD = REPO / "docs/results/bench_twin_cpu.md"
OUT_PNG = REPO / "docs/results/img/twin_pty.png"
FAULTS = {"joint_noise_counts": 1.0, "gyro_noise_std": 0.01, "accel_noise_std": 0.1}


def run_once(robot, bundle, seconds: float, mode: str, twin=None) -> dict:
    """One walk; ``mode`` in ``("none", "thread", "inline")`` with a fresh ``twin`` (built beforehand, not timed)."""
    policy, meta = bundle
    calibration = robot.calibration
    robot.stop()
    robot.reset()
    robot.start()
    with SerialLink(robot.port) as link:
        ctl = Controller(
            link if twin is None else twin.tap(link),
            policy,
            meta,
            calibration=calibration,
            config=ControllerConfig(ramp_s=2.0, settle_s=0.5),
        )
        ctl.command = (0.5, 0.0, 0.0)
        if mode == "thread":
            twin.start()
        ctl.run(2.5 + seconds, hold_at_end=False)
        if twin is not None:
            twin.stop()
    if robot.error is not None:
        raise RuntimeError(robot.error)
    snap = robot.snapshot()
    return {
        "mode": mode,
        "attempts": 1,
        "timing": ctl.timing(),
        "stop": ctl.stop_reason,
        "walked": float(snap.base_pos[0]),
        "summary": None if twin is None else twin.summary(),
        "twin": twin,
    }


def _fmt(s: dict) -> str:
    return f"{s['p50']:.2f} / {s['p99']:.2f} / {s['max']:.2f}"


def report(results: list[dict], args, load: float) -> str:
    lines = [
        "# Digital-twin benchmark (CPU)",
        "",
        (
            f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores (load average {load:.2f} "
            f"at start, shared with other jobs); Python {platform.python_version()}, torch {torch.__version__}."
        ),
        "",
        f"Command: `python benchmarks/bench_twin.py --seconds {args.seconds:g} --write`",
        "",
        (
            "The Controller drives the VirtualRobot (child process; JOINT_STATE + IMU_SAMPLE at 200 Hz each, encoder "
            "noise 1 count, gyro 0.01 rad/s, accelerometer 0.1 m/s²) over a real pty: 2 s ramp, 0.5 s settle, then "
            f"the blind policy walking at v_x = 0.5 m/s for {args.seconds:g} s. The DigitalTwin taps the link "
            "(`Controller(twin.tap(link), ...)`): its mirror is a 1-world BatchedWorld set kinematically from every "
            "sample, its shadow a second one stepped with every command."
        ),
        "",
        "## Mirroring latency",
        "",
        (
            "Arrival (just before the `poll` that decoded the sample) → mirrored model updated, `time.perf_counter`; "
            "p50 / p99 / max [ms]. *From device stamp*: mirrored − device time stamp, minus the smallest such "
            "difference (the fastest sample = 0; includes the virtual robot's own scheduling lag on this box)."
        ),
        "",
        "| twin | samples | arrival → mirror [ms] | from device stamp [ms] | ≤ 20 ms at p99 |",
        "|---|---:|---:|---:|:---:|",
    ]
    for r in results:
        s = r["summary"]
        if s is None:
            continue
        lines.append(
            f"| {r['mode']} | {s['latency_ms']['count']} | {_fmt(s['latency_ms'])} | "
            f"{_fmt(s['latency_from_device_stamp_ms'])} | {'yes' if s['latency_ms']['p99'] <= 20 else 'no'} |"
        )
    lines += [
        "",
        "## Tracking: mirror (measured) − shadow (commands simulated)",
        "",
        "At each command, before it is simulated. RMS / max.",
        "",
        "| twin | commands | joints [rad] | worst joint RMS [rad] | roll [deg] | pitch [deg] |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for r in results:
        s = r["summary"]
        if s is None:
            continue
        t = s["tracking"]
        lines.append(
            f"| {r['mode']} | {s['commands']} | {t['rms_rad']:.4f} / {t['max_rad']:.3f} | "
            f"{max(t['joint_rms_rad']):.4f} | {t['roll_rms_deg']:.2f} / {t['roll_max_deg']:.2f} | "
            f"{t['pitch_rms_deg']:.2f} / {t['pitch_max_deg']:.2f} |"
        )
    lines += [
        "",
        "## Cost to the control loop",
        "",
        (
            "Controller timing with and without the twin, p50 / p99 / max [ms]; walked = base x at the end [m]; "
            "runs = attempts (a run starved into a safety stop by the shared box is repeated once)."
        ),
        "",
        "| twin | start error | compute | period | skipped | walked [m] | stop | runs |",
        "|---|---:|---:|---:|---:|---:|---|---:|",
    ]
    for r in results:
        t = r["timing"]
        lines.append(
            f"| {r['mode']} | {t['start_error_ms_p50']:.3f} / {t['start_error_ms_p99']:.2f} / "
            f"{t['start_error_ms_max']:.2f} | {t['compute_ms_p50']:.2f} / {t['compute_ms_p99']:.2f} / "
            f"{t['compute_ms_max']:.2f} | {t['period_ms_p50']:.2f} / {t['period_ms_p99']:.2f} / "
            f"{t['period_ms_max']:.2f} | {t['skipped_cycles']} | {r['walked']:.2f} | {r['stop'] or '—'} | {r['attempts']} |"
        )
    by = {r["mode"]: r for r in results}
    thr, inl = (by[m]["summary"]["latency_ms"] for m in ("thread", "inline"))
    cost = [by[m]["timing"]["compute_ms_p50"] for m in ("none", "thread", "inline")]
    lines += [
        "",
        "![twin](img/twin_pty.png)",
        "",
        (
            f"Reading: the thesis's twin lagged the robot by ~0.5 s; here a sample is in the mirrored model "
            f"{thr['p50']:.1f} ms (p50) after it arrives with the threaded twin, {inl['p50']:.1f} ms inline; the "
            f"p99 ({thr['p99']:.1f} / {inl['p99']:.1f} ms) "
            f"{'stays under' if max(thr['p99'], inl['p99']) <= 20 else 'does not stay under'} the 20 ms target on "
            "this loaded box. The "
            "work per sample is ~0.1–0.2 ms (ADC → angle, the attitude filter, one `BatchedWorld.reset` with "
            "explicit state, i.e. forward kinematics, no stepping); the rest is reading and decoding the batch "
            "and, threaded, the hand-over to the twin's thread: the GIL and the other jobs of this shared 2-core "
            "VM. The twin shares the controller's process: loop compute p50 "
            f"{cost[0]:.2f} ms without it, {cost[1]:.2f} ms threaded, {cost[2]:.2f} ms inline in this run (the "
            "other jobs on this box move these by about a millisecond between runs); on the Jetson give the twin "
            "its own core, "
            "or run it on a ground station from the recorded log. The shadow, the same commands simulated "
            "with dynamics (1 world, no noise, flat ground), stays about a hundredth of a radian RMS from the "
            "measured joints while walking; its roll/pitch error of a few degrees is the gait's body sway, "
            "which an open-loop simulation of the commands reproduces only roughly."
        ),
        "",
    ]
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=6.0, help="walking time after the ramp [s]")
    p.add_argument("--write", action="store_true", help="write docs/results/bench_twin_cpu.md and img/twin_pty.png")
    args = p.parse_args()
    from wlocomotion.hil.virtual_process import VirtualRobotProcess
    from wlocomotion.hil.virtual_robot import VirtualRobotConfig

    torch.set_num_threads(1)
    load = os.getloadavg()[0]
    bundle = load_bundle(BLIND)
    robot = VirtualRobotProcess(VirtualRobotConfig(**FAULTS))
    try:
        from wlocomotion.hil.twin import DigitalTwin

        results = []
        for mode in ("none", "thread", "inline"):
            for attempt in (1, 2):  # a run the shared box starved into a safety stop is repeated once
                twin = None if mode == "none" else DigitalTwin(bundle[1], calibration=robot.calibration)
                t0 = time.perf_counter()
                r = run_once(robot, bundle, args.seconds, mode, twin)
                r["attempts"] = attempt
                print(
                    f"{mode} (attempt {attempt}): {time.perf_counter() - t0:.1f} s, stop {r['stop']}", file=sys.stderr
                )
                if r["stop"] is None:
                    break
            results.append(r)
    finally:
        robot.close()
    text = report(results, args, load)
    print(text)
    if args.write:
        OUT_MD.write_text(text)
        paths = results[1]["twin"].write_report(OUT_PNG.parent, prefix="twin_pty")
        paths["summary"].unlink()  # the numbers are in the markdown
        print(f"wrote {OUT_MD} and {paths['plot']}", file=sys.stderr)


if __name__ == "__main__":
    main()
