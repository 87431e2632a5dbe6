"""The contact model against Coulomb friction (a box on a 20° slope) and how a world applies it."""

import math

import pytest
import torch
from conftest import DEVICE

from wlocomotion.sim.contact import (
    CONTACT_PRESETS,
    DEFAULT_PRESET,
    ContactModel,
    add_preset,
    box_on_slope,
    contact_model,
    default_contact,
)

SLOPE = 20.0  # tan 20° = 0.364


def test_a_box_below_the_friction_limit_creeps_less_than_a_millimetre_in_two_seconds():
    creep = box_on_slope("elliptic", mu=0.5, slope_deg=SLOPE, seconds=2.0)
    assert abs(float(creep[-1])) < 1e-3, float(creep[-1])  # measured 0.11 mm
    soft = box_on_slope("pyramidal", mu=0.5, slope_deg=SLOPE, seconds=2.0)
    assert float(soft[-1]) > 2e-3, float(soft[-1])  # the default's soft friction creeps: measured 3.6 mm


def test_the_default_contact_creeps_more_under_a_larger_friction_force():
    """At 90 % of the friction cone (tan θ = 0.9 μ) the default (pyramidal) contact lets a box creep 0.46 mm in
    2 s on μ = 0.05 and 24.8 mm on μ = 1 (measured): inside the cone the soft contact creeps the more, the larger
    the friction force it holds."""
    ice, good = (box_on_slope("pyramidal", mu=mu, slope_deg=math.degrees(math.atan(0.9 * mu))) for mu in (0.05, 1.0))
    assert 0 < float(ice[-1]) < 1e-3 and float(good[-1]) > 20 * float(ice[-1]), (float(ice[-1]), float(good[-1]))


@pytest.mark.parametrize("preset", ["elliptic", "pyramidal"])
def test_a_box_above_the_friction_limit_slides_with_coulomb_acceleration(preset):
    dt = 0.005
    x = box_on_slope(preset, mu=0.2, slope_deg=SLOPE, seconds=2.0, sim_dt=dt).double()
    t = torch.arange(x.numel(), dtype=torch.float64) * dt
    late = t >= 0.5
    fit = torch.stack([torch.ones_like(t[late]), t[late], 0.5 * t[late] ** 2], 1)
    accel = float(torch.linalg.lstsq(fit, x[late, None]).solution[2])
    theta = math.radians(SLOPE)
    expected = 9.81 * (math.sin(theta) - 0.2 * math.cos(theta))  # 1.51 m/s²
    assert accel == pytest.approx(expected, rel=0.1)  # measured within 0.3 % for both presets


def test_a_world_runs_its_contact_model_and_keeps_it_when_friction_changes(trot12):
    from wlocomotion.sim import BatchedWorld

    model = ContactModel(cone="elliptic", impratio=10.0, solref=(0.015, 1.0), noslip_iterations=3)
    w = BatchedWorld(trot12, 2, device=DEVICE, contact=model)
    opt = w.solver.mjw_model.opt
    assert w.contact == model and int(opt.cone) == 1 and int(opt.noslip_iterations) == 3
    assert float(opt.impratio_invsqrt.numpy().reshape(-1)[0]) == pytest.approx(1 / math.sqrt(10.0))
    w.set_friction(torch.tensor([0.3, 0.8], device=DEVICE))  # rewrites the geoms' contact properties
    geoms = w.solver.mjc_geom_to_newton_shape.numpy()  # (worlds, geoms): the Newton shape of each geom
    solref = w.solver.mjw_model.geom_solref.numpy()
    feet_and_ground = set(w._foot_shapes.flatten().tolist()) | set(w._ground_shapes.tolist())
    checked = 0
    for world in range(2):
        for g, shape in enumerate(geoms[world]):
            if int(shape) in feet_and_ground:
                assert tuple(solref[world, g]) == pytest.approx((0.015, 1.0))
                checked += 1
    assert checked == 2 * (trot12.num_feet + 1)
    w.reset()
    for _ in range(20):
        w.step(w.default_joint_pos.expand(2, -1))
    assert bool(torch.isfinite(w.base_pos).all()) and float(w.base_pos[:, 2].min()) > 0.2  # it stands


def test_the_default_preset_is_the_trained_one_unless_the_environment_names_another(monkeypatch):
    from wlocomotion.envs.trot import TrotEnvConfig

    monkeypatch.delenv("WLOCOMOTION_CONTACT", raising=False)
    assert default_contact() == CONTACT_PRESETS[DEFAULT_PRESET] == ContactModel()
    monkeypatch.setenv("WLOCOMOTION_CONTACT", "elliptic")
    assert default_contact() == CONTACT_PRESETS["elliptic"]
    monkeypatch.setenv("WLOCOMOTION_CONTACT", "rigid")
    with pytest.raises(ValueError, match="WLOCOMOTION_CONTACT='rigid' is not a contact preset"):
        default_contact()
    with pytest.raises(ValueError, match="unknown contact preset 'soft'"):
        TrotEnvConfig(contact="soft")  # refused before any world is built
    stiff = ContactModel(solref=(0.01, 1.0))
    add_preset("test-stiff", stiff)
    assert TrotEnvConfig(contact="test-stiff").contact == "test-stiff" and contact_model("test-stiff") == stiff
    with pytest.raises(ValueError, match="already names"):
        add_preset("elliptic", stiff)
    with pytest.raises(ValueError, match="must be a contact preset name"):
        TrotEnvConfig(contact=stiff)


def test_contact_settings_are_checked_and_named():
    assert (
        contact_model("pyramidal") == ContactModel() and contact_model(CONTACT_PRESETS["elliptic"]).cone == "elliptic"
    )
    assert contact_model({"cone": "elliptic", "solimp": [0.9, 0.95, 0.001, 0.5, 2.0]}).solimp[0] == 0.9
    with pytest.raises(ValueError, match="unknown contact preset 'rigid'"):
        contact_model("rigid")
    with pytest.raises(ValueError, match="cone"):
        ContactModel(cone="box")
    with pytest.raises(ValueError, match="impratio"):
        ContactModel(impratio=0.5)
    with pytest.raises(ValueError, match="solimp"):
        ContactModel(solimp=(1.5, 0.95, 0.001, 0.5, 2.0))
    with pytest.raises(ValueError, match="noslip_iterations"):
        ContactModel(noslip_iterations=-1)
    with pytest.raises(ValueError, match="unknown ContactModel fields"):
        contact_model({"stiffness": 1.0})


def test_a_standing_robot_uses_the_slope_s_friction_and_a_sliding_one_uses_mu(trot12):
    """Friction use (|friction| / |normal force|): a robot held on a 10° slope at μ = 1 needs tan 10° in sum over
    its feet (static equilibrium); at μ = 0.1 < tan 10° it slides and every loaded foot is at or below μ."""
    from wlocomotion.sim import BatchedWorld, Terrain

    w = BatchedWorld(trot12, 2, device=DEVICE, terrain=Terrain.slope(10.0))
    w.set_friction(torch.tensor([1.0, 0.1], device=DEVICE))
    w.reset()
    hold = w.default_joint_pos.expand(2, -1)
    aggregate, worst = [], torch.zeros(2, device=DEVICE)
    for i in range(200):
        w.step(hold)
        if i >= 100:
            tangential = w.foot_friction_force
            normal = w.foot_contact_force - tangential
            aggregate.append(
                torch.linalg.vector_norm(tangential.sum(1), dim=-1) / torch.linalg.vector_norm(normal.sum(1), dim=-1)
            )
            loaded = torch.linalg.vector_norm(normal, dim=-1) > 5.0
            worst = torch.maximum(worst, (w.foot_friction_use * loaded).amax(1))
    aggregate = torch.stack(aggregate).mean(0)
    assert float(aggregate[0]) == pytest.approx(math.tan(math.radians(10.0)), rel=0.03)  # measured 0.176 of 0.176
    assert float(aggregate[1]) == pytest.approx(0.1, rel=0.1)  # sliding: on the cone
    assert float(worst[1]) <= 0.1 * 1.02  # Coulomb: never above μ
    assert float(worst[0]) < 1.0 and float(w.foot_friction_use.min()) >= 0.0
