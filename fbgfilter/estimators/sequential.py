"""Load tracking over time: shared logic of the recursive trackers and the ``track`` façade.

Every tracker (Kalman filters in :mod:`fbgfilter.estimators.kalman`, factor graphs in
:mod:`fbgfilter.estimators.graph`) has one interface::

    tracker = Tracker(model=..., process=..., prior_mean=..., prior_cov=..., noise_cov=...)
    tracker.step(t, z) -> Estimate            # online; z (m,) with NaN rows, or None
    tracker.run(times, measurements) -> EstimateSeries   # offline

The state is θ (random walk) or (θ, θ̇) (constant velocity; rate names "<name>.rate").
Measurements are 1-D: curvature level ``curvature (M, 2).reshape(-1)``, wavelength level
``wavelengths (M, C).reshape(-1)``.

This module holds what the recursive trackers share and what does not depend on filterpy:

* measurement masking: NaN rows are left out of an update; an all-NaN (or ``None``)
  measurement is a dropped frame (predict only);
* NIS gating: a frame whose normalised innovation squared exceeds the ``gate`` quantile
  of χ²(rows) is rejected (predict only) and reported — unless the frame fits the load
  model on its own (the ``reinitialise`` hook; :func:`track` uses the snapshot
  estimator's χ² test), which means the load really changed: the state is then
  re-initialised from that fit and the frame accepted. After ``max_rejections``
  consecutive rejections the track is considered lost and the next frame is accepted
  after re-initialisation (or, without a hook, with the prediction widened by the prior
  covariance);
* locations stay on the rod: locations (and distributed-load widths) are clipped into
  the load model's bounds after every update, and their variance is capped at that of a
  uniform distribution over the bounds, (hi − lo)²/12;
* a load without a detectable force (magnitude below ``freeze_snr`` = 3 standard
  deviations) has an unobservable location: the update does not correct that location
  (a "consider" update with its gain rows zeroed, covariance exact for that gain), so
  it neither drifts to a degenerate value (e.g. the clamped base, where no force is
  seen) nor diverges — it keeps its last value while its variance grows to the cap;
* covariance guard: symmetrised after every step; an eigenvalue floor restores positive
  definiteness when a Cholesky factorisation fails;
* default process noise from the rod's scales, noise tuning by maximising the innovation
  log-likelihood (:func:`tune_noise`), initialisation from the snapshot estimator, and
  the one-call façade :func:`track`.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, NamedTuple, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import chdtri  # scipy.stats costs ~0.5 s at import

from ..estimate import Estimate, EstimateSeries
from ..fiber import MulticoreFiber
from ..loads import LoadModel
from ..model import MeasurementModel
from ..rod import ConvergenceError, Rod, SolverOptions
from ..process import ProcessModel
from .._validate import check_covariance as _check_covariance
from .._validate import check_curvature_std
from .._validate import check_times as _check_times

__all__ = [
    "DEFAULT_FREEZE_SNR",
    "DEFAULT_GATE",
    "DEFAULT_MAX_REJECTIONS",
    "DEFAULT_TUNE_FRAMES",
    "Innovation",
    "METHODS",
    "NoiseTuning",
    "SequentialTracker",
    "StateConstraints",
    "default_process_noise",
    "guard_covariance",
    "ProcessChoice",
    "choose_process",
    "initial_state",
    "make_tracker",
    "nis_threshold",
    "rod_scales",
    "snapshot_frame",
    "snapshot_reinitialiser",
    "state_names",
    "track",
    "tune_noise",
    "tuning_frames",
]

#: default NIS gate: frames beyond the 0.999 quantile of χ²(rows) are rejected
DEFAULT_GATE = 0.999
#: consecutive rejected frames after which the track is considered lost
DEFAULT_MAX_REJECTIONS = 5
#: locations of loads weaker than this many standard deviations are not updated
DEFAULT_FREEZE_SNR = 3.0
#: frames of a recording used by the automatic process-noise tuning of :func:`track`
DEFAULT_TUNE_FRAMES = 300
#: the snapshot covariance is inflated by this factor to become the tracker's prior
#: (so that the first frame, which the tracker also processes, is not double counted)
PRIOR_INFLATION = 100.0
#: eigenvalues of a covariance are floored at this fraction of the largest
EIG_FLOOR = 1e-12
#: methods of :func:`track`
METHODS = ("ekf", "iekf", "ukf", "ekf-rts", "iekf-rts", "ukf-rts", "smoother", "isam2",
           "fixed-lag")
_KALMAN_METHODS = METHODS[:6]
_LOG2PI = float(np.log(2.0 * np.pi))


# --------------------------------------------------------------------------- small helpers
def state_names(names: Sequence[str], process: ProcessModel) -> tuple[str, ...]:
    """Names of the state vector: θ names, plus "<name>.rate" for constant velocity."""
    names = tuple(names)
    if process.kind == "constant_velocity":
        names = names + tuple(f"{nm}.rate" for nm in names)
    return names


def check_gate(gate: float | None) -> float | None:
    """Validate a gate probability (0 < gate < 1) or None (no gating)."""
    if gate is None:
        return None
    g = float(gate)
    if not (0.0 < g < 1.0):
        raise ValueError(f"gate must be a probability in (0, 1) (the χ² quantile of the NIS "
                         f"gate) or None, got {gate!r}")
    return g


def nis_threshold(gate: float | None, dof: int) -> float:
    """NIS gate threshold: the ``gate`` quantile of χ²(dof); inf when ``gate`` is None."""
    if gate is None:
        return np.inf
    return float(chdtri(dof, 1.0 - gate))  # chi2.ppf(gate, dof)


def guard_covariance(P: NDArray[np.float64], floor: float = EIG_FLOOR) -> NDArray[np.float64]:
    """Symmetrise P and, if it is not positive definite, floor its eigenvalues at
    ``floor`` × the largest one. Returns a new array."""
    P = 0.5 * (P + P.T)
    try:
        np.linalg.cholesky(P)
        return P
    except np.linalg.LinAlgError:
        w, V = np.linalg.eigh(P)
        top = max(float(w.max()), np.finfo(float).tiny)
        w = np.maximum(w, floor * top)
        P = (V * w) @ V.T
        return 0.5 * (P + P.T)  # exactly symmetric (the product is not, in rounding)


def innovation_log_likelihood(nis: float, logdet: float, dof: int) -> float:
    """Gaussian log-likelihood of an innovation with NIS ``nis`` and log|S| ``logdet``."""
    return -0.5 * (nis + logdet + dof * _LOG2PI)


def robust_log_likelihood(nis: float, logdet: float, dof: int, threshold: float) -> float:
    """Innovation log-likelihood with a Huber-type tail beyond the gate.

    Equal to the Gaussian one for NIS ≤ threshold; beyond it the quadratic term nis/2 is
    replaced by sqrt(threshold·nis) − threshold/2 (continuous, grows like the innovation's
    norm), so that outlier frames cannot dominate a likelihood used for tuning while every
    frame still counts its log|S|.
    """
    if nis <= threshold:
        rho = 0.5 * nis
    else:
        rho = float(np.sqrt(threshold * nis)) - 0.5 * threshold
    return -rho - 0.5 * (logdet + dof * _LOG2PI)


def _significant(x: NDArray[np.float64], P: NDArray[np.float64], fi: NDArray[np.int64],
                 snr: float) -> bool:
    """Is the load's force magnitude |f| (a distributed load's resultant) at least
    ``snr`` standard deviations (delta method, as ``LoadModel.magnitudes``)?"""
    f = x[fi]
    norm = float(np.sqrt(f @ f))
    if norm == 0.0:
        return False
    g = f / norm
    return norm * norm >= snr * snr * float(g @ P[np.ix_(fi, fi)] @ g)


def _check_vector(name: str, value: ArrayLike, n: int) -> NDArray[np.float64]:
    v = np.array(value, dtype=float)
    if v.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be finite (NaN or inf found)")
    return v


# --------------------------------------------------------------------------- constraints
@dataclass(frozen=True, eq=False)
class StateConstraints:
    """Box constraints on the locations (and widths) in a state vector.

    Attributes
    ----------
    index : (k,) int
        State indices of the constrained components (θ entries with finite bounds).
    lower, upper : (k,)
        Their bounds (m).
    variance_cap : (k,)
        Largest variance allowed, (upper − lower)²/12 (uniform over the bounds).
    """

    index: NDArray[np.int64]
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    variance_cap: NDArray[np.float64]

    @classmethod
    def from_model(cls, model: Any) -> "StateConstraints":
        """From ``model.load_model.bounds()`` (no constraints without a load model)."""
        lm = getattr(model, "load_model", None)
        if lm is None or not hasattr(lm, "bounds"):
            e = np.zeros(0)
            return cls(np.zeros(0, dtype=int), e, e, e)
        lo, hi = lm.bounds()
        idx = np.flatnonzero(np.isfinite(lo) & np.isfinite(hi))
        lo, hi = lo[idx], hi[idx]
        return cls(idx, lo, hi, (hi - lo) ** 2 / 12.0)

    @property
    def active(self) -> bool:
        return self.index.size > 0

    def clip(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """x (..., n_state) with the constrained components clipped (new array)."""
        x = np.array(x, dtype=float)
        if self.active:
            x[..., self.index] = np.clip(x[..., self.index], self.lower, self.upper)
        return x

    def cap(self, P: NDArray[np.float64]) -> NDArray[np.float64]:
        """P with the constrained variances capped: rows and columns of a component whose
        variance exceeds its cap are scaled by sqrt(cap/var) (D P D keeps P positive
        definite and the correlations unchanged). Returns P itself when nothing changes."""
        if not self.active:
            return P
        var = P[self.index, self.index]
        over = var > self.variance_cap
        if not np.any(over):
            return P
        d = np.ones(P.shape[0])
        d[self.index[over]] = np.sqrt(self.variance_cap[over] / var[over])
        return P * d[:, None] * d[None, :]


# --------------------------------------------------------------------------- base tracker
class Innovation(NamedTuple):
    """What a filter's update hands back: NIS and log|S| at the prediction, and the final
    gain K (n_state, rows), innovation covariance S and innovation y of the update, so
    that the posterior is x_pred + K y with cross-covariance C = K S."""

    nis: float
    logdet: float
    gain: NDArray[np.float64]
    S: NDArray[np.float64]
    y: NDArray[np.float64]


class SequentialTracker:
    """Shared step/run logic of the recursive (filtering) trackers.

    Subclasses provide the filter: ``_get_state() -> (x, P)``, ``_set_state(x, P)``,
    ``_predict(F, Q)`` and ``_update(z, rows, R, limit) -> Innovation`` (apply the update
    and return its statistics; ``limit`` — the gate threshold, inf when ungated — lets a
    filter skip extra work on a frame that will be gated out). The base class restores
    the prediction when the frame is gated out. A subclass may raise
    :class:`fbgfilter.ConvergenceError` (rod solve) or ``numpy.linalg.LinAlgError`` from
    ``_update``: the frame is then skipped (predict only) and reported as "solver_failed".

    Parameters
    ----------
    model : MeasurementModel or duck-typed equivalent
        Needs ``evaluate(theta (B, n), jacobian=bool, initial_moment=...)`` returning an
        object with ``z`` (B, m), ``jacobian`` (B, m, n) and ``base_moment`` (B, 3), and
        ``n_meas``, ``n_params``, ``names``; optionally ``load_model`` (a ``LoadModel``:
        locations are then kept on the rod and the estimates carry it).
    process : ProcessModel
    prior_mean : (n_state,) array_like
        Mean of the state at the first step's time (or at ``t0``).
    prior_cov : (n_state, n_state) array_like
    noise_cov : (m, m) array_like
        Measurement noise covariance R (e.g. ``model.noise_covariance(0.02)``).
    gate : float or None
        NIS gate probability (default 0.999: frames beyond the 0.999 quantile of
        χ²(valid rows) are rejected). None disables gating.
    max_rejections : int or None
        After this many consecutive gated frames the track is considered lost and the
        next frame is accepted ungated, after re-initialisation (``reinitialise``) or
        with the prior covariance added to its prediction. None: never.
    freeze_snr : float or None
        Locations (and distributed-load widths) of loads whose updated force magnitude is
        below ``freeze_snr`` standard deviations are not corrected by the update (a
        "consider" update: their gain rows are zeroed and the covariance follows exactly
        for that gain). Without a detectable force a location is unobservable, and the
        measurement would otherwise pull it to a degenerate value (e.g. the clamped
        base, where no force is seen). Default 3. None disables.
    reinitialise : callable, optional
        ``reinitialise(t, z, theta_pred, n_gated) -> (mean (n,), cov (n, n)) or None``:
        θ from the frame alone (e.g. :func:`snapshot_reinitialiser`), called on a frame
        beyond the gate (``n_gated``: consecutive gated frames including this one). A
        result means the frame fits the load model on its own — the load really changed
        — and the tracker re-initialises θ from it and accepts the frame; None keeps the
        frame rejected (an outlier). Also used when the track is lost.
    t0 : float, optional
        Time of the prior, s (default: the first step's time).
    """

    def __init__(self, *, model: Any, process: ProcessModel, prior_mean: ArrayLike,
                 prior_cov: ArrayLike, noise_cov: ArrayLike, gate: float | None = DEFAULT_GATE,
                 max_rejections: int | None = DEFAULT_MAX_REJECTIONS,
                 freeze_snr: float | None = DEFAULT_FREEZE_SNR,
                 reinitialise: Callable[[float, NDArray[np.float64]], Any] | None = None,
                 t0: float | None = None) -> None:
        if not isinstance(process, ProcessModel):
            raise ValueError(f"process must be a ProcessModel, got {type(process).__name__}")
        for attr in ("evaluate", "n_meas", "n_params", "names"):
            if not hasattr(model, attr):
                raise ValueError(f"model must provide {attr!r} (see the MeasurementModel "
                                 f"interface), got {type(model).__name__}")
        n, m = int(model.n_params), int(model.n_meas)
        if process.n_params != n:
            raise ValueError(f"process has {process.n_params} parameters but the model has "
                             f"{n} ({tuple(model.names)})")
        self.model = model
        self.process = process
        self.n_params, self.n_meas, self.n_state = n, m, process.n_state
        self.names = state_names(model.names, process)
        self.load_model = getattr(model, "load_model", None)
        self.prior_mean = _check_vector("prior_mean", prior_mean, self.n_state)
        self.prior_cov = _check_covariance("prior_cov", prior_cov, self.n_state)
        self.noise_cov = _check_covariance("noise_cov", noise_cov, m)
        self.gate = check_gate(gate)
        if max_rejections is not None and (int(max_rejections) != max_rejections
                                           or max_rejections < 1):
            raise ValueError(f"max_rejections must be a positive integer or None, "
                             f"got {max_rejections!r}")
        self.max_rejections = None if max_rejections is None else int(max_rejections)
        if freeze_snr is not None and not (np.isfinite(freeze_snr) and freeze_snr > 0):
            raise ValueError(f"freeze_snr must be positive or None, got {freeze_snr!r}")
        self.freeze_snr = None if freeze_snr is None else float(freeze_snr)
        if reinitialise is not None and not callable(reinitialise):
            raise ValueError("reinitialise must be callable or None")
        self.reinitialise = reinitialise
        if t0 is not None and not np.isfinite(t0):
            raise ValueError(f"t0 must be finite, got {t0}")
        self.t0 = None if t0 is None else float(t0)
        self.constraints = StateConstraints.from_model(model)
        self._load_groups = self._location_groups()
        self._force_blocks = self._force_index() if self._load_groups else []
        self._thresholds: dict[int, float] = {}
        self._fq_cache: dict[float, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}
        self._t: float | None = None
        self._n_gated = 0

    def _location_groups(self) -> list[NDArray[np.int64]]:
        """Per load, the state indices that are unobservable without its force: the
        location (and a distributed load's width), with their rates."""
        lm = self.load_model
        if self.freeze_snr is None or lm is None or not hasattr(lm, "location_index"):
            return []
        groups = []
        for k, loc in enumerate(lm.location_index()):
            idx = [int(loc)] if k < lm.n_point else [int(loc), int(loc) + 1]
            if self.n_state > self.n_params:
                idx += [i + self.n_params for i in idx]
            groups.append(np.asarray(idx, dtype=int))
        return groups

    def _force_index(self) -> list[NDArray[np.int64]]:
        """Per load, its force (resultant) indices in θ."""
        return [np.asarray(fi, dtype=int) for fi in self.load_model.force_index()]

    # ------------------------------------------------------------------ filter hooks
    def _get_state(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        raise NotImplementedError

    def _set_state(self, x: NDArray[np.float64], P: NDArray[np.float64]) -> None:
        raise NotImplementedError

    def _predict(self, F: NDArray[np.float64], Q: NDArray[np.float64]) -> None:
        raise NotImplementedError

    def _update(self, z: NDArray[np.float64], rows: NDArray[np.int64] | None,
                R: NDArray[np.float64], limit: float) -> Innovation:
        raise NotImplementedError

    def _reset_filter(self) -> None:
        """Forget filter-internal caches (e.g. warm starts) after a state reset."""

    # ------------------------------------------------------------------ helpers
    def _transition(self, dt: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        fq = self._fq_cache.get(dt)
        if fq is None:
            fq = (self.process.transition(dt), self.process.noise(dt))
            if len(self._fq_cache) > 64:
                self._fq_cache.clear()
            self._fq_cache[dt] = fq
        return fq

    def _threshold(self, dof: int) -> float:
        thr = self._thresholds.get(dof)
        if thr is None:
            thr = self._thresholds[dof] = nis_threshold(self.gate, dof)
        return thr

    def _measurement(self, z: ArrayLike | None):
        """(z_valid, rows or None for all, R_valid) or None for a dropped frame."""
        if z is None:
            return None
        zz = np.asarray(z, dtype=float)
        if zz.shape != (self.n_meas,):
            raise ValueError(f"z must have shape ({self.n_meas},), got {zz.shape}")
        ok = ~np.isnan(zz)
        if not np.all(np.isfinite(zz[ok])):
            raise ValueError("z must not contain inf (use NaN for missing rows)")
        n_ok = int(ok.sum())
        if n_ok == 0:
            return None
        if n_ok == self.n_meas:
            return zz, None, self.noise_cov
        rows = np.flatnonzero(ok)
        return zz[rows], rows, self.noise_cov[np.ix_(rows, rows)]

    def reset(self) -> None:
        """Return to the prior (the next step starts a new recording)."""
        self._set_state(self.prior_mean.copy(), self.prior_cov.copy())
        self._t = None
        self._n_gated = 0
        self._reset_filter()

    # ------------------------------------------------------------------ stepping
    def _advance(self, t: float, z: ArrayLike | None) -> dict:
        """One predict (+ update) step; returns the step's record."""
        t = float(t)
        if not np.isfinite(t):
            raise ValueError(f"t must be finite, got {t}")
        last = self._t if self._t is not None else self.t0
        if last is None:
            dt = 0.0
        else:
            dt = t - last
            if dt < 0 or (self._t is not None and dt == 0):
                raise ValueError(f"t must increase: got {t} after {last}")
        meas = self._measurement(z)
        F, Q = self._transition(dt)
        self._predict(F, Q)
        x, P = self._get_state()
        Pc = self.constraints.cap(P)
        if Pc is not P:
            self._set_state(x, Pc)
            P = Pc
        x_pred, P_pred = x.copy(), P.copy()
        self._t = t
        rec = {"t": t, "F": F, "x_pred": x_pred, "P_pred": P_pred, "nis": np.nan,
               "log_likelihood": np.nan, "robust_log_likelihood": np.nan, "n_valid": 0,
               "dropped": meas is None, "gated": False, "solver_failed": False,
               "reacquired": False}
        if meas is None:
            return self._finish(rec)
        zv, rows, Rv = meas
        dof = zv.size
        rec["n_valid"] = dof
        thr = self._threshold(dof)
        ungated = self.max_rejections is not None and self._n_gated >= self.max_rejections
        if ungated:  # lost: re-initialise from this frame or widen the prediction
            new = self._call_reinitialise(t, z, x_pred)
            x_pred, P_pred = self._reacquire(x_pred, P_pred, new)
            rec["x_pred"], rec["P_pred"], rec["reacquired"] = x_pred, P_pred, True
        try:
            inn = stats = self._update(zv, rows, Rv, np.inf if ungated else thr)
            if inn.nis > thr and not ungated and self.reinitialise is not None:
                # a frame that fits the load model on its own is a real change: re-acquire
                new = self._call_reinitialise(t, z, x_pred)
                if new is not None:
                    x_pred, P_pred = self._reacquire(x_pred, P_pred, new)
                    rec["x_pred"], rec["P_pred"], rec["reacquired"] = x_pred, P_pred, True
                    inn = self._update(zv, rows, Rv, np.inf)
        except (ConvergenceError, np.linalg.LinAlgError):
            self._set_state(x_pred, P_pred)
            self._reset_filter()
            rec["solver_failed"] = True
            return self._finish(rec)
        # NIS and likelihood of the innovation against the track (before re-acquisition)
        rec["nis"] = stats.nis
        rec["robust_log_likelihood"] = robust_log_likelihood(stats.nis, stats.logdet, dof, thr)
        if stats.nis > thr and not (ungated or rec["reacquired"]):
            self._set_state(x_pred, P_pred)
            self._n_gated += 1
            rec["gated"] = True
            return self._finish(rec)
        self._n_gated = 0
        if stats.nis <= thr or ungated:
            rec["log_likelihood"] = innovation_log_likelihood(stats.nis, stats.logdet, dof)
        if self._load_groups:
            self._freeze_unobserved(x_pred, P_pred, inn)
        return self._finish(rec)

    def _call_reinitialise(self, t: float, z: ArrayLike, x_pred: NDArray[np.float64]):
        """``reinitialise(t, z, θ_pred, consecutive gated frames)`` or None."""
        if self.reinitialise is None:
            return None
        try:
            return self.reinitialise(t, np.asarray(z, dtype=float), x_pred[: self.n_params],
                                     self._n_gated + 1)
        except (ValueError, ConvergenceError, np.linalg.LinAlgError):
            return None

    def _reacquire(self, x_pred: NDArray[np.float64], P_pred: NDArray[np.float64], new):
        """New prediction when re-acquiring: θ from ``new`` = (mean, cov) with the rates
        kept and the prior's rate covariance, or (``new`` None) the prediction widened by
        the prior covariance."""
        n = self.n_params
        if new is not None:
            x = x_pred.copy()
            x[:n] = np.asarray(new[0], dtype=float)
            P = np.array(self.prior_cov, dtype=float)
            P[:n, :] = 0.0
            P[:, :n] = 0.0
            P[:n, :n] = np.asarray(new[1], dtype=float)
        else:
            x, P = x_pred, P_pred + self.prior_cov
        x = self.constraints.clip(x)
        P = self.constraints.cap(guard_covariance(P))
        self._set_state(x.copy(), P.copy())
        self._reset_filter()
        return x, P

    def _freeze_unobserved(self, x_pred: NDArray[np.float64], P_pred: NDArray[np.float64],
                           inn: Innovation) -> None:
        """Consider update: do not correct the locations of loads without a detectable
        force (see ``freeze_snr``)."""
        x, P = self._get_state()
        weak = [k for k, fi in enumerate(self._force_blocks)
                if not _significant(x, P, fi, self.freeze_snr)]
        if not weak:
            return
        idx = np.concatenate([self._load_groups[k] for k in weak])
        K = inn.gain.copy()
        K[idx] = 0.0
        C = inn.gain @ inn.S  # cross-covariance of state and measurement
        KC = K @ C.T
        P_new = P_pred - KC - KC.T + K @ inn.S @ K.T
        self._set_state(x_pred + K @ inn.y, P_new)

    def _finish(self, rec: dict) -> dict:
        x, P = self._get_state()
        x = self.constraints.clip(x)
        P = self.constraints.cap(guard_covariance(P))
        self._set_state(x, P)
        rec["x"], rec["P"] = x, P
        return rec

    def step(self, t: float, z: ArrayLike | None) -> Estimate:
        """Process one frame online and return the filtered estimate.

        Parameters
        ----------
        t : float
            Time stamp, s, later than the previous step's.
        z : (m,) array_like or None
            Measurement (NaN rows are missing); None or all-NaN: dropped frame.

        Returns
        -------
        Estimate
            Filtered state with diagnostics "nis" (NaN when not updated),
            "log_likelihood" (of an accepted innovation), "robust_log_likelihood",
            "n_valid", "dropped", "gated", "solver_failed", "reacquired", "rejected"
            (dropped, gated or solver failure).
        """
        rec = self._advance(t, z)
        diag = {k: rec[k] for k in ("nis", "log_likelihood", "robust_log_likelihood",
                                    "n_valid", "dropped", "gated", "solver_failed",
                                    "reacquired")}
        diag["rejected"] = rec["dropped"] or rec["gated"] or rec["solver_failed"]
        return Estimate(rec["x"], rec["P"], self.names, self.load_model, rec["t"], diag)

    def _check_run(self, times: ArrayLike, measurements: ArrayLike):
        t = _check_times(times)
        Z = np.asarray(measurements, dtype=float)
        if Z.shape != (t.size, self.n_meas):
            raise ValueError(f"measurements must have shape ({t.size}, {self.n_meas}) "
                             f"(one 1-D measurement vector per time), got {Z.shape}")
        if np.any(np.isinf(Z)):
            raise ValueError("measurements must not contain inf (use NaN for missing rows)")
        return t, Z

    def forward(self, times: ArrayLike, measurements: ArrayLike) -> dict[str, NDArray]:
        """Run the filter over a recording from its current state; returns arrays:
        "x", "P" (filtered), "x_pred", "P_pred", "F" (transition into each frame),
        "nis", "log_likelihood", "robust_log_likelihood", "n_valid", "dropped", "gated",
        "solver_failed", "reacquired"."""
        t, Z = self._check_run(times, measurements)
        T, ns = t.size, self.n_state
        out = {"x": np.empty((T, ns)), "P": np.empty((T, ns, ns)),
               "x_pred": np.empty((T, ns)), "P_pred": np.empty((T, ns, ns)),
               "F": np.empty((T, ns, ns))}
        scal = {k: np.empty(T) for k in ("nis", "log_likelihood", "robust_log_likelihood")}
        flags = {k: np.zeros(T, bool) for k in ("dropped", "gated", "solver_failed",
                                                 "reacquired")}
        n_valid = np.zeros(T, dtype=int)
        for k in range(T):
            rec = self._advance(t[k], Z[k])
            for key in ("x", "P", "x_pred", "P_pred", "F"):
                out[key][k] = rec[key]
            for key in scal:
                scal[key][k] = rec[key]
            for key in flags:
                flags[key][k] = rec[key]
            n_valid[k] = rec["n_valid"]
        out.update(scal)
        out.update(flags)
        out["n_valid"] = n_valid
        out["times"] = t
        return out

    def _series(self, fw: dict, mean: NDArray, cov: NDArray, extra: Mapping[str, Any]
                ) -> EstimateSeries:
        rejected = fw["dropped"] | fw["gated"] | fw["solver_failed"]
        diag = {"dropped": fw["dropped"], "gated": fw["gated"],
                "solver_failed": fw["solver_failed"], "reacquired": fw["reacquired"],
                "n_valid": fw["n_valid"],
                "log_likelihood_steps": fw["log_likelihood"],
                "robust_log_likelihood": float(np.nansum(fw["robust_log_likelihood"])),
                "n_gated": int(fw["gated"].sum()), "n_dropped": int(fw["dropped"].sum())}
        diag.update(extra)
        return EstimateSeries(fw["times"], mean, cov, self.names, self.load_model,
                              nis=fw["nis"], log_likelihood=float(np.nansum(fw["log_likelihood"])),
                              rejected=rejected, diagnostics=diag)

    def run(self, times: ArrayLike, measurements: ArrayLike) -> EstimateSeries:
        """Filter a recording (continuing from the tracker's current state: a new tracker
        starts from the prior).

        Parameters
        ----------
        times : (T,) strictly increasing, s
        measurements : (T, m); NaN rows missing, all-NaN rows dropped frames

        Returns
        -------
        EstimateSeries
            Filtered means and covariances, NIS per step, total innovation
            log-likelihood of the accepted frames, ``rejected`` (dropped, gated or
            solver failure); diagnostics "dropped", "gated", "solver_failed",
            "reacquired", "n_valid", "log_likelihood_steps", "robust_log_likelihood", "n_gated",
            "n_dropped".
        """
        fw = self.forward(times, measurements)
        return self._series(fw, fw["x"], fw["P"], {"smoothed": False})


# --------------------------------------------------------------------------- scales, defaults
def rod_scales(model: Any) -> NDArray[np.float64]:
    """Typical magnitude of each θ component from the rod's scales, (n,).

    Locations and widths: the rod length L (m). Forces (point loads and distributed
    loads' resultants): EI/L² (N), the force that bends the rod to a curvature of about
    1/L. Temperature change "dT": 1 K.
    """
    rod = model.rod
    L, EI = rod.length, rod.EI
    unit_scale = {"m": L, "N": EI / L ** 2}
    lm = model.load_model
    out = [unit_scale[u] for u in lm.units]
    out += [1.0] * (int(model.n_params) - lm.n_params)  # dT
    return np.asarray(out, dtype=float)


#: default process noise: each θ component wanders by this fraction of its rod scale
#: over the recording
WANDER_FRACTION = 0.1


def default_process_noise(model: Any, kind: str = "random_walk", duration: float = 1.0,
                          fraction: float = WANDER_FRACTION) -> ProcessModel:
    """Process model whose components wander by ``fraction`` of their rod scale over
    ``duration`` seconds.

    Spectral densities q_i = (fraction · scale_i)² / duration (random walk, θ²/s) or
    (fraction · scale_i)² / duration³ (constant velocity, θ²/s³), with the scales of
    :func:`rod_scales`. :func:`track` multiplies these by factors tuned on the recording.
    """
    if not (np.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be positive, got {duration}")
    if not (np.isfinite(fraction) and fraction > 0):
        raise ValueError(f"fraction must be positive, got {fraction}")
    sc = fraction * rod_scales(model)
    power = 1.0 if kind == "random_walk" else 3.0
    return ProcessModel(kind, sc ** 2 / duration ** power)


def _default_groups(model: Any) -> list[NDArray[np.int64]]:
    """Tuning groups of θ: load locations (s, c), distributed-load widths (w), and
    everything else (forces, dT).

    A width is only weakly observable (its curvature signature is of second order) and
    changes at its own pace, so it gets its own factor rather than sharing the
    locations' (which the data fix much more tightly)."""
    lm = getattr(model, "load_model", None)
    n = int(model.n_params)
    if lm is None:
        return [np.arange(n)]
    kinds = [nm.split(".")[-1] for nm in lm.names] + ["dT"] * (n - lm.n_params)
    loc = np.asarray([i for i, k in enumerate(kinds) if k in ("s", "c")], dtype=int)
    width = np.asarray([i for i, k in enumerate(kinds) if k == "w"], dtype=int)
    rest = np.asarray([i for i, k in enumerate(kinds) if k not in ("s", "c", "w")],
                      dtype=int)
    return [g for g in (loc, width, rest) if g.size]


# --------------------------------------------------------------------------- tuning
@dataclass(frozen=True, eq=False)
class NoiseTuning:
    """Result of :func:`tune_noise`.

    Attributes
    ----------
    process_scale : (G,) factors applied to the spectral density of each group
    measurement_scale : float, factor applied to R
    groups : tuple of (k,) int arrays, θ indices of each process-noise group
    process : ProcessModel, the tuned process model
    noise_cov : (m, m), the tuned R
    log_likelihood : float, (robust) innovation log-likelihood at the optimum
    n_evaluations : int, filter passes used
    """

    process_scale: NDArray[np.float64]
    measurement_scale: float
    groups: tuple[NDArray[np.int64], ...]
    process: ProcessModel
    noise_cov: NDArray[np.float64]
    log_likelihood: float
    n_evaluations: int
    diagnostics: Mapping[str, Any] = field(default_factory=dict)


def tune_noise(model: Any, process: ProcessModel, times: ArrayLike, measurements: ArrayLike,
               prior_mean: ArrayLike, prior_cov: ArrayLike, noise_cov: ArrayLike, *,
               tune_process: bool = True, tune_measurement: bool = True,
               groups: Sequence[ArrayLike] | None = None, gate: float | None = DEFAULT_GATE,
               bounds: tuple[float, float] = (1e-6, 1e6), max_evaluations: int = 150,
               xtol: float = 0.01, ftol: float = 1e-3,
               segments: Sequence[tuple[int, int, ArrayLike, ArrayLike]] | None = None
               ) -> NoiseTuning:
    """Fit scale factors of the process and measurement noise to a recording.

    Maximises the innovation log-likelihood of an extended Kalman filter pass over the
    recording with respect to log scale factors: one factor per group of θ components
    for the process noise (Q of the group's components, and of their rates, multiplied
    by it), one factor for R. Frames beyond the NIS gate are rejected in the pass and
    scored with the Huber-type tail of :func:`robust_log_likelihood`, so outliers
    do not drive the fit. One factor: ``scipy.optimize.minimize_scalar`` (bounded);
    several: Nelder–Mead on the log factors.

    Parameters
    ----------
    model, process, prior_mean, prior_cov, noise_cov
        As for the trackers (the starting point of the fit).
    times : (T,), measurements : (T, m)
    tune_process, tune_measurement : bool
        Which noise to fit (at least one).
    groups : sequence of index arrays, optional
        θ indices sharing one process factor (default: all θ in one group).
    gate : float or None
        NIS gate of the filter pass.
    bounds : (lo, hi)
        Range of every factor.
    max_evaluations : int
        Filter passes at most.
    xtol : float
        Tolerance on the log factors (0.01 ≈ 1 %).
    ftol : float
        Tolerance on the log-likelihood (Nelder–Mead).
    segments : sequence of (start, stop, prior_mean, prior_cov), optional
        Score only these frame ranges ``[start, stop)`` of the recording, each filtered
        independently from its own prior (e.g. a few stretches spread over a long
        recording); ``prior_mean``/``prior_cov`` of the call are then unused. Default:
        the whole recording from (``prior_mean``, ``prior_cov``).

    Returns
    -------
    NoiseTuning
    """
    from .kalman import EKFTracker

    if not (tune_process or tune_measurement):
        raise ValueError("tune_process and tune_measurement are both False: nothing to tune")
    lo, hi = float(bounds[0]), float(bounds[1])
    if not (0 < lo < 1 < hi < np.inf):
        raise ValueError(f"bounds must satisfy 0 < lo < 1 < hi, got {bounds}")
    n = int(model.n_params)
    if groups is None:
        grp = [np.arange(n)]
    else:
        grp = [np.atleast_1d(np.asarray(g, dtype=int)) for g in groups]
        allidx = np.concatenate(grp) if grp else np.zeros(0, int)
        if allidx.size == 0 or np.any(allidx < 0) or np.any(allidx >= n) or \
                np.unique(allidx).size != allidx.size:
            raise ValueError(f"groups must be disjoint, non-empty index arrays into θ (n={n})")
    R0 = _check_covariance("noise_cov", noise_cov, int(model.n_meas))
    t = _check_times(times)
    Z = np.asarray(measurements, dtype=float)
    if segments is None:
        segs = [(0, t.size, prior_mean, prior_cov)]
    else:
        segs = list(segments)
        for a, b, *_ in segs:
            if not (0 <= a < b <= t.size):
                raise ValueError(f"segments must be frame ranges inside [0, {t.size}), got "
                                 f"({a}, {b})")
    q0 = process.spectral_density
    n_q = len(grp) if tune_process else 0
    dim = n_q + (1 if tune_measurement else 0)
    box = (np.log(lo), np.log(hi))
    evals = {"n": 0}

    def unpack(u):
        qs = np.ones(len(grp))
        if tune_process:
            qs = np.exp(u[:n_q])
        rs = float(np.exp(u[n_q])) if tune_measurement else 1.0
        return qs, rs

    def scaled(qs):
        q = q0.copy()
        for g, s in zip(grp, qs):
            q[g] = q0[g] * s
        return process.with_density(q)

    def objective(u):
        u = np.clip(np.atleast_1d(u), *box)
        qs, rs = unpack(u)
        evals["n"] += 1
        ll = 0.0
        proc = scaled(qs)
        try:
            for a, b, m0, P0 in segs:
                trk = EKFTracker(model=model, process=proc, prior_mean=m0, prior_cov=P0,
                                 noise_cov=R0 * rs, gate=gate)
                ll += float(np.nansum(trk.forward(t[a:b], Z[a:b])["robust_log_likelihood"]))
        except (ConvergenceError, np.linalg.LinAlgError, FloatingPointError):
            return 1e300
        return -ll if np.isfinite(ll) else 1e300

    from scipy.optimize import minimize, minimize_scalar

    if dim == 1:
        res = minimize_scalar(objective, bounds=box, method="bounded",
                              options={"xatol": xtol, "maxiter": max_evaluations})
        u_opt = np.atleast_1d(res.x)
        f_opt = float(res.fun)
    else:
        u0 = np.zeros(dim)
        simplex = np.vstack([u0] + [u0 + np.log(10.0) * np.eye(dim)[i] for i in range(dim)])
        res = minimize(objective, u0, method="Nelder-Mead",
                       options={"initial_simplex": simplex, "xatol": xtol, "fatol": ftol,
                                "maxfev": max_evaluations})
        u_opt = np.clip(res.x, *box)
        f_opt = float(res.fun)
    qs, rs = unpack(u_opt)
    return NoiseTuning(process_scale=qs, measurement_scale=rs, groups=tuple(grp),
                       process=scaled(qs), noise_cov=R0 * rs, log_likelihood=-f_opt,
                       n_evaluations=evals["n"],
                       diagnostics={"at_bound": bool(np.any(np.isclose(u_opt, box[0]) |
                                                            np.isclose(u_opt, box[1])))})


# --------------------------------------------------------------------------- initialisation
def initial_state(model: MeasurementModel, measurements: NDArray[np.float64],
                  process: ProcessModel, *, noise_std: Any = None, noise_pm: Any = None,
                  prior: Estimate | tuple[ArrayLike, ArrayLike] | None = None,
                  rate_std: ArrayLike | None = None, inflation: float = PRIOR_INFLATION
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64], dict]:
    """Prior (mean, cov) of the state at the first frame.

    From ``prior`` when given (an Estimate or (mean, cov) of θ or of the full state);
    otherwise from the snapshot estimator on the first frame with enough valid rows,
    its covariance multiplied by ``inflation`` (the tracker processes that frame again)
    and location variances capped at (hi − lo)²/12. Rates (constant velocity) get mean
    zero and standard deviation ``rate_std`` (default: 10 × rod scale / 1 s).

    Parameters
    ----------
    model : MeasurementModel
    measurements : (T, m) 1-D measurement vectors of the recording
    process : ProcessModel
    noise_std : curvature-level noise std (1/m), scalar or broadcastable to (M, 2)
    noise_pm : wavelength-level noise std (pm)
    prior, rate_std, inflation : see above

    Returns
    -------
    mean (n_state,), cov (n_state, n_state), info (dict: "source", "frame")
    """
    n, ns = int(model.n_params), process.n_state
    if rate_std is None:
        rate_std = 10.0 * rod_scales(model)
    rate_std = np.broadcast_to(np.asarray(rate_std, dtype=float), (n,))
    if prior is not None:
        if isinstance(prior, Estimate):
            mean, cov = prior.mean, prior.cov
        else:
            try:
                mean, cov = prior
            except (TypeError, ValueError):
                raise ValueError("prior must be an Estimate or a (mean, cov) pair") from None
        mean = np.asarray(mean, dtype=float)
        cov = np.asarray(cov, dtype=float)
        if mean.shape == (ns,) and cov.shape == (ns, ns):
            return (_check_vector("prior mean", mean, ns),
                    _check_covariance("prior cov", cov, ns), {"source": "prior", "frame": None})
        mean = _check_vector("prior mean", mean, n)
        cov = _check_covariance("prior cov", cov, n)
        info = {"source": "prior", "frame": None}
    else:
        mean, cov, info = _snapshot_prior(model, measurements, noise_std, noise_pm)
        cov = cov * float(inflation)
    if ns > n:
        mean = np.concatenate([mean, np.zeros(n)])
        full = np.zeros((ns, ns))
        full[:n, :n] = cov
        full[n:, n:] = np.diag(rate_std ** 2)
        cov = full
    cons = StateConstraints.from_model(model)
    return cons.clip(mean), guard_covariance(cons.cap(cov)), info


def snapshot_frame(model: MeasurementModel, z: NDArray[np.float64], *, noise_std: Any = None,
                   noise_pm: Any = None, initial: ArrayLike | None = None,
                   warm_check: float | None = None
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """Snapshot estimate of θ from one 1-D measurement vector: (mean (n,), cov (n, n),
    χ² p-value of the fit).

    The one place where the trackers call the snapshot estimator: at curvature level
    :func:`~fbgfilter.estimators.snapshot.estimate_snapshot`, at wavelength level
    :func:`~fbgfilter.estimators.snapshot.estimate_snapshot_wavelengths` (whose θ has no
    "dT": a temperature change gets 0 ± 10 K). ``initial`` (θ of the loads) warm-starts
    the fit; with ``warm_check`` a poor warm fit is refitted from cold starts (see
    ``estimate_snapshot``); without ``initial`` the fit starts cold. Raises ValueError
    or ConvergenceError when the fit is impossible.
    """
    from .snapshot import estimate_snapshot, estimate_snapshot_wavelengths

    lm = model.load_model
    n = int(model.n_params)
    kw = {"axial": lm.axial, "options": model.options, "warm_check": warm_check}
    if initial is not None:
        kw["initial"] = np.asarray(initial, dtype=float)[: lm.n_params]
    if model.level == "curvature":
        M = model.n_stations
        sd = np.broadcast_to(np.asarray(noise_std, dtype=float), (M, 2))
        est = estimate_snapshot(model.rod, model.stations, z.reshape(M, 2), sd, lm.spec, **kw)
    else:
        fib = model.fiber
        est = estimate_snapshot_wavelengths(model.rod, fib,
                                            z.reshape(fib.n_stations, fib.n_cores),
                                            noise_pm=noise_pm, loads=lm.spec, **kw)
    mean = np.asarray(est.mean, dtype=float)
    cov = np.asarray(est.cov, dtype=float)
    if n > mean.size:  # "dT"
        mean = np.concatenate([mean, [0.0]])
        full = np.zeros((n, n))
        full[:-1, :-1] = cov
        full[-1, -1] = 10.0 ** 2
        cov = full
    return mean, cov, float(est.diagnostics.get("p_value", np.nan))


def _snapshot_prior(model: MeasurementModel, Z: NDArray[np.float64], noise_std, noise_pm
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64], dict]:
    """Snapshot estimate of the first frame with enough valid rows (tries up to five)."""
    n = int(model.n_params)
    counts = np.sum(~np.isnan(Z), axis=1)
    need = max(n + 1, 2 * model.load_model.n_params)
    usable = np.flatnonzero(counts >= need)
    if usable.size == 0:
        raise ValueError(f"no frame has the {need} valid measurement rows needed to "
                         f"initialise {n} parameters; pass a prior")
    last_err: Exception | None = None
    for k in usable[:5]:
        try:
            mean, cov, _ = snapshot_frame(model, Z[k], noise_std=noise_std,
                                          noise_pm=noise_pm)
        except (ValueError, ConvergenceError) as err:
            last_err = err
            continue
        return mean, cov, {"source": "snapshot", "frame": int(k)}
    raise ValueError(f"the snapshot estimator failed on the first usable frames "
                     f"({last_err}); pass a prior") from last_err


def snapshot_reinitialiser(model: MeasurementModel, *, noise_std: Any = None,
                           noise_pm: Any = None, gate: float | None = DEFAULT_GATE,
                           inflation: float = PRIOR_INFLATION
                           ) -> Callable[[float, NDArray[np.float64], NDArray[np.float64], int],
                                         Any]:
    """A ``reinitialise`` hook for the trackers, based on the snapshot estimator.

    Called on a gated frame, it fits the frame alone: if the fit is good (χ² p-value at
    least 1 − ``gate``), the frame is consistent with the load model — the load really
    changed — and the hook returns the fit (covariance × ``inflation``, since the
    tracker then processes the same frame); a frame with gross errors fits badly and the
    hook returns None (it stays rejected). The first gated frame of a run is fitted warm
    from the prediction only (cheap); later consecutive ones also from cold starts.
    """
    need = max(int(model.n_params) + 1, 2 * model.load_model.n_params)
    p_min = 1.0 - (DEFAULT_GATE if gate is None else float(gate))

    def reinitialise(t: float, z: NDArray[np.float64], theta_pred: NDArray[np.float64],
                     n_gated: int):
        if np.count_nonzero(~np.isnan(z)) < need:
            return None
        try:
            mean, cov, p = snapshot_frame(model, z, noise_std=noise_std, noise_pm=noise_pm,
                                          initial=theta_pred,
                                          warm_check=p_min if n_gated > 1 else None)
        except (ValueError, ConvergenceError):
            return None
        if not (p >= p_min):
            return None
        return mean, cov * float(inflation)

    return reinitialise


def tuning_frames(n_frames: int, frames: int = DEFAULT_TUNE_FRAMES) -> NDArray[np.int64]:
    """Frames the automatic tuning scores: all of a recording with at most ``frames``
    frames, else ``frames`` frames spread evenly over it (every k-th).

    Spreading the frames (rather than scoring the first ones, or a few short stretches)
    lets the fit see how the loads move over the whole recording: a slow motion looks
    linear over a short stretch, where the likelihood of a constant-velocity model then
    prefers (wrongly) no process noise at all. The process noise is a spectral density,
    so it is estimated at the coarser frame interval and applies at the full rate."""
    if n_frames <= frames:
        return np.arange(n_frames)
    return np.unique(np.linspace(0, n_frames - 1, int(frames)).round().astype(int))


#: filter passes at most per candidate of the automatic tuning (a candidate that fits
#: the recording badly, e.g. constant velocity for a jittering load, converges slowly
#: and is not chosen anyway)
AUTO_MAX_EVALUATIONS = 60
#: :func:`track` warns when more than this fraction of the frames was re-acquired
REACQUIRE_WARN_FRACTION = 0.1
#: process kinds that ``process="auto"`` chooses between
AUTO_PROCESSES = ("random_walk", "constant_velocity")


@dataclass(frozen=True, eq=False)
class ProcessChoice:
    """Result of :func:`choose_process`: the process model a tracker should use.

    Attributes
    ----------
    process : ProcessModel
    prior_mean : (n_state,), prior_cov : (n_state, n_state)
        The tracker's prior for that process model.
    initial : dict
        How the prior was obtained ("source", "frame").
    tuning : NoiseTuning or None
        The fit of the chosen model (None when the noise was not tuned).
    log_likelihood : dict
        Innovation log-likelihood on the tuning frames of each candidate kind.
    n_evaluations : int
        Filter passes over the tuning frames, all candidates together.
    """

    process: ProcessModel
    prior_mean: NDArray[np.float64]
    prior_cov: NDArray[np.float64]
    initial: dict
    tuning: NoiseTuning | None
    log_likelihood: Mapping[str, float]
    n_evaluations: int = 0


def choose_process(model: Any, times: ArrayLike, measurements: ArrayLike,
                   noise_cov: ArrayLike, *, process: str | ProcessModel = "auto",
                   process_noise: str | ArrayLike = "auto",
                   noise_std: Any = None, noise_pm: Any = None,
                   prior: Estimate | tuple[ArrayLike, ArrayLike] | None = None,
                   gate: float | None = DEFAULT_GATE,
                   tune_frames: int = DEFAULT_TUNE_FRAMES) -> ProcessChoice:
    """The process model (motion model and noise) and prior of :func:`track`.

    Parameters
    ----------
    model : MeasurementModel
    times : (T,) s, measurements : (T, m)
    noise_cov : (m, m) measurement noise covariance R
    process : {"auto", "random_walk", "constant_velocity"} or ProcessModel
        "auto": fit both kinds and keep the one with the larger innovation
        log-likelihood on the tuning frames (both have one noise factor per group, so
        this is also the AIC choice). A ProcessModel is used as it is.
    process_noise : "auto", "rod" or (n,) array_like
        "auto": rod-scale density tuned on the frames of :func:`tuning_frames`; "rod":
        the rod-scale density untuned ("auto" kinds then compared by the likelihood of
        one pass each); an array: q per θ component of the named kind (of a random
        walk with ``process="auto"``).
    noise_std, noise_pm, prior : as for :func:`track`
    gate : NIS gate of the tuning passes
    tune_frames : int, frames scored (spread over the recording)

    Returns
    -------
    ProcessChoice
    """
    t = _check_times(times)
    Z = np.asarray(measurements, dtype=float)
    T, n = t.size, int(model.n_params)
    if int(tune_frames) != tune_frames or tune_frames < 3:
        raise ValueError(f"tune_frames must be an integer >= 3, got {tune_frames}")
    duration = float(t[-1] - t[0]) if T > 1 else 1.0
    if isinstance(process, ProcessModel):
        if process.n_params != n:
            raise ValueError(f"process has {process.n_params} parameters, the model {n}")
        x0, P0, info = initial_state(model, Z, process, noise_std=noise_std,
                                     noise_pm=noise_pm, prior=prior)
        return ProcessChoice(process, x0, P0, info, None, {}, 0)
    kind = str(process)
    if kind not in ("auto",) + AUTO_PROCESSES:
        raise ValueError(f"process must be 'auto', 'random_walk', 'constant_velocity' or a "
                         f"ProcessModel, got {process!r}")
    kinds = AUTO_PROCESSES if kind == "auto" else (kind,)
    if isinstance(process_noise, str):
        if process_noise not in ("auto", "rod"):
            raise ValueError(f"process_noise must be 'auto', 'rod' or an array, got "
                             f"{process_noise!r}")
        candidates = [default_process_noise(model, k, duration) for k in kinds]
    else:
        q = np.broadcast_to(np.asarray(process_noise, dtype=float), (n,))
        # densities of one kind: with "auto" they are a random walk's (θ²/s)
        candidates = [ProcessModel("random_walk" if kind == "auto" else kind, q)]
    tune = isinstance(process_noise, str) and process_noise == "auto" and T > 2
    idx = tuning_frames(T, int(tune_frames))
    R = _check_covariance("noise_cov", noise_cov, int(model.n_meas))
    x0, P0, info = initial_state(model, Z, candidates[0], noise_std=noise_std,
                                 noise_pm=noise_pm, prior=prior)
    results = []
    passes = 0
    for proc in candidates:
        if proc.n_state == x0.size:
            m0, C0 = x0, P0
        else:   # the same θ prior, with (or without) rates
            m0, C0, _ = initial_state(model, Z, proc, prior=(x0[:n], P0[:n, :n]))
        tuning = None
        if tune:
            tuning = tune_noise(model, proc, t[idx], Z[idx], m0, C0, R,
                                tune_measurement=False, groups=_default_groups(model),
                                gate=gate, xtol=0.1, ftol=0.5,
                                max_evaluations=AUTO_MAX_EVALUATIONS)
            proc, ll = tuning.process, tuning.log_likelihood
            passes += tuning.n_evaluations
        elif len(candidates) > 1:
            from .kalman import EKFTracker

            fw = EKFTracker(model=model, process=proc, prior_mean=m0, prior_cov=C0,
                            noise_cov=R, gate=gate).forward(t[idx], Z[idx])
            ll = float(np.nansum(fw["robust_log_likelihood"]))
            passes += 1
        else:
            ll = float("nan")
        results.append((proc, m0, C0, tuning, ll))
    best = max(range(len(results)),
               key=lambda i: results[i][4] if np.isfinite(results[i][4]) else -np.inf)
    proc, m0, C0, tuning, _ = results[best]
    if tuning is not None and tuning.diagnostics["at_bound"]:
        warnings.warn(f"the tuned process-noise factors {tuning.process_scale} "
                      f"({proc.kind}) reached their bounds: the tuning frames hardly "
                      f"constrain the noise (e.g. a load that does not move within them); "
                      f"check the result or pass process_noise explicitly",
                      RuntimeWarning, stacklevel=3)
    lls = {r[0].kind: r[4] for r in results} if len(results) > 1 else {}
    return ProcessChoice(proc, m0, C0, info, tuning, lls, passes)


# --------------------------------------------------------------------------- façade
def make_tracker(method: str, *, model: Any, process: ProcessModel, prior_mean: ArrayLike,
                 prior_cov: ArrayLike, noise_cov: ArrayLike, gate: float | None = DEFAULT_GATE,
                 robust: float | None = None, lag: float | None = None, **kwargs: Any):
    """The tracker of a :func:`track` method name ("ekf", "iekf", "ukf", "ekf-rts",
    "iekf-rts", "ukf-rts", "smoother", "isam2", "fixed-lag"). ``gate`` applies to the
    Kalman filters, ``robust`` (Huber threshold) and ``lag`` (s, fixed-lag) to the
    factor graphs; extra keyword arguments go to the tracker's constructor."""
    method = str(method).lower()
    common = dict(model=model, process=process, prior_mean=prior_mean, prior_cov=prior_cov,
                  noise_cov=noise_cov)
    if method in _KALMAN_METHODS:
        from .kalman import EKFTracker, UKFTracker

        smooth = method.endswith("-rts")
        base = method.split("-")[0]
        if base == "ukf":
            return UKFTracker(**common, gate=gate, smooth=smooth, **kwargs)
        iters = kwargs.pop("iterations", 5 if base == "iekf" else 1)
        return EKFTracker(**common, gate=gate, smooth=smooth, iterations=iters, **kwargs)
    if method in ("smoother", "isam2", "fixed-lag"):
        from . import graph

        if method == "smoother":
            return graph.GraphSmoother(**common, robust=robust, **kwargs)
        if method == "isam2":
            return graph.ISAM2Tracker(**common, robust=robust, **kwargs)
        if lag is None:
            raise ValueError("method='fixed-lag' needs lag (seconds)")
        return graph.FixedLagTracker(**common, robust=robust, lag=lag, **kwargs)
    raise ValueError(f"method must be one of {METHODS}, got {method!r}")


def track(times: ArrayLike, curvature: ArrayLike | None = None, *, rod: Rod,
          stations: ArrayLike | None = None, loads: str | LoadModel = "point:1",
          method: str = "ukf", noise_std: float | ArrayLike = 0.02,
          wavelengths: ArrayLike | None = None, fiber: MulticoreFiber | None = None,
          noise_pm: float | ArrayLike = 1.0, temperature: bool = False,
          process: str | ProcessModel = "auto",
          process_noise: str | ArrayLike = "auto",
          prior: Estimate | tuple[ArrayLike, ArrayLike] | None = None,
          gate: float | None = DEFAULT_GATE, robust: float | None = None,
          lag: float | None = None, tune_frames: int = DEFAULT_TUNE_FRAMES,
          axial: bool = False, options: SolverOptions = SolverOptions(),
          **tracker_kwargs: Any) -> EstimateSeries:
    """Track the loads on a rod over a recording — the one-call entry point.

    Curvature level: ``track(times, curvature, rod=rod, stations=stations, ...)``.
    Wavelength level: ``track(times, wavelengths=wl, fiber=fiber, rod=rod, noise_pm=1.0)``
    (the fiber's stations are the measurement stations; pass ``temperature=True`` to
    estimate a uniform temperature change "dT" as well).

    Parameters
    ----------
    times : (T,) array_like
        Strictly increasing time stamps, s (irregular steps allowed).
    curvature : (T, M, 2) array_like
        Measured (u1, u2) per frame and station, 1/m; NaN for a missing grating, an
        all-NaN frame is a dropped frame.
    rod : Rod
    stations : (M,) array_like
        Grating arc lengths, m (curvature level).
    loads : str or LoadModel
        Load hypothesis tracked, e.g. "point:1", "point:2", "point:1+dist:1".
    method : str
        "ekf", "iekf" (iterated EKF), "ukf", "ekf-rts", "iekf-rts", "ukf-rts" (filter +
        Rauch–Tung–Striebel smoother), or the factor graphs "smoother" (gtsam batch),
        "isam2", "fixed-lag" (needs ``lag``, s).
    noise_std : float or array_like broadcastable to (M, 2)
        Curvature noise standard deviation, 1/m.
    wavelengths : (T, M, C) array_like, optional
        Measured Bragg wavelengths, nm (wavelength level, with ``fiber``).
    fiber : MulticoreFiber, optional
    noise_pm : float or array_like broadcastable to (M, C)
        Wavelength noise standard deviation, pm (wavelength level).
    temperature : bool
        Wavelength level: also track a uniform temperature change dT (K).
    process : {"auto", "random_walk", "constant_velocity"} or ProcessModel
        Motion model of θ. "auto" (default): both kinds are fitted (see
        ``process_noise``) and the one with the larger innovation log-likelihood on the
        tuning frames is used (:func:`choose_process`) — constant velocity for loads
        that move smoothly, random walk for loads that jump or jitter. With constant
        velocity the state holds θ and its rates ("<name>.rate"): ``mean`` is then
        (T, 2n), and ``series.theta`` is always θ (T, n). A ProcessModel fixes the
        process noise too.
    process_noise : "auto", "rod" or (n,) array_like
        Spectral density of the process noise.

        * "auto" (default): start from the rod-scale density of
          :func:`default_process_noise` (every component wanders by 10 % of its rod scale
          — L for locations and widths, EI/L² for forces and resultants, 1 K for dT —
          over the recording's duration), then fit one factor for the locations, one for
          the widths of distributed loads and one for everything else to ``tune_frames``
          frames (the whole recording if shorter, else that many spread evenly over it,
          :func:`tuning_frames`) by maximising the EKF innovation log-likelihood
          (:func:`tune_noise`; R stays as given by ``noise_std``/``noise_pm``). Costs
          about 30–60 EKF passes over those frames per candidate kind.
        * "rod": the rod-scale density, untuned.
        * an array: q per θ component (θ²/s for a random walk, θ²/s³ for constant
          velocity; with ``process="auto"`` an array is a random walk's density).
    prior : Estimate or (mean, cov), optional
        Prior of θ (or of the full state) at the first frame. Default: the snapshot
        estimate of the first usable frame with its covariance × 100.
    gate : float or None
        NIS gate probability of the Kalman filters (default 0.999).
    robust : float, optional
        Huber threshold of the factor-graph methods.
    lag : float, optional
        Smoother lag, s ("fixed-lag").
    tune_frames : int
        Frames scored by the "auto" tuning (default 300).
    axial : bool
        Track the axial force component of point loads too.
    options : SolverOptions
        Rod discretisation.
    **tracker_kwargs
        Passed to the tracker (e.g. ``alpha`` for the UKF, ``iterations`` for the IEKF).

    Returns
    -------
    EstimateSeries
        ``times``, ``mean`` (T, n_state), ``cov`` (T, n_state, n_state), ``theta``
        (T, n), ``names``, ``loads(k)``,
        ``magnitudes``/``magnitude_std``, ``nis``, ``log_likelihood``, ``rejected``;
        diagnostics also hold "method", "process" (the ProcessModel used), "noise_cov",
        "initial" (how the prior was obtained), "tuning" (a NoiseTuning or None) and
        "process_log_likelihood" (kind -> log-likelihood of the candidates of
        ``process="auto"``) and "tuning_passes" (EKF passes the choice took).
    """
    t = _check_times(times)
    T = t.size
    if isinstance(loads, LoadModel):
        lm = loads
    else:
        lm = LoadModel.from_spec(loads, rod.length, axial=axial)
    if wavelengths is not None or fiber is not None:
        if curvature is not None:
            raise ValueError("pass either curvature (with stations) or wavelengths (with "
                             "fiber), not both")
        if wavelengths is None or fiber is None:
            raise ValueError("the wavelength level needs both wavelengths and fiber")
        data = np.asarray(wavelengths, dtype=float)
        shape = (T, fiber.n_stations, fiber.n_cores)
        if data.shape != shape:
            raise ValueError(f"wavelengths must have shape {shape} (T, M, cores), got "
                             f"{data.shape}")
        model = MeasurementModel(rod, fiber.stations, lm, fiber=fiber, level="wavelength",
                                 temperature=temperature, options=options)
        sd = np.broadcast_to(np.asarray(noise_pm, dtype=float),
                             (fiber.n_stations, fiber.n_cores)).reshape(-1)
    else:
        if curvature is None:
            raise ValueError("pass curvature (T, M, 2) with stations, or wavelengths with "
                             "fiber")
        if stations is None:
            raise ValueError("the curvature level needs stations (M,)")
        if temperature:
            raise ValueError("temperature applies to the wavelength level only")
        model = MeasurementModel(rod, stations, lm, options=options)
        M = model.n_stations
        data = np.asarray(curvature, dtype=float)
        if data.shape != (T, M, 2):
            raise ValueError(f"curvature must have shape ({T}, {M}, 2) (T, M, 2), got "
                             f"{data.shape}")
        sd = check_curvature_std(noise_std, M).reshape(-1)
    if np.any(np.isinf(data)):
        raise ValueError("measurements must not contain inf (use NaN for missing values)")
    Z = data.reshape(T, -1)
    R = model.noise_covariance(sd)
    n = model.n_params

    choice = choose_process(model, t, Z, R, process=process, process_noise=process_noise,
                            noise_std=noise_std, noise_pm=noise_pm, prior=prior, gate=gate,
                            tune_frames=tune_frames)
    proc, x0, P0 = choice.process, choice.prior_mean, choice.prior_cov

    if method.lower() in _KALMAN_METHODS and "reinitialise" not in tracker_kwargs:
        tracker_kwargs["reinitialise"] = snapshot_reinitialiser(model, noise_std=noise_std,
                                                                noise_pm=noise_pm, gate=gate)
    tracker = make_tracker(method, model=model, process=proc, prior_mean=x0, prior_cov=P0,
                           noise_cov=R, gate=gate, robust=robust, lag=lag, **tracker_kwargs)
    series = tracker.run(t, Z)
    diag = dict(series.diagnostics)
    n_reacq = int(np.sum(diag.get("reacquired", 0)))
    if n_reacq > max(5, REACQUIRE_WARN_FRACTION * T):
        warnings.warn(f"the track was re-acquired from a snapshot in {n_reacq} of {T} frames: "
                      f"the frames keep disagreeing with the prediction (a load model with "
                      f"too few loads, too little process noise, or noise_std too small); "
                      f"the estimates are then close to per-frame snapshots",
                      RuntimeWarning, stacklevel=2)
    diag.update({"method": method, "process": proc, "noise_cov": R,
                 "initial": choice.initial, "tuning": choice.tuning,
                 "process_log_likelihood": dict(choice.log_likelihood),
                 "tuning_passes": choice.n_evaluations, "model": model})
    return EstimateSeries(series.times, series.mean, series.cov, series.names,
                          series.load_model, nis=series.nis,
                          log_likelihood=series.log_likelihood, rejected=series.rejected,
                          diagnostics=diag)
