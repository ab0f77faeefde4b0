"""The paper report's figures: which are drawn from which rows and runs, which are copied.

Each figure is a :class:`~nrtool.reporting.paper_model.FigureSpec` whose ``make`` draws it
(:mod:`nrtool.reporting.paper_plots`) when the report is written, or whose ``copy_from`` names a
PNG of a run directory (``compare`` and ``methods`` runs).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from nrtool.core.documents.runs import MethodsRunDocument, read_document
from nrtool.errors import ReaderError
from nrtool.reporting.numeric import as_floats
from nrtool.reporting.paper_model import FigureSpec, report_warning, table_base
from nrtool.reporting.paper_plots import (
    paper_metric_panels,
    paper_success_figure,
    perception_time_scatter,
    seed_spread_figure,
    trajectory_comparison_figure,
)
from nrtool.reporting.paper_stats import cell_rng
from nrtool.reporting.paper_tables import finite_int, natural_key, variant_labels

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

    from nrtool.core.trajectory import Trajectory

__all__ = ["figure_specs"]

#: most trajectory files read for the perception-time scatter (evenly spread over the runs)
_MAX_SCATTER_FILES = 400

_MAX_SCATTER_POINTS = 20000


def _safe_name(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("._-")[:80] or "run"


def _trial_figures(
    table: str,
    rows: list[dict[str, Any]],
) -> list[FigureSpec]:
    per_sc = [r for r in rows if not re.fullmatch(r"T\d+|all", str(r["scenario"]))]
    pooled = [r for r in rows if re.fullmatch(r"T\d+|all", str(r["scenario"]))]
    specs: list[FigureSpec] = []
    base = table_base(table)
    if base == "testing":
        specs.append(
            FigureSpec(
                table,
                f"{table}_success.png",
                "Success rate per scenario (Wilson 95 % CI) and the paper's",
                lambda: paper_success_figure(per_sc, x_key="scenario"),
            )
        )
        specs.append(
            FigureSpec(
                table,
                f"{table}_T_lY.png",
                "Execution time T and trajectory length l_Y per scenario: "
                "baseline vs module (bootstrap 95 % CI) and the paper's",
                lambda: paper_metric_panels(
                    per_sc,
                    (("T", "T [s]"), ("l_Y", "l_Y [m]")),
                    x_key="scenario",
                    series_key="variant",
                ),
            )
        )
    elif base == "real":
        specs += _real_figures(per_sc, pooled, table)
    elif base == "unseen_grid":
        specs.append(
            FigureSpec(
                table,
                f"{table}_tasks.png",
                "Success per task on the unseen grid scenarios (Wilson 95 % CI)",
                lambda: paper_success_figure(pooled, x_key="scenario", xlabel="task"),
            )
        )
        specs.append(
            FigureSpec(
                table,
                f"{table}_success.png",
                "Success per unseen grid scenario (Wilson 95 % CI)",
                lambda: paper_success_figure(per_sc, x_key="scenario", rotate=True),
            )
        )
    elif table == "seeds_s31":
        specs.append(
            FigureSpec(
                table,
                "seeds_s31.png",
                "Success per SNN weight seed (Wilson 95 % CI); the paper's "
                "mean ± std over its eight seeds as a band",
                lambda: seed_spread_figure(rows),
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
                lambda: paper_metric_panels(
                    rows, (("S", "S [%]"), ("T", "T [s]"), ("l_Y", "l_Y [m]")), x_key="variant"
                ),
            )
        )
    return specs


def _real_figures(
    per_sc: list[dict[str, Any]], pooled: list[dict[str, Any]], table: str = "real"
) -> list[FigureSpec]:
    """The real table's figures: S, T and l_Y, and the per-axis accelerations (paper's safety).

    ``table``: ``real`` or a table laid out like it (``real_tuned``), the figures' prefix.
    """
    # as the paper's table and figure: the module per scenario and pooled, one baseline batch
    by_sc = [r for r in per_sc if r["variant"] == "snn"]
    by_sc += [r for r in pooled if r["scenario"] == "all"]
    axes = tuple((f"acc_{ax}", f"mean |ÿ_{ax}| [m/s²]") for ax in "xyz")
    return [
        FigureSpec(
            table,
            f"{table}_metrics.png",
            "R1-R4 with SNN feedback and the pooled baseline ('all'): S (Wilson 95 % CI), T "
            "and l_Y (bootstrap 95 % CI), with the paper's values",
            lambda: paper_metric_panels(
                by_sc,
                (("S", "S [%]"), ("T", "T [s]"), ("l_Y", "l_Y [m]")),
                x_key="scenario",
                series_key="variant",
            ),
        ),
        FigureSpec(
            table,
            f"{table}_accelerations.png",
            "Mean |acceleration| per axis (per-trial mean, bootstrap 95 % CI of the mean over "
            "trials): baseline vs module per scenario; the paper shows these only as "
            "distributions",
            lambda: paper_metric_panels(
                per_sc + [r for r in pooled if r["scenario"] == "all"],
                axes,
                x_key="scenario",
                series_key="variant",
            ),
        ),
    ]


def _trajectory_spec(
    df: pd.DataFrame, read_trajectory: Callable[[Path], Trajectory], notes: list[str]
) -> FigureSpec | None:
    """One baseline and one SNN trial per task of the testing table (lowest seed)."""
    df = df.assign(
        _variant=variant_labels("testing", df), _scenario=[str(s) for s in df["scenario"]]
    )
    picks: list[tuple[str, Path | None, Path | None]] = []
    tasks = sorted({t for t in (finite_int(x) for x in df.get("task", [])) if t is not None})
    for t in tasks:
        d_t = df[[finite_int(x) == t for x in df["task"]]]
        for sc in sorted(set(d_t["_scenario"]), key=natural_key):
            d = d_t[d_t["_scenario"] == sc]
            chosen: dict[str, Path | None] = {}
            for v in ("baseline", "snn"):
                g = d[d["_variant"] == v]
                g = g.iloc[np.argsort(as_floats(g["seed"]), kind="stable")] if "seed" in g else g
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
                report_warning(f"trajectory figure: {err}; panel left out", notes)
                continue
            panels.append((title, tb, ts))
        return trajectory_comparison_figure(panels) if panels else None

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
        cols: dict[str, list[NDArray[np.float64]]] = {
            "n_events": [],
            "n_input_pixels": [],
            "snn_s": [],
        }
        for p in paths:
            try:
                tab = read_perception(p)
            except ReaderError as err:
                report_warning(f"compute-time figure: {err}; run left out", notes)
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
                cell_rng("compute_times", "scatter").choice(n, _MAX_SCATTER_POINTS, replace=False)
            )
            arr = {k: v[keep] for k, v in arr.items()}
        return perception_time_scatter(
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
    try:
        doc = read_document(d / "metrics.json")
    except ReaderError:  # an unreadable run is reported by collect; its figures are the defaults
        doc = None
    if isinstance(doc, MethodsRunDocument) and doc.figures:
        # names only: a figure entry may not point outside its run directory
        return [Path(f).name for f in doc.figures]
    return ("event_images.png", "spikes.png")


def figure_specs(
    tid: str,
    rows: list[dict[str, Any]],
    sub: pd.DataFrame,
    read_trajectory: Callable[[Path], Trajectory] | None,
    read_perception: Callable[[Path], Mapping[str, NDArray[np.float64]]] | None,
    notes: list[str],
) -> list[FigureSpec]:
    """The figures of table ``tid`` (rows ``rows``, runs ``sub``), in page order."""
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
    if tid == "real_calibration":  # its numbers are in the table; the figures are the compare's
        return specs
    specs += _trial_figures(tid, rows)
    if tid == "testing" and read_trajectory is not None:
        spec = _trajectory_spec(sub, read_trajectory, notes)
        specs += [spec] if spec else []
    return specs
