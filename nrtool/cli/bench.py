"""``nrtool bench …``: benchmarks, each measured against a baseline in the same run.

Every benchmark module exposes ``run(quick: bool) -> list[dict]``: one row per configuration with
at least the timing and the baseline timing in the same units, plus ``ratio`` (baseline / ours).
Rows are printed as a table or, with ``--json``, one JSON object per line.
"""

from __future__ import annotations

import importlib
import json
from typing import Annotated, Any

import typer

from nrtool.cli._options import JsonOpt, console

_BENCHES = {
    "emulate": ("nrtool.emulate.bench", "Per-frame emulation time of each method vs numpy."),
    "ingest": ("nrtool.io.bench", "Reader throughput vs the reference readers."),
    "snn": ("nrtool.snn.bench", "SNN presentation time per backend vs a dense numpy network."),
    "trial": (
        "nrtool.experiments.bench_trial",
        "One 12 s Task 1 trial with SNN feedback vs real time.",
    ),
}

QuickOpt = Annotated[bool, typer.Option("--quick", help="Fewer repetitions (smoke test).")]


def _render(title: str, rows: list[dict[str, Any]], as_json: bool) -> None:
    if as_json:
        for r in rows:
            typer.echo(json.dumps(r))
        return
    from rich.table import Table

    table = Table(title=title)
    keys: list[str] = []
    for r in rows:
        keys.extend(k for k in r if k not in keys)
    # Long texts (what was timed, the baseline's name…) would squeeze every column into a
    # sliver; they go under the table as notes, one line each, keyed by the row's first cell.
    long = {k for k in keys if any(isinstance(r.get(k), str) and len(r[k]) > _WIDE for r in rows)}
    cols = [k for k in keys if k not in long]
    for k in cols:
        table.add_column(k, justify="right")
    notes: list[str] = []
    for r in rows:
        table.add_row(*[_fmt(r.get(k)) for k in cols])
        label = _fmt(r.get(cols[0])) if cols else ""
        notes.extend(f"{label}: {k} = {r[k]}" for k in keys if k in long and r.get(k) is not None)
    out = console()
    out.print(table)
    for line in notes:
        out.print(line, markup=False, highlight=False)


#: string cells longer than this become notes under the table
_WIDE = 28


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _make(name: str, module: str, doc: str) -> Any:
    def command(as_json: JsonOpt = False, quick: QuickOpt = False) -> None:
        rows: list[dict[str, Any]] = importlib.import_module(module).run(quick=quick)
        _render(f"nrtool bench {name}", rows, as_json)

    command.__doc__ = doc
    return command


def register(app: typer.Typer) -> None:
    """Add the ``bench`` group."""
    bench = typer.Typer(help="Benchmarks against same-run baselines.", no_args_is_help=True)
    for name, (module, doc) in _BENCHES.items():
        bench.command(name, help=doc)(_make(name, module, doc))
    app.add_typer(bench, name="bench")
