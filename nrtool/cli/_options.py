"""Shared option types, option validators and console helpers of the CLI.

Numeric options are validated here, at the edge, before any work: a value that is not finite,
outside its range, or that would make the program allocate without bound is a usage error
(:class:`CliUsageError`: one line ``error: --option VALUE: expected …`` on stderr, exit code 2).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from enum import StrEnum
from pathlib import Path
from typing import IO, TYPE_CHECKING, Annotated, Any

import typer

from nrtool.core.geometry import MAX_OUTPUT_SIDE

if TYPE_CHECKING:
    from rich.console import Console
    from rich.progress import Progress

__all__ = [
    "MAX_ERODE",
    "MAX_FPS",
    "MAX_SIDE",
    "MIN_FPS",
    "SEED_MAX",
    "WINDOW_ORIGIN",
    "CliUsageError",
    "Compression",
    "CompressionOpt",
    "ForceOpt",
    "JsonOpt",
    "OutOpt",
    "QuietOpt",
    "SeedOpt",
    "StartOpt",
    "StopOpt",
    "check_window",
    "console",
    "echo_json",
    "err_console",
    "float_range",
    "int_range",
    "print_error",
    "progress",
    "set_help",
    "set_option",
    "size_check",
]

#: Largest sensor side for ``--size`` (px; :data:`nrtool.core.geometry.MAX_OUTPUT_SIDE`).
MAX_SIDE = MAX_OUTPUT_SIDE
#: Seeds are stored as int64 HDF5/JSON attributes: 0 … 2**63 - 1.
SEED_MAX = 2**63 - 1
#: Frame-rate bounds of ``--fps`` (frames/s). Timestamps are integer µs, so above 1e6 frames/s
#: they collide; below 0.01 frames/s (100 s per frame) the HDF5 millisecond index (8 bytes per
#: ms: 800 kB per frame at 0.01) outgrows the frames it indexes, and ``1e-9`` asks for
#: hundreds of GiB.
MIN_FPS = 0.01
MAX_FPS = 1e6
#: Largest binary-erosion structure (px): its kernel is ``s**2`` bytes (1 MiB at 1024) and the
#: erosion costs O(s) per pixel; a 1024-px solid block of events is already more than any event
#: image holds, so larger structures only erase everything more slowly.
MAX_ERODE = 1024


def print_error(message: str) -> None:
    """Print ``error: message`` as one red line on stderr (markup in ``message`` is escaped)."""
    from rich.console import Console
    from rich.markup import escape

    Console(stderr=True, highlight=False, soft_wrap=True).print(
        f"[bold red]error:[/bold red] {escape(' '.join(message.split()))}"
    )


class CliUsageError(typer.BadParameter):
    """A usage error shown as ONE line ``error: …`` (exit code 2), not click's usage block.

    Raised by the option validators below and by the path checks of :mod:`nrtool.cli._paths`;
    the message names the option itself. (A subclass of typer's ``BadParameter``: typer catches
    its own vendored click exceptions, not the ``click`` package's.)
    """

    exit_code = 2

    def format_message(self) -> str:
        """The message as given (click would prefix ``Invalid value for …``)."""
        return self.message

    def show(self, file: IO[Any] | None = None) -> None:
        """Print the one-line message on stderr."""
        print_error(self.format_message())


def _fmt(x: float) -> str:
    return f"{x:g}"


def float_range(
    option: str,
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    unit: str = "",
) -> Callable[[float | None], float | None]:
    """Typer callback: the value is finite and within ``[lo, hi]`` (``(lo, hi]`` if ``lo_open``).

    nan and ±inf are refused even without bounds (click's FloatRange lets nan through).
    """
    if lo is None and hi is None:
        want = "a finite number"
    else:
        left = "-inf" if lo is None else _fmt(lo)
        right = "inf" if hi is None else _fmt(hi)
        want = f"a finite number in {'(' if lo_open or lo is None else '['}{left}, {right}]"
    want += f" {unit}" if unit else ""

    def check(value: float | None) -> float | None:
        if value is None:
            return None
        ok = math.isfinite(value)
        if ok and lo is not None:
            ok = value > lo if lo_open else value >= lo
        if ok and hi is not None:
            ok = value <= hi
        if not ok:
            msg = f"{option} {value!r}: expected {want}"
            raise CliUsageError(msg)
        return value

    return check


def int_range(option: str, lo: int, hi: int) -> Callable[[int | None], int | None]:
    """Typer callback: the integer is within ``[lo, hi]``."""

    def check(value: int | None) -> int | None:
        if value is not None and not lo <= value <= hi:
            msg = f"{option} {value}: expected an integer in [{lo}, {hi}]"
            raise CliUsageError(msg)
        return value

    return check


def size_check(option: str = "--size") -> Callable[[str | None], str | None]:
    """Typer callback: ``WIDTHxHEIGHT`` with both sides in ``[1, MAX_SIDE]``."""

    def check(value: str | None) -> str | None:
        if value is None:
            return None
        import re

        m = re.fullmatch(r"\s*(\d+)\s*[xX×]\s*(\d+)\s*", value)
        if m is None or not all(1 <= int(v) <= MAX_SIDE for v in m.groups()):
            msg = (
                f"{option} {value}: expected WIDTHxHEIGHT such as 160x120, each side in "
                f"[1, {MAX_SIDE}] pixels"
            )
            raise CliUsageError(msg)
        return value

    return check


class Compression(StrEnum):
    """HDF5 column compression of the files a command writes (``--compression``)."""

    blosc_lz4 = "blosc-lz4"
    gzip = "gzip"
    none = "none"


CompressionOpt = Annotated[
    Compression,
    typer.Option(
        "--compression",
        help="HDF5 compression: blosc-lz4 (fast, needs hdf5plugin to read, as DSEC), gzip "
        "(any HDF5 reader) or none.",
        case_sensitive=False,
    ),
]
ForceOpt = Annotated[
    bool,
    typer.Option(
        "--force",
        help="Replace existing outputs (written under a temporary name, renamed when complete); "
        "without it an existing output is an error.",
    ),
]


def set_help(example: str, what: str = "a config value") -> str:
    """Help text of a command's ``--set``, with an example key that exists for that command."""
    return f"Override {what}, dotted KEY=VALUE (repeatable), e.g. --set {example}."


def set_option(example: str, what: str) -> Any:
    """Return the ``--set`` option of one command, for ``Annotated[list[str] | None, …]``.

    Each command names its own example key (``tests/integration/test_cli_conventions.py``
    applies every example to its command).
    """
    return typer.Option("--set", help=set_help(example, what), show_default=False)


SeedOpt = Annotated[
    int,
    typer.Option(
        "--seed",
        help="Root seed in [0, 2**63-1]; one seed gives identical output.",
        callback=int_range("--seed", 0, SEED_MAX),
    ),
]
JsonOpt = Annotated[
    bool, typer.Option("--json", help="Print the result as machine-readable JSON on stdout.")
]
#: what ``--start``/``--stop`` count from, in every command that takes them
WINDOW_ORIGIN = "seconds from the recording's first timestamp (its earliest event or frame)"
StartOpt = Annotated[
    float | None,
    typer.Option(
        "--start",
        help=f"Window start, {WINDOW_ORIGIN}; >= 0.",
        show_default=False,
        callback=float_range("--start", 0.0, unit="s"),
    ),
]
StopOpt = Annotated[
    float | None,
    typer.Option(
        "--stop",
        help=f"Window stop (exclusive), {WINDOW_ORIGIN}; > 0, after --start.",
        show_default=False,
        callback=float_range("--stop", 0.0, lo_open=True, unit="s"),
    ),
]
QuietOpt = Annotated[
    bool, typer.Option("--quiet", "-q", help="No progress bar (none either when not a TTY).")
]


def check_window(start: float | None, stop: float | None) -> None:
    """Refuse ``--stop`` at or before ``--start`` (a usage error, before any input is read)."""
    if start is not None and stop is not None and stop <= start:
        msg = f"--stop {stop:g}: expected a time after --start {start:g} s"
        raise CliUsageError(msg)


def echo_json(obj: object, *, indent: int | None = None) -> None:
    """Print ``obj`` as JSON on stdout (``--json``), keys in insertion order."""
    import json

    typer.echo(json.dumps(obj, indent=indent))


OutOpt = Annotated[Path, typer.Option("-o", "--output", help="Output file.")]


def console() -> Console:
    """Return a rich console on stdout (imported lazily: rich costs ~50 ms).

    Output that goes to a file or pipe gets 160 columns, so wide tables are not folded into
    unreadable slivers (rich assumes 80 when it cannot ask a terminal).
    """
    from rich.console import Console

    out = Console()
    if not out.is_terminal:
        out = Console(width=max(out.width, 160))
    return out


def err_console() -> Console:
    """Return a rich console on stderr; into a file or pipe, lines are never folded.

    A log of a sweep is read by ``grep``: one message per line, whatever its length.
    """
    from rich.console import Console

    err = Console(stderr=True)
    if not err.is_terminal:
        err = Console(stderr=True, soft_wrap=True)
    return err


@contextmanager
def progress(*, transient: bool = False, disable: bool = False) -> Iterator[Progress]:
    """Yield a rich progress bar on stderr with rate and remaining time.

    The bar is off (``disable``) with ``--quiet`` and when stderr is not a terminal: a log or a
    pipe gets no bar lines.
    """
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    err = err_console()
    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=err,
        transient=transient,
        disable=disable or not err.is_terminal,
    ) as bar:
        yield bar
