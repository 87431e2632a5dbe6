"""Evaluation metrics: contact-point slip, Table 4's per-stance sliding, gait similarity (with the committed teacher)."""

from pathlib import Path

import pytest
import torch
from conftest import DEVICE

from wlocomotion.eval.evaluate import evaluate_friction, gait_similarity, make_tracking_env
from wlocomotion.export import load_deployment

TEACHER = Path(__file__).resolve().parent.parent / "docs" / "results" / "models" / "trot_teacher"


@pytest.fixture(scope="module")
def teacher():
    policy, meta = load_deployment(TEACHER)
    keys = [o["key"] for o in meta["observation"]]
    policy = policy.to(DEVICE)
    return (lambda td: (policy(torch.cat([td[k] for k in keys], dim=-1)), None)), policy, keys


def test_slip_speed_is_zero_standing_and_the_sliding_speed_on_ice():
    from wlocomotion.robots import load_robot
    from wlocomotion.sim import BatchedWorld, Terrain

    robot = load_robot("trot12")
    w = BatchedWorld(robot, 2, device=DEVICE, terrain=Terrain.slope((0.0, 9.0)))  # world 0 flat, world 1 a 9° slope
    w.set_friction(torch.tensor([1.0, 0.05], device=DEVICE))
    w.reset()
    hold = w.default_joint_pos.expand(2, -1)
    for _ in range(60):
        w.step(hold)
    slip = w.foot_slip_speed
    base_speed = torch.linalg.vector_norm(w.base_lin_vel, dim=-1)
    assert float(slip[0].max()) < 0.005  # standing on flat ground, mu = 1: no slip
    assert float(slip[1].mean()) == pytest.approx(float(base_speed[1]), rel=0.2)  # sliding down on ice
    assert float(slip[1].mean()) > 0.2


def test_low_friction_slides_more_per_stance(teacher):
    controller, _, _ = teacher
    out = {}
    for mu in (1.0, 0.05):
        env = make_tracking_env(4, 1.0, device=DEVICE, friction=mu)
        out[mu] = evaluate_friction(env, controller, vx=1.0, seconds=3.0, settle_s=1.0)
    assert out[1.0]["stances"] > 20 and out[0.05]["stances"] > 20
    assert out[0.05]["slide_mean_cm"] > 2 * out[1.0]["slide_mean_cm"]
    assert out[0.05]["friction_use_p95"] <= 0.05  # a foot never uses more than μ (rounded down to 0.005)
    assert out[0.05]["friction_use_p50"] < out[1.0]["friction_use_p50"] < out[1.0]["friction_use_p95"] < 1.0
    assert out[1.0]["falls"] == 0 and abs(out[1.0]["mean_speed"] - 1.0) < 0.15
    # on ice the feet slide where the gait asks for all the friction there is (measured 97 % of the slip path at
    # the cone), on mu = 1 mostly inside the cone (16 %: touchdown, lift-off and the soft contact's creep)
    assert out[0.05]["slip_at_cone"] > 0.8 and out[1.0]["slip_at_cone"] < 0.4, out


def test_gait_similarity_of_the_trotting_teacher(teacher):
    _, policy, keys = teacher
    env = make_tracking_env(4, 1.5, device=DEVICE)
    sim = gait_similarity(env, policy, keys, seconds=2.0)
    assert 0.85 < sim <= 1.0


def test_a_stateful_controller_restarts_the_robots_the_env_resets():
    """The student's history, estimate and adapter restart with every episode the env starts mid-rollout, as in
    training; without the hook the new episode's first decisions would read the end of the old one."""
    from wlocomotion.modules.student import load_student

    student = load_student(TEACHER.parent / "trot_student", 2, DEVICE)
    env = make_tracking_env(2, 1.5, device=DEVICE, episode_length_s=0.5)  # time-outs at 50 and 100 steps
    student.reset(torch.ones(2, dtype=torch.bool, device=DEVICE))
    resets, counts = [], []

    def reset(mask):
        student.reset(mask)
        if bool(mask.any()):
            resets.append(mask.clone())
            counts.append(student.count.clone())

    with torch.no_grad():
        evaluate_friction(
            env,
            lambda td: (student(td["policy"]), student.height_command()),
            vx=1.5,
            seconds=1.2,
            settle_s=0.2,
            reset=reset,
        )
    assert len(resets) == 2 and all(bool(m.all()) for m in resets), resets
    assert all(int(c.max()) == 0 for c in counts)  # the history starts empty in the new episode
    assert int(student.count.max()) == 20  # and fills again: 120 steps, the last reset after step 100
