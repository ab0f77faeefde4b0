"""Load run directories into one tidy pandas table (one row per run).

Accepted paths, mixed freely:

* a recipe directory of ``nrtool run`` (``manifest.json`` of scope ``recipe``): its runs;
* one run directory (``manifest.json`` of scope ``run`` beside ``metrics.json``);
* a ``nrtool replay-trial`` output directory (``metrics.json`` without a manifest);
* any folder above those: searched recursively.

Columns (:func:`collect_runs`):

* identity — ``recipe``, ``recipe_hash``, ``run_id``, ``label``, ``kind``, ``status``,
  ``run_dir``;
* parameters — ``seed`` (the run's root seed), ``weight_seed`` when known, every field of the
  kind's option table (``scenario``, ``feedback``, ``input`` …), every swept key and every
  effective stage override under its dotted name (``decode.t_act``), and ``task`` for trials;
* metrics — the scalars of ``metrics.json``'s ``metrics`` (``T``, ``l_Y``, ``S`` … for trials,
  ``obstacle_points_mean`` … for ``snn``, ``n_events`` … for ``emulate``); booleans as 0/1,
  strings kept (``reason``);
* times — ``wall_s`` and, per stage of ``compute_times``, ``time.<stage>.mean_s``,
  ``time.<stage>.total_s``, ``time.<stage>.calls`` and ``time.<stage>.share``; for trials
  with per-call perception times (``metrics.json`` ``perception_times``), per condition
  (``all``, ``no_input``) and stage (``emulate``, ``snn``, ``decode``, ``total``)
  ``ptime.<condition>.<stage>.calls``, ``….mean_s`` and ``….std_s`` (seconds per call, std
  with ddof 1);
* for the kinds without an option table in the manifest (``compare``, ``methods``): the
  top-level scalars ``input`` and ``calibrate`` of ``metrics.json`` when the options lack them.

Damaged runs: a run whose ``metrics.json`` or ``manifest.json`` is not valid JSON, not an
object, or holds a section of the wrong type (``metrics``, ``compute_times``, ``params``,
``seeds`` not objects) is skipped with a :class:`~nrtool.io._chunks.ReaderWarning` naming the
file, so one broken run of a sweep does not hide the others; a metric that is a number in other
runs but not in this one becomes NaN, with a warning naming the file and the key. Missing keys
are empty cells. :func:`collect_runs` raises :class:`~nrtool.errors.ReaderError` only when no
valid run remains (the message counts the skipped ones). :func:`load_run` itself raises the
``ReaderError`` of its run.

Only reading: nothing is written. pandas is imported at module level here (the reporting layer
owns it; ``design.md`` §2.3).
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import pandas as pd

from nrtool.errors import ReaderError
from nrtool.io._chunks import ReaderWarning

__all__ = ["IDENTITY_COLUMNS", "collect_runs", "find_run_dirs", "load_run", "swept_keys"]

MANIFEST = "manifest.json"
METRICS = "metrics.json"
IDENTITY_COLUMNS = ("recipe", "recipe_hash", "run_id", "label", "kind", "status", "run_dir")
#: larger metrics/manifest files are refused unread (nrtool writes a few kB)
MAX_JSON_BYTES = 64 * 1024**2


def _warn(message: str) -> None:
    warnings.warn(message, ReaderWarning, stacklevel=3)


def _read_json(path: Path) -> Any:
    try:
        size = path.stat().st_size
        if size > MAX_JSON_BYTES:
            msg = f"{path}: {size} bytes, more than {MAX_JSON_BYTES} for a run's JSON file"
            raise ReaderError(msg)
        return json.loads(path.read_bytes())
    except (OSError, ValueError, RecursionError) as err:  # ValueError: JSON and UTF-8 errors
        msg = f"{path}: cannot read JSON: {err}"
        raise ReaderError(msg) from err


def _read_object(path: Path) -> dict[str, Any]:
    data = _read_json(path)
    if not isinstance(data, dict):
        msg = f"{path}: expected a JSON object, got {type(data).__name__}"
        raise ReaderError(msg)
    return data


def _section(path: Path, doc: Mapping[str, Any], key: str) -> Mapping[str, Any]:
    """``doc[key]`` as a mapping ({} when absent or null); another type is a ReaderError."""
    v = doc.get(key)
    if v is None:
        return {}
    if not isinstance(v, Mapping):
        msg = f"{path}: {key!r} must be a JSON object, got {type(v).__name__}"
        raise ReaderError(msg)
    return v


def _scope(directory: Path) -> str | None:
    m = directory / MANIFEST
    if not m.is_file():
        return None
    try:
        data = _read_json(m)
    except ReaderError as err:
        # a damaged run manifest beside metrics.json is reported when that run is loaded
        if not (directory / METRICS).is_file():
            _warn(f"{err}; folder skipped unless it holds runs")
        return None
    if not isinstance(data, dict) or data.get("format") != "nrtool-run-manifest":
        return None
    return str(data.get("scope"))


def find_run_dirs(paths: Iterable[str | Path]) -> list[Path]:
    """Run directories under ``paths`` (module docstring), sorted, without duplicates.

    Raises:
        ReaderError: a path that does not exist.
    """
    out: dict[Path, None] = {}

    def walk(d: Path) -> Iterator[Path]:
        scope = _scope(d)
        if scope == "run" or (scope is None and (d / METRICS).is_file()):
            yield d
            return
        for child in sorted(p for p in d.iterdir() if p.is_dir() and not p.name.startswith(".")):
            yield from walk(child)

    for raw in paths:
        p = Path(raw)
        if not p.exists():
            msg = f"{p}: no such run directory"
            raise ReaderError(msg)
        if p.is_file():
            p = p.parent
        for d in walk(p):
            out[d.resolve()] = None
    return sorted(out)


def _scalar(v: Any) -> bool:
    return v is None or isinstance(v, int | float | str | bool)


def load_run(run_dir: Path) -> dict[str, Any]:
    """One tidy row of a run directory (columns in the module docstring).

    Unfinished runs (no ``metrics.json``) give a row with their status and no metrics.

    Raises:
        ReaderError: unreadable JSON, or a file or section of the wrong type (names the file).
    """
    return _load_run(run_dir)[0]


def _load_run(run_dir: Path) -> tuple[dict[str, Any], list[str]]:
    """The row and the names of its metric columns."""
    row: dict[str, Any] = {"run_dir": str(run_dir)}
    mpath, dpath = run_dir / MANIFEST, run_dir / METRICS
    man: Mapping[str, Any] = _read_object(mpath) if mpath.is_file() else {}
    finished = dpath.is_file()
    doc: Mapping[str, Any] = _read_object(dpath) if finished else {}
    params = _section(mpath, man, "params")
    seeds = _section(mpath, man, "seeds")
    metrics = _section(dpath, doc, "metrics")
    compute = _section(dpath, doc, "compute_times")
    ptimes = _section(dpath, doc, "perception_times")
    parts = {part: _section(mpath, params, part) for part in ("options", "values", "axes")}
    row["recipe"] = man.get("recipe_name") if man else None
    row["recipe_hash"] = man.get("recipe_hash") if man else None
    row["run_id"] = man.get("run_id") if man else run_dir.name
    row["label"] = man.get("label") if man else run_dir.name
    kind = man.get("kind") if man else None
    if kind is None:
        kind = doc.get("kind", "trials" if "scenario" in doc else "unknown")
    row["kind"] = kind if isinstance(kind, str) else str(kind)
    row["status"] = "finished" if finished else str(man.get("status", "missing"))
    row["seed"] = seeds.get("seed", doc.get("seed"))
    if "weight_seed" in seeds or "weight_seed" in doc:
        row["weight_seed"] = seeds.get("weight_seed", doc.get("weight_seed"))
    for part in parts.values():
        row.update({k: v for k, v in part.items() if _scalar(v) and k != "trial_seed"})
    if kind == "trials" and doc:
        sc = doc.get("scenario", {})
        if isinstance(sc, Mapping):
            row.setdefault("scenario", sc.get("id"))
            row["task"] = sc.get("task")
        row.setdefault("feedback", doc.get("feedback"))
        fc = doc.get("feedback_config")
        snn = fc.get("snn") if isinstance(fc, Mapping) else None
        if isinstance(snn, Mapping) and "weight_seed" not in row:
            row["weight_seed"] = snn.get("weight_seed")
    for key in ("input", "calibrate"):
        if key not in row and doc.get(key) is not None and _scalar(doc.get(key)):
            row[key] = doc[key]
    metric_keys = []
    for k, v in metrics.items():
        if _scalar(v):
            row[k] = int(v) if isinstance(v, bool) else v
            metric_keys.append(k)
    if doc:
        row["wall_s"] = doc.get("wall_s") if _scalar(doc.get("wall_s")) else None
    for stage, t in compute.items():
        if isinstance(t, Mapping):
            for field in ("mean_s", "total_s", "calls", "share"):
                if field in t and _scalar(t[field]):
                    row[f"time.{stage}.{field}"] = t[field]
    for cond, stages in ptimes.items():
        if not isinstance(stages, Mapping):
            continue
        for stage, t in stages.items():
            if isinstance(t, Mapping):
                for field in ("calls", "mean_s", "std_s"):
                    if _is_number(t.get(field)):
                        row[f"ptime.{cond}.{stage}.{field}"] = t[field]
    return row, metric_keys


def swept_keys(df: pd.DataFrame) -> list[str]:
    """Columns that vary between the runs of a table (parameters only, seeds excluded)."""
    skip = {*IDENTITY_COLUMNS, "seed", "task", "input"}
    params: list[str] = []
    for c in df.columns:
        if c in skip or c.startswith(("time.", "ptime.")) or c == "wall_s":
            continue
        if c in _metric_columns(df):
            continue
        if df[c].nunique(dropna=True) > 1:
            params.append(c)
    return params


def _metric_columns(df: pd.DataFrame) -> set[str]:
    return set(df.attrs.get("metric_columns", ()))


def collect_runs(paths: Iterable[str | Path], *, finished_only: bool = True) -> pd.DataFrame:
    """Load every run under ``paths`` into one DataFrame (one row per run).

    Args:
        paths: recipe directories, run directories or folders above them.
        finished_only: drop runs without ``metrics.json``.

    Returns:
        The table; ``df.attrs["metric_columns"]`` lists the metric columns.

    Raises:
        ReaderError: a missing path, or no runs found.
    """
    dirs = find_run_dirs(paths)
    rows = []
    metric_cols: dict[str, None] = {}
    damaged: list[ReaderError] = []
    for d in dirs:
        try:
            row, keys = _load_run(d)
        except ReaderError as err:
            _warn(f"{err}; run skipped")
            damaged.append(err)
            continue
        if finished_only and row["status"] != "finished":
            continue
        rows.append(row)
        metric_cols.update(dict.fromkeys(keys))
    if not rows:
        where = ", ".join(str(p) for p in paths)
        if damaged:  # the first cause, so the one line says what to repair
            msg = f"no valid run left ({len(damaged)} damaged, skipped): {damaged[0]}"
        else:
            msg = f"{where}: no finished runs found (no metrics.json)"
        raise ReaderError(msg)
    _numeric_or_nan(rows, metric_cols)
    df = pd.DataFrame(rows)
    first = [c for c in IDENTITY_COLUMNS if c in df.columns]
    df = df[first + [c for c in df.columns if c not in first]]
    df.attrs["metric_columns"] = list(metric_cols)
    return df


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _numeric_or_nan(rows: list[dict[str, Any]], columns: Iterable[str]) -> None:
    """A metric that is a number in some runs and not in others: NaN there, with a warning."""
    for c in columns:
        vals = [r[c] for r in rows if r.get(c) is not None]
        if not any(_is_number(v) for v in vals) or all(_is_number(v) for v in vals):
            continue
        for r in rows:
            v = r.get(c)
            if v is not None and not _is_number(v):
                _warn(f"{Path(r['run_dir']) / METRICS}: metric {c!r} is {v!r}, not a number; NaN")
                r[c] = math.nan
