"""Checks of a command's numeric settings at parse time, each failure naming its flag.

    def __post_init__(self) -> None:
        check_numbers(self, positive=("num_envs",), non_negative=("iterations",))

A config's `__post_init__` calls it, so a bad value is refused when the command line is parsed
(and when a stored config is read back), before anything is built or written.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any


def flag(name: str, prefix: str = "") -> str:
    """`num_envs` -> `--num-envs` (`--ppo.num-minibatches` with prefix "ppo.")."""
    return f"--{prefix}{name.replace('_', '-')}"


def check_numbers(
    cfg: Any,
    positive: Iterable[str] = (),
    non_negative: Iterable[str] = (),
    fractions: Iterable[str] = (),
    ranges: dict[str, tuple[float, float]] | None = None,
    prefix: str = "",
    positive_each: Iterable[str] = (),
) -> None:
    """Raise a ValueError naming the flag of the first field of `cfg` out of its range:
    `positive` > 0, `non_negative` >= 0, `fractions` in [0, 1], `ranges` name -> [lo, hi].
    `positive_each`: sequences whose every item must be > 0 (and that are not empty).
    NaN and infinity are out of every range; a bool is not a number here."""
    for name in positive_each:
        values = tuple(getattr(cfg, name))
        if not values or any(not _number(v) or v <= 0 for v in values):
            raise ValueError(f"{flag(name, prefix)} must be positive numbers, got {values!r}")
    bounds: dict[str, tuple[float, float, str]] = {}
    for name in positive:
        bounds[name] = (0.0, math.inf, "positive")
    for name in non_negative:
        bounds[name] = (0.0, math.inf, ">= 0")
    for name in fractions:
        bounds[name] = (0.0, 1.0, "in [0, 1]")
    for name, (lo, hi) in (ranges or {}).items():
        bounds[name] = (lo, hi, f"in [{lo:g}, {hi:g}]")
    for name, (lo, hi, words) in bounds.items():
        value = getattr(cfg, name)
        ok = _number(value) and lo <= value <= hi
        if ok and words == "positive":
            ok = value > 0
        if not ok:
            raise ValueError(f"{flag(name, prefix)} must be {words}, got {value!r}")


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
