"""A third-party emulator, registered only through the ``nrtool.emulators`` entry point.

Its module is the whole of the method: the class with its ``Config`` and ``capabilities``. It
then goes through ``nrtool emulate``, ``compare-methods --calibrate`` (the API and the CLI), the
closed-loop feedback and ``nrtool bench emulate`` with nothing else registered anywhere.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from nrtool.core.frames import FrameStream
from nrtool.emulate import bench, capabilities, emulate, method_help, method_names
from nrtool.experiments.compare_core import compare_frames
from nrtool.experiments.feedback import make_feedback
from nrtool.io.hdf5 import read_events_h5
from nrtool.synthetic import looming_box, write_video

PLUGIN = """
import numpy as np
from pydantic import Field

from nrtool.emulate.base import Capabilities, EmulatorConfig, ThetaRange, check_frame
from nrtool.emulate.base import polarity_labels
from nrtool.emulate.reference import labels, pair_reference


class FakeConfig(EmulatorConfig):
    theta: float = Field(default=20.0, ge=0.0)


def plain_pair(cur, prev, cfg):
    d = cur.astype(np.float64).mean(axis=2) - prev.astype(np.float64).mean(axis=2)
    return labels(d > cfg.theta, d < -cfg.theta, cfg)


class MeanGreyDiff:
    name = "fake"
    emits_first = False
    Config = FakeConfig
    capabilities = Capabilities(
        description="test plugin: mean-of-channels difference beyond ±θ",
        theta=ThetaRange(0.5, 255.0, integer=False, unit="grey levels"),
        frame_policy="pairwise",
        pooled=False,
        reference=pair_reference(plain_pair),
    )

    def __init__(self, config=None, rng=None):
        self.config = FakeConfig() if config is None else config
        self.on_val, self.off_val = polarity_labels(self.config)

    def init_state(self, first_frame, t_us=0):
        f = check_frame(first_frame)
        return f.astype(np.int32).sum(axis=2), f.shape

    def step(self, frame, state, t_us=0):
        f = check_frame(frame, state[1])
        s = f.astype(np.int32).sum(axis=2)
        d = s - state[0]
        th = 3.0 * self.config.theta  # sum of three channels: 3·mean
        out = np.zeros(s.shape, np.int8)
        out[d > th] = self.on_val
        out[d < -th] = self.off_val
        return out, (s, state[1])
"""


@pytest.fixture(scope="module", autouse=True)
def _warm_kernels() -> None:
    """Compile (or load) every built-in kernel before a plugin is installed.

    ``plugin_installer`` restores ``sys.modules`` after each test, dropping what was imported
    during it; numba imports some of its own extensions on the first kernel call, and importing
    them a second time fails ("duplicate registration"). So that first call happens here.
    """
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(bench, "_INPUTS", (("16x12->8x6", (12, 16), (6, 8)),))
        bench.run(quick=True)


@pytest.fixture
def fake(plugin_installer: Any) -> str:
    plugin_installer(
        "nrtool_fake_emulator_h4",
        PLUGIN,
        {"nrtool.emulators": {"fake": "nrtool_fake_emulator_h4:MeanGreyDiff"}},
    )
    return "fake"


@pytest.fixture(scope="module")
def noisy() -> FrameStream:
    return looming_box(64, 48, 8, 30.0, seed=2, noise_std=3.0)


def test_the_plugin_is_listed_after_the_builtins(fake: str) -> None:
    names = method_names()
    assert names[-1] == fake and names[:2] == ["m0", "m1"]
    assert "fake: test plugin: mean-of-channels difference beyond ±θ (θ 20 grey levels)" in (
        method_help()
    )
    assert capabilities(fake).frame_policy == "pairwise"


def test_cli_emulate_runs_the_plugin(fake: str, cli: Any, tmp_path: Path) -> None:
    clip = tmp_path / "clip.mp4"
    write_video(looming_box(64, 48, 10), clip, 30.0)
    out = tmp_path / "e.h5"
    code, stdout, err = cli(["emulate", clip, "-o", out, "--method", fake, "--json"])
    assert code == 0, err
    doc = json.loads(stdout)
    assert doc["method"] == fake
    ev = read_events_h5(out)
    assert len(ev) > 0
    code, _, err = cli(["emulate", clip, "-o", tmp_path / "x.h5", "--method", "fake2"])
    assert code != 0 and "fake" in err  # the plugin is among the listed choices


def test_compare_calibrates_within_the_declared_range(fake: str, noisy: FrameStream) -> None:
    target_rate = 20_000.0
    res = compare_frames(
        noisy, None, methods=[fake, "m1"], calibrate="rate", target_rate=target_rate
    )
    cal = res.summary["methods"][fake]["calibration"]
    thetas = [t for t, _ in cal["history"]]
    # The search starts at the declared bounds and stays inside them.
    assert thetas[:2] == [0.5, 255.0]
    assert all(0.5 <= t <= 255.0 for t in thetas)
    target = target_rate * res.summary["intervals"]["duration_s"]
    assert abs(cal["achieved"] - target) <= 0.1 * target
    assert res.runs[fake].params["theta"] == pytest.approx(cal["theta"])


def test_cli_compare_methods_with_calibration(fake: str, cli: Any, tmp_path: Path) -> None:
    clip = tmp_path / "clip.mp4"
    write_video(looming_box(64, 48, 8, 30.0, seed=2, noise_std=3.0), clip, 30.0)
    out = tmp_path / "cmp"
    argv = ["compare-methods", clip, "-o", out, "--methods", f"{fake},m4", "--calibrate", "rate",
            "--target-rate", "20000", "--no-figures", "--json"]  # fmt: skip
    code, stdout, err = cli(argv)
    assert code == 0, err
    summary = json.loads((out / "summary.json").read_text())
    assert json.loads(stdout) == summary
    assert set(summary["methods"]) == {fake, "m4"}
    assert summary["methods"][fake]["calibration"]["evaluations"] >= 3


def test_closed_loop_feedback_uses_the_declared_frame_policy(fake: str) -> None:
    frames = looming_box(160, 120, 4, 30.0, seed=1, noise_std=2.0)
    fb = make_feedback("raw-events", 0, {"method": fake})
    assert fb.frame_policy == "pair"
    res = fb(frames)
    assert res.info["presented"] == 1.0
    # The presented image is that of the newest pair alone.
    newest = np.concatenate([s.images for s in emulate(frames[-2:], fake)])[-1]
    assert res.info["n_events"] == float(np.count_nonzero(newest))
    assert res.info["n_events"] > 0


def test_bench_times_the_plugin_against_its_reference(
    fake: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(bench, "_INPUTS", (("64x48->16x12", (48, 64), (12, 16)),))
    rows = {r["method"]: r for r in bench.run(quick=True)}
    row = rows[fake]
    assert row["equal"] is True
    assert row["baseline_ms_per_frame"] > 0 and row["ms_per_frame"] > 0
    assert row["goal_ms"] is None and row["event_pixels"] > 0
    assert all(r["equal"] for r in rows.values())
