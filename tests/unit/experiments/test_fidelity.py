"""The fidelity protocol's summary, table and figure (on synthetic trial rows: no simulation)."""

import json

import pytest

from nrtool.experiments.fidelity import PAPER_TESTING, main, markdown, plot_protocol, summarize


def _row(sid, feedback, seed, ok, t, l_y):
    return {"scenario": sid, "feedback": feedback, "seed": seed, "wall_s": 1.0, "S": int(ok),
            "N_collisions": 0 if ok else 2, "T": t, "l_Y": l_y, "d_G": 0.029, "reason": "goal",
            "speed_mean": 0.1}  # fmt: skip


def _rows():
    rows = []
    for sid, k in (("12", 19), ("17", 0)):
        rows.extend(_row(sid, "snn", s, s < k, 10.0, 1.0) for s in range(20))
        rows.append(_row(sid, "none", 0, False, 6.65, 0.622))
    return rows


def test_summary_rates_intervals_ratios_and_the_paper_column():
    summ = summarize(_rows())
    s12 = summ["12"]["snn"]
    assert s12["success"] == pytest.approx(0.95)
    lo, hi = s12["success_ci95"]
    assert 0.75 < lo < 0.95 < hi <= 1.0  # Wilson 95 % for 19/20
    assert summ["12"]["T_ratio"] == pytest.approx(10.0 / 6.65)
    doc = {"params": "p", "overrides": [], "trials": 20, "baseline_trials": 1, "summary": summ}
    md = markdown(doc)
    assert "| S (paper) |" in md
    assert f"{PAPER_TESTING['12'][0]:.1f} % |" in md  # 95.0 %
    assert "| 12 | 95 % (20) |" in md


def test_the_figure_is_written_from_protocol_jsons(tmp_path):
    doc = {"params": "p", "summary": summarize(_rows())}
    out = tmp_path / "fig.png"
    plot_protocol([doc], out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    src = tmp_path / "doc.json"
    src.write_text(json.dumps(doc))
    out2 = tmp_path / "fig2.png"
    main(["--replot", str(src), "-o", str(out2)])
    assert out2.stat().st_size > 10_000
