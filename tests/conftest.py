"""Shared test fixtures: one torch thread for the whole session, and the optional ``../shared`` data next to
the repository. Shared helper functions live in ``_helpers.py`` (not collected)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from _helpers import one_thread

REPO = Path(__file__).resolve().parents[1]
SHARED = (REPO / ".." / "shared").resolve()
ACRONYM_DIR = SHARED / "external" / "acronym"


@pytest.fixture(scope="session", autouse=True)
def _one_torch_thread() -> Iterator[None]:
    """One torch intra-op thread for every test and fixture (the old count is restored at the end): on the
    shared 2-core machine two OpenMP threads wait on each other and the tiny networks run up to 5x slower.
    Subprocesses do not inherit it: pass ``OMP_NUM_THREADS=1`` in their environment."""
    with one_thread():
        yield


@pytest.fixture(scope="session")
def acronym_dir() -> Path:
    """The real ACRONYM examples folder; skips the test when ``../shared`` is absent."""
    if not (ACRONYM_DIR / "examples").is_dir():
        pytest.skip("../shared/external/acronym is not available")
    return ACRONYM_DIR
