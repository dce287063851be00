"""The equations of the pendulum and of the sensor, each in one place.

Conventions (docs/design.md §2): phi > 0 to the left; axis t tangential towards increasing
phi, axis n along the arm towards the pivot, so a_n = +g at rest. Angles are in radians
here; degrees only at the edges (readers, sinks, CLI).

Equation numbers refer to the MM Science Journal 2016 paper (DOI 10.17973/MMSJ.2016_10_201685).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

#: Standard gravity (m/s^2), used everywhere a value of g is needed by default.
STANDARD_GRAVITY = 9.80665

#: ADIS16006 output: 12-bit offset binary, 2048 counts at 0 g, 256 counts per g.
ADIS_ZERO_COUNT = 2048.0
ADIS_COUNTS_PER_G = 256.0
ADIS_MAX_COUNT = 4095
#: ADIS16006 measurement range (+-5 g).
ADIS_RANGE_G = 5.0


def specific_force(phi: ArrayLike, omega: ArrayLike, epsilon: ArrayLike, radius: float,
                   g: float = STANDARD_GRAVITY) -> tuple[np.ndarray, np.ndarray]:
    """Tangential and normal specific force at distance ``radius`` on a rigid arm.

    a_t = r*phi'' + g*sin(phi),  a_n = r*phi'^2 + g*cos(phi)  (docs/design.md §2, exact).
    """
    phi = np.asarray(phi, dtype=float)
    omega = np.asarray(omega, dtype=float)
    epsilon = np.asarray(epsilon, dtype=float)
    return radius * epsilon + g * np.sin(phi), radius * omega**2 + g * np.cos(phi)


def axes_turn(alpha: float) -> np.ndarray:
    """The matrix M of a sensor whose axes are turned by ``alpha`` (rad) in the swing plane,
    its readings M (a_t, a_n): [[cos(alpha), sin(alpha)], [-sin(alpha), cos(alpha)]]."""
    c, s = math.cos(alpha), math.sin(alpha)
    return np.array([[c, s], [-s, c]])


def turned_axes(a_t: ArrayLike, a_n: ArrayLike, alpha: float) -> tuple[np.ndarray, np.ndarray]:
    """What a sensor whose axes are turned by ``alpha`` (rad) in the swing plane reads of
    ``a_t, a_n`` (:func:`axes_turn`); a turn by -alpha undoes it."""
    (m00, m01), (m10, m11) = axes_turn(alpha).tolist()
    a_t = np.asarray(a_t, dtype=float)
    a_n = np.asarray(a_n, dtype=float)
    return m00 * a_t + m01 * a_n, m10 * a_t + m11 * a_n


def normal_rise(amplitude: float, ratio: float, g: float = STANDARD_GRAVITY) -> float:
    """How far a_n rises from a turning point of ``amplitude`` (rad) to the bottom, ``ratio``
    = r/L_eq: g cos(A) there (eq. 3), g + 2 (r/L_eq) g (1 - cos A) at the bottom (eq. 2 with
    the energy), so g (1 - cos A)(1 + 2 r/L_eq) (a float, for a loop's one at a time)."""
    return g * (1.0 - math.cos(amplitude)) * (1.0 + 2.0 * ratio)


def static_angle(a_t: ArrayLike, a_n: ArrayLike) -> np.ndarray:
    """Angle of an arm held still, phi = atan2(a_t, a_n) (eq. 1)."""
    return np.arctan2(a_t, a_n)


def bottom_angular_velocity(a_n: ArrayLike, radius: float,
                            g: float = STANDARD_GRAVITY) -> np.ndarray:
    """Magnitude of phi' at the bottom of the swing, sqrt((a_n - g)/r) (eq. 2).

    Readings below g (noise) give 0.
    """
    a_n = np.asarray(a_n, dtype=float)
    return np.sqrt(np.clip(a_n - g, 0.0, None) / radius)


def turning_point_amplitude(a_n: ArrayLike, g: float = STANDARD_GRAVITY) -> np.ndarray:
    """Magnitude of the angle at a turning point, arccos(a_n/g) (eq. 3), clipped to [0, pi]."""
    return np.arccos(np.clip(np.asarray(a_n, dtype=float) / g, -1.0, 1.0))


def angular_frequency(period: ArrayLike) -> np.ndarray:
    """Damped angular frequency omega1 = 2*pi/T (eq. 4)."""
    return 2.0 * np.pi / np.asarray(period, dtype=float)


def damping_paper(phi1: ArrayLike, phi2: ArrayLike, period: ArrayLike) -> np.ndarray:
    """The paper's damping coefficient, ln(1 - (phi1 - phi2)/phi2)/T (eq. 5).

    ``phi1`` and ``phi2`` are two successive amplitudes of the same side, one period apart.
    A first-order approximation of :func:`damping_exact`; negative for a decaying swing.
    """
    phi1 = np.abs(np.asarray(phi1, dtype=float))
    phi2 = np.abs(np.asarray(phi2, dtype=float))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.log(1.0 - (phi1 - phi2) / phi2) / np.asarray(period, dtype=float)


def damping_exact(phi1: ArrayLike, phi2: ArrayLike, period: ArrayLike) -> np.ndarray:
    """Logarithmic decrement per second, ln(phi2/phi1)/T: exact for exponential decay."""
    phi1 = np.abs(np.asarray(phi1, dtype=float))
    phi2 = np.abs(np.asarray(phi2, dtype=float))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.log(phi2 / phi1) / np.asarray(period, dtype=float)


def bend_basis(s: ArrayLike) -> np.ndarray:
    """The bend of a sensor's offset drift over the recording's normalised time s (-1 .. 1):
    s^2 - 1/3, whose mean over it is 0 and which is orthogonal to s (the sensor model's
    offsets b + d s + c (s^2 - 1/3))."""
    return s * s - 1.0 / 3.0


def damped_course(tau: ArrayLike, amplitude: ArrayLike, omega1: ArrayLike,
                  delta: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Predicted course after a turning point: phi, phi', phi'' at times ``tau`` after it.

    phi(tau) = phi_m * exp(delta*tau) * cos(omega1*tau)  (the paper's mode 1 model);
    the derivatives are analytic. The parameters may be arrays like ``tau`` (a course of
    several turning points at once).
    """
    tau = np.asarray(tau, dtype=float)
    e = amplitude * np.exp(delta * tau)
    c = np.cos(omega1 * tau)
    s = np.sin(omega1 * tau)
    phi = e * c
    omega = e * (delta * c - omega1 * s)
    epsilon = e * ((delta * delta - omega1 * omega1) * c - 2.0 * delta * omega1 * s)
    return phi, omega, epsilon


def predicted_next_amplitude(amplitude: float, period: float, delta: float) -> float:
    """The next (opposite-side) amplitude, half a period after ``amplitude``.

    phi_maxP = phi_m * exp(delta*T/2) * cos(pi) -- the damped course at tau = T/2.
    """
    return -amplitude * math.exp(delta * period / 2.0)


def prediction_error(predicted: ArrayLike, measured: ArrayLike) -> np.ndarray:
    """Prediction error dphi = phi_maxP - phi_maxS (eq. 6)."""
    return np.asarray(predicted, dtype=float) - np.asarray(measured, dtype=float)


def exact_period_factor(amplitude: ArrayLike) -> np.ndarray:
    """T/T0 of the undamped pendulum at amplitude ``amplitude`` (rad), to any amplitude
    below the top: 2 K(sin^2(A/2)) / pi = 1 / AGM(1, cos(A/2)) (the arithmetic-geometric
    mean, which K is; NaN past the top)."""
    a = np.asarray(amplitude, dtype=float)
    x, y = np.ones_like(a), np.cos(np.abs(a) / 2.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        y = np.where(y >= 0.0, y, np.nan)
        for _ in range(12):                 # quadratic convergence: 6 steps at 179 deg
            x, y = 0.5 * (x + y), np.sqrt(x * y)
        return 1.0 / x


def period_amplitude_factor(amplitude: ArrayLike) -> np.ndarray:
    """T/T0 of the undamped pendulum at amplitude ``amplitude`` (rad).

    1 + phi0^2/16 + 11*phi0^4/3072 (series of the complete elliptic integral).
    """
    a = np.asarray(amplitude, dtype=float)
    return 1.0 + a**2 / 16.0 + 11.0 * a**4 / 3072.0


def gravity_from_length(length: float, period0: float,
                        period0_se: float | None = None) -> tuple[float, float | None]:
    """g = L (2 pi / T0)^2 from a measured length and the small-amplitude period, with its
    standard error from that of T0 (the length taken as exact): se_g = 2 g se_T0 / T0."""
    g = length * (2.0 * math.pi / period0) ** 2
    return g, (None if period0_se is None else 2.0 * g * period0_se / period0)


def damping_figures(delta: float, period: float, delta_se: float | None = None,
                    period_se: float | None = None) -> dict[str, float | None]:
    """The damping figures people quote, from delta (1/s, < 0 for a decay) and the period.

    - logarithmic decrement per period: Lambda = -delta T;
    - damping ratio: zeta = Lambda / sqrt(4 pi^2 + Lambda^2) (exact for viscous damping);
    - quality factor: Q = 1 / (2 zeta);
    - decay time: tau = -1 / delta.

    Each with its standard error by linear propagation (None without ``delta_se``).
    """
    lam = -delta * period
    root = math.sqrt(4.0 * math.pi ** 2 + lam ** 2)
    zeta = lam / root
    out: dict[str, float | None] = {
        "log_decrement": lam, "damping_ratio": zeta,
        "quality_factor": 1.0 / (2.0 * zeta) if zeta else math.inf,
        "tau_s": -1.0 / delta if delta else math.inf,
        "log_decrement_se": None, "damping_ratio_se": None, "quality_factor_se": None,
        "tau_se_s": None}
    if delta_se is not None:
        lam_se = math.hypot(period * delta_se, delta * (period_se or 0.0))
        zeta_se = 4.0 * math.pi ** 2 / root ** 3 * lam_se                # d zeta / d Lambda
        out.update(log_decrement_se=lam_se, damping_ratio_se=zeta_se,
                   quality_factor_se=zeta_se / (2.0 * zeta ** 2) if zeta else None,
                   tau_se_s=delta_se / delta ** 2 if delta else None)
    return out


def equivalent_length(omega0: ArrayLike, g: float = STANDARD_GRAVITY) -> np.ndarray:
    """Equivalent length of a physical pendulum, L_eq = g/omega0^2."""
    return g / np.asarray(omega0, dtype=float) ** 2


def tangential_at_turn(phi, radius: float, length_eq: float, g: float = STANDARD_GRAVITY):
    """a_t at a turning point at angle ``phi``: g sin(phi) (1 - r/L_eq) (docs/design.md §2)."""
    return g * np.sin(phi) * (1.0 - radius / length_eq)


def tangential_sign(radius: float, length_eq: float) -> int:
    """Sign linking a_t at a turning point to the side: sign(1 - r/L_eq) (docs/design.md §2).

    At a turning point a_t = g*sin(phi)*(1 - r/L_eq), so phi has the sign of a_t times this.
    -1 for the paper's pendulum (sensor beyond the centre of oscillation).
    """
    return 1 if radius < length_eq else -1


def counts_to_acceleration(counts: ArrayLike, offset: float = ADIS_ZERO_COUNT,
                           counts_per_g: float = ADIS_COUNTS_PER_G,
                           g: float = STANDARD_GRAVITY) -> np.ndarray:
    """ADIS16006 counts to m/s^2: (counts - offset)/counts_per_g * g."""
    return (np.asarray(counts, dtype=float) - offset) / counts_per_g * g


def acceleration_to_counts(a: ArrayLike, offset: float = ADIS_ZERO_COUNT,
                           counts_per_g: float = ADIS_COUNTS_PER_G,
                           g: float = STANDARD_GRAVITY) -> np.ndarray:
    """m/s^2 to ADIS16006 counts, rounded and clipped to the 12-bit range."""
    c = np.rint(np.asarray(a, dtype=float) / g * counts_per_g + offset)
    return np.clip(c, 0, ADIS_MAX_COUNT).astype(np.int64)
