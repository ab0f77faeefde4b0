"""The CLI as a whole: help everywhere, exit codes, error boundary, light import."""

from __future__ import annotations

import subprocess
import sys
from typing import Any

import pytest
import typer
from typer.main import get_command

from nrtool.cli import app, main
from nrtool.errors import ReaderError

HEAVY = (
    "torch",
    "pybullet",
    "cv2",
    "h5py",
    "pandas",
    "rosbags",
    "mcap",
    "matplotlib",
    "numba",
    "dv_processing",
)


def all_command_paths() -> list[list[str]]:
    root = get_command(app)
    out: list[list[str]] = []

    def walk(cmd: Any, path: list[str]) -> None:
        out.append(path)
        if hasattr(cmd, "commands"):
            for name, sub in cmd.commands.items():
                walk(sub, [*path, name])

    walk(root, [])
    return out


def test_import_cli_stays_light() -> None:
    code = (
        "import sys, nrtool.cli; "
        f"bad = [m for m in {HEAVY!r} if m in sys.modules]; "
        "print(','.join(bad))"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == "", f"heavy modules imported by nrtool.cli: {res.stdout}"


@pytest.mark.parametrize("path", all_command_paths(), ids=lambda p: " ".join(p) or "root")
def test_every_command_has_help(path: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main([*path, "--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert "Usage:" in out
    cmd = get_command(app)
    for name in path:
        cmd = cmd.commands[name]  # type: ignore[attr-defined]
    assert (cmd.help or "").strip(), f"nrtool {' '.join(path)} has no help text"


def test_version_and_usage_errors(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.startswith("nrtool ")
    with pytest.raises(SystemExit) as info:
        main(["no-such-command"])
    assert info.value.code == 2


def _boom_app() -> typer.Typer:
    t = typer.Typer()

    @t.callback()
    def _cb(debug: bool = typer.Option(False, "--debug")) -> None:
        """Root."""

    @t.command()
    def boom() -> None:
        """Raise a user error."""
        raise ReaderError("rec.bag: offset 12: expected a record header")

    @t.command()
    def oserr() -> None:
        """Raise an OS error."""
        raise FileNotFoundError(2, "No such file or directory", "x.h5")

    return t


def test_error_boundary_one_line_exit_1(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["boom"], root=_boom_app())
    assert info.value.code == 1
    err = capsys.readouterr().err
    assert err.strip() == "error: rec.bag: offset 12: expected a record header"
    assert "Traceback" not in err
    with pytest.raises(SystemExit) as info:
        main(["oserr"], root=_boom_app())
    assert info.value.code == 1
    assert "x.h5" in capsys.readouterr().err
    with pytest.raises(ReaderError):
        main(["--debug", "boom"], root=_boom_app())


def test_console_script_runs() -> None:
    res = subprocess.run(
        [sys.executable, "-m", "nrtool", "--help"], capture_output=True, text=True, check=False
    )
    assert res.returncode == 0
    assert "emulate" in res.stdout or "Usage" in res.stdout
