"""The training recipes' config trees and their presets.

One tree per recipe: ``run`` (:mod:`wlocomotion.tasks.options`), ``env`` and the algorithm (the
library's own config dataclasses), and the recipe's evaluations. A task of :mod:`wlocomotion.tasks`
names a builder here with its arguments; a builder returns the tree of a preset, ``"cpu"`` (a first
run that finishes in minutes on two cores and visibly learns) or ``"cuda"`` (the sources' scale).
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, ClassVar

import tyro

from ..envs import GaitTrotEnvConfig, SpotDogSlopeEnvConfig
from ..envs.gait_trot import default_commands
from ..gait.trajectory import LONG_STEPS, TrajectoryConfig
from ..training.distill import DistillConfig
from ..training.estimation import EstimatorTrainConfig
from ..training.ppo import PPOConfig
from ..training.run_dir import UsageError
from ..training.td3 import TD3Config
from .options import (
    AdapterOptions,
    EstimatorData,
    FinetuneOptions,
    SlopeEval,
    SlopeRun,
    StudentEval,
    StudentRun,
    TeacherRun,
    TrackingEval,
)

__all__ = [
    "TeacherConfig",
    "SlopeConfig",
    "StudentConfig",
    "teacher",
    "slope",
    "student",
    "slope_worlds",
    "build_env",
    "save_config",
    "saved_config",
    "overlay",
]

_EVAL_SETTLE_S = 1.0  # start-up excluded from the slope and tracking evaluations [s]


def _check_longer_than_settling(flag: str, seconds: float) -> None:
    if seconds <= _EVAL_SETTLE_S:
        raise UsageError(f"{flag} {seconds:g}: must exceed the {_EVAL_SETTLE_S:g} s settling time of the evaluation")


@dataclass
class TeacherConfig:
    """Train a privileged PPO teacher on GaitTrotEnv, the paper's execution layer (Table 3 hyper-parameters)."""

    run: Annotated[TeacherRun, tyro.conf.OmitArgPrefixes] = field(default_factory=TeacherRun)
    env: GaitTrotEnvConfig = field(default_factory=GaitTrotEnvConfig)
    algo: PPOConfig = field(default_factory=PPOConfig)
    eval: TrackingEval = field(default_factory=TrackingEval)

    positive: ClassVar = (
        "algo.iterations",
        "algo.steps_per_env",
        "algo.save_interval",
        "algo.num_minibatches",
        "algo.epochs",
        "eval.num_envs",
        "eval.seconds",
    )
    non_negative: ClassVar = ("eval.interval", "algo.critic_warmup", "algo.time_limit_min", "env.obs_noise")
    network_fields: ClassVar = ("algo.actor_hidden", "algo.critic_hidden", "algo.actor_keys", "algo.critic_keys")
    """What ``--init-from`` takes from the source run: the networks' shapes."""

    def check(self) -> None:
        _check_longer_than_settling("--eval.seconds", self.eval.seconds)


@dataclass
class SlopeConfig:
    """Train SpotDog with TD3 to walk up a slope through the trajectory generator (thesis Table 2 hyper-parameters).

    ``--env.slope-deg`` takes one value or several: with several, one policy trains on all of them
    (world i gets the (i mod n)-th), e.g. ``0 5 9`` for a policy that also walks the hill.
    """

    run: Annotated[SlopeRun, tyro.conf.OmitArgPrefixes] = field(default_factory=SlopeRun)
    env: SpotDogSlopeEnvConfig = field(default_factory=SpotDogSlopeEnvConfig)
    algo: TD3Config = field(default_factory=TD3Config)
    eval: SlopeEval = field(default_factory=SlopeEval)

    positive: ClassVar = (
        "algo.total_steps",
        "algo.steps_per_env",
        "algo.save_interval",
        "algo.batch_size",
        "algo.buffer_size",
        "algo.policy_delay",
        "eval.hill_seconds",
    )
    non_negative: ClassVar = ("algo.init_random_steps", "algo.updates_per_step", "algo.eval_interval")
    network_fields: ClassVar = (
        "algo.actor_hidden",
        "algo.critic_hidden",
        "algo.action_dims",
        "algo.obs_scale",
        "algo.prior",
        "algo.prior_step_length",
        "algo.prior_gain",
    )

    def slopes(self) -> list[float]:
        """The training slopes [deg], one or several."""
        s = self.env.slope_deg
        return [float(v) for v in s] if isinstance(s, (tuple, list)) else [float(s)]

    def check(self) -> None:
        for name in ("seconds", "periodic_seconds"):
            _check_longer_than_settling("--eval." + name.replace("_", "-"), getattr(self.eval, name))
        if len(self.slopes()) > self.run.num_envs:
            raise UsageError(
                f"--env.slope-deg has {len(self.slopes())} values but there are only {self.run.num_envs} envs"
            )


@dataclass
class StudentConfig:
    """Distill an observable-only student (with the terrain estimator and centroid adapter) from a PPO teacher."""

    run: Annotated[StudentRun, tyro.conf.OmitArgPrefixes] = field(default_factory=StudentRun)
    env: GaitTrotEnvConfig = field(default_factory=GaitTrotEnvConfig)
    estimator_data: EstimatorData = field(default_factory=EstimatorData)
    estimator: EstimatorTrainConfig = field(default_factory=EstimatorTrainConfig)
    adapter: AdapterOptions = field(default_factory=AdapterOptions)
    distill: DistillConfig = field(default_factory=DistillConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    finetune: FinetuneOptions = field(default_factory=FinetuneOptions)
    eval: StudentEval = field(default_factory=StudentEval)

    positive: ClassVar = (
        "distill.steps_per_iteration",
        "distill.epochs",
        "distill.batch_size",
        "distill.max_samples",
        "estimator_data.steps",
        "estimator_data.record_every",
        "estimator.epochs",
        "env.history_length",
        "eval.seconds",
        "finetune.estimator_samples",
    )
    non_negative: ClassVar = (
        "distill.iterations",
        "estimator_data.heldout_friction",
        "ppo.iterations",
        "ppo.learning_rate",
        "ppo.critic_warmup",
        "ppo.time_limit_min",
        "finetune.estimator_lr",
        "finetune.snapshot_interval",
    )
    network_fields: ClassVar = ()

    def adopt_sources(self, run: StudentRun) -> None:
        """The fine-tuning's critic keeps the shapes saved with its checkpoint (``run.critic_source()``);
        a fresh one (no checkpoint) is fitted alone for 50 iterations first."""
        source = run.critic_source()
        if source.is_file():
            self.ppo = overlay(self.ppo, saved_config(source).get("algo", {}), only=("critic_keys", "critic_hidden"))
        self.ppo.critic_warmup = 0 if source.is_file() else 50

    def check(self) -> None:
        if self.distill.iterations == 0 and self.run.init_student is None:
            raise UsageError("--distill.iterations 0 skips DAgger; it needs a distilled --init-student to fine-tune")
        fixed = self.finetune.fixed_fraction
        if not 0.0 <= fixed < 1.0:
            raise UsageError(f"--finetune.fixed-fraction {fixed:g}: must be in [0, 1)")
        if fixed > 0 and not self.adapter.adaptive:
            raise UsageError(
                f"--finetune.fixed-fraction {fixed:g}: needs an adaptive student (with --adapter.no-adaptive "
                "every env runs a fixed centroid)"
            )
        _check_longer_than_settling("--eval.seconds", self.eval.seconds)


# ---------------------------------------------------------------------------------------------- presets
def _gait_env(vx, vy, wz, **fields) -> GaitTrotEnvConfig:
    commands = default_commands()
    commands.ranges.update(vx=vx, vy=vy, wz=wz)
    return GaitTrotEnvConfig(commands=commands, obs_noise=1.0, **fields)


def teacher(preset: str, *, friction_range: tuple[float, float] | None = None) -> TeacherConfig:
    """The PPO teacher. ``cpu``: 64 envs, forward commands only (v_x in [0, 1.5]), 450 iterations of a
    smaller network, ~7-10 min on 2 cores (docs/results/ppo_teacher_cpu.md); ``cuda``: Table 3's 4096 envs
    and 1500 iterations, the full command ranges, an evaluation every 25 iterations, the masked reset."""
    if preset == "cuda":
        return TeacherConfig(
            run=TeacherRun(num_envs=4096, masked_reset=True),
            env=_gait_env((-1.0, 2.0), (-0.5, 0.5), (-1.0, 1.0), friction_range=friction_range),
            algo=PPOConfig(iterations=1500),
            eval=TrackingEval(interval=25, num_envs=64),
        )
    return TeacherConfig(
        run=TeacherRun(num_envs=64),
        env=_gait_env((0.0, 1.5), (0.0, 0.0), (0.0, 0.0), friction_range=friction_range),
        algo=PPOConfig(iterations=450, actor_hidden=(256, 128, 64), critic_hidden=(256, 128, 64)),
        eval=TrackingEval(interval=0, num_envs=8),
    )


_TABLE2 = dict(  # the thesis' Table 2
    batch_size=256,
    gamma=0.9995,
    tau=0.005,
    policy_noise=0.2,
    noise_clip=0.1,
    policy_delay=2,
    actor_hidden=(600, 400),
    critic_hidden=(600, 400),
    learning_rate=1e-4,
    buffer_size=1_000_000,
)
# chosen here, not the thesis': legged_gym's friction and added-mass ranges, ±10 % motor strength, ±1° sensor noise
_RANDOMISATION = dict(
    friction_range=(0.5, 1.25), added_mass_range=(-1.0, 1.0), motor_strength_range=(0.9, 1.1), obs_noise_deg=1.0
)


def slope(preset: str, *, slope_deg: float | tuple[float, ...] = 9.0, table2: bool = False) -> SlopeConfig:
    """TD3 on SpotDog.

    ``cpu``: 16 envs, no randomisation, TD3Config's defaults, 100k transitions, ~6-10 min. ``cuda``: 1024
    worlds with friction U(0.5, 1.25) per reset, added base mass U(−1, 1) kg and motor strength U(0.9, 1.1)
    per world and ±1° observation noise, the masked reset, step lengths 0.02–0.18 m (``LONG_STEPS``); batches
    of 1024 × 8 transitions, mini-batch 1024, 1/8 update per transition (1024 updates, 32 recorded chunks of
    32, per batch) with compiled objectives (``compile_update``), 5 M transitions, γ 0.99, OU exploration 0.3,
    no random warm-up, an evaluation every 50 batches (where and why this departs from Table 2:
    docs/results/spotdog.md, "Training settings"). ``table2``: the thesis' Table 2 and one update per
    transition, 150k transitions (its 100–150 episodes of 20 s), on either preset's worlds.
    """
    slopes = slope_deg if isinstance(slope_deg, tuple) else (slope_deg,)
    terrain = "slope" if max(slopes) > 0 else "flat"
    if table2:
        algo = TD3Config(**_TABLE2, updates_per_step=1.0, total_steps=150_000, eval_interval=0)
        env = SpotDogSlopeEnvConfig(terrain=terrain, slope_deg=slope_deg)
        return SlopeConfig(run=SlopeRun(num_envs=16), env=env, algo=algo)
    if preset == "cuda":
        algo = TD3Config(
            total_steps=5_000_000,
            steps_per_env=8,
            batch_size=1024,
            updates_per_step=1 / 8,  # every transition enters ~128 mini-batches; at 1/64 (16) a run did not learn
            buffer_size=2_000_000,
            gamma=0.99,
            exploration="ou",
            exploration_noise=0.3,
            init_random_steps=0,
            eval_interval=50,
            compile_update=True,  # with --tf32 (the run's default): 2,417 against 1,453 updates/s (performance.md)
        )
        trajectory = TrajectoryConfig(**LONG_STEPS)
        env = SpotDogSlopeEnvConfig(terrain=terrain, slope_deg=slope_deg, trajectory=trajectory, **_RANDOMISATION)
        return SlopeConfig(run=SlopeRun(num_envs=1024, masked_reset=True), env=env, algo=algo)
    env = SpotDogSlopeEnvConfig(terrain=terrain, slope_deg=slope_deg)
    return SlopeConfig(run=SlopeRun(num_envs=16), env=env, algo=TD3Config(total_steps=100_000, eval_interval=0))


def student(preset: str) -> StudentConfig:
    """Estimator, DAgger and (with ``--ppo.iterations N``) PPO fine-tuning of the student. ``cpu``: 32 envs,
    8 DAgger rounds of 100 steps, ~3-6 min; ``cuda``: 4096 envs, 20 rounds of 200 steps, the masked reset."""
    cuda = preset == "cuda"
    return StudentConfig(
        run=StudentRun(num_envs=4096 if cuda else 32, masked_reset=cuda),
        env=_gait_env((0.5, 1.5), (0.0, 0.0), (0.0, 0.0), friction_range=(0.05, 1.0), history_length=50),
        estimator_data=EstimatorData(steps=1000 if cuda else 300, record_every=10 if cuda else 1),
        estimator=EstimatorTrainConfig(epochs=3),
        distill=DistillConfig() if cuda else DistillConfig(iterations=8, steps_per_iteration=100),
        ppo=PPOConfig(iterations=0, learning_rate=1e-4, init_std=0.5, entropy_coeff=0.0),
    )


def slope_worlds(slopes: list[float], n: int) -> float | tuple[float, ...]:
    """``SpotDogSlopeEnvConfig.slope_deg`` for ``n`` worlds: the one slope, or the values cycled over the worlds."""
    return slopes[0] if len(slopes) == 1 else tuple(slopes[i % len(slopes)] for i in range(n))


def build_env(env: GaitTrotEnvConfig | SpotDogSlopeEnvConfig, num_envs: int, *, device: str, seed: int, **overrides):
    """The env of an ``env`` section (a copy of it, with ``overrides``): a GaitTrotEnv, or a SpotDogSlopeEnv
    whose several slopes are cycled over the worlds (:func:`slope_worlds`)."""
    from ..envs import GaitTrotEnv, SpotDogSlopeEnv

    cfg = dataclasses.replace(env, **overrides)
    if isinstance(cfg, SpotDogSlopeEnvConfig):
        s = cfg.slope_deg
        cfg.slope_deg = slope_worlds([float(v) for v in s] if isinstance(s, (tuple, list)) else [float(s)], num_envs)
        return SpotDogSlopeEnv(num_envs, device=device, seed=seed, config=cfg)
    return GaitTrotEnv(num_envs, device=device, seed=seed, config=cfg)


# ---------------------------------------------------------------------------------------------- saved trees
CONFIG_FILE = "config.yaml"
"""The whole tree of a run, in its folder (the trainers' ``config.json`` holds their own section only)."""


def _plain(value):
    """YAML-safe: paths as strings, tuples as lists."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return str(value) if isinstance(value, Path) else value


def save_config(tree, run_dir: Path) -> Path:
    """Write ``tree`` (a recipe's config tree) to ``run_dir/config.yaml``; returns the path."""
    import yaml

    path = Path(run_dir) / CONFIG_FILE
    path.write_text(yaml.safe_dump(_plain(dataclasses.asdict(tree)), sort_keys=False))
    return path


def saved_config(source: Path) -> dict:
    """The settings saved with a run: its ``config.yaml`` as a dict (``source`` is the run folder or a
    file in it). A run without one (written before the file existed) gives its checkpoint's own
    config as ``{"algo": ...}``; a folder with neither gives ``{}``."""
    import yaml

    folder = Path(source) if Path(source).is_dir() else Path(source).parent
    if (folder / CONFIG_FILE).is_file():
        return yaml.safe_load((folder / CONFIG_FILE).read_text()) or {}
    ckpt = Path(source) if Path(source).is_file() else folder / "checkpoint.pt"
    if not ckpt.is_file():
        return {}
    import torch

    return {"algo": torch.load(ckpt, map_location="cpu", weights_only=False).get("config", {})}


def _typed(value):
    """Back from YAML: lists as tuples (the configs hold tuples), inside dicts too."""
    if isinstance(value, dict):
        return {k: _typed(v) for k, v in value.items()}
    return tuple(_typed(v) for v in value) if isinstance(value, list) else value


def overlay(default, saved: dict, *, only=None, skip=()):
    """A copy of the dataclass ``default`` with the values of ``saved`` (nested dicts, as
    :func:`saved_config` gives them) written over its fields.

    Args:
        default: A config dataclass (the tree or one of its sections).
        saved: Field name → value; nested dataclasses take nested dicts. Names the dataclass does
            not have are ignored.
        only: If given, only these top-level fields are taken.
        skip: Top-level fields never taken.
    """
    hints = typing.get_type_hints(type(default))
    changes = {}
    for f in dataclasses.fields(default):
        if f.name not in saved or f.name in skip or (only is not None and f.name not in only):
            continue
        current, new = getattr(default, f.name), saved[f.name]
        if dataclasses.is_dataclass(current) and isinstance(new, dict):
            new = overlay(current, new)
        elif new is not None and Path in (hints[f.name], *typing.get_args(hints[f.name])):
            new = Path(new)
        else:
            new = _typed(new)
        changes[f.name] = new
    return dataclasses.replace(default, **changes)


def overlay_paths(tree, saved: dict, paths) -> object:
    """``tree`` with the dotted ``paths`` (``"algo.actor_hidden"``) taken from ``saved`` where it has them."""
    for path in paths:
        section, _, name = path.partition(".")
        values = saved.get(section, {})
        if name in values:
            tree = dataclasses.replace(tree, **{section: overlay(getattr(tree, section), values, only=(name,))})
    return tree
