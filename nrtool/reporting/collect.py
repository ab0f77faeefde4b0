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

Both files are read through their typed documents (:func:`nrtool.core.documents.read_manifest`,
:func:`nrtool.core.documents.read_document`), so each value comes from a declared field.
Damaged runs: a run whose ``metrics.json`` or ``manifest.json`` is not valid JSON, not an
object, or holds a field of the wrong type (``metrics``, ``compute_times``, ``params``,
``seeds`` not objects, a stage time that is not a number …) is skipped with a
:class:`~nrtool.io._chunks.ReaderWarning` naming the file and the field, so one broken run of a
sweep does not hide the others; a metric that is a number in other runs but another scalar
(a string) in this one becomes NaN, with a warning naming the file and the key. Missing keys
are empty cells. :func:`collect_runs` raises :class:`~nrtool.errors.ReaderError` only when no
valid run remains (the message counts the skipped ones). :func:`load_run` itself raises the
``ReaderError`` of its run.

Only reading: nothing is written. pandas is imported at module level here (the reporting layer
owns it; ``design.md`` §2.3).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import pandas as pd

from nrtool.core.documents import (
    MANIFEST,
    MANIFEST_FORMAT,
    METRICS,
    CompareRunDocument,
    EmulateRunDocument,
    JsonScalar,
    MethodsRunDocument,
    RunDocument,
    RunManifest,
    SnnRunDocument,
    StageTime,
    TrialDocument,
    read_document,
    read_json,
    read_manifest,
)
from nrtool.errors import ReaderError
from nrtool.io._chunks import ReaderWarning

__all__ = ["IDENTITY_COLUMNS", "collect_runs", "find_run_dirs", "load_run", "swept_keys"]

IDENTITY_COLUMNS = ("recipe", "recipe_hash", "run_id", "label", "kind", "status", "run_dir")
#: the run kinds whose ``metrics.json`` names its input recording
_WITH_INPUT = (SnnRunDocument, EmulateRunDocument, CompareRunDocument, MethodsRunDocument)


def _warn(message: str) -> None:
    warnings.warn(message, ReaderWarning, stacklevel=3)


def _scope(directory: Path) -> str | None:
    """The scope of the run manifest in ``directory`` (None: none there, or not nrtool's)."""
    m = directory / MANIFEST
    if not m.is_file():
        return None
    try:
        data = read_json(m)
    except ReaderError as err:
        # a damaged run manifest beside metrics.json is reported when that run is loaded
        if not (directory / METRICS).is_file():
            _warn(f"{err}; folder skipped unless it holds runs")
        return None
    if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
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


def load_run(run_dir: Path) -> dict[str, Any]:
    """One tidy row of a run directory (columns in the module docstring).

    Unfinished runs (no ``metrics.json``) give a row with their status and no metrics.

    Raises:
        ReaderError: unreadable JSON, or a file or field of the wrong type (names the file).
    """
    return _load_run(run_dir)[0]


def _scalars(table: dict[str, Any]) -> dict[str, JsonScalar]:
    return {k: v for k, v in table.items() if v is None or isinstance(v, int | float | str)}


def _identity(run_dir: Path, man: RunManifest | None, doc: RunDocument | None) -> dict[str, Any]:
    """The identity columns and the seeds of a run."""
    seeds = man.seeds if man is not None else {}
    kind = man.kind if man is not None else (doc.run_kind if doc is not None else "unknown")
    status = "finished" if doc is not None else (man.status if man is not None else "missing")
    row: dict[str, Any] = {
        "recipe": man.recipe_name if man is not None else None,
        "recipe_hash": man.recipe_hash if man is not None else None,
        "run_id": man.run_id if man is not None else run_dir.name,
        "label": man.label if man is not None else run_dir.name,
        "kind": kind,
        "status": status,
        "seed": seeds.get("seed", doc.seed if doc is not None else None),
    }
    if "weight_seed" in seeds:
        row["weight_seed"] = seeds["weight_seed"]
    elif isinstance(doc, SnnRunDocument):
        row["weight_seed"] = doc.weight_seed
    if man is not None:
        p = man.params
        for part in (p.options, p.values, p.axes):
            row.update({k: v for k, v in _scalars(part).items() if k != "trial_seed"})
    return row


def _trial_columns(row: dict[str, Any], doc: TrialDocument) -> None:
    """Scenario, task, feedback and the network's weight seed of a closed-loop trial."""
    sc = doc.scenario
    row.setdefault("scenario", sc.id if sc is not None else None)
    row["task"] = sc.task if sc is not None else None
    row.setdefault("feedback", doc.feedback)
    snn = (doc.feedback_config or {}).get("snn")
    if isinstance(snn, dict) and "weight_seed" not in row:
        row["weight_seed"] = snn.get("weight_seed")


def _time_columns(doc: RunDocument) -> dict[str, Any]:
    """``time.<stage>.<field>`` and, for trials, ``ptime.<condition>.<stage>.<field>``."""
    out: dict[str, Any] = {}
    for stage, t in doc.compute_times.items():
        if isinstance(t, StageTime):
            for name in ("mean_s", "total_s", "calls", "share"):
                if (v := getattr(t, name)) is not None:
                    out[f"time.{stage}.{name}"] = v
    if isinstance(doc, TrialDocument):
        for cond, stages in (doc.perception_times or {}).items():
            for stage, c in stages.items():
                for name in ("calls", "mean_s", "std_s"):
                    if (v := getattr(c, name)) is not None:
                        out[f"ptime.{cond}.{stage}.{name}"] = v
    return out


def _load_run(run_dir: Path) -> tuple[dict[str, Any], list[str]]:
    """The row and the names of its metric columns."""
    mpath, dpath = run_dir / MANIFEST, run_dir / METRICS
    man = read_manifest(mpath) if mpath.is_file() else None
    doc = read_document(dpath) if dpath.is_file() else None
    row: dict[str, Any] = {"run_dir": str(run_dir), **_identity(run_dir, man, doc)}
    if doc is None:
        return row, []
    if isinstance(doc, TrialDocument):
        _trial_columns(row, doc)
    if isinstance(doc, _WITH_INPUT) and "input" not in row and doc.input is not None:
        row["input"] = doc.input
    if isinstance(doc, CompareRunDocument) and "calibrate" not in row and doc.calibrate:
        row["calibrate"] = doc.calibrate
    metric_keys = []
    for k, v in doc.metrics.items():
        row[k] = int(v) if isinstance(v, bool) else v
        metric_keys.append(k)
    row["wall_s"] = doc.wall_s
    row.update(_time_columns(doc))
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
