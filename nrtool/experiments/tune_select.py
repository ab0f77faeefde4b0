"""After the study: the top-k candidates on the validation scenarios, the winner, its set.

:func:`run_tune` is the whole of ``nrtool tune``: the study
(:func:`nrtool.experiments.tune.run_study`), then :func:`validate_candidates` (the best
``top_k`` completed candidates by tuning objective re-run on the validation scenarios, each
candidate's trials cached in ``validation/<number>.json``, the base set's in ``base.json``), the
selection (the best validation objective; ties: the better tuning objective, then the earlier
candidate), ``validation.json``, the registered set (:mod:`nrtool.experiments.tune_register`;
with ``register_if = "beats_base"`` only when the winner's validation objective is above the
base set's, whose objective on its own trials is its success rate) and the report page
(:mod:`nrtool.reporting.tune_report`). The testing scenarios are never
run (:func:`nrtool.experiments.tune_space.check_scenarios` refused them when the plan was made).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import optuna
from optuna.trial import FrozenTrial, TrialState

from nrtool.core.documents.jsonio import read_json, write_json
from nrtool.core.documents.manifest import now_utc
from nrtool.errors import NrtoolError
from nrtool.experiments.params import RECIPES_DIR
from nrtool.experiments.recipe import recipe_hash
from nrtool.experiments.tune import (
    Evaluator,
    StudyProgress,
    StudyState,
    base_rows,
    finished_trials,
    outcome_rows,
    run_study,
    study_dir,
)
from nrtool.experiments.tune_plan import TrialOutcome, TunePlan
from nrtool.experiments.tune_register import (
    check_registrable,
    full_values,
    git_text,
    register_set,
)
from nrtool.experiments.tune_space import objective, score_rows
from nrtool.reporting.tune_report import SCORE_COLUMNS, TuneReport, write_tune_report

__all__ = [
    "TuneResult",
    "ValidationProgress",
    "importances",
    "run_tune",
    "scenario_label",
    "select",
    "validate_candidates",
]

#: ``(candidates validated, candidates to validate)``
ValidationProgress = Callable[[int, int], None]


def scenario_label(ids: Sequence[str]) -> str:
    """``"4-11"`` for a run of consecutive paper ids, else the ids joined by commas."""
    if all(i.isdigit() for i in ids):
        nums = [int(i) for i in ids]
        if len(nums) > 1 and nums == list(range(nums[0], nums[0] + len(nums))):
            return f"{nums[0]}-{nums[-1]}"
    return ",".join(ids)


def _top(study: optuna.study.Study, k: int) -> list[FrozenTrial]:
    done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    return sorted(done, key=lambda t: (-float(t.value or 0.0), t.number))[:k]


def validate_candidates(
    plan: TunePlan,
    study: optuna.study.Study,
    evaluate: Evaluator,
    *,
    on_progress: ValidationProgress | None = None,
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The top-k candidates' validation rows (cached per candidate) and the base set's score.

    Returns:
        ``(base score as a dict, one row per candidate: number, params, tuning objective,
        validation objective, S, T, l_Y, acc, n, error)`` in tuning-rank order.
    """
    o = plan.options
    top = _top(study, o.top_k)
    base = score_rows(base_rows(plan, evaluate, "validation"))
    vdir = plan.out_dir / "validation"
    vdir.mkdir(exist_ok=True)
    todo = [t for t in top if not (vdir / f"{t.number}.json").exists()]
    if on_progress is not None:
        on_progress(len(top) - len(todo), len(top))
    need = len(o.validation) * len(o.val_seeds)
    got: dict[int, list[TrialOutcome]] = {t.number: [] for t in todo}
    tasks = [x for t in todo for x in plan.tasks(t.number, t.params, o.validation, o.val_seeds)]
    n_done = len(top) - len(todo)
    for out in evaluate(tasks):
        got[out.candidate].append(out)
        if len(got[out.candidate]) == need:
            errs = [x.error for x in got[out.candidate] if x.error]
            doc = {"error": errs[0]} if errs else {"rows": outcome_rows(got[out.candidate])}
            write_json(vdir / f"{out.candidate}.json", doc)
            n_done += 1
            if on_progress is not None:
                on_progress(n_done, len(top))
    rows = []
    for t in top:
        doc = read_json(vdir / f"{t.number}.json")
        row: dict[str, Any] = {"number": t.number, "params": t.params, "tuning": t.value}
        if "error" in doc:
            row |= {"objective": None, "error": doc["error"]}
        else:
            score = score_rows(doc["rows"])
            row |= {"objective": objective(score, base, o.objective), **score.as_dict()}
        rows.append(row)
    return base.as_dict() | {"objective": objective(base, base, o.objective)}, rows


def select(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The winner: best validation objective, then tuning objective, then the earlier number.

    Raises:
        NrtoolError: no candidate has a validation objective.
    """
    ok = [r for r in rows if r.get("objective") is not None]
    if not ok:
        msg = "validation: no candidate finished its validation trials; nothing to register"
        raise NrtoolError(msg)
    return max(ok, key=lambda r: (r["objective"], r["tuning"], -r["number"]))


def importances(study: optuna.study.Study) -> tuple[dict[str, float] | None, str]:
    """``optuna.importance.get_param_importances`` of the completed candidates, or why not."""
    done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if len(done) < 2:
        return None, f"{len(done)} completed candidate(s): importances need at least 2"
    try:
        imp = optuna.importance.get_param_importances(study)
    except (RuntimeError, ValueError, ZeroDivisionError) as err:
        return None, f"optuna could not compute importances: {err}"
    return {k: float(v) for k, v in imp.items()}, ""


@dataclass(frozen=True, slots=True)
class TuneResult:
    """What :func:`run_tune` did.

    Attributes:
        plan: the plan.
        state: the study after it ran.
        base: the base set's score on the validation trials.
        validation: the candidates' validation rows.
        selected: the winner's row.
        beats_base: whether the winner's validation objective is above the base set's.
        registered: the registered set's file, or None (``register=False``, or the base set
            stayed best under ``register_if = "beats_base"``).
        report: ``tune.html``.
        wall_s: wall time of this call [s].
    """

    plan: TunePlan
    state: StudyState
    base: dict[str, Any]
    validation: list[dict[str, Any]]
    selected: dict[str, Any]
    beats_base: bool
    registered: Path | None
    report: Path
    wall_s: float

    def counts(self) -> dict[str, int]:
        """Finished candidates per state (complete, pruned, fail)."""
        out = {"complete": 0, "pruned": 0, "fail": 0}
        for t in finished_trials(self.state.study):
            out[t.state.name.lower()] += 1
        return out


def run_tune(
    plan: TunePlan,
    evaluate: Evaluator,
    *,
    jobs: int = 1,
    register_dir: Path | None = None,
    register: bool = True,
    force: bool = False,
    on_study: StudyProgress | None = None,
    on_validation: ValidationProgress | None = None,
) -> TuneResult:
    """Study, validation, selection, registration and report (module docstring).

    Args:
        plan: the tune plan.
        evaluate: the engine (:data:`~nrtool.experiments.tune.Evaluator`).
        jobs: candidates per batch.
        register_dir: the sets' folder (default :data:`~nrtool.experiments.params.RECIPES_DIR`,
            where ``--params NAME`` finds them).
        register: write the set (False: select only).
        force: replace a set an earlier ``nrtool tune`` registered under the same name.
        on_study: progress of the study.
        on_validation: progress of the validation.

    Raises:
        WriterError: the set cannot be registered under its name (checked before the study).
        NrtoolError: the base set's trials failed, or no candidate could be validated.
    """
    t0 = time.perf_counter()
    o = plan.options
    target = register_dir if register_dir is not None else RECIPES_DIR
    if register:
        check_registrable(o.register_as, target, force=force)  # fail before hours of trials
    with study_dir(plan) as out:
        state = run_study(plan, evaluate, jobs=jobs, on_progress=on_study)
        base, rows = validate_candidates(plan, state.study, evaluate, on_progress=on_validation)
        best = select(rows)
        beats = float(best["objective"]) > float(base["objective"])
        n_cand = len(finished_trials(state.study))
        label = f"validation {scenario_label(o.validation)}"
        write_json(out / "validation.json", {
            "selected_on": label, "scenarios": o.validation, "seeds": o.val_seeds,
            "objective": o.objective.model_dump(mode="json"), "base": base, "candidates": rows,
            "selected": best["number"], "n_candidates": n_cand, "beats_base": beats,
            "register_if": o.register_if,
        })  # fmt: skip
        registered = None
        if register and (beats or o.register_if == "always"):
            prov = {
                "study": f"{plan.db_path}:{plan.study_name}",
                "trial": best["number"],
                "n_candidates": n_cand,
                "selected_on": label,
                "tuned_on": f"tuning {scenario_label(o.scenarios)}, seeds {o.seeds}",
                "base": plan.params,
                "recipe": plan.recipe.source or plan.recipe.name,
                "recipe_hash": recipe_hash(plan.recipe),
                "objective": o.objective.model_dump(mode="json"),
                "tuning_objective": best["tuning"],
                "validation_objective": best["objective"],
                "base_validation_objective": base["objective"],
                "beats_base": beats,
                "date": now_utc(),
                "git": git_text(),
                "validation": {
                    str(r["number"]): {k: r[k] for k in SCORE_COLUMNS
                                       if r.get(k) is not None}
                    for r in rows
                },
            }  # fmt: skip
            full = full_values(plan.params, plan.items(best["params"]))
            registered = register_set(o.register_as, full, prov, target, force=force)
        imp, why = importances(state.study)
        report = write_tune_report(out, TuneReport(
            title=plan.recipe.name, study=plan.study_name,
            history=[(t.number, t.state.name.lower(), t.value)
                     for t in finished_trials(state.study)],
            importances=imp, importances_note=why, validation=rows, base=base,
            selected=best["number"], selected_on=label, registered=registered,
        ))  # fmt: skip
    return TuneResult(
        plan, state, base, rows, best, beats, registered, report, time.perf_counter() - t0
    )
