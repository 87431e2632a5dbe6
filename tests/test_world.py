"""Physics and plumbing of BatchedWorld, asserted with numbers (CPU backend, a few worlds)."""

import pytest
import torch
from conftest import DEVICE

from wlocomotion.sim import BatchedWorld, Terrain

G = 9.81


@pytest.fixture(scope="module")
def flat(trot12):
    return BatchedWorld(trot12, 4, device=DEVICE, seed=3)


@pytest.fixture(scope="module")
def slope9(trot12):
    return BatchedWorld(trot12, 2, device=DEVICE, terrain=Terrain.slope(9.0))


def hold(world):
    return world.default_joint_pos.expand(world.num_worlds, -1).clone()


def test_free_fall_accelerates_at_g(flat):
    """A robot released 5 m up (joints held at their pose) falls with dv/dt = -9.81 m/s² within 1%."""
    n = flat.num_worlds
    pos = flat.init_base_pos.clone()
    pos[:, 2] = 5.0
    flat.reset(base_pos=pos)
    targets = flat.init_joint_pos.clone()
    flat.step(targets)
    v0 = flat.base_lin_vel[:, 2].clone()
    steps = 30
    for _ in range(steps):
        flat.step(targets)
    accel = (flat.base_lin_vel[:, 2] - v0) / (steps * flat.control_dt)
    assert torch.allclose(accel, torch.full((n,), -G, device=DEVICE), rtol=0.01), accel
    assert not flat.foot_contact.any()
    assert torch.all(flat.foot_contact_force == 0)
    flat.reset()


def test_standing_holds_nominal_height_and_weight(flat, trot12):
    flat.reset()
    h = []
    for _ in range(int(2.0 / flat.control_dt)):
        flat.step(hold(flat))
        h.append(flat.base_pos[:, 2].clone())
    h = torch.stack(h)
    assert (h - trot12.nominal_base_height).abs().max() < 0.02
    assert torch.allclose(flat.joint_pos, flat.init_joint_pos, atol=0.05)
    assert flat.foot_contact.all()
    # ground reaction balances the weight
    fz = flat.foot_contact_force[..., 2].sum(-1)
    assert torch.allclose(fz, torch.full_like(fz, trot12.total_mass * G), rtol=0.03), fz
    assert flat.foot_vel.abs().max() < 0.02
    assert torch.allclose(flat.projected_gravity[:, 2], torch.full((4,), -1.0, device=DEVICE), atol=0.01)


def test_low_friction_slides_down_the_slope(slope9):
    """Default pose on a 9 degree slope: mu=0.05 slides >= 10x further than mu=1.0 in the same batch."""
    slope9.set_friction(torch.tensor([0.05, 1.0], device=DEVICE))
    slope9.reset()
    for _ in range(30):  # let the stance settle onto the incline
        slope9.step(hold(slope9))
    p0 = slope9.base_pos.clone()
    for _ in range(100):
        slope9.step(hold(slope9))
    d = torch.linalg.vector_norm(slope9.base_pos - p0, dim=-1)
    assert d[0] > 10 * d[1], d
    assert d[0] > 0.3  # 1 s of sliding: tens of centimetres at least
    assert (slope9.base_pos - p0)[0, 0] < 0  # downhill is -x for heading 0
    # the robot stays on its plane: height above ground near nominal
    hgt = slope9.base_pos[:, 2] - slope9.terrain_height(slope9.base_pos[:, :2])
    assert (hgt > 0.2).all()


def test_a_friction_change_mid_run_reaches_the_solver_each_time(slope9):
    """``set_friction`` replays a captured graph of the solver's shape-property refresh: each new value
    reaches MuJoCo's geoms, and a change after the robots have stood (contacts cached) changes the sliding."""
    shapes = slope9.solver.mjc_geom_to_newton_shape.numpy()
    feet_and_ground = set(slope9._foot_shapes.flatten().tolist()) | set(slope9._ground_shapes.tolist())
    for mu in ((0.7, 0.2), (1.0, 1.0)):
        slope9.set_friction(torch.tensor(mu, device=DEVICE))
        friction = slope9.solver.mjw_model.geom_friction.numpy()
        for world in range(2):
            got = [float(friction[world, g, 0]) for g, s in enumerate(shapes[world]) if int(s) in feet_and_ground]
            assert got and got == pytest.approx([mu[world]] * len(got)), (mu, world, got)
    slope9.reset()
    for _ in range(30):  # stand on the incline at mu = 1: the contacts are made
        slope9.step(hold(slope9))
    slope9.set_friction(torch.tensor([0.05, 1.0], device=DEVICE))
    p0 = slope9.base_pos.clone()
    for _ in range(100):
        slope9.step(hold(slope9))
    d = torch.linalg.vector_norm(slope9.base_pos - p0, dim=-1)
    assert d[0] > 10 * d[1] and d[0] > 0.3, d


def test_friction_is_per_world_and_validated(slope9):
    with pytest.raises(ValueError, match="shape"):
        slope9.set_friction(torch.ones(3, device=DEVICE))
    with pytest.raises(ValueError, match="-1.0"):
        slope9.set_friction(torch.tensor([-1.0, 1.0], device=DEVICE))


def test_reset_names_an_unknown_state_before_it_draws(flat):
    before = flat._generator.get_state()
    with pytest.raises(TypeError, match="base_pose"):
        flat.reset(base_pose=flat.base_pos.clone(), joint_pos_noise=0.1)
    assert torch.equal(flat._generator.get_state(), before)  # nothing drawn, nothing written


def test_masked_reset_touches_only_masked_rows(flat):
    g = torch.Generator().manual_seed(0)
    flat.reset()
    for _ in range(20):
        flat.step(hold(flat) + 0.3 * torch.randn(4, 12, generator=g).to(DEVICE))
    before = {
        k: getattr(flat, k).clone()
        for k in ("joint_pos", "joint_vel", "base_pos", "base_quat", "base_lin_vel", "foot_pos")
    }
    mask = torch.tensor([True, False, True, False], device=DEVICE)
    flat.reset(mask)
    for k, v in before.items():
        now = getattr(flat, k)
        assert torch.equal(now[~mask], v[~mask]), k  # bit-identical
        assert not torch.equal(now[mask], v[mask]), k
    assert torch.equal(flat.joint_pos[mask], flat.init_joint_pos[mask])
    assert torch.allclose(flat.base_pos[mask], flat.init_base_pos[mask])
    assert torch.all(flat.joint_vel[mask] == 0)


def test_seeded_runs_repeat_exactly(trot12):
    runs = []
    for _ in range(2):
        w = BatchedWorld(trot12, 2, device=DEVICE, seed=7)
        w.reset(joint_pos_noise=0.1, yaw_range=1.0)
        for _ in range(10):
            w.step(hold(w) + 0.1)
        runs.append((w.joint_pos.clone(), w.base_pos.clone()))
    if DEVICE == "cpu":
        assert torch.equal(runs[0][0], runs[1][0]) and torch.equal(runs[0][1], runs[1][1])
    else:  # CUDA contact accumulation uses atomics: equal to rounding only
        assert torch.allclose(runs[0][0], runs[1][0], atol=1e-4) and torch.allclose(runs[0][1], runs[1][1], atol=1e-4)


def test_nan_target_is_contained(flat):
    flat.reset()
    ref = hold(flat)
    bad = ref.clone()
    bad[1, 4] = float("nan")
    flat.step(bad)
    assert flat.nonfinite.tolist() == [False, True, False, False]
    for k in (
        "joint_pos",
        "joint_vel",
        "base_pos",
        "base_lin_vel",
        "foot_pos",
        "foot_contact_force",
        "foot_friction_use",
    ):
        assert torch.isfinite(getattr(flat, k)).all(), k
    flat.step(ref)
    assert not flat.nonfinite.any()


def test_diverged_state_is_reset_and_flagged(flat):
    """A world whose solver state turns non-finite is flagged and reset inside the captured step."""
    flat.reset()
    flat.step(hold(flat))
    flat._joint_qd[2, 8] = float("inf")  # simulate a blow-up in world 2
    flat.step(hold(flat))
    assert flat.nonfinite.tolist() == [False, False, True, False]
    assert torch.isfinite(flat.joint_vel).all() and torch.isfinite(flat.base_pos).all()
    assert torch.allclose(flat.base_pos[2], flat.init_base_pos[2], atol=1e-6)


def test_bad_arguments_name_the_value(trot12, flat):
    with pytest.raises(ValueError, match="num_worlds"):
        BatchedWorld(trot12, 0)
    with pytest.raises(ValueError, match="tpu"):
        BatchedWorld(trot12, 1, device="tpu")
    with pytest.raises(ValueError, match="terrain"):
        BatchedWorld(trot12, 1, terrain="lava")
    with pytest.raises(ValueError, match=r"\(4, 12\)"):
        flat.step(torch.zeros(4, 11, device=DEVICE))
    with pytest.raises(ValueError, match="degrees"):
        Terrain.slope(75.0)


def test_rough_terrain_heightfield(trot12):
    terrain = Terrain.rough(size=4.0, resolution=0.1, amplitude=0.06, seed=1)
    w = BatchedWorld(trot12, 2, device=DEVICE, terrain=terrain)
    for _ in range(100):
        w.step(hold(w))
    assert w.foot_contact.all()  # standing on the flat pad at the origin
    # walking the robot across the bumps: put it 1 m out and drop it, it lands on the heightfield
    pos = w.init_base_pos.clone()
    pos[:, 0] = 1.0
    pos[:, 2] = 0.6
    w.reset(base_pos=pos)
    for _ in range(100):
        w.step(hold(w))
    ground = w.terrain_height(w.foot_pos[:, :, :2].reshape(-1, 2)).view(2, 4)
    gap = w.foot_pos[..., 2] - ground - trot12.foot_radius
    assert gap.abs().min() < 0.01 and w.base_pos[:, 2].min() > 0.15
    assert float(terrain.heights.max()) > 0.04
