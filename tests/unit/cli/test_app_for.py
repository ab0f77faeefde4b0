"""``nrtool.cli.app_for``: the one-command app ``main`` runs behaves exactly like the full app."""

from __future__ import annotations

from typing import Any

import pytest
from typer.main import get_command
from typer.testing import CliRunner

from nrtool.cli import app, app_for


def _paths() -> list[list[str]]:
    out: list[list[str]] = []

    def walk(cmd: Any, path: list[str]) -> None:
        out.append(path)
        for name, sub in getattr(cmd, "commands", {}).items():
            walk(sub, [*path, name])

    walk(get_command(app), [])
    return out


PATHS = _paths()


def _command(path: list[str]) -> Any:
    cmd: Any = get_command(app)
    for name in path:
        cmd = cmd.commands[name]
    return cmd


def test_every_top_level_command_is_reached() -> None:
    top = sorted(get_command(app).commands)  # type: ignore[attr-defined]
    assert {"emulate", "inspect", "convert", "snn", "run", "report", "bench"} <= set(top)
    for name in top:
        sub = app_for([name, "--help"])
        assert sub is not app
        assert len(sub.registered_commands) + len(sub.registered_groups) == 1
        assert sorted(get_command(sub).commands) == [name]  # type: ignore[attr-defined]
    assert app.registered_commands  # the full app is left as it was
    assert len(get_command(app).commands) == len(top)  # type: ignore[attr-defined]


@pytest.mark.parametrize(
    "args", [[], ["--help"], ["--debug", "inspect", "x"], ["--version"], ["no-such-command"]]
)
def test_other_arguments_get_the_full_app(args: list[str]) -> None:
    assert app_for(args) is app


@pytest.mark.parametrize("path", PATHS, ids=lambda p: " ".join(p) or "root")
def test_help_is_that_of_the_full_app(path: list[str]) -> None:
    runner = CliRunner()
    args = [*path, "--help"]
    full = runner.invoke(app, args, prog_name="nrtool", terminal_width=120)
    pruned = runner.invoke(app_for(args), args, prog_name="nrtool", terminal_width=120)
    assert full.exit_code == 0, full.output
    assert pruned.exit_code == 0, pruned.output
    assert pruned.output == full.output
    # every option of the command is listed in its help
    for param in _command(path).params:
        if getattr(param, "hidden", False) or param.param_type_name != "option":
            continue
        assert any(opt in pruned.output for opt in param.opts), (path, param.opts)


def test_usage_errors_are_those_of_the_full_app() -> None:
    runner = CliRunner()
    for args in (["inspect"], ["emulate", "x.mp4", "-o", "y.h5", "--theta", "nan"]):
        full = runner.invoke(app, args, prog_name="nrtool")
        pruned = runner.invoke(app_for(args), args, prog_name="nrtool")
        assert full.exit_code == pruned.exit_code == 2, (full.output, pruned.output)
        assert pruned.output == full.output
