"""Issue 9: numeric options are checked at the edge; ``--compression`` on every HDF5 writer.

A non-finite, out-of-range or memory-bomb value is a usage error (exit 2) with one line that
names the option and its range, raised while the options are parsed, before any input is read
(the input paths below do not even exist).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from nrtool.core import EventArray, SensorGeometry
from nrtool.io.hdf5 import read_events_h5, write_events_h5
from nrtool.synthetic import looming_box, write_video

EMU = ["emulate", "in.mp4", "-o", "o.h5"]
CONV = ["convert", "in.h5", "-o", "o.h5"]
SNN = ["snn", "in.h5", "-o", "o.h5"]
CMP = ["compare-methods", "in.mp4", "-o", "out"]
TRIAL = ["replay-trial", "--scenario", "12", "-o", "out"]
RUN = ["run", "r.toml"]

BAD = [
    (EMU, "--theta", "inf"),
    (EMU, "--theta", "-inf"),
    (EMU, "--theta", "nan"),
    (EMU, "--start", "nan"),
    (EMU, "--start", "-1"),
    (EMU, "--start", "inf"),
    (EMU, "--stop", "nan"),
    (EMU, "--stop", "0"),
    (EMU, "--fps", "nan"),
    (EMU, "--fps", "inf"),
    (EMU, "--fps", "0"),
    (EMU, "--fps", "-30"),
    (EMU, "--fps", "1e-9"),  # 10⁹ s per frame: a 10¹² entry ms index
    (EMU, "--fps", "1e9"),  # below the µs time base
    (EMU, "--seed", str(2**64)),
    (EMU, "--seed", str(2**63)),
    (EMU, "--seed", "-1"),
    (EMU, "--size", "65536x65536"),  # cv2.error before
    (EMU, "--size", "0x10"),
    (EMU, "--size", "160by120"),
    (EMU, "--erosion", "1000000"),  # a 10¹² byte kernel
    (EMU, "--erosion", "-1"),
    (CONV, "--start", "nan"),
    (CONV, "--stop", "inf"),
    (CONV, "--stop", "-2"),
    (SNN, "--seed", "-1"),
    (SNN, "--seed", str(2**64)),
    (SNN, "--weights-seed", str(2**64)),
    (SNN, "--weights-seed", "-3"),
    (CMP, "--pool", "0"),
    (CMP, "--pool", "100000"),
    (CMP, "--tolerance", "nan"),
    (CMP, "--tolerance", "0"),
    (CMP, "--tolerance", "2"),
    (CMP, "--target-rate", "inf"),
    (CMP, "--target-rate", "0"),
    (CMP, "--seed", "-1"),
    (CMP, "--size", "9000x10"),
    (CMP, "--start", "nan"),
    (TRIAL, "--seed", str(2**64)),
    (RUN, "--jobs", "0"),
    (RUN, "--jobs", "100000"),
]


@pytest.mark.parametrize(
    ("argv", "option", "value"), BAD, ids=[f"{a[0]}{o}={v}" for a, o, v in BAD]
)
def test_bad_numeric_option_is_a_one_line_usage_error(
    cli: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, argv: list[str], option: str,
    value: str,
) -> None:  # fmt: skip
    monkeypatch.chdir(tmp_path)
    code, out, err = cli([*argv, option, value])
    assert code == 2, err
    assert err.startswith(f"error: {option} ")
    assert "expected" in err or "must be" in err
    assert len(err.strip().splitlines()) == 1
    assert out == ""
    assert list(tmp_path.iterdir()) == []  # nothing written, nothing created


@pytest.mark.parametrize(
    ("option", "value"), [("--fps", "1e-9"), ("--erosion", "1000000"), ("--seed", str(2**64))]
)
def test_memory_bombs_are_refused_under_a_cap(
    run_capped: Any, tmp_path: Path, option: str, value: str
) -> None:
    clip = write_video(looming_box(32, 24, 4), tmp_path / "c.mp4", 30.0)
    res = run_capped(argv=["emulate", clip, "-o", tmp_path / "o.h5", option, value], timeout=60)
    assert res.returncode == 2, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert option in res.stderr


def test_bounds_are_accepted(cli: Any, tmp_path: Path) -> None:
    import cv2

    from nrtool.cli._options import MAX_ERODE, MIN_FPS

    d = tmp_path / "imgs"
    d.mkdir()
    for k, f in enumerate(looming_box(32, 24, 3).frames):
        cv2.imwrite(str(d / f"f{k}.png"), np.ascontiguousarray(f))
    argv = ["emulate", d, "-o", tmp_path / "o.h5", "-q", "--fps", str(MIN_FPS)]
    code, _, err = cli([*argv, "--erosion", str(MAX_ERODE), "--seed", str(2**63 - 1)])
    assert code == 0, err
    with h5py.File(tmp_path / "o.h5") as h5:
        assert h5.attrs["seed"] == 2**63 - 1
        assert h5.attrs["fps_override"] == pytest.approx(MIN_FPS)


def test_snn_window_that_would_not_fit_memory(run_capped: Any, tmp_path: Path) -> None:
    ev = EventArray.from_arrays([0, 5], [0, 5], [0, 10_000_000], [1, 0], SensorGeometry(64, 48))
    src = write_events_h5(tmp_path / "ev.h5", ev)
    res = run_capped(argv=["snn", src, "-o", tmp_path / "o.h5", "--window", "1us"], timeout=120)
    assert res.returncode == 1, res.stderr
    assert "--window 1us" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o.h5").exists()


# ----------------------------------------------------------------------------- compression
PLAIN_H5PY = """
import sys
sys.modules["hdf5plugin"] = None  # no plugin, as a user of plain h5py has
import h5py
with h5py.File(sys.argv[1], "r") as f:
    name = sys.argv[2]
    print(f[name].compression, int(f[name][()].sum()))
"""


def _plain_h5py(path: Path, dataset: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, HDF5_PLUGIN_PATH=str(path.parent / "no-plugins"))
    return subprocess.run(
        [sys.executable, "-c", PLAIN_H5PY, str(path), dataset], capture_output=True, text=True,
        timeout=120, env=env, check=False,
    )  # fmt: skip


@pytest.fixture(scope="module")
def clip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_video(looming_box(32, 24, 6), tmp_path_factory.mktemp("c") / "c.mp4", 30.0)


@pytest.mark.parametrize("comp", ["blosc-lz4", "gzip", "none"])
def test_emulate_compression_round_trips(cli: Any, clip: Path, tmp_path: Path, comp: str) -> None:
    ref, out = tmp_path / "ref.h5", tmp_path / f"{comp}.h5"
    assert cli(["emulate", clip, "-o", ref, "-q"])[0] == 0  # the default
    code, _, err = cli(["emulate", clip, "-o", out, "-q", "--compression", comp.upper()])
    assert code == 0, err
    assert read_events_h5(out).equals(read_events_h5(ref))
    with h5py.File(out) as h5, h5py.File(ref) as h0:
        d = h5["events/t"]
        want = {"gzip": "gzip", "none": None}.get(comp)
        if comp == "blosc-lz4":
            assert "32001" in d._filters  # Blosc's registered filter id
        else:
            assert d.compression == want
        assert "32001" in h0["events/t"]._filters  # default stays Blosc-LZ4
    res = _plain_h5py(out, "events/t")
    if comp == "blosc-lz4":
        assert res.returncode != 0  # the plugin is needed: what README's note is about
    else:
        assert res.returncode == 0, res.stderr
        assert res.stdout.split()[0] == str(want)


@pytest.mark.parametrize("comp", ["gzip", "blosc-lz4", "none"])
def test_snn_compression_round_trips(cli: Any, tmp_path: Path, comp: str) -> None:
    from nrtool.snn.output import read_snn_h5

    rng = np.random.default_rng(1)
    n = 3000
    ev = EventArray.from_arrays(
        rng.integers(0, 64, n), rng.integers(0, 48, n), np.sort(rng.integers(0, 100_000, n)),
        rng.integers(0, 2, n), SensorGeometry(64, 48),
    )  # fmt: skip
    src = write_events_h5(tmp_path / "ev.h5", ev)
    outs = {}
    for c in ("gzip", comp):
        outs[c] = tmp_path / f"snn_{c}.h5"
        code, _, err = cli(["snn", src, "-o", outs[c], "--compression", c, "--force"])
        assert code == 0, err
    a, _ = read_snn_h5(outs["gzip"])
    b, _ = read_snn_h5(outs[comp])
    for k in ("activation", "obstacle_mask", "output_spikes", "t_us", "n_input_events"):
        np.testing.assert_array_equal(a[k], b[k])
    res = _plain_h5py(outs[comp], "steps/output_spikes")
    assert (res.returncode == 0) == (comp != "blosc-lz4"), res.stderr


def test_help_lists_the_compression_choices(cli: Any) -> None:
    for cmd in ("emulate", "convert", "snn"):
        code, out, _ = cli([cmd, "--help"])
        assert code == 0
        assert "blosc-lz4" in out
        assert "gzip" in out
        assert "none" in out
        assert "--force" in out


@pytest.mark.parametrize("comp", ["gzip", "none", "blosc-lz4"])
def test_convert_compression(cli: Any, tmp_path: Path, comp: str) -> None:
    ev = EventArray.from_arrays([1, 2, 3], [1, 2, 3], [10, 20, 30], [1, 0, 1], SensorGeometry(8, 8))
    src = write_events_h5(tmp_path / "a.h5", ev)
    out = tmp_path / "b.h5"
    code, _, err = cli(["convert", src, "-o", out, "--compression", comp])
    assert code == 0, err
    assert read_events_h5(out).equals(ev)
    res = _plain_h5py(out, "events/t")
    assert (res.returncode == 0) == (comp != "blosc-lz4"), res.stderr
