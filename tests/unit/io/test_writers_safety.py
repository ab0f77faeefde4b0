"""Writer safety (issue 9): a full disk gives one line naming the output; stale partials go."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from nrtool.core import EventArray, SensorGeometry
from nrtool.io.hdf5 import Hdf5EventWriter, read_events_h5

SENSOR = SensorGeometry(64, 48)


def _events(n: int = 1000) -> EventArray:
    rng = np.random.default_rng(3)
    return EventArray.from_arrays(
        rng.integers(0, 64, n),
        rng.integers(0, 48, n),
        np.arange(n) * 10,
        rng.integers(0, 2, n),
        SENSOR,
    )


WRITE_TOO_MUCH = textwrap.dedent(
    """
    import sys
    import numpy as np
    from nrtool.core import EventArray, SensorGeometry
    from nrtool.errors import WriterError
    s = SensorGeometry(640, 480)
    rng = np.random.default_rng(0)
    n = 200_000
    base = EventArray.from_arrays(rng.integers(0, 640, n), rng.integers(0, 480, n),
                                  np.arange(n, dtype=np.int64) * 10, rng.integers(0, 2, n), s)
    kind, out = sys.argv[1], sys.argv[2]
    if kind == "hdf5":
        from nrtool.io.hdf5 import Hdf5EventWriter
        w = Hdf5EventWriter(out, s, compression="none")
    elif kind == "aedat4":
        from nrtool.io.aedat import Aedat4Writer
        w = Aedat4Writer(out, s)
    else:
        from nrtool.io.ros.mcap_writer import McapEventWriter
        w = McapEventWriter(out, s)
    try:
        with w:
            for k in range(50):
                w.write_events(EventArray(base.x, base.y, base.t + k * 10 * n, base.p, s))
    except WriterError as err:
        print(err, file=sys.stderr)
        sys.exit(1)
    """
)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("kind", "suffix"), [("hdf5", ".h5"), ("aedat4", ".aedat4"), ("mcap", ".mcap")]
)
def test_full_disk_is_one_line_and_leaves_nothing(tiny_disk: Path, kind: str, suffix: str) -> None:
    out = tiny_disk / f"out{suffix}"
    r = subprocess.run(
        [sys.executable, "-c", WRITE_TOO_MUCH, kind, str(out)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert r.returncode == 1, (r.returncode, r.stderr[-2000:])  # 139 was a segfault
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr[-2000:]
    assert str(out) in lines[0] and "No space left" in lines[0]
    assert list(tiny_disk.iterdir()) == []  # no partial left
    st = os.statvfs(tiny_disk)
    assert st.f_bfree * st.f_frsize > 1_900_000  # the space is given back


def test_full_disk_through_convert_cli(tiny_disk: Path, tmp_path: Path) -> None:
    from nrtool.io.hdf5 import write_events_h5

    rng = np.random.default_rng(1)
    n = 400_000
    s = SensorGeometry(640, 480)
    ev = EventArray.from_arrays(
        rng.integers(0, 640, n), rng.integers(0, 480, n), np.arange(n) * 3, rng.integers(0, 2, n), s
    )
    src = write_events_h5(tmp_path / "src.h5", ev)
    out = tiny_disk / "o.h5"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "nrtool",
            "convert",
            str(src),
            "-o",
            str(out),
            "--compression",
            "none",
            "-q",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert r.returncode == 1, r.stderr[-2000:]
    assert "Traceback" not in r.stderr and "Exception ignored" not in r.stderr
    assert str(out) in r.stderr and "No space left" in r.stderr
    assert list(tiny_disk.iterdir()) == []


def test_stale_partial_of_dead_process_is_removed_live_one_kept(tmp_path: Path) -> None:
    out = tmp_path / "e.h5"
    # a pid that is not running: a finished child's
    child = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    )
    dead = int(child.stdout)
    stale = tmp_path / f".e.h5.{dead}.partial"
    stale.write_bytes(b"x" * 1000)
    live = tmp_path / f".e.h5.{os.getppid()}.partial"  # our parent is alive
    live.write_bytes(b"y")
    other = tmp_path / f".other.h5.{dead}.partial"  # another output's partial: not ours
    other.write_bytes(b"z")
    with Hdf5EventWriter(out, SENSOR) as w:
        w.write_events(_events())
    assert not stale.exists()
    assert live.exists() and other.exists()
    assert len(read_events_h5(out)) == 1000


def test_writer_open_failure_names_output_and_leaves_no_partial(tmp_path: Path) -> None:
    from nrtool.errors import WriterError

    (tmp_path / "ro").mkdir()
    (tmp_path / "ro").chmod(0o500)
    try:
        if os.access(tmp_path / "ro", os.W_OK):
            pytest.skip("running as root: permissions do not apply")
        with (
            pytest.raises(WriterError, match=r"ro/e\.h5"),
            Hdf5EventWriter(tmp_path / "ro" / "e.h5", SENSOR),
        ):
            pass
    finally:
        (tmp_path / "ro").chmod(0o700)


def test_convert_passes_compression_to_the_writer(tmp_path: Path) -> None:
    import h5py

    from nrtool.errors import WriterError
    from nrtool.io.convert import convert
    from nrtool.io.hdf5 import write_events_h5

    src = write_events_h5(tmp_path / "s.h5", _events())
    for comp, filt in (("gzip", "gzip"), ("none", None), ("blosc-lz4", "32001"), (None, "32001")):
        out = tmp_path / f"o-{comp}.h5"
        convert(src, out, compression=comp)
        with h5py.File(out) as h5:
            d = h5["events/x"]
            got = (
                d.compression
                if filt in ("gzip", None)
                else ("32001" if "32001" in d._filters else None)
            )
            assert got == filt, (comp, d._filters)
    with pytest.raises(WriterError, match="compression"):
        convert(src, tmp_path / "bad.h5", compression="zip")
    # AEDAT 4 and MCAP keep their own compression
    convert(src, tmp_path / "o.aedat4", compression="blosc-lz4")


def test_create_h5_is_atomic_and_cleans_stale_partials(tmp_path: Path) -> None:
    from nrtool.core.atomic import partial_name
    from nrtool.io.hdf5 import create_h5

    dest = tmp_path / "r.h5"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)  # fmt: skip
    stale = tmp_path / f".r.h5.{int(dead.stdout)}.partial"
    stale.write_bytes(b"left by a killed writer")
    dest.write_bytes(b"the user's old file")

    def fail_half_way() -> None:
        with create_h5(dest, "test") as f:
            f["x"] = np.arange(3)
            assert partial_name(dest).exists() and not stale.exists()
            raise KeyError("boom")

    with pytest.raises(KeyError):
        fail_half_way()
    assert dest.read_bytes() == b"the user's old file"  # a failed write keeps the old file
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.h5"]
    with create_h5(dest, "test") as f:
        f["x"] = np.arange(3)
    import h5py

    with h5py.File(dest) as f:
        assert f["x"][:].tolist() == [0, 1, 2]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.h5"]
