"""The built wheel carries the robot models: installed outside the checkout, it loads both robots and steps a world.

The wheel is built from a copy of the package sources (so the checkout gets no ``build/`` folder),
installed with ``--no-deps`` into a fresh venv in a temporary folder created with
``--system-site-packages`` (torch, Warp, Newton come from the interpreter running the tests), and
used from a subprocess whose working directory is another temporary folder, so neither the checkout
nor an editable install can be what ``import wlocomotion`` finds.
"""

import json
import os
import shutil
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent

PROBE = """
import json, sys
import torch
import wlocomotion, wlocomotion.assets
from wlocomotion.robots import available_robots, load_robot
from wlocomotion.runtime.control.deployment import ROBOTS_DIR as runtime_robots_dir
from wlocomotion.sim import BatchedWorld

out = {"file": wlocomotion.__file__, "robots_dir": str(wlocomotion.assets.ROBOTS_DIR),
       "runtime_robots_dir": str(runtime_robots_dir), "robots": available_robots()}
for name in ("trot12", "spotdog"):
    spec = load_robot(name)
    out[name] = {"joints": spec.num_joints, "mjcf": str(spec.mjcf_path)}
spec = load_robot("trot12")
world = BatchedWorld(spec, 1, device="cpu", seed=0)
start = world.base_pos.clone()
for _ in range(5):
    world.step(torch.tensor(spec.standing_joint_pos).view(1, -1))
out["height_start"] = float(start[0, 2])
out["height_after"] = float(world.base_pos[0, 2])
print(json.dumps(out))
"""


def test_wheel_ships_robots_and_steps_a_world(tmp_path):
    source = tmp_path / "src"
    source.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, source / name)
    shutil.copytree(
        REPO / "wlocomotion",
        source / "wlocomotion",
        ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info"),
    )
    dist = tmp_path / "dist"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(dist), str(source)],
        check=True,
        capture_output=True,
        text=True,
        timeout=120,
    )
    (wheel,) = dist.glob("wlocomotion-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for robot in ("trot12", "spotdog"):
        for file in ("robot.xml", "constants.py"):
            assert f"wlocomotion/assets/robots/{robot}/{file}" in names
    assert not any(n.startswith(("tests/", "docs/", "recipes/")) for n in names)

    env_dir = tmp_path / "venv"
    venv.EnvBuilder(system_site_packages=True, with_pip=False).create(env_dir)
    python = env_dir / "bin" / "python"
    subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "-q", str(wheel)],
        check=True,
        capture_output=True,
        text=True,
        timeout=120,
    )

    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "WLOCOMOTION_ROBOTS_DIR")}
    result = subprocess.run(
        [str(python), "-c", PROBE], cwd=work, env=env, capture_output=True, text=True, timeout=150, check=False
    )
    assert result.returncode == 0, result.stderr[-3000:]
    out = json.loads(result.stdout.strip().splitlines()[-1])
    site = env_dir.resolve()
    assert Path(out["file"]).resolve().is_relative_to(site), out["file"]
    assert Path(out["robots_dir"]).resolve().is_relative_to(site)
    assert out["runtime_robots_dir"] == out["robots_dir"]
    assert out["robots"] == ["spotdog", "trot12"]
    assert out["trot12"]["joints"] == 12 and out["spotdog"]["joints"] == 8
    assert Path(out["spotdog"]["mjcf"]).resolve().is_relative_to(site)
    # standing at the reset pose: the base stays at its nominal height within a centimetre
    assert abs(out["height_after"] - out["height_start"]) < 0.01, out


def test_robots_dir_override(tmp_path, monkeypatch):
    from wlocomotion import assets

    monkeypatch.setenv("WLOCOMOTION_ROBOTS_DIR", str(tmp_path))
    assert assets.robots_dir() == tmp_path
    monkeypatch.setenv("WLOCOMOTION_ROBOTS_DIR", "")
    assert assets.robots_dir() == assets.PACKAGED_ROBOTS_DIR
    monkeypatch.setenv("WLOCOMOTION_ROBOTS_DIR", str(tmp_path / "missing"))
    with pytest.raises(ValueError, match="missing.*is not a folder"):
        assets.robots_dir()
