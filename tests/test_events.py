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
