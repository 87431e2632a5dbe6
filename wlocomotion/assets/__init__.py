"""Data shipped inside the package: the robot models (``robots/<name>/robot.xml`` + ``constants.py``).

:data:`ROBOTS_DIR` is the one place that says where the robot folders are; the simulator side
(:mod:`wlocomotion.robots`) and the robot side (:mod:`wlocomotion.runtime.control.deployment`) both read
it. This module imports only the standard library, so the robot side can use it.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["PACKAGED_ROBOTS_DIR", "ROBOTS_DIR", "robots_dir"]

PACKAGED_ROBOTS_DIR = Path(__file__).resolve().parent / "robots"
"""The robot folders installed with the package."""


def robots_dir() -> Path:
    """``$WLOCOMOTION_ROBOTS_DIR`` if set (and not empty), else :data:`PACKAGED_ROBOTS_DIR`.

    Raises:
        ValueError: ``$WLOCOMOTION_ROBOTS_DIR`` is set but is not a folder.
    """
    override = os.environ.get("WLOCOMOTION_ROBOTS_DIR", "")
    if not override:
        return PACKAGED_ROBOTS_DIR
    path = Path(override).expanduser()
    if not path.is_dir():
        raise ValueError(
            f"WLOCOMOTION_ROBOTS_DIR={override!r} is not a folder (it must hold one sub-folder "
            f"per robot with robot.xml and constants.py)"
        )
    return path


ROBOTS_DIR = robots_dir()
"""Folder that holds one sub-folder per robot, read once at import (override with ``$WLOCOMOTION_ROBOTS_DIR``)."""
