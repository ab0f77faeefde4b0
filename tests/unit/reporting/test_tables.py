"""Tables: exact numbers on fabricated runs, the Wilson formula, the three formats."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from nrtool.errors import ConfigError
from nrtool.reporting.collect import collect_runs
from nrtool.reporting.tables import (
    compute_table,
    default_tables,
    render,
    summary_table,
    to_latex,
    to_markdown,
    trial_table,
)

Z = 1.959963984540054


def wilson(k: int, n: int) -> tuple[float, float]:
    p = k / n
    c = (p + Z * Z / (2 * n)) / (1 + Z * Z / n)
    h = Z * math.sqrt(p * (1 - p) / n + Z * Z / (4 * n * n)) / (1 + Z * Z / n)
    return max(0.0, c - h), min(1.0, c + h)


def test_trial_table_numbers(trial_runs: Path) -> None:
    t = trial_table(collect_runs([trial_runs]), n_boot=200)
    num = t.numeric
    assert list(num["scenario"]) == ["12", "12", "13", "13", "all", "all"]
    assert list(num["feedback"]) == ["snn", "none", "snn", "none", "snn", "none"]
    r = num.iloc[0]
    assert (r["n"], r["k"]) == (4, 3)
    assert r["S_pct"] == 75.0
    lo, hi = wilson(3, 4)
    assert r["S_ci95_lo_pct"] == pytest.approx(100 * lo)
    assert r["S_ci95_hi_pct"] == pytest.approx(100 * hi)
    # literature value of the Wilson 95 % interval of 3/4
    assert (r["S_ci95_lo_pct"], r["S_ci95_hi_pct"]) == pytest.approx((30.06, 95.44), abs=0.01)
    assert r["T_s_mean"] == 13.0
    assert r["T_s_std"] == pytest.approx(math.sqrt(20 / 3))
    assert r["l_Y_m_mean"] == pytest.approx(1.3)
    assert r["T_ratio"] == pytest.approx(13.0 / 8.0)
    assert r["l_Y_ratio"] == pytest.approx(1.3 / 0.8)
    assert r["N_collisions_mean"] == 0.25
    assert r["zeta_dot_in_band_pct"] == 50.0
    assert r["T_s_ci95_lo"] <= 13.0 <= r["T_s_ci95_hi"]
    assert r["T_s_ci95_lo"] >= 10.0 and r["T_s_ci95_hi"] <= 16.0
    base = num.iloc[1]
    assert (base["n"], base["k"], base["T_ratio"]) == (2, 0, 1.0)
    s13 = num.iloc[2]
    assert (s13["k"], s13["n"], s13["T_s_mean"], s13["T_ratio"]) == (1, 2, 21.0, 2.1)
    pooled = num.iloc[4]
    assert (pooled["k"], pooled["n"]) == (4, 6)
    assert pooled["S_ci95_lo_pct"] == pytest.approx(100 * wilson(4, 6)[0])
    assert math.isnan(pooled["T_ratio"])
    d = t.display
    assert list(d.columns) == [
        "scenario", "feedback", "n", "S [%]", "95 % CI [%]", "T [s]", "l_Y [m]", "N_coll",
        "d_G [m]", "speed [m/s]", "ζ̇ in ±2 °/s [%]", "T/T_base", "l_Y/l_base",
    ]  # fmt: skip
    assert d.iloc[0]["S [%]"] == "75 (3/4)"
    assert d.iloc[0]["95 % CI [%]"] == "30–95"
    assert d.iloc[0]["T [s]"] == "13.00 ± 2.58"


def test_bootstrap_is_reproducible(trial_runs: Path) -> None:
    df = collect_runs([trial_runs])
    a = trial_table(df, n_boot=300).numeric
    b = trial_table(df, n_boot=300).numeric
    assert a.equals(b)


def test_compute_table(trial_runs: Path) -> None:
    c = compute_table(collect_runs([trial_runs])).numeric
    snn = c[(c["feedback"] == "snn") & (c["stage"] == "snn")].iloc[0]
    # scenario 12 runs: 2, 3, 4, 5 ms; scenario 13: 2, 2 ms
    assert snn["runs"] == 6
    assert snn["mean_ms"] == pytest.approx((2 + 3 + 4 + 5 + 2 + 2) / 6)
    assert snn["share_pct"] == 25.0
    assert list(c["feedback"]) == ["snn", "snn", "none"]  # the baseline never calls the SNN
    assert list(c["stage"]) == ["snn", "physics", "physics"]


def test_formats(trial_runs: Path) -> None:
    tables = default_tables(collect_runs([trial_runs]))
    assert [t.name for t in tables] == ["trials", "compute"]
    md = to_markdown(tables[0])
    lines = md.splitlines()
    assert lines[0] == "**Closed-loop trials per scenario and feedback**"
    assert lines[2].startswith("| scenario | feedback | n | S [%] |")
    assert lines[3] == "|" + "|".join(["---"] * 13) + "|"
    assert "| 12 | snn | 4 | 75 (3/4) | 30–95 |" in md
    tex = to_latex(tables[0])
    assert r"\toprule" in tex and r"\bottomrule" in tex
    assert r"S [\%]" in tex and r"$\pm$" in tex and "30--95" in tex
    csv = render(tables, "csv")
    assert csv.startswith("# trials\nscenario,task,feedback,n,k,S_pct,S_ci95_lo_pct")
    assert "\n12,1,snn,4,3,75,30.0" in csv
    with pytest.raises(ConfigError, match="--format 'html'"):
        render(tables, "html")


def test_summary_table_for_other_kinds(tmp_path: Path) -> None:
    import json

    for i, (theta, n) in enumerate([(20, 100), (20, 110), (30, 80)]):
        d = tmp_path / f"r{i}"
        d.mkdir()
        (d / "manifest.json").write_text(json.dumps({
            "format": "nrtool-run-manifest", "scope": "run", "recipe_name": "e",
            "recipe_hash": "1" * 16, "kind": "emulate", "seeds": {"seed": i},
            "params": {"axes": {"emulate.theta": theta}, "values": {"emulate.theta": theta},
                       "options": {"input": "/x.mp4"}},
        }))  # fmt: skip
        (d / "metrics.json").write_text(json.dumps({
            "kind": "emulate", "metrics": {"n_events": n, "events_per_s": n * 2.0,
                                           "on_fraction": 0.5},
        }))  # fmt: skip
    df = collect_runs([tmp_path])
    s = summary_table(df)
    num = s.numeric
    assert list(num["emulate.theta"]) == [20, 30]
    assert list(num["n"]) == [2, 1]
    assert list(num["n_events_mean"]) == [105.0, 80.0]
    assert num["n_events_std"].iloc[0] == pytest.approx(math.sqrt(50))
    assert num["on_fraction_mean"].iloc[0] == 50.0
    assert list(s.display.columns) == ["emulate.theta", "n", "events", "events/s", "ON [%]"]
    with pytest.raises(ConfigError, match="kind trials expected"):
        trial_table(df)
