"""Where the swing ends: the last window with a swing in it and, under dry friction, the stop
(chains of turning points followed by the damping law until they stick, the best fit wins);
the noise that reaches the slow swing; the refit once the stop is known."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from pendulum_id.core.progress import Progress
from pendulum_id.methods.eomfit.chain import (
    ImprovedFit,
    data_end,
    last_swinging,
    predict_next,
    propagate,
)
from pendulum_id.methods.eomfit.estimate import model_readings
from pendulum_id.methods.eomfit.fit import (
    FitState,
    RestBlock,
    Samples,
    _grid,
    binned_tangential,
    fit,
    in_order,
)
from pendulum_id.methods.eomfit.motion import (
    bin_mean_correction,
    evaluate,
    held_by_friction,
    integrate_half_swings,
    period_at_amplitude,
    specific_force_and_rate,
    strong_dry,
)


#: A last creep to the same side shorter than this (rad) is not told from sticking at the turn
#: before it (about what the last fitted amplitudes resolve).
CREEP_VISIBLE = math.radians(0.05)
#: Nor is one that fits the data after it better by less than this (chi^2): whether the arm
#: creeps at all turns on its last amplitude against the sticking angle, both known to a few
#: hundredths of a degree there, and the data must call for the creep.
CREEP_EVIDENCE = 6.0
#: The least uncertainty (rad) of the angle a chain of turning points followed by the law
#: sticks at (the law's own, and the chain's amplitude there).
HELD_ANGLE_SD = math.radians(0.02)


def find_stop(F: ImprovedFit, sig: np.ndarray) -> tuple[int, float | None, float | None]:
    """The last window with a swing in it, and the stop (time, angle) if the swing stopped.

    With dry friction the law is followed from the last measured amplitude until it sticks;
    without, the swing never stops (it may only fall below what the noise lets one see).
    """
    state = F.state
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
        if F.t_last > w.t0[last] + 5 * half and last < len(w) - 1 \
                and at_rest_after(F, end, last):
            return last, end, None
        return last, None, None
    return (last, *locate_stop(F, last))


#: :func:`swing_left`: the readings are fitted in blocks of SWING_BLOCK periods, the first
#: SWING_BLOCKS of them (where a swing left is largest); a swing is left where their power
#: at its frequencies exceeds that at the control frequencies (CONTROL, in units of the
#: swing's) by SWING_Z standard deviations of the difference under noise alone.
SWING_BLOCK = 4.0
SWING_BLOCKS = 6
SWING_Z = 4.0
CONTROL = (0.7, 1.3, 1.6)


def block_power(t: np.ndarray, z: np.ndarray, w: np.ndarray, block: np.ndarray,
                omega: float) -> float:
    """The chi^2 a sinusoid at ``omega`` (rad/s) of its own amplitude and phase in each block
    (``block``: each sample's) takes from ``z`` (weights ``w``), each block's mean free: the
    sum over the blocks of b' A^-1 b less the mean's share, from the blocks' normal
    equations of (1, cos, sin)."""
    c, s = np.cos(omega * t), np.sin(omega * t)
    cols = (np.ones_like(t), c, s)
    nb = int(block.max()) + 1 if len(block) else 0
    A = np.empty((nb, 3, 3))
    b = np.empty((nb, 3))
    for i in range(3):
        b[:, i] = np.bincount(block, w * z * cols[i], nb)
        for j in range(i, 3):
            A[:, i, j] = A[:, j, i] = np.bincount(block, w * cols[i] * cols[j], nb)
    ok = np.linalg.det(A) > 1e-12 * np.maximum(A[:, 0, 0], 1e-300) ** 3
    if not ok.any():
        return 0.0
    x = np.linalg.solve(A[ok], b[ok][..., None])[..., 0]
    full = np.einsum("ki,ki->k", x, b[ok])
    mean = b[ok, 0] ** 2 / A[ok, 0, 0]
    return float(np.sum(full - mean))


def swing_left(t: np.ndarray, z_t: np.ndarray, z_n: np.ndarray, count: np.ndarray,
               omega: float, sigma: np.ndarray) -> bool:
    """Whether readings ``z_t, z_n`` (less the rest's) still hold a swing at ``omega``
    (rad/s): in blocks of SWING_BLOCK periods, each with its own amplitude and phase (the
    swing's own, not the law's carried on, whose phase may have drifted), a_t's power at the
    swing's frequency and a_n's at twice it (eq. 2 and 3: a_n swings by A^2), against the
    same at the CONTROL frequencies: the noise's level there, whatever its colour."""
    if len(t) < 10 or not omega > 0:
        return False
    block = ((t - t[0]) * omega / (2.0 * math.pi * SWING_BLOCK)).astype(np.int64)
    sel = block < SWING_BLOCKS
    t, z_t, z_n, count, block = t[sel], z_t[sel], z_n[sel], count[sel], block[sel]

    def power(m: float) -> float:
        return (block_power(t, z_t, count / sigma[0] ** 2, block, m * omega)
                + block_power(t, z_n, count / sigma[1] ** 2, block, 2.0 * m * omega))
    seen = power(1.0)
    control = float(np.mean([power(m) for m in CONTROL]))
    # under noise alone each is chi^2 with its variance twice its mean, the control's mean
    # over len(CONTROL) of them
    spread = math.sqrt(2.0 * control * (1.0 + 1.0 / len(CONTROL)))
    return seen > control + SWING_Z * spread


def at_rest_after(F: ImprovedFit, t_from: float, last: int, margin: float = 10.0) -> bool:
    """Whether the readings from ``t_from`` on are those of an arm at rest (a_t constant,
    a_n that of the arm hanging still) rather than of the identified swing carried on from
    window ``last``, the last measured one: the rest must fit them better by ``margin``
    (chi^2)."""
    S, state = F.samples, F.state
    sel = S.t >= t_from
    if sel.sum() < 10:
        return False
    ts, cnt = S.t[sel], S.count[sel]
    # the windows after it were fitted to what the swing, too small to see, left of itself
    # in the noise: carried on from them, the swing would look like a rest
    state = replace(state, windows=state.windows.take(slice(last + 1)))
    y_t, y_n = model_readings(propagate(state, data_end(F, t_from)), ts,
                              None if S.var is None else S.var[sel])
    r_t, r_n = state.sensor.apply(0.0, state.g, ts)

    def chi2(z_t, z_n):
        # both channels' offsets free in both: the resting angle of the rest, and a bias the
        # sensor model left over minutes (a_t's counted for the rest alone made a swing of
        # 2 deg near the centre of oscillation a stop; a_n's, against the small rise of its
        # mean a swing makes, kept a swing carried on 2 deg over an arm at rest): what
        # tells them apart is the swing in the readings
        z_t = z_t - np.average(z_t, weights=cnt)
        z_n = z_n - np.average(z_n, weights=cnt)
        return float((cnt * ((z_t / state.sigma[0]) ** 2 + (z_n / state.sigma[1]) ** 2)).sum())

    swing = chi2(S.y_t[sel] - y_t, S.y_n[sel] - y_n)
    rest = chi2(S.y_t[sel] - r_t, S.y_n[sel] - r_n)
    # and the readings hold no swing of their own: the law's carried on may have drifted out
    # of phase with the one still there (a swing of 3.7 deg near the centre of oscillation,
    # declared stopped 38 s before it did under dry friction, bench_sweep --seed 1 #173)
    return rest + margin < swing and not swing_left(
        ts, S.y_t[sel] - r_t, S.y_n[sel] - r_n, cnt, math.sqrt(state.w02), state.sigma)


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
        stuck = held_by_friction(state.law, state.w02, A[i, j])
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
        trig = (np.sin(phi), np.cos(phi))
        f_t, f_n, _, _ = specific_force_and_rate(phi, om, acc, jerk, state.radius, state.g,
                                                 trig=trig)
        if binned:
            half = 0.5 * S.span[sel]
            f_t, _ = binned_tangential(phi, om, acc, jerk, course(ts - half),
                                       course(ts + half), S.span[sel], state.radius, state.g,
                                       trig=trig)
        if S.var is not None:
            # the bins' means, as in the fit
            c_t, c_n = bin_mean_correction(S.var[sel], om, acc, jerk, *trig, state.law,
                                           state.w02, state.radius, state.g,
                                           tangential_rate=not binned)
            f_t, f_n = f_t + c_t, f_n + c_n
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
    about g theta_s either way), so the data can hardly tell the two apart; the law tells
    it, and the stop is where the creep ends, the arm's last turning point, unless the creep
    is shorter than CREEP_VISIBLE or fits the data better by less than CREEP_EVIDENCE than
    sticking at the turn before (a turn just past the sticking angle in the model may be
    one just inside it in truth).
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
    # the bins wholly after the last window's turning point: a bin across it holds the step
    # of a_t there (dry friction turns with phi'), which the chains' courses, all starting at
    # the turn, do not model (bench_scenarios' dry family at 200 Hz, seed 21: that bin alone
    # cost the chain from the fitted 1.03 deg 173 chi^2, one from 0.55 deg 58; the stop came
    # two half swings early)
    start = S.t - 0.5 * S.span if S.span is not None else S.t
    sel = (start >= t_k) & (S.t <= t_end)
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
    # how well the law tells the angle a chain sticks at: the sticking angle mu/omega0^2 to
    # its standard error, at least HELD_ANGLE_SD; as a_t
    se_mu = (F.damping.se.get("dry", 0.0) if F.damping is not None else 0.0)
    sd_t = max(se_mu / state.w02, HELD_ANGLE_SD) * state.g * abs(M[0, 0])
    # the best stop at a turning point and the best at the end of a creep, over all chains:
    # chains of nearly the same cost differ in whether their last turn lies beyond the
    # sticking angle (a creep) or within it, so a creep is taken only where it fits the data
    # better than every stop at a turn, not only its own chain's
    turn = (math.inf, None, None)
    creep = (math.inf, None, None)
    on = (math.inf, None, None)                              # swings on past the data
    for i in range(m):
        s_c = np.searchsorted(ts, T[i, :L[i]], side="left")
        a = A[i, :L[i]]
        df_t, df_n = state.g * np.sin(a), state.g * (np.cos(a) - 1.0)
        c_t, c_n = M[0, 0] * df_t + M[0, 1] * df_n, M[1, 0] * df_t + M[1, 1] * df_n
        # a_t at rest k: the chain's own (c_t) to within what the law tells the angle the
        # arm holds (sd_t), else what the samples after the sticking point say: a chain's
        # angle a few hundredths of a degree off would otherwise buy a creep that ends nearer
        # the data's (a_n barely moves with the angle: the chain's)
        p_d, p_c = W[s_c] / state.sigma[0] ** 2, 1.0 / sd_t ** 2
        k = (Zt[s_c] / state.sigma[0] ** 2 + c_t * p_c) / (p_d + p_c)
        rest = ((Zt2[s_c] - 2 * k * Zt[s_c] + k ** 2 * W[s_c]) / state.sigma[0] ** 2
                + (k - c_t) ** 2 * p_c
                + (Zn2[s_c] - 2 * c_n * Zn[s_c] + c_n ** 2 * W[s_c]) / state.sigma[1] ** 2)
        cost = swing_cost[i, s_c] + rest
        # where the arm sticks: at a turn, or where a creep to the same side ends; a creep
        # shorter than CREEP_VISIBLE is the law's guess, not the data's (a turn a little
        # inside the sticking angle sticks there): it counts as the turn before it
        same = np.r_[False, a[1:] * a[:-1] > 0]
        visible = same & np.r_[False, np.abs(a[:-1]) - np.abs(a[1:]) >= CREEP_VISIBLE]
        stop_at = np.arange(len(a)) - (same & ~visible)

        def best_of(mask):
            if not mask.any():
                return (math.inf, None, None)
            c = int(np.flatnonzero(mask)[np.argmin(cost[mask])])
            return (float(cost[c]), float(T[i, stop_at[c]]), float(A[i, stop_at[c]]))

        creep = min(creep, best_of(visible), key=lambda x: x[0])
        turn = min(turn, best_of(~visible), key=lambda x: x[0])
        if not natural[i] and swing_cost[i, -1] < on[0]:
            on = (float(swing_cost[i, -1]), None, None)
    best = creep if creep[0] < turn[0] - CREEP_EVIDENCE else turn
    if on[0] < min(turn[0], creep[0]):
        best = on
    return best[1], best[2]


#: The rest after a stop: the samples from REST_AFTER_STOP s after it, if there are at least
#: REST_MIN_SAMPLES of them.
REST_AFTER_STOP = 0.3
REST_MIN_SAMPLES = 50


def refit_after_stop(F: ImprovedFit, stop_t: float,
                     progress: Progress | None = None) -> ImprovedFit:
    """The swing stopped at ``stop_t``: drop the windows after it, let the rest that follows
    calibrate the sensor (a second resting angle fixes the a_n gain against its offset), refit
    (``progress`` follows the fit). The standard errors are the fit's own
    (:func:`uncertainty.set_joint_errors` makes them honest).
    """
    state = F.state
    w = state.windows
    keep = (w.t0 <= stop_t + 1e-9) & in_order(w.t0)
    if keep.sum() < 3:
        return F
    rests = list(state.rests)
    t_rest, yt, yn, count = F.samples.mean_after(stop_t + REST_AFTER_STOP)
    if count >= REST_MIN_SAMPLES:
        rests.append(RestBlock(t_rest, yt, yn, count, math.atan2(yt, yn)))
    win = w.take(keep)
    new = replace(state, windows=win, rests=rests)
    new, rep = fit(new, F.samples, max_iter=15, progress=progress)
    return ImprovedFit(new, rep, F.samples, F.t_first, F.t_last, F.release_t, F.damping,
                       F.radius_fit)
