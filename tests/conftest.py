"""Shared fixtures: where the real data lives, and how its absence is handled.

Tests that need ../shared/data (or $FACADEX_DATA) use the ``shared_data`` fixture. They
skip with a clear reason when the folder is absent, except under CI (``CI=true``), where
a missing folder is an error: CI must run them.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _data_dir() -> Path:
    env = os.environ.get("FACADEX_DATA")
    return Path(env) if env else REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    root = _data_dir()
    if not root.is_dir():
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"CI=true but the shared data folder {root} is missing")
        pytest.skip(f"shared data not found at {root} (set FACADEX_DATA to run this test)")
    return root


@pytest.fixture(scope="session")
def shared_root(shared_data) -> Path:
    """The ../shared folder (schemas, reference) beside the data."""
    return shared_data.parent
