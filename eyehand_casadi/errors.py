"""The user's mistakes and how they are shown: `ConfigError` (one line, exit code 2) and the
short, one-line renderings of a user's value (`show`) or of a parser's complaint (`clip`) that
its messages quote.  The lowest floor: the config, the run directory and the CLI import it."""
from __future__ import annotations

import reprlib


class ConfigError(ValueError):
    """A mistake in the user's configuration: shown as one line, exit code 2."""


def show(value) -> str:
    """A short, one-line repr of a user's value for an error message (whatever its size or depth)."""
    short = reprlib.Repr()
    short.maxstring = short.maxother = 60
    short.maxlist, short.maxlevel = 6, 3
    try:
        text = short.repr(value)
    except (ValueError, RecursionError):  # an int with more digits than Python prints
        text = f"<{type(value).__name__} too large to print>"
    return text.encode("unicode_escape").decode("ascii") if not text.isprintable() else text


def clip(text: str, n: int = 80) -> str:
    """A message's prose (e.g. a parser's complaint) cut to n characters, on one line."""
    text = show(str(text))[1:-1] if not str(text).isprintable() else str(text)
    return text if len(text) <= n else text[: n - 3] + "..."
