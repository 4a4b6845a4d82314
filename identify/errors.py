"""Errors raised on bad input data: each names the file, the column and the problem."""

from __future__ import annotations


class DataError(ValueError):
    """Bad input data.

    ``source`` is the file (or run) that holds the data, ``column`` the column concerned (None when the
    problem is not tied to a column), ``problem`` a short human-readable statement with the limit.
    """

    def __init__(self, source: str, column: str | None, problem: str) -> None:
        self.source = str(source)
        self.column = column
        # one line (a library's multi-line message included), so that the CLI prints one error line
        self.problem = " ".join(line.strip() for line in str(problem).splitlines() if line.strip())
        where = f"{self.source}" + (f", column '{column}'" if column else "")
        super().__init__(f"{where}: {self.problem}")


class ModelFileError(ValueError):
    """A controller-model JSON file that cannot be read (wrong schema, missing field)."""
