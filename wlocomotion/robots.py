"""Robot descriptions: load ``wlocomotion/assets/robots/<name>/`` (MJCF + constants) into a validated :class:`RobotSpec`.

A robot folder holds ``robot.xml`` (MJCF written for this project) and ``constants.py`` (joint order,
default pose, PD gains, limits, feet, nominal base height). :func:`load_robot` reads both, compiles
the MJCF with native MuJoCo and checks that the two agree, so a typo in either fails loudly at load
time rather than as a silent mis-mapping inside a batched simulation.
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["RobotSpec", "available_robots", "load_robot", "standing_equilibrium", "ROBOTS_DIR"]

from .assets import ROBOTS_DIR  # one definition, shared with the robot side


@dataclass(frozen=True)
class RobotSpec:
    """Everything the simulator and the envs need to know about one robot.

    All tuples are ordered like :attr:`joint_names` (actuated joints) or :attr:`foot_geoms` (feet).
    Angles in rad, lengths in m, gains in N·m/rad and N·m·s/rad, torques in N·m, masses in kg.
    Quaternions are (x, y, z, w), Newton's convention.
    """

    name: str
    mjcf_path: Path
    joint_names: tuple[str, ...]
    default_joint_pos: tuple[float, ...]
    kp: float
    kd: float
    effort_limit: tuple[float, ...]
    joint_lower: tuple[float, ...]
    joint_upper: tuple[float, ...]
    foot_geoms: tuple[str, ...]
    foot_bodies: tuple[str, ...]
    foot_offset: tuple[float, float, float]
    foot_radius: float
    base_body: str
    standing_joint_pos: tuple[float, ...]
    standing_base_quat: tuple[float, float, float, float]
    nominal_base_height: float
    total_mass: float
    passive_joint_names: tuple[str, ...] = ()
    """Unactuated joints whose standing angle must be set too (e.g. the knees of a five-bar loop)."""
    standing_passive_pos: tuple[float, ...] = ()
    """Standing angles of :attr:`passive_joint_names` [rad]."""
    fivebar_lengths: tuple[float, ...] = ()
    """Five-bar legs only: (l1, l2, l3, l4, l5) [m] (see :mod:`wlocomotion.gait.fivebar`)."""
    crank_angles_at_zero: tuple[float, ...] = ()
    """Five-bar legs only: absolute crank angles (q1, q2) [rad] of the leg frame at joint angle 0."""

    @property
    def num_joints(self) -> int:
        """Number of actuated joints."""
        return len(self.joint_names)

    @property
    def num_feet(self) -> int:
        """Number of feet."""
        return len(self.foot_geoms)

    @property
    def mjcf_xml(self) -> str:
        """The MJCF text."""
        return self.mjcf_path.read_text()


def available_robots() -> list[str]:
    """Names of the robots found in :data:`ROBOTS_DIR` (folders with ``robot.xml`` and ``constants.py``)."""
    if not ROBOTS_DIR.is_dir():
        return []
    return sorted(
        p.name for p in ROBOTS_DIR.iterdir() if (p / "constants.py").is_file() and (p / "robot.xml").is_file()
    )


def _load_constants(folder: Path):
    spec = importlib.util.spec_from_file_location(f"wlocomotion_robot_{folder.name}", folder / "constants.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def load_robot(name: str) -> RobotSpec:
    """Load and validate the robot ``<ROBOTS_DIR>/<name>/``.

    Args:
        name: Robot folder name, e.g. ``"trot12"``.

    Returns:
        The validated :class:`RobotSpec`.

    Raises:
        ValueError: If ``name`` is not an available robot (the message lists them), or if the
            constants disagree with the compiled MJCF (joint order, gains, feet, sizes).
    """
    names = available_robots()
    if not isinstance(name, str) or name not in names:
        raise ValueError(f"unknown robot {name!r}; available robots: {', '.join(names) or '(none)'}")
    folder = ROBOTS_DIR / name
    c = _load_constants(folder)
    spec = RobotSpec(
        name=c.NAME,
        mjcf_path=folder / c.MJCF,
        joint_names=tuple(c.JOINT_NAMES),
        default_joint_pos=tuple(float(x) for x in c.DEFAULT_JOINT_POS),
        kp=float(c.KP),
        kd=float(c.KD),
        effort_limit=tuple(float(x) for x in c.EFFORT_LIMIT),
        joint_lower=tuple(float(x) for x in c.JOINT_LOWER),
        joint_upper=tuple(float(x) for x in c.JOINT_UPPER),
        foot_geoms=tuple(c.FOOT_GEOMS),
        foot_bodies=tuple(c.FOOT_BODIES),
        foot_offset=tuple(float(x) for x in c.FOOT_OFFSET),
        foot_radius=float(c.FOOT_RADIUS),
        base_body=c.BASE_BODY,
        standing_joint_pos=tuple(float(x) for x in c.STANDING_JOINT_POS),
        standing_base_quat=tuple(float(x) for x in c.STANDING_BASE_QUAT_XYZW),
        nominal_base_height=float(c.NOMINAL_BASE_HEIGHT),
        total_mass=float(c.TOTAL_MASS),
        passive_joint_names=tuple(getattr(c, "PASSIVE_JOINT_NAMES", ())),
        standing_passive_pos=tuple(float(x) for x in getattr(c, "STANDING_PASSIVE_POS", ())),
        fivebar_lengths=tuple(float(x) for x in getattr(c, "FIVEBAR_LENGTHS", ())),
        crank_angles_at_zero=tuple(float(x) for x in getattr(c, "CRANK_ANGLES_AT_ZERO", ())),
    )
    _validate(spec)
    return spec


def _validate(spec: RobotSpec) -> None:
    import mujoco

    m = mujoco.MjModel.from_xml_path(str(spec.mjcf_path))
    n = spec.num_joints
    for field in ("default_joint_pos", "effort_limit", "joint_lower", "joint_upper", "standing_joint_pos"):
        if len(getattr(spec, field)) != n:
            raise ValueError(f"{spec.name}: {field} has {len(getattr(spec, field))} entries, expected {n}")
    if len(spec.standing_passive_pos) != len(spec.passive_joint_names):
        raise ValueError(
            f"{spec.name}: {len(spec.standing_passive_pos)} standing passive angles for "
            f"{len(spec.passive_joint_names)} passive joints"
        )
    for jname in spec.passive_joint_names:
        if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, jname) < 0:
            raise ValueError(f"{spec.name}: passive joint {jname!r} is not in {spec.mjcf_path.name}")
    if len(spec.foot_bodies) != spec.num_feet:
        raise ValueError(f"{spec.name}: {len(spec.foot_bodies)} foot bodies for {spec.num_feet} foot geoms")
    for j, jname in enumerate(spec.joint_names):
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, jname)
        if jid < 0:
            raise ValueError(f"{spec.name}: joint {jname!r} is not in {spec.mjcf_path.name}")
        lo, hi = m.jnt_range[jid]
        if not (np.isclose(lo, spec.joint_lower[j]) and np.isclose(hi, spec.joint_upper[j])):
            raise ValueError(
                f"{spec.name}: joint {jname!r} range {lo, hi} != constants {spec.joint_lower[j], spec.joint_upper[j]}"
            )
        if not spec.joint_lower[j] <= spec.default_joint_pos[j] <= spec.joint_upper[j]:
            raise ValueError(f"{spec.name}: default_joint_pos[{jname}]={spec.default_joint_pos[j]} outside its range")
        aid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, jname)
        if aid < 0 or m.actuator_trnid[aid, 0] != jid:
            raise ValueError(f"{spec.name}: no position actuator named {jname!r} on joint {jname!r}")
        kp, kv = m.actuator_gainprm[aid, 0], -m.actuator_biasprm[aid, 2]
        if not (np.isclose(kp, spec.kp) and np.isclose(kv, spec.kd)):
            raise ValueError(
                f"{spec.name}: actuator {jname!r} has kp={kp}, kv={kv}; constants say {spec.kp}, {spec.kd}"
            )
        if not np.isclose(m.actuator_forcerange[aid, 1], spec.effort_limit[j]):
            raise ValueError(
                f"{spec.name}: actuator {jname!r} force limit {m.actuator_forcerange[aid, 1]} != {spec.effort_limit[j]}"
            )
    for g, b in zip(spec.foot_geoms, spec.foot_bodies):
        gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g)
        if gid < 0:
            raise ValueError(f"{spec.name}: foot geom {g!r} is not in {spec.mjcf_path.name}")
        if m.geom_bodyid[gid] != mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b):
            raise ValueError(f"{spec.name}: foot geom {g!r} is not attached to body {b!r}")
        if not np.allclose(m.geom_pos[gid], spec.foot_offset) or not np.isclose(m.geom_size[gid, 0], spec.foot_radius):
            raise ValueError(f"{spec.name}: foot geom {g!r} offset/radius differ from the constants")
    mass = float(m.body_mass.sum())
    if not np.isclose(mass, spec.total_mass, rtol=1e-3):
        raise ValueError(f"{spec.name}: MJCF mass {mass:.3f} kg != constants TOTAL_MASS {spec.total_mass} kg")


def standing_equilibrium(spec: RobotSpec, *, seconds: float = 15.0, friction: float = 1.0) -> dict:
    """Settle the robot on flat ground under zero action with native MuJoCo and return the pose.

    This is how the ``STANDING_*`` constants of a robot were computed (and how a test re-checks them).

    Args:
        spec: The robot.
        seconds: Simulated settling time [s].
        friction: Foot/ground friction coefficient.

    Returns:
        ``{"joint_pos": (num_joints,) array [rad], "passive_pos": (num_passive,) array [rad],
        "base_height": float [m],
        "base_quat_xyzw": (4,) array, "max_speed": float [m/s or rad/s] at the end}``.
    """
    import mujoco

    floor = f'<geom name="wl_floor" type="plane" size="0 0 1" contype="1" conaffinity="1" friction="{friction} 0.005 0.0001"/>'
    m = mujoco.MjModel.from_xml_string(spec.mjcf_xml.replace("<worldbody>", "<worldbody>" + floor, 1))
    d = mujoco.MjData(m)
    qadr = [m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in spec.joint_names]
    padr = [m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in spec.passive_joint_names]
    aid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, j) for j in spec.joint_names]
    d.qpos[qadr] = spec.default_joint_pos
    d.ctrl[aid] = spec.default_joint_pos
    d.qpos[2] = 1.0
    mujoco.mj_forward(m, d)
    lowest = min(d.geom_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g)][2] for g in spec.foot_geoms)
    d.qpos[2] -= lowest - spec.foot_radius
    for _ in range(int(round(seconds / m.opt.timestep))):
        mujoco.mj_step(m, d)
    w, x, y, z = d.qpos[3:7]
    return {
        "joint_pos": d.qpos[qadr].copy(),
        "passive_pos": d.qpos[padr].copy(),
        "base_height": float(d.qpos[2]),
        "base_quat_xyzw": np.array([x, y, z, w]),
        "max_speed": float(np.abs(d.qvel).max()),
    }
