"""Numbers from the whitespace-separated lines of text motion files (BVH, two-person text)."""

from __future__ import annotations

import math

from ..errors import InputError


def parse_floats(path, tokens: list[str], line: int, what: str | None = None) -> list[float]:
    """``tokens`` as finite floats; :class:`InputError` naming the file, line and bad token otherwise."""
    where = f" in {what}" if what else ""
    values = []
    for token in tokens:
        try:
            value = float(token)
        except ValueError:
            raise InputError(path, f"bad number {token!r}{where}", line=line) from None
        if not math.isfinite(value):
            raise InputError(path, f"non-finite number{where}", line=line)
        values.append(value)
    return values
