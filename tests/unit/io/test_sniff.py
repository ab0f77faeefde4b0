"""Detection as a loop over the readers' sniffers: built-ins carry theirs, plugins join."""

from __future__ import annotations

import importlib
import json
from pathlib import Path
from typing import Any

import pytest

from nrtool.errors import ReaderError
from nrtool.io import READERS, detect_format, open_recording
from nrtool.io.sniff import BUILTIN_SNIFFERS, HEAD_BYTES, SniffingReader, read_head

#: the fake plugin's format: a text file whose first line is this magic, then "t x y p" lines
#: (not a "#" line: the file would then be ECD text, which the built-ins recognise first)
FAKE_MAGIC = "FAKE-EVENTS v1"

FAKE_PLUGIN = f"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from nrtool.core.events import EventArray
from nrtool.core.geometry import SensorGeometry
from nrtool.io.base import Recording, StreamInfo

MAGIC = {FAKE_MAGIC!r}.encode()
SENSOR = SensorGeometry(32, 24)
sniff_calls: list[str] = []


class FakeRecording(Recording):
    format = "fake-events"

    def __init__(self, path: str | Path) -> None:
        super().__init__(path)
        rows = [ln.split() for ln in self.path.read_text().splitlines()[1:] if ln.strip()]
        self.cols = np.asarray(rows, np.int64).reshape(-1, 4)

    @staticmethod
    def sniff(head: bytes, path: Path) -> bool:
        sniff_calls.append(str(path))
        return head.startswith(MAGIC)

    @property
    def streams(self) -> list[StreamInfo]:
        t = self.cols[:, 0]
        return [
            StreamInfo(
                "events",
                "events",
                count=len(t),
                sensor=SENSOR,
                t_start_us=int(t[0]) if len(t) else None,
                t_end_us=int(t[-1]) if len(t) else None,
                msg_type="fake text",
            )
        ]

    def _iter_events(self, info, start_us, stop_us, chunk_size):
        t, x, y, p = self.cols.T
        yield EventArray(x.astype(np.uint16), y.astype(np.uint16), t, p.astype(np.uint8), SENSOR)
"""

EVENTS = [(10, 1, 2, 1), (20, 3, 4, 0), (35, 31, 23, 1)]


def _fake_file(tmp_path: Path, name: str = "rec.fake") -> Path:
    f = tmp_path / name
    f.write_text(FAKE_MAGIC + "\n" + "".join(f"{t} {x} {y} {p}\n" for t, x, y, p in EVENTS))
    return f


@pytest.fixture
def fake_reader(plugin_installer: Any) -> Any:
    """Install the fake reader plugin (``fake-events``) through the ``nrtool.readers`` group."""
    plugin_installer(
        "nrtool_fake_reader",
        FAKE_PLUGIN,
        {"nrtool.readers": {"fake-events": "nrtool_fake_reader:FakeRecording"}},
    )
    return importlib.import_module("nrtool_fake_reader")


# ------------------------------------------------------------------ the built-in table
def test_every_builtin_reader_has_a_sniffer() -> None:
    builtin = {n for n in READERS.names() if READERS.origin(n).startswith("nrtool")}
    assert set(BUILTIN_SNIFFERS) == builtin


@pytest.mark.parametrize("name", sorted(BUILTIN_SNIFFERS))
def test_builtin_reader_carries_its_sniffer(name: str) -> None:
    reader = READERS.get(name)
    assert getattr(reader, "sniff", None) is BUILTIN_SNIFFERS[name], name
    assert isinstance(reader, SniffingReader)


def test_sniff_and_detect_modules_import_no_reader_dependency(run_capped: Any) -> None:
    code = (
        "import sys\n"
        "from nrtool.io import detect_format\n"
        "import nrtool.io.sniff\n"
        "heavy = ('numpy', 'h5py', 'cv2', 'numba', 'rosbags', 'mcap')\n"
        "bad = [m for m in heavy if m in sys.modules]\n"
        "print('HEAVY', bad)\n"
    )
    res = run_capped(code=code, timeout=60)
    assert res.returncode == 0, res.stderr
    assert "HEAVY []" in res.stdout


def test_sniffers_agree_with_detection_on_each_magic(tmp_path: Path) -> None:
    cases = {
        "aedat4": b"#!AER-DAT4.0\r\n\x00",
        "rosbag1": b"#ROSBAG V2.0\n\x00",
        "mcap": b"\x89MCAP0\r\n\x01",
        "hdf5": b"\x89HDF\r\n\x1a\n\x00",
        "rosbag2": b"SQLite format 3\x00",
        "prophesee-raw": b"% evt 3.0\n% end\n",
        "video": b"\x00\x00\x00\x18ftypmp42",
    }
    for name, content in cases.items():
        f = tmp_path / f"{name}.bin"
        f.write_bytes(content)
        head = read_head(f, HEAD_BYTES)
        assert BUILTIN_SNIFFERS[name](head, f), name
        assert detect_format(f) == name
    # a folder gets an empty head; the file sniffers say no to it
    assert not any(BUILTIN_SNIFFERS[n](b"", tmp_path) for n in ("aedat4", "hdf5", "video", "ecd"))


def test_loose_rules_come_after_the_magics(tmp_path: Path) -> None:
    # a jAER '#' header mentioning AE data, in a file named like a video: AEDAT 1.0 wins
    f = tmp_path / "clip.mp4"
    f.write_bytes(b"# This is a raw AE data file\r\n")
    assert detect_format(f) == "aedat2"
    # ECD text in a file named like a video: ECD wins over the suffix
    f.write_bytes(b"0.5 1 2 1\n")
    assert detect_format(f) == "ecd"
    # a folder with ECD events and one MCAP file is ECD; the lone MCAP alone is a ROS 2 bag
    d = tmp_path / "mixed"
    d.mkdir()
    (d / "run.mcap").write_bytes(b"\x89MCAP0\r\n\x00")
    assert detect_format(d) == "rosbag2"
    (d / "events.txt").write_text("0.5 1 2 1\n")
    assert detect_format(d) == "ecd"


def test_unknown_format_lists_the_known_names(tmp_path: Path) -> None:
    f = tmp_path / "u.bin"
    f.write_bytes(b"hello world")
    with pytest.raises(ReaderError, match="unrecognised format") as ex:
        detect_format(f)
    assert "known formats: " in str(ex.value)
    assert "aedat4" in str(ex.value) and "prophesee-raw" in str(ex.value)
    assert "\n" not in str(ex.value)


# ------------------------------------------------------------------ a reader plugin
def test_plugin_reader_is_detected_and_opened(tmp_path: Path, fake_reader: Any) -> None:
    f = _fake_file(tmp_path)
    assert "fake-events" in READERS.names()
    assert detect_format(f) == "fake-events"
    with open_recording(f) as rec:
        assert rec.format == "fake-events"
        ev = rec.read_events()
    assert ev.t.tolist() == [t for t, _, _, _ in EVENTS]
    assert ev.x.tolist() == [x for _, x, _, _ in EVENTS]
    assert ev.p.tolist() == [p for _, _, _, p in EVENTS]


def test_builtins_are_asked_before_plugins(tmp_path: Path, fake_reader: Any) -> None:
    plugin = fake_reader
    plugin.sniff_calls.clear()
    f = tmp_path / "x.h5"
    f.write_bytes(b"\x89HDF\r\n\x1a\n\x00")
    assert detect_format(f) == "hdf5"
    assert plugin.sniff_calls == []  # a built-in matched: the plugin was never asked
    # a file no reader recognises: the plugin was asked, then the error names it too
    g = tmp_path / "u.bin"
    g.write_bytes(b"hello world")
    with pytest.raises(ReaderError, match="unrecognised format") as ex:
        detect_format(g)
    assert plugin.sniff_calls == [str(g)]
    assert "fake-events" in str(ex.value)


def test_explicit_format_skips_detection(tmp_path: Path, fake_reader: Any) -> None:
    plugin = fake_reader
    plugin.sniff_calls.clear()
    f = _fake_file(tmp_path, "rec.txt")
    with open_recording(f, format="fake-events") as rec:
        assert len(rec.read_events()) == len(EVENTS)
    assert plugin.sniff_calls == []


def test_inspect_shows_a_plugin_recording(tmp_path: Path, fake_reader: Any, cli: Any) -> None:
    f = _fake_file(tmp_path)
    code, out, err = cli("inspect", "--json", f)
    assert code == 0, err
    doc = json.loads(out)
    assert doc["format"] == "fake-events"
    text = json.dumps(doc)
    assert "fake text" in text and '"count": 3' in text
