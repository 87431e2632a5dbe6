"""``TrotEnv``: the 12-DoF trot quadruped as a batched TorchRL environment (velocity tracking).

Action: 12 scaled joint-position offsets, ``target = default_pose + action_scale * action`` [rad],
tracked by the robot's joint PD servos (Kp = 20 N·m/rad, Kd = 0.5 N·m·s/rad) at the 100 Hz control
rate (``sim_dt`` 5 ms × 2 substeps).

Observation groups (flat float32, sizes in brackets):

* ``"policy"`` [45] — what the real robot senses:
  ``[0:3]`` base angular velocity, base frame [rad/s];
  ``[3:6]`` projected gravity (unit vector, base frame);
  ``[6:9]`` velocity command (v_x [m/s], v_y [m/s], ω_z [rad/s]) in the heading frame;
  ``[9:21]`` joint angles minus the default pose [rad];
  ``[21:33]`` joint velocities [rad/s];
  ``[33:45]`` previous action.
* ``"privileged"`` [22] — what only the simulator knows (for a teacher or critic):
  ``[0:1]`` ground friction coefficient; ``[1:13]`` foot contact forces (4 × xyz, world frame) [N];
  ``[13:16]`` base linear velocity, base frame [m/s]; ``[16:17]`` base height above the ground [m];
  ``[17:21]`` foot slip speed (horizontal speed of each foot while in contact) [m/s];
  ``[21:22]`` episode progress in [0, 1].

Reward (a simple velocity-tracking reward; the paper's gait-conditioned ``r_task·exp(r_aux)`` is
:class:`~wlocomotion.envs.GaitTrotEnv`'s), per step:
``exp(-|v_xy - v_cmd|² / 0.25) + 0.5 exp(-(ω_z - ω_cmd)² / 0.25) - 2 v_z² - 0.05 |ω_xy|²
- 0.01 |a - a_prev|²``.

Termination (fall): base height above the ground below ``fall_height`` or tilt beyond
``fall_tilt_deg``. Truncation: ``episode_length_s`` elapsed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch

from ..robots import load_robot
from ..sim import BatchedWorld, Terrain
from ..sim.contact import contact_model
from ..sim.kinematics import quat_rotate_inv
from .config_checks import check_fields
from .locomotion import LocomotionEnv

__all__ = ["TrotEnv", "TrotEnvConfig"]

_TERRAINS = ("flat", "slope", "rough")


@dataclass
class TrotEnvConfig:
    """Options of :class:`TrotEnv` (SI units)."""

    robot: str = "trot12"
    """Robot folder name of :data:`wlocomotion.assets.ROBOTS_DIR`."""
    terrain: str | Terrain = "flat"
    """``"flat"``, ``"slope"`` (uses ``slope_deg``), ``"rough"`` or a :class:`~wlocomotion.sim.Terrain`."""
    slope_deg: float = 9.0
    """Slope angle [deg] when ``terrain == "slope"``."""
    friction: float = 1.0
    """Foot/ground friction coefficient of every env at start."""
    sim_dt: float = 0.005
    """Physics step [s]."""
    substeps: int = 2
    """Physics steps per control step (100 Hz control with the defaults)."""
    contact: str | None = None
    """MuJoCo-Warp solver and foot–ground contact settings: a preset name of
    :data:`~wlocomotion.sim.contact.CONTACT_PRESETS` (``"pyramidal"``, ``"elliptic"`` or one added with
    :func:`~wlocomotion.sim.contact.add_preset`); :func:`~wlocomotion.sim.contact.default_contact` when ``None``."""
    action_scale: float = 0.25
    """Joint-target offset per unit action [rad]."""
    action_clip: float = 4.0
    """Actions are clipped to ±this."""
    episode_length_s: float = 20.0
    """Episode time-out [s]."""
    command_ranges: dict = field(default_factory=lambda: {"vx": (-1.0, 1.0), "vy": (-0.5, 0.5), "wz": (-1.0, 1.0)})
    """Uniform sampling ranges of the velocity command at reset: v_x, v_y [m/s], ω_z [rad/s]."""
    reset_joint_noise: float = 0.1
    """Half-width of the uniform joint-angle randomisation at reset [rad]."""
    reset_yaw_range: float = math.pi
    """Half-width of the uniform base-yaw randomisation at reset [rad]."""
    fall_height: float = 0.12
    """Base height above the ground below which the robot has fallen [m]."""
    fall_tilt_deg: float = 60.0
    """Tilt (angle between base z and world z) beyond which the robot has fallen [deg]."""

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        """Raise ``ValueError`` naming a numeric field out of range (NaN and ±Inf included)."""
        check_fields(
            self,
            positive=("sim_dt", "substeps", "action_scale", "action_clip", "episode_length_s", "fall_tilt_deg"),
            non_negative=("friction", "reset_joint_noise", "reset_yaw_range", "fall_height"),
            finite=("slope_deg",),
        )
        if self.contact is not None:
            if not isinstance(self.contact, str):
                raise ValueError(f"TrotEnvConfig.contact must be a contact preset name, got {self.contact!r}")
            contact_model(self.contact)  # an unknown preset fails here, before anything is built


class TrotEnv(LocomotionEnv):
    observation_sizes = {"policy": 45, "privileged": 22}
    """Flat observation groups and their sizes (subclasses with other layouts override this)."""
    config_class = TrotEnvConfig
    """Config dataclass used when no ``config`` is given."""
    observation_fields = {
        "policy": [
            ("base_ang_vel", 3, "rad/s, base frame"),
            ("projected_gravity", 3, "unit vector, base frame"),
            ("command_vel", 3, "v_x m/s, v_y m/s, w_z rad/s; heading frame"),
            ("joint_pos_rel", 12, "rad, joint angle minus default_joint_pos, joint order"),
            ("joint_vel", 12, "rad/s, joint order"),
            ("last_action", 12, "previous action (unscaled)"),
        ],
        "privileged": [
            ("friction", 1, "ground friction coefficient"),
            ("foot_contact_force", 12, "N, world frame, 4 feet x xyz"),
            ("base_lin_vel", 3, "m/s, base frame"),
            ("base_height", 1, "m above the ground"),
            ("foot_slip", 4, "m/s, horizontal foot speed while in contact"),
            ("episode_progress", 1, "fraction of the time-out elapsed"),
        ],
    }
    """Named fields of each observation group in order: ``(name, size, unit)`` (exported to deploy.json)."""
    command_slice = slice(6, 9)
    """Where (v_x, v_y, ω_z) of the command sit in ``"policy"``."""
    gyro_slice = slice(0, 3)
    """Where the base angular velocity sits in ``"policy"``."""

    """Batched velocity-tracking env of the 12-DoF trot robot.

    Args:
        num_envs: Number of parallel envs (one simulated world each).
        device: ``"cpu"`` or ``"cuda[:N]"``.
        seed: Seed of the reset randomisation and the command sampler.
        config: A :class:`TrotEnvConfig`; keyword ``overrides`` replace its fields.
        use_cuda_graph: On CUDA, replay the per-step observation/reward work as CUDA graphs.
        **overrides: Field values of :class:`TrotEnvConfig`, e.g. ``terrain="slope"``.

    Raises:
        ValueError: On ``num_envs <= 0``, an unknown device, terrain or config field.
    """

    def __init__(
        self,
        num_envs: int,
        *,
        device: str = "cpu",
        seed: int = 0,
        config: TrotEnvConfig | None = None,
        use_cuda_graph: bool = True,
        **overrides,
    ):
        cfg = config or self.config_class()
        for k, v in overrides.items():
            if not hasattr(cfg, k):
                raise ValueError(f"unknown TrotEnv option {k!r}")
            setattr(cfg, k, v)
        cfg.validate()
        if not isinstance(num_envs, int) or isinstance(num_envs, bool) or num_envs <= 0:
            raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
        self.cfg = cfg
        robot = load_robot(cfg.robot)
        world = BatchedWorld(
            robot,
            num_envs,
            device=device,
            terrain=_make_terrain(cfg),
            sim_dt=cfg.sim_dt,
            substeps=cfg.substeps,
            seed=seed,
            contact=cfg.contact,
        )
        super().__init__(
            world,
            max_episode_steps=max(1, round(cfg.episode_length_s / world.control_dt)),
            action_dim=robot.num_joints,
            action_clip=cfg.action_clip,
            observation_sizes=self.observation_sizes,
            use_cuda_graph=use_cuda_graph,
        )
        self.robot = robot
        dev = self.device
        self._cos_tilt = math.cos(math.radians(cfg.fall_tilt_deg))
        self._cmd_generator = torch.Generator(device=dev).manual_seed(seed + 1)
        world.set_friction(torch.full((num_envs,), float(cfg.friction), device=dev))
        self._init_task()

    def _init_task(self) -> None:
        """Allocate the task state (commands, ...) — every tensor the step reads is updated in place."""
        dev, cfg = self.device, self.cfg
        self._cmd_low = torch.tensor([cfg.command_ranges[k][0] for k in ("vx", "vy", "wz")], device=dev)
        self._cmd_high = torch.tensor([cfg.command_ranges[k][1] for k in ("vx", "vy", "wz")], device=dev)
        self.commands = torch.zeros(self.num_envs, 3, device=dev)
        """``(N, 3)`` velocity command (v_x, v_y [m/s], ω_z [rad/s]) in the heading frame."""
        self._u_command = torch.zeros(self.num_envs, 3, device=dev)  # a reset's U(0, 1) numbers for the command

    # ------------------------------------------------------------------ hooks
    def _apply_action(self, action: torch.Tensor) -> None:
        self.world.write_targets(self.world.default_joint_pos + self.cfg.action_scale * action)

    def _draw_reset_random(self) -> None:
        self.world.reset_uniforms(self.cfg.reset_joint_noise, self.cfg.reset_yaw_range, out=self._u_world)
        torch.rand(self._u_command.shape, generator=self._cmd_generator, device=self.device, out=self._u_command)

    def _reset_world(self, mask: torch.Tensor) -> None:
        u_joint, u_yaw = self._u_world
        cfg = self.cfg
        self.world.write_reset_state(
            mask, joint_pos_noise=cfg.reset_joint_noise, u_joint=u_joint, yaw_range=cfg.reset_yaw_range, u_yaw=u_yaw
        )

    def _on_reset(self, mask: torch.Tensor) -> None:
        sample = self._cmd_low + self._u_command * (self._cmd_high - self._cmd_low)
        self.commands.copy_(torch.where(mask[:, None], sample, self.commands))

    def _rng_seeded(self, seed: int) -> None:
        self._cmd_generator.manual_seed(seed + 1)

    def _heading_velocity(self) -> torch.Tensor:
        """``(N, 3)`` base-origin velocity in the yaw-aligned heading frame [m/s]."""
        q = self.world.base_quat
        yaw = torch.atan2(2 * (q[:, 3] * q[:, 2] + q[:, 0] * q[:, 1]), 1 - 2 * (q[:, 1] ** 2 + q[:, 2] ** 2))
        v = self.world.base_lin_vel
        c, s = torch.cos(yaw), torch.sin(yaw)
        return torch.stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1], v[:, 2]], dim=-1)

    def _base_height(self) -> torch.Tensor:
        pos = self.world.base_pos
        return pos[:, 2] - self.world.terrain_height(pos[:, 0:2])

    def _observations(self) -> dict[str, torch.Tensor]:
        w = self.world
        policy = torch.cat(
            [
                w.base_ang_vel,
                w.projected_gravity,
                self.commands,
                w.joint_pos - w.default_joint_pos,
                w.joint_vel,
                self.last_action,
            ],
            dim=-1,
        )
        return {"policy": policy, "privileged": self._privileged()}

    def deploy_info(self) -> dict:
        """What a runtime needs to rebuild the observation: each group's named fields with slices and units."""
        fields = {}
        for key, items in self.observation_fields.items():
            start, out = 0, []
            for name, size, unit in items:
                out.append({"name": name, "start": start, "size": size, "unit": unit})
                start += size
            if start != self.observation_sizes[key]:
                raise AssertionError(
                    f"observation_fields[{key!r}] covers {start} of {self.observation_sizes[key]} entries"
                )
            fields[key] = out
        return {"observation_fields": fields, "env": type(self).__name__}

    def _privileged(self) -> torch.Tensor:
        w = self.world
        slip = torch.linalg.vector_norm(w.foot_vel[..., 0:2], dim=-1) * w.foot_contact
        return torch.cat(
            [
                w.friction[:, None],
                w.foot_contact_force.reshape(self.num_envs, -1),
                quat_rotate_inv(w.base_quat, w.base_lin_vel),
                self._base_height()[:, None],
                slip,
                (self.episode_step.float() / self.max_episode_steps)[:, None],
            ],
            dim=-1,
        )

    def _reward(self, action: torch.Tensor) -> torch.Tensor:
        v = self._heading_velocity()
        ang = self.world.base_ang_vel
        lin_err = ((v[:, 0:2] - self.commands[:, 0:2]) ** 2).sum(-1)
        yaw_err = (ang[:, 2] - self.commands[:, 2]) ** 2
        return (
            torch.exp(-lin_err / 0.25)
            + 0.5 * torch.exp(-yaw_err / 0.25)
            - 2.0 * v[:, 2] ** 2
            - 0.05 * (ang[:, 0:2] ** 2).sum(-1)
            - 0.01 * ((action - self.last_action) ** 2).sum(-1)
        )

    def batch_metrics(self, batch) -> dict[str, float]:
        """Training metrics of a collected ``(N, T)`` batch: mean planar velocity-tracking error [m/s]
        (base-frame velocity vs the heading-frame command; equal up to the small roll/pitch) and
        mean yaw-rate error [rad/s]."""
        nxt = batch["next"]
        cmd = nxt["policy"][..., self.command_slice]
        wz = nxt["policy"][..., self.gyro_slice][..., 2]
        return {
            "lin_vel_error": float(self._lin_vel_error(nxt).mean()),
            "yaw_rate_error": float((wz - cmd[..., 2]).abs().mean()),
        }

    def _lin_vel_error(self, nxt) -> torch.Tensor:
        """``(N, T)`` planar velocity-tracking error [m/s] of the ``"next"`` part of a batch."""
        cmd = nxt["policy"][..., self.command_slice]
        return torch.linalg.vector_norm(nxt["privileged"][..., 13:15] - cmd[..., 0:2], dim=-1)

    def _fallen(self) -> torch.Tensor:
        tilted = -self.world.projected_gravity[:, 2] < self._cos_tilt
        return (self._base_height() < self.cfg.fall_height) | tilted


def _make_terrain(cfg: TrotEnvConfig) -> Terrain:
    if isinstance(cfg.terrain, Terrain):
        return cfg.terrain
    if cfg.terrain == "flat":
        return Terrain.flat()
    if cfg.terrain == "slope":
        return Terrain.slope(cfg.slope_deg)
    if cfg.terrain == "rough":
        return Terrain.rough()
    raise ValueError(f"unknown terrain {cfg.terrain!r}; expected one of {_TERRAINS} or a Terrain")
