"""Execution engines for independent runs: in-process, a local process pool, or Ray.

Every run is a pure function of its task (its seed included), so the results do not depend on
the engine, the number of workers or the order in which runs finish.

* ``local`` with ``jobs = 1`` runs the tasks one after the other in this process;
* ``local`` with ``jobs > 1`` uses a :class:`concurrent.futures.ProcessPoolExecutor` with the
  ``spawn`` start method (``fork`` after numba/OpenCV threads have started can deadlock);
* ``ray`` submits one remote task per run to a Ray cluster (``ray.init()`` connects to the one
  given by ``RAY_ADDRESS`` or starts a local one); Ray is the optional ``distributed`` extra and
  is imported only here, only when asked for.

Results are yielded as they complete.

Pool workers die with the process that started them, however it ends (SIGKILL included), so a
killed sweep leaves no orphans (issue 9): on Linux each worker asks the kernel for SIGKILL when
its parent dies (``prctl(PR_SET_PDEATHSIG)``), elsewhere a daemon thread polls
``os.getppid()`` and exits the worker when it changes. The ``multiprocessing`` resource tracker
needs nothing of its own: it exits when the last holder of its pipe (the parent and the
workers) is gone.
"""

from __future__ import annotations

import os
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from typing import Any, Literal, TypeVar

from nrtool.errors import ConfigError, MissingDependencyError

__all__ = ["ENGINES", "check_engine", "execute", "ray_available", "worker_init"]

T = TypeVar("T")
R = TypeVar("R")
Engine = Literal["local", "ray"]
ENGINES: tuple[str, ...] = ("local", "ray")
#: prctl option: signal delivered to this process when its parent dies (linux/prctl.h)
_PR_SET_PDEATHSIG = 1
#: seconds between two parent checks of the fallback watchdog
WATCHDOG_PERIOD_S = 0.5


def _set_parent_death_signal() -> bool:
    """Ask the Linux kernel to SIGKILL this process when its parent dies; False elsewhere."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes
    import ctypes.util
    import signal

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return int(libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent: int, period_s: float) -> None:
    import time

    while os.getppid() == parent:
        time.sleep(period_s)
    os._exit(1)  # the parent is gone: exit now, without cleanup that could block


def worker_init(parent: int) -> None:
    """Initializer of every pool worker: die with ``parent`` (module docstring).

    Args:
        parent: pid of the process that owns the pool.
    """
    if not _set_parent_death_signal():
        threading.Thread(
            target=_watch_parent, args=(parent, WATCHDOG_PERIOD_S), name="nrtool-parent-watch",
            daemon=True,
        ).start()  # fmt: skip
    # the parent may have died before prctl took effect: the signal would never come
    if os.getppid() != parent:
        os._exit(1)


def ray_available() -> bool:
    """Whether the ``distributed`` extra (Ray) can be imported."""
    import importlib.util

    return importlib.util.find_spec("ray") is not None


def check_engine(engine: str, jobs: int) -> None:
    """Validate the engine name and worker count before anything runs.

    Raises:
        ConfigError: unknown engine or ``jobs < 1``.
        MissingDependencyError: ``ray`` without the ``distributed`` extra.
    """
    if engine not in ENGINES:
        msg = f"--engine {engine!r}: expected one of {', '.join(ENGINES)}"
        raise ConfigError(msg)
    if jobs < 1:
        msg = f"--jobs {jobs}: need at least 1"
        raise ConfigError(msg)
    if engine == "ray" and not ray_available():
        raise MissingDependencyError("ray", extra="distributed")  # noqa: EM101


def execute(
    fn: Callable[[T], R],
    tasks: Sequence[T],
    *,
    jobs: int = 1,
    engine: str = "local",
) -> Iterator[R]:
    """Run ``fn`` over ``tasks`` and yield the results as they complete.

    Args:
        fn: a module-level (picklable) function; it should catch its own errors and return
            them as results, so one failing task does not stop the others.
        tasks: picklable task descriptions.
        jobs: worker processes (``local``) or concurrent tasks (``ray``).
        engine: ``local`` or ``ray``.

    Raises:
        ConfigError: bad engine or jobs.
        MissingDependencyError: ``ray`` is not installed.
    """
    check_engine(engine, jobs)
    if not tasks:
        return
    if engine == "ray":
        yield from _ray(fn, tasks, jobs)
        return
    if jobs == 1 or len(tasks) == 1:
        for task in tasks:
            yield fn(task)
        return
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait

    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(
        max_workers=min(jobs, len(tasks)), mp_context=ctx, initializer=worker_init,
        initargs=(os.getpid(),),
    ) as pool:  # fmt: skip
        pending: set[Future[R]] = {pool.submit(fn, t) for t in tasks}
        try:
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    yield fut.result()
        except BaseException:
            for fut in pending:
                fut.cancel()
            raise


def _ray(fn: Callable[[T], R], tasks: Sequence[T], jobs: int) -> Iterator[R]:
    try:
        import ray
    except ImportError:
        raise MissingDependencyError("ray", extra="distributed") from None  # noqa: EM101
    if not ray.is_initialized():
        ray.init(ignore_reinit_error=True, log_to_driver=False)
    remote: Any = ray.remote(fn)
    queue = list(tasks)
    running: list[Any] = []
    try:
        while queue or running:
            while queue and len(running) < jobs:
                running.append(remote.remote(queue.pop(0)))
            done, running = ray.wait(running, num_returns=1)
            for ref in done:
                yield ray.get(ref)
    except BaseException:
        for ref in running:
            ray.cancel(ref, force=True)
        raise
