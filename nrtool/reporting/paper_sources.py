"""Which runs make which paper table: recipe directories, provenance, duplicates.

Runs are grouped by recipe directory (or recipe name and hash); among several directories of
one table the one with the most finished runs is used.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from nrtool.reporting.paper_model import DERIVED_TABLES, TABLE_IDS

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["Source", "assign_sources", "choose_sources", "read_json_object", "table_id_of"]


def table_id_of(recipe_name: object) -> str | None:
    """Table id of a recipe name (``paper-testing``, ``paper-testing_quick`` → ``testing``).

    Derived tables (:data:`~nrtool.reporting.paper_model.DERIVED_TABLES`) have no recipe.
    """
    if not isinstance(recipe_name, str) or not recipe_name.startswith("paper-"):
        return None
    tid = recipe_name.removeprefix("paper-").removesuffix("_quick")
    return tid if tid in TABLE_IDS and tid not in DERIVED_TABLES else None


#: The :class:`Source` fields of its manifest entry, first and in this order.
_SOURCE_FIELDS = ("path", "recipe_name", "recipe_hash", "runs", "planned")


@dataclass(frozen=True, slots=True)
class Source:
    """The runs of one recipe directory (or of one recipe name and hash).

    Attributes:
        path: the recipe directory, or None for runs given without one.
        recipe_name: the recipe's name.
        recipe_hash: its hash.
        runs: finished runs found.
        planned: runs the recipe expands into (its manifest's ``runs``), or None.
        provenance: recipe name/hash, nrtool version, git, machine, packages, python and
            platform from the recipe manifest (else from the first run's manifest).
    """

    path: str | None
    recipe_name: str
    recipe_hash: str | None
    runs: int
    planned: int | None
    provenance: dict[str, Any]

    def describe(self) -> str:
        """``PATH (N runs)`` for messages."""
        return f"{self.path or self.recipe_name} ({self.runs} runs)"

    def to_json(self) -> dict[str, Any]:
        """The manifest entry."""
        out: dict[str, Any] = {k: getattr(self, k) for k in _SOURCE_FIELDS}
        out.update((k, v) for k, v in self.provenance.items() if k not in _SOURCE_FIELDS)
        return out


_PROVENANCE_KEYS = (
    "recipe_name",
    "recipe_hash",
    "recipe_source",
    "nrtool_version",
    "git",
    "machine",
    "packages",
    "python",
    "platform",
    "renderer",
    "started_at",
    "finished_at",
)


def read_json_object(path: Path) -> dict[str, Any] | None:
    """The JSON object in ``path``, or None (unreadable, invalid, or not an object)."""
    try:
        data = json.loads(path.read_bytes())
    except (OSError, ValueError, RecursionError):
        return None
    return data if isinstance(data, dict) else None


def _recipe_manifest(directory: Path, cache: dict[Path, dict[str, Any] | None]) -> Any:
    if directory not in cache:
        m = read_json_object(directory / "manifest.json")
        ok = m is not None and m.get("scope") == "recipe"
        cache[directory] = m if ok else None
    return cache[directory]


def _provenance(manifest: Mapping[str, Any]) -> dict[str, Any]:
    return {k: manifest.get(k) for k in _PROVENANCE_KEYS if k in manifest}


def assign_sources(df: pd.DataFrame) -> tuple[pd.Series, dict[str, Source]]:
    """Per run the key of its source, and each source (sources of paper recipes only)."""
    import pandas as pd  # only where a report is made

    cache: dict[Path, dict[str, Any] | None] = {}
    keys: list[str] = []
    members: dict[str, list[int]] = {}
    meta: dict[str, tuple[str | None, str, str | None, dict[str, Any] | None]] = {}
    for i, (run_dir, name, rhash) in enumerate(
        zip(df["run_dir"], df["recipe"], df["recipe_hash"], strict=True)
    ):
        parent = Path(str(run_dir)).parent
        man = _recipe_manifest(parent, cache)
        if man is not None:
            rname = str(man.get("recipe_name") or name)
            key = f"dir:{parent}"
            meta.setdefault(key, (str(parent), rname, man.get("recipe_hash"), man))
        else:
            rname = str(name) if isinstance(name, str) else ""
            h = rhash if isinstance(rhash, str) else None
            key = f"recipe:{rname}:{h}"
            meta.setdefault(key, (None, rname, h, None))
        keys.append(key)
        members.setdefault(key, []).append(i)
    sources: dict[str, Source] = {}
    for key, (path, rname, rhash, man) in meta.items():
        if table_id_of(rname) is None:
            continue
        if man is None:  # provenance from the first run's own manifest
            first = Path(str(df["run_dir"].iloc[members[key][0]]))
            man = read_json_object(first / "manifest.json") or {}
            planned = None
        else:
            runs_list = man.get("runs")
            planned = len(runs_list) if isinstance(runs_list, list) and runs_list else None
        sources[key] = Source(path, rname, rhash, len(members[key]), planned, _provenance(man))
    return pd.Series(keys, index=df.index), sources


def choose_sources(
    sources: Mapping[str, Source],
) -> tuple[dict[str, str | None], dict[str, list[str]], list[str]]:
    """Per table id: the source key used, the ignored ones, and the warnings."""
    by_id: dict[str, list[str]] = {}
    for key, src in sources.items():
        tid = table_id_of(src.recipe_name)
        if tid is not None:
            by_id.setdefault(tid, []).append(key)
    chosen: dict[str, str | None] = dict.fromkeys(TABLE_IDS)
    ignored: dict[str, list[str]] = {tid: [] for tid in TABLE_IDS}
    notes: list[str] = []
    for tid, keys in by_id.items():
        keys = sorted(
            keys,
            key=lambda k: (
                -sources[k].runs,
                sources[k].recipe_name.endswith("_quick"),
                sources[k].path or "",
                k,
            ),
        )
        chosen[tid] = keys[0]
        ignored[tid] = keys[1:]
        if keys[1:]:
            others = ", ".join(sources[k].describe() for k in keys[1:])
            notes.append(
                f"table {tid}: {len(keys)} recipe directories; using "
                f"{sources[keys[0]].describe()}, ignoring {others}"
            )
    return chosen, ignored, notes
