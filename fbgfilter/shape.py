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

Orientation convention: the tip frame R (columns d1, d2, d3 in world coordinates) is
``R = R̄ · exp([δφ]×)`` with the rotation vector δφ ~ N(0, Σ) expressed in the tip's own
body frame (d1, d2, d3), in rad² — a right (body-frame) perturbation, as in
:mod:`gtsam`'s ``Rot3`` retraction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from .estimate import Estimate
from .rod import check_stations, solve_batch
from .sensor import Sensor

__all__ = ["Shape", "shape", "SIGMA_STEP"]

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
    """A square root S (S Sᵀ = P) that tolerates a singular P (eigen-decomposition)."""
    w, V = np.linalg.eigh(0.5 * (P + P.T))
    if w.min() < -1e-9 * max(w.max(), 0.0) - 1e-300:
        raise ValueError("the estimate's covariance is not positive semi-definite")
    return V * np.sqrt(np.maximum(w, 0.0))


def shape(sensor: Sensor, estimate: Estimate, s: ArrayLike | None = None, *,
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
        Central-difference sigma points (default; second order) or the first-order
        delta method.

    Returns
    -------
    Shape

    Raises
    ------
    ValueError
        Bad arc lengths, a load model on another rod, a covariance that is not positive
        semi-definite, or an unknown method.
    ConvergenceError
        A rod solve at a sigma point did not converge (the estimate's uncertainty
        reaches loads beyond the model's range, e.g. buckling).
    """
    if not isinstance(sensor, Sensor):
        raise TypeError(f"shape() takes a fbgfilter.Sensor first, got "
                        f"{type(sensor).__name__}")
    if method not in ("sigma", "linear"):
        raise ValueError(f"method must be 'sigma' or 'linear', got {method!r}")
    rod = sensor.rod
    lm = sensor.load_model(estimate.load_model)
    if s is None:
        s = np.unique(np.append(sensor.stations, rod.length))
    st = check_stations(rod, s)
    if np.any(np.diff(st) <= 0):
        raise ValueError("s must be strictly increasing")
    k = lm.n_params
    theta = np.asarray(estimate.theta, dtype=float)
    P = np.asarray(estimate.cov, dtype=float)[:k, :k]
    h = SIGMA_STEP if method == "sigma" else LINEAR_STEP
    S = _sqrt_cov(P) if k else np.zeros((0, 0))
    pts = np.concatenate([theta[None, :], theta + h * S.T, theta - h * S.T]) if k else \
        theta[None, :]
    # the tip orientation needs the tip: solve at s and L, report s
    with_tip = st if st[-1] == rod.length else np.append(st, rod.length)
    if lm.n_loads:
        raw, _ = lm.raw(pts)
        sol = solve_batch(rod, lm.structure, raw, with_tip, options=sensor.options,
                          _checked=True)
        pos, rot = sol.positions[:, :st.size], sol.rotations
    else:
        pos = np.zeros((1, st.size, 3))
        pos[0, :, 2] = st
        rot = np.broadcast_to(np.eye(3), (1, with_tip.size, 3, 3))
    second = method == "sigma"
    y0, yp, ym = pos[0], pos[1:k + 1], pos[k + 1:]
    mean, cov = _cdkf_moments(y0, yp, ym, h, second) if k else (y0, np.zeros((st.size, 3, 3)))
    # tip orientation in the tangent space at the central point's rotation
    R0 = rot[0, -1]
    if k:
        rel = Rotation.from_matrix(np.einsum("ji,bjk->bik", R0, rot[1:, -1])).as_rotvec()
        zero = np.zeros(3)
        phi, Sphi = _cdkf_moments(zero, rel[:k], rel[k:], h, second)
        R_mean = R0 @ Rotation.from_rotvec(phi).as_matrix()
    else:
        R_mean, Sphi = R0, np.zeros((3, 3))
    return Shape(s=st, positions=mean, cov=cov, tip_rotation=R_mean, tip_rotation_cov=Sphi,
                 method=method)
