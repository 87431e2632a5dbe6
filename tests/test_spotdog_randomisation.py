"""SpotDog's domain randomisation (friction, base mass, motor strength), observation noise and slope mixture."""

import math

import pytest
import torch
from conftest import DEVICE
from tensordict import TensorDict

from wlocomotion.envs import SpotDogSlopeEnv, SpotDogSlopeEnvConfig
from wlocomotion.tasks import task_config

GPU = task_config("SpotDog-Slopes-0-5-9", preset="cuda")  # the TD3 recipe's default on a GPU
RANGES = {k: getattr(GPU.env, k) for k in ("friction_range", "added_mass_range", "motor_strength_range")}


def test_world_mass_and_motor_strength_change_the_physics():
    from wlocomotion.robots import load_robot
    from wlocomotion.sim import BatchedWorld

    world = BatchedWorld(load_robot("spotdog"), 3, device=DEVICE, sim_dt=0.002, substeps=10)
    world.set_motor_strength(torch.tensor([1.0, 0.5, 1.0], device=DEVICE))
    world.set_added_base_mass(torch.tensor([0.0, 0.0, 2.0], device=DEVICE))
    mj = world.solver.mjw_model
    assert mj.actuator_gainprm.numpy()[:, :, 0].tolist() == [[30.0] * 8, [15.0] * 8, [30.0] * 8]
    assert mj.actuator_forcerange.numpy()[:, 0, 1].tolist() == [8.0, 4.0, 8.0]
    assert mj.body_mass.numpy()[:, 1].tolist() == pytest.approx([7.0, 7.0, 9.0])
    world.reset()
    for _ in range(100):  # 2 s holding the zero pose
        world.step(torch.zeros(3, 8, device=DEVICE))
    h = world.base_pos[:, 2].tolist()
    # measured 0.2685, 0.2637 (half the servo gains), 0.2667 (+2 kg)
    assert h[1] < h[0] - 0.003 and h[2] < h[0] - 0.001
    with pytest.raises(ValueError, match="above -7.0 kg"):
        world.set_added_base_mass(torch.tensor([0.0, -7.5, 0.0], device=DEVICE))
    with pytest.raises(ValueError, match="scale must be > 0"):
        world.set_motor_strength(torch.tensor([1.0, 0.0, 1.0], device=DEVICE))


def test_gpu_preset_ranges_mixture_and_update_rate_and_the_thesis_preset():
    assert RANGES == {
        "friction_range": (0.5, 1.25),
        "added_mass_range": (-1.0, 1.0),
        "motor_strength_range": (0.9, 1.1),
    }
    assert GPU.env.obs_noise_deg == 1.0 and GPU.env.slope_deg == (0.0, 5.0, 9.0)
    cfg = GPU.algo
    per_batch = GPU.run.num_envs * cfg.steps_per_env * cfg.updates_per_step  # updates after each collected batch
    assert per_batch == 1024 and per_batch % cfg.updates_per_graph == 0 and cfg.fast_update
    assert cfg.total_steps * cfg.updates_per_step == 625_000
    table2_task = task_config("SpotDog-Slope-9-Table2")
    thesis = table2_task.algo  # Table 2, one update per transition
    table2 = (256, 0.9995, 0.005, 0.2, 0.1, 2, (600, 400), (600, 400), 1e-4, 1_000_000, 1.0)
    names = "batch_size gamma tau policy_noise noise_clip policy_delay actor_hidden critic_hidden learning_rate"
    names += " buffer_size updates_per_step"
    assert tuple(getattr(thesis, k) for k in names.split()) == table2
    for tree in (table2_task, task_config("SpotDog-Slope-9", preset="cpu")):  # no randomisation, no noise
        assert tree.env.obs_noise_deg == 0.0 and all(getattr(tree.env, k) is None for k in RANGES)


def test_randomised_parameters_lie_in_their_ranges_and_friction_is_redrawn_per_reset():
    slopes = GPU.env.slope_deg * 4  # the GPU preset's mixture: world i on slope i mod 3
    env = SpotDogSlopeEnv(12, device=DEVICE, seed=1, terrain="slope", slope_deg=slopes, **RANGES)
    w = env.world
    mass, strength = w.added_base_mass, w.motor_strength
    for values, (lo, hi) in ((mass, RANGES["added_mass_range"]), (strength, RANGES["motor_strength_range"])):
        assert bool(((values >= lo) & (values <= hi)).all())
        assert float(values.std()) > 0.2 * (hi - lo)  # drawn per world (uniform: std 0.29 of the width)
    mj = w.solver.mjw_model
    assert torch.allclose(torch.as_tensor(mj.body_mass.numpy()[:, 1]), 7.0 + mass.cpu())
    assert torch.allclose(torch.as_tensor(mj.actuator_gainprm.numpy()[:, 0, 0]), 30.0 * strength.cpu())
    # friction: the configured 1.0 until the first reset, then one draw per world and reset
    assert w.friction.tolist() == [1.0] * 12
    env.reset()
    first = w.friction.clone()
    assert bool(((first >= 0.5) & (first <= 1.25)).all()) and float(first.std()) > 0.1
    mask = torch.zeros(12, 1, dtype=torch.bool, device=DEVICE)
    mask[:4] = True
    env.reset(TensorDict({"_reset": mask}, batch_size=[12], device=DEVICE))  # a partial reset of worlds 0-3
    assert not torch.equal(w.friction[:4], first[:4]) and torch.equal(w.friction[4:], first[4:])
    # the 0/5/9° mixture: four worlds each, every one standing flush on its own slope
    assert torch.rad2deg(w.slope_angle).round().tolist() == list(slopes)
    _, sigma, _ = env.terrain_attitude()
    assert torch.allclose(-sigma, torch.deg2rad(torch.tensor(slopes, device=DEVICE)), atol=1e-4)


def test_observation_noise_is_bounded_kept_in_the_history_and_leaves_the_reward_alone():
    action = torch.zeros(2, 12, device=DEVICE)
    action[:, :4] = 1.0
    runs = {}
    for noise in (0.0, 1.0):
        env = SpotDogSlopeEnv(2, device=DEVICE, seed=3, slope_deg=9.0, obs_noise_deg=noise)
        td = env.reset()
        obs, rewards = [td["observation"]], []
        for _ in range(3):
            stepped, td = env.step_and_maybe_reset(td.set("action", action))
            obs.append(stepped["next", "observation"])
            rewards.append(stepped["next", "reward"])
        gamma, sigma, _ = env.terrain_attitude()
        true = torch.cat([env.attitude.reshape(2, 9), gamma[:, None], sigma[:, None]], dim=-1)
        runs[noise] = (obs, torch.cat(rewards), obs[-1] - true)
    (_, r0, err0), (noisy, r1, err1) = runs[0.0], runs[1.0]
    assert float(err0.abs().max()) == 0.0
    half = math.radians(1.0)
    assert float(err1.abs().max()) <= half + 1e-6 and float(err1.abs().mean()) > 0.25 * half  # uniform: 0.5
    for t in range(1, 4):  # an attitude is measured once: step t's "t-1" frame is step t-1's "t" frame
        assert torch.equal(noisy[t][:, 3:6], noisy[t - 1][:, 6:9])
    assert torch.equal(r0, r1)  # the reward reads the true state


def test_config_refuses_bad_ranges():
    with pytest.raises(ValueError, match=r"friction_range = \(1.0, 0.5\)"):
        SpotDogSlopeEnvConfig(friction_range=(1.0, 0.5))
    with pytest.raises(
        ValueError, match="motor_strength_range = \\(0.0, 1.0\\): must be \\(low, high\\), finite, 0 < low"
    ):
        SpotDogSlopeEnvConfig(motor_strength_range=(0.0, 1.0))
    with pytest.raises(ValueError, match="added_mass_range"):
        SpotDogSlopeEnvConfig(added_mass_range=(float("nan"), 1.0))
    with pytest.raises(ValueError, match="obs_noise_deg"):
        SpotDogSlopeEnvConfig(obs_noise_deg=-1.0)
