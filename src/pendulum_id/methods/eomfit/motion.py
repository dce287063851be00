"""The equation of motion, integrated for many half swings at once.

    phi'' = -omega0^2 sin(phi) - 2*b*phi' - c*phi'*|phi'| - mu*sign(phi')

(viscous b, quadratic air drag c, dry friction mu). Each window of the improved method is
modelled by the swing through one turning point: phi(t_k) = A_k, phi'(t_k) = 0, integrated
forward and backward in time. A fixed-step RK4 over all windows at once (numpy arrays of one
entry per window) is fast enough for an hour of data; the course at the sample times comes
from cubic Hermite interpolation of (phi, phi') on that grid. Under dry friction phi'' steps at
each turning point: the integration step that reaches one goes on from the turn with the new
sign, and the interpolation in that step runs from the turn itself on either side.

When a half swing reaches the next turning point it either goes on, or is held there: by dry
friction (omega0^2 |sin phi| <= mu) or because the arm was held before release (the backward
half of the first swing).
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass

import numpy as np

from pendulum_id.core.physics import STANDARD_GRAVITY, specific_force


@dataclass(frozen=True)
class DampingLaw:
    """Damping coefficients: viscous b (1/s), quadratic c (1/rad), dry mu (rad/s^2).

    For :func:`integrate_half_swings` the coefficients may be arrays, one entry per half
    swing (:func:`stack_laws`); everything else takes numbers.
    """

    viscous: float = 0.0
    quadratic: float = 0.0
    dry: float = 0.0

    def acceleration(self, phi, omega, w02, s, sin_phi=None):
        """phi'' for state (phi, omega) moving with sign ``s`` of omega (dry friction);
        ``sin_phi``: sin(phi) where the caller has it already."""
        a = -w02 * (np.sin(phi) if sin_phi is None else sin_phi)
        if np.any(self.viscous):
            a = a - (2.0 * self.viscous) * omega
        if np.any(self.quadratic):
            a = a - self.quadratic * omega * np.abs(omega)
        if np.any(self.dry):
            a = a - self.dry * s
        return a


def stack_laws(laws: list[DampingLaw], k: int) -> DampingLaw:
    """Several laws as one for :func:`integrate_half_swings`: coefficient arrays of
    ``len(laws) * k`` entries, half swings i*k .. (i+1)*k - 1 under ``laws[i]`` (one law is
    returned as it is).

    A half swing integrates to the same numbers as under its own law alone: a term that some
    other half swing's law has enters with the coefficient 0, which adds exactly 0.
    """
    if len(laws) == 1:
        return laws[0]
    return DampingLaw(*(np.repeat(np.array([getattr(law, f) for law in laws], float), k)
                        for f in ("viscous", "quadratic", "dry")))


def _law_rows(law: DampingLaw, idx: np.ndarray) -> DampingLaw:
    """The law of the half swings ``idx`` (a law of numbers as it is)."""
    return DampingLaw(*(v[idx] if np.ndim(v) else v
                        for v in (law.viscous, law.quadratic, law.dry)))


def strong_dry(law: DampingLaw, w02: float) -> bool:
    """Whether dry friction takes more than 0.05 deg a half swing (2 mu / omega0^2): enough for
    its steps of phi'' at the turning points to need care in the fit."""
    return 2.0 * law.dry / w02 > math.radians(0.05)


def held_by_friction(law: DampingLaw, w02: float, amp: np.ndarray) -> np.ndarray:
    """Whether dry friction holds the arm at a turning point of amplitude ``amp`` (rad): the
    pull back, omega0^2 |sin A|, no more than the friction mu. A chain of turning points
    followed by the motion ends there."""
    return law.dry >= w02 * np.abs(np.sin(amp))


#: The arithmetic-geometric mean of :func:`ellipk` stops once its two means agree to this
#: (relative): the next mean is then within (a - b)^2 / (8 a) of the limit, below round-off.
AGM_TOL = 1e-9
#: At most this many of its iterations (it converges quadratically: 3 for m = 0.3, 5 for
#: m = 0.995, the largest amplitude the fit integrates, 7 for the largest m below 1).
AGM_MAX_ITER = 40


def ellipk(m) -> np.ndarray:
    """The complete elliptic integral of the first kind, K(m) = pi / (2 AGM(1, sqrt(1 - m))).

    ``m`` = k^2 <= 1 (K(1) = inf, NaN above 1), as ``scipy.special.ellipk``, within a few
    units of round-off of it: numpy alone, where scipy.special costs 0.3 s and more to import.
    """
    m = np.asarray(m, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        a = np.ones_like(m)
        b = np.sqrt(1.0 - m)
        for _ in range(AGM_MAX_ITER):
            # each entry stops on its own (the same m, the same K, whatever the array holds
            # besides); NaN never compares greater, so a NaN m stops at once
            going = np.abs(a - b) > AGM_TOL * a
            if not going.any():
                break
            a, b = np.where(going, 0.5 * (a + b), a), np.where(going, np.sqrt(a * b), b)
        # 2 AGM = a + b at convergence; AGM(1, 0) = 0: K(1) = inf
        return np.where(m == 1.0, np.inf, np.pi / (a + b))


def period_of(amplitude: float, omega0: float) -> float:
    """:func:`period_at_amplitude` of one amplitude, on Python floats: the same operations,
    the same number to a few units of round-off (numpy's sine may differ from the C
    library's in the last bit), without numpy's cost per call (a chain of thousands of
    turning points asks for one at a time)."""
    m = math.sin(float(amplitude) / 2.0) ** 2
    if not m <= 1.0:
        return math.nan
    if m == 1.0:
        return math.inf
    a, b = 1.0, math.sqrt(1.0 - m)
    for _ in range(AGM_MAX_ITER):
        if not abs(a - b) > AGM_TOL * a:
            break
        a, b = 0.5 * (a + b), math.sqrt(a * b)
    return 4.0 * (math.pi / (a + b)) / omega0


def period_at_amplitude(amplitude, omega0: float) -> np.ndarray:
    """Undamped period of the pendulum at amplitude ``amplitude`` (rad): 4 K(sin^2(A/2))/omega0."""
    m = np.sin(np.asarray(amplitude, dtype=float) / 2.0) ** 2
    return 4.0 * ellipk(m) / omega0


@dataclass
class HalfSwings:
    """Grids of phi and phi' for K half swings, at tau = direction * h * j, j = 0..n."""

    phi: np.ndarray          # (K, n+1)
    omega: np.ndarray        # (K, n+1)
    h: float
    direction: np.ndarray    # (K,) +1 forward, -1 backward in time
    w02: np.ndarray          # (K,) omega0^2 of each half swing
    s0: np.ndarray           # (K,) sign of phi' on the half swing
    tau_turn: np.ndarray     # (K,) |tau| of the next turning point (inf if not reached)
    phi_turn: np.ndarray     # (K,) angle at that turning point
    held: np.ndarray         # (K,) held there (dry friction or before release)
    #: (K, n+1) phi'' at the grid points as the integration had it (with the sign of phi' it
    #: had there): without dry friction the law's phi'' there whatever the sign
    acc: np.ndarray | None = None
    #: Under dry friction (a law of numbers), phi'' at the grid points with the sign of phi'
    #: before the turn (s0) and after it (-s0): (K, n+1) each, the law's numbers there for
    #: :func:`evaluate`, whose samples take the sign of their own side of the turn
    acc_sign: tuple[np.ndarray, np.ndarray] | None = None

    def rows(self, sel) -> "HalfSwings":
        """The half swings ``sel`` (a slice or an index array) of these."""
        signs = None if self.acc_sign is None else tuple(a[sel] for a in self.acc_sign)
        return HalfSwings(self.phi[sel], self.omega[sel], self.h, self.direction[sel],
                          self.w02[sel], self.s0[sel], self.tau_turn[sel], self.phi_turn[sel],
                          self.held[sel], None if self.acc is None else self.acc[sel], signs)


def _rk4_step(p, w, dt, w02, s, law: DampingLaw):
    """One classical Runge-Kutta step of (phi, phi') over ``dt`` with the sign ``s`` of phi'."""
    acc = law.acceleration
    k1p, k1w = w, acc(p, w, w02, s)
    p2, w2 = p + 0.5 * dt * k1p, w + 0.5 * dt * k1w
    k2p, k2w = w2, acc(p2, w2, w02, s)
    p3, w3 = p + 0.5 * dt * k2p, w + 0.5 * dt * k2w
    k3p, k3w = w3, acc(p3, w3, w02, s)
    p4, w4 = p + dt * k3p, w + dt * k3w
    k4p, k4w = w4, acc(p4, w4, w02, s)
    return (p + dt / 6.0 * (k1p + 2 * k2p + 2 * k3p + k4p),
            w + dt / 6.0 * (k1w + 2 * k2w + 2 * k3w + k4w))


def _stepper(law: DampingLaw, w02: np.ndarray, dt: np.ndarray):
    """:func:`_rk4_step` for fixed ``w02`` and ``dt`` arrays, in as few numpy calls as it takes
    (the integration's cost is the calls per step, not the elements): the same operations in
    the same order, so the same numbers.

    The returned ``step(cur, nxt, s)`` takes the state in ``cur`` (3, K) = (phi, phi', -),
    puts phi'' there, and the state one step on in ``nxt[:2]``. Each stage is held as
    (phi, phi', phi'') in one (3, K) array, so its rows 0-1 are the stage's state and rows
    1-2 its derivative (phi', phi''): the stages and the final sum run on both at once.
    """
    nw, hdt, d6 = -w02, 0.5 * dt, dt / 6.0
    b2, c, mu = 2.0 * law.viscous, law.quadratic, law.dry
    use_b2, use_c, use_mu = bool(np.any(b2)), bool(np.any(c)), bool(np.any(mu))
    K = len(w02)
    z2, z3, z4 = np.empty((3, K)), np.empty((3, K)), np.empty((3, K))
    t1, t2 = np.empty((2, K)), np.empty((2, K))

    def acc(z, s):
        # z[2] = phi'' at (z[0], z[1]): -omega0^2 sin(phi) - 2 b phi' - c phi' |phi'| - mu s
        a, p, w = z[2], z[0], z[1]
        np.multiply(nw, np.sin(p), out=a)
        if use_b2:
            np.subtract(a, b2 * w, out=a)
        if use_c:
            np.subtract(a, c * w * np.abs(w), out=a)
        if use_mu:
            np.subtract(a, mu * s, out=a)

    def stage(z, y, f, k, s):
        # z[:2] = y + f k, then its phi''
        np.multiply(f, k, out=t1)
        np.add(y, t1, out=z[:2])
        acc(z, s)

    def step(cur, nxt, s):
        y = cur[:2]
        acc(cur, s)
        stage(z2, y, hdt, cur[1:], s)
        stage(z3, y, hdt, z2[1:], s)
        stage(z4, y, dt, z3[1:], s)
        # y + dt/6 (k1 + 2 k2 + 2 k3 + k4), k_i = (phi', phi'') of stage i
        np.multiply(2, z2[1:], out=t1)
        np.add(cur[1:], t1, out=t1)
        np.multiply(2, z3[1:], out=t2)
        np.add(t1, t2, out=t1)
        np.add(t1, z4[1:], out=t1)
        np.multiply(d6, t1, out=t1)
        np.add(y, t1, out=nxt[:2])

    return step, acc


def integrate_half_swings(amplitude: np.ndarray, direction, w02, law: DampingLaw,
                          h: float, n: int, hold: np.ndarray | None = None,
                          until_turn: bool = False) -> HalfSwings:
    """Integrate K half swings from (A_k, 0) for ``n`` steps of ``h`` in time ``direction``.

    Parameters
    ----------
    amplitude : ndarray (K,)
        The angle at the turning point, tau = 0 (rad).
    direction : {1, -1} or ndarray (K,) of them
        Forward or backward in time (per half swing).
    w02 : float or ndarray (K,)
        omega0^2 (per half swing). Integrating many variants in one call costs little more
        than one: the work is per step, not per element.
    law : DampingLaw
        The damping law; its coefficients may be arrays (K,), a law per half swing
        (:func:`stack_laws`).
    hold : ndarray of bool (K,), optional
        Hold each half swing at its next turning point whatever the friction (the arm held
        before release).
    until_turn : bool
        Stop at the step where the last of them reaches its next turning point (or sticks):
        ``tau_turn`` and ``phi_turn`` as after all ``n`` steps (a turn, once found, stays), the
        grids ending there (for callers that want the turning points only).
    """
    A = np.asarray(amplitude, dtype=float)
    K = len(A)
    direction = np.broadcast_to(np.asarray(direction, dtype=float), (K,)).copy()
    w02 = np.broadcast_to(np.asarray(w02, dtype=float), (K,)).copy()
    hold = np.zeros(K, bool) if hold is None else np.asarray(hold, bool)
    kernels = _kernels_for(n * (NUMPY_STEP_COST + NUMPY_ELEMENT_COST * K))
    if kernels is not None and K:
        # the same loop compiled (the same numbers), half swing by half swing
        coef = [np.ascontiguousarray(np.broadcast_to(np.asarray(v, dtype=float), (K,)))
                for v in (law.viscous, law.quadratic, law.dry)]
        phi, om, acc, s0, tau_turn, phi_turn, held = kernels.integrate_half_swings(
            np.ascontiguousarray(A), direction, w02, *coef, np.ascontiguousarray(hold),
            float(h), int(n), bool(until_turn), bool(np.any(2.0 * law.viscous)),
            bool(np.any(law.quadratic)), bool(np.any(law.dry)))
    else:
        phi, om, acc, s0, tau_turn, phi_turn, held = _integrate(A, direction, w02, law, h, n,
                                                                hold, until_turn)
    acc_sign = None
    if not until_turn and np.ndim(law.dry) == 0 and law.dry:
        # evaluate's phi'' at the grid points, for either sign, once here (its samples
        # outnumber the grid points several times, and it evaluates a grid often)
        sp, w02_k, s0_k = np.sin(phi), w02[:, None], s0[:, None]
        acc_sign = (law.acceleration(phi, om, w02_k, s0_k, sin_phi=sp),
                    law.acceleration(phi, om, w02_k, -s0_k, sin_phi=sp))
    return HalfSwings(phi, om, h, direction, w02, s0, tau_turn, phi_turn, held, acc, acc_sign)


#: The numpy integration's cost (s) per step of a call and per half swing and step, on the
#: machines this was measured on (two cores; 35 us a step for 150 half swings, 75 us for
#: 1000).
NUMPY_STEP_COST = 25e-6
NUMPY_ELEMENT_COST = 50e-9
#: The compiled loops (:func:`compiled_kernels`) cost 0.6-0.7 s to load (numba's import and
#: the kernels from its cache; 120 MB) and run the integration and :func:`evaluate` 2-3 times
#: faster. They are loaded once the numpy loops have cost this much (s; rent, then buy), so
#: a short analysis never pays for them (the 130 s demo: 0.9 s on numpy, 1.5 s with them
#: from the start), a long or hard one soon gains.
COMPILE_AFTER = 1.5
_numpy_cost = [0.0]                     # the numpy integration's cost so far in this process


def _kernels_for(cost: float):
    """The compiled kernels for work that costs numpy ``cost`` (s), or None: numpy
    (:data:`COMPILE_AFTER`; ``PENDULUM_ID_NUMBA=1`` always, ``0`` never, the same numbers)."""
    if _numpy_cost[0] < COMPILE_AFTER \
            and os.environ.get("PENDULUM_ID_NUMBA", "").strip() != "1":
        _numpy_cost[0] += cost
        return None
    return compiled_kernels()


@functools.cache
def compiled_kernels():
    """The module of compiled loops (:mod:`pendulum_id.methods.eomfit.kernels`) where numba
    is installed (the ``[fast]`` extra) and the environment variable ``PENDULUM_ID_NUMBA`` is
    not ``0``; else None, and the numpy code runs (the same numbers)."""
    if os.environ.get("PENDULUM_ID_NUMBA", "").strip() == "0":
        return None
    try:
        from pendulum_id.methods.eomfit import kernels
        agree = _kernels_agree(kernels)
    except ImportError:
        return None                         # no numba
    except Exception:       # noqa: BLE001 - numba installed but unable to cache or compile here
        return None
    return kernels if agree else None


def _kernels_agree(kernels) -> bool:
    """Whether the compiled loops give numpy's numbers to the bit on a probe (swings and a
    stick under dry friction and air drag, both directions, one held; the course across the
    turns): loading them compiles them (or reads numba's cache), and where some platform's
    compiled sine were not numpy's, numpy runs."""
    A = np.array([0.9, -0.3, 1e-3, 0.2])
    direction = np.array([1.0, -1.0, 1.0, -1.0])
    w02 = np.full(4, 25.0)
    hold = np.array([False, True, False, False])
    law = DampingLaw(viscous=0.01, quadratic=0.05, dry=0.3)
    h, n = grid_step(5.0), 60
    coef = [np.full(4, v) for v in (law.viscous, law.quadratic, law.dry)]
    compiled = kernels.integrate_half_swings(A, direction, w02, *coef, hold, h, n, False,
                                             True, True, True)
    plain = _integrate(A, direction, w02, law, h, n, hold, False)
    if not all(np.array_equal(x, y, equal_nan=True) for x, y in zip(compiled, plain)):
        return False
    phi, om, acc, s0, tau_turn, phi_turn, held = plain
    hs = HalfSwings(phi, om, h, direction, w02, s0, tau_turn, phi_turn, held, acc, None)
    tau = np.linspace(0.0, n * h, 4 * n)[None, :].repeat(4, axis=0)
    return all(np.array_equal(x, y) for x, y in
               zip(_evaluate_compiled(kernels, hs, tau, law, None, True, 3),
                   _evaluate(hs, tau, law, None, True, 3, None)))


def _integrate(A: np.ndarray, direction: np.ndarray, w02: np.ndarray, law: DampingLaw,
               h: float, n: int, hold: np.ndarray, until_turn: bool):
    """:func:`integrate_half_swings`' loop in numpy, all half swings a step: phi, phi',
    phi'' (K, steps + 1), s0, tau_turn, phi_turn, held."""
    K = len(A)
    # phi' moves away from A: forward in time towards the other side, backward it came from it
    s = np.where(A >= 0, -1.0, 1.0) * direction
    s0 = s.copy()
    phi = np.empty((K, n + 1))
    om = np.empty((K, n + 1))
    acc = np.empty((K, n + 1))
    cur, nxt = np.empty((3, K)), np.empty((3, K))     # (phi, phi', phi'') now and a step on
    cur[0], cur[1] = A, 0.0
    phi[:, 0], om[:, 0] = cur[0], cur[1]
    dt = direction * h
    tau_turn = np.full(K, np.inf)
    phi_turn = np.full(K, np.nan)
    held = np.zeros(K, bool)
    dry = np.broadcast_to(np.asarray(law.dry, dtype=float), (K,))
    # stuck at the start already: dry friction holds the arm at A
    stuck0 = (w02 * np.abs(np.sin(A)) <= dry) & (direction > 0)
    active = ~stuck0
    held |= stuck0
    tau_turn[stuck0] = 0.0
    phi_turn[stuck0] = A[stuck0]
    # active and not at its next turning point yet (no finite tau_turn)
    pending = active.copy()
    any_held = bool(held.any())
    step, node_acc = _stepper(law, w02, dt)
    for j in range(1, n + 1):
        step(cur, nxt, s)
        acc[:, j - 1] = cur[2]
        p, w, pn, wn = cur[0], cur[1], nxt[0], nxt[1]
        # phi' changing sign is the next turning point
        crossed = pending & (s * wn < 0)
        if crossed.any():
            # phi' is nearly linear through its zero (its own derivative phi'' changes by
            # -omega0^2 cos(phi) phi' = 0 there): the turn's time by linear interpolation,
            # its angle from the cubic Hermite of phi over the step (phi is stationary there:
            # a straight line is h^2 phi''/8 off, 5e-4 of the amplitude at 100 steps a period)
            frac = w[crossed] / (w[crossed] - wn[crossed])
            f2, f3 = frac * frac, frac * frac * frac
            dtc = dt[crossed]
            pt = ((2 * f3 - 3 * f2 + 1) * p[crossed] + (f3 - 2 * f2 + frac) * dtc * w[crossed]
                  + (-2 * f3 + 3 * f2) * pn[crossed] + (f3 - f2) * dtc * wn[crossed])
            tau_turn[crossed] = (j - 1 + frac) * h
            phi_turn[crossed] = pt
            stick = hold[crossed] | (w02[crossed] * np.abs(np.sin(pt)) <= dry[crossed])
            idx = np.flatnonzero(crossed)
            sidx = idx[stick]
            held[sidx] = True
            active[sidx] = False
            any_held = any_held or bool(len(sidx))
            # (a turn at a time that is no number, a state gone to inf, stays pending)
            pending[idx] = active[idx] & ~np.isfinite(tau_turn[idx])
            pn[sidx], wn[sidx] = pt[stick], 0.0
            go = idx[~stick]
            s[go] *= -1.0
            slip = dry[go] != 0
            if slip.any():
                # dry friction steps phi'' at the turn: the rest of the step from the turning
                # point (pt, 0) with the new sign, not on with the old one
                gs = go[slip]
                rest = (1.0 - frac[~stick][slip]) * dt[gs]
                pn[gs], wn[gs] = _rk4_step(pt[~stick][slip], np.zeros(len(gs)), rest, w02[gs],
                                           s[gs], _law_rows(law, gs))
        if any_held:
            np.copyto(pn, phi_turn, where=~active)     # held where it turned
            np.copyto(wn, 0.0, where=~active)
        phi[:, j], om[:, j] = pn, wn
        cur, nxt = nxt, cur
        if until_turn and not pending.any():
            phi, om, acc = phi[:, :j + 1], om[:, :j + 1], acc[:, :j + 1]
            n = j
            break
    node_acc(cur, s)
    acc[:, n] = cur[2]
    return phi, om, acc, s0, tau_turn, phi_turn, held


#: :class:`HalfSwingTable`'s interpolation is built to this relative accuracy (the
#: Chebyshev coefficients of a function analytic in a Bernstein ellipse of parameter rho fall
#: as rho^-N).
TABLE_TOL = 1e-12
#: At most this many nodes; a range of amplitudes that would need more is integrated half
#: swing by half swing, as are amplitudes above TABLE_MAX_AMPLITUDE (rad; at 100-150 deg
#: phi'' was 1e-6 off with the nodes the estimate asks for).
TABLE_MAX_NODES = 40
TABLE_MAX_AMPLITUDE = 1.6


def chebyshev_points(lo: float, hi: float, n: int) -> np.ndarray:
    """The n Chebyshev points of the second kind on [lo, hi] (hi first), n >= 2."""
    return 0.5 * (hi + lo) + 0.5 * (hi - lo) * np.cos(np.pi * np.arange(n) / (n - 1))


def barycentric_weights(nodes: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(len(x), len(nodes)) weights of the values at :func:`chebyshev_points` ``nodes`` that
    interpolate at ``x``: the barycentric formula of the second kind (a point on a node takes
    that node's value)."""
    n = len(nodes)
    j = np.arange(n)
    bary = (-1.0) ** j * np.where((j == 0) | (j == n - 1), 0.5, 1.0)
    diff = np.asarray(x, float)[:, None] - nodes[None, :]
    exact = diff == 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        q = bary[None, :] / diff
        w = q / q.sum(axis=1, keepdims=True)
    hit = exact.any(axis=1)
    if hit.any():
        w[hit] = exact[hit].astype(float)
    return w


class HalfSwingTable:
    """Half swings of one viscous law (numbers) from the Chebyshev nodes of a range of
    amplitudes, interpolated to any amplitude in it.

    phi(tau; A), phi'(tau; A), phi''(tau; A) on the integration grid, and the next turning
    point, are analytic in A (the equation of motion is: the pendulum's separatrix at
    A = pi is the nearest singularity), and odd in A (the law is odd in phi'). So the half
    swings of thousands of windows, each integrated on its own grid of RK4 steps, are those
    of a few dozen nodes combined by barycentric weights: a matrix product in place of the
    integration. The interpolation error is below :data:`TABLE_TOL` of the amplitude, far
    below the integration's own (1e-6, :func:`grid_step`).

    Parameters
    ----------
    law : DampingLaw
        Coefficients that are numbers, viscous damping only (:meth:`applies`).
    pairs : list of (direction, omega0^2)
        The half swings' directions in time and omega0^2 values the table serves.
    h, n : float, int
        The integration grid, as :func:`integrate_half_swings`.
    lo, hi : float
        The range of |A| (rad), 0 <= lo <= hi.
    held : (ndarray, ndarray), optional
        Amplitudes and omega0^2 of half swings backward in time that are held at their next
        turning point (the arm held before release): no table serves them, so they are
        integrated in the nodes' call (the same numbers as on their own: each half swing is
        integrated on its own), for :meth:`held_swings`, which costs no call a step.
    """

    def __init__(self, law: DampingLaw, pairs: list[tuple[float, float]], h: float, n: int,
                 lo: float, hi: float, nodes: int,
                 held: tuple[np.ndarray, np.ndarray] | None = None):
        self.h, self.n = h, n
        self.lo, self.hi = lo, hi
        self.size = nodes
        self.nodes = chebyshev_points(lo, hi, nodes)
        self.pairs = [(float(d), float(w)) for d, w in pairs]
        amps = np.tile(self.nodes, len(pairs))
        dirs = np.repeat([d for d, _ in self.pairs], nodes)
        w02s = np.repeat([w for _, w in self.pairs], nodes)
        m = len(amps)
        held_a, held_w = (np.zeros(0), np.zeros(0)) if held is None else \
            (np.asarray(held[0], float), np.broadcast_to(np.asarray(held[1], float),
                                                         np.shape(held[0])))
        hold = np.r_[np.zeros(m, bool), np.ones(len(held_a), bool)]
        every = integrate_half_swings(np.r_[amps, held_a], np.r_[dirs, -np.ones(len(held_a))],
                                      np.r_[w02s, held_w], law, h, n, hold=hold)
        self.swings = every.rows(slice(0, m))
        self._held = every.rows(slice(m, None))
        self._held_index = {(float(a), float(w)): k
                            for k, (a, w) in enumerate(zip(held_a, held_w))}

    @staticmethod
    def applies(law: DampingLaw) -> bool:
        """Whether a table can serve ``law``: coefficients of numbers, viscous damping only.
        Past the next turning point neither dry friction (phi'' steps there) nor air drag
        (c phi' |phi'|, whose RK4 stages straddle phi' = 0 in the turn's step) leaves the
        integrated half swing an analytic function of A: 1e-8 to 1e-4 rad off."""
        return all(np.ndim(v) == 0 for v in (law.viscous, law.quadratic, law.dry)) \
            and not law.dry and not law.quadratic

    @classmethod
    def build(cls, law: DampingLaw, pairs: list[tuple[float, float]], h: float, n: int,
              amplitudes: np.ndarray, held: tuple[np.ndarray, np.ndarray] | None = None
              ) -> "HalfSwingTable | None":
        """The table for |``amplitudes``|, or None where none serves (:meth:`applies`, a range
        reaching near the top, a node whose half swing does not turn within the grid);
        ``held``: half swings it integrates with its nodes (see the class)."""
        if not cls.applies(law):
            return None
        a = np.abs(np.asarray(amplitudes, float))
        if not len(a) or not np.all(np.isfinite(a)):
            return None
        lo, hi = float(a.min()), float(a.max())
        half = 0.5 * (hi - lo)
        if hi > TABLE_MAX_AMPLITUDE:
            return None
        if half <= 1e-12 * max(hi, 1.0):
            nodes = 2
            lo, hi = lo - 1e-9, hi + 1e-9
        else:
            d = (np.pi - 0.5 * (hi + lo)) / half
            rho = d + math.sqrt(d * d - 1.0)
            nodes = int(math.ceil(-math.log(TABLE_TOL) / math.log(rho))) + 3
        if nodes > TABLE_MAX_NODES:
            return None
        table = cls(law, pairs, h, n, max(lo, 0.0), hi, max(nodes, 2), held)
        if not np.all(np.isfinite(table.swings.tau_turn)):
            return None
        return table

    def held_swings(self, amplitude: np.ndarray, w02: np.ndarray) -> HalfSwings | None:
        """The half swings backward in time held at their next turning point, of
        (``amplitude``, ``w02``) (one entry per half swing), as integrated with the nodes
        (``held``); None where one of them was not."""
        w02 = np.broadcast_to(np.asarray(w02, float), np.shape(amplitude))
        rows = [self._held_index.get((float(a), float(w))) for a, w in zip(amplitude, w02)]
        if any(r is None for r in rows):
            return None
        return self._held.rows(np.array(rows, dtype=np.intp))

    def half_swings(self, amplitude: np.ndarray, direction: np.ndarray,
                    w02: np.ndarray) -> HalfSwings:
        """:func:`integrate_half_swings` of (``amplitude``, ``direction``, ``w02``) (arrays
        of one entry per half swing, each pair among the table's) from the table: a matrix
        product of the nodes' half swings by their barycentric weights. Its last bits may
        depend on how many half swings are combined at once (BLAS blocks by the shape):
        callers that need the same numbers for the same half swing (the fit's trials and
        normal equations) make the same calls."""
        A = np.asarray(amplitude, float)
        K = len(A)
        direction = np.broadcast_to(np.asarray(direction, float), (K,))
        w02 = np.broadcast_to(np.asarray(w02, float), (K,))
        W = barycentric_weights(self.nodes, np.abs(A))
        sign = np.where(A < 0, -1.0, 1.0)
        N, cols = self.size, self.n + 1
        phi, om, acc = np.empty((K, cols)), np.empty((K, cols)), np.empty((K, cols))
        tau_turn, phi_turn = np.empty(K), np.empty(K)
        hs = self.swings
        served = np.zeros(K, bool)
        for p, (d, w) in enumerate(self.pairs):
            rows = np.flatnonzero((direction == d) & (w02 == w))
            if not len(rows):
                continue
            served[rows] = True
            sl = slice(p * N, (p + 1) * N)
            Wr = W[rows]
            sr = sign[rows, None]
            phi[rows] = sr * (Wr @ hs.phi[sl])
            om[rows] = sr * (Wr @ hs.omega[sl])
            acc[rows] = sr * (Wr @ hs.acc[sl])
            tau_turn[rows] = (Wr @ hs.tau_turn[sl, None])[:, 0]
            phi_turn[rows] = sign[rows] * (Wr @ hs.phi_turn[sl, None])[:, 0]
        if not served.all() or np.any(np.abs(A) > self.hi) or np.any(np.abs(A) < self.lo):
            raise ValueError("half swings outside the table's amplitudes, directions or "
                             "omega0^2 values")
        # phi' moves away from A: forward in time towards the other side (as integrated)
        s0 = np.where(A >= 0, -1.0, 1.0) * direction
        return HalfSwings(phi, om, self.h, direction.copy(), w02.copy(), s0, tau_turn,
                          phi_turn, np.zeros(K, bool), acc, None)


def next_turn(amplitude: float, w02: float, law: DampingLaw, h: float,
              n: int) -> tuple[float, float]:
    """|tau| and angle of the next turning point of one half swing forward in time from
    (``amplitude``, 0): :func:`integrate_half_swings` of it alone (``until_turn``), the same
    operations in the same order on Python floats, so the same numbers (math.sin is the
    C library's sine, as numpy's), without numpy's cost per call, which is all of the work
    for one half swing (the repairs of the chain predict window by window).

    (inf, NaN) where it does not turn within ``n`` steps; a turn at a time that is no number,
    or a state the Python floats refuse (inf into math.sin), is left to
    :func:`integrate_half_swings`.
    """
    try:
        return _next_turn(float(amplitude), float(w02), law, float(h), n)
    except (ValueError, OverflowError, ZeroDivisionError, _NoNumber):
        hs = integrate_half_swings(np.array([amplitude], float), 1, w02, law, h, n,
                                   until_turn=True)
        return float(hs.tau_turn[0]), float(hs.phi_turn[0])


class _NoNumber(Exception):
    """A turning point at a time that is no number (:func:`_next_turn`)."""


def _next_turn(A: float, w02: float, law: DampingLaw, h: float, n: int) -> tuple[float, float]:
    """:func:`next_turn` on floats (raises where the arrays are needed)."""
    dry = float(law.dry)
    if w02 * abs(math.sin(A)) <= dry:
        return 0.0, A                   # stuck at the start already
    b2, c, mu = 2.0 * float(law.viscous), float(law.quadratic), dry
    nw, dt = -w02, 1.0 * h
    hdt, d6 = 0.5 * dt, dt / 6.0
    s = -1.0 if A >= 0 else 1.0

    def acc(p, w):
        # as _stepper's acc: -omega0^2 sin(phi) - 2 b phi' - c phi' |phi'| - mu s
        a = nw * math.sin(p)
        if b2:
            a = a - b2 * w
        if c:
            a = a - c * w * abs(w)
        if mu:
            a = a - mu * s
        return a

    p, w = A, 0.0
    for j in range(1, n + 1):
        # _stepper's step: the stages, then y + dt/6 (k1 + 2 k2 + 2 k3 + k4)
        a1 = acc(p, w)
        p2, w2 = p + hdt * w, w + hdt * a1
        a2 = acc(p2, w2)
        p3, w3 = p + hdt * w2, w + hdt * a2
        a3 = acc(p3, w3)
        p4, w4 = p + dt * w3, w + dt * a3
        a4 = acc(p4, w4)
        pn = p + d6 * (((w + 2 * w2) + 2 * w3) + w4)
        wn = w + d6 * (((a1 + 2 * a2) + 2 * a3) + a4)
        if s * wn < 0:
            # as in integrate_half_swings: the turn's time linear, its angle cubic Hermite
            frac = w / (w - wn)
            f2, f3 = frac * frac, frac * frac * frac
            pt = ((2 * f3 - 3 * f2 + 1) * p + (f3 - 2 * f2 + frac) * dt * w
                  + (-2 * f3 + 3 * f2) * pn + (f3 - f2) * dt * wn)
            tau = (j - 1 + frac) * h
            if not math.isfinite(tau):
                raise _NoNumber
            return tau, pt
        p, w = pn, wn
    return math.inf, math.nan


class HermiteBasis:
    """What :func:`evaluate` takes from the times alone (the step and the position in it, the
    cubic Hermite basis there): several evaluations at the same times on grids of the same
    step and length (the fit's variants of the same windows) share it."""

    def __init__(self, tau: np.ndarray, h: float, n: int):
        self.h, self.n = h, n
        self.abs_tau = np.abs(tau)
        u = np.clip(self.abs_tau / h, 0.0, n - 1e-9)
        self.j = np.floor(u).astype(np.intp)
        self.u = u
        s = u - self.j
        s2, s3 = s * s, s * s * s
        self.s = s
        self.h00, self.h10 = 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s
        self.h01, self.h11 = -2 * s3 + 3 * s2, s3 - s2


def evaluate(hs: HalfSwings, tau: np.ndarray, law: DampingLaw,
             rows: np.ndarray | None = None, trig: bool = False,
             order: int = 3, basis: HermiteBasis | None = None) -> tuple[np.ndarray, ...]:
    """phi and its first three derivatives at times ``tau`` from the turning point.

    ``law`` is the one the half swings were integrated under (a law of numbers). ``tau`` is
    (K, m), one row per half swing, when ``rows`` is None; else any shape, with
    ``rows`` (same shape) naming the half swing of each entry. Only |tau| is used. With
    ``trig``, sin(phi) and cos(phi) follow (for :func:`specific_force_and_rate`: each costs
    more than the rest of the arithmetic here together). ``order`` below 3: phi and its
    derivatives up to that one only, the same numbers (phi'' takes sin(phi), the third
    derivative cos(phi) too; the bins' edges of :func:`fit.binned_tangential` want no
    more); with ``trig`` (at least 2) the third derivative is None. ``basis``: a
    :class:`HermiteBasis` of these times on this grid's step and length (without dry
    friction: the same numbers as without it).
    """
    kernels = _kernels_for(np.size(tau) * EVALUATE_COST)
    if kernels is not None and np.size(tau) and np.isfinite(tau).all():
        return _evaluate_compiled(kernels, hs, tau, law, rows, trig, order)
    return _evaluate(hs, tau, law, rows, trig, order, basis)


def _evaluate(hs: HalfSwings, tau: np.ndarray, law: DampingLaw, rows: np.ndarray | None,
              trig: bool, order: int, basis: HermiteBasis | None) -> tuple[np.ndarray, ...]:
    """:func:`evaluate` in numpy."""
    h = hs.h
    n = hs.phi.shape[1] - 1
    if basis is None or law.dry or basis.h != h or basis.n != n:
        basis = HermiteBasis(tau, h, n)
    u, j, s = basis.u, basis.j, basis.s
    if rows is None:
        rows = np.arange(hs.phi.shape[0])[:, None]
    # the grids' entries (rows, j) and (rows, j + 1) by one flat index into each (take on a
    # flat index is several times quicker than indexing by the two arrays)
    at_j = rows * (n + 1) + j

    def grid(a):
        flat = a.reshape(-1)
        return flat.take(at_j), flat.take(at_j + 1)

    p0, p1 = grid(hs.phi)
    w0, w1 = grid(hs.omega)
    dt = hs.direction.take(rows) * h
    w02 = hs.w02.take(rows)
    beyond = basis.abs_tau >= hs.tau_turn.take(rows)
    s0 = hs.s0.take(rows)
    sign = np.where(beyond, -s0, s0)
    if hs.acc is not None and not law.dry:
        # the integration's own phi'' at the grid points: the same numbers (without dry
        # friction the sign does not enter)
        a0, a1 = grid(hs.acc)
    elif hs.acc_sign is not None:
        # the law's phi'' at the grid points with the sample's sign, computed there already
        before_turn, after_turn = grid(hs.acc_sign[0]), grid(hs.acc_sign[1])
        a0 = np.where(beyond, after_turn[0], before_turn[0])
        a1 = np.where(beyond, after_turn[1], before_turn[1])
    else:
        a0 = law.acceleration(p0, w0, w02, sign)
        a1 = law.acceleration(p1, w1, w02, sign)
    if law.dry:
        # the step holding the next turning point: phi'' steps there, so interpolate between
        # the grid point and the turn itself (phi_turn, phi' = 0) on either side of it
        tt = hs.tau_turn[rows]
        cell = np.floor(tt / h) == j
        if cell.any():
            pt = hs.phi_turn[rows]
            # phi'' at the turn, wanted in the turn's own step only
            at = np.zeros(cell.shape)
            at[cell] = law.acceleration(np.broadcast_to(pt, cell.shape)[cell], 0.0,
                                        np.broadcast_to(w02, cell.shape)[cell], sign[cell])
            lo, hi = j * h, (j + 1) * h
            before = u * h < tt
            start = np.where(cell & ~before, tt, lo)
            span = np.where(cell, np.where(before, tt - lo, hi - tt), h)
            s = np.where(cell, (u * h - start) / np.maximum(span, 1e-12), s)
            p0, w0, a0 = (np.where(cell & ~before, pt, p0), np.where(cell & ~before, 0.0, w0),
                          np.where(cell & ~before, at, a0))
            p1, w1, a1 = (np.where(cell & before, pt, p1), np.where(cell & before, 0.0, w1),
                          np.where(cell & before, at, a1))
            dt = dt * span / h
    if s is basis.s:
        h00, h10, h01, h11 = basis.h00, basis.h10, basis.h01, basis.h11
    else:                                   # moved in the turn's step (dry friction)
        s2, s3 = s * s, s * s * s
        h00, h10, h01, h11 = 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2
    phi = h00 * p0 + h10 * dt * w0 + h01 * p1 + h11 * dt * w1
    om = h00 * w0 + h10 * dt * a0 + h01 * w1 + h11 * dt * a1
    order = max(order, 2) if trig else order
    sp = np.sin(phi) if order >= 2 else None
    cp = np.cos(phi) if order >= 3 or trig else None
    acc = law.acceleration(phi, om, w02, sign, sin_phi=sp) if order >= 2 else None
    jerk = (-w02 * cp * om - 2.0 * law.viscous * acc
            - 2.0 * law.quadratic * np.abs(om) * acc) if order >= 3 else None
    held = beyond & hs.held.take(rows)
    if held.any():
        phi = np.where(held, hs.phi_turn.take(rows), phi)
        om = np.where(held, 0.0, om)
        acc = None if acc is None else np.where(held, 0.0, acc)
        jerk = None if jerk is None else np.where(held, 0.0, jerk)
        if trig:
            sp[held], cp[held] = np.sin(phi[held]), np.cos(phi[held])
    if trig:
        return phi, om, acc, jerk, sp, cp
    return (phi, om, acc, jerk)[:order + 1]


#: :func:`evaluate`'s numpy cost per time (s; :data:`COMPILE_AFTER`).
EVALUATE_COST = 85e-9


def _evaluate_compiled(kernels, hs: HalfSwings, tau: np.ndarray, law: DampingLaw,
                       rows: np.ndarray | None, trig: bool, order: int):
    """:func:`evaluate` by the compiled loop (the same numbers)."""
    tau = np.asarray(tau, dtype=float)
    if rows is None:
        rows = np.arange(hs.phi.shape[0])[:, None]
    rows = np.broadcast_to(rows, tau.shape)
    order = max(order, 2) if trig else order
    none = np.empty((0, 0))
    grid_acc = hs.acc is not None and not law.dry
    sign_acc = not grid_acc and hs.acc_sign is not None
    out = kernels.evaluate(
        np.ascontiguousarray(tau).reshape(-1), np.ascontiguousarray(rows, np.intp).reshape(-1),
        np.ascontiguousarray(hs.phi), np.ascontiguousarray(hs.omega),
        np.ascontiguousarray(hs.acc) if grid_acc else none,
        *((np.ascontiguousarray(a) for a in hs.acc_sign) if sign_acc else (none, none)),
        float(hs.h), hs.direction, hs.w02, hs.s0, hs.tau_turn, hs.phi_turn, hs.held,
        float(law.viscous), float(law.quadratic), float(law.dry), grid_acc, sign_acc,
        int(order), bool(trig))
    phi, om, acc, jerk, sp, cp = (a.reshape(tau.shape) for a in out)
    acc = acc if order >= 2 else None
    jerk = jerk if order >= 3 else None
    if trig:
        return phi, om, acc, jerk, sp, cp
    return (phi, om, acc, jerk)[:order + 1]


def specific_force_and_rate(phi, om, acc, jerk, radius: float, g: float = STANDARD_GRAVITY,
                            trig: tuple[np.ndarray, np.ndarray] | None = None):
    """a_t, a_n (the measurement equations, :func:`physics.specific_force`) and their time
    derivatives, from phi and its derivatives; ``trig``: (sin phi, cos phi) where the caller
    has them (:func:`evaluate`), else computed here."""
    if trig is None:
        f_t, f_n = specific_force(phi, om, acc, radius, g)
        sp, cp = np.sin(phi), np.cos(phi)
    else:
        sp, cp = trig
        f_t, f_n = specific_force_given_trig(om, acc, sp, cp, radius, g)
    df_t = radius * jerk + g * cp * om
    df_n = 2.0 * radius * om * acc - g * sp * om
    return f_t, f_n, df_t, df_n


def specific_force_curvature(om, acc, jerk, sin_phi, cos_phi, law: DampingLaw, w02: float,
                             radius: float, g: float = STANDARD_GRAVITY,
                             tangential_rate: bool = True):
    """The second time derivatives of a_t and a_n (the measurement equations), from phi's
    first three derivatives, for the mean of a bin (:func:`bin_mean_correction`)::

        phi'''' = -w02 (cos(phi) phi'' - sin(phi) phi'^2) - 2 b phi'''
                  - 2 c (sign(phi') phi''^2 + |phi'| phi''')    (the law differentiated twice)
        a_t'' = r phi'''' + g (cos(phi) phi'' - sin(phi) phi'^2)
        a_n'' = 2 r (phi''^2 + phi' phi''') - g (sin(phi) phi'' + cos(phi) phi'^2)

    Dry friction is constant between the turning points and adds nothing. Without
    ``tangential_rate`` the r phi'''' term is left out (a_t's r phi'' is a bin's mean
    already: :func:`fit.binned_tangential`)."""
    om2 = om * om
    f_t = g * (cos_phi * acc - sin_phi * om2)
    if tangential_rate:
        snap = -w02 * (cos_phi * acc - sin_phi * om2) - (2.0 * law.viscous) * jerk
        if law.quadratic:
            snap = snap - (2.0 * law.quadratic) * (np.sign(om) * acc * acc + np.abs(om) * jerk)
        f_t = f_t + radius * snap
    f_n = 2.0 * radius * (acc * acc + om * jerk) - g * (sin_phi * acc + cos_phi * om2)
    return f_t, f_n


def bin_mean_correction(var, om, acc, jerk, sin_phi, cos_phi, law: DampingLaw, w02: float,
                        radius: float, g: float = STANDARD_GRAVITY,
                        tangential_rate: bool = True):
    """What the mean of a_t and a_n over a bin adds to their values at its mean time: var/2
    times their second derivatives (:func:`specific_force_curvature`), ``var`` the variance
    of the bin's sample times about that time. The Taylor series to the second order: the
    first averages out, the fourth is below (omega0 w)^4 / 1900 of the swing for a bin w
    wide. Without it the mean of an oscillation at omega over a bin is read as its value,
    (omega w)^2 / 24 small: a 60 deg swing of a 0.1 m pendulum in 10 ms bins came out
    0.006 deg small."""
    c_t, c_n = specific_force_curvature(om, acc, jerk, sin_phi, cos_phi, law, w02, radius, g,
                                        tangential_rate)
    half = 0.5 * var
    return half * c_t, half * c_n


def specific_force_given_trig(om, acc, sin_phi, cos_phi, radius: float,
                              g: float = STANDARD_GRAVITY):
    """:func:`physics.specific_force`, a_t = r phi'' + g sin(phi), a_n = r phi'^2 + g cos(phi)
    (docs/design.md §2), from sin(phi) and cos(phi) the caller has: the same operations."""
    return radius * acc + g * sin_phi, radius * om**2 + g * cos_phi


def grid_step(omega0: float) -> float:
    """Integration step: 1/100 of the small-amplitude period (RK4 error over a half swing
    below 1e-6 of the amplitude, the cubic Hermite between the steps as close)."""
    return 2.0 * math.pi / omega0 / 100.0
