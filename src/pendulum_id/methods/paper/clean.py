"""Cleaning: time order, gaps from lost samples, isolated spikes, out-of-range and saturation.

Nothing is papered over: gaps are reported (count, total duration, samples lost), not filled;
rejected samples are counted by reason. The stage holds back the newest sample of each block
until the next one arrives, because telling an isolated spike needs both neighbours.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pendulum_id.core.errors import PendulumIdError
from pendulum_id.core.physics import ADIS_RANGE_G, STANDARD_GRAVITY
from pendulum_id.core.records import CleaningReport
from pendulum_id.core.validation import check_positive

#: At most this many gaps and saturated stretches are listed one by one.
MAX_LISTED = 50


@dataclass
class CleanConfig:
    """Parameters of the cleaning stage.

    Parameters
    ----------
    sample_rate : float
        Nominal sample rate (Hz); an interval longer than ``gap_factor`` sample intervals is
        a gap.
    range_g : float
        Sensor range in g (ADIS16006: 5). A reading beyond it cannot come from the sensor and
        is rejected; a reading at it is saturated and flagged.
    spike_threshold : float
        An isolated sample further than this (m/s^2) from both neighbours, which agree with
        each other, is a spike and is rejected.
    gap_factor : float
        See ``sample_rate``.
    """

    sample_rate: float
    range_g: float = ADIS_RANGE_G
    spike_threshold: float = 2.0
    gap_factor: float = 1.5
    g: float = STANDARD_GRAVITY

    def __post_init__(self) -> None:
        check_positive("sample_rate", self.sample_rate)
        check_positive("range_g", self.range_g)
        check_positive("spike_threshold", self.spike_threshold)
        check_positive("gap_factor", self.gap_factor)


def isolated_spikes(x: np.ndarray, threshold: float) -> np.ndarray:
    """Mask of the inner samples of ``x`` (along its last axis) that stand alone beyond
    ``threshold``.

    Sample i is a spike when it differs from both neighbours by more than ``threshold`` in
    the same direction, and from the line between them by more than ``threshold`` and the
    neighbours' own difference: where the signal itself moves fast (a_n of a swing at 80 deg
    on a 70 Hz logger changes by 2 m/s^2 from sample to sample), a spike on it is still one;
    a step (a release) is not, one neighbour stays with it. The first and last samples are
    never marked (they lack a neighbour).
    """
    mask = np.zeros(x.shape, dtype=bool)
    if x.shape[-1] < 3:
        return mask
    # a spike differs from both neighbours by more than threshold: the few samples that do
    # are the candidates, and the whole test runs on them only (a pass less over a long block)
    big = np.abs(np.diff(x, axis=-1)) > threshold
    cand = np.nonzero(big[..., :-1] & big[..., 1:])
    if not len(cand[-1]):
        return mask
    at = cand[:-1] + (cand[-1] + 1,)                # the candidates' indices into x
    left = cand[:-1] + (cand[-1],)
    right = cand[:-1] + (cand[-1] + 2,)
    d_left = x[at] - x[left]
    d_right = x[at] - x[right]
    spread = np.abs(x[right] - x[left])
    off_line = np.abs(0.5 * (d_left + d_right))     # from the line between the neighbours
    mask[at] = ((np.abs(d_left) > threshold) & (np.abs(d_right) > threshold)
                & (np.sign(d_left) == np.sign(d_right))
                & (off_line > threshold + spread))
    return mask


#: A channel is clipped at its largest (or smallest) reading where at least
#: CLIP_MIN_SAMPLES readings equal it exactly and CLIP_RATIO times as many as equal the next
#: value in. A smooth signal reaches its extreme in one reading (unquantised) or a few, and
#: spends at most 2.4 times as long in a quantised sine's top quantum as in the next one (the
#: arcsine density); a sensor at the end of its range reads that one value over every part of
#: the swing beyond it.
CLIP_MIN_SAMPLES = 4
CLIP_RATIO = 5.0


def clipped_levels(x: np.ndarray) -> tuple[np.ndarray, list[tuple[float, int]]]:
    """The readings of one channel ``x`` at a level it is clipped at (the sensor's range,
    above or below; see :data:`CLIP_RATIO`): a mask, and (level, readings) of each level."""
    x = np.asarray(x, dtype=float)
    mask = np.zeros(x.shape, dtype=bool)
    levels: list[tuple[float, int]] = []
    finite = x[np.isfinite(x)]
    if len(finite) < 2 * CLIP_MIN_SAMPLES:
        return mask, levels
    for sign in (1.0, -1.0):
        y = sign * finite
        top = float(y.max())
        n_top = int(np.count_nonzero(y == top))
        if n_top < CLIP_MIN_SAMPLES or n_top == len(y):
            continue
        below = y[y < top]
        n_next = int(np.count_nonzero(below == below.max()))
        if n_top >= CLIP_RATIO * n_next:
            mask |= sign * x == top
            levels.append((sign * top, n_top))
    return mask, levels


def clipped_readings(t: np.ndarray, a_t: np.ndarray,
                     a_n: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """The samples where a channel reads a level it is clipped at (:func:`clipped_levels`),
    and a note for each such level: what the swing did beyond it is not in the data."""
    mask = np.zeros(len(t), dtype=bool)
    notes = []
    for name, x in (("a_t", a_t), ("a_n", a_n)):
        m, levels = clipped_levels(x)
        mask |= m
        for level, count in levels:
            first = float(np.asarray(t)[m & (np.asarray(x) == level)][0])
            notes.append(f"{name} is clipped at {level:.6g} m/s^2 ({level / STANDARD_GRAVITY:.3g} "
                         f"g, the sensor's range?) in {count} samples from t = {first:.3f} s: "
                         "the fit leaves them out")
    return mask, notes


class Cleaner:
    """Stage: cleans blocks of (t, a_t, a_n); see the module docstring."""

    def __init__(self, config: CleanConfig) -> None:
        self.config = config
        self.report = CleaningReport()
        self._tail = np.empty((3, 0))       # up to the last two raw samples (t, a_t, a_n)
        self._undecided = 0                 # how many of the tail are not yet emitted
        self._limit = config.range_g * config.g

    def process(self, t: np.ndarray, a_t: np.ndarray,
                a_n: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Clean one block; returns the accepted samples decided so far."""
        n = len(t)
        if n == 0:
            empty = np.empty(0)
            return empty, empty.copy(), empty.copy()
        t = np.asarray(t, float)
        self._check_time(t)
        self.report.samples_in += n
        held = self._tail.shape[1]
        full = np.empty((3, held + n))          # the held-back samples, then the block
        full[:, :held] = self._tail
        full[0, held:], full[1, held:], full[2, held:] = t, a_t, a_n
        first = held - self._undecided
        decided = self._decide(full, first, full.shape[1] - 1)
        self._tail = full[:, -2:]
        self._undecided = 1
        return decided

    def finish(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Decide the held-back sample at the end of the stream."""
        full = self._tail
        first = full.shape[1] - self._undecided
        self._undecided = 0
        return self._decide(full, first, full.shape[1])

    def _check_time(self, t: np.ndarray) -> None:
        prev = self._tail[0, -1:] if self._tail.shape[1] else t[:0]
        tt = np.concatenate([prev, t])
        dt = np.diff(tt)
        bad = np.flatnonzero(~(dt > 0))
        if len(bad):
            i = bad[0]
            raise PendulumIdError(f"time does not increase: {float(tt[i + 1])!r} after {float(tt[i])!r}")
        period = 1.0 / self.config.sample_rate
        for i in np.flatnonzero(dt > self.config.gap_factor * period):
            rep = self.report
            lost = max(int(round(dt[i] / period)) - 1, 1)
            rep.gap_count += 1
            rep.gap_duration += float(dt[i] - period)
            rep.lost_samples += lost
            if len(rep.gaps) < MAX_LISTED:
                rep.gaps.append((float(tt[i]), float(dt[i] - period), lost))

    def _decide(self, full: np.ndarray, start: int,
                stop: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Accept or reject samples ``start:stop`` of ``full`` (neighbours from ``full``)."""
        sel = slice(start, stop)
        # the larger reading of the two (NaN where either is: it compares False, and is
        # counted as not finite only)
        size = np.maximum(np.abs(full[1, sel]), np.abs(full[2, sel]))
        finite = np.isfinite(size)
        in_range = ~(size > self._limit * 1.001)
        ok_values = finite & in_range
        lo, hi = max(start - 1, 0), min(stop + 1, full.shape[1])
        spike = isolated_spikes(full[1:, lo:hi], self.config.spike_threshold).any(axis=0)
        spike = spike[start - lo:start - lo + (stop - start)] & ok_values
        keep = ok_values & ~spike
        sat = keep & (size >= self._limit * 0.999)
        rep = self.report
        n_keep = int(np.count_nonzero(keep))
        rep.samples_out += n_keep
        if n_keep < stop - start:
            rep.not_finite += int((~finite).sum())
            rep.out_of_range += int((finite & ~in_range).sum())
            rep.spikes += int(spike.sum())
            if spike.any() and len(rep.spike_t) < MAX_LISTED:
                rep.spike_t.extend(float(x) for x in
                                   full[0, sel][spike][:MAX_LISTED - len(rep.spike_t)])
        if sat.any():
            rep.saturated += int(sat.sum())
            room = MAX_LISTED - len(rep.saturated_t)
            rep.saturated_t.extend(float(x) for x in full[0, sel][sat][:max(room, 0)])
        out = full[:, sel] if n_keep == stop - start else full[:, sel][:, keep]
        return out[0], out[1], out[2]
