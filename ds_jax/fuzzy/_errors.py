"""Errors raised by the fuzzy core."""

from __future__ import annotations

MAX_TOKEN_SHOWN = 60  # characters of the offending token quoted in the message


class FllError(ValueError):
    """A syntax or semantic error in an FLL engine description or Function formula.

    The message quotes at most ``MAX_TOKEN_SHOWN`` characters of the token (a longer one
    is cut and marked with ``...``), so a huge or binary line never floods a terminal;
    ``token`` keeps it whole.

    Attributes:
        line: 1-based line number in the FLL text (None when not applicable).
        token: the offending token (None when not applicable).
    """

    def __init__(self, message: str, line: int | None = None, token: str | None = None):
        where = ""
        if line is not None:
            where += f"line {line}"
        if token is not None:
            shown = token if len(token) <= MAX_TOKEN_SHOWN else token[:MAX_TOKEN_SHOWN] + "..."
            where += (", " if where else "") + f"token {shown!r}"
        super().__init__(f"{message} ({where})" if where else message)
        self.base = message
        self.line = line
        self.token = token
