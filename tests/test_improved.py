"""The improved method against the simulator's truth, scenario by scenario (issue 3).

The limits are those of the issue. Where the method does not meet one yet (NOT_YET), the test
says so with an xfail and the figure it measured; those figures are in the closing note.
"""

import dataclasses
import math

import numpy as np
import pytest

from pendulum_id import AnalysisConfig, analyze
from pendulum_id.methods import make_method
from pendulum_id.sim.evaluate import score
from pendulum_id.sim.scenarios import scenario
from pendulum_id.core.errors import NoSwingError
from pendulum_id.core.recording import Recording
from pendulum_id.sim.simulate import SimulationConfig, simulate

SEED = 21
CASES = [(name, rate) for name in ("paper", "crane", "imperfect", "dry", "hard")
         for rate in (500.0, 200.0)]
#: the issue's limits: a)-d) and e)
LIMITS = {
    "ad": dict(amp_rms=0.08, found=0.99, median_T=0.001, average_T=0.0003, delta=0.03,
               angle=0.15, angle_small=0.25, stop=0.1),
    "e": dict(amp_rms=0.12, found=0.98, median_T=0.0015, average_T=0.0005, delta=0.05,
              angle=0.2, angle_small=0.3, stop=0.5),
}
#: (scenario, rate, figure) not met yet: measured figures in the closing notes. (The dry
#: family's stop at 200 Hz, seed 21, was two half swings early until the chain search after
#: the last clear window left out the bin across its turning point: docs/design.md §3.)
NOT_YET: set[tuple[str, float, str]] = set()


_RUNS: dict = {}


def run(name: str, rate: float = 500.0):
    """The scenario simulated and analysed once per test session (shared by the tests)."""
    if (name, rate) not in _RUNS:
        cfg = scenario(name, rate=rate, seed=SEED)
        rec, truth = simulate(cfg)
        res = analyze(rec, radius=cfg.radius)
        _RUNS[name, rate] = (name, rate, cfg, truth, res, score(res, truth), rec)
    return _RUNS[name, rate]


@pytest.fixture(params=CASES, ids=[f"{n}-{r:.0f}Hz" for n, r in CASES])
def case(request):
    return run(*request.param)[:6]


def _check(name, rate, figure, ok, message):
    if (name, rate, figure) in NOT_YET:
        if not ok:
            pytest.xfail(f"not met yet: {message}")
        return                  # met here: close to the limit, so not held to it yet
    assert ok, message


def _limits(name):
    return LIMITS["e" if name == "hard" else "ad"]


def test_amplitudes(case):
    name, rate, cfg, truth, res, s = case
    lim, a = _limits(name), s["amplitudes"]
    assert a["found_fraction"] >= lim["found"], a
    _check(name, rate, "amp_rms", a["rms_deg"] <= lim["amp_rms"],
           f"amplitude RMS {a['rms_deg']:.4f} deg, limit {lim['amp_rms']}")


def test_periods_and_damping(case):
    name, rate, cfg, truth, res, s = case
    lim, p = _limits(name), s["periods"]
    assert p["found"] == p["true"], p             # a period for every pair >= 5 deg
    assert p["median_rel_error"] <= lim["median_T"], p
    assert p["average_rel_error"] <= lim["average_T"], p
    assert p["delta_rel_error"] <= lim["delta"], p


def test_angle_at_every_sample(case):
    name, rate, cfg, truth, res, s = case
    lim, g = _limits(name), s["angle"]
    assert len(res.course) == pytest.approx(len(truth.t), rel=0.01)   # one row per sample
    _check(name, rate, "angle", g["rms_deg"] <= lim["angle"],
           f"angle RMS {g['rms_deg']:.3f} deg, limit {lim['angle']}")
    if g["samples_small"]:
        _check(name, rate, "angle_small", g["rms_small_deg"] <= lim["angle_small"],
               f"angle RMS below 5 deg {g['rms_small_deg']:.3f} deg, limit {lim['angle_small']}")


def test_stop(case):
    name, rate, cfg, truth, res, s = case
    st = s["stop"]
    if truth.stop_t is None:
        assert res.stop is None                   # still swinging: no stop invented
        return
    assert res.stop is not None
    _check(name, rate, "stop", st["error_s"] <= _limits(name)["stop"],
           f"stop {st['t']:.3f} s vs true {st['true_t']:.3f} s")


@pytest.mark.parametrize("rate,seed", [(200.0, 7), (500.0, 5), (200.0, 3)])
def test_stop_under_dry_friction_other_noise(rate, seed):
    """d) with other noise: the stop is found from the data after the last clear window
    (its amplitude alone is 0.3 deg off here, two half swings' worth); with seed 5 the law
    leaves the arm just beyond the sticking angle, a creep the data cannot show; with seed
    3 chains of the same cost either creep or stick at the turn before, and a creep is taken
    only where it beats every stop at a turn (it was one half swing late, 0.62 s)."""
    cfg = scenario("dry", rate=rate, seed=seed)
    rec, truth = simulate(cfg)
    s = score(analyze(rec, radius=cfg.radius), truth)
    assert s["stop"]["error_s"] <= LIMITS["ad"]["stop"], s["stop"]
    assert s["amplitudes"]["rms_deg"] <= LIMITS["ad"]["amp_rms"], s["amplitudes"]


def test_imperfect_sensor_with_dry_friction():
    """c) and d) at once, released at 20 deg at 200 Hz: the misaligned mount's a_t offset is
    as large as a_t at a turning point, so the coarse pass tells the sides from a_t less its
    offset (the paper's sign of a_t finds one turning point here)."""
    import dataclasses
    cfg = dataclasses.replace(scenario("imperfect", rate=200.0, seed=SEED), phi0_deg=-20.0,
                              viscous=0.005, dry=0.05, duration=90.0)
    rec, truth = simulate(cfg)
    s = score(analyze(rec, radius=cfg.radius), truth)
    lim = LIMITS["ad"]
    assert s["amplitudes"]["found_fraction"] >= lim["found"], s["amplitudes"]
    assert s["amplitudes"]["rms_deg"] <= lim["amp_rms"], s["amplitudes"]
    assert s["stop"]["error_s"] <= lim["stop"], s["stop"]
    assert s["angle"]["rms_deg"] <= lim["angle"], s["angle"]


def test_crane_with_dry_friction():
    """b) and d) at once at 500 Hz: a 15 deg release with the sensor near the centre of
    oscillation holds the scale of the amplitudes only by the nonlinearity; a first, wrong
    damping law must not bend the gains for good (they went to 1.05 and the amplitudes to
    0.26 deg RMS before each law round started from the same fit)."""
    import dataclasses
    cfg = dataclasses.replace(scenario("crane", rate=500.0, seed=SEED), viscous=0.004, dry=0.01)
    rec, truth = simulate(cfg)
    res = analyze(rec, radius=cfg.radius)
    s = score(res, truth)
    lim = LIMITS["ad"]
    assert s["amplitudes"]["rms_deg"] <= lim["amp_rms"], s["amplitudes"]
    assert s["stop"]["error_s"] <= lim["stop"], s["stop"]
    assert res.to_dict()["sensor"]["gain_n"] == pytest.approx(1.0, abs=0.01)


def test_hard_conditions_down_below_five_degrees():
    """e) decaying below 5 deg: the hard scenario with more viscous damping and 200 s, so 60 %
    of the samples lie below 5 deg (the scenario itself stays above). At 500 Hz."""
    import dataclasses
    cfg = dataclasses.replace(scenario("hard", rate=500.0, seed=SEED), viscous=0.02,
                              duration=200.0)
    rec, truth = simulate(cfg)
    s = score(analyze(rec, radius=cfg.radius), truth)
    lim, a, g, p = LIMITS["e"], s["amplitudes"], s["angle"], s["periods"]
    assert a["found_fraction"] >= lim["found"] and a["rms_deg"] <= lim["amp_rms"], a
    assert p["median_rel_error"] <= lim["median_T"] and p["delta_rel_error"] <= lim["delta"], p
    assert g["samples_small"] > 0.5 * g["samples"]
    assert g["rms_deg"] <= lim["angle"] and g["rms_small_deg"] <= lim["angle_small"], g


def test_a_small_swing_through_turned_axes():
    """A 4.5 deg swing read through axes turned by 4.5 deg, with a bias of a_n as large as
    the swing's depth: a_t's leak into a_n hides every other minimum of a_n and biases the
    seeds read from it. The coarse pass and the seeds work on the axes turned back (the turn
    from the spectrum), and every amplitude is found to the stop."""
    cfg = SimulationConfig(phi0_deg=-4.5, length_eq=0.96, radius=0.53, quadratic=0.018,
                           dry=0.0037, hold=2.0, duration=60.0, rate=500.0, noise=0.03,
                           misalignment_deg=4.5, bias_n=-0.05, seed=11)
    rec, truth = simulate(cfg)
    res = analyze(rec, radius=cfg.radius)
    s = score(res, truth, min_amplitude_deg=0.5)
    a = s["amplitudes"]
    assert a["true"] > 40 and a["found_fraction"] >= 0.95 and a["rms_deg"] <= 0.06, a
    assert s["angle"]["rms_deg"] <= 0.06 and not res.warnings, (s["angle"], res.warnings)
    assert s["stop"]["error_s"] <= 0.05
    assert res.to_dict()["sensor"]["misalignment_deg"] == pytest.approx(4.5, abs=0.3)


def test_swing_faded_into_the_noise_is_not_stopped():
    """e) with strong viscous damping at 200 Hz: the swing falls below what the windows can
    measure (about 2 deg here) but goes on; the course carries it on, no stop is invented."""
    import dataclasses
    cfg = dataclasses.replace(scenario("hard", rate=200.0, seed=SEED), viscous=0.03,
                              duration=130.0)
    rec, truth = simulate(cfg)
    res = analyze(rec, radius=cfg.radius)
    s = score(res, truth)
    assert truth.stop_t is None and res.stop is None
    lim, g = LIMITS["e"], s["angle"]
    assert g["rms_deg"] <= lim["angle"] and g["rms_small_deg"] <= lim["angle_small"], g


def test_release_and_polarity(case):
    name, rate, cfg, truth, res, s = case
    assert res.release.t == pytest.approx(truth.release_t, abs=0.01)
    assert math.degrees(res.release.static_angle) == pytest.approx(cfg.phi0_deg, abs=0.3)
    expected = 1 if cfg.radius < cfg.length_eq else -1
    assert res.to_dict()["period_model"]["tangential_sign"] == expected


def test_period_model_and_uncertainties(case):
    name, rate, cfg, truth, res, s = case
    d = res.to_dict()
    pm = d["period_model"]
    assert pm["L_eq_m"] == pytest.approx(cfg.length_eq, rel=2e-3)
    assert abs(pm["L_eq_m"] - cfg.length_eq) <= 5 * pm["L_eq_se_m"] + 2e-4 * cfg.length_eq
    assert pm["T0_s"] == pytest.approx(2 * math.pi / cfg.omega0, rel=1e-3)
    # the standard errors of the amplitudes describe their scatter (within a factor of 3
    # above; below, to 0.05: since the turning points are smoothed along the swing, an
    # error-free sensor and an exact radius, the priors' centres, leave errors far below the
    # part of the standard errors common to all windows; dry at 200 Hz: 0.015 deg RMS
    # against 0.08 deg, z RMS 0.14; imperfect at 500 Hz in bins of 32 ms: 0.0032 deg RMS
    # against 0.038, z RMS 0.085, where the spectral noise ratio takes its 0.1 ms of
    # time-stamp noise for 1.66 times the white level; the others 0.3-1.6)
    tt, ta = truth.turning_points[:, 0], truth.turning_points[:, 1]
    se = np.radians(d["uncertainties"]["amplitudes_se_deg"])
    z = []
    for tp, e in zip(res.turning_points, se):
        i = int(np.argmin(np.abs(tt - tp.t)))
        if abs(tt[i] - tp.t) < 0.1 and abs(ta[i]) >= math.radians(5):
            z.append((tp.angle - ta[i]) / e)
    ratio = float(np.sqrt(np.mean(np.square(z))))
    assert 0.05 < ratio < 3.0, ratio
    for side in ("left", "right", "average"):
        assert d["uncertainties"]["table2"]["period_s"][side] > 0
    # every turning point smoothed along the swing, the law followed closely (a process
    # noise of 0.3 at most of a window's own variance: 0.003-0.3 measured)
    fit = res.details["fit"]
    assert fit["smoothed"] == len(res.turning_points)
    assert 0.0 <= fit["smoothing_process_noise"] <= 0.3


def test_damping_law_identified():
    """The law that fits best, with its dominant coefficients: viscous, air drag, dry.

    (In the hard scenario the small viscous part, 0.004 1/s beside the air drag, is not always
    told from a little dry friction: only the dominant term is required there.)
    """
    expect = {"paper": ({"viscous"}, {"viscous": 0.019}),
              "hard": ({"quadratic"}, {"quadratic": 0.02}),
              "dry": ({"dry"}, {"dry": 0.05})}
    for name, (must, values) in expect.items():
        law = run(name)[4].to_dict()["damping"]
        terms = set(law["law"].split("+"))
        assert must <= terms, (name, law)
        for term, v in values.items():
            key = {"viscous": "viscous_per_s", "quadratic": "quadratic_per_rad",
                   "dry": "dry_rad_s2"}[term]
            assert law[key] == pytest.approx(v, rel=0.35), (name, law)


def test_sensor_errors_estimated():
    _, _, cfg, _, res, _, _ = run("imperfect")
    sm = res.to_dict()["sensor"]
    assert sm["misalignment_deg"] == pytest.approx(cfg.misalignment_deg, abs=0.3)
    assert sm["bias_t_m_s2"] == pytest.approx(cfg.bias_t, abs=0.02)
    assert sm["gain_t"] == pytest.approx(1 + cfg.scale_t, abs=0.01)
    assert sm["noise_t_m_s2"] == pytest.approx(cfg.noise, rel=0.3)
    # a standard error for every fitted sensor value, under the value's name; the truth is
    # within 4 of them
    fitted = {"gain_t", "gain_n", "cross_t_from_n", "cross_n_from_t", "bias_t_m_s2",
              "bias_n_m_s2", "bias_drift_t_m_s2", "bias_drift_n_m_s2"}
    assert set(sm["se"]) == fitted and all(sm["se"][k] > 0 for k in fitted)
    assert abs(sm["bias_t_m_s2"] - cfg.bias_t) < 4 * sm["se"]["bias_t_m_s2"] + 0.005


def test_improved_beats_paper():
    _, _, cfg, truth, res, _, rec = run("imperfect")
    imp = score(res, truth, min_amplitude_deg=10)
    pap = score(analyze(rec, radius=cfg.radius, method="paper"), truth, min_amplitude_deg=10)
    assert imp["amplitudes"]["rms_deg"] < pap["amplitudes"]["rms_deg"] / 3
    assert imp["periods"]["median_rel_error"] < pap["periods"]["median_rel_error"] / 3


def test_streaming_gives_the_batch_result():
    cfg = scenario("paper", seed=5)
    cfg = type(cfg)(**{**cfg.__dict__, "duration": 30.0})
    rec, _ = simulate(cfg)
    whole = analyze(rec, radius=cfg.radius)
    an = make_method(AnalysisConfig(sample_rate=rec.sample_rate, radius=cfg.radius),
                  source=rec.meta["source"])
    rng = np.random.default_rng(3)
    i = 0
    while i < len(rec):
        n = int(rng.integers(1, 3000))
        an.feed(rec.t[i:i + n], rec.a_t[i:i + n], rec.a_n[i:i + n])
        i += n
    res = an.finish()
    assert res.to_dict() == whole.to_dict()
    np.testing.assert_array_equal(res.course.rows, whole.course.rows)


def test_cli_compare_side_by_side(tmp_path, capsys):
    from pendulum_id.cli import main
    rec, truth = tmp_path / "rec.csv", tmp_path / "truth.json"
    assert main(["simulate", str(rec), "--truth", str(truth), "--duration", "40",
                 "--noise", "0.04", "--bias-n", "0.05", "--seed", "4", "-q"]) == 0
    capsys.readouterr()
    assert main(["compare", str(rec), "--radius", "0.42", "--truth", str(truth)]) == 0
    out = capsys.readouterr().out
    row = next(ln for ln in out.splitlines() if ln.startswith("amplitude RMS error"))
    paper, improved = (float(x) for x in row.split()[-2:])
    assert improved < 0.08 and improved < paper
    assert "paper" in out.splitlines()[0] and "improved" in out.splitlines()[0]


def test_cli_improved_estimates_the_radius(tmp_path, capsys):
    import json

    from pendulum_id.cli import main
    rec = tmp_path / "rec.csv"
    assert main(["simulate", str(rec), "--duration", "20", "--noise", "0.03", "--seed", "4",
                 "-q"]) == 0
    assert main(["analyze", str(rec), "--json", str(tmp_path / "o.json")]) == 0
    capsys.readouterr()
    radius = json.loads((tmp_path / "o.json").read_text())["radius"]
    assert radius["given_m"] is None
    assert radius["estimate_m"] == pytest.approx(0.42, rel=0.005)
    assert 0 < radius["se_m"] < 0.002


def test_a_batch_run_tunes_its_coarse_pass_once_unless_cleaning_dropped_samples(monkeypatch):
    """The coarse pass of a batch run is tuned to the samples it is fed; cleaning only
    drops samples, so where it dropped none the end of the run does not tune again (the
    same result), and where it dropped a sample (out of range) it does."""
    import dataclasses

    import pendulum_id.methods.eomfit.method as em
    from pendulum_id.sim.simulate import paper_demo_config
    calls = []
    real = em.swing_tuning
    monkeypatch.setattr(em, "swing_tuning", lambda *a, **k: calls.append(1) or real(*a, **k))
    rec, _ = simulate(dataclasses.replace(paper_demo_config(), duration=20.0, seed=5))
    config = AnalysisConfig(sample_rate=rec.sample_rate, radius=0.42)
    first = make_method(config).run(rec.t, rec.a_t, rec.a_n)
    assert len(calls) == 1 and first.cleaning.rejected == 0
    spiked = rec.a_n.copy()
    spiked[len(spiked) // 2] += 50.0
    calls.clear()
    second = make_method(config).run(rec.t, rec.a_t, spiked)
    assert second.cleaning.rejected == 1 and len(calls) == 2      # out of range: dropped
    np.testing.assert_allclose(second.amplitudes_deg, first.amplitudes_deg, atol=0.01)


def stamped(rec: Recording, resolution: float) -> Recording:
    """``rec`` with its time stamps rounded to a logger's ``resolution`` (s), the samples
    whose stamp repeats the one before dropped (as bench_sweep makes them)."""
    t = np.round(rec.t / resolution) * resolution
    keep = np.r_[True, np.diff(t) > 0]
    return Recording(t[keep], rec.a_t[keep], rec.a_n[keep], rec.sample_rate, dict(rec.meta))


def test_a_release_its_time_stamps_put_on_the_wrong_side_does_not_pull_the_gains():
    """A 53 deg release on a 74 Hz logger with time stamps to 1 ms and 1.3 ms of jitter,
    heavy damping of every kind, the radius given 42 % long (bench_sweep --seed 3 #26, its
    first 40 s): the samples beside the release's step of a_t (10 m/s^2) land on the wrong
    side of it, hundreds of times the noise. Squared, those few pulled a_n's gain to 0.62
    and every amplitude 20 % large (5.1 deg RMS). The step is timed from the samples about
    it and those beside it leave the fit: below about 100 Hz the 50 ms about the coarse
    release held too few for that (chain.step_span)."""
    cfg = SimulationConfig(
        phi0_deg=-53.2190816391215, length_eq=0.19291514870793688, radius=0.2472796359124962,
        viscous=0.04512915535831273, quadratic=0.18020228023808804, dry=0.05089729918737498,
        hold=2.567151564230839, duration=40.0, rate=74.00871041513486,
        noise=0.010482634181953127, bias_t=-0.09446425800613223, bias_n=-0.006699541624048427,
        bias_drift_t=-0.005932741557524129, bias_drift_n=-0.08338851885103525,
        scale_t=-0.03645611350088784, scale_n=-0.01466943301131015,
        misalignment_deg=-3.9948696138821536, vibration=0.015220764396938402,
        vibration_hz=29.44782821154444, jitter=0.0013235092616025452,
        loss=0.01890422368060703, loss_burst=17.749924903293156,
        spikes=0.00021781530285131846, spike_size=10.764289995196965, quantize=True,
        saturate=True, seed=1725008190)
    rec, truth = simulate(cfg)
    rec = stamped(rec, 0.001)                           # the logger's 1 ms time stamps
    res = analyze(rec, radius=0.35)
    s = score(res, truth)
    assert s["amplitudes"]["found_fraction"] == 1.0
    assert s["amplitudes"]["rms_deg"] <= 0.08, s["amplitudes"]
    assert s["angle"]["rms_deg"] <= 0.05
    gain_n = (1.0 + cfg.scale_n) * math.cos(math.radians(cfg.misalignment_deg))
    assert res.to_dict()["sensor"]["gain_n"] == pytest.approx(gain_n, abs=0.01)
    assert res.to_dict()["radius"]["estimate_m"] == pytest.approx(cfg.radius, rel=0.01)
    assert any("not the 0.35 m given" in w for w in res.warnings)



def test_a_hold_too_short_for_the_coarse_pass_is_a_rest_all_the_same():
    """The logger started 0.3 s before the arm was let go at 40 deg: the coarse pass wants
    0.4 s of rest to see a release, so the model swung through the hold, and the fit met
    the still samples with a_t's gain at 0.32 (every amplitude 5.5 deg off). The data's
    start is a rest, not a turning point (its a_t is g sin(phi0), not (1 - r/L_eq) g sin(A):
    chain.rest_at_start), and the first swing starts from it."""
    cfg = SimulationConfig(phi0_deg=40.0, length_eq=1.0, radius=0.8, viscous=0.01, hold=0.3,
                           duration=40.0, rate=200.0, noise=0.02, seed=5)
    rec, truth = simulate(cfg)
    res = analyze(rec, radius=0.8)
    s = score(res, truth)
    assert s["amplitudes"]["found_fraction"] == 1.0
    assert s["amplitudes"]["rms_deg"] <= 0.08, s["amplitudes"]
    assert s["angle"]["rms_deg"] <= 0.06
    assert res.release is not None
    assert res.release.t == pytest.approx(truth.release_t, abs=0.005)
    assert math.degrees(res.release.static_angle) == pytest.approx(40.0, abs=0.1)
    assert res.to_dict()["sensor"]["gain_t"] == pytest.approx(1.0, abs=0.01)
    assert not res.warnings


def test_the_samples_past_the_last_amplitude_tell_the_law_that_carries_the_course_on():
    """A 6 deg release of a 0.11 m pendulum with the sensor at r/L_eq 0.98 (a_t barely moves,
    a_n swings by A^2), viscous damping, vibration, no radius given (bench_sweep --seed 2
    #18, its first 60 s): the swing sinks into the noise of each window at 2 deg, and the
    amplitudes above told air drag from viscous by a BIC of 2 only. Air drag carried the
    course on for the rest of the recording, fading too slowly (0.31 deg RMS). The samples
    past the last amplitude, together, tell the laws apart (damping.fit_damping's tail)."""
    cfg = SimulationConfig(
        phi0_deg=-6.038056774866158, length_eq=0.11010027094914035,
        radius=0.10845122992928229, viscous=0.040746841657241135, hold=2.905294462745921,
        duration=60.0, rate=185.3836682184279, noise=0.013486384513513208,
        bias_t=0.022975103326752316, bias_n=0.014128746585157864,
        bias_drift_t=0.09987054704456971, bias_drift_n=0.014327453531855078,
        scale_t=0.039813275581813815, scale_n=-0.017174184602437505,
        misalignment_deg=0.35014341739339194, vibration=0.13889450062048544,
        vibration_hz=18.217988201025246, jitter=0.0002774684467896186,
        loss=0.003914571733961589, loss_burst=22.17780915417007,
        spikes=0.00044527276995032927, spike_size=25.91744918752507, quantize=True,
        saturate=True, seed=1721135509)
    rec, truth = simulate(cfg)
    rec = stamped(rec, 0.001)                           # the logger's 1 ms time stamps
    res = analyze(rec)
    s = score(res, truth)
    damping = res.details["damping"]
    assert damping["law"] == "viscous"
    assert damping["viscous_per_s"] == pytest.approx(cfg.viscous, rel=0.3)
    assert damping["tail_chi2"]["quadratic"] > 10.0
    assert s["amplitudes"]["rms_deg"] <= 0.1
    assert s["angle"]["rms_deg"] <= 0.18, s["angle"]


def _sweep_3_82(duration: float) -> SimulationConfig:
    """bench_sweep --seed 3 #82: a 6.8 deg release under heavy damping of every kind,
    vibration at 36 Hz, gains 3-4 % off, the sensor 0.53 m from the pivot."""
    return SimulationConfig(
        phi0_deg=-6.776085440724168, length_eq=0.9003843931921007, radius=0.529746500111444,
        viscous=0.09057221564337836, quadratic=0.12947808525083354, dry=0.004886209371822603,
        hold=1.8359126474042393, duration=duration, rate=109.17306488191899,
        noise=0.021974860348165776, bias_t=-0.07322647344222895, bias_n=0.06596239461402839,
        bias_drift_t=0.06070817198346762, bias_drift_n=0.03130052904051789,
        scale_t=0.03419217932165983, scale_n=0.037710836179622134,
        misalignment_deg=-3.5995641466844033, vibration=0.19370440153285273,
        vibration_hz=36.000229956152175, jitter=4.729271867011885e-05,
        loss=0.009608929676383228, loss_burst=20.388942139320704,
        spikes=0.0005971194269294172, spike_size=13.207004922651779, saturate=True,
        seed=55545309)


def test_a_radius_the_swing_cannot_check_is_said_so():
    """bench_sweep --seed 3 #82's first 40 s, the radius given 23 % short: the swing tells r
    worse than the radius given is known, so nothing checks it, and every amplitude scales
    with it. The result says so; where the swing tells r, it does not."""
    cfg = _sweep_3_82(40.0)
    res = analyze(simulate(cfg)[0], radius=0.409)
    assert res.details["radius"]["data_estimate_m"] is None
    assert any("too small for the data to check the radius given (0.409 m)" in w
               for w in res.warnings), res.warnings
    big = dataclasses.replace(cfg, phi0_deg=-40.0, quadratic=0.02)
    res = analyze(simulate(big)[0], radius=0.53)
    assert res.details["radius"]["data_estimate_m"] is not None
    assert not any("check the radius" in w for w in res.warnings), res.warnings


def test_a_radius_given_the_data_contradict_under_vibration_is_let_go():
    """The whole 130 s of bench_sweep --seed 3 #82, the radius given 23 % short: the data
    tell r to 2 % (0.506 +- 0.012 m for 0.530). Under the vibration the fit weighs the priors
    down (chain.prior_weight), and read with the prior at its nominal width the data's
    estimate was lost ("too small to check"); the prior then held r at 0.475 and every
    amplitude 10 % small (0.46 deg RMS). Read as weighed, the radius given is contradicted,
    let go and warned of, and the amplitudes are within 0.25 deg (0.17 measured)."""
    cfg = _sweep_3_82(130.0)
    rec, truth = simulate(cfg)
    res = analyze(rec, radius=0.409)
    fig = res.details["radius"]
    assert fig["contradicted"]
    assert abs(fig["data_estimate_m"] - cfg.radius) < 4 * fig["data_se_m"]
    assert fig["used_m"] == pytest.approx(cfg.radius, rel=0.03)
    assert any("not the 0.409 m given" in w for w in res.warnings), res.warnings
    s = score(res, truth)
    assert s["amplitudes"]["found_fraction"] == 1.0
    assert s["amplitudes"]["rms_deg"] < 0.25, s["amplitudes"]


def _sweep_3_2(duration: float) -> SimulationConfig:
    """bench_sweep --seed 3 #2: a 6.7 deg release of a 0.11 m pendulum, the sensor at
    r/L_eq 0.87, logged at 50 Hz with biases, drifts, 3.6 deg of misalignment and vibration."""
    return SimulationConfig(
        phi0_deg=6.726867069396015, length_eq=0.11248129333817074, radius=0.09748372500698024,
        viscous=0.04817817947687408, quadratic=0.03398487510403654, hold=1.2952584266501246,
        duration=duration, rate=50.01695852320493, noise=0.005470854819409615,
        bias_t=-0.06334885128277651, bias_n=-0.09783718924986376,
        bias_drift_t=0.09409143167685483, bias_drift_n=-0.042142409270065545,
        scale_t=0.007004242709902311, scale_n=0.02669531470342522,
        misalignment_deg=-3.5533128849164433, vibration=0.07747370301547671,
        vibration_hz=16.868508821064744, jitter=0.0016034637649106718,
        loss=0.0002798518176997655, loss_burst=8.861285676845919, seed=2080169313)


def test_a_small_swing_without_a_radius_is_fitted_from_the_releases_side(monkeypatch):
    """bench_sweep --seed 3 #2's first 60 s, no radius given: neither a_n's extremes nor the
    swings' shape tell r, and the analysis was refused ("give --radius M"). The release tells
    the side of the centre of oscillation (a_t's polarity), the fit starts from 0.75 L_eq on
    it and the data decide: r within 2 %, the amplitudes within 0.1 deg. Where the coarse
    pass's polarity is no data's (the paper's rule), nothing tells the side: refused still."""
    cfg = _sweep_3_2(60.0)
    rec, truth = simulate(cfg)
    res = analyze(rec)
    fig = res.details["radius"]
    assert fig["used_m"] == pytest.approx(cfg.radius, rel=0.02)
    assert abs(fig["estimate_m"] - cfg.radius) < 4 * fig["se_m"] + 0.005 * cfg.radius
    s = score(res, truth)
    assert s["amplitudes"]["found_fraction"] == 1.0
    assert s["amplitudes"]["rms_deg"] < 0.1, s["amplitudes"]
    from pendulum_id.methods.eomfit import chain, method
    start_fit = chain.start_fit

    def no_side(t, a_t, a_n, rate, radius, coarse, *args, **kw):
        coarse = dataclasses.replace(coarse, tangential_sign_source="paper rule")
        return start_fit(t, a_t, a_n, rate, radius, coarse, *args, **kw)
    monkeypatch.setattr(method, "start_fit", no_side)
    with pytest.raises(NoSwingError, match="give --radius M"):
        analyze(rec)


def test_a_sensor_clipped_at_its_range_is_fitted_without_the_clipped_samples():
    """An 80 deg release read through a +-2 g sensor: a_n is clipped at every bottom passage
    of the first swings (162 samples). The fit leaves those samples out and says so; with
    them in, the flat tops read as a smaller swing (amplitudes 1.7 deg RMS off, and the radius
    "contradicted"). The angle course is still given at every sample."""
    cfg = SimulationConfig(phi0_deg=80.0, length_eq=0.5, radius=0.6, viscous=0.01,
                           quadratic=0.05, duration=60.0, rate=200.0, noise=0.02,
                           saturate=False, seed=3)
    rec, truth = simulate(cfg)
    clip = 2.0 * 9.80665
    clipped = Recording(rec.t, np.clip(rec.a_t, -clip, clip), np.clip(rec.a_n, -clip, clip),
                        rec.sample_rate, dict(rec.meta))
    assert int((np.abs(rec.a_n) > clip).sum()) == 162
    res = analyze(clipped, radius=0.6)
    s = score(res, truth)
    assert s["amplitudes"]["rms_deg"] < 0.03 and s["angle"]["rms_deg"] < 0.03
    assert s["amplitudes"]["found_fraction"] == 1.0
    assert any(w.startswith("a_n is clipped at 19.6133 m/s^2 (2 g, the sensor's range?) in 162 "
                            "samples") for w in res.warnings)
    assert not any("contradict" in w or "not the 0.6 m given" in w for w in res.warnings)
    assert len(res.course) == len(rec.t)


def test_a_warm_up_drift_of_the_offsets_is_followed_by_the_drifts_bend():
    """A sensor warming up: its offsets move by 0.1 m/s^2 (a_n) and 0.07 (a_t) with a time
    constant of 60 s over a 130 s recording, which no straight drift follows. The data call
    for the bend of the sensor model's drift, which takes it (amplitudes 0.63 deg RMS off
    with the line alone); without the warm-up no bend is fitted."""
    cfg = SimulationConfig(phi0_deg=25.0, length_eq=0.6, radius=0.65, viscous=0.01,
                           duration=130.0, rate=200.0, noise=0.02, seed=2)
    rec, truth = simulate(cfg)
    warm = 0.1 * (1.0 - np.exp(-rec.t / 60.0))
    res = analyze(Recording(rec.t, rec.a_t + 0.7 * warm, rec.a_n - warm, rec.sample_rate,
                            dict(rec.meta)), radius=0.65)
    s = score(res, truth)
    assert s["amplitudes"]["rms_deg"] < 0.03 and s["angle"]["rms_deg"] < 0.03
    sm = res.to_dict()["sensor"]
    # the warm-up's bend over s = -1 .. 1: c of its best quadratic
    u = ((rec.t - rec.t.mean()) / (0.5 * np.ptp(rec.t))) ** 2 - 1 / 3
    c_true = float(np.polyfit(u, -warm, 1)[0])
    assert sm["bias_bend_n_m_s2"] == pytest.approx(c_true, abs=4 * sm["se"]["bias_bend_n_m_s2"]
                                                   + 0.003)
    plain = analyze(rec, radius=0.65).to_dict()["sensor"]
    assert "bias_bend_n_m_s2" not in plain and "bias_bend_n_m_s2" not in plain["se"]
