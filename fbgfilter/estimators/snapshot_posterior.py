"""The Laplace posterior of a fitted hypothesis: covariance, evidence, BIC, Estimate.

* **covariance**: Gauss–Newton / Laplace, (JᵀR⁻¹J + P⁻¹)⁻¹ at the optimum. Without a
  user prior P⁻¹ is the (negligible where the data inform) information of the weak
  prior below, so directions the data cannot resolve report the prior spread (2 N,
  L/√12) instead of a confident value. Other optima that fit about as well turn the
  covariance into the second moment of the mixture of optima
  (``diagnostics["ambiguous"]``, ``["modes"]``) — never a confident wrong answer.

Prior used by the evidence (hypotheses equally probable a priori; documented so that the
posterior probabilities can be interpreted):

* point-load location s uniform on [s_v, L]; distributed-load edges (a, b) uniform on
  0 ≤ a < b ≤ L with b ≥ s_v (density 2/(L² − s_v²) in (c, w)); s_v is the first valid
  grating plus a quarter grating spacing — a load proximal of every grating bends
  nothing that is measured and is excluded from the model (else an unneeded extra load
  could hide there at no cost in the evidence);
* force components (fx, fy, fz) independent N(0, (``force_scale`` = 2 N)²); for a
  distributed load the same prior on its resultant (fx, fy) — a narrow distributed
  load is a priori as plausible as the point load it resembles, and its width costs an
  Occam factor when the data cannot resolve it;
* loads of one kind are exchangeable (the evidence counts the K! labellings; point
  loads with and without their axial force are two kinds);
* the Laplace approximation is taken at the maximum-likelihood estimate; the uniform
  priors enter its Hessian with their variance (L²/12) so that directions the data do
  not resolve cost at most their prior range, the Gaussian mass outside the bounds is
  discounted, and the width curvature of a distributed load is raised to its secant
  curvature over one grating spacing (the cost is flat to second order in w at w → 0).
"""

from __future__ import annotations

from math import lgamma
from typing import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.special import chdtrc, ndtr

from ..estimate import Estimate
from ..misfit import goodness_of_fit
from ..rod import ConvergenceError
from .snapshot_marginal import marginal_location_cov
from .snapshot_problem import Fit, Problem, location_and_force_index, \
    weak_prior_information

#: eigenvalues of a scaled information matrix below this fraction of the largest are
#: floored there (a very large, finite variance)
RCOND = 1e-12
_LOG2PI = np.log(2.0 * np.pi)


# ============================================================================ covariance
def robust_inverse(H: NDArray[np.float64]) -> tuple[NDArray[np.float64], float]:
    """Inverse of an information matrix (n, n); unresolved directions (scaled eigenvalue
    below RCOND × the largest) get the floored eigenvalue, i.e. a very large variance.
    Returns (covariance, reciprocal condition number of the scaled information)."""
    # (kept lean: it runs for every frame)
    n = H.shape[0]
    if n == 0:
        return np.zeros((0, 0)), 1.0
    H = 0.5 * (H + H.T)
    d = np.sqrt(np.maximum(np.diag(H), 0.0))
    d = np.where(d > 0, d, 1.0)
    Hs = H / np.outer(d, d)
    w, V = np.linalg.eigh(Hs)
    wmax = float(w[-1])
    # no information at all still gives a finite (astronomically large) variance
    floor = max(RCOND * wmax, 1e-200)
    wc = np.where(w > floor, w, floor)
    cov = (V / wc) @ V.T / np.outer(d, d)
    return 0.5 * (cov + cov.T), float(max(w[0], 0.0) / max(wmax, 1e-300))



def _rcond(H: NDArray[np.float64]) -> float:
    """Reciprocal condition number of an information matrix scaled to unit diagonal."""
    if H.shape[0] == 0:
        return 1.0
    d = np.sqrt(np.maximum(np.diag(H), 0.0))
    d = np.where(d > 0, d, 1.0)
    w = np.linalg.eigvalsh(H / np.outer(d, d))
    return float(max(w[0], 0.0) / max(w[-1], 1e-300))



def log_evidence(prob: Problem, fit: Fit, force_scale: float, secant: bool = True
                 ) -> tuple[float, float, float]:
    """(log evidence, BIC, χ²) of a fitted hypothesis (Laplace at the estimate).

    Without a user prior the Laplace approximation is taken in ψ = (s, f | c, w, Q)
    (unit Jacobian from φ). Near w → 0 the likelihood of a distributed load's width is
    flat to second order (its effect on the curvature grows like w²), so the Hessian
    underestimates how well the data bound the width; the width curvature is therefore
    raised to the secant curvature of the cost over one station spacing when larger.
    """
    data = prob.data
    m = data.n_valid
    rd = fit.r[:m]
    chi2 = float(rd @ rd)
    n = prob.n
    loglik = -0.5 * chi2 - 0.5 * m * _LOG2PI - 0.5 * data.logdet_R
    bic = chi2 + n * np.log(m)
    lm = prob.lm
    if n == 0 or not np.isfinite(chi2):
        return float(loglik), float(bic), chi2
    L = lm.length
    if prob.prior is not None:
        # the user's Gaussian prior on θ (its information is in fit.J's prior rows),
        # as a density in φ (|dθ/dφ| = Π 1/w)
        mu, U = prob.prior
        th = prob.theta(fit.phi)
        z = U @ (th - mu)
        D = prob.dtheta(fit.phi)
        logprior = (-0.5 * float(z @ z) - 0.5 * n * _LOG2PI + float(np.sum(np.log(np.diag(U))))
                    + float(np.linalg.slogdet(D)[1]))
        Jd = fit.J[:m]
        Jp = fit.J[m:]
        Hpost = Jd.T @ Jd + Jp.T @ Jp
        psi = fit.phi
        lo, hi = prob.lo, prob.hi
    else:
        Mx = np.eye(n)                      # φ = Mx ψ
        for kc, kw in prob.edge_idx:
            Mx[np.ix_([kc, kw], [kc, kw])] = [[1.0, -0.5], [1.0, 0.5]]
        psi = fit.phi.copy()
        lo, hi = prob.lo.copy(), prob.hi.copy()
        for kc, kw in prob.edge_idx:
            a, b = fit.phi[kc], fit.phi[kw]
            psi[kc], psi[kw] = 0.5 * (a + b), b - a
            lo[kc], hi[kc] = 0.0, L
            lo[kw], hi[kw] = prob.wmin, L
        Jd = fit.J[:m] @ Mx
        loc, frc, fpl = location_and_force_index(lm)
        hp = np.zeros(n)
        hp[loc] = 12.0 / L ** 2
        hp[frc] = 1.0 / force_scale ** 2
        hp[fpl] = 1.0 / force_scale ** 2
        f = np.concatenate([psi[frc], psi[fpl]])
        sv = prob.s_vis
        logprior = (-lm.n_point * np.log(L - sv) + lm.n_dist * np.log(2.0 / (L ** 2 - sv ** 2))
                    - 0.5 * float(np.sum((f / force_scale) ** 2))
                    - f.size * (np.log(force_scale) + 0.5 * _LOG2PI))
        Hpost = Jd.T @ Jd + np.diag(hp)
        if secant and prob.edge_idx:
            g = Jd.T @ rd
            step = float(np.median(np.diff(data.stations))) if data.stations.size > 1 else L
            trials, moves = [], []
            for ka, kb in prob.edge_idx:
                p2 = fit.phi.copy()
                p2[ka] = max(p2[ka] - 0.5 * step, 0.0)
                p2[kb] = min(p2[kb] + 0.5 * step, L)
                trials.append(p2)
                moves.append(np.linalg.solve(Mx, p2 - fit.phi))
            try:
                ev = prob.model.evaluate(prob.theta(np.asarray(trials)))
                r2 = data.whiten(ev.z[:, data.rows] - data.y)
                for (_, kw), d, rr in zip(prob.edge_idx, moves, r2):
                    dw = d[kw]
                    if dw <= 0:
                        continue
                    rise = 0.5 * float(rr @ rr) - 0.5 * chi2 - float(g @ d)
                    h_sec = 2.0 * rise / dw ** 2
                    Hpost[kw, kw] = max(Hpost[kw, kw], h_sec + hp[kw])
            except ConvergenceError:
                pass
    sign, logdet = np.linalg.slogdet(Hpost)
    if sign <= 0:
        logdet = float(np.sum(np.log(np.maximum(np.linalg.eigvalsh(Hpost), 1e-300))))
    logz = loglik + logprior + 0.5 * n * _LOG2PI - 0.5 * logdet
    # probability mass of the Laplace Gaussian inside the bounds
    cov = np.linalg.inv(Hpost) if sign > 0 else robust_inverse(Hpost)[0]
    sd = np.sqrt(np.maximum(np.diag(cov), 1e-300))
    b = np.isfinite(lo)
    if np.any(b):
        upper = ndtr((hi[b] - psi[b]) / sd[b])
        lower = ndtr((lo[b] - psi[b]) / sd[b])
        logz += float(np.sum(np.log(np.maximum(upper - lower, 1e-300))))
    # exchangeable loads of each kind: K! equivalent labellings
    logz += lgamma(lm.n_plain + 1) + lgamma(lm.n_axial + 1) + lgamma(lm.n_dist + 1)
    return float(logz), float(bic), chi2


# ============================================================================ estimates
def covariance(prob: Problem, fit: Fit, force_scale: float
               ) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """θ and its Gauss–Newton covariance, load blocks sorted by location; and the
    reciprocal condition number of the data information."""
    H = fit.J.T @ fit.J                        # includes the prior rows when present
    rcond = _rcond(H)
    if prob.prior is None:
        # the weak prior's information bounds the variance of unresolved directions by
        # the prior spread (negligible wherever the data inform)
        info = weak_prior_information(prob, force_scale)
        H = H + np.diag(info)
    cov_phi, _ = robust_inverse(H)
    if prob.prior is None:
        # a point load close to a grating that carries much of its location's
        # information: the location marginalised on a grid (sparse layouts)
        cov_phi = marginal_location_cov(prob, fit, cov_phi, info)
    D = prob.dtheta(fit.phi)
    theta = prob.theta(fit.phi)
    cov = D @ cov_phi @ D.T
    cov = 0.5 * (cov + cov.T)
    if prob.prior is None:
        order = prob.lm.sort_order(theta)
        theta, cov = theta[order], cov[np.ix_(order, order)]
    return theta, cov, rcond


def make_estimate(prob: Problem, fit: Fit, *, time, extra: dict, force_scale: float,
                  modes: Sequence[tuple[Fit, float]] = ()) -> Estimate:
    """The Estimate of a fit. ``modes``: other local optima (fit, log evidence) that fit
    the data about as well; the covariance is then the mixture's second moment about
    the estimate (weights ∝ evidence, the fit's own log evidence in extra)."""
    lm = prob.lm
    data = prob.data
    m = data.n_valid
    theta, cov, rcond = covariance(prob, fit, force_scale)
    mode_list = []
    if modes:
        logz = np.array([extra["log_evidence"]] + [z for _, z in modes])
        w = np.exp(logz - logz.max())
        w /= w.sum()
        mix = w[0] * cov
        for wk, (f, _) in zip(w[1:], modes):
            th_k, cov_k, _ = covariance(prob, f, force_scale)
            d = th_k - theta
            mix = mix + wk * (cov_k + np.outer(d, d))
            mode_list.append({"theta": th_k, "cost": f.cost, "weight": float(wk)})
        cov = 0.5 * (mix + mix.T)
    res = np.full(2 * data.stations.size, np.nan)
    if np.all(np.isfinite(fit.r[:m])):
        res[data.rows] = -data.unwhiten(fit.r[:m])
    chi2 = float(fit.r[:m] @ fit.r[:m])
    dof = m - prob.n
    diag = {
        "spec": lm.spec,
        "cost": fit.cost,
        "chi2": chi2,
        "dof": dof,
        "p_value": float(chdtrc(dof, chi2)) if dof > 0 else float("nan"),
        "nfev": fit.nfev,
        "nit": fit.nit,
        "converged": fit.converged,
        "decrement": fit.decrement,
        "n_valid": m,
        "missing_stations": data.missing,
        "residuals": res.reshape(-1, 2),
        "whitened_residuals": -fit.r[:m],
        "rcond": rcond,
        "base_moment": fit.base_moment,
        "start": fit.start,
        "ambiguous": bool(mode_list),
        "modes": tuple(mode_list),
    }
    diag.update(extra)
    return Estimate(theta, cov, lm.names, lm, time=time, diagnostics=diag,
                    fit=goodness_of_fit(chi2, dof, fit.converged))
