"""Command-line overrides for typed dataclass configs (``--field value`` for every field)."""

from __future__ import annotations

import argparse
import dataclasses
import typing

__all__ = ["add_dataclass_args", "dataclass_from_args"]


def _parse_bool(text: str) -> bool:
    if text.lower() in ("1", "true", "yes", "on"):
        return True
    if text.lower() in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected a boolean, got {text!r}")


def add_dataclass_args(parser: argparse.ArgumentParser, cls, prefix: str = "") -> None:
    """Add ``--<prefix><field-name>`` for every int/float/str/bool/tuple field of dataclass ``cls``."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        kind = hints[f.name]
        flag = "--" + prefix + f.name.replace("_", "-")
        doc = f"(default: {f.default if f.default is not dataclasses.MISSING else 'see config'})"
        origin = typing.get_origin(kind)
        if kind is bool:
            parser.add_argument(flag, type=_parse_bool, default=None, dest=prefix + f.name, help=doc)
        elif kind in (int, float, str):
            parser.add_argument(flag, type=kind, default=None, dest=prefix + f.name, help=doc)
        elif origin is tuple:
            inner = typing.get_args(kind)[0]
            parser.add_argument(flag, type=inner, nargs="+", default=None, dest=prefix + f.name, help=doc)


def dataclass_from_args(cls, args: argparse.Namespace, prefix: str = "", **base):
    """Build ``cls(**base)`` and overwrite the fields given on the command line."""
    obj = cls(**base)
    for f in dataclasses.fields(cls):
        value = getattr(args, prefix + f.name, None)
        if value is not None:
            setattr(obj, f.name, tuple(value) if isinstance(value, list) else value)
    return obj
