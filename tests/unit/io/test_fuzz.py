"""Hypothesis fuzzing of the header, packet, chunk and message parsers.

Every parser must either read (possibly with a ReaderWarning naming the damage) or raise a
one-line ReaderError (ValueError for the pure message decoders) — never another exception,
never a hang.
"""

from __future__ import annotations

import contextlib
import struct
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nrtool.errors import ReaderError
from nrtool.io import ReaderWarning, open_recording
from nrtool.io.ros import (
    decode_compressed_image,
    decode_event_array,
    decode_evt3,
    decode_image,
    decode_libcaer_cmp,
    parse_event_packet,
)

FUZZ = settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


def _read_all(path):
    """Open and fully read a recording; only ReaderError may escape."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ReaderWarning)
        try:
            with open_recording(path) as rec:
                for s in rec.streams:
                    if s.kind == "events":
                        for ev in rec.events(s.name, chunk_size=1000):
                            assert len(ev) <= 1000
                    elif s.kind == "frames":
                        for _ in rec.frames(s.name):
                            pass
        except ReaderError as err:
            assert "\n" not in str(err)  # noqa: PT017 - any ReaderError is fine, if one line


@FUZZ
@given(body=st.binary(max_size=600), lf=st.booleans())
def test_aedat2_header_and_body(tmp_path, body, lf):
    nl = b"\n" if lf else b"\r\n"
    p = tmp_path / "f.aedat"
    p.write_bytes(
        b"#!AER-DAT2.0" + nl + b"# AEChip: eu.seebetter.ini.chips.davis.DAVIS240C" + nl + body
    )
    _read_all(p)


@FUZZ
@given(body=st.binary(max_size=300))
def test_aedat2_header_lines(tmp_path, body):
    p = tmp_path / "g.aedat"
    p.write_bytes(b"#!AER-DAT2.0\r\n#" + body)
    _read_all(p)


@FUZZ
@given(
    packets=st.lists(
        st.tuples(
            st.integers(-2, 14),
            st.integers(-4, 64),
            st.integers(-2, 40),
            st.integers(0, 3),
            st.integers(-1, 8),
            st.binary(max_size=120),
        ),
        max_size=4,
    )
)
def test_aedat3_packets(tmp_path, packets):
    body = b"".join(
        struct.pack("<hhiiiiii", typ, 1, size, tsoff, ovf, n, max(n, 0), n) + data
        for typ, size, tsoff, ovf, n, data in packets
    )
    p = tmp_path / "h.aedat"
    p.write_bytes(b"#!AER-DAT3.1\r\n#Source 1: DAVIS346B\r\n#!END-HEADER\r\n" + body)
    _read_all(p)


@FUZZ
@given(n=st.integers(0, 80), hb=st.binary(max_size=120), tail=st.binary(max_size=200))
def test_aedat4_ioheader(tmp_path, n, hb, tail):
    p = tmp_path / "i.aedat4"
    p.write_bytes(b"#!AER-DAT4.0\r\n" + struct.pack("<I", n) + hb + tail)
    _read_all(p)


@pytest.fixture(scope="module")
def aedat4_bytes(tmp_path_factory):
    from nrtool.core.events import EventArray
    from nrtool.core.geometry import SensorGeometry
    from nrtool.io.aedat import Aedat4Writer

    s = SensorGeometry(32, 24)
    rng = np.random.default_rng(3)
    ev = EventArray.from_arrays(
        rng.integers(0, 32, 900),
        rng.integers(0, 24, 900),
        np.arange(900),
        rng.integers(0, 2, 900),
        s,
    )
    path = tmp_path_factory.mktemp("a4") / "base.aedat4"
    with Aedat4Writer(path, s, packet_events=100) as w:
        w.write_events(ev)
    return path.read_bytes()


@FUZZ
@given(pos=st.integers(0, 4000), junk=st.binary(min_size=1, max_size=40), cut=st.integers(0, 8000))
def test_aedat4_damaged_packets(tmp_path, aedat4_bytes, pos, junk, cut):
    data = bytearray(aedat4_bytes)
    pos = pos % len(data)
    data[pos : pos + len(junk)] = junk
    p = tmp_path / "j.aedat4"
    p.write_bytes(bytes(data[: max(14, len(data) - cut)]))
    _read_all(p)


@FUZZ
@given(body=st.binary(max_size=400))
def test_mcap_records(tmp_path, body):
    p = tmp_path / "k.mcap"
    p.write_bytes(b"\x89MCAP0\r\n" + body)
    _read_all(p)


@FUZZ
@given(body=st.binary(max_size=400))
def test_rosbag1_records(tmp_path, body):
    p = tmp_path / "l.bag"
    p.write_bytes(b"#ROSBAG V2.0\n" + body)
    _read_all(p)


@FUZZ
@given(raw=st.binary(max_size=300), ros1=st.booleans())
def test_message_decoders(raw, ros1):
    ser = "ros1" if ros1 else "cdr"
    cdr = raw if ros1 else b"\x00\x01\x00\x00" + raw
    for fn in (decode_event_array, parse_event_packet, decode_image, decode_compressed_image):
        with contextlib.suppress(ValueError):
            fn(cdr, ser)


@FUZZ
@given(words=st.lists(st.integers(0, 0xFFFF), max_size=300))
def test_word_decoders(words):
    data = np.asarray(words, "<u2").view(np.uint8)
    blk, trig = decode_evt3(data)
    assert len(blk.x) == len(blk.t) == len(blk.p)
    assert trig.shape[1] == 3
    assert blk.x.max(initial=0) < 2048 + 12 * 4096
    blk = decode_libcaer_cmp(data, 0)
    assert len(blk.y) == len(blk.t)
