"""Shared test set-up: one Warp kernel cache for the whole suite, small shared worlds."""

import os
import signal
from pathlib import Path

# One kernel cache for every test process and CI run (cold compile ~1 min, cached ~seconds).
os.environ.setdefault("MUJOCO_GL", "egl")  # headless offscreen rendering (recipes/play.py); before mujoco loads
os.environ.setdefault("WARP_CACHE_PATH", str(Path(__file__).resolve().parent.parent / ".warp_cache"))

# A suite started in the background of a script (`pytest &`) inherits SIGINT ignored, and so would every
# process it starts; the tests that stop a recipe or the runtime with Ctrl-C need SIGINT's default.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

import pytest  # noqa: E402
import torch  # noqa: E402
import warp as wp  # noqa: E402

wp.config.log_level = wp.LOG_WARNING  # Warp 1.19: quiet does nothing, this silences the module loads


DEVICE = os.environ.get("WLOCOMOTION_TEST_DEVICE", "cpu")
"""Device the physics tests run on (``WLOCOMOTION_TEST_DEVICE=cuda pytest`` on a GPU machine)."""


def same(a, b) -> bool:
    """Two twin runs (same seed, same actions) agree: bit for bit on the CPU. MuJoCo-Warp's CUDA kernels
    accumulate contact terms with atomics, so on a GPU twins agree only to float rounding, which the
    contacts amplify (H100: up to 7e-5 rad/s of joint velocity after 5 steps); its deterministic mode
    does not compile with Warp 1.19."""
    if a.device.type == "cpu" or not a.is_floating_point():
        return torch.equal(a, b)
    return torch.allclose(a, b, atol=1e-3, rtol=1e-3)


@pytest.fixture(scope="session")
def device():
    return DEVICE


@pytest.fixture(scope="session")
def trot12():
    from wlocomotion.robots import load_robot

    return load_robot("trot12")
