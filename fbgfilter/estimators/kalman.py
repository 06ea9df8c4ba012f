"""Kalman-filter load trackers on filterpy: EKF, iterated EKF, UKF and RTS smoothing.

This is the only module of the project that imports filterpy. Both filters wrap a
filterpy object behind the tracker interface of :mod:`fbgfilter.estimators.sequential`
(1-D vectors in and out, ``step(t, z) -> Estimate``, ``run(times, Z) -> EstimateSeries``):

* :class:`EKFTracker` — ``filterpy.kalman.ExtendedKalmanFilter``'s prediction and the
  update of the Gaussian core (:func:`~fbgfilter.estimators.gaussian.condition`: gain,
  NIS and log|S| from one solve and one Cholesky factor, Joseph-form covariance, as
  filterpy's) with the exact Jacobian of the measurement model (one rod solve with
  sensitivities per update). ``iterations > 1`` gives the iterated EKF
  (:func:`~fbgfilter.estimators.gaussian.iterated_condition`: Gauss–Newton on the
  update's MAP problem, relinearising at the new mean with the prediction as the prior).
* :class:`UKFTracker` — ``filterpy.kalman.UnscentedKalmanFilter`` with Merwe scaled
  sigma points. filterpy calls ``hx`` once per sigma point; here all sigma points go
  through the rod in ONE batched ``model.evaluate`` call (sigma points whose θ part
  equals the mean's — the rate directions of a constant-velocity state — are not
  solved again), and the cross-covariance is vectorised.
* Smoothing (``smooth=True``, the "-rts" methods): the core's Rauch–Tung–Striebel pass
  over the stored filtered and predicted moments with the transition F(dt) of every
  step, so irregular time steps are exact. The process model is linear, so this is also
  the unscented RTS smoother (an unscented transform of a linear map is exact);
  filterpy's ``UnscentedKalmanFilter.rts_smoother`` is not used because filterpy 2.0
  ignores its ``Qs`` argument (it always uses ``self.Q``).

The rod solve is warm-started: the EKF's single solve from the previous update's base
moment (kept inside the tracker), the UKF's sigma points by the solver's warm chain
(each from the first sigma point's solution and shooting Jacobian).
"""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np
from filterpy.kalman import (ExtendedKalmanFilter, MerweScaledSigmaPoints,
                             UnscentedKalmanFilter, unscented_transform)
from numpy.typing import ArrayLike, NDArray

from ..estimate import EstimateSeries
from ..model import ModelEvaluation
from ..rod import ConvergenceError
from ..process import ProcessModel
from .gaussian import (_LOG2PI, Update, condition, innovation_statistics,
                       iterated_condition, rts_smooth)
from .gaussian_compiled import (linear_update, merwe_sigma_points, predict_linear,
                                inverse_diagonal, unscented_frame_points,
                                unscented_frame_update, unscented_update,
                                whitened_linear_update,
                                whitened_readout)
from .readout import Reducer, ReadoutModel, linear_readout
from .sequential import (DEFAULT_FREEZE_SNR, DEFAULT_GATE, DEFAULT_MAX_REJECTIONS, Innovation,
                         SequentialTracker, _frame_record, guard_covariance)

__all__ = ["ALGEBRAS", "EKFTracker", "UKFTracker", "rts_smooth"]

#: iterations of the update used to compute the nonlinear NIS of a frame beyond the gate
RESCUE_ITERATIONS = 5
#: a frame among the first BROAD_FRAMES updates after the state was (re)set (the first
#: frames, a re-acquisition, a load's birth) whose update shrinks some load parameter's
#: variance by more than BROAD_PREDICTION has a broad prediction not centred by an
#: earlier fit, where one linearisation (EKF) or one spread of sigma points (UKF) can land
#: far from the posterior mode: its posterior is checked against the nonlinear model (one
#: rod solve). Later frames are not checked: a large process noise also makes the
#: prediction wide against the posterior on every frame, but centred by the last frame's
#: fit, inside the model's linear range (and the check would double the EKF's rod solves)
BROAD_PREDICTION = 4.0
BROAD_FRAMES = 5
#: the check: the nonlinear MAP cost r'R⁻¹r + d'P⁻¹d at the updated mean may exceed the
#: update's own NIS (the same number for a linear model) by at most this (the χ²₁ 0.999
#: quantile); beyond it the update is redone by Gauss–Newton on the MAP cost
LINEARISATION_SLACK = 10.83
#: Gauss–Newton iterations of that refinement, from each of its starts
REFINE_ITERATIONS = 10
#: where a filter's per-frame Gaussian algebra runs: "compiled" (the default,
#: :mod:`fbgfilter.estimators.gaussian_compiled`) or "filterpy" (filterpy's predict, and
#: for the UKF its update: the reference the compiled algebra is tested against)
ALGEBRAS = ("compiled", "filterpy")


def _check_algebra(algebra: str) -> str:
    if algebra not in ALGEBRAS:
        raise ValueError(f"algebra must be one of {ALGEBRAS}, got {algebra!r}")
    return algebra


def _all_rows(cache: dict[int, NDArray[np.int64]], k: int) -> NDArray[np.int64]:
    rows = cache.get(k)
    if rows is None:
        rows = cache[k] = np.arange(k)
    return rows


# --------------------------------------------------------------------------- helpers
def _map_cost(r: NDArray[np.float64], d: NDArray[np.float64], R: NDArray[np.float64],
              P: NDArray[np.float64]) -> float:
    """Twice the MAP cost of an update: r'R⁻¹r + d'P⁻¹d (residual r, step d from the
    prediction with covariance P)."""
    return float(r @ np.linalg.solve(R, r) + d @ np.linalg.solve(P, d))


class _WarmEvaluator:
    """Calls ``model.evaluate`` warm-started.

    The first θ of a call starts from the previous call's base moment; in a batch
    (sigma points) the solver's warm chain starts every later set from the first set's
    solution and shooting Jacobian, which is cheaper than a given moment per set (that
    recomputes the shooting Jacobian per set). A warm start that fails is retried cold.

    A curvature-level point-load :class:`~fbgfilter.MeasurementModel` (and the
    curvature-space model of a wavelength-level one, ``ReadoutModel``) has lean one-call
    paths (``_lean_linearise``, ``_lean_sigma_points``): one θ with its Jacobian, and
    sigma points, go through them whichever method asks (so the compiled and the
    filterpy algebra see the same rod), warm-started also from the previous solve's
    shooting Jacobian and sensitivities (``model._WarmState``: no coarse-grid Newton
    matrix, and a base moment moved to first order: ≈ 4 rod integrations per EKF frame
    instead of ≈ 6).
    """

    def __init__(self, model: Any) -> None:
        self.model = model
        self.base_moment: NDArray[np.float64] | None = None
        self.n_evaluations = 0
        self._linearise_fast = getattr(model, "_lean_linearise", None)
        self._sigma_fast = getattr(model, "_lean_sigma_points", None)
        # the lean paths' warm start from the last solve (model._WarmState; None: none)
        self._shooting: Any = None

    def _general(self, fn: Callable, theta: NDArray[np.float64], **kwargs):
        """``fn(theta, initial_moment=..., **kwargs) -> ModelEvaluation`` warm-started."""
        self.n_evaluations += theta.shape[0]
        m0 = self.base_moment
        try:
            ev = fn(theta, initial_moment=m0, **kwargs)
        except ConvergenceError:
            if m0 is None:
                raise
            self.base_moment = None  # a bad warm start: retry from the default guess
            ev = fn(theta, initial_moment=None, **kwargs)
        self.base_moment = np.array(ev.base_moment[0], dtype=float)
        if self._shooting is not None:  # the next lean solve starts from this moment
            self._shooting.downgrade()
        return ev

    def warm_lean(self, fn: Callable, theta: NDArray[np.float64]):
        """``fn(theta, base moment, warm state) -> (z, J or None, base moment, warm
        state)`` (a lean path) with this evaluator's warm starts kept: (z, J)."""
        self.n_evaluations += theta.shape[0] if theta.ndim == 2 else 1
        m0 = self.base_moment
        try:
            z, J, self.base_moment, self._shooting = fn(theta, m0, self._shooting)
        except ConvergenceError:
            if m0 is None:
                raise
            self.base_moment = self._shooting = None
            z, J, self.base_moment, self._shooting = fn(theta, None)
        return z, J

    def __call__(self, theta: NDArray[np.float64], jacobian: bool):
        if jacobian and theta.shape[0] == 1 and self._linearise_fast is not None:
            z, J = self.warm_lean(self._linearise_fast, theta[0])
            return ModelEvaluation(z[None, :], J[None, :, :], self.base_moment[None, :])
        return self._general(self.model.evaluate, theta, jacobian=jacobian)

    def linearise(self, theta: NDArray[np.float64]):
        """h (m,) and dh/dθ (m, n) at one θ (n,)."""
        if self._linearise_fast is None:
            ev = self(theta[None, :], True)
            return ev.z[0], ev.jacobian[0]
        return self.warm_lean(self._linearise_fast, theta)

    def sigma_rows(self, theta: NDArray[np.float64]) -> NDArray[np.float64]:
        """z (B, m) at sigma points θ (B, n) (row 0 the mean), as ``sigma_points``."""
        if self._sigma_fast is None:
            return self.sigma_points(theta).z
        return self.warm_lean(self._sigma_fast, theta)[0]

    def sigma_points(self, theta: NDArray[np.float64]):
        """h at the sigma points ``theta`` (row 0 the mean) by the model's
        ``evaluate_sigma_points`` where it has one (a point equal to the mean not solved
        again, mirrored points from the reflected base moment, the points after the mean
        to the accuracy the curvature noise needs: tests/test_sigma_points.py), else by
        ``evaluate``; warm-started from the previous call's base moment as ``__call__``."""
        if self._sigma_fast is not None:
            z = self.sigma_rows(theta)
            return ModelEvaluation(z, None, self.base_moment[None, :])
        fn = getattr(self.model, "evaluate_sigma_points", None)
        if fn is None:
            return self(theta, False)
        return self._general(fn, theta)

    def reset(self) -> None:
        self.base_moment = self._shooting = None


class _WhitenedEvaluator:
    """A :class:`_WarmEvaluator` whose outputs are mapped by a fixed matrix T (q, q):
    T h and T dh/dθ (the curvature-space model of a full wavelength frame, whitened by
    :meth:`~fbgfilter.estimators.readout.Reducer.whitened`). Shares the inner
    evaluator's warm starts."""

    def __init__(self, inner: _WarmEvaluator, T: NDArray[np.float64]) -> None:
        self.inner = inner
        self.T = T
        self._T_transposed = np.ascontiguousarray(T.T)  # Tᵀ for the rows' products
        readout = inner.model
        # the curvature model's lean path, whitened in one compiled call
        self._curvature = getattr(getattr(readout, "curvature", None), "_lean_linearise",
                                  None)
        self._temperature = bool(getattr(readout, "temperature", False))

    def __call__(self, theta: NDArray[np.float64], jacobian: bool):
        ev = self.inner(theta, jacobian)
        jac = None if ev.jacobian is None else self.T @ ev.jacobian
        return ModelEvaluation(ev.z @ self.T.T, jac, ev.base_moment)

    def linearise(self, theta: NDArray[np.float64]):
        if self._curvature is None:
            z, J = self.inner.linearise(theta)
            return self.T @ z, self.T @ J
        if self._temperature:
            z, J = self.inner.warm_lean(self._curvature, theta[:-1])
            return whitened_readout(self.T, z, J, True, float(theta[-1]))
        z, J = self.inner.warm_lean(self._curvature, theta)
        return whitened_readout(self.T, z, J, False, 0.0)

    def linear_update(self, x, P, wz, p: int, rows, eye):
        """``linear_update`` (compiled) of the whitened frame ``wz`` with identity noise
        ``eye`` linearised at the prediction N(x, P) (θ = x[:p]): the curvature model's
        lean path and the whitening and update fused in one compiled call; None when the
        model has no lean path (use :meth:`linearise`)."""
        if self._curvature is None:
            return None
        if self._temperature:
            z, J = self.inner.warm_lean(self._curvature, x[:p - 1])
            return whitened_linear_update(x, P, wz, self.T, z, J, True, float(x[p - 1]),
                                          rows, eye)
        z, J = self.inner.warm_lean(self._curvature, x[:p])
        return whitened_linear_update(x, P, wz, self.T, z, J, False, 0.0, rows, eye)

    def sigma_rows(self, theta: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.dot(self.inner.sigma_rows(theta), self._T_transposed)

    def sigma_points(self, theta: NDArray[np.float64]):
        ev = self.inner.sigma_points(theta)
        return ModelEvaluation(ev.z @ self.T.T, None, ev.base_moment)


class _KalmanTracker(SequentialTracker):
    """Filterpy-backed tracker with an optional RTS pass in :meth:`run`."""

    #: do the update of a wavelength-level model in curvature space (exact, see
    #: :mod:`fbgfilter.estimators.readout`); False: on the wavelength rows themselves
    reduce_readout: bool = True
    #: check the posterior of a broad prediction against the nonlinear model and redo a
    #: failed update by Gauss–Newton (:meth:`_checked_condition`); False: the plain
    #: one-linearisation (EKF) or one-spread (UKF) update everywhere
    posterior_check: bool = True
    #: the update judges a frame beyond the gate by its nonlinear NIS itself (the EKF's
    #: rescue); False: :meth:`_checked_condition` does so for a settling frame
    nonlinear_gate: bool = False

    def __init__(self, *, smooth: bool, algebra: str, **kwargs: Any) -> None:
        self.algebra = _check_algebra(algebra)
        super().__init__(**kwargs)
        self.smooth = bool(smooth)
        self._compiled = self.algebra == "compiled"
        self._n_refined = 0  # updates redone by the posterior check
        self._unsettled = BROAD_FRAMES  # updates left whose posterior may be checked
        self._row_index: dict[int, NDArray[np.int64]] = {}
        self._eval = self._eval_full = _WarmEvaluator(self.model)
        readout = linear_readout(self.model) if self.reduce_readout else None
        self._reducer = None
        self._eval_inner = self._eval_white = None
        if readout is not None and self.noise_cov is not None:
            self._reducer = Reducer(readout, self.noise_cov)
            q = 2 * self.model.n_stations  # the curvature rows of w (dT after them)
            u_std = float(np.sqrt(np.min(np.diag(self._reducer.full_noise_cov)[:q])))
            self._eval_inner = _WarmEvaluator(ReadoutModel(self.model, curvature_std=u_std))
            self._eval_white = _WhitenedEvaluator(self._eval_inner,
                                                  self._reducer.whitening)

    def _reset_filter(self) -> None:
        self._unsettled = BROAD_FRAMES
        self._eval_full.reset()
        if self._eval_inner is not None:
            self._eval_inner.reset()

    @property
    def n_evaluations(self) -> int:
        """Rod solves so far (every batch member counted)."""
        inner = 0 if self._eval_inner is None else self._eval_inner.n_evaluations
        return self._eval_full.n_evaluations + inner

    def _update(self, z, rows, R, limit):
        """The filter's update (``_condition``), in curvature space when the measurement
        is a linear read-out of it (wavelength level): exactly the same posterior, with
        NIS and log|S| those of the full measurement (:mod:`.readout`)."""
        if self._reducer is not None:
            white = self._reducer.whitened(z, rows, R)
            if white is not None:  # a full frame: whitened, identity noise
                wz, eye, chi2_perp, logdet_R = white
                self._eval = self._eval_white
                try:
                    inn = self._checked_condition(wz, None, eye, limit - chi2_perp)
                finally:
                    self._eval = self._eval_full
                return Innovation(inn.nis + chi2_perp, inn.logdet + logdet_R, inn.gain,
                                  inn.cross, inn.y)
            red = self._reducer(z, rows, R)
            if red is not None:
                self._eval = self._eval_inner
                try:
                    inn = self._checked_condition(red.w, red.rows, red.noise_cov,
                                                  limit - red.chi2_perp)
                finally:
                    self._eval = self._eval_full
                return Innovation(inn.nis + red.chi2_perp, inn.logdet + red.logdet_offset,
                                  inn.gain, inn.cross, inn.y)
        return self._checked_condition(z, rows, R, limit)

    def _checked_condition(self, z, rows, R, limit):
        """``_condition``, with the posterior of a broad prediction soon after a (re)start
        checked against the nonlinear model (:data:`BROAD_FRAMES`,
        :data:`BROAD_PREDICTION`, :data:`LINEARISATION_SLACK`) and,
        where it fails, replaced by the MAP found by Gauss–Newton from the update and
        from the prediction (the lower cost; its Laplace covariance). The NIS and log|S|
        stay those of the prediction (they judge the frame against the track)."""
        settling = self._unsettled > 0
        self._unsettled -= 1
        if not (settling and self.posterior_check):
            return self._condition(z, rows, R, limit)
        x_pred, P_pred = (np.array(a, dtype=float) for a in self._get_state())
        inn = self._condition(z, rows, R, limit)
        p = self.n_params
        if p == 0:
            return inn
        if not inn.nis <= limit:  # beyond the gate (the EKF's NIS is already nonlinear)
            if self.nonlinear_gate or not math.isfinite(limit):
                return inn
            return self._rescued(z, rows, R, limit, x_pred, P_pred, inn)
        x, P = self._get_state()
        var_post = np.maximum(np.diag(P)[:p], np.finfo(float).tiny)
        if not np.max(np.diag(P_pred)[:p] / var_post) > BROAD_PREDICTION:
            return inn
        try:
            cost = self._map_nis(z, rows, R, x_pred, P_pred, self.constraints.clip(x))
        except ConvergenceError:
            cost = np.inf
        if cost <= inn.nis + LINEARISATION_SLACK:
            return inn
        best = None
        for start in (x, x_pred):
            found = self._map_refine(z, rows, R, x_pred, P_pred, start)
            if found is not None and (best is None or found[0] < best[0]):
                best = found
        if best is None or not best[0] < cost:
            return inn
        upd = best[1]
        self._set_state(self.constraints.clip(upd.mean), upd.cov)
        self._n_refined += 1
        return Innovation(inn.nis, inn.logdet, upd.gain, upd.gain @ upd.S, upd.y)

    def _rescued(self, z, rows, R, limit, x_pred, P_pred, inn):
        """A settling frame beyond the gate judged by its nonlinear NIS: the MAP cost
        r'R⁻¹r + d'P⁻¹d, Gauss–Newton from the update and from the prediction (the
        lower). Within the gate, the MAP update (its Laplace covariance) replaces the
        filter's and its cost is the frame's NIS; else the frame stays beyond the gate.
        A broad prediction soon after a (re)start is where one spread of sigma points
        misjudges a frame that fits (the EKF's ``_condition`` rescues its linearisation
        the same way): without this, a UKF re-acquired after a lost track with unknown
        rates gated and re-acquired again on every frame (≈ 50 frames on the faulty
        recording of tests/test_kalman_compiled.py) instead of settling."""
        x, _ = self._get_state()
        best = None
        for start in (x, x_pred):
            found = self._map_refine(z, rows, R, x_pred, P_pred, start)
            if found is not None and (best is None or found[0] < best[0]):
                best = found
        if best is None or not best[0] <= limit:
            return inn
        upd = best[1]
        self._set_state(self.constraints.clip(upd.mean), upd.cov)
        self._n_refined += 1
        return Innovation(float(best[0]), inn.logdet, upd.gain, upd.gain @ upd.S, upd.y)

    def _map_refine(self, z, rows, R, x_pred, P_pred, start):
        """Gauss–Newton on the MAP cost of the prediction N(x_pred, P_pred) and frame z
        from ``start``: (lowest cost met, the update linearised there) or None when the
        rod solve fails. The cost at each linearisation point comes with its solve."""
        x_l = self.constraints.clip(np.asarray(start, dtype=float))
        best = None
        for _ in range(REFINE_ITERATIONS):
            try:
                h, H = self._linearise(x_l, rows)
            except ConvergenceError:
                break
            cost = _map_cost(z - h, x_l - x_pred, R, P_pred)
            try:
                upd = condition(x_pred, P_pred, z, h + H @ (x_pred - x_l), H, R,
                                statistics=False)
            except np.linalg.LinAlgError:
                break
            if best is not None and not cost < best[0]:
                break  # no longer descending: keep the best point
            best = (cost, upd)
            x_new = self.constraints.clip(upd.mean)
            step_ok = np.abs(x_new - x_l) <= 1e-3 * np.sqrt(np.maximum(np.diag(upd.cov), 0))
            x_l = x_new
            if np.all(step_ok):
                break
        return best

    def _linearise(self, x: NDArray[np.float64], rows: NDArray[np.int64] | None):
        """h and the state Jacobian (rows, n_state) at state x."""
        p = self.n_params
        ev = self._eval(x[None, :p], True)
        h, J = ev.z[0], ev.jacobian[0]
        if rows is not None:
            h, J = h[rows], J[rows]
        if self.n_state == p:
            return h, J
        H = np.zeros((h.size, self.n_state))
        H[:, :p] = J
        return h, H

    def _map_nis(self, z, rows, R, x_pred, P_pred, x_map) -> float:
        """Nonlinear NIS: twice the MAP cost of the update at x_map,
        r'R⁻¹r + d'P⁻¹d with r = z − h(x_map), d = x_map − x_pred (= the NIS for a
        linear model)."""
        h = self._eval(x_map[None, : self.n_params], False).z[0]
        return _map_cost(z - (h if rows is None else h[rows]), x_map - x_pred, R, P_pred)

    def run(self, times: ArrayLike, measurements: ArrayLike) -> EstimateSeries:
        """Filter a recording; with ``smooth=True`` return the RTS-smoothed estimates.

        Parameters
        ----------
        times : (T,) strictly increasing, s
        measurements : (T, m); NaN rows missing, all-NaN rows dropped frames

        Returns
        -------
        EstimateSeries
            Filtered (or smoothed) means and covariances; ``nis``, ``log_likelihood``
            and ``rejected`` from the forward pass. Diagnostics as
            :meth:`SequentialTracker.run`, plus "smoothed", "n_evaluations" (rod
            solves) and, when smoothed, "filtered_mean" and "filtered_cov".
        """
        fw = self.forward(times, measurements)
        extra: dict[str, Any] = {"smoothed": self.smooth,
                                 "n_evaluations": self.n_evaluations,
                                 "n_refined": self._n_refined}
        if not self.smooth:
            return self._series(fw, fw["x"], fw["P"], extra)
        xs, Ps = rts_smooth(fw["x"], fw["P"], fw["x_pred_model"], fw["P_pred_model"],
                            fw["F"], breaks=np.asarray(fw["reacquired"], dtype=bool))
        xs = self.constraints.clip(xs)
        Ps = np.stack([self.constraints.cap(guard_covariance(P)) for P in Ps])
        extra.update({"filtered_mean": fw["x"], "filtered_cov": fw["P"]})
        return self._series(fw, xs, Ps, extra)


# --------------------------------------------------------------------------- EKF
class EKFTracker(_KalmanTracker):
    """Extended Kalman filter (optionally iterated) on filterpy's ExtendedKalmanFilter.

    Parameters
    ----------
    model : MeasurementModel or duck-typed equivalent (see :class:`SequentialTracker`)
        With ``noise_cov``, the measurement noise covariance R (m, m).
    process : ProcessModel
    prior_mean : (n_state,), prior_cov : (n_state, n_state)
        State prior at the first step's time (or ``t0``).
    gate : float or None
        NIS gate probability (default 0.999); None disables gating.
    iterations : int
        1: EKF. > 1: iterated EKF with at most this many linearisations per update
        (stops when every state component moved by less than ``step_tol`` of its
        standard deviation). A frame whose linearised NIS exceeds the gate is always
        iterated (at least 5 linearisations) and judged by its nonlinear NIS, twice the
        MAP cost of the update, so that a poor linearisation at an uncertain prediction
        does not reject a good frame; it is then updated with the iterated update.
    step_tol : float
        Convergence tolerance of the iterated update.
    smooth : bool
        :meth:`run` returns RTS-smoothed estimates.
    max_rejections, freeze_snr, reinitialise, t0
        Track-loss handling, locations of weak loads, time of the prior: see
        :class:`~fbgfilter.estimators.sequential.SequentialTracker`.
    algebra : {"compiled", "filterpy"}
        Where the prediction and the first linearised update of a frame run: compiled
        (:func:`~fbgfilter.estimators.gaussian_compiled.predict_linear` and
        :func:`~fbgfilter.estimators.gaussian_compiled.linear_update`, the default) or
        filterpy's ``ExtendedKalmanFilter.predict`` and the numpy
        :func:`~fbgfilter.estimators.gaussian.condition` (the reference; the results
        agree to rounding).
    """

    nonlinear_gate = True  # _condition's rescue (RESCUE_ITERATIONS)

    def __init__(self, *, model: Any, process: ProcessModel, prior_mean: ArrayLike,
                 prior_cov: ArrayLike, gate: float | None = DEFAULT_GATE,
                 iterations: int = 1, step_tol: float = 1e-3, smooth: bool = False,
                 max_rejections: int | None = DEFAULT_MAX_REJECTIONS,
                 freeze_snr: float | None = DEFAULT_FREEZE_SNR,
                 reinitialise: Callable | None = None, t0: float | None = None,
                 algebra: str = "compiled") -> None:
        if int(iterations) != iterations or iterations < 1:
            raise ValueError(f"iterations must be a positive integer, got {iterations!r}")
        if not (np.isfinite(step_tol) and step_tol > 0):
            raise ValueError(f"step_tol must be positive, got {step_tol!r}")
        super().__init__(model=model, process=process, prior_mean=prior_mean,
                         prior_cov=prior_cov, gate=gate,
                         max_rejections=max_rejections, freeze_snr=freeze_snr,
                         reinitialise=reinitialise, t0=t0, smooth=smooth, algebra=algebra)
        self.iterations = int(iterations)
        self.step_tol = float(step_tol)
        # filterpy's EKF does the prediction; the update is the Gaussian core's
        kf = ExtendedKalmanFilter(dim_x=self.n_state, dim_z=self.n_meas)
        kf.x = self.prior_mean.copy()  # 1-D state: filterpy's algebra works on 1-D arrays
        kf.P = self.prior_cov.copy()
        kf.R = self.noise_cov
        self._kf = kf
        self._x, self._P = kf.x, kf.P  # the compiled algebra's state

    def _get_state(self):
        if self._compiled:
            return self._x, self._P
        return self._kf.x, self._kf.P

    def _set_state(self, x, P) -> None:
        if self._compiled:
            self._x, self._P = x, P
        else:
            self._kf.x = x
            self._kf.P = P

    def _predict(self, F, Q) -> None:
        if self._compiled:
            self._x, self._P = predict_linear(self._x, self._P, F, Q)
            return
        self._kf.F = F
        self._kf.Q = Q
        self._kf.predict()

    def _first_update(self, x_pred, P_pred, z, rows, R):
        """The update linearised at the prediction, the (h, H) it used (None when
        the compiled update did not build them) and its cross-covariance P Hᵀ (None:
        K S of the update). The compiled update leaves the update's S None."""
        if not self._compiled:
            h, H = self._linearise(x_pred, rows)
            return condition(x_pred, P_pred, z, h, H, R), (h, H), None
        idx = _all_rows(self._row_index, z.size) if rows is None else rows
        out = None
        if self._eval is self._eval_white:  # a whitened full wavelength frame: one call
            out = self._eval_white.linear_update(x_pred, P_pred, z, self.n_params, idx, R)
        if out is None:
            h, J = self._eval.linearise(x_pred[: self.n_params])
            out = linear_update(x_pred, P_pred, z, h, J, idx, R)
        mean, cov, K, C, y, nis, logdet, ok = out
        if not ok:
            raise np.linalg.LinAlgError("innovation covariance is not positive definite "
                                        "or the innovation is not finite")
        return Update(mean, cov, K, None, y, float(nis), float(logdet)), None, C

    def _condition(self, z, rows, R, limit):
        x_pred, P_pred = self._get_state()
        first, hH, first_cross = self._first_update(x_pred, P_pred, z, rows, R)
        # beyond the gate, judge the frame by its nonlinear NIS (below) rather than by the
        # linearisation at the prediction, which can be poor when the prediction is
        # uncertain (e.g. the curvature profile's kink at the load after a gap)
        rescue = math.isfinite(limit) and first.nis > limit
        n_iter = max(self.iterations, RESCUE_ITERATIONS) if rescue else self.iterations
        last = first
        if n_iter > 1:
            tol = self.step_tol

            def linearise(x):
                if x is x_pred and hH is not None:
                    return hH
                return self._linearise(x, rows)

            def converged(x_lin, upd: Update) -> bool:
                # the EKF relinearises at least once: never converged at the prediction
                return x_lin is not x_pred and bool(np.all(
                    np.abs(upd.mean - x_lin) <= tol * np.sqrt(np.maximum(np.diag(upd.cov), 0))))

            _, last, _, _ = iterated_condition(x_pred, P_pred, z, linearise, R,
                                               max_iter=n_iter, converged=converged,
                                               project=self.constraints.clip, first=first)
        self._set_state(last.mean, last.cov)
        nis = first.nis
        if rescue:
            nis = self._map_nis(z, rows, R, x_pred, P_pred, self.constraints.clip(last.mean))
        cross = first_cross if last is first and first_cross is not None \
            else last.gain @ last.S
        return Innovation(nis, first.logdet, last.gain, cross, last.y)

# --------------------------------------------------------------------------- UKF
def _identity_fx(x, dt):
    return x


def _guarded_ut(sigmas, Wm, Wc, noise_cov=None, mean_fn=None, residual_fn=None):
    """filterpy's unscented transform with a symmetric positive-definite result."""
    x, P = unscented_transform(sigmas, Wm, Wc, noise_cov, mean_fn, residual_fn)
    return x, guard_covariance(P)


class _BatchUKF(UnscentedKalmanFilter):
    """filterpy's UKF for a linear process x' = F x (F set before each predict) with a
    vectorised cross-covariance; measurement sigma points are precomputed in one
    batched call by :class:`UKFTracker` and handed over through ``hx``."""

    F: NDArray[np.float64]

    def compute_process_sigmas(self, dt, fx=None, **fx_args):
        sigmas = self.points_fn.sigma_points(self.x, self.P)
        self.sigmas_f = sigmas @ self.F.T

    def cross_variance(self, x, z, sigmas_f, sigmas_h):
        return ((sigmas_f - x) * self.Wc[:, None]).T @ (sigmas_h - z)


class UKFTracker(_KalmanTracker):
    """Unscented Kalman filter on filterpy's UnscentedKalmanFilter (Merwe sigma points).

    Parameters
    ----------
    model, process, prior_mean, prior_cov, gate, smooth, max_rejections,
    freeze_snr, reinitialise, t0
        As :class:`EKFTracker`.
    alpha, beta, kappa : float
        Merwe scaled sigma-point parameters; the 2n+1 points lie at ±alpha·sqrt(n + kappa)
        standard deviations. Default alpha = min(1, sqrt(3 / n)), beta = 2, kappa = 0:
        the points at ±sqrt(3) σ (Julier's n + κ = 3, which matches the Gaussian's fourth
        moment along each axis) for every state size; for n > 3 the central weight is
        negative and the covariance is guarded positive definite. A spread of ±sqrt(n) σ
        (alpha = 1) reaches far into the rod's nonlinearity for larger states — e.g.
        ±3.5 σ for two point loads with rates, where the broad prior of the first frames
        then gave innovations far beyond the gate and repeated re-acquisition.
    algebra : {"compiled", "filterpy"}
        Where a frame's prediction and update run: compiled
        (:func:`~fbgfilter.estimators.gaussian_compiled.predict_linear`,
        :func:`~fbgfilter.estimators.gaussian_compiled.merwe_sigma_points` and
        :func:`~fbgfilter.estimators.gaussian_compiled.unscented_update`, with filterpy's
        sigma-point weights; the default) or filterpy's ``UnscentedKalmanFilter``
        ``predict`` and ``update`` (the reference; the results agree to rounding). The
        process is linear, so the compiled prediction is F P Fᵀ + Q, which the unscented
        transform of the process reproduces exactly.
    """

    def __init__(self, *, model: Any, process: ProcessModel, prior_mean: ArrayLike,
                 prior_cov: ArrayLike, gate: float | None = DEFAULT_GATE,
                 alpha: float | None = None, beta: float = 2.0, kappa: float = 0.0,
                 smooth: bool = False, max_rejections: int | None = DEFAULT_MAX_REJECTIONS,
                 freeze_snr: float | None = DEFAULT_FREEZE_SNR,
                 reinitialise: Callable | None = None, t0: float | None = None,
                 algebra: str = "compiled") -> None:
        super().__init__(model=model, process=process, prior_mean=prior_mean,
                         prior_cov=prior_cov, gate=gate,
                         max_rejections=max_rejections, freeze_snr=freeze_snr,
                         reinitialise=reinitialise, t0=t0, smooth=smooth, algebra=algebra)
        if alpha is None:
            alpha = min(1.0, float(np.sqrt(3.0 / self.n_state)))
        if not (np.isfinite(alpha) and alpha > 0):
            raise ValueError(f"alpha must be positive, got {alpha!r}")
        if not (np.isfinite(beta) and np.isfinite(kappa)) or self.n_state + kappa <= 0:
            raise ValueError(f"beta and kappa must be finite with n_state + kappa > 0, got "
                             f"beta={beta!r}, kappa={kappa!r}")
        points = MerweScaledSigmaPoints(self.n_state, alpha=alpha, beta=beta, kappa=kappa)
        kf = _BatchUKF(dim_x=self.n_state, dim_z=self.n_meas, dt=0.0, hx=None,
                       fx=_identity_fx, points=points)
        kf.x = self.prior_mean.copy()
        kf.P = self.prior_cov.copy()
        kf.R = self.noise_cov
        kf.F = np.eye(self.n_state)
        self._kf = kf
        self._stale = True  # sigma points no longer match (x, P)
        # the compiled algebra: its state, filterpy's weights, and which sigma points
        # need a rod solve (θ first: the lower Cholesky factor's columns p..n-1 do not
        # move θ, so those points share the mean's measurement)
        self._x, self._P = kf.x, kf.P
        self._scale = float(points.alpha ** 2 * (self.n_state + points.kappa))  # λ + n
        n, p = self.n_state, self.n_params
        self._solved = np.concatenate([[0], np.arange(1, p + 1), np.arange(n + 1, n + p + 1)])
        src = np.zeros(2 * n + 1, dtype=np.int64)
        src[1:p + 1] = np.arange(1, p + 1)
        src[n + 1:n + p + 1] = np.arange(p + 1, 2 * p + 1)
        self._source = src
        # the lean frame's constant arguments (``_lean_frame``; compiled algebra only)
        self._lean = None
        if self._compiled:
            c = self.constraints
            blocks = self._force_blocks
            start = np.cumsum([0] + [b.size for b in blocks]).astype(np.int64)
            forces = (np.concatenate(blocks).astype(np.int64) if blocks
                      else np.zeros(0, dtype=np.int64), start,
                      0.0 if self.freeze_snr is None else self.freeze_snr)
            bounds = (np.asarray(c.index, dtype=np.int64),
                      np.ascontiguousarray(np.vstack([c.lower, c.upper, c.variance_cap]),
                                           dtype=float).reshape(3, -1))
            # the update's noise: R (curvature level) or the whitened frame's identity,
            # with its inverse diagonal and log|R| once; scratch for the sigma points
            R = self.noise_cov if self._reducer is None else self._reducer.whitened_noise
            w_diag, logdet_R = inverse_diagonal(R)
            k = R.shape[0]
            noise = (R, w_diag, float(logdet_R))
            points = (np.empty((2 * n + 1, n)), np.empty((self._solved.size, p)))
            self._lean = (self._solved.astype(np.int64), points, bounds, forces, src,
                          np.ascontiguousarray(kf.Wm), np.ascontiguousarray(kf.Wc), noise,
                          np.arange(k, dtype=np.int64))

    def _get_state(self):
        if self._compiled:
            return self._x, self._P
        return self._kf.x, self._kf.P

    def _advance(self, t: float, z: ArrayLike | None) -> dict:
        if self._lean is not None:
            rec = self._lean_frame(t, z)
            if rec is not None:
                return rec
        return super()._advance(t, z)

    def _lean_frame(self, t: float, z: ArrayLike | None) -> dict | None:
        """The frame of :meth:`SequentialTracker._advance` for the compiled algebra in
        two compiled calls around the measurement model
        (:func:`~.gaussian_compiled.unscented_frame_points`,
        :func:`~.gaussian_compiled.unscented_frame_update`) and the least Python, when it
        is a plain one: a later time, every row present, no bound on the prediction,
        the filter settled (no posterior check) and not lost. The update's outcome
        decides the rest: a frame within the gate whose posterior needs nothing more
        (every load's force significant, positive definite, inside the bounds) ends
        here; any other goes on as the general path would
        (:meth:`SequentialTracker._after_update`). Returns None, with nothing changed,
        for a frame that is not plain (the general path then takes it)."""
        last = self._t
        if last is None or z is None or (self._unsettled > 0 and self.posterior_check) \
                or (self.max_rejections is not None and self._n_gated >= self.max_rejections):
            return None
        t = float(t)
        zz = np.asarray(z, dtype=float)
        if not (t > last and math.isfinite(t)) or zz.shape != (self.n_meas,):
            return None  # (the general path raises)
        fq = self._fq_cache.get(t - last)
        F, Q = self._transition(t - last) if fq is None else fq
        solved, (sig, theta), bounds, forces, src, Wm, Wc, noise, idx = self._lean
        n = sig.shape[1]
        xp, Pp = np.empty(n), np.empty((n, n))
        status = unscented_frame_points(self._x, self._P, F, Q, self._scale, solved, *bounds,
                                        sig, theta, xp, Pp, zz)
        if status:  # a bound, an indefinite prediction or missing rows: the general path
            return None
        if self._reducer is None:
            ev, zu, chi2_perp, logdet_R = self._eval, zz, 0.0, 0.0
        else:  # a full wavelength frame: reduced and whitened (``_update``)
            white = self._reducer.whitened(zz, None, self.noise_cov)
            if white is None:
                return None
            zu, _, chi2_perp, logdet_R = white
            ev = self._eval_white
        self._t = t
        self._unsettled -= 1
        dof = self.n_meas
        rec = _frame_record(t, F, xp, Pp, xp, Pp, dof)
        try:
            Zu = ev.sigma_rows(theta)
        except ConvergenceError:
            return self._solver_failed(rec, xp, Pp)
        mean, cov = np.empty(n), np.empty((n, n))
        nis, logdet, ok, plain = unscented_frame_update(
            xp, Pp, sig, Zu, src, idx, zu, noise[0], Wm, Wc, *noise[1:], *forces, *bounds,
            mean, cov)
        if not ok:
            return self._solver_failed(rec, xp, Pp)
        self._x, self._P = mean, cov
        nis = float(nis) + chi2_perp
        logdet = float(logdet) + logdet_R
        thr = self._threshold(dof)
        if not (plain and nis <= thr):
            # the general path's update (the same numbers, with the gain and the
            # cross-covariance the rest of the frame may need)
            mean, cov, K, C, y = unscented_update(xp, Pp, sig, Zu, src, idx, zu, noise[0],
                                                  Wm, Wc)[:5]
            self._x, self._P = mean, cov
            return self._after_update(rec, t, zz, (zz, None, self.noise_cov), thr, False,
                                      Innovation(nis, logdet, K, C, y))
        self._n_gated = 0
        rec["nis"], rec["logdet"] = nis, logdet
        # within the gate the robust log-likelihood is the Gaussian one (log_likelihood)
        rec["robust_log_likelihood"] = rec["log_likelihood"] = \
            -0.5 * (nis + logdet + dof * _LOG2PI)
        rec["x"], rec["P"] = mean, cov
        return rec

    def _set_state(self, x, P) -> None:
        if self._compiled:
            self._x, self._P = x, P
            return
        self._kf.x = x
        self._kf.P = P
        self._stale = True

    def _predict(self, F, Q) -> None:
        if self._compiled:
            self._x, self._P = predict_linear(self._x, self._P, F, Q)
            return
        kf = self._kf
        kf.F = F
        kf.Q = Q
        kf.predict(UT=_guarded_ut)  # leaves sigma points drawn from the prediction
        self._stale = False

    def _sigma_measurements(self, sig: NDArray[np.float64]) -> NDArray[np.float64]:
        """h at every sigma point, (2n+1, m), in one batched rod call."""
        p = self.n_params
        th = sig[:, :p]
        moved = np.flatnonzero(np.any(th[1:] != th[0], axis=1)) + 1
        if moved.size == th.shape[0] - 1:
            return self._eval.sigma_points(th).z
        idx = np.concatenate([[0], moved])
        zs = self._eval.sigma_points(th[idx]).z
        out = np.broadcast_to(zs[0], (th.shape[0], zs.shape[1])).copy()
        out[moved] = zs[1:]
        return out

    def _sigma_points(self) -> NDArray[np.float64]:
        """Sigma points of the current state (2n+1, n); a covariance that is not
        positive definite is guarded first (as filterpy's prediction here)."""
        sig, ok = merwe_sigma_points(self._x, self._P, self._scale)
        if not ok:
            self._P = guard_covariance(self._P)
            sig, ok = merwe_sigma_points(self._x, self._P, self._scale)
            if not ok:
                raise np.linalg.LinAlgError("state covariance is not positive definite")
        return sig

    def _condition(self, z, rows, R, limit):
        if self._compiled:
            sig = self._sigma_points()
            Zu = self._eval.sigma_rows(sig[self._solved, : self.n_params])
            idx = _all_rows(self._row_index, z.size) if rows is None else rows
            mean, cov, K, C, y, nis, logdet, ok = unscented_update(
                self._x, self._P, sig, Zu, self._source, idx, z, R, self._kf.Wm,
                self._kf.Wc)
            if not ok:
                raise np.linalg.LinAlgError("innovation covariance is not positive "
                                            "definite or the innovation is not finite")
            self._x, self._P = mean, cov
            return Innovation(float(nis), float(logdet), K, C, y)
        kf = self._kf
        if self._stale:
            kf.sigmas_f = kf.points_fn.sigma_points(kf.x, kf.P)
            self._stale = False
        Zs = self._sigma_measurements(kf.sigmas_f)
        if rows is not None:
            Zs = Zs[:, rows]
        it = iter(Zs)
        kf.update(z, R=R, hx=lambda _s: next(it))
        self._stale = True
        nis, logdet = innovation_statistics(kf.y, kf.S, kf.SI)
        return Innovation(nis, logdet, kf.K, kf.K @ kf.S, kf.y)
