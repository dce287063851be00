"""A one-line progress bar on a terminal (a minimal stand-in; the full version replaces it).

``ProgressBar(total, label)`` is a context manager; ``update(done)`` sets the amount done,
``advance(n)`` adds to it, ``close()`` ends the line. With ``enabled=None`` it draws only when
``stream`` is a terminal, so a redirected output holds no bar.
"""

from __future__ import annotations

import sys
from typing import IO

__all__ = ["ProgressBar"]


class ProgressBar:
    """A progress bar of ``total`` units on ``stream`` (default: stderr).

    Parameters
    ----------
    total : float
        The amount of work (e.g. recordings, seconds of data).
    label : str
        Printed before the bar.
    stream : file, optional
        Where to draw (default: ``sys.stderr``).
    enabled : bool or None
        Draw or not; None: only when ``stream`` is a terminal.
    """

    WIDTH = 30

    def __init__(self, total: float, label: str, *, stream: IO[str] | None = None,
                 enabled: bool | None = None) -> None:
        self.total = float(total)
        self.label = label
        self.stream = sys.stderr if stream is None else stream
        if enabled is None:
            enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self.enabled = enabled
        self.done = 0.0
        self._open = False

    def update(self, done: float) -> None:
        """Set the amount done (absolute) and redraw."""
        self.done = min(max(float(done), 0.0), self.total) if self.total > 0 else 0.0
        if self.enabled:
            frac = self.done / self.total if self.total > 0 else 1.0
            n = int(round(frac * self.WIDTH))
            self.stream.write(f"\r{self.label} [{'#' * n}{'.' * (self.WIDTH - n)}] "
                              f"{self.done:g}/{self.total:g}")
            self.stream.flush()
            self._open = True

    def advance(self, n: float = 1) -> None:
        """Add ``n`` to the amount done and redraw."""
        self.update(self.done + n)

    def close(self) -> None:
        """End the bar's line (once)."""
        if self.enabled and self._open:
            self.stream.write("\n")
            self.stream.flush()
        self._open = False

    def __enter__(self) -> "ProgressBar":
        self.update(self.done)
        return self

    def __exit__(self, *exc) -> None:
        self.close()
