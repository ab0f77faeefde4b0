"""The nrtool error tree.

Every class here marks a problem a *user* can fix: bad data, a bad option or recipe, a missing
optional dependency. Programmer errors stay built-in ``ValueError``/``TypeError``. The CLI maps
:class:`NrtoolError` to a one-line message and exit code 1 (``--debug`` shows the traceback).
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable

__all__ = [
    "ConfigError",
    "EmulationError",
    "MissingDependencyError",
    "NrtoolError",
    "ReaderError",
    "RecipeError",
    "SimError",
    "SnnError",
    "UnknownPluginError",
    "WriterError",
]


class NrtoolError(Exception):
    """Root of every error a user can act on."""


class ReaderError(NrtoolError):
    """A recording cannot be read: wrong format, truncated or corrupt data."""


class WriterError(NrtoolError):
    """An output cannot be written."""


class EmulationError(NrtoolError):
    """Event emulation was asked something impossible (e.g. M5 with θ < 4)."""


class SnnError(NrtoolError):
    """The spiking network or its decoder cannot run with the given input or configuration."""


class ConfigError(NrtoolError):
    """A configuration value, option or override is invalid."""


class RecipeError(ConfigError):
    """A recipe file is invalid."""


class SimError(NrtoolError):
    """The simulator cannot build or run a scenario."""


class UnknownPluginError(NrtoolError, LookupError):
    """A registry has no entry of that name.

    Derives from ``LookupError`` and not ``KeyError``, whose ``str()`` quotes the message.
    """

    def __init__(self, kind: str, name: str, known: Iterable[str]) -> None:
        self.kind = kind
        self.name = name
        self.known = sorted(known)
        close = difflib.get_close_matches(name, self.known, n=3, cutoff=0.5)
        hint = f" Did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
        msg = f"unknown {kind} {name!r}; known: {', '.join(self.known)}.{hint}"
        super().__init__(msg)


class MissingDependencyError(NrtoolError, ImportError):
    """A dependency failed to import; renders an install hint."""

    def __init__(self, module: str, extra: str | None = None) -> None:
        self.module = module
        self.extra = extra
        if extra:
            msg = f"{module!r} is not installed; run: pip install 'nrtool[{extra}]'"
        else:
            msg = f"{module!r} failed to import; reinstall nrtool (pip install -e .)"
        super().__init__(msg)
