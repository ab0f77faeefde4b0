"""``nrtool bench startup``: wall time of fresh ``nrtool`` processes against a bare interpreter.

Each row times one command line as a new subprocess of the same interpreter, the way a user runs
it, and times a baseline in the same run, interleaved with it (one baseline run after each
nrtool run, so both see the same load on a shared machine):

=================================================  ==============================================
row (``command``)                                  baseline (``baseline``)
=================================================  ==============================================
``nrtool --help``                                  ``python -c pass``: the interpreter alone
``nrtool inspect FILE`` (a small bundled file)     ``h5py read of FILE``: h5py (+ hdf5plugin, for
                                                   blosc) opening the same file, listing every
                                                   dataset and reading the event columns
                                                   inspect's count pass reads
``nrtool emulate CLIP -m M1`` (the demo clip)      ``python -c pass``
=================================================  ==============================================

``input`` names FILE and CLIP and the exact command line.

The inspected file is ``datasets/synthetic/trial_s1_snn/recording.h5`` (808 KB, frames and
events); the demo clip is ``datasets/synthetic/looming_box.mp4`` (60 frames, 320×240). Without
the repository's ``datasets/`` (an installed wheel) the clip is generated into the temporary
folder by :mod:`nrtool.synthetic` and the file inspected is the events file the emulate row
writes. Emulate writes into a temporary folder (``--force``, so each run replaces the last).

Every command first runs once untimed: that run fills numba's cache (compiled kernels are kept
per machine, see :mod:`nrtool.emulate._kernels`), the page cache and the bytecode cache; its time
is reported as ``warmup_wall_s`` (a cold numba cache shows there). Then ``N`` timed runs (7;
3 with ``quick``); ``wall_s`` and ``baseline_wall_s`` are medians, ``min_s`` the fastest nrtool
run. ``ratio`` = ``baseline_wall_s / wall_s`` (the convention of every ``nrtool bench``:
baseline over ours; here it is below 1, since nrtool's command does more than the baseline) and
``overhead_s`` = ``wall_s - interpreter_wall_s``, what nrtool adds to a bare interpreter start.

``goal_s`` are the targets of issue 11 §2 (``--help`` ≤ 0.3 s, ``inspect`` of a small file
≤ 0.6 s, the first ``emulate`` of the demo clip ≤ 1.5 s, on a warm disk): goals, not
measurements; ``meets_goal`` compares the measured median with them. When
``PYTHONDONTWRITEBYTECODE`` is set, Python writes no ``.pyc``: every source without an
up-to-date one is compiled again at each start; the row's ``note`` says so, since the wall times
then include it.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from nrtool.errors import NrtoolError

__all__ = ["GOALS_S", "run"]

#: issue 11 §2's targets (s of wall time per command): goals, never used as measurements
GOALS_S = {"help": 0.3, "inspect": 0.6, "emulate": 1.5}

_REPO = Path(__file__).resolve().parents[2]
_CLIP = _REPO / "datasets" / "synthetic" / "looming_box.mp4"
_SMALL_H5 = _REPO / "datasets" / "synthetic" / "trial_s1_snn" / "recording.h5"

#: the reference reader of the inspect row: what a plain h5py script does to list a file's
#: datasets and count its events (argv[1]: the file)
_H5_REFERENCE = """
import sys
import h5py, hdf5plugin
with h5py.File(sys.argv[1], "r") as f:
    shapes = []
    f.visititems(lambda name, obj: shapes.append((name, getattr(obj, "shape", None))))
    if "events" in f:
        t = f["events/t"][()]
        n_on = int(f["events/p"][()].sum())
"""


def _nrtool_argv() -> list[str]:
    """The ``nrtool`` console script of this interpreter, else ``python -m nrtool``."""
    script = Path(sys.executable).with_name("nrtool")
    if script.is_file() and os.access(script, os.X_OK):
        return [str(script)]
    return [sys.executable, "-m", "nrtool"]


def _time_once(argv: Sequence[str]) -> float:
    """Wall time (s) of one fresh subprocess; a failed run is an error (its time means nothing).

    Raises:
        NrtoolError: the command exited with a non-zero status (the message ends with its
            last stderr line).
    """
    t0 = time.perf_counter()
    res = subprocess.run(
        list(argv),
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        check=False,
    )
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        lines = res.stderr.decode(errors="replace").strip().splitlines()
        last = lines[-1] if lines else "no output"
        msg = f"bench startup: {' '.join(argv)} exited with {res.returncode}: {last}"
        raise NrtoolError(msg)
    return wall


def _measure(
    argv: Sequence[str], baseline_argv: Sequence[str], n: int
) -> tuple[float, list[float], list[float]]:
    """One warm-up run of each, then ``n`` interleaved timed runs: (warm-up, ours, baseline)."""
    warm = _time_once(argv)
    _time_once(baseline_argv)
    ours: list[float] = []
    base: list[float] = []
    for _ in range(n):
        ours.append(_time_once(argv))
        base.append(_time_once(baseline_argv))
    return warm, ours, base


def _clip(tmp: Path) -> Path:
    """The demo clip: the bundled one, else generated like ``python -m nrtool.synthetic``."""
    if _CLIP.is_file():
        return _CLIP
    from nrtool.synthetic import LOOMING_BOX_DEMO, looming_box, write_video

    p = LOOMING_BOX_DEMO
    stream = looming_box(
        int(p["width"]), int(p["height"]), int(p["n_frames"]), p["fps"], seed=int(p["seed"])
    )
    return write_video(stream, tmp / "looming_box.mp4", p["fps"])


def _show(path: Path) -> str:
    """A path as shown in the table: relative to the repository when inside it."""
    try:
        return str(path.relative_to(_REPO))
    except ValueError:
        return path.name


def _row(
    key: str,
    command: str,
    details: str | None,
    baseline: str,
    warm: float,
    ours: list[float],
    base: list[float],
    interp: list[float],
    note: str | None,
) -> dict[str, Any]:
    wall = statistics.median(ours)
    base_wall = statistics.median(base)
    interp_wall = statistics.median(interp)
    goal = GOALS_S[key]
    return {
        "command": command,
        "input": details,
        "wall_s": round(wall, 4),
        "min_s": round(min(ours), 4),
        "warmup_wall_s": round(warm, 4),
        "runs": len(ours),
        "baseline": baseline,
        "baseline_wall_s": round(base_wall, 4),
        "ratio": float(f"{base_wall / wall:.4g}") if wall > 0 else None,
        "interpreter_wall_s": round(interp_wall, 4),
        "overhead_s": round(wall - interp_wall, 4),
        "goal_s": goal,
        "meets_goal": wall <= goal,
        "note": note,
    }


def run(quick: bool = False) -> list[dict[str, Any]]:
    """Time ``nrtool --help``, ``nrtool inspect`` and ``nrtool emulate`` as fresh processes.

    Args:
        quick: 3 timed runs per command instead of 7.

    Returns:
        One row per command (see the module docstring for the columns); times in s.

    Raises:
        NrtoolError: a timed command failed.
    """
    n = 3 if quick else 7
    nrtool = _nrtool_argv()
    bare = [sys.executable, "-c", "pass"]
    note = (
        "PYTHONDONTWRITEBYTECODE is set: sources without an up-to-date .pyc are compiled at "
        "every start"
        if os.environ.get("PYTHONDONTWRITEBYTECODE")
        else None
    )
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="nrtool-bench-startup-") as tmp_name:
        tmp = Path(tmp_name)
        clip = _clip(tmp)
        events_h5 = tmp / "looming_box_m1.h5"
        emulate = [*nrtool, "emulate", str(clip), "-o", str(events_h5), "--method", "M1", "--force"]

        warm, ours, interp = _measure([*nrtool, "--help"], bare, n)
        rows.append(
            _row("help", "nrtool --help", None, "python -c pass", warm, ours, interp, interp, note)
        )

        # emulate before inspect: without the bundled datasets, inspect reads emulate's output
        warm, ours, base = _measure(emulate, bare, n)
        interp += base
        emulate_row = _row(
            "emulate",
            "nrtool emulate CLIP -m M1",
            f"CLIP = {_show(clip)}; nrtool emulate CLIP -o TMP/looming_box_m1.h5 --method M1 "
            "--force",
            "python -c pass",
            warm,
            ours,
            base,
            interp,
            note,
        )

        small = _SMALL_H5 if _SMALL_H5.is_file() else events_h5
        reference = [sys.executable, "-c", _H5_REFERENCE, str(small)]
        warm, ours, base = _measure([*nrtool, "inspect", str(small)], reference, n)
        rows.append(
            _row(
                "inspect",
                "nrtool inspect FILE",
                f"FILE = {_show(small)} ({small.stat().st_size / 1e3:.0f} kB); baseline: h5py + "
                "hdf5plugin open it, list its datasets, read events/t and events/p",
                "h5py read of FILE",
                warm,
                ours,
                base,
                interp,
                note,
            )
        )
        rows.append(emulate_row)
    return rows
