"""Train SpotDog with TD3 to walk up a slope through the trajectory generator (thesis Table 2 hyper-parameters).

Usage::

    python recipes/td3_slope.py                                  # cpu preset: 9° slope, 16 envs, 100k steps, ~6-10 min
    python recipes/td3_slope.py --task SpotDog-Slope-5 --run-dir runs/td3_5deg   # a named task (--list-tasks)
    python recipes/td3_slope.py --device cuda                     # cuda preset: 1024 randomised worlds, 0/5/9° mixture
    python recipes/td3_slope.py --task SpotDog-Slope-9-Table2     # the thesis' Table 2, one update per transition
    python recipes/td3_slope.py --run-dir runs/td3_slope --algo.total-steps 300000 --resume   # continue a run
    python recipes/td3_slope.py --run-dir runs/td3_slope --overwrite              # replace it (without: refused)
    python recipes/td3_slope.py --run-dir runs/td3_slope --resume --eval-only --eval.hill-seconds 90  # re-evaluate only
    # what learned the committed 9° policy on the CPU (docs/results/spotdog.md): correlated noise, γ 0.99
    python recipes/td3_slope.py --algo.gamma 0.99 --algo.exploration ou --algo.exploration-noise 0.3 \
        --algo.updates-per-step 1.0 --algo.init-random-steps 0 --algo.time-limit-min 42 --algo.eval-interval 50 \
        --eval.periodic-seconds 5

Every field of the config tree is a flag, and ``--help`` lists them with their documentation and the
defaults this run would use: the run options (no prefix), ``--env.*`` (SpotDogSlopeEnvConfig;
``--env.slope-deg 0 5 9`` trains one policy on several slopes), ``--algo.*`` (TD3Config:
``--algo.updates-per-step 0.5``, ``--algo.actor-hidden 600 400``) and ``--eval.*``. Writes to
``--run-dir``: ``config.yaml`` (the whole tree; ``--resume`` reloads it), ``config.json`` (the TD3
section), the metrics under ``td3/`` (CSV, TensorBoard or W&B: ``--logger``), ``episodes.csv`` and
``rewards.png`` (episode reward and its moving average, like the thesis' Figures 20–22),
``checkpoint.pt``, the exported ``policy.pt`` (observation → 8 crank angles, trajectory generator and
IK inside; the best actor of the periodic evaluations if there were any, else the final one) +
``deploy.json``, ``summary.json`` (evaluation on the training slope, against the open-loop gait) and,
unless ``--eval.no-hill``, ``hill.png``/``hill.csv``: x, height, roll, pitch and yaw over the hill course against
time (Figure 24).
"""

from __future__ import annotations

import csv
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("WARP_CACHE_PATH", str(Path(__file__).resolve().parent.parent / ".warp_cache"))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def main(argv=None) -> Path:
    from wlocomotion.tasks.cli import parse_recipe
    from wlocomotion.tasks.options import SlopeRun

    cfg = parse_recipe(SlopeRun, argv, prog=Path(__file__).name, description=__doc__.splitlines()[0])
    run, algo, slopes = cfg.run, cfg.algo, cfg.slopes()

    import torch

    from wlocomotion.eval.evaluate import evaluate_slope_walk
    from wlocomotion.export import export_trajectory_policy
    from wlocomotion.tasks.configs import build_env, save_config
    from wlocomotion.training.checkpoint import resume
    from wlocomotion.training.td3 import TD3Trainer

    rank = 0
    if run.distributed:
        from wlocomotion.training.distributed import init_from_env

        run.device, rank, world = init_from_env(run.device)
        print(f"rank {rank} of {world} on {run.device}")
    env = build_env(cfg.env, run.num_envs, device=run.device, seed=algo.seed + 7919 * rank)
    env.masked_reset = run.masked_reset
    n_eval = max(min(run.num_envs, 16), len(slopes))
    nominal = dict(reset_joint_noise=0.0, friction_range=None, added_mass_range=None, motor_strength_range=None)
    # evaluations: nominal dynamics, the training's sensor noise
    eval_env = build_env(cfg.env, n_eval, device=run.device, seed=algo.seed + 1000, **nominal)

    def periodic_eval(actor):
        return evaluate_slope_walk(eval_env, actor, seconds=cfg.eval.periodic_seconds)

    trainer = TD3Trainer(env, algo, run.run_dir, eval_fn=periodic_eval, logger=run.logger)
    if rank == 0:
        save_config(cfg, run.run_dir)
    ckpt = run.run_dir / "checkpoint.pt"
    if run.resume:
        resume(trainer, run.run_dir)
        print(f"resumed from {ckpt} at {trainer.env_steps} steps")
    elif run.init_from is not None:
        try:
            trainer.load_networks(run.init_checkpoint())
        except ValueError as e:
            raise SystemExit(f"--init-from: {e}") from None
        print(f"actor and critics from {run.init_checkpoint()}")
    history = trainer.history if run.eval_only else trainer.train()
    if run.distributed:
        import torch.distributed as dist

        dist.destroy_process_group()
        if rank != 0:  # only rank 0 exports and evaluates
            return run.run_dir
    with torch.no_grad():
        final = evaluate_slope_walk(eval_env, trainer.policy_module(), seconds=cfg.eval.seconds)
        open_loop = evaluate_slope_walk(eval_env, _open_loop, seconds=cfg.eval.seconds)
    if trainer.best is not None:  # the exported policy is the best evaluated actor, re-evaluated at full length
        actor = trainer.best_policy_module()
        with torch.no_grad():
            result = evaluate_slope_walk(eval_env, actor, seconds=cfg.eval.seconds)
    else:
        actor, result = trainer.policy_module(), final
    export_trajectory_policy(actor, env, run.run_dir, source_checkpoint=ckpt)
    _write_episodes(run.run_dir, trainer.episodes)
    summary = {
        "task": run.task,
        "preset": run.preset,
        "slope_deg": slopes[0] if len(slopes) == 1 else slopes,
        "device": run.device,
        "num_envs": run.num_envs,
        "masked_reset": run.masked_reset,
        "env_steps": trainer.env_steps,
        "updates": trainer.updates,
        "episodes": len(trainer.episodes),
        "init_from": None if run.init_from is None else str(run.init_checkpoint()),
        "wall_s": history[-1]["wall_s"] if history else 0.0,
        "env_compile_s": trainer.env_compile_s,  # before wall_s started: torch.compile and recording of the env step
        "eval": result,
        "eval_final_actor": final,
        "eval_open_loop": open_loop,
        "exported": (
            "best evaluated actor, at env step {env_steps} / update {updates}".format(**trainer.best)
            if trainer.best is not None
            else "final actor"
        ),
    }
    if str(run.device).startswith("cuda"):
        summary["gpu"] = torch.cuda.get_device_name(torch.device(run.device))
    if len(slopes) > 1:  # the mixture's evaluations above average over the slopes; here each one on its own
        summary["eval_by_slope"] = _eval_by_slope(
            actor, cfg.env, slopes, device=run.device, seconds=cfg.eval.seconds, seed=algo.seed + 1000
        )
    if cfg.eval.hill:
        summary["hill"] = _hill_trace(
            actor,
            cfg.env,
            run.run_dir,
            device=run.device,
            slope_deg=max(max(slopes), 5.0),
            max_seconds=cfg.eval.hill_seconds,
        )
    (run.run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    if trainer.logger is not None:
        trainer.logger.close()
    print(f"wrote {run.run_dir}/policy.pt, deploy.json, rewards.png, summary.json, config.yaml")
    print(
        f"done: {trainer.env_steps:,} steps, {len(trainer.episodes)} episodes; on {'/'.join(f'{s:g}' for s in slopes)}°"
        f" the policy {_walk(result)}; the open-loop gait {_walk(open_loop)}: the policy is "
        + ("better" if _ranks_above(result, open_loop) else "NOT better than the open-loop gait")
    )
    return run.run_dir


def _walk(r: dict) -> str:
    return (
        f"earns {r['reward_per_step']:.3f}/step at {r['forward_speed']:.3f} m/s, |roll| {r['roll_error_mean_deg']:.1f}°, "
        f"|pitch - slope| {r['pitch_error_mean_deg']:.1f}°, {r['falls']} falls"
    )


def _ranks_above(a: dict, b: dict) -> bool:
    """The trainer's order of evaluated actors: no falls beats falls, then the reward per step."""
    return (a["falls"] == 0, a["reward_per_step"]) > (b["falls"] == 0, b["reward_per_step"])


def _open_loop(obs):
    """The baseline actor: action 0, i.e. the trajectory generator's nominal gait alone."""
    import torch

    return torch.zeros(obs.shape[0], 12, device=obs.device)


def _eval_by_slope(actor, env_cfg, slopes: list[float], *, device: str, seconds: float, seed: int) -> dict:
    """The policy and the open-loop gait on each training slope separately (8 worlds each)."""
    import torch

    from wlocomotion.eval.evaluate import evaluate_slope_walk
    from wlocomotion.tasks.configs import build_env

    out = {}
    for s in dict.fromkeys(slopes):
        terrain = "slope" if s > 0 else "flat"
        env = build_env(
            env_cfg,
            8,
            device=device,
            seed=seed,
            terrain=terrain,
            slope_deg=s,
            reset_joint_noise=0.0,
            friction_range=None,
            added_mass_range=None,
            motor_strength_range=None,
        )
        with torch.no_grad():
            out[f"{s:g}"] = {
                "policy": evaluate_slope_walk(env, actor, seconds=seconds),
                "open_loop": evaluate_slope_walk(env, _open_loop, seconds=seconds),
            }
    return out


def _write_episodes(run_dir: Path, episodes: list[dict]) -> None:
    """``episodes.csv`` and ``rewards.png``: each episode's reward and its 10-episode moving average."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from wlocomotion.utils.figures import save_figure

    with open(run_dir / "episodes.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["episode", "env_steps", "return", "length"])
        for i, e in enumerate(episodes):
            w.writerow([i + 1, e["env_steps"], f"{e['return']:.3f}", e["length"]])
    returns = [e["return"] for e in episodes]
    avg = [sum(returns[max(0, i - 9) : i + 1]) / len(returns[max(0, i - 9) : i + 1]) for i in range(len(returns))]
    fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    ax[0].plot(range(1, len(returns) + 1), returns, lw=0.8)
    ax[0].set_ylabel("episode reward")
    ax[1].plot(range(1, len(avg) + 1), avg, color="C1")
    ax[1].set_ylabel("moving average (10)")
    ax[1].set_xlabel("episode (all envs, in order of ending)")
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, run_dir / "rewards.png", dpi=100)


def _hill_trace(actor, env_cfg, run_dir: Path, *, device: str, slope_deg: float, max_seconds: float = 60.0) -> dict:
    """Walk the hill course once (Figure 24): position, height and attitude per control step to the course's end.

    One world of the training env's settings (its trajectory generator above all: it maps the actions to foot
    paths), without randomisation or observation noise.

    ``hill.csv`` holds time [s], x [m], the base's height z and its height above the ground below [m], and roll,
    pitch, yaw and the terrain's pitch [deg]; ``hill.png`` plots them against time.
    """
    import matplotlib
    import torch

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from wlocomotion.eval.spotdog import COURSE_FINISH_M
    from wlocomotion.sim import Terrain
    from wlocomotion.tasks.configs import build_env
    from wlocomotion.utils.figures import save_figure

    terrain = Terrain.hill(slope_deg=slope_deg)
    env = build_env(
        env_cfg,
        1,
        device=device,
        seed=0,
        terrain=terrain,
        slope_deg=slope_deg,
        reset_joint_noise=0.0,
        episode_length_s=max_seconds,
        obs_noise_deg=0.0,
        friction_range=None,
        added_mass_range=None,
        motor_strength_range=None,
    )
    end = terrain.course_end_x + COURSE_FINISH_M  # past the end of the descent: the course completed
    dt = env.world.control_dt
    td = env.reset()
    rows, fell = [], False
    with torch.no_grad():
        for i in range(round(max_seconds / dt)):
            stepped, td = env.step_and_maybe_reset(td.set("action", actor(td["observation"])))
            o = torch.rad2deg(stepped["next", "observation"][0])
            # a fall or the time-out resets the world inside step_and_maybe_reset: keep the last position before it
            if bool(stepped["next", "done"][0]) and rows:
                x, z, h = rows[-1][2:5]
            else:
                x, z, h = float(env.world.base_pos[0, 0]), float(env.world.base_pos[0, 2]), float(env.base_height()[0])
            rows.append((i, (i + 1) * dt, x, z, h, float(o[6]), float(o[7]), float(o[8]), float(o[10])))
            if bool(stepped["next", "terminated"][0]):
                fell = True
                break
            if x > end:
                break
    with open(run_dir / "hill.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["step", "t_s", "x_m", "z_m", "height_m", "roll_deg", "pitch_deg", "yaw_deg", "terrain_pitch_deg"])
        w.writerows([[f"{v:.4f}" if isinstance(v, float) else v for v in r] for r in rows])
    t = [r[1] for r in rows]
    fig, axes = plt.subplots(4, 1, figsize=(9, 7.5), sharex=True)
    axes[0].plot(t, [r[2] for r in rows])
    axes[0].set_ylabel("x [m]")
    axes[0].axhline(end, color="k", ls=":", lw=0.8, label="course completed")
    axes[0].legend(fontsize=8, loc="lower right")
    axes[1].plot(t, [r[3] for r in rows], label="base z")
    axes[1].plot(t, [r[3] - r[4] for r in rows], "k--", lw=0.8, label="ground below")
    axes[1].set_ylabel("height [m]")
    axes[1].legend(ncol=2, fontsize=8)
    axes[2].plot(t, [r[5] for r in rows], label="roll")
    axes[2].plot(t, [r[6] for r in rows], label="pitch")
    axes[2].plot(t, [r[8] for r in rows], "k--", lw=0.8, label="terrain pitch (flush reference)")
    axes[2].set_ylabel("angle [deg]")
    axes[2].legend(ncol=3, fontsize=8)
    axes[3].plot(t, [r[7] for r in rows], color="tab:green")
    axes[3].set_ylabel("yaw [deg]")
    axes[3].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].set_title(f"hill course: {slope_deg:g}° ascent, flat top, descent" + (" — fell" if fell else ""))
    fig.tight_layout()
    save_figure(fig, run_dir / "hill.png", dpi=80)
    return {
        "steps": len(rows),
        "final_x_m": rows[-1][2] if rows else 0.0,
        "completed": bool(rows) and rows[-1][2] > end,
        "fell": fell,
        "max_abs_roll_deg": max(abs(r[5]) for r in rows) if rows else 0.0,
        "max_abs_yaw_deg": max(abs(r[7]) for r in rows) if rows else 0.0,
    }


if __name__ == "__main__":
    main()
