"""``nrtool tune``: an Optuna study over a recipe's search space, resumable, then selection.

Layout of the study directory (``reports/runs/<name>/<study hash>`` or ``-o``)::

    tune.json          the study's identity (recipe name, study hash and name)
    study.db           Optuna's RDB storage (SQLite): every candidate, its values and metrics
    base.json          the base set's trials on the tuning and the validation scenarios (cache)
    candidates.jsonl   one row per finished candidate (from study.db, rewritten each batch)
    validation/N.json  the validation trials of candidate N (cache)
    validation.json    the top-k candidates on the validation scenarios and the selection
    tune.html, *.png   the report page (:mod:`nrtool.reporting.tune_report`)

**Objective**: :func:`nrtool.experiments.tune_space.objective` (success first, then T, l_Y and
the mean |acceleration| relative to the base set run on the same trials; it is in the
README). The base set's trials run once and are cached in ``base.json``.

**Candidates, pruning, parallelism.** Candidates are asked in batches of ``jobs``
(``study.ask``, the TPE sampler with the constant liar, so a batch does not repeat itself).
A batch is evaluated one tuning scenario at a time: each scenario is one round of the batch's
trials (candidates × seeds) through the engine (:func:`nrtool.experiments.parallel.execute`:
the local process pool or Ray), then each candidate reports its objective on the scenarios so
far (``trial.report``, step = scenario index) and the median pruner drops the hopeless ones
before the next scenario. So ``--jobs N`` runs up to N × seeds trials at once.

**Seeds.** The sampler is re-created before each batch with a seed drawn from the recipe's
``seed`` and the number of finished candidates: the same recipe, seed and ``jobs`` give the same
candidates, also across a kill and a resume (at ``jobs = 1``).

**Resume.** ``study.db`` is written as candidates finish. A killed ``nrtool tune`` leaves its
unfinished candidates RUNNING: the next one marks them failed (user attribute ``interrupted``),
asks for the same parameters again (``enqueue_trial``), counts the finished candidates
(complete, pruned, failed by an error) and runs only the rest up to ``n_trials``. One process
per study directory (the runner's lock, :func:`nrtool.experiments.runner.lock_run_dir`).
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import optuna
from optuna.distributions import (
    BaseDistribution,
    CategoricalDistribution,
    FloatDistribution,
    IntDistribution,
)
from optuna.trial import FrozenTrial, TrialState

from nrtool.core.atomic import write_atomic
from nrtool.core.documents.jsonio import read_json, write_json
from nrtool.errors import NrtoolError, ReaderError, RecipeError
from nrtool.experiments.runner import lock_run_dir
from nrtool.experiments.tune_plan import BASE, TrialOutcome, TrialTask, TunePlan
from nrtool.experiments.tune_space import ParamSpec, Score, objective, score_rows

__all__ = [
    "Evaluator",
    "StudyProgress",
    "StudyState",
    "base_rows",
    "candidate_rows",
    "distributions",
    "finished_trials",
    "open_study",
    "outcome_rows",
    "run_study",
    "storage_of",
    "study_dir",
    "write_candidates",
]

#: Runs trials and yields their outcomes in any order (the engine; tests pass a fake).
Evaluator = Callable[[Sequence[TrialTask]], Iterable[TrialOutcome]]
#: ``(finished candidates, n_trials, the candidate just finished)``
StudyProgress = Callable[[int, int, FrozenTrial | None], None]

_INTERRUPTED = "interrupted"
_IDENTITY = "tune.json"
_BASE = "base.json"


def distributions(space: Sequence[ParamSpec]) -> dict[str, BaseDistribution]:
    """Optuna distributions of the search space (key order)."""
    out: dict[str, BaseDistribution] = {}
    for s in space:
        if s.kind == "categorical":
            out[s.key] = CategoricalDistribution(list(s.choices))
        elif s.kind == "int":
            step = 1 if s.step is None else int(s.step)
            out[s.key] = IntDistribution(int(s.low or 0), int(s.high or 0), log=s.log, step=step)
        else:
            out[s.key] = FloatDistribution(float(s.low or 0), float(s.high or 0), log=s.log,
                                           step=s.step)  # fmt: skip
    return out


def _sampler(seed: int, n_finished: int) -> optuna.samplers.TPESampler:
    # one seed per batch, from the recipe seed and the history's length (module docstring)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return optuna.samplers.TPESampler(
            seed=(seed * 1_000_003 + n_finished) % 2**32, multivariate=True, constant_liar=True
        )


def _pruner(plan: TunePlan) -> optuna.pruners.BasePruner:
    if plan.options.pruner == "none":
        return optuna.pruners.NopPruner()
    return optuna.pruners.MedianPruner(n_startup_trials=plan.options.pruner_startup)


def _check_identity(plan: TunePlan) -> None:
    out = plan.out_dir
    path = out / _IDENTITY
    if path.exists():
        try:
            ident = read_json(path)
        except ReaderError as err:
            msg = (
                f"{out}: holds a {_IDENTITY} that cannot be read ({err}); choose another directory"
            )
            raise RecipeError(msg) from None
        if not isinstance(ident, dict) or ident.get("study_hash") != plan.study_hash:
            other = ident.get("study_hash") if isinstance(ident, dict) else "?"
            msg = (
                f"{out}: holds another study ({other}); choose another directory "
                "(nothing was changed)"
            )
            raise RecipeError(msg)
        return
    if any(p.name != ".nrtool-run.lock" for p in out.iterdir()):
        msg = f"-o {out}: is not empty and holds no tune study; choose an empty or new directory"
        raise RecipeError(msg)
    write_json(path, {
        "recipe": plan.recipe.name, "study_hash": plan.study_hash, "study": plan.study_name,
        "source": plan.recipe.source,
    })  # fmt: skip


def storage_of(plan: TunePlan) -> optuna.storages.RDBStorage:
    """The study's RDB storage: ``sqlite:///<out>/study.db``."""
    return optuna.storages.RDBStorage(f"sqlite:///{plan.db_path.resolve()}")


def open_study(
    plan: TunePlan, storage: optuna.storages.BaseStorage | None = None
) -> optuna.study.Study:
    """Create or load the study in ``<out>/study.db`` (the caller holds the directory lock)."""
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna.create_study(
        study_name=plan.study_name, storage=storage or storage_of(plan), direction="maximize",
        load_if_exists=True, sampler=_sampler(plan.recipe.seed, 0), pruner=_pruner(plan),
    )  # fmt: skip


def _recover(study: optuna.study.Study, storage: optuna.storages.BaseStorage) -> int:
    """Mark the candidates a killed process left RUNNING failed and ask for them again."""
    sid = storage.get_study_id_from_name(study.study_name)
    n = 0
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        tid = storage.get_trial_id_from_study_id_trial_number(sid, t.number)
        storage.set_trial_user_attr(tid, _INTERRUPTED, value=True)
        storage.set_trial_state_values(tid, TrialState.FAIL)
        study.enqueue_trial(t.params, skip_if_exists=False)
        n += 1
    return n


def finished_trials(study: optuna.study.Study) -> list[FrozenTrial]:
    """Candidates that count towards ``n_trials``: complete, pruned, or failed by an error."""
    return [
        t
        for t in study.get_trials(deepcopy=False)
        if t.state in (TrialState.COMPLETE, TrialState.PRUNED)
        or (t.state == TrialState.FAIL and not t.user_attrs.get(_INTERRUPTED))
    ]


def outcome_rows(outcomes: Iterable[TrialOutcome]) -> list[dict[str, Any]]:
    """Trials as stored (scenario, seed, metrics), in scenario then seed order."""
    return _ordered([{"scenario": o.scenario, "seed": o.seed, **o.metrics} for o in outcomes])


def _ordered(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return sorted(rows, key=lambda r: (str(r["scenario"]), int(r["seed"])))


def _run_all(evaluate: Evaluator, tasks: Sequence[TrialTask], what: str) -> list[TrialOutcome]:
    out = list(evaluate(tasks))
    bad = [o for o in out if o.error]
    if bad:
        o = bad[0]
        msg = f"{what}: trial of scenario {o.scenario} seed {o.seed} failed: {o.error}"
        raise NrtoolError(msg)
    return out


def base_rows(plan: TunePlan, evaluate: Evaluator, part: str) -> list[dict[str, Any]]:
    """The base set's trials on the ``tuning`` or ``validation`` scenarios (cached)."""
    path = plan.out_dir / _BASE
    cache: dict[str, Any] = read_json(path) if path.exists() else {}
    if part not in cache:
        o = plan.options
        sc, seeds = (o.scenarios, o.seeds) if part == "tuning" else (o.validation, o.val_seeds)
        outs = _run_all(evaluate, plan.tasks(BASE, {}, sc, seeds), f"base set ({part})")
        cache[part] = outcome_rows(outs)
        write_json(path, cache)
    rows: list[dict[str, Any]] = cache[part]
    return rows


def _subset(rows: Sequence[dict[str, Any]], scenarios: Sequence[str]) -> list[dict[str, Any]]:
    keep = set(scenarios)
    return [r for r in rows if str(r["scenario"]) in keep]


def _evaluate_batch(
    plan: TunePlan,
    study: optuna.study.Study,
    trials: list[optuna.trial.Trial],
    evaluate: Evaluator,
    base: list[dict[str, Any]],
) -> None:
    """Every tuning scenario as one round (module docstring); tells each trial its end."""
    o = plan.options
    alive = {t.number: t for t in trials}
    rows: dict[int, list[dict[str, Any]]] = {n: [] for n in alive}
    last = len(o.scenarios) - 1
    for k, scenario in enumerate(o.scenarios):
        tasks = [
            task for t in alive.values() for task in plan.tasks(t.number, t.params, [scenario],
                                                                 o.seeds)
        ]  # fmt: skip
        errors: dict[int, str] = {}
        for out in evaluate(tasks):
            if out.error:
                errors.setdefault(out.candidate, f"scenario {out.scenario} seed {out.seed}: "
                                                 f"{out.error}")  # fmt: skip
            else:
                rows[out.candidate].append({"scenario": out.scenario, "seed": out.seed,
                                            **out.metrics})  # fmt: skip
        seen = o.scenarios[: k + 1]
        ref = score_rows(_subset(base, seen))
        for number in list(alive):
            t = alive[number]
            if number in errors:
                t.set_user_attr("error", errors[number])
                study.tell(t, state=TrialState.FAIL)
                del alive[number]
                continue
            score = score_rows(rows[number])
            value = objective(score, ref, o.objective)
            t.report(value, step=k)
            t.set_user_attr("score", score.as_dict())
            t.set_user_attr("scenarios_done", list(seen))
            if k < last and t.should_prune():
                t.set_user_attr("rows", _ordered(rows[number]))
                study.tell(t, state=TrialState.PRUNED)
                del alive[number]
    for number, t in alive.items():
        score = score_rows(rows[number])
        t.set_user_attr("rows", _ordered(rows[number]))
        study.tell(t, objective(score, score_rows(base), o.objective))


@dataclass(frozen=True, slots=True)
class StudyState:
    """What :func:`run_study` did.

    Attributes:
        study: the study (loaded from ``study.db``).
        base: the base set's score on the tuning trials.
        ran: candidates evaluated by this call.
        recovered: interrupted candidates asked for again.
    """

    study: optuna.study.Study
    base: Score
    ran: int
    recovered: int


def run_study(
    plan: TunePlan,
    evaluate: Evaluator,
    *,
    jobs: int = 1,
    on_progress: StudyProgress | None = None,
) -> StudyState:
    """Run the study up to ``n_trials`` finished candidates (module docstring).

    The caller holds the directory lock (:func:`study_dir`).

    Args:
        plan: the tune plan.
        evaluate: the engine (:data:`Evaluator`).
        jobs: candidates per batch.
        on_progress: called once at the start and after each finished candidate.

    Raises:
        NrtoolError: a trial of the base set failed (nothing can be scored without it).
    """
    storage = storage_of(plan)
    study = open_study(plan, storage)
    recovered = _recover(study, storage)
    base = base_rows(plan, evaluate, "tuning")
    dists = distributions(plan.space)
    n_total = plan.options.n_trials
    done = len(finished_trials(study))
    if on_progress is not None:
        on_progress(min(done, n_total), n_total, None)
    ran = 0
    while done < n_total:
        study.sampler = _sampler(plan.recipe.seed, done)
        batch = [study.ask(dists) for _ in range(min(jobs, n_total - done))]
        _evaluate_batch(plan, study, batch, evaluate, base)
        ran += len(batch)
        done += len(batch)
        write_candidates(plan, study)
        if on_progress is not None:
            for t in batch:
                on_progress(done, n_total, study.trials[t.number])
    write_candidates(plan, study)
    return StudyState(study, score_rows(base), ran, recovered)


def candidate_rows(study: optuna.study.Study) -> list[dict[str, Any]]:
    """One row per finished candidate: number, state, value, parameters, score, error."""
    return [
        {
            "number": t.number, "state": t.state.name.lower(), "value": t.value,
            "params": t.params, "score": t.user_attrs.get("score"),
            "scenarios_done": t.user_attrs.get("scenarios_done"),
            "intermediate": {str(k): v for k, v in sorted(t.intermediate_values.items())},
            **({"error": t.user_attrs["error"]} if "error" in t.user_attrs else {}),
        }
        for t in finished_trials(study)
    ]  # fmt: skip


def write_candidates(plan: TunePlan, study: optuna.study.Study) -> Path:
    """``<out>/candidates.jsonl`` from the study (temporary name, then renamed)."""
    text = "".join(json.dumps(r, default=str) + "\n" for r in candidate_rows(study)).encode()
    return write_atomic(plan.out_dir / "candidates.jsonl", lambda fh: fh.write(text))


@contextmanager
def study_dir(plan: TunePlan) -> Iterator[Path]:
    """Create the study directory, hold its lock and check its identity while the block runs.

    Raises:
        RecipeError: the directory holds another study or unrelated files.
        WriterError: another process holds the lock.
    """
    out = plan.out_dir
    if out.exists() and not out.is_dir():
        msg = f"-o {out}: exists and is not a directory"
        raise RecipeError(msg)
    out.mkdir(parents=True, exist_ok=True)
    with lock_run_dir(out):
        _check_identity(plan)
        yield out
