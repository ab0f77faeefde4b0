"""rosbags typestores: built-in types, definitions stored in files, layout and stamp queries.

``formats.md`` §5–§7. **Stored definitions first**: a message type is decoded with a fast path
only when the definition stored in the file (ROS1 connection record, MCAP schema: ``ros1msg``,
``ros2msg`` or ``ros2idl``) has exactly the field layout of the built-in one
(:func:`layout_matches`); any other layout (e.g. the pre-2015 ``dvs_msgs/Event`` with
``uint64 time``) goes through rosbags' generic deserialiser built from that stored definition.

rosbags is imported on first use, not with this module.
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING, Any

from nrtool.io.ros.msgtypes import BUILTIN_MSGDEFS, normalize_msgtype, reference_msgtype

if TYPE_CHECKING:
    from rosbags.interfaces.typing import Typesdict
    from rosbags.typesys.store import Typestore

__all__ = [
    "HEADER_TYPE",
    "TIME_TYPE",
    "add_builtin_types",
    "builtin_typestore",
    "header_first",
    "layout_matches",
    "new_typestore",
    "register_schema",
    "stamp_path",
    "time_ns",
]

HEADER_TYPE = "std_msgs/msg/Header"
TIME_TYPE = "builtin_interfaces/msg/Time"

_REFERENCE: Typestore | None = None
_PARSED: Typesdict | None = None


def new_typestore(*, builtins: bool = True) -> Typestore:
    """A fresh rosbags typestore with ROS2 Humble's types (and the built-in event types).

    Each reader gets its own store, since readers register the definitions stored in a file.
    """
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    if builtins:
        add_builtin_types(ts)
    return ts


def add_builtin_types(ts: Typestore) -> None:
    """Register the built-in event message types that ``ts`` does not define yet."""
    global _PARSED
    if _PARSED is None:
        from rosbags.typesys import get_types_from_msg

        parsed: Typesdict = {}
        for name, text in BUILTIN_MSGDEFS.items():
            parsed.update(get_types_from_msg(text, name))
        _PARSED = parsed
    ts.register({k: v for k, v in _PARSED.items() if k not in ts.fielddefs})


def builtin_typestore() -> Typestore:
    """The reference store (Humble + built-in event types); compare layouts, never register."""
    global _REFERENCE
    if _REFERENCE is None:
        _REFERENCE = new_typestore()
    return _REFERENCE


_IDL_ANNOTATION = re.compile(r'@verbatim\s*\((?:[^()"]|"(?:[^"\\]|\\.)*")*\)')


def register_schema(typestore: Typestore, name: str, encoding: str, text: str) -> bool:
    """Register a stored definition (``ros1msg``, ``ros2msg`` or ``ros2idl``) on a typestore.

    ``ros2idl`` schemas (as written by rosbag2's MCAP storage) are concatenations of IDL files
    with ``@verbatim`` comment annotations and ``#include`` lines that rosbags 0.11 cannot
    parse; they are split at the ``====`` separators and stripped of those first.

    Returns:
        True when the definition was parsed and registered.
    """
    from rosbags.typesys import TypesysError, get_types_from_idl, get_types_from_msg

    try:
        if encoding in ("ros2msg", "ros1msg", "msg", ""):
            types = get_types_from_msg(text, normalize_msgtype(name))
        elif encoding == "ros2idl":
            types = {}
            for part in re.split(r"^=+\s*$", text, flags=re.MULTILINE):
                body = "\n".join(
                    ln for ln in part.strip().splitlines() if not ln.startswith("IDL:")
                )
                body = _IDL_ANNOTATION.sub("", body)
                body = re.sub(r"^\s*#include.*$", "", body, flags=re.MULTILINE)
                body = re.sub(r"//.*$", "", body, flags=re.MULTILINE)
                if body.strip():
                    types.update(get_types_from_idl(body))
        else:
            return False
        # Never override types the store already has (Header, Time, …) with a file's copy.
        typestore.register({k: v for k, v in types.items() if k not in typestore.fielddefs})
    except (TypesysError, ValueError, KeyError, IndexError):
        return False
    return normalize_msgtype(name) in typestore.fielddefs


def _shape(ts: Typestore, name: str, depth: int = 0) -> Any:
    """Structural signature of a type: field names and base types, nested types expanded."""
    if name in (HEADER_TYPE, TIME_TYPE, "builtin_interfaces/msg/Duration"):
        return name.rsplit("/", 1)[-1]
    if depth > 4 or name not in ts.fielddefs:
        return None
    out = []
    for fname, (node, spec) in ts.fielddefs[name][1]:
        out.append((fname, _spec_shape(ts, int(node), spec, depth)))
    return tuple(out)


def _spec_shape(ts: Typestore, node: int, spec: Any, depth: int) -> Any:
    if node == 1:  # BASE
        return spec[0] if isinstance(spec, tuple) else spec
    if node == 2:  # NAME
        return _shape(ts, spec, depth + 1)
    inner, count = spec  # ARRAY (3) / SEQUENCE (4)
    return (
        "seq" if node == 4 else f"array{count}",
        _spec_shape(ts, int(inner[0]), inner[1], depth),
    )


def layout_matches(ts: Typestore | None, msgtype: str) -> bool:
    """True when ``ts``' definition of ``msgtype`` has the built-in (fast-path) layout."""
    if ts is None or msgtype not in ts.fielddefs:
        return True  # no stored definition: the built-in one is the only one there is
    mine = _shape(ts, msgtype)
    return mine is not None and mine == _shape(builtin_typestore(), reference_msgtype(msgtype))


def stamp_path(ts: Typestore | None, msgtype: str) -> str | None:
    """Where a message type keeps its time stamp, from its (stored) definition.

    Returns:
        ``"<field>.stamp"`` for a top-level ``std_msgs/Header``; ``"stamp"`` for a top-level
        ``builtin_interfaces/Time`` named ``stamp`` (ROS 2 ``rcl_interfaces/Log``);
        ``"<field>[].header.stamp"`` for a message that is one sequence of stamped messages
        (``tf/tfMessage``, ``tf2_msgs/TFMessage``); None when it has no stamp.
    """
    if ts is None or msgtype not in ts.fielddefs:
        return None
    fields: list[tuple[str, Any]] = ts.fielddefs[msgtype][1]
    for name, (node, spec) in fields:
        if int(node) == 2 and spec == HEADER_TYPE:
            return f"{name}.stamp"
    for name, (node, spec) in fields:
        if int(node) == 2 and spec == TIME_TYPE and name == "stamp":
            return "stamp"
    if len(fields) == 1:
        name, (node, spec) = fields[0]
        if int(node) == 4 and int(spec[0][0]) == 2:
            inner = ts.fielddefs.get(spec[0][1])
            if (
                inner
                and inner[1]
                and int(inner[1][0][1][0]) == 2
                and inner[1][0][1][1] == HEADER_TYPE
            ):
                return f"{name}[].header.stamp"
    return None


def header_first(ts: Typestore, msgtype: str, path: str) -> bool:
    """Whether ``path`` is the stamp of a ``std_msgs/Header`` that is ``msgtype``'s first field.

    Such a stamp is read straight from the serialised bytes (:meth:`ByteCursor.header`).
    """
    name, (node, spec) = ts.fielddefs[msgtype][1][0]
    return path == f"{name}.stamp" and int(node) == 2 and spec == HEADER_TYPE


def time_ns(stamp: Any) -> int:
    """Nanoseconds of a deserialised ``builtin_interfaces/Time`` (``sec`` and ``nanosec``)."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
