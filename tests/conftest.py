"""Shared fixtures: seeded rng, real-data access, hypothesis profiles, marker auto-skips."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci", derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile("dev", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("ci" if os.environ.get("CI") else "dev")

REPO = Path(__file__).resolve().parent.parent
REALDATA = REPO.parent / "shared" / "realdata"


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


class RealData:
    """Access to ../shared/realdata and its ground truth."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.truth: dict[str, Any] = json.loads((root / "ground_truth.json").read_text())

    def path(self, rel: str) -> Path:
        p = self.root / rel
        if not p.exists():
            pytest.skip(f"{p} is absent")
        return p

    def gt(self, rel: str) -> dict[str, Any]:
        entry: dict[str, Any] = self.truth[rel]
        return entry


@pytest.fixture(scope="session")
def realdata() -> RealData:
    if not (REALDATA / "ground_truth.json").exists():
        pytest.skip(f"real recordings not available: {REALDATA} is absent")
    return RealData(REALDATA)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    try:
        import torch

        has_cuda = bool(torch.cuda.is_available())
    except ImportError:  # pragma: no cover
        has_cuda = False
    try:
        import ray  # noqa: F401

        has_ray = True
    except ImportError:
        has_ray = False
    for item in items:
        if "gpu" in item.keywords and not has_cuda:
            item.add_marker(pytest.mark.skip(reason="needs CUDA"))
        if "distributed" in item.keywords and not has_ray:
            item.add_marker(pytest.mark.skip(reason="needs the 'distributed' extra (ray)"))
        if "realdata" in item.keywords and not REALDATA.exists():
            item.add_marker(pytest.mark.skip(reason=f"{REALDATA} is absent"))


@pytest.fixture
def cli(capsys: pytest.CaptureFixture[str]) -> Any:
    """Run ``nrtool`` in-process: ``cli("inspect", path)`` or ``cli([...])`` → (code, out, err).

    typer exits through SystemExit on success too, and ``main()`` exits 1 on an NrtoolError;
    the exit code is returned instead, with the captured stdout and stderr.
    """
    from nrtool.cli import main

    def run(*args: Any) -> tuple[int, str, str]:
        argv = [str(a) for a in (args[0] if len(args) == 1 and isinstance(args[0], list) else args)]
        code = 0
        try:
            main(argv)
        except SystemExit as ex:
            code = int(ex.code or 0)
        cap = capsys.readouterr()
        return code, cap.out, cap.err

    return run
