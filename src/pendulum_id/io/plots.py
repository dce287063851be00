"""The paper's figures as PNG files (matplotlib, Agg; no display needed).

    fig6_accelerations.png    a_t and a_n with turning points and bottom passages (paper Fig. 6)
    fig7_angle.png            the angle course, modes shaded, the truth if given (Fig. 7)
    fig8_amplitudes.png       amplitude envelopes, measured vs predicted (Fig. 8)
    fig9_prediction_error.png absolute prediction error per period, eq. 6 (Fig. 9)
    fig10_relative_error.png  relative prediction error (Fig. 10)
    parameters.png            T and delta over time with error bars

Both methods give the same six figures. With the improved method (``method == "improved"``)
they show what it knows beyond the paper's: Fig. 6 the fitted sensor model applied to the
estimated motion over the measured accelerations, Fig. 7 the estimated angle at every sample,
Figs. 8-10 the amplitudes and prediction errors with their standard errors as error bars, and
the parameters figure T and delta of every period with +-1 standard error and the fitted model
(T(A) from T0, delta(A) from the damping law) at the period's amplitude.

matplotlib is imported only when a figure is drawn, so the core stays importable with numpy
and scipy alone. The figures are drawn on :class:`matplotlib.figure.Figure` objects (no pyplot,
no global state) and read only :meth:`Result.to_dict` keys and ``result.course``, so they keep
working when the result grows new fields; every key of the improved method is optional.
"""

from __future__ import annotations

import io
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from pendulum_id.core.errors import InputError, PendulumIdError
from pendulum_id.core.physics import bend_basis
from pendulum_id.io.sinks import StagedOutputs
from pendulum_id.methods.eomfit.damping import delta_at
from pendulum_id.methods.eomfit.motion import DampingLaw, period_at_amplitude
from pendulum_id.sim.simulate import load_truth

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


def _improved(d: dict) -> bool:
    return d.get("method") == "improved"


def _threshold(d: dict) -> float:
    thr = (d.get("settings") or {}).get("mode1_threshold_deg")
    return float(thr) if isinstance(thr, (int, float)) else 10.0


def mode_names(d: dict) -> dict[int, str]:
    """What each mode of the course means for the method of ``d``."""
    if d.get("method") == "freeswing":
        thr = _threshold(d)
        return {1: f"amplitude >= {thr:g} deg", 2: f"amplitude < {thr:g} deg"}
    if not _improved(d):
        return MODE_NAMES
    thr = _threshold(d)
    return {-1: "held still before the release", 0: "mode 0: the first two periods",
            1: f"mode 1: amplitude >= {thr:g} deg", 2: f"mode 2: amplitude < {thr:g} deg",
            3: "stopped"}


def _floats(values, n: int | None = None) -> np.ndarray | None:
    """A list of numbers (None -> NaN) as an array; None if missing or not ``n`` long."""
    if not isinstance(values, (list, tuple)) or (n is not None and len(values) != n):
        return None
    return np.array([np.nan if v is None else float(v) for v in values], dtype=float)


def amplitude_se(d: dict) -> np.ndarray | None:
    """Standard errors (deg) of the amplitudes, one per entry of ``d["amplitudes"]``."""
    amps = d.get("amplitudes") or []
    return _floats((d.get("uncertainties") or {}).get("amplitudes_se_deg"), len(amps))


def _se_text(se: np.ndarray | None, unit: str) -> str:
    """' ± 1 SE (median 0.07 deg)' for a legend, '' without standard errors."""
    if se is None or not np.isfinite(se).any():
        return ""
    return f" ± 1 SE (median {float(np.nanmedian(se)):.2g} {unit})"


def _errorbar(ax, t, v, se, **kw) -> None:
    """Points with error bars where the standard errors are known, plain points otherwise."""
    if se is not None and np.isfinite(se).any():
        ax.errorbar(t, v, yerr=np.where(np.isfinite(se), se, 0.0), capsize=2, elinewidth=0.8,
                    **kw)
    else:
        fmt = kw.pop("fmt", "o")
        for key in ("ecolor", "capsize", "elinewidth"):
            kw.pop(key, None)
        ax.plot(t, v, fmt, **kw)


def _matplotlib():
    """Import matplotlib (Agg) lazily; a missing install is a PendulumIdError."""
    try:
        import matplotlib
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise PendulumIdError("plots need matplotlib: pip install 'pendulum-id[plots]'") from None
    return matplotlib, Figure, FigureCanvasAgg


def _new_figure(nrows: int = 1, sharex: bool = False, height_ratios=None):
    _, Figure, FigureCanvasAgg = _matplotlib()
    fig = Figure(figsize=FIGSIZE, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, 1, sharex=sharex, squeeze=False,
                        height_ratios=height_ratios)[:, 0]
    for ax in axes:
        ax.grid(True, alpha=0.3)
    return fig, list(axes)


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, metadata={"Software": None})
    return buf.getvalue()


def _legend(ax, empty: str = "nothing to show yet") -> None:
    """The legend outside the axes, on the right, so it never hides data; an axes without
    data says so instead."""
    handles, labels = ax.get_legend_handles_labels()
    if not handles:
        ax.text(0.5, 0.5, empty, transform=ax.transAxes, ha="center", va="center",
                color="grey")
        return
    ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8,
              borderaxespad=0.0)


def _title(d: dict, what: str) -> str:
    src = d.get("source") or "recording"
    return f"{what} - {Path(str(src)).name}, method {d.get('method', '?')}"


def _envelope(t: np.ndarray, y: np.ndarray, n: int = MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """Thin a long signal for drawing: min and max of each bucket, so peaks stay visible."""
    if len(t) <= n:
        return t, y
    k = -(-len(t) // (n // 2))
    m = (len(t) // k) * k
    tb = t[:m].reshape(-1, k)
    yb = y[:m].reshape(-1, k)
    nan = np.isnan(yb)                  # a bucket of NaN (no angle yet) stays a gap
    i_lo = np.where(nan, np.inf, yb).argmin(axis=1)
    i_hi = np.where(nan, -np.inf, yb).argmax(axis=1)
    rows = np.arange(len(yb))
    first = np.minimum(i_lo, i_hi)
    second = np.maximum(i_lo, i_hi)
    tt = np.column_stack([tb[rows, first], tb[rows, second]]).ravel()
    yy = np.column_stack([yb[rows, first], yb[rows, second]]).ravel()
    return np.concatenate([tt, t[m:]]), np.concatenate([yy, y[m:]])


def _runs(mode: np.ndarray) -> list[tuple[int, int, int]]:
    """Contiguous runs of equal mode: (start index, end index exclusive, mode)."""
    if len(mode) == 0:
        return []
    edges = np.flatnonzero(np.diff(mode)) + 1
    starts = np.concatenate([[0], edges])
    ends = np.concatenate([edges, [len(mode)]])
    return [(int(s), int(e), int(mode[s])) for s, e in zip(starts, ends)]


def _shade_modes(ax, t: np.ndarray, mode: np.ndarray, names: dict = MODE_NAMES) -> None:
    seen: set[int] = set()
    for s, e, m in _runs(mode):
        t0 = t[s]
        t1 = t[e] if e < len(t) else t[-1]
        label = names.get(m, f"mode {m}") if m not in seen else None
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

def model_accelerations(d: dict, course, g: float):
    """The improved method's fitted model of the readings along the course:
    ``M (r eps + g sin phi, r omega^2 + g cos phi) + b + drift`` (the sensor model applied to
    the estimated motion); None without a sensor model or a radius."""
    sensor, r = d.get("sensor"), d.get("radius_m")
    if not isinstance(sensor, dict) or not isinstance(r, (int, float)) or course is None:
        return None
    try:
        m = np.array([[sensor["gain_t"], sensor["cross_t_from_n"]],
                      [sensor["cross_n_from_t"], sensor["gain_n"]]], dtype=float)
        b = np.array([sensor["bias_t_m_s2"], sensor["bias_n_m_s2"]], dtype=float)
        drift = np.array([sensor.get("bias_drift_t_m_s2") or 0.0,
                          sensor.get("bias_drift_n_m_s2") or 0.0], dtype=float)
        bend = np.array([sensor.get("bias_bend_t_m_s2") or 0.0,
                         sensor.get("bias_bend_n_m_s2") or 0.0], dtype=float)
    except (KeyError, TypeError, ValueError):
        return None
    t = np.asarray(course.t, dtype=float)
    if len(t) == 0 or not np.isfinite(m).all() or not np.isfinite(b).all():
        return None
    phi = np.asarray(course.phi, dtype=float)
    om = np.asarray(course.omega, dtype=float)
    eps = np.asarray(course.epsilon, dtype=float)
    f_t = r * eps + g * np.sin(phi)
    f_n = r * om ** 2 + g * np.cos(phi)
    t0, t1 = d.get("t_start"), d.get("t_end")
    if isinstance(t0, (int, float)) and isinstance(t1, (int, float)) and t1 > t0:
        s = (t - 0.5 * (t0 + t1)) / (0.5 * (t1 - t0))   # the drift over the whole recording
    else:
        s = np.zeros(len(t))
    drift = np.where(np.isfinite(drift), drift, 0.0)
    bend = np.where(np.isfinite(bend), bend, 0.0)
    u = bend_basis(s)
    y_t = m[0, 0] * f_t + m[0, 1] * f_n + b[0] + 0.5 * drift[0] * s + bend[0] * u
    y_n = m[1, 0] * f_t + m[1, 1] * f_n + b[1] + 0.5 * drift[1] * s + bend[1] * u
    return t, y_t, y_n


def _zero_crossings(course) -> np.ndarray:
    """Times the estimated angle passes through zero while swinging (modes 0-2)."""
    t = np.asarray(course.t, dtype=float)
    phi = np.asarray(course.phi, dtype=float)
    mode = np.asarray(course.mode)
    ok = (mode >= 0) & (mode <= 2) & np.isfinite(phi)
    i = np.flatnonzero(ok[:-1] & ok[1:] & (np.sign(phi[:-1]) * np.sign(phi[1:]) < 0))
    if not len(i):
        return np.empty(0)
    w = phi[i] / (phi[i] - phi[i + 1])
    return t[i] + w * (t[i + 1] - t[i])


#: Fig. 6 scales a_t on these percentiles of the swing (a spike does not set the scale) ...
SWING_PERCENTILES = (0.1, 99.9)
#: ... widened by this share of their span on each side.
SWING_MARGIN = 0.08


def tangential_limits(d: dict, recording) -> tuple[float, float, bool]:
    """Fig. 6's a_t axis: limits from the swing after the release, and whether the rest
    before the release lies outside them (it is then clipped, and the figure says so).

    The rest before a release at 30 deg reads a_t = -4.9 m/s^2 where a swing of a sensor near
    the centre of oscillation spans +-0.4 m/s^2: scaled on all samples, the swing would be a
    flat line.

    Returns
    -------
    lo, hi : float
        The axis limits (m/s^2).
    clipped : bool
        True if samples before the release fall outside them.
    """
    t = np.asarray(recording.t, dtype=float)
    a = np.asarray(recording.a_t, dtype=float)
    release = d.get("release_t")
    swing = np.isfinite(a)
    if isinstance(release, (int, float)) and math.isfinite(release):
        after = swing & (t > release)
        if after.sum() >= 10:
            swing = after
    if not swing.any():
        return -1.0, 1.0, False
    lo, hi = np.percentile(a[swing], SWING_PERCENTILES)
    pad = max(SWING_MARGIN * (hi - lo), 1e-3)
    lo, hi = float(lo - pad), float(hi + pad)
    rest = a[np.isfinite(a) & ~swing]
    clipped = bool(len(rest) and ((rest < lo) | (rest > hi)).any())
    return lo, hi, clipped


def fig_accelerations(d: dict, recording, g: float, course=None) -> Any:
    """Paper Fig. 6: a_t and a_n with the turning points and bottom passages marked.

    With the improved method (and its ``course``), the fitted model of the readings is drawn
    over the measured ones, and the bottom passages are where the estimated angle is zero.
    """
    fig, (ax_t, ax_n) = _new_figure(2, sharex=True)
    t = np.asarray(recording.t, dtype=float)
    for ax, a, name, colour in ((ax_t, recording.a_t, "a_t (tangential)", "tab:blue"),
                                (ax_n, recording.a_n, "a_n (normal)", "tab:orange")):
        tt, aa = _envelope(t, np.asarray(a, dtype=float))
        ax.plot(tt, aa, lw=0.5, color=colour, label=f"{name}, measured")
    model = model_accelerations(d, course, g) if _improved(d) else None
    if model is not None:
        tm, y_t, y_n = model
        for ax, y in ((ax_t, y_t), (ax_n, y_n)):
            ax.plot(*_envelope(tm, y), lw=0.6, color="black", alpha=0.8,
                    label="fitted model (sensor model of the estimated motion)")
    amps = d.get("amplitudes") or []
    if amps:
        ta = np.array([a["t"] for a in amps])
        an_tp = g * np.cos(np.radians([a["angle_deg"] for a in amps]))     # eq. 3 inverted
        what = "fitted turning points" if _improved(d) else "turning points (a_n minima)"
        ax_n.plot(ta, an_tp, "v", ms=4, color="tab:red", label=what)
        at_tp = np.interp(ta, t, recording.a_t)
        ax_t.plot(ta, at_tp, "v", ms=4, color="tab:red",
                  label="fitted turning points" if _improved(d) else "turning points")
    bps = d.get("bottom_passages") or []
    if bps:
        tb = np.array([b["t"] for b in bps])
        label_n, label_t = "bottom passages (a_n maxima)", "bottom passages"
    elif _improved(d) and course is not None:
        tb = _zero_crossings(course)
        label_n = label_t = "bottom passages (estimated phi = 0)"
    else:
        tb = np.empty(0)
    if len(tb):
        ax_n.plot(tb, np.interp(tb, t, recording.a_n), "^", ms=4, color="tab:green",
                  label=label_n)
        ax_t.plot(tb, np.interp(tb, t, recording.a_t), "^", ms=4, color="tab:green",
                  label=label_t)
    lo, hi, clipped = tangential_limits(d, recording)
    ax_t.set_ylim(lo, hi)
    if clipped:
        rest = np.asarray(recording.a_t, dtype=float)[t <= d["release_t"]]
        ax_t.text(0.01, 0.03, f"a_t scaled on the swing: the rest before the release "
                  f"(a_t ≈ {np.median(rest):.2f} m/s²) is off the scale",
                  transform=ax_t.transAxes, fontsize=8, color="0.3")
    ax_t.set_ylabel("a_t [m/s²]")
    ax_n.set_ylabel("a_n [m/s²]")
    ax_n.set_xlabel("t [s]")
    what = ("Accelerations and the fitted model" if model is not None
            else "Accelerations (paper Fig. 6)")
    ax_t.set_title(_title(d, what))
    for ax in (ax_t, ax_n):
        _legend(ax)
    return fig


def fig_angle(d: dict, course, truth=None) -> Any:
    """Paper Fig. 7: the angle course with the modes shaded; with the truth, also the error.

    The improved method's course is the estimated angle at every sample; its turning points
    are drawn with +-1 standard error.
    """
    tr = _truth_arrays(truth)
    if tr is None:
        fig, (ax,) = _new_figure()
    else:
        fig, (ax, ax_e) = _new_figure(2, sharex=True, height_ratios=(3, 1))
    improved = _improved(d)
    t = np.asarray(course.t, dtype=float)
    phi = np.degrees(np.asarray(course.phi, dtype=float))
    _shade_modes(ax, t, np.asarray(course.mode), mode_names(d))
    ax.plot(*_envelope(t, phi), lw=0.9, color="tab:blue",
            label="phi, estimated at every sample" if improved else "phi, identified course")
    if tr is not None:
        tt, pp = _envelope(*tr)
        ax.plot(tt, pp, lw=0.6, ls="--", color="black", label="truth (simulator)")
        err = phi - np.interp(t, *tr)
        fin = err[np.isfinite(err)]
        rms = f", RMS {np.sqrt(np.mean(fin ** 2)):.2g} deg" if len(fin) else ""
        ax_e.plot(*_envelope(t, err), lw=0.7, color="tab:purple", label=f"phi - truth{rms}")
        ax_e.axhline(0.0, color="black", lw=0.5)
        ax_e.set_ylabel("error [deg]")
        ax_e.set_xlabel("t [s]")
        _legend(ax_e)
    else:
        ax.set_xlabel("t [s]")
    amps = d.get("amplitudes") or []
    if amps:
        ta = [a["t"] for a in amps]
        va = [a["angle_deg"] for a in amps]
        if improved:
            se = amplitude_se(d)
            _errorbar(ax, ta, va, se, fmt=".", ms=4, color="tab:red",
                      label="fitted amplitudes" + _se_text(se, "deg"))
        else:
            label = ("measured amplitudes (peaks)" if d.get("method") == "freeswing"
                     else "measured amplitudes (eq. 3)")
            ax.plot(ta, va, ".", ms=4, color="tab:red", label=label)
    ax.set_ylabel("phi [deg]  (> 0: left)")
    ax.set_title(_title(d, "Estimated angle course (fitted equation of motion)" if improved
                        else "Angle course (free swing)" if d.get("method") == "freeswing"
                        else "Angle course (paper Fig. 7)"))
    _legend(ax)
    return fig


def fig_amplitudes(d: dict) -> Any:
    """Paper Fig. 8: amplitude envelopes, measured vs predicted, left and right.

    With the improved method the amplitudes carry +-1 standard error, the predictions are the
    next turning point of the fitted motion through the amplitude before, and a lower panel
    shows each amplitude's standard error (too small to see against the amplitude).
    """
    improved = _improved(d)
    amps = d.get("amplitudes") or []
    se = amplitude_se(d) if improved else None
    if se is not None:
        fig, (ax, ax_se) = _new_figure(2, sharex=True, height_ratios=(3, 1))
    else:
        fig, (ax,) = _new_figure()
    for side, label, colour in ((1, "left (phi > 0)", "tab:red"),
                                (-1, "right (phi < 0)", "tab:blue")):
        idx = [i for i, a in enumerate(amps) if (a["angle_deg"] > 0) == (side > 0)]
        if not idx:
            continue
        t = [amps[i]["t"] for i in idx]
        v = [amps[i]["angle_deg"] for i in idx]
        if se is not None:
            _errorbar(ax, t, v, se[idx], fmt="o-", ms=3, lw=0.8, color=colour,
                      label=f"measured (fitted), {label} ± 1 SE")
            ax_se.plot(t, se[idx], "o-", ms=3, lw=0.8, color=colour, label=label)
        else:
            ax.plot(t, v, "o-", ms=3, lw=0.8, color=colour,
                    label=f"measured (fitted), {label}" if improved else f"measured, {label}")
    preds = [p for p in d.get("predictions") or [] if p.get("predicted_deg") is not None]
    if preds:
        ax.plot([p["t"] for p in preds], [p["predicted_deg"] for p in preds], "x", ms=5,
                color="black", label="predicted by the fitted motion" if improved
                else "predicted (phi_maxP)")
    t1 = d.get("table1")
    if t1 and t1.get("reached_mode2"):
        ax.axvline(t1["t"], color="grey", ls="--", lw=1,
                   label=f"first amplitude < {_threshold(d):g} deg" if improved
                   else "switch to mode 2")
    ax.axhline(0.0, color="black", lw=0.5)
    ax.set_ylabel("amplitude [deg]  (> 0: left)")
    ax.set_title(_title(d, "Amplitude envelopes, measured vs predicted (paper Fig. 8)"))
    _legend(ax)
    if se is not None:
        ax_se.set_ylabel("SE [deg]")
        ax_se.set_ylim(bottom=0.0)
        ax_se.set_xlabel("t [s]")
        _legend(ax_se)
    else:
        ax.set_xlabel("t [s]")
    return fig


def _prediction_arrays(d: dict) -> tuple[np.ndarray, ...]:
    """Time, error, measured amplitude, mode and the measured amplitude's standard error
    (NaN where unknown) of every prediction."""
    preds = [p for p in d.get("predictions") or []
             if p.get("error_deg") is not None and p.get("measured_deg") is not None]
    t = np.array([p["t"] for p in preds], dtype=float)
    err = np.array([p["error_deg"] for p in preds], dtype=float)
    meas = np.array([p["measured_deg"] for p in preds], dtype=float)
    mode = np.array([p.get("mode", 1) for p in preds], dtype=int)
    se = np.full(len(preds), np.nan)
    amp_se = amplitude_se(d)
    if amp_se is not None and len(preds):
        ta = np.array([a["t"] for a in d.get("amplitudes") or []], dtype=float)
        j = np.clip(np.searchsorted(ta, t), 0, len(ta) - 1)
        near = np.abs(ta[j] - t) < 1e-6
        se[near] = amp_se[j[near]]
    return t, err, meas, mode, se


def _prediction_labels(d: dict) -> dict[int, str]:
    if _improved(d):
        thr = _threshold(d)
        return {1: f"from an amplitude >= {thr:g} deg", 2: f"from an amplitude < {thr:g} deg"}
    return MODE_NAMES


def fig_prediction_error(d: dict) -> Any:
    """Paper Fig. 9: the absolute prediction error of each predicted amplitude (eq. 6)."""
    fig, (ax,) = _new_figure()
    t, err, _, mode, se = _prediction_arrays(d)
    names = _prediction_labels(d)
    for m in sorted(set(mode.tolist())):
        sel = mode == m
        colour = "black" if m == 1 else "tab:blue"
        ax.vlines(t[sel], 0.0, err[sel], color=MODE_COLOURS.get(m, "grey"), lw=1.2)
        _errorbar(ax, t[sel], err[sel], se[sel] if np.isfinite(se[sel]).any() else None,
                  fmt="o", ms=3, color=colour, ecolor="grey",
                  label=f"{names.get(m, m)} ({int(sel.sum())})")
    if np.isfinite(se).any():
        ax.plot([], [], " ", label="bars: ± 1 SE of the measured amplitude")
    if len(err):
        sel = mode == 1 if (mode == 1).any() else np.ones(len(err), bool)
        mean = float(err[sel].mean())
        ax.axhline(mean, color="tab:red", lw=1, ls="--",
                   label=f"mean {'mode 1 ' if (mode == 1).any() else ''}{mean:+.3g} deg")
    ax.axhline(0.0, color="black", lw=0.5)
    ax.set_xlabel("t [s] (time of the measured amplitude)")
    ax.set_ylabel("prediction error dphi [deg]")
    ax.set_title(_title(d, "Prediction error of the fitted motion, eq. 6 (paper Fig. 9)"
                        if _improved(d) else
                        "Absolute prediction error per period, eq. 6 (paper Fig. 9)"))
    _legend(ax)
    return fig


def fig_relative_error(d: dict, min_amplitude_deg: float = 1.0) -> Any:
    """Paper Fig. 10: prediction error relative to the measured amplitude (%)."""
    fig, (ax,) = _new_figure()
    t, err, meas, mode, se = _prediction_arrays(d)
    names = _prediction_labels(d)
    ok = np.abs(meas) >= min_amplitude_deg
    rel = np.full(len(err), np.nan)
    rel[ok] = 100.0 * err[ok] / np.abs(meas[ok])
    rel_se = np.full(len(err), np.nan)
    rel_se[ok] = 100.0 * se[ok] / np.abs(meas[ok])
    for m in sorted(set(mode.tolist())):
        sel = (mode == m) & ok
        if sel.any():
            s = rel_se[sel]
            _errorbar(ax, t[sel], rel[sel], s if np.isfinite(s).any() else None, fmt="o-",
                      ms=3, lw=0.7, color="black" if m == 1 else "tab:blue", ecolor="grey",
                      label=f"{names.get(m, m)}" + _se_text(s if np.isfinite(s).any()
                                                             else None, "%"))
    ax.axhline(0.0, color="black", lw=0.5)
    ax.set_xlabel("t [s] (time of the measured amplitude)")
    ax.set_ylabel("relative error dphi / |phi_maxS| [%]")
    ax.set_title(_title(d, f"Relative prediction error, amplitudes >= {min_amplitude_deg:g} deg"
                           " (paper Fig. 10)"))
    _legend(ax, "no predictions yet")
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


def period_uncertainties(d: dict) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Standard errors of each period's T (s) and delta (1/s), from the improved method's
    uncertainties: T from ``periods_se_s``, delta by propagating the two amplitudes' errors
    (delta = ln(|A2|/|A1|)/T). None where the result has no uncertainties."""
    periods = d.get("periods") or []
    if not periods:
        return None, None
    unc = d.get("uncertainties") or {}
    se_T = _floats(unc.get("periods_se_s"), len(periods))
    se_d = None
    amp_se = amplitude_se(d)
    if amp_se is not None:
        amps = d.get("amplitudes") or []
        index = {a["t"]: i for i, a in enumerate(amps)}
        se_d = np.full(len(periods), np.nan)
        for k, p in enumerate(periods):
            i = index.get(p["t"])
            if i is None or i + 2 >= len(amps) or not p.get("period_s"):
                continue
            a1, a2 = abs(amps[i]["angle_deg"]), abs(amps[i + 2]["angle_deg"])
            if a1 > 0 and a2 > 0:
                se_d[k] = math.hypot(amp_se[i] / a1, amp_se[i + 2] / a2) / p["period_s"]
    return se_T, se_d


def model_curves(d: dict, amplitude_deg: np.ndarray) -> tuple[np.ndarray | None, ...]:
    """T and delta the improved method's fitted model gives at each amplitude (deg): T(A)
    from T0 (exact, 4 K(sin^2(A/2))/omega0) and delta(A) from the damping law; failing the
    model's functions, interpolated in the result's tables. (None, None) without a model."""
    pm = d.get("period_model") or {}
    w0 = pm.get("omega0_rad_s")
    if not isinstance(w0, (int, float)) or not w0 > 0:
        return None, None
    a = np.radians(np.abs(np.asarray(amplitude_deg, dtype=float)))
    T = delta = None
    try:
        T = np.asarray(period_at_amplitude(a, float(w0)), dtype=float)
    except Exception:                           # noqa: BLE001 - the model may change; fall back
        grid = pm.get("period_at_amplitude") or []
        if len(grid) >= 2:
            ga = np.array([g["amplitude_deg"] for g in grid], dtype=float)
            T = np.interp(np.degrees(a) ** 2, ga ** 2, [g["period_s"] for g in grid])
    law = d.get("damping") or {}
    try:
        coeffs = DampingLaw(viscous=float(law["viscous_per_s"]),
                            quadratic=float(law["quadratic_per_rad"]),
                            dry=float(law["dry_rad_s2"]))
        delta = np.asarray(delta_at(a, float(w0) ** 2, coeffs), dtype=float)
    except Exception:                           # noqa: BLE001
        grid = d.get("delta_at_amplitude") or []
        if len(grid) >= 2:
            ga = np.array([g["amplitude_deg"] for g in grid], dtype=float)
            delta = np.interp(np.degrees(a), ga, [g["delta_per_s"] for g in grid])
    return T, delta


def fig_parameters(d: dict, per_bin: int = 5) -> Any:
    """T and delta over time.

    Paper method: per-side means of ``per_bin`` periods with +-1 std error bars. Improved
    method: every period with +-1 standard error, and the fitted model at the period's mean
    amplitude (T(A) from T0, delta(A) from the damping law).
    """
    fig, (ax_T, ax_d) = _new_figure(2, sharex=True)
    periods = d.get("periods") or []
    improved = _improved(d)
    se_T, se_d = period_uncertainties(d) if improved else (None, None)
    amps = {a["t"]: i for i, a in enumerate(d.get("amplitudes") or [])}
    amp_list = d.get("amplitudes") or []
    for side, colour, off in (("left", "tab:red", -0.1), ("right", "tab:blue", 0.1)):
        idx = [k for k, p in enumerate(periods) if p.get("side") == side]
        if not idx:
            continue
        ps = [periods[k] for k in idx]
        t = np.array([p["t"] for p in ps], dtype=float)
        T = np.array([p["period_s"] for p in ps], dtype=float)
        dl = np.array([np.nan if p.get("delta_per_s") is None else p["delta_per_s"]
                       for p in ps], dtype=float)
        fin = np.isfinite(dl)
        if improved:
            sT = se_T[idx] if se_T is not None else None
            sd = se_d[idx] if se_d is not None else None
            _errorbar(ax_T, t, T, sT, fmt="o", ms=3, color=colour,
                      label=f"{side}: each period" + _se_text(sT, "s"))
            _errorbar(ax_d, t[fin], dl[fin], sd[fin] if sd is not None else None, fmt="o",
                      ms=3, color=colour, label=f"{side}: each period"
                      + _se_text(sd[fin] if sd is not None else None, "1/s"))
            continue
        ax_T.plot(t, T, ".", ms=2, color=colour, alpha=0.4)
        tm, vm, vs = _binned(t, T, per_bin)
        ax_T.errorbar(tm + off, vm, yerr=vs, fmt="o", ms=3, capsize=2, color=colour,
                      label=f"{side}: mean of {per_bin} periods ± 1 std")
        ax_d.plot(t[fin], dl[fin], ".", ms=2, color=colour, alpha=0.4)
        tm, vm, vs = _binned(t[fin], dl[fin], per_bin)
        ax_d.errorbar(tm + off, vm, yerr=vs, fmt="o", ms=3, capsize=2, color=colour,
                      label=f"{side}: mean of {per_bin} periods ± 1 std")
    if improved and periods:
        # the model at each period's amplitude: the mean of its two amplitudes
        tp, amp = [], []
        for p in periods:
            i = amps.get(p["t"])
            if i is not None and i + 2 < len(amp_list):
                tp.append(p["t"])
                amp.append(0.5 * (abs(amp_list[i]["angle_deg"])
                                  + abs(amp_list[i + 2]["angle_deg"])))
        if tp:
            order = np.argsort(tp)
            tp, amp = np.array(tp)[order], np.array(amp)[order]
            T_m, d_m = model_curves(d, amp)
            pm = d.get("period_model") or {}
            if T_m is not None:
                t0 = pm.get("T0_s")
                extra = f", T0 = {t0:.5f} s" if isinstance(t0, (int, float)) else ""
                ax_T.plot(tp, T_m, "-", lw=1.2, color="black",
                          label=f"fitted model T(A){extra}")
            if d_m is not None and np.isfinite(d_m).any():
                law = (d.get("damping") or {}).get("law")
                ax_d.plot(tp, d_m, "-", lw=1.2, color="black",
                          label="fitted model delta(A)" + (f", {law} damping" if law else ""))
    if improved and not periods:
        t0 = (d.get("period_model") or {}).get("T0_s")
        if isinstance(t0, (int, float)) and math.isfinite(t0):
            ax_T.axhline(t0, color="black", lw=1.2,
                         label=f"fitted model T0 = {t0:.5f} s (no period measured)")
    se2 = (d.get("uncertainties") or {}).get("table2") or {}
    for ax, key, unit in ((ax_T, "period_s", "s"), (ax_d, "delta_per_s", "1/s")):
        avg = (d.get(key) or {}).get("average")
        if avg is not None:
            se = (se2.get(key) or {}).get("average")
            pm = f" ± {se:.2g}" if isinstance(se, (int, float)) and math.isfinite(se) else ""
            ax.axhline(avg, color="grey" if improved else "black", ls="--", lw=1,
                       label=f"Table 2 average {avg:.6g}{pm} {unit}")
        _legend(ax)
    ax_T.set_ylabel("period T [s]")
    ax_d.set_ylabel("damping delta [1/s]")
    ax_d.set_xlabel("t [s] (first amplitude of each period)")
    ax_T.set_title(_title(d, "Identified parameters of every period, ± 1 standard error"
                        if improved else "Identified parameters over time (dots: single periods)"))
    return fig


# ----------------------------------------------------------------------------- entry points

def render_figures(result, truth=None, recording=None) -> dict[str, bytes]:
    """Draw every figure; returns {name: PNG bytes}. Fig. 6 needs the ``recording``.

    Parameters
    ----------
    result : Result
    truth : Truth, path-like or None
        The simulator's truth (:func:`pendulum_id.sim.simulate.load_truth` is used on a path);
        drawn in Fig. 7.
    recording : Recording or None
        The analysed recording; without it Fig. 6 (the accelerations) is left out.
    """
    if isinstance(truth, (str, os.PathLike)):
        truth = load_truth(truth)
    d = result.to_dict()
    g = float(getattr(result.config, "g", 9.80665))
    makers: list[tuple[str, Callable[[], Any]]] = []
    if recording is not None and len(recording.t):
        makers.append(("fig6_accelerations",
                       lambda: fig_accelerations(d, recording, g, result.course)))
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


def bytes_writer(data: bytes):
    """A writer for :class:`~pendulum_id.io.sinks.StagedOutputs` of binary data (a PNG)."""
    def write(fh) -> None:
        fh.flush()
        fh.buffer.write(data)
    return write


def _plots_folder(folder: str | os.PathLike) -> Path:
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise InputError(f"{folder}: not a folder") from None
    except OSError as exc:
        raise InputError(f"{folder}: cannot create the plots folder: "
                         f"{exc.strerror or exc}") from None
    return folder


def stage_plots(out, result, folder: str | os.PathLike, truth=None,
                recording=None) -> list[Path]:
    """Draw the figures and add them to ``out`` (a :class:`~pendulum_id.io.sinks.StagedOutputs`),
    so they appear together with the other outputs or not at all."""
    figures = render_figures(result, truth=truth, recording=recording)
    folder = _plots_folder(folder)
    paths = []
    for name, data in figures.items():
        path = folder / f"{name}.png"
        out.add(path, bytes_writer(data))
        paths.append(path)
    return paths


def plot_result(result, folder: str | os.PathLike, truth=None, recording=None) -> list[Path]:
    """Write the figures as PNG files into ``folder`` (created if missing).

    Every figure is drawn in memory first, then written to a temporary file; the files are
    renamed into place together at the end, so a failure leaves no PNG (half-written or not).

    Parameters
    ----------
    result : Result
    folder : path-like
    truth : Truth or path-like, optional
        The simulator's truth, drawn in Fig. 7.
    recording : Recording, optional
        The analysed recording; Fig. 6 (accelerations) needs it and is left out without.

    Returns
    -------
    list of Path
        The files written, in the order of :data:`FIGURES`.
    """
    with StagedOutputs() as out:
        return stage_plots(out, result, folder, truth=truth, recording=recording)


def plot(result, which: str = "angle", ax=None, truth=None, recording=None):
    """One figure of ``result`` (see :meth:`pendulum_id.core.result.Result.plot`)."""
    if isinstance(truth, (str, os.PathLike)):
        truth = load_truth(truth)
    d = result.to_dict()
    if ax is not None:
        if which == "angle":
            c = result.course
            ax.plot(c.t, np.degrees(c.phi), lw=0.8, label=f"phi ({result.method})")
            ax.set_xlabel("t [s]")
            ax.set_ylabel("angle [deg]")
        elif which == "amplitudes":
            a = d["amplitudes"]
            t = [x["t"] for x in a]
            v = [x["angle_deg"] if x["angle_deg"] is not None else math.nan for x in a]
            ax.plot(t, v, "o", ms=3, label=f"amplitudes ({result.method})")
            ax.set_xlabel("t [s]")
            ax.set_ylabel("amplitude [deg]")
        else:
            raise PendulumIdError(f"plot(which={which!r}) draws a whole figure: call it "
                                  "without ax")
        return ax
    g = float(getattr(result.config, "g", 9.80665))
    if which == "accelerations":
        if recording is None:
            raise PendulumIdError("plot('accelerations') needs the recording: "
                                  "plot('accelerations', recording=rec)")
        return fig_accelerations(d, recording, g, result.course)
    makers = {"angle": lambda: fig_angle(d, result.course, truth),
              "amplitudes": lambda: fig_amplitudes(d),
              "prediction_error": lambda: fig_prediction_error(d),
              "relative_error": lambda: fig_relative_error(d),
              "parameters": lambda: fig_parameters(d)}
    return makers[which]()
