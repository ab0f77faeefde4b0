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
  live processes are kept (:func:`nrtool.experiments.manifest.remove_stale_partials`);
* pool workers die with the runner (:mod:`nrtool.experiments.parallel`).

Engine ``ray`` (no shared filesystem assumed): the remote task (:func:`execute_run_remote`) runs
into a private scratch directory of its worker (``$TMPDIR/nrtool-ray/<pid>-…``, removed when the
task ends; one left by a killed worker is removed by the next task on that node) and returns
the run's files (relative path → bytes) with its outcome. The driver writes them into the run
directory (:func:`commit_remote_run`): each file under a temporary name and renamed,
``metrics.json`` last, so a driver killed half-way leaves an unfinished run that the next
``nrtool run`` does again. A run that comes back twice (a task that Ray ran again) is written
once and counted once: the first result stands. Inputs are not shipped: the files a recipe
reads must exist at the same paths on every node (closed-loop trials read none).

Per kind:

* ``trials`` — :func:`nrtool.experiments.trial.replay_trial` into the run directory (it writes
  ``metrics.json`` last);
* ``snn`` — the recording is binned into event images (one per frame for emulated recordings,
  else fixed windows), each eroded, resized, presented to the C-SNN with state carried over
  (``algorithms.md`` §6.4), decoded and turned into φ; per-presentation arrays go to
  ``steps.npz`` and the means to ``metrics.json``. This repeats the wiring of ``nrtool snn``
  (:mod:`nrtool.cli.snn`), which lives in the CLI layer the runner may not import;
* ``emulate`` — :func:`nrtool.emulate.job.emulate_file` into ``events.h5``; event counts and
  rates go to ``metrics.json``;
* ``compare`` — :func:`nrtool.experiments.compare.compare_methods` on the input's frames
  against its own real events, written by :func:`nrtool.experiments.compare.write_results`
  (``summary.json``, ``per_interval.csv``, ``agreement.png``, ``event_counts.png``,
  ``pairwise.png``, ``examples.png``); per-method agreement, event counts and θ go to
  ``metrics.json``;
* ``methods`` — :func:`nrtool.experiments.methods_offline.run_methods_file`: event images and
  C-SNN responses of every method on the same frame pairs; ``methods.npz`` (the arrays),
  ``event_images.png``, ``spikes.png`` and per-method means in ``metrics.json``.

Every ``metrics.json`` is written last; NaN values of the ``compare`` and ``methods`` kinds are
written as null.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import tempfile
import time
import traceback
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field, replace
from pathlib import Path, PurePosixPath
from typing import Any, Literal

import numpy as np

from nrtool.core.atomic import partial_owner, pid_alive, write_atomic
from nrtool.errors import NrtoolError, ReaderError, RecipeError, WriterError
from nrtool.experiments.manifest import (
    MANIFEST,
    RunManifest,
    now_utc,
    read_manifest,
    remove_stale_partials,
    renderer_label,
    write_json_atomic,
    write_manifest,
)
from nrtool.experiments.recipe import (
    Recipe,
    RunSpec,
    canonical_recipe,
    compare_set_items,
    emulate_stage_config,
    expand_recipe,
    methods_stage_config,
    recipe_hash,
    snn_stage_config,
)

__all__ = [
    "METRICS",
    "RecipePlan",
    "RecipeResult",
    "RemoteRun",
    "RunOutcome",
    "RunTask",
    "commit_remote_run",
    "default_out_dir",
    "execute_run",
    "execute_run_remote",
    "is_finished",
    "lock_run_dir",
    "plan_recipe",
    "run_recipe",
]

METRICS = "metrics.json"
LOG = "log.txt"
#: lock file of a recipe directory (hidden: reports and the layout ignore it)
LOCK = ".nrtool-run.lock"
#: folder under the worker's temporary directory that holds the scratch run directories
SCRATCH = "nrtool-ray"
#: metrics shown in the closing summary, per kind
SUMMARY_KEYS: dict[str, tuple[str, ...]] = {
    "trials": ("S", "N_collisions", "T", "l_Y", "d_G"),
    "snn": ("presentations", "obstacle_points_mean", "output_spikes_mean", "phi_ee_norm_mean"),
    "emulate": ("n_events", "events_per_s", "on_fraction"),
    "compare": ("n_intervals", "real.n_events", "m1.corr", "m1.iou", "m1.count_ratio"),
    "methods": ("m1.events_mean", "m1.output_spikes_mean", "m1.obstacle_points_mean"),
}

Status = Literal["done", "skipped", "failed"]


@dataclass(frozen=True, slots=True)
class RunTask:
    """What a worker needs for one run (picklable)."""

    spec: RunSpec
    run_dir: str
    recipe_name: str
    recipe_hash: str
    engine: str
    jobs: int


@dataclass(frozen=True, slots=True)
class RunOutcome:
    """The result of one run.

    Attributes:
        run_id: the run's content hash.
        label: its readable name.
        index: position in the expansion.
        status: ``done`` (ran now), ``skipped`` (already finished) or ``failed``.
        wall_s: wall time of this attempt [s] (the recorded one for skipped runs).
        summary: a few metrics (:data:`SUMMARY_KEYS`).
        error: the one-line error of a failed run.
        run_dir: the run's directory.
    """

    run_id: str
    label: str
    index: int
    status: Status
    wall_s: float
    summary: dict[str, Any] = field(default_factory=dict)
    error: str | None = None
    run_dir: str = ""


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


def is_finished(run_dir: Path) -> bool:
    """A run is finished when its ``metrics.json`` exists (it is written last)."""
    return (run_dir / METRICS).is_file()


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
        import fcntl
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
    from nrtool.experiments.parallel import check_engine, ray_session

    t0 = time.perf_counter()
    check_engine(engine, jobs, address)
    plan = plan_recipe(recipe, out_dir, root=root)
    _check_out_dir(plan)
    out = plan.out_dir
    # connected before anything is written: a wrong address leaves no empty recipe directory
    with ray_session(address) if engine == "ray" else nullcontext():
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
    from nrtool.experiments.parallel import execute

    recipe = plan.recipe
    out = plan.out_dir
    canon = canonical_recipe(recipe)
    write_json_atomic(out / "recipe.json", canon)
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
            outcomes[spec.run_id] = _skipped(spec, plan.run_dir(spec))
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
        for item in execute(fn, tasks, jobs=jobs, engine=engine, address=address):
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


def _summary(kind: str, doc: Mapping[str, Any]) -> dict[str, Any]:
    m = doc.get("metrics", {})
    if not isinstance(m, Mapping):
        return {}
    return {k: m[k] for k in SUMMARY_KEYS.get(kind, ()) if k in m}


def _skipped(spec: RunSpec, run_dir: Path) -> RunOutcome:
    # only for the closing summary: a damaged metrics.json gives an empty one
    try:
        doc = json.loads((run_dir / METRICS).read_text())
    except (OSError, ValueError, RecursionError):
        doc = {}
    if not isinstance(doc, dict):
        doc = {}
    try:
        wall = float(doc.get("wall_s", 0.0) or 0.0)
    except (TypeError, ValueError):
        wall = 0.0
    return RunOutcome(
        spec.run_id, spec.label, spec.index, "skipped", wall, _summary(spec.kind, doc), None,
        str(run_dir),
    )  # fmt: skip


# --------------------------------------------------------------------------- one run


def _seeds(spec: RunSpec) -> dict[str, Any]:
    seeds: dict[str, Any] = {"seed": spec.seed}
    vals = spec.param_values()
    if "snn.weight_seed" in vals:
        seeds["weight_seed"] = vals["snn.weight_seed"]
    elif spec.kind in ("snn", "methods") or (
        spec.kind == "trials" and spec.options.get("feedback") == "snn"
    ):
        try:
            if spec.kind == "snn":
                seeds["weight_seed"] = int(
                    snn_stage_config(spec.params, spec.overrides).snn.weight_seed
                )
            elif spec.kind == "methods":
                cfg = methods_stage_config(spec.params, spec.overrides)[0]
                seeds["weight_seed"] = int(cfg.snn.weight_seed)
            else:
                from nrtool.experiments.params import resolve_params

                seeds["weight_seed"] = int(
                    resolve_params(spec.params, spec.overrides).feedback.snn.weight_seed
                )
        except NrtoolError:
            pass
    return seeds


def execute_run(task: RunTask) -> RunOutcome:
    """Run one task into its directory (the worker function of every engine).

    Errors of the run are caught, logged to ``log.txt`` and the manifest, and returned as a
    ``failed`` outcome, so the other runs go on.
    """
    spec = task.spec
    run_dir = Path(task.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / METRICS).unlink(missing_ok=True)  # a forced rerun: the marker goes first
    remove_stale_partials(run_dir)  # of dead writers only (a killed earlier attempt)
    manifest = RunManifest(
        scope="run",
        recipe_name=task.recipe_name,
        recipe_hash=task.recipe_hash,
        run_id=spec.run_id,
        label=spec.label,
        kind=spec.kind,
        params={
            "axes": spec.axes,
            "options": spec.options,
            "params": spec.params,
            "overrides": list(spec.overrides),
            "values": spec.param_values(),
        },
        seeds=_seeds(spec),
        inputs=spec.inputs,
        renderer=renderer_label(spec.params, spec.overrides) if spec.kind == "trials" else None,
        engine=task.engine,
        jobs=task.jobs,
        index=spec.index,
    )
    write_manifest(run_dir, manifest)
    log = [f"{manifest.started_at} start run {spec.run_id} ({spec.label or 'single run'})"]
    log.append(f"overrides: {' '.join(spec.overrides) or '-'}; seed {spec.seed}")
    t0 = time.perf_counter()
    try:
        doc, stages = _KINDS[spec.kind](spec, run_dir)
    except KeyboardInterrupt:
        raise
    except Exception as err:
        wall = time.perf_counter() - t0
        message = f"{type(err).__name__}: {err}" if not isinstance(err, NrtoolError) else str(err)
        log.append(traceback.format_exc())
        log.append(f"failed after {wall:.2f} s: {message}")
        _write_log(run_dir, log)
        write_manifest(run_dir, manifest.finish("failed", wall, error=message))
        return RunOutcome(
            spec.run_id, spec.label, spec.index, "failed", wall, {}, message, str(run_dir)
        )
    wall = time.perf_counter() - t0
    log.append(f"finished in {wall:.2f} s")
    _write_log(run_dir, log)
    write_manifest(run_dir, manifest.finish("finished", wall, stages))
    return RunOutcome(
        spec.run_id, spec.label, spec.index, "done", wall, _summary(spec.kind, doc), None,
        str(run_dir),
    )  # fmt: skip


def _remove_dead_scratch(root: Path) -> None:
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

    The run is :func:`execute_run` itself, so its files are those of the local engine; the
    scratch directory is removed before returning. The files are held in memory: a run's
    outputs (``trajectory.h5``, ``events.h5`` …) must fit in the worker's memory and Ray's
    object store.

    Raises:
        WriterError: the scratch directory cannot be created.
    """
    root = Path(tempfile.gettempdir()) / SCRATCH
    try:
        root.mkdir(parents=True, exist_ok=True)
        _remove_dead_scratch(root)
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
        write_atomic(run_dir.joinpath(*parts), _bytes_writer(result.files[rel]))
    return replace(result.outcome, run_dir=str(run_dir))


def _bytes_writer(data: bytes) -> Callable[[Any], object]:
    """A ``write(binary file)`` callback that writes ``data`` (for :func:`write_atomic`)."""
    return lambda fh: fh.write(data)


def _write_log(run_dir: Path, lines: Sequence[str]) -> None:
    _write_atomic(
        run_dir / LOG, lambda fh: fh.write(("\n".join(lines).rstrip("\n") + "\n").encode())
    )


def _write_atomic(path: Path, write: Callable[[Any], object]) -> None:
    """Write ``path`` through ``write(binary file)`` under ``.NAME.PID.tmp``, then rename.

    Raises:
        WriterError: the file cannot be written (a full disk …); names ``path``.
    """
    write_atomic(path, write)


def _stage_totals(compute: Mapping[str, Any]) -> dict[str, float]:
    return {
        k: float(v["total_s"])
        for k, v in compute.items()
        if isinstance(v, Mapping) and "total_s" in v and k != "perception"
    }


def _run_trials(spec: RunSpec, run_dir: Path) -> tuple[dict[str, Any], dict[str, float]]:
    from nrtool.experiments.scenarios import get_scenario, load_scenarios_toml
    from nrtool.experiments.trial import replay_trial

    o = spec.options
    custom = load_scenarios_toml(o["scenarios_file"]) if o.get("scenarios_file") else ()
    sc = get_scenario(str(o["scenario"]), custom)
    doc = replay_trial(
        sc, run_dir, feedback=str(o["feedback"]), seed=spec.seed, overrides=spec.overrides,
        params=spec.params, plot=bool(o.get("plot", False)), record=bool(o.get("record", False)),
        compression=str(o.get("compression", "blosc-lz4")), force=True,
        obstacles_away=bool(o.get("obstacles_away", False)),
    )  # fmt: skip
    stages = _stage_totals(doc.get("compute_times", {}))
    stages["trial"] = float(doc.get("wall_s", 0.0))
    return doc, stages


def _run_snn(spec: RunSpec, run_dir: Path) -> tuple[dict[str, Any], dict[str, float]]:
    from nrtool.experiments.offline_snn import load_snn_input, run_offline_snn

    t0 = time.perf_counter()
    cfg = snn_stage_config(spec.params, spec.overrides)
    o = spec.options
    path = Path(o["input"])
    frames = o.get("frames")
    data = load_snn_input(
        path, frames=None if frames is None else bool(frames), window=o.get("window")
    )
    t1 = time.perf_counter()
    res = run_offline_snn(data, cfg, spec.seed)
    st = res.steps
    n = len(res)
    cols: dict[str, Any] = {
        "t_us": st["t_us"],
        "n_input_events": st["n_input_events"],
        "n_active_pixels": st["n_active_pixels"],
        "output_spikes": st["output_spikes"].reshape(n, -1).sum(axis=1),
        "spikes_all": st["layer_counts"][:, 1:].sum(axis=1),
        "obstacle_points": st["obstacle_mask"].reshape(n, -1).sum(axis=1),
        "synops": st["synops"],
        "phi_img": np.asarray(st["phi_img"], np.float64)[:, :2],
        "phi_ee": np.asarray(st["phi_ee"], np.float64)[:, :3],
        "snn_ms": st["snn_ms"],
        "decode_ms": st["decode_ms"],
    }
    t_snn = float(cols["snn_ms"].sum()) / 1e3
    t_dec = float(cols["decode_ms"].sum()) / 1e3
    t2 = time.perf_counter()
    _write_atomic(run_dir / "steps.npz", lambda fh: np.savez(fh, **cols))
    phi_norm = np.linalg.norm(cols["phi_ee"], axis=1)
    metrics = {
        "presentations": n,
        "input_events_mean": float(cols["n_input_events"].mean()),
        "active_pixels_mean": float(cols["n_active_pixels"].mean()),
        "output_spikes_mean": float(cols["output_spikes"].mean()),
        "spikes_all_mean": float(cols["spikes_all"].mean()),
        "synops_mean": float(cols["synops"].mean()),
        "obstacle_points_mean": float(cols["obstacle_points"].mean()),
        "obstacle_frac": float(np.mean(cols["obstacle_points"] > 0)),
        "phi_ee_norm_mean": float(phi_norm.mean()),
        "phi_ee_norm_max": float(phi_norm.max()),
        "phi_u_mean": float(cols["phi_img"][:, 0].mean()),
        "phi_v_mean": float(cols["phi_img"][:, 1].mean()),
        "snn_ms_median": float(np.median(cols["snn_ms"])),
    }
    compute = {
        "read": {"total_s": t1 - t0, "calls": 1, "mean_s": t1 - t0},
        "snn": {"total_s": t_snn, "calls": n, "mean_s": t_snn / n},
        "decode": {"total_s": t_dec, "calls": n, "mean_s": t_dec / n},
        "perception": {"total_s": t_snn + t_dec, "calls": n, "mean_s": (t_snn + t_dec) / n},
    }
    doc = {
        "kind": "snn",
        "input": str(path),
        "seed": spec.seed,
        "decoder": cfg.decode.decoder,
        "weight_seed": int(cfg.snn.weight_seed),
        "backend": res.backend,
        "mode": data.mode,
        "window_us": int(data.window_us or 0),
        "metrics": metrics,
        "compute_times": compute,
        "wall_s": t2 - t0,
        "config": cfg.model_dump(mode="json"),
    }
    write_json_atomic(run_dir / METRICS, doc)
    return doc, {"read": t1 - t0, "snn": t_snn, "decode": t_dec}


def _run_emulate(spec: RunSpec, run_dir: Path) -> tuple[dict[str, Any], dict[str, float]]:
    from nrtool.core.geometry import parse_size
    from nrtool.emulate.job import emulate_file

    o = spec.options
    method, emu = emulate_stage_config(spec.params, spec.overrides)
    out = run_dir / "events.h5"
    s = emulate_file(
        o["input"], out, method=method, params=emu, erosion=int(o.get("erosion", 0)),
        size=parse_size(o["size"]) if o.get("size") else None, start_s=o.get("start_s"),
        stop_s=o.get("stop_s"), fps=o.get("fps"), seed=spec.seed,
        compression=str(o.get("compression", "blosc-lz4")),
    )  # fmt: skip
    if not o.get("keep_events", True):
        out.unlink(missing_ok=True)
    px = s.output_size.width * s.output_size.height
    metrics = {
        "n_frames": s.n_frames,
        "n_images": s.n_images,
        "n_events": s.n_events,
        "n_on": s.n_on,
        "n_off": s.n_off,
        "on_fraction": s.n_on / s.n_events if s.n_events else float("nan"),
        "events_per_s": s.events_per_s,
        "events_per_image": s.n_events / s.n_images if s.n_images else 0.0,
        "active_fraction_mean": s.n_events / (s.n_images * px) if s.n_images and px else 0.0,
        "duration_s": s.duration_s,
    }
    compute = {
        "emulate": {
            "total_s": s.wall_s,
            "calls": s.n_frames,
            "mean_s": s.wall_s / s.n_frames if s.n_frames else 0.0,
        }
    }
    doc = {
        "kind": "emulate",
        "input": str(o["input"]),
        "method": s.method,
        "params": emu,
        "seed": spec.seed,
        "output": "events.h5" if o.get("keep_events", True) else None,
        "metrics": metrics,
        "compute_times": compute,
        "wall_s": s.wall_s,
    }
    write_json_atomic(run_dir / METRICS, doc)
    return doc, {"emulate": s.wall_s}


def _json_safe(obj: Any) -> Any:
    """NaN and ±inf → None, numpy scalars → Python (a strict-JSON ``metrics.json``)."""
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float):
        return None if not np.isfinite(obj) else obj
    if isinstance(obj, Mapping):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_json_safe(v) for v in obj]
    return obj


#: per-method agreement metrics of a ``compare`` run (keys of the summary's ``agreement``)
_AGREEMENT_METRICS = ("corr", "iou", "precision", "recall", "polarity_agreement", "count_ratio")


def _run_compare(spec: RunSpec, run_dir: Path) -> tuple[dict[str, Any], dict[str, float]]:
    from nrtool.core.geometry import parse_size
    from nrtool.experiments.compare import compare_methods, write_results

    t0 = time.perf_counter()
    o = spec.options
    methods = [str(m) for m in o["methods"]]
    res = compare_methods(
        o["input"], methods=methods, calibrate=str(o["calibrate"]),
        size=parse_size(o["size"]) if o.get("size") else None, pool=int(o.get("pool", 1)),
        start_s=o.get("start_s"), stop_s=o.get("stop_s"),
        set_items=compare_set_items(spec.overrides, methods), seed=spec.seed,
    )  # fmt: skip
    t1 = time.perf_counter()
    if res.reference is None:  # checked by the recipe; the file may have changed since
        msg = f"{o['input']}: no event stream: kind 'compare' needs the real events"
        raise ReaderError(msg)
    write_results(res, run_dir, force=True, figures=True)
    summary = res.summary
    metrics: dict[str, Any] = {}
    for m in methods:
        entry = summary["methods"][m]
        agr = entry.get("agreement") or {}
        for key in _AGREEMENT_METRICS:
            metrics[f"{m}.{key}"] = agr.get(key)
        metrics[f"{m}.n_events"] = int(entry["totals"]["n_events"])
        metrics[f"{m}.theta"] = entry.get("theta")
    metrics["real.n_events"] = res.reference.total_events
    metrics["n_intervals"] = int(summary["intervals"]["n"])
    t2 = time.perf_counter()
    doc = {
        "kind": "compare",
        "input": str(o["input"]),
        "calibrate": str(o["calibrate"]),
        "methods": methods,
        "metrics": metrics,
        "compute_times": {"compare": {"total_s": t1 - t0, "calls": 1, "mean_s": t1 - t0}},
        "wall_s": t2 - t0,
    }
    doc = _json_safe(doc)
    write_json_atomic(run_dir / METRICS, doc)
    return doc, {"compare": t1 - t0}


def _run_methods(spec: RunSpec, run_dir: Path) -> tuple[dict[str, Any], dict[str, float]]:
    from nrtool.core.geometry import parse_size
    from nrtool.experiments import methods_offline as mo

    t0 = time.perf_counter()
    o = spec.options
    cfg, items = methods_stage_config(spec.params, spec.overrides)
    pairs = o.get("pairs")
    res = mo.run_methods_file(
        o["input"], cfg, methods=[str(m) for m in o["methods"]],
        pairs=None if pairs is None else [int(k) for k in pairs],
        size=parse_size(o["size"]) if o.get("size") else None, method_items=items,
        seed=spec.seed,
    )  # fmt: skip
    arrays: dict[str, Any] = res.arrays()
    _write_atomic(run_dir / "methods.npz", lambda fh: np.savez_compressed(fh, **arrays))
    figures = {"event_images.png": mo.event_images_figure, "spikes.png": mo.spikes_figure}
    for name in mo.FIGURES:
        fig = figures[name](res)

        def png(fh: Any, fig: Any = fig) -> None:
            fig.savefig(fh, format="png", dpi=110)

        _write_atomic(run_dir / name, png)
    t1 = time.perf_counter()
    doc = {
        "kind": "methods",
        "input": str(o["input"]),
        "methods": list(res.methods),
        "pairs": list(res.pairs),
        "metrics": mo.methods_metrics(res),
        "figures": list(mo.FIGURES),
        "wall_s": t1 - t0,
    }
    doc = _json_safe(doc)
    write_json_atomic(run_dir / METRICS, doc)
    return doc, dict(res.timings_s)


_KINDS: dict[str, Callable[[RunSpec, Path], tuple[dict[str, Any], dict[str, float]]]] = {
    "trials": _run_trials,
    "snn": _run_snn,
    "emulate": _run_emulate,
    "compare": _run_compare,
    "methods": _run_methods,
}
