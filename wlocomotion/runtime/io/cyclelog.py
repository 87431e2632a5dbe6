"""Structured per-cycle logs of the controller: a compact ``.npz`` or streamed JSON lines.

A log has a fixed *schema* (field name → per-cycle shape), one record per control cycle, and
*events* (time, kind, text: stops, faults, phase changes). The format follows the file name:

- ``*.npz`` — kept in memory as float32/float64 arrays (≈ 4 bytes per value: ~0.5 kB per cycle for
  the 12-joint policy, ~190 MB per hour at 100 Hz) and written once, compressed, by :meth:`CycleLog.close`.
  Arrays: one per field, ``(cycles, *shape)``; ``events`` and ``header`` as JSON strings.
- ``*.jsonl`` — one JSON object per line, flushed every ``flush_every`` cycles, for long runs: a
  ``{"type": "header", ...}`` line, then ``{"type": "cycle", field: value, ...}`` and
  ``{"type": "event", "t": ..., "kind": ..., "text": ...}`` lines.

:func:`load_log` reads either back into ``{field: array, "events": [...], "header": {...}}``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

__all__ = ["CycleLog", "load_log"]

_FLOAT64_FIELDS = ("t", "scheduled")
"""Time stamps keep full precision; everything else is float32."""


class CycleLog:
    """Write cycle records to ``path`` (``.npz`` or ``.jsonl``).

    Args:
        path: Output file; its suffix picks the format.
        schema: ``{field: shape}`` of one record (``()`` for a scalar).
        header: JSON-serialisable run description (bundle, config, versions).
        flush_every: JSON lines: flush after this many cycles.
    """

    def __init__(
        self,
        path: str | Path,
        schema: dict[str, tuple[int, ...]],
        header: dict | None = None,
        *,
        flush_every: int = 100,
    ):
        self.path = Path(path)
        if self.path.suffix not in (".npz", ".jsonl"):
            raise ValueError(f"log path {self.path} must end in .npz or .jsonl")
        self.schema = {k: tuple(v) for k, v in schema.items()}
        self.header = dict(header or {})
        self.events: list[dict] = []
        self.count = 0
        """Records written."""
        self._flush_every = int(flush_every)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.suffix == ".jsonl":
            self._file = self.path.open("w")
            self._file.write(json.dumps({"type": "header", **self.header, "schema": self.schema}) + "\n")
        else:
            self._file = None
            self._capacity = 1024
            self._arrays = {
                k: np.empty((self._capacity, *shape), dtype=self._dtype(k)) for k, shape in self.schema.items()
            }
        self.closed = False

    @staticmethod
    def _dtype(name: str):
        return np.float64 if name in _FLOAT64_FIELDS else np.float32

    def record(self, values: dict) -> None:
        """Append one cycle; fields left out are NaN."""
        if self.closed:
            raise ValueError(f"log {self.path} is closed")
        if self._file is not None:
            line = {"type": "cycle"}
            for k in self.schema:
                v = values.get(k)
                line[k] = None if v is None else _jsonable(v)
            self._file.write(json.dumps(line) + "\n")
            self.count += 1
            if self.count % self._flush_every == 0:
                self._file.flush()
            return
        if self.count == self._capacity:
            self._capacity *= 2
            for k, arr in self._arrays.items():
                grown = np.empty((self._capacity, *arr.shape[1:]), dtype=arr.dtype)
                grown[: self.count] = arr[: self.count]
                self._arrays[k] = grown
        i = self.count
        for k, arr in self._arrays.items():
            v = values.get(k)
            arr[i] = np.nan if v is None else v
        self.count += 1

    def event(self, t: float, kind: str, text: str = "") -> None:
        """Log an event at time ``t`` [s since the run started]."""
        item = {"t": float(t), "kind": str(kind), "text": str(text)}
        self.events.append(item)
        if self._file is not None and not self.closed:
            self._file.write(json.dumps({"type": "event", **item}) + "\n")
            self._file.flush()

    def close(self) -> Path:
        """Write (``.npz``) or flush and close (``.jsonl``); idempotent. Returns the path."""
        if self.closed:
            return self.path
        self.closed = True
        if self._file is not None:
            self._file.close()
        else:
            arrays = {k: v[: self.count] for k, v in self._arrays.items()}
            np.savez_compressed(
                self.path, **arrays, events=np.array(json.dumps(self.events)), header=np.array(json.dumps(self.header))
            )
        return self.path


def _jsonable(v):
    if isinstance(v, np.ndarray):
        return [None if not math.isfinite(x) else float(x) for x in v.reshape(-1)] if v.ndim else _jsonable(v.item())
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(v) else None
    if isinstance(v, (int, np.integer, bool, np.bool_)):
        return int(v)
    return [_jsonable(x) for x in v]


def load_log(path: str | Path) -> dict:
    """Read a log written by :class:`CycleLog`: ``{field: (cycles, *shape) array, "events", "header"}``."""
    path = Path(path)
    if path.suffix == ".npz":
        with np.load(path) as data:
            out = {k: data[k] for k in data.files if k not in ("events", "header")}
            out["events"] = json.loads(str(data["events"]))
            out["header"] = json.loads(str(data["header"]))
        return out
    header, rows, events = {}, [], []
    for line in path.read_text().splitlines():
        item = json.loads(line)
        kind = item.pop("type")
        if kind == "header":
            header = item
        elif kind == "event":
            events.append(item)
        else:
            rows.append(item)
    schema = {k: tuple(v) for k, v in header.get("schema", {}).items()}
    out = {}
    for k, shape in schema.items():
        vals = [
            np.full(shape, np.nan)
            if r.get(k) is None
            else np.array([np.nan if x is None else x for x in np.atleast_1d(r[k])], dtype=np.float64).reshape(shape)
            for r in rows
        ]
        out[k] = np.stack(vals) if vals else np.zeros((0, *shape))
    out["events"], out["header"] = events, header
    return out
