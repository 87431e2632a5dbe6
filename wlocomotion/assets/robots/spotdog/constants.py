"""Constants of SpotDog, the 8-DoF five-bar-leg quadruped of the thesis (docs/design.md).

From the thesis' Table 3: body L = 600 mm, W = 400 mm, 7 kg; cranks l1 = l2 = 110 mm (0.039 kg);
lower links 200 mm (0.053 kg, on the rear crank, carries the foot) and 250 mm (0.203 kg, front).

Chosen here because the thesis leaves them open (document any change):
- motor spacing l5 = 60 mm (the two servos of a leg sit side by side along the body);
- nominal foot position (l5/2, -0.26 m) in the leg frame (under the leg's centre, 0.26 m below the
  servo axis): q = 0 of every joint is this pose (see make_mjcf.py);
- hips at (±0.25 m, ±0.17 m) from the body centre (inside the 600 × 400 mm footprint);
- servo PD: Kp = 30 N·m/rad, Kd = 0.6 N·m·s/rad, torque limit 8 N·m, travel ±1.2 rad (the STM32
  drivers run an angle PD; a 35 kg·cm hobby servo is 3.4 N·m, the thesis does not give its motors);
- foot spheres of radius 15 mm; loop-closure solref (0.004 s, 1) with the 2 ms physics step.
Joint order: per leg LF, RF, LH, RH the rear then the front servo. The passive knees are not in
JOINT_NAMES (they are not actuated).
"""

NAME = "spotdog"
MJCF = "robot.xml"

L1, L2, L3, L4, L5 = 0.110, 0.110, 0.200, 0.250, 0.060  # m
NOMINAL_FOOT = (L5 / 2, -0.26)  # m, leg frame
BODY_L, BODY_W = 0.600, 0.400  # m
HIP_X, HIP_Y = 0.25, 0.17  # m
MASS_BODY, MASS_CRANK, MASS_LOWER_REAR, MASS_LOWER_FRONT = 7.0, 0.039, 0.053, 0.203  # kg
FOOT_RADIUS = 0.015  # m
INIT_HEIGHT = 0.30  # m, the MJCF's spawn height (worlds start from the standing equilibrium)
LOOP_SOLREF = (0.004, 1.0)
KP, KD = 30.0, 0.6
SERVO_TORQUE = 8.0  # N·m
MOTOR_RANGE = 1.2  # rad

FIVEBAR_LENGTHS = (L1, L2, L3, L4, L5)
"""(l1, l2, l3, l4, l5) of wlocomotion.gait.fivebar (motor 1 = the rear servo, motor 2 = the front one)."""
CRANK_ANGLES_AT_ZERO = (-2.244135, -0.434646)
"""Absolute crank angles (q1, q2) [rad] in the leg frame at joint angle 0, i.e. the IK of NOMINAL_FOOT
(make_mjcf.nominal_angles; a test checks it). Joint angle = absolute angle - this (both turn about -y
of the body, which is counter-clockwise in the leg's x-forward, y-up frame)."""
MOTOR_X = tuple(sx * HIP_X - L5 / 2 for sx in (1, 1, -1, -1))
"""x of each leg's rear motor (the leg-frame origin) in the body frame [m], LF RF LH RH; the leg frame's
y axis is the body z axis and its origin is at the height of the base origin."""

LEGS = ("LF", "RF", "LH", "RH")
JOINT_NAMES = tuple(f"{leg}_{m}" for leg in LEGS for m in ("crank_rear", "crank_front"))
PASSIVE_JOINT_NAMES = tuple(f"{leg}_{k}" for leg in LEGS for k in ("knee_rear", "knee_front"))
FOOT_GEOMS = tuple(f"{leg}_foot" for leg in LEGS)
FOOT_BODIES = tuple(f"{leg}_lower_rear" for leg in LEGS)
FOOT_OFFSET = (L3, 0.0, 0.0)
BASE_BODY = "base"
DEFAULT_JOINT_POS = (0.0,) * 8
EFFORT_LIMIT = (SERVO_TORQUE,) * 8
JOINT_LOWER = (-MOTOR_RANGE,) * 8
JOINT_UPPER = (MOTOR_RANGE,) * 8
TOTAL_MASS = MASS_BODY + 4 * (2 * MASS_CRANK + MASS_LOWER_REAR + MASS_LOWER_FRONT)

# Static standing equilibrium under zero action (wlocomotion.robots.standing_equilibrium)
STANDING_JOINT_POS = (
    -0.03942,
    0.03691,  # LF rear, front
    -0.03942,
    0.03691,  # RF
    -0.03758,
    0.03506,  # LH
    -0.03758,
    0.03506,  # RH
)
STANDING_PASSIVE_POS = (
    0.05956,
    -0.04423,  # LF knee rear, front
    0.05956,
    -0.04423,  # RF
    0.05674,
    -0.04207,  # LH
    0.05674,
    -0.04207,  # RH
)
STANDING_BASE_QUAT_XYZW = (0.0, 0.00027, 0.0, 1.0)
NOMINAL_BASE_HEIGHT = 0.2685
"""Base-origin height above flat ground when standing still under zero action [m]."""
