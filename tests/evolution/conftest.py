"""Fixtures for the evolution tests (helpers live in `support.py`)."""

from __future__ import annotations

import pytest

from tests.evolution.support import CountingEvaluator, PoolDesign, make_pool


@pytest.fixture(scope="session")
def pool(grammar) -> list[PoolDesign]:
    return make_pool(grammar)


@pytest.fixture
def evaluator() -> CountingEvaluator:
    return CountingEvaluator()
