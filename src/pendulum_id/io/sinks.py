"""Sinks at the edge: the JSON summary, the angle file and the text tables.

Files are written to a temporary file in the target folder and renamed into place, so a
failed run never leaves a half-written output behind.
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, TYPE_CHECKING

import numpy as np

from pendulum_id.core.errors import InputError
from pendulum_id.core.serialize import json_text

if TYPE_CHECKING:
    from pendulum_id.core.result import Course, Result

ANGLE_HEADER = "t,phi_deg,omega_rad_s,epsilon_rad_s2,mode"


class StagedOutputs:
    """Several output files that appear together or not at all.

    Each :meth:`add` writes to a temporary file in the target folder; :meth:`commit` renames
    them all into place. Used as a context manager, an error discards every temporary file and
    leaves the folders as they were.

    Examples
    --------
    >>> with StagedOutputs() as out:                       # doctest: +SKIP
    ...     out.add("a.json", lambda fh: fh.write("{}"))
    ...     out.add("b.csv", lambda fh: fh.write("t\\n"))
    """

    def __init__(self) -> None:
        self._staged: list[tuple[str, Path]] = []

    def add(self, path: str | os.PathLike, write: Callable[[IO[str]], None]) -> None:
        """Write one file through ``write(fh)`` to its temporary file.

        Raises
        ------
        InputError
            The folder does not exist or is not writable (the message names the path).
        """
        path = Path(path)
        folder = path.parent if str(path.parent) else Path(".")
        if path.is_dir():
            raise InputError(f"{path}: cannot write: is a directory")
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
        except OSError as exc:
            raise InputError(f"{path}: cannot write: {exc.strerror or exc}") from None
        self._staged.append((tmp, path))
        try:
            os.fchmod(fd, 0o666 & ~_umask())      # the permissions a plain open() would give
            with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
                write(fh)
        except OSError as exc:
            raise InputError(f"{path}: cannot write: {exc.strerror or exc}") from None

    def commit(self) -> None:
        """Rename every staged file into place."""
        try:
            for tmp, path in self._staged:
                os.replace(tmp, path)
        except OSError as exc:
            raise InputError(f"{path}: cannot write: {exc.strerror or exc}") from None
        finally:
            self.discard()

    def discard(self) -> None:
        """Remove the temporary files not yet renamed."""
        for tmp, _ in self._staged:
            try:
                os.unlink(tmp)
            except OSError:
                pass
        self._staged = []

    def __enter__(self) -> "StagedOutputs":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.discard()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path: str | os.PathLike, write: Callable[[IO[str]], None]) -> None:
    """Write one text file through ``write(fh)`` to a temporary file, then rename it to ``path``.

    Raises
    ------
    InputError
        The folder does not exist or is not writable (the message names the path).
    """
    with StagedOutputs() as out:
        out.add(path, write)


def json_writer(data: dict) -> Callable[[IO[str]], None]:
    """A writer of ``data`` as JSON text (:func:`~pendulum_id.core.serialize.json_text`)."""
    text = json_text(data)
    return lambda fh: fh.write(text + "\n")


def write_json(data: dict, path: str | os.PathLike) -> None:
    """Write a dict as indented JSON, atomically."""
    atomic_write(path, json_writer(data))


def format_angle_rows(rows: np.ndarray) -> str:
    """Rows (t, phi rad, omega, epsilon, mode) as CSV lines of the angle file (no header):
    ``f"{t:.6f},{phi_deg:.5f},{omega:.6f},{epsilon:.5f},{int(mode)}"`` to the character.

    The digits are made by numpy over whole columns (a Python format per row is 1.3 us, an
    hour of 500 Hz 2.3 s); a row the column arithmetic cannot vouch for (a value within
    round-off of a rounding tie, too large, not finite, a mode that is no whole number) is
    formatted by Python.
    """
    if len(rows) == 0:
        return ""
    rows = np.asarray(rows, dtype=float)
    n = len(rows)
    mode = rows[:, 4]
    fields = [(rows[:, 0], 6), (np.degrees(rows[:, 1]), 5), (rows[:, 2], 6),
              (rows[:, 3], 5), (mode, 0)]
    made = [_fixed_point(x, d) for x, d in fields]
    # one character position a row of the table (contiguous writes), the lines its columns
    sep = [np.full((1, n), ord(c), np.uint8) for c in ",,,,\n"]
    table = np.concatenate([part for (chars, _), c in zip(made, sep) for part in (chars, c)])
    bad = np.logical_or.reduce([unsure for _, unsure in made]) | (mode != np.trunc(mode))
    table[:, bad] = 0
    lines = table.T
    keep = lines != 0
    flat = lines[keep].tobytes().decode("ascii")
    if not bad.any():
        return flat
    ends = np.cumsum(keep.sum(axis=1))
    pieces, at = [], 0
    for i in np.flatnonzero(bad):
        t, p, w, e, m = rows[i].tolist()
        pieces += [flat[at:ends[i]], f"{t:.6f},{math.degrees(p):.5f},{w:.6f},{e:.5f},{int(m)}\n"]
        at = int(ends[i])
    pieces.append(flat[at:])
    return "".join(pieces)


def _fixed_point(x: np.ndarray, decimals: int) -> tuple[np.ndarray, np.ndarray]:
    """The characters of ``f"{x:.{decimals}f}"`` for each x (``decimals`` 0: of ``int(x)``
    for a whole x), one character position a row, right-aligned with zero bytes above them;
    and where they may not be Python's: not finite, too large for exact integers in floats,
    or within round-off of a tie between two roundings (Python rounds the exact binary value;
    ``x * 10**decimals`` is one rounding away from it)."""
    scale = float(10 ** decimals)
    with np.errstate(invalid="ignore", over="ignore"):
        s = np.abs(x) * scale
        unsure = ~(s < 2.0 ** 52)           # NaN and inf too
        s[unsure] = 0.0
        frac = s - np.floor(s)
        unsure |= np.abs(frac - 0.5) <= np.maximum(s * 1e-15, 1e-9)
    k = np.rint(s)                          # a whole number below 2^52: float digits exact
    ip = np.floor(k / scale)
    fp = k - ip * scale
    width = 1
    while width < 16 and np.any(ip >= 10.0 ** width):
        width += 1
    point = 1 if decimals else 0
    out = np.zeros((1 + width + point + decimals, len(x)), np.uint8)
    rest = ip
    for j in range(width):                  # units first, right to left
        q = np.floor(rest / 10.0)
        digit = (rest - 10.0 * q).astype(np.uint8) + 48
        out[width - j] = digit if j == 0 else np.where(rest > 0, digit, 0)
        rest = q
    neg = np.signbit(x)
    if neg.any():
        digits = np.ones(len(x), np.int64)
        for j in range(1, width):
            digits += ip >= 10.0 ** j
        out[(width - digits)[neg], np.flatnonzero(neg)] = ord("-")
    if decimals:
        out[width + 1] = ord(".")
        rest = fp
        for i in range(decimals - 1, -1, -1):
            q = np.floor(rest / 10.0)
            out[width + 2 + i] = (rest - 10.0 * q).astype(np.uint8) + 48
            rest = q
    return out, unsure


def angle_writer(course: Course) -> Callable[[IO[str]], None]:
    """A writer of the angle course ``t,phi_deg,omega_rad_s,epsilon_rad_s2,mode``.

    Undefined values (mode 0, before the first identification) are written as ``nan``.
    """
    def write(fh: IO[str]) -> None:
        fh.write(ANGLE_HEADER + "\n")
        for rows in course.blocks():        # a computed course block by block
            fh.write(format_angle_rows(rows))
    return write


def write_angle_csv(course: Course, path: str | os.PathLike) -> None:
    """Write the angle course (see :func:`angle_writer`), atomically."""
    atomic_write(path, angle_writer(course))


def _f(x: float | None, fmt: str, unit: str = "") -> str:
    """``x`` formatted, with its unit; a dash alone for a missing value."""
    if x is None or not math.isfinite(x):
        return "-"
    return format(x, fmt) + (f" {unit}" if unit else "")


def format_tables(result: Result, d: dict | None = None) -> str:
    """The paper's Table 1 and Table 2, with units in the headers, and the events (``d``:
    ``result.to_dict()`` where the caller has it already: an hour's takes 0.1 s)."""
    d = result.to_dict() if d is None else d
    lines = [f"source: {d['source'] or '-'}   method: {d['method']}   "
             f"sample rate: {d['sample_rate_hz']:.3f} Hz   radius: "
             f"{_f(d['radius_m'], '.4f', 'm')}"]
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
    fig = d.get("damping_figures")
    if fig:
        def pm_(key, fmt):
            se = fig.get(key + "_se") if key != "tau_s" else fig.get("tau_se_s")
            return _f(fig[key], fmt) + (f" +- {_f(se, fmt)}" if se is not None else "")
        lines += ["", f"damping: log decrement {pm_('log_decrement', '.5f')} per period, "
                  f"damping ratio {pm_('damping_ratio', '.6f')}, Q {pm_('quality_factor', '.1f')},"
                  f" tau {pm_('tau_s', '.1f')} s"]
        if "friction_rad_s2" in fig:
            lines.append(f"dry friction: {fig['friction_rad_s2']:.5f} rad/s^2 (torque per unit "
                         f"inertia), {fig['loss_per_half_swing_deg']:.4f} deg lost per half swing")
    if d.get("g_m_s2") is not None:
        se = d.get("g_se_m_s2")
        lines.append(f"g = {d['g_m_s2']:.5f}" + (f" +- {se:.5f}" if se is not None else "")
                     + f" m/s^2 from the length {d['length_m']:g} m and T0")
    pm, dm, sm = d.get("period_model"), d.get("damping"), d.get("sensor")
    if pm:
        lines += ["", f"small-amplitude period T0 = {pm['T0_s']:.5f} +- {pm['T0_se_s']:.5f} s, "
                  f"L_eq = {pm['L_eq_m']:.5f} +- {pm['L_eq_se_m']:.5f} m, a_t polarity "
                  f"{pm['tangential_sign']:+d} (sensor {'inside' if pm['tangential_sign'] > 0 else 'beyond'}"
                  " the centre of oscillation)"]
        lines.append("  period at amplitude: " + ", ".join(
            f"{x['amplitude_deg']:.0f} deg {x['period_s']:.5f} s" for x in pm["period_at_amplitude"]))
    if dm:
        terms = [f"{k} {dm[v]:.5g}" + (f" +- {dm['se'][k]:.2g}" if k in dm["se"] else "")
                 for k, v in (("viscous", "viscous_per_s"), ("quadratic", "quadratic_per_rad"),
                              ("dry", "dry_rad_s2")) if dm[v]]
        lines.append(f"damping law: {dm['law']} ({', '.join(terms) or 'none'}; viscous in 1/s, "
                     "quadratic in 1/rad, dry in rad/s^2)")
    if sm:
        lines.append(f"sensor: gains {sm['gain_t']:.4f} (t), {sm['gain_n']:.4f} (n); "
                     f"misalignment {sm['misalignment_deg']:+.2f} deg; bias {sm['bias_t_m_s2']:+.4f}"
                     f" (t), {sm['bias_n_m_s2']:+.4f} (n) m/s^2; drift {sm['bias_drift_t_m_s2']:+.4f}, "
                     f"{sm['bias_drift_n_m_s2']:+.4f} m/s^2"
                     + (f", bend {sm['bias_bend_t_m_s2']:+.4f}, {sm['bias_bend_n_m_s2']:+.4f} m/s^2"
                        if "bias_bend_t_m_s2" in sm else "")
                     + f"; noise {sm['noise_t_m_s2']:.4f}, {sm['noise_n_m_s2']:.4f} m/s^2")
    runs = d.get("segments") if d.get("method") != "freeswing" else None
    if runs:
        lines += ["", f"runs: {len(runs)} (the tables above are the first's; each in the "
                  "JSON's segments)",
                  f"  {'#':>3} {'release [s]':>12} {'held [deg]':>11} {'stop [s]':>9} "
                  f"{'amplitudes':>10} {'first..last [deg]':>18} {'T [s]':>9} {'delta [1/s]':>12}"]
        for k, r in enumerate(runs, start=1):
            amps = [a["angle_deg"] for a in r["amplitudes"]]
            lines.append(
                f"  {k:>3} {_f(r['release_t'], '.3f'):>12} {_f(r['static_angle_deg'], '.2f'):>11} "
                f"{_f(r['stop_t'], '.2f'):>9} {len(amps):>10} "
                + (f"{amps[0]:8.2f}..{amps[-1]:<8.2f}" if amps else f"{'-':>18}")
                + f" {_f(r['period_s']['average'], '.5f'):>9} "
                f"{_f(r['delta_per_s']['average'], '.6f'):>12}")
    lines += ["", "cleaning: " + result.cleaning.summary()]
    lines += [f"warning: {w}" for w in d["warnings"]]
    return "\n".join(lines)
