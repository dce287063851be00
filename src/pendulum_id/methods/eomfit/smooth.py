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

from dataclasses import dataclass

import numpy as np

from pendulum_id.methods.eomfit.chain import predict_next
from pendulum_id.methods.eomfit.fit import FitState

#: The process noise per half swing tried, as a share of the windows' median own variance.
Q_GRID = np.array([0.0, 1e-3, 3e-3, 1e-2, 3e-2, 0.1, 0.3, 1.0, 3.0, 10.0, 100.0])


@dataclass
class SmoothedTurns:
    """Turning times and amplitudes after smoothing, their standard errors (the own part
    smoothed, the common part kept), and the process-noise share chosen (None: not smoothed).

    The first ``linked`` turning points are smoothed; ``P`` (linked, 2, 2) and ``C``
    (linked - 1, 2, 2) are the smoother's covariances of (t, A) and gains, ``common``
    (linked, 2) the standard errors' common part; the rest keep their standard errors.
    """

    t0: np.ndarray
    amp: np.ndarray
    se_t: np.ndarray
    se_a: np.ndarray
    q_share: float | None
    linked: int = 0
    P: np.ndarray | None = None
    C: np.ndarray | None = None
    common: np.ndarray | None = None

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
        gm = g[:m]
        own = float(np.einsum("ja,jab,jb->", gm, self.P, gm))
        h = np.zeros(2)                 # sum over j < k of (C_j ... C_{k-1})^T g_j
        cross = 0.0
        for k in range(1, m):
            h = self.C[k - 1].T @ (h + gm[k - 1])
            cross += float(h @ self.P[k] @ gm[k])
        common = float(((gm * self.common).sum(axis=0) ** 2).sum())
        return own + 2.0 * cross + common + rest

    def time_difference_se(self, j: np.ndarray, lag: int) -> np.ndarray:
        """Standard errors of t_{j + lag} - t_j (a period for lag 2), for each ``j``."""
        j = np.asarray(j, dtype=np.int64)
        k = j + lag
        out = np.hypot(self.se_t[j], self.se_t[k])
        inside = k < self.linked
        if inside.any():
            jj, kk = j[inside], k[inside]
            G = np.tile(np.eye(2), (len(jj), 1, 1))
            for s in range(lag):                        # C_j C_{j+1} ... C_{k-1}
                G = G @ self.C[jj + s]
            cov = (G @ self.P[kk])[:, 0, 0]
            var = self.P[jj, 0, 0] + self.P[kk, 0, 0] - 2.0 * cov \
                + (self.common[kk, 0] - self.common[jj, 0]) ** 2
            out[inside] = np.sqrt(np.clip(var, 0.0, None))
        return out


def motion_map(state: FitState, t0: np.ndarray, amp: np.ndarray, steps: np.ndarray):
    """The turning point ``steps`` half swings after each (t0, amp) by the equation of motion,
    and the map's Jacobian d(t, A)/d(t0, amp): t, A (n,), J (n, 2, 2). NaN where a chain
    sticks (dry friction) or fails."""
    t, a = np.array(t0, float), np.array(amp, float)
    J = np.tile(np.eye(2), (len(t), 1, 1))
    for s in range(int(steps.max()) if len(steps) else 0):
        go = np.flatnonzero(steps > s)
        h = np.maximum(np.abs(a[go]) * 1e-4, 1e-7)
        n = len(go)
        with np.errstate(invalid="ignore", over="ignore"):
            tn, an = predict_next(state, np.r_[t[go], t[go]], np.r_[a[go], a[go] + h])
        step = np.zeros((n, 2, 2))
        step[:, 0, 0] = 1.0
        step[:, 0, 1] = (tn[n:] - tn[:n]) / h            # d tau / dA
        step[:, 1, 1] = (an[n:] - an[:n]) / h            # dF / dA
        J[go] = step @ J[go]
        # held by dry friction at this turning point (as in stop.follow_chains)
        stuck = ~(tn[:n] > t[go]) | (state.law.dry >= state.w02 * np.abs(np.sin(a[go])))
        t[go], a[go] = np.where(stuck, np.nan, tn[:n]), np.where(stuck, np.nan, an[:n])
    return t, a, J


def smooth_turns(state: FitState, k_idx: np.ndarray, t0: np.ndarray, amp: np.ndarray,
                 se_own: np.ndarray, se_all: np.ndarray) -> SmoothedTurns:
    """The measured turning points (``t0``, ``amp``) of windows ``k_idx``, smoothed.

    ``se_own`` (n, 2): the standard errors of (A, t) from each window's own samples;
    ``se_all`` (n, 2): with the globals' share. The sequence is smoothed up to the first
    turning point the motion cannot carry on (a stick); the rest stays as measured.
    """
    n = len(t0)
    same = SmoothedTurns(t0, amp, se_all[:, 1], se_all[:, 0], None)
    if n < 4:
        return same
    steps = np.diff(k_idx)
    ft, fa, J = motion_map(state, t0[:-1], amp[:-1], steps)
    bad = ~(np.isfinite(ft) & np.isfinite(fa) & np.isfinite(J).all(axis=(1, 2)))
    m = int(np.argmax(bad)) + 1 if bad.any() else n          # windows [0, m) are linked
    if m < 4:
        return same
    z = np.column_stack([t0[:m], amp[:m]])
    own = np.column_stack([se_own[:m, 1], se_own[:m, 0]]) ** 2          # var of (t, A)
    common = np.sqrt(np.clip(np.column_stack([se_all[:m, 1], se_all[:m, 0]]) ** 2 - own,
                             0.0, None))
    J = J[:m - 1]
    offset = np.column_stack([ft[:m - 1], fa[:m - 1]]) - np.einsum("jab,jb->ja", J, z[:-1])
    base = np.median(own, axis=0)
    Q = Q_GRID[:, None, None, None] * (base[None, None, :, None] * np.eye(2)) \
        * steps[None, :m - 1, None, None]                                  # (q, j, 2, 2)
    xs, Ps, Cs, ll = _rts(z, own, J, offset, Q)
    best = int(np.argmax(ll))
    x = xs[best]
    se = np.sqrt(np.einsum("jii->ji", Ps[best]) + common ** 2)
    return SmoothedTurns(np.r_[x[:, 0], t0[m:]], np.r_[x[:, 1], amp[m:]],
                         np.r_[se[:, 0], se_all[m:, 1]], np.r_[se[:, 1], se_all[m:, 0]],
                         float(Q_GRID[best]), m, Ps[best], Cs[best], common)


def _rts(z: np.ndarray, r: np.ndarray, J: np.ndarray, offset: np.ndarray, Q: np.ndarray):
    """Kalman filter and RTS smoother of x_{j+1} = offset_j + J_j x_j + w (cov Q[:, j]),
    z_j = x_j + v (diagonal variances r_j), for every process noise of Q at once.
    Returns the smoothed states (q, n, 2), covariances (q, n, 2, 2), the smoother's gains
    (q, n - 1, 2, 2) and the log-likelihoods (q,)."""
    nq, n = Q.shape[0], len(z)
    I2 = np.eye(2)
    xf, Pf = np.zeros((nq, n, 2)), np.zeros((nq, n, 2, 2))
    xp, Pp = np.zeros((nq, n, 2)), np.zeros((nq, n, 2, 2))
    ll = np.zeros(nq)
    xf[:, 0], Pf[:, 0] = z[0], np.diag(r[0])
    for j in range(1, n):
        xp[:, j] = offset[j - 1] + xf[:, j - 1] @ J[j - 1].T
        Pp[:, j] = J[j - 1] @ Pf[:, j - 1] @ J[j - 1].T + Q[:, j - 1]
        S = Pp[:, j] + np.diag(r[j])
        Si = np.linalg.inv(S)
        v = z[j] - xp[:, j]
        ll -= 0.5 * (np.einsum("qa,qab,qb->q", v, Si, v) + np.log(np.linalg.det(S)))
        K = Pp[:, j] @ Si
        xf[:, j] = xp[:, j] + np.einsum("qab,qb->qa", K, v)
        Pf[:, j] = (I2 - K) @ Pp[:, j]
    xs, Ps = xf.copy(), Pf.copy()
    Cs = np.zeros((nq, n - 1, 2, 2))
    for j in range(n - 2, -1, -1):
        C = Cs[:, j] = Pf[:, j] @ J[j].T @ np.linalg.inv(Pp[:, j + 1])
        xs[:, j] = xf[:, j] + np.einsum("qab,qb->qa", C, xs[:, j + 1] - xp[:, j + 1])
        Ps[:, j] = Pf[:, j] + C @ (Ps[:, j + 1] - Pp[:, j + 1]) @ np.swapaxes(C, -1, -2)
    return xs, Ps, Cs, ll
