"""Semi-elliptical foot trajectory (eq 16) and the generator's IK against the simulated SpotDog leg."""

import math

import numpy as np
import pytest
import torch

from wlocomotion.gait.fivebar import FiveBarGeometry, forward_kinematics, passive_angles
from wlocomotion.gait.trajectory import TrajectoryConfig, TrajectoryGenerator, foot_path
from wlocomotion.robots import load_robot


@pytest.fixture(scope="module")
def spotdog():
    return load_robot("spotdog")


@pytest.fixture(scope="module")
def generator(spotdog):
    q1, q2 = (torch.tensor([v], dtype=torch.float64) for v in spotdog.crank_angles_at_zero)
    x0, y0 = forward_kinematics(q1, q2, *spotdog.fivebar_lengths)
    return TrajectoryGenerator(
        FiveBarGeometry.from_robot(spotdog), spotdog.crank_angles_at_zero, (float(x0), float(y0))
    )


def test_path_is_flat_stance_and_elliptical_swing():
    phase = torch.linspace(0, 0.999, 1000, dtype=torch.float64)
    length, xc, yc, h = 0.08, 0.03, -0.26, 0.04
    x, y = foot_path(
        phase, torch.full_like(phase, length), torch.full_like(phase, xc), torch.full_like(phase, yc), 0.5, h
    )
    stance = phase < 0.5
    assert torch.all(y[stance] == yc)  # flat stance line
    assert torch.all(torch.diff(x[stance]) < 0)  # the foot moves backwards under the body
    assert torch.all(y[~stance] >= yc) and float(y[~stance].max()) == pytest.approx(yc + h, abs=1e-5)
    # swing points lie on the ellipse ((x - xc)/(l/2))^2 + ((y - yc)/h)^2 = 1
    e = ((x[~stance] - xc) / (length / 2)) ** 2 + ((y[~stance] - yc) / h) ** 2
    assert torch.allclose(e, torch.ones_like(e), atol=1e-9)
    # closed, continuous path: no jump anywhere, including across phase 1 -> 0
    step = torch.hypot(torch.diff(torch.cat([x, x[:1]])), torch.diff(torch.cat([y, y[:1]])))
    assert float(step.max()) < 1e-3


def test_trot_duty_factor_and_diagonal_pairs(generator):
    t = torch.linspace(0, 0.999, 1000)
    stance = generator.leg_phases(t) < 0.5  # (T, 4) LF RF LH RH
    assert torch.allclose(stance.float().mean(0), torch.full((4,), 0.5), atol=2e-3)
    assert torch.equal(stance[:, 0], stance[:, 3]) and torch.equal(stance[:, 1], stance[:, 2])
    assert not torch.any(stance[:, 0] & stance[:, 1])  # the two diagonal pairs alternate


def test_action_sets_step_length_and_shifts(generator):
    t = torch.zeros(1)
    a = torch.zeros(1, 12)
    a[0, 0:4] = 1.0  # longest step
    x, y = generator.foot_targets(a, t)
    # LF is at phase 0 (start of stance: x_C + l/2), RF at 0.5 (start of swing: x_C - l/2)
    cfg = TrajectoryConfig()
    length = cfg.step_length_center + cfg.step_length_half_range
    assert float(x[0, 0] - x[0, 1]) == pytest.approx(length, abs=1e-6)
    b = torch.zeros(1, 12)
    b[0, 4:8], b[0, 8:12] = 1.0, -1.0
    xb, yb = generator.foot_targets(b, t)
    x0, y0 = generator.foot_targets(torch.zeros(1, 12), t)
    assert torch.allclose(xb - x0, torch.full_like(xb, cfg.x_shift_max), atol=1e-6)
    assert torch.allclose(yb - y0, torch.full_like(yb, -cfg.z_shift_max), atol=1e-6)


def test_generator_is_torchscript_and_never_nan(generator):
    scripted = torch.jit.script(generator)
    a = torch.rand(256, 12) * 6 - 3  # beyond [-1, 1]: clipped
    t = torch.rand(256)
    j1, c1 = generator(a, t)
    j2, c2 = scripted(a, t)
    assert torch.equal(j1, j2) and torch.equal(c1, c2)
    assert torch.isfinite(j1).all() and not c1.any()  # the action box stays inside the workspace


def test_ik_puts_the_simulated_foot_on_target(spotdog, generator):
    """IK angles set on the MJCF's joints (passive knees from eqs 12-13) put the foot geom and the end
    of the front chain within 2 mm of the target, over random actions and phases."""
    import mujoco

    m = mujoco.MjModel.from_xml_path(str(spotdog.mjcf_path))
    d = mujoco.MjData(m)
    jid = {
        n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in spotdog.joint_names + spotdog.passive_joint_names
    }
    l1, l2, l3, l4, l5 = spotdog.fivebar_lengths
    q1z, q2z = spotdog.crank_angles_at_zero
    q3z, q4z = (
        float(v)
        for v in passive_angles(
            torch.tensor(q1z, dtype=torch.float64), torch.tensor(q2z, dtype=torch.float64), l1, l2, l3, l4, l5
        )
    )
    base = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "base")
    g = torch.Generator().manual_seed(0)
    a, t = torch.rand(20, 12, generator=g) * 2 - 1, torch.rand(20, generator=g)
    joints, _ = generator(a, t)
    xt, yt = generator.foot_targets(a, t)
    worst = 0.0
    for k in range(20):
        d.qpos[:] = m.qpos0
        for leg_i, leg in enumerate(("LF", "RF", "LH", "RH")):
            jr, jf = float(joints[k, 2 * leg_i]), float(joints[k, 2 * leg_i + 1])
            q1, q2 = torch.tensor(jr + q1z, dtype=torch.float64), torch.tensor(jf + q2z, dtype=torch.float64)
            q3, q4 = passive_angles(q1, q2, l1, l2, l3, l4, l5)
            d.qpos[m.jnt_qposadr[jid[f"{leg}_crank_rear"]]] = jr
            d.qpos[m.jnt_qposadr[jid[f"{leg}_crank_front"]]] = jf
            d.qpos[m.jnt_qposadr[jid[f"{leg}_knee_rear"]]] = float(q3 - q1) - (q3z - q1z)
            d.qpos[m.jnt_qposadr[jid[f"{leg}_knee_front"]]] = float(q4 - q2) - (q4z - q2z)
        mujoco.mj_forward(m, d)
        for leg_i, leg in enumerate(("LF", "RF", "LH", "RH")):
            foot = d.geom_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{leg}_foot")] - d.xpos[base]
            front = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{leg}_lower_front")
            tip = d.xpos[front] + d.xmat[front].reshape(3, 3) @ np.array([l4, 0.0, 0.0]) - d.xpos[base]
            target = np.array([spotdog_motor_x(leg) + float(xt[k, leg_i]), float(yt[k, leg_i])])
            worst = max(worst, float(np.abs(foot[[0, 2]] - target).max()), float(np.abs(tip[[0, 2]] - target).max()))
    assert worst < 2e-3, worst


def spotdog_motor_x(leg: str) -> float:
    import importlib.util

    from wlocomotion.robots import ROBOTS_DIR

    spec = importlib.util.spec_from_file_location("spotdog_constants", ROBOTS_DIR / "spotdog" / "constants.py")
    c = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(c)
    return c.MOTOR_X[("LF", "RF", "LH", "RH").index(leg)]


def test_crank_angles_at_zero_are_the_nominal_ik(spotdog):
    import sys

    from wlocomotion.robots import ROBOTS_DIR

    sys.path.insert(0, str(ROBOTS_DIR / "spotdog"))
    import make_mjcf

    q1, q2, _, _ = make_mjcf.nominal_angles(make_mjcf._constants())
    assert spotdog.crank_angles_at_zero == pytest.approx((q1, q2), abs=1e-6)
    assert math.isclose(sum(spotdog.fivebar_lengths), 0.110 + 0.110 + 0.200 + 0.250 + 0.060)
