"""Figures and videos of one closed-loop trial: the 3D path plot and the camera/event video.

Both are written through :mod:`nrtool.core.atomic` (temporary name keeping the suffix, then
renamed), so an interrupted write never leaves a file that looks finished.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from nrtool.core.atomic import atomic_path
from nrtool.core.frames import FrameStream
from nrtool.core.trajectory import Trajectory
from nrtool.emulate.side_outputs import overlay_events
from nrtool.errors import WriterError
from nrtool.io.video import check_written_video
from nrtool.reporting.plots import save_figure

__all__ = ["plot_trajectory", "write_trial_video"]


def plot_trajectory(
    path: Path,
    traj: Trajectory,
    reference: NDArray[np.float64] | None = None,
    baseline: Trajectory | None = None,
) -> Path:
    """Save a 3D plot of the EE path as PNG (Agg; temporary name + rename).

    Args:
        path: output PNG.
        traj: the trial.
        reference: float64 (m, 3) pre-planned path Y_ref [m], or None.
        baseline: the baseline trial of the same scenario, drawn in grey, or None.

    Raises:
        WriterError: the file cannot be written; names ``path``.
    """
    from matplotlib.figure import Figure  # heavy modules load where used (ruff TID253)

    fig = Figure(figsize=(6, 5))
    ax = fig.add_subplot(projection="3d")
    y = traj.y
    ax.plot(y[:, 0], y[:, 1], y[:, 2], color="tab:green", label="EE path")
    extra = [y]
    if baseline is not None:
        yb = baseline.y
        ax.plot(yb[:, 0], yb[:, 1], yb[:, 2], color="0.55", lw=1.0, label="baseline")
        extra.append(yb)
    if reference is not None and len(reference) > 1:
        ax.plot(reference[:, 0], reference[:, 1], reference[:, 2], "k--", lw=0.8, label="Y_ref")
    ob = traj.obstacle
    ok = np.all(np.isfinite(ob), axis=1)
    if bool(ok.any()):
        ax.plot(ob[ok, 0], ob[ok, 1], ob[ok, 2], color="tab:red", lw=1.0, label="obstacle")
        ax.scatter(*ob[ok][0], color="tab:red", s=30)
    hit = traj.overlap.any(axis=1) if traj.overlap.shape[1] else np.zeros(len(traj), bool)
    if bool(hit.any()):
        ax.scatter(y[hit, 0], y[hit, 1], y[hit, 2], color="tab:orange", s=6, label="overlap")
    ax.scatter(*traj.start, color="tab:blue", s=30, label="start")
    ax.scatter(*traj.goal, color="k", marker="x", s=40, label="goal")
    pts = np.vstack([*extra, traj.start[None], traj.goal[None], ob[ok]])
    centre = (pts.max(0) + pts.min(0)) / 2
    half = max(float((pts.max(0) - pts.min(0)).max()) / 2, 0.05)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(loc="upper left", fontsize=7)
    ax.set_title(str(traj.meta.get("trial", "")))
    return save_figure(fig, path, dpi=100)


def write_trial_video(
    path: Path,
    frames: FrameStream,
    images: Sequence[NDArray[np.int8]],
    t_us: NDArray[np.int64],
    rate_hz: float,
    scale: int = 4,
) -> Path:
    """Write the camera view with the presented events overlaid (mp4v; temp name + rename).

    Each frame shows the newest event image presented at or before it (the SNN's view), ON red
    and OFF blue, over the dimmed frame (:func:`nrtool.emulate.side_outputs.overlay_events`),
    upscaled ``scale``× with nearest-neighbour.

    Args:
        path: output ``.mp4``.
        frames: the rendered uint8 (n, H, W, 3) BGR frames and their int64 (n,) times [µs].
        images: the presented int8 (H, W) event images (+1 ON, −1 OFF), in time order.
        t_us: int64 (m,) presentation times [µs], one per image.
        rate_hz: the video's frame rate (the camera rate) [Hz].
        scale: integer upscaling factor.

    Raises:
        WriterError: OpenCV cannot write here, or the written video is incomplete (full disk).
    """
    import cv2

    n, h, w = frames.frames.shape[:3]
    size = (w * scale, h * scale)
    pt = np.asarray(t_us, np.int64)
    with atomic_path(path, keep_suffix=True) as tmp:
        wr = cv2.VideoWriter(str(tmp), cv2.VideoWriter.fourcc(*"mp4v"), float(rate_hz), size)
        if not wr.isOpened():
            msg = f"{path}: OpenCV cannot write an mp4v video here"
            raise WriterError(msg)
        try:
            for i in range(n):
                k = int(np.searchsorted(pt, frames.t[i], side="right")) - 1
                frame = np.asarray(frames.frames[i])
                img = overlay_events(frame, images[k]) if k >= 0 else (frame // 2).astype(np.uint8)
                wr.write(cv2.resize(img, size, interpolation=cv2.INTER_NEAREST))
        finally:
            wr.release()
        check_written_video(tmp, path, n)
    return path
