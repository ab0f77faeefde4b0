"""The ``nrtool`` command line (typer).

Every command parses its options, calls one importable library function and renders the result.
Heavy dependencies are imported inside command bodies, so ``nrtool --help`` stays fast: building
the app imports typer and nrtool's option modules only (no numpy, pydantic, numba, torch…;
``tests/unit/cli/test_startup_imports.py`` checks it). :func:`main` builds the click command of
the one command named on the command line (:func:`app_for`), not of all of them. The error
boundary in :func:`main` turns :class:`~nrtool.errors.NrtoolError` into one red line on stderr and
exit code 1 (``--debug`` shows the traceback); usage errors keep typer's exit code 2. Warnings
(reader repairs and the like) are shown as one line ``warning: FILE: what happened`` instead of
Python's ``path.py:LINE: Category: …`` and the source line (``--debug`` keeps Python's form).
"""

from __future__ import annotations

import contextlib
import copy
import sys
import warnings
from dataclasses import dataclass
from typing import IO, Annotated

import typer

from nrtool import __version__
from nrtool.cli import bench, compare, emulate, ingest, report, run, sim, snn, tune
from nrtool.cli._options import print_error
from nrtool.errors import NrtoolError

__all__ = ["app", "app_for", "main"]

app = typer.Typer(
    name="nrtool",
    help=(
        "Offline replay and analysis toolkit for neuromorphic obstacle avoidance: "
        "event emulation (M0–M5, DVS), spiking network, potential field, closed-loop replay."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)


@dataclass
class _Session:
    debug: bool = False


_session = _Session()


def _version(value: bool) -> None:
    if value:
        typer.echo(f"nrtool {__version__}")
        raise typer.Exit


@app.callback()
def _root(
    debug: Annotated[bool, typer.Option("--debug", help="Show full tracebacks on errors.")] = False,
    version: Annotated[
        bool,
        typer.Option("--version", callback=_version, is_eager=True, help="Print the version."),
    ] = False,
) -> None:
    """Neuromorphic obstacle-avoidance toolkit."""
    _session.debug = debug


def _register() -> None:
    # Each command group lives in its own module and adds itself here.
    for mod in (emulate, compare, ingest, snn, sim, run, tune, report, bench):
        mod.register(app)


_register()


def _command_name(info: typer.models.CommandInfo) -> str | None:
    if info.name is not None:
        return info.name
    callback = info.callback
    return None if callback is None else typer.main.get_command_name(callback.__name__)


def app_for(args: list[str]) -> typer.Typer:
    """The app that runs ``args``: nrtool's, holding only the command ``args`` start with.

    Typer turns every registered command into a click command (and builds its parameters) each
    time the app runs: ~30 ms for nrtool's commands, of which the one invoked needs one. The
    returned copy keeps the root callback (``--debug``, ``--version``) and the settings, so
    usage lines, help texts and errors are those of the full app. Arguments that do not start
    with a command name (``--help``, a root option, a typo that needs suggestions, none) get
    the full app.
    """
    if not args or args[0].startswith("-"):
        return app
    name = args[0]
    commands = [c for c in app.registered_commands if _command_name(c) == name]
    groups = [g for g in app.registered_groups if g.name == name]
    if not commands and not groups:
        return app
    sub = copy.copy(app)  # shares the settings and the callback; only the lists are replaced
    sub.registered_commands = commands
    sub.registered_groups = groups
    return sub


def format_warning(message: Warning | str, category: type[Warning]) -> str:
    """One line for a warning: ``warning: FILE: what happened``.

    nrtool's own warnings (``ReaderWarning`` …) already start with the file they concern; any
    other category is named, since its text alone may not say where it comes from.
    """
    text = " ".join(str(message).split())
    if not category.__module__.startswith("nrtool"):
        text = f"{category.__name__}: {text}"
    return f"warning: {text}"


def _show_warning(
    message: Warning | str,
    category: type[Warning],
    filename: str,  # warnings.showwarning's signature
    lineno: int,
    file: IO[str] | None = None,
    line: str | None = None,
) -> None:
    out = sys.stderr if file is None else file
    with contextlib.suppress(OSError):  # stderr closed (its reader went away): nothing to tell
        out.write(format_warning(message, category) + "\n")


def _os_error_line(err: OSError | MemoryError) -> str:
    """One line for an OS error that no nrtool layer caught: the file first where it is known."""
    if isinstance(err, OSError) and err.filename is not None:
        return f"{err.filename}: {err.strerror or err}"
    if isinstance(err, MemoryError):
        return f"out of memory{': ' + str(err) if str(err) else ''}"
    return f"{type(err).__name__}: {err}"


def main(argv: list[str] | None = None, *, root: typer.Typer | None = None) -> None:
    """Run the CLI with the error boundary (entry point of the ``nrtool`` script).

    Args:
        argv: arguments without the program name (default: ``sys.argv[1:]``).
        root: the typer app to run (default: nrtool's; tests pass their own).
    """
    args = sys.argv[1:] if argv is None else argv
    debug = "--debug" in args
    try:
        with warnings.catch_warnings():
            if not debug:
                warnings.showwarning = _show_warning
            (root or app_for(args))(args=args, prog_name="nrtool")
    except NrtoolError as err:
        if debug:
            raise
        print_error(str(err))
        sys.exit(1)
    except (OSError, MemoryError) as err:
        if debug:
            raise
        print_error(_os_error_line(err))
        sys.exit(1)
    except KeyboardInterrupt:
        print_error("interrupted")
        sys.exit(130)
