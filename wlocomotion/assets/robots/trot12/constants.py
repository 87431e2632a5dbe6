"""Constants of the 12-DoF trot quadruped ``trot12`` (see ``robot.xml`` beside this file).

Everything here is in SI units (m, rad, kg, N·m/rad). Joint order is the MJCF tree order:
LF, RF, LH, RH legs, each (HAA, HFE, KFE).

Gains are the paper's joint PD gains (k_p = 20 N·m/rad, k_d = 0.5 N·m·s/rad);
``tests/test_robots.py`` checks that the compiled model carries them.

With k_p = 20 a 12.7 kg robot does not stand *at* its PD target: the static knee torque
(~31 N per foot times a ~0.17 m lever) deflects the joints by 0.1-0.3 rad. The default pose below is
the PD *target* (legged_gym's Go1 pose: thigh 0.8 front / 1.0 rear, calf -1.5); ``STANDING_*`` is the
static equilibrium the robot settles into under gravity with zero action on flat ground (feet
mu = 1), computed with native MuJoCo by ``wlocomotion.robots.standing_equilibrium`` (a test checks
these numbers still are that equilibrium). Worlds start from it, so a reset robot does not drop.
"""

NAME = "trot12"
MJCF = "robot.xml"

LEGS = ("LF", "RF", "LH", "RH")
JOINT_NAMES = tuple(f"{leg}_{j}" for leg in LEGS for j in ("HAA", "HFE", "KFE"))
FOOT_GEOMS = tuple(f"{leg}_foot" for leg in LEGS)
FOOT_BODIES = tuple(f"{leg}_calf" for leg in LEGS)
"""Bodies that carry the foot spheres (the foot geom is fixed to the calf)."""
FOOT_RADIUS = 0.02
FOOT_OFFSET = (0.0, 0.0, -0.213)
"""Foot sphere centre in its calf body's frame [m]."""
BASE_BODY = "base"

# PD target of a zero action [rad], per joint in JOINT_NAMES order.
DEFAULT_JOINT_POS = (
    0.0,
    0.8,
    -1.5,  # LF
    0.0,
    0.8,
    -1.5,  # RF
    0.0,
    1.0,
    -1.5,  # LH
    0.0,
    1.0,
    -1.5,  # RH
)
KP = 20.0  # N·m/rad
KD = 0.5  # N·m·s/rad
EFFORT_LIMIT = (23.7, 23.7, 35.55) * 4  # N·m, per joint
JOINT_LOWER = (-0.863, -0.686, -2.818) * 4  # rad
JOINT_UPPER = (0.863, 4.501, -0.888) * 4  # rad

# Static standing equilibrium under zero action (see module docstring) -------------------------
STANDING_JOINT_POS = (
    0.16524,
    0.73524,
    -1.79616,
    -0.16556,
    0.73837,
    -1.79022,
    0.12191,
    1.09437,
    -1.64513,
    -0.11930,
    1.09145,
    -1.64040,
)
STANDING_BASE_QUAT_XYZW = (-0.00169, 0.02248, 0.00070, 0.99975)
NOMINAL_BASE_HEIGHT = 0.2746
"""Base-origin height above flat ground when standing still under zero action [m]."""
TOTAL_MASS = 12.744  # kg
