"""Registering the winner of a study as a parameter set ``recipes/<name>.toml``.

The file holds the full parameter values (every key of the loop's and the feedback's configs
as resolved from the base set, the recipe's ``[set]`` and the candidate, so the set keeps its
meaning when a default changes later) and a ``[provenance]`` table::

    [provenance]
    tool = "nrtool tune"
    study = "reports/runs/tune_task1/<hash>/study.db:tune-<hash>"
    trial = 37                      # the Optuna trial number of the winner
    n_candidates = 120              # finished candidates of the study
    selected_on = "validation 4-11"
    date = "2025-01-01T00:00:00Z"
    git = "0123abcd…"               # the checkout's revision (or "unknown")
    [provenance.validation.37]      # per re-run candidate: objective, S, T, l_Y, acc
    objective = 0.875

A file with such a table is a registered set without any edit of the code
(:func:`nrtool.experiments.params.registered_sets` finds it by its ``tool``). A name of a
hand-registered set or a file that is not a tuned set is never overwritten; a tuned set only
with ``force``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from nrtool.core.atomic import write_atomic
from nrtool.core.config import load_toml
from nrtool.core.documents.manifest import git_revision
from nrtool.errors import ConfigError, WriterError
from nrtool.experiments.params import PARAMETER_SET_FILES, TUNE_TOOL, resolve_params

__all__ = ["check_registrable", "full_values", "git_text", "register_set", "toml_text"]


def _drop_none(tree: Mapping[str, Any]) -> dict[str, Any]:
    # TOML has no null: a None field is left out and takes its default, which is None
    return {
        k: _drop_none(v) if isinstance(v, Mapping) else v for k, v in tree.items() if v is not None
    }


def full_values(params: str, items: tuple[str, ...]) -> dict[str, Any]:
    """Every resolved value of ``params`` with ``items`` (``--set`` layout, nested).

    Raises:
        ConfigError: a bad key or value.
    """
    r = resolve_params(params, items)
    loop = r.loop.model_dump(mode="json")
    fb = r.feedback.model_dump(mode="json")
    return _drop_none({**loop, **fb})


def _scalar(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)  # JSON string escapes are TOML's
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_scalar(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{" + ", ".join(f"{_key(k)} = {_scalar(x)}" for k, x in v.items()) + "}"
    msg = f"cannot write {type(v).__name__} {v!r} as TOML"
    raise TypeError(msg)


def _key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else json.dumps(k)


def toml_text(doc: Mapping[str, Any], prefix: str = "") -> str:
    """TOML of nested tables of scalars and arrays (``None`` values must be dropped first)."""
    lines = [f"{_key(k)} = {_scalar(v)}" for k, v in doc.items() if not isinstance(v, Mapping)]
    out = "\n".join(lines) + ("\n" if lines else "")
    for k, v in doc.items():
        if isinstance(v, Mapping):
            name = f"{prefix}.{_key(k)}" if prefix else _key(k)
            out += f"\n[{name}]\n" + toml_text(v, name).lstrip("\n")
    return out


def git_text() -> str:
    """The checkout's revision for a TOML value: ``COMMIT``, ``COMMIT-dirty`` or ``unknown``."""
    g = git_revision()
    if g is None:
        return "unknown"
    return f"{g['commit']}-dirty" if g["dirty"] else str(g["commit"])


def _is_tuned(path: Path) -> bool:
    try:
        prov = load_toml(path).get("provenance")
    except ConfigError:
        return False
    return isinstance(prov, Mapping) and prov.get("tool") == TUNE_TOOL


def check_registrable(name: str, directory: Path, *, force: bool = False) -> Path:
    """The file ``directory/<name>.toml`` if the set may be (re)written there (module docstring).

    Raises:
        WriterError: a hand-registered name, a file that is not a tuned set, or an existing
            tuned set without ``force``.
    """
    path = directory / f"{name}.toml"
    if name in PARAMETER_SET_FILES:
        msg = f"[tune] register_as {name!r}: a hand-registered parameter set; choose a new name"
        raise WriterError(msg)
    if path.exists():
        if not _is_tuned(path):
            msg = f"{path}: exists and is not a set registered by nrtool tune; choose a new name"
            raise WriterError(msg)
        if not force:
            msg = f"{path}: the set {name!r} is already registered; --force replaces it"
            raise WriterError(msg)
    return path


def register_set(
    name: str,
    values: Mapping[str, Any],
    provenance: Mapping[str, Any],
    directory: Path,
    *,
    force: bool = False,
) -> Path:
    """Write ``directory/<name>.toml``: the values and the ``[provenance]`` table.

    Args:
        name: the set's name (the file stem).
        values: :func:`full_values`.
        provenance: the table (``tool`` is set here).
        directory: the sets' folder (:data:`nrtool.experiments.params.RECIPES_DIR` for a set
            that ``--params NAME`` finds).
        force: replace a set registered by an earlier ``nrtool tune``.

    Raises:
        WriterError: a hand-registered name, a file that is not a tuned set, or an existing
            tuned set without ``force``.
    """
    path = check_registrable(name, directory, force=force)
    head = (
        f"# Parameter set {name!r}, registered by nrtool tune: the study's selected candidate\n"
        "# with every resolved value; how it was found is in [provenance].\n"
    )
    body = toml_text({**values, "provenance": {"tool": TUNE_TOOL, **provenance}})
    data = (head + body).encode()
    directory.mkdir(parents=True, exist_ok=True)
    return write_atomic(path, lambda fh: fh.write(data))
