"""Input kinds, phone / IMU formats and the axes found by principal components."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from synth_phone import (
    RADIUS,
    gravity_free,
    gyro,
    motion,
    rotation,
    true_amplitudes,
    true_period,
    write_phyphox,
)

from pendulum_id.cli import main
from pendulum_id.core.errors import InputError
from pendulum_id.io.kinds import apply_kind, parse_axes, principal_axes, sniff_format
from pendulum_id.io.readers import read_recording
from pendulum_id.methods.freeswing.analysis import analyze_freeswing


@pytest.fixture(scope="module")
def truth():
    return motion(phi0_deg=20.0, duration=30.0)


def test_sniff_headers():
    lin = sniff_format('"Time (s)","Linear Acceleration x (m/s^2)","Linear Acceleration y '
                       '(m/s^2)","Linear Acceleration z (m/s^2)","Absolute acceleration (m/s^2)"')
    assert lin["format"] == "phyphox" and lin["kind"] == "linear_acceleration"
    assert lin["axes"] == {"x": 1, "y": 2, "z": 3} and lin["scale"] == 1.0
    acc = sniff_format('"Time (s)","Acceleration x (g)","Acceleration y (g)","Acceleration z (g)"')
    assert acc["kind"] == "specific_force" and acc["scale"] == pytest.approx(9.80665)
    gyr = sniff_format('"Time (s)","Gyroscope x (rad/s)","Gyroscope y (rad/s)",'
                       '"Gyroscope z (rad/s)","Absolute (rad/s)"')
    assert gyr["kind"] == "angular_rate" and gyr["scale"] == 1.0
    deg = sniff_format('"Time (s)","Gyroscope x (deg/s)","Gyroscope y (deg/s)",'
                       '"Gyroscope z (deg/s)"')
    assert deg["scale"] == pytest.approx(math.pi / 180)
    mb = sniff_format("epoch (ms),time (-13:00),elapsed (s),x-axis (g),y-axis (g),z-axis (g)")
    assert mb["format"] == "mbient" and mb["kind"] == "accelerometer" and mb["time"] == 2
    mbg = sniff_format("epoch (ms),time (-13:00),elapsed (s),x-axis (deg/s),y-axis (deg/s),"
                       "z-axis (deg/s)")
    assert mbg["kind"] == "angular_rate" and mbg["scale"] == pytest.approx(math.pi / 180)
    assert sniff_format("t,a_t,a_n") is None


def test_parse_axes():
    assert parse_axes("x") == [(0, 1.0)]
    assert parse_axes("-z,y") == [(2, -1.0), (1, 1.0)]
    with pytest.raises(InputError):
        parse_axes("q")


def test_plain_text_still_read(tmp_path):
    p = tmp_path / "r.csv"
    p.write_text("t,a_t,a_n\n0,0.1,9.8\n0.01,0.2,9.8\n0.02,0.1,9.8\n")
    rec = read_recording(p)
    assert rec.meta["format"] == "text" and "kind" not in rec.meta


def test_gravity_free_phyphox(tmp_path, truth):
    p = tmp_path / "lin.csv"
    write_phyphox(p, truth.t, gravity_free(truth))
    rec = read_recording(p)
    assert rec.meta["kind"] == "linear_acceleration" and rec.meta["format"] == "phyphox"
    assert rec.meta["xyz"].shape == (len(truth.t), 3)
    assert rec.meta["axes"]["tangential_label"] == "x"
    res = analyze_freeswing(rec, radius=RADIUS)
    d = res.to_dict()
    assert d["kind"] == "linear_acceleration" and len(d["segments"]) == 1
    T = true_period(truth, d["t_start"], d["t_end"])
    assert d["period_s"]["average"] == pytest.approx(T, rel=1e-3)
    # first amplitude after release within 0.5 deg of the truth
    assert abs(d["first_amplitude_deg"]) == pytest.approx(true_amplitudes(truth)[0], abs=0.5)
    # damping: viscous 0.02 1/s (small amplitudes decay as exp(-0.02 t))
    dm = d["damping"]
    assert dm["delta_per_s"] == pytest.approx(-0.02, rel=0.15)
    assert dm["delta_se_per_s"] > 0 and dm["tau_se_s"] > 0


def test_gravity_free_without_radius(tmp_path, truth):
    p = tmp_path / "lin.csv"
    write_phyphox(p, truth.t, gravity_free(truth))
    d = analyze_freeswing(read_recording(p)).to_dict()
    assert d["first_amplitude_deg"] is None
    assert all(a["angle_deg"] is None for a in d["amplitudes"])
    assert d["period_s"]["average"] > 0 and d["damping"]["delta_per_s"] < 0
    assert any("radius" in w for w in d["warnings"])


@pytest.mark.parametrize("unit", ["rad/s", "deg/s"])
def test_gyro_phyphox(tmp_path, truth, unit):
    p = tmp_path / "gyr.csv"
    w = gyro(truth)
    write_phyphox(p, truth.t, w if unit == "rad/s" else np.degrees(w), "angular_rate", unit)
    rec = read_recording(p)
    assert rec.meta["kind"] == "angular_rate"
    assert rec.meta["axes"]["tangential_label"] in ("z", "-z")
    d = analyze_freeswing(rec).to_dict()
    T = true_period(truth, d["t_start"], d["t_end"])
    assert d["period_s"]["average"] == pytest.approx(T, rel=1e-3)
    assert d["first_amplitude_deg"] == pytest.approx(true_amplitudes(truth)[0], abs=0.7)
    assert d["damping"]["delta_per_s"] == pytest.approx(-0.02, rel=0.15)


def test_tilted_three_axis(tmp_path, truth):
    p = tmp_path / "tilt.csv"
    R = rotation()
    write_phyphox(p, truth.t, gravity_free(truth) @ R.T)
    rec = read_recording(p)
    ax = rec.meta["axes"]
    assert ax["source"] == "principal components"
    # the recovered tangential and radial directions are R's first two columns (up to sign)
    assert abs(np.dot(ax["tangential"], R[:, 0])) > 0.999
    assert np.dot(ax["radial"], R[:, 1]) > 0.99
    d = analyze_freeswing(rec, radius=RADIUS).to_dict()
    assert abs(d["first_amplitude_deg"]) == pytest.approx(true_amplitudes(truth)[0], abs=0.5)
    T = true_period(truth, d["t_start"], d["t_end"])
    assert d["period_s"]["average"] == pytest.approx(T, rel=1e-3)


def test_principal_axes_gyro_tilted(truth):
    R = rotation(10, 40, -30)
    pa = principal_axes(gyro(truth) @ R.T, "angular_rate")
    assert abs(np.dot(pa["tangential"], R[:, 2])) > 0.999 and "radial" not in pa


def test_overrides(tmp_path, truth):
    p = tmp_path / "lin.csv"
    write_phyphox(p, truth.t, gravity_free(truth))
    rec = read_recording(p)
    r2 = apply_kind(rec, axes="-x,y")
    assert np.allclose(r2.a_t, -rec.meta["xyz"][:, 0]) and r2.meta["axes"]["source"] == "option"
    r3 = apply_kind(rec, gravity="included")
    assert r3.meta["kind"] == "specific_force" and r3.meta["kind_source"] == "option"
    r4 = apply_kind(rec, kind="angular_rate", axes="y")
    assert r4.meta["kind"] == "angular_rate" and np.allclose(r4.a_t, rec.meta["xyz"][:, 1])


def test_cli_gravity_free_and_gyro(tmp_path, truth, capsys):
    lin, gyr = tmp_path / "lin.csv", tmp_path / "gyr.csv"
    write_phyphox(lin, truth.t, gravity_free(truth) @ rotation().T)
    write_phyphox(gyr, truth.t, gyro(truth), "angular_rate")
    out = tmp_path / "o.json"
    assert main(["analyze", str(lin), "--radius", str(RADIUS), "--json", str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["kind"] == "linear_acceleration" and d["axes"]["source"] == "principal components"
    assert d["segments"] and d["segments"][0]["damping"]["delta_se_per_s"] is not None
    assert "kind: linear_acceleration" in capsys.readouterr().out
    assert main(["analyze", str(gyr), "--json", str(out), "-q"]) == 0
    d = json.loads(out.read_text())
    assert d["kind"] == "angular_rate" and d["radius_m"] is None
    # --axes override on the command line
    assert main(["analyze", str(gyr), "--axes", "z", "--json", str(out), "-q"]) == 0
    assert json.loads(out.read_text())["axes"]["source"] == "option"


def test_specific_force_phyphox_goes_to_the_paper_pipeline(tmp_path):
    from pendulum_id.sim.simulate import SimulationConfig, simulate
    rec, truth = simulate(SimulationConfig(phi0_deg=-30.0, duration=30.0, rate=100.0,
                                           noise=0.01, seed=3))
    p = tmp_path / "acc.csv"
    xyz = np.column_stack([rec.a_t, rec.a_n, np.zeros(len(rec))]) / 9.80665
    write_phyphox(p, rec.t, xyz, "specific_force", "g")
    r2 = read_recording(p)
    assert r2.meta["kind"] == "specific_force"
    # radial = the mean (gravity) direction; the 2 s held at -30 deg tilt it by about 2 deg
    assert abs(r2.meta["axes"]["radial"][1]) > math.cos(math.radians(3.0))
    out = tmp_path / "o.json"
    assert main(["analyze", str(p), "--radius", "0.42", "--json", str(out), "-q"]) == 0
    d = json.loads(out.read_text())
    assert d["method"] == "improved"
    T = truth.periods()
    assert d["period_s"]["average"] == pytest.approx(np.mean([x["period_s"] for x in T]),
                                                     rel=5e-3)


def test_mbient_csv(tmp_path, truth):
    p = tmp_path / "mm.csv"
    w = np.degrees(gyro(truth))
    with open(p, "w") as fh:
        fh.write("epoch (ms),time (-13:00),elapsed (s),x-axis (deg/s),y-axis (deg/s),"
                 "z-axis (deg/s)\n")
        for t, row in zip(truth.t, w):
            fh.write(f"{1600000000000 + int(t * 1000)},2020-09-13T12:26:40.000,{t:.3f},"
                     f"{row[0]:.4f},{row[1]:.4f},{row[2]:.4f}\n")
    rec = read_recording(p)
    assert rec.meta["format"] == "mbient" and rec.meta["kind"] == "angular_rate"
    d = analyze_freeswing(rec).to_dict()
    T = true_period(truth, d["t_start"], d["t_end"])
    assert d["period_s"]["average"] == pytest.approx(T, rel=2e-3)


def test_plain_csv_with_gravity_removed_option(tmp_path, truth):
    p = tmp_path / "plain.csv"
    a = gravity_free(truth)
    np.savetxt(p, np.column_stack([truth.t, a[:, 0], a[:, 1]]), delimiter=",",
               header="t,a_t,a_n", comments="")
    out = tmp_path / "o.json"
    assert main(["analyze", str(p), "--gravity", "removed", "--radius", str(RADIUS),
                 "--json", str(out), "-q"]) == 0
    d = json.loads(out.read_text())
    assert d["kind"] == "linear_acceleration" and d["kind_source"] == "option"
    assert abs(d["first_amplitude_deg"]) == pytest.approx(true_amplitudes(truth)[0], abs=0.5)


def test_non_uniform_timestamps(tmp_path):
    from pendulum_id.sim.simulate import SimulationConfig, simulate
    _, tr = simulate(SimulationConfig(phi0_deg=20.0, length_eq=0.5, radius=RADIUS,
                                      viscous=0.02, hold=1.0, duration=30.0, rate=100.0,
                                      jitter=0.003, seed=4))
    p = tmp_path / "jit.csv"
    write_phyphox(p, tr.t, gyro(tr), "angular_rate")
    d = analyze_freeswing(read_recording(p)).to_dict()
    assert d["period_s"]["average"] == pytest.approx(true_period(tr, d["t_start"], d["t_end"]),
                                                     rel=2e-3)
