"""Loading a recipe: TOML → ``--set`` items → ``[quick]`` → a validated :class:`Recipe`.

Validates the recipe's own keys; its stage parameters are validated when it is expanded
(:func:`nrtool.experiments.recipe.expand.expand_recipe`).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from nrtool.core.config import format_validation_error, load_toml, parse_override, set_dotted
from nrtool.errors import ConfigError, RecipeError
from nrtool.experiments.recipe.models import KIND_TABLES, OPTION_MODELS, Recipe, TrialsOptions
from nrtool.experiments.recipe.sweep import SEED_AXIS, VARIANT_AXIS, flatten, override_item

__all__ = [
    "QUICK_SUFFIX",
    "apply_recipe_overrides",
    "load_recipe",
    "quick_items",
    "recipe_from_dict",
    "recipe_schema",
]


def recipe_from_dict(data: Mapping[str, Any], source: str | Path | None = None) -> Recipe:
    """Validate a recipe mapping (the parsed TOML).

    Raises:
        RecipeError: an unknown key, a wrong type or a table of another kind.
    """
    where = str(source) if source is not None else "recipe"
    try:
        recipe = Recipe.model_validate(
            {**dict(data), "source": str(source) if source is not None else None}
        )
    except ValidationError as err:
        msg = f"{where}: {format_validation_error(err)}"
        raise RecipeError(msg) from None
    own = KIND_TABLES[recipe.kind]
    for kind, table in KIND_TABLES.items():
        if table != own and table in data:
            msg = (
                f"{where}: [{table}] belongs to kind {kind!r}; this recipe is kind "
                f"{recipe.kind!r} (use [{own}])"
            )
            raise RecipeError(msg)
    if recipe.kind != "trials" and own not in data:
        need = "'space' and 'register_as'" if recipe.kind == "tune" else "'input'"
        msg = f"{where}: kind {recipe.kind!r} needs an [{own}] table with at least {need}"
        raise RecipeError(msg)
    if recipe.kind == "tune" and (recipe.sweep or recipe.variants):
        table = "[sweep]" if recipe.sweep else "[variants]"
        msg = f"{where}: {table}: kind 'tune' searches [tune.space]; it takes no {table}"
        raise RecipeError(msg)
    return recipe


def apply_recipe_overrides(data: Mapping[str, Any], overrides: Iterable[str]) -> dict[str, Any]:
    """Apply ``nrtool run --set`` items to a parsed recipe.

    ``KEY`` is a dotted path into the recipe (``seed``, ``trials.scenario``,
    ``sweep.decode.t_act``, ``set.decode.t_act``). A key whose first part is not a recipe field
    is a shortcut: a field of the kind's option table (``scenario=13``), ``trial_seed`` (the
    seed) or else a stage parameter (``decode.t_act=0.4`` → ``[set]``). A ``--set`` of a swept
    key fixes it: the axis is removed.

    Raises:
        ConfigError: an item without ``=``.
    """
    out: dict[str, Any] = json.loads(json.dumps(dict(data), default=str))
    kind = str(out.get("kind", "trials"))
    table = KIND_TABLES.get(kind, "trials")
    fields = set(OPTION_MODELS.get(kind, TrialsOptions).model_fields)
    for item in overrides:
        keys, value = parse_override(item)
        head = keys[0]
        sweep = out.setdefault("sweep", {})
        sweep_flat = flatten(sweep) if isinstance(sweep, Mapping) else {}
        if head == "sweep" and len(keys) > 1:
            sweep_flat[".".join(keys[1:])] = value
            out["sweep"] = sweep_flat
            continue
        # ``methods=[...]`` of kinds compare and methods is the option, not the table of
        # kind methods (the one option named like a table)
        option_named_like_table = len(keys) == 1 and head in fields and head in KIND_TABLES.values()
        if (
            head in Recipe.model_fields
            and head not in ("set", "sweep")
            and not option_named_like_table
        ):
            set_dotted(out, keys, value)
            if head == table and len(keys) == 2:
                sweep_flat.pop(keys[1], None)
                out["sweep"] = sweep_flat
            continue
        if head == "set":
            keys = keys[1:]
            if not keys:
                msg = f"--set {item!r}: give a stage parameter, e.g. set.decode.t_act=0.4"
                raise ConfigError(msg)
        dotted = ".".join(keys)
        if dotted == VARIANT_AXIS:
            # pick variants: the axis keeps its name and lists only these
            picked = value if isinstance(value, list) else [value]
            rest = {k: v for k, v in sweep_flat.items() if k != VARIANT_AXIS}
            out["sweep"] = {VARIANT_AXIS: picked, **rest}  # outermost, as without --set
            continue
        if dotted == SEED_AXIS:
            out["seed"] = value
        elif len(keys) == 1 and keys[0] in fields:
            out.setdefault(table, {})[keys[0]] = value
        else:
            st = out.setdefault("set", {})
            st_flat = flatten(st) if isinstance(st, Mapping) else {}
            st_flat[dotted] = value
            out["set"] = st_flat
        sweep_flat.pop(dotted, None)
        out["sweep"] = sweep_flat
    return out


#: Suffix of the name of a recipe's quick variant (``nrtool run --quick``).
QUICK_SUFFIX = "_quick"


def quick_items(data: Mapping[str, Any], where: str = "recipe") -> list[str]:
    """The ``--set`` items of a recipe's ``[quick]`` table (flattened, dotted keys).

    Raises:
        RecipeError: the recipe has no ``[quick]`` table.
    """
    table = data.get("quick")
    if not isinstance(table, Mapping) or not table:
        msg = f"{where}: --quick: this recipe has no [quick] table"
        raise RecipeError(msg)
    return [override_item(k, v) for k, v in flatten(table).items()]


def _is_quick(item: str) -> bool:
    key, sep, value = item.partition("=")
    return bool(sep) and key.strip() == "quick" and value.strip().lower() in ("true", "1")


def load_recipe(path: str | Path, overrides: Iterable[str] = (), *, quick: bool = False) -> Recipe:
    """Read a recipe TOML file, apply ``--set`` items and validate it (not its parameters).

    Args:
        path: the recipe file.
        overrides: ``--set`` items; ``quick=true`` is the same as ``quick``.
        quick: apply the recipe's ``[quick]`` items first and name it ``<name>_quick``.

    Raises:
        ConfigError: missing file or invalid TOML.
        RecipeError: bad recipe keys (see :func:`validate_recipe` for the stage parameters).
    """
    p = Path(path)
    if p.is_dir():
        msg = f"{p}: is a directory; give a recipe TOML file"
        raise RecipeError(msg)
    data = load_toml(p)
    ov = list(overrides)
    if any(_is_quick(i) for i in ov):
        quick = True
        ov = [i for i in ov if not _is_quick(i)]
    if quick:
        items = quick_items(data, str(p))
        data = apply_recipe_overrides(data, items)
        if not str(data.get("name", "")).endswith(QUICK_SUFFIX) and "name" not in flatten(
            data.get("quick", {})
        ):
            data["name"] = f"{data.get('name', p.stem)}{QUICK_SUFFIX}"
    if ov:
        data = apply_recipe_overrides(data, ov)
    return recipe_from_dict(data, p)


def recipe_schema() -> dict[str, Any]:
    """JSON schema of a recipe file."""
    schema = Recipe.model_json_schema()
    schema.get("properties", {}).pop("source", None)
    return schema
