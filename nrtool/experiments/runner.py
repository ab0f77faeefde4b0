"""Execute a recipe into a content-addressed, resumable run directory.

Layout (``design.md`` §6)::

    reports/runs/<recipe name>/<recipe hash>/      (or the directory given with -o)
        manifest.json     scope "recipe": canonical recipe, hash, versions, run ids, counts
        recipe.json       the canonical recipe as hashed
        <label>--<run id>/                         one per expanded run
            manifest.json scope "run": parameters, seeds, input sha256, versions, stage times
            metrics.json  written last (temporary name + rename): its presence = finished
            log.txt       start/end lines, the traceback of a failure
            trajectory.h5 (trials), steps.npz (snn), events.h5 (emulate) …

A run is finished exactly when its ``metrics.json`` exists; finished runs are skipped, so an
interrupted sweep resumes where it stopped, and a run that was interrupted half-way (no
``metrics.json``) is done again from the start. ``force`` reruns finished runs too (their files
are replaced). The runner never deletes anything outside the run directories it owns; a
directory that holds another recipe's runs is refused.

Safety (issue 9):

* one ``nrtool run`` at a time per recipe directory: :func:`run_recipe` holds an exclusive
  ``flock`` on ``<dir>/.nrtool-run.lock`` (pid, host and start time written inside) for the
  whole run; a second process refuses at once with a :class:`~nrtool.errors.WriterError`
  naming the holder. The kernel drops the lock when its holder dies, however it dies, so a
  killed run never blocks the next one;
* partial files of dead writers (``.*.tmp``, ``.*.partial``, ``.*.tmp-PID``) in the recipe
  directory and in every run directory of the plan are removed before the runs start, those of
  live processes are kept (:func:`nrtool.core.atomic.remove_stale_partials`);
* pool workers die with the runner (:mod:`nrtool.experiments.parallel`).

Engine ``ray`` (no shared filesystem assumed): each run is done in a scratch directory of its
worker and its files come back to be written here (:mod:`nrtool.experiments.remote`). A run
that comes back twice (a task that Ray ran again) is written once and counted once: the first
result stands.

One run (manifest, log, the kind's executor) is :func:`nrtool.experiments.run_task.execute_run`;
the executors of the kinds are :mod:`nrtool.experiments.run_kinds`; the documents they write
are :mod:`nrtool.core.documents`.
"""

from __future__ import annotations

import json
import os
import platform
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from nrtool.core.atomic import remove_stale_partials
from nrtool.core.documents import MANIFEST, RunManifest, read_manifest, write_json, write_manifest
from nrtool.core.documents.manifest import now_utc
from nrtool.errors import ReaderError, RecipeError, WriterError
from nrtool.experiments import parallel
from nrtool.experiments.manifest import renderer_label
from nrtool.experiments.recipe import Recipe, RunSpec, canonical_recipe, expand_recipe, recipe_hash
from nrtool.experiments.remote import RemoteRun, commit_remote_run, execute_run_remote
from nrtool.experiments.run_task import (
    RunOutcome,
    RunTask,
    execute_run,
    is_finished,
    skipped_outcome,
)

__all__ = [
    "LOCK",
    "RecipePlan",
    "RecipeResult",
    "default_out_dir",
    "lock_run_dir",
    "plan_recipe",
    "run_recipe",
]

#: lock file of a recipe directory (hidden: reports and the layout ignore it)
LOCK = ".nrtool-run.lock"


@dataclass(frozen=True, slots=True)
class RecipePlan:
    """A recipe resolved into its directory and runs."""

    recipe: Recipe
    recipe_hash: str
    out_dir: Path
    runs: list[RunSpec]

    def run_dir(self, spec: RunSpec) -> Path:
        """Sub-directory of one run."""
        return self.out_dir / spec.dirname

    def finished(self) -> list[bool]:
        """Whether each run already has its ``metrics.json``."""
        return [is_finished(self.run_dir(s)) for s in self.runs]


@dataclass(frozen=True, slots=True)
class RecipeResult:
    """What :func:`run_recipe` did."""

    plan: RecipePlan
    outcomes: list[RunOutcome]
    wall_s: float

    @property
    def counts(self) -> dict[str, int]:
        """Runs per status."""
        out = {"done": 0, "skipped": 0, "failed": 0}
        for o in self.outcomes:
            out[o.status] += 1
        return out


def default_out_dir(recipe: Recipe, digest: str, root: Path | None = None) -> Path:
    """``reports/runs/<name>/<hash>`` (relative to the current directory by default)."""
    return (root if root is not None else Path("reports") / "runs") / recipe.name / digest


def plan_recipe(
    recipe: Recipe, out_dir: Path | None = None, *, root: Path | None = None
) -> RecipePlan:
    """Validate and expand a recipe and choose its directory (nothing is written).

    Raises:
        RecipeError: a bad recipe (names the key).
    """
    runs = expand_recipe(recipe)
    digest = recipe_hash(recipe)
    out = out_dir if out_dir is not None else default_out_dir(recipe, digest, root)
    return RecipePlan(recipe, digest, out, runs)


def _check_out_dir(plan: RecipePlan) -> None:
    out = plan.out_dir
    if out.exists() and not out.is_dir():
        msg = f"-o {out}: exists and is not a directory"
        raise RecipeError(msg)
    mpath = out / MANIFEST
    if mpath.exists():
        try:
            m = read_manifest(mpath)
        except ReaderError as err:
            msg = (
                f"{out}: holds a manifest.json that is not a recipe manifest ({err}); "
                "choose another directory"
            )
            raise RecipeError(msg) from None
        if m.scope != "recipe" or m.recipe_hash != plan.recipe_hash:
            msg = (
                f"{out}: holds the runs of another recipe ({m.recipe_name}, hash {m.recipe_hash}); "
                "choose another directory (nothing was changed)"
            )
            raise RecipeError(msg)
    elif out.exists() and any(p.name != LOCK for p in out.iterdir()):
        msg = (
            f"-o {out}: is not empty and holds no recipe manifest; choose an empty or new directory"
        )
        raise RecipeError(msg)


@contextmanager
def lock_run_dir(directory: Path) -> Iterator[Path]:
    """Hold the exclusive lock of a recipe directory (module docstring) while the block runs.

    The lock is an ``fcntl.flock`` on :data:`LOCK`, taken without waiting; the file keeps the
    holder's pid, host and start time for the message of the next process. It is left in place
    afterwards (removing it would race with a process that has just opened it). On platforms
    without ``fcntl`` no lock is taken.

    Raises:
        WriterError: another process holds the lock (names it), or the lock file cannot be
            created.
    """
    try:
        import fcntl  # POSIX only
    except ImportError:  # pragma: no cover - Windows: no advisory locks here
        yield directory / LOCK
        return
    path = directory / LOCK
    try:
        # not inherited by spawned workers (os.open is non-inheritable): the lock dies with us
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as err:
        msg = f"{path}: cannot create the run lock: {err.strerror or err}"
        raise WriterError(msg) from err
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _lock_holder(fd)
            msg = (
                f"{directory}: another nrtool run is using this directory ({holder}); wait "
                "for it to finish, or stop it, or choose another directory"
            )
            raise WriterError(msg) from None
        info = {"pid": os.getpid(), "host": platform.node(), "started_at": now_utc()}
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(info) + "\n").encode(), 0)
        yield path
    finally:
        os.close(fd)  # releases the lock


def _lock_holder(fd: int) -> str:
    try:
        info = json.loads(os.pread(fd, 4096, 0).decode() or "{}")
        return f"pid {info['pid']} on {info['host']}, started {info['started_at']}"
    except (OSError, ValueError, KeyError, TypeError):
        return "holder unknown: its lock file is being written"


def run_recipe(
    recipe: Recipe,
    *,
    out_dir: Path | None = None,
    root: Path | None = None,
    jobs: int = 1,
    engine: str = "local",
    address: str | None = None,
    force: bool = False,
    on_plan: Callable[[RecipePlan, int], None] | None = None,
    on_run: Callable[[RunOutcome], None] | None = None,
) -> RecipeResult:
    """Run every unfinished run of a recipe (module docstring).

    Args:
        recipe: the recipe.
        out_dir: the recipe directory (default ``reports/runs/<name>/<hash>``).
        root: parent of the default directory (default ``reports/runs``).
        jobs: parallel workers.
        engine: ``local`` or ``ray``.
        address: the Ray cluster (``ray`` only; default ``RAY_ADDRESS``, else a local
            cluster), see :func:`nrtool.experiments.parallel.ray_session`.
        force: rerun finished runs too.
        on_plan: called with the plan and the number of runs to do, before any runs.
        on_run: called after every run (skipped runs included).

    Returns:
        Outcomes in expansion order.

    Raises:
        RecipeError: a bad recipe or an output directory of another recipe.
        ConfigError: no Ray cluster at ``address`` (nothing is written then).
        WriterError: another process runs in the directory, or an output cannot be written.
        MissingDependencyError: ``engine="ray"`` without the ``distributed`` extra.
    """
    t0 = time.perf_counter()
    parallel.check_engine(engine, jobs, address)
    plan = plan_recipe(recipe, out_dir, root=root)
    _check_out_dir(plan)
    out = plan.out_dir
    # connected before anything is written: a wrong address leaves no empty recipe directory
    with parallel.ray_session(address) if engine == "ray" else nullcontext():
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            msg = f"{out}: cannot create the recipe directory: {err.strerror or err}"
            raise WriterError(msg) from err
        with lock_run_dir(out):
            _check_out_dir(plan)  # again under the lock: a run that finished meanwhile
            remove_stale_partials(out)
            for spec in plan.runs:
                remove_stale_partials(plan.run_dir(spec))
            return _run_locked(plan, t0, jobs=jobs, engine=engine, address=address, force=force,
                               on_plan=on_plan, on_run=on_run)  # fmt: skip


def _run_locked(
    plan: RecipePlan,
    t0: float,
    *,
    jobs: int,
    engine: str,
    address: str | None,
    force: bool,
    on_plan: Callable[[RecipePlan, int], None] | None,
    on_run: Callable[[RunOutcome], None] | None,
) -> RecipeResult:
    recipe = plan.recipe
    out = plan.out_dir
    canon = canonical_recipe(recipe)
    write_json(out / "recipe.json", canon)
    manifest = RunManifest(
        scope="recipe",
        recipe_name=recipe.name,
        recipe_hash=plan.recipe_hash,
        recipe=canon,
        recipe_source=recipe.source,
        kind=recipe.kind,
        seeds={"seed": recipe.seed},
        runs=[s.dirname for s in plan.runs],
        renderer=(
            ", ".join(sorted({renderer_label(r.params, r.overrides) for r in plan.runs}))
            if recipe.kind == "trials"
            else None
        ),
        engine=engine,
        jobs=jobs,
        description=recipe.description,
    )
    write_manifest(out, manifest)
    outcomes: dict[str, RunOutcome] = {}
    tasks: list[RunTask] = []
    for spec, done in zip(plan.runs, plan.finished(), strict=True):
        if done and not force:
            outcomes[spec.run_id] = skipped_outcome(spec, plan.run_dir(spec))
        else:
            tasks.append(
                RunTask(spec, str(plan.run_dir(spec)), recipe.name, plan.recipe_hash, engine, jobs)
            )
    if on_plan is not None:
        on_plan(plan, len(tasks))
    for spec in plan.runs:
        if spec.run_id in outcomes and on_run is not None:
            on_run(outcomes[spec.run_id])
    # ray: the worker shares no filesystem with us; its files come back and are written here
    fn: Callable[[RunTask], RunOutcome | RemoteRun] = (
        execute_run_remote if engine == "ray" else execute_run
    )
    dirs = {t.spec.run_id: Path(t.run_dir) for t in tasks}
    written: set[str] = set()
    status: Literal["finished", "failed"] = "failed"
    try:
        for item in parallel.execute(fn, tasks, jobs=jobs, engine=engine, address=address):
            run_id = item.outcome.run_id if isinstance(item, RemoteRun) else item.run_id
            if run_id in written or run_id not in dirs:
                continue  # a task that finished twice (a retry): the first result stands
            res = commit_remote_run(item, dirs[run_id]) if isinstance(item, RemoteRun) else item
            written.add(run_id)
            outcomes[run_id] = res
            if on_run is not None:
                on_run(res)
        status = "finished"
    finally:
        ordered = [outcomes[s.run_id] for s in plan.runs if s.run_id in outcomes]
        counts = {"done": 0, "skipped": 0, "failed": 0}
        for o in ordered:
            counts[o.status] += 1
        counts["pending"] = len(plan.runs) - len(ordered)
        if counts["failed"]:
            status = "failed"
        write_manifest(out, manifest.finish(status, time.perf_counter() - t0, counts=counts))
    return RecipeResult(plan, ordered, time.perf_counter() - t0)
