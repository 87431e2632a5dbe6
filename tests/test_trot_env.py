"""TrotEnv: the TorchRL contract, standing, partial reset, NaN containment, terminations."""

import pytest
import torch
from conftest import DEVICE, same
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.envs.utils import check_env_specs

from wlocomotion.envs import TrotEnv


@pytest.fixture(scope="module")
def env():
    return TrotEnv(4, device=DEVICE, seed=0)


def test_check_env_specs(env):
    check_env_specs(env)
    assert env.observation_spec["policy"].shape == (4, 45)
    assert env.observation_spec["privileged"].shape == (4, 22)
    assert env.action_spec.shape == (4, 12)
    assert env.full_reward_spec["reward"].shape == (4, 1)
    for key in ("done", "terminated", "truncated"):
        assert env.full_done_spec[key].shape == (4, 1)


def test_collector_runs(env):
    collector = Collector(env, policy=None, frames_per_batch=32, total_frames=64)
    sizes = []
    for batch in collector:
        sizes.append(batch.numel())
        assert torch.isfinite(batch["next", "policy"]).all()
        assert batch["next", "reward"].shape == (4, 8, 1)
    collector.shutdown()
    assert sizes == [32, 32]


def test_zero_action_stands_for_two_seconds():
    env = TrotEnv(2, device=DEVICE, seed=1, reset_joint_noise=0.0, reset_yaw_range=0.0)
    env.reset()
    nominal = env.robot.nominal_base_height
    zero = env.action_spec.zero()
    heights = []
    td = env.reset()
    for _ in range(200):
        td = env.step(td.set("action", zero))["next"]
        heights.append(td["privileged"][:, 16].clone())
        assert not td["done"].any()
    heights = torch.stack(heights)
    assert (heights - nominal).abs().max() < 0.02
    joint_offset = td["policy"][:, 9:21]
    standing = torch.tensor(env.robot.standing_joint_pos, device=DEVICE) - torch.tensor(
        env.robot.default_joint_pos, device=DEVICE
    )
    assert torch.allclose(joint_offset, standing.expand(2, -1), atol=0.05)


def test_partial_reset_and_nan_action_leave_other_rows_alone():
    """Rows 1..3 evolve identically whether row 0 gets a NaN action (and is reset) or not."""
    a, b = TrotEnv(4, device=DEVICE, seed=5), TrotEnv(4, device=DEVICE, seed=5)
    ta, tb = a.reset(), b.reset()
    assert torch.equal(ta["policy"], tb["policy"])
    g = torch.Generator().manual_seed(1)
    for i in range(10):
        act = 0.5 * torch.randn(4, 12, generator=g).to(DEVICE)
        bad = act.clone()
        if i == 5:
            bad[0] = float("nan")
        ta = a.step(ta.set("action", bad))["next"]
        tb = b.step(tb.set("action", act))["next"]
        assert torch.isfinite(ta["policy"]).all() and torch.isfinite(ta["privileged"]).all()
        assert same(ta["policy"][1:], tb["policy"][1:])
        if i == 5:
            assert ta["terminated"][0].item() and ta["reward"][0].item() == 0.0
            # the collector would now reset row 0 only
            before = ta["policy"][1:].clone()
            ta = a.reset(ta.set("_reset", ta["done"].clone()))
            assert torch.equal(ta["policy"][1:], before)  # the reset itself touches nothing else
            assert a.episode_step[0] == 0 and (a.episode_step[1:] == 6).all()
            tb = b.reset(tb.set("_reset", torch.tensor([[True], [False], [False], [False]], device=DEVICE)))


def test_seeded_envs_repeat():
    outs = []
    for _ in range(2):
        e = TrotEnv(2, device=DEVICE, seed=11)
        e.set_seed(11)
        td = e.reset()
        g = torch.Generator().manual_seed(0)
        for _ in range(5):
            td = e.step(td.set("action", torch.randn(2, 12, generator=g).to(DEVICE)))["next"]
        outs.append(td["policy"])
    assert same(outs[0], outs[1])


def test_timeout_truncates_and_fall_terminates():
    e = TrotEnv(2, device=DEVICE, seed=0, episode_length_s=0.05)  # 5 control steps
    td = e.reset()
    for _ in range(5):
        td = e.step(td.set("action", e.action_spec.zero()))["next"]
    assert td["truncated"].all() and not td["terminated"].any() and td["done"].all()
    # an upside-down robot has fallen
    upside = torch.tensor([[1.0, 0.0, 0.0, 0.0]], device=DEVICE).expand(2, 4)  # 180 degrees about x
    pos = e.world.init_base_pos.clone()
    pos[:, 2] = 0.4
    e.world.reset(base_quat=upside, base_pos=pos)
    td = e.step(td.set("action", e.action_spec.zero()))["next"]
    assert td["terminated"].all()


def test_invalid_arguments_raise_value_error(env):
    with pytest.raises(ValueError, match="num_envs"):
        TrotEnv(0)
    with pytest.raises(ValueError, match="cuda:7|tpu"):
        TrotEnv(1, device="tpu")
    with pytest.raises(ValueError, match="lava"):
        TrotEnv(1, terrain="lava")
    with pytest.raises(ValueError, match="warp_speed"):
        TrotEnv(1, warp_speed=9)
    with pytest.raises(ValueError, match=r"\(4, 12\)"):
        env.step(TensorDict({"action": torch.zeros(4, 11, device=DEVICE)}, batch_size=[4], device=DEVICE))


@pytest.mark.parametrize("kind", ["trot", "gait_trot"])
def test_graph_warm_up_does_not_advance_the_env(kind):
    """CUDA-graph capture runs the step's torch work twice as warm-up; every piece of state it touches
    (clocks, commands, counters) must be restored, or the captured env starts a few steps ahead (this
    caught a gait-clock offset on the GPU). Checked on any device by running the warm-up eagerly."""
    from wlocomotion.envs import GaitTrotEnv

    make = (
        (lambda: TrotEnv(4, device=DEVICE, seed=2, use_cuda_graph=False))
        if kind == "trot"
        else (lambda: GaitTrotEnv(4, device=DEVICE, seed=2, use_cuda_graph=False, obs_noise=1.0, history_length=3))
    )
    a, b = make(), make()
    ta, tb = a.reset(), b.reset()
    g = torch.Generator().manual_seed(5)
    for i in range(6):
        act = torch.randn(4, 12, generator=g).to(DEVICE)
        a._action_in.copy_(act)
        if i in (0, 3):
            a._without_advancing(lambda: a._warm_up(a._pre_physics, a._post_physics))
        ta = a.step_and_maybe_reset(ta.set("action", act))[1]
        tb = b.step_and_maybe_reset(tb.set("action", act.clone()))[1]
        for key in ta.keys():
            assert same(ta[key], tb[key]), (i, key)


@pytest.mark.skipif(not DEVICE.startswith("cuda"), reason="CUDA graphs of the env step need a GPU")
@pytest.mark.parametrize("kind", ["trot", "gait_trot"])
def test_cuda_graph_step_equals_eager_step(kind):
    """The CUDA-graph replay of the per-step torch work gives the eager results (random commands and
    observation noise included: they are drawn outside the graphs), whether the graphs are recorded in the
    first step or before it by ``prepare_step`` (as the trainers do)."""
    from wlocomotion.envs import GaitTrotEnv

    make = (
        (lambda **kw: TrotEnv(64, device=DEVICE, seed=2, **kw))
        if kind == "trot"
        else (lambda **kw: GaitTrotEnv(64, device=DEVICE, seed=2, obs_noise=1.0, **kw))
    )
    a, b = make(), make(use_cuda_graph=False)
    ta, tb = a.reset(), b.reset()
    if kind == "gait_trot":
        assert a.prepare_step() > 0.0 and a.prepare_step() == 0.0  # recorded once, without advancing the env
    g = torch.Generator().manual_seed(4)
    for i in range(30):
        act = torch.randn(64, 12, generator=g).to(DEVICE)
        if i == 10:
            act[3] = float("nan")
        ta = a.step_and_maybe_reset(ta.set("action", act))[1]
        tb = b.step_and_maybe_reset(tb.set("action", act.clone()))[1]
        for key in ("policy", "privileged"):
            assert same(ta[key], tb[key]), (i, key)
