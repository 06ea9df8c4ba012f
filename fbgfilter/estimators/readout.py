"""Exact reduction of a linear read-out: the Kalman update at wavelength level done in
curvature space.

At wavelength level the measurement is linear in the rod's curvature and the
temperature change: z = c + B w with w = (u1_0, u2_0, ..., u1_{M-1}, u2_{M-1}[, dT])
(q = 2M [+ 1] values), c the reference wavelengths λ₀ and B the fiber's fixed map
(:meth:`fbgfilter.MulticoreFiber.wavelength_jacobian`, and λ₀·k_T for dT). For Gaussian
noise v ~ N(0, R) the generalised-least-squares statistic

    ŵ = Λ⁻¹ Bᵀ R⁻¹ (z − c),   Λ = Bᵀ R⁻¹ B,

is sufficient for w: for every w

    (z − c − B w)ᵀ R⁻¹ (z − c − B w) = (ŵ − w)ᵀ Λ (ŵ − w) + χ²⊥,
    χ²⊥ = r⊥ᵀ R⁻¹ r⊥,  r⊥ = z − c − B ŵ  (independent of w),

so a Kalman update (EKF or UKF: the unscented transform commutes with the linear map)
with the measurement ŵ, noise covariance Λ⁻¹ and model w(θ) gives exactly the posterior
of the update with z, R and c + B w(θ). Its NIS and log|S| differ from the full ones by
known constants,

    NIS = NIS_w + χ²⊥,   log|S| = log|S_w| + log|R| + log|Λ|

(matrix determinant lemma), which :func:`reduce_measurement` returns so that gating and
likelihoods are those of the full measurement to rounding. The update then works on
q ≈ 2M + 1 rows instead of M·C (41 instead of 80 for 20 gratings with 4 cores) and the
model evaluation skips the wavelength map.

Rows of w that the present measurement rows do not see (a grating whose every core is
missing) are dropped from ŵ; when the rest is not identifiable (Λ singular, e.g. a
grating with one core left), :func:`reduce_measurement` returns None and the caller uses
the full update.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from .. import model as _model
from ..model import MeasurementModel, ModelEvaluation
from .gaussian_compiled import whitened_frame

__all__ = ["LinearReadout", "ReducedMeasurement", "ReadoutModel", "linear_readout",
           "reduce_measurement"]


@dataclass(frozen=True, eq=False)
class LinearReadout:
    """z = offset + matrix @ w: a measurement linear in the model's inner output w.

    Attributes
    ----------
    offset : (m,) c, units of z
    matrix : (m, q) B
    """

    offset: NDArray[np.float64]
    matrix: NDArray[np.float64]


class ReducedMeasurement(NamedTuple):
    """A measurement reduced to w space (see the module docstring).

    Attributes
    ----------
    w : (r,) ŵ on the rows ``rows`` of w
    rows : (r,) int or None — the rows of w that the measurement sees (None: all q)
    noise_cov : (r, r) Λ⁻¹
    chi2_perp : float — χ²⊥, the part of the NIS outside the span of B
    logdet_offset : float — log|R| + log|Λ|
    """

    w: NDArray[np.float64]
    rows: NDArray[np.int64] | None
    noise_cov: NDArray[np.float64]
    chi2_perp: float
    logdet_offset: float


class ReadoutModel:
    """The inner model w(θ) of a wavelength-level :class:`~fbgfilter.MeasurementModel`:
    curvature at the stations (station-major u1, u2) with the temperature change dT
    appended when it is a parameter. Same ``evaluate`` interface as the model."""

    def __init__(self, model: MeasurementModel, curvature_std: float | None = None) -> None:
        self.curvature = MeasurementModel(model.rod, model.stations, model.load_model,
                                          level="curvature", options=model.options)
        self.temperature = bool(model.temperature)
        self.n_params = model.n_params
        self.n_meas = self.curvature.n_meas + (1 if self.temperature else 0)
        #: the curvature-space noise σ the sigma points are solved to (a fraction of), 1/m
        self.curvature_std = curvature_std

    # the trackers' lean paths (see fbgfilter.estimators.kalman._WarmEvaluator): those
    # of the curvature model, with dT appended
    @property
    def _lean_linearise(self):
        return self._linearise if self.curvature._lean_linearise is not None else None

    @property
    def _lean_sigma_points(self):
        return self._sigma_points if self.curvature._lean_sigma_points is not None else None

    def _linearise(self, theta: NDArray[np.float64], initial_moment: Any,
                   shooting: Any = None):
        """w (q,), dw/dθ (q, n), base moment and warm state at one θ (n,)."""
        th = theta[:-1] if self.temperature else theta
        z, J, m0, a = self.curvature._linearise_curvature(th, initial_moment, shooting)
        if not self.temperature:
            return z, J, m0, a
        m = z.size
        w = np.empty(m + 1)
        w[:m] = z
        w[m] = theta[-1]
        jac = np.zeros((m + 1, self.n_params))
        jac[:m, :-1] = J
        jac[m, -1] = 1.0
        return w, jac, m0, a

    def _sigma_points(self, theta: NDArray[np.float64], initial_moment: Any,
                      shooting: Any = None):
        """(w (B, q), None, the mean's base moment, warm state) at sigma points, to the
        accuracy of :meth:`evaluate_sigma_points`."""
        tol = 0.0
        if self.curvature_std is not None and _model.SIGMA_POINT_ACCURACY > 0:
            tol = _model.SIGMA_POINT_ACCURACY * self.curvature_std
        th = theta[:, :-1] if self.temperature else theta
        z, _, m0, state = self.curvature._sigma_point_curvature(th, initial_moment,
                                                                shooting, curvature_tol=tol)
        if not self.temperature:
            return z, None, m0, state
        b, m = z.shape
        w = np.empty((b, m + 1))
        w[:, :m] = z
        w[:, m] = theta[:, -1]
        return w, None, m0, state

    def evaluate_sigma_points(self, theta: NDArray[np.float64], *,
                              initial_moment: Any = None) -> ModelEvaluation:
        """w(θ) at sigma points (row 0 the mean) by the curvature model's
        :meth:`~fbgfilter.MeasurementModel.evaluate_sigma_points`: the points after the
        mean to ``SIGMA_POINT_ACCURACY`` × ``curvature_std`` (the smallest curvature σ of
        Λ⁻¹ on a full frame, which frames with missing cores only exceed), or every point
        to the solver's tolerance when ``curvature_std`` is None."""
        th = np.asarray(theta, dtype=float)
        tol = None
        if self.curvature_std is not None and _model.SIGMA_POINT_ACCURACY > 0:
            tol = _model.SIGMA_POINT_ACCURACY * self.curvature_std
        ev = self.curvature.evaluate_sigma_points(th[:, :-1] if self.temperature else th,
                                                  initial_moment=initial_moment,
                                                  curvature_tol=tol)
        if not self.temperature:
            return ev
        b, m = ev.z.shape
        z = np.empty((b, m + 1))
        z[:, :m] = ev.z
        z[:, m] = th[:, -1]
        return ModelEvaluation(z, None, ev.base_moment)

    def evaluate(self, theta: NDArray[np.float64], *, jacobian: bool = False,
                 initial_moment: Any = None) -> ModelEvaluation:
        """w(θ) (B, q) and, with ``jacobian``, dw/dθ (B, q, n)."""
        th = np.asarray(theta, dtype=float)
        if th.ndim == 1:
            th = th[None, :]
        if not self.temperature:
            return self.curvature.evaluate(th, jacobian=jacobian,
                                           initial_moment=initial_moment)
        ev = self.curvature.evaluate(th[:, :-1], jacobian=jacobian,
                                     initial_moment=initial_moment)
        b, m = ev.z.shape
        z = np.empty((b, m + 1))
        z[:, :m] = ev.z
        z[:, m] = th[:, -1]
        jac = None
        if jacobian:
            jac = np.zeros((b, m + 1, self.n_params))
            jac[:, :m, :-1] = ev.jacobian
            jac[:, m, -1] = 1.0
        return ModelEvaluation(z, jac, ev.base_moment)


def linear_readout(model: Any) -> LinearReadout | None:
    """The linear read-out of a wavelength-level MeasurementModel (None for any other
    model, e.g. curvature level, where there is nothing to reduce).

    λ = λ₀ (1 + k_ε ε + k_T dT) with ε linear in (u1, u2): c = λ₀ and B holds the fiber's
    wavelength Jacobian per grating (block-diagonal in u) and λ₀ k_T for dT.
    """
    if not isinstance(model, MeasurementModel) or model.level != "wavelength":
        return None
    fib = model.fiber
    M, C = model.n_stations, fib.n_cores
    lam0 = np.broadcast_to(np.asarray(fib.bragg_wavelength, dtype=float), (M, C))
    g = fib.wavelength_jacobian()  # (M, C, 2)
    q = 2 * M + (1 if model.temperature else 0)
    B = np.zeros((M * C, q))
    for k in range(M):
        B[k * C:(k + 1) * C, 2 * k:2 * k + 2] = g[k]
    if model.temperature:
        B[:, -1] = (lam0 * fib.temperature_sensitivity).reshape(-1)
    # the offset as the model computes it (exact zero curvature and dT)
    c = fib.wavelengths(np.zeros((M, 2))).reshape(-1)
    return LinearReadout(np.asarray(c, dtype=float), B)


def _inverse_and_logdet(R: NDArray[np.float64]) -> tuple[NDArray[np.float64], float]:
    d = np.diagonal(R)
    if np.count_nonzero(R - np.diag(d)) == 0:
        if np.any(d <= 0):
            raise np.linalg.LinAlgError("R is not positive definite")
        return np.diag(1.0 / d), float(np.sum(np.log(d)))
    L = np.linalg.cholesky(R)
    Li = np.linalg.inv(L)
    return Li.T @ Li, float(2.0 * np.sum(np.log(np.diagonal(L))))


class Reducer:
    """:func:`reduce_measurement` with the full-frame matrices cached (R⁻¹, Λ, the
    projection), for the frames where every row is present and R is the model's."""

    @property
    def full_noise_cov(self) -> NDArray[np.float64]:
        """Λ⁻¹ of a frame with every row present and the model's R, (q, q)."""
        return self._full[2]

    def __init__(self, readout: LinearReadout, noise_cov: NDArray[np.float64]) -> None:
        self.readout = readout
        self.noise_cov = noise_cov
        Ri, logdet_R = _inverse_and_logdet(noise_cov)
        B = readout.matrix
        BtRi = B.T @ Ri
        Lam = BtRi @ B
        Lc = np.linalg.cholesky(Lam)
        Lci = np.linalg.inv(Lc)
        cov_w = Lci.T @ Lci
        self._full = (Ri, cov_w @ BtRi, 0.5 * (cov_w + cov_w.T),
                      logdet_R + float(2.0 * np.sum(np.log(np.diagonal(Lc)))))
        # whitening of a full frame: Λ = Lc Lcᵀ, so Lcᵀ ŵ has the identity covariance
        # (the Kalman update then takes its diagonal-R form); Lcᵀ Λ⁻¹ Bᵀ R⁻¹ = Lc⁻¹ Bᵀ R⁻¹
        #: (q, q) the whitening map T = Lcᵀ applied to w and to the model's w(θ)
        self.whitening = np.ascontiguousarray(Lc.T)
        # one matrix gives both T ŵ = Lc⁻¹ Bᵀ R⁻¹ d and χ²⊥: with R = Lr Lrᵀ, χ²⊥ is the
        # squared norm of the whitened residual Lr⁻¹ d projected on the orthogonal
        # complement of Lr⁻¹ B, i.e. ‖Nᵀ Lr⁻¹ d‖² with N an orthonormal basis of it
        # (no cancellation of large terms, unlike ‖Lr⁻¹ d‖² − ‖T ŵ‖²)
        q = B.shape[1]
        Lri = np.linalg.inv(np.linalg.cholesky(noise_cov))
        Qc, _ = np.linalg.qr(Lri @ B, mode="complete")
        N = Qc[:, q:]
        self._white = (np.ascontiguousarray(np.vstack([Lci @ BtRi, N.T @ Lri])),
                       np.eye(q), logdet_R, q)

    @property
    def whitened_noise(self) -> NDArray[np.float64]:
        """The identity (q, q): the noise covariance of :meth:`whitened`'s measurement."""
        return self._white[1]

    def whitened(self, z: NDArray[np.float64], rows: NDArray[np.int64] | None,
                 R: NDArray[np.float64]):
        """A full frame (every row present, the model's R) reduced and whitened:
        (T ŵ (q,), the identity (q, q), χ²⊥, log|R|) — the measurement T ŵ of the model
        T w(θ) with identity noise gives the posterior of the full update, its NIS is
        the full one minus χ²⊥ and its log|S| the full one minus log|R|; None for any
        other frame (use :meth:`__call__`)."""
        if rows is not None or R is not self.noise_cov:
            return None
        stacked, eye, logdet_R, q = self._white
        w, chi2 = whitened_frame(stacked, z, self.readout.offset, q)
        return w, eye, chi2, logdet_R

    def __call__(self, z: NDArray[np.float64], rows: NDArray[np.int64] | None,
                 R: NDArray[np.float64]) -> ReducedMeasurement | None:
        if rows is None and R is self.noise_cov:
            Ri, gain, cov_w, offset = self._full
            d = z - self.readout.offset
            w = gain @ d
            r = d - self.readout.matrix @ w
            return ReducedMeasurement(w, None, cov_w, float(r @ Ri @ r), offset)
        return reduce_measurement(self.readout, z, rows, R)


def reduce_measurement(readout: LinearReadout, z: NDArray[np.float64],
                       rows: NDArray[np.int64] | None, R: NDArray[np.float64]
                       ) -> ReducedMeasurement | None:
    """Reduce the present rows of a measurement to w space.

    Parameters
    ----------
    readout : LinearReadout
    z : (k,) the present measurement rows
    rows : (k,) int or None — their indices in the full measurement (None: all m)
    R : (k, k) their noise covariance

    Returns
    -------
    ReducedMeasurement, or None when the w rows the measurement sees are not
    identifiable from it (Λ singular): use the full update then.
    """
    B = readout.matrix if rows is None else readout.matrix[rows]
    c = readout.offset if rows is None else readout.offset[rows]
    seen = np.flatnonzero(np.any(B != 0.0, axis=0))
    w_rows = None if seen.size == B.shape[1] else seen
    if w_rows is not None:
        B = B[:, w_rows]
    if B.shape[0] < B.shape[1]:
        return None
    Ri, logdet_R = _inverse_and_logdet(R)
    BtRi = B.T @ Ri
    Lam = BtRi @ B
    try:
        Lc = np.linalg.cholesky(Lam)
    except np.linalg.LinAlgError:
        return None
    diag = np.diagonal(Lc)
    if np.min(diag) <= 1e-6 * np.max(diag):  # singular (identifiable: ~0.6 here)
        return None
    Lci = np.linalg.inv(Lc)
    cov_w = Lci.T @ Lci
    d = z - c
    w = cov_w @ (BtRi @ d)
    r = d - B @ w
    return ReducedMeasurement(w, w_rows, 0.5 * (cov_w + cov_w.T), float(r @ Ri @ r),
                              logdet_R + float(2.0 * np.sum(np.log(diag))))
