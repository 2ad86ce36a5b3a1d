"""Fixtures: the golden pair with and without noise (see golden.py)."""

from __future__ import annotations

import pytest
from golden import GoldenPair, make_pair


@pytest.fixture(scope="session")
def golden_exact() -> GoldenPair:
    return make_pair(0.0)


@pytest.fixture(scope="session")
def golden_noisy() -> GoldenPair:
    return make_pair(0.003, seed=1)
