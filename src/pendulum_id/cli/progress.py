"""A one-line progress bar on a terminal, for the commands whose work takes long.

It draws on stderr (or the stream given) only when that stream is a terminal, never more than
ten times a second, and nothing at all on a pipe or a file, so a log or a script reading the
output sees exactly what it saw without it. The analysis reports its progress through a plain
callback (:mod:`pendulum_id.core.progress`); :meth:`ProgressBar.follow` is one.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from typing import TextIO

__all__ = ["ProgressBar"]

#: Characters of the bar itself.
BAR_WIDTH = 30


def _is_terminal(stream: TextIO) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, OSError, ValueError):
        return False


def _columns(stream: TextIO) -> int:
    """The terminal's width; ``COLUMNS`` or 80 when it does not say (a new pty: 0)."""
    try:
        cols = os.get_terminal_size(stream.fileno()).columns
    except (AttributeError, OSError, ValueError):
        cols = 0
    if cols <= 0:
        try:
            cols = int(os.environ.get("COLUMNS", ""))
        except ValueError:
            cols = 80
    return cols if cols > 0 else 80


class ProgressBar:
    """A progress bar on one terminal line, redrawn in place.

    Parameters
    ----------
    total : float
        The amount of work (any unit); ``update(total)`` is done.
    label : str
        What is being done, shown before the bar.
    stream : file-like, optional
        Where to draw; default ``sys.stderr``.
    enabled : bool, optional
        None (the default): only when ``stream`` is a terminal. False: never. True: always
        (still nothing on a stream that is not a terminal).
    delay : float
        Seconds to wait before the first draw: work that ends sooner shows no bar at all.
    interval : float
        The least time between two redraws (s).
    clock : callable
        The time source (s), ``time.monotonic``; a test may pass its own.

    Examples
    --------
    >>> with ProgressBar(100, "analyze rec.csv") as bar:     # doctest: +SKIP
    ...     for i in range(100):
    ...         bar.advance(1)
    """

    def __init__(self, total: float, label: str, *, stream: TextIO | None = None,
                 enabled: bool | None = None, delay: float = 0.0, interval: float = 0.1,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not total > 0:
            raise ValueError(f"total must be a positive amount of work, got {total!r}")
        self.total = float(total)
        self.label = label
        self.stream = sys.stderr if stream is None else stream
        terminal = _is_terminal(self.stream)
        self.enabled = terminal if enabled is None else (bool(enabled) and terminal)
        self.delay = delay
        self.interval = interval
        self._clock = clock
        self._start = clock()
        self._last_draw: float | None = None
        self._width = 0                     # characters of the line on the terminal
        self.done = 0.0
        self.closed = False

    # -- reporting -------------------------------------------------------------------------
    def update(self, done: float) -> None:
        """Set the work done so far (absolute, clipped to 0 ... total) and redraw if due."""
        self.done = min(max(float(done), 0.0), self.total)
        self._draw_if_due()

    def advance(self, n: float = 1.0) -> None:
        """Add ``n`` to the work done."""
        self.update(self.done + n)

    def follow(self, done: float, total: float) -> None:
        """A progress callback (``progress(done, total)``): ``done / total`` of this bar."""
        self.update(self.total * (done / total if total > 0 else 1.0))

    def close(self) -> None:
        """End the bar: a finished bar stays as its last line (at 100 %), an unfinished one is
        cleared; nothing if it was never drawn. A second call does nothing."""
        if self.closed:
            return
        self.closed = True
        if not self.enabled:
            return
        if self.done >= self.total and (self._last_draw is not None
                                        or self._clock() - self._start >= self.delay):
            self._write("\r" + self._line() + "\n")
        elif self._last_draw is not None:
            self._write("\r" + " " * self._width + "\r")

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- drawing ---------------------------------------------------------------------------
    def _draw_if_due(self) -> None:
        if not self.enabled or self.closed:
            return
        now = self._clock()
        if now - self._start < self.delay:
            return
        if self._last_draw is not None and now - self._last_draw < self.interval:
            return
        self._last_draw = now
        self._write("\r" + self._line())

    def _line(self) -> str:
        frac = self.done / self.total
        filled = int(round(frac * BAR_WIDTH))
        secs = int(self._clock() - self._start)
        tail = f" {frac * 100:3.0f}% |{'#' * filled}{'.' * (BAR_WIDTH - filled)}| " \
               f"{secs // 60}:{secs % 60:02d}"
        room = max(_columns(self.stream) - 1 - len(tail), 8)
        label = self.label if len(self.label) <= room else self.label[:room - 3] + "..."
        line = label + tail
        pad = max(self._width - len(line), 0)   # a shorter line covers the longer one
        self._width = max(self._width, len(line))
        return line + " " * pad

    def _write(self, text: str) -> None:
        try:
            self.stream.write(text)
            self.stream.flush()
        except (OSError, ValueError):       # the terminal went away: draw no more
            self.enabled = False


#: A command shows its bar only once its work has taken this long (s).
SHOW_AFTER = 1.0


def command_bar(args: object, label: str) -> ProgressBar:
    """The bar of a command: on stderr when it is a terminal, after :data:`SHOW_AFTER`
    seconds, never with ``-q`` (``args.quiet``)."""
    return ProgressBar(1.0, label, enabled=False if getattr(args, "quiet", False) else None,
                       delay=SHOW_AFTER)
