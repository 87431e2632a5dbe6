"""The recipes' own config sections: the run (device, envs, folder, task ...) and the evaluations.

These dataclasses hold plain values only and this module imports neither torch nor the simulator:
a recipe parses and checks its ``run`` section before those imports
(:func:`wlocomotion.tasks.cli.parse_recipe`). The env and algorithm sections are the library's own
configs (:class:`~wlocomotion.envs.GaitTrotEnvConfig`, :class:`~wlocomotion.training.PPOConfig` ...),
put together per recipe in :mod:`wlocomotion.tasks.configs`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar, Literal

from ..training.run_dir import UsageError

__all__ = [
    "RunOptions",
    "TrainRun",
    "TeacherRun",
    "SlopeRun",
    "StudentRun",
    "TrackingEval",
    "SlopeEval",
    "EstimatorData",
    "AdapterOptions",
    "FinetuneOptions",
    "StudentEval",
]


def _checkpoint_of(path: Path, flag: str) -> Path:
    """``path`` itself, or its ``checkpoint.pt`` when it is a run folder; refused if there is none."""
    ckpt = path / "checkpoint.pt" if path.is_dir() else path
    if not ckpt.is_file():
        raise UsageError(f"{flag} {path}: no checkpoint at {ckpt}")
    return ckpt


@dataclass
class RunOptions:
    """Where and how the run goes (the flags without a prefix)."""

    recipe: ClassVar[str] = ""
    """The recipe (file name in ``recipes/``) these options belong to."""

    task: str = ""
    """Named task: the env and algorithm presets this run starts from (``--list-tasks`` shows them)."""
    list_tasks: bool = False
    """Print the named tasks of this recipe and exit."""
    preset: Literal["cpu", "cuda"] | None = None
    """The task's preset: ``cpu`` (small, finishes on a laptop) or ``cuda`` (the sources' scale). Default:
    the kind of ``--device`` (``--preset cuda --help`` shows the CUDA defaults on any machine)."""
    device: str = "cpu"
    """Torch device: ``cpu``, ``cuda`` or ``cuda:N``."""
    num_envs: int = 64
    """Parallel envs (simulated robots)."""
    run_dir: Path = Path("runs/run")
    """The run folder: config, metrics, checkpoints, exported policy, summary."""
    overwrite: bool = False
    """Replace the run in ``--run-dir`` (its checkpoints, metric logs and summary are deleted first)."""
    logger: Literal["csv", "tensorboard", "wandb"] = "csv"
    """Metric logger: CSV files, TensorBoard event files (``tensorboard --logdir <run-dir>``) or a W&B run
    under ``<run-dir>/wandb`` (``WANDB_MODE=offline`` for no network)."""

    def resolved_preset(self) -> str:
        """``preset``, or the device's kind when it is not given."""
        return self.preset or ("cuda" if self.device.startswith("cuda") else "cpu")

    def resolved_task(self) -> str:
        """``task``; a recipe whose default task depends on the preset resolves an empty one here."""
        return self.task

    def check(self) -> None:
        """Refuse option combinations the run cannot start with (:class:`UsageError`)."""

    def sources(self) -> list[Path]:
        """Files the run reads (refused if ``--overwrite`` would delete them)."""
        return []


@dataclass
class TrainRun(RunOptions):
    """Where and how the run goes (the flags without a prefix)."""

    resume: bool = False
    """Continue the run in ``--run-dir`` from its ``checkpoint.pt``, with the settings saved in its
    ``config.yaml`` (flags given now override them)."""
    init_from: Path | None = None
    """Warm start: the networks of this ``checkpoint.pt`` (or run folder holding one), trained afresh on
    this run's task; their sizes come from that run's saved config."""
    distributed: bool = False
    """Data-parallel over torchrun's processes (one GPU each; gloo on the CPU); ``--num-envs`` is per rank."""
    tf32: bool = True
    """TF32 matrix products on CUDA (``torch.backends.cuda.matmul.allow_tf32``: float32 storage, 10-bit
    mantissa products; JAX's default on NVIDIA GPUs). On by default: both updates are bound by float32 matrix
    products, which TF32 runs on tensor cores. The teacher reaches its tracking target no later than with
    float32 products, and TD3 with compiled objectives makes 1.66x the critic updates per second at the
    ``cuda`` preset's mini-batch of 1024 on an H200 (docs/performance.md). ``--no-tf32`` for float32
    products. No effect on the CPU."""
    masked_reset: bool = False
    """Reset the envs that are done with the env's masked reset on every step (``LocomotionEnv.masked_reset``:
    recorded as CUDA graphs on CUDA) instead of TorchRL's ``maybe_reset``, whose ``done.any()`` makes the
    host wait for the GPU on every step. The same resets (tests/test_masked_reset.py); on CUDA it collects
    PPO's batches in half the time or less (docs/performance.md). On in the ``cuda`` presets; on the CPU,
    where nothing waits for a device, it is eager work on every step and stays off."""

    def check(self) -> None:
        if self.init_from is not None:
            if self.resume:
                raise UsageError(
                    "--init-from starts a new run from another run's networks; it cannot be combined with --resume"
                )
            _checkpoint_of(self.init_from, "--init-from")

    def init_checkpoint(self) -> Path | None:
        """The checkpoint ``--init-from`` names (the file, or the run folder's ``checkpoint.pt``)."""
        return None if self.init_from is None else _checkpoint_of(self.init_from, "--init-from")

    def sources(self) -> list[Path]:
        return [] if self.init_from is None else [self.init_checkpoint()]


@dataclass
class TeacherRun(TrainRun):
    """Where and how the run goes (the flags without a prefix)."""

    recipe: ClassVar[str] = "ppo_teacher"
    task: str = "Trot12-Gait-Flat"
    """Named task: the env and algorithm presets this run starts from (``--list-tasks`` shows them)."""
    run_dir: Path = Path("runs/ppo_teacher")
    """The run folder: config, metrics, checkpoints, exported policy, summary."""


@dataclass
class SlopeRun(TrainRun):
    """Where and how the run goes (the flags without a prefix)."""

    recipe: ClassVar[str] = "td3_slope"
    task: str = ""
    """Named task: the env and algorithm presets this run starts from (``--list-tasks`` shows them). Default:
    ``SpotDog-Slope-9`` on the ``cpu`` preset, the 0/5/9° mixture ``SpotDog-Slopes-0-5-9`` on ``cuda``."""
    run_dir: Path = Path("runs/td3_slope")
    """The run folder: config, metrics, checkpoints, exported policy, summary."""
    eval_only: bool = False
    """With ``--resume``: no training; evaluate, export and walk the hill course with the checkpoint's actors."""

    def resolved_task(self) -> str:
        return self.task or ("SpotDog-Slopes-0-5-9" if self.resolved_preset() == "cuda" else "SpotDog-Slope-9")

    def check(self) -> None:
        super().check()
        if self.eval_only and not self.resume:
            raise UsageError("--eval-only needs --resume (it evaluates the checkpoint in --run-dir)")


@dataclass
class StudentRun(RunOptions):
    """Where and how the run goes (the flags without a prefix)."""

    recipe: ClassVar[str] = "distill_student"
    task: str = "Trot12-Student-Friction"
    """Named task: the env and algorithm presets this run starts from (``--list-tasks`` shows them)."""
    run_dir: Path = Path("runs/student")
    """The run folder: config, metrics, estimator, student, exported bundle, summary."""
    teacher: Path = Path(__file__).resolve().parents[2] / "docs/results/models/trot_teacher"
    """The exported teacher bundle (``policy.pt`` + ``deploy.json``; its ``checkpoint.pt``, when there
    is one, gives the fine-tuning's critic)."""
    estimator: Path | None = None
    """A trained ``estimator.pt`` (skips step 1); with ``--init-student`` it replaces that student's estimator."""
    init_student: Path | None = None
    """Warm start: the student (policy and estimator) of this distill_student run folder's ``student.pt``,
    e.g. to adapt it to a new teacher (skips step 1)."""
    estimator_only: bool = False
    """Stop after step 1 (train and test the estimator; with ``--env.friction-range 1 1``, the paper's data)."""
    masked_reset: bool = False
    """Reset the envs that are done with the env's masked reset on every step (``LocomotionEnv.masked_reset``:
    recorded as CUDA graphs on CUDA) instead of TorchRL's ``maybe_reset``, whose ``done.any()`` makes the
    host wait for the GPU on every step. The same resets (tests/test_masked_reset.py); on CUDA it collects
    PPO's batches in half the time or less (docs/performance.md). On in the ``cuda`` presets; on the CPU,
    where nothing waits for a device, it is eager work on every step and stays off."""
    critic: Path | None = None
    """``checkpoint.pt`` whose critic starts the PPO fine-tuning (default: the teacher's, when the teacher
    folder has one), e.g. ``<earlier run>/finetune/checkpoint.pt`` to continue a fine-tuning."""

    def check(self) -> None:
        if not (self.teacher / "deploy.json").is_file():
            raise UsageError(f"--teacher {self.teacher}: no deploy.json (an exported bundle folder)")
        if self.estimator_only and self.estimator is not None:
            raise UsageError(
                "--estimator-only trains an estimator; it cannot be combined with --estimator (a trained one)"
            )
        if self.init_student is not None and self.estimator_only:
            raise UsageError(
                "--init-student is a warm start of the student (step 2); it cannot be combined with --estimator-only"
            )
        if self.init_student is not None and not (self.init_student / "student.pt").is_file():
            raise UsageError(f"--init-student {self.init_student}: no student.pt there")
        for flag, path in (("--estimator", self.estimator), ("--critic", self.critic)):
            if path is not None and not path.is_file():
                raise UsageError(f"{flag} {path}: no such file")

    def critic_source(self) -> Path:
        """The checkpoint whose critic starts the fine-tuning: ``--critic`` or the teacher's."""
        return self.critic or self.teacher / "checkpoint.pt"

    def sources(self) -> list[Path]:
        student = self.init_student and self.init_student / "student.pt"
        return [p for p in (self.estimator, self.critic, student) if p is not None]


@dataclass
class TrackingEval:
    """Evaluation of the mean action at a fixed forward command (periodic, and the closing line's)."""

    interval: int = 0
    """Evaluate every n iterations and at the end (0: only at the end); its time is excluded from ``wall_s``."""
    vx: float = 1.5
    """Forward command of the evaluation [m/s]."""
    seconds: float = 10.0
    """Length of the evaluation [s]."""
    num_envs: int = 8
    """Evaluation envs."""
    target_error: float = 0.1
    """Tracking target [m/s]: the first periodic evaluation with speed_error <= this and no fall is reported
    as time-to-target in summary.json."""


@dataclass
class SlopeEval:
    """Evaluations of the slope walk: periodic (the best evaluated actor is the one exported), final, hill course."""

    seconds: float = 10.0
    """Length of the final evaluation [s] (more than the 1 s settling time)."""
    periodic_seconds: float = 5.0
    """Length of the evaluations every ``--algo.eval-interval`` batches [s] (more than the 1 s settling time)."""
    hill: bool = True
    """Walk the hill course and trace x, height, roll, pitch and yaw (``hill.png``, ``hill.csv``; the thesis' Figure 24)."""
    hill_seconds: float = 60.0
    """Time limit of the hill-course walk [s]."""


@dataclass
class EstimatorData:
    """Step 1's data: the teacher walks, the terrain estimator learns friction and slide from the history."""

    steps: int = 300
    """Control steps of estimator training data."""
    record_every: int = 1
    """Keep the samples of every n-th step (fewer on CUDA: memory)."""
    heldout_friction: tuple[float, ...] = (0.1, 0.5, 0.9)
    """Friction values of the held-out estimator test."""


@dataclass
class AdapterOptions:
    """The centroid adapter: the decision layer's rule from the estimate to the h_com command."""

    adaptive: bool = True
    """Adapt the centroid height (off: fixed centroid, Table 4's baseline)."""
    gain: float = 0.02
    """c [m per unit relative slide deviation; with rule ``friction``: m of lowering at mu_est = 0]; the
    paper gives no value."""
    rule: Literal["slide", "friction"] = "slide"
    """``slide``: the paper's rule (relative slide deviation); ``friction``: lower by c·(1 − mu_est/mu_ref)."""
    mu_ref: float = 0.5
    """mu_ref of rule ``friction``."""


@dataclass
class FinetuneOptions:
    """PPO fine-tuning of the student after DAgger (``--ppo.iterations N``; 0: none)."""

    estimator_lr: float = 3e-4
    """Refit the estimator on every fine-tuning batch at this learning rate, so that it follows the changing
    gait (0: keep it frozen)."""
    estimator_samples: int = 256
    """Labelled samples of each fine-tuning batch the estimator refit uses (in steps of 512). With 4096 envs
    the default's one Adam step per iteration leaves the estimator blind (training μ RMSE 0.25, about that of
    guessing the mean of U(0.05, 1)); 8192 kept it reading the friction (held-out RMSE 0.09–0.19) at a quarter
    fewer PPO iterations in the same time (docs/results/table4_experiments.md)."""
    snapshot_interval: int = 0
    """Every this many PPO iterations also write the student as it is then to ``snapshots/<iteration>/``
    (a student bundle with the trainer's ``checkpoint.pt`` and ``summary.json``; 0: none). A fine-tuning can
    lose a rare case such as ice while its batch means still improve (``ice/*`` metrics), so a later
    evaluation may pick an earlier student; ``--critic`` and ``--ppo.init-std`` continue from one."""
    fixed_fraction: float = 0.0
    """Fraction of the envs (a fixed random subset) that run with a fixed centroid during fine-tuning: the
    adapter is off there and h_com stays at 0, Table 4's baseline. Without it PPO only ever runs the policy
    lowered by the adapter, and with a fixed centroid it may fall."""


@dataclass
class StudentEval:
    """The final evaluation of the student (and of its teacher, the baseline) on mu = 1."""

    vx: float = 1.0
    """Forward command [m/s]."""
    seconds: float = 10.0
    """Length [s] (more than the 1 s settling time)."""
