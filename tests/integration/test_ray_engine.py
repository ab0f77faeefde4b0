"""``nrtool run --engine ray`` on a real local Ray cluster (issue 11 §4).

The cluster is started once for the module with ``ray start --head --block`` on 127.0.0.1 with
2 CPUs, in its own session (process group), with its own authentication token, ports and
temporary directory, and stopped by terminating that ``ray start`` (then its process group):
``ray stop`` would stop every Ray cluster of this machine. Its workers' ``TMPDIR`` is a folder
of the test, so the scratch directories of :func:`nrtool.experiments.remote.execute_run_remote`
can be watched (and must be gone at the end).

Driver runs are ``python -m nrtool`` subprocesses: the CLI's own output is checked for Ray's log
noise, and a worker can be killed while the driver waits. The recipes are ``emulate`` sweeps on
short synthetic clips (the cheapest kind that goes through the runner: well under a second of
work per run).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from nrtool.core.documents import METRICS
from nrtool.errors import WriterError
from nrtool.experiments import parallel, remote
from nrtool.experiments.recipe import load_recipe
from nrtool.experiments.remote import SCRATCH, RemoteRun, commit_remote_run
from nrtool.experiments.run_task import RunOutcome
from nrtool.experiments.runner import run_recipe

REPO = Path(__file__).resolve().parents[2]
CLIP = REPO / "datasets" / "synthetic" / "looming_box.mp4"
#: fields of metrics.json that are timings of this attempt, not results
TIMING_KEYS = frozenset({"wall_s", "compute_times"})
#: fields of a run's manifest.json that must not depend on the engine
MANIFEST_KEYS = ("run_id", "label", "kind", "status", "params", "seeds", "inputs", "index")


# --------------------------------------------------------------------------- helpers


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass(frozen=True)
class Cluster:
    """A running test cluster: its address, the driver's environment, its workers' TMPDIR."""

    address: str
    env: dict[str, str]
    scratch: Path
    pgid: int


def emulate_recipe(path: Path, clip: Path, thetas: str, extra: str = "") -> Path:
    path.write_text(
        f'name = "{path.stem}"\nkind = "emulate"\n[set]\nmethod = "m1"\n'
        f'[emulation]\ninput = "{clip}"\n{extra}\n[sweep]\n"emulate.theta" = {thetas}\n'
    )
    return path


def nrtool(args: list[str], env: dict[str, str], timeout: float = 240.0) -> Any:
    """``python -m nrtool ARGS`` → CompletedProcess (text)."""
    return subprocess.run(
        [sys.executable, "-m", "nrtool", *args], env=env, cwd=REPO, capture_output=True,
        text=True, timeout=timeout, check=False,
    )  # fmt: skip


def assert_close(a: Any, b: Any, where: str) -> None:
    """Equal JSON trees, floats within a relative 1e-9 (1e-12 absolute)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), where
        for k in a:
            assert_close(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_close(x, y, f"{where}[{i}]")
    elif isinstance(a, float) or isinstance(b, float):
        assert math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12), f"{where}: {a} != {b}"
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


def run_dirs(out: Path) -> dict[str, Path]:
    return {p.name: p for p in out.iterdir() if p.is_dir()}


def h5_datasets(path: Path) -> dict[str, np.ndarray]:
    import h5py
    import hdf5plugin  # noqa: F401 - registers the Blosc filter of nrtool's event files

    out: dict[str, np.ndarray] = {}
    with h5py.File(path, "r") as f:
        f.visititems(
            lambda n, o: out.__setitem__(n, o[()]) if isinstance(o, h5py.Dataset) else None
        )
    return out


def check_recipe_dir(out: Path, n: int) -> dict[str, Any]:
    """Every run once: one finished run directory each, no partials, counts without repeats."""
    top = json.loads((out / "manifest.json").read_text())
    assert top["status"] == "finished"
    assert len(top["runs"]) == n and len(set(top["runs"])) == n
    assert top["counts"]["done"] + top["counts"]["skipped"] == n
    assert top["counts"]["failed"] == 0 and top["counts"]["pending"] == 0
    assert set(run_dirs(out)) == set(top["runs"])
    for d in run_dirs(out).values():
        assert (d / METRICS).is_file()
        assert json.loads((d / "manifest.json").read_text())["status"] == "finished"
        assert not [p for p in d.rglob(".*") if p.is_file()], "partial files left"
    return dict(top)


def table_rows(stdout: str, label: str) -> int:
    """How many rows of the closing summary table name ``label``."""
    return sum(1 for line in stdout.splitlines() if f" {label} " in line)


# --------------------------------------------------------------------------- the cluster


@pytest.fixture(scope="module")
def ray_cluster() -> Iterator[Cluster]:
    ray_bin = Path(sys.executable).with_name("ray")
    if not ray_bin.exists():
        pytest.skip(f"{ray_bin}: no ray launcher beside this Python")
    # a short path: Ray's Unix sockets live below it and must stay under 108 bytes
    base = Path(tempfile.mkdtemp(prefix="nrt-ray-", dir="/tmp"))
    scratch = base / "tmp"
    scratch.mkdir()
    token = secrets.token_hex(32)  # this cluster's own token (Ray ≥ 2.5x: token auth is on)
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    env |= {"RAY_AUTH_TOKEN": token, "RAY_USAGE_STATS_ENABLED": "0"}
    port = free_port()
    cmd = [
        str(ray_bin), "start", "--head", "--block", f"--port={port}",
        "--node-ip-address=127.0.0.1", "--num-cpus=2", "--include-dashboard=false",
        f"--dashboard-port={free_port()}",
        f"--dashboard-agent-listen-port={free_port()}", f"--temp-dir={base / 'r'}",
        "--disable-usage-stats",
    ]  # fmt: skip
    log_path = base / "ray-start.log"
    with log_path.open("w") as log:
        proc = subprocess.Popen(
            cmd, stdout=log, stderr=subprocess.STDOUT, env={**env, "TMPDIR": str(scratch)},
            cwd=base, start_new_session=True,
        )  # fmt: skip
    try:
        deadline = time.monotonic() + 90
        while "Ray runtime started" not in log_path.read_text(errors="replace"):
            if proc.poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"ray start failed:\n{log_path.read_text(errors='replace')[-3000:]}")
            time.sleep(0.2)
        yield Cluster(f"127.0.0.1:{port}", env, scratch, proc.pid)
    finally:
        proc.send_signal(signal.SIGTERM)  # --block: stops the processes it started
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(60)
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signal.SIGKILL)  # whatever of this cluster's session is left
        if proc.poll() is None:
            proc.wait(10)
        shutil.rmtree(base, ignore_errors=True)


def cluster_workers(cluster: Cluster) -> dict[int, str]:
    """pid → process title of this cluster's worker processes (``ray::…``).

    Ray puts each worker in a process group of its own; its parent, the raylet, is in the
    session of this cluster's ``ray start``.
    """
    out: dict[int, str] = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            ppid = int(stat[stat.rfind(")") + 2 :].split()[1])
            if os.getpgid(ppid) != cluster.pgid:
                continue
            title = (d / "cmdline").read_bytes().split(b"\0")[0].decode(errors="replace")
        except (OSError, ValueError, IndexError):
            continue
        if title.startswith("ray::"):
            out[int(d.name)] = title
    return out


# --------------------------------------------------------------------------- tests


@pytest.mark.slow
@pytest.mark.distributed
def test_default_is_a_local_cluster_for_the_run(tmp_path: Path) -> None:
    """No --address, no RAY_ADDRESS: ``ray.init()`` starts a cluster for this run only.

    First in the module: it runs before the module's cluster is started.
    """
    rec = emulate_recipe(tmp_path / "emu.toml", CLIP, "[20, 36]", "stop_s = 0.3")
    # Ray's session lives under TMPDIR: a short one keeps its socket paths under 108 bytes
    tmp = Path(tempfile.mkdtemp(prefix="nrt-ray-", dir="/tmp"))
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    # its own token (not ~/.ray/auth_token) and TMPDIR (its workers' scratch directories)
    env |= {"RAY_AUTH_TOKEN": secrets.token_hex(32), "RAY_USAGE_STATS_ENABLED": "0",
            "TMPDIR": str(tmp)}  # fmt: skip
    try:
        res = nrtool(["run", str(rec), "-o", str(tmp_path / "o"), "-q", "--engine", "ray"], env)
        assert res.returncode == 0, res.stderr
        assert "2 run, 0 already finished, 0 failed" in res.stdout
        assert res.stderr == ""  # no "Started a local Ray instance" banner
        check_recipe_dir(tmp_path / "o", 2)
        assert list((tmp / SCRATCH).iterdir()) == []
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


@pytest.mark.slow
@pytest.mark.distributed
def test_ray_cluster_gives_the_local_pools_results(ray_cluster: Cluster, tmp_path: Path) -> None:
    rec = emulate_recipe(
        tmp_path / "emu.toml", CLIP, "[20, 28, 36]", "stop_s = 0.5\nkeep_events = true"
    )
    ray_out, local_out = tmp_path / "ray", tmp_path / "local"
    t0 = time.perf_counter()
    res = nrtool(["run", str(rec), "-o", str(ray_out), "-q", "--engine", "ray",
                  "--address", ray_cluster.address, "--jobs", "2"], ray_cluster.env)  # fmt: skip
    t_ray = time.perf_counter() - t0
    assert res.returncode == 0, res.stderr
    assert "3 run, 0 already finished, 0 failed" in res.stdout
    assert res.stderr == ""  # no Ray banner, log lines or warnings
    assert not [ln for ln in res.stdout.splitlines() if "INFO" in ln or "WARN" in ln]
    t0 = time.perf_counter()
    loc = nrtool(["run", str(rec), "-o", str(local_out), "-q", "--engine", "local", "--jobs", "2"],
                 ray_cluster.env)  # fmt: skip
    t_local = time.perf_counter() - t0
    assert loc.returncode == 0, loc.stderr
    print(f"ray {t_ray:.1f} s, local pool {t_local:.1f} s (3 runs, jobs 2)")

    check_recipe_dir(ray_out, 3)
    check_recipe_dir(local_out, 3)
    rd, ld = run_dirs(ray_out), run_dirs(local_out)
    assert rd.keys() == ld.keys()
    for name in sorted(ld):
        files_r = sorted(p.relative_to(rd[name]).as_posix() for p in rd[name].rglob("*"))
        files_l = sorted(p.relative_to(ld[name]).as_posix() for p in ld[name].rglob("*"))
        assert files_r == files_l == ["events.h5", "log.txt", "manifest.json", METRICS]
        mr = json.loads((rd[name] / METRICS).read_text())
        ml = json.loads((ld[name] / METRICS).read_text())
        assert mr["metrics"]["n_events"] > 0
        assert_close(
            {k: v for k, v in mr.items() if k not in TIMING_KEYS},
            {k: v for k, v in ml.items() if k not in TIMING_KEYS},
            name,
        )
        man_r = json.loads((rd[name] / "manifest.json").read_text())
        man_l = json.loads((ld[name] / "manifest.json").read_text())
        assert (man_r["engine"], man_l["engine"]) == ("ray", "local")
        assert_close({k: man_r[k] for k in MANIFEST_KEYS}, {k: man_l[k] for k in MANIFEST_KEYS},
                     f"{name}/manifest")  # fmt: skip
        # the event file came back byte for byte from the worker's scratch directory
        er, el = h5_datasets(rd[name] / "events.h5"), h5_datasets(ld[name] / "events.h5")
        assert er.keys() == el.keys() and "events/t" in er
        for key in er:
            np.testing.assert_array_equal(er[key], el[key], err_msg=f"{name}/{key}")
    assert list((ray_cluster.scratch / SCRATCH).iterdir()) == []  # scratch removed


TUNE_RECIPE = """name = "tune_ray"
kind = "tune"
seed = 0
params = "paper-sim"
[set]
"motion.timeout_s" = 3.0
[tune]
n_trials = 3
scenarios = "1"
seeds = "0"
validation = "4"
validation_seeds = "0"
top_k = 1
register_as = "tune_ray_best"
pruner = "none"
[tune.space]
"emulate.theta" = {low = 10.0, high = 60.0}
"decode.pf.c_delta" = {low = 2000.0, high = 30000.0, log = true}
"""


@pytest.mark.slow
@pytest.mark.distributed
def test_tune_on_the_cluster_gives_the_local_pools_study(
    ray_cluster: Cluster, tmp_path: Path
) -> None:
    """``nrtool tune --engine ray``: the same candidates, scores and selection as the local pool."""
    rec = tmp_path / "tune_ray.toml"
    rec.write_text(TUNE_RECIPE)
    docs = {}
    for engine in ("ray", "local"):
        out = tmp_path / engine
        sets = tmp_path / f"sets-{engine}"
        args = ["tune", str(rec), "-o", str(out), "--register-dir", str(sets),
                "--jobs", "2", "--json", "-q", "--engine", engine]  # fmt: skip
        if engine == "ray":
            args += ["--address", ray_cluster.address]
        res = nrtool(args, ray_cluster.env, timeout=400.0)
        assert res.returncode == 0, res.stderr
        assert res.stderr == ""  # no Ray banner, log lines or warnings
        docs[engine] = json.loads(res.stdout)
        rows = [json.loads(ln) for ln in (out / "candidates.jsonl").read_text().splitlines()]
        assert len(rows) == 3 and all(r["state"] == "complete" for r in rows)
        docs[f"{engine}-rows"] = rows
    assert docs["ray"]["ran"] == docs["local"]["ran"] == 3
    for r, loc in zip(docs["ray-rows"], docs["local-rows"], strict=True):
        assert r["params"] == loc["params"]  # the same sampler stream
        assert math.isclose(r["value"], loc["value"], rel_tol=1e-6, abs_tol=1e-9)
    assert (docs["ray"]["selected"] or {}).get("number") == (docs["local"]["selected"] or {}).get(
        "number"
    )
    scratch = ray_cluster.scratch / SCRATCH  # tune's workers write nothing: none, or empty
    assert not scratch.exists() or list(scratch.iterdir()) == []


@pytest.mark.slow
@pytest.mark.distributed
def test_killed_worker_is_retried_and_every_run_is_there_once(
    ray_cluster: Cluster, tmp_path: Path
) -> None:
    import cv2

    # a longer clip than the repository's: ~1 s of emulation per run leaves time to kill one
    clip = tmp_path / "long.mp4"
    writer = cv2.VideoWriter(str(clip), cv2.VideoWriter.fourcc(*"mp4v"), 30.0, (320, 240))
    rng = np.random.default_rng(3)
    texture = rng.integers(0, 256, (240, 640), dtype=np.uint8)
    for k in range(300):
        frame = np.roll(texture, 2 * k, axis=1)[:, :320]
        writer.write(np.repeat(frame[:, :, None], 3, axis=2))
    writer.release()
    rec = emulate_recipe(tmp_path / "kill.toml", clip, "[20, 28, 36]", "keep_events = false")
    out = tmp_path / "o"
    root = ray_cluster.scratch / SCRATCH
    env = {**ray_cluster.env, "RAY_ADDRESS": ray_cluster.address}  # the default address
    t0 = time.perf_counter()
    driver = subprocess.Popen(
        [sys.executable, "-m", "nrtool", "run", str(rec), "-o", str(out), "-q", "--engine", "ray",
         "--jobs", "2"], env=env, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    seen: set[str] = set()  # scratch directories (one per task attempt)
    victim: int | None = None
    try:
        while driver.poll() is None and time.perf_counter() - t0 < 240:
            dirs = {p.name for p in root.iterdir()} if root.is_dir() else set()
            seen |= dirs
            if victim is None:
                workers = cluster_workers(ray_cluster)
                for name in sorted(dirs):
                    pid = int(name.split("-", 1)[0])
                    # a worker of this cluster whose task is under way (its scratch dir exists)
                    if workers.get(pid, "").startswith("ray::execute_run_remote"):
                        os.kill(pid, signal.SIGKILL)
                        victim = pid
                        break
            time.sleep(0.01)
        stdout, stderr = driver.communicate(timeout=120)
    finally:
        if driver.poll() is None:
            driver.kill()
            driver.wait()
    wall = time.perf_counter() - t0
    print(f"killed worker {victim}; {len(seen)} task attempts for 3 runs; {wall:.1f} s")
    assert victim is not None, "no running task was seen"
    assert driver.returncode == 0, stderr
    # the killed task was retried within the same nrtool run
    assert "3 run, 0 already finished, 0 failed" in stdout
    assert len(seen) >= 4
    assert any(name.startswith(f"{victim}-") for name in seen)
    top = check_recipe_dir(out, 3)
    assert top["counts"]["done"] == 3
    for name in top["runs"]:
        label = name.split("--", 1)[0]
        assert table_rows(stdout, label) == 1, stdout
    # the dead worker's scratch directory was removed by a later task
    assert list(root.iterdir()) == []
    # nothing left to do: a second run finds every run finished
    again = nrtool(["run", str(rec), "-o", str(out), "-q", "--engine", "ray"], env)
    assert again.returncode == 0, again.stderr
    assert "0 run, 3 already finished, 0 failed" in again.stdout


@pytest.mark.distributed
def test_bad_address_is_one_line(cli: Any, tmp_path: Path) -> None:
    rec = emulate_recipe(tmp_path / "emu.toml", CLIP, "[28]", "stop_s = 0.2")
    out = tmp_path / "o"
    closed = free_port()  # nothing listens there now
    t0 = time.perf_counter()
    code, _, err = cli("run", rec, "-o", out, "--engine", "ray", "--address", f"127.0.0.1:{closed}")
    assert time.perf_counter() - t0 < 30  # ray.init alone would retry for minutes
    assert code == 1
    assert len(err.strip().splitlines()) == 1
    assert f"--address 127.0.0.1:{closed}: no Ray cluster answers there" in err
    assert not out.exists()  # nothing was written
    code, _, err = cli("run", rec, "-o", out, "--engine", "ray", "--address", "head-node")
    assert code == 1 and "expected HOST:PORT" in err and len(err.strip().splitlines()) == 1
    code, _, err = cli("run", rec, "-o", out, "--address", "10.0.0.5:6379")
    assert code == 1 and "needs --engine ray" in err


def test_without_the_extra_address_still_names_the_extra(
    cli: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(parallel, "ray_available", lambda: False)
    rec = emulate_recipe(tmp_path / "emu.toml", CLIP, "[28]", "stop_s = 0.2")
    code, _, err = cli("run", rec, "--engine", "ray", "--address", "10.0.0.5:6379")
    assert code == 1
    assert err.strip().splitlines() == [
        "error: 'ray' is not installed; run: pip install 'nrtool[distributed]'"
    ]


def test_results_travel_to_the_driver_once(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The driver side of the ray engine without Ray: every result arrives twice."""
    scratch = tmp_path / "worker-tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))  # the "worker's" TMPDIR
    monkeypatch.setattr(parallel, "ray_available", lambda: True)
    monkeypatch.setattr(parallel, "ray_session", lambda address=None: contextlib.nullcontext())
    calls: list[str] = []

    def twice(fn: Any, tasks: Any, **kw: Any) -> Iterator[Any]:
        assert kw["engine"] == "ray"
        results = [fn(t) for t in tasks]
        for r in results:
            assert isinstance(r, RemoteRun)
            assert not Path(r.outcome.run_dir).exists()  # the scratch dir is gone
            assert set(r.files) == {"log.txt", "manifest.json", METRICS}
            calls.append(r.outcome.run_id)
        yield from results
        yield from reversed(results)  # a retried task that finished a second time

    writes: list[Path] = []
    from nrtool.core.atomic import write_atomic as real_write

    def spy(path: Any, write: Any) -> Path:
        writes.append(Path(path))
        return real_write(path, write)

    monkeypatch.setattr(parallel, "execute", twice)
    monkeypatch.setattr(remote, "write_atomic", spy)
    rec = load_recipe(emulate_recipe(tmp_path / "emu.toml", CLIP, "[20, 36]", "stop_s = 0.3\n"
                                     "keep_events = false"))  # fmt: skip
    out = tmp_path / "o"
    seen: list[RunOutcome] = []
    res = run_recipe(rec, out_dir=out, engine="ray", jobs=2, on_run=seen.append)
    assert res.counts == {"done": 2, "skipped": 0, "failed": 0}
    assert len(calls) == 2  # each task ran once and came back twice
    assert len(seen) == 2 and len({o.run_id for o in seen}) == 2
    assert [Path(o.run_dir).parent for o in res.outcomes] == [out, out]
    check_recipe_dir(out, 2)
    # each run written once, metrics.json last
    for d in run_dirs(out).values():
        mine = [p.name for p in writes if p.parent == d]
        assert sorted(mine) == ["log.txt", "manifest.json", METRICS]
        assert mine[-1] == METRICS
    assert list((scratch / SCRATCH).iterdir()) == []
    # a later run resumes from the driver's files
    again = run_recipe(rec, out_dir=out, engine="ray", jobs=2)
    assert again.counts == {"done": 0, "skipped": 2, "failed": 0}


def test_dead_workers_scratch_is_removed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    root = tmp_path / SCRATCH
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)  # fmt: skip
    stale = root / f"{int(dead.stdout)}-abc"
    (stale / "run").mkdir(parents=True)
    alive = root / f"{os.getppid()}-xyz"  # a live process's: kept
    alive.mkdir()
    remote.remove_dead_scratch(root)
    assert not stale.exists() and alive.exists()


def test_commit_refuses_paths_outside_the_run(tmp_path: Path) -> None:
    outcome = RunOutcome("r", "l", 0, "done", 0.0)
    for bad in ("../evil", "/etc/x", "a/../../b"):
        with pytest.raises(WriterError, match="outside the run directory"):
            commit_remote_run(RemoteRun(outcome, {bad: b"x"}, "h", 1), tmp_path / "run")
    assert not (tmp_path / "evil").exists()
    got = commit_remote_run(
        RemoteRun(outcome, {METRICS: b"{}", "sub/a.bin": b"\x00\x01"}, "h", 1), tmp_path / "run"
    )
    assert Path(got.run_dir) == tmp_path / "run"
    assert (tmp_path / "run" / "sub" / "a.bin").read_bytes() == b"\x00\x01"
