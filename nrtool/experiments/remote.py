"""Runs on workers that share no filesystem with the driver (engine ``ray``).

The remote task (:func:`execute_run_remote`) runs into a private scratch directory of its worker
(``$TMPDIR/nrtool-ray/<pid>-…``, removed when the task ends; one left by a killed worker is
removed by the next task on that node) and returns the run's files (relative path → bytes) with
its outcome. The driver writes them into the run directory (:func:`commit_remote_run`): each
file under a temporary name and renamed, ``metrics.json`` last, so a driver killed half-way
leaves an unfinished run that the next ``nrtool run`` does again. Inputs are not shipped: the
files a recipe reads must exist at the same paths on every node.
"""

from __future__ import annotations

import os
import platform
import shutil
import tempfile
from dataclasses import dataclass, replace
from operator import methodcaller
from pathlib import Path, PurePosixPath

from nrtool.core.atomic import partial_owner, pid_alive, remove_stale_partials, write_atomic
from nrtool.core.documents import METRICS
from nrtool.errors import WriterError
from nrtool.experiments.run_task import RunOutcome, RunTask, execute_run

__all__ = [
    "SCRATCH",
    "RemoteRun",
    "commit_remote_run",
    "execute_run_remote",
    "remove_dead_scratch",
]

#: folder under the worker's temporary directory that holds the scratch run directories
SCRATCH = "nrtool-ray"


@dataclass(frozen=True, slots=True)
class RemoteRun:
    """One run done on a worker that need not share a filesystem with the driver.

    Attributes:
        outcome: the run's outcome; its ``run_dir`` is the worker's (removed) scratch directory.
        files: every file the run wrote: POSIX path relative to the run directory → content.
        host: the worker's host name.
        pid: the worker's process id.
    """

    outcome: RunOutcome
    files: dict[str, bytes]
    host: str
    pid: int


def remove_dead_scratch(root: Path) -> None:
    """Remove the scratch directories (``<pid>-…``) of worker processes that are gone.

    A task that runs now is never in one of those: its process is alive. This process's own
    pid counts as gone: a worker runs one task at a time, so a directory with its pid was left
    by an earlier process that had the same pid.
    """
    try:
        entries = list(root.iterdir())
    except OSError:
        return
    for p in entries:
        pid = p.name.split("-", 1)[0]
        if pid.isdigit() and not pid_alive(int(pid), this_process=False):
            shutil.rmtree(p, ignore_errors=True)  # another user's: not ours to remove


def execute_run_remote(task: RunTask) -> RemoteRun:
    """Run one task in a private scratch directory and return its files (the Ray worker function).

    The run is :func:`~nrtool.experiments.run_task.execute_run` itself, so its files are those
    of the local engine; the scratch directory is removed before returning. The files are held
    in memory: a run's outputs (``trajectory.h5``, ``events.h5`` …) must fit in the worker's
    memory and Ray's object store.

    Raises:
        WriterError: the scratch directory cannot be created.
    """
    root = Path(tempfile.gettempdir()) / SCRATCH
    try:
        root.mkdir(parents=True, exist_ok=True)
        remove_dead_scratch(root)
        scratch = Path(tempfile.mkdtemp(prefix=f"{os.getpid()}-", dir=root))
    except OSError as err:
        msg = (
            f"{root}: cannot create a scratch directory on {platform.node()}: {err.strerror or err}"
        )
        raise WriterError(msg) from err
    try:
        run_dir = scratch / Path(task.run_dir).name  # the same name: outputs may show it
        outcome = execute_run(replace(task, run_dir=str(run_dir)))
        files = {
            p.relative_to(run_dir).as_posix(): p.read_bytes()
            for p in sorted(run_dir.rglob("*"))
            if p.is_file() and not p.is_symlink() and partial_owner(p.name) is None
        }
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return RemoteRun(outcome, files, platform.node(), os.getpid())


def commit_remote_run(result: RemoteRun, run_dir: Path) -> RunOutcome:
    """Write a remote run's files into its run directory; ``metrics.json`` last.

    Each file goes to a temporary name and is renamed (:func:`nrtool.core.atomic.write_atomic`);
    an earlier ``metrics.json`` (a forced rerun) is removed first, so the run counts as finished
    only once all its new files are in place.

    Args:
        result: what :func:`execute_run_remote` returned.
        run_dir: the run's directory on this machine.

    Returns:
        The outcome, with ``run_dir`` set to ``run_dir``.

    Raises:
        WriterError: a file cannot be written, or a path leaves the run directory.
    """
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        msg = f"{run_dir}: cannot create the run directory: {err.strerror or err}"
        raise WriterError(msg) from err
    (run_dir / METRICS).unlink(missing_ok=True)  # the marker goes first
    remove_stale_partials(run_dir)
    names = sorted(result.files, key=lambda k: (k == METRICS, k))  # metrics.json last
    for rel in names:
        parts = PurePosixPath(rel).parts
        if not parts or PurePosixPath(rel).is_absolute() or ".." in parts:
            msg = f"{run_dir}: a worker sent a file outside the run directory: {rel!r}"
            raise WriterError(msg)
        write_atomic(run_dir.joinpath(*parts), methodcaller("write", result.files[rel]))
    return replace(result.outcome, run_dir=str(run_dir))
