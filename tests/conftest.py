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
