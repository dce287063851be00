"""Simulator of a nonlinear physical pendulum carrying a dual-axis accelerometer.

The motion (docs/design.md §2) is

    phi'' = -omega0^2*sin(phi) - 2*viscous*phi' - quadratic*phi'*|phi'| - dry*sign(phi'),

with omega0^2 = g/L_eq. It is integrated with DOP853 segment by segment, from one turning
point (phi' = 0) to the next: within a segment sign(phi') is fixed, so the right-hand side is
smooth. Before release (t < hold) the arm is held still at phi0; under dry friction it sticks
at the first turning point where omega0^2*|sin(phi)| <= dry and stays there.

The sensor sees the specific force of :func:`pendulum_id.core.physics.specific_force`, then the
errors of a real ADIS16006 and its radio link: misalignment, scale, bias and drift, structural
vibration, white noise, spikes, saturation, quantisation, sampling jitter, timestamp noise and
bursts of lost samples. :func:`simulate` returns the :class:`Recording` and the :class:`Truth`.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import IO, Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from pendulum_id.core import physics
from pendulum_id.core.errors import InputError, ParameterError
from pendulum_id.core.physics import ADIS_COUNTS_PER_G, ADIS_RANGE_G, STANDARD_GRAVITY
from pendulum_id.core.progress import Progress, report
from pendulum_id.core.recording import Recording
from pendulum_id.core.validation import check_int, check_nonnegative, check_positive
from pendulum_id.io.sinks import atomic_write

#: Integration tolerances (DOP853): the angle is good to ~1e-9 rad.
RTOL = 1e-10
ATOL = 1e-10
#: Minimum spacing enforced between reported timestamps (s), 10x the CSV resolution (1e-7 s).
MIN_TIMESTAMP_GAP = 1e-6


def _check_finite(name: str, value: float) -> float:
    """Return ``value`` as float if it is a finite number, else raise ParameterError."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a finite number, got {value!r}") from None
    if not math.isfinite(v):
        raise ParameterError(f"{name} must be a finite number, got {value!r}")
    return v


def _check_range(name: str, value: float, low: float, high: float, *,
                 low_open: bool = False, high_open: bool = False) -> float:
    """Return ``value`` as float if it lies in the interval, else raise ParameterError."""
    v = _check_finite(name, value)
    lo_ok = v > low if low_open else v >= low
    hi_ok = v < high if high_open else v <= high
    if not (lo_ok and hi_ok):
        interval = f"{'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
        raise ParameterError(f"{name} must be in {interval}, got {value!r}")
    return v


@dataclass
class SimulationConfig:
    """Parameters of a simulated recording; the defaults are the paper's laboratory pendulum.

    Parameters
    ----------
    phi0_deg : float
        Release angle (deg), phi > 0 to the left.
    length_eq : float
        Equivalent length L_eq (m); omega0^2 = g/L_eq.
    radius : float
        Distance of the sensor from the pivot (m).
    viscous : float
        Viscous damping (1/s): term -2*viscous*phi'; small swings decay as exp(-viscous*t).
    quadratic : float
        Air drag (1/rad): term -quadratic*phi'*|phi'|.
    dry : float
        Coulomb friction (rad/s^2): term -dry*sign(phi').
    hold : float
        Time held still at phi0 before release (s).
    duration : float
        Total recording length including the hold (s); samples at k/rate in [0, duration].
    rate : float
        Nominal sample rate (Hz).
    noise : float
        White-noise standard deviation on each axis (m/s^2).
    bias_t, bias_n : float
        Constant biases (m/s^2).
    bias_drift_t, bias_drift_n : float
        Total linear change of the bias from the first to the last sample (m/s^2).
    scale_t, scale_n : float
        Relative scale errors (reading = (1 + scale)*true).
    misalignment_deg : float
        Mounting rotation of the sensor axes in the swing plane (deg).
    vibration : float
        Amplitude of a structural vibration on both axes (m/s^2), random phases.
    vibration_hz : float
        Frequency of that vibration (Hz).
    jitter : float
        Standard deviation of the true sampling instants around the nominal grid (s).
    timestamp_error : float
        Standard deviation of the reported timestamps around the true instants (s).
    loss : float
        Expected fraction of samples lost, in bursts.
    loss_burst : float
        Mean burst length (samples, geometric distribution).
    spikes : float
        Fraction of samples hit by an isolated spike (on one random axis).
    spike_size : float
        Typical spike magnitude (m/s^2): uniform in [0.5, 1.5]*spike_size, random sign.
    quantize : bool
        Round the readings to the ADIS16006 LSB, g/256.
    saturate : bool
        Clip the readings at +-5 g, the ADIS16006 range.
    g : float
        Gravity (m/s^2).
    seed : int
        Seed of all randomness; the same seed gives the same output.
    """

    phi0_deg: float = -40.0
    length_eq: float = 0.388
    radius: float = 0.42
    viscous: float = 0.019
    quadratic: float = 0.0
    dry: float = 0.0
    hold: float = 2.0
    duration: float = 130.0
    rate: float = 501.476
    noise: float = 0.0
    bias_t: float = 0.0
    bias_n: float = 0.0
    bias_drift_t: float = 0.0
    bias_drift_n: float = 0.0
    scale_t: float = 0.0
    scale_n: float = 0.0
    misalignment_deg: float = 0.0
    vibration: float = 0.0
    vibration_hz: float = 30.0
    jitter: float = 0.0
    timestamp_error: float = 0.0
    loss: float = 0.0
    loss_burst: float = 20.0
    spikes: float = 0.0
    spike_size: float = 20.0
    quantize: bool = False
    saturate: bool = True
    g: float = STANDARD_GRAVITY
    seed: int = 0

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise :class:`ParameterError` naming the first field with a value it does not allow."""
        _check_range("phi0_deg", self.phi0_deg, -180.0, 180.0, low_open=True, high_open=True)
        for name in ("length_eq", "radius", "duration", "rate", "vibration_hz", "g"):
            check_positive(name, getattr(self, name))
        for name in ("viscous", "quadratic", "dry", "hold", "noise", "vibration", "jitter",
                     "timestamp_error", "spike_size"):
            check_nonnegative(name, getattr(self, name))
        for name in ("bias_t", "bias_n", "bias_drift_t", "bias_drift_n", "misalignment_deg"):
            _check_finite(name, getattr(self, name))
        for name in ("scale_t", "scale_n"):
            _check_range(name, getattr(self, name), -1.0, math.inf, low_open=True)
        _check_range("loss_burst", self.loss_burst, 1.0, math.inf)
        # Kept runs between bursts have mean loss_burst*(1 - loss)/loss, which must be >= 1.
        max_loss = self.loss_burst / (self.loss_burst + 1.0)
        _check_range("loss", self.loss, 0.0, max_loss)
        _check_range("spikes", self.spikes, 0.0, 1.0)
        for name in ("quantize", "saturate"):
            if not isinstance(getattr(self, name), bool):
                raise ParameterError(f"{name} must be True or False, "
                                     f"got {getattr(self, name)!r}")
        check_int("seed", self.seed, minimum=0)
        if self.n_samples < 1:
            raise ParameterError(f"duration*rate must give at least one sample, got "
                                 f"duration={self.duration!r}, rate={self.rate!r}")

    @property
    def omega0(self) -> float:
        """Undamped small-swing angular frequency sqrt(g/L_eq) (rad/s)."""
        return math.sqrt(self.g / self.length_eq)

    @property
    def n_samples(self) -> int:
        """Number of nominal samples, k/rate for k = 0 .. in [0, duration]."""
        return int(math.floor(self.duration * self.rate + 1e-9)) + 1


def paper_demo_config() -> SimulationConfig:
    """The built-in demo: the paper's pendulum released at -40 deg, with 0.03 m/s^2 noise.

    Returns
    -------
    SimulationConfig
        phi0 = -40 deg, L_eq = 0.388 m, r = 0.42 m, viscous = 0.019 1/s, noise = 0.03 m/s^2,
        501.476 Hz, 130 s, seed 2016.
    """
    return SimulationConfig(phi0_deg=-40.0, length_eq=0.388, radius=0.42, viscous=0.019,
                            noise=0.03, rate=501.476, duration=130.0, seed=2016)


class Motion(NamedTuple):
    """The true motion evaluated at given instants (see :func:`solve_motion`)."""

    phi: np.ndarray
    omega: np.ndarray
    epsilon: np.ndarray
    #: (n, 2): time (s) and signed angle (rad) of each turning point after release.
    turning_points: np.ndarray
    #: Time the pendulum came to rest (s), or None if it swings until the end.
    stop_t: float | None
    #: Angle at rest after the stop (rad), or None.
    stop_angle: float | None


def solve_motion(config: SimulationConfig, t: ArrayLike,
                 t_end: float | None = None, progress: Progress | None = None) -> Motion:
    """Integrate the pendulum and evaluate phi, phi', phi'' at the instants ``t``.

    Parameters
    ----------
    config : SimulationConfig
        Only the mechanical fields are used (phi0_deg, length_eq, viscous, quadratic, dry,
        hold, duration, g).
    t : array_like
        Instants (s), any order.
    t_end : float, optional
        End of the integration; default max(config.duration, max(t)).
    progress : callable, optional
        ``progress(done, total)``: the seconds integrated of those to integrate.

    Returns
    -------
    Motion
        phi (rad), omega (rad/s), epsilon (rad/s^2) at ``t``, the turning points after
        release (including a final sticking point) and the stop time and angle.
    """
    # scipy.integrate is imported here, not with the module: every command's parser imports
    # this module (SimulationConfig), and only a simulation integrates
    from scipy.integrate import solve_ivp

    t = np.asarray(t, dtype=float)
    order = None if np.all(np.diff(t) >= 0) else np.argsort(t, kind="stable")
    ts = t if order is None else t[order]
    if t_end is None:
        t_end = max(config.duration, float(ts[-1]) if len(ts) else 0.0)
    w0sq = config.omega0**2
    c2, q, d = 2.0 * config.viscous, config.quadratic, config.dry
    phi0 = math.radians(config.phi0_deg)
    # Held still before release (phi' = phi'' = 0); filled in segment by segment afterwards.
    phi = np.full(len(ts), phi0)
    omega = np.zeros(len(ts))
    epsilon = np.zeros(len(ts))
    turning: list[tuple[float, float]] = []
    stop_t: float | None = None

    def accel(p: Any, w: Any, s: float) -> Any:
        # phi'' = -omega0^2 sin(phi) - 2 c phi' - q phi'|phi'| - d sign(phi'), sign(phi') = s
        return -w0sq * np.sin(p) - c2 * w - q * w * np.abs(w) - d * s

    t0, p0 = float(config.hold), phi0
    s = -math.copysign(1.0, math.sin(p0))     # first motion is towards the bottom
    if w0sq * abs(math.sin(p0)) <= d:          # static friction holds it at release
        stop_t = t0
    max_step = 2.0 * math.pi / math.sqrt(w0sq) / 8.0   # never step over a turning point
    while stop_t is None and t0 < t_end:
        report(progress, t0, t_end)
        def rhs(_t: float, y: np.ndarray, s: float = s) -> list[float]:
            p, w = y
            return [w, -w0sq * math.sin(p) - c2 * w - q * w * abs(w) - d * s]

        def turn(_t: float, y: np.ndarray) -> float:
            return y[1]
        turn.terminal = True                   # type: ignore[attr-defined]
        turn.direction = -s                    # phi' returns to 0 from the sign s
        # Tolerance scaled with the amplitude so tiny late swings keep their relative accuracy.
        atol = ATOL * min(1.0, max(abs(p0), 1e-10))
        sol = solve_ivp(rhs, (t0, t_end), [p0, 0.0], method="DOP853", rtol=RTOL, atol=atol,
                        dense_output=True, events=turn, max_step=max_step)
        if not sol.success:                    # pragma: no cover - DOP853 does not fail here
            raise RuntimeError(f"pendulum integration failed at t={t0}: {sol.message}")
        hit = sol.status == 1
        t1 = float(sol.t_events[0][0]) if hit else math.inf
        i0, i1 = np.searchsorted(ts, [t0, t1], side="left")
        if i1 > i0:                            # samples in [t0, t1), vectorised
            y = sol.sol(ts[i0:i1])
            phi[i0:i1], omega[i0:i1] = y[0], y[1]
            epsilon[i0:i1] = accel(y[0], y[1], s)
        if not hit:
            break
        p1 = float(sol.y_events[0][0][0])
        turning.append((t1, p1))
        if w0sq * abs(math.sin(p1)) <= d:      # sticks: gravity cannot beat dry friction
            stop_t = t1
        t0, p0, s = t1, p1, -s
    if stop_t is None and t0 >= t_end:         # the last turning point fell on t_end itself
        i0 = np.searchsorted(ts, t0, side="left")
        phi[i0:], omega[i0:], epsilon[i0:] = p0, 0.0, accel(p0, 0.0, s)
    stop_angle = None
    if stop_t is not None:
        stop_angle = turning[-1][1] if turning else phi0
        i0 = np.searchsorted(ts, stop_t, side="left")
        phi[i0:], omega[i0:], epsilon[i0:] = stop_angle, 0.0, 0.0
    if order is not None:                      # back to the caller's order
        for a in (phi, omega, epsilon):
            a[order] = a.copy()
    tp = np.array(turning, dtype=float).reshape(-1, 2)
    return Motion(phi, omega, epsilon, tp, stop_t, stop_angle)


@dataclass(eq=False)
class Truth:
    """What really happened in a simulated recording.

    Attributes
    ----------
    release_t : float
        Release time (s) = config.hold.
    stop_t : float or None
        Time the pendulum came to rest (s), None if it still swings at the end.
    stop_angle : float or None
        Angle at rest after the stop (rad).
    turning_points : ndarray, shape (n, 2)
        Time (s) and signed angle (rad) of every turning point after release (not the release
        point; including the final sticking point).
    t : ndarray
        Reported times of the kept samples (s), as in the Recording.
    t_true : ndarray
        True sampling instants of the kept samples (s).
    phi, omega, epsilon : ndarray
        True angle (rad), angular velocity (rad/s), angular acceleration (rad/s^2) there.
    spiked : ndarray of bool
        Which kept samples carry a spike.
    config : SimulationConfig
        The configuration simulated.
    """

    release_t: float
    stop_t: float | None
    stop_angle: float | None
    turning_points: np.ndarray
    t: np.ndarray
    t_true: np.ndarray
    phi: np.ndarray
    omega: np.ndarray
    epsilon: np.ndarray
    config: SimulationConfig
    spiked: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))

    def periods(self) -> list[dict[str, Any]]:
        """Period and exact log decrement of every same-side pair of turning points k, k+2.

        Returns
        -------
        list of dict
            ``t`` (first turning point, s), ``side`` ("left" for phi > 0, else "right"),
            ``period_s`` = t_{k+2} - t_k, ``delta_per_s`` = ln(|phi_{k+2}|/|phi_k|)/period.
        """
        out = []
        tp = self.turning_points
        for k in range(len(tp) - 2):
            (ta, pa), (tb, pb) = tp[k], tp[k + 2]
            if pa == 0.0 or pb == 0.0 or np.sign(pa) != np.sign(pb):
                continue
            period = float(tb - ta)
            out.append({"t": float(ta), "side": "left" if pa > 0 else "right",
                        "period_s": period,
                        "delta_per_s": math.log(abs(pb) / abs(pa)) / period})
        return out

    def to_json_dict(self, samples: bool = True) -> dict[str, Any]:
        """The truth as JSON-friendly data (angles in degrees).

        Parameters
        ----------
        samples : bool
            Include the per-sample arrays (``samples``: t, t_true, phi_deg, omega_rad_s,
            epsilon_rad_s2); they dominate the size.

        Returns
        -------
        dict
            release_t, release_angle_deg, stop_t, stop_angle_deg, turning_points [{t,
            angle_deg}], periods [{t, side, period_s, delta_per_s}], spike_t, samples, config.
        """
        d: dict[str, Any] = {
            "release_t": float(self.release_t),
            "release_angle_deg": float(self.config.phi0_deg),
            "stop_t": None if self.stop_t is None else float(self.stop_t),
            "stop_angle_deg": None if self.stop_angle is None
            else math.degrees(self.stop_angle),
            "turning_points": [{"t": float(tk), "angle_deg": math.degrees(pk)}
                               for tk, pk in self.turning_points],
            "periods": self.periods(),
            "spike_t": self.t[self.spiked].tolist() if len(self.spiked) else [],
        }
        if samples:
            d["samples"] = {"t": self.t.tolist(), "t_true": self.t_true.tolist(),
                            "phi_deg": np.degrees(self.phi).tolist(),
                            "omega_rad_s": self.omega.tolist(),
                            "epsilon_rad_s2": self.epsilon.tolist()}
        d["config"] = asdict(self.config)
        return d

    @classmethod
    def from_json_dict(cls, d: dict[str, Any]) -> "Truth":
        """Rebuild a Truth from :meth:`to_json_dict` output (missing sample arrays -> empty).

        Raises
        ------
        InputError
            If a key is missing or malformed.
        """
        try:
            config = SimulationConfig(**d["config"])
            tp = np.array([[p["t"], math.radians(p["angle_deg"])]
                           for p in d["turning_points"]], dtype=float).reshape(-1, 2)
            s = d.get("samples", {})
            t = np.asarray(s.get("t", []), dtype=float)
            n = len(t)

            def arr(key: str, scale: float = 1.0) -> np.ndarray:
                a = np.asarray(s[key], dtype=float) * scale if key in s else np.full(n, np.nan)
                if len(a) != n:
                    raise InputError(f"truth samples: {key} has {len(a)} values, t has {n}")
                return a
            spiked = np.isin(t, np.asarray(d.get("spike_t", []), dtype=float))
            return cls(release_t=float(d["release_t"]),
                       stop_t=None if d["stop_t"] is None else float(d["stop_t"]),
                       stop_angle=None if d.get("stop_angle_deg") is None
                       else math.radians(d["stop_angle_deg"]),
                       turning_points=tp, t=t, t_true=arr("t_true"),
                       phi=arr("phi_deg", math.pi / 180.0), omega=arr("omega_rad_s"),
                       epsilon=arr("epsilon_rad_s2"), config=config, spiked=spiked)
        except InputError:
            raise
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"truth data malformed: {type(exc).__name__}: {exc}") from None


def _lost_mask(n: int, loss: float, burst: float, rng: np.random.Generator) -> np.ndarray:
    """Boolean mask of lost samples: an alternating renewal process of kept runs and bursts.

    Burst lengths are geometric with mean ``burst``; kept runs geometric with mean
    burst*(1 - loss)/loss, so the expected lost fraction is ``loss``.
    """
    if loss <= 0.0 or n == 0:
        return np.zeros(n, dtype=bool)
    mean_kept = burst * (1.0 - loss) / loss    # >= 1, checked by SimulationConfig
    m = int(n / (mean_kept + burst)) + 16
    kept: list[np.ndarray] = []
    gone: list[np.ndarray] = []
    total = 0
    while total < n:                           # one round, rarely two
        kept.append(rng.geometric(1.0 / mean_kept, m))
        gone.append(rng.geometric(1.0 / burst, m))
        total += int(kept[-1].sum() + gone[-1].sum())
    ka, ga = np.concatenate(kept), np.concatenate(gone)
    ends = np.cumsum(ka + ga)                  # each cycle: a kept run, then a burst
    starts = ends - ga
    edges = np.bincount(np.minimum(starts, n), minlength=n + 1) \
        - np.bincount(np.minimum(ends, n), minlength=n + 1)
    return np.cumsum(edges)[:n] > 0


def _increasing(t: np.ndarray, gap: float) -> np.ndarray:
    """Sort ``t`` and push values up so that t[k] >= t[k-1] + gap (vectorised).

    With u_k = t_k - k*gap, the condition is u non-decreasing: u' = running max of u.
    """
    k = np.arange(len(t)) * gap
    return np.maximum.accumulate(np.sort(t) - k) + k


def simulate(config: SimulationConfig | None = None,
             progress: Progress | None = None) -> tuple[Recording, Truth]:
    """Simulate a recording of the pendulum and the sensor.

    Parameters
    ----------
    config : SimulationConfig, optional
        Default: ``SimulationConfig()`` (the paper's pendulum, noise-free).
    progress : callable, optional
        ``progress(done, total)`` while the motion is integrated (most of the work).

    Returns
    -------
    recording : Recording
        Reported times, a_t, a_n (m/s^2) of the kept samples, sample_rate = config.rate and
        meta with the configuration and what was injected.
    truth : Truth
        The true motion at the kept samples, the turning points, release and stop.

    Notes
    -----
    Timing: true instants are the nominal grid k/rate plus normal jitter, sorted (a sensor
    samples in order). Reported times are the true instants plus normal timestamp error; they
    are sorted (sample k gets the k-th smallest stamp, so no bias) and then pushed up where
    needed to keep them at least 1 us apart, so they stay strictly increasing also in a CSV
    with 7 decimals. Each random effect draws from its own stream spawned from
    ``SeedSequence(seed)``, so switching one effect on does not change the others.
    """
    cfg = SimulationConfig() if config is None else config
    cfg.validate()
    n, g = cfg.n_samples, cfg.g
    (r_jit, r_ts, r_vib, r_noise, r_spk, r_loss) = (
        np.random.default_rng(s) for s in np.random.SeedSequence(cfg.seed).spawn(6))
    k = np.arange(n)
    t_true = k / cfg.rate
    if cfg.jitter > 0:
        t_true = np.sort(t_true + r_jit.normal(0.0, cfg.jitter, n))
    t_rep = t_true + (r_ts.normal(0.0, cfg.timestamp_error, n) if cfg.timestamp_error > 0
                      else 0.0)
    motion = solve_motion(cfg, t_true, t_end=max(cfg.duration, float(t_true[-1])),
                          progress=progress)

    # True specific force a_t = r phi'' + g sin phi, a_n = r phi'^2 + g cos phi (docs/design.md §2).
    a_t, a_n = physics.specific_force(motion.phi, motion.omega, motion.epsilon, cfg.radius, g)
    # Mounting misalignment: sensor axes rotated by alpha in the swing plane.
    a_t, a_n = physics.turned_axes(a_t, a_n, math.radians(cfg.misalignment_deg))
    # Scale, bias and its linear drift over the recording.
    frac = k / (n - 1) if n > 1 else np.zeros(1)
    a_t = (1.0 + cfg.scale_t) * a_t + cfg.bias_t + cfg.bias_drift_t * frac
    a_n = (1.0 + cfg.scale_n) * a_n + cfg.bias_n + cfg.bias_drift_n * frac
    if cfg.vibration > 0:                      # structural vibration, random phase per axis
        ph = r_vib.uniform(0.0, 2.0 * math.pi, 2)
        w = 2.0 * math.pi * cfg.vibration_hz * t_true
        a_t = a_t + cfg.vibration * np.sin(w + ph[0])
        a_n = a_n + cfg.vibration * np.sin(w + ph[1])
    if cfg.noise > 0:
        a_t = a_t + r_noise.normal(0.0, cfg.noise, n)
        a_n = a_n + r_noise.normal(0.0, cfg.noise, n)
    spiked = np.zeros(n, dtype=bool)
    if cfg.spikes > 0:                         # isolated: drop a spike right after a spike
        hit = r_spk.random(n) < cfg.spikes
        spiked = hit.copy()
        spiked[1:] &= ~hit[:-1]
        idx = np.flatnonzero(spiked)
        size = cfg.spike_size * r_spk.uniform(0.5, 1.5, len(idx))
        size *= r_spk.choice([-1.0, 1.0], len(idx))
        on_t = r_spk.random(len(idx)) < 0.5
        a_t[idx[on_t]] += size[on_t]
        a_n[idx[~on_t]] += size[~on_t]
    if cfg.saturate:                           # ADIS16006 range +-5 g
        lim = ADIS_RANGE_G * g
        a_t, a_n = np.clip(a_t, -lim, lim), np.clip(a_n, -lim, lim)
    if cfg.quantize:                           # ADIS16006 LSB g/256
        lsb = g / ADIS_COUNTS_PER_G
        a_t, a_n = np.rint(a_t / lsb) * lsb, np.rint(a_n / lsb) * lsb

    lost = _lost_mask(n, cfg.loss, cfg.loss_burst, r_loss)
    keep = ~lost if lost.any() else slice(None)    # no copies when nothing is lost
    t_rep = _increasing(t_rep, MIN_TIMESTAMP_GAP)[keep]
    meta = {"source": "simulated", "format": "simulated", "g": g, "radius": cfg.radius,
            "config": asdict(cfg), "n_lost": int(lost.sum()),
            "n_spikes": int(spiked[keep].sum())}
    rec = Recording(t_rep, a_t[keep], a_n[keep], cfg.rate, meta)
    truth = Truth(release_t=float(cfg.hold), stop_t=motion.stop_t,
                  stop_angle=motion.stop_angle, turning_points=motion.turning_points,
                  t=t_rep, t_true=t_true[keep], phi=motion.phi[keep],
                  omega=motion.omega[keep], epsilon=motion.epsilon[keep], config=cfg,
                  spiked=spiked[keep])
    return rec, truth


def csv_writer(recording: Recording, counts: bool = False) -> Callable[[IO[str]], None]:
    """A writer of ``recording`` as CSV, for :func:`write_csv` or ``sinks.StagedOutputs``.

    Parameters
    ----------
    recording : Recording
    counts : bool
        False: header ``t,a_t,a_n`` (s, m/s^2; t with 7 decimals, accelerations %.6f).
        True: header ``t,x,y`` with ADIS16006 counts (integers) of a_t and a_n from
        :func:`physics.acceleration_to_counts`, using ``recording.meta["g"]`` if present.
    """
    if counts:
        g = float(recording.meta.get("g", STANDARD_GRAVITY))
        cols = [physics.acceleration_to_counts(a, g=g) for a in (recording.a_t, recording.a_n)]
        header, fmt = "t,x,y", "%.7f,%d,%d"
    else:
        cols = [recording.a_t, recording.a_n]
        header, fmt = "t,a_t,a_n", "%.7f,%.6f,%.6f"
    data = np.column_stack([recording.t, *cols])
    return lambda f: np.savetxt(f, data, fmt=fmt, header=header, comments="")


def write_csv(recording: Recording, path: str | os.PathLike, counts: bool = False) -> None:
    """Write a recording as CSV (see :func:`csv_writer`), atomically."""
    atomic_write(path, csv_writer(recording, counts))


def truth_writer(truth: Truth, samples: bool = True) -> Callable[[IO[str]], None]:
    """A writer of :meth:`Truth.to_json_dict` as JSON."""
    d = truth.to_json_dict(samples=samples)
    return lambda f: json.dump(d, f)


def save_truth(truth: Truth, path: str | os.PathLike, samples: bool = True) -> None:
    """Write :meth:`Truth.to_json_dict` as JSON, atomically (temp file + os.replace)."""
    atomic_write(path, truth_writer(truth, samples))


def load_truth(path: str | os.PathLike) -> Truth:
    """Read a truth file written by :func:`save_truth`.

    Raises
    ------
    InputError
        Naming the file if it is missing, not JSON or not a truth.
    """
    try:
        with open(path, encoding="utf-8") as f:
            d = json.load(f)
    except OSError as exc:
        raise InputError(f"{path}: cannot read truth file: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: line {exc.lineno}: not valid JSON: {exc.msg}") from None
    if not isinstance(d, dict):
        raise InputError(f"{path}: truth file must hold a JSON object")
    try:
        return Truth.from_json_dict(d)
    except (InputError, ParameterError) as exc:
        raise InputError(f"{path}: {exc}") from None
