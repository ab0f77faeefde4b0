"""Prophesee RAW (EVT 2.0 / EVT 3.0) and DAT: round trips through encoders written here, and
exact agreement with expelliarmus (a declared dev dependency: its absence fails these tests).

The encoders below follow Prophesee's documented layouts word by word and are deliberately
independent of nrtool's decoder (plain Python loops over small inputs).
"""

from __future__ import annotations

import json
import warnings
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from nrtool.core.events import EventArray
from nrtool.core.geometry import SensorGeometry
from nrtool.io import READERS, ReaderWarning, detect_format, open_recording
from nrtool.io.evt import decode_evt2, decode_evt3
from nrtool.io.prophesee import raw as prophesee_raw
from nrtool.io.prophesee import recording as prophesee_recording
from nrtool.io.prophesee.dat import PropheseeDatRecording
from nrtool.io.prophesee.raw import PropheseeRawRecording

Events = tuple[list[int], list[int], list[int], list[int]]


# ------------------------------------------------------------------ encoders (test side)
def evt2_words(
    x: Any,
    y: Any,
    t: Any,
    p: Any,
    triggers: list[tuple[int, int, int]] = (),  # type: ignore[assignment]
) -> bytes:
    """EVT 2.0: a TIME_HIGH (0x8, t bits 33..6) whenever it changes, then CD_ON/CD_OFF words;
    EXT_TRIGGER (0xA) words ``(t, value, id)`` merged in time order."""
    items = [(int(tt), 0, i) for i, tt in enumerate(t)] + [
        (tt, 1, i) for i, (tt, _v, _c) in enumerate(triggers)
    ]
    items.sort(key=lambda a: (a[0], a[1]))
    out: list[int] = []
    th = None
    for tt, kind, i in items:
        if tt >> 6 != th:
            th = tt >> 6
            out.append((0x8 << 28) | (th & 0xFFFFFFF))
        low = tt & 0x3F
        if kind == 0:
            out.append((int(p[i]) << 28) | (low << 22) | (int(x[i]) << 11) | int(y[i]))
        else:
            _t, value, cid = triggers[i]
            out.append((0xA << 28) | (low << 22) | (cid << 8) | value)
    return np.asarray(out, "<u4").tobytes()


def evt3_words(
    x: Any,
    y: Any,
    t: Any,
    p: Any,
    triggers: list[tuple[int, int, int]] = (),  # type: ignore[assignment]
) -> tuple[bytes, Events]:
    """EVT 3.0 from events sorted by t: TIME_HIGH / TIME_LOW / ADDR_Y on change; pixels of one
    (t, y, p) group as VECT_BASE_X + VECT_12 / VECT_8 runs where 2+ fall in a window, ADDR_X
    otherwise. Returns the bytes and the events in emission order (the decoder's order)."""
    groups: dict[tuple[int, int, int], list[int]] = {}
    for xi, yi, ti, pi in zip(x, y, t, p, strict=True):
        groups.setdefault((int(ti), int(yi), int(pi)), []).append(int(xi))
    items: list[tuple[int, int, Any]] = [(k[0], 0, k) for k in groups]
    items += [(tt, 1, (v, c)) for tt, v, c in triggers]
    items.sort(key=lambda a: (a[0], a[1], a[2]))
    out: list[int] = []
    order: Events = ([], [], [], [])
    th = tl = cy = None

    def set_time(tt: int) -> None:
        nonlocal th, tl
        if (tt >> 12) & 0xFFF != th or th is None:
            th = (tt >> 12) & 0xFFF
            out.append((0x8 << 12) | th)
            tl = None
        if tt & 0xFFF != tl:
            tl = tt & 0xFFF
            out.append((0x6 << 12) | tl)

    def emit(xx: int, yy: int, tt: int, pp: int) -> None:
        for lst, v in zip(order, (xx, yy, tt, pp), strict=True):
            lst.append(v)

    for tt, kind, key in items:
        set_time(tt)
        if kind == 1:
            value, cid = key
            out.append((0xA << 12) | (cid << 8) | value)
            continue
        _t, yy, pp = key
        if yy != cy:
            cy = yy
            out.append(yy)  # ADDR_Y, type 0x0
        xs = sorted(set(groups[key]))
        i = 0
        while i < len(xs):
            base = xs[i]
            in12 = [v for v in xs[i:] if v < base + 12]
            if len(in12) >= 2:
                out.append((0x3 << 12) | (pp << 11) | base)  # VECT_BASE_X
                while i < len(xs) and xs[i] < base + 12:
                    window = [v for v in xs[i:] if v < base + 12]
                    width = 8 if all(v < base + 8 for v in window) else 12
                    mask = 0
                    while i < len(xs) and xs[i] < base + width:
                        mask |= 1 << (xs[i] - base)
                        emit(xs[i], yy, tt, pp)
                        i += 1
                    out.append(((0x5 if width == 8 else 0x4) << 12) | mask)
                    base += width  # the next vector continues from the advanced base
                continue
            out.append((0x2 << 12) | (pp << 11) | base)  # ADDR_X
            emit(base, yy, tt, pp)
            i += 1
        # a pixel firing twice at one time: the repeats as single ADDR_X words
        for xi, c in sorted(Counter(groups[key]).items()):
            for _ in range(c - 1):
                out.append((0x2 << 12) | (pp << 11) | xi)
                emit(xi, yy, tt, pp)
    return np.asarray(out, "<u2").tobytes(), order


def dat_bytes(
    x: Any, y: Any, t: Any, p: Any, *, width: int | None = 640, height: int | None = 480
) -> bytes:
    """Prophesee DAT: '%' header, type 0x0C (EventCD), size 8, then (uint32 t, uint32 x|y|p)."""
    head = "% Data file containing CD events\n% Date 2024-01-01 00:00:00\n% Version 2\n"
    if width is not None and height is not None:
        head += f"% Width {width}\n% Height {height}\n"
    rec = np.empty(len(t), [("t", "<u4"), ("w", "<u4")])
    rec["t"] = np.asarray(t, np.int64) & 0xFFFFFFFF
    rec["w"] = (
        np.asarray(x, np.uint32)
        | (np.asarray(y, np.uint32) << 14)
        | (np.asarray(p, np.uint32) << 28)
    )
    return head.encode() + bytes([0x0C, 8]) + rec.tobytes()


def raw_file(path: Path, evt: str, body: bytes, extra: str = "") -> Path:
    fmt = {"2.0": "EVT2", "3.0": "EVT3"}[evt]
    head = (
        f"% camera_integrator_name Prophesee\n% evt {evt}\n"
        f"% format {fmt};height=480;width=640\n% serial_number 00ab12cd\n{extra}% end\n"
    )
    path.write_bytes(head.encode() + body)
    return path


def random_events(
    rng: np.random.Generator, n: int, t0: int = 1000, step: int = 3, w: int = 640, h: int = 480
) -> tuple[Any, Any, Any, Any]:
    t = t0 + np.cumsum(rng.integers(0, step, n))
    return rng.integers(0, w, n), rng.integers(0, h, n), t, rng.integers(0, 2, n)


def read_all(path: Path, chunk_size: int = 1_000_000) -> Any:
    with open_recording(path) as rec:
        parts = list(rec.events(chunk_size=chunk_size))
    assert all(len(c) <= chunk_size for c in parts)
    x = np.concatenate([c.x for c in parts])
    y = np.concatenate([c.y for c in parts])
    t = np.concatenate([c.t for c in parts])
    p = np.concatenate([c.p for c in parts])
    return x, y, t, p


def assert_same(got: Any, want: Any) -> None:
    for g, w, name in zip(got, want, "xytp", strict=True):
        np.testing.assert_array_equal(np.asarray(g, np.int64), np.asarray(w, np.int64), name)


# ------------------------------------------------------------------ EVT 2.0
def test_evt2_roundtrip_exact_across_chunks(tmp_path: Path, rng: np.random.Generator) -> None:
    ev = random_events(rng, 20_000)
    f = raw_file(tmp_path / "a.raw", "2.0", evt2_words(*ev))
    assert detect_format(f) == "prophesee-raw"
    assert_same(read_all(f, chunk_size=777), ev)
    with PropheseeRawRecording(f) as rec:
        (s,) = rec.streams
        assert s.sensor == SensorGeometry(640, 480)
        assert s.t_start_us == int(ev[2][0])
        assert s.msg_type == "Prophesee RAW EVT 2.0"
        assert rec.metadata["serial"] == "00ab12cd"


def test_evt2_triggers_and_34_bit_wrap(tmp_path: Path, rng: np.random.Generator) -> None:
    # the 34-bit EVT 2.0 time (TIME_HIGH's 28 bits << 6) wraps at 2**34 µs (4.77 h)
    ev = random_events(rng, 5000, t0=(1 << 34) - 3000, step=2)
    trig = [(int(ev[2][10]), 1, 3), (int(ev[2][4000]), 0, 3)]
    f = raw_file(tmp_path / "w.raw", "2.0", evt2_words(*ev, triggers=trig))
    assert_same(read_all(f, chunk_size=1000), ev)
    with PropheseeRawRecording(f) as rec:
        tr = rec.read_triggers()
    assert tr["t"].tolist() == [t for t, _, _ in trig]
    assert tr["value"].tolist() == [1, 0]
    assert tr["id"].tolist() == [3, 3]
    # inspect lists the triggers as their own stream with their time range
    from nrtool.io.convert import summarize

    with PropheseeRawRecording(f) as rec:
        trig_info = [s for s in summarize(rec) if s.kind == "triggers"]
    assert len(trig_info) == 1
    assert trig_info[0].count == 2
    assert trig_info[0].msg_type == "EVT 2.0 EXT_TRIGGER"
    assert (trig_info[0].t_start_us, trig_info[0].t_end_us) == (trig[0][0], trig[1][0])


def test_evt2_matches_expelliarmus(tmp_path: Path, rng: np.random.Generator) -> None:
    from expelliarmus import Wizard  # a dev dependency: ImportError fails this test

    ev = random_events(rng, 30_000)
    f = raw_file(tmp_path / "e.raw", "2.0", evt2_words(*ev))
    ref = Wizard(encoding="evt2").read(f)
    assert_same(read_all(f), (ref["x"], ref["y"], ref["t"], ref["p"]))


def test_evt2_events_before_first_time_high_are_dropped(tmp_path: Path) -> None:
    body = evt2_words([5, 6], [7, 8], [100, 101], [1, 0])
    orphan = np.asarray([(1 << 28) | (2 << 11) | 3], "<u4").tobytes()  # CD_ON, no time base
    f = raw_file(tmp_path / "o.raw", "2.0", orphan + body)
    with pytest.warns(ReaderWarning, match="dropped 1 events before the first TIME_HIGH"):
        got = read_all(f)
    assert_same(got, ([5, 6], [7, 8], [100, 101], [1, 0]))


# ------------------------------------------------------------------ EVT 3.0
def test_evt3_roundtrip_vectors_triggers_and_24_bit_wraps(
    tmp_path: Path, rng: np.random.Generator
) -> None:
    # dense bursts (same t and row) make vector words; t crosses 2**24 twice (16.777 s each)
    n = 6000
    t = np.sort(rng.integers((1 << 24) - 2_000_000, 2 * (1 << 24) + 3_000_000, n // 6))
    t = np.repeat(t, 6)
    y = np.repeat(rng.integers(0, 480, n // 6), 6)
    x = (rng.integers(0, 620, n // 6)[:, None] + rng.choice(20, (n // 6, 6))).ravel()
    p = np.repeat(rng.integers(0, 2, n // 6), 6)
    trig = [(int(t[100]), 1, 0), (int(t[3000]), 0, 5)]
    body, order = evt3_words(x, y, t, p, triggers=trig)
    words = np.frombuffer(body, "<u2")
    assert {0x3, 0x4, 0x5, 0x2, 0xA} <= set((words >> 12).tolist())  # all kinds occur
    f = raw_file(tmp_path / "v.raw", "3.0", body)
    assert_same(read_all(f, chunk_size=500), order)
    assert np.all(np.diff(np.asarray(order[2])) >= 0)
    with PropheseeRawRecording(f) as rec:
        tr = rec.read_triggers()
        assert rec.trigger_counts == {"events": 2}
    assert tr.tolist() == [(int(t[100]), 1, 0), (int(t[3000]), 0, 5)]


def test_evt2_decoder_state_carries_across_calls(rng: np.random.Generator) -> None:
    ev = random_events(rng, 3000, t0=(1 << 34) - 500)
    w = np.frombuffer(evt2_words(*ev), "<u4")
    a = decode_evt2(w[:1001])
    b = decode_evt2(w[1001:], a[5])
    assert_same([np.concatenate([a[k], b[k]]) for k in range(4)], ev)


def test_evt3_decoder_state_carries_across_calls(rng: np.random.Generator) -> None:
    ev = random_events(rng, 3000, t0=(1 << 24) - 5000, step=5)
    body, order = evt3_words(*ev)
    w = np.frombuffer(body, "<u2")
    whole = decode_evt3(w)
    a = decode_evt3(w[: len(w) // 3])
    b = decode_evt3(w[len(w) // 3 :], a[5])
    for k in range(4):
        np.testing.assert_array_equal(np.concatenate([a[k], b[k]]), whole[k])
    assert_same(whole[:4], order)


def test_evt3_matches_expelliarmus_without_triggers(
    tmp_path: Path, rng: np.random.Generator
) -> None:
    from expelliarmus import Wizard  # a dev dependency: ImportError fails this test

    # expelliarmus 1.1.12 also adds 4096 µs whenever TIME_LOW decreases, even right after
    # the TIME_HIGH that the EVT 3.0 format sends for that step (it then reads such streams
    # 4096 µs late); a stream whose TIME_LOW never decreases reads the same under both rules
    n = 12_000
    th = np.sort(rng.integers(2, 2000, n // 4))
    tl = np.sort(rng.integers(0, 4096, n // 4))
    t = np.repeat(th * 4096 + tl, 4)
    y = np.repeat(rng.integers(0, 480, n // 4), 4)
    x = (rng.integers(0, 620, n // 4)[:, None] + rng.choice(16, (n // 4, 4))).ravel()
    p = np.repeat(rng.integers(0, 2, n // 4), 4)
    body, order = evt3_words(x, y, t, p)
    f = raw_file(tmp_path / "x.raw", "3.0", body)
    ref = Wizard(encoding="evt3").read(f)
    got = read_all(f)
    assert_same(got, (ref["x"], ref["y"], ref["t"], ref["p"]))
    assert_same(got, order)


# ------------------------------------------------------------------ one-pass path vs chunker
# A whole-stream read decodes in one pass and builds the chunks itself; a windowed read goes
# through the EventChunker. ``start_us=0`` keeps every event (times are >= 0) but takes the
# chunker path, so the two must agree chunk for chunk and warning for warning.
def chunks_and_warnings(
    path: Path, chunk_size: int, *, chunker: bool
) -> tuple[list[Any], list[str]]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with open_recording(path) as rec:
            kw: dict[str, Any] = {"start_us": 0} if chunker else {}
            parts = list(rec.events(chunk_size=chunk_size, **kw))
    return parts, [str(w.message) for w in caught]


def assert_paths_agree(path: Path, chunk_size: int) -> tuple[list[Any], list[str]]:
    fast, w_fast = chunks_and_warnings(path, chunk_size, chunker=False)
    ref, w_ref = chunks_and_warnings(path, chunk_size, chunker=True)
    assert [len(c) for c in fast] == [len(c) for c in ref]
    for a, b in zip(fast, ref, strict=True):
        assert a.equals(b)
        EventArray(a.x, a.y, a.t, a.p, a.sensor)  # every chunk is a valid EventArray
    assert w_fast == w_ref
    t = np.concatenate([c.t for c in fast]) if fast else np.empty(0, np.int64)
    assert np.all(np.diff(t) >= 0)  # ordered across chunks too
    return fast, w_fast


def evt2_any_order(x: Any, y: Any, t: Any, p: Any) -> bytes:
    """EVT 2.0 of events in the order given (a TIME_HIGH whenever t >> 6 changes, also back)."""
    out: list[int] = []
    th = None
    for xi, yi, ti, pi in zip(x, y, t, p, strict=True):
        if int(ti) >> 6 != th:
            th = int(ti) >> 6
            out.append((0x8 << 28) | (th & 0xFFFFFFF))
        out.append((int(pi) << 28) | ((int(ti) & 0x3F) << 22) | (int(xi) << 11) | int(yi))
    return np.asarray(out, "<u4").tobytes()


def test_evt2_disorder_and_outside_events_match_the_chunker(
    tmp_path: Path, rng: np.random.Generator
) -> None:
    n = 6000
    t = 5000 + np.cumsum(rng.integers(0, 4, n))
    t[::300] -= 700  # steps back: re-sorted within a chunk, clamped across chunk boundaries
    t[rng.choice(n, 40)] -= 5  # time-low steps back inside one TIME_HIGH
    x, y = rng.integers(0, 700, n), rng.integers(0, 500, n)  # some outside 640 x 480
    f = raw_file(tmp_path / "d.raw", "2.0", evt2_any_order(x, y, t, rng.integers(0, 2, n)))
    for chunk_size in (1, 7, 256, 1000, 10_000):
        _parts, msgs = assert_paths_agree(f, chunk_size)
        joined = " | ".join(msgs)
        assert "outside the 640x480 sensor" in joined
        assert "re-sorted" in joined or chunk_size == 1
        if chunk_size in (256, 1000):
            assert "clamped" in joined
    # the dropped count is the chunker's: every event outside the sensor
    outside = int(np.count_nonzero((x >= 640) | (y >= 480)))
    assert any(f"dropped {outside} events outside" in m for m in msgs)


def test_evt2_clean_stream_is_built_trusted_and_read_only(
    tmp_path: Path, rng: np.random.Generator
) -> None:
    import dataclasses

    # the trusted constructor sets every field of EventArray: a new field must fail here
    assert [fl.name for fl in dataclasses.fields(EventArray)] == ["x", "y", "t", "p", "sensor"]
    ev = random_events(rng, 5000)
    f = raw_file(tmp_path / "c.raw", "2.0", evt2_words(*ev))
    parts, msgs = assert_paths_agree(f, 999)
    assert msgs == []
    for c in parts:
        assert not (c.x.flags.writeable or c.y.flags.writeable or c.t.flags.writeable)
        assert not c.p.flags.writeable
        assert c.sensor == SensorGeometry(640, 480)
    assert [len(c) for c in parts] == [999] * 5 + [5]


def evt3_vector_stream() -> bytes:
    """EVT 3.0 with VECT_12 / VECT_8 runs straddling the sensor edge (x 630..649 at 640 wide),
    ADDR_Y rows past the bottom, and TIME_HIGH stepping back (no wrap)."""
    w: list[int] = []
    for k in range(400):
        th = 10 + k - (30 if k % 97 == 96 else 0)
        w += [(0x8 << 12) | th, (0x6 << 12) | (k * 7 % 4096)]
        w.append(470 + k % 15)  # ADDR_Y: rows 480.. are outside
        w.append((0x3 << 12) | ((k & 1) << 11) | (600 + k % 40))  # VECT_BASE_X
        w += [(0x4 << 12) | 0xFFF, (0x5 << 12) | 0xA5]  # 12 then 4 pixels
        w.append((0x2 << 12) | (1 << 11) | (k % 650))  # one ADDR_X
    return np.asarray(w, "<u2").tobytes()


def test_evt3_vectors_across_chunks_and_the_edge_match_the_chunker(tmp_path: Path) -> None:
    f = raw_file(tmp_path / "v.raw", "3.0", evt3_vector_stream())
    for chunk_size in (1, 5, 11, 12, 13, 500, 100_000):
        parts, msgs = assert_paths_agree(f, chunk_size)
        assert all(len(c) == chunk_size for c in parts[:-1])
        assert any("outside the 640x480 sensor" in m for m in msgs)


def test_triggers_beyond_one_buffer_are_all_counted(
    tmp_path: Path, rng: np.random.Generator, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(prophesee_raw, "TRIGGER_BUFFER", 3)  # many refills of the trigger buffer
    ev = random_events(rng, 3000)
    trig = [(int(ev[2][i]), i % 2, 1) for i in range(0, 3000, 150)]
    f = raw_file(tmp_path / "t.raw", "2.0", evt2_words(*ev, triggers=trig))
    with PropheseeRawRecording(f) as rec:
        assert_same(read_all(f, chunk_size=400), ev)
        list(rec.events(chunk_size=400))
        assert rec.trigger_counts == {"events": len(trig)}
        assert rec.trigger_ranges["events"] == (trig[0][0], trig[-1][0])
        assert rec.read_triggers()["t"].tolist() == [t for t, _, _ in trig]


def test_raw_header_longer_than_the_first_read(tmp_path: Path, rng: np.random.Generator) -> None:
    ev = random_events(rng, 300)
    pad = "% comment " + "x" * 60 + "\n"
    extra = pad * (2 * prophesee_recording.FIRST_READ_BYTES // len(pad))  # ~128 kB of '%' lines
    f = raw_file(tmp_path / "h.raw", "2.0", evt2_words(*ev), extra=extra)
    with PropheseeRawRecording(f) as rec:
        assert rec.data_start > prophesee_recording.FIRST_READ_BYTES
        assert rec.header.fields["serial_number"] == "00ab12cd"
    assert_same(read_all(f), ev)


# ------------------------------------------------------------------ DAT
def test_dat_roundtrip_and_uint32_wrap(tmp_path: Path, rng: np.random.Generator) -> None:
    ev = random_events(rng, 10_000, t0=(1 << 32) - 9000, step=3)
    f = tmp_path / "a.dat"
    f.write_bytes(dat_bytes(*ev))
    assert detect_format(f) == "prophesee-dat"
    assert_same(read_all(f, chunk_size=999), ev)
    with PropheseeDatRecording(f) as rec:
        assert rec.sensor == SensorGeometry(640, 480)
        assert rec.streams[0].msg_type == "Prophesee DAT EventCD"


def test_dat_matches_expelliarmus(tmp_path: Path, rng: np.random.Generator) -> None:
    from expelliarmus import Wizard  # a dev dependency: ImportError fails this test

    ev = random_events(rng, 20_000)
    f = tmp_path / "e.dat"
    f.write_bytes(dat_bytes(*ev))
    ref = Wizard(encoding="dat").read(f)
    assert_same(read_all(f), (ref["x"], ref["y"], ref["t"], ref["p"]))
    assert_same(read_all(f), ev)


def test_dat_without_geometry_takes_it_from_the_data(
    tmp_path: Path, rng: np.random.Generator
) -> None:
    ev = random_events(rng, 500, w=304, h=240)  # the ATIS / Gen1 automotive array
    f = tmp_path / "g.dat"
    f.write_bytes(dat_bytes(*ev, width=None, height=None))
    rec = PropheseeDatRecording(f)
    with pytest.warns(ReaderWarning, match="no sensor geometry in the header"):
        g = rec.sensor
    assert g.width == int(np.max(ev[0])) + 1
    assert g.height == int(np.max(ev[1])) + 1


def test_dat_trigger_type_is_refused_by_name(tmp_path: Path) -> None:
    f = tmp_path / "trig.dat"
    f.write_bytes(b"% Version 2\n" + bytes([0x0E, 8]) + b"\x00" * 16)
    with pytest.raises(Exception, match="EventExtTrigger"):
        open_recording(f)


# ------------------------------------------------------------------ headers and geometry
@pytest.mark.parametrize(
    ("header", "want"),
    [
        ("% evt 3.0\n% format EVT3;height=720;width=1280\n% end\n", (1280, 720)),
        ("% evt 3.0\n% geometry 320x320\n", (320, 320)),
        ("% evt 3.0\n% plugin_name hal_plugin_imx636_evk4\n", (1280, 720)),
        ("% evt 3.0\n% plugin_name hal_plugin_gen31_fx3\n", (640, 480)),
    ],
)
def test_raw_geometry_from_the_header(tmp_path: Path, header: str, want: tuple[int, int]) -> None:
    body, _ = evt3_words([1, 2], [3, 3], [10, 10], [1, 1])
    f = tmp_path / "h.raw"
    f.write_bytes(header.encode() + body)
    with PropheseeRawRecording(f) as rec:
        assert (rec.sensor.width, rec.sensor.height) == want


def test_window_and_registry(tmp_path: Path, rng: np.random.Generator) -> None:
    assert "prophesee-raw" in READERS.names() and "prophesee-dat" in READERS.names()
    ev = random_events(rng, 5000)
    f = raw_file(tmp_path / "win.raw", "2.0", evt2_words(*ev))
    t = np.asarray(ev[2])
    a, b = int(t[1000]), int(t[3000])
    with open_recording(f) as rec:
        part = rec.read_events(start_us=a, stop_us=b)
    keep = (t >= a) & (t < b)
    assert_same((part.x, part.y, part.t, part.p), tuple(np.asarray(v)[keep] for v in ev))


# ------------------------------------------------------------------ CLI
def test_cli_inspect_and_convert(cli: Any, tmp_path: Path, rng: np.random.Generator) -> None:
    ev = random_events(rng, 4000)
    f = raw_file(tmp_path / "c.raw", "3.0", evt3_words(*ev)[0])
    code, out, err = cli("inspect", "--json", f)
    assert code == 0, err
    obj = json.loads(out)
    (s,) = obj["streams"]
    assert obj["format"] == "prophesee-raw"
    assert s["count"] == 4000
    assert s["n_on"] == int(np.count_nonzero(ev[3]))
    assert (s["width"], s["height"]) == (640, 480)
    code, _out, err = cli("convert", f, "-o", tmp_path / "c.h5")
    assert code == 0, err
    with open_recording(tmp_path / "c.h5") as rec:
        back = rec.read_events()
    assert len(back) == 4000
