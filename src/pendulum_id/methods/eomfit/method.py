"""The equation-of-motion method as a :class:`~pendulum_id.methods.base.Method`: one paper-method
pass (the coarse pass) over the stream, then the joint fit and the result."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from pendulum_id.core.config import AnalysisConfig, KalmanConfig
from pendulum_id.core.errors import NoSwingError
from pendulum_id.core.progress import Progress, report, span
from pendulum_id.core.records import (
    MODE0,
    MODE1,
    MODE2,
    REST,
    STOPPED,
    CleaningReport,
    Parameters,
    Period,
    Prediction,
    Release,
    Stop,
    Table1,
    TurningPoint,
)
from pendulum_id.core.result import Course, Result
from pendulum_id.methods.base import Method, Status, implausible
from pendulum_id.methods.eomfit.chain import (
    data_end,
    fit_recording,
    long_gaps,
    model_release,
    predict_next,
    propagate,
    significant,
    within_data,
)
from pendulum_id.methods.eomfit.damping import delta_at
from pendulum_id.methods.eomfit.estimate import angle_course
from pendulum_id.methods.eomfit.fit import GLOBALS
from pendulum_id.methods.eomfit.motion import period_at_amplitude
from pendulum_id.methods.eomfit.stop import (
    find_stop,
    refit_after_stop,
    slow_noise_ratio,
)
from pendulum_id.methods.paper.stream import PaperMethod

__all__ = ["EomFitMethod", "coarse_config", "fit_result"]

#: The share of :func:`fit_result`'s work the fit takes (the rest: the refit after a stop).
FIT_SHARE = 0.92


def _mean_se(values: np.ndarray, grads: list[tuple[np.ndarray, np.ndarray]],
             se: np.ndarray) -> tuple[float | None, float | None]:
    """Mean of per-period values and its standard error by linear propagation.

    ``grads`` gives, per value, the window indices it depends on and the derivatives.
    """
    if not len(values):
        return None, None
    n = len(values)
    g = np.zeros(len(se))
    for (ix, d) in grads:
        np.add.at(g, ix, d / n)
    return float(np.mean(values)), float(math.sqrt(float(((g * se) ** 2).sum())))


class EomFitMethod(Method):
    """The equation of motion fitted around every turning point, with a sensor model and a
    damping law shared by the whole recording (docs/design.md, the improved method).

    While the samples stream, one paper-method pass (the coarse pass, smoothed harder and with
    the side of a turning point told from a_t less its offset) gives the provisional course and
    keeps the cleaned samples; :meth:`finish` fits the model to them.

    Parameters
    ----------
    config : AnalysisConfig
        ``radius`` is optional: the fit estimates it (a given one that the data contradict
        is reported in a warning with the estimate).
    source : str
        A name for the data, copied into the result.
    """

    name = "improved"
    kinds = ("specific_force",)
    whole_run = True
    options = frozenset({"tangential_sign", "mode1_threshold_deg", "spike_threshold",
                         "range_g"})
    finish_share = 0.97                 # the coarse pass is quick, the fit is not
    summary = ("the improved method fits the equation of motion to the raw samples (no "
               "Kalman filter, no decimation); give --method paper for the paper's stages")

    def __init__(self, config: AnalysisConfig, source: str = "",
                 meta: Mapping[str, Any] | None = None) -> None:
        super().__init__(config, source, meta)
        self.coarse = PaperMethod(coarse_config(config), source=source, meta=meta,
                                  keep_samples=True)
        self.course = self.coarse.course    # the provisional course, until finish
        self._t_first: float | None = None
        self._t_last: float | None = None
        self._result: Result | None = None

    def feed(self, t: np.ndarray, a_t: np.ndarray, a_n: np.ndarray) -> Course:
        """Process one block: the coarse pass's course rows (provisional)."""
        if len(t):
            if self._t_first is None:
                self._t_first = float(t[0])
            self._t_last = float(t[-1])
        return self.coarse.feed(t, a_t, a_n)

    def status(self) -> Status:
        """The coarse pass's snapshot (the fit runs at the end)."""
        return self.coarse.status()

    def finish(self, progress: Progress | None = None) -> Result:
        """Finish the coarse pass and fit the model to the cleaned samples (``progress``
        follows the fits)."""
        if self._result is None:
            if self._t_first is None:
                raise NoSwingError("no samples")
            coarse = self.coarse.finish()
            t, a_t, a_n = self.coarse.cleaned_samples()
            self._result = fit_result(t, a_t, a_n, coarse, self.coarse.cleaner.report,
                                      self.config, self.source, self._t_first, self._t_last,
                                      notes=self.coarse.warnings,
                                      mean_a_n=self.coarse.mean_a_n, progress=progress)
        report(progress, 1.0)
        return self._result


#: The coarse pass's event detection runs at about this rate (Hz): the paper's 50 Hz.
COARSE_RATE = 50.0


def coarse_config(config: AnalysisConfig) -> AnalysisConfig:
    """The paper's method as the coarse pass: the same settings, but smoothed harder so a noisy
    or vibrating sensor still gives clean turning points (bandwidth about 8 Hz), decimated to
    about COARSE_RATE whatever the sample rate (the paper's 10 leaves 7.7 Hz of a 77 Hz
    logger, a few samples a period of a short pendulum), and the side of each turning point
    told from a_t less its offset (``side_rule="offset"``)."""
    r = 0.022
    q = r * (2.0 * math.pi * 8.0 / config.sample_rate) ** 2
    decimation = max(1, int(round(config.sample_rate / COARSE_RATE)))
    return replace(config, method="paper", kalman=KalmanConfig(q_t=q, q_n=q, r_t=r, r_n=r),
                   side_rule="offset", decimation=decimation)


def fit_result(t: np.ndarray, a_t: np.ndarray, a_n: np.ndarray, coarse: Result,
               cleaning: CleaningReport, config: AnalysisConfig, source: str,
               t_start: float, t_end: float, notes: Sequence[str] = (),
               mean_a_n: float | None = None, progress: Progress | None = None) -> Result:
    """The joint fit over the cleaned samples ``t, a_t, a_n``, seeded by the coarse pass's
    result, and the :class:`Result` from it (the paper's fields, and more).

    ``notes``: what the coarse pass noted on the data (not its own result's checks, which
    :func:`~pendulum_id.methods.base.implausible` makes again on this result, with the
    samples' ``mean_a_n``). ``progress(done, total)`` follows the fits.
    """
    F = fit_recording(t, a_t, a_n, config.sample_rate, config.radius, coarse, config.g,
                      progress=span(progress, 0.0, FIT_SHARE))
    state, rep = F.state, F.report
    noise_scale = slow_noise_ratio(F)
    rep.se_local = rep.se_local * noise_scale
    rep.se_global = rep.se_global * noise_scale
    win = state.windows
    w0 = math.sqrt(state.w02)
    sig = significant(state, rep)
    inside = within_data(F.state, F.t_first, F.t_last, F.samples)
    last, stop_t, stop_angle = find_stop(F, sig & inside)
    if stop_t is not None:
        F = refit_after_stop(F, stop_t, t, a_t, a_n, noise_scale,
                             progress=span(progress, FIT_SHARE, 1.0))
        state, rep = F.state, F.report
        win = state.windows
        sig = significant(state, rep)
        inside = within_data(F.state, F.t_first, F.t_last, F.samples)
        last = len(win) - 1
    use = np.zeros(len(win), bool)
    use[:last + 1] = True
    use &= inside & sig
    if stop_t is not None:
        use &= win.t0 <= stop_t + 1e-9      # after the stop there is no swing to measure
    k_idx = np.flatnonzero(use)
    t0, amp = win.t0[k_idx], win.amp[k_idx]
    se_a, se_t = rep.se_local[k_idx, 0], rep.se_local[k_idx, 1]
    tps = [TurningPoint(float(a), float(b)) for a, b in zip(t0, amp)]
    if len(tps) < 3:
        raise NoSwingError(f"only {len(tps)} turning point{'s' if len(tps) != 1 else ''} "
                           "measured (3 are needed for a period)")

    # release: where the first swing leaves the held arm (the model's own turning point)
    release = None
    rest_angle = state.rests[0].angle if state.rests else None
    if F.release_t is not None and len(win) and win.hold_back[0]:
        t_rel, phi_rel = model_release(state)
        # the angle it was held at: where the fitted first swing started (the rest block's
        # own angle carries the sensor model's calibration errors)
        if phi_rel is not None:
            rest_angle = phi_rel
        release = Release(t_rel if t_rel is not None else F.release_t, rest_angle,
                          coarse.release.rest_start)
    stop = None
    if stop_t is not None:
        after = t > stop_t + 0.3
        if after.sum() >= 50:           # the resting angle from the data, through the sensor model
            ft, fn = state.sensor.invert(a_t[after].mean(), a_n[after].mean(), t[after].mean())
            stop_angle = float(math.atan2(ft, fn))                                 # eq. 1
        stop = Stop(stop_t, stop_angle if stop_angle is not None else 0.0)

    # periods: every same-side pair of consecutive turning points (both measured)
    periods, grads_T, grads_d = [], [], []
    for j in range(len(k_idx) - 2):
        if k_idx[j + 2] - k_idx[j] != 2:
            continue                        # a window between them was not measured
        T = float(t0[j + 2] - t0[j])
        d = float(math.log(abs(amp[j + 2]) / abs(amp[j])) / T)
        periods.append(Period(float(t0[j]), "left" if amp[j] > 0 else "right", T, d,
                              float(amp[j]), float(amp[j + 2])))
        grads_T.append((np.array([j, j + 2]), np.array([-1.0, 1.0])))
        grads_d.append((np.array([j, j + 2]), np.array([-1.0 / (amp[j] * T),
                                                        1.0 / (amp[j + 2] * T)])))
    min_amp = math.radians(5.0)
    table2 = {"period_s": {}, "omega1_rad_s": {}, "delta_per_s": {}, "count": {},
              "se": {"period_s": {}, "omega1_rad_s": {}, "delta_per_s": {}}}
    for side in ("left", "right", "average"):
        sel = [i for i, p in enumerate(periods)
               if (side == "average" or p.side == side)
               and min(abs(p.amplitude1), abs(p.amplitude2)) >= min_amp]
        if not sel:
            sel = [i for i, p in enumerate(periods) if side == "average" or p.side == side]
        Tm, Tse = _mean_se(np.array([periods[i].period for i in sel]),
                           [grads_T[i] for i in sel], se_t)
        dm, dse = _mean_se(np.array([periods[i].delta for i in sel]),
                           [grads_d[i] for i in sel], se_a)
        table2["period_s"][side], table2["se"]["period_s"][side] = Tm, Tse
        table2["delta_per_s"][side], table2["se"]["delta_per_s"][side] = dm, dse
        table2["omega1_rad_s"][side] = 2 * math.pi / Tm if Tm else None
        table2["se"]["omega1_rad_s"][side] = 2 * math.pi / Tm ** 2 * Tse if Tm else None
        table2["count"][side] = len(sel)

    # predictions: the next amplitude from the fitted motion through each one (eq. 6)
    thr = math.radians(config.mode1_threshold_deg)
    t_next, a_next = predict_next(state, t0, amp)
    predictions = []
    for j in range(len(k_idx) - 1):
        if k_idx[j + 1] - k_idx[j] == 1 and np.isfinite(a_next[j]):
            predictions.append(Prediction(float(t0[j + 1]), float(a_next[j]), float(amp[j + 1]),
                                          MODE1 if abs(amp[j]) >= thr else MODE2))
    table1 = None
    params_at = lambda a: Parameters(float(period_at_amplitude(abs(a), w0)),  # noqa: E731
                                     2 * math.pi / float(period_at_amplitude(abs(a), w0)),
                                     float(delta_at(np.array([a]), state.w02, state.law)[0]))
    below = np.flatnonzero(np.abs(amp) < thr)
    if len(below):
        j = int(below[0])
        table1 = Table1(float(t0[j]), float(amp[j]), params_at(amp[j]))
    final = params_at(amp[-1]) if len(amp) else None

    # the angle at every sample
    end = data_end(F, float(win.t0[-1])) if len(win) else float(t[-1])
    phi, om, eps = angle_course(state if stop else propagate(state, end), t,
                                release.t if release else None, rest_angle,
                                stop.t if stop else None, stop.angle if stop else None)
    kk = np.clip(np.searchsorted(t0, t, side="right") - 1, 0, max(len(t0) - 1, 0))
    env = np.abs(amp[kk]) if len(amp) else np.zeros(len(t))
    mode = np.where(env >= thr, MODE1, MODE2)
    t_release = release.t if release else F.t_first
    period0 = 2 * math.pi / w0
    mode = np.where(t < t_release + 2 * period0, MODE0, mode)
    if release:
        mode = np.where(t < release.t, REST, mode)
    if stop:
        mode = np.where(t >= stop.t, STOPPED, mode)
    course = Course.from_rows(np.column_stack([t, phi, om, eps, mode]))

    # what else the improved method knows
    se_g = dict(zip(GLOBALS, rep.se_global))
    L = state.g / state.w02
    se_w02 = float(rep.se_global[0])
    amps_grid = np.radians([2.0, 5.0, 10.0, 20.0, 30.0, 40.0, 60.0])
    amps_grid = amps_grid[amps_grid <= max(np.abs(amp).max() if len(amp) else 0, 0.0) * 1.05]
    details = {
        "period_model": {
            "T0_s": period0, "T0_se_s": period0 * 0.5 * se_w02 / state.w02,
            "omega0_rad_s": w0, "omega0_se_rad_s": 0.5 * se_w02 / w0,
            "L_eq_m": L, "L_eq_se_m": state.g / state.w02 ** 2 * se_w02,
            "tangential_sign": 1 if state.radius < L else -1,
            "period_at_amplitude": [{"amplitude_deg": math.degrees(a),
                                     "period_s": float(period_at_amplitude(a, w0))}
                                    for a in amps_grid],
        },
        "damping": (F.damping.to_dict() if F.damping else None),
        "radius": dict(radius_figures(config.radius, *F.radius_fit), used_m=float(state.radius))
        if F.radius_fit else radius_figures(config.radius, float(state.radius),
                                            float(se_g["r"]), state.radius_prior),
        "delta_at_amplitude": [{"amplitude_deg": math.degrees(a), "delta_per_s": float(d)}
                               for a, d in zip(amps_grid,
                                               delta_at(amps_grid, state.w02, state.law))],
        "sensor": {
            "gain_t": float(state.sensor.m[0, 0]), "gain_n": float(state.sensor.m[1, 1]),
            "cross_t_from_n": float(state.sensor.m[0, 1]),
            "cross_n_from_t": float(state.sensor.m[1, 0]),
            "misalignment_deg": math.degrees(0.5 * (state.sensor.m[0, 1] - state.sensor.m[1, 0])),
            "bias_t_m_s2": float(state.sensor.b[0]), "bias_n_m_s2": float(state.sensor.b[1]),
            "bias_drift_t_m_s2": float(2 * state.sensor.d[0]),
            "bias_drift_n_m_s2": float(2 * state.sensor.d[1]),
            "noise_t_m_s2": float(state.sigma[0]), "noise_n_m_s2": float(state.sigma[1]),
            # standard errors under the names of the values they belong to
            "se": {"gain_t": float(se_g["m_tt"]), "gain_n": float(se_g["m_nn"]),
                   "cross_t_from_n": float(se_g["m_tn"]),
                   "cross_n_from_t": float(se_g["m_nt"]),
                   "bias_t_m_s2": float(se_g["b_t"]), "bias_n_m_s2": float(se_g["b_n"]),
                   "bias_drift_t_m_s2": float(2 * se_g["d_t"]),
                   "bias_drift_n_m_s2": float(2 * se_g["d_n"])},
        },
        "uncertainties": {
            "amplitudes_se_deg": [math.degrees(x) for x in se_a],
            "turning_times_se_s": [float(x) for x in se_t],
            "periods_se_s": [float(math.hypot(se_t[i], se_t[i + 2]))
                             for i in range(len(k_idx) - 2) if k_idx[i + 2] - k_idx[i] == 2],
            "table2": table2["se"],
        },
        "fit": {"windows": int(len(win)), "used": int(use.sum()), "iterations": rep.iterations,
                "converged": bool(rep.converged)},
    }
    events = []
    for ts in cleaning.spike_t:
        events.append({"t": ts, "kind": "spike"})
    med = np.median(rep.rms_window, axis=0)
    for k in np.flatnonzero((rep.rms_window > 2.0 * med).any(axis=1)):
        events.append({"t": float(win.t0[k]), "kind": "disturbance",
                       "rms_m_s2": [float(x) for x in rep.rms_window[k]]})
    res = Result(
        method="improved", config=config, source=source,
        t_start=t_start, t_end=t_end,
        release=release, stop=stop, turning_points=tps, bottom_passages=[],
        periods=periods, table2=table2, table1=table1, final_params=final,
        predictions=predictions, course=course, cleaning=cleaning,
        tangential_sign=details["period_model"]["tangential_sign"],
        tangential_sign_source="physics", skipped_same_side=0,
        warnings=list(notes), details=details, extra_events=events)
    res.warnings += implausible(res, mean_a_n, config.g)
    gaps = long_gaps(F.samples.t, period0, 1.0)
    res.warnings += unmeasured_warnings(t0, amp, data_end(F, float(t0[-1])) if len(t0)
                                        else t_end, stop is not None, period0, gaps)
    res.warnings += radius_warnings(details["radius"])
    return res


#: The amplitudes end while the swing is still this large (rad) with this many periods of
#: recording left and no stop: a part of the recording yields no amplitudes.
UNMEASURED_AMPLITUDE = math.radians(2.0)
UNMEASURED_PERIODS = 3.0


def unmeasured_warnings(t0: np.ndarray, amp: np.ndarray, t_last: float, stopped: bool,
                        period: float, gaps: Sequence[tuple[float, float]] = ()) -> list[str]:
    """A warning where a part of the recording yields no amplitudes: runs of more than two
    half periods between measured turning points (but for ``gaps`` in the data, (start,
    end) each), and an end of the amplitudes before the end of the data ``t_last`` while
    the swing was still large and did not stop."""
    out = []
    if not len(t0):
        return out
    holes = [k for k in np.flatnonzero(np.diff(t0) > 1.5 * period)
             if not any(s < t0[k + 1] and e > t0[k] for s, e in gaps)]
    if len(holes):
        k = int(holes[0])
        out.append(f"{len(holes)} stretch(es) of the swing yield no amplitudes (the first "
                   f"from {t0[k]:.2f} s to {t0[k + 1]:.2f} s)")
    left = t_last - float(t0[-1])
    if not stopped and abs(amp[-1]) >= UNMEASURED_AMPLITUDE and left > UNMEASURED_PERIODS * period:
        out.append(f"the amplitudes end at {t0[-1]:.2f} s at {math.degrees(abs(amp[-1])):.1f} "
                   f"deg, {left:.1f} s before the end of the data: the swing after it is "
                   "not measured")
    return out


#: A given radius is contradicted by the data when it is this many standard errors from the
#: estimate, and this far relatively (a tape measure's error, and the sensor model's).
RADIUS_Z = 4.0
RADIUS_REL = 0.02


def radius_figures(given: float | None, fitted: float, se: float,
                   prior: tuple[float, float] | None) -> dict:
    """What the result says of the radius: the one given, the fitted one and its standard
    error (m), the data's own estimate (the prior taken out) and whether it contradicts the
    given radius.

    The fit's r is the precision-weighted mean of the data's estimate and the prior's centre
    (to first order): 1/se^2 = 1/se_d^2 + 1/sd^2, r = (r_d/se_d^2 + c/sd^2) se^2, so
    r_d = (r/se^2 - c/sd^2) se_d^2. Where the prior holds r (the data tell it worse than
    the prior), there is no data estimate (None).
    """
    data, se_data = fitted, se
    if prior is not None and se > 0:
        c, sd = prior
        p_data = 1.0 / se ** 2 - 1.0 / sd ** 2
        if p_data > 1.0 / sd ** 2:
            data = (fitted / se ** 2 - c / sd ** 2) / p_data
            se_data = 1.0 / math.sqrt(p_data)
        else:
            data, se_data = None, None
    off = (given is not None and data is not None and abs(data - given) > RADIUS_Z * se_data
           and abs(data - given) > RADIUS_REL * given)
    return {"given_m": given, "estimate_m": fitted, "se_m": se, "data_estimate_m": data,
            "data_se_m": se_data, "contradicted": bool(off)}


def radius_warnings(fig: dict) -> list[str]:
    """A warning when the data contradict the radius given (:func:`radius_figures`)."""
    if not fig["contradicted"]:
        return []
    return [f"the data put the sensor at r = {fig['data_estimate_m']:.4g} m from the pivot "
            f"(standard error {fig['data_se_m']:.2g} m), not the {fig['given_m']:g} m given: "
            f"the results use {fig['estimate_m']:.4g} m"]
