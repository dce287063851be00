"""Shared test helpers: ``run_main`` (the CLI with its output captured), ``strict_json``, and
where the third-party real recordings are (``REAL``; the tests that read them skip cleanly
when the folder is absent)."""

from __future__ import annotations

import contextlib
import io
import json
import os
from pathlib import Path

from pendulum_id.cli import main

REAL = Path(os.environ.get("PENDULUM_ID_REAL_DATA")
            or Path(__file__).resolve().parents[2] / "shared" / "data" / "real")

#: every real recording: (path under REAL, radius in m or None)
REAL_FILES = [("kit_p1_phone_rod/data_raw.csv", 0.6285)] + [
    (f"harinlee_phone_string/l2LongTheta{a}.csv", 0.2585) for a in (5, 15, 25, 45, 60)] + [
    ("racquet_gyro/x_axis_2025-03-07_14-40-38/raw_data.csv", None),
    ("racquet_gyro/z_axis_2025-03-07_15-01-01/raw_data.csv", None)]


def run_main(argv) -> tuple[int, str, str]:
    """``main(argv)`` with its stdout and stderr captured (usable outside capsys)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in argv])
    return rc, out.getvalue(), err.getvalue()


def strict_json(path: Path) -> dict:
    """Parse JSON, refusing NaN/Infinity (not valid JSON)."""
    def refuse(token):
        raise AssertionError(f"{path}: non-standard JSON constant {token}")
    return json.loads(Path(path).read_text(encoding="utf-8"), parse_constant=refuse)
