"""Experiment recipes: one TOML file → a validated, deterministic list of runs.

A recipe names what to run (``kind``), the stage parameters, the seed and a ``[sweep]`` grid::

    name = "ablation_decoders"
    kind = "trials"                  # trials | snn | emulate | compare | methods
    seed = 0                         # root seed of every run (unless swept as trial_seed)
    params = "paper-sim"             # a named parameter set or a TOML file (default paper-sim)

    [set]                            # stage parameters, keys as in --set (nested or dotted)
    "motion.timeout_s" = 15.0
    [set.decode.pf]
    phi_max = 150.0

    [trials]                         # the kind's own options (one table, named after the kind)
    scenario = "12"
    feedback = "snn"

    [sweep]                          # a grid: every combination is one run
    feedback = ["snn", "raw-events", "random-events", "none"]
    scenario = ["12", "13"]
    trial_seed = "0..4"              # inclusive integer range: 0, 1, 2, 3, 4
    "decode.t_act" = [0.3, 0.5]

Kinds and their option tables:

* ``trials`` (``[trials]``, :class:`TrialsOptions`) — closed-loop replay trials
  (:func:`nrtool.experiments.trial.replay_trial`); stage parameters are the loop's and the
  feedback's keys (:func:`nrtool.experiments.params.resolve_params` validates them);
* ``snn`` (``[offline]``, :class:`OfflineOptions`) — the C-SNN and a decoder over an event
  recording (the wiring of ``nrtool snn``); stage parameters ``snn.*`` and ``decode.*``
  (decoder ablations: ``"decode.decoder" = ["fst", "raw-events", "random-events"]``; weight
  seeds: ``"snn.weight_seed" = [1, 2, 3]``);
* ``emulate`` (``[emulation]``, :class:`EmulationOptions`) — emulation of an input with one
  method per run: stage parameters ``method`` and ``emulate.*`` (the method's own config, e.g.
  ``"emulate.theta" = [20, 28, 36]``);
* ``compare`` (``[compare]``, :class:`CompareOptions`) — the paper's "emulator vs DAVIS346":
  :func:`nrtool.experiments.compare.compare_methods` on a recording with frames and real events
  (``nrtool compare-methods``); stage parameters ``METHOD.FIELD`` (``"m1.theta" = 30``, the
  ``--set`` items of ``compare-methods``), validated against that method's config; the params set
  is not used (the methods run at their own defaults, as ``compare-methods`` runs them);
* ``methods`` (``[methods]``, :class:`MethodsOptions`) — the paper's appendix F: event images
  and C-SNN responses of each method on the same frame pairs
  (:mod:`nrtool.experiments.methods_offline`); stage parameters ``emulate.METHOD.FIELD`` (θ per
  method, e.g. ``"emulate.m4.theta" = 1.2``; default each method's own config default),
  ``snn.*`` and ``decode.*`` (on top of the params set's ``snn``/``decode`` values).

For ``compare`` and ``methods``, a per-method key of a method that a run does not include is
left out of that run (so a sweep over ``methods`` can share one ``[set]``); the method name and
the field are still validated.

``[variants]`` names variants of a run, each a table of option fields, stage parameters and
per-variant sweep axes; they form one more sweep axis, ``variant`` (outermost unless
``[sweep] variant`` lists them elsewhere or picks some)::

    [variants.baseline]              # the paper's 30 baseline trials
    feedback = "none"
    trial_seed = "0..29"             # replaces the trial_seed axis for this variant
    [variants.M2]
    method = "m2"
    "emulate.theta" = 19.0           # a stage parameter of this variant only

``[quick]`` holds ``--set`` items (dotted keys) that ``nrtool run --quick`` (or
``--set quick=true``) applies first: the same recipe with 1–2 trials per cell, under the name
``<name>_quick`` (so its runs never mix with the full ones). The table is not part of the hash.

A ``[sweep]`` key is either a field of the kind's option table (``scenario``, ``feedback``,
``input`` …), ``trial_seed`` (the run's root seed) or a dotted stage parameter. A value is a
list, an inclusive integer range ``"a..b"`` or a scalar (one value). Runs are the Cartesian
product in the order the keys appear (first key outermost), so the expansion is deterministic;
runs whose effective parameters are identical are run once (a ``none`` baseline trial ignores
the feedback's ``method``/``emulate``/``snn``/``decode`` keys, so a weight-seed sweep does not
repeat it).

Every key is validated before anything runs: an unknown recipe key, option, stage parameter or
sweep value is a :class:`~nrtool.errors.RecipeError` naming the file and the key. Relative
paths (``params`` files, ``input``, ``scenarios_file``) are resolved against the recipe file's
folder. The content hash of a recipe covers its canonical form (``description`` excluded,
input and parameter files replaced by their sha256) and the nrtool version.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import re
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, ValidationError, field_validator, model_validator

from nrtool import __version__
from nrtool.core.config import StageConfig, load_toml, parse_override
from nrtool.core.geometry import MAX_OUTPUT_SIDE, parse_size
from nrtool.errors import ConfigError, NrtoolError, RecipeError

__all__ = [
    "COMPARE_METHODS",
    "KIND_TABLES",
    "METHODS_METHODS",
    "CompareOptions",
    "EmulationOptions",
    "MethodsOptions",
    "OfflineOptions",
    "Recipe",
    "RunSpec",
    "TrialsOptions",
    "apply_recipe_overrides",
    "canonical_json",
    "compare_set_items",
    "expand_recipe",
    "file_sha256",
    "flatten",
    "load_recipe",
    "methods_stage_config",
    "parse_sweep_values",
    "recipe_from_dict",
    "recipe_hash",
    "recipe_schema",
    "validate_recipe",
]

Kind = Literal["trials", "snn", "emulate", "compare", "methods"]
#: The option table of each kind.
KIND_TABLES: dict[str, str] = {
    "trials": "trials",
    "snn": "offline",
    "emulate": "emulation",
    "compare": "compare",
    "methods": "methods",
}
#: Tables added after recipes were published: left out of the hashed form while absent, so
#: that the recipes of the older kinds keep their hashes.
_NEW_TABLES = ("compare", "methods")
#: Stage-parameter heads each kind accepts (None: everything ``resolve_params`` accepts, or,
#: for ``compare``, an emulation method's name: checked by :func:`_validate_params`).
_KIND_PARAM_HEADS: dict[str, tuple[str, ...] | None] = {
    "trials": None,
    "snn": ("snn", "decode"),
    "emulate": ("method", "emulate"),
    "compare": None,
    "methods": ("emulate", "snn", "decode"),
}
#: Default methods of kind ``compare`` (``nrtool compare-methods``' default list).
COMPARE_METHODS: tuple[str, ...] = ("m1", "m2", "m3", "m4", "m5", "dvs")
#: Default methods of kind ``methods`` (the paper's M1–M5).
METHODS_METHODS: tuple[str, ...] = ("m1", "m2", "m3", "m4", "m5")
_FEEDBACK_KEYS = ("method", "emulate", "snn", "decode")
_RANGE_RE = re.compile(r"^\s*(-?\d+)\s*\.\.\s*(-?\d+)\s*$")
_MAX_RUNS = 100_000
SEED_AXIS = "trial_seed"
VARIANT_AXIS = "variant"


class TrialsOptions(StageConfig):
    """``[trials]``: what one closed-loop trial runs (each field can be a sweep axis).

    Attributes:
        scenario: paper id 0–31, grid id or an id from ``scenarios_file``.
        feedback: ``none`` (the baseline), ``snn``, ``raw-events`` or ``random-events``.
        scenarios_file: TOML with ``[[scenario]]`` tables (relative to the recipe).
        record: write ``recording.h5`` (frames and events) for perception feedbacks.
        compression: HDF5 column filter of ``recording.h5`` (blosc-lz4, gzip or none).
        plot: write ``trajectory.png``.
        obstacles_away: move every obstacle (and its scripted path) 3 m away, so the camera
            sees the background alone (the background check: how much SNN input is not the
            obstacle's).
    """

    scenario: str = "12"
    feedback: str = "snn"
    scenarios_file: str | None = None
    record: bool = False
    compression: Literal["blosc-lz4", "gzip", "none"] = "blosc-lz4"
    plot: bool = False
    obstacles_away: bool = False

    @field_validator("scenario", mode="before")
    @classmethod
    def _id_text(cls, v: Any) -> Any:
        # paper ids are numbers; TOML and --set give 12 for "12"
        return str(v) if isinstance(v, int) and not isinstance(v, bool) else v


class OfflineOptions(StageConfig):
    """``[offline]``: the event recording the SNN runs over (kind ``snn``).

    Attributes:
        input: any recording nrtool reads (relative to the recipe file).
        frames: one image per frame (emulated recordings); None: frames for emulated data,
            else ``window``.
        window: fixed binning window such as ``"33ms"`` (None: frames, or 33 ms).
    """

    input: str = Field(min_length=1)
    frames: bool | None = None
    window: str | None = None


class EmulationOptions(StageConfig):
    """``[emulation]``: the frames to emulate (kind ``emulate``).

    Attributes:
        input: video, image folder or recording with frames (relative to the recipe file).
        erosion: ``s_BE`` at the input resolution (0 or 1: off).
        size: output sensor ``WxH`` (OR-pooling), None: the input size.
        start_s: first time to emulate [s from the first frame].
        stop_s: end time (exclusive) [s from the first frame].
        fps: frame rate for index-based timestamps (videos, image folders).
        keep_events: keep ``events.h5`` in the run directory.
        compression: HDF5 column filter of ``events.h5`` (blosc-lz4, gzip or none).

    The bounds are those of ``nrtool emulate``'s options (a recipe must not be a way around
    them): erosion ≤ 1024 px, fps in [0.01, 10⁶], finite times ≥ 0.
    """

    input: str = Field(min_length=1)
    erosion: int = Field(0, ge=0, le=1024)
    size: str | None = None
    start_s: float | None = Field(None, ge=0, allow_inf_nan=False)
    stop_s: float | None = Field(None, gt=0, allow_inf_nan=False)
    fps: float | None = Field(None, ge=0.01, le=1e6, allow_inf_nan=False)
    keep_events: bool = True
    compression: Literal["blosc-lz4", "gzip", "none"] = "blosc-lz4"

    @field_validator("size")
    @classmethod
    def _size_fits(cls, v: str | None) -> str | None:
        return _check_size_text(v)


def _check_size_text(v: str | None) -> str | None:
    """A ``WxH`` option: parsed, each side at most :data:`MAX_OUTPUT_SIDE` (ValueError)."""
    if v is None:
        return v
    try:
        s = parse_size(v)
    except ValueError as err:
        raise ValueError(str(err)) from None
    if max(s.width, s.height) > MAX_OUTPUT_SIDE:
        msg = f"each side of size must be at most {MAX_OUTPUT_SIDE} px, got {v!r}"
        raise ValueError(msg)
    return v


def _method_names(v: Any, what: str) -> list[str]:
    """Normalise a list of method names (lowercase, stripped); no empties, no repeats."""
    if isinstance(v, str):
        v = [v]
    if not isinstance(v, list | tuple):
        msg = f'{what}: expected a list of method names, e.g. ["m1", "m4"]'
        raise ValueError(msg)  # noqa: TRY004 - pydantic reports ValueError as a field error
    out: list[str] = []
    for m in v:
        if not isinstance(m, str) or not m.strip():
            msg = f"{what}: method names are non-empty strings, got {m!r}"
            raise ValueError(msg)
        key = m.strip().lower()
        if key in out:
            msg = f"{what}: {key!r} is listed twice"
            raise ValueError(msg)
        out.append(key)
    if not out:
        msg = f"{what}: give at least one method"
        raise ValueError(msg)
    return out


class CompareOptions(StageConfig):
    """``[compare]``: emulators against a real event camera (kind ``compare``).

    Attributes:
        input: a recording with frames (APS) and real events (DVS), e.g. a DAVIS346 AEDAT 4
            file (relative to the recipe file); its event stream is the reference.
        methods: emulators to compare (default M1–M5 and the DVS model).
        calibrate: ``none``; ``rate``: per-method θ so that the event count matches the real
            one; ``active``: so that the number of active pixels matches.
        start_s: first time compared [s from the first frame].
        stop_s: end time (exclusive) [s from the first frame].
        size: output grid ``WxH`` (OR-pooled), None: the frame size.
        pool: pool ``pool × pool`` blocks before the agreement metrics (1: none).

    The bounds are those of ``nrtool compare-methods``' options.
    """

    input: str = Field(min_length=1)
    methods: list[str] = Field(default_factory=lambda: list(COMPARE_METHODS))
    calibrate: Literal["none", "rate", "active"] = "none"
    start_s: float | None = Field(None, ge=0, allow_inf_nan=False)
    stop_s: float | None = Field(None, gt=0, allow_inf_nan=False)
    size: str | None = None
    pool: int = Field(1, ge=1, le=MAX_OUTPUT_SIDE)

    @field_validator("methods", mode="before")
    @classmethod
    def _methods(cls, v: Any) -> list[str]:
        return _method_names(v, "methods")

    @field_validator("size")
    @classmethod
    def _size_fits(cls, v: str | None) -> str | None:
        return _check_size_text(v)

    @model_validator(mode="after")
    def _window(self) -> CompareOptions:
        if self.start_s is not None and self.stop_s is not None and self.stop_s <= self.start_s:
            msg = f"stop_s ({self.stop_s} s) must be after start_s ({self.start_s} s)"
            raise ValueError(msg)
        return self


class MethodsOptions(StageConfig):
    """``[methods]``: event images and SNN responses per method on frame pairs (kind ``methods``).

    Attributes:
        input: frames: a video, an image folder or a recording with frames (relative to the
            recipe file).
        pairs: frame indices k (0-based): the pair (k, k + 1) is emulated by every method;
            None: three evenly spaced pairs
            (:func:`nrtool.experiments.methods_offline.default_pairs`).
        methods: emulators (default M1–M5).
        size: emulator input size ``WxH`` (the frames are resized to it first); None: the
            frames' size.
    """

    input: str = Field(min_length=1)
    pairs: list[int] | None = Field(None, min_length=1, max_length=64)
    methods: list[str] = Field(default_factory=lambda: list(METHODS_METHODS))
    size: str | None = None

    @field_validator("methods", mode="before")
    @classmethod
    def _methods(cls, v: Any) -> list[str]:
        return _method_names(v, "methods")

    @field_validator("pairs")
    @classmethod
    def _pairs(cls, v: list[int] | None) -> list[int] | None:
        if v is None:
            return v
        bad = [k for k in v if k < 0]
        if bad:
            msg = f"pairs: frame indices are >= 0, got {bad[0]}"
            raise ValueError(msg)
        if len(set(v)) != len(v):
            msg = f"pairs: an index is listed twice in {v}"
            raise ValueError(msg)
        return v

    @field_validator("size")
    @classmethod
    def _size_fits(cls, v: str | None) -> str | None:
        return _check_size_text(v)


_OPTION_MODELS: dict[str, type[StageConfig]] = {
    "trials": TrialsOptions,
    "snn": OfflineOptions,
    "emulate": EmulationOptions,
    "compare": CompareOptions,
    "methods": MethodsOptions,
}


class Recipe(StageConfig):
    """A recipe file (module docstring).

    Attributes:
        name: run-directory name (letters, digits, ``._-``).
        description: free text (not part of the hash).
        kind: ``trials``, ``snn``, ``emulate``, ``compare`` or ``methods``.
        seed: root seed of every run (``[sweep] trial_seed`` replaces it per run).
        params: a named parameter set (``paper-sim``, ``spec-defaults``, ``tuned_task1`` …)
            or a TOML file; None: ``paper-sim`` (:data:`nrtool.experiments.params.DEFAULT_PARAMS`).
        set: stage parameters (keys as ``--set``; nested tables or dotted keys).
        trials: options of kind ``trials``.
        offline: options of kind ``snn``.
        emulation: options of kind ``emulate``.
        compare: options of kind ``compare``.
        methods: options of kind ``methods``.
        sweep: grid axes (dotted key → list, ``"a..b"`` range or scalar).
        variants: named variants (module docstring): the ``variant`` axis.
        quick: ``--set`` items of the quick variant (``nrtool run --quick``; not hashed).
        source: the file the recipe came from (set by :func:`load_recipe`; not in the hash).
    """

    name: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9._-]*$", max_length=80)
    description: str = ""
    kind: Kind
    seed: int = 0
    params: str | None = None
    set: dict[str, Any] = Field(default_factory=dict)
    trials: TrialsOptions | None = None
    offline: OfflineOptions | None = None
    emulation: EmulationOptions | None = None
    compare: CompareOptions | None = None
    methods: MethodsOptions | None = None
    sweep: dict[str, Any] = Field(default_factory=dict)
    variants: dict[str, dict[str, Any]] = Field(default_factory=dict)
    quick: dict[str, Any] = Field(default_factory=dict)
    source: str | None = Field(None, exclude=True)

    @field_validator("variants")
    @classmethod
    def _variant_names(cls, v: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
        for name in v:
            if not re.match(r"^[A-Za-z0-9][A-Za-z0-9._-]*$", name) or len(name) > 40:
                msg = f"variant name {name!r}: use letters, digits and ._- (at most 40)"
                raise ValueError(msg)
        return v

    @property
    def base_dir(self) -> Path:
        """Folder relative paths are resolved against (the recipe's, else the cwd)."""
        return Path(self.source).parent if self.source else Path()

    @property
    def options(self) -> StageConfig:
        """The option table of :attr:`kind` (defaults when the table is absent)."""
        opts = getattr(self, KIND_TABLES[self.kind])
        if opts is None:
            return _OPTION_MODELS[self.kind]()
        return opts  # type: ignore[no-any-return]

    def where(self) -> str:
        """Prefix of error messages: the file, else the recipe name."""
        return self.source or f"recipe {self.name!r}"


@dataclass(frozen=True, slots=True)
class RunSpec:
    """One expanded run of a recipe.

    Attributes:
        index: position in the expansion (after removing duplicates).
        run_id: 12 hex digits of the run's content hash.
        label: readable name built from the swept values.
        kind: the recipe's kind.
        axes: the swept values of this run (key → value, in sweep order).
        options: the kind's option table for this run (paths resolved, JSON-ready).
        seed: the run's root seed.
        params: the parameter-set name or resolved TOML path, or None.
        overrides: effective stage-parameter overrides, ``KEY=VALUE`` (sorted by key).
        inputs: sha256 of every input file (path → digest).
    """

    index: int
    run_id: str
    label: str
    kind: str
    axes: dict[str, Any]
    options: dict[str, Any]
    seed: int
    params: str | None
    overrides: tuple[str, ...]
    inputs: dict[str, str] = field(default_factory=dict)

    @property
    def dirname(self) -> str:
        """Sub-directory name: ``<label>--<run_id>``."""
        return f"{self.label}--{self.run_id}" if self.label else self.run_id

    def param_values(self) -> dict[str, Any]:
        """Stage overrides as a flat ``{dotted key: value}`` dict."""
        out: dict[str, Any] = {}
        for item in self.overrides:
            keys, value = parse_override(item)
            out[".".join(keys)] = value
        return out


# --------------------------------------------------------------------------- helpers


def canonical_json(obj: Any) -> str:
    """Compact JSON with sorted keys (the form every hash is taken over)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)


@cache
def _digest_cached(path: str, mtime_ns: int, size: int) -> str:
    h = hashlib.sha256()
    p = Path(path)
    if p.is_dir():
        for q in sorted(x for x in p.rglob("*") if x.is_file()):
            h.update(q.relative_to(p).as_posix().encode() + b"\0")
            h.update(bytes.fromhex(file_sha256(q)))
        return h.hexdigest()
    with p.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def file_sha256(path: str | Path) -> str:
    """sha256 of a file (or of a folder's files, relative name and content, sorted)."""
    p = Path(path).resolve()
    st = p.stat()
    return _digest_cached(str(p), st.st_mtime_ns, st.st_size)


def flatten(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Flatten nested tables into dotted keys (``{"a": {"b": 1}}`` → ``{"a.b": 1}``)."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, Mapping):
            out.update(flatten(v, key))
        else:
            out[key] = v
    return out


def _override(key: str, value: Any) -> str:
    # JSON literals are TOML literals for numbers, booleans, strings and arrays, and
    # parse_override falls back to JSON for the rest (inline tables, null).
    return f"{key}={json.dumps(value)}"


def parse_sweep_values(key: str, value: Any, where: str = "") -> list[Any]:
    """The values of one sweep axis: a list, an inclusive range ``"a..b"`` or a scalar.

    Sizes are checked before anything is built: a range or a list longer than the run limit
    (:data:`_MAX_RUNS`) is refused from its bounds alone, in microseconds.

    Raises:
        RecipeError: an empty list, a descending range, or an axis over the run limit.
    """
    if isinstance(value, list):
        if not value:
            msg = f"{where}[sweep] {key!r}: empty list (give at least one value)"
            raise RecipeError(msg)
        if len(value) > _MAX_RUNS:
            msg = (
                f"{where}[sweep] {key!r}: {len(value)} values, more than the limit of "
                f"{_MAX_RUNS} runs per recipe; split the recipe"
            )
            raise RecipeError(msg)
        return list(value)
    if isinstance(value, str):
        m = _RANGE_RE.match(value)
        if m:
            a, b = int(m.group(1)), int(m.group(2))
            if b < a:
                msg = f"{where}[sweep] {key!r}: range {value!r} is descending (write 'low..high')"
                raise RecipeError(msg)
            n = b - a + 1
            if n > _MAX_RUNS:
                msg = (
                    f"{where}[sweep] {key!r}: range {value!r} has {n} values, more than the "
                    f"limit of {_MAX_RUNS} runs per recipe; narrow it or split the recipe"
                )
                raise RecipeError(msg)
            return list(range(a, b + 1))
    return [value]


# --------------------------------------------------------------------------- loading


def _format_error(err: ValidationError) -> str:
    parts = []
    for e in err.errors():
        loc = ".".join(str(x) for x in e["loc"]) or "(root)"
        parts.append(
            f"{loc}: unknown key" if e["type"] == "extra_forbidden" else f"{loc}: {e['msg']}"
        )
    return "; ".join(parts)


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
        msg = f"{where}: {_format_error(err)}"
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
        msg = f"{where}: kind {recipe.kind!r} needs an [{own}] table with at least 'input'"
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
    fields = set(_OPTION_MODELS.get(kind, TrialsOptions).model_fields)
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
            node = out
            for k in keys[:-1]:
                child = node.get(k)
                if not isinstance(child, dict):
                    child = {}
                    node[k] = child
                node = child
            node[keys[-1]] = value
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
    return [_override(k, v) for k, v in flatten(table).items()]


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


# --------------------------------------------------------------------------- resolution


@dataclass(slots=True)
class _Context:
    recipe: Recipe
    where: str
    params_path: str | None
    params_digest: str | None
    base_params: dict[str, Any]
    set_items: dict[str, Any]
    axes: list[tuple[str, list[Any]]]
    option_axes: set[str]
    #: per variant: option values, stage parameters, axis replacements
    variants: dict[str, tuple[dict[str, Any], dict[str, Any], dict[str, list[Any]]]] = field(
        default_factory=dict
    )


def _resolve_path(recipe: Recipe, text: str, what: str) -> Path:
    p = Path(text).expanduser()
    if not p.is_absolute():
        p = recipe.base_dir / p
    if not p.exists():
        msg = f"{recipe.where()}: {what} {text!r}: {p} does not exist"
        raise RecipeError(msg)
    return p


def _context(recipe: Recipe) -> _Context:
    from nrtool.experiments.params import DEFAULT_PARAMS, PARAMETER_SETS, load_params

    where = recipe.where()
    digest: str | None = None
    # A recipe without ``params`` runs the validated set, named explicitly: the name enters
    # every run's identity, so a later change of the default can never reuse these runs.
    params_path: str = DEFAULT_PARAMS
    if recipe.params is not None:
        if recipe.params in PARAMETER_SETS:
            params_path = recipe.params
        else:
            p = _resolve_path(recipe, recipe.params, "params")
            params_path = str(p.resolve())
            digest = file_sha256(p)
    try:
        base = load_params(params_path)
    except ConfigError as err:
        msg = f"{where}: params: {err}"
        raise RecipeError(msg) from None
    set_items = flatten(recipe.set)
    fields = set(_OPTION_MODELS[recipe.kind].model_fields)
    axes: list[tuple[str, list[Any]]] = []
    option_axes: set[str] = set()
    n = 1
    for key, value in flatten(recipe.sweep).items():
        values = parse_sweep_values(key, value, f"{where}: ")
        # the product is checked axis by axis, before any seed check or expansion: each axis
        # is bounded by the limit, so n stays below _MAX_RUNS² and is never materialised
        n *= len(values)
        if n > _MAX_RUNS:
            msg = (
                f"{where}: [sweep] expands to at least {n} runs (by key {key!r}), more than the "
                f"limit of {_MAX_RUNS}; split the recipe"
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
    if total > _MAX_RUNS:
        msg = f"{where}: the recipe expands to {total} runs, more than the limit of {_MAX_RUNS}"
        raise RecipeError(msg)
    return _Context(
        recipe, where, params_path, digest, base, set_items, axes, option_axes, variants
    )


def _variants(
    recipe: Recipe, where: str, fields: set[str], axes: list[tuple[str, list[Any]]]
) -> dict[str, tuple[dict[str, Any], dict[str, Any], dict[str, list[Any]]]]:
    """Split each ``[variants.NAME]`` table into options, stage parameters and axis values."""
    axis_names = {k for k, _ in axes}
    out: dict[str, tuple[dict[str, Any], dict[str, Any], dict[str, list[Any]]]] = {}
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


def _check_heads(ctx: _Context, keys: Iterable[str], section: str) -> None:
    heads = _KIND_PARAM_HEADS[ctx.recipe.kind]
    if heads is None:
        return
    for key in keys:
        if key.split(".", 1)[0] not in heads:
            allowed = ", ".join(f"{h}.*" if h != "method" else h for h in heads)
            msg = (
                f"{ctx.where}: {section} {key!r}: kind {ctx.recipe.kind!r} takes only "
                f"{allowed} stage parameters"
            )
            raise RecipeError(msg)


def _validate_params(ctx: _Context, values: Mapping[str, Any], options: StageConfig) -> None:
    """Validate the stage parameters of one run with the stages' own configs."""
    from nrtool.core.config import build_config

    items = [_override(k, v) for k, v in values.items()]
    kind = ctx.recipe.kind
    if kind == "trials":
        from nrtool.experiments.params import resolve_params

        resolve_params(ctx.params_path, items)
        return
    if kind == "snn":
        from nrtool.experiments.offline_snn import snn_run_model

        model = snn_run_model()
        base = {k: v for k, v in ctx.base_params.items() if k in ("snn", "decode")}
        cfg: Any = build_config(model, base, items)
        from nrtool.decode import DECODERS

        DECODERS.get(cfg.decode.decoder)
        return
    if kind == "compare":
        _validate_method_items(_split_compare_items(items), compare=True)
        return
    if kind == "methods":
        snn_items, per_method = _split_methods_items(items)
        from nrtool.experiments.offline_snn import snn_run_model

        base = {k: v for k, v in ctx.base_params.items() if k in ("snn", "decode")}
        cfg = build_config(snn_run_model(), base, snn_items)
        from nrtool.decode import DECODERS

        DECODERS.get(cfg.decode.decoder)
        _validate_method_items(per_method, compare=False)
        return
    from nrtool.emulate import EMULATORS

    base = {k: v for k, v in ctx.base_params.items() if k in ("method", "emulate")}
    merged = dict(base)
    for k, v in values.items():
        if k == "method":
            merged["method"] = v
    method = str(merged.get("method", "m1")).strip().lower()
    cls = EMULATORS.get(method)
    emu = dict(base.get("emulate", {}))
    emu_items = [i[len("emulate.") :] for i in items if i.startswith("emulate.")]
    build_config(cls.Config, emu, emu_items, where="emulate")
    _ = options


def _split_compare_items(items: Iterable[str]) -> dict[str, list[str]]:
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


def _split_methods_items(items: Iterable[str]) -> tuple[list[str], dict[str, list[str]]]:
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


def _validate_method_items(per_method: Mapping[str, Sequence[str]], *, compare: bool) -> None:
    """Build every named method with its items (the name, the keys and the values)."""
    from nrtool.emulate import make_emulator

    defaults: Mapping[str, Mapping[str, Any]] = {}
    if compare:
        from nrtool.experiments.compare import HARNESS_DEFAULTS

        defaults = HARNESS_DEFAULTS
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
) -> tuple[Any, dict[str, list[str]]]:
    """The ``snn``/``decode`` config and the per-method emulator items of a run of kind ``methods``.

    The ``snn``/``decode`` config starts from the parameter set's values (as kind ``snn``);
    each method starts from its own config defaults, with its ``emulate.METHOD.*`` items.

    Returns:
        ``(config with .snn and .decode, {method: ["FIELD=VALUE", ...]})``.
    """
    from nrtool.core.config import build_config
    from nrtool.experiments.offline_snn import snn_run_model
    from nrtool.experiments.params import load_params

    snn_items, per_method = _split_methods_items(overrides)
    base = {k: v for k, v in load_params(params).items() if k in ("snn", "decode")}
    return build_config(snn_run_model(), base, snn_items), per_method


def snn_stage_config(params: str | None, overrides: Sequence[str]) -> Any:
    """Build the ``snn``/``decode`` config of a run of kind ``snn``."""
    from nrtool.core.config import build_config
    from nrtool.experiments.params import load_params

    base = {k: v for k, v in load_params(params).items() if k in ("snn", "decode")}
    from nrtool.experiments.offline_snn import snn_run_model

    return build_config(snn_run_model(), base, list(overrides))


def emulate_stage_config(
    params: str | None, overrides: Sequence[str]
) -> tuple[str, dict[str, Any]]:
    """The method and ``emulate`` parameters of a run of kind ``emulate``."""
    from nrtool.experiments.params import load_params

    base = load_params(params)
    method = str(base.get("method", "m1"))
    emu: dict[str, Any] = dict(base.get("emulate", {}))
    for item in overrides:
        keys, value = parse_override(item)
        if keys == ["method"]:
            method = str(value)
        elif keys[0] == "emulate":
            node = emu
            for k in keys[1:-1]:
                node = node.setdefault(k, {})
            node[keys[-1]] = value
    return method.strip().lower(), emu


def _build_options(ctx: _Context, values: Mapping[str, Any], label: str) -> StageConfig:
    model = _OPTION_MODELS[ctx.recipe.kind]
    base = ctx.recipe.options.model_dump(mode="json")
    base.update(values)
    try:
        return model.model_validate(base)
    except ValidationError as err:
        table = KIND_TABLES[ctx.recipe.kind]
        msg = f"{ctx.where}: {label}: [{table}] {_format_error(err)}"
        raise RecipeError(msg) from None


def _check_options(ctx: _Context, opts: StageConfig, label: str) -> dict[str, str]:
    """Check names and paths of an option table; return the input digests."""
    inputs: dict[str, str] = {}
    if isinstance(opts, TrialsOptions):
        from nrtool.experiments.scenarios import get_scenario, load_scenarios_toml
        from nrtool.experiments.trial import FEEDBACKS

        custom: tuple[Any, ...] = ()
        if opts.scenarios_file is not None:
            p = _resolve_path(ctx.recipe, opts.scenarios_file, "scenarios_file")
            custom = load_scenarios_toml(p)
            inputs[str(p.resolve())] = file_sha256(p)
        get_scenario(opts.scenario, custom)
        FEEDBACKS.get(opts.feedback)
    elif isinstance(opts, OfflineOptions | EmulationOptions):
        p = _resolve_path(ctx.recipe, opts.input, "input")
        inputs[str(p.resolve())] = file_sha256(p)
        if isinstance(opts, OfflineOptions) and opts.frames and opts.window is not None:
            msg = f"{ctx.where}: {label}: [offline] frames and window exclude each other"
            raise RecipeError(msg)
        if isinstance(opts, EmulationOptions) and opts.size is not None:
            from nrtool.core.geometry import parse_size

            try:
                parse_size(opts.size)
            except ValueError as err:
                msg = f"{ctx.where}: {label}: [emulation] size: {err}"
                raise RecipeError(msg) from None
    elif isinstance(opts, CompareOptions | MethodsOptions):
        p = _resolve_path(ctx.recipe, opts.input, "input")
        inputs[str(p.resolve())] = file_sha256(p)
        _check_frames_input(ctx, opts, p, label)
    return inputs


def _check_frames_input(
    ctx: _Context, opts: CompareOptions | MethodsOptions, path: Path, label: str
) -> None:
    """The methods exist; the input has frames (and, for ``compare``, events; enough frames).

    Opens the input for its stream metadata only (no frames are read).

    Raises:
        RecipeError: names the file, the run and the option.
    """
    from nrtool.emulate import EMULATORS

    table = "compare" if isinstance(opts, CompareOptions) else "methods"
    for m in opts.methods:
        try:
            EMULATORS.get(m)
        except NrtoolError as err:
            msg = f"{ctx.where}: {label}: [{table}] methods: {err}"
            raise RecipeError(msg) from None
    from nrtool.emulate.job import open_frames

    try:
        rec = open_frames(path)
    except NrtoolError as err:
        msg = f"{ctx.where}: {label}: [{table}] input: {err}"
        raise RecipeError(msg) from None
    try:
        n_frames = rec.streams_of("frames")[0].count
        has_events = bool(rec.streams_of("events"))
    finally:
        rec.close()
    if isinstance(opts, CompareOptions):
        if not has_events:
            msg = (
                f"{ctx.where}: {label}: [compare] input {opts.input!r}: no event stream; kind "
                "'compare' needs a recording with frames and real events (nrtool "
                "compare-methods compares activity alone)"
            )
            raise RecipeError(msg)
        return
    if n_frames is not None and n_frames < 2:
        msg = (
            f"{ctx.where}: {label}: [methods] input {opts.input!r}: {n_frames} frame(s); a "
            "pair needs two"
        )
        raise RecipeError(msg)
    if opts.pairs is not None and n_frames is not None and max(opts.pairs) + 1 >= n_frames:
        msg = (
            f"{ctx.where}: {label}: [methods] pairs: pair ({max(opts.pairs)}, "
            f"{max(opts.pairs) + 1}) needs frame {max(opts.pairs) + 1}, but {opts.input!r} has "
            f"{n_frames} frames (indices 0..{n_frames - 1})"
        )
        raise RecipeError(msg)


def _wrap(ctx: _Context, label: str, err: NrtoolError) -> RecipeError:
    return RecipeError(f"{ctx.where}: {label}: {err}")


def _resolved_options(ctx: _Context, opts: StageConfig) -> dict[str, Any]:
    d = opts.model_dump(mode="json")
    for key in ("input", "scenarios_file"):
        if d.get(key) is not None:
            d[key] = str(_resolve_path(ctx.recipe, d[key], key).resolve())
    return d


#: options added after runs were published: left out of every hash while at these defaults,
#: so that runs made before the option existed keep their ids and directories
_HASH_OMIT_DEFAULTS: dict[str, Any] = {"obstacles_away": False}


def _omit_new_defaults(opts: dict[str, Any]) -> dict[str, Any]:
    for key, default in _HASH_OMIT_DEFAULTS.items():
        if key in opts and opts[key] == default:
            del opts[key]
    return opts


def _canonical_options(opts: Mapping[str, Any], inputs: Mapping[str, str]) -> dict[str, Any]:
    out = _omit_new_defaults(dict(opts))
    for key in ("input", "scenarios_file"):
        if out.get(key) is not None:
            out[key] = {"sha256": inputs[out[key]]}
    return out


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
        return {k: v for k, v in values.items() if k.split(".", 1)[0] not in _FEEDBACK_KEYS}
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
    ctx = _context(recipe)
    where = ctx.where
    kind = recipe.kind
    param_axes = [
        k for k, _ in ctx.axes if k not in ctx.option_axes and k not in (SEED_AXIS, VARIANT_AXIS)
    ]
    _check_heads(ctx, ctx.set_items, "[set]")
    _check_heads(ctx, param_axes, "[sweep]")
    if validate:
        # each part alone first, so an error names its own key
        try:
            _validate_params(ctx, ctx.set_items, recipe.options)
        except NrtoolError as err:
            raise _wrap(ctx, "[set]" if ctx.set_items else "params", err) from None
        for key, vals in ctx.axes:
            if key in param_axes:
                for v in vals:
                    try:
                        _validate_params(ctx, {**ctx.set_items, key: v}, recipe.options)
                    except NrtoolError as err:
                        raise _wrap(ctx, f"[sweep] {key}={v!r}", err) from None
    runs: list[RunSpec] = []
    seen: set[str] = set()
    checked_params: set[str] = set()
    checked_opts: dict[str, dict[str, str]] = {}
    if validate:
        for name, (_, vparams, _) in ctx.variants.items():
            _check_heads(ctx, vparams, f"[variants.{name}]")
            try:
                _validate_params(ctx, {**ctx.set_items, **vparams}, recipe.options)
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
                checked_opts[okey] = _check_options(ctx, opts, label)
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
                _validate_params(ctx, values, opts)
            except NrtoolError as err:
                raise _wrap(ctx, label, err) from None
            checked_params.add(pkey)
        seed = int(axes.get(SEED_AXIS, recipe.seed))
        overrides = tuple(_override(k, values[k]) for k in sorted(values))
        canon = {
            "kind": kind,
            "params": ctx.params_digest or ctx.params_path,
            "overrides": list(overrides),
            "options": _canonical_options(options, inputs),
            "seed": seed,
            "nrtool": __version__,
        }
        run_id = hashlib.sha256(canonical_json(canon).encode()).hexdigest()[:12]
        if run_id in seen:
            continue
        seen.add(run_id)
        runs.append(
            RunSpec(
                index=len(runs),
                run_id=run_id,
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


def canonical_recipe(recipe: Recipe) -> dict[str, Any]:
    """The recipe as hashed: no description, files replaced by their sha256."""
    from nrtool.experiments.params import PARAMETER_SETS

    d = recipe.model_dump(mode="json", exclude={"description", "source", "quick"})
    if not recipe.variants:
        d.pop("variants", None)  # recipes without variants hash as before
    for t in _NEW_TABLES:
        if d.get(t) is None:
            d.pop(t, None)  # recipes of the older kinds hash as before
    d["set"] = flatten(recipe.set)
    d["sweep"] = flatten(recipe.sweep)
    if recipe.params is not None and recipe.params not in PARAMETER_SETS:
        d["params"] = {"sha256": file_sha256(_resolve_path(recipe, recipe.params, "params"))}
    table = KIND_TABLES[recipe.kind]
    opts = _omit_new_defaults(recipe.options.model_dump(mode="json"))
    swept = set(d["sweep"])
    for key in ("input", "scenarios_file"):
        if key in swept:
            opts[key] = None  # every run names its own (below)
        elif opts.get(key) is not None:
            opts[key] = {"sha256": file_sha256(_resolve_path(recipe, opts[key], key))}
    d[table] = opts
    for key in ("input", "scenarios_file"):
        vals = d["sweep"].get(key)
        if vals is not None:
            d["sweep"][key] = [
                {"sha256": file_sha256(_resolve_path(recipe, str(v), key))}
                for v in parse_sweep_values(key, vals)
            ]
    return d


def recipe_hash(recipe: Recipe) -> str:
    """16 hex digits of sha256 over the canonical recipe and the nrtool version."""
    doc = {"recipe": canonical_recipe(recipe), "nrtool": __version__}
    return hashlib.sha256(canonical_json(doc).encode()).hexdigest()[:16]
