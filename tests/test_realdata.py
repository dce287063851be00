"""The real recordings in ../shared/data/real (read-only third-party data, see SOURCES.md).

Every test skips when the folder is absent. The acceptance of issue 4: periods, first
amplitudes, damping with standard errors, through ``pendulum-id analyze FILE --radius R
--json OUT``.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from conftest import REAL_FILES, run_main

from pendulum_id.cli import main
from pendulum_id.methods.freeswing.analysis import mean_period

REAL = Path(os.environ.get("PENDULUM_ID_REAL_DATA")
            or Path(__file__).resolve().parents[2] / "shared" / "data" / "real")
pytestmark = pytest.mark.skipif(not REAL.is_dir(), reason="no ../shared/data/real")

KIT = "kit_p1_phone_rod/data_raw.csv"
HARINLEE = {5: (1.0200, 6.2), 15: (1.0248, 16.0), 25: (1.0320, 26.0), 45: (1.0472, 42.0),
            60: (1.0685, 58.0)}
GYRO = {"x": ("racquet_gyro/x_axis_2025-03-07_14-40-38/raw_data.csv", 1.434, 17),
        "z": ("racquet_gyro/z_axis_2025-03-07_15-01-01/raw_data.csv", 1.440, 21)}

_cache: dict = {}


def run(rel: str, radius: float | None, tmp_path_factory) -> dict:
    key = (rel, radius)
    if key not in _cache:
        out = tmp_path_factory.mktemp("real") / "out.json"
        argv = ["analyze", str(REAL / rel), "--json", str(out), "-q"]
        if radius is not None:
            argv += ["--radius", str(radius)]
        assert main(argv) == 0
        _cache[key] = json.loads(out.read_text())
    return _cache[key]


def _damping_ok(seg: dict) -> None:
    dm = seg["damping"]
    assert dm["delta_per_s"] < 0 and 0 < dm["delta_se_per_s"] < 0.3 * -dm["delta_per_s"]
    assert dm["tau_se_s"] > 0


def test_kit_p1(tmp_path_factory):
    d = run(KIT, 0.6285, tmp_path_factory)
    assert d["kind"] == "linear_acceleration" and d["format"] == "phyphox"
    assert d["axes"]["tangential_label"].lstrip("-").startswith("x")
    assert d["period_s"]["average"] == pytest.approx(1.5941, rel=0.002)
    assert 200 <= d["damping"]["tau_s"] <= 330
    _damping_ok(d)
    # ax 0.80 m/s^2 at the start: theta about 4.7 deg; 1.6 deg at the end
    assert abs(d["first_amplitude_deg"]) == pytest.approx(4.7, abs=0.5)
    assert abs(d["last_amplitude_deg"]) == pytest.approx(1.6, abs=0.3)
    assert d["t_start"] < 6.0 and d["t_end"] > 300.0


@pytest.mark.parametrize("angle", sorted(HARINLEE))
def test_harinlee(angle, tmp_path_factory):
    T_ref, amp_ref = HARINLEE[angle]
    d = run(f"harinlee_phone_string/l2LongTheta{angle}.csv", 0.2585, tmp_path_factory)
    assert d["kind"] == "linear_acceleration"
    # like with like: the reference window, 2 s to 4 s before the end of the file
    T = mean_period(d["crossings_t"], 2.0, d["record"]["t_last"] - 4.0)
    tol = 0.003 if angle <= 15 else 0.01
    assert T == pytest.approx(T_ref, rel=tol)
    a0 = abs(d["first_amplitude_deg"])
    assert a0 == pytest.approx(amp_ref, abs=max(1.0, 0.05 * amp_ref))
    assert a0 == pytest.approx(angle, abs=max(2.5, 0.06 * angle))       # the file name
    # the period shortens as the amplitude decays (clearly so at large amplitudes)
    if angle >= 25:
        assert d["period_last_s"] < d["period_first_s"]
    _damping_ok(d)


@pytest.mark.parametrize("axis", sorted(GYRO))
def test_racquet_gyro(axis, tmp_path_factory):
    rel, T_ref, runs = GYRO[axis]
    d = run(rel, None, tmp_path_factory)
    assert d["kind"] == "angular_rate" and d["radius_m"] is None
    assert d["axes"]["tangential_label"].lstrip("-").startswith(axis)
    assert d["pauses"], "the phyphox time.csv next to the file gives the run boundaries"
    assert abs(len(d["segments"]) - runs) <= 2
    for s in d["segments"]:
        assert s["period_s"]["average"] == pytest.approx(T_ref, rel=0.01)
        _damping_ok(s)
        assert 5.0 < s["damping"]["tau_s"] < 16.0
        # peak rate 1.2-2.1 rad/s: theta0 about 16-27 deg (energy relation)
        assert 12.0 < s["first_amplitude_deg"] < 30.0


def test_real_file_formats_detected():
    from pendulum_id.io.readers import read_recording
    rec = read_recording(REAL / GYRO["x"][0])
    assert rec.meta["kind"] == "angular_rate" and len(rec.meta["pauses"]) >= 16
    assert math.isclose(rec.sample_rate, 99.8, rel_tol=0.01)


# -- every command on every real file (the routing by kind) --------------------------------------

IDS = [rel.split("/")[0] + ":" + rel.split("/")[-1].split("_")[0].replace(".csv", "")
       for rel, _ in REAL_FILES]


def _radius_args(radius):
    return ["--radius", str(radius)] if radius is not None else []


@pytest.mark.parametrize("rel,radius", REAL_FILES, ids=IDS)
def test_api_and_cli_give_the_same_json(rel, radius, tmp_path_factory):
    import pendulum_id
    d = run(rel, radius, tmp_path_factory)
    res = pendulum_id.analyze(REAL / rel, radius=radius)
    assert json.loads(res.to_json()) == d
    # a Recording read first takes the same route (it raised NoSwingError before)
    rec = pendulum_id.read_recording(REAL / rel)
    assert json.loads(pendulum_id.analyze(rec, radius=radius).to_json()) == d
    # no amplitude of a gravity-free or gyroscope recording near +-90 deg
    amps = [abs(a["angle_deg"]) for a in d["amplitudes"] if a["angle_deg"] is not None]
    assert amps and max(amps) < 75.0
    assert res.method == "freeswing"


@pytest.mark.parametrize("rel,radius", REAL_FILES, ids=IDS)
def test_the_paper_method_refuses_gravity_free_data(rel, radius):
    import pendulum_id
    with pytest.raises(pendulum_id.ParameterError, match="method 'paper' cannot analyse"):
        pendulum_id.analyze(REAL / rel, radius=radius, method="paper")


@pytest.mark.parametrize("rel,radius", REAL_FILES, ids=IDS)
def test_plots_angle_file_report_and_compare_work(rel, radius, tmp_path):
    pytest.importorskip("matplotlib")
    path = str(REAL / rel)
    ang, plots, html = tmp_path / "a.csv", tmp_path / "plots", tmp_path / "r.html"
    rc, _, err = run_main(["analyze", path, *_radius_args(radius), "--angle-out", ang,
                           "--plots", plots, "-q"])
    assert rc == 0, err
    assert sorted(p.name for p in plots.iterdir()) == sorted(
        f"{n}.png" for n in ("fig6_accelerations", "fig7_angle", "fig8_amplitudes",
                             "fig9_prediction_error", "fig10_relative_error", "parameters"))
    lines = ang.read_text().splitlines()
    assert lines[0] == "t,phi_deg,omega_rad_s,epsilon_rad_s2,mode" and len(lines) > 500
    phi = np.array([float(x.split(",")[1]) for x in lines[1:]])
    assert np.isfinite(phi).mean() > 0.99 and np.nanmax(np.abs(phi)) < 75.0
    rc, out, err = run_main(["report", path, *_radius_args(radius), "-o", html, "-q"])
    assert rc == 0, err
    text = html.read_text()
    assert "<img" in text and "freeswing" in text
    rc, out, err = run_main(["compare", path, *_radius_args(radius)])
    assert rc == 0, err
    assert "freeswing" in out.splitlines()[0] and "T average [s]" in out


@pytest.mark.parametrize("rel,radius", REAL_FILES, ids=IDS)
def test_replay_streams_the_course_of_every_real_file(rel, radius):
    pytest.importorskip("starlette")
    from websockets.sync.client import connect

    import pendulum_id
    from pendulum_id.web.app import create_app, running
    from pendulum_id.web.hub import Hub
    from pendulum_id.web.replay import Replay
    rec = pendulum_id.load(REAL / rel)
    config = pendulum_id.AnalysisConfig(sample_rate=rec.sample_rate, radius=radius)
    hub = Hub()
    replay = Replay(rec, config, hub, speed=2000.0)
    with running(create_app(hub, replay)) as url:
        with connect(url.replace("http://", "ws://") + "ws", open_timeout=5) as ws:
            assert json.loads(ws.recv(timeout=5))["event"] == "hello"
            data, done = [], None
            while done is None:
                m = json.loads(ws.recv(timeout=30))
                if m.get("event") == "done":
                    done = m
                elif "event" not in m:
                    data.append(m)
    assert "error" not in done, done
    assert done["method"] == "freeswing" and done["amplitudes"] > 5
    rows = sum(1 + len(m.get("trail", [])) for m in data)
    assert rows == replay.rows_published == len(replay.result.course) > 500
    phi = [m["phi_deg"] for m in data if m["phi_deg"] is not None]
    assert phi and max(abs(p) for p in phi) < 75.0


@pytest.mark.parametrize("rel,radius", REAL_FILES, ids=IDS)
def test_the_angle_course_passes_through_the_measured_amplitudes(rel, radius):
    """The free-swing angle course (from a_t, or the integrated rate) against the amplitudes
    read from the peaks, a separate measurement: at every turning point."""
    import pendulum_id
    res = pendulum_id.analyze(REAL / rel, radius=radius)
    c = res.course
    tp_t = np.array([tp.t for tp in res.turning_points])
    tp_a = np.degrees([tp.angle for tp in res.turning_points])
    inside = (tp_t > c.t[0] + 0.5) & (tp_t < c.t[-1] - 0.5)
    # the course's extreme within 0.1 s of each turning point
    ext = []
    for t0 in tp_t[inside]:
        w = np.abs(c.t - t0) < 0.1
        seg = np.degrees(c.phi[w])
        ext.append(seg[np.argmax(np.abs(seg))])
    ext = np.array(ext)
    assert len(ext) >= 5
    assert np.all(np.sign(ext) == np.sign(tp_a[inside]))
    err = np.abs(ext - tp_a[inside])
    # a knock on the phone (harinlee 60 deg at 15.3 s: a_t 0.6 m/s^2 above its neighbours)
    # moves one sample's angle more than the refined peak's: at most 1 in 20 off
    ok = err <= np.maximum(0.3, 0.03 * np.abs(tp_a[inside]))
    assert ok.mean() >= 0.95, err
    assert np.median(err) < 0.25
