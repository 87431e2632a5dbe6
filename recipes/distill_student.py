"""Distill an observable-only student (with the terrain estimator and centroid adapter) from a PPO teacher.

Usage::

    python recipes/distill_student.py                                   # CPU default: 32 envs, ~3-6 min
    python recipes/distill_student.py --teacher runs/ppo_teacher --device cuda --num-envs 4096 --iterations 30
    python recipes/distill_student.py --estimator runs/student/estimator.pt --no-adaptive   # fixed centroid
    python recipes/distill_student.py --init-student runs/student --iterations 0 --ppo-iterations 1000   # PPO fine-tuning

Steps: (1) unless ``--estimator`` is given, collect decision-layer data with the teacher driving
(friction drawn from ``--friction-range``; ``--friction-range 1 1`` is the paper's μ = 1 data), train
the :class:`~wlocomotion.modules.estimator.TerrainEstimator` (α = 0.2, β = 0.8, Gaussian input noise)
and measure it on a held-out collection with other friction values (``--heldout-friction``);
(2) DAgger: the student acts, the teacher labels (:mod:`wlocomotion.training.distill`; ``--iterations 0``
skips it, e.g. to fine-tune an ``--init-student`` only); (2b) with ``--ppo-iterations N``, PPO fine-tuning
of the student on the task reward (:mod:`wlocomotion.training.student_ppo`; the critic starts from
``--ppo-critic`` or the teacher's ``checkpoint.pt`` when the teacher folder has one, else it is fitted
alone for ``--ppo-critic-warmup`` iterations first); (3) export the student bundle (policy + estimator + adapter,
``reset()``, ``height_command()``) and evaluate it.
Writes to ``--run-dir``: ``config.json``, ``estimator.pt``, ``estimator.json``, ``distill/scalars/*.csv``,
``learning_curves.png``, ``policy.pt`` + ``deploy.json``, ``summary.json``; with fine-tuning also
``finetune/`` (PPO config, ``ppo/scalars/*.csv``, ``checkpoint.pt``) and ``finetune_curves.png``
(``estimator.pt`` is then the refitted estimator).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("WARP_CACHE_PATH", str(Path(__file__).resolve().parent.parent / ".warp_cache"))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
ROOT = Path(__file__).resolve().parent.parent


def main(argv=None) -> Path:
    from wlocomotion.training.config import add_dataclass_args, check_args, dataclass_from_args, prepare_run_dir

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--teacher", type=Path, default=ROOT / "docs/results/models/trot_teacher", help="exported teacher bundle"
    )
    p.add_argument(
        "--estimator",
        type=Path,
        default=None,
        help="a trained estimator.pt (skips step 1); with --init-student it replaces that student's estimator",
    )
    p.add_argument(
        "--init-student",
        type=Path,
        default=None,
        help="warm start: the student (policy and estimator) weights of this distill_student run "
        "folder's student.pt, e.g. to adapt it to a new teacher (skips step 1)",
    )
    p.add_argument("--num-envs", type=int, default=None, help="default: 4096 on CUDA, 32 on CPU")
    p.add_argument("--device", default="cpu")
    p.add_argument("--run-dir", type=Path, default=Path("runs/student"))
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the run in --run-dir (its student.pt, checkpoints and metric CSVs are deleted first)",
    )
    p.add_argument("--friction-range", type=float, nargs=2, default=(0.05, 1.0), help="training friction range")
    p.add_argument(
        "--heldout-friction",
        type=float,
        nargs="+",
        default=(0.1, 0.5, 0.9),
        help="friction values of the held-out estimator test",
    )
    p.add_argument(
        "--estimator-steps", type=int, default=None, help="control steps of estimator data (default 300 CPU, 1000 CUDA)"
    )
    p.add_argument(
        "--estimator-record-every",
        type=int,
        default=None,
        help="keep the estimator samples of every n-th step (default 10 on CUDA: memory; 1 on CPU)",
    )
    p.add_argument("--estimator-epochs", type=int, default=3)
    p.add_argument("--vx-range", type=float, nargs=2, default=(0.5, 1.5), help="forward command range [m/s]")
    p.add_argument(
        "--estimator-only",
        action="store_true",
        help="stop after step 1 (train and test the estimator; e.g. with --friction-range 1 1, the paper's data)",
    )
    p.add_argument("--no-adaptive", action="store_true", help="fixed centroid height (Table 4's baseline)")
    p.add_argument(
        "--adapter-gain",
        type=float,
        default=0.02,
        help="the centroid adapter's c [m per unit relative slide deviation; with --adapter-rule friction: "
        "m of lowering at mu_est = 0]; the paper gives no value",
    )
    p.add_argument(
        "--adapter-rule",
        choices=("slide", "friction"),
        default="slide",
        help="slide: the paper's rule (relative slide deviation); friction: lower by c*(1 - mu_est/mu_ref)",
    )
    p.add_argument("--adapter-mu-ref", type=float, default=0.5, help="mu_ref of --adapter-rule friction")
    p.add_argument("--history-length", type=int, default=50)
    p.add_argument("--eval-vx", type=float, default=1.0, help="forward command of the final evaluation [m/s]")
    p.add_argument("--eval-seconds", type=float, default=10.0, help="length of the final evaluation [s]")
    p.add_argument("--ppo-iterations", type=int, default=0, help="PPO fine-tuning iterations after DAgger (0: none)")
    p.add_argument(
        "--ppo-learning-rate",
        type=float,
        default=1e-4,
        help="initial PPO learning rate (KL-adaptive); 0 freezes the actor and critic weights (the observation "
        "normaliser still updates), so that with --ppo-estimator-lr > 0 only the estimator is refitted, "
        "on the student's own gait",
    )
    p.add_argument("--ppo-init-std", type=float, default=0.5, help="initial exploration std of the fine-tuned actor")
    p.add_argument("--ppo-entropy-coeff", type=float, default=0.0, help="entropy bonus of the fine-tuning")
    p.add_argument(
        "--ppo-critic-warmup",
        type=int,
        default=None,
        help="critic-only iterations first (default: 0 with the teacher's critic, 50 with a fresh one)",
    )
    p.add_argument(
        "--ppo-critic",
        type=Path,
        default=None,
        help="checkpoint.pt whose critic starts the fine-tuning (default: the teacher's, when the teacher "
        "folder has one), e.g. <earlier run>/finetune/checkpoint.pt to continue a fine-tuning",
    )
    p.add_argument(
        "--ppo-estimator-lr",
        type=float,
        default=3e-4,
        help="refit the estimator on every fine-tuning batch at this learning rate, so that it follows the "
        "changing gait (0: keep it frozen)",
    )
    p.add_argument(
        "--ppo-estimator-samples",
        type=int,
        default=256,
        help="labelled samples of each fine-tuning batch the estimator refit uses",
    )
    p.add_argument(
        "--ppo-random-episode-start",
        action="store_true",
        help="spread the robots' episode clocks at the start of the fine-tuning, so that they do not all "
        "time out together (legged_gym's init_at_random_ep_len)",
    )
    p.add_argument("--ppo-time-limit-min", type=float, default=0.0, help="stop the fine-tuning after this many minutes")
    add_dataclass_args(p, "wlocomotion.training.distill:DistillConfig")  # read from the source: no torch yet
    args = p.parse_args(argv)
    check_args(
        p,
        args,
        positive=(
            "steps_per_iteration",
            "epochs",
            "batch_size",
            "max_samples",
            "estimator_steps",
            "estimator_record_every",
            "estimator_epochs",
            "history_length",
            "eval_seconds",
            "ppo_estimator_samples",
        ),
        non_negative=("iterations", "heldout_friction", "ppo_critic_warmup", "ppo_time_limit_min"),
    )
    if not (args.teacher / "deploy.json").is_file():
        p.error(f"--teacher {args.teacher}: no deploy.json (an exported bundle folder)")
    if args.ppo_iterations < 0:
        p.error(f"--ppo-iterations must be >= 0, got {args.ppo_iterations}")
    if args.ppo_learning_rate < 0:
        p.error(f"--ppo-learning-rate must be >= 0, got {args.ppo_learning_rate}")
    if args.ppo_estimator_lr < 0:
        p.error(f"--ppo-estimator-lr must be >= 0, got {args.ppo_estimator_lr}")
    if args.iterations == 0 and args.init_student is None:
        p.error("--iterations 0 skips DAgger; it needs a distilled --init-student to fine-tune or export")
    if args.estimator_only and args.estimator is not None:
        p.error("--estimator-only trains an estimator; it cannot be combined with --estimator (a trained one)")
    if args.init_student is not None and args.estimator_only:
        p.error("--init-student is a warm start of the student (step 2); it cannot be combined with --estimator-only")
    if args.init_student is not None and not (args.init_student / "student.pt").is_file():
        p.error(f"--init-student: no student.pt in {args.init_student}")
    for flag, path in (("--estimator", args.estimator), ("--ppo-critic", args.ppo_critic)):
        if path is not None and not path.is_file():
            p.error(f"{flag}: no such file {path}")
    prepare_run_dir(
        p,
        args.run_dir,
        overwrite=args.overwrite,
        sources=[args.estimator, args.ppo_critic, args.init_student and args.init_student / "student.pt"],
    )
    cuda = args.device.startswith("cuda")
    from wlocomotion.training.distill import DistillConfig

    cfg = dataclass_from_args(DistillConfig, args, **({} if cuda else {"iterations": 8, "steps_per_iteration": 100}))
    n = args.num_envs or (4096 if cuda else 32)
    est_steps = args.estimator_steps or (1000 if cuda else 300)
    record_every = args.estimator_record_every or (10 if cuda else 1)

    import torch
    import warp as wp

    wp.config.quiet = True
    from wlocomotion.envs import GaitTrotEnv, GaitTrotEnvConfig
    from wlocomotion.envs.gait_trot import default_commands
    from wlocomotion.eval.evaluate import evaluate_tracking, make_tracking_env
    from wlocomotion.export import export_student, load_deployment
    from wlocomotion.modules.adapter import CentroidAdapter
    from wlocomotion.modules.estimator import TerrainEstimator
    from wlocomotion.modules.student import StudentPolicy
    from wlocomotion.training.distill import StudentDistiller
    from wlocomotion.training.estimation import (
        EstimatorTrainConfig,
        collect_estimator_data,
        evaluate_estimator,
        train_estimator,
    )
    from wlocomotion.training.logging import plot_history

    args.run_dir.mkdir(parents=True, exist_ok=True)
    teacher, meta = load_deployment(args.teacher)
    teacher = teacher.to(args.device)
    keys = [o["key"] for o in meta["observation"]]
    commands = default_commands()
    commands.ranges.update(vx=tuple(args.vx_range), vy=(0.0, 0.0), wz=(0.0, 0.0))
    env = GaitTrotEnv(
        n,
        device=args.device,
        seed=cfg.seed,
        config=GaitTrotEnvConfig(
            commands=commands,
            obs_noise=1.0,
            friction_range=tuple(args.friction_range),
            history_length=args.history_length,
        ),
    )

    # (1) the terrain estimator
    estimator = TerrainEstimator()
    summary: dict = {"teacher": str(args.teacher), "num_envs": n, "device": args.device}
    est_state = None if args.estimator is None else torch.load(args.estimator, map_location="cpu")
    if est_state is not None:
        estimator.load_state_dict(est_state)
        summary["estimator_from"] = str(args.estimator)
    if args.init_student is not None:
        summary["init_student"] = str(args.init_student)  # the estimator comes with the student's weights
    if args.estimator is None and args.init_student is None:
        data = collect_estimator_data(
            env,
            teacher,
            keys,
            est_steps,
            friction_range=tuple(args.friction_range),
            seed=cfg.seed,
            record_every=record_every,
        )
        curve = train_estimator(
            estimator, data, EstimatorTrainConfig(epochs=args.estimator_epochs, seed=cfg.seed), device=args.device
        )
        held = {}
        for mu in args.heldout_friction:
            test = collect_estimator_data(
                env,
                teacher,
                keys,
                max(20, est_steps // 5),
                friction_range=(mu, mu),
                seed=cfg.seed + 99,
                record_every=record_every,
                progress=False,
            )
            held[f"{mu:g}"] = evaluate_estimator(estimator, test, device=args.device)
        summary["estimator"] = {"train_samples": int(data["mu"].shape[0]), "curve": curve, "heldout": held}
        (args.run_dir / "estimator.json").write_text(json.dumps(summary["estimator"], indent=2))
        torch.save(estimator.state_dict(), args.run_dir / "estimator.pt")
        print(
            "estimator held-out:",
            {k: f"mu RMSE {v['mu_rmse']:.3f}, slide RMSE {100 * v['slide_rmse_m']:.2f} cm" for k, v in held.items()},
        )
        if args.estimator_only:
            (args.run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
            return args.run_dir

    # (2) DAgger
    lo_h = float(env.command_sampler.low[4].item()) if "h_com" in commands.active else -0.08
    adapter = CentroidAdapter(
        n,
        h_min=min(lo_h, -0.01),
        h_max=0.0,
        dt=0.1,
        gain=args.adapter_gain,
        rule=args.adapter_rule,
        mu_ref=args.adapter_mu_ref,
    )
    student = StudentPolicy(
        estimator.to(args.device), adapter, history_length=args.history_length, adaptive=not args.no_adaptive
    ).to(args.device)
    if args.init_student is not None:
        try:
            student.load_weights(
                torch.load(args.init_student / "student.pt", map_location=args.device, weights_only=True)
            )
        except ValueError as e:
            raise SystemExit(f"--init-student: {args.init_student}/student.pt: {e}") from None
        if est_state is not None:  # --estimator wins over the student's own estimator
            student.estimator.load_state_dict(est_state)
        print(
            f"initialised the student from {args.init_student}/student.pt"
            + (f", its estimator from {args.estimator}" if args.estimator is not None else "")
        )
    history = []
    if cfg.iterations > 0:
        distiller = StudentDistiller(env, teacher, keys, student, cfg, args.run_dir)
        history = distiller.train()
        plot_history(
            [{**h, "env_steps": h["iteration"] * cfg.steps_per_iteration * n} for h in history],
            args.run_dir / "learning_curves.png",
            keys=("action_mse_online", "action_mse_fit", "lin_vel_error", "falls"),
        )
    if args.ppo_iterations > 0:
        summary["finetune"] = _finetune(args, env, student, cfg.seed)
    ckpt = args.run_dir / "student.pt"
    torch.save(student.weights(), ckpt)  # the weights only, not the per-robot buffers

    # (3) export and evaluate
    export_student(student, env, args.run_dir, source_checkpoint=ckpt)
    eval_env = make_tracking_env(min(n, 16), args.eval_vx, device=args.device, seed=cfg.seed + 1000)
    runner = student.for_batch(eval_env.num_envs).eval()
    runner.reset(torch.ones(eval_env.num_envs, dtype=torch.bool, device=args.device))
    with torch.no_grad():
        result = evaluate_tracking(eval_env, runner, ["policy"], vx=args.eval_vx, seconds=args.eval_seconds)
    summary.update(distill=history[-1] if history else None, eval={"vx": args.eval_vx, **result})
    (args.run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    print(
        f"student at {args.eval_vx} m/s on mu = 1: speed error {result['speed_error']:.3f} m/s, "
        f"mean speed {result['mean_speed']:.3f} m/s, falls {result['falls']}"
    )
    wrote = ["policy.pt", "deploy.json", "student.pt", "summary.json"] + [
        f for f in ("estimator.pt", "finetune_curves.png") if (args.run_dir / f).is_file()
    ]
    print(f"wrote {args.run_dir}/" + ", ".join(wrote))
    return args.run_dir


def _finetune(args, env, student, seed: int) -> dict:
    """Step (2b): PPO on the student (critic from the teacher's checkpoint.pt when there is one)."""
    import torch

    from wlocomotion.training import PPOConfig
    from wlocomotion.training.logging import plot_history
    from wlocomotion.training.student_ppo import copy_actor_into_student, make_student_ppo

    source = args.ppo_critic or args.teacher / "checkpoint.pt"
    if args.ppo_critic is not None and not source.is_file():
        raise SystemExit(f"--ppo-critic: no checkpoint at {source}")
    critic_state, base = None, {}
    if source.is_file():
        ckpt = torch.load(source, map_location=args.device, weights_only=False)
        critic_state = ckpt["critic"]
        base = {k: tuple(ckpt["config"][k]) for k in ("critic_keys", "critic_hidden")}
    warmup = args.ppo_critic_warmup if args.ppo_critic_warmup is not None else (0 if critic_state is not None else 50)
    cfg = PPOConfig(
        iterations=args.ppo_iterations,
        learning_rate=args.ppo_learning_rate,
        init_std=args.ppo_init_std,
        entropy_coeff=args.ppo_entropy_coeff,
        critic_warmup=warmup,
        time_limit_min=args.ppo_time_limit_min,
        random_episode_start=args.ppo_random_episode_start,
        seed=seed,
        **base,
    )
    print(
        f"PPO fine-tuning: {args.ppo_iterations} iterations, critic "
        + (f"from {source}" if critic_state is not None else f"fresh, {warmup} warm-up iterations")
    )
    trainer = make_student_ppo(
        env,
        student,
        cfg,
        args.run_dir / "finetune",
        critic_state=critic_state,
        estimator_lr=args.ppo_estimator_lr,
        estimator_samples=args.ppo_estimator_samples,
    )
    history = trainer.train()
    copy_actor_into_student(trainer, student)
    if args.ppo_estimator_lr > 0:  # the refitted estimator, for --estimator of a later run
        torch.save(student.estimator.state_dict(), args.run_dir / "estimator.pt")
    plot_history(
        history,
        args.run_dir / "finetune_curves.png",
        keys=("reward", "lin_vel_error", "estimator_mu_rmse", "estimator_slide_rmse_cm"),
    )
    last = history[-1] if history else {}
    return {
        "critic_from": str(source) if critic_state is not None else None,
        "critic_warmup": warmup,
        "estimator_lr": args.ppo_estimator_lr,
        "estimator_mu_rmse": last.get("estimator_mu_rmse"),
        "iterations": trainer.iteration,
        "env_steps": trainer.env_steps,
        "wall_s": last.get("wall_s"),
        "reward": last.get("reward"),
        "lin_vel_error": last.get("lin_vel_error"),
    }


if __name__ == "__main__":
    main()
