"""``nrtool compare-methods``: several emulators on the same frames, against real events."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

import typer

from nrtool.cli._choices import (
    EMULATION_METHODS,
    Calibrate,
    ReaderFormatOpt,
    emulator_registry,
    reader_registry,
    registry_choice,
    registry_list,
)
from nrtool.cli._options import (
    MAX_SIDE,
    JsonOpt,
    SeedOpt,
    StartOpt,
    StopOpt,
    check_window,
    console,
    err_console,
    float_range,
    int_range,
    set_option,
    size_check,
)
from nrtool.cli._paths import Out, check_paths
from nrtool.core.geometry import parse_size
from nrtool.errors import WriterError

__all__ = ["register"]

CompareSetOpt = Annotated[
    list[str] | None, set_option("m1.theta=30", "a parameter of one method, METHOD.KEY=VALUE")
]


def compare_cmd(
    input_path: Annotated[
        Path,
        typer.Argument(
            metavar="INPUT",
            help="Recording with frames: video, image folder, ECD folder, AEDAT 4 / bag / HDF5 "
            "with APS or image frames. Its event stream, if any, is the default reference.",
            show_default=False,
        ),
    ],
    output: Annotated[
        Path,
        typer.Option("-o", "--output", help="Result folder (created).", show_default=False),
    ],
    methods: Annotated[
        str,
        typer.Option(
            "--methods",
            help=f"Comma-separated emulators to compare ({', '.join(EMULATION_METHODS)} or "
            "plugins' names).",
            callback=registry_list("--methods", emulator_registry),
        ),
    ] = "m1,m2,m3,m4,m5,dvs",
    reference: Annotated[
        Path | None,
        typer.Option(
            "--reference",
            help="Separate recording with the real events (same clock as the frames).",
            show_default=False,
        ),
    ] = None,
    calibrate: Annotated[
        Calibrate,
        typer.Option(
            "--calibrate",
            help="none; rate: per-method θ so that the event count matches the reference (or "
            "--target-rate); active: so that the number of active pixels matches.",
            case_sensitive=False,
        ),
    ] = Calibrate.none,
    target_rate: Annotated[
        float | None,
        typer.Option(
            "--target-rate",
            help="Events/s to calibrate to (--calibrate rate without a reference); > 0.",
            show_default=False,
            callback=float_range("--target-rate", 0.0, 1e12, lo_open=True, unit="events/s"),
        ),
    ] = None,
    size: Annotated[
        str | None,
        typer.Option(
            "--size",
            help="Output grid WIDTHxHEIGHT (OR-pooled); default: the frame size. Each side at "
            "most 8192.",
            show_default=False,
            callback=size_check(),
        ),
    ] = None,
    pool: Annotated[
        int,
        typer.Option(
            "--pool",
            help="Pool N×N blocks before the agreement metrics (tolerates misalignment); "
            f"1 to {MAX_SIDE}.",
            callback=int_range("--pool", 1, MAX_SIDE),
        ),
    ] = 1,
    start: StartOpt = None,
    stop: StopOpt = None,
    set_: CompareSetOpt = None,
    seed: SeedOpt = 0,
    fmt: ReaderFormatOpt = None,
    ref_fmt: Annotated[
        str | None,
        typer.Option(
            "--reference-format",
            metavar="READER",
            help="Reader of the --reference recording, skipping detection (as --format).",
            show_default=False,
            callback=registry_choice("--reference-format", reader_registry),
        ),
    ] = None,
    tolerance: Annotated[
        float,
        typer.Option(
            "--tolerance",
            help="Relative tolerance of the calibration, in (0, 1].",
            callback=float_range("--tolerance", 0.0, 1.0, lo_open=True),
        ),
    ] = 0.02,
    force: Annotated[
        bool, typer.Option("--force", help="Overwrite existing result files.")
    ] = False,
    no_figures: Annotated[
        bool, typer.Option("--no-figures", help="Write summary.json and the CSV only.")
    ] = False,
    json_: JsonOpt = False,
) -> None:
    """Compare emulators on identical frames with each other and with real events.

    Per method: event count, ON fraction, events/s and active pixels; against the reference:
    correlation of per-pixel net polarity, IoU / precision / recall of active pixels, polarity
    agreement and the event-count ratio; a pairwise agreement matrix between methods. Writes
    summary.json, per_interval.csv and figures into the output folder. --set takes
    METHOD.KEY=VALUE, e.g. --set m1.theta=30. --start and --stop count seconds from the
    recording's first timestamp. The output folder must not hold the input.
    """
    from nrtool.experiments.compare import (
        compare_methods,
        result_files,
        summary_json,
        write_results,
    )

    check_window(start, stop)
    # The folder's own rule (below): its result files are replaced only with --force.
    check_paths(
        {"INPUT": input_path, "--reference": reference},
        [Out("-o", output, folder=True)],
        force=None,
    )
    out_size = parse_size(size) if size is not None else None  # checked by size_check
    if not force:
        # Refuse before any work: an existing result is never replaced silently.
        existing = [p.name for p in result_files(output) if p.exists()]
        if existing:
            msg = f"{output}: {', '.join(existing)} already exist; use --force to overwrite"
            raise WriterError(msg)
    names = [m.strip() for m in methods.split(",") if m.strip()]
    quiet = json_

    def progress(name: str) -> None:
        if not quiet:
            err_console().print(f"[dim]emulating {name} ...[/dim]", highlight=False)

    result = compare_methods(
        input_path,
        reference_path=reference,
        methods=names,
        calibrate=calibrate.value,
        target_rate=target_rate,
        size=out_size,
        pool=pool,
        start_s=start,
        stop_s=stop,
        set_items=list(set_ or []),
        seed=seed,
        tolerance=tolerance,
        on_method=progress,
        format=fmt,
        reference_format=ref_fmt,
    )
    written = write_results(result, output, force=force, figures=not no_figures)
    if json_:
        typer.echo(summary_json(result), nl=False)
        return
    _print_table(result.summary, written)


def _fmt(x: Any, spec: str = ".3f") -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return format(x, spec)


def _print_table(summary: dict[str, Any], written: list[Path]) -> None:
    from rich.table import Table

    con = console()
    iv = summary["intervals"]
    ref = summary.get("reference")
    con.print(
        f"[bold]{summary['input']['path']}[/bold]: {iv['n']} intervals over "
        f"{iv['duration_s']:.3f} s, {iv['output_size']}"
        + (f" pooled {iv['pool']}x{iv['pool']}" if iv["pool"] > 1 else ""),
        highlight=False,
        soft_wrap=True,
    )
    if ref is not None:
        t = ref["totals"]
        con.print(
            f"reference: {ref['path']} ({ref['format']}): {int(t['n_events'])} events, "
            f"{t['events_per_s']:.0f} ev/s, active {t['active_fraction']:.3f}",
            highlight=False,
            soft_wrap=True,
        )
    else:
        con.print("reference: none (no event stream): activity only", highlight=False)
    table = Table(show_edge=False, pad_edge=False)
    cols = ["method", "θ", "events", "ev/s", "ON", "active"]
    if ref is not None:
        cols += ["corr", "IoU", "prec.", "recall", "pol.", "ratio"]
    for c in cols:
        table.add_column(c, justify="left" if c == "method" else "right")
    for name, m in summary["methods"].items():
        tot = m["totals"]
        cal = m["calibration"]
        theta = _fmt(m["theta"], ".4g") + (
            "" if cal is None else ("*" if cal["converged"] else "!")
        )
        row = [
            name,
            theta,
            str(int(tot["n_events"])),
            _fmt(tot["events_per_s"], ".0f"),
            _fmt(tot["on_fraction"], ".2f"),
            _fmt(tot["active_fraction"]),
        ]
        if ref is not None:
            a = m["agreement"]
            row += [
                _fmt(a["corr"]),
                _fmt(a["iou"]),
                _fmt(a["precision"]),
                _fmt(a["recall"]),
                _fmt(a["polarity_agreement"]),
                _fmt(a["count_ratio"], ".2f"),
            ]
        table.add_row(*row)
    con.print(table)
    if any(m["calibration"] is not None for m in summary["methods"].values()):
        tgt = summary["calibration_target"]
        con.print(
            f"θ calibrated ({tgt['mode']}: target {tgt['target']:.0f} {tgt['stat']}): "
            "* within tolerance, ! closest reachable",
            highlight=False,
            soft_wrap=True,
        )
    if written:
        con.print(f"results: {written[0].parent}", highlight=False, soft_wrap=True)


def register(app: typer.Typer) -> None:
    """Add ``nrtool compare-methods``."""
    app.command("compare-methods", no_args_is_help=True)(compare_cmd)
