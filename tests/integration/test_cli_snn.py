"""``nrtool snn`` end to end on nrtool-written recordings (emulate-like frames and windows)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from nrtool.cli import main
from nrtool.core.events import EventArray
from nrtool.core.geometry import SensorGeometry
from nrtool.errors import ConfigError
from nrtool.experiments.offline_snn import bin_events, parse_duration_us
from nrtool.io.hdf5 import write_events_h5
from nrtool.snn.output import read_snn_h5


def _ok(args: list[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(args)
    assert exc.value.code == 0


def _emulated(path: Path, side: str = "right", n: int = 6) -> Path:
    """Events like ``nrtool emulate`` writes: one frame's events share its timestamp."""
    rng = np.random.default_rng(0)
    h, w = 240, 320
    cols = []
    for k in range(1, n + 1):
        img = np.zeros((h, w), np.int8)
        c0 = 230 if side == "right" else 30
        img[60:180, c0 : c0 + 60] = 1
        img[rng.random((h, w)) < 0.003] = -1
        yy, xx = np.nonzero(img)
        cols.append((xx, yy, np.full(len(xx), k * 33_333), img[yy, xx] > 0))
    x, y, t, p = (np.concatenate(c) for c in zip(*cols, strict=True))
    ev = EventArray.from_arrays(x, y, t, p, SensorGeometry(w, h))
    return write_events_h5(path, ev, attrs={"method": "m1"})


def test_frames_mode_writes_every_field_and_avoids(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = _emulated(tmp_path / "emu.h5")
    out = tmp_path / "snn.h5"
    _ok(["snn", str(src), "-o", str(out), "--frames", "--seed", "3"])
    assert "6 presentations" in capsys.readouterr().out
    steps, attrs = read_snn_h5(out)
    n = 6
    assert steps["activation"].shape == (n, 13, 18)
    assert steps["activation"].dtype == np.float32
    assert steps["fst_ms"].dtype == np.float32
    assert np.isinf(steps["fst_ms"]).any()
    assert steps["obstacle_mask"].dtype == np.bool_
    assert steps["phi_img"].shape == (n, 2)
    assert steps["phi_ee"].shape == (n, 3)
    assert steps["output_spikes"].shape == (n, 20, 1, 13, 18)
    assert steps["layer_counts"].shape == (n, 3)
    assert (steps["synops"] > 0).all()
    assert (steps["t_us"] == np.arange(1, n + 1) * 33_333).all()
    assert (steps["n_input_events"] > 0).all()
    assert (steps["compute_ms"] > 0).all()
    assert attrs["backend"] == "numba"
    assert attrs["mode"] == "frames"
    assert attrs["weight_seed"] == 1
    assert attrs["config_json"]["snn"]["w_c"] == 7.0
    # An obstacle on the image's right pushes the end effector to the image's left (+y).
    assert (steps["phi_img"][:, 0] < 0).all()
    assert (steps["phi_ee"][:, 1] > 0).all()
    assert (np.linalg.norm(steps["phi_img_clipped"], axis=1) <= 30.0 + 1e-9).all()


def test_same_seed_same_output_and_options(tmp_path: Path) -> None:
    src = _emulated(tmp_path / "emu.h5", side="left", n=3)
    a, b, c = tmp_path / "a.h5", tmp_path / "b.h5", tmp_path / "c.h5"
    _ok(["snn", str(src), "-o", str(a), "--seed", "1"])
    _ok(["snn", str(src), "-o", str(b), "--seed", "1"])
    _ok(["snn", str(src), "-o", str(c), "--seed", "1", "--weights-seed", "2",
          "--set", "snn.w_c=5", "--decoder", "spike-count", "--window", "33ms"])  # fmt: skip
    sa, _ = read_snn_h5(a)
    sb, _ = read_snn_h5(b)
    _sc, ac = read_snn_h5(c)
    for k in ("output_spikes", "phi_ee", "fst_ms"):
        assert np.array_equal(sa[k], sb[k])
    assert (sa["phi_ee"][:, 1] < 0).all()  # obstacle on the left → EE moves right
    assert ac["weight_seed"] == 2
    assert ac["decoder"] == "spike-count"
    assert ac["mode"] == "window"
    assert ac["config_json"]["snn"]["w_c"] == 5.0
    assert ac["window_us"] == 33_000


def test_plots_are_written(tmp_path: Path) -> None:
    src = _emulated(tmp_path / "emu.h5", n=2)
    _ok(["snn", str(src), "-o", str(tmp_path / "o.h5"), "--plot", str(tmp_path / "fig")])
    for name in ("raster.png", "potential_field.png", "compute_time.png", "phi.png"):
        p = tmp_path / "fig" / name
        assert p.stat().st_size > 5000
        assert p.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize(
    ("args", "message", "want"),
    [
        (["--set", "snn.w_c=-3"], "snn.w_c", 1),
        (["--set", "snn.nope=1"], "unknown key", 1),
        (["--device", "cuda", "--set", "snn.backend=numba"], "CPU only", 1),
        (["--device", "cuda", "--backend", "numba"], "CPU only", 1),
        # usage errors (exit 2): found while the options are parsed
        (["--decoder", "fsst"], "--decoder fsst: unknown decoder; expected one of ", 2),
        (["--backend", "nump"], "--backend nump: unknown snn backend; expected one of auto, ", 2),
        (["--device", "gpu"], "--device gpu: expected cpu, cuda or cuda:N", 2),
        (["--window", "33 parsecs"], "--window '33 parsecs': expected a duration", 2),
        (["--frames", "--window", "10ms"], "--frames and --window exclude each other", 2),
    ],
)
def test_bad_options_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], message: str, want: int
) -> None:
    src = _emulated(tmp_path / "emu.h5", n=1)
    with pytest.raises(SystemExit) as exc:
        main(["snn", str(src), "-o", str(tmp_path / "o.h5"), *args])
    assert exc.value.code == want
    err = capsys.readouterr().err
    assert message in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o.h5").exists()


def test_missing_file_and_usage_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["snn", str(tmp_path / "none.h5"), "-o", str(tmp_path / "o.h5")])
    assert exc.value.code == 1
    assert "none.h5" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["snn", str(tmp_path / "none.h5")])  # -o is required
    assert exc.value.code == 2


def test_parse_duration_and_binning() -> None:
    assert parse_duration_us("33ms") == parse_duration_us("0.033s") == parse_duration_us("33000us")
    with pytest.raises(ConfigError):
        parse_duration_us("0us")
    ev = EventArray.from_arrays(
        [0, 1, 2, 3], [0, 0, 0, 0], [0, 10, 40, 45], [1, 0, 1, 1], SensorGeometry(4, 1)
    )
    imgs, t, n = bin_events(ev, window_us=20)
    assert imgs.shape == (3, 1, 4)
    assert t.tolist() == [20, 40, 60]
    assert n.tolist() == [2, 0, 2]
    imgs, t, n = bin_events(ev, window_us=None)
    assert t.tolist() == [0, 10, 40, 45]
    assert n.tolist() == [1, 1, 1, 1]
    assert imgs[1].tolist() == [[0, -1, 0, 0]]
