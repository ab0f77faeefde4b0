"""``nrtool run`` safety (issue 9 §5): workers die with a killed runner, one run per directory,
stale partial files removed on resume, sweep sizes checked before expansion, writers name
their file on a full disk."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from nrtool.core.atomic import partial_owner, pid_alive
from nrtool.core.documents import RunDocument, RunManifest, read_manifest, write_json
from nrtool.errors import RecipeError, WriterError
from nrtool.experiments.recipe import load_recipe, recipe_from_dict
from nrtool.experiments.run_task import write_run_log
from nrtool.experiments.runner import LOCK, lock_run_dir, plan_recipe, run_recipe
from nrtool.experiments.trial_files import check_output_dir

REPO = Path(__file__).resolve().parents[3]
CLIP = REPO / "datasets" / "synthetic" / "looming_box.mp4"


def emulate_recipe(tmp_path: Path, thetas: str = "[20, 36]", stop: str = "stop_s = 0.3\n") -> Path:
    p = tmp_path / "emu.toml"
    p.write_text(
        'name = "emu"\nkind = "emulate"\n[set]\nmethod = "m1"\n'
        f'[emulation]\ninput = "{CLIP}"\n{stop}keep_events = false\n'
        f'[sweep]\n"emulate.theta" = {thetas}\n'
    )
    return p


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(REPO), "MPLBACKEND": "Agg"}


# --------------------------------------------------------------------------- processes


def _children(pid: int) -> dict[int, str]:
    """Live children of ``pid`` → their command line (scans /proc; no psutil needed)."""
    out: dict[int, str] = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        fields = stat[stat.rfind(")") + 2 :].split()
        if fields[0] != "Z" and int(fields[1]) == pid:
            out[int(d.name)] = cmd
    return out


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rfind(")") + 2] != "Z"


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux)")
def test_sigkill_of_a_parallel_run_leaves_no_orphans(tmp_path: Path) -> None:
    recipe = emulate_recipe(tmp_path, '"10..400"', stop="")  # ~40 s of work: killed long before
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "nrtool", "run", str(recipe), "-o", str(out), "--jobs", "2", "-q"],
        env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        workers: dict[int, str] = {}
        tracker: dict[int, str] = {}
        while time.monotonic() < deadline:
            kids = _children(proc.pid)
            workers = {p: c for p, c in kids.items() if "spawn_main" in c}
            tracker = {p: c for p, c in kids.items() if "resource_tracker" in c}
            # workers past their initializer: at least one run has finished
            if len(workers) >= 2 and tracker and any(out.glob("*/metrics.json")):
                break
            assert proc.poll() is None, "the run ended before it could be killed"
            time.sleep(0.05)
        assert len(workers) >= 2, "no pool workers seen"
        assert tracker, "no resource tracker seen"
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        left = {**workers, **tracker}
        deadline = time.monotonic() + 5
        while left and time.monotonic() < deadline:
            left = {p: c for p, c in left.items() if _alive(p)}
            time.sleep(0.05)
        assert not left, f"survivors of the killed run: {left}"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    with lock_run_dir(out):  # the lock died with its holder: the sweep can resume
        pass


def test_worker_init_exits_when_the_parent_is_already_gone() -> None:
    code = (
        "import os; from nrtool.experiments.parallel import worker_init; "
        "worker_init(os.getppid() + 999999); print('survived')"
    )
    r = subprocess.run([sys.executable, "-c", code], env=_env(), capture_output=True, text=True,
                       timeout=60, check=False)  # fmt: skip
    assert r.returncode == 1
    assert "survived" not in r.stdout


WATCHED = """
import os, sys, time
from nrtool.experiments import parallel as pl
pl._set_parent_death_signal = lambda: False  # as on a platform without prctl
pl.worker_init(os.getppid())
open(sys.argv[1], "w").write(str(os.getpid()))
time.sleep(60)
"""
LAUNCH = """
import os, subprocess, sys, time
subprocess.Popen([sys.executable, "-c", sys.argv[1], sys.argv[2]])
while not os.path.exists(sys.argv[2]) or not open(sys.argv[2]).read():
    time.sleep(0.02)
"""


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux)")
def test_fallback_watchdog_exits_the_worker_when_its_parent_dies(tmp_path: Path) -> None:
    pidfile = tmp_path / "worker.pid"
    subprocess.run([sys.executable, "-c", LAUNCH, WATCHED, str(pidfile)], env=_env(),
                   timeout=60, check=True)  # fmt: skip
    worker = int(pidfile.read_text())
    deadline = time.monotonic() + 5
    while _alive(worker) and time.monotonic() < deadline:
        time.sleep(0.05)
    if _alive(worker):  # pragma: no cover - the bug
        os.kill(worker, signal.SIGKILL)
        pytest.fail("the worker outlived its parent")


# --------------------------------------------------------------------------- the run lock

HOLD = """
import sys, time
from pathlib import Path
from nrtool.experiments.runner import lock_run_dir
with lock_run_dir(Path(sys.argv[1])):
    print("locked", flush=True)
    time.sleep(120)
"""


@pytest.fixture
def holder(tmp_path: Path) -> Any:
    """A subprocess holding the lock of ``tmp_path / 'out'``."""
    out = tmp_path / "out"
    out.mkdir()
    proc = subprocess.Popen([sys.executable, "-c", HOLD, str(out)], env=_env(),
                            stdout=subprocess.PIPE, text=True)  # fmt: skip
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "locked"
    yield proc
    if proc.poll() is None:
        proc.kill()
        proc.wait()
    proc.stdout.close()


@pytest.mark.slow
def test_a_second_run_on_a_locked_directory_refuses_at_once(
    tmp_path: Path,
    holder: subprocess.Popen[str],
    cli: Any,
) -> None:
    out = tmp_path / "out"
    rec = load_recipe(emulate_recipe(tmp_path))
    t0 = time.perf_counter()
    with pytest.raises(WriterError, match=rf"another nrtool run .*pid {holder.pid} on "):
        run_recipe(rec, out_dir=out)
    assert time.perf_counter() - t0 < 2.0
    assert [p.name for p in out.iterdir()] == [LOCK]  # nothing written, nothing run
    code, _, err = cli("run", tmp_path / "emu.toml", "-o", out, "-q")
    assert code == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1
    assert f"pid {holder.pid}" in lines[0]
    assert "started" in lines[0]
    # SIGKILL of the holder frees the directory: the kernel drops the flock
    holder.kill()
    holder.wait()
    res = run_recipe(rec, out_dir=out)
    assert res.counts == {"done": 2, "skipped": 0, "failed": 0}


def test_the_lock_is_held_for_the_whole_run(tmp_path: Path) -> None:
    rec = load_recipe(emulate_recipe(tmp_path))
    plan = plan_recipe(rec, tmp_path / "out")
    seen: list[str] = []

    def try_lock(_: Any) -> None:
        try:
            with lock_run_dir(plan.out_dir):
                seen.append("got it")  # pragma: no cover - the bug
        except WriterError as err:
            seen.append(str(err))

    res = run_recipe(rec, out_dir=plan.out_dir, on_run=try_lock)
    assert res.counts["done"] == 2
    assert len(seen) == 2
    assert all(f"pid {os.getpid()}" in s for s in seen), seen
    with lock_run_dir(plan.out_dir):  # released at the end
        pass


# --------------------------------------------------------------------------- stale partials


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_resume_removes_stale_partials_and_keeps_a_live_writers(tmp_path: Path) -> None:
    rec = load_recipe(emulate_recipe(tmp_path))
    plan = plan_recipe(rec, tmp_path / "out")
    run_recipe(rec, out_dir=plan.out_dir)
    first, second = (plan.run_dir(s) for s in plan.runs)
    (second / "metrics.json").unlink()  # an interrupted run: redone on resume
    dead = _dead_pid()
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        stale = [
            plan.out_dir / f".manifest.json.{dead}.123456.tmp",
            first / f".events.h5.{dead}.partial",  # a finished run's dir is cleaned too
            second / f".events.{dead}.partial.h5",
            second / f".log.txt.{dead}.tmp",
            second / f".steps.npz.tmp-{dead}",
            second / f".trajectory.png.{dead}.tmp.png",
            second / ".fidelity.json.tmp",
        ]
        kept = [
            second / f".events.h5.{live.pid}.partial",
            second / f".log.txt.{live.pid}.tmp",
            second / ".user-notes",
            second / f"notes.{dead}.tmp",  # not hidden: not an nrtool partial
        ]
        for p in stale + kept:
            p.write_bytes(b"x" * 100)
        res = run_recipe(rec, out_dir=plan.out_dir)
        assert res.counts == {"done": 1, "skipped": 1, "failed": 0}
        assert [p.name for p in stale if p.exists()] == []
        assert [p.name for p in kept if not p.exists()] == []
    finally:
        live.kill()
        live.wait()


def test_replay_trial_output_dir_cleans_only_dead_partials(tmp_path: Path) -> None:
    dead = _dead_pid()
    (tmp_path / f".trajectory.h5.{dead}.tmp").write_bytes(b"x")
    (tmp_path / f".camera_events.{dead}.partial.mp4").write_bytes(b"x")
    (tmp_path / f".metrics.json.{os.getppid()}.tmp").write_bytes(b"x")  # pytest's parent: live
    check_output_dir(tmp_path, force=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == [f".metrics.json.{os.getppid()}.tmp"]


def test_partial_owner_names() -> None:
    assert partial_owner(".events.h5.123.partial") == 123
    assert partial_owner(".manifest.json.5.999.tmp") == 5
    assert partial_owner(".x.12.partial.mp4") == 12
    assert partial_owner(".out.h5.tmp-77") == 77
    assert partial_owner(".a.tmp") == 0
    assert partial_owner("metrics.json") is None
    assert partial_owner(".gitignore") is None
    assert not pid_alive(os.getpid(), this_process=False)
    assert pid_alive(os.getpid())  # by default this process is alive (it may be writing)
    assert pid_alive(os.getppid())


# --------------------------------------------------------------------------- sweep sizes


@pytest.mark.parametrize(
    ("sweep", "match"),
    [
        ({"trial_seed": "0..100000000"}, r"'trial_seed': range '0\.\.100000000' has 100000001"),
        ({"trial_seed": "0..99999999999999999999"}, r"'trial_seed'.* has 100000000000000000000"),
        (
            {"trial_seed": "0..999", "scenario": ["12", "13"] * 30, "feedback": ["none"] * 5},
            r"expands to at least 60000 runs \(by key 'scenario'\)|at least 300000",
        ),
    ],
)
def test_huge_sweeps_fail_fast(sweep: dict[str, Any], match: str) -> None:
    data = {"name": "big", "kind": "trials", "trials": {"scenario": "12"}, "sweep": sweep}
    t0 = time.perf_counter()
    with pytest.raises(RecipeError, match=match) as exc:
        plan_recipe(recipe_from_dict(data))
    assert time.perf_counter() - t0 < 1.0
    assert "100000" in str(exc.value)  # the limit is named


def test_huge_sweep_from_the_command_line_fails_fast(tmp_path: Path, cli: Any) -> None:
    recipe = emulate_recipe(tmp_path)
    t0 = time.perf_counter()
    code, _, err = cli("run", recipe, "--set", "sweep.trial_seed=0..100000000", "-o",
                       tmp_path / "o")  # fmt: skip
    assert time.perf_counter() - t0 < 1.0
    assert code == 1
    assert "'trial_seed'" in err and "100000001" in err
    assert not (tmp_path / "o").exists()


# --------------------------------------------------------------------------- full disk


def _enospc(*_: Any, **__: Any) -> Any:
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def test_json_writers_name_their_file_on_a_full_disk(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(Path, "replace", _enospc)  # the disk fills as the file is finished
    target = tmp_path / "manifest.json"
    with pytest.raises(WriterError, match=rf"^{target}: cannot write: No space left on device"):
        write_json(target, {"a": 1})
    target = tmp_path / "metrics.json"
    with pytest.raises(WriterError, match=rf"^{target}: cannot write: No space left on device"):
        RunDocument(metrics={"a": 1}).write(target)
    assert list(tmp_path.iterdir()) == []  # no partial left


def test_run_log_names_its_file_on_a_full_disk(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(os, "replace", _enospc)
    monkeypatch.setattr(Path, "replace", _enospc)
    with pytest.raises(WriterError, match=rf"^{tmp_path / 'log.txt'}: cannot write: No space"):
        write_run_log(tmp_path, ["line"])
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- compression


def test_recipe_compression_reaches_the_events_file(tmp_path: Path, cli: Any) -> None:
    import h5py

    p = tmp_path / "emu.toml"
    p.write_text(
        'name = "emu"\nkind = "emulate"\n[set]\nmethod = "m1"\n'
        f'[emulation]\ninput = "{CLIP}"\nstop_s = 0.3\ncompression = "gzip"\n'
    )
    code, _, err = cli("run", p, "-o", tmp_path / "o")
    assert code == 0, err
    (events,) = (tmp_path / "o").glob("*/events.h5")
    with h5py.File(events) as f:
        assert f["events/x"].compression == "gzip"


def test_json_written_on_a_really_full_disk_names_its_file(tiny_disk: Path, fill_disk: Any) -> None:
    fill_disk(tiny_disk, 0)
    target = tiny_disk / "manifest.json"
    with pytest.raises(WriterError, match=rf"^{target}: cannot write: No space left on device"):
        write_json(target, {"a": "x" * 100_000})
    assert sorted(p.name for p in tiny_disk.iterdir()) == ["filler.bin"]  # no partial left


def test_an_old_manifest_read_back_does_not_describe_the_reading_machine(tmp_path: Path) -> None:
    m = RunManifest(scope="run", recipe_name="r", recipe_hash="0" * 16, kind="emulate")
    assert m.machine is not None and m.machine["cores"] >= 1  # written: this machine
    doc = m.model_dump(mode="json")
    del doc["machine"]  # as written by nrtool before the field existed
    (tmp_path / "manifest.json").write_text(json.dumps(doc))
    assert read_manifest(tmp_path).machine is None
