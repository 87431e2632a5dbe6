"""The recipes' command lines: overrides for typed dataclass configs and the checks of the common flags.

This module imports neither torch nor the simulator, so that a recipe parses and checks its
arguments, and refuses a bad one with argparse's usage error (exit code 2, the flag and its value in
the message, nothing written), before the seconds-long imports and the env build. For the same
reason a config class can be named instead of imported (``"wlocomotion.training.ppo:PPOConfig"``):
its fields are then read from the module's source, which is not run.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import importlib.util
import math
import re
import shutil
import sys
import tempfile
import typing
from pathlib import Path

from .logging import metric_csvs

__all__ = [
    "add_dataclass_args",
    "dataclass_from_args",
    "config_fields",
    "check_args",
    "check_device",
    "check_output_dir",
    "prepare_run_dir",
]

_MISSING = dataclasses.MISSING


def _parse_bool(text: str) -> bool:
    if text.lower() in ("1", "true", "yes", "on"):
        return True
    if text.lower() in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected a boolean, got {text!r}")


# ---------------------------------------------------------------------------------------------- dataclass flags
_SIMPLE = {"int": int, "float": float, "str": str, "bool": bool}


def _annotation(node: ast.expr):
    """``int``/``float``/``str``/``bool`` or ``(tuple, inner)`` of ``tuple[inner, ...]``; None for anything else."""
    if isinstance(node, ast.Name):
        return _SIMPLE.get(node.id)
    if isinstance(node, ast.Subscript) and isinstance(node.value, ast.Name) and node.value.id == "tuple":
        inner = node.slice.elts[0] if isinstance(node.slice, ast.Tuple) else node.slice
        kind = _annotation(inner)
        return (tuple, kind) if kind in (int, float, str) else None
    return None


def config_fields(cls) -> list[tuple[str, object, object]]:
    """``(name, kind, default)`` of every field of a dataclass; ``kind`` is ``int``, ``float``, ``str``,
    ``bool``, ``(tuple, inner)`` or None (a type the command line does not set).

    Args:
        cls: The dataclass, or ``"package.module:ClassName"``: the class is then read from the module's
            source without importing the module (its defaults must be literals, else they read as
            ``dataclasses.MISSING``; base classes are not followed).
    """
    if not isinstance(cls, str):
        hints = typing.get_type_hints(cls)
        out = []
        for f in dataclasses.fields(cls):
            kind, origin = hints[f.name], typing.get_origin(hints[f.name])
            if origin is tuple:
                inner = typing.get_args(kind)[0]
                kind = (tuple, inner) if inner in (int, float, str) else None
            elif kind not in (int, float, str, bool):
                kind = None
            out.append((f.name, kind, f.default))
        return out
    module, _, name = cls.partition(":")
    spec = importlib.util.find_spec(module)
    if spec is None or spec.origin is None:
        raise ValueError(f"config {cls!r}: no module {module}")
    tree = ast.parse(Path(spec.origin).read_text(), filename=spec.origin)
    node = next((n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == name), None)
    if node is None:
        raise ValueError(f"config {cls!r}: no class {name} in {spec.origin}")
    out = []
    for stmt in node.body:
        if not (isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name)):
            continue
        default = _MISSING
        if stmt.value is not None:
            try:
                default = ast.literal_eval(stmt.value)
            except ValueError:
                pass
        out.append((stmt.target.id, _annotation(stmt.annotation), default))
    return out


def add_dataclass_args(parser: argparse.ArgumentParser, cls, prefix: str = "") -> None:
    """Add ``--<prefix><field-name>`` for every int/float/str/bool/tuple field of dataclass ``cls``
    (a class or its ``"module:ClassName"``, see :func:`config_fields`)."""
    for name, kind, default in config_fields(cls):
        flag = "--" + prefix + name.replace("_", "-")
        doc = f"(default: {default if default is not _MISSING else 'see config'})"
        if kind is bool:
            parser.add_argument(flag, type=_parse_bool, default=None, dest=prefix + name, help=doc)
        elif kind in (int, float, str):
            parser.add_argument(flag, type=kind, default=None, dest=prefix + name, help=doc)
        elif isinstance(kind, tuple):
            parser.add_argument(flag, type=kind[1], nargs="+", default=None, dest=prefix + name, help=doc)


def dataclass_from_args(cls, args: argparse.Namespace, prefix: str = "", **base):
    """Build ``cls(**base)`` and overwrite the fields given on the command line."""
    obj = cls(**base)
    for f in dataclasses.fields(cls):
        value = getattr(args, prefix + f.name, None)
        if value is not None:
            setattr(obj, f.name, tuple(value) if isinstance(value, list) else value)
    return obj


# ---------------------------------------------------------------------------------------------- checks
def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _show(value) -> str:
    return (
        " ".join(f"{v:g}" if isinstance(v, float) else str(v) for v in value)
        if isinstance(value, (list, tuple))
        else (f"{value:g}" if isinstance(value, float) else str(value))
    )


def check_args(
    parser: argparse.ArgumentParser,
    args: argparse.Namespace,
    *,
    positive=(),
    non_negative=(),
    output: str | None = None,
) -> None:
    """Refuse out-of-range flags with ``parser.error`` (exit code 2) before any work starts.

    Always checked where present: every float (and list of floats) is finite, ``--num-envs`` >= 1,
    ``--friction-range LO HI`` with 0 <= LO <= HI, ``--device`` exists (:func:`check_device`).

    Args:
        parser: The recipe's parser (its ``error`` prints the usage and exits with code 2).
        args: The parsed arguments.
        positive: Names of arguments that must be > 0 when given (e.g. ``"iterations"``).
        non_negative: Names of arguments that must be >= 0 when given.
        output: Name of a folder argument the recipe writes into (checked by :func:`check_output_dir`).
    """
    values = vars(args)
    for name, value in values.items():
        items = value if isinstance(value, (list, tuple)) else [value]
        if any(isinstance(v, float) and not math.isfinite(v) for v in items):
            parser.error(f"{_flag(name)} {_show(value)}: must be finite")
    for names, ok, what in (
        (("num_envs", *positive), lambda v: v > 0, "> 0"),
        (non_negative, lambda v: v >= 0, ">= 0"),
    ):
        for name in names:
            value = values.get(name)
            items = value if isinstance(value, (list, tuple)) else [value]
            if value is not None and not all(ok(v) for v in items):
                parser.error(f"{_flag(name)} {_show(value)}: must be {what}")
    friction = values.get("friction_range")
    if friction is not None and not 0.0 <= friction[0] <= friction[1]:
        parser.error(f"--friction-range {_show(friction)}: need 0 <= LO <= HI (LO is the lower bound)")
    if values.get("device") is not None:
        check_device(parser, values["device"])
    if output is not None and values.get(output) is not None:
        check_output_dir(parser, values[output], _flag(output))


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


def check_device(parser: argparse.ArgumentParser, device: str, flag: str = "--device") -> None:
    """Refuse a device that does not exist here: not ``cpu``/``cuda``/``cuda:N``, CUDA unavailable, or
    an index beyond the visible GPUs. torch is imported only for a CUDA device on a machine with an
    NVIDIA driver."""
    match = _DEVICE.fullmatch(device)
    if match is None:
        parser.error(f"{flag} {device}: expected cpu, cuda or cuda:N")
    if match[1] == "cpu":
        return
    if not _nvidia_present():
        parser.error(
            f"{flag} {device}: CUDA is not available on this machine (no NVIDIA GPU or driver found); use --device cpu"
        )
    import torch

    if not torch.cuda.is_available():
        parser.error(
            f"{flag} {device}: CUDA is not available to torch {torch.__version__} on this machine; use --device cpu"
        )
    count, index = torch.cuda.device_count(), int(match[2] or 0)
    if index >= count:
        parser.error(
            f"{flag} {device}: no such device; this machine has {count} CUDA device(s): "
            + ", ".join(f"cuda:{i}" for i in range(count))
        )


def check_output_dir(parser: argparse.ArgumentParser, path: Path, flag: str) -> None:
    """Refuse an output folder that is a file, lies below a file or cannot be written to (a file is
    created and removed in its nearest existing folder). Creates nothing."""
    path = Path(path)
    try:
        if path.exists() and not path.is_dir():
            parser.error(f"{flag} {path}: is a file, not a folder")
        existing = path
        while not existing.exists():
            existing = existing.parent
        if not existing.is_dir():
            parser.error(f"{flag} {path}: {existing} is a file, not a folder")
        with tempfile.TemporaryFile(dir=existing):
            pass
    except OSError as e:
        parser.error(f"{flag} {path}: cannot write there ({e.strerror or e})")


_RUN_FILES = ("checkpoint.pt", "student.pt", "*/checkpoint.pt")
"""Files of a training run in its folder besides the metric CSVs (``student.pt``: distill_student's,
``*/checkpoint.pt``: a nested run such as its ``finetune/``)."""


def prepare_run_dir(
    parser: argparse.ArgumentParser,
    run_dir: Path,
    *,
    resume: bool = False,
    overwrite: bool = False,
    sources=(),
    flag: str = "--run-dir",
) -> None:
    """Check a training run's folder before the run starts, and with ``overwrite`` clear the old run.

    A folder holding a run (a checkpoint or metric CSVs) is refused unless the run continues it
    (``resume``, which needs its ``checkpoint.pt``) or replaces it (``overwrite``: its checkpoints,
    replay buffer and metric CSVs are deleted, so that the new metrics do not append to the old ones).
    Nothing is created.

    Args:
        parser: The recipe's parser (``parser.error``: usage, message, exit code 2).
        run_dir: The run folder.
        resume: ``--resume`` was given.
        overwrite: ``--overwrite`` was given.
        sources: Files the run will read (``--init-from`` ...): refused if ``overwrite`` would delete them.
        flag: The folder's flag, for the messages.
    """
    run_dir = Path(run_dir)
    check_output_dir(parser, run_dir, flag)
    if resume and overwrite:
        parser.error("--resume continues the run in --run-dir and --overwrite replaces it: give one of them")
    if resume:
        if not (run_dir / "checkpoint.pt").is_file():
            parser.error(f"--resume: no checkpoint at {run_dir / 'checkpoint.pt'}")
        return
    if not run_dir.is_dir():
        return
    old = sorted({p for pattern in _RUN_FILES for p in run_dir.glob(pattern)} | set(metric_csvs(run_dir)))
    if not old:
        return
    if not overwrite:
        shown = ", ".join(str(p.relative_to(run_dir)) for p in old[:3]) + (", ..." if len(old) > 3 else "")
        parser.error(
            f"{flag} {run_dir} already holds a run ({shown}); pass --resume to continue it, "
            f"--overwrite to replace it, or choose another {flag}"
        )
    replay = run_dir / "replay"
    for source in sources:
        if source is not None and (
            Path(source).resolve() in {p.resolve() for p in old}
            or Path(source).resolve().is_relative_to(replay.resolve())
        ):
            parser.error(f"{source} is part of the run in {run_dir} that --overwrite would delete")
    for p in old:  # missing_ok: the ranks of a data-parallel run all clear
        p.unlink(missing_ok=True)
    shutil.rmtree(replay, ignore_errors=True)
    (run_dir / "summary.json").unlink(missing_ok=True)
