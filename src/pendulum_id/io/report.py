"""A self-contained HTML report of an analysis, and the ``report`` and ``replay`` commands.

The report is one HTML file: the figures of :mod:`pendulum_id.io.plots` embedded as base64 PNG,
the paper's Table 1 and Table 2, the prediction error, the events, what cleaning found and
the settings used. With the improved method it also has the period model (T0, L_eq, T(A)), the
damping law (coefficients, the candidates' BIC, delta(A)), the sensor model (gains,
misalignment, biases, noise) and the uncertainties (standard errors of Table 2, the amplitudes,
turning times and periods; the fit's convergence). Nothing is loaded from the network (no
scripts, fonts or style sheets from elsewhere), so it opens offline and can be mailed as it is.

It is built from :meth:`Result.to_dict` only: keys it does not know (fields added by later
methods) are shown generically under "Further results", so the report keeps up with the result.
"""

from __future__ import annotations

import base64
import html
import math
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from pendulum_id.core import __version__
from pendulum_id.io.plots import render_figures, tangential_limits
from pendulum_id.io.sinks import atomic_write
from pendulum_id.methods import KINDS, methods_for
from pendulum_id.methods.base import COMMON_OPTIONS
from pendulum_id.sim.evaluate import compare_with_truth
from pendulum_id.sim.simulate import load_truth

#: Keys of ``Result.to_dict()`` that have a section of their own.
KNOWN_KEYS = frozenset({
    "source", "method", "sample_rate_hz", "radius_m", "t_start", "t_end", "release_t",
    "static_angle_deg", "stop_t", "stop_angle_deg", "tangential_sign", "amplitudes",
    "bottom_passages", "period_s", "omega1_rad_s", "delta_per_s", "table2_count", "periods",
    "predictions", "table1", "events", "cleaning", "skipped_same_side", "warnings", "settings",
    # the improved method's
    "period_model", "damping", "delta_at_amplitude", "sensor", "uncertainties", "fit",
    # every method's figures (Result.figures)
    "damping_figures", "length_m", "g_m_s2", "g_se_m_s2", "g_from",
    # the headline figures with their standard errors (Result.headline), in the summary
    "headline",
    # the improved method's radius (given, estimated from the data, used), in the summary
    "radius"})
#: Rows shown of a long list before the rest is left out (the JSON output has them all).
MAX_ROWS = 2000

FIGURE_CAPTIONS = {
    "fig6_accelerations": "Accelerations a_t and a_n with turning points and bottom passages "
                          "(paper Fig. 6).",
    "fig7_angle": "Angle course with the modes shaded (paper Fig. 7).",
    "fig8_amplitudes": "Amplitude envelopes, measured vs predicted (paper Fig. 8).",
    "fig9_prediction_error": "Absolute prediction error per period, eq. 6 (paper Fig. 9).",
    "fig10_relative_error": "Relative prediction error (paper Fig. 10).",
    "parameters": "Period T and damping delta over time: single periods (dots) and the means "
                  "of 5 periods per side with ±1 std.",
}
FIGURE_CAPTIONS_IMPROVED = {
    "fig6_accelerations": "Accelerations a_t and a_n with the fitted model (the sensor model "
                          "applied to the estimated motion), the turning points and the bottom "
                          "passages.",
    "fig7_angle": "The estimated angle at every sample (the fitted equation of motion), modes "
                  "shaded; the amplitudes with ±1 standard error.",
    "fig8_amplitudes": "Amplitudes with ±1 standard error and the amplitudes predicted by the "
                       "fitted motion; below, each amplitude's standard error.",
    "fig9_prediction_error": "Prediction error of the fitted motion per amplitude, eq. 6, with "
                             "±1 standard error of the measured amplitude.",
    "fig10_relative_error": "Relative prediction error, with ±1 standard error.",
    "parameters": "Period T and damping delta of every period with ±1 standard error, and the "
                  "fitted model T(A), delta(A) at the period's amplitude.",
}
METHOD_NOTES = {
    "paper": "The paper's method: a Kalman filter per axis, decimation, turning points at the "
             "minima of a_n with the amplitude by eq. 3, T and delta from each same-side pair "
             "(eqs. 4, 5), and the course predicted in modes 0/1/2.",
    "improved": "The improved method: the equation of motion fitted to both channels around "
                "every turning point, with a sensor model and a damping law shared by the whole "
                "recording; the angle is estimated at every sample, the next amplitude is "
                "predicted by integrating the fitted motion, and every parameter comes with its "
                "standard error.",
}

STYLE = """
body{font:14px/1.45 system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0 auto;
max-width:1160px;padding:1em 1.5em;color:#1d2430;background:#fff}
h1{font-size:1.6em;margin:.2em 0}h2{font-size:1.25em;margin:1.6em 0 .4em;
border-bottom:1px solid #d5dae2;padding-bottom:.2em}
table{border-collapse:collapse;margin:.4em 0 .8em}th,td{padding:.2em .7em;
border-bottom:1px solid #e3e7ee;text-align:right;vertical-align:top}
th{background:#f3f5f8;font-weight:600}td.k,th.k{text-align:left}
.meta{color:#5a6475}.warn{color:#9a4b00}figure{margin:1em 0}
figure img{max-width:100%;border:1px solid #e3e7ee}figcaption{color:#5a6475}
details{margin:.5em 0}summary{cursor:pointer;font-weight:600}
pre{background:#f6f8fa;padding:.6em;overflow-x:auto}
"""


# ----------------------------------------------------------------------------- formatting

def _esc(x: Any) -> str:
    return html.escape(str(x), quote=True)


def fmt(x: Any, spec: str = ".6g") -> str:
    """A value for a table cell: numbers with ``spec``, None/NaN as a dash."""
    if x is None:
        return "–"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float) and not math.isfinite(x):
        return "–"
    if isinstance(x, (int, float)):
        if spec.endswith("d") and isinstance(x, float):
            spec = spec[:-1] + ".0f"
        try:
            return format(x, spec)
        except ValueError:
            return str(x)
    return _esc(x)


def _kv_table(rows: Iterable[tuple[str, str, str]], table_id: str = "") -> str:
    """A key / value / unit table; the values are already HTML. A missing value (a dash)
    shows no unit."""
    ident = f' id="{_esc(table_id)}"' if table_id else ""
    body = "".join(f'<tr><th class="k">{_esc(k)}</th><td>{v}</td>'
                   f'<td class="k">{_esc(u if v != fmt(None) else "")}</td></tr>'
                   for k, v, u in rows)
    return f"<table{ident}>{body}</table>"


def _list_table(items: list[Mapping], columns: list[tuple[str, str, str]] | None = None,
                table_id: str = "", caption: str = "") -> str:
    """A table of a list of dicts; ``columns`` = (key, header, format spec), default all keys;
    ``caption``: what the table shows (plain text)."""
    if columns is None:
        keys: list[str] = []
        for it in items:
            keys += [k for k in it if k not in keys]
        columns = [(k, k, ".6g") for k in keys]
    ident = f' id="{_esc(table_id)}"' if table_id else ""
    head = "".join(f"<th>{_esc(h)}</th>" for _, h, _ in columns)
    body = []
    for it in items[:MAX_ROWS]:
        cells = []
        for key, _, spec in columns:
            v = it.get(key)
            cells.append(f"<td>{_cell(v, spec)}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    more = (f'<p class="meta">{len(items) - MAX_ROWS} more rows left out '
            "(all are in the JSON output).</p>" if len(items) > MAX_ROWS else "")
    cap = f"<caption>{_esc(caption)}</caption>" if caption else ""
    return f"<table{ident}>{cap}<tr>{head}</tr>{''.join(body)}</table>{more}"


def _cell(v: Any, spec: str = ".6g") -> str:
    if isinstance(v, Mapping):
        return "; ".join(f"{_esc(k)}: {_cell(x, spec)}" for k, x in v.items())
    if isinstance(v, (list, tuple)):
        if len(v) > 20:
            return f"{len(v)} values"
        return ", ".join(_cell(x, spec) for x in v)
    return fmt(v, spec)


def _generic(value: Any) -> str:
    """Any JSON value as HTML: dicts as key/value tables, lists of dicts as tables."""
    if isinstance(value, Mapping):
        return _kv_table((str(k), _generic(v) if isinstance(v, (Mapping, list)) else _cell(v), "")
                         for k, v in value.items())
    if isinstance(value, list):
        if value and all(isinstance(v, Mapping) for v in value):
            return _list_table(value)
        return _cell(value)
    return _cell(value)


def _flatten(d: Mapping, prefix: str = "") -> list[tuple[str, Any]]:
    out = []
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out += _flatten(v, name + ".")
        else:
            out.append((name, v))
    return out


# ----------------------------------------------------------------------------- sections

def _summary(d: dict) -> str:
    ts = d.get("tangential_sign") or {}
    rows = [
        ("source", fmt(d.get("source") or "–"), ""),
        ("method", fmt(d.get("method")), ""),
        ("sample rate", fmt(d.get("sample_rate_hz"), ".3f"), "Hz"),
        ("radius r", fmt(d.get("radius_m"), ".4f"), "m"),
        ("time span", f"{fmt(d.get('t_start'), '.3f')} … {fmt(d.get('t_end'), '.3f')}", "s"),
        ("release", fmt(d.get("release_t"), ".3f"), "s"),
        ("static angle before release", fmt(d.get("static_angle_deg"), ".3f"), "deg"),
        ("stop", fmt(d.get("stop_t"), ".3f"), "s") if d.get("stop_t") is not None
        else ("stop", "not reached", ""),
        ("resting angle after the stop", fmt(d.get("stop_angle_deg"), ".3f"), "deg"),
        ("amplitudes", fmt(len(d.get("amplitudes") or [])), ""),
        ("same-side periods", fmt(len(d.get("periods") or [])), ""),
        ("a_t polarity", f"{fmt(ts.get('value'))} ({fmt(ts.get('source'))})", ""),
        ("same-side extremes skipped", fmt(d.get("skipped_same_side")), ""),
    ]
    head = d.get("headline") or {}
    rows += [("period T", _pm(head.get("period_s"), head.get("period_se_s"), ".6f"), "s"),
             ("damping delta", _pm(head.get("delta_per_s"), head.get("delta_se_per_s"), ".6f"),
              "1/s")]
    if _improved(d):
        pm = d.get("period_model") or {}
        dmp = d.get("damping") or {}
        rows = [r for r in rows if r[0] != "same-side extremes skipped"]
        rows += [("small-swing period T0", _pm(pm.get("T0_s"), pm.get("T0_se_s"), ".6f"), "s"),
                 ("damping law", fmt(dmp.get("law")), "")]
        rad = d.get("radius") or {}
        if rad:
            rows += [("radius from the data", _pm(rad.get("data_estimate_m"),
                                                   rad.get("data_se_m"), ".5f"), "m"),
                     ("radius used", fmt(rad.get("used_m"), ".5f"), "m")]
            if rad.get("contradicted"):
                rows.append(("radius given (contradicted by the data)",
                             fmt(rad.get("given_m"), ".4f"), "m"))
    elif head.get("T0_s") is not None:
        rows.append(("small-swing period T0", _pm(head["T0_s"], head.get("T0_se_s"), ".6f"),
                     "s"))
    return _kv_table(rows, "summary")


def _improved(d: dict) -> bool:
    return d.get("method") == "improved"


def _threshold(d: dict) -> float:
    thr = (d.get("settings") or {}).get("mode1_threshold_deg")
    return float(thr) if isinstance(thr, (int, float)) else 10.0


def _table1(d: dict) -> str:
    t1 = d.get("table1")
    if not t1:
        return "<p>No parameters identified.</p>"
    if _improved(d):
        note = (f"the fitted model's T, omega1 and delta at the first amplitude below "
                f"{_threshold(d):g} deg (where mode 2 starts)" if t1.get("reached_mode2")
                else f"the fitted model's T, omega1 and delta at the last amplitude; none below "
                     f"{_threshold(d):g} deg")
    else:
        note = ("from the switch to mode 2" if t1.get("reached_mode2")
                else "moving averages at the last amplitude; mode 2 not reached")
    cols = [("t", "t [s]", ".3f"), ("last_amplitude_deg", "last amplitude [deg]", ".3f"),
            ("period_s", "T [s]", ".5f"), ("omega1_rad_s", "omega1 [rad/s]", ".5f"),
            ("delta_per_s", "delta [1/s]", ".6f")]
    return f'<p class="meta">{_esc(note)}</p>' + _list_table([t1], cols, "table1")


def _table2(d: dict) -> str:
    head = "<tr><th></th><th>left</th><th>right</th><th>average</th></tr>"
    rows = []
    for key, label, spec in (("period_s", "T [s]", ".5f"),
                             ("omega1_rad_s", "omega1 [rad/s]", ".5f"),
                             ("delta_per_s", "delta [1/s]", ".6f"),
                             ("table2_count", "periods used", "d")):
        v = d.get(key) or {}
        cells = "".join(f"<td>{fmt(v.get(s), spec)}</td>" for s in ("left", "right", "average"))
        rows.append(f'<tr><th class="k">{_esc(label)}</th>{cells}</tr>')
    se = (d.get("uncertainties") or {}).get("table2") or {}
    for key, label in (("period_s", "SE of T [s]"), ("omega1_rad_s", "SE of omega1 [rad/s]"),
                       ("delta_per_s", "SE of delta [1/s]")):
        if key in se:                           # the improved method's standard errors
            v = se.get(key) or {}
            cells = "".join(f"<td>{fmt(v.get(s), '.2e')}</td>"
                            for s in ("left", "right", "average"))
            rows.append(f'<tr class="se"><th class="k">{_esc(label)}</th>{cells}</tr>')
    note = ""
    if _improved(d):
        note = ('<p class="meta">Means over the same-side periods whose amplitudes are at least '
                "5 deg (all periods when there are none), with their standard errors.</p>")
    return f'{note}<table id="table2">{head}{"".join(rows)}</table>'


def _prediction_stats(d: dict) -> str:
    preds = [p for p in d.get("predictions") or [] if p.get("error_deg") is not None]
    if not preds:
        return "<p>No predictions (fewer than two periods).</p>"
    note = ""
    if _improved(d):
        thr = _threshold(d)
        note = ('<p class="meta">Each amplitude predicted from the one before by integrating the '
                f"fitted equation of motion (damping law included); mode 1: from an amplitude "
                f">= {thr:g} deg, mode 2: below.</p>")
    by_mode: dict[Any, list[float]] = {}
    for p in preds:
        by_mode.setdefault(p.get("mode"), []).append(p["error_deg"])
    rows = []
    for mode in sorted(by_mode, key=lambda m: (m is None, m)):
        e = by_mode[mode]
        n = len(e)
        mean = sum(e) / n
        rms = math.sqrt(sum(x * x for x in e) / n)
        rows.append({"mode": mode, "n": n, "mean_deg": mean, "rms_deg": rms,
                     "min_deg": min(e), "max_deg": max(e)})
    cols = [("mode", "mode", "d"), ("n", "amplitudes", "d"), ("mean_deg", "mean [deg]", "+.3f"),
            ("rms_deg", "RMS [deg]", ".3f"), ("min_deg", "min [deg]", "+.3f"),
            ("max_deg", "max [deg]", "+.3f")]
    return note + _list_table(rows, cols, "prediction-error")


def _events(d: dict) -> str:
    events = d.get("events") or []
    if not events:
        return "<p>No events (no release or stop seen).</p>"
    cols = [("t", "t [s]", ".3f"), ("kind", "event", "")]
    extra: list[str] = []
    for e in events:
        extra += [k for k in e if k not in ("t", "kind") and k not in extra]
    cols += [(k, k, ".4g") for k in extra]
    return _list_table(events, cols, "events")


def _cleaning(d: dict) -> str:
    c = d.get("cleaning") or {}
    rej = c.get("rejected") or {}
    gaps = c.get("gaps") or {}
    rows = [("samples in", fmt(c.get("samples_in")), ""),
            ("samples kept", fmt(c.get("samples_out")), ""),
            ("rejected: spikes", fmt(rej.get("spikes")), ""),
            ("rejected: out of range", fmt(rej.get("out_of_range")), ""),
            ("rejected: not finite", fmt(rej.get("not_finite")), ""),
            ("saturated", fmt(c.get("saturated")), ""),
            ("gaps", fmt(gaps.get("count")), ""),
            ("gap time", fmt(gaps.get("total_s"), ".3f"), "s"),
            ("samples lost in gaps (about)", fmt(gaps.get("lost_samples")), "")]
    known = {"samples_in", "samples_out", "rejected", "saturated", "saturated_t", "gaps",
             "spike_t"}
    rows += [(k, _cell(v), "") for k, v in c.items() if k not in known]
    out = _kv_table(rows, "cleaning")
    spikes = c.get("spike_t") or []
    if spikes:
        out += ("<details><summary>spike times</summary>" + _list_table(
            [{"t": t} for t in spikes], [("t", "t [s]", ".4f")], "spikes") + "</details>")
    glist = gaps.get("list") or []
    if glist:
        out += ("<details><summary>gaps</summary>" + _list_table(
            glist, [("t", "t [s]", ".3f"), ("duration_s", "duration [s]", ".4f"),
                    ("lost_samples", "samples lost", "d")]) + "</details>")
    return out


# ----------------------------------------------------------------------------- improved method

def _pm(value: Any, se: Any, spec: str) -> str:
    """'value ± se' for a cell (the standard error left out where unknown)."""
    text = fmt(value, spec)
    if isinstance(se, (int, float)) and not isinstance(se, bool) and math.isfinite(se) \
            and isinstance(value, (int, float)) and math.isfinite(value):
        text += f" ± {fmt(se, '.2g')}"
    return text


def _period_model(d: dict) -> str:
    pm = d.get("period_model")
    if not isinstance(pm, Mapping):
        return "<p>No period model.</p>"
    sign = pm.get("tangential_sign")
    rows = [("small-swing period T0", _pm(pm.get("T0_s"), pm.get("T0_se_s"), ".6f"), "s"),
            ("natural angular frequency omega0", _pm(pm.get("omega0_rad_s"),
                                                     pm.get("omega0_se_rad_s"), ".6f"), "rad/s"),
            ("equivalent length L_eq = g/omega0²", _pm(pm.get("L_eq_m"), pm.get("L_eq_se_m"),
                                                       ".5f"), "m"),
            ("a_t polarity sign(1 - r/L_eq)", fmt(sign), "")]
    known = {"T0_s", "T0_se_s", "omega0_rad_s", "omega0_se_rad_s", "L_eq_m", "L_eq_se_m",
             "tangential_sign", "period_at_amplitude"}
    rows += [(k, _cell(v), "") for k, v in pm.items() if k not in known]
    out = ('<p class="meta">The undamped pendulum\'s period at amplitude A is '
           "T(A) = 4 K(sin²(A/2)) / omega0; omega0 is fitted to the whole recording.</p>"
           + _kv_table(rows, "period-model"))
    grid = pm.get("period_at_amplitude") or []
    if grid:
        out += _list_table(grid, [("amplitude_deg", "amplitude [deg]", ".4g"),
                                  ("period_s", "T(A) [s]", ".6f")], "period-at-amplitude",
                           caption="The period T(A) of the fitted pendulum at amplitude A "
                                   "(T(A) = 4 K(sin²(A/2)) / omega0, undamped), up to the "
                                   "largest amplitude measured.")
    return out


DAMPING_TERMS = (("viscous", "viscous_per_s", "viscous b", "1/s"),
                 ("quadratic", "quadratic_per_rad", "quadratic c", "1/rad"),
                 ("dry", "dry_rad_s2", "dry friction mu", "rad/s²"))


def _quoted(d: dict) -> str:
    """The damping figures people quote (and g from a given length), each with its error."""
    fig = d.get("damping_figures") or {}
    rows = []
    for key, se_key, label, unit, spec in (
            ("log_decrement", "log_decrement_se", "logarithmic decrement Λ = -δ T", "per period",
             ".5g"),
            ("damping_ratio", "damping_ratio_se", "damping ratio ζ = Λ / √(4π² + Λ²)", "",
             ".5g"),
            ("quality_factor", "quality_factor_se", "quality factor Q = 1 / (2ζ)", "", ".5g"),
            ("tau_s", "tau_se_s", "decay time τ = -1 / δ", "s", ".5g"),
            ("friction_rad_s2", None, "dry friction (torque per unit inertia)", "rad/s²",
             ".5g"),
            ("loss_per_half_swing_deg", None, "dry friction: amplitude lost per half swing",
             "deg", ".4g")):
        if key in fig:
            rows.append((label, _pm(fig[key], fig.get(se_key) if se_key else None, spec), unit))
    if d.get("g_m_s2") is not None:
        rows.append((f"g from the length {fmt(d.get('length_m'))} m and T0",
                     _pm(d["g_m_s2"], d.get("g_se_m_s2"), ".6g"), "m/s²"))
    if not rows:
        return "<p>No damping figures (no period and delta identified).</p>"
    return _kv_table(rows, "quoted")


def _damping(d: dict) -> str:
    dmp = d.get("damping")
    delta_grid = d.get("delta_at_amplitude") or []
    if not isinstance(dmp, Mapping) and not delta_grid:
        return "<p>No damping law identified (too few amplitudes).</p>"
    out = ""
    if isinstance(dmp, Mapping):
        se = dmp.get("se") or {}
        rows = [("law (lowest BIC)", f"<b>{fmt(dmp.get('law'))}</b>", "")]
        for term, key, label, unit in DAMPING_TERMS:
            if key in dmp:
                rows.append((label, _pm(dmp.get(key), se.get(term), ".6g"), unit))
        rows.append(("RMS residual of the amplitude losses",
                     fmt(dmp.get("rms_residual_deg"), ".3g"), "deg"))
        known = {"law", "se", "bic", "rms_residual_deg"} | {k for _, k, _, _ in DAMPING_TERMS}
        rows += [(k, _cell(v), "") for k, v in dmp.items() if k not in known]
        out += ('<p class="meta">phi\'\' = -omega0² sin(phi) - 2 b phi\' - c phi\' |phi\'| '
                "- mu sign(phi'); every combination of the terms is fitted to the amplitude "
                "losses, the one with the lowest BIC is used.</p>" + _kv_table(rows, "damping"))
        bic = dmp.get("bic") or {}
        if isinstance(bic, Mapping) and bic:
            best = min((v for v in bic.values() if isinstance(v, (int, float))), default=None)
            items = [{"law": k, "bic": v, "delta_bic": (v - best) if best is not None
                      and isinstance(v, (int, float)) else None,
                      "chosen": "yes" if k == dmp.get("law") else ""}
                     for k, v in sorted(bic.items(), key=lambda kv: (kv[1] is None, kv[1]))]
            out += ("<details><summary>candidate laws</summary>" + _list_table(
                items, [("law", "law", ""), ("bic", "BIC", ".5g"),
                        ("delta_bic", "ΔBIC", ".4g"), ("chosen", "chosen", "")],
                "damping-candidates") + "</details>")
    if delta_grid:
        out += _list_table(delta_grid, [("amplitude_deg", "amplitude [deg]", ".4g"),
                                        ("delta_per_s", "delta(A) [1/s]", ".6f")],
                           "delta-at-amplitude",
                           caption="The damping delta(A) of the fitted damping law at "
                                   "amplitude A (the paper's sign: negative for a decaying "
                                   "swing), up to the largest amplitude measured.")
    return out


SENSOR_ROWS = (("gain_t", "gain, tangential", "", ".5f"),
               ("gain_n", "gain, normal", "", ".5f"),
               ("cross_t_from_n", "cross-axis t from n", "", ".5f"),
               ("cross_n_from_t", "cross-axis n from t", "", ".5f"),
               ("misalignment_deg", "misalignment", "deg", ".4f"),
               ("bias_t_m_s2", "bias, tangential", "m/s²", ".5f"),
               ("bias_n_m_s2", "bias, normal", "m/s²", ".5f"),
               ("bias_drift_t_m_s2", "bias drift over the recording, tangential", "m/s²", ".5f"),
               ("bias_drift_n_m_s2", "bias drift over the recording, normal", "m/s²", ".5f"),
               ("bias_bend_t_m_s2", "bias drift's bend c (b + d s + c (s² - 1/3)), tangential",
                "m/s²", ".5f"),
               ("bias_bend_n_m_s2", "bias drift's bend c, normal", "m/s²", ".5f"),
               ("noise_t_m_s2", "noise per sample, tangential", "m/s²", ".4f"),
               ("noise_n_m_s2", "noise per sample, normal", "m/s²", ".4f"))


def _sensor(d: dict) -> str:
    s = d.get("sensor")
    if not isinstance(s, Mapping):
        return "<p>No sensor model.</p>"
    se = s.get("se") or {}
    rows = []
    for key, label, unit, spec in SENSOR_ROWS:
        if key in s:
            rows.append((label, _pm(s.get(key), se.get(key), spec), unit))
    known = {k for k, *_ in SENSOR_ROWS} | {"se"}
    rows += [(k, _cell(v), "") for k, v in s.items() if k not in known]
    return ('<p class="meta">readings = M · (specific force) + bias + drift · (t - t_mid) / '
            "(t_span/2), fitted with the motion; the noise is the RMS residual per sample "
            "(vibration included).</p>" + _kv_table(rows, "sensor"))


def _median(values) -> float | None:
    v = sorted(x for x in values or [] if isinstance(x, (int, float)) and math.isfinite(x))
    if not v:
        return None
    n = len(v)
    return v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])


def _uncertainties(d: dict) -> str:
    u = d.get("uncertainties")
    if not isinstance(u, Mapping):
        return "<p>No uncertainties.</p>"
    out = ['<p class="meta">Standard errors from the fit (residual noise propagated '
           "linearly); Table 2's by propagating the amplitudes' and turning times' errors "
           "into the means.</p>"]
    t2 = u.get("table2") or {}
    if t2:
        head = "<tr><th></th><th>left</th><th>right</th><th>average</th></tr>"
        rows = []
        for key, label, spec in (("period_s", "SE of T [s]", ".2e"),
                                 ("omega1_rad_s", "SE of omega1 [rad/s]", ".2e"),
                                 ("delta_per_s", "SE of delta [1/s]", ".2e")):
            v = t2.get(key) or {}
            cells = "".join(f"<td>{fmt(v.get(s), spec)}</td>" for s in ("left", "right",
                                                                        "average"))
            rows.append(f'<tr><th class="k">{_esc(label)}</th>{cells}</tr>')
        out.append(f'<table id="table2-se">{head}{"".join(rows)}</table>')
    rows = []
    for key, label, unit, spec in (("amplitudes_se_deg", "amplitude", "deg", ".3g"),
                                   ("turning_times_se_s", "turning time", "s", ".3g"),
                                   ("periods_se_s", "single period T", "s", ".3g")):
        vals = u.get(key)
        if isinstance(vals, list):
            fin = [x for x in vals if isinstance(x, (int, float)) and math.isfinite(x)]
            rows.append((f"{label}: median SE (max) over {len(vals)}",
                         f"{fmt(_median(fin), spec)} ({fmt(max(fin) if fin else None, spec)})",
                         unit))
    known = {"table2", "amplitudes_se_deg", "turning_times_se_s", "periods_se_s"}
    rows += [(k, _generic(v) if isinstance(v, (Mapping, list)) else _cell(v), "")
             for k, v in u.items() if k not in known]
    out.append(_kv_table(rows, "uncertainties"))
    fit = d.get("fit")
    if isinstance(fit, Mapping):
        frows = [("windows (one per turning point)", fmt(fit.get("windows")), ""),
                 ("windows used as measurements", fmt(fit.get("used")), ""),
                 ("iterations", fmt(fit.get("iterations")), ""),
                 ("converged", fmt(fit.get("converged")), ""),
                 ("turning points smoothed along the swing", fmt(fit.get("smoothed")), ""),
                 ("smoother's process noise (share of a window's own variance)",
                  fmt(fit.get("smoothing_process_noise")), "")]
        frows += [(k, _cell(v), "") for k, v in fit.items()
                  if k not in {"windows", "used", "iterations", "converged", "smoothed",
                               "smoothing_process_noise"}]
        out.append("<h3>The fit</h3>" + _kv_table(frows, "fit"))
    return "".join(out)


#: The unit of every analysis setting (``AnalysisConfig``, flattened); "" for a choice.
SETTING_UNITS = {
    "sample_rate": "Hz", "radius": "m", "method": "", "g": "m/s²", "tangential_sign": "",
    "mode1_threshold_deg": "deg", "decimation": "samples", "decimation_mode": "",
    "kalman.q_t": "(m/s²)² per sample", "kalman.q_n": "(m/s²)² per sample",
    "kalman.r_t": "(m/s²)²", "kalman.r_n": "(m/s²)²", "kalman.p0": "(m/s²)²",
    "spike_threshold": "m/s²", "range_g": "g", "hysteresis_min": "m/s²",
    "rest_tolerance": "m/s²", "stop_factor": "× noise level", "stop_noise_min": "m/s²",
    "stop_window_min": "s", "side_rule": "", "length": "m",
}


def used_settings(d: dict) -> list[tuple[str, Any]]:
    """The settings (flattened) the result's method uses: the common ones and its own
    (``Method.options``), so the improved method's report lists no Kalman filter."""
    settings = _flatten(d.get("settings") or {})
    classes = {c.name: c for kind in KINDS for c in methods_for(kind).values()}
    cls = classes.get(str(d.get("method")))
    if cls is None:                         # a method this version does not know: all
        return settings
    used = COMMON_OPTIONS | cls.options
    return [(k, v) for k, v in settings if k.split(".")[0] in used]


def _settings(d: dict) -> str:
    rows = [(k, _cell(v), SETTING_UNITS.get(k, "")) for k, v in used_settings(d)]
    note = ('<p class="meta">The settings the method uses (the paper\'s Kalman filter and '
            "decimation are the paper method\'s only).</p>" if _improved(d) else "")
    return note + _kv_table(rows, "settings")


def _with_se(items: list[Mapping], values: Any, key: str) -> list[Mapping]:
    """``items`` with ``values[i]`` added under ``key`` when there is one per item."""
    if not isinstance(values, list) or len(values) != len(items):
        return items
    return [{**it, key: v} for it, v in zip(items, values)]


#: Added to Fig. 6's caption when the rest before the release is off its a_t scale.
CLIPPED_REST = (" The a_t axis is scaled on the swing after the release; the rest before the "
                "release lies beyond it and is clipped.")


def _figures(figures: Mapping[str, bytes], improved: bool = False,
             notes: Mapping[str, str] | None = None) -> str:
    parts = []
    captions = FIGURE_CAPTIONS_IMPROVED if improved else FIGURE_CAPTIONS
    for name, png in figures.items():
        b64 = base64.b64encode(png).decode("ascii")
        cap = (captions.get(name) or FIGURE_CAPTIONS.get(name, name)) + \
            (notes or {}).get(name, "")
        parts.append(f'<figure id="{_esc(name)}"><img alt="{_esc(cap)}" '
                     f'src="data:image/png;base64,{b64}"><figcaption>{_esc(cap)}</figcaption>'
                     "</figure>")
    return "".join(parts)


def render_report(result, recording=None, truth=None, figures: bool = True,
                  title: str | None = None) -> str:
    """The report as one HTML string.

    Parameters
    ----------
    result : Result
    recording : Recording, optional
        The analysed recording (for the accelerations figure).
    truth : Truth or path-like, optional
        The simulator's truth: drawn in the angle figure and compared in a section.
    figures : bool
        Embed the figures (needs matplotlib).
    """
    if isinstance(truth, (str, os.PathLike)):
        truth = load_truth(truth)
    d = result.to_dict()
    name = Path(str(d.get("source") or "recording")).name
    title = title or f"pendulum-id report: {name}"
    sec: list[str] = [
        f"<h1>{_esc(title)}</h1>",
        f'<p class="meta">pendulum-id {_esc(__version__)}, method '
        f'<b>{_esc(d.get("method"))}</b>. Reference method: <i>Identification of pendulum '
        "oscillation parameters using MEMS accelerometer</i>, MM Science Journal 2016, DOI "
        "10.17973/MMSJ.2016_10_201685.</p>",
        f'<p class="meta">{_esc(METHOD_NOTES.get(d.get("method"), ""))}</p>'
        if d.get("method") in METHOD_NOTES else "",
        '<h2 id="s-summary">Summary</h2>', _summary(d),
        '<h2 id="s-table1">Table 1 - parameters for the prediction</h2>', _table1(d),
        '<h2 id="s-table2">Table 2 - identified parameters</h2>', _table2(d),
        '<h2 id="s-figures-quoted">Damping figures and g</h2>', _quoted(d),
    ]
    if _improved(d) or any(k in d for k in ("period_model", "damping", "sensor",
                                            "uncertainties")):
        sec += ['<h2 id="s-period-model">Period model</h2>', _period_model(d),
                '<h2 id="s-damping">Damping law</h2>', _damping(d),
                '<h2 id="s-sensor">Sensor model</h2>', _sensor(d),
                '<h2 id="s-uncertainties">Uncertainties</h2>', _uncertainties(d)]
    sec += [
        '<h2 id="s-prediction">Prediction error (eq. 6)</h2>', _prediction_stats(d),
        '<h2 id="s-events">Events</h2>', _events(d),
        '<h2 id="s-cleaning">Cleaning</h2>', _cleaning(d),
    ]
    warnings = d.get("warnings") or []
    if warnings:
        sec += ['<h2 id="s-warnings">Warnings</h2>', "<ul>" + "".join(
            f'<li class="warn">{_esc(w)}</li>' for w in warnings) + "</ul>"]
    if truth is not None:
        sec += ['<h2 id="s-truth">Against the simulator\'s truth</h2>',
                f"<pre>{_esc(compare_with_truth(result, truth))}</pre>"]
    if figures:
        notes = {}
        if recording is not None and len(recording.t) and tangential_limits(d, recording)[2]:
            notes["fig6_accelerations"] = CLIPPED_REST
        sec += ['<h2 id="s-figures">Figures</h2>',
                _figures(render_figures(result, truth=truth, recording=recording),
                         improved=_improved(d), notes=notes)]
    other = {k: v for k, v in d.items() if k not in KNOWN_KEYS}
    if other:
        sec.append('<h2 id="s-further">Further results</h2>')
        for k, v in other.items():
            sec += [f"<h3>{_esc(k)}</h3>", _generic(v)]
    sec.append('<h2 id="s-data">Data</h2>')
    unc = d.get("uncertainties") or {}
    data = {"amplitudes": _with_se(_with_se(d.get("amplitudes") or [],
                                            unc.get("amplitudes_se_deg"), "se_deg"),
                                   unc.get("turning_times_se_s"), "t_se_s"),
            "periods": _with_se(d.get("periods") or [], unc.get("periods_se_s"),
                                "period_se_s")}
    amp_cols = [("t", "t [s]", ".4f"), ("angle_deg", "amplitude [deg]", ".3f")]
    if data["amplitudes"] and "se_deg" in data["amplitudes"][0]:
        amp_cols += [("se_deg", "SE [deg]", ".3g")]
    if data["amplitudes"] and "t_se_s" in data["amplitudes"][0]:
        amp_cols += [("t_se_s", "SE of t [s]", ".2e")]
    per_cols = [("t", "t [s]", ".4f"), ("side", "side", ""), ("period_s", "T [s]", ".5f"),
                ("delta_per_s", "delta [1/s]", ".6f")]
    if data["periods"] and "period_se_s" in data["periods"][0]:
        per_cols.insert(3, ("period_se_s", "SE of T [s]", ".2e"))
    for key, label, cols in (
            ("amplitudes", "amplitudes", amp_cols),
            ("periods", "same-side periods", per_cols),
            ("predictions", "predictions", [("t", "t [s]", ".4f"),
                                            ("predicted_deg", "predicted [deg]", ".3f"),
                                            ("measured_deg", "measured [deg]", ".3f"),
                                            ("error_deg", "error [deg]", "+.3f"),
                                            ("mode", "mode", "d")]),
            ("bottom_passages", "bottom passages", [("t", "t [s]", ".4f"),
                                                    ("omega_rad_s", "omega [rad/s]", ".4f")])):
        items = data.get(key, d.get(key)) or []
        if key == "bottom_passages" and not items and _improved(d):
            continue                            # the improved method has none
        sec.append(f"<details><summary>{_esc(label)} ({len(items)})</summary>"
                   f"{_list_table(items, cols, 'data-' + key)}</details>")
    sec += ['<h2 id="s-settings">Settings</h2>', _settings(d)]
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{_esc(title)}</title><meta name=\"viewport\" "
            "content=\"width=device-width, initial-scale=1\">"
            f"<style>{STYLE}</style></head><body>\n" + "\n".join(sec) + "\n</body></html>\n")


def write_report(result, path: str | os.PathLike, recording=None, truth=None,
                 figures: bool = True) -> Path:
    """Render the report and write it atomically (temporary file, then rename)."""
    text = render_report(result, recording=recording, truth=truth, figures=figures)
    atomic_write(path, lambda fh: fh.write(text))
    return Path(path)
