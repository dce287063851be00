"""The analysis configuration: every setting an analysis depends on, validated on creation.

One :class:`AnalysisConfig` serves every method; each method says which of its fields it
honours (``Method.options``) and rejects a setting it cannot honour
(:func:`pendulum_id.methods.check_options`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from pendulum_id.core import physics
from pendulum_id.core.validation import (
    check_between,
    check_int,
    check_nonnegative,
    check_option,
    check_positive,
    check_rate,
)

#: The names a user may give as ``method`` (the registry in :mod:`pendulum_id.methods` maps
#: them to a method class for each kind of data).
METHODS = ("improved", "paper", "freeswing")

#: The paper's parameters: measurement noise r on both axes, process noise q per axis.
PAPER_Q_T = 0.617
PAPER_Q_N = 0.238
PAPER_R = 0.022



@dataclass
class KalmanConfig:
    """Parameters of the two-channel filter (the paper's by default)."""

    q_t: float = PAPER_Q_T
    q_n: float = PAPER_Q_N
    r_t: float = PAPER_R
    r_n: float = PAPER_R
    p0: float | None = None

    def __post_init__(self) -> None:
        for name in ("q_t", "q_n"):
            check_nonnegative(name, getattr(self, name))
        for name in ("r_t", "r_n"):
            check_positive(name, getattr(self, name))


@dataclass
class AnalysisConfig:
    """Everything the analysis depends on.

    Parameters
    ----------
    sample_rate : float
        Nominal sample rate of the input (Hz).
    radius : float or None
        Distance of the sensor from the pivot (m). Needed for the angular velocity at the
        bottom (eq. 2) and to derive the a_t polarity from the period.
    method : {"improved", "paper"}
        "improved" (default): the equation of motion fitted around every turning point
        (:mod:`pendulum_id.methods.eomfit`); "paper": the reference method of the MMSJ 2016 paper.
    tangential_sign : {None, 1, -1}
        Override of the a_t polarity: the side of a turning point is the sign of
        ``tangential_sign * a_t``. None derives it (docs/design.md, conventions).
    mode1_threshold_deg : float
        Amplitudes at least this large are predicted in mode 1, smaller ones in mode 2.
    decimation : int
        Every ``decimation``-th filtered sample enters the event detection.
    decimation_mode : {"pick", "mean"}
        "mean" (default): the mean of each run of ``decimation`` samples, which averages the
        noise down by sqrt(decimation); "pick": every ``decimation``-th sample as it is,
        literally the paper. With the paper's Kalman gains (about 0.92) the filter hardly
        smooths, and a picked noisy minimum biases small amplitudes by up to a degree.
    side_rule : {"sign", "offset"}
        How the side of a turning point is told. "sign" (default): the sign of a_t there,
        the paper's rule. "offset": the first is opposite the release (the static angle); the
        others are the sign of a_t less the offset of a_t seen so far (the median over the
        last 20 turning points of a_t less g sin(phi) (1 - r/L_eq)). An offset of a_t (a bias,
        a misaligned mount reading g cos(phi)) can flip the sign of a_t itself when the sensor
        sits near the centre of oscillation. The improved method's coarse pass uses it.
    length : float or None
        A measured length (m): the pivot-to-centre distance of a simple pendulum, or L_eq.
        With it the result holds g = L (2 pi / T0)^2 (``g_m_s2``) and its standard error.
    stop_noise_min, stop_window_min : float
        The stop detector's floor on the noise level (m/s^2) and its shortest window (s):
        the swing has stopped when, over a window of a period and at least
        ``stop_window_min``, neither channel varies more than ``stop_factor`` times its noise
        (at least ``stop_noise_min``). The improved method's coarse pass sets them from the
        recording's spectrum.
    misalignment_deg : float
        The angle the sensor's axes are turned by in the swing plane (a_t read as
        cos(alpha) a_t + sin(alpha) a_n, a_n as cos(alpha) a_n - sin(alpha) a_t); the paper's
        stages turn the samples back first. 0 by default; the improved method's coarse pass
        sets it from the recording's spectrum (a_t's line leaking into a_n).
    """

    sample_rate: float
    radius: float | None = None
    method: str = "improved"
    g: float = physics.STANDARD_GRAVITY
    tangential_sign: int | None = None
    mode1_threshold_deg: float = 10.0
    decimation: int = 10
    decimation_mode: str = "mean"
    kalman: KalmanConfig = field(default_factory=KalmanConfig)
    spike_threshold: float = 2.0
    range_g: float = physics.ADIS_RANGE_G
    hysteresis_min: float = 0.05
    rest_tolerance: float = 0.3
    stop_factor: float = 1.5
    stop_noise_min: float = 0.005
    stop_window_min: float = 1.0
    side_rule: str = "sign"
    length: float | None = None
    misalignment_deg: float = 0.0

    def __post_init__(self) -> None:
        check_rate("sample_rate", self.sample_rate)
        if self.radius is not None:
            check_positive("radius", self.radius)
        check_option("method", self.method, METHODS)
        check_option("tangential_sign", self.tangential_sign, (None, 1, -1))
        check_positive("mode1_threshold_deg", self.mode1_threshold_deg)
        check_int("decimation", self.decimation)
        check_option("decimation_mode", self.decimation_mode, ("pick", "mean"))
        check_option("side_rule", self.side_rule, ("sign", "offset"))
        check_positive("stop_noise_min", self.stop_noise_min)
        check_positive("stop_window_min", self.stop_window_min)
        if self.length is not None:
            check_positive("length", self.length)
        check_between("misalignment_deg", self.misalignment_deg, -45.0, 45.0)

    def to_dict(self) -> dict:
        """The settings as plain data (the JSON ``settings``)."""
        return asdict(self)
