"""Expansion: a validated :class:`Recipe` → its deterministic, de-duplicated list of runs.

Axes are the Cartesian product of ``[sweep]`` in key order (first key outermost), with the
``variant`` axis of ``[variants]``; every distinct parameter combination is validated by the
stages' own configs before anything runs (:mod:`nrtool.experiments.recipe.stages`), every
option table against the machine (:mod:`nrtool.experiments.recipe.inputs`).
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from nrtool import __version__
from nrtool.core.config import StageConfig, format_validation_error
from nrtool.errors import ConfigError, NrtoolError, RecipeError
from nrtool.experiments.feedback import FEEDBACK_KEYS
from nrtool.experiments.params import DEFAULT_PARAMS, PARAMETER_SETS, load_params
from nrtool.experiments.recipe.digest import canonical_json, canonical_options, input_digest, run_id
from nrtool.experiments.recipe.inputs import check_options
from nrtool.experiments.recipe.models import KIND_TABLES, OPTION_MODELS, Recipe, RunSpec
from nrtool.experiments.recipe.stages import check_param_heads, validate_stage_params
from nrtool.experiments.recipe.sweep import (
    MAX_RUNS,
    SEED_AXIS,
    VARIANT_AXIS,
    flatten,
    override_item,
    parse_sweep_values,
)

__all__ = ["expand_recipe", "validate_recipe"]

#: per variant: option values, stage parameters, axis replacements
_Variants = dict[str, tuple[dict[str, Any], dict[str, Any], dict[str, list[Any]]]]


@dataclass(slots=True)
class _Context:
    """What every run of one recipe shares: its parameter set, ``[set]``, axes and variants."""

    recipe: Recipe
    where: str
    params_path: str | None
    params_digest: str | None
    base_params: dict[str, Any]
    set_items: dict[str, Any]
    axes: list[tuple[str, list[Any]]]
    option_axes: set[str]
    variants: _Variants = field(default_factory=dict)


def _context(recipe: Recipe) -> _Context:
    where = recipe.where()
    digest: str | None = None
    # A recipe without ``params`` runs the validated set, named explicitly: the name enters
    # every run's identity, so a later change of the default can never reuse these runs.
    params_path: str = DEFAULT_PARAMS
    if recipe.params is not None:
        if recipe.params in PARAMETER_SETS:
            params_path = recipe.params
        else:
            p = recipe.resolve_path(recipe.params, "params")
            params_path = str(p.resolve())
            digest = input_digest(p)
    try:
        base = load_params(params_path)
    except ConfigError as err:
        msg = f"{where}: params: {err}"
        raise RecipeError(msg) from None
    set_items = flatten(recipe.set)
    fields = set(OPTION_MODELS[recipe.kind].model_fields)
    axes: list[tuple[str, list[Any]]] = []
    option_axes: set[str] = set()
    n = 1
    for key, value in flatten(recipe.sweep).items():
        values = parse_sweep_values(key, value, f"{where}: ")
        # the product is checked axis by axis, before any seed check or expansion: each axis
        # is bounded by the limit, so n stays below _MAX_RUNS² and is never materialised
        n *= len(values)
        if n > MAX_RUNS:
            msg = (
                f"{where}: [sweep] expands to at least {n} runs (by key {key!r}), more than the "
                f"limit of {MAX_RUNS}; split the recipe"
            )
            raise RecipeError(msg)
        if key in fields:
            option_axes.add(key)
        elif key == SEED_AXIS:
            bad = [v for v in values if not isinstance(v, int) or isinstance(v, bool)]
            if bad:
                msg = f"{where}: [sweep] {key!r}: seeds must be integers, got {bad[0]!r}"
                raise RecipeError(msg)
        axes.append((key, values))
    variants = _variants(recipe, where, fields, axes)
    if any(SEED_AXIS in rep for _, _, rep in variants.values()) and SEED_AXIS not in dict(axes):
        # a variant gives its own trial seeds: the others keep the recipe's seed
        axes.append((SEED_AXIS, [recipe.seed]))
    if variants:
        names = [k for k, _ in axes]
        if VARIANT_AXIS in names:
            vals = dict(axes)[VARIANT_AXIS]
            bad = [v for v in vals if v not in variants]
            if bad:
                msg = (
                    f"{where}: [sweep] variant {bad[0]!r}: not a variant of this recipe "
                    f"({', '.join(variants)})"
                )
                raise RecipeError(msg)
            pos = names.index(VARIANT_AXIS)
            replaced = {k for _, _, rep in variants.values() for k in rep}
            early = [k for k in names[:pos] if k in replaced]
            if early:
                msg = (
                    f"{where}: [sweep] {early[0]!r} comes before 'variant' but a variant "
                    "replaces it; list 'variant' first"
                )
                raise RecipeError(msg)
        else:
            axes.insert(0, (VARIANT_AXIS, list(variants)))
    elif VARIANT_AXIS in dict(axes):
        msg = f"{where}: [sweep] variant: the recipe has no [variants] table"
        raise RecipeError(msg)
    total = 0
    for name in dict(axes).get(VARIANT_AXIS, [None]):
        m = 1
        rep = variants[name][2] if name is not None else {}
        for key, vals in axes:
            if key != VARIANT_AXIS:
                m *= len(rep.get(key, vals))
        total += m
    if total > MAX_RUNS:
        msg = f"{where}: the recipe expands to {total} runs, more than the limit of {MAX_RUNS}"
        raise RecipeError(msg)
    return _Context(
        recipe, where, params_path, digest, base, set_items, axes, option_axes, variants
    )


def _variants(
    recipe: Recipe, where: str, fields: set[str], axes: list[tuple[str, list[Any]]]
) -> _Variants:
    """Split each ``[variants.NAME]`` table into options, stage parameters and axis values."""
    axis_names = {k for k, _ in axes}
    out: _Variants = {}
    for name, table in recipe.variants.items():  # pydantic checked each is a table
        opts: dict[str, Any] = {}
        params: dict[str, Any] = {}
        rep: dict[str, list[Any]] = {}
        for key, value in flatten(table).items():
            if key == VARIANT_AXIS:
                msg = f"{where}: [variants.{name}] {key!r}: a variant cannot name variants"
                raise RecipeError(msg)
            if key == SEED_AXIS or key in axis_names:
                vals = parse_sweep_values(key, value, f"{where}: [variants.{name}] ")
                if key == SEED_AXIS and any(
                    not isinstance(v, int) or isinstance(v, bool) for v in vals
                ):
                    msg = f"{where}: [variants.{name}] {key!r}: seeds must be integers"
                    raise RecipeError(msg)
                rep[key] = vals
            elif key in fields:
                opts[key] = value
            else:
                params[key] = value
        out[name] = (opts, params, rep)
    return out


def _validate(ctx: _Context, values: Mapping[str, Any]) -> None:
    validate_stage_params(ctx.recipe.kind, ctx.params_path, ctx.base_params, values)


def _build_options(ctx: _Context, values: Mapping[str, Any], label: str) -> StageConfig:
    model = OPTION_MODELS[ctx.recipe.kind]
    base = ctx.recipe.options.model_dump(mode="json")
    base.update(values)
    try:
        return model.model_validate(base)
    except ValidationError as err:
        table = KIND_TABLES[ctx.recipe.kind]
        msg = f"{ctx.where}: {label}: [{table}] {format_validation_error(err)}"
        raise RecipeError(msg) from None


def _wrap(ctx: _Context, label: str, err: NrtoolError) -> RecipeError:
    return RecipeError(f"{ctx.where}: {label}: {err}")


def _resolved_options(ctx: _Context, opts: StageConfig) -> dict[str, Any]:
    d = opts.model_dump(mode="json")
    for key in ("input", "scenarios_file"):
        if d.get(key) is not None:
            d[key] = str(ctx.recipe.resolve_path(d[key], key).resolve())
    return d


def _label(axes: Mapping[str, Any]) -> str:
    parts = []
    for k, v in axes.items():
        short = k.rsplit(".", 1)[-1]
        if short == SEED_AXIS:
            short = "seed"
        val = Path(v).stem if k == "input" and isinstance(v, str) else v
        parts.append(f"{short}-{val}")
    text = "_".join(parts)
    text = re.sub(r"[^A-Za-z0-9._-]+", "", text)
    return text[:80].strip("._-")


def _effective(kind: str, options: Mapping[str, Any], values: dict[str, Any]) -> dict[str, Any]:
    if kind == "trials" and str(options.get("feedback", "")).strip().lower() == "none":
        # the baseline builds no perception pipeline: its results cannot depend on these keys
        return {k: v for k, v in values.items() if k.split(".", 1)[0] not in FEEDBACK_KEYS}
    if kind in ("compare", "methods"):
        # keys of methods this run does not include cannot change its results
        run = set(options.get("methods") or ())
        out = {}
        for k, v in values.items():
            parts = k.split(".")
            method = (
                parts[0] if kind == "compare" else (parts[1] if parts[0] == "emulate" else None)
            )
            if method is None or method.lower() in run:
                out[k] = v
        return out
    return values


def _combos(ctx: _Context) -> Iterator[dict[str, Any]]:
    if not ctx.variants:
        keys = [k for k, _ in ctx.axes]
        for combo in itertools.product(*(vals for _, vals in ctx.axes)):
            yield dict(zip(keys, combo, strict=True))
        return

    def walk(i: int, acc: dict[str, Any]) -> Iterator[dict[str, Any]]:
        if i == len(ctx.axes):
            yield dict(acc)
            return
        key, vals = ctx.axes[i]
        name = acc.get(VARIANT_AXIS)
        if name is not None:
            vals = ctx.variants[name][2].get(key, vals)
        for v in vals:
            acc[key] = v
            yield from walk(i + 1, acc)
        acc.pop(key, None)

    yield from walk(0, {})


def expand_recipe(recipe: Recipe, *, validate: bool = True) -> list[RunSpec]:
    """Expand a recipe into its runs (deterministic order; duplicates removed).

    Args:
        recipe: the recipe.
        validate: validate every distinct parameter combination with the stages' configs
            (fails before anything runs).

    Raises:
        RecipeError: a bad key or value; the message names the file, the run and the key.
    """
    if recipe.kind == "tune":
        # a study, not a list of runs: nrtool tune drives it (nrtool.experiments.tune)
        src = recipe.source or "RECIPE"
        msg = f"{recipe.where()}: kind 'tune' is a study; run it with `nrtool tune {src}`"
        raise RecipeError(msg)
    ctx = _context(recipe)
    where = ctx.where
    kind = recipe.kind
    param_axes = [
        k for k, _ in ctx.axes if k not in ctx.option_axes and k not in (SEED_AXIS, VARIANT_AXIS)
    ]
    check_param_heads(kind, ctx.set_items, "[set]", where)
    check_param_heads(kind, param_axes, "[sweep]", where)
    if validate:
        # each part alone first, so an error names its own key
        try:
            _validate(ctx, ctx.set_items)
        except NrtoolError as err:
            raise _wrap(ctx, "[set]" if ctx.set_items else "params", err) from None
        for key, vals in ctx.axes:
            if key in param_axes:
                for v in vals:
                    try:
                        _validate(ctx, {**ctx.set_items, key: v})
                    except NrtoolError as err:
                        raise _wrap(ctx, f"[sweep] {key}={v!r}", err) from None
    runs: list[RunSpec] = []
    seen: set[str] = set()
    checked_params: set[str] = set()
    checked_opts: dict[str, dict[str, str]] = {}
    if validate:
        for name, (_, vparams, _) in ctx.variants.items():
            check_param_heads(kind, vparams, f"[variants.{name}]", where)
            try:
                _validate(ctx, {**ctx.set_items, **vparams})
            except NrtoolError as err:
                raise _wrap(ctx, f"[variants.{name}]", err) from None
    for axes in _combos(ctx):
        label = _label(axes) or "run"
        vopts, vparams, _ = ctx.variants.get(axes.get(VARIANT_AXIS, ""), ({}, {}, {}))
        opt_vals = {**vopts, **{k: v for k, v in axes.items() if k in ctx.option_axes}}
        opts = _build_options(ctx, opt_vals, label)
        okey = canonical_json(opts.model_dump(mode="json"))
        if okey not in checked_opts:
            try:
                checked_opts[okey] = check_options(recipe, opts, label)
            except RecipeError:
                raise
            except NrtoolError as err:
                raise _wrap(ctx, label, err) from None
        inputs = checked_opts[okey]
        options = _resolved_options(ctx, opts)
        values = {**ctx.set_items, **vparams, **{k: axes[k] for k in param_axes}}
        values = _effective(kind, options, values)
        pkey = canonical_json(values)
        if validate and pkey not in checked_params:
            try:
                _validate(ctx, values)
            except NrtoolError as err:
                raise _wrap(ctx, label, err) from None
            checked_params.add(pkey)
        seed = int(axes.get(SEED_AXIS, recipe.seed))
        overrides = tuple(override_item(k, values[k]) for k in sorted(values))
        canon = {
            "kind": kind,
            "params": ctx.params_digest or ctx.params_path,
            "overrides": list(overrides),
            "options": canonical_options(options, inputs),
            "seed": seed,
            "nrtool": __version__,
        }
        rid = run_id(canon)
        if rid in seen:
            continue
        seen.add(rid)
        runs.append(
            RunSpec(
                index=len(runs),
                run_id=rid,
                label=label if ctx.axes else "",
                kind=kind,
                axes=axes,
                options=options,
                seed=seed,
                params=ctx.params_path,
                overrides=overrides,
                inputs=inputs,
            )
        )
    if not runs:  # pragma: no cover - product of non-empty axes is never empty
        msg = f"{where}: the recipe expands to no runs"
        raise RecipeError(msg)
    return runs


def validate_recipe(recipe: Recipe) -> list[RunSpec]:
    """Validate everything a recipe names; return its runs (alias of :func:`expand_recipe`)."""
    return expand_recipe(recipe, validate=True)
