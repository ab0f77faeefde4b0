"""Experiments: scenarios (task × variables) and single-trial replays."""

from nrtool.experiments.scenarios import (
    PAPER_SCENARIOS,
    Geometry,
    Scenario,
    get_scenario,
    grid_scenarios,
    iter_scenarios,
    load_scenarios_toml,
    paper_scenarios,
    task_variables,
)

__all__ = [
    "PAPER_SCENARIOS",
    "Geometry",
    "Scenario",
    "get_scenario",
    "grid_scenarios",
    "iter_scenarios",
    "load_scenarios_toml",
    "paper_scenarios",
    "task_variables",
]
