"""Equations 1-6 and the sensor model against hand-computed values."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from pendulum_id.core import physics as ph

G = ph.STANDARD_GRAVITY


def test_eq1_static_angle():
    assert ph.static_angle(G * math.sin(math.radians(30)), G * math.cos(math.radians(30))) \
        == pytest.approx(math.radians(30), abs=1e-15)
    assert ph.static_angle(-1.0, 1.0) == pytest.approx(-math.pi / 4, abs=1e-15)


def test_eq2_bottom_angular_velocity():
    # a_n = g + r*phi'^2 with r = 0.5, phi' = 2 -> a_n = g + 2
    assert ph.bottom_angular_velocity(G + 2.0, 0.5) == pytest.approx(2.0, rel=1e-14)
    assert ph.bottom_angular_velocity(G - 0.1, 0.5) == 0.0      # noise below g reads 0


def test_eq3_turning_point_amplitude():
    assert ph.turning_point_amplitude(G / 2) == pytest.approx(math.pi / 3, rel=1e-14)
    assert ph.turning_point_amplitude(G) == 0.0
    assert ph.turning_point_amplitude(1.2 * G) == 0.0           # clipped, not NaN


def test_eq4_angular_frequency():
    assert ph.angular_frequency(2.0) == pytest.approx(math.pi, rel=1e-15)
    # the paper's Table 2 period T = 1.2507 s gives 2*pi/T = 5.023735 rad/s by eq. 4 (the
    # paper prints 5.0273, which is not 2*pi/1.2507; we follow the equation)
    assert ph.angular_frequency(1.2507) == pytest.approx(5.023735, abs=1e-6)


def test_eq5_damping_paper_and_exact():
    # ln(1 - (10 - 8)/8)/2 = ln(0.75)/2
    assert ph.damping_paper(10.0, 8.0, 2.0) == pytest.approx(-0.14384103622589045, rel=1e-14)
    assert ph.damping_exact(10.0, 8.0, 2.0) == pytest.approx(math.log(0.8) / 2, rel=1e-14)
    # signs of the amplitudes do not matter, only their magnitudes
    assert ph.damping_paper(-10.0, -8.0, 2.0) == ph.damping_paper(10.0, 8.0, 2.0)
    # eq. 5 agrees with the exact decrement to first order
    d_exact = -0.019
    phi1, T = 0.5, 1.25
    phi2 = phi1 * math.exp(d_exact * T)
    assert ph.damping_paper(phi1, phi2, T) == pytest.approx(d_exact, rel=0.03)


def test_eq6_prediction_error():
    assert ph.prediction_error(5.0, 4.5) == pytest.approx(0.5)
    assert ph.predicted_next_amplitude(0.5, 1.25, -0.02) == pytest.approx(
        -0.5 * math.exp(-0.02 * 0.625), rel=1e-15)


def test_damped_course_and_derivatives():
    amp, w, d = 0.6, 5.0, -0.02
    phi, om, eps = ph.damped_course(0.0, amp, w, d)
    assert phi == pytest.approx(amp)
    assert om == pytest.approx(d * amp)
    assert eps == pytest.approx((d * d - w * w) * amp)
    tau = np.linspace(0, 2, 2001)
    phi, om, eps = ph.damped_course(tau, amp, w, d)
    h = tau[1] - tau[0]
    assert_allclose(np.gradient(phi, h)[5:-5], om[5:-5], atol=1e-4)
    assert_allclose(np.gradient(om, h)[5:-5], eps[5:-5], atol=1e-3)


def test_specific_force_measurement_equations():
    a_t, a_n = ph.specific_force(0.0, 2.0, 0.0, 0.5)
    assert a_t == pytest.approx(0.0) and a_n == pytest.approx(G + 2.0)
    a_t, a_n = ph.specific_force(math.radians(90), 0.0, 1.0, 0.5)
    assert a_t == pytest.approx(0.5 + G) and a_n == pytest.approx(0.0, abs=1e-12)


def test_turned_axes_read_a_rotation_and_turn_back():
    a_t, a_n = ph.turned_axes(1.0, 0.0, math.radians(30.0))
    assert a_t == pytest.approx(math.sqrt(3) / 2) and a_n == pytest.approx(-0.5)
    a_t, a_n = ph.turned_axes(0.0, G, math.radians(30.0))     # at rest: a_t reads g sin(30)
    assert a_t == pytest.approx(G / 2) and a_n == pytest.approx(G * math.sqrt(3) / 2)
    x = np.array([0.3, -1.2, 4.0]), np.array([9.7, 10.4, 8.1])
    back = ph.turned_axes(*ph.turned_axes(*x, 0.2), -0.2)
    assert_allclose(back, x, rtol=1e-14)
    m = ph.axes_turn(math.radians(30.0))
    assert_allclose(m @ [0.0, G], ph.turned_axes(0.0, G, math.radians(30.0)), rtol=1e-15)


def test_normal_rise_from_turn_to_bottom():
    """g cos(A) at the turn (eq. 3), g (1 + 2 r/L (1 - cos A)) at the bottom (eq. 2)."""
    a, ratio = math.radians(60.0), 0.5
    bottom = G + ratio * 2.0 * G * (1.0 - math.cos(a))       # r phi'^2 + g, phi'^2 by energy
    assert ph.normal_rise(a, ratio) == pytest.approx(bottom - G * math.cos(a), rel=1e-15)
    assert ph.normal_rise(a, ratio) == pytest.approx(G, rel=1e-15)       # 0.5 * 2 = 1
    assert ph.normal_rise(0.0, 3.0) == 0.0


def test_tangential_sign_and_equivalent_length():
    assert ph.tangential_sign(0.42, 0.388) == -1        # the paper's pendulum
    assert ph.tangential_sign(0.30, 0.388) == 1
    assert ph.equivalent_length(math.sqrt(G / 0.388)) == pytest.approx(0.388, rel=1e-14)


def test_period_amplitude_factor():
    assert ph.period_amplitude_factor(0.0) == 1.0
    assert ph.period_amplitude_factor(0.5) == pytest.approx(1 + 0.25 / 16 + 11 * 0.0625 / 3072)
    # about +3 % at 40 degrees (docs/design.md §2)
    assert ph.period_amplitude_factor(math.radians(40)) == pytest.approx(1.0313, abs=5e-4)


def test_exact_period_factor_is_the_elliptic_integral():
    """2 K(sin^2(A/2))/pi from scipy's K at 0-179 deg; the series' value at small angles;
    large near the top."""
    from scipy.special import ellipk
    a = np.radians([0.0, 5.0, 40.0, 90.0, 150.0, 179.0])
    np.testing.assert_allclose(ph.exact_period_factor(a),
                               2 * ellipk(np.sin(a / 2) ** 2) / np.pi, rtol=1e-13)
    assert ph.exact_period_factor(0.1) == pytest.approx(ph.period_amplitude_factor(0.1),
                                                        rel=1e-8)
    assert ph.exact_period_factor(-math.radians(150.0)) == ph.exact_period_factor(
        math.radians(150.0))
    assert ph.exact_period_factor(math.radians(179.9)) > 5.0


def test_periods_of_a_release_near_the_top_are_no_scatter_to_warn_of():
    """A 150 deg release: its periods run from 1.76 T0 down to T0 (the amplitude decays), no
    scatter for implausible() to warn of once each is taken over T/T0 at its amplitude; the
    same periods with amplitudes of 10 deg would be."""
    from pendulum_id.core.records import Period
    from pendulum_id.core.result import Result
    from pendulum_id.methods.base import implausible
    amps = np.radians(np.linspace(150.0, 60.0, 12))
    T0 = 1.5
    def periods(a):
        return [Period(t=float(k), side="left" if k % 2 else "right",
                       period=float(T0 * ph.exact_period_factor(amps[k + 1])), delta=-0.01,
                       amplitude1=float(a[k]), amplitude2=float(a[k + 2]))
                for k in range(len(amps) - 2)]
    res = Result.__new__(Result)
    res.periods = periods(amps)
    res.table2 = {"period_s": {"average": T0}, "delta_per_s": {"average": -0.01}}
    assert implausible(res) == []
    res.periods = periods(np.full(len(amps), math.radians(10.0)))
    assert any(w.startswith("the periods found scatter") for w in implausible(res))


def test_counts_conversion():
    assert_allclose(ph.counts_to_acceleration([2048, 2304, 1792]), [0.0, G, -G], rtol=1e-15)
    assert_allclose(ph.acceleration_to_counts([0.0, G, -G, 100 * G]), [2048, 2304, 1792, 4095])


# -- the figures people quote (issue 16) -----------------------------------------------------------

def test_damping_figures_against_hand_computed_values():
    from pendulum_id.core.physics import damping_figures
    delta, T, d_se, T_se = -0.02, 1.25, 0.001, 0.0005
    f = damping_figures(delta, T, d_se, T_se)
    lam = 0.025                                             # -delta T
    zeta = lam / math.sqrt(4 * math.pi ** 2 + lam ** 2)     # 0.0039788...
    assert f["log_decrement"] == pytest.approx(lam, rel=1e-12)
    assert f["damping_ratio"] == pytest.approx(zeta, rel=1e-12)
    assert f["damping_ratio"] == pytest.approx(0.003978842, rel=1e-6)
    assert f["quality_factor"] == pytest.approx(1 / (2 * zeta), rel=1e-12)
    assert f["quality_factor"] == pytest.approx(125.66470, rel=1e-6)
    assert f["tau_s"] == pytest.approx(50.0, rel=1e-12)
    lam_se = math.hypot(T * d_se, delta * T_se)              # 0.0012500...
    assert f["log_decrement_se"] == pytest.approx(lam_se, rel=1e-12)
    zeta_se = 4 * math.pi ** 2 / (4 * math.pi ** 2 + lam ** 2) ** 1.5 * lam_se
    assert f["damping_ratio_se"] == pytest.approx(zeta_se, rel=1e-12)
    assert f["quality_factor_se"] == pytest.approx(zeta_se / (2 * zeta ** 2), rel=1e-12)
    assert f["tau_se_s"] == pytest.approx(d_se / delta ** 2, rel=1e-12)      # 2.5 s
    assert damping_figures(delta, T)["damping_ratio_se"] is None


def test_gravity_from_a_length():
    from pendulum_id.core.physics import gravity_from_length
    g, se = gravity_from_length(0.388, 2 * math.pi * math.sqrt(0.388 / 9.80665), 1e-4)
    assert g == pytest.approx(9.80665, rel=1e-12)
    assert se == pytest.approx(2 * 9.80665 * 1e-4 / (2 * math.pi * math.sqrt(0.388 / 9.80665)),
                               rel=1e-9)
    assert gravity_from_length(1.0, 2.0)[1] is None
