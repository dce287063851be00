"""Event detectors on synthetic 50 Hz streams with known extremes."""

import math

import numpy as np
import pytest

from pendulum_id.core.physics import STANDARD_GRAVITY as G
from pendulum_id.methods.paper.events import (
    DIFF_BLOCK,
    ExtremumDetector,
    ReleaseDetector,
    StopDetector,
    robust_noise,
    second_difference,
)


def test_extrema_of_a_noisy_cosine_at_the_right_times():
    rng = np.random.default_rng(0)
    t = np.arange(0, 10, 0.02)
    a_n = G - 2.0 * np.cos(2 * np.pi * t) + rng.normal(0, 0.03, len(t))   # minima at 0, 1, 2...
    det = ExtremumDetector()
    det.reset(t[0], a_n[0], 0.0, 0)
    found = [e for e in (det.update(ti, v, 0.0) for ti, v in zip(t[1:], a_n[1:])) if e]
    mins = [e.t for e in found if e.kind == "min"]
    maxs = [e.t for e in found if e.kind == "max"]
    assert np.allclose(mins, np.arange(1, 10), atol=0.05)        # each minimum once
    assert np.allclose(maxs, np.arange(0.5, 9.6, 1.0), atol=0.05)
    assert all(a.kind != b.kind for a, b in zip(found, found[1:]))  # they alternate


def test_release_after_rest_with_static_angle():
    rng = np.random.default_rng(1)
    t = np.arange(0, 4, 0.02)
    phi0 = math.radians(-30)
    a_t = np.where(t < 2.0, G * math.sin(phi0), 0.4) + rng.normal(0, 0.03, len(t))
    a_n = np.full(len(t), G * math.cos(phi0)) + rng.normal(0, 0.03, len(t))
    det = ReleaseDetector()
    rel = next(r for r in (det.update(*x) for x in zip(t, a_t, a_n)) if r)
    assert rel.t == pytest.approx(2.0, abs=0.021)
    assert math.degrees(rel.static_angle) == pytest.approx(-30.0, abs=0.05)   # eq. 1


def test_release_gives_up_when_moving_from_the_start():
    t = np.arange(0, 3, 0.02)
    det = ReleaseDetector()
    assert not any(det.update(ti, math.sin(5 * ti), G) for ti in t)
    assert det.gave_up


def test_stop_when_only_noise_is_left():
    rng = np.random.default_rng(2)
    t = np.arange(0, 20, 0.02)
    amp = np.where(t < 10.0, 0.5, 0.0)
    a_t = amp * np.sin(5 * t) + rng.normal(0, 0.03, len(t))
    a_n = G + rng.normal(0, 0.03, len(t))
    det = StopDetector()
    stop = next(s for s in (det.update(*x, 1.25) for x in zip(t, a_t, a_n)) if s)
    assert 10.0 <= stop.t <= 10.3
    assert robust_noise(rng.normal(0, 0.03, 5000)) == pytest.approx(0.03, rel=0.05)


@pytest.mark.parametrize("n", [3, 4, 5, 1000, DIFF_BLOCK + 1, DIFF_BLOCK + 2, DIFF_BLOCK + 3,
                               2 * DIFF_BLOCK + 7])
def test_second_difference_is_numpys_to_the_bit(n):
    rng = np.random.default_rng(n)
    x = 9.8 + rng.normal(0, 3, n) * rng.uniform(0.01, 100)
    np.testing.assert_array_equal(second_difference(x), np.diff(x, 2))
    rows = rng.normal(0, 1, (3, n))
    np.testing.assert_array_equal(second_difference(rows), np.diff(rows, 2, axis=-1))


def test_robust_noise_of_rows_is_that_of_each_row():
    rng = np.random.default_rng(3)
    for n in (5, 6, 63, 64):
        x = rng.normal(0, 0.05, (4, n))
        want = [np.median(np.abs(np.diff(r, 2))) / 0.6744897501960817 / math.sqrt(6.0)
                for r in x]
        assert robust_noise(x).tolist() == want                 # numpy's median, to the bit
        assert robust_noise(x[0]) == want[0]
    assert robust_noise(np.ones(4)) == math.inf
    assert robust_noise(np.ones((2, 4))).tolist() == [math.inf, math.inf]


def _all_extrema(det, t, a_n, a_t, blocks):
    """Every extreme of the stream fed in ``blocks`` (sizes), with the index that confirmed
    it."""
    found, pos = [], 0
    for size in blocks:
        sl = slice(pos, pos + size)
        bt, bn, ba = t[sl], a_n[sl], a_t[sl]
        i = 0
        while i < len(bt):
            k, ext = det.scan(bt, bn, ba, i)
            if ext is not None:
                found.append((pos + k, ext))
            i = k + 1 if ext is not None else k
        pos += size
    return found


@pytest.mark.parametrize("direction", [0, 1])
def test_extremum_scan_of_a_long_stream_is_sample_by_sample(direction):
    """Windows that double (the scan's work follows the samples up to the event) give the
    extremes of one sample at a time exactly: times, values, ties (the first of equal values
    wins) and the index that confirms each; long quiet stretches cross many windows."""
    rng = np.random.default_rng(21)
    t = np.arange(0, 120, 0.02)
    amp = 2.0 * np.exp(-t / 60) * (t % 40 < 30)               # swings, then 10 s still
    a_n = np.round(G - amp * np.cos(2 * np.pi * t / 1.25) + rng.normal(0, 0.02, len(t)), 2)
    a_t = rng.normal(0, 1, len(t))
    one = ExtremumDetector()
    one.reset(t[0], a_n[0], a_t[0], direction)
    by_sample = [(k, e) for k, e in ((k, one.update(t[k], a_n[k], a_t[k]))
                                     for k in range(1, len(t))) if e]
    assert len(by_sample) > 100
    for blocks in ([len(t) - 1], [7, 3000, 1] + [500] * 10, rng.integers(1, 900, 40)):
        det = ExtremumDetector()
        det.reset(t[0], a_n[0], a_t[0], direction)
        found = _all_extrema(det, t[1:], a_n[1:], a_t[1:], blocks)
        assert [(k + 1, e) for k, e in found][:len(by_sample)] == by_sample
        assert len(found) == len(by_sample) or sum(blocks) < len(t) - 1


def _fading_swing(t, rng, noise=0.01):
    """a_t, a_n of a swing fading into noise (tau 40 s from 0.3 rad, period 1.25 s)."""
    phi = 0.3 * np.exp(-t / 40.0) * np.cos(2 * np.pi * t / 1.25)
    a_t = 0.08 * G * np.sin(phi) + rng.normal(0, noise, len(t))
    a_n = G * np.cos(phi) + 0.2 * G * phi**2 + rng.normal(0, noise, len(t))
    return a_t, a_n


def _stop_segments(rng, n):
    """Segments (start, stop, period, detect) over n samples: random lengths, a period that
    wanders (now and then by 5 %, once None), no detection in the first few."""
    out, i, k = [], 0, 0
    period = 1.25
    while i < n:
        j = min(n, i + int(rng.integers(3, 40)))
        period *= 1.0 + (0.05 if rng.random() < 0.02 else 0.002) * rng.standard_normal()
        out.append((i, j, None if k == 7 else period, k >= 5))
        i, k = j, k + 1
    return out


def _stop_by_sample(t, a_t, a_n, segments):
    det = StopDetector()
    for i, j, period, detect in segments:
        for k in range(i, j):
            if detect:
                stop = det.update(t[k], a_t[k], a_n[k], period)
            else:
                stop = det.scan(t[k:k + 1], a_t[k:k + 1], a_n[k:k + 1], period,
                                detect=False)[1]
            if stop is not None:
                return k, stop
    return None


def _stop_by_blocks(t, a_t, a_n, segments, bounds, calls):
    """The StopBlock of each block (``bounds``: its first samples) fed the segments' pieces in
    it; ``calls`` counts the windows the exact path looked at."""
    det = StopDetector()
    looked = det._first_quiet

    def counted(*args):
        calls.append(1)
        return looked(*args)

    det._first_quiet = counted
    edges = list(bounds) + [len(t)]
    for b0, b1 in zip(edges, edges[1:]):
        blk = det.block(t[b0:b1], a_t[b0:b1], a_n[b0:b1])
        for i, j, period, detect in segments:
            lo, hi = max(i, b0), min(j, b1)
            if lo < hi:
                k, stop = blk.scan(period, lo - b0, hi - b0, detect=detect)
                if stop is not None:
                    return b0 + k, stop
    return None


@pytest.mark.parametrize("time_base", ["regular", "jittered", "unordered"])
def test_stop_block_is_sample_by_sample_to_the_bit(time_base):
    """The stop block's proof that windows are loud skips the exact check on nearly every
    segment, and the stop (its sample, time and angle) is that of one sample at a time, to the
    bit, however the stream is cut into blocks: on a regular 50 Hz time base, on a jittered
    one with gaps and repeated stamps, and on one with a stamp out of order (no proof there:
    the exact path)."""
    rng = np.random.default_rng(31)
    n = 12000
    steps = np.full(n, 0.02)
    if time_base != "regular":
        steps *= rng.uniform(0.7, 1.3, n)
        steps[rng.integers(1, n, 12)] = rng.uniform(0.3, 3.0, 12)       # gaps
        steps[rng.integers(1, n, 30)] = 0.0                             # repeated stamps
    t = np.cumsum(steps)
    if time_base == "unordered":
        t[[4000, 4001]] = t[[4001, 4000]] + np.array([0.0, 0.001])
    a_t, a_n = _fading_swing(t, rng)
    segments = _stop_segments(rng, n)
    want = _stop_by_sample(t, a_t, a_n, segments)
    assert want is not None and 50.0 < want[1].t < t[-1] - 50.0        # it does stop
    for bounds in ([0], [0, 1, 2999, 3000, 7777], np.unique(rng.integers(1, n, 25))):
        bounds = np.unique(np.concatenate(([0], bounds))).tolist()
        calls = []
        got = _stop_by_blocks(t, a_t, a_n, segments, bounds, calls)
        assert got == want                        # Stop is a dataclass: t and angle exactly
        checked = sum(1 for i, j, p, d in segments if d and i < want[0])
        if time_base != "unordered":
            assert len(calls) < 0.2 * checked     # the proof, not the exact check, mostly
    whole = StopDetector()
    for i, j, period, detect in segments:        # StopDetector.scan on the whole stream
        k, stop = whole.scan(t, a_t, a_n, period, i, j, detect=detect)
        if stop is not None:
            assert (k, stop) == want
            break
    else:
        pytest.fail("no stop")
