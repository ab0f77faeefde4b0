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
``real``                  trials     scenario (``R1`` … ``R4``) × variant (``baseline``,
                                     ``snn``); task rows ``T1``, ``T2`` and ``all`` (the
                                     paper's single baseline batch and its "Task Average")
``real_calibration``      (derived)  input: M1's default and rate-calibrated θ, from the
                                     ``real_vs_emulated`` runs; an ``all (median)`` row
========================  =========  ========================================================

A recipe directory is a folder whose ``manifest.json`` has scope ``recipe``; runs given without
one are grouped by recipe name and hash. When several recipe directories map to one id, the one
with the most finished runs is used (ties: a full recipe before a ``_quick`` one, then the path)
and a :class:`PaperReportWarning` names the others. A derived table (``real_calibration``) has
no recipe of its own: it is made from the runs chosen for its source table. A table without
runs is "not run": an empty row list, never an error and never invented numbers. Runs of other
recipes are ignored (one warning).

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
The ``real`` rows also carry ``acc_x``, ``acc_y``, ``acc_z`` (mean over trials of each trial's
mean |ÿ| per axis [m/s²], the paper's safety proxy, with ``_std``, ``_ci``; no paper values).
Compare rows: ``input``, ``method``, ``calibrate``, ``n`` and the agreement metrics; methods
rows: ``input``, ``method``, ``n`` and the means; both with ``paper`` None and verdict
``no paper value``. Calibration rows: ``input``, ``method``, ``theta_default``,
``theta_calibrated``, ``theta_ratio``, ``count_ratio_default``, ``count_ratio_calibrated``,
``real_n_events``, ``paper_theta_sim`` (28), ``paper_theta_real`` (45), ``paper_theta_ratio``,
``verdict`` (calibrated θ vs 45), ``paper_source``. Floats that are not finite are written as
null.

Modules: :mod:`~nrtool.reporting.paper_model` (ids, titles, the report object),
:mod:`~nrtool.reporting.paper_sources` (which runs make which table),
:mod:`~nrtool.reporting.paper_stats` (intervals, verdicts), :mod:`~nrtool.reporting.paper_tables`
(rows), :mod:`~nrtool.reporting.paper_figures` and :mod:`~nrtool.reporting.paper_plots`
(figures), :mod:`~nrtool.reporting.paper_display` (Markdown, LaTeX) and
:mod:`~nrtool.reporting.html` (the page); this one builds and writes the report.

The closed-loop figures need the trajectory files; the reporting layer may not import
:mod:`nrtool.experiments`, so the caller passes its readers (``read_trajectory``,
``read_perception``: :func:`nrtool.io.trajectory_h5.read_trajectory_h5` and
:func:`~nrtool.io.trajectory_h5.read_perception_h5`); without them those figures are left out.
"""

from __future__ import annotations

import fnmatch
import json
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from nrtool.core.atomic import write_atomic
from nrtool.errors import ConfigError, WriterError
from nrtool.reporting.collect import collect_runs
from nrtool.reporting.html import render_page
from nrtool.reporting.paper_display import display_tables, to_latex, to_markdown
from nrtool.reporting.paper_figures import figure_specs
from nrtool.reporting.paper_model import (
    DERIVED_TABLES,
    HONEST_PROTOCOL,
    N_BOOT,
    REPORT_FORMAT,
    TABLE_IDS,
    TABLE_KINDS,
    TABLE_TITLES,
    FigureSpec,
    PaperReport,
    report_warning,
)
from nrtool.reporting.paper_sources import assign_sources, choose_sources
from nrtool.reporting.paper_tables import table_rows
from nrtool.reporting.paper_tune import find_tune_studies, tune_links

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from nrtool.core.trajectory import Trajectory

__all__ = ["OUTPUT_NAMES", "build_paper_report", "write_paper_report"]

#: What :func:`write_paper_report` writes into OUT_DIR (``--force`` replaces them).
OUTPUT_NAMES: tuple[str, ...] = (
    "index.html",
    "tables.md",
    "tables.tex",
    "results.json",
    "*.png",
    "tune",
)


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
    paths = [Path(p) for p in paths]
    notes: list[str] = []
    df = collect_runs(paths)
    src_keys, sources = assign_sources(df)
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
        report_warning(f"ignored {len(other)} runs of non-paper recipes: {', '.join(names)}", notes)
    chosen, ignored, dup_notes = choose_sources(sources)
    for note in dup_notes:
        report_warning(note, notes)
    tables: dict[str, list[dict[str, Any]]] = {}
    figures: list[FigureSpec] = []
    table_meta: dict[str, dict[str, Any]] = {}
    for tid in TABLE_IDS:
        derived = tid in DERIVED_TABLES
        key = chosen[DERIVED_TABLES.get(tid, tid)]
        kind = TABLE_KINDS[tid]
        meta: dict[str, Any] = {"title": TABLE_TITLES[tid], "kind": kind}
        sub = df[df["_source"] == key] if key is not None else df.iloc[0:0]
        wrong = sub[sub["kind"].astype(str) != kind]
        if len(wrong):
            kinds = ", ".join(sorted({str(k) for k in wrong["kind"]}))
            report_warning(
                f"table {tid}: {len(wrong)} runs of kind {kinds} ignored (expected {kind})", notes
            )
            sub = sub[sub["kind"].astype(str) == kind]
        rows = table_rows(tid, sub, n_boot) if len(sub) else []
        meta["status"] = "ok" if rows else "not run"
        meta["runs"] = len(sub)
        meta["recipe_dirs"] = [sources[key].to_json()] if key is not None and rows else []
        meta["ignored"] = [] if derived else [sources[k].to_json() for k in ignored[tid]]
        if key is not None and not rows and len(sub):
            report_warning(f"table {tid}: {len(sub)} runs but no rows (metrics missing)", notes)
        tables[tid] = rows
        specs = (
            figure_specs(tid, rows, sub, read_trajectory, read_perception, notes) if rows else []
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
        "tune_studies": find_tune_studies(paths),
        "warnings": notes,
        "honest_protocol": HONEST_PROTOCOL,
    }
    return PaperReport(tables, manifest, figures, notes)


def _existing_outputs(out_dir: Path) -> list[str]:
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
                report_warning(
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
    links = tune_links(report.manifest.get("tune_studies", []), out)
    page = render_page(report, display_tables(report), figure_names, tune=links)
    for name, text in (
        ("results.json", results),
        ("tables.md", to_markdown(report)),
        ("tables.tex", to_latex(report)),
        ("index.html", page),
    ):
        write_atomic(out / name, _bytes_writer(text.encode("utf-8")))
        written.append(out / name)
    return written
