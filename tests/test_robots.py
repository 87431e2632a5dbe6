import numpy as np
import pytest

from wlocomotion.robots import available_robots, load_robot, standing_equilibrium


def test_unknown_robot_lists_available():
    with pytest.raises(ValueError) as err:
        load_robot("robodog9000")
    assert "robodog9000" in str(err.value) and "trot12" in str(err.value)
    assert "trot12" in available_robots()


def test_trot12_constants(trot12):
    assert trot12.num_joints == 12 and trot12.num_feet == 4
    assert trot12.joint_names[:3] == ("LF_HAA", "LF_HFE", "LF_KFE")
    assert trot12.joint_names[-3:] == ("RH_HAA", "RH_HFE", "RH_KFE")
    assert trot12.kp == 20.0 and trot12.kd == 0.5  # the paper's PD gains
    assert 11.0 < trot12.total_mass < 13.5  # Go1-class


def test_compiled_newton_model_has_the_gains(trot12):
    """The Newton model built from robot.xml carries Kp/Kd and the effort limits of the constants."""
    import newton

    b = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(b)
    b.add_mjcf(str(trot12.mjcf_path), floating=True)
    ke = np.array(b.joint_target_ke[6:])
    kd = np.array(b.joint_target_kd[6:])
    effort = np.array(b.joint_effort_limit[6:])
    np.testing.assert_allclose(ke, 20.0)
    np.testing.assert_allclose(kd, 0.5)
    np.testing.assert_allclose(effort, trot12.effort_limit)
    labels = [lbl.split("/")[-1] for lbl in b.joint_label[1:]]
    assert tuple(labels) == trot12.joint_names


def test_standing_constants_are_the_equilibrium(trot12):
    """STANDING_* constants equal a fresh native-MuJoCo settle of robot.xml under zero action."""
    eq = standing_equilibrium(trot12, seconds=15.0)
    np.testing.assert_allclose(eq["joint_pos"], trot12.standing_joint_pos, atol=0.01)
    assert abs(eq["base_height"] - trot12.nominal_base_height) < 0.003
    assert eq["max_speed"] < 0.01
    # kinematic sanity: thigh and calf are 0.213 m, so a straight leg would stand ~0.45 m tall
    assert 0.2 < trot12.nominal_base_height < 0.35


def test_mismatched_constants_are_refused(trot12, tmp_path, monkeypatch):
    import shutil

    import wlocomotion.robots as robots

    bad = tmp_path / "trot12"
    shutil.copytree(trot12.mjcf_path.parent, bad)
    text = (bad / "constants.py").read_text().replace("KP = 20.0", "KP = 25.0")
    (bad / "constants.py").write_text(text)
    monkeypatch.setattr(robots, "ROBOTS_DIR", tmp_path)
    with pytest.raises(ValueError, match="kp"):
        robots.load_robot("trot12")
