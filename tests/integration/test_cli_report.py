"""``nrtool report table|plot``: formats, atomic output files, exit codes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from nrtool.cli import main


def cli(args: list[str]) -> int:
    try:
        main(args)
    except SystemExit as e:
        return 0 if e.code is None else int(e.code)
    return 0


def fabricate(root: Path) -> Path:
    """Six finished trial runs (scenario 12: snn 2/3, none 0/3)."""
    for fb, succ in (("snn", [1, 1, 0]), ("none", [0, 0, 0])):
        for k, s in enumerate(succ):
            d = root / f"{fb}-{k}"
            d.mkdir(parents=True)
            (d / "manifest.json").write_text(json.dumps({
                "format": "nrtool-run-manifest", "scope": "run", "recipe_name": "r",
                "recipe_hash": "2" * 16, "run_id": d.name, "kind": "trials",
                "seeds": {"seed": k},
                "params": {"axes": {"feedback": fb, "trial_seed": k},
                           "options": {"scenario": "12", "feedback": fb}, "values": {}},
            }))  # fmt: skip
            (d / "metrics.json").write_text(json.dumps({
                "scenario": {"id": "12", "task": 1}, "feedback": fb, "seed": k,
                "metrics": {"S": s, "T": 10.0 + k, "l_Y": 1.0, "N_collisions": 1 - s,
                            "d_G": 0.02, "speed_mean": 0.1, "zeta_dot_frac_in_band": 0.4},
                "compute_times": {"physics": {"mean_s": 1e-4, "total_s": 0.1, "calls": 1000,
                                              "share": 1.0}},
                "wall_s": 1.0,
            }))  # fmt: skip
    return root


def test_table_formats_to_stdout(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = fabricate(tmp_path / "runs")
    assert cli(["report", "table", str(root)]) == 0
    md = capsys.readouterr().out
    assert "| 12 | snn | 3 | 67 (2/3) |" in md
    assert "| 12 | none | 3 | 0 (0/3) |" in md
    assert cli(["report", "table", str(root), "--format", "csv", "--table", "trials"]) == 0
    csv = capsys.readouterr().out
    assert csv.splitlines()[0].startswith("scenario,task,feedback,n,k,S_pct")
    assert cli(["report", "table", str(root), "-f", "latex"]) == 0
    assert r"\begin{tabular}" in capsys.readouterr().out


def test_table_to_file_is_atomic(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = fabricate(tmp_path / "runs")
    out = tmp_path / "tables" / "trials.md"
    assert cli(["report", "table", str(root), "-o", str(out)]) == 0
    assert "6 runs" in capsys.readouterr().out
    assert out.read_text().startswith("**Closed-loop trials")
    assert [p.name for p in out.parent.iterdir()] == ["trials.md"]  # no temporary left


def test_plot_writes_figures(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = fabricate(tmp_path / "runs")
    out = tmp_path / "figs"
    assert cli(["report", "plot", str(root), "-o", str(out)]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["T_l_Y.png", "compute_times.png", "success_rate.png"]
    for n in names:
        assert (out / n).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    capsys.readouterr()


def test_exit_codes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli(["report", "table", str(tmp_path / "nope")]) == 1
    assert "no such run directory" in capsys.readouterr().err
    root = fabricate(tmp_path / "runs")
    assert cli(["report", "table", str(root), "--format", "html"]) == 2  # usage error
    err = capsys.readouterr().err  # click's usage error names the option and the value
    assert "'--format'" in err and "'html'" in err
    assert cli(["report", "table", str(root), "--by", "nosuch"]) == 1
    assert "--by nosuch" in capsys.readouterr().err
    assert cli(["report", "table"]) == 2
    assert cli(["report", "plot", str(root)]) == 2  # -o is required
