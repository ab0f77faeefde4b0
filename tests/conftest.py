"""Shared fixtures: seeded rng, real-data access, hypothesis profiles, marker auto-skips."""

from __future__ import annotations

import importlib
import json
import os
import sys
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci", derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile("dev", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("ci" if os.environ.get("CI") else "dev")

REPO = Path(__file__).resolve().parent.parent
REALDATA = REPO.parent / "shared" / "realdata"


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


class RealData:
    """Access to ../shared/realdata and its ground truth."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.truth: dict[str, Any] = json.loads((root / "ground_truth.json").read_text())

    def path(self, rel: str) -> Path:
        p = self.root / rel
        if not p.exists():
            pytest.skip(f"{p} is absent")
        return p

    def gt(self, rel: str) -> dict[str, Any]:
        entry: dict[str, Any] = self.truth[rel]
        return entry


@pytest.fixture(scope="session")
def realdata() -> RealData:
    if not (REALDATA / "ground_truth.json").exists():
        pytest.skip(f"real recordings not available: {REALDATA} is absent")
    return RealData(REALDATA)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    try:
        import torch

        has_cuda = bool(torch.cuda.is_available())
    except ImportError:  # pragma: no cover
        has_cuda = False
    try:
        import ray  # noqa: F401

        has_ray = True
    except ImportError:
        has_ray = False
    for item in items:
        if "gpu" in item.keywords and not has_cuda:
            item.add_marker(pytest.mark.skip(reason="needs CUDA"))
        if "distributed" in item.keywords and not has_ray:
            item.add_marker(pytest.mark.skip(reason="needs the 'distributed' extra (ray)"))
        if "realdata" in item.keywords and not REALDATA.exists():
            item.add_marker(pytest.mark.skip(reason=f"{REALDATA} is absent"))


@pytest.fixture
def cli(capsys: pytest.CaptureFixture[str]) -> Any:
    """Run ``nrtool`` in-process: ``cli("inspect", path)`` or ``cli([...])`` → (code, out, err).

    typer exits through SystemExit on success too, and ``main()`` exits 1 on an NrtoolError;
    the exit code is returned instead, with the captured stdout and stderr.
    """
    from nrtool.cli import main

    def run(*args: Any) -> tuple[int, str, str]:
        argv = [str(a) for a in (args[0] if len(args) == 1 and isinstance(args[0], list) else args)]
        code = 0
        try:
            main(argv)
        except SystemExit as ex:
            code = int(ex.code or 0)
        cap = capsys.readouterr()
        return code, cap.out, cap.err

    return run


#: Address-space cap for the hostile-input tests (issue 9): a few bytes of input must never
#: make nrtool allocate more than this.
MEMORY_CAP_BYTES = 3 * 1024**3


@pytest.fixture
def run_capped(tmp_path: Path) -> Any:
    """Run Python code (or ``nrtool`` arguments) in a subprocess under a 3 GiB address-space limit.

    ``run_capped(code=...)`` runs ``python -c code``; ``run_capped(argv=[...])`` runs
    ``python -m nrtool ...``. Returns ``subprocess.CompletedProcess`` with text stdout/stderr.
    The limit is applied with ``resource.setrlimit(RLIMIT_AS)`` in the child only, so a reader
    that trusts a size field dies with ``MemoryError`` instead of exhausting the machine.
    """
    import resource
    import subprocess
    import sys

    def _limit() -> None:  # pragma: no cover - runs in the child
        resource.setrlimit(resource.RLIMIT_AS, (MEMORY_CAP_BYTES, MEMORY_CAP_BYTES))

    def run(
        *, code: str | None = None, argv: list[str] | None = None, timeout: float = 120.0
    ) -> subprocess.CompletedProcess[str]:
        if (code is None) == (argv is None):
            raise ValueError("pass exactly one of code= or argv=")
        cmd = (
            [sys.executable, "-c", code]
            if code is not None
            else [sys.executable, "-m", "nrtool", *map(str, argv or [])]
        )
        env = dict(
            os.environ, MPLBACKEND="Agg", NUMBA_DISABLE_JIT=os.environ.get("NUMBA_DISABLE_JIT", "0")
        )
        return subprocess.run(
            cmd,
            capture_output=True,
            text=True,
            timeout=timeout,
            preexec_fn=_limit,
            env=env,
            cwd=tmp_path,
            check=False,
        )

    return run


@pytest.fixture
def tiny_disk(tmp_path: Path) -> Any:
    """A 2 MiB tmpfs mounted at ``tmp_path / "tiny"`` (a full disk on demand), unmounted after.

    Skips where mounting is not permitted (an unprivileged run): the disk-full paths can only
    be tested for real on a real file system.
    """
    import subprocess

    d = tmp_path / "tiny"
    d.mkdir()
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(d)], capture_output=True, check=False
    )
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode().strip()}")
    try:
        yield d
    finally:
        subprocess.run(["umount", "-l", str(d)], check=False)


@pytest.fixture
def fill_disk() -> Any:
    """``fill_disk(folder, leave_bytes)``: fill the file system of ``folder`` up to that."""

    def fill(folder: Path, leave_bytes: int) -> None:
        st = os.statvfs(folder)
        free = st.f_bavail * st.f_frsize
        with (folder / "filler.bin").open("wb") as f:
            f.write(b"\0" * max(0, free - leave_bytes))

    return fill


# --- throw-away plugin distributions (entry points), for the registry tests -------------------


def install_plugin(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    module: str,
    source: str,
    entry_points: dict[str, dict[str, str]],
) -> Path:
    """Write ``module`` (its ``source``) and a dist-info declaring ``entry_points``.

    Args:
        module: the plugin's top-level module name (``nrtool_fake_plugin``).
        source: its Python source (dedented).
        entry_points: group → {name: "module:attr"}.

    Returns:
        The folder put on ``sys.path``. Every nrtool registry forgets its entry points before
        and after the test, so the plugin is found now and gone afterwards.
    """
    root = tmp_path / "site"
    root.mkdir(exist_ok=True)
    (root / f"{module}.py").write_text(textwrap.dedent(source))
    dist = root / f"{module}-0.1.dist-info"
    dist.mkdir(exist_ok=True)
    (dist / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {module}\nVersion: 0.1\n")
    lines = []
    for group, items in entry_points.items():
        lines.append(f"[{group}]")
        lines.extend(f"{name} = {target}" for name, target in items.items())
    (dist / "entry_points.txt").write_text("\n".join(lines) + "\n")
    monkeypatch.syspath_prepend(str(root))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")]))
    importlib.invalidate_caches()
    _forget_all()
    # the plugin module is dropped after the test (never swap sys.modules itself: the import
    # system keeps its own reference, and a lazy import of a big package would then half-load)
    monkeypatch.delitem(sys.modules, module, raising=False)
    return root


def _forget_all() -> None:
    """Make every nrtool registry rescan entry points on its next query."""
    from nrtool.core.registry import Registry

    for mod in list(sys.modules.values()):
        name = getattr(mod, "__name__", "")
        if not name.startswith("nrtool"):
            continue
        for value in list(vars(mod).values()):
            if isinstance(value, Registry):
                value.forget_entry_points()


@pytest.fixture
def plugin_installer(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):  # type: ignore[no-untyped-def]
    """``plugin_installer(module, source, entry_points)`` → the plugin folder (see above)."""

    def install(module: str, source: str, entry_points: dict[str, dict[str, str]]) -> Path:
        return install_plugin(tmp_path, monkeypatch, module, source, entry_points)

    yield install
    _forget_all()
