"""Issue 9, data safety at the CLI edge: no output replaces an input or another output.

Every case is refused before any work with one line naming both paths (exit 2) and leaves every
file byte-identical; an existing output is replaced only with ``--force``, and only once the new
one is complete. Special inputs (FIFOs) are refused instead of blocking; warnings are one line.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from nrtool.core import EventArray, SensorGeometry
from nrtool.io.hdf5 import write_events_h5
from nrtool.synthetic import looming_box, write_video


def _digest(root: Path) -> dict[str, str]:
    """sha256 of every file under ``root`` (or of ``root`` itself)."""
    files = [root] if root.is_file() else sorted(p for p in root.rglob("*") if p.is_file())
    return {str(p): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


@pytest.fixture
def clip(tmp_path: Path) -> Path:
    return write_video(looming_box(32, 24, 6), tmp_path / "clip.mp4", 30.0)


@pytest.fixture
def imgdir(tmp_path: Path) -> Path:
    d = tmp_path / "imgs"
    d.mkdir()
    for k, f in enumerate(looming_box(32, 24, 5).frames):
        cv2.imwrite(str(d / f"f{k}.png"), np.ascontiguousarray(f))
    (d / "timestamps.txt").write_text("".join(f"{k / 10:.6f} f{k}.png\n" for k in range(5)))
    return d


@pytest.fixture
def events_h5(tmp_path: Path) -> Path:
    rng = np.random.default_rng(0)
    n = 2000
    ev = EventArray.from_arrays(
        rng.integers(0, 32, n), rng.integers(0, 24, n), np.sort(rng.integers(0, 200_000, n)),
        rng.integers(0, 2, n), SensorGeometry(32, 24),
    )  # fmt: skip
    return write_events_h5(tmp_path / "ev.h5", ev)


def _refused(cli: Any, argv: list[Any], *names: Path | str, code: int = 2) -> str:
    got, _, err = cli(argv)
    assert got == code, err
    assert err.startswith("error: ")
    assert len(err.strip().splitlines()) == 1
    for n in names:
        assert str(n) in err
    return err


# ------------------------------------------------------------------------- issue's cases
def test_emulate_preview_onto_the_input_video(cli: Any, clip: Path, tmp_path: Path) -> None:
    before = _digest(clip)
    _refused(cli, ["emulate", clip, "-o", tmp_path / "e.h5", "--preview", clip], clip)
    assert _digest(clip) == before
    assert not (tmp_path / "e.h5").exists()


def test_emulate_preview_onto_the_events_output(cli: Any, clip: Path, tmp_path: Path) -> None:
    same = tmp_path / "same.mp4"
    _refused(cli, ["emulate", clip, "-o", same, "--preview", same], "-o", "--preview", same)
    assert not same.exists()


def test_emulate_images_into_the_input_folder(cli: Any, imgdir: Path, tmp_path: Path) -> None:
    before = _digest(imgdir)
    _refused(cli, ["emulate", imgdir, "-o", tmp_path / "x.h5", "--images", imgdir], imgdir)
    assert _digest(imgdir) == before
    # An output file inside the input folder is refused too (the next run would read it).
    _refused(cli, ["emulate", imgdir, "-o", imgdir / "x.h5"], imgdir)
    assert _digest(imgdir) == before


def test_images_folder_holding_the_input(cli: Any, clip: Path, tmp_path: Path) -> None:
    _refused(cli, ["emulate", clip, "-o", tmp_path / "o" / "e.h5", "--images", tmp_path], clip)


def test_snn_onto_its_events(cli: Any, events_h5: Path) -> None:
    before = _digest(events_h5)
    _refused(cli, ["snn", events_h5, "-o", events_h5], events_h5)
    assert _digest(events_h5) == before


def test_emulate_onto_a_converted_recording(cli: Any, tmp_path: Path) -> None:
    from nrtool.core import FrameStream

    fs = looming_box(32, 24, 5)
    rec = tmp_path / "R.h5"
    ev = EventArray.from_arrays([1, 2], [1, 2], [10, 20], [1, 0], SensorGeometry(32, 24))
    write_events_h5(rec, ev, frames=FrameStream(fs.frames, fs.t, fs.color))
    before = _digest(rec)
    _refused(cli, ["emulate", rec, "-o", rec], rec)
    assert _digest(rec) == before


@pytest.mark.parametrize("link", ["symlink", "hardlink"])
@pytest.mark.parametrize("option", ["-o", "--preview"])
def test_links_to_the_input_are_the_input(
    cli: Any, clip: Path, tmp_path: Path, link: str, option: str
) -> None:
    alias = tmp_path / f"alias_{link}.mp4"
    (os.symlink if link == "symlink" else os.link)(clip, alias)
    before = _digest(clip)
    argv = ["emulate", clip, "-o", tmp_path / "e.h5", "--preview", tmp_path / "p.mp4"]
    argv[argv.index(option) + 1] = alias
    _refused(cli, argv, alias, clip)
    assert _digest(clip) == before


def test_convert_and_snn_through_a_symlink(cli: Any, events_h5: Path, tmp_path: Path) -> None:
    alias = tmp_path / "alias.h5"
    alias.symlink_to(events_h5)
    before = _digest(events_h5)
    _refused(cli, ["convert", events_h5, "-o", alias], alias, events_h5)
    _refused(cli, ["snn", alias, "-o", events_h5], alias, events_h5)
    assert _digest(events_h5) == before


def test_snn_plot_folder_and_output(cli: Any, events_h5: Path, tmp_path: Path) -> None:
    _refused(cli, ["snn", events_h5, "-o", tmp_path / "o.h5", "--plot", tmp_path], events_h5)
    plots = tmp_path / "plots"
    _refused(cli, ["snn", events_h5, "-o", plots / "raster.png", "--plot", plots], "--plot")


def test_folder_outputs_of_other_commands(cli: Any, clip: Path, tmp_path: Path) -> None:
    _refused(cli, ["compare-methods", clip, "-o", tmp_path], clip)
    recipe = tmp_path / "r.toml"
    recipe.write_text('name = "r"\nkind = "trials"\n')
    _refused(cli, ["run", recipe, "-o", tmp_path], recipe)
    runs = tmp_path / "runs"
    runs.mkdir()
    _refused(cli, ["report", "table", runs, "-o", runs / "t.md"], runs)
    _refused(cli, ["report", "plot", runs, "-o", tmp_path], runs)
    traj = tmp_path / "trajectory.csv"
    traj.write_text("t,x,y,z\n")
    _refused(cli, ["replay-trial", "--from-recording", traj, "-o", tmp_path], traj)


# ------------------------------------------------------------------------- existing outputs
def test_existing_output_needs_force_and_survives_a_failed_run(
    cli: Any, clip: Path, tmp_path: Path
) -> None:
    out, pv, imgs = tmp_path / "e.h5", tmp_path / "p.mp4", tmp_path / "pngs"
    base = ["emulate", clip, "-o", out, "--preview", pv, "--images", imgs, "-q"]
    assert cli(base)[0] == 0
    before = _digest(tmp_path)
    for extra in ([], ["--method", "m4"]):
        err = _refused(cli, [*base, *extra], out, code=1)
        assert "--force" in err
    # Only -o absent: the preview and the images folder still need --force.
    (tmp_path / "keep.h5").write_bytes(out.read_bytes())
    out.unlink()
    assert "--preview" in _refused(cli, base, pv, code=1)
    (tmp_path / "keep.h5").replace(out)
    assert _digest(tmp_path) == before
    # --force with a run that fails half-way (an empty window): everything stays as it was.
    code, _, err = cli([*base, "--force", "--start", "100"])
    assert code == 1, err
    assert _digest(tmp_path) == before
    assert not [p for p in tmp_path.rglob(".*") if "partial" in p.name]
    # --force with a good run replaces every output.
    assert cli([*base, "--force", "--method", "m4"])[0] == 0
    after = _digest(tmp_path)
    assert after[str(out)] != before[str(out)]
    assert after[str(pv)] != before[str(pv)]
    assert (imgs / "timestamps.txt").read_text().count("\n") == 5
    assert not [p for p in tmp_path.rglob(".*") if "partial" in p.name]


@pytest.mark.parametrize("command", ["convert", "snn"])
def test_convert_and_snn_need_force(
    cli: Any, events_h5: Path, tmp_path: Path, command: str
) -> None:
    out = tmp_path / "out.h5"
    out.write_bytes(b"precious")
    _refused(cli, [command, events_h5, "-o", out], out, code=1)
    assert out.read_bytes() == b"precious"
    code, _, err = cli([command, events_h5, "-o", out, "--force"])
    assert code == 0, err
    assert out.read_bytes()[:8] == b"\x89HDF\r\n\x1a\n"


def test_report_table_needs_force(cli: Any, tmp_path: Path) -> None:
    out = tmp_path / "t.md"
    out.write_text("old")
    _refused(cli, ["report", "table", tmp_path / "runs", "-o", out], out, code=1)
    assert out.read_text() == "old"


def test_outputs_that_are_folders_or_devices(cli: Any, clip: Path, tmp_path: Path) -> None:
    _refused(cli, ["emulate", clip, "-o", tmp_path, "--force"], tmp_path)
    _refused(cli, ["emulate", clip, "-o", "/dev/null", "--force"], "/dev/null")


# ------------------------------------------------------------------------- special inputs
@pytest.mark.parametrize(
    "argv",
    [
        ["inspect", "{fifo}"],
        ["inspect", "{fifo}", "--quick"],
        ["convert", "{fifo}", "-o", "{tmp}/o.h5"],
        ["emulate", "{fifo}", "-o", "{tmp}/o.h5"],
        ["snn", "{fifo}", "-o", "{tmp}/o.h5"],
        ["compare-methods", "{fifo}", "-o", "{tmp}/cmp"],
        ["recipe", "validate", "{fifo}"],
    ],
)
def test_a_fifo_input_is_refused_not_read(tmp_path: Path, argv: list[str]) -> None:
    fifo = tmp_path / "pipe.h5"
    os.mkfifo(fifo)
    args = [a.format(fifo=fifo, tmp=tmp_path) for a in argv]
    # A reader that opened the FIFO would block forever: the timeout turns that into a failure.
    res = subprocess.run(
        [sys.executable, "-m", "nrtool", *args], capture_output=True, text=True, timeout=60,
        check=False, cwd=tmp_path,
    )  # fmt: skip
    assert res.returncode == 2, res.stderr
    assert res.stderr.strip() == f"error: {res.stderr.strip()[7:]}"
    assert len(res.stderr.strip().splitlines()) == 1
    assert "FIFO" in res.stderr
    assert str(fifo) in res.stderr


# ------------------------------------------------------------------------- snn temp file
@pytest.mark.parametrize("exc", [TypeError, KeyboardInterrupt, OSError])
def test_snn_writer_leaves_no_temp_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, exc: type[BaseException]
) -> None:
    import h5py

    from nrtool.errors import WriterError
    from nrtool.snn import output

    def boom(*_: Any, **__: Any) -> None:
        raise exc("boom")

    monkeypatch.setattr(h5py.Group, "create_dataset", boom)
    dest = tmp_path / "snn.h5"
    dest.write_bytes(b"old")
    want: type[BaseException] = WriterError if exc is OSError else exc
    with pytest.raises(want):
        output.write_snn_h5(dest, {"t_us": np.arange(3)}, {"seed": 0})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["snn.h5"]
    assert dest.read_bytes() == b"old"


def test_snn_writer_unstorable_attribute_leaves_no_temp_file(tmp_path: Path) -> None:
    from nrtool.snn import output

    with pytest.raises(TypeError):
        output.write_snn_h5(tmp_path / "s.h5", {"t_us": np.arange(3)}, {"bad": object()})
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------- warnings
def _truncated_aedat2(path: Path) -> Path:
    from nrtool.io.aedat import write_aedat2

    ev = EventArray.from_arrays(
        np.arange(10) % 64, np.arange(10) % 64, np.arange(10) * 10, np.arange(10) % 2,
        SensorGeometry(240, 180),
    )  # fmt: skip
    write_aedat2(path, ev)
    path.write_bytes(path.read_bytes()[:-3])
    return path


def test_warnings_are_one_line_naming_the_file(tmp_path: Path) -> None:
    src = _truncated_aedat2(tmp_path / "t.aedat")

    def run(*extra: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "nrtool", *extra, "inspect", str(src), "--json"],
            capture_output=True, text=True, timeout=120, check=False,
        )  # fmt: skip

    res = run()
    assert res.returncode == 0, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith(f"warning: {src}: truncated")
    assert not re.search(r"\.py:\d+:", res.stderr), res.stderr
    assert "ReaderWarning" not in res.stderr
    # --debug keeps Python's full form (file:line, category and the source line).
    res = run("--debug")
    assert res.returncode == 0
    assert re.search(r"aedat\S*\.py:\d+: ReaderWarning", res.stderr), res.stderr
    assert "ReaderWarning" in res.stderr


def test_format_warning_names_foreign_categories() -> None:
    from nrtool.cli import format_warning
    from nrtool.io._chunks import ReaderWarning

    assert (
        format_warning("f.h5: repaired\n  3 rows", ReaderWarning)
        == "warning: f.h5: repaired 3 rows"
    )
    assert format_warning("x", RuntimeWarning) == "warning: RuntimeWarning: x"


@pytest.mark.parametrize("text", ["{", "[1, 2]", '{"S": '])
@pytest.mark.parametrize("command", ["table", "plot"])
def test_report_on_a_malformed_metrics_file_is_one_line(
    tmp_path: Path, text: str, command: str
) -> None:
    run = tmp_path / "runs" / "r1"
    run.mkdir(parents=True)
    manifest = {
        "format": "nrtool-run-manifest", "scope": "run", "recipe_name": "r",
        "recipe_hash": "1" * 16, "run_id": "r1", "kind": "trials", "seeds": {"seed": 0},
        "params": {"axes": {}, "options": {}, "values": {}},
    }  # fmt: skip
    (run / "manifest.json").write_text(json.dumps(manifest))  # valid: the metrics are not
    (run / "metrics.json").write_text(text)
    argv = ["report", command, str(tmp_path / "runs"), "-o", str(tmp_path / "out")]
    res = subprocess.run(
        [sys.executable, "-m", "nrtool", *argv], capture_output=True, text=True, timeout=120,
        check=False,
    )  # fmt: skip
    assert res.returncode == 1, res.stderr
    assert "Traceback" not in res.stderr
    lines = res.stderr.strip().splitlines()
    assert lines[-1].startswith("error: ")
    assert all(line.startswith(("warning: ", "error: ")) for line in lines), res.stderr
    assert str(run / "metrics.json") in res.stderr
