"""The instrument's shape that follows from a load estimate, with its uncertainty.

Given an estimate of the loads (θ and its covariance) on a sensor's rod,
:func:`shape` returns the positions of the centreline at chosen arc lengths with their
3 × 3 covariances, and the tip orientation with its covariance. The map θ → shape is
the static rod solve, nonlinear in large deflection, so the uncertainty is propagated
with **central-difference sigma points** (Stirling interpolation, the divided-difference
filter of Nørgaard et al. 2000) at h = √3 standard deviations: 2n + 1 rod solves in one
compiled batch, exact for a quadratic map and always positive semi-definite, with
second-order terms that a linearisation drops (``method="linear"`` uses the same points
in the limit of a small step: the first-order, delta-method covariance J P Jᵀ).

Over a recording, :func:`shapes` does the same for every frame of an
:class:`~fbgfilter.EstimateSeries` in a few batched solves and returns a
:class:`ShapeSeries`; ``est.shape()`` and ``series.shapes()`` are the same for an
estimate that carries its sensor (the public estimators attach it).

Orientation convention: the tip frame R (columns d1, d2, d3 in world coordinates) is
``R = R̄ · exp([δφ]×)`` with the rotation vector δφ ~ N(0, Σ) expressed in the tip's own
body frame (d1, d2, d3), in rad² — a right (body-frame) perturbation, as in
:mod:`gtsam`'s ``Rot3`` retraction.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from .rod import ConvergenceError, check_stations, solve_batch
from .sensor import Sensor

__all__ = ["Shape", "ShapeSeries", "shape", "shapes", "SIGMA_STEP"]

#: sigma-point step in standard deviations (√3 is optimal for a Gaussian: it matches
#: the fourth moment)
SIGMA_STEP = float(np.sqrt(3.0))
#: step of the first-order ("linear") propagation, in standard deviations (small enough
#: for second-order terms to vanish, large enough for the solver tolerance not to matter)
LINEAR_STEP = 1e-2


@dataclass(frozen=True, eq=False)
class Shape:
    """Centreline positions and tip orientation with covariances.

    Attributes
    ----------
    s : (K,) arc lengths, m
    positions : (K, 3) mean positions, m, world frame (base clamped at the origin, +z
        along the undeformed rod)
    cov : (K, 3, 3) position covariances, m²
    tip_rotation : (3, 3) mean tip frame (at s = L), columns d1, d2, d3 in world
        coordinates
    tip_rotation_cov : (3, 3) covariance of the body-frame rotation vector δφ,
        R = R̄ exp([δφ]×), rad²
    method : {"sigma", "linear"}
    """

    s: NDArray[np.float64]
    positions: NDArray[np.float64]
    cov: NDArray[np.float64]
    tip_rotation: NDArray[np.float64]
    tip_rotation_cov: NDArray[np.float64]
    method: str

    def __post_init__(self) -> None:
        for name in ("s", "positions", "cov", "tip_rotation", "tip_rotation_cov"):
            a = np.array(getattr(self, name), dtype=float)
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def std(self) -> NDArray[np.float64]:
        """(K, 3) standard deviation of each coordinate, m."""
        return np.sqrt(np.maximum(np.diagonal(self.cov, axis1=1, axis2=2), 0.0))

    def mahalanobis2(self, points: ArrayLike) -> NDArray[np.float64]:
        """Squared Mahalanobis distance of points (K, 3) from the mean positions, (K,):
        a point lies inside the 95 % ellipsoid when it is below χ²₃(0.95) = 7.815."""
        d = np.asarray(points, dtype=float) - self.positions
        if d.shape != self.positions.shape:
            raise ValueError(f"points must have shape {self.positions.shape}, got "
                             f"{np.shape(points)}")
        sol = np.linalg.solve(self.cov, d[..., None])[..., 0]
        return np.einsum("ki,ki->k", d, sol)


def _cdkf_moments(y0: NDArray[np.float64], yp: NDArray[np.float64],
                  ym: NDArray[np.float64], h: float, second_order: bool
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Mean (..., d) and covariance (..., d, d) of y(θ) from central-difference points.

    y0 (..., d) at the mean; yp, ym (n, ..., d) at θ ± h·(column i of the covariance's
    square root)."""
    n = yp.shape[0]
    h2 = h * h
    if second_order:
        mean = (h2 - n) / h2 * y0 + (yp + ym).sum(axis=0) / (2.0 * h2)
    else:
        mean = y0
    d1 = (yp - ym) / (2.0 * h)
    cov = np.einsum("n...i,n...j->...ij", d1, d1)
    if second_order:
        d2 = (yp + ym - 2.0 * y0) * np.sqrt(h2 - 1.0) / (2.0 * h2)
        cov = cov + np.einsum("n...i,n...j->...ij", d2, d2)
    return mean, cov


def _sqrt_cov(P: NDArray[np.float64]) -> NDArray[np.float64]:
    """Square roots S (S Sᵀ = P) of covariances (..., n, n) that tolerate a singular P
    (eigen-decomposition)."""
    w, V = np.linalg.eigh(0.5 * (P + np.swapaxes(P, -1, -2)))
    top = np.maximum(w.max(axis=-1, initial=0.0), 0.0)
    if np.any(w.min(axis=-1, initial=0.0) < -1e-9 * top - 1e-300):
        raise ValueError("the estimate's covariance is not positive semi-definite")
    return V * np.sqrt(np.maximum(w, 0.0))[..., None, :]


def _check_method(method: str) -> float:
    """The sigma-point step of a propagation method."""
    if method not in ("sigma", "linear"):
        raise ValueError(f"method must be 'sigma' or 'linear', got {method!r}")
    return SIGMA_STEP if method == "sigma" else LINEAR_STEP


def _arc_lengths(sensor: Sensor, s: ArrayLike | None) -> NDArray[np.float64]:
    """Checked, strictly increasing arc lengths (K,); default the stations and the tip."""
    rod = sensor.rod
    if s is None:
        s = np.unique(np.append(sensor.stations, rod.length))
    st = check_stations(rod, s)
    if np.any(np.diff(st) <= 0):
        raise ValueError("s must be strictly increasing")
    return st


def _owner(estimate: Any) -> tuple[Any, NDArray[np.float64], NDArray[np.float64]]:
    """(load model, θ (..., k), covariance of θ (..., k, k)) of an Estimate or an
    EstimateSeries (nuisance parameters and rates after θ dropped)."""
    lm = getattr(estimate, "load_model", None)
    if lm is None or not hasattr(estimate, "cov"):
        raise TypeError(f"expected a fbgfilter.Estimate or EstimateSeries, got "
                        f"{type(estimate).__name__}")
    k = lm.n_params
    mean = np.asarray(estimate.mean, dtype=float)
    return lm, mean[..., :k], np.asarray(estimate.cov, dtype=float)[..., :k, :k]


def _propagate(sensor: Sensor, lm, theta: NDArray[np.float64], P: NDArray[np.float64],
               st: NDArray[np.float64], method: str
               ) -> tuple[NDArray[np.float64], ...]:
    """Positions (T, K, 3), their covariances (T, K, 3, 3), the mean tip frames
    (T, 3, 3) and their body-frame rotation covariances (T, 3, 3) for T frames of θ
    (T, k) with covariances (T, k, k), in two batched rod solves: the centres, then
    every sigma point started from its centre's base moment."""
    h = _check_method(method)
    second = method == "sigma"
    rod = sensor.rod
    T, k = theta.shape
    K = st.size
    with_tip = st if st[-1] == rod.length else np.append(st, rod.length)
    if not lm.n_loads:  # no loads: the straight rod, certain
        pos = np.zeros((T, K, 3))
        pos[:, :, 2] = st
        eye = np.broadcast_to(np.eye(3), (T, 3, 3)).copy()
        return pos, np.zeros((T, K, 3, 3)), eye, np.zeros((T, 3, 3))
    raw0, _ = lm.raw(theta)
    centre = solve_batch(rod, lm.structure, raw0, with_tip, options=sensor.options,
                         warm=False, _checked=True)
    y0, R0 = centre.positions[:, :K], centre.rotations[:, -1]
    if k == 0:
        return y0, np.zeros((T, K, 3, 3)), R0, np.zeros((T, 3, 3))
    S = _sqrt_cov(P)                                             # (T, k, k)
    steps = h * np.swapaxes(S, -1, -2)                           # rows: columns of S
    pts = np.concatenate([theta[:, None, :] + steps, theta[:, None, :] - steps], axis=1)
    raw, _ = lm.raw(pts.reshape(T * 2 * k, k))
    m0 = np.repeat(centre.base_moment, 2 * k, axis=0)
    sol = solve_batch(rod, lm.structure, raw, with_tip, options=sensor.options,
                      initial_moment=m0, _checked=True)
    pos = sol.positions[:, :K].reshape(T, 2 * k, K, 3).transpose(1, 0, 2, 3)
    mean, cov = _cdkf_moments(y0, pos[:k], pos[k:], h, second)
    # tip orientation in the tangent space at each centre's rotation
    rot = sol.rotations[:, -1].reshape(T, 2 * k, 3, 3)
    rel = np.einsum("tji,tbjk->tbik", R0, rot)
    phi_pts = Rotation.from_matrix(rel.reshape(-1, 3, 3)).as_rotvec()
    phi_pts = phi_pts.reshape(T, 2 * k, 3).transpose(1, 0, 2)
    phi, Sphi = _cdkf_moments(np.zeros((T, 3)), phi_pts[:k], phi_pts[k:], h, second)
    R_mean = np.einsum("tij,tjk->tik", R0, Rotation.from_rotvec(phi).as_matrix())
    return mean, cov, R_mean, Sphi


def shape(sensor: Sensor, estimate: Any, s: ArrayLike | None = None, *,
          method: str = "sigma") -> Shape:
    """Shape of the sensor's rod under the estimated loads, with uncertainty.

    Parameters
    ----------
    sensor : Sensor
        The instrument the estimate belongs to (its rod and solver options).
    estimate : Estimate
        θ and its covariance; nuisance parameters after θ (e.g. "dT") are ignored.
    s : (K,) array_like, optional
        Arc lengths in [0, L], m; default the sensor's stations and the tip L.
    method : {"sigma", "linear"}
        Central-difference sigma points (default; second order, follows the curvature
        of the map in large deflection) or the first-order delta method.

    Returns
    -------
    Shape

    Raises
    ------
    ValueError
        Bad arc lengths, a load model on another rod, a covariance that is not positive
        semi-definite, a non-finite estimate, or an unknown method.
    ConvergenceError
        A rod solve at a sigma point did not converge (the estimate's uncertainty
        reaches loads beyond the model's range, e.g. buckling).
    """
    if not isinstance(sensor, Sensor):
        raise TypeError(f"shape() takes a fbgfilter.Sensor first, got "
                        f"{type(sensor).__name__}")
    _check_method(method)
    lm, theta, P = _owner(estimate)
    lm = sensor.load_model(lm)
    st = _arc_lengths(sensor, s)
    if theta.ndim != 1:
        raise TypeError("shape() takes one Estimate; for an EstimateSeries use shapes()")
    if not (np.isfinite(theta).all() and np.isfinite(P).all()):
        raise ValueError("the estimate's mean or covariance is not finite (a frame that "
                         "could not be estimated has no shape)")
    mean, cov, R, Sphi = _propagate(sensor, lm, theta[None], P[None], st, method)
    return Shape(s=st, positions=mean[0], cov=cov[0], tip_rotation=R[0],
                 tip_rotation_cov=Sphi[0], method=method)


@dataclass(frozen=True, eq=False)
class ShapeSeries:
    """The shape of every frame of an estimate series: :class:`Shape` over time.

    Attributes
    ----------
    times : (T,) s
    s : (K,) arc lengths, m
    positions : (T, K, 3) mean positions, m, world frame
    cov : (T, K, 3, 3) position covariances, m²
    tip_rotation : (T, 3, 3) mean tip frames (columns d1, d2, d3)
    tip_rotation_cov : (T, 3, 3) covariance of the body-frame rotation vector, rad²
        (the convention of :class:`Shape`)
    valid : (T,) bool
        False where the frame has no shape: its estimate is not finite (a frame the
        estimator could not estimate) or a rod solve at its sigma points failed; the
        arrays are NaN there.
    method : {"sigma", "linear"}
    """

    times: NDArray[np.float64]
    s: NDArray[np.float64]
    positions: NDArray[np.float64]
    cov: NDArray[np.float64]
    tip_rotation: NDArray[np.float64]
    tip_rotation_cov: NDArray[np.float64]
    valid: NDArray[np.bool_]
    method: str

    def __post_init__(self) -> None:
        for name in ("times", "s", "positions", "cov", "tip_rotation", "tip_rotation_cov"):
            a = np.array(getattr(self, name), dtype=float)
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        v = np.array(self.valid, dtype=bool)
        v.setflags(write=False)
        object.__setattr__(self, "valid", v)
        T, K = self.times.shape[0], self.s.shape[0]
        if (self.positions.shape != (T, K, 3) or self.cov.shape != (T, K, 3, 3)
                or self.tip_rotation.shape != (T, 3, 3)
                or self.tip_rotation_cov.shape != (T, 3, 3) or v.shape != (T,)):
            raise ValueError(f"inconsistent shapes for {T} frames and {K} arc lengths")

    def __len__(self) -> int:
        return self.times.shape[0]

    def __getitem__(self, t: int) -> Shape:
        return Shape(s=self.s, positions=self.positions[t], cov=self.cov[t],
                     tip_rotation=self.tip_rotation[t],
                     tip_rotation_cov=self.tip_rotation_cov[t], method=self.method)

    @property
    def std(self) -> NDArray[np.float64]:
        """(T, K, 3) standard deviation of each coordinate, m."""
        return np.sqrt(np.maximum(np.diagonal(self.cov, axis1=2, axis2=3), 0.0))


#: frames per batched solve of :func:`shapes` (bounds the memory of the rotations)
FRAMES_PER_BATCH = 512


def shapes(sensor: Sensor, series: Any, s: ArrayLike | None = None, *,
           frames: ArrayLike | None = None, method: str = "sigma") -> ShapeSeries:
    """The shape with uncertainty of every frame of an estimate series.

    The same propagation as :func:`shape`, vectorised over frames: all frames' sigma
    points go through one batched rod solve (per ``FRAMES_PER_BATCH`` frames).

    Parameters
    ----------
    sensor : Sensor
    series : EstimateSeries
        θ (T, n) and covariances (T, n, n); temperature and rate entries after θ are
        ignored.
    s : (K,) array_like, optional
        Arc lengths in [0, L], m; default the sensor's stations and the tip L.
    frames : (F,) array_like of int or (T,) of bool, optional
        The frames to take (indices or a mask); default all.
    method : {"sigma", "linear"}

    Returns
    -------
    ShapeSeries
        With ``valid`` False (and NaN arrays) at frames whose estimate is not finite
        or whose sigma-point solves failed.

    Raises
    ------
    ValueError
        Bad arc lengths or frames, a load model on another rod, a covariance that is not
        positive semi-definite, an unknown method.
    """
    if not isinstance(sensor, Sensor):
        raise TypeError(f"shapes() takes a fbgfilter.Sensor first, got "
                        f"{type(sensor).__name__}")
    _check_method(method)
    lm, theta, P = _owner(series)
    if theta.ndim != 2:
        raise TypeError("shapes() takes an EstimateSeries; for one Estimate use shape()")
    lm = sensor.load_model(lm)
    st = _arc_lengths(sensor, s)
    T = theta.shape[0]
    idx = _frame_indices(frames, T)
    times = np.asarray(series.times, dtype=float)[idx]
    theta, P = theta[idx], P[idx]
    F, K = idx.size, st.size
    pos = np.full((F, K, 3), np.nan)
    cov = np.full((F, K, 3, 3), np.nan)
    rot = np.full((F, 3, 3), np.nan)
    rcov = np.full((F, 3, 3), np.nan)
    ok = np.isfinite(theta).all(axis=1) & np.isfinite(P).all(axis=(1, 2))
    good = np.flatnonzero(ok)
    for a in range(0, good.size, FRAMES_PER_BATCH):
        chunk = good[a:a + FRAMES_PER_BATCH]
        try:
            out = _propagate(sensor, lm, theta[chunk], P[chunk], st, method)
        except ConvergenceError:
            # one frame's sigma points beyond the model's range: find it frame by frame
            out = _propagate_each(sensor, lm, theta[chunk], P[chunk], st, method)
        pos[chunk], cov[chunk], rot[chunk], rcov[chunk] = out
    valid = np.isfinite(pos).all(axis=(1, 2))
    return ShapeSeries(times=times, s=st, positions=pos, cov=cov, tip_rotation=rot,
                       tip_rotation_cov=rcov, valid=valid, method=method)


def _propagate_each(sensor, lm, theta, P, st, method):
    """:func:`_propagate` frame by frame, NaN where a frame's solves fail."""
    F, K = theta.shape[0], st.size
    out = (np.full((F, K, 3), np.nan), np.full((F, K, 3, 3), np.nan),
           np.full((F, 3, 3), np.nan), np.full((F, 3, 3), np.nan))
    for f in range(F):
        try:
            one = _propagate(sensor, lm, theta[f:f + 1], P[f:f + 1], st, method)
        except ConvergenceError:
            continue
        for o, v in zip(out, one):
            o[f] = v[0]
    return out


def _frame_indices(frames: ArrayLike | None, T: int) -> NDArray[np.int64]:
    """Frame indices (F,) from None (all), indices or a boolean mask (T,)."""
    if frames is None:
        return np.arange(T)
    f = np.asarray(frames)
    if f.dtype == bool:
        if f.shape != (T,):
            raise ValueError(f"a boolean frames mask must have shape ({T},), got {f.shape}")
        return np.flatnonzero(f)
    if f.ndim != 1 or not np.issubdtype(f.dtype, np.integer):
        raise ValueError(f"frames must be 1-D integer indices or a ({T},) boolean mask, "
                         f"got dtype {f.dtype} and shape {f.shape}")
    if f.size and (f.min() < -T or f.max() >= T):
        raise ValueError(f"frames must be indices in [0, {T}), got {f.min()}..{f.max()}")
    return np.where(f < 0, f + T, f).astype(np.int64)
