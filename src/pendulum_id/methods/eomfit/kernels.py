"""Compiled loops (numba, in the ``[fast]`` extra) for the equation-of-motion method's hot
paths, each the same operations in the same order as the numpy code it stands for, so the
same numbers to the bit (``tests/test_eomfit.py`` runs both on the same half swings).

The numpy integration of :func:`motion.integrate_half_swings` costs per step, not per half
swing: twenty array operations a step over a few hundred half swings, nearly all of it the
cost of each call. Compiled, the loop costs per half swing and step (the four sines of the
RK4 stages, the C library's as numpy's): 3-6 times less for 200-600 half swings.

This module imports numba; :func:`motion.compiled_kernels` imports it where numba is
installed (and ``PENDULUM_ID_NUMBA`` is not ``0``). The kernels are compiled on first use and
cached beside this file (``cache=True``): the first analysis on a machine takes a few seconds
more.
"""

from __future__ import annotations

import math

import numba
import numpy as np

_jit = numba.njit(cache=True, nogil=True)


@_jit
def _phi2(sin_p, w, s, nw, b2, c, mu, use_b2, use_c, use_mu):
    # phi'' = -omega0^2 sin(phi) - 2 b phi' - c phi' |phi'| - mu s (the equation of motion,
    # docs/design.md §2) from sin(phi), each term where the caller has it: motion._stepper's
    # acc (where some half swing of the call has it) and DampingLaw.acceleration (where the
    # law has it), the same operations
    a = nw * sin_p
    if use_b2:
        a = a - b2 * w
    if use_c:
        a = a - c * w * abs(w)
    if use_mu:
        a = a - mu * s
    return a


@_jit
def _acc(p, w, s, nw, b2, c, mu, use_b2, use_c, use_mu):
    # :func:`_phi2` at phi
    return _phi2(math.sin(p), w, s, nw, b2, c, mu, use_b2, use_c, use_mu)


@_jit
def _law_acc(p, w, s, w02, viscous, quadratic, dry):
    # DampingLaw.acceleration of a law of numbers (motion._rk4_step, evaluate's grid points)
    return _acc(p, w, s, -w02, 2.0 * viscous, quadratic, dry, viscous != 0.0,
                quadratic != 0.0, dry != 0.0)


@_jit
def integrate_half_swings(A, direction, w02, viscous, quadratic, dry, hold, h, n, until_turn,
                          use_b2, use_c, use_mu):
    """:func:`motion.integrate_half_swings`' loop, half swing by half swing within each step:
    ``A``, ``direction``, ``w02``, the law's ``viscous``, ``quadratic``, ``dry`` and ``hold``
    are arrays (K,); ``use_b2``, ``use_c``, ``use_mu`` whether some half swing has the term.
    Returns phi, phi', phi'' (K, steps + 1), s0, tau_turn, phi_turn and held."""
    K = A.shape[0]
    phi = np.empty((K, n + 1))
    om = np.empty((K, n + 1))
    phi2 = np.empty((K, n + 1))
    s = np.empty(K)
    s0 = np.empty(K)
    p = np.empty(K)
    w = np.empty(K)
    dt = np.empty(K)
    tau_turn = np.full(K, np.inf)
    phi_turn = np.full(K, np.nan)
    held = np.zeros(K, np.bool_)
    active = np.ones(K, np.bool_)
    pending = np.ones(K, np.bool_)
    n_pending = 0
    for k in range(K):
        # phi' moves away from A: forward in time towards the other side
        sk = (-1.0 if A[k] >= 0 else 1.0) * direction[k]
        s[k] = sk
        s0[k] = sk
        p[k] = A[k]
        w[k] = 0.0
        phi[k, 0] = A[k]
        om[k, 0] = 0.0
        dt[k] = direction[k] * h
        if w02[k] * abs(math.sin(A[k])) <= dry[k] and direction[k] > 0:
            # stuck at the start already: dry friction holds the arm at A
            held[k] = True
            active[k] = False
            pending[k] = False
            tau_turn[k] = 0.0
            phi_turn[k] = A[k]
        else:
            n_pending += 1
    used = n
    for j in range(1, n + 1):
        for k in range(K):
            nw, b2, c, mu, sk = -w02[k], 2.0 * viscous[k], quadratic[k], dry[k], s[k]
            dtk = dt[k]
            hdt, d6 = 0.5 * dtk, dtk / 6.0
            pk, wk = p[k], w[k]
            # RK4: the stages, then y + dt/6 (k1 + 2 k2 + 2 k3 + k4)
            a1 = _acc(pk, wk, sk, nw, b2, c, mu, use_b2, use_c, use_mu)
            phi2[k, j - 1] = a1
            p2, w2 = pk + hdt * wk, wk + hdt * a1
            a2 = _acc(p2, w2, sk, nw, b2, c, mu, use_b2, use_c, use_mu)
            p3, w3 = pk + hdt * w2, wk + hdt * a2
            a3 = _acc(p3, w3, sk, nw, b2, c, mu, use_b2, use_c, use_mu)
            p4, w4 = pk + dtk * w3, wk + dtk * a3
            a4 = _acc(p4, w4, sk, nw, b2, c, mu, use_b2, use_c, use_mu)
            pn = pk + d6 * (((wk + 2.0 * w2) + 2.0 * w3) + w4)
            wn = wk + d6 * (((a1 + 2.0 * a2) + 2.0 * a3) + a4)
            if pending[k] and sk * wn < 0:
                # the next turning point: its time linear in phi', its angle the cubic
                # Hermite of phi over the step
                frac = wk / (wk - wn)
                f2, f3 = frac * frac, frac * frac * frac
                pt = (((2.0 * f3 - 3.0 * f2 + 1.0) * pk
                       + (f3 - 2.0 * f2 + frac) * dtk * wk)
                      + (-2.0 * f3 + 3.0 * f2) * pn) + (f3 - f2) * dtk * wn
                tt = ((j - 1) + frac) * h
                tau_turn[k] = tt
                phi_turn[k] = pt
                stick = hold[k] or w02[k] * abs(math.sin(pt)) <= mu
                if stick:
                    held[k] = True
                    active[k] = False
                    pn, wn = pt, 0.0
                pending[k] = active[k] and not math.isfinite(tt)
                if not pending[k]:
                    n_pending -= 1
                if not stick:
                    sk = -sk
                    s[k] = sk
                    if mu != 0.0:
                        # dry friction steps phi'' at the turn: the rest of the step from
                        # the turning point (pt, 0) with the new sign (motion._rk4_step)
                        r = (1.0 - frac) * dtk
                        hr = 0.5 * r
                        vis, quad = viscous[k], quadratic[k]
                        k1 = _law_acc(pt, 0.0, sk, w02[k], vis, quad, mu)
                        q2, v2 = pt + hr * 0.0, 0.0 + hr * k1
                        k2 = _law_acc(q2, v2, sk, w02[k], vis, quad, mu)
                        q3, v3 = pt + hr * v2, 0.0 + hr * k2
                        k3 = _law_acc(q3, v3, sk, w02[k], vis, quad, mu)
                        q4, v4 = pt + r * v3, 0.0 + r * k3
                        k4 = _law_acc(q4, v4, sk, w02[k], vis, quad, mu)
                        r6 = r / 6.0
                        pn = pt + r6 * (((0.0 + 2.0 * v2) + 2.0 * v3) + v4)
                        wn = 0.0 + r6 * (((k1 + 2.0 * k2) + 2.0 * k3) + k4)
            if not active[k]:
                pn, wn = phi_turn[k], 0.0           # held where it turned
            phi[k, j] = pn
            om[k, j] = wn
            p[k] = pn
            w[k] = wn
        if until_turn and n_pending == 0:
            used = j
            break
    for k in range(K):
        phi2[k, used] = _acc(p[k], w[k], s[k], -w02[k], 2.0 * viscous[k], quadratic[k],
                            dry[k], use_b2, use_c, use_mu)
    return (phi[:, :used + 1], om[:, :used + 1], phi2[:, :used + 1], s0, tau_turn,
            phi_turn, held)




@_jit
def evaluate(tau, rows, phi_grid, om_grid, acc_grid, acc_before, acc_after, h, direction,
             w02_rows, s0_rows, tau_turn, phi_turn, held_rows, viscous, quadratic, dry,
             use_grid_acc, use_sign_acc, order, trig):
    """:func:`motion.evaluate` at the times ``tau`` (N,) of half swings ``rows`` (N,) for a
    law of numbers: phi, phi', phi'', phi''' and sin(phi), cos(phi), each (N,) (those
    ``order`` and ``trig`` do not ask for are left unset). ``acc_grid``: the integration's
    phi'' at the grid points (``use_grid_acc``); ``acc_before``, ``acc_after``: dry
    friction's phi'' there with the sign before and after the turn (``use_sign_acc``); else
    the law's phi'' is taken at the grid points."""
    N = tau.shape[0]
    n = phi_grid.shape[1] - 1
    out_phi = np.empty(N)
    out_om = np.empty(N)
    out_acc = np.empty(N)
    out_jerk = np.empty(N)
    out_sp = np.empty(N)
    out_cp = np.empty(N)
    top = n - 1e-9
    b2, q2 = 2.0 * viscous, 2.0 * quadratic
    # numpy's evaluate scales every time's step by its span / h once some time of the call
    # lies in a turn's step (dry friction): (dt h) / h, not always dt to the last bit
    any_cell = False
    if dry != 0.0:
        for i in range(N):
            u = min(max(abs(tau[i]) / h, 0.0), top)
            if math.floor(tau_turn[rows[i]] / h) == int(math.floor(u)):
                any_cell = True
                break
    for i in range(N):
        r = rows[i]
        at = abs(tau[i])
        u = at / h
        if u < 0.0:
            u = 0.0
        elif u > top:
            u = top
        j = int(math.floor(u))
        s = u - j
        p0, p1 = phi_grid[r, j], phi_grid[r, j + 1]
        w0, w1 = om_grid[r, j], om_grid[r, j + 1]
        dt = direction[r] * h
        w02 = w02_rows[r]
        beyond = at >= tau_turn[r]
        sign = -s0_rows[r] if beyond else s0_rows[r]
        if use_grid_acc:
            a0, a1 = acc_grid[r, j], acc_grid[r, j + 1]
        elif use_sign_acc:
            if beyond:
                a0, a1 = acc_after[r, j], acc_after[r, j + 1]
            else:
                a0, a1 = acc_before[r, j], acc_before[r, j + 1]
        else:
            a0 = _law_acc(p0, w0, sign, w02, viscous, quadratic, dry)
            a1 = _law_acc(p1, w1, sign, w02, viscous, quadratic, dry)
        if any_cell:
            # the step holding the next turning point: phi'' steps there, so interpolate
            # between the grid point and the turn itself (phi_turn, phi' = 0)
            tt = tau_turn[r]
            if math.floor(tt / h) != j:
                dt = dt * h / h
            else:
                pt = phi_turn[r]
                a_turn = _law_acc(pt, 0.0, sign, w02, viscous, quadratic, dry)
                lo, hi = j * h, (j + 1) * h
                before = u * h < tt
                start = lo if before else tt
                span = tt - lo if before else hi - tt
                s = (u * h - start) / max(span, 1e-12)
                if before:
                    p1, w1, a1 = pt, 0.0, a_turn
                else:
                    p0, w0, a0 = pt, 0.0, a_turn
                dt = dt * span / h
        s2, s3 = s * s, s * s * s
        h00, h10, h01, h11 = 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2
        ph = h00 * p0 + h10 * dt * w0 + h01 * p1 + h11 * dt * w1
        om = h00 * w0 + h10 * dt * a0 + h01 * w1 + h11 * dt * a1
        if beyond and held_rows[r]:
            ph, om = phi_turn[r], 0.0
            if order >= 2:
                out_acc[i] = 0.0
            if order >= 3:
                out_jerk[i] = 0.0
            if order >= 2:
                out_sp[i] = math.sin(ph)
            if order >= 3 or trig:
                out_cp[i] = math.cos(ph)
            out_phi[i], out_om[i] = ph, om
            continue
        out_phi[i], out_om[i] = ph, om
        if order >= 2:
            sp = math.sin(ph)
            out_sp[i] = sp
            out_acc[i] = _phi2(sp, om, sign, -w02, b2, quadratic, dry, viscous != 0.0,
                               quadratic != 0.0, dry != 0.0)
        if order >= 3 or trig:
            cp = math.cos(ph)
            out_cp[i] = cp
        if order >= 3:
            out_jerk[i] = -w02 * cp * om - b2 * out_acc[i] - q2 * abs(om) * out_acc[i]
    return out_phi, out_om, out_acc, out_jerk, out_sp, out_cp
