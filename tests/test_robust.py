"""The improved method on pendulums and sensors outside its scenario families (issue 12):
the radius from the data, a radius given wrong, strong sensor errors. Short recordings,
tolerances against the simulator's truth."""

import dataclasses
import json
import math
import re

import numpy as np
import pytest

from pendulum_id import analyze
from pendulum_id.sim.evaluate import score
from pendulum_id.sim.simulate import paper_demo_config, simulate

_SIMS: dict = {}


def logged(rec, resolution: float = 1e-6):
    """``rec`` with its time stamps rounded to a logger's ``resolution`` (s), as bench_sweep
    rounds them: the fit's path through a hard recording can turn on the last bits of t."""
    from pendulum_id.core.recording import Recording
    t = np.round(rec.t / resolution) * resolution
    return Recording(t, rec.a_t, rec.a_n, rec.sample_rate, dict(rec.meta))


def sim(duration: float = 30.0, **kw):
    """The paper's pendulum (0.03 m/s^2 noise, seed 2016), simulated once per session."""
    key = (duration, tuple(sorted(kw.items())))
    if key not in _SIMS:
        _SIMS[key] = simulate(dataclasses.replace(paper_demo_config(), duration=duration, **kw))
    return _SIMS[key]


@pytest.mark.parametrize("true_r,given", [(0.42, 0.46), (0.42, 0.35), (0.2, 0.25),
                                          (0.42, None)])
def test_radius_from_the_data(true_r, given):
    rec, truth = sim(radius=true_r)
    res = analyze(rec, radius=given)
    s = score(res, truth)
    assert s["amplitudes"]["found_fraction"] == 1.0
    assert s["amplitudes"]["rms_deg"] < 0.05
    assert s["angle"]["rms_deg"] < 0.05
    fig = res.details["radius"]
    assert fig["estimate_m"] == pytest.approx(true_r, rel=0.002)
    assert abs(fig["data_estimate_m"] - true_r) < 4 * fig["data_se_m"] + 1e-4
    warned = [w for w in res.warnings if "the data put the sensor at r =" in w]
    assert fig["contradicted"] == (given is not None) == bool(warned)
    if warned:
        assert f"not the {given:g} m given" in warned[0]


def test_given_radius_the_data_agree_with_is_kept():
    rec, truth = sim()
    res = analyze(rec, radius=0.42)
    fig = res.details["radius"]
    assert not fig["contradicted"] and not res.warnings
    assert fig["estimate_m"] == pytest.approx(0.42, abs=3 * fig["se_m"] + 1e-5)


def test_cli_warns_of_a_radius_the_data_contradict(tmp_path, capsys):
    from pendulum_id.cli import main
    rec = tmp_path / "rec.csv"
    assert main(["simulate", str(rec), "--duration", "20", "--noise", "0.03", "--seed", "4",
                 "-q"]) == 0
    capsys.readouterr()
    out = tmp_path / "o.json"
    assert main(["analyze", str(rec), "--radius", "0.3", "--json", str(out)]) == 0
    err = capsys.readouterr().err
    found = re.search(r"pendulum-id: warning: the data put the sensor at r = ([0-9.]+) m", err)
    assert found and float(found.group(1)) == pytest.approx(0.42, rel=0.005)
    assert "not the 0.3 m given" in err
    doc = json.loads(out.read_text())
    assert any("not the 0.3 m given" in w for w in doc["warnings"])
    assert doc["radius"]["data_estimate_m"] == pytest.approx(0.42, rel=0.005)


def test_every_amplitude_under_strong_sensor_errors():
    # gains 1.03/0.97, 3 deg misalignment, biases and drifts to 0.08 m/s^2: below about 10 deg
    # they read as degrees, and the chain used to be cut there (44 of 65 amplitudes)
    rec, truth = sim(duration=50.0, scale_t=0.03, scale_n=-0.03, misalignment_deg=3.0,
                     bias_t=0.08, bias_n=-0.06, bias_drift_t=0.05, bias_drift_n=-0.05,
                     viscous=0.05)
    res = analyze(rec, radius=0.42)
    s = score(res, truth)
    assert s["amplitudes"]["found_fraction"] == 1.0
    assert s["amplitudes"]["rms_deg"] < 0.06
    assert s["periods"]["found_fraction"] == 1.0
    assert s["angle"]["rms_deg"] < 0.06
    assert not res.warnings
    sensor = res.details["sensor"]
    assert sensor["gain_t"] == pytest.approx(1.03, abs=0.01)
    assert sensor["gain_n"] == pytest.approx(0.97, abs=0.01)


def test_a_part_without_amplitudes_is_reported():
    import math

    import numpy as np

    from pendulum_id.methods.eomfit.method import unmeasured_warnings
    t0 = np.arange(0.0, 40.0, 0.625)
    amp = np.radians(20.0) * (-1.0) ** np.arange(len(t0))
    assert unmeasured_warnings(t0, amp, 40.5, False, 1.25) == []
    cut = unmeasured_warnings(t0[:30], amp[:30], 40.5, False, 1.25)
    assert len(cut) == 1 and "the amplitudes end at 18.12 s at 20.0 deg" in cut[0]
    assert unmeasured_warnings(t0[:30], amp[:30], 40.5, True, 1.25) == []   # it stopped
    small = amp * math.radians(1.0) / abs(amp[0])
    assert unmeasured_warnings(t0[:30], small[:30], 40.5, False, 1.25) == []  # faded
    holes = unmeasured_warnings(np.r_[t0[:10], t0[20:]], np.r_[amp[:10], amp[20:]], 40.5,
                                False, 1.25)
    assert len(holes) == 1 and "from 5.62 s to 12.50 s" in holes[0]


def test_dry_friction_stops_where_the_arm_sticks():
    # dry friction alone: the last half swing creeps to the same side and sticks there; the
    # stop is the end of that creep, not the turning point before it (0.6 s early)
    rec, truth = sim(duration=36.0, viscous=0.0, dry=0.05, phi0_deg=10.0, seed=3)
    assert truth.stop_t is not None and truth.stop_t < 33.0
    res = analyze(rec, radius=0.42)
    assert res.stop is not None
    assert res.stop.t == pytest.approx(truth.stop_t, abs=0.05)
    assert res.stop.angle == pytest.approx(truth.stop_angle, abs=math.radians(0.02))


def test_a_law_that_throws_the_fit_off_is_not_used_and_said(monkeypatch):
    """A law identified from windows gone astray (air drag of 2/rad: bench_sweep's #37 once
    gave it, before the coarse pass was tuned to the pendulum) throws every swing over the
    top and the fit under it fails (a LinAlgError, once the analysis's end): the law is not
    used, the law before it stands, and the result says so."""
    from pendulum_id.methods.eomfit import chain
    from pendulum_id.methods.eomfit.damping import DampingFit, DampingLaw
    real, calls = chain.fit_damping, []

    def astray(*a, **k):
        if "tail" in k:                 # a law round's (the coarse laws pass no tail)
            calls.append(1)
            if len(calls) == 2:         # the second law round: the absurd law
                return DampingFit(DampingLaw(quadratic=2.0), ("quadratic",), {}, {}, 0.0)
        return real(*a, **k)
    monkeypatch.setattr(chain, "fit_damping", astray)
    rec, truth = sim(duration=30.0, noise=0.03, seed=5)
    res = analyze(rec, radius=0.42)
    assert len(calls) >= 2
    assert any("(quadratic) threw the fit off the data and was not used" in w
               for w in res.warnings)
    assert res.details["damping"]["quadratic_per_rad"] < 0.1
    assert score(res, truth)["amplitudes"]["rms_deg"] < 0.1


def test_the_sweep_case_whose_chain_went_astray():
    """bench_sweep's #37 (dry friction at 43 deg, 148 Hz, vibration at 17.5 Hz, a sensor 4 %
    off): the untuned coarse pass let the chain go astray, the law from it (air drag of
    2/rad) threw the fit off, and the amplitudes were 30 deg off. Now every amplitude is
    found within 0.5 deg (0.34 deg RMS measured: the scale of the amplitudes against the a_n
    gain, weakly held by 30 s of a swing that hardly decays)."""
    from pendulum_id.sim.simulate import SimulationConfig
    cfg = SimulationConfig(
        phi0_deg=-42.8473235567491, length_eq=0.7865129930796415, radius=0.7484969425933675,
        viscous=0.002, dry=0.004882802653707586, hold=2.743243018056667, duration=30.0,
        rate=147.91520760794427, noise=0.018459996941185802, bias_t=0.005102340030562799,
        bias_n=0.08803117891803777, bias_drift_t=0.06519873519540567,
        bias_drift_n=0.0718408860526247, scale_t=0.013793483662866146,
        scale_n=-0.04027016124369477, misalignment_deg=0.18061838341201675,
        vibration=0.21150448573817443, vibration_hz=17.52254576484001,
        jitter=9.139194183311237e-05, loss=0.02550633481998218, loss_burst=20.55235700939136,
        spikes=0.0003049682089150311, spike_size=21.743404644036186, quantize=True,
        seed=516195469)
    rec, truth = simulate(cfg)
    res = analyze(rec, radius=cfg.radius)
    amp = score(res, truth)["amplitudes"]
    assert amp["found_fraction"] == 1.0 and amp["rms_deg"] < 0.5


def test_windows_the_vibration_blurs_are_a_swing_still():
    """bench_sweep's #79, 80 s of it: 9 deg, a 162 Hz logger, vibration of 0.13 m/s^2 at
    53 Hz, the radius given 42 % long. The vibration raises the noise of every sample, so
    a window of 2 deg had a standard error of 0.5 deg and looked like noise at four of them,
    though it was within 0.1 deg: the chain was cut at 50 s with a warning. The vibration
    averages out of the windows (a quarter of the noise reaches the swing's frequencies):
    every amplitude to the end."""
    from pendulum_id.sim.simulate import SimulationConfig
    cfg = SimulationConfig(
        phi0_deg=8.985680255929974, length_eq=0.20358883223995844,
        radius=0.18633623631318494, viscous=0.022032512730596015,
        quadratic=0.03409070902970292, hold=1.8702568280766978, duration=80.0,
        rate=161.53783584315755, noise=0.012030594314957191, bias_t=-0.059716913518839926,
        bias_n=0.026663690853183514, bias_drift_t=0.06880528664136804,
        bias_drift_n=0.0499033881968155, scale_t=-0.0006058312720388787,
        scale_n=-0.022036520318861632, misalignment_deg=3.020823133289367,
        vibration=0.12736834651480075, vibration_hz=53.247286805257524,
        jitter=0.000588211015467489, loss=0.009175522609503058, loss_burst=7.047559341540372,
        spikes=0.0004137030390752031, spike_size=7.2425683562404455, quantize=True,
        seed=1825545670)
    rec, truth = simulate(cfg)
    res = analyze(rec, radius=0.26352838501747955)
    s = score(res, truth)
    period = 2 * math.pi * math.sqrt(cfg.length_eq / cfg.g)
    assert res.turning_points[-1].t > truth.turning_points[-1, 0] - period
    assert not any("the amplitudes end" in w for w in res.warnings)
    assert s["amplitudes"]["found_fraction"] == 1.0 and s["amplitudes"]["rms_deg"] < 0.05
    assert s["angle"]["rms_deg"] < 0.08


def test_the_priors_weight_is_the_square_of_the_noise_share_below_one():
    """chain.prior_weight: ratio^2 where the noise reaching the swing is a share below 1 of
    the samples' own, 1 where it is as much or more; the fit's prior precision scales by it
    (fit._prior) and the standard errors' does not (uncertainty.joint_system)."""
    import numpy as np
    from pendulum_id.methods.eomfit import chain, fit
    from pendulum_id.methods.eomfit.motion import DampingLaw
    assert chain.prior_weight(0.2) == pytest.approx(0.04, rel=1e-15)
    assert chain.prior_weight(1.0) == 1.0 and chain.prior_weight(2.5) == 1.0
    win = fit.Windows(np.zeros(1), np.ones(1), np.zeros(1, int), np.ones(1, int),
                      np.zeros(1, bool))
    state = fit.FitState(win, 4.0, fit.SensorModel(), DampingLaw(), 0.4,
                         radius_prior=(0.42, 0.004))
    P1, _, c1 = fit._prior(state, state.global_vector())
    state.prior_weight = 0.04
    P2, _, c2 = fit._prior(state, state.global_vector())
    np.testing.assert_allclose(P2, 0.04 * P1, rtol=1e-15)
    assert P1[1] == pytest.approx(1.0 / fit.PRIOR_SD["m_tt"] ** 2)
    assert P1[-1] == pytest.approx(1.0 / 0.004 ** 2)
    assert c2 == pytest.approx(0.04 * c1, rel=1e-12) and c1 == pytest.approx((0.02 / 0.004) ** 2)


def test_vibration_does_not_let_the_priors_hold_the_gains():
    """bench_sweep --seed 2 #178, 60 s of it: a 47 deg swing under dry friction on a 57 Hz
    logger, gains 4.1 and 3.2 % off, and a 0.15 m/s^2 vibration at 23 Hz that raises the
    samples' noise five times (0.11 for 0.021 m/s^2) but averages out of the swing. Weighed
    against that noise at full weight, the ideal sensor's prior held a_n's gain at 1.024
    for 1.032, and the amplitudes took the rest: 0.16 deg RMS. With the priors weighed by
    the share of the noise that reaches the swing (chain.prior_weight), the gains are the
    data's and the amplitudes three times nearer (0.054 deg)."""
    from pendulum_id.sim.simulate import SimulationConfig
    cfg = SimulationConfig(phi0_deg=-47.0, length_eq=0.727, radius=0.409, viscous=0.002,
                           dry=0.0057, hold=3.0, duration=60.0, rate=57.2, noise=0.021,
                           bias_t=-0.08, bias_n=-0.096, bias_drift_t=-0.077,
                           bias_drift_n=-0.052, scale_t=0.041, scale_n=0.032,
                           misalignment_deg=1.66, vibration=0.153, vibration_hz=22.7, seed=3)
    rec, truth = simulate(cfg)
    res = analyze(rec)
    s = score(res, truth)
    gains = (res.details["sensor"]["gain_t"], res.details["sensor"]["gain_n"])
    assert s["amplitudes"]["found_fraction"] == 1.0
    assert gains == pytest.approx((1.0 + cfg.scale_t, 1.0 + cfg.scale_n), abs=0.004)
    assert s["amplitudes"]["rms_deg"] < 0.08, s


def test_the_release_crossing_a_sample_does_not_block_the_fit():
    """bench_sweep seed 1's #11, 40 s of it: the sensor at the centre of oscillation (r =
    L_eq = 0.13 m), released at 29 deg, air drag and dry friction, a_n's gain 3 % low. At the
    release phi'' steps by omega0^2 sin(A), and a_t with it (4.7 m/s^2 here, 130 times the
    noise); a step of the fit that moved the release window's time past a sample cost that
    jump squared, which its normal equations do not see, and every step of the fit was
    refused (all the windows and the sensor model held where they started): a_n's gain came
    out at 1.05, the amplitudes 1.3 deg RMS off and the law air drag alone. The release
    window now keeps its place in such a step and the others take it."""
    from pendulum_id.sim.simulate import SimulationConfig
    cfg = SimulationConfig(
        phi0_deg=28.938117435586342, length_eq=0.12988471619269756,
        radius=0.12995512994330416, viscous=0.0, quadratic=0.14528900972032008,
        dry=0.06094268361913542, hold=0.5607163067576757, duration=40.0,
        rate=322.97116721283106, noise=0.03570924290498752, bias_t=-0.018332611992142353,
        bias_n=0.08013264090881358, bias_drift_t=0.048706713944180274,
        bias_drift_n=-0.03745809198213372, scale_t=-0.044152222972149296,
        scale_n=-0.03362660590626321, misalignment_deg=0.11146329153076096,
        vibration=0.01784579183483037, vibration_hz=62.452935205376946,
        jitter=9.24403000793448e-05, loss=0.023350390345540244, loss_burst=6.9226144893815125,
        spikes=9.398508672436523e-05, spike_size=8.664973681233722, quantize=False,
        seed=604708579)
    rec, truth = simulate(cfg)
    res = analyze(rec)
    s = score(res, truth)
    assert s["amplitudes"]["found_fraction"] == 1.0 and s["amplitudes"]["rms_deg"] < 0.1
    assert res.details["sensor"]["gain_n"] == pytest.approx(1.0 + cfg.scale_n, abs=0.01)
    assert res.details["radius"]["estimate_m"] == pytest.approx(cfg.radius, rel=0.005)
    assert "quadratic" in res.details["damping"]["law"]


def test_past_the_last_amplitude_the_course_is_the_motion_carried_on():
    """bench_sweep seed 1's #50, 60 s of it: the sensor 4 % beyond the centre of oscillation
    (a_t barely moves with the angle), 24 deg, viscous damping only, vibration. Below about
    2 deg (28 s) the windows are too small to measure; the swing goes on, decaying. The course
    there came from windows fitted to the noise (2 deg swings drawn at 0.8, the angle 0.75 deg
    RMS off), and a window not measured between two measured ones drew its own; both now
    follow the identified motion, and no stop is made up."""
    from pendulum_id.sim.simulate import SimulationConfig
    cfg = SimulationConfig(
        phi0_deg=23.655305344253488, length_eq=0.13328692708932072,
        radius=0.13919792533756006, viscous=0.08908901873971746, hold=2.9435856681603503,
        duration=60.0, rate=65.52027531526646, noise=0.0145323692131821,
        bias_t=-0.004289920871894365, bias_n=-0.04804146685194868,
        bias_drift_t=0.0323773273816578, bias_drift_n=-0.0029630094189085077,
        scale_t=-0.04781586949586947, scale_n=-0.039331816551832724,
        misalignment_deg=2.587411324687217, vibration=0.24530318297088077,
        vibration_hz=23.826252836027667, jitter=0.0014067271966864436,
        loss=0.0148624538204712, loss_burst=6.081068585815842, spikes=0.0006558923240008652,
        spike_size=6.935095302443091, quantize=True, seed=122416265)
    rec, truth = simulate(cfg)
    res = analyze(rec)
    assert res.stop is None
    assert any("the identified motion carried on" in w for w in res.warnings)
    s = score(res, truth)
    assert s["amplitudes"]["rms_deg"] < 0.12 and s["angle"]["rms_deg"] < 0.15
    c = res.course
    late = c.t > res.turning_points[-1].t + 1.0
    err = np.degrees(c.phi[late] - np.interp(c.t[late], truth.t, truth.phi))
    assert np.sqrt(np.mean(err ** 2)) < 0.1


def test_a_turning_point_read_as_zero_at_the_release_does_not_end_the_chain():
    """bench_sweep seed 1's #106, 90 s of it: 59 deg, a 57 Hz logger, vibration of 0.19 m/s^2
    at 19 Hz, a 4.4 deg mount, the radius given 22 % short. The coarse pass's first turning
    point, next to the release, read a_n above g there: amplitude 0. The chain of windows
    began with it and ended at once (0 predicted next), and the recording was refused ("only
    1 turning point measured"). It now begins at the first turning point with an amplitude."""
    from pendulum_id.sim.simulate import SimulationConfig
    cfg = SimulationConfig(
        phi0_deg=59.10385548942138, length_eq=0.2794210206518742,
        radius=0.14546927704752133, viscous=0.03964290982247813, dry=0.00743032416753882,
        hold=1.887778032550855, duration=90.0, rate=57.23309425348415,
        noise=0.034197282386000095, bias_t=0.030616049833457754, bias_n=0.08343631820550601,
        bias_drift_t=-0.059385444065008876, bias_drift_n=-0.0202537412146387,
        scale_t=-0.007337612678685088, scale_n=0.0022676548172550284,
        misalignment_deg=-4.397316472569381, vibration=0.19446733628384394,
        vibration_hz=18.79263503679313, jitter=0.0005786107493317626,
        loss=0.008279746295774782, loss_burst=12.467743466637868,
        spikes=0.00038914487115036735, spike_size=25.31663710423242, quantize=True,
        seed=961811610)
    rec, truth = simulate(cfg)
    res = analyze(rec, radius=0.11349)
    s = score(res, truth)
    assert s["amplitudes"]["found_fraction"] == 1.0 and s["amplitudes"]["rms_deg"] < 0.1
    assert s["angle"]["rms_deg"] < 0.1
    assert res.details["radius"]["contradicted"]
    assert res.details["radius"]["estimate_m"] == pytest.approx(cfg.radius, rel=0.01)


def test_law_rounds_that_do_not_settle_keep_the_best_fit():
    """bench_sweep seed 2's #30: 19 deg, a 55 Hz logger, light dry friction, gains 5 % off,
    the radius given 22 % short, time stamps to the microsecond. The damping law's rounds
    went back and forth (no law, then viscous, in turn; each fits the windows to itself) and
    the last, viscous, had slipped the chain by a half swing (every side turned after 80 s,
    the angle 11 deg RMS off, the radius 20 % long); the no-law rounds fitted the data much
    better. Rounds that do not settle now end with the one the data take best."""
    from pendulum_id.sim.simulate import SimulationConfig
    cfg = SimulationConfig(
        phi0_deg=-18.751206775344485, length_eq=1.6496664430662002,
        radius=1.3116102586215936, viscous=0.002, dry=0.001076708263940229,
        hold=2.2259440747658488, duration=130.0, rate=54.55330157254618,
        noise=0.02864705247550235, bias_t=-0.004765188995803624, bias_n=0.09592796513660726,
        bias_drift_t=0.05140843011529492, bias_drift_n=-0.008354120729961667,
        scale_t=0.04970777749509846, scale_n=-0.033190537244629656,
        misalignment_deg=-2.734178309293591, vibration=0.010133934493165653,
        vibration_hz=19.398552045239743, jitter=0.0003864621968529346,
        loss=0.000384580943006928, loss_burst=15.810528812792946,
        spikes=0.0004947016771201437, spike_size=9.861725507175745, quantize=True,
        seed=1040718765)
    rec, truth = simulate(cfg)
    rec = logged(rec)                               # the logger's microseconds
    res = analyze(rec, radius=1.0288179470795162)
    s = score(res, truth)
    assert s["amplitudes"]["found_fraction"] == 1.0 and s["amplitudes"]["rms_deg"] < 0.15
    assert s["angle"]["rms_deg"] < 0.12
    assert res.details["radius"]["estimate_m"] == pytest.approx(cfg.radius, rel=0.01)


def test_a_79_deg_release_under_strong_air_drag_is_measured_without_lapack_on_stderr(capfd):
    """bench_sweep seed 2's #130: 79 deg under strong air drag (c 0.159 /rad), the radius given
    22 % short. The fit ran off the data from its first stage (11 deg RMS), its law rounds'
    normal equations went to NaN and LAPACK printed "On entry to DLASCL parameter number 4
    had an illegal value" four times. With the release's time a term of the fit and the
    windows' steps bounded it is measured, and nothing reaches the user's terminal."""
    from pendulum_id.sim.simulate import SimulationConfig
    cfg = SimulationConfig(
        phi0_deg=78.97518746265918, length_eq=0.24555711596794552,
        radius=0.2679688796856867, viscous=0.0, quadratic=0.15885335992915522, dry=0.0,
        hold=2.7434612791599653,
        duration=130.0, rate=401.3050858401713, noise=0.005266172108010581,
        bias_t=-0.0234315427010455, bias_n=0.06746487228176612,
        bias_drift_t=0.09455599794639097, bias_drift_n=0.022855961282975096,
        scale_t=-0.0011748297072481026, scale_n=-0.009835013590420973,
        misalignment_deg=-4.334030036367318, vibration=0.24887329773790412,
        vibration_hz=111.85417097964496, jitter=0.00022067620265974,
        loss=0.021829162863542088, loss_burst=24.59023273837002,
        spikes=0.0006840848890227666, spike_size=18.060281246281896, quantize=True,
        seed=148834306)
    rec, truth = simulate(cfg)
    rec = logged(rec)
    s = score(analyze(rec, radius=0.20818313388265253), truth)
    assert s["amplitudes"]["found_fraction"] == 1.0
    assert s["amplitudes"]["rms_deg"] < 0.05 and s["angle"]["rms_deg"] < 0.05, s
    out, err = capfd.readouterr()
    assert "DLASCL" not in out + err


def test_a_fit_whose_normal_equations_are_not_finite_raises_before_lapack_prints(capfd):
    """A state thrown off the data (here: a sensor gain that is no number) gives normal
    equations that are not finite: the fit raises the LinAlgError lstsq raised there (the law
    rounds catch it and keep the round before), before LAPACK writes its own message."""
    from dataclasses import replace

    from pendulum_id import AnalysisConfig
    from pendulum_id.methods import PaperMethod
    from pendulum_id.methods.eomfit.chain import start_fit
    from pendulum_id.methods.eomfit.fit import fit
    from pendulum_id.methods.eomfit.method import coarse_config
    rec, _ = sim(duration=20.0, noise=0.02, seed=4)
    config = AnalysisConfig(sample_rate=rec.sample_rate, radius=rec.meta["radius"])
    coarse = PaperMethod(coarse_config(config)).run(rec.t, rec.a_t, rec.a_n)
    start = start_fit(rec.t, rec.a_t, rec.a_n, rec.sample_rate, rec.meta["radius"], coarse)
    m = start.state.sensor.m.copy()
    m[1, 1] = np.nan
    state = replace(start.state, sensor=replace(start.state.sensor, m=m))
    with pytest.raises(np.linalg.LinAlgError, match="not finite"):
        with np.errstate(invalid="ignore", over="ignore"):
            fit(state, start.samples, max_iter=2)
    out, err = capfd.readouterr()
    assert "DLASCL" not in out + err


def test_the_swing_goes_on_through_a_gap_longer_than_a_period():
    """1.6 s of samples lost (a period is 1.26 s) in the middle of a 30 s swing: the three
    windows in the gap are not measured, but they do not end the swing as three faded ones
    would (bench_sweep #117 stopped at the gap, with 26 of its 30 amplitudes unmeasured);
    every amplitude outside it is found, and none is made up in it."""
    from pendulum_id.core.recording import Recording
    rec, truth = sim(duration=30.0, noise=0.03, seed=5)
    keep = (rec.t < 10.0) | (rec.t > 11.6)
    rec = Recording(rec.t[keep], rec.a_t[keep], rec.a_n[keep], rec.sample_rate, dict(rec.meta))
    res = analyze(rec, radius=0.42)
    tt = truth.turning_points[:, 0]
    outside = (tt > truth.release_t + 0.3) & ((tt < 10.0 - 0.4) | (tt > 11.6 + 0.4))
    found = [tp.t for tp in res.turning_points]
    assert max(found) > 28.0
    assert all(np.min(np.abs(np.array(found) - x)) < 0.05 for x in tt[outside])
    assert score(res, truth)["amplitudes"]["rms_deg"] < 0.05
    assert not any(10.0 - 0.3 < x < 11.6 + 0.3 for x in found)     # none made up in the gap


def test_spikes_on_a_fast_swing_at_a_low_rate():
    """An 84 deg release on a 73 Hz logger with a spike on one sample in a thousand
    (bench_sweep #132): a_n moves by 2 m/s^2 a sample there, spikes on it passed the cleaning
    and pulled every amplitude 0.6 deg out; now they are taken out, and the amplitudes are
    within 0.1 deg RMS."""
    from pendulum_id.sim.simulate import SimulationConfig
    cfg = SimulationConfig(phi0_deg=-83.6, length_eq=0.3414, radius=0.2271, viscous=0.0068,
                           hold=1.0, duration=30.0, rate=73.33, noise=0.0065, spikes=0.0009,
                           spike_size=15.0, seed=132)
    rec, truth = simulate(cfg)
    res = analyze(rec, radius=cfg.radius)
    assert res.cleaning.spikes >= 0.8 * truth.spiked.sum()
    amp = score(res, truth)["amplitudes"]
    assert amp["found_fraction"] == 1.0 and amp["rms_deg"] < 0.1


def test_a_law_round_that_throws_the_turning_points_off_a_swing_is_not_taken():
    """The guard's rule on its own: amplitudes of a swing hold (a round may move them by
    tens of percent: the right law after the coarse exponential decay at 85 deg); one over
    180 deg, or not finite, does not; nor a swing's windows held at one time (the arm stuck
    at its first turning point, every later window there), where faded ones may be (stuck at
    the stop), and noisy ones may cross a little."""
    from pendulum_id.methods.eomfit.chain import law_round_holds
    from pendulum_id.methods.eomfit.fit import Windows

    def windows(amp, t0=None):
        n = len(amp)
        t0 = 0.5 * np.arange(n) if t0 is None else np.asarray(t0, float)
        start = 100 * np.arange(n)
        return Windows(t0, np.asarray(amp, float), start, start + 100, np.zeros(n, bool))

    amp = np.radians([40.0, -39.0, 38.0, -37.0, 0.01])
    assert law_round_holds(windows(amp)) and law_round_holds(windows(amp * 1.3))
    assert not law_round_holds(windows(np.r_[amp[:4], math.radians(621.0)]))
    assert not law_round_holds(windows(np.r_[amp[:4], np.nan]))
    assert law_round_holds(windows(amp, [0.0, 0.5, 1.0, 1.5, 1.5]))     # stuck at the stop
    assert law_round_holds(windows(amp, [0.0, 0.5, 0.45, 1.0, 1.5]))    # crossed by noise
    assert not law_round_holds(windows(amp, [0.0, 0.5, 0.5, 0.5, 0.5]))


def test_a_repair_that_makes_the_chain_fit_worse_is_not_taken():
    """bench_sweep #110 (dry friction at 25 deg, 84 Hz, vibration at 17.9 Hz, the radius
    given 47 % short): a repair of the chain, restarted from predictions of a period gone
    25 % long, made the windows beat against the swing; the fit followed them, put the
    sensor at the centre of oscillation (a_t read as noise) and the swing 'stopped' at
    26.9 s with 21 % of the amplitudes found and the angle 10 deg off. A repair that raises
    the chain's chi^2 is not taken: every amplitude, within 0.15 deg RMS."""
    from pendulum_id.sim.simulate import SimulationConfig
    cfg = SimulationConfig(
        phi0_deg=25.298916886968616, length_eq=0.4978457511366067, radius=0.6123055710783137,
        viscous=0.002, dry=0.010245949713686605, hold=1.7382625094761726, duration=130.0,
        rate=84.21892510004814, noise=0.009711114534122808, bias_t=-0.052104092372148664,
        bias_n=0.038123797219097005, bias_drift_t=0.08786743697038496,
        bias_drift_n=0.07477143910743195, scale_t=0.022662443077765465,
        scale_n=0.007986903108589391, misalignment_deg=-3.002113651366373,
        vibration=0.23699792562691394, vibration_hz=17.903002756909707,
        jitter=0.0009775314718030077, loss=0.02282038524703315, loss_burst=2.4861988992709145,
        spikes=0.0001703271550696376, spike_size=9.83517956771987, quantize=True,
        seed=1724298117)
    from pendulum_id.core.recording import Recording
    rec, truth = simulate(cfg)
    t = np.round(rec.t / 1e-4) * 1e-4              # the logger's 0.1 ms time stamps
    keep = np.concatenate([[True], np.diff(t) > 0])
    rec = Recording(t[keep], rec.a_t[keep], rec.a_n[keep], rec.sample_rate, dict(rec.meta))
    res = analyze(rec, radius=0.32305211024687885)
    s = score(res, truth)
    assert s["amplitudes"]["found_fraction"] == 1.0
    assert s["amplitudes"]["rms_deg"] < 0.15
    assert res.details["period_model"]["L_eq_m"] == pytest.approx(cfg.length_eq, rel=0.005)
    assert any("not the 0.323052 m given" in w for w in res.warnings)


def test_a_swing_damped_out_in_three_periods_is_measured():
    """viscous 1 1/s on the paper's pendulum (damping ratio 0.2: 40 deg held, 20.7, 10.9,
    5.7, 3.0, 1.6 deg): the spectrum over the recording has no clear line (the release's
    step outweighs a swing that lasts 4 s of 20), the pass tuned to it found no turning
    point, and the recording was refused. The untuned pass finds the swing."""
    from pendulum_id.sim.simulate import SimulationConfig
    cfg = SimulationConfig(phi0_deg=-40.0, length_eq=0.388, radius=0.42, viscous=1.0,
                           hold=1.5, duration=20.0, rate=200.0, noise=0.03, seed=5)
    rec, truth = simulate(cfg)
    res = analyze(rec)                      # the radius from the data
    s = score(res, truth, min_amplitude_deg=1.0)["amplitudes"]
    assert s["found"] == s["true"] == 5
    assert s["rms_deg"] == pytest.approx(0.0, abs=0.15)
    assert res.details["damping"]["viscous_per_s"] == pytest.approx(1.0, rel=0.1)
    # with the radius given the fit finds the swing too, its sensor model further off
    s = score(analyze(rec, radius=0.42), truth, min_amplitude_deg=1.0)["amplitudes"]
    assert s["found"] == 5 and s["rms_deg"] < 0.4


def test_a_swing_damped_out_at_the_start_of_a_long_rest_is_measured():
    """The same swing (damping ratio 0.2) at the start of 130 s, most of them at rest, at
    501 Hz: the spectrum's strongest line was the rest's noise, the pass tuned to it found
    three turning points of noise 26 s apart, the fit from them none, and the recording was
    refused ("only 1 turning point measured"). Where the tuning had no clear line, the
    untuned pass is the one after (EomFitMethod._untuned_config)."""
    rec, truth = sim(130.0, viscous=1.0, seed=1)
    res = analyze(rec)                      # the radius from the data
    s = score(res, truth, min_amplitude_deg=1.0)["amplitudes"]
    assert s["found"] == s["true"] == 5
    assert s["rms_deg"] == pytest.approx(0.0, abs=0.1)
    assert res.details["radius"]["estimate_m"] == pytest.approx(0.42, rel=0.01)


def test_a_small_swing_the_recording_starts_in_is_not_taken_for_a_rest():
    """A crane's log: 3 deg on 5 m (r/L_eq 0.95) from the first sample, no hold. a_t and a_n
    move by 0.03-0.04 m/s^2, inside the rest's tolerance (0.3 m/s^2): the coarse pass took
    the whole recording for a rest never left, and it was refused. The pass without a rest
    looked for finds the swing."""
    from pendulum_id.core.recording import Recording
    from pendulum_id.sim.simulate import SimulationConfig
    cfg = SimulationConfig(phi0_deg=3.0, length_eq=5.0, radius=4.75, viscous=0.003,
                           quadratic=0.05, hold=3.0, duration=120.0, rate=100.0, noise=0.02,
                           seed=13, bias_t=0.03, bias_n=-0.04, scale_t=0.01, scale_n=-0.01,
                           misalignment_deg=1.0)
    rec, truth = simulate(cfg)
    k = int(7.1 * cfg.rate)                 # 4.1 s into the swing, 1.9 s from a turning point
    cut = Recording(rec.t[k:] - rec.t[k], rec.a_t[k:], rec.a_n[k:], rec.sample_rate, {})
    res = analyze(cut)
    assert res.release is None
    t_true = truth.turning_points[:, 0] - rec.t[k]
    a_true = np.degrees(truth.turning_points[:, 1])
    errs = []
    for tp in res.turning_points:
        j = int(np.argmin(np.abs(t_true - tp.t)))
        assert abs(t_true[j] - tp.t) < 0.1
        errs.append(math.degrees(tp.angle) - a_true[j])
    assert len(errs) >= 45                   # of 52 in the data
    assert np.sqrt(np.mean(np.square(errs))) == pytest.approx(0.0, abs=0.08)


@pytest.mark.parametrize("length,ratio,amp,periods", [(5.0, 0.95, 14.0, 2.1),
                                                      (2.0, 0.8, 8.0, 2.45)])
def test_a_recording_that_starts_in_the_swing(length, ratio, amp, periods):
    """No hold: the data start ``periods`` periods after the release, a mount turned 1 deg.
    A long pendulum's turning point (5 m), or a small swing's half swing (8 deg on 2 m),
    stays within the rest's tolerance for 0.4 s and more: the coarse pass took it for a
    hold and its end for a release, and every side came out wrong (14.4 and 7.2 deg RMS).
    a_t does not step there: analysed from the first sample, each side from a_t less the
    offset of the first two turning points."""
    from pendulum_id.core.recording import Recording
    from pendulum_id.sim.simulate import SimulationConfig
    period = 2.0 * math.pi * math.sqrt(length / 9.80665)
    cfg = SimulationConfig(phi0_deg=amp, length_eq=length, radius=ratio * length,
                           viscous=0.003, quadratic=0.05, hold=3.0, duration=3.0 + 30 * period,
                           rate=100.0, noise=0.02, seed=21, bias_t=0.03, bias_n=-0.04,
                           scale_t=0.01, scale_n=-0.01, misalignment_deg=1.0)
    rec, truth = simulate(cfg)
    k = int(np.searchsorted(rec.t, cfg.hold + periods * period))
    cut = Recording(rec.t[k:] - rec.t[k], rec.a_t[k:], rec.a_n[k:], rec.sample_rate, {})
    res = analyze(cut)
    assert res.release is None
    assert any("a swing the data start in" in w for w in res.warnings)
    t_true = truth.turning_points[:, 0] - rec.t[k]
    errs = []
    for tp in res.turning_points:
        j = int(np.argmin(np.abs(t_true - tp.t)))
        assert abs(t_true[j] - tp.t) < 0.05 * period
        errs.append(math.degrees(tp.angle - truth.turning_points[j, 1]))
    assert len(errs) >= 50
    assert np.sqrt(np.mean(np.square(errs))) == pytest.approx(0.0, abs=0.05)


def _long_swing_started_in(length: float, radius: float, amp: float, periods: int,
                           noise: float, seed: int, **sensor):
    """A small swing of a long pendulum (light viscous damping and air drag, 140 Hz, held
    2 s), recorded from 1.3 periods after its release for ``periods`` periods: the recording
    (its own times) and the truth with the turning points after its start."""
    from pendulum_id.core.recording import Recording
    from pendulum_id.sim.simulate import SimulationConfig
    period = 2.0 * math.pi * math.sqrt(length / 9.80665)
    cfg = SimulationConfig(phi0_deg=amp, length_eq=length, radius=radius, viscous=0.002,
                           quadratic=0.03, hold=2.0, duration=2.0 + periods * period,
                           rate=140.0, noise=noise, seed=seed, **sensor)
    rec, truth = simulate(cfg)
    k = int(np.searchsorted(rec.t, cfg.hold + 1.3 * period))
    tps = truth.turning_points
    return (Recording(rec.t[k:], rec.a_t[k:], rec.a_n[k:], rec.sample_rate, {}),
            dataclasses.replace(truth,
                                turning_points=tps[tps[:, 0] > rec.t[k] + 0.05 * period]))


@pytest.mark.parametrize("radius", [6.4, None])
def test_a_long_pendulums_small_swing_the_recording_starts_in(radius):
    """8 deg on 8 m from 1.3 periods on: the swing stays within the rest's tolerance for
    0.63 of a period, the coarse pass saw an arm let go at 0.7 deg, and the fit put every
    later turning point from it (7.3 deg RMS). The swing after it is larger than an arm let
    go there can swing: analysed from the first sample."""
    rec, truth = _long_swing_started_in(8.0, 6.4, 8.0, 15, noise=0.05, seed=25)
    period = 2.0 * math.pi * math.sqrt(8.0 / 9.80665)
    res = analyze(rec, radius=radius)
    assert res.release is None
    assert any("a swing the data start in" in w for w in res.warnings)
    errs = []
    for tp in res.turning_points:
        j = int(np.argmin(np.abs(truth.turning_points[:, 0] - tp.t)))
        assert abs(truth.turning_points[j, 0] - tp.t) < 0.05 * period
        errs.append(math.degrees(tp.angle - truth.turning_points[j, 1]))
    assert len(errs) >= 25
    assert np.sqrt(np.mean(np.square(errs))) == pytest.approx(0.0, abs=0.08)


def test_a_small_swing_under_a_drifting_normal_bias_is_measured():
    """5 deg on 6 m, no hold, no radius, a_n's bias drifting by 0.1 m/s^2 over the recording:
    a_n dips by 0.02 m/s^2 at a turning point, the drift lifts every other one out of the
    coarse pass's sight, and its periods came out twice the spectrum's line: refused ("only
    0 turning points found"). The turning points from a_t's extremes."""
    rec, truth = _long_swing_started_in(6.0, 7.2, 5.0, 20, noise=0.03, seed=23,
                                        bias_drift_n=0.1)
    res = analyze(rec)
    s = score(res, truth)
    assert len(res.turning_points) >= 34
    assert s["angle"]["rms_deg"] == pytest.approx(0.0, abs=0.06)


def test_without_a_release_or_a_radius_an_undecided_mirror_is_said():
    """5 deg on 6 m, no hold, no radius: a_n rises by 0.1 m/s^2 from a turning point to the
    bottom, under 0.03 m/s^2 of noise, and the line through its extremes tells neither the
    sides nor their mirror (every side the other, the sensor at 5.0 m for 7.2). The coarse
    sides stand, and the result says that the data do not tell them."""
    rec, _ = _long_swing_started_in(6.0, 7.2, 5.0, 30, noise=0.03, seed=23)
    res = analyze(rec)
    said = [w for w in res.warnings if "do not tell them from their mirror" in w]
    assert len(said) == 1 and "give --radius M" in said[0]
    mirror = float(said[0].split("at about ")[1].split(" m")[0])
    assert mirror == pytest.approx(5.0, rel=0.05)
    assert res.details["radius"]["estimate_m"] == pytest.approx(7.2, rel=0.02)


def test_without_a_release_or_a_radius_a_ns_extremes_tell_the_mirror():
    """No hold, no radius: a_t = g (1 - r/L_eq) sin(phi) is the same for every side flipped
    and r/L_eq on the other side of 1. The coarse pass read r/L_eq 1.38 for 0.70 from its
    filtered extremes of a_n (the filter lifts the minima), and every side came out flipped
    (49.5 deg RMS; a_t's gain 0.65, the radius 0.95 m for 0.52). The line through the raw
    extremes of a_n, which holds no side, tells the mirror (0.064 deg)."""
    from pendulum_id.core.recording import Recording
    from pendulum_id.sim.simulate import SimulationConfig
    cfg = SimulationConfig(phi0_deg=35.0, length_eq=0.742, radius=0.522, viscous=0.0076,
                           dry=0.0042, hold=2.8, duration=50.0, rate=193.0, noise=0.0126,
                           bias_t=-0.074, bias_n=0.090, bias_drift_t=-0.086,
                           bias_drift_n=-0.033, scale_t=0.004, scale_n=0.047,
                           misalignment_deg=0.76, vibration=0.126, vibration_hz=19.2,
                           seed=97)           # bench_sweep.py --seed 1 --mid-swing #97
    rec, truth = simulate(cfg)
    k = int(np.searchsorted(rec.t, cfg.hold + 2.25 * 2.0 * math.pi / cfg.omega0))
    cut = Recording(rec.t[k:], rec.a_t[k:], rec.a_n[k:], rec.sample_rate, {})
    res = analyze(cut)
    tps = truth.turning_points
    errs = []
    for tp in res.turning_points:
        j = int(np.argmin(np.abs(tps[:, 0] - tp.t)))
        errs.append(math.degrees(tp.angle - tps[j, 1]))
    assert len(errs) >= 35
    assert np.sqrt(np.mean(np.square(errs))) == pytest.approx(0.0, abs=0.1)
    assert res.details["radius"]["estimate_m"] == pytest.approx(0.522, rel=0.01)


def test_without_a_release_a_radius_given_across_the_centre_does_not_flip_the_sides():
    """No hold, the radius given 30 % short (r/L_eq 0.76 for 1.08): the coarse pass's sides
    follow the radius given, the mirror of the swing's; a_n's extremes put r beyond L_eq and
    the sides are flipped back (bench_sweep.py --seed 1 --mid-swing #137: every side wrong,
    7.2 deg angle RMS, before)."""
    from pendulum_id.core.recording import Recording
    from pendulum_id.sim.simulate import SimulationConfig
    cfg = SimulationConfig(phi0_deg=-35.2, length_eq=0.460, radius=0.498, viscous=0.0021,
                           quadratic=0.166, hold=1.3, duration=90.0, rate=683.0, noise=0.0061,
                           bias_t=0.018, bias_n=-0.041, bias_drift_t=0.040, bias_drift_n=0.089,
                           scale_t=0.044, scale_n=0.012, misalignment_deg=2.57,
                           vibration=0.23, vibration_hz=202.0, seed=137)
    rec, truth = simulate(cfg)
    k = int(np.searchsorted(rec.t, cfg.hold + 1.46 * 2.0 * math.pi / cfg.omega0))
    cut = Recording(rec.t[k:], rec.a_t[k:], rec.a_n[k:], rec.sample_rate, {})
    res = analyze(cut, radius=0.348)
    tps = truth.turning_points
    errs = []
    for tp in res.turning_points:
        j = int(np.argmin(np.abs(tps[:, 0] - tp.t)))
        if abs(tps[j, 1]) >= math.radians(5.0):
            errs.append(math.degrees(tp.angle - tps[j, 1]))
    assert len(errs) >= 30
    assert np.sqrt(np.mean(np.square(errs))) == pytest.approx(0.0, abs=0.15)
    assert res.details["radius"]["contradicted"]


@pytest.mark.parametrize("phi0,c", [(85.0, 0.3), (70.0, 0.5)])
def test_air_drag_that_takes_half_the_swing_in_a_half_swing(phi0, c):
    """Air drag alone, strong enough that the first half swing loses a third to a half of the
    release (85 deg -> 51 deg at c = 0.3 /rad, 70 -> 37 at 0.5) and the tenth a degree: no
    exponential decay follows that, and the windows first fitted under the coarse one left
    the sensor model to take up the rest (a_n's gain 0.59, biases of 4 m/s^2 on an ideal
    sensor; amplitudes 4.3 and 15.7 deg RMS off). Such a fit starts once more under the law
    of the coarse amplitudes, air drag alone where they tell it (chain.fit_from)."""
    rec, truth = sim(130.0, phi0_deg=phi0, viscous=0.0, quadratic=c, seed=6)
    res = analyze(rec, radius=0.42)
    s = score(res, truth)
    assert s["amplitudes"]["found_fraction"] == 1.0
    assert s["amplitudes"]["rms_deg"] < 0.1, s["amplitudes"]
    assert s["angle"]["rms_deg"] < 0.05, s["angle"]
    sensor = res.details["sensor"]
    assert sensor["gain_n"] == pytest.approx(1.0, abs=0.02)
    assert abs(sensor["bias_n_m_s2"]) < 0.1
    assert res.details["damping"]["law"] == "quadratic" or \
        res.details["damping"]["quadratic_per_rad"] == pytest.approx(c, rel=0.1)


def test_the_coarse_law_may_be_air_drag_alone():
    """chain.coarse_laws on coarse amplitudes: a viscous decay gives a viscous law (both);
    losses that fall as A^2 from 85 deg give air drag alone for a fit started again (a
    viscous term at its bound 0 is no law with one: required, the law was viscous 0.31 1/s,
    20 deg off at the first turning point), a viscous one for the chain's first check."""
    from pendulum_id.core.records import TurningPoint
    from pendulum_id.methods.eomfit.chain import coarse_decay, coarse_laws
    from pendulum_id.methods.eomfit.damping import DampingLaw, half_swing_loss

    w0 = 5.0

    def turning_points(law, a0):
        amps = [a0]
        for _ in range(40):
            amps.append(amps[-1] - float(half_swing_loss(np.array([amps[-1]]), w0 ** 2,
                                                          law)[0]))
        half = math.pi / w0
        return [TurningPoint(k * half, a * (-1) ** k) for k, a in enumerate(amps)]

    viscous = turning_points(DampingLaw(viscous=0.02), math.radians(40.0))
    first, again = coarse_laws(viscous, w0, coarse_decay(viscous))
    for law in (first, again):
        assert law.viscous == pytest.approx(0.02, rel=0.05) and law.quadratic == 0.0

    air = turning_points(DampingLaw(quadratic=0.3), math.radians(85.0))
    first, again = coarse_laws(air, w0, coarse_decay(air))
    assert again.viscous == 0.0 and again.quadratic == pytest.approx(0.3, rel=0.02)
    assert first.viscous > 0.0                          # the chain's first check: viscous
