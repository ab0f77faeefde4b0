"""``nrtool run`` and ``nrtool recipe``: end to end, dry runs, exit codes 0/1/2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from nrtool.cli import main

REPO = Path(__file__).resolve().parents[2]
CLIP = REPO / "datasets" / "synthetic" / "looming_box.mp4"


def run(args: list[str]) -> int:
    with pytest.raises(SystemExit) as info:
        main(args)
    code = info.value.code
    return 0 if code is None else int(code)


def cli(args: list[str]) -> int:
    try:
        main(args)
    except SystemExit as e:
        return 0 if e.code is None else int(e.code)
    return 0


@pytest.mark.parametrize("name", ["ablation_decoders", "sweep_weight_seed", "sweep_theta"])
def test_dry_run_lists_runs(name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli(["run", str(REPO / "recipes" / f"{name}.toml"), "-o", str(tmp_path / "o"),
                "--dry-run"]) == 0  # fmt: skip
    out = capsys.readouterr().out
    n = {"ablation_decoders": 60, "sweep_weight_seed": 30, "sweep_theta": 5}[name]
    assert f"{n} runs" in out
    assert f"0 finished, {n} to run" in out
    assert not (tmp_path / "o").exists()  # a dry run writes nothing


def test_validate_and_schema(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli(["recipe", "validate", str(REPO / "recipes" / "quickstart.toml")]) == 0
    assert "valid; kind trials, 4 runs" in capsys.readouterr().out
    assert cli(["recipe", "schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    assert "sweep" in schema["properties"]


def test_errors_exit_1_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "bad.toml"
    p.write_text('name = "b"\nkind = "trials"\n[sweep]\n"decode.tact" = [0.1]\n')
    assert cli(["run", str(p)]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "decode.tact: unknown key" in err
    assert len(err.splitlines()) == 1
    assert cli(["recipe", "validate", str(tmp_path / "missing.toml")]) == 1
    assert "file not found" in capsys.readouterr().err
    assert cli(["run", str(REPO / "recipes" / "quickstart.toml"), "--set", "feedback=snnn",
                "--dry-run"]) == 1  # fmt: skip
    assert "snnn" in capsys.readouterr().err
    assert cli(["run", str(REPO / "recipes" / "sweep_theta.toml"), "--jobs", "0"]) == 2
    assert "--jobs 0" in capsys.readouterr().err


def test_ray_without_extra_exit_1(monkeypatch: pytest.MonkeyPatch,
                                  capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    from nrtool.experiments import parallel

    monkeypatch.setattr(parallel, "ray_available", lambda: False)
    assert cli(["run", str(REPO / "recipes" / "sweep_theta.toml"), "--engine", "ray"]) == 1
    assert "pip install 'nrtool[distributed]'" in capsys.readouterr().err


def test_usage_errors_exit_2() -> None:
    assert cli(["run"]) == 2
    assert cli(["run", "x.toml", "--jobs", "many"]) == 2
    assert cli(["recipe", "validate"]) == 2


def test_emulate_recipe_end_to_end_and_resume(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "o"
    args = ["run", str(REPO / "recipes" / "sweep_theta.toml"), "-o", str(out), "-q",
            "--set", "emulation.stop_s=0.4", "--set", "sweep.emulate.theta=[20, 40]"]  # fmt: skip
    assert cli(args) == 0
    text = capsys.readouterr().out
    assert "2 run, 0 already finished, 0 failed" in text
    assert len(list(out.glob("*/metrics.json"))) == 2
    assert cli(args) == 0
    assert "0 run, 2 already finished" in capsys.readouterr().out


def test_failed_run_exits_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "broken.mp4"
    bad.write_bytes(b"\x00" * 32)
    p = tmp_path / "f.toml"
    p.write_text(f'name = "f"\nkind = "emulate"\n[emulation]\ninput = "{bad}"\n')
    assert cli(["run", str(p), "-o", str(tmp_path / "o"), "-q"]) == 1
    io = capsys.readouterr()
    assert "1 of 1 runs failed" in io.err


@pytest.mark.slow
@pytest.mark.sim
@pytest.mark.torch
def test_quickstart_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "q"
    assert cli(["run", str(REPO / "recipes" / "quickstart.toml"), "-o", str(out), "-q"]) == 0
    assert "4 run, 0 already finished, 0 failed" in capsys.readouterr().out
    docs = sorted(out.glob("*/metrics.json"))
    assert len(docs) == 4
    first = {p.parent.name: json.loads(p.read_text())["metrics"] for p in docs}
    for p in docs:
        man = json.loads((p.parent / "manifest.json").read_text())
        assert man["renderer"].startswith("nrtool raster")  # the default camera.renderer
        assert (p.parent / "trajectory.h5").exists()
    # determinism: the same recipe gives identical metrics
    out2 = tmp_path / "q2"
    assert cli(["run", str(REPO / "recipes" / "quickstart.toml"), "-o", str(out2), "-q"]) == 0
    second = {p.parent.name: json.loads(p.read_text())["metrics"]
              for p in out2.glob("*/metrics.json")}  # fmt: skip
    assert first == second
    assert cli(["report", "table", str(out)]) == 0
    md = capsys.readouterr().out
    assert "| 13 | snn |" in md and "| 13 | none |" in md
