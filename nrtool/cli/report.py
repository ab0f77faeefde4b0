"""``nrtool report table|plot RUN_DIR...``: tables and figures from run directories."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from nrtool.cli._options import ForceOpt, console

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

__all__ = ["register"]

RunDirs = Annotated[
    list[Path],
    typer.Argument(
        metavar="RUN_DIR...",
        help="Recipe directories of nrtool run, single run directories, replay-trial outputs, "
        "or folders above them.",
        show_default=False,
    ),
]
ByOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--by",
        help="Group by these columns too (repeatable; default: every other swept parameter).",
        show_default=False,
    ),
]
_TABLES = ("auto", "trials", "compute", "summary")
#: the figures ``report plot`` writes (``--force`` replaces existing ones)
FIGURES = ("success_rate.png", "T_l_Y.png", "compute_times.png", "*_vs_*.png")


def _inputs(run_dirs: list[Path]) -> dict[str, Path | None]:
    return {f"RUN_DIR {k + 1}": p for k, p in enumerate(run_dirs)}


def _atomic_write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(text)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)


def _tables(df: pd.DataFrame, which: str, by: list[str] | None) -> list:  # type: ignore[type-arg]
    from nrtool.errors import ConfigError
    from nrtool.reporting import tables as tb

    if which == "auto":
        if by is None:
            return tb.default_tables(df)
        out = [
            tb.trial_table(df, by) if set(df["kind"]) == {"trials"} else tb.summary_table(df, by)
        ]
        return [*out, tb.compute_table(df)]
    if which == "trials":
        return [tb.trial_table(df, by)]
    if which == "compute":
        return [tb.compute_table(df, by)]
    if which == "summary":
        return [tb.summary_table(df, by)]
    msg = f"--table {which!r}: expected one of {', '.join(_TABLES)}"
    raise ConfigError(msg)


def table_cmd(
    run_dirs: RunDirs,
    fmt: Annotated[str, typer.Option("--format", "-f", help="md, csv or latex.")] = "md",
    output: Annotated[
        Path | None,
        typer.Option(
            "-o", "--output", help="Write to this file (default: stdout).", show_default=False
        ),
    ] = None,
    which: Annotated[
        str,
        typer.Option(
            "--table",
            help="auto (the tables that fit the runs), trials, compute or summary.",
        ),
    ] = "auto",
    by: ByOpt = None,
    force: ForceOpt = False,
) -> None:
    """Paper-style tables: success rate with Wilson 95 % CI, T, l_Y, N_coll, d_G, speed, ζ̇, ratios.

    For closed-loop trials: one row per scenario and feedback mode (plus an "all" row); the
    compute table gives the mean time per call of each stage. For snn/emulate runs: mean ± std
    per swept combination. CSV holds one number per cell with units in the column names.
    An existing -o file is replaced only with --force.
    """
    from nrtool.cli._paths import Out, check_paths
    from nrtool.errors import ConfigError
    from nrtool.reporting.collect import collect_runs
    from nrtool.reporting.tables import FORMATS, render

    if fmt not in FORMATS:
        msg = f"--format {fmt!r}: expected one of {', '.join(FORMATS)}"
        raise ConfigError(msg)
    check_paths(_inputs(run_dirs), [Out("-o", output)], force=force)
    df = collect_runs(run_dirs)
    text = render(_tables(df, which, by), fmt)
    if output is None:
        typer.echo(text, nl=False)
        return
    _atomic_write(output, text)
    console().print(f"{len(df)} runs → {output}", highlight=False, soft_wrap=True)


def _save(fig: Figure, path: Path) -> None:
    from nrtool.reporting.plots import save_figure

    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.png")
    try:
        save_figure(fig, tmp)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)


def plot_figures(df: pd.DataFrame, out_dir: Path, by: list[str] | None = None) -> list[Path]:
    """Write the figures that fit the runs into ``out_dir``; return their paths."""
    from nrtool.errors import ConfigError
    from nrtool.reporting import plots
    from nrtool.reporting import tables as tb
    from nrtool.reporting.collect import swept_keys

    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    kinds = set(df["kind"])
    if kinds == {"trials"}:
        trials = tb.trial_table(df, by, pooled=False).numeric
        figs = {
            "success_rate.png": plots.success_rate_figure(trials),
            "T_l_Y.png": plots.metric_distributions_figure(df),
        }
    elif len(kinds) == 1 and kinds <= set(tb.SUMMARY_METRICS):
        kind = next(iter(kinds))
        summary = tb.summary_table(df, by)
        keys = [k for k in (by or swept_keys(df)) if k in summary.numeric.columns]
        figs = {}
        for key in keys[:1] or []:
            for metric, label in tb.SUMMARY_METRICS[kind]:
                if f"{metric}_mean" in summary.numeric.columns:
                    name = f"{metric}_vs_{key.replace('.', '_')}.png"
                    figs[name] = plots.metric_vs_parameter_figure(
                        summary.numeric, key, metric, label
                    )
    else:
        msg = f"the runs mix kinds ({', '.join(sorted(map(str, kinds)))}); plot one kind at a time"
        raise ConfigError(msg)
    with contextlib.suppress(ConfigError):  # runs without compute times: no such figure
        figs["compute_times.png"] = plots.compute_time_figure(tb.compute_table(df).numeric)
    for name, fig in figs.items():
        _save(fig, out_dir / name)
        written.append(out_dir / name)
    return written


def plot_cmd(
    run_dirs: RunDirs,
    output: Annotated[
        Path, typer.Option("-o", "--output", help="Folder for the PNG figures.", show_default=False)
    ],
    by: ByOpt = None,
    force: ForceOpt = False,
) -> None:
    """Figures: success rate per scenario with CI bars, T and l_Y baseline vs module, compute times.

    For snn/emulate runs: each metric against the first swept parameter, and compute times.
    Existing figures in the folder are replaced only with --force.
    """
    from nrtool.cli._paths import Out, check_paths
    from nrtool.reporting.collect import collect_runs

    check_paths(_inputs(run_dirs), [Out("-o", output, folder=True, names=FIGURES)], force=force)
    df = collect_runs(run_dirs)
    paths = plot_figures(df, output, by)
    console().print(
        f"{len(df)} runs → {len(paths)} figures in {output}: " + ", ".join(p.name for p in paths),
        highlight=False,
        soft_wrap=True,
    )


def register(app: typer.Typer) -> None:
    """Add the ``nrtool report`` group."""
    group = typer.Typer(help="Tables and figures from run directories.", no_args_is_help=True)
    group.command("table", no_args_is_help=True)(table_cmd)
    group.command("plot", no_args_is_help=True)(plot_cmd)
    app.add_typer(group, name="report")
