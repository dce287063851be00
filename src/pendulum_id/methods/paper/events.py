"""Event detection on the decimated stream: release, turning points, bottom passages, stop.

Every detector takes one sample at a time (they run at about 50 Hz after decimation) and keeps
its state explicitly, so a stream split into any blocks gives the same events.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from pendulum_id.core import physics
from pendulum_id.core.records import Release, Stop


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
        """The hysteresis the detector uses now (m/s^2)."""
        if self._last_min is None or self._last_max is None:
            return self.h_min
        return max(self.h_min, self.fraction * (self._last_max - self._last_min))

    def update(self, t: float, a_n: float, a_t: float) -> Extremum | None:
        """Feed one sample; returns an extreme when one is confirmed by this sample."""
        return self.scan(np.array([t]), np.array([a_n]), np.array([a_t]))[1]

    def scan(self, t: np.ndarray, a_n: np.ndarray, a_t: np.ndarray,
             start: int = 0) -> tuple[int, Extremum | None]:
        """Feed samples ``start:`` until one confirms an extreme.

        Returns (index of that sample, the extreme), the state updated through that sample;
        or (len(t), None) when none does. The same as :meth:`update` sample by sample.

        The samples are looked at in windows that double from :data:`SCAN_WINDOW`, the
        extreme so far carried from one to the next, so the work follows the samples up to
        the event, not the rest of the stream.
        """
        n, i = len(t), start
        while i < n:
            if self._ext is None:
                self.reset(float(t[i]), float(a_n[i]), float(a_t[i]), 0)
                i += 1
                continue
            h = self.hysteresis
            if self._dir == 0:              # direction not known yet: wait for a clear move
                fv = self._first[1]
                for a, b in _windows(i, n):
                    seg = a_n[a:b]
                    hit = np.flatnonzero((seg > fv + h) | (seg < fv - h))
                    if len(hit):
                        break
                else:
                    return n, None
                k = a + int(hit[0])
                self._dir = 1 if a_n[k] > fv + h else -1
                self._ext = (float(t[k]), float(a_n[k]), float(a_t[k]))
                i = k + 1
                continue
            return self._scan_extreme(t, a_n, a_t, i, h)
        return n, None

    def _scan_extreme(self, t, a_n, a_t, i: int, h: float) -> tuple[int, Extremum | None]:
        """Direction known: the first sample beyond the extreme so far by ``h`` confirms it."""
        n, falling = len(t), self._dir < 0
        ev = self._ext[1]
        for a, b in _windows(i, n):
            seg = a_n[a:b]
            # the extreme so far before each sample, and the first sample beyond it by h
            if falling:
                before = np.minimum.accumulate(np.concatenate(([ev], seg[:-1])))
                beyond = seg > before + h
            else:
                before = np.maximum.accumulate(np.concatenate(([ev], seg[:-1])))
                beyond = seg < before - h
            k = int(beyond.argmax())        # the first True (argmax: the first of the maxima)
            if not beyond[k]:
                k = len(seg)                # none
            if k:                           # a new extreme among the samples before it
                j = int(seg[:k].argmin() if falling else seg[:k].argmax())
                if (seg[j] < ev) if falling else (seg[j] > ev):
                    self._ext = (float(t[a + j]), float(seg[j]), float(a_t[a + j]))
                    ev = self._ext[1]
            if k < len(seg):
                break
        else:
            return n, None
        et, ev, ea = self._ext
        kk = a + k
        nxt = (float(t[kk]), float(a_n[kk]), float(a_t[kk]))
        if falling:
            self._dir, self._ext, self._last_min = 1, nxt, ev
            return kk, Extremum("min", et, ev, ea)
        self._dir, self._ext, self._last_max = -1, nxt, ev
        return kk, Extremum("max", et, ev, ea)


#: The samples the first window of :meth:`ExtremumDetector.scan` holds (about a period at
#: 50 Hz); each next window is twice the last.
SCAN_WINDOW = 64


def _windows(i: int, n: int, size: int = SCAN_WINDOW):
    """``(start, stop)`` of windows over ``i:n``, each twice as long as the one before."""
    while i < n:
        yield i, min(n, i + size)
        i += size
        size *= 2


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
        #: (a_t, a_n): the means of the rest the release left (m/s^2), once released
        self.rest_mean: tuple[float, float] | None = None

    def update(self, t: float, a_t: float, a_n: float) -> Release | None:
        """Feed one sample; returns the release when this sample is the first one after it."""
        return self.scan(np.array([t]), np.array([a_t]), np.array([a_n]))[1]

    def scan(self, t: np.ndarray, a_t: np.ndarray, a_n: np.ndarray,
             start: int = 0) -> tuple[int, Release | None]:
        """Feed samples ``start:`` until the release, or until the detector gives up.

        Returns (index of the sample it happened at, the release or None when it gave up
        there), or (len(t), None). The same as :meth:`update` sample by sample.
        """
        n, i = len(t), start
        while i < n:
            if self._rest_sum is not None:
                k, rel = self._scan_rest(t, a_t, a_n, i)
                return k, rel
            if self._t0 is None:
                self._t0 = float(t[i])
            if self._search(float(t[i]), float(a_t[i]), float(a_n[i])):
                i += 1                      # a rest begins: the next samples test for its end
                continue
            if self.gave_up:
                return i, None
            i += 1
        return n, None

    def _scan_rest(self, t, a_t, a_n, i: int) -> tuple[int, Release | None]:
        """At rest: the first sample off the running mean of the rest by more than
        ``tolerance`` is the release."""
        n, st, sn, t_rest = self._rest_sum
        # running sums in the order one sample at a time adds them (cumsum is sequential)
        ct = np.cumsum(np.concatenate(([st], a_t[i:])))
        cn = np.cumsum(np.concatenate(([sn], a_n[i:])))
        count = n + np.arange(len(ct) - 1)
        mt, mn = ct[:-1] / count, cn[:-1] / count
        off = np.flatnonzero((np.abs(a_t[i:] - mt) > self.tolerance)
                             | (np.abs(a_n[i:] - mn) > self.tolerance))
        if len(off):
            k = int(off[0])
            self.rest_mean = (float(mt[k]), float(mn[k]))
            return i + k, Release(float(t[i + k]),
                                  float(physics.static_angle(mt[k], mn[k])), t_rest)  # eq. 1
        self._rest_sum = (n + len(ct) - 1, float(ct[-1]), float(cn[-1]), t_rest)
        return len(t), None

    def _search(self, t: float, a_t: float, a_n: float) -> bool:
        """No rest yet: keep ``window`` seconds of samples; True when they are a rest. The
        patience counts the time the samples cover, not the gaps between them longer than a
        fifth of ``window`` (a logger that lost the first half second has not shown that the
        arm moves)."""
        if self._buf:
            step = t - self._buf[-1][0]
            if step > 0.2 * self.window:
                self._t0 += step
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
                return True
        if t - self._t0 > self.patience:
            self.gave_up = True
        return False


#: Samples at a time of the first differences inside :func:`second_difference`.
DIFF_BLOCK = 1 << 18


def second_difference(x: np.ndarray) -> np.ndarray:
    """``np.diff(x, 2, axis=-1)``, to the bit, without the whole first difference beside it
    (a long recording's would double the memory)."""
    n = x.shape[-1]
    d2 = np.subtract(x[..., 2:], x[..., 1:-1])
    for i in range(0, n - 2, DIFF_BLOCK):
        j = min(i + DIFF_BLOCK, n - 2)
        d2[..., i:j] -= x[..., i + 1:j + 1] - x[..., i:j]
    return d2


def robust_noise(x: np.ndarray):
    """White-noise standard deviation from the median absolute second difference (of each
    row, for a 2-D ``x``).

    For white noise of std s, the second difference has std s*sqrt(6); a slow signal barely
    contributes to it. Fewer than 5 samples give inf.
    """
    x = np.asarray(x, dtype=float)
    n = x.shape[-1]
    if n < 5:
        return math.inf if x.ndim == 1 else np.full(x.shape[:-1], math.inf)
    d2 = second_difference(x)
    np.abs(d2, out=d2)
    # the median along the last axis: numpy's (the middle one, or the mean of the two
    # middle ones), without its overhead, in place (a long recording's copy costs memory)
    h = (n - 2) // 2
    if (n - 2) % 2:
        d2.partition(h, axis=-1)
        med = d2[..., h]
    else:
        d2.partition((h - 1, h), axis=-1)
        med = (d2[..., h - 1] + d2[..., h]) / 2.0
    noise = med / 0.6744897501960817 / math.sqrt(6.0)
    return float(noise) if x.ndim == 1 else noise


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
        self._buf = (np.empty(0),) * 3      # the samples of the current window: t, a_t, a_n
        self._count = 0

    def update(self, t: float, a_t: float, a_n: float, period: float | None) -> Stop | None:
        """Feed one sample (and the current period estimate, if any)."""
        return self.scan(np.array([t]), np.array([a_t]), np.array([a_n]), period)[1]

    def scan(self, t: np.ndarray, a_t: np.ndarray, a_n: np.ndarray, period: float | None,
             start: int = 0, stop: int | None = None,
             detect: bool = True) -> tuple[int, Stop | None]:
        """Feed samples ``start:stop`` with one period estimate; returns (index, the stop) at
        the first sample that shows it, else (stop, None). The same as :meth:`update` sample
        by sample. With ``detect`` False the samples only fill the window."""
        stop = len(t) if stop is None else stop
        if stop <= start:
            return stop, None
        nb = len(self._buf[0])
        T, X_t, X_n = (np.concatenate((self._buf[c], x[start:stop]))
                       for c, x in enumerate((t, a_t, a_n)))
        k, found = self._feed(T, X_t, X_n, nb, self.window(period), detect)
        return start + k, found

    def block(self, t: np.ndarray, a_t: np.ndarray, a_n: np.ndarray) -> StopBlock:
        """The detector over one block of samples that is fed in consecutive ranges
        (:class:`StopBlock`: :meth:`scan` to the bit, with most windows proven loud at once)."""
        return StopBlock(self, t, a_t, a_n)

    def window(self, period: float | None) -> float:
        """The window the stop is looked for over (s): a period, at least ``min_window``."""
        return max(self.min_window, period or 0.0)

    def _feed(self, T, X_t, X_n, nb: int, window: float,
              detect: bool) -> tuple[int, Stop | None]:
        """Feed the samples ``nb:`` of ``T, X_t, X_n``, whose first ``nb`` are the window's
        samples so far (:attr:`_buf`); returns (index from ``nb``, the stop) at the first
        sample that shows it, else (the count fed, None)."""
        n = len(T) - nb
        found = None
        # checked every ``every``-th sample, once its window (from the first sample not older
        # than ``window``) spans nearly the whole window
        first = (-(self._count + 1)) % self.every
        if detect and first < n:
            pos = nb + np.arange(first, n, self.every)
            left = np.searchsorted(T, T[pos] - window, side="left")
            ok = np.flatnonzero(T[pos] - T[left] >= window * 0.96)
            if len(ok):
                q = self._first_quiet(X_t, X_n, left[ok], pos[ok] + 1)
                if q is not None:
                    found = int(pos[ok[q]]) - nb
        last = nb + (n - 1 if found is None else found)
        lo = int(np.searchsorted(T, T[last] - window, side="left"))
        self._count += last - nb + 1
        self._buf = (T[lo:last + 1], X_t[lo:last + 1], X_n[lo:last + 1])
        if found is not None:
            return found, Stop(float(T[lo]), float(physics.static_angle(
                X_t[lo:last + 1].mean(), X_n[lo:last + 1].mean())))                   # eq. 1
        return n, None

    def _first_quiet(self, x_t, x_n, lo: np.ndarray, hi: np.ndarray) -> int | None:
        """The first of the windows ``lo[i]:hi[i]`` in which both channels are quiet."""
        lengths = hi - lo
        first = None
        for length in np.unique(lengths):
            sel = np.flatnonzero(lengths == length)
            idx = lo[sel][:, None] + np.arange(length)[None, :]
            quiet = self._quiet(x_t[idx])
            if quiet.any():                 # a_n only where a_t is quiet
                sel = sel[quiet]
                quiet = self._quiet(x_n[idx[quiet]])
                if quiet.any():
                    q = int(sel[np.argmax(quiet)])
                    first = q if first is None else min(first, q)
        return first

    def _quiet(self, x: np.ndarray) -> np.ndarray:
        """Per row of ``x`` (one window each): its standard deviation is no more than
        ``factor`` times its white-noise level (:func:`robust_noise`, at least
        ``noise_floor``). The standard deviation as numpy's, row by row."""
        n = x.shape[1]
        d = x - np.add.reduce(x, axis=1, keepdims=True) / n
        std = np.sqrt(np.add.reduce(d * d, axis=1) / n)
        return ~(std > self.factor * np.maximum(robust_noise(x), self.noise_floor))


#: Relative slack of the proof that a window is loud (:class:`StopBlock`): far above the
#: relative rounding of every step it bounds, at most about (n + 10) * 1.1e-16 for a window of
#: n samples (1.1e-7 at 10^9 samples).
LOUD_SLACK = 1e-6
#: The windows one proof holds for: within this fraction of the window it was made for (the
#: moving average of the period the window follows changes far less between turning points).
LOUD_RANGE = 0.01
#: Samples ahead of a segment that one proof covers (its matrices: about 1/5 of this many
#: rows of a window each).
LOUD_SPAN = 4096
#: Samples ahead in the block below which no proof is made (a live stream's small blocks):
#: it costs about as much as the exact check of a few ranges.
LOUD_MIN = 256
#: Samples of the block joined to the window's samples at a time (:meth:`StopBlock._join`).
JOIN_SPAN = 1 << 16


@dataclass(frozen=True)
class _Loudness:
    """Which of the checked samples ``first, first + every, ...`` (below ``end``) of a
    :class:`StopBlock`'s joined arrays have a window proven loud (not quiet) in a channel, for
    every window from ``w_lo`` to ``w_hi`` seconds that holds the samples ``lo0[k]:`` up to
    the checked one. ``unproven[k]``: how many of the first k are not proven."""

    w_lo: float
    w_hi: float
    first: int
    end: int
    every: int
    phase: int                  # (count - joined index) % every, for which samples are checked
    lo0: np.ndarray
    unproven: np.ndarray


class StopBlock:
    """:meth:`StopDetector.scan` over one block of samples ``t, a_t, a_n`` that is fed in
    consecutive ranges, to the bit, without looking at most windows one by one.

    ``scan(period, start, stop, detect)`` is ``detector.scan(t, a_t, a_n, period, start, stop,
    detect)``. The checked windows of the samples ahead are proven loud at once (vectorised
    over a few thousand samples, :meth:`_prove`); a range whose checked windows are all proven
    loud is fed with ``detect`` False, which only fills the window and counts the samples, as
    a check that finds nothing does. Anything else (a window the proof does not hold for,
    samples out of time order, the detector fed otherwise meanwhile) takes the exact path.
    The window's samples and the block are joined once (not at every range), and the exact
    path looks at slices of that.
    """

    def __init__(self, detector: StopDetector, t: np.ndarray, a_t: np.ndarray,
                 a_n: np.ndarray) -> None:
        self.detector = detector
        self._x = (t, a_t, a_n)
        self._joined: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._off = 0               # joined index of the block's sample 0
        self._lo = 0                # joined index of the detector's window start
        self._next = 0              # joined index of the next sample to feed
        self._left: tuple | None = None     # the detector's window as this block left it
        self._ordered: bool | None = None   # joined times in order (_in_order)
        self._loud: _Loudness | None = None

    def scan(self, period: float | None, start: int = 0, stop: int | None = None,
             detect: bool = True) -> tuple[int, Stop | None]:
        """:meth:`StopDetector.scan` of the block's samples ``start:stop``."""
        det = self.detector
        stop = len(self._x[0]) if stop is None else stop
        if stop <= start:
            return stop, None
        e0, e1 = self._off + start, self._off + stop
        if (det._buf is not self._left or self._next != e0
                or e1 > len(self._joined[0])):
            self._join(start, stop)
            e0, e1 = self._off + start, self._off + stop
        window = det.window(period)
        if detect and self._all_loud(window, e0, e1):
            detect = False          # nothing to find: only fill the window, as a check would
        T, X_t, X_n = self._joined
        lo = self._lo
        k, found = det._feed(T[lo:e1], X_t[lo:e1], X_n[lo:e1], e0 - lo, window, detect)
        end = e0 + k + (found is not None)
        self._lo, self._next, self._left = end - len(det._buf[0]), end, det._buf
        return start + k, found

    def _join(self, start: int, stop: int) -> None:
        """The detector's window joined to the block's samples from ``start`` on (at least up
        to ``stop``): what :meth:`StopDetector.scan` joins, for many ranges at once."""
        det = self.detector
        end = max(stop, min(len(self._x[0]), start + JOIN_SPAN))
        self._joined = tuple(np.concatenate((det._buf[c], x[start:end]))
                             for c, x in enumerate(self._x))
        nb = len(det._buf[0])
        self._off, self._lo, self._next, self._left = nb - start, 0, nb, det._buf
        self._ordered = None
        self._loud = None

    def _in_order(self) -> bool:
        """Whether the joined times are finite and do not fall: the proof's searchsorted over
        them is then the detector's over a slice of them, clamped to it."""
        if self._ordered is None:
            T = self._joined[0]
            self._ordered = bool(np.isfinite(T[[0, -1]]).all() and (np.diff(T) >= 0).all())
        return self._ordered

    def _all_loud(self, window: float, e0: int, e1: int) -> bool:
        """Whether every window checked over the joined samples ``e0:e1`` is proven loud."""
        det = self.detector
        if not 0.0 < window < math.inf:
            return False
        p = self._loud
        phase = (det._count - e0) % det.every
        if (p is None or not p.w_lo <= window <= p.w_hi or p.phase != phase
                or p.every != det.every or e0 < p.first - det.every + 1 or e1 > p.end):
            if len(self._joined[0]) - e0 < LOUD_MIN or not self._in_order():
                return False        # few samples ahead (the exact check costs less), or none
            p = self._loud = self._prove(window, e0, e1)
            if p is None:
                return False
        k0 = max(0, -(-(e0 - p.first) // p.every))     # the checked samples in e0:e1
        k1 = max(0, -(-(e1 - p.first) // p.every))
        if k1 == k0:
            return True
        # each checked window starts at or before lo0 (it holds lo0:) only if the detector's
        # window has not been cut short there: it starts at lo0 of the first checked at most
        return p.unproven[k1] == p.unproven[k0] and self._lo <= p.lo0[k0]

    def _prove(self, window: float, e0: int, e1: int) -> _Loudness | None:
        """Prove loud the windows checked from ``e0`` over :data:`LOUD_SPAN` samples, for
        any window within :data:`LOUD_RANGE` of ``window``.

        A checked window ends at its sample p and starts where the detector's searchsorted
        puts it, ``left(w)``, which does not rise with w: so every window from ``w_lo`` to
        ``w_hi`` holds W0 = ``left(w_lo):p+1`` and lies in W1 = ``left(w_hi):p+1`` (the
        detector's window not cut short, :meth:`_all_loud`). It is loud in a channel if the
        lower bound of its standard deviation from W0 exceeds ``factor`` times the upper bound
        of its noise level from W1 (:meth:`_loud_rows`).
        """
        det = self.detector
        T = self._joined[0]
        every, factor = det.every, det.factor
        if not (every >= 1 and factor >= 0.0):
            return None
        phase = (det._count - e0) % every
        first = e0 + (-(det._count + 1)) % every        # as StopDetector._feed picks them
        end = min(len(T), max(e1, e0 + LOUD_SPAN))
        pos = np.arange(first, end, every)
        w_lo, w_hi = window * (1.0 - LOUD_RANGE), window * (1.0 + LOUD_RANGE)
        lo0 = np.searchsorted(T, T[pos] - w_lo, side="left")
        lo1 = np.searchsorted(T, T[pos] - w_hi, side="left")
        n0, n1 = pos + 1 - lo0, pos + 1 - lo1
        loud = np.zeros(len(pos), dtype=bool)
        if len(pos):
            with np.errstate(all="ignore"):     # what is not finite is simply not proven
                self._prove_rows(loud, pos, end, lo0, lo1, n0, n1)
        unproven = np.concatenate(([0], np.cumsum(~loud)))
        return _Loudness(w_lo, w_hi, first, end, every, phase, lo0, unproven)

    def _prove_rows(self, loud, pos, end: int, lo0, lo1, n0, n1) -> None:
        """Set ``loud`` where the window of the checked sample ``pos`` is proven loud in
        a channel, the rows grouped by the lengths of W0 and W1 (see :meth:`_prove`)."""
        r0 = int(lo1[0])                            # the samples the proof looks at
        d2 = [np.abs(second_difference(x[r0:end])) for x in self._joined[1:]]
        # W0 of at least 5 samples: the window's noise is then finite (robust_noise)
        pairs = np.unique(np.stack((n0, n1)), axis=1)
        for a, b in pairs.T:
            if a < 5:
                continue
            sel = np.flatnonzero((n0 == a) & (n1 == b))
            rows0 = lo0[sel][:, None] + np.arange(a)
            rows1 = lo1[sel][:, None] - r0 + np.arange(b - 2)   # W1's second differences
            for x, d in zip(self._joined[1:], d2):
                todo = ~loud[sel]
                if not todo.any():
                    break
                loud[sel[todo]] = self._loud_rows(x[rows0[todo]], d[rows1[todo]], int(b))

    def _loud_rows(self, x0: np.ndarray, d1: np.ndarray, n1: int) -> np.ndarray:
        """Per row: proven not quiet (:meth:`StopDetector._quiet` False) for every window that
        holds the samples ``x0`` (W0) and lies in a window of ``n1`` samples whose absolute
        second differences are ``d1`` (W1).

        Standard deviation, from below: a window's sum of squares about its own mean is at
        least W0's about W0's mean (the mean minimises it), so its variance is at least
        ``n0 var(W0) / n1``. W0's sum about the rounded mean exceeds that about the true one by
        ``n0 (mean error)^2``; with the rounding of the sums, :data:`LOUD_SLACK` bounds both,
        and the detector's own rounding of the window's standard deviation.

        Noise, from above: the window's median absolute second difference (of at least
        n0 - 2, the middle one or the mean of the two middle ones) has at least
        m0 = ceil((n0 - 2) / 2) of them at or above it, so it is at most the m0-th largest of
        W1's, which hold the window's; ``robust_noise``'s divisions and the noise floor keep
        that order to the bit (rounding does not reverse an order).
        """
        det = self.detector
        n0 = x0.shape[1]
        mean = np.add.reduce(x0, axis=1, keepdims=True) / n0
        d = x0 - mean
        ss = np.add.reduce(d * d, axis=1)
        big = np.abs(x0).max(axis=1)
        ss_lo = ss * (1.0 - LOUD_SLACK) - n0 * (LOUD_SLACK * big) ** 2
        std_lo = np.sqrt(np.maximum(ss_lo, 0.0) / n1) * (1.0 - LOUD_SLACK)
        m0 = -(-(n0 - 2) // 2)
        kth = d1.shape[1] - m0                      # ascending: the m0-th largest
        noise = np.partition(d1, kth, axis=1)[:, kth] / 0.6744897501960817 / math.sqrt(6.0)
        # far from under- and overflow, where the relative bounds above hold
        return ((std_lo > det.factor * np.maximum(noise, det.noise_floor))
                & (std_lo > 1e-100) & (big < 1e100))
