"""Run manifests: everything needed to reproduce a run, written as ``manifest.json``.

Two scopes share one model, :class:`RunManifest`:

* ``recipe`` — the recipe directory ``reports/runs/<name>/<hash>/manifest.json``: the canonical
  recipe, its hash, the expanded run ids and the totals;
* ``run`` — one run's sub-directory: its parameters (swept values, effective ``--set``
  overrides, option table), seeds, the sha256 of every input file, and per-stage wall times.

Both record the nrtool version, the git revision of the source tree (when it is a git checkout;
``dirty`` when it has uncommitted changes), Python, the platform, the versions of the packages
that can change results (read from the installed distributions' metadata, without importing
them), the renderer, and UTC start/end times. Files are written under a temporary name and
renamed; a write that fails (a full disk) is a :class:`~nrtool.errors.WriterError` naming the
file, with the temporary file removed.

Temporary ("partial") files of every nrtool writer are hidden and carry the writer's pid
(``.NAME.PID.tmp``, ``.NAME.PID.NS.tmp``, ``.STEM.PID.partial.EXT``, ``.NAME.PID.partial``,
``.NAME.tmp-PID``); :func:`remove_stale_partials` removes those of processes that are gone, so
a run killed half-way leaves nothing behind once it is resumed.
"""

from __future__ import annotations

import contextlib
import json
import os
import platform as _platform
import subprocess
import sys
from collections.abc import Sequence
from datetime import UTC, datetime
from functools import cache
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from nrtool import __version__
from nrtool.core.atomic import (  # re-exported: the run directory's cleanup
    partial_owner,
    pid_alive,
    remove_stale_partials,
    write_atomic,
)
from nrtool.errors import ReaderError

__all__ = [
    "MANIFEST",
    "MANIFEST_FORMAT",
    "PACKAGES",
    "RENDERER",
    "RENDERERS",
    "RunManifest",
    "git_revision",
    "machine_info",
    "now_utc",
    "package_versions",
    "partial_owner",
    "pid_alive",
    "read_manifest",
    "remove_stale_partials",
    "renderer_label",
    "write_json_atomic",
    "write_manifest",
]

MANIFEST = "manifest.json"
MANIFEST_FORMAT = "nrtool-run-manifest"
#: Distributions whose versions are recorded (import name in parentheses where it differs).
PACKAGES: tuple[str, ...] = (
    "numpy",
    "torch",
    "pybullet",
    "numba",
    "opencv-python-headless",
    "h5py",
    "pandas",
    "pydantic",
    "matplotlib",
    "dv-processing",
    "rosbags",
    "mcap",
    "ray",
)
#: Renderers of closed-loop trials by ``camera.renderer`` (``simulation.md`` §5: record the
#: renderer with any result; :mod:`nrtool.sim.camera`).
RENDERERS: dict[str, str] = {
    "raster": "nrtool raster (TinyRenderer's image model, numba)",
    "tiny": "pybullet ER_TINY_RENDERER",
    "egl": "pybullet eglRenderer (ER_BULLET_HARDWARE_OPENGL)",
}
#: The renderer of trials that do not choose one (``CameraConfig.renderer``'s default).
RENDERER = RENDERERS["raster"]


def renderer_label(params: str | None, overrides: Sequence[str] = ()) -> str:
    """The renderer a trial with parameter set ``params`` and ``overrides`` asks for.

    A trial whose EGL plugin fails falls back to TinyRenderer; its ``metrics.json``
    (``meta.renderer``) records the renderer that actually drew.
    """
    return _renderer_label(params, tuple(overrides))


@cache  # a recipe asks for every run's label; most runs share their set and overrides
def _renderer_label(params: str | None, overrides: tuple[str, ...]) -> str:
    from nrtool.errors import ConfigError
    from nrtool.experiments.params import resolve_params

    try:
        name = resolve_params(params, overrides).loop.camera.renderer
    except ConfigError:  # the run itself reports a bad set; the manifest keeps the default
        return RENDERER
    return RENDERERS.get(name, name)


Status = Literal["running", "finished", "failed"]


def now_utc() -> str:
    """The current time as ISO 8601 UTC with seconds."""
    return datetime.now(UTC).isoformat(timespec="seconds")


@cache
def package_versions() -> dict[str, str | None]:
    """Installed versions of :data:`PACKAGES` (None when absent), without importing them."""
    from importlib import metadata

    out: dict[str, str | None] = {}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


@cache
def machine_info() -> dict[str, Any]:
    """CPU model, logical cores and those this process may use, machine architecture.

    Timings in a manifest mean little without the machine they were measured on; the CPU model
    comes from ``/proc/cpuinfo`` where it exists (Linux), else ``platform.processor()``.
    """
    cpu = _platform.processor() or None
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text(errors="replace").splitlines():
            if line.lower().startswith(("model name", "hardware", "cpu model")):
                cpu = line.split(":", 1)[1].strip() or cpu
                break
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "usable_cores": usable,
        "arch": _platform.machine(),
    }


@cache
def git_revision() -> dict[str, Any] | None:
    """``{"commit", "dirty"}`` of the git checkout nrtool runs from, or None."""
    root = Path(__file__).resolve().parents[2]
    if not (root / ".git").exists():
        return None
    try:
        rev = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"],
            capture_output=True, text=True, timeout=10, check=False,
        )  # fmt: skip
        if rev.returncode != 0:
            return None
        status = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True, text=True, timeout=10, check=False,
        )  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": rev.stdout.strip(), "dirty": bool(status.stdout.strip())}


class RunManifest(BaseModel):
    """Content of a ``manifest.json`` (module docstring).

    Attributes:
        format: :data:`MANIFEST_FORMAT`.
        format_version: 1.
        scope: ``recipe`` or ``run``.
        status: ``running``, ``finished`` or ``failed``.
        recipe_name: the recipe's name.
        recipe_hash: 16 hex digits (:func:`nrtool.experiments.recipe.recipe_hash`).
        recipe: the canonical recipe (scope ``recipe``).
        recipe_source: the recipe file, when there was one.
        run_id: the run's 12-digit content hash (scope ``run``).
        label: the run's readable name.
        kind: ``trials``, ``snn`` or ``emulate``.
        params: run parameters: ``axes`` (swept values), ``options``, ``params`` (parameter
            set), ``overrides`` (effective ``KEY=VALUE`` items).
        seeds: root seed and derived/declared seeds (e.g. ``weight_seed``).
        inputs: sha256 of every input file (path → digest).
        runs: run ids of the recipe (scope ``recipe``).
        counts: finished/skipped/failed counts (scope ``recipe``).
        nrtool_version: ``nrtool.__version__``.
        git: ``{"commit", "dirty"}`` or None.
        python: Python version.
        platform: ``platform.platform()``.
        host: host name.
        machine: CPU model, cores, usable cores, architecture (:func:`machine_info`).
        packages: package versions.
        renderer: the renderer of closed-loop trials (None for other kinds).
        engine: ``local`` or ``ray``; jobs: worker count.
        started_at: UTC ISO time.
        finished_at: UTC ISO time or None.
        wall_s: wall time [s].
        stage_wall_s: wall time per stage [s].
        error: the failure's one-line message.
    """

    model_config = ConfigDict(extra="allow")

    format: str = MANIFEST_FORMAT
    format_version: int = 1
    scope: Literal["recipe", "run"]
    status: Status = "running"
    recipe_name: str
    recipe_hash: str
    recipe: dict[str, Any] | None = None
    recipe_source: str | None = None
    run_id: str | None = None
    label: str | None = None
    kind: str
    params: dict[str, Any] = Field(default_factory=dict)
    seeds: dict[str, Any] = Field(default_factory=dict)
    inputs: dict[str, str] = Field(default_factory=dict)
    runs: list[str] = Field(default_factory=list)
    counts: dict[str, int] = Field(default_factory=dict)
    nrtool_version: str = __version__
    git: dict[str, Any] | None = Field(default_factory=git_revision)
    python: str = Field(default_factory=lambda: sys.version.split()[0])
    platform: str = Field(default_factory=_platform.platform)
    host: str = Field(default_factory=_platform.node)
    machine: dict[str, Any] | None = Field(default_factory=machine_info)
    packages: dict[str, str | None] = Field(default_factory=package_versions)
    renderer: str | None = None
    engine: str | None = None
    jobs: int | None = None
    started_at: str = Field(default_factory=now_utc)
    finished_at: str | None = None
    wall_s: float | None = None
    stage_wall_s: dict[str, float] = Field(default_factory=dict)
    error: str | None = None

    def finish(
        self,
        status: Status,
        wall_s: float,
        stage_wall_s: dict[str, float] | None = None,
        error: str | None = None,
        **extra: Any,
    ) -> RunManifest:
        """A copy with the end time, status and timings set."""
        upd: dict[str, Any] = {
            "status": status,
            "finished_at": now_utc(),
            "wall_s": float(wall_s),
            "error": error,
            **extra,
        }
        if stage_wall_s is not None:
            upd["stage_wall_s"] = {k: float(v) for k, v in stage_wall_s.items()}
        return self.model_copy(update=upd)


def write_json_atomic(path: Path, obj: Any) -> Path:
    """Write JSON (sorted keys, indented) under a temporary name and rename it.

    Raises:
        WriterError: the file cannot be written (no space, no permission …); names ``path``.
    """
    text = json.dumps(obj, indent=2, sort_keys=True, default=_default) + "\n"
    return write_atomic(path, lambda fh: fh.write(text.encode()))


def _default(o: object) -> Any:
    item = getattr(o, "item", None)
    if callable(item):
        return item()
    tolist = getattr(o, "tolist", None)
    if callable(tolist):
        return tolist()
    return str(o)


def write_manifest(directory: Path, manifest: RunManifest) -> Path:
    """Write ``directory/manifest.json`` (temporary name + rename)."""
    return write_json_atomic(directory / MANIFEST, manifest.model_dump(mode="json"))


def read_manifest(path: Path) -> RunManifest:
    """Read a ``manifest.json`` (or the one in a directory).

    Raises:
        ReaderError: missing, not JSON, or not an nrtool run manifest.
    """
    p = path / MANIFEST if path.is_dir() else path
    try:
        data = json.loads(p.read_text())
    except FileNotFoundError:
        msg = f"{p}: no run manifest here"
        raise ReaderError(msg) from None
    except (OSError, ValueError, RecursionError) as err:  # ValueError: JSON and UTF-8 errors
        msg = f"{p}: cannot read the run manifest: {err}"
        raise ReaderError(msg) from err
    if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
        msg = f"{p}: not an nrtool run manifest (format {MANIFEST_FORMAT!r} expected)"
        raise ReaderError(msg)
    # a manifest written before ``machine`` existed must not describe the machine reading it
    data.setdefault("machine", None)
    try:
        return RunManifest.model_validate(data)
    except ValidationError as err:
        fields = "; ".join(
            f"{'.'.join(str(x) for x in e['loc']) or '(root)'}: {e['msg']}" for e in err.errors()
        )
        msg = f"{p}: invalid run manifest: {fields}"
        raise ReaderError(msg) from None
