"""The equation-of-motion method's parts on their own: the motion integrator against closed
forms, each damping law recovered from its own decay, the joint fit recovering a noise-free
pendulum's parameters, the angle estimate between the turning points."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.special import ellipk

from pendulum_id import AnalysisConfig
from pendulum_id.methods import PaperMethod
from pendulum_id.core import result as result_module
from pendulum_id.core.recording import Recording
from pendulum_id.core.records import TurningPoint
from pendulum_id.core.result import Course
from pendulum_id.methods.eomfit.chain import (
    PhaseMeter,
    build_chain,
    contradicts,
    data_radius,
    extreme_values,
    fit_recording,
    propagate,
    radius_from_extremes,
    sides_with,
    weighed_prior,
)
from pendulum_id.methods.eomfit.damping import (
    delta_at,
    fit_damping,
    half_swing_loss,
    half_swing_losses,
    refine_laws,
)
from pendulum_id.methods.eomfit.damping import nnls as damping_nnls
from pendulum_id.methods.eomfit.estimate import angle_course, angle_course_at
from pendulum_id.methods.eomfit.fit import Windows, bin_samples, in_order
from pendulum_id.methods.eomfit.method import coarse_config, release_gap_warnings
from pendulum_id.methods.eomfit.uncertainty import joint_errors, joint_system
from pendulum_id.methods.eomfit.motion import (
    DampingLaw,
    HalfSwingTable,
    evaluate,
    grid_step,
    integrate_half_swings,
    next_turn,
    period_at_amplitude,
    specific_force_and_rate,
    stack_laws,
)
from pendulum_id.methods.eomfit.motion import ellipk as motion_ellipk
from pendulum_id.sim.simulate import SimulationConfig, simulate

W0 = math.sqrt(9.80665 / 0.388)          # the paper's pendulum


# -- motion ------------------------------------------------------------------------------------

def test_period_at_amplitude_is_the_elliptic_integral():
    A = np.radians([1.0, 40.0, 90.0])
    assert_allclose(period_at_amplitude(A, W0), 4 * ellipk(np.sin(A / 2) ** 2) / W0, rtol=1e-15)
    assert float(period_at_amplitude(0.0, W0)) == pytest.approx(2 * math.pi / W0, rel=1e-15)
    # the series of docs/design.md §2: +3 % at 40 deg
    a = math.radians(40.0)
    assert float(period_at_amplitude(a, W0)) * W0 / (2 * math.pi) == pytest.approx(
        1 + a ** 2 / 16 + 11 * a ** 4 / 3072, rel=2e-4)


def test_the_period_of_one_amplitude_on_floats_is_the_arrays():
    """period_of (Python floats) against period_at_amplitude (numpy) over the whole range
    of amplitudes and at the top (inf) and past it (NaN)."""
    from pendulum_id.methods.eomfit.motion import period_of

    amps = np.r_[np.linspace(-3.1, 3.1, 2001), 0.0]
    want = period_at_amplitude(amps, W0)
    assert_allclose([period_of(a, W0) for a in amps], want, rtol=1e-14)
    assert period_of(math.pi, W0) == math.inf
    assert math.isnan(period_of(math.nan, W0))


def test_ellipk_by_the_agm_is_scipys():
    m = np.concatenate([np.linspace(0.0, 1.0, 2001), 1.0 - np.logspace(-15, -1, 57),
                        np.sin(np.linspace(0.0, 3.0, 301) / 2) ** 2, -np.logspace(-6, 2, 33)])
    assert_allclose(motion_ellipk(m), ellipk(m), rtol=1e-15, atol=0)
    # known values: K(0) = pi/2, K(1/2) = Gamma(1/4)^2 / (4 sqrt(pi)), K(1) = inf
    assert motion_ellipk(0.0) == math.pi / 2
    assert float(motion_ellipk(0.5)) == pytest.approx(
        math.gamma(0.25) ** 2 / (4 * math.sqrt(math.pi)), rel=1e-15)
    assert motion_ellipk(1.0) == math.inf
    assert np.isnan(motion_ellipk(np.array([1.5, np.nan]))).all()
    # an entry's K does not depend on what else the array holds
    assert all(motion_ellipk(x) == k for x, k in zip(m[::50], motion_ellipk(m)[::50]))


@pytest.mark.parametrize("amp_deg", [5.0, 40.0, 80.0])
def test_undamped_half_swing_against_the_closed_form(amp_deg):
    A = math.radians(amp_deg)
    h = grid_step(W0)
    hs = integrate_half_swings(np.array([A]), 1, W0 ** 2, DampingLaw(), h, 150)
    T = float(period_at_amplitude(A, W0))
    assert hs.tau_turn[0] == pytest.approx(T / 2, rel=1e-6)        # the next turning point
    # the turn is interpolated within a grid step of T/200: good to 1e-4 of the amplitude
    assert hs.phi_turn[0] == pytest.approx(-A, rel=1e-4)
    # at the bottom (a quarter period on) the energy: |phi'| = 2 omega0 sin(A/2)
    phi, om, acc, _ = evaluate(hs, np.array([[T / 4]]), DampingLaw())
    assert phi[0, 0] == pytest.approx(0.0, abs=1e-6)
    assert abs(om[0, 0]) == pytest.approx(2 * W0 * math.sin(A / 2), rel=1e-6)
    assert acc[0, 0] == pytest.approx(-W0 ** 2 * math.sin(phi[0, 0]), abs=1e-9)


def test_small_viscous_swing_against_the_damped_oscillator():
    """A = 1e-3 rad: sin(phi) = phi to 2e-7, so the linear solution is the truth."""
    A, b = 1e-3, 0.05
    law = DampingLaw(viscous=b)
    h = grid_step(W0)
    hs = integrate_half_swings(np.array([A]), 1, W0 ** 2, law, h, 120)
    tau = np.linspace(0.0, 0.55, 40)[None, :]
    phi, om, _, _ = evaluate(hs, tau, law)
    wd = math.sqrt(W0 ** 2 - b ** 2)
    x = tau[0]
    exact = A * np.exp(-b * x) * (np.cos(wd * x) + b / wd * np.sin(wd * x))
    d_exact = -A * np.exp(-b * x) * (W0 ** 2 / wd) * np.sin(wd * x)
    assert_allclose(phi[0], exact, atol=1e-9)
    assert_allclose(om[0], d_exact, atol=1e-8)


def test_backward_in_time_mirrors_forward():
    A = math.radians(30.0)
    h = grid_step(W0)
    fw = integrate_half_swings(np.array([A]), 1, W0 ** 2, DampingLaw(), h, 120)
    bw = integrate_half_swings(np.array([A]), -1, W0 ** 2, DampingLaw(), h, 120)
    assert_allclose(bw.phi, fw.phi, atol=1e-12)          # undamped: time-reversible
    assert_allclose(bw.omega, -fw.omega, atol=1e-12)


@pytest.mark.parametrize("law", [DampingLaw(), DampingLaw(viscous=0.02, quadratic=0.1),
                                 DampingLaw(viscous=0.01, dry=0.05)])
def test_evaluate_reuses_the_integrations_phi2_and_its_own_sines_to_the_bit(law):
    """The grid's phi'' from the integration (no dry friction; with it, at either sign),
    sin/cos of phi handed on to the measurement equations and the lower derivatives alone
    give the numbers computed afresh, held half swings too."""
    from dataclasses import replace

    A = np.radians([-40.0, 25.0, 3.0, 0.02])
    direction = np.array([1.0, -1.0, 1.0, 1.0])
    hs = integrate_half_swings(A, direction, W0 ** 2, law, grid_step(W0), 110,
                               hold=np.array([False, True, False, False]))
    tau = np.linspace(0.0, 1.1, 300)[None, :].repeat(len(A), axis=0)
    assert (hs.acc_sign is not None) == bool(law.dry)
    fresh = evaluate(replace(hs, acc=None, acc_sign=None), tau, law)
    *course, sp, cp = evaluate(hs, tau, law, trig=True)
    for x, y in zip(course, fresh):
        np.testing.assert_array_equal(x, y)
    for order in (1, 2):                # the lower derivatives alone: the same numbers
        part = evaluate(hs, tau, law, order=order)
        assert len(part) == order + 1
        for x, y in zip(part, course):
            np.testing.assert_array_equal(x, y)
    assert hs.held[1]
    np.testing.assert_array_equal(sp, np.sin(course[0]))
    np.testing.assert_array_equal(cp, np.cos(course[0]))
    for x, y in zip(specific_force_and_rate(*course, 0.42, trig=(sp, cp)),
                    specific_force_and_rate(*course, 0.42)):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("law", [DampingLaw(), DampingLaw(viscous=0.02, quadratic=0.1),
                                 DampingLaw(viscous=0.01, dry=0.05), DampingLaw(dry=40.0)])
def test_the_compiled_evaluation_is_numpys_to_the_bit(law, monkeypatch):
    """The compiled evaluate (numba) and numpy's give the same course to the bit: every
    order, with and without sin/cos, from the integration's phi'' or the law's, across dry
    friction's turns and where a half swing is held, at times past the grid's end, in
    (K, m) and in rows."""
    from dataclasses import replace

    from pendulum_id.methods.eomfit import motion

    if motion.compiled_kernels() is None:
        pytest.skip("numba is not installed (the [fast] extra)")
    A = np.radians([-40.0, 25.0, 3.0, 0.02, -1.0])
    direction = np.array([1.0, -1.0, 1.0, 1.0, -1.0])
    rng = np.random.default_rng(3)
    rows = rng.integers(0, len(A), 700)
    # at 1.07 W0, (h h) / h is not h to the last bit: numpy scales every step by its span / h
    # once one time lies in a turn's step (dry friction), and so must the compiled loop
    for w0, swings in ((w0, s) for w0 in (W0, 1.07 * W0, 2.9 * W0)
                       for hs in [integrate_half_swings(
                           A, direction, w0 ** 2, law, grid_step(w0), 110,
                           hold=np.array([False, True, False, False, False]))]
                       for s in (hs, replace(hs, acc=None, acc_sign=None))):
        tau = rng.uniform(-0.2, 1.6, (len(A), 400)) * W0 / w0
        tau[:, :3] = [0.0, swings.tau_turn.min(), 5.0]
        cases = [dict(tau=tau, rows=None),
                 dict(tau=rng.uniform(0.0, 1.2, 700) * W0 / w0, rows=rows)]
        for case in cases:
            for kw in (dict(trig=True), dict(order=1), dict(order=2), dict(order=3),
                       dict(trig=True, order=2)):
                monkeypatch.setattr(motion, "COMPILE_AFTER", 0.0)
                compiled = evaluate(swings, case["tau"], law, case["rows"], **kw)
                monkeypatch.setattr(motion, "compiled_kernels", lambda: None)
                plain = evaluate(swings, case["tau"], law, case["rows"], **kw)
                monkeypatch.undo()
                assert len(compiled) == len(plain)
                for x, y in zip(compiled, plain):
                    assert (x is None) == (y is None)
                    if x is not None:
                        np.testing.assert_array_equal(x, y, err_msg=str(kw))


def test_half_swings_under_stacked_laws_are_those_under_each_law_alone():
    """stack_laws: one integration of several laws gives every half swing the numbers it has
    under its own law alone, dry friction's sticks and turns included, both directions."""
    laws = [DampingLaw(), DampingLaw(viscous=0.02), DampingLaw(quadratic=0.1, dry=0.05),
            DampingLaw(dry=0.3), DampingLaw(viscous=0.01, quadratic=0.05, dry=0.02)]
    A = np.radians([-60.0, -20.0, 0.4, 5.0, 45.0, 0.01])
    direction = np.array([1.0, -1.0, 1.0, -1.0, 1.0, 1.0])
    hold = np.array([False, True, False, False, False, False])
    h = grid_step(W0)
    k = len(A)
    hs = integrate_half_swings(np.tile(A, len(laws)), np.tile(direction, len(laws)), W0 ** 2,
                               stack_laws(laws, k), h, 120, hold=np.tile(hold, len(laws)))
    assert hs.held.any() and not hs.held.all()
    for i, law in enumerate(laws):
        one = integrate_half_swings(A, direction, W0 ** 2, law, h, 120, hold=hold)
        rows = slice(i * k, (i + 1) * k)
        for name in ("phi", "omega", "tau_turn", "phi_turn", "held", "s0"):
            np.testing.assert_array_equal(getattr(hs, name)[rows], getattr(one, name))
    losses = half_swing_losses(np.abs(A), W0 ** 2, laws)
    for i, law in enumerate(laws):
        np.testing.assert_array_equal(losses[i], half_swing_loss(np.abs(A), W0 ** 2, law))


@pytest.mark.parametrize("until_turn", [False, True])
@pytest.mark.parametrize("laws", [
    [DampingLaw()], [DampingLaw(viscous=0.02, quadratic=0.1)], [DampingLaw(dry=0.3)],
    [DampingLaw(viscous=0.002, quadratic=0.05, dry=3.0)],
    [DampingLaw(viscous=0.02), DampingLaw(quadratic=0.1, dry=0.05), DampingLaw(dry=40.0)]])
def test_the_compiled_integration_is_numpys_to_the_bit(laws, until_turn, monkeypatch):
    """The compiled loop (numba, the [fast] extra) and numpy's give the same half swings to
    the bit: swings and sticks, held ones, both directions, stacked laws, a swing too
    slow to turn within the steps, one that sticks at the start."""
    from pendulum_id.methods.eomfit import motion

    if motion.compiled_kernels() is None:
        pytest.skip("numba is not installed (the [fast] extra)")
    monkeypatch.setattr(motion, "COMPILE_AFTER", 0.0)     # compiled from the first call
    rng = np.random.default_rng(7)
    k = 40
    A = np.concatenate([rng.uniform(-1.5, 1.5, k - 3), [1e-4, 0.0, -0.3]])
    direction = np.where(rng.random(k) < 0.5, 1.0, -1.0)
    direction[-3:] = 1.0
    hold = rng.random(k) < 0.15
    w02 = W0 ** 2 * rng.uniform(0.9, 1.1, k)
    law = stack_laws(laws, k)
    args = (np.tile(A, len(laws)), np.tile(direction, len(laws)), np.tile(w02, len(laws)),
            law, grid_step(W0), 110)
    compiled = integrate_half_swings(*args, hold=np.tile(hold, len(laws)),
                                     until_turn=until_turn)
    monkeypatch.setattr(motion, "compiled_kernels", lambda: None)
    plain = integrate_half_swings(*args, hold=np.tile(hold, len(laws)), until_turn=until_turn)
    assert np.isfinite(plain.tau_turn).any() and plain.held.any()
    for name in ("phi", "omega", "acc", "s0", "tau_turn", "phi_turn", "held", "direction",
                 "w02"):
        np.testing.assert_array_equal(getattr(compiled, name), getattr(plain, name),
                                      err_msg=name)
    assert (compiled.acc_sign is None) == (plain.acc_sign is None)
    for x, y in zip(compiled.acc_sign or (), plain.acc_sign or ()):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("law", [DampingLaw(), DampingLaw(viscous=0.02, quadratic=0.1),
                                 DampingLaw(viscous=0.002, dry=0.3), DampingLaw(dry=3.0),
                                 DampingLaw(viscous=0.01, quadratic=0.05, dry=0.02)])
def test_next_turn_and_the_integration_stopped_at_the_turns_give_its_turns_to_the_bit(law):
    """next_turn (one half swing on floats) and until_turn (the integration stopped once all
    have turned) give the turning points of the whole integration, sticks and swings that do
    not turn within the steps included."""
    A = np.radians([-80.0, -20.0, 0.4, 5.0, 45.0, 0.01, 1e-4])
    h = grid_step(W0)
    for n in (30, 120):
        whole = integrate_half_swings(A, 1, W0 ** 2, law, h, n)
        early = integrate_half_swings(A, 1, W0 ** 2, law, h, n, until_turn=True)
        np.testing.assert_array_equal(early.tau_turn, whole.tau_turn)
        np.testing.assert_array_equal(early.phi_turn, whole.phi_turn)
        assert early.phi.shape[1] <= whole.phi.shape[1]
        for k, a in enumerate(A):
            np.testing.assert_array_equal(next_turn(a, W0 ** 2, law, h, n),
                                          (whole.tau_turn[k], whole.phi_turn[k]))


@pytest.mark.parametrize("law, lo_deg, hi_deg", [
    (DampingLaw(), 0.05, 85.0), (DampingLaw(viscous=0.0008), 1.6, 30.0),
    (DampingLaw(viscous=0.1), 40.0, 60.0), (DampingLaw(viscous=0.02), 10.0, 10.0)])
def test_half_swings_from_the_table_are_the_integrated_ones(law, lo_deg, hi_deg):
    """Half swings interpolated from a HalfSwingTable, either side and either direction,
    against each integrated on its own: within 1e-9 of the grids' values (rad, rad/s,
    rad/s^2), far below the integration's own error."""
    rng = np.random.default_rng(4)
    A = np.radians(rng.uniform(lo_deg, hi_deg, 300)) * rng.choice([-1.0, 1.0], 300)
    h = grid_step(W0)
    n = int(math.ceil(0.87 * float(period_at_amplitude(np.abs(A).max(), W0)) / h)) + 2
    d = rng.choice([-1.0, 1.0], 300)
    w02 = np.where(rng.random(300) < 0.5, W0 ** 2, W0 ** 2 * (1 + 1e-7))
    ref = integrate_half_swings(A, d, w02, law, h, n)
    table = HalfSwingTable.build(law, [(1.0, W0 ** 2), (-1.0, W0 ** 2),
                                       (1.0, W0 ** 2 * (1 + 1e-7)),
                                       (-1.0, W0 ** 2 * (1 + 1e-7))], h, n, A)
    hs = table.half_swings(A, d, w02)
    for f, tol in (("phi", 1e-11), ("omega", 1e-9), ("acc", 1e-8)):
        assert_allclose(getattr(hs, f), getattr(ref, f), rtol=0, atol=tol, err_msg=f)
    np.testing.assert_array_equal(hs.s0, ref.s0)
    assert not hs.held.any()


def test_a_half_swing_from_the_table_does_not_depend_on_the_others():
    """The same half swing interpolated alone and among others: the same numbers to round-off
    (a matrix product's blocking may move the last bits; the fit makes the same calls where
    it needs the same bits, see the accumulation's test)."""
    A = np.radians(np.linspace(-30, 30, 401))
    h = grid_step(W0)
    table = HalfSwingTable.build(DampingLaw(viscous=0.01), [(1.0, W0 ** 2)], h, 90, A)
    many = table.half_swings(A, 1.0, W0 ** 2)
    few = table.half_swings(A[123:125], 1.0, W0 ** 2)
    assert_allclose(few.phi, many.phi[123:125], rtol=0, atol=1e-15)
    assert_allclose(few.acc, many.acc[123:125], rtol=0, atol=1e-12)


def test_held_half_swings_integrated_with_the_nodes_are_those_integrated_alone():
    """Half swings back to the held arm (the release's) integrated in the table's call are
    those integrated on their own, to the bit; the nodes' half swings are unchanged by them;
    a held half swing the table was not given is None (integrated by the caller)."""
    law = DampingLaw(viscous=0.02)
    A = np.radians(np.linspace(5.0, 40.0, 50))
    h, n = grid_step(W0), 90
    held_a = np.radians([38.0, 38.0 + 1e-4, 38.0])
    held_w = np.array([W0 ** 2, W0 ** 2, W0 ** 2 * (1 + 1e-7)])
    pairs = [(1.0, W0 ** 2), (-1.0, W0 ** 2)]
    plain = HalfSwingTable.build(law, pairs, h, n, A)
    table = HalfSwingTable.build(law, pairs, h, n, A, held=(held_a, held_w))
    for f in ("phi", "omega", "acc", "tau_turn", "phi_turn"):
        np.testing.assert_array_equal(getattr(table.swings, f), getattr(plain.swings, f))
    order = [2, 0]
    got = table.held_swings(held_a[order], held_w[order])
    alone = integrate_half_swings(held_a[order], -1.0, held_w[order], law, h, n,
                                  hold=np.ones(2, bool))
    for f in ("phi", "omega", "acc", "s0", "tau_turn", "phi_turn", "held"):
        np.testing.assert_array_equal(getattr(got, f), getattr(alone, f), err_msg=f)
    assert got.held.all() and np.all(got.direction == -1.0)
    assert table.held_swings(np.radians([20.0]), W0 ** 2) is None
    assert plain.held_swings(held_a[:1], held_w[:1]) is None

@pytest.mark.parametrize("law, amp_deg", [
    (DampingLaw(quadratic=0.15), 30.0), (DampingLaw(dry=0.05), 30.0),
    (DampingLaw(viscous=np.array([0.01, 0.02])), 30.0), (DampingLaw(viscous=0.01), 120.0)])
def test_no_table_where_its_half_swings_are_no_analytic_function_of_the_amplitude(law,
                                                                                  amp_deg):
    """Air drag and dry friction (past the turning point), a law per half swing and
    amplitudes near the top: no table (the fit integrates each half swing), and a half swing
    outside the table's range is refused."""
    A = np.radians([amp_deg / 2, amp_deg])
    assert HalfSwingTable.build(law, [(1.0, W0 ** 2)], grid_step(W0), 90, A) is None
    table = HalfSwingTable.build(DampingLaw(), [(1.0, W0 ** 2)], grid_step(W0), 90,
                                 np.radians([5.0, 10.0]))
    with pytest.raises(ValueError, match="outside the table"):
        table.half_swings(np.radians([12.0]), 1.0, W0 ** 2)


def test_losses_of_many_amplitudes_from_nodes_are_the_integrated_ones():
    """half_swing_losses of thousands of amplitudes: the laws whose loss is analytic over
    them from Chebyshev nodes, within 1e-8 rad of each half swing integrated (dry friction
    too, from three sticking angles up); dry friction reaching down to where a half swing
    turns on its own side, and an over-damped law (no turn), integrated: the same numbers."""
    from pendulum_id.methods.eomfit.damping import _losses

    A = np.radians(np.linspace(1.6, 60.0, 2000)) * (-1.0) ** np.arange(2000)
    stick_at_08 = math.sin(math.radians(0.8)) * W0 ** 2      # sticks at 0.8 deg: 2.4 > 1.6
    laws = [DampingLaw(viscous=0.0008), DampingLaw(viscous=0.02, quadratic=0.15),
            DampingLaw(viscous=0.01, dry=0.05), DampingLaw(dry=stick_at_08),
            DampingLaw(viscous=80.0)]
    got = half_swing_losses(A, W0 ** 2, laws)
    want = _losses(A, W0 ** 2, laws)
    assert_allclose(got[:3], want[:3], rtol=0, atol=1e-8)
    np.testing.assert_array_equal(got[3:], want[3:])


def test_candidate_laws_refined_together_are_each_refined_alone():
    rng = np.random.default_rng(3)
    a = np.radians(np.linspace(50.0, 2.0, 60))
    loss = half_swing_loss(a, W0 ** 2, DampingLaw(viscous=0.01, quadratic=0.1, dry=0.01))
    loss = loss + rng.normal(0.0, 1e-5, len(a))
    w = rng.uniform(0.5, 2.0, len(a))
    candidates = [((0,), [0.03]), ((1,), [0.2]), ((0, 1), [0.01, 0.1]), ((0, 2), [0.01, 0.01]),
                  ((0, 1, 2), [0.01, 0.1, 0.01]), ((2,), [1e-4])]
    together = refine_laws(a, loss, w, W0 ** 2, candidates)
    assert any(r is None for r in together) and any(r is not None for r in together)
    for (terms, coef), got in zip(candidates, together):
        alone = refine_laws(a, loss, w, W0 ** 2, [(terms, coef)])[0]
        assert (got is None) == (alone is None)
        if got is not None:
            for x, y in zip(got, alone):
                np.testing.assert_array_equal(x, y)


def test_dry_friction_loses_two_mu_over_omega0_squared_a_half_swing():
    mu = 0.05
    A = np.radians([0.5, 1.0, 2.0])                      # small: sin(phi) = phi
    loss = half_swing_loss(A, W0 ** 2, DampingLaw(dry=mu))
    assert_allclose(loss, 2 * mu / W0 ** 2, rtol=2e-4)
    # and sticks where omega0^2 |sin(A)| <= mu
    hs = integrate_half_swings(np.array([0.5 * mu / W0 ** 2]), 1, W0 ** 2, DampingLaw(dry=mu),
                               grid_step(W0), 50)
    assert hs.held[0] and hs.tau_turn[0] == 0.0


# -- damping: each law recovered from its own decay --------------------------------------------

@pytest.mark.parametrize("law,terms", [
    (DampingLaw(viscous=0.02), ("viscous",)),
    (DampingLaw(quadratic=0.15), ("quadratic",)),
    (DampingLaw(dry=0.05), ("dry",)),
    (DampingLaw(viscous=0.01, quadratic=0.1), ("viscous", "quadratic")),
])
def test_fit_damping_recovers_each_law(law, terms):
    """The amplitudes of the simulator's own (independent) integration, read to 0.01 deg."""
    cfg = SimulationConfig(phi0_deg=-50.0, noise=0.0, duration=60.0, viscous=law.viscous,
                           quadratic=law.quadratic, dry=law.dry, seed=1)
    _, truth = simulate(cfg)
    amps = truth.turning_points[:, 1]
    amps = amps[np.abs(amps) > math.radians(0.5)]
    rng = np.random.default_rng(8)
    noisy = amps + rng.normal(0.0, math.radians(0.01), len(amps))
    fit = fit_damping(noisy, cfg.g / cfg.length_eq)
    assert fit.terms == terms
    for name in terms:
        assert getattr(fit.law, name) == pytest.approx(getattr(law, name), rel=0.03)


def test_the_tail_ranks_the_laws_the_amplitudes_barely_tell_apart():
    """Viscous decay from 6 deg to 2 deg read to 0.05 deg: viscous and air drag stand within
    TAIL_BIC of each other. The tail's chi^2 is added to the BIC of the laws without dry
    friction near the best, and the lowest sum wins; laws further off, and laws with dry
    friction (their carried motion sticks where a coefficient a little off puts it), are
    not put to it."""
    from pendulum_id.methods.eomfit.damping import TAIL_BIC
    cfg = SimulationConfig(phi0_deg=-6.0, noise=0.0, duration=40.0, viscous=0.03, seed=1)
    _, truth = simulate(cfg)
    amps = truth.turning_points[:, 1]
    amps = amps[np.abs(amps) > math.radians(2.0)]
    rng = np.random.default_rng(3)
    noisy = amps + rng.normal(0.0, math.radians(0.05), len(amps))
    w02 = cfg.g / cfg.length_eq
    plain = fit_damping(noisy, w02)
    assert plain.tail_chi2 == {}
    asked = []

    def tail(laws):
        asked.append(laws)
        # each law's chi^2: 50 for the law the BIC picked, 0 for the others
        return np.array([50.0 if law == plain.law else 0.0 for law in laws])
    tested = fit_damping(noisy, w02, tail=tail)
    assert "dry" not in plain.terms
    near = sorted(k for k, v in plain.bic.items()
                  if v <= min(plain.bic.values()) + TAIL_BIC and "dry" not in k)
    assert any("dry" in k and v <= min(plain.bic.values()) + TAIL_BIC
               for k, v in plain.bic.items())       # near, but not put to the tail
    assert len(near) > 1 and len(asked) == 1 and len(asked[0]) == len(near)
    assert all(law.dry == 0.0 for law in asked[0])
    assert sorted(tested.tail_chi2) == near
    assert tested.tail_chi2[plain.name] == 50.0
    second = min((k for k in near if k != plain.name), key=plain.bic.get)
    assert tested.name == second
    even = fit_damping(noisy, w02, tail=lambda laws: np.zeros(len(laws)))
    assert even.law == plain.law
    # where the best law has dry friction, no law is put to the tail
    _, dry_truth = simulate(SimulationConfig(phi0_deg=-6.0, noise=0.0, duration=40.0,
                                             dry=0.02, seed=1))
    amps_dry = dry_truth.turning_points[:, 1]
    amps_dry = amps_dry[np.abs(amps_dry) > math.radians(1.0)]
    amps_dry = amps_dry + rng.normal(0.0, math.radians(0.01), len(amps_dry))
    asked.clear()
    stuck = fit_damping(amps_dry, w02, tail=tail)
    assert "dry" in stuck.terms and not asked and stuck.tail_chi2 == {}


@pytest.mark.parametrize("seed", range(40))
def test_nnls_by_its_supports_is_scipys(seed):
    """Random problems of 1-4 columns, most with some coefficient held at zero: the same
    solution and residual as scipy.optimize.nnls."""
    from scipy.optimize import nnls as scipy_nnls

    rng = np.random.default_rng(seed)
    n, p = int(rng.integers(4, 200)), int(rng.integers(1, 5))
    A = rng.normal(size=(n, p)) * rng.uniform(0.1, 10.0, p)
    b = A @ rng.normal(size=p) + rng.normal(scale=rng.uniform(0.0, 2.0), size=n)
    x, rnorm = damping_nnls(A, b)
    x_ref, r_ref = scipy_nnls(A, b)
    assert np.all(x >= 0)
    assert_allclose(x, x_ref, rtol=1e-12, atol=1e-13 * float(np.abs(x_ref).max(initial=1.0)))
    assert rnorm == pytest.approx(r_ref, rel=1e-13, abs=1e-13 * float(np.linalg.norm(b)))


def test_a_law_required_to_have_a_term_the_decay_denies_is_no_law():
    """Amplitudes that grow (a swing driven, or windows gone astray) hold no law with a
    viscous term: with one required the fit says so (no law), it does not fail."""
    amps = np.radians(10.0) * 1.01 ** np.arange(12) * (-1.0) ** np.arange(12)
    fit = fit_damping(amps, W0 ** 2, require=("viscous",))
    assert fit.terms == () and fit.law == DampingLaw()
    assert math.isnan(fit.rms_residual)


def test_the_radius_from_the_extremes_of_a_n_alone():
    """radius_from_extremes on a noise-free swing with a gain, a bias and a drift on a_n:
    the slope of the bottoms' a_n against the turning points' leaves them out."""
    cfg = SimulationConfig(duration=60.0, noise=0.0, seed=3, viscous=0.02, scale_n=0.03,
                           bias_n=0.08, bias_drift_n=0.05)
    rec, truth = simulate(cfg)
    w0 = math.sqrt(cfg.g / cfg.length_eq)
    tps = [TurningPoint(float(t), float(a)) for t, a in truth.turning_points]
    r = radius_from_extremes(rec.t, rec.a_n, tps, w0, cfg.g)
    assert r == pytest.approx(cfg.radius, rel=3e-3)


@pytest.fixture(scope="module")
def small_long_swing():
    """Ten minutes of a 4 deg swing at 100 Hz with noise, binned as the fit bins it."""
    cfg = SimulationConfig(duration=600.0, rate=100.0, phi0_deg=4.0, noise=0.03, seed=21,
                           viscous=0.0005)
    rec, truth = simulate(cfg)
    bins = bin_samples(rec.t, rec.a_t, rec.a_n, 0.01)
    return cfg, truth, bins


@pytest.mark.parametrize("omega_error", [5e-4, -5e-4])
def test_the_chain_follows_a_n_where_the_coarse_turning_points_end(small_long_swing,
                                                                   omega_error):
    """Only the first three coarse turning points, and omega0 5e-4 off: predicted blind the
    chain drifts a sixth of a period and more in ten minutes; following a_n's minima
    (PhaseMeter, from PHASE_BLIND_AFTER half swings on: 16 ms of drift by then) every
    turning time stays within 20 ms of the truth (a thirtieth of a half swing), on the
    right side."""
    cfg, truth, bins = small_long_swing
    w0 = math.sqrt(cfg.g / cfg.length_eq) * (1.0 + omega_error)
    tt, ta = truth.turning_points[:, 0], truth.turning_points[:, 1]
    first = [TurningPoint(float(t), float(a)) for t, a in truth.turning_points[:3]]
    t_end = float(truth.t[-1])

    def errors(meter):
        t0, amp = build_chain(first, w0, -cfg.viscous, t_end, meter=meter)
        k = np.searchsorted(tt, t0).clip(1, len(tt) - 1)
        k = np.where(np.abs(tt[k - 1] - t0) < np.abs(tt[k] - t0), k - 1, k)
        return np.abs(t0 - tt[k]), np.sign(amp) == np.sign(ta[k]), len(t0)

    blind, _, _ = errors(None)
    assert blind.max() > math.pi / w0 / 3        # a sixth of a period off: lost
    err, same_side, n = errors(PhaseMeter(bins.t, bins.y_n, bins.count))
    assert n == len(tt)                          # every turning point
    assert err.max() < 0.020
    assert same_side.all()


def test_the_phase_meter_finds_the_minimum_of_a_n():
    """A noise-free a_n = c - D cos(2 pi (t - t_k) / half): the offset to the bit of its
    construction, and no offset where a_n is flat (no swing)."""
    half, t_k = 0.6, 10.0
    t = np.arange(9.0, 11.0, 0.01)
    a_n = 9.8 - 0.02 * np.cos(2 * np.pi * (t - t_k) / half)
    delta, se, swing = PhaseMeter(t, a_n).offset(t_k - 0.05, half)
    assert delta == pytest.approx(0.05, abs=1e-9)
    assert se < 1e-6 and swing == pytest.approx(0.02, rel=1e-9)
    assert PhaseMeter(t, np.full_like(t, 9.8)).offset(t_k, half) is None


def test_the_extremes_all_at_once_are_numpys_quartic_one_by_one():
    """extreme_values against np.polyfit's quartic of each window on its own (its maximum or
    minimum over the middle 40 %): to 1e-9 of a_n, the same windows too short (NaN)."""
    rng = np.random.default_rng(5)
    t = np.cumsum(rng.uniform(0.0015, 0.0025, 40000))
    y = 9.8 - 0.3 * np.cos(10.0 * t) + rng.normal(0, 0.03, len(t))
    centres = np.r_[rng.uniform(0.0, t[-1], 300), -1.0, t[-1] + 1.0]
    half = 0.125
    expected = []
    for c in centres:
        i0, i1 = np.searchsorted(t, [c - half, c + half])
        if i1 - i0 < 9:
            expected.append(np.nan)
            continue
        q = np.polyfit((t[i0:i1] - c) / half, y[i0:i1], 4)
        v = np.polyval(q, np.linspace(-0.4, 0.4, 81))
        expected.append(v.max() if q[2] < 0 else v.min())
    got = extreme_values(t, y, centres, half)
    assert np.isnan(got[-2:]).all()
    assert_allclose(got, expected, rtol=0, atol=1e-9)


def test_an_extreme_read_off_a_curve_over_a_hole_is_none():
    """Samples on one side of the window only (a burst of lost samples over its middle and
    the other side): the quartic's extreme lies far outside what the samples hold, and is
    not taken (a_n read at -313 m/s^2 there made the radius seed's root imaginary). With the
    hole filled the extreme is read."""
    t = np.arange(0.0, 2.0, 0.002)
    y = 9.8 - 0.3 * np.cos(10.0 * t) - 40.0 * (t - 1.0) ** 3
    c, half = 1.0, 0.3
    lost = (t > c - 0.26) & (t < c + 0.3)
    assert np.isnan(extreme_values(t[~lost], y[~lost], np.array([c]), half)[0])
    got = extreme_values(t, y, np.array([c]), half)[0]
    window = np.abs(t - c) < half
    assert y[window].min() <= got <= y[window].max()


def test_delta_at_is_the_exponential_rate_of_a_viscous_swing():
    """A linear viscous swing decays as exp(-b t): delta = -b at small amplitudes."""
    d = delta_at(np.radians([1.0, 2.0]), W0 ** 2, DampingLaw(viscous=0.02))
    assert_allclose(d, -0.02, rtol=2e-3)


# -- the joint fit and the angle estimate on a noise-free pendulum ------------------------------

@pytest.fixture(scope="module")
def clean_fit():
    cfg = SimulationConfig(duration=20.0, noise=0.0, seed=3, viscous=0.02)
    rec, truth = simulate(cfg)
    config = AnalysisConfig(sample_rate=rec.sample_rate, radius=cfg.radius)
    coarse = PaperMethod(coarse_config(config), keep_samples=True)
    coarse.feed(rec.t, rec.a_t, rec.a_n)
    res = coarse.finish()
    t, a_t, a_n = coarse.cleaned_samples()
    return cfg, truth, rec, fit_recording(t, a_t, a_n, rec.sample_rate, cfg.radius, res)


def test_the_globals_share_of_the_windows_covariance_from_its_factors(clean_fit):
    """The factors joint_errors gives: root_j root_k^T is U_j^-1 C_j cov_G C_k^T U_k^-1 for any
    two windows (the share a bias's drift, the gains, omega0^2 leave in a difference of
    amplitudes), and its diagonal what the globals add to each window's own variance."""
    _, _, _, F = clean_fit
    terms = ("viscous",)
    se_local, _, se_own, root = joint_errors(F.state, F.samples, terms)
    S, _, free, Ui, Cx = joint_system(F.state, F.samples, terms)
    cov = np.zeros_like(S)
    cov[np.ix_(free, free)] = np.linalg.inv(S[np.ix_(free, free)])
    UiC = np.einsum("kij,kjb->kib", Ui, Cx)
    for j, k in ((0, 2), (1, len(root) - 1)):
        assert_allclose(root[j] @ root[k].T, UiC[j] @ cov @ UiC[k].T, rtol=1e-6,
                        atol=1e-9 * float(np.abs(UiC[j] @ cov @ UiC[j].T).max()))
    assert_allclose(np.sum(root ** 2, axis=-1), se_local ** 2 - se_own ** 2, rtol=1e-8)


@pytest.mark.parametrize("law", [None, DampingLaw(viscous=0.02, dry=0.5)])
def test_a_trials_cost_then_its_normal_equations_are_one_accumulation_to_the_bit(clean_fit,
                                                                                 law):
    """fit's trials: the cost alone on the full accumulation's grid, then (once taken) the
    normal equations reusing the half swings it was computed on, give the numbers of one
    accumulation with the Jacobian, strong dry friction's bin means included."""
    from pendulum_id.methods.eomfit.fit import KeptSwings, _accumulate
    from pendulum_id.methods.eomfit.motion import strong_dry

    _, _, _, F = clean_fit
    state = F.state if law is None else dataclasses.replace(F.state, law=law)
    assert law is None or strong_dry(state.law, state.w02)
    whole = _accumulate(state, F.samples)
    model = KeptSwings()            # the half swings, and the table they came from
    cost = _accumulate(state, F.samples, want_jac=False, jac_grid=True, keep=model)
    assert model and cost[0] == whole[0]
    np.testing.assert_array_equal(cost[-1], whole[-1])
    np.testing.assert_array_equal(cost[-2], whole[-2])
    for x, y in zip(_accumulate(state, F.samples, model=model), whole):
        np.testing.assert_array_equal(x, y)


def test_an_accumulation_on_threads_is_the_one_on_one_thread_to_the_bit(clean_fit,
                                                                          monkeypatch):
    """The blocks computed on two threads and added up in their order: every array of the
    accumulation as on one thread; numpy's error handling of the caller holds in the
    threads (a swing thrown over the top costs NaN quietly where the fit asks for quiet)."""
    import warnings

    from pendulum_id.methods.eomfit import fit as fit_module

    _, _, _, F = clean_fit
    monkeypatch.setattr(fit_module, "CHUNK", 5)
    monkeypatch.setattr(fit_module, "THREADS_FROM_WINDOWS", 1)
    monkeypatch.setattr(fit_module, "FIT_THREADS", 1)
    one = fit_module._accumulate(F.state, F.samples)
    monkeypatch.setattr(fit_module, "FIT_THREADS", 2)
    two = fit_module._accumulate(F.state, F.samples)
    assert len(fit_module._chunks(F.state.windows)) > 4
    assert one[0] == two[0]
    for x, y in zip(one[1:], two[1:]):
        np.testing.assert_array_equal(x, y)
    w = F.state.windows
    # air drag of 50/rad: the backward half swings, driven, run to inf within a step or two
    thrown = dataclasses.replace(F.state, law=DampingLaw(quadratic=50.0),
                                 windows=Windows(w.t0, np.full(len(w), 3.0), w.start, w.stop,
                                                 w.hold_back))
    with warnings.catch_warnings(), np.errstate(invalid="ignore", over="ignore"):
        warnings.simplefilter("error")
        cost = fit_module._accumulate(thrown, F.samples, want_jac=False)[0]
    assert not np.isfinite(cost)


def test_the_predicted_gain_is_the_quadratic_model_of_the_cost():
    """predicted_gain from the blocks (windows' U, C, the globals' V, a rest's terms) against
    the dense normal equations: 2 dx.b - dx.A.dx, to round-off."""
    from pendulum_id.methods.eomfit.fit import N_GLOBAL, predicted_gain

    rng = np.random.default_rng(8)
    K, m, G = 6, 15, N_GLOBAL
    Jl = rng.normal(size=(K, m, 2))
    Jg = rng.normal(size=(K, m, G))
    r = rng.normal(size=(K, m))
    jr_l, jr_g, rr = rng.normal(), rng.normal(size=G), rng.normal()   # one rest
    U = np.einsum("kmi,kmj->kij", Jl, Jl)
    C = np.einsum("kmi,kma->kia", Jl, Jg)
    V = np.einsum("kma,kmb->ab", Jg, Jg) + np.outer(jr_g, jr_g)
    gl = np.einsum("kmi,km->ki", Jl, r)
    gg = np.einsum("kma,km->a", Jg, r) + jr_g * rr
    rest = [(jr_l * jr_l, jr_l * jr_g, jr_l * rr, np.outer(jr_g, jr_g), jr_g * rr)]
    dL, dG, drest = rng.normal(size=(K, 2)), rng.normal(size=G), [rng.normal()]
    # dense: the unknowns (A_k, t_k ... , globals, the rest's angle)
    J = np.zeros((K * m + 1, 2 * K + G + 1))
    for k in range(K):
        J[k * m:(k + 1) * m, 2 * k:2 * k + 2] = Jl[k]
        J[k * m:(k + 1) * m, 2 * K:2 * K + G] = Jg[k]
    J[-1, 2 * K:2 * K + G], J[-1, -1] = jr_g, jr_l
    res = np.r_[r.ravel(), rr]
    dx = np.r_[dL.ravel(), dG, drest]
    expected = 2 * dx @ (J.T @ res) - dx @ (J.T @ J) @ dx
    assert predicted_gain(U, C, V, gl, gg, rest, dL, dG, drest) == pytest.approx(expected,
                                                                                 rel=1e-12)


def test_fit_recovers_the_pendulum(clean_fit):
    cfg, truth, _, F = clean_fit
    st = F.state
    assert st.w02 == pytest.approx(cfg.g / cfg.length_eq, rel=3e-5)
    # every window's turning point where the truth has it
    tt, ta = truth.turning_points[:, 0], truth.turning_points[:, 1]
    k = np.searchsorted(tt, st.windows.t0)
    near = np.where(np.abs(tt[np.clip(k, 0, len(tt) - 1)] - st.windows.t0)
                    < np.abs(tt[np.clip(k - 1, 0, len(tt) - 1)] - st.windows.t0),
                    np.clip(k, 0, len(tt) - 1), np.clip(k - 1, 0, len(tt) - 1))
    assert_allclose(st.windows.t0, tt[near], atol=2e-4)
    # the scale of the amplitudes is the weakest direction of the fit (docs/design.md §3)
    assert_allclose(np.degrees(st.windows.amp), np.degrees(ta[near]), atol=0.01)
    assert_allclose(np.diag(st.sensor.m), 1.0, atol=1e-3)        # an error-free sensor
    # the biases lie along the fit's weak direction with the gains and the amplitudes' scale:
    # a few mm/s^2 (as the gains to 1e-3 of g) is as far as bins of noise-free samples hold them
    assert_allclose(st.sensor.b, 0.0, atol=5e-3)
    assert F.damping is not None and F.damping.terms == ("viscous",)
    assert F.damping.law.viscous == pytest.approx(cfg.viscous, rel=0.02)


def test_angle_course_between_the_turning_points(clean_fit):
    cfg, truth, rec, F = clean_fit
    t = rec.t
    phi, om, eps = angle_course(F.state, t, F.release_t, None, None, None)
    after = t > cfg.hold + 1.0
    # 2.7e-3 deg with the radius held at the truth; estimated (to 1e-5), 5.2e-3 deg
    assert np.sqrt(np.mean((np.degrees(phi - truth.phi)[after]) ** 2)) < 6e-3
    assert np.max(np.abs(om - truth.omega)[after]) < 1e-3
    # the equation of motion holds along the estimate
    expect = -F.state.w02 * np.sin(phi) - 2 * F.state.law.viscous * om
    assert_allclose(eps[after], expect[after], atol=1e-6)


def test_the_course_block_by_block_is_the_course_at_once_to_the_bit(clean_fit, monkeypatch):
    """angle_course_at (each block integrates only the windows it reaches), in blocks of any
    size, and a Course computed from it: the numbers of angle_course over every sample."""
    cfg, truth, rec, F = clean_fit
    t = rec.t
    whole = np.column_stack(angle_course(F.state, t, F.release_t, -0.5, t[-1] - 3.0, 0.01))
    at = angle_course_at(F.state, F.release_t, -0.5, t[-1] - 3.0, 0.01)
    rng = np.random.default_rng(8)
    edges = np.unique(np.r_[0, rng.integers(1, len(t), 40), len(t)])
    parts = np.vstack([np.column_stack(at(t[i:j])) for i, j in zip(edges[:-1], edges[1:])])
    assert parts.tobytes() == whole.tobytes()
    rows_of = lambda i, j: np.column_stack([t[i:j], *at(t[i:j]), np.zeros(j - i)])  # noqa: E731
    monkeypatch.setattr(result_module, "BLOCK_ROWS", 777)
    course = Course.computed(len(t), rows_of)
    assert len(course) == len(t) and course._source is not None     # not computed by len
    blocks = list(course.blocks())
    assert len(blocks) == -(-len(t) // 777)
    assert np.vstack(blocks)[:, 1:4].tobytes() == whole.tobytes()
    assert course.rows[:, 1:4].tobytes() == whole.tobytes()


def test_in_order_keeps_the_windows_after_every_one_before():
    t0 = np.array([1.0, 2.0, -80.0, 3.0, 2.5, 4.0])
    assert in_order(t0).tolist() == [True, True, False, True, False, True]
    assert in_order(np.array([])).tolist() == []


def _window_subset(state, keep):
    w = state.windows
    return dataclasses.replace(state, windows=Windows(w.t0[keep], w.amp[keep], w.start[keep],
                                                      w.stop[keep], w.hold_back[keep]))


def test_a_window_the_fit_threw_out_of_order_takes_no_part_in_the_course(clean_fit):
    """A window after the stop barely depends on its turning time, and a fit step once threw
    such windows 80 s before the release (bench_sweep #47): the course then held one value
    from their place in the order on, for 20 s of swing."""
    cfg, truth, rec, F = clean_fit
    w = F.state.windows
    thrown = w.t0.copy()
    thrown[-3:] = -80.0
    state = dataclasses.replace(F.state, windows=Windows(thrown, w.amp, w.start, w.stop,
                                                         w.hold_back))
    phi, om, eps = angle_course(state, rec.t, F.release_t, None, None, None)
    ref = angle_course(_window_subset(F.state, np.arange(len(w)) < len(w) - 3), rec.t,
                       F.release_t, None, None, None)
    assert_allclose(phi, ref[0], atol=1e-12)
    assert_allclose(om, ref[1], atol=1e-12)


def test_the_course_past_the_last_window_is_the_motion_carried_on(clean_fit):
    """Past the last fitted window (a swing faded into the noise before it stuck, bench_sweep
    #124: 8 s of it) the course is the identified motion carried on, not the last window's
    course held at the end of its grid."""
    cfg, truth, rec, F = clean_fit
    K = len(F.state.windows)
    short = _window_subset(F.state, np.arange(K) < K - 8)
    t_cut = float(F.state.windows.t0[K - 8])
    span = (rec.t > t_cut) & (rec.t < float(F.state.windows.t0[-1]))
    phi, _, _ = angle_course(propagate(short, float(rec.t[-1])), rec.t, F.release_t, None,
                             None, None)
    assert np.sqrt(np.mean(np.degrees(phi - truth.phi)[span] ** 2)) < 0.01
    held, _, _ = angle_course(short, rec.t, F.release_t, None, None, None)
    assert np.sqrt(np.mean(np.degrees(held - truth.phi)[span] ** 2)) > 1.0   # the old way


def test_a_law_the_amplitudes_cannot_tell_from_it_with_dry_friction_takes_dry_friction():
    """chain.tied_with_dry: a law without dry friction whose BIC is within 2 of the same law
    with dry friction (bench_sweep #124: viscous -35.9, viscous + dry -35.6) is tied; a
    clear difference, a law with dry friction already, or no law is not."""
    from pendulum_id.methods.eomfit.chain import tied_with_dry
    from pendulum_id.methods.eomfit.damping import DampingFit
    law = DampingLaw(viscous=0.087)
    tie = DampingFit(law, ("viscous",), {}, {"none": 96.9, "viscous": -35.86,
                                             "viscous+dry": -35.60, "dry": 58.3}, 0.0)
    assert tied_with_dry(tie)
    clear = DampingFit(law, ("viscous",), {}, {"viscous": -40.0, "viscous+dry": -37.9}, 0.0)
    assert not tied_with_dry(clear)
    dry = DampingFit(DampingLaw(viscous=0.07, dry=0.01), ("viscous", "dry"), {},
                     {"viscous": -35.0, "viscous+dry": -35.6}, 0.0)
    assert not tied_with_dry(dry)
    assert not tied_with_dry(DampingFit(DampingLaw(), (), {}, {}, math.nan))
    quad = DampingFit(DampingLaw(quadratic=0.1), ("quadratic",), {},
                      {"quadratic": -20.0, "quadratic+dry": -19.5}, 0.0)
    assert tied_with_dry(quad)


# --------------------------------------------------------------------------- bins' means

def _solved(law, w02, t):
    """phi and its first three derivatives along a swing from 29 deg, to solve_ivp's
    1e-12."""
    from scipy.integrate import solve_ivp

    def rhs(_, y):
        return [y[1], float(law.acceleration(y[0], y[1], w02, np.sign(y[1])))]

    sol = solve_ivp(rhs, (0.0, float(t[-1])), [math.radians(29.0), 0.0], t_eval=t,
                    rtol=1e-12, atol=1e-14)
    phi, om = sol.y
    acc = law.acceleration(phi, om, w02, np.sign(om))
    jerk = -w02 * np.cos(phi) * om - 2 * law.viscous * acc \
        - 2 * law.quadratic * np.abs(om) * acc
    return phi, om, acc, jerk


def test_the_specific_forces_curvature_is_their_second_derivative():
    from pendulum_id.methods.eomfit.motion import DampingLaw, specific_force_curvature
    g, L, r = 9.80665, 2.0, 2.1
    w02 = g / L
    law = DampingLaw(viscous=0.02, quadratic=0.05)
    h = 1e-3
    t = np.arange(0.0, 6.0, h)
    phi, om, acc, jerk = _solved(law, w02, t)
    f_t, f_n = r * acc + g * np.sin(phi), r * om ** 2 + g * np.cos(phi)
    c_t, c_n = specific_force_curvature(om, acc, jerk, np.sin(phi), np.cos(phi), law, w02, r, g)
    # away from the turning points (quadratic drag: phi'''' steps there)
    away = np.abs(om[1:-1]) > 0.05
    for f, c in ((f_t, c_t), (f_n, c_n)):
        numeric = (f[2:] - 2 * f[1:-1] + f[:-2]) / h ** 2
        assert_allclose(c[1:-1][away], numeric[away], atol=2e-5 * float(np.abs(c).max()))


def test_a_bins_mean_is_its_value_plus_half_its_times_variance_times_the_curvature():
    from pendulum_id.methods.eomfit.motion import DampingLaw, bin_mean_correction
    g, L = 9.80665, 6.17
    r, law, w02 = 1.05 * L, DampingLaw(viscous=0.01), g / L
    t = np.arange(0.0, 20.0, 0.001)
    phi, om, acc, _ = _solved(law, w02, t)
    S = bin_samples(t, r * acc + g * np.sin(phi), r * om ** 2 + g * np.cos(phi), 0.125)
    # the times' variance of a bin of 125 samples 1 ms apart: (125^2 - 1) / 12 ms^2
    assert_allclose(S.var[1:-1], (125 ** 2 - 1) / 12 * 1e-6, rtol=1e-9)
    # bins modelled as values keep none, and the same means
    V = bin_samples(t, r * acc + g * np.sin(phi), r * om ** 2 + g * np.cos(phi), 0.125,
                    time_variance=False)
    assert V.var is None
    for field in ("t", "y_t", "y_n", "count", "span"):
        np.testing.assert_array_equal(getattr(V, field), getattr(S, field))
    p, o, a, j = _solved(law, w02, S.t)
    c_t, c_n = bin_mean_correction(S.var, o, a, j, np.sin(p), np.cos(p), law, w02, r, g)
    value_t, value_n = r * a + g * np.sin(p), r * o ** 2 + g * np.cos(p)
    inner = slice(1, -1)
    for mean, value, c in ((S.y_t, value_t, c_t), (S.y_n, value_n, c_n)):
        off = np.abs(mean - value)[inner].max()          # read as the value at the bin time
        left = np.abs(mean - value - c)[inner].max()     # as the bin's mean
        assert left < 0.01 * off, (off, left)
    assert np.abs(S.y_n - value_n)[inner].max() > 5e-3     # 7e-3 m/s^2: no small thing


def test_a_long_pendulum_in_wide_bins_is_measured_as_in_narrow_ones():
    """A 6 m pendulum (T = 5 s) is fitted in bins of 40 ms (the widest), with the same
    accuracy as in bins of 10 ms (0.0267 against 0.0265 deg RMS: this seed's sensor model
    is the limit, not the bins)."""
    from pendulum_id import analyze
    from pendulum_id.methods.eomfit import chain
    from pendulum_id.sim.evaluate import score
    cfg = SimulationConfig(phi0_deg=-35.0, length_eq=6.0, radius=6.3, viscous=0.01,
                           duration=60.0, rate=500.0, noise=0.01, seed=5)
    rec, truth = simulate(cfg)
    seen, got = [], {}
    original, widest = chain.bin_samples, chain.MAX_BIN_WIDTH

    def spy(t, a_t, a_n, width, raw=None, **kw):
        seen.append(width)
        return original(t, a_t, a_n, width, raw, **kw)

    chain.bin_samples = spy
    try:
        for w in (widest, 0.01):
            chain.MAX_BIN_WIDTH = w
            seen.clear()
            got[w] = score(analyze(rec, radius=cfg.radius), truth)
            assert seen and all(x == pytest.approx(w) for x in seen)
    finally:
        chain.bin_samples, chain.MAX_BIN_WIDTH = original, widest
    wide, narrow = got[widest], got[0.01]
    assert wide["amplitudes"]["found_fraction"] == 1.0
    assert wide["amplitudes"]["rms_deg"] < 0.05 and wide["angle"]["rms_deg"] < 0.05, wide
    assert wide["amplitudes"]["rms_deg"] == pytest.approx(narrow["amplitudes"]["rms_deg"],
                                                          abs=0.002)
    assert wide["angle"]["rms_deg"] == pytest.approx(narrow["angle"]["rms_deg"], abs=0.002)


def test_bins_are_widened_only_where_no_vibration_is_above_the_swing():
    """Bins of 31 ms (a fortieth of a 1.25 s period) for white noise; with vibration at
    30 Hz (which bins of 31 ms would fold to 2 Hz, into the 0.8 Hz swing's band) the narrow
    ones; at 100 Hz a bin of 31 ms would hold 3 samples, fewer than a wide bin holds: the
    narrow ones too."""
    from pendulum_id.methods.eomfit.chain import bin_width
    rate, omega0 = 500.0, 2 * math.pi / 1.25
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 130.0, 1 / rate)
    swing = 3.0 * np.sin(omega0 * t)
    a_t = swing + rng.normal(0.0, 0.03, len(t))
    a_n = 9.8 + 0.5 * np.cos(2 * omega0 * t) + rng.normal(0.0, 0.03, len(t))
    assert bin_width(t, a_t, a_n, rate, omega0, 0.01) == pytest.approx(1.25 / 40)
    vib = 0.1 * np.sin(2 * math.pi * 30.0 * t)
    assert bin_width(t, a_t + vib, a_n + vib, rate, omega0, 0.01) == 0.01
    t100 = t[::5]
    assert bin_width(t100, a_t[::5], a_n[::5], 100.0, omega0, 0.01) == 0.01


def test_a_short_pendulum_in_narrow_bins_is_read_as_bin_means():
    """A 0.1 m pendulum (T = 0.64 s) at 75 deg in the narrow bins (10 ms, T/64, 8 samples):
    a_n's content at 2-4 omega0 averages over a bin by (2 omega0 w)^2 / 24 = 1.6e-3 of it, so
    read as values at the bins' times the amplitudes came out 0.024 deg small at 75 deg and
    0.012 at 17 deg (25 standard errors); read as means, as the wide bins are, they are
    not."""
    from pendulum_id import analyze
    from pendulum_id.methods.eomfit import chain
    from pendulum_id.sim.evaluate import score
    cfg = SimulationConfig(phi0_deg=74.7, length_eq=0.1024, radius=0.0962, viscous=0.03,
                           duration=30.0, rate=807.0, noise=0.001, vibration=0.05,
                           vibration_hz=220.0, seed=11)
    rec, truth = simulate(cfg)
    widths = []
    original = chain.bin_samples

    def spy(t, a_t, a_n, width, raw=None, **kw):
        widths.append((width, kw.get("time_variance", True)))
        return original(t, a_t, a_n, width, raw, **kw)

    chain.bin_samples = spy
    try:
        s = score(analyze(rec, radius=cfg.radius), truth)
    finally:
        chain.bin_samples = original
    assert widths == [(pytest.approx(0.01), True)]       # narrow bins, read as means
    assert s["amplitudes"]["found_fraction"] == 1.0
    assert s["amplitudes"]["rms_deg"] < 0.002 and s["angle"]["rms_deg"] < 0.002, s


def test_the_release_step_is_timed_between_the_samples_it_falls_between():
    """a_t held at 5 m/s^2, then stepping by -2.4 m/s^2 at 1.23456 s and curving on (1 kHz,
    noise 0.02): the step's time is the middle of the interval it falls in, its standard
    deviation that interval over sqrt(12); a release spread over 20 ms (a hand letting go
    slowly), or no step at all, gives none."""
    from pendulum_id.methods.eomfit.chain import release_step
    rng = np.random.default_rng(8)
    t = np.arange(1.0, 1.5, 1e-3) + rng.uniform(-1e-4, 1e-4, 500)
    t_r, noise = 1.23456, 0.02
    after = 5.0 - 2.4 + 3.0 * (t - t_r) ** 2
    a_t = np.where(t < t_r, 5.0, after) + rng.normal(0.0, noise, len(t))
    got = release_step(t, a_t, 1.24, 0.05, noise)
    k = int(np.searchsorted(t, t_r))
    assert got is not None
    assert got[0] == pytest.approx(0.5 * (t[k - 1] + t[k]), abs=1e-12)
    assert got[1] == pytest.approx((t[k] - t[k - 1]) / math.sqrt(12.0), rel=1e-9)
    ramp = np.clip((t - t_r) / 0.02, 0.0, 1.0)
    soft = 5.0 - 2.4 * ramp + rng.normal(0.0, noise, len(t))
    assert release_step(t, soft, 1.24, 0.05, noise) is None
    flat = 5.0 + rng.normal(0.0, noise, len(t))
    assert release_step(t, flat, 1.24, 0.05, noise) is None


def test_the_release_step_is_timed_on_a_slow_logger_too():
    """At 74 Hz the 50 ms about the coarse release hold 7 samples, short of the five a side
    the step needs: the span reaches six intervals there (chain.step_span) and the step of
    a_t is timed between the samples it falls between; at 500 Hz the span stays 50 ms."""
    from pendulum_id.methods.eomfit.chain import RAW_AROUND_RELEASE, release_step, step_span
    assert step_span(500.0) == RAW_AROUND_RELEASE
    assert step_span(74.0) == pytest.approx(6.0 / 74.0)
    rng = np.random.default_rng(9)
    t = 2.0 + np.arange(0, 80) / 74.0 + rng.uniform(-1.3e-3, 1.3e-3, 80)
    t_r, noise = 2.5672, 0.02
    a_t = np.where(t < t_r, -8.0, 1.6 - 3.0 * (t - t_r) ** 2) + rng.normal(0.0, noise, len(t))
    assert release_step(t, a_t, 2.58, RAW_AROUND_RELEASE, noise) is None     # 7 samples
    got = release_step(t, a_t, 2.58, step_span(74.0), noise)
    k = int(np.searchsorted(t, t_r))
    assert got is not None
    assert got[0] == pytest.approx(0.5 * (t[k - 1] + t[k]), abs=1e-12)


def test_a_short_rest_at_the_start_is_told_from_a_turning_point():
    """Held at 40 deg for 0.25 s (a_t = g sin(phi0), a_n = g cos(phi0), eq. 1), then a gap of
    0.3 s and a swing: the release is the first sample after the rest. The same a_n at a
    turning point of a swing the data start in has a_t = (1 - r/L_eq) g sin(A) (eq. 3 with
    phi'' = -omega0^2 sin(A)): no rest. Where r/L_eq is near 0 the two look alike: no rest."""
    from pendulum_id.methods.eomfit.chain import rest_at_start
    g, phi0, ratio = 9.80665, math.radians(40.0), 0.8
    rng = np.random.default_rng(4)
    t = np.r_[np.arange(0.0, 0.25, 0.01), np.arange(0.55, 3.0, 0.01)]
    swing = t >= 0.55
    a_t = np.where(swing, g * math.sin(phi0) * np.cos(3.1 * (t - 0.4)), g * math.sin(phi0))
    a_n = np.where(swing, g * math.cos(phi0) + 2.0 * np.sin(3.1 * (t - 0.4)) ** 2,
                   g * math.cos(phi0))
    a_t, a_n = a_t + rng.normal(0, 0.02, len(t)), a_n + rng.normal(0, 0.02, len(t))
    assert rest_at_start(t, a_t, a_n, 0.3, ratio, g) == pytest.approx(0.55)
    turning = np.where(swing, a_t, (1.0 - ratio) * a_t)
    assert rest_at_start(t, turning, a_n, 0.3, ratio, g) is None
    assert rest_at_start(t, a_t, a_n, 0.3, 0.05, g) is None
    cut = (t < 0.075) | swing                   # 8 samples of rest: 0.07 s, under 0.1 s
    assert rest_at_start(t[cut], a_t[cut], a_n[cut], 0.3, ratio, g) is None


def test_the_release_term_holds_the_scale_of_a_large_release_under_air_drag():
    """A 50.6 deg release of a 5.25 m pendulum under air drag (c 0.173 /rad), 995 Hz: the step
    of a_t at the release (9.9 m/s^2, a hundred times the noise) fell two samples off the
    model's, where the normal equations see no slope, and the amplitudes' scale slid along
    the law (every amplitude 1 % large, 0.12 deg RMS). With the release's time a term of the
    fit (the step timed from the samples) the amplitudes are 0.007 deg off."""
    from pendulum_id import analyze
    from pendulum_id.methods.eomfit import method
    from pendulum_id.sim.evaluate import score
    cfg = SimulationConfig(phi0_deg=50.6175, length_eq=5.2514, radius=6.7841, viscous=0.0,
                           quadratic=0.17341, hold=1.2738, duration=130.0, rate=995.0,
                           noise=0.0784, bias_t=-0.05, bias_n=0.06, scale_t=0.028,
                           scale_n=0.032, misalignment_deg=-1.95, seed=139)
    rec, truth = simulate(cfg)
    fits = []
    original = method.fit_from

    def keep(start, progress=None):
        fits.append(original(start, progress))
        return fits[-1]

    method.fit_from = keep
    try:
        s = score(analyze(rec, radius=cfg.radius), truth)
    finally:
        method.fit_from = original
    assert s["amplitudes"]["found_fraction"] == 1.0
    assert s["amplitudes"]["rms_deg"] < 0.01 and s["angle"]["rms_deg"] < 0.01, s
    seen = fits[-1].state.release_seen
    assert seen is not None and abs(seen[0] - cfg.hold) < 1.0 / cfg.rate
    assert seen[1] == pytest.approx(1.0 / cfg.rate / math.sqrt(12.0), rel=0.01)


def test_an_implausible_sensor_model_is_told():
    """Gains or cross-talk more than 0.2 from the ideal sensor's beyond the turn of the mount
    (chain.mount_turn): a warning naming the worst one and its value; none for a mount 5 %
    off and turned by 3 deg, nor for one turned by 15 deg (its axes read 0.26 of each
    other, as a mount turned so does: it was told implausible)."""
    from pendulum_id.methods.eomfit.chain import mount_turn
    from pendulum_id.methods.eomfit.method import sensor_warnings
    (w,) = sensor_warnings(np.array([[0.503, 0.017], [0.071, 0.229]]))
    assert "a_n's gain 0.227 beyond the mount's turn of 4.2 deg, 0.77 from the ideal" in w
    assert "not to be trusted" in w
    (w,) = sensor_warnings(np.array([[1.0, -0.5], [0.0, 1.0]]))     # a shear, no turn
    assert "the axes' cross-talk -0.243 beyond the mount's turn of 14.0 deg" in w
    for deg in (3.0, 15.0, -15.0):
        c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
        m = np.array([[1.05 * c, -1.05 * s], [0.95 * s, 0.95 * c]])
        assert sensor_warnings(m) == []
        alpha, rest = mount_turn(m)
        assert math.degrees(alpha) == pytest.approx(deg, abs=0.1)
        # the gains on the diagonal; off it, what gains on a turned mount leave: (1.05 -
        # 0.95) sin(2 alpha) / 4 at most
        np.testing.assert_allclose(np.diag(rest), [1.05, 0.95], atol=0.01)
        assert abs(rest[0, 1]) < 0.03 and rest[0, 1] == pytest.approx(rest[1, 0], abs=1e-12)


def test_a_gap_over_the_release_is_told():
    """Samples every 10 ms with 0.69 s lost before the release the coarse pass saw (the first
    sample after the gap): a warning naming the gap; none without it, nor for a gap of less
    than a quarter period, nor for one more than a period from the release."""
    t = np.arange(0.0, 10.0, 0.01)
    lost = np.delete(t, np.flatnonzero((t > 0.78) & (t < 1.47)))
    (w,) = release_gap_warnings(lost, 1.47, 0.956)
    assert "a gap of 0.69 s at the release (0.78 to 1.47 s)" in w
    assert release_gap_warnings(t, 1.47, 0.956) == []
    assert release_gap_warnings(lost, 1.47, 4.0) == []           # 0.69 s < a quarter of 4 s
    assert release_gap_warnings(lost, 5.0, 0.956) == []
    assert release_gap_warnings(lost, None, 0.956) == []
    # the release seen 0.5 s after the gap (the rest before it), or a gap after the release
    assert release_gap_warnings(lost, 1.97, 0.956) == []
    assert release_gap_warnings(lost, 0.5, 0.956) == []


def _released_in_a_gap(gap: tuple[float, float]):
    """A 15 deg release of a 0.227 m pendulum at 0.886 s (r/L_eq 0.81, air drag, dry
    friction and viscous damping, sensor errors of 5 %), 40 s at 190.5 Hz, the samples of
    ``gap`` lost: the config, the recording and the truth."""
    cfg = SimulationConfig(phi0_deg=-15.0, length_eq=0.227, radius=0.183, viscous=0.077,
                           quadratic=0.064, dry=0.037, hold=0.886, duration=40.0, rate=190.5,
                           noise=0.04, bias_t=-0.05, bias_n=-0.08, scale_t=-0.043,
                           scale_n=0.048, misalignment_deg=-4.8, seed=5)
    rec, truth = simulate(cfg)
    keep = (rec.t < gap[0]) | (rec.t > gap[1])
    return cfg, Recording(rec.t[keep], rec.a_t[keep], rec.a_n[keep], rec.sample_rate,
                          dict(rec.meta)), truth


@pytest.mark.parametrize("gap, radius, hidden", [((0.78, 1.48), None, 1),
                                                 ((0.78, 1.48), 0.183, 1),
                                                 ((0.30, 1.70), 0.183, 2),
                                                 ((0.50, 1.00), None, 0)])
def test_a_release_hidden_in_a_gap_is_counted_from_the_samples_after_it(gap, radius, hidden):
    """A 15 deg release of a 0.227 m pendulum (r/L_eq 0.81, air drag, dry friction and
    viscous damping, sensor errors of 5 %) inside a gap of the data. Where the gap hides the
    first turning point the coarse pass puts the release at the first sample after it, one
    half swing (two where it misses the first turning point after the gap too) late: every
    side then turns, and the fit met a_t with a radius beyond the centre of oscillation
    (0.271 m, the angle 6.7 deg RMS off, with the radius given or not). The fit with the
    half swings the gap hid meets the samples better and is kept (its note says where it
    puts the release); where the gap hides the release alone, the first count stands."""
    from pendulum_id import analyze
    from pendulum_id.sim.evaluate import score
    cfg, rec, truth = _released_in_a_gap(gap)
    res = analyze(rec, radius=radius)
    s = score(res, truth)
    assert s["amplitudes"]["found_fraction"] > 0.85
    assert s["amplitudes"]["rms_deg"] < 0.1 and s["angle"]["rms_deg"] < 0.1, s
    assert res.details["radius"]["used_m"] == pytest.approx(cfg.radius, rel=0.01)
    notes = [w for w in res.warnings if w.startswith("the release fell in a gap")]
    if hidden:
        (note,) = notes
        assert f"{hidden} half swing" in note
        t_rel = float(re.search(r"at about ([0-9.]+) s", note).group(1))
        assert t_rel == pytest.approx(cfg.hold, abs=0.02)
    else:
        assert notes == []


def test_a_hidden_count_the_samples_cannot_take_leaves_the_first_fit(monkeypatch):
    """Where the fit with half swings hidden in the gap cannot be made (here every such fit
    raises NoSwingError), the analysis goes on with the fit already made: a result, the
    gap's warning, no note of a count taken."""
    from pendulum_id import analyze
    from pendulum_id.core.errors import NoSwingError
    from pendulum_id.methods.eomfit import chain
    _, rec, _ = _released_in_a_gap((0.78, 1.48))
    tried = []

    def cannot(start, progress=None):
        tried.append(len(start.state.windows))
        raise NoSwingError("no fit under this count")

    monkeypatch.setattr(chain, "fit_from", cannot)
    res = analyze(rec, radius=0.183)
    assert len(tried) == 1          # one half swing hidden (two: the release before the gap)
    assert any(w.startswith("the data have a gap of 0.70 s at the release") for w in res.warnings)
    assert not any(w.startswith("the release fell in a gap") for w in res.warnings)
    assert len(res.turning_points) > 10


def test_a_mend_whose_restarts_the_fit_takes_back_is_one_round(clean_fit, monkeypatch):
    """Windows restarted a little off (as predictions under a law not yet identified put
    them) are taken back by the fit to the chain it had: the round gained nothing, and
    another would only restart them again (fewer each time, as the chain's predictions
    fell: the repairs' own stop never came). The mend stops after one fit."""
    from pendulum_id.methods.eomfit import chain

    _, _, _, F = clean_fit
    samples = F.samples
    before, rep0 = chain.fit(F.state, samples, max_iter=3)
    fits, restarted = [], iter((6, 5, 4, 3))
    original_fit = chain.fit

    def counted(*args, **kwargs):
        fits.append(kwargs.get("max_iter"))
        return original_fit(*args, **kwargs)

    def repair(state, rep, law=None):
        n = next(restarted)
        amp = state.windows.amp.copy()
        amp[1:1 + n] *= 1.003               # 0.01-0.05 deg off: in the fit's reach
        w = state.windows
        return dataclasses.replace(state, windows=Windows(w.t0, amp, w.start, w.stop,
                                                          w.hold_back)), n

    monkeypatch.setattr(chain, "fit", counted)
    monkeypatch.setattr(chain, "repair_chain", repair)
    after, rep = chain.mend_chain(before, rep0, samples, F.release_t, None, rounds=4,
                                  max_iter=10)
    assert fits == [10]
    assert rep.cost < rep0.cost * (1.0 + chain.MEND_GAIN)
    assert_allclose(after.windows.amp, before.windows.amp, atol=math.radians(0.01))


def test_compiled_loops_that_do_not_give_numpys_numbers_are_not_used(monkeypatch):
    """The compiled loops are taken only where they give numpy's numbers to the bit on a
    probe when they load, and not where they fail to compile: numpy runs then."""
    from pendulum_id.methods.eomfit import motion

    if motion.compiled_kernels() is None:
        pytest.skip("numba is not installed (the [fast] extra)")
    kernels = motion.compiled_kernels()
    original = kernels.integrate_half_swings

    def off_by_a_bit(*args):
        phi, *rest = original(*args)
        return (np.nextafter(phi, np.inf), *rest)

    def failing(*args):
        raise RuntimeError("no LLVM target here")

    try:
        for stand_in in (off_by_a_bit, failing):
            monkeypatch.setattr(kernels, "integrate_half_swings", stand_in)
            motion.compiled_kernels.cache_clear()
            assert motion.compiled_kernels() is None
        monkeypatch.undo()
        motion.compiled_kernels.cache_clear()
        assert motion.compiled_kernels() is kernels
    finally:
        motion.compiled_kernels.cache_clear()


def test_the_fit_runs_blas_on_one_thread_and_gives_the_thread_back():
    """Inside one_blas_thread BLAS runs on one thread (threadpoolctl), after it on as many
    as before; the fit's numbers do not depend on it."""
    threadpoolctl = pytest.importorskip("threadpoolctl")
    from pendulum_id.methods.eomfit.fit import one_blas_thread

    def blas_threads():
        return [p["num_threads"] for p in threadpoolctl.threadpool_info()
                if p["user_api"] == "blas"]

    before = blas_threads()
    with one_blas_thread():
        assert set(blas_threads()) <= {1}
    assert blas_threads() == before


def test_a_swing_left_in_the_readings_is_told_from_noise_of_any_colour():
    """stop.swing_left: a_t swinging at omega and a_n at twice it, 0.4 of the noise each,
    in blocks of their own phase, is a swing left; white noise alone is none, and nor is
    noise far stronger at the slow frequencies than the white noise the fit assumes (the
    control frequencies carry it as well). block_power of a sinusoid at the frequency
    fitted, each block with its own phase and mean, is the whole of its sum of squares."""
    from pendulum_id.methods.eomfit.stop import block_power, swing_left
    rng = np.random.default_rng(12)
    omega, sigma = 2.0 * math.pi / 1.2, np.array([0.05, 0.05])
    t = np.arange(0.0, 40.0, 0.01)
    count = np.ones(len(t))
    block = (t // 4.8).astype(np.int64)
    phase = rng.uniform(0, 2 * math.pi, block.max() + 1)[block]
    z = 0.3 + 0.02 * np.sin(omega * t + phase)
    w = np.full(len(t), 4.0)
    expected = sum(float(np.sum(w[block == b] * (z[block == b] - z[block == b].mean()) ** 2))
                   for b in range(block.max() + 1))
    assert block_power(t, z, w, block, omega) == pytest.approx(expected, rel=1e-9)
    noise = lambda: rng.normal(0.0, 0.05, len(t))                          # noqa: E731
    swing_t = 0.02 * np.sin(omega * t + phase)
    swing_n = 0.02 * np.sin(2 * omega * t + 2 * phase)
    assert swing_left(t, swing_t + noise(), swing_n + noise(), count, omega, sigma)
    assert not swing_left(t, noise(), noise(), count, omega, sigma)
    # slow noise: white noise smoothed over 0.3 s, then raised to the white level's 3 times
    slow = lambda: 3.0 * np.convolve(noise(), np.ones(30) / math.sqrt(30), "same")  # noqa: E731
    assert not swing_left(t, slow(), slow(), count, omega, sigma)


def test_a_fit_whose_every_trial_is_refused_has_not_converged(clean_fit, monkeypatch):
    """Where the cost rises at every trial of a step however far the damping goes (a few
    windows thrown across their neighbours' side block the step of all the others), the fit
    stops on the refusals and says it has not converged; where a step gains next to
    nothing, it has."""
    from pendulum_id.methods.eomfit import fit as fit_module

    _, _, _, F = clean_fit
    state = dataclasses.replace(F.state, windows=F.state.windows.take(slice(0, 12)))
    moved = dataclasses.replace(state, w02=state.w02 * 1.001)     # a step away from the minimum
    done, rep = fit_module.fit(moved, F.samples, max_iter=10)
    assert rep.converged and not rep.refused
    assert done.w02 == pytest.approx(state.w02, rel=1e-5)
    real = fit_module._accumulate
    calls = []

    def dearer(st, samples, want_jac=True, *args, **kwargs):
        acc = real(st, samples, want_jac, *args, **kwargs)
        if want_jac:
            return acc
        calls.append(1)                 # a trial's cost alone: every one far dearer
        return (acc[0] + 1e12, *acc[1:])

    monkeypatch.setattr(fit_module, "_accumulate", dearer)
    stuck, rep = fit_module.fit(moved, F.samples, max_iter=10)
    assert rep.refused and not rep.converged
    assert rep.iterations == 1 and len(calls) == 8          # the eight trials of one step
    assert stuck.w02 == moved.w02                             # nothing taken


def test_the_datas_radius_is_the_fits_with_the_weighed_prior_taken_out():
    """weighed_prior widens the prior by 1/sqrt(weight); data_radius inverts the
    precision-weighted mean: the data's 0.5 +- 0.01 m with a prior 0.4 +- 0.02 fit as 0.48
    +- sqrt(1/12500); a prior the data tell worse than gives None; contradicts needs
    RADIUS_Z standard errors and RADIUS_REL of the radius given; a first estimate nearer
    the radius given than the data's does not side with the data (bench_sweep --seed 3
    #139: the shape 2.74 m, given 2.71, the fit's 3.14), none says nothing against them."""
    assert weighed_prior((0.4, 0.004), 0.25) == pytest.approx((0.4, 0.008))
    assert weighed_prior(None, 0.25) is None
    r_d, se_d = data_radius(0.48, math.sqrt(1.0 / 12500.0), (0.4, 0.02))
    assert r_d == pytest.approx(0.5, rel=1e-12) and se_d == pytest.approx(0.01, rel=1e-12)
    assert data_radius(0.41, 0.0039, (0.4, 0.004)) is None
    assert data_radius(0.41, 0.0039, None) == (0.41, 0.0039)
    assert contradicts(0.409, (0.506, 0.012))
    assert not contradicts(0.42, (0.425, 0.001))         # 5 se, but 1.2 % of it
    assert not contradicts(0.42, (0.46, 0.011))          # 10 %, but 3.6 se
    assert not sides_with(2.74, 3.14, 2.71) and sides_with(6.74, 7.15, 6.17)
    assert sides_with(None, 0.506, 0.409)


def test_the_sensor_models_offsets_bend_over_the_recording():
    """y = M f + b + d s + c (s^2 - 1/3): the readings and back, exactly; the bend is zero on
    average over the recording (s uniform on -1 .. 1) and leaves b and d their meaning."""
    from pendulum_id.methods.eomfit.fit import SensorModel
    sm = SensorModel(np.array([[1.02, 0.01], [-0.01, 0.98]]), np.array([0.05, -0.03]),
                     np.array([0.01, 0.02]), t_mid=60.0, t_half=60.0, c=np.array([0.004, -0.02]))
    t = np.array([0.0, 30.0, 60.0, 120.0])
    s = (t - 60.0) / 60.0
    u = s * s - 1.0 / 3.0
    y_t, y_n = sm.apply(1.0, 9.0, t)
    np.testing.assert_allclose(y_t, 1.02 + 0.09 + 0.05 + 0.01 * s + 0.004 * u, rtol=1e-15)
    np.testing.assert_allclose(y_n, -0.01 + 8.82 - 0.03 + 0.02 * s - 0.02 * u, rtol=1e-15)
    f_t, f_n = sm.invert(y_t, y_n, t)
    np.testing.assert_allclose(f_t, 1.0, rtol=1e-13)
    np.testing.assert_allclose(f_n, 9.0, rtol=1e-13)
    v = sm.vector()
    assert len(v) == 10
    back = SensorModel.from_vector(v, 60.0, 60.0)
    np.testing.assert_array_equal(back.c, sm.c)
    tt = np.linspace(0.0, 120.0, 100001)
    from pendulum_id.core.physics import bend_basis
    assert abs(np.mean(bend_basis(sm.s(tt)))) < 1e-4
