"""Robot-side controller: observation parity with GaitTrotEnv, bundle checks, ramp, clamps, watchdog, tilt.

Controller behaviour is tested against the in-process LoopbackRobot, mostly on a fake clock (exact,
no sleeping); the watchdog latency is measured in real time. The pty + simulator test is
tests/test_runtime_hil.py.
"""

import json
import math
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from wlocomotion.runtime import DriveMode
from wlocomotion.runtime.control.controller import Controller, ControllerConfig, Phase
from wlocomotion.runtime.control.deployment import (
    DEFAULT_IMU_SCALE,
    joint_limits,
    load_bundle,
    mid_travel_calibration,
)
from wlocomotion.runtime.control.safety import TargetLimiter, smoothstep
from wlocomotion.runtime.io.cyclelog import load_log
from wlocomotion.runtime.io.loopback import LoopbackRobot
from wlocomotion.runtime.sensing.observation import (
    GaitPhaseClock,
    JointVelocityEstimator,
    ObservationBuilder,
)

REPO = Path(__file__).resolve().parent.parent
TEACHER = REPO / "docs/results/models/trot_teacher"


class FakeClock:
    def __init__(self, t: float = 100.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


class ConstantPolicy(nn.Module):
    """Stands in for policy.pt: returns a fixed action (or alternates its sign)."""

    def __init__(self, value: float, alternate: bool = False):
        super().__init__()
        self.value, self.alternate = value, alternate
        self.register_buffer("sign", torch.ones(1))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if self.alternate:
            self.sign.mul_(-1.0)
        return torch.full((obs.shape[0], 12), self.value) * self.sign


@pytest.fixture(scope="module")
def gait_env():
    from wlocomotion.envs import GaitTrotEnv

    return GaitTrotEnv(1, seed=3)


@pytest.fixture(scope="module")
def bundle(gait_env, tmp_path_factory):
    """A freshly initialised actor exported like a trained one: (policy, meta)."""
    from wlocomotion.export import export_policy
    from wlocomotion.modules.policies import GaussianHead

    torch.manual_seed(0)
    head = GaussianHead(57, 12, (64, 64), 1.0)
    out = tmp_path_factory.mktemp("bundle")
    export_policy(
        head,
        out,
        robot=gait_env.robot,
        observation={"policy": 57},
        action_scale=0.25,
        action_clip=4.0,
        control_rate_hz=100.0,
        env_info=gait_env.deploy_info(),
    )
    return load_bundle(out)


def _controller(meta, policy, clock, start_offset=(0.0, 0.3, -0.4), **config):
    cal = mid_travel_calibration(meta["joint_names"])
    start = np.asarray(meta["default_joint_pos"]) + np.array(start_offset * 4)
    robot = LoopbackRobot(cal, DEFAULT_IMU_SCALE, start, clock=clock)
    cfg = ControllerConfig(**{"ramp_s": 1.0, "settle_s": 0.2, **config})
    return Controller(robot, policy, meta, config=cfg, calibration=cal, clock=clock), robot


def _advance(controller, clock, seconds, dt=0.01):
    """Run cycles on the fake clock; returns the RUN targets sent, one row per cycle."""
    for _ in range(round(seconds / dt)):
        clock.t += dt
        controller.step()


# --- observation ---------------------------------------------------------------------------------
def test_observation_builder_matches_gait_trot_env(gait_env, bundle):
    _, meta = bundle
    env, builder = gait_env, ObservationBuilder(meta)
    w = env.world
    td = env.reset()
    builder.reset()
    g = torch.Generator().manual_seed(1)
    worst, clipped = 0.0, 0
    for _ in range(150):  # 3.75 gait cycles at 2.5 Hz: the phase wraps
        builder.update_command(env.commands[0, 0:3].tolist())
        builder.set_gait_params(**dict(zip(("f", "h_com", "h_foot"), env.commands[0, 3:6].tolist(), strict=True)))
        obs = builder.build(
            joint_pos=w.joint_pos[0].numpy(),
            joint_vel=w.joint_vel[0].numpy(),
            base_ang_vel=w.base_ang_vel[0].numpy(),
            projected_gravity=w.projected_gravity[0].numpy(),
        )
        worst = max(worst, float(np.abs(obs - td["policy"][0].numpy()).max()))
        action = torch.randn(1, 12, generator=g) * 2.5  # beyond action_clip = 4 at times
        clipped += int((action.abs() > 4).sum())
        builder.advance(action[0].numpy())
        td = env.step(td.set("action", action))["next"]
        assert not bool(td["done"].any())
    assert worst < 1e-5, worst
    assert clipped > 0


def test_gait_clock_is_the_simulators_clock():
    from wlocomotion.gait import GAIT_OFFSETS, GaitClock

    clock, sim = GaitPhaseClock(GAIT_OFFSETS["trot"], 100.0), GaitClock(1, update_rate=100.0)
    theta = torch.tensor(GAIT_OFFSETS["trot"])
    for k in range(1000):
        f = 2.5 if k < 500 else 1.7
        clock.step(f)
        sim.step(torch.tensor([f]))
        assert torch.equal(clock.leg_phases(), sim.phases(theta)[0])


def test_privileged_bundle_is_refused(bundle):
    teacher = json.loads((TEACHER / "deploy.json").read_text())
    with pytest.raises(ValueError, match=r"privileged inputs .*privileged\.friction.*cannot run on a robot"):
        ObservationBuilder(teacher)
    policy, meta = bundle
    with pytest.raises(ValueError, match="cannot run on a robot"):
        _controller(teacher, policy, FakeClock())
    no_fields = {**meta, "observation": [{"key": "policy", "start": 0, "size": 57}]}
    with pytest.raises(ValueError, match="without named fields"):
        ObservationBuilder(no_fields)
    with pytest.raises(ValueError, match="output kind 'joint_targets'"):
        _controller({**meta, "output": {"kind": "joint_targets"}}, policy, FakeClock())
    fields = [dict(f) for f in meta["observation"][0]["fields"]]
    fields[-2]["size"], fields[-1]["start"], fields[-1]["size"] = 13, 50, 7  # still tiles 57, wrong sizes
    with pytest.raises(ValueError, match="'gait_clock' has size 13, expected 8"):
        ObservationBuilder({**meta, "observation": [{**meta["observation"][0], "fields": fields}]})


def test_joint_velocity_estimate_from_quantised_encoders():
    cal = mid_travel_calibration([f"j{i}" for i in range(3)])
    est = JointVelocityEstimator(3, cutoff_hz=25.0)
    t = np.arange(400) / 200.0  # 2 s at 200 Hz
    q = 0.4 * np.sin(2 * np.pi * 2.5 * t)[:, None] * np.array([1.0, -0.5, 0.2])
    v = 0.4 * 2 * np.pi * 2.5 * np.cos(2 * np.pi * 2.5 * t)[:, None] * np.array([1.0, -0.5, 0.2])
    out = np.array(
        [
            est.update(cal.adc_to_angle(cal.angle_to_adc(qi)), round(ti * 1e6)).copy()
            for qi, ti in zip(q, t, strict=True)
        ]
    )
    lag = 1.0 / (2 * np.pi * 25.0) + 0.5 / 200.0  # low-pass + half a sample of the backward difference [s]
    expected = 0.4 * 2 * np.pi * 2.5 * np.cos(2 * np.pi * 2.5 * (t - lag))[:, None] * np.array([1.0, -0.5, 0.2])
    rms_vs_delayed = np.sqrt(((out[100:] - expected[100:]) ** 2).mean())
    assert rms_vs_delayed < 0.15, rms_vs_delayed  # quantisation noise only, after the documented delay
    assert np.sqrt(((out[100:] - v[100:]) ** 2).mean()) < 0.6  # 6.3 rad/s peak signal
    before = est.velocity.copy()
    est.update(q[-1], round(t[-1] * 1e6))  # repeated time stamp: ignored
    assert np.array_equal(est.velocity, before)
    est.update(q[-1], round((t[-1] + 0.2) * 1e6))  # 200 ms gap: restart
    assert est.restart_count == 1 and not est.velocity.any()


# --- controller on a fake clock -------------------------------------------------------------------
def test_startup_ramp_from_measured_pose_to_default(bundle):
    policy, meta = bundle
    clock = FakeClock()
    ctl, robot = _controller(meta, policy, clock, ramp_s=1.0, settle_s=0.2)
    start = robot.joint_pos.copy()
    default = np.asarray(meta["default_joint_pos"])
    _advance(ctl, clock, 0.3)  # gyro calibration (0.2 s) then the ramp starts
    assert ctl.phase is Phase.RAMP and robot.commands
    t_ramp = robot.commands[0][0]  # the first RUN command is sent in the cycle the ramp starts
    _advance(ctl, clock, 1.5)
    assert ctl.phase is Phase.POLICY
    sent = [(t, np.array(c.targets)) for t, c in robot.commands if c.mode == DriveMode.RUN]
    resolution = float(mid_travel_calibration(meta["joint_names"]).resolution[0])
    np.testing.assert_allclose(sent[0][1], start, atol=resolution)  # starts at the measured pose
    for t, target in sent:
        s = smoothstep((t - t_ramp) / 1.0)
        if t - t_ramp <= 1.2:  # ramp, then settle at the default pose
            np.testing.assert_allclose(target, sent[0][1] + s * (default - sent[0][1]), atol=1e-6)
    ramp_end = [target for t, target in sent if 1.0 <= t - t_ramp <= 1.2]
    assert ramp_end and all(np.allclose(x, default, atol=1e-6) for x in ramp_end)
    steps = np.abs(np.diff([x for t, x in sent if t - t_ramp <= 1.2], axis=0))
    assert steps.max() <= 1.5 * np.abs(default - sent[0][1]).max() / 1.0 * 0.01 + 1e-9  # smoothstep top speed


def test_joint_limit_and_rate_clamps(bundle):
    _, meta = bundle
    lower, upper = joint_limits(meta)
    default = np.asarray(meta["default_joint_pos"])
    clock = FakeClock()
    ctl, robot = _controller(
        meta, torch.jit.script(ConstantPolicy(10.0)), clock, start_offset=(0.0, 0.0, 0.0), max_target_step=0.05
    )
    _advance(ctl, clock, 0.2 + 1.2 + 1.0)  # calibration, ramp + settle, 1 s of policy
    sent = np.array([c.targets for t, c in robot.commands if c.mode == DriveMode.RUN])
    assert np.abs(np.diff(sent, axis=0)).max() <= 0.05 + 1e-6  # the rate clamp holds on every cycle
    goal = np.clip(default + 0.25 * 4.0, lower, upper)  # action clipped to ±4, then the joint limits
    np.testing.assert_allclose(sent[-1], goal, atol=1e-6)
    assert np.any(default + 1.0 > upper)  # some joints really were limit-clamped
    assert np.all(sent <= upper + 1e-6) and np.all(sent >= lower - 1e-6)
    np.testing.assert_allclose(ctl.builder.last_action, 4.0)  # the observation keeps the clipped action
    # an alternating ±10 action: the rate clamp binds every cycle, targets never jump
    lim = TargetLimiter(lower, upper, 0.05)
    lim.reset(default)
    counts = [lim.apply(default + 0.25 * 4.0 * (-1) ** k)[1] for k in range(20)]
    assert min(counts) > 0


class NanAfter(nn.Module):
    """Returns zeros for its first ``calls`` calls (the contract's dry calls pass), NaN afterwards."""

    def __init__(self, calls: int):
        super().__init__()
        self.limit = calls
        self.register_buffer("count", torch.zeros(1))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        self.count.add_(1.0)
        value = float("nan") if bool(self.count[0] > self.limit) else 0.0
        return torch.full((obs.shape[0], 12), value)


def test_nonfinite_action_stops_without_sending_it(bundle):
    _, meta = bundle
    clock = FakeClock()
    with pytest.raises(ValueError, match="policy returns non-finite actions"):  # refused by the dry call
        _controller(meta, torch.jit.script(ConstantPolicy(float("nan"))), clock)
    ctl, robot = _controller(meta, torch.jit.script(NanAfter(3)), clock)
    _advance(ctl, clock, 1.6)
    assert ctl.phase is Phase.STOPPED and ctl.stop_mode == DriveMode.LIMP and "non-finite" in ctl.stop_reason
    assert all(np.isfinite(c.targets).all() for _, c in robot.commands)
    assert robot.commands[-1][1].mode == DriveMode.LIMP


def test_tilt_stop(bundle):
    policy, meta = bundle
    clock = FakeClock()
    ctl, robot = _controller(meta, policy, clock, stand_only=True, tilt_limit_rad=0.5)
    _advance(ctl, clock, 1.5)
    assert ctl.phase is Phase.STAND
    robot.set_tilt(0.0, 0.9, rate=2.0)  # the body pitches over at 2 rad/s
    t_start = clock.t
    _advance(ctl, clock, 0.5)
    assert ctl.phase is Phase.STOPPED and ctl.stop_mode == DriveMode.LIMP and "tilt" in ctl.stop_reason
    # the filter follows the gyro: it stops within a few cycles of the true pitch crossing 0.5 rad
    assert ctl.stop_time - t_start == pytest.approx(0.5 / 2.0, abs=0.03)


def test_command_setter_and_estimator_hook(bundle):
    policy, meta = bundle
    clock = FakeClock()
    ctl, _ = _controller(meta, policy, clock)
    ctl.command = (0.5, -0.1, 0.2)
    assert ctl.command == (0.5, -0.1, 0.2)
    with pytest.raises(ValueError, match="v_x=3.0 is beyond"):
        ctl.command = (3.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="3 finite numbers"):
        ctl.command = (math.nan, 0.0, 0.0)
    calls = []

    def hook(inp):
        calls.append(inp.time_s)
        return {"h_com": -0.05}

    ctl.set_estimator(hook, rate_hz=10.0)
    _advance(ctl, clock, 1.4 + 1.0)  # 1 s of policy
    assert 9 <= len(calls) <= 11 and np.allclose(np.diff(calls), 0.1)
    np.testing.assert_allclose(ctl.builder.field("gait_params"), [2.5, -0.05, 0.08], atol=1e-6)
    np.testing.assert_allclose(ctl.builder.field("command_vel"), [0.5, -0.1, 0.2], atol=1e-6)
    ctl.set_estimator(lambda inp: {"slope": 0.1})
    with pytest.raises(ValueError, match="unknown keys"):
        _advance(ctl, clock, 0.2)


# --- real time -------------------------------------------------------------------------------------
def test_watchdog_holds_within_50_ms_then_limps(bundle, tmp_path):
    policy, meta = bundle
    ctl, robot = _controller(
        meta,
        policy,
        time.perf_counter,
        ramp_s=0.2,
        settle_s=0.1,
        stand_only=True,
        limp_timeout_s=0.3,
        log_path=str(tmp_path / "log.npz"),
    )
    paused = []
    timer = threading.Timer(0.8, lambda: paused.append(robot.pause_sensors()))
    timer.start()
    ctl.run(1.5)
    ctl.close()
    timer.join()
    hold = robot.first_command_time(DriveMode.HOLD, after=paused[0])
    limp = robot.first_command_time(DriveMode.LIMP, after=paused[0])
    assert hold is not None and limp is not None
    latency = hold - paused[0]
    print(f"watchdog (loopback): HOLD {latency * 1e3:.1f} ms, LIMP {(limp - paused[0]) * 1e3:.1f} ms after the stop")
    assert 0.025 <= latency < 0.050, latency  # the 30 ms timeout, measured from the last possible sample
    assert 0.29 <= limp - paused[0] < 0.35
    assert "sensor watchdog" in ctl.stop_reason and ctl.stop_mode == DriveMode.LIMP
    log = load_log(tmp_path / "log.npz")
    kinds = [e["kind"] for e in log["events"]]
    assert kinds.index("stop_hold") < kinds.index("stop_limp")
    assert log["obs"].shape == (ctl.cycle_count, 57) and log["target"].shape == (ctl.cycle_count, 12)


@pytest.mark.parametrize("bundle", ["trot_blind_cpu", "trot_blind_cpu/policy.onnx"], ids=["torchscript", "onnx"])
def test_cli_dry_run(bundle, tmp_path, capsys):
    from wlocomotion.runtime.cli import main

    summary = main(
        [
            "--deploy",
            str(REPO / "docs/results/models" / bundle),
            "--dry-run",
            "--seconds",
            "2.5",
            "--ramp",
            "0.5",
            "--settle",
            "0.2",
            "--vx",
            "0.3",
            "--log",
            str(tmp_path / "dry.jsonl"),
        ]
    )
    assert summary["phase"] == "STOPPED" and summary["stop_reason"] == "run ended"
    timing = summary["timing"]
    # every 10 ms slot of the 2.5 s is run or counted as skipped (a loaded machine skips some, never loses them)
    assert 240 <= timing["cycles"] + timing["skipped_cycles"] <= 252 and timing["cycles"] >= 150
    out = capsys.readouterr().out
    assert "cmd      0 RUN" in out and "HOLD" in out
    log = load_log(tmp_path / "dry.jsonl")
    assert (log["phase"] == int(Phase.POLICY)).sum() > 100
    np.testing.assert_allclose(log["command"][-1], [0.3, 0.0, 0.0])


class StatefulPolicy(ConstantPolicy):
    """A stand-in for the student bundle: counts calls since reset() and reports a height command."""

    def __init__(self):
        super().__init__(0.0)
        self.calls, self.resets = 0, 0

    def reset(self, mask: torch.Tensor) -> None:
        self.calls = 0
        self.resets += 1

    def height_command(self) -> torch.Tensor:
        return torch.tensor([-0.001 * self.calls])

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        self.calls += 1
        return super().forward(obs)


def test_stateful_bundle_is_reset_at_policy_start_and_its_height_command_logged(bundle, tmp_path):
    _, meta = bundle
    clock, policy = FakeClock(), StatefulPolicy()
    policy.calls = 37  # state left over from before the run: must be cleared when the policy phase starts
    ctl, _ = _controller(meta, policy, clock, log_path=str(tmp_path / "log.npz"))
    _advance(ctl, clock, 1.7)
    assert ctl.phase is Phase.POLICY and policy.resets == 1
    n_policy = policy.calls
    assert n_policy > 10 and ctl.height_command == pytest.approx(-0.001 * n_policy)
    ctl.close()
    log = load_log(tmp_path / "log.npz")
    h = log["h_cmd"][log["phase"] == int(Phase.POLICY)]
    np.testing.assert_allclose(h, -0.001 * np.arange(1, n_policy + 1), atol=1e-7)
    assert np.isnan(log["h_cmd"][log["phase"] == int(Phase.RAMP)]).all()
