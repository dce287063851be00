"""Identification from the turning points: eq. 4 and eq. 5 per same-side pair, the left, right
and average values (the paper's Table 2) and the moving averages used for prediction."""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass, field

import numpy as np

from pendulum_id.core import physics
from pendulum_id.core.records import Parameters, Period, TurningPoint  # noqa: F401


def side_means(periods: list[Period], value: str) -> dict[str, float | None]:
    """Left, right and average of a field of ``periods`` (average = mean of the two sides)."""
    out: dict[str, float | None] = {}
    for side in ("left", "right"):
        vals = [getattr(p, value) for p in periods if p.side == side]
        vals = [v for v in vals if math.isfinite(v)]
        out[side] = float(np.mean(vals)) if vals else None
    both = [v for v in (out["left"], out["right"]) if v is not None]
    out["average"] = float(np.mean(both)) if both else None
    return out


@dataclass
class Identifier:
    """Stage: collects turning points and identifies a period from each same-side pair.

    ``damping`` selects eq. 5 ("paper") or the exact log decrement ("exact").
    A pair is not formed across a turning point that came much later than expected (a missed
    one), since that pair would span more than one period.
    """

    damping: str = "paper"
    turning_points: list[TurningPoint] = field(default_factory=list)
    periods: list[Period] = field(default_factory=list)
    _chain_start: int = 0
    dropped: int = 0            # turning points let go (:meth:`forget`)
    _sums: dict = field(default_factory=lambda: {"left": [0, 0.0, 0.0], "right": [0, 0.0, 0.0]})
    _params: Parameters | None = None

    def add(self, tp: TurningPoint) -> Period | None:
        """Add the next turning point; returns the period it completes, if any."""
        tps = self.turning_points
        if len(tps) - self._chain_start >= 2:
            recent = [p.t for p in tps[max(self._chain_start, len(tps) - 9):]]
            steps = [b - a for a, b in zip(recent, recent[1:])]
            if tp.t - tps[-1].t > 1.5 * statistics.median(steps):     # numpy's, to the bit
                self._chain_start = len(tps)            # a turning point was missed
        tps.append(tp)
        k = len(tps) - 1
        if k - 2 < self._chain_start or tps[k - 2].side != tp.side:
            return None
        first = tps[k - 2]
        period = tp.t - first.t
        if self.damping == "paper":
            delta = float(physics.damping_paper(first.angle, tp.angle, period))    # eq. 5
        else:
            delta = float(physics.damping_exact(first.angle, tp.angle, period))
        p = Period(first.t, tp.side, period, delta, first.angle, tp.angle)
        self.periods.append(p)
        s = self._sums[p.side]
        if math.isfinite(delta):        # eq. 5 has no value when noise makes phi2 < phi1/2
            s[0] += 1
            s[1] += period
            s[2] += delta
        means = [(s[1] / s[0], s[2] / s[0]) for s in self._sums.values() if s[0]]
        if not means:
            return p
        T = sum(m[0] for m in means) / len(means)
        self._params = Parameters(T, 2.0 * math.pi / T,                           # eq. 4
                                  sum(m[1] for m in means) / len(means))
        return p

    def forget(self, keep: int) -> int:
        """Let go of all but the newest ``keep`` turning points and the periods that start
        before them (a stream followed for hours); the moving averages still count every
        period. Returns how many turning points went."""
        n = len(self.turning_points) - keep
        if n <= 0:
            return 0
        del self.turning_points[:n]
        self._chain_start = max(0, self._chain_start - n)
        self.dropped += n
        t_first = self.turning_points[0].t if self.turning_points else math.inf
        self.periods = [p for p in self.periods if p.t >= t_first]
        return n

    def moving_average(self) -> Parameters | None:
        """The parameters averaged over every period so far (left and right weighted equally)."""
        return self._params

    def table2(self, min_amplitude: float = 0.0) -> dict[str, dict[str, float | None]]:
        """T, omega1, delta as {left, right, average} over the periods whose two amplitudes
        are at least ``min_amplitude`` (rad); over all periods if none qualifies."""
        sel = [p for p in self.periods
               if min(abs(p.amplitude1), abs(p.amplitude2)) >= min_amplitude] or self.periods
        return {"period_s": side_means(sel, "period"),
                "omega1_rad_s": side_means(sel, "omega1"),
                "delta_per_s": side_means(sel, "delta"),
                "count": {"left": sum(p.side == "left" for p in sel),
                          "right": sum(p.side == "right" for p in sel),
                          "average": len(sel)}}
