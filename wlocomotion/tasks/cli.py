"""The recipes' command lines: their config trees parsed by tyro, and checked before any work starts.

A training recipe's settings are one tree of dataclasses (:mod:`wlocomotion.tasks.configs`):
``run``, ``env``, the algorithm and the recipe's evaluations. Every field is a flag named by its path
(``--env.obs-noise 0.5``, ``--algo.actor-hidden 256 128``); the ``run`` section's flags have no prefix
(``--device``, ``--num-envs``, ``--task``). tyro builds the parser from the dataclasses and their
attribute docstrings, so ``--help`` shows every field's documentation with the default this run
would use (the task's preset for the device; on ``--resume`` the saved run's settings), and it
refuses unknown and abbreviated flags.

:func:`parse_recipe` parses in two passes so that a bad common value is refused within a second:
first the ``run`` section alone, checked (device, env count, run folder, task) before torch or the
simulator is imported; then the config classes are imported and the whole tree is parsed over the
preset's defaults and checked; only then does ``--overwrite`` clear an old run. Every refusal is a
usage error: the flag and its value named, exit code 2, nothing written.
"""

from __future__ import annotations

import dataclasses
import math
import re
import sys
import typing
from pathlib import Path
from typing import NoReturn

from ..training.run_dir import UsageError, check_output_dir, prepare_run_dir

__all__ = ["usage_exit", "parse_options", "parse_recipe", "check_values", "check_device", "flag_of", "quiet_warp"]


def _markers():
    """tyro's settings for every recipe: a boolean gets one flag, the one that changes its default."""
    import tyro

    return (tyro.conf.FlagCreatePairsOff,)


RESUME_KEEPS = ("resume", "overwrite", "init_from", "list_tasks", "eval_only")
"""Run options a resumed run takes from its command line only, never from the saved config."""


def usage_exit(prog: str, message: str) -> NoReturn:
    """Print a usage error (``usage: ...`` and ``<prog>: error: <message>``) to stderr and exit with code 2."""
    print(f"usage: {prog} [-h] [OPTIONS]   (--help lists them)", file=sys.stderr)
    print(f"{prog}: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def flag_of(path: str, omit=("run",)) -> str:
    """The flag of a field path: ``"algo.steps_per_env"`` → ``--algo.steps-per-env``, ``"run.num_envs"`` → ``--num-envs``."""
    parts = path.split(".")
    if len(parts) > 1 and parts[0] in omit:
        parts = parts[1:]
    return "--" + ".".join(p.replace("_", "-") for p in parts)


def _show(value) -> str:
    if isinstance(value, (list, tuple)):
        return " ".join(_show(v) for v in value)
    return f"{value:g}" if isinstance(value, float) else str(value)


def _leaves(obj, prefix: str = ""):
    """``(path, value)`` of every non-dataclass field of a dataclass tree (dict fields by key)."""
    for f in dataclasses.fields(obj):
        value, path = getattr(obj, f.name), prefix + f.name
        if dataclasses.is_dataclass(value):
            yield from _leaves(value, path + ".")
        elif isinstance(value, dict):
            yield from ((f"{path}.{k}", v) for k, v in value.items())
        else:
            yield path, value


def _get(obj, path: str):
    for name in path.split("."):
        obj = getattr(obj, name)
    return obj


_DEVICE = re.compile(r"(cpu|cuda)(?::(\d+))?")


def _nvidia_present() -> bool:
    """Whether a Linux machine shows any NVIDIA GPU node or driver (cheap: no CUDA initialisation)."""
    if not sys.platform.startswith("linux"):
        return True  # no cheap test elsewhere: ask torch
    return (
        Path("/proc/driver/nvidia").exists()
        or Path("/dev/dxg").exists()  # WSL's GPU node
        or any(Path("/dev").glob("nvidia[0-9]*"))
    )


def check_device(device: str, flag: str = "--device") -> None:
    """Refuse a device that does not exist here: not ``cpu``/``cuda``/``cuda:N``, CUDA unavailable, or an
    index beyond the visible GPUs. torch is imported only for a CUDA device on a machine with an NVIDIA
    driver.

    Raises:
        UsageError: naming ``flag`` and ``device``.
    """
    match = _DEVICE.fullmatch(device)
    if match is None:
        raise UsageError(f"{flag} {device}: expected cpu, cuda or cuda:N")
    if match[1] == "cpu":
        return
    if not _nvidia_present():
        raise UsageError(
            f"{flag} {device}: CUDA is not available on this machine (no NVIDIA GPU or driver found); use --device cpu"
        )
    import torch

    if not torch.cuda.is_available():
        raise UsageError(
            f"{flag} {device}: CUDA is not available to torch {torch.__version__} on this machine; use --device cpu"
        )
    count, index = torch.cuda.device_count(), int(match[2] or 0)
    if index >= count:
        raise UsageError(
            f"{flag} {device}: no such device; this machine has {count} CUDA device(s): "
            + ", ".join(f"cuda:{i}" for i in range(count))
        )


def check_values(obj, *, positive=(), non_negative=(), omit=("run",)) -> None:
    """Refuse out-of-range values of a parsed dataclass tree.

    Always checked: every float (and tuple of floats) is finite, every ``num_envs`` is >= 1, every
    ``friction_range`` is ``LO HI`` with 0 <= LO <= HI (LO > 0 beside a ``log_uniform``
    ``friction_distribution``), every ``device`` exists (:func:`check_device`).

    Args:
        obj: The parsed options or config tree.
        positive: Field paths (``"algo.iterations"``) that must be > 0.
        non_negative: Field paths that must be >= 0.
        omit: Sections whose flags have no prefix.

    Raises:
        UsageError: naming the flag and the value.
    """
    for path, value in _leaves(obj):
        name, flag = path.rpartition(".")[2], flag_of(path, omit)
        items = value if isinstance(value, (list, tuple)) else [value]
        if any(isinstance(v, float) and not math.isfinite(v) for v in items):
            raise UsageError(f"{flag} {_show(value)}: must be finite")
        if name == "num_envs" and value is not None and value < 1:
            raise UsageError(f"{flag} {_show(value)}: must be > 0")
        if name == "friction_range" and value is not None and not 0.0 <= value[0] <= value[1]:
            raise UsageError(f"{flag} {_show(value)}: need 0 <= LO <= HI (LO is the lower bound)")
        if name == "friction_range" and value is not None and value[0] <= 0.0:
            parent = path.rpartition(".")[0]
            if getattr(_get(obj, parent) if parent else obj, "friction_distribution", None) == "log_uniform":
                raise UsageError(f"{flag} {_show(value)}: a log_uniform friction distribution needs LO > 0")
        if name == "device":
            check_device(value, flag)
    for paths, ok, what in ((positive, lambda v: v > 0, "> 0"), (non_negative, lambda v: v >= 0, ">= 0")):
        for path in paths:
            value = _get(obj, path)
            items = value if isinstance(value, (list, tuple)) else [value]
            if value is not None and not all(ok(v) for v in items):
                raise UsageError(f"{flag_of(path, omit)} {_show(value)}: must be {what}")


def quiet_warp() -> None:
    """Silence Warp's per-module load messages (``wp.config.log_level``; warnings and errors still show)."""
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING


def parse_options(cls, argv=None, *, prog: str, description: str, positive=(), non_negative=(), outputs=()):
    """Parse and check the flat options of an evaluation recipe (a dataclass of plain values).

    Args:
        cls: The options dataclass; an optional ``check()`` method raises :class:`UsageError` for
            combinations of values.
        argv: The arguments (default ``sys.argv[1:]``).
        prog: The recipe's file name, for the messages.
        description: First line of ``--help``.
        positive: Fields that must be > 0 (see :func:`check_values`).
        non_negative: Fields that must be >= 0.
        outputs: Folder fields the recipe writes into (:func:`~wlocomotion.training.run_dir.check_output_dir`);
            checked after ``check()``, which may fill in a default.

    Returns:
        The options, or exits with a usage error (code 2).
    """
    import tyro

    opts = tyro.cli(cls, args=argv, prog=prog, description=description, config=_markers())
    try:
        check_values(opts, positive=positive, non_negative=non_negative, omit=())
        if hasattr(opts, "check"):
            opts.check()
        for name in outputs:
            check_output_dir(getattr(opts, name), flag_of(name, ()))
    except UsageError as e:
        usage_exit(prog, str(e))
    return opts


def _terrain_registry():
    """tyro reads a ``str | Terrain`` field as a terrain name (``--env.terrain slope``)."""
    import tyro

    from ..sim import Terrain

    registry = tyro.constructors.ConstructorRegistry()

    @registry.primitive_rule
    def _terrain_name(info):
        if Terrain not in typing.get_args(info.type):
            return None
        return tyro.constructors.PrimitiveConstructorSpec(
            nargs=1,
            metavar="NAME",
            instance_from_str=lambda args: args[0],
            is_instance=lambda v: isinstance(v, (str, Terrain)),
            str_from_instance=lambda v: [v if isinstance(v, str) else v.kind],
        )

    return registry


def _task_list(recipe: str) -> str:
    from . import list_tasks

    tasks = list_tasks(recipe)
    width = max(len(t.name) for t in tasks)
    return "\n".join(f"{t.name:<{width}}  {t.summary}" for t in tasks)


def parse_recipe(run_cls, argv=None, *, prog: str, description: str):
    """Parse and check a training recipe's command line into its config tree (see the module docstring).

    Args:
        run_cls: The recipe's run section (:mod:`wlocomotion.tasks.options`); its ``recipe`` names
            the tasks it accepts.
        argv: The arguments (default ``sys.argv[1:]``).
        prog: The recipe's file name, for the messages.
        description: First line of ``--help``.

    Returns:
        The config tree; its run folder is checked (and cleared with ``--overwrite``), and with ``tf32`` on a
        CUDA device TF32 matrix products are on for the rest of the process. ``--help`` and
        ``--list-tasks`` print and exit with code 0; a bad value exits with a usage error (code 2).
    """
    import tyro

    from . import get_task, list_tasks

    argv = list(sys.argv[1:] if argv is None else argv)
    first = [a for a in argv if a not in ("-h", "--help")]
    run, _ = tyro.cli(
        run_cls, args=first, return_unknown_args=True, prog=prog, description=description, config=_markers()
    )
    if run.list_tasks:
        print(_task_list(run_cls.recipe))
        raise SystemExit(0)
    resume = getattr(run, "resume", False)
    try:
        task = get_task(run.resolved_task())
        if task.recipe != run_cls.recipe:
            raise UsageError(
                f"--task {task.name} is trained by recipes/{task.recipe}.py; this recipe's tasks: "
                + ", ".join(t.name for t in list_tasks(run_cls.recipe))
            )
        check_values(run, omit=())
        run.check()
        prepare_run_dir(run.run_dir, resume=resume, overwrite=run.overwrite, sources=run.sources(), dry_run=True)
    except UsageError as e:
        usage_exit(prog, str(e))

    from .configs import overlay, overlay_paths, saved_config

    quiet_warp()  # the config classes import Warp
    defaults = task.config(run.resolved_preset())
    if resume:
        saved = saved_config(run.run_dir)
        kept = {k: v for k, v in saved.get("run", {}).items() if k not in RESUME_KEEPS}
        defaults = overlay(defaults, {**saved, "run": kept})
    elif getattr(run, "init_from", None) is not None:
        defaults = overlay_paths(defaults, saved_config(run.init_checkpoint()), defaults.network_fields)
    if hasattr(defaults, "adopt_sources"):
        defaults.adopt_sources(run)
    tree = tyro.cli(  # a config's own range check (its __post_init__) is shown as tyro's parse error
        type(defaults),
        default=defaults,
        args=argv,
        prog=prog,
        description=description,
        registry=_terrain_registry(),
        config=_markers(),
    )
    try:
        check_values(tree, positive=tree.positive, non_negative=tree.non_negative)
        tree.check()
        prepare_run_dir(tree.run.run_dir, resume=resume, overwrite=tree.run.overwrite, sources=tree.run.sources())
    except UsageError as e:
        usage_exit(prog, str(e))
    if getattr(tree.run, "tf32", False) and str(tree.run.device).startswith("cuda"):
        import torch

        torch.backends.cuda.matmul.allow_tf32 = True
    return tree
