"""The one error type for bad input files and bad parameters.

Every reader and loader raises :class:`InputError` naming the file (or field), the line where
known, and what was expected, so that a CLI or API can report it without a traceback.
"""

from __future__ import annotations

from os import PathLike


class InputError(ValueError):
    """Bad input: a malformed, truncated or unsupported file, or an invalid parameter.

    Parameters
    ----------
    source : the file path or the name of the field that is wrong.
    problem : what is wrong and what was expected, as a sentence fragment.
    line : 1-based line number in ``source`` where the problem was found, if known.
    """

    def __init__(self, source: str | PathLike[str], problem: str, line: int | None = None):
        self.source = str(source)
        self.problem = problem
        self.line = line
        where = self.source if line is None else f"{self.source}, line {line}"
        super().__init__(f"{where}: {problem}")
