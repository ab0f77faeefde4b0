"""``nrtool tune`` with a fake objective (no simulator): space, refusals, seeds, resume, pruning,
selection, registration and the report page."""

from __future__ import annotations

import json
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import pytest

from nrtool.core.config import load_toml, parse_override
from nrtool.errors import RecipeError, WriterError
from nrtool.experiments import params as params_mod
from nrtool.experiments.recipe import expand_recipe, recipe_from_dict
from nrtool.experiments.tune import finished_trials, open_study, run_study, study_dir
from nrtool.experiments.tune_plan import BASE, TrialOutcome, TrialTask, TunePlan, plan_tune
from nrtool.experiments.tune_select import importances, run_tune
from nrtool.experiments.tune_space import ObjectiveRule, Score, objective, parse_space, score_rows
from nrtool.reporting.tune_report import TUNE_FIGURES

THETA = "emulate.theta"


def recipe_dict(**tune: Any) -> dict[str, Any]:
    t: dict[str, Any] = {
        "n_trials": 6, "scenarios": ["1", "2", "3"], "seeds": [0, 1], "validation": "4..5",
        "top_k": 3, "register_as": "fake_tuned", "pruner": "none",
        "space": {THETA: {"low": 10, "high": 60}, "snn.r_on_hz": {"low": 20.0, "high": 400.0,
                                                                 "log": True}},
    }  # fmt: skip
    t.update(tune)
    return {"name": "fake", "kind": "tune", "seed": 3, "params": "paper-sim",
            "set": {"motion.timeout_s": 12.0}, "tune": t}  # fmt: skip


def make_plan(tmp_path: Path, name: str = "study", **tune: Any) -> TunePlan:
    rec = recipe_from_dict(recipe_dict(**tune), tmp_path / "fake.toml")
    return plan_tune(rec, tmp_path / name)


class FakeEngine:
    """Metrics from the candidate's θ: success near θ = 30, T grows with the distance."""

    def __init__(self, stop_at: int | None = None, center: float = 30.0) -> None:
        self.tasks: list[TrialTask] = []
        self.stop_at = stop_at
        self.center = center

    def __call__(self, tasks: Sequence[TrialTask]) -> Iterator[TrialOutcome]:
        for task in tasks:
            if self.stop_at is not None and task.candidate == self.stop_at:
                raise KeyboardInterrupt  # the process is killed while this candidate runs
            self.tasks.append(task)
            ov = {".".join(k): v for k, v in (parse_override(i) for i in task.overrides)}
            theta = float(ov.get(THETA, 20.0))
            # scenario 1 is harsh for far-off θ (what the pruner should notice first)
            width = 6.0 if task.scenario == "1" else 12.0
            s = int(abs(theta - self.center) < width + task.seed)
            t = 10.0 + abs(theta - self.center) / 10.0
            metrics = {"S": s, "T": t, "l_Y": 1.0, "acc_mean": 0.5, "d_G": 0.01,
                       "N_collisions": 1 - s, "reason": "goal"}  # fmt: skip
            yield TrialOutcome(task.candidate, task.scenario, task.seed, metrics)

    def candidates(self) -> set[int]:
        return {t.candidate for t in self.tasks if t.candidate != BASE}


def params_of(plan: TunePlan) -> list[dict[str, Any]]:
    study = open_study(plan)
    return [t.params for t in sorted(finished_trials(study), key=lambda t: t.number)]


def test_space_parsing() -> None:
    space = parse_space({
        "emulate": {"theta": {"low": 10, "high": 60, "step": 2}},
        "snn.r_on_hz": {"low": 20.0, "high": 400.0, "log": True},
        "method": {"choices": ["m1", "m4"]},
    })  # fmt: skip
    by = {s.key: s for s in space}
    assert list(by) == ["emulate.theta", "snn.r_on_hz", "method"]
    assert by["emulate.theta"].kind == "int" and by["emulate.theta"].step == 2
    assert by["snn.r_on_hz"].kind == "float" and by["snn.r_on_hz"].log
    assert by["method"].choices == ("m1", "m4")


@pytest.mark.parametrize(
    ("spec", "expect"),
    [
        ({"low": 5, "high": 5}, "must be above low"),
        ({"low": 0.0, "high": 1.0, "log": True}, "log scale needs low > 0"),
        ({"low": 1, "hgh": 3}, "unknown key 'hgh'"),
        ({"choices": []}, "non-empty list"),
        ({"low": 1}, "give both low and high"),
        ({"choices": ["m1"], "low": 1}, "cannot be combined"),
    ],
)
def test_space_errors_name_the_key(tmp_path: Path, spec: dict[str, Any], expect: str) -> None:
    with pytest.raises(RecipeError) as info:
        recipe_from_dict(recipe_dict(space={THETA: spec}), tmp_path / "r.toml")
    text = str(info.value)
    assert expect in text and THETA in text and "\n" not in text


def test_space_value_checked_by_the_stage_config(tmp_path: Path) -> None:
    with pytest.raises(RecipeError, match=r"\[tune.space\] 'decode.t_act'"):
        make_plan(tmp_path, space={"decode.t_act": {"low": -5.0, "high": 0.5}})
    with pytest.raises(RecipeError, match="unknown key"):
        make_plan(tmp_path, space={"decode.tact": {"low": 0.1, "high": 0.5}})


@pytest.mark.parametrize(
    ("field", "ids", "role"),
    [("validation", ["4", "12"], "testing"), ("scenarios", "1..13", "testing"),
     ("scenarios", ["1", "t1-empty-box-red"], "grid")],
)  # fmt: skip
def test_testing_scenarios_refused(tmp_path: Path, field: str, ids: Any, role: str) -> None:
    with pytest.raises(RecipeError) as info:
        make_plan(tmp_path, **{field: ids})
    text = str(info.value)
    assert f"is a {role} scenario" in text and f"never touches {role}" in text
    assert "\n" not in text


def test_run_refuses_a_tune_recipe(tmp_path: Path) -> None:
    rec = recipe_from_dict(recipe_dict(), tmp_path / "fake.toml")
    with pytest.raises(RecipeError, match="run it with `nrtool tune"):
        expand_recipe(rec)


def test_objective_success_first() -> None:
    base = Score(9, 0.5, 10.0, 1.0, 0.5)
    rule = ObjectiveRule()
    one_more = Score(9, 6 / 9, 100.0, 10.0, 5.0)  # far slower and longer, one more success
    fewer = Score(9, 5 / 9, 5.0, 0.5, 0.25)
    assert objective(one_more, base, rule) > objective(fewer, base, rule)
    same_s_faster = Score(9, 0.5, 9.0, 1.0, 0.5)
    assert objective(same_s_faster, base, rule) == pytest.approx(0.5 + 0.01 * 0.1)


def test_the_clearance_term_rewards_margin_and_never_beats_a_success() -> None:
    base = Score(18, 15 / 18, 10.0, 1.0, 0.5, 0.15)
    rule = ObjectiveRule(w_t=0.005, w_ly=0.005, w_acc=0.005, w_clear=0.02)
    grazing = Score(18, 1.0, 8.0, 0.8, 0.5, 0.10)  # faster, shorter, closer
    wide = Score(18, 1.0, 10.0, 1.0, 0.5, 0.18)
    assert objective(wide, base, rule) > objective(grazing, base, rule)
    assert objective(wide, base, rule) == pytest.approx(1.0 + 0.02 * 0.2)
    # without the term (the default) the grazing detour wins, as in issue 13's study 1
    assert objective(grazing, base, ObjectiveRule()) > objective(wide, base, ObjectiveRule())
    one_less = Score(18, 17 / 18, 100.0, 10.0, 5.0, 1.0)
    worst_full = Score(18, 1.0, 100.0, 10.0, 5.0, 0.0)
    assert objective(worst_full, base, rule) > objective(one_less, base, rule)
    # rows without d_obs_min (studies made before the metric) leave the term out
    old = score_rows([{"S": 1, "T": 9.0, "l_Y": 1.0, "acc_mean": 0.5}])
    assert old.d_obs is None
    assert objective(old, base, rule) == pytest.approx(1.0 + 0.005 * 0.1)
    rows = [
        {"S": 1, "T": 9.0, "l_Y": 1.0, "acc_mean": 0.5, "d_obs_min": 0.1},
        {"S": 0, "T": 9.0, "l_Y": 1.0, "acc_mean": 0.5, "d_obs_min": None},
        {"S": 1, "T": 9.0, "l_Y": 1.0, "acc_mean": 0.5, "d_obs_min": 0.3},
    ]
    assert score_rows(rows).d_obs == pytest.approx(0.2)


def test_same_seed_same_candidates(tmp_path: Path) -> None:
    plans = [make_plan(tmp_path, name) for name in ("a", "b")]
    for plan in plans:
        with study_dir(plan):
            run_study(plan, FakeEngine())
    first, second = (params_of(p) for p in plans)
    assert len(first) == 6 and first == second
    other = plan_tune(
        recipe_from_dict({**recipe_dict(), "seed": 4}, tmp_path / "f.toml"), tmp_path / "c"
    )
    with study_dir(other):
        run_study(other, FakeEngine())
    assert params_of(other) != first


def test_resume_after_a_kill(tmp_path: Path) -> None:
    plan = make_plan(tmp_path, "killed")
    with study_dir(plan), pytest.raises(KeyboardInterrupt):
        run_study(plan, FakeEngine(stop_at=3))
    study = open_study(plan)
    assert len(finished_trials(study)) == 3
    assert [t.state.name for t in study.trials][-1] == "RUNNING"
    engine = FakeEngine()
    with study_dir(plan):
        state = run_study(plan, engine)
    assert state.recovered == 1 and state.ran == 3
    assert len(engine.candidates()) == 3  # only the rest ran
    assert not any(t.candidate == BASE for t in engine.tasks)  # the base set came from base.json
    straight = make_plan(tmp_path, "straight")
    with study_dir(straight):
        run_study(straight, FakeEngine())
    assert params_of(plan) == params_of(straight)  # same candidates as without the kill
    rows = (plan.out_dir / "candidates.jsonl").read_text().splitlines()
    assert len(rows) == 6


def test_pruning_after_the_first_scenario(tmp_path: Path) -> None:
    plan = make_plan(tmp_path, n_trials=12, pruner="median", pruner_startup=2)
    engine = FakeEngine()
    with study_dir(plan):
        state = run_study(plan, engine)
    pruned = [t for t in finished_trials(state.study) if t.state.name == "PRUNED"]
    assert pruned, "the median pruner pruned nothing"
    for t in pruned:
        scen = {x.scenario for x in engine.tasks if x.candidate == t.number}
        assert scen < {"1", "2", "3"}  # it stopped before the last scenario
        assert len(t.intermediate_values) == len(scen)


def test_select_register_and_resolve(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    plan = make_plan(tmp_path)
    sets = tmp_path / "recipes"
    result = run_tune(plan, FakeEngine(), register_dir=sets)
    val = json.loads((plan.out_dir / "validation.json").read_text())
    assert val["selected"] == result.selected["number"] and len(val["candidates"]) == 3
    best = max(val["candidates"], key=lambda r: (r["objective"], r["tuning"], -r["number"]))
    assert best["number"] == result.selected["number"]
    path = sets / "fake_tuned.toml"
    assert result.registered == path
    prov = load_toml(path)["provenance"]
    assert prov["tool"] == "nrtool tune" and prov["trial"] == best["number"]
    assert prov["study"] == f"{plan.db_path}:{plan.study_name}"
    assert prov["n_candidates"] == 6 and prov["selected_on"] == "validation 4-5"
    assert set(prov["validation"]) == {str(r["number"]) for r in val["candidates"]}
    assert prov["git"] and prov["date"]
    # registered without an edit of params.py: found in the sets' folder by its provenance
    for f in ("paper-sim", "spec-defaults"):
        (sets / f"{f}.toml").write_bytes((params_mod.RECIPES_DIR / f"{f}.toml").read_bytes())
    monkeypatch.setattr(params_mod, "RECIPES_DIR", sets)
    assert "fake_tuned" in params_mod.PARAMETER_SETS
    got = params_mod.resolve_params("fake_tuned")
    want = params_mod.resolve_params("paper-sim", plan.items(result.selected["params"]))
    assert got.loop == want.loop and got.feedback == want.feedback
    assert float(got.feedback.emulate["theta"]) == result.selected["params"][THETA]
    with pytest.raises(WriterError, match="--force replaces it"):
        run_tune(plan, FakeEngine(), register_dir=sets)
    run_tune(plan, FakeEngine(), register_dir=sets, force=True)
    with pytest.raises(WriterError, match="hand-registered"):
        run_tune(make_plan(tmp_path, register_as="paper-sim"), FakeEngine(), register_dir=sets)


def test_a_base_set_that_stays_best_is_not_replaced(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The base set takes part in the selection: nothing better found, nothing registered."""
    sets = tmp_path / "recipes"
    engine = FakeEngine(center=20.0)  # the optimum is paper-sim's own θ = 20
    result = run_tune(make_plan(tmp_path), engine, register_dir=sets)
    assert not result.beats_base and result.registered is None
    assert not (sets / "fake_tuned.toml").exists()
    val = json.loads((result.plan.out_dir / "validation.json").read_text())
    assert val["beats_base"] is False and val["register_if"] == "beats_base"
    assert val["base"]["objective"] == pytest.approx(val["base"]["S"]) == 1.0
    assert result.selected["objective"] < val["base"]["objective"]
    assert "the base set stays best on validation" in result.report.read_text()
    from nrtool.cli.tune import _summary, result_json

    _summary(result)  # the command's closing line names the reason and the way out, verbatim
    out = " ".join(capsys.readouterr().out.split())
    assert "not registered: the base set paper-sim stays best on validation" in out
    assert '[tune] register_if = "always" registers the best candidate anyway' in out
    assert result_json(result)["beats_base"] is False and result_json(result)["registered"] is None
    # register_if = "always" registers the best candidate anyway and says it lost
    always = make_plan(tmp_path, "always", register_if="always")
    assert always.study_hash == result.plan.study_hash  # the rule does not change the study
    res2 = run_tune(always, FakeEngine(center=20.0), register_dir=sets)
    assert res2.registered == sets / "fake_tuned.toml"
    prov = load_toml(sets / "fake_tuned.toml")["provenance"]
    assert prov["beats_base"] is False and prov["base_validation_objective"] == 1.0
    # the usual case: a better candidate is registered with beats_base = true
    res3 = run_tune(make_plan(tmp_path, "better"), FakeEngine(), register_dir=tmp_path / "s3")
    assert res3.beats_base and res3.registered is not None
    assert load_toml(res3.registered)["provenance"]["beats_base"] is True


def test_report_page_written(tmp_path: Path) -> None:
    plan = make_plan(tmp_path)
    result = run_tune(plan, FakeEngine(), register=False)
    html = result.report.read_text()
    assert result.report == plan.out_dir / "tune.html"
    for name in TUNE_FIGURES:
        assert (plan.out_dir / name).stat().st_size > 1000
        assert f'src="{name}"' in html
    assert html.count("<tr") == 1 + 1 + 3  # header, base set, top-3 candidates
    assert f"#{result.selected['number']}" in html
    assert result.registered is None


def test_importances_fall_back(tmp_path: Path) -> None:
    plan = make_plan(tmp_path, n_trials=1, top_k=1)
    result = run_tune(plan, FakeEngine(), register=False)
    imp, why = importances(result.state.study)
    assert imp is None and "at least 2" in why
    assert (plan.out_dir / "tune_importances.png").exists()


def test_other_study_directory_refused(tmp_path: Path) -> None:
    plan = make_plan(tmp_path, "shared")
    with study_dir(plan):
        pass
    other = plan_tune(
        recipe_from_dict({**recipe_dict(), "seed": 9}, tmp_path / "f.toml"), tmp_path / "shared"
    )
    with pytest.raises(RecipeError, match="holds another study"), study_dir(other):
        pass
