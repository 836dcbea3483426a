"""Shared test settings: where the shared fixtures are, and the `slow` marker.

The fixtures (`../shared/fixtures` beside the checkout, or `PIFHANDS_FIXTURES`) are optional:
tests that need them skip when they are absent. Tests marked `slow` are left out of the default
run (`pyproject.toml` deselects them); `python -m pytest -m slow` runs them.
"""
from __future__ import annotations

from pathlib import Path

import pytest

from tests.helpers import FIXTURES


@pytest.fixture
def fixtures_dir() -> Path:
    """The fixtures folder; skips the test when it is absent."""
    if not FIXTURES.is_dir():
        pytest.skip("shared fixtures not present")
    return FIXTURES


@pytest.fixture(autouse=True)
def _fresh_model_names():
    """Each test starts as a fresh process would: no user keypoint model registered by name."""
    from pifhands import skeletons

    skeletons.forget()
    yield
    skeletons.forget()
