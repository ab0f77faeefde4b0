"""``nrtool report paper``: exit codes, files, --force, and the page in a headless browser."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from nrtool.cli import main

CHROMIUM = Path("/usr/bin/chromium")
RECIPES = Path(__file__).resolve().parents[2] / "recipes" / "paper"


def cli(args: list[str]) -> int:
    try:
        main(args)
    except SystemExit as e:
        return 0 if e.code is None else int(e.code)
    return 0


def fabricate(root: Path, name: str = "paper-testing") -> Path:
    """A recipe directory of the testing recipe: scenarios 12 and 27, baseline 0/2, snn 2/3."""
    root.mkdir(parents=True)
    labels = []
    for sc, task in (("12", 1), ("27", 4)):
        for variant, fb, succ in (("baseline", "none", [0, 0]), ("snn", "snn", [1, 1, 0])):
            for k, s in enumerate(succ):
                label = f"variant-{variant}_scenario-{sc}_seed-{k}"
                labels.append(label)
                d = root / label
                d.mkdir()
                (d / "manifest.json").write_text(
                    json.dumps(
                        {
                            "format": "nrtool-run-manifest",
                            "scope": "run",
                            "status": "finished",
                            "recipe_name": name,
                            "recipe_hash": "1" * 16,
                            "run_id": label,
                            "label": label,
                            "kind": "trials",
                            "seeds": {"seed": k, "weight_seed": 1},
                            "params": {
                                "axes": {"variant": variant, "scenario": int(sc), "trial_seed": k},
                                "options": {"scenario": sc, "feedback": fb},
                                "values": {},
                            },
                        }
                    )
                )
                (d / "metrics.json").write_text(
                    json.dumps(
                        {
                            "scenario": {"id": sc, "task": task},
                            "feedback": fb,
                            "seed": k,
                            "metrics": {
                                "S": s,
                                "T": 10.0 + k,
                                "l_Y": 1.0,
                                "N_collisions": 1 - s,
                                "d_G": 0.027,
                                "reason": "goal",
                            },
                            "wall_s": 1.0,
                        }
                    )
                )
    (root / "manifest.json").write_text(
        json.dumps(
            {
                "format": "nrtool-run-manifest",
                "scope": "recipe",
                "recipe_name": name,
                "recipe_hash": "1" * 16,
                "kind": "trials",
                "runs": labels,
                "nrtool_version": "0.1.0",
                "git": {"commit": "a" * 40, "dirty": False},
                "machine": {"cpu": "fab"},
            }
        )
    )
    return root


def test_report_paper_writes_the_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    runs = fabricate(tmp_path / "runs" / "testing")
    out = tmp_path / "report"
    assert cli(["report", "paper", str(tmp_path / "runs"), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "testing" in text and "not run" in text and "files in" in text
    for name in (
        "index.html",
        "tables.md",
        "tables.tex",
        "results.json",
        "testing_success.png",
        "testing_T_lY.png",
    ):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    doc = json.loads((out / "results.json").read_text())
    assert doc["manifest"]["tables"]["testing"]["recipe_dirs"][0]["path"] == str(runs)
    assert doc["manifest"]["tables"]["unseen_grid"]["status"] == "not run"
    assert doc["manifest"]["nrtool_version"]
    r = next(r for r in doc["tables"]["testing"] if r["scenario"] == "12" and r["variant"] == "snn")
    assert (r["n"], r["k"], r["paper_S"]) == (3, 2, 95.0)
    html = (out / "index.html").read_text()
    assert "document.body.dataset.imagesLoaded" in html
    assert "http://" not in html and "https://" not in html  # self-contained


def test_report_paper_is_reproducible_with_source_date_epoch(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fabricate(tmp_path / "runs" / "testing")
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1767225600")
    a, b = tmp_path / "a", tmp_path / "b"
    assert cli(["report", "paper", str(tmp_path / "runs"), "-o", str(a)]) == 0
    assert cli(["report", "paper", str(tmp_path / "runs"), "-o", str(b)]) == 0
    assert (a / "results.json").read_bytes() == (b / "results.json").read_bytes()
    created = json.loads((a / "results.json").read_text())["manifest"]["created_at"]
    assert created == "2026-01-01T00:00:00+00:00"


def test_report_paper_refuses_bad_input_and_existing_output(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    assert cli(["report", "paper", str(empty), "-o", str(tmp_path / "r0")]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no finished runs" in err
    assert not (tmp_path / "r0").exists()
    assert cli(["report", "paper", str(tmp_path / "missing"), "-o", str(tmp_path / "r1")]) == 1
    assert "no such run directory" in capsys.readouterr().err
    # runs, but of no paper recipe
    fabricate(tmp_path / "other", name="quickstart")
    assert cli(["report", "paper", str(tmp_path / "other"), "-o", str(tmp_path / "r2")]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "none of a paper recipe" in err
    # an existing report needs --force
    fabricate(tmp_path / "runs" / "testing")
    out = tmp_path / "report"
    assert cli(["report", "paper", str(tmp_path / "runs"), "-o", str(out)]) == 0
    capsys.readouterr()
    assert cli(["report", "paper", str(tmp_path / "runs"), "-o", str(out)]) == 1
    assert "use --force" in capsys.readouterr().err
    assert cli(["report", "paper", str(tmp_path / "runs"), "-o", str(out), "--force"]) == 0
    # the output may not lie inside an input folder
    assert (
        cli(["report", "paper", str(tmp_path / "runs"), "-o", str(tmp_path / "runs" / "rep")]) == 2
    )


# the CLI prints warnings as one line each on stderr (instead of pytest's error filter)
@pytest.mark.filterwarnings("always::nrtool.reporting.paper_model.PaperReportWarning")
def test_report_paper_resolves_recipe_files(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from nrtool.experiments.recipe import load_recipe, recipe_hash

    rec = load_recipe(RECIPES / "testing.toml", quick=True)
    root = tmp_path / "runs"
    fabricate(root / rec.name / recipe_hash(rec), name=rec.name)
    out = tmp_path / "report"
    args = [
        "report",
        "paper",
        "--quick",
        str(RECIPES / "testing.toml"),
        str(RECIPES / "seeds_s31.toml"),
        "--runs-root",
        str(root),
        "-o",
        str(out),
    ]
    assert cli(args) == 0
    (line,) = [ln for ln in capsys.readouterr().err.splitlines() if "seeds_s31" in ln]
    assert line.startswith("warning: ") and "seeds_s31.toml: no runs at" in line
    assert line.endswith("seeds_s31.toml --quick)")
    doc = json.loads((out / "results.json").read_text())
    assert doc["manifest"]["tables"]["testing"]["status"] == "ok"
    assert doc["manifest"]["tables"]["seeds_s31"]["status"] == "not run"
    # without --quick the full recipe's directory is looked up: nothing there
    args = [
        "report",
        "paper",
        str(RECIPES / "testing.toml"),
        "--runs-root",
        str(root),
        "-o",
        str(tmp_path / "r2"),
    ]
    assert cli(args) == 1
    err = capsys.readouterr().err
    assert "testing.toml: no runs at" in err and "no runs for any of the recipes" in err


@pytest.mark.filterwarnings("always::nrtool.reporting.paper_model.PaperReportWarning")
def test_a_recipe_whose_inputs_are_missing_is_not_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # real_vs_emulated on a machine without ../shared: a warning, never an error
    from nrtool.experiments.recipe import load_recipe, recipe_hash

    rec = load_recipe(RECIPES / "testing.toml", quick=True)
    root = tmp_path / "runs"
    fabricate(root / rec.name / recipe_hash(rec), name=rec.name)
    missing = tmp_path / "paper-real_vs_emulated.toml"
    missing.write_text(
        'name = "paper-real_vs_emulated"\nkind = "compare"\n'
        '[compare]\ninput = "no/such/davis.aedat4"\n[quick]\n"compare.calibrate" = "none"\n'
    )
    out = tmp_path / "report"
    args = ["report", "paper", "--quick", str(RECIPES / "testing.toml"), str(missing),
            "--runs-root", str(root), "-o", str(out)]  # fmt: skip
    assert cli(args) == 0
    (line,) = [ln for ln in capsys.readouterr().err.splitlines() if "real_vs_emulated" in ln]
    assert line.startswith("warning: ") and "does not exist; its table is not run" in line
    doc = json.loads((out / "results.json").read_text())
    assert doc["manifest"]["tables"]["real_vs_emulated"]["status"] == "not run"
    assert doc["manifest"]["tables"]["testing"]["status"] == "ok"


@pytest.mark.slow
def test_report_page_in_headless_chromium(tmp_path: Path) -> None:
    if not CHROMIUM.is_file() or shutil.which(str(CHROMIUM)) is None:
        pytest.skip(f"{CHROMIUM} is absent")
    fabricate(tmp_path / "runs" / "testing")
    out = tmp_path / "report"
    assert cli(["report", "paper", str(tmp_path / "runs"), "-o", str(out)]) == 0
    url = (out / "index.html").resolve().as_uri()
    base = [
        str(CHROMIUM),
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        f"--user-data-dir={tmp_path / 'profile'}",
    ]
    shot = tmp_path / "shot.png"
    subprocess.run(
        [*base, f"--screenshot={shot}", "--window-size=1280,2000", url],
        capture_output=True,
        timeout=180,
        check=False,
    )
    assert shot.is_file() and shot.stat().st_size > 0
    from matplotlib.image import imread

    img = imread(shot)
    assert img.ndim == 3 and img.shape[:2] == (2000, 1280)
    colours = np.unique(img.reshape(-1, img.shape[-1])[::97], axis=0)
    assert colours.shape[0] > 10  # not a single colour: text, tables and figures
    dom = subprocess.run(
        [*base, "--dump-dom", "--virtual-time-budget=5000", url],
        capture_output=True,
        text=True,
        timeout=180,
        check=False,
    ).stdout
    m = re.search(r'data-images-loaded="(\d+)/(\d+)"', dom)
    assert m is not None, dom[:500]
    loaded, total = int(m.group(1)), int(m.group(2))
    assert loaded == total > 0
