"""Stage parameters of a recipe's runs: heads per kind, validation, the offline kinds' configs.

Every value is validated by the stages' own configs. Kinds ``trials`` take the loop's and the
feedback's keys (:func:`nrtool.experiments.params.resolve_params`), ``snn``
``snn.*``/``decode.*``, ``emulate`` ``method``/``emulate.*``, ``compare`` ``METHOD.FIELD`` and
``methods`` ``emulate.METHOD.FIELD``, ``snn.*`` and ``decode.*``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from nrtool.core.config import build_config, parse_override, set_dotted
from nrtool.decode import DECODERS
from nrtool.emulate import EMULATORS, make_emulator
from nrtool.errors import ConfigError, RecipeError
from nrtool.experiments.compare_core import harness_defaults
from nrtool.experiments.offline_snn import SnnRunConfig
from nrtool.experiments.params import load_params, resolve_params
from nrtool.experiments.recipe.sweep import override_item

__all__ = [
    "KIND_PARAM_HEADS",
    "check_param_heads",
    "compare_set_items",
    "emulate_stage_config",
    "methods_stage_config",
    "snn_stage_config",
    "split_compare_items",
    "split_methods_items",
    "validate_method_items",
    "validate_stage_params",
]

#: Stage-parameter heads each kind accepts (None: everything ``resolve_params`` accepts, or,
#: for ``compare``, an emulation method's name: checked by :func:`validate_stage_params`).
KIND_PARAM_HEADS: dict[str, tuple[str, ...] | None] = {
    "trials": None,
    "snn": ("snn", "decode"),
    "emulate": ("method", "emulate"),
    "compare": None,
    "methods": ("emulate", "snn", "decode"),
}


def check_param_heads(kind: str, keys: Iterable[str], section: str, where: str) -> None:
    """Every dotted key starts with a head kind ``kind`` takes (:data:`KIND_PARAM_HEADS`).

    Raises:
        RecipeError: names ``where``, the ``section`` (``[set]``, ``[sweep]`` …) and the key.
    """
    heads = KIND_PARAM_HEADS[kind]
    if heads is None:
        return
    for key in keys:
        if key.split(".", 1)[0] not in heads:
            allowed = ", ".join(f"{h}.*" if h != "method" else h for h in heads)
            msg = f"{where}: {section} {key!r}: kind {kind!r} takes only {allowed} stage parameters"
            raise RecipeError(msg)


def _snn_decode(base: Mapping[str, Any]) -> dict[str, Any]:
    """The ``snn`` and ``decode`` tables of a parameter set (what kinds snn/methods use)."""
    return {k: v for k, v in base.items() if k in ("snn", "decode")}


def validate_stage_params(
    kind: str, params: str | None, base: Mapping[str, Any], values: Mapping[str, Any]
) -> None:
    """Validate the stage parameters of one run with the stages' own configs.

    Args:
        kind: the recipe's kind.
        params: the parameter-set name or resolved TOML path.
        base: that set's values (:func:`nrtool.experiments.params.load_params`).
        values: the run's stage parameters, ``{dotted key: value}``.

    Raises:
        NrtoolError: a bad key, value, method or decoder (``ConfigError``,
            ``UnknownPluginError``).
    """
    items = [override_item(k, v) for k, v in values.items()]
    if kind == "trials":
        resolve_params(params, items)
        return
    if kind == "snn":
        cfg = build_config(SnnRunConfig, _snn_decode(base), items)
        DECODERS.get(cfg.decode.decoder)
        return
    if kind == "compare":
        validate_method_items(split_compare_items(items), compare=True)
        return
    if kind == "methods":
        snn_items, per_method = split_methods_items(items)
        mcfg = build_config(SnnRunConfig, _snn_decode(base), snn_items)
        DECODERS.get(mcfg.decode.decoder)
        validate_method_items(per_method, compare=False)
        return
    emu_base = {k: v for k, v in base.items() if k in ("method", "emulate")}
    method = str(values.get("method", emu_base.get("method", "m1"))).strip().lower()
    cls = EMULATORS.get(method)
    emu_items = [i[len("emulate.") :] for i in items if i.startswith("emulate.")]
    build_config(cls.Config, dict(emu_base.get("emulate", {})), emu_items, where="emulate")


def split_compare_items(items: Iterable[str]) -> dict[str, list[str]]:
    """``METHOD.FIELD=VALUE`` items (kind ``compare``) → method → ``FIELD=VALUE`` items.

    Raises:
        ConfigError: an item without a method prefix.
    """
    out: dict[str, list[str]] = {}
    for item in items:
        key, _, value = item.partition("=")
        method, dot, rest = key.strip().partition(".")
        if not dot or not rest:
            msg = (
                f"{key.strip()!r}: kind 'compare' takes METHOD.FIELD stage parameters "
                "(the --set items of compare-methods), e.g. m1.theta"
            )
            raise ConfigError(msg)
        out.setdefault(method.strip().lower(), []).append(f"{rest}={value}")
    return out


def split_methods_items(items: Iterable[str]) -> tuple[list[str], dict[str, list[str]]]:
    """Kind ``methods``: (``snn.*``/``decode.*`` items, method → ``FIELD=VALUE`` items).

    Raises:
        ConfigError: an ``emulate.*`` item without a method (``emulate.theta``).
    """
    rest: list[str] = []
    per_method: dict[str, list[str]] = {}
    for item in items:
        key, _, value = item.partition("=")
        parts = key.strip().split(".")
        if parts[0] != "emulate":
            rest.append(item)
            continue
        if len(parts) < 3:
            msg = (
                f"{key.strip()!r}: kind 'methods' takes emulate.METHOD.FIELD (θ per method, "
                "e.g. emulate.m1.theta)"
            )
            raise ConfigError(msg)
        per_method.setdefault(parts[1].lower(), []).append(f"{'.'.join(parts[2:])}={value}")
    return rest, per_method


def validate_method_items(per_method: Mapping[str, Sequence[str]], *, compare: bool) -> None:
    """Build every named method with its items (the name, the keys and the values)."""
    defaults: Mapping[str, Mapping[str, Any]] = {}
    if compare:
        defaults = harness_defaults()
    for method, items in per_method.items():
        make_emulator(method, dict(defaults.get(method, {})), None, list(items))


def compare_set_items(overrides: Sequence[str], methods: Sequence[str]) -> list[str]:
    """The ``compare-methods`` ``--set`` items of a run of kind ``compare``.

    Args:
        overrides: the run's ``METHOD.FIELD=VALUE`` overrides (:attr:`RunSpec.overrides`).
        methods: the run's methods; items of other methods are left out.
    """
    keep = {m.strip().lower() for m in methods}
    out = []
    for item in overrides:
        head = item.partition("=")[0].strip().split(".", 1)[0].lower()
        if head in keep:
            out.append(item)
    return out


def methods_stage_config(
    params: str | None, overrides: Sequence[str]
) -> tuple[SnnRunConfig, dict[str, list[str]]]:
    """The ``snn``/``decode`` config and the per-method emulator items of a run of kind ``methods``.

    The ``snn``/``decode`` config starts from the parameter set's values (as kind ``snn``);
    each method starts from its own config defaults, with its ``emulate.METHOD.*`` items.

    Returns:
        ``(config with .snn and .decode, {method: ["FIELD=VALUE", ...]})``.
    """
    snn_items, per_method = split_methods_items(overrides)
    return build_config(SnnRunConfig, _snn_decode(load_params(params)), snn_items), per_method


def snn_stage_config(params: str | None, overrides: Sequence[str]) -> SnnRunConfig:
    """Build the ``snn``/``decode`` config of a run of kind ``snn`` (``.snn`` and ``.decode``)."""
    return build_config(SnnRunConfig, _snn_decode(load_params(params)), list(overrides))


def emulate_stage_config(
    params: str | None, overrides: Sequence[str]
) -> tuple[str, dict[str, Any]]:
    """The method and ``emulate`` parameters of a run of kind ``emulate``."""
    base = load_params(params)
    method = str(base.get("method", "m1"))
    emu: dict[str, Any] = dict(base.get("emulate", {}))
    for item in overrides:
        keys, value = parse_override(item)
        if keys == ["method"]:
            method = str(value)
        elif keys[0] == "emulate":
            set_dotted(emu, keys[1:], value)
    return method.strip().lower(), emu
