"""Curvature segmentation: loads from the piecewise-polynomial shape of one curvature profile.

In the small-deflection (Euler–Bernoulli) limit the bending curvature of a clamped rod
under transverse dead loads is, with the conventions of ``docs/conventions.md``,

    EI u2(s) =  Σ_i fx_i (s_i − s)₊  +  Σ_j qx_j [ (b_j − s)₊² − (a_j − s)₊² ] / 2
    EI u1(s) = −Σ_i fy_i (s_i − s)₊  −  Σ_j qy_j [ (b_j − s)₊² − (a_j − s)₊² ] / 2

for point forces (fx_i, fy_i) at s_i and uniform loads (qx_j, qy_j) on [a_j, b_j]
(x₊ = max(x, 0)). The profile is therefore

* zero beyond the most distal load,
* linear between loads, with a kink at each point load whose slope jump is the force
  over EI (d u2/ds jumps by fx_i / EI at s_i),
* quadratic (with a continuous slope) over each distributed load; proximal to it the
  distributed load acts like its resultant q·(b − a) at its centre.

:func:`segment_curvature` fits this piecewise-polynomial model: for each hypothesis on
the loads (e.g. "point:2") it chooses the breakpoints by an exhaustive search over a
grid (variable projection: the forces enter linearly and are eliminated by weighted
least squares for each candidate), refines them continuously, and selects the number
and kind of loads by BIC. The two curvature components share the breakpoints.

The result is exact in the small-deflection limit; at large deflection the forces are
biased (the lever arms shorten) and the result is the initial guess of the model-based
estimate in :mod:`fbgfilter.estimators.snapshot`. For that use, :class:`SegmentationStarts`
also offers a large-deflection variant: the rod shape is reconstructed from the measured
curvature (:func:`reconstruct_shape`) and each candidate load's basis is its moment
about the stations of that deformed rod (equal to the basis above for small loads).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from ..loads import LoadModel, LoadParams
from ..model import MeasurementModel
from ..rod import DistributedLoad, PointLoad, Rod, SolverOptions, check_stations
from ..sensor import Sensor, sensor_first
from ._frames import curvature_frame

__all__ = [
    "Segmentation",
    "SegmentFit",
    "segment_curvature",
    "small_deflection_curvature",
    "hypothesis_specs",
    "unloaded_curvature",
    "reconstruct_shape",
    "SegmentationStarts",
]

#: default spacing of the candidate point-load locations, fraction of L (2 mm on 0.2 m)
POINT_STEP_FRACTION = 1.0 / 100.0
#: default spacing of the candidate distributed-load edges, fraction of L (5 mm on 0.2 m)
DIST_STEP_FRACTION = 1.0 / 40.0


# ----------------------------------------------------------------------------- basis
def point_basis(stations: ArrayLike, location: ArrayLike, bending_stiffness: float
                ) -> NDArray[np.float64]:
    """Small-deflection curvature per unit force of a point load, (..., M) m/(N·m²)·N.

    ``(location − s)₊ / EI`` at the stations s: u2 per unit fx and −u1 per unit fy.
    """
    s = np.asarray(stations, dtype=float)
    t = np.asarray(location, dtype=float)[..., None]
    return np.maximum(t - s, 0.0) / bending_stiffness


def dist_basis(stations: ArrayLike, start: ArrayLike, end: ArrayLike,
               bending_stiffness: float) -> NDArray[np.float64]:
    """Small-deflection curvature per unit force-per-length of a uniform load on
    [start, end], (..., M): ``((end − s)₊² − (start − s)₊²) / (2 EI)``."""
    s = np.asarray(stations, dtype=float)
    a = np.asarray(start, dtype=float)[..., None]
    b = np.asarray(end, dtype=float)[..., None]
    return (np.maximum(b - s, 0.0) ** 2 - np.maximum(a - s, 0.0) ** 2) / (
        2.0 * bending_stiffness)


def small_deflection_curvature(rod: Rod, loads, stations: ArrayLike) -> NDArray[np.float64]:
    """Linear (Euler–Bernoulli) bending curvature of transverse dead loads, (M, 2) 1/m.

    Parameters
    ----------
    rod : Rod
        Only ``EI`` is used (straight, weightless rod).
    loads : sequence of PointLoad, DistributedLoad
        Their axial (z) components do not bend the straight rod and are ignored.
    stations : (M,) array_like, m
    """
    s = check_stations(rod, stations)
    ei = rod.EI
    out = np.zeros((s.size, 2))
    for ld in loads:
        if isinstance(ld, PointLoad):
            b = point_basis(s, ld.s, ei)
            f = ld.force
        elif isinstance(ld, DistributedLoad):
            b = dist_basis(s, ld.start, ld.end, ei)
            f = ld.force_per_length
        else:
            raise ValueError(f"loads must be PointLoad or DistributedLoad, got {ld!r}")
        out[:, 0] -= f[1] * b
        out[:, 1] += f[0] * b
    return out


# ----------------------------------------------------------------------------- results
@dataclass(frozen=True, eq=False)
class SegmentFit:
    """The segmentation fit of one load hypothesis.

    Attributes
    ----------
    spec : str
        Load hypothesis, e.g. "point:1+dist:1".
    load_model : LoadModel
    theta : (n,) parameters in the order of ``load_model.names``
    chi2 : float
        Weighted residual sum of squares Σ (r/σ)² over the valid rows.
    bic : float
        ``chi2 + n · ln(n_valid)``.
    fitted : (M, 2)
        The fitted curvature (u1, u2) at every station, 1/m.
    """

    spec: str
    load_model: LoadModel
    theta: NDArray[np.float64]
    chi2: float
    bic: float
    fitted: NDArray[np.float64]

    @property
    def loads(self) -> list:
        """The loads as PointLoad / DistributedLoad objects."""
        return self.load_model.loads(self.theta)

    @property
    def breakpoints(self) -> NDArray[np.float64]:
        """Sorted breakpoints of the piecewise polynomial (point-load locations and
        distributed-load edges), m."""
        return np.sort(_phi_of_theta(self.load_model, self.theta))


@dataclass(frozen=True, eq=False)
class Segmentation:
    """Result of :func:`segment_curvature`.

    Attributes
    ----------
    best : SegmentFit
        The selected hypothesis (lowest BIC).
    fits : tuple of SegmentFit
        Every hypothesis compared, in the order they were tried.
    n_valid : int
        Number of valid (finite) measurement rows used.
    """

    best: SegmentFit
    fits: tuple[SegmentFit, ...]
    n_valid: int

    @property
    def spec(self) -> str:
        return self.best.spec

    @property
    def theta(self) -> NDArray[np.float64]:
        return self.best.theta

    @property
    def loads(self) -> list:
        return self.best.loads

    @property
    def breakpoints(self) -> NDArray[np.float64]:
        return self.best.breakpoints


def hypothesis_specs(k_max: int, kinds: tuple[str, ...] = ("point", "dist")) -> list[str]:
    """All load hypotheses with 0..k_max loads of the given kinds, simplest first.

    ``hypothesis_specs(2)`` -> ["none", "point:1", "dist:1", "point:2",
    "point:1+dist:1", "dist:2"].
    """
    if int(k_max) != k_max or k_max < 0:
        raise ValueError(f"k_max must be a non-negative integer, got {k_max}")
    kinds = tuple(kinds)
    for k in kinds:
        if k not in ("point", "dist"):
            raise ValueError(f"kinds must be 'point' and/or 'dist', got {k!r}")
    out = []
    for total in range(int(k_max) + 1):
        for n_dist in range(total + 1):
            n_point = total - n_dist
            if (n_point and "point" not in kinds) or (n_dist and "dist" not in kinds):
                continue
            out.append(LoadModel(1.0, n_point, n_dist).spec)
    return out


# ----------------------------------------------------------------------------- data
@dataclass(frozen=True, eq=False)
class _Data:
    """Curvature profile in the form of the linear problem.

    y[:, 0] = u2 (driven by fx, qx), y[:, 1] = −u1 (driven by fy, qy); w the inverse
    variances of these columns (0 at missing rows).
    """

    stations: NDArray[np.float64]
    y: NDArray[np.float64]
    w: NDArray[np.float64]
    length: float
    ei: float
    n_valid: int
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def yy(self) -> NDArray[np.float64]:
        return np.sum(self.w * self.y ** 2, axis=0)


def _make_data(rod: Rod, stations: NDArray[np.float64], curvature: NDArray[np.float64],
               variance: NDArray[np.float64]) -> _Data:
    """curvature (M, 2) (u1, u2) with NaN at missing rows; variance (M, 2) (1/m)²."""
    ok = np.isfinite(curvature)
    w = np.where(ok, 1.0 / np.where(ok, variance, 1.0), 0.0)
    u = np.where(ok, curvature, 0.0)
    y = np.column_stack([u[:, 1], -u[:, 0]])
    w = np.column_stack([w[:, 1], w[:, 0]])
    return _Data(stations, y, w, rod.length, rod.EI, int(ok.sum()))


# ----------------------------------------------------------------------------- linear fit
def _design(data: _Data, kinds: tuple[str, ...], phi: NDArray[np.float64]
            ) -> NDArray[np.float64]:
    """Design matrix (K, M) for nonlinear parameters phi (t per point; a, b per dist)."""
    rows = []
    i = 0
    for k in kinds:
        if k == "point":
            rows.append(point_basis(data.stations, phi[i], data.ei))
            i += 1
        else:
            rows.append(dist_basis(data.stations, phi[i], phi[i + 1], data.ei))
            i += 2
    return np.asarray(rows).reshape(len(kinds), data.stations.size)


def _linear_solve(data: _Data, A: NDArray[np.float64]
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Weighted least-squares amplitudes (K, 2) and whitened residuals (M, 2)."""
    K = A.shape[0]
    coef = np.zeros((K, 2))
    for c in range(2):
        sw = np.sqrt(data.w[:, c])
        Aw = (A * sw).T
        if K:
            # a tiny ridge keeps coincident / empty basis functions finite
            G = Aw.T @ Aw
            G[np.diag_indices(K)] += 1e-12 * max(np.trace(G), 1e-300) / K + 1e-300
            coef[:, c] = np.linalg.solve(G, Aw.T @ (sw * data.y[:, c]))
    fit = A.T @ coef
    res = np.sqrt(data.w) * (data.y - fit)
    return coef, res


def _theta(kinds: tuple[str, ...], phi: NDArray[np.float64], coef: NDArray[np.float64],
           lm: LoadModel) -> NDArray[np.float64]:
    """θ of the load model (point loads first) from phi and the amplitudes."""
    points, dists = [], []
    i = 0
    for k, (cx, cy) in zip(kinds, coef):
        if k == "point":
            points.append(LoadParams("point", phi[i], np.array([cx, cy])))
            i += 1
        else:
            a, b = sorted((phi[i], phi[i + 1]))
            sgn = 1.0 if phi[i + 1] >= phi[i] else -1.0
            # the amplitudes are forces per length; θ holds the resultant
            dists.append(LoadParams("dist", 0.5 * (a + b),
                                    np.array([sgn * cx * (b - a), sgn * cy * (b - a)]),
                                    width=b - a))
            i += 2
    points.sort(key=lambda p: p.location)
    dists.sort(key=lambda p: p.location)
    return lm.join(points + dists)


def _kinds(lm: LoadModel) -> tuple[str, ...]:
    return ("point",) * lm.n_point + ("dist",) * lm.n_dist


def _phi_of_theta(lm: LoadModel, theta: NDArray[np.float64]) -> NDArray[np.float64]:
    """The breakpoints of θ: point-load locations, then each distributed load's edges."""
    phi = [theta[b.location] for b in lm.point_blocks]
    for b in lm.dist_blocks:
        c, w = theta[b.location], theta[b.width]
        phi += [c - 0.5 * w, c + 0.5 * w]
    return np.asarray(phi, dtype=float)


# ----------------------------------------------------------------------------- grid search
@lru_cache(maxsize=8)
def _interval_pairs(n_edges: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Edge indices of all intervals (i < j) of a grid with n_edges edges."""
    i, j = np.triu_indices(n_edges, k=1)
    return i, j


@lru_cache(maxsize=8)
def _disjoint_interval_pairs(n_edges: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Pairs (p, q) of interval indices (of :func:`_interval_pairs`) with interval p
    entirely proximal of interval q (end_p <= start_q)."""
    a, b = _interval_pairs(n_edges)
    p, q = np.nonzero(b[:, None] <= a[None, :])
    return p, q


def _make_data_like(data: _Data, curvature: NDArray[np.float64]) -> _Data:
    """data with its curvature replaced (same weights); curvature (M, 2) (u1, u2)."""
    u = np.where(np.isfinite(curvature), curvature, 0.0)
    return _Data(data.stations, np.column_stack([u[:, 1], -u[:, 0]]), data.w, data.length,
                 data.ei, data.n_valid)


class _Candidates:
    """All candidate basis functions on the grid with their Gram matrices."""

    def __init__(self, data: _Data, point_step: float, dist_step: float):
        L = data.length
        n_pt = max(int(np.ceil(L / point_step)), 2)
        self.t = np.linspace(L / n_pt, L, n_pt)             # point locations (0 excluded)
        n_e = max(int(np.ceil(L / dist_step)), 2) + 1
        self.n_edges = n_e
        self.edges = np.linspace(0.0, L, n_e)
        ia, ib = _interval_pairs(n_e)
        self.a, self.b = self.edges[ia], self.edges[ib]
        Bp = point_basis(data.stations, self.t, data.ei)                # (Np, M)
        Bd = dist_basis(data.stations, self.a, self.b, data.ei)         # (Nd, M)
        self.n_point = Bp.shape[0]
        B = np.vstack([Bp, Bd])
        # per component Gram matrix and projections
        self.G = np.stack([(B * data.w[:, c]) @ B.T for c in range(2)])   # (2, N, N)
        self.g = (data.w * data.y).T @ B.T                                 # (2, N)
        self.yy = data.yy                                                  # (2,)
        d = (B ** 2) @ data.w                                              # (N, 2)
        d = d.T
        self.d = d
        self.usable = np.all(d > 1e-12 * max(float(d.max()), 1e-300), axis=0)

    def phi(self, idx: int) -> list[float]:
        if idx < self.n_point:
            return [self.t[idx]]
        k = idx - self.n_point
        return [self.a[k], self.b[k]]

    def single(self, kind: str) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        idx = (np.arange(self.n_point) if kind == "point"
               else self.n_point + np.arange(self.a.size))
        idx = idx[self.usable[idx]]
        red = np.sum(self.g[:, idx] ** 2 / self.d[:, idx], axis=0)
        return idx[:, None], red

    def pairs(self, k1: str, k2: str) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        npt = self.n_point
        if k1 == k2 == "point":
            i, j = np.triu_indices(npt, k=1)
        elif k1 == k2 == "dist":
            i, j = _disjoint_interval_pairs(self.n_edges)
            i, j = i + npt, j + npt
        else:
            i, j = np.meshgrid(np.arange(npt), npt + np.arange(self.a.size), indexing="ij")
            i, j = i.ravel(), j.ravel()
        keep = self.usable[i] & self.usable[j]
        i, j = i[keep], j[keep]
        g = self.g
        gii, gjj = self.d[:, i], self.d[:, j]
        gij = self.G[:, i, j]
        det = gii * gjj - gij ** 2
        good = np.all(det > 1e-9 * gii * gjj, axis=0)
        det = np.where(det > 0, det, 1.0)
        gi, gj = g[:, i], g[:, j]
        red = np.sum((gjj * gi ** 2 - 2.0 * gij * gi * gj + gii * gj ** 2) / det, axis=0)
        red = np.where(good, red, -np.inf)
        return np.column_stack([i, j]), red


def _distinct_best(combos: NDArray[np.int64], red: NDArray[np.float64], cand: _Candidates,
                   n_best: int, min_sep: float) -> list[NDArray[np.float64]]:
    """The phi vectors of up to n_best best combinations, mutually separated by more
    than min_sep (max-norm of their sorted breakpoints)."""
    return [phi for _, phi in _distinct_best_combos(combos, red, cand, n_best, min_sep)]


def _distinct_best_combos(combos: NDArray[np.int64], red: NDArray[np.float64], cand,
                          n_best: int, min_sep: float
                          ) -> list[tuple[NDArray[np.int64], NDArray[np.float64]]]:
    """As :func:`_distinct_best`, with each configuration's row of ``combos``."""
    if red.size == 0:
        return []
    top = min(red.size, max(64, 16 * n_best))
    order = np.argpartition(-red, top - 1)[:top]
    order = order[np.argsort(-red[order])]
    chosen: list[tuple[NDArray[np.int64], NDArray[np.float64]]] = []
    keys: list[NDArray[np.float64]] = []
    for o in order:
        if not np.isfinite(red[o]):
            break
        phi = np.asarray([v for idx in combos[o] for v in cand.phi(int(idx))])
        key = np.sort(phi)
        if all(np.max(np.abs(key - k)) > min_sep for k in keys):
            chosen.append((combos[o], phi))
            keys.append(key)
            if len(chosen) >= n_best:
                break
    return chosen


def _grid_starts(data: _Data, cand: _Candidates, lm: LoadModel, n_best: int,
                 base: list[NDArray[np.float64]] | None = None
                 ) -> list[tuple[tuple[str, ...], NDArray[np.float64]]]:
    """Best grid configurations (kinds, phi) of a hypothesis.

    Exhaustive over the grid for up to two loads; beyond, greedy: the best
    configurations of ``base`` (one load fewer) extended by every candidate.
    """
    kinds = _kinds(lm)
    K = len(kinds)
    min_sep = 1.5 * max(cand.t[0], cand.edges[1])
    if K == 1:
        combos, red = cand.single(kinds[0])
    elif K == 2:
        combos, red = cand.pairs(kinds[0], kinds[1])
    else:
        raise ValueError("use _greedy_starts for more than two loads")
    return [(kinds, phi) for phi in _distinct_best(combos, red, cand, n_best, min_sep)]


def _extend(data: _Data, cand: _Candidates, kinds: tuple[str, ...], phi: NDArray[np.float64],
            new_kind: str, n_best: int) -> list[tuple[tuple[str, ...], NDArray[np.float64]]]:
    """Greedy step: add one load of new_kind to (kinds, phi) at every grid candidate."""
    idx = (np.arange(cand.n_point) if new_kind == "point"
           else cand.n_point + np.arange(cand.a.size))
    idx = idx[cand.usable[idx]]
    A0 = _design(data, kinds, phi)
    Bc = np.vstack([point_basis(data.stations, cand.t, data.ei),
                    dist_basis(data.stations, cand.a, cand.b, data.ei)])[idx]
    red = np.zeros(idx.size)
    K = A0.shape[0] + 1
    for c in range(2):
        w = data.w[:, c]
        y = data.y[:, c]
        A = np.concatenate([np.broadcast_to(A0, (idx.size,) + A0.shape), Bc[:, None, :]],
                           axis=1)                                  # (N, K, M)
        G = np.einsum("nkm,m,nlm->nkl", A, w, A)
        G[:, np.arange(K), np.arange(K)] *= 1.0 + 1e-12
        g = np.einsum("nkm,m->nk", A, w * y)
        try:
            coef = np.linalg.solve(G, g[..., None])[..., 0]
        except np.linalg.LinAlgError:
            coef = np.einsum("nkl,nl->nk", np.linalg.pinv(G), g)
        red += np.einsum("nk,nk->n", g, coef)
    new_kinds = kinds + (new_kind,)
    out = []
    for o in np.argsort(-red)[:max(1, n_best)]:
        out.append((new_kinds, np.concatenate([phi, cand.phi(int(idx[o]))])))
    return out


def _refine(data: _Data, kinds: tuple[str, ...], phi: NDArray[np.float64]
            ) -> NDArray[np.float64]:
    """Continuous refinement of the breakpoints by variable projection."""
    if len(phi) == 0:
        return phi
    L = data.length

    def fun(p):
        A = _design(data, kinds, p)
        return _linear_solve(data, A)[1].ravel()

    sol = least_squares(fun, np.clip(phi, 0.0, L), bounds=(0.0, L), method="trf",
                        x_scale=L * 0.01, xtol=1e-12, ftol=1e-12, gtol=1e-12,
                        max_nfev=200 * (len(phi) + 1))
    return sol.x


def _fit_of(data: _Data, lm: LoadModel, kinds: tuple[str, ...], phi: NDArray[np.float64],
            curv_shape: int) -> SegmentFit:
    A = _design(data, kinds, phi)
    coef, res = _linear_solve(data, A)
    theta = _theta(kinds, phi, coef, lm)
    chi2 = float(np.sum(res ** 2))
    fit = A.T @ coef
    fitted = np.column_stack([-fit[:, 1], fit[:, 0]])
    bic = chi2 + lm.n_params * np.log(max(data.n_valid, 1))
    return SegmentFit(lm.spec, lm, theta, chi2, float(bic), fitted)


def _fit_hypothesis(data: _Data, cand: _Candidates, lm: LoadModel, n_best: int,
                    refine: bool, memo: dict) -> list[SegmentFit]:
    """Best fits (up to n_best distinct starts) of one hypothesis, best first."""
    if lm.spec in memo:
        return memo[lm.spec]
    M = data.stations.size
    if lm.n_loads == 0:
        fits = [_fit_of(data, lm, (), np.zeros(0), M)]
    elif lm.n_loads <= 2:
        starts = _grid_starts(data, cand, lm, n_best)
        fits = []
        for kinds, phi in starts:
            if refine:
                phi = _refine(data, kinds, phi)
            fits.append(_fit_of(data, lm, kinds, phi, M))
    else:
        # greedy: extend the best fits with one load fewer
        starts = []
        for kind, (dp, dd) in (("point", (1, 0)), ("dist", (0, 1))):
            if (lm.n_point if kind == "point" else lm.n_dist) == 0:
                continue
            sub = LoadModel(lm.length, lm.n_point - dp, lm.n_dist - dd, lm.axial)
            for f in _fit_hypothesis(data, cand, sub, n_best, refine, memo):
                phi0 = _phi_of_theta(sub, f.theta)
                starts += _extend(data, cand, _kinds(sub), phi0, kind, n_best)
        fits = []
        for kinds, phi in starts:
            if refine:
                phi = _refine(data, kinds, phi)
            fits.append(_fit_of(data, lm, kinds, phi, M))
    fits.sort(key=lambda f: f.chi2)
    memo[lm.spec] = fits[:max(1, n_best)]
    return memo[lm.spec]


# ----------------------------------------------------------------------------- public
def unloaded_curvature(rod: Rod, stations: NDArray[np.float64],
                       options: SolverOptions = SolverOptions()) -> NDArray[np.float64]:
    """Curvature (u1, u2) of the unloaded rod (precurvature, self-weight), (M, 2) 1/m."""
    if np.any(np.asarray(rod.precurvature) != 0) or np.any(rod.weight_per_length != 0):
        # a zero tip force is the unloaded case (an empty load list is not accepted by
        # every version of the rod solver; see /work/notes/snapshot_bugs.md)
        mm = MeasurementModel(rod, stations, LoadModel(rod.length, 1, 0), options=options)
        return mm.h(np.array([rod.length, 0.0, 0.0])).reshape(-1, 2)
    return np.zeros((stations.size, 2))


@sensor_first("segment_curvature", "fg.segment_curvature(sensor, curvature)")
def segment_curvature(sensor: Sensor, z: ArrayLike, loads: str = "auto", *, k_max: int = 2,
                      kinds: tuple[str, ...] = ("point", "dist"),
                      point_step: float | None = None, dist_step: float | None = None,
                      refine: bool = True, n_starts: int = 2) -> Segmentation:
    """Loads from one curvature profile by piecewise-polynomial segmentation.

    Parameters
    ----------
    sensor : Sensor
        Its rod gives L and EI (the curvature of the unloaded rod — precurvature,
        self-weight — is subtracted first); its noise (must be known) weighs the
        curvature components, as independent (a wavelength-level sensor's per-station
        covariance enters by its diagonal).
    z : (M, 2) or (M, C) array_like
        One frame in the sensor's units: measured (u1, u2) at the stations, 1/m ((M, 3)
        with u3 accepted, u3 ignored), or Bragg wavelengths in nm, converted to
        curvature by :meth:`Sensor.curvature_from_wavelengths`. NaN marks a missing
        value; those rows are left out.
    loads : str
        A hypothesis such as "point:2" or "point:1+dist:1", or "auto": every
        hypothesis with 0..k_max loads of ``kinds``, selected by BIC.
    k_max : int
        Largest number of loads for "auto".
    kinds : tuple of {"point", "dist"}
        Load kinds allowed in "auto".
    point_step, dist_step : float, optional
        Grid spacing of candidate point-load locations and distributed-load edges, m
        (defaults L/100 and L/40). Up to two loads the search is exhaustive over the
        grid; with more, greedy (one load added at a time).
    refine : bool
        Refine the grid breakpoints continuously (variable projection,
        ``scipy.optimize.least_squares``).
    n_starts : int
        Number of distinct grid configurations refined per hypothesis.

    Returns
    -------
    Segmentation
        ``best`` (lowest BIC) and every hypothesis' fit; θ in the order of
        :class:`fbgfilter.LoadModel` (point loads first, sorted by location).

    Raises
    ------
    TypeError
        ``sensor`` is not a Sensor (the old form ``segment_curvature(rod, stations,
        curvature, noise_std, ...)``).
    ValueError
        Unknown noise, bad shapes or values, no finite measurement, or a fixed
        hypothesis with more parameters than valid measurements.
    """
    rod, st = sensor.rod, sensor.stations
    u, cov, _ = curvature_frame(sensor, z, "segment_curvature")
    var = np.stack([cov[:, 0, 0], cov[:, 1, 1]], axis=1)
    u = u - unloaded_curvature(rod, st, sensor.options)
    data = _make_data(rod, st, u, var)
    if data.n_valid == 0:
        raise ValueError("curvature has no finite value (all stations missing)")
    L = rod.length
    cand = _Candidates(data, point_step or POINT_STEP_FRACTION * L,
                       dist_step or DIST_STEP_FRACTION * L)
    if loads == "auto":
        specs = [s for s in hypothesis_specs(k_max, kinds)
                 if LoadModel.from_spec(s, L).n_params <= data.n_valid]
    else:
        specs = [LoadModel.from_spec(loads, L).spec]
        if LoadModel.from_spec(loads, L).n_params > data.n_valid:
            raise ValueError(f"loads={loads!r} has more parameters than the "
                             f"{data.n_valid} valid measurements")
    memo: dict = {}
    fits = []
    for spec in specs:
        lm = LoadModel.from_spec(spec, L)
        fits.append(_fit_hypothesis(data, cand, lm, n_starts, refine, memo)[0])
    best = min(fits, key=lambda f: f.bic)
    return Segmentation(best, tuple(fits), data.n_valid)


# ----------------------------------------------------------------------------- large deflection
@dataclass(frozen=True, eq=False)
class _Shape:
    """Rod shape reconstructed from the measured curvature on a fine grid."""

    s: NDArray[np.float64]       # (G,) arc length grid on [0, L]
    R: NDArray[np.float64]       # (G, 3, 3) rotations (columns d1, d2, d3)
    p: NDArray[np.float64]       # (G, 3) positions
    P: NDArray[np.float64]       # (G, 3) ∫_0^s p dt

    def at(self, t: NDArray[np.float64], field: NDArray[np.float64]) -> NDArray[np.float64]:
        """Linear interpolation of a (G, 3) field at arc lengths t (...,) -> (..., 3)."""
        return np.stack([np.interp(t, self.s, field[:, k]) for k in range(3)], axis=-1)


def reconstruct_shape(stations: NDArray[np.float64], curvature: NDArray[np.float64],
                      length: float, n_grid: int = 101) -> _Shape:
    """Integrate R' = R û, p' = d3 (conventions of docs/conventions.md) with the bending
    curvature interpolated linearly between the valid stations (extrapolated linearly to
    the base and the tip) and no twist. curvature (M, 2) with NaN rows ignored."""
    s = np.linspace(0.0, length, n_grid)
    u = np.zeros((n_grid, 3))
    for k in range(2):
        ok = np.isfinite(curvature[:, k])
        st, uk = stations[ok], curvature[ok, k]
        if st.size == 0:
            continue
        if st.size == 1:
            u[:, k] = uk[0]
            continue
        lin = np.interp(s, st, uk)
        lo = s < st[0]
        hi = s > st[-1]
        lin[lo] = uk[0] + (s[lo] - st[0]) * (uk[1] - uk[0]) / (st[1] - st[0])
        lin[hi] = uk[-1] + (s[hi] - st[-1]) * (uk[-1] - uk[-2]) / (st[-1] - st[-2])
        u[:, k] = lin
    ds = np.diff(s)
    # body-frame rotation vector of each step and its exponential (Rodrigues), batched;
    # only the product of the rotations is sequential
    w = 0.5 * (u[:-1] + u[1:]) * ds[:, None]                          # (G-1, 3)
    th = np.linalg.norm(w, axis=1)
    K = np.zeros((n_grid - 1, 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = w[:, 2], -w[:, 1], w[:, 0]
    small = th < 1e-12
    ts = np.where(small, 1.0, th)
    ca = np.where(small, 1.0, np.sin(ts) / ts)
    cb = np.where(small, 0.0, (1.0 - np.cos(ts)) / ts ** 2)
    E = np.eye(3) + ca[:, None, None] * K + cb[:, None, None] * (K @ K)
    R = np.empty((n_grid, 3, 3))
    R[0] = np.eye(3)
    for i in range(n_grid - 1):
        R[i + 1] = R[i] @ E[i]
    # midpoint tangent (first order): the third column of R_i (I + K_i / 2)
    d3 = R[:-1, :, 2] + 0.5 * np.einsum("gij,gj->gi", R[:-1], K[:, :, 2])
    d3 /= np.linalg.norm(d3, axis=1)[:, None]
    p = np.zeros((n_grid, 3))
    p[1:] = np.cumsum(ds[:, None] * d3, axis=0)
    P = np.concatenate([np.zeros((1, 3)),
                        np.cumsum(0.5 * (p[1:] + p[:-1]) * ds[:, None], axis=0)])
    return _Shape(s, R, p, P)


class _ShapeBasis:
    """Curvature per unit world force of loads on the reconstructed (deformed) rod.

    The internal moment at a station s_j of the loads beyond it is
    Σ (p(t) − p(s_j)) × F + ∫ (p(t) − p(s_j)) × q dt (dead loads), and EI u = Rᵀ m:
    linear in the forces for given locations. In the small-deflection limit this is
    the basis of :func:`point_basis` / :func:`dist_basis`.
    """

    def __init__(self, data: _Data, shape: _Shape):
        self.data = data
        self.shape = shape
        st = data.stations
        self.ps = shape.at(st, shape.p)                                  # (M, 3)
        self.Ps = shape.at(st, shape.P)
        Rs = np.stack([np.stack([np.interp(st, shape.s, shape.R[:, a, b]) for b in range(3)],
                                axis=-1) for a in range(3)], axis=-2)   # (M, 3, 3)
        self.Rs = Rs
        ex, ey = np.eye(3)[0], np.eye(3)[1]
        self.e = (ex, ey)

    def _moments(self, arm: NDArray[np.float64]) -> NDArray[np.float64]:
        """(..., M, 3) world moment arms -> (..., 2M, 2) curvature rows per unit (fx, fy):
        row 2j + l is (u_l at station j), column k the world force direction."""
        out = []
        for e in self.e:
            m = np.cross(arm, e)                                         # (..., M, 3)
            body = np.einsum("mij,...mi->...mj", self.Rs, m)[..., :2]   # (..., M, 2)
            out.append(body.reshape(body.shape[:-2] + (-1,)))
        return np.stack(out, axis=-1) / self.data.ei

    def point(self, t: NDArray[np.float64]) -> NDArray[np.float64]:
        """(N,) locations -> (N, 2M, 2)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        pt = self.shape.at(t, self.shape.p)                               # (N, 3)
        arm = pt[:, None, :] - self.ps[None, :, :]                        # (N, M, 3)
        arm = arm * (t[:, None] > self.data.stations[None, :])[..., None]
        return self._moments(arm)

    def dist(self, a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
        """(N,) intervals -> (N, 2M, 2) per unit force per length."""
        a = np.atleast_1d(np.asarray(a, dtype=float))
        b = np.atleast_1d(np.asarray(b, dtype=float))
        st = self.data.stations
        lo = np.maximum(a[:, None], st[None, :])                          # (N, M)
        hi = b[:, None] + 0.0 * st[None, :]
        active = (hi > lo)[..., None]
        # ∫ p over [max(a, s_j), b]: P interpolated at a and b only (P(s_j) is known)
        Plo = np.where((a[:, None] > st[None, :])[..., None],
                       self.shape.at(a, self.shape.P)[:, None, :], self.Ps[None, :, :])
        Phi = self.shape.at(b, self.shape.P)[:, None, :]
        arm = (Phi - Plo) - (hi - lo)[..., None] * self.ps[None, :, :]
        return self._moments(np.where(active, arm, 0.0))


def _quad2(a: NDArray[np.float64], b: NDArray[np.float64], d: NDArray[np.float64],
           v: NDArray[np.float64]) -> NDArray[np.float64]:
    """vᵀ [[a, b], [b, d]]⁻¹ v for (P,) entries and (P, 2) vectors."""
    return (d * v[:, 0] ** 2 - 2.0 * b * v[:, 0] * v[:, 1] + a * v[:, 1] ** 2) / (a * d - b * b)


def _coupled_solve(Gb: NDArray[np.float64], gb: NDArray[np.float64]) -> NDArray[np.float64]:
    """Batched least-squares amplitudes of (..., k, k) normal equations (tiny ridge)."""
    k = Gb.shape[-1]
    tr = np.trace(Gb, axis1=-2, axis2=-1)[..., None, None]
    Gr = Gb + (1e-12 * tr / k + 1e-300) * np.eye(k)
    return np.linalg.solve(Gr, gb[..., None])[..., 0]


class _ShapeCandidates:
    """Grid candidates with the deformed-rod basis (coupled x/y columns)."""

    def __init__(self, data: _Data, basis: _ShapeBasis, point_step: float, dist_step: float):
        L = data.length
        n_pt = max(int(np.ceil(L / point_step)), 2)
        self.t = np.linspace(L / n_pt, L, n_pt)
        n_e = max(int(np.ceil(L / dist_step)), 2) + 1
        self.n_edges = n_e
        self.edges = np.linspace(0.0, L, n_e)
        ia, ib = _interval_pairs(n_e)
        self.a, self.b = self.edges[ia], self.edges[ib]
        B = np.concatenate([basis.point(self.t), basis.dist(self.a, self.b)])  # (N, 2M, 2)
        self.n_point = self.t.size
        # rows (u1_0, u2_0, ...) weights: data.w holds (u2, u1) columns
        w = np.column_stack([data.w[:, 1], data.w[:, 0]]).reshape(-1)
        y = np.column_stack([-data.y[:, 1], data.y[:, 0]]).reshape(-1)   # (u1, u2)
        self.w, self.y = w, y
        Bf = B.transpose(0, 2, 1).reshape(-1, B.shape[1])                    # (2N, 2M)
        self.Bf = Bf
        self.G = (Bf * w) @ Bf.T                                             # (2N, 2N)
        self.g = Bf @ (w * y)                                                # (2N,)
        self.yy = float(np.sum(w * y ** 2))
        d = np.diag(self.G).reshape(-1, 2)
        self.usable = np.all(d > 1e-12 * max(float(d.max()), 1e-300), axis=1)

    def phi(self, idx: int) -> list[float]:
        if idx < self.n_point:
            return [self.t[idx]]
        k = idx - self.n_point
        return [self.a[k], self.b[k]]

    def with_data(self, curvature: NDArray[np.float64]) -> "_ShapeCandidates":
        """The same candidates (basis, weights, Gram matrix) for other data (M, 2) (u1, u2)
        with NaN where missing (e.g. the residual of a fit)."""
        new = object.__new__(_ShapeCandidates)
        new.__dict__.update(self.__dict__)
        y = np.where(np.isfinite(curvature), curvature, 0.0).reshape(-1)
        new.y = y
        new.g = self.Bf @ (self.w * y)
        new.yy = float(np.sum(self.w * y ** 2))
        return new

    def _reduction(self, combos: NDArray[np.int64]) -> NDArray[np.float64]:
        """χ² reduction gᵀ G⁻¹ g of each combination (rows of ``combos``, one or two
        loads), with the ridge of :func:`_coupled_solve`: 2×2 blocks in closed form
        (the two-load case by its Schur complement) instead of batched LU."""
        G, g = self.G, self.g
        i = 2 * combos[:, 0]
        gi = np.stack([g[i], g[i + 1]], axis=-1)                         # (P, 2)
        a, b, d = G[i, i], G[i, i + 1], G[i + 1, i + 1]
        k = combos.shape[1]
        if k > 2:
            cols = np.stack([2 * combos, 2 * combos + 1], axis=-1).reshape(combos.shape[0], -1)
            gb = g[cols]
            return np.einsum("pk,pk->p", gb, _coupled_solve(G[cols[:, :, None],
                                                                cols[:, None, :]], gb))
        if k == 1:
            eps = 1e-12 * (a + d) / 2 + 1e-300
            return _quad2(a + eps, b, d + eps, gi)
        j = 2 * combos[:, 1]
        gj = np.stack([g[j], g[j + 1]], axis=-1)
        e, f, h = G[j, j], G[j, j + 1], G[j + 1, j + 1]
        eps = 1e-12 * (a + d + e + h) / 4 + 1e-300
        a, d, e, h = a + eps, d + eps, e + eps, h + eps
        # C = G_ij (2x2), X = G_ii⁻¹ C, x = G_ii⁻¹ g_i
        c11, c12, c21, c22 = G[i, j], G[i, j + 1], G[i + 1, j], G[i + 1, j + 1]
        det = a * d - b * b
        x1 = (d * gi[:, 0] - b * gi[:, 1]) / det
        x2 = (a * gi[:, 1] - b * gi[:, 0]) / det
        X11, X21 = (d * c11 - b * c21) / det, (a * c21 - b * c11) / det
        X12, X22 = (d * c12 - b * c22) / det, (a * c22 - b * c12) / det
        # Schur complement S = G_jj − Cᵀ X and s = g_j − Cᵀ x
        s11 = e - (c11 * X11 + c21 * X21)
        s12 = f - (c11 * X12 + c21 * X22)
        s22 = h - (c12 * X12 + c22 * X22)
        sv = np.stack([gj[:, 0] - (c11 * x1 + c21 * x2),
                       gj[:, 1] - (c12 * x1 + c22 * x2)], axis=-1)
        return gi[:, 0] * x1 + gi[:, 1] * x2 + _quad2(s11, s12, s22, sv)

    def single(self, kind: str):
        idx = (np.arange(self.n_point) if kind == "point"
               else self.n_point + np.arange(self.a.size))
        idx = idx[self.usable[idx]]
        combos = idx[:, None]
        return combos, self._reduction(combos)

    def pairs(self, k1: str, k2: str):
        npt = self.n_point
        if k1 == k2 == "point":
            i, j = np.triu_indices(npt, k=1)
        elif k1 == k2 == "dist":
            i, j = _disjoint_interval_pairs(self.n_edges)
            i, j = i + npt, j + npt
        else:
            i, j = np.meshgrid(np.arange(npt), npt + np.arange(self.a.size), indexing="ij")
            i, j = i.ravel(), j.ravel()
        keep = self.usable[i] & self.usable[j]
        combos = np.column_stack([i[keep], j[keep]])
        return combos, self._reduction(combos)


def _grid_theta(cand: _ShapeCandidates, kinds: tuple[str, ...], combo: NDArray[np.int64],
                phi: NDArray[np.float64], lm: LoadModel) -> NDArray[np.float64]:
    """θ of a grid configuration (``combo``: its candidate indices, ``phi`` their
    locations / edges) with the forces fitted on the deformed-rod basis (from the
    candidates' Gram matrix)."""
    cols = np.stack([2 * combo, 2 * combo + 1], axis=-1).reshape(-1)
    coef = _coupled_solve(cand.G[np.ix_(cols, cols)], cand.g[cols]).reshape(-1, 2)
    return _theta(kinds, phi, coef, lm)


class SegmentationStarts:
    """Initial θ for load models from the grid segmentation of one profile (used by
    the snapshot estimator; the grids and their Gram matrices are built once).

    With ``large_deflection`` the shape of the rod is first reconstructed from the
    measured curvature and the segmentation basis is the moment of each candidate load
    about the stations of that deformed rod (:class:`_ShapeBasis`); it equals the
    small-deflection basis for small loads and stays a good initial guess when the
    lever arms shorten (FL²/EI ≫ 1). Hypotheses with more than two loads use the
    small-deflection greedy search.

    Parameters
    ----------
    rod : Rod
    stations : (M,) m
    curvature : (M, 2)
        (u1, u2) with NaN at missing rows and the unloaded-rod curvature subtracted.
    variance : (M, 2)
        Noise variance of each component, (1/m)².
    point_step, dist_step : float, optional
        Grid spacings, m (defaults L/50 and L/20).
    large_deflection : bool
    """

    def __init__(self, rod: Rod, stations: NDArray[np.float64],
                 curvature: NDArray[np.float64], variance: NDArray[np.float64],
                 point_step: float | None = None, dist_step: float | None = None,
                 large_deflection: bool = True):
        self.data = _make_data(rod, stations, curvature, variance)
        L = rod.length
        # coarser grids than segment_curvature's: the model-based fit refines
        self.steps = (point_step or 2.0 * POINT_STEP_FRACTION * L,
                      dist_step or 2.0 * DIST_STEP_FRACTION * L)
        self.large = large_deflection
        self._cand = None
        self._shape = None
        self._curvature = curvature
        self.memo: dict = {}

    @property
    def cand(self) -> _Candidates:
        if self._cand is None:
            self._cand = _Candidates(self.data, *self.steps)
        return self._cand

    def one_more(self, residual: NDArray[np.float64], kind: str) -> NDArray[np.float64]:
        """θ (without axial component) of the single load of ``kind`` that best explains
        a residual curvature (M, 2) on the rod shape reconstructed from the measured
        profile (greedy starts: the load added to a fit with one load fewer)."""
        lm = LoadModel(self.data.length, int(kind == "point"), int(kind == "dist"))
        if not self.large:
            data = _make_data_like(self.data, residual)
            return _fit_hypothesis(data, _Candidates(data, *self.steps), lm, 1, False,
                                   {})[0].theta
        _, cand = self._shape_parts()
        cand = cand.with_data(residual)
        combos, red = cand.single(kind)
        combo, phi = _distinct_best_combos(combos, red, cand, 1, 0.0)[0]
        return _grid_theta(cand, (kind,), combo, phi, lm)

    def _shape_parts(self):
        if self._shape is None:
            shape = reconstruct_shape(self.data.stations, self._curvature, self.data.length)
            basis = _ShapeBasis(self.data, shape)
            self._shape = (basis, _ShapeCandidates(self.data, basis, *self.steps))
        return self._shape

    def __call__(self, lm: LoadModel, n_starts: int = 2, refine: bool = False
                 ) -> list[NDArray[np.float64]]:
        """Up to n_starts distinct θ (n,) for the load model, best first (axial
        components 0)."""
        if lm.n_loads == 0:
            return [np.zeros(lm.n_params)]
        if self.large and lm.n_loads <= 2:
            _, cand = self._shape_parts()
            kinds = _kinds(lm)
            if len(kinds) == 1:
                combos, red = cand.single(kinds[0])
            else:
                combos, red = cand.pairs(kinds[0], kinds[1])
            min_sep = 1.5 * max(cand.t[0], cand.edges[1])
            best = _distinct_best_combos(combos, red, cand, n_starts, min_sep)
            if best:
                return [_grid_theta(cand, kinds, combo, phi, lm) for combo, phi in best]
        fits = _fit_hypothesis(self.data, self.cand, lm, n_starts, refine, self.memo)
        return [f.theta for f in fits]
