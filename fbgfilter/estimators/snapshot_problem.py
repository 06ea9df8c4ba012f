"""The snapshot problem of one frame in internal variables φ: whitened data, bounds,
evaluation.

One frame's valid curvature rows and their whitening W (W R Wᵀ = I, R the per-station
2×2 covariance) are held by :class:`FrameData`; :class:`Problem` is the whitened residual
r(φ) = W (h(θ(φ)) − y) [; U (θ(φ) − μ)] of one load hypothesis, with its box bounds.

Internally a distributed load is optimised in its edges and resultant
(a, b, fx, fy) = (c − w/2, c + w/2, fx, fy) with 0 ≤ a < b ≤ L, b − a ≥ L·1e-3 (a
load may end exactly at the base or the tip); θ, covariance and names are reported in
(c, w, fx, fy). Loads of one kind are reported sorted by location.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import chdtrc

from ..loads import MIN_WIDTH_FRACTION, LoadModel
from ..model import MeasurementModel
from ..rod import ConvergenceError
from .segmentation import unloaded_curvature

#: prior standard deviation of each force component in the evidence, N
FORCE_SCALE = 2.0
#: bound on each force component (and distributed-load resultant) in units of EI/L²
FORCE_BOUND = 100.0


# ============================================================================ data
@dataclass(frozen=True, eq=False)
class FrameData:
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
    """One frame's curvature (M, 2) (u1, u2), 1/m, checked; NaN marks a missing value."""
    u = np.array(curvature, dtype=float)
    if u.shape != (M, 2):
        raise ValueError(f"curvature must have shape ({M}, 2): (u1, u2) in 1/m at the "
                         f"{M} stations; got shape {u.shape}")
    if np.any(np.isinf(u)):
        raise ValueError("curvature must not contain inf (use NaN for a missing station)")
    return u


def _station_cov(cov: ArrayLike, missing_rows: NDArray[np.bool_]) -> NDArray[np.float64]:
    """The per-station curvature covariance (M, 2, 2), (1/m)², checked at the valid
    rows (``missing_rows``: (2M,) station-major); entries of missing rows are replaced
    by those of the identity."""
    c = np.array(cov, dtype=float)
    M = missing_rows.size // 2
    if c.shape != (M, 2, 2):
        raise ValueError(f"the curvature covariance must have shape ({M}, 2, 2) "
                         f"(per-station covariance of (u1, u2), (1/m)²); got {c.shape}")
    used = ~missing_rows.reshape(M, 2)
    pair = used[:, :, None] & used[:, None, :]
    # (kept lean: it runs for every frame)
    if pair.all():
        finite = np.isfinite(c).all()
    else:
        finite = np.isfinite(c[pair]).all()
        c = np.where(pair, c, np.eye(2))
    if not finite:
        raise ValueError("the curvature covariance must be finite at the valid stations")
    c00, c01, c10, c11 = c[:, 0, 0], c[:, 0, 1], c[:, 1, 0], c[:, 1, 1]
    asym = np.abs(c01 - c10)
    # symmetric to 1e-9 relative (numpy.allclose(c, cᵀ, rtol=1e-9, atol=0))
    if (asym > 1e-9 * np.abs(c10)).any() or (asym > 1e-9 * np.abs(c01)).any():
        raise ValueError("the curvature covariance must be symmetric")
    if (c00 <= 0).any() or (c11 <= 0).any() or (c00 * c11 - c01 ** 2 <= 0).any():
        raise ValueError("the curvature covariance must be positive definite at every "
                         "valid station")
    return c


def prepare_frame(stations: NDArray[np.float64], curvature: ArrayLike, cov: ArrayLike
                  ) -> FrameData:
    """One frame's data: curvature (M, 2) with NaN at missing values and its per-station
    covariance (M, 2, 2). A diagonal covariance (independent components, e.g. a
    curvature sensor's ``noise_std``) is whitened element by element."""
    M = stations.size
    u = _as_curvature(curvature, M)
    bad = ~np.isfinite(u)
    cov = _station_cov(cov, bad.reshape(-1))
    rows = np.flatnonzero(~bad.reshape(-1))
    if rows.size == 0:
        raise ValueError("curvature has no finite value: every station is missing")
    missing = tuple(int(j) for j in np.flatnonzero(bad.any(axis=1)))
    if np.all(cov[:, 0, 1] == 0.0) and np.all(cov[:, 1, 0] == 0.0):
        var = np.stack([cov[:, 0, 0], cov[:, 1, 1]], axis=1).reshape(-1)[rows]
        return FrameData(stations, np.where(bad, np.nan, u), cov, rows, u.reshape(-1)[rows],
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
    return FrameData(stations, np.where(bad, np.nan, u), cov, rows, u.reshape(-1)[rows], W,
                     None, logdet, missing)


# ============================================================================ problem
class Problem:
    """Whitened residual r(φ) = W (h(θ(φ)) − y) [; U (θ(φ) − μ)] of one hypothesis.

    φ is θ with each distributed load's (c, w) replaced by its edges
    (a, b) = (c − w/2, c + w/2), so that box bounds keep the load on the rod; the
    resultant (fx, fy) of θ stays finite as a load narrows towards a point load, which
    keeps the problem well conditioned.
    """

    def __init__(self, model: MeasurementModel, data: FrameData,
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
        # the optimiser's own bounds, deliberately not LoadModel.bounds(): they depend on
        # the data (s_vis: where the first valid grating is) and are in φ (edges), and
        # the forces are bounded where the rod model stops making sense
        lo = np.full(n, -np.inf)
        hi = np.full(n, np.inf)
        # a load proximal of every valid grating bends nothing that is measured: such
        # loads are excluded (a quarter grating spacing beyond the first one), so that an
        # unneeded extra load cannot hide there at no cost in the evidence
        self.s_vis = _visible_from(data.stations, data.curvature, L)
        for b in lm.point_blocks:
            lo[b.location], hi[b.location] = self.s_vis, L
        #: φ indices (a, b) of each distributed load's edges: θ's (c, w) slots
        self.edge_idx = [(b.location, b.width) for b in lm.dist_blocks]
        for ka, kb in self.edge_idx:
            lo[ka], hi[ka] = 0.0, L - wmin
            lo[kb], hi[kb] = max(wmin, self.s_vis), L
        # forces (and resultants) beyond FL²/EI = FORCE_BOUND are outside any sensible
        # use of the rod model (and make the rod solve slow): bounded
        _, frc, fpl = location_and_force_index(lm)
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
        for ka, kb in self.edge_idx:
            c, w = p[..., ka].copy(), p[..., kb].copy()
            p[..., ka], p[..., kb] = c - 0.5 * w, c + 0.5 * w
        return p

    def theta(self, phi: NDArray[np.float64]) -> NDArray[np.float64]:
        t = np.array(phi, dtype=float)
        L = self.lm.length
        for ka, kb in self.edge_idx:
            a, b = t[..., ka].copy(), t[..., kb].copy()
            c, w = 0.5 * (a + b), b - a
            # keep c ± w/2 inside [0, L] in floating point (LoadModel's clip would
            # otherwise zero the derivative at a load ending exactly at the base or tip)
            for _ in range(4):
                out = (c + 0.5 * w > L) | (c - 0.5 * w < 0.0)
                if not np.any(out):
                    break
                w = np.where(out, np.nextafter(w, 0.0), w)
            t[..., ka], t[..., kb] = c, w
        return t

    def dtheta(self, phi: NDArray[np.float64]) -> NDArray[np.float64]:
        """dθ/dφ, (..., n, n)."""
        D = np.broadcast_to(self._eye, phi.shape + (self.n,)).copy()
        for kc, kw in self.edge_idx:
            D[..., kc, kc] = D[..., kc, kw] = 0.5
            D[..., kw, kc], D[..., kw, kw] = -1.0, 1.0
        return D

    def project(self, phi: NDArray[np.float64]) -> NDArray[np.float64]:
        """Clip to the box and keep every distributed load at least wmin wide."""
        p = np.clip(phi, self.lo, self.hi)
        for ka, kb in self.edge_idx:
            a, b = p[..., ka], p[..., kb]
            narrow = (b - a) < self.wmin
            if np.any(narrow):
                mid = np.clip(0.5 * (a + b), 0.5 * self.wmin, self.lm.length - 0.5 * self.wmin)
                p[..., ka] = np.where(narrow, mid - 0.5 * self.wmin, a)
                p[..., kb] = np.where(narrow, mid + 0.5 * self.wmin, b)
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
        if self.edge_idx:
            D = self.dtheta(phi)
            Hv = Hv @ D
        J = data.whiten_jacobian(Hv)
        if self.prior is not None:
            mu, U = self.prior
            UD = U @ (D if self.edge_idx else self._eye)
            r = np.concatenate([r, (th - mu) @ U.T], axis=1)
            J = np.concatenate([J, np.broadcast_to(UD, (J.shape[0],) + UD.shape[-2:])],
                               axis=1)
        if not np.isfinite(r).all():
            r = np.where(np.isfinite(r), r, np.inf)
        return r, J, mom



@dataclass
class Fit:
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
    #: other optima that fit about as well (found by ``Runner.escape``)
    alternatives: list = field(default_factory=list)



def _visible_from(stations: NDArray[np.float64], curvature: NDArray[np.float64],
                  length: float) -> float:
    """Smallest load location that bends a measured station: the first valid station
    plus a quarter of the median grating spacing (0 when no spacing is known)."""
    valid = np.isfinite(curvature).any(axis=1)
    st = stations[valid]
    if st.size < 2:
        return 0.0
    return float(min(st[0] + 0.25 * np.median(np.diff(st)), 0.5 * length))



@functools.lru_cache(maxsize=64)
def location_and_force_index(lm: LoadModel
                             ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """Indices in φ of: locations (s, a, b), point forces (fx, fy[, fz]), and the
    distributed-load resultants (fx, fy) (read-only; cached, it is asked every
    iteration)."""
    loc, frc, fpl = [], [], []
    for b in lm.point_blocks:
        loc.append(b.location)
        frc += list(b.forces)
    for b in lm.dist_blocks:
        loc += [b.location, b.width]
        fpl += list(b.force)
    out = tuple(np.asarray(x, int) for x in (loc, frc, fpl))
    for x in out:
        x.setflags(write=False)
    return out



def weak_prior_information(prob: Problem, force_scale: float) -> NDArray[np.float64]:
    """Diagonal information (n,) of the weakly-informative prior in φ: 12/L² for
    locations and edges, 1/force_scale² for forces and resultants."""
    loc, frc, fpl = location_and_force_index(prob.lm)
    hp = np.zeros(prob.n)
    hp[loc] = 12.0 / prob.lm.length ** 2
    hp[frc] = 1.0 / force_scale ** 2
    hp[fpl] = 1.0 / force_scale ** 2
    return hp



def fit_acceptable(prob: Problem, fit: Fit, p_min: float) -> bool:
    """Is the fit statistically acceptable (χ² p-value ≥ p_min) and converged?"""
    if not np.isfinite(fit.cost):
        return False
    m = prob.data.n_valid
    chi2 = float(fit.r[:m] @ fit.r[:m])
    dof = max(m - prob.n, 1)
    return bool(chdtrc(dof, chi2) >= p_min)
