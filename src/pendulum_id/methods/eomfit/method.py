"""The equation-of-motion method as a :class:`~pendulum_id.methods.base.Method`: one paper-method
pass (the coarse pass) over the stream, then the joint fit and the result.

While the samples stream, provisional identifications (the same fit over the recent samples,
:class:`Provisional`) parameterise an extended Kalman filter of the angle
(:class:`~pendulum_id.methods.eomfit.track.AngleTracker`), which gives the running course."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import partial
from typing import Any

import numpy as np

from pendulum_id.core import physics
from pendulum_id.core.config import AnalysisConfig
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
from pendulum_id.methods.eomfit import background
from pendulum_id.methods.eomfit.chain import (
    SENSOR_IMPLAUSIBLE,
    FitStart,
    coarse_decay,
    coarse_omega0,
    contradicts,
    data_end,
    data_radius,
    fit_from,
    fit_recording,
    hidden_release,
    long_gaps,
    mount_turn,
    over_hidden_release,
    predict_next,
    propagate,
    radius_from_extremes,
    sensor_off,
    significant,
    start_fit,
    weighed_prior,
    within_data,
)
from pendulum_id.methods.eomfit.coarse import (
    SwingTuning,
    coarse_config,
    periods_agree,
    release_is_a_turn,
    swing_tuning,
    swing_tuning_blocks,
    tangential_turns,
    without_rest,
)
from pendulum_id.methods.eomfit.damping import delta_at, fit_damping
from pendulum_id.methods.eomfit.estimate import angle_course_at, noise_ratio
from pendulum_id.methods.eomfit.fit import (
    GLOBALS,
    FitState,
    SensorModel,
    Windows,
    one_blas_thread,
    release_of,
)
from pendulum_id.methods.eomfit.motion import DampingLaw, period_at_amplitude
from pendulum_id.methods.eomfit.runs import later_runs
from pendulum_id.methods.eomfit.smooth import smooth_turns
from pendulum_id.methods.eomfit.stop import (
    REST_AFTER_STOP,
    REST_MIN_SAMPLES,
    find_stop,
    refit_after_stop,
)
from pendulum_id.methods.eomfit.track import AngleTracker, TrackerParameters
from pendulum_id.methods.eomfit.uncertainty import refine_law, set_joint_errors, with_bend
from pendulum_id.methods.eomfit.vibration import without_vibration
from pendulum_id.methods.paper.clean import clipped_readings
from pendulum_id.methods.paper.stream import PaperMethod

__all__ = ["EomFitMethod", "Provisional", "coarse_config", "fit_result",
           "provisional_identification"]

#: The share of :func:`fit_result`'s work the fit takes (the rest: the refit after a stop).
FIT_SHARE = 0.92
#: The share of the fit's work before the damping law is refined by the windows
#: (:func:`uncertainty.refine_law`).
REFINE_FROM = 0.9


def _mean_se(values: np.ndarray, grads: list[tuple[np.ndarray, np.ndarray]],
             variance: Callable[[np.ndarray], float],
             n_turns: int) -> tuple[float | None, float | None]:
    """Mean of per-period values and its standard error by linear propagation.

    ``grads`` gives, per value, the turning points it depends on and the derivatives;
    ``variance(g)`` is the variance of sum_j g[j] x_j over the ``n_turns`` turning points.
    """
    if not len(values):
        return None, None
    n = len(values)
    g = np.zeros(n_turns)
    for (ix, d) in grads:
        np.add.at(g, ix, d / n)
    return float(np.mean(values)), float(math.sqrt(variance(g)))


#: A provisional span starts with the stream where its first sample is within this many
#: sample intervals of the stream's first (the cleaning may drop a few).
FROM_START_SAMPLES = 5
#: Turning points of the coarse pass after the release before the first provisional
#: identification (about three periods).
FIRST_IDENTIFICATION = 6
#: Coarse turning points after the release (a period) from which the filter runs with the
#: coarse pass's parameters (:func:`coarse_parameters`) until the first identification, and
#: the process noise it then has (relative to omega0^2; more lets the filter slip to the
#: time-reversed swing, which the measurement equations tell from the true one by the
#: damping only).
COARSE_TRACK = 3
COARSE_PROCESS_NOISE = 5e-4
#: Later ones each time the coarse turning points double, at most this many apart.
REIDENTIFY_EVERY = 48
#: A provisional identification fits the cleaned samples of the last SPAN_S seconds.
SPAN_S = 60.0
#: A stream followed (not a batch run) keeps the newest COARSE_EVENTS_KEPT to twice as
#: many of the coarse pass's turning points, and its periods, bottom passages and
#: predictions since (a paper's pendulum makes 5700 of each an hour, 5 MB); the fit at the
#: end runs the coarse pass again over the samples.
COARSE_EVENTS_KEPT = 1000
#: The cleaned samples of the last HELD_S seconds are kept in memory for the provisional
#: identifications (and a fit that takes up to two spans to land); the older ones wait on
#: disk for the fit at the end, so a stream followed for hours holds minutes.
HELD_S = 3.0 * SPAN_S
#: :attr:`EomFitMethod.provisionals` holds the first provisional fit taken and the newest
#: PROVISIONALS_KEPT to 2 PROVISIONALS_KEPT (a session of hours takes hundreds).
PROVISIONALS_KEPT = 20
#: A provisional fit over less than SPAN_S that lands after STALE_RATIO times as many
#: seconds of new samples as it saw is not taken; one over the longer span starts at once.
STALE_RATIO = 2.0
#: The amplitude history (:class:`AmplitudeHistory`) keeps the newest this many turning
#: points; it gives the provisional fits their damping law once it reaches
#: HISTORY_PERIODS periods before their span.
HISTORY_TURNS = 2000
HISTORY_PERIODS = 10.0
#: ... and if each of its law's coefficients is this many standard errors from zero: a
#: history of a decay too slight tells a law that, held, bends the sensor's gains by tens of
#: percent (a crane's first 40 s at 12 deg, bench_live-like 30-minute run).
HISTORY_LAW_SIGNIFICANCE = 5.0
#: Amplitudes (rad) at which status() takes the law's delta, interpolated between them.
DELTA_GRID = np.radians([0.2, 0.5, 1.0, 2.0, 3.0, 5.0, 7.0, 10.0, 15.0, 20.0, 30.0, 40.0, 50.0,
                         60.0, 75.0, 90.0])
#: The filter's last outputs kept for the rows of the next block (a decimated row's run of
#: samples may begin in the block before).
KEEP_OUT = 256
#: A provisional identification whose radius is this far (relative) from the one before is
#: not taken.
RADIUS_JUMP = 0.02
#: The tracker stops (the coarse rows again, until the next identification) at a gap in the
#: samples longer than this many small-swing periods: the phase is lost.
LOST_GAP_PERIODS = 2.0
#: The filter's angle may exceed the largest the coarse pass saw by this much (rad); beyond,
#: it went astray (over the top, on parameters not yet identified) and is dropped.
ANGLE_MARGIN = math.radians(10.0)
#: A running row settles (:meth:`EomFitMethod.settled_rows`) once it is this many periods
#: old and was made on an identification, or given again from one (the rows before the first
#: identification, about three periods, are the coarse pass's, degrees off at large swings)...
SETTLE_PERIODS = 1.0
#: ... or, where no identification comes, once it is this old (s), as it was written.
SETTLE_WAIT_S = SPAN_S
#: Rows settle in batches, the first of a batch this much later (s) than it is due: a stream
#: in 40 ms frames looks at its rows every few frames, not at every one.
SETTLE_BATCH_S = 0.2


@dataclass
class Provisional:
    """A provisional identification over the recent samples: the fitted state (the
    tracker's parameters), where the tracker may start (a turning point the fit measured:
    time and angle), the samples' span, and the CPU time it took (s). The fit's bins are not
    kept: a session of hours makes hundreds of these."""

    state: FitState
    t_start: float
    phi_start: float
    span: tuple[float, float]
    cpu_s: float
    #: (k, 3): the turning points the fit measured, in order: time (s), angle (rad) and its
    #: standard error (rad); the session's amplitude history (:class:`AmplitudeHistory`)
    turns: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    #: the damping law was the history's (given to the fit), not the fit's own
    law_from_history: bool = False


class AmplitudeHistory:
    """The amplitudes the provisional fits of a session measured, one after the other (the
    newest :data:`HISTORY_TURNS`): the damping law from all of them
    (:func:`~pendulum_id.methods.eomfit.damping.fit_damping`). A fit over the last
    :data:`SPAN_S` s sees a narrow band of amplitudes, where viscous damping and dry
    friction decay alike; extrapolated over the next minutes they part (a crane at 4 deg:
    the wrong one takes the running angle 6 % low)."""

    def __init__(self) -> None:
        self.t = np.empty(0)
        self.amp = np.empty(0)
        self.se = np.empty(0)
        self.joined = np.empty(0, bool)     # a half swing from the one before

    def add(self, turns: np.ndarray, period: float) -> None:
        """Append the ``turns`` (see :attr:`Provisional.turns`) after the last one held;
        a half swing is counted where two follow each other within 0.75 ``period``."""
        if len(self.t):
            turns = turns[turns[:, 0] > self.t[-1] + 0.1 * period]
        if not len(turns):
            return
        t = np.concatenate([self.t, turns[:, 0]])
        gap = np.diff(t, prepend=-np.inf)
        joined = (gap < 0.75 * period) & (gap > 0.25 * period)
        sides = np.concatenate([self.amp, turns[:, 1]])
        joined[1:] &= np.sign(sides[1:]) != np.sign(sides[:-1])
        keep = slice(max(0, len(t) - HISTORY_TURNS), None)
        self.t, self.amp = t[keep], sides[keep]
        self.se = np.concatenate([self.se, turns[:, 2]])[keep]
        self.joined = joined[keep]
        self.joined[0] = False

    def covers(self, t_from: float, periods: float, period: float) -> bool:
        """Whether the history reaches back ``periods`` periods before ``t_from``."""
        return len(self.t) > 0 and self.t[0] < t_from - periods * period

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Amplitudes, their standard errors and which are measured, as
        :func:`~pendulum_id.methods.eomfit.damping.fit_damping` takes them (a break in the
        history is an unmeasured amplitude between two measured ones)."""
        breaks = np.flatnonzero(~self.joined[1:]) + 1
        return (np.insert(self.amp, breaks, 0.0), np.insert(self.se, breaks, 1.0),
                np.insert(np.ones(len(self.t), bool), breaks, False))


def provisional_identification(t: np.ndarray, a_t: np.ndarray, a_n: np.ndarray,
                               coarse: Result, config: AnalysisConfig,
                               history: tuple[np.ndarray, np.ndarray, np.ndarray, float]
                               | None = None,
                               sensor: SensorModel | None = None,
                               find_rest: bool = False) -> Provisional:
    """The improved method's fit (:func:`~pendulum_id.methods.eomfit.chain.fit_recording`)
    over the samples ``t, a_t, a_n`` with the coarse pass's result so far, restricted to
    their span (its turning points, periods and bottom passages there; its release if it is
    in the span). ``history``: the session's amplitudes before (:meth:`AmplitudeHistory.arrays`
    and omega0^2): the damping law is the one they give, where they give one.
    ``sensor``: the sensor model to start from (:func:`sensor_seed_from` a fit before).
    ``find_rest``: the samples start with the recording, and a rest there that the coarse
    pass did not see may be the release's (:func:`~pendulum_id.methods.eomfit.chain.start_fit`).

    Raises
    ------
    NoSwingError
        Where the samples give no fit.
    """
    c0 = time.process_time()
    t_lo = float(t[0])
    snap = coarse_since(coarse, t_lo)
    law = None
    if history is not None:
        amp, se, use, w02 = history
        fitted = fit_damping(amp, w02, se, use)
        if fitted.terms and all(getattr(fitted.law, term) > HISTORY_LAW_SIGNIFICANCE
                                * fitted.se.get(term, math.inf) for term in fitted.terms):
            law = fitted.law        # else the history tells no law (a decay too slight yet)
    with one_blas_thread():
        F = fit_recording(t, a_t, a_n, config.sample_rate, config.radius, snap, config.g,
                          law=law, sensor=sensor, find_rest=find_rest)
    win = F.state.windows
    ok = np.flatnonzero(significant(F.state, F.report)
                        & within_data(F.state, F.t_first, F.t_last, F.samples))
    if not len(ok):
        raise NoSwingError("no turning point measured in the provisional fit")
    # the last window whose turning point has a period of samples after it (the last ones
    # have their swing cut by the end of the data), else the last measured
    period = 2.0 * math.pi / math.sqrt(F.state.w02)
    inner = ok[win.t0[ok] <= F.t_last - 0.5 * period]
    k = int(inner[-1] if len(inner) else ok[-1])
    turns = np.column_stack([win.t0[ok], win.amp[ok], F.report.se_local[ok, 0]])
    return Provisional(F.state, float(win.t0[k]), float(win.amp[k]), (t_lo, float(t[-1])),
                       time.process_time() - c0, turns, law is not None)


def sensor_seed_from(prov: Provisional, t_lo: float, t_hi: float) -> SensorModel:
    """The sensor model a fit of the samples from ``t_lo`` to ``t_hi`` starts from, after
    the provisional fit ``prov``: its gains and cross-talk, its offsets where the new span's
    middle is (its drift carried no further than its own span's end), no drift; ``t_mid`` and
    ``t_half`` of the new span."""
    s = prov.state.sensor
    t_mid = 0.5 * (t_lo + t_hi)
    x = min(max((t_mid - s.t_mid) / s.t_half, -1.0), 1.0)
    return SensorModel(s.m.copy(), s.b + s.d * x + s.c * physics.bend_basis(x), np.zeros(2),
                       t_mid, max(0.5 * (t_hi - t_lo), 1e-3))


def coarse_since(coarse: Result, t_lo: float) -> Result:
    """The coarse pass's result restricted to the times from ``t_lo`` on: its turning
    points, periods and bottom passages there, its release if it is there, no course (what a
    provisional identification of the samples from ``t_lo`` uses; restricting twice is
    restricting once)."""
    release = coarse.release if coarse.release is not None and coarse.release.t >= t_lo else None
    return replace(coarse, release=release, course=Course(),
                   turning_points=[tp for tp in coarse.turning_points if tp.t >= t_lo],
                   periods=[p for p in coarse.periods if p.t >= t_lo],
                   bottom_passages=[b for b in coarse.bottom_passages if b.t >= t_lo])


def coarse_parameters(coarse: Result, t: np.ndarray, a_t: np.ndarray, a_n: np.ndarray,
                      config: AnalysisConfig) -> TrackerParameters | None:
    """The filter's parameters from the coarse pass's result so far, before any fit: omega0
    from its periods, viscous damping from its amplitudes, the radius given (else from the
    extremes of a_n), an ideal sensor, the noise of the recent samples ``t, a_t, a_n`` (the
    spread of their second differences). None where they tell no period or radius."""
    try:
        omega0 = coarse_omega0(coarse)
    except NoSwingError:
        return None
    if not (math.isfinite(omega0) and omega0 > 0) or len(t) < 10:
        return None
    radius = config.radius if config.radius is not None else radius_from_extremes(
        t, a_n, coarse.turning_points, omega0, config.g)
    if radius is None:
        return None
    # white noise of sd s has second differences of sd s sqrt(6) (a slow swing: ~nothing)
    sd = [max(1.4826 * float(np.median(np.abs(np.diff(x, 2)))) / math.sqrt(6.0), 1e-3)
          for x in (a_t, a_n)]
    return TrackerParameters.ideal_sensor(omega0 ** 2, -coarse_decay(coarse.turning_points),
                                          radius, config.g, (sd[0], sd[1]))


def ghost_omega1(t_turn: float, amplitude: float, delta: float, omega1: float, t: float,
                 phi: float) -> float:
    """The omega1 that takes the damped cosine A exp(delta tau) cos(omega1 tau) from the
    turning point (``t_turn``, ``amplitude``) through (``t``, ``phi``), on the half swing
    after the turn: acos(phi / (A exp(delta tau))) / tau. ``omega1`` (the identified one)
    where the phase is below 0.05 rad or past pi, the angle outside the envelope, or the
    result more than 10 % from it."""
    tau = t - t_turn
    if tau <= 0.0 or not 0.05 <= omega1 * tau <= math.pi or amplitude == 0.0:
        return omega1
    x = phi / (amplitude * math.exp(delta * tau))
    if not -1.0 < x < 1.0:
        return omega1
    w = math.acos(x) / tau
    return w if abs(w / omega1 - 1.0) <= 0.1 else omega1


class EomFitMethod(Method):
    """The equation of motion fitted around every turning point, with a sensor model and a
    damping law shared by the whole recording (docs/design.md, the improved method).

    While the samples stream, one paper-method pass (the coarse pass, smoothed harder and with
    the side of a turning point told from a_t less its offset) finds the turning points and
    keeps the cleaned samples; :meth:`finish` fits the model to them. The running course:
    once the coarse pass has :data:`FIRST_IDENTIFICATION` turning points after the release, a
    provisional identification (the same fit over the last :data:`SPAN_S` s,
    :func:`provisional_identification`) parameterises an extended Kalman filter of the angle
    (:class:`~pendulum_id.methods.eomfit.track.AngleTracker`) that follows every cleaned
    sample; the rows :meth:`feed` returns (at the coarse pass's row times, one per decimated
    sample) are the filter's. Before the first identification, after a long gap and at rest
    they are the coarse pass's. The identification is made again each time the coarse
    turning points double (at most :data:`REIDENTIFY_EVERY` apart), and once they fit
    spans of :data:`SPAN_S` s, at most one a span: a short pendulum's identifications do
    not overlap more than a long one's, and a stream costs one fit a span (the paper's
    pendulum at 500 Hz, 20-sample frames: 74 -> 105 sensors a core). The filter keeps its
    state across them.

    Parameters
    ----------
    config : AnalysisConfig
        ``radius`` is optional: the fit estimates it (a given one that the data contradict
        is reported in a warning with the estimate).
    source : str
        A name for the data, copied into the result.

    Attributes
    ----------
    background : bool
        Make the provisional identifications in the worker process (default,
        :mod:`~pendulum_id.methods.eomfit.background`), so that :meth:`feed` does not wait
        the second one takes; False: at once in :meth:`feed` (the same rows whatever the
        timing: tests).
    tracking : bool
        Follow the stream with provisional identifications and the filter (default); False:
        the coarse pass's rows only (:meth:`run` sets it: a batch run needs no running course).
    provisionals : list of Provisional
        The provisional identifications applied: the first and the newest
        (:data:`PROVISIONALS_KEPT`); :attr:`provisionals_taken` counts them all.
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
        self.coarse.samples.memory_seconds = HELD_S
        self.coarse.keep_course = False     # feed returns its rows (finish keeps the last)
        self._t_first: float | None = None
        self._t_last: float | None = None
        self._result: Result | None = None
        self.background = True
        self.tracking = True
        self.provisionals: list[Provisional] = []
        self.provisionals_taken = 0
        self.history = AmplitudeHistory()
        self.failures: list[str] = []          # why provisional identifications failed
        self.tracker: AngleTracker | None = None
        self._job: background.Job | None = None
        self._next_at = FIRST_IDENTIFICATION   # coarse turning points due for the next
        self._blocks_seen = 0                  # cleaned blocks of the coarse pass tracked
        self._last_out: np.ndarray | None = None   # (4, n): the last t, phi, om, eps
        self._t_cleaned: float | None = None   # the last cleaned sample's time
        self._finishing = False
        self._last_row: tuple[float, float] | None = None     # t, phi of the newest row
        self._delta_table: tuple | None = None      # parameters, amplitudes, delta there
        self._turn_params: tuple[float, float, float] | None = None  # A, omega1, delta
        self._angle_seen = (0, 0.0)     # coarse turning points looked at, the largest angle
        self._tp_count = (0, 0, -math.inf)  # turning points looked at, before the release, its t
        self._tuned_on_all = False      # the coarse pass tuned to every sample it is fed
        self.tuning: SwingTuning | None = None      # the coarse pass's tuning, once made
        self._no_swing: NoSwingError | None = None  # the tuned pass's, where another was tried
        # the running rows not settled yet, in blocks: (rows, made on an identification: a
        # bool for the block, or one per row once given again)
        self._pending: list[tuple[np.ndarray, bool | np.ndarray]] = []
        self._settled: list[np.ndarray] = []     # settled since settled_rows() last gave
        self._due = -math.inf           # no pending row settles before this sample time

    def run(self, t: np.ndarray, a_t: np.ndarray, a_n: np.ndarray,
            progress: Progress | None = None) -> Result:
        """Batch use (see :meth:`Method.run`): the fit at the end only, no running course.

        The coarse pass is tuned to the recording before it starts (:func:`swing_tuning` of
        the raw samples), so :meth:`finish` rarely needs to run it again."""
        if self._t_first is None:
            self._batch_coarse(self._tuned_config(t, a_t, a_n), len(t))
        self.tracking = False
        return super().run(t, a_t, a_n, progress=progress)

    def run_blocks(self, blocks: Callable[[], Iterable[tuple[np.ndarray, np.ndarray,
                                                             np.ndarray]]],
                   rows: int, progress: Progress | None = None) -> Result:
        """Batch use over blocks (see :meth:`Method.run_blocks`): :meth:`run`'s result, the
        coarse pass tuned from two reads of the blocks (:func:`swing_tuning_blocks`)."""
        if self._t_first is None:
            self.tuning = swing_tuning_blocks(blocks, self.config.sample_rate)
            self._batch_coarse(coarse_config(self.config, self.tuning), rows)
        self.tracking = False
        return super().run_blocks(blocks, rows, progress=progress)

    def _batch_coarse(self, tuned: AnalysisConfig, rows: int) -> None:
        """The coarse pass of a batch run: with the ``tuned`` settings, keeping no course (the
        fit makes it), room reserved for the ``rows`` samples."""
        if tuned != self.coarse.config:
            self.coarse = PaperMethod(tuned, source=self.source, meta=self.meta,
                                      keep_samples=True)
        self.coarse.keep_course = False
        self.coarse.reserve(rows)
        self._tuned_on_all = True

    def feed(self, t: np.ndarray, a_t: np.ndarray, a_n: np.ndarray) -> Course:
        """Process one block: the running course rows (the filter's once identified, else
        the coarse pass's; provisional: :meth:`finish` gives the fit's course)."""
        if len(t):
            if self._t_first is None:
                self._t_first = float(t[0])
            self._t_last = float(t[-1])
        rows = self.coarse.feed(t, a_t, a_n)
        if self.tracking and len(self.coarse.identifier.turning_points) > 2 * COARSE_EVENTS_KEPT:
            self.coarse.forget_events(COARSE_EVENTS_KEPT)
        return self._running(rows)

    def _running(self, coarse_rows: Course) -> Course:
        """The rows of the block from the coarse pass's ``coarse_rows`` and its new cleaned
        samples (through the filter where there is one), added to :attr:`course`."""
        blocks = self.coarse.cleaned_blocks(self._blocks_seen)
        self._blocks_seen += len(blocks)
        if not self.tracking:           # a batch run: the course is the fit's, at the end
            return coarse_rows
        t_before = self._t_cleaned
        for b in blocks:
            if len(b[0]):
                self._t_cleaned = float(b[0][-1])
        self._apply_identification(t_before)
        rows = np.array(coarse_rows.rows, dtype=float).reshape(-1, 5)
        if self.tracker is not None and blocks:
            self._track(blocks, rows)
        if len(rows):       # (rows given again are copies: _restate stacks them anew)
            if not self._pending:
                self._due = -math.inf
            self._pending.append((rows, self.tracker is not None and bool(self.provisionals)))
        self._schedule()
        self._settle()
        out = Course.from_rows(rows)
        self.course.extend(out)
        return out

    # -- the settled course: each running row again once it is a period old ---------------
    def settled_rows(self) -> Course | None:
        """The rows of the course that settled since the last call, in order (None in a
        batch run, which has no running course).

        A running row (:meth:`feed`) settles once it is :data:`SETTLE_PERIODS` periods old
        and was made on a provisional identification (in batches, :data:`SETTLE_BATCH_S`).
        An identification that lands gives the rows not settled yet again: those in its span
        up to its last measured turning point from the fit's own course (the batch course of
        those samples), and the first one those after from a filter started at that turning
        point. Rows at rest or stopped settle at once; rows no identification came for, after
        :data:`SETTLE_WAIT_S` s as they were written. After :meth:`finish`, the rest from the
        final fit's course.
        """
        if not self.tracking:
            return None
        if self._finishing and self._result is None:    # the fit at the end failed
            self._settled += [rows for rows, _ in self._pending]
            self._pending = []
        if not self._settled:
            return Course()
        rows = self._settled[0] if len(self._settled) == 1 else np.vstack(self._settled)
        self._settled = []
        return Course.from_rows(rows)

    def _settle(self) -> None:
        """Move the pending rows that are due (see :meth:`settled_rows`) to the settled ones,
        in order (up to the first that is not)."""
        if self._t_cleaned is None or self._t_cleaned < self._due:
            return                          # (most blocks: the first row is not due yet)
        period = (2.0 * math.pi / math.sqrt(self.provisionals[-1].state.w02)
                  if self.provisionals else math.inf)
        wait = SETTLE_PERIODS * period
        t_ok, t_any = self._t_cleaned - wait, self._t_cleaned - SETTLE_WAIT_S
        while self._pending:
            rows, ok = self._pending[0]
            if ok is True and rows[-1, 0] <= t_ok:     # the whole block (most)
                self._settled.append(rows)
                self._pending.pop(0)
                continue
            t, mode = rows[:, 0], rows[:, 4]
            due = (mode == REST) | (mode == STOPPED) | (ok & (t <= t_ok)) | (t <= t_any)
            n = len(t) if due.all() else int(np.argmin(due))
            if n:
                self._settled.append(rows[:n])
            if n == len(t):
                self._pending.pop(0)
                continue
            # the first row not due, and when it is
            rows, ok = rows[n:], ok[n:] if np.ndim(ok) else ok
            self._pending[0] = (rows, ok)
            first_ok = bool(ok[0]) if np.ndim(ok) else ok
            self._due = float(rows[0, 0]) + SETTLE_BATCH_S + (
                min(wait, SETTLE_WAIT_S) if first_ok else SETTLE_WAIT_S)
            return
        self._due = -math.inf

    def _restate(self, prov: Provisional, out: np.ndarray | None) -> None:
        """The pending swinging rows again from the identification ``prov``: those in its span
        up to its last measured turning point from the fit's course, those after it from
        ``out`` (t, phi, phi', phi'' of a filter started there on its parameters), if given;
        these are made on an identification from then on."""
        if not self._pending:
            return
        rows = np.vstack([r for r, _ in self._pending])
        ok = np.concatenate([np.broadcast_to(k, len(r)) for r, k in self._pending])
        t = rows[:, 0]
        swing = (rows[:, 4] != REST) & (rows[:, 4] != STOPPED)
        inside = swing & (t >= prov.span[0]) & (t <= prov.t_start)
        if inside.any():
            rel = self.coarse.release
            held = rel is not None and rel.t >= prov.span[0]
            at = angle_course_at(prov.state, rel.t if held else None,
                                 rel.static_angle if held else None, None, None)
            rows[inside, 1], rows[inside, 2], rows[inside, 3] = at(t[inside])
            ok |= inside
        if out is not None and len(out[0]):
            after = swing & (t > prov.t_start) & (t <= out[0, -1])
            for c in (1, 2, 3):
                rows[after, c] = np.interp(t[after], out[0], out[c])
            ok |= after
        self._pending = [(rows, ok)]
        self._due = -math.inf               # looked at again by the next _settle

    def _settle_final(self, t: np.ndarray) -> None:
        """The pending rows from the final fit's course (``t``: the times of its rows, the
        cleaned samples), settled."""
        if not self._pending:
            return
        rows = np.vstack([r for r, _ in self._pending])
        self._pending = []
        n = len(t) - int(np.searchsorted(t, rows[0, 0])) + 1
        fin = self._result.course.tail(n)
        if len(fin):
            for c in (1, 2, 3):
                rows[:, c] = np.interp(rows[:, 0], fin[:, 0], fin[:, c])
            k = np.searchsorted(fin[:, 0], rows[:, 0], side="right") - 1
            rows[:, 4] = fin[np.clip(k, 0, len(fin) - 1), 4]
        self._settled.append(rows)

    def _track(self, blocks: list, rows: np.ndarray) -> None:
        """Filter the new cleaned ``blocks``; the filter's angle, rate and acceleration in
        ``rows`` (in place, interpolated to their times) but where the coarse pass holds the
        arm at rest."""
        tr = self.tracker
        t = np.concatenate([b[0] for b in blocks])
        if not len(t):
            return
        period = tr.params.period0
        if t[0] - tr.t > LOST_GAP_PERIODS * period:
            self._lose()                # the phase is lost: the coarse rows until refitted
            return
        a_t = np.concatenate([b[1] for b in blocks])
        a_n = np.concatenate([b[2] for b in blocks])
        out = np.vstack([t, *tr.update(t, a_t, a_n)])
        if np.max(np.abs(out[1])) > self._angle_limit():
            self._lose()                # the filter went astray (over the top): the coarse
            return                      # rows until the next identification
        if self._last_out is not None:  # the samples before: a row's run of decimated
            out = np.hstack([self._last_out, out])      # samples may begin there
        self._last_out = out[:, -KEEP_OUT:]
        t, phi, om, eps = out
        if not len(rows) or (not self.provisionals and not any(
                x.t > tr.start[0] + 0.25 * period for x in tr.turns[-1:])):
            return          # on the coarse parameters: the coarse rows until it settles
        swing = (rows[:, 4] != REST) & (rows[:, 4] != STOPPED) & (rows[:, 0] >= t[0])
        if not swing.any():
            return
        rt = rows[swing, 0]
        amp = abs(tr.turns[-1].angle) if tr.turns else abs(tr.start[1])
        rows[swing, 1] = np.interp(rt, t, phi)
        rows[swing, 2] = np.interp(rt, t, om)
        rows[swing, 3] = np.interp(rt, t, eps)
        rows[swing, 4] = MODE1 if amp >= math.radians(self.config.mode1_threshold_deg) \
            else MODE2
        k = int(np.flatnonzero(swing)[-1])
        self._last_row = (float(rows[k, 0]), float(rows[k, 1]))

    def _angle_limit(self) -> float:
        """The largest angle (rad) the filter may report: the largest the coarse pass saw
        (its turning points, the held arm) and ANGLE_MARGIN more."""
        ident = self.coarse.identifier
        tps = ident.turning_points
        n, largest = self._angle_seen        # n counts from the first (none let go)
        largest = max([largest, *(abs(tp.angle) for tp in tps[max(0, n - ident.dropped):])])
        self._angle_seen = (ident.dropped + len(tps), largest)      # the new ones only
        rel = self.coarse.release
        if rel is not None:
            largest = max(largest, abs(rel.static_angle))
        return min(largest + ANGLE_MARGIN, math.pi)

    def _lose(self) -> None:
        self.tracker = None
        self._last_out = None
        self._turn_params = None
        self._next_at = self._turning_points() + FIRST_IDENTIFICATION

    def _turning_points(self) -> int:
        """The coarse pass's turning points after the release (counted once: the list
        grows at its end only, and loses its oldest ones as :data:`COARSE_EVENTS_KEPT`
        says)."""
        ident = self.coarse.identifier
        tps, gone = ident.turning_points, ident.dropped
        rel = self.coarse.release
        rel_t = -math.inf if rel is None else rel.t
        seen, before, last_rel = self._tp_count      # seen counts from the first
        if rel_t != last_rel or gone + len(tps) < seen:
            seen, before = gone, 0
        before += sum(1 for tp in tps[max(0, seen - gone):] if tp.t <= rel_t)
        self._tp_count = (gone + len(tps), before, rel_t)
        return gone + len(tps) - before

    def _schedule(self) -> None:
        """Start a provisional identification when the coarse turning points reach the count
        due (and none is under way)."""
        if self._job is not None or self.coarse.stop is not None or self._result is not None \
                or self._finishing:
            return
        n = self._turning_points()
        if self.tracker is None and not self.provisionals and n >= COARSE_TRACK:
            self._coarse_track()
        if n < self._next_at:
            return
        if self.provisionals and self._t_cleaned is not None:
            seen = self.provisionals[-1].span
            if seen[1] - seen[0] >= SPAN_S - 1.0 and self._t_cleaned - seen[1] < SPAN_S:
                return                  # a span a fit: the last one saw the whole span
        self._next_at = min(2 * n, n + REIDENTIFY_EVERY)
        try:
            coarse = self.coarse.result()
        except NoSwingError:
            return
        t, a_t, a_n = self._recent(SPAN_S)
        if len(t) < 10:
            return
        history = seed = None
        if self.provisionals:
            last = self.provisionals[-1]
            period = 2.0 * math.pi / math.sqrt(last.state.w02)
            if self.history.covers(float(t[0]), HISTORY_PERIODS, period):
                history = (*self.history.arrays(), float(last.state.w02))
            seed = sensor_seed_from(last, float(t[0]), float(t[-1]))
        # the span from the stream's first sample on: a short hold there may be the rest
        from_start = self._t_first is not None \
            and float(t[0]) <= self._t_first + FROM_START_SAMPLES / self.config.sample_rate
        args = (t, a_t, a_n, coarse_since(coarse, float(t[0])), self.config, history, seed,
                from_start)
        if self.background:
            self._job = background.submit(provisional_identification, *args)
        else:
            self._job = background.run_here(provisional_identification, *args)
            self._apply_identification(self._t_cleaned)

    def _coarse_track(self) -> None:
        """Start the filter with the coarse pass's parameters (:func:`coarse_parameters`) at
        its last turning point, brought up to the samples so far."""
        try:
            coarse = self.coarse.result()
        except NoSwingError:
            return
        t, a_t, a_n = self._recent(SPAN_S)
        params = coarse_parameters(coarse, t, a_t, a_n, self.config)
        if params is None:
            return
        last = coarse.turning_points[-1]
        tracker = AngleTracker(params, last.t, last.angle, 0.0, sd_phi0=math.radians(2.0),
                               process_noise=COARSE_PROCESS_NOISE * params.w02)
        sel = t > last.t
        if sel.any():
            out = np.vstack([t[sel], *tracker.update(t[sel], a_t[sel], a_n[sel])])
            self._last_out = out[:, -KEEP_OUT:]
        self.tracker = tracker

    def _recent(self, seconds: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The cleaned samples of the last ``seconds`` (copies)."""
        blocks = self.coarse.cleaned_blocks()
        if not blocks:
            return np.empty(0), np.empty(0), np.empty(0)
        t_end = float(blocks[-1][0][-1]) if len(blocks[-1][0]) else -math.inf
        first = len(blocks)
        while first > 0 and (not len(blocks[first - 1][0])
                             or blocks[first - 1][0][-1] >= t_end - seconds):
            first -= 1
        t, a_t, a_n = (np.concatenate([b[i] for b in blocks[first:]]) for i in range(3))
        k = int(np.searchsorted(t, t_end - seconds))
        return t[k:], a_t[k:], a_n[k:]

    def _apply_identification(self, t_before: float | None) -> None:
        """A provisional identification that has finished: the filter takes its parameters
        (started at its turning point and brought up to the samples up to ``t_before``, the
        first time or after a long gap)."""
        job = self._job
        if job is None or not job.done():
            return
        self._job = None
        if job.error is not None:
            self.failures.append(f"{type(job.error).__name__}: {job.error}")
            return
        prov: Provisional = job.value
        lag = (self._t_cleaned or prov.span[1]) - prov.span[1]
        seen = prov.span[1] - prov.span[0]
        if lag > STALE_RATIO * seen and seen < SPAN_S - 1.0:
            # it landed after many more new samples than it saw (a stream played faster than
            # the fits go): a fit of a few early swings, extrapolated over many later ones,
            # is worse than none; one over the longer span now is due at once
            self.failures.append(f"provisional fit of {prov.span[0]:.1f}-{prov.span[1]:.1f} s "
                                 f"landed {lag:.1f} s later: not taken, fitted again")
            self._next_at = self._turning_points()
            return
        off = sensor_off(prov.state)
        if off > SENSOR_IMPLAUSIBLE:
            self.failures.append(f"provisional fit at {prov.span[1]:.1f} s put the sensor's "
                                 f"gains {off:.2f} from the ideal sensor's: not taken")
            return
        if self.provisionals:
            old = self.provisionals[-1].state
            if abs(prov.state.radius / old.radius - 1.0) > RADIUS_JUMP:
                # small swings tell the radius poorly (the fit may release its prior): the
                # parameters of the identification before stay
                self.failures.append(f"provisional fit at {prov.span[1]:.1f} s moved the "
                                     f"radius from {old.radius:.4g} to "
                                     f"{prov.state.radius:.4g} m: not taken")
                return
        first = not self.provisionals
        self.provisionals.append(prov)
        self.provisionals_taken += 1
        if len(self.provisionals) > 2 * PROVISIONALS_KEPT:     # the first and the newest
            del self.provisionals[1:len(self.provisionals) - PROVISIONALS_KEPT]
        self.history.add(prov.turns, 2.0 * math.pi / math.sqrt(prov.state.w02))
        self._turn_params = None
        if self.tracker is not None and not first:
            self.tracker.set_parameters(prov.state)
            self._restate(prov, None)
            return
        # a filter started at the fit's turning point, brought up to the samples up to
        # t_before: the first time (in place of the one on the coarse parameters, whose
        # state is that of a course degrees off) and after the filter was lost
        out = None
        if t_before is None:            # no samples before: nothing to bring it up to
            if self.tracker is not None:
                self.tracker.set_parameters(prov.state)
        else:
            tracker = AngleTracker(prov.state, prov.t_start, prov.phi_start, 0.0)
            self._last_out = None
            t, a_t, a_n = self._recent(max(0.0, t_before - prov.t_start) + 1.0)
            sel = (t > prov.t_start) & (t <= t_before)
            if sel.any():
                out = np.vstack([t[sel], *tracker.update(t[sel], a_t[sel], a_n[sel])])
                self._last_out = out[:, -KEEP_OUT:]
            self.tracker = tracker
        self._restate(prov, out)

    def status(self) -> Status:
        """The coarse pass's snapshot; once the filter runs, the amplitude (the last turning
        point it passed), T, omega1 and delta (the identified motion at that amplitude) and
        the course's model from that turning point.

        The model, phi = A exp(delta tau) cos(omega1 tau), is the paper's damped cosine; the
        motion at a large amplitude is no cosine (0.1 deg off at 40 deg), so its omega1
        (``course_omega1_rad_s``) is the one that takes the cosine through the newest row
        (:func:`ghost_omega1`), the identified one where that is undefined.
        """
        st = self.coarse.status()
        tr = self.tracker
        if tr is None or not tr.turns or st.state == "stopped":
            return st
        turn = tr.turns[-1]
        if self._turn_params is None or self._turn_params[0] != turn.angle:
            pr = tr.params
            T = float(period_at_amplitude(abs(turn.angle), math.sqrt(pr.w02)))
            if self._delta_table is None or self._delta_table[0] is not pr:
                # delta at a grid of amplitudes, once per identification (delta_at
                # integrates half swings: 15 ms a call)
                law = DampingLaw(pr.viscous, pr.quadratic, pr.dry)
                self._delta_table = (pr, DELTA_GRID, delta_at(DELTA_GRID, pr.w02, law))
            delta = float(np.interp(abs(turn.angle), *self._delta_table[1:]))
            self._turn_params = (turn.angle, 2.0 * math.pi / T, delta)
        _, omega1, delta = self._turn_params
        course_omega1 = omega1
        if self._last_row is not None:
            course_omega1 = ghost_omega1(turn.t, turn.angle, delta, omega1, *self._last_row)
        deg = math.degrees(turn.angle)
        return replace(st, amplitude_deg=deg, amplitude_t=turn.t,
                       period_s=2.0 * math.pi / omega1, omega1_rad_s=omega1,
                       delta_per_s=delta, course_turn_t=turn.t, course_turn_deg=deg,
                       course_omega1_rad_s=course_omega1, course_delta_per_s=delta)

    def finish(self, progress: Progress | None = None) -> Result:
        """Finish the coarse pass and fit the model to the cleaned samples (``progress``
        follows the fits), BLAS on one thread (:func:`fit.one_blas_thread`)."""
        with one_blas_thread():
            return self._finish(progress)

    def _finish(self, progress: Progress | None) -> Result:
        if self._result is None:
            if self._t_first is None:
                raise NoSwingError("no samples")
            self._finishing = True          # no more provisional fits
            self.coarse.keep_course = self.tracking     # the rows its flush adds
            try:
                coarse: Result | NoSwingError = self.coarse.finish()
            except NoSwingError as e:     # the pass tuned to the samples may see more
                coarse = e
            flushed = Course.from_rows(np.asarray(self.coarse.course.rows))
            if self._job is not None:       # a provisional fit queued is not made; one
                self._job.cancel()          # under way is waited for: two fits at once
                self._job.wait()            # would share the cores
                self._job = None
            self._running(flushed)
            disk_error = self.coarse.samples.disk_error
            t, a_t, a_n = self.coarse.samples.take()        # held here alone
            vibration = steady_vibration(coarse, t, a_t, a_n)   # out of a_t, a_n in place
            candidates, notes = self._tuned_coarse(coarse, t, a_t, a_n,
                                                   again=bool(vibration))
            notes = [*vibration, *notes]
            if disk_error:
                notes = [*notes, f"the samples could not be written to disk ({disk_error}): "
                         "they were kept in memory"]
            c = self.config
            # the arm held at an angle again after the first run, and let go: each later run
            # is analysed on its own (runs.py), the first one on the samples before them
            later = [] if self.tracking else later_runs(t, a_t, a_n, candidates[-1], c.g)
            rest = []
            if later:
                rest = [(t[m], a_t[m], a_n[m])
                        for m in ((t >= lo) & (t < hi) for lo, hi in later)]
                first = t < later[0][0]
                t, a_t, a_n = t[first], a_t[first], a_n[first]
            # a sensor at the end of its range reads one value over the swing beyond it: the
            # fit leaves those samples out (the course is still made at every sample)
            clip, clip_notes = clipped_readings(t, a_t, a_n)
            notes = [*notes, *clip_notes]
            fit_t, fit_a_t, fit_a_n = (t, a_t, a_n) if not clip.any() else \
                (t[~clip], a_t[~clip], a_n[~clip])
            first_error = None
            # the untuned pass is the one after them all, where the tuning may follow noise
            fallback = self._untuned_config(candidates)
            k = 0
            while True:                 # the next where one finds no swing
                coarse = candidates[k]
                last = k == len(candidates) - 1 and fallback is None
                try:
                    start = start_fit(fit_t, fit_a_t, fit_a_n, c.sample_rate, c.radius,
                                      coarse, c.g, find_rest=True)
                    if last:        # binned: a long recording's accelerations go before
                        del a_t, a_n, fit_a_t, fit_a_n      # the fit
                    self._result = fit_result(
                        t, start, coarse, self.coarse.cleaner.report, self.config,
                        self.source, self._t_first, self._t_last, notes=notes,
                        mean_a_n=self.coarse.mean_a_n, progress=progress)
                    break
                except NoSwingError as e:
                    first_error = first_error or e
                    if k == len(candidates) - 1 and fallback is not None:
                        _, found = self._coarse_over(fallback, t, a_t, a_n)
                        fallback = None
                        if not isinstance(found, NoSwingError):
                            candidates = [*candidates, found]
                    if k == len(candidates) - 1:
                        raise (self._no_swing or first_error) from None
                    k += 1
            if rest:
                self._result = self._with_later_runs(self._result, rest)
            if self.tracking:
                self._settle_final(t)
        report(progress, 1.0)
        return self._result

    def _with_later_runs(self, first: Result, runs: list) -> Result:
        """The ``first`` run's result with the later ``runs`` (their cleaned samples t, a_t,
        a_n each) analysed as recordings of their own: JSON ``segments`` (the first run's
        and each later one's result, ``settings``, ``source`` and ``cleaning`` left out), the
        course through all of them, a note of the runs (one that holds no swing is noted)."""
        found, courses, notes = [first], [first.course], []
        for t, a_t, a_n in runs:
            try:
                found.append(EomFitMethod(self.config, source=self.source,
                                          meta=self.meta).run(t, a_t, a_n))
                courses.append(found[-1].course)
            except NoSwingError as e:
                # held and not let go (or no swing to measure): the static angle (eq. 1)
                notes.append(f"the arm is held at {t[0]:.2f} s and no swing follows to "
                             f"analyse ({e})")
                courses.append(Course.from_rows(np.column_stack([
                    t, physics.static_angle(a_t, a_n), np.zeros((len(t), 2)),
                    np.full(len(t), float(REST))])))
        first.course = Course.joined(courses)
        if len(found) > 1:
            first.details = {**first.details, "segments": [r.segment_dict() for r in found]}
            starts = ", ".join(f"{r.release.t:.2f}" if r.release else f"{r.t_start:.2f}"
                               for r in found)
            notes.insert(0, f"the recording holds {len(found)} runs, released at {starts} s: "
                            "the top level is the first, each is in segments")
        first.warnings = [*first.warnings, *notes]
        return first

    def _tuned_config(self, t: np.ndarray, a_t: np.ndarray, a_n: np.ndarray) -> AnalysisConfig:
        """The coarse pass's settings tuned to the samples ``t, a_t, a_n``
        (:func:`coarse_config` of their :func:`swing_tuning`, kept in ``tuning``)."""
        self.tuning = swing_tuning(t, a_t, a_n, self.config.sample_rate)
        return coarse_config(self.config, self.tuning)

    def _tuned_coarse(self, coarse: Result | NoSwingError, t: np.ndarray, a_t: np.ndarray,
                      a_n: np.ndarray, again: bool = False) -> tuple[list[Result], list[str]]:
        """The coarse results for the fit to start from, in turn where one finds no swing
        (:meth:`_turns_checked`), and their notes: the coarse pass's own (``coarse``, or
        why it found no swing) where it ran with the settings the cleaned samples ``t, a_t,
        a_n`` call for (:func:`swing_tuning`), else the coarse pass again over them with
        those settings (a live stream starts before the pendulum's frequency is known), or
        where the pass let go of its oldest turning points (a stream of hours). A batch
        run's pass was tuned to the samples fed; cleaning only drops samples, so where it
        dropped none those are the cleaned ones and the tuning is not made again. ``again``:
        the samples changed since the pass (a vibration taken out): tuned and run again."""
        report = self.coarse.cleaner.report
        if self._tuned_on_all and report.samples_out == report.samples_in == len(t) \
                and not again:
            tuned = self.coarse.config
        else:
            tuned = self._tuned_config(t, a_t, a_n)
        if tuned == self.coarse.config and not self.coarse.identifier.dropped and not again:
            used = self.coarse
        else:
            used, coarse = self._coarse_over(tuned, t, a_t, a_n)
        if not isinstance(coarse, NoSwingError):
            used, coarse = self._without_false_release(used, coarse, t, a_t, a_n)
        try:
            return self._turns_checked(used, coarse, t, a_t), used.warnings
        except NoSwingError as e:
            error = e
        # before giving up: a spectrum without a clear line can mislead the tuning (a swing
        # damped out in a few periods, under the step of its release): the untuned pass, as
        # a live stream starts with; and a swing too small for the rest's tolerance, that
        # the data start in (a crane's log: 3 deg on 5 m moves a_t and a_n by 0.03 m/s^2),
        # reads as a rest that is never left: the pass without a rest looked for
        if self.tuning is None:
            raise error
        base = used.config if self.tuning.clear else coarse_config(self.config)
        # (a pass over noise finds turning points too: where the spectrum has a clear line,
        # their periods must agree with it; where the fit then finds no swing either, the
        # error is the tuned pass's, ``_no_swing``)
        tried = [used.config]
        for config in (base, without_rest(base)):
            if config in tried:
                continue
            tried.append(config)
            used, coarse = self._coarse_over(config, t, a_t, a_n)
            if self._a_swing_of_the_line(coarse):
                self._no_swing = error
                return [coarse], used.warnings
            if self.tuning.clear and not isinstance(coarse, NoSwingError):
                # its periods disagree with the clear line (a drift of a_n's bias lifts the
                # turning points of a small swing out of sight, every other one missed): the
                # turning points from a_t's extremes, where it tells them
                found = tangential_turns(t, a_t, self.tuning.frequency, coarse)
                if found is not None:
                    self._no_swing = error
                    return [found], used.warnings
        raise error

    def _untuned_config(self, candidates: list[Result]) -> AnalysisConfig | None:
        """The untuned coarse pass's settings, for the fit to start from where it finds no
        swing from the ``candidates``: where the spectrum has no clear line (the tuning may
        follow noise) and none of them is that pass's; else None. A swing damped out in
        three periods (damping ratio 0.2: 20.7, 10.9, 5.7, 3.0 deg) at the start of 130 s at
        rest: the spectrum's strongest line was the rest's noise, the pass tuned to it found
        three turning points of noise 26 s apart, and the fit from them none ("only 1
        turning point measured")."""
        if self.tuning is None or self.tuning.clear:
            return None
        config = coarse_config(self.config)
        return None if any(r.config == config for r in candidates) else config

    def _a_swing_of_the_line(self, coarse: Result | NoSwingError) -> bool:
        """Whether a coarse pass tried again found a swing, and one whose periods agree with
        the spectrum's clear line where there is one (a pass over noise finds turning points
        too)."""
        if isinstance(coarse, NoSwingError):
            return False
        clear = self.tuning is not None and self.tuning.clear
        return not clear or periods_agree(coarse, self.tuning.frequency)

    def _without_false_release(self, used: PaperMethod, coarse: Result, t: np.ndarray,
                               a_t: np.ndarray, a_n: np.ndarray) -> tuple[PaperMethod, Result]:
        """The coarse pass ``used`` and its result ``coarse``, or where its release is a
        turning point of a swing the data start in (:func:`release_is_a_turn`), the pass
        again without a rest looked for (its periods agreeing with the spectrum's clear
        line, where there is one), with a note."""
        clear = self.tuning is not None and self.tuning.clear
        period = (1.0 / self.tuning.frequency if clear else
                  coarse.final_params.period if coarse.final_params is not None else 0.0)
        if not release_is_a_turn(coarse, t, a_t, a_n, period):
            return used, coarse
        again, found = self._coarse_over(without_rest(used.config), t, a_t, a_n)
        if not self._a_swing_of_the_line(found):
            return used, coarse
        again.warnings.append(
            f"what looked like a rest before {coarse.release.t:.2f} s is a swing the data "
            "start in (a_t does not step there, as it does where an arm is let go, and it "
            "moves beyond its noise): analysed from the first sample")
        return again, found

    def _coarse_over(self, config: AnalysisConfig, t: np.ndarray, a_t: np.ndarray,
                     a_n: np.ndarray) -> tuple[PaperMethod, Result | NoSwingError]:
        """A coarse pass with ``config`` over the cleaned samples ``t, a_t, a_n``, and its
        result (or why it found no swing)."""
        again = PaperMethod(config, source=self.source, meta=self.meta)
        again.keep_course = False           # the fit makes the course
        block = again.run_block
        for i in range(0, len(t), block):
            again.feed_cleaned(t[i:i + block], a_t[i:i + block], a_n[i:i + block])
        try:
            return again, again.finish()
        except NoSwingError as e:
            return again, e

    def _turns_checked(self, coarse_pass: PaperMethod, coarse: Result | NoSwingError,
                       t: np.ndarray, a_t: np.ndarray) -> list[Result]:
        """The coarse results for the fit to start from: the coarse pass's result ``coarse``,
        and before it, where its periods disagree with the spectrum's frequency (a clear
        line's, :attr:`SwingTuning.clear`: a frequency from noise makes turning points of
        noise; :func:`periods_agree`; where it found too few turning points for a period, with
        what it saw, ``coarse_pass.result``), the same with its turning points from a_t's
        extremes (:func:`tangential_turns`) where a_t tells them. The pass's NoSwingError
        where it found too few and a_t tells none."""
        seen = coarse_pass.result(min_turns=0) if isinstance(coarse, NoSwingError) else coarse
        found = None
        if self.tuning is not None and self.tuning.clear \
                and not periods_agree(seen, self.tuning.frequency):
            found = tangential_turns(t, a_t, self.tuning.frequency, seen)
        if isinstance(coarse, NoSwingError):
            if found is None:
                raise coarse
            return [found]
        return [coarse] if found is None else [found, coarse]



def fit_result(t: np.ndarray, start: FitStart, coarse: Result,
               cleaning: CleaningReport, config: AnalysisConfig, source: str,
               t_start: float, t_end: float, notes: Sequence[str] = (),
               mean_a_n: float | None = None, progress: Progress | None = None) -> Result:
    """The joint fit over the cleaned samples at times ``t`` from its ``start``
    (:func:`~pendulum_id.methods.eomfit.chain.start_fit`: their bins, seeded by the coarse
    pass's result ``coarse``), and the :class:`Result` from it (the paper's fields, and more).

    ``notes``: what the coarse pass noted on the data (not its own result's checks, which
    :func:`~pendulum_id.methods.base.implausible` makes again on this result, with the
    samples' ``mean_a_n``). ``progress(done, total)`` follows the fits.
    """
    F = fit_from(start, progress=span(progress, 0.0, REFINE_FROM * FIT_SHARE))
    F = over_hidden_release(F, start)           # a release in a gap: how many turns it hid
    F = with_bend(F)                            # the offsets' drift bent, where the data say
    fit_notes = list(F.notes)
    F = refine_law(F, progress=span(progress, REFINE_FROM * FIT_SHARE, FIT_SHARE))
    noise_scale = noise_ratio(F.state, F.samples)
    set_joint_errors(F, noise_scale)
    state, rep = F.state, F.report
    win = state.windows
    w0 = math.sqrt(state.w02)
    sig = significant(state, rep)
    inside = within_data(F.state, F.t_first, F.t_last, F.samples)
    # the windows in a gap of the data are not measured, but the swing goes on through them:
    # they do not end it as faded ones do
    in_gap = within_data(F.state, F.t_first, F.t_last) & ~inside
    last, stop_t, stop_angle = find_stop(F, (sig & inside) | in_gap)
    if stop_t is not None:
        F = refit_after_stop(F, stop_t, progress=span(progress, FIT_SHARE, 1.0))
        set_joint_errors(F, noise_scale)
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
    # smoothed along the swing by the identified motion (smooth.py); the windows' models
    # follow, so the course between the turning points is theirs
    motion_sd = {"w02": float(rep.se_global[0])}
    if F.damping is not None:
        motion_sd.update({term: F.damping.se.get(term) for term in F.damping.terms})
    sm = smooth_turns(state, k_idx, t0, amp, rep.se_own[k_idx], rep.se_local[k_idx],
                      motion_sd, None if rep.common_root is None else rep.common_root[k_idx])
    t0, amp, se_t, se_a = sm.t0, sm.amp, sm.se_t, sm.se_a
    T0, A0 = win.t0.copy(), win.amp.copy()
    T0[k_idx], A0[k_idx] = t0, amp
    # a window between two measured ones that was not measured itself (too small to see, in
    # a gap of the data) follows the one before by the identified motion: its own fit
    # follows the noise, and the course through it is read from it
    for j in np.setdiff1d(np.arange(k_idx[0] + 1, k_idx[-1]), k_idx) if len(k_idx) else ():
        tn, an = predict_next(state, T0[j - 1:j], A0[j - 1:j])
        if np.isfinite(tn[0]) and np.isfinite(an[0]):
            T0[j], A0[j] = tn[0], an[0]
    state = replace(state, windows=Windows(T0, A0, win.start, win.stop, win.hold_back))
    win = state.windows
    zero = np.zeros(len(t0))
    tps = [TurningPoint(float(a), float(b)) for a, b in zip(t0, amp)]
    if len(tps) < 3:
        raise NoSwingError(f"only {len(tps)} turning point{'s' if len(tps) != 1 else ''} "
                           "measured (3 are needed for a period)")

    # release: where the first swing leaves the held arm (the model's own turning point)
    release = None
    rest_angle = state.rests[0].angle if state.rests else None
    if F.release_t is not None and len(win) and win.hold_back[0]:
        t_rel, phi_rel = release_of(state)
        # the angle it was held at: where the fitted first swing started (the rest block's
        # own angle carries the sensor model's calibration errors)
        if phi_rel is not None:
            rest_angle = phi_rel
        release = Release(t_rel if t_rel is not None else F.release_t, rest_angle,
                          coarse.release.rest_start if coarse.release is not None
                          else F.t_first)     # a rest the coarse pass missed (rest_at_start)
    stop = None
    if stop_t is not None:
        t_rest, yt, yn, count = F.samples.mean_after(stop_t + REST_AFTER_STOP)
        if count >= REST_MIN_SAMPLES:   # the resting angle from the data, through the sensor model
            ft, fn = state.sensor.invert(yt, yn, t_rest)
            stop_angle = float(math.atan2(ft, fn))                                 # eq. 1
        stop = Stop(stop_t, stop_angle if stop_angle is not None else 0.0)

    # periods: every same-side pair of consecutive turning points (both measured)
    periods, grads_T, grads_d = [], [], []
    for j in range(len(k_idx) - 2):
        T = float(t0[j + 2] - t0[j])
        if k_idx[j + 2] - k_idx[j] != 2 or not T > 0.0 or not amp[j] or not amp[j + 2]:
            continue        # a window between them not measured, or no swing to measure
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
                           [grads_T[i] for i in sel], lambda g: sm.variance(g, zero), len(t0))
        dm, dse = _mean_se(np.array([periods[i].delta for i in sel]),
                           [grads_d[i] for i in sel], lambda g: sm.variance(zero, g), len(t0))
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

    # the angle at every sample, computed as the course is read (a long recording's course
    # is written block by block and never held whole)
    end = data_end(F, float(win.t0[-1])) if len(win) else float(t[-1])
    # past the last measured turning point the course is the identified motion carried on
    # from it, not the windows fitted where the swing was too small to see: those follow
    # the noise (near the centre of oscillation a_t barely moves, and a_n's swing, A^2 deep,
    # sinks into the noise first: 2 deg windows fitted at 0.8). Also up to a stop: the
    # windows kept there were 0.1-0.14 deg RMS worse in two scenarios of bench_sweep --seed
    # 1, and 0.012 better in the dry family at 200 Hz
    shown = replace(state, windows=win.take(slice(int(k_idx[-1]) + 1)))
    at = angle_course_at(propagate(shown, stop.t if stop else end),
                         release.t if release else None, rest_angle,
                         stop.t if stop else None, stop.angle if stop else None)
    period0 = 2 * math.pi / w0
    course = Course.computed(len(t), partial(_course_rows, t, at, t0, amp, thr,
                                             release.t if release else F.t_first,
                                             release.t if release else None,
                                             stop.t if stop else None, period0))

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
        "radius": dict(radius_figures(config.radius, *F.radius_fit[:2], weighed_prior(
            F.radius_fit[2], state.prior_weight)), used_m=float(state.radius))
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
            # the bend, where fitted: b + d s + c (s^2 - 1/3), s = -1 .. 1 (a warm-up's drift)
            **({"bias_bend_t_m_s2": float(state.sensor.c[0]),
                "bias_bend_n_m_s2": float(state.sensor.c[1])} if state.bend else {}),
            "noise_t_m_s2": float(state.sigma[0]), "noise_n_m_s2": float(state.sigma[1]),
            # standard errors under the names of the values they belong to
            "se": {"gain_t": float(se_g["m_tt"]), "gain_n": float(se_g["m_nn"]),
                   "cross_t_from_n": float(se_g["m_tn"]),
                   "cross_n_from_t": float(se_g["m_nt"]),
                   "bias_t_m_s2": float(se_g["b_t"]), "bias_n_m_s2": float(se_g["b_n"]),
                   "bias_drift_t_m_s2": float(2 * se_g["d_t"]),
                   "bias_drift_n_m_s2": float(2 * se_g["d_n"]),
                   **({"bias_bend_t_m_s2": float(se_g["c_t"]),
                       "bias_bend_n_m_s2": float(se_g["c_n"])} if state.bend else {})},
        },
        "uncertainties": {
            "amplitudes_se_deg": [math.degrees(x) for x in se_a],
            "turning_times_se_s": [float(x) for x in se_t],
            "periods_se_s": [float(x) for x in sm.time_difference_se(
                [i for i in range(len(k_idx) - 2) if k_idx[i + 2] - k_idx[i] == 2], 2)],
            "table2": table2["se"],
        },
        "fit": {"windows": int(len(win)), "used": int(use.sum()), "iterations": rep.iterations,
                "converged": bool(rep.converged),
                # the turning points smoothed along the swing (smooth.py), and the process
                # noise per half swing the sequence called for (a share of the windows' own
                # variance; large where the law does not follow the amplitudes)
                "smoothed": int(sm.linked), "smoothing_process_noise": sm.q_share},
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
    res.warnings += release_gap_warnings(F.samples.t, F.release_t, period0)
    res.warnings += sensor_warnings(F.state.sensor.m)
    res.warnings += fit_notes
    if start.mirror_radius is not None and config.radius is None:
        res.warnings.append(mirror_warning(start.mirror_radius, F.state.radius))
    return res


def mirror_warning(mirror_radius: float, radius: float) -> str:
    """What a result without a release or a radius given says where a_n's extremes do not
    tell its sides from their mirror (``chain.sides_mirrored``): a_t = g (1 - r/L_eq)
    sin(phi) (eq. 3) is the same with every side the other and the sensor at
    ``mirror_radius`` (m) for ``radius``."""
    return ("no release tells the swing's sides, and a_n's extremes do not tell them from "
            "their mirror: every side the other, with the sensor at about "
            f"{mirror_radius:.3g} m from the pivot (not {radius:.3g} m), fits the samples as "
            "well; give --radius M to tell them")


def steady_vibration(coarse: Result | NoSwingError, t: np.ndarray, a_t: np.ndarray,
                     a_n: np.ndarray) -> list[str]:
    """Take a steady vibration out of the cleaned samples ``a_t``, ``a_n`` (in place) away
    from the harmonics of the swing the ``coarse`` pass saw (:mod:`vibration`); the note of
    what was taken out. The swing's frequencies run from omega0's (:func:`coarse_omega0`,
    the median over the periods) down to that of its largest amplitude: the periods
    themselves scatter where the vibration confuses the coarse pass (0.75-1.01 Hz for 0.80
    under 0.3 m/s^2 at 3 Hz, a band over the vibration's own line). Nothing where the
    coarse pass found fewer than three periods."""
    if isinstance(coarse, NoSwingError) or len(coarse.periods) < 3:
        return []
    w0 = coarse_omega0(coarse)
    amps = [abs(tp.angle) for tp in coarse.turning_points]
    if coarse.release is not None:
        amps.append(abs(coarse.release.static_angle))
    top = min(max(amps, default=0.0), 0.95 * math.pi)
    if not (math.isfinite(w0) and w0 > 0):
        return []
    swing = (1.0 / float(period_at_amplitude(top, w0)), w0 / (2.0 * math.pi))
    return without_vibration(t, a_t, a_n, swing)[1]


def sensor_warnings(m: np.ndarray) -> list[str]:
    """A warning where the fitted sensor model's gains or cross-talk (``m``, 2 x 2), beyond
    the turn of the mount (:func:`~pendulum_id.methods.eomfit.chain.mount_turn`), are more
    than SENSOR_IMPLAUSIBLE from the ideal sensor's (1 and 0): no mount is that far off, so
    the fit slid along a trade of the gains with the amplitudes and the law, and so did the
    amplitudes (a 56 deg release under air drag at 70 Hz: a_n's gain 0.23, the first
    amplitude 107 deg for 45). A mount turned by 15 deg, whose axes read 0.26 of each other,
    is none of these."""
    alpha, p = mount_turn(m)
    off = np.abs(p - np.eye(2))
    if not off.max() > SENSOR_IMPLAUSIBLE:
        return []
    names = (("a_t's gain", "the axes' cross-talk"), ("the axes' cross-talk", "a_n's gain"))
    i, j = np.unravel_index(int(np.argmax(off)), off.shape)
    turn = f" beyond the mount's turn of {math.degrees(alpha):.1f} deg" \
        if abs(math.degrees(alpha)) >= 0.05 else ""
    return [f"the fitted sensor model is implausible ({names[i][j]} {p[i, j]:.3f}{turn}, "
            f"{off[i, j]:.2f} from the ideal sensor's; no mount is that far off): the fit "
            "slid along a trade of the gains with the amplitudes, which are not to be "
            "trusted; give --radius M if it is known, or check the axes"]


def release_gap_warnings(t: np.ndarray, release_t: float | None, period: float) -> list[str]:
    """A warning where the release may be hidden in a gap of the samples ``t``
    (:func:`~pendulum_id.methods.eomfit.chain.hidden_release`: more than a quarter ``period``
    lost just before the first sample after it, where the coarse pass saw the release,
    ``release_t``): the swing's first half swings may be hidden there, and with them which
    side of the bottom each amplitude is on (a_n is the same on either side, and a_t's swing,
    g (1 - r/L_eq) sin(A), reads the same with the sides and the sign of 1 - r/L_eq turned:
    the fit tells them from how well each count meets the samples,
    :func:`~pendulum_id.methods.eomfit.chain.over_hidden_release`)."""
    gap = hidden_release(t, release_t, period)
    if gap is None:
        return []
    a, b = gap
    return [f"the data have a gap of {b - a:.2f} s at the release ({a:.2f} to {b:.2f} s): "
            "its first half swings are not seen, and which side of the bottom each "
            "amplitude is on rests on the fit alone"]


def _course_rows(t: np.ndarray, at: Callable, t0: np.ndarray, amp: np.ndarray, thr: float,
                 t_swing: float, t_release: float | None, t_stop: float | None,
                 period0: float, i: int, j: int) -> np.ndarray:
    """Rows ``i:j`` of the improved method's angle course (t, phi, omega, epsilon, mode) at
    the samples ``t``: the angle from ``at`` (:func:`angle_course_at`); the mode from the
    amplitude of the turning point before (``t0``, ``amp``) against ``thr``, mode 0 for two
    periods from ``t_swing``, at rest before ``t_release`` and stopped from ``t_stop``."""
    t = t[i:j]
    phi, om, eps = at(t)
    kk = np.clip(np.searchsorted(t0, t, side="right") - 1, 0, max(len(t0) - 1, 0))
    env = np.abs(amp[kk]) if len(amp) else np.zeros(len(t))
    mode = np.where(env >= thr, MODE1, MODE2)
    mode = np.where(t < t_swing + 2 * period0, MODE0, mode)
    if t_release is not None:
        mode = np.where(t < t_release, REST, mode)
    if t_stop is not None:
        mode = np.where(t >= t_stop, STOPPED, mode)
    return np.column_stack([t, phi, om, eps, mode])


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
                   "not measured (the angle course there is the identified motion carried on)")
    return out


def radius_figures(given: float | None, fitted: float, se: float,
                   prior: tuple[float, float] | None) -> dict:
    """What the result says of the radius: the one given, the fitted one and its standard
    error (m), the data's own estimate (the prior taken out) and whether it contradicts the
    given radius.

    ``prior``: the prior's centre and width as the fit weighed it
    (:func:`~pendulum_id.methods.eomfit.chain.weighed_prior`); the data's estimate is
    :func:`~pendulum_id.methods.eomfit.chain.data_radius`, the contradiction
    :func:`~pendulum_id.methods.eomfit.chain.contradicts`.
    """
    told = data_radius(fitted, se, prior)
    data, se_data = told if told is not None else (None, None)
    off = given is not None and told is not None and contradicts(given, told)
    return {"given_m": given, "estimate_m": fitted, "se_m": se, "data_estimate_m": data,
            "data_se_m": se_data, "contradicted": bool(off)}


def radius_warnings(fig: dict) -> list[str]:
    """A warning when the data contradict the radius given (:func:`radius_figures`), or tell
    it worse than the radius given is known (its prior, RADIUS_PRIOR): then nothing checks
    it, and the amplitudes scale with it (a 6.8 deg swing, the radius given 23 % short:
    every amplitude 11 % small, bench_sweep --seed 3 #82)."""
    if fig["given_m"] is not None and fig["data_estimate_m"] is None:
        return [f"the swing is too small for the data to check the radius given "
                f"({fig['given_m']:g} m): the amplitudes scale with it"]
    if not fig["contradicted"]:
        return []
    return [f"the data put the sensor at r = {fig['data_estimate_m']:.4g} m from the pivot "
            f"(standard error {fig['data_se_m']:.2g} m), not the {fig['given_m']:g} m given: "
            f"the results use {fig.get('used_m', fig['estimate_m']):.4g} m"]
