"""The improved method: the equation of motion fitted to both channels around every turning
point, with a sensor model and a damping law shared by the whole recording.

Steps (each in the module named):
1. cleaning (:mod:`clean`), then the paper's method as a coarse pass (:mod:`pipeline`): the
   release, the turning points it can see, a first period and damping;
2. the chain of windows: one per turning point from the release to the end, where the coarse
   pass missed one (small amplitudes) its time and amplitude are predicted from the last;
3. the joint fit (:mod:`fit`): A_k, t_k, omega0, the sensor model;
4. the damping law from the amplitudes (:mod:`damping`), and the fit again with it;
5. the angle at every sample from the window models (:mod:`estimate`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import physics
from .clean import Cleaner, CleanConfig
from .damping import DampingFit, fit_damping
from .errors import NoSwingError
from .events import robust_noise
from .fit import (FitReport, FitState, RestBlock, Samples, SensorModel, Windows, _grid,
                  bin_samples, fit)
from .motion import DampingLaw, integrate_half_swings, period_at_amplitude

#: Width of the time bins the fit works on (s); at most this, at least one sample interval.
BIN_WIDTH = 0.01


@dataclass
class ImprovedFit:
    """The fitted windows and everything the result needs from them."""

    state: FitState
    report: FitReport
    samples: Samples
    t_first: float
    t_last: float
    release_t: float | None
    cleaned: tuple[np.ndarray, np.ndarray, np.ndarray]
    damping: DampingFit | None = None


def coarse_omega0(coarse) -> float:
    """omega0 from the coarse periods: T(A) = 4 K(sin^2(A/2))/omega0 solved for omega0."""
    if not coarse.periods:
        raise NoSwingError("no period found")
    vals = [float(period_at_amplitude(0.5 * (abs(p.amplitude1) + abs(p.amplitude2)), 1.0))
            / p.period for p in coarse.periods]
    return float(np.median(vals))


def coarse_decay(tps, min_amplitude: float = math.radians(5.0)) -> float:
    """Exponential decay rate (1/s, <= 0) of the coarse amplitudes: a line through ln|A|."""
    sel = [(tp.t, math.log(abs(tp.angle))) for tp in tps if abs(tp.angle) >= min_amplitude]
    if len(sel) < 4:
        return 0.0
    t, la = np.array(sel).T
    return min(float(np.polyfit(t, la, 1)[0]), 0.0)


def build_chain(coarse_tps, omega0: float, delta: float, t_end: float,
                min_amplitude: float = math.radians(0.05)) -> tuple[np.ndarray, np.ndarray]:
    """Turning times and amplitudes from the first coarse turning point to the end.

    A coarse turning point within a sixth of a period of the predicted one, on the other side,
    is taken; otherwise the prediction (half a period of the current amplitude later, the
    amplitude decayed by exp(delta T/2)).
    """
    ct = np.array([tp.t for tp in coarse_tps])
    ca = np.array([tp.angle for tp in coarse_tps])
    t, a = float(ct[0]), float(ca[0])
    ts, amps = [t], [a]
    if not math.isfinite(delta):
        delta = 0.0
    max_steps = int(4.0 * (t_end - t) * omega0 / math.pi) + 10     # half periods, generously
    for _ in range(max_steps):
        half = 0.5 * float(period_at_amplitude(abs(a), omega0))
        t_pred = t + half
        a_pred = -a * math.exp(delta * half)
        if t_pred + 0.5 * half > t_end or abs(a_pred) < min_amplitude:
            break
        j = int(np.searchsorted(ct, t_pred))
        best = None
        for i in (j - 1, j):
            if 0 <= i < len(ct) and abs(ct[i] - t_pred) < half / 3 and ca[i] * a < 0:
                if best is None or abs(ct[i] - t_pred) < abs(ct[best] - t_pred):
                    best = i
        if best is not None:
            t, a = float(ct[best]), float(ca[best])
        else:
            t, a = t_pred, a_pred
        ts.append(t)
        amps.append(a)
    return np.array(ts), np.array(amps)


def window_ranges(samples: Samples, t0: np.ndarray, amp: np.ndarray, omega0: float,
                  release_t: float | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample index ranges of the windows: from the turning point before to the one after."""
    half = 0.5 * period_at_amplitude(np.abs(amp), omega0)
    lo = t0 - half
    hold = np.zeros(len(t0), bool)
    if release_t is not None and len(t0):
        hold[0] = True                      # the first swing starts from the held arm
        lo[0] = max(t0[0] - half[0] - 0.3, float(samples.t[0]))
    hi = t0 + half
    start = np.searchsorted(samples.t, lo)
    stop = np.searchsorted(samples.t, hi)
    return start, stop, hold


def fit_recording(t: np.ndarray, a_t: np.ndarray, a_n: np.ndarray, sample_rate: float,
                  radius: float, coarse, g: float = physics.STANDARD_GRAVITY,
                  law: DampingLaw | None = None) -> ImprovedFit:
    """Run steps 2-4 on cleaned samples, given the coarse (paper) result."""
    if len(coarse.turning_points) < 3:
        raise NoSwingError("too few turning points for the improved method")
    omega0 = coarse_omega0(coarse)
    release_t = coarse.release.t if coarse.release else None
    # coarse turning points from the first one after the release
    tps = [tp for tp in coarse.turning_points
           if release_t is None or tp.t > release_t + 0.1]
    delta = coarse_decay(tps)
    width = max(BIN_WIDTH, 1.0 / sample_rate)
    samples = bin_samples(t, a_t, a_n, width)
    t0, amp = build_chain(tps, omega0, delta, float(t[-1]))
    start, stop, hold = window_ranges(samples, t0, amp, omega0, release_t)
    keep = (stop - start) >= 8
    wins = Windows(t0[keep], amp[keep], start[keep], stop[keep], hold[keep])
    rests = []
    if release_t is not None:
        sel = t < release_t - 0.05
        if sel.sum() >= 20:
            yt, yn = float(a_t[sel].mean()), float(a_n[sel].mean())
            rests.append(RestBlock(float(t[sel].mean()), yt, yn, float(sel.sum()),
                                   math.atan2(yt, yn)))
    sigma = np.array([robust_noise(a_t), robust_noise(a_n)])
    sigma = np.maximum(sigma, 1e-3)
    t_mid, t_half = 0.5 * (t[0] + t[-1]), max(0.5 * (t[-1] - t[0]), 1e-3)
    law_given = law
    law = law or DampingLaw(viscous=-delta)
    state = FitState(wins, omega0 ** 2, SensorModel(t_mid=t_mid, t_half=t_half), law, radius,
                     g, rests, sigma)
    state, rep = fit(state, samples, max_iter=6, fit_sensor=False, fit_w02=False)
    state.sigma = residual_sigma(rep, samples, state)
    state, rep = fit(state, samples, max_iter=6, fit_sensor=False)
    for _ in range(4):                      # mend the chain where a window went astray
        state, n_bad = repair_chain(state, rep)
        if not n_bad:
            break
        state.windows = _ranges_for(samples, state.windows, math.sqrt(state.w02), release_t)
        state, rep = fit(state, samples, max_iter=6, fit_sensor=False)
    state, rep = fit(state, samples, max_iter=30)
    state.sigma = residual_sigma(rep, samples, state)
    if law_given is None:                   # the damping law from the amplitudes, then refit
        sig = significant(state, rep)
        damping = fit_damping(state.windows.amp[sig], state.w02, rep.se_local[sig, 0])
        state.law = damping.law
        state.windows = _ranges_for(samples, state.windows, math.sqrt(state.w02), release_t)
        state, rep = fit(state, samples, max_iter=15)
    else:
        damping = None
    return ImprovedFit(state, rep, samples, float(t[0]), float(t[-1]), release_t,
                       (t, a_t, a_n), damping)


def significant(state: FitState, rep: FitReport) -> np.ndarray:
    """Windows whose amplitude stands out of its uncertainty (a swing is still there)."""
    return np.abs(state.windows.amp) > np.maximum(4.0 * rep.se_local[:, 0], math.radians(0.05))


def _ranges_for(samples: Samples, win: Windows, omega0: float, release_t) -> Windows:
    start, stop, hold = window_ranges(samples, win.t0, win.amp, omega0, release_t)
    return Windows(win.t0, win.amp, start, stop, hold)


def residual_sigma(rep: FitReport, samples: Samples, state: FitState) -> np.ndarray:
    """Noise per raw sample and channel from the window residuals (vibration included)."""
    med = np.median(rep.rms_window, axis=0)
    mean_count = float(np.median(samples.count))
    return np.maximum(med * math.sqrt(mean_count), 1e-4)


def predict_next(state: FitState, t0: np.ndarray, amp: np.ndarray):
    """The next turning point (time, angle) after each (t0, amp), by the equation of motion."""
    h, n = _grid(state, amp, state.w02)
    fwd = integrate_half_swings(amp, 1, state.w02, state.law, h, n)
    return t0 + fwd.tau_turn, fwd.phi_turn


def repair_chain(state: FitState, rep: FitReport) -> tuple[FitState, int]:
    """Replace windows that disagree with the motion predicted from the window before.

    A window is kept when its fit is good (residual RMS within 1.6 sigma on both channels)
    and its turning point lies where the previous one predicts it (within a tenth of a half
    period, and 0.3 deg or 10 % of the amplitude); otherwise it restarts from the prediction.
    """
    win = state.windows
    t0, amp = win.t0.copy(), win.amp.copy()
    t_next, a_next = predict_next(state, t0, amp)
    fit_ok = (rep.rms_window <= 1.6 * state.sigma / np.sqrt(3.0)).all(axis=1)
    n_bad = 0
    for k in range(1, len(t0)):
        tp, ap = t_next[k - 1], a_next[k - 1]
        if not (np.isfinite(tp) and np.isfinite(ap)):
            continue
        half = tp - t0[k - 1]
        ok = (abs(t0[k] - tp) < 0.1 * half
              and abs(amp[k] - ap) < max(math.radians(0.3), 0.1 * abs(ap)) and fit_ok[k])
        if not ok:
            n_bad += 1
            t0[k], amp[k] = tp, ap
            tn, an = predict_next(state, t0[k:k + 1], amp[k:k + 1])
            t_next[k], a_next[k] = tn[0], an[0]
    new = Windows(t0, amp, win.start, win.stop, win.hold_back)
    return FitState(new, state.w02, state.sensor, state.law, state.radius, state.g,
                    state.rests, state.sigma), n_bad
