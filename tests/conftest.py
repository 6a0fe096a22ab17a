"""Shared fixtures: where the real data lives (a skip with a clear reason when it is absent, a failure
under ``VFRIEND_CI=1``: see ``needs.py``)."""

from __future__ import annotations

import os
from pathlib import Path

# As the vfriend command does (service/cli.py): single-threaded BLAS under the threaded pipeline.
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import pytest
from needs import CI, missing

REPO = Path(__file__).resolve().parents[1]
#: The real data: ``../shared/data`` beside the checkout (present for every developer session and CI).
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Path to ``../shared/data``; tests that need it are skipped, saying so, when it is missing
    (they fail under ``VFRIEND_CI=1``)."""
    if not SHARED_DATA.is_dir():
        missing(f"the real data folder {SHARED_DATA} (../shared/data beside the checkout)")
    return SHARED_DATA


def pytest_sessionfinish(session, exitstatus):
    """Under ``VFRIEND_CI=1`` a run that collected no tests, or skipped any, fails (exit status 1)."""
    if not CI:
        return
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    skipped = len(reporter.stats.get("skipped", [])) if reporter is not None else 0
    if session.testscollected == 0 or skipped:
        if reporter is not None:
            reporter.write_line(f"VFRIEND_CI=1: {session.testscollected} tests collected, {skipped} skipped "
                                "(see the skip reasons above); CI runs every test, so this run fails", red=True)
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
