"""Event images, binary erosion (stage E′), resize and rate map (stage P).

Implements ``algorithms.md`` §3–§4 and the accumulation of real events into event images.

An event image is ``int8 (H, W)`` with +1 = ON, −1 = OFF, 0 = none. When a pixel (or a target cell
after resizing) holds both polarities, **ON wins** (spec §4, Flag A6), unless another
``polarity_rule`` is asked for when accumulating real events:

* ``"on_wins"`` (default): any ON event makes the pixel ON, else any OFF makes it OFF;
* ``"last"``: the polarity of the pixel's last event in the window;
* ``"net"``: the sign of (#ON − #OFF); a tie gives no event.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import NDArray

from nrtool.core.events import EventArray
from nrtool.core.frames import EventImageStack

__all__ = [
    "POLARITY_RULES",
    "RESIZE_MODES",
    "PolarityRule",
    "ResizeMode",
    "binary_erosion",
    "event_images_from_events",
    "events_to_image",
    "rate_map",
    "resize_event_image",
]

PolarityRule = Literal["on_wins", "last", "net"]
ResizeMode = Literal["max", "nearest", "linear_label"]
POLARITY_RULES: tuple[str, ...] = ("on_wins", "last", "net")
RESIZE_MODES: tuple[str, ...] = ("max", "nearest", "linear_label")


def _accumulate(
    flat: NDArray[np.int64], p: NDArray[np.uint8], size: int, rule: str
) -> NDArray[np.int8]:
    """Reduce events at linear indices ``flat`` (time-ordered) into ``size`` int8 labels."""
    if rule == "on_wins":
        on = np.bincount(flat[p == 1], minlength=size) > 0
        off = np.bincount(flat[p == 0], minlength=size) > 0
        out = np.where(on, 1, np.where(off, -1, 0))
    elif rule == "net":
        w = p.astype(np.float64) * 2.0 - 1.0
        out = np.sign(np.bincount(flat, weights=w, minlength=size))
    elif rule == "last":
        out = np.zeros(size, np.int8)
        # np.unique on the reversed stream gives each index's last occurrence in time order.
        uniq, first_rev = np.unique(flat[::-1], return_index=True)
        last = len(flat) - 1 - first_rev
        out[uniq] = np.where(p[last] == 1, 1, -1)
    else:
        msg = f"polarity_rule must be one of {POLARITY_RULES}, got {rule!r}"
        raise ValueError(msg)
    return np.asarray(out, dtype=np.int8)


def events_to_image(events: EventArray, rule: PolarityRule = "on_wins") -> NDArray[np.int8]:
    """Accumulate all ``events`` into one event image.

    Args:
        events: the events of one window.
        rule: how a pixel with several events gets its label (module docstring).

    Returns:
        int8, shape (height, width) of ``events.sensor``.
    """
    h, w = events.sensor.shape
    flat = events.y.astype(np.int64) * w + events.x.astype(np.int64)
    return _accumulate(flat, events.p, h * w, rule).reshape(h, w)


def event_images_from_events(
    events: EventArray,
    edges_us: NDArray[np.int64],
    rule: PolarityRule = "on_wins",
) -> EventImageStack:
    """Bin events into consecutive windows ``[edges[k], edges[k+1])``, one image per window.

    Vectorised over all windows at once (one ``bincount``), so the cost is O(events + pixels·bins).

    Args:
        events: time-ordered events.
        edges_us: int64 µs, shape (n+1,), increasing window edges.
        rule: polarity rule per pixel and window.

    Returns:
        n images; image k is stamped with ``edges_us[k+1]`` (its window's end, like an emulated
        image is stamped with its current frame).
    """
    edges = np.asarray(edges_us, dtype=np.int64)
    if edges.ndim != 1 or len(edges) < 2 or bool(np.any(np.diff(edges) <= 0)):
        msg = "edges_us must be 1-D, increasing, with at least two entries"
        raise ValueError(msg)
    h, w = events.sensor.shape
    n = len(edges) - 1
    lo = int(np.searchsorted(events.t, edges[0], side="left"))
    hi = int(np.searchsorted(events.t, edges[-1], side="left"))
    t = events.t[lo:hi]
    b = np.searchsorted(edges, t, side="right") - 1
    flat = b * (h * w) + events.y[lo:hi].astype(np.int64) * w + events.x[lo:hi].astype(np.int64)
    images = _accumulate(flat, events.p[lo:hi], n * h * w, rule).reshape(n, h, w)
    return EventImageStack(images, edges[1:].copy())


def binary_erosion(image: NDArray[np.int8], size: int) -> NDArray[np.int8]:
    """Binary-erosion filter of stage E′ (``algorithms.md`` §3).

    SciPy ``binary_erosion`` semantics on the mask ``image != 0``: a square all-ones structure of
    side ``size`` whose centre is at index ``size // 2``, one iteration, ``border_value = 0``; the
    polarity label is kept where the eroded mask is true. For ``size = 2`` a pixel survives iff it
    and its upper, left and upper-left neighbours are all events (row 0 and column 0 are always
    cleared). ``size <= 1`` returns the image unchanged.

    Args:
        image: int8 event image, shape (H, W).
        size: structure side ``s_BE`` in pixels.

    Returns:
        int8, shape (H, W), a new array.
    """
    img = np.asarray(image)
    if size <= 1:
        return img.astype(np.int8, copy=True)
    import cv2

    mask = (img != 0).astype(np.uint8)
    c = size // 2
    kernel = np.ones((size, size), np.uint8)
    # OpenCV's erode: dst(y, x) = min over the kernel of src(y + i − anchor, x + j − anchor);
    # anchor (c, c) and a zero constant border reproduce SciPy's centre and border_value = 0.
    eroded = cv2.erode(mask, kernel, anchor=(c, c), borderType=cv2.BORDER_CONSTANT, borderValue=0)
    return np.where(eroded > 0, img, 0).astype(np.int8)


def resize_event_image(
    image: NDArray[np.int8], out_hw: tuple[int, int], mode: ResizeMode | str = "max"
) -> NDArray[np.int8]:
    """Resize an event image to the SNN input size (``algorithms.md`` §4, Flag A6).

    Modes:
        ``max`` (default): OR-pooling per target cell, separately per polarity (area resampling of
        each binary mask, then ``> 0``; exact for integer factors); ON wins where both occur.
        ``nearest``: nearest-neighbour subsampling (source index ``floor(i · in / out)``).
        ``linear_label``: bilinear interpolation of the label image, then rounding (what a naive
        ``cv2.resize`` of the label image does).

    Args:
        image: int8, shape (H, W).
        out_hw: target ``(rows, cols)``, e.g. (120, 160).
        mode: one of :data:`RESIZE_MODES`.

    Returns:
        int8, shape ``out_hw``.
    """
    img: NDArray[np.int8] = np.asarray(image, dtype=np.int8)
    oh, ow = int(out_hw[0]), int(out_hw[1])
    if img.shape == (oh, ow):
        return img.astype(np.int8, copy=True)
    if mode == "nearest":
        rows = (np.arange(oh) * img.shape[0]) // oh
        cols = (np.arange(ow) * img.shape[1]) // ow
        picked: NDArray[np.int8] = img[rows[:, None], cols[None, :]]
        return picked.astype(np.int8)
    import cv2

    if mode == "max":
        on = cv2.resize((img > 0).astype(np.float32), (ow, oh), interpolation=cv2.INTER_AREA)
        off = cv2.resize((img < 0).astype(np.float32), (ow, oh), interpolation=cv2.INTER_AREA)
        return np.where(on > 0, 1, np.where(off > 0, -1, 0)).astype(np.int8)
    if mode == "linear_label":
        lin = cv2.resize(img.astype(np.float32), (ow, oh), interpolation=cv2.INTER_LINEAR)
        out: NDArray[np.int8] = np.clip(np.rint(lin), -1, 1).astype(np.int8)
        return out
    msg = f"resize mode must be one of {RESIZE_MODES}, got {mode!r}"
    raise ValueError(msg)


def rate_map(
    image: NDArray[np.int8], r_on_hz: float = 100.0, r_off_hz: float | None = None
) -> NDArray[np.float32]:
    """Assign Poisson rates to an event image (stage P).

    Args:
        image: int8 event image, shape (H, W).
        r_on_hz: rate of ON pixels in Hz (spec default 100, Flag A7).
        r_off_hz: rate of OFF pixels in Hz; None gives ``r_on_hz / 2`` (the paper).

    Returns:
        float32 rates in Hz, shape (1, H, W).
    """
    r_off = r_on_hz / 2.0 if r_off_hz is None else r_off_hz
    img = np.asarray(image)
    # Two masked fills into zeros: the same float32 values as a nested np.where, in about a
    # third of the time (no float temporaries, no final cast). The SNN runner does not build
    # this map at all (nrtool.snn.encode.encode_images draws from the image directly).
    out = np.zeros((1, *img.shape), np.float32)
    np.copyto(out[0], np.float32(r_on_hz), where=img > 0)
    np.copyto(out[0], np.float32(r_off), where=img < 0)
    return out
