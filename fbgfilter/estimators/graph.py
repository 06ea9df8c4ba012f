"""Factor-graph load tracking with gtsam: batch smoothing, iSAM2 and fixed-lag smoothing.

This is the only module of the project that imports gtsam. Every estimator builds the
same graph over a recording of T frames:

* one vector variable x_k = θ_k (random walk) or (θ_k, θ̇_k) (constant velocity) per
  frame, keyed ``gtsam.symbol("x", k)``;
* a prior ``PriorFactorVector`` N(prior_mean, prior_cov) on x_0;
* a process factor between consecutive frames: ``BetweenFactorVector`` (zero mean,
  covariance Q(dt)) for the random walk; for constant velocity the linear residual
  x_{k+1} − F(dt) x_k is a pre-whitened ``JacobianFactor`` wrapped in a
  ``LinearContainerFactor`` (C++; exact because the dynamics are linear);
* one ``CustomFactor`` per frame for the rod measurement, with the residual
  h(θ_k)[rows] − z_k[rows] over the finite rows only (a frame whose rows are all NaN
  is a dropped frame and gets no factor) and the exact Jacobian of the measurement
  model; by default with a Huber loss on each whitened row (gtsam's ``Scalar``
  reweighting, threshold ``DEFAULT_ROBUST``), so that one bad value is downweighted
  without losing the rest of the frame.

Performance. The rod is solved once per frame and linearisation point, h and H
together, warm-started from the frame's previous base moment. gtsam passes a
CustomFactor the whole ``Values``; when those Values are owned by C++ (inside
``LevenbergMarquardtOptimizer`` or iSAM2), pybind11 copies all of them into Python
on every factor call, O(T) per call. Hence the batch smoother runs its own
Levenberg–Marquardt loop on Python-owned Values (gtsam still linearises, solves and
computes ``Marginals``), and lets one cache miss evaluate all frames in one batched
rod call; the online trackers keep a Python view of iSAM2's linearisation point so
that it reaches the factors without a copy.

Locations must stay on the rod. The measurement model clips θ into the load model's
bounds; a clipped parameter has a zero derivative, so a state that left the box would
never be pulled back. The factor therefore extends h linearly outside the box,
h(θ) ≈ h(c) + H(c)(θ − c) with c = clip(θ) and H(c) the derivative from inside, and the
reported means are clipped.

The EKF that seeds the batch smoother and chooses iSAM2's linearisation points is the
Gaussian core's (:mod:`fbgfilter.estimators.gaussian`), as are the NIS and the innovation
log-likelihood of each step.

Every estimator is built like the Kalman trackers,
``Estimator(*, model, process, prior_mean, prior_cov, <options>)``, with R from
``model.noise_cov``. They only use this duck-typed interface of the measurement model:
``evaluate(theta (B, n), jacobian=bool, initial_moment=(B, 3) or None)`` returning an
object with ``z`` (B, m), ``jacobian`` (B, m, n) and ``base_moment`` (B, 3), and the
attributes ``n_meas``, ``n_params``, ``names``, ``noise_cov`` (R, (m, m)) and
``load_model`` (a ``LoadModel`` whose ``bounds()`` cover the first
``load_model.n_params`` entries of θ).
"""

from __future__ import annotations

import threading
import time as _time
from functools import partial
from typing import Any, Sequence

import gtsam
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..estimate import Estimate, EstimateSeries
from ..rod import ConvergenceError
from ..process import ProcessModel
from .._validate import check_covariance
from .._validate import check_times as _check_times
from .gaussian import (innovation_statistics, iterated_condition, log_likelihood, predict,
                       rts_smooth)
from .sequential import DEFAULT_MAX_REJECTIONS, model_noise_cov, state_names

__all__ = ["GraphSmoother", "ISAM2Tracker", "FixedLagTracker"]

#: frames whose mean Huber weight over their rows falls below this are reported rejected
REJECT_WEIGHT = 0.5

#: Every elimination (iSAM2, the fixed-lag smoother, the batch smoother's steps and its
#: marginals) factorises the whitened Jacobian by QR, never the information matrix by
#: Cholesky. A tuned process noise can be ~1e-15 of a prior variance on the same
#: component (a load that does not move drives the location factor to the tuner's bound;
#: the rate prior is wide): the information matrix then spans more than double
#: precision and Cholesky meets a zero or negative pivot ("Indeterminate linear system
#: ... x0", issue 12), while QR needs only the square root of that range.
FACTORIZATION = "QR"


#: Huber threshold of every factor graph unless told otherwise (``robust=None``), in
#: standard deviations of a whitened measurement row; a row beyond it gets the weight
#: k / |r|. Measured (benchmarks/bench_graph.py, docs/estimators.md): on clean data 3.0
#: costs nothing (force RMSE within 0.3 % of the Gaussian smoother's; 1.345 costs 3 %);
#: under 1 % outlier values of 25–100 σ the smoother's force RMSE falls from 0.6 % to
#: 0.09 % of the largest force and its 95 % coverage rises from 48 % to 97 % (1.345:
#: 98.5 %, over-covering, because it also down-weights ~18 % of the good rows).
DEFAULT_ROBUST = 3.0

#: a frame disagrees when more than this fraction of its rows would be down-weighted
#: after its (robust) update. Gross errors are a minority of a frame's values: a
#: disagreeing frame is a corrupted one and is gated (no measurement factor, as the
#: Kalman filters' NIS gate) — unless it follows ``LOST_FRAMES`` − 1 disagreeing frames
#: with data: then the track is off (the Kalman filters' "track lost") and the frame
#: gets Gaussian rows to pull it back.
MAJORITY = 0.5
LOST_FRAMES = DEFAULT_MAX_REJECTIONS

#: a row counts as down-weighted when its Huber weight is below this: its whitened
#: residual exceeds k / DOWNWEIGHT = 4 k (12 σ at the default), which a Gaussian row
#: practically never does — the count is of gross errors, not of noise
DOWNWEIGHT = 0.25


#: a frame gets the weak location prior (``_GraphProblem.location_factor``) when a
#: load's filtered location σ exceeds this fraction of the prior's σ (L/√12): there the
#: prior carries at least 1/9 of the location's information, elsewhere it would only
#: bias an observed location towards the middle of the rod
LOCATION_PRIOR_FRACTION = 1.0 / 3.0


def robust_threshold(robust: float | bool | None) -> float | None:
    """The Huber threshold of a factor graph from its ``robust`` option.

    None: :data:`DEFAULT_ROBUST`; False or 0: no robust loss (Gaussian rows, returns
    None); a positive number: that threshold (whitened standard deviations).
    """
    if robust is None:
        return DEFAULT_ROBUST
    if robust is False or (not isinstance(robust, bool) and robust == 0):
        return None
    if robust is True:
        raise ValueError("robust=True is ambiguous: pass None for the default Huber threshold "
                         f"({DEFAULT_ROBUST}), a positive threshold, or False to switch it off")
    try:
        k = float(robust)
    except (TypeError, ValueError):
        raise ValueError(f"robust must be a positive Huber threshold, None (default "
                         f"{DEFAULT_ROBUST}) or False (off), got {robust!r}") from None
    if not (np.isfinite(k) and k > 0):
        raise ValueError(f"robust must be a positive Huber threshold, None (default "
                         f"{DEFAULT_ROBUST}) or False (off), got {robust!r}")
    return k


def _key(k: int) -> int:
    return gtsam.symbol("x", k)


# --------------------------------------------------------------------------- checks
def _finite_array(name: str, value: ArrayLike, shape: tuple[int, ...]) -> NDArray[np.float64]:
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (NaN or inf found)")
    return arr


def _check_measurements(name: str, value: ArrayLike, shape: tuple[int, ...]) -> NDArray[np.float64]:
    z = np.asarray(value, dtype=float)
    if z.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {z.shape}")
    if np.any(np.isinf(z)):
        raise ValueError(f"{name} must not contain inf (use NaN for missing rows)")
    return z


def _symmetrise(P: NDArray[np.float64]) -> NDArray[np.float64]:
    return 0.5 * (P + np.swapaxes(P, -1, -2))


# --------------------------------------------------------------------------- model adapter
class _Evaluator:
    """Evaluates the measurement model for frames, caching per frame the last θ, h, H
    and the rod's base moment (warm start of the next solve of that frame).

    In batch mode a cache miss evaluates every registered frame whose θ in the given
    ``gtsam.Values`` changed, in one batched call: Levenberg–Marquardt and
    ``Marginals`` visit every factor at the same Values, so one compiled call serves
    them all.
    """

    def __init__(self, model: Any, lo: NDArray[np.float64], hi: NDArray[np.float64],
                 batch: bool) -> None:
        self.model = model
        self.n = int(model.n_params)
        self.lo, self.hi = lo, hi
        self.batch = batch
        self.n_evaluations = 0
        self._cache: dict[int, tuple] = {}
        self._frames: dict[int, int] = {}  # frame -> key, frames with a measurement factor
        self._lock = threading.Lock()
        # per frame (n,): a cached solve is reused, to first order, while θ stays within
        # this of the θ it was solved at (0: exact)
        self.reuse_tolerance: NDArray[np.float64] | None = None  # (T, n) in batch mode

    def register(self, frame: int) -> None:
        self._frames[frame] = _key(frame)

    def forget(self, frame: int) -> None:
        self._frames.pop(frame, None)
        self._cache.pop(frame, None)

    def _warm(self, frame: int) -> NDArray[np.float64] | None:
        for f in (frame, frame - 1, frame + 1):
            entry = self._cache.get(f)
            if entry is not None:
                return entry[4]
        return None

    def _solve(self, thc: NDArray[np.float64], m0: NDArray[np.float64] | None):
        self.n_evaluations += thc.shape[0]
        return self.model.evaluate(thc, jacobian=True, initial_moment=m0)

    def _solve_one(self, frame: int, theta, thc, m0):
        for start in ((None,) if m0 is None else (m0[None, :], None)):
            try:
                ev = self._solve(thc[None, :], start)
                return ev.z[0], ev.jacobian[0], ev.base_moment[0]
            except ConvergenceError as err:
                error = err
        raise ConvergenceError(f"measurement model failed at frame {frame}, theta={theta}: "
                               f"{error}") from error

    def evaluate(self, frames: Sequence[int], thetas: NDArray[np.float64]) -> None:
        """Evaluate h and H at θ (B, n) for the given frames and store them."""
        thetas = np.atleast_2d(thetas)
        thc = np.clip(thetas, self.lo, self.hi)
        warm = [self._warm(f) for f in frames]
        groups = [[i for i, w in enumerate(warm) if w is not None],
                  [i for i, w in enumerate(warm) if w is None]]
        for g, idx in enumerate(groups):
            if not idx:
                continue
            m0 = np.array([warm[i] for i in idx]) if g == 0 else None
            try:
                ev = self._solve(thc[idx], m0)
                results = [(ev.z[j], ev.jacobian[j], ev.base_moment[j]) for j in range(len(idx))]
            except ConvergenceError:
                # one bad load set fails the whole batch: retry one by one, then cold
                results = [self._solve_one(frames[i], thetas[i], thc[i], warm[i]) for i in idx]
            for i, (z, H, m0i) in zip(idx, results):
                self._cache[frames[i]] = (thetas[i].copy(), thc[i], np.asarray(z, float),
                                          np.asarray(H, float), np.asarray(m0i, float).copy())

    def _usable(self, frame: int, entry: tuple | None, theta: NDArray[np.float64]) -> bool:
        if entry is None:
            return False
        if self.reuse_tolerance is None:
            return np.array_equal(entry[0], theta)
        return bool(np.all(np.abs(theta - entry[0]) <= self.reuse_tolerance[frame]))

    def _prefetch(self, values: gtsam.Values) -> None:
        frames, thetas = [], []
        for f, key in self._frames.items():
            if not values.exists(key):
                continue
            th = values.atVector(key)[: self.n]
            if not self._usable(f, self._cache.get(f), th):
                frames.append(f)
                thetas.append(th)
        if frames:
            self.evaluate(frames, np.array(thetas))

    def at(self, frame: int, theta: NDArray[np.float64],
           values: gtsam.Values | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """h (m,) and H (m, n) at θ, extended linearly outside the bounds."""
        with self._lock:
            entry = self._cache.get(frame)
            if not self._usable(frame, entry, theta):
                if self.batch and values is not None:
                    self._prefetch(values)
                entry = self._cache.get(frame)
                if not self._usable(frame, entry, theta):
                    self.evaluate([frame], theta[None, :])
                    entry = self._cache[frame]
        _, thc, z, H, _ = entry
        if np.array_equal(theta, thc):
            return z, H
        return z + H @ (theta - thc), H

    def linearised(self, frame: int, theta: NDArray[np.float64]) -> NDArray[np.float64]:
        """h at θ (m,) from the frame's last evaluation, to first order (no new solve)."""
        th, thc, z, H, _ = self._cache[frame]
        return z + H @ (theta - thc)


def _measurement_error(ev: _Evaluator, frame: int, key: int, rows: NDArray[np.int64],
                       z_rows: NDArray[np.float64], n_state: int,
                       this: gtsam.CustomFactor, values: gtsam.Values,
                       jacobians: list | None) -> NDArray[np.float64]:
    """Residual h(θ_k)[rows] − z_k[rows] of one frame; fills the exact Jacobian when asked."""
    x = values.atVector(key)
    h, H = ev.at(frame, x[: ev.n], values)
    if jacobians is not None:
        if n_state == ev.n:
            jacobians[0] = H[rows]
        else:  # constant velocity: no dependence on the rates
            J = np.zeros((rows.size, n_state))
            J[:, : ev.n] = H[rows]
            jacobians[0] = J
    return h[rows] - z_rows


# --------------------------------------------------------------------------- graph pieces
class _GraphProblem:
    """Validated problem definition shared by the three estimators."""

    def __init__(self, model: Any, process: ProcessModel, prior_mean: ArrayLike,
                 prior_cov: ArrayLike, robust: float | bool | None) -> None:
        if not isinstance(process, ProcessModel):
            raise ValueError(f"process must be a ProcessModel, got {type(process).__name__}")
        n = int(model.n_params)
        m = int(model.n_meas)
        if process.n_params != n:
            raise ValueError(f"process has {process.n_params} parameters but the model has {n} "
                             f"({tuple(model.names)})")
        ns = process.n_state
        self.model = model
        self.process = process
        self.n, self.m, self.n_state = n, m, ns
        self.prior_mean = _finite_array("prior_mean", prior_mean, (ns,))
        self.prior_cov = check_covariance("prior_cov", prior_cov, ns)
        self.noise_cov = model_noise_cov(model)
        self.robust = robust_threshold(robust)
        self.names = state_names(model.names, process)
        self.load_model = model.load_model
        lo = np.full(n, -np.inf)
        hi = np.full(n, np.inf)
        k = int(getattr(self.load_model, "n_params", 0))
        if k:
            blo, bhi = self.load_model.bounds()
            lo[:k], hi[:k] = blo, bhi
        self.lo, self.hi = lo, hi
        self._noise_full = self._base_noise(np.arange(m))
        # the weak prior of every frame's locations (see location_factor)
        loc = (np.asarray(self.load_model.location_index(), dtype=np.int64) if k
               else np.zeros(0, np.int64))
        loc = loc[np.isfinite(lo[loc]) & np.isfinite(hi[loc])]
        self._loc = loc
        self._loc_mean = 0.5 * (lo[loc] + hi[loc])
        self._loc_std = (hi[loc] - lo[loc]) / np.sqrt(12.0)

    # ---------------------------------------------------------------- noise models
    def _base_noise(self, rows: NDArray[np.int64]) -> gtsam.noiseModel.Base:
        R = self.noise_cov[np.ix_(rows, rows)]
        if np.count_nonzero(R - np.diag(np.diag(R))) == 0:
            return gtsam.noiseModel.Diagonal.Sigmas(np.sqrt(np.diag(R)))
        return gtsam.noiseModel.Gaussian.Covariance(R)

    def measurement_noise(self, rows: NDArray[np.int64], robust: bool = True):
        """(noise model given to the factor, its Gaussian base, Huber threshold or None);
        ``robust=False``: Gaussian rows for this frame whatever the problem's setting."""
        base = self._noise_full if rows.size == self.m else self._base_noise(rows)
        if self.robust is None or not robust:
            return base, base, None
        # Scalar scheme: Huber on each whitened row, so that one bad grating is
        # downweighted without discarding the rest of the frame
        huber = gtsam.noiseModel.mEstimator.Huber
        noise = gtsam.noiseModel.Robust.Create(
            huber.Create(self.robust, huber.ReweightScheme.Scalar), base)
        return noise, base, self.robust

    # ---------------------------------------------------------------- factors
    def prior_factor(self) -> gtsam.NonlinearFactor:
        return gtsam.PriorFactorVector(_key(0), self.prior_mean,
                                       gtsam.noiseModel.Gaussian.Covariance(self.prior_cov))

    def needs_location_prior(self, P: NDArray[np.float64]) -> bool:
        """Whether a frame whose filtered covariance is P (n_state, n_state) gets the
        weak location prior of :meth:`location_factor`: where some load's location is
        known to no better than ``LOCATION_PRIOR_FRACTION`` of the prior's own standard
        deviation (its force is too small to locate it)."""
        if self._loc.size == 0:
            return False
        sd = np.sqrt(np.maximum(np.diag(P)[self._loc], 0.0))
        return bool(np.any(~np.isfinite(sd) | (sd > LOCATION_PRIOR_FRACTION * self._loc_std)))

    def location_factor(self, k: int) -> gtsam.NonlinearFactor | None:
        """A weak prior on frame k's load locations: the mean and standard deviation of
        a location uniform over the rod (L/2, L/√12), or None without locations.

        While a load's force is zero its location is unobservable and, with a tuned
        (loose) process noise, free to drift to the base, where the measurement's
        Jacobian vanishes: the track could not come back when the load reappears. The
        prior holds it near the middle of the rod instead. It is added only to frames
        where the location is that poorly known (:meth:`needs_location_prior`, decided
        on the filtered covariance): on every frame it would pull an observed location
        towards the middle by (σ₁ / (L/√12))² of its offset, σ₁ one frame's location
        σ (2–3 mm on a 3-grating needle with a tip load, several reported σ of the
        smoothed track), and add rows the fit's χ² does not expect."""
        if self._loc.size == 0:
            return None
        A = np.zeros((self._loc.size, self.n_state))
        A[np.arange(self._loc.size), self._loc] = 1.0 / self._loc_std
        jf = gtsam.JacobianFactor(_key(k), A, self._loc_mean / self._loc_std,
                                  gtsam.noiseModel.Unit.Create(self._loc.size))
        zero = gtsam.Values()
        zero.insert(_key(k), np.zeros(self.n_state))
        return gtsam.LinearContainerFactor(jf, zero)  # linear: exact about any point

    def process_factor(self, k: int, dt: float) -> gtsam.NonlinearFactor:
        """Factor between x_{k-1} and x_k for a step of dt seconds."""
        Q = self.process.noise(dt)
        if self.process.kind == "random_walk":
            return gtsam.BetweenFactorVector(_key(k - 1), _key(k), np.zeros(self.n_state),
                                             gtsam.noiseModel.Diagonal.Variances(np.diag(Q)))
        F = self.process.transition(dt)
        Li = np.linalg.inv(np.linalg.cholesky(Q))  # whitening: Li Q Liᵀ = I
        jf = gtsam.JacobianFactor(_key(k - 1), -Li @ F, _key(k), Li, np.zeros(self.n_state),
                                  gtsam.noiseModel.Unit.Create(self.n_state))
        zero = gtsam.Values()
        zero.insert(_key(k - 1), np.zeros(self.n_state))
        zero.insert(_key(k), np.zeros(self.n_state))
        # linearised about zero, the container's error is exactly ‖Li (x_k − F x_{k−1})‖²
        return gtsam.LinearContainerFactor(jf, zero)

    def measurement_factor(self, ev: _Evaluator, k: int, z: NDArray[np.float64],
                           robust: bool = True):
        """(CustomFactor, rows, base noise, Huber k) for frame k, or None for a dropped frame."""
        rows = np.flatnonzero(np.isfinite(z))
        if rows.size == 0:
            return None
        noise, base, hk = self.measurement_noise(rows, robust)
        ev.register(k)
        fn = partial(_measurement_error, ev, k, _key(k), rows, z[rows].copy(), self.n_state)
        return gtsam.CustomFactor(noise, [_key(k)], fn), rows, base, hk

    # ---------------------------------------------------------------- helpers
    def clip_mean(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        out = np.array(x, dtype=float)
        out[..., : self.n] = np.clip(out[..., : self.n], self.lo, self.hi)
        return out

    def state_jacobian(self, H: NDArray[np.float64]) -> NDArray[np.float64]:
        if self.n_state == self.n:
            return H
        J = np.zeros((H.shape[0], self.n_state))
        J[:, : self.n] = H
        return J

    def robust_weight(self, base, hk: float | None, e: NDArray[np.float64]) -> tuple[float, int]:
        """(mean Huber weight of a frame's whitened rows at residual e, number of rows
        with a weight below ``DOWNWEIGHT``); (1.0, 0) without a robust loss."""
        if hk is None:
            return 1.0, 0
        r = np.abs(base.whiten(e))
        w = np.minimum(1.0, hk / np.maximum(r, 1e-300))
        return float(np.mean(w)), int(np.count_nonzero(w < DOWNWEIGHT))

    def innovation(self, ev: _Evaluator, k: int, z: NDArray[np.float64],
                   x_pred: NDArray[np.float64], P_pred: NDArray[np.float64]):
        """Statistics of the linearised innovation at the prediction: (NIS,
        log-likelihood), or None for a dropped frame (caches h, H at the prediction)."""
        rows = np.flatnonzero(np.isfinite(z))
        if rows.size == 0:
            return None
        h, H = ev.at(k, x_pred[: self.n])
        Hs = self.state_jacobian(H[rows])
        S = _symmetrise(Hs @ P_pred @ Hs.T + self.noise_cov[np.ix_(rows, rows)])
        nis, logdet = innovation_statistics(z[rows] - h[rows], S)
        return nis, log_likelihood(nis, logdet, rows.size)

    def disagrees(self, ev: _Evaluator, k: int, z: NDArray[np.float64],
                  x: NDArray[np.float64]) -> bool:
        """Whether most of frame k's rows would be down-weighted at state x (to first
        order about the frame's last evaluation): then the frame is not a few gross
        errors but the track is off (e.g. a load that reappears where the location
        drifted while it was absent), and a robust loss would keep it off."""
        if self.robust is None:
            return False
        rows = np.flatnonzero(np.isfinite(z))
        if rows.size == 0:
            return False
        h = ev.linearised(k, np.clip(x[: self.n], self.lo, self.hi))
        r = np.abs(self._base_noise(rows).whiten(h[rows] - z[rows]))
        return bool(np.count_nonzero(r > self.robust / DOWNWEIGHT) > MAJORITY * rows.size)

    def iterated_update(self, ev: _Evaluator, k: int, z: NDArray[np.float64],
                        x_pred: NDArray[np.float64], P_pred: NDArray[np.float64],
                        tol: NDArray[np.float64], max_iter: int, robust: bool = True):
        """Iterated EKF update of frame k (the core's ``iterated_condition``: Gauss–Newton
        on prediction + measurement, with Huber IRLS weights when robust).

        Returns
        -------
        x_lin : the last linearisation point (evaluated, so its h and H are cached)
        x_post, P_post : the update linearised at x_lin (mean clipped onto the rod)
        Iterations stop once the update moves less than ``tol`` (per component) from
        x_lin, or after ``max_iter`` evaluations. A dropped frame returns the prediction.
        """
        rows = np.flatnonzero(np.isfinite(z))
        if rows.size == 0:
            return x_pred, x_pred, P_pred
        R = self.noise_cov[np.ix_(rows, rows)]

        def linearise(x):
            h, H = ev.at(k, x[: self.n])
            return h[rows], self.state_jacobian(H[rows])

        held: list = [None, None]  # the last mean projected and its projection

        def project(x):
            if x is not held[0]:
                held[0], held[1] = x, self.clip_mean(x)
            return held[1]

        def converged(x_lin, upd) -> bool:
            return bool(np.all(np.abs(project(upd.mean) - x_lin) <= tol))

        # the innovation statistics are taken at the prediction (``innovation``): the
        # updates here need neither log|S| nor the Joseph form
        _, last, x_lin, _ = iterated_condition(x_pred, P_pred, z[rows], linearise, R,
                                               max_iter=max_iter, converged=converged,
                                               project=project,
                                               robust=self.robust if robust else None,
                                               joseph=False, statistics=False)
        return x_lin, project(last.mean), _symmetrise(last.cov)


# --------------------------------------------------------------------------- batch
def _levenberg_marquardt(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values,
                         ev: _Evaluator, T: int, n_state: int, max_iterations: int,
                         step_tolerance: float):
    """Levenberg–Marquardt with Marquardt's diagonal scaling on a chain of T states.

    Converged when an accepted step is below ``step_tolerance`` in every component,
    measured in units of 1/sqrt(information diagonal) (a conditional standard deviation).
    A frame's rod solve is reused to first order while its θ stays within a tenth of
    that tolerance of where it was solved (like iSAM2's relinearisation threshold), so
    late iterations re-solve only the frames that still move.

    Written around gtsam's linearisation and sparse solver instead of
    ``gtsam.LevenbergMarquardtOptimizer`` because that optimizer evaluates factors on
    Values owned by C++, which pybind11 copies into Python for every CustomFactor call
    (O(T) per call, O(T²) per iteration: ~2.4 ms per call at T = 10,000). Values created
    in Python (``retract`` here) reach the factors without a copy.

    Returns
    -------
    values, initial error, final error, iterations, converged
    """
    keys = [_key(k) for k in range(T)]
    error = initial_error = graph.error(values)
    unit = gtsam.noiseModel.Unit.Create(n_state)
    zeros = np.zeros(n_state)
    lam = 1e-4
    iterations = 0
    for _ in range(max_iterations):
        gfg = graph.linearize(values)
        sj = gfg.sparseJacobian_()  # (3, nnz): 1-based row, column, value (b column last)
        cols = sj[1].astype(np.int64) - 1
        keep = cols < T * n_state
        diag = np.bincount(cols[keep], weights=sj[2][keep] ** 2, minlength=T * n_state)
        diag = np.maximum(diag, 1e-12 * diag.max()).reshape(T, n_state)
        ev.reuse_tolerance = 0.1 * step_tolerance / np.sqrt(diag[:, : ev.n])
        lin_error0 = gfg.error(gtsam.VectorValues.Zero(values.zeroVectors()))
        while True:
            damped = gfg.clone()
            for k in range(T):
                damped.add(gtsam.JacobianFactor(keys[k], np.diag(np.sqrt(lam * diag[k])), zeros,
                                                unit))
            try:
                delta = damped.optimize(gtsam.EliminateQR)  # see FACTORIZATION
            except RuntimeError:  # gtsam's IndeterminateSystemException: damp more
                trial_error = np.inf
            else:
                trial = values.retract(delta)
                trial_error = graph.error(trial)
                predicted = lin_error0 - gfg.error(delta)
            if np.isfinite(trial_error) and trial_error <= error:
                rho = (error - trial_error) / predicted if predicted > 0 else 0.0
                lam *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)  # Nielsen's update
                break
            lam *= 10.0
            if lam > 1e12:
                return values, initial_error, error, iterations, True  # no descent left
        iterations += 1
        step = np.array([delta.at(key) for key in keys]) * np.sqrt(diag)
        values, error = trial, trial_error
        if np.max(np.abs(step)) <= step_tolerance:
            return values, initial_error, error, iterations, True
    return values, initial_error, error, iterations, False


class GraphSmoother:
    """Batch MAP smoothing of a recording: Levenberg–Marquardt on the gtsam factor graph.

    Parameters
    ----------
    model : MeasurementModel (or an object with the same interface, see module docstring)
        With ``noise_cov``, the measurement noise covariance R (m, m).
    process : ProcessModel
        Random walk (state θ) or constant velocity (state (θ, θ̇)).
    prior_mean : (n_state,) array_like
        Prior mean of the first frame's state.
    prior_cov : (n_state, n_state) array_like
        Prior covariance of the first frame's state.
    robust : float, False or None
        Huber threshold k, in standard deviations of a whitened measurement row: each
        row whose whitened residual r exceeds k gets the weight k / |r|. None (default):
        ``DEFAULT_ROBUST`` = 3.0; False or 0: Gaussian rows. A row whose weight at the
        estimate is below ``DOWNWEIGHT`` (|r| > 4 k) is counted in the diagnostics
        "downweighted" (total) and "downweighted_rows" (per frame); a frame whose mean
        row weight is below ``REJECT_WEIGHT`` is reported as rejected.
    max_iterations : int
        Levenberg–Marquardt iteration limit.
    step_tolerance : float
        Converged when a step moves no state component by more than this many
        (conditional) standard deviations.

    Notes
    -----
    The initial trajectory (unless given) comes from a forward extended Kalman filter
    with a Rauch–Tung–Striebel backward pass on its linearisations, so that
    Levenberg–Marquardt starts near the optimum and needs few iterations. Per-frame
    covariances are the marginals of the Gauss–Newton information at the optimum
    (``gtsam.Marginals``).
    """

    def __init__(self, *, model: Any, process: ProcessModel, prior_mean: ArrayLike,
                 prior_cov: ArrayLike, robust: float | bool | None = None,
                 max_iterations: int = 50, step_tolerance: float = 1e-2) -> None:
        if int(max_iterations) != max_iterations or max_iterations < 1:
            raise ValueError(f"max_iterations must be a positive integer, got {max_iterations}")
        if not (np.isfinite(step_tolerance) and step_tolerance > 0):
            raise ValueError(f"step_tolerance must be positive, got {step_tolerance}")
        self._p = _GraphProblem(model, process, prior_mean, prior_cov, robust)
        self.max_iterations = int(max_iterations)
        self.step_tolerance = float(step_tolerance)

    @property
    def names(self) -> tuple[str, ...]:
        return self._p.names

    def _initial_trajectory(self, ev: _Evaluator, t: NDArray[np.float64],
                            Z: NDArray[np.float64]):
        """Forward EKF (first frame iterated) + RTS backward pass: the trajectory
        (T, n_state) and the frames (T,) bool updated with Gaussian rows, which keep
        them in the graph: those ending a run of ``LOST_FRAMES`` or more disagreeing
        frames (``_GraphProblem.disagrees``)."""
        p = self._p
        T, ns = t.size, p.n_state
        xf = np.zeros((T, ns))
        Pf = np.zeros((T, ns, ns))
        xp = np.zeros((T, ns))
        Pp = np.zeros((T, ns, ns))
        Fs = np.zeros((T, ns, ns))
        x, P = p.prior_mean.copy(), p.prior_cov.copy()
        off = np.zeros(T, bool)
        gated = np.zeros(T, bool)
        disagreeing = 0
        for k in range(T):
            if k:
                dt = t[k] - t[k - 1]
                Fs[k] = p.process.transition(dt)
                x, P = predict(x, P, Fs[k], p.process.noise(dt))
            xp[k], Pp[k] = x, P
            # the first frame is iterated: its prior may be far from the measurement
            tol = 1e-3 * np.sqrt(np.diag(P))
            args = (ev, k, Z[k], x, P, tol, 10 if k == 0 else 1)
            _, x, P = p.iterated_update(*args)
            if np.any(np.isfinite(Z[k])):
                disagreeing = disagreeing + 1 if p.disagrees(ev, k, Z[k], x) else 0
                if disagreeing >= LOST_FRAMES:
                    off[k] = True
                    _, x, P = p.iterated_update(*args, robust=False)
                elif disagreeing:  # a corrupted frame: gated, as the Kalman filters do
                    gated[k] = True
                    x, P = xp[k], Pp[k]
            xf[k], Pf[k] = x, P
        xs, _ = rts_smooth(xf, Pf, xp, Pp, Fs)
        prior = np.array([p.needs_location_prior(Pf[k]) for k in range(T)], dtype=bool)
        return p.clip_mean(xs), off, gated, prior

    def run(self, times: ArrayLike, measurements: ArrayLike,
            initial: ArrayLike | None = None) -> EstimateSeries:
        """Smooth a recording.

        Parameters
        ----------
        times : (T,) s, strictly increasing
        measurements : (T, m)
            Measurement vectors; NaN marks a missing row, an all-NaN row a dropped frame.
        initial : (T, n_state), optional
            Initial trajectory for Levenberg–Marquardt (default: EKF + RTS pass).

        Returns
        -------
        EstimateSeries
            Smoothed means (locations clipped onto the rod) and marginal covariances;
            ``rejected`` marks dropped frames and frames with a robust weight below
            ``REJECT_WEIGHT``; ``nis`` is NaN, ``log_likelihood`` NaN. Diagnostics:
            "iterations" (Levenberg–Marquardt), "initial_error", "final_error" (cost),
            "n_evaluations" (model evaluations), "robust_weight" (T,), "robust" (the Huber
            threshold, None when off), "downweighted" (rows with a weight below
            ``DOWNWEIGHT``) and "downweighted_rows" (T,) per frame, "robust_off" (T,)
            bool (frames given Gaussian rows: the seeding pass met ``LOST_FRAMES`` or more
            consecutive frames in which more than ``MAJORITY`` of the rows disagreed),
            "seconds" and its
            parts "seconds_initial", "seconds_optimize", "seconds_marginals".
        """
        p = self._p
        t = _check_times(times)
        T = t.size
        Z = _check_measurements("measurements", measurements, (T, p.m))
        start = _time.perf_counter()
        ev = _Evaluator(p.model, p.lo, p.hi, batch=True)
        if initial is None:
            x0, off, gated, loc_prior = self._initial_trajectory(ev, t, Z)
        else:
            x0 = _finite_array("initial", initial, (T, p.n_state))
            off, gated = np.zeros(T, bool), np.zeros(T, bool)
            loc_prior = np.ones(T, bool)   # no filtered pass to tell where it is needed
        graph = gtsam.NonlinearFactorGraph()
        graph.add(p.prior_factor())
        meas: dict[int, tuple] = {}
        for k in range(T):
            if k:
                graph.add(p.process_factor(k, t[k] - t[k - 1]))
            lf = p.location_factor(k) if loc_prior[k] else None
            if lf is not None:
                graph.add(lf)
            mf = None if gated[k] else p.measurement_factor(ev, k, Z[k], robust=not off[k])
            if mf is not None:
                graph.add(mf[0])
                meas[k] = mf
        t_init = _time.perf_counter()
        values = gtsam.Values()
        for k in range(T):
            values.insert(_key(k), x0[k])
        result, initial_error, final_error, iterations, converged = _levenberg_marquardt(
            graph, values, ev, T, p.n_state, self.max_iterations, self.step_tolerance)
        t_lm = _time.perf_counter()
        # the marginals of the Gauss–Newton information at the optimum, from a QR
        # elimination (gtsam.Marginals would eliminate by Cholesky, see FACTORIZATION)
        bayes_tree = graph.linearize(result).eliminateMultifrontal(
            gtsam.Ordering.OrderingType.COLAMD, gtsam.EliminateQR)
        mean = np.array([result.atVector(_key(k)) for k in range(T)])
        cov = _symmetrise(np.array([bayes_tree.marginalCovariance(_key(k)) for k in range(T)]))
        t_marg = _time.perf_counter()
        weight = np.ones(T)
        down = np.zeros(T, np.int64)
        rejected = np.ones(T, bool)
        for k, (_, rows, base, hk) in meas.items():
            h, _ = ev.at(k, mean[k, : p.n], result)
            weight[k], down[k] = p.robust_weight(base, hk, h[rows] - Z[k, rows])
            rejected[k] = weight[k] < REJECT_WEIGHT
        weight[gated] = 0.0  # every row of a gated frame counts as down-weighted
        down[gated] = np.isfinite(Z[gated]).sum(axis=1)
        diagnostics = {"iterations": iterations, "converged": converged,
                       "robust": p.robust, "downweighted": int(down.sum()),
                       "downweighted_rows": down, "robust_off": off, "gated": gated,
                       "initial_error": float(initial_error), "final_error": float(final_error),
                       "location_prior_rows": int(loc_prior.sum()) * int(p._loc.size),
                       "n_evaluations": ev.n_evaluations, "robust_weight": weight,
                       "seconds": _time.perf_counter() - start,
                       "seconds_initial": t_init - start, "seconds_optimize": t_lm - t_init,
                       "seconds_marginals": t_marg - t_lm}
        return EstimateSeries(t, p.clip_mean(mean), cov, p.names, p.load_model,
                              rejected=rejected, diagnostics=diagnostics, process=p.process)


# --------------------------------------------------------------------------- online
class _IncrementalTracker:
    """Shared step logic of the iSAM2 and fixed-lag trackers."""

    def __init__(self, model: Any, process: ProcessModel, prior_mean: ArrayLike,
                 prior_cov: ArrayLike, robust: float | bool | None,
                 relinearize_threshold: ArrayLike | None, max_relinearizations: int,
                 wildfire_threshold: float | None) -> None:
        self._p = p = _GraphProblem(model, process, prior_mean, prior_cov, robust)
        if int(max_relinearizations) != max_relinearizations or max_relinearizations < 0:
            raise ValueError(f"max_relinearizations must be an integer >= 0, "
                             f"got {max_relinearizations}")
        self.max_relinearizations = int(max_relinearizations)
        if relinearize_threshold is None:
            thr = self._default_threshold()
        else:
            thr = np.broadcast_to(np.asarray(relinearize_threshold, dtype=float),
                                  (p.n_state,)).copy()
            if not np.all(np.isfinite(thr)) or np.any(thr <= 0):
                raise ValueError("relinearize_threshold must be positive and finite")
        self.relinearize_threshold = thr
        if wildfire_threshold is None:
            wildfire_threshold = 1e-3 * float(thr.min())
        if not (np.isfinite(wildfire_threshold) and wildfire_threshold >= 0):
            raise ValueError(f"wildfire_threshold must be >= 0, got {wildfire_threshold}")
        self.wildfire_threshold = float(wildfire_threshold)
        self.reset()

    @property
    def names(self) -> tuple[str, ...]:
        return self._p.names

    def _default_threshold(self) -> NDArray[np.float64]:
        """0.3 × the standard deviations of one frame's posterior, linearised at the prior
        (relinearising at 0.1 × changed the estimates by < 0.002 σ and cost 1.5× more)."""
        p = self._p
        ev = _Evaluator(p.model, p.lo, p.hi, batch=False)
        ev.evaluate([0], p.prior_mean[None, : p.n])
        _, H = ev.at(0, p.prior_mean[: p.n])
        Hs = p.state_jacobian(H)
        info = np.linalg.inv(p.prior_cov) + Hs.T @ np.linalg.solve(p.noise_cov, Hs)
        return 0.3 * np.sqrt(np.diag(np.linalg.inv(_symmetrise(info))))

    def _isam_params(self) -> gtsam.ISAM2Params:
        params = gtsam.ISAM2Params()
        tmap = gtsam.ISAM2ThresholdMap()
        tmap.insert(("x", self.relinearize_threshold))
        params.setRelinearizeThreshold(tmap)
        params.relinearizeSkip = 1
        params.enablePartialRelinearizationCheck = True
        params.setOptimizationParams(gtsam.ISAM2GaussNewtonParams(self.wildfire_threshold))
        params.setFactorization(FACTORIZATION)
        return params

    def reset(self) -> None:
        """Forget all frames; the next step starts from the prior."""
        self._ev = _Evaluator(self._p.model, self._p.lo, self._p.hi, batch=False)
        self._k = 0
        self._t_last: float | None = None
        self._x: NDArray[np.float64] | None = None
        self._P: NDArray[np.float64] | None = None
        self._disagreeing = 0  # consecutive frames with data that disagree
        self._new_solver()

    # the solver-specific part ------------------------------------------------
    def _new_solver(self) -> None:
        raise NotImplementedError

    def _update(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values,
                key: int, t: float) -> None:
        raise NotImplementedError

    def _relinearize(self) -> None:
        raise NotImplementedError

    def _delta(self, key: int) -> NDArray[np.float64]:
        raise NotImplementedError

    def _estimate(self, key: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        raise NotImplementedError

    # ---------------------------------------------------------------- stepping
    def step(self, t: float, z: ArrayLike | None) -> Estimate:
        """Add one frame and return the filtered estimate of its state.

        Parameters
        ----------
        t : float
            Time stamp, s; later than the previous step's.
        z : (m,) array_like or None
            Measurement vector (NaN rows missing); None or all-NaN: dropped frame.

        Returns
        -------
        Estimate
            Mean (locations clipped onto the rod) and marginal covariance of the newest
            state. Diagnostics: "nis", "log_likelihood" (of the innovation at the
            prediction; NaN for a dropped frame), "robust_weight", "downweighted" (rows
            of this frame with a Huber weight below ``DOWNWEIGHT`` at the filtered
            estimate), "robust_off" (the frame got Gaussian rows: it is the
            ``LOST_FRAMES``-th or later consecutive frame in which more than ``MAJORITY``
            of the rows disagreed with the robust update), "rejected",
            "relinearizations".
            The series of ``run`` sums the rows in "downweighted" and keeps
            "downweighted_rows" (T,), "robust_off" (T,) and "robust".
        """
        p = self._p
        t = float(t)
        if not np.isfinite(t):
            raise ValueError(f"t must be finite, got {t}")
        if self._t_last is not None and t <= self._t_last:
            raise ValueError(f"t must increase: got {t} after {self._t_last}")
        zv = np.full(p.m, np.nan) if z is None else _check_measurements("z", z, (p.m,))
        k = self._k
        key = _key(k)
        graph = gtsam.NonlinearFactorGraph()
        if k == 0:
            x_pred, P_pred = p.prior_mean.copy(), p.prior_cov.copy()
            graph.add(p.prior_factor())
        else:
            dt = t - self._t_last
            x_pred, P_pred = predict(self._x, self._P, p.process.transition(dt),
                                     p.process.noise(dt))
            graph.add(p.process_factor(k, dt))
        nis = loglik = np.nan
        inn = p.innovation(self._ev, k, zv, x_pred, P_pred)  # caches h, H at the prediction
        mf = None
        # linearise the new measurement where an iterated EKF update converges, so that
        # one iSAM2 update normally suffices
        args = (self._ev, k, zv, x_pred, P_pred, self.relinearize_threshold,
                self.max_relinearizations + 1)
        x_lin, x_upd, P_upd = p.iterated_update(*args)
        if p.needs_location_prior(P_upd):
            graph.add(p.location_factor(k))
        robust, gated = True, False
        if np.any(np.isfinite(zv)):
            self._disagreeing = self._disagreeing + 1 if p.disagrees(self._ev, k, zv, x_upd) else 0
            if self._disagreeing >= LOST_FRAMES:  # the track is off: pull it back
                robust = False
                x_lin, _, _ = p.iterated_update(*args, robust=False)
            elif self._disagreeing:  # a corrupted frame: gated, as the Kalman filters do
                gated, x_lin = True, x_pred
        if inn is not None:
            nis, loglik = inn
        if inn is not None and not gated:
            mf = p.measurement_factor(self._ev, k, zv, robust)
            graph.add(mf[0])
        values = gtsam.Values()
        values.insert(key, x_lin)
        self._update(graph, values, key, t)
        n_relin = 0
        while n_relin < self.max_relinearizations and np.any(
                np.abs(self._delta(key)) > self.relinearize_threshold):
            self._relinearize()
            n_relin += 1
        x, P = self._estimate(key)
        weight, down = 1.0, 0
        if gated:  # every row counts as down-weighted
            weight, down = 0.0, int(np.count_nonzero(np.isfinite(zv)))
        elif inn is not None:
            _, rows, base, hk = mf
            # residual at the estimate, to first order about the last linearisation point
            h = self._ev.linearised(k, np.clip(x[: p.n], p.lo, p.hi))
            weight, down = p.robust_weight(base, hk, h[rows] - zv[rows])
        rejected = inn is None or weight < REJECT_WEIGHT
        self._k, self._t_last, self._x, self._P = k + 1, t, x, P
        self._after_step(k, t)
        return Estimate(p.clip_mean(x), P, p.names, p.load_model, t,
                        {"nis": nis, "log_likelihood": loglik, "robust_weight": weight,
                         "downweighted": down, "robust_off": inn is not None and not robust,
                         "gated": gated,
                         "rejected": rejected,
                         "relinearizations": n_relin})

    def _after_step(self, k: int, t: float) -> None:
        pass

    def _series(self, times, estimates: list[Estimate], mean, cov, extra=None) -> EstimateSeries:
        p = self._p
        nis = np.array([e.diagnostics["nis"] for e in estimates])
        ll = np.array([e.diagnostics["log_likelihood"] for e in estimates])
        rejected = np.array([e.diagnostics["rejected"] for e in estimates])
        down = np.array([e.diagnostics["downweighted"] for e in estimates], dtype=np.int64)
        diagnostics = {"robust": p.robust, "downweighted": int(down.sum()),
                       "downweighted_rows": down,
                       "robust_off": np.array([e.diagnostics["robust_off"] for e in estimates]),
                       "gated": np.array([e.diagnostics["gated"] for e in estimates]),
                       "robust_weight": np.array([e.diagnostics["robust_weight"]
                                                  for e in estimates]),
                       "relinearizations": np.array([e.diagnostics["relinearizations"]
                                                     for e in estimates]),
                       "n_evaluations": self._ev.n_evaluations}
        diagnostics.update(extra or {})
        extra = extra or {}
        return EstimateSeries(times, mean, cov, p.names, p.load_model, nis=nis,
                              log_likelihood=float(np.nansum(ll)), rejected=rejected,
                              diagnostics=diagnostics, process=p.process,
                              filtered_mean=extra.get("filtered_mean"),
                              filtered_cov=extra.get("filtered_cov"))

    def _validated(self, times: ArrayLike, measurements: ArrayLike):
        t = _check_times(times)
        Z = _check_measurements("measurements", measurements, (t.size, self._p.m))
        return t, Z


class ISAM2Tracker(_IncrementalTracker):
    """Online smoothing with iSAM2: each step adds the new state, its process and
    measurement factors, and updates the Bayes tree incrementally.

    Parameters
    ----------
    model, process, prior_mean, prior_cov, robust
        As for ``GraphSmoother``.
    relinearize_threshold : (n_state,) array_like or float, optional
        A state is relinearised when any component of its linear step exceeds this
        (units of the state); also the convergence tolerance of the iterated update that
        chooses the new measurement's linearisation point. Default: 0.3 × the posterior
        standard deviations of one frame linearised at the prior mean.
    max_relinearizations : int
        Iterations of the iterated update beyond the first, and extra iSAM2 updates per
        step while the newest state's linear step still exceeds the threshold.
    wildfire_threshold : float, optional
        iSAM2's threshold for propagating changes into older states (state units).
        Default: 1e-3 × the smallest relinearisation threshold.

    Notes
    -----
    ``step`` returns the filtered estimate of the newest frame; its NIS and
    log-likelihood are those of the innovation at the predicted state, with the
    previous frame's filtered marginal propagated by the process model.
    """

    def __init__(self, *, model: Any, process: ProcessModel, prior_mean: ArrayLike,
                 prior_cov: ArrayLike, robust: float | bool | None = None,
                 relinearize_threshold: ArrayLike | None = None, max_relinearizations: int = 10,
                 wildfire_threshold: float | None = None) -> None:
        super().__init__(model, process, prior_mean, prior_cov, robust,
                         relinearize_threshold, max_relinearizations, wildfire_threshold)

    def _new_solver(self) -> None:
        self._isam = gtsam.ISAM2(self._isam_params())

    def _update(self, graph, values, key, t) -> None:
        self._isam.update(graph, values)
        self._hold_linearization_point()

    def _relinearize(self) -> None:
        self._isam.update()
        self._hold_linearization_point()

    def _hold_linearization_point(self) -> None:
        # a live Python view of iSAM2's Values lets pybind11 hand it to the CustomFactors
        # without copying all states on every factor call
        self._theta_view = self._isam.getLinearizationPoint()

    def _delta(self, key: int) -> NDArray[np.float64]:
        return self._isam.getDelta().at(key)

    def _estimate(self, key: int):
        return (self._isam.calculateEstimateVector(key),
                _symmetrise(self._isam.marginalCovariance(key)))

    def smoothed(self) -> EstimateSeries:
        """The current smoothed estimates of every frame so far (from the Bayes tree)."""
        p = self._p
        if self._k == 0:
            raise ValueError("no frames yet: call step first")
        est = self._isam.calculateBestEstimate()  # full back-substitution, no wildfire
        mean = np.array([est.atVector(_key(k)) for k in range(self._k)])
        cov = np.array([self._isam.marginalCovariance(_key(k)) for k in range(self._k)])
        return EstimateSeries(np.asarray(self._times), p.clip_mean(mean), _symmetrise(cov),
                              p.names, p.load_model, process=p.process)

    def reset(self) -> None:
        super().reset()
        self._times: list[float] = []

    def _after_step(self, k: int, t: float) -> None:
        self._times.append(t)

    def run(self, times: ArrayLike, measurements: ArrayLike) -> EstimateSeries:
        """Filter a recording from the prior (resets the tracker).

        Returns
        -------
        EstimateSeries of the per-step (filtered) estimates, with NIS, the total
        innovation log-likelihood and rejected frames.
        """
        t, Z = self._validated(times, measurements)
        self.reset()
        est = [self.step(t[k], Z[k]) for k in range(t.size)]
        return self._series(t, est, np.array([e.mean for e in est]),
                            np.array([e.cov for e in est]))


class FixedLagTracker(_IncrementalTracker):
    """Fixed-lag smoothing with ``gtsam.IncrementalFixedLagSmoother``: states older than
    ``lag`` seconds before the newest frame are marginalised out.

    Parameters
    ----------
    model, process, prior_mean, prior_cov, robust
        As for ``GraphSmoother``.
    lag : float
        Smoother lag, s (> 0).
    relinearize_threshold, max_relinearizations
        As for ``ISAM2Tracker``.
    wildfire_threshold : float
        Default 0: the whole (bounded) window is updated every step.

    Notes
    -----
    ``step`` returns the filtered estimate of the newest frame. ``run`` returns for each
    frame its last estimate before it left the window: the smoothed estimate given all
    frames up to ``lag`` seconds after it.
    """

    def __init__(self, *, model: Any, process: ProcessModel, prior_mean: ArrayLike,
                 prior_cov: ArrayLike, lag: float, robust: float | bool | None = None,
                 relinearize_threshold: ArrayLike | None = None,
                 max_relinearizations: int = 10, wildfire_threshold: float = 0.0) -> None:
        lag = float(lag)
        if not (np.isfinite(lag) and lag > 0):
            raise ValueError(f"lag must be positive and finite (seconds), got {lag}")
        self.lag = lag
        super().__init__(model, process, prior_mean, prior_cov, robust,
                         relinearize_threshold, max_relinearizations, wildfire_threshold)

    def _new_solver(self) -> None:
        self._smoother = gtsam.IncrementalFixedLagSmoother(self.lag, self._isam_params())
        self._window: dict[int, float] = {}  # frame -> time, frames still in the window
        self._final: dict[int, tuple] = {}   # frame -> (mean, cov) when it left the window

    def _update(self, graph, values, key, t) -> None:
        # record the frames the update will marginalise (timestamp < t − lag)
        cutoff = t - self.lag
        for f in [f for f, tf in self._window.items() if tf < cutoff]:
            self._final[f] = self._estimate(_key(f))
            del self._window[f]
            self._ev.forget(f)
        self._smoother.update(graph, values, {key: t})
        self._window[self._k] = t
        self._theta_view = self._smoother.getLinearizationPoint()  # see ISAM2Tracker

    def _relinearize(self) -> None:
        self._smoother.update()
        self._theta_view = self._smoother.getLinearizationPoint()

    def _delta(self, key: int) -> NDArray[np.float64]:
        return self._smoother.getDelta().at(key)

    def _estimate(self, key: int):
        return (self._smoother.calculateEstimateVector(key),
                _symmetrise(self._smoother.marginalCovariance(key)))

    def run(self, times: ArrayLike, measurements: ArrayLike) -> EstimateSeries:
        """Smooth a recording with the fixed lag (resets the tracker).

        Returns
        -------
        EstimateSeries of each frame's lag-smoothed estimate; ``nis``,
        ``log_likelihood`` and ``rejected`` come from the filtering steps. Diagnostics
        also hold "filtered_mean" (T, n_state) and "filtered_cov".
        """
        t, Z = self._validated(times, measurements)
        self.reset()
        est = [self.step(t[k], Z[k]) for k in range(t.size)]
        for f in list(self._window):
            self._final[f] = self._estimate(_key(f))
        p = self._p
        mean = p.clip_mean(np.array([self._final[k][0] for k in range(t.size)]))
        cov = np.array([self._final[k][1] for k in range(t.size)])
        extra = {"filtered_mean": np.array([e.mean for e in est]),
                 "filtered_cov": np.array([e.cov for e in est])}
        return self._series(t, est, mean, cov, extra)
