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
from dataclasses import dataclass, field, replace

import numpy as np

from pendulum_id.core import physics
from pendulum_id.core.errors import NoSwingError
from pendulum_id.core.progress import Progress, report, span
from pendulum_id.core.records import TurningPoint
from pendulum_id.methods.eomfit.coarse import smoother_delay
from pendulum_id.methods.eomfit.damping import (
    HALF_SWINGS_AT_ONCE,
    DampingFit,
    fit_damping,
    half_swing_loss,
)
from pendulum_id.methods.eomfit.estimate import model_readings, noise_ratio, welch_power
from pendulum_id.methods.eomfit.fit import (
    FitReport,
    FitState,
    Samples,
    SensorModel,
    Windows,
    _grid,
    bin_samples,
    fit,
    ordered,
    release_of,
    residual_scales,
)
from pendulum_id.methods.eomfit.motion import (
    DampingLaw,
    integrate_half_swings,
    next_turn,
    period_at_amplitude,
    period_of,
    strong_dry,
)
from pendulum_id.methods.paper.events import robust_noise

#: The time bins the fit works on: :data:`BIN_WIDTH` s and one sample interval wide at
#: least; wider, up to a :data:`BINS_PER_PERIOD`-th of the small-amplitude period and
#: :data:`MAX_BIN_WIDTH` s, where that holds :data:`MIN_WIDE_BIN_SAMPLES` samples. The
#: model of a bin is its mean (:func:`motion.bin_mean_correction`), so the width costs
#: little accuracy: a 60 deg swing of a 0.1 m pendulum came out 0.0004 deg off in bins of
#: 10 ms (T/64) and 0.0016 in bins of 40 ms (T/16), where its value at the bin's time read
#: it 0.006 deg small in 10 ms bins. The fit's work follows the bins (the swinging hour
#: 9.7-9.9 -> 6.9-7.5 s). Wider still (a 6 m pendulum's T/40, 0.12 s) a sensor model far
#: off at the start slid along its weak directions (0.2-0.5 deg in five of 200 scenarios);
#: at 55 Hz, bins of two samples threw one chain half a swing off. Where they may be wider:
#: :func:`bin_width`.
BINS_PER_PERIOD = 40
BIN_WIDTH = 0.01
MAX_BIN_WIDTH = 0.04
MIN_WIDE_BIN_SAMPLES = 4
#: Samples this close to the coarse release (s) are fitted one by one, not in bins (the
#: coarse release is within about 25 ms).
RAW_AROUND_RELEASE = 0.05
#: A damping law identified again that changes the loss per half swing by less than this
#: (rad) stands: no fit again with it.
LAW_TOLERANCE = math.radians(0.005)
#: At most this many rounds of identifying the damping law and fitting with it.
LAW_ROUNDS = 4
#: The noise per sample the fit is weighted by is measured again after the law rounds; where
#: it moved by more than this factor on either channel the fit runs again under it
#: (:func:`refresh_noise`), at most NOISE_ROUNDS times.
NOISE_CHANGE = 1.25
NOISE_ROUNDS = 2
#: The share of :func:`fit_recording`'s work each stage reports as (the first fits, the
#: repairs of the chain, the full fit, the rounds of the damping law), for its progress: on
#: a 10-minute recording the stages before the law took 7 % of the time, its first two rounds
#: the rest (a third round found the law standing).
STAGES = {"first": (0.0, 0.02), "second": (0.02, 0.03), "repair": (0.03, 0.06),
          "full": (0.06, 0.1), "law": (0.1, 1.0)}
#: The share of the law's span each of its rounds reports as.
LAW_ROUND_SHARES = (0.45, 0.4, 0.1, 0.05)
#: A chain trimmed where its last window still swings this much (rad) is carried on once the
#: sensor model is fitted (:func:`extend_tail`).
EXTEND_ABOVE = math.radians(1.0)
#: ... at most this many times (each a fit of the chain carried on, its mends and a full fit).
EXTEND_ROUNDS = 2
#: The fits that place the windows (before the sensor model is fitted, and the mends of the
#: chain) end once a step gains less than this (chi^2, :func:`fit.fit`): placing a window
#: needs no more, the fits after them go on.
PLACE_CHI2 = 0.05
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
    #: The radius the fit estimated, its standard error and the prior it had (before a
    #: radius the data agree with is held at the one given).
    radius_fit: tuple[float, float, tuple[float, float] | None] | None = None
    #: What the fit has to say of itself for the result's warnings.
    notes: list[str] = field(default_factory=list)


def coarse_omega0(coarse) -> float:
    """omega0 from the coarse periods: T(A) = 4 K(sin^2(A/2))/omega0 solved for omega0."""
    if not coarse.periods:
        raise NoSwingError("no period found")
    amp = np.array([0.5 * (abs(p.amplitude1) + abs(p.amplitude2)) for p in coarse.periods])
    period = np.array([p.period for p in coarse.periods])
    return float(np.median(period_at_amplitude(amp, 1.0) / period))


def coarse_decay(tps, min_amplitude: float = math.radians(5.0)) -> float:
    """Exponential decay rate (1/s, <= 0) of the coarse amplitudes: a line through ln|A|."""
    sel = [(tp.t, math.log(abs(tp.angle))) for tp in tps if abs(tp.angle) >= min_amplitude]
    if len(sel) < 4:
        return 0.0
    t, la = np.array(sel).T
    return min(float(np.polyfit(t, la, 1)[0]), 0.0)


def coarse_laws(tps, omega0: float, delta: float,
                min_amplitude: float = math.radians(5.0)) -> tuple[DampingLaw, DampingLaw]:
    """First damping laws from the coarse amplitudes of at least ``min_amplitude``: the law
    of :func:`~pendulum_id.methods.eomfit.damping.fit_damping` over their half swings, or
    the exponential decay ``delta`` (1/s, <= 0) where they are too few.

    The coarse amplitudes carry the coarse pass's errors (a scale of a few percent, noise),
    but the shape of their decay is the law's: air drag at large angles takes degrees a half
    swing at 60 deg and tenths at 20, which no exponential follows, and the chain's windows
    are predicted one from the other by this law until the fitted amplitudes tell it better.

    Returns the law with a viscous term (some is in every pivot), as the exponential decay
    has, where the coarse amplitudes are too few: the chain's first check; and that law or
    air drag alone, where the data take it by COARSE_BIC over every law with a viscous term
    (a viscous term at its bound 0 is no law with one: c = 0.3 /rad from 85 deg, the losses
    all air drag's, read as viscous 0.31 1/s, 20 deg off at the first turning point): the
    law of a fit started again (:func:`fit_from`). As the chain's first check, air drag
    alone moved the scale of 7 % of the sweep's scenarios, half of them the worse
    (bench_sweep --seed 2 #74: 0.041 -> 0.136 deg).
    """
    ct = np.array([tp.t for tp in tps])
    ca = np.array([tp.angle for tp in tps])
    period = 2.0 * math.pi / omega0
    big = np.abs(ca) >= min_amplitude
    # a half swing: the next turning point, on the other side, half a period later
    pair = (big[:-1] & big[1:] & (ca[:-1] * ca[1:] < 0)
            & (np.diff(ct) > 0.3 * period) & (np.diff(ct) < 0.7 * period))
    exp = DampingLaw(viscous=-delta)
    if pair.sum() < 6:
        return exp, exp
    use = np.r_[pair, False] | np.r_[False, pair]
    found = fit_damping(ca, omega0 ** 2, None, use, require=("viscous",))
    air = fit_damping(ca, omega0 ** 2, None, use, require=("quadratic",))
    law = found.law if found.law.viscous > 0 else exp
    if air.terms == ("quadratic",) and air.bic["quadratic"] < min(
            found.bic.values(), default=math.inf) - COARSE_BIC:
        return law, air.law
    return law, law


#: :func:`coarse_laws`: air drag alone is taken where its BIC is this much below the best law
#: with a viscous term.
COARSE_BIC = 10.0


#: Prior width of a radius the user gave, relative (a tape measure's 4 mm on 0.42 m): where the
#: data tell r better they decide, and a given radius they contradict is reported.
RADIUS_PRIOR = 0.01
#: The first estimate (the extremes of a_n, within about 1 % where the swing decays) this far
#: from a given radius, relatively, releases the radius from the given one.
RADIUS_SEED_OFF = 0.1
#: The slope of :func:`a_n_extremes` seeds the radius where its standard error is at most
#: this (relative) ...
SLOPE_SE_SEED = 0.1
#: ... and where it agrees with the shape of the swings to this (relative). Over the 200
#: scenarios of bench_sweep.py (130 s) the line alone was off by 1.8 % (median), 39 % (95th
#: percentile); the shape by 0.9 % and 4.4 %. But the fit does not always end better from
#: the better seed: at 3 % the sweep lost one scenario (#75, 50 Hz, the radius found 26 %
#: off from a seed 3 % off) where 15 % lost another (#110: the line 11 % off).
SEED_AGREE = 0.15
#: The line through a_n's extremes takes the swings whose a_n rises by this share of the
#: largest rise and more (:func:`a_n_extremes`).
DEPTH_SHARE = 0.2
#: A coarse turning point whose a_n swings by this many times the coarse hysteresis is one
#: the chain may take (:func:`reliable_turns`).
RELIABLE_SWING = 8.0
#: Prior width of the radius where none is given, relative to the first estimate: the data
#: alone decide.
RADIUS_PRIOR_FREE = 0.3


def extreme_value(t: np.ndarray, y: np.ndarray, t_c: float, half: float) -> float | None:
    """The extreme value of ``y`` near ``t_c``: a quartic fitted to the samples within
    ``half`` of it, its maximum or minimum (by the sign of its curvature) over the middle 40 %
    (None with too few samples). The quartic follows a_n's extremes, which are flat but not
    parabolic over a fifth of a period. :func:`extreme_values` of the one centre."""
    v = float(extreme_values(t, y, np.array([t_c], float), half)[0])
    return v if math.isfinite(v) else None


#: Centres :func:`extreme_values` fits at a time (bounds the memory of the padded windows).
EXTREMES_AT_ONCE = 2048
#: Where :func:`extreme_values` reads the quartic: the middle 40 % of its window, 81 points.
_EXTREME_GRID = np.linspace(-0.4, 0.4, 81)


def extreme_values(t: np.ndarray, y: np.ndarray, centres: np.ndarray,
                   half: float) -> np.ndarray:
    """:func:`extreme_value` at each of ``centres`` (NaN where it has none): the quartics
    fitted all at once, by their normal equations in the window's own time (-1 .. 1, where
    they are well conditioned; numpy's polyfit solves the same least squares by an SVD).

    NaN where the extreme lies beyond the window's samples by more than their range: a
    quartic over samples on one side of a hole (lost samples, or the data's edge) reads it
    off a curve it extrapolates (a_n's "extreme" at -313 m/s^2 next to a burst of lost
    samples)."""
    centres = np.asarray(centres, float)
    out = np.full(len(centres), np.nan)
    powers = np.vander(_EXTREME_GRID, 5, increasing=True)            # (81, 5)
    for b in range(0, len(centres), EXTREMES_AT_ONCE):
        c = centres[b:b + EXTREMES_AT_ONCE]
        i0 = np.searchsorted(t, c - half)
        i1 = np.searchsorted(t, c + half)
        n = i1 - i0
        ok = n >= 9
        if not ok.any():
            continue
        m = int(n[ok].max())
        j = np.arange(m)[None, :]
        inside = ok[:, None] & (j < n[:, None])
        idx = np.where(inside, i0[:, None] + j, 0)
        x = np.where(inside, (t[idx] - c[:, None]) / half, 0.0)
        # the normal equations' sums of x^p (p = 0..8) and of y x^p (p = 0..4)
        xp = inside.astype(float)
        wy = np.where(inside, y[idx], 0.0)
        sums, ysums = [], []
        for p in range(9):
            sums.append(xp.sum(axis=1))
            if p < 5:
                ysums.append((xp * wy).sum(axis=1))
            xp = xp * x
        S = np.stack(sums, axis=1)                                    # (k, 9)
        A = S[:, np.add.outer(np.arange(5), np.arange(5))]           # (k, 5, 5)
        rhs = np.stack(ysums, axis=1)
        A[~ok] = np.eye(5)
        coef = np.linalg.solve(A, rhs[..., None])[..., 0]            # (k, 5), c0 first
        v = coef @ powers.T                                           # (k, 81)
        v = np.where(coef[:, 2] < 0, v.max(axis=1), v.min(axis=1))
        # an extreme beyond the samples' own range by more than that range is a curve
        # extrapolated over a hole in them (lost samples, the data's edge), not read
        lo = np.where(inside, y[idx], np.inf).min(axis=1)
        hi = np.where(inside, y[idx], -np.inf).max(axis=1)
        ok &= (v >= lo - (hi - lo)) & (v <= hi + (hi - lo))
        out[b:b + len(c)] = np.where(ok, v, np.nan)
    return out


@dataclass(frozen=True)
class Extremes:
    """What the extremes of a_n tell (:func:`a_n_extremes`).

    Attributes
    ----------
    turn : list of float or None
        a_n at each coarse turning point (a quartic's extreme; None where too few samples).
    bottom : list of float or None
        a_n at the bottom after each coarse turning point but the last (None where it or the
        turning points either side were not read, or they are not half a period apart).
    pairs : ndarray
        One row per swing between two turning points: the time of its bottom, a_n at its
        turning points (their mean) and at its bottom.
    slope : float or None
        2 r/L_eq: a_n's rise at the bottom over its dip at the turning points (None where
        the swings are too few or too small to tell it), and ``slope_se`` its standard error.
    """

    turn: list
    bottom: list
    pairs: np.ndarray
    slope: float | None
    slope_se: float = math.inf

    def gravity(self, slope: float) -> tuple[float, float, float] | None:
        """a_n of the arm hanging still, G + dG (t - t_mid) (m/s^2, as (G, dG, t_mid)), from
        the swings and 2 r/L_eq = ``slope``: at a turning point a_n = G cos A, at the bottom
        after it G + slope G (1 - cos A) (eq. 2, 3), so G = a_n(turn) + (a_n(bottom) -
        a_n(turn)) / (1 + slope), whatever the amplitude; a line in t through them (a bias
        that drifts). None without a swing."""
        if not len(self.pairs) or not slope > -1.0:
            return None
        tb, turn, bottom = self.pairs.T
        G = turn + (bottom - turn) / (1.0 + slope)
        t_mid = float(tb.mean())
        if len(G) < 3 or np.ptp(tb) <= 0.0:
            return float(np.median(G)), 0.0, t_mid
        coef, _ = _line(np.column_stack([np.ones_like(tb), tb - t_mid]), G)
        return float(coef[0]), float(coef[1]), t_mid


def a_n_extremes(t: np.ndarray, a_n: np.ndarray, tps, omega0: float,
                 g: float = physics.STANDARD_GRAVITY,
                 min_depth: float = 0.02) -> Extremes:
    """The extremes of a_n at the coarse turning points and at the bottoms between them, and
    the line through them.

    At a turning point of amplitude A, phi' = 0 and a_n = G cos A (eq. 3, G = g times a_n's
    gain, plus its bias); at the bottom between two of them the energy gives phi'^2 =
    2 omega0^2 (1 - cos A), so a_n there is G + 2 (r/L_eq) (G - G cos A) (eq. 2, L_eq =
    g/omega0^2). With x = g - a_n at the turning points (the mean of the two either side,
    which takes out the damping between them to first order) and y = a_n - g at the bottom
    between, y = s x + (G - g)(1 + s) with s = 2 r/L_eq: no amplitude enters, only a_n
    itself. The line through (x, y) has s for its slope; a bias drifting in time adds a term
    in t, fitted where the swing decays enough to tell them apart (the slope then known to
    1 %). Where the amplitudes hardly change, the line goes through the origin (G = g).

    ``t, a_n``: the samples; ``tps``: the coarse pass's turning points (their times); the
    swings whose a_n rises less than ``min_depth`` (m/s^2) from turn to bottom are left out.
    """
    period = 2.0 * math.pi / omega0
    half = 0.1 * period
    ct = np.array([tp.t for tp in tps], float)
    turn = [None if not math.isfinite(v) else float(v)
            for v in extreme_values(t, a_n, ct, half)]
    mids = extreme_values(t, a_n, 0.5 * (ct[:-1] + ct[1:]), half) if len(ct) > 1 else []
    bottoms: list[float | None] = []
    rows = []
    for j in range(len(ct) - 1):
        bottom = None
        if turn[j] is not None and turn[j + 1] is not None \
                and 0.3 * period < ct[j + 1] - ct[j] < 0.7 * period \
                and math.isfinite(mids[j]):
            bottom = float(mids[j])
        bottoms.append(bottom)
        if bottom is None or bottom - max(turn[j], turn[j + 1]) < min_depth:
            continue
        rows.append((0.5 * (ct[j] + ct[j + 1]), 0.5 * (turn[j] + turn[j + 1]), bottom))
    pairs = np.array(rows).reshape(-1, 3)
    if len(rows):
        # the swings of a fifth of the largest's rise and more: the extremes of faded ones
        # carry noise that x and y share, and noise in x flattens the line (1.19 for 1.83
        # with the tail of a swing stopped by dry friction in)
        rise = pairs[:, 2] - pairs[:, 1]
        pairs = pairs[rise >= DEPTH_SHARE * rise.max()]
    if len(pairs) < 4:
        return Extremes(turn, bottoms, pairs, None)
    tt, x, y = pairs[:, 0], g - pairs[:, 1], pairs[:, 2] - g
    depth = x + y                              # (1 + s) G (1 - cos A): the swing's size
    if np.ptp(depth) > 0.2 * np.max(depth):    # amplitudes decay enough to tell the intercept
        X = np.column_stack([x, np.ones_like(x)])
        if len(x) >= 8:
            Xt = np.column_stack([X, (tt - tt.mean()) / max(float(np.ptp(tt)), 1e-9)])
            with_t = _line(Xt, y)
            if with_t[1][0] < 0.01 * abs(with_t[0][0]):
                X = Xt
    else:                                   # one amplitude: through the origin
        X = x[:, None]
    coef, se = _line(X, y)
    slope, slope_se = float(coef[0]), float(se[0])
    if not math.isfinite(slope):
        return Extremes(turn, bottoms, pairs, None)
    return Extremes(turn, bottoms, pairs, slope, slope_se)


def _line(X: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The least-squares coefficients of y ~ X and their standard errors."""
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    dof = max(len(y) - X.shape[1], 1)
    s2 = float(((y - X @ coef) ** 2).sum()) / dof
    cov = s2 * np.linalg.pinv(X.T @ X)
    return coef, np.sqrt(np.maximum(np.diag(cov), 0.0))


def radius_from_extremes(t: np.ndarray, a_n: np.ndarray, tps, omega0: float,
                         g: float = physics.STANDARD_GRAVITY) -> float | None:
    """The sensor's radius r (m) from the extremes of a_n (:func:`a_n_extremes`: r =
    s L_eq / 2 with L_eq = g/omega0^2), or None where they do not tell it."""
    slope = a_n_extremes(t, a_n, tps, omega0, g).slope
    r = None if slope is None else 0.5 * slope * g / omega0 ** 2
    return r if r is not None and math.isfinite(r) and r > 0 else None


def reread_amplitudes(tps, ext: Extremes, slope: float) -> list:
    """The coarse turning points with their amplitudes read again from a_n's extremes
    (:func:`a_n_extremes`): A = arccos(a_n / G) (eq. 3) with G, a_n of the arm hanging
    still, from the swings and 2 r/L_eq = ``slope`` (:meth:`Extremes.gravity`). The coarse
    pass reads them through its filter, which makes the dips shallower, and against g, so
    that a gain or a bias of a few percent on a_n reads as degrees at 10 deg and less. The
    side stays the coarse pass's; without G, or an extreme, a turning point keeps its
    amplitude."""
    grav = ext.gravity(slope)
    if grav is None:
        return list(tps)
    G, dG, t_mid = grav
    out = []
    for tp, v in zip(tps, ext.turn):
        if v is None:
            out.append(tp)
            continue
        c = min(1.0, max(-1.0, v / (G + dG * (tp.t - t_mid))))
        out.append(TurningPoint(tp.t, math.copysign(math.acos(c), tp.angle)))
    return out


def shape_radii(t: np.ndarray, a_t: np.ndarray, tps, omega0: float, ext: Extremes,
                g: float = physics.STANDARD_GRAVITY) -> tuple[float | None, float | None]:
    """The sensor's radius r (m) from the shape of each swing, where the extremes of a_n
    alone do not tell it (:func:`a_n_extremes`: a swing that hardly decays, a bias that
    drifts): a_t swings by R = g u sin A either side of its offset (eq. 3 at the turning
    points, u = 1 - r/L_eq), a_n rises by D = g (1 - cos A)(3 - 2 u) from a turning point to
    the bottom (eq. 2 with the energy). With kappa = R^2 / (2 g D) and c = (1 + cos A)/2,
    u^2 c + 2 kappa u - 3 kappa = 0, whose root of the sign of u (a_t's swing against the
    coarse sides) gives r = L_eq (1 - u); the median over the swings. The channels' gains
    (a few percent) enter kappa, and u by half as much: a seed for the fit, not an estimate.
    a_n's extremes are those of ``ext`` (:func:`a_n_extremes` over the same ``tps``). None
    with fewer than four swings that tell it.

    Returns that radius, and the one against every side flipped (the other root: the
    mirror, :func:`sides_mirrored`), from the same pass over the turning points."""
    period = 2.0 * math.pi / omega0
    half = 0.1 * period
    ct = np.array([tp.t for tp in tps])
    side = np.array([math.copysign(1.0, tp.angle) for tp in tps])
    turn_n = ext.turn
    turn_t = [None if not math.isfinite(v) else float(v)
              for v in extreme_values(t, a_t, ct, half)]
    us, mirror = [], []
    for j in range(len(ct) - 1):
        bottom = ext.bottom[j]      # None where a_n's turns were not read or half a period apart
        if bottom is None or turn_t[j] is None or turn_t[j + 1] is None \
                or side[j] * side[j + 1] >= 0:
            continue
        D = bottom - 0.5 * (turn_n[j] + turn_n[j + 1])
        swing = 0.5 * (turn_t[j] - turn_t[j + 1]) * side[j]          # g u sin A
        if D <= 0.0:
            continue
        kappa = swing ** 2 / (2.0 * g * D)
        c = 0.5 * (1.0 + min(1.0, 0.5 * (turn_n[j] + turn_n[j + 1]) / g))
        if not (c > 0.0 and math.isfinite(kappa)):
            continue                # no swing's turning points (a_n below -g): misread
        root = math.sqrt(kappa * kappa + 3.0 * kappa * c)
        inside, beyond = (-kappa + root) / c, (-kappa - root) / c
        us.append(inside if swing > 0 else beyond)
        mirror.append(beyond if swing > 0 else inside)
    if len(us) < 4:
        return None, None

    def radius(u):
        r = (1.0 - float(np.median(u))) * g / omega0 ** 2
        return r if r > 0 else None
    return radius(us), radius(mirror)


#: :func:`radius_seed`: a seed further than this factor from a radius given is no radius the
#: user could have measured.
GIVEN_FACTOR = 2.0


def radius_seed(ext: Extremes, r_shape: float | None, omega0: float,
                g: float = physics.STANDARD_GRAVITY,
                given: float | None = None) -> tuple[float | None, bool]:
    """The radius the fit starts from, and whether it is a precise one: the line through
    a_n's extremes (:func:`a_n_extremes`, within 1 % where it holds: precise) where the shape
    of the swings (:func:`shape_radii`, within several percent, but no bias or drift
    of a_n enters it) agrees with it to SEED_AGREE, or it alone tells r; else the shape's,
    unless a radius was ``given`` that the shape is more than GIVEN_FACTOR from and the line
    within it. The line's own standard error misses a drift of a_n's bias that the decay of
    the swing hides (the line then slides by tens of percent, and a radius given tens of
    percent off may lie that way too: 1.33 times the radius from the line, 1.29 given, 0.98
    from the shape); the shape reads a_t's swing against the coarse pass's sides, which
    vibration near the logger's Nyquist frequency can confuse (3.3 times the radius from the
    shape, 1.01 from the line, 0.78 given), and no radius a user measured is off by a factor
    of two."""
    r_line = None if ext.slope is None else 0.5 * ext.slope * g / omega0 ** 2
    if r_line is not None and not (r_line > 0 and ext.slope_se < SLOPE_SE_SEED * ext.slope):
        r_line = None
    if r_shape is None or (r_line is not None and abs(r_line / r_shape - 1.0) <= SEED_AGREE):
        return r_line, r_line is not None
    if r_line is not None and given is not None and given > 0 \
            and abs(math.log(r_shape / given)) > math.log(GIVEN_FACTOR) \
            and abs(math.log(r_line / given)) <= math.log(GIVEN_FACTOR):
        return r_line, False
    return r_shape, False


def reliable_turns(tps, hysteresis: float, ratio: float,
                   g: float = physics.STANDARD_GRAVITY, keep: int = 3) -> list:
    """The coarse turning points the chain may follow: the first ``keep``, and those whose
    a_n swings by RELIABLE_SWING times the coarse pass's ``hysteresis`` or more (a_n rises by
    g (1 - cos A)(1 + 2 r/L_eq) from a turning point to the bottom, ``ratio`` = r/L_eq).
    Below that the coarse pass finds minima of a_n that noise moves by a good part of a
    half period, and the chain is better predicted by the motion than taken from them."""
    out = []
    for i, tp in enumerate(tps):
        swing = physics.normal_rise(tp.angle, ratio, g)
        if i < keep or swing >= RELIABLE_SWING * hysteresis:
            out.append(tp)
    return out


#: :func:`law_round_holds`: a window of this share of the largest amplitude and more is not
#: to sit at the very time of the one before.
ORDER_SHARE = 0.25

#: :func:`law_round_holds`: two windows this close in time (s) sit at the very same time.
SAME_TIME = 1e-9


def law_round_holds(windows: Windows) -> bool:
    """Whether a law round's fit kept turning points a swing can have: amplitudes finite and
    none over the top (180 deg), and no window of ORDER_SHARE of the largest amplitude and
    more at the very time of the one before (the faded windows of an arm stuck by dry
    friction at its stop are there; a swing's windows two noisy half swings swap may cross
    a little). A law from windows gone astray throws the amplitudes over the top (621 deg in
    bench_sweep #75), or sticks the arm at its first turning point, every later window held
    there at the amplitude it had (bench_sweep --mid-swing --seed 3 #172: 28 of 30 windows at
    12.4 s, 4.4 deg). A bound on how far a round may move them would refuse the right law
    too: under air drag at 85 deg the first law round moves the amplitudes fitted under the
    coarse exponential decay by more than 5 %."""
    amp = windows.amp
    if not np.all(np.isfinite(amp)) or np.any(np.abs(amp) > math.pi):
        return False
    if len(amp) < 2:
        return True
    large = np.abs(amp[1:]) >= ORDER_SHARE * float(np.max(np.abs(amp)))
    return not bool(np.any(large & (np.abs(np.diff(windows.t0)) <= SAME_TIME)))


#: A fitted sensor model whose gains or cross-talk are this far from the ideal sensor's (1
#: and 0; four times the fit's prior width) may have slid along a trade of the gains with
#: the law and the amplitudes (:func:`sensor_off`); beyond the turn of its mount, it is one
#: no mount has (:func:`mount_turn`, the result's warning).
SENSOR_IMPLAUSIBLE = 0.2


def mount_turn(m: np.ndarray) -> tuple[float, np.ndarray]:
    """The sensor model's matrix ``m`` (2 x 2) as the turn of its mount in the swing plane
    and what is left: the angle alpha (rad) of the rotation nearest ``m`` and R(-alpha) m,
    symmetric (its gains on the diagonal, the axes' cross-talk beyond the turn off it)."""
    m = np.asarray(m, dtype=float)
    alpha = math.atan2(m[1, 0] - m[0, 1], m[0, 0] + m[1, 1])
    c, s = math.cos(alpha), math.sin(alpha)
    return alpha, np.array([[c, s], [-s, c]]) @ m


def sensor_off(state: FitState) -> float:
    """How far the sensor model's gains and cross-talk are from the ideal sensor's (1 and 0):
    the largest of |M - I|, its turn included. A fit that slid turns the mount too: over the
    sweep's mounts of +-5 deg, five of seed 3's fits started again where their turn alone
    put them 0.2 off, and came out better (#25: 0.094 -> 0.048 deg); a mount turned by 15
    deg is started again for nothing (the fit again turns it too, and is not taken)."""
    return float(np.abs(state.sensor.m - np.eye(2)).max())


class PhaseMeter:
    """Where a_n has its minimum near a predicted turning point, from the binned samples.

    a_n = r phi'^2 + g cos(phi) is least at each turning point and repeats every half swing
    (eq. 3): over the half swing centred on a predicted turning point t_c it is, to first
    order, c - D cos(2 pi (tau - delta) / half) with tau = t - t_c. A linear least-squares
    fit of (1, cos, sin) gives the offset delta of the turning point and its standard error.
    The fit uses every bin of the half swing, where the coarse pass's extremum detector sees
    a few: at 2.5 deg and 0.03 m/s^2 of noise the offset is known to a few ms.
    """

    def __init__(self, t: np.ndarray, a_n: np.ndarray, weight: np.ndarray | None = None):
        self.t, self.y = np.asarray(t, float), np.asarray(a_n, float)
        self.w = np.ones(len(self.t)) if weight is None else np.asarray(weight, float)

    def offset(self, t_c: float, half: float) -> tuple[float, float, float] | None:
        """(delta, its standard error) in s and D (m/s^2); None where the half swing has too
        few bins or a_n no minimum near t_c."""
        lo, hi = np.searchsorted(self.t, (t_c - 0.5 * half, t_c + 0.5 * half))
        if hi - lo < PHASE_MIN_BINS:
            return None
        x = (2.0 * math.pi / half) * (self.t[lo:hi] - t_c)
        w, y = self.w[lo:hi], self.y[lo:hi]
        X = np.empty((3, hi - lo))
        X[0] = 1.0
        np.cos(x, out=X[1])
        np.sin(x, out=X[2])
        Xw = X * w
        G = Xw @ X.T
        det = float(np.linalg.det(G))
        if not abs(det) > 1e-12 * float(G[0, 0]) ** 3:
            return None
        Gi = np.linalg.inv(G)
        coef = Gi @ (Xw @ y)
        r = y - coef @ X
        var = float(r @ (w * r)) / max(float(G[0, 0]) / float(w.mean()) - 3.0, 1.0)
        a, b = float(coef[1]), float(coef[2])
        d2 = a * a + b * b
        cov = var * Gi[1:, 1:]
        # no swing in a_n: its D no more than PHASE_MIN_D of its standard errors
        var_dd = (a * a * cov[0, 0] + 2 * a * b * cov[0, 1] + b * b * cov[1, 1]) / max(d2, 1e-300)
        if not d2 > PHASE_MIN_D ** 2 * var_dd or not d2 > 0.0:
            return None
        scale = half / (2.0 * math.pi)
        delta = scale * math.atan2(-b, -a)
        var_d = scale ** 2 * (b * b * cov[0, 0] - 2 * a * b * cov[0, 1] + a * a * cov[1, 1]) \
            / (d2 * d2)
        return delta, math.sqrt(max(var_d, 0.0)), math.sqrt(d2)


#: A half swing with fewer bins than this gives :class:`PhaseMeter` no offset, nor one whose
#: a_n swings by no more than this many of its standard errors.
PHASE_MIN_BINS = 12
PHASE_MIN_D = 3.0
#: The chain's tracking of the turning times where no coarse turning point is taken
#: (:func:`build_chain`): the spread a half swing adds to the predicted time (relative to the
#: half swing), that of the period's relative error per half swing, and the first
#: uncertainty of that error (the coarse omega0).
PHASE_TIME_NOISE = 2e-3
PHASE_RATE_NOISE = 1e-5
PHASE_RATE_START = 1e-3
#: An offset beyond this many of its standard deviations (with the prediction's) is no
#: measurement of the turning point (a_n's minimum of a disturbance).
PHASE_GATE = 3.0
#: The standard error of a coarse turning point's time, relative to the half swing.
PHASE_COARSE = 0.1
#: The meter comes in after this many half swings without a coarse turning point of
#: PHASE_OVERRIDE_BELOW or more: a blind prediction drifts with the half swings it spans
#: (1e-4 of omega0 is a sixth of a period in 1700), and over a few dozen it stays within
#: what the fit brings back, where a_n read on a chain not yet fitted can mislead it (a
#: 130 s recording under air drag lost 79 % of its amplitudes, a 4.5 deg swing in noise
#: read at half its frequency fitted 60 deg amplitudes where the chain alone gave up).
PHASE_BLIND_AFTER = 50
#: A coarse turning point of this amplitude (rad) or more is taken as it is: a_n is no
#: cosine there, and under strong air drag no even function about the turn (at 58 deg its
#: minimum sat tens of ms off the turn, and 79 % of the amplitudes were lost).
PHASE_OVERRIDE_BELOW = math.radians(15.0)
#: a_n's swing D the meter reads must be within this factor of the one the predicted
#: amplitude makes (g (1 - cos A)(1 + 2 r/L_eq) / 2), else it is no measurement of this
#: swing (noise, vibration, a chain whose period is not the swing's: a 4.5 deg swing read at
#: half its frequency locked onto noise and fitted 60 deg amplitudes where the chain alone
#: gave up).
PHASE_SWING_FACTOR = 3.0


def build_chain(coarse_tps, omega0: float, delta: float, t_end: float,
                min_amplitude: float = math.radians(0.05),
                gaps: list[tuple[float, float]] = (),
                meter: PhaseMeter | None = None, ratio: float | None = None,
                g: float = physics.STANDARD_GRAVITY) -> tuple[np.ndarray, np.ndarray]:
    """Turning times and amplitudes from the first coarse turning point to the end.

    A coarse turning point within a sixth of a period of the predicted one, on the other side,
    is taken; otherwise the prediction (half a period of the current amplitude later, the
    amplitude decayed by exp(delta T/2)). Across a gap in the data (``gaps``: (start, end)
    of each, see :func:`long_gaps`) nothing is predicted: the chain goes on from the first
    coarse turning point after it, or ends.

    With a ``meter``, the predicted times follow the data: a Kalman filter of the time and
    the period's relative error takes each coarse turning point taken and, where none is,
    a_n's own minimum (:class:`PhaseMeter`, after PHASE_BLIND_AFTER half swings without a
    large coarse turning point; below PHASE_OVERRIDE_BELOW in place of a coarse turning point
    it tells more precisely; with ``ratio`` = r/L_eq, only where a_n swings by what the
    predicted amplitude makes, PHASE_SWING_FACTOR). Blind, an error of 1e-4 in the coarse
    omega0 puts the chain a sixth of a period off within 1700 half swings (a swinging hour
    whose swing falls below the coarse pass's reliable turning points after 20 minutes),
    where no fit brings its windows back.
    """
    ct = np.array([tp.t for tp in coarse_tps])
    ca = np.array([tp.angle for tp in coarse_tps])
    # from the first with an amplitude (one read as 0 next to the release, a_n's extreme
    # there above g, would end the chain at once: 1 window of a 59 deg swing)
    first = np.flatnonzero(np.abs(ca) >= min_amplitude)
    if len(first):
        ct, ca = ct[first[0]:], ca[first[0]:]
    t, a = float(ct[0]), float(ca[0])
    ts, amps = [t], [a]
    # the filter: x = (error of the predicted time, relative error of the period), its
    # covariance (p00, p01, p11); the mean is applied at once, so only the rate is carried
    rate = 0.0
    blind = 0                               # half swings since a large coarse turning point
    p00, p01, p11 = (PHASE_COARSE * math.pi / omega0) ** 2, 0.0, PHASE_RATE_START ** 2
    if not math.isfinite(delta):
        delta = 0.0
    covered = (t_end - t) - sum(min(e, t_end) - max(s, t) for s, e in gaps if e > t and s < t_end)
    max_steps = int(4.0 * max(covered, 0.0) * omega0 / math.pi) + 10 + 2 * len(gaps)
    for _ in range(max_steps):
        half = 0.5 * period_of(abs(a), omega0)
        t_pred = t + half * (1.0 + rate)
        a_pred = -a * math.exp(delta * half)
        gap = next(((s, e) for s, e in gaps if t < s < t_pred + 0.5 * half), None)
        if gap is not None:             # data stop here: on from the next coarse turn, if any
            j = int(np.searchsorted(ct, gap[1]))
            if j >= len(ct):
                break
            t, a = float(ct[j]), float(ca[j])
            ts.append(t)
            amps.append(a)
            p00 = (PHASE_COARSE * half) ** 2
            continue
        if t_pred + 0.5 * half > t_end or abs(a_pred) < min_amplitude:
            break
        # the filter's prediction: the time moves by half (1 + rate); P = F P F' + Q with
        # F = [[1, half], [0, 1]], on floats
        p00 = p00 + 2.0 * half * p01 + half * half * p11 + (PHASE_TIME_NOISE * half) ** 2
        p01 = p01 + half * p11
        p11 = p11 + PHASE_RATE_NOISE ** 2
        j = int(np.searchsorted(ct, t_pred))
        best = None
        for i in (j - 1, j):
            if 0 <= i < len(ct) and abs(ct[i] - t_pred) < half / 3 and ca[i] * a < 0:
                if best is None or abs(ct[i] - t_pred) < abs(ct[best] - t_pred):
                    best = i
        a = float(ca[best]) if best is not None else a_pred
        # the turning time seen: a_n's minimum where the meter may and tells it more
        # precisely than a coarse turning point (known to about a tenth of a half swing)
        # would, else the coarse turning point's, which is taken as it is
        seen = None
        blind = 0 if best is not None and abs(a) >= PHASE_OVERRIDE_BELOW else blind + 1
        if meter is not None and blind > PHASE_BLIND_AFTER:
            seen = meter.offset(t_pred, half)
        if seen is not None and ratio is not None:
            swing = 0.5 * physics.normal_rise(a, ratio, g)
            if not swing / PHASE_SWING_FACTOR <= seen[2] <= swing * PHASE_SWING_FACTOR:
                seen = None
        if seen is not None and (seen[0] ** 2 > PHASE_GATE ** 2 * (p00 + seen[1] ** 2)
                                 or (best is not None and seen[1] >= PHASE_COARSE * half)):
            seen = None
        coarse = seen is None and best is not None
        if seen is not None:
            seen = seen[:2]
        elif coarse:
            seen = (float(ct[best]) - t_pred, PHASE_COARSE * half)
        t = t_pred
        if seen is not None:
            # the update by the time seen: K = P[:, 0] / (p00 + se^2), P -= K P[0, :]
            S = p00 + seen[1] ** 2
            k0, k1 = p00 / S, p01 / S
            t = t_pred + k0 * seen[0]
            rate += k1 * seen[0] / half
            p00, p01, p11 = p00 - k0 * p00, p01 - k0 * p01, p11 - k1 * p01
        if coarse:
            # a coarse turning point is taken as it is (the chain's start where the coarse
            # pass sees the swing); it tells the filter the period's error all the same
            t = float(ct[best])
            p00 = min(p00, seen[1] ** 2)
        ts.append(t)
        amps.append(a)
    return np.array(ts), np.array(amps)


def long_gaps(t: np.ndarray, period: float, factor: float = 10.0) -> list[tuple[float, float]]:
    """(start, end) of every stretch of more than ``factor`` periods without a sample."""
    block = 1 << 20                     # a block at a time: the memory of a block
    i = np.concatenate([j + np.flatnonzero(np.diff(t[j:j + block + 1]) > factor * period)
                        for j in range(0, max(len(t) - 1, 1), block)])
    return [(float(t[k]), float(t[k + 1])) for k in i]


def data_end(F: "ImprovedFit", after: float) -> float:
    """Where the data stop after ``after``: the start of the first long gap past it (a clock
    jump), else the last sample. The motion is carried on to here, not across the gap."""
    period = 2.0 * math.pi / math.sqrt(F.state.w02)
    starts = [s for s, _ in long_gaps(F.samples.t, period) if s >= after]
    return min(starts) if starts else F.t_last


def half_swing_back(t: float, amp: float, omega0: float, delta: float
                    ) -> tuple[float, float, float]:
    """The half swing before a turning point (``t``, ``amp``): its duration (half the period
    at ``amp``), and the turning point it starts from, on the other side, the amplitude
    grown back by the exponential decay ``delta`` (1/s, negative for a decay)."""
    half = 0.5 * float(period_at_amplitude(abs(amp), omega0))
    return half, t - half, -amp * math.exp(-delta * half)


def extend_back(t0: np.ndarray, amp: np.ndarray, omega0: float, delta: float,
                t_start: float) -> tuple[np.ndarray, np.ndarray]:
    """Prepend the turning points the coarse pass missed between ``t_start`` and the first."""
    ts, amps = list(t0), list(amp)
    while True:
        half, t_back, a_back = half_swing_back(ts[0], amps[0], omega0, delta)
        if t_back < t_start + 0.5 * half:
            break
        ts.insert(0, t_back)
        amps.insert(0, a_back)
    return np.array(ts), np.array(amps)


#: :func:`hidden_release`: an interval between samples longer than this share of a period,
#: ending within RELEASE_GAP_NEAR periods of the coarse release, may hide the release.
RELEASE_GAP_SHARE = 0.25
RELEASE_GAP_NEAR = 0.1
#: :func:`with_hidden_swings`: at most this many half swings are taken to have been hidden.
HIDDEN_SWINGS_MOST = 2
#: The fit that takes half swings to have been hidden in the gap is kept where it meets the
#: samples better than the one that takes none by this much chi^2 (:func:`data_chi2`) ...
HIDDEN_CHI2_MARGIN = 10.0
#: ... and by this share of the latter's chi^2.
HIDDEN_CHI2_SHARE = 0.005


def hidden_release(t: np.ndarray, release_t: float | None, period: float
                   ) -> tuple[float, float] | None:
    """The gap of the samples ``t`` the release may be hidden in: (the last sample before,
    the first after) of an interval longer than RELEASE_GAP_SHARE ``period`` that ends within
    RELEASE_GAP_NEAR periods of the coarse release ``release_t`` (which is then the first
    sample after the gap); None where there is none. The arm may have been let go anywhere
    inside, and the swing may have turned there, unseen: which side of the bottom each
    turning point is on then rests on how many half swings the gap hid. A gap a period
    before the release (the rest before it) or after it (the release's step seen) hides
    nothing of the kind."""
    if release_t is None or len(t) < 2:
        return None
    near = RELEASE_GAP_NEAR * period
    i0, i1 = np.searchsorted(t, [release_t - near, release_t + near], side="right")
    i0, i1 = max(int(i0), 1), min(int(i1), len(t))
    if i1 <= i0:
        return None
    steps = t[i0:i1] - t[i0 - 1:i1 - 1]
    k = int(np.argmax(steps))
    if not steps[k] > RELEASE_GAP_SHARE * period:
        return None
    return float(t[i0 - 1 + k]), float(t[i0 + k])


def with_hidden_swings(start: "FitStart", gap: tuple[float, float],
                       most: int = HIDDEN_SWINGS_MOST) -> list["FitStart"]:
    """Starts like ``start`` but with 1, 2, ... ``most`` half swings hidden in the ``gap``
    (:func:`hidden_release`) before its first window, each a turning point prepended half a
    period before the first (the amplitude growing back by the law's viscous term); as many
    as put the release (half a period before the first turning point) after the gap's start,
    less a quarter of a half swing: before it the samples show the arm held."""
    state = start.state
    win = state.windows
    if not len(win) or not win.hold_back[0]:
        return []
    omega0 = math.sqrt(state.w02)
    t0, amp = list(win.t0), list(win.amp)
    out = []
    for _ in range(most):
        half, t_back, a_back = half_swing_back(t0[0], amp[0], omega0, -state.law.viscous)
        if t_back - half < gap[0] - 0.25 * half:
            break
        t0.insert(0, t_back)
        amp.insert(0, a_back)
        wins = placed_windows(start.samples, np.array(t0), np.array(amp), omega0,
                              start.release_t)
        out.append(replace(start, state=replace(state, windows=wins)))
    return out


def data_chi2(fit: "ImprovedFit", sigma: np.ndarray, t_to: float) -> float:
    """The chi^2 of the fit's samples up to ``t_to`` (the rest before the release too) under
    its model (:func:`~pendulum_id.methods.eomfit.estimate.model_readings`), with the noise
    per raw sample ``sigma`` (a_t, a_n): fits of the same samples compared on one scale."""
    s = fit.samples
    sel = s.t <= t_to
    p_t, p_n = model_readings(fit.state, s.t[sel], None if s.var is None else s.var[sel])
    return float(np.sum(s.count[sel] * (((s.y_t[sel] - p_t) / sigma[0]) ** 2
                                        + ((s.y_n[sel] - p_n) / sigma[1]) ** 2)))


def over_hidden_release(first: "ImprovedFit", start: "FitStart") -> "ImprovedFit":
    """The fit ``first`` made from ``start`` (:func:`fit_from`), or where the release may be
    hidden in a gap of the samples (:func:`hidden_release`) the one made again with one or
    two half swings hidden there (:func:`with_hidden_swings`) that meets the samples better:
    by :func:`data_chi2` on the samples all of them cover, on one noise scale, by
    HIDDEN_CHI2_MARGIN and HIDDEN_CHI2_SHARE at least; its notes say so.

    A release hidden in a gap (a 0.69 s gap over the release of a 15 deg swing, r/L_eq
    0.81) was placed at the first sample after it: the count of half swings from it was one
    short, every turning point on the wrong side of the bottom, and the fit met a_t with a
    radius beyond the centre of oscillation (0.280 m for 0.183 m: a_t's swing
    g (1 - r/L_eq) sin(A) reads the same with the sign of 1 - r/L_eq and the sides turned),
    the angle 6.7 deg RMS off; with one half swing hidden, 0.13 deg."""
    best = first
    period = 2.0 * math.pi / math.sqrt(start.state.w02)
    gap = hidden_release(start.samples.t, start.release_t, period)
    if gap is None:
        return best
    fits = [(0, best)]                  # (half swings hidden, the fit)
    for hidden, alt in enumerate(with_hidden_swings(start, gap), start=1):
        try:
            with np.errstate(invalid="ignore", over="ignore"):
                fits.append((hidden, fit_from(alt)))
        except (ValueError, ArithmeticError):
            # a count the samples cannot take (no fit under it: NoSwingError, LinAlgError)
            # is no candidate; the fit already made stands
            continue
    if len(fits) < 2:
        return best
    sigma = np.min([f.state.sigma for _, f in fits], axis=0)
    t_to = min(float(f.state.windows.t0[-1]) for _, f in fits)
    chi2 = np.array([data_chi2(f, sigma, t_to) for _, f in fits])
    if not np.isfinite(chi2[0]):
        return best
    k = 1 + int(np.argmin(np.where(np.isfinite(chi2[1:]), chi2[1:], np.inf)))
    if chi2[k] < chi2[0] - max(HIDDEN_CHI2_MARGIN, HIDDEN_CHI2_SHARE * chi2[0]):
        hidden, best = fits[k]
        t_rel, _ = release_of(best.state)
        at = f" at about {t_rel:.2f} s" if t_rel is not None else ""
        best.notes.append(f"the release fell in a gap of the data ({gap[0]:.2f} to "
                          f"{gap[1]:.2f} s): the fit puts it{at}, {hidden} half swing"
                          f"{'s' if hidden > 1 else ''} before the first turning point the "
                          "coarse pass followed, as the samples after the gap tell (chi^2 "
                          f"{chi2[k]:.0f} against {chi2[0]:.0f} without)")
    return best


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


def placed_windows(samples: Samples, t0: np.ndarray, amp: np.ndarray, omega0: float,
                   release_t: float | None) -> Windows:
    """The windows of a chain of turning points (``t0``, ``amp``) over ``samples``
    (:func:`window_ranges`), those holding fewer than 8 samples left out."""
    start, stop, hold = window_ranges(samples, t0, amp, omega0, release_t)
    keep = (stop - start) >= 8
    return Windows(t0[keep], amp[keep], start[keep], stop[keep], hold[keep])


@dataclass
class FitStart:
    """What the fit takes from the cleaned samples (:func:`start_fit`): their bins, the
    first state, and the seeds; the fit itself (:func:`fit_from`) works on the bins only, so
    the samples' accelerations may go once it is made."""

    state: FitState
    samples: Samples
    t_first: float
    t_last: float
    release_t: float | None
    radius: float | None            # the one given (or None)
    law_given: DampingLaw | None
    ahead: DampingLaw               # the law the chain is checked against at first
    #: The radius the extremes of a_n or the shape of the swings put the sensor at
    #: (:func:`radius_seed`), None where they tell none.
    seed_radius: float | None = None
    #: Without a release, where a_n's extremes do not tell the sides from their mirror
    #: (:func:`sides_mirrored`): the mirror's radius (the coarse sides stand), else None.
    mirror_radius: float | None = None
    #: The law a fit whose first sensor model is implausible starts again under (its chain
    #: checked against it too; :func:`fit_from`): the coarse law, air drag alone allowed.
    again: DampingLaw | None = None


def fit_recording(t: np.ndarray, a_t: np.ndarray, a_n: np.ndarray, sample_rate: float,
                  radius: float | None, coarse, g: float = physics.STANDARD_GRAVITY,
                  law: DampingLaw | None = None,
                  progress: Progress | None = None,
                  sensor: SensorModel | None = None, find_rest: bool = False) -> ImprovedFit:
    """Run steps 2-4 on cleaned samples, given the coarse (paper) result: :func:`fit_from`
    of :func:`start_fit` (and :func:`over_hidden_release`: where the release may be hidden in
    a gap, the count of half swings the samples after it take best).

    The radius is estimated with the sensor model, from :func:`radius_from_extremes` on;
    ``radius`` (the user's, or None) is its prior's centre, RADIUS_PRIOR wide (without one,
    the first estimate, RADIUS_PRIOR_FREE wide). ``progress(done, total)``, if given, follows
    the fits (each stage a fixed share, from the time the stages take on long recordings).
    ``sensor``, ``find_rest``: see :func:`start_fit`.
    """
    start = start_fit(t, a_t, a_n, sample_rate, radius, coarse, g, law, sensor=sensor,
                      find_rest=find_rest)
    return over_hidden_release(fit_from(start, progress=progress), start)


#: Bins wider than the narrow ones only where what they fold into the swing's band adds
#: less than this share to the noise there (:func:`bin_width`).
FOLD_SHARE = 0.1
#: ... the swing's band: up to this many times its frequency; the content folded is that
#: above FOLD_ABOVE times it (the swing's own harmonics are the model's, and its bins'
#: means are modelled).
FOLD_BAND = 4.0
FOLD_ABOVE = 8.0
#: ... and only where the content above FOLD_ABOVE f0 in excess of the white level is less
#: than this share of the white noise there (no vibration to speak of).
VIBRATION_SHARE = 0.5
#: Samples the spectrum of :func:`bin_width` reads at most (the first of the recording).
FOLD_SAMPLES = 1 << 21


def bin_width(t: np.ndarray, a_t: np.ndarray, a_n: np.ndarray, sample_rate: float,
              omega0: float, narrow: float, release_t: float | None = None) -> float:
    """The width of the fit's bins: ``narrow`` or, where the recording allows, wider (up to
    a :data:`BINS_PER_PERIOD`-th of the period and :data:`MAX_BIN_WIDTH`, holding
    :data:`MIN_WIDE_BIN_SAMPLES` samples).

    A bin's mean damps content at f by sinc(f w) only, and the bins, one every w, fold what
    is left down to its distance from the nearest multiple of 1/w: vibration of 0.3 m/s^2
    at 30 Hz in bins of 31 ms (0.94 of its cycle) came into the band of a 0.8 Hz swing at
    2 Hz, and the amplitudes of bench_scenarios' hard case went from 0.029 to 0.047 deg.
    From the readings' spectrum (Welch's, Hann windows of 8 / f0), each candidate width,
    from the widest down by a fifth each, is taken where the content above
    :data:`FOLD_ABOVE` f0 in excess of the white level that it folds below
    :data:`FOLD_BAND` f0 stays under :data:`FOLD_SHARE` of the white noise there. The
    spectrum is read from a period after ``release_t`` on (the step of a_t at the release
    spreads over every frequency)."""
    wide = min(2.0 * math.pi / omega0 / BINS_PER_PERIOD, MAX_BIN_WIDTH)
    if wide <= narrow or wide * sample_rate < MIN_WIDE_BIN_SAMPLES or len(t) < 16:
        return narrow
    f0 = omega0 / (2.0 * math.pi)
    if release_t is not None:
        i0 = int(np.searchsorted(t, release_t + 1.0 / f0))
        t, a_t, a_n = t[i0:], a_t[i0:], a_n[i0:]
    n = min(len(t), FOLD_SAMPLES)
    if n < 16:
        return narrow
    dt = float(np.median(np.diff(t[:n])))
    if not dt > 0:
        return narrow
    seg = int(min(2 ** math.ceil(math.log2(8.0 / (f0 * dt))), 2 ** int(math.log2(n))))
    freq = np.fft.rfftfreq(seg, dt)
    df = float(freq[1])
    above = freq > FOLD_ABOVE * f0
    if above.sum() < 8:
        return narrow
    norm = 2.0 * dt / float(np.sum(np.hanning(seg) ** 2))      # one-sided density
    # each channel's density and its white level above the swing (the median there)
    channels = []
    for a in (a_t, a_n):
        d = welch_power(a[:n], seg) * norm
        channels.append((d, float(np.median(d[above]))))
    for d, white in channels:
        # vibration at all (content above the swing in excess of the white level): the
        # narrow bins, which the fit tells from the swing without folding (bench_scenarios'
        # hard case, 0.3 m/s^2 at 30 Hz: 0.029 deg in bins of 10 ms, 0.03-0.05 in any
        # wider one of 20-31 ms, folded into the band or not)
        if float(np.sum(np.clip(d[above] - white, 0.0, None))) * df \
                > VIBRATION_SHARE * white * float(freq[above][-1] - freq[above][0]):
            return narrow
    w = wide
    while w > narrow * 1.0001:
        folded_to = np.abs(freq - np.round(freq * w) / w)
        into = above & (folded_to <= FOLD_BAND * f0)
        gain = np.sinc(freq * w) ** 2
        if all(float(np.sum(np.clip(d[into] - white, 0.0, None) * gain[into])) * df
               <= FOLD_SHARE * white * FOLD_BAND * f0 for d, white in channels):
            return w
        w = max(w / 1.25, narrow)
        if w * sample_rate < MIN_WIDE_BIN_SAMPLES:
            break
    return narrow


def start_fit(t: np.ndarray, a_t: np.ndarray, a_n: np.ndarray, sample_rate: float,
              radius: float | None, coarse, g: float = physics.STANDARD_GRAVITY,
              law: DampingLaw | None = None,
              sensor: SensorModel | None = None, find_rest: bool = False) -> FitStart:
    """The seeds from the coarse result and the cleaned samples, the samples binned and
    their noise measured, the first state (see :func:`fit_recording`). ``sensor``: the
    sensor model the fit starts from (a fit of the samples before, its ``t_mid`` and
    ``t_half`` those of these samples); None: the ideal sensor, its axes turned by the
    coarse pass's misalignment (``coarse.config.misalignment_deg``) where the turn matters
    (:func:`turn_matters`), and the seeds are then read on the axes turned back. The sensor
    model's prior is the ideal sensor's either way. ``find_rest``: where the coarse pass saw
    no release, look for a rest at the samples' start (:func:`rest_at_start`; where they
    start with the recording, not inside a stream).
    """
    if len(coarse.turning_points) < 3:
        raise NoSwingError("too few turning points for the improved method")
    omega0 = coarse_omega0(coarse)
    if not (math.isfinite(omega0) and omega0 > 0):
        raise NoSwingError("the turning points found give no period a pendulum could have")
    release_t = coarse.release.t if coarse.release else None
    # the coarse turning points where they are in the samples (the coarse filter delays
    # them), their amplitudes read again from a_n's extremes
    lag = smoother_delay(coarse.config.kalman.q_n, coarse.config.kalman.r_n,
                         coarse.config.sample_rate, 2.0 * omega0)
    shifted = [TurningPoint(tp.t - lag, tp.angle) for tp in coarse.turning_points]
    # the seeds; on the arm's axes (the coarse pass's turn back) where the turn matters
    alpha = math.radians(coarse.config.misalignment_deg)
    # the side of the centre of oscillation where the data or the user tell it
    # (:func:`_seeds`): without a radius, the coarse pass reads its a_t polarity from the
    # release, where there is one
    source = coarse.tangential_sign_source
    side = coarse.tangential_sign if source == "user" or (
        source in ("physics", "release") and coarse.release is not None
        and coarse.config.radius is None) else None
    r0, r_seed, tps, mirror = _seeds(t, a_t, a_n, shifted, omega0, g, radius, release_t, 0.0,
                                     side)
    if release_t is None and find_rest:
        release_t = rest_at_start(t, a_t, a_n, coarse.config.rest_tolerance,
                                  r_seed * omega0 ** 2 / g, g)
        if release_t is not None:   # the turning points after it
            r0, r_seed, tps, mirror = _seeds(t, a_t, a_n, shifted, omega0, g, radius,
                                             release_t, 0.0, side)
    turned = bool(tps) and turn_matters(alpha, tps, r_seed * omega0 ** 2 / g)
    if turned:
        r0, r_seed, tps, mirror = _seeds(t, a_t, a_n, shifted, omega0, g, radius, release_t,
                                         alpha, side)
    if not tps:
        raise NoSwingError("no turning point after the release")
    delta = coarse_decay(tps)
    narrow = max(BIN_WIDTH, 1.0 / sample_rate)
    width = bin_width(t, a_t, a_n, sample_rate, omega0, narrow, release_t)
    # the samples around the release one by one: phi'' steps there (by 6.6 m/s^2 in a_t at
    # 60 deg), and a bin holding the step matches no smooth model of the bin
    raw = (release_t - RAW_AROUND_RELEASE, release_t + RAW_AROUND_RELEASE) \
        if release_t is not None else None
    # the noise first: its second differences and the bins are not held at once
    sigma = np.maximum(np.array([robust_noise(a_t), robust_noise(a_n)]), 1e-3)
    # every bin is modelled as its mean, the narrow ones too: a_n's content at 2-4 omega0
    # averages over 10 ms by (2 omega0 w)^2 / 24, 1.6e-3 of it at T = 0.64 s (read as values,
    # a 75 deg swing of a 0.1 m pendulum came out 0.024 deg small)
    samples = bin_samples(t, a_t, a_n, width, raw)
    # the release's time as the samples show it (the step of a_t), for the fit's release
    # term; the samples next to the step leave the fit, which the term takes their place in
    seen = release_step(t, a_t, release_t, step_span(sample_rate), float(sigma[0])) \
        if release_t is not None else None
    if seen is not None:
        samples = samples.without(np.abs(samples.t - seen[0])
                                  < STEP_EXCLUDE * math.sqrt(12.0) * seen[1])
    gaps = long_gaps(t, 2.0 * math.pi / omega0)
    t0, amp = build_chain(reliable_turns(tps, coarse.config.hysteresis_min, r_seed * omega0 ** 2
                                         / g, g), omega0, delta, float(t[-1]), gaps=gaps,
                          meter=PhaseMeter(samples.t, samples.y_n, samples.count),
                          ratio=r_seed * omega0 ** 2 / g, g=g)
    t0, amp = extend_back(t0, amp, omega0, delta, release_t if release_t is not None
                          else float(t[0]))
    wins = placed_windows(samples, t0, amp, omega0, release_t)
    rests = []          # the rest before release is in the first window (held there)
    t_mid, t_half = 0.5 * (t[0] + t[-1]), max(0.5 * (t[-1] - t[0]), 1e-3)
    law_given = law
    # the windows are fitted under the coarse exponential decay until the law is identified
    # from them (a first law from the coarse amplitudes would bend them to itself, see
    # :func:`coarse_laws`; unless that decay leaves them no motion to fit, :func:`fit_from`),
    # but the chain is checked against that first law: its turning points follow one another
    # by it where no exponential would (air drag at large angles)
    ahead, again = (law, None) if law else coarse_laws(tps, omega0, delta)
    law = law or DampingLaw(viscous=-delta)
    # a radius given is the prior's centre, unless the extremes of a_n already put the sensor
    # far from it (more than RADIUS_SEED_OFF): then the data alone decide (a prior 1 % wide
    # at a radius 30 % off would pull the estimate by percents), and the result says so
    if radius is not None and (r0 is None or abs(r0 - radius) <= RADIUS_SEED_OFF * radius):
        prior = (radius, RADIUS_PRIOR * radius)
    else:
        prior = (r_seed, RADIUS_PRIOR_FREE * r_seed)
    if sensor is None and turned:
        sensor = SensorModel(physics.axes_turn(alpha), t_mid=t_mid, t_half=t_half)
    elif sensor is None:
        sensor = SensorModel(t_mid=t_mid, t_half=t_half)
    else:
        sensor = SensorModel(np.array(sensor.m, dtype=float), np.array(sensor.b, dtype=float),
                             np.array(sensor.d, dtype=float), t_mid, t_half,
                             np.array(sensor.c, dtype=float))
    state = FitState(wins, omega0 ** 2, sensor, law, r_seed, g, rests, sigma,
                     radius_prior=prior, release_seen=seen)
    return FitStart(state, samples, float(t[0]), float(t[-1]), release_t, radius, law_given,
                    ahead, r0, mirror_radius=mirror, again=again)


def _seeds(t, a_t, a_n, shifted, omega0: float, g: float, radius: float | None,
           release_t: float | None, alpha: float, side: int | None = None):
    """:func:`start_fit`'s seeds from the samples on axes turned back by ``alpha`` (rad):
    the radius from a_n's extremes at the coarse turning points ``shifted``
    (:func:`radius_seed`, or None), the radius to start from, and the coarse turning points
    after the release with their amplitudes read again from the extremes.

    Where neither those nor the radius given tell r, the fit starts from BLIND_RATIO L_eq,
    or (2 - BLIND_RATIO) L_eq beyond the centre of oscillation, on the ``side`` of it the
    release tells (the coarse pass's a_t polarity from the release: a_t keeps its sign
    there inside the centre, g (1 - r/L_eq) sin(phi0), and turns it beyond), and the data
    decide (its prior RADIUS_PRIOR_FREE wide); without a side, NoSwingError.

    Without a release or a ``side``, the sides are the coarse pass's or their mirror
    (:func:`sides_mirrored`); the fourth value returned is the mirror's radius where a_n's
    extremes leave that undecided (the coarse sides then stand), else None."""
    seen_t, seen_n = physics.turned_axes(a_t, a_n, -alpha) if alpha else (a_t, a_n)
    extremes = a_n_extremes(t, seen_n, shifted, omega0, g)
    r_shape, r_flipped = shape_radii(t, seen_t, shifted, omega0, extremes, g)
    mirror = None
    if release_t is None and side is None:
        # no release to tell the sides: a_n's extremes tell which of the two mirrors, where
        # they do; where not, the coarse sides stand and the result says so
        flip = sides_mirrored(extremes, r_shape, r_flipped, omega0, g)
        if flip is None:
            mirror = r_flipped
        elif flip:
            shifted = [TurningPoint(tp.t, -tp.angle) for tp in shifted]
            r_shape = r_flipped
    del seen_t, seen_n
    r0, precise = radius_seed(extremes, r_shape, omega0, g, radius)
    if r0 is None and radius is None:
        if side is None:
            raise NoSwingError("the swing is too small to tell the sensor's distance from "
                               "the pivot: give --radius M")
        r_seed = (BLIND_RATIO if side > 0 else 2.0 - BLIND_RATIO) * g / omega0 ** 2
    else:
        # the fit starts from the seed where it is a precise one (or no radius is given),
        # else from the radius given where the seed agrees with it (RADIUS_SEED_OFF)
        r_seed = r0 if r0 is not None and (precise or radius is None
                                           or abs(r0 - radius) > RADIUS_SEED_OFF * radius) \
            else radius
    coarse_tps = reread_amplitudes(shifted, extremes, 2.0 * r_seed * omega0 ** 2 / g)
    # coarse turning points from the first one after the release (the first comes half a
    # period after it: anything much earlier is the release itself seen through the filter)
    quarter = 0.25 * 2.0 * math.pi / omega0
    tps = [tp for tp in coarse_tps if release_t is None or tp.t > release_t + quarter]
    return r0, r_seed, tps, mirror


def sides_mirrored(ext: Extremes, r_shape: float | None, r_flipped: float | None,
                   omega0: float, g: float = physics.STANDARD_GRAVITY) -> bool | None:
    """Whether the coarse pass's sides are the mirror of the swing's, where no release told
    them: a_t = g (1 - r/L_eq) sin(phi) (eq. 3) is the same with every side flipped and
    r/L_eq on the other side of the centre of oscillation, so the shape of the swings gives a
    radius for either (:func:`shape_radii`: ``r_shape`` against the coarse sides,
    ``r_flipped`` against the flipped ones). The line through a_n's extremes (``ext``, no
    side in it) tells which: the sides are mirrored where it agrees (SEED_AGREE) with the
    flipped sides' radius, and is nearer it than the coarse sides' by MIRROR_SHARE of the two
    radii's distance (in log; the line slides by several percent under a drift of a_n's
    bias, which its standard error misses) and by three of its standard errors; they stand
    where the same holds with the two radii the other way round, or where the coarse sides
    give no radius and the line disagrees with the flipped sides'. None where the line tells
    neither: a small swing's a_n rises by g (1 - cos A) (1 + 2 r/L_eq), 0.11 m/s^2 at 6 deg
    on 4 m, and under 0.03 m/s^2 of noise the line is known to 10-20 %, noise in its x
    flattening it by as much; nor does the fit's cost tell them (fitted from either, the
    mirror takes the samples as well through another gain and law). A swing from a hold
    never comes here: the held arm's a_t (eq. 1) tells its side."""
    if r_flipped is None or not r_flipped > 0:
        return False
    if ext.slope is None or not (ext.slope > 0 and ext.slope_se < SLOPE_SE_SEED * ext.slope):
        return None
    r_line = 0.5 * ext.slope * g / omega0 ** 2
    if r_shape is None or not r_shape > 0:
        return abs(math.log(r_line / r_flipped)) <= SEED_AGREE
    for near, far, flip in ((r_flipped, r_shape, True), (r_shape, r_flipped, False)):
        off = abs(math.log(r_line / near))
        margin = max(MIRROR_SHARE * abs(math.log(far / near)), 3.0 * ext.slope_se / ext.slope)
        if off <= SEED_AGREE and abs(math.log(r_line / far)) > off + margin:
            return flip
    return None


#: :func:`sides_mirrored`: the line through a_n's extremes is nearer (in log) the radius of
#: the flipped sides than that of the coarse ones by this share of their distance, to flip
#: them (bench_sweep --seed 1 --mid-swing: the six it flips right are nearer by 0.59-0.96 of
#: it; one it would flip wrong, whose line a drift of a_n's bias slid by 9 %, by 0.34).
MIRROR_SHARE = 0.5


#: :func:`_seeds`: r/L_eq the fit starts from where nothing tells r and none is given (2 -
#: it beyond the centre of oscillation). bench_sweep --seed 3 #2 and #198 (6.7 and 4.1 deg,
#: r/L_eq 0.87 and 0.69): r found within 0.4 % from 0.5 and 0.8; from 1.2, the far side's
#: mirror (r 0.131 m for 0.0975, the angle 2.2 deg off), which the release's side rules out.
BLIND_RATIO = 0.75


#: :func:`turn_matters`: a_t's leak into a_n at the turning points, as a share of a_n's
#: rise from a turning point to the bottom, beyond which the fit starts from the turn.
TURN_LEAK_SHARE = 0.1


def turn_matters(alpha: float, tps, ratio: float) -> bool:
    """Whether the fit is to start from axes turned by ``alpha`` (rad), not the ideal
    sensor's: where a_t's leak into a_n at the turning points, g sin(alpha) (1 - r/L_eq)
    sin(A) (eq. 3), is more than TURN_LEAK_SHARE of a_n's rise to the bottom, g (1 - cos A)
    (1 + 2 r/L_eq) (eq. 2 with the energy), for the largest coarse amplitude A (``tps``;
    ``ratio`` r/L_eq): a small swing, whose windows placed under the ideal sensor take the
    leak for the swing (a 4.5 deg swing through axes turned by 4.5 deg: 42 %). Elsewhere the
    fit finds the turn from the ideal sensor as well, and its weak directions (a_n's gain
    against its bias) end nearer the truth from there."""
    if not alpha or not tps:
        return False
    amp = max(abs(tp.angle) for tp in tps)
    leak = abs(math.sin(alpha) * (1.0 - ratio)) * math.sin(amp)      # in units of g
    return leak > TURN_LEAK_SHARE * physics.normal_rise(amp, ratio, 1.0)


def fit_from(start: FitStart, progress: Progress | None = None,
             retry: bool = True) -> ImprovedFit:
    """The fit from its start (:func:`start_fit`) over the bins: the windows placed, the
    chain mended and trimmed, the sensor model, the damping law in rounds, the radius
    (``progress``: see :func:`fit_recording`). ``retry``: where the first fit of the sensor
    model is implausible (:func:`sensor_off`), fit once more from the start under the coarse
    damping law (:attr:`FitStart.again`)."""
    state, samples, release_t = start.state, start.samples, start.release_t
    radius, law_given, ahead = start.radius, start.law_given, start.ahead
    t_first, t_last = start.t_first, start.t_last
    state, rep = fit(state, samples, max_iter=6, fit_sensor=False, fit_w02=False,
                     chi2_tol=PLACE_CHI2, progress=span(progress, *STAGES["first"]))
    state.sigma = residual_sigma(rep, samples, state)
    state, rep = fit(state, samples, max_iter=3, fit_sensor=False, chi2_tol=PLACE_CHI2,
                     progress=span(progress, *STAGES["second"]))
    # mend the chain where a window went astray (the sensor model not yet fitted)
    state, rep = mend_chain(state, rep, samples, release_t, None, rounds=4, law=ahead,
                            max_iter=6, fit_sensor=False,
                            progress=span(progress, *STAGES["repair"]))
    n_chain = len(state.windows)
    state = trim_tail(state, rep)           # windows past the end of the visible swing
    state, rep = fit(state, samples, max_iter=30, progress=span(progress, *STAGES["full"]))
    if retry and start.again is not None and start.state.law != start.again \
            and sensor_off(state) > SENSOR_IMPLAUSIBLE:
        # the coarse exponential decay left the windows no motion to fit, and the sensor
        # model took up the rest: air drag of 0.3 /rad from 85 deg takes 34 deg in the first
        # half swing and 3 in the tenth, and under the exponential a_n's gain came out 0.76
        # and its bias 2.3 m/s^2 on an ideal sensor (the law rounds, each started from that
        # sensor model, ended 4.3 deg off). Once more under the coarse law (0.003 deg off),
        # taken where its sensor model is one a mount can have
        again = fit_from(replace(start, state=replace(start.state, law=start.again),
                                 ahead=start.again),
                         span(progress, STAGES["full"][1], 1.0), retry=False)
        if sensor_off(again.state) <= SENSOR_IMPLAUSIBLE:
            return again
    for _ in range(EXTEND_ROUNDS):
        if not (len(state.windows) < n_chain and abs(state.windows.amp[-1]) > EXTEND_ABOVE):
            break
        # the swing was still large where the trim cut: the windows after it looked like
        # noise only through a sensor model not yet fitted (biases and gains of a few
        # percent read as degrees at 10 deg and less). With the sensor model known, the
        # chain goes on from the last window by the motion, and the trim looks again; where
        # it cuts a swing still large again (the sensor model moved on with the windows
        # added: a radius given 40 % off), once more
        t_cut = float(state.windows.t0[-1])
        state.sigma = residual_sigma(rep, samples, state)   # the noise, the sensor known
        state = extend_tail(state, t_last, n_chain - len(state.windows))
        state.windows = _ranges_for(samples, state.windows, math.sqrt(state.w02), release_t)
        state, rep = fit(state, samples, max_iter=6, fit_sensor=False, fit_w02=False,
                         chi2_tol=PLACE_CHI2)
        state, rep = mend_chain(state, rep, samples, release_t, None)
        n_chain = len(state.windows)
        state = trim_tail(state, rep, noise_scale=slow_noise(state, samples))
        state, rep = fit(state, samples, max_iter=30)
        if float(state.windows.t0[-1]) <= t_cut + 2.0 * math.pi / math.sqrt(state.w02):
            break                           # the chain got no further: it ends there
    state.sigma = residual_sigma(rep, samples, state)
    ratio = noise_ratio(state, samples)
    state.prior_weight = prior_weight(ratio)
    slow = slow_noise(state, samples, ratio)
    inside = (t_first, t_last)
    damping = None
    notes: list[str] = []
    if law_given is None:
        # the damping law from the amplitudes, then the fit again with it, until the law
        # stands: the first law comes from windows below 5 deg that still follow the coarse
        # exponential decay (under dry friction that law has mu 10-70 % low). Each round
        # starts from the windows and the sensor model fitted before the first: the scale of
        # the amplitudes is weakly held by the data (with a small release near the centre of
        # oscillation, only by the pendulum's nonlinearity), and a wrong law bends the gains
        # and amplitudes along it by several percent, which later rounds undo only slowly.
        sensor0, windows0 = state.sensor, state.windows
        lo, hi = STAGES["law"]
        edges = np.cumsum((0.0,) + LAW_ROUND_SHARES)
        rounds = []                         # (cost, windows, state, rep, damping) of each
        stood = False
        for i in range(LAW_ROUNDS):
            stage = span(progress, lo + (hi - lo) * float(edges[min(i, len(edges) - 2)]),
                         lo + (hi - lo) * float(edges[min(i + 1, len(edges) - 1)]))
            sig = significant(state, rep, slow) & within_data(state, *inside)
            tail = tail_test(state, samples, sig, t_last, ratio)
            new = fit_damping(state.windows.amp, state.w02, rep.se_local[:, 0], sig, tail=tail)
            if tied_with_dry(new):
                tied = fit_damping(state.windows.amp, state.w02, rep.se_local[:, 0], sig,
                                   require=("dry",), tail=tail)
                if tied.terms:
                    new = tied
            if damping is not None and law_change(damping.law, new.law, state.windows.amp[sig],
                                                  state.w02) < LAW_TOLERANCE:
                stood = True
                break                       # the law stands: no need to fit again
            before = (replace(state), rep, damping)
            damping = new
            state.law = damping.law
            state.sensor, state.windows = sensor0, windows0
            state = reseed_tail(state, t_last)
            # under dry friction the longer windows reach over steps of a_t that the fit
            # handles less well: the turning point's own swing only (when dry friction takes
            # more than 0.05 deg a half swing)
            window = 0.5 if strong_dry(state.law, state.w02) else None
            state.windows = _ranges_for(samples, state.windows, math.sqrt(state.w02),
                                        release_t, window)
            try:
                with np.errstate(invalid="ignore", over="ignore"):
                    state, rep = fit(state, samples, max_iter=15,
                                     progress=span(stage, 0.0, 0.5))
                    # one mend a round (a second took the slowest sweep scenario from 5.5 to
                    # 8.2 s and moved no figure of the sweep beyond its noise)
                    state, rep = mend_chain(state, rep, samples, release_t, window, rounds=1,
                                            progress=span(stage, 0.5, 1.0))
            except np.linalg.LinAlgError:
                thrown = True
            else:
                thrown = not law_round_holds(state.windows)
            if thrown:
                # a law from windows gone astray (air drag of 2/rad) throws the swings over
                # the top: no fit under it (a LinAlgError), or amplitudes no swing has; the
                # one before stands
                state, rep, damping = before
                notes.append(f"the damping law identified from the amplitudes ({new.name}) "
                             "threw the fit off the data and was not used: the amplitudes "
                             "may be those of windows gone astray")
                stood = True
                break
            rounds.append((rep.cost, len(state.windows), replace(state), rep, damping))
        if not stood and len(rounds) > 1:
            # the rounds did not settle on a law (one law, then another, in turn: each fits
            # the windows to itself): the round whose fit the data take best, of those over
            # the same windows as the last (no law, then viscous, alternating: 0.06 deg and
            # 8.7 deg off, the last one the viscous)
            same = [r for r in rounds if r[1] == rounds[-1][1]]
            _, _, state, rep, damping = min(same, key=lambda r: r[0])
    else:
        state, rep = mend_chain(state, rep, samples, release_t, None,
                                progress=span(progress, STAGES["law"][0], 1.0))
    state, rep = refresh_noise(state, rep, samples)
    # the radius as the data tell it (with the prior it had), before it may be held
    radius_fit = (state.radius, float(rep.se_global[-1]), state.radius_prior)
    told = data_radius(*radius_fit[:2], weighed_prior(state.radius_prior, state.prior_weight))
    at_given = radius is not None and state.radius_prior is not None \
        and state.radius_prior[0] == radius         # the prior still the radius given's
    if at_given and told is not None and contradicts(radius, told) \
            and sides_with(start.seed_radius, told[0], radius):
        # the data contradict the radius given, which the prior still pulls the fit
        # towards (r halfway, every amplitude with it: a 6.8 deg swing with the radius given
        # 23 % short came out 0.475 m for 0.530, the data's own 0.506 +- 0.012): the data
        # decide, from their own estimate, as where the first one was that far off. Not
        # where the first estimate (a_n's extremes, the swings' shape) is nearer the radius
        # given: the fit's own may slide with a gain it cannot tell from r (a 4.7 deg swing
        # under 0.38 m/s^2 of vibration: the shape 2.74 m, the radius given 2.71 and right,
        # the fit's data estimate 3.14 +- 0.05), and the warning says so
        state = replace(state, radius_prior=(told[0], RADIUS_PRIOR_FREE * told[0]))
        state, rep = fit(state, samples, max_iter=RELEASE_ITER)
        radius_fit = (state.radius, float(rep.se_global[-1]), state.radius_prior)
    elif at_given and abs(state.radius - radius) <= max(4.0 * radius_fit[1], 0.02 * radius):
        # the data agree with the radius given: it is held there. Free, r moves along the
        # weakest direction of the fit with the a_n gain and offset and the scale of the
        # amplitudes (a change of 0.04 % in r shifted a 40 deg release by 0.1 deg)
        state = replace(state, radius=radius, radius_prior=None)
        state, rep = fit(state, samples, max_iter=10)
    report(progress, 1.0)
    return ImprovedFit(state, rep, samples, t_first, t_last, release_t, damping,
                       radius_fit, notes)


#: The fit's iterations once a radius given the data contradict is let go (:func:`fit_from`).
RELEASE_ITER = 20
#: A given radius is contradicted by the data when it is this many standard errors from the
#: estimate, and this far relatively (a tape measure's error, and the sensor model's).
RADIUS_Z = 4.0
RADIUS_REL = 0.02


def weighed_prior(prior: tuple[float, float] | None, weight: float
                  ) -> tuple[float, float] | None:
    """The radius ``prior`` (centre, width; m) as the fit weighs it: the width over
    sqrt(``weight``) (``FitState.prior_weight``, :func:`prior_weight`: vibration weighs the
    priors down); None without one."""
    if prior is None:
        return None
    return prior[0], prior[1] / math.sqrt(weight)


def data_radius(fitted: float, se: float, prior: tuple[float, float] | None
                ) -> tuple[float, float] | None:
    """The data's own estimate of the radius and its standard error (m), the prior taken
    out of the fit's ``fitted`` +- ``se`` (``prior``: centre, width as weighed,
    :func:`weighed_prior`).

    The fit's r is the precision-weighted mean of the data's estimate and the prior's centre
    (to first order): 1/se^2 = 1/se_d^2 + 1/sd^2, r = (r_d/se_d^2 + c/sd^2) se^2, so
    r_d = (r/se^2 - c/sd^2) se_d^2. None where the prior holds r (the data tell it worse
    than the prior)."""
    if prior is None or not se > 0:
        return fitted, se
    c, sd = prior
    p_data = 1.0 / se ** 2 - 1.0 / sd ** 2
    if not p_data > 1.0 / sd ** 2:
        return None
    return (fitted / se ** 2 - c / sd ** 2) / p_data, 1.0 / math.sqrt(p_data)


def sides_with(seed: float | None, told: float, given: float) -> bool:
    """Whether the first estimate of the radius (``seed``, :func:`radius_seed`; None where
    there is none) sides with the data's estimate ``told`` against the radius ``given``:
    nearer to it, or none to say otherwise."""
    return seed is None or abs(seed - told) < abs(seed - given)


def contradicts(given: float, told: tuple[float, float]) -> bool:
    """Whether the data's estimate ``told`` (r, se; :func:`data_radius`) contradicts the
    radius ``given``: RADIUS_Z standard errors and RADIUS_REL of it away."""
    off = abs(told[0] - given)
    return off > RADIUS_Z * told[1] and off > RADIUS_REL * given


#: A repair of the chain after which its chi^2 is higher by more than this share is not
#: taken. Windows in a faded tail restarted on the predicted chain fit the noise a little
#: worse than where it had carried them (3 %, and rightly restarted); before the sensor
#: model is fitted, a repair that the fits after it complete may cost 40 % (bench_sweep
#: #124: refused, the stop came 5 s late); restarted from predictions that beat against the
#: swing (#110: a radius given 47 % short, vibration, omega0 still 5 % off), every window of
#: the chain fitted 2.7 times worse, and the fit after it put the sensor at the centre of
#: oscillation. Twice the chi^2 is no repair.
MEND_WORSE = 1.0
#: A round of :func:`mend_chain` whose fit gains less than this share of the chi^2 is the
#: last: the repairs do not take.
MEND_GAIN = 0.01


def mend_chain(state: FitState, rep: FitReport, samples: Samples, release_t: float | None,
               window: float | None, rounds: int = 2, law: DampingLaw | None = None,
               max_iter: int = 10, fit_sensor: bool = True,
               progress: Progress | None = None) -> tuple[FitState, FitReport]:
    """Windows that went astray in the last fit (:func:`repair_chain`, predicting by
    ``law``, the state's if None) restarted where the window before predicts them, and the
    fit again (at most ``max_iter`` iterations, the sensor model held unless
    ``fit_sensor``), at most ``rounds`` times (``progress``: each round its share)."""
    last_bad = None
    for i in range(rounds):
        repaired, n_bad = repair_chain(state, rep, law)
        report(progress, i + 0.3, rounds)   # the repair predicts every window: slow too
        if not n_bad or (last_bad is not None and n_bad >= last_bad):
            break                           # none astray, or the repairs do not take
        before = (state, rep)
        state, last_bad = repaired, n_bad
        state.windows = _ranges_for(samples, state.windows, math.sqrt(state.w02), release_t,
                                    window)
        state, rep = fit(state, samples, max_iter=max_iter, fit_sensor=fit_sensor,
                         chi2_tol=PLACE_CHI2,
                         progress=span(progress, (i + 0.3) / rounds, (i + 1) / rounds))
        if rep.cost > (1.0 + MEND_WORSE) * before[1].cost:
            # restarted from predictions that do not hold (omega0 or the law astray), the
            # chain fits far worse than before the repair: it is not taken
            state, rep = before
            break
        if rep.cost > (1.0 - MEND_GAIN) * before[1].cost:
            # the fit took the restarted windows back to a chain no better than before: the
            # predictions disagree with the windows all along (a law not yet identified
            # predicts a decay the windows do not have), and another round would restart
            # them again for nothing (bench_sweep --seed 1 #77: 97, 96, 95 of 98 windows
            # restarted in turn, the chi^2 within 0.03 % each time)
            break
    report(progress, 1.0)
    return state, rep


#: Laws whose BIC differ by less than this are not told apart by the amplitudes.
LAW_TIE = 2.0


def tied_with_dry(found: DampingFit) -> bool:
    """Whether the amplitudes cannot tell the law ``found`` (without dry friction) from the
    same law with dry friction (their BIC within :data:`LAW_TIE`). The next round of the law
    then fits the windows under the one with dry friction: near the noise floor, windows
    fitted under a law follow its decay, so a law without dry friction confirms itself, one
    with it is told by the rounds that follow (bench_sweep #124, heavy viscous damping and
    light dry friction with the sensor near the centre of oscillation: BIC -35.9 for viscous
    against -35.6 for viscous + dry, the truth; under the viscous law the last degrees
    decayed too slowly, 0.50 deg angle RMS; 0.30 under viscous + dry)."""
    if not found.terms or "dry" in found.terms or not found.bic:
        return False
    with_dry = found.bic.get("+".join(found.terms + ("dry",)), math.inf)
    return with_dry - min(found.bic.values()) < LAW_TIE


def law_change(old: DampingLaw, new: DampingLaw, amplitudes: np.ndarray, w02: float) -> float:
    """The largest change of the loss per half swing (rad) between two damping laws at
    ``amplitudes``."""
    a = np.abs(amplitudes)
    return float(np.max(np.abs(half_swing_loss(a, w02, new) - half_swing_loss(a, w02, old)),
                        initial=0.0))


#: :func:`release_step`: samples on either side of the step at least; the step this many
#: times its standard error at least; the two pieces' residual RMS at most this many times
#: the noise (a release spread over many samples, a hand's, is no step to time).
STEP_MIN_SAMPLES = 5
STEP_SIGNIFICANCE = 20.0
STEP_FIT_NOISE = 1.5
#: The samples within this many sample intervals of the step leave the fit (the release's
#: term stands for them): the model's release may move by 1.5 intervals either way before
#: its step crosses a sample the fit holds, and the cost stays smooth in its time.
STEP_EXCLUDE = 2.0


def step_span(sample_rate: float) -> float:
    """The samples :func:`release_step` looks at: within RAW_AROUND_RELEASE of the coarse
    release, or STEP_MIN_SAMPLES + 1 intervals where that holds fewer. At 74 Hz 50 ms hold
    7 samples, short of the five a side the step needs, so no release was ever timed below
    100 Hz: the samples beside the step (10 m/s^2 at 53 deg), their time stamps to 1 ms with
    1.3 ms of jitter, stayed in the fit on the wrong side of it, and the fit pulled a_n's
    gain to 0.72 to meet them (every amplitude 18 % large, bench_sweep --seed 3 #26)."""
    return max(RAW_AROUND_RELEASE, (STEP_MIN_SAMPLES + 1) / sample_rate)


def release_step(t: np.ndarray, a_t: np.ndarray, release_t: float, half: float,
                 noise: float) -> tuple[float, float] | None:
    """Where a_t steps at the release, from the samples within ``half`` s of the coarse
    release ``release_t``: (time, standard deviation), the middle of the sample interval
    the step falls in and that interval over sqrt(12); None where the samples show no clear
    step (:data:`STEP_SIGNIFICANCE`, :data:`STEP_FIT_NOISE`; ``noise``: a_t's).

    At the release phi'' steps from 0 to -omega0^2 sin(phi0) (the arm let go at rest), so a_t
    = r phi'' + g sin(phi) steps by r omega0^2 sin(phi0) (eq. 3) while phi' and a_n stay
    continuous. Each split between two samples is tried: the held arm's readings a constant
    before it, the swing's a quadratic in time after it (over ``half`` s phi moves by
    omega0^2 sin(phi0) half^2 / 2); the split with the least squares is the step's.
    """
    lo, hi = np.searchsorted(t, [release_t - half, release_t + half])
    tt, y = t[lo:hi], a_t[lo:hi]
    n = len(tt)
    if n < 2 * STEP_MIN_SAMPLES or not noise > 0 or not np.isfinite(y).all():
        return None
    c1, c2 = np.cumsum(y), np.cumsum(y * y)
    best = None
    for k in range(STEP_MIN_SAMPLES, n - STEP_MIN_SAMPLES + 1):
        before = c2[k - 1] - c1[k - 1] ** 2 / k
        x = tt[k:] - tt[k]
        coef, res, *_ = np.linalg.lstsq(np.vander(x, 3), y[k:], rcond=None)
        after = float(res[0]) if len(res) else float(np.sum((np.vander(x, 3) @ coef
                                                              - y[k:]) ** 2))
        sse = float(before) + after
        if best is None or sse < best[0]:
            best = (sse, k, float(coef[2]) - c1[k - 1] / k)
    sse, k, jump = best
    rms = math.sqrt(sse / max(n - 4, 1))
    if rms > STEP_FIT_NOISE * noise:
        return None
    # the jump's standard error: the mean before and the quadratic's value at its start
    if abs(jump) < STEP_SIGNIFICANCE * noise * math.sqrt(1.0 / k + 9.0 / (n - k)):
        return None
    dt = float(tt[k] - tt[k - 1])
    return 0.5 * float(tt[k] + tt[k - 1]), dt / math.sqrt(12.0)


#: :func:`rest_at_start`: the rest the data start with spans this long (s) at least, and
#: STEP_MIN_SAMPLES samples; it is looked for in the first REST_SCAN s.
REST_MIN_SPAN = 0.1
REST_SCAN = 5.0
#: ... and its norm of gravity within this share of g (the gains' errors), and a_t nearer the
#: rest's g sin(phi0) than a turning point's (1 - r/L_eq) g sin(A) by this share of g sin(A)
#: plus the rest's tolerance at least (a gain off by 5 % moves a_t by 5 % of it).
REST_NORM = 0.1
REST_SEPARATION = 0.2


def rest_at_start(t: np.ndarray, a_t: np.ndarray, a_n: np.ndarray, tolerance: float,
                  ratio: float, g: float) -> float | None:
    """The release after a rest the data start with, too short for the coarse pass to see
    as one (:class:`~pendulum_id.methods.paper.events.ReleaseDetector` wants 0.4 s of it):
    the time of the first sample that leaves it, or None.

    The rest is the samples from the first whose a_t and a_n stay within ``tolerance`` of
    their running mean (as the coarse pass's rest, REST_MIN_SPAN long at least). Its means
    are a rest, not a turning point of a swing the data start in, where they tell the two
    apart: at a turning point of amplitude A, a_n = g cos(A) and a_t = (1 - r/L_eq) g sin(A)
    (eq. 2 and 3 with phi' = 0, phi'' = -omega0^2 sin(A); ``ratio`` r/L_eq); held at rest
    at the same a_n, a_t = g sin(A) (eq. 1), and the norm is g. A 0.5 s hold whose last
    0.4 s fell in a gap of the data (a 56 deg release under air drag at 70 Hz) was swung
    through by the model, and a_n's gain went to 0.012 to meet it (bench_sweep --seed 2
    #74)."""
    n = int(np.searchsorted(t, t[0] + REST_SCAN)) if len(t) else 0
    if n <= STEP_MIN_SAMPLES:
        return None
    x = np.stack([a_t[:n], a_n[:n]])
    mean = np.cumsum(x, axis=1) / np.arange(1, n + 1)
    off = np.flatnonzero((np.abs(x[:, 1:] - mean[:, :-1]) > tolerance).any(axis=0)) + 1
    off = off[off >= STEP_MIN_SAMPLES]
    if not len(off):
        return None                   # still throughout the scan (or no rest at all)
    k = int(off[0])
    if t[k - 1] - t[0] < REST_MIN_SPAN:
        return None
    mt, mn = float(mean[0, k - 1]), float(mean[1, k - 1])
    if abs(math.hypot(mt, mn) / g - 1.0) > REST_NORM:
        return None
    sin_a = math.sqrt(max(1.0 - min(mn / g, 1.0) ** 2, 0.0))
    held, turning = g * sin_a, abs(1.0 - ratio) * g * sin_a
    if abs(held - turning) < REST_SEPARATION * held + tolerance \
            or abs(abs(mt) - held) >= abs(abs(mt) - turning):
        return None
    return float(t[k])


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


#: The windows :func:`trim_tail` keeps past the last that swings.
TRIM_KEEP = 3


def trim_tail(state: FitState, rep: FitReport, keep: int = TRIM_KEEP,
              noise_scale: float = 1.0) -> FitState:
    """Drop the windows after the swing has faded into the noise (or stuck), but ``keep``
    (``noise_scale``: see :func:`significant`)."""
    last = last_swinging(significant(state, rep, noise_scale))
    n = min(len(state.windows), max(last + 1 + keep, 3))
    if n == len(state.windows):
        return state
    w = state.windows
    win = w.take(slice(n))
    rep.se_local, rep.rms_window = rep.se_local[:n], rep.rms_window[:n]
    return replace(state, windows=win)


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
    return replace(state, windows=win)


def extend_tail(state: FitState, t_end: float, limit: int) -> FitState:
    """The windows, followed by at most ``limit`` turning points the motion predicts from the
    last one, up to ``t_end`` (ranges set by the caller)."""
    w = state.windows
    ts, amps = list(w.t0), list(w.amp)
    for tn, an in follow_motion(state, ts[-1], amps[-1], limit):
        if tn + 0.5 * (tn - ts[-1]) > t_end:
            break
        ts.append(tn)
        amps.append(an)
    n = len(ts) - len(w)
    if n <= 0:
        return state
    pad = np.zeros(n, np.int64)
    win = Windows(np.array(ts), np.array(amps), np.r_[w.start, pad], np.r_[w.stop, pad],
                  np.r_[w.hold_back, np.zeros(n, bool)])
    return replace(state, windows=win)


def within_data(state: FitState, t_first: float, t_last: float,
                samples: Samples | None = None) -> np.ndarray:
    """Windows whose turning point has data on both sides: one cut by the start or the end of
    the recording, or (given the ``samples``) by a gap of a period or more, as a clock jump
    leaves, is no measurement of it. Shorter gaps (lost frames) are what the fit bridges."""
    w = state.windows
    half = 0.5 * period_at_amplitude(np.abs(w.amp), math.sqrt(state.w02))
    lo, hi = w.t0 - 0.6 * half, w.t0 + 0.6 * half
    ok = (lo >= t_first) & (hi <= t_last)
    if samples is not None and len(samples.t) > 1:
        for start, end in long_gaps(samples.t, 2.0 * math.pi / math.sqrt(state.w02), 1.0):
            ok &= ~((start < hi) & (end > lo))
    return ok


def significant(state: FitState, rep: FitReport, noise_scale: float = 1.0) -> np.ndarray:
    """Windows whose amplitude stands out of its uncertainty (a swing is still there): its
    standard error from the fit times ``noise_scale``, the share of the residual noise that
    reaches the slow swing where that is less than the white noise the fit assumes
    (:func:`~pendulum_id.methods.eomfit.estimate.noise_ratio`)."""
    amp = np.abs(state.windows.amp)
    moving = state.w02 * np.sin(amp) > state.law.dry      # not held by dry friction
    return moving & (amp > np.maximum(4.0 * noise_scale * rep.se_local[:, 0],
                                      math.radians(0.05)))


#: :func:`tail_test`: the samples past the last measured amplitude test the damping laws
#: where they span TAIL_PERIODS periods at least; they are looked at up to TAIL_MAX_PERIODS.
TAIL_PERIODS = 5.0
TAIL_MAX_PERIODS = 100.0


def tail_test(state: FitState, samples: Samples, sig: np.ndarray, t_last: float,
              ratio: float):
    """The ``tail`` of :func:`~pendulum_id.methods.eomfit.damping.fit_damping`: a function
    of a list of damping laws without dry friction that gives the chi^2 of the samples past
    the last measured window (``sig``, from half a period after its turning point to
    ``t_last`` or the first long gap) under each law, the motion carried on from that window
    by the law (:func:`propagate`; without dry friction it never sticks); None where those
    samples span less than TAIL_PERIODS periods. ``ratio``: the residual noise's share at
    the swing's frequencies (:func:`~pendulum_id.methods.eomfit.estimate.noise_ratio`),
    where the laws' courses differ: the chi^2 is in units of that noise.

    Near the centre of oscillation a_t barely moves and a_n swings by A^2: a swing of 2 deg
    sinks into the noise of its window, and the law identified from the amplitudes above
    it is carried on for the rest of the recording. Two laws that the amplitudes told apart
    by a BIC of 2 (air drag or viscous) differ there by 0.8 deg a minute later; the samples
    of that minute together tell which one the swing follows (a 6 deg release of a 0.11 m
    pendulum, r/L_eq 0.98, viscous damping taken for air drag: the angle 0.48 deg RMS off,
    bench_sweep --seed 2 #18)."""
    k = np.flatnonzero(sig)
    if not len(k) or not ratio > 0:
        return None
    k = int(k[-1])
    win = state.windows
    period = 2.0 * math.pi / math.sqrt(state.w02)
    t_a = float(win.t0[k]) + 0.5 * period
    starts = [a for a, _ in long_gaps(samples.t, period) if a >= t_a]
    t_b = min([t_last, t_a + TAIL_MAX_PERIODS * period] + starts)
    if t_b - t_a < TAIL_PERIODS * period:
        return None
    i0, i1 = np.searchsorted(samples.t, [t_a, t_b])
    t = samples.t[i0:i1]
    y_t, y_n, count = samples.y_t[i0:i1], samples.y_n[i0:i1], samples.count[i0:i1]
    base = replace(state, windows=win.take(slice(k, k + 1)))
    weight = count / ratio ** 2
    # each period's own mean of the residuals is taken out: what the laws are put to is the
    # swing left, not the level (a_t's bias and drift stand for it as well)
    block = ((t - t_a) / period).astype(np.int64)
    per_block = np.bincount(block, weight)

    def without_means(r: np.ndarray) -> np.ndarray:
        mean = np.bincount(block, weight * r) / np.maximum(per_block, 1e-300)
        return r - mean[block]

    def chi2(laws: list[DampingLaw]) -> np.ndarray:
        out = []
        for law in laws:
            p_t, p_n = model_readings(propagate(replace(base, law=law), t_b), t)
            r_t = without_means((y_t - p_t) / state.sigma[0])
            r_n = without_means((y_n - p_n) / state.sigma[1])
            out.append(float(np.sum(weight * (r_t ** 2 + r_n ** 2))))
        return np.array(out)
    return chi2


def _ranges_for(samples: Samples, win: Windows, omega0: float, release_t,
                window: float | None = None) -> Windows:
    start, stop, hold = window_ranges(samples, win.t0, win.amp, omega0, release_t, window)
    return Windows(win.t0, win.amp, start, stop, hold)


def prior_weight(ratio: float) -> float:
    """The priors' weight against the samples (:attr:`fit.FitState.prior_weight`) where the
    residual noise's share at the swing's frequencies is ``ratio``
    (:func:`~pendulum_id.methods.eomfit.estimate.noise_ratio`): its square where it is less
    than 1, else 1.

    The samples are weighted by their own noise, and vibration well above the swing raises
    it while it averages out of the fit: the samples tell the sensor model ``1 / ratio``
    times better than that noise says. Weighed against it at full weight, the priors (the
    ideal sensor's, a radius given) held the gains as if the data were that much weaker: a
    0.15 m/s^2 vibration at 23 Hz on a 57 Hz logger (ratio 0.2) kept a_n's gain at 1.024 for
    1.032, and the amplitudes took the rest (0.16 deg at 47 deg, where the standard errors
    said 0.05; 0.009 deg at this weight). The standard errors, scaled by the same ratio
    (:func:`~pendulum_id.methods.eomfit.uncertainty.joint_errors`), then weigh the priors at
    their own widths."""
    return min(float(ratio), 1.0) ** 2


def slow_noise(state: FitState, samples: Samples, ratio: float | None = None) -> float:
    """The share of the residual noise that reaches the slow swing
    (:func:`~pendulum_id.methods.eomfit.estimate.noise_ratio`, or ``ratio`` where the caller
    has it already), at most 1: vibration well above the swing's frequency raises the noise
    of each sample, which the fit takes for white, but averages out of its windows (a 0.13
    m/s^2 vibration at 53 Hz on a 162 Hz logger: 0.26, and windows of 1.9 deg measured
    within 0.1 deg looked like noise at 4 standard errors of 0.5 deg, bench_sweep #79)."""
    return min(1.0, noise_ratio(state, samples) if ratio is None else ratio)


def refresh_noise(state: FitState, rep: FitReport, samples: Samples,
                  rounds: int = NOISE_ROUNDS) -> tuple[FitState, FitReport]:
    """The fit again under the noise its own residuals tell (:func:`residual_sigma`) where
    that differs from the noise it was weighted by beyond NOISE_CHANGE on either channel.

    The noise is measured once the sensor model is first fitted, under the damping law of
    the coarse pass; the law rounds then take away the model's error that was counted in
    it. A channel weighted by a noise several times its own gives up what it pins (a_t held
    the scale of the amplitudes where a_n's gain traded with its bias: weighted by 0.43
    m/s^2 for its 0.12, every amplitude came out 0.4 % small, 6 standard errors)."""
    for _ in range(rounds):
        sigma = residual_sigma(rep, samples, state)
        if np.all(np.abs(np.log(sigma / state.sigma)) <= math.log(NOISE_CHANGE)):
            break
        # the state keeps the noise its report was weighted by until a fit under the new one
        # stands (a LinAlgError leaves both as they were)
        with np.errstate(invalid="ignore", over="ignore"):
            try:
                state, rep = fit(replace(state, sigma=sigma), samples, max_iter=10)
            except np.linalg.LinAlgError:
                break
    return state, rep


def residual_sigma(rep: FitReport, samples: Samples, state: FitState) -> np.ndarray:
    """Noise per raw sample and channel from the window residuals (vibration included).

    A bin's residual of noise alone falls as the square root of the samples it holds, so
    its RMS times that root is the noise of one sample; the model's error (the sensor model
    or the damping law not yet fitted: 0.1 to 1 m/s^2) does not fall so, and is counted as a
    bin of :data:`BIN_WIDTH` would count it. Then the weight of the data against the sensor
    model's prior, and the windows' significance, do not change with the bins' width: in
    bins of a fortieth of a 5.5 s period the prior held the gains 4 % low and the full fit
    stopped after two steps, and a 76 deg swing under air drag was cut at 101 s of 130.
    The two are told apart in wider bins by the residuals' correlation from bin to bin
    (:func:`fit.residual_scales`): noise has none, the model's error, smooth over tens of
    bins, nearly all of its variance."""
    med = np.median(rep.rms_window, axis=0)
    count = float(np.median(samples.count))
    if samples.var is None or samples.span is None or not (samples.span > 0).any() \
            or not len(state.windows):
        # the narrow bins (start_fit): as always
        return np.maximum(med * math.sqrt(count), 1e-4)
    bins = samples.span > 0
    per_width = max(BIN_WIDTH * float(np.median(samples.count[bins] / samples.span[bins])),
                    1.0)
    if count <= per_width:
        return np.maximum(med * math.sqrt(count), 1e-4)
    s0, s1, n = residual_scales(state, samples)
    n = np.maximum(n, 1.0)
    model = np.clip(s1 / n, 0.0, None)
    noise = np.clip((s0 - s1) / n, 0.0, None)
    return np.maximum(np.sqrt(np.median(noise + model * (per_width / count), axis=0)), 1e-4)


def propagate(state: FitState, t_end: float, max_windows: int = 500) -> FitState:
    """The windows, followed by the motion the model predicts from the last one to ``t_end``.

    Past the last window the data held no swing the fit could see (it faded into the noise);
    the course there is the identified motion carried on, not the last window's course frozen
    at the end of its grid. Windows out of order (:func:`fit.ordered`) are left out.
    """
    state = ordered(state)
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
    return replace(state, windows=win)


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
    if len(amp) == 1:                   # the repairs and the chains predict one at a time
        tau, phi = next_turn(amp[0], state.w02, state.law, h, n)
        return t0 + tau, np.array([phi])
    tau, phi = np.empty(len(amp)), np.empty(len(amp))
    for i in range(0, len(amp), HALF_SWINGS_AT_ONCE):     # a long recording's in blocks
        fwd = integrate_half_swings(amp[i:i + HALF_SWINGS_AT_ONCE], 1, state.w02, state.law,
                                    h, n, until_turn=True)
        tau[i:i + HALF_SWINGS_AT_ONCE] = fwd.tau_turn
        phi[i:i + HALF_SWINGS_AT_ONCE] = fwd.phi_turn
    return t0 + tau, phi


def repair_chain(state: FitState, rep: FitReport,
                 law: DampingLaw | None = None) -> tuple[FitState, int]:
    """Replace windows that disagree with the motion predicted from the window before.

    A window is kept when its turning point lies where the previous one predicts it (within
    a tenth of a half period, and 0.3 deg or 10 % of the amplitude); otherwise it restarts
    from the prediction. A window that fits badly where the motion predicts it is no
    window gone astray: the model (a damping law not yet identified) does not fit it, and
    restarting it (and every window after it, from its prediction) would only carry that
    error down the chain.

    ``law``: the damping law the predictions follow (the state's if None).
    """
    win = state.windows
    t0, amp = win.t0.copy(), win.amp.copy()
    ahead = state if law is None else replace(state, law=law)
    t_next, a_next = predict_next(ahead, t0, amp)
    n_bad = 0
    for k in range(1, len(t0)):
        tp, ap = t_next[k - 1], a_next[k - 1]
        if not (np.isfinite(tp) and np.isfinite(ap)):
            break                           # the motion sticks there: no swing after it
        half = tp - t0[k - 1]
        ok = (abs(t0[k] - tp) < 0.1 * half
              and abs(amp[k] - ap) < max(math.radians(0.3), 0.1 * abs(ap)))
        if not ok:
            n_bad += 1
            t0[k], amp[k] = tp, ap
            tn, an = predict_next(ahead, t0[k:k + 1], amp[k:k + 1])
            t_next[k], a_next[k] = tn[0], an[0]
    new = Windows(t0, amp, win.start, win.stop, win.hold_back)
    return replace(state, windows=new), n_bad
