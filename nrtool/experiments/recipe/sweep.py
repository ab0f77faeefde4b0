"""Sweep axes: their names, their values (lists, ``"a..b"`` ranges, scalars), dotted keys.

Shared by loading (``--set`` items), expansion and the canonical form of a recipe.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from typing import Any

from nrtool.errors import RecipeError

__all__ = [
    "MAX_RUNS",
    "SEED_AXIS",
    "VARIANT_AXIS",
    "flatten",
    "override_item",
    "parse_sweep_values",
]

_RANGE_RE = re.compile(r"^\s*(-?\d+)\s*\.\.\s*(-?\d+)\s*$")

#: The most runs one recipe may expand into (checked from the axes' sizes, before expansion).
MAX_RUNS = 100_000

#: The sweep axis of the runs' root seed.
SEED_AXIS = "trial_seed"

#: The sweep axis of ``[variants]``.
VARIANT_AXIS = "variant"


def flatten(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Flatten nested tables into dotted keys (``{"a": {"b": 1}}`` → ``{"a.b": 1}``)."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, Mapping):
            out.update(flatten(v, key))
        else:
            out[key] = v
    return out


def override_item(key: str, value: Any) -> str:
    """The ``--set`` item ``KEY=VALUE`` of a dotted key and a TOML value."""
    # JSON literals are TOML literals for numbers, booleans, strings and arrays, and
    # parse_override falls back to JSON for the rest (inline tables, null).
    return f"{key}={json.dumps(value)}"


def parse_sweep_values(key: str, value: Any, where: str = "") -> list[Any]:
    """The values of one sweep axis: a list, an inclusive range ``"a..b"`` or a scalar.

    Sizes are checked before anything is built: a range or a list longer than the run limit
    (:data:`MAX_RUNS`) is refused from its bounds alone, in microseconds.

    Raises:
        RecipeError: an empty list, a descending range, or an axis over the run limit.
    """
    if isinstance(value, list):
        if not value:
            msg = f"{where}[sweep] {key!r}: empty list (give at least one value)"
            raise RecipeError(msg)
        if len(value) > MAX_RUNS:
            msg = (
                f"{where}[sweep] {key!r}: {len(value)} values, more than the limit of "
                f"{MAX_RUNS} runs per recipe; split the recipe"
            )
            raise RecipeError(msg)
        return list(value)
    if isinstance(value, str):
        m = _RANGE_RE.match(value)
        if m:
            a, b = int(m.group(1)), int(m.group(2))
            if b < a:
                msg = f"{where}[sweep] {key!r}: range {value!r} is descending (write 'low..high')"
                raise RecipeError(msg)
            n = b - a + 1
            if n > MAX_RUNS:
                msg = (
                    f"{where}[sweep] {key!r}: range {value!r} has {n} values, more than the "
                    f"limit of {MAX_RUNS} runs per recipe; narrow it or split the recipe"
                )
                raise RecipeError(msg)
            return list(range(a, b + 1))
    return [value]
