"""Fabricated run directories with known numbers (no simulation needed)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

Fabricate = Callable[..., Path]


def _write(d: Path, name: str, obj: Any) -> None:
    (d / name).write_text(json.dumps(obj))


def make_trial_run(
    root: Path,
    scenario: str,
    feedback: str,
    seed: int,
    *,
    S: int,
    T: float,
    l_Y: float,
    snn_ms: float = 2.0,
    extra: dict[str, Any] | None = None,
    finished: bool = True,
) -> Path:
    """One run directory as nrtool run writes it, with the given metrics."""
    tag = "-".join(f"{k}{v}" for k, v in sorted((extra or {}).items()))
    d = root / f"s{scenario}-{feedback}-{seed}{tag}"
    d.mkdir(parents=True)
    values = dict(extra or {})
    status = "finished" if finished else "running"
    _write(d, "manifest.json", {
        "format": "nrtool-run-manifest", "scope": "run", "status": status,
        "recipe_name": "fab", "recipe_hash": "0" * 16, "run_id": d.name, "label": d.name,
        "kind": "trials", "seeds": {"seed": seed},
        "params": {"axes": {"scenario": scenario, "feedback": feedback, "trial_seed": seed,
                            **values},
                   "options": {"scenario": scenario, "feedback": feedback},
                   "values": values, "overrides": []},
    })  # fmt: skip
    if finished:
        calls = 10 if feedback != "none" else 0
        _write(d, "metrics.json", {
            "scenario": {"id": scenario, "task": 1}, "feedback": feedback, "seed": seed,
            "metrics": {"S": S, "T": T, "l_Y": l_Y, "N_collisions": 1 - S, "d_G": 0.02,
                        "speed_mean": 0.1, "zeta_dot_frac_in_band": 0.5, "reason": "goal"},
            "compute_times": {
                "snn": {"mean_s": snn_ms / 1e3, "total_s": calls * snn_ms / 1e3, "calls": calls,
                        "share": 0.25},
                "physics": {"mean_s": 1e-4, "total_s": 0.1, "calls": 1000, "share": 0.75},
                "total_s": 1.0,
            },
            "wall_s": 1.5,
        })  # fmt: skip
    return d


@pytest.fixture
def trial_runs(tmp_path: Path) -> Path:
    """Scenario 12: snn 3/4 successes, T = 10, 12, 14, 16; none 0/2, T = 8, 8.
    Scenario 13: snn 1/2, T = 20, 22; none 0/2, T = 10, 10. Plus one unfinished run."""
    root = tmp_path / "fab"
    for k, (s, t) in enumerate([(1, 10.0), (1, 12.0), (1, 14.0), (0, 16.0)]):
        make_trial_run(root, "12", "snn", k, S=s, T=t, l_Y=t / 10, snn_ms=2.0 + k)
    for k in range(2):
        make_trial_run(root, "12", "none", k, S=0, T=8.0, l_Y=0.8)
        make_trial_run(root, "13", "none", k, S=0, T=10.0, l_Y=1.0)
    make_trial_run(root, "13", "snn", 0, S=1, T=20.0, l_Y=2.0)
    make_trial_run(root, "13", "snn", 1, S=0, T=22.0, l_Y=2.2)
    make_trial_run(root, "13", "snn", 2, S=0, T=0.0, l_Y=0.0, finished=False)
    (root / "manifest.json").write_text(json.dumps({
        "format": "nrtool-run-manifest", "scope": "recipe", "recipe_name": "fab",
        "recipe_hash": "0" * 16, "kind": "trials"}))  # fmt: skip
    return root
