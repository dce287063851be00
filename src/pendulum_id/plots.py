"""The paper's figures as PNG files (matplotlib, Agg; no display needed).

    fig6_accelerations.png    a_t and a_n with turning points and bottom passages (paper Fig. 6)
    fig7_angle.png            the angle course, modes shaded, the truth if given (Fig. 7)
    fig8_amplitudes.png       amplitude envelopes, measured vs predicted (Fig. 8)
    fig9_prediction_error.png absolute prediction error per period, eq. 6 (Fig. 9)
    fig10_relative_error.png  relative prediction error (Fig. 10)
    parameters.png            T and delta over time with error bars

matplotlib is imported only when a figure is drawn, so the core stays importable with numpy
and scipy alone. The figures are drawn on :class:`matplotlib.figure.Figure` objects (no pyplot,
no global state) and read only :meth:`Result.to_dict` keys and ``result.course``, so they keep
working when the result grows new fields.
"""

from __future__ import annotations

import io
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError, PendulumIdError

#: Figure size (inches) and resolution: 1100 x 550 pixels.
FIGSIZE = (11.0, 5.5)
DPI = 100
#: At most this many points of a raw signal are drawn (min/max per bucket beyond it).
MAX_POINTS = 20_000

MODE_NAMES = {-1: "held still (eq. 1)", 0: "mode 0: identifying", 1: "mode 1: from each amplitude",
              2: "mode 2: frozen parameters", 3: "stopped"}
MODE_COLOURS = {-1: "#bbbbbb", 0: "#f2d492", 1: "#a8d5a2", 2: "#9cc3e6", 3: "#d9b3e6"}

FIGURES = ("fig6_accelerations", "fig7_angle", "fig8_amplitudes", "fig9_prediction_error",
           "fig10_relative_error", "parameters")


def _matplotlib():
    """Import matplotlib (Agg) lazily; a missing install is a PendulumIdError."""
    try:
        import matplotlib
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise PendulumIdError("plots need matplotlib: pip install 'pendulum-id[plots]'") from None
    return matplotlib, Figure, FigureCanvasAgg


def _new_figure(nrows: int = 1, sharex: bool = False):
    _, Figure, FigureCanvasAgg = _matplotlib()
    fig = Figure(figsize=FIGSIZE, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, 1, sharex=sharex, squeeze=False)[:, 0]
    for ax in axes:
        ax.grid(True, alpha=0.3)
    return fig, list(axes)


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, metadata={"Software": None})
    return buf.getvalue()


def _title(d: dict, what: str) -> str:
    src = d.get("source") or "recording"
    return f"{what} - {Path(str(src)).name}, method {d.get('method', '?')}"


def _envelope(t: np.ndarray, y: np.ndarray, n: int = MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """Thin a long signal for drawing: min and max of each bucket, so peaks stay visible."""
    if len(t) <= n:
        return t, y
    k = len(t) // (n // 2)
    m = (len(t) // k) * k
    tb = t[:m].reshape(-1, k)
    yb = y[:m].reshape(-1, k)
    i_lo, i_hi = yb.argmin(axis=1), yb.argmax(axis=1)
    rows = np.arange(len(yb))
    first = np.minimum(i_lo, i_hi)
    second = np.maximum(i_lo, i_hi)
    tt = np.column_stack([tb[rows, first], tb[rows, second]]).ravel()
    yy = np.column_stack([yb[rows, first], yb[rows, second]]).ravel()
    return tt, yy


def _runs(mode: np.ndarray) -> list[tuple[int, int, int]]:
    """Contiguous runs of equal mode: (start index, end index exclusive, mode)."""
    if len(mode) == 0:
        return []
    edges = np.flatnonzero(np.diff(mode)) + 1
    starts = np.concatenate([[0], edges])
    ends = np.concatenate([edges, [len(mode)]])
    return [(int(s), int(e), int(mode[s])) for s, e in zip(starts, ends)]


def _shade_modes(ax, t: np.ndarray, mode: np.ndarray) -> None:
    seen: set[int] = set()
    for s, e, m in _runs(mode):
        t0 = t[s]
        t1 = t[e] if e < len(t) else t[-1]
        label = MODE_NAMES.get(m, f"mode {m}") if m not in seen else None
        seen.add(m)
        ax.axvspan(t0, t1, color=MODE_COLOURS.get(m, "#eeeeee"), alpha=0.35, lw=0, label=label)


def _truth_arrays(truth) -> tuple[np.ndarray, np.ndarray] | None:
    if truth is None:
        return None
    t = np.asarray(getattr(truth, "t", []), dtype=float)
    phi = np.asarray(getattr(truth, "phi", []), dtype=float)
    if len(t) == 0 or len(t) != len(phi) or not np.isfinite(phi).any():
        return None
    return t, np.degrees(phi)


# ----------------------------------------------------------------------------- the figures

def fig_accelerations(d: dict, recording, g: float) -> Any:
    """Paper Fig. 6: a_t and a_n with the turning points and bottom passages marked."""
    fig, (ax_t, ax_n) = _new_figure(2, sharex=True)
    t = np.asarray(recording.t, dtype=float)
    for ax, a, name, colour in ((ax_t, recording.a_t, "a_t (tangential)", "tab:blue"),
                                (ax_n, recording.a_n, "a_n (normal)", "tab:orange")):
        tt, aa = _envelope(t, np.asarray(a, dtype=float))
        ax.plot(tt, aa, lw=0.5, color=colour, label=f"{name}, measured")
    amps = d.get("amplitudes") or []
    if amps:
        ta = np.array([a["t"] for a in amps])
        an_tp = g * np.cos(np.radians([a["angle_deg"] for a in amps]))     # eq. 3 inverted
        ax_n.plot(ta, an_tp, "v", ms=4, color="tab:red", label="turning points (a_n minima)")
        at_tp = np.interp(ta, t, recording.a_t)
        ax_t.plot(ta, at_tp, "v", ms=4, color="tab:red", label="turning points")
    bps = d.get("bottom_passages") or []
    if bps:
        tb = np.array([b["t"] for b in bps])
        an_b = np.interp(tb, t, recording.a_n)
        ax_n.plot(tb, an_b, "^", ms=4, color="tab:green", label="bottom passages (a_n maxima)")
        ax_t.plot(tb, np.interp(tb, t, recording.a_t), "^", ms=4, color="tab:green",
                  label="bottom passages")
    ax_t.set_ylabel("a_t [m/s²]")
    ax_n.set_ylabel("a_n [m/s²]")
    ax_n.set_xlabel("t [s]")
    ax_t.set_title(_title(d, "Accelerations (paper Fig. 6)"))
    for ax in (ax_t, ax_n):
        ax.legend(loc="upper right", fontsize=8)
    return fig


def fig_angle(d: dict, course, truth=None) -> Any:
    """Paper Fig. 7: the angle course with the modes shaded, and the truth if known."""
    fig, (ax,) = _new_figure()
    t = np.asarray(course.t, dtype=float)
    phi = np.degrees(np.asarray(course.phi, dtype=float))
    _shade_modes(ax, t, np.asarray(course.mode))
    tr = _truth_arrays(truth)
    if tr is not None:
        tt, pp = _envelope(*tr)
        ax.plot(tt, pp, lw=0.8, color="black", alpha=0.6, label="truth (simulator)")
    ax.plot(t, phi, lw=0.9, color="tab:blue", label="phi, identified course")
    amps = d.get("amplitudes") or []
    if amps:
        ax.plot([a["t"] for a in amps], [a["angle_deg"] for a in amps], ".", ms=4,
                color="tab:red", label="measured amplitudes (eq. 3)")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("phi [deg]  (> 0: left)")
    ax.set_title(_title(d, "Angle course (paper Fig. 7)"))
    ax.legend(loc="upper right", fontsize=8, ncols=2)
    return fig


def fig_amplitudes(d: dict) -> Any:
    """Paper Fig. 8: amplitude envelopes, measured vs predicted, left and right."""
    fig, (ax,) = _new_figure()
    amps = d.get("amplitudes") or []
    left = [(a["t"], a["angle_deg"]) for a in amps if a["angle_deg"] > 0]
    right = [(a["t"], a["angle_deg"]) for a in amps if a["angle_deg"] <= 0]
    for pts, label, colour in ((left, "measured, left (phi > 0)", "tab:red"),
                               (right, "measured, right (phi < 0)", "tab:blue")):
        if pts:
            ax.plot(*zip(*pts), "o-", ms=3, lw=0.8, color=colour, label=label)
    preds = [p for p in d.get("predictions") or [] if p.get("predicted_deg") is not None]
    if preds:
        ax.plot([p["t"] for p in preds], [p["predicted_deg"] for p in preds], "x", ms=5,
                color="black", label="predicted (phi_maxP)")
    t1 = d.get("table1")
    if t1 and t1.get("reached_mode2"):
        ax.axvline(t1["t"], color="grey", ls="--", lw=1, label="switch to mode 2")
    ax.axhline(0.0, color="black", lw=0.5)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("amplitude [deg]  (> 0: left)")
    ax.set_title(_title(d, "Amplitude envelopes, measured vs predicted (paper Fig. 8)"))
    ax.legend(loc="upper right", fontsize=8)
    return fig


def _prediction_arrays(d: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    preds = [p for p in d.get("predictions") or []
             if p.get("error_deg") is not None and p.get("measured_deg") is not None]
    t = np.array([p["t"] for p in preds], dtype=float)
    err = np.array([p["error_deg"] for p in preds], dtype=float)
    meas = np.array([p["measured_deg"] for p in preds], dtype=float)
    mode = np.array([p.get("mode", 1) for p in preds], dtype=int)
    return t, err, meas, mode


def fig_prediction_error(d: dict) -> Any:
    """Paper Fig. 9: the absolute prediction error of each predicted amplitude (eq. 6)."""
    fig, (ax,) = _new_figure()
    t, err, _, mode = _prediction_arrays(d)
    for m in sorted(set(mode.tolist())):
        sel = mode == m
        ax.vlines(t[sel], 0.0, err[sel], color=MODE_COLOURS.get(m, "grey"), lw=1.2)
        ax.plot(t[sel], err[sel], "o", ms=3, color="black" if m == 1 else "tab:blue",
                label=f"{MODE_NAMES.get(m, m)} ({int(sel.sum())})")
    if len(err):
        sel = mode == 1 if (mode == 1).any() else np.ones(len(err), bool)
        mean = float(err[sel].mean())
        ax.axhline(mean, color="tab:red", lw=1, ls="--",
                   label=f"mean {'mode 1 ' if (mode == 1).any() else ''}{mean:+.3f} deg")
    ax.axhline(0.0, color="black", lw=0.5)
    ax.set_xlabel("t [s] (time of the measured amplitude)")
    ax.set_ylabel("prediction error dphi [deg]")
    ax.set_title(_title(d, "Absolute prediction error per period, eq. 6 (paper Fig. 9)"))
    ax.legend(loc="upper right", fontsize=8)
    return fig


def fig_relative_error(d: dict, min_amplitude_deg: float = 1.0) -> Any:
    """Paper Fig. 10: prediction error relative to the measured amplitude (%)."""
    fig, (ax,) = _new_figure()
    t, err, meas, mode = _prediction_arrays(d)
    ok = np.abs(meas) >= min_amplitude_deg
    rel = np.full(len(err), np.nan)
    rel[ok] = 100.0 * err[ok] / np.abs(meas[ok])
    for m in sorted(set(mode.tolist())):
        sel = (mode == m) & ok
        if sel.any():
            ax.plot(t[sel], rel[sel], "o-", ms=3, lw=0.7,
                    color="black" if m == 1 else "tab:blue",
                    label=f"{MODE_NAMES.get(m, m)}")
    ax.axhline(0.0, color="black", lw=0.5)
    ax.set_xlabel("t [s] (time of the measured amplitude)")
    ax.set_ylabel("relative error dphi / |phi_maxS| [%]")
    ax.set_title(_title(d, f"Relative prediction error, amplitudes >= {min_amplitude_deg:g} deg"
                           " (paper Fig. 10)"))
    if ok.any():
        ax.legend(loc="upper left", fontsize=8)
    else:
        ax.text(0.5, 0.5, "no predictions", transform=ax.transAxes, ha="center")
    return fig


def _binned(t: np.ndarray, v: np.ndarray, per_bin: int) -> tuple[np.ndarray, ...]:
    """Means and standard deviations of consecutive groups of ``per_bin`` values."""
    n = len(v)
    if n == 0:
        return np.empty(0), np.empty(0), np.empty(0)
    groups = [slice(i, min(i + per_bin, n)) for i in range(0, n, per_bin)]
    tm = np.array([t[s].mean() for s in groups])
    vm = np.array([v[s].mean() for s in groups])
    vs = np.array([v[s].std(ddof=1) if s.stop - s.start > 1 else 0.0 for s in groups])
    return tm, vm, vs


def fig_parameters(d: dict, per_bin: int = 5) -> Any:
    """T and delta over time: per-side means of ``per_bin`` periods with +-1 std error bars."""
    fig, (ax_T, ax_d) = _new_figure(2, sharex=True)
    periods = d.get("periods") or []
    for side, colour, off in (("left", "tab:red", -0.1), ("right", "tab:blue", 0.1)):
        ps = [p for p in periods if p.get("side") == side]
        if not ps:
            continue
        t = np.array([p["t"] for p in ps], dtype=float)
        T = np.array([p["period_s"] for p in ps], dtype=float)
        dl = np.array([np.nan if p.get("delta_per_s") is None else p["delta_per_s"]
                       for p in ps], dtype=float)
        ax_T.plot(t, T, ".", ms=2, color=colour, alpha=0.4)
        tm, vm, vs = _binned(t, T, per_bin)
        ax_T.errorbar(tm + off, vm, yerr=vs, fmt="o", ms=3, capsize=2, color=colour,
                      label=f"{side}: mean of {per_bin} periods ± 1 std")
        fin = np.isfinite(dl)
        ax_d.plot(t[fin], dl[fin], ".", ms=2, color=colour, alpha=0.4)
        tm, vm, vs = _binned(t[fin], dl[fin], per_bin)
        ax_d.errorbar(tm + off, vm, yerr=vs, fmt="o", ms=3, capsize=2, color=colour,
                      label=f"{side}: mean of {per_bin} periods ± 1 std")
    for ax, key, unit in ((ax_T, "period_s", "s"), (ax_d, "delta_per_s", "1/s")):
        avg = (d.get(key) or {}).get("average")
        if avg is not None:
            ax.axhline(avg, color="black", ls="--", lw=1,
                       label=f"Table 2 average {avg:.5g} {unit}")
        ax.legend(loc="upper right", fontsize=8)
    ax_T.set_ylabel("period T [s]")
    ax_d.set_ylabel("damping delta [1/s]")
    ax_d.set_xlabel("t [s] (first amplitude of each period)")
    ax_T.set_title(_title(d, "Identified parameters over time (dots: single periods)"))
    return fig


# ----------------------------------------------------------------------------- entry points

def render_figures(result, truth=None, recording=None) -> dict[str, bytes]:
    """Draw every figure; returns {name: PNG bytes}. Fig. 6 needs the ``recording``.

    Parameters
    ----------
    result : Result
    truth : Truth, path-like or None
        The simulator's truth (:func:`pendulum_id.simulate.load_truth` is used on a path);
        drawn in Fig. 7.
    recording : Recording or None
        The analysed recording; without it Fig. 6 (the accelerations) is left out.
    """
    if isinstance(truth, (str, os.PathLike)):
        from .simulate import load_truth
        truth = load_truth(truth)
    d = result.to_dict()
    g = float(getattr(result.config, "g", 9.80665))
    makers: list[tuple[str, Callable[[], Any]]] = []
    if recording is not None and len(recording.t):
        makers.append(("fig6_accelerations", lambda: fig_accelerations(d, recording, g)))
    makers += [("fig7_angle", lambda: fig_angle(d, result.course, truth)),
               ("fig8_amplitudes", lambda: fig_amplitudes(d)),
               ("fig9_prediction_error", lambda: fig_prediction_error(d)),
               ("fig10_relative_error", lambda: fig_relative_error(d)),
               ("parameters", lambda: fig_parameters(d))]
    out = {}
    for name, make in makers:
        fig = make()
        out[name] = _png(fig)
        fig.clear()
    return out


def _write_bytes(path: Path, data: bytes) -> None:
    """Write to a temporary file in the same folder, then rename: never a half-written file."""
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise InputError(f"{path}: cannot write: {exc.strerror or exc}") from None
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise InputError(f"{path}: cannot write: {exc.strerror or exc}") from None
        raise


def plot_result(result, folder: str | os.PathLike, truth=None, recording=None) -> list[Path]:
    """Write the figures as PNG files into ``folder`` (created if missing).

    Every figure is drawn in memory first, then each file is written to a temporary name and
    renamed, so a failure leaves no half-written PNG behind.

    Returns
    -------
    list of Path
        The files written, in the order of :data:`FIGURES`.
    """
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{folder}: cannot create the plots folder: "
                         f"{exc.strerror or exc}") from None
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder")
    figures = render_figures(result, truth=truth, recording=recording)
    paths = []
    for name, data in figures.items():
        path = folder / f"{name}.png"
        _write_bytes(path, data)
        paths.append(path)
    return paths


def _isfinite(x) -> bool:
    return x is not None and isinstance(x, (int, float)) and math.isfinite(x)
