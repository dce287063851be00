"""The angle file's lines: numpy's digits are Python's format to the character; the JSON
text of the outputs."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pendulum_id.core.serialize import json_text
from pendulum_id.io.sinks import ANGLE_HEADER, format_angle_rows, write_angle_csv


def python_lines(rows: np.ndarray) -> str:
    """The angle file's format, row by row, as Python formats it."""
    return "".join(f"{t:.6f},{math.degrees(p):.5f},{w:.6f},{e:.5f},{int(m)}\n"
                   for t, p, w, e, m in rows.tolist())


@pytest.mark.parametrize("seed", [0, 1])
def test_angle_lines_are_pythons_format_on_random_rows(seed):
    """Ten hours of times, angles of either sign, rates over six orders of magnitude."""
    rng = np.random.default_rng(seed)
    n = 20000
    rows = np.column_stack([np.sort(rng.uniform(0, 36000, n)), rng.normal(0, 0.5, n),
                            rng.normal(0, 3, n) * 10.0 ** rng.integers(-4, 3, n),
                            rng.normal(0, 20, n), rng.integers(0, 4, n)])
    assert format_angle_rows(rows) == python_lines(rows)


@pytest.mark.parametrize("column, values", [
    (0, [0.0, 5e-7, 1.0000005, 0.1234565, 1e-9, 3599.9999995, 12.5, 7.0000015, 1e17, 2.0**52]),
    (1, np.radians([5e-6, -5e-6, 4.9999e-6, -0.0, 0.0, 1e-12, -1e-12, 179.999995, -180.0,
                    1e9])),
    (2, [5e-7, -5e-7, 2.5, -2.5, 0.125, -0.125, 1e15, np.nan, np.inf, -np.inf]),
    (3, [5e-6, 1.5e-5, 2.5e-5, -3.5e-5, 123456789.123456, -0.0, 999999.999995, 9.5, -9.5,
         1e-300]),
])
def test_angle_lines_at_ties_signs_zeros_and_non_numbers(column, values):
    """Values at or within round-off of a rounding tie, negative zero and small negatives
    (a minus before 0.00000, as Python writes it), NaN and inf, numbers too large for the
    column arithmetic: each line as Python formats it."""
    rows = np.tile([10.0, 0.1, 0.5, -2.0, 2.0], (len(values), 1))
    rows[:, column] = values
    assert format_angle_rows(rows) == python_lines(rows)


def test_angle_lines_with_modes_no_whole_number_are_pythons():
    rows = np.array([[1.0, 0.1, 0.2, 0.3, 2.0], [2.0, 0.1, 0.2, 0.3, 1.7],
                     [3.0, 0.1, 0.2, 0.3, 12.0]])
    assert format_angle_rows(rows) == python_lines(rows)
    assert format_angle_rows(np.empty((0, 5))) == ""


def test_the_angle_file_holds_its_header_and_every_row(tmp_path):
    from pendulum_id.core.result import Course

    rows = np.column_stack([np.arange(5) * 0.002, np.linspace(-0.5, 0.5, 5), np.ones(5),
                            -np.ones(5), np.full(5, 2.0)])
    path = tmp_path / "angle.csv"
    write_angle_csv(Course.from_rows(rows), path)
    assert path.read_text() == ANGLE_HEADER + "\n" + python_lines(rows)


def test_json_text_is_the_data_with_rows_one_a_line():
    """json_text parses back to the data (NaN and inf as null, numpy scalars as numbers); a
    row of plain values is one line, a list of numbers one a line; a string holding the text
    the rows are cut at is kept whole."""
    data = {"source": "a}, {b.csv", "n": np.int64(3), "x": np.float64(0.5),
            "rows": [{"t": 1.0, "v": float("nan")}, {"t": 2.0, "v": "}, {"}, {}],
            "se": [0.1, float("inf"), 2], "empty": [], "none": {},
            "nested": {"table": {"left": 1.5, "right": None}, "list": [[1, 2], {"k": [3]}]},
            7: "a number key"}
    text = json_text(data)
    assert json.loads(text) == {
        "source": "a}, {b.csv", "n": 3, "x": 0.5,
        "rows": [{"t": 1.0, "v": None}, {"t": 2.0, "v": "}, {"}, {}], "se": [0.1, None, 2],
        "empty": [], "none": {}, "nested": {"table": {"left": 1.5, "right": None},
                                           "list": [[1, 2], {"k": [3]}]},
        "7": "a number key"}
    lines = text.splitlines()
    assert '  {"t": 1.0, "v": null},' in lines and '  {"t": 2.0, "v": "}, {"},' in lines
    assert '  "table": {"left": 1.5, "right": null},' in lines
    assert lines[lines.index(' "se": [') + 1:lines.index(' "se": [') + 4] == \
        ["  0.1,", "  null,", "  2"]
