"""Later runs of one recording: the arm held still at an angle again, and let go.

A lab session or a crane's log often holds several releases in one file: the swing dies down
or is caught, the arm is lifted and held, and let go again. The coarse pass follows the first
run (its release and stop); the samples after that run's first turning point are searched for
holds, and each run from a hold to the next is analysed as a recording of its own would be.

A hold is :data:`HOLD_S` of samples, and :data:`HOLD_PERIODS` of the first run's period,
whose means over bins of :data:`HOLD_BIN` stay within :data:`HOLD_TOL` of each other on both
channels, a_t off its level at the bottom (its median over the first run's swing) by at least
g sin(:data:`HOLD_ANGLE`): eq. 1's static angle of an arm held away from the bottom. A swing
is never steady so long on both channels (a slow one is steady near its turning points for a
quarter of its period at most, where a_t stands that far off its level); an arm at rest at
the bottom (a swing faded, a stop) is no hold: no new run starts there.
"""

from __future__ import annotations

import math

import numpy as np

#: Bins (s) whose means the hold's steadiness is judged by (vibration and noise average out).
HOLD_BIN = 0.1
#: A hold lasts at least this long (s): the coarse pass's release detector's window ...
HOLD_S = 0.5
#: ... and this share of the period (a swing's turning point on a 6 m pendulum is steady
#: for 0.5 s, the bench_sweep scenarios of 1.4-10 m were all taken for holds at HOLD_S alone).
HOLD_PERIODS = 0.6
#: The bins' means of a hold stay within this (m/s^2) of each other on each channel.
HOLD_TOL = 0.15
#: A hold is at least this far from the bottom (rad): a_t off its level by g sin of it.
HOLD_ANGLE = math.radians(3.0)
#: At most this many later runs are analysed.
MAX_RUNS = 50


def hold_spans(t: np.ndarray, a_t: np.ndarray, a_n: np.ndarray, after: float, level_t: float,
               g: float, period: float) -> list[tuple[float, float]]:
    """The holds (first, last time) in the samples after time ``after`` (see the module's
    notes; ``level_t``: a_t at the bottom, m/s^2; ``period``: the swing's, s)."""
    sel = t > after
    tt, xt, xn = t[sel], a_t[sel], a_n[sel]
    least = max(HOLD_S, HOLD_PERIODS * period)
    m = int(math.ceil(least / HOLD_BIN - 1e-9))
    if len(tt) < 2 or tt[-1] - tt[0] < least:
        return []
    # the bins that hold samples only (a clock jump is a gap, not a span of empty bins); the
    # cleaned samples are in time order, so their bins are runs (no sort)
    k = np.floor((tt - tt[0]) / HOLD_BIN)
    if np.all(k[1:] >= k[:-1]):
        first = np.r_[True, k[1:] != k[:-1]]
        bins, inv = k[first], np.cumsum(first) - 1
    else:
        bins, inv = np.unique(k, return_inverse=True)
    if len(bins) < m:
        return []
    count = np.bincount(inv).astype(float)
    mt = np.bincount(inv, xt) / count
    mn = np.bincount(inv, xn) / count
    wt = np.lib.stride_tricks.sliding_window_view(mt, m)
    wn = np.lib.stride_tricks.sliding_window_view(mn, m)
    with np.errstate(invalid="ignore"):
        steady = ((bins[m - 1:] - bins[:len(bins) - m + 1] == m - 1)    # no bin missing
                  & (np.ptp(wt, axis=1) <= HOLD_TOL) & (np.ptp(wn, axis=1) <= HOLD_TOL)
                  & (np.abs(wt.mean(axis=1) - level_t) >= g * math.sin(HOLD_ANGLE)))
    spans = []
    j = np.flatnonzero(steady)
    if not len(j):
        return spans
    breaks = np.flatnonzero(np.diff(bins[j]) > 1)
    for lo, hi in zip(np.r_[j[0], j[breaks + 1]], np.r_[j[breaks], j[-1]]):
        spans.append((float(tt[0] + bins[lo] * HOLD_BIN),
                      float(tt[0] + (bins[hi] + m) * HOLD_BIN)))
    return spans


def later_runs(t: np.ndarray, a_t: np.ndarray, a_n: np.ndarray, coarse, g: float
               ) -> list[tuple[float, float]]:
    """The later runs (from, to; to is the next run's start or past the last sample) of the
    cleaned samples ``t, a_t, a_n`` whose first run the ``coarse`` result followed: one from
    each hold after its first turning point and a period (at most :data:`MAX_RUNS`)."""
    tps = coarse.turning_points
    if len(tps) < 3 or not len(t):
        return []
    period = 2.0 * float(np.median(np.diff([tp.t for tp in tps])))
    swing = (t >= tps[0].t) & (t <= tps[-1].t)
    if not swing.any() or not math.isfinite(period):
        return []
    level_t = float(np.median(a_t[swing]))
    spans = hold_spans(t, a_t, a_n, tps[0].t + period, level_t, g, period)[:MAX_RUNS]
    starts = [lo for lo, _ in spans]
    end = float(t[-1]) + 1.0
    return [(lo, hi) for lo, hi in zip(starts, starts[1:] + [end])]
