"""The turning points smoothed along the swing by the identified motion.

Each window's turning point (time t_k, amplitude A_k) is measured from the samples around it
alone. The equation of motion under the identified damping law carries one turning point to
the next: (t_{k+1}, A_{k+1}) = (t_k + tau(A_k), F(A_k)), tau the half period and F the
decay of a half swing (:func:`chain.predict_next`). Where the law holds, the turning points
before and after a window tell its own as well as its samples do. A Kalman filter and a
Rauch-Tung-Striebel smoother over the sequence combine the two, with the motion as the
transition (linearised at the measured points) and a process noise per half swing for what
the law leaves out. The process noise is the one the sequence itself calls for, the most
likely of :data:`Q_GRID`: under a law that does not hold, the innovations are large, the
process noise chosen is large and the smoother leaves the measurements nearly as they are.

Only each window's own uncertainty is smoothed: the part of its standard error that comes
from the globals (sensor model, omega0, the law) is common to its neighbours and stays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from pendulum_id.methods.eomfit.chain import predict_next
from pendulum_id.methods.eomfit.fit import FitState
from pendulum_id.methods.eomfit.motion import held_by_friction

#: The process noise per half swing tried, as a share of the windows' median own variance.
Q_GRID = np.array([0.0, 1e-3, 3e-3, 1e-2, 3e-2, 0.1, 0.3, 1.0, 3.0, 10.0, 100.0])


@dataclass
class SmoothedTurns:
    """Turning times and amplitudes after smoothing, their standard errors (the own part
    smoothed, the common part kept), and the process-noise share chosen (None: not smoothed).

    The first ``linked`` turning points are smoothed; ``P`` (linked, d, d) and ``C``
    (linked - 1, d, d) are the smoother's covariances and gains of its state (t, A and the
    motion's parameters), ``root`` (linked, 2, G) the standard errors' common part as
    factors of the globals' covariance: (t, A) of turning point j moves by root_j z for
    globals z ~ N(0, I); the rest keep their standard errors.
    """

    t0: np.ndarray
    amp: np.ndarray
    se_t: np.ndarray
    se_a: np.ndarray
    q_share: float | None
    linked: int = 0
    P: np.ndarray | None = None
    C: np.ndarray | None = None
    root: np.ndarray | None = None

    def variance(self, g_t: np.ndarray, g_a: np.ndarray) -> float:
        """The variance of sum_j g_t[j] t_j + g_a[j] A_j.

        Over the smoothed turning points the smoother's covariances between them count:
        Cov(x_j, x_k) = C_j ... C_{k-1} P_k for j < k (Rauch-Tung-Striebel), summed in one
        pass. The common part moves every turning point alike (fully correlated); the
        turning points past the smoothed ones are independent.
        """
        m = self.linked
        g = np.column_stack([g_t, g_a]).astype(float)
        rest = float(((g[m:, 0] * self.se_t[m:]) ** 2 + (g[m:, 1] * self.se_a[m:]) ** 2).sum())
        if not m:
            return rest
        d = self.P.shape[-1]
        gm = np.zeros((m, d))
        gm[:, :2] = g[:m]
        own = float(np.einsum("ja,jab,jb->", gm, self.P, gm))
        h = np.zeros(d)                 # sum over j < k of (C_j ... C_{k-1})^T g_j
        cross = 0.0
        for k in range(1, m):
            h = self.C[k - 1].T @ (h + gm[k - 1])
            cross += float(h @ self.P[k] @ gm[k])
        common = float(np.sum(np.einsum("ja,jag->g", gm[:, :2], self.root) ** 2))
        return own + 2.0 * cross + common + rest

    def time_difference_se(self, j: np.ndarray, lag: int) -> np.ndarray:
        """Standard errors of t_{j + lag} - t_j (a period for lag 2), for each ``j``."""
        j = np.asarray(j, dtype=np.int64)
        k = j + lag
        out = np.hypot(self.se_t[j], self.se_t[k])
        inside = k < self.linked
        if inside.any():
            jj, kk = j[inside], k[inside]
            G = np.tile(np.eye(self.P.shape[-1]), (len(jj), 1, 1))
            for s in range(lag):                        # C_j C_{j+1} ... C_{k-1}
                G = G @ self.C[jj + s]
            cov = (G @ self.P[kk])[:, 0, 0]
            shared = np.sum((self.root[kk, 0] - self.root[jj, 0]) ** 2, axis=-1)
            var = self.P[jj, 0, 0] + self.P[kk, 0, 0] - 2.0 * cov + shared
            out[inside] = np.sqrt(np.clip(var, 0.0, None))
        return out


def _with(state: FitState, name: str, value: float) -> FitState:
    """``state`` with omega0^2 (``name`` "w02") or one damping coefficient set to ``value``."""
    if name == "w02":
        return replace(state, w02=value)
    return replace(state, law=replace(state.law, **{name: value}))


def _value(state: FitState, name: str) -> float:
    return float(state.w02 if name == "w02" else getattr(state.law, name))


def motion_map(state: FitState, t0: np.ndarray, amp: np.ndarray, steps: np.ndarray,
               params: tuple[str, ...] = ()):
    """The turning point ``steps`` half swings after each (t0, amp) by the equation of motion,
    and the map's Jacobian d(t, A)/d(t0, amp, params): t, A (n,), J (n, 2, 2 + p), ``params``
    among "w02" (omega0^2) and the damping law's coefficients. NaN where a chain sticks (dry
    friction) or fails."""
    t, a = np.array(t0, float), np.array(amp, float)
    p = len(params)
    d = 2 + p
    J = np.tile(np.eye(d), (len(t), 1, 1))
    shifted = [(_with(state, q, _value(state, q) * (1 + 1e-6)), _value(state, q) * 1e-6)
               for q in params]
    for s in range(int(steps.max()) if len(steps) else 0):
        go = np.flatnonzero(steps > s)
        h = np.maximum(np.abs(a[go]) * 1e-4, 1e-7)
        n = len(go)
        with np.errstate(invalid="ignore", over="ignore"):
            tn, an = predict_next(state, np.r_[t[go], t[go]], np.r_[a[go], a[go] + h])
            moved = [predict_next(st, t[go], a[go]) for st, _ in shifted]
        step = np.tile(np.eye(d), (n, 1, 1))
        step[:, 0, 1] = (tn[n:] - tn[:n]) / h            # d tau / dA
        step[:, 1, 1] = (an[n:] - an[:n]) / h            # dF / dA
        for i, ((tq, aq), (_, dq)) in enumerate(zip(moved, shifted)):
            step[:, 0, 2 + i] = (tq - tn[:n]) / dq        # d tau / d param
            step[:, 1, 2 + i] = (aq - an[:n]) / dq        # dF / d param
        J[go] = step @ J[go]
        stuck = ~(tn[:n] > t[go]) | held_by_friction(state.law, state.w02, a[go])
        t[go], a[go] = np.where(stuck, np.nan, tn[:n]), np.where(stuck, np.nan, an[:n])
    return t, a, J[:, :2, :]


def smooth_turns(state: FitState, k_idx: np.ndarray, t0: np.ndarray, amp: np.ndarray,
                 se_own: np.ndarray, se_all: np.ndarray,
                 param_sd: dict[str, float] | None = None,
                 common_root: np.ndarray | None = None) -> SmoothedTurns:
    """The measured turning points (``t0``, ``amp``) of windows ``k_idx``, smoothed.

    ``se_own`` (n, 2): the standard errors of (A, t) from each window's own samples;
    ``se_all`` (n, 2): with the globals' share. ``param_sd``: the standard errors of the
    motion's parameters ("w02" and the damping law's coefficients): they join the state
    (constant, with that prior), so what the smoothed turning points take from the motion
    carries the motion's own uncertainty (a period from turning points that follow the
    motion closely is as uncertain as omega0). The sequence is smoothed up to the first
    turning point the motion cannot carry on (a stick); the rest stays as measured.
    ``common_root`` (n, 2, G): the globals' share of (A, t) as factors
    (:func:`uncertainty.joint_errors`), for the variance of differences (:class:`SmoothedTurns`);
    without it, the share of ``se_all`` beyond ``se_own``, taken as alike in every window.
    """
    n = len(t0)
    same = SmoothedTurns(t0, amp, se_all[:, 1], se_all[:, 0], None)
    if n < 4:
        return same
    params = tuple(q for q, sd in (param_sd or {}).items()
                   if sd is not None and sd > 0 and math.isfinite(sd) and _value(state, q) > 0)
    d = 2 + len(params)
    steps = np.diff(k_idx)
    ft, fa, J = motion_map(state, t0[:-1], amp[:-1], steps, params)
    bad = ~(np.isfinite(ft) & np.isfinite(fa) & np.isfinite(J).all(axis=(1, 2)))
    m = int(np.argmax(bad)) + 1 if bad.any() else n          # windows [0, m) are linked
    if m < 4:
        return same
    z = np.column_stack([t0[:m], amp[:m]])
    own = np.column_stack([se_own[:m, 1], se_own[:m, 0]]) ** 2          # var of (t, A)
    common = np.sqrt(np.clip(np.column_stack([se_all[:m, 1], se_all[:m, 0]]) ** 2 - own,
                             0.0, None))
    # x = (t, A, the parameters' deviations); x_{j+1} = f(z_j) + J (x_j - (z_j, 0))
    F = np.tile(np.eye(d), (m - 1, 1, 1))
    F[:, :2, :] = J[:m - 1]
    offset = np.zeros((m - 1, d))
    offset[:, :2] = np.column_stack([ft[:m - 1], fa[:m - 1]]) \
        - np.einsum("jab,jb->ja", J[:m - 1, :, :2], z[:-1])
    x0 = np.r_[z[0], np.zeros(d - 2)]
    # the first turning point's prior: none to speak of (its measurement tells it)
    P0 = np.diag(np.r_[1e6 * own[0], [param_sd[q] ** 2 for q in params]])
    base = np.median(own, axis=0)
    Q = np.zeros((len(Q_GRID), m - 1, d, d))
    Q[:, :, 0, 0] = Q_GRID[:, None] * base[0] * steps[None, :m - 1]
    Q[:, :, 1, 1] = Q_GRID[:, None] * base[1] * steps[None, :m - 1]
    # the process noise of the largest likelihood (the filter alone, every one at once),
    # then the smoother with it alone: the histories of one, not of all
    best = int(np.argmax(_rts(z, own, F, offset, Q, x0, P0, smooth=False)))
    xs, Ps, Cs, _ = _rts(z, own, F, offset, Q[best:best + 1], x0, P0)
    x = xs[0]
    se = np.sqrt(np.einsum("jii->ji", Ps[0][:, :2, :2]) + common ** 2)
    if common_root is not None:
        root = common_root[:m, ::-1]                                    # (t, A) order
    else:                               # one factor each for t and A, alike in every window
        root = np.zeros((m, 2, 2))
        root[:, 0, 0], root[:, 1, 1] = common[:, 0], common[:, 1]
    return SmoothedTurns(np.r_[x[:, 0], t0[m:]], np.r_[x[:, 1], amp[m:]],
                         np.r_[se[:, 0], se_all[m:, 1]], np.r_[se[:, 1], se_all[m:, 0]],
                         float(Q_GRID[best]), m, Ps[0], Cs[0], root)


def _rts(z: np.ndarray, r: np.ndarray, F: np.ndarray, offset: np.ndarray, Q: np.ndarray,
         x0: np.ndarray, P0: np.ndarray, smooth: bool = True):
    """Kalman filter and RTS smoother of x_{j+1} = offset_j + F_j x_j + w (cov Q[:, j]),
    z_j = (x_j)_{0,1} + v (diagonal variances r_j), x_0 ~ N(x0, P0), for every process
    noise of Q at once. Returns the smoothed states (q, n, d), covariances (q, n, d, d), the
    smoother's gains (q, n - 1, d, d) and the log-likelihoods (q,); with ``smooth`` False
    the log-likelihoods alone (the filter keeps no history)."""
    nq, n, d = Q.shape[0], len(z), len(x0)
    keep = n if smooth else 1               # the filter's history, or its last step only
    xf, Pf = np.zeros((nq, keep, d)), np.zeros((nq, keep, d, d))
    xp, Pp = np.zeros((nq, keep, d)), np.zeros((nq, keep, d, d))
    ll = np.zeros(nq)

    def update(x, P, j):
        S = P[:, :2, :2] + np.diag(r[j])
        Si = np.linalg.inv(S)
        v = z[j] - x[:, :2]
        K = P[:, :, :2] @ Si                                       # (q, d, 2)
        return (x + np.einsum("qab,qb->qa", K, v), P - K @ P[:, :2, :],
                -0.5 * (np.einsum("qa,qab,qb->q", v, Si, v) + np.log(np.linalg.det(S))))

    x = np.broadcast_to(x0, (nq, d)).copy()
    P = np.broadcast_to(P0, (nq, d, d)).copy()
    xf[:, 0], Pf[:, 0], _ = update(x, P, 0)
    for j in range(1, n):
        i, h = (j, j - 1) if smooth else (0, 0)
        xp[:, i] = offset[j - 1] + xf[:, h] @ F[j - 1].T
        Pp[:, i] = F[j - 1] @ Pf[:, h] @ F[j - 1].T + Q[:, j - 1]
        xf[:, i], Pf[:, i], l = update(xp[:, i], Pp[:, i], j)
        ll += l
    if not smooth:
        return ll
    xs, Ps = xf.copy(), Pf.copy()
    Cs = np.zeros((nq, n - 1, d, d))
    for j in range(n - 2, -1, -1):
        C = Cs[:, j] = Pf[:, j] @ F[j].T @ np.linalg.inv(Pp[:, j + 1])
        xs[:, j] = xf[:, j] + np.einsum("qab,qb->qa", C, xs[:, j + 1] - xp[:, j + 1])
        Ps[:, j] = Pf[:, j] + C @ (Ps[:, j + 1] - Pp[:, j + 1]) @ np.swapaxes(C, -1, -2)
    return xs, Ps, Cs, ll
