"""Refit a student's terrain estimator offline on the student's own closed-loop gait.

Usage::

    python recipes/refit_estimator.py --student runs/student --out runs/student_refit

The student (with its adapter, observation noise on) drives ``--num-envs`` robots for ``--seconds`` at
``--vx``, the friction of every robot drawn from ``--friction-range`` every ``--friction-interval-s``;
every ``--record-every``-th step gives a labelled sample (:func:`wlocomotion.training.estimation.collect_estimator_data`).
A copy of the student's estimator is fitted on them for ``--epochs`` with the paper's loss
(:func:`~wlocomotion.training.estimation.train_estimator`); held-out rollouts at each ``--heldout-frictions`` μ
measure both estimators. Writes the student with the refitted estimator (``student.pt``, ``deploy.json``) and
``summary.json`` (held-out μ RMSE and mean μ_est, before and after) to ``--out``.

Why offline: during PPO the estimator is refitted on a few hundred samples per iteration
(``--finetune.estimator-samples``), which may not follow a gait that changes; here it sees tens of thousands.
The policy was trained with the old estimator's outputs, so a student whose estimate changes much should be
fine-tuned again with the new estimator (``distill_student.py --init-student <out>``).
"""

from __future__ import annotations

import copy
import json
import os
import shutil
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

os.environ.setdefault("WARP_CACHE_PATH", str(Path(__file__).resolve().parent.parent / ".warp_cache"))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from wlocomotion.training.run_dir import UsageError


@dataclass
class Options:
    """Refit a student's terrain estimator offline on the student's own closed-loop gait."""

    student: Path
    """A distill_student run folder (``student.pt`` + ``deploy.json``)."""
    out: Path = Path("runs/student_refit")
    """Output folder: the student with the refitted estimator."""
    num_envs: int = 128
    """Robots of the training rollout."""
    seconds: float = 30.0
    """Length of the training rollout [s]."""
    vx: float = 1.5
    """Forward speed command [m/s]."""
    friction_range: tuple[float, float] = (0.05, 1.0)
    """Uniform range of each robot's friction in the training rollout."""
    friction_interval_s: float = 2.0
    """A new friction for every robot after this long [s]."""
    record_every: int = 5
    """Keep every n-th control step as a sample."""
    heldout_frictions: tuple[float, ...] = (0.05, 0.2, 1.0)
    """Friction of each held-out rollout."""
    heldout_envs: int = 32
    """Robots per held-out rollout."""
    heldout_seconds: float = 10.0
    """Length of each held-out rollout [s]."""
    epochs: int = 20
    """Passes over the training samples."""
    learning_rate: float = 1e-3
    """Adam learning rate."""
    device: str = "cpu"
    """Torch device: ``cpu``, ``cuda`` or ``cuda:N``."""

    def check(self) -> None:
        for name in ("student.pt", "deploy.json"):
            if not (self.student / name).is_file():
                raise UsageError(f"--student {self.student}: no {name}")
        lo, hi = self.friction_range
        if not 0 < lo <= hi:
            raise UsageError(f"--friction-range {lo:g} {hi:g}: need 0 < low <= high")
        if self.out.resolve() == self.student.resolve():
            raise UsageError(f"--out {self.out}: must differ from --student")


def main(argv=None) -> Path:
    from wlocomotion.tasks.cli import parse_options, quiet_warp

    args = parse_options(
        Options,
        argv,
        prog=Path(__file__).name,
        description=__doc__.splitlines()[0],
        positive=(
            "num_envs",
            "seconds",
            "friction_interval_s",
            "record_every",
            "heldout_envs",
            "heldout_seconds",
            "epochs",
            "learning_rate",
        ),
        non_negative=("heldout_frictions",),
        outputs=("out",),
    )
    import torch

    quiet_warp()
    from wlocomotion.eval.evaluate import make_tracking_env
    from wlocomotion.modules.student import load_student
    from wlocomotion.training.estimation import (
        EstimatorTrainConfig,
        collect_estimator_data,
        evaluate_estimator,
        train_estimator,
    )

    def rollout(n: int, seconds: float, friction_range, seed: int) -> dict:
        env = make_tracking_env(n, args.vx, device=args.device, obs_noise=1.0, seed=seed, history_length=50)
        student = load_student(args.student, n, args.device)
        student.reset(torch.ones(n, dtype=torch.bool, device=args.device))
        steps = round(seconds / env.world.control_dt)
        with torch.no_grad():
            return collect_estimator_data(
                env,
                student,
                ["policy"],
                steps,
                friction_range=friction_range,
                friction_interval=max(1, round(args.friction_interval_s / env.world.control_dt)),
                seed=seed,
                record_every=args.record_every,
                reset=student.reset,
                height_command=student.height_command if student.adaptive else None,
            )

    train = rollout(args.num_envs, args.seconds, args.friction_range, seed=1)
    heldout = {
        mu: rollout(args.heldout_envs, args.heldout_seconds, (mu, mu), seed=2 + i)
        for i, mu in enumerate(args.heldout_frictions)
    }
    student = load_student(args.student, 1, args.device)

    def measure(estimator) -> dict:
        keep = ("mu_rmse", "mu_est_mean", "samples")
        return {
            f"{mu:g}": {k: v for k, v in evaluate_estimator(estimator, data, device=args.device).items() if k in keep}
            for mu, data in heldout.items()
        }

    before = measure(student.estimator)
    refitted = copy.deepcopy(student.estimator).requires_grad_(True)
    curve = train_estimator(
        refitted, train, EstimatorTrainConfig(epochs=args.epochs, learning_rate=args.learning_rate), device=args.device
    )
    refitted.requires_grad_(False)
    after = measure(refitted)

    args.out.mkdir(parents=True, exist_ok=True)
    state = torch.load(args.student / "student.pt", map_location="cpu", weights_only=True)
    for name, value in refitted.state_dict().items():
        state[f"estimator.{name}"] = value.detach().cpu().clone()
    torch.save(state, args.out / "student.pt")
    shutil.copy(args.student / "deploy.json", args.out / "deploy.json")
    constant = (args.friction_range[1] - args.friction_range[0]) / 12**0.5  # RMSE of guessing the mean
    summary = {
        "student": str(args.student),
        "options": {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(args).items()},
        "train_samples": int(train["mu"].shape[0]),
        "train_mu_rmse_constant_guess": constant,
        "train_mu_rmse": {
            "before": evaluate_estimator(student.estimator, train, device=args.device)["mu_rmse"],
            "after": evaluate_estimator(refitted, train, device=args.device)["mu_rmse"],
        },
        "heldout": {"before": before, "after": after},
        "curve": curve,
    }
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    for mu in before:
        b, a = before[mu], after[mu]
        print(
            f"mu {mu:<5} mu_est {b['mu_est_mean']:.3f} -> {a['mu_est_mean']:.3f}, RMSE {b['mu_rmse']:.3f} -> {a['mu_rmse']:.3f}"
        )
    print(f"wrote {args.out}/student.pt, deploy.json, summary.json")
    return args.out


if __name__ == "__main__":
    main()
