"""The envs write ``is_init`` as TorchRL's ``InitTracker`` would: the OU exploration noise restarts with every
episode (with either reset path of ``maybe_reset``), and neither the OU module nor the collector warns about a
missing ``is_init``."""

import warnings

import pytest
import torch
from conftest import DEVICE

from wlocomotion.envs import SpotDogSlopeEnv, TrotEnv


def _collect_one_batch(trainer) -> tuple:
    """One batch of ``trainer.make_collector()`` and the warnings raised while making and running it."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        collector = trainer.make_collector()
        batch = next(iter(collector))
        collector.shutdown()
    messages = [str(w.message) for w in caught if "is_init" in str(w.message) or "InitTracker" in str(w.message)]
    return batch, messages


@pytest.mark.parametrize("masked_reset", [False, True])
def test_td3_ou_noise_restarts_at_every_episode_start(tmp_path, masked_reset):
    from wlocomotion.training.td3 import TD3Config, TD3Trainer

    # 10-step episodes (0.2 s at 50 Hz), 30 steps per env: every env starts 3 episodes in the batch
    env = SpotDogSlopeEnv(4, device=DEVICE, slope_deg=0.0, episode_length_s=0.2)
    env.masked_reset = masked_reset
    theta = 0.04
    cfg = TD3Config(
        init_random_steps=0,
        actor_hidden=(16,),
        critic_hidden=(16,),
        exploration="ou",
        exploration_noise=0.3,
        ou_theta=theta,
        steps_per_env=30,
    )
    trainer = TD3Trainer(env, cfg, tmp_path)
    batch, messages = _collect_one_batch(trainer)
    assert messages == []
    is_init, done = batch["is_init"][..., 0], batch["next", "done"][..., 0]  # (4, 30)
    # is_init marks exactly the first step and the step after every done
    expected = torch.cat([torch.ones(4, 1, dtype=torch.bool, device=done.device), done[:, :-1]], dim=1)
    assert torch.equal(is_init, expected) and int(is_init.sum()) == 12
    with torch.no_grad():
        mean = trainer.actor(batch.clone())["action"]  # the deterministic actor on the same observations
    noise = batch["action"] - mean  # (4, 30, 12): the OU state after each step's update
    prev, cur, fresh = noise[:, :-1], noise[:, 1:], is_init[:, 1:]
    step_std = 0.3 * (2 * theta - theta**2) ** 0.5  # 0.0835: one OU step from a zero state

    def corr(a, b):
        return float(torch.corrcoef(torch.stack([a.reshape(-1), b.reshape(-1)]))[0, 1])

    # within an episode the noise carries over (corr ~ 0.96); at a reset it starts again from zero:
    # uncorrelated with the last episode's state, and of one step's size
    assert corr(cur[~fresh], prev[~fresh]) > 0.8  # measured 0.90
    assert abs(corr(cur[fresh], prev[fresh])) < 0.3  # measured -0.08; without is_init 0.96
    # measured 0.089 and 0.25 (without is_init 0.26 at the resets too)
    assert 0.6 * step_std < float(cur[fresh].std()) < 1.4 * step_std < float(prev[fresh].std())


def test_ppo_collector_carries_is_init_without_warnings(tmp_path):
    from wlocomotion.training import PPOConfig, PPOTrainer

    env = TrotEnv(2, device=DEVICE, seed=0)
    config = PPOConfig(steps_per_env=4, actor_hidden=(16,), critic_hidden=(16,), save_interval=1000)
    batch, messages = _collect_one_batch(PPOTrainer(env, config, tmp_path))
    assert messages == []
    assert batch["is_init"][..., 0].tolist() == [[True, False, False, False]] * 2
    # one device for the whole batch: a CUDA-graph replay of the policy refuses inputs that hold a tensor
    # on another device
    assert batch.device == env.device
    assert {v.device for v in batch.values(include_nested=True, leaves_only=True)} == {env.device}
