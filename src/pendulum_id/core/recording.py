"""The one small data object for a recording: samples, sample rate and metadata."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pendulum_id.core.errors import InputError


@dataclass
class Recording:
    """Tangential and normal specific force of a swinging arm, sampled in time.

    Parameters
    ----------
    t : ndarray
        Sample times (s), strictly increasing.
    a_t : ndarray
        Tangential specific force (m/s^2), positive towards increasing phi.
    a_n : ndarray
        Normal specific force (m/s^2), positive along the arm towards the pivot
        (+g at rest).
    sample_rate : float
        Nominal sample rate (Hz).
    meta : dict
        Free metadata: ``source`` (file name), ``format``, what cleaning found, ...
    """

    t: np.ndarray
    a_t: np.ndarray
    a_n: np.ndarray
    sample_rate: float
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, dtype=float)
        self.a_t = np.asarray(self.a_t, dtype=float)
        self.a_n = np.asarray(self.a_n, dtype=float)
        if not (self.t.ndim == self.a_t.ndim == self.a_n.ndim == 1):
            raise InputError("recording arrays t, a_t, a_n must be one-dimensional")
        if not (len(self.t) == len(self.a_t) == len(self.a_n)):
            raise InputError(
                f"recording arrays differ in length: t {len(self.t)}, "
                f"a_t {len(self.a_t)}, a_n {len(self.a_n)}"
            )

    def __len__(self) -> int:
        return len(self.t)

    @property
    def duration(self) -> float:
        """Time from the first to the last sample (s)."""
        return float(self.t[-1] - self.t[0]) if len(self.t) > 1 else 0.0

    def slice(self, start: int, stop: int) -> "Recording":
        """Samples ``start:stop`` as a new Recording sharing the metadata."""
        return Recording(self.t[start:stop], self.a_t[start:stop], self.a_n[start:stop],
                         self.sample_rate, dict(self.meta))

    def __repr__(self) -> str:
        src = self.meta.get("source", "?")
        return (f"Recording({len(self)} samples, {self.sample_rate:.3f} Hz, "
                f"{self.duration:.2f} s, source={src!r})")


class StepMedian:
    """np.median of a recording's time steps, given block by block in bounded memory: the
    distinct steps are counted (a logger's stamps take few), or, past :attr:`max_values`
    distinct ones (jittered stamps), the steps are kept."""

    max_values = 100_000

    def __init__(self) -> None:
        self._counts: dict[float, int] | None = {}
        self._kept: list[np.ndarray] = []

    def add(self, steps: np.ndarray) -> None:
        """Count the steps of one block (in any order)."""
        if self._counts is None:
            self._kept.append(np.asarray(steps, dtype=float))
            return
        values, counts = np.unique(steps, return_counts=True)
        for x, k in zip(values.tolist(), counts.tolist()):
            self._counts[x] = self._counts.get(x, 0) + k
        if len(self._counts) > self.max_values:
            self._kept = [np.repeat(np.array(list(self._counts)), list(self._counts.values()))]
            self._counts = None

    def value(self) -> float:
        """The median of every step added (nan if none), as ``np.median`` gives it."""
        if self._counts is None:
            return float(np.median(np.concatenate(self._kept)))
        if not self._counts:
            return math.nan
        values = np.array(sorted(self._counts))
        ends = np.cumsum([self._counts[x] for x in values.tolist()])
        n = int(ends[-1])
        lo = values[int(np.searchsorted(ends, (n - 1) // 2, side="right"))]
        hi = values[int(np.searchsorted(ends, n // 2, side="right"))]
        return float(np.mean(np.array([lo, hi])))


def median_step(t: np.ndarray, block: int = 1 << 20) -> float:
    """``np.median(np.diff(t))`` without the memory of the whole difference (see
    :class:`StepMedian`)."""
    m = StepMedian()
    for i in range(0, max(len(t) - 1, 0), block):
        m.add(np.diff(t[i:i + block + 1]))
    return m.value()
