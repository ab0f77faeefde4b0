"""The paper report's model: table ids, titles and kinds, verdicts, the report object.

Shared by the modules that build (:mod:`nrtool.reporting.paper`), tabulate
(:mod:`~nrtool.reporting.paper_tables`), draw (:mod:`~nrtool.reporting.paper_figures`) and
show (:mod:`~nrtool.reporting.paper_display`, :mod:`~nrtool.reporting.html`) it.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "DERIVED_TABLES",
    "HONEST_PROTOCOL",
    "N_BOOT",
    "REPORT_FORMAT",
    "TABLE_IDS",
    "TABLE_KINDS",
    "TABLE_LIKE",
    "TABLE_TITLES",
    "VERDICTS",
    "FigureSpec",
    "PaperReport",
    "PaperReportWarning",
    "jsonable",
    "report_warning",
    "table_base",
]

#: Tables with a protocol of their own, in report order.
_OWN_TABLES: tuple[str, ...] = (
    "testing",
    "methods_s30",
    "decoding_s25",
    "seeds_s31",
    "compute_times",
    "real_vs_emulated",
    "methods_offline",
    "unseen_grid",
    "real",
    "real_calibration",
)

#: Tables that repeat another table's protocol with the set ``nrtool tune`` registered (their
#: recipes differ only in ``params``): id → the table whose rows, paper values and figures
#: they share.
TABLE_LIKE: dict[str, str] = {
    "testing_tuned": "testing",
    "unseen_grid_tuned": "unseen_grid",
    "real_tuned": "real",
    "testing_narrow": "testing",
    "unseen_grid_narrow": "unseen_grid",
    "real_narrow": "real",
}


#: Every table id, in report order: the tables of their own, then the repeats of TABLE_LIKE.
TABLE_IDS: tuple[str, ...] = (*_OWN_TABLES, *TABLE_LIKE)


def table_base(tid: str) -> str:
    """The table whose layout ``tid`` shares (:data:`TABLE_LIKE`; itself otherwise)."""
    return TABLE_LIKE.get(tid, tid)


#: Tables made from another table's runs (no recipe of their own): id → the source table id.
DERIVED_TABLES: dict[str, str] = {"real_calibration": "real_vs_emulated"}

_OWN_KINDS: dict[str, str] = {
    "testing": "trials",
    "methods_s30": "trials",
    "decoding_s25": "trials",
    "seeds_s31": "trials",
    "compute_times": "trials",
    "real_vs_emulated": "compare",
    "methods_offline": "methods",
    "unseen_grid": "trials",
    "real": "trials",
    "real_calibration": "compare",
}
#: Table id → the recipe kind it is made from (a repeat's is its base table's).
TABLE_KINDS: dict[str, str] = _OWN_KINDS | {t: _OWN_KINDS[b] for t, b in TABLE_LIKE.items()}

TABLE_TITLES: dict[str, str] = {
    "testing": "Testing phase: scenarios 12-31, baseline and SNN feedback",
    "methods_s30": "Event emulation methods in scenario 30",
    "decoding_s25": "Decoding from raw and random events in scenario 25",
    "seeds_s31": "SNN weight initialisations in scenario 31",
    "compute_times": "Mean computation times per perception iteration",
    "real_vs_emulated": "Real vs emulated events",
    "methods_offline": "Emulation methods offline: events, SNN input and output",
    "unseen_grid": "Unseen grid scenarios (generalisation check, not in the paper)",
    "real": "Real-robot scenarios R1-R4, simulated in the lab scenes (paper-real)",
    "real_calibration": "Emulator-to-sensor calibration: the M1 θ matching the real event rate",
    "testing_tuned": "Testing phase 12-31 with the set nrtool tune selected (run once)",
    "unseen_grid_tuned": "Unseen grid scenarios with the set nrtool tune selected (run once)",
    "real_tuned": "R1-R4 with the real-gain set nrtool tune selected (tuned_real_auto)",
    "testing_narrow": "Testing phase 12-31 with tuned_task1_narrow (run once)",
    "unseen_grid_narrow": "Unseen grid scenarios with tuned_task1_narrow (run once)",
    "real_narrow": "R1-R4 with tuned_task1_narrow and the paper's five real-robot changes",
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

REPORT_FORMAT = "nrtool-paper-report"

HONEST_PROTOCOL = (
    "The testing scenarios 12-31 were evaluated many times while nrtool's simulation and the "
    "parameter set paper-sim were developed, so the testing, methods, decoding, seeds and "
    "compute-time tables are not a clean test: they show how closely nrtool reproduces the "
    "paper on scenarios it has seen. From now on parameters are tuned only on the tuning and "
    "validation scenarios 1-11. The unseen_grid table is the clean generalisation check: its "
    "20 grid scenarios (5 per task) were drawn by a fixed rule (seed 2026) and frozen before "
    "they were first run, were never used for tuning, and are reported once per parameter set. "
    f"The {', '.join(list(TABLE_LIKE)[:-1])} and {list(TABLE_LIKE)[-1]} tables run the same "
    "protocols with the sets that nrtool tune chose on the tuning and validation scenarios "
    "alone; each ran once, after the selection, with that frozen set."
)


class PaperReportWarning(UserWarning):
    """A report-level notice (duplicate recipe directories, ignored runs, unreadable figure)."""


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
        return jsonable(out)  # type: ignore[no-any-return]

    def status(self, table: str) -> str:
        """``ok`` or ``not run``."""
        return str(self.manifest["tables"][table]["status"])


def jsonable(obj: Any) -> Any:
    """``obj`` as JSON-ready values: numpy scalars as Python ones, non-finite floats as None."""
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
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


def report_warning(message: str, notes: list[str]) -> None:
    """Issue a :class:`PaperReportWarning` and keep its text in ``notes`` (the manifest's)."""
    notes.append(message)
    warnings.warn(message, PaperReportWarning, stacklevel=3)
