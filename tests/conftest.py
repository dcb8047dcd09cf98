"""Shared test fixtures. Real data lives in ../shared beside the checkout; tests that need it skip without it."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]  # the checkout (tests/ mirror its packages: tests/hands/robot/...)
TEST_DATA = Path(__file__).resolve().parent / "data"  # small files the tests ship
SHARED = Path(os.environ.get("RETARGET_SHARED", Path(__file__).resolve().parents[2] / "shared"))


def shared_path(*parts: str) -> Path:
    """Path inside ../shared; skips the calling test with a clear reason when it is absent."""
    p = SHARED.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"real data not present: {p} (../shared is beside the checkout in CI; users' clones lack it)")
    return p


@pytest.fixture
def shared_dir() -> Path:
    return shared_path()
