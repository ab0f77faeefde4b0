"""Frame sources: video files (OpenCV) and folders of images → BGR :class:`FrameStream` chunks.

**Video.** Frames are decoded by OpenCV (FFmpeg back end) as BGR uint8. Timestamps are the
container's presentation times (``CAP_PROP_POS_MSEC`` after each read, rounded to µs) when the
back end reports them; when it does not (zero or non-increasing values), they are ``k / fps``
from the first frame on, where fps is the container's rate. Non-integer rates (29.97 fps) are
therefore exact. ``fps=`` overrides both: timestamps become ``k / fps``.

**Image folder.** Image files (png, jpg, bmp, tif, webp) sorted in natural order
(``frame_2`` < ``frame_10``), each read with OpenCV as BGR (gray images are replicated to three
channels); all must have the same size. Timestamps come from the first timestamps file found —
``timestamps.txt``, ``images.txt``, ``timestamps.csv`` inside the folder, then ``images.txt``,
``timestamps.txt`` next to it (the Event Camera Dataset keeps ``images.txt`` beside ``images/``):

* one time in seconds per line, in the sorted image order; or
* ``t path`` (or ``t,path``) lines; the listed files, in the listed order, are the frames.

Blank lines, ``#`` comments and a non-numeric header line are skipped. Without a file (or with
``fps=``), timestamps are ``k / fps`` (default 30 fps). Seconds are rounded to int64 µs.

**esim / rpg_vid2e sequence.** A folder with no images of its own that holds ``images/`` (or
``imgs/``, rpg_vid2e's name) next to ``timestamps.txt`` (one time in seconds per frame, as
vid2e's upsampler writes it) opens from that root; the images are read from the sub-folder. A
vid2e input sequence has ``fps.txt`` (one number, frames per second) instead, which then
gives ``k / fps``.

``frames(start_us=, stop_us=)`` keeps frames with ``start_us <= t < stop_us`` (absolute µs, as
every reader) and yields chunks of at most ``chunk_size`` frames; decoding is lazy.
"""

from __future__ import annotations

import contextlib
import os
import re
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from nrtool.core.frames import FrameStream
from nrtool.core.geometry import SensorGeometry
from nrtool.errors import ReaderError, WriterError
from nrtool.io.base import Recording, StreamInfo, window_slice
from nrtool.io.sniff import esim_images_dir, sniff_image_folder, sniff_video, with_sniff

__all__ = [
    "IMAGE_SUFFIXES",
    "TIMESTAMP_FILES",
    "ImageFolderRecording",
    "VideoRecording",
    "check_written_video",
    "natural_key",
    "read_timestamps_file",
]

IMAGE_SUFFIXES = frozenset({".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp"})
#: Looked for inside the folder, in this order (then ``images.txt``/``timestamps.txt`` beside it).
TIMESTAMP_FILES = ("timestamps.txt", "images.txt", "timestamps.csv")
_DEFAULT_FPS = 30.0


def _s_to_us(seconds: float) -> int:
    return round(seconds * 1e6)


def natural_key(name: str) -> list[int | str]:
    """Sort key that orders embedded numbers numerically (``a2`` before ``a10``)."""
    return [int(tok) if tok.isdigit() else tok.lower() for tok in re.split(r"(\d+)", name)]


@with_sniff(sniff_video)
class VideoRecording(Recording):
    """A video file read with OpenCV.

    Args:
        path: the video file.
        fps: if given, timestamps are ``k / fps`` instead of the container's.

    Raises:
        ReaderError: OpenCV cannot open the file or it has no decodable frame.
    """

    format = "video"

    def __init__(self, path: str | Path, fps: float | None = None) -> None:
        super().__init__(path)
        if fps is not None and fps <= 0:
            msg = f"{self.path}: fps must be > 0, got {fps}"
            raise ReaderError(msg)
        self._fps_override = fps
        cap = self._open()
        try:
            self.width = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
            self.height = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
            self.container_fps = float(cap.get(cv2.CAP_PROP_FPS)) or 0.0
            self.frame_count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
            self.codec = int(cap.get(cv2.CAP_PROP_FOURCC))
            ok = cap.grab()
        finally:
            cap.release()
        if not ok or self.width <= 0 or self.height <= 0:
            msg = f"{self.path}: no decodable video frame"
            raise ReaderError(msg)

    @property
    def fps(self) -> float:
        """The rate used for index-based timestamps (override, container rate, or 30)."""
        if self._fps_override is not None:
            return self._fps_override
        return self.container_fps if self.container_fps > 0 else _DEFAULT_FPS

    def _open(self) -> cv2.VideoCapture:
        if not self.path.is_file():
            msg = f"{self.path}: no such file"
            raise ReaderError(msg)
        cap = cv2.VideoCapture(str(self.path))
        if not cap.isOpened():
            msg = f"{self.path}: OpenCV cannot open this video"
            raise ReaderError(msg)
        return cap

    @property
    def streams(self) -> list[StreamInfo]:
        """One ``frames`` stream (count and end time from the container, may be estimates)."""
        n = self.frame_count if self.frame_count > 0 else None
        end = _s_to_us((n - 1) / self.fps) if n else None
        return [
            StreamInfo(
                "frames",
                "frames",
                count=n,
                sensor=SensorGeometry(self.width, self.height),
                t_start_us=0,
                t_end_us=end,
                msg_type="uint8 bgr",
                extra={"fps": self.fps, "container_fps": self.container_fps},
            )
        ]

    @property
    def metadata(self) -> dict[str, object]:
        """Container figures as OpenCV reports them."""
        fourcc = "".join(chr((self.codec >> (8 * i)) & 0xFF) for i in range(4)).strip("\x00")
        return {
            "width": self.width,
            "height": self.height,
            "fps": self.container_fps,
            "frame_count": self.frame_count,
            "fourcc": fourcc,
        }

    def _timed_frames(self) -> Iterator[tuple[int, cv2.VideoCapture]]:
        """Yield ``(t_us, cap)`` per grabbed frame; the caller retrieves the frames it keeps."""
        cap = self._open()
        try:
            k = 0
            last = -1
            use_container = self._fps_override is None
            step = 1e6 / self.fps
            while cap.grab():
                t: int
                if use_container:
                    pos = cap.get(cv2.CAP_PROP_POS_MSEC)
                    t = round(pos * 1000.0)
                    if k > 0 and t <= last:
                        # The back end stopped reporting presentation times: continue by index.
                        use_container = False
                if not use_container:
                    t = round(k * step)
                    if t <= last:
                        t = last + 1
                last = t
                yield t, cap
                k += 1
        finally:
            cap.release()

    def _iter_frames(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[FrameStream]:
        buf: list[NDArray[np.uint8]] = []
        ts: list[int] = []
        for t, cap in self._timed_frames():
            if start_us is not None and t < start_us:
                continue  # grabbed, not converted: skipping is cheap
            if stop_us is not None and t >= stop_us:
                break
            ok, frame = cap.retrieve()
            if not ok or frame is None:
                msg = f"{self.path}: cannot decode the frame at {t} µs"
                raise ReaderError(msg)
            buf.append(np.asarray(frame, np.uint8))
            ts.append(t)
            if len(buf) >= chunk_size:
                yield FrameStream(np.stack(buf), np.asarray(ts, np.int64), "bgr")
                buf, ts = [], []
        if buf:
            yield FrameStream(np.stack(buf), np.asarray(ts, np.int64), "bgr")


def read_timestamps_file(path: Path) -> tuple[list[float], list[str] | None]:
    """Parse a timestamps file.

    Returns:
        ``(seconds, paths)``: the times, and the listed image paths (relative to the file's
        folder) for ``t path`` files, else None.

    Raises:
        ReaderError: a line that is neither ``t`` nor ``t path``, or mixed forms.
    """
    times: list[float] = []
    paths: list[str] = []
    first = True
    for lineno, raw in enumerate(path.read_text().splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        parts = [p for p in re.split(r"[,\s]+", line) if p]
        try:
            t = float(parts[0])
        except ValueError:
            if first:  # a CSV header such as "timestamp,filename"
                first = False
                continue
            msg = f"{path}:{lineno}: expected a time in seconds, got {parts[0]!r}"
            raise ReaderError(msg) from None
        first = False
        times.append(t)
        if len(parts) > 1:
            paths.append(parts[1])
    if paths and len(paths) != len(times):
        msg = f"{path}: some lines have an image path and some do not"
        raise ReaderError(msg)
    return times, (paths or None)


@with_sniff(sniff_image_folder)
class ImageFolderRecording(Recording):
    """A folder of image files as one frame stream.

    Args:
        path: the folder.
        fps: if given, timestamps are ``k / fps`` (any timestamps file is ignored).
        timestamps: an explicit timestamps file (see the module docstring).

    Raises:
        ReaderError: no images, a bad timestamps file, or a listed image missing.
    """

    format = "image-folder"

    def __init__(
        self, path: str | Path, fps: float | None = None, timestamps: str | Path | None = None
    ) -> None:
        super().__init__(path)
        if not self.path.is_dir():
            msg = f"{self.path}: not a directory"
            raise ReaderError(msg)
        if fps is not None and fps <= 0:
            msg = f"{self.path}: fps must be > 0, got {fps}"
            raise ReaderError(msg)
        self.timestamps_file: Path | None = None
        #: the folder the images are read from (``images/`` or ``imgs/`` of an esim root)
        self.images_dir = self.path
        files = self._list(self.path)
        if not files:
            sub = esim_images_dir(self.path)
            if sub is not None:
                self.images_dir = sub
                files = self._list(sub)
                if (
                    fps is None
                    and timestamps is None
                    and not (self.path / "timestamps.txt").is_file()
                ):
                    fps = self._read_fps(self.path / "fps.txt")
        self.fps = fps
        ts_file = Path(timestamps) if timestamps is not None else self._find_timestamps()
        times: list[float] | None = None
        if ts_file is not None and fps is None:
            times, listed = read_timestamps_file(ts_file)
            self.timestamps_file = ts_file
            if listed is not None:
                files = [self._resolve(ts_file, name) for name in listed]
            elif len(times) != len(files):
                msg = f"{ts_file}: {len(times)} timestamps for {len(files)} images in {self.path}"
                raise ReaderError(msg)
        if not files:
            msg = (
                f"{self.path}: no image files ({', '.join(sorted(IMAGE_SUFFIXES))}), nor an "
                "esim/vid2e images/ (or imgs/) folder beside timestamps.txt"
            )
            raise ReaderError(msg)
        self.files = files
        if times is None:
            step = 1e6 / (fps or _DEFAULT_FPS)
            t = np.round(np.arange(len(files)) * step).astype(np.int64)
        else:
            t = np.asarray([_s_to_us(s) for s in times], np.int64)
        if len(t) > 1 and bool(np.any(np.diff(t) < 0)):
            msg = f"{ts_file}: timestamps must be non-decreasing"
            raise ReaderError(msg)
        self.t = t
        first = self._read(files[0])
        self.height, self.width = int(first.shape[0]), int(first.shape[1])

    @staticmethod
    def _list(folder: Path) -> list[Path]:
        return sorted(
            (p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()),
            key=lambda p: natural_key(p.name),
        )

    @staticmethod
    def _read_fps(path: Path) -> float:
        """vid2e's ``fps.txt``: one positive number."""
        text = path.read_text().strip()
        try:
            fps = float(text.split()[0])
        except (ValueError, IndexError):
            fps = 0.0
        if not fps > 0:
            msg = f"{path}: expected one positive frame rate (frames per second), got {text[:40]!r}"
            raise ReaderError(msg)
        return fps

    def _find_timestamps(self) -> Path | None:
        # inside the image folder first, then beside it (ECD images.txt, esim timestamps.txt)
        for name in TIMESTAMP_FILES:
            if (self.images_dir / name).is_file():
                return self.images_dir / name
        for name in ("images.txt", "timestamps.txt"):
            if (self.images_dir.parent / name).is_file():
                return self.images_dir.parent / name
        return None

    def _resolve(self, ts_file: Path, name: str) -> Path:
        for base in (ts_file.parent, self.images_dir):
            p = base / name
            if p.is_file():
                return p
        p = self.images_dir / Path(name).name
        if p.is_file():
            return p
        msg = f"{ts_file}: listed image {name!r} not found"
        raise ReaderError(msg)

    @staticmethod
    def _read(path: Path) -> NDArray[np.uint8]:
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            msg = f"{path}: OpenCV cannot read this image"
            raise ReaderError(msg)
        return np.asarray(img, np.uint8)

    @property
    def streams(self) -> list[StreamInfo]:
        """One ``frames`` stream."""
        return [
            StreamInfo(
                "frames",
                "frames",
                count=len(self.files),
                sensor=SensorGeometry(self.width, self.height),
                t_start_us=int(self.t[0]),
                t_end_us=int(self.t[-1]),
                msg_type="uint8 bgr",
                extra={"timestamps_file": str(self.timestamps_file or "")},
            )
        ]

    def _iter_frames(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[FrameStream]:
        sl = window_slice(self.t, start_us, stop_us)
        for a in range(sl.start, sl.stop, chunk_size):
            b = min(a + chunk_size, sl.stop)
            imgs = []
            for p in self.files[a:b]:
                img = self._read(p)
                if img.shape[:2] != (self.height, self.width):
                    msg = (
                        f"{p}: image size {img.shape[1]}x{img.shape[0]} differs from the "
                        f"folder's {self.width}x{self.height}"
                    )
                    raise ReaderError(msg)
                imgs.append(img)
            yield FrameStream(np.stack(imgs), self.t[a:b].copy(), "bgr")


def check_written_video(tmp: Path, dest: Path, n_frames: int) -> None:
    """Check a video that ``cv2.VideoWriter`` has just released, before it is renamed to ``dest``.

    OpenCV's writer reports no error at all when the disk fills up: it leaves a truncated file
    without its index. Reopening it and reading its frame count is the only way to know.

    Args:
        tmp: the released temporary file.
        dest: the final name (for the message).
        n_frames: frames written.

    Raises:
        WriterError: the file does not open or holds fewer frames (the partial is removed).
    """
    cap = cv2.VideoCapture(str(tmp))
    try:
        count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) if cap.isOpened() else -1
    finally:
        cap.release()
    if count < n_frames:
        tmp.unlink(missing_ok=True)
        free = ""
        with contextlib.suppress(OSError):
            st = os.statvfs(dest.parent)
            free = f"; {st.f_bavail * st.f_frsize:,} bytes free there"
        got = "does not open" if count < 0 else f"holds {count} of {n_frames} frames"
        msg = f"{dest}: cannot write the video: the finished file {got} (disk full?{free})"
        raise WriterError(msg)
