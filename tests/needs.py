"""What a test needs beyond the package: a skip saying what is missing, a failure under CI.

Locally a test whose data, program or dev dependency is absent is skipped with the reason. With
``VFRIEND_CI=1`` (set by ``.ci/run``) the same absence fails the test, naming what is missing,
so CI cannot be green without the tests that matter.
"""

from __future__ import annotations

import importlib
import os
import shutil
from types import ModuleType
from typing import NoReturn

import pytest

#: True under CI (``VFRIEND_CI=1``): whatever a test needs must be there.
CI = os.environ.get("VFRIEND_CI") == "1"


def missing(what: str) -> NoReturn:
    """Skip the calling test (or, called while a module is collected, its module) because ``what`` is
    missing; under ``VFRIEND_CI=1`` fail it instead."""
    if CI:
        pytest.fail(f"VFRIEND_CI=1 and this test needs {what}, which is missing", pytrace=False)
    pytest.skip(f"needs {what}", allow_module_level=True)


def dev_module(name: str) -> ModuleType:
    """Import ``name``, a development dependency (the ``dev`` extra), or report it :func:`missing`."""
    try:
        return importlib.import_module(name)
    except ImportError:
        missing(f"the dev dependency {name} (pip install -e '.[dev]')")


def program(name: str, install: str) -> str:
    """Path of the program ``name`` on ``PATH``, or report it :func:`missing` (``install``: how to get it)."""
    path = shutil.which(name)
    if path is None:
        missing(f"the program {name} ({install})")
    return path
