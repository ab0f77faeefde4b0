"""``nrtool report table|plot|paper RUN_DIR...``: tables and figures from run directories."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from nrtool.cli._choices import TableFormat, TableKind
from nrtool.cli._options import ForceOpt, JsonOpt, console, echo_json
from nrtool.cli._paths import Out, check_paths
from nrtool.errors import ConfigError, ReaderError, RecipeError

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

    from nrtool.reporting.paper_model import PaperReport
    from nrtool.reporting.tables import TableDoc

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
#: the figures ``report plot`` writes (``--force`` replaces existing ones)
FIGURES = ("success_rate.png", "T_l_Y.png", "compute_times.png", "*_vs_*.png")


def _inputs(run_dirs: list[Path]) -> dict[str, Path | None]:
    return {f"RUN_DIR {k + 1}": p for k, p in enumerate(run_dirs)}


def _write_text(path: Path, text: str) -> None:
    from nrtool.core.atomic import write_atomic  # shutil & co.: not at `nrtool --help`

    write_atomic(path, lambda fh: fh.write(text.encode()))


def _tables(df: pd.DataFrame, which: TableKind, by: list[str] | None) -> list[TableDoc]:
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
    return [tb.summary_table(df, by)]


def tables_json(n_runs: int, tables: list[TableDoc]) -> dict[str, Any]:
    """``report table --json``: every table's numeric form, one record per row (NaN → null)."""
    import json

    return {
        "runs": n_runs,
        "tables": [
            {
                "name": t.name,
                "title": t.title,
                "rows": json.loads(t.numeric.to_json(orient="records")),
            }
            for t in tables
        ],
    }


def table_cmd(
    run_dirs: RunDirs,
    fmt: Annotated[
        TableFormat,
        typer.Option(
            "--format", "-f", help="Table format: md, csv or latex.", case_sensitive=False
        ),
    ] = TableFormat.md,
    output: Annotated[
        Path | None,
        typer.Option(
            "-o", "--output", help="Write to this file (default: stdout).", show_default=False
        ),
    ] = None,
    which: Annotated[
        TableKind,
        typer.Option(
            "--table",
            help="auto (the tables that fit the runs), trials, compute or summary.",
            case_sensitive=False,
        ),
    ] = TableKind.auto,
    by: ByOpt = None,
    force: ForceOpt = False,
    as_json: Annotated[
        bool,
        typer.Option(
            "--json",
            help="Print the tables as JSON on stdout (numbers, one record per row); -o still "
            "writes --format.",
        ),
    ] = False,
) -> None:
    """Paper-style tables: success rate with Wilson 95 % CI, T, l_Y, N_coll, d_G, speed, ζ̇, ratios.

    For closed-loop trials: one row per scenario and feedback mode (plus an "all" row); the
    compute table gives the mean time per call of each stage. For snn/emulate runs: mean ± std
    per swept combination. CSV holds one number per cell with units in the column names.
    An existing -o file is replaced only with --force.
    """
    from nrtool.reporting.collect import collect_runs
    from nrtool.reporting.tables import render

    check_paths(_inputs(run_dirs), [Out("-o", output)], force=force)
    df = collect_runs(run_dirs)
    tables = _tables(df, which, by)
    if output is not None:
        _write_text(output, render(tables, fmt.value))
    if as_json:
        echo_json(tables_json(len(df), tables))
    elif output is None:
        typer.echo(render(tables, fmt.value), nl=False)
    else:
        console().print(f"{len(df)} runs → {output}", highlight=False, soft_wrap=True)


def _save(fig: Figure, path: Path) -> None:
    from nrtool.core.atomic import atomic_path  # shutil & co.: not at `nrtool --help`
    from nrtool.reporting.plots import save_figure

    with atomic_path(path, keep_suffix=True) as tmp:  # matplotlib picks the format by suffix
        save_figure(fig, tmp)


def plot_figures(df: pd.DataFrame, out_dir: Path, by: list[str] | None = None) -> list[Path]:
    """Write the figures that fit the runs into ``out_dir``; return their paths."""
    from nrtool.reporting import run_plots as plots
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
    as_json: JsonOpt = False,
) -> None:
    """Figures: success rate per scenario with CI bars, T and l_Y baseline vs module, compute times.

    For snn/emulate runs: each metric against the first swept parameter, and compute times.
    Existing figures in the folder are replaced only with --force.
    """
    from nrtool.reporting.collect import collect_runs

    check_paths(_inputs(run_dirs), [Out("-o", output, folder=True, names=FIGURES)], force=force)
    df = collect_runs(run_dirs)
    paths = plot_figures(df, output, by)
    if as_json:
        echo_json({"runs": len(df), "output": str(output), "figures": [str(p) for p in paths]})
        return
    console().print(
        f"{len(df)} runs → {len(paths)} figures in {output}: " + ", ".join(p.name for p in paths),
        highlight=False,
        soft_wrap=True,
    )


def _environment() -> dict[str, object]:
    """The reporting machine for the report's manifest (SOURCE_DATE_EPOCH fixes created_at)."""
    from datetime import UTC, datetime

    from nrtool import __version__
    from nrtool.core.documents.manifest import git_revision, machine_info, now_utc, package_versions

    epoch = os.environ.get("SOURCE_DATE_EPOCH", "").strip()
    created = now_utc()
    if epoch.isdigit():  # reproducible builds' convention: the same inputs, the same bytes
        created = datetime.fromtimestamp(int(epoch), UTC).isoformat(timespec="seconds")
    return {
        "nrtool_version": __version__,
        "git": git_revision(),
        "machine": machine_info(),
        "packages": package_versions(),
        "created_at": created,
    }


PaperInputs = Annotated[
    list[Path],
    typer.Argument(
        metavar="RECIPE.toml|RUN_DIR...",
        help="Recipe files of recipes/paper/ (their runs are looked up under --runs-root), "
        "recipe directories of nrtool run, run directories, or folders above them.",
        show_default=False,
    ),
]


def resolve_paper_inputs(
    inputs: list[Path], *, quick: bool = False, runs_root: Path | None = None
) -> list[Path]:
    """Turn recipe files into their recipe directories; keep folders as they are.

    A recipe ``R.toml`` stands for ``<runs_root>/<name>/<hash>`` (``nrtool run``'s default
    directory; ``quick``: its ``_quick`` variant). One whose directory does not exist gives a
    one-line warning (its table is then "not run"), naming other hashes of the recipe found
    there (an edited recipe or another nrtool version).

    A recipe whose input files are missing on this machine (the real recordings of
    ``real_vs_emulated`` without ``../shared``) gives a warning too: its table is "not run".

    Raises:
        RecipeError: a recipe file that does not parse.
        ReaderError: no input left that exists.
    """
    import warnings

    from nrtool.experiments.recipe import load_recipe, recipe_hash
    from nrtool.experiments.runner import default_out_dir
    from nrtool.reporting.paper_model import PaperReportWarning

    out: list[Path] = []
    missing: list[str] = []
    for p in inputs:
        if p.suffix.lower() != ".toml" or p.is_dir():
            out.append(p)
            continue
        rec = load_recipe(p, quick=quick)
        try:
            digest = recipe_hash(rec)
        except RecipeError as err:
            # an input of the recipe is not on this machine (real recordings in ../shared):
            # nothing can have been run from it here, so its table is "not run"
            warnings.warn(f"{err}; its table is not run", PaperReportWarning, stacklevel=2)
            missing.append(str(p))
            continue
        d = default_out_dir(rec, digest, runs_root)
        if d.is_dir():
            out.append(d)
            continue
        others = (
            sorted(q.name for q in d.parent.iterdir() if q.is_dir()) if d.parent.is_dir() else []
        )
        hint = f"; other hashes there: {', '.join(others)}" if others else ""
        warnings.warn(
            f"{p}: no runs at {d} (run: nrtool run {p}{' --quick' if quick else ''}){hint}",
            PaperReportWarning,
            stacklevel=2,
        )
        missing.append(str(p))
    if not out:
        msg = f"no runs for any of the recipes {', '.join(missing)}"
        raise ReaderError(msg)
    return out


def paper_cmd(
    inputs: PaperInputs,
    output: Annotated[
        Path,
        typer.Option(
            "-o",
            "--output",
            help="Folder for the report (index.html, tables, figures).",
            show_default=False,
        ),
    ],
    quick: Annotated[
        bool,
        typer.Option("--quick", help="Recipe files stand for their quick variant (<name>_quick)."),
    ] = False,
    runs_root: Annotated[
        Path | None,
        typer.Option(
            "--runs-root",
            help="Where nrtool run put the recipe directories of recipe files "
            "[default: reports/runs].",
            show_default=False,
        ),
    ] = None,
    force: ForceOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """The paper's tables beside the paper's values: index.html, tables.md/.tex, results.json.

    Each table comes from the runs of recipe paper-<id> (or paper-<id>_quick): testing,
    methods_s30, decoding_s25, seeds_s31, compute_times, real_vs_emulated (and its θ calibration,
    real_calibration), methods_offline, unseen_grid and real (R1-R4); a table without runs is
    listed as not run. Success rates carry Wilson 95 %
    intervals, means percentile-bootstrap ones (seeded: the same runs give the same report),
    and every paper cell a verdict. Existing report files in the folder are replaced only with
    --force.
    """
    from nrtool.io.trajectory_h5 import read_perception_h5, read_trajectory_h5
    from nrtool.reporting.paper import OUTPUT_NAMES, build_paper_report, write_paper_report
    from nrtool.reporting.paper_model import TABLE_IDS

    outs = [Out("-o", output, folder=True, names=OUTPUT_NAMES)]
    check_paths(_inputs(inputs), outs, force=force)
    run_dirs = resolve_paper_inputs(inputs, quick=quick, runs_root=runs_root)
    check_paths(_inputs(run_dirs), outs, force=force)
    report = build_paper_report(
        run_dirs,
        environment=_environment(),
        read_trajectory=read_trajectory_h5,
        read_perception=read_perception_h5,
    )
    paths = write_paper_report(report, output, force=force)
    if as_json:
        echo_json(paper_json(report, TABLE_IDS, paths, output))
        return
    _print_paper_summary(report, TABLE_IDS, paths, output)


def paper_json(
    report: PaperReport, ids: tuple[str, ...], paths: list[Path], out: Path
) -> dict[str, Any]:
    """``report paper --json``: per table its status, runs and rows; the files written."""
    tables = {}
    for tid in ids:
        meta = report.manifest["tables"][tid]
        tables[tid] = {
            "status": meta["status"],
            "runs": meta["runs"] if meta["status"] == "ok" else 0,
            "rows": len(report.tables[tid]),
            "recipe_dirs": [d["path"] or d["recipe_name"] for d in meta["recipe_dirs"]],
        }
    return {"output": str(out), "files": [str(p) for p in paths], "tables": tables}


def _print_paper_summary(
    report: PaperReport, ids: tuple[str, ...], paths: list[Path], out: Path
) -> None:
    from rich.table import Table

    tab = Table(title=f"nrtool report paper → {out}", title_justify="left")
    for col in ("table", "status", "runs", "rows", "recipe directory"):
        tab.add_column(col, justify="right" if col in ("runs", "rows") else "left")
    for tid in ids:
        meta = report.manifest["tables"][tid]
        dirs = ", ".join(str(d["path"] or d["recipe_name"]) for d in meta["recipe_dirs"]) or "–"
        ok = meta["status"] == "ok"
        tab.add_row(tid, "ok" if ok else "[red]not run[/red]", str(meta["runs"]) if ok else "–",
                    str(len(report.tables[tid])), dirs)  # fmt: skip
    con = console()
    con.print(tab)
    n_png = sum(p.suffix == ".png" for p in paths)
    others = ", ".join(p.name for p in paths if p.suffix != ".png")
    con.print(f"{len(paths)} files in {out}: {others} and {n_png} figures", highlight=False,
              soft_wrap=True)  # fmt: skip


def register(app: typer.Typer) -> None:
    """Add the ``nrtool report`` group."""
    group = typer.Typer(help="Tables and figures from run directories.", no_args_is_help=True)
    group.command("table", no_args_is_help=True)(table_cmd)
    group.command("plot", no_args_is_help=True)(plot_cmd)
    group.command("paper", no_args_is_help=True)(paper_cmd)
    app.add_typer(group, name="report")
