"""Crafted HDF5 inputs (issue 9): one ReaderError line naming the file and the field, no traceback.

Every file is generated here from a valid nrtool HDF5 file (or a foreign layout) and then
damaged with h5py; each case runs through the library reader, ``nrtool inspect`` and
``nrtool convert``.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from nrtool.core import EventArray, SensorGeometry
from nrtool.errors import ReaderError
from nrtool.io import open_recording
from nrtool.io._chunks import EventChunker, ReaderWarning
from nrtool.io.hdf5 import read_events_h5, write_events_h5
from nrtool.io.hdf5.checks import MAX_COMPRESSION_RATIO

SENSOR = SensorGeometry(64, 48)
N = 2000


def _events(n: int = N, span_us: int = 200_000) -> EventArray:
    rng = np.random.default_rng(7)
    t = np.sort(rng.integers(0, span_us, n)).astype(np.int64) + 1_000_000
    return EventArray.from_arrays(
        rng.integers(0, SENSOR.width, n),
        rng.integers(0, SENSOR.height, n),
        t,
        rng.integers(0, 2, n),
        SENSOR,
    )


def _good(path: Path) -> Path:
    write_events_h5(path, _events())
    return path


def _replace(name: str, data: Any, **kw: Any) -> Callable[[h5py.File], None]:
    def edit(h5: h5py.File) -> None:
        del h5[name]
        h5.create_dataset(name, data=data, **kw)

    return edit


def _attr(name: str, value: Any) -> Callable[[h5py.File], None]:
    def edit(h5: h5py.File) -> None:
        h5.attrs[name] = value

    return edit


def _col(name: str, k: int = 100, v: int = 7) -> Callable[[h5py.File], None]:
    def edit(h5: h5py.File) -> None:
        h5[f"events/{name}"][k] = v

    return edit


def _delete(name: str) -> Callable[[h5py.File], None]:
    def edit(h5: h5py.File) -> None:
        del h5[name]

    return edit


def _huge(h5: h5py.File) -> None:
    # 10¹² rows declared, no chunk written: every read would return the fill value
    del h5["events/t"]
    h5["events"].create_dataset(
        "t", shape=(10**12,), maxshape=(None,), dtype=np.int64, chunks=(1 << 16,)
    )
    for k in ("x", "y", "p"):
        dt = h5[f"events/{k}"].dtype
        del h5[f"events/{k}"]
        h5["events"].create_dataset(k, shape=(10**12,), dtype=dt, chunks=(1 << 16,))


def _huge_filled(h5: h5py.File) -> None:
    # every chunk written, but compressed far beyond any real data (zstd on zeros)
    import hdf5plugin

    for k in ("x", "y", "t", "p"):
        dt = h5[f"events/{k}"].dtype
        del h5[f"events/{k}"]
        h5["events"].create_dataset(
            k, data=np.zeros(1 << 24, dt), chunks=(1 << 22,), **hdf5plugin.Zstd(clevel=19)
        )


CASES: dict[str, tuple[Callable[[h5py.File], None], str]] = {
    "format_version-float": (_attr("format_version", 1.5), "format_version"),
    "format_version-str": (_attr("format_version", "one"), "format_version"),
    "width-str": (_attr("width", "wide"), "width"),
    "width-float": (_attr("width", 64.5), "width"),
    "width-0": (_attr("width", 0), "width"),
    "height-1e9": (_attr("height", 10**9), "height"),
    "width-array": (_attr("width", np.array([64, 64])), "width"),
    "missing-t": (_delete("events/t"), "events/t"),
    "missing-p": (_delete("events/p"), "events/p"),
    "float-x": (_replace("events/x", np.zeros(N, np.float32)), "events/x"),
    "float-t": (_replace("events/t", np.linspace(0, 1, N)), "events/t"),
    "2d-y": (_replace("events/y", np.zeros((N, 2), np.uint16)), "events/y"),
    "string-p": (_replace("events/p", np.array([b"a"] * N)), "events/p"),
    "short-p": (_replace("events/p", np.zeros(N - 5, np.uint8)), "events/p"),
    # value damage (below): found while reading, so inspect (metadata only) does not see it
    "x-outside": (_col("x", v=SENSOR.width), "events/x"),
    "y-outside": (_col("y", v=60_000), "events/y"),
    "x-negative": (_replace("events/x", np.full(N, -3, np.int32)), "events/x"),
    "p-7": (_col("p", v=7), "events/p"),
    "t-uint64-huge": (_replace("events/t", np.full(N, 2**63 + 5, np.uint64)), "events/t"),
    "huge-declared": (_huge, "events/"),
    "huge-compressed": (_huge_filled, "events/"),
    "frames-missing-t": (
        lambda h5: h5.create_group("frames").create_dataset("data", data=np.zeros((2, 4, 4))),
        "frames/",
    ),
}


VALUE_CASES = {"x-outside", "y-outside", "x-negative", "p-7", "t-uint64-huge"}


def _craft(tmp_path: Path, case: str) -> tuple[Path, str]:
    p = _good(tmp_path / f"{case}.h5")
    edit, field = CASES[case]
    with h5py.File(p, "a") as h5:
        edit(h5)
    return p, field


def _read_all(p: Path) -> None:
    with open_recording(p) as rec:
        for s in rec.streams:
            if s.kind == "events":
                for _ in rec.events(s.name):
                    pass


@pytest.mark.parametrize("case", sorted(CASES))
def test_crafted_nrtool_hdf5_is_one_line(tmp_path: Path, case: str, cli: Any) -> None:
    p, field = _craft(tmp_path, case)
    with pytest.raises(ReaderError) as ei:
        _read_all(p)
    text = str(ei.value)
    assert str(p) in text and field in text, text
    assert "\n" not in text
    code, _, err = cli("inspect", p)
    assert "Traceback" not in err
    if case not in VALUE_CASES:
        assert code == 1, err
        assert str(p.name) in err and field in err, err
    out = tmp_path / "out.h5"
    code, _, err = cli("convert", p, "-o", out)
    assert code == 1, err
    assert "Traceback" not in err and field in err, err
    assert not out.exists()
    assert not list(tmp_path.glob(".out.h5.*"))


def test_huge_declared_dataset_is_refused_fast_under_the_memory_cap(
    tmp_path: Path, run_capped: Any
) -> None:
    p, _ = _craft(tmp_path, "huge-declared")
    assert p.stat().st_size < 200_000
    for argv in (["inspect", p], ["convert", p, "-o", tmp_path / "o.h5"]):
        r = run_capped(argv=argv, timeout=60)
        assert r.returncode == 1, r.stderr
        assert "Traceback" not in r.stderr
        assert "events/" in r.stderr and str(p) in r.stderr
        assert "chunks are written" in r.stderr
    assert not (tmp_path / "o.h5").exists()
    assert not list(tmp_path.glob(".o.h5.*"))


def test_compression_bound_lets_real_constant_columns_through(tmp_path: Path) -> None:
    # a real recording can hold an all-OFF p column: gzip compresses it ~1000:1
    ev = _events(1 << 20, span_us=10**9)
    ev = EventArray(ev.x, ev.y, ev.t, np.zeros(len(ev), np.uint8), SENSOR)
    p = tmp_path / "off.h5"
    from nrtool.io.hdf5 import Hdf5EventWriter

    with Hdf5EventWriter(p, SENSOR, compression="gzip") as w:
        w.write_events(ev)
    with h5py.File(p) as h5:
        d = h5["events/p"]
        assert d.nbytes / d.id.get_storage_size() < MAX_COMPRESSION_RATIO
    assert read_events_h5(p).equals(ev)


# ------------------------------------------------------------------ external data (security)
def _secret(tmp_path: Path) -> Path:
    s = tmp_path / "secret.bin"
    s.write_bytes(b"TOP-SECRET" * 100)
    return s


def _external_storage(h5: h5py.File, secret: Path) -> None:
    del h5["events/x"]
    h5["events"].create_dataset(
        "x", shape=(N,), dtype=np.uint16, external=[(str(secret), 0, 2 * N)]
    )


def _virtual(h5: h5py.File, secret: Path) -> None:
    other = secret.with_suffix(".h5")
    with h5py.File(other, "w") as o:
        o["x"] = np.zeros(N, np.uint16)
    layout = h5py.VirtualLayout(shape=(N,), dtype=np.uint16)
    layout[:] = h5py.VirtualSource(str(other), "x", shape=(N,))
    del h5["events/x"]
    h5["events"].create_virtual_dataset("x", layout)


def _external_link(h5: h5py.File, secret: Path) -> None:
    other = secret.with_suffix(".h5")
    with h5py.File(other, "w") as o:
        o["x"] = np.zeros(N, np.uint16)
    del h5["events/x"]
    h5["events/x"] = h5py.ExternalLink(str(other), "x")


@pytest.mark.parametrize(
    ("edit", "word"),
    [(_external_storage, "external storage"), (_virtual, "virtual"), (_external_link, "link")],
)
@pytest.mark.parametrize("layout", ["nrtool", "dsec"])
def test_external_data_is_refused(
    tmp_path: Path, cli: Any, edit: Callable[[h5py.File, Path], None], word: str, layout: str
) -> None:
    secret = _secret(tmp_path)
    p = _good(tmp_path / "ext.h5")
    with h5py.File(p, "a") as h5:
        if layout == "dsec":
            del h5.attrs["format"]
        edit(h5, secret)
    with pytest.raises(ReaderError, match=word) as ei:
        _read_all(p)
    assert str(p) in str(ei.value) and "x" in str(ei.value)
    out = tmp_path / "out.h5"
    code, _, err = cli("convert", p, "-o", out)
    assert code == 1 and word in err and "Traceback" not in err, err
    assert not out.exists()


# ------------------------------------------------------------------ foreign layouts
def _dsec(path: Path, **over: Any) -> Path:
    ev = _events()
    cols = {"x": ev.x, "y": ev.y, "t": (ev.t - 1_000_000).astype(np.uint32), "p": ev.p}
    cols.update(over)
    with h5py.File(path, "w") as h5:
        g = h5.create_group("events")
        for k, v in cols.items():
            g[k] = v
        h5["t_offset"] = np.int64(1_000_000)
        h5.attrs["width"] = SENSOR.width
        h5.attrs["height"] = SENSOR.height
    return path


@pytest.mark.parametrize(
    ("over", "field"),
    [
        ({"x": np.zeros(N, np.float64)}, "events/x"),
        ({"t": np.zeros((N, 2), np.uint32)}, "events/t"),
        ({"p": np.zeros(N - 1, np.uint8)}, "events/p"),
        ({"y": np.array([b"q"] * N)}, "events/y"),
    ],
)
def test_crafted_dsec_is_one_line(
    tmp_path: Path, cli: Any, over: dict[str, Any], field: str
) -> None:
    p = _dsec(tmp_path / "d.h5", **over)
    with pytest.raises(ReaderError) as ei:
        _read_all(p)
    assert str(p) in str(ei.value) and field in str(ei.value)
    code, _, err = cli("inspect", p)
    assert code == 1 and field in err and "Traceback" not in err, err


@pytest.mark.parametrize("attrs", [{"width": "x"}, {"width": 0}, {"height": 10**9}])
def test_dsec_bad_sensor_attribute_is_one_line(tmp_path: Path, attrs: dict[str, Any]) -> None:
    p = _dsec(tmp_path / "d.h5")
    with h5py.File(p, "a") as h5:
        h5.attrs.update(attrs)
    with pytest.raises(ReaderError, match=next(iter(attrs))):
        _read_all(p)


def test_v2e_table_with_nan_time_and_mvsec_bad_shapes(tmp_path: Path, cli: Any) -> None:
    p = tmp_path / "mv.h5"
    rows = np.zeros((10, 4))
    rows[:, 2] = np.linspace(0, 1, 10)
    rows[5, 2] = np.nan
    with h5py.File(p, "w") as h5:
        h5["events"] = rows
        h5["image1"] = np.zeros((4, 4), np.uint8)
        h5["start"] = 0.0
    with pytest.raises(ReaderError, match="events"):
        _read_all(p)
    q = tmp_path / "mv3.h5"
    with h5py.File(q, "w") as h5:
        h5["events"] = np.zeros((10, 3))
    code, _, err = cli("inspect", q)
    assert code == 1 and "Traceback" not in err, err


def test_foreign_negative_coordinates_are_dropped_not_wrapped(tmp_path: Path) -> None:
    rows = np.zeros((10, 4))
    rows[:, 0] = [-1, 0, 1, 2, 3, 4, 5, 6, 7, 8]
    rows[:, 2] = np.linspace(0, 1, 10)
    p = tmp_path / "mv.h5"
    with h5py.File(p, "w") as h5:
        h5["events"] = rows
        h5["image1"] = np.zeros((4, 16), np.uint8)
        h5["start"] = 0.0
    with pytest.warns(ReaderWarning, match="dropped 1 events"):
        ev = open_recording(p).read_events()
    assert len(ev) == 9 and int(ev.x.max()) == 8


# ------------------------------------------------------------------ ms_to_idx and order
@pytest.mark.parametrize(
    "damage",
    ["zeros", "huge", "decreasing", "shifted", "float", "one-bad-entry"],
)
def test_damaged_ms_index_warns_and_falls_back(tmp_path: Path, cli: Any, damage: str) -> None:
    p = _good(tmp_path / "e.h5")
    ev = read_events_h5(p)
    with h5py.File(p, "a") as h5:
        idx = np.asarray(h5["events/ms_to_idx"][()])
        if damage == "zeros":
            new: Any = np.zeros_like(idx)
        elif damage == "huge":
            new = np.full_like(idx, 10**15)
        elif damage == "decreasing":
            new = idx[::-1].copy()
        elif damage == "shifted":
            new = np.minimum(idx + 50, N)
        elif damage == "float":
            new = idx.astype(np.float64)
        else:
            new = idx.copy()
            new[77] = new[78]  # still monotone, wrong; the probes do not look at it
        del h5["events/ms_to_idx"]
        h5["events/ms_to_idx"] = new
    t0 = int(ev.t[0])
    a, b = t0 + 77_010, t0 + 120_000
    with pytest.warns(ReaderWarning, match=r"ms_to_idx is damaged") as rec:
        got = read_events_h5(p, a, b)
    assert got.equals(ev.window(a, b)) and len(got) > 100
    assert all(str(p) in str(w.message) for w in rec if w.category is ReaderWarning)
    out = tmp_path / "w.h5"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code, _, err = cli("convert", p, "-o", out, "--start", "0.07701", "--stop", "0.12")
    assert code == 0, err
    # the CLI prints reader warnings as lines (or leaves them to Python's warning machinery)
    assert "ms_to_idx is damaged" in err + " ".join(str(w.message) for w in caught)
    assert read_events_h5(out).equals(ev.window(a, b))


def test_intact_ms_index_does_not_warn(tmp_path: Path) -> None:
    p = _good(tmp_path / "e.h5")
    ev = read_events_h5(p)
    a, b = int(ev.t[0]) + 50_000, int(ev.t[0]) + 150_000
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert read_events_h5(p, a, b).equals(ev.window(a, b))


def test_non_monotonic_nrtool_hdf5_is_resorted_with_count(tmp_path: Path) -> None:
    p = _good(tmp_path / "e.h5")
    ev = read_events_h5(p)
    t = ev.t.copy()
    t[[10, 11, 12]] = t[[12, 10, 11]]
    t[500] = t[900] + 1  # one event far ahead: 400 events behind it are out of order
    with h5py.File(p, "a") as h5:
        h5["events/t"][:] = t
        del h5["events/ms_to_idx"]
    with pytest.warns(ReaderWarning, match=r"\d+ events out of time order were re-sorted"):
        got = read_events_h5(p)
    assert len(got) == N and bool(np.all(np.diff(got.t) >= 0))


def test_chunker_counts_out_of_order_events() -> None:
    t = np.array([0, 5, 3, 4, 9, 1, 10], np.int64)
    z = np.zeros(len(t), np.uint16)
    ch = EventChunker(SENSOR, 100, source="src")
    with pytest.warns(ReaderWarning, match=r"^src: 3 events out of time order were re-sorted$"):
        out = [*ch.push(z, z, t, np.ones(len(t), np.uint8)), *ch.finish()]
    assert out[0].t.tolist() == sorted(t.tolist())


def test_chunker_polarity_over_one_and_negative_coordinates() -> None:
    t = np.arange(4, dtype=np.int64)
    x = np.array([-1, 0, 1, 2], np.int64)
    ch = EventChunker(SENSOR, 100, source="s")
    with (
        pytest.warns(ReaderWarning, match="dropped 1 events"),
        pytest.warns(ReaderWarning, match="1 events with a polarity above 1"),  # the kept 7
    ):
        out = [*ch.push(x, x, t, np.array([7, 0, 1, 7], np.uint8)), *ch.finish()]
    assert out[0].p.tolist() == [0, 1, 1] and out[0].x.tolist() == [0, 1, 2]


def test_event_utils_frames_out_of_order_warn(tmp_path: Path) -> None:
    p = tmp_path / "eu.h5"
    with h5py.File(p, "w") as h5:
        g = h5.create_group("events")
        g["xs"] = np.zeros(5, np.int16)
        g["ys"] = np.zeros(5, np.int16)
        g["ts"] = np.linspace(0, 1, 5)
        g["ps"] = np.ones(5, bool)
        ig = h5.create_group("images")
        for k, ts in enumerate([0.3, 0.1, 0.2]):
            ig.create_dataset(f"image{k:09d}", data=np.zeros((4, 6), np.uint8))
            ig[f"image{k:09d}"].attrs["timestamp"] = ts
    with pytest.warns(ReaderWarning, match="2 frames out of time order were re-sorted"):
        rec = open_recording(p)
    with rec:
        assert rec.read_frames().t.tolist() == [100_000, 200_000, 300_000]


# ----------------------------------------------------------------- damaged bytes, not crafted


def _damage_chunk(path: Path, dataset: str, fill: bytes) -> None:
    """Overwrite the middle of the first stored chunk of ``dataset`` with ``fill`` bytes."""
    with h5py.File(path) as h5:
        info = h5[dataset].id.get_chunk_info(0)
    with path.open("r+b") as fh:
        fh.seek(info.byte_offset + info.size // 3)
        fh.write(fill * (info.size // 3))


@pytest.mark.parametrize("fill", [b"\x00", b"\xff", b"\x5a"], ids=["zeros", "ones", "noise"])
def test_damaged_compressed_chunk_is_one_line_naming_the_file(
    tmp_path: Path, fill: bytes, cli: Any
) -> None:
    # flipped bytes inside a gzip chunk: HDF5 says "filter returned failure during read",
    # with no file name; nrtool names the file and what it was reading (harness case
    # hdf5.flip-body-1 / zero-range / ff-range)
    p = tmp_path / "d.h5"
    write_events_h5(p, _events(), compression="gzip")
    _damage_chunk(p, "events/t", fill)
    for args in (("inspect", p), ("convert", p, "-o", tmp_path / "o.h5", "-q")):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ReaderWarning)
            code, _, err = cli(*args)
        lines = [ln for ln in err.splitlines() if ln.startswith("error:")]
        if code == 0:  # the damaged chunk was not needed (inspect reads t[0] and t[-1] only)
            assert not lines
            continue
        assert code == 1, err
        assert len(lines) == 1 and "d.h5" in lines[0], err
        assert "Traceback" not in err
    assert not list(tmp_path.glob(".*partial"))
