"""The angle tracker (methods/eomfit/track.py) and the improved method's running course
against the simulator's truth (issue 13)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from pendulum_id.core.config import AnalysisConfig
from pendulum_id.core.recording import SPILL_ROWS
from pendulum_id.methods.eomfit.method import (
    SETTLE_BATCH_S,
    EomFitMethod,
    coarse_config,
    provisional_identification,
)
from pendulum_id.methods.eomfit.track import AngleTracker, TrackerParameters
from pendulum_id.methods.paper.stream import PaperMethod
from pendulum_id.sim.simulate import paper_demo_config, simulate

DEG = math.pi / 180.0


@pytest.fixture(scope="module")
def paper20():
    """The paper's pendulum (L_eq 0.388 m, r 0.42 m, 501 Hz, 0.03 m/s^2 noise), 20 s."""
    cfg = dataclasses.replace(paper_demo_config(), duration=20.0, seed=7)
    rec, truth = simulate(cfg)
    return cfg, rec, truth


def true_parameters(cfg) -> TrackerParameters:
    return TrackerParameters.ideal_sensor(cfg.g / cfg.length_eq, cfg.viscous, cfg.radius, cfg.g,
                                          (cfg.noise, cfg.noise))


def start_at(truth, t: float) -> int:
    return int(np.searchsorted(truth.t, t))


def rms_deg(x) -> float:
    return math.degrees(float(np.sqrt(np.mean(np.square(x)))))


def test_true_parameters_follow_the_angle_to_the_noise_floor(paper20):
    cfg, rec, truth = paper20
    i = start_at(truth, cfg.hold + 1.0)
    tr = AngleTracker(true_parameters(cfg), truth.t[i], truth.phi[i] + 0.5 * DEG,
                      truth.omega[i])
    phi, om, eps = tr.update(rec.t[i + 1:], rec.a_t[i + 1:], rec.a_n[i + 1:])
    settled = rec.t[i + 1:] > rec.t[i] + 2.0
    err = (phi - truth.phi[i + 1:])[settled]
    assert rms_deg(err) < 0.05                       # noise 0.03 m/s^2: ~0.03 deg
    assert math.degrees(np.abs(err).max()) < 0.2
    assert rms_deg((om - truth.omega[i + 1:])[settled]) < 0.2   # rad/s -> "deg/s" scale
    assert_allclose(eps[settled], truth.epsilon[i + 1:][settled], atol=0.05)
    # every turning point it passed, with its time and angle
    ref = truth.turning_points
    turns = np.array([(x.t, x.angle) for x in tr.turns])
    k = np.abs(ref[:, 0][None, :] - turns[:, 0][:, None]).argmin(axis=1)
    assert len(turns) == np.sum(ref[:, 0] > truth.t[i]) and len(set(k)) == len(k)
    assert rms_deg(turns[:, 1] - ref[k, 1]) < 0.05
    assert np.sqrt(np.mean((turns[:, 0] - ref[k, 0]) ** 2)) < 0.003


def test_a_filter_a_turn_off_reads_the_angle_in_the_half_open_circle(paper20):
    """The readings are 2 pi periodic in phi: a state a whole turn off (a filter that went
    over the top) follows the same swing, and the angle it gives is in (-180, 180] deg."""
    cfg, rec, truth = paper20
    i = start_at(truth, cfg.hold + 1.0)
    tr = AngleTracker(true_parameters(cfg), truth.t[i], truth.phi[i] + 2.0 * math.pi,
                      truth.omega[i])
    phi, _, _ = tr.update(rec.t[i + 1:], rec.a_t[i + 1:], rec.a_n[i + 1:])
    assert np.all(np.abs(phi) <= math.pi)
    settled = rec.t[i + 1:] > rec.t[i] + 2.0
    assert rms_deg((phi - truth.phi[i + 1:])[settled]) < 0.05


def test_streaming_in_blocks_gives_the_batch_rows(paper20):
    cfg, rec, truth = paper20
    i = start_at(truth, cfg.hold + 1.0)
    args = (true_parameters(cfg), truth.t[i], truth.phi[i], truth.omega[i])
    whole = AngleTracker(*args)
    batch = whole.update(rec.t[i + 1:], rec.a_t[i + 1:], rec.a_n[i + 1:])
    tr = AngleTracker(*args)
    parts, j, rng = [], i + 1, np.random.default_rng(4)
    while j < len(rec):
        n = int(rng.integers(1, 400))
        parts.append(tr.update(rec.t[j:j + n], rec.a_t[j:j + n], rec.a_n[j:j + n]))
        j += n
    for q in range(3):
        assert_array_equal(np.concatenate([p[q] for p in parts]), batch[q])
    assert tr.turns == whole.turns and (tr.p11, tr.p12, tr.p22) == (whole.p11, whole.p12,
                                                                    whole.p22)


def test_a_gap_in_the_samples_is_crossed_by_the_motion(paper20):
    cfg, rec, truth = paper20
    i = start_at(truth, cfg.hold + 1.0)
    gap = (rec.t > 9.0) & (rec.t < 9.4)              # a third of a period lost
    keep = ~gap
    keep[:i + 1] = False
    tr = AngleTracker(true_parameters(cfg), truth.t[i], truth.phi[i], truth.omega[i])
    phi, _, _ = tr.update(rec.t[keep], rec.a_t[keep], rec.a_n[keep])
    t = rec.t[keep]
    err = phi - truth.phi[keep]
    first = int(np.searchsorted(t, 9.4))
    assert math.degrees(abs(err[first])) < 0.15      # the first sample after the gap
    assert rms_deg(err[t > 9.6]) < 0.05


def test_parameters_from_a_provisional_fit(paper20):
    """The filter with the parameters a fit of the first 8 s gives, over the 12 s after."""
    cfg, rec, truth = paper20
    coarse = PaperMethod(coarse_config(AnalysisConfig(sample_rate=rec.sample_rate,
                                                      radius=cfg.radius)), keep_samples=True)
    n = start_at(truth, 8.0)
    coarse.feed(rec.t[:n], rec.a_t[:n], rec.a_n[:n])
    t, a_t, a_n = coarse.cleaned_samples()
    prov = provisional_identification(t, a_t, a_n, coarse.result(),
                                      AnalysisConfig(sample_rate=rec.sample_rate,
                                                     radius=cfg.radius))
    assert prov.state.w02 == pytest.approx(cfg.g / cfg.length_eq, rel=1e-3)
    assert 6.0 < prov.t_start < 8.0
    k = start_at(truth, prov.t_start)
    assert math.degrees(abs(prov.phi_start - truth.phi[k])) < 0.1
    tr = AngleTracker(prov.state, prov.t_start, prov.phi_start, 0.0)
    sel = rec.t > prov.t_start
    phi, _, _ = tr.update(rec.t[sel], rec.a_t[sel], rec.a_n[sel])
    assert rms_deg(phi - truth.phi[sel]) < 0.06


def test_new_parameters_keep_the_state(paper20):
    """A filter running on parameters 1 % off (period and radius): new, true ones from a
    moment on keep its state and covariance, and its error falls to the noise floor."""
    cfg, rec, truth = paper20
    i = start_at(truth, cfg.hold + 1.0)
    off = dataclasses.replace(true_parameters(cfg), w02=1.01 * cfg.g / cfg.length_eq,
                              radius=1.01 * cfg.radius)
    tr = AngleTracker(off, truth.t[i], truth.phi[i], truth.omega[i])
    m = start_at(truth, 10.0)
    phi1, _, _ = tr.update(rec.t[i + 1:m], rec.a_t[i + 1:m], rec.a_n[i + 1:m])
    before = rms_deg((phi1 - truth.phi[i + 1:m])[rec.t[i + 1:m] > 6.0])
    state = (tr.t, tr.phi, tr.omega, tr.p11, tr.p12, tr.p22, list(tr.turns))
    tr.set_parameters(true_parameters(cfg))
    assert (tr.t, tr.phi, tr.omega, tr.p11, tr.p12, tr.p22, tr.turns) == state
    assert tr.params.w02 == cfg.g / cfg.length_eq
    phi2, _, _ = tr.update(rec.t[m:], rec.a_t[m:], rec.a_n[m:])
    after = rms_deg((phi2 - truth.phi[m:])[rec.t[m:] > 12.0])
    assert after < 0.05 and after < 0.5 * before


def test_the_improved_method_streams_the_tracked_course(paper20):
    """EomFitMethod fed 20 samples at a time (a live link's frames): once identified (6
    turning points after the release), its rows follow the true angle (issue 13: <= 0.3 deg
    RMS as written, <= 0.1 deg a period on), and status() gives each amplitude within one
    period of its turning point within 0.1 deg RMS; the coarse rows before. finish() is the
    batch fit."""
    cfg, rec, truth = paper20
    config = AnalysisConfig(sample_rate=rec.sample_rate, radius=cfg.radius)
    m = EomFitMethod(config)
    m.background = False                # the same rows whatever the timing
    rows, seen = [], {}
    for j in range(0, len(rec), 20):
        rows.append(m.feed(rec.t[j:j + 20], rec.a_t[j:j + 20], rec.a_n[j:j + 20]).rows)
        st = m.status()
        if st.amplitude_t is not None:
            seen.setdefault(round(st.amplitude_t, 9), (st.amplitude_deg, float(rec.t[j + 19]
                                                       if j + 19 < len(rec) else rec.t[-1])))
    rows = np.concatenate(rows)
    assert len(m.provisionals) >= 2 and not m.failures
    assert_array_equal(rows, m.course.rows)
    t_id = m.provisionals[0].span[1]
    assert t_id < cfg.hold + 5.0                    # 6 turning points: 3 periods
    period = 2 * math.pi / math.sqrt(cfg.g / cfg.length_eq)
    err = rows[:, 1] - np.interp(rows[:, 0], truth.t, truth.phi)
    swinging = np.isin(rows[:, 4], (1, 2))
    assert rms_deg(err[swinging & (rows[:, 0] > t_id)]) < 0.1
    assert rms_deg(err[swinging & (rows[:, 0] > t_id + period)]) < 0.06
    # amplitudes: from the tracker, each reported within a period of its turning point
    ref = truth.turning_points
    tracked = {k: v for k, v in seen.items() if k > t_id}
    assert len(tracked) >= 0.9 * np.sum(ref[:, 0] > t_id + 0.5 * period)
    at = np.array(list(tracked))
    deg = np.array([v[0] for v in tracked.values()])
    reported = np.array([v[1] for v in tracked.values()])
    k = np.abs(ref[:, 0][None, :] - at[:, None]).argmin(axis=1)
    assert np.all(reported - ref[k, 0] < period)
    assert rms_deg(np.radians(deg) - ref[k, 1]) < 0.1
    # the ghost of the last status starts on the last row
    st = m.status()
    tau = rows[-1, 0] - st.course_turn_t
    ghost = st.course_turn_deg * math.exp(st.course_delta_per_s * tau) * math.cos(
        st.course_omega1_rad_s * tau)
    assert ghost == pytest.approx(math.degrees(rows[-1, 1]), abs=0.01)
    # the end: the batch result, unchanged by the tracking
    res = m.finish()
    batch = EomFitMethod(config).run(rec.t, rec.a_t, rec.a_n)
    assert res.to_dict() == batch.to_dict()


def test_the_settled_course_gives_every_row_again_a_period_on(paper20):
    """settled_rows(): each running row again, in order, once it is a period old and made
    on an identification; the rows of the first three periods (the coarse pass's, degrees
    off at 40 deg) once the first identification lands, from its fit. Over all the swing
    they are within 0.1 deg RMS of the truth (issue 13: rows a period old); after finish()
    the rest come from the final course."""
    cfg, rec, truth = paper20
    m = EomFitMethod(AnalysisConfig(sample_rate=rec.sample_rate, radius=cfg.radius))
    m.background = False
    rows, settled, when = [], [], []
    for j in range(0, len(rec), 20):
        rows.append(m.feed(rec.t[j:j + 20], rec.a_t[j:j + 20], rec.a_n[j:j + 20]).rows)
        s = m.settled_rows().rows
        settled.append(s)
        when.append(np.full(len(s), rec.t[min(j + 20, len(rec)) - 1]))
    res = m.finish()
    rest = m.settled_rows().rows
    assert len(m.settled_rows()) == 0                   # given once
    streamed, when = np.concatenate(settled), np.concatenate(when)
    rows = m.course.rows            # the rows fed gave, and those the end flushed
    every = np.vstack([streamed, rest])
    assert_array_equal(every[:, 0], rows[:, 0])         # every row, once, in order
    period = 2 * math.pi / math.sqrt(cfg.g / cfg.length_eq)
    swing = np.isin(streamed[:, 4], (1, 2))
    age = when - streamed[:, 0]
    assert np.all(age[swing] >= period - 0.05)          # a period old (a frame's slack)
    t_id = m.provisionals[0].span[1]
    late = swing & (streamed[:, 0] > t_id)
    # and no older, once identified (in batches: SETTLE_BATCH_S, and a frame)
    assert np.all(age[late] <= period + SETTLE_BATCH_S + 0.05)
    err = every[:, 1] - np.interp(every[:, 0], truth.t, truth.phi)
    sw = np.isin(every[:, 4], (1, 2))
    assert rms_deg(err[sw]) < 0.1
    first = sw & (every[:, 0] < t_id)
    running = rows[:, 1] - np.interp(rows[:, 0], truth.t, truth.phi)
    assert rms_deg(running[first]) > 0.3                # the coarse rows, as written
    assert rms_deg(err[first]) < 0.1                    # given again from the fit
    # the rest from the final course (its rows at every sample), where the rows were
    fin = res.course.rows
    assert_allclose(rest[:, 1], np.interp(rest[:, 0], fin[:, 0], fin[:, 1]), atol=1e-12)
    # a batch run has no running course
    assert EomFitMethod(m.config).settled_rows() is not None   # (a stream, until run())
    batch = EomFitMethod(m.config)
    batch.run(rec.t, rec.a_t, rec.a_n)
    assert batch.settled_rows() is None


def test_a_stream_holds_its_last_seconds_and_finishes_as_the_batch_fit(paper20):
    """Fed frame by frame, the improved method keeps the cleaned samples of its last
    seconds in memory (the older ones on disk, for the fit at the end: issue 13's flat
    memory) and its coarse pass no course; its result is the batch fit's to the bit."""
    cfg, rec, truth = paper20
    config = AnalysisConfig(sample_rate=rec.sample_rate, radius=cfg.radius)
    m = EomFitMethod(config)
    m.background = False
    store = m.coarse.samples
    store.memory_seconds = 4.0              # HELD_S is minutes: 4 s here, 20 s recorded
    held = []
    for j in range(0, len(rec), 20):
        m.feed(rec.t[j:j + 20], rec.a_t[j:j + 20], rec.a_n[j:j + 20])
        held.append(sum(len(b[0]) for b in store.blocks(0)))
        m.course.release(len(m.course))         # what a live session does once written
    assert max(held) <= 4.0 * rec.sample_rate + 40 + SPILL_ROWS
    assert store._spilled >= len(rec) - 4.1 * rec.sample_rate - SPILL_ROWS
    assert len(m.coarse.course) == 0
    res = m.finish()
    batch = EomFitMethod(config).run(rec.t, rec.a_t, rec.a_n)
    assert res.to_dict() == batch.to_dict()
    assert_array_equal(res.course.rows, batch.course.rows)
    assert store._spilled == 0 and store._file is None     # read back, file deleted


def test_a_provisional_fit_that_lands_late_is_not_taken_but_made_again(paper20, monkeypatch):
    """A stream played faster than the fits go: the first provisional fit (3 periods of
    samples) lands after 2.2 times as many new samples as it saw. It is not taken (extrapolated over
    many later swings it is worse than the coarse parameters), and one over the longer span
    starts at once; that one, on time, is taken."""
    import concurrent.futures as cf

    from pendulum_id.methods.eomfit import background
    cfg, rec, truth = paper20
    m = EomFitMethod(AnalysisConfig(sample_rate=rec.sample_rate, radius=cfg.radius))
    calls = []

    def deferred(fn, *args):
        calls.append((fn, args, cf.Future()))
        return background.Job(calls[-1][2])
    monkeypatch.setattr(background, "submit", deferred)
    landed = None
    for j in range(0, len(rec), 20):
        m.feed(rec.t[j:j + 20], rec.a_t[j:j + 20], rec.a_n[j:j + 20])
        fn, args, fut = calls[-1] if calls else (None, None, None)
        if fut is not None and not fut.done():
            span = args[0][-1] - args[0][0]
            # the first lands when the stream is 2.2 of its spans on; the next at once
            if len(calls) > 1 or rec.t[j] > args[0][-1] + 2.2 * span:
                fut.set_result(fn(*args))
                landed = landed or float(rec.t[j])
    assert len(calls) >= 2 and landed is not None
    first, second = calls[0][1][0], calls[1][1][0]
    assert m.failures[0].startswith(f"provisional fit of {first[0]:.1f}-{first[-1]:.1f} s "
                                    "landed") and "not taken, fitted again" in m.failures[0]
    # made again over the samples up to the landing, and that one taken
    assert second[0] == first[0] and second[-1] >= landed - 0.1
    assert m.provisionals[0].span == (float(second[0]), float(second[-1]))
    assert len(m.failures) == 1


def test_the_amplitude_history_joins_the_fits_turning_points_and_tells_the_law():
    """Turning points of overlapping provisional fits, appended once each and joined where
    they are a half swing apart: the damping law from the history is the viscous decay they
    follow; a gap in the history pairs no amplitudes across it."""
    from pendulum_id.methods.eomfit.damping import fit_damping
    from pendulum_id.methods.eomfit.method import AmplitudeHistory
    from pendulum_id.methods.eomfit.motion import DampingLaw
    from pendulum_id.methods.eomfit.damping import half_swing_loss
    w02, period = 4.0, math.pi
    law = DampingLaw(viscous=0.01)
    amp = [math.radians(12.0)]
    for _ in range(299):
        amp.append(-math.copysign(abs(amp[-1]) - float(half_swing_loss(np.array([amp[-1]]), w02,
                                                                        law)[0]), amp[-1]))
    t = 0.5 * period * np.arange(300)
    turns = np.column_stack([t, amp, np.full(300, 1e-4)])
    h = AmplitudeHistory()
    h.add(turns[:120], period)
    h.add(turns[80:200], period)            # overlaps: the new ones only
    assert_array_equal(h.t, t[:200])
    assert h.joined[1:].all() and not h.joined[0]
    h.add(turns[230:], period)              # a gap of 30 half swings
    a, se, use = h.arrays()
    assert len(a) == 271 and use.sum() == 270 and not use[200]
    assert not (use[:-1] & use[1:])[199:201].any()
    fitted = fit_damping(a, w02, se, use)
    assert fitted.terms == ("viscous",)
    assert fitted.law.viscous == pytest.approx(0.01, rel=1e-3)
    assert h.covers(t[250], 10.0, period) and not h.covers(t[5], 10.0, period)


def test_a_provisional_fit_with_gains_no_sensor_has_is_not_taken(paper20, monkeypatch):
    """A provisional fit of a weak span may slide along the trade of the gains with the
    damping law (a tangential gain of 0.3): such a fit is not taken, the one before stays."""
    from pendulum_id.methods.eomfit import method as M
    cfg, rec, truth = paper20
    real = M.provisional_identification
    made = []

    def skewed(*args):
        prov = real(*args)
        made.append(prov)
        if len(made) == 2:          # the second: its gain thrown off
            s = prov.state.sensor
            m = s.m.copy()
            m[0, 0] = 0.3
            prov = dataclasses.replace(prov, state=dataclasses.replace(
                prov.state, sensor=dataclasses.replace(s, m=m)))
        return prov
    monkeypatch.setattr(M, "provisional_identification", skewed)
    m = EomFitMethod(AnalysisConfig(sample_rate=rec.sample_rate, radius=cfg.radius))
    m.background = False
    for j in range(0, len(rec), 20):
        m.feed(rec.t[j:j + 20], rec.a_t[j:j + 20], rec.a_n[j:j + 20])
    assert len(made) >= 3
    assert any("gains 0.70 from the ideal sensor's: not taken" in f for f in m.failures)
    assert all(p.state.sensor.m[0, 0] > 0.9 for p in m.provisionals)
    assert made[1].span[1] not in [p.span[1] for p in m.provisionals]


def test_the_sensor_model_the_next_provisional_fit_starts_from():
    """sensor_seed_from: the gains and cross-talk of the fit before, its offsets at the new
    span's middle (its drift carried to its own span's end at most), no drift, the new span's
    middle and half length; start_fit starts there, under the ideal sensor's prior."""
    from pendulum_id.methods.eomfit import method as M
    from pendulum_id.methods.eomfit.fit import FitState, SensorModel, Windows
    from pendulum_id.methods.eomfit.motion import DampingLaw
    m = np.array([[1.03, 0.05], [-0.05, 0.97]])
    sensor = SensorModel(m, np.array([0.08, -0.06]), np.array([0.01, -0.02]), t_mid=30.0,
                         t_half=30.0)
    empty = Windows(*(np.empty(0) for _ in range(5)))
    prov = M.Provisional(FitState(empty, 4.0, sensor, DampingLaw(), 2.3), 0.0, 0.1,
                         (0.0, 60.0), 0.5)
    seed = M.sensor_seed_from(prov, 40.0, 100.0)         # middle 70 s: past the end
    assert_array_equal(seed.m, m) and seed.m is not m
    assert_allclose(seed.b, [0.09, -0.08])
    assert_array_equal(seed.d, [0.0, 0.0])
    assert (seed.t_mid, seed.t_half) == (70.0, 30.0)
    # middle 25 s: a sixth of the half span before the fit's middle
    assert_allclose(M.sensor_seed_from(prov, 10.0, 40.0).b,
                    [0.08 - 0.01 / 6.0, -0.06 + 0.02 / 6.0])


def test_a_provisional_fit_starts_from_the_sensor_of_the_one_before(paper20):
    """Given the sensor model to start from, the fit starts there (the ideal sensor
    otherwise) and ends at the same sensor within its errors: the seed moves where the
    search starts, not what the data say."""
    from pendulum_id.methods.eomfit.chain import start_fit
    from pendulum_id.methods.eomfit.fit import SensorModel
    from pendulum_id.methods.eomfit.method import coarse_since
    cfg, rec, truth = paper20
    config = AnalysisConfig(sample_rate=rec.sample_rate, radius=cfg.radius)
    coarse = PaperMethod(coarse_config(config)).run(rec.t, rec.a_t, rec.a_n)
    seed = SensorModel(np.array([[1.01, 0.002], [-0.002, 0.99]]), np.array([0.01, -0.01]),
                       np.zeros(2))
    start = start_fit(rec.t, rec.a_t, rec.a_n, rec.sample_rate, cfg.radius, coarse, cfg.g,
                      sensor=seed)
    assert_array_equal(start.state.sensor.m, seed.m)
    assert start.state.sensor.t_mid == pytest.approx(0.5 * (rec.t[0] + rec.t[-1]))
    plain = start_fit(rec.t, rec.a_t, rec.a_n, rec.sample_rate, cfg.radius, coarse, cfg.g)
    assert_array_equal(plain.state.sensor.m, np.eye(2))
    a = provisional_identification(rec.t, rec.a_t, rec.a_n, coarse_since(coarse, 0.0), config,
                                   None, seed)
    b = provisional_identification(rec.t, rec.a_t, rec.a_n, coarse_since(coarse, 0.0), config)
    assert_allclose(a.state.sensor.m, b.state.sensor.m, atol=3e-3)
    assert_allclose(a.state.sensor.m, np.eye(2), atol=0.01)


def test_a_long_session_keeps_the_first_and_newest_fits_and_turns(paper20, monkeypatch):
    """Memory that does not grow with the session: the method keeps the first provisional
    fit and the newest ones (all counted), the tracker its newest turning points, the coarse
    pass its newest events; the rows and the result are those of an unbounded run."""
    from pendulum_id.methods.eomfit import method as M
    from pendulum_id.methods.eomfit import track as T
    cfg, rec, truth = paper20
    config = AnalysisConfig(sample_rate=rec.sample_rate, radius=cfg.radius)

    def stream():
        m = EomFitMethod(config)
        m.background = False
        rows = [m.feed(rec.t[j:j + 20], rec.a_t[j:j + 20], rec.a_n[j:j + 20]).rows
                for j in range(0, len(rec), 20)]
        return m, np.concatenate(rows)
    # spans of 5 s, so that the coarse events kept (10 to 20, 6-13 s) cover the last span
    monkeypatch.setattr(M, "SPAN_S", 5.0)
    full, rows = stream()
    monkeypatch.setattr(M, "PROVISIONALS_KEPT", 1)
    monkeypatch.setattr(T, "TURNS_KEPT", 3)
    monkeypatch.setattr(M, "COARSE_EVENTS_KEPT", 10)
    kept, rows_kept = stream()
    coarse = kept.coarse
    assert coarse.identifier.dropped > 0 and len(coarse.identifier.turning_points) <= 20
    assert len(coarse.bottom_passages) <= 21 and len(coarse.identifier.periods) <= 20
    assert coarse.identifier.dropped + len(coarse.identifier.turning_points) == \
        len(full.coarse.identifier.turning_points)
    assert full.provisionals_taken == kept.provisionals_taken == len(full.provisionals) >= 3
    assert len(kept.provisionals) == 2
    assert kept.provisionals[0].span == full.provisionals[0].span
    assert kept.provisionals[-1].span == full.provisionals[-1].span
    assert len(full.tracker.turns) > 6 >= len(kept.tracker.turns)
    assert kept.tracker.turns == full.tracker.turns[-len(kept.tracker.turns):]
    assert_array_equal(rows_kept, rows)
    # the fit at the end runs the coarse pass again over the samples, also where its
    # settings would stand: the same result
    for m in (full, kept):
        m._tuned_config = lambda *samples, m=m: m.coarse.config
    a, b = full.finish(), kept.finish()
    assert a.turning_points == b.turning_points and a.stop == b.stop


def test_the_drift_is_held_at_the_ends_of_the_fitted_span(paper20):
    """Past the span its parameters were fitted on, the filter reads the sensor's offsets
    as they were at the span's end: a drift of d over the half span is the offset b + d
    there, whatever the time (not a slope carried on)."""
    cfg, rec, truth = paper20
    base = true_parameters(cfg)
    drifting = dataclasses.replace(base, b=(0.0, 0.0), d=(0.05, -0.03), t_mid=0.0, t_half=1.0)
    held = dataclasses.replace(base, b=(0.05, -0.03), d=(0.0, 0.0), t_mid=0.0, t_half=1.0)
    k = start_at(truth, 5.0)
    outs = []
    for params in (drifting, held):
        tr = AngleTracker(params, float(truth.t[k]), float(truth.phi[k]), float(truth.omega[k]))
        outs.append(tr.update(rec.t[rec.t > truth.t[k]], rec.a_t[rec.t > truth.t[k]],
                              rec.a_n[rec.t > truth.t[k]]))
    for a, b in zip(*outs):
        assert_array_equal(a, b)


def test_a_live_session_started_just_before_the_release_tracks_from_the_hold():
    """The link started 0.3 s before the arm was let go at 40 deg: the coarse pass wants
    0.4 s of rest to see a release, and the first provisional fit (its span from the
    stream's first sample) swung the model through the hold (a_t's gain at 0.91, its
    turning points 1.4 deg RMS off, the tracked course 0.97 deg). Its span starts with the
    stream, so the rest at its start is the release's (chain.rest_at_start)."""
    from pendulum_id.sim.simulate import SimulationConfig
    cfg = SimulationConfig(phi0_deg=40.0, length_eq=1.0, radius=0.8, viscous=0.01, hold=0.3,
                           duration=20.0, rate=200.0, noise=0.02, seed=5)
    rec, truth = simulate(cfg)
    m = EomFitMethod(AnalysisConfig(sample_rate=rec.sample_rate, radius=cfg.radius))
    m.background = False
    rows = np.concatenate([m.feed(rec.t[j:j + 20], rec.a_t[j:j + 20], rec.a_n[j:j + 20]).rows
                           for j in range(0, len(rec), 20)])
    first = m.provisionals[0]
    assert first.span[0] == rec.t[0]
    assert first.state.sensor.m[0, 0] == pytest.approx(1.0, abs=0.01)
    ref = truth.turning_points
    k = np.abs(ref[:, 0][None, :] - first.turns[:, 0][:, None]).argmin(axis=1)
    assert rms_deg(first.turns[:, 1] - ref[k, 1]) < 0.05
    err = rows[:, 1] - np.interp(rows[:, 0], truth.t, truth.phi)
    swinging = np.isin(rows[:, 4], (1, 2))
    assert rms_deg(err[swinging & (rows[:, 0] > first.span[1])]) < 0.1
