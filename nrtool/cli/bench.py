"""``nrtool bench …``: benchmarks, each measured against a baseline in the same run.

Every benchmark module exposes ``run(quick: bool) -> list[dict]``: one row per configuration with
at least the timing and the baseline timing in the same units, plus ``ratio`` (baseline / ours).
Rows are printed as a table or, with ``--json``, one JSON object per line. ``bench snn`` alone
takes ``--peer`` (``bindsnet``, the default, or ``none``): the rows against another simulator
(:mod:`nrtool.experiments.bench_snn`); the other commands reject the option (exit 2).
"""

from __future__ import annotations

import importlib
import json
from enum import StrEnum
from typing import Annotated, Any

import typer

from nrtool.cli._options import JsonOpt, console

_BENCHES = {
    "emulate": ("nrtool.emulate.bench", "Per-frame emulation time of each method vs numpy."),
    "ingest": ("nrtool.io.bench", "Reader throughput vs the reference readers."),
    "snn": (
        "nrtool.experiments.bench_snn",
        "SNN presentation time per backend vs a dense numpy network, and vs BindsNET.",
    ),
    "trial": (
        "nrtool.experiments.bench_trial",
        "One 12 s Task 1 trial with SNN feedback per renderer vs TinyRenderer (same run).",
    ),
    "startup": (
        "nrtool.cli.startup_bench",
        "Cold-start wall time of nrtool commands vs a bare Python interpreter.",
    ),
}


class Peer(StrEnum):
    """``bench snn --peer`` values."""

    bindsnet = "bindsnet"
    none = "none"


QuickOpt = Annotated[bool, typer.Option("--quick", help="Fewer repetitions (smoke test).")]
PeerOpt = Annotated[
    Peer,
    typer.Option(
        "--peer",
        help="Also time a whole presentation against this simulator on the same network and "
        "spikes (bindsnet: needs `make peers`; none: backend rows only).",
        case_sensitive=False,
    ),
]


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
    # sliver; they go under the table as notes, one line each, keyed by the row's first cell
    # (a note that several rows share is printed once, under the first of them).
    long = {k for k in keys if any(isinstance(r.get(k), str) and len(r[k]) > _WIDE for r in rows)}
    cols = [k for k in keys if k not in long]
    for k in cols:
        table.add_column(k, justify="right")
    notes: list[str] = []
    said: set[tuple[str, Any]] = set()
    for r in rows:
        table.add_row(*[_fmt(r.get(k)) for k in cols])
        label = _fmt(r.get(cols[0])) if cols else ""
        for k in keys:
            if k in long and r.get(k) is not None and (k, r[k]) not in said:
                said.add((k, r[k]))  # a text shared by several rows is printed once
                notes.append(f"{label}: {k} = {r[k]}")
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
    if name == "snn":

        def snn_command(
            as_json: JsonOpt = False, quick: QuickOpt = False, peer: PeerOpt = Peer.bindsnet
        ) -> None:
            mod = importlib.import_module(module)
            rows: list[dict[str, Any]] = mod.run(quick=quick, peer=peer.value)
            _render(f"nrtool bench {name}", rows, as_json)

        snn_command.__doc__ = doc
        return snn_command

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
