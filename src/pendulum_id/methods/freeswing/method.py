"""The free-swing analysis as a :class:`~pendulum_id.methods.base.Method`: gravity-free
accelerations and gyroscope rates, segment by segment (:mod:`.analysis`)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from pendulum_id.core.config import AnalysisConfig
from pendulum_id.core.errors import NoSwingError
from pendulum_id.core.progress import Progress, report
from pendulum_id.core.recording import Recording
from pendulum_id.core.result import Course, Result
from pendulum_id.methods.base import Method, Status
from pendulum_id.methods.freeswing.analysis import analyze_freeswing

__all__ = ["FreeSwingMethod"]


class FreeSwingMethod(Method):
    """Periods, amplitudes, damping and the angle course of free-swing segments.

    The segments are found in the whole recording, so the analysis runs at :meth:`finish`;
    :meth:`feed` only collects the samples.

    Parameters
    ----------
    config : AnalysisConfig
        ``radius`` gives the amplitudes of linear-acceleration data (a gyroscope needs none).
    source : str
        A name for the data, copied into the result.
    meta : mapping, optional
        The recording's metadata: ``kind``, the three axes ``xyz`` (for the off-axis rate of
        a gyroscope), ``axes``, ``pauses`` (run boundaries), ``format``.
    """

    name = "freeswing"
    kinds = ("linear_acceleration", "angular_rate")
    whole_run = True
    options = frozenset({"mode1_threshold_deg"})
    finish_share = 0.9                  # feeding only collects: the analysis is at the end
    summary = ("the free-swing analysis reads gravity-free or gyroscope data from zero "
               "crossings and peaks (no Kalman filter, turning-point detector or fit)")

    def __init__(self, config: AnalysisConfig, source: str = "",
                 meta: Mapping[str, Any] | None = None) -> None:
        super().__init__(config, source, meta)
        self._blocks: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._result: Result | None = None

    def feed(self, t: np.ndarray, a_t: np.ndarray, a_n: np.ndarray) -> Course:
        """Collect one block (the course comes at :meth:`finish`)."""
        if self._result is not None:
            raise RuntimeError("feed after finish")
        self._blocks.append((np.array(t, dtype=float), np.array(a_t, dtype=float),
                             np.array(a_n, dtype=float)))
        return Course()

    def status(self) -> Status:
        """The last amplitude once :meth:`finish` has run (nothing before); it is a point of
        the course too (both come from the same refined peaks), so also its last turn."""
        if self._result is None or not self._result.turning_points:
            return Status()
        last = self._result.turning_points[-1]
        deg = math.degrees(last.angle)
        return Status(state="swinging", turning_points=len(self._result.turning_points),
                      amplitude_deg=deg, amplitude_t=last.t,
                      course_turn_t=last.t, course_turn_deg=deg)

    def finish(self, progress: Progress | None = None) -> Result:
        """Find the free-swing segments and analyse them (the same on a second call;
        ``progress`` is told the end only)."""
        if self._result is None:
            t, a_t, a_n = (np.concatenate([b[i] for b in self._blocks]) if self._blocks
                           else np.empty(0) for i in range(3))
            if len(t) < 3:
                raise NoSwingError("no samples")
            meta = {**self.meta, "source": self.source or self.meta.get("source", "")}
            xyz = meta.get("xyz")
            if xyz is not None and len(xyz) != len(t):
                meta.pop("xyz")
            rec = Recording(t, a_t, a_n, self.config.sample_rate, meta)
            self._result = analyze_freeswing(rec, config=self.config)
            self.course.extend(self._result.course)
        report(progress, 1.0)
        return self._result
