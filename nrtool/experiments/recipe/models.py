"""Recipe models: the recipe file, the option table of each kind and one expanded run.

Every model is a frozen :class:`~nrtool.core.config.StageConfig` (unknown keys are errors);
the file format is described in :mod:`nrtool.experiments.recipe`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BeforeValidator, Field, field_validator, model_validator

from nrtool.core.config import StageConfig, parse_override
from nrtool.core.geometry import MAX_OUTPUT_SIDE, parse_size
from nrtool.errors import RecipeError
from nrtool.experiments.tune_space import TuneOptions

__all__ = [
    "COMPARE_METHODS",
    "KIND_TABLES",
    "METHODS_METHODS",
    "OPTION_MODELS",
    "CompareOptions",
    "EmulationOptions",
    "Kind",
    "MethodsOptions",
    "OfflineOptions",
    "Recipe",
    "RunSpec",
    "TrialsOptions",
    "check_size_text",
    "method_names",
]

Kind = Literal["trials", "snn", "emulate", "compare", "methods", "tune"]

#: The option table of each kind.
KIND_TABLES: dict[str, str] = {
    "trials": "trials",
    "snn": "offline",
    "emulate": "emulation",
    "compare": "compare",
    "methods": "methods",
    "tune": "tune",
}

#: Default methods of kind ``compare`` (``nrtool compare-methods``' default list).
COMPARE_METHODS: tuple[str, ...] = ("m1", "m2", "m3", "m4", "m5", "dvs")

#: Default methods of kind ``methods`` (the paper's M1–M5).
METHODS_METHODS: tuple[str, ...] = ("m1", "m2", "m3", "m4", "m5")


def check_size_text(v: str | None) -> str | None:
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


def method_names(v: Any, what: str) -> list[str]:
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


#: An output size option ``WxH`` (None: the input's), each side at most ``MAX_OUTPUT_SIDE``.
SizeText = Annotated[str | None, AfterValidator(check_size_text)]
#: A list of emulation method names, normalised by :func:`method_names`.
MethodList = Annotated[list[str], BeforeValidator(lambda v: method_names(v, "methods"))]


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
    size: SizeText = None
    start_s: float | None = Field(None, ge=0, allow_inf_nan=False)
    stop_s: float | None = Field(None, gt=0, allow_inf_nan=False)
    fps: float | None = Field(None, ge=0.01, le=1e6, allow_inf_nan=False)
    keep_events: bool = True
    compression: Literal["blosc-lz4", "gzip", "none"] = "blosc-lz4"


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
    methods: MethodList = Field(default_factory=lambda: list(COMPARE_METHODS))
    calibrate: Literal["none", "rate", "active"] = "none"
    start_s: float | None = Field(None, ge=0, allow_inf_nan=False)
    stop_s: float | None = Field(None, gt=0, allow_inf_nan=False)
    size: SizeText = None
    pool: int = Field(1, ge=1, le=MAX_OUTPUT_SIDE)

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
    methods: MethodList = Field(default_factory=lambda: list(METHODS_METHODS))
    size: SizeText = None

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


OPTION_MODELS: dict[str, type[StageConfig]] = {
    "trials": TrialsOptions,
    "snn": OfflineOptions,
    "emulate": EmulationOptions,
    "compare": CompareOptions,
    "methods": MethodsOptions,
    "tune": TuneOptions,
}


class Recipe(StageConfig):
    """A recipe file (module docstring).

    Attributes:
        name: run-directory name (letters, digits, ``._-``).
        description: free text (not part of the hash).
        kind: ``trials``, ``snn``, ``emulate``, ``compare``, ``methods`` or ``tune`` (run by
            ``nrtool tune``, :mod:`nrtool.experiments.tune_space`).
        seed: root seed of every run (``[sweep] trial_seed`` replaces it per run).
        params: a named parameter set (``paper-sim``, ``spec-defaults``, ``tuned_task1`` …)
            or a TOML file; None: ``paper-sim`` (:data:`nrtool.experiments.params.DEFAULT_PARAMS`).
        set: stage parameters (keys as ``--set``; nested tables or dotted keys).
        trials: options of kind ``trials``.
        offline: options of kind ``snn``.
        emulation: options of kind ``emulate``.
        compare: options of kind ``compare``.
        methods: options of kind ``methods``.
        tune: options of kind ``tune`` (the study).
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
    tune: TuneOptions | None = None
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
            return OPTION_MODELS[self.kind]()
        return opts  # type: ignore[no-any-return]

    def where(self) -> str:
        """Prefix of error messages: the file, else the recipe name."""
        return self.source or f"recipe {self.name!r}"

    def resolve_path(self, text: str, what: str) -> Path:
        """``text`` (``~`` expanded) relative to :attr:`base_dir`; it must exist.

        Raises:
            RecipeError: the path does not exist (names the recipe and the option ``what``).
        """
        p = Path(text).expanduser()
        if not p.is_absolute():
            p = self.base_dir / p
        if not p.exists():
            msg = f"{self.where()}: {what} {text!r}: {p} does not exist"
            raise RecipeError(msg)
        return p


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
