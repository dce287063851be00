"""Files as loggers write them, and files no logger should write: through the CLI, every one
gives exit 0 with a valid result, or exit 2 with one short line on stderr and no output file.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import run_main, strict_json

from pendulum_id.sim.simulate import SimulationConfig, simulate

RADIUS = "0.42"


@pytest.fixture(scope="module")
def swing():
    return simulate(SimulationConfig(rate=1000.0, duration=30.0, seed=4, noise=0.03))


def write_csv(path, t, a_t, a_n, head="t,a_t,a_n", newline="\n"):
    rows = [head] + [f"{a:.6f},{b:.6f},{c:.6f}" for a, b, c in zip(t, a_t, a_n)]
    path.write_bytes((newline.join(rows) + newline).encode())
    return path


def analyze_ok(tmp_path, *argv, name="out"):
    out = tmp_path / f"{name}.json"
    rc, _, err = run_main(["analyze", *argv, "--json", out, "-q"])
    assert rc == 0, err
    assert err == ""
    return strict_json(out)


def analyze_fails(tmp_path, *argv, expect=()):
    out = tmp_path / "never.json"
    rc, stdout, err = run_main(["analyze", *argv, "--json", out, "-q"])
    assert rc == 2 and stdout == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and len(lines[0]) <= 320 and "Traceback" not in err, err[:500]
    for e in expect:
        assert e in lines[0], lines[0]
    assert not out.exists()
    return lines[0]


def amplitudes(d):
    return np.array([a["angle_deg"] for a in d["amplitudes"]])


@pytest.fixture(scope="module")
def exact(swing, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("exact")
    rec = swing[0]
    path = write_csv(tmp / "exact.csv", rec.t, rec.a_t, rec.a_n)
    return path, {m: analyze_ok(tmp, path, "--radius", RADIUS, "--method", m, name=m)
                  for m in ("paper", "improved")}


@pytest.mark.parametrize("method", ["paper", "improved"])
def test_repeated_stamps_give_the_result_of_exact_stamps(swing, exact, tmp_path, method):
    """A logger stamping at 2 ms resolution at 1 kHz: every stamp twice."""
    rec = swing[0]
    path = write_csv(tmp_path / "rep.csv", np.floor(rec.t / 0.002) * 0.002, rec.a_t, rec.a_n)
    d = analyze_ok(tmp_path, path, "--radius", RADIUS, "--method", method)
    ref = exact[1][method]
    assert d["cleaning"]["timing"]["repeated_stamps"] == len(rec) // 2
    a, b = amplitudes(d), amplitudes(ref)
    assert len(a) == len(b)
    np.testing.assert_allclose(a, b, atol=0.05)        # the noise: 0.03 m/s^2
    assert d["period_s"]["average"] == pytest.approx(ref["period_s"]["average"], rel=2e-4)


def test_cr_and_crlf_line_endings_read_as_newlines(swing, exact, tmp_path):
    rec = swing[0]
    for nl in ("\r", "\r\n"):
        path = write_csv(tmp_path / "cr.csv", rec.t, rec.a_t, rec.a_n, newline=nl)
        d = analyze_ok(tmp_path, path, "--radius", RADIUS, "--method", "paper")
        ref = dict(exact[1]["paper"])
        assert d["amplitudes"] == ref["amplitudes"]


def test_a_clock_jump_is_a_gap_not_a_blow_up(swing, exact, tmp_path):
    """The last row 1e9 s on: the work follows the samples, not the time they span."""
    rec = swing[0]
    path = write_csv(tmp_path / "jump.csv", np.append(rec.t, 1e9), np.append(rec.a_t, 0.0),
                     np.append(rec.a_n, 9.8))
    for method in ("paper", "improved"):
        d = analyze_ok(tmp_path, path, "--radius", RADIUS, "--method", method, name=method)
        assert d["cleaning"]["gaps"]["count"] == 1
        assert d["cleaning"]["gaps"]["total_s"] == pytest.approx(1e9 - rec.t[-1], rel=1e-6)
        a, b = amplitudes(d), amplitudes(exact[1][method])
        assert len(b) <= len(a) <= len(b) + 1          # at most the last one, now in the data
        np.testing.assert_allclose(a[:len(b)], b, atol=0.01)
        assert max(x["t"] for x in d["amplitudes"]) < rec.t[-1]


@pytest.mark.parametrize("method", ["paper", "improved"])
def test_an_inverted_normal_axis_is_turned_over_with_a_note(swing, exact, tmp_path, method):
    rec = swing[0]
    path = write_csv(tmp_path / "inv.csv", rec.t, rec.a_t, -rec.a_n)
    d = analyze_ok(tmp_path, path, "--radius", RADIUS, "--method", method)
    assert d["amplitudes"] == exact[1][method]["amplitudes"]
    assert any("normal axis reads" in w and "inverted" in w for w in d["warnings"])


def test_axes_with_a_sign_that_inverts_the_normal_axis(swing, tmp_path):
    rec = swing[0]
    path = tmp_path / "phy.csv"
    rows = ['"Time (s)","Acceleration x (m/s^2)","Acceleration y (m/s^2)",'
            '"Acceleration z (m/s^2)"']
    rows += [f"{a:.6f},{b:.6f},{c:.6f},0.01" for a, b, c in zip(rec.t, rec.a_t, rec.a_n)]
    path.write_text("\n".join(rows) + "\n")
    plain = analyze_ok(tmp_path, path, "--radius", RADIUS, "--method", "paper", "--axes", "x,y",
                       name="a")
    signed = analyze_ok(tmp_path, path, "--radius", RADIUS, "--method", "paper", "--axes",
                        "x,-y", name="b")
    assert signed["amplitudes"] == plain["amplitudes"]
    assert any("inverted" in w for w in signed["warnings"])


def test_part_of_a_recording(exact, tmp_path):
    path, ref = exact
    d = analyze_ok(tmp_path, path, "--radius", RADIUS, "--method", "paper", "--t-start", "10",
                   "--t-end", "20")
    assert d["t_start"] >= 10.0 and d["t_end"] <= 20.0
    assert all(10.0 <= a["t"] <= 20.0 for a in d["amplitudes"]) and len(d["amplitudes"]) > 10
    analyze_fails(tmp_path, path, "--radius", RADIUS, "--t-start", "100",
                  expect=["fewer than 2 samples between 100 and inf s", "spans 0 to 30 s"])
    analyze_fails(tmp_path, path, "--radius", RADIUS, "--t-start", "20", "--t-end", "10",
                  expect=["t_end (10 s) must come after t_start (20 s)"])


# -- what no logger should write: one short line, exit 2 -----------------------------------------

def _phyphox(path, rows):
    head = ('"Time (s)","Acceleration x (m/s^2)","Acceleration y (m/s^2)",'
            '"Acceleration z (m/s^2)"')
    path.write_text("\n".join([head] + rows) + "\n")
    return path


def test_hostile_inputs(swing, tmp_path):
    rec = swing[0]
    good = [f"{a:.6f},{b:.6f},{c:.6f},0.01" for a, b, c in zip(rec.t, rec.a_t, rec.a_n)]
    bad = list(good)
    bad[50] = "0.05,1e300,1e300,1e300"
    analyze_fails(tmp_path, _phyphox(tmp_path / "huge.csv", bad), "--radius", RADIUS,
                  expect=["huge.csv:52: field 'x': 1e+300 is beyond any sensor's range"])
    mb = tmp_path / "mbient.csv"
    mb.write_text("epoc (ms),timestamp (+0100),elapsed (s),x-axis (g),y-axis (g)\n"
                  + "".join(f"{1600000000000 + k},x,{k / 100:.2f},0.1,0.99\n" for k in range(50)))
    analyze_fails(tmp_path, mb, "--radius", RADIUS, expect=["mbient.csv: no tangential column"])
    plain = write_csv(tmp_path / "plain.csv", rec.t[:5000], rec.a_t[:5000], rec.a_n[:5000])
    analyze_fails(tmp_path, plain, "--radius", RADIUS, "--rate", "1e-300",
                  expect=["rate must be between 0.1 and 1e+06 Hz, got 1e-300"])
    long = tmp_path / "long.csv"
    long.write_text("t,a_t,a_n\n0," + "1" * 10_000_000 + "x,9.8\n")
    analyze_fails(tmp_path, long, "--radius", RADIUS, expect=["long.csv:2: field 'a_t'"])
    analyze_fails(tmp_path, plain, "--radius", RADIUS, "--columns", "t," + "q" * 100_000 + ",a_n",
                  expect=["plain.csv: no column"])


@pytest.mark.parametrize("name,text,expect", [
    ("deep.toml", "a = " + "[" * 3000 + "]" * 3000 + "\n", "nested too deeply"),
    ("deep.json", "[" * 5000 + "]" * 5000, "nested too deeply"),
    ("bigint.json", '{"t": {"offset": ' + "9" * 5000 + ', "counts_per_g": 256}}',
     "invalid JSON"),
    ("bigint.toml", "[t]\noffset = " + "9" * 400 + "\ncounts_per_g = 256\n",
     "t.offset must be at most 1e+06 in size"),
    ("tiny.toml", "[t]\noffset = 2048\ncounts_per_g = 1e-308\n",
     "t.counts_per_g must be at least 1 count per g, got 1e-308"),
])
def test_hostile_calibrations(swing, tmp_path, name, text, expect):
    rec = swing[0]
    counts = tmp_path / "counts.csv"
    counts.write_text("t,x,y\n" + "".join(
        f"{a:.6f},{int(round(2048 + b / 9.80665 * 256))},{int(round(2048 + c / 9.80665 * 256))}\n"
        for a, b, c in zip(rec.t[:3000], rec.a_t, rec.a_n)))
    cal = tmp_path / name
    cal.write_text(text)
    analyze_fails(tmp_path, counts, "--radius", RADIUS, "--calibration", cal,
                  expect=[f"{name}: ", expect])


# -- phyphox exports as phyphox writes them: zip, folder, decimal comma, pauses ------------------

def _phyphox_export(folder, comma: bool):
    """A gyroscope export (generated: tests/synth_phone.py) with two runs and a pause."""
    from synth_phone import gyro, motion, write_phyphox
    tr = motion(phi0_deg=25.0, duration=40.0, viscous=0.03, seed=3)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "meta").mkdir(exist_ok=True)
    data = folder / "Raw Data.csv"
    write_phyphox(data, tr.t, gyro(tr), kind="angular_rate")
    time_csv = ('"event","experiment time","system time","system time text"\n'
                '"START",0.000000000E0,1.7E9,"x"\n"PAUSE",2.000000000E1,1.7E9,"x"\n'
                '"START",2.000000000E1,1.7E9,"x"\n"PAUSE",4.000000000E1,1.7E9,"x"\n')
    (folder / "meta" / "time.csv").write_text(time_csv)
    (folder / "meta" / "device.csv").write_text('"property","value"\n"version","1.1.16"\n')
    if comma:                       # phyphox's "CSV (semicolon, decimal comma)"
        for f in (data, folder / "meta" / "time.csv"):
            lines = f.read_text().splitlines()
            f.write_text("\n".join(
                ";".join(c if c.startswith('"') else c.replace(".", ",") for c in ln.split(","))
                for ln in lines) + "\n")
    return folder


@pytest.mark.parametrize("comma", [False, True], ids=["point", "comma"])
def test_phyphox_zip_folder_and_file_read_alike(tmp_path, comma):
    import zipfile
    folder = _phyphox_export(tmp_path / "export", comma)
    archive = tmp_path / "export.zip"
    with zipfile.ZipFile(archive, "w") as zf:
        for p in folder.rglob("*.csv"):
            zf.write(p, str(p.relative_to(folder)))
    ref = analyze_ok(tmp_path, folder / "Raw Data.csv", name="file")
    assert ref["pauses"] == [20.0, 40.0]
    for src in (folder, archive):
        d = analyze_ok(tmp_path, src, name="x")
        assert d["source"].endswith("Raw Data.csv")
        assert d["pauses"] == [20.0, 40.0]
        assert d["amplitudes"] == ref["amplitudes"] and d["period_s"] == ref["period_s"]
    if comma:                       # the same numbers as the decimal-point export
        point = _phyphox_export(tmp_path / "point", False)
        p = analyze_ok(tmp_path, point / "Raw Data.csv", name="p")
        assert p["amplitudes"] == ref["amplitudes"]


def test_exports_without_measurements_are_named(tmp_path):
    (tmp_path / "empty").mkdir()
    analyze_fails(tmp_path, tmp_path / "empty",
                  expect=["empty: a folder with no phyphox or MetaMotion CSV in it"])
    bad = tmp_path / "bad.zip"
    bad.write_bytes(b"PK\x03\x04garbage")
    analyze_fails(tmp_path, bad, expect=["bad.zip: not a readable zip archive"])


# -- a MetaMotion export: with gravity or without, the data tell ---------------------------------

def _metamotion(path, truth, xyz_si):
    """The MetaMotion (mbient) CSV layout, in g, generated from the simulator's truth."""
    rows = ["epoc (ms),timestamp (+0100),elapsed (s),x-axis (g),y-axis (g),z-axis (g)"]
    for t, (x, y, z) in zip(truth.t, xyz_si / 9.80665):
        rows.append(f"{1600000000000 + int(round(t * 1000))},2020-09-13T12:26:40.000,"
                    f"{t:.3f},{x:.5f},{y:.5f},{z:.5f}")
    path.write_text("\n".join(rows) + "\n")
    return path


def test_a_gravity_free_metamotion_export_is_read_as_such(tmp_path):
    from synth_phone import RADIUS as R
    from synth_phone import gravity_free, motion, true_amplitudes, true_period
    tr = motion(phi0_deg=30.0, duration=40.0, viscous=0.02, seed=6)
    path = _metamotion(tmp_path / "mm.csv", tr, gravity_free(tr, noise=0.02))
    d = analyze_ok(tmp_path, path, "--radius", str(R))
    assert (d["kind"], d["kind_source"], d["format"]) == ("linear_acceleration", "data", "mbient")
    assert d["warnings"] == [] or all("period" not in w for w in d["warnings"])
    T = true_period(tr, tr.release_t + 2, tr.t[-1] - 2)
    assert d["period_s"]["average"] == pytest.approx(T, rel=0.003)
    first = abs(d["first_amplitude_deg"])
    assert first == pytest.approx(true_amplitudes(tr)[0], abs=1.0)
    # the swing is analysed from its start: the segment begins within a period of the release
    assert d["segment"]["t_start"] < tr.release_t + 1.5 * T
    rc, _, err = run_main(["analyze", path, "--radius", str(R), "--method", "paper", "-q"])
    assert rc == 2 and "method 'paper' cannot analyse linear_acceleration data" in err


def test_an_absurd_result_is_flagged(tmp_path):
    """Gravity-free data forced through the paper's method as specific force: arccos(a_n/g)
    reads every amplitude near 90 deg; the result says the data hold no gravity."""
    from synth_phone import RADIUS as R
    from synth_phone import gravity_free, motion
    tr = motion(phi0_deg=30.0, duration=40.0, viscous=0.02, seed=6)
    path = _metamotion(tmp_path / "mm.csv", tr, gravity_free(tr, noise=0.02))
    d = analyze_ok(tmp_path, path, "--radius", str(R), "--gravity", "included", "--method",
                   "paper")
    assert max(abs(a["angle_deg"]) for a in d["amplitudes"]) > 85.0
    assert any("far below g: the data hold no gravity" in w for w in d["warnings"])
    # and the same file read as what it is has no such warning
    ok = analyze_ok(tmp_path, path, "--radius", str(R), name="ok")
    assert not any("gravity" in w or "dominant period" in w for w in ok["warnings"])


def test_degenerate_phone_files_give_one_line_and_nothing_else(swing, tmp_path):
    """All-zero and constant columns (numpy's RuntimeWarnings used to precede the line)."""
    rec = swing[0]
    zero = _phyphox(tmp_path / "zero.csv", [f"{t:.4f},0,0,0" for t in rec.t[:3000]])
    analyze_fails(tmp_path, zero, "--radius", RADIUS, expect=["no swing found in"])
    const = _phyphox(tmp_path / "const.csv", [f"{t:.4f},1.5,9.7,0.2" for t in rec.t[:3000]])
    analyze_fails(tmp_path, const, "--radius", RADIUS, expect=["no swing found in"])
    good = [f"{a:.6f},{b:.6f},{c:.6f},0.01" for a, b, c in zip(rec.t, rec.a_t, rec.a_n)]
    d = analyze_ok(tmp_path, _phyphox(tmp_path / "ok.csv", good), "--radius", RADIUS,
                   "--axes=-x", "--method", "paper")
    assert len(d["amplitudes"]) > 20


def test_units_in_the_header_through_the_cli(swing, exact, tmp_path):
    """g and ms in the header: the numbers converted, the result that of SI columns."""
    rec = swing[0]
    g = 9.80665
    path = write_csv(tmp_path / "units.csv", rec.t * 1000.0, rec.a_t / g, rec.a_n / g,
                     head="time [ms],a_t [g],a_n [g]")
    d = analyze_ok(tmp_path, path, "--radius", RADIUS, "--method", "paper")
    np.testing.assert_allclose(amplitudes(d), amplitudes(exact[1]["paper"]), atol=1e-3)
    bad = write_csv(tmp_path / "bad.csv", rec.t, rec.a_t, rec.a_n, head="t [fortnight],a_t,a_n")
    analyze_fails(tmp_path, bad, "--radius", RADIUS,
                  expect=["column 't [fortnight]': unit 'fortnight' not understood for a time"])
