"""nrtool report paper: statistics, verdicts, tables, outputs, from hand-made run directories."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from nrtool.errors import ConfigError, ReaderError, WriterError
from nrtool.metrics.stats import bootstrap_ci, wilson_interval
from nrtool.reporting.paper import build_paper_report, write_paper_report
from nrtool.reporting.paper_display import to_latex, to_markdown
from nrtool.reporting.paper_model import TABLE_IDS, PaperReportWarning
from nrtool.reporting.paper_sources import table_id_of
from nrtool.reporting.paper_stats import bootstrap_mean_ci, pooled_mean_std, verdict, wilson_pct
from nrtool.reporting.paper_values import PAPER_TESTING, PaperValue, paper_value

ENV = {
    "nrtool_version": "0.1.0",
    "git": {"commit": "f" * 40, "dirty": False},
    "machine": {"cpu": "test cpu", "cores": 2},
    "packages": {"numpy": "2"},
    "created_at": "2026-01-01T00:00:00+00:00",
}
TASKS = {"12": 1, "13": 1, "17": 2, "22": 3, "25": 3, "27": 4, "30": 4, "31": 4}
TASKS |= {"R1": 1, "R2": 2, "R3": 2, "R4": 2}


# --------------------------------------------------------------------------- fabrication


def _write(path: Path, obj: Any) -> None:
    path.write_text(json.dumps(obj))


def recipe_dir(root: Path, name: str, runs: list[dict[str, Any]], kind: str = "trials") -> Path:
    """A recipe directory as nrtool run writes it: manifest (scope recipe) + one dir per run."""
    root.mkdir(parents=True)
    labels = []
    for i, r in enumerate(runs):
        label = f"run{i:03d}"
        labels.append(label)
        d = root / label
        d.mkdir()
        axes: dict[str, Any] = {k: r[k] for k in ("variant", "scenario") if k in r}
        axes["trial_seed"] = r.get("seed", i)
        if "weight_seed" in r:
            axes["snn.weight_seed"] = r["weight_seed"]
        options = {"scenario": r.get("scenario"), "feedback": r.get("feedback")}
        if kind != "trials":
            options = {"input": r["input"]}
        _write(
            d / "manifest.json",
            {
                "format": "nrtool-run-manifest",
                "scope": "run",
                "status": "finished",
                "recipe_name": name,
                "recipe_hash": "a" * 16,
                "run_id": f"id{i}",
                "label": label,
                "kind": kind,
                "seeds": {"seed": r.get("seed", i), "weight_seed": r.get("weight_seed", 1)},
                "params": {"axes": axes, "options": options, "values": {}, "overrides": []},
            },
        )
        if kind == "trials":
            metrics = {
                "S": r.get("S", 1),
                "T": r.get("T", 10.0),
                "l_Y": r.get("l_Y", 1.0),
                "d_G": r.get("d_G", 0.027),
                "N_collisions": r.get("N", 0),
                "reason": r.get("reason", "goal"),
                "speed_mean": 0.1,
                **r.get("extra_metrics", {}),
            }
            doc: dict[str, Any] = {
                "scenario": {"id": str(r["scenario"]), "task": TASKS.get(str(r["scenario"]), 1)},
                "feedback": r["feedback"],
                "seed": r.get("seed", i),
                "metrics": metrics,
                "wall_s": 1.0,
            }
            if "perception_times" in r:
                doc["perception_times"] = r["perception_times"]
        else:
            doc = r["doc"]
        _write(d / "metrics.json", doc)
    _write(
        root / "manifest.json",
        {
            "format": "nrtool-run-manifest",
            "scope": "recipe",
            "recipe_name": name,
            "recipe_hash": "b" * 16,
            "kind": kind,
            "runs": labels,
            "nrtool_version": "0.1.0",
            "git": {"commit": "c" * 40, "dirty": True},
            "machine": {"cpu": "fab"},
            "packages": {"numpy": "2.4.6"},
        },
    )
    return root


def make_testing_runs(scenarios: dict[str, tuple[list[int], list[int]]]) -> list[dict[str, Any]]:
    """Runs per scenario: (baseline successes, snn successes); T = 8 + seed (baseline 6)."""
    out = []
    for sc, (base, snn) in scenarios.items():
        out += [
            {
                "variant": "baseline",
                "scenario": sc,
                "feedback": "none",
                "seed": k,
                "S": s,
                "T": 6.0,
                "l_Y": 0.6,
                "N": 2,
            }
            for k, s in enumerate(base)
        ]
        out += [
            {
                "variant": "snn",
                "scenario": sc,
                "feedback": "snn",
                "seed": k,
                "S": s,
                "T": 8.0 + k,
                "l_Y": 0.9 + 0.01 * k,
                "N": 1 - s,
            }
            for k, s in enumerate(snn)
        ]
    return out


@pytest.fixture
def testing_dir(tmp_path: Path) -> Path:
    return recipe_dir(
        tmp_path / "runs" / "testing",
        "paper-testing",
        make_testing_runs({"12": ([0, 0], [1, 1, 1, 0]), "13": ([0], [1, 1]), "17": ([0], [0, 1])}),
    )


def build(*paths: Path, **kw: Any) -> Any:
    return build_paper_report(list(paths), environment=ENV, n_boot=500, **kw)


def row(rows: list[dict[str, Any]], **match: Any) -> dict[str, Any]:
    hits = [r for r in rows if all(r.get(k) == v for k, v in match.items())]
    assert len(hits) == 1, (match, hits)
    return hits[0]


# --------------------------------------------------------------------------- statistics


def test_wilson_pct_matches_the_closed_form() -> None:
    z = 1.959963984540054
    # k = 0 of n = 1: upper bound z²/(n + z²)
    assert wilson_pct(0, 1)[1] == pytest.approx(100 * z * z / (1 + z * z), abs=1e-9)
    assert wilson_pct(0, 1)[0] == pytest.approx(0.0, abs=1e-9)
    lo, hi = wilson_pct(38, 40)
    ref = wilson_interval(38, 40)
    assert (lo, hi) == pytest.approx((100 * ref[0], 100 * ref[1]))
    assert lo < 95.0 < hi


def test_bootstrap_mean_ci_is_bootstrap_ci_vectorised(rng: np.random.Generator) -> None:
    x = rng.normal(12.0, 2.0, size=37)
    a = bootstrap_mean_ci(x, np.random.default_rng(5), n_boot=800)
    _, lo, hi = bootstrap_ci(x, np.random.default_rng(5), n_boot=800)
    assert a == pytest.approx((lo, hi), abs=1e-12)
    assert a[0] < x.mean() < a[1]
    assert bootstrap_mean_ci(x, np.random.default_rng(5), n_boot=800) == a
    # equal weights give the plain mean's interval; NaN samples are dropped
    w = bootstrap_mean_ci(x, np.random.default_rng(5), n_boot=800, weights=np.full(37, 3.0))
    assert w == pytest.approx(a, abs=1e-12)
    xn = np.concatenate([x, [np.nan]])
    assert bootstrap_mean_ci(xn, np.random.default_rng(5), n_boot=800) == pytest.approx(a)
    assert all(math.isnan(v) for v in bootstrap_mean_ci([np.nan], np.random.default_rng(0)))


def test_pooled_mean_std_is_the_union_of_the_samples(rng: np.random.Generator) -> None:
    parts = [rng.exponential(0.1, size=n) for n in (1, 5, 17, 40)]
    n = [p.size for p in parts]
    m = [p.mean() for p in parts]
    s = [p.std(ddof=1) if p.size > 1 else 0.0 for p in parts]
    total, mean, std = pooled_mean_std([*n, 0], [*m, 0.0], [*s, 0.0])  # n = 0 is skipped
    allx = np.concatenate(parts)
    assert total == allx.size
    assert mean == pytest.approx(allx.mean(), rel=1e-12)
    assert std == pytest.approx(allx.std(ddof=1), rel=1e-10)
    assert pooled_mean_std([0], [1.0], [0.0])[0] == 0


def test_verdicts() -> None:
    p = PaperValue(95.0, "t", 1)
    assert verdict((80.0, 99.0), p) == "paper inside CI"
    assert verdict((96.0, 99.0), p) == "nrtool higher"
    assert verdict((50.0, 90.0), p) == "nrtool lower"
    assert verdict((50.0, 90.0), None) == "no paper value"
    assert verdict((math.nan, math.nan), p) == "no nrtool value"
    # the paper's rounding: 0.026 stands for [0.0255, 0.0265)
    d = PaperValue(0.026, "t", 3)
    assert verdict((0.0262, 0.03), d) == "paper inside CI"
    assert verdict((0.0266, 0.03), d) == "nrtool higher"
    assert verdict((0.01, 0.0254), d) == "nrtool lower"
    # Wilson's bound at k = 0 against a paper 0 %
    assert verdict(wilson_pct(0, 40), PaperValue(0.0, "t", 1)) == "paper inside CI"
    assert verdict(wilson_pct(40, 40), PaperValue(0.0, "t", 1)) == "nrtool higher"


def test_table_ids_and_paper_values() -> None:
    assert table_id_of("paper-testing") == "testing"
    assert table_id_of("paper-seeds_s31_quick") == "seeds_s31"
    assert table_id_of("paper-unknown") is None
    assert table_id_of("quickstart") is None
    assert table_id_of(None) is None
    v = paper_value("testing", "19", "snn", "d_G")
    assert v is not None and v.value == 0.076 and "testing" in v.source
    assert paper_value("testing", "T2", "snn", "S").value == 61.0  # type: ignore[union-attr]
    assert paper_value("testing", "12", "baseline", "S").value == 0.0  # type: ignore[union-attr]
    assert paper_value("testing", "12", "baseline", "T") is None
    assert paper_value("methods_s30", "30", "M5", "S").value == 85.0  # type: ignore[union-attr]
    assert paper_value("methods_s30", "30", "M2", "S") is None
    assert paper_value("seeds_s31", "31", "seeds mean", "S").std == 3.5  # type: ignore[union-attr]
    assert paper_value("unseen_grid", "t1-empty-box-red", "snn", "S") is None
    assert len(PAPER_TESTING) == 20


# --------------------------------------------------------------------------- tables


def test_testing_table(testing_dir: Path) -> None:
    rep = build(testing_dir)
    rows = rep.tables["testing"]
    r = row(rows, scenario="12", variant="snn")
    assert (r["n"], r["k"], r["S"]) == (4, 3, 75.0)
    assert r["S_ci"] == pytest.approx(list(wilson_pct(3, 4)))
    assert r["paper_S"] == 95.0 and r["verdict"] == "paper inside CI"
    assert r["T"] == pytest.approx(9.5) and r["T_std"] == pytest.approx(
        np.std([8, 9, 10, 11], ddof=1)
    )
    assert r["T_ci"][0] <= 9.5 <= r["T_ci"][1]
    assert r["paper_T"] == 12.2 and r["T_verdict"] == "nrtool lower"  # T ≤ 11 < 12.2
    assert r["N_collisions"] == pytest.approx(0.25) and r["paper_N_collisions"] == 0.625
    assert r["task"] == 1
    b = row(rows, scenario="12", variant="baseline")
    assert (b["n"], b["S"], b["paper_S"], b["verdict"]) == (2, 0.0, 0.0, "paper inside CI")
    assert b["paper_T"] is None and b["T_verdict"] == "no paper value"
    # task average: pooled over the task's trials (scenarios 12 and 13: 5 of 6)
    t1 = row(rows, scenario="T1", variant="snn")
    assert (t1["n"], t1["k"]) == (6, 5) and t1["paper_S"] == 92.5 and t1["task"] == 1
    t2 = row(rows, scenario="T2", variant="snn")
    assert (t2["n"], t2["k"], t2["paper_S"]) == (2, 1, 61.0)
    a = row(rows, scenario="all", variant="snn")
    assert (a["n"], a["k"], a["paper_S"], a["task"]) == (8, 6, 74.0, None)
    order = [(r["scenario"], r["variant"]) for r in rows]
    assert order[:4] == [("12", "baseline"), ("12", "snn"), ("13", "baseline"), ("13", "snn")]
    assert order[-2:] == [("all", "baseline"), ("all", "snn")]
    assert rep.status("testing") == "ok"
    assert [rep.status(t) for t in TABLE_IDS[1:]] == ["not run"] * (len(TABLE_IDS) - 1)


def test_results_json_schema_and_not_run_tables(testing_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    write_paper_report(build(testing_dir), out)
    doc = json.loads((out / "results.json").read_text())
    assert list(doc["tables"]) == list(TABLE_IDS)
    man = doc["manifest"]
    assert man["format"] == "nrtool-paper-report" and man["created_at"] == ENV["created_at"]
    assert man["git"] == ENV["git"] and man["nrtool_version"] == "0.1.0"
    for tid in TABLE_IDS[1:]:
        assert doc["tables"][tid] == []
        assert man["tables"][tid]["status"] == "not run"
    t = man["tables"]["testing"]
    assert t["status"] == "ok" and t["runs"] == 12
    (src,) = t["recipe_dirs"]
    assert src["path"] == str(testing_dir) and src["recipe_hash"] == "b" * 16
    assert src["runs"] == 12 and src["planned"] == 12 and src["git"]["dirty"] is True
    assert "testing_success.png" in t["figures"]
    need = {
        "scenario",
        "variant",
        "n",
        "S",
        "S_ci",
        "paper_S",
        "verdict",
        "T",
        "l_Y",
        "d_G",
        "N_collisions",
        "T_ci",
        "paper_T",
        "T_verdict",
    }
    for r in doc["tables"]["testing"]:
        assert need <= set(r)
        assert r["verdict"] in (
            "paper inside CI",
            "nrtool higher",
            "nrtool lower",
            "no paper value",
        )
    # strict JSON: no NaN anywhere (json.loads accepts NaN, so look at the text)
    assert "NaN" not in (out / "results.json").read_text()
    assert "Honest protocol" in (out / "index.html").read_text()


def test_tuned_tables_share_the_layout_of_their_base_table(
    testing_dir: Path, tmp_path: Path
) -> None:
    """testing_tuned / unseen_grid_tuned: the base table's rows, paper values and figures."""
    runs = make_testing_runs({"12": ([0, 0], [1, 1, 1, 1]), "17": ([0], [0, 1])})
    for r in runs:
        r["extra_metrics"] = {"acc_x_abs_mean": 0.5}
    tuned = recipe_dir(tmp_path / "runs" / "testing_tuned", "paper-testing_tuned", runs)
    grid = recipe_dir(
        tmp_path / "runs" / "grid_tuned",
        "paper-unseen_grid_tuned",
        make_testing_runs({"t1-empty-box-red": ([0], [1, 0])}),
    )
    real = recipe_dir(
        tmp_path / "runs" / "real_tuned",
        "paper-real_tuned",
        make_testing_runs({"R1": ([0], [1, 1, 0])}),
    )
    rep = build(testing_dir, tuned, grid, real)
    assert row(rep.tables["real_tuned"], scenario="R1", variant="snn")["paper_S"] == 90.0
    base = row(rep.tables["testing"], scenario="12", variant="snn")
    r = row(rep.tables["testing_tuned"], scenario="12", variant="snn")
    assert (r["n"], r["k"], r["S"]) == (4, 4, 100.0)
    assert r["paper_S"] == base["paper_S"] == 95.0 and r["verdict"] == "paper inside CI"
    assert r["acc_x"] == pytest.approx(0.5) and "acc_x" in base  # the safety proxy column
    assert row(rep.tables["testing_tuned"], scenario="T2", variant="snn")["paper_S"] == 61.0
    g = row(rep.tables["unseen_grid_tuned"], scenario="T1", variant="snn")
    assert (g["n"], g["k"], g["paper_S"]) == (2, 1, None)
    assert rep.status("testing_tuned") == rep.status("unseen_grid_tuned") == "ok"
    out = tmp_path / "out"
    write_paper_report(rep, out)
    man = json.loads((out / "results.json").read_text())["manifest"]["tables"]
    assert "testing_tuned_success.png" in man["testing_tuned"]["figures"]
    assert "unseen_grid_tuned_tasks.png" in man["unseen_grid_tuned"]["figures"]
    assert "real_tuned_metrics.png" in man["real_tuned"]["figures"]
    assert "testing_success.png" in man["testing"]["figures"]
    assert (out / "testing_tuned_success.png").is_file()
    md = to_markdown(rep)
    assert "(`testing_tuned`)" in md and "acc_x" in md


def test_markdown_and_latex(testing_dir: Path) -> None:
    rep = build(testing_dir)
    md = to_markdown(rep)
    lo, hi = wilson_pct(3, 4)
    assert f"| 12 | snn | 4 | 75.0 [{lo:.1f}, {hi:.1f}] | 95.0 (paper inside CI) |" in md
    assert "## Real vs emulated events (`real_vs_emulated`)\n\n_not run_" in md
    assert "recipe paper-testing (hash bbbbbbbbbbbbbbbb), 12 finished runs of 12 planned" in md
    assert "(dirty)" in md and "numpy 2.4.6" in md
    tex = to_latex(rep)
    assert r"\begin{tabular}" in tex and r"\toprule" in tex
    assert r"N\_collisions" in tex and r"paper inside CI" in tex
    assert "% real_vs_emulated: not run" in tex
    assert "75.0 [" in tex and "N_collisions (" not in tex  # every _ escaped in the body


def test_duplicate_recipe_dirs_warn_and_use_the_largest(testing_dir: Path, tmp_path: Path) -> None:
    quick = recipe_dir(
        tmp_path / "runs" / "testing-quick",
        "paper-testing_quick",
        make_testing_runs({"12": ([0], [1])}),
    )
    with pytest.warns(PaperReportWarning, match="ignoring") as rec:
        rep = build(tmp_path / "runs")
    msgs = [str(w.message) for w in rec if "ignoring" in str(w.message)]
    assert len(msgs) == 1 and "\n" not in msgs[0] and str(quick) in msgs[0]
    t = rep.manifest["tables"]["testing"]
    assert t["recipe_dirs"][0]["path"] == str(testing_dir)
    assert [d["path"] for d in t["ignored"]] == [str(quick)]
    assert row(rep.tables["testing"], scenario="12", variant="snn")["n"] == 4


def test_non_paper_runs_are_ignored_or_an_error(testing_dir: Path, tmp_path: Path) -> None:
    other = recipe_dir(
        tmp_path / "runs" / "other", "quickstart", make_testing_runs({"12": ([0], [1])})
    )
    with pytest.warns(PaperReportWarning, match="ignored 2 runs of non-paper recipes: quickstart"):
        rep = build(tmp_path / "runs")
    assert rep.manifest["tables"]["testing"]["runs"] == 12
    with pytest.raises(ConfigError, match="none of a paper recipe"):
        build(other)
    (tmp_path / "empty").mkdir()
    with pytest.raises(ReaderError, match="no finished runs"):
        build(tmp_path / "empty")


def test_further_analyses_tables(tmp_path: Path) -> None:
    root = tmp_path / "runs"
    methods = [{"variant": "baseline", "scenario": "30", "feedback": "none", "S": 0}]
    for m in ("M1", "M2", "M3", "M4", "M5", "dvs"):
        methods += [
            {
                "variant": m,
                "scenario": "30",
                "feedback": "snn",
                "seed": k,
                "S": int(not (m == "M5" and k < 2)),
            }
            for k in range(4)
        ]
    recipe_dir(root / "methods", "paper-methods_s30", methods)
    decoding = [
        {
            "variant": v,
            "scenario": "25",
            "feedback": "none" if v == "baseline" else v,
            "seed": k,
            "S": int(v == "snn"),
            "reason": "timeout" if "events" in v else "goal",
        }
        for v in ("baseline", "snn", "raw-events", "random-events")
        for k in range(3)
    ]
    recipe_dir(root / "decoding", "paper-decoding_s25", decoding)
    seeds = [{"variant": "baseline", "scenario": "31", "feedback": "none", "S": 0}]
    seeds += [
        {
            "variant": "snn",
            "scenario": "31",
            "feedback": "snn",
            "weight_seed": w,
            "seed": k,
            "S": int(k < w),
        }
        for w in (1, 2, 3)
        for k in range(4)
    ]
    recipe_dir(root / "seeds", "paper-seeds_s31", seeds)
    rep = build(root)
    mt = rep.tables["methods_s30"]
    assert [r["variant"] for r in mt] == [
        "baseline",
        "M1",
        "M2",
        "M3",
        "M4",
        "M5",
        "dvs",
        "mean M1-M5",
    ]
    m5 = row(mt, variant="M5")
    assert (m5["S"], m5["paper_S"]) == (50.0, 85.0) and m5["verdict"] == "paper inside CI"
    assert row(mt, variant="M2")["paper_S"] is None
    assert row(mt, variant="M2")["verdict"] == "no paper value"
    mean = row(mt, variant="mean M1-M5")
    assert (mean["n"], mean["k"], mean["paper_S"]) == (20, 18, 94.0)
    dt = rep.tables["decoding_s25"]
    assert row(dt, variant="raw-events")["paper_S"] == 0.0
    assert row(dt, variant="raw-events")["timeouts"] == 3
    assert row(dt, variant="snn")["paper_S"] == 85.0
    assert row(dt, variant="snn")["verdict"] == "paper inside CI"  # 3/3: Wilson [43.9, 100]
    st = rep.tables["seeds_s31"]
    assert [r["variant"] for r in st] == ["baseline", "seed-1", "seed-2", "seed-3", "seeds mean"]
    assert row(st, variant="seed-1")["paper_S"] == 92.5
    sm = row(st, variant="seeds mean")
    assert sm["S"] == pytest.approx(50.0)  # 6 of 12
    assert sm["S_std"] == pytest.approx(np.std([25.0, 50.0, 75.0], ddof=1))
    assert (sm["paper_S"], sm["paper_S_std"], sm["seeds"]) == (90.5, 3.5, 3)
    assert sm["verdict"] == "nrtool lower"


def _ptimes(n: int, mean: float, std: float, n0: int, mean0: float) -> dict[str, Any]:
    def st(c: int, m: float, s: float) -> dict[str, Any]:
        return {"calls": c, "mean_s": m, "std_s": s}

    return {
        "all": {
            "emulate": st(n + 1, 2e-4, 1e-4),
            "snn": st(n, mean, std),
            "decode": st(n, 4e-4, 1e-4),
            "total": st(n, mean + 6e-4, std),
        },
        "no_input": {
            "emulate": st(n0, 2e-4, 1e-4),
            "snn": st(n0, mean0, 0.0),
            "decode": st(n0, 4e-4, 1e-4),
            "total": st(n0, mean0 + 6e-4, 0.0),
        },
    }


def test_compute_times_pool_the_calls_of_every_run(tmp_path: Path) -> None:
    runs = [
        {
            "scenario": "12",
            "feedback": "snn",
            "seed": 0,
            "variant": "snn",
            "perception_times": _ptimes(10, 1e-3, 2e-4, 4, 8e-4),
        },
        {
            "scenario": "17",
            "feedback": "snn",
            "seed": 0,
            "variant": "snn",
            "perception_times": _ptimes(30, 2e-3, 5e-4, 0, 0.0),
        },
    ]
    rep = build(recipe_dir(tmp_path / "ct", "paper-compute_times", runs))
    rows = rep.tables["compute_times"]
    snn = row(rows, stage="snn", condition="all")
    _, m, s = pooled_mean_std([10, 30], [1e-3, 2e-3], [2e-4, 5e-4])
    assert (snn["calls"], snn["runs"]) == (40, 2)
    assert snn["mean_s"] == pytest.approx(m) and snn["std_s"] == pytest.approx(s)
    assert snn["mean_ci"][0] <= snn["mean_s"] <= snn["mean_ci"][1]
    assert (snn["paper_mean_s"], snn["paper_std_s"]) == (0.123, 0.014)
    assert snn["verdict"] == "nrtool lower"
    assert snn["ratio_to_paper"] == pytest.approx(m / 0.123)
    idle = row(rows, stage="snn", condition="no_input")
    assert (idle["runs"], idle["calls"], idle["paper_mean_s"]) == (1, 4, 0.086)  # n = 0 skipped
    dec = row(rows, stage="decode", condition="no_input")
    assert dec["paper_mean_s"] is None and dec["verdict"] == "no paper value"
    assert [r["label"] for r in rows[:4]] == [
        "Event Emulation",
        "SNN Simulation",
        "Obs. Avoidance (decode)",
        "Total",
    ]
    # the testing/other tables do not borrow these runs
    assert rep.status("testing") == "not run"
    # the per-call columns are times, not swept parameters of `report table`
    from nrtool.reporting.collect import collect_runs, swept_keys

    df = collect_runs([tmp_path / "ct"])
    assert df["ptime.all.snn.calls"].tolist() == [10, 30]
    assert not [k for k in swept_keys(df) if k.startswith("ptime.")]


def _png(path: Path, color: str) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(1, 1))
    fig.subplots().imshow(np.eye(4), cmap="gray" if color == "gray" else "viridis")
    fig.savefig(path, format="png")


def compare_runs(tmp_path: Path) -> Path:
    runs = []
    for inp in ("a.aedat4", "b.aedat4"):
        for cal in ("none", "rate"):
            metrics: dict[str, float] = {"real.n_events": 5000, "n_intervals": 12}
            for k, m in enumerate(("m1", "m5", "dvs")):
                metrics.update(
                    {
                        f"{m}.corr": 0.1 * k,
                        f"{m}.iou": 0.2,
                        f"{m}.precision": 0.3,
                        f"{m}.recall": 0.4,
                        f"{m}.polarity_agreement": 0.5,
                        f"{m}.count_ratio": 1.5,
                        f"{m}.n_events": 1000 * (k + 1),
                        f"{m}.theta": 20.0,
                    }
                )
            runs.append(
                {
                    "input": f"/data/{inp}",
                    "doc": {
                        "kind": "compare",
                        "input": f"/data/{inp}",
                        "calibrate": cal,
                        "metrics": metrics,
                        "methods": ["m1", "m5", "dvs"],
                    },
                }
            )
    d = recipe_dir(tmp_path / "cmp", "paper-real_vs_emulated", runs, kind="compare")
    for sub in sorted(p for p in d.iterdir() if p.is_dir()):
        for name in ("examples.png", "agreement.png", "pairwise.png"):
            _png(sub / name, "gray")
    return d


def methods_runs(tmp_path: Path) -> Path:
    runs = [
        {
            "input": "/data/r3.h5",
            "doc": {
                "kind": "methods",
                "input": "/data/r3.h5",
                "methods": ["m1", "m2"],
                "metrics": {
                    f"{m}.{k}": float(i + j)
                    for i, m in enumerate(("m1", "m2"))
                    for j, k in enumerate(
                        (
                            "events_mean",
                            "input_pixels_mean",
                            "output_spikes_mean",
                            "obstacle_points_mean",
                        )
                    )
                },
                "figures": ["event_images.png", "spikes.png", "../../outside.png"],
            },
        }
    ]
    d = recipe_dir(tmp_path / "meth", "paper-methods_offline", runs, kind="methods")
    for name in ("event_images.png", "spikes.png"):
        _png(d / "run000" / name, "viridis")
    return d


def test_compare_and_methods_tables(tmp_path: Path) -> None:
    cmp_dir, meth_dir = compare_runs(tmp_path), methods_runs(tmp_path)
    rep = build(cmp_dir, meth_dir)
    rows = rep.tables["real_vs_emulated"]
    assert len(rows) == 2 * 2 * 3
    r = row(rows, input="/data/b.aedat4", method="m5", calibrate="rate")
    assert r["corr"] == pytest.approx(0.1) and r["n_events"] == 2000.0
    assert (r["real_n_events"], r["n_intervals"], r["n"]) == (5000.0, 12.0, 1)
    assert r["paper"] is None and r["verdict"] == "no paper value"
    assert [x["method"] for x in rows[:3]] == ["m1", "m5", "dvs"]
    mrows = rep.tables["methods_offline"]
    assert [(x["method"], x["events_mean"], x["obstacle_points_mean"]) for x in mrows] == [
        ("m1", 0.0, 3.0),
        ("m2", 1.0, 4.0),
    ]
    out = tmp_path / "out"
    written = {p.name for p in write_paper_report(rep, out)}
    figs = rep.manifest["tables"]["real_vs_emulated"]["figures"]
    assert len(figs) == 8 and all(f in written for f in figs)  # examples + agreement per run
    assert any(f.endswith("examples.png") for f in figs)
    mfigs = rep.manifest["tables"]["methods_offline"]["figures"]
    assert sorted(mfigs) == [
        "methods_offline-run000-event_images.png",
        "methods_offline-run000-spikes.png",
    ]
    assert not (tmp_path / "outside.png").exists()
    assert (out / mfigs[0]).read_bytes() == (meth_dir / "run000" / "event_images.png").read_bytes()
    html = (out / "index.html").read_text()
    assert f'src="{mfigs[0]}"' in html and "no paper value" in html


def test_write_refuses_existing_files_without_force(testing_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    rep = build(testing_dir)
    paths = write_paper_report(rep, out)
    names = {p.name for p in paths}
    assert {
        "index.html",
        "tables.md",
        "tables.tex",
        "results.json",
        "testing_success.png",
        "testing_T_lY.png",
    } <= names
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no partial left
    before = (out / "results.json").read_bytes()
    (out / "results.json").write_text("old")
    with pytest.raises(WriterError, match="already exist; use --force"):
        write_paper_report(rep, out)
    assert (out / "results.json").read_text() == "old"  # untouched
    write_paper_report(rep, out, force=True)
    assert (out / "results.json").read_bytes() == before
    (tmp_path / "file").write_text("x")
    with pytest.raises(WriterError, match="not a folder"):
        write_paper_report(rep, tmp_path / "file", force=True)


def test_failed_write_leaves_old_files(
    testing_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "out"
    rep = build(testing_dir)
    write_paper_report(rep, out)
    old = (out / "index.html").read_bytes()

    def boom(*a: Any, **k: Any) -> str:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("nrtool.reporting.paper.to_latex", boom)
    with pytest.raises(OSError, match="No space"):
        write_paper_report(build(testing_dir), out, force=True)
    assert (out / "index.html").read_bytes() == old
    assert not [p for p in out.iterdir() if p.name.startswith(".")]


def test_same_input_same_results(testing_dir: Path, tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    write_paper_report(build(testing_dir), a)
    write_paper_report(build(testing_dir), b)
    for name in ("results.json", "tables.md", "tables.tex", "index.html"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    ra = json.loads((a / "results.json").read_text())
    # the CIs are seeded per cell: another table beside it changes nothing
    c = tmp_path / "c"
    recipe_dir(
        tmp_path / "runs" / "unseen",
        "paper-unseen_grid",
        make_testing_runs({"t1-empty-box-red": ([0], [1, 0])}),
    )
    write_paper_report(build(tmp_path / "runs"), c)
    rc = json.loads((c / "results.json").read_text())
    assert rc["tables"]["testing"] == ra["tables"]["testing"]
    assert rc["tables"]["unseen_grid"] and rc["manifest"]["tables"]["unseen_grid"]["status"] == "ok"


def test_trajectory_and_scatter_figures(tmp_path: Path) -> None:
    from nrtool.core.trajectory import Trajectory
    from nrtool.io.trajectory_h5 import read_perception_h5, read_trajectory_h5, write_trajectory_h5

    runs = make_testing_runs({"12": ([0], [1]), "17": ([0], [1])})
    for r in runs:
        r["perception_times"] = _ptimes(5, 1e-3, 1e-4, 2, 8e-4)
    d = recipe_dir(tmp_path / "runs" / "testing", "paper-testing", runs)
    recipe_dir(
        tmp_path / "runs" / "ct",
        "paper-compute_times",
        [dict(r, variant="snn") for r in runs if r["feedback"] == "snn"],
    )
    n = 50
    t = np.linspace(0, 5, n)
    y = np.stack([np.linspace(0, 0.65, n), 0.1 * np.sin(t), np.full(n, 0.4)], axis=1)
    traj = Trajectory(
        t=t,
        y=y,
        y_target=y,
        v_cmd=np.zeros((n, 3)),
        phi=np.zeros((n, 3)),
        phi_decoded=np.zeros((n, 3)),
        safety_active=np.zeros(n, bool),
        overlap=np.zeros((n, 0), bool),
        q=np.zeros((n, 0)),
        obstacle=np.tile([0.38, 0.0, 0.4], (n, 1)),
        start=np.array([0, 0, 0.4]),
        goal=np.array([0.65, 0, 0.4]),
    )
    m = 20
    perception = {
        "presented": np.ones(m),
        "snn_s": np.linspace(1e-3, 2e-3, m),
        "n_events": np.arange(m, dtype=np.float64) * 10.0,
        "n_input_pixels": np.arange(m, dtype=np.float64) * 2.0,
    }
    for sub in [*d.iterdir(), *(tmp_path / "runs" / "ct").iterdir()]:
        if sub.is_dir():
            write_trajectory_h5(sub / "trajectory.h5", traj, perception)
    rep = build(
        tmp_path / "runs", read_trajectory=read_trajectory_h5, read_perception=read_perception_h5
    )
    out = tmp_path / "out"
    names = {p.name for p in write_paper_report(rep, out)}
    assert {"testing_trajectories.png", "compute_times_scatter.png"} <= names
    from matplotlib.image import imread

    img = imread(out / "testing_trajectories.png")
    assert img.shape[:2] == (560, 800)  # two task rows (2.6 in each) of two panels, 100 dpi
    assert np.unique(img.reshape(-1, img.shape[-1]), axis=0).shape[0] > 10


# --------------------------------------------------------------------------- real R1-R4


def _real_runs() -> list[dict[str, Any]]:
    """R1-R4: 2 baseline trials each (S 0) and SNN successes R1 3/4, R2 2/2, R3 1/2, R4 0/2."""
    snn = {"R1": [1, 1, 1, 0], "R2": [1, 1], "R3": [1, 0], "R4": [0, 0]}
    runs: list[dict[str, Any]] = []
    for sc, ok in snn.items():
        for variant, feedback, outcomes in (("baseline", "none", [0, 0]), ("snn", "snn", ok)):
            for k, s in enumerate(outcomes):
                acc = {"acc_x_abs_mean": 0.1 + k, "acc_y_abs_mean": 0.2, "acc_z_abs_mean": 0.3}
                runs.append(
                    {
                        "variant": variant,
                        "scenario": sc,
                        "feedback": feedback,
                        "seed": k,
                        "S": s,
                        "N": 1 - s,
                        "T": 6.0 + k,
                        "l_Y": 0.9,
                        "extra_metrics": acc,
                    }
                )
    return runs


def test_real_table_and_figures(tmp_path: Path) -> None:
    assert table_id_of("paper-real") == "real" and table_id_of("paper-real_quick") == "real"
    assert table_id_of("paper-real_calibration") is None  # derived: no recipe of its own
    d = recipe_dir(tmp_path / "runs" / "real", "paper-real", _real_runs())
    rep = build(d)
    rows = rep.tables["real"]
    r1 = row(rows, scenario="R1", variant="snn")
    assert (r1["n"], r1["k"], r1["S"], r1["task"]) == (4, 3, 75.0, 1)
    assert (r1["paper_S"], r1["paper_T"], r1["paper_l_Y"], r1["paper_d_G"]) == (
        90.0,
        7.885,
        1.151,
        0.026,
    )
    assert r1["paper_N_collisions"] is None  # the real table prints none
    assert r1["verdict"] == "paper inside CI" and r1["T_verdict"] == "paper inside CI"
    assert r1["l_Y_verdict"] == "nrtool lower"  # 0.9 in every trial < 1.151
    assert r1["acc_x"] == pytest.approx(np.mean([0.1, 1.1, 2.1, 3.1]))
    assert r1["acc_x_ci"][0] <= r1["acc_x"] <= r1["acc_x_ci"][1]
    assert r1["acc_z"] == pytest.approx(0.3) and r1["acc_z_verdict"] == "no paper value"
    r4 = row(rows, scenario="R4", variant="snn")
    assert (r4["S"], r4["paper_S"], r4["verdict"]) == (0.0, 66.7, "nrtool lower")
    # the paper's single baseline batch and its Task Average: the pooled rows
    base = row(rows, scenario="all", variant="baseline")
    assert (base["n"], base["k"], base["paper_S"], base["verdict"]) == (
        8,
        0,
        0.0,
        "paper inside CI",
    )
    avg = row(rows, scenario="all", variant="snn")
    assert (avg["n"], avg["k"], avg["paper_S"], avg["paper_l_Y"]) == (10, 6, 87.5, 0.972)
    t2 = row(rows, scenario="T2", variant="snn")
    assert (t2["n"], t2["k"], t2["paper_S"]) == (6, 3, None)
    assert rep.status("real") == "ok" and rep.status("real_calibration") == "not run"
    out = tmp_path / "out"
    written = {p.name for p in write_paper_report(rep, out)}
    figs = rep.manifest["tables"]["real"]["figures"]
    assert figs == ["real_metrics.png", "real_accelerations.png"] and set(figs) <= written
    doc = json.loads((out / "results.json").read_text())
    assert [r["scenario"] for r in doc["tables"]["real"]][:2] == ["R1", "R1"]
    md = (out / "tables.md").read_text()
    assert "(`real`)" in md and "acc_x [m/s²] (95 % CI)" in md and "90.0 (paper inside CI)" in md


def test_real_calibration_is_derived_from_the_compare_runs(tmp_path: Path) -> None:
    runs = []
    for inp, theta_rate, ratio in (("a.aedat4", 5.0, 0.9), ("b.aedat4", 9.0, 1.1)):
        for cal, theta, cr in (("none", 28.0, 0.01), ("rate", theta_rate, ratio)):
            metrics = {"real.n_events": 7000, "n_intervals": 2, "m1.theta": theta,
                       "m1.count_ratio": cr, "m5.theta": 99.0}  # fmt: skip
            doc = {"kind": "compare", "input": f"/data/{inp}", "calibrate": cal,
                   "metrics": metrics, "methods": ["m1", "m5"]}  # fmt: skip
            runs.append({"input": f"/data/{inp}", "doc": doc})
    d = recipe_dir(tmp_path / "cmp", "paper-real_vs_emulated", runs, kind="compare")
    rep = build(d)
    rows = rep.tables["real_calibration"]
    assert [r["input"] for r in rows] == ["/data/a.aedat4", "/data/b.aedat4", "all (median)"]
    a = rows[0]
    assert (a["theta_default"], a["theta_calibrated"], a["count_ratio_calibrated"]) == (28, 5, 0.9)
    assert a["theta_ratio"] == pytest.approx(5 / 28)
    assert (a["paper_theta_sim"], a["paper_theta_real"]) == (28.0, 45.0)
    assert a["paper_theta_ratio"] == pytest.approx(45 / 28) and a["verdict"] == "nrtool lower"
    assert rows[2]["theta_calibrated"] == pytest.approx(7.0)
    meta = rep.manifest["tables"]["real_calibration"]
    assert meta["status"] == "ok" and meta["recipe_dirs"][0]["path"] == str(d)
    assert meta["figures"] == [] and rep.status("real_vs_emulated") == "ok"
    md = to_markdown(rep)
    assert "(`real_calibration`)" in md and "28 → 45 (nrtool lower)" in md


def test_tune_studies_under_the_inputs_are_listed_and_linked(
    testing_dir: Path, tmp_path: Path
) -> None:
    study = tmp_path / "runs" / "tune_task1" / "abc"
    study.mkdir(parents=True)
    _write(study / "tune.json", {"recipe": "tune_task1", "study": "tune-abc"})
    cand = {"number": 7, "objective": 0.9, "params": {"emulate.theta": 31}, "S": 1.0, "T": 9.1}
    _write(
        study / "validation.json",
        {"n_candidates": 120, "selected": 7, "selected_on": "validation 4-11",
         "candidates": [cand], "base": {"S": 0.5, "T": 9.5}},
    )  # fmt: skip
    (study / "tune.html").write_text("<html></html>")
    running = tmp_path / "runs" / "tune_task1" / "still-running"
    running.mkdir()
    _write(running / "tune.json", {"recipe": "tune_task1", "study": "tune-def"})  # no validation
    out = tmp_path / "out"
    write_paper_report(build(testing_dir, tmp_path / "runs" / "tune_task1"), out)
    (st,) = json.loads((out / "results.json").read_text())["manifest"]["tune_studies"]
    assert st["study"] == "tune-abc" and st["n_candidates"] == 120
    assert st["selected"]["number"] == 7 and st["selected"]["params"] == {"emulate.theta": 31}
    assert st["base"]["S"] == 0.5
    page = (out / "index.html").read_text()
    # the page is copied into the report folder, which stands alone
    assert 'href="tune/tune_task1-tune-abc/tune.html"' in page
    assert (out / "tune" / "tune_task1-tune-abc" / "tune.html").read_text() == "<html></html>"
    assert "120 candidates; selected #7 on validation 4-11" in page
