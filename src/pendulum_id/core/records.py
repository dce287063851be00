"""The records an analysis produces: turning points, periods, parameters, events, predictions
and what cleaning found. Plain frozen data; the stages that make them live in ``methods``."""

from __future__ import annotations

from dataclasses import dataclass, field

from pendulum_id.core import physics

#: Mode numbers in the angle file. REST: held still before release (phi by eq. 1);
#: STOPPED: at rest after the stop (the resting angle by eq. 1).
REST, MODE0, MODE1, MODE2, STOPPED = -1, 0, 1, 2, 3

__all__ = ["REST", "MODE0", "MODE1", "MODE2", "STOPPED", "TurningPoint", "Period",
           "Parameters", "Release", "Stop", "Prediction", "Table1", "BottomPassage",
           "CleaningReport"]


@dataclass(frozen=True)
class TurningPoint:
    """A turning point: time (s) and signed amplitude (rad, > 0 to the left)."""

    t: float
    angle: float

    @property
    def side(self) -> str:
        """"left" for a positive angle, else "right"."""
        return "left" if self.angle > 0 else "right"


@dataclass(frozen=True)
class Period:
    """One same-side period: from the amplitude at ``t`` to the next one on that side."""

    t: float
    side: str
    period: float
    delta: float
    amplitude1: float
    amplitude2: float

    @property
    def omega1(self) -> float:
        """The damped angular frequency 2 pi / T (eq. 4)."""
        return float(physics.angular_frequency(self.period))      # eq. 4


@dataclass(frozen=True)
class Parameters:
    """Oscillation parameters: period T (s), damped angular frequency omega1 (rad/s) and
    delta (1/s)."""

    period: float
    omega1: float
    delta: float


@dataclass(frozen=True)
class Release:
    """The arm was held still, then let go at ``t``; ``static_angle`` by eq. 1 (rad)."""

    t: float
    static_angle: float
    rest_start: float


@dataclass(frozen=True)
class Stop:
    """The swing came to rest at ``t``; ``angle`` is the resting angle by eq. 1 (rad)."""

    t: float
    angle: float


@dataclass(frozen=True)
class Prediction:
    """A predicted amplitude and, once measured, the error of eq. 6 (rad)."""

    t: float                 # time of the measured amplitude
    predicted: float
    measured: float
    mode: int

    @property
    def error(self) -> float:
        """The prediction error predicted - measured (eq. 6), rad."""
        return float(physics.prediction_error(self.predicted, self.measured))      # eq. 6


@dataclass(frozen=True)
class Table1:
    """The parameters the course is predicted with from the switch to mode 2 on."""

    t: float
    last_amplitude: float
    params: Parameters


@dataclass(frozen=True)
class BottomPassage:
    """Passage through the bottom: time, angular velocity by eq. 2 (None without a radius)."""

    t: float
    omega: float | None
    a_n: float


@dataclass
class CleaningReport:
    """What cleaning found. ``gaps`` lists (t before the gap, gap duration s, samples lost)."""

    samples_in: int = 0
    samples_out: int = 0
    spikes: int = 0
    out_of_range: int = 0
    not_finite: int = 0
    saturated: int = 0
    saturated_t: list[float] = field(default_factory=list)
    spike_t: list[float] = field(default_factory=list)
    gap_count: int = 0
    gap_duration: float = 0.0
    lost_samples: int = 0
    gaps: list[tuple[float, float, int]] = field(default_factory=list)
    repeated_stamps: int = 0            # rows whose time stamp repeated the one before
    out_of_order: int = 0               # rows dropped because their stamp went back

    @property
    def rejected(self) -> int:
        """Samples rejected: spikes, out of range and not finite."""
        return self.spikes + self.out_of_range + self.not_finite

    def to_dict(self) -> dict:
        """The report as plain data (the JSON ``cleaning``)."""
        return {
            "samples_in": self.samples_in, "samples_out": self.samples_out,
            "rejected": {"spikes": self.spikes, "out_of_range": self.out_of_range,
                         "not_finite": self.not_finite},
            "saturated": self.saturated, "saturated_t": self.saturated_t,
            "spike_t": self.spike_t,
            "timing": {"repeated_stamps": self.repeated_stamps,
                       "out_of_order": self.out_of_order},
            "gaps": {"count": self.gap_count, "total_s": self.gap_duration,
                     "lost_samples": self.lost_samples,
                     "list": [{"t": t, "duration_s": d, "lost_samples": n}
                              for t, d, n in self.gaps]},
        }

    def summary(self) -> str:
        """One line for the terminal."""
        return (f"{self.samples_in} samples in, {self.samples_out} kept; rejected: "
                f"{self.spikes} spikes, {self.out_of_range} out of range, "
                f"{self.not_finite} not finite; {self.saturated} saturated; "
                f"{self.gap_count} gaps, {self.gap_duration:.3f} s, "
                f"~{self.lost_samples} samples lost"
                + (f"; {self.repeated_stamps} repeated time stamps spread"
                   if self.repeated_stamps else "")
                + (f"; {self.out_of_order} rows out of time order dropped"
                   if self.out_of_order else ""))

