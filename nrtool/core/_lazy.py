"""Lazy re-exports (PEP 562): a package names what it offers without importing it.

``nrtool``, :mod:`nrtool.core` and :mod:`nrtool.io` re-export classes whose modules import numpy
or pydantic; importing them eagerly made ``nrtool --help`` pay ~0.3 s for libraries it never
uses. With :func:`lazy_exports`, ``package.Name`` imports the defining module on first access.
The package keeps the real imports under ``if TYPE_CHECKING:`` and installs the hooks under
``if not TYPE_CHECKING:``, so type checkers see exactly the exported names (a module-level
``__getattr__`` visible to mypy would make every misspelt name ``Any``).
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["lazy_exports"]


def lazy_exports(
    package: str, names: Mapping[str, str]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """Return the module ``__getattr__`` and ``__dir__`` of ``package``.

    Args:
        package: the package's ``__name__``.
        names: exported name → absolute name of the module that defines it.
    """

    def getattr_(name: str) -> Any:
        module = names.get(name)
        if module is None:
            msg = f"module {package!r} has no attribute {name!r}"
            raise AttributeError(msg)
        value = getattr(importlib.import_module(module), name)
        setattr(sys.modules[package], name, value)  # later accesses skip __getattr__
        return value

    def dir_() -> list[str]:
        return sorted({*vars(sys.modules[package]), *names})

    return getattr_, dir_
