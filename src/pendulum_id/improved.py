"""The improved method: the equation of motion fitted to both channels around every turning
point, with a sensor model and a damping law shared by the whole recording.

Steps (each in the module named):
1. cleaning (:mod:`clean`), then the paper's method as a coarse pass (:mod:`pipeline`): the
   release, the turning points it can see, a first period and damping;
2. the chain of windows: one per turning point from the release to the end, where the coarse
   pass missed one (small amplitudes) its time and amplitude are predicted from the last;
3. the joint fit (:mod:`fit`): A_k, t_k, omega0, the sensor model;
4. the damping law from the amplitudes (:mod:`damping`), and the fit again with it (under
   strong dry friction from a chain restarted by the law below 5 deg, :func:`reseed_tail`);
5. the angle at every sample from the window models (:mod:`estimate`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import physics
from .clean import Cleaner, CleanConfig
from .damping import DampingFit, fit_damping, half_swing_loss
from .errors import NoSwingError
from .events import robust_noise
from .fit import (GLOBALS, FitReport, FitState, RestBlock, Samples, SensorModel, Windows,
                  _grid, bin_samples, fit)
from .motion import DampingLaw, integrate_half_swings, period_at_amplitude, strong_dry

#: Width of the time bins the fit works on (s); at most this, at least one sample interval.
BIN_WIDTH = 0.01
#: Samples this close to the coarse release (s) are fitted one by one, not in bins (the
#: coarse release is within about 25 ms).
RAW_AROUND_RELEASE = 0.05
#: A damping law identified again that changes the loss per half swing by less than this
#: (rad) stands: no fit again with it.
LAW_TOLERANCE = math.radians(0.005)
#: At most this many rounds of identifying the damping law and fitting with it.
LAW_ROUNDS = 4
#: Half-width of a window, in periods: the turning point's own swing and the neighbours'.
WINDOW = 0.75


@dataclass
class ImprovedFit:
    """The fitted windows and everything the result needs from them."""

    state: FitState
    report: FitReport
    samples: Samples
    t_first: float
    t_last: float
    release_t: float | None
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


def extend_back(t0: np.ndarray, amp: np.ndarray, omega0: float, delta: float,
                t_start: float) -> tuple[np.ndarray, np.ndarray]:
    """Prepend the turning points the coarse pass missed between ``t_start`` and the first."""
    ts, amps = list(t0), list(amp)
    while True:
        half = 0.5 * float(period_at_amplitude(abs(amps[0]), omega0))
        if ts[0] - half < t_start + 0.5 * half:
            break
        ts.insert(0, ts[0] - half)
        amps.insert(0, -amps[0] * math.exp(-delta * half))
    return np.array(ts), np.array(amps)


def window_ranges(samples: Samples, t0: np.ndarray, amp: np.ndarray, omega0: float,
                  release_t: float | None, window: float = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample index ranges of the windows: WINDOW periods either side of each turning point
    (but not before the release, where the arm was held)."""
    half = (window or WINDOW) * period_at_amplitude(np.abs(amp), omega0)
    lo = t0 - half
    if release_t is not None:
        lo = np.maximum(lo, release_t)
    hold = np.zeros(len(t0), bool)
    if release_t is not None and len(t0):
        hold[0] = True                      # the first swing starts from the held arm
        lo[0] = float(samples.t[0])       # the whole rest: it ties the sensor to the angle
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
    # coarse turning points from the first one after the release (the first comes half a
    # period after it: anything much earlier is the release itself seen through the filter)
    quarter = 0.25 * 2.0 * math.pi / omega0
    tps = [tp for tp in coarse.turning_points
           if release_t is None or tp.t > release_t + quarter]
    if not tps:
        raise NoSwingError("no turning point after the release")
    delta = coarse_decay(tps)
    width = max(BIN_WIDTH, 1.0 / sample_rate)
    # the samples around the release one by one: phi'' steps there (by 6.6 m/s^2 in a_t at
    # 60 deg), and a bin holding the step matches no smooth model of the bin
    raw = (release_t - RAW_AROUND_RELEASE, release_t + RAW_AROUND_RELEASE) \
        if release_t is not None else None
    samples = bin_samples(t, a_t, a_n, width, raw)
    t0, amp = build_chain(tps, omega0, delta, float(t[-1]))
    t0, amp = extend_back(t0, amp, omega0, delta, release_t if release_t is not None
                          else float(t[0]))
    start, stop, hold = window_ranges(samples, t0, amp, omega0, release_t)
    keep = (stop - start) >= 8
    wins = Windows(t0[keep], amp[keep], start[keep], stop[keep], hold[keep])
    rests = []          # the rest before release is in the first window (held there)
    sigma = np.array([robust_noise(a_t), robust_noise(a_n)])
    sigma = np.maximum(sigma, 1e-3)
    t_mid, t_half = 0.5 * (t[0] + t[-1]), max(0.5 * (t[-1] - t[0]), 1e-3)
    law_given = law
    law = law or DampingLaw(viscous=-delta)
    state = FitState(wins, omega0 ** 2, SensorModel(t_mid=t_mid, t_half=t_half), law, radius,
                     g, rests, sigma)
    state, rep = fit(state, samples, max_iter=6, fit_sensor=False, fit_w02=False)
    state.sigma = residual_sigma(rep, samples, state)
    state, rep = fit(state, samples, max_iter=3, fit_sensor=False)
    for _ in range(4):                      # mend the chain where a window went astray
        state, n_bad = repair_chain(state, rep)
        if not n_bad:
            break
        state.windows = _ranges_for(samples, state.windows, math.sqrt(state.w02), release_t)
        state, rep = fit(state, samples, max_iter=6, fit_sensor=False)
    state = trim_tail(state, rep)           # windows past the end of the visible swing
    state, rep = fit(state, samples, max_iter=30)
    state.sigma = residual_sigma(rep, samples, state)
    inside = (float(t[0]), float(t[-1]))
    damping = None
    if law_given is None:
        # the damping law from the amplitudes, then the fit again with it, until the law
        # stands: the first law comes from windows below 5 deg that still follow the coarse
        # exponential decay (under dry friction that law has mu 10-70 % low). Each round
        # starts from the windows and the sensor model fitted before the first: the scale of
        # the amplitudes is weakly held by the data (with a small release near the centre of
        # oscillation, only by the pendulum's nonlinearity), and a wrong law bends the gains
        # and amplitudes along it by several percent, which later rounds undo only slowly.
        sensor0, windows0 = state.sensor, state.windows
        for _ in range(LAW_ROUNDS):
            sig = significant(state, rep) & within_data(state, *inside)
            new = fit_damping(state.windows.amp, state.w02, rep.se_local[:, 0], sig)
            if damping is not None and law_change(damping.law, new.law, state.windows.amp[sig],
                                                  state.w02) < LAW_TOLERANCE:
                break                       # the law stands: no need to fit again
            damping = new
            state.law = damping.law
            state.sensor, state.windows = sensor0, windows0
            state = reseed_tail(state, float(t[-1]))
            # under dry friction the longer windows reach over steps of a_t that the fit
            # handles less well: the turning point's own swing only (when dry friction takes
            # more than 0.05 deg a half swing)
            window = 0.5 if strong_dry(state.law, state.w02) else None
            state.windows = _ranges_for(samples, state.windows, math.sqrt(state.w02),
                                        release_t, window)
            state, rep = fit(state, samples, max_iter=15)
            state, rep = mend_chain(state, rep, samples, release_t, window)
    else:
        state, rep = mend_chain(state, rep, samples, release_t, None)
    return ImprovedFit(state, rep, samples, float(t[0]), float(t[-1]), release_t, damping)


def mend_chain(state: FitState, rep: FitReport, samples: Samples, release_t: float | None,
               window: float | None, rounds: int = 2) -> tuple[FitState, FitReport]:
    """Windows that went astray in the last fit (:func:`repair_chain`) restarted where the
    window before predicts them, and the fit again."""
    for _ in range(rounds):
        repaired, n_bad = repair_chain(state, rep)
        if not n_bad:
            break
        state = repaired
        state.windows = _ranges_for(samples, state.windows, math.sqrt(state.w02), release_t,
                                    window)
        state, rep = fit(state, samples, max_iter=10)
    return state, rep


def law_change(old: DampingLaw, new: DampingLaw, amplitudes: np.ndarray, w02: float) -> float:
    """The largest change of the loss per half swing (rad) between two damping laws at
    ``amplitudes``."""
    a = np.abs(amplitudes)
    return float(np.max(np.abs(half_swing_loss(a, w02, new) - half_swing_loss(a, w02, old)),
                        initial=0.0))


def model_release(state: FitState) -> tuple[float | None, float | None]:
    """(time, angle) where the first window's swing leaves the held arm, by the model; None
    where the first window holds no release or the swing does not reach it."""
    w = state.windows
    if not len(w) or not w.hold_back[0]:
        return None, None
    h, n = _grid(state, w.amp[:1], state.w02)
    bwd = integrate_half_swings(w.amp[:1], -1, state.w02, state.law, h, n, hold=[True])
    if not (np.isfinite(bwd.tau_turn[0]) and np.isfinite(bwd.phi_turn[0])):
        return None, None
    return float(w.t0[0] - bwd.tau_turn[0]), float(bwd.phi_turn[0])


def last_swinging(sig: np.ndarray) -> int:
    """Index of the last window with a swing before the first run of three without one."""
    idx = np.flatnonzero(sig)
    if not len(idx):
        return -1
    K = len(sig)
    for k in idx:
        if k + 3 < K and not sig[k + 1:k + 4].any():
            return int(k)
    return int(idx[-1])


def trim_tail(state: FitState, rep: FitReport, keep: int = 3) -> FitState:
    """Drop the windows after the swing has faded into the noise (or stuck), but ``keep``."""
    last = last_swinging(significant(state, rep))
    n = min(len(state.windows), max(last + 1 + keep, 3))
    if n == len(state.windows):
        return state
    w = state.windows
    win = Windows(w.t0[:n], w.amp[:n], w.start[:n], w.stop[:n], w.hold_back[:n])
    rep.se_local, rep.rms_window = rep.se_local[:n], rep.rms_window[:n]
    return FitState(win, state.w02, state.sensor, state.law, state.radius, state.g,
                    state.rests, state.sigma)


def reseed_tail(state: FitState, t_end: float,
                min_amplitude: float = math.radians(5.0)) -> FitState:
    """Under strong dry friction, restart the windows below ``min_amplitude`` from the motion
    the identified law predicts.

    The fits before the law is known follow the coarse decay, an exponential fitted to the
    amplitudes of at least ``min_amplitude`` (:func:`coarse_decay`). Below them that is an
    extrapolation, and under dry friction a poor one: the swing loses a fixed angle every
    half swing and stops. The windows there settle where that law put them (too large, out
    of step), and being the weakest in the chain they stay there and bend the sensor model.
    From the last window above ``min_amplitude`` each turning point follows from the one
    before by the equation of motion (:func:`predict_next`), until the swing sticks or the
    data end; the windows after the stick are no swing and go.
    """
    w = state.windows
    if not strong_dry(state.law, state.w02):
        return state
    big = np.flatnonzero(np.abs(w.amp) >= min_amplitude)
    if not len(big) or big[-1] >= len(w) - 1:
        return state
    k = int(big[-1])
    ts, amps = list(w.t0[:k + 1]), list(w.amp[:k + 1])
    # the law's turning points from there on, at most as many as there were
    for tn, an in follow_motion(state, ts[-1], amps[-1], len(w)):
        if tn + 0.5 * (tn - ts[-1]) > t_end:
            break
        ts.append(tn)
        amps.append(an)
    n = len(ts)
    hold = np.zeros(n, bool)
    hold[:k + 1] = w.hold_back[:k + 1]
    pad = np.zeros(n, np.int64)
    win = Windows(np.array(ts), np.array(amps), pad, pad, hold)   # ranges set by the caller
    return FitState(win, state.w02, state.sensor, state.law, state.radius, state.g,
                    state.rests, state.sigma)


def within_data(state: FitState, t_first: float, t_last: float) -> np.ndarray:
    """Windows whose turning point has data on both sides: one cut by the start or the end of
    the recording is no measurement of it."""
    w = state.windows
    half = 0.5 * period_at_amplitude(np.abs(w.amp), math.sqrt(state.w02))
    return (w.t0 - 0.6 * half >= t_first) & (w.t0 + 0.6 * half <= t_last)


def significant(state: FitState, rep: FitReport) -> np.ndarray:
    """Windows whose amplitude stands out of its uncertainty (a swing is still there)."""
    amp = np.abs(state.windows.amp)
    moving = state.w02 * np.sin(amp) > state.law.dry      # not held by dry friction
    return moving & (amp > np.maximum(4.0 * rep.se_local[:, 0], math.radians(0.05)))


def _ranges_for(samples: Samples, win: Windows, omega0: float, release_t,
                window: float | None = None) -> Windows:
    start, stop, hold = window_ranges(samples, win.t0, win.amp, omega0, release_t, window)
    return Windows(win.t0, win.amp, start, stop, hold)


def residual_sigma(rep: FitReport, samples: Samples, state: FitState) -> np.ndarray:
    """Noise per raw sample and channel from the window residuals (vibration included)."""
    med = np.median(rep.rms_window, axis=0)
    mean_count = float(np.median(samples.count))
    return np.maximum(med * math.sqrt(mean_count), 1e-4)


def propagate(state: FitState, t_end: float, max_windows: int = 500) -> FitState:
    """The windows, followed by the motion the model predicts from the last one to ``t_end``.

    Past the last window the data held no swing the fit could see (it faded into the noise);
    the course there is the identified motion carried on, not the last window's course frozen
    at the end of its grid.
    """
    w = state.windows
    if not len(w):
        return state
    ts, amps = [float(w.t0[-1])], [float(w.amp[-1])]
    reach = 0.87 * float(period_at_amplitude(min(abs(amps[0]), 3.0), math.sqrt(state.w02)))
    if ts[-1] + reach < t_end:
        for tn, an in follow_motion(state, ts[-1], amps[-1], max_windows):
            ts.append(tn)
            amps.append(an)
            if tn + reach >= t_end:
                break
    if len(ts) == 1:
        return state
    n = len(ts) - 1
    pad = np.zeros(n, np.int64)
    win = Windows(np.r_[w.t0, ts[1:]], np.r_[w.amp, amps[1:]], np.r_[w.start, pad],
                  np.r_[w.stop, pad], np.r_[w.hold_back, np.zeros(n, bool)])
    return FitState(win, state.w02, state.sensor, state.law, state.radius, state.g,
                    state.rests, state.sigma)


def follow_motion(state: FitState, t: float, amp: float, limit: int):
    """The turning points (time, angle) that follow (``t``, ``amp``) one after the other by the
    equation of motion, at most ``limit``; they end where the swing sticks (dry friction)."""
    for _ in range(limit):
        tn, an = predict_next(state, np.array([t]), np.array([amp]))
        if not (np.isfinite(tn[0]) and np.isfinite(an[0])) or tn[0] <= t:
            return                          # stuck: it rests at (t, amp)
        t, amp = float(tn[0]), float(an[0])
        yield t, amp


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


# ----------------------------------------------------------------------------- the result

def coarse_config(config) -> "AnalysisConfig":
    """The paper's method as the coarse pass: the same settings, but smoothed harder so a noisy
    or vibrating sensor still gives clean turning points (bandwidth about 8 Hz), and the side
    of each turning point told from a_t less its offset (``side_rule="offset"``)."""
    from .kalman import KalmanConfig
    from .pipeline import AnalysisConfig
    r = 0.022
    q = r * (2.0 * math.pi * 8.0 / config.sample_rate) ** 2
    return AnalysisConfig(sample_rate=config.sample_rate, radius=config.radius, method="paper",
                          g=config.g, tangential_sign=config.tangential_sign,
                          mode1_threshold_deg=config.mode1_threshold_deg,
                          kalman=KalmanConfig(q_t=q, q_n=q, r_t=r, r_n=r),
                          spike_threshold=config.spike_threshold, range_g=config.range_g,
                          side_rule="offset")


def find_stop(F: ImprovedFit, sig: np.ndarray) -> tuple[int, float | None, float | None]:
    """The last window with a swing in it, and the stop (time, angle) if the swing stopped.

    With dry friction the law is followed from the last measured amplitude until it sticks;
    without, the swing never stops (it may only fall below what the noise lets one see).
    """
    state = F.state
    K = len(state.windows)
    last = last_swinging(sig)
    if last < 0:
        return -1, None, None
    if state.law.dry <= 0.0:
        # without dry friction the swing never sticks; but once it has faded into the noise
        # for good (more than two periods of data without it) and the data there are those
        # of an arm at rest, not of the swing carried on, it is over for the user
        w = state.windows
        half = 0.5 * float(period_at_amplitude(abs(w.amp[last]), math.sqrt(state.w02)))
        end = float(w.t0[last] + half)
        if F.t_last > w.t0[last] + 5 * half and last < K - 1 and at_rest_after(F, end):
            return last, end, None
        return last, None, None
    return (last, *locate_stop(F, last))


def model_readings(state: FitState, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The readings (a_t, a_n) the fitted windows predict at times ``t``: their angle course
    (:func:`estimate.angle_course`) through the measurement equations and the sensor model."""
    from .estimate import angle_course
    phi, om, acc = angle_course(state, t, None, None, None, None)
    f_t, f_n = physics.specific_force(phi, om, acc, state.radius, state.g)
    return state.sensor.apply(f_t, f_n, t)


def at_rest_after(F: ImprovedFit, t_from: float, margin: float = 10.0) -> bool:
    """Whether the readings from ``t_from`` on are those of an arm at rest (a_t constant,
    a_n that of the arm hanging still) rather than of the identified swing carried on: the
    rest must fit them better by ``margin`` (chi^2)."""
    S, state = F.samples, F.state
    sel = S.t >= t_from
    if sel.sum() < 10:
        return False
    ts, cnt = S.t[sel], S.count[sel]
    y_t, y_n = model_readings(propagate(state, F.t_last), ts)
    swing = float((cnt * (((S.y_t[sel] - y_t) / state.sigma[0]) ** 2
                          + ((S.y_n[sel] - y_n) / state.sigma[1]) ** 2)).sum())
    r_t, r_n = state.sensor.apply(0.0, state.g, ts)
    z_t, z_n = S.y_t[sel] - r_t, S.y_n[sel] - r_n
    z_t = z_t - np.average(z_t, weights=cnt)             # the resting angle: free
    rest = float((cnt * ((z_t / state.sigma[0]) ** 2 + (z_n / state.sigma[1]) ** 2)).sum())
    return rest + margin < swing


def follow_chains(state: FitState, t0: float, amps: np.ndarray, n: int, t_last: float):
    """The turning points that follow (``t0``, ``amps[i]``) by the equation of motion, for
    every i at once: T, A (m, n + 1), NaN past each chain's end; L, how many each has; and
    whether each stuck (dry friction) rather than reaching ``t_last`` or ``n``."""
    m = len(amps)
    T = np.full((m, n + 1), np.nan)
    A = np.full((m, n + 1), np.nan)
    T[:, 0], A[:, 0] = t0, amps
    L = np.ones(m, np.int64)
    alive = np.ones(m, bool)
    natural = np.zeros(m, bool)
    for j in range(n):
        i = np.flatnonzero(alive)
        if not len(i):
            break
        stuck = state.law.dry >= state.w02 * np.abs(np.sin(A[i, j]))
        natural[i[stuck]] = True
        alive[i[stuck]] = False
        i = i[~stuck]
        if not len(i):
            break
        tn, an = predict_next(state, T[i, j], A[i, j])
        ok = np.isfinite(tn) & np.isfinite(an) & (tn > T[i, j]) & (tn <= t_last)
        alive[i[~ok]] = False
        i = i[ok]
        T[i, j + 1], A[i, j + 1] = tn[ok], an[ok]
        L[i] += 1
    return T, A, L, natural


def chain_costs(state: FitState, S: Samples, sel: np.ndarray, T: np.ndarray, A: np.ndarray,
                L: np.ndarray) -> np.ndarray:
    """(m, n + 1): chi^2 of each chain's course (:func:`follow_chains`) against the samples
    ``sel``, summed up to each of them (column s: the first s); chains in blocks (bounds the
    memory). a_t is the bin mean under strong dry friction, as in the fit."""
    from .fit import binned_tangential
    from .motion import evaluate, specific_force_and_rate
    ts, cnt = S.t[sel], S.count[sel]
    m = len(T)
    nodes = np.flatnonzero(np.isfinite(T.ravel()))
    h, n_grid = _grid(state, A.ravel()[nodes], state.w02)
    fwd = integrate_half_swings(A.ravel()[nodes], 1, state.w02, state.law, h, n_grid)
    first = np.concatenate([[0], np.cumsum(L)[:-1]])          # row of chain i's node 0
    binned = strong_dry(state.law, state.w02) and S.span is not None
    cost = np.zeros((m, len(ts) + 1))
    block = max(1, 200_000 // len(ts))
    for c0 in range(0, m, block):
        ci = np.arange(c0, min(c0 + block, m))

        def course(tq):
            k = np.empty((len(ci), len(tq)), np.int64)
            for j, i in enumerate(ci):
                k[j] = np.clip(np.searchsorted(T[i, :L[i]], tq, side="right") - 1, 0,
                               L[i] - 1)
            return evaluate(fwd, tq[None, :] - T[ci[:, None], k], state.law,
                            first[ci, None] + k)

        phi, om, acc, jerk = course(ts)
        f_t, f_n, _, _ = specific_force_and_rate(phi, om, acc, jerk, state.radius, state.g)
        if binned:
            half = 0.5 * S.span[sel]
            f_t, _ = binned_tangential(phi, om, acc, jerk, course(ts - half),
                                       course(ts + half), S.span[sel], state.radius, state.g)
        y_t, y_n = state.sensor.apply(f_t, f_n, ts)
        r2 = cnt * (((S.y_t[sel] - y_t) / state.sigma[0]) ** 2
                    + ((S.y_n[sel] - y_n) / state.sigma[1]) ** 2)
        cost[ci, 1:] = np.cumsum(r2, axis=1)
    return cost


def locate_stop(F: ImprovedFit, last: int, step: float = math.radians(0.005),
                max_chains: int = 400, max_half_swings: int = 200):
    """Where a swing under dry friction sticks, from the data after the last clear window.

    The half swings after the last clear window are too small to fit one by one, but the
    data over them still tell where the swing stuck: until then dry friction steps a_t by
    2 r mu at every turn, after it the readings are constant. From the last window's turning
    point the law is followed for amplitudes around the fitted one (that one is uncertain
    there: about 0.2 deg at 1 deg), and for each such chain the swing may stick at any of its
    turning points (the law's own sticking point among them). Each choice gives a course
    for the rest of the data, held after the sticking point at the chain's angle there; the
    one that fits the readings best wins. Returns (stop time, angle), or (None, None) if it
    swings on past the data.

    An arm that turns at less than twice the sticking angle theta_s = mu/omega0^2 (but beyond
    it) does not swing through the bottom again: it creeps to 2 theta_s - |A| on the same side
    and sticks there. During that creep its readings are nearly those of an arm at rest (a_t
    about g theta_s either way), so the data can hardly tell the two apart. Here the swing
    stops at the last turning point it reached through the bottom (the simulator's truth
    counts such a creep in).
    """
    state = F.state
    w, S = state.windows, F.samples
    t_k, a_k = float(w.t0[last]), float(w.amp[last])
    sgn = 1.0 if a_k >= 0 else -1.0
    spread = max(4.0 * float(F.report.se_local[last, 0]), math.radians(0.3))
    step = max(step, 2.0 * spread / max_chains)
    amps = sgn * (abs(a_k) + np.arange(-spread, spread + 0.5 * step, step))
    amps = amps[sgn * amps > 0]
    m = len(amps)
    # dry friction takes at least 2 mu/omega0^2 a half swing: they stick within n of them
    n = min(int(math.ceil((abs(a_k) + spread) * state.w02 / (2.0 * state.law.dry))) + 2,
            max_half_swings)
    T, A, L, natural = follow_chains(state, t_k, amps, n, F.t_last)
    t_end = min(F.t_last, float(np.nanmax(T)) + 3.0)
    sel = (S.t >= t_k) & (S.t <= t_end)
    if sel.sum() < 10:
        return None, None
    ts, cnt = S.t[sel], S.count[sel]
    swing_cost = chain_costs(state, S, sel, T, A, L)
    # held from sample s on at the chain's angle there, through the sensor model:
    # y - y(at rest at 0 deg) = M (g sin A, g (cos A - 1)), a constant pair per candidate
    z_t, z_n = (y - m0 for y, m0 in zip((S.y_t[sel], S.y_n[sel]),
                                         state.sensor.apply(0.0, state.g, ts)))

    def tail_sum(x):
        return np.concatenate([np.cumsum(x[::-1])[::-1], [0.0]])

    W, Zt, Zt2, Zn, Zn2 = (tail_sum(x) for x in (cnt, cnt * z_t, cnt * z_t ** 2, cnt * z_n,
                                                 cnt * z_n ** 2))
    M = state.sensor.m
    best = (math.inf, None, None)
    for i in range(m):
        s_c = np.searchsorted(ts, T[i, :L[i]], side="left")
        a = A[i, :L[i]]
        df_t, df_n = state.g * np.sin(a), state.g * (np.cos(a) - 1.0)
        c_t, c_n = M[0, 0] * df_t + M[0, 1] * df_n, M[1, 0] * df_t + M[1, 1] * df_n
        rest = ((Zt2[s_c] - 2 * c_t * Zt[s_c] + c_t ** 2 * W[s_c]) / state.sigma[0] ** 2
                + (Zn2[s_c] - 2 * c_n * Zn[s_c] + c_n ** 2 * W[s_c]) / state.sigma[1] ** 2)
        cost = swing_cost[i, s_c] + rest
        c = int(np.argmin(cost))
        if cost[c] < best[0]:
            e = c                           # a creep to the same side is no swing
            while e > 0 and A[i, e] * A[i, e - 1] > 0:
                e -= 1
            best = (float(cost[c]), float(T[i, e]), float(A[i, e]))
        if not natural[i] and swing_cost[i, -1] < best[0]:
            best = (float(swing_cost[i, -1]), None, None)     # swings on past the data
    return best[1], best[2]


def slow_noise_ratio(F: ImprovedFit, block: float = 0.1) -> float:
    """How much of the residual noise reaches the slow swing: the white-noise level seen in
    residual means over ``block`` s, over the level of the samples themselves.

    Vibration well above the swing frequency raises the sample noise but averages out of
    the fit; standard errors computed from the sample noise would overstate the uncertainty
    by this factor (about 1 for white noise).
    """
    S, state = F.samples, F.state
    y_t, y_n = model_readings(state, S.t)
    idx = np.floor((S.t - S.t[0]) / block).astype(np.int64)
    ratios = []
    for r, sig in ((S.y_t - y_t, state.sigma[0]), (S.y_n - y_n, state.sigma[1])):
        n = np.bincount(idx, weights=S.count)
        m = np.bincount(idx, weights=S.count * r)
        ok = n > 0
        z = m[ok] / n[ok] * np.sqrt(n[ok])          # white noise: std sig
        ratios.append(float(np.sqrt(np.median(z ** 2) / 0.4549)) / sig)  # median of chi2(1)
    return float(np.clip(np.mean(ratios), 0.1, 10.0))


def refit_after_stop(F: ImprovedFit, stop_t: float, t, a_t, a_n,
                     noise_scale: float) -> ImprovedFit:
    """The swing stopped at ``stop_t``: drop the windows after it, let the rest that follows
    calibrate the sensor (a second resting angle fixes the a_n gain against its offset), refit.
    """
    state = F.state
    w = state.windows
    keep = w.t0 <= stop_t + 1e-9
    if keep.sum() < 3:
        return F
    after = t > stop_t + 0.3
    rests = list(state.rests)
    if after.sum() >= 50:
        yt, yn = float(a_t[after].mean()), float(a_n[after].mean())
        rests.append(RestBlock(float(t[after].mean()), yt, yn, float(after.sum()),
                               math.atan2(yt, yn)))
    win = Windows(w.t0[keep], w.amp[keep], w.start[keep], w.stop[keep], w.hold_back[keep])
    new = FitState(win, state.w02, state.sensor, state.law, state.radius, state.g, rests,
                   state.sigma)
    new, rep = fit(new, F.samples, max_iter=15)
    rep.se_local = rep.se_local * noise_scale
    rep.se_global = rep.se_global * noise_scale
    return ImprovedFit(new, rep, F.samples, F.t_first, F.t_last, F.release_t, F.damping)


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


def analyze_improved(recording, config):
    """Batch driver of the improved method: a :class:`Result` like the paper's, and more."""
    from .identify import Parameters, Period, TurningPoint
    from .events import Release, Stop
    from .pipeline import Analyzer
    from .predict import MODE0, MODE1, MODE2, REST, STOPPED, Prediction, Table1
    from .result import Course, Result
    from .damping import delta_at

    if config.radius is None:
        from .errors import ParameterError
        raise ParameterError("the improved method needs the sensor's distance from the pivot: "
                             "give --radius M (or use --method paper)")
    source = str(recording.meta.get("source", ""))
    coarse_an = Analyzer(coarse_config(config), source=source)
    coarse_an.feed(recording.t, recording.a_t, recording.a_n)
    coarse = coarse_an.finish()
    cleaner = Cleaner(CleanConfig(config.sample_rate, config.range_g, config.spike_threshold,
                                  g=config.g))
    parts = [cleaner.process(recording.t, recording.a_t, recording.a_n), cleaner.finish()]
    t, a_t, a_n = (np.concatenate([p[i] for p in parts]) for i in range(3))
    F = fit_recording(t, a_t, a_n, config.sample_rate, config.radius, coarse, config.g)
    state, rep = F.state, F.report
    noise_scale = slow_noise_ratio(F)
    rep.se_local = rep.se_local * noise_scale
    rep.se_global = rep.se_global * noise_scale
    win = state.windows
    w0 = math.sqrt(state.w02)
    sig = significant(state, rep)
    inside = within_data(F.state, F.t_first, F.t_last)
    last, stop_t, stop_angle = find_stop(F, sig & inside)
    if stop_t is not None:
        F = refit_after_stop(F, stop_t, t, a_t, a_n, noise_scale)
        state, rep = F.state, F.report
        win = state.windows
        sig = significant(state, rep)
        inside = within_data(F.state, F.t_first, F.t_last)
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
    from .estimate import angle_course
    phi, om, eps = angle_course(state if stop else propagate(state, float(t[-1])), t,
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
            "tangential_sign": 1 if config.radius < L else -1,
            "period_at_amplitude": [{"amplitude_deg": math.degrees(a),
                                     "period_s": float(period_at_amplitude(a, w0))}
                                    for a in amps_grid],
        },
        "damping": (F.damping.to_dict() if F.damping else None),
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
    for ts in cleaner.report.spike_t:
        events.append({"t": ts, "kind": "spike"})
    med = np.median(rep.rms_window, axis=0)
    for k in np.flatnonzero((rep.rms_window > 2.0 * med).any(axis=1)):
        events.append({"t": float(win.t0[k]), "kind": "disturbance",
                       "rms_m_s2": [float(x) for x in rep.rms_window[k]]})
    return Result(
        method="improved", config=config, source=source,
        t_start=float(recording.t[0]), t_end=float(recording.t[-1]),
        release=release, stop=stop, turning_points=tps, bottom_passages=[],
        periods=periods, table2=table2, table1=table1, final_params=final,
        predictions=predictions, course=course, cleaning=cleaner.report,
        tangential_sign=details["period_model"]["tangential_sign"],
        tangential_sign_source="physics", skipped_same_side=0,
        warnings=list(coarse.warnings), details=details, extra_events=events)
