"""Fitting the equation of motion, through the measurement equations, to both channels.

One window per turning point k, about one period long (from the turning point before to the one
after). In it the swing is the solution of the equation of motion (:mod:`motion`) through
phi(t_k) = A_k, phi'(t_k) = 0; the sensor sees it through the measurement equations and a sensor
model shared by the whole recording::

    f_t = r phi'' + g sin(phi),  f_n = r phi'^2 + g cos(phi)                  (docs/design.md §2)
    y = M [f_t, f_n] + b + d * s(t)        M: gains and cross-talk (misalignment),
                                           b: offsets, d: their linear drift

Unknowns: A_k and t_k of every window (local) and omega0^2, M, b, d and the sensor's radius r
(global; r is seen in a_n, where r phi'^2 grows against g cos(phi) with the amplitude, see
docs/design.md §3). A Gauss-Newton
(Levenberg-Marquardt) step solves the normal equations by the Schur complement over the local
blocks, so a recording of thousands of windows costs little more than its samples. The damping
law is held fixed here; :mod:`damping` identifies it from the amplitudes. Under strong dry
friction a_t is modelled as the mean over each bin (its steps at the turning points would
otherwise make the cost jump with t_k), and a window whose own cost a step raises keeps its
A_k, t_k (:func:`_keep_better_windows`: a window thrown across a stick would otherwise block
every step).

Rest segments (held before release, at rest after a stop) enter as extra blocks with one local
unknown, the resting angle: they tie M and b to the known norm of gravity.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace

import numpy as np

from pendulum_id.core.physics import STANDARD_GRAVITY, bend_basis
from pendulum_id.core.progress import Progress, report
from pendulum_id.core.recording import median_step
from pendulum_id.methods.eomfit.motion import (
    DampingLaw,
    HalfSwings,
    HalfSwingTable,
    HermiteBasis,
    bin_mean_correction,
    evaluate,
    grid_step,
    integrate_half_swings,
    period_at_amplitude,
    specific_force_and_rate,
    specific_force_given_trig,
    strong_dry,
)

#: Global parameters, in this order.
GLOBALS = ("w02", "m_tt", "m_tn", "m_nt", "m_nn", "b_t", "b_n", "d_t", "d_n", "c_t", "c_n",
           "r")
N_GLOBAL = len(GLOBALS)
#: The globals of the offsets' bend (c_t, c_n).
BEND = slice(GLOBALS.index("c_t"), GLOBALS.index("c_n") + 1)
_ALL = np.arange(N_GLOBAL)
_STRAIGHT = np.delete(_ALL, _ALL[BEND])


def active_globals(state: "FitState") -> np.ndarray:
    """The globals the model's readings depend on at ``state``, as indices into
    :data:`GLOBALS`: all, or all but the bend where it is held (``FitState.bend``): the
    accumulations form their Jacobians and products over these alone (the same numbers as
    before the bend existed, at its cost), the rest of the normal equations are 0."""
    return _ALL if state.bend else _STRAIGHT
#: Prior standard deviations of the sensor model around the ideal sensor (M = I, b = d = 0):
#: wide enough for any real mount, but they keep degenerate directions finite. The gains'
#: 0.05 is an uncalibrated MEMS sensor's (+-5 %): at 0.02, where vibration made the data
#: weak, a gain 4 % off was held near 1 and the amplitudes' scale took the rest (0.34 deg at
#: 43 deg, bench_sweep #37; 0.28 at 0.05).
PRIOR_SD = {"m_tt": 0.05, "m_tn": 0.05, "m_nt": 0.05, "m_nn": 0.05,
            "b_t": 0.1, "b_n": 0.1, "d_t": 0.1, "d_n": 0.1, "c_t": 0.1, "c_n": 0.1}
#: Trials of a step refused before one is tried with the release window's time held
#: (:func:`fit`): rescued at once, large steps the damping would have refused were taken
#: and two chains in 200 ended in another basin (1 deg off, half the amplitudes lost).
RESCUE_AFTER = 4
#: Levenberg-Marquardt's damping at the start of each fit, and what a step taken divides it
#: by. Less damping from the start (1e-5, divided by 10) took a fit stuck along the scale's
#: weak direction (gains 0.87 for 0.96, every amplitude 5 % large) to the truth, but over
#: bench_sweep --seed 1 it threw more chains off than it mended (angle 95th percentile
#: 0.142 -> 0.236 deg, two refusals).
LAM0 = 1e-4
LAM_DOWN = 3.0
#: Accumulations a fit may spend per iteration, on average (:func:`fit`).
EVALS_PER_ITER = 3
CHUNK = 200                   # windows per block of the accumulation (bounds the memory)
GROUP = 400                   # windows integrated together (bounds the grids' memory: the
#                               same numbers and time at 250-1000 on the swinging hour)
#: Threads an accumulation computes its blocks on, where it has blocks enough (numpy lets go
#: of the GIL in its loops): a full accumulation of the swinging hour 0.39 -> 0.26 s on 2
#: cores. A short recording's one or two blocks run on one (its numpy calls are too small to
#: gain from a second thread).
FIT_THREADS = min(2, os.cpu_count() or 1)
#: An accumulation of fewer windows runs on one thread (a pool's threads cost more to start
#: than its few blocks gain).
THREADS_FROM_WINDOWS = 2 * CHUNK
#: The half swings a trial's accumulation keeps for the full one of the same state (the
#: groups past it are integrated again there: the same numbers, and a long recording's
#: memory does not grow with its windows).
KEEP_BYTES = 64 << 20


def one_blas_thread():
    """A context in which BLAS and LAPACK run on one thread (threadpoolctl's limit, in the
    ``[fast]`` extra; without it, nothing changes). The fit's matrices are small: OpenBLAS's
    threads gain nothing on them and spin after each call, so two analyses at once on two
    cores (a batch, the sweep's workers) took a third longer than on one thread each
    (bench_sweep --seed 2: 95th percentile 3.14 against 2.25 s, the same numbers)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


class KeptSwings(list):
    """The half swings a trial's accumulation keeps for the full one of the same state, a
    group each (None where not kept), and the table they came from (None: integrated)."""

    table: "HalfSwingTable | None" = None


@dataclass
class Samples:
    """Samples for the fit (usually binned means): t, y_t, y_n, how many raw samples each
    holds (its weight), the time their samples cover (count times the sample interval; 0
    for a sample kept on its own, None when there are no bins) and the variance of their
    samples' times about t (0 for a sample on its own; None: taken as 0)."""

    t: np.ndarray
    y_t: np.ndarray
    y_n: np.ndarray
    count: np.ndarray
    span: np.ndarray | None = None
    var: np.ndarray | None = None

    def without(self, drop: np.ndarray) -> "Samples":
        """These samples but those ``drop`` (a mask) marks."""
        keep = ~np.asarray(drop, bool)
        return Samples(self.t[keep], self.y_t[keep], self.y_n[keep], self.count[keep],
                       None if self.span is None else self.span[keep],
                       None if self.var is None else self.var[keep])

    def mean_after(self, t_from: float) -> tuple[float, float, float, float]:
        """The mean time, y_t and y_n of the raw samples after ``t_from`` and their count
        (a bin counts by its mean time; nan where there are none)."""
        sel = self.t > t_from
        w = self.count[sel]
        n = float(w.sum())
        if not n:
            return math.nan, math.nan, math.nan, 0.0
        return (float(np.dot(w, self.t[sel]) / n), float(np.dot(w, self.y_t[sel]) / n),
                float(np.dot(w, self.y_n[sel]) / n), n)


def bin_samples(t: np.ndarray, a_t: np.ndarray, a_n: np.ndarray, width: float,
                raw: tuple[float, float] | None = None, time_variance: bool = True) -> Samples:
    """Means over consecutive time bins of ``width`` s (empty bins dropped).

    Averaging k samples lowers the noise by sqrt(k) and loses nothing the slow swing carries;
    the bin time is the mean time of its samples, so lost samples do not shift it. A bin of k
    samples spans k sample intervals (the median interval) around its time; the variance of
    its samples' times about it is kept for the model of a bin's mean
    (:func:`motion.bin_mean_correction`; ``time_variance`` False: None, the bins modelled as
    values). Samples in
    ``raw`` = (start, end) stay one by one (count 1, span 0): a step of phi'' there (the
    release) falls between samples, which no smooth model of a bin matches.
    """
    interval = median_step(t) if len(t) > 1 else width
    parts = []
    # block by block, each block ending where a bin does (a bin's sums are made in one
    # bincount, in sample order, whatever the blocks): the memory of a block, not of the
    # recording. t increases, so the bins are runs of samples
    i = 0
    while i < len(t):
        j = min(i + BIN_BLOCK, len(t))
        if j < len(t):
            last = math.floor((t[j - 1] - t[0]) / width)
            j = i + int(np.searchsorted(np.floor((t[i:j] - t[0]) / width), last, side="left"))
            if j == i:              # one bin longer than a block
                j = min(i + BIN_BLOCK, len(t))
                j = i + int(np.searchsorted(np.floor((t[i:] - t[0]) / width),
                                            math.floor((t[j - 1] - t[0]) / width) + 1,
                                            side="left"))
        # in time order within the block (the samples kept one by one come after its bins);
        # the blocks follow one another in time, so the whole is in time order
        part = _bins(t[i:j], a_t[i:j], a_n[i:j], t[0], width, raw, interval, time_variance)
        order = np.argsort(part[0], kind="stable")
        parts.append([None if x is None else x[order] for x in part])
        i = j
    out = []
    for k in range(6):                  # a field at a time, its blocks let go once joined
        out.append(None if parts[0][k] is None else np.concatenate([p[k] for p in parts]))
        for p in parts:
            p[k] = None
    return Samples(*out)


#: Samples binned at a time by :func:`bin_samples`.
BIN_BLOCK = 1 << 20


def _bins(t: np.ndarray, a_t: np.ndarray, a_n: np.ndarray, t_first: float, width: float,
          raw: tuple[float, float] | None, interval: float, time_variance: bool = True):
    """The bins of one block of :func:`bin_samples` (whole bins): mean t, a_t, a_n, count,
    span and the variance of the times (None without ``time_variance``), in the order of
    their bins (the samples kept one by one after them)."""
    idx = np.floor((t - t_first) / width).astype(np.int64)
    single = np.zeros(len(t), bool) if raw is None else (t >= raw[0]) & (t < raw[1])
    if single.any():
        idx[single] = idx.max() + 1 + np.arange(int(single.sum()))    # bins of their own
    # the occupied bins only: work and memory follow the samples, not the time they span (a
    # clock jump of 1e9 s would otherwise ask for 1e11 bins)
    _, idx = np.unique(idx, return_inverse=True)
    cnt = np.bincount(idx).astype(float)
    mean = [np.bincount(idx, weights=x) / cnt for x in (t, a_t, a_n)]
    span = np.where(np.bincount(idx, weights=single) > 0, 0.0, cnt * interval)
    if not time_variance:
        return mean[0], mean[1], mean[2], cnt, span, None
    # the times' variance about their mean (from the offsets: no cancellation at large t)
    u = t - mean[0][idx]
    return mean[0], mean[1], mean[2], cnt, span, np.bincount(idx, weights=u * u) / cnt


@dataclass
class SensorModel:
    """y = M f + b + d s(t) + c u(t), s(t) = (t - t_mid)/t_half, u = s^2 - 1/3: offsets, a
    drift and its bend (a warm-up's, which no line follows; u is orthogonal to 1 and s over
    the recording, so b and d keep their meaning)."""

    m: np.ndarray = field(default_factory=lambda: np.eye(2))
    b: np.ndarray = field(default_factory=lambda: np.zeros(2))
    d: np.ndarray = field(default_factory=lambda: np.zeros(2))
    t_mid: float = 0.0
    t_half: float = 1.0
    c: np.ndarray = field(default_factory=lambda: np.zeros(2))

    def vector(self) -> np.ndarray:
        """The model's parameters as one vector (the fit's global unknowns)."""
        return np.concatenate([self.m.ravel(), self.b, self.d, self.c])

    @classmethod
    def from_vector(cls, v: np.ndarray, t_mid: float, t_half: float) -> "SensorModel":
        """The model from :meth:`vector`'s layout."""
        return cls(v[:4].reshape(2, 2).copy(), v[4:6].copy(), v[6:8].copy(), t_mid, t_half,
                   v[8:10].copy())

    def s(self, t):
        """Normalised time of the bias drift, -1 .. 1 over the recording."""
        return (np.asarray(t) - self.t_mid) / self.t_half

    def offset(self, t):
        """b + d s(t) + c u(t) on each channel."""
        s = self.s(t)
        u = bend_basis(s)
        b, d, c = self.b, self.d, self.c
        return b[0] + d[0] * s + c[0] * u, b[1] + d[1] * s + c[1] * u

    def apply(self, f_t, f_n, t):
        """The readings the sensor gives for the specific force (f_t, f_n)."""
        o_t, o_n = self.offset(t)
        m = self.m
        return (m[0, 0] * f_t + m[0, 1] * f_n + o_t,
                m[1, 0] * f_t + m[1, 1] * f_n + o_n)

    def invert(self, y_t, y_n, t):
        """Specific force from readings: M^-1 (y - b - d s - c u)."""
        o_t, o_n = self.offset(t)
        inv = np.linalg.inv(self.m)
        zt = np.asarray(y_t) - o_t
        zn = np.asarray(y_n) - o_n
        return inv[0, 0] * zt + inv[0, 1] * zn, inv[1, 0] * zt + inv[1, 1] * zn


@dataclass
class Windows:
    """The windows: turning time and amplitude (the unknowns), and which samples each holds."""

    t0: np.ndarray            # (K,)
    amp: np.ndarray           # (K,)
    start: np.ndarray         # (K,) first sample index
    stop: np.ndarray          # (K,) one past the last
    hold_back: np.ndarray     # (K,) the arm was held before this swing (first after release)

    def __len__(self) -> int:
        return len(self.t0)

    def take(self, sel) -> "Windows":
        """The windows ``sel`` selects (a slice, indices or a mask), in their order."""
        return Windows(self.t0[sel], self.amp[sel], self.start[sel], self.stop[sel],
                       self.hold_back[sel])


@dataclass
class RestBlock:
    """Samples at rest: their mean readings, count and mean time; unknown: the angle."""

    t: float
    y_t: float
    y_n: float
    count: float
    angle: float


@dataclass
class FitState:
    """Everything the fit estimates, and what it needs fixed."""

    windows: Windows
    w02: float
    sensor: SensorModel
    law: DampingLaw
    radius: float
    g: float = STANDARD_GRAVITY
    rests: list[RestBlock] = field(default_factory=list)
    sigma: np.ndarray = field(default_factory=lambda: np.array([0.05, 0.05]))
    #: Prior on the radius: (centre, standard deviation) in m; None holds r where it is.
    radius_prior: tuple[float, float] | None = None
    #: Where the samples show the release (the step of a_t, :func:`chain.release_step`):
    #: (time, standard deviation) in s; None where they show none.
    release_seen: tuple[float, float] | None = None
    #: The priors' weight against the samples (:func:`_prior`): 1, or less where the noise
    #: the samples are weighted by (``sigma``) overstates what reaches the swing
    #: (:func:`chain.prior_weight`).
    prior_weight: float = 1.0
    #: Whether the bend of the offsets' drift (``SensorModel.c``) is fitted: only where the
    #: data call for it (:func:`chain.with_bend`); held at its value (0) otherwise.
    bend: bool = False

    def global_vector(self) -> np.ndarray:
        """omega0^2, the sensor model and the radius as one vector."""
        return np.concatenate([[self.w02], self.sensor.vector(), [self.radius]])


@dataclass
class FitReport:
    """Convergence and uncertainties of a fit."""

    iterations: int
    cost: float
    converged: bool
    se_local: np.ndarray          # (K, 2): standard errors of A_k, t_k
    se_global: np.ndarray         # (N_GLOBAL,)
    sigma: np.ndarray             # residual std per channel (per raw sample)
    rms_window: np.ndarray        # (K, 2) residual RMS per window and channel
    se_own: np.ndarray | None = None   # (K, 2): se_local's part from each window's own samples
    #: (K, 2, G): the globals' share of (A_k, t_k) as factors, Cov = root_j root_k^T
    common_root: np.ndarray | None = None
    #: Whether the fit stopped because every trial of its last step was refused (the cost
    #: rose however far the damping was raised), not because the steps stopped gaining: it
    #: has then not converged
    refused: bool = False


# --------------------------------------------------------------------------- the window model

def _grid(state: FitState, amp: np.ndarray, w02: float) -> tuple[float, int]:
    w0 = math.sqrt(w02)
    h = grid_step(w0)
    big = float(np.max(np.abs(amp))) if len(amp) else 0.0
    n = int(math.ceil(0.87 * float(period_at_amplitude(min(big, 3.0), w0)) / h)) + 2
    return h, n


def in_order(t0: np.ndarray) -> np.ndarray:
    """The windows whose turning time comes after every one before it.

    A window after the swing stopped (or faded) hardly depends on its turning time, and the
    fit may carry it anywhere; such a window holds no swing and takes no part in the course.
    """
    t0 = np.asarray(t0, dtype=float)
    if not len(t0):
        return np.zeros(0, bool)
    before = np.maximum.accumulate(np.r_[-np.inf, t0[:-1]])
    return t0 > before


def ordered(state: FitState) -> FitState:
    """``state`` with only the windows :func:`in_order`."""
    w = state.windows
    keep = in_order(w.t0)
    if keep.all():
        return state
    return replace(state, windows=w.take(keep))


def window_course(state: FitState, t: np.ndarray, rows: np.ndarray, t0: np.ndarray,
                  amp: np.ndarray, hold_back: np.ndarray, w02: float,
                  swings: tuple[HalfSwings, HalfSwings] | None = None):
    """phi, phi', phi'', phi''' of windows ``rows`` at sample times ``t`` (same shape).

    ``t0``, ``amp``, ``hold_back`` describe the windows (indexed by ``rows``). Returns the four
    arrays and the half swings (reusable for other times with the same windows).
    """
    (out,), swings = window_course_variants(state, t, rows, t0, [(amp, w02)], hold_back, swings)
    return out, swings


def variants_grid(state: FitState, variants: list) -> tuple[float, int]:
    """The integration grid (step, steps) of :func:`integrate_variants` for ``variants``:
    the step of the largest omega0^2, the steps to cover the largest amplitude's swing."""
    amps = np.concatenate([np.ravel(a) for a, _ in variants])
    return _grid(state, amps, max(float(np.max(w)) for _, w in variants))


def integrate_variants(state: FitState, variants: list, hold_back: np.ndarray,
                       grid: tuple[float, int] | None = None,
                       table: HalfSwingTable | None = None) -> HalfSwings:
    """Both half swings of K windows for each (amplitudes, omega0^2) variant, in one call:
    rows v*K + k forward and (V + v)*K + k backward in time. ``grid``: (step, steps), by
    default :func:`variants_grid` of the variants (a half swing's numbers depend on it).
    ``table``: the half swings interpolated from it (on its grid), those held before release
    integrated."""
    K = len(hold_back)
    V = len(variants)
    amps = np.concatenate([np.broadcast_to(a, (K,)) for a, _ in variants] * 2)
    w02s = np.concatenate([np.broadcast_to(np.asarray(w, float), (K,)) for _, w in variants] * 2)
    direction = np.repeat([1.0, -1.0], V * K)
    hold = np.concatenate([np.zeros(V * K, bool), np.tile(hold_back, V)])
    if table is None:
        h, n = _grid(state, amps, float(np.max(w02s))) if grid is None else grid
        return integrate_half_swings(amps, direction, w02s, state.law, h, n, hold=hold)
    # a call a variant and direction, K half swings each: the model's numbers are then those
    # of the same call whatever variants come with it (see HalfSwingTable.half_swings)
    parts = [table.half_swings(amps[i * K:(i + 1) * K], direction[i * K], w02s[i * K])
             for i in range(2 * V)]
    hs = HalfSwings(*(np.concatenate([getattr(p, f) for p in parts])
                      for f in ("phi", "omega")), table.h,
                    *(np.concatenate([getattr(p, f) for p in parts])
                      for f in ("direction", "w02", "s0", "tau_turn", "phi_turn", "held",
                                "acc")), None)
    held = np.flatnonzero(hold)
    if len(held):
        # integrated with the table's nodes (swing_table), else on their own: the same numbers
        own = table.held_swings(amps[held], w02s[held])
        if own is None:
            own = integrate_half_swings(amps[held], direction[held], w02s[held], state.law,
                                        table.h, table.n, hold=hold[held])
        for f in ("phi", "omega", "acc", "s0", "tau_turn", "phi_turn", "held"):
            getattr(hs, f)[held] = getattr(own, f)
    return hs


#: The accumulations interpolate the half swings from a :class:`motion.HalfSwingTable` for
#: this many windows and more (below, its nodes cost more than the windows' own).
TABLE_MIN_WINDOWS = 16


def swing_table(state: FitState, eps_a: float, eps_w: float) -> HalfSwingTable | None:
    """The table of half swings every group of the accumulation at ``state`` takes its
    variants from (:func:`_variants`: the amplitudes and amplitudes + eps_a, omega0^2 and
    omega0^2 + eps_w, both directions), on the grid of all of them; None where none serves
    (too few windows, a law a table does not serve)."""
    win = state.windows
    if len(win) < TABLE_MIN_WINDOWS or not HalfSwingTable.applies(state.law):
        return None
    variants = _variants(win.amp, state.w02, True, eps_a, eps_w)
    h, n = variants_grid(state, variants)
    pairs = [(d, w) for d in (1.0, -1.0) for _, w in variants[::2]]
    # the windows held before release (backward in time), of every variant, join the nodes'
    # integration: on their own they cost the numpy integration's price a step for a few
    back = win.hold_back
    held = (np.concatenate([a[back] for a, _ in variants]),
            np.concatenate([np.broadcast_to(np.asarray(w, float), back.shape)[back]
                            for _, w in variants]))
    return HalfSwingTable.build(state.law, pairs, h, n, np.concatenate([win.amp,
                                                                         win.amp + eps_a]),
                                held)


def window_course_variants(state: FitState, t: np.ndarray, rows: np.ndarray, t0: np.ndarray,
                           variants: list, hold_back: np.ndarray, swings: HalfSwings | None = None,
                           trig: bool = False, orders: list[int] | None = None):
    """:func:`window_course` for several (amplitudes, omega0^2) variants of the same windows,
    integrated together: both halves of every window of every variant in one call. With
    ``trig`` each variant's course ends with sin(phi) and cos(phi); ``orders``: per variant,
    the highest derivative of phi wanted (:func:`motion.evaluate`; all by default)."""
    law = state.law
    K = len(t0)
    V = len(variants)
    if swings is None:
        swings = integrate_variants(state, variants, hold_back)
    tau = t - t0[rows]
    ahead = tau >= 0
    # each sample from the half swing it lies on: forward after the turning point, else back
    # the times' Hermite basis once for every variant (each on the same grid)
    basis = HermiteBasis(tau, swings.h, swings.phi.shape[1] - 1) if V > 1 else None
    outs = [evaluate(swings, tau, law, np.where(ahead, rows + v * K, rows + (V + v) * K), trig,
                     3 if orders is None else orders[v], basis=basis)
            for v in range(V)]
    return outs, swings


def _chunks(win: Windows) -> list[np.ndarray]:
    """Blocks of windows for the accumulation. A window much longer than the others (the first,
    with the whole rest before release) gets a block of its own: the block is padded to its
    longest window."""
    K = len(win)
    lengths = win.stop - win.start
    typical = float(np.median(lengths)) if K else 0.0
    long_ = [k for k in range(min(K, 2)) if lengths[k] > 1.5 * typical]
    first = max(long_) + 1 if long_ else 0
    blocks = [np.array([k]) for k in range(first)]
    blocks += [np.arange(lo, min(lo + CHUNK, K)) for lo in range(first, K, CHUNK)]
    return blocks


def _groups(win: Windows, single: bool = False) -> list[tuple[int, int, list[np.ndarray]]]:
    """Consecutive blocks of :func:`_chunks` gathered into groups of about ``GROUP`` windows:
    the half swings of a group are integrated in one call (the cost is per step, not per
    window), then evaluated block by block. Returns (first window, one past the last, blocks).
    ``single``: a group a block (half swings from a table cost per window)."""
    groups: list[tuple[int, int, list[np.ndarray]]] = []
    for sel in _chunks(win):
        if not single and groups and groups[-1][1] - groups[-1][0] + len(sel) <= GROUP:
            lo, _, blocks = groups[-1]
            groups[-1] = (lo, int(sel[-1]) + 1, blocks + [sel])
        else:
            groups.append((int(sel[0]), int(sel[-1]) + 1, [sel]))
    return groups


def _chunk_arrays(samples: Samples, win: Windows, sel: np.ndarray):
    """Padded sample indices (k, m) of the windows ``sel`` and their mask."""
    lengths = win.stop[sel] - win.start[sel]
    m = int(lengths.max()) if len(sel) else 0
    j = np.arange(m)[None, :]
    mask = j < lengths[:, None]
    idx = np.where(mask, win.start[sel][:, None] + j, 0)
    return idx, mask


def binned_tangential(phi, om, acc, jerk, course_lo, course_hi, span, radius: float,
                      g: float = STANDARD_GRAVITY, trig: tuple | None = None,
                      rate: bool = True):
    """a_t averaged over the bins, and its time derivative, for a phi'' that steps.

    Dry friction steps phi'' by 2 mu at every turning point (and a stick sets it to 0): the
    value at the bin time is then no mean of the bin, and a step passing a bin time makes the
    fit's cost jump with t_k. phi' is continuous, and the mean of phi'' over a bin is the
    change of phi' across it (s: the bin's span)::

        <a_t> = r (phi'(t + s/2) - phi'(t - s/2)) / s + g sin(phi)
        d<a_t>/dt = r (phi''(t + s/2) - phi''(t - s/2)) / s + g cos(phi) phi'

    ``phi``, ``om``, ``acc``, ``jerk`` are the course at the bin times, ``course_lo`` and
    ``course_hi`` at t - s/2 and t + s/2. A single sample (span 0) has its value at its time.
    ``trig``: (sin phi, cos phi) where the caller has them. Without ``rate``, d<a_t>/dt is
    None (and the courses at the bins' edges need phi and phi' only).
    """
    sp, cp = (np.sin(phi), np.cos(phi)) if trig is None else trig
    single = span <= 0.0
    s = np.where(single, 1.0, span)
    f_t = np.where(single, radius * acc, radius * (course_hi[1] - course_lo[1]) / s) \
        + g * sp
    if not rate:
        return f_t, None
    df_t = np.where(single, radius * jerk, radius * (course_hi[2] - course_lo[2]) / s) \
        + g * cp * om
    return f_t, df_t


def _predict(state: FitState, samples: Samples, idx, rows, t0, variants, hold, sensor,
             swings: HalfSwings | None = None, full: bool = True):
    """Model readings at the samples ``idx`` of windows ``rows`` for each (amplitudes,
    omega0^2) variant; ``swings`` (integrated for those variants) is reused when given.
    Returns, per variant, (y_t, y_n, f_t, f_n, df_t, df_n, dr_t, dr_n) for the first with
    ``full`` and (y_t, y_n) for the others (the finite differences need no more), and the
    half swings.

    Under strong dry friction (:func:`motion.strong_dry`) a_t is the mean over each bin
    (:func:`binned_tangential`).
    """
    t = samples.t[idx]
    var = None if samples.var is None else samples.var[idx]
    # the third derivative for the readings' rate (the model's Jacobian) and for the bins'
    # means: the model's correction serves every variant (it is (omega w)^2 / 24 of the
    # swing's content; its own change with the parameters, that much of the Jacobian's, is
    # left out)
    orders = [3 if full or var is not None else 2] + [2] * (len(variants) - 1)
    outs, swings = window_course_variants(state, t, rows, t0, variants, hold, swings, trig=True,
                                          orders=orders)
    binned = samples.span is not None and strong_dry(state.law, state.w02)
    if binned:
        span = samples.span[idx]
        # at the bins' edges phi' (a bin's mean of phi'') and, for the model's rate, phi''
        orders = [2 if v == 0 and full else 1 for v in range(len(variants))]
        lo, _ = window_course_variants(state, t - 0.5 * span, rows, t0, variants, hold, swings,
                                       orders=orders)
        hi, _ = window_course_variants(state, t + 0.5 * span, rows, t0, variants, hold, swings,
                                       orders=orders)
    res = []
    for v, (phi, om, acc, jerk, sp, cp) in enumerate(outs):
        if var is not None and v == 0:
            # a bin's mean, not the value at its time (the sensor model is linear in f and t)
            c_t, c_n = bin_mean_correction(var, om, acc, jerk, sp, cp, state.law, state.w02,
                                           state.radius, state.g, tangential_rate=not binned)
        if v > 0 or not full:
            f_t, f_n = specific_force_given_trig(om, acc, sp, cp, state.radius, state.g)
            if binned:
                f_t, _ = binned_tangential(phi, om, acc, jerk, lo[v], hi[v], span, state.radius,
                                           state.g, trig=(sp, cp), rate=False)
            if var is not None:
                f_t, f_n = f_t + c_t, f_n + c_n
            res.append(sensor.apply(f_t, f_n, t))
            continue
        f_t, f_n, df_t, df_n = specific_force_and_rate(phi, om, acc, jerk, state.radius, state.g,
                                                       trig=(sp, cp))
        if binned:
            f_t, df_t = binned_tangential(phi, om, acc, jerk, lo[v], hi[v], span, state.radius,
                                          state.g, trig=(sp, cp))
        if var is not None:
            f_t, f_n = f_t + c_t, f_n + c_n
        y_t, y_n = sensor.apply(f_t, f_n, t)
        # the measurement equations are linear in r: d f/d r = (f - g (sin phi, cos phi))/r
        dr_t = (f_t - state.g * sp) / state.radius
        dr_n = (f_n - state.g * cp) / state.radius
        res.append((y_t, y_n, f_t, f_n, df_t, df_n, dr_t, dr_n))
    return res, swings


def _variants(amp: np.ndarray, w02: float, want_jac: bool, eps_a: float, eps_w: float):
    """(amplitudes, omega0^2) of the model and, with ``want_jac``, of its two differences."""
    if not want_jac:
        return [(amp, w02)]
    return [(amp, w02), (amp + eps_a, w02), (amp, w02 + eps_w)]


def _joined(model: HalfSwings, rest: HalfSwings) -> HalfSwings:
    """The half swings of the model (one variant: rows k forward, K + k backward) and of
    further variants (:func:`integrate_variants`' layout) as if all had been integrated in one
    call (on the same grid the same numbers: each half swing is integrated on its own)."""
    K = len(model.s0) // 2
    V = len(rest.s0) // (2 * K)

    def rows(a, b):
        return np.concatenate([a[:K], b[:V * K], a[K:], b[V * K:]])

    signs = None
    if model.acc_sign is not None:
        signs = tuple(rows(a, b) for a, b in zip(model.acc_sign, rest.acc_sign))
    return HalfSwings(*(rows(getattr(model, f), getattr(rest, f))
                        for f in ("phi", "omega")), model.h,
                      *(rows(getattr(model, f), getattr(rest, f))
                        for f in ("direction", "w02", "s0", "tau_turn", "phi_turn", "held",
                                  "acc")), signs)


def _group_swings(state: FitState, lo: int, hi: int, want_jac: bool, eps_a: float,
                  eps_w: float, jac_grid: bool, kept: HalfSwings | None,
                  table: HalfSwingTable | None):
    """The :func:`_variants` of the windows lo:hi and their half swings (see :func:`_blocks`;
    ``jac_grid``: on the grid of the variants with the Jacobian's; ``kept``: the group's half
    swings of the model, integrated so already)."""
    win = state.windows
    variants = _variants(win.amp[lo:hi], state.w02, want_jac, eps_a, eps_w)
    hold = win.hold_back[lo:hi]
    if table is not None:
        grid = (table.h, table.n)
    else:
        grid = variants_grid(state, _variants(win.amp[lo:hi], state.w02, True, eps_a, eps_w)) \
            if jac_grid else None
    if kept is not None and want_jac:
        swings = _joined(kept, integrate_variants(state, variants[1:], hold, grid, table))
    elif kept is not None:
        swings = kept
    else:
        swings = integrate_variants(state, variants, hold, grid, table)
    return variants, swings


def _blocks(state: FitState, want_jac: bool, eps_a: float, eps_w: float,
            jac_grid: bool = False, model: list[HalfSwings] | None = None):
    """The accumulation's blocks with the half swings of their group: yields (first window
    of the group, one past its last, the block's windows, the group's :func:`_variants` and
    their half swings). ``jac_grid``: the half swings on the grid the variants with the
    Jacobian's take (:func:`variants_grid`), also without ``want_jac``. ``model``: each
    group's half swings of the model (the first variant) integrated so already (with
    ``jac_grid``, no ``want_jac``): with ``want_jac`` only the differences are integrated."""
    table = swing_table(state, eps_a, eps_w)
    for g, (lo, hi, blocks) in enumerate(_groups(state.windows, table is not None)):
        kept = model[g] if model is not None else None      # None: not kept (KEEP_BYTES)
        variants, swings = _group_swings(state, lo, hi, want_jac, eps_a, eps_w,
                                         jac_grid or model is not None, kept, table)
        for sel in blocks:
            yield lo, hi, sel, variants, swings


def _jacobians(state: FitState, t: np.ndarray, preds: list, eps_a: float, eps_w: float):
    """J_local (..., 2, 2) and J_global (..., 2, N_GLOBAL) of the readings at times ``t``
    from :func:`_predict`'s ``preds`` for the :func:`_variants` (amplitudes + eps_a,
    omega0^2 + eps_w)."""
    y_t, y_n, f_t, f_n, df_t, df_n, dr_t, dr_n = preds[0]
    ya_t, ya_n = preds[1][:2]
    yw_t, yw_n = preds[2][:2]
    m = state.sensor.m
    s = state.sensor.s(t)
    # local: d/dA by a finite difference, d/dt0 analytic (the model moves with t0; under
    # dry friction the bin means keep it smooth across the steps of a_t)
    Jl = np.empty(t.shape + (2, 2))
    # a step of phi'' (the release, dry friction) that the difference moves across a
    # sample makes the quotient ~ step/eps_a: no derivative, and it would claim an
    # amplitude known to 1e-6 deg. A smooth swing's d y/dA is at most a few times
    # g + r omega0^2 (eq. 2-3 differentiated): the quotient is held to ten times that
    bound = 10.0 * (state.g + state.radius * state.w02) * float(np.abs(m).max())
    Jl[..., 0, 0] = np.clip((ya_t - y_t) / eps_a, -bound, bound)
    Jl[..., 1, 0] = np.clip((ya_n - y_n) / eps_a, -bound, bound)
    Jl[..., 0, 1] = -(m[0, 0] * df_t + m[0, 1] * df_n)
    Jl[..., 1, 1] = -(m[1, 0] * df_t + m[1, 1] * df_n)
    # the columns of active_globals(state): the bend's (9, 10) only where it is fitted
    Jg = np.zeros(t.shape + (2, len(active_globals(state))))
    Jg[..., 0, 0] = (yw_t - y_t) / eps_w
    Jg[..., 1, 0] = (yw_n - y_n) / eps_w
    Jg[..., 0, 1], Jg[..., 0, 2] = f_t, f_n
    Jg[..., 1, 3], Jg[..., 1, 4] = f_t, f_n
    Jg[..., 0, 5] = 1.0
    Jg[..., 1, 6] = 1.0
    Jg[..., 0, 7] = s
    Jg[..., 1, 8] = s
    if state.bend:
        u = bend_basis(s)
        Jg[..., 0, 9] = u
        Jg[..., 1, 10] = u
    Jg[..., 0, -1] = m[0, 0] * dr_t + m[0, 1] * dr_n
    Jg[..., 1, -1] = m[1, 0] * dr_t + m[1, 1] * dr_n
    return Jl, Jg


# --------------------------------------------------------------------------- normal equations

def _accumulate(state: FitState, samples: Samples, want_jac: bool = True,
                jac_grid: bool = False, model: list[HalfSwings] | None = None,
                keep: list[HalfSwings] | None = None):
    """Cost and, with ``want_jac``, the blocks of the normal equations over all windows; and
    each window's residual RMS per channel and own cost.

    ``jac_grid`` (without ``want_jac``): the half swings on the grid ``want_jac`` takes, so
    the cost, RMS and window costs are those of the full accumulation, bit for bit. ``keep``:
    a list that each group's half swings are appended to (None past :data:`KEEP_BYTES`), to
    pass as ``model`` to the full accumulation of the same state, which then integrates the
    differences only (:func:`_blocks`)."""
    win = state.windows
    K = len(win)
    sensor = state.sensor
    w02 = state.w02
    wt_c = 1.0 / state.sigma ** 2
    U = np.zeros((K, 2, 2))
    act = active_globals(state)         # the Jacobians' columns (the bend's where fitted)
    Ga = len(act)
    C = np.zeros((K, 2, Ga))
    gl = np.zeros((K, 2))
    V = np.zeros((Ga, Ga))
    gg = np.zeros(Ga)
    cost = 0.0
    rms = np.zeros((K, 2))
    wcost = np.zeros(K)
    eps_a = 1e-6
    eps_w = 1e-7 * w02
    kept_bytes = 0

    caller_errors = np.geterr()         # numpy's error handling is the thread's own
    # the table of the same state's trial (model), else this state's
    table = model.table if isinstance(model, KeptSwings) and model.table is not None \
        else swing_table(state, eps_a, eps_w)
    if isinstance(keep, KeptSwings):
        keep.table = table

    def group(g, lo, hi, blocks):
        # a group's half swings, then its blocks' shares
        with np.errstate(**caller_errors):
            kept = model[g] if model is not None else None
            variants, swings = _group_swings(state, lo, hi, want_jac, eps_a, eps_w,
                                             jac_grid or model is not None, kept, table)
            return swings, [block_terms(lo, hi, sel, variants, swings) for sel in blocks]

    def block_terms(lo, hi, sel, variants, swings):
        # one block's share: its cost, window costs and RMS, and with want_jac its blocks of
        # the normal equations and its sums over the globals
        idx, mask = _chunk_arrays(samples, win, sel)
        rows = np.broadcast_to((sel - lo)[:, None], idx.shape)
        t0, hold = win.t0[lo:hi], win.hold_back[lo:hi]
        preds, _ = _predict(state, samples, idx, rows, t0, variants, hold, sensor, swings,
                            full=want_jac)
        y_t, y_n = preds[0][:2]
        r = np.stack([samples.y_t[idx] - y_t, samples.y_n[idx] - y_n], axis=-1)   # (k, m, 2)
        counts = mask * samples.count[idx]                                         # (k, m)
        w = counts[..., None] * wt_c                                               # (k, m, 2)
        rr = (w * r * r)
        cnt = np.maximum(counts.sum(axis=1), 1.0)
        out = [float(rr.sum()), rr.sum(axis=(1, 2)),
               np.sqrt((counts[..., None] * r * r).sum(axis=1) / cnt[:, None])]
        if not want_jac:
            return out
        Jl, Jg = _jacobians(state, samples.t[idx], preds, eps_a, eps_w)
        # the sums over samples and channels as matrix products: (k, m*2, .) per window
        k_ = len(sel)
        wJl = (Jl * w[..., None]).reshape(k_, -1, 2).transpose(0, 2, 1)        # (k, 2, m*2)
        Jl2, Jg2 = Jl.reshape(k_, -1, 2), Jg.reshape(k_, -1, Ga)
        r2 = r.reshape(k_, -1, 1)
        # the globals' sums window by window, then over the windows: one product over all
        # k*m*2 rows is large enough for OpenBLAS to spread over threads, whose spinning
        # after it slowed everything else on a busy 2-core machine by as much again
        wJg = (Jg * w[..., None]).reshape(k_, -1, Ga).transpose(0, 2, 1)  # (k, G, m*2)
        return out + [wJl @ Jl2, wJl @ Jg2, (wJl @ r2)[..., 0], (wJg @ Jg2).sum(axis=0),
                      (wJg @ r2)[..., 0].sum(axis=0)]

    def add(blocks, done):
        nonlocal cost, V, gg, kept_bytes
        swings, outs = done
        if keep is not None:
            size = swings.phi.nbytes + swings.omega.nbytes + (
                swings.acc.nbytes if swings.acc is not None else 0)
            if kept_bytes + size <= KEEP_BYTES:
                keep.append(swings)
                kept_bytes += size
            else:
                keep.append(None)       # integrated again by the full accumulation
        for sel, out in zip(blocks, outs):
            cost += out[0]
            wcost[sel], rms[sel] = out[1], out[2]
            if want_jac:
                U[sel], C[sel], gl[sel] = out[3], out[4], out[5]
                V += out[6]
                gg += out[7]

    # the groups on FIT_THREADS threads, added up in their order whatever order they finish
    # in (the same sums); at most four a thread in hand (the memory of a few groups)
    groups = _groups(win, table is not None)
    pending: deque = deque()
    threads = FIT_THREADS if K >= THREADS_FROM_WINDOWS else 1
    if threads == 1:
        for g, (lo, hi, blocks) in enumerate(groups):
            add(blocks, group(g, lo, hi, blocks))
        return (cost, U, *full_globals(act, N_GLOBAL, C, V, gg, gl), rms, wcost)
    with ThreadPoolExecutor(threads) as pool:
        for g, (lo, hi, blocks) in enumerate(groups):
            pending.append((blocks, pool.submit(group, g, lo, hi, blocks)))
            while len(pending) > 4 * threads:
                blocks_done, job = pending.popleft()
                add(blocks_done, job.result())
        while pending:
            blocks_done, job = pending.popleft()
            add(blocks_done, job.result())
    return (cost, U, *full_globals(act, N_GLOBAL, C, V, gg, gl), rms, wcost)


def full_globals(cols: np.ndarray, size: int, C: np.ndarray, V: np.ndarray, g: np.ndarray,
                 *rest):
    """The cross terms C (..., len(cols)), normal matrix V and right-hand side g formed over
    the unknowns ``cols`` (:func:`active_globals`, and the law's after them) as those of all
    ``size`` of them (0 elsewhere), in the order (C, *rest, V, g): ``rest`` passes through."""
    if len(cols) == size:
        return (C, *rest, V, g)
    Cf = np.zeros(C.shape[:-1] + (size,))
    Cf[..., cols] = C
    Vf = np.zeros((size, size))
    Vf[np.ix_(cols, cols)] = V
    gf = np.zeros(size)
    gf[cols] = g
    return (Cf, *rest, Vf, gf)


def _rest_terms(state: FitState):
    """Cost and normal-equation blocks of the rest segments (one local unknown each)."""
    out = []
    cost = 0.0
    g = state.g
    sensor = state.sensor
    wt_c = 1.0 / state.sigma ** 2
    for rb in state.rests:
        f_t, f_n = g * math.sin(rb.angle), g * math.cos(rb.angle)
        y_t, y_n = sensor.apply(f_t, f_n, rb.t)
        r = np.array([rb.y_t - y_t, rb.y_n - y_n])
        w = rb.count * wt_c
        cost += float((w * r * r).sum())
        m = sensor.m
        jl = np.array([m[0, 0] * g * math.cos(rb.angle) - m[0, 1] * g * math.sin(rb.angle),
                       m[1, 0] * g * math.cos(rb.angle) - m[1, 1] * g * math.sin(rb.angle)])
        s = float(sensor.s(rb.t))
        jg = np.zeros((2, N_GLOBAL))
        jg[0, 1], jg[0, 2], jg[1, 3], jg[1, 4] = f_t, f_n, f_t, f_n
        jg[0, 5] = jg[1, 6] = 1.0
        jg[0, 7] = jg[1, 8] = s
        jg[0, 9] = jg[1, 10] = bend_basis(s)
        out.append((float((w * jl * jl).sum()), (w * jl) @ jg, float((w * jl * r).sum()),
                    (jg.T * w) @ jg, (jg.T * w) @ r))
    return cost, out


def _prior(state: FitState, theta: np.ndarray):
    """Diagonal prior precision and the prior's pull on the globals."""
    P = np.zeros(N_GLOBAL)
    ideal = np.array([0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, state.radius])
    for i, name in enumerate(GLOBALS):
        if name in PRIOR_SD:
            P[i] = 1.0 / PRIOR_SD[name] ** 2
    if state.radius_prior is not None:
        ideal[-1] = state.radius_prior[0]
        P[-1] = 1.0 / state.radius_prior[1] ** 2
    P *= state.prior_weight
    return P, -P * (theta - ideal), float((P * (theta - ideal) ** 2).sum())


def _keep_better_windows(state: FitState, trial: FitState, samples: Samples,
                         wcost: np.ndarray, wcost_trial: np.ndarray,
                         among: np.ndarray | None = None, times_only: bool = False
                         ) -> tuple[FitState, np.ndarray, np.ndarray]:
    """``trial``, a step from ``state`` (window costs ``wcost``, and ``wcost_trial`` there),
    where every window whose own cost rose keeps its old A_k, t_k if these do better with the
    trial's globals (``among``: of these windows only; None: of all; ``times_only``: its
    old t_k with the trial's A_k); with the indices of the windows kept and their costs there
    (on the trial's grid).

    Given the globals the windows are independent, so this never raises the cost; it keeps a
    window that the step throws across a jump of its model from blocking the step of all the
    others. Under dry friction: A_k through zero, or a stick appearing at a turning point. At
    the release: phi'' steps there by omega0^2 sin(A) (r omega0^2 sin(A) in a_t), between
    two samples; a step of t_k that moves the release past a sample costs that jump squared
    over the noise, which the smooth model of the normal equations does not see (r = L_eq
    at 29 deg: 4.7 m/s^2, a hundred times the noise, and every step of the fit refused).
    """
    worse = np.flatnonzero(wcost_trial > wcost)
    if among is not None:
        worse = np.intersect1d(worse, among)
    none = np.zeros(0, np.int64), np.zeros(0)
    if not len(worse):
        return (trial, *none)
    old, new = state.windows, trial.windows
    amp = new.amp if times_only else old.amp
    probe = replace(trial, windows=Windows(old.t0[worse], amp[worse], old.start[worse],
                                           old.stop[worse], old.hold_back[worse]))
    kept_cost = _accumulate(probe, samples, want_jac=False, jac_grid=True)[-1]
    back = kept_cost < wcost_trial[worse]
    if not back.any():
        return (trial, *none)
    k = worse[back]
    t0, amp = new.t0.copy(), new.amp.copy()
    t0[k] = old.t0[k]
    if not times_only:
        amp[k] = old.amp[k]
    return (replace(trial, windows=Windows(t0, amp, new.start, new.stop, new.hold_back)), k,
            kept_cost[back])


def release_of(state: FitState) -> tuple[float | None, float | None]:
    """(time, angle) where the first window's swing leaves the held arm, by the model; None
    where the first window holds no release or the swing does not reach it."""
    swing = _first_release_swing(state)
    if swing is None or not (math.isfinite(swing[0]) and math.isfinite(swing[1])):
        return None, None
    return float(state.windows.t0[0] - swing[0]), swing[1]


def _first_release_swing(state: FitState) -> tuple[float, float, float, float] | None:
    """:func:`_release_swing` of the first window, None where it holds no release."""
    w = state.windows
    if not len(w) or not w.hold_back[0]:
        return None
    return _release_swing(float(w.amp[0]), float(state.w02), state.law.viscous,
                          state.law.quadratic, state.law.dry)


#: Steps of the first window's amplitude (rad) and of omega0^2 (relative) for the
#: derivatives of the model's release time.
RELEASE_EPS_A = 1e-5
RELEASE_EPS_W = 1e-6


@functools.lru_cache(maxsize=64)
def _release_swing(amp: float, w02: float, viscous: float, quadratic: float,
                   dry: float) -> tuple[float, float, float, float]:
    """The first window's half swing back to the held arm: its duration and the arm's angle,
    and the duration with the amplitude + RELEASE_EPS_A and with omega0^2 (1 +
    RELEASE_EPS_W), in one integration (remembered: a fit asks for the same state's at its
    trial and at its next iteration)."""
    law = DampingLaw(viscous, quadratic, dry)
    amps = np.array([amp, amp + RELEASE_EPS_A, amp])
    w02s = np.array([w02, w02, w02 * (1.0 + RELEASE_EPS_W)])
    h, n = _grid(None, amps, w02)
    bwd = integrate_half_swings(amps, -1, w02s, law, h, n, hold=np.ones(3, bool),
                                until_turn=True)
    tau, phi = bwd.tau_turn, bwd.phi_turn
    return float(tau[0]), float(phi[0]), float(tau[1]), float(tau[2])


def _release_term(state: FitState):
    """The release the samples show (``state.release_seen``) against the model's: its cost
    ((t_seen - t_model) / sd)^2, the derivatives of the residual's model by the first window's
    (A, t0) over sd (2,) and by the globals (N_GLOBAL,: omega0^2), and the residual; None
    where there is none.

    The step of a_t at the release (r omega0^2 sin(phi0), eq. 3) falls between two samples:
    moved across one, it changes the cost by the step squared over the noise, but the normal
    equations see none of it (the model is flat in the release time between samples). Where
    the scale of the amplitudes slides along its weak direction, the fit then stays with a
    release samples off (two, at 50 deg under air drag: 1.2 % on every amplitude). Its time as
    a measurement of its own, known to a sample interval, gives the fit that slope."""
    seen = state.release_seen
    swing = None if seen is None else _first_release_swing(state)
    if swing is None or not all(math.isfinite(x) for x in swing):
        return None
    tau, phi, tau_a, tau_w = swing
    sd = seen[1]
    # t_model = t0 - tau(A, omega0^2)
    jl = np.array([-(tau_a - tau) / RELEASE_EPS_A, 1.0]) / sd
    jg = np.zeros(N_GLOBAL)
    jg[0] = -(tau_w - tau) / (RELEASE_EPS_W * state.w02) / sd
    r = (seen[0] - (float(state.windows.t0[0]) - tau)) / sd
    return r * r, jl, jg, r


def _with_release(state: FitState, U, C, gl, V, gg):
    """The normal equations with the release term (:func:`_release_term`) added: copies
    where it adds, the arrays themselves where there is none. The globals may go on past
    N_GLOBAL (the damping law's in :func:`uncertainty.joint_system`): the release's time
    is taken as not moving with those."""
    rel = _release_term(state)
    if rel is None:
        return U, C, gl, V, gg
    _, jl, jg_own, r = rel
    jg = np.zeros(C.shape[-1])
    jg[:N_GLOBAL] = jg_own
    U, C, gl = U.copy(), C.copy(), gl.copy()
    U[0] += np.outer(jl, jl)
    C[0] += np.outer(jl, jg)
    gl[0] += jl * r
    return U, C, gl, V + np.outer(jg, jg), gg + jg * r


def _cost_of(state: FitState, accumulated: tuple) -> float:
    """The whole cost at ``state``: the windows' (from its accumulation), rests', prior's
    and the release's (:func:`_release_term`)."""
    rel = _release_term(state)
    return (accumulated[0] + _rest_terms(state)[0]
            + _prior(state, state.global_vector())[2] + (rel[0] if rel is not None else 0.0))


def _apply_step(state: FitState, dA, dt0, dG, drest) -> FitState:
    win = state.windows
    new_win = Windows(win.t0 + dt0, win.amp + dA, win.start, win.stop, win.hold_back)
    theta = state.global_vector() + dG
    sensor = SensorModel.from_vector(theta[1:], state.sensor.t_mid, state.sensor.t_half)
    rests = [RestBlock(rb.t, rb.y_t, rb.y_n, rb.count, rb.angle + da)
             for rb, da in zip(state.rests, drest)]
    return replace(state, windows=new_win, w02=float(theta[0]), sensor=sensor,
                   radius=float(theta[-1]), rests=rests)


def _inv(a: np.ndarray) -> np.ndarray:
    """The inverse of a matrix (or a stack of them); the pseudo-inverse where one is singular
    (a direction the data do not hold at all: no crash, but no variance for it either, so the
    standard errors there understate)."""
    try:
        return np.linalg.inv(a)
    except np.linalg.LinAlgError:
        return np.linalg.pinv(a)


def predicted_gain(U, C, V, gl, gg, rest, dL, dG, drest) -> float:
    """How much a step (dL per window, dG, drest per rest) lowers the cost by the normal
    equations' quadratic model: 2 dx.b - dx.A.dx, with A the blocks U, C, V (the priors' and
    rests' in V, gg) and b their right-hand sides."""
    lin = float((gl * dL).sum() + gg @ dG)
    quad = float(np.einsum("ki,kij,kj->", dL, U, dL) + 2.0 * np.einsum("ki,kia,a->", dL, C, dG)
                 + dG @ V @ dG)
    for (u, c, gr, v, g2), d in zip(rest, drest):
        lin += gr * d
        quad += u * d * d + 2.0 * d * (c @ dG)
    return 2.0 * lin - quad


#: A window's step in one iteration moves its turning time by at most this share of the
#: small-amplitude period (:func:`_bounded_steps`).
STEP_TIME_SHARE = 0.125


def _bounded_steps(dL: np.ndarray, w02: float) -> np.ndarray:
    """The windows' steps (dA, dt0) (K, 2), each shortened along itself to move its turning
    time by at most :data:`STEP_TIME_SHARE` of the period; the same array where none would
    move further. A window over noise alone (a tail the coarse pass misplaced, the sensor
    model not fitted yet) has a cost nearly flat in its (A, t0), and its Gauss-Newton step
    threw it a hundred seconds and 40 deg away, past its neighbours, where no later step
    brought it back (bench_sweep --seed 1 #160: the chain trimmed at 24 s of 130). Its
    amplitude is not held so: bounded to half of itself a step, the first fits of a chain
    the coarse pass had placed too large could not bring it down (#82, 3 deg)."""
    max_t = STEP_TIME_SHARE * 2.0 * math.pi / math.sqrt(w02)
    over = np.abs(dL[:, 1]) / max_t
    far = over > 1.0
    if not far.any():
        return dL
    out = dL.copy()
    out[far] /= over[far, None]
    return out


def fit(state: FitState, samples: Samples, max_iter: int = 30, fit_sensor: bool = True,
        fit_w02: bool = True, tol: float = 1e-7, chi2_tol: float = 0.0,
        progress: Progress | None = None) -> tuple[FitState, FitReport]:
    """Levenberg-Marquardt over the windows' A_k, t_k and the globals.

    Parameters
    ----------
    fit_sensor, fit_w02 : bool
        Whether the sensor model and omega0^2 are estimated (else held where they are). The
        radius is estimated with the sensor model when ``state.radius_prior`` is set.
    tol, chi2_tol : float
        The fit has converged when a step lowers the cost (a chi-square: residuals over
        their noise) by less than ``tol`` of it or by less than ``chi2_tol``. A step that
        gains 0.05 moves the parameters by about a tenth of their standard errors, enough
        for a fit that only places the windows; the last fits go on to ``tol`` (the
        amplitudes' scale moves along the fit's weakest direction, where the cost barely
        changes). It stops unconverged where every trial of a step raised the cost
        (:attr:`FitReport.refused`) or its budget of accumulations is spent.
    progress : callable, optional
        ``progress(iteration, max_iter)`` after each iteration (and ``(1, 1)`` at the end).
    """
    lam = LAM0
    drop = math.inf
    free = np.ones(N_GLOBAL, bool)
    free[0] = fit_w02
    free[1:] = fit_sensor
    free[BEND] = fit_sensor and state.bend
    free[-1] = fit_sensor and state.radius_prior is not None
    # every accumulation brings its normal equations: an accepted trial's serve the next step
    acc = _accumulate(state, samples)
    cost = _cost_of(state, acc)
    converged = refused = False
    it = 0
    # bounded work: at most EVALS_PER_ITER accumulations per iteration on average (a step
    # refused raises the damping and costs one more); past that the fit stops, unconverged
    budget = EVALS_PER_ITER * max_iter
    held = np.flatnonzero(state.windows.hold_back)      # the windows of the release
    for it in range(1, max_iter + 1):
        if budget <= 0:
            break
        c0, U, C, gl, V, gg, _, wcost = acc
        U, C, gl, V, gg = _with_release(state, U, C, gl, V, gg)
        c_rest, rest = _rest_terms(state)
        theta = state.global_vector()
        P, pull, c_prior = _prior(state, theta)
        V = V + np.diag(P)
        gg = gg + pull
        for (u, c, gr, v, g2) in rest:
            V = V + v
            gg = gg + g2
        improved = stop = False
        for trial_no in range(8):
            Ud = U + lam * np.einsum("kii->ki", U)[..., None] * np.eye(2) + 1e-12 * np.eye(2)
            Ui = _inv(Ud)
            S = V + lam * np.diag(np.diag(V)) - np.einsum("kia,kij,kjb->ab", C, Ui, C)
            rhs = gg - np.einsum("kia,kij,kj->a", C, Ui, gl)
            for (u, c, gr, v, g2) in rest:
                ud = u * (1 + lam) + 1e-12
                S = S - np.outer(c, c) / ud
                rhs = rhs - c * gr / ud
            dG = np.zeros(N_GLOBAL)
            if free.any():
                Sf = S[np.ix_(free, free)]
                if not np.isfinite(Sf).all():
                    # the error lstsq raises on NaN there (a state thrown off the data),
                    # without LAPACK's message on stderr (and on inf, where it may not return)
                    raise np.linalg.LinAlgError("the fit's normal equations are not finite")
                dG[free] = np.linalg.lstsq(Sf + 1e-12 * np.diag(np.diag(Sf)), rhs[free],
                                           rcond=None)[0]
            dL = np.einsum("kij,kj->ki", Ui, gl - np.einsum("kia,a->ki", C, dG))
            dL = _bounded_steps(dL, state.w02)
            drest = [(gr - c @ dG) / (u * (1 + lam) + 1e-12) for (u, c, gr, v, g2) in rest]
            if trial_no == 0 and predicted_gain(U, C, V, gl, gg, rest, dL, dG, drest) \
                    < max(chi2_tol, tol * cost):
                # the step would gain less than the fit stops at (the normal equations'
                # quadratic model of the cost, exact to the step's square near a solution):
                # converged without its trial and its normal equations
                stop = True
                break
            trial = _apply_step(state, dL[:, 0], dL[:, 1], dG, drest)
            if trial.w02 <= 0:
                lam *= 10
                continue
            # the trial's cost alone (about half the trials are refused); its normal
            # equations once it is taken: the same numbers as in one accumulation
            model = KeptSwings()
            with np.errstate(invalid="ignore", over="ignore"):
                # a trial far off (a swing thrown over the top) costs NaN: refused below
                acc_new = _accumulate(trial, samples, want_jac=False, jac_grid=True,
                                      keep=model)
            # each trial step is a pass over every window: a long fit moves on with them
            report(progress, it - 1 + 0.8 * (1.0 - 0.5 ** (trial_no + 1)), max_iter)
            budget -= 1
            # a window whose model jumps where the step takes it keeps its place: under dry
            # friction any window; else, where the step is refused otherwise and the damping
            # has risen RESCUE_AFTER times, the release's time (its step of a_t crossed a
            # sample), its amplitude moving on with the gains (held back, the rest it holds
            # dragged the gains and all the amplitudes 1.5 %)
            c_new = _cost_of(trial, acc_new)
            dry = strong_dry(state.law, state.w02)
            if dry or (len(held) and trial_no >= RESCUE_AFTER and not c_new < cost):
                among = None if dry else held
                better, k, kcost = _keep_better_windows(state, trial, samples, wcost,
                                                        acc_new[-1], among, times_only=not dry)
                if better is not trial:
                    # the windows are independent given the globals: the cost with those
                    # kept is the trial's less what they gain (the full accumulation, if the
                    # step is taken, integrates them all again)
                    wc = acc_new[-1].copy()
                    c0 = acc_new[0] - float(wc[k].sum()) + float(kcost.sum())
                    wc[k] = kcost
                    trial, model, acc_new = better, None, (c0, *acc_new[1:-1], wc)
                    c_new = _cost_of(trial, acc_new)
            if c_new < cost:
                rel = (cost - c_new) / max(cost, 1e-300)
                drop = cost - c_new
                with np.errstate(invalid="ignore", over="ignore"):
                    acc_new = _accumulate(trial, samples, model=model)
                state, cost, acc = trial, c_new, acc_new
                lam = max(lam / LAM_DOWN, 1e-9)
                improved = True
                break
            lam *= 5.0
        if stop or not improved or rel < tol or drop < chi2_tol:
            # stopped; converged unless every trial of the step was refused: the cost rose
            # however far the damping went, which shows no minimum (a few windows thrown
            # across their neighbours' side by every trial can block all the others' step)
            refused = not (stop or improved)
            converged = not refused
            break
        report(progress, it, max_iter)
    # uncertainties at the solution (no damping)
    c0, U, C, gl, V, gg, rms, _ = acc
    U, C, gl, V, gg = _with_release(state, U, C, gl, V, gg)
    _, rest = _rest_terms(state)
    P, _, _ = _prior(state, state.global_vector())
    V = V + np.diag(P)
    for (u, c, gr, v, g2) in rest:
        V = V + v
    Ui = _inv(U + 1e-12 * np.eye(2))
    S = V - np.einsum("kia,kij,kjb->ab", C, Ui, C)
    for (u, c, gr, v, g2) in rest:
        S = S - np.outer(c, c) / (u + 1e-12)
    cov_g = np.zeros((N_GLOBAL, N_GLOBAL))
    if free.any():
        cov_g[np.ix_(free, free)] = _inv(S[np.ix_(free, free)])
    # local covariance including the globals' uncertainty
    UiC = np.einsum("kij,kjb->kib", Ui, C)
    cov_l = Ui + np.einsum("kia,ab,kjb->kij", UiC, cov_g, UiC)
    se_local = np.sqrt(np.clip(np.einsum("kii->ki", cov_l), 0, None))
    se_global = np.sqrt(np.clip(np.diag(cov_g), 0, None))
    report(progress, 1.0)
    return state, FitReport(it, cost, converged, se_local, se_global, state.sigma.copy(), rms,
                            refused=refused)


def residual_scales(state: FitState, samples: Samples) -> tuple[np.ndarray, ...]:
    """Per window and channel, the residuals' (each bin's times the root of its count, z)
    sum of squares, sum of the products of neighbours (z_i z_i+1 within the window) and the
    number of bins: noise, independent from bin to bin, adds to the first only; the model's
    error, smooth over many bins, to both (see :func:`chain.residual_sigma`)."""
    win = state.windows
    K = len(win)
    s0, s1, n = np.zeros((K, 2)), np.zeros((K, 2)), np.zeros((K, 1))
    eps_a, eps_w = 1e-6, 1e-7 * state.w02
    for lo, hi, sel, variants, swings in _blocks(state, False, eps_a, eps_w, jac_grid=True):
        idx, mask = _chunk_arrays(samples, win, sel)
        rows = np.broadcast_to((sel - lo)[:, None], idx.shape)
        preds, _ = _predict(state, samples, idx, rows, win.t0[lo:hi], variants,
                            win.hold_back[lo:hi], state.sensor, swings, full=False)
        y_t, y_n = preds[0][:2]
        z = np.stack([samples.y_t[idx] - y_t, samples.y_n[idx] - y_n], axis=-1) \
            * np.sqrt(samples.count[idx])[..., None]
        z = np.where(mask[..., None] & np.isfinite(z), z, 0.0)
        s0[sel] = (z * z).sum(axis=1)
        s1[sel] = (z[:, 1:] * z[:, :-1]).sum(axis=1)
        n[sel, 0] = mask.sum(axis=1)
    return s0, s1, n


def jacobian_blocks(state: FitState, samples: Samples, laws: list[DampingLaw] = (),
                    steps: np.ndarray = ()):
    """The residuals and Jacobians of the fit at ``state``, block by block of windows, as
    :func:`_accumulate` forms them (its normal equations come from the same products), and
    the readings' derivatives by the damping law: forward differences to each of ``laws``
    over its ``steps``. Yields (windows, weights (k, m, 2), residuals (k, m, 2), J_local
    (k, m, 2, 2), J_global (k, m, 2, N_GLOBAL), J_law (k, m, 2, len(laws)))."""
    win = state.windows
    wt_c = 1.0 / state.sigma ** 2
    eps_a, eps_w = 1e-6, 1e-7 * state.w02
    shifted = [replace(state, law=law) for law in laws]
    group, shifted_swings = None, []
    for lo, hi, sel, variants, swings in _blocks(state, True, eps_a, eps_w):
        idx, mask = _chunk_arrays(samples, win, sel)
        rows = np.broadcast_to((sel - lo)[:, None], idx.shape)
        t0, hold = win.t0[lo:hi], win.hold_back[lo:hi]
        preds, _ = _predict(state, samples, idx, rows, t0, variants, hold, state.sensor, swings)
        y_t, y_n = preds[0][:2]
        r = np.stack([samples.y_t[idx] - y_t, samples.y_n[idx] - y_n], axis=-1)
        w = (mask * samples.count[idx])[..., None] * wt_c
        Jl, Jg = _jacobians(state, samples.t[idx], preds, eps_a, eps_w)
        JL = np.zeros(idx.shape + (2, len(shifted)))
        if group != lo:
            # the half swings of the group under each shifted law, once for all its blocks
            # (as _blocks integrates the group's own)
            group = lo
            shifted_swings = [integrate_variants(st, variants[:1], hold) for st in shifted]
        for j, (st, h, sw) in enumerate(zip(shifted, steps, shifted_swings)):
            y = _predict(st, samples, idx, rows, t0, variants[:1], hold, st.sensor, sw,
                         full=False)[0][0]
            JL[..., 0, j], JL[..., 1, j] = (y[0] - y_t) / h, (y[1] - y_n) / h
        bad = ~np.isfinite(r).all(axis=-1)
        w = np.where(bad[..., None], 0.0, w)
        yield (sel, w, np.where(np.isfinite(r), r, 0.0),
               *(np.where(np.isfinite(J), J, 0.0) for J in (Jl, Jg, JL)))
