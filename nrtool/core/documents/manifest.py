"""Run manifests: everything needed to reproduce a run, written as ``manifest.json``.

Two scopes share one model, :class:`RunManifest`:

* ``recipe`` — the recipe directory ``reports/runs/<name>/<hash>/manifest.json``: the canonical
  recipe, its hash, the expanded run ids and the totals;
* ``run`` — one run's sub-directory: its parameters (swept values, effective ``--set``
  overrides, option table), seeds, the sha256 of every input file, and per-stage wall times.

Both record the nrtool version, the git revision of the source tree (when it is a git checkout;
``dirty`` when it has uncommitted changes), Python, the platform, the versions of the packages
that can change results (read from the installed distributions' metadata, without importing
them), the renderer, and UTC start/end times. :func:`read_manifest` validates a file; the fields
that describe the machine a manifest was written on are None when an older file lacks them
(never the reader's own machine).
"""

from __future__ import annotations

import contextlib
import os
import platform as _platform
import subprocess
import sys
from datetime import UTC, datetime
from functools import cache
from importlib import metadata
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, field_serializer

from nrtool import __version__
from nrtool.core.documents.base import Document, JsonScalar, load_object, validate_document
from nrtool.core.documents.jsonio import write_json
from nrtool.errors import ReaderError

__all__ = [
    "MANIFEST",
    "MANIFEST_FORMAT",
    "PACKAGES",
    "RunManifest",
    "RunParams",
    "git_revision",
    "machine_info",
    "now_utc",
    "package_versions",
    "read_manifest",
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
#: fields describing the writer's machine: None when a file lacks them (read_manifest)
_ENVIRONMENT = ("git", "python", "platform", "host", "machine", "packages", "nrtool_version")

Status = Literal["running", "finished", "failed"]


def now_utc() -> str:
    """The current time as ISO 8601 UTC with seconds."""
    return datetime.now(UTC).isoformat(timespec="seconds")


@cache
def package_versions() -> dict[str, str | None]:
    """Installed versions of :data:`PACKAGES` (None when absent), without importing them."""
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
    root = Path(__file__).resolve().parents[3]  # nrtool/core/documents/ → the checkout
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


class RunParams(Document):
    """The parameters of one run (scope ``run``; empty for a recipe).

    Attributes:
        axes: the swept values (key → value, in sweep order).
        options: the kind's option table (``scenario``, ``feedback``, ``input`` …).
        params: the parameter-set name or TOML path, or None.
        overrides: effective stage overrides, ``KEY=VALUE``.
        values: the overrides as ``{dotted key: value}``.
    """

    axes: dict[str, Any] = Field(default_factory=dict)
    options: dict[str, Any] = Field(default_factory=dict)
    params: str | None = None
    overrides: list[str] = Field(default_factory=list)
    values: dict[str, Any] = Field(default_factory=dict)


class RunManifest(Document):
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
        kind: ``trials``, ``snn``, ``emulate``, ``compare`` or ``methods``.
        params: the run's parameters (:class:`RunParams`; written as given).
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
    params: RunParams = Field(default_factory=RunParams)
    seeds: dict[str, JsonScalar] = Field(default_factory=dict)
    inputs: dict[str, str] = Field(default_factory=dict)
    runs: list[str] = Field(default_factory=list)
    counts: dict[str, int] = Field(default_factory=dict)
    nrtool_version: str | None = __version__
    git: dict[str, Any] | None = Field(default_factory=git_revision)
    python: str | None = Field(default_factory=lambda: sys.version.split()[0])
    platform: str | None = Field(default_factory=_platform.platform)
    host: str | None = Field(default_factory=_platform.node)
    machine: dict[str, Any] | None = Field(default_factory=machine_info)
    packages: dict[str, str | None] | None = Field(default_factory=package_versions)
    renderer: str | None = None
    engine: str | None = None
    jobs: int | None = None
    started_at: str | None = Field(default_factory=now_utc)
    finished_at: str | None = None
    wall_s: float | None = None
    stage_wall_s: dict[str, float] = Field(default_factory=dict)
    error: str | None = None

    @field_serializer("params")
    def _params_as_given(self, params: RunParams) -> dict[str, Any]:
        # the keys the writer gave, no more: a recipe manifest keeps ``"params": {}``
        return params.model_dump(mode="json", exclude_unset=True)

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


def write_manifest(directory: Path, manifest: RunManifest) -> Path:
    """Write ``directory/manifest.json`` (temporary name + rename; every field).

    Raises:
        WriterError: the file cannot be written; names it.
    """
    return write_json(directory / MANIFEST, manifest.model_dump(mode="json"))


def read_manifest(path: Path) -> RunManifest:
    """Read and validate a ``manifest.json`` (or the one in a directory).

    Raises:
        ReaderError: missing, not JSON, not an nrtool run manifest, or a field of the wrong
            type (one line naming the file and the field).
    """
    p = path / MANIFEST if path.is_dir() else path
    if not p.exists():
        msg = f"{p}: no run manifest here"
        raise ReaderError(msg)
    p, data = load_object(p, MANIFEST)
    if data.get("format") != MANIFEST_FORMAT:
        msg = f"{p}: not an nrtool run manifest (format {MANIFEST_FORMAT!r} expected)"
        raise ReaderError(msg)
    for key in _ENVIRONMENT:  # an older file must not describe the machine reading it
        data.setdefault(key, None)
    return validate_document(p, data, RunManifest, "run manifest")
