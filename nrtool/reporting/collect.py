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
  ``time.<stage>.total_s``, ``time.<stage>.calls`` and ``time.<stage>.share``.

Only reading: nothing is written. pandas is imported at module level here (the reporting layer
owns it; ``design.md`` §2.3).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import pandas as pd

from nrtool.errors import ReaderError

__all__ = ["IDENTITY_COLUMNS", "collect_runs", "find_run_dirs", "load_run", "swept_keys"]

MANIFEST = "manifest.json"
METRICS = "metrics.json"
IDENTITY_COLUMNS = ("recipe", "recipe_hash", "run_id", "label", "kind", "status", "run_dir")


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        msg = f"{path}: cannot read JSON: {err}"
        raise ReaderError(msg) from err


def _scope(directory: Path) -> str | None:
    m = directory / MANIFEST
    if not m.is_file():
        return None
    data = _read_json(m)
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
        ReaderError: unreadable JSON.
    """
    row: dict[str, Any] = {"run_dir": str(run_dir)}
    man: Mapping[str, Any] = {}
    if (run_dir / MANIFEST).is_file():
        man = _read_json(run_dir / MANIFEST)
    doc: Mapping[str, Any] = {}
    finished = (run_dir / METRICS).is_file()
    if finished:
        doc = _read_json(run_dir / METRICS)
    params = man.get("params", {}) if man else {}
    row["recipe"] = man.get("recipe_name") if man else None
    row["recipe_hash"] = man.get("recipe_hash") if man else None
    row["run_id"] = man.get("run_id") if man else run_dir.name
    row["label"] = man.get("label") if man else run_dir.name
    kind = man.get("kind") if man else None
    if kind is None:
        kind = doc.get("kind", "trials" if "scenario" in doc else "unknown")
    row["kind"] = kind
    row["status"] = "finished" if finished else str(man.get("status", "missing"))
    seeds = man.get("seeds", {}) if man else {}
    row["seed"] = seeds.get("seed", doc.get("seed"))
    if "weight_seed" in seeds or "weight_seed" in doc:
        row["weight_seed"] = seeds.get("weight_seed", doc.get("weight_seed"))
    for part in ("options", "values", "axes"):
        row.update(
            {
                k: v
                for k, v in dict(params.get(part, {})).items()
                if _scalar(v) and k != "trial_seed"
            }
        )
    if kind == "trials" and doc:
        sc = doc.get("scenario", {})
        if isinstance(sc, Mapping):
            row.setdefault("scenario", sc.get("id"))
            row["task"] = sc.get("task")
        row.setdefault("feedback", doc.get("feedback"))
        fc = doc.get("feedback_config")
        if isinstance(fc, Mapping) and "weight_seed" not in row:
            row["weight_seed"] = fc.get("snn", {}).get("weight_seed")
    for k, v in dict(doc.get("metrics", {})).items():
        if _scalar(v):
            row[k] = int(v) if isinstance(v, bool) else v
    if doc:
        row["wall_s"] = doc.get("wall_s")
    for stage, t in dict(doc.get("compute_times", {})).items():
        if isinstance(t, Mapping):
            for field in ("mean_s", "total_s", "calls", "share"):
                if field in t:
                    row[f"time.{stage}.{field}"] = t[field]
    return row


def swept_keys(df: pd.DataFrame) -> list[str]:
    """Columns that vary between the runs of a table (parameters only, seeds excluded)."""
    skip = {*IDENTITY_COLUMNS, "seed", "task", "input"}
    params: list[str] = []
    for c in df.columns:
        if c in skip or c.startswith("time.") or c == "wall_s":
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
    for d in dirs:
        row = load_run(d)
        if finished_only and row["status"] != "finished":
            continue
        rows.append(row)
        if (d / METRICS).is_file():
            doc = _read_json(d / METRICS)
            for k, v in dict(doc.get("metrics", {})).items():
                if _scalar(v):
                    metric_cols[k] = None
    if not rows:
        where = ", ".join(str(p) for p in paths)
        msg = f"{where}: no finished runs found (no metrics.json)"
        raise ReaderError(msg)
    df = pd.DataFrame(rows)
    first = [c for c in IDENTITY_COLUMNS if c in df.columns]
    df = df[first + [c for c in df.columns if c not in first]]
    df.attrs["metric_columns"] = list(metric_cols)
    return df
