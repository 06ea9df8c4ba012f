"""Fast process-noise tuning on the linearised recording.

The automatic tuning of :func:`fbgfilter.track` fits one scale factor per group of θ
components to the process noise's spectral density by maximising the innovation
likelihood. Searching that maximum with full EKF passes costs 30–60 passes with a rod
solve per frame (seconds per candidate). Here the likelihood is evaluated on the
recording **linearised around a trajectory**, which needs no rod solve at all:

1. one compiled batch of rod solves with Jacobians at the linearisation points θ̄_k
   gives, per frame, the information of the linear measurement z̃ = H θ + v with
   z̃ = z − h(θ̄) + H θ̄ on the valid rows: J = Hᵀ R⁻¹ H (n × n), y = Hᵀ R⁻¹ z̃ (n),
   c = z̃ᵀ R⁻¹ z̃, log|R| and the row count (:func:`linearise`);
2. a compiled **information-form Kalman filter** on those n-dimensional quantities
   returns the innovation log-likelihood exactly as the covariance form would, through
   Woodbury's identity and the determinant lemma — NIS = rᵀR⁻¹r − bᵀA(I + JA)⁻¹b with
   b = Hᵀ R⁻¹ r, log|S| = log|R| + log|I + JA| — without an m × m matrix, in a few µs
   per frame (:func:`information_log_likelihood`); frames beyond the NIS gate are not
   used and score the Huber-type tail √(threshold·NIS) − threshold/2, as in the EKF
   passes;
3. a coarse decade grid swept per group, then Nelder–Mead, maximise that likelihood over
   the log factors (:func:`fit_scales`; the robust likelihood with gating has poor local
   optima at too little process noise, which the grid steps over);
4. the recording is linearised again around the RTS-smoothed trajectory of the result,
   until the factors settle (two or three rounds).

The linearisation error is of second order in the distance between the EKF's
prediction and the smoothed trajectory; the tests compare the result with the direct
search over EKF passes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray
from scipy.special import chdtri

from ..process import ProcessModel

__all__ = ["LinearisedRecording", "linearise", "information_log_likelihood",
           "information_moments", "rts_trajectory", "fit_scales", "ScaleFit",
           "maximise_on", "smoothed_on", "scaled_process"]

_LOG2PI = float(np.log(2.0 * np.pi))
_KIND = {"random_walk": 0, "constant_velocity": 1}


@dataclass(frozen=True, eq=False)
class LinearisedRecording:
    """Information of a recording's linearised measurements, per frame.

    Attributes
    ----------
    J : (T, n, n) Hᵀ R⁻¹ H over the valid rows
    y : (T, n) Hᵀ R⁻¹ z̃
    c : (T,) z̃ᵀ R⁻¹ z̃
    logdet_R : (T,) log|R| of the valid rows
    rows : (T,) int, valid rows (0: a dropped frame)
    threshold : (T,) NIS gate threshold of each frame (inf without gating)
    theta : (T, n) the linearisation points θ̄
    """

    J: NDArray[np.float64]
    y: NDArray[np.float64]
    c: NDArray[np.float64]
    logdet_R: NDArray[np.float64]
    rows: NDArray[np.int64]
    threshold: NDArray[np.float64]
    theta: NDArray[np.float64]


def linearise(model: Any, measurements: ArrayLike, theta: ArrayLike,
              gate: float | None = None) -> LinearisedRecording:
    """Linearise the measurement model around θ̄_k for every frame (one batch solve).

    Parameters
    ----------
    model : MeasurementModel
        With ``noise_cov`` R (m, m) (diagonal or block-diagonal).
    measurements : (T, m) array_like
        1-D frames, NaN for missing rows.
    theta : (T, n) array_like
        Linearisation points, inside the load model's bounds.
    gate : float, optional
        NIS gate probability (thresholds per frame from its valid rows).
    """
    Z = np.asarray(measurements, dtype=float)
    th = np.ascontiguousarray(theta, dtype=float)
    R = np.asarray(model.noise_cov, dtype=float)
    T, m = Z.shape
    n = th.shape[1]
    ev = model.evaluate(th, jacobian=True)
    H, h = ev.jacobian, ev.z
    valid = np.isfinite(Z)
    rows = valid.sum(axis=1).astype(np.int64)
    zt = np.where(valid, Z - h + np.einsum("tmn,tn->tm", H, th), 0.0)
    if np.count_nonzero(R - np.diag(np.diag(R))) == 0:
        w = 1.0 / np.diag(R)
        Hv = np.where(valid[:, :, None], H, 0.0)
        Hw = Hv * w[None, :, None]
        J = np.einsum("tmi,tmj->tij", Hw, Hv)
        y = np.einsum("tmi,tm->ti", Hw, zt)
        c = np.einsum("tm,tm,m->t", zt, zt, w)
        logdet = np.where(valid, np.log(np.diag(R))[None, :], 0.0).sum(axis=1)
    else:
        J = np.zeros((T, n, n))
        y = np.zeros((T, n))
        c = np.zeros(T)
        logdet = np.zeros(T)
        for k in range(T):
            v = valid[k]
            if not v.any():
                continue
            L = np.linalg.cholesky(R[np.ix_(v, v)])
            A = np.linalg.solve(L, H[k][v])
            b = np.linalg.solve(L, zt[k, v])
            J[k], y[k], c[k] = A.T @ A, A.T @ b, b @ b
            logdet[k] = 2.0 * np.sum(np.log(np.diag(L)))
    thr = np.full(T, np.inf)
    if gate is not None:
        for r in np.unique(rows[rows > 0]):
            thr[rows == r] = float(chdtri(int(r), 1.0 - gate))
    return LinearisedRecording(np.ascontiguousarray(J), np.ascontiguousarray(y), c, logdet,
                               rows, thr, th)


@njit(cache=True)
def _solve_into(M, B, X, W):
    """Solve M X = B (n × n, n × k) by Gaussian elimination with partial pivoting into X,
    using W (n, n + k) as work space; returns log|det M| (−inf if singular)."""
    n = M.shape[0]
    k = B.shape[1]
    for i in range(n):
        for j in range(n):
            W[i, j] = M[i, j]
        for j in range(k):
            W[i, n + j] = B[i, j]
    logdet = 0.0
    for col in range(n):
        piv = col
        best = abs(W[col, col])
        for r in range(col + 1, n):
            if abs(W[r, col]) > best:
                best = abs(W[r, col])
                piv = r
        if best == 0.0:
            return -np.inf
        if piv != col:
            for j in range(n + k):
                tmp = W[col, j]
                W[col, j] = W[piv, j]
                W[piv, j] = tmp
        d = W[col, col]
        logdet += np.log(abs(d))
        for r in range(col + 1, n):
            f = W[r, col] / d
            if f != 0.0:
                for j in range(col, n + k):
                    W[r, j] -= f * W[col, j]
    for j in range(k):
        for i in range(n - 1, -1, -1):
            acc = W[i, n + j]
            for c in range(i + 1, n):
                acc -= W[i, c] * X[c, j]
            X[i, j] = acc / W[i, i]
    return logdet


@njit(cache=True)
def _filter(J, y, c, logdet_R, rows, thr, dts, q, kind, x0, P0, store, xs, Ps, xps, Pps):
    """Information-form filter; returns the total robust log-likelihood. With ``store``
    the filtered and predicted moments are written to xs, Ps, xps, Pps."""
    T = J.shape[0]
    n = J.shape[1]
    ns = x0.shape[0]
    x = x0.copy()
    P = P0.copy()
    M = np.empty((n, n))
    RHS = np.empty((n, ns + 1))
    X = np.empty((n, ns + 1))
    W = np.empty((n, n + ns + 1))
    a = np.empty(n)
    b = np.empty(n)
    total = 0.0
    log2pi = np.log(2.0 * np.pi)
    for k in range(T):
        if k > 0:
            dt = dts[k - 1]
            if kind == 1:
                # x = F x with F = [[I, dt I], [0, I]]; P = F P Fᵀ + Q
                for i in range(n):
                    x[i] += dt * x[n + i]
                for i in range(ns):
                    for j in range(n):
                        P[i, j] += dt * P[i, n + j]
                for i in range(n):
                    for j in range(ns):
                        P[i, j] += dt * P[n + i, j]
                for i in range(n):
                    P[i, i] += q[i] * dt ** 3 / 3.0
                    P[i, n + i] += q[i] * dt ** 2 / 2.0
                    P[n + i, i] += q[i] * dt ** 2 / 2.0
                    P[n + i, n + i] += q[i] * dt
            else:
                for i in range(n):
                    P[i, i] += q[i] * dt
        if store:
            xps[k] = x
            Pps[k] = P
        mk = rows[k]
        if mk > 0:
            Jk = J[k]
            yk = y[k]
            # M = I + J A (A = P[:n, :n]); b = y − J a; rr = c − 2 yᵀa + aᵀ J a
            rr = c[k]
            for i in range(n):
                a[i] = x[i]
            for i in range(n):
                ja = 0.0
                for j in range(n):
                    ja += Jk[i, j] * a[j]
                    acc = 0.0
                    for l in range(n):
                        acc += Jk[i, l] * P[l, j]
                    M[i, j] = acc + (1.0 if i == j else 0.0)
                b[i] = yk[i] - ja
                rr += -2.0 * yk[i] * a[i] + a[i] * ja
            # right-hand sides: b and J P[:n, :]
            for i in range(n):
                RHS[i, 0] = b[i]
                for j in range(ns):
                    acc = 0.0
                    for l in range(n):
                        acc += Jk[i, l] * P[l, j]
                    RHS[i, 1 + j] = acc
            logdet_M = _solve_into(M, RHS, X, W)
            nis = rr
            for i in range(n):
                acc = 0.0
                for j in range(n):
                    acc += P[i, j] * X[j, 0]
                nis -= b[i] * acc
            if nis <= thr[k]:
                # x += P[:, :n] sol; P −= P[:, :n] (I + JA)⁻¹ J P[:n, :]
                for i in range(ns):
                    acc = 0.0
                    for l in range(n):
                        acc += P[i, l] * X[l, 0]
                    x[i] += acc
                D = np.empty((ns, ns))
                for i in range(ns):
                    for j in range(ns):
                        acc = 0.0
                        for l in range(n):
                            acc += P[i, l] * X[l, 1 + j]
                        D[i, j] = acc
                for i in range(ns):
                    for j in range(ns):
                        P[i, j] -= 0.5 * (D[i, j] + D[j, i])
                rho = 0.5 * nis
            else:
                rho = np.sqrt(thr[k] * nis) - 0.5 * thr[k]
            total += -rho - 0.5 * (logdet_R[k] + logdet_M + mk * log2pi)
        if store:
            xs[k] = x
            Ps[k] = P
    return total


def _density(process: ProcessModel) -> tuple[NDArray[np.float64], int]:
    return np.ascontiguousarray(process.spectral_density, dtype=float), _KIND[process.kind]


def information_log_likelihood(lin: LinearisedRecording, process: ProcessModel,
                               times: ArrayLike, prior_mean: ArrayLike,
                               prior_cov: ArrayLike) -> float:
    """Total robust innovation log-likelihood of the linearised recording.

    The first frame is updated from the prior without a prediction, as the trackers do.
    """
    t = np.asarray(times, dtype=float)
    q, kind = _density(process)
    x0 = np.ascontiguousarray(prior_mean, dtype=float)
    P0 = np.ascontiguousarray(prior_cov, dtype=float)
    e2 = np.empty((0, 0))
    e3 = np.empty((0, 0, 0))
    return float(_filter(lin.J, lin.y, lin.c, lin.logdet_R, lin.rows, lin.threshold,
                         np.diff(t), q, kind, x0, P0, False, e2, e3, e2, e3))


def information_moments(lin: LinearisedRecording, process: ProcessModel, times: ArrayLike,
                        prior_mean: ArrayLike, prior_cov: ArrayLike):
    """Filtered and predicted moments (x, P, x_pred, P_pred) and the log-likelihood."""
    t = np.asarray(times, dtype=float)
    q, kind = _density(process)
    x0 = np.ascontiguousarray(prior_mean, dtype=float)
    P0 = np.ascontiguousarray(prior_cov, dtype=float)
    T, ns = t.size, x0.size
    xs, xps = np.zeros((T, ns)), np.zeros((T, ns))
    Ps, Pps = np.zeros((T, ns, ns)), np.zeros((T, ns, ns))
    ll = _filter(lin.J, lin.y, lin.c, lin.logdet_R, lin.rows, lin.threshold, np.diff(t), q,
                 kind, x0, P0, True, xs, Ps, xps, Pps)
    return xs, Ps, xps, Pps, float(ll)


def rts_trajectory(process: ProcessModel, times: ArrayLike, xs, Ps, xps, Pps
                   ) -> NDArray[np.float64]:
    """RTS-smoothed means (T, n_s) of a stored information pass."""
    t = np.asarray(times, dtype=float)
    out = xs.copy()
    for k in range(t.size - 2, -1, -1):
        F = process.transition(t[k + 1] - t[k])
        C = np.linalg.solve(Pps[k + 1], F @ Ps[k]).T
        out[k] = xs[k] + C @ (out[k + 1] - xps[k + 1])
    return out


#: log10 factors of the coarse coordinate search that starts the fit: gating makes the
#: robust likelihood multimodal in the factors (with too little process noise the frames
#: are rejected and the state stops following them, a poor local optimum), so the local
#: search starts from the best point of a decade grid swept per group
GRID_DECADES = np.arange(-4.0, 6.5, 1.0)


def _grid_start(objective: Callable, u0: NDArray[np.float64], box: tuple[float, float]
                ) -> NDArray[np.float64]:
    """Two sweeps of a per-group decade grid (holding the other groups at their best)."""
    grid = np.clip(GRID_DECADES * np.log(10.0), *box)
    u = np.array(u0, dtype=float)
    best = objective(u)
    for _ in range(2):
        for g in range(u.size):
            for v in grid:
                trial = u.copy()
                trial[g] = v
                f = objective(trial)
                if f < best:
                    best, u = f, trial
    return u


@dataclass(frozen=True, eq=False)
class ScaleFit:
    """Result of :func:`fit_scales`.

    scales : (G,) factors of each group's spectral density; process : the scaled
    ProcessModel; log_likelihood : linearised log-likelihood at the result;
    evaluations : likelihood evaluations (compiled filter passes); linearisations : rod
    batches used; at_bound : a factor at its bound; trajectory : (T, n) the last
    linearisation points.
    """

    scales: NDArray[np.float64]
    process: ProcessModel
    log_likelihood: float
    evaluations: int
    linearisations: int
    at_bound: bool
    trajectory: NDArray[np.float64]


def scaled_process(process: ProcessModel, groups: Sequence[NDArray[np.int64]],
                   u: NDArray[np.float64]) -> ProcessModel:
    """``process`` with each group's spectral density multiplied by exp(u[g])."""
    base = process.spectral_density
    q = base.copy()
    for g, idx in enumerate(groups):
        q[idx] = base[idx] * np.exp(u[g])
    return process.with_density(q)


def maximise_on(lin: LinearisedRecording, process: ProcessModel, times: ArrayLike,
                prior_mean: ArrayLike, prior_cov: ArrayLike,
                groups: Sequence[NDArray[np.int64]], u0: ArrayLike, *, grid: bool,
                bounds: tuple[float, float] = (1e-6, 1e6), xtol: float = 0.05,
                ftol: float = 0.05) -> tuple[NDArray[np.float64], float, int]:
    """Maximum of the linearised likelihood over the log factors u of the groups on one
    linearised recording (compiled passes only, no rod solve).

    ``grid``: start from the best point of the decade grid (:data:`GRID_DECADES`, a
    first linearisation), else a local search from ``u0`` (a relinearisation). One
    group: bounded scalar search within ±5 of the start; several: Nelder–Mead.

    Returns
    -------
    (u (G,), −log-likelihood at u, evaluations)
    """
    from scipy.optimize import minimize, minimize_scalar

    t = np.asarray(times, dtype=float)
    box = (np.log(bounds[0]), np.log(bounds[1]))
    evals = [0]

    def objective(v):
        evals[0] += 1
        v = np.clip(np.atleast_1d(v), *box)
        ll = information_log_likelihood(lin, scaled_process(process, groups, v), t,
                                        prior_mean, prior_cov)
        return -ll if np.isfinite(ll) else 1e300

    u = np.array(u0, dtype=float)
    if grid:
        u = _grid_start(objective, u, box)
    if len(groups) == 1:
        lo_b, hi_b = max(box[0], u[0] - 5.0), min(box[1], u[0] + 5.0)
        res = minimize_scalar(objective, bounds=(lo_b, hi_b), method="bounded",
                              options={"xatol": xtol})
        new = np.atleast_1d(res.x)
    else:
        simplex = np.vstack([u] + [u + np.log(10.0) * np.eye(len(groups))[i]
                                   for i in range(len(groups))])
        res = minimize(objective, u, method="Nelder-Mead",
                       options={"initial_simplex": simplex, "xatol": xtol,
                                "fatol": ftol, "maxfev": 400})
        new = np.clip(res.x, *box)
    return new, float(res.fun), evals[0]


def smoothed_on(lin: LinearisedRecording, process: ProcessModel, times: ArrayLike,
                prior_mean: ArrayLike, prior_cov: ArrayLike) -> NDArray[np.float64]:
    """RTS-smoothed state means (T, n_s) of the information pass on ``lin``: the next
    linearisation points."""
    xs, Ps, xps, Pps, _ = information_moments(lin, process, times, prior_mean, prior_cov)
    return rts_trajectory(process, times, xs, Ps, xps, Pps)


def fit_scales(model: Any, process: ProcessModel, times: ArrayLike, measurements: ArrayLike,
               prior_mean: ArrayLike, prior_cov: ArrayLike, groups: Sequence[ArrayLike],
               trajectory: ArrayLike, *, gate: float | None = None,
               bounds: tuple[float, float] = (1e-6, 1e6), xtol: float = 0.05,
               ftol: float = 0.05, max_linearisations: int = 3,
               clip: Callable[[NDArray[np.float64]], NDArray[np.float64]] | None = None
               ) -> ScaleFit:
    """Maximum-likelihood scale factors of the process noise on the linearised recording.

    Parameters
    ----------
    model : MeasurementModel (with noise_cov)
    process : ProcessModel, the starting point (factors 1)
    times : (T,), measurements : (T, m)
    prior_mean, prior_cov : prior of the first frame's state
    groups : θ index arrays, one factor each
    trajectory : (T, n) first linearisation points (e.g. an EKF pass's filtered θ)
    gate : NIS gate probability (None: no gating)
    bounds : range of every factor relative to ``process``
    xtol, ftol : Nelder–Mead tolerances on the log factors and the log-likelihood
    max_linearisations : rod batches at most (the loop stops earlier once a
        relinearisation moves no factor by more than ``xtol``)
    clip : maps θ (T, n) into the load model's bounds (the linearisation points)
    """
    t = np.asarray(times, dtype=float)
    Z = np.asarray(measurements, dtype=float)
    grp = [np.atleast_1d(np.asarray(g, dtype=int)) for g in groups]
    n = process.n_params
    box = (np.log(bounds[0]), np.log(bounds[1]))
    evals = [0]

    def scaled(u):
        return scaled_process(process, grp, u)

    th = np.asarray(trajectory, dtype=float)[:, :n]
    u = np.zeros(len(grp))
    f_opt = np.nan
    rounds = 0
    for rounds in range(1, max_linearisations + 1):
        lin = linearise(model, Z, clip(th) if clip is not None else th, gate)
        new, f_opt, k = maximise_on(lin, process, t, prior_mean, prior_cov, grp, u,
                                    grid=rounds == 1, bounds=bounds, xtol=xtol, ftol=ftol)
        evals[0] += k
        moved = np.max(np.abs(new - u)) if rounds > 1 else np.inf
        u = new
        if moved < np.log1p(xtol) or rounds == max_linearisations:
            break
        th = smoothed_on(lin, scaled(u), t, prior_mean, prior_cov)[:, :n]
    at_bound = bool(np.any(np.isclose(u, box[0]) | np.isclose(u, box[1])))
    return ScaleFit(np.exp(u), scaled(u), -f_opt, evals[0], rounds, at_bound, th)
