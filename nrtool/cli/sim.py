"""CLI commands of the sim group: ``nrtool scenarios`` and ``nrtool replay-trial``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from nrtool.cli._options import JsonOpt, SeedOpt, SetOpt, console

__all__ = ["register"]


def scenarios(
    as_json: JsonOpt = False,
    grid: Annotated[
        bool, typer.Option("--grid", help="Also list the 416 task-variable scenarios.")
    ] = False,
    scenarios_file: Annotated[
        Path | None, typer.Option("--scenarios-file", help="TOML file with [[scenario]] tables.")
    ] = None,
) -> None:
    """List the paper's scenarios 0-31 (with roles), custom ones and the task variables."""
    from nrtool.experiments.scenarios import (
        grid_scenarios,
        load_scenarios_toml,
        paper_scenarios,
        task_variables,
    )

    custom = load_scenarios_toml(scenarios_file) if scenarios_file else ()
    items = [*paper_scenarios(), *custom, *(grid_scenarios() if grid else ())]
    if as_json:
        doc = {
            "task_variables": task_variables(),
            "scenarios": [
                {"id": s.id, "role": s.role, **s.variables, "description": s.description}
                for s in items
            ],
        }
        typer.echo(json.dumps(doc, indent=2))
        return
    from rich.table import Table

    table = Table(title="Scenarios", show_lines=False)
    for col in ("id", "role", "task", "background", "obstacle", "color", "speed"):
        table.add_column(col)
    for s in items:
        table.add_row(s.id, s.role, str(s.task), s.background, s.obstacle, s.color, s.speed or "-")
    con = console()
    con.print(table)
    tv = task_variables()
    con.print(
        f"task-variable grid: {tv['n_grid']} scenarios; speeds (m/s): "
        + ", ".join(f"{k} {v}" for k, v in tv["speeds_mps"].items())
    )


def replay_trial(
    scenario: Annotated[
        str, typer.Option("--scenario", help="Paper id 0-31, grid id or custom id.")
    ],
    output: Annotated[Path, typer.Option("-o", "--output", help="Output directory.")],
    feedback: Annotated[
        str, typer.Option("--feedback", help="Feedback mode: none (baseline), snn, ...")
    ] = "none",
    seed: SeedOpt = 0,
    overrides: SetOpt = None,
    scenarios_file: Annotated[
        Path | None, typer.Option("--scenarios-file", help="TOML file with [[scenario]] tables.")
    ] = None,
    no_plot: Annotated[bool, typer.Option("--no-plot", help="Skip the 3D plot.")] = False,
    as_json: JsonOpt = False,
) -> None:
    """Replay one closed-loop trial in pybullet; write metrics.json, trajectory.h5 and a plot."""
    from nrtool.experiments.scenarios import get_scenario, load_scenarios_toml
    from nrtool.experiments.trial import replay_trial as run

    custom = load_scenarios_toml(scenarios_file) if scenarios_file else ()
    sc = get_scenario(scenario, custom)
    doc = run(
        sc, output, feedback=feedback, seed=seed, overrides=tuple(overrides or ()),
        plot=not no_plot,
    )  # fmt: skip
    if as_json:
        typer.echo(json.dumps(doc["metrics"], indent=2, sort_keys=True))
        return
    m = doc["metrics"]
    console().print(
        f"scenario {sc.id} ({sc.description}), feedback {feedback}, seed {seed}: "
        f"S={m['S']} N_collisions={m['N_collisions']} d_G={m['d_G']:.3f} m "
        f"l_Y={m['l_Y']:.3f} m T={m['T']:.2f} s ({m['reason']}) → {output}"
    )


def register(app: typer.Typer) -> None:
    """Add this module's commands to the root app."""
    app.command("scenarios")(scenarios)
    app.command("replay-trial")(replay_trial)
