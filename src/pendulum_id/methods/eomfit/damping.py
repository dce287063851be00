"""The damping law from the amplitude decay.

Each half swing loses |A_k| - |A_{k+1}| of amplitude. For small damping that loss is linear in
the coefficients of the law,

    dA_k = b * G_b(A_k) + c * G_c(A_k) + mu * G_mu(A_k),

where G_x(A) is the loss per unit coefficient, computed by integrating the equation of motion
(:mod:`motion`) through the half swing. Every combination of viscous (b), quadratic (c) and dry
(mu) damping is fitted by non-negative least squares, then by Gauss-Newton on the loss itself
(:func:`half_swing_loss`): air drag at large angles takes degrees a half swing, where the loss
is no longer linear in c, and the linear fit reads it as viscous + quadratic. The law with the
lowest BIC is the one reported.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from pendulum_id.methods.eomfit.motion import (
    TABLE_MAX_AMPLITUDE,
    DampingLaw,
    barycentric_weights,
    chebyshev_points,
    grid_step,
    integrate_half_swings,
    period_at_amplitude,
    stack_laws,
)

TERMS = ("viscous", "quadratic", "dry")
#: Unit coefficients for the finite differences: small enough to stay linear.
_UNIT = {"viscous": 1e-3, "quadratic": 1e-3, "dry": 1e-3}
#: Gauss-Newton steps on the exact loss per candidate law (a fixed budget), and the relative
#: change of the coefficients that ends them sooner.
GN_STEPS = 6
GN_TOL = 1e-5


def _law(terms, coef) -> DampingLaw:
    return DampingLaw(**{TERMS[i]: float(c) for i, c in zip(terms, coef)})


def _law_name(terms) -> str:
    """The law of the terms (indices into TERMS) by name, as :attr:`DampingFit.name`."""
    return "+".join(TERMS[i] for i in terms) or "none"


def refine_law(a: np.ndarray, loss: np.ndarray, w: np.ndarray, w02: float, terms,
               coef: np.ndarray) -> tuple[np.ndarray, float, np.ndarray] | None:
    """The coefficients of law ``terms`` fitted to the observed ``loss`` at amplitudes ``a``
    (weights ``w``) through the exact loss per half swing, from ``coef``: (coefficients,
    weighted residual sum of squares, Jacobian at the solution); None where a coefficient
    leaves the positive (the smaller law, fitted on its own). :func:`refine_laws` for one."""
    return refine_laws(a, loss, w, w02, [(terms, coef)])[0]


def refine_laws(a: np.ndarray, loss: np.ndarray, w: np.ndarray, w02: float,
                candidates: list) -> list:
    """:func:`refine_law` for each (terms, coef) of ``candidates``, their Gauss-Newton steps in
    lock step: each round integrates the half swings of every candidate still going in one
    call (:func:`half_swing_losses`; the cost is per step of the integration, not per half
    swing), and each candidate's numbers are those it has on its own."""
    sw = np.sqrt(w)
    coefs = [np.array(coef, float) for _, coef in candidates]
    # the Jacobian once, at the linear solution, by forward differences; the steps reuse it
    # (the coefficients move by little from there, and each step then costs one integration
    # of the half swings instead of one per coefficient more)
    laws, hs = [], []
    for (terms, _), coef in zip(candidates, coefs):
        laws.append(_law(terms, coef))
        for j in range(len(terms)):
            h = max(1e-4 * coef[j], 1e-7)
            c2 = coef.copy()
            c2[j] += h
            laws.append(_law(terms, c2))
            hs.append(h)
    losses = iter(half_swing_losses(a, w02, laws))
    steps = iter(hs)
    preds, Js = [], []
    for terms, _ in candidates:
        pred = next(losses)
        J = np.empty((len(a), len(terms)))
        for j in range(len(terms)):
            J[:, j] = (next(losses) - pred) / next(steps)
        preds.append(pred)
        Js.append(J)
    Jws = [J * sw[:, None] for J in Js]
    out: list = [None] * len(candidates)
    going = list(range(len(candidates)))
    for _ in range(GN_STEPS):
        moved = []
        for i in going:
            step = np.linalg.lstsq(Jws[i], (loss - preds[i]) * sw, rcond=None)[0]
            coefs[i] = coefs[i] + step
            if not np.any(coefs[i] <= 0):       # else None: the smaller law, fitted on its own
                moved.append((i, step))
        if not moved:
            going = []
            break
        new = half_swing_losses(a, w02, [_law(candidates[i][0], coefs[i]) for i, _ in moved])
        going = []
        for (i, step), pred in zip(moved, new):
            preds[i] = pred
            if np.all(np.abs(step) <= GN_TOL * np.abs(coefs[i])):
                out[i] = (coefs[i], float((w * (loss - pred) ** 2).sum()), Js[i])
            else:
                going.append(i)
    for i in going:                             # the steps spent, not converged
        out[i] = (coefs[i], float((w * (loss - preds[i]) ** 2).sum()), Js[i])
    return out


def nnls(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, float]:
    """Non-negative least squares, min ||A x - b|| over x >= 0, for a few columns: exact by
    trying every support.

    The optimum is the plain least-squares solution on its own support (the columns where it
    is positive): the unconstrained solution when it has no negative coefficient, else the
    best, by residual, of the least-squares solutions on the subsets of the columns that have
    none (x = 0 among them). 2^p small problems: for the damping law's p <= 3 columns quicker
    than importing scipy.optimize (0.2 s and more) for its ``nnls``, whose (x, ||A x - b||)
    this returns.
    """
    A = np.asarray(A, dtype=float)
    b = np.asarray(b, dtype=float)
    p = A.shape[1]
    x = np.linalg.lstsq(A, b, rcond=None)[0]
    if np.all(x >= 0):
        return x, float(np.linalg.norm(A @ x - b))
    best, best_r = np.zeros(p), float(np.linalg.norm(b))
    for size in range(p - 1, 0, -1):
        for cols in itertools.combinations(range(p), size):
            xs = np.linalg.lstsq(A[:, cols], b, rcond=None)[0]
            if np.any(xs < 0):
                continue
            r = float(np.linalg.norm(A[:, cols] @ xs - b))
            if r < best_r:
                best, best_r = np.zeros(p), r
                best[list(cols)] = xs
    return best, best_r


@dataclass
class DampingFit:
    """The identified law, its coefficients' standard errors and how the candidates fared."""

    law: DampingLaw
    terms: tuple[str, ...]
    se: dict[str, float]
    bic: dict[str, float]
    rms_residual: float          # rad, per half swing
    #: The laws tested against the samples past the last measured amplitude (the ``tail`` of
    #: :func:`fit_damping`): their chi^2 there, less the lowest.
    tail_chi2: dict[str, float] = field(default_factory=dict)

    @property
    def name(self) -> str:
        """The terms of the law joined by '+', "none" without damping."""
        return "+".join(self.terms) if self.terms else "none"

    def to_dict(self) -> dict:
        """The law as plain data (the JSON ``damping``)."""
        return {"law": self.name,
                "viscous_per_s": self.law.viscous, "quadratic_per_rad": self.law.quadratic,
                "dry_rad_s2": self.law.dry,
                "se": self.se, "bic": self.bic, "rms_residual_deg": math.degrees(self.rms_residual),
                **({"tail_chi2": self.tail_chi2} if self.tail_chi2 else {})}


def half_swing_loss(amplitude: np.ndarray, w02: float, law: DampingLaw) -> np.ndarray:
    """|A| - |A_next| over one half swing from each amplitude (rad) under ``law``."""
    return half_swing_losses(amplitude, w02, [law])[0]


def half_swing_losses(amplitude: np.ndarray, w02: float, laws: list[DampingLaw]) -> np.ndarray:
    """:func:`half_swing_loss` under each of ``laws`` (len(laws), n), the half swings of all
    integrated in one call (:func:`motion.stack_laws`: the same numbers as one by one)."""
    amplitude = np.asarray(amplitude, dtype=float)
    a = np.abs(amplitude)
    low = float(a.min()) if len(a) else 0.0
    smooth = [i for i, law in enumerate(laws) if _smooth_loss(law, w02, low)]
    if len(amplitude) > LOSS_NODES_FROM and smooth and np.all(np.isfinite(a)) \
            and a.max() <= TABLE_MAX_AMPLITUDE and np.ptp(a) > 0.0:
        # the laws whose loss is analytic over the amplitudes (_smooth_loss) from their
        # losses at Chebyshev nodes (within 3e-9 rad of each half swing integrated, the
        # turning point's own interpolation the floor), the others half swing by half swing
        nodes = chebyshev_points(float(a.min()), float(a.max()), LOSS_NODES)
        at_nodes = _losses(nodes, w02, [laws[i] for i in smooth])
        # a law under which a node's half swing does not turn (over-damped) is no smooth
        # function of the amplitude there: half swing by half swing
        turns = np.all(at_nodes < nodes, axis=1)
        out = np.empty((len(laws), len(amplitude)))
        interpolated = [i for i, ok in zip(smooth, turns) if ok]
        out[interpolated] = at_nodes[turns] @ barycentric_weights(nodes, a).T
        rest = [i for i in range(len(laws)) if i not in interpolated]
        if rest:
            out[rest] = _losses(amplitude, w02, [laws[i] for i in rest])
        return out
    return _losses(amplitude, w02, laws)


#: :func:`half_swing_losses` of more amplitudes than this takes the laws whose loss is
#: analytic over them from their losses at LOSS_NODES Chebyshev nodes.
LOSS_NODES_FROM = 64
LOSS_NODES = 24
#: Under dry friction the loss is analytic in A above LOSS_DRY_MARGIN times the sticking
#: angle asin(mu / omega0^2): a half swing from below it sticks at once (no loss), and one
#: from below twice it turns on its own side (|A_next| has a kink there).
LOSS_DRY_MARGIN = 3.0


def _smooth_loss(law: DampingLaw, w02: float, low: float) -> bool:
    """Whether the loss per half swing under ``law`` is analytic for amplitudes from ``low``
    (rad) on: always without dry friction, above LOSS_DRY_MARGIN sticking angles with it."""
    if not law.dry:
        return True
    ratio = law.dry / w02
    return bool(ratio < 1.0 and low > LOSS_DRY_MARGIN * math.asin(ratio))


def _losses(amplitude: np.ndarray, w02: float, laws: list[DampingLaw]) -> np.ndarray:
    """:func:`half_swing_losses`, each half swing integrated."""
    w0 = math.sqrt(w02)
    h = grid_step(w0) / 2.0
    big = float(np.max(np.abs(amplitude))) if len(amplitude) else 0.0
    n = int(math.ceil(0.6 * float(period_at_amplitude(min(big, 3.0), w0)) / h)) + 2
    k = len(amplitude)
    out = np.empty((len(laws), k))
    # at most HALF_SWINGS_AT_ONCE half swings a call: the memory of a long recording's
    # thousands of amplitudes stays that of a call (each half swing's numbers are its own)
    block = max(1, HALF_SWINGS_AT_ONCE // max(len(laws), 1))
    for i in range(0, k, block):
        a = amplitude[i:i + block]
        hs = integrate_half_swings(np.tile(a, len(laws)), 1, w02, stack_laws(laws, len(a)), h,
                                   n, until_turn=True)
        nxt = np.where(np.isfinite(hs.phi_turn), np.abs(hs.phi_turn), 0.0)
        out[:, i:i + block] = np.abs(a) - nxt.reshape(len(laws), len(a))
    return out


#: Half swings :func:`half_swing_losses` integrates in one call.
HALF_SWINGS_AT_ONCE = 5_000


def loss_basis(amplitude: np.ndarray, w02: float) -> np.ndarray:
    """G (n, 3): the loss per unit of each coefficient at each amplitude."""
    losses = half_swing_losses(amplitude, w02, [DampingLaw()] + [DampingLaw(**{term: _UNIT[term]})
                                                                  for term in TERMS])
    return np.column_stack([(losses[1 + i] - losses[0]) / _UNIT[term]
                            for i, term in enumerate(TERMS)])


#: :func:`fit_damping`'s ``tail``: the laws within this much of the lowest BIC are tested
#: against the samples past the last measured amplitude.
TAIL_BIC = 10.0


def fit_damping(amplitudes: np.ndarray, w02: float, se: np.ndarray | None = None,
                use: np.ndarray | None = None, require: tuple[str, ...] = (),
                tail: Callable[[list[DampingLaw]], np.ndarray] | None = None) -> DampingFit:
    """Identify the damping law from successive amplitudes (signed, alternating, rad).

    Parameters
    ----------
    amplitudes : ndarray
        Consecutive turning-point angles, one half swing apart.
    se : ndarray, optional
        Their standard errors (weights the losses); equal weights if omitted.
    use : ndarray of bool, optional
        Which amplitudes are measured; a loss counts where both of its half swing's ends are.
        All if omitted.
    require : tuple of str, optional
        Terms (of ``TERMS``) every candidate law has.
    tail : callable, optional
        The chi^2 of the samples past the last measured amplitude under each of the laws it
        is given, the motion carried on from that amplitude by the law: where the swing has
        faded into the noise of each window, the samples together still tell how fast it
        went on fading. Where the law of the lowest BIC has no dry friction, the laws
        without it within TAIL_BIC of that BIC are then ranked by their BIC plus that chi^2
        (both -2 log of a likelihood, the amplitudes' and the tail's: they are independent
        data).
    """
    a = np.abs(np.asarray(amplitudes, dtype=float))
    pair = np.ones(max(len(a) - 1, 0), bool) if use is None else \
        np.asarray(use[:-1], bool) & np.asarray(use[1:], bool)
    if pair.sum() < 3:
        return DampingFit(DampingLaw(), (), {}, {}, math.nan)
    loss = (a[:-1] - a[1:])[pair]
    G = loss_basis(a[:-1][pair], w02)
    if se is None:
        w = np.ones(len(loss))
    else:
        s2 = (np.asarray(se[:-1]) ** 2 + np.asarray(se[1:]) ** 2)[pair]
        w = 1.0 / np.maximum(s2, np.median(s2) * 1e-2)
    sw = np.sqrt(w)
    n = len(loss)
    fits = []
    bic = {}
    # the linear fit of every candidate law, then their exact fits together (refine_laws)
    candidates = []
    for p in range(0, 4):
        for terms in itertools.combinations(range(3), p):
            if any(TERMS.index(r) not in terms for r in require):
                continue
            if p == 0:
                candidates.append((terms, np.zeros(0)))
                continue
            Gs = G[:, terms] * sw[:, None]
            coef, rnorm = nnls(Gs, loss * sw)
            if np.any(coef <= 0):
                continue                # a term at its bound is the smaller law, counted there
            candidates.append((terms, coef))
    fitted = [c for c in candidates if c[0]]
    exact_fits = dict(zip([terms for terms, _ in fitted],
                          refine_laws(a[:-1][pair], loss, w, w02, fitted) if fitted else []))
    for terms, coef in candidates:
        p = len(terms)
        if p == 0:
            rss = float((w * loss ** 2).sum())
        else:
            exact = exact_fits[terms]
            if exact is None:
                continue
            coef, rss, J = exact
        name = _law_name(terms)
        bic[name] = n * math.log(max(rss / n, 1e-300)) + p * math.log(n)
        fits.append((bic[name], terms, coef, rss, J if p else None))
    if not fits:                    # no candidate law with the terms required held
        return DampingFit(DampingLaw(), (), {}, bic, math.nan)
    best = min(fits, key=lambda f: f[0])
    tail_chi2 = {}
    # laws without dry friction only, where the BIC's best has none: under dry friction the
    # carried motion ends where the law makes it stick, which a coefficient a few percent
    # off moves by swings (the stop is found from the data, :mod:`stop`), and the tail then
    # tells that time rather than the decay (a dry law 152 behind viscous on a swing that
    # did stick, bench_sweep --seed 1 #75)
    dry = TERMS.index("dry")
    near = [f for f in fits if f[0] <= best[0] + TAIL_BIC and dry not in f[1]] \
        if dry not in best[1] else []
    if tail is not None and len(near) > 1:
        chi2 = np.asarray(tail([_law(f[1], f[2]) for f in near]), dtype=float)
        if np.isfinite(chi2).all():
            chi2 = chi2 - chi2.min()
            tail_chi2 = {_law_name(f[1]): float(c) for f, c in zip(near, chi2)}
            best = near[int(np.argmin([f[0] + c for f, c in zip(near, chi2)]))]
    _, terms, coef, rss, J = best
    kw = {TERMS[i]: float(c) for i, c in zip(terms, coef)}
    se_out = {}
    if terms:
        Js = J * sw[:, None]
        dof = max(n - len(terms), 1)
        cov = np.linalg.pinv(Js.T @ Js) * rss / dof
        se_out = {TERMS[i]: float(math.sqrt(max(cov[j, j], 0.0))) for j, i in enumerate(terms)}
    pred = half_swing_loss(a[:-1][pair], w02, DampingLaw(**kw))
    resid = loss - pred
    return DampingFit(DampingLaw(**kw), tuple(TERMS[i] for i in terms), se_out, bic,
                      float(np.sqrt(np.mean(resid ** 2))), tail_chi2)


def delta_at(amplitude: np.ndarray, w02: float, law: DampingLaw) -> np.ndarray:
    """delta (1/s) the law implies at each amplitude: ln(A_after_one_period/A)/T."""
    a = np.abs(np.asarray(amplitude, dtype=float))
    l1 = half_swing_loss(a, w02, law)
    a1 = a - l1
    a2 = a1 - half_swing_loss(a1, w02, law)
    w0 = math.sqrt(w02)
    T = 0.5 * (period_at_amplitude(a, w0) + period_at_amplitude(np.maximum(a2, 0), w0))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.log(a2 / a) / T
