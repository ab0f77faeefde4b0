"""Format detection on hostile and unusual input (issue 9 §7): special files, known but
unsupported formats named in the error, hostile Prophesee RAW, and the esim/vid2e layout."""

from __future__ import annotations

import os
import socket
import sys
import warnings
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from nrtool.errors import ReaderError
from nrtool.io import ReaderWarning, detect_format, open_recording
from nrtool.io.video import ImageFolderRecording

RAW_HEAD = b"% evt 3.0\n% format EVT3;height=480;width=640\n% end\n"


def one_line_error(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


# ------------------------------------------------------------------ special files
@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs os.mkfifo")
def test_fifo_is_refused_without_blocking(tmp_path: Path, run_capped: Any) -> None:
    fifo = tmp_path / "events.raw"
    os.mkfifo(fifo)
    # in a child with a timeout: a detector that opens the FIFO would block forever
    code = (
        "from nrtool.io import detect_format\n"
        "from nrtool.errors import ReaderError\n"
        f"try:\n    detect_format({str(fifo)!r})\n"
        "except ReaderError as e:\n    print('ERR', e)\n"
    )
    res = run_capped(code=code, timeout=60)
    assert res.returncode == 0, res.stderr
    assert "ERR" in res.stdout
    assert "not a regular file" in res.stdout
    assert "FIFO" in res.stdout
    # the CLI refuses it up front (a usage error, exit 2) or through detection (exit 1)
    res = run_capped(argv=["inspect", fifo], timeout=60)
    assert res.returncode in (1, 2)
    line = one_line_error(res.stderr)
    assert str(fifo) in line
    assert "FIFO" in line


def test_char_device_is_refused(tmp_path: Path) -> None:
    if not Path("/dev/null").exists():  # pragma: no cover
        pytest.skip("no /dev/null")
    with pytest.raises(ReaderError, match=r"not a regular file \(a character device\)"):
        detect_format("/dev/null")


@pytest.mark.skipif(sys.platform == "win32", reason="unix sockets")
def test_socket_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "s.sock"
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        s.bind(str(path))
        with pytest.raises(ReaderError, match=r"not a regular file \(a socket\)"):
            detect_format(path)


# ------------------------------------------------------------------ known, unsupported formats
@pytest.mark.parametrize(
    ("head", "name"),
    [
        (b"% evt 2.1\n% end\n", "Prophesee EVT 2.1 is not supported"),
        (b"% format EVT21;height=720;width=1280\n% end\n", "Prophesee EVT 2.1 is not supported"),
        (b"% evt 4.0\n", "Prophesee EVT 4.0 is not supported"),
        (b"% format HISTO3D;height=480;width=640\n", "Prophesee RAW format HISTO3D is not"),
        (b"#!AER-DAT5.0\r\n", "AEDAT 5.0 is not supported"),
        (b"Event Stream\x02\x00\x00", "Event Stream (.es) format is not supported"),
    ],
)
def test_known_unsupported_formats_are_named(tmp_path: Path, head: bytes, name: str) -> None:
    f = tmp_path / "rec.raw"
    f.write_bytes(head + bytes(range(256)) * 4)
    with pytest.raises(ReaderError, match="not supported") as ex:
        detect_format(f)
    assert name in str(ex.value)
    assert str(f) in str(ex.value)


def test_cli_names_evt21(cli: Any, tmp_path: Path) -> None:
    f = tmp_path / "rec.raw"
    f.write_bytes(b"% evt 2.1\n% end\n" + b"\x00" * 64)
    code, _out, err = cli("inspect", f)
    assert code == 1
    assert "Prophesee EVT 2.1 is not supported" in one_line_error(err)


def test_raw_without_encoding_is_named(tmp_path: Path) -> None:
    f = tmp_path / "old.raw"
    f.write_bytes(b"% Date 2020-01-01\n% serial_number 1\n" + b"\x00" * 64)
    with pytest.raises(ReaderError, match="names no event encoding"):
        detect_format(f)


def test_percent_garbage_without_header_is_unrecognised(tmp_path: Path) -> None:
    f = tmp_path / "x.bin"
    f.write_bytes(b"%\x00\xff" + os.urandom(600))
    with pytest.raises(ReaderError, match="unrecognised"):
        detect_format(f)


# ------------------------------------------------------------------ hostile Prophesee RAW
def test_raw_header_only(tmp_path: Path) -> None:
    f = tmp_path / "h.raw"
    f.write_bytes(RAW_HEAD)
    with open_recording(f) as rec:
        assert rec.streams[0].t_start_us is None
        assert len(rec.read_events()) == 0


def test_raw_truncated_word_is_warned(tmp_path: Path) -> None:
    words = np.asarray([0x8001, 0x6005, 0x0010, 0x2803, 0x2804], "<u2").tobytes()
    f = tmp_path / "t.raw"
    f.write_bytes(RAW_HEAD + words + b"\x28")  # half a word at the end
    with open_recording(f) as rec, pytest.warns(ReaderWarning, match="truncated"):
        ev = rec.read_events()
    assert ev.x.tolist() == [3, 4]
    assert ev.t.tolist() == [4096 + 5, 4096 + 5]


def test_raw_garbage_is_a_warned_partial_read_in_bounded_memory(
    tmp_path: Path, run_capped: Any
) -> None:
    rng = np.random.default_rng(3)
    f = tmp_path / "g.raw"
    f.write_bytes(RAW_HEAD + rng.integers(0, 256, 8 << 20, dtype=np.uint8).tobytes())
    res = run_capped(argv=["inspect", "--json", f], timeout=300)
    # either one error line or a result with warnings; never a crash or a memory blow-up
    assert res.returncode in (0, 1), res.stderr
    assert "Traceback" not in res.stderr
    if res.returncode == 0:
        assert "reserved types" in res.stderr or "dropped" in res.stderr
    else:
        one_line_error(res.stderr)


def test_raw_absurd_header_geometry_is_ignored(tmp_path: Path, run_capped: Any) -> None:
    words = np.asarray([0x8001, 0x6005, 0x0010, 0x2803, 0x2804], "<u2").tobytes()
    f = tmp_path / "big.raw"
    f.write_bytes(b"% evt 3.0\n% format EVT3;height=100000000;width=100000000\n% end\n" + words)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with open_recording(f) as rec:
            sensor = rec.sensor
            ev = rec.read_events()
    msgs = " | ".join(str(w.message) for w in caught)
    assert "outside EVT's 2048x2048" in msgs or "address space" in msgs
    assert sensor.width <= 2048 and sensor.height <= 2048
    assert len(ev) == 2
    # the same through the CLI under the memory cap
    res = run_capped(argv=["inspect", f], timeout=120)
    assert res.returncode == 0, res.stderr


def test_raw_header_of_a_megabyte_is_refused(tmp_path: Path) -> None:
    f = tmp_path / "long.raw"
    f.write_bytes(b"% evt 3.0\n" + b"% padding xxxxxxxxxxxxxxxxxxxxxxxxxxxxxx\n" * 40_000)
    with pytest.raises(ReaderError, match="header longer than"):
        open_recording(f)


# ------------------------------------------------------------------ esim / vid2e layout
def _write_images(folder: Path, n: int, shape: tuple[int, int] = (24, 32)) -> None:
    folder.mkdir(parents=True)
    for k in range(n):
        img = np.full(shape, 10 * k, np.uint8)
        assert cv2.imwrite(str(folder / f"{k:08d}.png"), img)


@pytest.mark.parametrize("sub", ["images", "imgs"])
def test_esim_root_opens_with_its_timestamps(tmp_path: Path, sub: str) -> None:
    root = tmp_path / "seq0"
    _write_images(root / sub, 5)
    times = [0.0, 0.0125, 0.025, 0.0375, 0.05]  # seconds, one per frame (vid2e upsampler)
    (root / "timestamps.txt").write_text("\n".join(f"{t:.9f}" for t in times) + "\n")
    assert detect_format(root) == "image-folder"
    with open_recording(root) as rec:
        (s,) = rec.streams
        assert s.count == 5
        frames = rec.read_frames()
    assert frames.t.tolist() == [0, 12500, 25000, 37500, 50000]
    assert frames.frames.shape[:3] == (5, 24, 32)
    assert int(frames.frames[3].mean()) == 30


def test_vid2e_input_root_with_fps_txt(tmp_path: Path) -> None:
    root = tmp_path / "seq1"
    _write_images(root / "imgs", 3)
    (root / "fps.txt").write_text("25\n")
    assert detect_format(root) == "image-folder"
    rec = ImageFolderRecording(root)
    assert rec.t.tolist() == [0, 40000, 80000]


def test_esim_root_timestamp_count_mismatch_is_one_error(tmp_path: Path) -> None:
    root = tmp_path / "seq2"
    _write_images(root / "images", 3)
    (root / "timestamps.txt").write_text("0.0\n0.1\n")
    with pytest.raises(ReaderError, match="2 timestamps for 3 images"):
        open_recording(root)


def test_esim_root_without_images_is_not_detected(tmp_path: Path) -> None:
    root = tmp_path / "seq3"
    (root / "images").mkdir(parents=True)
    (root / "timestamps.txt").write_text("0.0\n")
    with pytest.raises(ReaderError, match="no recognised recording"):
        detect_format(root)
