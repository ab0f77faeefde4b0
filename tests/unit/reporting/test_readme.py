"""The README's results section is generated from reports/paper/tables.md."""

from __future__ import annotations

from pathlib import Path

import pytest

from nrtool.errors import ConfigError
from nrtool.reporting.readme import BEGIN, END, main, splice

REPO = Path(__file__).resolve().parents[3]


def test_splice_replaces_only_the_block_and_nests_headings() -> None:
    readme = f"# T\n\nintro\n\n{BEGIN}\nold\n{END}\n\n## Next\n"
    out = splice(readme, "## testing\n\n| a |\n|---|\n| 1 |\n")
    assert out.startswith("# T\n\nintro\n\n")
    assert out.endswith("\n\n## Next\n")
    assert "old" not in out
    assert f"{BEGIN}\n### testing\n\n| a |\n|---|\n| 1 |\n{END}" in out
    assert splice(out, "## testing\n\n| a |\n|---|\n| 1 |\n") == out  # idempotent


@pytest.mark.parametrize("text", ["no markers", f"{END}\n{BEGIN}", f"{BEGIN}\n{BEGIN}\n{END}"])
def test_missing_or_misordered_markers_are_an_error(text: str) -> None:
    with pytest.raises(ConfigError, match="README: expected one"):
        splice(text, "x")


def test_check_mode_and_rewrite(tmp_path: Path) -> None:
    readme = tmp_path / "README.md"
    tables = tmp_path / "tables.md"
    readme.write_text(f"x\n{BEGIN}\n{END}\n")
    tables.write_text("## t\n")
    assert main([str(readme), str(tables), "--check"]) == 1
    assert main([str(readme), str(tables)]) == 0
    assert main([str(readme), str(tables), "--check"]) == 0
    assert "### t" in readme.read_text()


def test_the_committed_readme_matches_the_committed_report() -> None:
    tables = REPO / "reports" / "paper" / "tables.md"
    if not tables.exists():
        pytest.skip("reports/paper/ has not been generated (make reproduce)")
    readme = (REPO / "README.md").read_text()
    assert splice(readme, tables.read_text()) == readme, "run make reproduce (or the readme step)"
