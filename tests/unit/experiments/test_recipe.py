"""Recipes: strict validation, deterministic and complete sweep expansion, stable hashes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from nrtool.errors import ConfigError, RecipeError
from nrtool.experiments.recipe import (
    apply_recipe_overrides,
    expand_recipe,
    load_recipe,
    parse_sweep_values,
    recipe_from_dict,
    recipe_hash,
    recipe_schema,
)

REPO = Path(__file__).resolve().parents[3]
RECIPES = ("quickstart", "ablation_decoders", "sweep_weight_seed", "sweep_theta")


def write(tmp_path: Path, text: str, name: str = "r.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_unknown_top_level_key_names_it(tmp_path: Path) -> None:
    p = write(tmp_path, 'name = "x"\nkind = "trials"\nseeds = 3\n')
    with pytest.raises(RecipeError, match=r"r\.toml: seeds: unknown key"):
        load_recipe(p)


def test_unknown_option_key_names_it(tmp_path: Path) -> None:
    p = write(tmp_path, 'name = "x"\nkind = "trials"\n[trials]\nscenaro = "12"\n')
    with pytest.raises(RecipeError, match=r"trials\.scenaro: unknown key"):
        load_recipe(p)


def test_table_of_other_kind_is_refused(tmp_path: Path) -> None:
    p = write(tmp_path, 'name = "x"\nkind = "trials"\n[emulation]\ninput = "a.mp4"\n')
    with pytest.raises(RecipeError, match=r"\[emulation\] belongs to kind 'emulate'"):
        load_recipe(p)


def test_unknown_stage_parameter_fails_before_running(tmp_path: Path) -> None:
    p = write(tmp_path, 'name = "x"\nkind = "trials"\n[set]\n"decode.tact" = 0.3\n')
    with pytest.raises(RecipeError, match=r"\[set\].*decode\.tact: unknown key"):
        expand_recipe(load_recipe(p))
    p = write(tmp_path, 'name = "x"\nkind = "trials"\n[sweep]\n"motion.dleta_g" = [0.1]\n')
    with pytest.raises(RecipeError, match=r"\[sweep\] motion\.dleta_g=0\.1.*unknown key"):
        expand_recipe(load_recipe(p))


def test_bad_values_fail_naming_the_key(tmp_path: Path) -> None:
    p = write(tmp_path, 'name = "x"\nkind = "trials"\n[sweep]\nscenario = ["12", "999"]\n')
    with pytest.raises(RecipeError, match=r"scenario-999.*unknown scenario"):
        expand_recipe(load_recipe(p))
    p = write(tmp_path, 'name = "x"\nkind = "trials"\n[sweep]\nfeedback = ["snn", "snnn"]\n')
    with pytest.raises(RecipeError, match=r"feedback-snnn"):
        expand_recipe(load_recipe(p))
    p = write(tmp_path, 'name = "x"\nkind = "trials"\n[sweep]\n"emulate.theta" = [-5]\n')
    with pytest.raises(RecipeError, match=r"emulate"):
        expand_recipe(load_recipe(p))
    p = write(tmp_path, 'name = "x"\nkind = "trials"\n[sweep]\ntrial_seed = []\n')
    with pytest.raises(RecipeError, match=r"'trial_seed': empty list"):
        expand_recipe(load_recipe(p))
    p = write(tmp_path, 'name = "x"\nkind = "snn"\n[offline]\ninput = "missing.h5"\n')
    with pytest.raises(RecipeError, match=r"input 'missing.h5'.*does not exist"):
        expand_recipe(load_recipe(p))


def test_kind_restricts_stage_parameters(tmp_path: Path) -> None:
    clip = REPO / "datasets" / "synthetic" / "looming_box.mp4"
    p = write(
        tmp_path,
        f'name = "x"\nkind = "emulate"\n[emulation]\ninput = "{clip}"\n'
        '[sweep]\n"decode.t_act" = [0.3]\n',
    )
    with pytest.raises(RecipeError, match=r"kind 'emulate' takes only method, emulate\.\*"):
        expand_recipe(load_recipe(p))


def test_ranges_lists_scalars() -> None:
    assert parse_sweep_values("k", "0..3") == [0, 1, 2, 3]
    assert parse_sweep_values("k", [1, "a"]) == [1, "a"]
    assert parse_sweep_values("k", "snn") == ["snn"]
    assert parse_sweep_values("k", 5) == [5]
    with pytest.raises(RecipeError, match="descending"):
        parse_sweep_values("k", "3..1")


def test_expansion_is_complete_ordered_and_deterministic(tmp_path: Path) -> None:
    text = (
        'name = "grid"\nkind = "trials"\nparams = "tuned_task1"\n[sweep]\n'
        'scenario = ["12", "13"]\nfeedback = ["snn", "raw-events"]\n'
        'trial_seed = "0..2"\n"decode.t_act" = [0.3, 0.5]\n'
    )
    runs = expand_recipe(load_recipe(write(tmp_path, text)))
    assert len(runs) == 2 * 2 * 3 * 2
    combos = [
        (r.options["scenario"], r.options["feedback"], r.seed, r.param_values()["decode.t_act"])
        for r in runs
    ]
    expected = [
        (s, f, k, t)
        for s in ("12", "13")
        for f in ("snn", "raw-events")
        for k in (0, 1, 2)
        for t in (0.3, 0.5)
    ]
    assert combos == expected
    assert len({r.run_id for r in runs}) == len(runs)
    again = expand_recipe(load_recipe(write(tmp_path, text)))
    assert [r.run_id for r in again] == [r.run_id for r in runs]
    assert [r.index for r in runs] == list(range(len(runs)))


def test_nested_and_dotted_keys_are_the_same_run(tmp_path: Path) -> None:
    a = write(tmp_path, 'name = "x"\nkind = "trials"\n[set]\n"decode.t_act" = 0.3\n', "a.toml")
    b = write(tmp_path, 'name = "x"\nkind = "trials"\n[set.decode]\nt_act = 0.3\n', "b.toml")
    ra, rb = load_recipe(a), load_recipe(b)
    assert [r.run_id for r in expand_recipe(ra)] == [r.run_id for r in expand_recipe(rb)]
    assert recipe_hash(ra) == recipe_hash(rb)


def test_baseline_ignores_feedback_parameters(tmp_path: Path) -> None:
    text = (
        'name = "ws"\nkind = "trials"\n[sweep]\nfeedback = ["snn", "none"]\n'
        '"snn.weight_seed" = [1, 2, 3]\n'
    )
    runs = expand_recipe(load_recipe(write(tmp_path, text)))
    fbs = [r.options["feedback"] for r in runs]
    assert fbs.count("snn") == 3
    assert fbs.count("none") == 1
    base = next(r for r in runs if r.options["feedback"] == "none")
    assert base.overrides == ()


def test_description_does_not_change_the_hash(tmp_path: Path) -> None:
    a = recipe_from_dict({"name": "x", "kind": "trials", "description": "one"})
    b = recipe_from_dict({"name": "x", "kind": "trials", "description": "two"})
    c = recipe_from_dict({"name": "x", "kind": "trials", "seed": 1})
    assert recipe_hash(a) == recipe_hash(b) != recipe_hash(c)


def test_hash_is_stable_across_processes() -> None:
    code = (
        "from nrtool.experiments.recipe import load_recipe, recipe_hash, expand_recipe;"
        f"r = load_recipe({str(REPO / 'recipes' / 'sweep_weight_seed.toml')!r});"
        "print(recipe_hash(r), ','.join(s.run_id for s in expand_recipe(r)))"
    )
    outs = {
        subprocess.run(
            [sys.executable, "-c", code],
            capture_output=True,
            text=True,
            check=True,
            env={"PYTHONHASHSEED": str(seed), "PATH": ""},
        ).stdout
        for seed in (1, 2)
    }
    assert len(outs) == 1
    r = load_recipe(REPO / "recipes" / "sweep_weight_seed.toml")
    h, ids = outs.pop().split()
    assert h == recipe_hash(r)
    assert ids.split(",") == [s.run_id for s in expand_recipe(r)]


def test_cli_style_overrides() -> None:
    data: dict[str, Any] = {
        "name": "x",
        "kind": "trials",
        "trials": {"scenario": "12"},
        "sweep": {"feedback": ["snn", "none"], "decode": {"t_act": [0.3, 0.5]}},
    }
    out = apply_recipe_overrides(
        data,
        ["seed=4", "scenario=13", "decode.t_act=0.4", "sweep.trial_seed=0..2", "feedback=snn"],
    )
    assert out["seed"] == 4
    assert out["trials"] == {"scenario": 13, "feedback": "snn"}
    assert recipe_from_dict(out).options.scenario == "13"  # type: ignore[attr-defined]
    assert out["set"] == {"decode.t_act": 0.4}
    assert out["sweep"] == {"trial_seed": "0..2"}  # --set fixes the swept keys
    assert data["sweep"]["feedback"] == ["snn", "none"]  # input untouched
    assert apply_recipe_overrides(data, ["trial_seed=7"])["seed"] == 7
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        apply_recipe_overrides(data, ["seed"])


@pytest.mark.parametrize("name", RECIPES)
def test_bundled_recipes_validate(name: str) -> None:
    r = load_recipe(REPO / "recipes" / f"{name}.toml")
    runs = expand_recipe(r)
    assert r.name == name
    assert runs


def test_schema_lists_the_fields() -> None:
    s = recipe_schema()
    assert {"name", "kind", "seed", "params", "set", "sweep", "trials"} <= set(s["properties"])
    assert "source" not in s["properties"]
    json.dumps(s)


@pytest.mark.parametrize(
    ("key", "value", "match"),
    [
        ("erosion", 1_000_000, r"emulation\.erosion"),
        ("fps", 1e-9, r"emulation\.fps"),
        ("fps", float("nan"), r"emulation\.fps"),
        ("start_s", float("inf"), r"emulation\.start_s"),
        ("size", "65536x65536", r"emulation\.size.*8192"),
        ("size", "big", r"emulation\.size.*WIDTHxHEIGHT"),
        ("compression", "zip", r"emulation\.compression"),
    ],
)
def test_emulation_options_keep_the_cli_bounds(key: str, value: Any, match: str) -> None:
    # a recipe is no way around the bounds of `nrtool emulate` (issue 9: memory from options)
    data = {"name": "x", "kind": "emulate", "emulation": {"input": "a.mp4", key: value}}
    with pytest.raises(RecipeError, match=match):
        recipe_from_dict(data)


def test_trials_compression_is_a_choice() -> None:
    ok = recipe_from_dict({"name": "x", "kind": "trials", "trials": {"compression": "gzip"}})
    assert ok.options.model_dump()["compression"] == "gzip"
    with pytest.raises(RecipeError, match=r"trials\.compression"):
        recipe_from_dict({"name": "x", "kind": "trials", "trials": {"compression": "lz77"}})
