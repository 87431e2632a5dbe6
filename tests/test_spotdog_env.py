"""SpotDogSlopeEnv (eqs 24-26), the exported TD3 actor with the generator inside, and a tiny TD3 run."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import DEVICE

from wlocomotion.envs import SpotDogSlopeEnv
from wlocomotion.sim import Terrain
from wlocomotion.sim.kinematics import quat_rotate

ROOT = Path(__file__).resolve().parent.parent
TINY_TD3 = dict(batch_size=16, actor_hidden=(16,), critic_hidden=(16,), updates_per_step=0.5)
"""Networks and updates of the short TD3 runs: small enough for a few seconds on the CPU."""


@pytest.fixture(scope="module")
def slope_env():
    return SpotDogSlopeEnv(2, device=DEVICE, slope_deg=9.0)


def test_specs_and_sizes(slope_env):
    from torchrl.envs.utils import check_env_specs

    assert slope_env.observation_spec["observation"].shape[-1] == 11
    assert slope_env.action_spec.shape[-1] == 12
    assert float(slope_env.action_spec.space.low.min()) == -1.0 and float(slope_env.action_spec.space.high.max()) == 1.0
    check_env_specs(slope_env)


@pytest.mark.parametrize("heading", [0.0, math.pi / 2])
def test_terrain_attitude_and_reference_on_a_slope(heading):
    """Facing uphill on a 9° slope, the terrain pitch is -9° and its roll 0; the robot starts flush."""
    env = SpotDogSlopeEnv(2, device=DEVICE, slope_deg=9.0, slope_heading=heading, reset_joint_noise=0.0)
    obs = env.reset()["observation"]
    assert torch.allclose(torch.rad2deg(obs[:, 10]), torch.full((2,), -9.0, device=DEVICE), atol=0.05)
    assert torch.allclose(obs[:, 9], torch.zeros(2, device=DEVICE), atol=1e-3)
    # standing flush with the ground: pitch = terrain pitch, yaw relative to the course = 0
    assert torch.allclose(obs[:, 7], obs[:, 10], atol=math.radians(1.0))
    assert torch.allclose(obs[:, 8], torch.zeros(2, device=DEVICE), atol=1e-3)
    assert torch.allclose(obs[:, 0:3], obs[:, 6:9])  # at reset the history repeats the reset attitude


def test_reward_is_equation_26(slope_env):
    env, cfg = slope_env, slope_env.cfg
    td = env.reset()
    g = torch.Generator().manual_seed(0)
    for _ in range(5):
        td = env.step(td.set("action", (torch.rand(2, 12, generator=g) * 2 - 1).to(DEVICE)))
        reward = td["next", "reward"][:, 0]
        obs = td["next", "observation"]
        e_r, e_p, e_y = obs[:, 6] - obs[:, 9], obs[:, 7] - obs[:, 10], obs[:, 8]
        _, _, alpha = env.terrain_attitude()
        e_h = env.base_height() - env.robot.nominal_base_height / torch.cos(alpha)
        expected = (
            torch.exp(-cfg.w_roll * e_r**2)
            + torch.exp(-cfg.w_pitch * e_p**2)
            + torch.exp(-cfg.w_yaw * e_y**2)
            + torch.exp(-cfg.w_height * e_h**2)
            + cfg.forward_weight * env._progress
        )
        assert torch.allclose(reward, expected, atol=1e-5)
        td = td["next"]


def test_open_loop_trot_climbs_and_the_loop_stays_closed():
    """Full step length with no policy walks up 9° (> 0.15 m/s) and the five-bar loops stay closed (< 1 mm)."""
    env = SpotDogSlopeEnv(2, device=DEVICE, slope_deg=9.0, reset_joint_noise=0.0)
    w = env.world
    labels = [lbl.split("/")[-1] for lbl in w.model.body_label[: w._bodies]]
    front = torch.tensor([labels.index(f"{leg}_lower_front") for leg in ("LF", "RF", "LH", "RH")], device=DEVICE)
    tip = torch.tensor([0.250, 0.0, 0.0], device=DEVICE)
    td = env.reset()
    start = w.base_pos[:, 0:2].clone()
    action = torch.zeros(2, 12, device=DEVICE)
    action[:, 0:4] = 1.0
    worst = 0.0
    for _ in range(100):  # 2 s
        td = env.step_and_maybe_reset(td.set("action", action))[1]
        bq = w._body_q[:, front]
        end = bq[..., 0:3] + quat_rotate(bq[..., 3:7], tip.expand_as(bq[..., 0:3]))
        worst = max(worst, float((end - w.foot_pos).norm(dim=-1).max()))
    assert worst < 1e-3, worst
    climbed = (w.base_pos[:, 0] - start[:, 0]) / 2.0
    assert bool((climbed > 0.15).all()), climbed
    assert bool((env.base_height() > 0.2).all())


def test_hill_course_profile():
    terrain = Terrain.hill(slope_deg=5.0)
    env = SpotDogSlopeEnv(1, device=DEVICE, terrain=terrain, reset_joint_noise=0.0)
    env.reset()
    xy = torch.tensor([[0.0, 0.0], [2.0, 0.0], [4.5, 0.0], [7.0, 0.0], [9.0, 0.0]], device=DEVICE)
    h = terrain.height_at(xy, torch.zeros(5, device=DEVICE), torch.zeros(5, device=DEVICE), heights=env.world._hfield)
    top = math.tan(math.radians(5.0)) * 2.5
    expected = torch.tensor(
        [0.0, math.tan(math.radians(5.0)) * 1.0, top, math.tan(math.radians(5.0)) * 1.5, 0.0], device=DEVICE
    )
    assert torch.allclose(h, expected, atol=2e-3)
    with pytest.raises(ValueError, match="slope_deg"):
        Terrain.hill(slope_deg=60.0)


def test_exported_actor_includes_generator_and_matches_eager(tmp_path):
    from wlocomotion.export import export_trajectory_policy, load_deployment
    from wlocomotion.modules.td3 import make_td3_actor

    env = SpotDogSlopeEnv(1, device=DEVICE, slope_deg=5.0)
    actor = make_td3_actor(11, 12, (32, 32))[0].module.to(DEVICE)
    export_trajectory_policy(actor, env, tmp_path)
    policy, meta = load_deployment(tmp_path)
    assert meta["output"]["kind"] == "joint_targets" and meta["action_dim"] == 8 and meta["control_rate_hz"] == 50.0
    assert [f["name"] for f in meta["observation"][0]["fields"]][-2:] == ["terrain_roll", "terrain_pitch"]
    g = torch.Generator().manual_seed(1)
    obs = torch.rand(100, 1, 11, generator=g) * 0.4 - 0.2
    actor_cpu = actor.cpu()
    tg = env.trajectory.cpu()
    policy.reset()
    phase = torch.zeros(1)
    for k in range(100):
        if k == 60:  # reset restarts the gait in both
            policy.reset()
            phase.zero_()
        phase = torch.remainder(phase + tg.frequency * env.world.control_dt, 1.0)
        with torch.no_grad():
            expected, _ = tg(actor_cpu(obs[k]), phase)
        assert torch.allclose(policy(obs[k]), expected, atol=1e-5), k
    # policy.onnx: the same computation with the phase as an explicit input, the advanced one as an output
    import onnx
    import onnxruntime as ort

    from wlocomotion.runtime import BundleError, load_bundle

    session = ort.InferenceSession(str(tmp_path / "policy.onnx"), providers=["CPUExecutionProvider"])
    assert [i.name for i in session.get_inputs()] == ["observation", "phase"]
    assert [o.name for o in session.get_outputs()] == ["joint_targets", "phase_next"]
    onnx_meta = {p.key: json.loads(p.value) for p in onnx.load(str(tmp_path / "policy.onnx")).metadata_props}
    assert onnx_meta["output"]["state"] == {"phase": "phase_next"}
    assert {k: v for k, v in onnx_meta.items() if k != "output"} == {k: v for k, v in meta.items() if k != "output"}
    phase, gap = np.zeros(1, np.float32), 0.0
    eager_phase = torch.zeros(1)
    for k in range(100):  # chained through the graph's own phase output, against the eager actor + generator
        if k == 60:
            phase[:], eager_phase = 0.0, torch.zeros(1)
        joints, phase = session.run(None, {"observation": obs[k].numpy(), "phase": phase})
        eager_phase = torch.remainder(eager_phase + tg.frequency * env.world.control_dt, 1.0)
        with torch.no_grad():
            expected, _ = tg(actor_cpu(obs[k]), eager_phase)
        gap = max(gap, float(np.abs(joints - expected.numpy()).max()), float(np.abs(phase - eager_phase.numpy()).max()))
    print(f"SpotDog ONNX vs eager, 100 random observations (phase fed back): max |diff| {gap:.2e}")
    assert gap < 1e-5
    with pytest.raises(BundleError, match="output kind 'joint_targets'"):  # as for policy.pt: not a 12-DoF action
        load_bundle(tmp_path / "policy.onnx")


def test_tiny_td3_run_and_resume(tmp_path):
    from wlocomotion.training.td3 import TD3Config, TD3Trainer

    env = SpotDogSlopeEnv(2, device=DEVICE, slope_deg=5.0)
    cfg = TD3Config(
        total_steps=96,
        steps_per_env=8,
        init_random_steps=32,
        **TINY_TD3,
    )
    a = TD3Trainer(env, cfg, tmp_path)
    a.train()
    assert a.env_steps == 96 and a.updates == int(0.5 * (96 - 32 + 16))  # from the batch that reaches 32 on
    assert len(a.buffer) == 96
    before = {k: v.clone() for k, v in a.loss.state_dict().items()}
    b = TD3Trainer(env, cfg, tmp_path)
    b.load(tmp_path / "checkpoint.pt")
    assert all(torch.equal(v, before[k]) for k, v in b.loss.state_dict().items())
    b.train(total_steps=128)
    assert b.env_steps == 128 and b.updates > a.updates
    # target networks move slowly (tau = 0.005) towards the trained ones
    t = b.loss.target_actor_network_params.flatten_keys()
    p = b.loss.actor_network_params.flatten_keys()
    assert any(not torch.equal(t[k], p[k]) for k in p.keys())


def test_resume_restores_the_saved_replay_buffer(tmp_path):
    from wlocomotion.training.td3 import TD3Config, TD3Trainer

    env = SpotDogSlopeEnv(2, device=DEVICE, slope_deg=5.0)
    cfg = TD3Config(
        total_steps=64,
        steps_per_env=8,
        init_random_steps=32,
        **TINY_TD3,
        save_replay=True,
    )
    a = TD3Trainer(env, cfg, tmp_path)
    a.train()
    assert (tmp_path / "replay").is_dir()
    b = TD3Trainer(env, cfg, tmp_path)
    assert len(b.buffer) == 0
    b.load(tmp_path / "checkpoint.pt")
    assert len(b.buffer) == 64
    stored, restored = a.buffer[:64], b.buffer[:64]
    for key in ("observation", "action", ("next", "reward")):
        assert torch.equal(stored[key].cpu(), restored[key].cpu()), key


def test_periodic_eval_keeps_the_best_actor(tmp_path):
    from wlocomotion.training.td3 import TD3Config, TD3Trainer

    env = SpotDogSlopeEnv(2, device=DEVICE, slope_deg=5.0)
    cfg = TD3Config(
        total_steps=80,
        steps_per_env=8,
        init_random_steps=16,
        **TINY_TD3,
        eval_interval=1,
    )
    scores = iter([(1.0, 0), (3.0, 0), (5.0, 2), (2.0, 0), (2.5, 0)])  # the third has the highest reward but falls
    seen = []

    def fake_eval(actor):
        reward, falls = next(scores)
        seen.append({k: v.clone() for k, v in actor.state_dict().items()})
        return {"reward_per_step": reward, "falls": falls}

    trainer = TD3Trainer(env, cfg, tmp_path, eval_fn=fake_eval)
    trainer.train()
    assert len(seen) == 5  # after the batches ending at 16, 32, 48, 64, 80 steps (learning starts at 16)
    assert trainer.best["eval"] == {"reward_per_step": 3.0, "falls": 0} and trainer.best["env_steps"] == 32
    best = trainer.best_policy_module().state_dict()
    assert all(torch.equal(best[k], seen[1][k]) for k in best)
    assert any(not torch.equal(best[k], v) for k, v in trainer.policy_module().state_dict().items())
    metrics = trainer.history[-1]
    assert metrics["eval/reward_per_step"] == 2.5 and metrics["eval/falls"] == 0.0
    resumed = TD3Trainer(env, cfg, tmp_path)
    resumed.load(tmp_path / "checkpoint.pt")
    assert resumed.best["env_steps"] == 32 and all(torch.equal(resumed.best["actor"][k], seen[1][k]) for k in best)


def test_td3_actor_starts_at_the_nominal_gait():
    from tensordict import TensorDict

    from wlocomotion.modules.td3 import make_td3_actor

    obs = TensorDict({"observation": 0.3 * torch.randn(64, 11)}, [64])
    torch.manual_seed(0)
    near_zero = make_td3_actor(11, 12, (600, 400), output_init=0.01)(obs.clone())["action"]
    torch.manual_seed(0)
    default = make_td3_actor(11, 12, (600, 400))(obs.clone())["action"]
    assert near_zero.abs().max() < 0.01 < default.abs().max()


def test_a_residual_actor_starts_at_its_prior_learns_a_correction_and_exports_with_it(tmp_path):
    from wlocomotion.export import export_trajectory_policy, load_deployment
    from wlocomotion.modules.heading import HeadingHold
    from wlocomotion.training.td3 import TD3Config, TD3Trainer

    env = SpotDogSlopeEnv(2, device=DEVICE, slope_deg=5.0)
    cfg = TD3Config(
        total_steps=64,
        init_random_steps=16,
        **TINY_TD3,
        prior="heading_hold",
        prior_step_length=0.9,
        prior_gain=8.0,
    )
    trainer = TD3Trainer(env, cfg, tmp_path)
    obs = 0.2 * torch.randn(32, 11, device=DEVICE)
    prior = HeadingHold(0.9, 8.0).to(DEVICE)
    actor = trainer.policy_module()
    with torch.no_grad():  # the output layer starts at 1 % of its default scale, bias 0: the prior plus ~0.015
        assert (actor(obs) - prior(obs)).abs().max() < 0.05
    trainer.train()
    with torch.no_grad():
        moved = (actor(obs) - prior(obs)).abs().max()
        assert moved > 0 and (actor(obs).abs() <= 1).all()  # a correction, clipped to the action range
    assert not any(p.requires_grad for p in actor.prior.parameters())
    export_trajectory_policy(actor, env, tmp_path / "bundle", onnx=False)
    exported = load_deployment(tmp_path / "bundle")[0].actor
    with torch.no_grad():
        assert torch.allclose(exported(obs.cpu()), actor(obs).cpu(), atol=1e-6)
    with pytest.raises(ValueError, match="prior='pid'"):
        TD3Trainer(env, TD3Config(prior="pid"), tmp_path / "bad")


def test_ou_exploration_is_correlated_over_a_stride(tmp_path):
    from torchrl.collectors import Collector
    from torchrl.envs import InitTracker, TransformedEnv

    from wlocomotion.training.td3 import TD3Config, TD3Trainer

    env = SpotDogSlopeEnv(4, device=DEVICE, slope_deg=9.0)
    cfg = TD3Config(
        init_random_steps=0,
        actor_hidden=(16,),
        critic_hidden=(16,),
        exploration="ou",
        exploration_noise=0.3,
        ou_theta=0.04,
    )
    trainer = TD3Trainer(env, cfg, tmp_path)
    collector = Collector(
        TransformedEnv(env, InitTracker()),
        trainer.explore,
        frames_per_batch=4 * 300,
        total_frames=-1,
        trust_policy=True,
    )
    a = next(iter(collector))["action"]  # (4, 300, 12); the untrained actor outputs ~0
    collector.shutdown()

    def lag_corr(k):
        return float(torch.corrcoef(torch.stack([a[:, :-k].reshape(-1), a[:, k:].reshape(-1)]))[0, 1])

    assert 0.2 < float(a.std()) < 0.4  # stationary std 0.3
    assert lag_corr(1) > 0.9 and 0.2 < lag_corr(25) < 0.55  # e^{-0.04 k}: 0.96 and 0.37
    with pytest.raises(ValueError, match="exploration='brownian'"):
        TD3Trainer(env, TD3Config(exploration="brownian"), tmp_path)
    # noise on the step lengths only (exploration_dims): the other 8 dimensions stay at the actor's ~0
    cfg.exploration_dims = (0, 1, 2, 3)
    trainer = TD3Trainer(env, cfg, tmp_path)
    collector = Collector(
        TransformedEnv(env, InitTracker()),
        trainer.explore,
        frames_per_batch=4 * 100,
        total_frames=-1,
        trust_policy=True,
    )
    a = next(iter(collector))["action"]
    collector.shutdown()
    assert float(a[..., :4].std()) > 0.1 and float(a[..., 4:].abs().max()) < 0.01
    with pytest.raises(ValueError, match="exploration_dims"):
        TD3Trainer(env, TD3Config(exploration="ou", exploration_dims=(12,)), tmp_path)


def test_action_dims_hold_the_other_dimensions_at_zero_for_actor_critic_noise_and_export(tmp_path):
    from wlocomotion.export import export_trajectory_policy, load_deployment
    from wlocomotion.training.td3 import TD3Config, TD3Trainer

    env = SpotDogSlopeEnv(2, device=DEVICE, slope_deg=0.0)
    cfg = TD3Config(
        init_random_steps=0,
        actor_hidden=(16,),
        critic_hidden=(16,),
        exploration="ou",
        exploration_noise=0.3,
        action_dims=(0, 1, 2, 3),
        actor_output_init=-1.0,
        total_steps=32,
        steps_per_env=8,
        batch_size=8,
    )
    trainer = TD3Trainer(env, cfg, tmp_path)
    trainer.train()  # updates with TD3's target noise on all 12 dimensions
    td = env.reset()
    explored = trainer.explore(td.clone().set("is_init", torch.ones(2, 1, dtype=torch.bool, device=td.device)))[
        "action"
    ]
    assert float(explored[:, :4].abs().min()) > 0 and torch.count_nonzero(explored[:, 4:]) == 0  # noise only on l
    obs = td["observation"]
    a = trainer.actor(td.clone())["action"]
    assert torch.count_nonzero(a[:, 4:]) == 0 and float(a[:, :4].abs().min()) > 0  # default init: not ~0
    critic = trainer.critic.module
    other = a.clone()
    other[:, 4:] = 0.7
    assert torch.equal(critic(obs, a), critic(obs, other))  # the critic ignores the uncontrolled dimensions
    export_trajectory_policy(trainer.actor[0].module, env, tmp_path / "bundle")
    policy, _ = load_deployment(tmp_path / "bundle")
    assert torch.allclose(policy.actor(obs.cpu()), a.cpu(), atol=1e-6)  # the mask is in the exported actor
    with pytest.raises(ValueError, match="must lie within action_dims"):
        TD3Trainer(env, TD3Config(exploration="ou", action_dims=(0, 1), exploration_dims=(5,)), tmp_path)
    with pytest.raises(ValueError, match="action_dims=\\(0, 1\\) needs exploration='ou'"):
        TD3Trainer(env, TD3Config(action_dims=(0, 1)), tmp_path)
    with pytest.raises(ValueError, match="action_dims=\\(12,\\) must be distinct"):
        TD3Trainer(env, TD3Config(exploration="ou", action_dims=(12,)), tmp_path)


def _actor_output_before_and_after_training(env, run_dir, output, **config):
    """Mean |output(actor, obs)| of a small TD3 actor (PyTorch's initialisation) at the env's first
    observation, before and after 256 transitions at a high learning rate (1e-2)."""
    from wlocomotion.training.td3 import TD3Config, TD3Trainer

    torch.manual_seed(0)
    cfg = dict(init_random_steps=0, actor_hidden=(16,), critic_hidden=(16,), exploration="ou", actor_output_init=-1.0)
    cfg.update(total_steps=256, steps_per_env=8, batch_size=16, learning_rate=1e-2)
    trainer = TD3Trainer(env, TD3Config(**cfg, **config), run_dir)
    obs = env.reset()["observation"]
    with torch.no_grad():
        start = float(output(trainer.policy_module(), obs).abs().mean())
    trainer.train()
    with torch.no_grad():
        return start, float(output(trainer.policy_module(), obs).abs().mean())


def test_preactivation_penalty_keeps_the_actor_out_of_tanh_saturation(tmp_path):
    from wlocomotion.training.td3 import TD3Config, TD3Trainer

    env = SpotDogSlopeEnv(2, device=DEVICE, slope_deg=0.0)
    size = {}
    for lam in (0.0, 1.0):  # a high learning rate drives the unpenalised actor's pre-tanh output up fast
        start, size[lam] = _actor_output_before_and_after_training(
            env, tmp_path / f"{lam}", lambda actor, obs: actor.pre_activation(obs), preactivation_penalty=lam
        )
    assert size[0.0] > 3 * start and size[1.0] < start  # measured 0.12 -> 0.66 without, -> 0.08 with
    with pytest.raises(ValueError, match="preactivation_penalty = -0.1: must be a finite number >= 0"):
        TD3Trainer(env, TD3Config(preactivation_penalty=-0.1), tmp_path)


def test_prior_anchor_holds_the_actors_correction_near_its_prior(tmp_path):
    """TD3+BC's behaviour term with the heading-hold prior as the behaviour: from a random start TD3's own
    actor loss drives the correction c (the tanh output) away from 0; the anchor draws it in, the more the
    smaller α."""
    from wlocomotion.training.td3 import TD3Config, TD3Trainer

    env = SpotDogSlopeEnv(2, device=DEVICE, slope_deg=0.0)
    size = {}
    for alpha in (0.0, 0.1, 0.02):
        start, size[alpha] = _actor_output_before_and_after_training(
            env,
            tmp_path / f"{alpha}",
            lambda actor, obs: torch.tanh(actor.pre_activation(obs)),
            prior="heading_hold",
            prior_anchor=alpha,
        )
    # measured: 0.114 at the start; 0.302 without the anchor, 0.092 with α = 0.1, 0.021 with α = 0.02
    assert size[0.0] > 2 * start and size[0.1] < 0.9 * start and size[0.02] < 0.25 * start
    with pytest.raises(ValueError, match="prior_anchor = -1.0: must be a finite number >= 0"):
        TD3Trainer(env, TD3Config(prior_anchor=-1.0), tmp_path)


def test_committed_flat_ground_td3_policy_beats_the_open_loop_gait():
    """docs/results/models/spotdog_td3_0deg (step lengths only, pre-tanh penalty; spotdog.md): measured 4 envs x 4 s,
    reward 4.515 vs 4.342 per step, 0.226 vs 0.139 m/s."""
    from wlocomotion.eval.evaluate import evaluate_slope_walk
    from wlocomotion.export import load_deployment

    policy, meta = load_deployment(ROOT / "docs/results/models/spotdog_td3_0deg")
    env = SpotDogSlopeEnv(4, device=DEVICE, slope_deg=0.0, reset_joint_noise=0.0, seed=3)
    actor = policy.actor.to(DEVICE)
    with torch.no_grad():
        obs = env.reset()["observation"]
        assert torch.count_nonzero(actor(obs)[:, 4:]) == 0  # the x/z shifts stay at the nominal ellipse
        learned = evaluate_slope_walk(env, actor, seconds=4.0)
        nominal = evaluate_slope_walk(env, lambda obs: torch.zeros(obs.shape[0], 12, device=obs.device), seconds=4.0)
    assert learned["falls"] == 0 and learned["reward_per_step"] > nominal["reward_per_step"] + 0.1
    assert learned["forward_speed"] > 1.4 * nominal["forward_speed"] > 0.1 and learned["roll_error_mean_deg"] < 5.0


@pytest.mark.parametrize(
    ("name", "terrain", "slope", "prior_step", "seconds", "min_gain"),
    [
        ("spotdog_td3_residual", "slope", 0.0, 0.9, 4.0, 0.0),
        ("spotdog_td3_gpu", "slope", 9.0, 0.9, 4.0, 0.05),
        ("spotdog_td3_hill", "hill", 9.0, 1.0, 5.0, 0.1),
    ],
)
def test_committed_residual_policy_walks_at_least_as_its_heading_hold_prior_does_and_far_past_the_nominal_gait(
    name, terrain, slope, prior_step, seconds, min_gain
):
    """4 envs from the start; all three policies were trained with the prior anchor.
    docs/results/models/spotdog_td3_residual (trained on the 0/5/9° mixture) on 0° for 4 s: measured 5.933 per
    step at 0.667 m/s and 0.4° of yaw drift, its prior HeadingHold(0.9, 8) 5.890 at 0.654 m/s, the nominal gait
    4.836 at 0.371 m/s: it must beat its prior (``min_gain`` = 0). spotdog_td3_gpu (the same mixture, trained on a
    GPU) on 9° for 4 s: 5.735 at 0.595 m/s and 0.5°, its prior 5.619 at 0.566 m/s, the nominal gait 4.601 at
    0.300 m/s: it must beat its prior by ``min_gain`` = 0.05 (over the protocol's 64 worlds x 20 s by 0.010). spotdog_td3_hill (trained on Terrain.hill(9°)) for 5 s, over the flat and up the ramp: 5.667 at
    0.589 m/s and 1.6°, its prior HeadingHold(1, 8) 5.374 at 0.518 m/s, the nominal gait 4.427 at 0.256 m/s: it
    must beat its prior by ``min_gain`` = 0.1. (Another 2-core CPU gave the 0° numbers of the
    earlier residual policy to every digit but the hill's prior at 5.432: the hill's rollouts differ between
    machines.)"""
    from wlocomotion.eval.evaluate import evaluate_slope_walk
    from wlocomotion.export import load_deployment
    from wlocomotion.gait.trajectory import LONG_STEPS, TrajectoryConfig
    from wlocomotion.modules.heading import HeadingHold

    policy, meta = load_deployment(ROOT / "docs/results/models" / name)
    assert TrajectoryConfig(**meta["trajectory"]) == TrajectoryConfig(**LONG_STEPS)
    env = SpotDogSlopeEnv(
        4,
        device=DEVICE,
        terrain=terrain,
        slope_deg=slope,
        reset_joint_noise=0.0,
        seed=3,
        trajectory=TrajectoryConfig(**LONG_STEPS),
    )
    with torch.no_grad():
        runs = {
            "learned": evaluate_slope_walk(env, policy.actor.to(DEVICE), seconds=seconds),
            "prior": evaluate_slope_walk(env, HeadingHold(prior_step, 8.0).to(DEVICE), seconds=seconds),
            "nominal": evaluate_slope_walk(env, lambda obs: obs.new_zeros(obs.shape[0], 12), seconds=seconds),
        }
    learned, prior, nominal = runs["learned"], runs["prior"], runs["nominal"]
    assert all(r["falls"] == 0 for r in runs.values())
    assert learned["reward_per_step"] > nominal["reward_per_step"] + 0.8
    assert learned["forward_speed"] > 1.5 * nominal["forward_speed"] and learned["yaw_drift_deg"] < 5.0
    assert learned["reward_per_step"] > prior["reward_per_step"] + min_gain


@pytest.mark.parametrize(("name", "slope"), [("spotdog_td3_9deg", 9.0), ("spotdog_td3_residual", 5.0)])
def test_committed_td3_policy_climbs_its_slope_faster_than_the_open_loop_gait(name, slope):
    """The 9° policy (the generator's default range) and the residual heading-hold policy (LONG_STEPS, trained
    on the 0/5/9° mixture), each through the trajectory generator saved in its bundle."""
    from wlocomotion.eval.evaluate import evaluate_slope_walk
    from wlocomotion.export import load_deployment
    from wlocomotion.gait.trajectory import TrajectoryConfig

    policy, meta = load_deployment(ROOT / "docs/results/models" / name)
    assert meta["output"]["kind"] == "joint_targets"
    trajectory = TrajectoryConfig(**meta["trajectory"])
    env = SpotDogSlopeEnv(4, device=DEVICE, slope_deg=slope, reset_joint_noise=0.0, seed=3, trajectory=trajectory)
    actor = policy.actor.to(DEVICE)  # the TorchScript actor inside the bundle (generator and IK run in the env)
    with torch.no_grad():
        learned = evaluate_slope_walk(env, actor, seconds=4.0)
        nominal = evaluate_slope_walk(env, lambda obs: torch.zeros(obs.shape[0], 12, device=obs.device), seconds=4.0)
    assert learned["falls"] == 0 and learned["forward_speed"] > 1.5 * nominal["forward_speed"] > 0.05
    assert learned["roll_error_mean_deg"] < 5.0
    for run in (learned, nominal):  # the five reward terms add up to the reward (no env fell or timed out)
        terms = sum(run[f"reward_{t}"] for t in ("roll", "pitch", "yaw", "height", "progress"))
        assert terms == pytest.approx(run["reward_per_step"], rel=1e-4)
    if (
        slope == 9.0
    ):  # the attitude target (|roll|, |pitch - slope| < 5° while climbing); on 5° the policy holds its body nearly level (spotdog.md)
        assert learned["pitch_error_mean_deg"] < 5.0
