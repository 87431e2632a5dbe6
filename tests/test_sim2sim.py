"""Sim-to-sim: the committed blind policy in native MuJoCo vs Newton, and the checks that refuse a
mismatched bundle or model (``wlocomotion.eval.sim2sim``, ``recipes/sim2sim.py``)."""

import json
import shutil
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
BLIND = ROOT / "docs" / "results" / "models" / "trot_blind_cpu"
sys.path.insert(0, str(ROOT / "recipes"))

SPEED_ERROR_TOLERANCE = 0.03
"""|native − Newton| speed error allowed at v_x = 0.5 m/s over 4 s [m/s]. Measured: 0.001 at 4 s and
10 s (both ≈ 0.08 / 0.07 m/s): the gait is a stable limit cycle and the two trajectories stay within
≈ 0.02 m/s of each other (docs/results/sim2sim.md)."""


@pytest.fixture(scope="module")
def recipe_run(tmp_path_factory):
    """One end-to-end run of the recipe (Newton, 1 env, and native MuJoCo for 4 s at 0.5 m/s)."""
    import sim2sim

    out = tmp_path_factory.mktemp("sim2sim")
    result = sim2sim.main(
        ["--deploy", str(BLIND), "--vx", "0.5", "--seconds", "4", "--num-envs", "1", "--out", str(out)]
    )
    return out, result


def test_recipe_writes_table_json_and_plot(recipe_run):
    out, result = recipe_run
    assert (out / "sim2sim.png").stat().st_size > 20_000
    saved = json.loads((out / "sim2sim.json").read_text())
    assert saved["newton"]["metrics"]["speed_error"] == pytest.approx(result["newton"]["metrics"]["speed_error"])
    assert saved["native"]["substeps"] == 2 and saved["native"]["timestep"] == pytest.approx(0.005)
    assert saved["newton"]["sim_dt"] * saved["newton"]["substeps"] == pytest.approx(0.01)
    assert "| speed error" in saved["table_markdown"] and "native MuJoCo" in saved["table_markdown"]
    assert len(saved["trace"]["native"]["forward_speed"]) == len(saved["trace"]["newton_env0"]["forward_speed"]) == 401


def test_native_mujoco_walks_like_newton(recipe_run):
    _, result = recipe_run
    native, newton = result["native"]["metrics"], result["newton"]["metrics"]
    assert native["falls"] == 0 and newton["falls"] == 0
    assert native["mean_speed"] > 0.3
    assert abs(native["speed_error"] - newton["speed_error"]) < SPEED_ERROR_TOLERANCE
    assert abs(native["roll_std_deg"] - newton["roll_std_deg"]) < 1.0
    assert abs(native["pitch_std_deg"] - newton["pitch_std_deg"]) < 1.0
    # the runtime's joint-velocity estimator (instead of the true joint velocities) still walks
    assert result["native_estimated_joint_vel"]["metrics"]["falls"] == 0
    assert result["native_estimated_joint_vel"]["metrics"]["mean_speed"] > 0.3


def test_observation_builder_matches_newton_at_reset(recipe_run):
    """The runtime's observation of the native standing state is Newton's first observation (float32)."""
    _, result = recipe_run
    assert max(result["first_observation_max_abs_diff"].values()) < 1e-5


def test_native_model_uses_newtons_solver_options(recipe_run):
    from wlocomotion.eval.sim2sim import SolverOptions, build_native_model
    from wlocomotion.robots import load_robot

    _, result = recipe_run
    read, documented = dict(result["solver_options"]), dict(SolverOptions().__dict__)
    for key in ("tolerance", "ls_tolerance"):  # float32 in MuJoCo-Warp
        assert read.pop(key) == pytest.approx(documented.pop(key))
    assert read == documented  # BatchedWorld still runs the options the native model copies
    read = SolverOptions(**result["solver_options"])
    model = build_native_model(load_robot("trot12"), friction=0.4, options=read)
    assert (model.opt.iterations, model.opt.ls_iterations, model.opt.cone, model.opt.integrator) == (10, 20, 0, 3)
    import mujoco

    foot = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "LF_foot")
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "sim2sim_floor")
    assert model.geom_friction[foot, 0] == model.geom_friction[floor, 0] == pytest.approx(0.4)


def test_fall_criterion_is_the_envs():
    from wlocomotion.envs import TrotEnvConfig
    from wlocomotion.eval.sim2sim import FALL_HEIGHT, FALL_TILT_DEG

    assert (FALL_HEIGHT, FALL_TILT_DEG) == (TrotEnvConfig.fall_height, TrotEnvConfig.fall_tilt_deg)


def _tampered(tmp_path, edit) -> Path:
    """A copy of the blind bundle with ``edit(meta)`` applied to deploy.json (policy.pt untouched)."""
    for name in ("policy.pt", "deploy.json"):
        shutil.copy(BLIND / name, tmp_path / name)
    meta = json.loads((tmp_path / "deploy.json").read_text())
    edit(meta)
    (tmp_path / "deploy.json").write_text(json.dumps(meta))
    return tmp_path


def _swap_joints(meta):
    names = meta["joint_names"]
    names[3], names[4] = names[4], names[3]


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda m: m.update(kp=25.0), "deploy.json kp=25 but the MJCF actuator LF_HAA has kp=20 (12 of 12"),
        (lambda m: m.update(kd=[0.5] * 11 + [0.8]), "deploy.json kd=0.8 but the MJCF actuator RH_KFE has kd=0.5"),
        (_swap_joints, "joint order differs at index 3: deploy.json has 'RF_HFE', the MJCF has 'RF_HAA'"),
        (lambda m: m.update(control_rate_hz=50.0), "control_rate_hz=50 but gait.update_rate_hz=100"),
        (
            lambda m: m.update(control_rate_hz=120.0),
            ("control_rate_hz=120 gives a 8.333 ms control period, not a whole number of the MJCF's 5 ms timesteps"),
        ),
        (lambda m: m["default_joint_pos"].__setitem__(7, 1.2), "default_joint_pos differs at LH_HFE: deploy.json 1.2"),
    ],
    ids=["kp", "kd", "joint_order", "rate_vs_gait_clock", "rate_vs_timestep", "default_pose"],
)
def test_tampered_deploy_json_is_refused(tmp_path, edit, message):
    from wlocomotion.eval.sim2sim import rollout_native
    from wlocomotion.export import load_deployment

    bundle = _tampered(tmp_path, edit)
    load_deployment(bundle)  # the sha256 check does not cover these fields
    with pytest.raises(ValueError) as err:
        rollout_native(bundle, vx=0.5, seconds=2.0)
    assert message in str(err.value)


LEGS_SWAPPED = (3, 4, 5, 0, 1, 2, 6, 7, 8, 9, 10, 11)


@pytest.mark.parametrize(
    "perturbation, message",
    [
        (dict(kp_scale=1.5), "deploy.json says kp=20 but the native model's actuator LF_HAA has kp=30"),
        (dict(kd_scale=2.0), "deploy.json says kd=0.5 but the native model's actuator LF_HAA has kd=1"),
        (dict(timestep=0.0025), "the native model's timestep 0.0025 s differs from the MJCF's 0.005 s"),
        (
            dict(joint_permutation=LEGS_SWAPPED),
            (
                "joint wiring differs at channel 0: deploy.json has 'LF_HAA', "
                "the native model's channel 0 drives 'RF_HAA'"
            ),
        ),
    ],
    ids=["kp", "kd", "timestep", "wiring"],
)
def test_perturbed_model_is_refused(perturbation, message):
    from wlocomotion.eval.sim2sim import Perturbation, rollout_native

    with pytest.raises(ValueError) as err:
        rollout_native(BLIND, vx=0.5, seconds=2.0, perturbation=Perturbation(**perturbation))
    assert message in str(err.value)


def test_unchecked_faults_degrade_the_metrics(recipe_run):
    """With the checks off, wrong gains or wiring show up in the metrics (the timestep does not:
    2.5 ms tracks like 5 ms, which is why the check, not the metric, must catch it)."""
    from wlocomotion.eval.sim2sim import Perturbation, rollout_native

    _, result = recipe_run
    base = result["native"]["metrics"]
    stiff = rollout_native(BLIND, vx=0.5, seconds=4.0, perturbation=Perturbation(kp_scale=1.5), check=False).metrics
    assert stiff["speed_error"] > base["speed_error"] + 0.05
    swapped = rollout_native(
        BLIND, vx=0.5, seconds=4.0, check=False, perturbation=Perturbation(joint_permutation=LEGS_SWAPPED)
    ).metrics
    assert swapped["falls"] >= 1 or swapped["speed_error"] > base["speed_error"] + 0.1


def test_bad_arguments_are_named():
    from wlocomotion.eval.sim2sim import Perturbation, rollout_native

    with pytest.raises(ValueError, match="kp_scale=0"):
        Perturbation(kp_scale=0)
    with pytest.raises(ValueError, match="joint_permutation"):
        Perturbation(joint_permutation=(0, 0, 1))
    with pytest.raises(ValueError, match="joint_permutation has 3 entries"):
        rollout_native(BLIND, vx=0.5, seconds=2.0, perturbation=Perturbation(joint_permutation=(2, 1, 0)))
    with pytest.raises(ValueError, match="seconds=1.0 must exceed settle_s=1.0"):
        rollout_native(BLIND, vx=0.5, seconds=1.0)
