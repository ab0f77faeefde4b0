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
import shutil
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO

from nrtool.errors import WriterError

__all__ = [
    "atomic_dir",
    "atomic_path",
    "fsync_path",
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


def partial_name(path: str | Path, *, keep_suffix: bool = False) -> Path:
    """The temporary name of ``path`` for this process, beside it.

    Args:
        path: the final output path.
        keep_suffix: end the name in ``path``'s suffix (``.STEM.PID.partial.EXT``) for writers
            that choose the format by extension (OpenCV's ``VideoWriter``/``imwrite``,
            matplotlib's ``savefig``); otherwise ``.NAME.PID.partial``.
    """
    p = Path(path)
    if keep_suffix and p.suffix:
        return p.with_name(f".{p.stem}.{os.getpid()}.partial{p.suffix}")
    return p.with_name(f".{p.name}.{os.getpid()}.partial")


def fsync_path(path: Path) -> None:
    """Flush ``path`` (a file, or a folder's entries) to the disk; best effort on odd filesystems.

    Renaming a file whose data are still only in the page cache can leave, after a power loss,
    the final name pointing at an empty file; the fsync before the rename closes that window.
    """
    flags = os.O_RDONLY | (os.O_DIRECTORY if path.is_dir() else 0)
    try:
        fd = os.open(path, flags)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover - filesystems without fsync on folders
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str | Path, *, keep_suffix: bool = False) -> Iterator[Path]:
    """A temporary path to write ``path`` through; fsynced and renamed on a clean exit.

    For writers that want a file name rather than a file object (h5py, OpenCV, matplotlib,
    ``np.savez``). On an exception the partial is removed and an existing ``path`` is left
    untouched; an ``OSError`` becomes one line naming ``path``.

    Args:
        path: the final output path; its folder is created if needed.
        keep_suffix: see :func:`partial_name`.

    Yields:
        The temporary path (absent until the writer creates it).

    Raises:
        WriterError: the file cannot be written or renamed.
    """
    dest = Path(path)
    tmp = partial_name(dest, keep_suffix=keep_suffix)
    try:
        dest.parent.mkdir(parents=True, exist_ok=True)
        yield tmp
        fsync_path(tmp)
        tmp.replace(dest)
    except OSError as err:
        msg = f"{dest}: cannot write: {err.strerror or err}"
        raise WriterError(msg) from err
    finally:
        with contextlib.suppress(OSError):  # the folder may not exist (the error above says so)
            tmp.unlink(missing_ok=True)


@contextlib.contextmanager
def atomic_dir(path: str | Path) -> Iterator[Path]:
    """A temporary folder to fill; its files are moved into ``path`` on a clean exit.

    ``path`` is created if needed; files in it that the writer does not produce are kept (a
    folder a user made is never replaced wholesale). Each file is fsynced before its rename.

    Yields:
        The temporary folder ``.NAME.PID.partial`` beside ``path``.

    Raises:
        WriterError: the folder cannot be written.
    """
    dest = Path(path)
    tmp = partial_name(dest)
    try:
        dest.mkdir(parents=True, exist_ok=True)
        tmp.mkdir(exist_ok=True)
        yield tmp
        for q in sorted(tmp.iterdir()):
            fsync_path(q)
            q.replace(dest / q.name)
        fsync_path(dest)
    except OSError as err:
        msg = f"{dest}: cannot write: {err.strerror or err}"
        raise WriterError(msg) from err
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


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
    with atomic_path(path) as tmp, tmp.open("wb") as fh:
        write(fh)
    return Path(path)
