"""The sequential-tracker base: what every recursive (filtering) tracker shares.

Every tracker (Kalman filters in :mod:`fbgfilter.estimators.kalman`, factor graphs in
:mod:`fbgfilter.estimators.graph`) has one interface::

    tracker = Tracker(model=..., process=..., prior_mean=..., prior_cov=..., <options>)
    tracker.step(t, z) -> Estimate            # online; z (m,) with NaN rows, or None
    tracker.run(times, measurements) -> EstimateSeries   # offline

with the measurement noise R taken from ``model.noise_cov`` (:func:`model_noise_cov`).
The state is θ (random walk) or (θ, θ̇) (constant velocity; rate names "<name>.rate").
Measurements are 1-D model-space frames (m,) (see :meth:`fbgfilter.Sensor.model_measurements`).

This module holds the filtering logic that does not depend on filterpy:

* measurement masking: NaN rows are left out of an update; an all-NaN (or ``None``)
  measurement is a dropped frame (predict only);
* NIS gating: a frame whose normalised innovation squared exceeds the ``gate`` quantile
  of χ²(rows) is rejected (predict only) and reported — unless the frame fits the load
  model on its own (the ``reinitialise`` hook; :func:`fbgfilter.track` uses the snapshot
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
* the defaults every tracker shares (``DEFAULT_*``) and the rod's scales of θ.

The Gaussian algebra itself (update, innovation statistics, RTS) is in
:mod:`fbgfilter.estimators.gaussian`.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping, NamedTuple, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import chdtri  # scipy.stats costs ~0.5 s at import

from ..estimate import Estimate, EstimateSeries
from ..rod import ConvergenceError
from ..process import ProcessModel
from .._validate import check_covariance as _check_covariance
from .._validate import check_times as _check_times
from .gaussian import log_likelihood, robust_log_likelihood
from .gaussian_compiled import force_significant, symmetric_positive_definite

__all__ = [
    "DEFAULT_FREEZE_SNR",
    "DEFAULT_GATE",
    "DEFAULT_MAX_REJECTIONS",
    "EIG_FLOOR",
    "Innovation",
    "SequentialTracker",
    "StateConstraints",
    "check_gate",
    "guard_covariance",
    "model_noise_cov",
    "nis_threshold",
    "rod_scales",
    "state_names",
    "with_noise_cov",
]

#: default NIS gate: frames beyond the 0.999 quantile of χ²(rows) are rejected
DEFAULT_GATE = 0.999
#: consecutive rejected frames after which the track is considered lost
DEFAULT_MAX_REJECTIONS = 5
#: locations of loads weaker than this many standard deviations are not updated
DEFAULT_FREEZE_SNR = 3.0
#: eigenvalues of a covariance are floored at this fraction of the largest
EIG_FLOOR = 1e-12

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
    P, ok = symmetric_positive_definite(np.asarray(P, dtype=float))
    if not ok:
        w, V = np.linalg.eigh(P)
        top = max(float(w.max()), np.finfo(float).tiny)
        w = np.maximum(w, floor * top)
        P = (V * w) @ V.T
        P = 0.5 * (P + P.T)  # exactly symmetric (the product is not, in rounding)
    return P


def model_noise_cov(model: Any) -> NDArray[np.float64]:
    """The measurement noise covariance R (m, m) of a model (``model.noise_cov``), checked.

    Raises
    ------
    ValueError
        The model carries no R (a sensor with an unknown noise), or R is not an (m, m)
        symmetric positive-definite matrix.
    """
    R = getattr(model, "noise_cov", None)
    if R is None:
        raise ValueError("the trackers take the measurement noise R from model.noise_cov, "
                         "which is None: build the model with sensor.model(loads) from a "
                         "sensor with a known noise (noise_std or noise_pm), or pass "
                         "MeasurementModel(..., noise_cov=R)")
    return _check_covariance("noise_cov", R, int(model.n_meas))


def with_noise_cov(model: Any, noise_cov: NDArray[np.float64]) -> Any:
    """The same model with another measurement noise covariance R (a new object:
    ``dataclasses.replace`` for a dataclass such as MeasurementModel, else a shallow
    copy with ``noise_cov`` set)."""
    if dataclasses.is_dataclass(model):
        return dataclasses.replace(model, noise_cov=noise_cov)
    out = copy.copy(model)
    out.noise_cov = noise_cov
    return out


def rod_scales(model: Any) -> NDArray[np.float64]:
    """Typical magnitude of each θ component from the rod's scales, (n,).

    Locations and widths: the rod length L (m). Forces (point loads and distributed
    loads' resultants): EI/L² (N), the force that bends the rod to a curvature of about
    1/L. Temperature change "dT": 1 K. (The default process noise and the rate prior
    of a constant-velocity state are set from these.)
    """
    rod = model.rod
    L, EI = rod.length, rod.EI
    unit_scale = {"m": L, "N": EI / L ** 2}
    lm = model.load_model
    out = [unit_scale[u] for u in lm.units]
    out += [1.0] * (int(model.n_params) - lm.n_params)  # dT
    return np.asarray(out, dtype=float)


def _significant(x: NDArray[np.float64], P: NDArray[np.float64], fi: NDArray[np.int64],
                 snr: float) -> bool:
    """Is the load's force magnitude |f| (a distributed load's resultant) at least
    ``snr`` standard deviations (delta method, as ``LoadModel.magnitudes``)?"""
    return bool(force_significant(x, P, fi, float(snr)))


def check_vector(name: str, value: ArrayLike, n: int) -> NDArray[np.float64]:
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
    rate_offset : int or None
        In a constant-velocity state (θ, θ̇) of ``2 × rate_offset`` entries the rate of
        component i is at i + ``rate_offset``; :meth:`clip` then also stops the rate of a
        component at a bound from pointing out of it.
    """

    index: NDArray[np.int64]
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    variance_cap: NDArray[np.float64]
    rate_offset: int | None = None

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
        n = getattr(model, "n_params", None)
        return cls(idx, lo, hi, (hi - lo) ** 2 / 12.0,
                   None if n is None else int(n))

    def __post_init__(self) -> None:
        # the same bounds as plain floats, for the per-frame test of :meth:`binding`
        object.__setattr__(self, "_bounds", tuple(zip(
            self.index.tolist(), self.lower.tolist(), self.upper.tolist(),
            self.variance_cap.tolist())))

    @property
    def active(self) -> bool:
        return self.index.size > 0

    def binding(self, x: NDArray[np.float64], P: NDArray[np.float64]) -> bool:
        """Could :meth:`clip` or :meth:`cap` change (x, P)? False when every constrained
        component lies strictly inside its bounds with a variance within its cap (the
        common case, tested without numpy calls); True also for a NaN."""
        for i, lo, hi, cap in self._bounds:
            v = x[i]
            if not (lo < v < hi) or not (P[i, i] <= cap):
                return True
        return False

    def clip(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """x (..., n_state) with the constrained components clipped (new array); in a
        constant-velocity state the rate of a component at its bound no longer points
        out of it (else every prediction would carry the location past the bound again
        and the clipped mean would stick there: seen with a load near the tip and 3–4
        stations, where the updates move a location by millimetres)."""
        x = np.array(x, dtype=float)
        if self.active:
            c = np.clip(x[..., self.index], self.lower, self.upper)
            x[..., self.index] = c
            n = self.rate_offset
            if n is not None and x.shape[-1] == 2 * n:
                r = self.index + n
                rate = np.where(c >= self.upper, np.minimum(x[..., r], 0.0), x[..., r])
                x[..., r] = np.where(c <= self.lower, np.maximum(rate, 0.0), rate)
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


def _frame_record(t: float, F, x_pred, P_pred, x_model, P_model, n_valid: int) -> dict:
    """A frame's record before its update (see :meth:`SequentialTracker.forward`): the
    prediction ("x_pred_model", "P_pred_model" before the bounds), the statistics NaN, no
    event flagged; ``n_valid`` rows (0: a dropped frame)."""
    return {"t": t, "F": F, "x_pred": x_pred, "P_pred": P_pred, "x_pred_model": x_model,
            "P_pred_model": P_model, "nis": np.nan, "log_likelihood": np.nan,
            "robust_log_likelihood": np.nan, "n_valid": n_valid, "dropped": n_valid == 0,
            "gated": False, "solver_failed": False, "reacquired": False, "logdet": np.nan}


# --------------------------------------------------------------------------- base tracker
class Innovation(NamedTuple):
    """What a filter's update hands back: NIS and log|S| at the prediction, and the final
    gain K (n_state, rows), cross-covariance C = K S (n_state, rows) of state and
    measurement, and innovation y of the update, so that the posterior is x_pred + K y
    with covariance P_pred − K Cᵀ."""

    nis: float
    logdet: float
    gain: NDArray[np.float64]
    cross: NDArray[np.float64]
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
        ``n_meas``, ``n_params``, ``names`` and ``noise_cov`` (R, (m, m)); optionally
        ``load_model`` (a ``LoadModel``: locations are then kept on the rod and the
        estimates carry it).
    process : ProcessModel
    prior_mean : (n_state,) array_like
        Mean of the state at the first step's time (or at ``t0``).
    prior_cov : (n_state, n_state) array_like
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
        θ from the frame alone (or the full state, (n_state,) and (n_state, n_state),
        rates included; with θ alone the rates are kept) (e.g.
        :func:`fbgfilter.estimators.initialisation.snapshot_reinitialiser`), called on a frame
        beyond the gate (``n_gated``: consecutive gated frames including this one). A
        result means the frame fits the load model on its own — the load really changed
        — and the tracker re-initialises θ from it and accepts the frame; None keeps the
        frame rejected (an outlier). Also used when the track is lost.
    t0 : float, optional
        Time of the prior, s (default: the first step's time).
    """

    def __init__(self, *, model: Any, process: ProcessModel, prior_mean: ArrayLike,
                 prior_cov: ArrayLike, gate: float | None = DEFAULT_GATE,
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
        self.prior_mean = check_vector("prior_mean", prior_mean, self.n_state)
        self.prior_cov = _check_covariance("prior_cov", prior_cov, self.n_state)
        self.noise_cov = model_noise_cov(model)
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
        if self.freeze_snr is None or lm is None or not hasattr(lm, "blocks"):
            return []
        groups = []
        for block in lm.blocks:
            idx = [block.location] + ([] if block.width is None else [block.width])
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
        if math.isfinite(float(zz @ zz)):  # the common case: every row present (one dot
            # product finds NaN and inf; an overflow only takes the slow path below)
            return zz, None, self.noise_cov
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
        if not math.isfinite(t):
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
        x_model = P_model = None
        if self.constraints.binding(x, P):
            Pc = self.constraints.cap(P)
            # the predicted mean is projected onto the bounds too: a rate can carry a
            # location past the tip, where the measurement no longer depends on it (the
            # load model clips it to the rod), and the update could not pull it back
            xc = self.constraints.clip(x)
            if Pc is not P or not np.array_equal(xc, x):
                x_model, P_model = np.array(x, dtype=float), np.array(P, dtype=float)
                self._set_state(xc, Pc)
                x, P = xc, Pc
        x_pred, P_pred = x.copy(), P.copy()
        self._t = t
        # the prediction as the process model gives it, F x + w (before the bounds): the
        # smoother's (its gain needs P_pred = F P Fᵀ + Q; a capped variance breaks that
        # identity and gave gains of ~1e3 where a location was unobservable)
        if x_model is None:
            x_model, P_model = x_pred, P_pred
        rec = _frame_record(t, F, x_pred, P_pred, x_model, P_model,
                            0 if meas is None else meas[0].size)
        if meas is None:
            return self._finish(rec)
        zv, rows, Rv = meas
        dof = zv.size
        thr = self._threshold(dof)
        ungated = self.max_rejections is not None and self._n_gated >= self.max_rejections
        if ungated:  # lost: re-initialise from this frame or widen the prediction
            new = self._call_reinitialise(t, z, x_pred)
            x_pred, P_pred = self._reacquire(x_pred, P_pred, new)
            rec["x_pred"], rec["P_pred"], rec["reacquired"] = x_pred, P_pred, True
        try:
            stats = self._update(zv, rows, Rv, np.inf if ungated else thr)
        except (ConvergenceError, np.linalg.LinAlgError):
            return self._solver_failed(rec, x_pred, P_pred)
        return self._after_update(rec, t, z, (zv, rows, Rv), thr, ungated, stats)

    def _solver_failed(self, rec: dict, x_pred: NDArray[np.float64],
                       P_pred: NDArray[np.float64]) -> dict:
        """The frame's record when its update failed: the prediction kept, the filter's
        warm starts forgotten."""
        self._set_state(x_pred, P_pred)
        self._reset_filter()
        rec["solver_failed"] = True
        return self._finish(rec)

    def _after_update(self, rec: dict, t: float, z: ArrayLike, meas, thr: float,
                      ungated: bool, stats: Innovation) -> dict:
        """The rest of a frame after its first update (``stats``, the filter state its
        posterior): re-acquisition of a gated frame that fits on its own, the gate, the
        likelihoods, the consider update and the bounds. ``rec`` holds the frame's
        prediction ("x_pred", "P_pred")."""
        zv, rows, Rv = meas
        dof = zv.size
        x_pred, P_pred = rec["x_pred"], rec["P_pred"]
        inn = stats
        try:
            if stats.nis > thr and not ungated and self.reinitialise is not None:
                # a frame that fits the load model on its own is a real change: re-acquire
                new = self._call_reinitialise(t, z, x_pred)
                if new is not None:
                    x_pred, P_pred = self._reacquire(x_pred, P_pred, new)
                    rec["x_pred"], rec["P_pred"], rec["reacquired"] = x_pred, P_pred, True
                    inn = self._update(zv, rows, Rv, np.inf)
        except (ConvergenceError, np.linalg.LinAlgError):
            return self._solver_failed(rec, x_pred, P_pred)
        # NIS and likelihood of the innovation against the track (before re-acquisition)
        rec["nis"] = stats.nis
        rec["logdet"] = stats.logdet
        if inn is not stats:  # re-acquired: the statistics of the update that was applied
            rec["reacquired_nis"], rec["reacquired_logdet"] = inn.nis, inn.logdet
        rec["robust_log_likelihood"] = robust_log_likelihood(stats.nis, stats.logdet, dof, thr)
        if stats.nis > thr and not (ungated or rec["reacquired"]):
            self._set_state(x_pred, P_pred)
            self._n_gated += 1
            rec["gated"] = True
            return self._finish(rec)
        self._n_gated = 0
        if stats.nis <= thr or ungated:
            rec["log_likelihood"] = log_likelihood(stats.nis, stats.logdet, dof)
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
        if new is not None and np.size(new[0]) == self.n_state > n:
            # a full state (θ and rates) from the hook: a re-acquisition that knows the
            # rates (e.g. a load kept from another hypothesis' track)
            x = np.array(new[0], dtype=float)
            P = np.array(new[1], dtype=float)
        elif new is not None:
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
        # with K₀ = Π K (the frozen rows zeroed): K₀ S K₀ᵀ = Π (K Cᵀ) Π, as K S = C
        KSK = inn.gain @ inn.cross.T
        KSK[idx, :] = 0.0
        KSK[:, idx] = 0.0
        KC = K @ inn.cross.T
        P_new = P_pred - KC - KC.T + KSK
        self._set_state(x_pred + K @ inn.y, P_new)

    def _finish(self, rec: dict) -> dict:
        x, P = self._get_state()
        P = guard_covariance(P)
        if self.constraints.binding(x, P):
            x = self.constraints.clip(x)
            P = self.constraints.cap(P)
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
        diag = {"nis": rec["nis"], "log_likelihood": rec["log_likelihood"],
                "robust_log_likelihood": rec["robust_log_likelihood"],
                "n_valid": rec["n_valid"], "dropped": rec["dropped"], "gated": rec["gated"],
                "solver_failed": rec["solver_failed"], "reacquired": rec["reacquired"]}
        diag["rejected"] = diag["dropped"] or diag["gated"] or diag["solver_failed"]
        return Estimate._of_tracker(rec["x"], rec["P"], self.names, self.load_model,
                                    rec["t"], diag)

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
        "x", "P" (filtered), "x_pred", "P_pred" (the predictions the updates used),
        "x_pred_model", "P_pred_model" (the same before the bounds were applied: F x and
        F P Fᵀ + Q, for a smoother), "F" (transition into each frame),
        "nis", "log_likelihood", "robust_log_likelihood", "n_valid", "dropped", "gated",
        "solver_failed", "reacquired"."""
        t, Z = self._check_run(times, measurements)
        T, ns = t.size, self.n_state
        out = {"x": np.empty((T, ns)), "P": np.empty((T, ns, ns)),
               "x_pred": np.empty((T, ns)), "P_pred": np.empty((T, ns, ns)),
               "x_pred_model": np.empty((T, ns)), "P_pred_model": np.empty((T, ns, ns)),
               "F": np.empty((T, ns, ns))}
        scal = {k: np.empty(T) for k in ("nis", "log_likelihood", "robust_log_likelihood")}
        flags = {k: np.zeros(T, bool) for k in ("dropped", "gated", "solver_failed",
                                                 "reacquired")}
        n_valid = np.zeros(T, dtype=int)
        for k in range(T):
            rec = self._advance(t[k], Z[k])
            for key in ("x", "P", "x_pred", "P_pred", "x_pred_model", "P_pred_model", "F"):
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
                              rejected=rejected, diagnostics=diag, process=self.process,
                              filtered_mean=extra.get("filtered_mean"),
                              filtered_cov=extra.get("filtered_cov"))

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
