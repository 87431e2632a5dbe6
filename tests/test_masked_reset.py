"""The masked reset of ``LocomotionEnv.maybe_reset`` (``masked_reset``: no host read of ``done``) gives the same
states and root tensordicts as TorchRL's ``EnvBase.maybe_reset``, and leaves rows that are not done alone."""

import pytest
import torch
from conftest import DEVICE, same
from torchrl.envs.utils import step_mdp

from wlocomotion.envs import GaitTrotEnv, SpotDogSlopeEnv


def _make(kind: str):
    if kind == "gait_trot":  # friction drawn per reset, history and obs noise: every reset hook in use
        return GaitTrotEnv(4, device=DEVICE, seed=5, friction_range=(0.05, 1.0), history_length=3)
    return SpotDogSlopeEnv(4, device=DEVICE, seed=5, slope_deg=5.0, friction_range=(0.4, 1.0))


def _stepped_twins(kind: str, steps: int = 5, outputs: list | None = None):
    """Two envs of the same seed after the same ``steps`` steps, with the root of the next step of each (and,
    in ``outputs``, each one's last step output, as the step's static buffers would hold it)."""
    envs, roots = [], []
    for _ in range(2):
        env = _make(kind)
        td = env.reset()
        gen = torch.Generator(device=DEVICE).manual_seed(0)
        for _ in range(steps):
            action = torch.rand(env.action_spec.shape, generator=gen, device=DEVICE) * 2 - 1
            stepped = env.step(td.set("action", action * env.action_clip * 0.3))
            td = step_mdp(stepped, exclude_action=False)
        envs.append(env)
        roots.append(td)
        if outputs is not None:
            outputs.append({k: v.clone() for k, v in stepped["next"].items()})
    return envs, roots


def _state(env) -> list[torch.Tensor]:
    w = env.world
    return [w.base_pos, w.base_quat, w.joint_pos, w.joint_vel, w.friction, env.episode_step, env.last_action]


@pytest.mark.parametrize("kind", ["gait_trot", "spotdog"])
def test_masked_reset_equals_torchrl_partial_reset(kind):
    (a, b), (ta, tb) = _stepped_twins(kind)
    done = torch.tensor([True, False, True, False], device=DEVICE)[:, None]
    for td in (ta, tb):  # rows 0 and 2 ended their episode (truncated) on this step
        td.set("done", done.clone()).set("truncated", done.clone())
    before = [t.clone() for t in _state(b)]
    out_a = a.maybe_reset(ta)  # TorchRL: done.any() on the host, then reset(td) with "_reset"
    b.masked_reset = True
    out_b = b.maybe_reset(tb)
    assert "_reset" not in out_b.keys()
    for key in out_a.keys(include_nested=True, leaves_only=True):
        if key in ("_reset", "action"):  # TorchRL's reset also zeroes the reset rows' action: the policy's to write
            continue
        assert same(out_a[key], out_b[key]), key
    for sa, sb in zip(_state(a), _state(b)):
        assert same(sa, sb)
    assert out_b["is_init"][:, 0].tolist() == [True, False, True, False]
    assert not out_b["done"].any() and not out_b["truncated"].any() and not out_b["terminated"].any()
    assert b.episode_step.tolist()[0] == 0 and b.episode_step.tolist()[1] == 5
    keep = ~done[:, 0]
    for now, then in zip(_state(b), before):  # the rows that are not done: bit for bit
        assert torch.equal(now[keep], then[keep])


@pytest.mark.parametrize("kind", ["gait_trot", "spotdog"])
def test_masked_reset_without_done_rows_changes_nothing(kind):
    (_, b), (_, tb) = _stepped_twins(kind)
    assert not tb["done"].any()
    before, root = [t.clone() for t in _state(b)], tb.clone()
    b.masked_reset = True
    out = b.maybe_reset(tb)
    for now, then in zip(_state(b), before):
        assert torch.equal(now, then)
    for key in root.keys(include_nested=True, leaves_only=True):
        assert torch.equal(out[key], root[key]), key


@pytest.mark.parametrize("kind", ["gait_trot", "spotdog"])
def test_the_recorded_reset_s_static_buffers_give_the_same_root_and_states(kind):
    """What the CUDA graphs of the masked reset run (their warm-up included), run eagerly: the same result as
    TorchRL's reset."""

    def record_eagerly(fns, warm_up=None):  # LocomotionEnv._record without CUDA: the warm-up, then the functions
        for _ in range(2):
            for fn in fns:
                fn()
        return tuple(fns), [None] * len(fns)

    outputs = []
    (a, b), (ta, tb) = _stepped_twins(kind, outputs=outputs)
    done = torch.tensor([False, True, True, False], device=DEVICE)[:, None]
    for td, out in zip((ta, tb), outputs):  # rows 1 and 2 ended their episode (terminated) on this step
        td.set("done", done.clone()).set("terminated", done.clone())
        out.update(done=done.clone(), terminated=done.clone())
    out_a = a.maybe_reset(ta)
    # b as on CUDA: the step's static outputs as the step graphs leave them, graphs "recorded" eagerly
    b.masked_reset, b.use_cuda_graph, b._post_out, b._record = True, True, outputs[1], record_eagerly
    out_b = b.maybe_reset(tb)
    assert b._reset_graphs and set(b._reset_out) == set(outputs[1]) - {"reward"}
    for key in b._reset_out:
        assert same(out_a[key], out_b[key]), key
    for sa, sb in zip(_state(a), _state(b)):
        assert same(sa, sb)


@pytest.mark.skipif(not DEVICE.startswith("cuda"), reason="the recorded reset needs a GPU")
@pytest.mark.parametrize("kind", ["gait_trot", "spotdog"])
def test_the_recorded_reset_equals_torchrl_reset_on_cuda(kind):
    (a, b), (ta, tb) = _stepped_twins(kind)
    b.masked_reset = True
    gen = torch.Generator(device=DEVICE).manual_seed(1)
    for done in ([True, False, True, False], [False, False, False, True]):  # the second call replays the graphs
        done = torch.tensor(done, device=DEVICE)[:, None]
        for td in (ta, tb):
            td.set("done", done.clone()).set("truncated", done.clone())
        out_a, out_b = a.maybe_reset(ta), b.maybe_reset(tb)
        assert b._reset_graphs  # recorded, not the eager fallback
        for key in b._reset_out:
            assert same(out_a[key], out_b[key]), key
        for sa, sb in zip(_state(a), _state(b)):
            assert same(sa, sb)
        action = (torch.rand(a.action_spec.shape, generator=gen, device=DEVICE) * 2 - 1) * a.action_clip * 0.3
        ta = step_mdp(a.step(out_a.set("action", action)), exclude_action=False)
        tb = step_mdp(b.step(out_b.set("action", action.clone())), exclude_action=False)


def test_torchrl_reset_is_the_default():
    env = SpotDogSlopeEnv(2, device=DEVICE, seed=0)
    assert env.masked_reset is False
