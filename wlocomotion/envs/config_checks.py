"""Range checks of the env configs' numeric fields (a NaN scale or a negative time-out is refused at construction)."""

from __future__ import annotations

import math

__all__ = ["check_fields"]


def check_fields(cfg, *, positive=(), non_negative=(), finite=()) -> None:
    """Raise ``ValueError`` naming the first listed field of ``cfg`` that is not a finite number in range.

    Args:
        cfg: A config dataclass.
        positive: Fields that must be > 0.
        non_negative: Fields that must be >= 0.
        finite: Fields that must only be finite (a number or a tuple of numbers).
    """
    for names, ok, what in (
        (positive, lambda v: v > 0, "> 0"),
        (non_negative, lambda v: v >= 0, ">= 0"),
        (finite, lambda v: True, "finite"),
    ):
        for name in names:
            value = getattr(cfg, name)
            items = value if isinstance(value, (tuple, list)) else (value,)
            if not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and ok(v) for v in items
            ):
                raise ValueError(
                    f"{type(cfg).__name__}.{name} = {value!r}: must be a finite number"
                    + ("" if what == "finite" else f" {what}")
                )
