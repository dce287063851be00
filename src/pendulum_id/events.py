"""Event detection on the decimated stream: release, turning points, bottom passages, stop.

Every detector takes one sample at a time (they run at about 50 Hz after decimation) and keeps
its state explicitly, so a stream split into any blocks gives the same events.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from . import physics


@dataclass(frozen=True)
class Extremum:
    """A confirmed local extreme of a_n: ``kind`` is "min" (turning point) or "max" (bottom)."""

    kind: str
    t: float
    a_n: float
    a_t: float


class ExtremumDetector:
    """Local minima and maxima of a_n with an adaptive hysteresis.

    A minimum is confirmed once a_n has risen ``h`` above it, a maximum once it has fallen
    ``h`` below it; ``h = max(h_min, fraction * last swing range)``. The lowest sample of a noisy
    dip wins, so noise does not make several minima of one turning point.
    """

    def __init__(self, h_min: float = 0.05, fraction: float = 0.25) -> None:
        self.h_min = h_min
        self.fraction = fraction
        self._dir = 0                       # +1 rising (seeking a max), -1 falling, 0 unknown
        self._ext: tuple[float, float, float] | None = None   # (t, a_n, a_t) of the extreme
        self._first: tuple[float, float, float] | None = None
        self._last_min: float | None = None
        self._last_max: float | None = None

    def reset(self, t: float, a_n: float, a_t: float, direction: int) -> None:
        """Start afresh at a sample, with a known direction (+1 rising, -1 falling, 0 unknown)."""
        self._dir = direction
        self._ext = (t, a_n, a_t)

        self._first = (t, a_n, a_t)
        self._last_min = self._last_max = None

    @property
    def hysteresis(self) -> float:
        if self._last_min is None or self._last_max is None:
            return self.h_min
        return max(self.h_min, self.fraction * (self._last_max - self._last_min))

    def update(self, t: float, a_n: float, a_t: float) -> Extremum | None:
        """Feed one sample; returns an extreme when one is confirmed by this sample."""
        if self._ext is None:
            self.reset(t, a_n, a_t, 0)
            return None
        h = self.hysteresis
        et, ev, ea = self._ext
        if self._dir == 0:                  # direction not known yet: wait for a clear move
            ft, fv, fa = self._first
            if a_n > fv + h:
                self._dir, self._ext = 1, (t, a_n, a_t)
            elif a_n < fv - h:
                self._dir, self._ext = -1, (t, a_n, a_t)
            return None
        if self._dir < 0:
            if a_n < ev:
                self._ext = (t, a_n, a_t)
            elif a_n > ev + h:
                self._dir, self._ext, self._last_min = 1, (t, a_n, a_t), ev
                return Extremum("min", et, ev, ea)
        else:
            if a_n > ev:
                self._ext = (t, a_n, a_t)
            elif a_n < ev - h:
                self._dir, self._ext, self._last_max = -1, (t, a_n, a_t), ev
                return Extremum("max", et, ev, ea)
        return None


@dataclass(frozen=True)
class Release:
    """The arm was held still, then let go at ``t``; ``static_angle`` by eq. 1 (rad)."""

    t: float
    static_angle: float
    rest_start: float


class ReleaseDetector:
    """Held still, then let go.

    At rest both channels stay within ``tolerance`` of their mean over ``window`` seconds.
    The release is the first sample after a rest that leaves that band. If no rest is seen
    within ``patience`` seconds of the start, the recording starts in motion (``gave_up``).
    """

    def __init__(self, window: float = 0.5, tolerance: float = 0.3,
                 patience: float = 1.0) -> None:
        self.window = window
        self.tolerance = tolerance
        self.patience = patience
        self._buf: deque[tuple[float, float, float]] = deque()
        self._t0: float | None = None
        self._rest_sum = None               # (n, sum a_t, sum a_n, t of rest start)
        self.gave_up = False

    def update(self, t: float, a_t: float, a_n: float) -> Release | None:
        """Feed one sample; returns the release when this sample is the first one after it."""
        if self._t0 is None:
            self._t0 = t
        if self._rest_sum is not None:
            n, st, sn, t_rest = self._rest_sum
            mt, mn = st / n, sn / n
            if abs(a_t - mt) > self.tolerance or abs(a_n - mn) > self.tolerance:
                return Release(t, float(physics.static_angle(mt, mn)), t_rest)  # eq. 1
            self._rest_sum = (n + 1, st + a_t, sn + a_n, t_rest)
            return None
        self._buf.append((t, a_t, a_n))
        while self._buf[0][0] < t - self.window:
            self._buf.popleft()
        if len(self._buf) >= 5 and t - self._buf[0][0] >= 0.8 * self.window:
            arr = np.array(self._buf)
            mean = arr[:, 1:].mean(axis=0)
            if (np.abs(arr[:, 1:] - mean).max(axis=0) <= self.tolerance).all():
                self._rest_sum = (len(arr), float(arr[:, 1].sum()), float(arr[:, 2].sum()),
                                  float(arr[0, 0]))
                self._buf.clear()
                return None
        if t - self._t0 > self.patience:
            self.gave_up = True
        return None


def robust_noise(x: np.ndarray) -> float:
    """White-noise standard deviation from the median absolute second difference.

    For white noise of std s, the second difference has std s*sqrt(6); a slow signal barely
    contributes to it.
    """
    if len(x) < 5:
        return math.inf
    d2 = np.diff(x, 2)
    return float(np.median(np.abs(d2)) / 0.6744897501960817 / math.sqrt(6.0))


@dataclass(frozen=True)
class Stop:
    """The swing came to rest at ``t``; ``angle`` is the resting angle by eq. 1 (rad)."""

    t: float
    angle: float


class StopDetector:
    """The swing has stopped when, over a window of one period (at least ``min_window`` s),
    neither channel varies more than ``factor`` times its white-noise level (at least
    ``noise_floor``, m/s^2, so quantised data still stop): what is left of the oscillation is
    no longer told from noise. Checked every ``every``-th sample.
    """

    def __init__(self, min_window: float = 1.0, factor: float = 1.5, every: int = 5,
                 noise_floor: float = 0.005) -> None:
        self.min_window = min_window
        self.noise_floor = noise_floor
        self.factor = factor
        self.every = every
        self._buf: deque[tuple[float, float, float]] = deque()
        self._count = 0

    def update(self, t: float, a_t: float, a_n: float, period: float | None) -> Stop | None:
        """Feed one sample (and the current period estimate, if any)."""
        window = max(self.min_window, period or 0.0)
        self._buf.append((t, a_t, a_n))
        while self._buf[0][0] < t - window:
            self._buf.popleft()
        self._count += 1
        if self._count % self.every or t - self._buf[0][0] < window * 0.96:
            return None
        arr = np.array(self._buf)
        for col in (1, 2):
            x = arr[:, col]
            if np.std(x) > self.factor * max(robust_noise(x), self.noise_floor):
                return None
        return Stop(float(arr[0, 0]),
                    float(physics.static_angle(arr[:, 1].mean(), arr[:, 2].mean())))  # eq. 1
