"""Start-up cost of the CLI (issue 11 §2): what building the app and ``import nrtool`` load."""

from __future__ import annotations

import importlib.metadata
import json
import subprocess
import sys
from typing import Any

import pytest

from nrtool.core.registry import Registry
from nrtool.errors import UnknownPluginError

#: never imported by building the CLI app or by ``nrtool --help`` (the brief's list)
HEAVY = (
    "torch",
    "pybullet",
    "pandas",
    "matplotlib",
    "numba",
    "rosbags",
    "mcap",
    "ray",
    "dv_processing",
    "h5py",
    "hdf5plugin",
    "cv2",
    "scipy",
)
#: not heavy, but together ~0.3 s here: ``nrtool --help`` (goal 0.3 s) must not load them either
LIGHT_BUT_SLOW = ("numpy", "pydantic", "rich")


def _modules_after(code: str) -> set[str]:
    """Top-level packages in ``sys.modules`` after running ``code`` in a fresh interpreter."""
    probe = (
        f"{code}\nimport json, sys\n"
        "print(json.dumps(sorted({m.split('.')[0] for m in sys.modules})))"
    )
    res = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True, timeout=60
    )
    last = res.stdout.strip().splitlines()[-1]
    return set(json.loads(last))


def test_building_the_app_imports_no_heavy_module() -> None:
    loaded = _modules_after("import typer.main, nrtool.cli\ntyper.main.get_command(nrtool.cli.app)")
    assert "typer" in loaded  # the probe ran
    assert not loaded & set(HEAVY), f"building the CLI app imported {sorted(loaded & set(HEAVY))}"
    assert not loaded & set(LIGHT_BUT_SLOW), sorted(loaded & set(LIGHT_BUT_SLOW))


def test_root_help_imports_no_heavy_module() -> None:
    code = (
        "import contextlib, io\nfrom nrtool.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()) as out:\n"
        "    try:\n        main(['--help'])\n    except SystemExit:\n        pass\n"
        "assert 'emulate' in out.getvalue()"
    )
    loaded = _modules_after(code)
    assert not loaded & {*HEAVY, *LIGHT_BUT_SLOW}, sorted(loaded & {*HEAVY, *LIGHT_BUT_SLOW})


def test_import_nrtool_is_light_and_names_resolve_lazily() -> None:
    loaded = _modules_after("import nrtool, nrtool.core")
    assert not loaded & {*HEAVY, *LIGHT_BUT_SLOW}, sorted(loaded & {*HEAVY, *LIGHT_BUT_SLOW})
    # … and the names are still there, resolved on first access
    loaded = _modules_after(
        "import nrtool\nfrom nrtool.core.events import EventArray\n"
        "assert nrtool.EventArray is EventArray"
    )
    assert "numpy" in loaded


def test_lazy_exports_are_the_real_objects() -> None:
    import nrtool
    import nrtool.core
    from nrtool.core import config, events, frames, geometry, registry

    for name in nrtool.__all__:
        assert getattr(nrtool, name) is not None
        assert name in dir(nrtool)
    for name in nrtool.core.__all__:
        assert getattr(nrtool.core, name) is not None, name
        assert name in dir(nrtool.core)
    assert nrtool.EventArray is events.EventArray
    assert nrtool.FrameStream is frames.FrameStream
    assert nrtool.SensorGeometry is geometry.SensorGeometry
    assert nrtool.core.Registry is registry.Registry
    assert nrtool.core.build_config is config.build_config
    with pytest.raises(AttributeError, match="no_such_name"):
        _ = nrtool.no_such_name  # type: ignore[attr-defined]
    with pytest.raises(AttributeError, match="no_such_name"):
        _ = nrtool.core.no_such_name  # type: ignore[attr-defined]


def test_builtin_names_do_not_scan_entry_points(monkeypatch: pytest.MonkeyPatch) -> None:
    # Scanning every installed distribution costs ~60 ms per command; a built-in never needs it.
    calls: list[Any] = []

    def spy(**kw: Any) -> list[Any]:
        calls.append(kw)
        return []

    monkeypatch.setattr(importlib.metadata, "entry_points", spy)
    reg: Registry[Any] = Registry("reader", group="nrtool.test-readers")
    reg.register_lazy("json-dumps", "json:dumps")
    import json as json_mod

    assert reg.get("JSON-DUMPS") is json_mod.dumps
    assert calls == []
    with pytest.raises(UnknownPluginError):
        reg.get("no-such-reader")
    assert calls == [{"group": "nrtool.test-readers"}]  # an unknown name does look at plugins


def test_io_package_and_detection_load_without_numpy() -> None:
    loaded = _modules_after("import nrtool.io, nrtool.io.detect")
    assert not loaded & {*HEAVY, *LIGHT_BUT_SLOW}, sorted(loaded & {*HEAVY, *LIGHT_BUT_SLOW})
    import nrtool.io
    from nrtool.io import _chunks, base

    assert nrtool.io.ReaderWarning is _chunks.ReaderWarning
    assert nrtool.io.Recording is base.Recording
    assert nrtool.io.StreamInfo is base.StreamInfo
    assert set(nrtool.io.__all__) <= set(dir(nrtool.io))
    with pytest.raises(AttributeError, match="no_such_name"):
        _ = nrtool.io.no_such_name  # type: ignore[attr-defined]
