"""Configuration base: frozen pydantic models, TOML loading, dotted ``--set`` overrides.

Every stage config derives from :class:`StageConfig` (``frozen=True``, ``extra="forbid"``), so a
typo in a recipe or an override is an error that names the key, never a silent default.
"""

from __future__ import annotations

import json
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

from pydantic import BaseModel, ConfigDict, ValidationError

from nrtool.errors import ConfigError

__all__ = [
    "StageConfig",
    "apply_overrides",
    "build_config",
    "format_validation_error",
    "load_toml",
    "parse_override",
    "set_dotted",
]

C = TypeVar("C", bound=BaseModel)


class StageConfig(BaseModel):
    """Base of all nrtool configs: immutable and strict about unknown keys."""

    model_config = ConfigDict(frozen=True, extra="forbid", validate_default=True)


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file into a dict.

    Raises:
        ConfigError: the file is missing or not valid TOML (the message names the file).
    """
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        msg = f"{p}: file not found"
        raise ConfigError(msg) from None
    except tomllib.TOMLDecodeError as err:
        msg = f"{p}: invalid TOML: {err}"
        raise ConfigError(msg) from err


def _parse_value(text: str) -> Any:
    """Parse an override value as TOML (numbers, booleans, strings, arrays), else a bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        pass
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def parse_override(item: str) -> tuple[list[str], Any]:
    """Split ``"a.b.c=value"`` into ``(["a", "b", "c"], value)``.

    Raises:
        ConfigError: when there is no ``=`` or the key is empty.
    """
    key, sep, value = item.partition("=")
    key = key.strip()
    if not sep or not key or any(not part for part in key.split(".")):
        msg = f"--set {item!r}: expected KEY=VALUE with a dotted key, e.g. emulate.theta=30"
        raise ConfigError(msg)
    return key.split("."), _parse_value(value.strip())


def set_dotted(tree: dict[str, Any], keys: list[str], value: Any) -> None:
    """Set ``tree[k0][k1]…[kn] = value`` in place, creating (or replacing non-table) parents."""
    node = tree
    for k in keys[:-1]:
        child = node.get(k)
        if not isinstance(child, dict):
            child = {}
            node[k] = child
        node = child
    node[keys[-1]] = value


def apply_overrides(base: Mapping[str, Any], overrides: Iterable[str]) -> dict[str, Any]:
    """Return a deep copy of ``base`` with dotted overrides applied (later ones win)."""
    out: dict[str, Any] = json.loads(json.dumps(base, default=str)) if base else {}
    for item in overrides:
        keys, value = parse_override(item)
        set_dotted(out, keys, value)
    return out


def format_validation_error(err: ValidationError, where: str = "") -> str:
    """One line naming every bad key of a pydantic error (``where.key: unknown key; …``).

    Args:
        err: the validation error.
        where: a dotted prefix for the keys (a config table's name), or "".
    """
    parts = []
    for e in err.errors():
        loc = ".".join(str(x) for x in e["loc"]) or "(root)"
        key = f"{where}.{loc}" if where else loc
        if e["type"] == "extra_forbidden":
            parts.append(f"{key}: unknown key")
        else:
            parts.append(f"{key}: {e['msg']}")
    return "; ".join(parts)


def build_config(
    model: type[C],
    values: Mapping[str, Any] | None = None,
    overrides: Iterable[str] = (),
    *,
    where: str = "",
) -> C:
    """Validate ``values`` plus dotted overrides into a frozen config.

    Args:
        model: the config class.
        values: base mapping (e.g. a TOML table).
        overrides: ``KEY=VALUE`` strings relative to the model.
        where: a prefix naming the section, used in error messages (e.g. ``"emulate"``).

    Raises:
        ConfigError: one line naming every bad key and what was expected.
    """
    merged = apply_overrides(values or {}, overrides)
    try:
        return model.model_validate(merged)
    except ValidationError as err:
        raise ConfigError(format_validation_error(err, where)) from None
