"""Parameter sets: read from recipes/ only, with the values they had as a table in params.py."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from nrtool.errors import ConfigError
from nrtool.experiments import params as ps
from nrtool.experiments.manifest import renderer_label

REPO = Path(__file__).resolve().parents[3]

_V3 = {
    "camera": {"width": 320, "height": 240},
    "emulate": {"theta": 20.0},
    "snn": {"erosion": 2},
    "decode": {"t_act": 0.3, "pf": {"c_delta": 12000.0, "phi_max": 500.0, "p0": 20.0}},
}
#: the table params.py held before the sets moved to recipes/ (a registered name never changes)
FROZEN = {
    "default": {},
    "tuned_task1": {
        "emulate": {"theta": 30.0},
        "snn": {"erosion": 0},
        "decode": {"t_act": 0.3, "pf": {"c_delta": 1000.0, "phi_max": 150.0}},
    },
    "tuned_task1_v2": {
        "emulate": {"theta": 30.0},
        "snn": {"erosion": 0},
        "decode": {"t_act": 0.3, "pf": {"c_delta": 1000.0, "phi_max": 150.0, "p0": 20.0}},
    },
    "tuned_task1_v3": _V3,
    "spec-defaults": {},
    "paper-sim": _V3,
    "paper-real": {
        **_V3,
        "motion": {"delta_y": 0.02, "pid": {"kp": 2.0, "kd": 5.0, "ki": 5.0}},
        "emulate": {"theta": 45.0},
    },
}


def tuned_names() -> list[str]:
    """The sets ``nrtool tune`` registered in recipes/ (besides the frozen hand-made ones)."""
    return [n for n in ps.PARAMETER_SETS if n not in ps.PARAMETER_SET_FILES]


def test_every_set_keeps_its_values_and_order() -> None:
    hand = [n for n in ps.PARAMETER_SETS if n in ps.PARAMETER_SET_FILES]
    assert hand == list(FROZEN)
    assert len(ps.PARAMETER_SETS) == len(FROZEN) + len(tuned_names())
    for name in tuned_names():  # a tuned set says how it was found
        with ps.parameter_set_path(name).open("rb") as fh:
            assert tomllib.load(fh)["provenance"]["tool"] == ps.TUNE_TOOL
    for name, values in FROZEN.items():
        assert ps.PARAMETER_SETS[name] == values, name
        assert ps.load_params(name) == values, name
    assert ps.load_params(None) == FROZEN[ps.DEFAULT_PARAMS]


def test_the_values_come_from_the_recipe_files() -> None:
    for name in ps.PARAMETER_SETS:
        path = ps.parameter_set_path(name)
        assert path.parent == REPO / "recipes" == ps.RECIPES_DIR
        with path.open("rb") as fh:
            raw = tomllib.load(fh)
        raw.pop("provenance", None)  # a tuned set's record of its study, not a parameter
        assert raw == ps.PARAMETER_SETS[name]
    assert ps.parameter_set_path("default") == ps.parameter_set_path("spec-defaults")


def test_lookups_are_copies_and_names_need_no_file() -> None:
    a = ps.load_params("paper-sim")
    a["emulate"]["theta"] = -1.0
    assert ps.load_params("paper-sim")["emulate"]["theta"] == 20.0
    assert "paper-sim" in ps.PARAMETER_SETS and "nope" not in ps.PARAMETER_SETS
    with pytest.raises(KeyError):
        ps.PARAMETER_SETS["nope"]
    with pytest.raises(ConfigError, match="not a parameter set"):
        ps.parameter_set_path("nope")


def test_every_set_validates_and_records_its_renderer() -> None:
    resolved = ps.validate_parameter_sets()
    assert set(resolved) == set(FROZEN) | set(tuned_names())
    assert resolved["paper-real"].loop.motion.pid.kp == 2.0
    for name in FROZEN:
        assert renderer_label(name) == renderer_label(None)  # no set changes the renderer


def test_a_missing_set_file_is_one_line(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setattr(ps, "RECIPES_DIR", tmp_path)
    ps._read_set.cache_clear()
    try:
        with pytest.raises(ConfigError, match=r"--params 'tuned_task1': .* not found"):
            ps.load_params("tuned_task1")
    finally:
        ps._read_set.cache_clear()
