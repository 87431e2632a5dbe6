"""Five-bar leg kinematics (thesis eqs 10-15): round trips, loop closure, workspace clamping, TorchScript."""

import math

import pytest
import torch

from wlocomotion.gait.fivebar import (
    FiveBarGeometry,
    clamp_to_workspace,
    forward_kinematics,
    inverse_kinematics,
    passive_angles,
)

# Table 3 of the thesis: cranks 110 mm, lower links 200 mm and 250 mm; motor spacing chosen 60 mm
GEO = FiveBarGeometry(l1=0.110, l2=0.110, l3=0.200, l4=0.250, l5=0.060)
L = GEO.as_tuple()


def reachable_targets(n=2000, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(n, generator=g, dtype=torch.float64) * 0.20 - 0.07
    y = -0.14 - torch.rand(n, generator=g, dtype=torch.float64) * 0.14
    _, _, clamped = clamp_to_workspace(x, y, *L)
    return x[~clamped], y[~clamped]


def test_ik_then_fk_round_trip():
    x, y = reachable_targets()
    assert x.numel() > 500
    q1, q2, clamped = inverse_kinematics(x, y, *L)
    assert not clamped.any()
    fx, fy = forward_kinematics(q1, q2, *L)
    assert torch.allclose(fx, x, atol=1e-9) and torch.allclose(fy, y, atol=1e-9)


def test_loop_closes_and_knees_point_out():
    x, y = reachable_targets()
    q1, q2, _ = inverse_kinematics(x, y, *L)
    q3, q4 = passive_angles(q1, q2, *L)
    l1, l2, l3, l4, l5 = L
    foot1 = torch.stack([l1 * torch.cos(q1) + l3 * torch.cos(q3), l1 * torch.sin(q1) + l3 * torch.sin(q3)], -1)
    foot2 = torch.stack([l5 + l2 * torch.cos(q2) + l4 * torch.cos(q4), l2 * torch.sin(q2) + l4 * torch.sin(q4)], -1)
    assert (foot1 - foot2).norm(dim=-1).max() < 1e-9  # both chains reach the same foot point
    elbow1_x = l1 * torch.cos(q1)
    elbow2_x = l5 + l2 * torch.cos(q2)
    assert (elbow1_x < elbow2_x).all()  # elbows do not cross


def test_thesis_eq14_in_the_y_down_frame():
    """Mirroring y reproduces eq 14 literally: q1' = atan(y'/x) + arccos(...) with y' = -y, q1' = -q1."""
    x, y = torch.tensor([0.05], dtype=torch.float64), torch.tensor([-0.22], dtype=torch.float64)
    q1, _, _ = inverse_kinematics(x, y, *L)
    l1, l3 = GEO.l1, GEO.l3
    r = math.hypot(0.05, 0.22)
    q1_thesis = math.atan2(0.22, 0.05) + math.acos((l1**2 + r**2 - l3**2) / (2 * l1 * r))
    assert float(-q1) == pytest.approx(q1_thesis, abs=1e-12)


def test_out_of_workspace_is_clamped_not_nan():
    x = torch.tensor([0.0, 0.03, 2.0, 0.03, float("inf")], dtype=torch.float64)
    y = torch.tensor([0.0, -0.5, -2.0, -0.2, -0.2], dtype=torch.float64)
    x = torch.nan_to_num(x, posinf=5.0)
    q1, q2, clamped = inverse_kinematics(x, y, *L)
    assert clamped.tolist() == [True, True, True, False, True]
    assert torch.isfinite(q1).all() and torch.isfinite(q2).all()
    fx, fy = forward_kinematics(q1, q2, *L)
    cx, cy, _ = clamp_to_workspace(x, y, *L)
    assert torch.allclose(fx, cx, atol=1e-6) and torch.allclose(fy, cy, atol=1e-6)  # lands on the boundary point
    r1 = torch.sqrt(fx**2 + fy**2)
    assert (r1 <= GEO.l1 + GEO.l3 + 1e-9).all()


def test_torchscript_matches_eager():
    ik = torch.jit.script(inverse_kinematics)
    fk = torch.jit.script(forward_kinematics)
    x, y = reachable_targets(200)
    q1, q2, c = ik(x, y, *L)
    e1, e2, _ = inverse_kinematics(x, y, *L)
    assert torch.equal(q1, e1) and torch.equal(q2, e2)
    assert torch.allclose(fk(q1, q2, *L)[0], x, atol=1e-9)


def test_geometry_validation():
    with pytest.raises(ValueError, match="l3"):
        FiveBarGeometry(0.11, 0.11, 0.0, 0.25, 0.06)
