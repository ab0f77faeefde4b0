"""Name → implementation registries with lazy built-ins and entry-point plugins.

Built-ins whose module imports heavy dependencies register as ``"module:attr"`` strings and are
imported on first :meth:`Registry.get`. Third parties add entries through the entry-point group
given at construction (e.g. ``nrtool.emulators``). Unknown names raise
:class:`~nrtool.errors.UnknownPluginError` with close matches.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Generic, TypeVar

from nrtool.errors import UnknownPluginError

__all__ = ["Registry"]

T = TypeVar("T")


class Registry(Generic[T]):
    """A registry of named implementations.

    Args:
        kind: what is registered, used in error messages ("emulation method").
        group: entry-point group for third-party plugins, or None.
        normalize: map user spellings to keys (default: lower-case).
    """

    def __init__(self, kind: str, group: str | None = None) -> None:
        self.kind = kind
        self.group = group
        self._items: dict[str, T] = {}
        self._lazy: dict[str, str] = {}
        self._origin: dict[str, str] = {}
        self._eps_loaded = False

    @staticmethod
    def _key(name: str) -> str:
        return name.strip().lower()

    def register(self, name: str) -> Callable[[T], T]:
        """Decorate an implementation to register it under ``name``."""

        def deco(obj: T) -> T:
            self.add(name, obj)
            return obj

        return deco

    def add(self, name: str, obj: T, origin: str = "nrtool") -> None:
        """Register ``obj`` under ``name``; re-registering a name is an error."""
        key = self._key(name)
        if key in self._items or key in self._lazy:
            msg = f"{self.kind} {name!r} is already registered"
            raise ValueError(msg)
        self._items[key] = obj
        self._origin[key] = origin

    def register_lazy(self, name: str, target: str) -> None:
        """Register ``"package.module:attr"`` to be imported on first use."""
        key = self._key(name)
        if key in self._items or key in self._lazy:
            msg = f"{self.kind} {name!r} is already registered"
            raise ValueError(msg)
        self._lazy[key] = target
        self._origin[key] = f"nrtool ({target})"

    def _load_entry_points(self) -> None:
        if self._eps_loaded or self.group is None:
            return
        self._eps_loaded = True
        # importlib.metadata costs ~30 ms to import: only registries that are queried pay it.
        from importlib.metadata import entry_points

        for ep in entry_points(group=self.group):
            key = self._key(ep.name)
            if key not in self._items and key not in self._lazy:
                self._lazy[key] = ep.value
                self._origin[key] = f"entry point {ep.value}"

    def forget_entry_points(self) -> None:
        """Drop entry-point entries so the next query scans the installed distributions again.

        For tests and long-lived sessions that install a plugin after the first query; built-in
        entries are kept.
        """
        for key in [k for k, o in self._origin.items() if o.startswith("entry point ")]:
            self._items.pop(key, None)
            self._lazy.pop(key, None)
            del self._origin[key]
        self._eps_loaded = False

    def names(self) -> list[str]:
        """Return all registered names, sorted."""
        self._load_entry_points()
        return sorted({*self._items, *self._lazy})

    def origin(self, name: str) -> str:
        """Return where an entry came from."""
        self._load_entry_points()
        return self._origin[self._key(name)]

    def __contains__(self, name: object) -> bool:
        if not isinstance(name, str):
            return False
        key = self._key(name)
        # a built-in name answers without the entry-point scan (as in get())
        return key in self._items or key in self._lazy or key in self.names()

    def get(self, name: str) -> T:
        """Return the implementation named ``name``, importing it if lazy.

        Raises:
            UnknownPluginError: no such name; the message lists the known names and close matches.
        """
        key = self._key(name)
        if key in self._items:
            return self._items[key]
        # A built-in wins over an entry point of the same name (_load_entry_points skips those),
        # so the entry points (~60 ms to scan every installed distribution) are read only for a
        # name nrtool does not know itself.
        if key not in self._lazy:
            self._load_entry_points()
        target = self._lazy.get(key)
        if target is None:
            raise UnknownPluginError(self.kind, name, self.names())
        module, _, attr = target.partition(":")
        obj: T = getattr(importlib.import_module(module), attr)
        self._items[key] = obj
        del self._lazy[key]
        return obj
