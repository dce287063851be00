"""Standard errors of the windows' amplitudes and times with everything they trade with free.

The covariance :func:`fit.fit` reports is that of its own unknowns (A_k, t_k, omega0^2, the
sensor model, the radius where it is free) with the damping law held, and it counts a sample
once for every window that holds it. Both make the amplitudes' standard errors far too small
(docs/design.md §3, "Standard errors"):

- the damping law: a decay per swing that depends on the amplitude (air drag: a loss of
  c A^2 a half swing, a relative loss of c A) tells c A, not c and A apart. A law held fixed
  pins the scale of every amplitude through it, so the fit's covariance puts no variance
  along the direction (A_k (1 + s), c / (1 + s), the gains along) that the data hold only
  by the pendulum's nonlinearity. The law's coefficients are globals here;
- a radius held at the value given (:func:`chain.fit_recording`) is known as well as its
  prior (the given value, RADIUS_PRIOR wide) and the data make it: free here, with that prior;
- windows overlap (each reaches half a window past its neighbours' turning points): the
  sums over the windows count each sample about m times, so the information they give on
  the globals is counted m times over. It enters here once.

With the locals eliminated (Schur complement over the 2 x 2 blocks U_k, cross terms C_k),
the globals' information is

    S = (V - sum_k C_k U_k^-1 C_k^T) / m + prior + rests,   cov_G = S^-1

and a window's (A_k, t_k) covariance U_k^-1 + U_k^-1 C_k cov_G C_k^T U_k^-1.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from pendulum_id.core.progress import Progress, span
from pendulum_id.methods.eomfit.chain import ImprovedFit
from pendulum_id.methods.eomfit.fit import (
    BEND,
    N_GLOBAL,
    active_globals,
    full_globals,
    FitState,
    Samples,
    _inv,
    _prior,
    _rest_terms,
    _with_release,
    fit,
    jacobian_blocks,
)
from pendulum_id.methods.eomfit.motion import DampingLaw

#: Relative step of a damping coefficient for its derivatives.
LAW_STEP = 1e-3
#: A joint step changes a damping coefficient by at most this factor.
LAW_STEP_LIMIT = 1.5
#: At most this many joint steps of the damping law (:func:`refine_law`); a step that lowers
#: the fit's cost (a chi^2) by less than LAW_REFINE_GAIN moved the law by less than its
#: noise, and the next would move it less (on the swinging hour the first gained 0.7, the
#: second nothing, for 1 s). A step whose linear model predicts less is not fitted at all.
LAW_REFINE_ROUNDS = 2
LAW_REFINE_GAIN = 1.0


def overlap(state: FitState, samples: Samples) -> float:
    """How many windows hold a sample, on average over the samples any window holds (each
    sample weighted by its count of raw samples)."""
    win = state.windows
    if not len(win):
        return 1.0
    cum = np.concatenate([[0.0], np.cumsum(samples.count)])
    counted = float((cum[win.stop] - cum[win.start]).sum())
    cover = np.zeros(len(samples.t) + 1)
    np.add.at(cover, win.start, 1.0)
    np.add.at(cover, win.stop, -1.0)
    held = np.cumsum(cover)[:-1] > 0
    covered = float(samples.count[held].sum())
    return max(counted / covered, 1.0) if covered > 0 else 1.0


def joint_system(state: FitState, samples: Samples, terms: tuple[str, ...],
                 radius_sd: float | None = None, once: bool = True,
                 noise_scale: float = 1.0):
    """The normal equations of the fit with the damping coefficients ``terms`` among the
    globals (after them, in that order), the locals eliminated.

    Gauss-Newton as the fit's own (:func:`fit.jacobian_blocks`), the law's derivatives by
    forward differences (a step of LAW_STEP of each coefficient). A radius held (no prior)
    is free with a prior ``radius_sd`` wide where that is given; with ``once`` the windows'
    information counts each sample once (:func:`overlap`). The data's information (the
    windows' and the rests') is that of a noise ``noise_scale`` times the one the fit is
    weighted by; the priors' stays what it is.

    Returns S (G, G) and its right-hand side (G,) over the globals, which of them are free,
    and U_k^-1 (K, 2, 2) and the cross terms C_k (K, 2, G) of the windows.
    """
    K, n = len(state.windows), len(terms)
    G = N_GLOBAL + n
    # the Jacobians' columns: the globals the readings depend on (fit.active_globals), then
    # the law's; the normal equations of all globals from them (0 for the bend where held)
    cols = np.r_[active_globals(state), N_GLOBAL + np.arange(n)]
    Gc = len(cols)
    steps = np.array([LAW_STEP * getattr(state.law, t) for t in terms])
    laws = [replace(state.law, **{t: getattr(state.law, t) + h}) for t, h in zip(terms, steps)]
    U, Cc, gl = np.zeros((K, 2, 2)), np.zeros((K, 2, Gc)), np.zeros((K, 2))
    Vc, gc = np.zeros((Gc, Gc)), np.zeros(Gc)
    for sel, w, r, Jl, Jg, JL in jacobian_blocks(state, samples, laws, steps):
        Jx = np.concatenate([Jg, JL], axis=-1)                          # (k, m, 2, Gc)
        # the sums over samples and channels as matrix products per window, as
        # fit._accumulate forms them (the three-operand einsums took 9 times as long)
        k = len(sel)
        Jl2, Jx2, r2 = Jl.reshape(k, -1, 2), Jx.reshape(k, -1, Gc), r.reshape(k, -1, 1)
        wJl = (Jl * w[..., None]).reshape(k, -1, 2).transpose(0, 2, 1)   # (k, 2, m*2)
        wJx = (Jx * w[..., None]).reshape(k, -1, Gc).transpose(0, 2, 1)  # (k, Gc, m*2)
        U[sel] = wJl @ Jl2
        Cc[sel] = wJl @ Jx2
        gl[sel] = (wJl @ r2)[..., 0]
        Vc += (wJx @ Jx2).sum(axis=0)
        gc += (wJx @ r2)[..., 0].sum(axis=0)
    Cx, Vx, gx = full_globals(cols, G, Cc, Vc, gc)
    # the release's time (fit._release_term): the first window's and omega0^2's
    U, Cx, gl, Vx, gx = _with_release(state, U, Cx, gl, Vx, gx)
    info = 1.0 / noise_scale ** 2
    U, Cx, gl, Vx, gx = U * info, Cx * info, gl * info, Vx * info, gx * info
    Ui = _inv(U + 1e-12 * np.eye(2))
    m = overlap(state, samples) if once else 1.0
    S = (Vx - np.einsum("kia,kij,kjb->ab", Cx, Ui, Cx)) / m
    rhs = (gx - np.einsum("kia,kij,kj->a", Cx, Ui, gl)) / m
    held = replace(state, radius_prior=(state.radius, radius_sd)) \
        if state.radius_prior is None and radius_sd else state
    # the priors at their own widths: the data's information is scaled instead (the fit
    # weighs the priors down by the same ratio, fit.FitState.prior_weight)
    held = replace(held, prior_weight=1.0)
    P, pull, _ = _prior(held, held.global_vector())
    S[:N_GLOBAL, :N_GLOBAL] += np.diag(P)
    rhs[:N_GLOBAL] += pull
    for (u, c, gr, v, g2) in _rest_terms(state)[1]:
        S[:N_GLOBAL, :N_GLOBAL] += info * (v - np.outer(c, c) / (u + 1e-12))
        rhs[:N_GLOBAL] += info * (g2 - c * gr / (u + 1e-12))
    free = np.ones(G, bool)
    free[BEND] = state.bend
    free[N_GLOBAL - 1] = held.radius_prior is not None
    return S, rhs, free, Ui, Cx


def joint_errors(state: FitState, samples: Samples, terms: tuple[str, ...] = (),
                 radius_sd: float | None = None, noise_scale: float = 1.0
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Standard errors of (A_k, t_k) (K, 2) and of the globals (N_GLOBAL,) at ``state``, a
    converged fit, with the damping coefficients ``terms`` free, a held radius free with a
    prior ``radius_sd`` wide, each sample counted once (see the module's notes) and the
    data's noise ``noise_scale`` times the fit's (:func:`joint_system`); the
    part of the first from each window's own samples, the globals held (K, 2); and the
    globals' share as factors (K, 2, G): Cov((A_j, t_j), (A_k, t_k)) from the globals is
    root_j root_k^T (U_j^-1 C_j cov_G C_k^T U_k^-1), whose diagonal is the rest of the
    first's variance. A bias that drifts, a radius, the gains move the amplitudes of a long
    recording unalike, so what they leave in a difference of amplitudes (a delta, a period)
    is this, not a share common to all."""
    terms = tuple(t for t in terms if getattr(state.law, t) > 0)
    S, _, free, Ui, Cx = joint_system(state, samples, terms, radius_sd,
                                      noise_scale=noise_scale)
    G = S.shape[0]
    cov_g = np.zeros((G, G))
    cov_g[np.ix_(free, free)] = _inv(S[np.ix_(free, free)])
    UiC = np.einsum("kij,kjb->kib", Ui, Cx)
    cov_l = Ui + np.einsum("kia,ab,kjb->kij", UiC, cov_g, UiC)
    se_local = np.sqrt(np.clip(np.einsum("kii->ki", cov_l), 0, None))
    se_global = np.sqrt(np.clip(np.diag(cov_g), 0, None))[:N_GLOBAL]
    se_own = np.sqrt(np.clip(np.einsum("kii->ki", Ui), 0, None))
    w, v = np.linalg.eigh(0.5 * (cov_g + cov_g.T))
    root = UiC @ (v * np.sqrt(np.clip(w, 0.0, None)))
    return se_local, se_global, se_own, root


def law_step(state: FitState, samples: Samples,
             terms: tuple[str, ...]) -> tuple[DampingLaw, float]:
    """The damping law one Gauss-Newton step of the joint fit (windows, globals and the
    coefficients ``terms``) moves to, each coefficient within a factor LAW_STEP_LIMIT, and
    the fall of the cost (a chi^2) the step's linear model predicts: rhs . step, the step
    solving S step = rhs."""
    terms = tuple(t for t in terms if getattr(state.law, t) > 0)
    if not terms:
        return state.law, 0.0
    S, rhs, free, _, _ = joint_system(state, samples, terms, once=False)
    step, fall = _gauss_newton(S, rhs, free)
    new = {}
    for term, d in zip(terms, step[N_GLOBAL:]):
        v = getattr(state.law, term)
        new[term] = float(np.clip(v + d, v / LAW_STEP_LIMIT, v * LAW_STEP_LIMIT))
    return replace(state.law, **new), fall


def _gauss_newton(S: np.ndarray, rhs: np.ndarray, free: np.ndarray) -> tuple[np.ndarray, float]:
    """The step solving S step = rhs over the ``free`` unknowns (0 elsewhere), and the fall of
    the cost (a chi^2) its linear model predicts: rhs . step."""
    step = np.zeros(len(rhs))
    Sf = S[np.ix_(free, free)]
    step[free] = np.linalg.lstsq(Sf + 1e-12 * np.diag(np.diag(Sf)), rhs[free], rcond=None)[0]
    return step, float(rhs[free] @ step[free])


def refine_law(F: ImprovedFit, rounds: int = LAW_REFINE_ROUNDS,
               progress: Progress | None = None) -> ImprovedFit:
    """The damping law refined by the joint fit of the windows (:func:`law_step`, then the
    windows and globals fitted again under it), while that lowers the fit's cost.

    The law identified from the amplitudes (:func:`damping.fit_damping`) and the windows fitted
    under it agree along a whole valley: a decay per swing that depends on the amplitude tells
    c A, not c and A apart, so the rounds of law and fit stop wherever the valley takes them
    (1 % on every amplitude of a 50 deg release under air drag, where the data held the scale
    to 0.05 %). The samples themselves, through the pendulum's nonlinearity, tell where in the
    valley the swing is.
    """
    if F.damping is None or not F.damping.terms:
        return F
    state, rep = F.state, F.report
    for i in range(rounds):
        law, predicted = law_step(state, F.samples, F.damping.terms)
        if predicted < LAW_REFINE_GAIN:
            # the law stands within its noise already: the fit under the step (15
            # iterations at most, a tenth of the slowest sweep scenarios' time) would gain
            # less than one chi^2 by the law (the windows refitted add a few)
            break
        # a step too far can throw a swing over the top (NaN): its cost is then refused
        with np.errstate(invalid="ignore", over="ignore"):
            try:
                trial, trial_rep = fit(replace(state, law=law), F.samples, max_iter=15,
                                       progress=span(progress, i / rounds, (i + 1) / rounds))
            except np.linalg.LinAlgError:
                break                   # the step threw the fit off the data: not taken
        if not trial_rep.cost < rep.cost:
            break
        gain = rep.cost - trial_rep.cost
        state, rep = trial, trial_rep
        if gain < LAW_REFINE_GAIN:
            break                       # the law stands within its noise: no round more
    if state is F.state:
        return F
    return replace(F, state=state, report=rep, damping=replace(F.damping, law=state.law))


#: The bend of the offsets' drift is fitted where freeing it lowers the fit's cost (a chi^2)
#: by more than this, predicted by the joint system's step and then by the fit
#: (:func:`with_bend`). A straight drift's recordings, whose bend would only follow the
#: model's misfit, gained up to about 16 (bench_sweep --seed 1 #64: c_t 0.077 +- 0.018 for
#: none, its angle 0.29 -> 0.47 deg); a warm-up of 0.05 m/s^2 over a minute in 130 s of
#: 200 Hz gains hundreds.
BEND_CHI2 = 100.0
#: The fit's iterations with the bend free.
BEND_ITER = 10


def with_bend(F: ImprovedFit) -> ImprovedFit:
    """``F`` with the bend of the sensor's offset drift fitted (``FitState.bend``), where
    that lowers the cost by more than :data:`BEND_CHI2`: a sensor warming up moves its
    offsets along a curve no straight drift follows (0.1 m/s^2 over a minute put a 25 deg
    swing's amplitudes 0.6 deg off), and held straight the fit bends the amplitudes
    instead. Elsewhere the bend stays 0 and out of the fit. The joint system's
    Gauss-Newton step predicts the fall first (one pass over the windows); the fit is made
    only where that clears the bar."""
    bent = replace(F.state, bend=True)
    if not _gauss_newton(*joint_system(bent, F.samples, (), once=False)[:3])[1] > BEND_CHI2:
        return F
    with np.errstate(invalid="ignore", over="ignore"):
        try:
            trial, rep = fit(bent, F.samples, max_iter=BEND_ITER)
        except np.linalg.LinAlgError:
            return F
    if not F.report.cost - rep.cost > BEND_CHI2:
        return F
    return replace(F, state=trial, report=rep)


def set_joint_errors(F: ImprovedFit, noise_scale: float = 1.0) -> None:
    """Put :func:`joint_errors` into ``F.report`` (in place): the damping law's terms free, a
    radius held at the value given free within its prior, and the data's noise that which
    reaches the slow swing, ``noise_scale`` times the fit's (:func:`estimate.noise_ratio`).

    The noise scales the data's information, not the standard errors: along a direction the
    data do not pin (a_n's gain against its bias, where only the pendulum's nonlinearity
    tells them apart) the prior holds the error, whatever the noise. Standard errors scaled
    after the fact put a tenth of the prior's width there under a vibration ten times the
    noise (noise_scale 0.1): amplitudes 0.4 % off, reported to 0.07 %."""
    prior = F.radius_fit[2] if F.radius_fit else None
    terms = F.damping.terms if F.damping else ()
    se_local, se_global, se_own, root = joint_errors(
        F.state, F.samples, terms, prior[1] if prior is not None else None, noise_scale)
    F.report.common_root = root
    F.report.se_local = se_local
    F.report.se_global = se_global
    F.report.se_own = se_own
