"""A tune recipe resolved into its study, and one closed-loop trial of a candidate as a task.

:func:`plan_tune` validates everything a tune recipe names before anything runs (the search
space against the stages' configs at its bounds and choices, the scenarios and their roles,
the base set) and chooses the study directory and name. :func:`run_trial_task` is one trial of
one candidate, the unit the engines of :mod:`nrtool.experiments.parallel` run: the trial API
(:func:`~nrtool.experiments.trial.build_trial` and :func:`~nrtool.experiments.trial.run_setup`)
with the candidate as dotted overrides on the base set, scored by
:func:`nrtool.metrics.trajectory.trial_metrics`. It writes nothing (a Ray worker's files would
stay on its node): it returns the metrics the objective needs.

The study's identity (:attr:`TunePlan.study_hash`) is the recipe's content hash without
``n_trials``, ``top_k``, ``register_as`` and ``register_if``: they do not change what a candidate
scores, so raising ``n_trials`` continues the same study.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from nrtool import __version__
from nrtool.core.hashing import short_digest
from nrtool.errors import NrtoolError, RecipeError
from nrtool.experiments.params import DEFAULT_PARAMS, PARAMETER_SETS, resolve_params
from nrtool.experiments.recipe import Recipe, canonical_json, canonical_recipe, flatten
from nrtool.experiments.recipe.sweep import override_item
from nrtool.experiments.runner import default_out_dir
from nrtool.experiments.scenarios import get_scenario
from nrtool.experiments.trial import FEEDBACKS, build_trial, run_setup
from nrtool.experiments.tune_space import ParamSpec, TuneOptions, check_scenarios, parse_space
from nrtool.metrics.trajectory import trial_metrics

__all__ = [
    "BASE",
    "TRIAL_KEYS",
    "TrialOutcome",
    "TrialTask",
    "TunePlan",
    "plan_tune",
    "run_trial_task",
]

#: Candidate number of the base set's trials.
BASE = -1
#: The metrics a trial returns (those the objective and the tables use).
TRIAL_KEYS = ("S", "T", "l_Y", "acc_mean", "d_G", "N_collisions", "reason", "d_obs_min")


@dataclass(frozen=True, slots=True)
class TrialTask:
    """One closed-loop trial of one candidate (picklable).

    Attributes:
        candidate: Optuna trial number, or :data:`BASE` for the base set.
        scenario: scenario id.
        seed: the trial's root seed.
        params: the base set's name or TOML path.
        overrides: ``KEY=VALUE`` items: the recipe's ``[set]``, then the candidate's values.
        feedback: the feedback mode.
    """

    candidate: int
    scenario: str
    seed: int
    params: str
    overrides: tuple[str, ...]
    feedback: str


@dataclass(frozen=True, slots=True)
class TrialOutcome:
    """What one trial returns: its task's key and metrics, or the error that stopped it.

    Attributes:
        candidate: the task's candidate.
        scenario: the task's scenario id.
        seed: the task's seed.
        metrics: :data:`TRIAL_KEYS` of :func:`~nrtool.metrics.trajectory.trial_metrics`
            (S 0/1, T [s], l_Y [m], acc_mean [m/s²], d_G [m], N_collisions, reason,
            d_obs_min [m] or None); empty on error.
        error: one line, or None.
    """

    candidate: int
    scenario: str
    seed: int
    metrics: dict[str, Any]
    error: str | None = None


def run_trial_task(task: TrialTask) -> TrialOutcome:
    """Run one trial (module docstring); errors come back as :attr:`TrialOutcome.error`."""
    try:
        setup = build_trial(
            get_scenario(task.scenario), task.feedback, task.params, task.seed,
            overrides=task.overrides,
        )  # fmt: skip
        result = run_setup(setup)
        m = trial_metrics(result.trajectory, delta_g=setup.loop.motion.delta_g)
    except NrtoolError as err:
        return TrialOutcome(task.candidate, task.scenario, task.seed, {}, str(err))
    except Exception as err:  # one broken trial must not stop the study
        return TrialOutcome(
            task.candidate, task.scenario, task.seed, {}, f"{type(err).__name__}: {err}"
        )
    return TrialOutcome(task.candidate, task.scenario, task.seed, {k: m[k] for k in TRIAL_KEYS})


@dataclass(frozen=True, slots=True)
class TunePlan:
    """A validated tune recipe and where its study lives.

    Attributes:
        recipe: the recipe.
        options: its ``[tune]`` table.
        space: the search space.
        params: the base set's name or resolved TOML path.
        set_items: the recipe's ``[set]`` as ``KEY=VALUE`` items (every trial gets them).
        study_hash: 16 hex digits of the study's identity (module docstring).
        out_dir: the study directory.
    """

    recipe: Recipe
    options: TuneOptions
    space: list[ParamSpec]
    params: str
    set_items: tuple[str, ...]
    study_hash: str
    out_dir: Path

    @property
    def study_name(self) -> str:
        """The Optuna study name: ``tune-<study hash>``."""
        return f"tune-{self.study_hash}"

    @property
    def db_path(self) -> Path:
        """The study's SQLite database ``<out>/study.db``."""
        return self.out_dir / "study.db"

    def items(self, values: dict[str, Any]) -> tuple[str, ...]:
        """The ``--set`` items of a candidate: ``[set]``, then its values (``{} ``: the base)."""
        return (*self.set_items, *(override_item(k, v) for k, v in values.items()))

    def tasks(
        self, candidate: int, values: dict[str, Any], scenarios: Sequence[str], seeds: Sequence[int]
    ) -> list[TrialTask]:
        """The trials of one candidate on ``scenarios`` × ``seeds`` (scenario outermost)."""
        items = self.items(values)
        fb = self.options.feedback
        return [
            TrialTask(candidate, sc, seed, self.params, items, fb)
            for sc in scenarios
            for seed in seeds
        ]


def _study_hash(recipe: Recipe) -> str:
    d = canonical_recipe(recipe)
    tune = dict(d.get("tune") or {})
    for key in ("n_trials", "top_k", "register_as", "register_if"):
        tune.pop(key, None)
    d["tune"] = tune
    d.pop("name", None)
    return short_digest(canonical_json({"study": d, "nrtool": __version__}), 16)


def _validate_space(plan_params: str, set_items: tuple[str, ...], space: list[ParamSpec],
                    where: str) -> None:  # fmt: skip
    """Each bound and choice of every dimension, alone on the base set and ``[set]``."""
    for spec in space:
        values: list[Any] = list(spec.choices) if spec.kind == "categorical" else []
        if spec.kind == "int":
            values = [int(spec.low or 0), int(spec.high or 0)]
        elif spec.kind == "float":
            values = [spec.low, spec.high]
        for v in values:
            try:
                resolve_params(plan_params, [*set_items, override_item(spec.key, v)])
            except NrtoolError as err:
                msg = f"{where}: [tune.space] {spec.key!r} = {v!r}: {err}"
                raise RecipeError(msg) from None


def plan_tune(recipe: Recipe, out_dir: Path | None = None, *, root: Path | None = None) -> TunePlan:
    """Validate a tune recipe and choose its study directory (nothing is written).

    Args:
        recipe: a recipe of kind ``tune``.
        out_dir: the study directory (default ``reports/runs/<name>/<study hash>``).
        root: the folder of the default directory instead of ``reports/runs``.

    Raises:
        RecipeError: another kind, a bad key, value, scenario (testing ones included) or base set.
    """
    where = recipe.where()
    if recipe.kind != "tune" or recipe.tune is None:
        msg = f"{where}: kind {recipe.kind!r}: nrtool tune runs recipes of kind 'tune'"
        raise RecipeError(msg)
    opts = recipe.tune
    check_scenarios(opts, where)
    if opts.feedback.strip().lower() not in FEEDBACKS:
        names = ", ".join(FEEDBACKS.names())
        msg = f"{where}: [tune] feedback {opts.feedback!r}: expected one of {names}"
        raise RecipeError(msg)
    params = DEFAULT_PARAMS
    if recipe.params is not None:
        if recipe.params in PARAMETER_SETS:
            params = recipe.params
        else:
            params = str(recipe.resolve_path(recipe.params, "params").resolve())
    set_items = tuple(override_item(k, v) for k, v in flatten(recipe.set).items())
    try:
        resolve_params(params, set_items)
    except NrtoolError as err:
        msg = f"{where}: [set]: {err}"
        raise RecipeError(msg) from None
    space = parse_space(opts.space)
    clash = sorted({s.key for s in space} & {i.partition("=")[0] for i in set_items})
    if clash:
        msg = f"{where}: [tune.space] {clash[0]!r} is also fixed in [set]; keep one"
        raise RecipeError(msg)
    _validate_space(params, set_items, space, where)
    digest = _study_hash(recipe)
    out = out_dir if out_dir is not None else default_out_dir(recipe, digest, root)
    return TunePlan(recipe, opts, space, params, set_items, digest, out)
