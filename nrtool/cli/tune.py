"""``nrtool tune RECIPE``: an Optuna study on the tuning scenarios, selection on validation.

Optuna and the simulator are imported inside the command (``nrtool --help`` stays fast).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from nrtool.cli._choices import Engine
from nrtool.cli._options import JsonOpt, QuietOpt, console, echo_json, int_range, progress
from nrtool.cli._paths import Out, check_paths
from nrtool.cli.run import MAX_JOBS, AddressOpt, EngineOpt, RecipeArg, RecipeSetOpt

if TYPE_CHECKING:
    from collections.abc import Iterable, Sequence

    from optuna.trial import FrozenTrial

    from nrtool.experiments.tune_plan import TrialOutcome, TrialTask, TunePlan
    from nrtool.experiments.tune_select import TuneResult

__all__ = ["register", "result_json"]


def result_json(result: TuneResult) -> dict[str, Any]:
    """``tune --json``: the study, its counts, the base set, the validation and the winner."""
    plan = result.plan
    return {
        "recipe": plan.recipe.name, "study": plan.study_name, "study_hash": plan.study_hash,
        "out_dir": str(plan.out_dir), "db": str(plan.db_path), "n_trials": plan.options.n_trials,
        "counts": result.counts(), "ran": result.state.ran, "recovered": result.state.recovered,
        "base_tuning": result.state.base.as_dict(), "base_validation": result.base,
        "validation": result.validation, "selected": result.selected,
        "beats_base": result.beats_base,
        "registered": None if result.registered is None else str(result.registered),
        "report": str(result.report), "wall_s": result.wall_s,
    }  # fmt: skip


def _dry_run(plan: TunePlan, as_json: bool) -> None:
    o = plan.options
    doc = {
        "recipe": plan.recipe.name, "study": plan.study_name, "out_dir": str(plan.out_dir),
        "params": plan.params, "space": [s.key for s in plan.space], "n_trials": o.n_trials,
        "tuning": o.scenarios, "seeds": o.seeds, "validation": o.validation,
        "validation_seeds": o.val_seeds, "top_k": o.top_k, "register_as": o.register_as,
    }  # fmt: skip
    if as_json:
        echo_json(doc)
        return
    n_trials = o.n_trials * len(o.scenarios) * len(o.seeds)
    n_val = (o.top_k + 1) * len(o.validation) * len(o.val_seeds)
    console().print(
        f"{plan.recipe.name}: {o.n_trials} candidates over {', '.join(s.key for s in plan.space)}; "
        f"at most {n_trials} tuning trials, {n_val} validation trials → {plan.out_dir}",
        highlight=False, soft_wrap=True,
    )  # fmt: skip


def _summary(result: TuneResult) -> None:
    from rich.table import Table

    table = Table(title=f"{result.plan.recipe.name}: top candidates on validation")
    for col in ("candidate", "parameters", "tuning J", "validation J", "S", "T [s]", "l_Y [m]"):
        table.add_column(col)
    b = result.base
    table.add_row(
        f"base set {result.plan.params}", "-", "-", f"{b['objective']:.3f}", f"{b['S']:.3f}",
        f"{b['T']:.2f}", f"{b['l_Y']:.3f}",
    )  # fmt: skip
    for r in result.validation:
        mark = " *" if r["number"] == result.selected["number"] else ""
        params = " ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                          for k, v in r["params"].items())  # fmt: skip
        if r.get("objective") is None:
            table.add_row(f"#{r['number']}{mark}", params, f"{r['tuning']:.3f}",
                          f"error: {r.get('error')}", "", "", "")  # fmt: skip
            continue
        table.add_row(
            f"#{r['number']}{mark}", params, f"{r['tuning']:.3f}", f"{r['objective']:.3f}",
            f"{r['S']:.3f}", f"{r['T']:.2f}", f"{r['l_Y']:.3f}",
        )  # fmt: skip
    con = console()
    con.print(table)
    c = result.counts()
    if result.registered is not None:
        reg = f"registered {result.registered}"
    elif not result.beats_base:
        reg = (
            f"not registered: the base set {result.plan.params} stays best on validation "
            f"(J {b['objective']:.3f} vs {result.selected['objective']:.3f}; "
            '[tune] register_if = "always" registers the best candidate anyway)'
        )
    else:
        reg = "not registered"
    con.print(
        f"{c['complete']} complete, {c['pruned']} pruned, {c['fail']} failed "
        f"({result.state.ran} run now) in {result.wall_s:.1f} s; selected #"
        f"{result.selected['number']}, {reg}; report {result.report}",
        highlight=False, soft_wrap=True, markup=False,
    )  # fmt: skip


def tune_cmd(
    recipe: RecipeArg,
    set_: RecipeSetOpt = None,
    output: Annotated[
        Path | None,
        typer.Option(
            "-o",
            "--output",
            show_default=False,
            help="Study directory (default reports/runs/<name>/<study hash>).",
        ),
    ] = None,
    jobs: Annotated[
        int,
        typer.Option(
            "--jobs",
            "-j",
            callback=int_range("--jobs", 1, MAX_JOBS),
            help=f"Candidates evaluated at once (worker processes), 1 to {MAX_JOBS}.",
        ),
    ] = 1,
    engine: EngineOpt = Engine.local,
    address: AddressOpt = None,
    register_dir: Annotated[
        Path | None,
        typer.Option(
            "--register-dir",
            show_default=False,
            help="Folder of the registered set (default: the checkout's recipes/, "
            "where --params NAME finds it).",
        ),
    ] = None,
    force: Annotated[
        bool, typer.Option("--force", help="Replace a set an earlier nrtool tune registered.")
    ] = False,
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="Validate and show the study; run nothing.")
    ] = False,
    quiet: QuietOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """Tune a parameter set: an Optuna study, selection on validation, registration.

    The candidates run on the tuning scenarios, the best top_k again on the validation
    scenarios; the winner is registered as recipes/<register_as>.toml. The study lives in
    <dir>/study.db: a killed run resumes where it stopped (run the same command again).
    Testing scenarios are refused. Exit code 1 on errors, 2 on usage errors.
    """
    from contextlib import ExitStack, nullcontext

    from nrtool.experiments import parallel
    from nrtool.experiments.recipe import load_recipe
    from nrtool.experiments.tune_plan import plan_tune, run_trial_task
    from nrtool.experiments.tune_select import run_tune

    check_paths({"RECIPE": recipe}, [Out("-o", output, folder=True)], force=None)
    parallel.check_engine(engine.value, jobs, address)
    plan = plan_tune(load_recipe(recipe, set_ or []), output)
    if dry_run:
        _dry_run(plan, as_json)
        return

    def evaluate(tasks: Sequence[TrialTask]) -> Iterable[TrialOutcome]:
        return parallel.execute(
            run_trial_task, tasks, jobs=jobs, engine=engine.value, address=address
        )

    with ExitStack() as stack:
        bar = stack.enter_context(progress(disable=quiet))
        study_task = bar.add_task(f"{plan.recipe.name} candidates", total=plan.options.n_trials)
        val: dict[str, Any] = {}

        def on_study(done: int, total: int, trial: FrozenTrial | None) -> None:
            bar.update(study_task, completed=done)
            if trial is not None and trial.state.name == "FAIL":
                err = trial.user_attrs.get("error")
                bar.console.print(f"[red]candidate {trial.number} failed:[/red] {err}",
                                  highlight=False)  # fmt: skip

        def on_validation(done: int, total: int) -> None:
            if "task" not in val:
                val["task"] = bar.add_task("validation", total=total)
            bar.update(val["task"], completed=done)

        # one Ray connection for the whole study: every round reuses it
        session = parallel.ray_session(address) if engine.value == "ray" else nullcontext()
        with session:
            result = run_tune(
                plan, evaluate, jobs=jobs, register_dir=register_dir, force=force,
                on_study=on_study, on_validation=on_validation,
            )  # fmt: skip
    if as_json:
        echo_json(result_json(result))
    else:
        _summary(result)


def register(app: typer.Typer) -> None:
    """Add ``nrtool tune``."""
    app.command("tune", no_args_is_help=True)(tune_cmd)
