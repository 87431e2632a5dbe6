"""Distill an observable-only student (with the terrain estimator and centroid adapter) from a PPO teacher.

Usage::

    python recipes/distill_student.py                                   # cpu preset: 32 envs, ~3-6 min
    python recipes/distill_student.py --teacher runs/ppo_teacher --device cuda --num-envs 4096 --distill.iterations 30
    python recipes/distill_student.py --estimator runs/student/estimator.pt --adapter.no-adaptive   # fixed centroid
    python recipes/distill_student.py --init-student runs/student --distill.iterations 0 --ppo.iterations 1000  # PPO fine-tuning

Steps: (1) unless ``--estimator`` is given, collect decision-layer data with the teacher driving
(friction drawn from ``--env.friction-range``; ``--env.friction-range 1 1`` is the paper's μ = 1 data),
train the :class:`~wlocomotion.modules.estimator.TerrainEstimator` (α = 0.2, β = 0.8, Gaussian input
noise; ``--estimator.*``) and measure it on a held-out collection with other friction values
(``--estimator-data.heldout-friction``); (2) DAgger: the student acts, the teacher labels
(:mod:`wlocomotion.training.distill`, ``--distill.*``; ``--distill.iterations 0`` skips it, e.g. to
fine-tune an ``--init-student`` only); (2b) with ``--ppo.iterations N``, PPO fine-tuning of the student
on the task reward (:mod:`wlocomotion.training.student_ppo`; every PPO field is a ``--ppo.*`` flag; the
critic starts from ``--critic`` or the teacher's ``checkpoint.pt`` when the teacher folder has one,
else it is fitted alone for ``--ppo.critic-warmup`` iterations first); (3) export the student bundle
(policy + estimator + adapter, ``reset()``, ``height_command()``) and evaluate it against its teacher.
Writes to ``--run-dir``: ``config.yaml`` (the whole tree), ``config.json``, ``estimator.pt``,
``estimator.json``, the metrics under ``distill/`` (``--logger``), ``learning_curves.png``,
``policy.pt`` + ``deploy.json``, ``summary.json``; with fine-tuning also ``finetune/`` (PPO config,
metrics under ``ppo/``, ``checkpoint.pt``) and ``finetune_curves.png`` (``estimator.pt`` is then the
refitted estimator).
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

os.environ.setdefault("WARP_CACHE_PATH", str(Path(__file__).resolve().parent.parent / ".warp_cache"))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def main(argv=None) -> Path:
    from wlocomotion.tasks.cli import parse_recipe
    from wlocomotion.tasks.options import StudentRun

    cfg = parse_recipe(StudentRun, argv, prog=Path(__file__).name, description=__doc__.splitlines()[0])
    run, n, seed = cfg.run, cfg.run.num_envs, cfg.distill.seed

    import torch

    from wlocomotion.eval.evaluate import evaluate_tracking, make_tracking_env
    from wlocomotion.export import export_student, load_deployment
    from wlocomotion.modules.adapter import CentroidAdapter
    from wlocomotion.modules.estimator import TerrainEstimator
    from wlocomotion.modules.student import StudentPolicy
    from wlocomotion.tasks.configs import build_env, save_config
    from wlocomotion.training.distill import StudentDistiller
    from wlocomotion.training.estimation import collect_estimator_data, evaluate_estimator, train_estimator
    from wlocomotion.training.logging import plot_history

    run.run_dir.mkdir(parents=True, exist_ok=True)
    save_config(cfg, run.run_dir)
    teacher, meta = load_deployment(run.teacher)
    teacher = teacher.to(run.device)
    keys = [o["key"] for o in meta["observation"]]
    env = build_env(cfg.env, n, device=run.device, seed=seed)
    env.masked_reset = run.masked_reset
    friction = tuple(cfg.env.friction_range or (cfg.env.friction, cfg.env.friction))

    # (1) the terrain estimator
    estimator = TerrainEstimator()
    summary: dict = {"task": run.task, "preset": run.preset, "teacher": str(run.teacher), "num_envs": n}
    summary["device"], summary["masked_reset"] = run.device, run.masked_reset
    est_state = None if run.estimator is None else torch.load(run.estimator, map_location="cpu")
    if est_state is not None:
        estimator.load_state_dict(est_state)
        summary["estimator_from"] = str(run.estimator)
    if run.init_student is not None:
        summary["init_student"] = str(run.init_student)  # the estimator comes with the student's weights
    data_cfg = cfg.estimator_data
    if run.estimator is None and run.init_student is None:
        data = collect_estimator_data(
            env, teacher, keys, data_cfg.steps, friction_range=friction, seed=seed, record_every=data_cfg.record_every
        )
        curve = train_estimator(estimator, data, cfg.estimator, device=run.device)
        held = {}
        for mu in data_cfg.heldout_friction:
            test = collect_estimator_data(
                env,
                teacher,
                keys,
                max(20, data_cfg.steps // 5),
                friction_range=(mu, mu),
                seed=seed + 99,
                record_every=data_cfg.record_every,
                progress=False,
            )
            held[f"{mu:g}"] = evaluate_estimator(estimator, test, device=run.device)
        summary["estimator"] = {"train_samples": int(data["mu"].shape[0]), "curve": curve, "heldout": held}
        (run.run_dir / "estimator.json").write_text(json.dumps(summary["estimator"], indent=2))
        torch.save(estimator.state_dict(), run.run_dir / "estimator.pt")
        print(
            "estimator held-out:",
            {k: f"mu RMSE {v['mu_rmse']:.3f}, slide RMSE {100 * v['slide_rmse_m']:.2f} cm" for k, v in held.items()},
        )
        if run.estimator_only:
            (run.run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
            worst = max(held.items(), key=lambda kv: kv[1]["mu_rmse"])
            print(
                f"done: estimator on held-out friction: mu RMSE up to {worst[1]['mu_rmse']:.3f} (at mu = {worst[0]}), "
                f"against {_constant_rmse(data_cfg.heldout_friction, friction):.3f} for the constant guess "
                f"mu = {sum(friction) / 2:g} (the middle of the training range)"
            )
            return run.run_dir

    # (2) DAgger
    lo_h = float(env.command_sampler.low[4].item()) if "h_com" in cfg.env.commands.active else -0.08
    a = cfg.adapter
    adapter = CentroidAdapter(n, h_min=min(lo_h, -0.01), h_max=0.0, dt=0.1, gain=a.gain, rule=a.rule, mu_ref=a.mu_ref)
    student = StudentPolicy(
        estimator.to(run.device), adapter, history_length=cfg.env.history_length, adaptive=a.adaptive
    ).to(run.device)
    if run.init_student is not None:
        try:
            student.load_weights(
                torch.load(run.init_student / "student.pt", map_location=run.device, weights_only=True)
            )
        except ValueError as e:
            raise SystemExit(f"--init-student: {run.init_student}/student.pt: {e}") from None
        if est_state is not None:  # --estimator wins over the student's own estimator
            student.estimator.load_state_dict(est_state)
        print(
            f"initialised the student from {run.init_student}/student.pt"
            + (f", its estimator from {run.estimator}" if run.estimator is not None else "")
        )
    history = []
    if cfg.distill.iterations > 0:
        distiller = StudentDistiller(env, teacher, keys, student, cfg.distill, run.run_dir, logger=run.logger)
        history = distiller.train()
        distiller.logger.close()
        plot_history(
            [{**h, "env_steps": h["iteration"] * cfg.distill.steps_per_iteration * n} for h in history],
            run.run_dir / "learning_curves.png",
            keys=("action_mse_online", "action_mse_fit", "lin_vel_error", "falls"),
        )
    if cfg.ppo.iterations > 0:
        summary["finetune"] = _finetune(cfg, env, student)
    ckpt = run.run_dir / "student.pt"
    torch.save(student.weights(), ckpt)  # the weights only, not the per-robot buffers

    # (3) export, and evaluate the student against its teacher
    export_student(student, env, run.run_dir, source_checkpoint=ckpt)
    vx, seconds = cfg.eval.vx, cfg.eval.seconds
    eval_env = make_tracking_env(min(n, 16), vx, device=run.device, seed=seed + 1000)
    runner = student.for_batch(eval_env.num_envs).eval()
    runner.reset(torch.ones(eval_env.num_envs, dtype=torch.bool, device=run.device))
    with torch.no_grad():
        result = evaluate_tracking(eval_env, runner, ["policy"], vx=vx, seconds=seconds, reset=runner.reset)
        by_teacher = evaluate_tracking(eval_env, teacher, keys, vx=vx, seconds=seconds)
    summary.update(distill=history[-1] if history else None, eval={"vx": vx, **result}, eval_teacher=by_teacher)
    (run.run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    wrote = ["policy.pt", "deploy.json", "student.pt", "summary.json", "config.yaml"] + [
        f for f in ("estimator.pt", "finetune_curves.png") if (run.run_dir / f).is_file()
    ]
    print(f"wrote {run.run_dir}/" + ", ".join(wrote))
    print(
        f"done: at {vx:g} m/s on mu = 1 the student tracks with a speed error of {result['speed_error']:.3f} m/s "
        f"(mean speed {result['mean_speed']:.3f} m/s, {result['falls']} falls), its teacher "
        f"{by_teacher['speed_error']:.3f} m/s ({by_teacher['mean_speed']:.3f} m/s, {by_teacher['falls']} falls)"
    )
    return run.run_dir


def _write_snapshot(trainer, student, env, out, metrics) -> None:
    """A student bundle of the fine-tuning as it is now: the trainer's mean policy in a copy of ``student``
    (whose refitted estimator it shares by value), ``checkpoint.pt`` (critic included, for ``--critic``) and
    ``summary.json`` (``finetune.action_std``, for ``--ppo.init-std``)."""
    import torch

    from wlocomotion.export import export_student
    from wlocomotion.training.student_ppo import copy_actor_into_student

    snap = student.for_batch(1)
    copy_actor_into_student(trainer, snap)
    out.mkdir(parents=True, exist_ok=True)
    torch.save(snap.weights(), out / "student.pt")
    export_student(snap, env, out, source_checkpoint=trainer.save(out / "checkpoint.pt"))
    scalars = {k: v for k, v in metrics.items() if isinstance(v, (int, float))}
    (out / "summary.json").write_text(json.dumps({"finetune": {"iteration": trainer.iteration, **scalars}}, indent=2))


def _constant_rmse(heldout, friction) -> float:
    """The mu RMSE over the held-out values of always guessing the middle of the training range."""
    guess = sum(friction) / 2
    return max(abs(mu - guess) for mu in heldout)


def _finetune(cfg, env, student) -> dict:
    """Step (2b): PPO on the student (critic from the teacher's checkpoint.pt when there is one)."""
    import torch

    from wlocomotion.training.logging import plot_history
    from wlocomotion.training.student_ppo import copy_actor_into_student, make_student_ppo

    run, ppo, ft = cfg.run, cfg.ppo, cfg.finetune
    source = run.critic_source()
    critic_state = (
        torch.load(source, map_location=run.device, weights_only=False)["critic"] if source.is_file() else None
    )
    print(
        f"PPO fine-tuning: {ppo.iterations} iterations, critic "
        + (f"from {source}" if critic_state is not None else f"fresh, {ppo.critic_warmup} warm-up iterations")
    )
    trainer = make_student_ppo(
        env,
        student,
        ppo,
        run.run_dir / "finetune",
        critic_state=critic_state,
        estimator_lr=ft.estimator_lr,
        estimator_samples=ft.estimator_samples,
        fixed_fraction=ft.fixed_fraction,
        logger=run.logger,
    )
    every = ft.snapshot_interval

    def snapshot(trainer, metrics):
        if trainer.iteration % every == 0:
            _write_snapshot(trainer, student, env, run.run_dir / "snapshots" / f"{trainer.iteration:06d}", metrics)

    history = trainer.train(on_iteration=snapshot if every else None)
    trainer.logger.close()
    copy_actor_into_student(trainer, student)
    if ft.estimator_lr > 0:  # the refitted estimator, for --estimator of a later run
        torch.save(student.estimator.state_dict(), run.run_dir / "estimator.pt")
    plot_history(
        history,
        run.run_dir / "finetune_curves.png",
        keys=(
            "reward",
            "lin_vel_error",
            "ice/lin_vel_error",
            "ice/fall_rate",
            "estimator_mu_rmse",
            "estimator_slide_rmse_cm",
        ),
    )
    last = history[-1] if history else {}
    return {
        "critic_from": str(source) if critic_state is not None else None,
        "critic_warmup": ppo.critic_warmup,
        "estimator_lr": ft.estimator_lr,
        "fixed_fraction": ft.fixed_fraction,
        "estimator_mu_rmse": last.get("estimator_mu_rmse"),
        "iterations": trainer.iteration,
        "env_steps": trainer.env_steps,
        "wall_s": last.get("wall_s"),
        "reward": last.get("reward"),
        "lin_vel_error": last.get("lin_vel_error"),
        "action_std": last.get("action_std"),  # the exploration std to continue from (--ppo.init-std)
    }


if __name__ == "__main__":
    main()
