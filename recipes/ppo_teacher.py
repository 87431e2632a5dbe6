"""Train a privileged PPO teacher on GaitTrotEnv, the paper's execution layer (Table 3 hyper-parameters).

Usage::

    python recipes/ppo_teacher.py                                  # cpu preset: 64 envs, forward-only, ~7-10 min
    #   (what it learns: docs/results/ppo_teacher_cpu.md)
    python recipes/ppo_teacher.py --device cuda                    # cuda preset: the paper's 4096 envs x 24 steps
    python recipes/ppo_teacher.py --task Trot12-Gait-Friction      # a named task (--list-tasks lists them)
    python recipes/ppo_teacher.py --algo.iterations 50 --run-dir runs/t --resume   # continue a run
    python recipes/ppo_teacher.py --run-dir runs/t --overwrite               # replace it (without: refused)
    python recipes/ppo_teacher.py --init-from docs/results/models/trot_teacher --env.friction-range 0.05 1.0  # fine-tune
    python recipes/ppo_teacher.py --logger tensorboard             # then: tensorboard --logdir runs/ppo_teacher

Every field of the config tree is a flag, and ``--help`` lists them with their documentation and the
defaults this run would use: the run options (no prefix), ``--env.*`` (GaitTrotEnvConfig),
``--algo.*`` (PPOConfig: ``--algo.entropy-coeff 0.005``, ``--algo.actor-hidden 256 128``) and
``--eval.*``. Writes to ``--run-dir``: ``config.yaml`` (the whole tree; ``--resume`` reloads it),
``config.json`` (the PPO section), the metrics under ``ppo/`` (``scalars/*.csv``, or TensorBoard
events, or a W&B run in ``wandb/``), ``learning_curves.png``, ``summary.json`` (throughput, the final
evaluation at ``--eval.vx`` against the zero action, time to the tracking target), ``checkpoint.pt``
and the exported ``policy.pt`` + ``deploy.json``.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault("WARP_CACHE_PATH", str(Path(__file__).resolve().parent.parent / ".warp_cache"))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def main(argv=None) -> Path:
    from wlocomotion.tasks.cli import parse_recipe
    from wlocomotion.tasks.options import TeacherRun

    cfg = parse_recipe(TeacherRun, argv, prog=Path(__file__).name, description=__doc__.splitlines()[0])
    run, algo = cfg.run, cfg.algo
    rank = 0
    if run.distributed:
        from wlocomotion.training.distributed import init_from_env

        run.device, rank, world = init_from_env(run.device)
        print(f"rank {rank} of {world} on {run.device}")
    from wlocomotion.eval.evaluate import evaluate_tracking, make_tracking_env
    from wlocomotion.export import export_policy
    from wlocomotion.tasks.configs import build_env, save_config
    from wlocomotion.training import PPOTrainer
    from wlocomotion.training.checkpoint import resume
    from wlocomotion.training.logging import plot_history

    env = build_env(cfg.env, run.num_envs, device=run.device, seed=algo.seed + 7919 * rank)  # a seed stream per rank
    env.masked_reset = run.masked_reset
    trainer = PPOTrainer(env, algo, run.run_dir, logger=run.logger)
    if rank == 0:
        save_config(cfg, run.run_dir)
    ckpt = run.run_dir / "checkpoint.pt"
    if run.resume:
        resume(trainer, run.run_dir)
        print(f"resumed from {ckpt} at iteration {trainer.iteration}")
    elif run.init_from is not None:
        trainer.load(run.init_checkpoint(), networks_only=True)
        print(f"initialised the actor and critic from {run.init_checkpoint()}")
    head = trainer.actor.module[0].module
    on_iteration = None
    if rank == 0:
        eval_env = make_tracking_env(
            cfg.eval.num_envs, cfg.eval.vx, device=run.device, seed=algo.seed + 1000, gait=cfg.env.gait
        )

        def evaluate(policy):
            return evaluate_tracking(eval_env, policy, list(algo.actor_keys), vx=cfg.eval.vx, seconds=cfg.eval.seconds)

    if cfg.eval.interval > 0 and rank == 0:

        def on_iteration(tr, metrics):
            if tr.iteration % cfg.eval.interval:
                return None
            result = evaluate(lambda obs: head(obs)[0])
            tqdm_write(
                f"eval @ {tr.iteration}: speed error {result['speed_error']:.3f} m/s, mean speed "
                f"{result['mean_speed']:.3f} m/s, falls {result['falls']}, wall {metrics['wall_s']:.0f} s"
            )
            return {f"eval/{k}": v for k, v in result.items()}

    history = trainer.train(on_iteration=on_iteration)
    if rank != 0:  # only rank 0 evaluates and writes plots, the export and the summary
        import torch.distributed as dist

        dist.destroy_process_group()
        return run.run_dir
    import torch

    with torch.no_grad():  # the learned mean action against the zero action (standing in the default pose)
        final = evaluate(lambda obs: head(obs)[0])
        baseline = evaluate(lambda obs: torch.zeros(obs.shape[0], env.action_dim, device=obs.device))
    plot_history(
        history,
        run.run_dir / "learning_curves.png",
        keys=("reward", "lin_vel_error", "eval/speed_error", "eval/falls", "done_fraction", "learning_rate"),
    )
    _write_summary(run.run_dir / "summary.json", history, cfg, final, baseline, trainer.env_compile_s)
    observation = {k: env.observation_spec[k].shape[-1] for k in algo.actor_keys}
    export_policy(
        head,
        run.run_dir,
        robot=env.robot,
        observation=observation,
        action_scale=env.cfg.action_scale,
        action_clip=env.action_clip,
        control_rate_hz=1.0 / env.world.control_dt,
        source_checkpoint=ckpt,
        env_info=env.deploy_info(),
    )
    trainer.logger.close()
    print(f"wrote {run.run_dir}/policy.pt, deploy.json, learning_curves.png, checkpoint.pt, config.yaml")
    print(
        f"done: {trainer.iteration} iterations, {trainer.env_steps:,} env steps; at {cfg.eval.vx:g} m/s the policy "
        f"tracks with a speed error of {final['speed_error']:.3f} m/s ({final['falls']} falls), the zero action "
        f"(standing) {baseline['speed_error']:.3f} m/s ({baseline['falls']} falls)"
    )
    if run.distributed:
        import torch.distributed as dist

        dist.destroy_process_group()
    return run.run_dir


def tqdm_write(msg: str) -> None:
    from tqdm import tqdm

    tqdm.write(msg)


def _write_summary(path: Path, history: list[dict], cfg, final: dict, baseline: dict, env_compile_s: float) -> None:
    """Final metrics, throughput, the final evaluation against the baseline and the first periodic
    evaluation that met the tracking target."""
    import json
    from dataclasses import asdict

    from wlocomotion.sim.contact import default_contact

    if not history:
        return
    evals = [h for h in history if "eval/speed_error" in h]
    target = cfg.eval.target_error
    hit = next((h for h in evals if h["eval/speed_error"] <= target and h["eval/falls"] == 0), None)
    last = history[-1]
    summary = {
        "task": cfg.run.task,
        "preset": cfg.run.preset,
        "device": cfg.run.device,
        "num_envs": cfg.run.num_envs,
        "gait": cfg.env.gait,
        "schedule": cfg.env.schedule,
        "friction_range": cfg.env.friction_range,
        "masked_reset": cfg.run.masked_reset,
        "contact": asdict(default_contact()),  # the worlds' contact model ($WLOCOMOTION_CONTACT or the default)
        "iterations": last["iteration"],
        "env_steps": last["env_steps"],
        "wall_s": last["wall_s"],
        "env_compile_s": env_compile_s,  # before wall_s started: torch.compile and recording of the env step (CUDA)
        "env_steps_per_s": last["env_steps"] / max(last["wall_s"], 1e-9),
        "eval": {
            "vx": cfg.eval.vx,
            "seconds": cfg.eval.seconds,
            "target_error": target,
            "last": final,
            "baseline_zero_action": baseline,
        },
        "time_to_target": None
        if hit is None
        else {"iteration": hit["iteration"], "env_steps": hit["env_steps"], "wall_s": hit["wall_s"]},
    }
    try:
        import torch

        if cfg.run.device.startswith("cuda"):
            summary["gpu"] = torch.cuda.get_device_name(torch.device(cfg.run.device))
    except Exception:  # device name is informative only
        pass
    path.write_text(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
