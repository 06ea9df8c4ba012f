"""Batched projected Levenberg–Marquardt on a :class:`~.snapshot_problem.Problem`, and
the same fit with scipy.

For a fixed hypothesis the problem is bounded nonlinear least squares on the whitened
residuals W (h(θ) − y) — maximum likelihood, or MAP with an optional Gaussian prior on
θ — solved by a batched projected Levenberg–Marquardt (one rod solve with Jacobian per
iteration for all starts; ``solver="scipy"`` uses
``scipy.optimize.least_squares(method="trf")`` instead). A start stops early when it
has come within ~0.1 standard deviations of a better one, or when (near its optimum)
its cost less its remaining Gauss–Newton improvement is no lower than another start's:
only the best result is used.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from .snapshot_problem import FrameData, Fit, Problem

#: the last Gauss–Newton step is taken without a further rod solve when it is predicted
#: to improve ½χ² by less than this (see ``levenberg_marquardt``)
FINAL_STEP_TOL = 1e-3
#: a start that used up its iterations has converged all the same when its ½χ² fell by
#: less than STALL_TOL over its last STALL_ITERATIONS iterations while its Gauss–Newton
#: decrement is below 1: a minimum where the cost is not smooth — a point load on a
#: grating, where the curvature kinks. There the one-sided Jacobian keeps predicting a
#: decrement the cost does not have (seen in 4 of 1000 random one-load frames, each
#: within 0.02 σ of the optimum)
STALL_ITERATIONS = 10
STALL_TOL = 1e-3


def _cost_noise(r: NDArray[np.float64], data: "FrameData") -> NDArray[np.float64]:
    """Evaluation noise of ½|r|² (B,) caused by a relative error ~1e-9 of the rod
    solution z: |r_data| · 1e-9 · |W z|, with |W z| ≤ |r_data| + |W y|."""
    rd = np.sqrt(np.sum(r[:, :data.n_valid] ** 2, axis=1))
    return 1e-9 * rd * (rd + data.wy_norm)



def _free_mask(phi, g, lo, hi):
    """Parameters not held at a bound by the gradient (projected gradient)."""
    at_lo = (phi <= lo) & (g > 0)
    at_hi = (phi >= hi) & (g < 0)
    return ~(at_lo | at_hi)



#: ``levenberg_marquardt``: a start within this squared Mahalanobis distance (in the
#: Gauss–Newton metric, i.e. ~0.1 standard deviations) of a better start is a duplicate
#: and stops
DUPLICATE_D2 = 1e-2


def _duplicates(act: NDArray[np.int64], phi: NDArray[np.float64], cost: NDArray[np.float64],
                A: NDArray[np.float64], failed: NDArray[np.bool_], anchor: Fit | None = None
                ) -> NDArray[np.bool_]:
    """Which active starts (indices ``act``, Gauss–Newton matrices A (a, n, n)) lie
    within DUPLICATE_D2 of another start with a lower cost (ties: the lower index), or
    of ``anchor`` (a converged fit) when it has a lower cost."""
    D = phi[act][:, None, :] - phi[None, :, :]                       # (a, B, n)
    d2 = np.einsum("abn,ank,abk->ab", D, A, D)
    ca, cb = cost[act][:, None], cost[None, :]
    idx = np.arange(phi.shape[0])
    better = (cb < ca) | ((cb == ca) & (idx[None, :] < act[:, None]))
    dup = np.any((d2 < DUPLICATE_D2) & better & ~failed[None, :], axis=1)
    if anchor is not None:
        Da = phi[act] - anchor.phi
        dup |= (np.einsum("an,ank,ak->a", Da, A, Da) < DUPLICATE_D2) & (anchor.cost < cost[act])
    return dup


def _cannot_win(act: NDArray[np.int64], cost: NDArray[np.float64], dec_a: NDArray[np.float64],
                tie: float) -> NDArray[np.bool_]:
    """Which active starts (costs ``cost[act]``, decrements ``dec_a``) cannot end more
    than ``tie`` below the lowest cost of the other starts: near its optimum (decrement
    below 1, where the Gauss–Newton model is trusted) a start improves by about its
    decrement; farther away the decrement says little and the start continues."""
    c = np.where(np.isfinite(cost), cost, np.inf)
    order = np.argsort(c, kind="stable")
    lowest, second = c[order[0]], c[order[1]]
    other = np.where(act == order[0], second, lowest)
    return (dec_a < 1.0) & (c[act] - dec_a >= other - tie)


def levenberg_marquardt(prob: Problem, phi0: NDArray[np.float64], m0: NDArray[np.float64] | None,
                        labels: Sequence[str], *, max_iter: int = 60, tol: float = 1e-6,
                        lam0: float | NDArray[np.float64] = 1e-3, race_tie: float | None = None,
                        anchor: Fit | None = None) -> list[Fit]:
    """Projected Levenberg–Marquardt (Nielsen damping, active bounds fixed) run on a
    batch of starts at once: one batched rod solve (h and J) per iteration.

    Converged when the Gauss–Newton decrement ½ gᵀ A⁻¹ g over the free parameters is
    below ``tol`` (in units of ½χ²). When the decrement is below FINAL_STEP_TOL after a
    step the quadratic model predicted well, the final Gauss–Newton step is applied
    without another rod solve (its error is second order in a step of at most ~0.05
    standard deviations; residuals are updated linearly) — unless ``tol`` asks for more
    than 1e-7.
    """
    B, n = phi0.shape
    phi = prob.project(np.array(phi0, dtype=float))
    if m0 is None and prob.base_guess is not None:
        # the measured base moment selects the equilibrium branch the data are on
        m0 = np.broadcast_to(prob.base_guess, (B, 3))
    r, J, mom = prob.evaluate(phi, m0)
    cost = 0.5 * np.sum(r ** 2, axis=1)
    lam = np.array(np.broadcast_to(np.asarray(lam0, dtype=float), (B,)))
    nu = np.full(B, 2.0)
    done = np.zeros(B, bool)
    conv = np.zeros(B, bool)
    dec = np.full(B, np.inf)
    nit = np.zeros(B, int)
    nfev = np.ones(B, int)
    eye = np.eye(n)
    ridge = np.diag(prob.ridge) if prob.ridge is not None else 0.0
    trusted = np.zeros(B, bool)
    allow_final = tol >= 1e-7
    done[~np.isfinite(cost)] = True
    history = np.full((max_iter + 1, B), np.nan)     # ½χ² after each start's iterations
    history[0] = cost
    for _ in range(max_iter):
        act = np.flatnonzero(~done)
        if act.size == 0:
            break
        Ja, ra, pa = J[act], r[act], phi[act]
        g = np.einsum("bmn,bm->bn", Ja, ra)
        # + the weak prior's information: directions the data do not resolve neither
        # take huge steps nor delay convergence
        A = np.einsum("bmn,bmk->bnk", Ja, Ja) + ridge
        if B > 1 or anchor is not None:
            # a start that has come within a fraction of a standard deviation of a
            # better one (or of one that converged, or of the optimum ``anchor`` the
            # starts are meant to escape from) follows it to the same optimum: stop it
            # (saves its rod solves; the batch's best result is unchanged)
            dup = _duplicates(act, phi, cost, A, ~np.isfinite(cost), anchor)
            if np.any(dup):
                done[act[dup]] = True
                keep = ~dup
                act, Ja, ra, pa, g, A = act[keep], Ja[keep], ra[keep], pa[keep], g[keep], A[keep]
                if act.size == 0:
                    break
        free = _free_mask(pa, g, prob.lo, prob.hi)
        fm = free[:, :, None] & free[:, None, :]
        A = np.where(fm, A, 0.0) + np.where(free, 0.0, 1.0)[:, :, None] * eye
        g = np.where(free, g, 0.0)
        d = np.maximum(np.einsum("bnn->bn", A), 1e-300)
        # Gauss–Newton decrement (convergence test), with a negligible ridge
        Ar = A + (1e-14 * d)[:, :, None] * eye
        gn = np.linalg.solve(Ar, -g[..., None])[..., 0]
        dec_a = -0.5 * np.einsum("bn,bn->b", g, gn)
        dec[act] = dec_a
        fin = dec_a < tol
        if race_tie is not None and B > 1:
            # only the batch's best result is wanted: a start whose cost, less its
            # remaining Gauss–Newton improvement, cannot get below another start's cost
            # by more than race_tie stops
            fin = fin | _cannot_win(act, cost, dec_a, race_tie)
        if allow_final:
            last = (~fin) & (dec_a < FINAL_STEP_TOL) & trusted[act]
            if np.any(last):
                # the final Gauss–Newton step, without another rod solve
                new = prob.project(pa[last] + gn[last])
                exact = np.all(np.abs(new - (pa[last] + gn[last])) <= 1e-15, axis=1)
                idx = act[last][exact]
                if idx.size:
                    dphi = new[exact] - pa[last][exact]
                    r[idx] = r[idx] + np.einsum("bmn,bn->bm", J[idx], dphi)
                    phi[idx] = new[exact]
                    cost[idx] = 0.5 * np.sum(r[idx] ** 2, axis=1)
                    dec[idx] = 0.0
                    fin = fin | np.isin(act, idx)
        conv[act[fin]] = True
        done[act[fin]] = True
        keep = ~fin
        if not np.any(keep):
            break
        act, A, g, d, pa = act[keep], A[keep], g[keep], d[keep], pa[keep]
        Ad = A + (lam[act][:, None] * d)[:, :, None] * eye
        step = np.linalg.solve(Ad, -g[..., None])[..., 0]
        trial = prob.project(pa + step)
        step = trial - pa
        pred = -(np.einsum("bn,bn->b", g, step)
                 + 0.5 * np.einsum("bn,bnk,bk->b", step, A, step))
        tiny = np.all(np.abs(step) <= 1e-13 * (np.abs(pa) + 1e-13), axis=1)
        m_act = mom[act]
        r_t, J_t, mom_t = prob.evaluate(trial, m_act if np.all(np.isfinite(m_act)) else None)
        nfev[act] += 1
        nit[act] += 1
        cost_t = 0.5 * np.sum(r_t ** 2, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            rho = (cost[act] - cost_t) / np.where(pred > 0, pred, np.inf)
        # the rod solve is exact to ~1e-9 relative: near the optimum the change of the
        # cost is below its evaluation noise and the quadratic model decides
        floor = _cost_noise(r[act], prob.data)
        ok = np.isfinite(cost_t) & ((cost_t < cost[act])
                                    | ((pred < 10.0 * floor) & (cost_t < cost[act] + floor)))
        acc = act[ok]
        history[nit[act], act] = np.where(ok, cost_t, cost[act])
        phi[acc], r[acc], J[acc], mom[acc], cost[acc] = (trial[ok], r_t[ok], J_t[ok],
                                                         mom_t[ok], cost_t[ok])
        trusted[act] = ok & (rho > 0.75)
        rho_ok = np.clip(rho[ok], 0.0, 1.0)
        lam[acc] *= np.maximum(1.0 / 3.0, 1.0 - (2.0 * rho_ok - 1.0) ** 3)
        lam[acc] = np.maximum(lam[acc], 1e-12)
        nu[acc] = 2.0
        rej = act[~ok]
        lam[rej] *= nu[rej]
        nu[rej] *= 2.0
        stuck = act[(lam[act] > 1e12) | (tiny & ~ok)]
        done[stuck] = True
        # no further progress possible at the rod solve's numerical noise floor
        conv[stuck] = dec[stuck] < np.maximum(100.0 * tol,
                                              10.0 * _cost_noise(r[stuck], prob.data))
    # a minimum where the cost is not smooth (STALL_ITERATIONS)
    late = np.flatnonzero(~conv & (nit >= STALL_ITERATIONS) & (dec < 1.0))
    if late.size:
        before = history[nit[late] - STALL_ITERATIONS, late]
        conv[late] = before - cost[late] < STALL_TOL
    return [Fit(phi[b].copy(), r[b].copy(), J[b].copy(), float(cost[b]), mom[b].copy(),
                int(nit[b]), int(nfev[b]), bool(conv[b]), float(dec[b]), labels[b],
                float(lam[b])) for b in range(B)]


def scipy_fit(prob: Problem, phi0: NDArray[np.float64], m0: NDArray[np.float64] | None,
              label: str, *, max_iter: int = 60, tol: float = 1e-6) -> Fit:
    """The same problem with scipy.optimize.least_squares (trf, exact Jacobian); fun and
    jac share one rod solve per point (cached on φ)."""
    if m0 is None:
        m0 = prob.base_guess
    state = {"key": None, "m0": None if m0 is None else np.asarray(m0).reshape(1, 3)}
    calls = [0]

    def evaluate(x):
        key = x.tobytes()
        if state["key"] != key:
            r, J, mom = prob.evaluate(x[None, :], state["m0"])
            calls[0] += 1
            if np.all(np.isfinite(mom)):
                state["m0"] = mom
            state.update(key=key, r=r[0], J=J[0], mom=mom[0])
        return state

    def fun(x):
        r = evaluate(x)["r"]
        return np.where(np.isfinite(r), r, 1e8)

    def jac(x):
        return evaluate(x)["J"]

    x0 = np.clip(prob.project(np.asarray(phi0, dtype=float)), prob.lo, prob.hi)
    # strictly inside the bounds as trf requires
    span = np.where(np.isfinite(prob.hi - prob.lo), prob.hi - prob.lo, 1.0)
    x0 = np.clip(x0, prob.lo + 1e-10 * span, prob.hi - 1e-10 * span)
    sol = least_squares(fun, x0, jac=jac, bounds=(prob.lo, prob.hi), method="trf",
                        x_scale="jac", ftol=1e-14, xtol=1e-14, gtol=1e-12,
                        max_nfev=max_iter + 1)
    x = prob.project(sol.x)
    st = evaluate(x)
    r, J = st["r"], st["J"]
    g = J.T @ r
    free = _free_mask(x, g, prob.lo, prob.hi)
    A = J[:, free].T @ J[:, free]
    gf = g[free]
    if gf.size:
        dgn = np.linalg.lstsq(A, gf, rcond=None)[0]
        dec = 0.5 * float(gf @ dgn)
    else:
        dec = 0.0
    return Fit(x, r.copy(), J.copy(), 0.5 * float(r @ r), st["mom"].copy(), int(sol.nfev),
               calls[0], bool(sol.status > 0 and dec < max(tol, 1e-6)), dec, label)



def unloaded_fit(prob: Problem) -> Fit:
    r, J, mom = prob.evaluate(np.zeros((1, 0)), None)
    return Fit(np.zeros(0), r[0], J[0], 0.5 * float(r[0] @ r[0]), mom[0], 0, 1, True, 0.0,
               "none")
