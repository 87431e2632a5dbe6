"""Gait clock (Table 1) and contact schedules against the paper's formulas."""

import math

import pytest
import torch

from wlocomotion.gait import GAIT_OFFSETS, GaitClock, contact_schedule, discrete_contact_schedule, leg_phases, psi


def test_gait_offsets_are_table_1():
    pi = math.pi
    assert GAIT_OFFSETS == {"pronk": (0, 0, 0), "trot": (pi, pi, 0), "pace": (pi, 0, pi), "bound": (0, pi, pi)}


@pytest.mark.parametrize(
    "gait, pairs",
    [("trot", [(0, 3), (1, 2)]), ("pace", [(0, 2), (1, 3)]), ("bound", [(0, 1), (2, 3)]), ("pronk", [(0, 1), (2, 3)])],
)
def test_offsets_pair_the_right_legs(gait, pairs):
    """LF, RF, LH, RH = 0..3: legs of a pair share a phase; the two pairs are half a cycle apart."""
    ph = leg_phases(torch.rand(64), torch.tensor(GAIT_OFFSETS[gait]))
    for a, b in pairs:
        assert torch.allclose(ph[:, a], ph[:, b])
    gap = torch.remainder(ph[:, pairs[1][0]] - ph[:, pairs[0][0]], 1.0)
    assert torch.allclose(gap, torch.full_like(gap, 0.0 if gait == "pronk" else 0.5), atol=1e-6)


def test_clock_advances_f_over_f_pi():
    clock = GaitClock(3, update_rate=100.0)
    f = torch.tensor([1.5, 2.0, 4.0])
    for _ in range(10):
        clock.step(f)
    assert torch.allclose(clock.t, torch.remainder(10 * f / 100.0, 1.0))
    for _ in range(100):  # one second: f cycles, back to the same phase
        clock.step(f)
    assert torch.allclose(clock.t, torch.remainder(110 * f / 100.0, 1.0), atol=1e-5)
    clock.reset(torch.tensor([True, False, False]))
    assert clock.t[0] == 0 and clock.t[1] > 0


def test_psi_and_schedule_match_formulas():
    g = torch.Generator().manual_seed(0)
    x = torch.rand(1000, generator=g, dtype=torch.float64) * 4 - 2
    sigma = 0.07
    assert torch.allclose(psi(x, sigma), 0.5 * (1 + torch.tanh(x / sigma)))
    t = torch.rand(1000, generator=g, dtype=torch.float64)
    P = lambda v: 0.5 * (1 + torch.tanh(v / sigma))  # noqa: E731
    expected = P(t) * (1 - P(t - 0.5)) + P(t - 1) * (1 - P(t - 1.5))
    assert torch.allclose(contact_schedule(t, sigma), expected)
    # stance in the first half, swing in the second, continuous across the wrap
    assert contact_schedule(torch.tensor(0.25), 0.02) > 0.999
    assert contact_schedule(torch.tensor(0.75), 0.02) < 0.001
    assert torch.allclose(
        contact_schedule(torch.tensor(0.0), 0.02), contact_schedule(torch.tensor(1 - 1e-7), 0.02), atol=1e-4
    )
    assert torch.equal(
        discrete_contact_schedule(torch.tensor([0.1, 0.49, 0.5, 0.9])), torch.tensor([1.0, 1.0, 0.0, 0.0])
    )
    with pytest.raises(ValueError, match="sigma"):
        psi(x, 0.0)


@pytest.mark.parametrize("gait", sorted(GAIT_OFFSETS))
def test_schedule_duty_factor_per_gait(gait):
    """Every leg is in stance half the cycle; trot/pace/bound keep two feet down, pronk 4 or 0."""
    t = torch.linspace(0, 1, 2001, dtype=torch.float64)[:-1]
    ph = leg_phases(t, torch.tensor(GAIT_OFFSETS[gait], dtype=torch.float64))
    for sched in (discrete_contact_schedule(ph), contact_schedule(ph, 0.02)):
        duty = sched.mean(0)
        assert torch.allclose(duty, torch.full_like(duty, 0.5), atol=1e-3), (gait, duty)
    feet_down = discrete_contact_schedule(ph).sum(-1)
    if gait == "pronk":
        assert set(feet_down.unique().tolist()) == {0.0, 4.0}
    else:
        assert torch.all(feet_down == 2)
