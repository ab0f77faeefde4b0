"""``nrtool tune``: validation, refusals and exit codes; the example study end to end (slow)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from nrtool.cli import main
from nrtool.core.config import load_toml

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "recipes" / "tune_example.toml"


def cli(args: list[str]) -> int:
    try:
        main(args)
    except SystemExit as e:
        return 0 if e.code is None else int(e.code)
    return 0


def test_validate_accepts_and_run_refuses(capsys: pytest.CaptureFixture[str]) -> None:
    for name in (
        "tune_example",
        "tune_task1",
        "tune_task1_margin",
        "tune_task1_narrow",
        "tune_real",
    ):
        assert cli(["recipe", "validate", str(REPO / "recipes" / f"{name}.toml")]) == 0
        assert "valid; kind tune" in capsys.readouterr().out
    assert cli(["run", str(EXAMPLE), "--dry-run"]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "run it with `nrtool tune" in err


def test_dry_run_and_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "o"
    assert cli(["tune", str(EXAMPLE), "-o", str(out), "--dry-run", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["space"] == ["emulate.theta", "snn.r_on_hz"] and doc["n_trials"] == 4
    assert not out.exists()  # a dry run writes nothing
    assert cli(["tune", str(EXAMPLE), "--jobs", "0"]) == 2  # usage error
    capsys.readouterr()
    assert cli(["tune", str(EXAMPLE), "--set", "tune.validation=[4, 14]", "--dry-run"]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "'14' is a testing scenario" in err
    assert cli(["tune", str(REPO / "recipes" / "quickstart.toml"), "--dry-run"]) == 1
    assert "nrtool tune runs recipes of kind 'tune'" in capsys.readouterr().err


@pytest.mark.slow
def test_example_study_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out, sets = tmp_path / "study", tmp_path / "sets"
    args = ["tune", str(EXAMPLE), "-o", str(out), "--register-dir", str(sets), "--json"]
    assert cli(args) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["counts"]["complete"] + doc["counts"]["pruned"] + doc["counts"]["fail"] == 4
    assert doc["ran"] == 4 and 0.0 <= doc["base_tuning"]["S"] <= 1.0
    for name in ("study.db", "candidates.jsonl", "validation.json", "tune.html", "base.json"):
        assert (out / name).is_file(), name
    assert len((out / "candidates.jsonl").read_text().splitlines()) == 4
    prov = load_toml(sets / "tune_example_best.toml")["provenance"]
    assert prov["tool"] == "nrtool tune" and prov["n_candidates"] == 4
    assert prov["selected_on"] == "validation 4" and prov["trial"] == doc["selected"]["number"]
    assert prov["beats_base"] is doc["beats_base"]  # register_if = "always": either way
    # a second call finds the study finished: no new candidate, the same selection
    assert cli([*args, "--force"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["ran"] == 0 and again["selected"]["number"] == doc["selected"]["number"]
