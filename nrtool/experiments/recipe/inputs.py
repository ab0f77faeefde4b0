"""Option tables of a recipe's runs checked against the machine, with their inputs' digests.

Scenarios, feedbacks, methods and input files must exist and fit the kind; each input's sha256
enters the run's identity.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from nrtool.core.config import StageConfig
from nrtool.core.geometry import parse_size
from nrtool.emulate import EMULATORS
from nrtool.emulate.job import open_frames
from nrtool.errors import NrtoolError, RecipeError
from nrtool.experiments.recipe.digest import input_digest
from nrtool.experiments.recipe.models import (
    CompareOptions,
    EmulationOptions,
    MethodsOptions,
    OfflineOptions,
    Recipe,
    TrialsOptions,
)
from nrtool.experiments.scenarios import get_scenario, load_scenarios_toml
from nrtool.experiments.trial import FEEDBACKS

__all__ = ["check_options"]


def check_options(recipe: Recipe, opts: StageConfig, label: str) -> dict[str, str]:
    """Check names and paths of an option table; return the input digests.

    Args:
        recipe: the recipe (relative paths, error prefix).
        opts: the run's option table (a model of :data:`~nrtool.experiments.recipe.models
            .OPTION_MODELS`).
        label: the run's label, for messages.

    Returns:
        ``{resolved input path: sha256}``.

    Raises:
        RecipeError: names the file, the run and the option.
        NrtoolError: an unknown scenario or feedback (the caller adds the run).
    """
    where = recipe.where()
    inputs: dict[str, str] = {}
    if isinstance(opts, TrialsOptions):
        custom: tuple[Any, ...] = ()
        if opts.scenarios_file is not None:
            p = recipe.resolve_path(opts.scenarios_file, "scenarios_file")
            custom = load_scenarios_toml(p)
            inputs[str(p.resolve())] = input_digest(p)
        get_scenario(opts.scenario, custom)
        FEEDBACKS.get(opts.feedback)
    elif isinstance(opts, OfflineOptions | EmulationOptions):
        p = recipe.resolve_path(opts.input, "input")
        inputs[str(p.resolve())] = input_digest(p)
        if isinstance(opts, OfflineOptions) and opts.frames and opts.window is not None:
            msg = f"{where}: {label}: [offline] frames and window exclude each other"
            raise RecipeError(msg)
        if isinstance(opts, EmulationOptions) and opts.size is not None:
            try:
                parse_size(opts.size)
            except ValueError as err:
                msg = f"{where}: {label}: [emulation] size: {err}"
                raise RecipeError(msg) from None
    elif isinstance(opts, CompareOptions | MethodsOptions):
        p = recipe.resolve_path(opts.input, "input")
        inputs[str(p.resolve())] = input_digest(p)
        _check_frames_input(recipe, opts, p, label)
    return inputs


def _check_frames_input(
    recipe: Recipe, opts: CompareOptions | MethodsOptions, path: Path, label: str
) -> None:
    """The methods exist; the input has frames (and, for ``compare``, events; enough frames).

    Opens the input for its stream metadata only (no frames are read).

    Raises:
        RecipeError: names the file, the run and the option.
    """
    where = recipe.where()
    table = "compare" if isinstance(opts, CompareOptions) else "methods"
    for m in opts.methods:
        try:
            EMULATORS.get(m)
        except NrtoolError as err:
            msg = f"{where}: {label}: [{table}] methods: {err}"
            raise RecipeError(msg) from None
    try:
        rec = open_frames(path)
    except NrtoolError as err:
        msg = f"{where}: {label}: [{table}] input: {err}"
        raise RecipeError(msg) from None
    try:
        n_frames = rec.streams_of("frames")[0].count
        has_events = bool(rec.streams_of("events"))
    finally:
        rec.close()
    if isinstance(opts, CompareOptions):
        if not has_events:
            msg = (
                f"{where}: {label}: [compare] input {opts.input!r}: no event stream; kind "
                "'compare' needs a recording with frames and real events (nrtool "
                "compare-methods compares activity alone)"
            )
            raise RecipeError(msg)
        return
    if n_frames is not None and n_frames < 2:
        msg = (
            f"{where}: {label}: [methods] input {opts.input!r}: {n_frames} frame(s); a "
            "pair needs two"
        )
        raise RecipeError(msg)
    if opts.pairs is not None and n_frames is not None and max(opts.pairs) + 1 >= n_frames:
        msg = (
            f"{where}: {label}: [methods] pairs: pair ({max(opts.pairs)}, "
            f"{max(opts.pairs) + 1}) needs frame {max(opts.pairs) + 1}, but {opts.input!r} has "
            f"{n_frames} frames (indices 0..{n_frames - 1})"
        )
        raise RecipeError(msg)
