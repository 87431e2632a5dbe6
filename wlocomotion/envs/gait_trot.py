"""``GaitTrotEnv``: the paper's execution layer task on the 12-DoF robot (docs/design.md).

The robot follows a CPG gait clock (Table 1 offsets, trot by default) and a 6-entry command
(Table 2: v_x, v_y, ω_z, f, h_com, h_foot), actuated by the joint PD servos at 100 Hz.

Observation groups (flat float32, sizes in brackets):

* ``"policy"`` [57]:
  ``[0:37]`` the paper's state s_t —
  ``[0:12]`` joint angles minus the default pose [rad], ``[12:24]`` joint velocities [rad/s],
  ``[24:27]`` base angular velocity, base frame [rad/s], ``[27:30]`` gravity direction, base frame,
  ``[30:33]`` velocity command (v_x, v_y [m/s], ω_z [rad/s]), ``[33:37]`` control parameters
  c_t = (f [Hz], h_com [m], h_foot [m], global gait phase t [cycles]);
  ``[37:45]`` gait clock: sin(2π φ_leg) then cos(2π φ_leg) for LF, RF, LH, RH (the phase alone
  wraps from 1 to 0; the clock lets the policy see it continuously);
  ``[45:57]`` previous action.
* ``"privileged"`` [22]: as :class:`~wlocomotion.envs.TrotEnv` (friction, foot contact forces,
  base linear velocity, base height, foot slip speed, episode progress).

Observation noise: uniform noise of ``obs_noise`` × the per-slice scale below is added to
``"policy"`` (not to ``"privileged"``).

Reward: ``r_total = r_task · exp(r_aux)`` (:func:`wlocomotion.envs.rewards.compose`), terms and weights in
``GaitTrotEnvConfig.reward_weights``:

* task (positive): ``lin_vel`` exp(−‖v_xy − v_cmd‖²/σ_t), ``ang_vel`` exp(−(ω_z − ω_cmd)²/σ_t) with
  σ_t = ``tracking_sigma`` (0.25 by default, legged_gym's value),
  ``gait`` mean over feet of C·exp(−‖v_foot‖²/0.25) + (1 − C)·exp(−‖F_foot‖²/(50 N)²) — feet still
  while the schedule says stance, unloaded while it says swing (C the smooth schedule),
  ``height`` exp(−(h − h_nominal − h_com)² / 0.01 m²) (h the base height above the ground; the
  paper gives no formula. With 0.001 m² a teacher that walked 6 cm above the commanded height
  earned 0.03 of the term and had no gradient towards it, so it ignored h_com: a 10 cm kernel
  keeps the slope at such errors);
* aux (penalties): ``lin_vel_z`` v_z², ``ang_vel_xy`` ‖ω_xy‖², ``orientation`` ‖g_xy‖²,
  ``action_rate`` ‖a − a_prev‖², ``torque`` ‖τ‖² (PD torque estimate) [N²m²],
  ``swing_height`` Σ(1 − C)(z_foot − z_target(φ))² with a half-sine swing profile of height h_foot,
  ``foot_placement`` Σ‖p_foot − p_cmd‖ · I(touchdown): the single foot-placement penalty, charged
  only at the first contact of a stance, with the Raibert target p_cmd = nominal foot position +
  v_cmd · T_stance / 2 in the heading frame (T_stance = 0.5 / f);
  ``foot_slip`` Σ_feet I(contact) · v_slip² [m²/s²], the squared slip speed of each planted foot's contact
  point (``BatchedWorld.foot_slip_speed``, rolling excluded). Not in the paper: weight 0 by default, and a
  saved config without it runs with 0.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Literal

import torch

from ..gait import GAIT_OFFSETS, GaitClock, contact_schedule, discrete_contact_schedule
from ..gait.contact import DEFAULT_SIGMA
from .commands import TABLE2_RANGES, CommandConfig, CommandSampler, robot_height_range
from .rewards import compose, foot_placement_error, squared_norm, touchdown, tracking_ang_vel, tracking_lin_vel
from .trot import TrotEnv, TrotEnvConfig

__all__ = ["GaitTrotEnv", "GaitTrotEnvConfig", "DEFAULT_REWARD_WEIGHTS", "PAPER_STATE_DIM", "default_commands"]

PAPER_STATE_DIM = 37
"""Size of the paper's state s_t (the first 37 entries of ``"policy"``)."""

ICE_MU = 0.1
"""Friction below which :meth:`GaitTrotEnv.batch_metrics` counts a sample as ice (Table 4's ice: μ = 0.05)."""

DEFAULT_REWARD_WEIGHTS = {
    # task terms (r_task)
    "lin_vel": 1.0,
    "ang_vel": 0.5,
    "gait": 0.5,
    "height": 0.5,
    # penalties (r_aux = -sum)
    "lin_vel_z": 0.5,
    "ang_vel_xy": 0.02,
    "orientation": 2.0,
    "action_rate": 0.005,
    "torque": 1e-4,
    "swing_height": 10.0,
    "foot_placement": 0.5,
    "foot_slip": 0.0,
}
"""Weights of the reward terms (names as logged)."""

_OPTIONAL_TERMS = ("foot_slip",)
"""Terms beyond the paper's, off by default: a ``reward_weights`` without them (an older config) gets their default."""

_NOISE_SCALE = [0.01] * 12 + [1.5] * 12 + [0.2] * 3 + [0.05] * 3 + [0.0] * 7 + [0.0] * 8 + [0.0] * 12
"""Per-entry noise half-width of ``"policy"`` at ``obs_noise = 1`` (joint pos [rad], joint vel
[rad/s], gyro [rad/s], gravity; commands, clock and previous action are exact)."""


def default_commands() -> CommandConfig:
    """The training default: v_x in [-1, 2], v_y in [-0.5, 0.5], ω_z in Table 2's range; f, h_com, h_foot fixed."""
    return CommandConfig(
        ranges={**TABLE2_RANGES, "vx": (-1.0, 2.0), "vy": (-0.5, 0.5)},
        active=("vx", "vy", "wz"),
        fixed={"vx": 0.0, "vy": 0.0, "wz": 0.0, "f": 2.5, "h_com": 0.0, "h_foot": 0.08},
    )


@dataclass
class GaitTrotEnvConfig(TrotEnvConfig):
    """Options of :class:`GaitTrotEnv` (adds the gait, commands and reward to :class:`TrotEnvConfig`)."""

    gait: str = "trot"
    """Gait of the clock, a key of :data:`~wlocomotion.gait.GAIT_OFFSETS`."""
    schedule: str = "smooth"
    """Desired-contact schedule of the gait reward: ``"smooth"`` (the paper's tanh C_foot) or
    ``"discrete"`` (0/1, the baseline of the paper's gait-similarity comparison)."""
    sigma: float = DEFAULT_SIGMA
    """Transition width of the smooth contact schedule [cycles]."""
    commands: CommandConfig = field(default_factory=default_commands)
    """Command sampling (Table 2 ranges; by default v_x, v_y, ω_z are sampled, f/h_com/h_foot fixed)."""
    reward_weights: dict = field(default_factory=lambda: dict(DEFAULT_REWARD_WEIGHTS))
    """Weight of each reward term."""
    tracking_sigma: float = 0.25
    """Width σ_t of the velocity-tracking kernels exp(−err² / σ_t) [m²/s² for ``lin_vel``, rad²/s² for
    ``ang_vel``]. Smaller is steeper near the command: at 0.25 a 0.1 m/s shortfall costs 4 % of ``lin_vel``."""
    obs_noise: float = 0.0
    """Scale of the uniform observation noise on ``"policy"`` (1.0 = the documented per-slice scale)."""
    friction_range: tuple[float, float] | None = None
    """If set, each env's friction is drawn from this range at each of its resets (the ``friction`` field
    is then only the value before the first reset), as ``friction_distribution`` says."""
    friction_distribution: Literal["uniform", "log_uniform"] = "uniform"
    """How ``friction_range`` is sampled: ``"uniform"``, or ``"log_uniform"`` (needs low > 0; each factor of
    friction gets an equal share: on (0.05, 1) 23 % of the resets land below 0.1, against 5 % uniformly)."""
    history_length: int = 0
    """If > 0, add ``"history"`` ``(N, L, 37)``: the last L paper states s_t (noisy, as in ``"policy"``,
    oldest first), ``"history_mask"`` ``(N, L)`` (True where recorded in the current episode) and
    ``"command"`` ``(N, 3)`` (v_x, v_y, ω_z) — the decision layer's inputs (paper: L = 50) — and
    ``"foot_slip"`` ``(N, 4)`` [m/s], each foot's slip speed after the step (``BatchedWorld.foot_slip_speed``):
    the source of the estimator's slide label (:func:`wlocomotion.training.estimation.future_slide`)."""


class GaitTrotEnv(TrotEnv):
    """The paper's gait-conditioned velocity-tracking task (see the module docstring).

    Args:
        num_envs: Number of parallel envs.
        device: ``"cpu"`` or ``"cuda[:N]"``.
        seed: Seed of resets, commands and noise.
        config: A :class:`GaitTrotEnvConfig`; keyword ``overrides`` replace its fields.
    """

    observation_sizes = {"policy": 57, "privileged": 22}
    observation_fields = {
        "policy": [
            ("joint_pos_rel", 12, "rad, joint angle minus default_joint_pos, joint order"),
            ("joint_vel", 12, "rad/s, joint order"),
            ("base_ang_vel", 3, "rad/s, base frame"),
            ("projected_gravity", 3, "unit vector, base frame"),
            ("command_vel", 3, "v_x m/s, v_y m/s, w_z rad/s; heading frame"),
            ("gait_params", 3, "f Hz, h_com m, h_foot m"),
            ("gait_phase", 1, "global phase t, cycles in [0, 1)"),
            ("gait_clock", 8, "sin(2 pi phi_leg) for LF RF LH RH, then cos(2 pi phi_leg)"),
            ("last_action", 12, "previous action (unscaled)"),
        ],
        "privileged": TrotEnv.observation_fields["privileged"],
    }
    config_class = GaitTrotEnvConfig
    command_slice = slice(30, 33)
    gyro_slice = slice(24, 27)

    def _init_task(self) -> None:
        cfg, dev, n, robot = self.cfg, self.device, self.num_envs, self.robot
        if cfg.schedule not in ("smooth", "discrete"):
            raise ValueError(f"schedule must be 'smooth' or 'discrete', got {cfg.schedule!r}")
        if cfg.gait not in GAIT_OFFSETS:
            raise ValueError(f"unknown gait {cfg.gait!r}; expected one of {sorted(GAIT_OFFSETS)}")
        self._weights = {**{k: DEFAULT_REWARD_WEIGHTS[k] for k in _OPTIONAL_TERMS}, **cfg.reward_weights}
        missing = set(DEFAULT_REWARD_WEIGHTS) - set(self._weights)
        if missing:
            raise ValueError(f"reward_weights lacks {sorted(missing)}")
        if not cfg.tracking_sigma > 0:
            raise ValueError(f"tracking_sigma must be > 0, got {cfg.tracking_sigma}")
        leg = 0.213 + 0.213  # thigh + calf of trot12 [m]
        h_com = robot_height_range(robot.nominal_base_height, leg, cfg.commands.ranges["h_com"])
        cmd = dataclasses.replace(cfg.commands, ranges={**cfg.commands.ranges, "h_com": h_com})
        self.command_sampler = CommandSampler(n, cmd, control_dt=self.world.control_dt, generator=self._cmd_generator)
        self.commands = self.command_sampler.commands  # (N, 6): vx, vy, wz, f, h_com, h_foot
        self.clock = GaitClock(n, update_rate=1.0 / self.world.control_dt, device=dev)
        self.theta = torch.tensor(GAIT_OFFSETS[cfg.gait], device=dev)
        self._prev_contact = torch.zeros(n, robot.num_feet, dtype=torch.bool, device=dev)
        self._noise_scale = torch.tensor(_NOISE_SCALE, device=dev) * cfg.obs_noise
        self._cmd_uniform = torch.zeros(n, 6, device=dev)  # this step's random numbers (see _draw_random)
        self._noise_uniform = torch.zeros(n, self.observation_sizes["policy"], device=dev)
        self._u_command = torch.zeros(n, 6, device=dev)  # a reset's numbers (see _draw_reset_random)
        self.reset_friction_range = cfg.friction_range
        if cfg.friction_distribution not in ("uniform", "log_uniform"):
            raise ValueError(
                f"friction_distribution must be 'uniform' or 'log_uniform', got {cfg.friction_distribution!r}"
            )
        self.reset_friction_log = cfg.friction_distribution == "log_uniform"
        if cfg.friction_range is not None:
            lo, hi = cfg.friction_range
            if not 0.0 <= lo <= hi:
                raise ValueError(f"friction_range must satisfy 0 <= low <= high, got {cfg.friction_range}")
            if self.reset_friction_log and lo <= 0.0:
                raise ValueError(f"a log_uniform friction_range needs low > 0, got {cfg.friction_range}")
        self._friction_generator = torch.Generator(device=dev).manual_seed(int(self._cmd_generator.initial_seed()) + 11)
        if cfg.history_length < 0:
            raise ValueError(f"history_length must be >= 0, got {cfg.history_length}")
        L = int(cfg.history_length)
        self._history = torch.zeros(n, L, PAPER_STATE_DIM, device=dev)
        self._history_count = torch.zeros(n, dtype=torch.long, device=dev)
        self._history_index = torch.arange(L, device=dev)
        if L:
            from torchrl.data import Categorical, Unbounded

            self.observation_spec["history"] = Unbounded(shape=(n, L, PAPER_STATE_DIM), dtype=torch.float32, device=dev)
            self.observation_spec["history_mask"] = Categorical(2, shape=(n, L), dtype=torch.bool, device=dev)
            self.observation_spec["command"] = Unbounded(shape=(n, 3), dtype=torch.float32, device=dev)
            self.observation_spec["foot_slip"] = Unbounded(shape=(n, robot.num_feet), dtype=torch.float32, device=dev)
        self._noise_generator = torch.Generator(device=dev).manual_seed(int(self._cmd_generator.initial_seed()) + 7)
        self._kp, self._kd = robot.kp, robot.kd
        # nominal foot positions relative to the base, heading frame, from the standing pose
        rel = self.world.foot_pos - self.world.base_pos[:, None, :]
        self._nominal_foot_xy = rel[0, :, 0:2].clone()
        self._terms = list(DEFAULT_REWARD_WEIGHTS)
        self._term_sum = torch.zeros(len(self._terms), device=dev)
        self._term_count = torch.zeros((), device=dev)

    # ------------------------------------------------------------------ hooks
    def paper_state(self) -> torch.Tensor:
        """``(N, 37)`` the paper's state s_t (``"policy"[:, 0:37]``, observation noise included)."""
        w = self.world
        c_t = torch.cat([self.commands[:, 3:6], self.clock.t[:, None]], dim=-1)
        s = torch.cat(
            [
                w.joint_pos - w.default_joint_pos,
                w.joint_vel,
                w.base_ang_vel,
                w.projected_gravity,
                self.commands[:, 0:3],
                c_t,
            ],
            dim=-1,
        )
        if self.cfg.obs_noise:
            s = s + (self._noise_uniform[:, 0:PAPER_STATE_DIM] * 2 - 1) * self._noise_scale[0:PAPER_STATE_DIM]
        return s

    def _push_history(self, rows: torch.Tensor | None = None) -> None:
        """Append the current s_t to the history (of every env, or restart it for the ``rows`` being reset)."""
        if not self.cfg.history_length:
            return
        s = self.paper_state()
        shifted = torch.cat([self._history[:, 1:], s[:, None]], dim=1)
        if rows is None:
            self._history.copy_(shifted)
            self._history_count.copy_((self._history_count + 1).clamp(max=self.cfg.history_length))
        else:
            restarted = torch.zeros_like(self._history)
            restarted[:, -1] = s
            self._history.copy_(torch.where(rows[:, None, None], restarted, self._history))
            self._history_count.copy_(torch.where(rows, 1, self._history_count))

    def _post_physics(self) -> dict[str, torch.Tensor]:
        self._push_history()
        return super()._post_physics()

    def _draw_reset_random(self) -> None:
        cfg, dev = self.cfg, self.device
        self.world.reset_uniforms(cfg.reset_joint_noise, cfg.reset_yaw_range, out=self._u_world)
        torch.rand(self._u_command.shape, generator=self._cmd_generator, device=dev, out=self._u_command)
        if cfg.friction_range is not None:
            torch.rand(self.num_envs, generator=self._friction_generator, device=dev, out=self._u_friction)

    def _reset_world(self, mask: torch.Tensor) -> None:
        super()._reset_world(mask)
        self._write_reset_friction(mask)

    def _on_reset(self, mask: torch.Tensor) -> None:
        self.command_sampler.resample(mask, self._u_command)
        self.clock.reset(mask)
        self._prev_contact.masked_fill_(mask[:, None], True)  # a reset robot stands: no touchdown at step 1
        self._push_history(rows=mask)

    def _step_state(self) -> list[torch.Tensor]:
        return super()._step_state() + [
            self.clock.t,
            self.commands,
            self.command_sampler.steps_since,
            self._prev_contact,
            self._term_sum,
            self._term_count,
            self._history,
            self._history_count,
        ]

    def _rng_seeded(self, seed: int) -> None:
        self._cmd_generator.manual_seed(seed + 1)
        self._noise_generator.manual_seed(seed + 8)
        self._friction_generator.manual_seed(seed + 11)

    def _draw_random(self) -> None:
        torch.rand(self._cmd_uniform.shape, generator=self._cmd_generator, device=self.device, out=self._cmd_uniform)
        if self.cfg.obs_noise:
            torch.rand(
                self._noise_uniform.shape, generator=self._noise_generator, device=self.device, out=self._noise_uniform
            )

    def _apply_action(self, action: torch.Tensor) -> None:
        super()._apply_action(action)
        self.clock.step(self.commands[:, 3])
        self.command_sampler.step(self._cmd_uniform)

    def deploy_info(self) -> dict:
        """:meth:`TrotEnv.deploy_info` plus the gait clock (offsets, legs, update rate) a runtime must run."""
        info = super().deploy_info()
        info["gait"] = {
            "name": self.cfg.gait,
            "theta_rad": list(GAIT_OFFSETS[self.cfg.gait]),
            "legs": ["LF", "RF", "LH", "RH"],
            "update_rate_hz": 1.0 / self.world.control_dt,
            "phase_update": "t <- (t + f / update_rate_hz) mod 1; phi_leg = (t + delta_leg / 2pi) mod 1, "
            "delta = (0, theta_1, theta_2, theta_3)",
            "sigma": self.cfg.sigma,
        }
        info["command_fixed"] = {k: v for k, v in self.cfg.commands.fixed.items() if k not in self.cfg.commands.active}
        return info

    def leg_phases(self) -> torch.Tensor:
        """``(N, 4)`` current leg phases in [0, 1)."""
        return self.clock.phases(self.theta)

    def desired_contact(self) -> torch.Tensor:
        """``(N, 4)`` smooth desired contact state C_foot in [0, 1]."""
        if self.cfg.schedule == "discrete":
            return discrete_contact_schedule(self.leg_phases())
        return contact_schedule(self.leg_phases(), self.cfg.sigma)

    def _observations(self) -> dict[str, torch.Tensor]:
        w = self.world
        phases = self.leg_phases()
        c_t = torch.cat([self.commands[:, 3:6], self.clock.t[:, None]], dim=-1)
        clock = torch.cat([torch.sin(2 * math.pi * phases), torch.cos(2 * math.pi * phases)], dim=-1)
        policy = torch.cat(
            [
                w.joint_pos - w.default_joint_pos,
                w.joint_vel,
                w.base_ang_vel,
                w.projected_gravity,
                self.commands[:, 0:3],
                c_t,
                clock,
                self.last_action,
            ],
            dim=-1,
        )
        if self.cfg.obs_noise:
            policy = policy + (self._noise_uniform * 2 - 1) * self._noise_scale
        out = {"policy": policy, "privileged": self._privileged()}
        if self.cfg.history_length:
            out["history"] = self._history.clone()
            out["history_mask"] = self._history_index[None, :] >= self.cfg.history_length - self._history_count[:, None]
            out["command"] = self.commands[:, 0:3].clone()
            out["foot_slip"] = w.foot_slip_speed.clone()
        return out

    def reward_terms(self, action: torch.Tensor) -> tuple[dict, dict]:
        """The task terms and penalty magnitudes ``(N,)`` of the current state (see module docstring).

        Pure: reads the touchdown state of the previous step but does not advance it.
        """
        w, cmd = self.world, self.commands
        v = self._heading_velocity()
        ang = w.base_ang_vel
        contact = w.foot_contact
        c = self.desired_contact()
        foot_speed2 = (w.foot_vel**2).sum(-1)
        force2 = (w.foot_contact_force**2).sum(-1)
        gait = (c * torch.exp(-foot_speed2 / 0.25) + (1 - c) * torch.exp(-force2 / 2500.0)).mean(-1)
        height_err = self._base_height() - self.robot.nominal_base_height - cmd[:, 4]
        task = {
            "lin_vel": tracking_lin_vel(v[:, 0:2], cmd[:, 0:2], self.cfg.tracking_sigma),
            "ang_vel": tracking_ang_vel(ang[:, 2], cmd[:, 2], self.cfg.tracking_sigma),
            "gait": gait,
            "height": torch.exp(-(height_err**2) / 1e-2),
        }
        # swing profile: half sine of height h_foot over the swing half (phase 0.5 .. 1)
        phases = self.leg_phases()
        swing = torch.clamp((phases - 0.5) / 0.5, 0.0, 1.0)
        z_target = self.robot.foot_radius + cmd[:, 5:6] * torch.sin(math.pi * swing)
        foot_z = w.foot_pos[..., 2] - self._terrain_under_feet()
        # Raibert touchdown target in the heading frame
        yaw_c, yaw_s = self._yaw_cos_sin()
        rel = w.foot_pos[..., 0:2] - w.base_pos[:, None, 0:2]
        rel_h = torch.stack(
            [
                yaw_c[:, None] * rel[..., 0] + yaw_s[:, None] * rel[..., 1],
                -yaw_s[:, None] * rel[..., 0] + yaw_c[:, None] * rel[..., 1],
            ],
            dim=-1,
        )
        stance_time = 0.5 / cmd[:, 3]
        target = self._nominal_foot_xy + (cmd[:, None, 0:2] * (stance_time / 2)[:, None, None])
        touched = touchdown(contact, self._prev_contact)
        q_target = w.default_joint_pos + self.cfg.action_scale * action
        torque = self._kp * (q_target - w.joint_pos) - self._kd * w.joint_vel
        aux = {
            "lin_vel_z": v[:, 2] ** 2,
            "ang_vel_xy": squared_norm(ang[:, 0:2]),
            "orientation": squared_norm(w.projected_gravity[:, 0:2]),
            "action_rate": squared_norm(action - self.last_action),
            "torque": squared_norm(torque),
            "swing_height": ((1 - c) * (foot_z - z_target) ** 2).sum(-1),
            "foot_placement": foot_placement_error(rel_h, target, touched),
            "foot_slip": (w.foot_slip_speed**2).sum(-1),  # zero for a foot in the air
        }
        return task, aux

    def _reward(self, action: torch.Tensor) -> torch.Tensor:
        task, aux = self.reward_terms(action)
        self._prev_contact.copy_(self.world.foot_contact)  # touchdown detection of the next step
        total, terms = compose(task, aux, self._weights)
        self._term_sum += torch.stack([terms[k].mean() for k in self._terms])
        self._term_count += 1
        return total

    def batch_metrics(self, batch) -> dict[str, float]:
        """Tracking errors of the batch plus the mean of every weighted reward term since the last call.

        With ``friction_range``, also the batch's ice (μ < :data:`ICE_MU`): ``ice/share`` of its samples,
        their ``ice/lin_vel_error`` [m/s] and ``ice/fall_rate`` (falls per step; NaN without ice samples).
        Ice is a small share of a U(0.05, 1) batch, so a policy can lose it while the batch means improve."""
        out = super().batch_metrics(batch)
        means = (self._term_sum / self._term_count.clamp(min=1)).tolist()
        out.update({f"reward/{k}": v for k, v in zip(self._terms, means)})
        self._term_sum.zero_()
        self._term_count.zero_()
        if self.reset_friction_range is not None:
            nxt = batch["next"]
            ice = nxt["privileged"][..., 0] < ICE_MU  # the privileged observation's first entry is μ
            n = ice.sum()
            fell = nxt["terminated"].reshape(ice.shape)
            per = torch.stack([(self._lin_vel_error(nxt) * ice).sum(), (fell & ice).sum()]) / n.clamp(min=1)
            share, count, err, falls = torch.cat([ice.float().mean()[None], n[None].float(), per]).tolist()  # 1 sync
            if not count:
                err = falls = math.nan
            out.update({"ice/share": share, "ice/lin_vel_error": err, "ice/fall_rate": falls})
        return out

    # ------------------------------------------------------------------ helpers
    def _yaw_cos_sin(self):
        q = self.world.base_quat
        yaw = torch.atan2(2 * (q[:, 3] * q[:, 2] + q[:, 0] * q[:, 1]), 1 - 2 * (q[:, 1] ** 2 + q[:, 2] ** 2))
        return torch.cos(yaw), torch.sin(yaw)

    def _terrain_under_feet(self) -> torch.Tensor:
        xy = self.world.foot_pos[..., 0:2]
        n, f = xy.shape[:2]
        alpha = self.world.slope_angle.repeat_interleave(f)
        psi = self.world.slope_heading.repeat_interleave(f)
        h = self.world.terrain.height_at(xy.reshape(-1, 2), alpha, psi, heights=self.world._hfield)
        return h.view(n, f)
