"""Video files and image folders as frame streams (nrtool.io.video)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from nrtool.core import FrameStream
from nrtool.errors import ReaderError
from nrtool.io import open_recording
from nrtool.io.video import ImageFolderRecording, VideoRecording, natural_key, read_timestamps_file
from nrtool.synthetic import looming_box, write_video


@pytest.fixture(scope="module")
def clip(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, FrameStream]:
    fs = looming_box(64, 48, 20)
    path = tmp_path_factory.mktemp("video") / "clip.mp4"
    write_video(fs, path, 25.0)
    return path, fs


def write_pngs(folder: Path, fs: FrameStream, names: list[str] | None = None) -> list[str]:
    folder.mkdir(parents=True, exist_ok=True)
    names = names or [f"img_{k}.png" for k in range(len(fs))]
    for name, f in zip(names, fs.frames, strict=True):
        cv2.imwrite(str(folder / name), np.ascontiguousarray(f))
    return names


def test_video_frames_timestamps_and_chunks(clip: tuple[Path, FrameStream]) -> None:
    path, fs = clip
    rec = open_recording(path)
    assert isinstance(rec, VideoRecording)
    info = rec.streams[0]
    assert info.kind == "frames"
    assert (info.sensor.width, info.sensor.height) == (64, 48)  # type: ignore[union-attr]
    assert info.count == 20
    chunks = list(rec.frames(chunk_size=7))
    assert [len(c) for c in chunks] == [7, 7, 6]
    t = np.concatenate([c.t for c in chunks])
    np.testing.assert_array_equal(t, np.arange(20) * 40_000)
    frames = np.concatenate([c.frames for c in chunks])
    assert frames.dtype == np.uint8
    assert frames.shape == (20, 48, 64, 3)
    # Lossy codec: close to the source, not equal.
    assert float(np.abs(frames.astype(int) - fs.frames.astype(int)).mean()) < 12


def test_video_window_and_fps_override(clip: tuple[Path, FrameStream]) -> None:
    path, _ = clip
    rec = VideoRecording(path)
    w = rec.read_frames(start_us=100_000, stop_us=300_000)
    assert w.t.tolist() == [120_000, 160_000, 200_000, 240_000, 280_000]
    fast = VideoRecording(path, fps=100.0)
    assert fast.read_frames().t[:3].tolist() == [0, 10_000, 20_000]
    assert fast.streams[0].extra["fps"] == 100.0


def test_video_errors(tmp_path: Path) -> None:
    with pytest.raises(ReaderError, match="no such file"):
        VideoRecording(tmp_path / "missing.mp4")
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"\x00\x00\x00\x18ftypmp42" + b"\x00" * 100)
    with pytest.raises(ReaderError, match=r"bad\.mp4"):
        VideoRecording(bad)
    with pytest.raises(ReaderError, match="fps"):
        VideoRecording(bad, fps=0)


def test_image_folder_natural_order_default_fps(tmp_path: Path) -> None:
    fs = looming_box(16, 12, 12)
    names = write_pngs(tmp_path / "imgs", fs)
    rec = open_recording(tmp_path / "imgs")
    assert isinstance(rec, ImageFolderRecording)
    assert [p.name for p in rec.files] == names  # img_2 before img_10
    got = rec.read_frames()
    np.testing.assert_array_equal(got.frames, fs.frames)  # PNG is lossless
    np.testing.assert_array_equal(got.t, np.round(np.arange(12) * 1e6 / 30).astype(np.int64))
    assert ImageFolderRecording(tmp_path / "imgs", fps=10).read_frames().t[1] == 100_000


def test_image_folder_timestamps_file_inside(tmp_path: Path) -> None:
    fs = looming_box(16, 12, 4)
    write_pngs(tmp_path / "imgs", fs)
    (tmp_path / "imgs" / "timestamps.txt").write_text("# t [s]\n1.0\n1.5\n2.25\n3.0000005\n")
    rec = ImageFolderRecording(tmp_path / "imgs")
    assert rec.t.tolist() == [1_000_000, 1_500_000, 2_250_000, 3_000_000]
    assert [len(c) for c in rec.frames(chunk_size=3, start_us=1_400_000)] == [3]
    (tmp_path / "imgs" / "timestamps.txt").write_text("1.0\n2.0\n")
    with pytest.raises(ReaderError, match="2 timestamps for 4 images"):
        ImageFolderRecording(tmp_path / "imgs")


def test_image_folder_ecd_layout_t_path_next_to_folder(tmp_path: Path) -> None:
    fs = looming_box(16, 12, 3)
    write_pngs(
        tmp_path / "images", fs, ["frame_00000000.png", "frame_00000001.png", "frame_00000002.png"]
    )
    (tmp_path / "images.txt").write_text(
        "0.000000000 images/frame_00000000.png\n0.038766001 images/frame_00000001.png\n"
        "0.077531001 images/frame_00000002.png\n"
    )
    rec = ImageFolderRecording(tmp_path / "images")
    assert rec.t.tolist() == [0, 38_766, 77_531]
    assert rec.timestamps_file == tmp_path / "images.txt"


def test_timestamps_csv_with_header(tmp_path: Path) -> None:
    p = tmp_path / "timestamps.csv"
    p.write_text("timestamp,png_filename\n0.5,a.png\n0.75,b.png\n")
    assert read_timestamps_file(p) == ([0.5, 0.75], ["a.png", "b.png"])
    p.write_text("0.5\nnot-a-number\n")
    with pytest.raises(ReaderError, match="expected a time"):
        read_timestamps_file(p)


def test_image_folder_errors(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    with pytest.raises(ReaderError, match="no image files"):
        ImageFolderRecording(tmp_path / "empty")
    fs = looming_box(16, 12, 2)
    write_pngs(tmp_path / "mixed", fs)
    cv2.imwrite(str(tmp_path / "mixed" / "img_9.png"), np.zeros((5, 5, 3), np.uint8))
    rec = ImageFolderRecording(tmp_path / "mixed")
    with pytest.raises(ReaderError, match="differs"):
        rec.read_frames()
    (tmp_path / "listed").mkdir()
    (tmp_path / "listed" / "a.png").write_bytes(b"")
    (tmp_path / "listed" / "images.txt").write_text("0.0 nothere.png\n")
    with pytest.raises(ReaderError, match="not found"):
        ImageFolderRecording(tmp_path / "listed")


def test_natural_key() -> None:
    assert sorted(["f10.png", "f2.png", "f1.png"], key=natural_key) == [
        "f1.png",
        "f2.png",
        "f10.png",
    ]
