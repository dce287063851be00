"""The Kalman stage against the scalar recurrence, and decimation."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from pendulum_id.core.errors import ParameterError
from pendulum_id.methods.paper.decimate import Decimator
from pendulum_id.methods.paper.kalman import (
    PAPER_Q_N,
    PAPER_Q_T,
    PAPER_R,
    KalmanConfig,
    KalmanFilter,
    first_order_recursion,
    scalar_kalman,
)


def _recurrence(z, q, r):
    """The paper's recurrence, literally: p += q; k = p/(p+r); x += k(z-x); p *= 1-k."""
    x, p, out = z[0], r, []
    for zi in z:
        p += q
        k = p / (p + r)
        x += k * (zi - x)
        p *= 1 - k
        out.append(x)
    return np.array(out)


def test_scalar_kalman_is_the_recurrence():
    z = np.random.default_rng(1).normal(size=500)
    assert_array_equal(scalar_kalman(z, 0.617, 0.022), _recurrence(z, 0.617, 0.022))


def test_stage_matches_recurrence_on_both_axes():
    rng = np.random.default_rng(2)
    zt, zn = rng.normal(0, 1, 20000), rng.normal(9.8, 1, 20000)
    xt, xn = KalmanFilter().process(zt, zn)
    assert_allclose(xt, _recurrence(zt, PAPER_Q_T, PAPER_R), rtol=1e-12, atol=1e-12)
    assert_allclose(xn, _recurrence(zn, PAPER_Q_N, PAPER_R), rtol=1e-12, atol=1e-12)


def test_stage_gives_identical_output_for_any_blocks():
    rng = np.random.default_rng(3)
    zt, zn = rng.normal(size=5000), rng.normal(size=5000)
    whole = KalmanFilter().process(zt, zn)
    kf = KalmanFilter()
    cuts = np.sort(rng.choice(np.arange(1, 5000), 40, replace=False))
    parts = [kf.process(a, b) for a, b in zip(np.split(zt, cuts), np.split(zn, cuts))]
    assert_array_equal(np.concatenate([p[0] for p in parts]), whole[0])
    assert_array_equal(np.concatenate([p[1] for p in parts]), whole[1])


def test_steady_recursion_is_lfilter_to_the_bit():
    """x_n = k z_n + (1-k) x_{n-1}, from a start value: scipy.signal.lfilter's numbers."""
    from scipy.signal import lfilter
    for n in (3000, 20_000):                 # one sample at a time, and in blocks
        z = np.random.default_rng(4).normal(9.8, 2.0, n)
        for k in (0.921, 0.3, 0.012):
            want = lfilter([k], [1.0, -(1.0 - k)], z, zi=[(1.0 - k) * 9.5])[0]
            assert first_order_recursion(z, k, 9.5).tobytes() == want.tobytes()
    assert first_order_recursion(np.array([2.0, 4.0]), 0.5, 0.0).tolist() == [1.0, 2.5]
    assert len(first_order_recursion(np.empty(0), 0.5, 1.0)) == 0


def test_steady_gain_is_the_riccati_solution():
    q, r = PAPER_Q_N, PAPER_R
    p_prior = (q + math.sqrt(q * q + 4 * q * r)) / 2           # P^2 - qP - qr = 0
    k_ss = p_prior / (p_prior + r)
    kf = KalmanFilter()
    kf.process(np.zeros(200), np.zeros(200))
    assert kf._n.steady_gain == pytest.approx(k_ss, rel=1e-12)
    assert k_ss == pytest.approx(0.921, abs=1e-3)       # the paper's filter hardly smooths


def test_kalman_config_validation():
    with pytest.raises(ParameterError, match="r_t must be a positive number, got 0"):
        KalmanConfig(r_t=0)
    with pytest.raises(ParameterError, match="q_n must be a number >= 0"):
        KalmanConfig(q_n=-1)


@pytest.mark.parametrize("mode", ["pick", "mean"])
def test_decimator_across_blocks(mode):
    t = np.arange(1003.0)
    x = np.random.default_rng(4).normal(size=1003)
    whole = Decimator(10, mode).process(t, x, 2 * x)
    dec = Decimator(10, mode)
    parts = [dec.process(t[a:b], x[a:b], 2 * x[a:b]) for a, b in
             [(0, 3), (3, 17), (17, 500), (500, 501), (501, 1003)]]
    for k in range(3):
        assert_array_equal(np.concatenate([p[k] for p in parts]), whole[k])
    if mode == "pick":
        assert_array_equal(whole[0], np.arange(0, 1003, 10))
    else:
        assert len(whole[0]) == 100
        assert_allclose(whole[0], np.arange(100) * 10 + 4.5)
        assert_allclose(whole[1][3], x[30:40].mean(), rtol=1e-14)


def test_decimator_rejects_bad_options():
    with pytest.raises(ParameterError, match="decimation must be an integer >= 1, got 0"):
        Decimator(0)
    with pytest.raises(ParameterError, match="decimation mode must be one of 'pick', 'mean'"):
        Decimator(10, "median")


@pytest.mark.parametrize("k", [0.966, 0.5, 0.05, 0.99999])
def test_blocked_recursion_is_the_sequential_one_to_the_bit(k):
    """The blocks run at once meet the sequence of the block before (or, for a small gain
    whose warm-up does not converge, are run again from it): the same doubles either way,
    on a long stream with steps, a huge scale and a length that is no multiple of a block."""
    from pendulum_id.methods.paper.kalman import BLOCK, _sequential
    rng = np.random.default_rng(8)
    n = 23 * BLOCK + 301
    z = np.cumsum(rng.normal(0, 1, n)) * 1e5 + np.where(rng.random(n) < 0.002, 3e6, 0.0)
    got = first_order_recursion(z, k, -4.25)
    assert got.tobytes() == _sequential(z, k, -4.25).tobytes()
    assert got[:3].tolist() == _sequential(z[:3], k, -4.25).tolist()
    z[5000] = np.nan                                     # not finite: one sample at a time
    assert np.array_equal(first_order_recursion(z, k, 0.0), _sequential(z, k, 0.0),
                          equal_nan=True)


@pytest.mark.parametrize("k", [0.0956, 0.02])
def test_small_gains_meet_within_their_warm_up_and_run_no_block_again(k, monkeypatch):
    """The coarse pass's gain (0.096) and smaller: each block's warm-up is long enough for
    the two runs to meet bit for bit, so no block runs again one sample at a time (with a
    warm-up of 64 samples every block of the coarse pass did)."""
    from pendulum_id.methods.paper import kalman

    real = kalman._sequential
    calls = []

    def counted(z, k, x):
        calls.append(len(z))
        return real(z, k, x)

    monkeypatch.setattr(kalman, "_sequential", counted)
    rng = np.random.default_rng(3)
    n = 300_017
    z = 9.8 + np.cumsum(rng.normal(0, 0.01, n)) + rng.normal(0, 0.05, n)
    got = first_order_recursion(z, k, 9.7)
    block = max(kalman.BLOCK, 2 * kalman._warm(k))
    assert calls == [n % block]                          # the tail after the last block
    assert got.tobytes() == real(z, k, 9.7).tobytes()
