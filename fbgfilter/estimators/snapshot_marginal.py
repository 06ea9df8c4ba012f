"""A point load's location near a grating: its covariance marginalised along the location.

Where a point load passes a grating, the curvature there switches from zero (the grating
distal of the load) to about F·(s − s_j)/EI: the curvature of the likelihood in s jumps
at every grating. The Gauss–Newton (Laplace) covariance at the estimate describes one
side only. With dense gratings this does not matter (one grating is a small part of the
information); with 3–4 active areas σ_s is several millimetres, the gratings are tens of
millimetres apart, and the side matters: on a 4-active-area needle (benchmarks/
bench_sparse.py) the 95 % interval of the location covered 65 % of the truths when the
estimate fell distal of the last active area and the truth proximal of it.

Then (:func:`marginal_location_cov`) the posterior of the location is integrated on a
grid along it: at each grid value s the other parameters are conditioned by one
Gauss–Newton step from the Laplace regression line (exact for the forces in the
small-deflection limit, where the curvature is linear in them), which gives the profile
cost c(s), the conditional covariance H₋ₛ(s)⁻¹ and mean m(s); p(s) ∝ exp(−c(s)) ·
|H₋ₛ(s)|^(−1/2) on the bounds (the location's prior is uniform). The covariance returned
is the posterior's second moment about the estimate,

    E[(s − ŝ)²],  E[(s − ŝ)(m(s) − θ̂₋ₛ)],  E[H₋ₛ(s)⁻¹ + (m(s) − θ̂₋ₛ)(m(s) − θ̂₋ₛ)ᵀ],

so that intervals centred on the estimate keep their coverage (as the mixture of optima
in :func:`.snapshot_posterior.make_estimate`). The estimate itself is not changed.
It is done only where it matters: a valid grating within ``KINK_SIGMAS`` σ of the
estimate that carries enough of the location's information to change its σ by more
than ``KINK_RATIO`` when left out.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .snapshot_problem import Fit, Problem

__all__ = ["marginal_location_cov", "KINK_SIGMAS", "KINK_RATIO", "GRID_SIGMAS",
           "GRID_POINTS"]

#: a valid grating within this many standard deviations of a point load's location
#: (Laplace) makes the location a candidate for the marginalisation
KINK_SIGMAS = 4.0
#: ... if leaving that grating's rows out widens the location's σ by more than this factor
KINK_RATIO = 1.1
#: half-width of the grid in the wider of the two standard deviations (with and without
#: the grating), clipped to the location's bounds
GRID_SIGMAS = 6.0
#: grid points (one batched rod solve with sensitivities)
GRID_POINTS = 41


def marginal_location_cov(prob: Problem, fit: Fit, cov_phi: NDArray[np.float64],
                          prior_info: NDArray[np.float64]) -> NDArray[np.float64]:
    """The covariance in φ with each point load's location marginalised where a grating
    lies close to it (see the module docstring); ``cov_phi`` itself when none does.

    Parameters
    ----------
    prob : Problem
        The hypothesis (no user prior).
    fit : Fit
        Its optimum (``fit.J``: whitened Jacobian of the valid rows at ``fit.phi``).
    cov_phi : (n, n)
        The Laplace covariance in φ.
    prior_info : (n,)
        Diagonal information of the weak prior (added to every conditional information).
    """
    data = prob.data
    m = data.n_valid
    if prob.n == 0 or m == 0 or not np.all(np.isfinite(fit.r[:m])):
        return cov_phi
    station_of_row = data.rows // 2
    for block in prob.lm.point_blocks:
        k = block.location
        cov_phi = _marginalise(prob, fit, cov_phi, prior_info, k, station_of_row)
    return cov_phi


def _marginalise(prob: Problem, fit: Fit, cov: NDArray[np.float64],
                 prior_info: NDArray[np.float64], k: int,
                 station_of_row: NDArray[np.int64]) -> NDArray[np.float64]:
    data = prob.data
    m = data.n_valid
    s_hat = float(fit.phi[k])
    sd = float(np.sqrt(max(cov[k, k], 0.0)))
    if not sd > 0:
        return cov
    valid = np.unique(station_of_row)
    near = valid[np.abs(data.stations[valid] - s_hat) < KINK_SIGMAS * sd]
    if near.size == 0:
        return cov
    J = fit.J[:m]
    j = near[np.argmin(np.abs(data.stations[near] - s_hat))]
    keep = station_of_row != j
    H_without = J[keep].T @ J[keep] + np.diag(prior_info)
    try:
        sd_without = float(np.sqrt(np.linalg.inv(H_without)[k, k]))
    except np.linalg.LinAlgError:
        sd_without = np.inf
    if not sd_without > KINK_RATIO * sd:
        return cov
    half = GRID_SIGMAS * min(max(sd, sd_without), prob.lm.length)
    lo = max(float(prob.lo[k]), s_hat - half)
    hi = min(float(prob.hi[k]), s_hat + half)
    if not hi > lo:
        return cov
    grid = np.linspace(lo, hi, GRID_POINTS)
    # starts on the Laplace regression line of the other parameters on s
    slope = cov[:, k] / cov[k, k]
    phis = fit.phi[None, :] + np.outer(grid - s_hat, slope)
    phis[:, k] = grid
    phis = prob.project(phis)
    phis[:, k] = grid
    r, Jg, _ = prob.evaluate(phis, None)
    others = np.array([i for i in range(prob.n) if i != k], dtype=np.int64)
    G = grid.size
    logw = np.full(G, -np.inf)
    cond_mean = np.zeros((G, others.size))
    cond_cov = np.zeros((G, others.size, others.size))
    ridge = np.diag(prior_info[others])
    for g in range(G):
        rg = r[g, :m]
        if not np.all(np.isfinite(rg)):
            continue
        Jo = Jg[g, :m][:, others]
        Hc = Jo.T @ Jo + ridge
        grad = Jo.T @ rg
        try:
            Lc = np.linalg.cholesky(Hc)
        except np.linalg.LinAlgError:
            continue
        y = np.linalg.solve(Lc, grad)
        step = -np.linalg.solve(Lc.T, y)
        cost = 0.5 * float(rg @ rg) - 0.5 * float(y @ y)
        logw[g] = -cost - float(np.sum(np.log(np.diag(Lc))))
        cond_mean[g] = phis[g, others] + step
        Linv = np.linalg.inv(Lc)
        cond_cov[g] = Linv.T @ Linv
    if not np.isfinite(logw).any():
        return cov
    w = np.exp(logw - logw.max())
    w /= w.sum()
    ds = grid - s_hat
    do = cond_mean - fit.phi[others]
    out = np.array(cov, dtype=float)
    out[k, k] = float(w @ ds ** 2)
    cross = (w * ds) @ do
    out[k, others] = cross
    out[others, k] = cross
    out[np.ix_(others, others)] = (np.einsum("g,gij->ij", w, cond_cov)
                                   + np.einsum("g,gi,gj->ij", w, do, do))
    return 0.5 * (out + out.T)
