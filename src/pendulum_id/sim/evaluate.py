"""Scoring a result against the simulator's truth: the figures the issues hold us to.

Used by ``pendulum-id compare --truth``, the tests and the benchmarks, so all three measure
the same thing the same way.
"""

from __future__ import annotations

import math

import numpy as np

from pendulum_id.core.result import Result


def score(result: Result, truth, min_amplitude_deg: float = 5.0) -> dict:
    """Figures of ``result`` against ``truth`` (a :class:`simulate.Truth`).

    Returns
    -------
    dict
        ``amplitudes``: found fraction and RMS error (deg) over the true turning points of at
        least ``min_amplitude_deg``; ``periods``: for every true same-side pair with both
        amplitudes that large, whether a period was identified, the median relative error,
        the error of the average period and of the average delta over the same pairs;
        ``angle``: RMS of the angle course (deg) from 2 T after release to the stop, and where
        the amplitude is below ``min_amplitude_deg``; ``stop``: the stop time error (s).
        Turning points in the last quarter period of the data are left out (nothing after
        them to measure them with).
    """
    thr = math.radians(min_amplitude_deg)
    tt, ta = truth.turning_points[:, 0], truth.turning_points[:, 1]
    end = truth.stop_t if truth.stop_t is not None else float(truth.t[-1])
    rt = np.array([tp.t for tp in result.turning_points])
    ra = np.array([tp.angle for tp in result.turning_points])
    period0 = float(np.median(np.diff(tt))) * 2 if len(tt) > 2 else 1.0
    tol = period0 / 8

    def nearest(t):
        if not len(rt):
            return None
        i = int(np.argmin(np.abs(rt - t)))
        return i if abs(rt[i] - t) < tol else None

    # a turning point in the last quarter period of the data has no data after it to be
    # measured with: it does not count
    end = min(end, float(truth.t[-1]) - period0 / 4)
    big = [k for k in range(len(tt)) if abs(ta[k]) >= thr and tt[k] < end - 1e-9]
    matches = {k: nearest(tt[k]) for k in big}
    errs = [ra[i] - ta[k] for k, i in matches.items() if i is not None and ra[i] * ta[k] > 0]
    out: dict = {"amplitudes": {
        "true": len(big), "found": len(errs),
        "found_fraction": len(errs) / len(big) if big else math.nan,
        "rms_deg": math.degrees(math.sqrt(np.mean(np.square(errs)))) if errs else math.nan,
        "max_deg": math.degrees(np.max(np.abs(errs))) if errs else math.nan}}

    # periods over the true same-side pairs whose amplitudes are both large enough
    rp_t = np.array([p.t for p in result.periods])
    pairs = [k for k in range(len(tt) - 2)
             if min(abs(ta[k]), abs(ta[k + 2])) >= thr and tt[k + 2] <= end + 1e-9]
    rel, T_true, T_res, d_true, d_res = [], [], [], [], []
    for k in pairs:
        Tk = tt[k + 2] - tt[k]
        dk = math.log(abs(ta[k + 2] / ta[k])) / Tk
        if not len(rp_t):
            continue
        i = int(np.argmin(np.abs(rp_t - tt[k])))
        p = result.periods[i]
        if abs(p.t - tt[k]) >= tol or (p.side == "left") != (ta[k] > 0):
            continue
        rel.append(abs(p.period - Tk) / Tk)
        T_true.append(Tk)
        T_res.append(p.period)
        d_true.append(dk)
        if p.delta is not None and math.isfinite(p.delta):
            d_res.append(p.delta)
    out["periods"] = {
        "true": len(pairs), "found": len(rel),
        "found_fraction": len(rel) / len(pairs) if pairs else math.nan,
        "median_rel_error": float(np.median(rel)) if rel else math.nan,
        "average_rel_error": (abs(np.mean(T_res) - np.mean(T_true)) / np.mean(T_true)
                              if rel else math.nan),
        "delta_rel_error": (abs(np.mean(d_res) - np.mean(d_true)) / abs(np.mean(d_true))
                            if d_res and np.mean(d_true) != 0 else math.nan),
        "average_s": float(np.mean(T_res)) if T_res else math.nan,
        "true_average_s": float(np.mean(T_true)) if T_true else math.nan,
        "delta_per_s": float(np.mean(d_res)) if d_res else math.nan,
        "true_delta_per_s": float(np.mean(d_true)) if d_true else math.nan,
    }

    # the angle course from 2 T after release to the stop
    c = result.course
    t0 = truth.release_t + 2 * period0
    sel = (c.t >= t0) & (c.t <= end) & np.isfinite(c.phi)
    phi_true = np.interp(c.t[sel], truth.t, truth.phi)
    err = np.degrees(c.phi[sel] - phi_true)
    # the amplitude around each sample: the larger of the true turning points either side
    k = np.clip(np.searchsorted(tt, c.t[sel]), 1, max(len(tt) - 1, 1))
    env = np.maximum(np.abs(ta[k - 1]), np.abs(ta[np.minimum(k, len(ta) - 1)])) \
        if len(tt) > 1 else np.zeros(sel.sum())
    small = env < thr
    out["angle"] = {
        "rms_deg": float(np.sqrt(np.mean(err ** 2))) if len(err) else math.nan,
        "rms_small_deg": float(np.sqrt(np.mean(err[small] ** 2))) if small.any() else math.nan,
        "samples": int(sel.sum()), "samples_small": int(small.sum()),
    }
    stop = result.stop
    out["stop"] = {
        "true_t": truth.stop_t, "t": stop.t if stop else None,
        "error_s": (abs(stop.t - truth.stop_t) if stop and truth.stop_t is not None
                    else (0.0 if stop is None and truth.stop_t is None else math.inf)),
    }
    return out


def format_comparison(results: dict, truth=None) -> str:
    """The results of several methods side by side (and the truth, when known).

    ``results``: method name -> Result, e.g. ``{"paper": ..., "improved": ...}``.
    """
    names = list(results)
    dicts = {m: r.to_dict() for m, r in results.items()}
    scores = {m: score(r, truth) for m, r in results.items()} if truth else {}

    def f(x, fmt):
        return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) \
            else format(x, fmt)
    rows = [f"{'':34} " + " ".join(f"{m:>12}" for m in names)
            + (f" {'truth':>12}" if truth else "")]
    first = scores[names[0]] if truth else None
    lines = [
        ("T average [s]", lambda d: d["period_s"]["average"], ".5f", None),
        ("delta average [1/s]", lambda d: d["delta_per_s"]["average"], ".6f", None),
        ("amplitudes found (all sizes)", lambda d: len(d["amplitudes"]), "d",
         len(truth.turning_points) if truth else None),
        ("periods identified", lambda d: len(d["periods"]), "d", None),
        ("release [s]", lambda d: d["release_t"], ".3f", truth.release_t if truth else None),
        ("stop [s]", lambda d: d["stop_t"], ".3f", truth.stop_t if truth else None),
    ]
    for label, get, fmt, t in lines:
        rows.append(f"{label:34} " + " ".join(f"{f(get(dicts[m]), fmt):>12}" for m in names)
                    + (f" {f(t, fmt):>12}" if truth else ""))
    if truth:
        big = first["amplitudes"]["true"]
        rows.append(f"{'amplitudes >= 5 deg found':34} " + " ".join(
            f"{scores[m]['amplitudes']['found']:>12d}" for m in names) + f" {big:>12d}")
        for label, key, sub, fmt in (
                ("amplitude RMS error (>=5 deg) [deg]", "amplitudes", "rms_deg", ".4f"),
                ("share of amplitudes >= 5 deg found", "amplitudes", "found_fraction", ".3f"),
                ("median period error [%]", "periods", "median_rel_error", ".4f"),
                ("average period error [%]", "periods", "average_rel_error", ".4f"),
                ("average delta error [%]", "periods", "delta_rel_error", ".3f"),
                ("angle RMS error [deg]", "angle", "rms_deg", ".3f"),
                ("angle RMS error below 5 deg [deg]", "angle", "rms_small_deg", ".3f")):
            vals = [scores[m][key][sub] for m in names]
            if "[%]" in label:
                vals = [None if v is None else 100 * v for v in vals]
            rows.append(f"{label:34} " + " ".join(f"{f(v, fmt):>12}" for v in vals))

        def stop_cell(st):             # no stop in the truth nor found: say so, not 0.000
            if st["true_t"] is None:
                return "none" if st["t"] is None else "invented"
            return "missed" if st["t"] is None else f"{abs(st['t'] - st['true_t']):.3f}"
        rows.append(f"{'stop time error [s]':34} " + " ".join(
            f"{stop_cell(scores[m]['stop']):>12}" for m in names)
            + (f" {'(no stop)':>12}" if truth.stop_t is None else ""))
        last = scores[names[-1]]["periods"]
        label = "true average period [s]"
        rows.append(f"{label:34} " + " ".join(f"{'':>12}" for _ in names[:-1])
                    + f" {f(last['average_s'], '.5f'):>12} {f(last['true_average_s'], '.5f'):>12}")
    return "\n".join(rows)


def compare_with_truth(result, truth) -> str:
    """A few lines: the result against the simulator's truth (see :func:`evaluate.score`)."""
    s = score(result, truth)
    a, p, g = s["amplitudes"], s["periods"], s["angle"]
    return "\n".join([
        "against the simulator's truth (turning points of 5 deg and more):",
        f"  amplitudes: {a['found']} of {a['true']} found, RMS error {a['rms_deg']:.3f} deg, "
        f"max {a['max_deg']:.3f} deg",
        f"  period: {p['average_s']:.5f} s identified, {p['true_average_s']:.5f} s true "
        f"(median error per period {100 * p['median_rel_error']:.3f} %)",
        f"  delta: {p['delta_per_s']:.5f} 1/s identified, {p['true_delta_per_s']:.5f} 1/s true",
        f"  angle course: RMS error {g['rms_deg']:.3f} deg from 2 T after release",
    ])
