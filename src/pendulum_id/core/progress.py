"""Progress of long work as a plain callback, so the methods and the simulator can report it
without knowing who shows it (the CLI draws a bar from it; nothing here draws anything).

A progress callback is called as ``progress(done, total)`` with ``0 <= done <= total``;
``None`` means nobody is listening. :func:`span` maps a stage of a larger piece of work onto
its share of the whole.
"""

from __future__ import annotations

from collections.abc import Callable

__all__ = ["Progress", "report", "span"]

#: ``progress(done, total)``: how much of the work is done (any unit, ``done <= total``)
Progress = Callable[[float, float], None]


def report(progress: Progress | None, done: float, total: float = 1.0) -> None:
    """Call ``progress(done, total)`` unless ``progress`` is None."""
    if progress is not None:
        progress(done, total)


def span(progress: Progress | None, lo: float, hi: float) -> Progress | None:
    """A callback that reports a stage as the part ``lo`` to ``hi`` (fractions of 1) of the
    work ``progress`` follows; None when ``progress`` is None.

    Parameters
    ----------
    progress : callable or None
        The callback of the whole work, called with ``(fraction, 1.0)``.
    lo, hi : float
        The stage's share of the whole, ``0 <= lo <= hi <= 1``.

    Returns
    -------
    callable or None
        ``stage(done, total)``; ``done / total`` is clipped to [0, 1].

    Examples
    --------
    >>> seen = []
    >>> stage = span(lambda d, t: seen.append(d / t), 0.5, 1.0)
    >>> stage(1, 4)
    >>> seen
    [0.625]
    """
    if progress is None:
        return None
    if not 0.0 <= lo <= hi <= 1.0:
        raise ValueError(f"a stage spans 0 <= lo <= hi <= 1, got {lo:g} to {hi:g}")

    def stage(done: float, total: float) -> None:
        frac = min(max(done / total, 0.0), 1.0) if total > 0 else 1.0
        progress(lo + (hi - lo) * frac, 1.0)
    return stage
