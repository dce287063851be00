"""Tests of pendulum_id.io.readers: formats, delimiters, columns, counts, calibration, errors."""

from __future__ import annotations

import contextlib
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from pendulum_id.core.errors import InputError, ParameterError
from pendulum_id.core.physics import STANDARD_GRAVITY as G
from pendulum_id.core.recording import Recording, StepMedian, median_step
from pendulum_id.io import readers
from pendulum_id.io.readers import (
    FORMATS,
    default_calibration,
    load_calibration,
    read_recording,
)

T = [0.0, 0.002, 0.004, 0.006]
AT = [0.5, -1.25, 2.0, 3.5]
AN = [9.8, 9.9, 10.0, 9.75]


@pytest.fixture(autouse=True, params=["columnar", "careful"])
def _in_tmp(request, tmp_path, monkeypatch):
    """Run in tmp_path so files are named as a user would type them ('rec.csv'); every test
    with the columnar reader (when pyarrow is installed) and with the careful reader alone."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(readers, "USE_COLUMNAR", request.param == "columnar")
    monkeypatch.setattr(readers, "COLUMNAR_MIN_BYTES", 0)     # small files too


@contextlib.contextmanager
def columnar(on: bool):
    """The columnar reader on or off within the block."""
    old, readers.USE_COLUMNAR = readers.USE_COLUMNAR, on
    try:
        yield
    finally:
        readers.USE_COLUMNAR = old


def write(text: str | bytes, name: str = "rec.csv") -> str:
    p = Path(name)
    if isinstance(text, bytes):
        p.write_bytes(text)
    else:
        p.write_text(text, encoding="utf-8")
    return name


def table(header: str, sep: str = ",", rows=None) -> str:
    rows = rows if rows is not None else zip(T, AT, AN)
    return header + "\n" + "".join(sep.join(str(v) for v in r) + "\n" for r in rows)


def assert_default(rec, *, delimiter=","):
    np.testing.assert_array_equal(rec.t, T)
    np.testing.assert_array_equal(rec.a_t, AT)
    np.testing.assert_array_equal(rec.a_n, AN)
    assert rec.sample_rate == pytest.approx(500.0)
    assert rec.meta["format"] == "text"
    assert rec.meta["delimiter"] == delimiter
    assert rec.meta["source"] == "rec.csv"
    assert rec.meta["calibration"] is None


def raises(match: str):
    """pytest.raises(InputError) on a message matched from its start."""
    return pytest.raises(InputError, match="^" + match)


# ----------------------------------------------------------------------------- delimiters

@pytest.mark.parametrize("sep, delimiter", [(",", ","), (";", ";"), ("\t", "\t"),
                                            (" ", " "), ("   ", " "), (", ", ",")])
def test_delimiters(sep, delimiter):
    header = sep.join(["t", "a_t", "a_n"])
    rec = read_recording(write(table(header, sep)))
    assert_default(rec, delimiter=delimiter)


def test_semicolon_with_decimal_comma():
    text = "t;a_t;a_n\n" + "".join(f"{t};{a};{n}\n".replace(".", ",") for t, a, n in zip(T, AT, AN))
    assert_default(read_recording(write(text)), delimiter=";")


def test_crlf_bom_comments_and_blank_lines():
    text = table("t,a_t,a_n").replace("\n", "\r\n")
    lines = text.split("\r\n")
    text = "\r\n".join(["# logged by sensor 1", "", lines[0], "# calibrated", lines[1], "",
                        "   ", lines[2], "#x", lines[3], lines[4], "", ""])
    rec = read_recording(write("\ufeff" + text))
    assert_default(rec)


def test_comment_lines_keep_line_numbers():
    text = "# a\n# b\nt,a_t,a_n\n0,1,9.8\n# c\n\n0.002,zz,9.8\n"
    with raises(r"rec\.csv:7: field 'a_t': could not convert 'zz' to a number$"):
        read_recording(write(text))


# ----------------------------------------------------------------------------- columns

@pytest.mark.parametrize("header", [
    "time,at,an",
    "T (s),A_T [m/s^2],A_N [m/s^2]",
    '"t","a_t","a_n"',
    "'t (s)', 'a_t (m/s^2)', 'a_n (m/s^2)'",
    "t,ax,ay",
    "Time [s];x [m/s2];y [m/s2]",
    "t (s)  a_t (m / s^2)  a_n [m / s^2]",
])
def test_column_aliases_and_units(header):
    sep = ";" if ";" in header else "," if "," in header else " "
    rec = read_recording(write(table(header, sep)))
    np.testing.assert_array_equal(rec.a_t, AT)
    np.testing.assert_array_equal(rec.a_n, AN)
    np.testing.assert_array_equal(rec.t, T)
    assert rec.meta["format"] == "text"


def test_column_order_and_extra_columns_ignored():
    rows = [(n, "ok", a, t, 21.5) for t, a, n in zip(T, AT, AN)]
    rec = read_recording(write(table("a_n,status,a_t,t,temp", rows=rows)))
    assert_default(rec)
    assert rec.meta["columns"] == {"t": "t", "a_t": "a_t", "a_n": "a_n"}


def test_columns_override_string():
    rows = [(t, 1.0, a, n) for t, a, n in zip(T, AT, AN)]
    rec = read_recording(write(table("TIME (s),x,Acc_X [m/s^2],ACC_Y", rows=rows)),
                         columns="time,acc_x,acc_y")
    assert_default(rec)
    assert rec.meta["columns"] == {"t": "TIME (s)", "a_t": "Acc_X [m/s^2]", "a_n": "ACC_Y"}


@pytest.mark.parametrize("head,t_scale,a_scale", [
    ("t [s],a_t [g],a_n [g]", 1.0, 9.80665),
    ("time [ms],a_t (m/s^2),a_n (m/s^2)", 1e-3, 1.0),
    ("t (us),a_t (mg),a_n (mg)", 1e-6, 9.80665e-3),
    ("t,a_t (ft/s^2),a_n (ft/s²)", 1.0, 0.3048),
])
def test_units_in_the_header_are_converted(head, t_scale, a_scale):
    rows = [(t, a, n) for t, a, n in zip(T, AT, AN)]
    rec = read_recording(write(table(head, rows=rows)))
    assert_allclose(rec.t, np.asarray(T) * t_scale, rtol=1e-12)
    assert_allclose(rec.a_t, np.asarray(AT) * a_scale, rtol=1e-12)
    assert_allclose(rec.a_n, np.asarray(AN) * a_scale, rtol=1e-12)


def test_a_unit_not_understood_is_named():
    with raises(r"rec\.csv: column 'a_t \[furlong\]': unit 'furlong' not understood for an "
                r"acceleration \(known: m/s\^2, .*, mg, ft/s\^2"):
        read_recording(write(table("t,a_t [furlong],a_n", rows=[(0, 0, 9.8), (1, 0, 9.8)])))


def test_columns_override_sequence_of_three():
    rows = [(n, a, t) for t, a, n in zip(T, AT, AN)]
    rec = read_recording(write(table("c,b,a", rows=rows)), columns=["A", "b", "C"])
    assert_default(rec)


def test_columns_override_two_names_means_no_time_column():
    rows = [(99.0, a, n) for a, n in zip(AT, AN)]
    rec = read_recording(write(table("t,p,q", rows=rows)), columns=("p", "q"), rate=250.0)
    np.testing.assert_allclose(rec.t, np.arange(4) / 250.0)
    np.testing.assert_array_equal(rec.a_t, AT)
    assert rec.meta["columns"] == {"t": None, "a_t": "p", "a_n": "q"}
    with raises(r"rec\.csv has no time column: give --rate HZ$"):
        read_recording("rec.csv", columns="p,q")


def test_columns_override_errors():
    name = write(table("t,a_t,a_n"))
    with raises(r"rec\.csv: no column 'acc_y' for normal; columns are: t, a_t, a_n$"):
        read_recording(name, columns="t,a_t,acc_y")
    with raises(r"rec\.csv: --columns needs 2 names"):
        read_recording(name, columns="a_t")
    with raises(r"rec\.csv: --columns needs 2 names"):
        read_recording(name, columns=["t", "a_t", "a_n", "x"])


def test_no_time_column_with_rate():
    rows = list(zip(AT, AN))
    rec = read_recording(write(table("a_t,a_n", rows=rows)), rate=501.476)
    np.testing.assert_allclose(rec.t, np.arange(4) / 501.476)
    assert rec.sample_rate == 501.476
    assert rec.meta["columns"]["t"] is None


def test_no_time_column_without_rate():
    with raises(r"rec\.csv has no time column: give --rate HZ$"):
        read_recording(write(table("a_t,a_n", rows=zip(AT, AN))))


def test_rate_from_median_step_and_override():
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(0.0018, 0.0022, 200))
    rows = [(repr(float(x)), 0.0, 9.8) for x in t]
    name = write(table("t,a_t,a_n", rows=rows))
    rec = read_recording(name)
    np.testing.assert_array_equal(rec.t, t)
    assert rec.sample_rate == pytest.approx(1.0 / np.median(np.diff(t)))
    assert read_recording(name, rate=500.0).sample_rate == 500.0


@pytest.mark.parametrize("rate", [0.0, -5.0, float("nan"), "fast"])
def test_bad_rate(rate):
    with pytest.raises(ParameterError, match="rate"):
        read_recording(write(table("t,a_t,a_n")), rate=rate)


# ----------------------------------------------------------------------------- fast and slow paths

def test_fast_and_slow_paths_agree():
    rng = np.random.default_rng(7)
    n = 3000
    t, a, b = np.arange(n) / 500.0, rng.normal(0, 3, n), rng.normal(9.8, 1, n)
    cols = [[repr(float(v)) for v in col] for col in (t, a, b)]
    plain = table("t,a_t,a_n", rows=zip(*cols))
    quoted = table("t,a_t,a_n", rows=[(f'"{x}"', f'"{y}"', z) for x, y, z in zip(*cols)])
    fast = read_recording(write(plain))
    slow = read_recording(write(quoted, "quoted.csv"))  # quotes defeat the fast pass
    for rec in (fast, slow):
        np.testing.assert_array_equal(rec.t, t)
        np.testing.assert_array_equal(rec.a_t, a)
        np.testing.assert_array_equal(rec.a_n, b)


def test_late_error_in_long_file_reports_its_line():
    rows = [[f"{i / 500:.3f}", "0.1", "9.8"] for i in range(5000)]
    rows[4318][2] = "9.8x"
    with raises(r"rec\.csv:4320: field 'a_n': could not convert '9\.8x' to a number$"):
        read_recording(write(table("t,a_t,a_n", rows=rows)))


def test_two_numbers_in_a_field_do_not_shift_the_columns():
    # '1 2' gains a token and the empty field loses one: the totals still match.
    text = "t,a_t,a_n\n0,1 2,9.8\n0.002,,9.8\n"
    with raises(r"rec\.csv:2: field 'a_t': could not convert '1 2' to a number$"):
        read_recording(write(text))


# ----------------------------------------------------------------------------- counts

COUNT_ROWS = [(0.0, 2048, 2304), (0.002, 2304, 2048), (0.004, 1792, 2560), (0.006, 0, 4095)]


def test_counts_detected_and_converted_with_default_calibration():
    rec = read_recording(write(table("t,x,y", rows=COUNT_ROWS)))
    assert rec.meta["format"] == "counts"
    assert rec.meta["calibration"] == default_calibration()
    np.testing.assert_allclose(rec.a_t, [0.0, G, -G, -8 * G], rtol=0, atol=1e-12)
    np.testing.assert_allclose(rec.a_n, [G, 0.0, 2 * G, 2047 / 256 * G], rtol=0, atol=1e-12)
    assert rec.a_t[1] == 9.80665


def test_counts_detection_needs_x_y_names_and_integer_counts():
    assert read_recording(write(table("t,a_t,a_n", rows=COUNT_ROWS))).meta["format"] == "text"
    floats = [(t, x + 0.5, y) for t, x, y in COUNT_ROWS]
    assert read_recording(write(table("t,x,y", rows=floats))).meta["format"] == "text"
    big = [(t, x, 5000) for t, x, _ in COUNT_ROWS]
    assert read_recording(write(table("t,x,y", rows=big))).meta["format"] == "text"
    rec = read_recording(write(table("t,a_t,a_n", rows=COUNT_ROWS)), fmt="counts")
    assert rec.meta["format"] == "counts"
    assert rec.a_t[1] == pytest.approx(G)
    rec = read_recording(write(table("t,x,y", rows=COUNT_ROWS)), fmt="text")
    np.testing.assert_array_equal(rec.a_t, [2048, 2304, 1792, 0])


def test_counts_without_time_column():
    rows = [(x, y) for _, x, y in COUNT_ROWS]
    rec = read_recording(write(table("x y", " ", rows=rows)), rate=500.0)
    assert rec.meta["format"] == "counts"
    np.testing.assert_allclose(rec.a_n[:2], [G, 0.0], atol=1e-12)


def test_bad_count_after_the_detection_rows():
    rows = [(i / 500, 2048, 2304) for i in range(60)]
    rows[57] = (57 / 500, 2048.5, 2304)
    with raises(r"rec\.csv:59: field 'x': 2048\.5 is not a 12-bit count"):
        read_recording(write(table("t,x,y", rows=rows)))
    with raises(r"rec\.csv:3: field 'a_n': 4096 is not a 12-bit count"):
        read_recording(write(table("t,a_t,a_n", rows=[(0, 1, 1), (1, 2, 4096)])), fmt="counts")


CAL_TOML = """\
g = 9.81
[t]
offset = 2050.0
counts_per_g = 255.0
[n]
offset = 2047
counts_per_g = 256.5
"""


def expected_calibrated():
    return ([(2048 - 2050) / 255 * 9.81, (2305 - 2050) / 255 * 9.81],
            [(2304 - 2047) / 256.5 * 9.81, (2047 - 2047) / 256.5 * 9.81])


@pytest.mark.parametrize("cal_name, cal_text", [
    ("cal.toml", CAL_TOML),
    ("cal.json", json.dumps({"x": {"offset": 2050.0, "counts_per_g": 255.0},
                             "y": {"offset": 2047, "counts_per_g": 256.5}, "g": 9.81})),
    ("cal.txt", CAL_TOML),
    ("cal.cfg", '{"t": {"offset": 2050, "counts_per_g": 255}, '
                '"n": {"offset": 2047, "counts_per_g": 256.5}, "g": 9.81}'),
])
def test_calibration_file_overrides(cal_name, cal_text):
    rows = [(0.0, 2048, 2304), (0.002, 2305, 2047)]
    name = write(table("t,a_t,a_n", rows=rows))  # a calibration means counts, whatever the names
    rec = read_recording(name, calibration=write(cal_text, cal_name))
    at, an = expected_calibrated()
    np.testing.assert_allclose(rec.a_t, at, rtol=1e-15)
    np.testing.assert_allclose(rec.a_n, an, rtol=1e-15)
    assert rec.meta["format"] == "counts"
    assert rec.meta["calibration"] == {"t": {"offset": 2050.0, "counts_per_g": 255.0},
                                       "n": {"offset": 2047.0, "counts_per_g": 256.5}, "g": 9.81}


def test_calibration_dict_partial_keeps_defaults():
    cal = load_calibration({"y": {"counts_per_g": 250}})
    assert cal == {"t": {"offset": 2048.0, "counts_per_g": 256.0},
                   "n": {"offset": 2048.0, "counts_per_g": 250.0}, "g": G}
    rec = read_recording(write(table("t,x,y", rows=COUNT_ROWS)),
                         calibration={"y": {"offset": 2304}})
    np.testing.assert_allclose(rec.a_n[:2], [0.0, -G], atol=1e-12)


@pytest.mark.parametrize("cal_text, match", [
    ("[t]\noffset = 1\n[z]\noffset = 2\n",
     r"cal\.toml: unknown key 'z' \(allowed: t, n, x, y, g\)$"),
    ("[t]\nscale = 1.0\n",
     r"cal\.toml: unknown key 't\.scale' \(allowed: offset, counts_per_g\)$"),
    ("[n]\ncounts_per_g = 0\n", r"cal\.toml: n\.counts_per_g must be a positive number, got 0$"),
    ("[x]\ncounts_per_g = -256\n", r"cal\.toml: x\.counts_per_g must be a positive number"),
    ("g = -9.81\n", r"cal\.toml: g must be a positive number"),
    ("[t]\noffset = 'a lot'\n", r"cal\.toml: t\.offset must be a finite number, got 'a lot'$"),
    ("[t]\noffset = true\n", r"cal\.toml: t\.offset must be a finite number, got True$"),
    ("[t]\noffset = 1\n[x]\noffset = 2\n", r"cal\.toml: both 't' and 'x' given for axis t$"),
    ("t = 3\n", r"cal\.toml: t must be a table with offset and counts_per_g$"),
    ("[t\noffset = 1\n", r"cal\.toml: invalid TOML: .*line 1"),
])
def test_calibration_errors(cal_text, match):
    cal = write(cal_text, "cal.toml")
    with raises(match):
        read_recording(write(table("t,x,y", rows=COUNT_ROWS)), calibration=cal)


def test_calibration_file_errors():
    name = write(table("t,x,y", rows=COUNT_ROWS))
    with raises(r"cal\.json:3: invalid JSON: "):
        read_recording(name, calibration=write('{"t":\n {"offset": 1,\n }}', "cal.json"))
    with raises(r"cal\.json: expected a table"):
        read_recording(name, calibration=write("[1, 2]", "cal.json"))
    with raises(r"nocal\.toml: no such file$"):
        read_recording(name, calibration="nocal.toml")
    with raises(r"calibration: unknown key 'offset'"):
        read_recording(name, calibration={"offset": 2048})
    with raises(r"rec\.csv: a calibration applies to raw counts, not to fmt='text'$"):
        read_recording(name, calibration={}, fmt="text")


# ----------------------------------------------------------------------------- errors

def test_missing_file_and_directory():
    with raises(r"rec\.csv: no such file$"):
        read_recording("rec.csv")
    Path("recs").mkdir()        # a folder is read as a phone export: here an empty one
    with raises(r"recs: a folder with no phyphox or MetaMotion CSV in it \(0 CSV files\)$"):
        read_recording("recs")


def test_unreadable_file(monkeypatch):
    name = write(table("t,a_t,a_n"))

    def denied(self, *args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(Path, "read_bytes", denied)  # chmod 000 does not stop root
    monkeypatch.setattr(Path, "open", denied)        # (the columnar reader opens the file)
    with raises(r"rec\.csv: permission denied$"):
        read_recording(name)


def test_binary_and_not_utf8():
    with raises(r"rec\.csv:2: not a text file \(binary data\)$"):
        read_recording(write(b"t,a_t,a_n\n\x00\x01\x02\x03\n"))
    with raises(r"rec\.csv:3: not UTF-8 text \(byte 0xb0\)$"):
        read_recording(write("t,a_t,a_n\n0,1,2\n0.1,2\u00b0,3\n".encode("latin-1")))


@pytest.mark.parametrize("text, match", [
    ("", r"rec\.csv: file is empty$"),
    ("\n  \n\t\n", r"rec\.csv: file is empty$"),
    ("# only\n# comments\n", r"rec\.csv: no header line \(only comments\)$"),
    ("t,a_t,a_n\n", r"rec\.csv: no data rows$"),
    ("# c\nt,a_t,a_n\n\n# c\n", r"rec\.csv: no data rows$"),
    ("0.0,0.1,9.8\n0.002,0.1,9.8\n", r"rec\.csv:1: no header line: the first line holds numbers"),
    ("t,a_t,a_n\n0,0.1,9.8\n0.002,0.1\n", r"rec\.csv:3: 2 fields, expected 3 \(t, a_t, a_n\)$"),
    ("t a_t a_n\n0 0.1 9.8 1\n", r"rec\.csv:2: 4 fields, expected 3 \(t, a_t, a_n\)$"),
    ("t,a_t,a_n\n0,0.1,9.8\n0.002,0.1,abc\n",
     r"rec\.csv:3: field 'a_n': could not convert 'abc' to a number$"),
    ("t;a_t [m/s^2];a_n\n0;1e;9.8\n", r"rec\.csv:2: field 'a_t \[m/s\^2\]': could not convert"),
    ("t,a_t,a_n\n0,0.1,9.8\n0.002, ,9.8\n", r"rec\.csv:3: field 'a_t': missing value$"),
    ("t,a_t,a_n\n0,0.1,9.8\n0.002,nan,9.8\n", r"rec\.csv:3: field 'a_t': not a finite number"),
    ("t,a_t,a_n\n0,0.1,9.8\n0.002,0.1,-inf\n", r"rec\.csv:3: field 'a_n': not a finite number"),
    ("t,a_t,a_n\ninf,0.1,9.8\n", r"rec\.csv:2: field 't': not a finite number"),
    ("t,a_n,temp\n0,9.8,20\n",
     r"rec\.csv: no tangential column \(looked for a_t, at, x, ax\); columns are: t, a_n, temp$"),
    ("time,at\n0,9.8\n",
     r"rec\.csv: no normal column \(looked for a_n, an, y, ay\); columns are: time, at$"),
    ("t,a_t,a_n\n0,0.1,9.8\n", r"rec\.csv: only one data row: give --rate HZ$"),
])
def test_file_errors(text, match):
    with raises(match) as info:
        read_recording(write(text))
    assert "\n" not in str(info.value)


def test_repeated_stamps_are_spread_up_to_the_next():
    """A logger's resolution repeats stamps: each run spread evenly to the next stamp."""
    times = [0.0, 0.0, 0.004, 0.004, 0.008, 0.008, 0.012]
    rec = read_recording(write(table("t,a_t,a_n", rows=[(t, 0.1, 9.8) for t in times])))
    assert_allclose(rec.t, [0.0, 0.002, 0.004, 0.006, 0.008, 0.010, 0.012], atol=1e-15)
    assert rec.meta["timing"] == {"repeated_stamps": 3, "out_of_order": 0}
    assert rec.sample_rate == pytest.approx(500.0)
    # the last run has no next stamp: spread at the median step
    rec = read_recording(write(table("t,a_t,a_n", rows=[(t, 0.1, 9.8) for t in
                                                        [0.0, 0.002, 0.004, 0.004]])))
    assert_allclose(rec.t, [0.0, 0.002, 0.004, 0.006], atol=1e-15)


def test_a_stamp_that_goes_back_is_dropped_and_counted():
    times = [4.0, 4.002, 4.004, 4.002, 4.006, 4.008]
    rows = [(t, 0.1 * k, 9.8) for k, t in enumerate(times)]
    rec = read_recording(write(table("t,a_t,a_n", rows=rows)))
    assert_allclose(rec.t, [4.0, 4.002, 4.004, 4.006, 4.008])
    assert_allclose(rec.a_t, [0.0, 0.1, 0.2, 0.4, 0.5])
    assert rec.meta["timing"] == {"repeated_stamps": 0, "out_of_order": 1}


def test_time_going_back_often_is_refused_at_its_first_line():
    text = "t,a_t,a_n\n0,0,9.8\n# pause\n\n0.002,0,9.8\n0.001,0,9.8\n0.0015,0,9.8\n"
    with raises(r"rec\.csv:6: time goes back \(0\.001 after 0\.002\) in 2 of 4 rows: not one "
                r"time-ordered recording$"):
        read_recording(write(text))
    with raises(r"rec\.csv: every time stamp is 1\.0$"):
        read_recording(write("t,a_t,a_n\n1,0,9.8\n1,0,9.8\n1,0,9.8\n"))


def test_unknown_format():
    with raises(r"rec\.csv: unknown format 'mseed' \(known: counts, text, phyphox, mbient\)$"):
        read_recording(write(table("t,a_t,a_n")), fmt="mseed")
    assert set(FORMATS) == {"text", "counts"}


def test_error_names_the_path_as_given(tmp_path):
    path = tmp_path / "sub" / "rec.csv"
    path.parent.mkdir()
    path.write_text("t,a_t,a_n\n0,x,1\n")
    with pytest.raises(InputError, match=re.escape(f"{path}:2: field 'a_t'")):
        read_recording(path)


# ----------------------------------------------------------------------------- columnar reader




def read_both(name: str, **kw):
    """The Recording read by the columnar reader and by the careful reader alone."""
    with columnar(True):
        fast = read_recording(name, **kw)
    with columnar(False):
        careful = read_recording(name, **kw)
    return fast, careful


def assert_same_recording(a, b):
    for x, y in ((a.t, b.t), (a.a_t, b.a_t), (a.a_n, b.a_n)):
        assert x.dtype == y.dtype and x.shape == y.shape
        assert x.tobytes() == y.tobytes()           # bit for bit (-0.0 too)
    assert a.sample_rate == b.sample_rate
    assert a.meta.keys() == b.meta.keys()
    for k in a.meta:
        if isinstance(a.meta[k], np.ndarray):
            assert a.meta[k].tobytes() == b.meta[k].tobytes(), k
        else:
            assert a.meta[k] == b.meta[k], k


def took_columnar(name: str, columns=None) -> bool:
    with columnar(True):
        return readers._columnar_table(Path(name), name, columns) is not None


def _plain_files(rng):
    """(file name, text, read_recording keywords): tables the columnar reader takes."""
    n = 4000
    t = np.arange(n) / 500.0
    a = rng.normal(0, 3, n)
    b = rng.normal(9.8, 1, n)
    reprs = [[repr(float(v)) for v in c] for c in (t, a, b)]
    weird = ["-0", "-0.0", "+1.5", ".5", "5.", "1e5", "1E-5", "4.9e-324", "1e-400",
             "0.1000000000000000055511151231257827021181583404541015625000001",
             "123456789012345678901234567890", "2.2250738585072011e-308", "  7 ", "\t8"]
    w = [weird[k % len(weird)] for k in range(n)]
    files = [
        ("repr.csv", table("t,a_t,a_n", rows=zip(*reprs)), {}),
        ("fixed.csv", table("t,a_t,a_n", rows=[(f"{x:.7f}", f"{y:.6f}", f"{z:.6f}")
                                               for x, y, z in zip(t, a, b)]), {}),
        ("weird.csv", table("t,a_t,a_n", rows=zip(reprs[0], w, reprs[2])), {}),
        ("semi.txt", table("time;x;y", ";", rows=zip(*reprs)), {"fmt": "text"}),
        ("tabs.tsv", table("t\ta_t\ta_n", "\t", rows=zip(*reprs)), {}),
        ("units.csv", table("t (ms),a_t (g),a_n [mg]",
                            rows=zip([repr(float(v) * 1e3) for v in t], *reprs[1:])), {}),
        ("extra.csv", table("label,a_n,t,a_t,temp µ",
                            rows=[("x;y", z, x, y, "déjà") for x, y, z in zip(*reprs)]), {}),
        ("crlf.csv", ("\ufeff# made by hand\r\n\r\nt,a_t,a_n\r\n"
                      + "".join(f"{x},{y},{z}\r\n" for x, y, z in zip(*reprs))), {}),
        ("cr.csv", "t,a_t,a_n\r" + "".join(f"{x},{y},{z}\r" for x, y, z in zip(*reprs)), {}),
        ("noend.csv", table("t,a_t,a_n", rows=zip(*reprs)).rstrip("\n"), {}),
        ("norate.csv", table("a_t,a_n", rows=zip(*reprs[1:])), {"rate": 250.0}),
        ("cols.csv", table("q,r,s", rows=zip(*reprs)), {"columns": "q,r,s"}),
        ("counts.csv", table("t,x,y", rows=zip(reprs[0], rng.integers(0, 4096, n),
                                               rng.integers(0, 4096, n))), {}),
        ("stamps.csv", table("t,a_t,a_n", rows=zip([f"{v:.2f}" for v in t], *reprs[1:])), {}),
        ("back.csv", table("t,a_t,a_n", rows=zip([repr(float(v) - 0.01 * (k % 700 == 5))
                                                  for k, v in enumerate(t)], *reprs[1:])), {}),
    ]
    return files


def test_columnar_reader_gives_the_careful_readers_recording_bit_for_bit():
    pytest.importorskip("pyarrow")
    for name, text, kw in _plain_files(np.random.default_rng(3)):
        write(text, name)
        assert took_columnar(name, kw.get("columns")), name   # not a vacuous comparison
        fast, careful = read_both(name, **kw)
        assert_same_recording(fast, careful)
    rec, _ = read_both("back.csv")
    assert rec.meta["timing"]["out_of_order"] == 6
    assert read_both("stamps.csv")[0].meta["timing"]["repeated_stamps"] > 3000


@pytest.mark.parametrize("text", [
    "t,a_t,a_n\n0,0.1,9.8\n\n0.002,0.2,9.7\n",            # a blank line
    "t,a_t,a_n\n0,0.1,9.8\n# pause\n0.002,0.2,9.7\n",      # a comment line
    "t,a_t,a_n\n0,0.1,9.8\n0.002,0.2,9.7\n\n",             # a blank line at the end
    "t;a_t;a_n\n0;0,1;9,8\n0,002;0,2;9,7\n",               # decimal commas
    't,a_t,a_n\n0,"0.1",9.8\n0.002,0.2,9.7\n',            # a quoted number
    "t,a_t,a_n\n0,1_0,9.8\n0.002,0.2,9.7\n",               # what Python's float reads only
    "t a_t a_n\n0 0.1 9.8\n0.002 0.2 9.7\n",               # whitespace separated
])
def test_what_the_columnar_reader_leaves_to_the_careful_one(text):
    pytest.importorskip("pyarrow")
    name = write(text)
    assert not took_columnar(name)
    fast, careful = read_both(name)
    assert_same_recording(fast, careful)


BAD_FILES = [
    "t,a_t,a_n\n0,0.1,9.8\n0.002,0.1\n",
    "t,a_t,a_n\n0,0.1,9.8\n0.002,0.1,9.8,1\n",
    "t,a_t,a_n\n0,0.1,9.8\n0.002,,9.8\n",
    "t,a_t,a_n\n0,0.1,9.8\n0.002,nan,9.8\n",
    "t,a_t,a_n\n0,0.1,9.8\n0.002,NaN,9.8\n",
    "t,a_t,a_n\n0,0.1,9.8\n0.002,1e400,9.8\n",
    "t,a_t,a_n\n0,0.1,9.8\n0.002,-inf,9.8\n",
    "t,a_t,a_n\n0,0.1,9.8\n0.002,9.8x,9.8\n",
    "t,a_t,a_n\n0,0.1,9.8\n0.002,1 2,9.8\n",
    "t,a_t,a_n\n0,0.1,9.8\n0.002,0.1,9.8\x00\n",
    "t,a_t,a_n,note\n0,0.1,9.8,a\n0.002,0.1,9.8,\x00\n",
    b"t,a_t,a_n,note\n0,0.1,9.8,a\n0.002,0.1,9.8,\xff\n",
    "t,a_t,a_n\n0,0.1,9.8\n",
    "t,a_t,a_n\n1,0.1,9.8\n1,0.1,9.8\n",
    "t,a_t,a_n\n0,0.1,9.8\n0.002,0.1,9.8\n0.001,0.1,9.8\n0.0015,0.1,9.8\n",
    'a,t,a_t,a_n\n"1,2",0,0.1,9.8\n"3,4",0.002,0.2,9.7\n',  # a quoted delimiter
    "t,x,y\n0,2048,2048\n" + "".join(f"{k / 500},2048,2048\n" for k in range(1, 60))
    + "0.2,5000,2048\n",
    "t (fortnights),a_t,a_n\n0,0.1,9.8\n0.002,0.1,9.8\n",
    "t,a_t (furlong/s^2),a_n\n0,0.1,9.8\n0.002,0.1,9.8\n",
    "t,a_t,a_n\n",
    "1,2,3\n4,5,6\n",
    "t,a_n,temp\n0,9.8,20\n",
]


@pytest.mark.parametrize("text", BAD_FILES)
def test_a_bad_file_gives_the_same_message_with_and_without_the_columnar_reader(text):
    pytest.importorskip("pyarrow")
    name = write(text)
    with columnar(True), pytest.raises(InputError) as fast:
        read_recording(name)
    with columnar(False), pytest.raises(InputError) as careful:
        read_recording(name)
    assert str(fast.value) == str(careful.value)
    assert str(fast.value).startswith("rec.csv")


def test_number_syntax_the_columnar_reader_accepts_is_pythons():
    """Random number-like fields: what pyarrow reads Python's float reads to the same double;
    what it refuses (or reads as NaN/inf) sends the file to the careful reader."""
    pytest.importorskip("pyarrow")
    rng = np.random.default_rng(11)
    alphabet = list("0123456789") * 3 + list("+-.eE _xinfaINFA,")
    fields = ["".join(rng.choice(alphabet, rng.integers(1, 12))) for _ in range(400)]
    for k, f in enumerate(fields):
        try:
            v = float(f.strip())
            ok = math.isfinite(v)
        except ValueError:
            ok = False
        name = write(f"t,a_t,a_n\n0,{f},9.8\n0.002,0.5,9.8\n", f"n{k}.csv")
        if took_columnar(name):
            assert ok, f
            fast, careful = read_both(name)
            assert_same_recording(fast, careful)
        else:
            assert not ok or "_" in f or "," in f, f   # float("1_0") is Python's own


def test_real_recordings_read_alike_with_and_without_the_columnar_reader():
    pytest.importorskip("pyarrow")
    from conftest import REAL, REAL_FILES
    if not REAL.is_dir():
        pytest.skip("no ../shared/data/real")
    for rel, _ in REAL_FILES:
        fast, careful = read_both(str(REAL / rel))
        assert_same_recording(fast, careful)


# ----------------------------------------------------------------------------- binary tables

def _columns_of(rng, n=3000):
    return {"t": np.arange(n) / 500.0, "a_t": rng.normal(0, 3, n), "a_n": rng.normal(9.8, 1, n)}


def write_parquet(cols: dict, name: str) -> str:
    pa = pytest.importorskip("pyarrow")
    import pyarrow.parquet as pq
    pq.write_table(pa.table(cols), name)
    return name


def write_npz(cols: dict, name: str) -> str:
    with open(name, "wb") as fh:
        np.savez(fh, **cols)
    return name


@pytest.mark.parametrize("writer", [write_parquet, write_npz], ids=["parquet", "npz"])
def test_binary_tables_read_as_the_same_csv(writer):
    cols = _columns_of(np.random.default_rng(5))
    cols = {"time (ms)": cols["t"] * 1e3, "temp": np.arange(len(cols["t"])) % 7,
            "x (g)": cols["a_t"], "y (g)": cols["a_n"]}
    name = writer(cols, "rec.bin")
    write(table(",".join(cols), rows=zip(*[[repr(float(v)) for v in c]
                                             for c in cols.values()])), "rec.csv")
    rec, csv = read_recording(name), read_recording("rec.csv")
    for x, y in ((rec.t, csv.t), (rec.a_t, csv.a_t), (rec.a_n, csv.a_n)):
        assert x.tobytes() == y.tobytes()
    assert_allclose(rec.a_t, cols["x (g)"] * G, rtol=1e-15)
    assert rec.meta["delimiter"] is None
    assert rec.meta["format"] == "text" and rec.meta["columns"]["t"] == "time (ms)"
    assert rec.sample_rate == pytest.approx(500.0)


@pytest.mark.parametrize("writer", [write_parquet, write_npz], ids=["parquet", "npz"])
def test_binary_table_errors_name_the_file_the_row_and_the_field(writer):
    cols = _columns_of(np.random.default_rng(6), 20)
    bad = dict(cols, a_n=np.where(np.arange(20) == 12, np.nan, cols["a_n"]))
    with raises(r"rec\.bin:13: field 'a_n': not a finite number \(nan\)$"):
        read_recording(writer(bad, "rec.bin"))
    with raises(r"rec\.bin: no normal column \(looked for a_n, an, y, ay\); columns are: t, "
                r"a_t$"):
        read_recording(writer({k: cols[k] for k in ("t", "a_t")}, "rec.bin"))
    with raises(r"rec\.bin: field 'a_t': <U1 values, not numbers$"
                if writer is write_npz else r"rec\.bin: field 'a_t': string values, not numbers$"):
        read_recording(writer(dict(cols, a_t=np.array(["x"] * 20)), "rec.bin"))
    back = dict(cols, t=cols["t"][::-1].copy())
    with raises(r"rec\.bin:2: time goes back \(0\.036 after 0\.038\) in 19 of 20 rows"):
        read_recording(writer(back, "rec.bin"))
    with raises(r"rec\.bin: no data rows$"):
        read_recording(writer({k: v[:0] for k, v in cols.items()}, "rec.bin"))


def test_npz_errors():
    with raises(r"rec\.npz: field 'a_n': 19 rows, the other columns 20$"):
        read_recording(write_npz({"t": np.arange(20.0), "a_t": np.zeros(20),
                                  "a_n": np.zeros(19)}, "rec.npz"))
    with raises(r"rec\.npz: field 'a_t': 2-D, expected one value per row$"):
        read_recording(write_npz({"t": np.arange(4.0), "a_t": np.zeros((4, 2)),
                                  "a_n": np.zeros(4)}, "rec.npz"))
    with raises(r"rec\.npz: field 'a_t': cannot read \('Object arrays cannot be loaded"):
        read_recording(write_npz({"t": np.arange(2.0), "a_t": np.array([1, None], object),
                                  "a_n": np.zeros(2)}, "rec.npz"))


def test_parquet_with_a_missing_value_and_without_pyarrow(monkeypatch):
    pa = pytest.importorskip("pyarrow")
    import pyarrow.parquet as pq
    pq.write_table(pa.table({"t": [0.0, 0.002, 0.004], "a_t": [0.1, None, 0.2],
                             "a_n": [9.8, 9.8, 9.8]}), "rec.parquet")
    with raises(r"rec\.parquet:2: field 'a_t': missing value$"):
        read_recording("rec.parquet")
    Path("junk.parquet").write_bytes(b"PAR1" + b"\x00" * 40)
    with raises(r"junk\.parquet: not a readable Parquet file"):
        read_recording("junk.parquet")
    monkeypatch.setitem(__import__("sys").modules, "pyarrow.parquet", None)
    with raises(r"rec\.parquet: reading Parquet needs pyarrow: pip install "
                r"'pendulum-id\[fast\]'$"):
        read_recording("rec.parquet")


def test_small_files_skip_the_columnar_reader_until_pyarrow_is_loaded(monkeypatch):
    pytest.importorskip("pyarrow")
    name = write(table("t,a_t,a_n"))
    monkeypatch.setattr(readers, "COLUMNAR_MIN_BYTES", 1 << 20)
    monkeypatch.delitem(sys.modules, "pyarrow.csv", raising=False)
    assert not readers._worth_columnar(Path(name))          # importing it costs more
    monkeypatch.setattr(readers, "COLUMNAR_MIN_BYTES", 10)
    assert readers._worth_columnar(Path(name))
    monkeypatch.setattr(readers, "COLUMNAR_MIN_BYTES", 1 << 20)
    monkeypatch.setitem(sys.modules, "pyarrow.csv", object())
    assert readers._worth_columnar(Path(name))               # loaded: any size


# ----------------------------------------------------------------------------- block by block

#: the files of _plain_files that open_blocks leaves to the whole read, and why
NOT_STREAMED = {"extra.csv": "unread columns", "stamps.csv": "repeated stamps",
                "back.csv": "time goes back"}


@pytest.mark.parametrize("keep", [0, 1 << 30], ids=["read-again", "kept"])
def test_open_blocks_gives_read_recordings_samples_bit_for_bit(monkeypatch, keep):
    pytest.importorskip("pyarrow")
    monkeypatch.setattr(readers, "STREAM_BLOCK_BYTES", 4096)    # many blocks
    monkeypatch.setattr(readers, "STREAM_KEEP_BYTES", keep)
    for name, text, kw in _plain_files(np.random.default_rng(3)):
        write(text, name)
        reader = readers.open_blocks(name, **kw)
        if not readers.USE_COLUMNAR or name in NOT_STREAMED:
            assert reader is None, name
            continue
        assert reader is not None, name
        whole = read_recording(name, **kw)
        blocks = list(reader.blocks())
        assert len(blocks) > 3, name                            # read block by block
        joined = Recording(*(np.concatenate([b[i] for b in blocks]) for i in range(3)),
                           reader.sample_rate, reader.head.meta)
        assert_same_recording(joined, whole)
        assert reader.rows == len(whole)
        assert_same_recording(reader.head, whole.slice(0, len(reader.head)))
        again = list(reader.blocks())                           # a second pass: the same
        for b, c in zip(blocks, again, strict=True):
            for x, y in zip(b, c):
                np.testing.assert_array_equal(x, y)
        assert (reader._kept is not None) == bool(keep), name
        if keep:                                                # shared by every pass
            assert not any(values.flags.writeable for values in reader._kept), name


def test_columnar_reader_does_not_import_pandas(tmp_path):
    """pyarrow's ``to_numpy`` imports pandas on its first call (a quarter second); the
    columnar reader takes the doubles from the buffers instead."""
    pytest.importorskip("pyarrow")
    name = tmp_path / "rec.csv"
    name.write_text(table("t,a_t,a_n"))
    code = ("import sys; from pendulum_id.io import readers; readers.COLUMNAR_MIN_BYTES = 0; "
            f"r = readers.read_recording({str(name)!r}); b = readers.open_blocks({str(name)!r}); "
            "list(b.blocks()); assert r.meta['format'] and 'pyarrow.csv' in sys.modules; "
            "print('pandas' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"


@pytest.mark.parametrize("text", BAD_FILES + [
    "t,a_t,a_n\n" + "".join(f"{k / 500},0.1,-9.8\n" for k in range(60)),   # a_n inverted
])
def test_open_blocks_leaves_what_read_recording_repairs_or_rejects_to_it(text):
    pytest.importorskip("pyarrow")
    assert readers.open_blocks(write(text)) is None


def test_median_step_is_numpys_median_of_the_steps():
    rng = np.random.default_rng(4)
    cases = [np.cumsum(rng.choice([0.002, 0.0021, 0.0019], size=10_001)),
             np.cumsum(rng.uniform(0.001, 0.003, 30_000)),        # every step its own
             np.arange(10) * 0.1, np.array([0.0, 1.0]), np.arange(7) / 3.0]
    for t in cases:
        assert median_step(t, block=999) == np.median(np.diff(t))
    m = StepMedian()
    m.max_values = 10                                    # past it: the steps are kept
    for part in np.array_split(np.diff(cases[1]), 7):
        m.add(part)
    assert m.value() == np.median(np.diff(cases[1]))
    assert math.isnan(StepMedian().value())
