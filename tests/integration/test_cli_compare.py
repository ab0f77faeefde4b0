"""``nrtool compare-methods``: outputs, --json, calibration, exit codes 0/1/2 and messages."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from nrtool.cli import main
from nrtool.core import EventArray
from nrtool.emulate import emulate_events
from nrtool.io.hdf5 import write_events_h5
from nrtool.io.video import VideoRecording
from nrtool.synthetic import looming_box, write_video


@pytest.fixture(scope="module")
def clip(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    d = tmp_path_factory.mktemp("cmp")
    video = write_video(looming_box(64, 48, 8, 30.0, seed=1, noise_std=2.0), d / "clip.mp4", 30.0)
    frames = VideoRecording(video).read_frames()
    ev = EventArray.concat(list(emulate_events(frames, "dvs", {}, np.random.default_rng(9))))
    ref = write_events_h5(d / "real.h5", ev)
    return video, Path(ref) if ref is not None else d / "real.h5"


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as exc:
        main([*argv])
    out, err = capsys.readouterr()
    code = exc.value.code
    return (0 if code is None else int(code)), out, err


def test_compare_writes_results_and_table(
    clip: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    video, ref = clip
    out = tmp_path / "res"
    argv = ["compare-methods", str(video), "--reference", str(ref), "-o", str(out)]
    code, stdout, err = run([*argv, "--methods", "m1,m4,dvs", "--set", "m1.theta=20"], capsys)
    assert code == 0, err
    assert {p.name for p in out.iterdir()} == {
        "summary.json",
        "per_interval.csv",
        "agreement.png",
        "event_counts.png",
        "pairwise.png",
        "examples.png",
    }
    s = json.loads((out / "summary.json").read_text())
    assert s["reference"]["source"] == "--reference"
    assert len(s["reference"]["sha256"]) == len(s["input"]["sha256"]) == 64
    assert s["methods"]["m1"]["theta"] == 20.0
    assert s["parameters"]["methods"] == ["m1", "m4", "dvs"]
    assert s["seed"] == 0
    assert s["methods"]["dvs"]["agreement"]["corr"] > 0.5
    for name in ("m1", "m4", "dvs", "corr", "IoU"):
        assert name in stdout
    # Existing results are never replaced without --force (exit 1, one line).
    code, _, err = run([*argv, "--methods", "m1"], capsys)
    assert code == 1
    assert "--force" in err
    assert err.startswith("error:")
    code, _, _ = run([*argv, "--methods", "m1", "--force", "--no-figures"], capsys)
    assert code == 0


def test_json_and_calibration_without_reference(
    clip: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    video, _ = clip
    argv = ["compare-methods", str(video), "-o", str(tmp_path / "r"), "--methods", "m3,m5"]
    code, stdout, err = run(
        [*argv, "--calibrate", "rate", "--target-rate", "20000", "--json", "--seed", "3"], capsys
    )
    assert code == 0, err
    s = json.loads(stdout)
    assert s["reference"] is None
    assert s["seed"] == 3
    assert s["calibration_target"]["target_rate"] == 20000.0
    for m in ("m3", "m5"):
        cal = s["methods"][m]["calibration"]
        assert cal["theta"] == s["methods"][m]["theta"]
        assert s["methods"][m]["agreement"] is None
    assert float(s["methods"]["m5"]["theta"]).is_integer()
    assert s["methods"]["m5"]["theta"] >= 4


def test_same_seed_same_summary(
    clip: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    video, ref = clip
    outs = []
    for k in range(2):
        argv = [
            "compare-methods",
            str(video),
            "--reference",
            str(ref),
            "-o",
            str(tmp_path / f"{k}"),
        ]
        assert run([*argv, "--methods", "dvs", "--seed", "7", "--no-figures"], capsys)[0] == 0
        s = json.loads((tmp_path / f"{k}" / "summary.json").read_text())
        s.pop("wall_s")
        outs.append(s)
    assert outs[0] == outs[1]


@pytest.mark.parametrize(
    ("args", "message", "want"),
    [
        (["--methods", "m1,m9"], "--methods m9: unknown emulation method", 2),
        (["--calibrate", "rate"], "--target-rate", 1),
        (["--set", "theta=3"], "METHOD.KEY", 1),
        (["--set", "m2.theta=3", "--methods", "m1"], "m2", 1),
        (["--set", "m1.thetta=3", "--methods", "m1"], "thetta", 1),
        (["--start", "1", "--stop", "0.5"], "--stop 0.5: expected a time after --start 1 s", 2),
        (["--reference", "missing.h5"], "missing.h5", 1),
    ],
)
def test_bad_options_one_line(
    clip: tuple[Path, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    args: list[str],
    message: str,
    want: int,
) -> None:
    video, _ = clip
    out = tmp_path / "x"
    code, _, err = run(["compare-methods", str(video), "-o", str(out), *args], capsys)
    assert code == want, err
    assert message in err
    assert err.startswith("error:")
    assert len(err.strip().splitlines()) == 1
    assert not (out / "summary.json").exists()


def test_bad_calibrate_is_clicks_usage_error(
    clip: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    video, _ = clip
    code, _, err = run(
        ["compare-methods", str(video), "-o", str(tmp_path / "x"), "--calibrate", "quick"], capsys
    )
    assert code == 2
    assert "'quick' is not one of 'none', 'rate', 'active'" in err
    assert not (tmp_path / "x").exists()
    _, out, _ = run(["compare-methods", "--help"], capsys)
    assert "--calibrate <none|rate|active>" in out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--size", "64by48"], "--size"),
        (["--pool", "0"], "--pool"),
        (["--tolerance", "nan"], "--tolerance"),
        (["--target-rate", "-5"], "--target-rate"),
    ],
)
def test_bad_option_values_exit_2_one_line(
    clip: tuple[Path, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    args: list[str],
    message: str,
) -> None:
    video, _ = clip
    out = tmp_path / "x"
    code, _, err = run(["compare-methods", str(video), "-o", str(out), *args], capsys)
    assert code == 2, err
    assert err.startswith(f"error: {message}")
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_usage_errors_exit_2_and_help(
    clip: tuple[Path, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    video, _ = clip
    assert run(["compare-methods", str(video)], capsys)[0] == 2  # -o missing
    assert run(["compare-methods", str(video), "-o", "x", "--pool", "two"], capsys)[0] == 2
    code, out, _ = run(["compare-methods", "--help"], capsys)
    assert code == 0
    assert "--calibrate" in out
    assert "--reference" in out
