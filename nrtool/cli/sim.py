"""CLI commands of the sim group: ``nrtool scenarios`` and ``nrtool replay-trial``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from nrtool.cli._choices import (
    EMULATION_METHODS,
    FEEDBACK_MODES,
    ReaderFormatOpt,
    emulator_registry,
    feedback_registry,
    registry_choice,
)
from nrtool.cli._options import (
    CliUsageError,
    Compression,
    CompressionOpt,
    JsonOpt,
    QuietOpt,
    SeedOpt,
    console,
    progress,
    set_option,
)
from nrtool.cli._paths import Out, check_paths
from nrtool.errors import ConfigError

if TYPE_CHECKING:
    from nrtool.core.documents.runs import TrialDocument

__all__ = ["register"]

TrialSetOpt = Annotated[
    list[str] | None,
    set_option(
        "motion.timeout_s=12",
        "a loop setting (motion.*, camera.*…) or, with perception feedback, a stage "
        "parameter (emulate.theta=30, snn.*, decode.*)",
    ),
]


def scenarios(
    as_json: JsonOpt = False,
    grid: Annotated[
        bool, typer.Option("--grid", help="Also list the 416 task-variable scenarios.")
    ] = False,
    scenarios_file: Annotated[
        Path | None, typer.Option("--scenarios-file", help="TOML file with [[scenario]] tables.")
    ] = None,
) -> None:
    """List the paper's scenarios 0-31 and R1-R4 (with roles), custom ones and task variables."""
    from nrtool.experiments.scenarios import (
        grid_scenarios,
        load_scenarios_toml,
        paper_scenarios,
        real_scenarios,
        task_variables,
    )

    check_paths({"--scenarios-file": scenarios_file}, [], force=None)

    custom = load_scenarios_toml(scenarios_file) if scenarios_file else ()
    items = [*paper_scenarios(), *real_scenarios(), *custom, *(grid_scenarios() if grid else ())]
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
    output: Annotated[Path, typer.Option("-o", "--output", help="Output directory.")],
    scenario: Annotated[
        str | None, typer.Option("--scenario", help="Paper id 0-31 or R1-R4, grid id or custom id.")
    ] = None,
    feedback: Annotated[
        str,
        typer.Option(
            "--feedback",
            help=f"Feedback mode: {', '.join(FEEDBACK_MODES)} (none: the baseline) or a "
            "plugin's name.",
            callback=registry_choice("--feedback", feedback_registry),
        ),
    ] = "none",
    method: Annotated[
        str | None,
        typer.Option(
            "--method",
            help=f"Emulation method ({', '.join(EMULATION_METHODS)} or a plugin's name; "
            "default: the parameter set's, M1).",
            show_default=False,
            callback=registry_choice("--method", emulator_registry),
        ),
    ] = None,
    seed: SeedOpt = 0,
    overrides: TrialSetOpt = None,
    params: Annotated[
        str | None,
        typer.Option(
            "--params",
            help="Parameter set: paper-sim (the validated set, used when omitted), "
            "spec-defaults (the spec's untuned values), paper-real (the paper's real-robot "
            "changes), tuned_task1, tuned_task1_v2, tuned_task1_v3, or a TOML file.",
        ),
    ] = None,
    scenarios_file: Annotated[
        Path | None, typer.Option("--scenarios-file", help="TOML file with [[scenario]] tables.")
    ] = None,
    video: Annotated[
        bool, typer.Option("--video", help="Also write camera_events.mp4 (events overlaid).")
    ] = False,
    baseline: Annotated[
        Path | None,
        typer.Option("--baseline", help="A baseline replay-trial directory to compare with."),
    ] = None,
    with_baseline: Annotated[
        bool, typer.Option("--with-baseline", help="Also run the baseline into DIR/baseline.")
    ] = False,
    no_record: Annotated[
        bool, typer.Option("--no-record", help="Skip recording.h5 (frames and events).")
    ] = False,
    compression: CompressionOpt = Compression.blosc_lz4,
    from_recording: Annotated[
        Path | None,
        typer.Option(
            "--from-recording",
            help="Replay a recorded EE trajectory kinematically (trajectory.h5, .npz, .csv, "
            "or a ROS bag / MCAP with pose topics).",
        ),
    ] = None,
    ee_topic: Annotated[
        str | None,
        typer.Option(
            "--ee-topic",
            help="With --from-recording of a bag/MCAP: the EE pose topic (TOPIC or "
            "TOPIC@CHILD_FRAME for /tf).",
        ),
    ] = None,
    obstacle_topic: Annotated[
        str | None,
        typer.Option(
            "--obstacle-topic",
            help="With --from-recording of a bag/MCAP: the obstacle pose topic (same syntax).",
        ),
    ] = None,
    fmt: ReaderFormatOpt = None,
    force: Annotated[
        bool, typer.Option("--force", help="Overwrite a finished output directory.")
    ] = False,
    no_plot: Annotated[bool, typer.Option("--no-plot", help="Skip the 3D plot.")] = False,
    quiet: QuietOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """Replay one closed-loop trial in pybullet; write metrics, trajectory, recording and a plot.

    A progress bar runs on stderr while the trial runs (not with --quiet or when stderr is not a
    terminal); --json prints the trial's metrics. The output folder must not be, or hold, an
    input (--baseline, --from-recording, …); a finished output folder is replaced only with
    --force.
    """
    if from_recording is None and (ee_topic or obstacle_topic or fmt):
        msg = "--ee-topic / --obstacle-topic / --format: need --from-recording"
        raise CliUsageError(msg)
    if from_recording is None and scenario is None:
        msg = "--scenario is required (or give --from-recording)"
        raise CliUsageError(msg)
    params_file = Path(params) if params is not None and params.endswith(".toml") else None
    check_paths(
        {
            "--scenarios-file": scenarios_file,
            "--params": params_file,
            "--baseline": baseline,
            "--from-recording": from_recording,
        },
        [Out("-o", output, folder=True)],
        force=None,  # the folder's own rule: a finished one is replaced only with --force
    )
    from nrtool.experiments.scenarios import get_scenario, load_scenarios_toml

    custom = load_scenarios_toml(scenarios_file) if scenarios_file else ()
    sc = None
    doc: TrialDocument
    if scenario is not None:
        try:
            sc = get_scenario(scenario, custom)
        except ConfigError as err:  # an unknown id is a bad option value: a usage error
            raise CliUsageError(str(err)) from None
    if from_recording is not None:
        from nrtool.experiments.replay import replay_recording

        with progress(transient=True, disable=quiet) as bar:
            bar.add_task(f"replay {from_recording.name}", total=None)
            doc = replay_recording(
                from_recording, output, scenario=sc, plot=not no_plot, force=force,
                ee_topic=ee_topic, obstacle_topic=obstacle_topic, format=fmt,
            )  # fmt: skip
        label = f"recording {from_recording}"
    else:
        assert sc is not None  # checked above
        from nrtool.experiments.trial import replay_trial as run

        # the bar follows simulated time up to the trial's timeout (it may end early: goal)
        with progress(transient=True, disable=quiet) as bar:
            task = bar.add_task(f"trial {sc.id} ({feedback})", total=None)

            def advance(phase: str, t_s: float, timeout_s: float) -> None:
                what = f"trial {sc.id} ({feedback})" if phase == "trial" else "baseline (none)"
                bar.update(task, description=what, completed=t_s, total=timeout_s)

            doc = run(
                sc, output, feedback=feedback, seed=seed, overrides=tuple(overrides or ()),
                params=params, method=method, plot=not no_plot, record=not no_record,
                video=video, baseline=baseline, run_baseline=with_baseline, force=force,
                compression=compression.value, on_progress=advance,
            )  # fmt: skip
        label = f"scenario {sc.id} ({sc.description}), feedback {feedback}, seed {seed}"
    if as_json:
        typer.echo(json.dumps(doc.metrics, indent=2, sort_keys=True))
        return
    m: dict[str, Any] = doc.metrics
    extra = ""
    if doc.vs_baseline is not None:
        r = doc.vs_baseline
        extra = f"; vs baseline T x{r.get('T_ratio', 0):.2f}, l_Y x{r.get('l_Y_ratio', 0):.2f}"
    console().print(
        f"{label}: S={m['S']} N_collisions={m['N_collisions']} d_G={m['d_G']:.3f} m "
        f"l_Y={m['l_Y']:.3f} m T={m['T']:.2f} s ({m['reason']}){extra} → {output}"
    )


def register(app: typer.Typer) -> None:
    """Add this module's commands to the root app."""
    app.command("scenarios")(scenarios)
    app.command("replay-trial")(replay_trial)
