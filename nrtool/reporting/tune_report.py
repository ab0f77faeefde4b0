"""The report page of an ``nrtool tune`` study: ``tune.html`` and its PNG figures.

One self-contained static page next to ``study.db`` (figures referenced by relative name, CSS
inline, no network):

* ``tune_history.png`` — the optimisation history: each finished candidate's tuning objective
  by candidate number (pruned ones at their last intermediate value are not plotted; they are
  counted in the caption) and the best so far;
* ``tune_importances.png`` — the parameter importances (``optuna.importance``, computed by the
  caller); with too few completed candidates the figure says so instead of bars;
* ``tune_validation.png`` — the validation objective and success rate of each re-run
  candidate, the selected one marked;
* the validation table (objective, S, T, l_Y, mean |acceleration| per candidate, the base set
  on the same trials first).

Every file is written through :mod:`nrtool.core.atomic` (figures with
:func:`nrtool.reporting.plots.save_figure`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from html import escape
from pathlib import Path
from typing import Any

from nrtool.core.atomic import write_atomic
from nrtool.reporting.plots import new_figure, save_figure

__all__ = ["SCORE_COLUMNS", "TUNE_FIGURES", "TuneReport", "write_tune_report"]

#: The figures of the page, in page order.
TUNE_FIGURES = ("tune_history.png", "tune_importances.png", "tune_validation.png")

_CSS = """
body { font: 14px/1.45 system-ui, sans-serif; margin: 0 auto; max-width: 1200px;
       padding: 0 1.5em 3em; color: #1d1d1d; }
table { border-collapse: collapse; font-size: 12px; margin: 0.8em 0; }
th, td { border: 1px solid #d0d0d0; padding: 3px 6px; text-align: right; }
th { background: #eee; } td:first-child, th:first-child { text-align: left; }
tr.selected { background: #d9f2d9; font-weight: 600; }
figure { display: inline-block; margin: 0.6em 1em 0.6em 0; vertical-align: top; }
figure img { max-width: 100%; border: 1px solid #ddd; }
.meta { color: #555; font-size: 12px; }
"""


@dataclass(frozen=True, slots=True)
class TuneReport:
    """What the page shows.

    Attributes:
        title: the recipe's name.
        study: the Optuna study name.
        history: ``(candidate number, state, tuning objective or None)`` per finished candidate.
        importances: parameter → importance (sums to 1), or None.
        importances_note: why there are no importances (shown instead).
        validation: per re-run candidate: ``number``, ``params``, ``tuning``, ``objective``,
            ``S``, ``T``, ``l_Y``, ``acc`` (or ``error``).
        base: the base set's ``S``, ``T``, ``l_Y``, ``acc`` on the validation trials.
        selected: the winner's candidate number.
        selected_on: e.g. ``"validation 4-11"``.
        registered: the registered set's file, or None.
    """

    title: str
    study: str
    history: Sequence[tuple[int, str, float | None]]
    importances: Mapping[str, float] | None
    importances_note: str
    validation: Sequence[Mapping[str, Any]]
    base: Mapping[str, Any]
    selected: int
    selected_on: str
    registered: Path | None


def _history(rep: TuneReport, path: Path) -> None:
    pts = [(n, v) for n, s, v in rep.history if s == "complete" and v is not None]
    fig = new_figure((6.0, 3.4))
    ax = fig.subplots()
    if pts:
        xs, ys = zip(*pts, strict=True)
        ax.plot(xs, ys, "o", ms=4, color="C0", label="candidate")
        best, run = [], -math.inf
        for y in ys:
            run = max(run, y)
            best.append(run)
        ax.step(xs, best, where="post", color="C3", label="best so far")
        ax.legend(fontsize=8)
    pruned = sum(1 for _, s, _ in rep.history if s == "pruned")
    ax.set_xlabel("candidate (Optuna trial number)")
    ax.set_ylabel("tuning objective J")
    ax.set_title(f"optimisation history ({len(pts)} complete, {pruned} pruned)", fontsize=10)
    save_figure(fig, path)


def _importances(rep: TuneReport, path: Path) -> None:
    fig = new_figure((6.0, 3.0))
    ax = fig.subplots()
    if rep.importances:
        names = list(rep.importances)[::-1]
        ax.barh(names, [rep.importances[n] for n in names], color="C2")
        ax.set_xlabel("importance (fANOVA, sums to 1)")
    else:
        ax.text(0.5, 0.5, rep.importances_note or "no importances", ha="center", va="center",
                wrap=True, transform=ax.transAxes)  # fmt: skip
        ax.set_axis_off()
    ax.set_title("parameter importances", fontsize=10)
    save_figure(fig, path)


def _validation(rep: TuneReport, path: Path) -> None:
    rows = [r for r in rep.validation if r.get("objective") is not None]
    fig = new_figure((6.0, 3.2))
    ax = fig.subplots()
    labels = [f"#{r['number']}" for r in rows]
    x = range(len(rows))
    ax.bar([i - 0.2 for i in x], [r["objective"] for r in rows], 0.4, label="objective J")
    ax.bar([i + 0.2 for i in x], [r["S"] for r in rows], 0.4, label="S")
    if "S" in rep.base:
        ax.axhline(float(rep.base["S"]), color="k", ls="--", lw=1, label="base set S")
    for i, r in enumerate(rows):
        if r["number"] == rep.selected:
            ax.annotate("selected", (i, r["objective"]), ha="center", va="bottom", fontsize=8)
    ax.set_xticks(list(x), labels)
    ax.set_ylim(min(0.0, *(r["objective"] for r in rows)) if rows else 0.0, 1.1)
    ax.set_title(f"top candidates on {rep.selected_on}", fontsize=10)
    ax.legend(fontsize=8)
    save_figure(fig, path)


def _f(v: Any, digits: int = 3) -> str:
    return f"{v:.{digits}g}" if isinstance(v, float) else escape(str(v if v is not None else "–"))


#: the validation table's score columns (d_obs: mean closest approach to the obstacle); the
#: registered set's ``[provenance]`` validation table keeps the same ones
SCORE_COLUMNS = ("objective", "S", "T", "l_Y", "acc", "d_obs")


def _table(rep: TuneReport) -> list[str]:
    out = [
        "<table><tr><th>candidate</th><th>parameters</th><th>tuning J</th><th>validation J</th>"
        "<th>S</th><th>T [s]</th><th>l_Y [m]</th><th>acc [m/s²]</th><th>d_obs [m]</th></tr>",
        "<tr><td>base set</td><td>–</td><td>–</td>"
        + "".join(f"<td>{_f(rep.base.get(k))}</td>" for k in SCORE_COLUMNS)
        + "</tr>",
    ]
    for r in rep.validation:
        cls = ' class="selected"' if r["number"] == rep.selected else ""
        params = ", ".join(f"{k}={_f(v, 4)}" for k, v in r["params"].items())
        cells = (
            [_f(r.get(k)) for k in SCORE_COLUMNS]
            if r.get("objective") is not None
            else [f"error: {escape(str(r.get('error')))}", *[""] * (len(SCORE_COLUMNS) - 1)]
        )
        out.append(
            f"<tr{cls}><td>#{r['number']}</td><td>{escape(params)}</td><td>{_f(r['tuning'])}</td>"
            + "".join(f"<td>{c}</td>" for c in cells)
            + "</tr>"
        )
    out.append("</table>")
    return out


def write_tune_report(out_dir: Path, rep: TuneReport) -> Path:
    """Write ``tune.html`` and :data:`TUNE_FIGURES` into ``out_dir``; return the page's path.

    Raises:
        WriterError: a file cannot be written.
    """
    _history(rep, out_dir / TUNE_FIGURES[0])
    _importances(rep, out_dir / TUNE_FIGURES[1])
    _validation(rep, out_dir / TUNE_FIGURES[2])
    if rep.registered is not None:
        reg = f"registered as <code>{escape(str(rep.registered))}</code>"
    else:
        sel = next((r for r in rep.validation if r["number"] == rep.selected), {})
        bj, cj = rep.base.get("objective"), sel.get("objective")
        stays = isinstance(bj, float) and isinstance(cj, float) and cj <= bj
        reg = (
            f"not registered: the base set stays best on validation (J {bj:.3f} vs {cj:.3f})"
            if stays
            else "not registered"
        )
    caps = (
        "Optimisation history: tuning objective J per complete candidate, best so far.",
        "Parameter importances of the completed candidates (optuna.importance).",
        f"The top candidates re-run on {escape(rep.selected_on)}.",
    )
    html = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>nrtool tune: {escape(rep.title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>nrtool tune: {escape(rep.title)}</h1>",
        f'<p class="meta">Study {escape(rep.study)}: {len(rep.history)} finished candidates. '
        f"Selected candidate #{rep.selected} on {escape(rep.selected_on)}, {reg}.</p>",
        "<h2>Figures</h2>",
        *(
            f'<figure><img src="{name}" alt="{name}"><figcaption>{cap}</figcaption></figure>'
            for name, cap in zip(TUNE_FIGURES, caps, strict=True)
        ),
        "<h2>Validation</h2>",
        *_table(rep),
        "</body></html>",
    ]
    data = "\n".join(html).encode()
    return write_atomic(out_dir / "tune.html", lambda fh: fh.write(data))
