"""Emulation of the real recordings in ../shared/realdata (read in place, never copied)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from nrtool.cli import main
from nrtool.emulate import emulate_chunks
from nrtool.io import open_recording
from nrtool.io.hdf5 import read_events_h5
from nrtool.io.video import ImageFolderRecording, VideoRecording

pytestmark = pytest.mark.realdata


def run_cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out, err = capsys.readouterr()
    return (0 if exc.value.code is None else int(exc.value.code)), out, err


@pytest.mark.parametrize("name", ["video/bikes.mp4", "video/carphone_pristine.mp4"])
def test_video_frame_count_and_rate(realdata: Any, name: str) -> None:
    gt = realdata.gt(name)["consensus"]
    rec = open_recording(realdata.path(name))
    assert isinstance(rec, VideoRecording)
    assert rec.fps == pytest.approx(gt["fps"])
    t = np.concatenate([c.t for c in rec.frames()])
    assert len(t) == gt["n_frames"]
    # Container timestamps: k / fps within a microsecond, also for 29.97 fps.
    np.testing.assert_allclose(t, np.arange(len(t)) * 1e6 / gt["fps"], atol=1)
    first = next(rec.frames(chunk_size=1))
    assert first.frames.shape[1:] == (gt["height"], gt["width"], 3)


def test_emulate_bikes_quick_window(
    realdata: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = realdata.path("video/bikes.mp4")
    out = tmp_path / "e.h5"
    code, stdout, _ = run_cli(
        ["emulate", str(src), "-o", str(out), "--method", "M1", "--stop", "1.0", "-q"], capsys
    )
    assert code == 0
    with h5py.File(out, "r") as h5:
        assert h5.attrs["n_frames"] == 25
        assert h5.attrs["source_sha256"] == realdata.gt("video/bikes.mp4")["sha256"]
        assert (h5.attrs["width"], h5.attrs["height"]) == (640, 272)
    ev = read_events_h5(out)
    assert len(ev) > 0
    assert int(ev.t.max()) <= 960_000
    assert "events:" in stdout


@pytest.mark.slow
def test_emulate_bikes_whole_file(
    realdata: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = realdata.path("video/bikes.mp4")
    out = tmp_path / "e.h5"
    code, _, _ = run_cli(["emulate", str(src), "-o", str(out), "--method", "M1", "-q"], capsys)
    assert code == 0
    with h5py.File(out, "r") as h5:
        assert h5.attrs["n_frames"] == 250
        assert h5.attrs["n_images"] == 249
    ev = read_events_h5(out)
    assert ev.n_on > 0
    assert ev.n_off > 0


def _real_events(realdata: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    d = np.loadtxt(realdata.path("ecd_txt/slider_depth/events_chunk.txt"))
    t = np.round(d[:, 0] * 1e6).astype(np.int64)
    return t, d[:, 1].astype(int), d[:, 2].astype(int), d[:, 3] * 2 - 1


@pytest.mark.parametrize(
    ("method", "params", "floor"), [("dvs", {}, 0.5), ("m1", {"theta": 3}, 0.3)]
)
def test_slider_depth_sign_correlates_with_real_events(
    realdata: Any, method: str, params: dict[str, float], floor: float
) -> None:
    """Emulated polarity of frames 0–4 agrees with the real DAVIS events in between.

    Measured (numpy 2.4, OpenCV 5.1): dvs ≈ 0.70, 0.71, 0.68, 0.69 per pair; M1 (θ = 3) ≈ 0.47,
    0.45, 0.47, 0.46; the manifest's log-frame difference gives 0.72–0.75.
    """
    rec = ImageFolderRecording(realdata.path("ecd_txt/slider_depth/images"))
    fs = rec.read_frames(stop_us=160_000)
    assert len(fs) == 5
    t, x, y, p = _real_events(realdata)
    res = next(iter(emulate_chunks(fs, method, params, np.random.default_rng(0))))
    corr = []
    for k in range(1, len(fs)):
        lo, hi = int(fs.t[k - 1]), int(fs.t[k])
        sel = (t > lo) & (t <= hi)
        real = np.zeros((180, 240))
        np.add.at(real, (y[sel], x[sel]), p[sel])
        ev = res.events.window(lo + 1, hi + 1)
        emu = np.zeros((180, 240))
        np.add.at(emu, (ev.y.astype(int), ev.x.astype(int)), ev.signed_polarity())
        corr.append(float(np.corrcoef(real.ravel(), emu.ravel())[0, 1]))
    assert min(corr) > floor, corr
