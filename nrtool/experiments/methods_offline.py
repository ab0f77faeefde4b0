"""Emulation methods side by side: event images and C-SNN responses on the same frame pairs.

What recipes of kind ``methods`` run (the paper's "Comparing Event Emulation Methods" and its
appendix F figures: "Three pairs of consecutive images ... were used to generate event images
using each method. These were then input to the SNN, from which we recorded the spike trains
output in a period of T_sim"):

1. **Frames.** The frames of a video, image folder or recording, in BGR, resized to the emulator
   input size (``size``; default the frames' own) with OpenCV's area interpolation.
2. **Event images.** For each method M and frame index k, the event image of the transition
   k → k + 1 (int8, +1 ON, −1 OFF, 0 none, at the emulator size). Methods declared
   ``"pairwise"`` (``capabilities.frame_policy``: the stateless differencing methods M0–M4)
   emulate the pair alone (their image depends on the two frames only); the stateful ones (M5,
   the DVS model) run from frame 0 with their state carried over, as they do in the closed
   loop (``nrtool.experiments.feedback``: frame policy ``all``), and the image of the
   transition k → k + 1 is kept. The DVS model's noise comes from
   ``stage_rng(seed, "methods", "emulate", M)``.
3. **SNN input.** :func:`nrtool.snn.runner.preprocess`: binary erosion ``s_BE`` at the emulator
   size, then resizing to ``input_hw`` (120×160), as in the closed loop.
4. **SNN response.** One presentation of ``T_sim`` to the C-SNN from a fresh state (so the
   responses of different methods and pairs are independent); the Poisson trains come from
   ``stage_rng(seed, "methods", M, k)``. The output raster is kept as (steps, neurons), neuron
   index ``n = (c·H + i)·W + j`` (row-major: low indices are the top rows of the image).
5. **Decoding.** The closed loop's decoder (``decode.decoder``, first-spike times by default):
   obstacle points are the neurons whose first spike comes at or before ``t_act·T_sim``
   (``nrtool.decode``); its generator (random-event ablation only) is
   ``stage_rng(seed, "methods", "decode", M, k)``.

Everything is deterministic for one seed. Figures: :func:`event_images_figure` (rows = pairs,
columns = the RGB frame and each method; ON red, OFF blue) and :func:`spikes_figure` (per method
and pair: the output raster with a line at ``t_act·T_sim``, and the spike count per neuron).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import NDArray

from nrtool.core.frames import FrameStream
from nrtool.core.geometry import SensorGeometry
from nrtool.core.seeding import stage_rng
from nrtool.decode import DECODERS
from nrtool.emulate import emulate, make_emulator
from nrtool.emulate.job import open_frames
from nrtool.errors import ConfigError, ReaderError
from nrtool.snn.runner import SnnRunner, preprocess

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from nrtool.decode.config import DecodeConfig
    from nrtool.snn.config import SnnConfig

__all__ = [
    "DEFAULT_PAIR_COUNT",
    "FIGURES",
    "MethodsResult",
    "SnnDecodeConfig",
    "compare_methods_on_pairs",
    "default_pairs",
    "emulate_pairs",
    "event_images_figure",
    "methods_metrics",
    "read_frames",
    "resize_frames",
    "run_methods_file",
    "spikes_figure",
]


class SnnDecodeConfig(Protocol):
    """The ``snn``/``decode`` config of a run (``offline_snn.snn_run_config``)."""

    @property
    def snn(self) -> SnnConfig:
        """Preprocessing, encoding and network."""
        ...

    @property
    def decode(self) -> DecodeConfig:
        """Decoder options."""
        ...


#: Pairs chosen when none are given.
DEFAULT_PAIR_COUNT = 3
#: Figures written by a run of kind ``methods``, in order.
FIGURES = ("event_images.png", "spikes.png")
#: Guard on the frames held in memory (uint8 BGR at the emulator size).
MAX_FRAME_BYTES = 2 << 30
#: Event-image colours: OFF blue, none white, ON red (as ``nrtool compare-methods``' figures).
_LABEL_COLORS = ("#2166ac", "#ffffff", "#b2182b")


# --------------------------------------------------------------------------------- frames
def default_pairs(n_frames: int, count: int = DEFAULT_PAIR_COUNT) -> list[int]:
    """Evenly spaced pair indices ``k`` (pair = frames k, k + 1) away from both ends.

    ``k_i = ⌊(i + 1)·(n − 1)/(count + 1)⌋`` for i < count, clipped to ``[0, n − 2]``, repeats
    removed: 14 frames give 3, 6, 9; three frames give 0, 1; two frames give 0.

    Raises:
        ReaderError: fewer than two frames.
    """
    if n_frames < 2:
        msg = f"need at least two frames to make a pair, got {n_frames}"
        raise ReaderError(msg)
    ks = [min(max((i + 1) * (n_frames - 1) // (count + 1), 0), n_frames - 2) for i in range(count)]
    return sorted(set(ks))


def resize_frames(frames: FrameStream, size: SensorGeometry) -> FrameStream:
    """Resize BGR frames to ``size`` (OpenCV area interpolation); unchanged when equal.

    Args:
        frames: uint8 frames, any colour order (converted to BGR).
        size: target width × height in px.

    Returns:
        uint8 BGR frames, shape (n, size.height, size.width, 3), same timestamps.
    """
    import cv2

    bgr = frames.to_bgr()
    if bgr.geometry == size:
        return bgr
    out = np.empty((len(bgr), size.height, size.width, 3), np.uint8)
    for i in range(len(bgr)):  # one OpenCV call per frame
        out[i] = cv2.resize(bgr.frames[i], (size.width, size.height), interpolation=cv2.INTER_AREA)
    return FrameStream(out, bgr.t, "bgr")


def read_frames(
    path: str | Path, *, size: SensorGeometry | None = None, n_max: int | None = None
) -> FrameStream:
    """Read the first ``n_max`` frames (all when None) of any input with a frame stream.

    Args:
        path: a video, an image folder or a recording with frames.
        size: resize to this emulator input size (None: keep the frames' size).
        n_max: frames to read at most.

    Returns:
        uint8 BGR frames (n, H, W, 3) with int64 µs timestamps, strictly increasing.

    Raises:
        ReaderError: no frame stream, no frames, or timestamps that do not increase.
        ConfigError: the frames would exceed :data:`MAX_FRAME_BYTES`.
    """
    p = Path(path)
    rec = open_frames(p)
    parts: list[FrameStream] = []
    n = 0
    nbytes = 0
    try:
        info = rec.streams_of("frames")[0]
        for chunk in rec.frames(info.name):
            part = chunk if n_max is None else chunk[: max(0, n_max - n)]
            part = resize_frames(part, size) if size is not None else part.to_bgr()
            parts.append(part)
            n += len(part)
            nbytes += part.frames.nbytes
            if nbytes > MAX_FRAME_BYTES:
                msg = (
                    f"{p}: the frames exceed {MAX_FRAME_BYTES >> 30} GiB in memory; give "
                    "[methods] pairs (only the frames up to the last pair are read) or a "
                    "smaller size"
                )
                raise ConfigError(msg)
            if n_max is not None and n >= n_max:
                break
    finally:
        rec.close()
    if not parts or n == 0:
        msg = f"{p}: no frames"
        raise ReaderError(msg)
    frames = parts[0] if len(parts) == 1 else FrameStream.concat(parts)
    if bool(np.any(np.diff(frames.t) <= 0)):
        msg = f"{p}: frame timestamps must increase strictly to tell the pairs apart"
        raise ReaderError(msg)
    return frames


# ------------------------------------------------------------------------------ emulation
def emulate_pairs(
    frames: FrameStream,
    method: str,
    pairs: Sequence[int],
    *,
    overrides: Sequence[str] = (),
    rng: np.random.Generator | None = None,
) -> tuple[NDArray[np.int8], dict[str, Any]]:
    """Event images of the transitions k → k + 1 for every k in ``pairs`` (module docstring).

    Args:
        frames: uint8 BGR frames (n, H, W, 3), strictly increasing int64 µs timestamps.
        method: emulator name (:data:`nrtool.emulate.EMULATORS`).
        pairs: frame indices k, each ``0 <= k <= n − 2``.
        overrides: ``FIELD=VALUE`` items of the method's config (on its defaults).
        rng: generator of stochastic methods (the DVS model).

    Returns:
        ``(images int8 (P, H, W) with +1/−1/0, the method's full config)``.

    Raises:
        ConfigError: an index outside the frames.
    """
    n = len(frames)
    bad = [k for k in pairs if not 0 <= k <= n - 2]
    if bad:
        msg = f"pairs: pair ({bad[0]}, {bad[0] + 1}) is outside the {n} frames (0..{n - 1})"
        raise ConfigError(msg)
    key = method.strip().lower()
    emu = make_emulator(key, None, rng, list(overrides))
    params = emu.config.model_dump(mode="json")
    h, w = frames.frames.shape[1:3]
    out = np.zeros((len(pairs), h, w), np.int8)
    if emu.capabilities.frame_policy == "pairwise":
        for i, k in enumerate(pairs):
            stacks = list(emulate(frames[k : k + 2], emu))
            out[i] = np.concatenate([s.images for s in stacks])[-1]
        return out, params
    # stateful: one pass from frame 0 to the last pair's second frame, state carried over
    stop = max(pairs) + 2
    stacks = list(emulate(frames[:stop], emu))
    images = np.concatenate([s.images for s in stacks])
    ts = np.concatenate([s.t for s in stacks])
    want = frames.t[np.asarray(pairs, np.int64) + 1]
    idx = np.searchsorted(ts, want)
    if bool(np.any(idx >= len(ts))) or bool(np.any(ts[np.minimum(idx, len(ts) - 1)] != want)):
        msg = f"{method}: no event image at the second frame of a pair"  # emulator contract
        raise ReaderError(msg)
    out[:] = images[idx]
    return out, params


# ------------------------------------------------------------------------------- results
@dataclass(frozen=True)
class MethodsResult:
    """Event images and SNN responses of M methods on P frame pairs.

    Attributes:
        methods: method names (lowercase), length M.
        pairs: frame indices k of the pairs (k, k + 1), length P.
        frame_t_us: int64 µs, shape (P, 2): timestamps of frames k and k + 1.
        frames_rgb: uint8, shape (P, H, W, 3): frame k + 1 in RGB at the emulator size.
        event_images: int8, shape (M, P, H, W): +1 ON, −1 OFF, 0 none.
        snn_inputs: int8, shape (M, P, H_in, W_in): after erosion and resizing.
        rasters: bool, shape (M, P, T, N): output spikes per step (step s covers
            ``[s·dt, (s+1)·dt)`` ms) and output neuron (row-major ``(c, i, j)``).
        fst_ms: float32 ms, shape (M, P, N): first-spike times, ``inf`` when silent.
        obstacle_masks: bool, shape (M, P, H_out, W_out): decoded obstacle points.
        dt_ms: SNN step [ms].
        t_sim_ms: presentation length T_sim [ms].
        t_act: the decoder's activation fraction (obstacle points: FST ≤ t_act·T_sim).
        decoder: the decoder's registry name.
        emulator_params: every method's full config.
        timings_s: wall time per stage [s]: ``emulate``, ``snn``, ``decode``.
    """

    methods: tuple[str, ...]
    pairs: tuple[int, ...]
    frame_t_us: NDArray[np.int64]
    frames_rgb: NDArray[np.uint8]
    event_images: NDArray[np.int8]
    snn_inputs: NDArray[np.int8]
    rasters: NDArray[np.bool_]
    fst_ms: NDArray[np.float32]
    obstacle_masks: NDArray[np.bool_]
    dt_ms: float
    t_sim_ms: float
    t_act: float
    decoder: str
    emulator_params: dict[str, dict[str, Any]] = field(default_factory=dict)
    timings_s: dict[str, float] = field(default_factory=dict)

    @property
    def t_act_ms(self) -> float:
        """The decoding deadline ``t_act·T_sim`` [ms]."""
        return self.t_act * self.t_sim_ms

    @property
    def spike_counts(self) -> NDArray[np.int64]:
        """Output spikes per neuron, int64 (M, P, N)."""
        return np.asarray(self.rasters.sum(axis=2, dtype=np.int64), np.int64)

    @property
    def n_events(self) -> NDArray[np.int64]:
        """Active pixels of each event image (= events for M0–M5), int64 (M, P)."""
        return np.asarray(np.count_nonzero(self.event_images, axis=(2, 3)), np.int64)

    @property
    def n_input_pixels(self) -> NDArray[np.int64]:
        """Active pixels of each SNN input, int64 (M, P)."""
        return np.asarray(np.count_nonzero(self.snn_inputs, axis=(2, 3)), np.int64)

    @property
    def n_output_spikes(self) -> NDArray[np.int64]:
        """Output spikes of each presentation, int64 (M, P)."""
        return np.asarray(self.spike_counts.sum(axis=2), np.int64)

    @property
    def n_obstacle_points(self) -> NDArray[np.int64]:
        """Obstacle points of each presentation, int64 (M, P)."""
        return np.asarray(np.count_nonzero(self.obstacle_masks, axis=(2, 3)), np.int64)

    def arrays(self) -> dict[str, NDArray[Any]]:
        """The arrays of ``methods.npz`` (names as the attributes, plus the per-item counts)."""
        return {
            "methods": np.asarray(self.methods, dtype=np.str_),
            "pairs": np.asarray(self.pairs, np.int64),
            "frame_t_us": self.frame_t_us,
            "frames_rgb": self.frames_rgb,
            "event_images": self.event_images,
            "snn_inputs": self.snn_inputs,
            "rasters": self.rasters,
            "spike_counts": self.spike_counts,
            "fst_ms": self.fst_ms,
            "obstacle_masks": self.obstacle_masks,
            "n_events": self.n_events,
            "n_input_pixels": self.n_input_pixels,
            "n_output_spikes": self.n_output_spikes,
            "n_obstacle_points": self.n_obstacle_points,
            "dt_ms": np.asarray(self.dt_ms, np.float64),
            "t_sim_ms": np.asarray(self.t_sim_ms, np.float64),
            "t_act_ms": np.asarray(self.t_act_ms, np.float64),
        }


def compare_methods_on_pairs(
    frames: FrameStream,
    methods: Sequence[str],
    pairs: Sequence[int],
    cfg: SnnDecodeConfig,
    *,
    method_items: Mapping[str, Sequence[str]] | None = None,
    seed: int = 0,
) -> MethodsResult:
    """Emulate, preprocess, present and decode every (method, pair) (module docstring).

    Args:
        frames: uint8 BGR frames at the emulator size, strictly increasing timestamps.
        methods: emulator names.
        pairs: frame indices k of the pairs (k, k + 1).
        cfg: an ``snn``/``decode`` config (:func:`nrtool.experiments.offline_snn.snn_run_config`).
        method_items: per method, ``FIELD=VALUE`` items of its config.
        seed: root seed.

    Raises:
        ConfigError: a bad method option or a pair outside the frames.
    """
    names = [m.strip().lower() for m in methods]
    ks = [int(k) for k in pairs]
    items = {k.lower(): list(v) for k, v in (method_items or {}).items()}
    scfg, dcfg = cfg.snn, cfg.decode
    decoder = DECODERS.get(dcfg.decoder)
    t0 = time.perf_counter()
    images: list[NDArray[np.int8]] = []
    params: dict[str, dict[str, Any]] = {}
    for m in names:
        imgs, params[m] = emulate_pairs(
            frames, m, ks, overrides=items.get(m, ()), rng=stage_rng(seed, "methods", "emulate", m)
        )
        images.append(imgs)
    event_images = np.stack(images)  # (M, P, H, W)
    t1 = time.perf_counter()
    runner = SnnRunner(scfg)
    inputs = np.stack([[preprocess(im, scfg) for im in row] for row in event_images])
    rasters: list[NDArray[np.bool_]] = []
    fsts: list[NDArray[np.float32]] = []
    masks: list[NDArray[np.bool_]] = []
    t_snn = 0.0
    t_dec = 0.0
    for i, m in enumerate(names):
        for j, k in enumerate(ks):
            a = time.perf_counter()
            runner.reset()  # a fresh state: every response stands alone
            rec = runner.step(
                inputs[i, j],
                stage_rng(seed, "methods", m, k),
                t_us=int(frames.t[k + 1]),
                n_events=int(np.count_nonzero(event_images[i, j])),
                preprocessed=True,
            )
            b = time.perf_counter()
            om = decoder(rec, dcfg, stage_rng(seed, "methods", "decode", m, k))
            c = time.perf_counter()
            t_snn += b - a
            t_dec += c - b
            out = np.asarray(rec.output, np.bool_)
            rasters.append(out.reshape(out.shape[0], -1))
            fsts.append(np.asarray(om.fst_ms, np.float32).reshape(-1))
            masks.append(np.asarray(om.mask, np.bool_))
    n_m, n_p = len(names), len(ks)
    ridx = np.asarray(ks, np.int64)
    rgb = np.ascontiguousarray(frames.frames[ridx + 1][..., ::-1])
    return MethodsResult(
        methods=tuple(names),
        pairs=tuple(ks),
        frame_t_us=np.stack([frames.t[ridx], frames.t[ridx + 1]], axis=1).astype(np.int64),
        frames_rgb=rgb,
        event_images=event_images,
        snn_inputs=inputs.astype(np.int8),
        rasters=np.stack(rasters).reshape(n_m, n_p, *rasters[0].shape),
        fst_ms=np.stack(fsts).reshape(n_m, n_p, -1),
        obstacle_masks=np.stack(masks).reshape(n_m, n_p, *masks[0].shape),
        dt_ms=float(scfg.dt_ms),
        t_sim_ms=float(scfg.t_sim_ms),
        t_act=float(dcfg.t_act),
        decoder=str(dcfg.decoder),
        emulator_params=params,
        timings_s={"emulate": t1 - t0, "snn": t_snn, "decode": t_dec},
    )


def run_methods_file(
    path: str | Path,
    cfg: SnnDecodeConfig,
    *,
    methods: Sequence[str],
    pairs: Sequence[int] | None = None,
    size: SensorGeometry | None = None,
    method_items: Mapping[str, Sequence[str]] | None = None,
    seed: int = 0,
) -> MethodsResult:
    """Read an input's frames and run :func:`compare_methods_on_pairs` on them.

    Only the frames up to the last pair's second one are read when ``pairs`` is given;
    otherwise all of them, and the pairs are :func:`default_pairs`.

    Raises:
        ReaderError: no frames, too few, or timestamps that do not increase.
        ConfigError: bad options.
    """
    n_max = None if pairs is None else max(pairs) + 2
    frames = read_frames(path, size=size, n_max=n_max)
    ks = list(pairs) if pairs is not None else default_pairs(len(frames))
    return compare_methods_on_pairs(frames, methods, ks, cfg, method_items=method_items, seed=seed)


def methods_metrics(result: MethodsResult) -> dict[str, float]:
    """Means over the pairs, per method (the ``metrics`` of ``metrics.json``).

    Keys ``<m>.events_mean``, ``<m>.input_pixels_mean``, ``<m>.output_spikes_mean`` and
    ``<m>.obstacle_points_mean`` (counts per presentation, averaged over the pairs).
    """
    out: dict[str, float] = {}
    cols = (
        ("events_mean", result.n_events),
        ("input_pixels_mean", result.n_input_pixels),
        ("output_spikes_mean", result.n_output_spikes),
        ("obstacle_points_mean", result.n_obstacle_points),
    )
    for i, m in enumerate(result.methods):
        for name, arr in cols:
            out[f"{m}.{name}"] = float(arr[i].mean())
    return out


# -------------------------------------------------------------------------------- figures
def _pair_label(result: MethodsResult, j: int) -> str:
    k = result.pairs[j]
    return f"frames {k}→{k + 1}"


def event_images_figure(result: MethodsResult) -> Figure:
    """Grid of event images: rows = pairs, columns = the RGB frame k + 1 and each method."""
    from matplotlib.colors import ListedColormap
    from matplotlib.figure import Figure

    cmap = ListedColormap(list(_LABEL_COLORS))
    n_p, n_m = len(result.pairs), len(result.methods)
    h, w = result.frames_rgb.shape[1:3]
    cell = 2.2
    fig = Figure(figsize=(cell * (n_m + 1) * max(w / h, 0.5), cell * n_p + 0.6))
    axes = fig.subplots(n_p, n_m + 1, squeeze=False)
    for j in range(n_p):
        ax = axes[j, 0]
        ax.imshow(result.frames_rgb[j], interpolation="nearest")
        ax.set_ylabel(_pair_label(result, j), fontsize=8)
        if j == 0:
            ax.set_title("RGB", fontsize=9)
        for i, m in enumerate(result.methods):
            ax = axes[j, i + 1]
            ax.imshow(
                result.event_images[i, j], cmap=cmap, vmin=-1, vmax=1, interpolation="nearest"
            )
            ax.set_xlabel(f"{int(result.n_events[i, j])} events", fontsize=7)
            if j == 0:
                ax.set_title(m.upper(), fontsize=9)
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle("Event images per emulation method (ON red, OFF blue)", fontsize=10)
    fig.tight_layout()
    return fig


def spikes_figure(result: MethodsResult) -> Figure:
    """Output spikes per method (rows) and pair: raster and spike count per neuron.

    The raster shows output neuron index against time [ms] with a line at ``t_act·T_sim``
    (neurons spiking before it are obstacle points); the bars the spikes of each neuron over
    ``T_sim``.
    """
    from matplotlib.figure import Figure

    n_p, n_m = len(result.pairs), len(result.methods)
    n_neurons = result.rasters.shape[-1]
    fig = Figure(figsize=(3.0 * 2 * n_p, 2.0 * n_m + 0.6))
    axes = fig.subplots(n_m, 2 * n_p, squeeze=False)
    counts = result.spike_counts
    c_max = max(int(counts.max()) if counts.size else 0, 1)
    for i, m in enumerate(result.methods):
        for j in range(n_p):
            ax = axes[i, 2 * j]
            steps, neurons = np.nonzero(result.rasters[i, j])
            # a spike in step s counts as fired at (s + 1)·dt, the first-spike-time convention
            ax.scatter((steps + 1) * result.dt_ms, neurons, s=10, marker="|", color="black")
            ax.axvline(result.t_act_ms, color="gold", linewidth=1.5)
            ax.set_xlim(0, result.t_sim_ms + result.dt_ms)
            ax.set_ylim(-0.5, n_neurons - 0.5)
            ax.invert_yaxis()  # neuron 0 (the top-left of the image) at the top
            ax.tick_params(labelsize=6)
            if j == 0:
                ax.set_ylabel(f"{m.upper()}\nneuron", fontsize=8)
            if i == 0:
                ax.set_title(f"{_pair_label(result, j)}: spikes", fontsize=8)
            if i == n_m - 1:
                ax.set_xlabel("t [ms]", fontsize=7)
            bx = axes[i, 2 * j + 1]
            # one step artist, not a bar per neuron (hundreds of patches per panel are slow)
            edges = np.arange(n_neurons + 1) - 0.5
            bx.stairs(counts[i, j], edges, fill=True, color="#4d4d4d")
            bx.set_xlim(-0.5, n_neurons - 0.5)
            bx.set_ylim(0, c_max * 1.05)
            bx.tick_params(labelsize=6)
            if i == 0:
                bx.set_title(f"{_pair_label(result, j)}: counts", fontsize=8)
            if i == n_m - 1:
                bx.set_xlabel("neuron", fontsize=7)
    fig.suptitle(
        f"C-SNN output per method (T_sim {result.t_sim_ms:g} ms, t_act line at "
        f"{result.t_act_ms:g} ms, from a fresh state)",
        fontsize=10,
    )
    fig.subplots_adjust(left=0.06, right=0.99, bottom=0.07, top=0.9, wspace=0.3, hspace=0.35)
    return fig
