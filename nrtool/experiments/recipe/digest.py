"""A recipe's identity: its canonical form, its hash, its runs' ids and its inputs' digests.

The hash of a recipe covers its canonical form (``description`` excluded, input and parameter
files replaced by their sha256) and the nrtool version; a run's id covers its kind, parameter
set, overrides, options (files by digest), seed and the nrtool version. The forms are frozen:
options and tables added later are left out while absent or at their defaults, so that
published runs keep their ids and directories.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from functools import cache
from pathlib import Path
from typing import Any

from nrtool import __version__
from nrtool.core.hashing import sha256_tree, short_digest
from nrtool.experiments.params import PARAMETER_SETS
from nrtool.experiments.recipe.models import KIND_TABLES, Recipe
from nrtool.experiments.recipe.sweep import flatten, parse_sweep_values

__all__ = [
    "canonical_json",
    "canonical_options",
    "canonical_recipe",
    "input_digest",
    "omit_new_defaults",
    "recipe_hash",
    "run_id",
]

#: Tables added after recipes were published: left out of the hashed form while absent, so
#: that the recipes of the older kinds keep their hashes.
_NEW_TABLES = ("compare", "methods", "tune")


def canonical_json(obj: Any) -> str:
    """Compact JSON with sorted keys (the form every hash is taken over)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)


@cache  # keyed by modification time and size: an edited input is hashed again
def _digest_cached(path: str, mtime_ns: int, size: int) -> str:
    return sha256_tree(Path(path))  # a folder: its files' names and digests, sorted


def input_digest(path: str | Path) -> str:
    """Hex sha256 of an input file, or of a folder's files (relative name and content, sorted).

    Cached per (path, modification time, size): a recipe names the same input in many runs.

    Raises:
        OSError: the path cannot be read.
    """
    p = Path(path).resolve()
    st = p.stat()
    return _digest_cached(str(p), st.st_mtime_ns, st.st_size)


#: options added after runs were published: left out of every hash while at these defaults,
#: so that runs made before the option existed keep their ids and directories
_HASH_OMIT_DEFAULTS: dict[str, Any] = {"obstacles_away": False}


def omit_new_defaults(opts: dict[str, Any]) -> dict[str, Any]:
    """Drop the options of :data:`_HASH_OMIT_DEFAULTS` that are at their defaults (in place)."""
    for key, default in _HASH_OMIT_DEFAULTS.items():
        if key in opts and opts[key] == default:
            del opts[key]
    return opts


def canonical_options(opts: Mapping[str, Any], inputs: Mapping[str, str]) -> dict[str, Any]:
    """A run's options as hashed: new defaults left out, files replaced by their digest."""
    out = omit_new_defaults(dict(opts))
    for key in ("input", "scenarios_file"):
        if out.get(key) is not None:
            out[key] = {"sha256": inputs[out[key]]}
    return out


def run_id(canon: Mapping[str, Any]) -> str:
    """12 hex digits of sha256 over a run's canonical form (:func:`canonical_json`)."""
    return short_digest(canonical_json(canon), 12)


def canonical_recipe(recipe: Recipe) -> dict[str, Any]:
    """The recipe as hashed: no description, files replaced by their sha256."""
    d = recipe.model_dump(mode="json", exclude={"description", "source", "quick"})
    if not recipe.variants:
        d.pop("variants", None)  # recipes without variants hash as before
    for t in _NEW_TABLES:
        if d.get(t) is None:
            d.pop(t, None)  # recipes of the older kinds hash as before
    d["set"] = flatten(recipe.set)
    d["sweep"] = flatten(recipe.sweep)
    if recipe.params is not None and recipe.params not in PARAMETER_SETS:
        d["params"] = {"sha256": input_digest(recipe.resolve_path(recipe.params, "params"))}
    table = KIND_TABLES[recipe.kind]
    opts = omit_new_defaults(recipe.options.model_dump(mode="json"))
    swept = set(d["sweep"])
    for key in ("input", "scenarios_file"):
        if key in swept:
            opts[key] = None  # every run names its own (below)
        elif opts.get(key) is not None:
            opts[key] = {"sha256": input_digest(recipe.resolve_path(opts[key], key))}
    d[table] = opts
    for key in ("input", "scenarios_file"):
        vals = d["sweep"].get(key)
        if vals is not None:
            d["sweep"][key] = [
                {"sha256": input_digest(recipe.resolve_path(str(v), key))}
                for v in parse_sweep_values(key, vals)
            ]
    return d


def recipe_hash(recipe: Recipe) -> str:
    """16 hex digits of sha256 over the canonical recipe and the nrtool version."""
    doc = {"recipe": canonical_recipe(recipe), "nrtool": __version__}
    return short_digest(canonical_json(doc), 16)
