import struct
import zlib

import numpy as np
import pytest

from nrtool.sim import AssetCache, World
from nrtool.sim._pybullet import pb
from nrtool.sim.assets import (
    TEXTURES,
    buckyball_mesh,
    encode_png,
    icosphere,
    mesh_to_obj,
    rock_mesh,
    spiky_sphere_mesh,
    texture,
)


def _decode_png(data: bytes) -> np.ndarray:
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, idat, w, h = 8, b"", 0, 0
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos : pos + 4])
        tag = data[pos + 4 : pos + 8]
        body = data[pos + 8 : pos + 8 + n]
        if tag == b"IHDR":
            w, h = struct.unpack(">II", body[:8])
        elif tag == b"IDAT":
            idat += body
        pos += 12 + n
    raw = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, 1 + w * 3)
    assert np.all(raw[:, 0] == 0)
    return raw[:, 1:].reshape(h, w, 3)


def test_png_roundtrip(rng):
    img = rng.integers(0, 256, size=(7, 5, 3), dtype=np.uint8)
    np.testing.assert_array_equal(_decode_png(encode_png(img)), img)


def test_textures_are_deterministic_and_coarse():
    for name in TEXTURES:
        a, b = texture(name), texture(name)
        assert a.shape == (256, 256, 3)
        np.testing.assert_array_equal(a, b)
    with pytest.raises(KeyError, match="unknown texture"):
        texture("plaid")


def test_buckyball_is_a_truncated_icosahedron():
    m = buckyball_mesh(1.0)
    unique = np.unique(np.round(m.vertices, 9), axis=0)
    assert len(unique) == 60
    np.testing.assert_allclose(np.linalg.norm(unique, axis=1), 1.0)
    assert len(m.faces) == 12 * 3 + 20 * 4  # fan-triangulated pentagons and hexagons
    a, b, c = (m.vertices[m.faces[:, i]] for i in range(3))
    assert np.all((np.cross(b - a, c - a) * (a + b + c)).sum(1) > 0)  # outward


def test_icosphere_and_spiky_and_rock():
    assert len(icosphere(1).vertices) == 42
    assert len(icosphere(3).vertices) == 642
    s = spiky_sphere_mesh(0.05)
    assert np.linalg.norm(s.vertices, axis=1).max() == pytest.approx(0.08)
    r1, r2, r3 = rock_mesh(0.09, 3), rock_mesh(0.09, 3), rock_mesh(0.09, 4)
    np.testing.assert_array_equal(r1.vertices, r2.vertices)
    assert not np.array_equal(r1.vertices, r3.vertices)
    assert np.abs(r1.vertices).max() == pytest.approx(0.09)


@pytest.mark.sim
def test_cache_files_load_in_pybullet(tmp_path):
    cache = AssetCache(tmp_path)
    png = cache.texture_png("brick")
    assert png == cache.texture_png("brick")  # content-addressed
    obj = cache.mesh_obj("buckyball", buckyball_mesh(0.09))
    assert "vt " in obj.read_text()
    assert mesh_to_obj(buckyball_mesh(1.0)).count("\nf ") == 116
    with World() as world:
        assert pb.loadTexture(str(png), physicsClientId=world.cid) >= 0
        assert pb.createVisualShape(pb.GEOM_MESH, fileName=str(obj), physicsClientId=world.cid) >= 0
    assert not [p for p in tmp_path.rglob(".*") if p.name.endswith((".tmp", ".partial"))]
