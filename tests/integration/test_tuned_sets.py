"""The registered tuned sets reproduce what their studies measured (issue 13)."""

from __future__ import annotations

import pytest

from nrtool.experiments.params import load_params
from nrtool.experiments.scenarios import get_scenario
from nrtool.experiments.trial import build_trial, run_setup
from nrtool.metrics import trial_metrics


def _metrics(params: str, scenario: str, seed: int) -> dict[str, float]:
    setup = build_trial(get_scenario(scenario), "snn", params, seed)
    return trial_metrics(run_setup(setup).trajectory, delta_g=setup.loop.motion.delta_g)


def test_narrow_keeps_theta_and_phi_max_of_paper_sim() -> None:
    narrow, base = load_params("tuned_task1_narrow"), load_params("paper-sim")
    assert narrow["emulate"]["theta"] == base["emulate"]["theta"] == 20.0
    assert narrow["decode"]["pf"]["phi_max"] == base["decode"]["pf"]["phi_max"] == 500.0
    assert "provenance" not in narrow  # read like any set; the study is in the TOML's table


@pytest.mark.slow  # two closed-loop Task 4 trials
def test_narrow_wins_validation_scenario_8_where_paper_sim_collides() -> None:
    # tune_task1_narrow's validation (validation/21.json, base.json): scenario 8 seed 0, the
    # registered set S 1, T 8.2 s, d_obs_min 0.168 m; paper-sim S 0 (1 collision), 0.118 m.
    narrow = _metrics("tuned_task1_narrow", "8", 0)
    base = _metrics("paper-sim", "8", 0)
    assert narrow["S"] == 1 and narrow["N_collisions"] == 0
    assert base["S"] == 0 and base["N_collisions"] >= 1
    assert narrow["T"] == pytest.approx(8.2, abs=0.3)
    assert narrow["d_obs_min"] == pytest.approx(0.168, abs=0.01)
    assert narrow["d_obs_min"] > base["d_obs_min"] + 0.03
