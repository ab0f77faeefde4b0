"""Emulate a whole recording into nrtool's HDF5 events (what ``nrtool emulate`` runs).

Streaming: frames are read, emulated and written chunk by chunk (bounded memory). Outputs are
written under temporary names and renamed when complete. The HDF5 file carries, besides the
format attributes of :mod:`nrtool.io.hdf5`: ``source`` (input path), ``source_sha256`` (of the
file; for a folder, of every file's relative name and content, sorted), ``source_format``,
``method``, ``params_json`` (every parameter of the method's config, JSON), ``erosion``,
``size`` (output ``WxH``), ``input_size``, ``resize_mode``, ``seed``, ``start_s``/``stop_s``
(seconds from the recording's first timestamp, or -1), ``fps_override`` (-1 if none),
``n_frames`` and ``n_images``.

Optional side outputs: a preview video (events over the dimmed input frames, ON red, OFF blue,
at the input resolution) and PNG event images (gray coded: 255 ON, 0 OFF, 128 none; named
``event_<frame index>.png``, with a ``timestamps.txt`` of ``t path`` lines in seconds). The PNGs
are written into a hidden temporary folder inside the images folder and moved into place only
when the whole run succeeded. An output that is the input (or lies in an input folder) is
refused before any work.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nrtool.core.config import build_config, load_toml
from nrtool.core.documents import StageTime
from nrtool.core.frames import FrameStream
from nrtool.core.geometry import SensorGeometry
from nrtool.core.hashing import sha256_tree
from nrtool.core.seeding import stage_rng
from nrtool.emulate import EMULATORS
from nrtool.emulate.base import Emulator
from nrtool.emulate.pipeline import check_options, emulate_chunks, make_emulator
from nrtool.emulate.side_outputs import EventImagePngs, PreviewVideo, write_side_outputs
from nrtool.errors import ConfigError, ReaderError, WriterError
from nrtool.io import open_recording
from nrtool.io.base import Recording, recording_start_us
from nrtool.io.detect import detect_format
from nrtool.io.hdf5 import Hdf5EventWriter
from nrtool.io.video import ImageFolderRecording, VideoRecording
from nrtool.transforms.event_image import ResizeMode

__all__ = [
    "EmulateRecipe",
    "EmulationSummary",
    "emulate_file",
    "load_emulate_recipe",
    "open_frames",
    "resolve_recipe",
]


@dataclass(frozen=True, slots=True)
class EmulationSummary:
    """What :func:`emulate_file` did.

    Attributes:
        output: the HDF5 file written.
        method: registry name of the method.
        n_frames: input frames read.
        n_images: event images produced (frame transitions; M5 also the first frame).
        n_events: events written; ``n_on`` + ``n_off``.
        n_on: ON events.
        n_off: OFF events.
        duration_s: time spanned by the frames read (first to last), seconds.
        wall_s: processing time, seconds.
        input_size: frame size.
        output_size: event sensor size.
        preview: the preview video, or None.
        images_dir: the PNG folder, or None.
    """

    output: Path
    method: str
    n_frames: int
    n_images: int
    n_events: int
    n_on: int
    n_off: int
    duration_s: float
    wall_s: float
    input_size: SensorGeometry
    output_size: SensorGeometry
    preview: Path | None
    images_dir: Path | None

    @property
    def events_per_s(self) -> float:
        """Event rate over the recording time (0 when it spans no time)."""
        return self.n_events / self.duration_s if self.duration_s > 0 else 0.0

    def metrics(self) -> dict[str, float | int]:
        """The ``metrics`` of an emulation run's ``metrics.json``.

        Counts (``n_frames``, ``n_images``, ``n_events``, ``n_on``, ``n_off``), ``on_fraction``
        (NaN without events), ``events_per_s`` [1/s], ``events_per_image``,
        ``active_fraction_mean`` (events per output pixel and image) and ``duration_s`` [s].
        """
        px = self.output_size.width * self.output_size.height
        n, k = self.n_events, self.n_images
        return {
            "n_frames": self.n_frames,
            "n_images": k,
            "n_events": n,
            "n_on": self.n_on,
            "n_off": self.n_off,
            "on_fraction": self.n_on / n if n else float("nan"),
            "events_per_s": self.events_per_s,
            "events_per_image": n / k if k else 0.0,
            "active_fraction_mean": n / (k * px) if k and px else 0.0,
            "duration_s": self.duration_s,
        }

    def compute_times(self) -> dict[str, StageTime]:
        """``{"emulate": StageTime}``: the run's wall time over its frames [s]."""
        n = self.n_frames
        return {
            "emulate": StageTime(total_s=self.wall_s, calls=n, mean_s=self.wall_s / n if n else 0.0)
        }


@dataclass(frozen=True, slots=True)
class EmulateRecipe:
    """An emulation recipe (``recipes/emulate_*.toml``).

    Attributes:
        path: the TOML file.
        method: the method named by its ``method`` key, or None.
        params: its ``[params]`` table (validated against the method's config when resolved).
    """

    path: Path
    method: str | None
    params: dict[str, Any]


#: Top-level keys of an emulation recipe.
RECIPE_KEYS = ("method", "params")


def load_emulate_recipe(path: str | Path) -> EmulateRecipe:
    """Read an emulation recipe: ``method = "M1"`` and a ``[params]`` table.

    Raises:
        ConfigError: missing file, invalid TOML, an unknown top-level key, or a value of the
            wrong type (one line naming the file and the key).
    """
    p = Path(path)
    data = load_toml(p)
    for key in data:
        if key not in RECIPE_KEYS:
            msg = f"{p}: unknown key {key!r} (an emulation recipe has: {', '.join(RECIPE_KEYS)})"
            raise ConfigError(msg)
    method = data.get("method")
    if method is not None and not isinstance(method, str):
        msg = f'{p}: method must be a string such as "M1", got {method!r}'
        raise ConfigError(msg)
    params = data.get("params", {})
    if not isinstance(params, dict):
        msg = f"{p}: params must be a table ([params]), got {type(params).__name__}"
        raise ConfigError(msg)
    return EmulateRecipe(p, method, dict(params))


def resolve_recipe(
    recipe: EmulateRecipe | None, method: str | None, default: str = "m1"
) -> tuple[str, dict[str, Any]]:
    """The method and params of a run: the command line's method wins over the recipe's.

    The recipe's ``[params]`` are validated here against the chosen method's config, so an
    unknown or bad key is reported with the file's name (``--set``/``--theta`` are applied on
    top later and reported as such).

    Raises:
        ConfigError: a recipe parameter the method does not have, or a bad value.
        UnknownPluginError: an unknown method name.
    """
    if recipe is None:
        return (method or default).strip().lower(), {}
    key = (method or recipe.method or default).strip().lower()
    cls = EMULATORS.get(key)
    try:
        build_config(cls.Config, recipe.params, where="params")
    except ConfigError as err:
        msg = f"{recipe.path}: {err} (method {cls.name})"
        raise ConfigError(msg) from None
    return key, recipe.params


def open_frames(path: Path, fps: float | None = None, format: str | None = None) -> Recording:
    """Open any recording that has a frame stream (``fps`` applies to videos and image folders).

    Args:
        path: the recording.
        fps: frame rate for index-based timestamps (videos, image folders only).
        format: a reader name of :data:`nrtool.io.READERS`; None detects it.

    Raises:
        ReaderError: missing, unreadable, or no frame stream.
        ConfigError: ``fps`` given for a format with its own timestamps.
        UnknownPluginError: ``format`` is not a reader name.
    """
    fmt = format or detect_format(path)
    if fmt in ("video", "image-folder"):
        rec: Recording = (
            VideoRecording(path, fps) if fmt == "video" else ImageFolderRecording(path, fps)
        )
    else:
        if fps is not None:
            msg = f"--fps applies to videos and image folders only; {path} is {fmt}"
            raise ConfigError(msg)
        rec = open_recording(path, fmt)
    if not rec.streams_of("frames"):
        rec.close()
        msg = f"{path}: the recording has no frame stream to emulate from"
        raise ReaderError(msg)
    return rec


def _same_file(a: Path, b: Path) -> bool:
    if a.resolve() == b.resolve():
        return True
    try:
        return a.samefile(b)
    except OSError:  # one does not exist: it cannot be a hard link of the other
        return False


def _check_outputs(src: Path, out: Path, preview: Path | None, png_dir: Path | None) -> None:
    """Refuse outputs that would replace the input, each other, or write into an input folder.

    The CLI runs the fuller check of :mod:`nrtool.cli._paths` first; this one guards library
    callers (recipes).

    Raises:
        WriterError: naming both paths.
    """
    files = [("output", out)] + ([("preview", preview)] if preview is not None else [])
    for name, f in files:
        if _same_file(f, src) or (src.is_dir() and f.resolve().is_relative_to(src.resolve())):
            msg = f"{f}: the {name} would overwrite or write into the input {src}"
            raise WriterError(msg)
    if preview is not None and _same_file(out, preview):
        msg = f"{preview}: the preview is also the events output {out}"
        raise WriterError(msg)
    if png_dir is not None:
        d = png_dir.resolve()
        if _same_file(png_dir, src) or src.resolve().is_relative_to(d):
            msg = f"{png_dir}: the images folder would write into the input {src}"
            raise WriterError(msg)


def emulate_file(
    input_path: str | Path,
    output: str | Path,
    *,
    method: str = "m1",
    params: Mapping[str, Any] | None = None,
    overrides: Iterable[str] = (),
    erosion: int = 0,
    size: SensorGeometry | None = None,
    resize_mode: ResizeMode = "max",
    start_s: float | None = None,
    stop_s: float | None = None,
    fps: float | None = None,
    format: str | None = None,
    seed: int = 0,
    preview: str | Path | None = None,
    images_dir: str | Path | None = None,
    on_start: Callable[[int | None], None] | None = None,
    on_progress: Callable[[int], None] | None = None,
    compression: str | None = "blosc-lz4",
    overwrite: bool = True,
) -> EmulationSummary:
    """Emulate the frames of ``input_path`` and write the events to ``output`` (HDF5).

    Args:
        input_path: video, image folder or any recording with frames.
        output: the ``.h5`` file to write.
        method: emulator registry name (case-insensitive).
        params: config values of the method.
        overrides: dotted ``KEY=VALUE`` overrides (``--set``).
        erosion: ``s_BE`` at input resolution (0 or 1: off).
        size: output sensor size (OR-pooling); None keeps the input size.
        resize_mode: resize rule.
        start_s: first time to emulate, seconds from the recording's first timestamp (its
            earliest event or frame, :func:`nrtool.io.base.recording_start_us`).
        stop_s: end time (exclusive), seconds from the same origin.
        fps: frame rate for index-based timestamps (videos, image folders).
        format: reader name (:data:`nrtool.io.READERS`); None detects the format.
        seed: root seed; the emulator's generator is ``stage_rng(seed, "emulate", method)``.
        preview: optional preview video path.
        images_dir: optional folder for PNG event images.
        on_start: called once with the number of frames to expect (None if unknown).
        on_progress: called with the number of frames of each finished chunk.
        compression: HDF5 column compression (``"blosc-lz4"``, ``"gzip"``, ``"none"``…).
        overwrite: replace an existing ``output`` (once the new file is complete); False makes
            an existing file an error.

    Raises:
        NrtoolError: bad input, option or output (one-line messages).
    """
    t_wall = time.perf_counter()
    src = Path(input_path)
    out_path = Path(output)
    if start_s is not None and stop_s is not None and stop_s <= start_s:
        msg = f"--stop ({stop_s} s) must be after --start ({start_s} s)"
        raise ConfigError(msg)
    check_options(erosion, size, resize_mode)
    _check_outputs(
        src,
        out_path,
        None if preview is None else Path(preview),
        None if images_dir is None else Path(images_dir),
    )
    key = method.strip().lower()
    emu = make_emulator(key, params, stage_rng(seed, "emulate", key), overrides)
    rec = open_frames(src, fps, format)
    try:
        info = rec.streams_of("frames")[0]
        # one origin for every command's window: the recording's first timestamp (a DAVIS
        # file's events may start before its first frame)
        t0 = (recording_start_us(rec) if start_s is not None or stop_s is not None else None) or 0
        start_us = None if start_s is None else t0 + round(start_s * 1e6)
        stop_us = None if stop_s is None else t0 + round(stop_s * 1e6)
        if on_start is not None:
            on_start(info.count if start_s is None and stop_s is None else None)
        digest = sha256_tree(src)
        current: dict[str, FrameStream] = {}

        def feed() -> Iterator[FrameStream]:
            for chunk in rec.frames(info.name, start_us=start_us, stop_us=stop_us):
                current["chunk"] = chunk.to_bgr()
                yield current["chunk"]

        writer: Hdf5EventWriter | None = None
        pv: PreviewVideo | None = None
        png_dir = Path(images_dir) if images_dir is not None else None
        pngs: EventImagePngs | None = None
        n_frames = n_images = n_on = n_off = 0
        t_first: int | None = None
        t_last: int | None = None
        in_size: SensorGeometry | None = None
        out_size: SensorGeometry | None = None
        try:
            for res in emulate_chunks(
                feed(), emu, erosion=erosion, size=size, resize_mode=resize_mode
            ):
                chunk = current["chunk"]
                if t_first is None and len(chunk):
                    t_first = int(chunk.t[0])
                    in_size = chunk.geometry
                    out_size = size or in_size
                    attrs = _attrs(
                        src,
                        rec,
                        digest,
                        emu,
                        erosion,
                        out_size,
                        in_size,
                        resize_mode,
                        seed,
                        start_s,
                        stop_s,
                        fps,
                    )
                    writer = Hdf5EventWriter(
                        out_path, out_size, attrs, compression=compression, overwrite=overwrite
                    )
                    writer.open()
                    if preview is not None:
                        step = np.diff(chunk.t)
                        rate = 1e6 / float(np.median(step)) if len(step) and step.max() > 0 else 30
                        pv = PreviewVideo(Path(preview), rate, (in_size.width, in_size.height))
                    if png_dir is not None:
                        pngs = EventImagePngs(png_dir)
                if len(chunk):
                    t_last = int(chunk.t[-1])
                if writer is not None:
                    writer.write_events(res.events)
                n_on += res.events.n_on
                n_off += res.events.n_off
                write_side_outputs(res.images, chunk, n_frames, pv, pngs)
                n_frames += res.n_frames
                n_images += len(res.images)
                if on_progress is not None:
                    on_progress(res.n_frames)
            if writer is None or in_size is None or out_size is None:
                msg = f"{src}: no frames in the requested window"
                raise ReaderError(msg)
            writer.update_attrs({"n_frames": n_frames, "n_images": n_images})
            writer.close()
            writer = None
            if pv is not None:
                pv.close()
                pv = None
            if pngs is not None:
                pngs.close()
                pngs = None
        finally:
            if writer is not None:
                writer.abort()
            if pv is not None:
                pv.abort()
            if pngs is not None:
                pngs.abort()
    finally:
        rec.close()
    duration = 0.0 if t_first is None or t_last is None else (t_last - t_first) / 1e6
    return EmulationSummary(
        out_path,
        emu.name,
        n_frames,
        n_images,
        n_on + n_off,
        n_on,
        n_off,
        duration,
        time.perf_counter() - t_wall,
        in_size,
        out_size,
        Path(preview) if preview is not None else None,
        png_dir,
    )


def _attrs(
    src: Path,
    rec: Recording,
    digest: str,
    emu: Emulator,
    erosion: int,
    out_size: SensorGeometry,
    in_size: SensorGeometry,
    resize_mode: str,
    seed: int,
    start_s: float | None,
    stop_s: float | None,
    fps: float | None,
) -> dict[str, Any]:
    return {
        "source": str(src),
        "source_sha256": digest,
        "source_format": rec.format,
        "method": emu.name,
        "params_json": json.dumps(emu.config.model_dump(), sort_keys=True),
        "erosion": int(erosion),
        "size": str(out_size),
        "input_size": str(in_size),
        "resize_mode": resize_mode,
        "seed": int(seed),
        "start_s": -1.0 if start_s is None else float(start_s),
        "stop_s": -1.0 if stop_s is None else float(stop_s),
        "fps_override": -1.0 if fps is None else float(fps),
    }
