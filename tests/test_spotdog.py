"""SpotDog robot model: generated MJCF, standing equilibrium, and the five-bar loop staying closed."""

import sys

import numpy as np
import pytest
import torch
from conftest import DEVICE

from wlocomotion.gait.fivebar import forward_kinematics
from wlocomotion.robots import ROBOTS_DIR, load_robot, standing_equilibrium
from wlocomotion.sim import BatchedWorld
from wlocomotion.sim.kinematics import quat_rotate


@pytest.fixture(scope="module")
def spotdog():
    return load_robot("spotdog")


def test_committed_mjcf_is_what_the_generator_writes(spotdog):
    sys.path.insert(0, str(ROBOTS_DIR / "spotdog"))
    import make_mjcf

    assert spotdog.mjcf_path.read_text() == make_mjcf.make_xml()
    assert spotdog.num_joints == 8 and len(spotdog.passive_joint_names) == 8
    assert 8.0 < spotdog.total_mass < 8.5  # 7 kg body + Table 3 links


def test_nominal_pose_is_the_kinematic_foot_position(spotdog):
    """At q = 0 the simulated foot sits where the five-bar FK of the constants puts it."""
    import mujoco

    sys.path.insert(0, str(ROBOTS_DIR / "spotdog"))
    import make_mjcf

    c = make_mjcf._constants()
    q1, q2, _, _ = make_mjcf.nominal_angles(c)
    x, y = forward_kinematics(
        torch.tensor([q1], dtype=torch.float64), torch.tensor([q2], dtype=torch.float64), c.L1, c.L2, c.L3, c.L4, c.L5
    )
    m = mujoco.MjModel.from_xml_path(str(spotdog.mjcf_path))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    base = d.xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "base")]
    foot = d.geom_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "LF_foot")]
    rear_motor_x = c.HIP_X - c.L5 / 2
    assert foot[0] - base[0] - rear_motor_x == pytest.approx(float(x), abs=1e-5)
    assert foot[2] - base[2] == pytest.approx(float(y), abs=1e-5)


def test_standing_constants_are_the_equilibrium(spotdog):
    eq = standing_equilibrium(spotdog, seconds=5.0)
    np.testing.assert_allclose(eq["joint_pos"], spotdog.standing_joint_pos, atol=2e-3)
    np.testing.assert_allclose(eq["passive_pos"], spotdog.standing_passive_pos, atol=2e-3)
    assert abs(eq["base_height"] - spotdog.nominal_base_height) < 0.002


def test_loop_stays_closed_while_stepping(spotdog):
    w = BatchedWorld(spotdog, 2, device=DEVICE, sim_dt=0.002, substeps=5)
    labels = [lbl.split("/")[-1] for lbl in w.model.body_label[: w._bodies]]
    front = torch.tensor([labels.index(f"{leg}_lower_front") for leg in ("LF", "RF", "LH", "RH")], device=DEVICE)
    tip = torch.tensor([0.250, 0.0, 0.0], device=DEVICE)

    def loop_error():
        bq = w._body_q[:, front]
        end = bq[..., 0:3] + quat_rotate(bq[..., 3:7], tip.expand_as(bq[..., 0:3]))
        return (end - w.foot_pos).norm(dim=-1).max()

    assert loop_error() < 1e-3
    hold = w.default_joint_pos.expand(2, -1)
    heights = []
    for _ in range(50):  # 0.5 s standing
        w.step(hold)
        heights.append(w.base_pos[:, 2].clone())
    assert (torch.stack(heights) - spotdog.nominal_base_height).abs().max() < 0.01
    worst = 0.0
    pattern = torch.tensor([1.0, -1.0] * 4, device=DEVICE)
    for i in range(100):  # 1 s of vigorous crank motion (+-0.3 rad at 3 Hz)
        w.step(hold + 0.3 * float(np.sin(i * 0.2)) * pattern)
        worst = max(worst, float(loop_error()))
    assert worst < 1e-3, f"loop opened by {worst * 1000:.2f} mm"
