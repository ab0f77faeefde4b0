"""``nrtool emulate``: outputs, attributes, side outputs, exit codes and messages."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest

from nrtool.cli import main
from nrtool.core import EventArray
from nrtool.emulate import emulate_events
from nrtool.io.hdf5 import read_events_h5
from nrtool.synthetic import looming_box, write_video


@pytest.fixture(scope="module")
def clip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("cli") / "clip.mp4"
    write_video(looming_box(64, 48, 12), path, 30.0)
    return path


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as exc:
        main([*argv])
    out, err = capsys.readouterr()
    code = exc.value.code
    return (0 if code is None else int(code)), out, err


def test_emulate_writes_documented_layout(
    clip: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "e.h5"
    code, stdout, _ = run(
        [
            "emulate",
            str(clip),
            "-o",
            str(out),
            "--method",
            "M1",
            "--theta",
            "20",
            "--seed",
            "7",
            "--quiet",
        ],
        capsys,
    )
    assert code == 0
    assert "events:" in stdout
    assert str(out) in stdout
    with h5py.File(out, "r") as h5:
        a = dict(h5.attrs)
        assert set(h5["events"]) >= {"x", "y", "t", "p", "ms_to_idx"}
        n = h5["events/t"].shape[0]
    assert a["format"] == "nrtool-events"
    assert a["method"] == "m1"
    params = json.loads(a["params_json"])
    assert params["theta"] == 20.0
    assert set(params) >= {"theta", "theta_uint8", "record_off", "off_as_on"}
    assert a["source"] == str(clip)
    import hashlib

    assert a["source_sha256"] == hashlib.sha256(clip.read_bytes()).hexdigest()
    assert (a["erosion"], a["size"], a["seed"]) == (0, "64x48", 7)
    assert (a["width"], a["height"], a["n_frames"], a["n_images"]) == (64, 48, 12, 11)
    ev = read_events_h5(out)
    assert len(ev) == n > 0
    assert f"events: {n} " in stdout
    # The file holds exactly what the library emulates from the same frames.
    from nrtool.io.video import VideoRecording

    want = EventArray.concat(
        list(emulate_events(VideoRecording(clip).frames(), "m1", {"theta": 20}))
    )
    assert ev.equals(want)


def test_size_erosion_preview_images(
    clip: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out, pv, imgs = tmp_path / "s.h5", tmp_path / "pv.mp4", tmp_path / "pngs"
    code, _, _ = run(
        [
            "emulate",
            str(clip),
            "-o",
            str(out),
            "--size",
            "32x24",
            "--erosion",
            "2",
            "--preview",
            str(pv),
            "--images",
            str(imgs),
            "-q",
        ],
        capsys,
    )
    assert code == 0
    ev = read_events_h5(out)
    assert (ev.sensor.width, ev.sensor.height) == (32, 24)
    with h5py.File(out, "r") as h5:
        assert h5.attrs["size"] == "32x24"
        assert h5.attrs["erosion"] == 2
        assert h5.attrs["input_size"] == "64x48"
    cap = cv2.VideoCapture(str(pv))
    n = 0
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        assert frame.shape == (48, 64, 3)
        n += 1
    cap.release()
    assert n == 11
    pngs = sorted(imgs.glob("event_*.png"))
    assert len(pngs) == 11
    first = cv2.imread(str(pngs[0]), cv2.IMREAD_UNCHANGED)
    assert first is not None
    assert first.shape == (24, 32)
    assert set(np.unique(first)) <= {0, 128, 255}
    lines = (imgs / "timestamps.txt").read_text().splitlines()
    assert len(lines) == 11
    assert lines[0].endswith("event_000001.png")
    assert not list(tmp_path.glob(".*partial*"))


def test_dvs_and_m5_and_set(clip: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "d.h5"
    code, _, _ = run(
        [
            "emulate",
            str(clip),
            "-o",
            str(out),
            "-m",
            "dvs",
            "--set",
            "refractory_s=0",
            "--seed",
            "1",
            "-q",
        ],
        capsys,
    )
    assert code == 0
    a = read_events_h5(out)
    with h5py.File(out, "r") as h5:
        assert json.loads(h5.attrs["params_json"])["refractory_s"] == 0
    out2 = tmp_path / "d2.h5"
    run(
        [
            "emulate",
            str(clip),
            "-o",
            str(out2),
            "-m",
            "dvs",
            "--set",
            "refractory_s=0",
            "--seed",
            "1",
            "-q",
        ],
        capsys,
    )
    assert read_events_h5(out2).equals(a)  # same seed → identical file content
    code, _, _ = run(
        ["emulate", str(clip), "-o", str(tmp_path / "m5.h5"), "-m", "m5", "-q"], capsys
    )
    assert code == 0


def test_start_stop_window(clip: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "w.h5"
    code, _, _ = run(
        ["emulate", str(clip), "-o", str(out), "--start", "0.1", "--stop", "0.25", "-q"], capsys
    )
    assert code == 0
    with h5py.File(out, "r") as h5:
        assert h5.attrs["n_frames"] == 5  # frames at 100.0, 133.3, 166.7, 200.0, 233.3 ms
        assert h5.attrs["start_s"] == pytest.approx(0.1)


def test_image_folder_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    fs = looming_box(32, 24, 5)
    (tmp_path / "imgs").mkdir()
    for k, f in enumerate(fs.frames):
        cv2.imwrite(str(tmp_path / "imgs" / f"f{k}.png"), np.ascontiguousarray(f))
    out = tmp_path / "i.h5"
    code, _, _ = run(
        ["emulate", str(tmp_path / "imgs"), "-o", str(out), "--fps", "10", "-q"], capsys
    )
    assert code == 0
    ev = read_events_h5(out)
    assert set(np.unique(ev.t).tolist()) <= {100_000, 200_000, 300_000, 400_000}


def test_unknown_method_lists_methods_and_closest(
    clip: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = run(
        ["emulate", str(clip), "-o", str(tmp_path / "x.h5"), "--method", "M11"], capsys
    )
    assert code == 2  # a usage error, raised while the options are parsed
    assert err.startswith("error: --method M11: unknown emulation method; expected one of ")
    assert "dvs, m0, m1, m2, m3, m4, m5" in err
    assert "did you mean m1" in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.h5").exists()


def test_bad_choice_is_clicks_usage_error(
    clip: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, err = run(
        ["emulate", str(clip), "-o", str(tmp_path / "x.h5"), "--resize", "cubic"], capsys
    )
    assert code == 2
    assert "Usage: nrtool emulate" in err
    assert "'cubic' is not one of 'max', 'nearest', 'linear_label'" in err
    assert out == ""
    assert not (tmp_path / "x.h5").exists()
    code, out, _ = run(["emulate", "--help"], capsys)
    assert "--resize <max|nearest|linear_label>" in out


@pytest.mark.parametrize(
    ("args", "message", "want"),
    [
        (["--method", "m5", "--theta", "3"], "theta >= 4", 1),
        (["--size", "160by120"], "--size", 2),  # values checked at the edge: usage errors
        (["--set", "thetta=3"], "thetta", 1),
        (["--erosion", "-1"], "--erosion", 2),
        (["--start", "2", "--stop", "1"], "--stop 1: expected a time after --start 2 s", 2),
    ],
)
def test_bad_options_exit_1_or_2_one_line(
    clip: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    args: list[str],
    message: str,
    want: int,
) -> None:
    code, _, err = run(["emulate", str(clip), "-o", str(tmp_path / "x.h5"), *args], capsys)
    assert code == want
    assert len(err.strip().splitlines()) == 1
    assert message in err
    assert err.startswith("error:")
    assert not (tmp_path / "x.h5").exists()


def test_missing_input_exit_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(
        ["emulate", str(tmp_path / "nope.mp4"), "-o", str(tmp_path / "x.h5")], capsys
    )
    assert code == 1
    assert "nope.mp4" in err
    assert "no such file" in err


def test_input_without_frames_exit_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from nrtool.core import SensorGeometry
    from nrtool.io.hdf5 import write_events_h5

    h5 = tmp_path / "ev.h5"
    write_events_h5(h5, EventArray.from_arrays([1], [1], [5], [1], SensorGeometry(4, 4)))
    code, _, err = run(["emulate", str(h5), "-o", str(tmp_path / "x.h5")], capsys)
    assert code == 1
    assert "no frame stream" in err


def test_usage_errors_exit_2(clip: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, _ = run(["emulate", str(clip)], capsys)  # -o missing
    assert code == 2
    code, _, _ = run(["emulate", str(clip), "-o", "x.h5", "--theta", "abc"], capsys)
    assert code == 2


def test_help_mentions_erosion_default(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(["emulate", "--help"], capsys)
    assert code == 0
    assert "--erosion" in out
    assert "Default 0" in out


# ---------------------------------------------------------------------------- --config
RECIPES = Path(__file__).resolve().parents[2] / "recipes"


def _params(path: Path) -> tuple[str, dict[str, object]]:
    with h5py.File(path, "r") as h5:
        return str(h5.attrs["method"]), json.loads(h5.attrs["params_json"])


@pytest.mark.parametrize(
    ("recipe", "theta"), [("emulate_m1_sim.toml", 28.0), ("emulate_m1_real.toml", 45.0)]
)
def test_config_recipes_set_method_and_params(
    clip: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], recipe: str, theta: float
) -> None:
    out = tmp_path / "e.h5"
    code, _, err = run(
        ["emulate", str(clip), "-o", str(out), "--config", str(RECIPES / recipe), "-q"], capsys
    )
    assert code == 0, err
    method, params = _params(out)
    assert (method, params["theta"]) == ("m1", theta)


def test_config_command_line_overrides_file(
    clip: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "m4.toml"
    cfg.write_text('method = "M4"\n[params]\ntheta = 0.3\neps = 1e-5\n')
    out = tmp_path / "a.h5"
    assert run(["emulate", str(clip), "-o", str(out), "-c", str(cfg), "-q"], capsys)[0] == 0
    assert _params(out)[0] == "m4"
    assert (_params(out)[1]["theta"], _params(out)[1]["eps"]) == (0.3, 1e-5)
    out2 = tmp_path / "b.h5"
    argv = ["emulate", str(clip), "-o", str(out2), "-c", str(cfg), "--theta", "0.5"]
    assert run([*argv, "--set", "eps=1e-4", "-q"], capsys)[0] == 0
    assert (_params(out2)[1]["theta"], _params(out2)[1]["eps"]) == (0.5, 1e-4)
    # --method wins; the file's params are then checked against that method: eps is M4's only.
    argv = ["emulate", str(clip), "-o", str(tmp_path / "c.h5"), "-c", str(cfg), "-m", "m1"]
    code, _, err = run(argv, capsys)
    assert code == 1
    assert "eps" in err
    assert str(cfg) in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('method = "M1"\nthetta = 3\n', "'thetta'"),
        ('method = "M1"\n[params]\nthetta = 3\n', "params.thetta: unknown key"),
        ('method = "M1"\n[params]\ntheta = -3\n', "params.theta"),
        ('method = "M9"\n', "m9"),
        ("method = 1\n", "method must be a string"),
        ('method = "M1"\nparams = 3\n', "params must be a table"),
        ("method = \n", "invalid TOML"),
    ],
)
def test_config_errors_exit_1_one_line(
    clip: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, message: str
) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    out = tmp_path / "x.h5"
    code, _, err = run(["emulate", str(clip), "-o", str(out), "--config", str(cfg)], capsys)
    assert code == 1
    assert message in err
    assert err.startswith("error:")
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_config_missing_file_exit_1(
    clip: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = str(tmp_path / "no.toml")
    argv = ["emulate", str(clip), "-o", str(tmp_path / "x.h5"), "--config", cfg]
    code, _, err = run(argv, capsys)
    assert code == 1
    assert "no.toml" in err
