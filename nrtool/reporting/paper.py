"""The paper's tables from ``nrtool run`` results, side by side with the published numbers.

``nrtool report paper RUN_DIR... -o OUT_DIR`` (:mod:`nrtool.cli.report`) calls
:func:`build_paper_report` and :func:`write_paper_report`.

Which runs make which table: each table id comes from the recipe name, ``paper-<id>`` or
``paper-<id>_quick`` (``nrtool run --quick``), with ids :data:`TABLE_IDS`:

========================  =========  ========================================================
id                        kind       rows
========================  =========  ========================================================
``testing``               trials     scenario × variant (``baseline``, ``snn``); task averages
                                     ``T1`` … ``T4`` and ``all``
``methods_s30``           trials     variant (``baseline``, ``M1`` … ``M5``, ``dvs``) and
                                     ``mean M1-M5``
``decoding_s25``          trials     variant (``baseline``, ``snn``, ``raw-events``,
                                     ``random-events``)
``seeds_s31``             trials     ``baseline``, ``seed-1`` … ``seed-8`` and ``seeds mean``
``compute_times``         trials     stage × condition (during executions, no stimuli)
``real_vs_emulated``      compare    input × method × calibration
``methods_offline``       methods    input × method
``unseen_grid``           trials     scenario × variant; task rows ``T1`` … ``T4`` and ``all``
========================  =========  ========================================================

A recipe directory is a folder whose ``manifest.json`` has scope ``recipe``; runs given without
one are grouped by recipe name and hash. When several recipe directories map to one id, the one
with the most finished runs is used (ties: a full recipe before a ``_quick`` one, then the path)
and a :class:`PaperReportWarning` names the others. A table without runs is "not run": an empty
row list, never an error and never invented numbers. Runs of other recipes are ignored (one
warning).

Statistics:

* success rate S [%]: k/n with the Wilson 95 % interval (:func:`nrtool.metrics.stats
  .wilson_interval`);
* means (T [s], l_Y [m], d_G [m], N_collisions per trial): percentile bootstrap 95 % interval
  of the mean (:func:`bootstrap_mean_ci`, :data:`N_BOOT` resamples); each cell draws from its
  own generator, ``stage_rng(0, "report", "paper", table, scenario, variant, metric)``, so the
  report is deterministic and a cell does not depend on which other cells exist;
* task-average and pooled rows (``T1``, ``all``, ``mean M1-M5``, ``seeds mean``) pool the
  trials of their scenarios or variants (equal to the paper's mean of the per-scenario values
  when every scenario has the same number of trials); ``seeds mean`` also gives the standard
  deviation (ddof 1) of the per-seed success rates, ``S_std``;
* compute times: per stage and condition the exact pooled mean and standard deviation (ddof 1)
  over every perception call of every run (:func:`pooled_mean_std`, from each run's calls,
  mean and std), with a bootstrap over runs (resampling whole runs) for the interval of the mean.

Verdict per cell (:func:`verdict`): ``paper inside CI`` when the paper's value lies inside the
interval widened by the paper's rounding (half a unit of its last printed digit),
``nrtool higher`` / ``nrtool lower`` when the whole interval lies above / below it,
``no paper value`` when the paper prints none (``no nrtool value`` when nrtool's cell is empty,
e.g. every T of a batch missing).

Outputs (:func:`write_paper_report`, all under temporary names then renamed; an existing one is
replaced only with ``force``): ``index.html`` (:mod:`nrtool.reporting.html`), ``tables.md``,
``tables.tex``, ``results.json`` and the PNG figures next to them. ``results.json``::

    {"tables": {"<id>": [row, ...], ... every id of TABLE_IDS ...},
     "manifest": {"format": "nrtool-paper-report", "format_version": 1, "nrtool_version",
                  "git", "machine", "packages", "created_at", "inputs",
                  "tables": {"<id>": {"status": "ok" | "not run", "title", "kind", "runs",
                                      "recipe_dirs": [{"path", "recipe_name", "recipe_hash",
                                                       "runs", "planned", ...}],
                                      "ignored": [...], "figures": [...]}},
                  "warnings": [...], "honest_protocol"}}

Trial rows: ``scenario``, ``task``, ``variant``, ``n``, ``k``, ``S``, ``S_ci`` ([lo, hi] %),
``paper_S``, ``verdict`` (of S) and for each of ``T``, ``l_Y``, ``d_G``, ``N_collisions`` the
mean, ``<m>_std``, ``<m>_ci``, ``paper_<m>``, ``<m>_verdict``; ``timeouts``, ``paper_source``.
Compute rows: ``stage``, ``label``, ``condition``, ``column``, ``runs``, ``calls``, ``mean_s``,
``std_s``, ``mean_ci``, ``paper_mean_s``, ``paper_std_s``, ``verdict``, ``ratio_to_paper``.
Compare rows: ``input``, ``method``, ``calibrate``, ``n`` and the agreement metrics; methods
rows: ``input``, ``method``, ``n`` and the means; both with ``paper`` None and verdict
``no paper value``. Floats that are not finite are written as null.

The closed-loop figures need the trajectory files; the reporting layer may not import
:mod:`nrtool.experiments`, so the caller passes its readers (``read_trajectory``,
``read_perception``: :func:`nrtool.experiments.trial.read_trajectory_h5` and
:func:`~nrtool.experiments.trial.read_perception_h5`); without them those figures are left out.
"""

from __future__ import annotations

import json
import math
import re
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nrtool.errors import ConfigError, ReaderError, WriterError
from nrtool.reporting.paper_values import PaperValue, paper_compute_time, paper_value

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

    from nrtool.core.trajectory import Trajectory

__all__ = [
    "HONEST_PROTOCOL",
    "N_BOOT",
    "OUTPUT_NAMES",
    "TABLE_IDS",
    "TABLE_KINDS",
    "TABLE_TITLES",
    "VERDICTS",
    "Cell",
    "DisplayTable",
    "FigureSpec",
    "PaperReport",
    "PaperReportWarning",
    "Source",
    "bootstrap_mean_ci",
    "build_paper_report",
    "display_tables",
    "latex_escape",
    "pooled_mean_std",
    "provenance_lines",
    "table_id_of",
    "to_latex",
    "to_markdown",
    "verdict",
    "wilson_pct",
    "write_paper_report",
]

TABLE_IDS: tuple[str, ...] = (
    "testing",
    "methods_s30",
    "decoding_s25",
    "seeds_s31",
    "compute_times",
    "real_vs_emulated",
    "methods_offline",
    "unseen_grid",
)
TABLE_KINDS: dict[str, str] = {
    "testing": "trials",
    "methods_s30": "trials",
    "decoding_s25": "trials",
    "seeds_s31": "trials",
    "compute_times": "trials",
    "real_vs_emulated": "compare",
    "methods_offline": "methods",
    "unseen_grid": "trials",
}
TABLE_TITLES: dict[str, str] = {
    "testing": "Testing phase: scenarios 12-31, baseline and SNN feedback",
    "methods_s30": "Event emulation methods in scenario 30",
    "decoding_s25": "Decoding from raw and random events in scenario 25",
    "seeds_s31": "SNN weight initialisations in scenario 31",
    "compute_times": "Mean computation times per perception iteration",
    "real_vs_emulated": "Real vs emulated events",
    "methods_offline": "Emulation methods offline: events, SNN input and output",
    "unseen_grid": "Unseen grid scenarios (generalisation check, not in the paper)",
}
VERDICTS: tuple[str, ...] = (
    "paper inside CI",
    "nrtool higher",
    "nrtool lower",
    "no paper value",
    "no nrtool value",
)
#: Bootstrap resamples of every mean.
N_BOOT = 2000
#: What :func:`write_paper_report` writes into OUT_DIR (``--force`` replaces them).
OUTPUT_NAMES: tuple[str, ...] = ("index.html", "tables.md", "tables.tex", "results.json", "*.png")
REPORT_FORMAT = "nrtool-paper-report"

HONEST_PROTOCOL = (
    "The testing scenarios 12-31 were evaluated many times while nrtool's simulation and the "
    "parameter set paper-sim were developed, so the testing, methods, decoding, seeds and "
    "compute-time tables are not a clean test: they show how closely nrtool reproduces the "
    "paper on scenarios it has seen. From now on parameters are tuned only on the tuning and "
    "validation scenarios 1-11. The unseen_grid table is the clean generalisation check: its "
    "20 grid scenarios (5 per task) were drawn by a fixed rule (seed 2026) and frozen before "
    "they were first run, were never used for tuning, and are reported once per parameter set."
)

#: Trial metrics besides S: (column, decimals shown, unit).
_MEANS: tuple[tuple[str, int, str], ...] = (
    ("T", 2, "s"),
    ("l_Y", 3, "m"),
    ("d_G", 3, "m"),
    ("N_collisions", 2, ""),
)
_VARIANT_ORDER: dict[str, tuple[str, ...]] = {
    "testing": ("baseline", "snn"),
    "methods_s30": ("baseline", "M1", "M2", "M3", "M4", "M5", "dvs", "mean M1-M5"),
    "decoding_s25": ("baseline", "snn", "raw-events", "random-events"),
    "seeds_s31": ("baseline",),
    "unseen_grid": ("baseline", "snn"),
}
_PAPER_METHODS = ("M1", "M2", "M3", "M4", "M5")
_COMPUTE_STAGES: tuple[tuple[str, str], ...] = (
    ("emulate", "Event Emulation"),
    ("snn", "SNN Simulation"),
    ("decode", "Obs. Avoidance (decode)"),
    ("total", "Total"),
)
_CONDITIONS: tuple[tuple[str, str], ...] = (
    ("all", "During Executions"),
    ("no_input", "No Stimuli"),
)
_COMPARE_METRICS = (
    "corr",
    "iou",
    "precision",
    "recall",
    "polarity_agreement",
    "count_ratio",
    "n_events",
    "theta",
)
_METHOD_ORDER = ("m0", "m1", "m2", "m3", "m4", "m5", "dvs")
_OFFLINE_METRICS = (
    "events_mean",
    "input_pixels_mean",
    "output_spikes_mean",
    "obstacle_points_mean",
)
#: most trajectory files read for the perception-time scatter (evenly spread over the runs)
_MAX_SCATTER_FILES = 400
_MAX_SCATTER_POINTS = 20000


class PaperReportWarning(UserWarning):
    """A report-level notice (duplicate recipe directories, ignored runs, unreadable figure)."""


# --------------------------------------------------------------------------- statistics


def wilson_pct(k: int, n: int) -> tuple[float, float]:
    """Wilson 95 % interval of k/n in percent ((0, 100) when n = 0)."""
    from nrtool.metrics.stats import wilson_interval

    lo, hi = wilson_interval(k, n)
    return 100.0 * lo, 100.0 * hi


def bootstrap_mean_ci(
    values: ArrayLike,
    rng: np.random.Generator,
    n_boot: int = N_BOOT,
    alpha: float = 0.05,
    weights: ArrayLike | None = None,
) -> tuple[float, float]:
    """Percentile bootstrap interval of the (weighted) mean, vectorised.

    The draws are those of :func:`nrtool.metrics.stats.bootstrap_ci` with the mean as its
    statistic (one ``rng.integers(0, n, (n_boot, n))`` call), so both give the same interval
    up to float rounding.

    Args:
        values: float64 (n,) samples; non-finite ones are dropped.
        rng: the only source of randomness.
        n_boot: resamples.
        alpha: 1 − confidence level.
        weights: float64 (n,) non-negative weights (a resample's mean is
            Σ w·v / Σ w over its draws), or None for the plain mean.

    Returns:
        ``(lo, hi)``; NaN, NaN without finite values.
    """
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    w = None if weights is None else np.asarray(weights, dtype=np.float64).reshape(-1)
    ok = np.isfinite(v) if w is None else np.isfinite(v) & np.isfinite(w)
    v = v[ok]
    if v.size == 0:
        return math.nan, math.nan
    idx = rng.integers(0, v.size, size=(n_boot, v.size))
    if w is None:
        boots = v[idx].mean(axis=1)
    else:
        ww = w[ok][idx]
        den = ww.sum(axis=1)
        boots = np.where(den > 0, (ww * v[idx]).sum(axis=1) / np.where(den > 0, den, 1), np.nan)
        boots = boots[np.isfinite(boots)]
        if boots.size == 0:
            return math.nan, math.nan
    lo, hi = np.quantile(boots, [alpha / 2, 1 - alpha / 2])
    return float(lo), float(hi)


def pooled_mean_std(
    calls: ArrayLike, means: ArrayLike, stds: ArrayLike
) -> tuple[int, float, float]:
    """Exact mean and standard deviation (ddof 1) of the union of several samples.

    Args:
        calls: int (k,) sample sizes n_i (those ≤ 0 or non-finite are skipped).
        means: float64 (k,) sample means.
        stds: float64 (k,) sample standard deviations with ddof 1 (0 where n_i = 1).

    Returns:
        ``(N, mean, std)``: N = Σ n_i, mean = Σ n_i m_i / N,
        std = sqrt((Σ (n_i − 1) s_i² + Σ n_i (m_i − mean)²) / (N − 1)) (NaN when N < 2).
    """
    n = np.asarray(calls, dtype=np.float64).reshape(-1)
    m = np.asarray(means, dtype=np.float64).reshape(-1)
    s = np.nan_to_num(np.asarray(stds, dtype=np.float64).reshape(-1))
    ok = np.isfinite(n) & (n > 0) & np.isfinite(m)
    n, m, s = n[ok], m[ok], s[ok]
    total = int(n.sum())
    if total == 0:
        return 0, math.nan, math.nan
    mean = float((n * m).sum() / total)
    if total < 2:
        return total, mean, math.nan
    ss = float(((n - 1) * s**2).sum() + (n * (m - mean) ** 2).sum())
    return total, mean, math.sqrt(max(ss, 0.0) / (total - 1))


def verdict(ci: Sequence[float] | None, paper: PaperValue | None) -> str:
    """Compare the paper's value with nrtool's 95 % interval (module docstring).

    Args:
        ci: ``(lo, hi)`` in the paper value's unit, or None.
        paper: the published value, or None.
    """
    if paper is None:
        return "no paper value"
    if ci is None or not all(math.isfinite(c) for c in ci):
        return "no nrtool value"
    lo, hi = float(ci[0]), float(ci[1])
    # the paper's rounding, plus a hair for float noise (Wilson's bound at k = 0 is ~1e-17)
    tol = paper.tolerance + 1e-9 * max(1.0, abs(paper.value))
    if lo - tol <= paper.value <= hi + tol:
        return "paper inside CI"
    return "nrtool higher" if lo > paper.value else "nrtool lower"


def _cell_rng(*names: str | int) -> np.random.Generator:
    from nrtool.core.seeding import stage_rng

    return stage_rng(0, "report", "paper", *names)


# --------------------------------------------------------------------------- sources


def table_id_of(recipe_name: object) -> str | None:
    """Table id of a recipe name (``paper-testing``, ``paper-testing_quick`` → ``testing``)."""
    if not isinstance(recipe_name, str) or not recipe_name.startswith("paper-"):
        return None
    tid = recipe_name.removeprefix("paper-").removesuffix("_quick")
    return tid if tid in TABLE_IDS else None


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
        return {
            "path": self.path,
            "recipe_name": self.recipe_name,
            "recipe_hash": self.recipe_hash,
            "runs": self.runs,
            "planned": self.planned,
            **{k: v for k, v in self.provenance.items() if k not in ("recipe_name", "recipe_hash")},
        }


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


def _read_json_object(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_bytes())
    except (OSError, ValueError, RecursionError):
        return None
    return data if isinstance(data, dict) else None


def _recipe_manifest(directory: Path, cache: dict[Path, dict[str, Any] | None]) -> Any:
    if directory not in cache:
        m = _read_json_object(directory / "manifest.json")
        ok = m is not None and m.get("scope") == "recipe"
        cache[directory] = m if ok else None
    return cache[directory]


def _provenance(manifest: Mapping[str, Any]) -> dict[str, Any]:
    return {k: manifest.get(k) for k in _PROVENANCE_KEYS if k in manifest}


def _assign_sources(df: pd.DataFrame) -> tuple[pd.Series, dict[str, Source]]:
    """Per run the key of its source, and each source (sources of paper recipes only)."""
    import pandas as pd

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
            man = _read_json_object(first / "manifest.json") or {}
            planned = None
        else:
            runs_list = man.get("runs")
            planned = len(runs_list) if isinstance(runs_list, list) and runs_list else None
        sources[key] = Source(path, rname, rhash, len(members[key]), planned, _provenance(man))
    return pd.Series(keys, index=df.index), sources


def _choose(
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


# --------------------------------------------------------------------------- report object


@dataclass(frozen=True, slots=True)
class FigureSpec:
    """A figure of the report: drawn at write time, or copied from a run directory.

    Attributes:
        table: the table id it belongs to.
        name: PNG file name in OUT_DIR.
        caption: what it shows.
        make: builds the matplotlib figure (None when copied).
        copy_from: a PNG file to copy (None when drawn).
    """

    table: str
    name: str
    caption: str
    make: Callable[[], Figure | None] | None = None
    copy_from: Path | None = None


@dataclass
class PaperReport:
    """Everything :func:`write_paper_report` writes.

    Attributes:
        tables: per id of :data:`TABLE_IDS`, its rows (module docstring).
        manifest: the ``manifest`` of ``results.json``.
        figures: the figures, in page order.
        warnings: the warnings issued while building.
    """

    tables: dict[str, list[dict[str, Any]]]
    manifest: dict[str, Any]
    figures: list[FigureSpec] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    def results(self) -> dict[str, Any]:
        """The ``results.json`` object (non-finite floats as None)."""
        out = {
            "tables": {tid: self.tables.get(tid, []) for tid in TABLE_IDS},
            "manifest": self.manifest,
        }
        return _jsonable(out)  # type: ignore[no-any-return]

    def status(self, table: str) -> str:
        """``ok`` or ``not run``."""
        return str(self.manifest["tables"][table]["status"])


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, bool | str) or obj is None:
        return obj
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, Path):
        return str(obj)
    return str(obj)


def _warn(message: str, notes: list[str]) -> None:
    notes.append(message)
    warnings.warn(message, PaperReportWarning, stacklevel=3)


# --------------------------------------------------------------------------- trial tables


def _natural(v: object) -> tuple[int, float, str]:
    s = str(v)
    if re.fullmatch(r"T\d+", s):
        return (2, float(s[1:]), s)
    if s == "all":
        return (3, 0.0, s)
    try:
        return (0, float(s), s)
    except ValueError:
        return (1, 0.0, s)


def _variant_key(table: str) -> Callable[[str], tuple[int, tuple[int, float, str]]]:
    order = _VARIANT_ORDER.get(table, ("baseline",))

    def key(v: str) -> tuple[int, tuple[int, float, str]]:
        if v in order:
            return (order.index(v), (0, 0.0, v))
        m = re.fullmatch(r"seed-(\d+)", v)
        if m:
            return (len(order), (0, float(m.group(1)), v))
        if v == "seeds mean":
            return (len(order) + 2, (0, 0.0, v))
        return (len(order) + 1, _natural(v))

    return key


def _finite_int(v: Any) -> int | None:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return int(f) if math.isfinite(f) else None


def _variants(table: str, df: pd.DataFrame) -> list[str]:
    """``baseline`` for runs without feedback, else the variant (module docstring)."""
    fb = df["feedback"] if "feedback" in df.columns else [None] * len(df)
    var = df["variant"] if "variant" in df.columns else [None] * len(df)
    ws = df["weight_seed"] if "weight_seed" in df.columns else [None] * len(df)
    out: list[str] = []
    for f, v, w in zip(fb, var, ws, strict=True):
        if str(f) == "none":
            out.append("baseline")
        elif table == "seeds_s31" and _finite_int(w) is not None:
            out.append(f"seed-{_finite_int(w)}")
        elif isinstance(v, str) and v:
            out.append(v)
        else:
            out.append(str(f))
    return out


def _num(series: Any) -> NDArray[np.float64]:
    import pandas as pd

    return np.asarray(pd.to_numeric(series, errors="coerce"), dtype=np.float64)


def _mean(x: NDArray[np.float64]) -> float:
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else math.nan


def _std(x: NDArray[np.float64]) -> float:
    x = x[np.isfinite(x)]
    return float(x.std(ddof=1)) if x.size > 1 else math.nan


def _trial_row(
    table: str, scenario: str, task: Any, variant: str, g: pd.DataFrame, n_boot: int
) -> dict[str, Any]:
    s = _num(g["S"]) if "S" in g.columns else np.zeros(0)
    s = s[np.isfinite(s)]
    n, k = int(s.size), int((s > 0).sum())
    ci = wilson_pct(k, n)
    p_s = paper_value(table, scenario, variant, "S")
    row: dict[str, Any] = {
        "scenario": scenario,
        "task": task,
        "variant": variant,
        "n": n,
        "k": k,
        "S": 100.0 * k / n if n else math.nan,
        "S_ci": [ci[0], ci[1]] if n else [math.nan, math.nan],
        "paper_S": p_s.value if p_s else None,
        "verdict": verdict(ci if n else None, p_s),
    }
    sources = [p_s.source] if p_s else []
    for metric, _, _ in _MEANS:
        x = _num(g[metric]) if metric in g.columns else np.full(len(g), np.nan)
        rng = _cell_rng(table, scenario, variant, metric)
        mci = bootstrap_mean_ci(x, rng, n_boot)
        p = paper_value(table, scenario, variant, metric)
        row[metric] = _mean(x)
        row[f"{metric}_std"] = _std(x)
        row[f"{metric}_ci"] = [mci[0], mci[1]]
        row[f"paper_{metric}"] = p.value if p else None
        row[f"{metric}_verdict"] = verdict(mci, p)
        if p and p.source not in sources:
            sources.append(p.source)
    reasons = g["reason"].astype(str) if "reason" in g.columns else None
    row["timeouts"] = int((reasons == "timeout").sum()) if reasons is not None else None
    row["paper_source"] = "; ".join(sources) if sources else None
    return row


def _task_label(task: Any) -> str | None:
    t = _finite_int(task)
    return f"T{t}" if t is not None else None


def _trial_table(table: str, df: pd.DataFrame, n_boot: int) -> list[dict[str, Any]]:
    """Rows of a trial table (module docstring): per scenario × variant plus pooled rows."""
    df = df.assign(_variant=_variants(table, df))
    df = df.assign(_scenario=[str(s) for s in df["scenario"]])
    vkey = _variant_key(table)
    rows: list[dict[str, Any]] = []
    scenarios = sorted(set(df["_scenario"]), key=_natural)
    tasks: dict[str, Any] = {}
    for sc in scenarios:
        d_sc = df[df["_scenario"] == sc]
        task = d_sc["task"].iloc[0] if "task" in d_sc.columns else None
        tasks[sc] = task
        for v in sorted(set(d_sc["_variant"]), key=vkey):
            g = d_sc[d_sc["_variant"] == v]
            rows.append(_trial_row(table, sc, _finite_int(task), v, g, n_boot))
    variants = sorted(set(df["_variant"]), key=vkey)
    if table in ("testing", "unseen_grid"):
        labels = {sc: _task_label(t) for sc, t in tasks.items()}
        for label in sorted({lb for lb in labels.values() if lb}, key=_natural):
            scs = [sc for sc, lb in labels.items() if lb == label]
            d_t = df[df["_scenario"].isin(scs)]
            for v in variants:
                g = d_t[d_t["_variant"] == v]
                if len(g):
                    rows.append(_trial_row(table, label, int(label[1:]), v, g, n_boot))
        if len(scenarios) > 1:
            for v in variants:
                g = df[df["_variant"] == v]
                rows.append(_trial_row(table, "all", None, v, g, n_boot))
    if table == "methods_s30" and all(m in variants for m in _PAPER_METHODS):
        g = df[df["_variant"].isin(_PAPER_METHODS)]
        sc = scenarios[0] if len(scenarios) == 1 else "all"
        rows.append(_trial_row(table, sc, _finite_int(tasks.get(sc)), "mean M1-M5", g, n_boot))
    if table == "seeds_s31":
        seeds = [v for v in variants if v.startswith("seed-")]
        if len(seeds) > 1:
            g = df[df["_variant"].isin(seeds)]
            sc = scenarios[0] if len(scenarios) == 1 else "all"
            row = _trial_row(table, sc, _finite_int(tasks.get(sc)), "seeds mean", g, n_boot)
            rates = np.array(
                [r["S"] for r in rows if r["variant"] in seeds and r["scenario"] == sc]
            )
            row["S_std"] = _std(rates)
            p = paper_value(table, sc, "seeds mean", "S")
            row["paper_S_std"] = p.std if p else None
            row["seeds"] = len(seeds)
            rows.append(row)
    return rows


# --------------------------------------------------------------------------- other tables


def _compute_table(df: pd.DataFrame, n_boot: int) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    for cond, column in _CONDITIONS:
        for stage, label in _COMPUTE_STAGES:
            base = f"ptime.{cond}.{stage}"
            if f"{base}.calls" not in df.columns or f"{base}.mean_s" not in df.columns:
                continue
            calls = _num(df[f"{base}.calls"])
            means = _num(df[f"{base}.mean_s"])
            stds = _num(df[f"{base}.std_s"]) if f"{base}.std_s" in df.columns else calls * 0
            ok = np.isfinite(calls) & (calls > 0) & np.isfinite(means)
            if not ok.any():
                continue
            total, mean, std = pooled_mean_std(calls[ok], means[ok], stds[ok])
            ci = bootstrap_mean_ci(
                means[ok], _cell_rng("compute_times", cond, stage), n_boot, weights=calls[ok]
            )
            p = paper_compute_time(stage, cond)
            rows.append(
                {
                    "stage": stage,
                    "label": label,
                    "condition": cond,
                    "column": column,
                    "runs": int(ok.sum()),
                    "calls": total,
                    "mean_s": mean,
                    "std_s": std,
                    "mean_ci": [ci[0], ci[1]],
                    "paper_mean_s": p.value if p else None,
                    "paper_std_s": p.std if p else None,
                    "verdict": verdict(ci, p),
                    "ratio_to_paper": mean / p.value if p and p.value > 0 else None,
                    "paper_source": p.source if p else None,
                }
            )
    return rows


def _methods_in(df: pd.DataFrame, suffixes: Sequence[str]) -> list[str]:
    found: set[str] = set()
    for c in df.columns:
        head, _, tail = str(c).rpartition(".")
        if head and tail in suffixes and head != "real" and not head.startswith(("time", "ptime")):
            found.add(head)

    def key(m: str) -> tuple[int, str]:
        low = m.lower()
        return (_METHOD_ORDER.index(low) if low in _METHOD_ORDER else len(_METHOD_ORDER), m)

    return sorted(found, key=key)


def _col_mean(g: pd.DataFrame, col: str) -> float:
    return _mean(_num(g[col])) if col in g.columns else math.nan


def _group_by_input(df: pd.DataFrame, extra: str | None) -> list[tuple[str, str | None, Any]]:
    inputs = [str(v) for v in df["input"]] if "input" in df.columns else [""] * len(df)
    if extra is not None and extra in df.columns:
        extras: list[str | None] = [None if _isnan(v) else str(v) for v in df[extra]]
    else:
        extras = [None] * len(df)
    df = df.assign(_input=inputs, _extra=[e if e is not None else "" for e in extras])
    out = []
    for inp in sorted(set(inputs)):
        d_in = df[df["_input"] == inp]
        out += [(inp, ex or None, d_in[d_in["_extra"] == ex]) for ex in sorted(set(d_in["_extra"]))]
    return out


def _isnan(v: Any) -> bool:
    return v is None or (isinstance(v, float) and math.isnan(v))


def _compare_table(df: pd.DataFrame) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    methods = _methods_in(df, _COMPARE_METRICS)
    for inp, calibrate, g in _group_by_input(df, "calibrate"):
        for m in methods:
            if not any(
                f"{m}.{k}" in g.columns and np.isfinite(_num(g[f"{m}.{k}"])).any()
                for k in _COMPARE_METRICS
            ):
                continue
            row: dict[str, Any] = {"input": inp, "method": m, "calibrate": calibrate, "n": len(g)}
            for k in _COMPARE_METRICS:
                row[k] = _col_mean(g, f"{m}.{k}")
            row["real_n_events"] = _col_mean(g, "real.n_events")
            row["n_intervals"] = _col_mean(g, "n_intervals")
            row["paper"] = None
            row["verdict"] = "no paper value"
            rows.append(row)
    return rows


def _methods_table(df: pd.DataFrame) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    methods = _methods_in(df, _OFFLINE_METRICS)
    for inp, _, g in _group_by_input(df, None):
        for m in methods:
            row: dict[str, Any] = {"input": inp, "method": m, "n": len(g)}
            for k in _OFFLINE_METRICS:
                row[k] = _col_mean(g, f"{m}.{k}")
            if all(math.isnan(row[k]) for k in _OFFLINE_METRICS):
                continue
            row["paper"] = None
            row["verdict"] = "no paper value"
            rows.append(row)
    return rows


# --------------------------------------------------------------------------- figures


def _safe_name(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("._-")[:80] or "run"


def _trial_figures(
    table: str,
    rows: list[dict[str, Any]],
) -> list[FigureSpec]:
    from nrtool.reporting import plots

    per_sc = [r for r in rows if not re.fullmatch(r"T\d+|all", str(r["scenario"]))]
    pooled = [r for r in rows if re.fullmatch(r"T\d+|all", str(r["scenario"]))]
    specs: list[FigureSpec] = []
    if table == "testing":
        specs.append(
            FigureSpec(
                table,
                "testing_success.png",
                "Success rate per scenario (Wilson 95 % CI) and the paper's",
                lambda: plots.paper_success_figure(per_sc, x_key="scenario"),
            )
        )
        specs.append(
            FigureSpec(
                table,
                "testing_T_lY.png",
                "Execution time T and trajectory length l_Y per scenario: "
                "baseline vs module (bootstrap 95 % CI) and the paper's",
                lambda: plots.paper_metric_panels(
                    per_sc,
                    (("T", "T [s]"), ("l_Y", "l_Y [m]")),
                    x_key="scenario",
                    series_key="variant",
                ),
            )
        )
    elif table == "unseen_grid":
        specs.append(
            FigureSpec(
                table,
                "unseen_grid_tasks.png",
                "Success per task on the unseen grid scenarios (Wilson 95 % CI)",
                lambda: plots.paper_success_figure(pooled, x_key="scenario", xlabel="task"),
            )
        )
        specs.append(
            FigureSpec(
                table,
                "unseen_grid_success.png",
                "Success per unseen grid scenario (Wilson 95 % CI)",
                lambda: plots.paper_success_figure(per_sc, x_key="scenario", rotate=True),
            )
        )
    elif table == "seeds_s31":
        specs.append(
            FigureSpec(
                table,
                "seeds_s31.png",
                "Success per SNN weight seed (Wilson 95 % CI); the paper's "
                "mean ± std over its eight seeds as a band",
                lambda: plots.seed_spread_figure(rows),
            )
        )
    else:
        stem = {"methods_s30": "methods_s30", "decoding_s25": "decoding_s25"}[table]
        what = {"methods_s30": "Emulation methods", "decoding_s25": "Decoding controls"}[table]
        specs.append(
            FigureSpec(
                table,
                f"{stem}.png",
                f"{what}: S (Wilson 95 % CI), T and l_Y (bootstrap 95 % CI) "
                "per variant, with the paper's values",
                lambda: plots.paper_metric_panels(
                    rows, (("S", "S [%]"), ("T", "T [s]"), ("l_Y", "l_Y [m]")), x_key="variant"
                ),
            )
        )
    return specs


def _trajectory_spec(
    df: pd.DataFrame, read_trajectory: Callable[[Path], Trajectory], notes: list[str]
) -> FigureSpec | None:
    """One baseline and one SNN trial per task of the testing table (lowest seed)."""
    from nrtool.reporting import plots

    df = df.assign(_variant=_variants("testing", df), _scenario=[str(s) for s in df["scenario"]])
    picks: list[tuple[str, Path | None, Path | None]] = []
    tasks = sorted({t for t in (_finite_int(x) for x in df.get("task", [])) if t is not None})
    for t in tasks:
        d_t = df[[_finite_int(x) == t for x in df["task"]]]
        for sc in sorted(set(d_t["_scenario"]), key=_natural):
            d = d_t[d_t["_scenario"] == sc]
            chosen: dict[str, Path | None] = {}
            for v in ("baseline", "snn"):
                g = d[d["_variant"] == v]
                g = g.iloc[np.argsort(_num(g["seed"]), kind="stable")] if "seed" in g else g
                paths = [Path(str(p)) / "trajectory.h5" for p in g["run_dir"]]
                chosen[v] = next((p for p in paths if p.is_file()), None)
            if chosen["baseline"] is not None and chosen["snn"] is not None:
                picks.append((f"Task {t}, scenario {sc}", chosen["baseline"], chosen["snn"]))
                break
    if not picks:
        return None

    def make() -> Figure | None:
        panels = []
        for title, b, s in picks:
            try:
                tb = read_trajectory(b) if b else None
                ts = read_trajectory(s) if s else None
            except ReaderError as err:
                _warn(f"trajectory figure: {err}; panel left out", notes)
                continue
            panels.append((title, tb, ts))
        return plots.trajectory_comparison_figure(panels) if panels else None

    return FigureSpec(
        "testing",
        "testing_trajectories.png",
        "End-effector paths of one baseline and one module trial per task "
        "(lowest trial seed): top view x-y and side view x-z",
        make,
    )


def _scatter_spec(
    df: pd.DataFrame,
    read_perception: Callable[[Path], Mapping[str, NDArray[np.float64]]],
    notes: list[str],
) -> FigureSpec | None:
    paths = [Path(str(p)) / "trajectory.h5" for p in df["run_dir"]]
    paths = [p for p in paths if p.is_file()]
    if not paths:
        return None
    if len(paths) > _MAX_SCATTER_FILES:
        pick = np.linspace(0, len(paths) - 1, _MAX_SCATTER_FILES).round().astype(int)
        paths = [paths[i] for i in np.unique(pick)]

    def make() -> Figure | None:
        from nrtool.reporting import plots

        cols: dict[str, list[NDArray[np.float64]]] = {
            "n_events": [],
            "n_input_pixels": [],
            "snn_s": [],
        }
        for p in paths:
            try:
                tab = read_perception(p)
            except ReaderError as err:
                _warn(f"compute-time figure: {err}; run left out", notes)
                continue
            if not all(k in tab for k in (*cols, "presented")):
                continue
            sel = (tab["presented"] > 0) & np.isfinite(tab["snn_s"])
            for k in cols:
                cols[k].append(np.asarray(tab[k], np.float64)[sel])
        if not cols["snn_s"]:
            return None
        arr = {k: np.concatenate(v) for k, v in cols.items()}
        n = arr["snn_s"].size
        if n > _MAX_SCATTER_POINTS:
            keep = np.sort(
                _cell_rng("compute_times", "scatter").choice(n, _MAX_SCATTER_POINTS, replace=False)
            )
            arr = {k: v[keep] for k, v in arr.items()}
        return plots.perception_time_scatter(
            arr["n_events"], arr["n_input_pixels"], 1e3 * arr["snn_s"], n_total=n
        )

    return FigureSpec(
        "compute_times",
        "compute_times_scatter.png",
        "SNN simulation time per presentation vs the number of emulated events "
        "and of SNN input pixels (per perception call)",
        make,
    )


def _copied_figures(
    table: str, df: pd.DataFrame, names: Callable[[Path], Sequence[str]]
) -> list[FigureSpec]:
    specs: list[FigureSpec] = []
    used: set[str] = set()
    labels = df["label"] if "label" in df.columns else df["run_dir"]
    for run_dir, label in sorted(zip(df["run_dir"], labels, strict=True), key=lambda t: str(t[0])):
        d = Path(str(run_dir))
        for fname in names(d):
            src = d / fname
            if src.is_file() and src.suffix.lower() == ".png":
                tag = _safe_name(str(label) if isinstance(label, str) else d.name)
                name = f"{table}-{tag}-{_safe_name(src.stem)}"
                k = 1
                while f"{name}.png" in used:  # labels cut to 80 characters may collide
                    k += 1
                    name = f"{table}-{tag}-{_safe_name(src.stem)}-{k}"
                used.add(f"{name}.png")
                specs.append(
                    FigureSpec(table, f"{name}.png", f"{src.stem} of run {label}", copy_from=src)
                )
    return specs


def _compare_figure_names(d: Path) -> Sequence[str]:
    return ("examples.png", "agreement.png")


def _methods_figure_names(d: Path) -> Sequence[str]:
    doc = _read_json_object(d / "metrics.json") or {}
    figs = doc.get("figures")
    if isinstance(figs, list) and all(isinstance(f, str) for f in figs):
        # names only: a figure entry may not point outside its run directory
        return [Path(f).name for f in figs]
    return ("event_images.png", "spikes.png")


# --------------------------------------------------------------------------- build


def build_paper_report(
    paths: Iterable[str | Path],
    *,
    environment: Mapping[str, Any] | None = None,
    read_trajectory: Callable[[Path], Trajectory] | None = None,
    read_perception: Callable[[Path], Mapping[str, NDArray[np.float64]]] | None = None,
    n_boot: int = N_BOOT,
) -> PaperReport:
    """Collect the runs under ``paths`` into the paper's tables (module docstring).

    Args:
        paths: recipe directories, run directories or folders above them.
        environment: the reporting machine's ``nrtool_version``, ``git``, ``machine``,
            ``packages`` and ``created_at`` for the manifest (missing keys: null).
        read_trajectory: reads a ``trajectory.h5`` (for the trajectory figure), or None.
        read_perception: reads its ``/perception`` table (for the compute-time scatter), or None.
        n_boot: bootstrap resamples per mean.

    Raises:
        ReaderError: a missing path, or no finished runs under ``paths``.
        ConfigError: runs, but none of a paper recipe (``paper-<id>``).
    """
    from nrtool.reporting.collect import collect_runs

    paths = [Path(p) for p in paths]
    notes: list[str] = []
    df = collect_runs(paths)
    src_keys, sources = _assign_sources(df)
    df = df.assign(_source=src_keys)
    other = df[~df["_source"].isin(list(sources))]
    if len(other) == len(df):
        names = sorted({str(r) for r in df["recipe"]})
        msg = (
            f"{', '.join(map(str, paths))}: {len(df)} runs, none of a paper recipe "
            f"(paper-<id> with id one of {', '.join(TABLE_IDS)}); found {', '.join(names)}"
        )
        raise ConfigError(msg)
    if len(other):
        names = sorted({str(r) for r in other["recipe"]})
        _warn(f"ignored {len(other)} runs of non-paper recipes: {', '.join(names)}", notes)
    chosen, ignored, dup_notes = _choose(sources)
    for note in dup_notes:
        _warn(note, notes)
    tables: dict[str, list[dict[str, Any]]] = {}
    figures: list[FigureSpec] = []
    table_meta: dict[str, dict[str, Any]] = {}
    for tid in TABLE_IDS:
        key = chosen[tid]
        kind = TABLE_KINDS[tid]
        meta: dict[str, Any] = {"title": TABLE_TITLES[tid], "kind": kind}
        sub = df[df["_source"] == key] if key is not None else df.iloc[0:0]
        wrong = sub[sub["kind"].astype(str) != kind]
        if len(wrong):
            kinds = ", ".join(sorted({str(k) for k in wrong["kind"]}))
            _warn(
                f"table {tid}: {len(wrong)} runs of kind {kinds} ignored (expected {kind})", notes
            )
            sub = sub[sub["kind"].astype(str) == kind]
        rows = _table_rows(tid, sub, n_boot) if len(sub) else []
        meta["status"] = "ok" if rows else "not run"
        meta["runs"] = len(sub)
        meta["recipe_dirs"] = [sources[key].to_json()] if key is not None and rows else []
        meta["ignored"] = [sources[k].to_json() for k in ignored[tid]]
        if key is not None and not rows and len(sub):
            _warn(f"table {tid}: {len(sub)} runs but no rows (metrics missing)", notes)
        tables[tid] = rows
        specs = (
            _figure_specs(tid, rows, sub, read_trajectory, read_perception, notes) if rows else []
        )
        meta["figures"] = [s.name for s in specs]
        figures += specs
        table_meta[tid] = meta
    env = dict(environment or {})
    manifest = {
        "format": REPORT_FORMAT,
        "format_version": 1,
        "nrtool_version": env.get("nrtool_version"),
        "git": env.get("git"),
        "machine": env.get("machine"),
        "packages": env.get("packages"),
        "created_at": env.get("created_at"),
        "inputs": [str(p) for p in paths],
        "n_boot": n_boot,
        "tables": table_meta,
        "warnings": notes,
        "honest_protocol": HONEST_PROTOCOL,
    }
    return PaperReport(tables, manifest, figures, notes)


def _table_rows(tid: str, sub: pd.DataFrame, n_boot: int) -> list[dict[str, Any]]:
    if tid == "compute_times":
        return _compute_table(sub, n_boot)
    if tid == "real_vs_emulated":
        return _compare_table(sub)
    if tid == "methods_offline":
        return _methods_table(sub)
    if "scenario" not in sub.columns or "S" not in sub.columns:
        return []
    return _trial_table(tid, sub, n_boot)


def _figure_specs(
    tid: str,
    rows: list[dict[str, Any]],
    sub: pd.DataFrame,
    read_trajectory: Callable[[Path], Trajectory] | None,
    read_perception: Callable[[Path], Mapping[str, NDArray[np.float64]]] | None,
    notes: list[str],
) -> list[FigureSpec]:
    specs: list[FigureSpec] = []
    if tid == "compute_times":
        if read_perception is not None:
            spec = _scatter_spec(sub, read_perception, notes)
            specs += [spec] if spec else []
        return specs
    if tid == "real_vs_emulated":
        return _copied_figures(tid, sub, _compare_figure_names)
    if tid == "methods_offline":
        return _copied_figures(tid, sub, _methods_figure_names)
    specs += _trial_figures(tid, rows)
    if tid == "testing" and read_trajectory is not None:
        spec = _trajectory_spec(sub, read_trajectory, notes)
        specs += [spec] if spec else []
    return specs


# --------------------------------------------------------------------------- display


@dataclass(frozen=True, slots=True)
class Cell:
    """One displayed cell: its text and, for a paper cell, the verdict (for colouring)."""

    text: str
    verdict: str | None = None


@dataclass(frozen=True, slots=True)
class DisplayTable:
    """A table as shown in Markdown, LaTeX and HTML.

    Attributes:
        id: table id.
        title: caption.
        status: ``ok`` or ``not run``.
        headers: column headers.
        rows: cells per row.
        notes: lines printed under the table.
    """

    id: str
    title: str
    status: str
    headers: tuple[str, ...]
    rows: tuple[tuple[Cell, ...], ...]
    notes: tuple[str, ...] = ()


def _f(v: Any, digits: int) -> str:
    if v is None:
        return "–"
    try:
        x = float(v)
    except (TypeError, ValueError):
        return str(v)
    return f"{x:.{digits}f}" if math.isfinite(x) else "–"


def _value_ci(v: Any, ci: Sequence[Any] | None, digits: int) -> str:
    text = _f(v, digits)
    if text == "–" or not ci or any(c is None or not math.isfinite(float(c)) for c in ci):
        return text
    return f"{text} [{_f(ci[0], digits)}, {_f(ci[1], digits)}]"


def _paper_cell(p: Any, verdict_text: str, digits: int, std: Any = None) -> Cell:
    if p is None:
        return Cell("–", verdict_text)
    text = _f(p, digits) + (f" ± {_f(std, digits)}" if std is not None else "")
    return Cell(f"{text} ({verdict_text})", verdict_text)


def _trial_display(tid: str, rows: list[dict[str, Any]]) -> DisplayTable:
    metrics = [("S", 1, "S [%]")] + [(m, d, f"{m} [{u}]" if u else m) for m, d, u in _MEANS]
    with_paper = [m for m, _, _ in metrics if any(r.get(f"paper_{m}") is not None for r in rows)]
    headers = ["scenario", "variant", "n"]
    for m, _, h in metrics:
        headers.append(f"{h} (95 % CI)")
        if m in with_paper:
            headers.append(f"paper {m}")
    body = []
    for r in rows:
        cells = [Cell(str(r["scenario"])), Cell(str(r["variant"])), Cell(str(r["n"]))]
        for m, d, _ in metrics:
            extra = f" ± {_f(r['S_std'], 1)} sd" if m == "S" and r.get("S_std") is not None else ""
            cells.append(Cell(_value_ci(r[m], r.get(f"{m}_ci"), d) + extra))
            if m in with_paper:
                vk = "verdict" if m == "S" else f"{m}_verdict"
                std = r.get("paper_S_std") if m == "S" else None
                # the paper's value as printed (0.625, not 0.62)
                pv = paper_value(tid, str(r["scenario"]), str(r["variant"]), m)
                cells.append(_paper_cell(r.get(f"paper_{m}"), r[vk], pv.decimals if pv else d, std))
        if not with_paper:  # a new experiment: one column says so on every row
            cells.append(Cell("– (no paper value)", "no paper value"))
        body.append(tuple(cells))
    if not with_paper:
        headers.append("paper")
    notes = [
        "S: success rate with its Wilson 95 % CI; other columns: mean with its percentile "
        "bootstrap 95 % CI; paper cells: the paper's value (verdict)."
    ]
    missing = [m for m, _, _ in metrics if m not in with_paper]
    if missing and with_paper and rows:
        notes.append(
            f"The paper gives no value for {', '.join(missing)} here (verdict 'no paper value')."
        )
    if not with_paper and rows:
        notes.append("The paper has no values for this table (verdict 'no paper value').")
    if tid in ("testing", "unseen_grid"):
        notes.append("T1-T4: task averages, pooled over the task's trials; all: every scenario.")
    return DisplayTable(
        tid,
        TABLE_TITLES[tid],
        "ok" if rows else "not run",
        tuple(headers),
        tuple(body),
        tuple(notes),
    )


def _ms(v: Any) -> float | None:
    """Seconds → milliseconds (None stays None)."""
    return None if v is None else 1e3 * float(v)


def _compute_display(rows: list[dict[str, Any]]) -> DisplayTable:
    headers = (
        "stage",
        "condition",
        "runs",
        "calls",
        "nrtool [ms] mean ± std (95 % CI of mean)",
        "paper [ms] mean ± std",
        "nrtool / paper",
    )
    body = []
    for r in rows:
        ms = "–"
        if r["mean_s"] is not None:
            ms = f"{_f(_ms(r['mean_s']), 3)} ± {_f(_ms(r['std_s']), 3)}"
            ms += f" [{_f(_ms(r['mean_ci'][0]), 3)}, {_f(_ms(r['mean_ci'][1]), 3)}]"
        pcell = _paper_cell(_ms(r["paper_mean_s"]), r["verdict"], 0, _ms(r["paper_std_s"]))
        body.append(
            (
                Cell(r["label"]),
                Cell(r["column"]),
                Cell(str(r["runs"])),
                Cell(str(r["calls"])),
                Cell(ms),
                pcell,
                Cell(_f(r["ratio_to_paper"], 3)),
            )
        )
    notes = (
        "Per perception call; 'No Stimuli' = presentations with an empty SNN input. Mean "
        "and std pooled exactly over every call of every run; the CI resamples whole runs.",
    )
    return DisplayTable(
        "compute_times",
        TABLE_TITLES["compute_times"],
        "ok" if rows else "not run",
        headers,
        tuple(body),
        notes,
    )


def _short_input(v: Any) -> str:
    return Path(str(v)).name or str(v)


def _compare_display(rows: list[dict[str, Any]]) -> DisplayTable:
    headers = (
        "input",
        "method",
        "calibrate",
        "n",
        "corr",
        "IoU",
        "precision",
        "recall",
        "polarity agr.",
        "count ratio",
        "events",
        "θ",
        "real events",
        "paper",
    )
    body = [
        (
            Cell(_short_input(r["input"])),
            Cell(str(r["method"])),
            Cell(str(r["calibrate"] or "–")),
            Cell(str(r["n"])),
            *(Cell(_f(r[k], 3)) for k in _COMPARE_METRICS[:6]),
            Cell(_f(r["n_events"], 0)),
            Cell(_f(r["theta"], 3)),
            Cell(_f(r["real_n_events"], 0)),
            Cell("– (no paper value)", "no paper value"),
        )
        for r in rows
    ]
    notes = ("The paper compares real and emulated events only in a figure: no paper values.",)
    return DisplayTable(
        "real_vs_emulated",
        TABLE_TITLES["real_vs_emulated"],
        "ok" if rows else "not run",
        headers,
        tuple(body),
        notes,
    )


def _methods_display(rows: list[dict[str, Any]]) -> DisplayTable:
    headers = (
        "input",
        "method",
        "n",
        "events",
        "SNN input px",
        "output spikes",
        "obstacle points",
        "paper",
    )
    body = [
        (
            Cell(_short_input(r["input"])),
            Cell(str(r["method"])),
            Cell(str(r["n"])),
            *(Cell(_f(r[k], 1)) for k in _OFFLINE_METRICS),
            Cell("– (no paper value)", "no paper value"),
        )
        for r in rows
    ]
    notes = ("Means per event image. The paper shows these only in figures: no paper values.",)
    return DisplayTable(
        "methods_offline",
        TABLE_TITLES["methods_offline"],
        "ok" if rows else "not run",
        headers,
        tuple(body),
        notes,
    )


def display_tables(report: PaperReport) -> list[DisplayTable]:
    """Every table of :data:`TABLE_IDS` in display form (a not-run table has no rows)."""
    out: list[DisplayTable] = []
    tables = report.results()["tables"]  # NaN → None, as results.json holds them
    for tid in TABLE_IDS:
        rows = tables[tid]
        if tid == "compute_times":
            out.append(_compute_display(rows))
        elif tid == "real_vs_emulated":
            out.append(_compare_display(rows))
        elif tid == "methods_offline":
            out.append(_methods_display(rows))
        else:
            out.append(_trial_display(tid, rows))
    return out


def provenance_lines(report: PaperReport, tid: str) -> list[str]:
    """Where a table's numbers come from: recipe, hash, runs, nrtool, git, machine, packages."""
    meta = report.manifest["tables"][tid]
    lines = []
    for src in meta["recipe_dirs"]:
        git = src.get("git") or {}
        commit = git.get("commit") if isinstance(git, Mapping) else None
        dirty = " (dirty)" if isinstance(git, Mapping) and git.get("dirty") else ""
        mach = src.get("machine") or {}
        mtext = (
            ", ".join(f"{k} {v}" for k, v in mach.items())
            if isinstance(mach, Mapping)
            else str(mach)
        )
        pk = src.get("packages") or {}
        ptext = (
            ", ".join(f"{k} {v}" for k, v in pk.items() if v)
            if isinstance(pk, Mapping)
            else str(pk)
        )
        planned = f" of {src['planned']} planned" if src.get("planned") else ""
        lines += [
            f"recipe {src['recipe_name']} (hash {src['recipe_hash']}), {src['runs']} finished "
            f"runs{planned}; directory {src['path'] or '(run directories)'}",
            f"nrtool {src.get('nrtool_version')}, git {commit or 'unknown'}{dirty}; "
            f"machine: {mtext or 'unknown'}",
            f"packages: {ptext or 'unknown'}",
        ]
    for src in meta["ignored"]:
        lines.append(f"ignored: {src['path'] or src['recipe_name']} ({src['runs']} runs)")
    return lines


def to_markdown(report: PaperReport) -> str:
    """``tables.md``: every table in GitHub Markdown (a ``##`` heading each), with provenance."""
    # no title: the README splices this file under its own results heading, each table's
    # "##" one level down (nrtool.reporting.readme)
    out = [f"_Honest protocol._ {HONEST_PROTOCOL}", ""]
    for t in display_tables(report):
        out += [f"## {t.title} (`{t.id}`)", ""]
        if t.status != "ok":
            out += ["_not run_", ""]
            continue
        out += [f"- {line}" for line in provenance_lines(report, t.id)] + [""]
        out.append("| " + " | ".join(_md(h) for h in t.headers) + " |")
        out.append("|" + "|".join("---" for _ in t.headers) + "|")
        out += ["| " + " | ".join(_md(c.text) for c in row) + " |" for row in t.rows]
        out += [""] + [f"_{n}_" for n in t.notes] + [""]
    return "\n".join(out).rstrip("\n") + "\n"


def _md(s: str) -> str:
    return s.replace("|", "\\|").replace("\n", " ")


_LATEX_MAP = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
    "±": r"$\pm$",
    "–": "--",
    "θ": r"$\theta$",
    "φ": r"$\varphi$",
    "°": r"$^\circ$",
    "µ": r"$\mu$",
    "×": r"$\times$",
    "<": r"\textless{}",
    ">": r"\textgreater{}",
}


def latex_escape(s: str) -> str:
    """Escape LaTeX's special characters (one pass: the output is never re-escaped)."""
    return "".join(_LATEX_MAP.get(ch, ch) for ch in s)


def to_latex(report: PaperReport) -> str:
    """``tables.tex``: one booktabs ``tabular`` per table (not-run tables as a comment)."""
    out = ["% nrtool vs the paper: generated by nrtool report paper; needs booktabs", ""]
    for t in display_tables(report):
        if t.status != "ok":
            out += [f"% {t.id}: not run", ""]
            continue
        cols = "ll" + "r" * (len(t.headers) - 2)
        out += [
            r"\begin{table*}[t]",
            r"\centering\scriptsize",
            rf"\caption{{{latex_escape(t.title)}}}",
            rf"\label{{tab:nrtool-{t.id.replace('_', '-')}}}",
            rf"\begin{{tabular}}{{{cols}}}",
            r"\toprule",
            " & ".join(latex_escape(h) for h in t.headers) + r" \\",
            r"\midrule",
        ]
        out += [" & ".join(latex_escape(c.text) for c in row) + r" \\" for row in t.rows]
        out += [r"\bottomrule", r"\end{tabular}"]
        out += [r"\par\smallskip " + latex_escape(n) for n in t.notes]
        out += [r"\end{table*}", ""]
    return "\n".join(out)


# --------------------------------------------------------------------------- write


def _existing_outputs(out_dir: Path) -> list[str]:
    import fnmatch

    if not out_dir.is_dir():
        return []
    return sorted(
        p.name
        for p in out_dir.iterdir()
        if any(fnmatch.fnmatchcase(p.name, pat) for pat in OUTPUT_NAMES)
    )


def _bytes_writer(data: bytes) -> Callable[[IO[bytes]], object]:
    return lambda fh: fh.write(data)


def _png_writer(fig: Figure) -> Callable[[IO[bytes]], object]:
    # dpi 100 and no metadata date: the same figure gives the same bytes
    return lambda fh: fig.savefig(fh, format="png", dpi=100)


def write_paper_report(
    report: PaperReport, out_dir: str | Path, *, force: bool = False
) -> list[Path]:
    """Write the report's files into ``out_dir`` (module docstring); return their paths.

    Every file goes to a temporary name first and is renamed when complete, so an interrupted
    write never leaves a half file nor destroys an existing one. The report's manifest is
    updated in place: each table's ``figures`` lists the figures actually written, and
    warnings raised while drawing join ``warnings``.

    Raises:
        WriterError: ``out_dir`` is a file, holds report files and ``force`` is False, or a
            file cannot be written.
    """
    from nrtool.core.atomic import write_atomic
    from nrtool.reporting.html import render_page

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        msg = f"-o {out}: exists and is not a folder"
        raise WriterError(msg)
    hits = _existing_outputs(out)
    if hits and not force:
        shown = ", ".join(hits[:3]) + (f" and {len(hits) - 3} more" if len(hits) > 3 else "")
        msg = f"-o {out}: {shown} already exist; use --force to replace them"
        raise WriterError(msg)
    written: list[Path] = []
    figure_names: dict[str, list[tuple[str, str]]] = {tid: [] for tid in TABLE_IDS}
    for spec in report.figures:
        dest = out / spec.name
        if spec.copy_from is not None:
            try:
                data = spec.copy_from.read_bytes()
            except OSError as err:
                _warn(
                    f"{spec.copy_from}: cannot read ({err.strerror or err}); figure left out",
                    report.warnings,
                )
                continue
            write_atomic(dest, _bytes_writer(data))
        else:
            fig = spec.make() if spec.make is not None else None
            if fig is None:
                continue
            write_atomic(dest, _png_writer(fig))
        written.append(dest)
        figure_names[spec.table].append((spec.name, spec.caption))
    for tid, figs in figure_names.items():
        report.manifest["tables"][tid]["figures"] = [n for n, _ in figs]
    results = json.dumps(report.results(), indent=2, allow_nan=False, ensure_ascii=False) + "\n"
    page = render_page(report, display_tables(report), figure_names)
    for name, text in (
        ("results.json", results),
        ("tables.md", to_markdown(report)),
        ("tables.tex", to_latex(report)),
        ("index.html", page),
    ):
        write_atomic(out / name, _bytes_writer(text.encode("utf-8")))
        written.append(out / name)
    return written
