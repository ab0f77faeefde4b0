"""One check of every command's input and output paths, run before any work.

The rule (issue 9): an output that is, resolves to (symlinks) or is a hard link of an input or of
another output, an output inside an input folder, and an output folder that holds an input are
refused with one line naming both paths (:class:`~nrtool.cli._options.CliUsageError`, exit 2).
An input that is neither a regular file nor a folder (a FIFO, a device, a socket) is refused the
same way: reading it would block or never end. An existing output is an error (exit 1) unless
``--force`` is given; the writers then replace it only once the new file is complete (temporary
name + rename), so a failed run leaves the old one intact.
"""

from __future__ import annotations

import fnmatch
import stat
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

from nrtool.cli._options import CliUsageError
from nrtool.errors import WriterError

__all__ = ["Out", "check_paths"]


@dataclass(frozen=True, slots=True)
class Out:
    """One output of a command.

    Attributes:
        option: the option that names it (``-o``, ``--preview``…), for messages.
        path: the path given, or None when the option is unused.
        folder: the command writes files *into* this folder (``--images``, ``--plot``).
        names: for a folder, glob patterns of the files written into it; an existing match needs
            ``--force``, and another output of that name inside it is a conflict. Empty: the
            whole folder belongs to the command (its own overwrite rule applies).
    """

    option: str
    path: Path | None
    folder: bool = False
    names: tuple[str, ...] = ()


def _kind(mode: int) -> str:
    from nrtool.io.sniff import non_regular_kind

    return non_regular_kind(mode) or "not a regular file"


def _same(a: Path, b: Path) -> bool:
    """Same file: equal once resolved (symlinks), or one inode (hard links, bind mounts)."""
    if a.resolve() == b.resolve():
        return True
    try:
        return a.samefile(b)
    except OSError:  # one of them does not exist yet: it cannot be a link of the other
        return False


def _inside(child: Path, folder: Path) -> bool:
    """``child`` lies strictly below ``folder`` (after resolving both)."""
    c, f = child.resolve(), folder.resolve()
    if c != f and c.is_relative_to(f):
        return True
    # A folder reached through another mount or link: compare each ancestor's inode.
    if not folder.is_dir():
        return False
    return any(_same(parent, folder) for parent in c.parents)


def _matches(name: str, patterns: Iterable[str]) -> bool:
    return any(fnmatch.fnmatchcase(name, pat) for pat in patterns)


def check_paths(
    inputs: Mapping[str, Path | None],
    outputs: Iterable[Out],
    *,
    force: bool | None = False,
) -> None:
    """Refuse, before any work, paths that would destroy an input or another output.

    Args:
        inputs: option (``INPUT``, ``--reference``…) → path read by the command (None: unused).
        outputs: the outputs the command writes.
        force: ``--force``; None when the command has its own documented overwrite rule (its
            outputs are not checked for existence here).

    Raises:
        CliUsageError: an input that is not a regular file or folder; an output that is an
            input, lies in an input folder, holds an input, or collides with another output.
        WriterError: an existing output without ``force``.
    """
    ins = [(opt, p) for opt, p in inputs.items() if p is not None]
    outs = [o for o in outputs if o.path is not None]
    for opt, p in ins:
        try:
            mode = p.stat().st_mode
        except OSError:
            continue  # missing or unreadable: the reader names it (exit 1)
        if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
            msg = f"{opt} {p}: is {_kind(mode)}, expected a regular file or a folder"
            raise CliUsageError(msg)
    for o in outs:
        assert o.path is not None
        for opt, p in ins:
            if _same(o.path, p):
                msg = f"{o.option} {o.path}: is the input {opt} {p}; choose another output path"
                raise CliUsageError(msg)
            if p.is_dir() and _inside(o.path, p):
                msg = f"{o.option} {o.path}: is inside the input folder {opt} {p}"
                raise CliUsageError(msg)
            if o.folder and _inside(p, o.path):
                msg = f"{o.option} {o.path}: the output folder holds the input {opt} {p}"
                raise CliUsageError(msg)
        for other in outs:
            if other is o:
                continue
            assert other.path is not None
            if _same(o.path, other.path):
                msg = f"{o.option} {o.path}: is also the {other.option} output {other.path}"
                raise CliUsageError(msg)
            if (
                o.folder
                and not other.folder
                and _same(other.path.parent, o.path)
                and (not o.names or _matches(other.path.name, o.names))
            ):
                msg = f"{other.option} {other.path}: is a file the {o.option} folder {o.path} gets"
                raise CliUsageError(msg)
    for o in outs:
        _check_existing(o, force)


def _check_existing(o: Out, force: bool | None) -> None:
    assert o.path is not None
    p = o.path
    try:
        mode = p.stat().st_mode
    except OSError:
        return  # does not exist (yet)
    if o.folder:
        if not stat.S_ISDIR(mode):
            msg = f"{o.option} {p}: exists and is not a folder"
            raise CliUsageError(msg)
        if force is False and o.names:
            hits = sorted(q.name for q in p.iterdir() if _matches(q.name, o.names))
            if hits:
                shown = ", ".join(hits[:3]) + (
                    f" and {len(hits) - 3} more" if len(hits) > 3 else ""
                )
                msg = f"{o.option} {p}: {shown} already exist; use --force to replace them"
                raise WriterError(msg)
        return
    if not stat.S_ISREG(mode):
        # Renaming a finished temporary file over a device or a folder would destroy it.
        msg = f"{o.option} {p}: is {'a folder' if stat.S_ISDIR(mode) else _kind(mode)}, not a file"
        raise CliUsageError(msg)
    if force is False:
        msg = f"{o.option} {p}: already exists; use --force to replace it"
        raise WriterError(msg)
