"""The angle, angular velocity and angular acceleration at every sample, from the window
models of the improved method.

Between two turning points the courses of their two windows are blended with weights
cos^2 and sin^2 of the phase between them (a partition of unity), so the estimate is smooth
and each sample is given by the models fitted to the data around it, whatever the amplitude.
Before the release the arm is at its resting angle; after a stop, at the angle it stopped at.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from pendulum_id.core import physics
from pendulum_id.methods.eomfit.fit import (
    FitState,
    Samples,
    ordered,
    window_course,
)

CHUNK = 100_000            # samples per block (bounds the memory of the temporaries)


def angle_course(state: FitState, t: np.ndarray, release_t: float | None,
                 rest_angle: float | None, stop_t: float | None,
                 stop_angle: float | None,
                 swings=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """phi, phi', phi'' (rad, rad/s, rad/s^2) at times ``t`` from the fitted windows.

    ``swings``: the windows' half swings when already integrated (they do not depend on
    ``t``); a long ``t`` is evaluated in blocks of :data:`CHUNK` samples, all from those half
    swings, or (none given) each block from the windows it reaches
    (:func:`angle_course_at`: the same numbers, in the memory of a block).
    """
    t = np.asarray(t, dtype=float)
    state = ordered(state)
    win = state.windows
    K = len(win)
    if len(t) > CHUNK and K:
        at = angle_course_at(state, release_t, rest_angle, stop_t, stop_angle) \
            if swings is None else None
        parts = [at(t[i:i + CHUNK]) if at is not None else
                 angle_course(state, t[i:i + CHUNK], release_t, rest_angle, stop_t,
                              stop_angle, swings)
                 for i in range(0, len(t), CHUNK)]
        return tuple(np.concatenate([p[j] for p in parts]) for j in range(3))
    phi = np.zeros(len(t))
    om = np.zeros(len(t))
    eps = np.zeros(len(t))
    if K == 0:
        return phi, om, eps
    k = np.searchsorted(win.t0, t, side="right") - 1          # window at or before t
    k_lo = np.clip(k, 0, K - 1)
    k_hi = np.clip(k + 1, 0, K - 1)
    (p1, w1, e1, _), swings = window_course(state, t, k_lo, win.t0, win.amp, win.hold_back,
                                            state.w02, swings)
    (p2, w2, e2, _), _ = window_course(state, t, k_hi, win.t0, win.amp, win.hold_back,
                                       state.w02, swings)
    span = win.t0[k_hi] - win.t0[k_lo]
    x = np.where(span > 0, (t - win.t0[k_lo]) / np.where(span > 0, span, 1.0), 0.0)
    x = np.clip(x, 0.0, 1.0)
    wgt = np.cos(0.5 * math.pi * x) ** 2
    wgt = np.where(k < 0, 0.0, np.where(k >= K - 1, 1.0, wgt))
    # before the first turning point: its window alone; after the last: the last alone
    phi = wgt * p1 + (1 - wgt) * p2
    om = wgt * w1 + (1 - wgt) * w2
    eps = wgt * e1 + (1 - wgt) * e2
    if release_t is not None and rest_angle is not None:
        before = t < release_t
        phi[before], om[before], eps[before] = rest_angle, 0.0, 0.0
    if stop_t is not None and stop_angle is not None:
        after = t >= stop_t
        phi[after], om[after], eps[after] = stop_angle, 0.0, 0.0
    return phi, om, eps


def angle_course_at(state: FitState, release_t: float | None, rest_angle: float | None,
                    stop_t: float | None, stop_angle: float | None
                    ) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """:func:`angle_course` as a function of the times, for a course read block by block:
    each call integrates only the windows its times reach (the same numbers as the whole
    course at once), so the course of a long recording needs no memory of its length."""
    state = ordered(state)
    t0 = state.windows.t0
    K = len(t0)

    def at(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.asarray(t, dtype=float)
        if not K or not len(t):
            return angle_course(state, t, release_t, rest_angle, stop_t, stop_angle)
        # the window at or before the first time, to the one after the last time's
        k0 = max(int(np.searchsorted(t0, t[0], side="right")) - 1, 0)
        k1 = min(int(np.searchsorted(t0, t[-1], side="right")) + 1, K)
        w = state.windows
        sub = w.take(slice(k0, k1))
        return angle_course(replace(state, windows=sub), t, release_t, rest_angle, stop_t,
                            stop_angle)
    return at


def model_readings(state: FitState, t: np.ndarray, var: np.ndarray | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The readings (a_t, a_n) the fitted windows predict at times ``t``: their angle course
    (:func:`angle_course`) through the measurement equations and the sensor model.

    ``var``: the variance of each bin's sample times about ``t`` (:class:`fit.Samples`): the
    readings are then the bins' means, the mean of those at t - sqrt(var) and t + sqrt(var)
    (the Taylor series to the second order, as the fit's model of a bin: a bin w wide would
    otherwise read the swing (omega w)^2 / 24 small, in a_n's second harmonic four times that,
    and the residuals would take it for noise at the swing's frequency)."""
    t = np.asarray(t, dtype=float)
    if var is None or not np.any(var):
        phi, om, acc = angle_course(state, t, None, None, None, None)
        f_t, f_n = physics.specific_force(phi, om, acc, state.radius, state.g)
        return state.sensor.apply(f_t, f_n, t)
    s = np.sqrt(var)
    tq = np.concatenate([t - s, t + s])
    order = np.argsort(tq, kind="stable")           # the course is read in time order
    phi, om, acc = (np.empty_like(tq) for _ in range(3))
    phi[order], om[order], acc[order] = angle_course(state, tq[order], None, None, None, None)
    f_t, f_n = physics.specific_force(phi, om, acc, state.radius, state.g)
    n = len(t)
    return state.sensor.apply(0.5 * (f_t[:n] + f_t[n:]), 0.5 * (f_n[:n] + f_n[n:]), t)


def welch_power(x: np.ndarray, seg: int) -> np.ndarray:
    """Welch's periodogram of ``x``, unscaled: the mean over half-overlapping segments of
    ``seg`` samples, each less its mean and under a Hann window, of |rfft|^2, summed in
    order (np.mean's numbers, a segment's memory). The one-sided density is this times
    2 dt / sum(hann^2)."""
    win = np.hanning(seg)
    starts = range(0, len(x) - seg + 1, max(seg // 2, 1))
    power = np.zeros(seg // 2 + 1)
    for i in starts:
        power += np.abs(np.fft.rfft((x[i:i + seg] - x[i:i + seg].mean()) * win)) ** 2
    power /= len(starts)
    return power


def noise_ratio(state: FitState, samples: Samples, band: tuple[float, float] = (0.2, 4.0),
                resolution: float = 0.2) -> float:
    """How much of the residual noise reaches the slow swing: the residuals' spectral level
    in ``band`` (times the swing frequency f0), as the variance of white noise of that
    level, over the samples' own residual variance (1 for white noise).

    Vibration well above the swing frequency raises the sample noise but averages out of
    the fit; standard errors computed from the sample noise would overstate the uncertainty
    by this factor. The spectrum is Welch's (Hann windows of 1 / (``resolution`` f0), half
    overlapping) over the residuals of the samples in their order, each scaled to one raw
    sample's noise (a bin of k samples by sqrt(k)); block means over a fixed 0.1 s took a
    20 Hz vibration on a 63 Hz logger for noise of the swing (0.84 where the spectrum says
    0.3, and every standard error 2.5 times too wide).
    """
    S = samples
    y_t, y_n = model_readings(state, S.t, S.var)
    n = len(S.t)
    dt = float(np.median(np.diff(S.t))) if n > 1 else 0.0
    f0 = math.sqrt(state.w02) / (2.0 * math.pi)
    if n < 16 or dt <= 0:
        return 1.0
    seg = int(min(n, 2 ** math.ceil(math.log2(1.0 / (resolution * f0 * dt)))))
    f = np.fft.rfftfreq(seg, dt)
    sel = (f >= band[0] * f0) & (f <= band[1] * f0)
    if not sel.any():
        return 1.0
    hann2 = float(np.sum(np.hanning(seg) ** 2))
    ratios = []
    for r, sig in ((S.y_t - y_t, state.sigma[0]), (S.y_n - y_n, state.sigma[1])):
        power = welch_power(r * np.sqrt(S.count), seg)
        # one-sided density: 2 |X|^2 dt / sum(w^2); white noise of variance v has 2 v dt
        level = float(np.mean(power[sel])) / hann2
        ratios.append(math.sqrt(level) / sig)
    return float(np.clip(np.mean(ratios), 0.1, 10.0))
