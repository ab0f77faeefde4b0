"""``nrtool inspect`` and ``nrtool convert``: look into and convert any recording.

Thin wrappers over :func:`nrtool.io.convert.summarize` and :func:`nrtool.io.convert.convert`;
reader dependencies are imported only when a command runs.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from nrtool.cli._choices import ReaderFormatOpt
from nrtool.cli._options import (
    Compression,
    CompressionOpt,
    ForceOpt,
    JsonOpt,
    QuietOpt,
    StartOpt,
    StopOpt,
    check_window,
    console,
    echo_json,
    err_console,
    progress,
)
from nrtool.cli._paths import Out, check_paths

if TYPE_CHECKING:
    from nrtool.io.base import StreamInfo
    from nrtool.io.convert import ConvertResult

__all__ = ["convert_json", "register"]

PathArg = Annotated[Path, typer.Argument(help="Recording: a file or a folder (ROS2 bag, ECD, …).")]
StreamOpt = Annotated[
    str | None,
    typer.Option("--stream", "--topic", help="Stream or topic to convert (default: the first)."),
]


def _fmt_t(us: int | None) -> str:
    return "-" if us is None else f"{us / 1e6:.6f}"


def _row(s: StreamInfo) -> list[str]:
    dur = None
    if s.t_start_us is not None and s.t_end_us is not None:
        dur = (s.t_end_us - s.t_start_us) / 1e6
    rate = "-"
    if s.count and dur:
        unit = "ev/s" if s.kind == "events" else "Hz"
        rate = (
            f"{s.count / dur:,.0f} {unit}" if s.kind == "events" else f"{s.count / dur:.2f} {unit}"
        )
    onoff = "-"
    if s.kind == "events" and s.count and s.n_on is not None:
        onoff = f"{100 * s.n_on / s.count:.1f} / {100 * (s.count - s.n_on) / s.count:.1f}"
    return [
        s.name,
        s.kind,
        s.msg_type or "-",
        "-" if s.count is None else f"{s.count:,}",
        str(s.sensor) if s.sensor else "-",
        f"{_fmt_t(s.t_start_us)} … {_fmt_t(s.t_end_us)}",
        # event and frame streams are timed by their own timestamps unless a reader says else
        str(s.extra.get("time_source", s.kind if s.kind in ("events", "frames") else "-")),
        "-" if dur is None else f"{dur:.3f}",
        rate,
        onoff,
    ]


def inspect_cmd(
    path: PathArg,
    fmt: ReaderFormatOpt = None,
    as_json: JsonOpt = False,
    quick: Annotated[
        bool, typer.Option("--quick", help="Metadata only: skip the pass that counts events.")
    ] = False,
) -> None:
    """List the streams (topics) of a recording: type, count, size, time range, rate, ON/OFF."""
    from nrtool.io import open_recording
    from nrtool.io.convert import summarize

    check_paths({"PATH": path}, [], force=None)  # a FIFO or device would block the reader

    with open_recording(path, format=fmt) as rec:
        streams = summarize(rec, full=not quick)
        rec_format = rec.format
    if as_json:
        obj: dict[str, Any] = {
            "path": str(path),
            "format": rec_format,
            "streams": [{**s.to_json(), **_json_extra(s)} for s in streams],
        }
        typer.echo(json.dumps(obj))
        return
    from rich.console import Console
    from rich.table import Table

    out = console()
    if not out.is_terminal:
        out = Console(width=200)  # pipes and logs: never truncate the figures
    table = Table(title=f"{path} ({rec_format})")
    for col, just in (
        ("stream", "left"),
        ("kind", "left"),
        ("type", "left"),
        ("count", "right"),
        ("size", "right"),
        ("t range (s)", "right"),
        ("time from", "left"),
        ("duration (s)", "right"),
        ("mean rate", "right"),
        ("ON/OFF %", "right"),
    ):
        table.add_column(col, justify=just, no_wrap=col in ("stream", "count", "size"))  # type: ignore[arg-type]
    for s in streams:
        table.add_row(*_row(s))
    notes = sorted({str(s.extra["bag_piece"]) for s in streams if s.extra.get("bag_piece")})
    if not streams:
        table.caption = "no streams"
    elif notes:
        table.caption = "; ".join(notes)
    out.print(table)


def _json_extra(s: StreamInfo) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k in ("encoding", "messages", "source", "camera", "time_source", "time_note", "bag_piece"):
        v = s.extra.get(k)
        if isinstance(v, (str, int, float)) and not isinstance(v, bool):
            out[k] = v
    log_range = s.extra.get("log_time_range_us")
    if isinstance(log_range, (list, tuple)) and len(log_range) == 2:
        out["log_time_range_us"] = [int(v) for v in log_range]
    return out


def convert_cmd(
    src: PathArg,
    output: Annotated[
        Path, typer.Option("-o", "--output", help="Output: .h5/.hdf5 (nrtool), .aedat4 or .mcap.")
    ],
    stream: StreamOpt = None,
    start: StartOpt = None,
    stop: StopOpt = None,
    fmt: ReaderFormatOpt = None,
    no_frames: Annotated[
        bool, typer.Option("--no-frames", help="Convert the events only.")
    ] = False,
    compression: CompressionOpt = Compression.blosc_lz4,
    force: ForceOpt = False,
    quiet: QuietOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """Convert a recording (streamed) into nrtool HDF5, AEDAT 4 or MCAP (ROS2 dvs_msgs).

    --start/--stop count seconds from the recording's first timestamp (its earliest event or
    frame, whatever --stream and --no-frames select).
    The output never replaces the input; an existing output is replaced only with --force,
    once the new one is complete. --compression applies to HDF5 outputs.
    """
    from nrtool.io.convert import convert

    check_window(start, stop)
    check_paths({"SRC": src}, [Out("-o", output)], force=force)

    with progress(transient=True, disable=quiet) as bar:
        task = bar.add_task("converting", total=None)
        res = convert(
            src,
            output,
            stream=stream,
            start_s=start,
            stop_s=stop,
            frames=not no_frames,
            on_events=lambda n: bar.advance(task, n),
            compression=compression.value,
            format=fmt,
        )
    if as_json:
        echo_json(convert_json(res))
        return
    parts = [f"{res.n_events:,} events" + (f" ({res.events_stream})" if res.events_stream else "")]
    if res.frames_stream is not None:
        parts.append(f"{res.n_frames:,} frames ({res.frames_stream})")
    err_console().print(
        f"wrote {res.path} [{res.format}]: " + ", ".join(parts), markup=False, highlight=False
    )


def convert_json(res: ConvertResult) -> dict[str, Any]:
    """``convert --json``: what was written (the window in µs of the source clock)."""
    return {
        "output": str(res.path),
        "format": res.format,
        "events_stream": res.events_stream,
        "frames_stream": res.frames_stream,
        "n_events": res.n_events,
        "n_frames": res.n_frames,
        "start_us": res.start_us,
        "stop_us": res.stop_us,
    }


def register(app: typer.Typer) -> None:
    """Add ``inspect`` and ``convert`` to the root app."""
    app.command("inspect")(inspect_cmd)
    app.command("convert")(convert_cmd)
