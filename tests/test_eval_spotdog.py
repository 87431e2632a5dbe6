"""SpotDog's baseline evaluation: the constant-action grid (one batched env), the learned bundles in the same table,
and the recipe's refusals."""

import json
import sys
from pathlib import Path

import pytest
import torch
from conftest import DEVICE

from wlocomotion.eval.spotdog import (
    constant_action_grid,
    evaluate_policies,
    group_summaries,
    rollout_per_world,
    terrain_options,
)
from wlocomotion.modules.heading import HeadingHold

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "recipes"))


def test_grid_axes_turn_and_group_means():
    actions, points = constant_action_grid([0.5, 0.95], x_shift=[-1.0], z_shift=[0.0, 1.0], turn=[0.1])
    assert actions.shape == (4, 12) and len(points) == 4
    assert points[1] == {"step_length": 0.5, "x_shift": -1.0, "z_shift": 1.0, "turn": 0.1}
    # LF RF LH RH: the left legs step 0.1 longer, the right ones 0.1 shorter (clipped at 1)
    assert actions[2, 0:4].tolist() == pytest.approx([1.0, 0.85, 1.0, 0.85])
    assert actions[1, 4:8].tolist() == [-1.0] * 4 and actions[1, 8:12].tolist() == [1.0] * 4
    with pytest.raises(ValueError, match="x_shift"):
        constant_action_grid([0.0], x_shift=[1.5])
    summary = group_summaries({"falls": torch.tensor([0.0, 2.0, 1.0, 0.0]), "speed": torch.arange(4.0)}, 2)
    assert summary == [{"falls": 2, "speed": 0.5}, {"falls": 1, "speed": 2.5}]
    assert terrain_options("0")["terrain"] == "flat" and terrain_options("hill9")["terrain"].kind == "hill"
    with pytest.raises(ValueError, match="'hill99'"):
        terrain_options("hill99")


def test_a_world_past_the_end_of_a_hill_course_has_completed_it_and_stops_counting():
    """Past its descent the heightfield ends and a walker falls off its edge: that is the course completed, not a fall."""
    from wlocomotion.envs import SpotDogSlopeEnv
    from wlocomotion.gait.trajectory import LONG_STEPS, TrajectoryConfig
    from wlocomotion.sim import Terrain

    assert Terrain.hill(slope_deg=9.0).course_end_x == pytest.approx(1.0 + 2 * 2.5 + 2.5, abs=0.05)
    assert Terrain.slope(9.0).course_end_x is None
    short = Terrain.hill(slope_deg=5.0, start=0.2, ramp=0.3, plateau=0.2)  # the descent ends at 1.0 m
    env = SpotDogSlopeEnv(
        2, device=DEVICE, terrain=short, trajectory=TrajectoryConfig(**LONG_STEPS), episode_length_s=10.0
    )
    long_step = torch.tensor([1.0] * 4 + [0.0] * 8, device=DEVICE)  # ~0.6 m/s: past 1.3 m in about 2.5 s
    out = rollout_per_world(env, lambda obs: long_step.expand(obs.shape[0], 12), seconds=6.0, settle_s=0.5)
    assert out["completed"].tolist() == [1.0, 1.0] and out["falls"].tolist() == [0.0, 0.0]
    # the means cover the walk up to the finish: 0.3-0.8 m/s, as on the slopes, not the fall off the edge
    assert bool(((out["forward_speed"] > 0.3) & (out["forward_speed"] < 0.8)).all()), out["forward_speed"]
    assert group_summaries(out, 1)[0]["completed"] == 2
    flat = SpotDogSlopeEnv(1, device=DEVICE, slope_deg=0.0)
    assert "completed" not in rollout_per_world(flat, lambda obs: long_step.expand(1, 12), seconds=0.5, settle_s=0.1)


def test_recipe_finds_a_constant_action_that_beats_the_zero_action_and_tables_a_policy(tmp_path):
    import eval_spotdog

    out = tmp_path / "table.md"
    # no reset noise: a constant action is then deterministic, so a direct evaluation must repeat the grid's numbers
    argv = "--terrains 9 --num-envs 1 --seconds 2 --step-length 0 0.5 1 --x-shift 0 --z-shift 0 --turn 0 "
    argv += "--step-length-center 0.04 --step-length-half-range 0.06 "  # the generator's default, the bundle's
    argv += f"--reset-joint-noise 0 --device {DEVICE} --out {out} "
    argv += f"--policies {ROOT / 'docs/results/models/spotdog_td3_9deg'}"
    results = eval_spotdog.main(argv.split())
    r = results["terrains"]["9"]
    best, zero = r["best"], r["zero"]
    assert best["action"]["step_length"] > 0 and zero["action"]["step_length"] == 0
    # measured 4.68 against 4.15 per step and 0.30 against 0.07 m/s
    assert best["reward_per_step"] > zero["reward_per_step"] + 0.2 and best["forward_speed"] > 2 * zero["forward_speed"]
    assert best["reward_per_step"] == max(g["reward_per_step"] for g in r["grid"]) and len(r["grid"]) == 3
    held = torch.tensor([best["action"]["step_length"]] * 4 + [0.0] * 8, device=DEVICE)
    direct = evaluate_policies(
        [lambda obs: held.expand(obs.shape[0], 12)],
        terrain="9",
        envs_per_policy=1,
        seconds=2.0,
        device=DEVICE,
        obs_noise_deg=1.0,
        reset_joint_noise=0.0,
    )[0]
    for key, value in direct.items():
        assert best[key] == pytest.approx(value, rel=1e-5, abs=1e-6), key
    policy = r["policies"]["spotdog_td3_9deg"]
    assert policy["falls"] == 0 and 0 < policy["roll_error_deg"] < 10 and policy["forward_speed"] > 0
    table = out.read_text()
    assert "| 9° | best constant action | (1, 0, 0, 0) |" in table and "| 9° | `spotdog_td3_9deg` | policy |" in table
    assert "| 9° | heading hold (a_l 1, gain 8/rad) | feedback |" in table and len(r["heading_hold"]) == 2
    assert "1 envs per policy and 1 per grid point × 2 s per terrain" in table
    assert "step length l = 0.04 + 0.06 a_l m" in table
    assert json.loads(out.with_suffix(".json").read_text())["terrains"]["9"]["best"] == best
    assert out.with_suffix(".png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_grid_walks_through_its_own_generator_and_each_policy_through_its_bundles(tmp_path):
    """The default grid steps 0.10–0.18 m (``LONG_STEPS``); a policy of the default generator keeps its own."""
    import eval_spotdog

    from wlocomotion.gait.trajectory import LONG_STEPS, TrajectoryConfig

    bundle = ROOT / "docs/results/models/spotdog_td3_9deg"
    argv = "--terrains 9 --num-envs 1 --seconds 3 --step-length 0 0.75 --x-shift 0 --z-shift 0 --turn 0 "
    argv += f"--reset-joint-noise 0 --device {DEVICE} --policies {bundle}"
    r = eval_spotdog.main(argv.split())["terrains"]["9"]
    short, long_ = r["grid"]  # l = 0.10 m (the default generator's longest step) and 0.16 m
    # 10 s in 2 worlds: 0.30 against 0.54 m/s, 4.46 against 5.50 per step
    assert long_["forward_speed"] > 1.3 * short["forward_speed"] and r["best"]["action"]["step_length"] == 0.75
    common = dict(terrain="9", envs_per_policy=1, seconds=3.0, device=DEVICE, obs_noise_deg=1.0, reset_joint_noise=0.0)
    held = torch.tensor([0.75] * 4 + [0.0] * 8, device=DEVICE)
    direct = evaluate_policies(
        [lambda obs: held.expand(obs.shape[0], 12)], trajectory=TrajectoryConfig(**LONG_STEPS), **common
    )
    assert direct[0]["forward_speed"] == pytest.approx(long_["forward_speed"], rel=1e-5)
    from wlocomotion.export import load_deployment

    actor = load_deployment(bundle)[0].actor.to(DEVICE)
    own = evaluate_policies([actor], **common)[0]  # the bundle's generator is the default one
    assert own["forward_speed"] == pytest.approx(r["policies"]["spotdog_td3_9deg"]["forward_speed"], rel=1e-5)


def test_heading_hold_steers_back_and_holds_a_heading_the_constant_gait_loses():
    from wlocomotion.gait.trajectory import LONG_STEPS, TrajectoryConfig

    obs = torch.zeros(2, 11)
    obs[0, 8], obs[1, 8] = 0.1, -1.0  # turned 0.1 rad left; 1 rad right (past the largest correction)
    action = HeadingHold(step_length=0.5, gain=2.0, max_turn=0.5)(obs)
    # LF RF LH RH: left legs longer to turn back right; Δ = 0.2, then clipped at 0.5
    assert action[0, 0:4].tolist() == pytest.approx([0.7, 0.3, 0.7, 0.3])
    assert action[1, 0:4].tolist() == pytest.approx([0.0, 1.0, 0.0, 1.0]) and action[:, 4:].abs().sum() == 0
    with pytest.raises(ValueError, match="gain=-1"):
        HeadingHold(gain=-1.0)
    held = torch.tensor([1.0] * 4 + [0.0] * 8, device=DEVICE)
    constant, hold = evaluate_policies(
        [lambda o: held.expand(o.shape[0], 12), HeadingHold(1.0, 8.0).to(DEVICE)],
        terrain="5",
        envs_per_policy=2,
        seconds=6.0,
        device=DEVICE,
        obs_noise_deg=1.0,
        trajectory=TrajectoryConfig(**LONG_STEPS),
    )
    # 4 worlds x 10 s: the constant full step turned 99° in 10 s, the held heading 2°, at 0.46 and 0.62 m/s
    assert constant["yaw_drift_deg"] > 20 and hold["yaw_drift_deg"] < 0.5 * constant["yaw_drift_deg"]
    assert hold["reward_per_step"] > constant["reward_per_step"] and hold["falls"] == 0


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--terrains", "12x"], "--terrains 12x: terrain '12x'"),
        (["--num-envs", "0"], "--num-envs 0: must be > 0"),
        (["--seconds", "1"], "--seconds 1.0: must exceed --settle-s 1.0"),
        (["--turn", "2"], "--turn 2.0: need values in [-1, 1]"),
        (
            ["--heading-gain", "-1"],
            "--heading-step-length 1.0 --heading-gain -1.0: HeadingHold(step_length=1.0, gain=-1.0",
        ),
        (["--policies", "no/such/bundle"], "--policies no/such/bundle: no deploy.json"),
        (["--device", "cuda:99"], "--device cuda:99: "),
    ],
)
def test_recipe_refuses_bad_options_before_anything_runs(argv, message, capsys):
    import eval_spotdog

    with pytest.raises(SystemExit) as exit_:
        eval_spotdog.main(argv)
    assert exit_.value.code == 2 and message in capsys.readouterr().err
