"""The output directory of one closed-loop trial: its check, and the ``recording.h5`` writer.

A directory holding ``metrics.json`` is a finished trial (that file is written last); without
it the directory is an interrupted run and is reused. ``recording.h5`` holds the rendered camera
frames and the presented event images as nrtool HDF5 events (readable by
:func:`nrtool.io.open_recording`, ``nrtool inspect``, ``nrtool snn --frames`` and
``nrtool emulate``).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from nrtool.core.atomic import remove_stale_partials
from nrtool.core.documents import METRICS
from nrtool.core.events import EventArray
from nrtool.core.frames import EventImageStack, FrameStream
from nrtool.core.geometry import SensorGeometry
from nrtool.emulate import images_to_events
from nrtool.errors import WriterError
from nrtool.experiments.feedback import Presentation
from nrtool.experiments.params import ResolvedParams
from nrtool.experiments.scenarios import Scenario
from nrtool.io.hdf5 import Hdf5EventWriter

__all__ = ["check_output_dir", "presented_events", "write_recording"]

#: renderer labels of ``recording.h5`` by ``camera.renderer``
_RENDERER_LABELS = {"tiny": "pybullet TinyRenderer", "egl": "pybullet eglRenderer"}


def check_output_dir(out_dir: Path, force: bool) -> None:
    """Refuse to overwrite a finished trial directory unless ``force``.

    A directory holding ``metrics.json`` is finished (that file is written last); without it,
    the directory is an interrupted run and is reused: the partial files of writers that are
    gone (a killed run) are removed, those of a live process are kept
    (:func:`nrtool.core.atomic.remove_stale_partials`).

    Raises:
        WriterError: ``out_dir`` is a file, or a finished trial and ``force`` is False.
    """
    if out_dir.exists() and not out_dir.is_dir():
        msg = f"-o {out_dir}: exists and is not a directory"
        raise WriterError(msg)
    if (out_dir / METRICS).exists() and not force:
        msg = (
            f"-o {out_dir}: holds a finished trial ({METRICS}); pass --force to overwrite it "
            "or choose another directory"
        )
        raise WriterError(msg)
    out_dir.mkdir(parents=True, exist_ok=True)
    if force:
        (out_dir / METRICS).unlink(missing_ok=True)
    remove_stale_partials(out_dir)


def presented_events(presentations: Sequence[Presentation], width: int, height: int) -> EventArray:
    """Every non-zero pixel of each presented event image as one event at its frame's time.

    Args:
        presentations: the kept presentations (int8 (H, W) images, times in µs).
        width: sensor width [px].
        height: sensor height [px].
    """
    sensor = SensorGeometry(width, height)
    if not presentations:
        return EventArray.empty(sensor)
    stack = EventImageStack(
        np.stack([p.image for p in presentations]).astype(np.int8),
        np.asarray([p.t_us for p in presentations], np.int64),
    )
    return images_to_events(stack)


def write_recording(
    path: Path,
    frames: FrameStream,
    presentations: Sequence[Presentation],
    scenario: Scenario,
    seed: int,
    resolved: ResolvedParams,
    *,
    compression: str = "blosc-lz4",
    renderer: str = "tiny",
) -> Path:
    """Write the rendered frames and the presented event images as nrtool HDF5.

    ``compression`` names the HDF5 column filter (:data:`nrtool.io.hdf5.COMPRESSIONS`);
    ``renderer`` the pybullet renderer that drew the frames (``camera.renderer`` as used).

    Events: every non-zero pixel of each presented event image (at the emulator resolution,
    before erosion) becomes one event stamped with its source frame's time — the layout of
    ``nrtool emulate`` output, so ``nrtool snn --frames`` presents one image per frame.

    Raises:
        WriterError: the file cannot be written; names ``path``.
    """
    h, w = int(frames.frames.shape[1]), int(frames.frames.shape[2])
    events = presented_events(presentations, w, h)
    fcfg = resolved.feedback
    attrs = {
        "source": f"nrtool replay-trial --scenario {scenario.id} --seed {seed}",
        "scenario": scenario.id,
        "seed": int(seed),
        "params_set": resolved.source,
        "method": fcfg.method.lower(),
        "params_json": json.dumps(fcfg.emulate, sort_keys=True),
        "erosion": 0,
        "presentations_t_us": json.dumps([int(p.t_us) for p in presentations]),
        "renderer": _RENDERER_LABELS.get(renderer, renderer),
        "size": f"{w}x{h}",
    }
    with Hdf5EventWriter(path, SensorGeometry(w, h), attrs, compression=compression) as wr:
        if len(events):
            wr.write_events(events)
        wr.write_frames(frames)
    return path
