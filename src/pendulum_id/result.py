"""Result objects with named fields: what an analysis found, ready for the sinks."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .clean import CleaningReport
from .events import Release, Stop
from .identify import Parameters, Period, TurningPoint
from .predict import Prediction, Table1


@dataclass(frozen=True)
class BottomPassage:
    """Passage through the bottom: time, angular velocity by eq. 2 (None without a radius)."""

    t: float
    omega: float | None
    a_n: float


class Course:
    """The angle course, one row per processed sample: t, phi, omega, epsilon (rad), mode."""

    def __init__(self) -> None:
        self._parts: list[np.ndarray] = []
        self._cache: np.ndarray | None = np.empty((0, 5))

    @classmethod
    def from_rows(cls, rows: np.ndarray) -> "Course":
        """A course holding ``rows`` (n, 5): t, phi, omega, epsilon, mode."""
        c = cls()
        c._cache = rows
        return c

    def extend(self, other: "Course") -> None:
        if self._cache is not None and len(self._cache):
            self._parts.append(self._cache)
        self._cache = None
        self._parts.append(other.rows)

    @property
    def rows(self) -> np.ndarray:
        if self._cache is None:
            self._cache = np.vstack(self._parts) if self._parts else np.empty((0, 5))
            self._parts = []
        return self._cache

    def __len__(self) -> int:
        return len(self.rows)

    t = property(lambda self: self.rows[:, 0])
    phi = property(lambda self: self.rows[:, 1])
    omega = property(lambda self: self.rows[:, 2])
    epsilon = property(lambda self: self.rows[:, 3])
    mode = property(lambda self: self.rows[:, 4].astype(int))


def _deg(x: float | None) -> float | None:
    return None if x is None else math.degrees(x)


def _num(x: float | None) -> float | None:
    """JSON-safe number: NaN and inf become None."""
    if x is None or not math.isfinite(x):
        return None
    return float(x)


@dataclass
class Result:
    """What an analysis found. ``to_dict`` gives the JSON summary of DESIGN §5."""

    method: str
    config: Any
    source: str
    t_start: float | None
    t_end: float | None
    release: Release | None
    stop: Stop | None
    turning_points: list[TurningPoint]
    bottom_passages: list[BottomPassage]
    periods: list[Period]
    table2: dict
    table1: Table1 | None
    final_params: Parameters | None
    predictions: list[Prediction]
    course: Course
    cleaning: CleaningReport
    tangential_sign: int | None
    tangential_sign_source: str | None
    skipped_same_side: int = 0
    warnings: list[str] = field(default_factory=list)
    details: dict = field(default_factory=dict)       # what a method knows beyond DESIGN §5
    extra_events: list[dict] = field(default_factory=list)

    @property
    def amplitudes_deg(self) -> np.ndarray:
        """Signed amplitudes (deg), one per turning point."""
        return np.degrees([tp.angle for tp in self.turning_points])

    def table1_dict(self) -> dict | None:
        """The paper's Table 1: the parameters from the switch to mode 2 (or the last ones)."""
        if self.table1 is not None:
            t, amp, p = self.table1.t, self.table1.last_amplitude, self.table1.params
        elif self.final_params is not None:
            last = self.turning_points[-1]
            t, amp, p = last.t, last.angle, self.final_params
        else:
            return None
        return {"t": t, "last_amplitude_deg": math.degrees(amp), "period_s": p.period,
                "omega1_rad_s": p.omega1, "delta_per_s": p.delta,
                "reached_mode2": self.table1 is not None}

    def to_dict(self) -> dict:
        """JSON-friendly summary (DESIGN §5)."""
        rel, stop = self.release, self.stop
        cfg = self.config
        events = []
        if rel is not None:
            events.append({"t": rel.t, "kind": "release",
                           "angle_deg": math.degrees(rel.static_angle)})
        if stop is not None:
            events.append({"t": stop.t, "kind": "stop", "angle_deg": math.degrees(stop.angle)})
        events = sorted(events + self.extra_events, key=lambda e: e["t"])
        t2 = self.table2
        return {
            "source": self.source,
            "method": self.method,
            "sample_rate_hz": cfg.sample_rate,
            "radius_m": cfg.radius,
            "t_start": self.t_start, "t_end": self.t_end,
            "release_t": rel.t if rel else None,
            "static_angle_deg": _deg(rel.static_angle) if rel else None,
            "stop_t": stop.t if stop else None,
            "stop_angle_deg": _deg(stop.angle) if stop else None,
            "tangential_sign": {"value": self.tangential_sign,
                                "source": self.tangential_sign_source},
            "amplitudes": [{"t": tp.t, "angle_deg": math.degrees(tp.angle)}
                           for tp in self.turning_points],
            "bottom_passages": [{"t": b.t, "omega_rad_s": b.omega} for b in self.bottom_passages],
            "period_s": t2["period_s"],
            "omega1_rad_s": t2["omega1_rad_s"],
            "delta_per_s": t2["delta_per_s"],
            "table2_count": t2["count"],
            "periods": [{"t": p.t, "side": p.side, "period_s": p.period,
                         "delta_per_s": _num(p.delta)} for p in self.periods],
            "predictions": [{"t": p.t, "predicted_deg": math.degrees(p.predicted),
                             "measured_deg": math.degrees(p.measured),
                             "error_deg": math.degrees(p.error), "mode": p.mode}
                            for p in self.predictions],
            "table1": self.table1_dict(),
            "events": events,
            "cleaning": self.cleaning.to_dict(),
            "skipped_same_side": self.skipped_same_side,
            "warnings": self.warnings,
            "settings": cfg.to_dict(),
            **self.details,
        }
