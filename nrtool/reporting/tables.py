"""Paper-style tables from collected runs: Markdown, CSV and LaTeX (booktabs).

Every table is a :class:`TableDoc`: a numeric frame (what CSV writes: one value per cell, units
in the column names) and a display frame (what Markdown and LaTeX show: rounded, merged
mean ± std and interval cells, units in the headers). Column orders are fixed.

* :func:`trial_table` — per scenario and feedback mode (and any further swept parameter): trials
  n, successes k, success rate with its Wilson 95 % interval (:func:`nrtool.metrics.stats
  .wilson_interval`), means (± std) of T, l_Y, N_collisions, d_G and the mean speed, the share of
  ζ̇ samples inside ±2 deg/s, bootstrap 95 % intervals of the mean T and l_Y (CSV), and the
  ratios T/T_base and l_Y/l_base against the baseline (feedback ``none``) of the same scenario
  (ratios of the means, as the paper reports them). A row ``all``
  per feedback pools every scenario.
* :func:`compute_table` — per stage and feedback mode: the mean wall time per call (mean and std
  over runs) and the stage's share of the run's compute, like the paper's table of mean
  computation times; ``perception`` is emulate + SNN + decode per perception iteration.
* :func:`summary_table` — kinds ``snn`` and ``emulate``: per combination of the swept
  parameters, mean ± std over seeds of the kind's metrics.

The bootstrap draws from ``stage_rng(0, "report", "bootstrap")``, so a table is reproducible.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from nrtool.core.seeding import stage_rng
from nrtool.errors import ConfigError
from nrtool.metrics.stats import bootstrap_ci, wilson_interval
from nrtool.reporting.collect import swept_keys
from nrtool.reporting.numeric import as_floats, finite_mean, finite_std, is_missing

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "FORMATS",
    "STAGES",
    "TableDoc",
    "compute_table",
    "default_tables",
    "render",
    "summary_table",
    "to_latex",
    "to_markdown",
    "trial_table",
]

Format = Literal["md", "csv", "latex"]
FORMATS: tuple[str, ...] = ("md", "csv", "latex")
#: Stage order of the compute-time table.
STAGES: tuple[str, ...] = (
    "read", "render", "emulate", "snn", "decode", "perception", "control", "physics", "collision",
)  # fmt: skip
FEEDBACK_ORDER: tuple[str, ...] = ("snn", "raw-events", "random-events", "none")
#: Metric columns of :func:`summary_table` per kind.
SUMMARY_METRICS: dict[str, tuple[tuple[str, str], ...]] = {
    "snn": (
        ("presentations", "presentations"),
        ("obstacle_points_mean", "obstacle points"),
        ("obstacle_frac", "with obstacle [%]"),
        ("output_spikes_mean", "output spikes"),
        ("synops_mean", "synops"),
        ("phi_ee_norm_mean", "|φ| mean"),
        ("snn_ms_median", "SNN [ms]"),
    ),
    "trials": (
        ("input_pixels_mean", "SNN input px"),
        ("obstacle_points_mean", "obstacle points"),
        ("S", "S"),
        ("N_collisions", "N_coll"),
        ("T", "T [s]"),
    ),
    "emulate": (
        ("n_events", "events"),
        ("events_per_s", "events/s"),
        ("on_fraction", "ON [%]"),
        ("events_per_image", "events/image"),
        ("active_fraction_mean", "active px [%]"),
    ),
}
_PERCENT = {"obstacle_frac", "on_fraction", "active_fraction_mean"}


@dataclass(frozen=True, slots=True)
class TableDoc:
    """A table in two forms.

    Attributes:
        name: short name (``trials``, ``compute``, ``summary``).
        title: caption.
        numeric: one value per cell; units in the column names (CSV).
        display: formatted strings; units in the headers (Markdown, LaTeX).
    """

    name: str
    title: str
    numeric: pd.DataFrame
    display: pd.DataFrame


def _natural(v: Any) -> tuple[int, float, str]:
    s = str(v)
    try:
        return (0, float(s), s)
    except ValueError:
        return (1, 0.0, s)


def _fb_key(v: Any) -> tuple[int, str]:
    s = str(v)
    return (FEEDBACK_ORDER.index(s) if s in FEEDBACK_ORDER else len(FEEDBACK_ORDER), s)


def _fmt(v: float | None, digits: int) -> str:
    return "–" if v is None or not math.isfinite(v) else f"{v:.{digits}f}"


def _pm(m: float, s: float, digits: int) -> str:
    if not math.isfinite(m):
        return "–"
    return f"{m:.{digits}f}" if not math.isfinite(s) else f"{m:.{digits}f} ± {s:.{digits}f}"


def _require(df: pd.DataFrame, cols: Sequence[str], what: str) -> None:
    missing = [c for c in cols if c not in df.columns]
    if missing:
        msg = f"{what} table: the runs have no {', '.join(missing)} column (kind trials expected)"
        raise ConfigError(msg)


def _extra_keys(df: pd.DataFrame, by: Sequence[str] | None, fixed: Sequence[str]) -> list[str]:
    keys = list(by) if by is not None else [k for k in swept_keys(df) if k not in fixed]
    bad = [k for k in keys if k not in df.columns]
    if bad:
        msg = f"--by {', '.join(bad)}: not a column of the runs"
        raise ConfigError(msg)
    return [k for k in keys if k not in fixed]


def _groups(df: pd.DataFrame, keys: Sequence[str]) -> list[tuple[tuple[Any, ...], pd.DataFrame]]:
    if not keys:
        return [((), df)]
    out = []
    for key, g in df.groupby(list(keys), dropna=False, sort=False):
        out.append(((key if isinstance(key, tuple) else (key,)), g))
    return out


def trial_table(
    df: pd.DataFrame,
    by: Sequence[str] | None = None,
    *,
    n_boot: int = 2000,
    pooled: bool = True,
) -> TableDoc:
    """Success, T, l_Y, collisions, d_G, speed and ζ̇ per scenario and feedback (module doc).

    Args:
        df: runs of kind ``trials`` (:func:`nrtool.reporting.collect.collect_runs`).
        by: further grouping columns (default: every other swept parameter).
        n_boot: bootstrap resamples of the mean T and l_Y.
        pooled: add an ``all`` row per feedback pooling the scenarios.

    Raises:
        ConfigError: the runs lack the trial metrics, or an unknown ``by`` column.
    """
    import pandas as pd

    _require(df, ("scenario", "feedback", "S", "T", "l_Y"), "trial")
    df = df[df["kind"] == "trials"] if "kind" in df.columns else df
    extra = _extra_keys(df, by, ("scenario", "feedback", "task"))
    # the baseline ignores feedback parameters, so it has none of their values: compare with it
    # per scenario only
    base = df[df["feedback"] == "none"]
    base_means = {
        str(s): (finite_mean(as_floats(g["T"])), finite_mean(as_floats(g["l_Y"])))
        for s, g in base.groupby("scenario")
    }
    rng = stage_rng(0, "report", "bootstrap")
    rows: list[dict[str, Any]] = []

    def summarise(scenario: str, task: Any, fb: str, keyvals: Sequence[Any], g: Any) -> None:
        s = as_floats(g["S"])
        s = s[np.isfinite(s)]
        n, k = int(s.size), int(s.sum())
        lo, hi = wilson_interval(k, n)
        t, ly = as_floats(g["T"]), as_floats(g["l_Y"])
        t_ci = (
            bootstrap_ci(t[np.isfinite(t)], rng, n_boot=n_boot)
            if np.isfinite(t).any()
            else (math.nan,) * 3
        )
        l_ci = (
            bootstrap_ci(ly[np.isfinite(ly)], rng, n_boot=n_boot)
            if np.isfinite(ly).any()
            else (math.nan,) * 3
        )
        row: dict[str, Any] = {"scenario": scenario, "task": task, "feedback": fb}
        row.update(dict(zip(extra, keyvals, strict=True)))
        bm = base_means.get(scenario)
        if scenario == "all" and fb != "none":
            bm = None
        row.update(
            {
                "n": n,
                "k": k,
                "S_pct": 100.0 * k / n if n else math.nan,
                "S_ci95_lo_pct": 100.0 * lo,
                "S_ci95_hi_pct": 100.0 * hi,
                "T_s_mean": finite_mean(t),
                "T_s_std": finite_std(t),
                "T_s_ci95_lo": t_ci[1],
                "T_s_ci95_hi": t_ci[2],
                "l_Y_m_mean": finite_mean(ly),
                "l_Y_m_std": finite_std(ly),
                "l_Y_m_ci95_lo": l_ci[1],
                "l_Y_m_ci95_hi": l_ci[2],
                "N_collisions_mean": finite_mean(as_floats(g["N_collisions"]))
                if "N_collisions" in g
                else math.nan,
                "d_G_m_mean": finite_mean(as_floats(g["d_G"])) if "d_G" in g else math.nan,
                "speed_mps_mean": finite_mean(as_floats(g["speed_mean"]))
                if "speed_mean" in g
                else math.nan,
                "zeta_dot_in_band_pct": 100.0 * finite_mean(as_floats(g["zeta_dot_frac_in_band"]))
                if "zeta_dot_frac_in_band" in g
                else math.nan,
                "T_ratio": finite_mean(t) / bm[0] if bm and bm[0] > 0 else math.nan,
                "l_Y_ratio": finite_mean(ly) / bm[1] if bm and bm[1] > 0 else math.nan,
            }
        )
        rows.append(row)

    scenarios = sorted({str(s) for s in df["scenario"]}, key=_natural)
    feedbacks = sorted({str(f) for f in df["feedback"]}, key=_fb_key)
    for sc in scenarios:
        d_sc = df[df["scenario"].astype(str) == sc]
        task = d_sc["task"].iloc[0] if "task" in d_sc.columns else None
        for fb in feedbacks:
            d_fb = d_sc[d_sc["feedback"] == fb]
            if d_fb.empty:
                continue
            keys = extra if fb != "none" else []
            for keyvals, g in _groups(d_fb, keys):
                summarise(sc, task, fb, keyvals if keys else [math.nan] * len(extra), g)
    if pooled and len(scenarios) > 1:
        for fb in feedbacks:
            d_fb = df[df["feedback"] == fb]
            keys = extra if fb != "none" else []
            for keyvals, g in _groups(d_fb, keys):
                summarise("all", None, fb, keyvals if keys else [math.nan] * len(extra), g)
    numeric = pd.DataFrame(rows)
    disp = pd.DataFrame(
        {
            "scenario": numeric["scenario"],
            "feedback": numeric["feedback"],
            **{k: numeric[k].map(lambda v: "–" if is_missing(v) else str(v)) for k in extra},
            "n": numeric["n"].astype(str),
            "S [%]": [f"{r.S_pct:.0f} ({r.k}/{r.n})" for r in numeric.itertuples()],
            "95 % CI [%]": [
                f"{r.S_ci95_lo_pct:.0f}–{r.S_ci95_hi_pct:.0f}" for r in numeric.itertuples()
            ],
            "T [s]": [_pm(r.T_s_mean, r.T_s_std, 2) for r in numeric.itertuples()],
            "l_Y [m]": [_pm(r.l_Y_m_mean, r.l_Y_m_std, 3) for r in numeric.itertuples()],
            "N_coll": numeric["N_collisions_mean"].map(lambda v: _fmt(v, 2)),
            "d_G [m]": numeric["d_G_m_mean"].map(lambda v: _fmt(v, 3)),
            "speed [m/s]": numeric["speed_mps_mean"].map(lambda v: _fmt(v, 3)),
            "ζ̇ in ±2 °/s [%]": numeric["zeta_dot_in_band_pct"].map(lambda v: _fmt(v, 1)),
            "T/T_base": numeric["T_ratio"].map(lambda v: _fmt(v, 2)),
            "l_Y/l_base": numeric["l_Y_ratio"].map(lambda v: _fmt(v, 2)),
        }
    )
    return TableDoc("trials", "Closed-loop trials per scenario and feedback", numeric, disp)


def compute_table(df: pd.DataFrame, by: Sequence[str] | None = None) -> TableDoc:
    """Mean wall time per call of every stage, per feedback mode (or kind).

    Args:
        df: collected runs with ``time.<stage>.mean_s`` columns.
        by: grouping columns (default ``feedback`` for trials, else ``kind``).

    Raises:
        ConfigError: no compute times in the runs.
    """
    import pandas as pd

    stages = [s for s in STAGES if f"time.{s}.mean_s" in df.columns]
    stages += sorted(
        {c.split(".")[1] for c in df.columns if c.startswith("time.") and c.endswith(".mean_s")}
        - set(stages)
    )
    if not stages:
        msg = "compute table: the runs record no compute times"
        raise ConfigError(msg)
    keys = list(by) if by is not None else (["feedback"] if "feedback" in df.columns else ["kind"])
    rows: list[dict[str, Any]] = []
    groups = sorted(_groups(df, keys), key=lambda kv: tuple(_fb_key(v) for v in kv[0]))
    for keyvals, g in groups:
        for st in stages:
            mean_s = as_floats(g[f"time.{st}.mean_s"])
            calls = (
                as_floats(g[f"time.{st}.calls"])
                if f"time.{st}.calls" in g
                else np.full(len(g), np.nan)
            )
            share = (
                as_floats(g[f"time.{st}.share"])
                if f"time.{st}.share" in g
                else np.full(len(g), np.nan)
            )
            if not np.isfinite(calls).any() or np.nansum(calls) == 0:
                continue
            ok = calls > 0
            row = dict(zip(keys, keyvals, strict=True))
            row.update(
                {
                    "stage": st,
                    "runs": int(ok.sum()),
                    "calls_per_run": finite_mean(calls[ok]),
                    "mean_ms": 1e3 * finite_mean(mean_s[ok]),
                    "std_ms": 1e3 * finite_std(mean_s[ok]),
                    "share_pct": 100.0 * finite_mean(share[ok]),
                }
            )
            rows.append(row)
    numeric = pd.DataFrame(rows)
    if numeric.empty:
        msg = "compute table: no stage was called in these runs"
        raise ConfigError(msg)
    disp = pd.DataFrame(
        {
            **{k: numeric[k].astype(str) for k in keys},
            "stage": numeric["stage"],
            "runs": numeric["runs"].astype(str),
            "calls/run": numeric["calls_per_run"].map(lambda v: _fmt(v, 0)),
            "mean [ms]": [_pm(r.mean_ms, r.std_ms, 2) for r in numeric.itertuples()],
            "share [%]": numeric["share_pct"].map(lambda v: _fmt(v, 1)),
        }
    )
    return TableDoc("compute", "Mean computation time per call of each stage", numeric, disp)


def summary_table(df: pd.DataFrame, by: Sequence[str] | None = None) -> TableDoc:
    """Mean ± std over runs of the ``snn`` / ``emulate`` metrics per swept combination.

    Raises:
        ConfigError: runs of several kinds, or of kind ``trials`` (use :func:`trial_table`).
    """
    import pandas as pd

    kinds = sorted({str(k) for k in df["kind"]})
    if len(kinds) != 1 or kinds[0] not in SUMMARY_METRICS:
        msg = (
            f"summary table: needs runs of one kind, trials, snn or emulate; got {', '.join(kinds)}"
        )
        raise ConfigError(msg)
    kind = kinds[0]
    keys = _extra_keys(df, by, ())
    metrics = [(c, h) for c, h in SUMMARY_METRICS[kind] if c in df.columns]
    rows: list[dict[str, Any]] = []
    groups = sorted(_groups(df, keys), key=lambda kv: tuple(_natural(v) for v in kv[0]))
    for keyvals, g in groups:
        row: dict[str, Any] = dict(zip(keys, keyvals, strict=True))
        row["n"] = len(g)
        for c, _ in metrics:
            x = as_floats(g[c])
            scale = 100.0 if c in _PERCENT else 1.0
            row[f"{c}_mean"] = scale * finite_mean(x)
            row[f"{c}_std"] = scale * finite_std(x)
        rows.append(row)
    numeric = pd.DataFrame(rows)
    disp_cols: dict[str, Any] = {k: numeric[k].astype(str) for k in keys}
    disp_cols["n"] = numeric["n"].astype(str)
    for c, h in metrics:
        digits = 0 if c in ("presentations", "n_events", "events_per_s", "synops_mean") else 3
        if c in _PERCENT:
            digits = 1
        disp_cols[h] = [
            _pm(m, s, digits)
            for m, s in zip(numeric[f"{c}_mean"], numeric[f"{c}_std"], strict=True)
        ]
    title = {
        "snn": "Offline SNN runs",
        "emulate": "Emulation runs",
        "trials": "Closed-loop trials",
    }[kind]
    return TableDoc("summary", title, numeric, pd.DataFrame(disp_cols))


def default_tables(df: pd.DataFrame) -> list[TableDoc]:
    """The tables that fit the runs: trials + compute, or summary + compute."""
    kinds = {str(k) for k in df["kind"]}
    out: list[TableDoc] = []
    if kinds == {"trials"}:
        out.append(trial_table(df))
    elif len(kinds) == 1 and kinds <= set(SUMMARY_METRICS):
        out.append(summary_table(df))
    else:
        msg = f"the runs mix kinds ({', '.join(sorted(kinds))}); report one kind at a time"
        raise ConfigError(msg)
    with contextlib.suppress(ConfigError):  # runs without compute times: no compute table
        out.append(compute_table(df))
    return out


def _md_escape(s: str) -> str:
    return s.replace("|", "\\|")


def to_markdown(table: TableDoc) -> str:
    """GitHub Markdown of the display form, with the title as a bold line above."""
    d = table.display
    head = "| " + " | ".join(_md_escape(str(c)) for c in d.columns) + " |"
    sep = "|" + "|".join("---" for _ in d.columns) + "|"
    body = ["| " + " | ".join(_md_escape(str(v)) for v in row) + " |" for row in d.to_numpy()]
    return "\n".join([f"**{table.title}**", "", head, sep, *body]) + "\n"


_LATEX_SPECIAL = {
    "\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
    "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}",
    "±": r"$\pm$", "–": "--", "ζ̇": r"$\dot\zeta$", "φ": r"$\varphi$", "°": r"$^\circ$",
}  # fmt: skip


def _latex_escape(s: str) -> str:
    out = s
    # multi-character symbols first, then single characters (never re-escaping our own output)
    out = out.replace("ζ̇", "\x00zeta\x00")
    return "".join(_LATEX_SPECIAL.get(ch, ch) for ch in out).replace("\x00zeta\x00", r"$\dot\zeta$")


def to_latex(table: TableDoc) -> str:
    """A booktabs ``table`` environment of the display form."""
    d = table.display
    cols = "l" * min(2, len(d.columns)) + "r" * max(0, len(d.columns) - 2)
    lines = [
        r"\begin{table}[t]",
        r"\centering",
        rf"\caption{{{_latex_escape(table.title)}}}",
        rf"\begin{{tabular}}{{{cols}}}",
        r"\toprule",
        " & ".join(_latex_escape(str(c)) for c in d.columns) + r" \\",
        r"\midrule",
    ]
    lines += [" & ".join(_latex_escape(str(v)) for v in row) + r" \\" for row in d.to_numpy()]
    lines += [r"\bottomrule", r"\end{tabular}", r"\end{table}"]
    return "\n".join(lines) + "\n"


def to_csv(table: TableDoc) -> str:
    """CSV of the numeric form (``%.6g`` floats, empty cells for missing values)."""
    text: str = table.numeric.to_csv(index=False, float_format="%.6g", lineterminator="\n")
    return text


_RENDERERS: dict[str, Callable[[TableDoc], str]] = {
    "md": to_markdown,
    "csv": to_csv,
    "latex": to_latex,
}


def render(tables: Sequence[TableDoc], fmt: str) -> str:
    """Render all tables in one format.

    Markdown and LaTeX tables are separated by a blank line; several CSV tables each start
    with a ``# <name>`` comment line.

    Raises:
        ConfigError: unknown format.
    """
    if fmt not in _RENDERERS:
        msg = f"--format {fmt!r}: expected one of {', '.join(FORMATS)}"
        raise ConfigError(msg)
    fn = _RENDERERS[fmt]
    if fmt == "csv" and len(tables) > 1:
        return "\n".join(f"# {t.name}\n{fn(t)}" for t in tables)
    return "\n".join(fn(t) for t in tables)
