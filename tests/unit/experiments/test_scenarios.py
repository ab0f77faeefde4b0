from collections import Counter

import numpy as np
import pytest

from nrtool.errors import ConfigError
from nrtool.experiments.scenarios import (
    SPEEDS,
    Scenario,
    get_scenario,
    grid_scenarios,
    load_scenarios_toml,
    paper_scenarios,
    task_variables,
)


def test_paper_scenarios_and_roles():
    sc = paper_scenarios()
    assert [s.id for s in sc] == [str(i) for i in range(32)]
    roles = Counter(s.role for s in sc)
    assert roles == {"pre-tuning": 1, "tuning": 3, "validation": 8, "testing": 20}
    by_id = {s.id: s for s in sc}
    assert by_id["0"].role == "pre-tuning"
    assert by_id["0"].obstacle == "cracker_box"
    assert [by_id[str(i)].role for i in (1, 2, 3)] == ["tuning"] * 3
    assert all(by_id[str(i)].role == "validation" for i in range(4, 12))
    assert all(by_id[str(i)].role == "testing" for i in range(12, 32))
    s28 = by_id["28"]
    assert (s28.task, s28.background, s28.obstacle, s28.color, s28.speed) == (
        4,
        "store",
        "buckyball",
        "red",
        "high",
    )
    assert s28.speed_mps == 0.36
    # the paper: Task 2 and the kitchen are never seen in tuning or validation
    seen = [s for s in sc if s.role in ("tuning", "validation")]
    assert all(s.task != 2 and s.background != "kitchen" for s in seen)
    # at least N_s = 5 testing scenarios per task
    per_task = Counter(s.task for s in sc if s.role == "testing")
    assert per_task == {1: 5, 2: 5, 3: 5, 4: 5}


def test_grid_has_416_scenarios():
    grid = grid_scenarios()
    assert len(grid) == 416
    assert len({s.id for s in grid}) == 416
    assert Counter(s.task for s in grid) == {1: 64, 2: 192, 3: 16, 4: 144}
    assert {s.background for s in grid if s.task == 4} == {"empty", "store", "kitchen"}
    assert task_variables()["n_grid"] == 416
    assert SPEEDS == {"low": 0.09, "medium": 0.17, "high": 0.36}
    keys = {tuple(s.variables.values()) for s in grid}
    outside = [s.id for s in paper_scenarios() if tuple(s.variables.values()) not in keys]
    assert outside == ["0", "8"]  # cracker box; Task 4 in the office


def test_lookup():
    assert get_scenario("12").role == "testing"
    assert get_scenario("T1-Empty-Box-Red").task == 1
    with pytest.raises(ConfigError, match=r"unknown scenario.*Did you mean"):
        get_scenario("t1-empty-box-rde")


def test_speed_rules():
    with pytest.raises(ValueError, match="needs a speed"):
        Scenario(id="x", task=2, background="empty")
    with pytest.raises(ValueError, match="static obstacle"):
        Scenario(id="x", task=1, background="empty", speed="low")


def test_toml_custom_scenarios(tmp_path):
    p = tmp_path / "mine.toml"
    p.write_text(
        '[[scenario]]\nid = "near-rock"\ntask = 1\nbackground = "office"\nobstacle = "rock"\n'
        'color = "red"\n[scenario.geometry]\nobstacle_ahead = 0.30\n\n'
        '[[scenario]]\nid = "fast"\ntask = 2\nbackground = "kitchen"\nspeed = "high"\n'
    )
    sc = load_scenarios_toml(p)
    assert [s.id for s in sc] == ["near-rock", "fast"]
    assert sc[0].geometry.obstacle_ahead == 0.30
    assert sc[0].role == "custom"
    assert get_scenario("fast", sc).speed == "high"
    bad = tmp_path / "bad.toml"
    bad.write_text('[[scenario]]\nid = "a"\ntask = 1\nbackground = "empty"\ncolour = "red"\n')
    with pytest.raises(ConfigError, match=r"bad\.toml: scenario\[0\]: colour: unknown key"):
        load_scenarios_toml(bad)
    bad.write_text('[[scenario]]\nid = "a"\ntask = 1\nbackground = "garage"\n')
    with pytest.raises(ConfigError, match="background"):
        load_scenarios_toml(bad)
    bad.write_text('title = "x"\n')
    with pytest.raises(ConfigError, match="unknown top-level"):
        load_scenarios_toml(bad)


@pytest.mark.sim
def test_trial_specs_put_the_obstacle_on_the_baseline_path():
    t1 = get_scenario("12").trial_spec()
    ob = t1.scene.obstacles[0]
    assert ob.motion is None
    assert abs(ob.position[1]) < ob.size / 2
    assert t1.start[0] < ob.position[0] < t1.goal[0]
    t2 = get_scenario("17").trial_spec()
    ob2 = t2.scene.obstacles[0]
    assert ob2.motion is not None
    assert ob2.motion.speed == 0.36
    assert ob2.position[1] > 0.3  # starts outside the view, on the left
    assert ob2.motion.end[1] < 0
    t3 = get_scenario("22").trial_spec()
    assert t3.scene.table is not None
    assert t3.workspace_lo[2] == pytest.approx(0.22)
    assert t3.goal[2] > t3.workspace_lo[2]
    t4 = get_scenario("30").trial_spec()
    assert t4.goal == t4.start
    assert t4.variant == "start"
    assert t4.wait_for_obstacle
    assert np.isclose(t4.scene.obstacles[0].motion_end_s, 1.15 / 0.09)


@pytest.mark.sim
@pytest.mark.slow
def test_every_paper_scenario_baseline_collides(tmp_path):
    from nrtool.metrics import trial_metrics
    from nrtool.sim import run_trial

    for sc in paper_scenarios():
        m = trial_metrics(run_trial(sc.trial_spec(), asset_dir=tmp_path).trajectory)
        assert m["N_collisions"] >= 1, sc.id
        assert m["S"] == 0, sc.id
