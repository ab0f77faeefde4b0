"""The hostile-input harness (benchmarks/hostile.py --quick): every outcome is clean (issue 9).

About 40 crafted inputs (truncated, flipped, size fields set huge, empty and random files of
every format) go through ``inspect``, ``convert`` and ``emulate`` in subprocesses under a 3 GiB
address-space limit; each must exit 0 (optionally with ``warning:`` lines) or give exactly one
``error:`` line naming the input, with no traceback, noise, timeout or partial file left.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
HARNESS = REPO / "benchmarks" / "hostile.py"


@pytest.mark.slow
def test_quick_hostile_inputs_are_all_clean(tmp_path: Path) -> None:
    out = tmp_path / "hostile.json"
    r = subprocess.run(
        [sys.executable, str(HARNESS), "--quick", "--jobs", "2", "--json", str(out)],
        capture_output=True,
        text=True,
        timeout=900,
        cwd=tmp_path,
        check=False,
    )
    assert out.is_file(), f"harness wrote no report:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    report = json.loads(out.read_text())
    outcomes = report["outcomes"]
    assert 30 <= report["cases"] <= 60, report["cases"]
    # every command ran on every case, and the clean classes are all that occur
    assert {o["command"] for o in outcomes} == {"inspect", "convert", "emulate"}
    unclean = [
        f"{o['id']} {o['command']}: {o['cls']} (exit {o['exit']}): {o['first_line']}"
        for o in outcomes
        if o["cls"] not in ("ok", "warned", "clean-error")
    ]
    assert not unclean, "unclean outcomes:\n" + "\n".join(unclean)
    assert r.returncode == 0, r.stdout[-3000:]
    # the caps held: no run came near the 3 GiB address-space limit's resident equivalent
    assert max(o["peak_rss_mb"] for o in outcomes) < 3 * 1024
