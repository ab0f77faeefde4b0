"""Triangle geometry of pybullet visual shapes, for the ``raster`` renderer.

pybullet's textured cube (boxes: 24 vertices, each face a quarter of the texture atlas), UV
spheres and Wavefront OBJ meshes with their ``vt``/``vn``, as per-triangle arrays in the shape's
own frame; :class:`nrtool.sim.raster.RasterScene` places them in the world.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from nrtool.errors import SimError

__all__ = ["Geometry", "cube_geometry", "read_obj", "sphere_geometry"]

F64 = NDArray[np.float64]


# pybullet's textured cube (ShapeData.h): per face 4 corners as (x, y, z, nx, ny, nz, u, v),
# in units of the half extents, and two triangles per face (cube_indices)
_CUBE = np.array(
    [
        [-1, -1, 1, 0, 0, 1, 0.75, 0.25], [1, -1, 1, 0, 0, 1, 1, 0.25],
        [1, 1, 1, 0, 0, 1, 1, 0], [-1, 1, 1, 0, 0, 1, 0.75, 0],
        [-1, -1, -1, 0, 0, -1, 0.5, 0.25], [1, -1, -1, 0, 0, -1, 0.25, 0.25],
        [1, 1, -1, 0, 0, -1, 0.25, 0], [-1, 1, -1, 0, 0, -1, 0.5, 0],
        [-1, -1, -1, -1, 0, 0, 0.5, 0], [-1, 1, -1, -1, 0, 0, 0.75, 0],
        [-1, 1, 1, -1, 0, 0, 0.75, 0.25], [-1, -1, 1, -1, 0, 0, 0.5, 0.25],
        [1, -1, -1, 1, 0, 0, 0.25, 0.5], [1, 1, -1, 1, 0, 0, 0.25, 0.25],
        [1, 1, 1, 1, 0, 0, 0, 0.25], [1, -1, 1, 1, 0, 0, 0, 0.5],
        [-1, -1, -1, 0, -1, 0, 0.25, 0.5], [-1, -1, 1, 0, -1, 0, 0.25, 0.25],
        [1, -1, 1, 0, -1, 0, 0.5, 0.25], [1, -1, -1, 0, -1, 0, 0.5, 0.5],
        [-1, 1, -1, 0, 1, 0, 0, 0], [-1, 1, 1, 0, 1, 0, 0, 0.25],
        [1, 1, 1, 0, 1, 0, 0.25, 0.25], [1, 1, -1, 0, 1, 0, 0.25, 0],
    ],
    dtype=np.float64,
)  # fmt: skip
_CUBE_TRIS = np.array(
    [0, 1, 2, 0, 2, 3, 6, 5, 4, 7, 6, 4, 10, 9, 8, 11, 10, 8,
     12, 13, 14, 12, 14, 15, 18, 17, 16, 19, 18, 16, 20, 21, 22, 20, 22, 23],
    dtype=np.int64,
).reshape(-1, 3)  # fmt: skip


@dataclass(frozen=True, slots=True)
class Geometry:
    """Triangles of one visual shape in its link frame.

    Attributes:
        pos: float64 (T, 3, 3) vertex positions [m].
        nrm: float64 (T, 3, 3) vertex normals (unit).
        uv: float64 (T, 3, 2) texture coordinates.
    """

    pos: F64
    nrm: F64
    uv: F64


def cube_geometry(half: Sequence[float]) -> Geometry:
    """The textured box of pybullet (half extents ``half`` [m], 12 triangles)."""
    c = _CUBE[_CUBE_TRIS]  # (12, 3, 8)
    return Geometry(c[..., :3] * np.asarray(half, np.float64), c[..., 3:6].copy(), c[..., 6:8])


def read_obj(path: Path, scale: Sequence[float] = (1.0, 1.0, 1.0)) -> Geometry:
    """Triangles of a Wavefront OBJ file (``v``, ``vt``, ``vn``, ``f a/b/c …``; fans polygons).

    Parsed once per process for a given file state (path, size, modification time) and scale;
    the arrays are read-only (shared by every trial of a worker).

    Raises:
        SimError: the file cannot be read or has no faces.
    """
    try:
        st = Path(path).stat()
    except OSError as exc:
        msg = f"{path}: cannot read the mesh ({exc.strerror or exc})"
        raise SimError(msg) from None
    return _read_obj(str(path), tuple(float(x) for x in scale), st.st_size, st.st_mtime_ns)


@functools.lru_cache(maxsize=256)
def _read_obj(path: str, scale: tuple[float, ...], _size: int, _mtime_ns: int) -> Geometry:
    try:
        text = Path(path).read_text()
    except OSError as exc:
        msg = f"{path}: cannot read the mesh ({exc.strerror or exc})"
        raise SimError(msg) from None
    v: list[list[float]] = []
    vt: list[list[float]] = []
    vn: list[list[float]] = []
    corners: list[tuple[int, int, int]] = []
    for line in text.splitlines():
        parts = line.split()
        if not parts:
            continue
        tag = parts[0]
        if tag == "v":
            v.append([float(x) for x in parts[1:4]])
        elif tag == "vt":
            vt.append([float(x) for x in parts[1:3]])
        elif tag == "vn":
            vn.append([float(x) for x in parts[1:4]])
        elif tag == "f":
            idx = [_obj_corner(p) for p in parts[1:]]
            for k in range(1, len(idx) - 1):
                corners.extend((idx[0], idx[k], idx[k + 1]))
    if not corners:
        msg = f"{path}: no faces in the mesh"
        raise SimError(msg)
    ci = np.asarray(corners, dtype=np.int64).reshape(-1, 3, 3)
    pos = np.asarray(v, np.float64)[ci[..., 0]] * np.asarray(scale, np.float64)
    uv = np.asarray(vt, np.float64)[ci[..., 1]] if vt else np.zeros((*ci.shape[:2], 2))
    if vn:
        nrm = np.asarray(vn, np.float64)[ci[..., 2]]
    else:  # flat normals from the winding
        n = np.cross(pos[:, 1] - pos[:, 0], pos[:, 2] - pos[:, 0])
        nrm = np.repeat(n[:, None, :], 3, axis=1)
    nrm = nrm / np.maximum(np.linalg.norm(nrm, axis=-1, keepdims=True), 1e-12)
    for a in (pos, nrm, uv):
        a.setflags(write=False)
    return Geometry(pos, nrm, uv)


def _obj_corner(token: str) -> tuple[int, int, int]:
    """``v/vt/vn`` (1-based; missing parts → 0) → 0-based indices (−1 for missing)."""
    f = [*token.split("/"), "", ""][:3]
    return (int(f[0]) - 1, int(f[1]) - 1 if f[1] else -1, int(f[2]) - 1 if f[2] else -1)


def sphere_geometry(radius: float) -> Geometry:
    """A UV sphere (pybullet's TinyRenderer uses a tessellated sphere of its own)."""
    n_lat, n_lon = 16, 32
    th = np.linspace(0, math.pi, n_lat + 1)
    ph = np.linspace(0, 2 * math.pi, n_lon + 1)
    tris: list[list[tuple[float, float]]] = []
    for i in range(n_lat):
        for j in range(n_lon):
            a, b = (th[i], ph[j]), (th[i + 1], ph[j])
            c, d = (th[i + 1], ph[j + 1]), (th[i], ph[j + 1])
            tris += [[a, b, c], [a, c, d]]
    ang = np.asarray(tris)  # (T, 3, 2)
    t, p = ang[..., 0], ang[..., 1]
    nrm = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1)
    uv = np.stack([p / (2 * math.pi), 1 - t / math.pi], axis=-1)
    return Geometry(nrm * radius, nrm, uv)
