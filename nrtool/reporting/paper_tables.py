"""The paper report's rows: per table id, from the tidy run table of its runs.

Trial tables (scenario × variant, with pooled task/``all``/``mean M1-M5``/``seeds mean`` rows),
compute times (per stage and condition, pooled over every call), the rows of the ``compare``
and ``methods`` kinds, and the θ calibration derived from the compare rows (module docstring of
:mod:`nrtool.reporting.paper`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from nrtool.reporting.numeric import as_floats, finite_mean, finite_std, is_missing
from nrtool.reporting.paper_model import table_base
from nrtool.reporting.paper_stats import (
    bootstrap_mean_ci,
    cell_rng,
    pooled_mean_std,
    verdict,
    wilson_pct,
)
from nrtool.reporting.paper_values import PAPER_THETA, paper_compute_time, paper_value

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "COMPARE_METRICS",
    "EXTRA_MEANS",
    "OFFLINE_METRICS",
    "POOLED_TABLES",
    "TRIAL_MEANS",
    "calibration_table",
    "compare_table",
    "compute_table",
    "finite_int",
    "methods_table",
    "natural_key",
    "table_rows",
    "trial_table",
    "variant_labels",
]

#: Trial metrics besides S: (column, decimals shown, unit).
TRIAL_MEANS: tuple[tuple[str, int, str], ...] = (
    ("T", 2, "s"),
    ("l_Y", 3, "m"),
    ("d_G", 3, "m"),
    ("N_collisions", 2, ""),
)

#: Further per-trial means of some tables: (row column, run metric, decimals shown, unit). The
#: closed-loop tables carry the per-axis mean |acceleration| (the paper's safety proxy, shown
#: there only as distributions in a figure).
_ACC_MEANS = tuple((f"acc_{ax}", f"acc_{ax}_abs_mean", 3, "m/s²") for ax in "xyz")
EXTRA_MEANS: dict[str, tuple[tuple[str, str, int, str], ...]] = {
    "real": _ACC_MEANS,
    "testing": _ACC_MEANS,
    "unseen_grid": _ACC_MEANS,
}

#: Tables with task-average rows ``T1`` … and an ``all`` row per variant.
POOLED_TABLES: tuple[str, ...] = ("testing", "unseen_grid", "real")

_VARIANT_ORDER: dict[str, tuple[str, ...]] = {
    "testing": ("baseline", "snn"),
    "methods_s30": ("baseline", "M1", "M2", "M3", "M4", "M5", "dvs", "mean M1-M5"),
    "decoding_s25": ("baseline", "snn", "raw-events", "random-events"),
    "seeds_s31": ("baseline",),
    "unseen_grid": ("baseline", "snn"),
    "real": ("baseline", "snn"),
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

#: Agreement metrics of a ``compare`` run per method (``<method>.<metric>`` columns).
COMPARE_METRICS = (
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

#: Per-method means of a ``methods`` run (``<method>.<metric>`` columns).
OFFLINE_METRICS = (
    "events_mean",
    "input_pixels_mean",
    "output_spikes_mean",
    "obstacle_points_mean",
)


def natural_key(v: object) -> tuple[int, float, str]:
    """Sort key of a scenario: numbers first (numerically), then names, ``T1`` …, ``all``."""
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
        return (len(order) + 1, natural_key(v))

    return key


def finite_int(v: Any) -> int | None:
    """``v`` as an int when it is a finite number, else None."""
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return int(f) if math.isfinite(f) else None


def variant_labels(table: str, df: pd.DataFrame) -> list[str]:
    """``baseline`` for runs without feedback, else the variant (module docstring)."""
    fb = df["feedback"] if "feedback" in df.columns else [None] * len(df)
    var = df["variant"] if "variant" in df.columns else [None] * len(df)
    ws = df["weight_seed"] if "weight_seed" in df.columns else [None] * len(df)
    out: list[str] = []
    for f, v, w in zip(fb, var, ws, strict=True):
        if str(f) == "none":
            out.append("baseline")
        elif table == "seeds_s31" and finite_int(w) is not None:
            out.append(f"seed-{finite_int(w)}")
        elif isinstance(v, str) and v:
            out.append(v)
        else:
            out.append(str(f))
    return out


def _trial_row(
    table: str, scenario: str, task: Any, variant: str, g: pd.DataFrame, n_boot: int
) -> dict[str, Any]:
    s = as_floats(g["S"]) if "S" in g.columns else np.zeros(0)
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
    means = [(m, m) for m, _, _ in TRIAL_MEANS]
    means += [(key, col) for key, col, _, _ in EXTRA_MEANS.get(table, ())]
    for metric, column in means:
        x = as_floats(g[column]) if column in g.columns else np.full(len(g), np.nan)
        rng = cell_rng(table, scenario, variant, metric)
        mci = bootstrap_mean_ci(x, rng, n_boot)
        p = paper_value(table, scenario, variant, metric)
        row[metric] = finite_mean(x)
        row[f"{metric}_std"] = finite_std(x)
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
    t = finite_int(task)
    return f"T{t}" if t is not None else None


def trial_table(table: str, df: pd.DataFrame, n_boot: int) -> list[dict[str, Any]]:
    """Rows of a trial table (module docstring): per scenario × variant plus pooled rows.

    A table of :data:`~nrtool.reporting.paper_model.TABLE_LIKE` gets its base table's rows.
    """
    table = table_base(table)
    df = df.assign(_variant=variant_labels(table, df))
    df = df.assign(_scenario=[str(s) for s in df["scenario"]])
    vkey = _variant_key(table)
    rows: list[dict[str, Any]] = []
    scenarios = sorted(set(df["_scenario"]), key=natural_key)
    tasks: dict[str, Any] = {}
    for sc in scenarios:
        d_sc = df[df["_scenario"] == sc]
        task = d_sc["task"].iloc[0] if "task" in d_sc.columns else None
        tasks[sc] = task
        for v in sorted(set(d_sc["_variant"]), key=vkey):
            g = d_sc[d_sc["_variant"] == v]
            rows.append(_trial_row(table, sc, finite_int(task), v, g, n_boot))
    variants = sorted(set(df["_variant"]), key=vkey)
    if table in POOLED_TABLES:
        labels = {sc: _task_label(t) for sc, t in tasks.items()}
        for label in sorted({lb for lb in labels.values() if lb}, key=natural_key):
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
        rows.append(_trial_row(table, sc, finite_int(tasks.get(sc)), "mean M1-M5", g, n_boot))
    if table == "seeds_s31":
        seeds = [v for v in variants if v.startswith("seed-")]
        if len(seeds) > 1:
            g = df[df["_variant"].isin(seeds)]
            sc = scenarios[0] if len(scenarios) == 1 else "all"
            row = _trial_row(table, sc, finite_int(tasks.get(sc)), "seeds mean", g, n_boot)
            rates = np.array(
                [r["S"] for r in rows if r["variant"] in seeds and r["scenario"] == sc]
            )
            row["S_std"] = finite_std(rates)
            p = paper_value(table, sc, "seeds mean", "S")
            row["paper_S_std"] = p.std if p else None
            row["seeds"] = len(seeds)
            rows.append(row)
    return rows


def compute_table(df: pd.DataFrame, n_boot: int) -> list[dict[str, Any]]:
    """Compute-time rows (module docstring): per condition and stage, pooled over runs."""
    rows: list[dict[str, Any]] = []
    for cond, column in _CONDITIONS:
        for stage, label in _COMPUTE_STAGES:
            base = f"ptime.{cond}.{stage}"
            if f"{base}.calls" not in df.columns or f"{base}.mean_s" not in df.columns:
                continue
            calls = as_floats(df[f"{base}.calls"])
            means = as_floats(df[f"{base}.mean_s"])
            stds = as_floats(df[f"{base}.std_s"]) if f"{base}.std_s" in df.columns else calls * 0
            ok = np.isfinite(calls) & (calls > 0) & np.isfinite(means)
            if not ok.any():
                continue
            total, mean, std = pooled_mean_std(calls[ok], means[ok], stds[ok])
            ci = bootstrap_mean_ci(
                means[ok], cell_rng("compute_times", cond, stage), n_boot, weights=calls[ok]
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
    return finite_mean(as_floats(g[col])) if col in g.columns else math.nan


def _group_by_input(df: pd.DataFrame, extra: str | None) -> list[tuple[str, str | None, Any]]:
    inputs = [str(v) for v in df["input"]] if "input" in df.columns else [""] * len(df)
    if extra is not None and extra in df.columns:
        extras: list[str | None] = [None if is_missing(v) else str(v) for v in df[extra]]
    else:
        extras = [None] * len(df)
    df = df.assign(_input=inputs, _extra=[e if e is not None else "" for e in extras])
    out = []
    for inp in sorted(set(inputs)):
        d_in = df[df["_input"] == inp]
        out += [(inp, ex or None, d_in[d_in["_extra"] == ex]) for ex in sorted(set(d_in["_extra"]))]
    return out


def compare_table(df: pd.DataFrame) -> list[dict[str, Any]]:
    """``real_vs_emulated`` rows: input × method × calibration, means over runs."""
    rows: list[dict[str, Any]] = []
    methods = _methods_in(df, COMPARE_METRICS)
    for inp, calibrate, g in _group_by_input(df, "calibrate"):
        for m in methods:
            if not any(
                f"{m}.{k}" in g.columns and np.isfinite(as_floats(g[f"{m}.{k}"])).any()
                for k in COMPARE_METRICS
            ):
                continue
            row: dict[str, Any] = {"input": inp, "method": m, "calibrate": calibrate, "n": len(g)}
            for k in COMPARE_METRICS:
                row[k] = _col_mean(g, f"{m}.{k}")
            row["real_n_events"] = _col_mean(g, "real.n_events")
            row["n_intervals"] = _col_mean(g, "n_intervals")
            row["paper"] = None
            row["verdict"] = "no paper value"
            rows.append(row)
    return rows


def calibration_table(compare_rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """``real_calibration`` rows from the ``real_vs_emulated`` rows: M1's θ per input.

    Per input: M1's default θ (calibrate ``none``) and the θ that ``--calibrate rate`` found
    (its event count closest to the sensor's), their count ratios to the sensor, and the
    paper's θ of the simulation (28) and of the real camera (45); then one ``all (median)``
    row. The verdict compares the calibrated θ with the paper's real-camera θ as a point (the
    search is a bisection on integer grey levels: no interval).
    """
    by_input: dict[str, dict[str, dict[str, Any]]] = {}
    for r in compare_rows:
        if str(r.get("method", "")).lower() == "m1" and r.get("calibrate") in ("none", "rate"):
            by_input.setdefault(str(r["input"]), {})[str(r["calibrate"])] = r
    sim, real = PAPER_THETA["sim"], PAPER_THETA["real"]

    def row(inp: str, default: float, cal: float, extra: dict[str, Any]) -> dict[str, Any]:
        ok = math.isfinite(cal)
        return {
            "input": inp,
            "method": "m1",
            "theta_default": default,
            "theta_calibrated": cal,
            "theta_ratio": cal / default if ok and default > 0 else math.nan,
            **extra,
            "paper_theta_sim": sim.value,
            "paper_theta_real": real.value,
            "paper_theta_ratio": real.value / sim.value,
            "verdict": verdict((cal, cal) if ok else None, real),
            "paper_source": real.source,
        }

    rows: list[dict[str, Any]] = []
    for inp in sorted(by_input):
        pair = by_input[inp]
        if "rate" not in pair:
            continue
        none, rate = pair.get("none", {}), pair["rate"]
        extra = {
            "count_ratio_default": none.get("count_ratio", math.nan),
            "count_ratio_calibrated": rate.get("count_ratio", math.nan),
            "real_n_events": rate.get("real_n_events", math.nan),
        }
        default = float(none.get("theta", math.nan)) if none else math.nan
        rows.append(row(inp, default, float(rate.get("theta", math.nan)), extra))
    if len(rows) > 1:
        med = {k: float(np.nanmedian([r[k] for r in rows])) for k in ("theta_default",
               "theta_calibrated", "count_ratio_default", "count_ratio_calibrated")}  # fmt: skip
        extra = {k: med[k] for k in ("count_ratio_default", "count_ratio_calibrated")}
        extra["real_n_events"] = math.nan
        rows.append(row("all (median)", med["theta_default"], med["theta_calibrated"], extra))
    return rows


def methods_table(df: pd.DataFrame) -> list[dict[str, Any]]:
    """``methods_offline`` rows: input × method, means over runs."""
    rows: list[dict[str, Any]] = []
    methods = _methods_in(df, OFFLINE_METRICS)
    for inp, _, g in _group_by_input(df, None):
        for m in methods:
            row: dict[str, Any] = {"input": inp, "method": m, "n": len(g)}
            for k in OFFLINE_METRICS:
                row[k] = _col_mean(g, f"{m}.{k}")
            if all(math.isnan(row[k]) for k in OFFLINE_METRICS):
                continue
            row["paper"] = None
            row["verdict"] = "no paper value"
            rows.append(row)
    return rows


def table_rows(tid: str, sub: pd.DataFrame, n_boot: int) -> list[dict[str, Any]]:
    """The rows of table ``tid`` from its runs ``sub`` (empty: no rows)."""
    if tid == "compute_times":
        return compute_table(sub, n_boot)
    if tid == "real_vs_emulated":
        return compare_table(sub)
    if tid == "real_calibration":
        return calibration_table(compare_table(sub))
    if tid == "methods_offline":
        return methods_table(sub)
    if "scenario" not in sub.columns or "S" not in sub.columns:
        return []
    return trial_table(tid, sub, n_boot)
