"""Temporary ("partial") files of nrtool's writers, and their cleanup after a kill.

Every writer puts its output under a hidden temporary name in the destination folder and renames
it when complete, so an interrupted write never leaves a file that looks finished and never
destroys an existing one. The temporary name carries the writer's pid (``.NAME.PID.partial``,
and the older ``.NAME.PID.tmp``, ``.NAME.PID.NS.tmp``, ``.STEM.PID.partial.EXT``,
``.NAME.tmp-PID``), which is how the next writer tells a partial left by a killed process from
one that a live process is still writing.
"""

from __future__ import annotations

import contextlib
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import IO

from nrtool.errors import WriterError

__all__ = [
    "partial_name",
    "partial_owner",
    "pid_alive",
    "remove_stale_partials",
    "remove_stale_partials_of",
    "write_atomic",
]

#: ``.NAME.PID.tmp``, ``.NAME.PID.NS.tmp``, ``.STEM.PID.tmp.png``, ``.NAME.PID.partial[.EXT]``
_PID_PARTIAL = re.compile(r"^\..+?\.(?P<pid>\d+)(?:\.\d+)?\.(?:tmp|partial)(?:\.[^.]+)?$")
#: ``.NAME.tmp-PID`` (written by nrtool before 0.2)
_PID_TMP_DASH = re.compile(r"^\..+\.tmp-(?P<pid>\d+)$")
#: hidden temporaries without a pid (``.NAME.tmp``, ``.NAME.partial``)
_NO_PID = re.compile(r"^\..+\.(?:tmp|partial)$")


def partial_name(path: str | Path) -> Path:
    """The temporary name of ``path`` for this process: ``.NAME.PID.partial`` beside it."""
    p = Path(path)
    return p.with_name(f".{p.name}.{os.getpid()}.partial")


def partial_owner(name: str) -> int | None:
    """The pid in the name of an nrtool partial file, ``0`` for a pid-less one, None otherwise.

    Args:
        name: a file name (no folder).
    """
    m = _PID_PARTIAL.match(name) or _PID_TMP_DASH.match(name)
    if m:
        return int(m.group("pid"))
    return 0 if _NO_PID.match(name) else None


def pid_alive(pid: int, *, this_process: bool = True) -> bool:
    """Whether process ``pid`` exists and is not a zombie.

    Args:
        pid: the process id (≤ 0: treated as alive, nothing to judge).
        this_process: what to answer for our own pid. A directory cleaned *before* this
            process writes into it passes False: a partial with our pid was then left by an
            earlier process that had the same pid.
    """
    if pid <= 0:
        return True
    if pid == os.getpid():
        return this_process
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # another user's process: alive, not ours to judge
    except OSError:
        return False
    try:  # a zombie is dead but still answers kill(0) until reaped
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True
    return stat[stat.rfind(")") + 2 : stat.rfind(")") + 3] != "Z"


def remove_stale_partials(directory: Path) -> list[Path]:
    """Remove the partial files of dead processes directly inside ``directory``.

    A partial whose pid is a live process (another writer still at work) is kept; a pid-less
    temporary is removed (callers own the directory: ``nrtool run`` holds its lock). Files that
    are not nrtool partials are never touched.

    Returns:
        The removed files.
    """
    removed: list[Path] = []
    try:
        entries = list(directory.iterdir())
    except OSError:
        return removed
    for p in entries:
        pid = partial_owner(p.name)
        if pid is None or (pid > 0 and pid_alive(pid, this_process=False)):
            continue
        try:
            if p.is_file() or p.is_symlink():
                p.unlink()
                removed.append(p)
        except OSError:
            continue  # vanished meanwhile, or not ours to remove
    return removed


def remove_stale_partials_of(path: str | Path) -> list[Path]:
    """Remove ``.NAME.PID.partial`` files of the output ``path`` whose process is gone.

    Only partials of this one output are considered, and only those carrying a pid that is no
    longer a live process (this process counts as alive: it may be writing one right now).

    Returns:
        The removed files.
    """
    p = Path(path)
    prefix, suffix = f".{p.name}.", ".partial"
    removed: list[Path] = []
    try:
        entries = list(p.parent.iterdir())
    except OSError:
        return removed
    for q in entries:
        name = q.name
        if not (name.startswith(prefix) and name.endswith(suffix)):
            continue
        pid_text = name[len(prefix) : len(name) - len(suffix)]
        if not pid_text.isdigit() or pid_alive(int(pid_text)):
            continue
        with contextlib.suppress(OSError):  # another process may have removed it first
            q.unlink()
            removed.append(q)
    return removed


def write_atomic(path: str | Path, write: Callable[[IO[bytes]], object]) -> Path:
    """Write ``path`` through ``write(binary file)`` under its partial name, then rename it.

    The folder is created if needed. A failure of any kind removes the partial and leaves an
    existing ``path`` untouched; an ``OSError`` (a full disk …) becomes one line naming ``path``.

    Raises:
        WriterError: the file cannot be written.
    """
    dest = Path(path)
    tmp = partial_name(dest)
    try:
        dest.parent.mkdir(parents=True, exist_ok=True)
        with tmp.open("wb") as fh:
            write(fh)
        tmp.replace(dest)
    except OSError as err:
        msg = f"{dest}: cannot write: {err.strerror or err}"
        raise WriterError(msg) from err
    finally:
        tmp.unlink(missing_ok=True)
    return dest
