"""The turning points smoothed along the swing by the identified motion (methods/eomfit/smooth.py):
the smoother against the least-squares solution it must equal, the motion map against the
equation of motion step by step, and the smoothing on a chain that follows the law and on
one that does not."""

import dataclasses
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from pendulum_id.methods.eomfit.chain import predict_next
from pendulum_id.methods.eomfit.fit import FitState, SensorModel, Windows
from pendulum_id.methods.eomfit.motion import DampingLaw
from pendulum_id.methods.eomfit.smooth import (
    SmoothedTurns,
    _rts,
    motion_map,
    smooth_turns,
)


def state_for(law: DampingLaw, w02: float = 9.80665 / 0.42) -> FitState:
    empty = np.zeros(0)
    return FitState(Windows(empty, empty, empty.astype(int), empty.astype(int),
                            empty.astype(bool)), w02, SensorModel(), law, 0.42)


def test_the_smoother_is_the_least_squares_solution_of_the_linear_model():
    """For a linear Gaussian model the RTS smoother's states are the generalised least-squares
    solution over all of them (the prior on the first among the equations), and its
    covariances the inverse of that problem's normal matrix."""
    rng = np.random.default_rng(1)
    n = 7
    J = np.array([[[1.0, 0.3], [0.0, 0.9]]] * (n - 1)) + 0.01 * rng.normal(size=(n - 1, 2, 2))
    off = rng.normal(size=(n - 1, 2))
    r = rng.uniform(0.5, 2.0, size=(n, 2))
    q = np.array([[0.3, 0.05], [0.05, 0.2]])
    z = rng.normal(size=(n, 2))
    x0, p0 = np.array([0.4, -0.2]), np.array([3.0, 0.7])       # the prior on the first state
    xs, Ps, Cs, _ = _rts(z, r, J, off, q[None, None] * np.ones((1, n - 1, 1, 1)), x0,
                         np.diag(p0))
    # the same problem as one least-squares system over all states: measurements and moves
    A = np.zeros((2 * n + 2 * (n - 1), 2 * n))
    b = np.zeros(len(A))
    for j in range(n):
        A[2 * j:2 * j + 2, 2 * j:2 * j + 2] = np.eye(2) / np.sqrt(r[j])[:, None]
        b[2 * j:2 * j + 2] = z[j] / np.sqrt(r[j])
    L = np.linalg.cholesky(np.linalg.inv(q))          # whitens the process noise
    for j in range(n - 1):
        rows = slice(2 * n + 2 * j, 2 * n + 2 * j + 2)
        A[rows, 2 * j + 2:2 * j + 4] = L.T
        A[rows, 2 * j:2 * j + 2] = -L.T @ J[j]
        b[rows] = L.T @ off[j]
    prior = np.zeros((2, 2 * n))
    prior[:, :2] = np.eye(2) / np.sqrt(p0)[:, None]
    A, b = np.vstack([A, prior]), np.r_[b, x0 / np.sqrt(p0)]
    N = A.T @ A
    x = np.linalg.solve(N, A.T @ b).reshape(n, 2)
    cov = np.linalg.inv(N)
    assert_allclose(xs[0], x, atol=1e-10)
    for j in range(n):
        assert_allclose(Ps[0, j], cov[2 * j:2 * j + 2, 2 * j:2 * j + 2], atol=1e-10)
    # the variance of a linear functional over all the states, from the smoother's gains
    g = rng.normal(size=(n, 2))
    sm = SmoothedTurns(xs[0, :, 0], xs[0, :, 1], np.sqrt(Ps[0, :, 0, 0]),
                       np.sqrt(Ps[0, :, 1, 1]), 0.3, n, Ps[0], Cs[0], np.zeros((n, 2, 1)))
    assert sm.variance(g[:, 0], g[:, 1]) == pytest.approx(g.ravel() @ cov @ g.ravel(),
                                                          rel=1e-10)
    # and of a period's (t_{j+2} - t_j) from the gains over two steps
    j = np.arange(n - 2)
    d = [cov[2 * i, 2 * i] + cov[2 * i + 4, 2 * i + 4] - 2 * cov[2 * i, 2 * i + 4] for i in j]
    assert_allclose(sm.time_difference_se(j, 2), np.sqrt(d), rtol=1e-10)


def test_the_motion_map_is_the_equation_of_motion_half_swing_by_half_swing():
    state = state_for(DampingLaw(viscous=0.02, quadratic=0.05))
    t0, a0 = np.array([1.0, 2.0]), np.radians([30.0, -12.0])
    t, a, J = motion_map(state, t0, a0, np.array([1, 3]))
    t1, a1 = predict_next(state, t0, a0)
    assert t[0] == t1[0] and a[0] == a1[0]
    tk, ak = t0[1:], a0[1:]
    for _ in range(3):
        tk, ak = predict_next(state, tk, ak)
    assert t[1] == pytest.approx(tk[0], abs=1e-12) and a[1] == pytest.approx(ak[0], abs=1e-14)
    # the Jacobian against a central difference of the map
    h = 1e-6
    tp, ap, _ = motion_map(state, t0, a0 + h, np.array([1, 3]))
    tm, am, _ = motion_map(state, t0, a0 - h, np.array([1, 3]))
    assert_allclose(J[:, 0, 1], (tp - tm) / (2 * h), rtol=1e-3)
    assert_allclose(J[:, 1, 1], (ap - am) / (2 * h), rtol=1e-4)
    assert_allclose(J[:, 0, 0], 1.0) and assert_allclose(J[:, 1, 0], 0.0)


def _chain(state: FitState, a0: float, n: int):
    t, a = [0.0], [a0]
    for _ in range(n - 1):
        tn, an = predict_next(state, np.array([t[-1]]), np.array([a[-1]]))
        t.append(float(tn[0]))
        a.append(float(an[0]))
    return np.array(t), np.array(a)


def test_turning_points_that_follow_the_law_are_told_far_better_than_one_by_one():
    state = state_for(DampingLaw(viscous=0.01, quadratic=0.03))
    t, a = _chain(state, math.radians(40.0), 120)
    sd = np.array([math.radians(0.1), 2e-3])        # amplitude, time
    own = np.tile(sd, (len(t), 1))
    z_a, z_t = [], []
    for seed in range(30):
        rng = np.random.default_rng(seed)
        za, zt = a + sd[0] * rng.normal(size=len(a)), t + sd[1] * rng.normal(size=len(t))
        sm = smooth_turns(state, np.arange(len(t)), zt, za, own, own)
        assert sm.q_share is not None and sm.q_share <= 0.1
        assert np.sqrt(np.mean((sm.amp - a) ** 2)) < 0.3 * sd[0]
        assert np.sqrt(np.mean((sm.t0 - t) ** 2)) < 0.3 * sd[1]
        j = [0, 60, 119]                            # the ends and the middle
        z_a.append((sm.amp - a)[j] / sm.se_a[j])
        z_t.append((sm.t0 - t)[j] / sm.se_t[j])
    # the standard errors stand for the errors, over the seeds
    assert 0.7 < np.sqrt(np.mean(np.square(z_a))) < 1.4
    assert 0.7 < np.sqrt(np.mean(np.square(z_t))) < 1.4


def test_turning_points_the_law_does_not_carry_are_left_nearly_as_measured():
    """A chain decaying under air drag, smoothed under a viscous law that decays as fast at
    the start: the innovations call for a large process noise, and the smoothing moves the
    amplitudes by a fraction of their noise, not toward the wrong law."""
    truth = state_for(DampingLaw(quadratic=0.15))
    t, a = _chain(truth, math.radians(50.0), 60)
    wrong = state_for(DampingLaw(viscous=0.05))
    rng = np.random.default_rng(3)
    sd = np.array([math.radians(0.05), 1e-3])
    own = np.tile(sd, (len(t), 1))
    za, zt = a + sd[0] * rng.normal(size=len(a)), t + sd[1] * rng.normal(size=len(t))
    sm = smooth_turns(wrong, np.arange(len(t)), zt, za, own, own)
    assert sm.q_share >= 10.0
    assert np.sqrt(np.mean(np.degrees(sm.amp - a) ** 2)) < 1.2 * math.degrees(sd[0])


def test_the_common_part_of_the_errors_is_kept_and_a_stick_ends_the_smoothing():
    state = state_for(DampingLaw(dry=0.02))
    t, a = _chain(state, math.radians(2.0), 20)
    own = np.tile([math.radians(0.05), 1e-3], (len(t), 1))
    common = np.tile([math.radians(0.2), 0.0], (len(t), 1))
    sm = smooth_turns(state, np.arange(len(t)), t, a, own, np.sqrt(own ** 2 + common ** 2))
    assert np.all(sm.se_a >= math.radians(0.2))
    # under a law with five times the friction the motion sticks within the sequence: the
    # windows from the first it cannot carry on stay as they were measured
    sticky = state_for(DampingLaw(dry=0.1))
    ft, _, _ = motion_map(sticky, t[:-1], a[:-1], np.ones(len(t) - 1, int))
    m = int(np.argmax(np.isnan(ft))) + 1
    assert 4 <= m < len(t)
    sm2 = smooth_turns(sticky, np.arange(len(t)), t, a, own, own)
    assert sm2.q_share is not None
    assert np.array_equal(sm2.amp[m:], a[m:]) and np.array_equal(sm2.t0[m:], t[m:])
    assert not np.array_equal(sm2.amp[:m], a[:m])


# -- the share of the residual noise that reaches the slow swing (estimate.noise_ratio) -------

def _noise_fit(y_t: np.ndarray, y_n: np.ndarray, t: np.ndarray, count: np.ndarray):
    """A fit with no windows (the model reads (0, g): the arm at rest), over samples
    ``y_t``, ``y_n``: the residuals are the samples less the rest's readings."""
    from pendulum_id.methods.eomfit.chain import ImprovedFit
    from pendulum_id.methods.eomfit.fit import FitReport, Samples
    state = state_for(DampingLaw(viscous=0.01))
    res_t, res_n = y_t, y_n - state.g
    state = dataclasses.replace(state, sigma=np.array([np.std(res_t * np.sqrt(count)),
                                                       np.std(res_n * np.sqrt(count))]))
    rep = FitReport(0, 0.0, True, np.zeros((0, 2)), np.zeros(10), state.sigma, np.zeros((0, 2)))
    return ImprovedFit(state, rep, Samples(t, y_t, y_n, count.astype(float)), t[0], t[-1], None)


def test_white_noise_reaches_the_slow_swing_whole():
    from pendulum_id.methods.eomfit.estimate import noise_ratio
    rng = np.random.default_rng(11)
    raw = 0.05 * rng.normal(size=(2, 120 * 500))          # 500 Hz, in bins of 5 samples
    y = raw.reshape(2, -1, 5).mean(axis=2)
    t = (np.arange(y.shape[1]) + 0.5) * 0.01
    F = _noise_fit(y[0], 9.80665 + y[1], t, np.full(len(t), 5))
    assert noise_ratio(F.state, F.samples) == pytest.approx(1.0, abs=0.1)


def test_a_vibration_far_above_the_swing_does_not_reach_it():
    """A 20 Hz vibration of 0.25 m/s^2 beside 0.03 m/s^2 of white noise on a 63.5 Hz logger
    (bench_sweep #117): the slow swing sees the white noise only, 0.03 / 0.18 of the samples'
    residual level (fixed 0.1 s block means read 0.84)."""
    from pendulum_id.methods.eomfit.estimate import noise_ratio
    rng = np.random.default_rng(12)
    t = np.arange(int(130 * 63.5)) / 63.5
    vib = 0.25 * np.sin(2 * math.pi * 19.95 * t[None, :] + np.array([[0.3], [1.9]]))
    y = vib + 0.03 * rng.normal(size=(2, len(t)))
    F = _noise_fit(y[0], 9.80665 + y[1], t, np.ones(len(t)))
    expect = 0.03 / np.mean(F.state.sigma)
    assert noise_ratio(F.state, F.samples) == pytest.approx(expect, rel=0.15)


def test_the_motion_s_own_uncertainty_reaches_the_periods():
    """A chain that follows the motion closely tells its periods as well as omega0 is known:
    with omega0^2 uncertain (its standard error in the state), the periods' errors over 30
    draws of the true omega0^2 stand for their standard errors (without omega0^2 in the
    state, the z-scores' RMS is 2.5)."""
    law = DampingLaw(viscous=0.01, quadratic=0.03)
    fitted = state_for(law)
    sd_w02 = 3e-5 * fitted.w02
    sd = np.array([math.radians(0.02), 2e-4])
    own = np.tile(sd, (80, 1))
    z_with = []
    for seed in range(30):
        rng = np.random.default_rng(100 + seed)
        truth = state_for(law, fitted.w02 + sd_w02 * rng.normal())
        t, a = _chain(truth, math.radians(30.0), 80)
        za, zt = a + sd[0] * rng.normal(size=len(a)), t + sd[1] * rng.normal(size=len(t))
        k = np.arange(len(t))
        sm = smooth_turns(fitted, k, zt, za, own, own, {"w02": sd_w02})
        j = np.array([10, 40, 70])
        err = (sm.t0[j + 2] - sm.t0[j]) - (t[j + 2] - t[j])
        z_with.append(err / sm.time_difference_se(j, 2))
    assert 0.6 < np.sqrt(np.mean(np.square(z_with))) < 1.5
