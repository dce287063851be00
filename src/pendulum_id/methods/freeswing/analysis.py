"""Analysis of gravity-free accelerations and gyroscope rates, segment by segment.

Per free-swing segment (:mod:`segments`):

* zero crossings of the (lightly smoothed, offset-free) signal, linearly interpolated between
  samples, give the per-period T (crossing to the crossing two later); for linear acceleration
  a_t = r phi'' crosses zero at the bottom, for a gyroscope phi' crosses zero at the turning
  points;
* extrema, refined by a parabola through the samples within T/8, give the peaks: |a_t| =
  r omega0^2 sin(phi_m) at a turning point, |phi'| = 2 omega0 sin(phi_m / 2) at the bottom
  (energy);
* omega0 comes from the periods corrected to zero amplitude (T = 4 K(sin^2(phi_m/2))/omega0);
* damping: a straight-line fit of ln(amplitude) (or of ln(peak), which needs no radius) against
  time: delta = slope with its standard error (the paper's sign: negative for a decaying swing,
  amplitude(t + T) = amplitude(t) exp(delta T)), tau = -1/delta.

Linear acceleration without a radius gives periods and damping; amplitudes are None.
"""

from __future__ import annotations

import math

import numpy as np

from pendulum_id.core.config import AnalysisConfig
from pendulum_id.core.errors import NoSwingError
from pendulum_id.core.recording import Recording
from pendulum_id.core.records import MODE1, MODE2
from pendulum_id.core.result import Course, Result
from pendulum_id.methods.base import implausible
from pendulum_id.methods.eomfit.damping import fit_damping
from pendulum_id.methods.eomfit.motion import period_at_amplitude
from pendulum_id.methods.freeswing.segments import (
    RATIO_MAX,
    RATIO_MIN,
    Segment,
    dominant_period,
    find_segments,
    smooth,
)
from pendulum_id.methods.paper.clean import CleaningReport
from pendulum_id.methods.paper.identify import Period, TurningPoint

__all__ = ["analyze_freeswing", "analyze_segment", "line_fit", "mean_period"]


def line_fit(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Least-squares y = a + b x: (a, b, standard error of b)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    n = len(x)
    xm = x.mean()
    sxx = float(((x - xm) ** 2).sum())
    b = float(((x - xm) * (y - y.mean())).sum() / sxx)
    a = float(y.mean() - b * xm)
    res = y - a - b * x
    se = math.sqrt(float((res ** 2).sum()) / max(1, n - 2) / sxx) if n > 2 else math.nan
    return a, b, se


def _crossings(t: np.ndarray, sm: np.ndarray, ext: np.ndarray) -> np.ndarray:
    """One zero crossing between each pair of extrema, linearly interpolated."""
    out = []
    for i, j in zip(ext[:-1], ext[1:]):
        seg = sm[i:j + 1]
        ch = np.flatnonzero(np.sign(seg[:-1]) != np.sign(seg[1:]))
        if ch.size == 0:
            out.append(math.nan)
            continue
        k = i + int(ch[np.argmin(np.abs(ch - (j - i) / 2))])     # the middle one
        y0, y1 = sm[k], sm[k + 1]
        out.append(t[k] + (t[k + 1] - t[k]) * y0 / (y0 - y1))
    return np.asarray(out)


def _peak(t: np.ndarray, s: np.ndarray, i: int, half: float) -> tuple[float, float]:
    """Time and value of the extremum near sample i: a parabola through t[i] +- half."""
    lo = int(np.searchsorted(t, t[i] - half))
    hi = int(np.searchsorted(t, t[i] + half, side="right"))
    if hi - lo < 5:
        return float(t[i]), float(s[i])
    x = t[lo:hi] - t[i]
    c2, c1, c0 = np.polyfit(x, s[lo:hi], 2)
    if c2 == 0 or abs(-c1 / (2 * c2)) > half:
        return float(t[i]), float(s[i])
    x0 = -c1 / (2 * c2)
    return float(t[i] + x0), float(c0 - c1 * c1 / (4 * c2))


def mean_period(crossings: np.ndarray, t0: float = -math.inf, t1: float = math.inf) -> float:
    """Mean period from the zero crossings within [t0, t1] (span / number of periods)."""
    z = np.asarray(crossings, float)
    z = z[np.isfinite(z) & (z >= t0) & (z <= t1)]
    if len(z) < 3:
        return math.nan
    return float((z[-1] - z[0]) / ((len(z) - 1) / 2))


def segment_course(kind: str, t: np.ndarray, x: np.ndarray, radius: float | None,
                   omega0: float, period: float, threshold: float,
                   turns: np.ndarray | None = None) -> Course:
    """The angle course over a segment from its offset-free signal ``x``.

    Linear acceleration: a_t = r phi'' and, for the free swing, phi'' = -omega0^2 sin(phi), so
    phi = -arcsin(a_t / (r omega0^2)) and epsilon = a_t / r, from a_t smoothed over a tenth of
    a period; omega is the time derivative of phi (nan without a radius). Angular rate:
    omega = phi' itself, phi its integral less the midline (the rate's offset and the start
    angle are unknown): at each turning point ``turns`` (the rate's zero crossings) the
    midline is (phi_(k-1) + 2 phi_k + phi_(k+1))/4, which cancels the alternation and a
    steady decay; between them it is interpolated.
    epsilon is the derivative of the rate. The mode is 1 where the envelope of phi is at
    least ``threshold``, else 2.
    """
    n = len(t)
    if n < 3:
        return Course()
    if kind == "angular_rate":
        om = x
        phi = np.concatenate([[0.0], np.cumsum(0.5 * (x[1:] + x[:-1]) * np.diff(t))])
        tk = np.asarray([] if turns is None else turns, dtype=float)
        tk = tk[np.isfinite(tk) & (tk >= t[0]) & (tk <= t[-1])]
        if len(tk) >= 3:
            pk = np.interp(tk, t, phi)
            mid = 0.25 * (pk[:-2] + 2.0 * pk[1:-1] + pk[2:])
            phi = phi - np.interp(t, tk[1:-1], mid)
        else:
            dt = float(np.median(np.diff(t)))
            phi = phi - smooth(phi, max(1, round(period / dt)))
        eps = np.gradient(om, t)
    elif radius is not None:
        # a cubic Savitzky-Golay smoothing over a tenth of a period: the noise of a single
        # sample out (a phone's a_t is noisy), the swing kept (its gain at f is 1 - 1e-4)
        from scipy.signal import (
            savgol_filter,  # 0.6 s to import: only this path needs it
        )
        dt = float(np.median(np.diff(t)))
        width = int(round(period / 10.0 / dt)) | 1
        if width >= 5 and width < n:
            x = savgol_filter(x, width, 3)
        phi = -np.arcsin(np.clip(x / (radius * omega0 ** 2), -1.0, 1.0))
        om = np.gradient(phi, t)
        eps = x / radius
    else:
        phi = om = np.full(n, math.nan)
        eps = np.full(n, math.nan)
    dt = float(np.median(np.diff(t)))
    env = np.sqrt(2.0) * np.sqrt(smooth(phi ** 2, max(1, round(period / dt))))
    mode = np.where(env >= threshold, MODE1, MODE2).astype(float)
    return Course.from_rows(np.column_stack([t, phi, om, eps, mode]))


def analyze_segment(rec: Recording, seg: Segment, *, radius: float | None, config,
                    period_hint: float) -> Result:
    """The free-swing analysis of one segment, as a :class:`Result`."""
    kind = rec.meta.get("kind", "linear_acceleration")
    t, s = rec.t, rec.a_t
    dt = float(np.median(np.diff(t)))
    T = period_hint
    sl = slice(seg.start, seg.stop)
    offset = float(np.mean(s[sl]))
    x = s - offset
    sm = smooth(x, round(T / 12 / dt))
    ext = seg.extrema
    pk = [_peak(t, x, int(i), T / 8) for i in ext]
    # the refined peaks must decay steadily too: trim a catch or push left at either end
    lo, hi = 0, len(pk)
    mags = np.abs([p[1] for p in pk])
    while hi - lo > 7 and not RATIO_MIN <= mags[hi - 1] / mags[hi - 3] <= RATIO_MAX:
        hi -= 1
    while hi - lo > 7 and not RATIO_MIN <= mags[lo + 2] / mags[lo] <= RATIO_MAX:
        lo += 1
    ext, pk = ext[lo:hi], pk[lo:hi]
    z = _crossings(t, sm, ext)
    pt = np.array([p[0] for p in pk])
    pv = np.array([p[1] for p in pk])
    mag = np.abs(pv) / (1 - 0.00357 * (2 * math.pi / 8) ** 4)    # parabola bias on a cosine
    # periods: crossing to the crossing two later
    good = np.isfinite(z)
    per_T = z[2:] - z[:-2]
    # amplitudes
    amp = None
    omega0 = 2 * math.pi / T
    T_cyc = np.interp(pt, (z[2:] + z[:-2]) / 2, per_T) if len(per_T) else np.full(len(pt), T)
    amp_source = None
    if kind == "angular_rate" or radius is not None:
        for _ in range(6):
            if kind == "angular_rate":
                amp = 2 * np.arcsin(np.clip(mag / (2 * omega0), 0, 1))
            else:
                amp = np.arcsin(np.clip(mag / (radius * omega0 ** 2), 0, 1))
            w0 = period_at_amplitude(amp, 1.0) / T_cyc
            omega0 = float(np.median(w0))
        amp_source = ("peak angular rate and energy: |phi'|max = 2 omega0 sin(phi_m/2)"
                      if kind == "angular_rate" else
                      "tangential acceleration at the turning points: "
                      "|a_t| = r omega0^2 sin(phi_m)")
    # turning points: the extrema of a_t, the zero crossings of a gyroscope's rate
    turning: list[TurningPoint] = []
    amp_rows = []
    if kind == "angular_rate":
        tp_t = z
        tp_amp = None if amp is None else np.sqrt(amp[:-1] * amp[1:])
        tp_sign = np.sign(pv[:-1])              # rate > 0 before the turn: phi at a maximum
    else:
        tp_t, tp_amp, tp_sign = pt, amp, -np.sign(pv)       # a_t = r phi'' ~ -sin(phi)
    for k in range(len(tp_t)):
        if not math.isfinite(tp_t[k]):
            continue
        a = None if tp_amp is None else float(tp_sign[k] * tp_amp[k])
        amp_rows.append({"t": float(tp_t[k]), "angle_deg": None if a is None else math.degrees(a),
                         "peak": float(mag[k] if kind != "angular_rate"
                                       else math.sqrt(mag[k] * mag[k + 1]))})
        if a is not None:
            turning.append(TurningPoint(float(tp_t[k]), a))
    # damping from ln(amplitude) or ln(peak) against time
    y = np.log(amp if amp is not None else mag)
    _, slope, se = line_fit(pt, y)
    delta, delta_se = slope, se                  # the paper's sign: < 0 for a decay
    tau = -1 / delta if delta < 0 else math.inf
    tau_se = delta_se / delta ** 2 if delta < 0 else math.nan
    # periods as identify.Period (side: direction of the crossing)
    periods = []
    for k in range(len(per_T)):
        if not (good[k] and good[k + 2]):
            continue
        a1, a2 = (mag[k], mag[k + 2]) if amp is None else (amp[k], amp[k + 2])
        d = math.log(a2 / a1) / per_T[k] if a1 > 0 and a2 > 0 else math.nan
        side = "left" if sm[ext[k]] > 0 else "right"
        periods.append(Period(float(z[k]), side, float(per_T[k]), float(d),
                              float(a1), float(a2)))
    Tm = mean_period(z)
    Tse = float(np.std(per_T, ddof=1) / math.sqrt(max(1, len(per_T) / 2))) \
        if len(per_T) > 2 else math.nan
    side_T = {sd: (float(np.mean([p.period for p in periods if p.side == sd]))
                   if any(p.side == sd for p in periods) else None) for sd in ("left", "right")}
    table2 = {"period_s": {**side_T, "average": Tm},
              "omega1_rad_s": {sd: (2 * math.pi / v if v else None) for sd, v in
                               {**side_T, "average": Tm}.items()},
              "delta_per_s": {"left": None, "right": None, "average": delta},
              "count": {"left": sum(p.side == "left" for p in periods),
                        "right": sum(p.side == "right" for p in periods),
                        "average": len(periods)}}
    sl = slice(seg.start, seg.stop)
    course = segment_course(kind, t[sl], x[sl], radius, omega0, T,
                            math.radians(config.mode1_threshold_deg), turns=z)
    a_T, b_T, se_T = line_fit((z[2:] + z[:-2])[np.isfinite(per_T)] / 2,
                              per_T[np.isfinite(per_T)]) if len(per_T) > 2 else (math.nan,) * 3
    law = None
    if tp_amp is not None and np.isfinite(tp_amp).sum() >= 6:
        # the damping law (viscous, air drag, dry friction) from the successive amplitudes
        # (adjacent turning points averaged: a phone's left/right asymmetry cancels)
        fa = tp_amp[np.isfinite(tp_amp)]
        law = fit_damping(0.5 * (fa[:-1] + fa[1:]), omega0 ** 2).to_dict()
        law["amplitudes"] = "adjacent turning points averaged"
    details = {
        "kind": kind,
        "damping_law": law,
        "amplitudes": amp_rows,
        "amplitude_source": amp_source or "unavailable: give --radius (linear acceleration "
                                          "needs the sensor's distance from the pivot)",
        "first_amplitude_deg": (None if amp is None else math.degrees(float(amp[0]))),
        "last_amplitude_deg": (None if amp is None else math.degrees(float(amp[-1]))),
        "first_peak": float(mag[0]), "last_peak": float(mag[-1]),
        "peak_unit": "rad/s" if kind == "angular_rate" else "m/s^2",
        "period_mean_s": Tm, "period_se_s": Tse,
        "period_first_s": float(a_T + b_T * (z[2] + z[0]) / 2) if len(per_T) > 2 else None,
        "period_last_s": float(a_T + b_T * (z[-1] + z[-3]) / 2) if len(per_T) > 2 else None,
        "omega0_rad_s": omega0 if amp is not None else None,
        "period0_s": 2 * math.pi / omega0 if amp is not None else None,
        "crossings_t": [float(v) for v in z],
        "damping": {"delta_per_s": delta, "delta_se_per_s": delta_se, "tau_s": tau,
                    "tau_se_s": tau_se,
                    "fit": "ln(amplitude) vs t" if amp is not None else "ln(peak) vs t",
                    "count": int(len(pt))},
        "offset": offset,
        "segment": {**seg.to_dict(), "t_start": float(t[ext[0]]), "t_end": float(t[ext[-1]]),
                    "extrema": int(len(ext))},
    }
    return Result(method="freeswing", config=config, source=str(rec.meta.get("source", "")),
                  t_start=float(t[ext[0]]), t_end=float(t[ext[-1]]), release=None, stop=None,
                  turning_points=turning, bottom_passages=[], periods=periods, table2=table2,
                  table1=None, final_params=None, predictions=[], course=course,
                  cleaning=CleaningReport(
                      samples_in=len(rec), samples_out=len(rec),
                      repeated_stamps=int((rec.meta.get("timing") or {}).get("repeated_stamps", 0)),
                      out_of_order=int((rec.meta.get("timing") or {}).get("out_of_order", 0))),
                  tangential_sign=None, tangential_sign_source=None, details=details)


def analyze_freeswing(rec: Recording, radius: float | None = None, config=None) -> Result:
    """All free-swing segments of a gravity-free or gyroscope recording.

    The top-level fields describe the longest segment; ``details["segments"]`` holds one full
    result dict per segment, ``details["kind"]`` and ``details["axes"]`` what was detected.
    """
    if config is None:
        config = AnalysisConfig(sample_rate=rec.sample_rate, radius=radius)
    radius = config.radius if radius is None else radius
    kind = rec.meta.get("kind", "linear_acceleration")
    T = dominant_period(rec.t, rec.a_t)
    off = None
    xyz = rec.meta.get("xyz")
    axes = rec.meta.get("axes", {})
    if kind == "angular_rate" and xyz is not None and "tangential" in axes:
        u = np.asarray(axes["tangential"], float)
        off = np.linalg.norm(xyz - np.outer(xyz @ u, u), axis=1)
    segs, info = find_segments(rec.t, rec.a_t, period=T, boundaries=rec.meta.get("pauses"),
                               off_axis=off)
    if not segs:
        raise NoSwingError("no free-swing segment found (need 3 periods of steady decay)")
    results = [analyze_segment(rec, sg, radius=radius, config=config, period_hint=T)
               for sg in segs]
    longest = max(range(len(segs)), key=lambda i: segs[i].duration)
    top = results[longest]
    seg_dicts = [r.segment_dict() for r in results]
    top.details = {**top.details, "kind": kind, "axes": axes,
                   "kind_source": rec.meta.get("kind_source"),
                   "format": rec.meta.get("format"), "segments": seg_dicts,
                   "longest_segment": longest, "dominant_period_s": T,
                   "noise": info["noise"], "pauses": list(rec.meta.get("pauses") or []),
                   "record": {"t_first": float(rec.t[0]), "t_last": float(rec.t[-1]),
                              "samples": len(rec)}}
    top.warnings = list(rec.meta.get("notes", [])) + list(top.warnings) + implausible(top)
    if kind != "angular_rate" and radius is None:
        top.warnings.append("no --radius: amplitudes unavailable; periods and damping only")
    return top


def _f(x, fmt: str) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def format_summary(result: Result) -> str:
    """A few lines per segment: what was detected, period, amplitudes, damping."""
    d = result.to_dict()
    ax = d.get("axes") or {}
    lines = [f"source: {d['source'] or '-'}   format: {d.get('format') or '-'}   kind: "
             f"{d['kind']} ({d.get('kind_source') or 'detected'})   axes: tangential "
             f"{ax.get('tangential_label', '-')}"
             + (f", radial {ax['radial_label']}" if ax.get("radial_label") else "")
             + f" ({ax.get('source', '-')})   radius: "
             + (f"{d['radius_m']:.4f} m" if d['radius_m'] is not None else "-"),
             f"free-swing segments: {len(d['segments'])} (longest: #{d['longest_segment'] + 1})",
             f"  {'#':>3} {'t [s]':>17} {'T [s]':>9} {'T first..last [s]':>18} "
             f"{'amplitude [deg]':>16} {'delta [1/s]':>20} {'tau [s]':>16}"]
    for k, s in enumerate(d["segments"], start=1):
        dm = s["damping"]
        lines.append(
            f"  {k:>3} {s['t_start']:8.2f}-{s['t_end']:8.2f} {_f(s['period_mean_s'], '9.5f')} "
            f"{_f(s['period_first_s'], '8.5f')}..{_f(s['period_last_s'], '8.5f')} "
            f"{_f(s['first_amplitude_deg'], '7.2f')}->{_f(s['last_amplitude_deg'], '<7.2f')} "
            f"{_f(dm['delta_per_s'], '9.5f')} +- {_f(dm['delta_se_per_s'], '<7.5f')} "
            f"{_f(dm['tau_s'], '7.2f')} +- {_f(dm['tau_se_s'], '<6.2f')}")
    for w in d["warnings"]:
        lines.append(f"warning: {w}")
    return "\n".join(lines)
