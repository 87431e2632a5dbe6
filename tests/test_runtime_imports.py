"""``wlocomotion.runtime`` must import on the robot, where only torch, numpy and pyserial exist."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

SCRIPT = textwrap.dedent("""
    import importlib, pkgutil, sys

    BLOCKED = {"newton", "warp", "mujoco", "mujoco_warp", "torchrl", "tensordict"}

    class Unimportable:
        def find_spec(self, name, path=None, target=None):
            if name.partition(".")[0] in BLOCKED:
                raise ImportError(f"{name} is not installed on the robot")
            return None

    sys.meta_path.insert(0, Unimportable())
    for name in BLOCKED:  # sanity: the blocker works
        try:
            importlib.import_module(name)
        except ImportError:
            pass
        else:
            raise SystemExit(f"blocker failed for {name}")

    import wlocomotion.runtime as rt
    modules = [m.name for m in pkgutil.walk_packages(rt.__path__, "wlocomotion.runtime.")]
    for name in modules:
        importlib.import_module(name)
    leaked = sorted(m for m in sys.modules if m.partition(".")[0] in BLOCKED)
    assert not leaked, leaked
    print("ok", len(modules))
""")


def test_runtime_imports_without_simulator_stack():
    result = subprocess.run([sys.executable, "-c", SCRIPT], cwd=REPO, capture_output=True, text=True, timeout=60,
                            env={**os.environ, "PYTHONPATH": str(REPO)}, check=False)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("ok")
    assert int(result.stdout.split()[1]) >= 6  # protocol, messages, framing, link, sensors, imu, attitude


def test_docstring_examples_run():
    import doctest
    import importlib

    for name in ("framing", "link"):
        result = doctest.testmod(importlib.import_module(f"wlocomotion.runtime.{name}"))
        assert result.attempted > 0 and result.failed == 0, name
