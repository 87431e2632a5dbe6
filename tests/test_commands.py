import pytest
import torch

from wlocomotion.envs.commands import TABLE2_RANGES, CommandConfig, CommandSampler, robot_height_range


def make(cfg, n=2000, dt=0.01):
    return CommandSampler(n, cfg, control_dt=dt, generator=torch.Generator().manual_seed(0))


def test_samples_cover_table_2_ranges():
    s = make(CommandConfig())
    s.resample(torch.ones(2000, dtype=torch.bool))
    for name, (lo, hi) in TABLE2_RANGES.items():
        c = s[name]
        assert c.min() >= lo and c.max() <= hi
        assert c.min() < lo + 0.05 * (hi - lo) and c.max() > hi - 0.05 * (hi - lo)  # uniform over the range
    assert TABLE2_RANGES["f"] == (1.5, 4.0) and TABLE2_RANGES["h_foot"] == (0.03, 0.30)


def test_forward_only_subset_holds_the_rest_fixed():
    s = make(CommandConfig(active=("vx",), ranges={**TABLE2_RANGES, "vx": (0.0, 1.5)}))
    s.resample(torch.ones(2000, dtype=torch.bool))
    assert (s["vx"] >= 0).all() and s["vx"].max() > 1.4
    assert (s["vy"] == 0).all() and (s["wz"] == 0).all() and (s["f"] == 2.0).all()


def test_resampling_interval_and_mask():
    s = make(CommandConfig(resample_interval_s=0.05), n=4)  # every 5 steps
    s.resample(torch.ones(4, dtype=torch.bool))
    first = s.commands.clone()
    mask = torch.tensor([True, False, False, False])
    s.resample(mask)
    assert not torch.equal(s.commands[0], first[0]) and torch.equal(s.commands[1:], first[1:])
    for _ in range(4):
        s.step()
    assert torch.equal(s.commands[1:], first[1:])
    s.step()  # 5th step since their last draw: every env resamples
    assert not torch.equal(s.commands[1:], first[1:])


def test_height_range_is_clipped_to_the_robot():
    lo, hi = robot_height_range(0.2746, 0.426, TABLE2_RANGES["h_com"])
    assert lo == pytest.approx(-0.4 * 0.2746) and hi == pytest.approx(0.10)
    lo, hi = robot_height_range(0.2746, 0.30, (-0.45, 0.10))
    assert hi == pytest.approx(0.30 - 0.05 - 0.2746)
    with pytest.raises(ValueError, match="unknown command"):
        make(CommandConfig(active=("jump",)))
