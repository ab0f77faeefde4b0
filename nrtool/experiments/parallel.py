"""Execution engines for independent runs: in-process, a local process pool, or Ray.

Every run is a pure function of its task (its seed included), so the results do not depend on
the engine, the number of workers or the order in which runs finish.

* ``local`` with ``jobs = 1`` runs the tasks one after the other in this process;
* ``local`` with ``jobs > 1`` uses a :class:`concurrent.futures.ProcessPoolExecutor` with the
  ``spawn`` start method (``fork`` after numba/OpenCV threads have started can deadlock);
* ``ray`` submits one remote task per run to a Ray cluster; Ray is the optional ``distributed``
  extra and is imported only here, only when asked for.

Results are yielded as they complete.

Ray (:func:`ray_session`): the cluster is the one at ``address`` (``HOST:PORT`` of a head node
started with ``ray start --head``, ``ray://HOST:PORT`` for Ray Client, which needs
``ray[client]``, or ``auto``), else the one named by ``RAY_ADDRESS``, else a local one that
``ray.init()`` starts for this run and stops afterwards. A ``HOST:PORT`` that nothing answers on
fails at once with one line (``ray.init`` itself would retry for minutes); so does a refused
connection (Ray's token authentication: the driver needs the cluster's token in
``~/.ray/auth_token`` or ``RAY_AUTH_TOKEN``). No ``runtime_env`` is shipped: every node imports
nrtool from its own environment, so nrtool (same version) must be installed on each node. A
task whose worker process dies (killed, out of memory, node lost) is resubmitted up to
:data:`RAY_MAX_RETRIES` times; a run is a pure function of its task, so a retry gives the
same result. Ray's own logging is kept off the driver's terminal (``log_to_driver=False``, log level
ERROR): the workers' logs stay in the cluster's session directory.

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
from contextlib import contextmanager
from typing import Any, Literal, TypeVar

from nrtool.errors import ConfigError, MissingDependencyError, NrtoolError

__all__ = [
    "ENGINES",
    "RAY_MAX_RETRIES",
    "check_engine",
    "execute",
    "ray_available",
    "ray_session",
    "worker_init",
]

T = TypeVar("T")
R = TypeVar("R")
Engine = Literal["local", "ray"]
ENGINES: tuple[str, ...] = ("local", "ray")
#: prctl option: signal delivered to this process when its parent dies (linux/prctl.h)
_PR_SET_PDEATHSIG = 1
#: seconds between two parent checks of the fallback watchdog
WATCHDOG_PERIOD_S = 0.5
#: resubmissions of a Ray task whose worker process died (the first try not counted)
RAY_MAX_RETRIES = 3
#: seconds to wait for a TCP answer from a Ray head node before giving up
RAY_CONNECT_TIMEOUT_S = 5.0
#: addresses that ``ray.init`` resolves itself (no HOST:PORT to check beforehand)
_RAY_KEYWORDS = ("auto", "local")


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


def check_engine(engine: str, jobs: int, address: str | None = None) -> None:
    """Validate the engine name, worker count and Ray address before anything runs.

    Nothing is contacted here (:func:`ray_session` does that).

    Args:
        engine: ``local`` or ``ray``.
        jobs: worker processes or concurrent tasks.
        address: the Ray cluster (``ray`` only), see :func:`ray_session`.

    Raises:
        ConfigError: unknown engine, ``jobs < 1``, an address without ``ray`` or a malformed one.
        MissingDependencyError: ``ray`` without the ``distributed`` extra.
    """
    if engine not in ENGINES:
        msg = f"--engine {engine!r}: expected one of {', '.join(ENGINES)}"
        raise ConfigError(msg)
    if jobs < 1:
        msg = f"--jobs {jobs}: need at least 1"
        raise ConfigError(msg)
    if address is not None and engine != "ray":
        msg = f"--address {address!r}: a Ray cluster address needs --engine ray"
        raise ConfigError(msg)
    if engine == "ray" and not ray_available():
        raise MissingDependencyError("ray", extra="distributed")  # noqa: EM101
    if address is not None:
        _parse_address(address, "--address")


def _parse_address(address: str, source: str) -> tuple[str, int] | None:
    """``(host, port)`` of ``HOST:PORT`` or ``ray://HOST:PORT``; None for ``auto``/``local``.

    Raises:
        ConfigError: anything else; names ``source`` (the option or variable).
    """
    text = address.strip()
    if text in _RAY_KEYWORDS:
        return None
    host, sep, port = text.removeprefix("ray://").rpartition(":")
    host = host.strip("[]")  # [::1]:6379
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        msg = (
            f"{source} {address!r}: expected HOST:PORT of a Ray head node (e.g. 10.0.0.5:6379), "
            "ray://HOST:PORT or auto"
        )
        raise ConfigError(msg)
    return host, int(port)


def execute(
    fn: Callable[[T], R],
    tasks: Sequence[T],
    *,
    jobs: int = 1,
    engine: str = "local",
    address: str | None = None,
) -> Iterator[R]:
    """Run ``fn`` over ``tasks`` and yield the results as they complete.

    Args:
        fn: a module-level (picklable) function; it should catch its own errors and return
            them as results, so one failing task does not stop the others. With ``ray`` it
            runs on another machine: what it writes stays there, so it returns what the driver
            needs (the runner ships a run's files back, :func:`~nrtool.experiments.runner.
            execute_run_remote`).
        tasks: picklable task descriptions.
        jobs: worker processes (``local``) or concurrent tasks (``ray``).
        engine: ``local`` or ``ray``.
        address: the Ray cluster (``ray`` only; :func:`ray_session`).

    Raises:
        ConfigError: bad engine, jobs or address; no Ray cluster at the address.
        MissingDependencyError: ``ray`` is not installed.
        NrtoolError: a Ray task was lost more often than :data:`RAY_MAX_RETRIES` allows.
    """
    check_engine(engine, jobs, address)
    if not tasks:
        return
    if engine == "ray":
        yield from _ray(fn, tasks, jobs, address)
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


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise MissingDependencyError("ray", extra="distributed") from None  # noqa: EM101
    return ray


def _check_reachable(address: str, source: str) -> None:
    """Fail fast when nothing listens at ``address`` (``ray.init`` would retry for minutes).

    Raises:
        ConfigError: malformed, unknown host, refused or timed out; names ``source``.
    """
    import socket

    hp = _parse_address(address, source)
    if hp is None:
        return
    try:
        socket.create_connection(hp, timeout=RAY_CONNECT_TIMEOUT_S).close()
    except OSError as err:
        why = err.strerror or str(err) or type(err).__name__
        msg = (
            f"{source} {address}: no Ray cluster answers there ({why}); start one with "
            "`ray start --head` on the head node or check HOST:PORT"
        )
        raise ConfigError(msg) from None


@contextmanager
def ray_session(address: str | None = None) -> Iterator[None]:
    """Connect this process to a Ray cluster for the duration of the block.

    Args:
        address: ``HOST:PORT`` of a head node, ``ray://HOST:PORT`` (Ray Client), ``auto`` (a
            cluster already running on this machine) or ``local``; None: ``RAY_ADDRESS``, else
            a local cluster started now (and stopped at the end of the block). When Ray is
            already initialised in this process (a caller's own ``ray.init``), that connection
            is used as it is and left open.

    Raises:
        ConfigError: malformed address, nothing answers there, or Ray refuses the connection
            (e.g. a missing authentication token); one line naming the address.
        MissingDependencyError: Ray is not installed.
    """
    loaded = sys.modules.get("ray")
    if loaded is not None and loaded.is_initialized():
        yield
        return
    source = "--address"
    if address is None and os.environ.get("RAY_ADDRESS"):
        address, source = os.environ["RAY_ADDRESS"], "RAY_ADDRESS"
    if address is not None:
        _check_reachable(address, source)  # before importing Ray: a typo costs nothing
    ray = _import_ray()
    import logging

    kwargs: dict[str, Any] = {"log_to_driver": False, "logging_level": logging.ERROR}
    if address is None:
        kwargs["include_dashboard"] = False  # only for a cluster started here
    try:
        ray.init(address=address, **kwargs)
    except Exception as err:  # Ray raises many kinds (ConnectionError, RuntimeError, …)
        first = (str(err).strip().splitlines() or [type(err).__name__])[0]
        if type(err).__name__ == "AuthenticationError":
            first = (
                "token authentication failed: copy the cluster's token (`ray get-auth-token` "
                "on the head node) to ~/.ray/auth_token here, or set RAY_AUTH_TOKEN"
            )
        where = f"{source} {address}" if address is not None else "ray.init()"
        msg = f"{where}: cannot connect to the Ray cluster: {first}"
        raise ConfigError(msg) from None
    try:
        yield
    finally:
        ray.shutdown()


def _ray(fn: Callable[[T], R], tasks: Sequence[T], jobs: int, address: str | None) -> Iterator[R]:
    with ray_session(address):
        ray = _import_ray()
        from ray.exceptions import RayTaskError

        # retry_exceptions=False: fn returns its own errors; only a lost worker is retried
        remote: Any = ray.remote(max_retries=RAY_MAX_RETRIES, retry_exceptions=False)(fn)
        queue = list(tasks)
        running: list[Any] = []
        try:
            while queue or running:
                while queue and len(running) < jobs:
                    running.append(remote.remote(queue.pop(0)))
                done, running = ray.wait(running, num_returns=1)
                for ref in done:
                    try:
                        result = ray.get(ref)
                    except RayTaskError as err:
                        # fn itself raised: show an nrtool error as its own one line, not
                        # wrapped in Ray's remote traceback
                        if isinstance(err.cause, NrtoolError):
                            raise err.cause from None
                        raise
                    except ray.exceptions.RayError as err:
                        first = (str(err).strip().splitlines() or [type(err).__name__])[0]
                        msg = (
                            f"ray: a task was lost after {RAY_MAX_RETRIES} retries "
                            f"({type(err).__name__}: {first}); finished runs are kept, run "
                            "again to resume"
                        )
                        raise NrtoolError(msg) from None
                    yield result
        except BaseException:
            for ref in running:
                ray.cancel(ref, force=True)
            raise
