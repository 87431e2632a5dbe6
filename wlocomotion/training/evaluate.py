"""Deterministic tracking evaluation of a velocity-tracking policy (the PPO teacher's acceptance test).

The metric: every env starts standing, receives one fixed forward command ``vx`` (v_y = ω_z = 0)
for ``seconds`` of simulated time, and the policy acts with its mean action. After ``settle_s``
(the start-up from standstill) the forward speed ``v_x`` of the base, in the base frame, is
compared with the command at every control step:

* ``speed_error`` — mean over time and envs of ``|v_x(t) - vx|`` [m/s] (the acceptance metric);
* ``mean_speed`` — mean forward speed [m/s] and ``mean_speed_error = |mean_speed - vx|``;
* ``falls`` — number of fall terminations in all envs (an env that falls restarts standing);
* ``yaw_rate`` — mean absolute yaw rate [rad/s] (drift under a straight command).
"""

from __future__ import annotations

from typing import Callable

import torch

__all__ = ["make_tracking_env", "evaluate_tracking", "evaluate_slope_walk"]


def make_tracking_env(num_envs: int, vx: float, *, device: str = "cpu", friction: float = 1.0,
                      robot: str = "trot12", seed: int = 0):
    """A :class:`~wlocomotion.envs.GaitTrotEnv` with a fixed forward command and no reset noise.

    Args:
        num_envs: Parallel envs (each is one evaluation episode).
        vx: Forward speed command [m/s].
        device: ``"cpu"`` or ``"cuda[:N]"``.
        friction: Ground friction coefficient.
        robot: Robot name.
        seed: Env seed.
    """
    from ..envs import GaitTrotEnv, GaitTrotEnvConfig
    from ..envs.gait_trot import default_commands

    commands = default_commands()
    commands.ranges.update(vx=(vx, vx), vy=(0.0, 0.0), wz=(0.0, 0.0))
    commands.resample_interval_s = 1e9
    cfg = GaitTrotEnvConfig(robot=robot, commands=commands, friction=friction, reset_yaw_range=0.0,
                            reset_joint_noise=0.0)
    return GaitTrotEnv(num_envs, device=device, seed=seed, config=cfg)


@torch.no_grad()
def evaluate_tracking(env, policy: Callable[[torch.Tensor], torch.Tensor], keys: list[str], *, vx: float,
                      seconds: float = 10.0, settle_s: float = 1.0) -> dict[str, float]:
    """Roll ``policy`` out in ``env`` for ``seconds`` and return the tracking metrics (module docstring).

    Args:
        env: An env made by :func:`make_tracking_env` (its command must be ``vx``).
        policy: Maps the concatenated observation groups ``(N, obs_dim)`` to actions ``(N, 12)``.
        keys: Observation groups, in the order ``policy`` reads them.
        vx: The env's forward command [m/s].
        seconds: Evaluation length [s].
        settle_s: Start-up time excluded from the speed metrics [s].
    """
    if seconds <= settle_s:
        raise ValueError(f"seconds={seconds} must exceed settle_s={settle_s}")
    dt = env.world.control_dt
    steps, settle = round(seconds / dt), round(settle_s / dt)
    td = env.reset()
    speed_sum = err_sum = yaw_sum = 0.0
    falls = torch.zeros((), dtype=torch.long, device=env.device)
    count = 0
    for i in range(steps):
        action = policy(torch.cat([td[k] for k in keys], dim=-1))
        stepped, td = env.step_and_maybe_reset(td.set("action", action))
        falls += stepped["next", "terminated"].sum()
        if i >= settle:
            v = stepped["next", "privileged"][:, 13]
            speed_sum = speed_sum + v.mean()
            err_sum = err_sum + (v - vx).abs().mean()
            yaw_sum = yaw_sum + stepped["next", "policy"][:, env.gyro_slice][:, 2].abs().mean()
            count += 1
    mean_speed = float(speed_sum / count)
    return {"speed_error": float(err_sum / count), "mean_speed": mean_speed,
            "mean_speed_error": abs(mean_speed - vx), "falls": int(falls), "yaw_rate": float(yaw_sum / count)}


@torch.no_grad()
def evaluate_slope_walk(env, actor: Callable[[torch.Tensor], torch.Tensor], *, seconds: float = 10.0,
                        settle_s: float = 1.0) -> dict[str, float]:
    """Roll a deterministic actor out in a :class:`~wlocomotion.envs.SpotDogSlopeEnv` and measure its attitude.

    After ``settle_s`` of start-up, at every control step: roll error |roll − γ| and pitch error
    |pitch − σ| [deg] against the terrain's roll γ and pitch σ (on a uniform slope: |roll| and
    |pitch − slope|), forward progress along the course. Returns means, 95th percentiles and maxima of
    the errors over time and envs, the mean forward speed [m/s], the yaw drift [deg] and the falls.
    """
    dt = env.world.control_dt
    steps, settle = round(seconds / dt), round(settle_s / dt)
    td = env.reset()
    roll, pitch, yaw, progress = [], [], [], []
    falls = torch.zeros((), dtype=torch.long, device=env.device)
    for i in range(steps):
        stepped, td = env.step_and_maybe_reset(td.set("action", actor(td["observation"])))
        falls += stepped["next", "terminated"].sum()
        if i >= settle:
            obs = stepped["next", "observation"]
            roll.append(torch.rad2deg(obs[:, 6] - obs[:, 9]).abs())
            pitch.append(torch.rad2deg(obs[:, 7] - obs[:, 10]).abs())
            yaw.append(torch.rad2deg(obs[:, 8]))
            progress.append(env._progress.clone())
    r, p = torch.stack(roll), torch.stack(pitch)
    return {
        "roll_error_mean_deg": float(r.mean()), "roll_error_p95_deg": float(r.quantile(0.95)), "roll_error_max_deg": float(r.max()),
        "pitch_error_mean_deg": float(p.mean()), "pitch_error_p95_deg": float(p.quantile(0.95)),
        "pitch_error_max_deg": float(p.max()), "forward_speed": float(torch.stack(progress).sum(0).mean() / ((steps - settle) * dt)),
        "yaw_drift_deg": float(torch.stack(yaw)[-1].abs().mean()), "falls": int(falls),
    }
