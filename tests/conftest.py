"""Shared test fixtures. Real data lives in ../shared beside the checkout; tests that need it skip without it."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

# One BLAS thread per process: the suite runs two pytest workers on two cores, and the dataset tests' builds start
# worker processes of their own. OpenBLAS's default (a thread per core, spinning while it waits) then oversubscribes
# the cores with threads that burn CPU on the small matrices the library multiplies (22x22 normal equations): the
# DexMV re-seat refinement took 34 s wall and 37 s CPU with two threads, 29 s and 27 s with one, on a loaded
# machine. Set before NumPy loads (subprocesses and xdist workers inherit it); a value given outside is kept.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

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


# A test marked slow counts as this many quick ones when files are ordered for the workers; one that takes far
# longer than its peers says how many with ``@pytest.mark.slow(weight=N)``.
SLOW_WEIGHT = 25


def _weight(item) -> int:
    slow = item.get_closest_marker("slow")
    return 1 if slow is None else int(slow.kwargs.get("weight", SLOW_WEIGHT))


def pytest_collection_modifyitems(session, config, items):
    """Heaviest files first. ``./dev test`` hands whole files to two workers (``--dist loadfile``) in collection
    order, one at a time as each worker frees up; a long file started last keeps one core busy alone for minutes.
    The weight of a file is its number of tests, a slow-marked test counting SLOW_WEIGHT (or its marker's
    ``weight``)."""
    weight: dict[Path, int] = {}
    for it in items:
        weight[it.path] = weight.get(it.path, 0) + _weight(it)
    items.sort(key=lambda it: -weight[it.path])  # stable: a file's tests keep their order
