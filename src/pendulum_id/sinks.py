"""Sinks at the edge: the JSON summary, the angle file and the text tables.

Files are written to a temporary file in the target folder and renamed into place, so a
failed run never leaves a half-written output behind.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO

import numpy as np

from .errors import InputError
from .result import Course, Result

ANGLE_HEADER = "t,phi_deg,omega_rad_s,epsilon_rad_s2,mode"


def atomic_write(path: str | os.PathLike, write: Callable[[IO[str]], None]) -> None:
    """Write a text file through ``write(fh)`` to a temporary file, then rename it to ``path``.

    Raises
    ------
    InputError
        The folder does not exist or is not writable (the message names the path).
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise InputError(f"{path}: cannot write: {exc.strerror or exc}") from None
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
            write(fh)
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise InputError(f"{path}: cannot write: {exc.strerror or exc}") from None
        raise


def _jsonable(x):
    """Replace NaN/inf (not valid JSON) by None, recursively."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return _jsonable(x.item())
    return x


def write_json(data: dict, path: str | os.PathLike) -> None:
    """Write a dict as indented JSON, atomically."""
    text = json.dumps(_jsonable(data), indent=1, allow_nan=False)
    atomic_write(path, lambda fh: fh.write(text + "\n"))


def format_angle_rows(rows: np.ndarray) -> str:
    """Rows (t, phi rad, omega, epsilon, mode) as CSV lines of the angle file (no header)."""
    if len(rows) == 0:
        return ""
    out = np.empty((len(rows), 5))
    out[:, 0] = rows[:, 0]
    out[:, 1] = np.degrees(rows[:, 1])
    out[:, 2:4] = rows[:, 2:4]
    lines = [f"{t:.6f},{p:.5f},{w:.6f},{e:.5f},{int(m)}"
             for t, p, w, e, m in out.tolist()]
    return "\n".join(lines) + "\n"


def write_angle_csv(course: Course, path: str | os.PathLike) -> None:
    """Write the angle course ``t,phi_deg,omega_rad_s,epsilon_rad_s2,mode``, atomically.

    Undefined values (mode 0, before the first identification) are written as ``nan``.
    """
    def write(fh: IO[str]) -> None:
        fh.write(ANGLE_HEADER + "\n")
        rows = course.rows
        for start in range(0, len(rows), 100_000):
            fh.write(format_angle_rows(rows[start:start + 100_000]))
    atomic_write(path, write)


def _f(x: float | None, fmt: str) -> str:
    return "-" if x is None or not math.isfinite(x) else format(x, fmt)


def format_tables(result: Result) -> str:
    """The paper's Table 1 and Table 2, with units in the headers, and the events."""
    d = result.to_dict()
    lines = [f"source: {d['source'] or '-'}   method: {d['method']}   "
             f"sample rate: {d['sample_rate_hz']:.3f} Hz   radius: "
             f"{_f(d['radius_m'], '.4f')} m"]
    rel = f"{d['release_t']:.3f} s at {d['static_angle_deg']:.2f} deg" \
        if d["release_t"] is not None else "not seen (swinging from the start)"
    stop = f"{d['stop_t']:.3f} s" if d["stop_t"] is not None else "not reached"
    lines.append(f"release: {rel}   stop: {stop}   amplitudes: {len(d['amplitudes'])}   "
                 f"periods: {len(d['periods'])}")
    t1 = d["table1"]
    lines += ["", "Table 1 - parameters for the prediction "
              + ("(from the switch to mode 2)" if t1 and t1["reached_mode2"]
                 else "(moving averages at the last amplitude; mode 2 not reached)"),
              f"  {'t [s]':>10} {'last amplitude [deg]':>21} {'T [s]':>9} "
              f"{'omega1 [rad/s]':>15} {'delta [1/s]':>12}"]
    if t1:
        lines.append(f"  {t1['t']:10.3f} {t1['last_amplitude_deg']:21.3f} "
                     f"{t1['period_s']:9.5f} {t1['omega1_rad_s']:15.5f} "
                     f"{t1['delta_per_s']:12.6f}")
    n = d["table2_count"]
    lines += ["", "Table 2 - identified parameters",
              f"  {'':16} {'left':>12} {'right':>12} {'average':>12}"]
    for key, label, fmt in (("period_s", "T [s]", ".5f"), ("omega1_rad_s", "omega1 [rad/s]", ".5f"),
                            ("delta_per_s", "delta [1/s]", ".6f")):
        v = d[key]
        lines.append(f"  {label:16} {_f(v['left'], fmt):>12} {_f(v['right'], fmt):>12} "
                     f"{_f(v['average'], fmt):>12}")
    lines.append(f"  {'periods used':16} {n['left']:>12} {n['right']:>12} {n['average']:>12}")
    pred = [p["error_deg"] for p in d["predictions"] if p["mode"] == 1]
    if pred:
        e = np.array(pred)
        lines += ["", f"prediction error (mode 1, eq. 6): {len(e)} amplitudes, mean "
                  f"{e.mean():+.3f} deg, RMS {np.sqrt(np.mean(e**2)):.3f} deg, "
                  f"range {e.min():+.3f} .. {e.max():+.3f} deg"]
    lines += ["", "cleaning: " + result.cleaning.summary()]
    lines += [f"warning: {w}" for w in d["warnings"]]
    return "\n".join(lines)
