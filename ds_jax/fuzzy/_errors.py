"""Errors raised by the fuzzy core."""

from __future__ import annotations


class FllError(ValueError):
    """A syntax or semantic error in an FLL engine description or Function formula.

    Attributes:
        line: 1-based line number in the FLL text (None when not applicable).
        token: the offending token (None when not applicable).
    """

    def __init__(self, message: str, line: int | None = None, token: str | None = None):
        where = ""
        if line is not None:
            where += f"line {line}"
        if token is not None:
            where += (", " if where else "") + f"token {token!r}"
        super().__init__(f"{message} ({where})" if where else message)
        self.base = message
        self.line = line
        self.token = token
