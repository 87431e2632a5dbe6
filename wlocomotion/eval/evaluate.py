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

from collections.abc import Callable

import torch
from torchrl.envs.utils import step_mdp

from ..sim.sensors import CONTACT_FORCE_THRESHOLD
from .foot_slip import StanceSlip

__all__ = ["make_tracking_env", "evaluate_tracking", "evaluate_slope_walk", "evaluate_friction", "gait_similarity"]


def make_tracking_env(
    num_envs: int,
    vx: float,
    *,
    device: str = "cpu",
    friction: float = 1.0,
    robot: str = "trot12",
    gait: str = "trot",
    seed: int = 0,
    obs_noise: float = 0.0,
    **overrides,
):
    """A :class:`~wlocomotion.envs.GaitTrotEnv` with a fixed forward command and no reset noise.

    With ``obs_noise = 0`` the simulation is deterministic and every env runs the same episode: the
    envs are copies, not samples. ``obs_noise > 0`` (the training noise is 1) makes them differ.

    Args:
        num_envs: Parallel envs (each is one evaluation episode).
        vx: Forward speed command [m/s].
        device: ``"cpu"`` or ``"cuda[:N]"``.
        friction: Ground friction coefficient.
        robot: Robot name.
        gait: Gait of the clock (a key of :data:`wlocomotion.gait.GAIT_OFFSETS`).
        seed: Env seed (of the observation noise).
        obs_noise: Scale of the policy observation noise (``GaitTrotEnvConfig.obs_noise``).
        **overrides: Other :class:`~wlocomotion.envs.GaitTrotEnvConfig` fields (``contact``, ``sim_dt``, ...).
    """
    from ..envs import GaitTrotEnv, GaitTrotEnvConfig
    from ..envs.gait_trot import default_commands

    commands = default_commands()
    commands.ranges.update(vx=(vx, vx), vy=(0.0, 0.0), wz=(0.0, 0.0))
    commands.resample_interval_s = 1e9
    cfg = GaitTrotEnvConfig(
        robot=robot,
        commands=commands,
        friction=friction,
        reset_yaw_range=0.0,
        reset_joint_noise=0.0,
        gait=gait,
        obs_noise=obs_noise,
        **overrides,
    )
    return GaitTrotEnv(num_envs, device=device, seed=seed, config=cfg)


@torch.no_grad()
def evaluate_tracking(
    env,
    policy: Callable[[torch.Tensor], torch.Tensor],
    keys: list[str],
    *,
    vx: float,
    seconds: float = 10.0,
    settle_s: float = 1.0,
    reset: Callable[[torch.Tensor], None] | None = None,
) -> dict[str, float]:
    """Roll ``policy`` out in ``env`` for ``seconds`` and return the tracking metrics (module docstring).

    Args:
        env: An env made by :func:`make_tracking_env` (its command must be ``vx``).
        policy: Maps the concatenated observation groups ``(N, obs_dim)`` to actions ``(N, 12)``.
        keys: Observation groups, in the order ``policy`` reads them.
        vx: The env's forward command [m/s].
        seconds: Evaluation length [s].
        settle_s: Start-up time excluded from the speed metrics [s].
        reset: Called after every step with the ``(N,)`` bool rows the env has just reset, for a stateful
            ``policy`` (as in :func:`evaluate_friction`).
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
        if reset is not None:
            reset(stepped["next", "done"].reshape(-1))
        if i >= settle:
            v = stepped["next", "privileged"][:, 13]
            speed_sum = speed_sum + v.mean()
            err_sum = err_sum + (v - vx).abs().mean()
            yaw_sum = yaw_sum + stepped["next", "policy"][:, env.gyro_slice][:, 2].abs().mean()
            count += 1
    mean_speed = float(speed_sum / count)
    return {
        "speed_error": float(err_sum / count),
        "mean_speed": mean_speed,
        "mean_speed_error": abs(mean_speed - vx),
        "falls": int(falls),
        "yaw_rate": float(yaw_sum / count),
    }


@torch.no_grad()
def evaluate_slope_walk(
    env, actor: Callable[[torch.Tensor], torch.Tensor], *, seconds: float = 10.0, settle_s: float = 1.0
) -> dict[str, float]:
    """Roll a deterministic actor out in a :class:`~wlocomotion.envs.SpotDogSlopeEnv` and measure its attitude.

    After ``settle_s`` of start-up, at every control step: roll error |roll − γ| and pitch error
    |pitch − σ| [deg] against the terrain's roll γ and pitch σ (on a uniform slope: |roll| and
    |pitch − slope|), from the true state (observation noise does not enter), and forward progress
    along the course. Returns means, 95th percentiles and maxima of the errors over time and envs, the
    mean forward speed [m/s], the yaw drift [deg], the falls and ``reward_per_step``: the env's own
    reward (eq 26) averaged over the same steps and envs, and ``reward_<term>`` for each of its five
    weighted terms (``env.reward_terms()``: roll, pitch, yaw, height, progress), averaged over the steps
    on which an env did not fall or time out — where a policy gains or loses reward against another.
    """
    dt = env.world.control_dt
    if seconds <= settle_s:
        raise ValueError(f"seconds={seconds} must exceed settle_s={settle_s}")
    steps, settle = round(seconds / dt), round(settle_s / dt)
    td = env.reset()
    roll, pitch, yaw, progress, reward = [], [], [], [], []
    falls = torch.zeros((), dtype=torch.long, device=env.device)
    term_sum: dict[str, torch.Tensor] = {}
    term_n = torch.zeros((), device=env.device)
    for i in range(steps):
        stepped = env.step(td.set("action", actor(td["observation"])))
        falls += stepped["next", "terminated"].sum()
        if i >= settle:  # the true state (not the observation, which may be noisy), before a fallen env resets
            keep = (~stepped["next", "done"].reshape(-1)).float()
            for name, value in env.reward_terms().items():
                term_sum[name] = term_sum.get(name, 0.0) + (value * keep).sum()
            term_n += keep.sum()
            e_r, e_p, _, _ = env.errors()
            roll.append(torch.rad2deg(e_r).abs())
            pitch.append(torch.rad2deg(e_p).abs())
            yaw.append(torch.rad2deg(env.attitude[:, 2, 2]))
            progress.append(env.progress.clone())
            reward.append(stepped["next", "reward"].reshape(-1))
        td = env.maybe_reset(step_mdp(stepped))
    r, p = torch.stack(roll), torch.stack(pitch)
    return {
        "roll_error_mean_deg": float(r.mean()),
        "roll_error_p95_deg": float(r.quantile(0.95)),
        "roll_error_max_deg": float(r.max()),
        "pitch_error_mean_deg": float(p.mean()),
        "pitch_error_p95_deg": float(p.quantile(0.95)),
        "pitch_error_max_deg": float(p.max()),
        "forward_speed": float(torch.stack(progress).sum(0).mean() / ((steps - settle) * dt)),
        "yaw_drift_deg": float(torch.stack(yaw)[-1].abs().mean()),
        "falls": int(falls),
        "reward_per_step": float(torch.stack(reward).mean()),
        **{f"reward_{name}": float(total / term_n.clamp(min=1)) for name, total in term_sum.items()},
    }


_USE_BIN, _USE_BINS = 0.005, 400
"""Histogram of the friction use in :func:`evaluate_friction`: bins of 0.005 up to 2 (higher values in the last)."""
_AT_CONE = 0.9  # a foot using this share of its friction or more is at the friction cone


def _quantile(counts: torch.Tensor, q: float) -> float:
    """Lower edge of the histogram bin (width ``_USE_BIN``) that holds the ``q`` quantile; NaN without samples."""
    total = float(counts.sum())
    if total == 0:
        return float("nan")
    index = int(torch.searchsorted(counts.cumsum(0), torch.tensor([q * total], device=counts.device))[0])
    return index * _USE_BIN


@torch.no_grad()
def evaluate_friction(
    env,
    controller: Callable,
    *,
    vx: float,
    seconds: float = 10.0,
    settle_s: float = 2.0,
    contact_force: float = CONTACT_FORCE_THRESHOLD,
    slip: StanceSlip | None = None,
    reset: Callable[[torch.Tensor], None] | None = None,
) -> dict[str, float]:
    """The paper's Table 4 metrics of one (friction, speed, controller) cell.

    Args:
        env: A :class:`~wlocomotion.envs.GaitTrotEnv` with a fixed command ``vx`` and the friction under test.
        controller: ``f(td) -> (action (N, 12), h_cmd (N,) or None)``; a returned ``h_cmd`` [m] is written
            into the env's h_com command before the step (the adaptive centroid).
        vx: The commanded forward speed [m/s].
        seconds: Evaluation length [s]; ``settle_s`` of start-up are excluded.
        contact_force: A foot is in stance while its contact force exceeds this [N].
        slip: The per-stance slip recorder to fill (for its profile and per-stance values); a new one with
            the defaults of :class:`~wlocomotion.eval.foot_slip.StanceSlip` when ``None``.
        reset: Called after every step with the ``(N,)`` bool rows the env has just reset (a fall or a
            time-out), so that a stateful controller restarts them as the env did; a student's history,
            estimate and adapter (``StudentPolicy.reset``) would otherwise carry the fall into the new episode.

    Returns:
        ``height_change`` — mean base height above the ground minus the nominal standing height [m];
        ``slide_mean_cm`` / ``slide_std_cm`` — the foot sliding distance per stance [cm], mean ± std over the
        stances that start after the settling time: the net displacement of the foot's contact point from
        touchdown to lift-off (rolling excluded; :mod:`wlocomotion.eval.foot_slip`);
        ``slip_<measure>`` — that module's :meth:`~wlocomotion.eval.foot_slip.StanceSlip.summary`
        (``slip_path_cm``, ``slip_net_cm``, ``slip_edges_cm``, ``slip_creep_cm``, ``slip_jitter_cm``, ...);
        ``stances`` and ``stance_rate_hz`` (stances per foot and second; a clean trot at f Hz makes f, a foot that
        bounces at touchdown more); ``friction_use_p50`` / ``friction_use_p95`` — median and 95th percentile of
        the friction the stance feet use (``BatchedWorld.foot_friction_use``, |friction| / |normal force|, over the
        contact samples after the settling time; rounded down to 0.005): a friction above what the gait uses leaves no trace
        in the proprioceptive history; ``slip_at_cone`` — the share of the stance feet's slip path (Σ |v| dt over
        the contact samples after the settling time) made while the foot uses ≥ 90 % of its friction: sliding the
        gait asks for (Coulomb), against creep and transients inside the cone (a lower bound: a pyramidal cone
        lets a foot slide diagonally at 1/√2 of μ); ``mean_speed`` [m/s] (base frame, forward); ``falls``.
    """
    if seconds <= settle_s:
        raise ValueError(f"seconds={seconds} must exceed settle_s={settle_s}")
    if not contact_force >= 0:
        raise ValueError(f"contact_force must be >= 0 N, got {contact_force!r}")
    dt = env.world.control_dt
    steps, settle = round(seconds / dt), round(settle_s / dt)
    n, feet = env.num_envs, env.robot.num_feet
    if slip is None:
        slip = StanceSlip(n, feet, dt, device=env.device)
    elif (slip.num_envs, slip.num_feet, slip.dt) != (n, feet, dt):
        raise ValueError(
            f"slip records {slip.num_envs} envs x {slip.num_feet} feet at dt {slip.dt}; the env has {n} x {feet} at {dt}"
        )
    td = env.reset()
    heights, speeds = [], []
    falls = torch.zeros((), dtype=torch.long, device=env.device)
    use_counts = torch.zeros(_USE_BINS, device=env.device)  # histogram: no host sync, bounded memory
    cone_path = torch.zeros(2, device=env.device)  # slip path [m] inside the friction cone, at it
    for i in range(steps):
        action, h_cmd = controller(td)
        if h_cmd is not None:
            env.commands[:, 4] = h_cmd
        stepped, td = env.step_and_maybe_reset(td.set("action", action))
        falls += stepped["next", "terminated"].sum()
        done = stepped["next", "done"].reshape(-1)
        slip.reset(done)  # a fall's last stance is not a stance
        if reset is not None:
            reset(done)
        w = env.world
        contact = torch.linalg.vector_norm(w.foot_contact_force, dim=-1) > contact_force
        slip_velocity = w.foot_slip_velocity
        slip.update(contact, slip_velocity, record=i >= settle)
        if i >= settle:
            friction_use = w.foot_friction_use
            use = (friction_use / _USE_BIN).long().clamp_(0, _USE_BINS - 1)
            use_counts.index_add_(0, use.flatten(), contact.flatten().float())  # bincount would sync (its max)
            path = torch.linalg.vector_norm(slip_velocity, dim=-1) * (dt * contact)
            at_cone = friction_use >= _AT_CONE * w.friction[:, None]
            cone_path += torch.stack([(path * ~at_cone).sum(), (path * at_cone).sum()])
            priv = stepped["next", "privileged"]
            heights.append(priv[:, 16] - env.robot.nominal_base_height)
            speeds.append(priv[:, 13])
    summary = slip.summary()
    inside, at = cone_path.tolist()
    return {
        "height_change": float(torch.stack(heights).mean()),
        "slide_mean_cm": summary["net_cm"],
        "slide_std_cm": summary["net_std_cm"],
        "stances": summary["stances"],
        "stance_rate_hz": summary["stances"] / (n * feet * (steps - settle) * dt),
        "friction_use_p50": _quantile(use_counts, 0.5),
        "friction_use_p95": _quantile(use_counts, 0.95),
        "slip_at_cone": at / (inside + at) if inside + at > 0 else float("nan"),
        "mean_speed": float(torch.stack(speeds).mean()),
        "falls": int(falls),
        **{f"slip_{k}": v for k, v in summary.items() if k != "stances"},
    }


@torch.no_grad()
def gait_similarity(
    env, policy: Callable[[torch.Tensor], torch.Tensor], keys: list[str], *, seconds: float = 5.0, settle_s: float = 1.0
) -> float:
    """Fraction of (control step, foot) samples whose realised contact equals the commanded one.

    The commanded contact is the discrete schedule of the env's gait clock (stance where the leg phase
    is in [0, 0.5)), the realised one the simulator's contact flag; 1.0 is a perfect match. Compare
    policies trained with the smooth and with the discrete schedule (``GaitTrotEnvConfig.schedule``).
    """
    from ..gait import discrete_contact_schedule

    dt = env.world.control_dt
    steps, settle = round(seconds / dt), round(settle_s / dt)
    td = env.reset()
    match, count = 0.0, 0
    for i in range(steps):
        stepped, td = env.step_and_maybe_reset(td.set("action", policy(torch.cat([td[k] for k in keys], dim=-1))))
        if i >= settle:
            desired = discrete_contact_schedule(env.leg_phases()) > 0.5
            match += float((desired == env.world.foot_contact).float().mean())
            count += 1
    return match / max(count, 1)
