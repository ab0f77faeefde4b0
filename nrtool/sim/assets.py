"""Procedural assets written at run time: PNG textures and OBJ meshes (``simulation.md`` §7).

Nothing is downloaded. Textures are 256² RGB PNGs written by a minimal zlib + struct encoder
(no Pillow), kept coarse relative to the 160×120 camera because TinyRenderer has no mipmapping
and fine patterns alias into spurious events (§5). Meshes carry spherical ``vt`` coordinates and
per-face normals (faceted look):

* buckyball — truncated icosahedron (60 vertices; 12 pentagons + 20 hexagons, fan-triangulated),
  built by cutting every icosahedron edge at 1/3 and 2/3; convex, so the convex-hull collision
  shape is exact;
* spiky sphere — icosphere(1) core (42 vertices) with a hexagonal cone on every vertex, tips at
  1.6 × the core radius (visual); its collision shape is a compound of the core sphere and 42
  copies of one convex cone mesh (the convex hull of the whole would report false penetrations
  between the spikes, §7.3);
* rock — icosphere(3) with the radius modulated by seeded Gaussian bumps over 3 octaves and
  squashed (1, 0.8, 0.65); convex-hull collision (mildly concave visual).

Files are content-addressed (the name carries a hash of the bytes) in a cache directory
(``$NRTOOL_CACHE_DIR`` or ``~/.cache/nrtool``, subfolder ``assets-v1``) and written under a
temporary name, then renamed, so concurrent processes never see partial files.
"""

from __future__ import annotations

import functools
import math
import os
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from nrtool.core.atomic import write_atomic
from nrtool.core.hashing import short_digest

__all__ = [
    "TEXTURES",
    "AssetCache",
    "MeshData",
    "buckyball_mesh",
    "cone_mesh",
    "default_cache_dir",
    "encode_png",
    "icosphere",
    "mesh_to_obj",
    "rock_mesh",
    "spiky_sphere_mesh",
    "texture",
    "write_content_file",
]

_T = TypeVar("_T")

TEX = 256
SPIKE_TIP = 1.6  # spike tip radius / core radius (§7.3)


def default_cache_dir() -> Path:
    """``$NRTOOL_CACHE_DIR`` or ``~/.cache/nrtool``."""
    env = os.environ.get("NRTOOL_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "nrtool"


# -- PNG ---------------------------------------------------------------------------------


def encode_png(rgb: NDArray[np.uint8]) -> bytes:
    """Encode an RGB image as PNG (8-bit, filter 0, zlib level 6).

    Args:
        rgb: uint8 (H, W, 3).
    """
    a = np.ascontiguousarray(rgb, dtype=np.uint8)
    if a.ndim != 3 or a.shape[2] != 3:
        msg = f"encode_png needs (H, W, 3) uint8, got {a.shape}"
        raise ValueError(msg)
    h, w = a.shape[:2]
    raw = np.concatenate([np.zeros((h, 1), np.uint8), a.reshape(h, w * 3)], axis=1).tobytes()

    def chunk(tag: bytes, data: bytes) -> bytes:
        return (
            struct.pack(">I", len(data))
            + tag
            + data
            + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)
        )

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", zlib.compress(raw, 6))
        + chunk(b"IEND", b"")
    )


# -- textures (deterministic; each has its own fixed seed) --------------------------------


def _rgb(img: NDArray[np.float64]) -> NDArray[np.uint8]:
    return np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8)


def _coarse_noise(rng: np.random.Generator, cell: int, amp: float) -> NDArray[np.float64]:
    n = TEX // cell
    small = rng.normal(0.0, amp, size=(n, n))
    out: NDArray[np.float64] = np.kron(small, np.ones((cell, cell))).astype(np.float64)
    return out


def _flat(
    color: tuple[float, float, float], noise: float = 0.0, cell: int = 32, seed: int = 0
) -> NDArray[np.uint8]:
    rng = np.random.default_rng(seed)
    img = np.ones((TEX, TEX, 3)) * np.asarray(color)
    if noise:
        img = img * (1.0 + _coarse_noise(rng, cell, noise))[..., None]
    return _rgb(img)


def _stripes(c1: tuple[float, ...], c2: tuple[float, ...], period: int = 64) -> NDArray[np.uint8]:
    yy, xx = np.mgrid[0:TEX, 0:TEX]
    band = ((xx + yy) // (period // 2)) % 2 == 0
    img = np.where(band[..., None], np.asarray(c1), np.asarray(c2))
    return _rgb(img)


def _checker(c1: tuple[float, ...], c2: tuple[float, ...], cell: int = 32) -> NDArray[np.uint8]:
    yy, xx = np.mgrid[0:TEX, 0:TEX]
    band = ((xx // cell) + (yy // cell)) % 2 == 0
    return _rgb(np.where(band[..., None], np.asarray(c1), np.asarray(c2)))


def _brick() -> NDArray[np.uint8]:
    rng = np.random.default_rng(11)
    bh, bw, mortar = 32, 64, 4
    yy, xx = np.mgrid[0:TEX, 0:TEX]
    row = yy // bh
    shift = (row % 2) * (bw // 2)
    col = (xx + shift) // bw
    shade = rng.uniform(0.85, 1.15, size=(TEX // bh + 1, TEX // bw + 2))[row, col]
    base = np.array([0.62, 0.24, 0.16]) * shade[..., None]
    grain = 1.0 + _coarse_noise(rng, 8, 0.04)
    img = base * grain[..., None]
    is_mortar = ((yy % bh) < mortar) | (((xx + shift) % bw) < mortar)
    img[is_mortar] = np.array([0.68, 0.66, 0.62])
    return _rgb(img)


def _wood(seed: int = 5, dark: float = 1.0) -> NDArray[np.uint8]:
    rng = np.random.default_rng(seed)
    yy = np.mgrid[0:TEX, 0:TEX][0].astype(np.float64)
    grain = 0.5 + 0.5 * np.sin(yy / TEX * 2 * np.pi * 6 + rng.uniform(0, 6))
    base = np.array([0.55, 0.36, 0.2]) * dark
    img = base * (0.85 + 0.2 * grain)[..., None]
    return _rgb(img)


def _tiles(
    c: tuple[float, ...], grout: tuple[float, ...], cell: int = 64, seed: int = 3
) -> NDArray[np.uint8]:
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:TEX, 0:TEX]
    shade = rng.uniform(0.95, 1.05, size=(TEX // cell, TEX // cell))[yy // cell, xx // cell]
    img = np.asarray(c) * shade[..., None]
    line = ((yy % cell) < 3) | ((xx % cell) < 3)
    img[line] = np.asarray(grout)
    return _rgb(img)


def _spines() -> NDArray[np.uint8]:
    """Bookshelf: rows of books with random coloured spines (many edges)."""
    rng = np.random.default_rng(17)
    img = np.zeros((TEX, TEX, 3))
    img[:] = (0.35, 0.24, 0.14)  # shelf wood
    palette = np.array(
        [[0.8, 0.1, 0.1], [0.1, 0.3, 0.7], [0.9, 0.8, 0.2], [0.1, 0.55, 0.25], [0.95, 0.95, 0.9],
         [0.2, 0.2, 0.2], [0.6, 0.2, 0.6], [0.95, 0.5, 0.1]]
    )  # fmt: skip
    shelf = 64
    for r0 in range(0, TEX, shelf):
        x = 0
        top = r0 + 6
        while x < TEX:
            w = int(rng.integers(8, 21))
            hgt = int(rng.integers(shelf - 26, shelf - 8))
            img[top + (shelf - 8 - hgt) : r0 + shelf - 2, x : x + w - 1] = palette[
                int(rng.integers(0, len(palette)))
            ]
            x += w
    return _rgb(img)


def _cracker() -> NDArray[np.uint8]:
    img = np.ones((TEX, TEX, 3)) * np.array([0.8, 0.1, 0.08])
    img[96:160, :] = (0.98, 0.85, 0.15)
    img[112:144, 32:224] = (0.98, 0.98, 0.95)
    return _rgb(img)


TEXTURES: dict[str, Callable[[], NDArray[np.uint8]]] = {
    "floor_grey": lambda: _flat((0.55, 0.55, 0.56), 0.03, 64, 1),
    # ≈ Gazebo's grey background once lit by the sun at n·l ≈ 0.51 (nrtool.sim.scenes._empty)
    "sky": lambda: _flat((0.98, 0.99, 1.0)),
    "carpet": lambda: _flat((0.30, 0.33, 0.40), 0.08, 32, 2),
    "plaster": lambda: _flat((0.86, 0.83, 0.76), 0.02, 64, 4),
    "wood": lambda: _wood(5),
    "dark_wood": lambda: _wood(6, 0.55),
    "store_tiles": lambda: _tiles((0.55, 0.52, 0.47), (0.3, 0.3, 0.3), 64, 7),
    "kitchen_tiles": lambda: _tiles((0.78, 0.74, 0.66), (0.35, 0.32, 0.28), 64, 8),
    "wall_tiles": lambda: _tiles((0.85, 0.88, 0.86), (0.6, 0.6, 0.6), 32, 9),
    "spines": _spines,
    "brick": _brick,
    "yellow_black": lambda: _stripes((0.95, 0.8, 0.05), (0.05, 0.05, 0.05), 64),
    "checker": lambda: _checker((0.95, 0.95, 0.95), (0.05, 0.05, 0.05), 32),
    "cracker": _cracker,
    "window": lambda: _flat((0.85, 0.93, 1.0)),
    "black": lambda: _flat((0.05, 0.05, 0.06)),
    "steel": lambda: _flat((0.78, 0.79, 0.8), 0.02, 64, 12),
    "cardboard": lambda: _flat((0.66, 0.5, 0.32), 0.05, 32, 13),
    # the lab scenes and the real obstacles (nrtool.sim.lab)
    "lab_floor": lambda: _flat((0.46, 0.48, 0.5), 0.04, 64, 14),
    "lab_wall": lambda: _flat((0.88, 0.88, 0.85), 0.02, 64, 15),
    "bench_wood": lambda: _wood(16, 0.95),
    "light_wood": lambda: _wood(18, 1.05),
    "shelf_metal": lambda: _flat((0.45, 0.47, 0.5), 0.02, 64, 19),
    "brushed_metal": lambda: _flat((0.88, 0.89, 0.91), 0.03, 8, 20),
}


def texture(name: str) -> NDArray[np.uint8]:
    """Return a named texture, uint8 (256, 256, 3) RGB, read-only.

    Generated once per process and shared (every trial of a worker uses the same arrays; the
    generators are deterministic, so caching changes nothing but the set-up time).
    """
    if name not in TEXTURES:
        msg = f"unknown texture {name!r}; known: {', '.join(sorted(TEXTURES))}"
        raise KeyError(msg)
    return _texture(name)


@functools.cache
def _texture(name: str) -> NDArray[np.uint8]:
    out: NDArray[np.uint8] = TEXTURES[name]()
    out.setflags(write=False)
    return out


@functools.cache
def _texture_png(name: str) -> bytes:
    return encode_png(texture(name))


# -- meshes --------------------------------------------------------------------------------


def _shared(fn: Callable[..., _T]) -> Callable[..., _T]:
    """Cache a deterministic generator per process; its arrays become read-only (shared)."""
    cached = functools.cache(fn)

    @functools.wraps(fn)
    def wrapper(*args: object) -> _T:
        out = cached(*args)
        parts = (out.vertices, out.faces) if isinstance(out, MeshData) else out
        for a in parts if isinstance(parts, tuple) else ():
            if isinstance(a, np.ndarray):
                a.setflags(write=False)
        return out

    return wrapper


@dataclass(frozen=True, slots=True)
class MeshData:
    """A triangle mesh.

    Attributes:
        vertices: float64 (n, 3) [m or unit].
        faces: int64 (m, 3), counter-clockwise seen from outside.
    """

    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]


def _icosahedron() -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    p = (1.0 + math.sqrt(5.0)) / 2.0
    v = np.array(
        [[-1, p, 0], [1, p, 0], [-1, -p, 0], [1, -p, 0], [0, -1, p], [0, 1, p], [0, -1, -p],
         [0, 1, -p], [p, 0, -1], [p, 0, 1], [-p, 0, -1], [-p, 0, 1]], dtype=np.float64
    )  # fmt: skip
    f = np.array(
        [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
         [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
         [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]], dtype=np.int64
    )  # fmt: skip
    return v / np.linalg.norm(v, axis=1, keepdims=True), f


def icosphere(subdivisions: int) -> MeshData:
    """Unit icosphere (12 → 42 → 162 → 642 vertices for 0–3 subdivisions)."""
    v, f = _icosahedron()
    verts = [tuple(x) for x in v]
    faces: list[tuple[int, int, int]] = [(int(x[0]), int(x[1]), int(x[2])) for x in f]
    for _ in range(subdivisions):
        cache: dict[tuple[int, int], int] = {}

        def mid(a: int, b: int, cache: dict[tuple[int, int], int] = cache) -> int:
            key = (min(a, b), max(a, b))
            if key not in cache:
                m = (np.asarray(verts[a]) + np.asarray(verts[b])) / 2.0
                m /= np.linalg.norm(m)
                cache[key] = len(verts)
                verts.append(tuple(m))
            return cache[key]

        new = []
        for a, b, c in faces:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            new += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = new
    return MeshData(np.asarray(verts, dtype=np.float64), np.asarray(faces, dtype=np.int64))


def _fan(
    poly: NDArray[np.float64], start: int
) -> tuple[NDArray[np.float64], list[tuple[int, int, int]]]:
    """Order a convex planar polygon CCW about its outward centroid normal and fan it."""
    c = poly.mean(axis=0)
    n = c / np.linalg.norm(c)
    u = poly[0] - c
    u /= np.linalg.norm(u)
    w = np.cross(n, u)
    ang = np.arctan2((poly - c) @ w, (poly - c) @ u)
    ordered = poly[np.argsort(ang)]
    tris = [(start, start + i, start + i + 1) for i in range(1, len(ordered) - 1)]
    return ordered, tris


@_shared
def buckyball_mesh(radius: float = 1.0) -> MeshData:
    """Truncated icosahedron with circumradius ``radius`` (12 pentagons + 20 hexagons)."""
    v, f = _icosahedron()
    edges = sorted(
        {
            (min(a, b), max(a, b))
            for tri in f
            for a, b in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0]))
        }
    )
    # cut points: point[(a, b)] is the vertex on edge a–b at 1/3 from a
    cut: dict[tuple[int, int], NDArray[np.float64]] = {}
    for a, b in edges:
        cut[(a, b)] = v[a] + (v[b] - v[a]) / 3.0
        cut[(b, a)] = v[b] + (v[a] - v[b]) / 3.0
    verts: list[NDArray[np.float64]] = []
    faces: list[tuple[int, int, int]] = []
    for a in range(len(v)):
        poly = np.array([cut[(a, b)] for (x, b) in cut if x == a])
        ordered, tris = _fan(poly, len(verts))
        verts += list(ordered)
        faces += tris
    for tri in f:
        a, b, c = (int(i) for i in tri)
        poly = np.array(
            [cut[(a, b)], cut[(b, a)], cut[(b, c)], cut[(c, b)], cut[(c, a)], cut[(a, c)]]
        )
        ordered, tris = _fan(poly, len(verts))
        verts += list(ordered)
        faces += tris
    va = np.asarray(verts)
    va *= radius / np.linalg.norm(va, axis=1).max()
    return MeshData(va, np.asarray(faces, dtype=np.int64))


def cone_mesh(base_radius: float, height: float, sides: int = 6) -> MeshData:
    """A convex cone along +z from its base (z = 0) to the tip (z = height)."""
    ang = np.arange(sides) * 2 * np.pi / sides
    ring = np.stack([base_radius * np.cos(ang), base_radius * np.sin(ang), np.zeros(sides)], 1)
    verts = np.vstack([ring, [[0.0, 0.0, height]], [[0.0, 0.0, 0.0]]])
    tip, centre = sides, sides + 1
    faces = [(i, (i + 1) % sides, tip) for i in range(sides)]
    faces += [((i + 1) % sides, i, centre) for i in range(sides)]
    return MeshData(verts, np.asarray(faces, dtype=np.int64))


def _frame_from_z(d: NDArray[np.float64]) -> NDArray[np.float64]:
    """A rotation matrix whose third column is the unit vector d."""
    z = d / np.linalg.norm(d)
    a = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(a, z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


@_shared
def spike_frames(core_radius: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Base positions (42, 3) and rotation matrices (42, 3, 3) of the spiky sphere's cones."""
    dirs = icosphere(1).vertices
    # cones start slightly inside the core so no gap appears between core and spike
    pos = dirs * core_radius * 0.9
    rots = np.stack([_frame_from_z(d) for d in dirs])
    return pos, rots


@_shared
def spike_cone(core_radius: float) -> MeshData:
    """The cone used for every spike (tip at 1.6 × core radius from the centre)."""
    return cone_mesh(0.28 * core_radius, (SPIKE_TIP - 0.9) * core_radius, 6)


@_shared
def spiky_sphere_mesh(core_radius: float) -> MeshData:
    """Visual mesh: icosphere(1) core plus one hexagonal cone per core vertex."""
    core = icosphere(1)
    verts = [core.vertices * core_radius]
    faces = [core.faces]
    cone = spike_cone(core_radius)
    pos, rots = spike_frames(core_radius)
    n = verts[0].shape[0]
    for p, r in zip(pos, rots, strict=True):
        verts.append(cone.vertices @ r.T + p)
        faces.append(cone.faces + n)
        n += cone.vertices.shape[0]
    return MeshData(np.vstack(verts), np.vstack(faces))


@_shared
def rock_mesh(radius: float, seed: int) -> MeshData:
    """A seeded rock: icosphere(3) with Gaussian bumps (3 octaves), squashed (1, 0.8, 0.65)."""
    rng = np.random.default_rng(seed)
    s = icosphere(3)
    v = s.vertices
    r = np.ones(v.shape[0])
    for octave, (n_bumps, amp, width) in enumerate(
        ((6, 0.18, 0.8), (14, 0.08, 0.45), (30, 0.035, 0.25))
    ):
        del octave
        centres = rng.normal(size=(n_bumps, 3))
        centres /= np.linalg.norm(centres, axis=1, keepdims=True)
        signs = rng.choice([-1.0, 1.0], size=n_bumps)
        d2 = ((v[:, None, :] - centres[None, :, :]) ** 2).sum(-1)
        r += (signs * amp * np.exp(-d2 / (2 * width**2))).sum(1)
    verts = v * r[:, None] * np.array([1.0, 0.8, 0.65])
    verts *= radius / np.abs(verts).max()
    return MeshData(verts, s.faces)


def mesh_to_obj(mesh: MeshData, name: str = "mesh") -> str:
    """Wavefront OBJ text with spherical ``vt`` and one normal per face."""
    v = mesh.vertices
    f = mesh.faces
    r = np.linalg.norm(v, axis=1)
    r = np.where(r > 0, r, 1.0)
    u = 0.5 + np.arctan2(v[:, 1], v[:, 0]) / (2 * np.pi)
    w = 0.5 + np.arcsin(np.clip(v[:, 2] / r, -1, 1)) / np.pi
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    nrm = np.cross(b - a, c - a)
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
    lines = [f"o {name}"]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in v]
    lines += [f"vt {x:.6f} {y:.6f}" for x, y in zip(u, w, strict=True)]
    lines += [f"vn {x:.6f} {y:.6f} {z:.6f}" for x, y, z in nrm]
    lines += [
        f"f {i + 1}/{i + 1}/{k + 1} {j + 1}/{j + 1}/{k + 1} {m + 1}/{m + 1}/{k + 1}"
        for k, (i, j, m) in enumerate(f)
    ]
    return "\n".join(lines) + "\n"


#: (id(mesh), stem) → (mesh, OBJ bytes), for the cached meshes above
_OBJ_TEXT: dict[tuple[int, str], tuple[MeshData, bytes]] = {}


def write_content_file(directory: Path, stem: str, suffix: str, data: bytes) -> Path:
    """``directory/STEM_<sha256[:12]>SUFFIX`` holding ``data``, written once (atomic rename).

    The name is content-addressed, so an existing file already holds ``data`` and is kept;
    concurrent writers of the same asset each write their own partial and rename it.

    Raises:
        WriterError: the file cannot be written.
    """
    path = directory / f"{stem}_{short_digest(data)}{suffix}"
    if not path.exists():
        write_atomic(path, lambda fh: fh.write(data))
    return path


class AssetCache:
    """Content-addressed asset files on disk.

    Args:
        root: cache directory (default :func:`default_cache_dir`).
    """

    def __init__(self, root: Path | None = None) -> None:
        self.root = (root or default_cache_dir()) / "assets-v1"

    def _write(self, stem: str, suffix: str, data: bytes) -> Path:
        return write_content_file(self.root, stem, suffix, data)

    def texture_png(self, name: str) -> Path:
        """The PNG of a named texture."""
        return self._write(f"tex_{name}", ".png", _texture_png(name))

    def mesh_obj(self, stem: str, mesh: MeshData) -> Path:
        """An OBJ file for a mesh (its text is built once per mesh object and stem)."""
        key = (id(mesh), stem)
        hit = _OBJ_TEXT.get(key)
        if hit is None or hit[0] is not mesh:
            hit = (mesh, mesh_to_obj(mesh, stem).encode())
            _OBJ_TEXT[key] = hit  # keeps the mesh alive, so its id is never reused
        return self._write(stem, ".obj", hit[1])

    def text(self, stem: str, suffix: str, text: str) -> Path:
        """Any text asset (e.g. the generated URDF)."""
        return self._write(stem, suffix, text.encode())
