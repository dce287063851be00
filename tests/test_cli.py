"""Tests of the command line (``pendulum_id.cli``) end to end: ``analyze``, ``simulate``,
``demo``, ``--help``, and every bad-input case of docs/design.md §5 (exit status 2, one line on
stderr, no traceback, no output file left behind).

Most tests call :func:`pendulum_id.cli.main` in-process (fast); a few run the real command in
a subprocess (``python -m pendulum_id.cli`` and the installed ``pendulum-id`` script).
Every simulation is seeded.
"""

from __future__ import annotations

import dataclasses
import math
import os
import pathlib
import re
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import run_main, strict_json

from pendulum_id.cli import main
from pendulum_id.sim.simulate import SimulationConfig

RADIUS = "0.42"
SIM_ARGS = ["--duration", "25", "--noise", "0.03", "--seed", "7"]
ANGLE_HEADER = "t,phi_deg,omega_rad_s,epsilon_rad_s2,mode"
ERROR_PREFIX = "pendulum-id: error: "


# ----------------------------------------------------------------------------- helpers





def assert_one_line_error(rc: int, out: str, err: str, *expected: str) -> str:
    """Exit status 2, exactly one line on stderr starting with the prefix, no traceback."""
    assert rc == 2, (rc, out, err)
    assert "Traceback" not in err and "Traceback" not in out
    assert err.endswith("\n") and err.count("\n") == 1, repr(err)
    line = err.rstrip("\n")
    assert line.startswith(ERROR_PREFIX), line
    for e in expected:
        assert e in line, f"{e!r} not in {line!r}"
    return line


def installed_script() -> str:
    """The ``pendulum-id`` script of this interpreter's environment."""
    here = Path(sys.executable).parent / "pendulum-id"
    found = str(here) if here.exists() else shutil.which("pendulum-id")
    if not found:
        pytest.skip("the pendulum-id script is not installed")
    return found


@pytest.fixture
def outdir(tmp_path: Path) -> Path:
    """An empty folder for OUT.json / OUT.csv, so leftovers (also temp files) are visible."""
    d = tmp_path / "out"
    d.mkdir()
    return d


def analyze_error(capsys, outdir: Path, rec, *args, expected=()) -> str:
    """Run ``analyze REC ARGS --json OUT.json --angle-out OUT.csv`` expecting a bad-input
    error: checks the exit status, the single stderr line and that ``outdir`` stays empty."""
    rc = main(["analyze", str(rec), *map(str, args),
               "--json", str(outdir / "OUT.json"), "--angle-out", str(outdir / "OUT.csv")])
    out, err = capsys.readouterr()
    line = assert_one_line_error(rc, out, err, *expected)
    assert sorted(os.listdir(outdir)) == [], "output or temporary files left behind"
    return line


# ----------------------------------------------------------------------------- fixtures

@pytest.fixture(scope="module")
def sim(tmp_path_factory) -> SimpleNamespace:
    """One seeded 25 s simulation written by ``simulate`` (CSV and truth)."""
    d = tmp_path_factory.mktemp("sim")
    rec, truth = d / "rec.csv", d / "truth.json"
    rc, out, err = run_main(["simulate", rec, "--truth", truth, *SIM_ARGS])
    assert rc == 0, err
    return SimpleNamespace(dir=d, rec=rec, truth_path=truth, truth=strict_json(truth),
                           stdout=out, stderr=err)


@pytest.fixture(scope="module")
def analyzed(sim, tmp_path_factory) -> SimpleNamespace:
    """``analyze --method paper`` of the simulation with --radius, --json and --angle-out."""
    d = tmp_path_factory.mktemp("analyzed")
    js, csv = d / "OUT.json", d / "OUT.csv"
    rc, out, err = run_main(["analyze", sim.rec, "--radius", RADIUS, "--method", "paper",
                             "--json", js, "--angle-out", csv])
    assert rc == 0, err
    return SimpleNamespace(dir=d, json_path=js, csv_path=csv, rc=rc, stdout=out, stderr=err,
                           data=strict_json(js))


def true_mean_period(truth: dict) -> float:
    return float(np.mean([p["period_s"] for p in truth["periods"]]))


# ============================================================================= success paths

def test_simulate_writes_csv_and_truth(sim):
    lines = sim.rec.read_text(encoding="utf-8").splitlines()
    assert lines[0] == "t,a_t,a_n"
    data = np.loadtxt(sim.rec, delimiter=",", skiprows=1)
    assert data.shape == (math.floor(25 * 501.476) + 1, 3)
    assert np.all(np.diff(data[:, 0]) > 0)
    assert data[0, 0] == pytest.approx(0.0) and data[-1, 0] == pytest.approx(25.0, abs=0.01)
    # held at -40 deg before release: a_t = g sin(phi0), a_n = g cos(phi0), plus noise
    held = data[data[:, 0] < 1.5]
    assert held[:, 1].mean() == pytest.approx(9.80665 * math.sin(math.radians(-40)), abs=0.02)
    assert held[:, 2].mean() == pytest.approx(9.80665 * math.cos(math.radians(-40)), abs=0.02)
    t = sim.truth
    assert t["release_t"] == pytest.approx(2.0)
    assert t["release_angle_deg"] == pytest.approx(-40.0)
    assert t["stop_t"] is None
    assert len(t["turning_points"]) > 30 and len(t["periods"]) > 30
    assert str(sim.rec) in sim.stdout and "samples" in sim.stdout and sim.stderr == ""
    # no temporary files next to the outputs
    assert sorted(os.listdir(sim.dir)) == ["rec.csv", "truth.json"]


def test_simulate_is_deterministic(tmp_path):
    args = ["--duration", "4", "--noise", "0.05", "--jitter", "1e-4", "--seed", "11", "-q"]
    assert run_main(["simulate", tmp_path / "a.csv", *args])[0] == 0
    assert run_main(["simulate", tmp_path / "b.csv", *args])[0] == 0
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    other = [a if a != "11" else "12" for a in args]
    assert run_main(["simulate", tmp_path / "c.csv", *other])[0] == 0
    assert (tmp_path / "a.csv").read_bytes() != (tmp_path / "c.csv").read_bytes()


def test_analyze_prints_both_tables_with_units(analyzed):
    out = analyzed.stdout
    assert analyzed.rc == 0 and analyzed.stderr == ""
    assert "Table 1" in out and "Table 2" in out
    for unit in ("[s]", "[rad/s]", "[1/s]", "[deg]"):
        assert unit in out
    assert out.index("Table 1") < out.index("Table 2")
    # the average period printed in Table 2 is the one in the JSON
    row = next(line for line in out.splitlines() if line.strip().startswith("T [s]"))
    assert float(row.split()[-1]) == pytest.approx(analyzed.data["period_s"]["average"],
                                                   abs=1e-5)
    assert "Traceback" not in out


def test_analyze_json_has_every_design_key(analyzed):
    d = analyzed.data
    for key in ("sample_rate_hz", "release_t", "stop_t", "static_angle_deg", "amplitudes",
                "period_s", "omega1_rad_s", "delta_per_s", "periods", "predictions",
                "table1", "events"):
        assert key in d, key
    for key in ("period_s", "omega1_rad_s", "delta_per_s"):
        assert set(d[key]) >= {"left", "right", "average"}, key
    assert d["amplitudes"] and all(set(a) >= {"t", "angle_deg"} for a in d["amplitudes"])
    assert d["periods"] and all(set(p) >= {"t", "side", "period_s", "delta_per_s"}
                                for p in d["periods"])
    assert d["predictions"] and all(
        set(p) >= {"t", "predicted_deg", "measured_deg", "error_deg"} for p in d["predictions"])
    assert set(d["table1"]) >= {"t", "last_amplitude_deg", "period_s", "omega1_rad_s",
                                "delta_per_s"}
    assert isinstance(d["events"], list)
    assert sorted(os.listdir(analyzed.dir)) == ["OUT.csv", "OUT.json"]   # no temp files


def test_analyze_json_values_match_truth(analyzed, sim):
    d, truth = analyzed.data, sim.truth
    assert d["sample_rate_hz"] == pytest.approx(501.476, rel=1e-3)
    assert abs(d["release_t"] - truth["release_t"]) < 0.05
    assert abs(d["static_angle_deg"] - truth["release_angle_deg"]) < 0.5
    assert d["stop_t"] is None                                # still swinging at 25 s
    rel = [e for e in d["events"] if e["kind"] == "release"]
    assert len(rel) == 1 and rel[0]["t"] == pytest.approx(d["release_t"])

    # every amplitude is a true turning point: time within 0.05 s, angle within 1 deg
    tp = np.array([(p["t"], p["angle_deg"]) for p in truth["turning_points"]])
    assert len(d["amplitudes"]) >= len(tp) - 3
    for a in d["amplitudes"]:
        i = int(np.argmin(np.abs(tp[:, 0] - a["t"])))
        assert abs(tp[i, 0] - a["t"]) < 0.05, a
        assert abs(tp[i, 1] - a["angle_deg"]) < 1.0, (a, tp[i])
    times = [a["t"] for a in d["amplitudes"]]
    assert times == sorted(times)
    signs = np.sign([a["angle_deg"] for a in d["amplitudes"]])
    assert np.all(signs[1:] == -signs[:-1])                  # alternating sides
    # released at -40 deg (right): the first amplitude is on the left, phi > 0
    assert d["amplitudes"][0]["angle_deg"] > 0

    t_mean = true_mean_period(truth)
    for key in ("left", "right", "average"):
        assert abs(d["period_s"][key] / t_mean - 1) < 0.02, key
        assert abs(d["omega1_rad_s"][key] / (2 * math.pi / t_mean) - 1) < 0.02, key
    d_mean = float(np.mean([p["delta_per_s"] for p in truth["periods"]]))
    assert d_mean < 0
    for key in ("left", "right", "average"):
        assert d["delta_per_s"][key] < 0, key
    assert abs(d["delta_per_s"]["average"] / d_mean - 1) < 0.15

    # one period per same-side pair of amplitudes, t = its first amplitude
    amp_t = {round(a["t"], 9): a["angle_deg"] for a in d["amplitudes"]}
    assert len(d["periods"]) >= len(d["amplitudes"]) - 3
    for p in d["periods"]:
        assert round(p["t"], 9) in amp_t, p
        assert p["side"] == ("left" if amp_t[round(p["t"], 9)] > 0 else "right")
        assert abs(p["period_s"] / t_mean - 1) < 0.02, p
    assert {p["side"] for p in d["periods"]} == {"left", "right"}

    # predictions: the error is the difference of predicted and measured, and small
    assert len(d["predictions"]) >= len(d["amplitudes"]) - 5
    for p in d["predictions"]:
        assert abs(p["error_deg"]) == pytest.approx(abs(p["predicted_deg"] - p["measured_deg"]),
                                                    abs=1e-9)
        assert abs(p["error_deg"]) < 1.5, p
        assert any(abs(p["t"] - a["t"]) < 1e-9 for a in d["amplitudes"])

    t1 = d["table1"]
    assert abs(t1["period_s"] / t_mean - 1) < 0.02
    assert t1["omega1_rad_s"] == pytest.approx(2 * math.pi / t1["period_s"], rel=0.01)
    assert t1["delta_per_s"] < 0
    assert any(abs(t1["t"] - a["t"]) < 1e-9 and
               abs(t1["last_amplitude_deg"] - a["angle_deg"]) < 1e-6 for a in d["amplitudes"])


def test_angle_csv(analyzed, sim):
    text = analyzed.csv_path.read_text(encoding="utf-8")
    assert text.splitlines()[0] == ANGLE_HEADER
    rows = np.loadtxt(analyzed.csv_path, delimiter=",", skiprows=1)
    assert rows.ndim == 2 and rows.shape[1] == 5
    n_samples = math.floor(25 * 501.476) + 1
    assert n_samples // 10 - 2 <= len(rows) <= n_samples // 10 + 2     # decimated by 10
    t, phi, mode = rows[:, 0], rows[:, 1], rows[:, 4]
    assert np.all(np.diff(t) > 0)
    assert np.all(mode == np.round(mode))
    assert set(np.unique(mode).astype(int)) <= {-1, 0, 1, 2, 3}
    # held still before the release: mode -1 at the static angle
    release_t = analyzed.data["release_t"]
    held = mode == -1
    assert held.any() and np.all(t[held] <= release_t + 1e-9)
    assert np.all(np.abs(phi[held] - (-40.0)) < 1.0)
    # predicted course (mode 1) follows the true angle
    samples = sim.truth["samples"]
    true_phi = np.interp(t, samples["t"], samples["phi_deg"])
    m1 = mode == 1
    assert m1.sum() > len(rows) / 2
    err = phi[m1] - true_phi[m1]
    assert np.all(np.isfinite(err))
    assert np.sqrt(np.mean(err**2)) < 1.0 and np.abs(err).max() < 3.0


def test_counts_file_roundtrip(tmp_path):
    """``simulate --counts`` (the installed script) then ``analyze`` on the counts file."""
    rec, truth = tmp_path / "counts.csv", tmp_path / "truth.json"
    proc = subprocess.run([installed_script(), "simulate", str(rec), "--counts",
                           "--truth", str(truth), *SIM_ARGS, "-q"],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == "" and proc.stderr == ""
    assert rec.read_text(encoding="utf-8").splitlines()[0] == "t,x,y"
    counts = np.loadtxt(rec, delimiter=",", skiprows=1)[:, 1:]
    assert np.all(counts == np.round(counts)) and counts.min() >= 0 and counts.max() <= 4095
    js = tmp_path / "c.json"
    rc, out, err = run_main(["analyze", rec, "--radius", RADIUS, "--json", js])
    assert rc == 0, err
    assert "Table 1" in out and "Table 2" in out
    d, t = strict_json(js), strict_json(truth)
    assert abs(d["period_s"]["average"] / true_mean_period(t) - 1) < 0.02
    assert abs(d["release_t"] - t["release_t"]) < 0.05
    assert abs(d["static_angle_deg"] - t["release_angle_deg"]) < 0.5


def test_counts_with_calibration_file(tmp_path):
    rec = tmp_path / "counts.csv"
    assert run_main(["simulate", rec, "--counts", *SIM_ARGS, "-q"])[0] == 0
    cal = tmp_path / "cal.toml"
    cal.write_text("[t]\noffset = 2048\ncounts_per_g = 256.0\n[n]\noffset = 2048\n"
                   "counts_per_g = 256\n", encoding="utf-8")
    js = tmp_path / "c.json"
    rc, _, err = run_main(["analyze", rec, "--radius", RADIUS, "--calibration", cal,
                           "--json", js, "-q"])
    assert rc == 0, err
    assert 1.25 < strict_json(js)["period_s"]["average"] < 1.30


def test_analyze_quiet_prints_nothing(sim, tmp_path):
    rc, out, err = run_main(["analyze", sim.rec, "--radius", RADIUS, "-q",
                             "--json", tmp_path / "o.json"])
    assert (rc, out, err) == (0, "", "")
    assert (tmp_path / "o.json").exists()


def test_demo(capsys):
    assert main(["demo"]) == 0
    out, err = capsys.readouterr()
    assert "Table 1" in out and "Table 2" in out
    assert "[s]" in out and "[rad/s]" in out and "[1/s]" in out
    assert "against the simulator's truth" in out
    assert "Traceback" not in err


@pytest.mark.parametrize("command, options", [
    (None, ["analyze", "simulate", "demo", "--version"]),
    ("analyze", ["REC", "--radius", "--rate", "--method", "--json", "--angle-out",
                 "--calibration", "--columns", "--format", "--tangential-sign",
                 "--decimation", "--quiet"]),
    ("simulate", ["OUT.csv", "--truth", "--counts", "--duration", "--seed", "--noise",
                  "--phi0-deg", "--hold", "--rate", "--quiet"]),
    ("demo", ["--radius", "--method", "--json", "--angle-out", "--quiet"]),
])
def test_help(capsys, command, options):
    with pytest.raises(SystemExit) as exc:
        main(([command] if command else []) + ["--help"])
    assert exc.value.code == 0
    out, err = capsys.readouterr()
    assert out.startswith("usage: pendulum-id")
    for opt in options:
        assert opt in out, opt


def test_version_via_python_m(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "pendulum_id.cli", "--version"],
                          capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert proc.returncode == 0
    assert proc.stdout.startswith("pendulum-id ")


# ============================================================================= bad input

def write(path: Path, content: str | bytes) -> Path:
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8")
    return path


GOOD_ROWS = "0,0.5,9.8\n0.002,0.6,9.7\n0.004,0.7,9.6\n0.006,0.8,9.5\n"

BAD_FILES = [
    # id, content, extra args, expected parts of the message ({f} = the file name)
    ("empty", b"", [], ["{f}: ", "empty"]),
    ("blank-lines", "\n   \n\t\n", [], ["{f}: ", "empty"]),
    ("only-comments", "# nothing\n# here\n", [], ["{f}: ", "header"]),
    ("header-only", "t,a_t,a_n\n", [], ["{f}: ", "no data rows"]),
    ("no-header", "0,0.5,9.8\n0.002,0.6,9.7\n", [], ["{f}:1: ", "header"]),
    ("binary", b"t,a_t,a_n\n0,0.5,9.8\n\x00\x01\x02\xff\n", [], ["{f}:3: ", "binary"]),
    ("not-utf8", b"t,a_t,a_n\n0,0.5,9.8\n0.002,0.6,9.7\n0.004,\xe9\xff,9.6\n", [],
     ["{f}:4: ", "UTF-8"]),
    ("not-utf8-header", b"t [s],a_t [\xb5],a_n\n0,0.5,9.8\n", [], ["{f}:1: ", "UTF-8"]),
    ("malformed-value", "t,a_t,a_n\n0,0.5,9.8\n0.002,0.6,9.7\n0.004,abc,9.6\n", [],
     ["{f}:4: ", "'a_t'", "abc"]),
    ("malformed-after-comment", "# a comment\nt,a_t,a_n\n\n0,0.5,9.8\n0.002,0.6,9.7x\n", [],
     ["{f}:5: ", "'a_n'", "9.7x"]),
    ("missing-value", "t,a_t,a_n\n0,0.5,9.8\n0.002,,9.7\n", [], ["{f}:3: ", "missing"]),
    ("not-finite", "t,a_t,a_n\n0,0.5,9.8\n0.002,inf,9.7\n", [], ["{f}:3: ", "finite"]),
    ("too-few-fields", "t,a_t,a_n\n0,0.5,9.8\n0.002,0.6\n", [], ["{f}:3: ", "fields"]),
    ("too-many-fields", "t,a_t,a_n\n0,0.5,9.8,1\n", [], ["{f}:2: ", "fields"]),
    ("no-tangential-column", "t,foo,a_n\n" + GOOD_ROWS, [], ["{f}: ", "tangential", "foo"]),
    ("no-normal-column", "t,a_t,bar\n" + GOOD_ROWS, [], ["{f}: ", "normal", "bar"]),
    ("columns-option-absent", "t,a_t,a_n\n" + GOOD_ROWS, ["--columns", "t,a_t,zz"],
     ["{f}: ", "'zz'"]),
    ("time-goes-back-often", "t,a_t,a_n\n0,0.5,9.8\n0.002,0.6,9.7\n0.004,0.7,9.6\n"
     "0.001,0.8,9.5\n0.0015,0.8,9.5\n", [], ["{f}:5: ", "time goes back", "2 of 5 rows"]),
    ("no-time-no-rate", "a_t,a_n\n0.5,9.8\n0.6,9.7\n", [], ["{f}", "time column", "--rate"]),
    ("rate-not-positive", "t,a_t,a_n\n" + GOOD_ROWS, ["--rate=0"], ["rate"]),
    ("count-out-of-range", "t,x,y\n0,2048,2304\n0.002,2048,5000\n", ["--format", "counts"],
     ["{f}:3: ", "'y'", "5000"]),
    ("count-not-integer", "t,x,y\n0,2048,2304\n0.002,2048.5,2304\n", ["--format", "counts"],
     ["{f}:3: ", "'x'"]),
]


@pytest.mark.parametrize("content, args, expected",
                         [pytest.param(c, a, e, id=i) for i, c, a, e in BAD_FILES])
def test_bad_file(capsys, tmp_path, outdir, content, args, expected):
    rec = write(tmp_path / "rec.csv", content)
    analyze_error(capsys, outdir, rec, *args, expected=[e.format(f=rec) for e in expected])


def test_missing_file(capsys, tmp_path, outdir):
    rec = tmp_path / "does-not-exist.csv"
    analyze_error(capsys, outdir, rec, expected=[str(rec), "no such file"])


def test_unreadable_directory_as_rec(capsys, tmp_path, outdir):
    rec = tmp_path / "folder.csv"
    rec.mkdir()
    analyze_error(capsys, outdir, rec, expected=[str(rec), "directory"])


def test_unreadable_permission_denied(capsys, tmp_path, outdir, monkeypatch):
    """Running as root, chmod does not block reading: fake the PermissionError."""
    rec = write(tmp_path / "locked.csv", "t,a_t,a_n\n" + GOOD_ROWS)
    real, real_open = pathlib.Path.read_bytes, pathlib.Path.open

    def read_bytes(self):
        if self.name == "locked.csv":
            raise PermissionError(13, "Permission denied", str(self))
        return real(self)

    def open_(self, *args, **kwargs):       # the columnar reader (pyarrow loaded) opens it
        if self.name == "locked.csv":
            raise PermissionError(13, "Permission denied", str(self))
        return real_open(self, *args, **kwargs)
    monkeypatch.setattr(pathlib.Path, "read_bytes", read_bytes)
    monkeypatch.setattr(pathlib.Path, "open", open_)
    analyze_error(capsys, outdir, rec, expected=[str(rec), "permission denied"])


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0,
                    reason="root reads a chmod 000 file anyway")
def test_unreadable_chmod(capsys, tmp_path, outdir):
    rec = write(tmp_path / "locked.csv", "t,a_t,a_n\n" + GOOD_ROWS)
    rec.chmod(0)
    try:
        analyze_error(capsys, outdir, rec, expected=[str(rec), "permission denied"])
    finally:
        rec.chmod(0o644)


def test_malformed_value_deep_in_a_real_recording(capsys, sim, tmp_path, outdir):
    """The fast parser fails, the slow pass must report the right line of a big file."""
    lines = sim.rec.read_text(encoding="utf-8").splitlines(keepends=True)
    t, a_t, a_n = lines[4321].rstrip("\n").split(",")      # file line 4322
    lines[4321] = f"{t},{a_t},{a_n}e\n"
    rec = write(tmp_path / "bad.csv", "".join(lines))
    analyze_error(capsys, outdir, rec, "--radius", RADIUS,
                  expected=[f"{rec}:4322: ", "'a_n'", f"{a_n}e"])


def test_a_row_out_of_time_order_is_dropped_and_counted(sim, tmp_path):
    """Two rows swapped deep in a recording: the one whose stamp goes back is dropped, counted
    in ``cleaning.timing``, and the result is the one of the file without it."""
    lines = sim.rec.read_text(encoding="utf-8").splitlines(keepends=True)
    lines[7000], lines[7001] = lines[7001], lines[7000]    # file lines 7001 and 7002
    rec = write(tmp_path / "swapped.csv", "".join(lines))
    rc, _, err = run_main(["analyze", rec, "--radius", RADIUS, "--method", "paper", "--json",
                           tmp_path / "s.json", "-q"])
    assert rc == 0 and err == ""
    d = strict_json(tmp_path / "s.json")
    assert d["cleaning"]["timing"] == {"repeated_stamps": 0, "out_of_order": 1}
    del lines[7001]                                         # the row that went back
    ref = write(tmp_path / "ref.csv", "".join(lines))
    assert run_main(["analyze", ref, "--radius", RADIUS, "--method", "paper", "--json",
                     tmp_path / "r.json", "-q"])[0] == 0
    r = strict_json(tmp_path / "r.json")
    assert d["amplitudes"] == r["amplitudes"] and d["period_s"] == r["period_s"]


# ----------------------------------------------------------------------------- no swing

def test_no_swing_constant_data(capsys, tmp_path, outdir):
    n = 5000
    t = np.arange(n) / 500.0
    data = np.column_stack([t, np.zeros(n), np.full(n, 9.80665)])
    rec = tmp_path / "still.csv"
    np.savetxt(rec, data, delimiter=",", header="t,a_t,a_n", comments="", fmt="%.6f")
    analyze_error(capsys, outdir, rec, "--radius", RADIUS,
                  expected=[f"{ERROR_PREFIX}no swing found in {rec}: "])


def test_no_swing_held_still_whole_recording(capsys, tmp_path, outdir):
    """Simulated, held at -40 deg for longer than the recording lasts."""
    rec = tmp_path / "held.csv"
    rc, _, err = run_main(["simulate", rec, "--hold", "30", "--duration", "10",
                           "--noise", "0.03", "--seed", "3", "-q"])
    assert rc == 0, err
    analyze_error(capsys, outdir, rec, "--radius", RADIUS,
                  expected=[f"{ERROR_PREFIX}no swing found in {rec}: "])


def test_no_swing_too_short(capsys, tmp_path, outdir):
    """Released, but the recording ends before three turning points."""
    rec = tmp_path / "short.csv"
    rc, _, err = run_main(["simulate", rec, "--hold", "0.5", "--duration", "1.5",
                           "--noise", "0.03", "--seed", "3", "-q"])
    assert rc == 0, err
    analyze_error(capsys, outdir, rec, "--radius", RADIUS,
                  expected=[f"{ERROR_PREFIX}no swing found in {rec}: "])


def test_no_swing_single_row(capsys, tmp_path, outdir):
    rec = write(tmp_path / "one.csv", "t,a_t,a_n\n0,0,9.80665\n")
    line = analyze_error(capsys, outdir, rec, "--rate", "500")
    assert str(rec) in line


# ----------------------------------------------------------------------------- calibration

COUNTS = "t,x,y\n" + "".join(f"{k / 500:.4f},2048,2304\n" for k in range(20))

BAD_CALIBRATIONS = [
    ("toml-syntax", "cal.toml", "[t]\noffset = \n", ["TOML"]),
    ("toml-not-number", "cal.toml", "[t]\noffset = \"abc\"\n", ["t.offset"]),
    ("toml-scale-zero", "cal.toml", "[n]\ncounts_per_g = 0\n", ["n.counts_per_g", "positive"]),
    ("toml-unknown-axis", "cal.toml", "[z]\noffset = 1\n", ["'z'"]),
    ("toml-unknown-field", "cal.toml", "[t]\ngain = 1\n", ["gain"]),
    ("json-syntax", "cal.json", "{\n\"t\": {\"offset\": 2048,}\n}\n", [":2: ", "JSON"]),
    ("json-negative-scale", "cal.json", '{"t": {"counts_per_g": -256}}', ["t.counts_per_g"]),
    ("json-not-a-table", "cal.json", "[1, 2]", ["table"]),
    ("binary", "cal.toml", b"\x00\x01", ["binary"]),
]


@pytest.mark.parametrize("name, content, expected",
                         [pytest.param(n, c, e, id=i) for i, n, c, e in BAD_CALIBRATIONS])
def test_bad_calibration(capsys, tmp_path, outdir, name, content, expected):
    rec = write(tmp_path / "counts.csv", COUNTS)
    cal = write(tmp_path / name, content)
    analyze_error(capsys, outdir, rec, "--calibration", cal, expected=[str(cal), *expected])


def test_missing_calibration_file(capsys, tmp_path, outdir):
    rec = write(tmp_path / "counts.csv", COUNTS)
    cal = tmp_path / "nope.toml"
    analyze_error(capsys, outdir, rec, "--calibration", cal,
                  expected=[str(cal), "no such file"])


def test_calibration_is_a_directory(capsys, tmp_path, outdir):
    rec = write(tmp_path / "counts.csv", COUNTS)
    cal = tmp_path / "cal.toml"
    cal.mkdir()
    analyze_error(capsys, outdir, rec, "--calibration", cal, expected=[str(cal), "directory"])


# ----------------------------------------------------------------------------- output paths

@pytest.mark.parametrize("option", ["--json", "--angle-out"])
def test_output_folder_does_not_exist(capsys, sim, tmp_path, option):
    target = tmp_path / "no" / "such" / "folder" / "OUT.x"
    rc = main(["analyze", str(sim.rec), "--radius", RADIUS, option, str(target)])
    out, err = capsys.readouterr()
    assert_one_line_error(rc, out, err, str(target))
    assert not (tmp_path / "no").exists()


def test_output_path_is_a_directory(capsys, sim, tmp_path):
    target = tmp_path / "taken"
    target.mkdir()
    rc = main(["analyze", str(sim.rec), "--radius", RADIUS, "-q", "--json", str(target)])
    out, err = capsys.readouterr()
    assert_one_line_error(rc, out, err, str(target))
    assert target.is_dir() and os.listdir(target) == []
    assert sorted(os.listdir(tmp_path)) == ["taken"]          # no temp file left


def test_no_output_left_when_the_second_output_fails(capsys, sim, tmp_path, outdir):
    bad = tmp_path / "missing-folder" / "OUT.csv"
    rc = main(["analyze", str(sim.rec), "--radius", RADIUS,
               "--json", str(outdir / "OUT.json"), "--angle-out", str(bad)])
    out, err = capsys.readouterr()
    assert_one_line_error(rc, out, err, str(bad))
    assert sorted(os.listdir(outdir)) == []


def test_simulate_output_folder_does_not_exist(capsys, tmp_path):
    target = tmp_path / "nowhere" / "rec.csv"
    rc = main(["simulate", str(target), "--duration", "1", "--seed", "1", "-q"])
    out, err = capsys.readouterr()
    assert_one_line_error(rc, out, err, str(target))
    assert os.listdir(tmp_path) == []


def test_simulate_truth_folder_does_not_exist(capsys, tmp_path):
    target = tmp_path / "nowhere" / "truth.json"
    rc = main(["simulate", str(tmp_path / "rec.csv"), "--truth", str(target),
               "--duration", "1", "--seed", "1", "-q"])
    out, err = capsys.readouterr()
    assert_one_line_error(rc, out, err, str(target))
    assert not any(n.endswith(".tmp") for n in os.listdir(tmp_path))


def test_simulate_no_output_left_when_the_truth_fails(capsys, tmp_path):
    target = tmp_path / "nowhere" / "truth.json"
    rc = main(["simulate", str(tmp_path / "rec.csv"), "--truth", str(target),
               "--duration", "1", "--seed", "1", "-q"])
    capsys.readouterr()
    assert rc == 2
    assert os.listdir(tmp_path) == []


def test_outputs_get_the_usual_permissions(tmp_path):
    umask = os.umask(0)
    os.umask(umask)
    rec = tmp_path / "rec.csv"
    assert run_main(["simulate", rec, "--duration", "1", "--seed", "1", "-q"])[0] == 0
    assert rec.stat().st_mode & 0o777 == 0o666 & ~umask


def test_simulate_bad_parameter(capsys, tmp_path):
    rc = main(["simulate", str(tmp_path / "rec.csv"), "--duration=-1", "-q"])
    out, err = capsys.readouterr()
    assert_one_line_error(rc, out, err, "duration")
    assert os.listdir(tmp_path) == []


# ----------------------------------------------------------------------------- real processes

def test_subprocess_python_m_missing_file(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    proc = subprocess.run([sys.executable, "-m", "pendulum_id.cli", "analyze", "gone.csv",
                           "--json", "out/OUT.json", "--angle-out", "out/OUT.csv"],
                          capture_output=True, text=True, timeout=60, cwd=tmp_path)
    line = assert_one_line_error(proc.returncode, proc.stdout, proc.stderr, "gone.csv")
    assert line == f"{ERROR_PREFIX}gone.csv: no such file"
    assert os.listdir(out) == []


def test_subprocess_installed_script_malformed_value(tmp_path):
    write(tmp_path / "rec.csv", "t,a_t,a_n\n0,0.5,9.8\n0.002,0.6,9.7\n0.004,1..2,9.6\n")
    out = tmp_path / "out"
    out.mkdir()
    proc = subprocess.run([installed_script(), "analyze", "rec.csv", "--radius", RADIUS,
                           "--json", "out/OUT.json", "--angle-out", "out/OUT.csv"],
                          capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert_one_line_error(proc.returncode, proc.stdout, proc.stderr, "rec.csv:4: ", "1..2")
    assert os.listdir(out) == []


def test_subprocess_no_swing(tmp_path):
    n = 3000
    data = np.column_stack([np.arange(n) / 500.0, np.full(n, 0.01), np.full(n, 9.8)])
    np.savetxt(tmp_path / "flat.csv", data, delimiter=",", header="t,a_t,a_n", comments="",
               fmt="%.6f")
    proc = subprocess.run([sys.executable, "-m", "pendulum_id.cli", "analyze", "flat.csv",
                           "--radius", RADIUS, "--json", "OUT.json", "--angle-out", "OUT.csv"],
                          capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert_one_line_error(proc.returncode, proc.stdout, proc.stderr,
                          f"{ERROR_PREFIX}no swing found in flat.csv: ")
    assert sorted(os.listdir(tmp_path)) == ["flat.csv"]


def test_a_reader_that_goes_away_ends_the_command_quietly(tmp_path):
    """``pendulum-id ... | head -1``: once stdout's reader has gone the command stops with
    128 + SIGPIPE and nothing on stderr (no BrokenPipeError traceback)."""
    rec = tmp_path / "rec.csv"
    assert main(["simulate", str(rec), "--duration", "8", "--rate", "200", "-q"]) == 0
    read_end, write_end = os.pipe()
    os.close(read_end)                      # the reader is gone before the tables come
    try:
        proc = subprocess.run([sys.executable, "-m", "pendulum_id.cli", "analyze", str(rec),
                               "--method", "paper"], stdout=write_end,
                              stderr=subprocess.PIPE, text=True, timeout=60, cwd=tmp_path)
    finally:
        os.close(write_end)
    assert proc.returncode == 141, proc.stderr
    assert proc.stderr == ""


def test_subprocess_usage_error_is_not_a_traceback(tmp_path):
    """argparse errors: exit status 2 and a usage message, no traceback."""
    proc = subprocess.run([sys.executable, "-m", "pendulum_id.cli", "analyze"],
                          capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "usage:" in proc.stderr


@pytest.mark.parametrize("command", ["simulate", "emulate"])
def test_every_simulation_option_says_what_it_is(capsys, command):
    """Each option's help gives its meaning (and unit), not only its default (issue 16)."""
    with pytest.raises(SystemExit):
        main([command, "--help"])
    out = " ".join(capsys.readouterr().out.split())
    for f in dataclasses.fields(SimulationConfig):
        flag = "--" + f.name.replace("_", "-")
        m = re.search(re.escape(flag) + r"(?: X)? (.*?)\(default: ", out)
        assert m and len(m.group(1).strip()) > 8, flag
    assert "Release angle (deg)" in out and "Air drag (1/rad)" in out


def test_compare_reads_at_a_glance(tmp_path):
    """No stop in the truth and none found reads 'none', not a 0.000 error; counts and
    shares say what they count; --method is refused (issue 16)."""
    rec, truth = tmp_path / "r.csv", tmp_path / "t.json"
    assert run_main(["simulate", rec, "--truth", truth, "--duration", "30", "--noise", "0.03",
                     "-q"])[0] == 0
    rc, out, err = run_main(["compare", rec, "--radius", RADIUS, "--truth", truth])
    assert rc == 0, err
    rows = {line[:34].strip(): line[34:].split() for line in out.splitlines()[1:]}
    assert rows["stop time error [s]"] == ["none", "none", "(no", "stop)"]
    n_true = len(strict_json(truth)["turning_points"])
    assert rows["amplitudes found (all sizes)"][-1] == str(n_true)
    assert rows["share of amplitudes >= 5 deg found"] == ["1.000", "1.000"]
    assert int(rows["amplitudes >= 5 deg found"][1]) == int(rows["amplitudes >= 5 deg found"][2])
    rc, out, err = run_main(["compare", rec, "--radius", RADIUS, "--method", "paper"])
    assert rc == 2 and "--method paper: compare runs every method" in err


def test_analyze_reads_a_long_plain_file_block_by_block_with_the_same_outputs(tmp_path,
                                                                               monkeypatch):
    """A plain file of api.STREAM_MIN_BYTES and more is analysed block by block
    (Method.run_blocks): the JSON and the angle file are those of the whole read, byte for
    byte; with --plots it is read whole."""
    pytest.importorskip("pyarrow")
    from pendulum_id import api
    from pendulum_id.methods.base import Method
    rec_path = tmp_path / "rec.csv"
    assert run_main(["simulate", rec_path, "--duration", "30", "--seed", "4", "-q"])[0] == 0
    calls = []
    real = Method.run_blocks
    monkeypatch.setattr(Method, "run_blocks",
                        lambda self, *a, **k: calls.append(1) or real(self, *a, **k))
    outs = {}
    for label, threshold in (("whole", 1 << 40), ("blocks", 0)):
        monkeypatch.setattr(api, "STREAM_MIN_BYTES", threshold)
        js, ang = tmp_path / f"{label}.json", tmp_path / f"{label}.csv"
        rc, out, err = run_main(["analyze", rec_path, "--radius", "0.42", "--json", js,
                                 "--angle-out", ang, "-q"])
        assert rc == 0, err
        outs[label] = (js.read_bytes(), ang.read_bytes())
        assert len(calls) == (label == "blocks")
    assert outs["blocks"] == outs["whole"]
    assert outs["whole"][1].count(b"\n") == rec_path.read_bytes().count(b"\n")  # each row
    rc, _, err = run_main(["analyze", rec_path, "--radius", "0.42", "--method", "paper",
                           "--plots", tmp_path / "plots", "-q"])
    assert rc == 0, err
    assert len(calls) == 1                                   # --plots: read whole


def test_a_command_builds_its_own_parsers_only():
    """``analyze`` imports neither the live link nor the web view (their modules cost 0.07 s
    of every command); without a command named, every command is there."""
    import subprocess

    code = ("import sys; from pendulum_id.cli import build_parser; "
            "p = build_parser('analyze'); p.parse_args(['analyze', 'x.csv']); "
            "print(sorted({m.split('.')[1] for m in sys.modules "
            "if m.startswith('pendulum_id.') and m.count('.') >= 1}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert "'live'" not in out and "'web'" not in out
    from pendulum_id.cli import build_parser
    choices = build_parser()._subparsers._group_actions[0].choices
    assert {"analyze", "simulate", "compare", "demo", "report", "replay", "live", "emulate",
            "batch"} <= set(choices)
