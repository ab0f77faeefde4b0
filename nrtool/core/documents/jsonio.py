"""The one JSON helper of nrtool's result files: plain values, sorted keys, atomic writes.

Result documents hold numpy scalars and arrays next to Python values; :func:`json_text` turns
them into JSON text (numpy scalar → Python scalar, array → nested list, anything else unknown →
``str``). With ``finite=True`` NaN and ±inf become ``null`` (strict JSON, for the kinds whose
metrics may be undefined); otherwise they are written as ``NaN``/``Infinity`` as Python reads
them back. :func:`read_json` is the reading side: size limit, one-line errors naming the file.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from nrtool.core.atomic import write_atomic
from nrtool.errors import ReaderError

__all__ = ["MAX_JSON_BYTES", "finite_values", "json_text", "plain", "read_json", "write_json"]

#: larger result files are refused unread (nrtool writes a few kB)
MAX_JSON_BYTES = 64 * 1024**2


def plain(obj: object) -> object:
    """A numpy scalar as its Python value, a numpy array as nested lists; others unchanged.

    Duck-typed (``item``/``tolist``) so that this module never imports numpy.
    """
    if isinstance(obj, bool | int | float | str) or obj is None:
        return obj
    tolist = getattr(obj, "tolist", None)
    ndim = getattr(obj, "ndim", None)
    if callable(tolist) and isinstance(ndim, int) and ndim > 0:
        return tolist()
    item = getattr(obj, "item", None)
    if callable(item):
        return item()
    return obj


def _default(obj: object) -> object:
    """``json.dumps`` fallback: numpy values as Python values, anything else as ``str``."""
    value = plain(obj)
    return str(obj) if value is obj else value


def _finite(obj: object) -> object:
    obj = plain(obj)
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {str(k): _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj


def finite_values(table: Mapping[str, object]) -> dict[str, Any]:
    """``table`` with numpy values made plain and every NaN/±inf replaced by None (nested)."""
    return {str(k): _finite(v) for k, v in table.items()}


def json_text(obj: object, *, finite: bool = False) -> str:
    """``obj`` as indented JSON with sorted keys and a final newline.

    Args:
        obj: JSON-like data (numpy values allowed).
        finite: write NaN and ±inf as ``null`` instead of ``NaN``/``Infinity``.
    """
    data = _finite(obj) if finite else obj
    return json.dumps(data, indent=2, sort_keys=True, default=_default) + "\n"


def write_json(path: str | Path, obj: object, *, finite: bool = False) -> Path:
    """Write :func:`json_text` of ``obj`` to ``path`` (temporary name, fsync, rename).

    Raises:
        WriterError: the file cannot be written (a full disk …); names ``path``.
    """
    data = json_text(obj, finite=finite).encode()
    return write_atomic(path, lambda fh: fh.write(data))


def read_json(path: Path, *, max_bytes: int = MAX_JSON_BYTES) -> Any:
    """Parse the JSON file at ``path``.

    Raises:
        ReaderError: missing, larger than ``max_bytes``, not UTF-8 or not JSON (names ``path``).
    """
    try:
        size = path.stat().st_size
        if size > max_bytes:
            msg = f"{path}: {size} bytes, more than {max_bytes} for a run's JSON file"
            raise ReaderError(msg)
        return json.loads(path.read_bytes())
    except (OSError, ValueError, RecursionError) as err:  # ValueError: JSON and UTF-8 errors
        msg = f"{path}: cannot read JSON: {err}"
        raise ReaderError(msg) from err
