"""D435-like wrist camera rendered with TinyRenderer (``simulation.md`` §1.5, §4.2, §5).

Colour sensor of ``realsense2_description``'s D435: HFOV 69.4°, 4:3 (VFOV 54.9°), 30 Hz,
clip 0.1–100 m, Gaussian noise σ = 0.007 on a 0–1 scale. nrtool renders directly at 160×120 by
default (the SNN input size; configurable). Mount: the optical centre sits on tool +y
``mount_height`` = 72.5 mm above the tool axis and ``forward_offset`` ahead of the tool frame,
looking along tool +z (the approach axis) with image-up = tool +y; the URDF's camera box is at
the default position. Output frames are **BGR uint8** (``algorithms.md`` §0) with int64 µs
timestamps (trial time), collected into :class:`~nrtool.core.frames.FrameStream`.

Record the renderer, resolution and shadow setting with any result (§5): they change the event
statistics.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from nrtool.core.config import StageConfig
from nrtool.core.frames import FrameStream
from nrtool.sim._pybullet import pb
from nrtool.sim.scenes import Lighting

__all__ = ["CameraConfig", "WristCamera", "frames_to_stream"]


class CameraConfig(StageConfig):
    """Wrist-camera settings."""

    width: int = Field(160, ge=8, le=1920)
    height: int = Field(120, ge=6, le=1440)
    hfov_deg: float = Field(69.4, gt=1, lt=179, description="horizontal field of view [deg]")
    rate_hz: float = Field(30.0, gt=0, description="frame rate [Hz]")
    near: float = Field(0.1, gt=0, description="near clip plane [m]")
    far: float = Field(100.0, gt=0, description="far clip plane [m]")
    noise_std: float = Field(0.007, ge=0, description="Gaussian pixel noise σ (0–1 scale)")
    shadow: bool = Field(False, description="TinyRenderer shadows (≈2× cost)")
    mount_height: float = Field(0.0725, description="optical centre above the tool axis [m]")
    forward_offset: float = Field(0.0125, description="optical centre ahead of the tool [m]")

    @property
    def vfov_deg(self) -> float:
        """Vertical field of view for square pixels [deg]."""
        t = math.tan(math.radians(self.hfov_deg) / 2) * self.height / self.width
        return math.degrees(2 * math.atan(t))


class WristCamera:
    """Renders the wrist camera view of a robot tool pose.

    Args:
        cid: pybullet client id.
        config: camera settings.
        lighting: scene lighting.
        rng: generator of the pixel noise (unused when ``noise_std = 0``).
    """

    def __init__(
        self,
        cid: int,
        config: CameraConfig,
        lighting: Lighting,
        rng: np.random.Generator,
    ) -> None:
        self.cid = cid
        self.config = config
        self.lighting = lighting
        self.rng = rng
        c = config
        self._proj = pb.computeProjectionMatrixFOV(
            fov=c.vfov_deg, aspect=c.width / c.height, nearVal=c.near, farVal=c.far,
            physicsClientId=cid,
        )  # fmt: skip

    def eye(
        self, tool_pos: NDArray[np.float64], tool_rot: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Optical centre in the world, float64 (3,) [m]."""
        c = self.config
        out: NDArray[np.float64] = tool_pos + tool_rot @ np.array(
            [0.0, c.mount_height, c.forward_offset]
        )
        return out

    def render(
        self,
        tool_pos: NDArray[np.float64],
        tool_rot: NDArray[np.float64],
        rng: np.random.Generator | None = None,
    ) -> NDArray[np.uint8]:
        """Render one frame.

        Args:
            tool_pos: float64 (3,), tool position [m].
            tool_rot: float64 (3, 3), tool rotation (column 2 = approach, column 1 = up).
            rng: generator of this frame's pixel noise (default: the camera's own stream).

        Returns:
            uint8 (H, W, 3) BGR image.
        """
        c = self.config
        eye = self.eye(tool_pos, tool_rot)
        fwd = tool_rot[:, 2]
        up = tool_rot[:, 1]
        view = pb.computeViewMatrix(
            eye.tolist(), (eye + fwd).tolist(), up.tolist(), physicsClientId=self.cid
        )
        li = self.lighting
        _, _, rgba, _, _ = pb.getCameraImage(
            c.width, c.height, view, self._proj,
            shadow=int(c.shadow),
            lightDirection=list(li.direction), lightColor=list(li.color),
            lightAmbientCoeff=li.ambient, lightDiffuseCoeff=li.diffuse,
            lightSpecularCoeff=li.specular,
            renderer=pb.ER_TINY_RENDERER, flags=pb.ER_NO_SEGMENTATION_MASK,
            physicsClientId=self.cid,
        )  # fmt: skip
        img = np.asarray(rgba, dtype=np.uint8).reshape(c.height, c.width, 4)
        bgr = np.ascontiguousarray(img[..., 2::-1])
        if c.noise_std > 0:
            gen = self.rng if rng is None else rng
            noise = gen.normal(0.0, c.noise_std * 255.0, size=bgr.shape)
            bgr = np.clip(np.rint(bgr + noise), 0, 255).astype(np.uint8)
        return bgr


def frames_to_stream(frames: list[NDArray[np.uint8]], t_us: list[int]) -> FrameStream:
    """Stack BGR frames (each uint8 (H, W, 3)) with int64 µs times into a FrameStream."""
    if not frames:
        return FrameStream(np.zeros((0, 1, 1, 3), np.uint8), np.zeros(0, np.int64), "bgr")
    return FrameStream(np.stack(frames), np.asarray(t_us, dtype=np.int64), "bgr")
