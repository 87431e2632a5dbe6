"""``SpotDogSlopeEnv``: SpotDog walking up slopes through the semi-elliptical trajectory generator (the thesis).

Robot: ``spotdog`` (:data:`wlocomotion.assets.ROBOTS_DIR`) (8 servos, five-bar legs closed by equality constraints), physics at 2 ms,
control at 50 Hz (10 substeps; the thesis gives no rate — 50 Hz is the servo-command rate of hobby
drivers and gives 12 control steps per swing at the default 2 Hz trot).

Action ``(N, 12)`` in [−1, 1] (a tanh actor), eq 25: ``[l_t, x_t, z_t]``, each for LF, RF, LH, RH —
step length and the x / vertical shift of the leg's ellipse (:mod:`wlocomotion.gait.trajectory`).
The env runs the trot clock, the generator and the five-bar IK, and sends the 8 crank angles to the
servos.

Observation ``"observation"`` ``(N, 11)``, eq 24: ``[Φ_{t−2}, Φ_{t−1}, Φ_t, γ_t, σ_t]`` —
base roll, pitch, yaw [rad] (XYZ Euler angles, world frame; yaw relative to the course heading) at
the last three control steps (at reset all three are the reset attitude), then the terrain's roll γ
and pitch σ [rad] under the base, in the robot's heading frame: the roll and pitch a base lying
flush with the ground would have (a slope rising to the left gives γ > 0; an uphill slope ahead
gives σ < 0, since a positive pitch about +y lowers the nose).

Reward, eq 26: ``r = G_w1(e_R) + G_w2(e_P) + G_w3(e_Y) + G_w4(e_H) + W Δx`` with
``G_w(e) = exp(−w e²)``. The reference attitude on a slope is flush with the ground: ``e_R = roll − γ``,
``e_P = pitch − σ``, ``e_Y = yaw`` (wrapped; the course runs along the slope heading), and
``e_H = h − h_0 / cos α`` with h the base height above the ground directly below, h_0 the standing
height on flat ground and α the local inclination. ``Δx`` [m] is the base displacement along the
course direction (the uphill heading) during the step. Weights in ``SpotDogSlopeEnvConfig``.

Observation noise (``obs_noise_deg``): each attitude is measured once, with uniform noise of
±``obs_noise_deg``, and kept with that noise in the history; the terrain angles get fresh noise every
step. The reward and :meth:`SpotDogSlopeEnv.errors` use the true state.

Domain randomisation (off by default; the ranges come from the config): the
foot/ground friction of a world is drawn at each of its resets (``friction_range``); its added base
mass (``added_mass_range``) and motor strength (``motor_strength_range``: servo Kp, Kd and torque
limit scaled together) are drawn once, when the env is built — each world is one robot variant, and
with many worlds the batch covers the ranges; a change of mass or gains refreshes the solver's model
constants, too slow for every reset (:meth:`SpotDogSlopeEnv.resample_dynamics` draws new ones on
demand).

Termination (fall): base height above the ground below ``fall_height``, or |e_R| or |e_P| beyond
``fall_tilt_deg``. Truncation: ``episode_length_s``. Partial reset as in every
:class:`~wlocomotion.envs.locomotion.LocomotionEnv`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch

from ..gait.fivebar import FiveBarGeometry
from ..gait.trajectory import TrajectoryConfig, TrajectoryGenerator
from ..robots import load_robot
from ..sim import BatchedWorld, Terrain
from ..sim.kinematics import quat_mul, quat_to_euler_xyz
from .config_checks import check_fields
from .locomotion import LocomotionEnv

__all__ = ["SpotDogSlopeEnv", "SpotDogSlopeEnvConfig"]

_TERRAINS = ("flat", "slope", "hill")


@dataclass
class SpotDogSlopeEnvConfig:
    """Options of :class:`SpotDogSlopeEnv` (SI units, angles in degrees where named ``_deg``)."""

    terrain: str | Terrain = "slope"
    """``"flat"``, ``"slope"`` (``slope_deg``, ``slope_heading``), ``"hill"`` (``Terrain.hill(slope_deg)``) or a Terrain."""
    slope_deg: float | tuple[float, ...] = 9.0
    """Slope angle [deg] (one for all worlds or one per world); the thesis uses 0, 5 and 9."""
    slope_heading: float = 0.0
    """Uphill direction [rad] in the world x-y plane; the robot starts facing it."""
    friction: float = 1.0
    """Foot/ground friction coefficient."""
    sim_dt: float = 0.002
    """Physics step [s] (the five-bar loop constraint is tuned for 2 ms)."""
    substeps: int = 10
    """Physics steps per control step (50 Hz control with the defaults)."""
    episode_length_s: float = 20.0
    """Episode time-out [s]."""
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    """Foot-trajectory generator parameters."""
    w_roll: float = 40.0
    """w1 of G(e_R) [1/rad²]: 5° of roll error gives exp(−40·0.0873²) = 0.74."""
    w_pitch: float = 40.0
    """w2 of G(e_P) [1/rad²]."""
    w_yaw: float = 10.0
    """w3 of G(e_Y) [1/rad²]: 10° of heading error gives 0.74."""
    w_height: float = 400.0
    """w4 of G(e_H) [1/m²]: 3 cm of height error gives 0.70."""
    forward_weight: float = 150.0
    """W of W·Δx [1/m]: 0.3 m/s at 50 Hz earns 0.9 per step, next to the 4 of the Gaussians."""
    reset_joint_noise: float = 0.05
    """Half-width of the uniform crank-angle randomisation at reset [rad]."""
    fall_height: float = 0.12
    """Base height above the ground below which the robot has fallen [m]."""
    fall_tilt_deg: float = 40.0
    """|e_R| or |e_P| beyond which the robot has fallen [deg]."""
    obs_noise_deg: float = 0.0
    """Half-width of the uniform noise on every observation entry [deg] (module docstring); 0: exact."""
    friction_range: tuple[float, float] | None = None
    """If set, each world's friction is drawn uniformly from this range at each of its resets (``friction``
    is then only the value before the first reset)."""
    added_mass_range: tuple[float, float] | None = None
    """If set, each world's base gets a mass drawn uniformly from this range [kg] added, once (module
    docstring); the base is 7 kg."""
    motor_strength_range: tuple[float, float] | None = None
    """If set, each world's servo Kp, Kd and torque limit are scaled by one factor drawn uniformly from
    this range, once (module docstring)."""

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        """Raise ``ValueError`` naming a numeric field out of range (NaN and ±Inf included)."""
        check_fields(
            self,
            positive=("sim_dt", "substeps", "episode_length_s", "fall_tilt_deg"),
            non_negative=("friction", "reset_joint_noise", "fall_height", "obs_noise_deg"),
            finite=("slope_deg", "slope_heading"),
        )
        _check_range(self, "friction_range", "0 <= low", lambda low: low >= 0)
        _check_range(self, "added_mass_range", "low", lambda low: True)
        _check_range(self, "motor_strength_range", "0 < low", lambda low: low > 0)


def _check_range(cfg, name: str, bound: str, low_ok) -> None:
    """Raise ``ValueError`` unless ``cfg.<name>`` is None or a finite ``(low, high)`` with ``bound <= high``."""
    value = getattr(cfg, name)
    if value is None:
        return
    pair = isinstance(value, (tuple, list)) and len(value) == 2
    if not (
        pair
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)
        and low_ok(value[0])
        and value[0] <= value[1]
    ):
        raise ValueError(f"{type(cfg).__name__}.{name} = {value!r}: must be (low, high), finite, {bound} <= high")


class SpotDogSlopeEnv(LocomotionEnv):
    """Batched SpotDog slope-walking env (see the module docstring).

    Args:
        num_envs: Number of parallel envs.
        device: ``"cpu"`` or ``"cuda[:N]"``.
        seed: Seed of the reset randomisation.
        config: A :class:`SpotDogSlopeEnvConfig`; keyword ``overrides`` replace its fields.
        use_cuda_graph: On CUDA, replay the per-step torch work as CUDA graphs.

    Raises:
        ValueError: On ``num_envs <= 0``, an unknown terrain or config field.
    """

    observation_sizes = {"observation": 11}
    observation_fields = {
        "observation": [
            ("attitude_t-2", 3, "roll, pitch, yaw [rad] two control steps ago (yaw relative to the course heading)"),
            ("attitude_t-1", 3, "roll, pitch, yaw [rad] one control step ago"),
            ("attitude_t", 3, "roll, pitch, yaw [rad] now"),
            ("terrain_roll", 1, "rad, heading frame"),
            ("terrain_pitch", 1, "rad, heading frame (uphill ahead < 0)"),
        ]
    }

    def __init__(
        self,
        num_envs: int,
        *,
        device: str = "cpu",
        seed: int = 0,
        config: SpotDogSlopeEnvConfig | None = None,
        use_cuda_graph: bool = True,
        **overrides,
    ):
        cfg = config or SpotDogSlopeEnvConfig()
        for k, v in overrides.items():
            if not hasattr(cfg, k):
                raise ValueError(f"unknown SpotDogSlopeEnv option {k!r}")
            setattr(cfg, k, v)
        cfg.validate()
        if not isinstance(num_envs, int) or isinstance(num_envs, bool) or num_envs <= 0:
            raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
        self.cfg = cfg
        robot = load_robot("spotdog")
        world = BatchedWorld(
            robot,
            num_envs,
            device=device,
            terrain=_make_terrain(cfg),
            sim_dt=cfg.sim_dt,
            substeps=cfg.substeps,
            seed=seed,
        )
        super().__init__(
            world,
            max_episode_steps=max(1, round(cfg.episode_length_s / world.control_dt)),
            action_dim=12,
            action_clip=1.0,
            observation_sizes=self.observation_sizes,
            use_cuda_graph=use_cuda_graph,
        )
        self.robot = robot
        dev, n = self.device, num_envs
        world.set_friction(torch.full((n,), float(cfg.friction), device=dev))
        self.trajectory = TrajectoryGenerator(
            FiveBarGeometry.from_robot(robot), robot.crank_angles_at_zero, _nominal_foot(robot), cfg.trajectory
        ).to(dev)
        self.phase = torch.zeros(n, device=dev)
        """``(N,)`` global trot phase t [cycles]."""
        self._dphase = cfg.trajectory.frequency * world.control_dt
        self.course_heading = float(cfg.slope_heading) if cfg.terrain == "slope" else 0.0
        """Direction of travel [rad] (uphill on a slope, +x on flat ground and the hill)."""
        self._course = torch.tensor([math.cos(self.course_heading), math.sin(self.course_heading)], device=dev)
        self.attitude = torch.zeros(n, 3, 3, device=dev)
        """``(N, 3, 3)`` roll, pitch, yaw [rad] at steps t−2, t−1, t (rows)."""
        self._prev_xy = world.base_pos[:, 0:2].clone()
        self._progress = torch.zeros(n, device=dev)
        self.clamped_fraction = torch.zeros((), device=dev)
        """Fraction of leg targets moved onto the five-bar workspace boundary in the last step."""
        # start facing the course heading: yaw the standing pose about the ground normal (as world.reset does)
        half = torch.full((n,), self.course_heading / 2, device=dev)
        zq = torch.stack([torch.zeros_like(half), torch.zeros_like(half), torch.sin(half), torch.cos(half)], -1)
        g = world.ground_quat
        g_conj = torch.cat([-g[:, 0:3], g[:, 3:4]], dim=-1)
        self._start_quat = quat_mul(g, quat_mul(zq, quat_mul(g_conj, world.init_base_quat)))
        self._fall_tilt = math.radians(cfg.fall_tilt_deg)
        self._h0 = robot.nominal_base_height
        self._noise_half = math.radians(cfg.obs_noise_deg)
        self._noise = torch.zeros(n, 5, device=dev)  # this step's noise: new attitude (3), terrain roll/pitch (2)
        self._attitude_seen = self.attitude.clone()
        """``(N, 3, 3)`` the attitudes as measured (with their noise), the observation's history."""
        self._random = torch.Generator(device=dev).manual_seed(int(seed) + 17)
        self.reset_friction_range = cfg.friction_range
        self.resample_dynamics()

    # ------------------------------------------------------------------ hooks
    def resample_dynamics(self) -> None:
        """Draw every world's added base mass and motor strength anew from their configured ranges (if set)."""
        cfg, n = self.cfg, self.num_envs
        if cfg.added_mass_range is not None:
            self.world.set_added_base_mass(self._uniform(cfg.added_mass_range, n))
        if cfg.motor_strength_range is not None:
            self.world.set_motor_strength(self._uniform(cfg.motor_strength_range, n))

    def _uniform(self, bounds: tuple[float, float], n: int) -> torch.Tensor:
        u = torch.rand(n, generator=self._random, device=self.device)
        return bounds[0] + (bounds[1] - bounds[0]) * u

    def _rng_seeded(self, seed: int) -> None:
        self._random.manual_seed(seed + 17)

    def _draw_random(self) -> None:
        if self._noise_half:
            torch.rand(self._noise.shape, generator=self._random, device=self.device, out=self._noise)
            self._noise.mul_(2 * self._noise_half).sub_(self._noise_half)

    def _apply_action(self, action: torch.Tensor) -> None:
        self.phase.copy_(torch.remainder(self.phase + self._dphase, 1.0))
        joints, clamped = self.trajectory(torch.nan_to_num(action), self.phase)
        joints = torch.where(torch.isfinite(action).all(-1, keepdim=True), joints, torch.nan)  # NaN rows stay NaN
        self.clamped_fraction.copy_(clamped.float().mean())
        self.world.write_targets(joints)

    def _draw_reset_random(self) -> None:
        if self.cfg.friction_range is not None:
            torch.rand(self.num_envs, generator=self._random, device=self.device, out=self._u_friction)
        self.world.reset_uniforms(self.cfg.reset_joint_noise, out=self._u_world)
        self._draw_random()  # the first measurement of a fresh episode has its own noise too

    def _reset_world(self, mask: torch.Tensor) -> None:
        self._write_reset_friction(mask)
        self.world.write_reset_state(
            mask, joint_pos_noise=self.cfg.reset_joint_noise, u_joint=self._u_world[0], base_quat=self._start_quat
        )

    def _on_reset(self, mask: torch.Tensor) -> None:
        self.phase.masked_fill_(mask, 0.0)
        now = self._euler()
        self.attitude.copy_(torch.where(mask[:, None, None], now[:, None, :].expand(-1, 3, -1), self.attitude))
        seen = (now + self._noise[:, 0:3])[:, None, :].expand(-1, 3, -1)
        self._attitude_seen.copy_(torch.where(mask[:, None, None], seen, self._attitude_seen))
        self._prev_xy.copy_(torch.where(mask[:, None], self.world.base_pos[:, 0:2], self._prev_xy))

    def _step_state(self) -> list[torch.Tensor]:
        return super()._step_state() + [self.phase, self.attitude, self._attitude_seen, self._prev_xy, self._progress]

    def _post_physics(self) -> dict[str, torch.Tensor]:
        xy = self.world.base_pos[:, 0:2]
        self._progress.copy_(((xy - self._prev_xy) * self._course).sum(-1))
        self._prev_xy.copy_(xy)
        now = self._euler()
        self.attitude.copy_(torch.cat([self.attitude[:, 1:], now[:, None, :]], dim=1))
        seen = (now + self._noise[:, 0:3])[:, None, :]
        self._attitude_seen.copy_(torch.cat([self._attitude_seen[:, 1:], seen], dim=1))
        return super()._post_physics()

    def _observations(self) -> dict[str, torch.Tensor]:
        gamma, sigma, _ = self.terrain_attitude()
        terrain = torch.stack([gamma, sigma], dim=-1) + self._noise[:, 3:5]
        return {"observation": torch.cat([self._attitude_seen.reshape(self.num_envs, 9), terrain], dim=-1)}

    def reward_terms(self) -> dict[str, torch.Tensor]:
        """The five terms of eq 26, each ``(N,)``, weighted (their sum is the reward)."""
        cfg = self.cfg
        e_r, e_p, e_y, e_h = self.errors()
        return {
            "roll": torch.exp(-cfg.w_roll * e_r**2),
            "pitch": torch.exp(-cfg.w_pitch * e_p**2),
            "yaw": torch.exp(-cfg.w_yaw * e_y**2),
            "height": torch.exp(-cfg.w_height * e_h**2),
            "progress": cfg.forward_weight * self._progress,
        }

    def _reward(self, action: torch.Tensor) -> torch.Tensor:
        return torch.stack(list(self.reward_terms().values()), dim=0).sum(0)

    def _fallen(self) -> torch.Tensor:
        e_r, e_p, _, _ = self.errors()
        return (
            (self.base_height() < self.cfg.fall_height) | (e_r.abs() > self._fall_tilt) | (e_p.abs() > self._fall_tilt)
        )

    def deploy_info(self) -> dict:
        """Named observation fields (slices, units), the course heading and the terrain of this env."""
        fields, start = [], 0
        for name, size, unit in self.observation_fields["observation"]:
            fields.append({"name": name, "start": start, "size": size, "unit": unit})
            start += size
        return {
            "observation_fields": {"observation": fields},
            "env": type(self).__name__,
            "course_heading_rad": self.course_heading,
        }

    # ------------------------------------------------------------------ state helpers
    def _euler(self) -> torch.Tensor:
        rpy = quat_to_euler_xyz(self.world.base_quat)
        yaw = torch.remainder(rpy[:, 2] - self.course_heading + math.pi, 2 * math.pi) - math.pi
        return torch.stack([rpy[:, 0], rpy[:, 1], yaw], dim=-1)

    @property
    def progress(self) -> torch.Tensor:
        """``(N,)`` base displacement along the course direction in the last step [m] (Δx of eq 26)."""
        return self._progress

    def base_height(self) -> torch.Tensor:
        """``(N,)`` base height above the ground directly below [m]."""
        pos = self.world.base_pos
        return pos[:, 2] - self.world.terrain_height(pos[:, 0:2])

    def terrain_attitude(self, probe: float = 0.1) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Terrain roll γ, pitch σ and inclination α [rad], each ``(N,)``, under the base in its heading frame.

        Central differences of the ground height ``probe`` m ahead/behind and left/right of the base.
        """
        n = self.num_envs
        yaw = quat_to_euler_xyz(self.world.base_quat)[:, 2]
        fwd = torch.stack([torch.cos(yaw), torch.sin(yaw)], -1)
        left = torch.stack([-torch.sin(yaw), torch.cos(yaw)], -1)
        xy = self.world.base_pos[:, None, 0:2]
        pts = torch.cat(
            [
                xy + probe * fwd[:, None],
                xy - probe * fwd[:, None],
                xy + probe * left[:, None],
                xy - probe * left[:, None],
            ],
            dim=1,
        )  # (N, 4, 2)
        w = self.world
        h = w.terrain.height_at(
            pts.reshape(-1, 2),
            w.slope_angle.repeat_interleave(4),
            w.slope_heading.repeat_interleave(4),
            heights=w._hfield,
        ).view(n, 4)
        s_fwd, s_left = (h[:, 0] - h[:, 1]) / (2 * probe), (h[:, 2] - h[:, 3]) / (2 * probe)
        alpha = torch.atan(torch.sqrt(s_fwd**2 + s_left**2))
        return torch.atan(s_left), -torch.atan(s_fwd), alpha

    def errors(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(e_R, e_P, e_Y, e_H)`` of eq 26, each ``(N,)`` [rad, rad, rad, m] (module docstring)."""
        gamma, sigma, alpha = self.terrain_attitude()
        now = self.attitude[:, 2]
        return now[:, 0] - gamma, now[:, 1] - sigma, now[:, 2], self.base_height() - self._h0 / torch.cos(alpha)

    def batch_metrics(self, batch) -> dict[str, float]:
        """Mean roll/pitch errors [deg] over a collected batch, read from its observations (noise included)."""
        obs = batch["next", "observation"]
        e_r = torch.rad2deg(obs[..., 6] - obs[..., 9]).abs().mean()
        e_p = torch.rad2deg(obs[..., 7] - obs[..., 10]).abs().mean()
        return {"roll_error_deg": float(e_r), "pitch_error_deg": float(e_p)}


def _nominal_foot(robot) -> tuple[float, float]:
    from ..gait.fivebar import forward_kinematics

    q1, q2 = (torch.tensor([v], dtype=torch.float64) for v in robot.crank_angles_at_zero)
    x, y = forward_kinematics(q1, q2, *robot.fivebar_lengths)
    return float(x), float(y)


def _make_terrain(cfg: SpotDogSlopeEnvConfig) -> Terrain:
    if isinstance(cfg.terrain, Terrain):
        return cfg.terrain
    if cfg.terrain == "flat":
        return Terrain.flat()
    if cfg.terrain == "slope":
        return Terrain.slope(cfg.slope_deg, cfg.slope_heading)
    if cfg.terrain == "hill":
        if isinstance(cfg.slope_deg, tuple):
            raise ValueError("the hill course takes one slope_deg, not one per world")
        return Terrain.hill(slope_deg=cfg.slope_deg)
    raise ValueError(f"unknown terrain {cfg.terrain!r}; expected one of {_TERRAINS} or a Terrain")
