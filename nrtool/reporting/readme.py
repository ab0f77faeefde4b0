"""Put the paper report's tables into the README between two markers (``make reproduce``).

The README's results section is generated, never typed by hand: everything between
:data:`BEGIN` and :data:`END` is replaced by ``reports/paper/tables.md`` (the Markdown tables of
``nrtool report paper``), headings shifted one level down so they nest under the section.
``python -m nrtool.reporting.readme README.md reports/paper/tables.md`` rewrites the file
(temporary name + rename); ``--check`` only says whether it is up to date (exit 1 if not).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

from nrtool.core.atomic import write_atomic
from nrtool.errors import ConfigError

__all__ = ["BEGIN", "END", "results_block", "splice"]

BEGIN = "<!-- results: generated from reports/paper/tables.md by make reproduce; do not edit -->"
END = "<!-- results: end -->"


def results_block(tables_md: str) -> str:
    """The README block for ``tables.md``: markers around it, headings one level deeper."""
    lines = [("#" + ln) if ln.startswith("#") else ln for ln in tables_md.strip("\n").splitlines()]
    return "\n".join([BEGIN, *lines, END])


def splice(readme: str, tables_md: str, where: str = "README") -> str:
    """``readme`` with the text between the markers replaced by :func:`results_block`.

    Raises:
        ConfigError: the markers are missing, repeated or out of order (names ``where``).
    """
    a, b = readme.find(BEGIN), readme.find(END)
    if a < 0 or b < a or readme.count(BEGIN) != 1 or readme.count(END) != 1:
        msg = f"{where}: expected one {BEGIN!r} line followed by one {END!r} line"
        raise ConfigError(msg)
    return readme[:a] + results_block(tables_md) + readme[b + len(END) :]


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m nrtool.reporting.readme README TABLES_MD [--check]``."""
    args = list(sys.argv[1:] if argv is None else argv)
    check = "--check" in args
    args = [a for a in args if a != "--check"]
    if len(args) != 2:
        print("usage: python -m nrtool.reporting.readme README.md tables.md [--check]")
        return 2
    readme, tables = Path(args[0]), Path(args[1])
    try:
        new = splice(readme.read_text(), tables.read_text(), str(readme))
    except (OSError, ConfigError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    if check:
        ok = new == readme.read_text()
        print(f"{readme}: {'up to date' if ok else 'out of date: run make reproduce'}")
        return 0 if ok else 1
    write_atomic(readme, lambda fh: fh.write(new.encode()))
    print(f"{readme}: results section from {tables}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
