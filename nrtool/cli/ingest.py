"""``nrtool inspect`` and ``nrtool convert``: look into and convert any recording.

Thin wrappers over :func:`nrtool.io.convert.summarize` and :func:`nrtool.io.convert.convert`;
reader dependencies are imported only when a command runs.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from nrtool.cli._options import JsonOpt, console, err_console, progress

if TYPE_CHECKING:
    from nrtool.io.base import StreamInfo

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
        "-" if dur is None else f"{dur:.3f}",
        rate,
        onoff,
    ]


def inspect_cmd(
    path: PathArg,
    as_json: JsonOpt = False,
    quick: Annotated[
        bool, typer.Option("--quick", help="Metadata only: skip the pass that counts events.")
    ] = False,
) -> None:
    """List the streams (topics) of a recording: type, count, size, time range, rate, ON/OFF."""
    from nrtool.io import open_recording
    from nrtool.io.convert import summarize

    with open_recording(path) as rec:
        streams = summarize(rec, full=not quick)
        fmt = rec.format
    if as_json:
        obj: dict[str, Any] = {
            "path": str(path),
            "format": fmt,
            "streams": [{**s.to_json(), **_json_extra(s)} for s in streams],
        }
        typer.echo(json.dumps(obj))
        return
    from rich.console import Console
    from rich.table import Table

    out = console()
    if not out.is_terminal:
        out = Console(width=200)  # pipes and logs: never truncate the figures
    table = Table(title=f"{path} ({fmt})")
    for col, just in (
        ("stream", "left"),
        ("kind", "left"),
        ("type", "left"),
        ("count", "right"),
        ("size", "right"),
        ("t range (s)", "right"),
        ("duration (s)", "right"),
        ("mean rate", "right"),
        ("ON/OFF %", "right"),
    ):
        table.add_column(col, justify=just, no_wrap=col in ("stream", "count", "size"))  # type: ignore[arg-type]
    for s in streams:
        table.add_row(*_row(s))
    if not streams:
        table.caption = "no streams"
    out.print(table)


def _json_extra(s: StreamInfo) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k in ("encoding", "messages", "source", "camera"):
        v = s.extra.get(k)
        if isinstance(v, (str, int, float)) and not isinstance(v, bool):
            out[k] = v
    return out


def convert_cmd(
    src: PathArg,
    output: Annotated[
        Path, typer.Option("-o", "--output", help="Output: .h5/.hdf5 (nrtool), .aedat4 or .mcap.")
    ],
    stream: StreamOpt = None,
    start: Annotated[
        float | None,
        typer.Option("--start", help="Window start, seconds from the recording start."),
    ] = None,
    stop: Annotated[
        float | None,
        typer.Option("--stop", help="Window stop (exclusive), seconds from the recording start."),
    ] = None,
    no_frames: Annotated[
        bool, typer.Option("--no-frames", help="Convert the events only.")
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
) -> None:
    """Convert a recording (streamed) into nrtool HDF5, AEDAT 4 or MCAP (ROS2 dvs_msgs).

    --start/--stop are seconds relative to the recording start (its earliest timestamp).
    """
    from nrtool.io.convert import convert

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
        )
    parts = [f"{res.n_events:,} events" + (f" ({res.events_stream})" if res.events_stream else "")]
    if res.frames_stream is not None:
        parts.append(f"{res.n_frames:,} frames ({res.frames_stream})")
    err_console().print(
        f"wrote {res.path} [{res.format}]: " + ", ".join(parts), markup=False, highlight=False
    )


def register(app: typer.Typer) -> None:
    """Add ``inspect`` and ``convert`` to the root app."""
    app.command("inspect")(inspect_cmd)
    app.command("convert")(convert_cmd)
