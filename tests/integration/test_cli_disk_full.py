"""A full disk under every CLI output (issue 9 §5): one line naming the output, no partials.

Each command runs in a subprocess on a 2 MiB tmpfs filled up to a few kB, so the writers meet
``ENOSPC`` for real (HDF5's C library included).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
CLIP = REPO / "datasets" / "synthetic" / "looming_box.mp4"


def _nrtool(*args: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "nrtool", *map(str, args)],
        capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip


def _one_error_line(res: subprocess.CompletedProcess[str], names: str) -> None:
    assert res.returncode == 1, res.stderr
    assert "Traceback" not in res.stderr
    errors = [ln for ln in res.stderr.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1, res.stderr
    assert names in errors[0], errors[0]
    assert "No space left" in errors[0] or "disk full" in errors[0], errors[0]


def _hidden(folder: Path) -> list[Path]:
    return [p for p in folder.rglob(".*") if p.name != "filler.bin"]


@pytest.mark.slow
@pytest.mark.parametrize(
    ("what", "args", "names"),
    [
        ("events", ["-o", "{d}/e.h5"], "e.h5"),
        ("preview", ["-o", "{tmp}/e.h5", "--preview", "{d}/p.mp4"], "p.mp4"),
        ("images", ["-o", "{tmp}/e.h5", "--images", "{d}/imgs"], "imgs"),
    ],
)
def test_emulate_on_a_full_disk(tmp_path, tiny_disk, fill_disk, what, args, names):
    fill_disk(tiny_disk, 8_000)
    argv = [a.format(d=tiny_disk, tmp=tmp_path) for a in args]
    res = _nrtool("emulate", CLIP, *argv, "-q")
    if what == "preview":
        # OpenCV's video writer reports nothing; nrtool checks the file it finished
        assert res.returncode == 1, res.stderr
    _one_error_line(res, names)
    assert not _hidden(tiny_disk)
    assert sorted(p.name for p in tiny_disk.iterdir()) == ["filler.bin"]  # nothing half-made


@pytest.mark.slow
def test_snn_and_its_plots_on_a_full_disk(tmp_path, tiny_disk, fill_disk):
    ev = tmp_path / "e.h5"
    assert _nrtool("emulate", CLIP, "-o", ev, "-q").returncode == 0
    fill_disk(tiny_disk, 8_000)
    res = _nrtool("snn", ev, "-o", tiny_disk / "s.h5")
    _one_error_line(res, "s.h5")
    assert not _hidden(tiny_disk)
    # the result fits, the figures do not: the error names the figure, not a temporary name
    (tiny_disk / "filler.bin").unlink()
    fill_disk(tiny_disk, 120_000)
    res = _nrtool("snn", ev, "-o", tiny_disk / "s.h5", "--plot", tiny_disk / "plots")
    _one_error_line(res, str(tiny_disk / "plots"))
    assert ".partial" not in res.stderr and ".tmp" not in res.stderr
    assert not _hidden(tiny_disk)
