"""Procedural stimuli for tests and the bundled demo data (seeded, BGR ``uint8``).

* :func:`moving_bar` — a bright bar sweeping across a dark background (edges → ON/OFF pairs);
* :func:`looming_box` — a textured box growing over a textured background, like an obstacle
  approaching the wrist camera (an expanding ring of ON/OFF events);
* :func:`brightness_steps` — a static scene whose global brightness follows a list of levels;
* :func:`write_video` — write a :class:`~nrtool.core.frames.FrameStream` to MP4 (temp name, then
  rename).

Regenerate the bundled clip with ``python -m nrtool.synthetic datasets/synthetic`` (writes
``looming_box.mp4`` and prints its size and sha256 for ``datasets/manifest.toml``).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from nrtool.core.atomic import atomic_path
from nrtool.core.frames import FrameStream
from nrtool.core.hashing import sha256_file
from nrtool.core.seeding import make_rng
from nrtool.errors import WriterError

__all__ = [
    "LOOMING_BOX_DEMO",
    "brightness_steps",
    "frame_times_us",
    "looming_box",
    "main",
    "moving_bar",
    "write_video",
]

#: Parameters of the bundled ``datasets/synthetic/looming_box.mp4``.
LOOMING_BOX_DEMO = {"width": 320, "height": 240, "n_frames": 60, "fps": 30.0, "seed": 0}


def frame_times_us(n_frames: int, fps: float, t0_us: int = 0) -> NDArray[np.int64]:
    """Return ``t0 + round(k · 1e6 / fps)`` for k = 0 … n−1, int64 µs, shape (n,)."""
    if fps <= 0:
        msg = f"fps must be > 0, got {fps}"
        raise ValueError(msg)
    return (t0_us + np.round(np.arange(n_frames) * (1e6 / fps))).astype(np.int64)


def moving_bar(
    width: int = 160,
    height: int = 120,
    n_frames: int = 30,
    fps: float = 30.0,
    *,
    bar_width: int = 10,
    speed_px: float = 4.0,
    foreground: Sequence[int] = (230, 230, 230),
    background: Sequence[int] = (20, 20, 20),
) -> FrameStream:
    """A vertical bar moving right by ``speed_px`` pixels per frame.

    Returns:
        BGR frames uint8 (n_frames, height, width, 3) with times ``k/fps`` in µs.
    """
    frames = np.empty((n_frames, height, width, 3), np.uint8)
    frames[:] = np.asarray(background, np.uint8)
    cols = np.arange(width)
    for k in range(n_frames):
        x0 = round(k * speed_px)
        on = (cols >= x0) & (cols < x0 + bar_width)
        frames[k][:, on] = np.asarray(foreground, np.uint8)
    return FrameStream(frames, frame_times_us(n_frames, fps), "bgr")


def _checker(u: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.bool_]:
    parity = (np.floor(u).astype(np.int64) + np.floor(v).astype(np.int64)) % 2
    return np.asarray(parity == 0, dtype=bool)


def looming_box(
    width: int = 320,
    height: int = 240,
    n_frames: int = 60,
    fps: float = 30.0,
    *,
    seed: int = 0,
    start_frac: float = 0.08,
    end_frac: float = 0.45,
    cells: int = 4,
    noise_std: float = 0.0,
) -> FrameStream:
    """A checker-textured box growing (exponentially, as under approach) over a background.

    The box's half-height goes from ``start_frac`` to ``end_frac`` of the frame height; its
    texture (``cells`` × ``cells`` checker with seeded tints) scales with it, so the whole box
    expands. The background is a soft gradient with a coarse seeded low-contrast pattern. With
    ``noise_std > 0`` seeded Gaussian sensor noise (grey levels) is added to every frame.

    Returns:
        BGR frames uint8 (n_frames, height, width, 3) with times ``k/fps`` in µs.
    """
    rng = make_rng(seed)
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float64)
    grad = 60.0 + 50.0 * xx / max(width - 1, 1)
    coarse = rng.uniform(-12.0, 12.0, (6, 8))
    ci = np.minimum((yy * 6 / height).astype(int), 5)
    cj = np.minimum((xx * 8 / width).astype(int), 7)
    bg_gray = grad + coarse[ci, cj]
    tint = np.asarray([1.0, 0.95, 0.9])  # B, G, R: a slightly warm background
    background = bg_gray[..., None] * tint
    light = np.asarray([215.0, 225.0, 235.0]) + rng.uniform(-10, 10, 3)
    dark = np.asarray([25.0, 30.0, 40.0]) + rng.uniform(-8, 8, 3)
    cx0, cy0 = width * 0.5, height * 0.5
    drift = rng.uniform(-0.04, 0.04, 2) * np.asarray([width, height])
    frames = np.empty((n_frames, height, width, 3), np.uint8)
    for k in range(n_frames):
        a = k / max(n_frames - 1, 1)
        half = height * start_frac * (end_frac / start_frac) ** a
        cx, cy = cx0 + drift[0] * a, cy0 + drift[1] * a
        u = (xx - cx) / half  # −1 … 1 inside the box
        v = (yy - cy) / half
        inside = (np.abs(u) <= 1.0) & (np.abs(v) <= 1.0)
        tex = _checker((u + 1.0) * cells / 2.0, (v + 1.0) * cells / 2.0)
        box = np.where(tex[..., None], light, dark)
        img = np.where(inside[..., None], box, background)
        if noise_std > 0:
            img = img + rng.normal(0.0, noise_std, img.shape)
        frames[k] = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    return FrameStream(frames, frame_times_us(n_frames, fps), "bgr")


def brightness_steps(
    levels: Sequence[int], width: int = 32, height: int = 24, fps: float = 30.0
) -> FrameStream:
    """A uniform gray scene whose level is ``levels[k]`` in frame k (0…255)."""
    lv = np.clip(np.asarray(levels, np.int64), 0, 255).astype(np.uint8)
    frames = np.broadcast_to(lv[:, None, None, None], (len(lv), height, width, 3)).copy()
    return FrameStream(frames, frame_times_us(len(lv), fps), "bgr")


def write_video(stream: FrameStream, path: str | Path, fps: float, fourcc: str = "mp4v") -> Path:
    """Write frames to a video file (MPEG-4 Part 2 by default), atomically.

    Raises:
        WriterError: OpenCV cannot open a writer for ``path``.
    """
    import cv2

    out = Path(path)
    bgr = stream.to_bgr()
    h, w = bgr.frames.shape[1:3]
    # the partial keeps the suffix: OpenCV picks the container from the extension
    with atomic_path(out, keep_suffix=True) as tmp:
        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter.fourcc(*fourcc), float(fps), (w, h))
        if not writer.isOpened():
            msg = f"{out}: OpenCV cannot write {fourcc!r} video here"
            raise WriterError(msg)
        try:
            for f in bgr.frames:
                writer.write(np.ascontiguousarray(f))
        finally:
            writer.release()
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Regenerate the bundled demo clip: ``python -m nrtool.synthetic [OUT_DIR]``."""
    args = list(sys.argv[1:] if argv is None else argv)
    out_dir = Path(args[0]) if args else Path("datasets/synthetic")
    p = LOOMING_BOX_DEMO
    stream = looming_box(
        int(p["width"]), int(p["height"]), int(p["n_frames"]), p["fps"], seed=int(p["seed"])
    )
    path = write_video(stream, out_dir / "looming_box.mp4", p["fps"])
    sys.stdout.write(f"{path}  {path.stat().st_size} bytes  sha256 {sha256_file(path)}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
