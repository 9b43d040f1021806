"""Shared fixtures."""

from __future__ import annotations

import pytest

from somik.config import SomikConfig


@pytest.fixture
def config() -> SomikConfig:
    """The default configuration (the paper's scenario)."""
    return SomikConfig()
