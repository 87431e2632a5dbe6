"""Env configs refuse NaN/Inf and out-of-range numbers at construction, naming the field."""

import math

import pytest

from wlocomotion.envs import SpotDogSlopeEnv, TrotEnv
from wlocomotion.envs.gait_trot import GaitTrotEnvConfig
from wlocomotion.envs.spotdog import SpotDogSlopeEnvConfig
from wlocomotion.envs.trot import TrotEnvConfig


@pytest.mark.parametrize(
    "field, value",
    [
        ("action_scale", math.nan),
        ("action_scale", -0.25),
        ("action_scale", math.inf),
        ("episode_length_s", -1.0),
        ("episode_length_s", 0.0),
        ("sim_dt", 0.0),
        ("action_clip", math.nan),
        ("friction", -0.1),
        ("substeps", 0),
    ],
)
def test_trot_env_refuses_a_bad_field(field, value):
    with pytest.raises(ValueError, match=rf"TrotEnvConfig\.{field} = {value!r}: must be a finite number"):
        TrotEnv(2, **{field: value})  # refused before any world is built
    with pytest.raises(ValueError, match=rf"GaitTrotEnvConfig\.{field} = "):
        GaitTrotEnvConfig(**{field: value})


def test_spotdog_env_refuses_a_bad_field():
    with pytest.raises(ValueError, match=r"SpotDogSlopeEnvConfig\.episode_length_s = -1: must be a finite number > 0"):
        SpotDogSlopeEnv(2, episode_length_s=-1)
    with pytest.raises(ValueError, match=r"slope_deg = \(0.0, nan\)"):
        SpotDogSlopeEnvConfig(slope_deg=(0.0, math.nan))


def test_the_defaults_pass():
    # validate() returns None for valid configs and leaves every field as it was
    for cfg in (
        TrotEnvConfig(),
        GaitTrotEnvConfig(friction=0.0, reset_joint_noise=0.0),
        SpotDogSlopeEnvConfig(slope_deg=(0.0, 5.0, 9.0)),
    ):
        before = dict(vars(cfg))
        assert cfg.validate() is None
        assert vars(cfg) == before
