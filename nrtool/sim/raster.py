"""Renderer ``raster``: TinyRenderer's image model, rasterised by a numba kernel.

Why: pybullet's TinyRenderer costs ≈ 85 % of a closed-loop trial (29 ms per 320×240 frame on
the 2-core CI machine: ≈ 300 ns per covered pixel, spent in its per-pixel barycentric tests,
4×4 matrix products and virtual shader calls), and pybullet's EGL renderer is no faster on a
CPU-only machine (Mesa llvmpipe, ≈ 26 ms per frame, fixed overhead) and ignores the light
settings the scenes were calibrated with (``reports/bench/NOTE.md``). This module draws the
same images from the same pybullet scene ≈ 8× faster, by reproducing TinyRenderer's
semantics (bullet3 ``examples/TinyRenderer``, read for its behaviour; zlib licence) in a
compiled loop with per-triangle set-up hoisted out of the pixel loop:

* geometry: every visual shape of every body (boxes as pybullet's textured cube — 24 vertices,
  each face a quarter of the texture atlas —, OBJ meshes with their ``vt``/``vn``), in the
  body's world pose read from pybullet at each frame; bodies can be left out (the arm, which
  the wrist camera never sees: checked by ``tests/unit/sim/test_raster.py``);
* back faces culled in world space (``(v0 − eye)·N ≥ 0``), triangles clipped against the near
  plane in clip space (``z > −w``) and fanned, the clipped pieces shaded with the original
  triangle's perspective-correct barycentrics;
* pixels sampled at integer screen coordinates (no half-pixel offset) inside the clamped
  bounding box, TinyRenderer's barycentric formula (degenerate when |u_z| ≤ 0.01), inclusive
  edges, depth ``−z_clip`` with a greater-is-nearer z-buffer, fragments outside
  ``[−far, near]`` discarded;
* shading: nearest-texel lookup with repeat (``modf``; a negative coordinate reads black), the
  texture flipped vertically as pybullet uploads it, texel × rgba truncated to 8 bits, then per
  channel ``int(k_a·c + s·(k_d·max(0, n·l) + k_s·max(0, r_z)²)·c·L)`` clamped to 255, with ``n``
  the normalised interpolated world normal, ``r`` the reflected light direction (TinyRenderer
  uses its world z component; its specular exponent is 2 without a specular map) and ``s`` = 1
  (no shadow pass: ``camera.shadow = true`` needs ``tiny``);
* background white (255), image rows top-down (TinyRenderer's screen y points up).

The kernel works in float64 where TinyRenderer uses float32, so pixels on triangle edges and
texel boundaries can differ; the statistics that matter downstream (events per frame, ON
fraction, SNN input pixels) are compared in ``tests/unit/sim/test_raster.py`` and
``nrtool bench trial`` (``stats_rel_diff``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numba
import numpy as np
from numpy.typing import NDArray

from nrtool.errors import SimError
from nrtool.sim._pybullet import pb
from nrtool.sim.assets import texture
from nrtool.sim.geometry import Geometry, cube_geometry, read_obj, sphere_geometry

__all__ = ["RasterScene", "raster_kernel", "raster_scene"]

F64 = NDArray[np.float64]


def _quat_matrix(q: Sequence[float]) -> F64:
    return np.asarray(pb.getMatrixFromQuaternion(q), np.float64).reshape(3, 3)


class RasterScene:
    """The visual shapes of a pybullet client, ready for :func:`raster_kernel`.

    Args:
        cid: pybullet client id (build after every body exists).
        textures: body → uint8 (h, w, 3) RGB image of the texture put on it with
            ``changeVisualShape`` (pybullet does not report it back;
            :attr:`nrtool.sim.scenes.SceneBuilder.body_textures` keeps the names).
        skip_bodies: bodies not drawn (the arm).

    Raises:
        SimError: a visual shape of an unsupported kind (capsules, cylinders, planes).
    """

    def __init__(
        self,
        cid: int,
        textures: Mapping[int, NDArray[np.uint8]],
        skip_bodies: Sequence[int] = (),
    ) -> None:
        self.cid = cid
        # one slot per distinct image (bodies share textures)
        images: list[NDArray[np.uint8]] = []
        slot: dict[int, int] = {}
        for body, image in textures.items():
            k = next((i for i, im in enumerate(images) if im is image), len(images))
            if k == len(images):
                images.append(image)
            slot[body] = k
        th = max((im.shape[0] for im in images), default=1)
        tw = max((im.shape[1] for im in images), default=1)
        self.textures = np.zeros((max(1, len(images)), th, tw, 3), np.uint8)
        self.tex_hw = np.ones((max(1, len(images)), 2), np.int64)
        for k, image in enumerate(images):
            img = np.asarray(image, np.uint8)
            # pybullet flips a texture vertically when it uploads it: v = 0 is the last row
            self.textures[k, : img.shape[0], : img.shape[1]] = img[::-1]
            self.tex_hw[k] = img.shape[:2]
        skip = set(skip_bodies)
        local: list[Geometry] = []
        rgba: list[NDArray[np.float64]] = []
        tex: list[int] = []
        #: (body, first triangle, end triangle) of every drawn body
        self.spans: list[tuple[int, int, int]] = []
        n = 0
        for i in range(pb.getNumBodies(physicsClientId=cid)):
            body = pb.getBodyUniqueId(i, physicsClientId=cid)
            if body in skip:
                continue
            start = n
            shapes = pb.getVisualShapeData(body, physicsClientId=cid)
            for vs in shapes:
                link, kind, dims, fname, lpos, lorn, color = vs[1:8]
                if link != -1:
                    msg = f"raster renderer: body {body} has visual links; skip it or use tiny"
                    raise SimError(msg)
                geom = self._geometry(int(kind), dims, fname)
                r = _quat_matrix(lorn)
                t = np.asarray(lpos, np.float64)
                local.append(Geometry(geom.pos @ r.T + t, geom.nrm @ r.T, geom.uv))
                m = len(geom.pos)
                rgba.append(np.tile(np.asarray(color, np.float64), (m, 1)))
                tex.extend([slot.get(int(body), -1)] * m)
                n += m
            if n > start:
                self.spans.append((int(body), start, n))
        self.local_pos = np.concatenate([g.pos for g in local]) if local else np.zeros((0, 3, 3))
        self.local_nrm = np.concatenate([g.nrm for g in local]) if local else np.zeros((0, 3, 3))
        self.uv = np.ascontiguousarray(
            np.concatenate([g.uv for g in local]) if local else np.zeros((0, 3, 2))
        )
        self.rgba = np.concatenate(rgba) if rgba else np.zeros((0, 4))
        self.tex = np.asarray(tex, np.int64)
        self.world_pos = np.zeros_like(self.local_pos)
        self.world_nrm = np.zeros_like(self.local_nrm)
        self._poses: dict[int, tuple[tuple[float, ...], tuple[float, ...]]] = {}
        self._zbuf = np.empty((0, 0), np.float64)

    @staticmethod
    def _geometry(kind: int, dims: Sequence[float], fname: bytes | str) -> Geometry:
        if kind == pb.GEOM_BOX:
            return cube_geometry([d / 2.0 for d in dims[:3]])
        if kind == pb.GEOM_MESH:
            name = fname.decode() if isinstance(fname, bytes) else fname
            return read_obj(Path(name), dims[:3])
        if kind == pb.GEOM_SPHERE:
            return sphere_geometry(float(dims[0]))
        msg = f"raster renderer: visual geometry type {kind} is not supported (use tiny)"
        raise SimError(msg)

    def update_poses(self) -> None:
        """Move the triangles of every body whose pose changed since the last call."""
        for body, a, b in self.spans:
            pose = pb.getBasePositionAndOrientation(body, physicsClientId=self.cid)
            if self._poses.get(body) == pose:
                continue
            self._poses[body] = pose
            r = _quat_matrix(pose[1])
            self.world_pos[a:b] = self.local_pos[a:b] @ r.T + np.asarray(pose[0], np.float64)
            self.world_nrm[a:b] = self.local_nrm[a:b] @ r.T

    def render(
        self,
        width: int,
        height: int,
        view: Sequence[float],
        proj: Sequence[float],
        light: tuple[Sequence[float], Sequence[float], float, float, float],
    ) -> NDArray[np.uint8]:
        """Draw the scene; uint8 (height, width, 3) RGB, rows top-down.

        Args:
            width: image width [px].
            height: image height [px].
            view: pybullet's column-major 4×4 view matrix (16 floats).
            proj: pybullet's column-major 4×4 projection matrix (16 floats).
            light: (direction, colour, ambient, diffuse, specular) as given to TinyRenderer.
        """
        self.update_poses()
        v = np.asarray(view, np.float64).reshape(4, 4).T
        p = np.asarray(proj, np.float64).reshape(4, 4).T
        eye = np.ascontiguousarray(np.linalg.inv(v)[:3, 3], dtype=np.float64)
        direction, color, ka, kd, ks = light
        ldir = np.asarray(direction, np.float64)
        norm = float(np.linalg.norm(ldir))
        ldir = ldir / norm if norm > 0 else ldir
        out = np.empty((height, width, 3), np.uint8)  # new each frame: frames are kept
        if self._zbuf.shape != (height, width):  # scratch, reused frame after frame
            self._zbuf = np.empty((height, width), np.float64)
        zbuf = self._zbuf
        raster_kernel(
            self.world_pos, self.world_nrm, self.uv, self.rgba, self.tex,
            self.textures, self.tex_hw, p @ v, eye, ldir,
            np.asarray(color, np.float64), float(ka), float(kd), float(ks),
            p[2, 3] / (p[2, 2] - 1.0), p[2, 3] / (p[2, 2] + 1.0), out, zbuf,
        )  # fmt: skip
        return out


def raster_scene(
    cid: int, body_textures: Mapping[int, str], skip_bodies: Sequence[int] = ()
) -> RasterScene:
    """:class:`RasterScene` of a client whose bodies got the named textures (``body → name``)."""
    images: dict[str, NDArray[np.uint8]] = {}
    by_body = {b: images.setdefault(n, texture(n)) for b, n in body_textures.items()}
    return RasterScene(cid, by_body, skip_bodies)


@numba.njit(cache=True, nogil=True)
def _project(mvp: F64, x: F64) -> tuple[float, float, float, float]:
    cx = mvp[0, 0] * x[0] + mvp[0, 1] * x[1] + mvp[0, 2] * x[2] + mvp[0, 3]
    cy = mvp[1, 0] * x[0] + mvp[1, 1] * x[1] + mvp[1, 2] * x[2] + mvp[1, 3]
    cz = mvp[2, 0] * x[0] + mvp[2, 1] * x[1] + mvp[2, 2] * x[2] + mvp[2, 3]
    cw = mvp[3, 0] * x[0] + mvp[3, 1] * x[1] + mvp[3, 2] * x[2] + mvp[3, 3]
    return cx, cy, cz, cw


@numba.njit(cache=True, nogil=True)
def raster_kernel(  # one tight loop nest, kept in one piece for speed
    pos: F64,
    nrm: F64,
    uv: F64,
    rgba: F64,
    tex: NDArray[np.int64],
    textures: NDArray[np.uint8],
    tex_hw: NDArray[np.int64],
    mvp: F64,
    eye: F64,
    light: F64,
    light_color: F64,
    ka: float,
    kd: float,
    ks: float,
    near: float,
    far: float,
    out: NDArray[np.uint8],
    zbuf: F64,
) -> None:
    """Rasterise world-space triangles into ``out`` (module docstring for the semantics).

    Args:
        pos: float64 (T, 3, 3) world vertex positions [m].
        nrm: float64 (T, 3, 3) world vertex normals (unit).
        uv: float64 (T, 3, 2) texture coordinates.
        rgba: float64 (T, 4) colour multipliers.
        tex: int64 (T,) texture slot, −1 for none (white).
        textures: uint8 (K, th, tw, 3) RGB, vertically flipped.
        tex_hw: int64 (K, 2) texture sizes (height, width).
        mvp: float64 (4, 4) projection @ view.
        eye: float64 (3,) camera position [m].
        light: float64 (3,) unit light direction.
        light_color: float64 (3,) light colour.
        ka: ambient coefficient.
        kd: diffuse coefficient.
        ks: specular coefficient.
        near: TinyRenderer's near depth limit (from the projection matrix).
        far: TinyRenderer's far depth limit.
        out: uint8 (H, W, 3) output (overwritten).
        zbuf: float64 (H, W) scratch depth buffer.
    """
    h, w = out.shape[0], out.shape[1]
    out[:] = 255
    zbuf[:] = -1e30
    hw, hh = w / 2.0, h / 2.0
    clip = np.empty((4, 4))  # original triangle's clip coordinates (rows 0-2)
    gain = np.empty(3)  # light gain per channel
    poly = np.empty((6, 4))  # near-plane clipped polygon (up to 6 corners, some repeated)
    for t in range(pos.shape[0]):
        v0, v1, v2 = pos[t, 0], pos[t, 1], pos[t, 2]
        # back-face culling in world space
        e1x, e1y, e1z = v1[0] - v0[0], v1[1] - v0[1], v1[2] - v0[2]
        e2x, e2y, e2z = v2[0] - v0[0], v2[1] - v0[1], v2[2] - v0[2]
        nx, ny, nz = e1y * e2z - e1z * e2y, e1z * e2x - e1x * e2z, e1x * e2y - e1y * e2x
        if (v0[0] - eye[0]) * nx + (v0[1] - eye[1]) * ny + (v0[2] - eye[2]) * nz >= 0:
            continue
        for k in range(3):
            cx, cy, cz, cw = _project(mvp, pos[t, k])
            clip[k, 0], clip[k, 1], clip[k, 2], clip[k, 3] = cx, cy, cz, cw
        if clip[0, 3] < 0 and clip[1, 3] < 0 and clip[2, 3] < 0:
            continue
        # screen coordinates of the original triangle (its barycentrics shade every piece)
        ox0 = hw * clip[0, 0] / clip[0, 3] + hw
        oy0 = hh * clip[0, 1] / clip[0, 3] + hh
        ox1 = hw * clip[1, 0] / clip[1, 3] + hw
        oy1 = hh * clip[1, 1] / clip[1, 3] + hh
        ox2 = hw * clip[2, 0] / clip[2, 3] + hw
        oy2 = hh * clip[2, 1] / clip[2, 3] + hh
        whole = clip[0, 3] >= 0 and clip[1, 3] >= 0 and clip[2, 3] >= 0
        npoly = 0
        if whole:
            for k in range(3):
                poly[k, :] = clip[k, :]
            npoly = 3
        else:
            for k in range(3):  # clip edge k → k+1 against z > −w
                a, b = k, (k + 1) % 3
                ina = clip[a, 3] > 0 and clip[a, 2] > -clip[a, 3]
                inb = clip[b, 3] > 0 and clip[b, 2] > -clip[b, 3]
                if not ina and not inb:
                    continue
                pa0, pa1, pa2, pa3 = clip[a, 0], clip[a, 1], clip[a, 2], clip[a, 3]
                pb0, pb1, pb2, pb3 = clip[b, 0], clip[b, 1], clip[b, 2], clip[b, 3]
                if ina != inb:
                    d0 = clip[a, 2] + clip[a, 3]
                    d1 = clip[b, 2] + clip[b, 3]
                    f = 1.0 / (d1 - d0)
                    q0 = (clip[a, 0] * d1 - clip[b, 0] * d0) * f
                    q1 = (clip[a, 1] * d1 - clip[b, 1] * d0) * f
                    q2 = (clip[a, 2] * d1 - clip[b, 2] * d0) * f
                    q3 = (clip[a, 3] * d1 - clip[b, 3] * d0) * f
                    if ina:
                        pb0, pb1, pb2, pb3 = q0, q1, q2, q3
                    else:
                        pa0, pa1, pa2, pa3 = q0, q1, q2, q3
                # both ends of every kept edge, repeats included (TinyRenderer's fan then
                # has degenerate pieces, which the barycentric test drops)
                poly[npoly, 0], poly[npoly, 1] = pa0, pa1
                poly[npoly, 2], poly[npoly, 3] = pa2, pa3
                poly[npoly + 1, 0], poly[npoly + 1, 1] = pb0, pb1
                poly[npoly + 1, 2], poly[npoly + 1, 3] = pb2, pb3
                npoly += 2
            if npoly < 3:
                continue
        # per-triangle constants: texture size; flat faces (three equal normals, every box and
        # OBJ face here) have one light intensity per channel, computed once
        ti = tex[t]
        th_, tw_ = (tex_hw[ti, 0], tex_hw[ti, 1]) if ti >= 0 else (1, 1)
        flat = True
        for k in range(1, 3):
            for d in range(3):
                if nrm[t, k, d] != nrm[t, 0, d]:
                    flat = False
        if flat:
            _light_gain(nrm[t, 0, 0], nrm[t, 0, 1], nrm[t, 0, 2], light, light_color, kd, ks, gain)
        iw0, iw1, iw2 = 1.0 / clip[0, 3], 1.0 / clip[1, 3], 1.0 / clip[2, 3]
        for piece in range(1, npoly - 1):
            i0, i1, i2 = 0, piece, piece + 1
            sx0 = hw * poly[i0, 0] / poly[i0, 3] + hw
            sy0 = hh * poly[i0, 1] / poly[i0, 3] + hh
            sx1 = hw * poly[i1, 0] / poly[i1, 3] + hw
            sy1 = hh * poly[i1, 1] / poly[i1, 3] + hh
            sx2 = hw * poly[i2, 0] / poly[i2, 3] + hw
            sy2 = hh * poly[i2, 1] / poly[i2, 3] + hh
            bx0 = max(0.0, min(sx0, sx1, sx2))
            by0 = max(0.0, min(sy0, sy1, sy2))
            bx1 = min(w - 1.0, max(sx0, sx1, sx2))
            by1 = min(h - 1.0, max(sy0, sy1, sy2))
            if bx1 < bx0 or by1 < by0:
                continue
            # barycentric set-up (TinyRenderer's cross-product form)
            ux = sx2 - sx0
            uy = sx1 - sx0
            vx = sy2 - sy0
            vy = sy1 - sy0
            uz = ux * vy - uy * vx
            if abs(uz) <= 1e-2:
                continue
            oux = ox2 - ox0
            ouy = ox1 - ox0
            ovx = oy2 - oy0
            ovy = oy1 - oy0
            ouz = oux * ovy - ouy * ovx
            if not whole and ouz == 0.0:
                continue
            pw0, pw1, pw2 = 1.0 / poly[i0, 3], 1.0 / poly[i1, 3], 1.0 / poly[i2, 3]
            inv_uz = 1.0 / uz
            inv_ouz = 1.0 / ouz if ouz != 0.0 else 0.0
            pz0, pz1, pz2 = poly[i0, 2], poly[i1, 2], poly[i2, 2]
            ix0, ix1 = int(bx0), int(bx1)
            for py in range(int(by0), int(by1) + 1):
                wy = sy0 - py
                row = h - 1 - py
                # the row's span: each barycentric is linear in px (b = a + g·px); solve b ≥ 0
                # per edge, widen by one pixel against rounding, keep the exact test below
                a1 = (sx0 * vx - ux * wy) * inv_uz
                a2 = (uy * wy - sx0 * vy) * inv_uz
                lo, hi = float(ix0), float(ix1)
                for a_, g_ in (
                    (a1, -vx * inv_uz),
                    (a2, vy * inv_uz),
                    (1.0 - a1 - a2, (vx - vy) * inv_uz),
                ):
                    if g_ > 0.0:
                        lo = max(lo, -a_ / g_ - 1.0)
                    elif g_ < 0.0:
                        hi = min(hi, -a_ / g_ + 1.0)
                    elif a_ < -1e-9:
                        hi = lo - 1.0
                if hi < lo:
                    continue
                for px in range(max(ix0, math.floor(lo)), min(ix1, math.ceil(hi)) + 1):
                    wx = sx0 - px
                    # cross((ux, uy, wx), (vx, vy, wy)) = (uy·wy − wx·vy, wx·vx − ux·wy, uz)
                    # → bc = (1 − (c.x + c.y)/c.z, c.y/c.z, c.x/c.z)
                    cx_ = uy * wy - wx * vy
                    cy_ = wx * vx - ux * wy
                    b1 = cy_ * inv_uz
                    b2 = cx_ * inv_uz
                    b0 = 1.0 - b1 - b2
                    if b0 < 0 or b1 < 0 or b2 < 0:
                        continue
                    q0 = b0 * pw0
                    q1 = b1 * pw1
                    q2 = b2 * pw2
                    inv_qs = 1.0 / (q0 + q1 + q2)
                    depth = -(pz0 * q0 + pz1 * q1 + pz2 * q2) * inv_qs
                    if zbuf[py, px] > depth:
                        continue
                    if whole:
                        if depth < -far or depth > near:
                            continue
                        c0, c1, c2 = q0 * inv_qs, q1 * inv_qs, q2 * inv_qs
                    else:
                        owx = ox0 - px
                        owy = oy0 - py
                        dx_ = ouy * owy - owx * ovy
                        dy_ = owx * ovx - oux * owy
                        r1 = dy_ * inv_ouz
                        r2 = dx_ * inv_ouz
                        r0 = (1.0 - r1 - r2) * iw0
                        r1 *= iw1
                        r2 *= iw2
                        inv_rs = 1.0 / (r0 + r1 + r2)
                        c0, c1, c2 = r0 * inv_rs, r1 * inv_rs, r2 * inv_rs
                    if not flat:
                        gx = nrm[t, 0, 0] * c0 + nrm[t, 1, 0] * c1 + nrm[t, 2, 0] * c2
                        gy = nrm[t, 0, 1] * c0 + nrm[t, 1, 1] * c1 + nrm[t, 2, 1] * c2
                        gz = nrm[t, 0, 2] * c0 + nrm[t, 1, 2] * c1 + nrm[t, 2, 2] * c2
                        _light_gain(gx, gy, gz, light, light_color, kd, ks, gain)
                    iu = iv = 0
                    inside = False
                    if ti >= 0:
                        u = uv[t, 0, 0] * c0 + uv[t, 1, 0] * c1 + uv[t, 2, 0] * c2
                        v = uv[t, 0, 1] * c0 + uv[t, 1, 1] * c1 + uv[t, 2, 1] * c2
                        u -= math.trunc(u)  # modf: the fraction keeps the sign
                        v -= math.trunc(v)
                        iu = int(u * tw_)
                        iv = int(v * th_)
                        inside = 0 <= iu < tw_ and 0 <= iv < th_
                    for ch in range(3):
                        if ti < 0:
                            texel = 255.0
                        elif inside:
                            texel = float(textures[ti, iv, iu, ch])
                        else:
                            texel = 0.0
                        c = float(int(texel * rgba[t, ch]))
                        val = ka * c + gain[ch] * c
                        iv8 = int(val) if val == val else 0
                        out[row, px, ch] = min(iv8, 255)
                    zbuf[py, px] = depth


@numba.njit(cache=True, nogil=True)
def _light_gain(
    gx: float,
    gy: float,
    gz: float,
    light: F64,
    light_color: F64,
    kd: float,
    ks: float,
    gain: F64,
) -> None:
    """``gain[ch] = (k_d·max(0, n·l) + k_s·max(0, r_z)²)·L[ch]`` for the normal ``g``."""
    gl = math.sqrt(gx * gx + gy * gy + gz * gz)
    if gl > 0:
        gx, gy, gz = gx / gl, gy / gl, gz / gl
    ndl = gx * light[0] + gy * light[1] + gz * light[2]
    rx = gx * 2.0 * ndl - light[0]
    ry = gy * 2.0 * ndl - light[1]
    rz = gz * 2.0 * ndl - light[2]
    rl = math.sqrt(rx * rx + ry * ry + rz * rz)
    rz = rz / rl if rl > 0 else 0.0
    spec = max(rz, 0.0) ** 2
    diff = max(0.0, ndl)
    for ch in range(3):
        gain[ch] = (kd * diff + ks * spec) * light_color[ch]
