"""Train a privileged PPO teacher on GaitTrotEnv, the paper's execution layer (Table 3 hyper-parameters).

Usage::

    python recipes/ppo_teacher.py                                  # CPU default: 64 envs, forward-only, ~7-10 min
    python recipes/ppo_teacher.py --device cuda                    # paper scale: 4096 envs x 24 steps
    python recipes/ppo_teacher.py --iterations 50 --run-dir runs/t --resume   # continue a run
    python recipes/ppo_teacher.py --run-dir runs/t --overwrite               # replace it (without: refused)
    python recipes/ppo_teacher.py --init-from docs/results/models/trot_teacher --friction-range 0.05 1.0  # fine-tune

Every PPO field is a flag too (``--entropy-coeff 0.005``, ``--actor-hidden 256 128``).
Writes to ``--run-dir``: ``config.json``, ``ppo/scalars/*.csv`` (torchrl CSVLogger),
``learning_curves.png``, ``summary.json`` (throughput, evaluation at ``--eval-vx``, time to the
tracking target), ``checkpoint.pt`` and the exported ``policy.pt`` + ``deploy.json``.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("WARP_CACHE_PATH", str(Path(__file__).resolve().parent.parent / ".warp_cache"))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def main(argv=None) -> Path:
    from wlocomotion.training.config import add_dataclass_args, check_args, dataclass_from_args, prepare_run_dir

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--num-envs", type=int, default=None, help="default: 4096 on CUDA, 64 on CPU")
    p.add_argument("--device", default="cpu")
    p.add_argument("--run-dir", type=Path, default=Path("runs/ppo_teacher"))
    p.add_argument("--resume", action="store_true", help="continue from <run-dir>/checkpoint.pt")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the run in --run-dir (its checkpoint and metric CSVs are deleted first)",
    )
    p.add_argument(
        "--init-from",
        type=Path,
        default=None,
        help="warm start: load the actor and critic of this checkpoint.pt (or run folder holding one) "
        "and train them afresh on this run's task, e.g. a mu = 1 teacher on randomized friction",
    )
    p.add_argument(
        "--distributed",
        action="store_true",
        help="data-parallel over torchrun's processes (one GPU each; gloo on CPU); --num-envs is per rank",
    )
    p.add_argument(
        "--vx-range",
        type=float,
        nargs=2,
        default=None,
        help="forward command range [m/s] (default: 0 1.5 on CPU, -1 2 on CUDA)",
    )
    p.add_argument("--vy-range", type=float, nargs=2, default=None, help="(default: 0 0 on CPU, -0.5 0.5 on CUDA)")
    p.add_argument("--wz-range", type=float, nargs=2, default=None, help="(default: 0 0 on CPU, -1 1 on CUDA)")
    p.add_argument("--obs-noise", type=float, default=1.0, help="scale of the policy observation noise")
    p.add_argument(
        "--friction-range",
        type=float,
        nargs=2,
        default=None,
        help="draw each env's friction uniformly from [LO, HI] at its resets (default: mu = 1)",
    )
    p.add_argument(
        "--active-commands",
        nargs="+",
        default=None,
        help="commands sampled from their ranges (default: vx vy wz; add h_com f h_foot for Table 2's others)",
    )
    p.add_argument(
        "--gait",
        default="trot",
        help="gait of the clock (trot, pronk, pace, bound, ...; wlocomotion.gait.GAIT_OFFSETS)",
    )
    p.add_argument(
        "--schedule",
        default="smooth",
        choices=("smooth", "discrete"),
        help="desired-contact schedule of the gait reward (the paper's smooth C_foot or a 0/1 step)",
    )
    p.add_argument(
        "--eval-interval",
        type=int,
        default=None,
        help="evaluate the mean action at --eval-vx every n iterations and at the end (default: 25 on "
        "CUDA, 0 = off on CPU); its time is excluded from wall_s",
    )
    p.add_argument("--eval-vx", type=float, default=1.5, help="forward command of the evaluation [m/s]")
    p.add_argument("--eval-seconds", type=float, default=10.0, help="length of the evaluation [s]")
    p.add_argument("--eval-envs", type=int, default=None, help="evaluation envs (default: 64 on CUDA, 8 on CPU)")
    p.add_argument(
        "--target-error",
        type=float,
        default=0.1,
        help="tracking target [m/s]: the first evaluation with speed_error <= this and no fall is "
        "reported as time-to-target in summary.json",
    )
    add_dataclass_args(p, "wlocomotion.training.ppo:PPOConfig")  # read from the source: torch is not imported yet
    args = p.parse_args(argv)
    check_args(
        p,
        args,
        positive=(
            "iterations",
            "steps_per_env",
            "save_interval",
            "num_minibatches",
            "epochs",
            "eval_envs",
            "eval_seconds",
        ),
        non_negative=("eval_interval", "critic_warmup", "time_limit_min", "obs_noise"),
    )
    cuda = args.device.startswith("cuda")
    # CPU: a forward-only first training that finishes in ~7-10 min on 2 cores and visibly learns
    # (docs/results/ppo_teacher_cpu.md); CUDA: the paper's scale with the full command ranges.
    base = (
        {"iterations": 1500}
        if cuda
        else {"iterations": 450, "actor_hidden": (256, 128, 64), "critic_hidden": (256, 128, 64)}
    )
    init_from = source = None
    if args.init_from is not None:
        init_from = source = args.init_from / "checkpoint.pt" if args.init_from.is_dir() else args.init_from
        if not init_from.is_file():
            p.error(f"--init-from: no checkpoint at {init_from}")
    prepare_run_dir(p, args.run_dir, resume=args.resume, overwrite=args.overwrite, sources=[init_from])
    if args.resume and (args.run_dir / "checkpoint.pt").is_file():
        source = args.run_dir / "checkpoint.pt"
    if source is not None:  # a warm start's or a resumed run's networks have the checkpoint's sizes
        import torch

        source_cfg = torch.load(source, map_location="cpu", weights_only=False)["config"]
        base.update({k: tuple(source_cfg[k]) for k in ("actor_hidden", "critic_hidden", "actor_keys", "critic_keys")})
    ranges = (
        {"vx": (-1.0, 2.0), "vy": (-0.5, 0.5), "wz": (-1.0, 1.0)}
        if cuda
        else {"vx": (0.0, 1.5), "vy": (0.0, 0.0), "wz": (0.0, 0.0)}
    )
    for k in ranges:
        given = getattr(args, f"{k}_range")
        if given is not None:
            ranges[k] = tuple(given)
    from wlocomotion.training import PPOConfig
    from wlocomotion.training.checkpoint import resume

    cfg = dataclass_from_args(PPOConfig, args, **base)
    num_envs = args.num_envs or (4096 if cuda else 64)
    eval_interval = args.eval_interval if args.eval_interval is not None else (25 if cuda else 0)

    import warp as wp

    wp.config.quiet = True
    rank = 0
    if args.distributed:
        from wlocomotion.training.distributed import init_from_env

        args.device, rank, world = init_from_env(args.device)
        print(f"rank {rank} of {world} on {args.device}")
    from wlocomotion.envs import GaitTrotEnv, GaitTrotEnvConfig
    from wlocomotion.envs.gait_trot import default_commands
    from wlocomotion.eval.evaluate import evaluate_tracking, make_tracking_env
    from wlocomotion.export import export_policy
    from wlocomotion.training import PPOTrainer
    from wlocomotion.training.logging import plot_history

    commands = default_commands()
    commands.ranges.update(ranges)
    if args.active_commands:
        commands.active = tuple(args.active_commands)
    friction = tuple(args.friction_range) if args.friction_range else None
    env = GaitTrotEnv(
        num_envs,
        device=args.device,
        seed=cfg.seed + 7919 * rank,  # each rank its own seed stream
        config=GaitTrotEnvConfig(
            commands=commands, obs_noise=args.obs_noise, friction_range=friction, gait=args.gait, schedule=args.schedule
        ),
    )
    trainer = PPOTrainer(env, cfg, args.run_dir)
    ckpt = args.run_dir / "checkpoint.pt"
    if args.resume:
        resume(trainer, args.run_dir)
        print(f"resumed from {ckpt} at iteration {trainer.iteration}")
    elif init_from is not None:
        trainer.load(init_from, networks_only=True)
        print(f"initialised the actor and critic from {init_from}")
    on_iteration = None
    if eval_interval > 0 and rank == 0:
        eval_env = make_tracking_env(
            args.eval_envs or (64 if cuda else 8), args.eval_vx, device=args.device, seed=cfg.seed + 1000
        )
        head = trainer.actor.module[0].module

        def on_iteration(tr, metrics):
            if tr.iteration % eval_interval and tr.iteration < tr.cfg.iterations:
                return None
            result = evaluate_tracking(
                eval_env, lambda obs: head(obs)[0], list(cfg.actor_keys), vx=args.eval_vx, seconds=args.eval_seconds
            )
            tqdm_write(
                f"eval @ {tr.iteration}: speed error {result['speed_error']:.3f} m/s, mean speed "
                f"{result['mean_speed']:.3f} m/s, falls {result['falls']}, wall {metrics['wall_s']:.0f} s"
            )
            return {f"eval/{k}": v for k, v in result.items()}

    history = trainer.train(on_iteration=on_iteration)
    if rank != 0:  # only rank 0 writes plots, the export and the summary
        import torch.distributed as dist

        dist.destroy_process_group()
        return args.run_dir
    plot_history(
        history,
        args.run_dir / "learning_curves.png",
        keys=("reward", "lin_vel_error", "eval/speed_error", "eval/falls", "done_fraction", "learning_rate"),
    )
    _write_summary(args.run_dir / "summary.json", history, args, num_envs)
    head = trainer.actor.module[0].module
    observation = {k: env.observation_spec[k].shape[-1] for k in cfg.actor_keys}
    export_policy(
        head,
        args.run_dir,
        robot=env.robot,
        observation=observation,
        action_scale=env.cfg.action_scale,
        action_clip=env.action_clip,
        control_rate_hz=1.0 / env.world.control_dt,
        source_checkpoint=ckpt,
        env_info=env.deploy_info(),
    )
    last = history[-1] if history else {}
    print(
        f"done: {trainer.iteration} iterations, {int(last.get('env_steps', trainer.env_steps)):,} env steps, "
        f"reward {last.get('reward', float('nan')):.3f}, tracking error {last.get('lin_vel_error', float('nan')):.3f} m/s"
    )
    print(f"wrote {args.run_dir}/policy.pt, deploy.json, learning_curves.png, checkpoint.pt")
    if args.distributed:
        import torch.distributed as dist

        dist.destroy_process_group()
    return args.run_dir


def tqdm_write(msg: str) -> None:
    from tqdm import tqdm

    tqdm.write(msg)


def _write_summary(path: Path, history: list[dict], args, num_envs: int) -> None:
    """Final metrics, throughput and the first evaluation that met the tracking target."""
    import json

    if not history:
        return
    evals = [h for h in history if "eval/speed_error" in h]
    hit = next((h for h in evals if h["eval/speed_error"] <= args.target_error and h["eval/falls"] == 0), None)
    last = history[-1]
    summary = {
        "device": args.device,
        "num_envs": num_envs,
        "gait": args.gait,
        "schedule": args.schedule,
        "friction_range": args.friction_range,
        "iterations": last["iteration"],
        "env_steps": last["env_steps"],
        "wall_s": last["wall_s"],
        "env_steps_per_s": last["env_steps"] / max(last["wall_s"], 1e-9),
        "eval": {
            "vx": args.eval_vx,
            "seconds": args.eval_seconds,
            "target_error": args.target_error,
            "last": {k[5:]: v for k, v in evals[-1].items() if k.startswith("eval/")} if evals else None,
        },
        "time_to_target": None
        if hit is None
        else {"iteration": hit["iteration"], "env_steps": hit["env_steps"], "wall_s": hit["wall_s"]},
    }
    try:
        import torch

        if args.device.startswith("cuda"):
            summary["gpu"] = torch.cuda.get_device_name(torch.device(args.device))
    except Exception:  # device name is informative only
        pass
    path.write_text(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
