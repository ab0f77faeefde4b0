"""``nrtool snn`` on the real recordings of ../shared/realdata (DAVIS346, Prophesee).

Each case reads the recording through ``open_recording``; a reader that cannot open the file or
exposes no event stream fails the test (every format here is supported).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from nrtool.cli.snn import run_snn
from nrtool.snn.output import read_snn_h5

pytestmark = pytest.mark.realdata

CASES = [
    # (path in realdata, ground-truth key, sensor (H, W), window)
    ("aedat4/davis.aedat4", "aedat4/davis.aedat4", (260, 346), "33ms"),
    (
        "ros2_mcap/test_events_2",
        "ros2_mcap/test_events_2/test_events_2_0.mcap",
        (260, 346),
        "100ms",
    ),
    ("ros1/test_events_1.bag", "ros1/test_events_1.bag", (480, 640), "100ms"),
]


def _open_with_events(path: Path) -> None:
    from nrtool.io import open_recording

    with open_recording(path) as rec:
        assert rec.streams_of("events"), f"{path}: its reader exposes no event stream"


@pytest.mark.parametrize(("rel", "key", "hw", "window"), CASES, ids=[c[0] for c in CASES])
def test_snn_on_real_recordings(
    realdata: Any, tmp_path: Path, rel: str, key: str, hw: tuple[int, int], window: str
) -> None:
    path = realdata.path(rel)
    _open_with_events(path)
    truth = realdata.gt(key)["consensus"]
    out = tmp_path / "snn.h5"
    summary = run_snn(path, out, window=window, seed=0, progress=False)
    steps, attrs = read_snn_h5(out)
    n = summary["presentations"]
    span = truth["last_ts_us"] - truth["first_ts_us"] + 1
    w_us = int(window.removesuffix("ms")) * 1000
    assert n == -(-span // w_us)
    # Every event of the recording falls into exactly one window.
    assert int(steps["n_input_events"].sum()) == truth["n_events"]
    assert steps["activation"].shape == (n, 13, 18)
    assert steps["t_us"][0] == truth["first_ts_us"] + w_us
    # Real scenes make the network spike, and every φ respects the clip.
    assert steps["layer_counts"][:, 2].sum() > 0
    assert np.isfinite(steps["phi_ee"]).all()
    assert (np.linalg.norm(steps["phi_img_clipped"], axis=1) <= 30.0 + 1e-9).all()
    assert attrs["source"] == str(path)


def test_davis_frames_mode_uses_the_aps_frame_clock(realdata: Any, tmp_path: Path) -> None:
    path = realdata.path("aedat4/davis.aedat4")
    _open_with_events(path)
    run_snn(path, tmp_path / "f.h5", frames=True, seed=0, progress=False)
    steps, attrs = read_snn_h5(tmp_path / "f.h5")
    # 3 APS frames 40 ms apart; events before the first frame go to the first image.
    assert attrs["mode"] == "frames"
    assert len(steps["t_us"]) == 3
    assert np.all(np.diff(steps["t_us"]) == 40_000)
