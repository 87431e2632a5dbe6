import math

import pytest
import torch

from wlocomotion.envs.rewards import compose, foot_placement_error, squared_norm, touchdown, tracking_lin_vel


def test_total_is_task_times_exp_aux_of_the_logged_terms():
    g = torch.Generator().manual_seed(0)
    task = {"lin": torch.rand(16, generator=g), "ang": torch.rand(16, generator=g)}
    aux = {"rate": torch.rand(16, generator=g), "place": torch.rand(16, generator=g)}
    w = {"lin": 1.0, "ang": 0.5, "rate": 0.01, "place": 2.0}
    total, terms = compose(task, aux, w)
    r_task = terms["lin"] + terms["ang"]
    r_aux = terms["rate"] + terms["place"]
    assert torch.allclose(total, r_task * torch.exp(r_aux))
    assert torch.allclose(terms["place"], -2.0 * aux["place"])
    assert (terms["r_aux"] <= 0).all() and (total >= 0).all() and (total <= r_task).all()
    with pytest.raises(ValueError, match="place"):
        compose(task, aux, {"lin": 1.0, "ang": 0.5, "rate": 0.01})


def test_touchdown_penalty_only_on_touchdown_steps():
    # one foot's contact over 8 steps: swing, touchdown, stance, stance, lift-off, swing, touchdown, stance
    contact = torch.tensor([0, 1, 1, 1, 0, 0, 1, 1], dtype=torch.bool)
    prev = torch.cat([torch.tensor([False]), contact[:-1]])
    td = touchdown(contact[:, None], prev[:, None])  # (steps, 1 foot)
    assert td[:, 0].tolist() == [False, True, False, False, False, False, True, False]
    foot = torch.full((8, 1, 2), 0.1)
    target = torch.zeros(8, 1, 2)
    pen = foot_placement_error(foot, target, td)
    assert torch.allclose(pen[td[:, 0]], torch.full((2,), math.hypot(0.1, 0.1)))
    assert (pen[~td[:, 0]] == 0).all()


def test_tracking_terms():
    v = torch.tensor([[1.5, 0.0], [1.0, 0.0]])
    cmd = torch.tensor([[1.5, 0.0], [1.5, 0.0]])
    r = tracking_lin_vel(v, cmd, sigma=0.25)
    assert r[0] == 1.0 and r[1] == pytest.approx(math.exp(-1.0))
    assert squared_norm(torch.tensor([[3.0, 4.0]])).item() == 25.0
