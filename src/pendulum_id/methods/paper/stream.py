"""The paper's method as a stream: its processing stages wired together, fed sample blocks.

    samples -> clean -> kalman -> decimate -> events -> identify -> predict -> course rows

:class:`PaperMethod` takes blocks of any size; a whole recording is one block. Both give the
same result for the same samples.
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from collections.abc import Mapping
from typing import Any

import numpy as np

from pendulum_id.core import physics
from pendulum_id.core.config import AnalysisConfig
from pendulum_id.core.errors import NoSwingError
from pendulum_id.core.progress import Progress, report
from pendulum_id.core.recording import SampleStore
from pendulum_id.core.records import BottomPassage
from pendulum_id.core.result import Course, Result
from pendulum_id.methods.base import Method, Status, implausible
from pendulum_id.methods.paper.clean import CleanConfig, Cleaner
from pendulum_id.methods.paper.decimate import Decimator
from pendulum_id.methods.paper.events import (
    ExtremumDetector,
    Release,
    ReleaseDetector,
    Stop,
    StopBlock,
    StopDetector,
)
from pendulum_id.methods.paper.identify import Identifier, TurningPoint
from pendulum_id.methods.paper.kalman import KalmanFilter
from pendulum_id.methods.paper.predict import REST, STOPPED, Predictor, piecewise_course

#: Minima of a_n (two periods) over which the period is measured to derive the a_t polarity.
SIGN_MINIMA = 5
#: Turning points whose a_t offsets tell the side of the next (side_rule "offset").
OFFSET_TURNS = 20


class PaperMethod(Method):
    """The reference method of the MMSJ 2016 paper, stage by stage with explicit state.

    ``feed`` blocks, then ``finish`` for the result (see :class:`~pendulum_id.methods.base.Method`).

    Parameters
    ----------
    config : AnalysisConfig
    source : str
        A name for the data, copied into the result.
    keep_samples : bool
        Keep the cleaned samples (:meth:`cleaned_samples`) for a method that refines this
        one's result (the equation-of-motion fit).

    Attributes
    ----------
    keep_course : bool
        Keep the course rows in :attr:`course` (default); False: :meth:`feed` still returns
        each block's rows, but the result's course is empty (a method that refines this one
        and makes its own course, over a long recording).

    Examples
    --------
    >>> m = PaperMethod(AnalysisConfig(sample_rate=500.0, radius=0.42, method="paper"))
    >>> for t, a_t, a_n in blocks:                                      # doctest: +SKIP
    ...     rows = m.feed(t, a_t, a_n)     # the angle course of this block
    >>> result = m.finish()                                            # doctest: +SKIP
    """

    name = "paper"
    kinds = ("specific_force",)
    options = frozenset({"tangential_sign", "mode1_threshold_deg", "decimation",
                         "decimation_mode", "kalman", "spike_threshold", "range_g",
                         "hysteresis_min", "rest_tolerance", "stop_factor", "stop_noise_min",
                         "stop_window_min", "side_rule"})
    summary = ("the paper's method: Kalman filter, decimation, turning points from the minima "
               "of a_n, eq. 3-6")

    def __init__(self, config: AnalysisConfig, source: str = "",
                 meta: Mapping[str, Any] | None = None, keep_samples: bool = False) -> None:
        super().__init__(config, source, meta)
        self.samples: SampleStore | None = SampleStore() if keep_samples else None
        self.keep_course = True
        c = config
        self.cleaner = Cleaner(CleanConfig(c.sample_rate, c.range_g, c.spike_threshold, g=c.g))
        timing = self.meta.get("timing") or {}      # what the reader repaired (io.timing)
        self.cleaner.report.repeated_stamps = int(timing.get("repeated_stamps", 0))
        self.cleaner.report.out_of_order = int(timing.get("out_of_order", 0))
        self.kalman = KalmanFilter(c.kalman)
        self.decimator = Decimator(c.decimation, c.decimation_mode)
        self.extrema = ExtremumDetector(h_min=c.hysteresis_min)
        self.release_detector = ReleaseDetector(tolerance=c.rest_tolerance)
        self.stop_detector = StopDetector(min_window=c.stop_window_min, factor=c.stop_factor,
                                          noise_floor=c.stop_noise_min)
        self.identifier = Identifier(damping="paper")
        self.predictor = Predictor(threshold=math.radians(c.mode1_threshold_deg))
        self.release: Release | None = None
        self.stop: Stop | None = None
        self.bottom_passages: list[BottomPassage] = []
        self.sign: int | None = c.tangential_sign
        self.sign_source = "user" if c.tangential_sign is not None else None
        self.skipped_same_side = 0
        self._length_eq: float | None = None     # from the first periods (_derive_sign)
        self._side_gain: float | None = None     # g |1 - r/L_eq| (_derive_sign)
        # a_t offsets at the last turning points (side_rule "offset"; a drifting bias too)
        self._offsets: deque[float] = deque(maxlen=OFFSET_TURNS)
        self._last_turn_a_t: float | None = None     # a_t at the last turning point (offset)
        self._first_turn = None             # the first minimum without a release, held back
        self.warnings: list[str] = list(self.meta.get("notes", []))
        self._a_n_sum, self._a_n_count = 0.0, 0          # the mean a_n (plausibility)
        self._state = "waiting"             # waiting (for release) | swinging | stopped
        self._event_done = 0                # 1: the extreme at the next sample is handled
        self._minima: list = []             # minima waiting for the a_t polarity
        self._t_first: float | None = None
        self._t_last: float | None = None
        self._row_t: float | None = None    # the time of the last course row
        self._finished = False
        self._stops: StopBlock | None = None     # the stop detector over the block in _process
        self._pieces: list = []             # the course's pieces of the block (_course_rows)

    # -- feeding --------------------------------------------------------------------------
    def feed(self, t: np.ndarray, a_t: np.ndarray, a_n: np.ndarray) -> Course:
        """Process one block of samples; returns the angle course rows it produced."""
        return self._process(*self._clean(*self.cleaner.process(t, a_t, a_n)))

    def feed_cleaned(self, t: np.ndarray, a_t: np.ndarray, a_n: np.ndarray) -> Course:
        """Process one block of samples that were cleaned already (by another pass's
        :attr:`cleaner`): :meth:`feed` without the cleaning."""
        return self._process(*self._clean(t, a_t, a_n))

    def _clean(self, t, a_t, a_n):
        if len(t):
            self._a_n_sum += float(np.sum(a_n))
            self._a_n_count += len(a_n)
            if self.samples is not None:
                t, a_t, a_n = self.samples.append(t, a_t, a_n)
        return t, a_t, a_n

    def reserve(self, n: int) -> None:
        """Room for ``n`` cleaned samples (``keep_samples=True``, before the first block;
        :meth:`SampleStore.reserve`)."""
        if self.samples is not None:
            self.samples.reserve(n)

    def forget_events(self, keep: int) -> None:
        """Let go of all but the newest ``keep`` turning points, and of the periods, bottom
        passages and predictions before them (:meth:`Identifier.forget`): a pass that
        follows a stream for hours, whose result is made again from the samples at the end.
        :meth:`result` then holds the newest events only."""
        if not self.identifier.forget(keep):
            return
        t_first = self.identifier.turning_points[0].t
        self.bottom_passages = [b for b in self.bottom_passages if b.t >= t_first]
        self.predictor.predictions = [p for p in self.predictor.predictions if p.t >= t_first]

    def cleaned_samples(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(t, a_t, a_n): every sample cleaning passed (``keep_samples=True``), joined into
        one block (:meth:`SampleStore.arrays`)."""
        if self.samples is None:
            raise RuntimeError("cleaned_samples needs PaperMethod(keep_samples=True)")
        return self.samples.arrays()

    def cleaned_blocks(self, start: int = 0) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """The blocks of cleaned samples (t, a_t, a_n), in order, from block ``start`` on
        (``keep_samples=True``): a method following the stream takes the new ones only
        (those in memory: :meth:`SampleStore.blocks`)."""
        if self.samples is None:
            raise RuntimeError("cleaned_blocks needs PaperMethod(keep_samples=True)")
        return self.samples.blocks(start)

    @property
    def cleaned_block_count(self) -> int:
        """How many blocks of cleaned samples were kept (see :meth:`cleaned_blocks`)."""
        return self.samples.block_count if self.samples is not None else 0

    def finish(self, progress: Progress | None = None) -> Result:
        """End of the stream: flush the stages and return the result (``progress``: see
        :meth:`Method.finish`; the flush is quick, so it is only told the end)."""
        if not self._finished:
            self._finished = True
            self._process(*self._clean(*self.cleaner.finish()))
            if self.sign is None and len(self._minima) >= 2:
                self._derive_sign(final=True)
                pending, self._minima = self._minima, []
                for e in pending:
                    self._turning_point(e)
        report(progress, 1.0)
        return self.result()

    def _process(self, t: np.ndarray, a_t: np.ndarray, a_n: np.ndarray) -> Course:
        if len(t) == 0:
            return Course()
        if self._t_first is None:
            self._t_first = float(t[0])
        self._t_last = float(t[-1])
        if self.config.misalignment_deg:        # the sensor's axes turned back to the arm's
            a_t, a_n = physics.turned_axes(a_t, a_n, -math.radians(self.config.misalignment_deg))
        xt, xn = self.kalman.process(a_t, a_n)
        dt, dxt, dxn = self.decimator.process(t, xt, xn)
        rows = np.empty((len(dt), 5))
        rows[:, 0] = dt
        # the stop detector over this block, fed segment by segment (_stop_scan)
        self._stops = self.stop_detector.block(dt, dxt, dxn)
        i = 0
        while i < len(dt):              # the stream's segments between events, each at once
            if self._state == "waiting":
                i = self._waiting(dt, dxt, dxn, i, rows)
            elif self._state == "swinging":
                i = self._swinging(dt, dxt, dxn, i, rows)
            else:
                rows[i:, 1:] = (self.stop.angle, 0.0, 0.0, STOPPED)
                i = len(dt)
        self._stops = None
        if self._pieces:
            piecewise_course(dt, self._pieces, out=rows[:, 1:4].T)
            self._pieces = []
        if len(dt):
            self._row_t = float(dt[-1])
        out = Course.from_rows(rows)
        if self.keep_course:
            self.course.extend(out)
        return out

    # -- the decimated stream, from sample i on; each returns where it got to ------------------
    def _waiting(self, t, at, an, i: int, rows: np.ndarray) -> int:
        """Held still before the release: the static angle (eq. 1) until it is let go."""
        k, rel = self.release_detector.scan(t, at, an, i)
        rows[i:k, 1] = physics.static_angle(at[i:k], an[i:k])                       # eq. 1
        rows[i:k, 2:4] = 0.0
        rows[i:k, 4] = REST
        if k < len(t):                  # released, or no rest seen: swinging from sample k
            self._state = "swinging"
            if rel is not None:
                self.release = rel
                self.extrema.reset(float(t[k]), float(an[k]), float(at[k]), +1)  # a_n rises
            else:
                self.extrema.reset(float(t[k]), float(an[k]), float(at[k]), 0)
        return k

    def _swinging(self, t, at, an, i: int, rows: np.ndarray) -> int:
        """Swinging: the samples from i up to the next extreme of a_n share the course model
        and the period the stop detector uses. The extreme's event comes first at its own
        sample, which then opens the next segment (``_event_done``)."""
        j, ext = self.extrema.scan(t, an, at, i + self._event_done)
        self._event_done = 0
        if self._stop_scan(t, at, an, i, j, rows):
            return len(t)
        self._course_rows(t, i, j, rows)
        if ext is not None:
            if ext.kind == "min":
                self._minimum(ext)
            else:
                self._maximum(ext)
            self._event_done = 1
        return j

    def _stop_scan(self, t, at, an, i: int, j: int, rows: np.ndarray) -> bool:
        """The stop detector over samples i:j; True (rows filled from the stop on) if it saw
        the stop there. It looks for one once two turning points give a period."""
        params = (self.identifier.moving_average()
                  if len(self.identifier.turning_points) >= 2 else None)
        k, stop = self._stops.scan(params.period if params else None, i, j,
                                   detect=params is not None)     # the block's t, at, an
        if stop is None:
            return False
        self.stop = stop
        self._state = "stopped"
        self._course_rows(t, i, k, rows)
        rows[k:, 1:] = (stop.angle, 0.0, 0.0, STOPPED)
        return True

    def _course_rows(self, t, i: int, j: int, rows: np.ndarray) -> None:
        """Rows i:j follow the predictor's model now: noted, and computed for the whole
        block at its end (:func:`piecewise_course`)."""
        if j > i:
            self._pieces.append((i, j, self.predictor.model()))
            rows[i:j, 4] = self.predictor.mode

    def _minimum(self, ext) -> None:
        if self.sign is None:
            self._minima.append(ext)
            self._derive_sign()
            if self.sign is None:
                return
            pending, self._minima = self._minima, []
            for e in pending:
                self._turning_point(e)
        else:
            self._turning_point(ext)

    def _derive_sign(self, final: bool = False) -> None:
        """The a_t polarity: from the period and the radius (physics), else from the release.

        The period is measured over the first two periods (five minima of a_n), or over what
        there is at the end of the stream (``final``).
        """
        c = self.config
        m = self._minima
        if len(m) < 2 or (len(m) < SIGN_MINIMA and not final):
            return
        weak = True
        half = None
        from_release = False        # the polarity read from the release, its offset out
        offset_rule = c.side_rule == "offset"
        if c.radius is not None or offset_rule:
            span = len(m) - 1 if len(m) < SIGN_MINIMA else SIGN_MINIMA - 1
            half = (m[span].t - m[0].t) / span
            amp = self._amplitude(m[0].a_n)
            t0 = 2.0 * half / float(physics.period_amplitude_factor(amp))
            length = float(physics.equivalent_length(2.0 * math.pi / t0, c.g))
            self._length_eq = length
            ratio = c.radius / length if c.radius is not None else None
            if offset_rule and self.release is not None:
                # the offset rule reads the polarity from the data (a radius given wrong
                # must not flip the sides): sin(A) (1 - r/L_eq) against the sides the
                # release tells, the offset of a_t taken out
                k = self._polarity_from_release(m, half)
                if k is not None:
                    ratio = 1.0 - k / c.g
                    from_release = True
            elif offset_rule and ratio is None:
                ratio = self._radius_ratio(m)
            if ratio is not None:
                self._side_gain = c.g * abs(1.0 - ratio)
                self.sign = physics.tangential_sign(ratio, 1.0)
                self.sign_source = "physics"
                weak = abs(1.0 - ratio) < 0.05
        # the first minimum of the swing, not the release itself seen through the filter
        first = next((e for e in m if e.t - self.release.t >= 0.5 * half), m[0]) \
            if self.release is not None and half is not None else m[0]
        if weak and from_release:
            pass                    # the best the data tell: a_t less its offset
        elif weak and self.release is not None and first.a_t != 0.0:
            side0 = -1.0 if self.release.static_angle > 0 else 1.0
            self.sign = int(side0 * math.copysign(1.0, first.a_t))
            self.sign_source = "release"
        elif self.sign is None:
            self.sign = -1
            self.sign_source = "paper rule"
            self.warnings.append("a_t polarity not derivable (no radius, no release): "
                                 "using the paper's rule, negative a_t = positive angle")
        elif weak:
            self.warnings.append("sensor close to the centre of oscillation: a_t carries "
                                 "little signal and the side of each amplitude is uncertain")

    def _polarity_from_release(self, minima, half: float) -> float | None:
        """g (1 - r/L_eq) from a_t at the first turning points after the release: they
        alternate from the side opposite the held arm, and a_t there is
        offset + g (1 - r/L_eq) sin(phi) (eq. 3); a line through (sin(phi), a_t). None with
        fewer than three."""
        side = -1.0 if self.release.static_angle > 0 else 1.0
        xs, ys = [], []
        for e in minima:
            if e.t - self.release.t < 0.5 * half:
                continue                    # the release itself, seen through the filter
            amp = self._amplitude(e.a_n)
            xs.append(side * math.sin(amp))
            ys.append(float(e.a_t))
            side = -side
        if len(xs) < 3 or np.ptp(xs) == 0:
            return None
        return float(np.polyfit(xs, ys, 1)[0])

    def _radius_ratio(self, minima) -> float | None:
        """r/L_eq from the first swings' extremes of a_n: at the bottom a_n = g + 2 (r/L_eq)
        g (1 - cos A) (eq. 2 with the energy), at the turning points g cos A (eq. 3); None
        where the swing is too small to tell (below 5 deg)."""
        lo = np.array([e.a_n for e in minima])
        hi = [b.a_n for b in self.bottom_passages if minima[0].t < b.t < minima[-1].t]
        depth = self.config.g - float(np.mean(lo))
        if not hi or depth < self.config.g * (1.0 - math.cos(math.radians(5.0))):
            return None
        return (float(np.mean(hi)) - self.config.g) / (2.0 * depth)

    def _turning_point(self, ext) -> None:
        tps = self.identifier.turning_points
        c = self.config
        offset = c.side_rule == "offset" and self._length_eq is not None
        held = offset and self.release is not None and ext.t - self.release.t < 0.25 * (
            2.0 * math.pi * math.sqrt(self._length_eq / c.g))   # the release itself
        if held:
            side = 1.0 if self.release.static_angle > 0 else -1.0
            offset = False          # a_t of the held arm is g sin(phi0): no offset there
        elif offset and not tps and self.release is not None:
            side = -1.0 if self.release.static_angle > 0 else 1.0   # away from the held arm
        elif offset and not tps:
            # no release (the data start in the swing): a_t at one turning point holds the
            # offset (a bias, a_n leaking in through a turned mount) besides g sin(A) (1 -
            # r/L_eq), which can be the smaller; the next turning point's a_t tells it (the
            # swing cancels in their mean, eq. 3 with A and -A)
            if self._first_turn is None:
                self._first_turn = ext
                return
            first, self._first_turn = self._first_turn, None
            mean = 0.5 * (float(first.a_t) + float(ext.a_t))
            side = 1.0 if self.sign * (first.a_t - mean) >= 0 else -1.0
            self._add_turn(first, side, offset=False)
            side = -side
        elif offset and self._offsets and tps and self._side_weak(ext):
            side = self._side_by_time(ext, tps[-1])     # a_t tells nothing: by the period
        elif offset and self._offsets:
            side = 1.0 if self.sign * (ext.a_t - statistics.median(self._offsets)) >= 0 else -1.0
        elif offset and tps:
            # no offset known yet (it comes from two turning points): the other side; a
            # misaligned mount's offset of a_t can outweigh the swing's g sin(A) (1 - r/L_eq)
            side = -1.0 if tps[-1].angle > 0 else 1.0
        else:
            side = 1.0 if self.sign * ext.a_t >= 0 else -1.0
        self._add_turn(ext, side, offset, held)

    def _add_turn(self, ext, side: float, offset: bool, held: bool = False) -> None:
        """The turning point at the minimum ``ext`` on ``side`` (+1 or -1), unless on the
        side of the last one (the paper's rule); its a_t for the offsets."""
        tps = self.identifier.turning_points
        if tps and (tps[-1].angle > 0) == (side > 0):
            self.skipped_same_side += 1     # the paper's rule: opposite side after an extreme
            return
        amp = side * self._amplitude(ext.a_n)
        tp = TurningPoint(ext.t, amp)
        if offset and self._last_turn_a_t is not None:
            # two turning points on either side: g sin(A) (1 - r/L_eq) cancels in the mean
            # of their a_t (eq. 3 with A and -A), the offset stays; no radius needed
            self._offsets.append(0.5 * (float(ext.a_t) + self._last_turn_a_t))
        self._last_turn_a_t = (float(ext.a_t) if self.config.side_rule == "offset" and not held
                               else None)
        self.identifier.add(tp)
        self.predictor.turning_point(tp, self.identifier.moving_average())

    def _side_weak(self, ext) -> bool:
        """Whether a_t at this minimum of a_n cannot tell its side: g sin(A) |1 - r/L_eq|
        (eq. 3, the offset out) is below twice the hysteresis that tells an extreme of a_n
        from noise (twice: A is read from a_n, and a bias of a_n reads as a larger A). The
        sensor then sits near the centre of oscillation, or the swing has faded, and the side
        comes from the time since the last turning point (side_rule "offset")."""
        if self._side_gain is None:
            return False
        signal = self._side_gain * math.sin(self._amplitude(ext.a_n))
        return signal < 2.0 * self.config.hysteresis_min

    def _side_by_time(self, ext, last: TurningPoint) -> float:
        """The side of a turning point at ``ext`` from the time since the ``last`` one: the
        other side after an odd number of half periods, the same after an even number (a
        minimum of a_n missed, or noise: the paper's rule then skips it)."""
        params = self.identifier.moving_average()
        period = params.period if params is not None else (
            2.0 * math.pi * math.sqrt(self._length_eq / self.config.g))
        halves = max(0, int(round(2.0 * (ext.t - last.t) / period)))
        side = 1.0 if last.angle > 0 else -1.0
        return -side if halves % 2 else side

    def _amplitude(self, a_n: float) -> float:
        """The amplitude of a turning point from a_n there: arccos(a_n / g) (eq. 3). With
        side_rule "offset", g is the norm of the rest before the release where there is one:
        a gain of a few percent on a_n reads as degrees at 10 deg and less, and the norm at
        rest carries the same gain (and no misalignment)."""
        g = self.config.g
        if self.config.side_rule == "offset" and self.release_detector.rest_mean is not None:
            g = math.hypot(*self.release_detector.rest_mean)
        return float(physics.turning_point_amplitude(a_n, g))                         # eq. 3

    def _maximum(self, ext) -> None:
        tps = self.identifier.turning_points
        omega = None
        if self.config.radius is not None and tps:
            direction = -1.0 if tps[-1].angle > 0 else 1.0
            omega = direction * float(physics.bottom_angular_velocity(
                ext.a_n, self.config.radius, self.config.g))                         # eq. 2
        self.bottom_passages.append(BottomPassage(ext.t, omega, ext.a_n))

    def status(self) -> Status:
        """The last amplitude, the moving averages of T, omega1, delta, the state, and the
        course's latest turning point with the model it follows (its last row's time, or the
        stop's)."""
        tps = self.identifier.turning_points
        params = self.identifier.moving_average()
        last = tps[-1] if tps else None
        pr = self.predictor
        t_ref = self.stop.t if self.stop is not None else self._row_t
        turn = pr.last_turn(t_ref) if t_ref is not None else None
        return Status(
            state=self._state, turning_points=len(tps),
            amplitude_deg=math.degrees(last.angle) if last else None,
            amplitude_t=last.t if last else None,
            period_s=params.period if params else None,
            omega1_rad_s=params.omega1 if params else None,
            delta_per_s=params.delta if params else None,
            released_t=self.release.t if self.release else None,
            stop_t=self.stop.t if self.stop else None,
            course_turn_t=turn.t if turn else None,
            course_turn_deg=math.degrees(turn.angle) if turn else None,
            course_omega1_rad_s=pr.params.omega1 if turn else None,
            course_delta_per_s=pr.params.delta if turn else None)

    # -- result ------------------------------------------------------------------------------
    def result(self, min_turns: int = 3) -> Result:
        """The result so far (complete after :meth:`finish`); NoSwingError with fewer than
        ``min_turns`` turning points (3 make a period; the improved method reads what the
        pass saw of a swing with fewer)."""
        n = len(self.identifier.turning_points)
        if n < min_turns:
            raise NoSwingError(f"only {n} turning point{'s' if n != 1 else ''} found "
                               "(3 are needed for a period)")
        res = Result(
            method=self.name,
            config=self.config,
            source=self.source,
            t_start=self._t_first, t_end=self._t_last,
            release=self.release, stop=self.stop,
            turning_points=list(self.identifier.turning_points),
            bottom_passages=list(self.bottom_passages),
            periods=list(self.identifier.periods),
            table2=self.identifier.table2(math.radians(self.config.mode1_threshold_deg)),
            table1=self.predictor.table1,
            final_params=self.identifier.moving_average(),
            predictions=list(self.predictor.predictions),
            course=self.course,
            cleaning=self.cleaner.report,
            tangential_sign=self.sign, tangential_sign_source=self.sign_source,
            skipped_same_side=self.skipped_same_side,
            warnings=list(self.warnings),
        )
        res.warnings += implausible(res, self.mean_a_n, self.config.g)
        return res

    @property
    def mean_a_n(self) -> float | None:
        """The mean a_n of the cleaned samples so far (m/s^2), None before any."""
        return self._a_n_sum / self._a_n_count if self._a_n_count else None

