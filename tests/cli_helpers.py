"""Helpers of the tests that run ``vfriend`` commands through :func:`service.cli.main`."""

from __future__ import annotations

import json


def json_line(capsys) -> dict:
    """The one line a command printed, parsed as JSON (fails unless exactly one line came out)."""
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1, out
    return json.loads(out[0])
