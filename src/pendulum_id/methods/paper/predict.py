"""The paper's modes 0/1/2: which course is predicted from which amplitude, and how far each
predicted amplitude missed (docs/design.md §3 steps 5-7)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pendulum_id.core import physics
from pendulum_id.core.records import (  # noqa: F401
    MODE0,
    MODE1,
    MODE2,
    REST,
    STOPPED,
    Parameters,
    Prediction,
    Table1,
    TurningPoint,
)


@dataclass
class Predictor:
    """Stage: at each turning point chooses the mode and the model of the course.

    Mode 0 until a first period is identified: amplitudes only. Mode 1 while amplitudes are
    at least ``threshold`` (rad): the course from each amplitude with the moving averages.
    Mode 2 below: the course from the last amplitude with the parameters frozen (Table 1).
    """

    threshold: float = math.radians(10.0)
    mode: int = MODE0
    anchor: TurningPoint | None = None
    params: Parameters | None = None
    table1: Table1 | None = None
    predictions: list[Prediction] = field(default_factory=list)
    _pending: float | None = None
    _halves: int = 0

    def turning_point(self, tp: TurningPoint, params: Parameters | None) -> None:
        """A new amplitude with the parameters identified so far (None: not yet)."""
        if self._pending is not None:
            self.predictions.append(Prediction(tp.t, self._pending, tp.angle, self.mode))
            self._pending = None
        if self.mode == MODE2:
            self._halves += 1
            p = self.params
            self._pending = physics.predicted_next_amplitude(
                self.anchor.angle * (-1) ** self._halves
                * math.exp(p.delta * self._halves * p.period / 2.0), p.period, p.delta)
            return
        if params is None:
            return
        if abs(tp.angle) >= self.threshold:
            self.mode = MODE1
        else:
            self.mode = MODE2
            self.table1 = Table1(tp.t, tp.angle, params)
            self._halves = 0
        self.anchor, self.params = tp, params
        self._pending = physics.predicted_next_amplitude(tp.angle, params.period, params.delta)

    def last_turn(self, t_now: float) -> TurningPoint | None:
        """The course's latest turning point at or before ``t_now`` (None in mode 0).

        The course keeps to its model between amplitudes (in mode 2 until the stop), so this
        is the anchor, or the model's own extreme a number of half periods after it:
        (t_m + k pi/omega1, phi_m (-1)^k exp(delta k pi/omega1)). The model from there is the
        model from the anchor.
        """
        if self.anchor is None or self.mode == MODE0:
            return None
        half = math.pi / self.params.omega1
        k = max(0, math.floor((t_now - self.anchor.t) / half))
        return TurningPoint(self.anchor.t + k * half,
                            self.anchor.angle * (-1) ** k * math.exp(self.params.delta * k * half))

    def model(self) -> tuple[float, float, float, float] | None:
        """The course's model now: (t and angle of its turning point, omega1, delta), or
        None in mode 0."""
        if self.anchor is None or self.mode == MODE0:
            return None
        return self.anchor.t, self.anchor.angle, self.params.omega1, self.params.delta

    def course(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Predicted phi, phi', phi'' at times ``t`` (NaN in mode 0)."""
        t = np.asarray(t, dtype=float)
        return piecewise_course(t, [(0, len(t), self.model())])


def piecewise_course(t: np.ndarray, pieces: list[tuple[int, int, tuple | None]],
                     out: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """phi, phi', phi'' at the times ``t``: samples ``i:j`` of each piece (i, j, model)
    follow its model (:meth:`Predictor.model`; None: NaN). One evaluation of the damped
    course for every piece at once (a block of an hour holds hundreds).

    ``out``: a (3, len(t)) array to fill at the pieces' samples, the others left as they are;
    by default a new one, NaN outside the pieces.
    """
    if out is None:
        out = np.full((3, len(t)), math.nan)
    for i, j, model in pieces:
        if model is None:
            out[:, i:j] = math.nan
    known = [p for p in pieces if p[2] is not None and p[1] > p[0]]
    if not known:
        return out[0], out[1], out[2]
    start = np.array([p[0] for p in known])
    size = np.array([p[1] - p[0] for p in known])
    model = np.array([p[2] for p in known])
    first = np.cumsum(size) - size
    idx = np.arange(int(size.sum())) + np.repeat(start - first, size)   # the pieces' samples
    t0, amplitude, omega1, delta = (np.repeat(model[:, c], size) for c in range(4))
    out[:, idx] = physics.damped_course(t[idx] - t0, amplitude, omega1, delta)
    return out[0], out[1], out[2]
