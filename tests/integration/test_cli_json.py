"""``--json`` on every command (issue 12 §6): each command's output parses as JSON.

One test per command; ``test_cli_conventions.py::test_every_command_has_json`` checks that no
command lacks the option. ``replay-trial --json`` of a closed-loop trial is covered by
``test_cli_sim.py`` (pybullet); here its ``--from-recording`` path runs without pybullet.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from nrtool.core import EventArray, SensorGeometry
from nrtool.io.hdf5 import write_events_h5
from nrtool.synthetic import looming_box, write_video

REPO = Path(__file__).resolve().parents[2]


def _json(cli: Any, argv: list[Any]) -> Any:
    code, out, err = cli([*argv, "--json"])
    assert code == 0, err
    return json.loads(out)


def _json_lines(cli: Any, argv: list[Any]) -> list[Any]:
    code, out, err = cli([*argv, "--json"])
    assert code == 0, err
    return [json.loads(line) for line in out.splitlines()]


@pytest.fixture(scope="module")
def clip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_video(looming_box(32, 24, 6), tmp_path_factory.mktemp("c") / "c.mp4", 30.0)


@pytest.fixture
def events_h5(tmp_path: Path) -> Path:
    rng = np.random.default_rng(3)
    n = 2000
    ev = EventArray.from_arrays(
        rng.integers(0, 64, n), rng.integers(0, 48, n), np.sort(rng.integers(0, 200_000, n)),
        rng.integers(0, 2, n), SensorGeometry(64, 48),
    )  # fmt: skip
    return write_events_h5(tmp_path / "ev.h5", ev)


def test_emulate_json(cli: Any, clip: Path, tmp_path: Path) -> None:
    doc = _json(cli, ["emulate", clip, "-o", tmp_path / "e.h5", "-q"])
    assert doc["method"] == "m1"
    assert doc["n_frames"] == 6
    assert doc["n_events"] == doc["n_on"] + doc["n_off"] > 0
    assert doc["output_size"] == [32, 24]
    assert doc["output"] == str(tmp_path / "e.h5")


def test_compare_methods_json(cli: Any, clip: Path, tmp_path: Path) -> None:
    doc = _json(cli, ["compare-methods", clip, "-o", tmp_path / "c", "--methods", "m1,m4",
                      "--no-figures"])  # fmt: skip
    assert set(doc["methods"]) == {"m1", "m4"}


def test_inspect_json(cli: Any, events_h5: Path) -> None:
    doc = _json(cli, ["inspect", events_h5])
    assert doc["streams"][0]["count"] == 2000


def test_convert_json(cli: Any, events_h5: Path, tmp_path: Path) -> None:
    doc = _json(cli, ["convert", events_h5, "-o", tmp_path / "c.h5", "-q"])
    assert doc["n_events"] == 2000
    assert doc["format"] == "hdf5"
    assert doc["start_us"] is None


def test_snn_json(cli: Any, events_h5: Path, tmp_path: Path) -> None:
    doc = _json(cli, ["snn", events_h5, "-o", tmp_path / "s.h5", "-q"])
    assert doc["presentations"] > 0
    assert doc["output"] == str(tmp_path / "s.h5")


def test_scenarios_json(cli: Any) -> None:
    assert len(_json(cli, ["scenarios"])["scenarios"]) == 36  # 0-31 and R1-R4


def test_replay_trial_from_recording_json(cli: Any, tmp_path: Path) -> None:
    src = REPO / "datasets" / "synthetic" / "trial_s1_snn" / "trajectory.h5"
    code, out, err = cli(["replay-trial", "--from-recording", src, "-o", tmp_path / "r",
                          "--no-plot", "--json"])  # fmt: skip
    assert code == 0, err
    doc = json.loads(out)
    assert {"S", "T", "l_Y", "N_collisions"} <= set(doc)
    assert err == ""  # no progress bar into a pipe or a file


def _tiny_recipe(tmp_path: Path, clip: Path) -> Path:
    rec = tmp_path / "tiny.toml"
    rec.write_text(
        'name = "tiny"\nkind = "emulate"\nseed = 0\n[set]\nmethod = "m1"\n'
        f'[emulation]\ninput = "{clip}"\n[sweep]\n"emulate.theta" = [20, 40]\n'
    )
    return rec


def test_run_and_recipe_json(cli: Any, clip: Path, tmp_path: Path) -> None:
    rec = _tiny_recipe(tmp_path, clip)
    out = tmp_path / "runs"
    doc = _json(cli, ["recipe", "validate", rec])
    assert doc["runs"] == 2 and doc["kind"] == "emulate"
    plan = _json(cli, ["run", rec, "-o", out, "--dry-run"])
    assert [r["finished"] for r in plan["runs"]] == [False, False]
    res = _json(cli, ["run", rec, "-o", out, "-q"])
    assert res["counts"]["done"] == 2
    assert [r["status"] for r in res["runs"]] == ["done", "done"]
    assert _json(cli, ["recipe", "schema"])["title"]
    # report table / plot over the runs just made
    tables = _json(cli, ["report", "table", out])
    assert tables["runs"] == 2
    assert tables["tables"] and all(isinstance(t["rows"], list) for t in tables["tables"])
    figs = _json(cli, ["report", "plot", out, "-o", tmp_path / "figs"])
    assert figs["runs"] == 2
    assert all(Path(p).is_file() for p in figs["figures"])


def test_report_paper_json(cli: Any, tmp_path: Path) -> None:
    import importlib.util

    # the fabricated paper-testing runs of test_report_paper.py (one source of that layout)
    spec = importlib.util.spec_from_file_location(
        "_paper_runs", Path(__file__).with_name("test_report_paper.py")
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.fabricate(tmp_path / "runs")
    doc = _json(cli, ["report", "paper", tmp_path / "runs", "-o", tmp_path / "paper"])
    assert doc["tables"]["testing"]["status"] == "ok"
    assert doc["tables"]["testing"]["rows"] > 0
    assert all(Path(p).is_file() for p in doc["files"])


@pytest.mark.parametrize("name", ["emulate", "ingest", "snn", "trial"])
def test_bench_json(cli: Any, monkeypatch: pytest.MonkeyPatch, name: str) -> None:
    # The rendering of --json, on rows of the benchmarks' shape (the benchmarks themselves
    # are long; their own tests run them).
    import importlib

    from nrtool.cli.bench import _BENCHES

    mod = importlib.import_module(_BENCHES[name][0])
    rows = [{"config": "a", "ours_s": 0.5, "baseline_s": 1.0, "ratio": 2.0}]
    monkeypatch.setattr(mod, "run", lambda **kw: rows)
    assert _json_lines(cli, ["bench", name, "--quick"]) == rows


@pytest.mark.slow
def test_bench_startup_json(cli: Any) -> None:
    rows = _json_lines(cli, ["bench", "startup", "--quick"])
    assert {r["command"] for r in rows} >= {"nrtool --help"}
    assert all(r["wall_s"] > 0 for r in rows)
