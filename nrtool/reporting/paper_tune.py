"""``nrtool tune`` studies found under the paper report's inputs, for its "Automated tuning" part.

A study directory holds ``tune.json`` (recipe, study name), ``validation.json`` (the validation
table and the selected candidate) and ``tune.html`` (the study's own page). The paper report
lists each study it finds with what was selected on validation, next to the base set, and links
its page; it never opens the study database.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from nrtool.reporting.paper_sources import read_json_object

__all__ = ["find_tune_studies", "tune_links"]

#: validation figures carried into the report (per candidate and for the base set)
_FIGURES = ("S", "T", "l_Y", "acc", "n")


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


def tune_links(studies: list[dict[str, Any]], out_dir: Path) -> list[tuple[str, str]]:
    """``(href relative to out_dir, one-line summary)`` per study with a page."""
    out: list[tuple[str, str]] = []
    for s in studies:
        if s["page"] is None:
            continue
        sel, base = s["selected"] or {}, s["base"]
        summary = (
            f"{s['recipe']} ({s['study']}): {s['n_candidates']} candidates; selected "
            f"#{sel.get('number')} on {s['selected_on']}: S {sel.get('S')}, T {sel.get('T')} s "
            f"(base set: S {base.get('S')}, T {base.get('T')} s)"
        )
        out.append((os.path.relpath(s["page"], out_dir), summary))
    return out
