"""The Gaussian-update core: pure functions shared by every tracker.

One measurement update (:func:`condition`), its iterated form (:func:`iterated_condition`,
the iterated EKF), the innovation statistics (:func:`innovation_statistics`,
:func:`log_likelihood`, :func:`robust_log_likelihood`), the prediction of a linear
process (:func:`predict`) and the Rauch–Tung–Striebel backward pass (:func:`rts_smooth`).
The EKF of :mod:`fbgfilter.estimators.kalman` and the seeding pass of
:mod:`fbgfilter.estimators.graph` both call these, so there is one EKF in the code and
NIS and the innovation log-likelihood are computed in one place.

Vectors are 1-D at every boundary: a mean is (n,), a measurement (m,), a Jacobian
(m, n). Nothing here imports filterpy or gtsam.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import LinAlgError, cho_factor, cho_solve

__all__ = [
    "Update",
    "condition",
    "huber_noise",
    "innovation_statistics",
    "iterated_condition",
    "log_likelihood",
    "predict",
    "robust_log_likelihood",
    "rts_smooth",
]

_LOG2PI = float(np.log(2.0 * np.pi))

Linearise = Callable[[NDArray[np.float64]], tuple[NDArray[np.float64], NDArray[np.float64]]]


class Update(NamedTuple):
    """A measurement update of a Gaussian N(mean, cov).

    Attributes
    ----------
    mean : (n,)
        Posterior mean, prior mean + gain @ y.
    cov : (n, n)
        Posterior covariance (Joseph form, exactly as filterpy's EKF).
    gain : (n, m)
        Kalman gain K.
    S : (m, m)
        Innovation covariance H P Hᵀ + R.
    y : (m,)
        Innovation z − h.
    nis : float
        Normalised innovation squared yᵀ S⁻¹ y.
    logdet : float
        log |S|.
    """

    mean: NDArray[np.float64]
    cov: NDArray[np.float64]
    gain: NDArray[np.float64]
    S: NDArray[np.float64]
    y: NDArray[np.float64]
    nis: float
    logdet: float


def predict(mean: NDArray[np.float64], cov: NDArray[np.float64], F: NDArray[np.float64],
            Q: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Prediction through a linear process x' = F x + w, w ~ N(0, Q).

    Parameters
    ----------
    mean : (n,), cov : (n, n)
    F : (n, n) transition, Q : (n, n) process noise covariance

    Returns
    -------
    mean (n,), cov (n, n) — the covariance exactly symmetric.
    """
    P = F @ cov @ F.T + Q
    return F @ mean, 0.5 * (P + P.T)


def condition(mean: NDArray[np.float64], cov: NDArray[np.float64], z: NDArray[np.float64],
              h: NDArray[np.float64], H: NDArray[np.float64], R: NDArray[np.float64], *,
              joseph: bool = True, statistics: bool = True) -> Update:
    """Kalman (EKF) measurement update of N(mean, cov) by z = h + H (x − mean) + v,
    v ~ N(0, R).

    The gain and the NIS come from one linear solve with S, log|S| from its Cholesky
    factor (which also checks that S is positive definite); the covariance update is
    the Joseph form (I − K H) P (I − K H)ᵀ + K R Kᵀ (as filterpy's EKF).

    Parameters
    ----------
    mean : (n,)
        Prior mean.
    cov : (n, n)
        Prior covariance P.
    z : (m,)
        Measurement.
    h : (m,)
        Predicted measurement at ``mean`` (for a model linearised at another point x_l:
        h(x_l) + H (mean − x_l)).
    H : (m, n)
        Measurement Jacobian.
    R : (m, m)
        Measurement noise covariance.
    joseph : bool
        True: Joseph-form covariance (valid for any gain, robust to rounding). False:
        P − K S Kᵀ (the optimal gain's; a few µs cheaper).
    statistics : bool
        True: log|S| from a Cholesky factor of S, which also checks that S is positive
        definite. False: skip the factorisation (``logdet`` NaN) when the caller does
        not need it; the NIS comes with the gain's solve either way.

    Returns
    -------
    Update

    Raises
    ------
    numpy.linalg.LinAlgError
        S is not positive definite (``statistics``) or singular, or the innovation is
        not finite.
    """
    PHT = cov @ H.T
    S = H @ PHT + R
    logdet = float("nan")
    if statistics:
        L = np.linalg.cholesky(S)  # LinAlgError when S is not positive definite
        logdet = float(2.0 * np.sum(np.log(np.diag(L))))
    y = z - h
    sol = np.linalg.solve(S, np.column_stack([PHT.T, y]))
    K = sol[:, :-1].T
    nis = float(y @ sol[:, -1])
    if not np.isfinite(nis):
        raise np.linalg.LinAlgError("innovation is not finite")
    if joseph:
        I_KH = -(K @ H)
        I_KH.flat[:: mean.size + 1] += 1.0  # I − K H without building I (bitwise the same)
        P = I_KH @ cov @ I_KH.T + K @ R @ K.T
    else:
        P = cov - K @ S @ K.T
    return Update(mean + K @ y, P, K, S, y, nis, logdet)


def huber_noise(R: NDArray[np.float64], residual: NDArray[np.float64],
                threshold: float) -> NDArray[np.float64]:
    """R reweighted by Huber weights of the standardised residuals (one IRLS step).

    A row whose residual exceeds ``threshold`` standard deviations gets the weight
    w = threshold·σ/|r|: R → W^-1/2 R W^-1/2.

    Parameters
    ----------
    R : (m, m), residual : (m,), threshold : float (standard deviations)

    Returns
    -------
    (m, m)
    """
    iw = np.sqrt(np.maximum(1.0, np.abs(residual) / np.sqrt(np.diag(R)) / threshold))
    return iw[:, None] * R * iw[None, :]


def iterated_condition(mean: NDArray[np.float64], cov: NDArray[np.float64],
                       z: NDArray[np.float64], linearise: Linearise, R: NDArray[np.float64],
                       *, max_iter: int,
                       converged: Callable[[NDArray[np.float64], Update], bool],
                       project: Callable[[NDArray[np.float64]], NDArray[np.float64]] | None = None,
                       robust: float | None = None, first: Update | None = None,
                       joseph: bool = True, statistics: bool = True
                       ) -> tuple[Update, Update, NDArray[np.float64], int]:
    """Iterated EKF update: Gauss–Newton on the MAP of prior N(mean, cov) and
    measurement z = h(x) + v, v ~ N(0, R).

    Each iteration linearises h at the current point x_l and conditions the PRIOR on the
    linearised measurement h(x_l) + H(x_l)(x − x_l); the next point is the posterior
    mean (projected by ``project``, e.g. clipped into the state's bounds). On a linear
    model the first iteration is the exact update.

    Parameters
    ----------
    mean : (n,), cov : (n, n)
        Prior (the prediction).
    z : (m,)
        Measurement.
    linearise : callable
        ``linearise(x (n,)) -> (h (m,), H (m, n))``.
    R : (m, m)
        Measurement noise covariance.
    max_iter : int
        Linearisations at most (1: the EKF update).
    converged : callable
        ``converged(x_l, update) -> bool``, after each update: stop iterating.
    project : callable, optional
        ``project(x) -> x`` applied to a posterior mean before it becomes the next
        linearisation point.
    robust : float, optional
        Huber threshold: R is reweighted at every iteration from the residuals at x_l
        (:func:`huber_noise`).
    first : Update, optional
        The first iteration's update (linearised at ``mean``) when the caller already
        has it: it is not recomputed.
    joseph, statistics : bool
        Passed to :func:`condition`.

    Returns
    -------
    first : Update
        The update linearised at the prior mean (its NIS and log|S| are the innovation
        statistics of the frame).
    last : Update
        The last update.
    x_lin : (n,)
        The point the last update was linearised at.
    iterations : int
        Linearisations done.
    """
    x_lin = mean
    last = first
    it = 0
    for it in range(1, int(max_iter) + 1):
        if it > 1 or first is None:
            h, H = linearise(x_lin)
            Rw = R if robust is None else huber_noise(R, z - h, robust)
            h_at_mean = h if x_lin is mean else h + H @ (mean - x_lin)
            last = condition(mean, cov, z, h_at_mean, H, Rw, joseph=joseph,
                             statistics=statistics)
            if first is None:
                first = last
        if it == max_iter or converged(x_lin, last):
            break
        x_lin = last.mean if project is None else project(last.mean)
    return first, last, x_lin, it


def innovation_statistics(y: NDArray[np.float64], S: NDArray[np.float64],
                          S_inv: NDArray[np.float64] | None = None) -> tuple[float, float]:
    """NIS yᵀ S⁻¹ y and log|S| of an innovation y (m,) with covariance S (m, m).

    From one Cholesky factor of S; or, when the caller already holds S⁻¹ (filterpy's UKF
    computes it for its gain), from ``S_inv`` and one LU determinant of S, without a
    further solve.

    Raises
    ------
    numpy.linalg.LinAlgError
        S is not positive definite (with ``S_inv``: its determinant is not positive), or
        the NIS is not finite.
    """
    if S_inv is None:
        L = np.linalg.cholesky(S)
        w = np.linalg.solve(L, y)
        nis = float(w @ w)
        logdet = float(2.0 * np.sum(np.log(np.diag(L))))
    else:
        nis = float(y @ S_inv @ y)
        sign, logdet = np.linalg.slogdet(S)
        if sign <= 0:
            raise np.linalg.LinAlgError("innovation covariance is not positive definite")
        logdet = float(logdet)
    if not np.isfinite(nis):
        raise np.linalg.LinAlgError("innovation is not finite")
    return nis, logdet


def log_likelihood(nis: float, logdet: float, dof: int) -> float:
    """Gaussian log-likelihood of an innovation with NIS ``nis``, log|S| ``logdet`` and
    ``dof`` rows: −(nis + log|S| + dof·log 2π)/2."""
    return -0.5 * (nis + logdet + dof * _LOG2PI)


def robust_log_likelihood(nis: float, logdet: float, dof: int, threshold: float) -> float:
    """Innovation log-likelihood with a Huber-type tail beyond ``threshold``.

    Equal to :func:`log_likelihood` for NIS ≤ threshold; beyond it the quadratic term
    nis/2 is replaced by sqrt(threshold·nis) − threshold/2 (continuous, grows like the
    innovation's norm), so that outlier frames cannot dominate a likelihood used for
    tuning while every frame still counts its log|S|. ``threshold = inf`` gives the
    Gaussian one.
    """
    if nis <= threshold:
        rho = 0.5 * nis
    else:
        rho = float(np.sqrt(threshold * nis)) - 0.5 * threshold
    return -rho - 0.5 * (logdet + dof * _LOG2PI)


def rts_smooth(x_filt: NDArray[np.float64], P_filt: NDArray[np.float64],
               x_pred: NDArray[np.float64], P_pred: NDArray[np.float64],
               F: NDArray[np.float64], breaks: NDArray[np.bool_] | None = None
               ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Rauch–Tung–Striebel backward pass.

    Parameters
    ----------
    x_filt, P_filt : (T, n), (T, n, n)
        Filtered moments.
    x_pred, P_pred : (T, n), (T, n, n)
        Predicted moments of each frame (before its update), as used by the filter.
    F : (T, n, n)
        Transition into each frame (F[k] maps frame k−1 to frame k; F[0] is unused).
    breaks : (T,) bool, optional
        Frames whose prediction the filter replaced (a re-acquired track): the process
        link from frame k−1 into such a frame k is broken, so the smoother does not
        carry information back across it — each stretch is smoothed on its own (their
        P_pred is not F P Fᵀ + Q and would give a meaningless gain).

    Returns
    -------
    x_smooth (T, n), P_smooth (T, n, n) — each covariance exactly symmetric.
    """
    T = x_filt.shape[0]
    xs = np.array(x_filt, dtype=float)
    Ps = np.array(P_filt, dtype=float)
    for k in range(T - 2, -1, -1):
        if breaks is not None and breaks[k + 1]:
            continue  # the filtered moments of k stand: nothing flows back across

        A = F[k + 1] @ P_filt[k]  # (P_filt F^T)^T
        try:
            C = cho_solve(cho_factor(P_pred[k + 1], check_finite=False), A,
                          check_finite=False).T
        except LinAlgError:
            C = np.linalg.lstsq(P_pred[k + 1], A, rcond=None)[0].T
        xs[k] = x_filt[k] + C @ (xs[k + 1] - x_pred[k + 1])
        Pk = P_filt[k] + C @ (Ps[k + 1] - P_pred[k + 1]) @ C.T
        Ps[k] = 0.5 * (Pk + Pk.T)
    return xs, Ps
