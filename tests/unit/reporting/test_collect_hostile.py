"""Damaged run directories (issue 9 §5): a malformed metrics.json or manifest never gives a
traceback. One broken run of a sweep is skipped with a warning naming its file; a ReaderError
(exit 1, one line) comes only when no valid run is left."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path
from typing import Any

import pytest

from nrtool.errors import ReaderError
from nrtool.io._chunks import ReaderWarning
from nrtool.reporting.collect import collect_runs, load_run

#: (file, content) of the damaged run: invalid JSON, wrong types, wrong sections
DAMAGE: dict[str, tuple[str, str]] = {
    "metrics-truncated": ("metrics.json", '{"metrics": {"S": 1, "T": 1'),
    "metrics-not-utf8": ("metrics.json", "\udcff"),
    "metrics-list": ("metrics.json", "[1, 2, 3]"),
    "metrics-null": ("metrics.json", "null"),
    "metrics-section-list": ("metrics.json", '{"metrics": [1, 2], "wall_s": 1.0}'),
    "compute-string": ("metrics.json", '{"metrics": {"S": 1}, "compute_times": "fast"}'),
    "deep-nesting": ("metrics.json", "[" * 100_000 + "]" * 100_000),
    "manifest-truncated": ("manifest.json", '{"format": "nrtool-run-manifest", "scope": '),
    "manifest-list": ("manifest.json", '["nrtool-run-manifest"]'),
    "manifest-params-string": (
        "manifest.json",
        '{"format": "nrtool-run-manifest", "scope": "run", "kind": "trials", "params": "x"}',
    ),
    "manifest-seeds-list": (
        "manifest.json",
        '{"format": "nrtool-run-manifest", "scope": "run", "kind": "trials", "seeds": [0]}',
    ),
    "manifest-options-list": (
        "manifest.json",
        '{"format": "nrtool-run-manifest", "scope": "run", "kind": "trials",'
        ' "params": {"options": [1]}}',
    ),
}


def _damage(run: Path, name: str) -> Path:
    fname, text = DAMAGE[name]
    path = run / fname
    if text == "\udcff":
        path.write_bytes(b'{"metrics": {"S": "\xff\xfe"}}')
    else:
        path.write_text(text)
    return path


def _runs(trial_runs: Path) -> list[Path]:
    return sorted(p for p in trial_runs.iterdir() if (p / "metrics.json").is_file())


@pytest.mark.parametrize("name", sorted(DAMAGE))
def test_one_damaged_run_is_skipped_with_a_warning(trial_runs: Path, name: str) -> None:
    runs = _runs(trial_runs)
    bad = _damage(runs[0], name)
    with pytest.warns(ReaderWarning, match=r"run skipped") as rec:
        df = collect_runs([trial_runs])
    assert len(df) == len(runs) - 1
    assert str(runs[0]) not in set(df["run_dir"])
    messages = [str(w.message) for w in rec if issubclass(w.category, ReaderWarning)]
    assert any(m.startswith(f"{bad}: ") for m in messages), messages
    with pytest.raises(ReaderError, match=rf"^{bad}: "):
        load_run(runs[0])


def test_nothing_valid_left_is_one_error_naming_the_file(tmp_path: Path) -> None:
    run = tmp_path / "r"
    run.mkdir()
    bad = _damage(run, "metrics-list")
    with (
        pytest.warns(ReaderWarning, match="run skipped"),
        pytest.raises(ReaderError, match=rf"1 damaged.*{bad}: expected a JSON object, got list"),
    ):
        collect_runs([tmp_path])


def test_a_damaged_recipe_manifest_does_not_hide_its_runs(trial_runs: Path) -> None:
    (trial_runs / "manifest.json").write_text("{not json")
    with pytest.warns(ReaderWarning, match=r"manifest.json: cannot read JSON"):
        df = collect_runs([trial_runs])
    assert len(df) == len(_runs(trial_runs))


def test_a_metric_of_the_wrong_type_becomes_nan(trial_runs: Path) -> None:
    run = _runs(trial_runs)[0]
    doc = json.loads((run / "metrics.json").read_text())
    doc["metrics"]["T"] = "twelve"  # a scalar: the file is valid, the cell is not a number
    (run / "metrics.json").write_text(json.dumps(doc))
    with pytest.warns(ReaderWarning, match=rf"{run / 'metrics.json'}: metric 'T' is 'twelve'"):
        df = collect_runs([trial_runs])
    row = df[df["run_dir"] == str(run)].iloc[0]
    assert math.isnan(row["T"])
    assert df["T"].dropna().size == len(df) - 1


@pytest.mark.parametrize(
    ("where", "value", "field"),
    [
        (("compute_times", "snn", "mean_s"), {"nested": 1}, "compute_times.snn.mean_s"),
        (("metrics", "T"), [12.0], "metrics.T"),
        (("seed",), "zero", "seed"),
        (("perception_times",), {"all": {"snn": {"calls": "many"}}}, "perception_times.all"),
    ],
)
def test_a_field_of_the_wrong_type_names_the_file_and_field(
    trial_runs: Path, where: tuple[str, ...], value: Any, field: str
) -> None:
    run = _runs(trial_runs)[0]
    path = run / "metrics.json"
    doc = json.loads(path.read_text())
    node = doc
    for key in where[:-1]:
        node = node[key]
    node[where[-1]] = value
    path.write_text(json.dumps(doc))
    with pytest.raises(ReaderError, match=rf"^{path}: '{field}[.a-z_]*'") as exc:
        load_run(run)
    assert "\n" not in str(exc.value)
    with pytest.warns(ReaderWarning, match=rf"^{path}: '{field}.*run skipped"):
        df = collect_runs([trial_runs])
    assert str(run) not in set(df["run_dir"])


def test_missing_keys_give_empty_cells(tmp_path: Path) -> None:
    run = tmp_path / "r"
    run.mkdir()
    (run / "metrics.json").write_text("{}")
    df = collect_runs([tmp_path])
    assert len(df) == 1
    assert df.iloc[0]["kind"] == "unknown"


def _cli_always_warn(cli: Any, *args: Any) -> tuple[int, str, str]:
    # the suite turns warnings into errors; a user's shell shows them: do as the shell does
    with warnings.catch_warnings():
        warnings.simplefilter("always", ReaderWarning)
        code, out, err = cli(*args)
    return int(code), str(out), str(err)


def test_cli_table_warns_and_goes_on(trial_runs: Path, cli: Any) -> None:
    bad = _damage(_runs(trial_runs)[0], "metrics-truncated")
    code, out, err = _cli_always_warn(cli, "report", "table", trial_runs)
    assert code == 0, err
    assert "Traceback" not in out + err
    assert out.strip()
    warned = [ln for ln in err.splitlines() if f"{bad}: cannot read JSON" in ln]
    assert len(warned) == 1, err
    assert "run skipped" in warned[0]


@pytest.mark.parametrize("command", ["table", "plot"])
def test_cli_nothing_valid_is_one_line_exit_1(tmp_path: Path, cli: Any, command: str) -> None:
    run = tmp_path / "runs" / "r"
    run.mkdir(parents=True)
    bad = _damage(run, "manifest-params-string")
    (run / "metrics.json").write_text('{"metrics": {"S": 1}}')
    args: list[Any] = ["report", command, tmp_path / "runs"]
    if command == "plot":
        args += ["-o", tmp_path / "fig"]
    code, out, err = _cli_always_warn(cli, *args)
    assert code == 1
    assert "Traceback" not in out + err
    errors = [ln for ln in err.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1, err
    assert f"{bad}: 'params' must be a JSON object, got str" in errors[0]
    assert not (tmp_path / "fig").exists() or not any((tmp_path / "fig").iterdir())
