"""Event-image agreement metrics: emulated vs real events, and method vs method (numpy only).

The functions take per-pixel **images** of equal shape, one ``(H, W)`` or a stack
``(n, H, W)`` (a stack is treated as one long image, which gives the totals over all
intervals): the **net polarity** ``#ON − #OFF`` of each pixel (an event image's ±1/0 labels are
the one-event-per-pixel case) and the **event count** ``#ON + #OFF``. Notation: ``E`` emulated,
``R`` reference (real), ``A(X) = {count(X) > 0}`` the active-pixel mask.

* :func:`polarity_correlation` — Pearson correlation of the per-pixel net polarity;
* :func:`mask_overlap` — IoU ``|A(E) ∩ A(R)| / |A(E) ∪ A(R)|``, precision ``|A(E) ∩ A(R)| /
  |A(E)|`` and recall ``|A(E) ∩ A(R)| / |A(R)|`` (any non-zero value is active);
* :func:`polarity_agreement` — on pixels active in both, the fraction whose net polarities have
  the same sign (a balanced pixel, net 0, only agrees with another balanced one);
* :func:`pool_sum` — block sums to a coarser grid, which tolerates sub-pixel misalignment
  between a real sensor and the frames it is compared with (a block is active when any of its
  pixels is: OR-pooling of the masks, ``algorithms.md`` §4);
* :func:`activity` — event count, ON fraction, rate and active-pixel fraction.

A ratio whose denominator is zero (no active pixel, a constant image) is undefined and returned
as ``nan`` — never as a made-up 0 or 1; JSON writers turn it into ``null``.

:data:`EVENT_METRICS` registers the pairwise image metrics by name. They do not join the
trajectory :data:`nrtool.metrics.METRICS` registry, whose functions take a trajectory.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nrtool.core.registry import Registry

__all__ = [
    "EVENT_METRICS",
    "activity",
    "agreement",
    "count_ratio",
    "iou",
    "mask_overlap",
    "pairwise_matrix",
    "polarity_agreement",
    "polarity_correlation",
    "pool_labels",
    "pool_sum",
    "precision",
    "recall",
]


def _pair(a: ArrayLike, b: ArrayLike) -> tuple[NDArray[Any], NDArray[Any]]:
    x = np.asarray(a)
    y = np.asarray(b)
    if x.shape != y.shape:
        msg = f"images must have equal shapes, got {x.shape} and {y.shape}"
        raise ValueError(msg)
    return x.reshape(-1), y.reshape(-1)


def _ratio(num: float, den: float) -> float:
    return float(num) / float(den) if den else math.nan


def polarity_correlation(emulated: ArrayLike, reference: ArrayLike) -> float:
    """Pearson correlation of the per-pixel net polarity of two images (or stacks).

    Args:
        emulated: net polarity (int, or int8 ±1/0 labels), shape (H, W) or (n, H, W).
        reference: net polarity, same shape.

    Returns:
        r in [−1, 1]; ``nan`` when either image is constant (e.g. no events).
    """
    x, y = _pair(emulated, reference)
    n = x.size
    if n == 0:
        return math.nan
    if np.issubdtype(x.dtype, np.integer) and np.issubdtype(y.dtype, np.integer):
        # Exact integer moments (Python ints do not overflow), then one float division.
        xi, yi = x.astype(np.int64), y.astype(np.int64)
        sx, sy = int(xi.sum()), int(yi.sum())
        sxx, syy, sxy = int(np.dot(xi, xi)), int(np.dot(yi, yi)), int(np.dot(xi, yi))
        vx, vy = n * sxx - sx * sx, n * syy - sy * sy
        if vx <= 0 or vy <= 0:
            return math.nan
        r = (n * sxy - sx * sy) / math.sqrt(float(vx) * float(vy))
    else:
        xf, yf = x.astype(np.float64), y.astype(np.float64)
        xc, yc = xf - xf.mean(), yf - yf.mean()
        den = math.sqrt(float(np.dot(xc, xc)) * float(np.dot(yc, yc)))
        if den == 0.0:
            return math.nan
        r = float(np.dot(xc, yc)) / den
    return float(min(1.0, max(-1.0, r)))


def mask_overlap(emulated: ArrayLike, reference: ArrayLike) -> dict[str, float]:
    """IoU, precision and recall of the active-pixel masks (non-zero pixels are active).

    Args:
        emulated: event counts (or labels), shape (H, W) or (n, H, W).
        reference: event counts (or labels), same shape.

    Returns:
        ``{"iou", "precision", "recall", "n_both", "n_emulated", "n_reference"}``; a ratio with
        a zero denominator is ``nan``.
    """
    x, y = _pair(emulated, reference)
    ax, ay = x != 0, y != 0
    both = int(np.count_nonzero(ax & ay))
    ne, nr = int(np.count_nonzero(ax)), int(np.count_nonzero(ay))
    union = ne + nr - both
    return {
        "iou": _ratio(both, union),
        "precision": _ratio(both, ne),
        "recall": _ratio(both, nr),
        "n_both": float(both),
        "n_emulated": float(ne),
        "n_reference": float(nr),
    }


def iou(emulated: ArrayLike, reference: ArrayLike) -> float:
    """Intersection over union of the active masks (``nan`` when both are empty)."""
    return mask_overlap(emulated, reference)["iou"]


def precision(emulated: ArrayLike, reference: ArrayLike) -> float:
    """Fraction of emulated active pixels that are active in the reference."""
    return mask_overlap(emulated, reference)["precision"]


def recall(emulated: ArrayLike, reference: ArrayLike) -> float:
    """Fraction of reference active pixels that are active in the emulation."""
    return mask_overlap(emulated, reference)["recall"]


def polarity_agreement(
    emulated: ArrayLike,
    reference: ArrayLike,
    emulated_count: ArrayLike | None = None,
    reference_count: ArrayLike | None = None,
) -> float:
    """Fraction of pixels active in both images whose net polarities have the same sign.

    Args:
        emulated: net polarity, shape (H, W) or (n, H, W).
        reference: net polarity, same shape.
        emulated_count: event counts of ``emulated`` (active = count > 0); None: net ≠ 0.
        reference_count: event counts of ``reference``; None: net ≠ 0.

    Returns:
        value in [0, 1]; ``nan`` when no pixel is active in both.
    """
    x, y = _pair(emulated, reference)
    ax = x != 0 if emulated_count is None else _pair(emulated_count, emulated)[0] != 0
    ay = y != 0 if reference_count is None else _pair(reference_count, reference)[0] != 0
    both = ax & ay
    n = int(np.count_nonzero(both))
    same = both & (np.sign(x) == np.sign(y))
    return _ratio(int(np.count_nonzero(same)), n)


def count_ratio(n_emulated: float, n_reference: float) -> float:
    """Event-count ratio emulated / real (``nan`` when the reference has no events)."""
    return _ratio(n_emulated, n_reference)


def agreement(
    emulated_net: ArrayLike,
    reference_net: ArrayLike,
    emulated_count: ArrayLike | None = None,
    reference_count: ArrayLike | None = None,
) -> dict[str, float]:
    """Every image metric of an emulated image (stack) against a reference one.

    Args:
        emulated_net: net polarity, shape (H, W) or (n, H, W).
        reference_net: net polarity, same shape.
        emulated_count: event counts (None: the net polarity's non-zero pixels are active).
        reference_count: event counts of the reference (same rule).

    Returns:
        ``{"corr", "iou", "precision", "recall", "polarity_agreement"}``.
    """
    ec = emulated_net if emulated_count is None else emulated_count
    rc = reference_net if reference_count is None else reference_count
    ov = mask_overlap(ec, rc)
    return {
        "corr": polarity_correlation(emulated_net, reference_net),
        "iou": ov["iou"],
        "precision": ov["precision"],
        "recall": ov["recall"],
        "polarity_agreement": polarity_agreement(emulated_net, reference_net, ec, rc),
    }


def pool_sum(images: ArrayLike, factor: int) -> NDArray[np.int64]:
    """Sum images over ``factor`` × ``factor`` blocks (edges zero-padded).

    Applied to net polarities and event counts alike: a block's net polarity is the sum of its
    pixels', and it is active when any of its pixels is.

    Args:
        images: integer, shape (H, W) or (n, H, W).
        factor: block side in pixels (1 returns an int64 copy).

    Returns:
        int64, shape (⌈H/f⌉, ⌈W/f⌉) or (n, ⌈H/f⌉, ⌈W/f⌉).
    """
    img = np.asarray(images).astype(np.int64)
    if factor < 1:
        msg = f"pool factor must be >= 1, got {factor}"
        raise ValueError(msg)
    if factor == 1:
        return img
    single = img.ndim == 2
    stack = img[None] if single else img
    n, h, w = stack.shape
    oh, ow = -(-h // factor), -(-w // factor)
    padded = np.zeros((n, oh * factor, ow * factor), np.int64)
    padded[:, :h, :w] = stack
    out: NDArray[np.int64] = padded.reshape(n, oh, factor, ow, factor).sum(axis=(2, 4))
    return out[0] if single else out


def pool_labels(images: ArrayLike, factor: int) -> NDArray[np.int8]:
    """OR-pool event images by ``factor`` × ``factor`` blocks (ON wins; edges zero-padded).

    Args:
        images: int8 labels, shape (H, W) or (n, H, W).
        factor: block side in pixels (1 returns a copy).

    Returns:
        int8, shape (⌈H/f⌉, ⌈W/f⌉) or (n, ⌈H/f⌉, ⌈W/f⌉).
    """
    img = np.asarray(images, dtype=np.int8)
    on = pool_sum(img > 0, factor) > 0
    off = pool_sum(img < 0, factor) > 0
    return np.where(on, 1, np.where(off, -1, 0)).astype(np.int8)


def activity(
    n_on: int, n_off: int, duration_s: float, image: ArrayLike | None = None
) -> dict[str, float]:
    """Activity statistics of one interval (or of a whole run).

    Args:
        n_on: ON events.
        n_off: OFF events.
        duration_s: time spanned, seconds.
        image: optional int8 event image(s) of the same events, for the active-pixel fraction.

    Returns:
        ``{"n_events", "n_on", "n_off", "on_fraction", "events_per_s", "active_fraction"}``
        (``active_fraction`` only with ``image``).
    """
    n = int(n_on) + int(n_off)
    out = {
        "n_events": float(n),
        "n_on": float(n_on),
        "n_off": float(n_off),
        "on_fraction": _ratio(n_on, n),
        "events_per_s": _ratio(n, duration_s) if duration_s > 0 else math.nan,
    }
    if image is not None:
        img = np.asarray(image)
        out["active_fraction"] = _ratio(int(np.count_nonzero(img)), img.size)
    return out


def pairwise_matrix(
    images: Mapping[str, NDArray[Any]],
    metric: Callable[[ArrayLike, ArrayLike], float],
) -> tuple[list[str], NDArray[np.float64]]:
    """Symmetric matrix of ``metric`` between every pair of named event-image stacks.

    Returns:
        ``(names, m)`` with float64 ``m`` of shape (k, k); ``m[i, i]`` compares a stack with
        itself.
    """
    names = list(images)
    k = len(names)
    m = np.full((k, k), np.nan)
    for i in range(k):
        for j in range(i, k):
            m[i, j] = m[j, i] = metric(images[names[i]], images[names[j]])
    return names, m


#: Pairwise event-image metrics by name: ``fn(emulated, reference) -> float``.
EVENT_METRICS: Registry[Callable[[Any, Any], float]] = Registry(
    "event metric", group="nrtool.event_metrics"
)
EVENT_METRICS.add("corr", polarity_correlation)
EVENT_METRICS.add("iou", iou)
EVENT_METRICS.add("precision", precision)
EVENT_METRICS.add("recall", recall)
EVENT_METRICS.add("polarity_agreement", polarity_agreement)
