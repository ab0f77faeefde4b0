"""The ``[tune]`` table of a recipe of kind ``tune``: search space, scenarios and the objective.

A tune recipe (run by ``nrtool tune RECIPE``, :mod:`nrtool.experiments.tune`)::

    name = "tune_task1"
    kind = "tune"
    seed = 0                          # seeds the TPE sampler
    params = "paper-sim"              # the base set: candidates are dotted overrides on it

    [set]                             # fixed overrides of every trial (base set included)
    "motion.timeout_s" = 30.0

    [tune]
    n_trials = 120                    # candidates (Optuna trials) of the study
    scenarios = ["1", "2", "3"]       # tuning scenarios (default 1-3)
    seeds = "0..2"                    # trial seeds per tuning scenario (list or "a..b")
    validation = "4..11"              # validation scenarios (default 4-11)
    validation_seeds = "0..2"         # default: the tuning seeds
    top_k = 5                         # best candidates re-run on the validation scenarios
    register_as = "tuned_task1_auto"  # the parameter set the winner is registered as
    feedback = "snn"

    [tune.space]                      # dotted stage keys → a range or choices
    "emulate.theta" = {low = 10, high = 60, step = 1}
    "snn.r_on_hz" = {low = 20, high = 400, log = true}
    method = {choices = ["m1", "m4"]}

    [tune.objective]                  # weights of the secondary criteria (default 0.01)
    w_t = 0.01
    w_ly = 0.01
    w_acc = 0.01
    w_clear = 0.0                     # margin to the obstacle (default 0)

**Objective** (:func:`objective`), maximised: success first, then the paper's secondary
criteria relative to the base set run on the same trials::

    J = S − w_t·c(T/T_base − 1) − w_ly·c(l_Y/l_base − 1) − w_acc·c(acc/acc_base − 1)
          + w_clear·c(d_obs/d_obs_base − 1)

``S`` is the success rate over the trials, ``T``, ``l_Y`` and ``acc`` the means over the same
trials of the execution time [s], the path length [m] and the mean |acceleration| [m/s²] of
the end effector (the safety proxy), each trial counted (a failed trial's T is its timeout);
``c`` clips to [−1, 1]. With the default weights the secondary terms add up to at most ±0.03,
less than one success in up to 33 trials, so a candidate with more successes always wins and
the ratios only break ties between equal success counts (faster, shorter, smoother first).
``d_obs`` is the mean closest approach of the tool to the obstacle's centre (``d_obs_min`` of
:func:`~nrtool.metrics.trajectory.trial_metrics`); ``w_clear`` (default 0) rewards margin.
Why it exists: with T and l_Y alone, a study whose candidates saturate the tuning scenarios
prefers the shortest detour, i.e. the one that grazes the obstacle (issue 13, study 1), and
such a set generalises worst. Keep ``w_t + w_ly + w_acc + w_clear`` below 1/n (n trials) for
success to stay first.

The testing scenarios (role ``testing``, :mod:`nrtool.experiments.scenarios`) are refused
anywhere in a tune recipe (:func:`check_scenarios`): tuning never touches them; so are the
other held-out roles (:data:`HELD_OUT_ROLES`: the simulated real-robot scenarios and the grid
that the unseen-grid check draws from).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from pydantic import Field, field_validator, model_validator

from nrtool.core.config import StageConfig
from nrtool.errors import ConfigError, RecipeError
from nrtool.experiments.scenarios import get_scenario

__all__ = [
    "DEFAULT_TUNING",
    "DEFAULT_VALIDATION",
    "HELD_OUT_ROLES",
    "ObjectiveRule",
    "ParamSpec",
    "Score",
    "TuneOptions",
    "check_scenarios",
    "objective",
    "parse_space",
    "score_rows",
]

#: The paper's tuning scenarios (Appendix B).
DEFAULT_TUNING: tuple[str, ...] = ("1", "2", "3")
#: The paper's validation scenarios.
DEFAULT_VALIDATION: tuple[str, ...] = tuple(str(i) for i in range(4, 12))
#: Scenario roles a tune recipe refuses: what the results are judged on (the paper's testing
#: scenarios, the simulated real-robot ones, the grid the unseen-grid check draws from).
HELD_OUT_ROLES: tuple[str, ...] = ("testing", "real", "grid")
#: Most candidates of one study, trial seeds per scenario.
MAX_TRIALS = 100_000
MAX_SEEDS = 1000


def _int_list(v: Any, what: str) -> Any:
    """``"a..b"`` (inclusive) or a scalar → a list; lists pass (pydantic checks the items)."""
    if isinstance(v, str) and ".." in v:
        a, _, b = v.partition("..")
        try:
            lo, hi = int(a), int(b)
        except ValueError:
            msg = f"{what}: expected a list or an integer range 'a..b', got {v!r}"
            raise ValueError(msg) from None
        if hi < lo:
            msg = f"{what}: range {v!r} is descending (write 'low..high')"
            raise ValueError(msg)
        return list(range(lo, hi + 1))
    return v if isinstance(v, list) else [v]


class ObjectiveRule(StageConfig):
    """``[tune.objective]``: weights of the secondary criteria (module docstring).

    Attributes:
        w_t: weight of T/T_base − 1 (execution time).
        w_ly: weight of l_Y/l_base − 1 (path length).
        w_acc: weight of acc/acc_base − 1 (mean |acceleration|, the safety proxy).
        w_clear: weight of d_obs/d_obs_base − 1 (closest approach to the obstacle), *added*:
            a larger margin ranks higher. Default 0 (the rule before it existed).
    """

    rule: Literal["success-then-ratios"] = "success-then-ratios"
    w_t: float = Field(0.01, ge=0, le=1, allow_inf_nan=False)
    w_ly: float = Field(0.01, ge=0, le=1, allow_inf_nan=False)
    w_acc: float = Field(0.01, ge=0, le=1, allow_inf_nan=False)
    w_clear: float = Field(0.0, ge=0, le=1, allow_inf_nan=False)


class TuneOptions(StageConfig):
    """``[tune]``: the study of a recipe of kind ``tune`` (module docstring).

    Attributes:
        space: dotted stage key → ``{low, high[, step][, log]}`` or ``{choices = [...]}``.
        n_trials: candidates of the study (a resumed study runs only the rest).
        scenarios: tuning scenario ids.
        seeds: trial seeds of every tuning scenario.
        validation: validation scenario ids.
        validation_seeds: trial seeds of every validation scenario (None: ``seeds``).
        top_k: best completed candidates re-run on the validation scenarios.
        register_as: name of the parameter set the winner is registered as (``recipes/NAME.toml``).
        feedback: the trials' feedback mode.
        pruner: ``median`` (Optuna's median pruner after each tuning scenario) or ``none``.
        pruner_startup: candidates completed before the pruner prunes.
        objective: the weights of the objective (:class:`ObjectiveRule`).
        register_if: ``beats_base`` registers the winner only when its validation objective is
            above the base set's on the same trials (the base set takes part in the
            selection: a study that found nothing better says so and registers nothing);
            ``always`` registers the best candidate regardless.
    """

    space: dict[str, Any] = Field(min_length=1)
    n_trials: int = Field(100, ge=1, le=MAX_TRIALS)
    scenarios: list[str] = Field(default_factory=lambda: list(DEFAULT_TUNING), min_length=1)
    seeds: list[int] = Field(default_factory=lambda: [0], min_length=1, max_length=MAX_SEEDS)
    validation: list[str] = Field(default_factory=lambda: list(DEFAULT_VALIDATION), min_length=1)
    validation_seeds: list[int] | None = Field(None, min_length=1, max_length=MAX_SEEDS)
    top_k: int = Field(5, ge=1, le=1000)
    register_as: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9._-]*$", max_length=80)
    feedback: str = "snn"
    pruner: Literal["median", "none"] = "median"
    pruner_startup: int = Field(5, ge=0, le=MAX_TRIALS)
    objective: ObjectiveRule = Field(default_factory=ObjectiveRule)
    register_if: Literal["beats_base", "always"] = "beats_base"

    @field_validator("scenarios", "validation", mode="before")
    @classmethod
    def _ids(cls, v: Any) -> Any:
        # paper ids are numbers; "4..11" is the range of paper ids
        vals = _int_list(v, "scenario list")
        return [str(x) if isinstance(x, int) and not isinstance(x, bool) else x for x in vals]

    @field_validator("seeds", "validation_seeds", mode="before")
    @classmethod
    def _seeds(cls, v: Any) -> Any:
        return None if v is None else _int_list(v, "seeds")

    @model_validator(mode="after")
    def _check(self) -> TuneOptions:
        parse_space(self.space)  # errors name the key
        for what, ids in (("scenarios", self.scenarios), ("validation", self.validation)):
            if len(set(ids)) != len(ids):
                msg = f"{what}: a scenario is listed twice in {ids}"
                raise ValueError(msg)
        if len(set(self.seeds)) != len(self.seeds):
            msg = f"seeds: a seed is listed twice in {self.seeds}"
            raise ValueError(msg)
        return self

    @property
    def val_seeds(self) -> list[int]:
        """The validation trial seeds (``validation_seeds``, else ``seeds``)."""
        return list(self.validation_seeds or self.seeds)


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """One dimension of the search space.

    Attributes:
        key: the dotted stage key (``emulate.theta``), a ``--set`` key of the trial.
        kind: ``float``, ``int`` (low, high and step integers) or ``categorical``.
        low: lower bound (inclusive; None for categorical).
        high: upper bound (inclusive).
        step: grid step (None: continuous).
        log: sample on a log scale (low > 0).
        choices: the values of a categorical dimension.
    """

    key: str
    kind: Literal["float", "int", "categorical"]
    low: float | None = None
    high: float | None = None
    step: float | None = None
    log: bool = False
    choices: tuple[Any, ...] = ()


_RANGE_KEYS = {"low", "high", "step", "log"}


def _is_leaf(v: Any) -> bool:
    return isinstance(v, Mapping) and bool(set(v) & (_RANGE_KEYS | {"choices"}))


def _flatten_space(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Dotted keys down to the range/choices tables (``emulate.theta = {...}`` unquoted)."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, Mapping) and not _is_leaf(v):
            out.update(_flatten_space(v, key))
        else:
            out[key] = v
    return out


def _number(v: Any, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        msg = f"{what}: expected a finite number, got {v!r}"
        raise ValueError(msg)
    return float(v)


def _one(key: str, spec: Any) -> ParamSpec:
    where = f"space {key!r}"
    if not _is_leaf(spec):
        msg = f"{where}: expected {{low = A, high = B}} (step, log optional) or {{choices = […]}}"
        raise ValueError(msg)
    extra = set(spec) - _RANGE_KEYS - {"choices"}
    if extra:
        msg = f"{where}: unknown key {sorted(extra)[0]!r} (low, high, step, log or choices)"
        raise ValueError(msg)
    if "choices" in spec:
        if set(spec) != {"choices"}:
            msg = f"{where}: choices cannot be combined with low/high/step/log"
            raise ValueError(msg)
        ch = spec["choices"]
        if not isinstance(ch, list) or not ch:
            msg = f"{where}: choices must be a non-empty list"
            raise ValueError(msg)
        if any(not isinstance(c, str | int | float | bool) for c in ch):
            msg = f"{where}: choices are strings, numbers or booleans"
            raise ValueError(msg)
        if len({repr(c) for c in ch}) != len(ch):
            msg = f"{where}: a choice is listed twice"
            raise ValueError(msg)
        return ParamSpec(key, "categorical", choices=tuple(ch))
    if "low" not in spec or "high" not in spec:
        msg = f"{where}: give both low and high"
        raise ValueError(msg)
    low, high = _number(spec["low"], f"{where} low"), _number(spec["high"], f"{where} high")
    if high <= low:
        msg = f"{where}: high ({high:g}) must be above low ({low:g})"
        raise ValueError(msg)
    log = spec.get("log", False)
    if not isinstance(log, bool):
        msg = f"{where}: log is true or false"
        raise ValueError(msg)  # noqa: TRY004 - pydantic reports ValueError as a field error
    step = None if spec.get("step") is None else _number(spec["step"], f"{where} step")
    if step is not None and step <= 0:
        msg = f"{where}: step must be > 0"
        raise ValueError(msg)
    if log and low <= 0:
        msg = f"{where}: a log scale needs low > 0"
        raise ValueError(msg)
    if log and step is not None and step != 1:
        # Optuna samples log-scaled dimensions without a grid (integers: step 1 only)
        msg = f"{where}: log = true takes no step (or step = 1 for integers)"
        raise ValueError(msg)
    ints = all(isinstance(spec[k], int) for k in ("low", "high")) and (
        step is None or isinstance(spec.get("step"), int)
    )
    if ints:
        return ParamSpec(key, "int", low, high, None if step is None else step, log)
    return ParamSpec(key, "float", low, high, None if log else step, log)


def parse_space(space: Mapping[str, Any]) -> list[ParamSpec]:
    """The search space of ``[tune.space]`` in key order (nested tables flattened).

    Raises:
        ValueError: a malformed dimension (the message names the key); pydantic turns it into
            a field error of ``[tune]``.
    """
    flat = _flatten_space(space)
    if not flat:
        msg = "space: give at least one parameter"
        raise ValueError(msg)
    return [_one(k, v) for k, v in flat.items()]


def check_scenarios(opts: TuneOptions, where: str) -> None:
    """Every scenario id exists and none is a testing scenario.

    Raises:
        RecipeError: one line naming the recipe, the list and the scenario.
    """
    for what, ids in (("scenarios", opts.scenarios), ("validation", opts.validation)):
        for sid in ids:
            try:
                sc = get_scenario(sid)
            except ConfigError as err:
                msg = f"{where}: [tune] {what}: {err}"
                raise RecipeError(msg) from None
            if sc.role in HELD_OUT_ROLES:
                msg = (
                    f"{where}: [tune] {what}: scenario {sid!r} is a {sc.role} scenario; tune never "
                    f"touches {sc.role} scenarios (use tuning 1-3 and validation 4-11)"
                )
                raise RecipeError(msg)


@dataclass(frozen=True, slots=True)
class Score:
    """Means over a set of trials (what the objective is computed from).

    Attributes:
        n: trials.
        S: success rate [0, 1].
        T: mean execution time [s].
        l_y: mean path length l_Y [m].
        acc: mean of the trials' mean |acceleration| [m/s²].
        d_obs: mean closest approach of the tool to the obstacle's centre [m] over the trials
            that have it (``d_obs_min``); None when none has (rows of studies made before
            the metric existed, or scenes without an obstacle).
    """

    n: int
    S: float
    T: float
    l_y: float
    acc: float
    d_obs: float | None = None

    def as_dict(self) -> dict[str, float | None]:
        """JSON-ready."""
        return {
            "n": self.n, "S": self.S, "T": self.T, "l_Y": self.l_y, "acc": self.acc,
            "d_obs": self.d_obs,
        }  # fmt: skip


def score_rows(rows: Sequence[Mapping[str, Any]]) -> Score:
    """Means of ``S``, ``T``, ``l_Y``, ``acc_mean`` and ``d_obs_min`` over trial metric rows.

    Raises:
        ValueError: no rows.
    """
    if not rows:
        msg = "no trials to score"
        raise ValueError(msg)
    n = len(rows)

    def mean(key: str) -> float:
        return float(sum(float(r[key]) for r in rows) / n)

    d = [float(r["d_obs_min"]) for r in rows if r.get("d_obs_min") is not None]
    d_obs = float(sum(d) / len(d)) if d else None
    return Score(n, mean("S"), mean("T"), mean("l_Y"), mean("acc_mean"), d_obs)


def _ratio_term(value: float | None, base: float | None) -> float:
    if value is None or base is None or not base > 0 or not math.isfinite(value):
        return 0.0  # no reference (a zero-length base path): the term cannot rank
    return max(-1.0, min(1.0, value / base - 1.0))


def objective(score: Score, base: Score, rule: ObjectiveRule) -> float:
    """The scalar objective J of ``score`` against the base set's ``base`` (module docstring)."""
    return (
        score.S
        - rule.w_t * _ratio_term(score.T, base.T)
        - rule.w_ly * _ratio_term(score.l_y, base.l_y)
        - rule.w_acc * _ratio_term(score.acc, base.acc)
        + rule.w_clear * _ratio_term(score.d_obs, base.d_obs)
    )
