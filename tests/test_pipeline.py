"""The paper's method end to end on the simulator, and batch == streaming."""

import dataclasses
import math

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from pendulum_id import AnalysisConfig, analyze
from pendulum_id.core.errors import NoSwingError, ParameterError
from pendulum_id.methods import make_method
from pendulum_id.sim.simulate import SimulationConfig, paper_demo_config, simulate

PAPER_SEEDS = (11, 12)


@pytest.fixture(scope="module", params=PAPER_SEEDS)
def paper_run(request):
    """The paper's scenario (the demo's pendulum) with a seed the tests choose."""
    rec, truth = simulate(dataclasses.replace(paper_demo_config(), seed=request.param))
    return rec, truth, analyze(rec, radius=0.42, method="paper")


def _match(result, truth, tol=0.1):
    """Pairs (measured, true) of turning points whose times agree within ``tol`` s."""
    tt = truth.turning_points[:, 0]
    pairs = []
    for tp in result.turning_points:
        i = int(np.argmin(np.abs(tt - tp.t)))
        if abs(tt[i] - tp.t) < tol:
            pairs.append((tp, i))
    return pairs


def _threshold(result):
    return math.radians(result.config.mode1_threshold_deg)


def test_paper_amplitudes_within_half_a_degree(paper_run):
    rec, truth, res = paper_run
    pairs = _match(res, truth)
    true_amp = truth.turning_points[:, 1]
    big = [(tp.angle, true_amp[i]) for tp, i in pairs if abs(true_amp[i]) >= _threshold(res)]
    n_true_big = int((np.abs(true_amp) >= _threshold(res)).sum())
    assert len(big) == n_true_big                  # every amplitude >= 10 deg is found
    err = np.degrees([m - t for m, t in big])
    assert np.sqrt(np.mean(err ** 2)) <= 0.5
    assert np.all(np.sign([m for m, _ in big]) == np.sign([t for _, t in big]))


def test_paper_periods_and_damping(paper_run):
    rec, truth, res = paper_run
    tt, ta = truth.turning_points[:, 0], truth.turning_points[:, 1]
    errors = []
    for p in res.periods:
        k = int(np.argmin(np.abs(tt - p.t)))
        assert abs(tt[k] - p.t) < 0.1
        errors.append(abs(p.period - (tt[k + 2] - tt[k])) / (tt[k + 2] - tt[k]))
    assert len(res.periods) >= 100
    assert np.median(errors) <= 0.02
    # the truth's average delta over the same-side pairs Table 2 uses (both >= 10 deg)
    thr = _threshold(res)
    true_delta = [math.log(abs(ta[k + 2] / ta[k])) / (tt[k + 2] - tt[k])
                  for k in range(len(ta) - 2) if min(abs(ta[k]), abs(ta[k + 2])) >= thr]
    d = res.to_dict()
    assert d["delta_per_s"]["average"] == pytest.approx(np.mean(true_delta), rel=0.10)
    assert d["delta_per_s"]["average"] < 0
    true_T = [tt[k + 2] - tt[k] for k in range(len(ta) - 2)
              if min(abs(ta[k]), abs(ta[k + 2])) >= thr]
    assert d["period_s"]["average"] == pytest.approx(np.mean(true_T), rel=0.005)
    assert d["omega1_rad_s"]["average"] == pytest.approx(2 * math.pi / np.mean(true_T), rel=0.005)


def test_paper_course_in_mode1(paper_run):
    rec, truth, res = paper_run
    c = res.course
    m1 = c.mode == 1
    assert m1.sum() > 1000
    phi_true = np.interp(c.t[m1], truth.t, truth.phi)
    rms = math.degrees(np.sqrt(np.mean((c.phi[m1] - phi_true) ** 2)))
    assert rms <= 1.5
    # the predicted next amplitudes (eq. 6)
    e = np.array([p.error for p in res.predictions if p.mode == 1])
    assert len(e) >= 100
    assert math.degrees(np.abs(e).max()) <= 1.5


def test_paper_release_static_angle_and_modes(paper_run):
    rec, truth, res = paper_run
    assert res.release.t == pytest.approx(truth.release_t, abs=0.025)
    assert math.degrees(res.release.static_angle) == pytest.approx(-40.0, abs=0.1)
    c = res.course
    assert set(np.unique(c.mode)) == {-1, 0, 1, 2}
    assert np.all(c.mode[c.t < truth.release_t - 0.02] == -1)
    assert np.all(np.diff(c.mode[c.mode >= 0]) >= 0)          # 0 -> 1 -> 2, never back
    t1 = res.table1_dict()
    assert t1["reached_mode2"] and abs(t1["last_amplitude_deg"]) < 10.0
    assert res.tangential_sign == -1 and res.tangential_sign_source == "physics"


def test_block_size_invariance():
    """The same recording fed in random block sizes gives an identical result."""
    cfg = dataclasses.replace(paper_demo_config(), duration=40.0, seed=5, spikes=0.001,
                              loss=0.005)
    rec, _ = simulate(cfg)
    whole = analyze(rec, radius=0.42, method="paper")
    rng = np.random.default_rng(42)
    for trial in range(3):
        an = make_method(AnalysisConfig(sample_rate=rec.sample_rate, radius=0.42, method="paper"),
                      source=rec.meta["source"])
        i, rows = 0, []
        while i < len(rec):
            n = int(rng.choice([1, 2, 7, 100, 513, 4000]))
            rows.append(an.feed(rec.t[i:i + n], rec.a_t[i:i + n], rec.a_n[i:i + n]).rows)
            i += n
        res = an.finish()
        assert res.to_dict() == whole.to_dict()
        assert_array_equal(res.course.rows, whole.course.rows)
        assert_array_equal(np.vstack(rows), whole.course.rows[:sum(len(r) for r in rows)])


def test_sensor_inside_centre_of_oscillation_flips_polarity():
    cfg = SimulationConfig(radius=0.2, noise=0.03, duration=30.0, seed=8)
    rec, truth = simulate(cfg)
    res = analyze(rec, radius=0.2, method="paper")
    assert res.tangential_sign == 1
    pairs = _match(res, truth)
    assert len(pairs) == len(res.turning_points)
    assert all(np.sign(tp.angle) == np.sign(truth.turning_points[i, 1]) for tp, i in pairs)


def test_tangential_sign_override_is_used():
    rec, truth = simulate(SimulationConfig(noise=0.03, duration=20.0, seed=9))
    res = analyze(rec, radius=0.42, method="paper", tangential_sign=1)        # the wrong polarity, on purpose
    assert res.tangential_sign_source == "user"
    assert all(np.sign(tp.angle) == -np.sign(truth.turning_points[i, 1])
               for tp, i in _match(res, truth))


def test_swinging_from_the_start_has_no_release():
    rec, truth = simulate(SimulationConfig(hold=0.0, noise=0.03, duration=20.0, seed=10))
    res = analyze(rec, radius=0.42, method="paper")
    assert res.release is None
    assert res.to_dict()["release_t"] is None
    assert res.to_dict()["period_s"]["average"] == pytest.approx(1.265, rel=0.01)


def test_dry_friction_stops():
    cfg = SimulationConfig(phi0_deg=-20, viscous=0.0, dry=0.05, noise=0.03, duration=70.0,
                           seed=4)
    rec, truth = simulate(cfg)
    assert truth.stop_t is not None and truth.stop_t < 65
    res = analyze(rec, radius=0.42, method="paper")
    assert res.stop is not None
    assert res.stop.t == pytest.approx(truth.stop_t, abs=2.0)
    assert math.degrees(res.stop.angle) == pytest.approx(math.degrees(truth.stop_angle), abs=0.5)
    # the stop is declared once a whole quiet window (one period) has passed
    assert np.all(res.course.mode[res.course.t > res.stop.t + 1.5] == 3)


def test_held_still_is_no_swing():
    rec, _ = simulate(SimulationConfig(hold=10.0, duration=8.0, noise=0.03, seed=1))
    with pytest.raises(NoSwingError, match="only 0 turning points found"):
        analyze(rec, radius=0.42, method="paper")


def test_config_validation():
    with pytest.raises(ParameterError, match="method must be one of 'improved', 'paper', 'freeswing', got 'magic'"):
        AnalysisConfig(sample_rate=500.0, method="magic")
    with pytest.raises(ParameterError, match="radius must be a positive number, got -1"):
        AnalysisConfig(sample_rate=500.0, radius=-1)
    with pytest.raises(ParameterError, match="tangential_sign must be one of"):
        AnalysisConfig(sample_rate=500.0, tangential_sign=2)
    with pytest.raises(ParameterError, match="side_rule must be one of 'sign', 'offset', got 'x'"):
        AnalysisConfig(sample_rate=500.0, side_rule="x")
    with pytest.raises(ParameterError, match="stop_noise_min must be a positive number, got 0"):
        AnalysisConfig(sample_rate=500.0, stop_noise_min=0)
    with pytest.raises(ParameterError, match="stop_window_min must be a positive number, got nan"):
        AnalysisConfig(sample_rate=500.0, stop_window_min=float("nan"))
    with pytest.raises(ParameterError,
                       match="misalignment_deg must be a number between -45 and 45, got 50"):
        AnalysisConfig(sample_rate=500.0, misalignment_deg=50)
    with pytest.raises(ParameterError, match="misalignment_deg must be .*, got 'x'"):
        AnalysisConfig(sample_rate=500.0, misalignment_deg="x")


def test_side_from_a_t_less_its_offset():
    """Sensor just beyond the centre of oscillation (a_t at a 20 deg turning point is
    0.27 m/s^2) with a 1.5 deg misaligned mount (a_t offset g sin(1.5 deg) = 0.26 m/s^2): the
    sign of a_t puts every turning point on one side, a_t less its offset does not."""
    from pendulum_id.sim.scenarios import scenario
    cfg = dataclasses.replace(scenario("imperfect", rate=200.0, seed=21), phi0_deg=-20.0,
                              viscous=0.005, dry=0.05, duration=90.0)
    rec, truth = simulate(cfg)
    config = AnalysisConfig(sample_rate=cfg.rate, radius=cfg.radius, method="paper")
    with pytest.raises(NoSwingError, match="only 1 turning point found"):
        analyze(rec, config=config)
    an = make_method(dataclasses.replace(config, side_rule="offset"))
    an.feed(rec.t, rec.a_t, rec.a_n)
    res = an.finish()
    tt, ta = truth.turning_points[:, 0], truth.turning_points[:, 1]
    tps = [tp for tp in res.turning_points if tp.t > truth.release_t + 0.3]
    assert len(tps) >= 40
    for tp in tps:
        k = int(np.argmin(np.abs(tt - tp.t)))
        assert abs(tt[k] - tp.t) < 0.1, (tp, tt[k])
        if tp.angle != 0.0:         # eq. 3 reads 0 where noise lifts a_n above g
            assert tp.angle * ta[k] > 0, (tp, tt[k], ta[k])


@pytest.mark.parametrize("method", ["paper", "improved"])
def test_a_file_read_block_by_block_gives_the_whole_reads_result(method, tmp_path, monkeypatch):
    """Method.run_blocks over a BlockReader (the file in blocks of 32 kB, fed in pieces of
    the method's block) and Method.run over the whole recording: the same result."""
    pytest.importorskip("pyarrow")
    from pendulum_id.api import load, open_stream
    from pendulum_id.io import readers
    from pendulum_id.sim.simulate import csv_writer
    cfg = dataclasses.replace(paper_demo_config(), duration=40.0, seed=6, spikes=0.001,
                              loss=0.005)
    rec, _ = simulate(cfg)
    path = tmp_path / "rec.csv"
    with path.open("w") as fh:
        csv_writer(rec)(fh)
    monkeypatch.setattr(readers, "STREAM_BLOCK_BYTES", 1 << 15)
    blocks = open_stream(path, min_bytes=0)
    assert blocks is not None and len(list(blocks.blocks())) > 10
    whole = load(path)
    config = AnalysisConfig(sample_rate=whole.sample_rate, radius=0.42, method=method)
    a = make_method(config, source=str(path)).run(whole.t, whole.a_t, whole.a_n)
    b = make_method(config, source=str(path)).run_blocks(blocks.blocks, blocks.rows)
    assert b.to_dict() == a.to_dict()
    assert_array_equal(b.course.rows, a.course.rows)
    assert len(b.turning_points) > 50
