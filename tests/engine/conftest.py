from __future__ import annotations

import pytest


@pytest.fixture
def counts():
    """The toy pipeline's execution counter, cleared."""
    from tests.engine.toy_pipeline import COUNTS

    COUNTS.clear()
    return COUNTS
