"""Test fixtures shared by all test modules."""

from __future__ import annotations

from pathlib import Path

import pytest

from antcar.paths import data_kit

# The bus fixtures (`router`, `spawn_service`, `secure_router`) for every test module.
pytest_plugins = ["helpers_bus", "helpers_secure"]


@pytest.fixture(scope="session")
def kit() -> Path:
    """The provided data kit (../shared/data). Missing data fails the test, it never skips."""
    path = data_kit()
    if not path.is_dir():
        pytest.fail(f"data kit not found at {path}; tests read real data from there")
    return path
