"""Closed choices (Enums) and registry-backed names of the CLI, checked while options are parsed.

Two kinds of choice:

- **Closed sets** (``--resize``, ``--calibrate``, ``--engine``, ``report table --format``…) are
  ``StrEnum`` types: ``--help`` lists them and a bad value is click's usage error (exit 2).
- **Registry names** (emulation methods, readers, feedback modes, decoders, SNN backends) may
  grow through entry-point plugins, so no static Enum can list them. Their options take a
  string checked by :func:`registry_choice` (a bad name is a one-line usage error, exit 2,
  naming every registered name); ``--help`` names the built-ins, kept here as tuples so that
  ``nrtool --help`` imports no registry (each registry module loads numpy or more).
  ``tests/unit/cli/test_choices.py`` checks the tuples and Enums against the library.
"""

from __future__ import annotations

import difflib
from collections.abc import Callable, Iterable
from enum import StrEnum
from typing import TYPE_CHECKING, Annotated, Any

import typer

from nrtool.cli._options import CliUsageError
from nrtool.emulate.registry import BUILTIN_EMULATORS
from nrtool.errors import NrtoolError, UnknownPluginError

if TYPE_CHECKING:
    from nrtool.core.registry import Registry

__all__ = [
    "DECODER_NAMES",
    "EMULATION_METHODS",
    "FEEDBACK_MODES",
    "READER_NAMES",
    "SNN_BACKENDS",
    "Calibrate",
    "Engine",
    "ReaderFormatOpt",
    "ResizeMode",
    "TableFormat",
    "TableKind",
    "decoder_registry",
    "emulator_registry",
    "feedback_registry",
    "reader_registry",
    "registry_choice",
    "registry_list",
    "snn_backend_registry",
]

#: built-in names of :data:`nrtool.emulate.EMULATORS`, from the registry's own table (a light
#: module: no numpy), so a new method is listed without a second edit here
EMULATION_METHODS = tuple(name for name, _ in BUILTIN_EMULATORS)
#: built-in names of :data:`nrtool.io.READERS`
READER_NAMES = (
    "hdf5", "hdf5-sequence", "video", "image-folder", "aedat2", "aedat3", "aedat4", "aedat4-dv",
    "ecd", "rosbag1", "rosbag2", "mcap", "prophesee-raw", "prophesee-dat",
)  # fmt: skip
#: built-in names of :data:`nrtool.experiments.trial.FEEDBACKS`
FEEDBACK_MODES = ("none", "snn", "raw-events", "random-events")
#: built-in names of :data:`nrtool.decode.DECODERS`
DECODER_NAMES = ("fst", "spike-count", "raw-events", "random-events")
#: built-in names of :data:`nrtool.snn.backends.BACKENDS` (``auto`` picks one, see SnnConfig)
SNN_BACKENDS = ("numba", "numpy", "torch")


class ResizeMode(StrEnum):
    """``emulate --resize``: the rule of :data:`nrtool.transforms.event_image.RESIZE_MODES`."""

    max = "max"
    nearest = "nearest"
    linear_label = "linear_label"


class Calibrate(StrEnum):
    """``compare-methods --calibrate`` (:data:`nrtool.experiments.calibration.CALIBRATE_MODES`)."""

    none = "none"
    rate = "rate"
    active = "active"


class Engine(StrEnum):
    """``run --engine`` (:data:`nrtool.experiments.parallel.ENGINES`)."""

    local = "local"
    ray = "ray"


class TableFormat(StrEnum):
    """``report table --format`` (:data:`nrtool.reporting.tables.FORMATS`)."""

    md = "md"
    csv = "csv"
    latex = "latex"


class TableKind(StrEnum):
    """``report table --table``: which tables to render."""

    auto = "auto"
    trials = "trials"
    compute = "compute"
    summary = "summary"


# The registries live in modules that import numpy (or more); the loaders below run only when
# an option is given, i.e. when the command needs that module anyway.
def emulator_registry() -> Registry[Any]:
    """:data:`nrtool.emulate.EMULATORS`."""
    from nrtool.emulate import EMULATORS

    return EMULATORS


def reader_registry() -> Registry[Any]:
    """:data:`nrtool.io.READERS`."""
    from nrtool.io import READERS

    return READERS


def feedback_registry() -> Registry[Any]:
    """:data:`nrtool.experiments.trial.FEEDBACKS`."""
    from nrtool.experiments.trial import FEEDBACKS

    return FEEDBACKS


def decoder_registry() -> Registry[Any]:
    """:data:`nrtool.decode.DECODERS`."""
    from nrtool.decode import DECODERS

    return DECODERS


def snn_backend_registry() -> Registry[Any]:
    """:data:`nrtool.snn.backends.BACKENDS`."""
    from nrtool.snn.backends import BACKENDS

    return BACKENDS


def _check_name(
    option: str, value: str, load: Callable[[], Registry[Any]], extra: Iterable[str]
) -> None:
    if value.strip().lower() in extra:
        return
    reg = load()
    try:
        # get(), not `in`: a built-in is found without scanning every installed distribution
        reg.get(value)
    except UnknownPluginError as err:
        known = [*extra, *err.known]
        close = difflib.get_close_matches(value.strip().lower(), known, n=3, cutoff=0.5)
        hint = f"; did you mean {' or '.join(close)}?" if close else ""
        msg = f"{option} {value}: unknown {reg.kind}; expected one of {', '.join(known)}{hint}"
        raise CliUsageError(msg) from None
    except NrtoolError as err:  # a plugin whose module does not import
        msg = f"{option} {value}: {err}"
        raise CliUsageError(msg) from None


def registry_choice(
    option: str, load: Callable[[], Registry[Any]], *, extra: tuple[str, ...] = ()
) -> Callable[[str | None], str | None]:
    """Typer callback: the value names an entry of the registry ``load()`` returns.

    Args:
        option: the option, for the message (``--method``).
        load: returns the registry (imported only when the option is given).
        extra: names accepted besides the registry's (``auto``).

    Raises:
        CliUsageError: an unknown name; the message lists every registered name (plugins
            included) and close matches.
    """

    def check(value: str | None) -> str | None:
        if value is not None:
            _check_name(option, value, load, extra)
        return value

    return check


def registry_list(
    option: str, load: Callable[[], Registry[Any]]
) -> Callable[[str | None], str | None]:
    """Typer callback: a comma-separated list of registry names (``--methods m1,m4,dvs``)."""

    def check(value: str | None) -> str | None:
        if value is None:
            return None
        names = [v.strip() for v in value.split(",") if v.strip()]
        if not names:
            msg = f"{option} {value!r}: expected comma-separated names"
            raise CliUsageError(msg)
        for name in names:
            _check_name(option, name, load, ())
        return value

    return check


ReaderFormatOpt = Annotated[
    str | None,
    typer.Option(
        "--format",
        metavar="READER",
        help="Reader to open the recording with, skipping format detection: "
        f"{', '.join(READER_NAMES)} or a plugin's name.",
        show_default=False,
        callback=registry_choice("--format", reader_registry),
    ),
]
