"""The turning points smoothed along the swing by the identified motion (methods/eomfit/smooth.py):
the smoother against the least-squares solution it must equal, the motion map against the
equation of motion step by step, and the smoothing on a chain that follows the law and on
one that does not."""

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
    solution over all of them, and its covariances the inverse of that problem's normal matrix."""
    rng = np.random.default_rng(1)
    n = 7
    J = np.array([[[1.0, 0.3], [0.0, 0.9]]] * (n - 1)) + 0.01 * rng.normal(size=(n - 1, 2, 2))
    off = rng.normal(size=(n - 1, 2))
    r = rng.uniform(0.5, 2.0, size=(n, 2))
    q = np.array([[0.3, 0.05], [0.05, 0.2]])
    z = rng.normal(size=(n, 2))
    xs, Ps, Cs, _ = _rts(z, r, J, off, q[None, None] * np.ones((1, n - 1, 1, 1)))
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
    N = A.T @ A
    x = np.linalg.solve(N, A.T @ b).reshape(n, 2)
    cov = np.linalg.inv(N)
    assert_allclose(xs[0], x, atol=1e-10)
    for j in range(n):
        assert_allclose(Ps[0, j], cov[2 * j:2 * j + 2, 2 * j:2 * j + 2], atol=1e-10)
    # the variance of a linear functional over all the states, from the smoother's gains
    g = rng.normal(size=(n, 2))
    sm = SmoothedTurns(xs[0, :, 0], xs[0, :, 1], np.sqrt(Ps[0, :, 0, 0]),
                       np.sqrt(Ps[0, :, 1, 1]), 0.3, n, Ps[0], Cs[0], np.zeros((n, 2)))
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
