"""Keep the README honest: every command is documented, the quick start is the contract."""

from __future__ import annotations

from pathlib import Path

from typer.main import get_command

from nrtool.cli import app

REPO = Path(__file__).resolve().parents[2]


def test_every_command_is_in_the_readme() -> None:
    readme = (REPO / "README.md").read_text()
    root = get_command(app)
    missing = []
    for name, cmd in root.commands.items():  # type: ignore[attr-defined]
        if f"nrtool {name}" not in readme:
            missing.append(name)
        missing.extend(f"{name} {sub}" for sub in getattr(cmd, "commands", {}) if sub not in readme)
    assert not missing, f"commands missing from README.md: {missing}"


def test_quick_start_and_ci_contract() -> None:
    readme = (REPO / "README.md").read_text()
    assert "make demo" in readme and "make test" in readme
    ci = (REPO / ".ci" / "run").read_text()
    assert "make test" in ci
    make = (REPO / "Makefile").read_text()
    for target in ("setup:", "test:", "demo:", "lint:", "bench:"):
        assert target in make
    assert "constraints.txt" in make
    assert "torch==2.13.0" in (REPO / "constraints.txt").read_text()
