"""Golden test of the quick-start recipe (issue 12 §7): ``nrtool run recipes/quickstart.toml``.

The README and ``recipes/README.md`` give this recipe as the first thing to run. Its four
closed-loop trials (scenario 13, SNN feedback and baseline, trial seeds 0-1) are deterministic for
a seed, so every number of each run's ``metrics.json`` ``metrics`` is compared with the committed
values in ``golden/quickstart_metrics.json``: integers (success, collisions, sample counts) and
strings (the end reason) exactly, floats to a relative 1e-6 (absolute 1e-12 around 0).

That holds for the baseline runs (physics and control only). The SNN runs see rendered frames:
the rasteriser, emulator and SNN kernels are numba code compiled for the host CPU, so on another
CPU an edge pixel may come out one grey level apart and move φ by a hair. Their floats (and the
sample counts that follow T) are compared to a relative 5 %; success, collisions and the end
reason stay exact. A behaviour change of the pipeline moves them by far more.

A deliberate change of the trials' behaviour regenerates the file:
``NRTOOL_UPDATE_GOLDEN=1 pytest -p no:xdist tests/integration/test_golden_quickstart.py``
(the test then skips, naming the file it wrote; review its diff before committing).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[2]
RECIPE = REPO / "recipes" / "quickstart.toml"
GOLDEN = Path(__file__).with_name("golden") / "quickstart_metrics.json"
REL = 1e-6
ABS = 1e-12
#: tolerance of the runs with perception feedback (see the module docstring)
REL_PERCEPTION = 5e-2
ABS_PERCEPTION = 5e-3
#: integers compared exactly in every run
EXACT_COUNTS = ("S", "N_collisions")


def _runs(out: Path) -> dict[str, dict[str, Any]]:
    """Run label (``feedback-snn_seed-0``) → the ``metrics`` of its ``metrics.json``."""
    runs = {}
    for f in sorted(out.glob("*/metrics.json")):
        label = f.parent.name.split("--")[0]  # the directory is LABEL--HASH
        runs[label] = json.loads(f.read_text())["metrics"]
    return runs


def _mismatches(
    want: dict[str, Any], got: dict[str, Any], *, perception: bool = False
) -> list[str]:
    rel, abs_ = (REL_PERCEPTION, ABS_PERCEPTION) if perception else (REL, ABS)
    bad = [f"{k}: missing" for k in want if k not in got]
    bad += [f"{k}: not in the golden file" for k in got if k not in want]
    for k, w in want.items():
        if k not in got:
            continue
        g = got[k]
        loose_count = perception and isinstance(w, int) and k not in EXACT_COUNTS
        if isinstance(w, float) or loose_count:  # a measured quantity: to a tolerance
            # a float may read back as an int (0.0 → 0); a count must stay an integer
            kind_ok = isinstance(g, (int, float)) if isinstance(w, float) else type(g) is int
            if not (kind_ok and math.isclose(g, w, rel_tol=rel, abs_tol=abs_)):
                bad.append(f"{k}: {g!r} != {w!r} (rel {rel:g})")
        elif g != w or type(g) is not type(w):  # counts and names: exactly, same type
            bad.append(f"{k}: {g!r} != {w!r} (exact)")
    return bad


def test_the_readme_names_the_quickstart_recipe() -> None:
    assert "recipes/quickstart.toml" in (REPO / "README.md").read_text()
    assert "`quickstart.toml`" in (REPO / "recipes" / "README.md").read_text()
    assert RECIPE.is_file()


def test_mismatches_detects_each_kind_of_difference() -> None:
    want = {"S": 1, "T": 10.9, "reason": "goal", "d_G": 0.0298}
    assert _mismatches(want, dict(want)) == []
    assert _mismatches(want, {**want, "T": 10.9 * (1 + 1e-7)}) == []  # within rel 1e-6
    assert _mismatches(want, {**want, "T": 10.9 * (1 + 1e-5)}) == [
        "T: 10.900109 != 10.9 (rel 1e-06)"
    ]
    assert _mismatches(want, {**want, "S": 0}) == ["S: 0 != 1 (exact)"]
    assert _mismatches(want, {**want, "S": 1.0}) != []  # a count must stay an integer
    assert _mismatches(want, {**want, "reason": "timeout"}) == [
        "reason: 'timeout' != 'goal' (exact)"
    ]
    assert _mismatches(want, {"S": 1, "T": 10.9, "reason": "goal"}) == ["d_G: missing"]
    # perception runs: 5 % on measured values and sample counts, success still exact
    want["n_samples"] = 200
    near = {**want, "T": 10.9 * 1.01, "n_samples": 204}
    assert _mismatches(want, near, perception=True) == []
    assert _mismatches(want, {**near, "S": 0}, perception=True) == ["S: 0 != 1 (exact)"]
    assert _mismatches(want, {**want, "T": 12.0}, perception=True) == ["T: 12.0 != 10.9 (rel 0.05)"]


@pytest.mark.slow
@pytest.mark.sim
def test_quickstart_metrics_match_the_golden_values(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, cli: Any
) -> None:
    monkeypatch.setenv("NRTOOL_CACHE_DIR", str(tmp_path / "cache"))
    out = tmp_path / "quickstart"
    code, _, err = cli(["run", RECIPE, "-o", out, "-q"])
    assert code == 0, err
    runs = _runs(out)
    if os.environ.get("NRTOOL_UPDATE_GOLDEN") == "1":
        doc = json.loads(GOLDEN.read_text())
        doc["runs"] = runs
        GOLDEN.write_text(json.dumps(doc, indent=2) + "\n")
        pytest.skip(f"wrote {GOLDEN}")
    golden = json.loads(GOLDEN.read_text())["runs"]
    assert set(runs) == set(golden)
    # success counts over the sweep, exactly: SNN feedback avoids the obstacle, the baseline not
    assert {k: v["S"] for k, v in runs.items()} == {k: v["S"] for k, v in golden.items()}
    bad = {
        label: _mismatches(
            golden[label], runs[label], perception=not label.startswith("feedback-none")
        )
        for label in golden
    }
    assert not any(bad.values()), {k: v for k, v in bad.items() if v}
