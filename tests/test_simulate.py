"""Tests of the pendulum and sensor simulator (pendulum_id.sim.simulate)."""

from __future__ import annotations

import json
import math
from dataclasses import asdict

import numpy as np
import pytest
from scipy.special import ellipk

from pendulum_id.core import physics
from pendulum_id.core.errors import InputError, ParameterError
from pendulum_id.sim.simulate import (
    SimulationConfig,
    Truth,
    load_truth,
    paper_demo_config,
    save_truth,
    simulate,
    solve_motion,
    write_csv,
)

G = physics.STANDARD_GRAVITY


def quiet(**kw) -> SimulationConfig:
    """A short noise-free configuration of the paper's pendulum."""
    base = dict(duration=12.0, hold=1.0, rate=500.0, seed=1)
    base.update(kw)
    return SimulationConfig(**base)


# --- dynamics ------------------------------------------------------------------------------

def test_undamped_small_angle_period_matches_series():
    phi0 = 0.1                                     # rad; next series term ~2e-10
    cfg = quiet(phi0_deg=math.degrees(phi0), viscous=0.0, duration=10.0)
    tp = solve_motion(cfg, [0.0]).turning_points
    periods = tp[2:, 0] - tp[:-2, 0]
    t0 = 2 * math.pi * math.sqrt(cfg.length_eq / G)
    expected = t0 * (1 + phi0**2 / 16 + 11 * phi0**4 / 3072)
    np.testing.assert_allclose(periods, expected, rtol=1e-6)
    np.testing.assert_allclose(np.abs(tp[:, 1]), phi0, atol=1e-9)


def test_undamped_large_angle_period_is_the_elliptic_integral_and_energy_is_kept():
    cfg = quiet(phi0_deg=-40.0, viscous=0.0, duration=15.0)
    t = np.linspace(0.0, cfg.duration, 20001)
    m = solve_motion(cfg, t)
    a = math.radians(40.0)
    exact = 4 * ellipk(math.sin(a / 2) ** 2) / cfg.omega0
    np.testing.assert_allclose(m.turning_points[2:, 0] - m.turning_points[:-2, 0], exact,
                               rtol=1e-9)
    np.testing.assert_allclose(np.abs(m.turning_points[:, 1]), a, atol=1e-9)
    energy = 0.5 * m.omega**2 - cfg.omega0**2 * np.cos(m.phi)
    assert np.ptp(energy) < 1e-7 * cfg.omega0**2
    assert np.sign(m.turning_points[0, 1]) == 1     # released on the right, swings left
    assert m.stop_t is None


def test_viscous_small_amplitude_decrement_is_minus_viscous():
    cfg = quiet(phi0_deg=2.0, viscous=0.05, duration=20.0)
    _, truth = simulate(cfg)
    periods = truth.periods()
    assert len(periods) > 20
    for p in periods:
        assert p["delta_per_s"] == pytest.approx(-cfg.viscous, rel=0.01)
    assert {p["side"] for p in periods} == {"left", "right"}


def test_turning_points_have_zero_angular_velocity():
    cfg = quiet(viscous=0.03, quadratic=0.05, duration=8.0)
    tp = solve_motion(cfg, [0.0]).turning_points
    h = 1e-6
    before = solve_motion(cfg, tp[:, 0] - h)
    after = solve_motion(cfg, tp[:, 0] + h)
    # phi' = phi''*(t - t_k) near a turning point: opposite signs, size |phi''|*h
    assert np.all(np.sign(before.omega) == -np.sign(after.omega))
    np.testing.assert_allclose(np.abs(before.omega), np.abs(before.epsilon) * h, rtol=1e-3)
    np.testing.assert_allclose(before.phi, tp[:, 1], atol=1e-9)


def test_dry_friction_sticks_and_reports_the_stop():
    cfg = quiet(dry=0.5, viscous=0.0, duration=20.0)
    rec, truth = simulate(cfg)
    assert truth.stop_t is not None and cfg.hold < truth.stop_t < cfg.duration
    w0sq = cfg.omega0**2
    stop_phi = truth.turning_points[-1, 1]
    assert truth.stop_t == truth.turning_points[-1, 0] and truth.stop_angle == stop_phi
    assert w0sq * abs(math.sin(stop_phi)) <= cfg.dry
    # every earlier turning point could move on
    assert np.all(w0sq * np.abs(np.sin(truth.turning_points[:-1, 1])) > cfg.dry)
    after = truth.t_true >= truth.stop_t
    assert after.sum() > 100
    assert np.all(truth.phi[after] == stop_phi) and np.all(truth.omega[after] == 0)
    np.testing.assert_allclose(rec.a_t[after], G * math.sin(stop_phi), atol=1e-12)
    d = truth.to_json_dict(samples=False)
    assert d["stop_t"] == truth.stop_t
    assert d["stop_angle_deg"] == pytest.approx(math.degrees(stop_phi))


def test_dry_friction_small_amplitude_loses_two_dry_over_omega0sq_per_swing():
    cfg = quiet(phi0_deg=5.0, dry=0.05, viscous=0.0, duration=12.0)
    tp = solve_motion(cfg, [0.0]).turning_points
    amps = np.abs(np.r_[math.radians(5.0), tp[:, 1]])
    np.testing.assert_allclose(-np.diff(amps)[:-1], 2 * cfg.dry / cfg.omega0**2, rtol=0.01)


def test_sticks_at_release_when_friction_beats_gravity():
    cfg = quiet(phi0_deg=1.0, dry=1.0, duration=3.0)
    _, truth = simulate(cfg)
    assert truth.stop_t == cfg.hold and len(truth.turning_points) == 0
    assert np.all(truth.phi == pytest.approx(math.radians(1.0)))


# --- sensor --------------------------------------------------------------------------------

def test_at_rest_before_release_and_just_after_release():
    cfg = quiet(rate=1000.0, hold=2.0, duration=2.5)      # a sample exactly at t = hold
    rec, truth = simulate(cfg)
    phi0 = math.radians(cfg.phi0_deg)
    before = truth.t_true < cfg.hold
    assert np.all(rec.a_t[before] == G * math.sin(phi0))
    assert np.all(rec.a_n[before] == G * math.cos(phi0))
    k = int(np.flatnonzero(truth.t_true == cfg.hold)[0])
    # at release phi'' = -omega0^2 sin(phi0), phi' = 0: a_t = g sin(phi0)(1 - r/L_eq)
    expected = G * math.sin(phi0) * (1 - cfg.radius / cfg.length_eq)
    assert rec.a_t[k] == pytest.approx(expected, abs=1e-6)
    assert rec.a_n[k] == pytest.approx(G * math.cos(phi0), abs=1e-6)
    m = solve_motion(cfg, [cfg.hold + 1e-9])
    a_t, _ = physics.specific_force(m.phi, m.omega, m.epsilon, cfg.radius)
    assert a_t[0] == pytest.approx(expected, abs=1e-6)


def test_misalignment_rotates_the_static_angle():
    cfg = quiet(misalignment_deg=3.0, duration=0.5)
    rec, _ = simulate(cfg)
    angle = np.degrees(physics.static_angle(rec.a_t, rec.a_n))
    np.testing.assert_allclose(angle, cfg.phi0_deg + 3.0, atol=1e-9)


def test_scale_bias_and_drift():
    cfg = quiet(duration=1.0, hold=9.0, scale_t=0.01, bias_n=0.1, bias_drift_n=0.2)
    rec, _ = simulate(cfg)
    phi0 = math.radians(cfg.phi0_deg)
    np.testing.assert_allclose(rec.a_t, 1.01 * G * math.sin(phi0), rtol=1e-12)
    assert rec.a_n[0] == pytest.approx(G * math.cos(phi0) + 0.1)
    assert rec.a_n[-1] == pytest.approx(G * math.cos(phi0) + 0.3)


def test_noise_has_the_requested_std():
    cfg = quiet(duration=10.0, hold=99.0, noise=0.05)
    rec, truth = simulate(cfg)
    assert np.std(rec.a_t - G * np.sin(truth.phi)) == pytest.approx(0.05, rel=0.05)
    assert np.std(rec.a_n - G * np.cos(truth.phi)) == pytest.approx(0.05, rel=0.05)


def test_spikes_are_isolated_and_saturation_clips():
    cfg = quiet(duration=20.0, hold=99.0, spikes=0.01, spike_size=60.0)
    rec, truth = simulate(cfg)
    idx = np.flatnonzero(truth.spiked)
    assert 0.005 < len(idx) / len(rec) < 0.015
    assert np.all(np.diff(idx) > 1)
    assert np.max(np.abs(np.r_[rec.a_t, rec.a_n])) == pytest.approx(5 * G)
    clean = ~truth.spiked
    assert np.all(rec.a_n[clean] == G * np.cos(truth.phi[clean]))
    assert truth.to_json_dict(samples=False)["spike_t"] == truth.t[idx].tolist()


def test_quantize_gives_multiples_of_the_lsb():
    rec, _ = simulate(quiet(duration=3.0, noise=0.02, quantize=True))
    lsb = G / 256
    np.testing.assert_allclose(rec.a_t / lsb, np.rint(rec.a_t / lsb), atol=1e-9)
    np.testing.assert_allclose(rec.a_n / lsb, np.rint(rec.a_n / lsb), atol=1e-9)


def test_vibration_amplitude():
    rec, truth = simulate(quiet(duration=2.0, hold=9.0, vibration=0.2, vibration_hz=30.0))
    dev = rec.a_t - G * np.sin(truth.phi)
    assert np.max(np.abs(dev)) == pytest.approx(0.2, rel=0.01)


# --- randomness, timing, loss --------------------------------------------------------------

def test_same_seed_same_output_different_seed_differs():
    kw = dict(duration=4.0, noise=0.03, jitter=2e-4, timestamp_error=5e-4, loss=0.05,
              spikes=0.002, vibration=0.05)
    r1, t1 = simulate(quiet(seed=7, **kw))
    r2, t2 = simulate(quiet(seed=7, **kw))
    r3, _ = simulate(quiet(seed=8, **kw))
    for name in ("t", "a_t", "a_n"):
        assert np.array_equal(getattr(r1, name), getattr(r2, name))
    assert np.array_equal(t1.phi, t2.phi) and np.array_equal(t1.t_true, t2.t_true)
    assert len(r1) != len(r3) or not np.array_equal(r1.a_t, r3.a_t)


def test_loss_removes_about_the_right_fraction_in_bursts():
    cfg = quiet(duration=300.0, hold=999.0, loss=0.1, loss_burst=20, seed=3)
    rec, truth = simulate(cfg)
    lost = cfg.n_samples - len(rec)
    assert lost / cfg.n_samples == pytest.approx(0.1, abs=0.02)
    assert rec.meta["n_lost"] == lost
    gaps = np.rint(np.diff(truth.t_true) * cfg.rate).astype(int) - 1
    bursts = gaps[gaps > 0]
    assert bursts.sum() <= lost and np.mean(bursts) == pytest.approx(20, rel=0.2)


def test_timestamps_strictly_increasing_with_jitter(tmp_path):
    # jitter 0.1 of the interval; timestamp error of a whole interval forces re-ordering
    cfg = quiet(duration=20.0, jitter=2e-4, timestamp_error=2e-3, seed=5)
    rec, truth = simulate(cfg)
    assert np.all(np.diff(rec.t) > 0) and np.all(np.diff(truth.t_true) >= 0)
    nominal = np.arange(len(rec)) / cfg.rate
    assert np.std(truth.t_true - nominal) == pytest.approx(2e-4, rel=0.05)
    assert np.abs(np.mean(rec.t - nominal)) < 1e-4          # sorting adds no bias
    path = tmp_path / "rec.csv"
    write_csv(rec, path)
    t = np.loadtxt(path, delimiter=",", skiprows=1)[:, 0]
    assert np.all(np.diff(t) > 0)


def test_nominal_grid_without_jitter():
    cfg = quiet(duration=2.0)
    rec, truth = simulate(cfg)
    assert len(rec) == 1001 and rec.sample_rate == cfg.rate
    np.testing.assert_array_equal(truth.t_true, np.arange(1001) / cfg.rate)
    np.testing.assert_allclose(rec.t, truth.t_true, atol=1e-5)


# --- files ---------------------------------------------------------------------------------

def test_csv_physical_and_counts_round_trip(tmp_path):
    rec, _ = simulate(quiet(duration=3.0, noise=0.05))
    p = tmp_path / "rec.csv"
    write_csv(rec, p)
    lines = p.read_text().splitlines()
    assert lines[0] == "t,a_t,a_n" and len(lines) == len(rec) + 1
    data = np.loadtxt(p, delimiter=",", skiprows=1)
    np.testing.assert_allclose(data[:, 1], rec.a_t, atol=1e-6)
    np.testing.assert_allclose(data[:, 0], rec.t, atol=1e-7)

    pc = tmp_path / "counts.csv"
    write_csv(rec, pc, counts=True)
    lines = pc.read_text().splitlines()
    assert lines[0] == "t,x,y"
    assert all(f.isdigit() for f in lines[1].split(",")[1:])
    c = np.loadtxt(pc, delimiter=",", skiprows=1)
    lsb = G / 256
    assert np.max(np.abs(physics.counts_to_acceleration(c[:, 1]) - rec.a_t)) <= lsb
    assert np.max(np.abs(physics.counts_to_acceleration(c[:, 2]) - rec.a_n)) <= lsb
    assert [q.name for q in tmp_path.iterdir() if q.name.endswith(".tmp")] == []


def test_truth_json_round_trip(tmp_path):
    cfg = quiet(duration=6.0, dry=0.3, noise=0.01, spikes=0.01)
    _, truth = simulate(cfg)
    d = truth.to_json_dict()
    assert set(d) >= {"release_t", "release_angle_deg", "stop_t", "stop_angle_deg",
                      "turning_points", "periods", "samples", "config"}
    assert d["release_t"] == cfg.hold and d["release_angle_deg"] == cfg.phi0_deg
    assert d["config"] == asdict(cfg)
    p = tmp_path / "truth.json"
    save_truth(truth, p)
    json.loads(p.read_text())
    back = load_truth(p)
    assert back.config == cfg and back.stop_t == truth.stop_t
    np.testing.assert_allclose(back.turning_points, truth.turning_points, rtol=1e-14)
    np.testing.assert_allclose(back.phi, truth.phi, rtol=1e-14, atol=1e-15)
    np.testing.assert_array_equal(back.t, truth.t)
    np.testing.assert_array_equal(back.spiked, truth.spiked)
    assert back.to_json_dict(samples=False) == truth.to_json_dict(samples=False)
    periods = d["periods"]
    tp = truth.turning_points
    assert periods[0]["period_s"] == pytest.approx(tp[2, 0] - tp[0, 0])
    assert periods[0]["side"] == ("left" if tp[0, 1] > 0 else "right")


def test_load_truth_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(InputError, match="bad.json"):
        load_truth(bad)
    bad.write_text(json.dumps({"release_t": 1.0}))
    with pytest.raises(InputError, match="bad.json"):
        load_truth(bad)
    with pytest.raises(InputError, match="missing.json"):
        load_truth(tmp_path / "missing.json")
    with pytest.raises(InputError):
        Truth.from_json_dict({"config": {"noise": -1}, "turning_points": []})


# --- configuration -------------------------------------------------------------------------

def test_paper_demo_config():
    cfg = paper_demo_config()
    assert (cfg.phi0_deg, cfg.length_eq, cfg.radius, cfg.viscous, cfg.noise, cfg.rate,
            cfg.duration, cfg.seed) == (-40.0, 0.388, 0.42, 0.019, 0.03, 501.476, 130.0, 2016)
    assert SimulationConfig().viscous == 0.019 and SimulationConfig().saturate is True


@pytest.mark.parametrize("field, value, match", [
    ("noise", -0.1, "noise"), ("rate", 0, "rate"), ("loss", 1.0, "loss"),
    ("loss_burst", 0.5, "loss_burst"), ("phi0_deg", 180.0, "phi0_deg"),
    ("spikes", 2.0, "spikes"), ("seed", 1.5, "seed"), ("quantize", 1, "quantize"),
    ("scale_n", -1.0, "scale_n"), ("bias_t", float("nan"), "bias_t"),
    ("length_eq", "x", "length_eq"),
])
def test_invalid_parameters_raise(field, value, match):
    with pytest.raises(ParameterError, match=match):
        SimulationConfig(**{field: value})


def test_solve_motion_accepts_unsorted_instants():
    cfg = quiet(duration=5.0)
    t = np.random.default_rng(0).uniform(0.0, 5.0, 500)
    a, b = solve_motion(cfg, t), solve_motion(cfg, np.sort(t))
    np.testing.assert_array_equal(a.phi[np.argsort(t)], b.phi)
    np.testing.assert_array_equal(a.epsilon[np.argsort(t)], b.epsilon)


def test_random_effects_use_independent_streams():
    r1, _ = simulate(quiet(duration=10.0, loss=0.05, seed=4))
    r2, _ = simulate(quiet(duration=10.0, loss=0.05, noise=0.1, seed=4))
    np.testing.assert_array_equal(r1.t, r2.t)          # same samples lost
    assert not np.array_equal(r1.a_t, r2.a_t)
