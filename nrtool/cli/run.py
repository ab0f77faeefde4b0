"""``nrtool run RECIPE`` and ``nrtool recipe validate|schema``: recipes → run directories."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from nrtool.cli._choices import Engine
from nrtool.cli._options import JsonOpt, QuietOpt, console, echo_json, int_range, progress
from nrtool.cli._paths import Out, check_paths
from nrtool.errors import NrtoolError

if TYPE_CHECKING:
    from collections.abc import Sized

    from nrtool.experiments.recipe import RunSpec
    from nrtool.experiments.runner import RecipePlan, RecipeResult

__all__ = ["register"]

#: at most this many worker processes (each holds a Python interpreter, numpy, torch…)
MAX_JOBS = 256

#: ``--engine`` of the commands that run trials in parallel (``run``, ``tune``)
EngineOpt = Annotated[
    Engine,
    typer.Option(
        "--engine",
        help="local (process pool) or ray (the distributed extra).",
        case_sensitive=False,
    ),
]
#: ``--address`` of the same commands
AddressOpt = Annotated[
    str | None,
    typer.Option(
        "--address",
        metavar="HOST:PORT",
        help="Ray cluster to run on (with --engine ray): the head node's HOST:PORT from "
        "`ray start --head`, ray://HOST:PORT or auto. Default: RAY_ADDRESS, else a local "
        "cluster for this run. nrtool must be installed on every node.",
        show_default=False,
    ),
]

RecipeArg = Annotated[
    Path,
    typer.Argument(
        metavar="RECIPE", help="Recipe TOML file (see recipes/README.md).", show_default=False
    ),
]


RecipeSetOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        help="Override the recipe, dotted KEY=VALUE (repeatable): seed=3, scenario=13, "
        "decode.t_act=0.4 (a stage parameter), sweep.trial_seed=0..9.",
        show_default=False,
    ),
]
QuickOpt = Annotated[
    bool,
    typer.Option(
        "--quick",
        help="The recipe's quick variant: its [quick] items first (1-2 trials per cell), "
        "named <name>_quick. Same as --set quick=true.",
    ),
]


def _axes_text(spec: RunSpec) -> str:
    return " ".join(f"{k}={v}" for k, v in spec.axes.items()) or "-"


def _dry_run(plan: RecipePlan, as_json: bool) -> None:
    from rich.table import Table

    done = plan.finished()
    if as_json:
        echo_json({
            "recipe": plan.recipe.name,
            "recipe_hash": plan.recipe_hash,
            "out_dir": str(plan.out_dir),
            "runs": [
                {"index": spec.index, "run": spec.dirname, "axes": spec.axes, "seed": spec.seed,
                 "finished": fin}
                for spec, fin in zip(plan.runs, done, strict=True)
            ],
        })  # fmt: skip
        return
    table = Table(title=f"{plan.recipe.name}: {len(plan.runs)} runs → {plan.out_dir}")
    for col in ("#", "run", "swept values", "seed", "status"):
        table.add_column(col)
    for spec, fin in zip(plan.runs, done, strict=True):
        table.add_row(
            str(spec.index), spec.dirname, _axes_text(spec), str(spec.seed),
            "finished" if fin else "to do",
        )  # fmt: skip
    con = console()
    con.print(table)
    con.print(
        f"{sum(done)} finished, {len(done) - sum(done)} to run (recipe hash {plan.recipe_hash})",
        highlight=False,
    )


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def result_json(result: RecipeResult) -> dict[str, Any]:
    """``run --json``: the recipe directory, the counts and every run's outcome."""
    return {
        "recipe": result.plan.recipe.name,
        "recipe_hash": result.plan.recipe_hash,
        "out_dir": str(result.plan.out_dir),
        "wall_s": result.wall_s,
        "counts": result.counts,
        "runs": [
            {
                "run_id": o.run_id, "label": o.label, "index": o.index, "status": o.status,
                "wall_s": o.wall_s, "summary": o.summary, "error": o.error, "run_dir": o.run_dir,
            }
            for o in result.outcomes
        ],
    }  # fmt: skip


def _summary(result: RecipeResult) -> None:
    from rich.table import Table

    keys: list[str] = []
    for o in result.outcomes:
        keys.extend(k for k in o.summary if k not in keys)
    table = Table(title=f"{result.plan.recipe.name} ({result.plan.recipe_hash})")
    for col in ("run", "status", "wall [s]", *keys):
        table.add_column(col)
    for o in result.outcomes:
        status = o.status if o.error is None else f"failed: {o.error}"
        table.add_row(
            o.label or o.run_id, status, f"{o.wall_s:.2f}",
            *(_fmt(o.summary.get(k, "")) for k in keys),
        )  # fmt: skip
    con = console()
    con.print(table)
    c = result.counts
    con.print(
        f"{c['done']} run, {c['skipped']} already finished, {c['failed']} failed in "
        f"{result.wall_s:.1f} s → {result.plan.out_dir}",
        highlight=False,
        soft_wrap=True,
    )


def run_cmd(
    recipe: RecipeArg,
    set_: RecipeSetOpt = None,
    output: Annotated[
        Path | None,
        typer.Option(
            "-o",
            "--output",
            help="Recipe directory (default reports/runs/<name>/<hash>).",
            show_default=False,
        ),
    ] = None,
    jobs: Annotated[
        int,
        typer.Option(
            "--jobs",
            "-j",
            help=f"Parallel runs, 1 to {MAX_JOBS}.",
            callback=int_range("--jobs", 1, MAX_JOBS),
        ),
    ] = 1,
    engine: EngineOpt = Engine.local,
    address: AddressOpt = None,
    force: Annotated[bool, typer.Option("--force", help="Rerun finished runs too.")] = False,
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="List the expanded runs; run nothing.")
    ] = False,
    quiet: QuietOpt = False,
    quick: QuickOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """Run a recipe: every run of its sweep into a resumable, content-addressed directory.

    Finished runs (with metrics.json) are skipped, so an interrupted sweep resumes where it
    stopped; --force reruns them. Exit code 1 when any run failed. The recipe directory must
    not hold the recipe file. With --engine ray the runs' files come back to this machine
    (no shared filesystem needed); input files must exist at the same paths on every node.
    """
    from contextlib import ExitStack

    from nrtool.experiments.parallel import check_engine
    from nrtool.experiments.recipe import load_recipe
    from nrtool.experiments.runner import plan_recipe, run_recipe

    check_paths({"RECIPE": recipe}, [Out("-o", output, folder=True)], force=None)
    check_engine(engine.value, jobs, address)
    rec = load_recipe(recipe, set_ or [], quick=quick)
    if dry_run:
        _dry_run(plan_recipe(rec, output), as_json)
        return
    with ExitStack() as stack:
        state: dict[str, Any] = {}

        def on_plan(plan: RecipePlan, n: int) -> None:
            bar = stack.enter_context(progress(disable=quiet))
            state["bar"] = bar
            state["task"] = bar.add_task(f"{plan.recipe.name}", total=len(plan.runs))

        def on_run(outcome: Any) -> None:
            bar = state.get("bar")
            if bar is not None:
                bar.advance(state["task"])
                if outcome.status == "failed":
                    bar.console.print(
                        f"[red]run {outcome.label or outcome.run_id} failed:[/red] {outcome.error}",
                        highlight=False,
                    )

        result = run_recipe(
            rec, out_dir=output, jobs=jobs, engine=engine.value, address=address, force=force,
            on_plan=on_plan, on_run=on_run,
        )  # fmt: skip
    if as_json:
        echo_json(result_json(result))
    else:
        _summary(result)
    failed = result.counts["failed"]
    if failed:
        msg = f"{failed} of {len(result.outcomes)} runs failed (see their log.txt)"
        raise NrtoolError(msg)


def validate_cmd(
    recipe: RecipeArg, set_: RecipeSetOpt = None, quick: QuickOpt = False, as_json: JsonOpt = False
) -> None:
    """Validate a recipe and every stage parameter it names; print the number of runs."""
    from nrtool.experiments.recipe import expand_recipe, load_recipe, recipe_hash

    check_paths({"RECIPE": recipe}, [], force=None)

    rec = load_recipe(recipe, set_ or [], quick=quick)
    if rec.kind == "tune":  # a study, not runs: validated by its planner; "runs" = candidates
        from nrtool.experiments.tune_plan import plan_tune

        runs: Sized = range(plan_tune(rec).options.n_trials)
    else:
        runs = expand_recipe(rec)
    if as_json:
        echo_json({
            "recipe": str(recipe), "name": rec.name, "kind": rec.kind, "runs": len(runs),
            "recipe_hash": recipe_hash(rec), "valid": True,
        })  # fmt: skip
        return
    console().print(
        f"{recipe}: valid; kind {rec.kind}, {len(runs)} runs, hash {recipe_hash(rec)}",
        highlight=False,
        soft_wrap=True,
    )


def schema_cmd(
    as_json: Annotated[
        bool, typer.Option("--json", help="Accepted for symmetry: the schema is JSON anyway.")
    ] = False,
) -> None:
    """Print the JSON schema of recipe files."""
    from nrtool.experiments.recipe import recipe_schema

    typer.echo(json.dumps(recipe_schema(), indent=2))


def register(app: typer.Typer) -> None:
    """Add ``nrtool run`` and the ``nrtool recipe`` group."""
    app.command("run", no_args_is_help=True)(run_cmd)
    group = typer.Typer(
        help="Recipe files: validate them, print their schema.", no_args_is_help=True
    )
    group.command("validate", no_args_is_help=True)(validate_cmd)
    group.command("schema")(schema_cmd)
    app.add_typer(group, name="recipe")
