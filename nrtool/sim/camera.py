"""D435-like wrist camera of the pybullet scene (``simulation.md`` §1.5, §4.2, §5).

Colour sensor of ``realsense2_description``'s D435: HFOV 69.4°, 4:3 (VFOV 54.9°), 30 Hz,
clip 0.1–100 m, Gaussian noise σ = 0.007 on a 0–1 scale. nrtool renders directly at 160×120 by
default (the SNN input size; configurable). Mount: the optical centre sits on tool +y
``mount_height`` = 72.5 mm above the tool axis and ``forward_offset`` ahead of the tool frame,
looking along tool +z (the approach axis) with image-up = tool +y; the URDF's camera box is at
the default position. Output frames are **BGR uint8** (``algorithms.md`` §0) with int64 µs
timestamps (trial time), collected into :class:`~nrtool.core.frames.FrameStream`.

Record the renderer, resolution and shadow setting with any result (§5): they change the event
statistics.

Renderers (``CameraConfig.renderer``):

* ``raster`` (default) — TinyRenderer's image model drawn by nrtool's numba rasteriser
  (:mod:`nrtool.sim.raster`): the same pixels as ``tiny`` (frames identical along whole trials
  of every background but for ≈ 2·10⁻⁶ of the pixels on triangle edges,
  ``tests/unit/sim/test_raster.py``) at ≈ 8× less time per frame. It draws
  the scene's bodies (not the arm, which the wrist camera never sees) from a
  :class:`~nrtool.sim.raster.RasterScene` built after the scene.
* ``tiny`` — pybullet's TinyRenderer itself, the reference every validated parameter set and
  the lighting of :mod:`nrtool.sim.scenes` were calibrated on (it takes the light direction,
  colour and coefficients), and every result in ``reports/`` before issue 11 was made with.
* ``egl`` — pybullet's ``eglRenderer`` plugin (ER_BULLET_HARDWARE_OPENGL): the GPU where there is
  one, Mesa llvmpipe on a CPU-only machine. Its OpenGL shader ignores the light settings, so the
  images differ (brighter faces, another sky shade): the event statistics move (measured by
  ``nrtool bench trial``, ``reports/bench/NOTE.md``) and no parameter set is validated with it.
  When the plugin cannot start (no libEGL, no device), the camera falls back to ``tiny`` with one
  warning; :attr:`WristCamera.renderer` says which one rendered.

Pixel noise: ``rint(v + n)`` with ``v`` an integer and ``n ~ N(0, σ)`` equals ``v + rint(n)``, so
only the distribution of the rounded noise matters; it is drawn from a 2¹⁶-entry inverse-CDF
table of that discrete distribution (each level's probability exact to 2⁻¹⁶, levels beyond
±⌈4.3σ⌉ dropped: their total mass is < 2·10⁻⁵), indexed by uniform uint16 taken four at a time
from the generator's raw 64-bit output, and added with the RGB → BGR flip and the clip in one
compiled pass: ≈ 1 ms instead of ≈ 8 ms per 320×240 frame for float64 normals (the table is
built once per σ).

Tone curve: ``contrast`` g ≠ 1 maps every rendered value through ``128 + g·(v − 128)``
(:func:`tone_table`, a 256-entry lookup inside the same pass) before the noise; g = 1 (default)
leaves the frames bit-identical to before the option existed.
"""

from __future__ import annotations

import contextlib
import functools
import importlib.util
import math
import warnings
from typing import Literal

import numba
import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from nrtool.core.config import StageConfig
from nrtool.core.frames import FrameStream
from nrtool.errors import SimError
from nrtool.sim._pybullet import pb, quiet_stdio
from nrtool.sim.raster import RasterScene
from nrtool.sim.scenes import Lighting

__all__ = [
    "RENDERERS",
    "CameraConfig",
    "WristCamera",
    "frames_to_stream",
    "rounded_noise_table",
    "start_renderer",
    "tone_table",
]

Renderer = Literal["raster", "tiny", "egl"]
#: renderer names → pybullet renderer flags (``raster`` does not call pybullet to draw)
RENDERERS: dict[str, int] = {
    "raster": -1,
    "tiny": int(pb.ER_TINY_RENDERER),
    "egl": int(pb.ER_BULLET_HARDWARE_OPENGL),
}


class CameraConfig(StageConfig):
    """Wrist-camera settings."""

    width: int = Field(160, ge=8, le=1920)
    height: int = Field(120, ge=6, le=1440)
    hfov_deg: float = Field(69.4, gt=1, lt=179, description="horizontal field of view [deg]")
    rate_hz: float = Field(30.0, gt=0, description="frame rate [Hz]")
    near: float = Field(0.1, gt=0, description="near clip plane [m]")
    far: float = Field(100.0, gt=0, description="far clip plane [m]")
    noise_std: float = Field(0.007, ge=0, description="Gaussian pixel noise σ (0–1 scale)")
    contrast: float = Field(
        1.0, gt=0, le=10, allow_inf_nan=False,
        description="tone-curve gain about mid-grey: v → 128 + g·(v − 128), before the noise",
    )  # fmt: skip
    shadow: bool = Field(False, description="TinyRenderer shadows (≈2× cost)")
    renderer: Renderer = Field(
        "raster",
        description="raster (TinyRenderer's images, numba), tiny (TinyRenderer) or egl (plugin)",
    )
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
        renderer: what :func:`start_renderer` returned for this client; None starts
            ``config.renderer`` now, which for ``egl`` only sees bodies created afterwards.
        raster: the scene for the ``raster`` renderer (required by it, ignored otherwise).

    Raises:
        SimError: ``raster`` without a ``raster`` scene.
    """

    def __init__(
        self,
        cid: int,
        config: CameraConfig,
        lighting: Lighting,
        rng: np.random.Generator,
        renderer: str | None = None,
        raster: RasterScene | None = None,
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
        #: the renderer that renders (``egl`` falls back to ``tiny`` when its plugin fails)
        self.renderer: str = start_renderer(cid, c.renderer) if renderer is None else renderer
        self._flag = RENDERERS[self.renderer]
        if self.renderer == "raster" and raster is None:
            msg = "camera.renderer = raster needs the scene (WristCamera(..., raster=RasterScene))"
            raise SimError(msg)
        if self.renderer == "raster" and c.shadow:
            msg = "camera.shadow = true needs camera.renderer = tiny (raster draws no shadows)"
            raise SimError(msg)
        self._raster = raster
        self._noise = rounded_noise_table(c.noise_std * 255.0) if c.noise_std > 0 else None
        self._tone = tone_table(c.contrast)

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
        if self._raster is not None:
            light = (li.direction, li.color, li.ambient, li.diffuse, li.specular)
            img = self._raster.render(c.width, c.height, view, self._proj, light)
        else:
            # the EGL plugin prints its GL vendor on stdout at every image
            with quiet_stdio() if self.renderer == "egl" else contextlib.nullcontext():
                _, _, rgba, _, _ = pb.getCameraImage(
                    c.width, c.height, view, self._proj,
                    shadow=int(c.shadow),
                    lightDirection=list(li.direction), lightColor=list(li.color),
                    lightAmbientCoeff=li.ambient, lightDiffuseCoeff=li.diffuse,
                    lightSpecularCoeff=li.specular,
                    renderer=self._flag, flags=pb.ER_NO_SEGMENTATION_MASK,
                    physicsClientId=self.cid,
                )  # fmt: skip
            img = np.asarray(rgba, dtype=np.uint8).reshape(c.height, c.width, 4)
        if self._noise is None:
            bgr = img[..., 2::-1]
            return np.ascontiguousarray(bgr if self._tone is None else self._tone[bgr])
        gen = self.rng if rng is None else rng
        # raw 64-bit draws, four uniform uint16 each (9× cheaper than Generator.bytes)
        n = c.height * c.width * 3
        u = gen.bit_generator.random_raw(-(-n // 4)).view(np.uint16)[:n]
        tone = _IDENTITY if self._tone is None else self._tone
        return _bgr_with_noise(img, u.reshape(c.height, c.width, 3), self._noise, tone)


#: the identity tone curve (contrast 1)
_IDENTITY = np.arange(256, dtype=np.uint8)
_IDENTITY.setflags(write=False)


@functools.cache
def tone_table(contrast: float) -> NDArray[np.uint8] | None:
    """The tone curve ``v → clip(rint(128 + g·(v − 128)), 0, 255)`` as a lookup table.

    A contrast gain about mid-grey, as a camera's image processing applies (the RealSense
    colour sensor's ``contrast``/``gamma`` controls): 128 stays 128 and every difference
    between two values grows by g until the curve clips at 0 or 255. A knob for the
    sensitivity of a result to the camera's contrast (the paper raised θ 28 → 45 for its real
    camera because real images "contained more colour variations, contrasts"):
    ``--set camera.contrast=1.6`` scales every rendered difference by 1.6, as θ/1.6 would,
    except where the curve clips (dim scenes clip to black first).

    Args:
        contrast: gain g > 0.

    Returns:
        uint8 (256,) read-only, or None for g = 1 (the identity: frames are left untouched).
    """
    if contrast == 1.0:
        return None
    v = np.arange(256, dtype=np.float64)
    table = np.clip(np.rint(128.0 + contrast * (v - 128.0)), 0, 255).astype(np.uint8)
    table.setflags(write=False)
    return table


@numba.njit(cache=True, nogil=True)
def _bgr_with_noise(
    rgb: NDArray[np.uint8],
    u: NDArray[np.uint16],
    table: NDArray[np.int16],
    tone: NDArray[np.uint8],
) -> NDArray[np.uint8]:
    """BGR of ``tone[rgb]`` (uint8 (H, W, ≥3)) plus ``table[u]``, clipped to 0..255 (one pass)."""
    h, w = u.shape[0], u.shape[1]
    out = np.empty((h, w, 3), np.uint8)
    for y in range(h):
        for x in range(w):
            for ch in range(3):
                v = int(tone[rgb[y, x, 2 - ch]]) + int(table[u[y, x, ch]])
                out[y, x, ch] = 0 if v < 0 else (255 if v > 255 else v)
    return out


@functools.cache
def rounded_noise_table(sigma: float) -> NDArray[np.int16]:
    """Inverse-CDF table of ``rint(N(0, sigma))`` indexed by a uniform uint16 (module docstring).

    Args:
        sigma: noise standard deviation [grey levels], > 0.

    Returns:
        int16 (65536,): ``table[u]`` for ``u`` uniform on 0..65535 has P(k) = Φ((k+½)/σ) −
        Φ((k−½)/σ) to within 2⁻¹⁶ per level. Read-only (shared by every camera).
    """
    kmax = max(1, math.ceil(8.0 * sigma))
    ks = np.arange(-kmax, kmax + 1)
    cdf = np.array([0.5 * (1.0 + math.erf((k + 0.5) / (sigma * math.sqrt(2.0)))) for k in ks])
    ends = np.rint(cdf * 65536).astype(np.int64)
    ends[-1] = 65536
    counts = np.diff(np.concatenate(([0], ends)))
    table = np.repeat(ks.astype(np.int16), counts)
    table.setflags(write=False)
    return table


#: renderers whose plugin failed in this process (one warning each)
_FAILED: set[str] = set()


def start_renderer(cid: int, name: str) -> str:
    """Load what renderer ``name`` needs into client ``cid``; return the one that will render.

    Call it before any body is created: the EGL plugin only mirrors the visual shapes created
    after it was loaded (bodies created earlier are invisible to it).
    """
    if name != "egl":
        return name
    if "egl" not in _FAILED:
        spec = importlib.util.find_spec("eglRenderer")
        if spec is not None and spec.origin:
            with quiet_stdio():  # the plugin prints its GL vendor strings on stdout
                plugin = pb.loadPlugin(spec.origin, "_eglRendererPlugin", physicsClientId=cid)
            if plugin >= 0:
                return "egl"
        _FAILED.add("egl")
        warnings.warn(
            "camera.renderer = egl: pybullet's eglRenderer plugin did not start; using tiny",
            RuntimeWarning,
            stacklevel=3,
        )
    return "tiny"


def frames_to_stream(frames: list[NDArray[np.uint8]], t_us: list[int]) -> FrameStream:
    """Stack BGR frames (each uint8 (H, W, 3)) with int64 µs times into a FrameStream."""
    if not frames:
        return FrameStream(np.zeros((0, 1, 1, 3), np.uint8), np.zeros(0, np.int64), "bgr")
    return FrameStream(np.stack(frames), np.asarray(t_us, dtype=np.int64), "bgr")
