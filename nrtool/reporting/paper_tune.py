"""``nrtool tune`` studies found under the paper report's inputs, for its "Automated tuning" part.

A study directory holds ``tune.json`` (recipe, study name), ``validation.json`` (the validation
table and the selected candidate) and ``tune.html`` (the study's own page). The paper report
lists each study it finds with what was selected on validation, next to the base set, copies
its page (with the page's figures) into ``<report>/tune/<study>/`` and links the copy; it never
opens the study database.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from functools import partial
from pathlib import Path
from typing import IO, Any

from nrtool.core.atomic import write_atomic
from nrtool.reporting.paper_sources import read_json_object
from nrtool.reporting.tune_report import TUNE_FIGURES

__all__ = ["find_tune_studies", "tune_links"]

#: validation figures carried into the report (per candidate and for the base set)
_FIGURES = ("S", "T", "l_Y", "acc", "d_obs", "n")


def _study(directory: Path) -> dict[str, Any] | None:
    ident = read_json_object(directory / "tune.json")
    val = read_json_object(directory / "validation.json")
    if ident is None or val is None:
        return None
    cands = val.get("candidates")
    chosen = val.get("selected")
    picked = next(
        (c for c in cands if isinstance(c, dict) and c.get("number") == chosen),
        None,
    ) if isinstance(cands, list) else None  # fmt: skip
    raw_base = val.get("base")
    base: dict[str, Any] = raw_base if isinstance(raw_base, dict) else {}
    return {
        "recipe": ident.get("recipe"),
        "study": ident.get("study"),
        "directory": str(directory),
        "page": str(directory / "tune.html") if (directory / "tune.html").is_file() else None,
        "n_candidates": val.get("n_candidates"),
        "selected_on": val.get("selected_on"),
        "selected": None
        if picked is None
        else {
            "number": picked.get("number"),
            "params": picked.get("params"),
            "objective": picked.get("objective"),
            **{k: picked.get(k) for k in _FIGURES},
        },
        "base": {k: base.get(k) for k in _FIGURES},
    }


def find_tune_studies(paths: Iterable[Path]) -> list[dict[str, Any]]:
    """Every study directory (one with ``tune.json``) under ``paths``, sorted by path.

    Unreadable or incomplete studies (no ``validation.json`` yet: still running) are skipped.
    """
    dirs: set[Path] = set()
    for p in paths:
        if (p / "tune.json").is_file():
            dirs.add(p)
        if p.is_dir():
            dirs.update(q.parent for q in p.rglob("tune.json"))
    return [s for d in sorted(dirs) if (s := _study(d)) is not None]


def _copy_page(page: Path, dest: Path) -> Path | None:
    """Copy ``tune.html`` and its figures into ``dest`` (atomic per file); None if unreadable."""
    try:
        files = {page.name: page.read_bytes()}
        for name in TUNE_FIGURES:
            if (page.parent / name).is_file():
                files[name] = (page.parent / name).read_bytes()
    except OSError:
        return None
    dest.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        write_atomic(dest / name, partial(_write_bytes, data))
    return dest / page.name


def _write_bytes(data: bytes, fh: IO[bytes]) -> None:
    fh.write(data)


def tune_links(studies: list[dict[str, Any]], out_dir: Path) -> list[tuple[str, str]]:
    """``(href relative to out_dir, one-line summary)`` per study with a page.

    The page and its figures are copied to ``out_dir/tune/<study>/`` so that the report folder
    stands alone (the study directories live under the ignored ``reports/runs/``).
    """
    out: list[tuple[str, str]] = []
    for s in studies:
        if s["page"] is None:
            continue
        name = re.sub(r"[^A-Za-z0-9._-]+", "_", f"{s['recipe']}-{s['study']}").strip("._-")
        copied = _copy_page(Path(s["page"]), out_dir / "tune" / name)
        if copied is None:
            continue
        sel, base = s["selected"] or {}, s["base"]
        summary = (
            f"{s['recipe']} ({s['study']}): {s['n_candidates']} candidates; selected "
            f"#{sel.get('number')} on {s['selected_on']}: S {sel.get('S')}, T {sel.get('T')} s "
            f"(base set: S {base.get('S')}, T {base.get('T')} s)"
        )
        out.append((copied.relative_to(out_dir).as_posix(), summary))
    return out
