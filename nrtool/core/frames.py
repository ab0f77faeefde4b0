"""Frame containers: RGB/gray frame streams and canonical event images.

Frames are ``uint8`` with explicit channel order. The emulators expect **BGR** (the OpenCV and
cv_bridge convention, ``algorithms.md`` §0); readers of RGB sources convert with
:meth:`FrameStream.to_bgr`. Event images are the emulators' output: ``int8`` with +1 = ON,
−1 = OFF, 0 = none (the paper's ``I_e``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from nrtool.core._arrays import readonly
from nrtool.core.geometry import SensorGeometry

__all__ = ["ColorOrder", "EventImageStack", "FrameStream", "as_uint8_image"]

ColorOrder = Literal["bgr", "rgb", "gray"]


def as_uint8_image(img: NDArray[Any]) -> NDArray[np.uint8]:
    """A decoded image as contiguous uint8 gray (h, w) or BGR (h, w, 3).

    16-bit images keep their high byte (cameras store 10–12 bit data left-aligned), an alpha
    channel is dropped and a single channel squeezed, so every reader hands the pipeline the
    same two layouts.

    Args:
        img: (h, w), (h, w, 1), (h, w, 3) or (h, w, 4), uint8 or uint16.
    """
    if img.dtype == np.uint16:
        img = np.right_shift(img, 8).astype(np.uint8)
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[..., :3]
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[..., 0]
    return np.ascontiguousarray(img, dtype=np.uint8)


def _check_times(t: NDArray[Any], n: int, owner: str) -> NDArray[np.int64]:
    t = np.asarray(t)
    if t.dtype != np.int64 or t.ndim != 1 or len(t) != n:
        msg = f"{owner}.t must be int64 µs of shape ({n},), got {t.dtype.name} {t.shape}"
        raise ValueError(msg)
    if n > 1 and bool(np.any(t[1:] < t[:-1])):
        msg = f"{owner}.t must be non-decreasing"
        raise ValueError(msg)
    return readonly(t)


@dataclass(frozen=True, slots=True)
class FrameStream:
    """A block of frames with timestamps.

    Attributes:
        frames: uint8, shape (n, H, W, 3) for colour or (n, H, W) for gray.
        t: int64 µs, shape (n,), non-decreasing (the frame's timestamp).
        color: channel order of ``frames``: ``"bgr"``, ``"rgb"`` or ``"gray"``.
    """

    frames: NDArray[np.uint8]
    t: NDArray[np.int64]
    color: ColorOrder = "bgr"

    def __post_init__(self) -> None:
        f = np.asarray(self.frames)
        if f.dtype != np.uint8:
            msg = f"FrameStream.frames must be uint8, got {f.dtype.name}"
            raise TypeError(msg)
        if self.color == "gray":
            if f.ndim != 3:
                msg = f"gray FrameStream.frames must be (n, H, W), got {f.shape}"
                raise ValueError(msg)
        elif self.color in ("bgr", "rgb"):
            if f.ndim != 4 or f.shape[-1] != 3:
                msg = f"{self.color} FrameStream.frames must be (n, H, W, 3), got {f.shape}"
                raise ValueError(msg)
        else:
            msg = f"FrameStream.color must be 'bgr', 'rgb' or 'gray', got {self.color!r}"  # type: ignore[unreachable]
            raise ValueError(msg)
        object.__setattr__(self, "frames", readonly(f))
        object.__setattr__(self, "t", _check_times(self.t, f.shape[0], "FrameStream"))

    def __len__(self) -> int:
        return int(self.frames.shape[0])

    @property
    def geometry(self) -> SensorGeometry:
        """Frame size."""
        return SensorGeometry(int(self.frames.shape[2]), int(self.frames.shape[1]))

    def __getitem__(self, key: slice) -> FrameStream:
        k: object = key
        if not isinstance(k, slice):
            msg = "FrameStream supports only slices"
            raise TypeError(msg)
        return FrameStream(self.frames[key], self.t[key], self.color)

    def window(self, start_us: int | None = None, stop_us: int | None = None) -> FrameStream:
        """Return frames with ``start_us <= t < stop_us`` (zero-copy)."""
        i0 = 0 if start_us is None else int(np.searchsorted(self.t, start_us, side="left"))
        i1 = len(self) if stop_us is None else int(np.searchsorted(self.t, stop_us, side="left"))
        return self[i0 : max(i0, i1)]

    def to_bgr(self) -> FrameStream:
        """Return the stream in BGR order (gray is replicated into three channels)."""
        if self.color == "bgr":
            return self
        if self.color == "rgb":
            return FrameStream(np.ascontiguousarray(self.frames[..., ::-1]), self.t, "bgr")
        return FrameStream(np.repeat(self.frames[..., None], 3, axis=-1), self.t, "bgr")

    @staticmethod
    def concat(parts: list[FrameStream]) -> FrameStream:
        """Concatenate streams of one size and colour order."""
        if not parts:
            msg = "FrameStream.concat needs at least one part"
            raise ValueError(msg)
        return FrameStream(
            np.concatenate([q.frames for q in parts]),
            np.concatenate([q.t for q in parts]),
            parts[0].color,
        )


@dataclass(frozen=True, slots=True)
class EventImageStack:
    """Canonical event images, one per frame pair (``algorithms.md`` §0).

    Attributes:
        images: int8, shape (n, H, W), values +1 (ON), −1 (OFF), 0 (none).
        t: int64 µs, shape (n,): the timestamp of the *current* frame each image was made from.
    """

    images: NDArray[np.int8]
    t: NDArray[np.int64]

    def __post_init__(self) -> None:
        im = np.asarray(self.images)
        if im.dtype != np.int8 or im.ndim != 3:
            msg = f"EventImageStack.images must be int8 (n, H, W), got {im.dtype.name} {im.shape}"
            raise ValueError(msg)
        object.__setattr__(self, "images", readonly(im))
        object.__setattr__(self, "t", _check_times(self.t, im.shape[0], "EventImageStack"))

    def __len__(self) -> int:
        return int(self.images.shape[0])

    @property
    def geometry(self) -> SensorGeometry:
        """Image size."""
        return SensorGeometry(int(self.images.shape[2]), int(self.images.shape[1]))

    @property
    def n_on(self) -> int:
        """Total ON pixels over all images."""
        return int(np.count_nonzero(self.images > 0))

    @property
    def n_off(self) -> int:
        """Total OFF pixels over all images."""
        return int(np.count_nonzero(self.images < 0))
