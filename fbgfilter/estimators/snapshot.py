"""Snapshot (per-frame) load estimation from one curvature profile, with uncertainty.

Model-based estimation inverts the full Cosserat measurement model
(:class:`fbgfilter.MeasurementModel`, exact Jacobian) frame by frame:

* **fixed hypothesis** (``loads="point:1"``, ``"point:1+dist:1"``, ...): bounded
  nonlinear least squares on the whitened residuals W (h(θ) − y) — maximum likelihood,
  or MAP with an optional Gaussian prior on θ — by a batched projected
  Levenberg–Marquardt (one rod solve with Jacobian per iteration for all starts;
  ``solver="scipy"`` uses ``scipy.optimize.least_squares(method="trf")`` instead).
  Cold starts: the curvature segmentation (:mod:`fbgfilter.estimators.segmentation`),
  the same with the forces scaled up (large deflection), for mixed hypotheses the
  point and distributed roles exchanged, and greedy starts (the fit with one load
  fewer plus the segmentation of its residual); all starts run a few iterations and
  the best one is finished. A start stops early when it has come within ~0.1 standard
  deviations of a better one, or when (near its optimum) its cost less its remaining
  Gauss–Newton improvement is no lower than another start's: only the best result is
  used. A warm start (the previous frame's estimate) replaces them; if its fit is
  statistically unacceptable the cold starts run as well.
* **covariance**: Gauss–Newton / Laplace, (JᵀR⁻¹J + P⁻¹)⁻¹ at the optimum. Without a
  user prior P⁻¹ is the (negligible where the data inform) information of the weak
  prior below, so directions the data cannot resolve report the prior spread (2 N,
  L/√12) instead of a confident value. Two point loads closer than two grating
  spacings are also re-fitted inside one grating interval; other optima that fit
  about as well turn the covariance into the second moment of the mixture of optima
  (``diagnostics["ambiguous"]``, ``["modes"]``) — never a confident wrong answer.
* **number of loads** (``loads="auto"``): every hypothesis with 0..``k_max`` loads
  (point and distributed) is fitted and compared by its Laplace evidence (or BIC); the
  result is the most probable hypothesis' estimate, with every hypothesis and its
  posterior probability in ``diagnostics["hypotheses"]``. Hypotheses are fitted with
  fewer loads first. Cold, once a hypothesis fits the data (χ² p-value ≥
  ``SCREEN_P_VALUE``), every hypothesis with more loads is first fitted quickly from
  its greedy starts only; if that fit is already far below the best log evidence
  (``PRUNE_MARGIN``, allowing for its remaining Gauss–Newton improvement) it is not
  refined (``diagnostics["pruned"]``), otherwise it gets all its starts. The starts
  with the forces scaled up are not used by "auto" (see ``AUTO_SCALED_START``).
* **precision limit**: :func:`crlb` is the Cramér–Rao bound (JᵀR⁻¹J)⁻¹ on θ.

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
* loads of one kind are exchangeable (the evidence counts the K! labellings);
* the Laplace approximation is taken at the maximum-likelihood estimate; the uniform
  priors enter its Hessian with their variance (L²/12) so that directions the data do
  not resolve cost at most their prior range, the Gaussian mass outside the bounds is
  discounted, and the width curvature of a distributed load is raised to its secant
  curvature over one grating spacing (the cost is flat to second order in w at w → 0).

Internally a distributed load is optimised in its edges and resultant
(a, b, fx, fy) = (c − w/2, c + w/2, fx, fy) with 0 ≤ a < b ≤ L, b − a ≥ L·1e-3 (a
load may end exactly at the base or the tip); θ, covariance and names are reported in
(c, w, fx, fy). Loads of one kind are reported sorted by location.

Wavelength-level input: :func:`estimate_snapshot_wavelengths` converts wavelengths to
curvature with :meth:`fbgfilter.MulticoreFiber.curvature_from_wavelengths` (per-station
weighted least squares that rejects the common mode) and passes the curvature and its
propagated per-station 2×2 covariance (``noise_cov``) to :func:`estimate_snapshot`.
For a linear fiber model with a per-station common mode this loses no information on
the curvature.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from math import lgamma
from typing import Any, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares
from scipy.special import chdtrc, ndtr

from ..estimate import Estimate
from ..fiber import MulticoreFiber
from ..loads import MIN_WIDTH_FRACTION, LoadModel
from ..model import MeasurementModel
from ..rod import ConvergenceError, DistributedLoad, PointLoad, Rod, SolverOptions, \
    check_stations
from .segmentation import SegmentationStarts, hypothesis_specs, unloaded_curvature
from .._validate import check_curvature_std

__all__ = [
    "estimate_snapshot",
    "estimate_snapshot_wavelengths",
    "crlb",
    "Hypothesis",
    "FORCE_SCALE",
]

#: prior standard deviation of each force component in the evidence, N
FORCE_SCALE = 2.0
#: bound on each force component (and distributed-load resultant) in units of EI/L²
FORCE_BOUND = 100.0
#: eigenvalues of a scaled information matrix below this fraction of the largest are
#: floored there (a very large, finite variance)
RCOND = 1e-12
_LOG2PI = np.log(2.0 * np.pi)
#: iterations all starts (and, for "auto", all hypotheses) run before only the best
#: start of each hypothesis, and only hypotheses that can still matter, continue
RACE_ITERATIONS = 8
#: "auto": a hypothesis whose log evidence is this far below the best after the race
#: (allowing for its remaining Gauss–Newton improvement) is not refined further
PRUNE_MARGIN = 3.0
#: "auto": convergence tolerance (½χ²) and iteration limit of the hypotheses while they
#: are compared; the chosen one is then refined to the full ``tol`` / ``max_iter``
AUX_TOL = 1e-2
AUX_MAX_ITER = 12
#: with warm starts (tracking) the hypotheses other than the chosen one are refined a
#: few iterations per frame only: they keep converging over the following frames
RACE_ITERATIONS_WARM = 4
AUX_MAX_ITER_WARM = 6
#: a start of a race stops when it cannot end more than this (½χ²) below another start
#: (its cost less its Gauss–Newton decrement); None: every start runs to convergence
RACE_TIE: float | None = 0.05
#: "auto", cold: a hypothesis is first fitted only from its greedy starts (``_Runner.screen``)
#: when a hypothesis with fewer loads fits with a χ² p-value at least this; it gets the
#: full set of starts unless that quick fit is already pruned (PRUNE_MARGIN)
SCREEN_P_VALUE = 1e-3
#: iterations of the screening race and in total (race + finish)
SCREEN_ITERATIONS = (3, 3)
#: "auto": include the segmentation start with the forces scaled up. Off: with the
#: large-deflection segmentation basis, leaving it out changed neither the chosen
#: hypothesis nor its fit (½χ² within 0.05) on 300 seeded frames with 0–2 loads of the
#: benchmark's range, and it costs about a quarter of the rod solves; fixed hypotheses
#: keep it
AUTO_SCALED_START = False
#: the last Gauss–Newton step is taken without a further rod solve when it is predicted
#: to improve ½χ² by less than this (see ``_lm``)
FINAL_STEP_TOL = 1e-3


@dataclass(frozen=True, eq=False)
class Hypothesis:
    """One load hypothesis compared by ``estimate_snapshot(..., loads="auto")``.

    Attributes
    ----------
    spec : str
        e.g. "none", "point:1", "point:1+dist:1".
    n_params : int
    log_evidence : float
        Laplace approximation of log p(y | hypothesis) (prior in the module docstring).
    bic : float
        χ² + n ln(m) at the estimate (m valid measurements).
    probability : float
        Posterior probability among the compared hypotheses (by ``criterion``).
    estimate : Estimate
        The hypothesis' estimate.
    """

    spec: str
    n_params: int
    log_evidence: float
    bic: float
    probability: float
    estimate: Estimate


# ============================================================================ data
@dataclass(frozen=True, eq=False)
class _Data:
    """One frame: valid measurement rows and their whitening."""

    stations: NDArray[np.float64]       # (M,)
    curvature: NDArray[np.float64]      # (M, 2) with NaN at missing rows
    cov: NDArray[np.float64]            # (M, 2, 2)
    rows: NDArray[np.int64]             # valid rows of the station-major 2M vector
    y: NDArray[np.float64]              # (m,) measured values at rows
    W: NDArray[np.float64] | None       # (m, m) whitening W R Wᵀ = I (None: diagonal)
    wdiag: NDArray[np.float64] | None   # (m,) 1/σ when the noise is independent
    logdet_R: float
    missing: tuple[int, ...]            # stations with at least one missing component

    @property
    def n_valid(self) -> int:
        return int(self.rows.size)

    @cached_property
    def wy_norm(self) -> float:
        """|W y| (computed once: it scales the evaluation noise of every cost)."""
        return float(np.linalg.norm(self.whiten(self.y)))

    def whiten(self, v: NDArray[np.float64]) -> NDArray[np.float64]:
        """W v for (..., m) rows."""
        return v * self.wdiag if self.W is None else v @ self.W.T

    def whiten_jacobian(self, H: NDArray[np.float64]) -> NDArray[np.float64]:
        """W H for (B, m, n)."""
        return H * self.wdiag[:, None] if self.W is None else np.matmul(self.W, H)

    def unwhiten(self, r: NDArray[np.float64]) -> NDArray[np.float64]:
        """W⁻¹ r for (m,)."""
        return r / self.wdiag if self.W is None else np.linalg.solve(self.W, r)

    @property
    def variance(self) -> NDArray[np.float64]:
        return np.stack([self.cov[:, 0, 0], self.cov[:, 1, 1]], axis=1)


def _as_curvature(curvature: ArrayLike, M: int) -> NDArray[np.float64]:
    u = np.asarray(curvature, dtype=float)
    if u.shape == (2 * M,):
        u = u.reshape(M, 2)
    if u.ndim != 2 or u.shape[0] != M or u.shape[1] not in (2, 3):
        raise ValueError(f"curvature must have shape ({M}, 2) or ({M}, 3): (u1, u2[, u3]) "
                         f"in 1/m at the {M} stations; got shape {u.shape}")
    u = np.array(u[:, :2])
    if np.any(np.isinf(u)):
        raise ValueError("curvature must not contain inf (use NaN for a missing station)")
    return u


def _station_cov(M: int, noise_std: ArrayLike | None, noise_cov: ArrayLike | None,
                 missing_rows: NDArray[np.bool_]) -> NDArray[np.float64]:
    if noise_cov is not None:
        c = np.array(noise_cov, dtype=float)
        if c.shape != (M, 2, 2):
            raise ValueError(f"noise_cov must have shape ({M}, 2, 2) (per-station covariance "
                             f"of (u1, u2), (1/m)²); got {c.shape}")
        used = ~missing_rows.reshape(M, 2)
        pair = used[:, :, None] & used[:, None, :]
        if not np.all(np.isfinite(c[pair])):
            raise ValueError("noise_cov must be finite at the valid stations")
        c = np.where(pair, c, np.eye(2))
        if not np.allclose(c, np.swapaxes(c, 1, 2), rtol=1e-9, atol=0.0):
            raise ValueError("noise_cov must be symmetric")
        det = c[:, 0, 0] * c[:, 1, 1] - c[:, 0, 1] ** 2
        if np.any(c[:, 0, 0] <= 0) or np.any(c[:, 1, 1] <= 0) or np.any(det <= 0):
            raise ValueError("noise_cov must be positive definite at every valid station")
        return c
    if noise_std is None:
        raise ValueError("give noise_std (1/m) or noise_cov ((M, 2, 2), (1/m)²)")
    sd = check_curvature_std(noise_std, M)
    c = np.zeros((M, 2, 2))
    c[:, 0, 0] = sd[:, 0] ** 2
    c[:, 1, 1] = sd[:, 1] ** 2
    return c


def _prepare(stations: NDArray[np.float64], curvature: ArrayLike, noise_std, noise_cov
             ) -> _Data:
    M = stations.size
    u = _as_curvature(curvature, M)
    bad = ~np.isfinite(u)
    cov = _station_cov(M, noise_std, noise_cov, bad.reshape(-1))
    rows = np.flatnonzero(~bad.reshape(-1))
    if rows.size == 0:
        raise ValueError("curvature has no finite value: every station is missing")
    missing = tuple(int(j) for j in np.flatnonzero(bad.any(axis=1)))
    if noise_cov is None:
        var = np.stack([cov[:, 0, 0], cov[:, 1, 1]], axis=1).reshape(-1)[rows]
        return _Data(stations, np.where(bad, np.nan, u), cov, rows, u.reshape(-1)[rows],
                     None, 1.0 / np.sqrt(var), float(np.sum(np.log(var))), missing)
    # per-station inverse Cholesky factor of the 2x2 covariance (W_j C_j W_jᵀ = I)
    l11 = np.sqrt(cov[:, 0, 0])
    l21 = cov[:, 1, 0] / l11
    l22 = np.sqrt(cov[:, 1, 1] - l21 ** 2)
    Wfull = np.zeros((M, 2, 2))
    Wfull[:, 0, 0] = 1.0 / l11
    Wfull[:, 1, 0] = -l21 / (l11 * l22)
    Wfull[:, 1, 1] = 1.0 / l22
    logdet_st = 2.0 * (np.log(l11) + np.log(l22))
    part = bad.any(axis=1) & ~bad.all(axis=1)
    if np.any(part):
        # one component missing: the marginal variance of the other
        for j in np.flatnonzero(part):
            comp = 0 if not bad[j, 0] else 1
            Wfull[j] = 0.0
            Wfull[j, comp, comp] = 1.0 / np.sqrt(cov[j, comp, comp])
            logdet_st[j] = np.log(cov[j, comp, comp])
    big = np.zeros((2 * M, 2 * M))
    idx = np.arange(M)
    for a in range(2):
        for b in range(2):
            big[2 * idx + a, 2 * idx + b] = Wfull[:, a, b]
    W = big[np.ix_(rows, rows)]
    logdet = float(np.sum(logdet_st[~bad.all(axis=1)]))
    return _Data(stations, np.where(bad, np.nan, u), cov, rows, u.reshape(-1)[rows], W,
                 None, logdet, missing)


# ============================================================================ problem
class _Problem:
    """Whitened residual r(φ) = W (h(θ(φ)) − y) [; U (θ(φ) − μ)] of one hypothesis.

    φ is θ with each distributed load's (c, w) replaced by its edges
    (a, b) = (c − w/2, c + w/2), so that box bounds keep the load on the rod; the
    resultant (fx, fy) of θ stays finite as a load narrows towards a point load, which
    keeps the problem well conditioned.
    """

    def __init__(self, model: MeasurementModel, data: _Data,
                 prior: tuple[NDArray[np.float64], NDArray[np.float64]] | None):
        lm = model.load_model
        self.model = model
        self.lm = lm
        self.data = data
        n = lm.n_params
        self.n = n
        L = lm.length
        # strictly inside LoadModel's own width clip (its derivative is 0 below it)
        wmin = MIN_WIDTH_FRACTION * L * (1.0 + 1e-6)
        self.wmin = wmin
        lo = np.full(n, -np.inf)
        hi = np.full(n, np.inf)
        pw = lm.point_width
        # a load proximal of every valid grating bends nothing that is measured: such
        # loads are excluded (a quarter grating spacing beyond the first one), so that an
        # unneeded extra load cannot hide there at no cost in the evidence
        self.s_vis = _visible_from(data.stations, data.curvature, L)
        for i in range(lm.n_point):
            lo[pw * i], hi[pw * i] = self.s_vis, L
        base = pw * lm.n_point
        self.dist_idx = [base + 4 * j for j in range(lm.n_dist)]
        for k in self.dist_idx:
            lo[k], hi[k] = 0.0, L - wmin
            lo[k + 1], hi[k + 1] = max(wmin, self.s_vis), L
        # forces (and resultants) beyond FL²/EI = FORCE_BOUND are outside any sensible
        # use of the rod model (and make the rod solve slow): bounded
        _, frc, fpl = _location_and_force_blocks(lm)
        fb = FORCE_BOUND * model.rod.EI / L ** 2
        for idx in (frc, fpl):
            lo[idx], hi[idx] = -fb, fb
        self.lo, self.hi = lo, hi
        self.bounded = np.isfinite(lo)
        self.prior = None
        if prior is not None:
            mu, P = prior
            Pinv = np.linalg.inv(P)
            U = np.linalg.cholesky(0.5 * (Pinv + Pinv.T)).T     # Uᵀ U = P⁻¹
            self.prior = (mu, U)
        self.m = data.n_valid
        self._eye = np.eye(n)
        #: base moment m(0) implied by the measured curvature (set by the runner)
        self.base_guess: NDArray[np.float64] | None = None
        #: diagonal information added to the Gauss–Newton matrix (the weak prior's)
        self.ridge: NDArray[np.float64] | None = None
        if n == 0:
            self.unloaded = unloaded_curvature(model.rod, data.stations, model.options)

    # -- parameter transforms (batched over leading axes)
    def phi(self, theta: NDArray[np.float64]) -> NDArray[np.float64]:
        p = np.array(theta, dtype=float)
        for k in self.dist_idx:
            c, w = p[..., k].copy(), p[..., k + 1].copy()
            p[..., k], p[..., k + 1] = c - 0.5 * w, c + 0.5 * w
        return p

    def theta(self, phi: NDArray[np.float64]) -> NDArray[np.float64]:
        t = np.array(phi, dtype=float)
        L = self.lm.length
        for k in self.dist_idx:
            a, b = t[..., k].copy(), t[..., k + 1].copy()
            c, w = 0.5 * (a + b), b - a
            # keep c ± w/2 inside [0, L] in floating point (LoadModel's clip would
            # otherwise zero the derivative at a load ending exactly at the base or tip)
            for _ in range(4):
                out = (c + 0.5 * w > L) | (c - 0.5 * w < 0.0)
                if not np.any(out):
                    break
                w = np.where(out, np.nextafter(w, 0.0), w)
            t[..., k], t[..., k + 1] = c, w
        return t

    def dtheta(self, phi: NDArray[np.float64]) -> NDArray[np.float64]:
        """dθ/dφ, (..., n, n)."""
        D = np.broadcast_to(self._eye, phi.shape + (self.n,)).copy()
        for k in self.dist_idx:
            D[..., k, k] = D[..., k, k + 1] = 0.5
            D[..., k + 1, k], D[..., k + 1, k + 1] = -1.0, 1.0
        return D

    def project(self, phi: NDArray[np.float64]) -> NDArray[np.float64]:
        """Clip to the box and keep every distributed load at least wmin wide."""
        p = np.clip(phi, self.lo, self.hi)
        for k in self.dist_idx:
            a, b = p[..., k], p[..., k + 1]
            narrow = (b - a) < self.wmin
            if np.any(narrow):
                mid = np.clip(0.5 * (a + b), 0.5 * self.wmin, self.lm.length - 0.5 * self.wmin)
                p[..., k] = np.where(narrow, mid - 0.5 * self.wmin, a)
                p[..., k + 1] = np.where(narrow, mid + 0.5 * self.wmin, b)
        return p

    # -- evaluation
    def evaluate(self, phi: NDArray[np.float64], m0: NDArray[np.float64] | None
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """r (B, m[+n]), J = dr/dφ (B, m[+n], n), base moments (B, 3); a failed rod solve
        gives r = inf for that set."""
        th = self.theta(phi)
        if self.n == 0:
            z = np.broadcast_to(self.unloaded.reshape(1, -1),
                                (th.shape[0], 2 * self.data.stations.size))
            r = self.data.whiten(z[:, self.data.rows] - self.data.y)
            return r, np.zeros(r.shape + (0,)), np.zeros((th.shape[0], 3))
        try:
            ev = self.model.evaluate(th, jacobian=True, initial_moment=m0)
            z, H, mom = ev.z, ev.jacobian, ev.base_moment
        except ConvergenceError:
            B = th.shape[0]
            z = np.full((B, self.model.n_meas), np.inf)
            H = np.zeros((B, self.model.n_meas, self.n))
            mom = np.full((B, 3), np.nan)
            for b in range(B):
                try:
                    ev = self.model.evaluate(th[b:b + 1], jacobian=True,
                                             initial_moment=None if m0 is None else m0[b])
                except ConvergenceError:
                    continue
                z[b], H[b], mom[b] = ev.z[0], ev.jacobian[0], ev.base_moment[0]
        data = self.data
        rows = data.rows
        bad = None
        if not np.isfinite(z).all():
            bad = ~np.all(np.isfinite(z), axis=1)
            z = np.where(bad[:, None], 0.0, z)
        r = data.whiten(z[:, rows] - data.y)
        if bad is not None:
            r[bad] = np.inf
        Hv = H[:, rows, :]
        if self.dist_idx:
            D = self.dtheta(phi)
            Hv = Hv @ D
        J = data.whiten_jacobian(Hv)
        if self.prior is not None:
            mu, U = self.prior
            UD = U @ (D if self.dist_idx else self._eye)
            r = np.concatenate([r, (th - mu) @ U.T], axis=1)
            J = np.concatenate([J, np.broadcast_to(UD, (J.shape[0],) + UD.shape[-2:])],
                               axis=1)
        if not np.isfinite(r).all():
            r = np.where(np.isfinite(r), r, np.inf)
        return r, J, mom


@dataclass
class _Fit:
    phi: NDArray[np.float64]
    r: NDArray[np.float64]
    J: NDArray[np.float64]
    cost: float
    base_moment: NDArray[np.float64]
    nit: int
    nfev: int
    converged: bool
    decrement: float
    start: str
    lam: float = 1e-3
    pruned: bool = False
    #: other optima that fit about as well (found by ``_Runner.escape``)
    alternatives: list = field(default_factory=list)


def _cost_noise(r: NDArray[np.float64], data: "_Data") -> NDArray[np.float64]:
    """Evaluation noise of ½|r|² (B,) caused by a relative error ~1e-9 of the rod
    solution z: |r_data| · 1e-9 · |W z|, with |W z| ≤ |r_data| + |W y|."""
    rd = np.sqrt(np.sum(r[:, :data.n_valid] ** 2, axis=1))
    return 1e-9 * rd * (rd + data.wy_norm)


def _free_mask(phi, g, lo, hi):
    """Parameters not held at a bound by the gradient (projected gradient)."""
    at_lo = (phi <= lo) & (g > 0)
    at_hi = (phi >= hi) & (g < 0)
    return ~(at_lo | at_hi)


#: ``_lm``: a start within this squared Mahalanobis distance (in the Gauss–Newton metric,
#: i.e. ~0.1 standard deviations) of a better start is a duplicate and stops
DUPLICATE_D2 = 1e-2


def _duplicates(act: NDArray[np.int64], phi: NDArray[np.float64], cost: NDArray[np.float64],
                A: NDArray[np.float64], failed: NDArray[np.bool_], anchor: _Fit | None = None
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


def _lm(prob: _Problem, phi0: NDArray[np.float64], m0: NDArray[np.float64] | None,
        labels: Sequence[str], *, max_iter: int = 60, tol: float = 1e-6,
        lam0: float | NDArray[np.float64] = 1e-3, race_tie: float | None = None,
        anchor: _Fit | None = None) -> list[_Fit]:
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
    m = prob.data.n_valid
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
    return [_Fit(phi[b].copy(), r[b].copy(), J[b].copy(), float(cost[b]), mom[b].copy(),
                 int(nit[b]), int(nfev[b]), bool(conv[b]), float(dec[b]), labels[b],
                 float(lam[b])) for b in range(B)]


def _scipy_fit(prob: _Problem, phi0: NDArray[np.float64], m0: NDArray[np.float64] | None,
               label: str, *, max_iter: int = 60, tol: float = 1e-6) -> _Fit:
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
    return _Fit(x, r.copy(), J.copy(), 0.5 * float(r @ r), st["mom"].copy(), int(sol.nfev),
                calls[0], bool(sol.status > 0 and dec < max(tol, 1e-6)), dec, label)


# ============================================================================ covariance
def _robust_inverse(H: NDArray[np.float64]) -> tuple[NDArray[np.float64], float]:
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


def _visible_from(stations: NDArray[np.float64], curvature: NDArray[np.float64],
                  length: float) -> float:
    """Smallest load location that bends a measured station: the first valid station
    plus a quarter of the median grating spacing (0 when no spacing is known)."""
    valid = np.isfinite(curvature).any(axis=1)
    st = stations[valid]
    if st.size < 2:
        return 0.0
    return float(min(st[0] + 0.25 * np.median(np.diff(st)), 0.5 * length))


def _rcond(H: NDArray[np.float64]) -> float:
    """Reciprocal condition number of an information matrix scaled to unit diagonal."""
    if H.shape[0] == 0:
        return 1.0
    d = np.sqrt(np.maximum(np.diag(H), 0.0))
    d = np.where(d > 0, d, 1.0)
    w = np.linalg.eigvalsh(H / np.outer(d, d))
    return float(max(w[0], 0.0) / max(w[-1], 1e-300))


def _location_and_force_blocks(lm: LoadModel):
    """Indices in φ of: locations (s, a, b), point forces (fx, fy[, fz]), and the
    distributed-load resultants (fx, fy)."""
    pw = lm.point_width
    loc, frc, fpl = [], [], []
    for i in range(lm.n_point):
        loc.append(pw * i)
        frc += list(range(pw * i + 1, pw * i + pw))
    base = pw * lm.n_point
    for j in range(lm.n_dist):
        k = base + 4 * j
        loc += [k, k + 1]
        fpl += [k + 2, k + 3]
    return np.asarray(loc, int), np.asarray(frc, int), np.asarray(fpl, int)


def _log_evidence(prob: _Problem, fit: _Fit, force_scale: float, secant: bool = True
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
        for k in prob.dist_idx:
            Mx[k:k + 2, k:k + 2] = [[1.0, -0.5], [1.0, 0.5]]
        psi = fit.phi.copy()
        lo, hi = prob.lo.copy(), prob.hi.copy()
        for k in prob.dist_idx:
            a, b = fit.phi[k], fit.phi[k + 1]
            psi[k], psi[k + 1] = 0.5 * (a + b), b - a
            lo[k], hi[k] = 0.0, L
            lo[k + 1], hi[k + 1] = prob.wmin, L
        Jd = fit.J[:m] @ Mx
        loc, frc, fpl = _location_and_force_blocks(lm)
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
        if secant and prob.dist_idx:
            g = Jd.T @ rd
            step = float(np.median(np.diff(data.stations))) if data.stations.size > 1 else L
            trials, moves = [], []
            for k in prob.dist_idx:
                p2 = fit.phi.copy()
                p2[k] = max(p2[k] - 0.5 * step, 0.0)
                p2[k + 1] = min(p2[k + 1] + 0.5 * step, L)
                trials.append(p2)
                moves.append(np.linalg.solve(Mx, p2 - fit.phi))
            try:
                ev = prob.model.evaluate(prob.theta(np.asarray(trials)))
                r2 = data.whiten(ev.z[:, data.rows] - data.y)
                for k, d, rr in zip(prob.dist_idx, moves, r2):
                    dw = d[k + 1]
                    if dw <= 0:
                        continue
                    rise = 0.5 * float(rr @ rr) - 0.5 * chi2 - float(g @ d)
                    h_sec = 2.0 * rise / dw ** 2
                    Hpost[k + 1, k + 1] = max(Hpost[k + 1, k + 1], h_sec + hp[k + 1])
            except ConvergenceError:
                pass
    sign, logdet = np.linalg.slogdet(Hpost)
    if sign <= 0:
        logdet = float(np.sum(np.log(np.maximum(np.linalg.eigvalsh(Hpost), 1e-300))))
    logz = loglik + logprior + 0.5 * n * _LOG2PI - 0.5 * logdet
    # probability mass of the Laplace Gaussian inside the bounds
    cov = np.linalg.inv(Hpost) if sign > 0 else _robust_inverse(Hpost)[0]
    sd = np.sqrt(np.maximum(np.diag(cov), 1e-300))
    b = np.isfinite(lo)
    if np.any(b):
        upper = ndtr((hi[b] - psi[b]) / sd[b])
        lower = ndtr((lo[b] - psi[b]) / sd[b])
        logz += float(np.sum(np.log(np.maximum(upper - lower, 1e-300))))
    # exchangeable loads of each kind: K! equivalent labellings
    logz += lgamma(lm.n_point + 1) + lgamma(lm.n_dist + 1)
    return float(logz), float(bic), chi2


# ============================================================================ estimates
def _block_order(lm: LoadModel, theta: NDArray[np.float64]) -> NDArray[np.int64]:
    """Permutation of θ that sorts the point loads by s and the distributed loads by c
    (loads of one kind are exchangeable)."""
    pw = lm.point_width
    blocks = [np.arange(pw * i, pw * i + pw) for i in range(lm.n_point)]
    blocks.sort(key=lambda b: theta[b[0]])
    base = pw * lm.n_point
    dblocks = [np.arange(base + 4 * j, base + 4 * j + 4) for j in range(lm.n_dist)]
    dblocks.sort(key=lambda b: theta[b[0]])
    allb = blocks + dblocks
    return np.concatenate(allb) if allb else np.zeros(0, int)


def _weak_prior_information(prob: _Problem, force_scale: float) -> NDArray[np.float64]:
    """Diagonal information (n,) of the weakly-informative prior in φ: 12/L² for
    locations and edges, 1/force_scale² for forces and resultants."""
    loc, frc, fpl = _location_and_force_blocks(prob.lm)
    hp = np.zeros(prob.n)
    hp[loc] = 12.0 / prob.lm.length ** 2
    hp[frc] = 1.0 / force_scale ** 2
    hp[fpl] = 1.0 / force_scale ** 2
    return hp


def _covariance(prob: _Problem, fit: _Fit, force_scale: float
                ) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """θ and its Gauss–Newton covariance, load blocks sorted by location; and the
    reciprocal condition number of the data information."""
    H = fit.J.T @ fit.J                        # includes the prior rows when present
    rcond = _rcond(H)
    if prob.prior is None:
        # the weak prior's information bounds the variance of unresolved directions by
        # the prior spread (negligible wherever the data inform)
        H = H + np.diag(_weak_prior_information(prob, force_scale))
    cov_phi, _ = _robust_inverse(H)
    D = prob.dtheta(fit.phi)
    theta = prob.theta(fit.phi)
    cov = D @ cov_phi @ D.T
    cov = 0.5 * (cov + cov.T)
    if prob.prior is None:
        order = _block_order(prob.lm, theta)
        theta, cov = theta[order], cov[np.ix_(order, order)]
    return theta, cov, rcond


def _estimate(prob: _Problem, fit: _Fit, *, time, extra: dict, force_scale: float,
              modes: Sequence[tuple[_Fit, float]] = ()) -> Estimate:
    """The Estimate of a fit. ``modes``: other local optima (fit, log evidence) that fit
    the data about as well; the covariance is then the mixture's second moment about
    the estimate (weights ∝ evidence, the fit's own log evidence in extra)."""
    lm = prob.lm
    data = prob.data
    m = data.n_valid
    theta, cov, rcond = _covariance(prob, fit, force_scale)
    mode_list = []
    if modes:
        logz = np.array([extra["log_evidence"]] + [z for _, z in modes])
        w = np.exp(logz - logz.max())
        w /= w.sum()
        mix = w[0] * cov
        for wk, (f, _) in zip(w[1:], modes):
            th_k, cov_k, _ = _covariance(prob, f, force_scale)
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
    return Estimate(theta, cov, lm.names, lm, time=time, diagnostics=diag)


def _none_fit(prob: _Problem) -> _Fit:
    r, J, mom = prob.evaluate(np.zeros((1, 0)), None)
    return _Fit(np.zeros(0), r[0], J[0], 0.5 * float(r[0] @ r[0]), mom[0], 0, 1, True, 0.0,
                "none")


def _initial_for(initial, spec: str) -> tuple[NDArray[np.float64], NDArray | None] | None:
    """(θ0, base moment) for a hypothesis from a previous Estimate (or its hypotheses)."""
    if initial is None:
        return None
    if isinstance(initial, Estimate):
        cands = [initial]
        for h in initial.diagnostics.get("hypotheses", ()) or ():
            cands.append(h.estimate)
        for e in cands:
            if e.load_model.spec == spec:
                m0 = e.diagnostics.get("base_moment")
                m0 = None if m0 is None or not np.all(np.isfinite(m0)) else np.asarray(m0)
                return np.asarray(e.theta, dtype=float), m0
        return None
    return np.asarray(initial, dtype=float), None


def _blocks(lm: LoadModel, theta: NDArray[np.float64]):
    """Point blocks and distributed blocks of θ as lists of arrays."""
    pw = lm.point_width
    pts = [theta[pw * i:pw * i + pw] for i in range(lm.n_point)]
    base = pw * lm.n_point
    dists = [theta[base + 4 * j:base + 4 * j + 4] for j in range(lm.n_dist)]
    return pts, dists


def _nested_start(lm_w: LoadModel, th_w: NDArray[np.float64], lm_t: LoadModel,
                  th_t: NDArray[np.float64] | None, spacing: float
                  ) -> NDArray[np.float64] | None:
    """Warm start for hypothesis T built from the previous frame's chosen hypothesis W.

    W's loads fill T's slots of the same kind, strongest (resultant) first; a load that
    has no slot of its kind left takes one of the other kind (a point load becomes a
    distributed load 1.5 grating spacings wide with the same resultant, a distributed
    load a point load at its centre); T's remaining slots take the loads of T's previous
    estimate farthest from those. A hypothesis that is not chosen may drift away from
    the data between frames; this keeps every hypothesis next to them."""
    if lm_t.axial != lm_w.axial or (lm_t.n_point, lm_t.n_dist) == (lm_w.n_point, lm_w.n_dist):
        return None
    L = lm_t.length
    ax = [0.0] if lm_t.axial else []
    w2 = min(1.5 * spacing, L)
    pw, dw = _blocks(lm_w, th_w)
    loads = [("point", b, float(np.hypot(b[1], b[2]))) for b in pw]
    loads += [("dist", b, float(np.hypot(b[2], b[3]))) for b in dw]
    loads.sort(key=lambda x: -x[2])
    points, dists = [], []
    for kind, b, _ in loads:
        if kind == "point" and len(points) < lm_t.n_point:
            points.append(np.asarray(b, dtype=float))
        elif kind == "dist" and len(dists) < lm_t.n_dist:
            dists.append(np.asarray(b, dtype=float))
        elif kind == "point" and len(dists) < lm_t.n_dist:
            c = float(np.clip(b[0], w2 / 2, L - w2 / 2))
            dists.append(np.array([c, w2, b[1], b[2]]))
        elif kind == "dist" and len(points) < lm_t.n_point:
            points.append(np.array([b[0], b[2], b[3]] + ax))
    if len(points) < lm_t.n_point or len(dists) < lm_t.n_dist:
        if th_t is None:
            return None
        pt, dt = _blocks(lm_t, th_t)

        def farthest(cands, k):
            cands, out = list(cands), []
            for _ in range(k):
                ref = [b[0] for b in points + dists + out]
                far = max(cands, key=lambda b: min([abs(b[0] - x) for x in ref] or [np.inf]))
                out.append(far)
                cands = [c for c in cands if c is not far]
            return out

        points += farthest(pt, lm_t.n_point - len(points))
        dists += farthest(dt, lm_t.n_dist - len(dists))
    points.sort(key=lambda b: b[0])
    dists.sort(key=lambda b: b[0])
    return np.concatenate(points + dists) if points or dists else np.zeros(0)


def _extra_starts(lm: LoadModel, theta: NDArray[np.float64]) -> list[NDArray[np.float64]]:
    """A variant of a segmentation start with the forces scaled up (segmentation tends to
    underestimate forces when the lever arms shorten at large deflection)."""
    out = []
    _, frc, fpl = _location_and_force_blocks(lm)
    for scale in (1.6,):
        t = theta.copy()
        t[frc] *= scale
        t[fpl] *= scale
        out.append(t)
    return out


def _swap_roles(lm: LoadModel, theta: NDArray[np.float64]) -> NDArray[np.float64]:
    """A start with the first point load and the first distributed load exchanged
    (a narrow distributed load can take the part of a point load and vice versa)."""
    t = theta.copy()
    pw = lm.point_width
    k = pw * lm.n_point
    s, f = theta[0], theta[1:3]
    c, w, F = theta[k], max(theta[k + 1], 1e-3 * lm.length), theta[k + 2:k + 4]
    t[0], t[1:3] = c, F
    t[k], t[k + 1], t[k + 2:k + 4] = s, w, f
    return t


class _Runner:
    """Fits hypotheses of one frame."""

    def __init__(self, rod: Rod, data: _Data, *, axial: bool, options: SolverOptions,
                 solver: str, max_iter: int, tol: float, n_starts: int,
                 force_scale: float = FORCE_SCALE):
        self.rod = rod
        self.force_scale = force_scale
        self.data = data
        self.axial = axial
        self.options = options
        self.solver = solver
        self.max_iter = max_iter
        self.tol = tol
        self.n_starts = n_starts
        self._seg = None
        self._seg_starts: dict[tuple[int, int], list[NDArray[np.float64]]] = {}
        self._baseline = None
        self._base_guess: NDArray[np.float64] | None | bool = False   # False: not yet
        #: fits of hypotheses done in this frame (spec -> (problem, fit)), reused as the
        #: base of greedy starts for hypotheses with one load more
        self.fitted: dict[str, tuple[_Problem, _Fit]] = {}

    def problem(self, spec: str, prior=None) -> _Problem:
        lm = LoadModel.from_spec(spec, self.rod.length, axial=self.axial)
        mm = MeasurementModel(self.rod, self.data.stations, lm, options=self.options)
        prob = _Problem(mm, self.data, prior)
        prob.base_guess = self.base_guess()
        if prior is None:
            prob.ridge = _weak_prior_information(prob, self.force_scale)
        return prob

    def spacing(self) -> float:
        """Median spacing of the stations with a valid measurement, m."""
        valid = np.isfinite(self.data.curvature).any(axis=1)
        st = self.data.stations[valid]
        return float(np.median(np.diff(st))) if st.size > 1 else self.rod.length / 10

    def base_guess(self) -> NDArray[np.float64] | None:
        """m(0) = EI (u(0) − u*) from the curvature extrapolated linearly to the base
        (R(0) = I): a starting point of the rod solve on the measured equilibrium
        branch (at very large deflection a dead-load rod can have several)."""
        if self._base_guess is False:
            u = self.data.curvature
            st = self.data.stations
            out = np.zeros(3)
            for k in range(2):
                ok = np.flatnonzero(np.isfinite(u[:, k]))
                if ok.size == 0:
                    continue
                if ok.size == 1:
                    u0 = u[ok[0], k]
                else:
                    i, j = ok[0], ok[1]
                    u0 = u[i, k] - st[i] * (u[j, k] - u[i, k]) / (st[j] - st[i])
                out[k] = self.rod.EI * (u0 - self.rod.precurvature[k])
            self._base_guess = out if np.all(np.isfinite(out)) else None
        return self._base_guess

    def baseline(self) -> NDArray[np.float64]:
        if self._baseline is None:
            self._baseline = unloaded_curvature(self.rod, self.data.stations, self.options)
        return self._baseline

    def segmenter(self) -> SegmentationStarts:
        """The segmentation of this frame's profile (built once)."""
        if self._seg is None:
            u = self.data.curvature - self.baseline()
            self._seg = SegmentationStarts(self.rod, self.data.stations, u,
                                           self.data.variance)
        return self._seg

    def segmentation(self, lm: LoadModel) -> list[NDArray[np.float64]]:
        """Segmentation starts of a load model (computed once per kind of model)."""
        key = (lm.n_point, lm.n_dist)
        if key not in self._seg_starts:
            lm0 = LoadModel(lm.length, lm.n_point, lm.n_dist)
            self._seg_starts[key] = self.segmenter()(lm0, self.n_starts)
        return [_pad_axial(t, lm) for t in self._seg_starts[key]]

    def starts(self, prob: _Problem, warm, scaled: bool = True
               ) -> tuple[list, list, NDArray | None]:
        """Starts (θ list), their labels and the warm base moment (``scaled``: include
        the segmentation start with the forces scaled up)."""
        if warm is not None:
            th0, m0 = warm
            if th0.shape != (prob.n,):
                raise ValueError(f"initial must have shape ({prob.n},) for loads="
                                 f"{prob.lm.spec!r} (names {prob.lm.names}); got {th0.shape}")
            if not np.all(np.isfinite(th0)):
                raise ValueError("initial must be finite")
            th0 = np.clip(th0, *prob.lm.bounds())
            return [th0], ["warm"], m0
        lm = prob.lm
        starts, labels = [], []
        for k, t in enumerate(self.segmentation(lm)):
            starts.append(t)
            labels.append(f"segmentation:{k}")
            if k == 0 and scaled:
                for e in _extra_starts(lm, t):
                    starts.append(e)
                    labels.append("segmentation:scaled")
                if lm.n_point and lm.n_dist:
                    starts.append(_swap_roles(lm, t))
                    labels.append("segmentation:swapped")
        for t, lab in self.greedy_starts(lm):
            starts.append(t)
            labels.append(lab)
        return starts, labels, None

    def sub_fit(self, spec: str) -> tuple[_Problem, _Fit]:
        if spec not in self.fitted:
            prob = self.problem(spec)
            fit = self.finish(prob, self.race(prob, *self.starts(prob, None), RACE_ITERATIONS))
            self.fitted[spec] = (prob, fit)
        return self.fitted[spec]

    def greedy_starts(self, lm: LoadModel) -> list[tuple[NDArray[np.float64], str]]:
        """Starts from the model-based fit with one load fewer plus the segmentation of
        its residual (the kinks of a load added to a deformed rod are where the load is,
        which the segmentation of the raw profile may miss at large deflection)."""
        if lm.n_loads < 2:
            return []
        out = []
        data = self.data
        m = data.n_valid
        for kind in ("point", "dist"):
            if (lm.n_point if kind == "point" else lm.n_dist) == 0:
                continue
            sub = LoadModel(lm.length, lm.n_point - (kind == "point"),
                            lm.n_dist - (kind == "dist"), lm.axial)
            prob_s, fit_s = self.sub_fit(sub.spec)
            if not np.all(np.isfinite(fit_s.r[:m])):
                continue
            res = np.full(2 * data.stations.size, np.nan)
            res[data.rows] = -data.unwhiten(fit_s.r[:m])
            new = _pad_axial(self.segmenter().one_more(res.reshape(-1, 2), kind),
                             LoadModel(lm.length, int(kind == "point"), int(kind == "dist"),
                                       lm.axial))
            th_s = prob_s.theta(fit_s.phi)
            cut = sub.point_width * sub.n_point
            if kind == "point":
                t = np.concatenate([th_s[:cut], new, th_s[cut:]])
            else:
                t = np.concatenate([th_s, new])
            out.append((t, f"greedy:{sub.spec}+{kind}"))
        return out

    def race(self, prob: _Problem, starts: list, labels: list, m0, iters: int,
             tol: float | None = None) -> _Fit:
        """Run every start for up to ``iters`` iterations; the lowest-cost one."""
        tol = self.tol if tol is None else tol
        if prob.n == 0:
            return _none_fit(prob)
        phis = prob.project(np.asarray([prob.phi(t) for t in starts]))
        if self.solver == "scipy":
            fits = [_scipy_fit(prob, p, m0 if k == 0 else None, lab, max_iter=self.max_iter,
                               tol=self.tol) for k, (p, lab) in enumerate(zip(phis, labels))]
        else:
            # a warm base moment belongs to a single warm start; otherwise _lm starts the
            # rod solves from the measured base moment
            mom = None if m0 is None or len(starts) > 1 else np.asarray(m0).reshape(1, 3)
            fits = _lm(prob, phis, mom, labels, max_iter=min(iters, self.max_iter), tol=tol,
                       race_tie=RACE_TIE)
        return min(fits, key=lambda f: (f.cost if np.isfinite(f.cost) else np.inf))

    def screen(self, prob: _Problem, tol: float | None = None) -> _Fit:
        """A quick fit of a hypothesis from its greedy starts only (the fits with one
        load fewer plus the segmentation of their residual; for a single load the best
        segmentation start), a few iterations: enough to show that a load more than the
        data need does not pay for its Occam factor."""
        greedy = self.greedy_starts(prob.lm)
        if not greedy:
            greedy = [(self.segmentation(prob.lm)[0], "segmentation:0")]
        fit = self.race(prob, [t for t, _ in greedy], [lab for _, lab in greedy], None,
                        SCREEN_ITERATIONS[0], tol=tol)
        return self.finish(prob, fit, tol=tol, max_iter=SCREEN_ITERATIONS[1])

    def finish(self, prob: _Problem, fit: _Fit, tol: float | None = None,
               max_iter: int | None = None) -> _Fit:
        """Continue the best start to convergence (or max_iter in total)."""
        tol = self.tol if tol is None else tol
        left = (self.max_iter if max_iter is None else max_iter) - fit.nit
        done = fit.converged and fit.decrement < tol
        if done or left <= 0 or self.solver == "scipy" or not np.isfinite(fit.cost):
            return fit
        m0 = fit.base_moment[None, :] if np.all(np.isfinite(fit.base_moment)) else None
        f = _lm(prob, fit.phi[None, :], m0, [fit.start], max_iter=left, tol=tol,
                lam0=fit.lam)[0]
        f.nit += fit.nit
        f.nfev += fit.nfev
        return f

    def explore(self, prob: _Problem, fit: _Fit, force_scale: float
                ) -> tuple[_Fit, list[tuple[_Fit, float]]]:
        """Look for other optima of point loads closer than two grating spacings.

        Within one interval between gratings two point loads act on the curvature
        only through their total force and first moment: the data cannot tell them
        apart, but a local optimum elsewhere can look sharp. Each close pair is
        restarted with both loads inside the interval of their centroid (with the
        total force split evenly, and as fitted); optima fitting about as well (½χ²
        within 5) are returned with their log evidence, together with the best fit
        found (which may replace ``fit``). Optima found by :meth:`escape` are included.
        """
        lm = prob.lm
        known = [(f, _log_evidence(prob, f, force_scale)[0]) for f in fit.alternatives]
        if lm.n_point < 2 or not np.isfinite(fit.cost) or self.solver == "scipy":
            return fit, known
        valid = np.isfinite(self.data.curvature).any(axis=1)
        st = self.data.stations[valid]
        if st.size < 2:
            return fit, known
        spacing = float(np.median(np.diff(st)))
        th = prob.theta(fit.phi)
        pw = lm.point_width
        loc = th[[pw * i for i in range(lm.n_point)]]
        starts = []
        for i in range(lm.n_point):
            for j in range(i + 1, lm.n_point):
                if abs(loc[i] - loc[j]) >= 2.0 * spacing:
                    continue
                c = 0.5 * (loc[i] + loc[j])
                k = int(np.searchsorted(st, c))
                lo = st[k - 1] if k > 0 else 0.0
                hi = st[k] if k < st.size else lm.length
                fi = slice(pw * i + 1, pw * i + pw)
                fj = slice(pw * j + 1, pw * j + pw)
                half = 0.5 * (th[fi] + th[fj])
                for u, v, split in ((0.3, 0.7, True), (0.15, 0.85, True), (0.3, 0.7, False)):
                    t = th.copy()
                    t[pw * i], t[pw * j] = lo + u * (hi - lo), lo + v * (hi - lo)
                    if split:
                        t[fi], t[fj] = half, half
                    starts.append(t)
        if not starts:
            return fit, known
        phis = prob.project(np.asarray([prob.phi(t) for t in starts]))
        alts = _lm(prob, phis, None, ["ambiguity"] * len(starts), max_iter=self.max_iter,
                   tol=self.tol, anchor=fit if fit.converged else None)
        alts = [a for a in alts if np.isfinite(a.cost) and a.cost < fit.cost + 5.0]
        if not alts:
            return fit, known
        allf = [fit] + alts
        best = min(allf, key=lambda f: f.cost)
        base_th, base_cov, _ = _covariance(prob, best, force_scale)
        sd = np.sqrt(np.maximum(np.diag(base_cov), 1e-300))
        others = []
        for f in allf:
            if f is best:
                continue
            th_f = _covariance(prob, f, force_scale)[0]
            if np.max(np.abs(th_f - base_th) / sd) > 1.0:
                others.append((f, _log_evidence(prob, f, force_scale)[0]))
        return best, others + known

    def escape(self, prob: _Problem, fit: _Fit, max_iter: int | None = None,
               tol: float | None = None) -> _Fit:
        """Restart distributed loads that collapsed to (nearly) zero width.

        At w → 0 a distributed load acts like a point load and the cost is stationary
        in w (the curvature changes like w²), so a descent method that got there stays
        there even when a wider load fits better. Loads narrower than a grating spacing
        are restarted wider (1.5 grating spacings) in place, and in the place of each
        point load (roles exchanged); the best result is kept.
        """
        lm = prob.lm
        if lm.n_dist == 0 or not np.isfinite(fit.cost) or self.solver == "scipy":
            return fit
        valid = np.isfinite(self.data.curvature).any(axis=1)
        st = self.data.stations[valid]
        spacing = float(np.median(np.diff(st))) if st.size > 1 else lm.length / 10
        th = prob.theta(fit.phi)
        pw = lm.point_width
        base = pw * lm.n_point
        L = lm.length
        starts = []
        for j in range(lm.n_dist):
            k = base + 4 * j
            c, w, Q = th[k], th[k + 1], th[k + 2:k + 4]
            if w >= spacing:
                continue
            w2 = min(1.5 * spacing, L)
            t = th.copy()
            t[k], t[k + 1] = np.clip(c, w2 / 2, L - w2 / 2), w2
            starts.append(t)
            for i in range(lm.n_point):
                s, f = th[pw * i], th[pw * i + 1:pw * i + 3]
                t = th.copy()
                t[pw * i], t[pw * i + 1:pw * i + 3] = c, Q
                t[k], t[k + 1], t[k + 2:k + 4] = np.clip(s, w2 / 2, L - w2 / 2), w2, f
                starts.append(t)
        if not starts:
            return fit
        phis = prob.project(np.asarray([prob.phi(t) for t in starts]))
        alts = _lm(prob, phis, None, ["escape"] * len(starts),
                   max_iter=self.max_iter if max_iter is None else max_iter,
                   tol=self.tol if tol is None else tol, anchor=fit if fit.converged else None)
        alts = [f for f in alts if np.isfinite(f.cost)]
        best = min([fit] + alts, key=lambda f: f.cost)
        if best is not fit:
            best.nfev += fit.nfev
            best.nit += fit.nit
        # optima that fit about as well but differ: the data do not decide between them
        th_b, cov_b, _ = _covariance(prob, best, self.force_scale)
        sd = np.sqrt(np.maximum(np.diag(cov_b), 1e-300))
        kept: list[_Fit] = []
        kept_th: list[NDArray[np.float64]] = []
        for f in [fit] + alts:
            if f is best or f.cost > best.cost + 2.0:
                continue
            th_f = _covariance(prob, f, self.force_scale)[0]
            if np.max(np.abs(th_f - th_b) / sd) > 1.0 and all(
                    np.max(np.abs(th_f - t) / sd) > 1.0 for t in kept_th):
                kept.append(f)
                kept_th.append(th_f)
        best.alternatives = kept
        return best

    def fit(self, prob: _Problem, warm, warm_check: float | None) -> tuple[_Fit, bool]:
        """Best fit of one hypothesis; returns (fit, whether a cold refit happened)."""
        if warm is not None:
            fit = self.finish(prob, self.race(prob, *self.starts(prob, warm), RACE_ITERATIONS))
            if warm_check is None or _fit_ok(prob, fit, warm_check):
                return fit, False
        cold = self.finish(prob, self.race(prob, *self.starts(prob, None), RACE_ITERATIONS))
        cold = self.escape(prob, cold)
        if warm is None:
            return cold, False
        return (cold if cold.cost < fit.cost else fit), True


def _screen_eligible(runner: "_Runner", prob: _Problem, fitted) -> bool:
    """Screen a hypothesis (quick fit first, :meth:`_Runner.screen`)? When a fitted
    hypothesis with fewer loads already explains the data (χ² p-value ≥
    SCREEN_P_VALUE)."""
    if runner.solver != "lm" or prob.lm.n_loads < 1:
        return False
    return any(e[1].lm.n_loads < prob.lm.n_loads and _fit_ok(e[1], e[2], SCREEN_P_VALUE)
               for e in fitted)


def _pad_axial(theta: NDArray[np.float64], lm: LoadModel) -> NDArray[np.float64]:
    if not lm.axial or theta.size == lm.n_params:
        return theta
    out = []
    for i in range(lm.n_point):
        out += list(theta[3 * i:3 * i + 3]) + [0.0]
    out += list(theta[3 * lm.n_point:])
    return np.asarray(out)


def _fit_ok(prob: _Problem, fit: _Fit, p_min: float) -> bool:
    """Is the fit statistically acceptable (χ² p-value ≥ p_min) and converged?"""
    if not np.isfinite(fit.cost):
        return False
    m = prob.data.n_valid
    chi2 = float(fit.r[:m] @ fit.r[:m])
    dof = max(m - prob.n, 1)
    return bool(chdtrc(dof, chi2) >= p_min)


# ============================================================================ public API
def _check_prior(prior, n: int):
    if prior is None:
        return None
    try:
        mu, P = prior
    except (TypeError, ValueError):
        raise ValueError("prior must be a pair (mean (n,), covariance (n, n))") from None
    mu = np.asarray(mu, dtype=float)
    P = np.asarray(P, dtype=float)
    if mu.shape != (n,) or P.shape != (n, n):
        raise ValueError(f"prior mean must be ({n},) and covariance ({n}, {n}); got "
                         f"{mu.shape}, {P.shape}")
    if not (np.all(np.isfinite(mu)) and np.all(np.isfinite(P))):
        raise ValueError("prior must be finite")
    if not np.allclose(P, P.T, rtol=1e-9, atol=0.0) or np.any(np.linalg.eigvalsh(P) <= 0):
        raise ValueError("prior covariance must be symmetric positive definite")
    return mu, P


def estimate_snapshot(rod: Rod, stations: ArrayLike, curvature: ArrayLike,
                      noise_std: float | ArrayLike | None = 0.02, loads: str = "auto", *,
                      noise_cov: ArrayLike | None = None,
                      prior: tuple[ArrayLike, ArrayLike] | None = None,
                      initial: ArrayLike | Estimate | None = None,
                      k_max: int = 2, kinds: tuple[str, ...] = ("point", "dist"),
                      hypotheses: Sequence[str] | None = None,
                      criterion: str = "evidence", axial: bool = False,
                      n_starts: int = 2, solver: str = "lm", max_iter: int = 60,
                      tol: float = 1e-6, warm_check: float | None = 1e-6,
                      force_scale: float = FORCE_SCALE,
                      options: SolverOptions = SolverOptions(),
                      time: float | None = None) -> Estimate:
    """Estimate the loads on the rod from one measured curvature profile.

    Parameters
    ----------
    rod : Rod
    stations : (M,) array_like
        Grating arc lengths, m.
    curvature : (M, 2) or (M, 3) array_like
        Measured (u1, u2[, u3]) at the stations, 1/m, body frame; u3 is ignored.
        NaN marks a missing value: those rows are left out (see ``diagnostics``).
    noise_std : float or array_like broadcastable to (M, 2)
        Standard deviation of each curvature component, 1/m (independent noise).
    loads : str
        A fixed hypothesis ("point:1", "point:2", "dist:2", "point:1+dist:1", ...) or
        "auto": compare ``hypotheses`` (default: every combination of 0..``k_max``
        loads of ``kinds``) and return the most probable one.
    noise_cov : (M, 2, 2) array_like, optional
        Per-station covariance of (u1, u2), (1/m)²; replaces ``noise_std`` (e.g. the
        covariance propagated from wavelengths, see
        :func:`estimate_snapshot_wavelengths`).
    prior : (mean (n,), cov (n, n)), optional
        Gaussian prior on θ for a fixed hypothesis: the estimate is then the MAP.
    initial : (n,) array_like or Estimate, optional
        Warm start, e.g. the previous frame's estimate. With an Estimate its base
        moment warm-starts the rod solve too, and for "auto" every hypothesis it
        carries (``diagnostics["hypotheses"]``) warm-starts the same hypothesis.
        Hypotheses without a warm start are started cold (segmentation).
    k_max : int
        Largest number of loads tried by "auto".
    kinds : tuple of {"point", "dist"}
        Load kinds tried by "auto".
    hypotheses : sequence of str, optional
        Explicit list of hypotheses for "auto" (overrides ``k_max`` and ``kinds``).
    criterion : {"evidence", "bic"}
        How "auto" weighs hypotheses: Laplace evidence (prior in the module docstring,
        hypotheses equally probable) or BIC (posterior ∝ exp(−BIC/2)).
    axial : bool
        Also estimate the axial force component of point loads (only resolved through
        large deflection).
    n_starts : int
        Distinct segmentation starts per hypothesis when started cold (plus the scaled,
        exchanged-role and greedy starts of the module docstring).
    solver : {"lm", "scipy"}
        Own batched projected Levenberg–Marquardt (default, fastest) or
        ``scipy.optimize.least_squares(method="trf")`` with the exact Jacobian.
    max_iter : int
        Iterations (rod solves) per start.
    tol : float
        Convergence: the remaining Gauss–Newton improvement of ½χ² is below ``tol``
        (1e-6: the parameters are within ~0.0014 standard deviations of the optimum).
        For ``tol`` ≥ 1e-7 a last Gauss–Newton step predicted to gain less than 1e-3
        is applied without another rod solve (its error is second order).
    warm_check : float or None
        After a warm start, refit from cold starts if the fit's χ² p-value is below
        this (the frame no longer fits the warm-started solution). None disables.
    force_scale : float
        Prior standard deviation of each force component (point force, or resultant of
        a distributed load) in the evidence, N.
    options : SolverOptions
        Rod discretisation.
    time : float, optional
        Time stamp stored in the estimate, s.

    Returns
    -------
    Estimate
        ``mean``, ``cov``, ``names``, ``loads``, ``magnitudes``, ``magnitude_std`` and
        ``diagnostics`` with: "spec", "cost" (½ whitened χ², incl. prior), "chi2",
        "dof", "p_value", "nfev", "nit", "converged", "n_valid" (valid measurement
        rows), "missing_stations", "residuals" ((M, 2) measured − fitted, NaN where
        missing), "whitened_residuals", "rcond" (reciprocal condition of the scaled
        information; tiny → some directions are not resolved and have very large
        variance), "base_moment", "start", "log_evidence", "bic", "refit"; for "auto"
        also "hypotheses" (tuple of :class:`Hypothesis`, in the order compared),
        "probabilities" ({spec: probability}) and "criterion".

    Raises
    ------
    ValueError
        Bad shapes or values; every station missing; a fixed hypothesis with more
        parameters than valid measurements.
    """
    if criterion not in ("evidence", "bic"):
        raise ValueError(f"criterion must be 'evidence' or 'bic', got {criterion!r}")
    if solver not in ("lm", "scipy"):
        raise ValueError(f"solver must be 'lm' or 'scipy', got {solver!r}")
    if int(n_starts) != n_starts or n_starts < 1:
        raise ValueError(f"n_starts must be a positive integer, got {n_starts}")
    if int(max_iter) != max_iter or max_iter < 1:
        raise ValueError(f"max_iter must be a positive integer, got {max_iter}")
    if not force_scale > 0:
        raise ValueError(f"force_scale must be positive, got {force_scale}")
    st = check_stations(rod, stations)
    data = _prepare(st, curvature, noise_std, noise_cov)
    runner = _Runner(rod, data, axial=axial, options=options, solver=solver,
                     max_iter=int(max_iter), tol=float(tol), n_starts=int(n_starts),
                     force_scale=float(force_scale))
    L = rod.length

    if not isinstance(loads, str):
        raise ValueError(f"loads must be a spec string such as 'point:1' or 'auto', got "
                         f"{loads!r}")
    if loads.strip().lower() != "auto":
        spec = LoadModel.from_spec(loads, L, axial=axial).spec
        lm = LoadModel.from_spec(spec, L, axial=axial)
        if lm.n_params > data.n_valid:
            raise ValueError(f"loads={loads!r} has {lm.n_params} parameters but only "
                             f"{data.n_valid} valid measurements remain")
        prob = runner.problem(spec, _check_prior(prior, lm.n_params))
        fit, refit = runner.fit(prob, _initial_for(initial, spec), warm_check)
        fit, modes = runner.explore(prob, fit, force_scale)
        logz, bic, _ = _log_evidence(prob, fit, force_scale)
        return _estimate(prob, fit, time=time, force_scale=force_scale, modes=modes,
                         extra={"log_evidence": logz, "bic": bic, "refit": refit,
                                "solver": solver})

    # ------------------------------------------------------------------ "auto"
    if prior is not None:
        raise ValueError("prior applies to one hypothesis: pass a fixed loads spec")
    if initial is not None and not isinstance(initial, Estimate):
        raise ValueError("for loads='auto', initial must be an Estimate (a θ vector does "
                         "not say which hypothesis it belongs to)")
    specs = list(hypotheses) if hypotheses is not None else hypothesis_specs(k_max, kinds)
    specs = [LoadModel.from_spec(s, L, axial=axial).spec for s in specs]
    specs = list(dict.fromkeys(specs))
    skipped = [s for s in specs if LoadModel.from_spec(s, L, axial=axial).n_params
               > data.n_valid]
    specs = [s for s in specs if s not in skipped]
    if not specs:
        raise ValueError("no hypothesis has fewer parameters than the valid measurements")

    # hypotheses are compared at a looser tolerance (their log evidence to ~0.01); the
    # chosen one is then refined to ``tol``
    aux_tol = max(float(tol), AUX_TOL)

    def fit_all(use_warm: bool):
        runner.fitted = {}
        entries: dict[str, list] = {}
        best_z = -np.inf
        # fewer loads first: their fits are the bases of the greedy starts and decide
        # whether hypotheses with more loads are screened (stable: ties keep their order)
        for s in sorted(specs, key=lambda x: LoadModel.from_spec(x, L).n_loads):
            prob = runner.problem(s)
            warm = _initial_for(initial, s) if use_warm else None
            fit, screened = None, False
            if not use_warm and _screen_eligible(runner, prob, entries.values()):
                fit = runner.screen(prob, tol=aux_tol)
                z = _log_evidence(prob, fit, force_scale, secant=False)[0]
                screened = z + 10.0 * fit.decrement + 2.0 < best_z - PRUNE_MARGIN
                if not screened:
                    fit = None
            if fit is None:
                starts, labels, m0 = runner.starts(prob, warm, scaled=AUTO_SCALED_START)
                if use_warm:
                    nest = _nested_start(initial.load_model, initial.theta, prob.lm,
                                         None if warm is None else warm[0], runner.spacing())
                    if nest is not None and warm is not None:
                        starts, labels, m0 = starts + [nest], labels + ["warm:nested"], None
                    elif nest is not None:
                        # no own warm start: the chosen hypothesis' loads instead of a cold
                        # start
                        starts, labels, m0 = [nest], ["warm:nested"], None
                        warm = (nest, None)
                iters = RACE_ITERATIONS_WARM if warm is not None else RACE_ITERATIONS
                fit = runner.race(prob, starts, labels, m0, iters, tol=aux_tol)
            z = _log_evidence(prob, fit, force_scale, secant=False)[0]
            best_z = max(best_z, z)
            runner.fitted[s] = (prob, fit)
            entries[s] = [s, prob, fit, warm is not None, z, screened]
        out = []
        for s in specs:
            _, prob, fit, warm, lz, screened = entries[s]
            if not screened and (fit.converged
                                 or lz + 10.0 * fit.decrement + 2.0 >= best_z - PRUNE_MARGIN):
                fit = runner.finish(prob, fit, tol=aux_tol,
                                    max_iter=AUX_MAX_ITER_WARM if warm else AUX_MAX_ITER)
                if not warm:
                    fit = runner.escape(prob, fit, max_iter=AUX_MAX_ITER, tol=aux_tol)
            else:
                fit.pruned = True
            z, bic, chi2 = _log_evidence(prob, fit, force_scale)
            out.append((s, prob, fit, z, bic, chi2, False, warm))
        return out

    def score_of(t):
        return t[3] if criterion == "evidence" else -0.5 * t[4]

    def renest(results, ref):
        """Re-fit the other hypotheses from the loads of ``ref`` (a new leader)."""
        s_ref, prob_ref, fit_ref = ref[0], ref[1], ref[2]
        th_ref = prob_ref.theta(fit_ref.phi)
        out = []
        for t in results:
            s, prob, fit = t[0], t[1], t[2]
            nest = None
            if s != s_ref and prob.n:
                nest = _nested_start(prob_ref.lm, th_ref, prob.lm, prob.theta(fit.phi),
                                     runner.spacing())
            if nest is None:
                out.append(t)
                continue
            f2 = runner.race(prob, [nest], ["warm:renested"], None, RACE_ITERATIONS_WARM,
                             tol=aux_tol)
            f2 = runner.finish(prob, f2, tol=aux_tol, max_iter=AUX_MAX_ITER_WARM)
            if f2.cost < fit.cost:
                z, bic, chi2 = _log_evidence(prob, f2, force_scale)
                t = (s, prob, f2, z, bic, chi2, t[6], t[7])
            out.append(t)
        return out

    results = fit_all(initial is not None)
    refit = False
    if initial is not None and warm_check is not None:
        best = max(results, key=score_of)
        if not _fit_ok(best[1], best[2], warm_check):
            cold = fit_all(False)
            results = [c if c[2].cost < w[2].cost else w for w, c in zip(results, cold)]
            refit = True
    if initial is not None:
        best = max(results, key=score_of)
        if best[0] != initial.load_model.spec:
            # the leading hypothesis changed (a load appeared or went): the others start
            # again from its loads, in this frame
            results = renest(results, best)
    score = np.array([score_of(t) for t in results])
    prob_h = np.exp(score - score.max())
    prob_h /= prob_h.sum()
    k = int(np.argmax(prob_h))
    hyps = []
    for i, ((s, prob, fit, logz, bic, chi2, rf, warm), p) in enumerate(zip(results, prob_h)):
        modes = ()
        if i == k:
            fit0 = fit
            fit = runner.finish(prob, fit)
            fit, modes = runner.explore(prob, fit, force_scale)
            if modes or fit is not fit0:
                logz, bic, _ = _log_evidence(prob, fit, force_scale)
        est = _estimate(prob, fit, time=time, force_scale=force_scale, modes=modes,
                        extra={"log_evidence": logz, "bic": bic, "refit": rf,
                               "solver": solver, "pruned": fit.pruned})
        hyps.append(Hypothesis(s, prob.n, logz, bic, float(p), est))
    chosen = hyps[k].estimate
    diag = dict(chosen.diagnostics)
    diag.update({
        "hypotheses": tuple(hyps),
        "probabilities": {h.spec: h.probability for h in hyps},
        "criterion": criterion,
        "skipped_hypotheses": tuple(skipped),
        "refit": refit or diag.get("refit", False),
        "nfev_total": int(sum(h.estimate.diagnostics["nfev"] for h in hyps)),
    })
    return Estimate(chosen.mean, chosen.cov, chosen.names, chosen.load_model, time=time,
                    diagnostics=diag)


def estimate_snapshot_wavelengths(rod: Rod, fiber: MulticoreFiber, wavelengths: ArrayLike,
                                  reference: ArrayLike | None = None,
                                  noise_pm: float | ArrayLike = 1.0, loads: str = "auto",
                                  **kwargs: Any) -> Estimate:
    """Estimate the loads from one multicore-FBG read-out (wavelength level).

    The wavelengths are converted to curvature per station by
    :meth:`MulticoreFiber.curvature_from_wavelengths` (which rejects the common mode:
    temperature and axial strain); the curvature and its propagated (M, 2, 2)
    covariance go to :func:`estimate_snapshot` as ``curvature`` and ``noise_cov``.
    Stations with fewer than three usable cores are missing (NaN).

    Parameters
    ----------
    rod : Rod
    fiber : MulticoreFiber
        Its stations are the measurement stations.
    wavelengths : (M, C) array_like
        Measured Bragg wavelengths, nm (NaN for a missing core).
    reference : (M, C) array_like, optional
        Zero-strain wavelengths, nm (default the fiber's Bragg wavelengths).
    noise_pm : float or array_like (C,) or (M, C)
        Wavelength noise standard deviation, pm.
    loads : str
        As in :func:`estimate_snapshot`.
    **kwargs
        Passed on to :func:`estimate_snapshot` (not ``noise_std`` / ``noise_cov``).

    Returns
    -------
    Estimate
        As :func:`estimate_snapshot`, with ``diagnostics["common_mode"]`` (M,) and
        ``diagnostics["curvature"]`` (M, 2).
    """
    if "noise_std" in kwargs or "noise_cov" in kwargs:
        raise ValueError("estimate_snapshot_wavelengths takes noise_pm; the curvature "
                         "covariance follows from it")
    meas = fiber.curvature_from_wavelengths(wavelengths, reference=reference,
                                            noise_pm=noise_pm)
    if meas.curvature.shape != (fiber.n_stations, 2):
        raise ValueError(f"wavelengths must have shape ({fiber.n_stations}, "
                         f"{fiber.n_cores}) (one read-out)")
    cov = np.where(meas.valid[:, None, None], meas.covariance, np.eye(2))
    est = estimate_snapshot(rod, fiber.stations, meas.curvature, None, loads,
                            noise_cov=cov, **kwargs)
    diag = dict(est.diagnostics)
    diag["common_mode"] = np.array(meas.common_mode)
    diag["curvature"] = np.array(meas.curvature)
    return Estimate(est.mean, est.cov, est.names, est.load_model, time=est.time,
                    diagnostics=diag)


def crlb(rod: Rod, stations: ArrayLike | None = None, loads: Sequence | None = None,
         noise_std: float | ArrayLike | None = 0.02, *,
         theta: ArrayLike | None = None, load_model: LoadModel | None = None,
         noise_cov: ArrayLike | None = None,
         fiber: MulticoreFiber | None = None, noise_pm: float | ArrayLike = 1.0,
         options: SolverOptions = SolverOptions()) -> NDArray[np.float64]:
    """Cramér–Rao bound on θ: the inverse Fisher information (JᵀR⁻¹J)⁻¹, (n, n).

    The load configuration is given either as ``loads`` (PointLoad / DistributedLoad
    objects; θ and the load model follow, with the axial component included when a
    point load has a non-zero fz) or as ``theta`` with ``load_model``. Rows and columns
    are ordered as ``load_model.names``. Directions the sensor cannot resolve get very
    large variances (see the module docstring).

    Parameters
    ----------
    rod : Rod
    stations : (M,) array_like, optional
        Grating arc lengths, m (not needed with ``fiber``).
    loads : sequence of PointLoad, DistributedLoad, optional
    theta : (n,) array_like, optional
    load_model : LoadModel, optional
    noise_std : float or array_like broadcastable to (M, 2)
        Curvature noise per component, 1/m.
    noise_cov : (M, 2, 2) array_like, optional
        Per-station curvature covariance, (1/m)²; replaces ``noise_std``.
    fiber : MulticoreFiber, optional
        Use its stations and the curvature covariance propagated from ``noise_pm``
        (:meth:`MulticoreFiber.curvature_noise_covariance`).
    noise_pm : float or array_like
        Wavelength noise std, pm (with ``fiber``).
    options : SolverOptions

    Returns
    -------
    (n, n) array
    """
    L = rod.length
    if (loads is None) == (theta is None):
        raise ValueError("give either loads (load objects) or theta with load_model")
    if loads is not None:
        loads = list(loads)
        for ld in loads:
            if not isinstance(ld, (PointLoad, DistributedLoad)):
                raise ValueError(f"loads must be PointLoad or DistributedLoad, got {ld!r}")
        if load_model is None:
            pts = [ld for ld in loads if isinstance(ld, PointLoad)]
            axial = any(ld.force[2] != 0 for ld in pts)
            load_model = LoadModel(L, len(pts), len(loads) - len(pts), axial=axial)
        th = load_model.theta(loads)
    else:
        if load_model is None:
            raise ValueError("theta needs its load_model")
        th = np.asarray(theta, dtype=float)
        if th.shape != (load_model.n_params,):
            raise ValueError(f"theta must have shape ({load_model.n_params},) for "
                             f"{load_model.names}; got {th.shape}")
    if fiber is not None:
        st = np.asarray(fiber.stations, dtype=float)
        if stations is not None and not np.allclose(np.asarray(stations, float), st):
            raise ValueError("stations differ from fiber.stations")
        noise_cov = fiber.curvature_noise_covariance(noise_pm)
    else:
        if stations is None:
            raise ValueError("give stations or a fiber")
        st = np.asarray(stations, dtype=float)
    st = check_stations(rod, st)
    M = st.size
    cov = _station_cov(M, noise_std, noise_cov, np.zeros(2 * M, bool))
    Rinv = np.zeros((2 * M, 2 * M))
    for j in range(M):
        Rinv[2 * j:2 * j + 2, 2 * j:2 * j + 2] = np.linalg.inv(cov[j])
    mm = MeasurementModel(rod, st, load_model, options=options)
    _, H = mm.h_and_jacobian(th)
    return _robust_inverse(H.T @ Rinv @ H)[0]


def estimate_frame(model: MeasurementModel, z: ArrayLike,
                   loads: str | LoadModel | None = None, **kwargs: Any) -> Estimate:
    """Snapshot estimate from one model-space frame, with the model's own noise R.

    The entry point for code that holds a :class:`MeasurementModel` (the trackers'
    initialisation and re-acquisition); :func:`estimate_snapshot` is the same for a
    :class:`~fbgfilter.Sensor` and a frame in the sensor's units.

    Parameters
    ----------
    model : MeasurementModel
        With ``noise_cov`` set (curvature level: 2×2 blocks per station are used;
        wavelength level: the diagonal, per station and core).
    z : (m,) array_like
        One 1-D frame in the model's layout (see :mod:`fbgfilter.model`), NaN allowed.
    loads : str or LoadModel, optional
        Hypothesis ("auto", "point:1", ...); default the model's load model.
    **kwargs
        Passed to the snapshot estimator (``initial``, ``warm_check``, ``k_max``, ...).

    Returns
    -------
    Estimate
        θ of the loads only: a wavelength-level model's "dT" is not part of it.
    """
    if model.noise_cov is None:
        raise ValueError("estimate_frame needs a model with noise_cov (the sensor's noise "
                         "is unknown)")
    zz = np.asarray(z, dtype=float)
    if zz.shape != (model.n_meas,):
        raise ValueError(f"z must have shape ({model.n_meas},), got {zz.shape}")
    if loads is None:
        loads = model.load_model
    if isinstance(loads, LoadModel):
        kwargs.setdefault("axial", loads.axial)
        loads = loads.spec
    kwargs.setdefault("options", model.options)
    R = model.noise_cov
    M = model.n_stations
    if model.level == "curvature":
        cov = np.stack([R[2 * j:2 * j + 2, 2 * j:2 * j + 2] for j in range(M)])
        return estimate_snapshot(model.rod, model.stations, zz.reshape(M, 2), None, loads,
                                 noise_cov=cov, **kwargs)
    fib = model.fiber
    noise_pm = np.sqrt(np.diag(R)).reshape(M, fib.n_cores) * 1e3
    return estimate_snapshot_wavelengths(model.rod, fib, zz.reshape(M, fib.n_cores),
                                         noise_pm=noise_pm, loads=loads, **kwargs)
