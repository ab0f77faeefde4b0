"""Named parameter sets of the closed loop and how ``--params`` / ``--set`` are resolved.

A parameter set is a nested mapping with the same keys as ``--set``: the top-level keys
``method``, ``emulate``, ``snn`` and ``decode`` configure the feedback
(:class:`nrtool.experiments.feedback.FeedbackConfig`), every other key the loop
(:class:`nrtool.sim.loop.LoopConfig`, e.g. ``motion.delta_obs``). ``--params`` takes a name from
:data:`PARAMETER_SETS` or a TOML file with those keys; ``--set`` items are applied on top.

The values live in one place only: each registered name is the file ``recipes/NAME.toml`` of
the checkout (:data:`RECIPES_DIR`), read on first use and cached (:data:`PARAMETER_SET_FILES`
maps names to files; ``default`` is an older name of ``spec-defaults``). A set registered by
``nrtool tune`` needs no entry there: every ``recipes/*.toml`` with a ``[provenance]`` table
whose ``tool`` is ``"nrtool tune"`` is registered under its file stem
(:func:`registered_sets`; the table itself is not a parameter). This module holds the registry,
the loading, validation and lookup, never a value.

``default`` is the spec's defaults (``algorithms.md`` §11). ``tuned_task1`` is the set tuned on
the **tuning** scenarios 1–3 only (as the paper did), ``recipes/tuned_task1.toml``; how it was
found is in that file's comments and in the fidelity report. ``tuned_task1_v2`` is
``tuned_task1`` plus a radius of influence p₀ = 20 cells, re-tuned on scenarios 1–3 (validation
4 and 6 as a check) after the scene lighting was calibrated for M1 visibility
(:mod:`nrtool.sim.scenes`); it is ``recipes/tuned_task1_v2.toml``. Both sets are meant for the
current (sun) lighting; the earlier ``tuned_task1`` numbers in the report were measured under
the old lighting. ``tuned_task1_v3`` (tuned on scenario 1 with the Task 1 validation scenarios
4–6 as the check; ``recipes/tuned_task1_v3.toml``) renders the camera at 320×240 and erodes with
s_BE = 2 at that resolution, which removes the background's sub-2-px ego-motion edges but keeps
a near obstacle's outline; with the background gone the decoder gain can be high (C_δ 12000,
φ_max 500) and θ low (20). It meets the Task 1 fidelity target (93 % on testing 12–16) at about
3× the render cost of the 160×120 sets.

Stable names (registered names never change meaning; a re-tuned set gets a new name and
becomes the default only after the fidelity protocol has validated it):

- ``paper-sim`` — the set the fidelity protocol validated, today the values of
  ``tuned_task1_v3``. It is what ``--params`` and a recipe without ``params`` use
  (:data:`DEFAULT_PARAMS`).
- ``spec-defaults`` — the spec's untuned values (``algorithms.md`` §11); ``default`` is its
  older name, kept with the same meaning.
- ``paper-real`` — ``paper-sim`` with the paper's five real-robot changes (its "Real
  Experiments" section): K_p 5 → 2, K_d 10 → 5, K_i 0 → 5, δ_y 0.01 → 0.02 m and θ → 45. The
  paper applied them to its simulation set; nrtool applies the same absolute values to its
  validated one. For recordings of a real arm and camera, not validated in simulation.
"""

from __future__ import annotations

import copy
import re
import tomllib
from collections.abc import Iterable, Iterator, Mapping
from functools import cache
from pathlib import Path
from typing import Any

from nrtool.core.config import apply_overrides, build_config, load_toml
from nrtool.emulate import EMULATORS
from nrtool.errors import ConfigError
from nrtool.experiments.feedback import FEEDBACK_KEYS, FeedbackConfig, split_overrides
from nrtool.sim.loop import LoopConfig

__all__ = [
    "DEFAULT_PARAMS",
    "PARAMETER_SETS",
    "PARAMETER_SET_FILES",
    "RECIPES_DIR",
    "TUNE_TOOL",
    "ResolvedParams",
    "load_params",
    "parameter_set_path",
    "registered_sets",
    "resolve_params",
    "validate_parameter_sets",
]

#: The set used when ``--params`` (or a recipe's ``params``) is not given.
DEFAULT_PARAMS = "paper-sim"

#: The folder of the parameter-set files: ``recipes/`` of the checkout nrtool runs from.
RECIPES_DIR = Path(__file__).resolve().parents[2] / "recipes"

#: Registered names → file stem in :data:`RECIPES_DIR` (iteration order of
#: :data:`PARAMETER_SETS`). A registered name never changes meaning (module docstring).
PARAMETER_SET_FILES: dict[str, str] = {
    "default": "spec-defaults",  # the older name of spec-defaults, same meaning
    "tuned_task1": "tuned_task1",
    "tuned_task1_v2": "tuned_task1_v2",
    "tuned_task1_v3": "tuned_task1_v3",
    "spec-defaults": "spec-defaults",
    "paper-sim": "paper-sim",
    "paper-real": "paper-real",
}


#: The ``[provenance] tool`` of the sets that ``nrtool tune`` registers (module docstring).
TUNE_TOOL = "nrtool tune"
#: The table that marks a tuned set (and is not a parameter).
_PROVENANCE = "provenance"
_PROVENANCE_RE = re.compile(r"^\s*\[\s*provenance\s*\]", re.MULTILINE)


@cache  # keyed by the folder's modification time: a newly registered set changes it
def _tuned_sets(directory: str, mtime_ns: int) -> dict[str, str]:
    out: dict[str, str] = {}
    for p in sorted(Path(directory).glob("*.toml")):
        try:
            text = p.read_text(encoding="utf-8", errors="replace")
            if not _PROVENANCE_RE.search(text):
                continue  # most files: no TOML parse
            prov = tomllib.loads(text).get(_PROVENANCE)
        except (OSError, tomllib.TOMLDecodeError):
            continue  # not a set; parameter_set_path reports a broken one by name
        if isinstance(prov, Mapping) and prov.get("tool") == TUNE_TOOL:
            out[p.stem] = p.stem
    return out


def registered_sets() -> dict[str, str]:
    """Registered names → file stems: :data:`PARAMETER_SET_FILES`, then the tuned sets.

    A tuned set is a ``RECIPES_DIR/*.toml`` with ``[provenance] tool = "nrtool tune"``
    (module docstring); it never replaces a name of :data:`PARAMETER_SET_FILES`.
    """
    try:
        mtime = RECIPES_DIR.stat().st_mtime_ns
    except OSError:
        return dict(PARAMETER_SET_FILES)
    tuned = _tuned_sets(str(RECIPES_DIR), mtime)
    return {
        **PARAMETER_SET_FILES,
        **{k: v for k, v in tuned.items() if k not in PARAMETER_SET_FILES},
    }


def parameter_set_path(name: str) -> Path:
    """The TOML file of the registered set ``name`` (``recipes/<stem>.toml``).

    Raises:
        ConfigError: ``name`` is not registered.
    """
    sets = registered_sets()
    stem = sets.get(name)
    if stem is None:
        names = ", ".join(sorted(sets))
        msg = f"--params {name!r}: not a parameter set ({names})"
        raise ConfigError(msg)
    return RECIPES_DIR / f"{stem}.toml"


@cache  # a recipe looks its set up once per run; a set file is written (nrtool tune) only
# under a name that no earlier lookup of this process found
def _read_set(name: str) -> dict[str, Any]:
    path = parameter_set_path(name)
    if not path.is_file():
        msg = (
            f"--params {name!r}: {path} not found (the parameter sets are the TOML files of "
            "the recipes/ folder of an nrtool checkout)"
        )
        raise ConfigError(msg)
    data = load_toml(path)  # keys and values: validated by resolve_params
    data.pop(_PROVENANCE, None)
    return data


class _ParameterSets(Mapping[str, dict[str, Any]]):
    """Read-only view of the registered sets; each lookup returns a fresh deep copy."""

    def __getitem__(self, name: str) -> dict[str, Any]:
        if name not in registered_sets():
            raise KeyError(name)
        return copy.deepcopy(_read_set(name))

    def __iter__(self) -> Iterator[str]:
        return iter(registered_sets())

    def __len__(self) -> int:
        return len(registered_sets())

    def __contains__(self, name: object) -> bool:
        # a name test reads no file while the folder is unchanged (recipes ask it often)
        return name in PARAMETER_SET_FILES or name in registered_sets()


#: Named parameter sets (nested, ``--set`` key layout), read from :data:`RECIPES_DIR`.
PARAMETER_SETS: Mapping[str, dict[str, Any]] = _ParameterSets()


def load_params(spec: str | Path | None) -> dict[str, Any]:
    """Return the parameter set named ``spec`` or read from a TOML file (None → ``paper-sim``).

    Raises:
        ConfigError: neither a known name nor a readable TOML file.
    """
    text = DEFAULT_PARAMS if spec is None else str(spec)
    if text in PARAMETER_SETS:
        return PARAMETER_SETS[text]
    p = Path(text)
    if p.suffix.lower() == ".toml" or p.exists():
        # a registered set given by its path reads as by its name: [provenance] is no parameter
        return {k: v for k, v in load_toml(p).items() if k != _PROVENANCE}
    names = ", ".join(sorted(PARAMETER_SETS))
    msg = f"--params {text!r}: not a parameter set ({names}) or a TOML file"
    raise ConfigError(msg)


class ResolvedParams:
    """The loop config and the feedback config mapping of one run.

    Attributes:
        loop: the loop's config.
        feedback: the feedback's config.
        source: the parameter-set name or file (:data:`DEFAULT_PARAMS` when none was given).
    """

    def __init__(self, loop: LoopConfig, feedback: FeedbackConfig, source: str) -> None:
        self.loop = loop
        self.feedback = feedback
        self.source = source

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready record of both configs."""
        return {
            "params": self.source,
            "loop": self.loop.model_dump(mode="json"),
            "feedback": self.feedback.model_dump(mode="json"),
        }


def _split(values: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    loop = {k: v for k, v in values.items() if k not in FEEDBACK_KEYS}
    fb = {k: v for k, v in values.items() if k in FEEDBACK_KEYS}
    return loop, fb


def _check_emulator(fb: FeedbackConfig) -> None:
    """Validate ``emulate.*`` against the method's own config now (fail before any run)."""
    cls = EMULATORS.get(fb.method.strip().lower())
    try:
        build_config(cls.Config, dict(fb.emulate))
    except ConfigError as err:
        msg = f"--set emulate ({fb.method}): {err}"
        raise ConfigError(msg) from None


def resolve_params(
    params: str | Path | None = None,
    overrides: Iterable[str] = (),
    *,
    method: str | None = None,
) -> ResolvedParams:
    """Resolve ``--params``, ``--method`` and ``--set`` into validated configs.

    Raises:
        ConfigError: an unknown key or a bad value; the message starts with ``--set`` or
            ``--params`` and names the key.
    """
    base = load_params(params)
    loop_base, fb_base = _split(base)
    loop_ov, fb_ov = split_overrides(list(overrides))
    if method is not None:
        fb_base["method"] = method.strip().lower()
    try:
        build_config(LoopConfig, loop_base)
        build_config(FeedbackConfig, fb_base)
    except ConfigError as err:
        msg = f"--params {params}: {err}"
        raise ConfigError(msg) from None
    try:
        loop = build_config(LoopConfig, apply_overrides(loop_base, loop_ov))
        fb = build_config(FeedbackConfig, apply_overrides(fb_base, fb_ov))
    except ConfigError as err:
        msg = f"--set {err}"
        raise ConfigError(msg) from None
    _check_emulator(fb)
    return ResolvedParams(loop, fb, str(params) if params is not None else DEFAULT_PARAMS)


def validate_parameter_sets() -> dict[str, ResolvedParams]:
    """Resolve every registered set (file present, TOML valid, every key and value accepted).

    Raises:
        ConfigError: the first set that does not validate (the message names it).
    """
    return {name: resolve_params(name) for name in PARAMETER_SETS}
