"""The paper's real-robot scenarios R1-R4: registry, lookup, trial specs and their recipe."""

from __future__ import annotations

from pathlib import Path

import pytest

from nrtool.errors import ConfigError
from nrtool.experiments.params import resolve_params
from nrtool.experiments.recipe import load_recipe, validate_recipe
from nrtool.experiments.scenarios import (
    SPEEDS,
    get_scenario,
    iter_scenarios,
    paper_scenarios,
    real_scenarios,
)

REPO = Path(__file__).resolve().parents[3]


def test_real_scenarios_follow_the_papers_table() -> None:
    got = [(s.id, s.role, s.task, s.background, s.obstacle, s.speed) for s in real_scenarios()]
    assert got == [
        ("R1", "real", 1, "lab1", "wooden_block", None),
        ("R2", "real", 2, "lab2", "hand", "medium"),
        ("R3", "real", 2, "lab2", "metal_bar", "medium"),
        ("R4", "real", 2, "lab2", "wooden_block", "medium"),
    ]
    assert [s.id for s in iter_scenarios("real")] == ["R1", "R2", "R3", "R4"]
    assert len(paper_scenarios()) == 32  # 0-31 unchanged; R1-R4 are their own list
    assert [s.id for s in iter_scenarios("all")][32:36] == ["R1", "R2", "R3", "R4"]
    assert real_scenarios()[0].description == "Task 1, Lab1, wood, wooden_block"


@pytest.mark.parametrize("key", ["R1", "r1", " R3 "])
def test_real_ids_resolve(key: str) -> None:
    assert get_scenario(key).id == key.strip().upper()


def test_unknown_real_id_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match=r"paper id 0-31 or R1-R4"):
        get_scenario("R5")
    with pytest.raises(ConfigError, match=r"Did you mean 'R4'"):  # matched in any case
        get_scenario("RR4")


def test_real_trial_specs() -> None:
    r1 = get_scenario("R1").trial_spec()
    (ob,) = r1.scene.obstacles
    assert r1.task == 1 and r1.scene.background == "lab1"
    assert ob.shape == "wooden_block" and ob.motion is None and ob.stand  # placed on a surface
    assert r1.name == "scenario-R1"
    for sid, shape in (("R2", "hand"), ("R3", "metal_bar"), ("R4", "wooden_block")):
        spec = get_scenario(sid).trial_spec()
        (ob,) = spec.scene.obstacles
        assert spec.task == 2 and spec.scene.background == "lab2"
        assert ob.shape == shape and not ob.stand
        assert ob.motion is not None and ob.motion.speed == SPEEDS["medium"]
    # the real scenarios use the simulated tasks' geometry: R4 crosses where scenario 19 does
    s19 = get_scenario("19").trial_spec().scene.obstacles[0]
    r4 = get_scenario("R4").trial_spec().scene.obstacles[0]
    assert r4.position == s19.position and r4.motion == s19.motion
    # the paper scenarios never get a stand
    assert not any(s.trial_spec().scene.obstacles[0].stand for s in paper_scenarios())


def test_real_recipe_validates() -> None:
    path = REPO / "recipes" / "paper" / "real.toml"
    recipe = load_recipe(path)
    assert recipe.name == "paper-real" and recipe.params == "paper-real"
    runs = validate_recipe(recipe)
    cells: dict[tuple[str, str], int] = {}
    for r in runs:
        key = (str(r.axes["variant"]), str(r.options["scenario"]))
        cells[key] = cells.get(key, 0) + 1
    assert cells == {
        **{("baseline", f"R{i}"): 10 for i in range(1, 5)},
        **{("snn", f"R{i}"): 30 for i in range(1, 5)},
    }
    assert {r.options["feedback"] for r in runs if r.axes["variant"] == "baseline"} == {"none"}
    quick = validate_recipe(load_recipe(path, quick=True))
    assert len(quick) == 8
    # the paper's real parameter set: K_p 2, K_d 5, K_i 5, delta_y 0.02 m, theta 45
    p = resolve_params("paper-real")
    pid = p.loop.motion.pid
    assert (pid.kp, pid.kd, pid.ki, p.loop.motion.delta_y) == (2.0, 5.0, 5.0, 0.02)
    assert p.feedback.emulate["theta"] == 45.0
    make = (REPO / "Makefile").read_text()
    (line,) = [ln for ln in make.splitlines() if ln.startswith("PAPER_TRIALS")]
    assert "real" in line.split()


@pytest.mark.slow
@pytest.mark.sim
def test_real_trial_runs_end_to_end() -> None:
    from nrtool.experiments.trial import build_trial, run_setup

    res = run_setup(
        build_trial(get_scenario("R3"), "snn", "paper-real", 0, overrides=["motion.timeout_s=4"])
    )
    assert len(res.trajectory) > 10
    assert res.trajectory.pair_names  # the metal bar is a collision candidate


def test_task2_crossing_is_timed_with_the_trials_motion_parameters() -> None:
    # paper-real's PID gains bring the baseline arm to the crossing point sooner than
    # paper-sim's, so its obstacles must start nearer the path; paper-sim's stay put
    sc = get_scenario("R3")
    default = sc.trial_spec().scene.obstacles[0].position
    sim = sc.trial_spec(motion=resolve_params("paper-sim", ()).loop.motion)
    real = sc.trial_spec(motion=resolve_params("paper-real", ()).loop.motion)
    assert sim.scene.obstacles[0].position == default
    back_default = abs(default[1] - sc.geometry.start[1])
    back_real = abs(real.scene.obstacles[0].position[1] - sc.geometry.start[1])
    assert back_real < 0.8 * back_default
