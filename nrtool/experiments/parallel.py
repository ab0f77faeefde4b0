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
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from typing import Any, Literal, TypeVar

from nrtool.errors import ConfigError, MissingDependencyError

__all__ = ["ENGINES", "check_engine", "execute", "ray_available"]

T = TypeVar("T")
R = TypeVar("R")
Engine = Literal["local", "ray"]
ENGINES: tuple[str, ...] = ("local", "ray")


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
    with ProcessPoolExecutor(max_workers=min(jobs, len(tasks)), mp_context=ctx) as pool:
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
