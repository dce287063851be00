"""The angle at every sample as it arrives, from the identified motion: an extended Kalman
filter over the state x = (phi, phi') (docs/design.md §2, §3; issue 13).

Process model, between two sample times (any interval: irregular samples and gaps), the
equation of motion of the identification (:class:`~pendulum_id.methods.eomfit.motion.DampingLaw`)::

    phi'' = -omega0^2 sin(phi) - 2 b phi' - c phi'|phi'| - mu sign(phi')          (EOM)

integrated by classical Runge-Kutta steps (at most :data:`MAX_STEP_PERIODS` of a period
each), with white noise of spectral density ``q`` on phi'' for the model's error.

Measurement model, the readings of the fitted sensor for the specific force of that motion::

    f_t = r phi'' + g sin(phi),  f_n = r phi'^2 + g cos(phi)          (docs/design.md §2, eq. 1-3)
    y = M f + b + d s(t)                                             (fit.SensorModel.apply)

with s(t) held at -1 and 1 outside the span the parameters were fitted on (the offsets at
its ends: a drift's slope fitted over a minute is not carried on).

with the residual noise of each channel (``FitState.sigma``, per raw sample) as its standard
deviation. The parameters come from a fit (:class:`~pendulum_id.methods.eomfit.fit.FitState`)
and may be replaced while the filter runs (:meth:`AngleTracker.set_parameters`): the state
and its covariance stay.

One update code for a whole recording in one call and for blocks as a live link delivers
them (:meth:`AngleTracker.update`); the same samples give the same rows however they are
split. The loop is per sample with scalar math (``math``, not numpy on scalars): a few
microseconds a sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pendulum_id.methods.eomfit.fit import FitState

__all__ = ["AngleTracker", "TrackerParameters", "TrackedTurn", "MAX_STEP_PERIODS"]

#: Longest Runge-Kutta step of the process model, in periods of the small swing (a gap in
#: the samples is crossed in steps this long).
MAX_STEP_PERIODS = 0.02
#: Default process noise: standard deviation of the model's error on phi'', relative to
#: omega0^2 (rad/s^2 per rad), as a white noise density per sqrt(s).
PROCESS_NOISE = 2e-4
#: Two turning points closer than this (in periods) are one (a jitter of phi' around zero).
MIN_TURN_PERIODS = 0.25
#: :attr:`AngleTracker.turns` keeps the newest TURNS_KEPT to 2 TURNS_KEPT turning points.
TURNS_KEPT = 1000


@dataclass(frozen=True)
class TrackerParameters:
    """What the filter needs of an identification, as plain floats.

    ``m``: the sensor's gains and cross-talk (row major m_tt, m_tn, m_nt, m_nn), ``b``,
    ``d`` and ``c`` its offsets, their drift and its bend over s(t) = (t - t_mid)/t_half
    (b + d s + c (s^2 - 1/3)), ``sigma`` the noise of each channel (m/s^2); ``viscous``,
    ``quadratic``, ``dry`` the damping law.
    """

    w02: float
    viscous: float
    quadratic: float
    dry: float
    radius: float
    g: float
    m: tuple[float, float, float, float]
    b: tuple[float, float]
    d: tuple[float, float]
    t_mid: float
    t_half: float
    sigma: tuple[float, float]
    c: tuple[float, float] = (0.0, 0.0)

    @classmethod
    def from_fit(cls, state: FitState) -> "TrackerParameters":
        """The parameters of a fit state (omega0^2, law, sensor model, radius, g, sigma)."""
        s, law = state.sensor, state.law
        return cls(float(state.w02), float(law.viscous), float(law.quadratic), float(law.dry),
                   float(state.radius), float(state.g),
                   tuple(float(x) for x in s.m.ravel()), (float(s.b[0]), float(s.b[1])),
                   (float(s.d[0]), float(s.d[1])), float(s.t_mid), float(s.t_half),
                   (float(state.sigma[0]), float(state.sigma[1])),
                   (float(s.c[0]), float(s.c[1])))

    @classmethod
    def ideal_sensor(cls, w02: float, viscous: float, radius: float, g: float,
                     sigma: tuple[float, float]) -> "TrackerParameters":
        """A first guess before any fit (from the coarse pass): viscous damping only and an
        ideal sensor (M = I, no offsets)."""
        return cls(float(w02), float(viscous), 0.0, 0.0, float(radius), float(g),
                   (1.0, 0.0, 0.0, 1.0), (0.0, 0.0), (0.0, 0.0), 0.0, 1.0,
                   (float(sigma[0]), float(sigma[1])))

    @property
    def period0(self) -> float:
        """The small-swing period 2 pi/omega0 (s)."""
        return 2.0 * math.pi / math.sqrt(self.w02)


@dataclass(frozen=True)
class TrackedTurn:
    """A turning point the filter passed (phi' crossing zero): time (s) and angle (rad)."""

    t: float
    angle: float


class AngleTracker:
    """Extended Kalman filter of (phi, phi') through the identified motion and sensor.

    Parameters
    ----------
    params : TrackerParameters or FitState
        The identification (a fit state is converted by :meth:`TrackerParameters.from_fit`).
    t0 : float
        The time of the initial state (s).
    phi0, omega0 : float
        The initial state (rad, rad/s).
    sd_phi0, sd_omega0 : float
        Its standard deviations (rad, rad/s).
    process_noise : float, optional
        Standard deviation density of the model error on phi'' (rad/s^2/sqrt(s)); default
        :data:`PROCESS_NOISE` times omega0^2.

    Examples
    --------
    >>> tr = AngleTracker(fit_state, t0=t_turn, phi0=amp, omega0=0.0)   # doctest: +SKIP
    >>> phi, omega, eps = tr.update(t, a_t, a_n)                         # doctest: +SKIP
    """

    def __init__(self, params: TrackerParameters | FitState, t0: float, phi0: float,
                 omega0: float, sd_phi0: float = math.radians(0.1),
                 sd_omega0: float | None = None, process_noise: float | None = None) -> None:
        self.t = float(t0)
        self.phi = float(phi0)
        self.omega = float(omega0)
        self.start = (self.t, self.phi, self.omega)     # the initial state
        self.set_parameters(params, process_noise)
        if sd_omega0 is None:
            sd_omega0 = sd_phi0 * math.sqrt(self.params.w02)
        self.p11, self.p12, self.p22 = sd_phi0 ** 2, 0.0, sd_omega0 ** 2
        self.turns: list[TrackedTurn] = []
        self.samples = 0

    def set_parameters(self, params: TrackerParameters | FitState,
                       process_noise: float | None = None) -> None:
        """Use a new identification from now on (and ``process_noise``, see the class; the
        default for these parameters if None); the state and its covariance stay."""
        if isinstance(params, FitState):
            params = TrackerParameters.from_fit(params)
        self.params = params
        self.q = (process_noise if process_noise is not None
                  else PROCESS_NOISE * params.w02) ** 2
        self._h_max = MAX_STEP_PERIODS * params.period0

    @property
    def epsilon(self) -> float:
        """phi'' of the current state by the equation of motion (rad/s^2)."""
        pr = self.params
        w = self.omega
        return (-pr.w02 * math.sin(self.phi) - 2.0 * pr.viscous * w
                - pr.quadratic * w * abs(w) - pr.dry * ((w > 0) - (w < 0)))

    def update(self, t: np.ndarray, y_t: np.ndarray,
               y_n: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Filter the samples ``t, y_t, y_n`` (s, m/s^2, m/s^2; t increasing, after the
        current time): phi, phi', phi'' (rad, rad/s, rad/s^2) after each sample.

        A sample at or before the current time is filtered without propagation. Turning
        points passed are appended to :attr:`turns` (the newest :data:`TURNS_KEPT` and more
        are kept).
        """
        n = len(t)
        out_p, out_w, out_e = [0.0] * n, [0.0] * n, [0.0] * n
        pr = self.params
        w02, bv, cq, mu = pr.w02, 2.0 * pr.viscous, pr.quadratic, pr.dry
        r, g = pr.radius, pr.g
        m00, m01, m10, m11 = pr.m
        b0, b1 = pr.b
        d0, d1 = pr.d
        c0, c1 = pr.c
        t_mid, inv_half = pr.t_mid, 1.0 / pr.t_half
        r_t, r_n = pr.sigma[0] ** 2, pr.sigma[1] ** 2
        q, h_max = self.q, self._h_max
        min_turn = MIN_TURN_PERIODS * pr.period0
        sin, cos = math.sin, math.cos
        tk, p, w = self.t, self.phi, self.omega
        p11, p12, p22 = self.p11, self.p12, self.p22
        last_turn = self.turns[-1].t if self.turns else -math.inf
        turns = self.turns

        def acc(p: float, w: float, s: float) -> float:
            # phi'' by the equation of motion (EOM), s the sign of phi' (dry friction)
            return -w02 * sin(p) - bv * w - cq * w * abs(w) - mu * s

        for i, (ti, yt, yn) in enumerate(zip(t.tolist(), y_t.tolist(), y_n.tolist())):
            dt = ti - tk
            w_prev, p_prev, t_prev = w, p, tk
            if dt > 0.0:
                # -- propagation (EOM) in steps of at most h_max, and the covariance with
                #    the linearised flow: Phi = I + A h + A^2 h^2/2, A = [[0, 1], [a_p, a_w]]
                steps = 1 if dt <= h_max else int(math.ceil(dt / h_max))
                h = dt / steps
                for _ in range(steps):
                    s = (w > 0.0) - (w < 0.0)
                    k1p, k1w = w, acc(p, w, s)
                    w2 = w + 0.5 * h * k1w
                    k2w = acc(p + 0.5 * h * k1p, w2, s)
                    w3 = w + 0.5 * h * k2w
                    k3w = acc(p + 0.5 * h * w2, w3, s)
                    w4 = w + h * k3w
                    k4w = acc(p + h * w3, w4, s)
                    a_p = -w02 * cos(p)
                    a_w = -bv - 2.0 * cq * abs(w)
                    p = p + h / 6.0 * (k1p + 2.0 * w2 + 2.0 * w3 + w4)
                    w = w + h / 6.0 * (k1w + 2.0 * k2w + 2.0 * k3w + k4w)
                    hh = 0.5 * h * h
                    f11 = 1.0 + a_p * hh
                    f12 = h + a_w * hh
                    f21 = a_p * h + a_w * a_p * hh
                    f22 = 1.0 + a_w * h + (a_p + a_w * a_w) * hh
                    # P = Phi P Phi' + Q, Q = q [[h^3/3, h^2/2], [h^2/2, h]]
                    u11 = f11 * p11 + f12 * p12
                    u12 = f11 * p12 + f12 * p22
                    u21 = f21 * p11 + f22 * p12
                    u22 = f21 * p12 + f22 * p22
                    p11 = u11 * f11 + u12 * f12 + q * h * h * h / 3.0
                    p12 = u11 * f21 + u12 * f22 + q * hh
                    p22 = u21 * f21 + u22 * f22 + q * h
                tk = ti
            # -- measurement: the model readings (eq. 1-3 through the sensor model) and
            #    their Jacobian H = M df/dx
            s = (w > 0.0) - (w < 0.0)
            sp, cp = sin(p), cos(p)
            e = -w02 * sp - bv * w - cq * w * abs(w) - mu * s
            f_t = r * e + g * sp
            f_n = r * w * w + g * cp
            # the drift's s(t), held at the fitted span's ends: a slope of a minute's fit
            # carried minutes on is its error times as many minutes
            sd = (ti - t_mid) * inv_half
            sd = 1.0 if sd > 1.0 else (-1.0 if sd < -1.0 else sd)
            ud = sd * sd - 1.0 / 3.0         # physics.bend_basis, inline in this loop
            v_t = yt - (m00 * f_t + m01 * f_n + b0 + d0 * sd + c0 * ud)
            v_n = yn - (m10 * f_t + m11 * f_n + b1 + d1 * sd + c1 * ud)
            dtp = (g - r * w02) * cp            # d f_t / d phi
            dtw = -r * (bv + 2.0 * cq * abs(w))  # d f_t / d phi'
            dnp = -g * sp                       # d f_n / d phi
            dnw = 2.0 * r * w                   # d f_n / d phi'
            h11, h12 = m00 * dtp + m01 * dnp, m00 * dtw + m01 * dnw
            h21, h22 = m10 * dtp + m11 * dnp, m10 * dtw + m11 * dnw
            # PH' (2x2) and S = H P H' + R
            a11 = p11 * h11 + p12 * h12
            a21 = p12 * h11 + p22 * h12
            a12 = p11 * h21 + p12 * h22
            a22 = p12 * h21 + p22 * h22
            s11 = h11 * a11 + h12 * a21 + r_t
            s12 = h11 * a12 + h12 * a22
            s22 = h21 * a12 + h22 * a22 + r_n
            det = s11 * s22 - s12 * s12
            i11, i12, i22 = s22 / det, -s12 / det, s11 / det
            # K = P H' S^-1; x += K v; P -= K S K' (= K H P)
            k11 = a11 * i11 + a12 * i12
            k12 = a11 * i12 + a12 * i22
            k21 = a21 * i11 + a22 * i12
            k22 = a21 * i12 + a22 * i22
            p = p + k11 * v_t + k12 * v_n
            w = w + k21 * v_t + k22 * v_n
            if not -math.pi < p <= math.pi:
                # the readings are 2 pi periodic in phi (eq. 1-3): a filter that slipped a
                # turn reads the same swing, the angle is told in (-180, 180] deg
                p = math.remainder(p, 2.0 * math.pi)
            p11 = p11 - (k11 * a11 + k12 * a12)
            p12 = p12 - (k11 * a21 + k12 * a22)
            p22 = p22 - (k21 * a21 + k22 * a22)
            e = acc(p, w, (w > 0.0) - (w < 0.0))
            out_p[i], out_w[i], out_e[i] = p, w, e
            # -- a turning point: phi' crossed zero, the time and angle interpolated
            if (w_prev > 0.0) != (w > 0.0) and w_prev != 0.0 and ti > t_prev:
                f = w_prev / (w_prev - w)
                tt = t_prev + f * (ti - t_prev)
                if tt - last_turn >= min_turn:
                    turns.append(TrackedTurn(tt, p_prev + f * (p - p_prev)))
                    last_turn = tt
        self.t, self.phi, self.omega = tk, p, w
        self.p11, self.p12, self.p22 = p11, p12, p22
        self.samples += n
        if len(turns) > 2 * TURNS_KEPT:
            del turns[:-TURNS_KEPT]
        return np.array(out_p), np.array(out_w), np.array(out_e)

    @property
    def sd_phi(self) -> float:
        """The standard deviation of phi the filter gives itself (rad)."""
        return math.sqrt(max(self.p11, 0.0))
