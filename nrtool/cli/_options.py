"""Shared option types and console helpers of the CLI."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

if TYPE_CHECKING:
    from rich.console import Console
    from rich.progress import Progress

__all__ = [
    "JsonOpt",
    "OutOpt",
    "SeedOpt",
    "SetOpt",
    "StartOpt",
    "StopOpt",
    "console",
    "err_console",
    "progress",
]

SetOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        help="Override a config value, dotted KEY=VALUE (repeatable), e.g. --set theta=30.",
        show_default=False,
    ),
]
SeedOpt = Annotated[int, typer.Option("--seed", help="Root seed; one seed gives identical output.")]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print machine-readable JSON.")]
StartOpt = Annotated[
    float | None,
    typer.Option("--start", help="Start, seconds from the first frame.", show_default=False),
]
StopOpt = Annotated[
    float | None,
    typer.Option(
        "--stop", help="Stop (exclusive), seconds from the first frame.", show_default=False
    ),
]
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
    """Return a rich console on stderr."""
    from rich.console import Console

    return Console(stderr=True)


@contextmanager
def progress(*, transient: bool = False, disable: bool = False) -> Iterator[Progress]:
    """Yield a rich progress bar on stderr with rate and remaining time."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=err_console(),
        transient=transient,
        disable=disable,
    ) as bar:
        yield bar
