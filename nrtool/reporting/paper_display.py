"""The paper report's tables in display form, as Markdown and as LaTeX, with provenance.

``tables.md`` and ``tables.tex`` are written from these; :mod:`nrtool.reporting.html` shows
the same display tables on the page.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from nrtool.reporting.paper_model import (
    HONEST_PROTOCOL,
    TABLE_IDS,
    TABLE_TITLES,
    PaperReport,
    table_base,
)
from nrtool.reporting.paper_tables import (
    COMPARE_METRICS,
    EXTRA_MEANS,
    OFFLINE_METRICS,
    POOLED_TABLES,
    TRIAL_MEANS,
)
from nrtool.reporting.paper_values import paper_value

__all__ = [
    "Cell",
    "DisplayTable",
    "display_tables",
    "latex_escape",
    "provenance_lines",
    "to_latex",
    "to_markdown",
]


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


#: The cell of a table the paper has no values for.
_NO_PAPER = Cell("– (no paper value)", "no paper value")


def _display(
    tid: str, rows: Sequence[Any], headers: Sequence[str], body: Sequence[tuple[Cell, ...]],
    notes: Sequence[str],
) -> DisplayTable:  # fmt: skip
    return DisplayTable(
        tid, TABLE_TITLES[tid], "ok" if rows else "not run", tuple(headers), tuple(body),
        tuple(notes),
    )  # fmt: skip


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
    base = table_base(tid)
    means = [*TRIAL_MEANS, *((key, d, u) for key, _, d, u in EXTRA_MEANS.get(base, ()))]
    metrics = [("S", 1, "S [%]")] + [(m, d, f"{m} [{u}]" if u else m) for m, d, u in means]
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
            cells.append(_NO_PAPER)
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
    if base in POOLED_TABLES:
        notes.append("T1-T4: task averages, pooled over the task's trials; all: every scenario.")
    if base == "real":
        notes.append(
            "The paper pools its baseline trials of all scenarios into one batch (row all / "
            "baseline); its 'Task Average' is row all / snn."
        )
    if EXTRA_MEANS.get(base):
        notes.append(
            "acc_x, acc_y, acc_z: mean over trials of each trial's mean |acceleration| per axis "
            "(the paper shows them only as distributions)."
        )
    return _display(tid, rows, headers, body, notes)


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
    return _display("compute_times", rows, headers, body, notes)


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
            *(Cell(_f(r[k], 3)) for k in COMPARE_METRICS[:6]),
            Cell(_f(r["n_events"], 0)),
            Cell(_f(r["theta"], 3)),
            Cell(_f(r["real_n_events"], 0)),
            _NO_PAPER,
        )
        for r in rows
    ]
    notes = ("The paper compares real and emulated events only in a figure: no paper values.",)
    return _display("real_vs_emulated", rows, headers, body, notes)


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
            *(Cell(_f(r[k], 1)) for k in OFFLINE_METRICS),
            _NO_PAPER,
        )
        for r in rows
    ]
    notes = ("Means per event image. The paper shows these only in figures: no paper values.",)
    return _display("methods_offline", rows, headers, body, notes)


def _calibration_display(rows: list[dict[str, Any]]) -> DisplayTable:
    headers = (
        "input",
        "method",
        "θ default",
        "count ratio at default",
        "θ rate-calibrated",
        "count ratio calibrated",
        "θ calibrated / default",
        "real events",
        "paper θ sim → real",
        "paper θ real / sim",
    )
    body = [
        (
            Cell(_short_input(r["input"])),
            Cell(str(r["method"])),
            Cell(_f(r["theta_default"], 0)),
            Cell(_f(r["count_ratio_default"], 3)),
            Cell(_f(r["theta_calibrated"], 0)),
            Cell(_f(r["count_ratio_calibrated"], 3)),
            Cell(_f(r["theta_ratio"], 2)),
            Cell(_f(r["real_n_events"], 0)),
            Cell(
                f"{_f(r['paper_theta_sim'], 0)} → {_f(r['paper_theta_real'], 0)} ({r['verdict']})",
                r["verdict"],
            ),
            Cell(_f(r["paper_theta_ratio"], 2)),
        )
        for r in rows
    ]
    notes = (
        "θ of M1 in grey levels. θ rate-calibrated: compare-methods --calibrate rate, the θ "
        "whose emulated event count on the recording's frames is closest to the sensor's own "
        "events (bisection on integers, a point value); count ratio: emulated / sensor events. "
        "The paper raised θ from 28 (simulation) to 45 for its real camera; the verdict "
        "compares the calibrated θ with 45.",
    )
    return _display("real_calibration", rows, headers, body, notes)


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
        elif tid == "real_calibration":
            out.append(_calibration_display(rows))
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
