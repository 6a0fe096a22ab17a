"""Shared fixtures: where the real data lives, and a skip with a clear reason when it is absent."""

from __future__ import annotations

import os
from pathlib import Path

# As the vfriend command does (service/cli.py): single-threaded BLAS under the threaded pipeline.
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import pytest

REPO = Path(__file__).resolve().parents[1]
#: The real data: ``../shared/data`` beside the checkout (present for every developer session and CI).
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Path to ``../shared/data``; tests that need it are skipped, saying so, when it is missing."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"needs the real data folder {SHARED_DATA} (../shared/data beside the checkout)")
    return SHARED_DATA
