"""GaitTrotEnv: the paper's 37-dim state, gait clock, r_task*exp(r_aux) reward and touchdown penalty."""

import math

import pytest
import torch
from conftest import DEVICE
from torchrl.envs.utils import check_env_specs

from wlocomotion.envs import GaitTrotEnv
from wlocomotion.envs.gait_trot import DEFAULT_REWARD_WEIGHTS, GaitTrotEnvConfig
from wlocomotion.envs.rewards import compose


@pytest.fixture(scope="module")
def env():
    return GaitTrotEnv(4, device=DEVICE, seed=0)


def test_specs_and_state_layout(env):
    check_env_specs(env)
    td = env.reset()
    p = td["policy"]
    assert p.shape == (4, 57)
    w = env.world
    assert torch.allclose(p[:, 0:12], w.joint_pos - w.default_joint_pos)
    assert torch.allclose(p[:, 24:27], w.base_ang_vel) and torch.allclose(p[:, 27:30], w.projected_gravity)
    assert torch.allclose(p[:, 30:33], env.commands[:, 0:3])
    assert torch.allclose(p[:, 33:36], env.commands[:, 3:6])  # f, h_com, h_foot
    assert torch.all(p[:, 36] == 0)  # gait phase right after reset
    # clock: sin/cos of the trot leg phases (LF, RF, LH, RH) = (0, .5, .5, 0) at t = 0
    assert torch.allclose(p[0, 37:41], torch.zeros(4, device=DEVICE), atol=1e-6)
    assert torch.allclose(p[0, 41:45], torch.tensor([1.0, -1.0, -1.0, 1.0], device=DEVICE), atol=1e-6)


def test_clock_advances_at_the_commanded_frequency(env):
    td = env.reset()
    f = env.commands[:, 3].clone()
    for _ in range(7):
        td = env.step(td.set("action", env.action_spec.zero()))["next"]
    assert torch.allclose(td["policy"][:, 36], torch.remainder(7 * f / 100.0, 1.0), atol=1e-5)


def test_reward_is_task_times_exp_aux_of_its_terms(env):
    td = env.reset()
    g = torch.Generator().manual_seed(0)
    for _ in range(5):
        action = (0.3 * torch.randn(4, 12, generator=g)).to(DEVICE)
        prev_action = env.last_action.clone()
        td = env.step(td.set("action", action))["next"]
    # recompute from the current state with the same action
    env.last_action.copy_(prev_action)
    task, aux = env.reward_terms(action)
    total, terms = compose(task, aux, env.cfg.reward_weights)
    assert torch.allclose(td["reward"][:, 0], total, atol=1e-5)
    assert torch.allclose(total, terms["r_task"] * torch.exp(terms["r_aux"]))
    metrics = env.batch_metrics(td.unsqueeze(1).set("next", td.unsqueeze(1)))
    assert "reward/foot_placement" in metrics and metrics["reward/foot_placement"] <= 0


def test_tracking_sigma_sets_the_width_of_the_velocity_kernels():
    envs = [GaitTrotEnv(2, device=DEVICE, seed=3, config=GaitTrotEnvConfig(tracking_sigma=s)) for s in (0.25, 0.1)]
    action = torch.full((2, 12), 0.2, device=DEVICE)
    terms = []
    for e in envs:
        td = e.reset()
        for _ in range(3):
            td = e.step(td.set("action", action))["next"]
        terms.append(e.reward_terms(action)[0])
    for key in ("lin_vel", "ang_vel"):  # the same state: log of the term scales as 1 / sigma
        wide, narrow = terms[0][key].double(), terms[1][key].double()
        assert (wide < 1).all(), key
        assert torch.allclose(torch.log(narrow), 2.5 * torch.log(wide), rtol=1e-4, atol=1e-7), key
    with pytest.raises(ValueError, match="tracking_sigma must be > 0, got 0.0"):
        GaitTrotEnv(1, device=DEVICE, config=GaitTrotEnvConfig(tracking_sigma=0.0))


def test_foot_placement_penalty_only_at_touchdown(env):
    """Lift every foot by dropping the robot; the penalty is charged on the touchdown step only."""
    env.reset()
    pos = env.world.init_base_pos.clone()
    pos[:, 2] += 0.05
    env.world.reset(base_pos=pos)
    env._prev_contact.zero_()
    zero = env.action_spec.zero()
    charged = []
    for _ in range(20):
        task, aux = env.reward_terms(zero)
        charged.append((aux["foot_placement"] > 0, env.world.foot_contact & ~env._prev_contact))
        env._prev_contact.copy_(env.world.foot_contact)
        env.world.step(env.world.default_joint_pos.expand(4, -1))
    hits = torch.stack([c[0] for c in charged])  # (steps, envs)
    touches = torch.stack([c[1].any(-1) for c in charged])
    assert hits.any(), "the robot never touched down"
    assert torch.equal(hits, touches)  # charged exactly on touchdown steps
    assert hits.sum(0).max() <= 4  # at most one charge per foot and fall


def test_bad_gait_is_refused():
    with pytest.raises(ValueError, match="gallop"):
        GaitTrotEnv(1, gait="gallop")


def test_friction_range_is_drawn_per_env_at_reset():
    env = GaitTrotEnv(4, device=DEVICE, seed=3, friction_range=(0.05, 0.3))
    td = env.reset()
    mu = env.world.friction.clone()
    assert bool(((mu >= 0.05) & (mu <= 0.3)).all()) and len(set(mu.tolist())) == 4
    assert torch.allclose(td["privileged"][:, 0], mu)
    env.reset(td.set("_reset", torch.tensor([[True], [False], [False], [False]], device=DEVICE)))
    assert env.world.friction[0] != mu[0] and torch.equal(env.world.friction[1:], mu[1:])
    with pytest.raises(ValueError, match="friction_range"):
        GaitTrotEnv(1, device=DEVICE, friction_range=(0.5, 0.1))


def test_log_uniform_friction_gives_each_factor_of_friction_an_equal_share():
    """With the same seed both envs draw the same u ~ U(0, 1): uniform mu = lo + (hi - lo) u, log-uniform
    mu = lo (hi / lo)^u, so ln(mu / lo) / ln(hi / lo) of the second is u of the first."""
    lo, hi = 0.05, 1.0
    uni = GaitTrotEnv(64, device=DEVICE, seed=4, friction_range=(lo, hi))
    log = GaitTrotEnv(64, device=DEVICE, seed=4, friction_range=(lo, hi), friction_distribution="log_uniform")
    uni.reset(), log.reset()
    u = (uni.world.friction - lo) / (hi - lo)
    mu = log.world.friction
    assert bool(((mu >= lo) & (mu <= hi)).all())
    assert torch.allclose(torch.log(mu / lo) / math.log(hi / lo), u, atol=1e-5)
    # P(mu < 0.1) = ln 2 / ln 20 = 0.23 log-uniformly, (0.1 - 0.05) / 0.95 = 0.05 uniformly
    assert 0.1 < float((mu < 0.1).float().mean()) < 0.4 and float((uni.world.friction < 0.1).float().mean()) < 0.15
    with pytest.raises(ValueError, match=r"needs low > 0, got \(0.0, 1.0\)"):
        GaitTrotEnv(1, device=DEVICE, friction_range=(0.0, 1.0), friction_distribution="log_uniform")
    with pytest.raises(ValueError, match="'lognormal'"):
        GaitTrotEnv(1, device=DEVICE, friction_distribution="lognormal")


def test_batch_metrics_report_the_ice_of_a_friction_randomised_batch():
    """ice/share, ice/lin_vel_error and ice/fall_rate are those of the samples with μ < 0.1 (privileged μ)."""
    from wlocomotion.envs.gait_trot import ICE_MU

    env = GaitTrotEnv(8, device=DEVICE, seed=2, friction_range=(0.05, 0.15))
    batch = env.rollout(3, break_when_any_done=False)  # (8, 3)
    nxt = batch["next"]
    ice = nxt["privileged"][..., 0] < ICE_MU
    assert 0 < int(ice.sum()) < ice.numel()
    fell = torch.zeros_like(ice)
    fell[:, 2] = True  # half of the robots "fall" at the last step: the ice rows among them count
    fell[4:] = False
    nxt["terminated"] = fell.unsqueeze(-1)
    metrics = env.batch_metrics(batch)
    cmd = nxt["policy"][..., env.command_slice][..., 0:2]
    err = torch.linalg.vector_norm(nxt["privileged"][..., 13:15] - cmd, dim=-1)
    assert metrics["ice/share"] == pytest.approx(float(ice.float().mean()))
    assert metrics["ice/lin_vel_error"] == pytest.approx(float(err[ice].mean()), rel=1e-5)
    assert metrics["ice/fall_rate"] == pytest.approx(float((fell & ice).sum() / ice.sum()), rel=1e-6)
    dry = GaitTrotEnv(2, device=DEVICE, seed=2, friction_range=(0.5, 1.0))
    m = dry.batch_metrics(dry.rollout(2, break_when_any_done=False))
    assert m["ice/share"] == 0 and math.isnan(m["ice/lin_vel_error"]) and math.isnan(m["ice/fall_rate"])
    assert "ice/share" not in GaitTrotEnv(2, device=DEVICE).batch_metrics(batch[:2])  # friction not randomised


def test_the_foot_slip_penalty_is_off_by_default_and_charges_planted_feet_only():
    """``foot_slip`` (not in the paper) is Σ v_slip² over the planted feet; weight 0 by default, and a
    config saved without the term runs as with weight 0."""
    saved = {k: v for k, v in DEFAULT_REWARD_WEIGHTS.items() if k != "foot_slip"}
    old = GaitTrotEnv(2, device=DEVICE, seed=3, reward_weights=saved, friction_range=(0.05, 0.05))
    slip = GaitTrotEnv(
        2, device=DEVICE, seed=3, reward_weights={**saved, "foot_slip": 5.0}, friction_range=(0.05, 0.05)
    )
    assert DEFAULT_REWARD_WEIGHTS["foot_slip"] == 0.0
    ta, tb = old.reset(), slip.reset()
    g = torch.Generator().manual_seed(2)
    charged = []
    for _ in range(30):  # on ice the planted feet slide
        action = (0.5 * torch.randn(2, 12, generator=g)).to(DEVICE)
        ta, tb = old.step(ta.set("action", action))["next"], slip.step(tb.set("action", action.clone()))["next"]
        _, aux = old.reward_terms(action)  # the state after the step, which the step's reward saw
        speed = old.world.foot_slip_speed
        assert torch.allclose(aux["foot_slip"], (speed**2).sum(-1)) and not speed[~old.world.foot_contact].any()
        # the same states (the reward does not act on the physics): the penalty scales the reward by exp(-5 Σ v²)
        assert torch.allclose(tb["reward"][:, 0], ta["reward"][:, 0] * torch.exp(-5.0 * aux["foot_slip"]), rtol=1e-5)
        charged.append(aux["foot_slip"])
    charged = torch.stack(charged)
    assert (charged > 1e-4).any() and (charged >= 0).all()
