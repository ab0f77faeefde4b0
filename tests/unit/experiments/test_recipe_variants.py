"""Recipe ``[variants]`` and ``[quick]``, the paper recipes' trial counts, the unseen-grid draw."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from nrtool.errors import RecipeError
from nrtool.experiments.recipe import canonical_recipe, expand_recipe, load_recipe, recipe_hash
from nrtool.experiments.scenarios import (
    get_scenario,
    paper_scenarios,
    unseen_grid_draw,
    with_obstacles_away,
)
from nrtool.experiments.trial import build_trial
from nrtool.experiments.trial_stats import perception_call_stats

REPO = Path(__file__).resolve().parents[3]
PAPER = REPO / "recipes" / "paper"

BASE = """
name = "v"
kind = "trials"
[trials]
feedback = "snn"
[sweep]
scenario = ["12", "13"]
trial_seed = "0..3"
[variants.baseline]
feedback = "none"
trial_seed = "0..1"
[variants.M4]
method = "m4"
"emulate.theta" = 0.3
[quick]
"sweep.trial_seed" = "0..0"
"variants.baseline.trial_seed" = "0..0"
"""


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "r.toml"
    p.write_text(text)
    return p


def test_variants_set_options_parameters_and_their_own_seeds(tmp_path: Path) -> None:
    runs = expand_recipe(load_recipe(write(tmp_path, BASE)))
    assert len(runs) == 2 * 2 + 2 * 4  # baseline: 2 seeds; M4: the recipe's 4
    base = [r for r in runs if r.axes["variant"] == "baseline"]
    m4 = [r for r in runs if r.axes["variant"] == "M4"]
    assert {r.options["feedback"] for r in base} == {"none"}
    assert sorted({r.seed for r in base}) == [0, 1]
    assert {r.options["feedback"] for r in m4} == {"snn"}
    assert all("emulate.theta=0.3" in r.overrides and 'method="m4"' in r.overrides for r in m4)
    assert runs[0].label == "variant-baseline_scenario-12_seed-0"  # variant is outermost


def test_quick_applies_its_items_under_another_name_and_is_not_hashed(tmp_path: Path) -> None:
    p = write(tmp_path, BASE)
    full, quick = load_recipe(p), load_recipe(p, quick=True)
    assert quick.name == "v_quick"
    assert len(expand_recipe(quick)) == 2 * 1 + 2 * 1
    assert recipe_hash(load_recipe(p, ["quick=true"])) == recipe_hash(quick)
    # the [quick] table itself does not change the full recipe's runs or hash
    p2 = write(tmp_path, BASE.replace('"0..0"\n"variants', '"0..1"\n"variants'))
    assert recipe_hash(load_recipe(p2)) == recipe_hash(full)
    assert "quick" not in canonical_recipe(full)


def test_a_recipe_without_quick_refuses_quick(tmp_path: Path) -> None:
    p = write(tmp_path, 'name = "x"\nkind = "trials"\n')
    with pytest.raises(RecipeError, match=r"r\.toml: --quick: this recipe has no \[quick\] table"):
        load_recipe(p, quick=True)


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        ('[sweep]\nvariant = ["nope"]\n[variants.a]\nfeedback = "none"\n', "'nope': not a variant"),
        ('[sweep]\nvariant = ["a"]\n', r"the recipe has no \[variants\] table"),
        ('[variants.a]\nvariant = "b"\n', "a variant cannot name variants"),
        ('[variants."bad name"]\nfeedback = "none"\n', "variant name 'bad name'"),
        ('[variants.a]\n"decode.nope" = 1\n', r"\[variants\.a\]"),
    ],
)
def test_bad_variants_fail_naming_them(tmp_path: Path, extra: str, match: str) -> None:
    p = write(tmp_path, 'name = "x"\nkind = "trials"\n' + extra)
    with pytest.raises(RecipeError, match=match):
        expand_recipe(load_recipe(p))


def test_a_variant_cannot_replace_an_axis_listed_before_it(tmp_path: Path) -> None:
    text = (
        'name = "x"\nkind = "trials"\n[sweep]\ntrial_seed = "0..2"\nvariant = ["a"]\n'
        '[variants.a]\ntrial_seed = "0..1"\n'
    )
    with pytest.raises(RecipeError, match="list 'variant' first"):
        expand_recipe(load_recipe(write(tmp_path, text)))


def test_set_variant_picks_variants(tmp_path: Path) -> None:
    runs = expand_recipe(load_recipe(write(tmp_path, BASE), ["variant=M4"]))
    assert {r.axes["variant"] for r in runs} == {"M4"}


# ------------------------------------------------------------------------ the paper recipes

PAPER_COUNTS = {
    # recipe: (runs, {feedback: runs}) as in the paper's protocol
    "testing": (1400, {"none": 600, "snn": 800}),
    "methods_s30": (280, {"none": 40, "snn": 240}),
    "decoding_s25": (160, {"none": 40, "snn": 40, "raw-events": 40, "random-events": 40}),
    "seeds_s31": (540, {"none": 60, "snn": 480}),
    "compute_times": (40, {"snn": 40}),
    "unseen_grid": (180, {"none": 60, "snn": 120}),
}


@pytest.mark.parametrize("name", sorted(PAPER_COUNTS))
def test_paper_recipes_have_the_papers_trial_counts(name: str) -> None:
    runs = expand_recipe(load_recipe(PAPER / f"{name}.toml"))
    n, per = PAPER_COUNTS[name]
    assert len(runs) == n
    assert dict(Counter(r.options["feedback"] for r in runs)) == per
    assert all(r.params == "paper-sim" for r in runs)


@pytest.mark.parametrize("name", sorted(PAPER_COUNTS))
def test_paper_quick_variants_run_one_trial_per_cell(name: str) -> None:
    full = expand_recipe(load_recipe(PAPER / f"{name}.toml"))
    quick = expand_recipe(load_recipe(PAPER / f"{name}.toml", quick=True))
    cells = Counter((r.axes.get("variant"), r.options["scenario"], r.param_values().get(
        "snn.weight_seed")) for r in quick)  # fmt: skip
    assert max(cells.values()) == 1
    assert len(quick) < len(full)


def test_methods_s30_theta_per_method() -> None:
    runs = expand_recipe(load_recipe(PAPER / "methods_s30.toml"))
    by = {r.axes["variant"]: r.param_values() for r in runs if r.seed == 0}
    assert set(by) == {"baseline", "M1", "M2", "M3", "M4", "M5", "dvs"}
    assert by["M1"] == {"method": "m1"}  # paper-sim's θ
    assert by["M4"]["emulate.theta"] == pytest.approx(1.24658)


def test_seeds_s31_has_eight_weight_seeds_and_one_baseline_batch() -> None:
    runs = expand_recipe(load_recipe(PAPER / "seeds_s31.toml"))
    seeds = Counter(
        r.param_values().get("snn.weight_seed") for r in runs if r.axes["variant"] == "snn"
    )
    assert seeds == dict.fromkeys(range(1, 9), 60)


def test_unseen_grid_recipe_is_the_frozen_draw() -> None:
    ids = unseen_grid_draw(2026, 5)
    runs = expand_recipe(load_recipe(PAPER / "unseen_grid.toml"))
    assert tuple(dict.fromkeys(r.options["scenario"] for r in runs)) == ids
    seen = {(s.task, s.background, s.obstacle, s.color, s.speed) for s in paper_scenarios()}
    tasks = Counter()
    for sid in ids:
        sc = get_scenario(sid)
        assert (sc.task, sc.background, sc.obstacle, sc.color, sc.speed) not in seen
        tasks[sc.task] += 1
    assert tasks == {1: 5, 2: 5, 3: 5, 4: 5}
    assert unseen_grid_draw(2026, 5) == ids  # deterministic
    assert unseen_grid_draw(7, 5) != ids


# ------------------------------------------------------------------------ trials


def test_obstacles_away_moves_every_obstacle_and_its_path() -> None:
    spec = get_scenario("17").trial_spec()  # Task 2: a moving obstacle
    moved = with_obstacles_away(spec)
    for a, b in zip(spec.scene.obstacles, moved.scene.obstacles, strict=True):
        assert np.allclose(np.subtract(b.position, a.position), (3.0, 3.0, 0.0))
        assert np.allclose(np.subtract(b.motion.end, a.motion.end), (3.0, 3.0, 0.0))
    assert moved.start == spec.start and moved.goal == spec.goal


def test_build_trial_defaults_to_the_validated_set() -> None:
    setup = build_trial(get_scenario("12"), "snn", seed=3)
    assert setup.resolved.source == "paper-sim"
    assert setup.perceptive and setup.seed == 3
    assert setup.loop.camera.width == 320  # paper-sim renders 320×240
    assert not build_trial(get_scenario("12"), "none").perceptive


def test_perception_call_stats_split_by_input() -> None:
    rows = [
        {"presented": 0.0, "emulate_s": 0.001},  # first frame: nothing presented yet
        {"presented": 1.0, "n_input_pixels": 0.0, "emulate_s": 0.002, "snn_s": 0.010,
         "decode_s": 0.001},
        {"presented": 1.0, "n_input_pixels": 5.0, "emulate_s": 0.003, "snn_s": 0.020,
         "decode_s": 0.002},
        {"presented": 1.0, "n_input_pixels": 0.0, "emulate_s": 0.002, "snn_s": 0.012,
         "decode_s": 0.001},
    ]  # fmt: skip
    st = perception_call_stats(rows)
    assert st["all"]["emulate"]["calls"] == 4
    assert st["all"]["emulate"]["mean_s"] == pytest.approx(0.002)
    assert st["all"]["snn"]["calls"] == 3
    assert st["all"]["snn"]["mean_s"] == pytest.approx(0.014)
    assert st["all"]["snn"]["std_s"] == pytest.approx(np.std([0.01, 0.02, 0.012], ddof=1))
    assert st["no_input"]["snn"]["calls"] == 2
    assert st["no_input"]["snn"]["mean_s"] == pytest.approx(0.011)
    assert st["no_input"]["total"]["mean_s"] == pytest.approx(0.014)
