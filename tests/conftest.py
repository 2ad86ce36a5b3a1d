"""Shared fixtures: the real public data folder (skipped when absent), temp run dirs."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _shared_data_dir() -> Path | None:
    env = os.environ.get("FUSION_SHARED_DATA")
    candidates = [Path(env)] if env else []
    candidates.append(REPO.parent / "shared" / "data")
    for c in candidates:
        if c.is_dir():
            return c
    return None


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """``../shared/data`` (or $FUSION_SHARED_DATA); skips the test when it is absent."""
    d = _shared_data_dir()
    if d is None:
        pytest.skip("../shared/data is not present")
    return d
