"""The shared infrastructure every writer, benchmark and override goes through."""

from __future__ import annotations

import hashlib
import time
from pathlib import Path

import pytest

from nrtool.core.atomic import atomic_dir, atomic_path, partial_name, write_atomic
from nrtool.core.config import apply_overrides, set_dotted
from nrtool.core.hashing import sha256_bytes, sha256_file, sha256_tree, short_digest
from nrtool.core.registry import Registry
from nrtool.core.timing import Stopwatch, median_seconds
from nrtool.errors import WriterError


def test_atomic_path_renames_on_success_and_keeps_the_old_file_on_failure(tmp_path: Path) -> None:
    dest = tmp_path / "sub" / "out.mp4"
    with atomic_path(dest, keep_suffix=True) as tmp:
        assert tmp.suffix == ".mp4"  # writers that pick the format by extension
        assert tmp.name.startswith(".out.") and ".partial" in tmp.name
        tmp.write_bytes(b"one")
    assert dest.read_bytes() == b"one"

    def fail() -> None:
        with atomic_path(dest) as tmp:
            tmp.write_bytes(b"two")
            raise RuntimeError

    with pytest.raises(RuntimeError):
        fail()
    assert dest.read_bytes() == b"one"
    assert sorted(p.name for p in dest.parent.iterdir()) == ["out.mp4"]


def test_write_atomic_turns_os_errors_into_one_line(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(WriterError, match=r"file/out\.json: cannot write"):
        write_atomic(blocker / "out.json", lambda fh: fh.write(b"{}"))
    assert write_atomic(tmp_path / "ok.bin", lambda fh: fh.write(b"ab")).read_bytes() == b"ab"
    assert not partial_name(tmp_path / "ok.bin").exists()


def test_atomic_dir_moves_files_in_and_keeps_the_users_files(tmp_path: Path) -> None:
    dest = tmp_path / "frames"
    dest.mkdir()
    (dest / "mine.txt").write_text("keep")
    with atomic_dir(dest) as tmp:
        (tmp / "a.png").write_bytes(b"a")
        assert not (dest / "a.png").exists()  # nothing visible before completion
    assert (dest / "a.png").read_bytes() == b"a"
    assert (dest / "mine.txt").read_text() == "keep"
    assert not partial_name(dest).exists()


def test_hashing_matches_hashlib(tmp_path: Path) -> None:
    data = bytes(range(256)) * 9000  # > one 1 MiB chunk boundary is not needed: 2.3 MB is
    p = tmp_path / "blob"
    p.write_bytes(data)
    assert sha256_file(p) == hashlib.sha256(data).hexdigest()
    assert sha256_bytes("é") == hashlib.sha256("é".encode()).hexdigest()
    assert short_digest(b"x", 8) == hashlib.sha256(b"x").hexdigest()[:8]


def test_tree_digest_names_and_contents_not_location(tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    for root, order in ((a, ("x.png", "sub/y.png")), (b, ("sub/y.png", "x.png"))):
        for name in order:  # created in another order: the digest must not care
            (root / name).parent.mkdir(parents=True, exist_ok=True)
            (root / name).write_bytes(name.encode())
    assert sha256_tree(a) == sha256_tree(b)
    want = hashlib.sha256()
    for name in ("sub/y.png", "x.png"):
        want.update(name.encode() + b"\0" + hashlib.sha256(name.encode()).digest())
    assert sha256_tree(a) == want.hexdigest()
    (b / "x.png").write_bytes(b"changed")
    assert sha256_tree(a) != sha256_tree(b)
    assert sha256_tree(a / "x.png") == sha256_file(a / "x.png")


def test_median_seconds_and_stopwatch() -> None:
    calls: list[int] = []

    def work() -> int:
        calls.append(1)
        time.sleep(0.002)
        return len(calls)

    dt, last = median_seconds(work, 3, warmup=2)
    assert len(calls) == 5 and last == 5
    assert 0.0015 < dt < 0.5
    with pytest.raises(ValueError, match="repeats"):
        median_seconds(work, 0)
    sw = Stopwatch()
    with sw("a"):
        time.sleep(0.001)
    sw.add("a", 1.0)
    sw.add("b", 0.5)
    assert sw.seconds["a"] > 1.0 and sw.total() == pytest.approx(sw.seconds["a"] + 0.5)


def test_set_dotted_and_overrides() -> None:
    tree: dict[str, object] = {"a": 1}
    set_dotted(tree, ["a", "b", "c"], 2)  # a non-table parent is replaced by a table
    assert tree == {"a": {"b": {"c": 2}}}
    base = {"emulate": {"theta": 28}}
    out = apply_overrides(base, ["emulate.theta=30", "snn.dt_ms=0.5"])
    assert out == {"emulate": {"theta": 30}, "snn": {"dt_ms": 0.5}}
    assert base == {"emulate": {"theta": 28}}  # a copy


def test_registry_forgets_entry_points_but_keeps_built_ins() -> None:
    reg: Registry[int] = Registry("thing", group="nrtool.no-such-group")
    reg.add("one", 1)
    reg._lazy["two"] = "math:pi"  # as _load_entry_points records one
    reg._origin["two"] = "entry point math:pi"
    reg.forget_entry_points()
    assert reg.names() == ["one"]


def test_membership_of_a_built_in_name_needs_no_entry_point_scan() -> None:
    reg: Registry[int] = Registry("thing", group="nrtool.no-such-group")
    reg.add("one", 1)
    reg.register_lazy("two", "math:pi")
    assert "One" in reg and "two" in reg
    assert not reg._eps_loaded  # answered from the built-ins
    assert "three" not in reg
    assert reg._eps_loaded  # an unknown name looks at the plugins too
