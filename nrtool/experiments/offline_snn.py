"""Offline SNN runs: event recording → event images → C-SNN → decoder → φ per presentation.

One implementation behind ``nrtool snn`` and recipes of kind ``snn``. The wiring is
io → transforms → snn → decode: any recording :func:`nrtool.io.open_recording` reads is binned
into event images, either one per frame (the events of an emulated frame share its timestamp, as
``nrtool emulate`` writes them; a recording with a frame stream uses the frame clock) or per fixed
window; each image is eroded, resized and presented to the network (state carried over,
``algorithms.md`` §6.4), decoded and turned into φ by the potential field.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nrtool.core.config import StageConfig, build_config
from nrtool.core.events import EventArray
from nrtool.core.records import SpikeRecord
from nrtool.core.seeding import stage_rng
from nrtool.decode import DECODERS, AvoidanceDecoder, PFResult
from nrtool.decode.config import DecodeConfig
from nrtool.errors import ConfigError, ReaderError, SnnError
from nrtool.io import open_recording
from nrtool.snn.config import SnnConfig
from nrtool.snn.runner import SnnRunner, preprocess
from nrtool.transforms.event_image import event_images_from_events

__all__ = [
    "OfflineSnnResult",
    "SnnInput",
    "SnnRunConfig",
    "bin_events",
    "load_snn_input",
    "parse_duration_us",
    "run_offline_snn",
    "snn_metrics",
    "snn_run_config",
    "snn_step_columns",
]

_DUR_RE = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*(us|µs|ms|s)\s*$")
_UNIT_US = {"us": 1.0, "µs": 1.0, "ms": 1e3, "s": 1e6}
#: frame mode on a stream without shared timestamps would make one image per event time
MAX_FRAME_IMAGES = 100_000
#: the event images are held in memory (int8, n × H × W): more than this is refused up front
MAX_IMAGE_BYTES = 2 * 1024**3
DEFAULT_WINDOW = "33ms"


def parse_duration_us(text: str, option: str = "--window") -> int:
    """Parse ``"33ms"``, ``"0.033s"``, ``"33000us"`` into integer µs.

    Raises:
        ConfigError: not a positive duration with a unit (the message names ``option``).
    """
    m = _DUR_RE.match(text)
    if not m:
        msg = f"{option} {text!r}: expected a duration with a unit, e.g. 33ms, 0.033s, 33000us"
        raise ConfigError(msg)
    us = round(float(m.group(1)) * _UNIT_US[m.group(2)])
    if us <= 0:
        msg = f"{option} {text!r}: the window must be at least 1 µs"
        raise ConfigError(msg)
    return int(us)


class SnnRunConfig(StageConfig):
    """Stage parameters of an offline SNN run: ``snn.*`` and ``decode.*``."""

    snn: SnnConfig = SnnConfig()
    decode: DecodeConfig = DecodeConfig()


def snn_run_config(
    base: dict[str, Any] | None = None, overrides: Sequence[str] = ()
) -> SnnRunConfig:
    """Validate ``snn``/``decode`` values plus dotted overrides (ConfigError on a bad key)."""
    return build_config(SnnRunConfig, base or {}, list(overrides))


@dataclass(frozen=True)
class SnnInput:
    """Event images of one recording, ready to present.

    Attributes:
        images: int8 (n, H, W) event images (+1 ON, −1 OFF, 0 none).
        t_us: int64 (n,) presentation time stamps (µs): a window's end or the frame time.
        n_events: int64 (n,) events in each image.
        window_us: the fixed window length, or None in frame mode.
        metadata: the recording's metadata.
    """

    images: NDArray[np.int8]
    t_us: NDArray[np.int64]
    n_events: NDArray[np.int64]
    window_us: int | None
    metadata: dict[str, Any] = field(default_factory=dict)

    @property
    def mode(self) -> str:
        """``"window"`` or ``"frames"``."""
        return "frames" if self.window_us is None else "window"


def bin_events(
    events: EventArray,
    *,
    window_us: int | None,
    frame_times_us: NDArray[np.int64] | None = None,
) -> tuple[NDArray[np.int8], NDArray[np.int64], NDArray[np.int64]]:
    """Bin events into event images.

    Args:
        events: the whole event stream.
        window_us: fixed window length, or None for frame mode.
        frame_times_us: frame mode: the presentation timestamps (default: the distinct event
            timestamps); image k holds the events with ``t_{k−1} < t ≤ t_k``.

    Returns:
        ``(images int8 (n, H, W), t_us int64 (n,), n_events int64 (n,))``; in window mode image
        k covers ``[t0 + k·w, t0 + (k+1)·w)`` and is stamped with its end.
    """
    h, w = events.sensor.shape
    empty = (np.zeros((0, h, w), np.int8), np.zeros(0, np.int64), np.zeros(0, np.int64))
    if window_us is not None:
        if len(events) == 0:
            return empty
        t0 = int(events.t[0])
        n = max(1, -(-(int(events.t[-1]) - t0 + 1) // window_us))
        edges = t0 + np.arange(n + 1, dtype=np.int64) * window_us
        stack = event_images_from_events(events, edges)
        counts = np.diff(np.searchsorted(events.t, edges, side="left"))
        return np.asarray(stack.images), np.asarray(stack.t), counts.astype(np.int64)
    ts = np.unique(events.t if frame_times_us is None else frame_times_us).astype(np.int64)
    if len(ts) == 0:
        return empty
    # Window k = (t_{k-1}, t_k]: as half-open [t_{k-1}+1, t_k+1).
    edges = np.concatenate([[ts[0] - 1], ts]).astype(np.int64) + 1
    stack = event_images_from_events(events, edges)
    counts = np.diff(np.searchsorted(events.t, edges, side="left"))
    return np.asarray(stack.images), ts, counts.astype(np.int64)


def _check_image_budget(
    path: Path,
    events: EventArray,
    window_us: int | None,
    frame_times: NDArray[np.int64] | None,
    window: str | None,
) -> None:
    """Refuse a binning whose images (int8, n × H × W) would not fit the memory budget.

    A 1 µs window over seconds of events would otherwise ask for terabytes.

    Raises:
        ConfigError: more than :data:`MAX_FRAME_IMAGES` images or :data:`MAX_IMAGE_BYTES`.
    """
    if window_us is not None:
        n = max(1, -(-(int(events.t[-1]) - int(events.t[0]) + 1) // window_us))
        what = f"--window {window or DEFAULT_WINDOW}"
    else:
        n = len(frame_times) if frame_times is not None else len(np.unique(events.t))
        what = "--frames"
    h, w = events.sensor.shape
    if n > MAX_FRAME_IMAGES or n * h * w > MAX_IMAGE_BYTES:
        msg = (
            f"{path}: {what} gives {n} event images of {w}x{h} ({n * h * w / 2**30:.1f} GiB); "
            f"at most {MAX_FRAME_IMAGES} images and {MAX_IMAGE_BYTES / 2**30:.0f} GiB: use a "
            "longer window"
        )
        raise ConfigError(msg)


def load_snn_input(
    path: Path,
    *,
    frames: bool | None = None,
    window: str | None = None,
    format: str | None = None,
) -> SnnInput:
    """Read a recording's event stream and bin it into event images.

    Args:
        path: any recording with an event stream.
        frames: True: one image per frame; False: fixed windows; None: frames for emulated data
            (``nrtool emulate`` output), windows otherwise.
        window: the window length (``"33ms"``); default 33 ms in window mode.
        format: reader name (:data:`nrtool.io.READERS`); None detects the format.

    Raises:
        ReaderError: no event stream, or no events.
        ConfigError: ``frames`` and ``window`` both given, a bad window, or a binning that
            would give more than :data:`MAX_FRAME_IMAGES` images or :data:`MAX_IMAGE_BYTES`.
    """
    if frames and window is not None:
        msg = "--frames and --window exclude each other"
        raise ConfigError(msg)
    with open_recording(path, format=format) as rec:
        if not rec.streams_of("events"):
            msg = f"{path}: the recording has no event stream"
            raise ReaderError(msg)
        events = rec.read_events()
        meta = dict(rec.metadata)
        frame_t = None
        if rec.streams_of("frames"):
            parts = [fs.t for fs in rec.frames()]
            frame_t = np.concatenate(parts) if parts else None
    if len(events) == 0:
        msg = f"{path}: no events to present"
        raise ReaderError(msg)
    use_frames = frames if frames is not None else ("method" in meta and window is None)
    window_us = None if use_frames else parse_duration_us(window or DEFAULT_WINDOW)
    frame_times = None
    if window_us is None:
        if frame_t is not None and len(frame_t):
            # One presentation per frame: image k holds the events of (t_{k-1}, t_k]. Frame 0
            # is dropped when nothing precedes it (emulated data: it has no predecessor).
            ft = np.unique(frame_t)
            if len(ft) > 1 and int(events.t[0]) > int(ft[0]):
                ft = ft[1:]
            frame_times = ft
        elif len(np.unique(events.t)) > MAX_FRAME_IMAGES:
            msg = (
                f"{path}: --frames would give more than {MAX_FRAME_IMAGES} images (the events "
                "do not share frame timestamps); use --window instead"
            )
            raise ConfigError(msg)
    _check_image_budget(path, events, window_us, frame_times, window)
    images, t_us, n_ev = bin_events(events, window_us=window_us, frame_times_us=frame_times)
    return SnnInput(images, t_us, n_ev, window_us, meta)


@dataclass
class OfflineSnnResult:
    """Per-presentation outputs of :func:`run_offline_snn`.

    Attributes:
        steps: column name → array with one row per presentation: ``t_us``, ``activation``
            (n, 13, 18) float32, ``fst_ms``, ``obstacle_mask`` bool, ``output_spikes`` (the output
            raster), ``phi_img_raw``/``phi_img_clipped``/``phi_img`` (n, 2) (u, v),
            ``phi_ee`` (n, 3), ``n_input_events``, ``n_active_pixels``, ``layer_counts``,
            ``synops``, ``compute_ms`` (network + encoding), ``snn_ms`` and ``decode_ms``
            (wall time of the two stages).
        backend: the SNN backend that ran.
        layer_names: names of the network's layers (input first).
        best: index of the presentation with the most obstacle points (first on ties).
        best_record: its spike record (for the raster figure).
        best_field: its potential field (for the field figure).
        wall_s: total wall time in seconds.
    """

    steps: dict[str, NDArray[Any]]
    backend: str
    layer_names: tuple[str, ...]
    best: int
    best_record: SpikeRecord
    best_field: PFResult
    wall_s: float

    def __len__(self) -> int:
        return len(self.steps["t_us"])


def run_offline_snn(
    data: SnnInput,
    cfg: SnnRunConfig,
    seed: int,
    *,
    on_step: Callable[[], None] | None = None,
) -> OfflineSnnResult:
    """Present every event image of ``data`` to the network and decode each output.

    Args:
        data: the event images (:func:`load_snn_input`).
        cfg: an :func:`snn_run_config` config (``cfg.snn``, ``cfg.decode``).
        seed: root seed; the Poisson trains and the random-event ablation draw from their own
            stage generators (``stage_rng(seed, "snn", "poisson")``…).
        on_step: called after every presentation (progress bars).

    Raises:
        SnnError: ``data`` holds no event image.
    """
    scfg, dcfg = cfg.snn, cfg.decode
    decoder = DECODERS.get(dcfg.decoder)
    runner = SnnRunner(scfg)
    rng = stage_rng(seed, "snn", "poisson")
    dec_rng = stage_rng(seed, "decode", dcfg.decoder)
    pf = AvoidanceDecoder(dcfg.pf)
    names = (
        "t_us", "activation", "fst_ms", "obstacle_mask", "output_spikes", "phi_img_raw",
        "phi_img_clipped", "phi_img", "phi_ee", "n_input_events", "n_active_pixels",
        "layer_counts", "synops", "compute_ms", "snn_ms", "decode_ms",
    )  # fmt: skip
    rows: dict[str, list[Any]] = {k: [] for k in names}
    best, best_points = 0, -1
    best_rec: SpikeRecord | None = None
    best_field: PFResult | None = None
    t_start = time.perf_counter()
    for k in range(len(data.images)):
        a = time.perf_counter()
        img = preprocess(data.images[k], scfg)
        rec = runner.step(
            img, rng, t_us=int(data.t_us[k]), n_events=int(data.n_events[k]), preprocessed=True
        )
        b = time.perf_counter()
        om = decoder(rec, dcfg, dec_rng)
        stp = pf.update(om.mask, om.weight)
        c = time.perf_counter()
        points = int(np.count_nonzero(om.mask))
        if points > best_points:
            best, best_points, best_rec, best_field = k, points, rec, stp.field
        for name, value in (
            ("t_us", rec.t_us), ("activation", om.activation), ("fst_ms", om.fst_ms),
            ("obstacle_mask", om.mask), ("output_spikes", rec.output),
            ("phi_img_raw", stp.phi_img_raw), ("phi_img_clipped", stp.phi_img_clipped),
            ("phi_img", stp.phi_img_avg), ("phi_ee", stp.phi_ee),
            ("n_input_events", rec.n_input_events),
            ("n_active_pixels", int(np.count_nonzero(img))), ("layer_counts", rec.layer_counts),
            ("synops", rec.synops), ("compute_ms", rec.compute_s * 1e3),
            ("snn_ms", (b - a) * 1e3), ("decode_ms", (c - b) * 1e3),
        ):  # fmt: skip
            rows[name].append(value)
        if on_step is not None:
            on_step()
    if best_rec is None or best_field is None:
        msg = "no event images to present (the input binned into none)"
        raise SnnError(msg)
    steps = {k: np.stack([np.asarray(x) for x in v]) for k, v in rows.items()}
    return OfflineSnnResult(
        steps,
        runner.backend.name,
        tuple(runner.spec.layer_names),
        best,
        best_rec,
        best_field,
        time.perf_counter() - t_start,
    )


def snn_step_columns(result: OfflineSnnResult) -> dict[str, NDArray[Any]]:
    """The per-presentation columns of ``steps.npz`` (recipe kind ``snn``).

    Returns:
        ``t_us`` int64 (n,) [µs]; counts (n,) ``n_input_events``, ``n_active_pixels``,
        ``output_spikes`` (output layer), ``spikes_all`` (every layer but the input),
        ``obstacle_points``, ``synops``; float64 ``phi_img`` (n, 2) [px], ``phi_ee`` (n, 3)
        [m/s]; ``snn_ms``, ``decode_ms`` (n,) wall time per presentation [ms].
    """
    st = result.steps
    n = len(result)
    return {
        "t_us": st["t_us"],
        "n_input_events": st["n_input_events"],
        "n_active_pixels": st["n_active_pixels"],
        "output_spikes": st["output_spikes"].reshape(n, -1).sum(axis=1),
        "spikes_all": st["layer_counts"][:, 1:].sum(axis=1),
        "obstacle_points": st["obstacle_mask"].reshape(n, -1).sum(axis=1),
        "synops": st["synops"],
        "phi_img": np.asarray(st["phi_img"], np.float64)[:, :2],
        "phi_ee": np.asarray(st["phi_ee"], np.float64)[:, :3],
        "snn_ms": st["snn_ms"],
        "decode_ms": st["decode_ms"],
    }


def snn_metrics(cols: dict[str, NDArray[Any]]) -> dict[str, float | int]:
    """Means over the presentations of :func:`snn_step_columns` (the ``metrics`` of the run)."""
    phi_norm = np.linalg.norm(cols["phi_ee"], axis=1)
    return {
        "presentations": len(cols["t_us"]),
        "input_events_mean": float(cols["n_input_events"].mean()),
        "active_pixels_mean": float(cols["n_active_pixels"].mean()),
        "output_spikes_mean": float(cols["output_spikes"].mean()),
        "spikes_all_mean": float(cols["spikes_all"].mean()),
        "synops_mean": float(cols["synops"].mean()),
        "obstacle_points_mean": float(cols["obstacle_points"].mean()),
        "obstacle_frac": float(np.mean(cols["obstacle_points"] > 0)),
        "phi_ee_norm_mean": float(phi_norm.mean()),
        "phi_ee_norm_max": float(phi_norm.max()),
        "phi_u_mean": float(cols["phi_img"][:, 0].mean()),
        "phi_v_mean": float(cols["phi_img"][:, 1].mean()),
        "snn_ms_median": float(np.median(cols["snn_ms"])),
    }
