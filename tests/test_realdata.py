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

import pytest

from pendulum_id.cli import main
from pendulum_id.freeswing import mean_period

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
    from pendulum_id.readers import read_recording
    rec = read_recording(REAL / GYRO["x"][0])
    assert rec.meta["kind"] == "angular_rate" and len(rec.meta["pauses"]) >= 16
    assert math.isclose(rec.sample_rate, 99.8, rel_tol=0.01)


def test_angle_file_not_offered_for_gravity_free_data_yet(tmp_path, capsys):
    """A gravity-free recording with --angle-out: a clear error, exit 2, nothing written."""
    from pendulum_id.cli import main
    path = REAL / "kit_p1_phone_rod" / "data_raw.csv"
    if not path.exists():
        pytest.skip("real data folder absent")
    out = tmp_path / "a.csv"
    assert main(["analyze", str(path), "--radius", "0.6285", "--angle-out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--angle-out is not available yet for linear_acceleration" in err[0]
    assert not out.exists()
