"""The side outputs of ``nrtool emulate``: the preview video and the PNG event images.

Both are written through :mod:`nrtool.core.atomic` (the video under a temporary name, the
images in a temporary folder) and appear only once complete; :meth:`abort` removes what a
failed run wrote.
"""

from __future__ import annotations

import contextlib
import shutil
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from nrtool.core.atomic import atomic_dir, atomic_path
from nrtool.core.frames import EventImageStack, FrameStream
from nrtool.errors import WriterError
from nrtool.io.video import check_written_video

__all__ = [
    "OFF_BGR",
    "ON_BGR",
    "EventImagePngs",
    "PreviewVideo",
    "overlay_events",
    "write_side_outputs",
]

#: BGR colours of the preview (ON red, OFF blue, as v2e and AirSim draw them).
ON_BGR = (0, 0, 255)
OFF_BGR = (255, 0, 0)


def overlay_events(frame: NDArray[np.uint8], image: NDArray[np.int8]) -> NDArray[np.uint8]:
    """A dimmed copy of a BGR frame with an event image drawn on it (ON red, OFF blue).

    Args:
        frame: uint8 (H, W, 3) BGR frame.
        image: int8 (H, W) event image (+1 ON, −1 OFF, 0 none), same size as ``frame``.

    Returns:
        uint8 (H, W, 3): ``frame // 2`` with the event pixels coloured.
    """
    out = (frame // 2).astype(np.uint8)
    out[image > 0] = ON_BGR
    out[image < 0] = OFF_BGR
    return out


def _abort(stack: contextlib.ExitStack) -> None:
    """Leave an :func:`atomic_path`/:func:`atomic_dir` held in ``stack`` as if it failed."""
    err = WriterError("aborted")
    stack.__exit__(WriterError, err, None)  # removes the partial; the error is not re-raised


class PreviewVideo:
    """Preview video writer (through :func:`nrtool.core.atomic.atomic_path`, renamed on close)."""

    def __init__(self, path: Path, fps: float, size: tuple[int, int]) -> None:
        self.path = path
        self._stack = contextlib.ExitStack()
        self.tmp = self._stack.enter_context(atomic_path(path, keep_suffix=True))
        w, h = size
        self.writer = cv2.VideoWriter(str(self.tmp), cv2.VideoWriter.fourcc(*"mp4v"), fps, (w, h))
        if not self.writer.isOpened():
            _abort(self._stack)
            msg = f"{path}: OpenCV cannot write a preview video here (mp4v)"
            raise WriterError(msg)
        self.size = size
        self.n_frames = 0

    def write(self, frame: NDArray[np.uint8], image: NDArray[np.int8]) -> None:
        """Append one uint8 (H, W, 3) BGR frame with its int8 event image drawn on it."""
        w, h = self.size
        if image.shape != (h, w):
            image = np.asarray(cv2.resize(image, (w, h), interpolation=cv2.INTER_NEAREST), np.int8)
        self.writer.write(overlay_events(frame, image))
        self.n_frames += 1

    def close(self) -> None:
        """Finish the video: check it is complete, then rename it to its path.

        Raises:
            WriterError: the video is incomplete (a full disk) or cannot be renamed.
        """
        self.writer.release()
        try:
            check_written_video(self.tmp, self.path, self.n_frames)
        except WriterError:
            _abort(self._stack)
            raise
        self._stack.close()  # fsync and rename

    def abort(self) -> None:
        """Drop the partial video (a failed run)."""
        self.writer.release()
        _abort(self._stack)


class EventImagePngs:
    """PNG event images: written into a hidden folder, moved into ``folder`` on success.

    The folder is :func:`nrtool.core.atomic.atomic_dir`'s: each image and the index
    ``timestamps.txt`` are fsynced and renamed into ``folder`` on :meth:`close`.
    """

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        # a folder this run creates is removed again if the run fails (it held nothing before)
        self._created = not folder.exists()
        self._stack = contextlib.ExitStack()
        self.tmp = self._stack.enter_context(atomic_dir(folder))
        self.index: list[str] = []

    def write(self, name: str, t_us: int, image: NDArray[np.int8]) -> None:
        """Write one int8 (H, W) event image as ``name`` (ON white, OFF black, grey none).

        Raises:
            WriterError: the PNG cannot be written.
        """
        # cv2.imwrite reports a full disk only as False, so the message names the usual cause
        if not cv2.imwrite(str(self.tmp / name), _png(image)):
            msg = f"{self.folder / name}: cannot write PNG (disk full or not writable?)"
            raise WriterError(msg)
        self.index.append(f"{t_us / 1e6:.6f} {name}\n")

    def close(self) -> None:
        """Write ``timestamps.txt`` (``seconds name`` per line) and move everything in.

        Raises:
            WriterError: the folder cannot be written.
        """
        try:
            (self.tmp / "timestamps.txt").write_text("".join(self.index))
        except OSError as err:
            self.abort()
            msg = f"{self.folder}: cannot write the event images: {err.strerror or err}"
            raise WriterError(msg) from err
        try:
            self._stack.close()  # the images, then their index, renamed into the folder
        except WriterError:
            self._remove_created()
            raise

    def abort(self) -> None:
        """Drop the partial folder, and the images folder when this run created it."""
        _abort(self._stack)
        self._remove_created()

    def _remove_created(self) -> None:
        shutil.rmtree(self.tmp, ignore_errors=True)
        if self._created:
            with contextlib.suppress(OSError):  # only if still empty: never delete user files
                self.folder.rmdir()


def _png(image: NDArray[np.int8]) -> NDArray[np.uint8]:
    out = np.full(image.shape, 128, np.uint8)
    out[image > 0] = 255
    out[image < 0] = 0
    return out


def write_side_outputs(
    images: EventImageStack,
    chunk: FrameStream,
    frames_before: int,
    pv: PreviewVideo | None,
    pngs: EventImagePngs | None,
) -> None:
    """Pass each event image of a chunk, with the frame it belongs to, to the side outputs.

    Args:
        images: the chunk's event images (each stamped with its current frame's time).
        chunk: the chunk's frames.
        frames_before: frames of earlier chunks (numbers the PNG files).
        pv: the preview video, or None.
        pngs: the PNG folder, or None.
    """
    if pv is None and pngs is None:
        return
    # Each image carries its current frame's time; find that frame in this chunk.
    pos = np.searchsorted(chunk.t, images.t, side="left")
    for k in range(len(images)):
        i = int(min(pos[k], len(chunk) - 1))
        if pv is not None:
            pv.write(np.asarray(chunk.frames[i]), images.images[k])
        if pngs is not None:
            pngs.write(f"event_{frames_before + i:06d}.png", int(images.t[k]), images.images[k])
