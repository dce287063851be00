"""The improved method's coarse pass tuned to the pendulum (methods/eomfit/coarse.py) and the
seeds it gives the fit (chain.a_n_extremes, reread_amplitudes, shape_radii): the swing's
frequency from one spectrum, the filter's response and delay against their closed forms, and
recordings the untuned coarse pass refused (vibration beside a slow swing at a low rate, a
sensor at the centre of oscillation, samples lost before the release, a swing that hardly
decays with no radius given)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.signal import freqz

from pendulum_id import analyze
from pendulum_id.core.config import AnalysisConfig
from pendulum_id.core.records import TurningPoint
from pendulum_id.methods.eomfit.chain import (
    Extremes,
    a_n_extremes,
    shape_radii,
    radius_seed,
    reread_amplitudes,
    turn_matters,
)
from pendulum_id.methods.eomfit.coarse import (
    COARSE_R,
    TURN_REST,
    coarse_config,
    gap_filled,
    line_contrast,
    periods_agree,
    release_is_a_turn,
    smoother_delay,
    smoother_gain,
    smoother_response,
    swing_beyond_release,
    swing_tuning,
    tangential_extremes,
)
from pendulum_id.methods.paper.events import ReleaseDetector
from pendulum_id.methods.paper.kalman import scalar_kalman
from pendulum_id.methods.paper.stream import PaperMethod
from pendulum_id.sim.simulate import SimulationConfig, simulate

G = 9.80665


def frequency(cfg: SimulationConfig) -> float:
    return math.sqrt(cfg.g / cfg.length_eq) / (2.0 * math.pi)


# -- the filter ---------------------------------------------------------------------------------

def test_the_smoother_gain_is_the_kalman_filters_steady_gain():
    q = COARSE_R * (2 * math.pi * 3.0 / 200.0) ** 2
    # the filter's gain after many steps: a step of 1 from 0 moves it by k at the last sample
    z = np.r_[np.zeros(2000), 1.0]
    k = scalar_kalman(z, q, COARSE_R, x0=0.0, p0=COARSE_R)[-1]
    assert smoother_gain(3.0, 200.0) == pytest.approx(k, rel=1e-12)


def test_the_response_and_delay_are_those_of_the_recursion():
    fs, fc = 250.0, 2.0
    k = smoother_gain(fc, fs)
    f = np.array([0.1, 0.8, 5.0, 40.0])
    w, h = freqz([k], [1.0, k - 1.0], worN=2 * math.pi * f / fs)
    assert_allclose(smoother_response(f, fc, fs), np.abs(h) ** 2, rtol=1e-12)
    q = COARSE_R * (2 * math.pi * fc / fs) ** 2
    for fi, hi in zip(f, h):
        omega = 2 * math.pi * fi
        assert smoother_delay(q, COARSE_R, fs, omega) == pytest.approx(
            -np.angle(hi) / omega, rel=1e-12)


# -- the tuning -------------------------------------------------------------------------------

SLOW_VIBRATING = SimulationConfig(      # 5.9 deg of a 4.1 m pendulum, 55 Hz, vibration 19 Hz
    phi0_deg=5.9, length_eq=4.11, radius=4.35, viscous=0.012, quadratic=0.094, hold=0.6,
    duration=30.0, rate=55.3, noise=0.006, vibration=0.17, vibration_hz=18.7, seed=7)
AT_CENTRE = SimulationConfig(           # r = L_eq: a_t carries no swing
    phi0_deg=60.0, length_eq=1.31, radius=1.30, viscous=0.0, quadratic=0.09, dry=0.002,
    hold=0.56, duration=30.0, rate=269.0, noise=0.012, vibration=0.17, vibration_hz=61.0,
    seed=8)


FADING_SLOW = SimulationConfig(         # a 3.8 deg swing of 0.25 Hz gone in 40 s, at 54 Hz
    phi0_deg=-3.78, length_eq=3.85, radius=4.87, viscous=0.0846, quadratic=0.094, hold=0.54,
    duration=130.0, rate=54.1, noise=0.0154, bias_n=-0.098, bias_drift_t=-0.067,
    scale_t=-0.02, scale_n=-0.021, misalignment_deg=-3.87, vibration=0.036,
    vibration_hz=21.2, jitter=0.0012, seed=309633591)


@pytest.mark.parametrize("cfg", [SLOW_VIBRATING, AT_CENTRE, FADING_SLOW],
                         ids=["slow-vibrating", "at-centre", "fading-slow"])
def test_the_swing_frequency_from_one_spectrum(cfg):
    rec, _ = simulate(cfg)
    tune = swing_tuning(rec.t, rec.a_t, rec.a_n, rec.sample_rate)
    assert tune.frequency == pytest.approx(frequency(cfg), rel=0.03)
    # the cutoff a few times the swing's (on the 2^(1/4) grid), well below the vibration
    assert 1.9 * tune.frequency <= tune.cutoff <= 6.5 * tune.frequency < cfg.vibration_hz / 3


def test_the_residual_is_the_noise_through_the_filter():
    """White noise of 0.05 m/s^2 beside a swing: the residual is sigma sqrt(k / (2 - k)),
    the first-order recursion's output deviation, within 10 %."""
    cfg = dataclasses.replace(SLOW_VIBRATING, vibration=0.0, noise=0.05, rate=500.0)
    rec, _ = simulate(cfg)
    tune = swing_tuning(rec.t, rec.a_t, rec.a_n, rec.sample_rate)
    k = smoother_gain(tune.cutoff, rec.sample_rate)
    assert tune.residual == pytest.approx(0.05 * math.sqrt(k / (2 - k)), rel=0.1)


def test_a_gap_is_bridged_between_the_means_of_its_edges():
    """Between samples: np.interp. Across a gap (an interval over 1.5 median steps): the
    straight line from the mean of the samples in the 50 ms before it to the mean of those
    in the 50 ms after it."""
    t = np.array([0.00, 0.01, 0.02, 0.03, 0.10, 0.11, 0.12, 0.13])
    x = np.array([1.0, -1.0, 3.0, 1.0, 5.0, 9.0, 7.0, 11.0])
    grid = np.array([0.005, 0.03, 0.045, 0.065, 0.10, 0.125])
    left = x[:4].mean()                       # t in [-0.02, 0.03]
    right = x[4:].mean()                      # t in [0.10, 0.15]
    expected = np.interp(grid, t, x)
    expected[2] = left + (0.045 - 0.03) / 0.07 * (right - left)
    expected[3] = left + (0.065 - 0.03) / 0.07 * (right - left)
    assert_allclose(gap_filled(grid, t, x), expected, rtol=0, atol=1e-12)
    # without a gap, np.interp itself
    assert_allclose(gap_filled(grid, t[4:], x[4:]), np.interp(grid, t[4:], x[4:]), rtol=0,
                    atol=0)


def test_a_vibration_bridged_across_lost_samples_puts_no_low_lines_in_the_spectrum():
    """A 0.3 m/s^2 vibration at 39 Hz, 5 % of the samples lost in bursts of 15: a straight
    line between the samples either side of each gap takes two random phases of the
    vibration for a signal of up to 0.13 s, broadband junk where the swing is looked for
    (0.1-6 Hz); bridged between the edges' means, 1.7 % of it is left."""
    fs = 118.5
    t = np.arange(int(60 * fs)) / fs
    rng = np.random.default_rng(5)
    keep = np.ones(len(t), bool)
    for s in rng.choice(len(t) - 15, size=int(0.05 * len(t) / 15), replace=False):
        keep[s:s + 15] = False
    x = 0.3 * np.sin(2 * math.pi * 39.25 * t + 0.4)
    freq = np.fft.rfftfreq(len(t), 1 / fs)
    low = (freq > 0.1) & (freq < 6.0)

    def low_power(y):
        return float((np.abs(np.fft.rfft(y * np.hanning(len(t)))) ** 2)[low].sum())

    plain = low_power(np.interp(t, t[keep], x[keep]))
    bridged = low_power(gap_filled(t, t[keep], x[keep]))
    assert bridged < 0.03 * plain


VIBRATING_WITH_LOSSES = SimulationConfig(   # bench_sweep --seed 2 #17, its vibration stronger
    phi0_deg=6.65, length_eq=2.1, radius=1.86, viscous=0.0446, quadratic=0.18, hold=0.5,
    duration=60.0, rate=118.5, noise=0.022, misalignment_deg=4.26, vibration=0.3,
    vibration_hz=39.25, loss=0.05, loss_burst=15.0, seed=1)


def test_the_swing_frequency_through_lost_samples_of_a_vibrating_sensor():
    """A 0.34 Hz swing whose a_t (0.13 m/s^2, the sensor near the centre of oscillation) is
    below the vibration: over plain interpolation across the gaps the tuning read 1.78 Hz
    (the coarse pass then found no turning point and the recording was refused)."""
    rec, _ = simulate(VIBRATING_WITH_LOSSES)
    tune = swing_tuning(rec.t, rec.a_t, rec.a_n, rec.sample_rate)
    assert tune.frequency == pytest.approx(frequency(VIBRATING_WITH_LOSSES), rel=0.02)


def test_no_tuning_without_samples_or_swing():
    t = np.arange(30) / 50.0
    assert swing_tuning(t, np.zeros(30), np.full(30, G), 50.0) is None


def test_the_coarse_configuration_from_the_tuning():
    rec, _ = simulate(SLOW_VIBRATING)
    tune = swing_tuning(rec.t, rec.a_t, rec.a_n, rec.sample_rate)
    c = coarse_config(AnalysisConfig(sample_rate=rec.sample_rate), tune)
    q = COARSE_R * (2 * math.pi * tune.cutoff / rec.sample_rate) ** 2
    assert c.kalman.q_n == pytest.approx(q, rel=1e-15) and c.side_rule == "offset"
    assert c.hysteresis_min == pytest.approx(6 * tune.residual, rel=0.1)     # the 2^(1/4) grid
    assert c.stop_window_min >= 0.9 / tune.frequency
    assert coarse_config(AnalysisConfig(sample_rate=500.0)).hysteresis_min == 0.05


MISALIGNED = SimulationConfig(          # a 4.5 deg swing read through axes turned by 4.5 deg
    phi0_deg=-4.5, length_eq=0.96, radius=0.53, quadratic=0.018, dry=0.0037, hold=2.0,
    duration=60.0, rate=500.0, noise=0.03, misalignment_deg=4.5, bias_n=-0.05, seed=11)


@pytest.mark.parametrize("alpha", [-3.0, 0.0, 4.5])
def test_the_misalignment_from_a_ts_line_in_a_n(alpha):
    """a_n has no line at the swing's frequency of its own (it is even in phi): a turn of the
    axes by alpha puts -tan(alpha) of a_t's there, and the tuning reads alpha from it."""
    rec, _ = simulate(dataclasses.replace(MISALIGNED, misalignment_deg=alpha))
    tune = swing_tuning(rec.t, rec.a_t, rec.a_n, rec.sample_rate)
    assert tune.misalignment_deg == pytest.approx(alpha, abs=0.3)
    c = coarse_config(AnalysisConfig(sample_rate=rec.sample_rate), tune)
    assert c.misalignment_deg == tune.misalignment_deg


def test_the_fit_starts_from_the_turn_where_a_ts_leak_outweighs_a_ns_swing():
    """g sin(alpha) (1 - r/L) sin(A) against 0.1 g (1 - cos A) (1 + 2 r/L)."""
    a, tps = math.radians(4.5), [TurningPoint(1.0, math.radians(-4.5))]
    leak = math.sin(a) * 0.45 * math.sin(a) / ((1 - math.cos(a)) * 2.1)       # 0.42
    assert leak == pytest.approx(0.42, abs=0.01) and turn_matters(a, tps, 0.55)
    assert not turn_matters(a, [TurningPoint(1.0, math.radians(14.0))], 0.9)   # 0.02
    assert not turn_matters(a, tps, 1.0)               # at the centre: a_t leaks nothing
    assert not turn_matters(0.0, tps, 0.55) and not turn_matters(a, [], 0.55)


def test_no_misalignment_where_a_t_carries_no_line():
    """A sensor at the centre of oscillation: a_t's line is too weak to read a turn from."""
    rec, _ = simulate(dataclasses.replace(AT_CENTRE, misalignment_deg=3.0))
    assert swing_tuning(rec.t, rec.a_t, rec.a_n, rec.sample_rate).misalignment_deg == 0.0


def test_the_coarse_pass_turns_the_axes_back():
    """a_t's leak through turned axes makes a small swing's minima of a_n alternately deep
    and shallow (by 0.03 of their 0.06 m/s^2 here), and the coarse pass loses the chain of
    them after three; turned back, it finds them a half period apart (23 of the 58, the
    rest too small for its hysteresis)."""
    rec, truth = simulate(MISALIGNED)
    tune = swing_tuning(rec.t, rec.a_t, rec.a_n, rec.sample_rate)
    config = AnalysisConfig(sample_rate=rec.sample_rate, radius=MISALIGNED.radius)
    found = {}
    for alpha in (0.0, tune.misalignment_deg):
        c = dataclasses.replace(coarse_config(config, tune), misalignment_deg=alpha)
        found[alpha] = [tp.t for tp in PaperMethod(c).run(rec.t, rec.a_t, rec.a_n).turning_points]
    assert len(found[0.0]) <= 5
    assert len(found[tune.misalignment_deg]) >= 20
    assert np.median(np.diff(found[tune.misalignment_deg])) == pytest.approx(
        0.5 / tune.frequency, rel=0.05)


def test_a_line_stands_out_of_its_neighbourhood_noise_does_not():
    """The first differences lift the noise by f^2: a slow swing that fades in 40 s, in
    noise (FADING_SLOW), scored below the noise at the top of the band (2.95 Hz for
    0.25 Hz); the swing's line stands 60 times out of its neighbourhood, the noise's peak
    3-7 times."""
    freq = np.linspace(0.0, 10.0, 10001)
    power = np.ones_like(freq)
    power[np.abs(freq - 0.25) < 0.01] = 60.0
    assert line_contrast(freq, power, 0.25) == pytest.approx(60.0)
    assert line_contrast(freq, power, 2.95) == pytest.approx(1.0)
    assert line_contrast(freq, power, 0.3) == pytest.approx(1.0)


# -- the release after lost samples -----------------------------------------------------------

def test_a_rest_after_lost_samples_is_still_a_rest():
    """The first half second of the rest lost but 0.16 s: the patience (1 s) counts the time
    the samples cover, so the rest after the gap is seen and its end is the release."""
    t = np.r_[np.arange(0.0, 0.16, 0.02), np.arange(0.64, 3.0, 0.02)]
    a_t = np.where(t < 2.0, -6.0, -1.0)
    a_n = np.full_like(t, 7.8)
    det = ReleaseDetector()
    k, rel = det.scan(t, a_t, a_n)
    assert rel is not None and rel.t == pytest.approx(2.0, abs=0.021)
    assert det.rest_mean == pytest.approx((-6.0, 7.8))


# -- the seeds from a_n's extremes ------------------------------------------------------------

def test_the_amplitudes_read_again_through_the_gain_and_bias_of_a_n():
    """A gain of 3 % and a bias of 0.08 m/s^2 on a_n read as 0 deg at the coarse pass's
    10 deg (a_n above g); read against G = a_n hanging still, from the swings, they are the
    truth within 0.1 deg (0.06 measured: the damping between a turning point and the bottom
    after it is taken out to first order only)."""
    cfg = SimulationConfig(phi0_deg=-14.0, duration=40.0, noise=0.0, seed=3, viscous=0.02,
                           scale_n=0.03, bias_n=0.08)
    rec, truth = simulate(cfg)
    w0 = math.sqrt(cfg.g / cfg.length_eq)
    tps = [TurningPoint(float(t), math.copysign(0.0, a)) for t, a in truth.turning_points]
    ext = a_n_extremes(rec.t, rec.a_n, tps, w0, cfg.g)
    slope = 2 * cfg.radius / cfg.length_eq
    G0, dG, _ = ext.gravity(slope)
    assert G0 == pytest.approx(1.03 * cfg.g + 0.08, abs=2e-3) and abs(dG) < 1e-4
    again = reread_amplitudes(tps, ext, slope)
    assert_allclose(np.degrees([tp.angle for tp in again]),
                    np.degrees(truth.turning_points[:, 1]), atol=0.1)


def test_the_radius_from_the_shape_of_the_swings():
    """A swing that hardly decays, with a drifting bias: the line through a_n's extremes
    cannot tell r, the shape of each swing (a_t's swing against a_n's) does, within 2 %."""
    cfg = SimulationConfig(phi0_deg=-9.0, length_eq=4.8, radius=2.6, viscous=0.005,
                           duration=40.0, noise=0.0, seed=4, bias_drift_n=-0.08,
                           scale_n=0.016, scale_t=0.023, misalignment_deg=-2.4)
    rec, truth = simulate(cfg)
    w0 = math.sqrt(cfg.g / cfg.length_eq)
    tps = [TurningPoint(float(t), float(a)) for t, a in truth.turning_points]
    ext = a_n_extremes(rec.t, rec.a_n, tps, w0, cfg.g)
    assert shape_radii(rec.t, rec.a_t, tps, w0, ext, cfg.g)[0] == pytest.approx(
        cfg.radius, rel=0.02)


def test_the_radius_seed_from_the_shape_where_the_line_slides():
    """A bias of a_n drifting by 0.054 m/s^2 over 30 s while a sensor at the centre of
    oscillation swings from 11.5 deg: the line through a_n's extremes puts r/L_eq at 1.6
    (its standard error says 4 %), the shape of the swings at 1.02 (the truth); the seed is
    the shape's, and the analysis with no radius given finds r within 1 %."""
    cfg = SimulationConfig(phi0_deg=-11.5, length_eq=0.589, radius=0.599, viscous=0.0063,
                           quadratic=0.113, hold=1.37, duration=30.0, rate=81.0, noise=0.0106,
                           vibration=0.133, vibration_hz=19.8, scale_t=0.0078, scale_n=0.0205,
                           bias_t=-0.014, bias_n=0.06, bias_drift_t=-0.055,
                           bias_drift_n=-0.054, misalignment_deg=-3.78, seed=11)
    rec, truth = simulate(cfg)
    w0 = math.sqrt(cfg.g / cfg.length_eq)
    tps = [TurningPoint(float(t), float(a)) for t, a in truth.turning_points]
    ext = a_n_extremes(rec.t, rec.a_n, tps, w0, cfg.g)
    r_line = 0.5 * ext.slope * cfg.g / w0 ** 2
    assert abs(r_line / cfg.radius - 1) > 0.3 and ext.slope_se < 0.05 * ext.slope
    r_shape = shape_radii(rec.t, rec.a_t, tps, w0, ext, cfg.g)[0]
    r0, precise = radius_seed(ext, r_shape, w0, cfg.g)
    assert r0 == pytest.approx(cfg.radius, rel=0.02) and not precise
    res = analyze(rec)
    assert res.details["radius"]["estimate_m"] == pytest.approx(cfg.radius, rel=0.01)
    tt, ta = truth.turning_points[:, 0], truth.turning_points[:, 1]
    for tp in res.turning_points:          # every side right: a_t tells none of them
        k = int(np.argmin(np.abs(tt - tp.t)))
        assert tp.angle * ta[k] > 0 and abs(tp.angle - ta[k]) < math.radians(0.3), (tp, ta[k])


def test_the_radius_seed_takes_the_line_nearer_a_radius_given():
    """Where the line through a_n's extremes and the shape of the swings disagree, the shape
    is taken, unless it is more than twice or half a radius given and the line is not: a
    user's radius may be tens of percent off, not a factor of two (the shape misread by
    vibration near the Nyquist frequency of a 57 Hz logger put a 0.145 m sensor at 0.476 m,
    the fit followed it and lost half the amplitudes of a 59 deg swing)."""
    w0 = 5.92
    ext = Extremes([], [], np.zeros((0, 3)), 2.0 * 0.147 * w0 ** 2 / 9.80665, 1e-3)
    r_line = 0.147
    assert radius_seed(ext, 0.476, w0, 9.80665)[0] == pytest.approx(0.476)
    assert radius_seed(ext, 0.476, w0, 9.80665, given=0.113)[0] == pytest.approx(r_line)
    assert radius_seed(ext, 0.476, w0, 9.80665, given=0.40)[0] == pytest.approx(0.476)
    # a radius given tens of percent off, the line slid that way: the shape stands
    assert radius_seed(ext, 0.112, w0, 9.80665, given=0.140)[0] == pytest.approx(0.112)
    assert radius_seed(ext, 0.150, w0, 9.80665, given=0.40) == (pytest.approx(r_line), True)


# -- recordings the untuned coarse pass refused -----------------------------------------------

REFUSED = {
    "slow-vibrating": (SLOW_VIBRATING, SLOW_VIBRATING.radius),
    "at-centre-no-radius": (AT_CENTRE, None),
    "lost-before-release": (SimulationConfig(
        phi0_deg=-40.5, length_eq=1.77, radius=1.24, viscous=0.098, quadratic=0.17,
        hold=2.4, duration=30.0, rate=139.0, noise=0.054, vibration=0.08, vibration_hz=23.0,
        loss=0.015, loss_burst=30.0, scale_t=-0.035, scale_n=0.031, bias_t=0.08,
        bias_n=0.06, seed=9), None),
    "hardly-decaying-no-radius": (SimulationConfig(
        phi0_deg=-8.9, length_eq=4.78, radius=2.61, viscous=0.0055, quadratic=0.085,
        hold=2.8, duration=30.0, rate=180.0, noise=0.045, vibration=0.15, vibration_hz=63.0,
        scale_t=0.023, scale_n=0.016, bias_t=-0.055, bias_n=0.03, bias_drift_n=-0.08,
        misalignment_deg=-2.4, seed=10), None),
}


@pytest.mark.parametrize("name", list(REFUSED))
def test_recordings_the_untuned_coarse_pass_refused(name):
    cfg, radius = REFUSED[name]
    rec, truth = simulate(cfg)
    res = analyze(rec, radius=radius)
    tt, ta = truth.turning_points[:, 0], truth.turning_points[:, 1]
    err = []
    for tp in res.turning_points:
        k = int(np.argmin(np.abs(tt - tp.t)))
        assert abs(tt[k] - tp.t) < 0.05 * (tt[1] - tt[0]) * 2, (tp, tt[k])
        err.append(math.degrees(tp.angle - ta[k]))
    big = np.abs(ta[tt < truth.t[-1] - 1.0]) >= math.radians(3.0)
    assert len(res.turning_points) >= big.sum() - 1
    assert np.sqrt(np.mean(np.square(err))) < 0.3
    if radius is None:
        assert res.details["radius"]["estimate_m"] == pytest.approx(cfg.radius, rel=0.03)


def test_the_spectrum_finds_a_swing_after_minutes_at_rest():
    """A log that rests for 12 minutes before the release (longer than the spectrum's span):
    the span starts where a_t varies most, and the swing's frequency is found."""
    cfg = SimulationConfig(phi0_deg=-20.0, length_eq=2.4, radius=2.3, viscous=0.002,
                           hold=720.0, duration=900.0, rate=50.0, noise=0.02, seed=13)
    rec, _ = simulate(cfg)
    tune = swing_tuning(rec.t, rec.a_t, rec.a_n, rec.sample_rate)
    assert tune.frequency == pytest.approx(frequency(cfg), rel=0.03)


def test_the_tuning_from_blocks_is_the_tuning_from_the_arrays():
    """liveliest_start and swing_tuning_blocks over blocks of any size: the numbers of
    _liveliest_start and swing_tuning over the arrays, on a log that rests for 700 s before
    its swing (the spectrum then starts where a_t varies most, not at the start)."""
    from pendulum_id.methods.eomfit.coarse import (
        _liveliest_start,
        liveliest_start,
        swing_tuning_blocks,
    )
    rng = np.random.default_rng(12)
    rate = 50.0
    t = np.arange(int(1500 * rate)) / rate
    phi = np.where(t > 700.0, 0.4 * np.cos(2 * np.pi * 0.8 * (t - 700.0))
                   * np.exp(-0.002 * (t - 700.0)), 0.0)
    a_t = 9.81 * np.sin(phi) * 0.1 + rng.normal(0, 0.03, len(t))
    a_n = 9.81 * np.cos(phi) + rng.normal(0, 0.03, len(t))
    start = _liveliest_start(t, a_t)
    assert 690.0 <= start <= 760.0                      # not the recording's start
    whole = swing_tuning(t, a_t, a_n, rate)
    assert whole is not None and whole.frequency == pytest.approx(0.8, rel=0.02)
    for size in (997, 4096, 100_000):
        def blocks(size=size):
            for i in range(0, len(t), size):
                yield t[i:i + size], a_t[i:i + size], a_n[i:i + size]
        assert liveliest_start((b[0], b[1]) for b in blocks()) == start
        assert swing_tuning_blocks(blocks, rate) == whole


# -- turning points from a_t -------------------------------------------------------------------

def test_the_extremes_of_a_t_are_its_turning_points():
    """tangential_extremes on a_t = g u sin(phi) (eq. 3 at the turning points) of a slowly
    decaying swing at 0.25 Hz, with a bias drifting, noise, a 0.3 m/s^2 vibration at 31 Hz and
    2 % of the samples lost: every turning point of the swing (a period and more from the
    record's ends, where the smoothing and the offset see one side only), at its time to 1 %
    of a period and its value to 2 % and 0.01 m/s^2 (the noise left in it), none besides."""
    rng = np.random.default_rng(7)
    rate, f, lam, A, u = 100.0, 0.25, 0.01, math.radians(5.0), 0.45
    t = np.arange(int(60 * rate)) / rate
    t = t[rng.random(len(t)) > 0.02]
    phi = A * np.exp(-lam * t) * np.cos(2 * np.pi * f * t)
    a_t = (G * u * np.sin(phi) + 0.05 + 0.002 * t + rng.normal(0, 0.05, len(t))
           + 0.3 * np.sin(2 * np.pi * 31.0 * t))
    times, values = tangential_extremes(t, a_t, f)
    k = np.arange(2, 29)                # the turns a period and more from the record's ends
    true_t = k / (2 * f)
    true_v = G * u * np.sin(A * np.exp(-lam * true_t)) * (-1.0) ** k
    inside = (times > 3.0) & (times < 57.0)
    assert inside.sum() == len(k)
    assert_allclose(times[inside], true_t, atol=0.01 / f)
    assert_allclose(values[inside], true_v, rtol=0.02, atol=0.01)


def test_the_periods_agree_with_the_spectrum_within_the_factor():
    """periods_agree: the coarse median period against 1/f within PERIOD_AGREE (1.5); a
    coarse result without a period never agrees."""
    from types import SimpleNamespace

    from pendulum_id.core.records import Period
    def coarse(*periods):
        return SimpleNamespace(periods=[Period(0.0, "left", p, -0.01, 0.1, 0.1) for p in periods])
    assert periods_agree(coarse(2.0, 2.1, 1.9), 0.5)
    assert periods_agree(coarse(2.9), 0.5) and not periods_agree(coarse(3.1), 0.5)
    assert periods_agree(coarse(1.4), 0.5) and not periods_agree(coarse(1.3), 0.5)
    assert not periods_agree(coarse(), 0.5)


@pytest.mark.parametrize("kw", [
    # air drag and dry friction, stopped at 37 s: refused, "only 1 turning point measured"
    dict(length_eq=6.0, radius=3.0, phi0_deg=4.0, viscous=0.0, quadratic=0.03, dry=0.004,
         rate=140.0, noise=0.078, vibration=0.3, vibration_hz=34.6, seed=6, duration=130.0),
    # the release seen a quarter of a period late, a_n's turning points none
    dict(length_eq=4.0, radius=3.2, phi0_deg=2.5, viscous=0.005, rate=100.0, noise=0.03,
         vibration=0.5, vibration_hz=27.0, seed=47),
    # a_t's smoothing bumps at the release: the run of turns starts after it
    dict(length_eq=3.0, radius=2.4, phi0_deg=4.0, viscous=0.005, rate=100.0, noise=0.03,
         vibration=0.8, vibration_hz=27.0, seed=42),
], ids=["6m-dry", "4m-late-release", "3m-0.8-vibration"])
def test_a_long_pendulums_small_swing_under_vibration_is_read_from_a_t(kw):
    """A small swing of a long pendulum (a crane's load) under vibration: a_n rises by
    0.02-0.05 m/s^2 from a turning point to the bottom, a_t swings by 0.07-0.3. The coarse
    pass, which reads a_n, saw three turning points and one period of 15.6 s (2.45 for
    truth) or none, and the analysis was refused. Its periods disagree with the spectrum's
    frequency, so the turning points are read from a_t's extremes: every one to the stop or
    the end, its time within 0.05 s (0.2 s below 2 deg) and angle within 0.3 deg."""
    cfg = SimulationConfig(**{"hold": 2.5, "duration": 60.0, **kw})
    rec, truth = simulate(cfg)
    res = analyze(rec, radius=cfg.radius)
    got = np.array([(tp.t, tp.angle) for tp in res.turning_points])
    true = truth.turning_points[np.abs(truth.turning_points[:, 1]) > math.radians(0.1)]
    true = true[true[:, 0] < rec.t[-1] - 0.25 / frequency(cfg)]   # not the end's last
    assert len(got) == len(true)
    big = np.abs(true[:, 1]) > math.radians(2.0)
    assert_allclose(got[big, 0], true[big, 0], atol=0.05)
    assert_allclose(got[~big, 0], true[~big, 0], atol=0.2)
    assert_allclose(np.degrees(got[:, 1]), np.degrees(true[:, 1]), atol=0.3)


# -- a swing the data start in ------------------------------------------------------------------

def _started_in_swing(cfg: SimulationConfig, periods: float):
    """``cfg`` simulated and cut ``periods`` periods after its release: (t, a_t, a_n) from 0
    and the true turning points (t, rad) in that time."""
    rec, truth = simulate(cfg)
    t_cut = cfg.hold + periods * 2.0 * math.pi / math.sqrt(G / cfg.length_eq)
    k = int(np.searchsorted(rec.t, t_cut))
    tps = truth.turning_points.copy()
    tps[:, 0] -= rec.t[k]
    return (rec.t[k:] - rec.t[k], rec.a_t[k:], rec.a_n[k:]), tps[tps[:, 0] > 0]


def _coarse(t, a_t, a_n, rate, radius=None, **settings):
    tuning = swing_tuning(t, a_t, a_n, rate)
    config = coarse_config(AnalysisConfig(sample_rate=rate, radius=radius), tuning)
    m = PaperMethod(dataclasses.replace(config, **settings))
    m.feed(t, a_t, a_n)
    return m.finish(), tuning


LONG = dict(length_eq=5.0, radius=4.75, viscous=0.003, quadratic=0.05, hold=3.0,
            duration=60.0, rate=100.0, noise=0.02, seed=21, bias_t=0.03, bias_n=-0.04,
            misalignment_deg=1.0)


def test_a_turning_point_of_a_long_pendulum_is_no_release():
    """14 deg on 5 m from 2.1 periods on: the turning point the data start near holds a_t and
    a_n within the rest's tolerance for 0.4 s and more; the coarse pass takes it for a rest
    left. a_t does not step there, and it moves beyond its noise: a turn. The release of the
    same pendulum held at 14 deg steps (by (r/L_eq) g sin(14 deg) = 2.2 m/s^2): a release."""
    cfg = SimulationConfig(phi0_deg=14.0, **LONG)
    (t, a_t, a_n), _ = _started_in_swing(cfg, 2.1)
    res, tuning = _coarse(t, a_t, a_n, cfg.rate)
    assert res.release is not None                      # what the pass saw
    assert release_is_a_turn(res, t, a_t, a_n, 1.0 / tuning.frequency)
    rec, _ = simulate(cfg)
    res, tuning = _coarse(rec.t, rec.a_t, rec.a_n, cfg.rate)
    assert res.release.t == pytest.approx(cfg.hold, abs=0.3)
    assert not release_is_a_turn(res, rec.t, rec.a_t, rec.a_n, 1.0 / tuning.frequency)


@pytest.mark.parametrize("periods", [1.3, 1.8])
def test_a_long_rest_before_a_larger_swing_is_no_release(periods):
    """8 deg on 8 m (a_t moves by 0.5 m/s^2, a_n by 0.1) from ``periods`` periods on: the
    swing stays within the rest's tolerance for 0.63 of a period, longer than a turning
    point's "rest" (TURN_REST), and the pass sees an arm let go at 0.7 deg that then swings
    to 9 deg. An arm let go turns at most where it was held: a swing that large after it
    makes that "rest" a turn (a_t does not step, and it moves beyond its noise). The same
    pendulum's real release, at 8 deg, stays one."""
    period = 2.0 * math.pi * math.sqrt(8.0 / G)
    cfg = SimulationConfig(phi0_deg=8.0, length_eq=8.0, radius=6.4, viscous=0.002,
                           quadratic=0.03, hold=2.0, duration=2.0 + 15 * period, rate=140.0,
                           noise=0.05, seed=25)
    (t, a_t, a_n), _ = _started_in_swing(cfg, periods)
    res, tuning = _coarse(t, a_t, a_n, cfg.rate)
    period_seen = 1.0 / tuning.frequency
    assert res.release.t - res.release.rest_start > TURN_REST * period_seen   # what it saw
    assert abs(res.release.static_angle) < math.radians(1.0)
    assert swing_beyond_release(res, period_seen)
    assert release_is_a_turn(res, t, a_t, a_n, period_seen)
    rec, _ = simulate(cfg)
    res, tuning = _coarse(rec.t, rec.a_t, rec.a_n, cfg.rate)
    assert res.release.t == pytest.approx(cfg.hold, abs=0.3)
    assert not swing_beyond_release(res, 1.0 / tuning.frequency)
    assert not release_is_a_turn(res, rec.t, rec.a_t, rec.a_n, 1.0 / tuning.frequency)


def test_without_a_release_the_first_side_is_told_from_two_turning_points():
    """No release: a_t at the first turning point holds a_n's leak through a mount turned 1
    deg (0.17 m/s^2) besides the swing's g sin(12 deg) (1 - r/L_eq) = 0.10 m/s^2, and the
    side read from it alone was wrong, and with it every side after (by the period). The
    mean of the first two turning points' a_t is the offset. (The pass looks for no rest, as
    the improved method runs it where a rest it saw is none.)"""
    cfg = SimulationConfig(phi0_deg=14.0, **LONG)
    (t, a_t, a_n), tps = _started_in_swing(cfg, 2.1)
    res, _ = _coarse(t, a_t, a_n, cfg.rate, radius=cfg.radius, rest_tolerance=0.0)
    assert res.release is None and len(res.turning_points) == 21      # of 21 in the data
    for tp in res.turning_points:
        j = int(np.argmin(np.abs(tps[:, 0] - tp.t)))
        assert abs(tps[j, 0] - tp.t) < 0.3 and np.sign(tp.angle) == np.sign(tps[j, 1])
