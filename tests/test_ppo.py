"""PPO teacher: a tiny CPU run learns, resume continues, the exported policy equals the eager actor."""

import json

import pytest
import torch

from wlocomotion.envs import TrotEnv
from wlocomotion.export import export_policy, load_deployment
from wlocomotion.training import PPOConfig, PPOTrainer

SMALL = dict(actor_hidden=(64, 64), critic_hidden=(64, 64), save_interval=1000)


@pytest.fixture(scope="module")
def forward_env():
    return TrotEnv(32, seed=0, command_ranges={"vx": (0.0, 1.0), "vy": (0.0, 0.0), "wz": (0.0, 0.0)})


def test_tiny_ppo_run_raises_the_return(forward_env, tmp_path):
    trainer = PPOTrainer(forward_env, PPOConfig(iterations=30, **SMALL), tmp_path)
    history = trainer.train()
    reward = torch.tensor([h["reward"] for h in history])
    first, last = reward[:5].mean(), reward[-5:].mean()
    assert last > 1.2 * first, (first, last)
    assert (tmp_path / "ppo" / "scalars" / "reward.csv").is_file()
    assert json.loads((tmp_path / "config.json").read_text())["clip_epsilon"] == 0.2


def test_resume_continues_from_the_checkpoint(forward_env, tmp_path):
    a = PPOTrainer(forward_env, PPOConfig(iterations=2, **SMALL), tmp_path)
    a.train()
    saved = {k: v.clone() for k, v in a.actor.state_dict().items()}
    b = PPOTrainer(forward_env, PPOConfig(iterations=4, **SMALL), tmp_path)
    b.load(tmp_path / "checkpoint.pt")
    assert b.iteration == 2 and b.env_steps == a.env_steps and b.lr == a.lr
    for k, v in b.actor.state_dict().items():
        assert torch.equal(v, saved[k]), k
    history = b.train()
    assert [h["iteration"] for h in history] == [1, 2, 3, 4]


def test_warm_start_loads_the_networks_but_not_the_counters(forward_env, tmp_path):
    a = PPOTrainer(forward_env, PPOConfig(iterations=2, **SMALL), tmp_path / "a")
    a.train()
    b = PPOTrainer(forward_env, PPOConfig(iterations=1, learning_rate=3e-4, **SMALL), tmp_path / "b")
    b.load(tmp_path / "a" / "checkpoint.pt", networks_only=True)
    assert b.iteration == 0 and b.env_steps == 0 and b.lr == 3e-4 and b.history == []
    for net_a, net_b in ((a.actor, b.actor), (a.critic, b.critic)):
        for (k, v), w in zip(net_a.state_dict().items(), net_b.state_dict().values()):
            assert k.endswith("norm.count") or torch.equal(v, w), k
    assert not b.optim.state  # a fresh optimizer: no Adam moments carried over
    # the normalizer statistics stay, but only as a prior worth 10 batches of the new task
    norm_a, norm_b = a.actor.module[0].module.norm, b.actor.module[0].module.norm
    assert float(norm_b.count) == min(float(norm_a.count), 10 * 32 * b.cfg.steps_per_env)
    assert torch.equal(norm_a.mean, norm_b.mean) and torch.equal(norm_a.var, norm_b.var)


def test_discounted_normalizer_learns_the_scale_of_a_feature_that_was_constant():
    from wlocomotion.modules.policies import RunningNorm

    norm = RunningNorm(2)
    norm.update(torch.stack([torch.randn(100_000), torch.ones(100_000)], -1))  # feature 1: friction at mu = 1
    assert float(norm.var[1]) < 1e-8 and float(norm(torch.tensor([[0.0, 0.05]]))[0, 1]) == -10.0  # clipped
    norm.discount(1000)
    for _ in range(10):  # ten batches of the new task: mu ~ U[0.05, 1]
        norm.update(torch.stack([torch.randn(1000), 0.05 + 0.95 * torch.rand(1000)], -1))
    assert 0.6 < float(norm.var[1]) / (0.95**2 / 12) < 1.2 and abs(float(norm.var[0]) - 1.0) < 0.05
    assert -2.5 < float(norm(torch.tensor([[0.0, 0.05]]))[0, 1]) < -1.0


def test_exported_policy_equals_eager_actor(forward_env, tmp_path):
    trainer = PPOTrainer(forward_env, PPOConfig(iterations=1, **SMALL), tmp_path)
    trainer.train()
    head = trainer.actor.module[0].module
    obs = {"policy": 45, "privileged": 22}
    export_policy(
        head,
        tmp_path / "export",
        robot=forward_env.robot,
        observation=obs,
        action_scale=0.25,
        action_clip=4.0,
        control_rate_hz=100.0,
        source_checkpoint=tmp_path / "checkpoint.pt",
        env_info=forward_env.deploy_info(),
    )
    policy, meta = load_deployment(tmp_path / "export")
    assert meta["joint_names"] == list(forward_env.robot.joint_names) and meta["kp"] == 20.0
    assert [o["key"] for o in meta["observation"]] == ["policy", "privileged"]
    # named fields tile each group exactly, in order
    for group in meta["observation"]:
        fields = group["fields"]
        assert fields[0]["start"] == 0 and sum(f["size"] for f in fields) == group["size"]
        assert all(a["start"] + a["size"] == b["start"] for a, b in zip(fields, fields[1:]))
    names = [f["name"] for f in meta["observation"][0]["fields"]]
    assert names[:3] == ["base_ang_vel", "projected_gravity", "command_vel"]
    with pytest.raises(ValueError, match="cover"):
        export_policy(
            head,
            tmp_path / "bad",
            robot=forward_env.robot,
            observation={"policy": 44, "privileged": 22},
            action_scale=0.25,
            action_clip=4.0,
            control_rate_hz=100.0,
            env_info=forward_env.deploy_info(),
        )
    td = forward_env.reset()
    for _ in range(100):
        x = torch.cat([td["policy"], td["privileged"]], dim=-1)
        with torch.no_grad():
            eager, _ = head(td["policy"], td["privileged"])
        assert torch.allclose(policy(x), eager, atol=1e-5)
        td = forward_env.step(td.set("action", eager))["next"]
    # a corrupted bundle is refused
    (tmp_path / "export" / "policy.pt").write_bytes(b"not a policy")
    with pytest.raises(ValueError, match="sha256"):
        load_deployment(tmp_path / "export")


def test_random_episode_start_spreads_the_time_outs(tmp_path):
    env = TrotEnv(16, seed=0, episode_length_s=0.5)  # 50 control steps
    trainer = PPOTrainer(env, PPOConfig(iterations=1, steps_per_env=8, random_episode_start=True, **SMALL), tmp_path)
    batch_steps = []
    trainer.train(on_iteration=lambda t, m: batch_steps.append(env.episode_step.clone()))
    steps = batch_steps[0]
    assert steps.unique().numel() >= 8, steps  # spread over the episode
    assert bool((steps < env.max_episode_steps).all())
    plain = TrotEnv(16, seed=0, episode_length_s=0.5)
    PPOTrainer(plain, PPOConfig(iterations=1, steps_per_env=8, **SMALL), tmp_path / "plain").train()
    assert plain.episode_step.unique().numel() <= 2, plain.episode_step  # all together (falls aside)
