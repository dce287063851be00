"""The few exception classes pendulum-id raises.

All subclass :class:`ValueError` (or :class:`TypeError`) so callers that do not care about the
distinction can catch the built-in.
"""

from __future__ import annotations


class PendulumIdError(ValueError):
    """Base class of every error pendulum-id raises on bad input or data."""


class InputError(PendulumIdError):
    """A recording, calibration or truth file cannot be read: missing, empty, malformed.

    The message names the file and, where it applies, the line and the field.
    """


class NoSwingError(PendulumIdError):
    """The data hold no swing that can be analysed (too short, at rest, no turning points)."""


class ParameterError(PendulumIdError):
    """An option or parameter has a value outside what it allows."""


#: the longest error line pendulum-id prints (the CLI's error line, a batch table's message)
MAX_MESSAGE = 300


def one_line(text: str, limit: int = MAX_MESSAGE) -> str:
    """``text`` on one line, cut to ``limit`` characters."""
    text = " ".join(text.split())
    return text if len(text) <= limit else text[:limit - 3] + "..."
