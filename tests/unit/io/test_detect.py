"""Format detection: one case per magic number and per misleading suffix."""

from __future__ import annotations

import sqlite3

import pytest

from nrtool.errors import ReaderError
from nrtool.io.detect import detect_format


@pytest.mark.parametrize(
    ("content", "name", "expected"),
    [
        (b"#!AER-DAT4.0\r\n\x00\x00", "x.bin", "aedat4"),
        (b"#!AER-DAT3.1\r\n#!END-HEADER\r\n", "x.aedat4", "aedat3"),
        (b"#!AER-DAT2.0\r\n# AEChip: DVS128\r\n", "x.dat", "aedat2"),
        (b"#!AER-DAT1.0\r\n", "x.aedat", "aedat2"),
        (b"# This is a raw AE data file - do not edit\r\n", "x.dat", "aedat2"),
        (b"#ROSBAG V2.0\n\x00\x00", "x.mcap", "rosbag1"),
        (b"\x89MCAP0\r\n\x01", "x.bag", "mcap"),
        (b"SQLite format 3\x00rest", "x.h5", "rosbag2"),
        (b"\x89HDF\r\n\x1a\n\x00", "x.aedat", "hdf5"),
        (b"\x00\x00\x00\x18ftypmp42", "x.bin", "video"),
        (b"0.003811000 96 133 0\n0.003820001 127 171 1\n", "x.dat", "ecd"),
        (b"13.5 1 2 1\n", "events.txt", "ecd"),
    ],
)
def test_magic_beats_suffix(tmp_path, content, name, expected):
    p = tmp_path / name
    p.write_bytes(content)
    assert detect_format(p) == expected


def test_unknown_and_empty(tmp_path):
    (tmp_path / "e.aedat4").write_bytes(b"")
    with pytest.raises(ReaderError, match="empty file"):
        detect_format(tmp_path / "e.aedat4")
    (tmp_path / "u.bin").write_bytes(b"hello world")
    with pytest.raises(ReaderError, match="unrecognised format"):
        detect_format(tmp_path / "u.bin")
    (tmp_path / "v.aedat").write_bytes(b"#!AER-DAT9.9\r\n")
    with pytest.raises(ReaderError, match="unsupported AEDAT version"):
        detect_format(tmp_path / "v.aedat")
    with pytest.raises(ReaderError, match="no such file"):
        detect_format(tmp_path / "missing")
    (tmp_path / "empty_dir").mkdir()
    with pytest.raises(ReaderError, match="directory with no recognised recording"):
        detect_format(tmp_path / "empty_dir")


def test_directories(tmp_path):
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  version: 4\n")
    assert detect_format(bag) == "rosbag2"
    assert detect_format(bag / "metadata.yaml") == "rosbag2"
    db = tmp_path / "db"
    db.mkdir()
    sqlite3.connect(db / "x.db3").execute("CREATE TABLE t (a)").connection.commit()
    assert detect_format(db) == "rosbag2"
    ecd = tmp_path / "ecd"
    ecd.mkdir()
    (ecd / "images.txt").write_text("0.0 images/a.png\n")
    assert detect_format(ecd) == "ecd"
    imgs = tmp_path / "imgs"
    imgs.mkdir()
    (imgs / "a.png").write_bytes(b"\x89PNG")
    assert detect_format(imgs) == "image-folder"
    h5 = tmp_path / "h5"
    h5.mkdir()
    (h5 / "000.hdf5").write_bytes(b"\x89HDF\r\n\x1a\n")
    assert detect_format(h5) == "hdf5-sequence"
