"""The SpotDog protocol: a learned policy against the best constant action, per terrain (the thesis' reward, eq 26).

Every evaluation is a batched rollout: ``num_envs`` worlds walk the terrain for ``seconds`` from a
standing start (the env's reset noise), the first ``settle_s`` excluded from the metrics, observation
noise as configured. A world that falls restarts standing and goes on; its fall is counted.

Metrics, per world first (:func:`rollout_per_world`), then averaged over a group of worlds
(:func:`group_summaries`; ``falls`` and ``completed`` are summed):

* ``reward_per_step`` — the env's reward (eq 26) per control step;
* ``forward_speed`` [m/s] — displacement along the course direction per second;
* ``roll_error_deg`` / ``pitch_error_deg`` — mean |roll − γ| and |pitch − σ| against the terrain under
  the base (on a uniform slope |roll| and |pitch − slope|), from the true state, not the noisy
  observation;
* ``yaw_drift_deg`` — the heading change accumulated over the counted steps, scaled to
  ``yaw_window_s`` (10 s): |Σ Δyaw| · 10 s / counted time (a restart after a fall adds no jump);
* ``falls`` — fall terminations, settling time included;
* ``completed`` — on a hill course only: 1 for a world that passed the course's end
  (``Terrain.course_end_x`` + ``COURSE_FINISH_M``). Its metrics stop there, so they are means over its own
  counted steps, and nothing after that counts as a fall: past the course the heightfield ends.

The constant-action baseline (:func:`constant_action_grid`, :func:`evaluate_constant_actions`) runs
every grid point as a block of worlds of one batched env (as many envs as ``max_worlds`` needs), so a
grid costs one rollout, not one per point. :class:`~wlocomotion.modules.heading.HeadingHold` is the
feedback baseline: a constant step length plus a proportional correction of the observed yaw, the least a
learned policy should reach.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence

import torch
from torchrl.envs.utils import step_mdp
from tqdm import tqdm

from ..gait.trajectory import TrajectoryConfig
from ..modules.heading import LEFT_LEGS
from ..sim import Terrain

__all__ = [
    "COURSE_FINISH_M",
    "terrain_options",
    "make_eval_env",
    "constant_action_grid",
    "rollout_per_world",
    "group_summaries",
    "evaluate_constant_actions",
    "evaluate_policies",
]


_COUNTS = ("falls", "completed")  # summed over a group of worlds; every other metric is averaged
COURSE_FINISH_M = 0.5
"""How far past the end of a hill course's descent a world has completed the course [m]."""


def terrain_options(name: str) -> dict:
    """SpotDogSlopeEnv options of a terrain name: ``"0"`` (flat), ``"5"``, ``"9"``, … (a slope [deg]) or
    ``"hill9"`` (``Terrain.hill(9°)``: flat, ascent, top, descent).

    Raises:
        ValueError: On a name that is neither a slope in [0, 60) degrees nor ``hill<deg>``.
    """
    text = str(name).strip()
    try:
        if text.startswith("hill"):
            deg = float(text[4:])
            if 0.0 < deg < 45.0:
                return {"terrain": Terrain.hill(slope_deg=deg)}
        else:
            deg = float(text)
            if 0.0 <= deg < 60.0:
                return {"terrain": "slope", "slope_deg": deg} if deg > 0 else {"terrain": "flat", "slope_deg": 0.0}
    except ValueError:
        pass
    raise ValueError(f"terrain {name!r}: expected a slope in [0, 60) degrees ('0', '5', '9') or 'hill<deg>' ('hill9')")


def make_eval_env(
    terrain: str,
    num_envs: int,
    *,
    seconds: float,
    device: str = "cpu",
    seed: int = 0,
    obs_noise_deg: float = 0.0,
    reset_joint_noise: float | None = None,
    trajectory: TrajectoryConfig | None = None,
):
    """A :class:`~wlocomotion.envs.SpotDogSlopeEnv` on the named terrain (:func:`terrain_options`) whose
    episodes outlast a ``seconds``-long rollout (no time-out inside it); nominal dynamics (no domain
    randomisation). ``reset_joint_noise`` None keeps the env's default; ``trajectory`` None the default
    trajectory generator (it maps the 12-dim action to foot paths, so a policy needs the one it was trained with)."""
    from ..envs import SpotDogSlopeEnv

    options = dict(terrain_options(terrain), obs_noise_deg=obs_noise_deg, episode_length_s=seconds + 1.0)
    if reset_joint_noise is not None:
        options["reset_joint_noise"] = reset_joint_noise
    if trajectory is not None:
        options["trajectory"] = trajectory
    env = SpotDogSlopeEnv(num_envs, device=device, seed=seed, **options)
    env.compile_step = False  # on CUDA: record the eager kernels; torch.compile would recompile for every env size
    return env


def constant_action_grid(
    step_length: Sequence[float],
    x_shift: Sequence[float] = (0.0,),
    z_shift: Sequence[float] = (0.0,),
    turn: Sequence[float] = (0.0,),
) -> tuple[torch.Tensor, list[dict[str, float]]]:
    """Every combination of the values as a constant 12-dim action (eq 25: ``[l × 4, x × 4, z × 4]``).

    Args:
        step_length: a_l of all four legs (step length l = l_c + l_h · a_l).
        x_shift: a_x of all four legs (the ellipse centre's shift along the leg's x).
        z_shift: a_z of all four legs (its vertical shift).
        turn: Δ added to the left legs' a_l and subtracted from the right legs' (a constant turn that can
            cancel a drift), clipped to [−1, 1] with the rest.

    Returns:
        ``(actions (G, 12), points)``: ``points[g]`` names the values of grid point g
        (``{"step_length", "x_shift", "z_shift", "turn"}``).

    Raises:
        ValueError: On an empty axis or a value outside [−1, 1].
    """
    axes = {"step_length": step_length, "x_shift": x_shift, "z_shift": z_shift, "turn": turn}
    for name, values in axes.items():
        values = list(values)
        if not values or not all(isinstance(v, (int, float)) and -1.0 <= v <= 1.0 for v in values):
            raise ValueError(f"{name} = {values!r}: need at least one value, each in [-1, 1]")
    points = [dict(zip(axes, map(float, combo))) for combo in itertools.product(*axes.values())]
    left = torch.tensor(LEFT_LEGS)
    rows = [
        torch.cat(
            [
                (p["step_length"] + p["turn"] * left).clamp(-1.0, 1.0),
                torch.full((4,), p["x_shift"]),
                torch.full((4,), p["z_shift"]),
            ]
        )
        for p in points
    ]
    return torch.stack(rows), points


@torch.no_grad()
def rollout_per_world(
    env,
    actor: Callable[[torch.Tensor], torch.Tensor],
    *,
    seconds: float,
    settle_s: float = 1.0,
    yaw_window_s: float = 10.0,
    progress: bool = False,
) -> dict[str, torch.Tensor]:
    """Roll ``actor`` (observation ``(N, 11)`` → action ``(N, 12)``) out in a SpotDogSlopeEnv; each metric ``(N,)``.

    Args:
        env: The env (its episodes should outlast ``seconds``: :func:`make_eval_env`).
        actor: The policy; a constant action ignores its input.
        seconds: Rollout length [s].
        settle_s: Start-up excluded from every metric but ``falls`` [s].
        yaw_window_s: The time the yaw drift is scaled to [s].
        progress: Show a progress bar over the control steps.

    Raises:
        ValueError: If ``seconds`` does not exceed ``settle_s``.
    """
    if not seconds > settle_s >= 0:
        raise ValueError(f"seconds={seconds} must exceed settle_s={settle_s} >= 0")
    dt = env.world.control_dt
    steps, settle = round(seconds / dt), round(settle_s / dt)
    n, dev = env.num_envs, env.device
    sums = {k: torch.zeros(n, device=dev) for k in ("reward", "progress", "roll", "pitch", "yaw")}
    falls, count = torch.zeros(n, device=dev), torch.zeros(n, device=dev)
    end = env.world.terrain.course_end_x
    finish = None if end is None else end + COURSE_FINISH_M
    running = torch.ones(n, dtype=torch.bool, device=dev)  # False once a world has completed the course
    td = env.reset()
    yaw_prev = env.attitude[:, 2, 2].clone()
    for i in tqdm(range(steps), desc="rollout", unit="step", disable=not progress, leave=False):
        stepped = env.step(td.set("action", actor(td["observation"])))
        on = running.float()
        falls += stepped["next", "terminated"].reshape(n).float() * on
        if i >= settle:  # the state after the step, before a fallen world is reset
            e_r, e_p, _, _ = env.errors()
            yaw = env.attitude[:, 2, 2]
            sums["reward"] += stepped["next", "reward"].reshape(n) * on
            sums["progress"] += env.progress * on
            sums["roll"] += e_r.abs() * on
            sums["pitch"] += e_p.abs() * on
            sums["yaw"] += (torch.remainder(yaw - yaw_prev + math.pi, 2 * math.pi) - math.pi) * on
            count += on
        if finish is not None:
            running &= env.world.base_pos[:, 0] <= finish
        td = env.maybe_reset(step_mdp(stepped))
        yaw_prev = env.attitude[:, 2, 2].clone()  # after a reset: the fresh episode's heading
    count = count.clamp(min=1.0)
    counted_s = count * dt
    out = {
        "reward_per_step": sums["reward"] / count,
        "forward_speed": sums["progress"] / counted_s,
        "roll_error_deg": torch.rad2deg(sums["roll"] / count),
        "pitch_error_deg": torch.rad2deg(sums["pitch"] / count),
        "yaw_drift_deg": torch.rad2deg(sums["yaw"].abs()) * yaw_window_s / counted_s,
        "falls": falls,
    }
    if finish is not None:
        out["completed"] = (~running).float()
    return out


def group_summaries(per_world: dict[str, torch.Tensor], groups: int) -> list[dict[str, float]]:
    """Split the worlds into ``groups`` equal consecutive blocks; each block's mean metrics (``falls`` and
    ``completed`` summed).

    Raises:
        ValueError: If the world count is not a multiple of ``groups``.
    """
    n = next(iter(per_world.values())).shape[0]
    if groups <= 0 or n % groups:
        raise ValueError(f"{n} worlds do not split into {groups} equal groups")
    reduced = {
        k: (v.view(groups, -1).sum(1) if k in _COUNTS else v.view(groups, -1).mean(1)).tolist()
        for k, v in per_world.items()
    }
    return [
        {k: (int(reduced[k][g]) if k in _COUNTS else float(reduced[k][g])) for k in per_world} for g in range(groups)
    ]


def evaluate_constant_actions(
    actions: torch.Tensor,
    *,
    terrain: str,
    envs_per_action: int,
    seconds: float,
    settle_s: float = 1.0,
    device: str = "cpu",
    seed: int = 0,
    obs_noise_deg: float = 0.0,
    reset_joint_noise: float | None = None,
    trajectory: TrajectoryConfig | None = None,
    max_worlds: int = 8192,
    progress: bool = False,
) -> list[dict[str, float]]:
    """Evaluate every row of ``actions`` ``(G, 12)`` held constant, ``envs_per_action`` worlds each, through
    ``trajectory``'s generator (None: the default one).

    The grid points go into batched envs of at most ``max_worlds`` worlds (whole points per env), so a
    grid of G points is ``ceil(G · envs_per_action / max_worlds)`` rollouts.

    Returns:
        One summary per row (the module docstring's metrics), in the order of ``actions``.

    Raises:
        ValueError: On an ``actions`` that is not ``(G, 12)`` in [−1, 1], or a non-positive count.
    """
    if actions.ndim != 2 or actions.shape[1] != 12 or not bool((actions.abs() <= 1.0).all()):
        raise ValueError(f"actions must be (G, 12) in [-1, 1], got shape {tuple(actions.shape)}")
    if envs_per_action <= 0 or max_worlds < envs_per_action:
        raise ValueError(f"need 0 < envs_per_action={envs_per_action} <= max_worlds={max_worlds}")
    per_env = max_worlds // envs_per_action
    out: list[dict[str, float]] = []
    for start in range(0, actions.shape[0], per_env):
        block = actions[start : start + per_env].to(device)
        env = make_eval_env(
            terrain,
            block.shape[0] * envs_per_action,
            seconds=seconds,
            device=device,
            seed=seed,
            obs_noise_deg=obs_noise_deg,
            reset_joint_noise=reset_joint_noise,
            trajectory=trajectory,
        )
        held = block.repeat_interleave(envs_per_action, dim=0)
        per_world = rollout_per_world(
            env, lambda obs, held=held: held, seconds=seconds, settle_s=settle_s, progress=progress
        )
        out += group_summaries(per_world, block.shape[0])
    return out


def evaluate_policies(
    actors: Sequence[Callable[[torch.Tensor], torch.Tensor]],
    *,
    terrain: str,
    envs_per_policy: int,
    seconds: float,
    settle_s: float = 1.0,
    device: str = "cpu",
    seed: int = 0,
    obs_noise_deg: float = 0.0,
    reset_joint_noise: float | None = None,
    trajectory: TrajectoryConfig | None = None,
    progress: bool = False,
) -> list[dict[str, float]]:
    """The summary (the module docstring's metrics) of each actor, all in one env: ``envs_per_policy`` consecutive worlds each.
    The actors share the env's ``trajectory`` generator (None: the default one): the one they were trained with.

    Raises:
        ValueError: On a non-positive ``envs_per_policy``.
    """
    if envs_per_policy <= 0:
        raise ValueError(f"envs_per_policy={envs_per_policy} must be > 0")
    if not actors:
        return []
    env = make_eval_env(
        terrain,
        len(actors) * envs_per_policy,
        seconds=seconds,
        device=device,
        seed=seed,
        obs_noise_deg=obs_noise_deg,
        reset_joint_noise=reset_joint_noise,
        trajectory=trajectory,
    )

    def each(obs: torch.Tensor) -> torch.Tensor:  # every actor on its own block of worlds
        return torch.cat([actor(block) for actor, block in zip(actors, obs.split(envs_per_policy))])

    per_world = rollout_per_world(env, each, seconds=seconds, settle_s=settle_s, progress=progress)
    return group_summaries(per_world, len(actors))
