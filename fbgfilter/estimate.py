"""Result types shared by every estimator: one frame (`Estimate`) and a recording
(`EstimateSeries`). Means are 1-D θ vectors named by the load model."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np
from numpy.typing import NDArray

from .loads import LoadModel
from .misfit import GoodnessOfFit
from .process import ProcessModel

__all__ = ["Estimate", "EstimateSeries"]


def _readonly(a) -> NDArray[np.float64]:
    arr = np.array(a, dtype=float)
    arr.setflags(write=False)
    return arr


def _attached(result: Any, call: str, instead: str) -> Any:
    """The sensor a result carries, or a ValueError that says what to do."""
    if result.sensor is None:
        raise ValueError(f"{call} needs the sensor the estimate belongs to, and none is "
                         f"attached (fg.estimate_snapshot and fg.track attach it; an "
                         f"estimate read from a file or built by hand has none): call "
                         f"{instead} instead")
    return result.sensor


@dataclass(frozen=True, eq=False)
class Estimate:
    """A load estimate for one frame.

    Attributes
    ----------
    mean : (n,) θ, units per ``load_model.units`` (plus "dT" K when estimated)
    cov : (n, n) covariance of θ
    names : tuple of str, (n,)
    load_model : LoadModel
    time : float or None, s
    diagnostics : mapping
        Estimator-specific information (e.g. "cost", "nfev", "converged",
        "n_valid", "missing_stations", "hypotheses").
    sensor : Sensor or None
        The instrument the estimate belongs to (attached by ``fg.estimate_snapshot``),
        used by :meth:`shape`.
    fit : GoodnessOfFit or None
        The χ² goodness of fit of a snapshot estimate (χ², dof, p-value, converged;
        :mod:`fbgfilter.misfit`); None for a tracker's per-frame estimate.
    """

    mean: NDArray[np.float64]
    cov: NDArray[np.float64]
    names: tuple[str, ...]
    load_model: LoadModel
    time: float | None = None
    diagnostics: Mapping[str, Any] = field(default_factory=dict)
    sensor: Any = None
    fit: GoodnessOfFit | None = None

    def __post_init__(self) -> None:
        mean = _readonly(self.mean)
        cov = _readonly(self.cov)
        n = len(self.names)
        if mean.shape != (n,) or cov.shape != (n, n):
            raise ValueError(f"mean must be ({n},) and cov ({n}, {n}); got {mean.shape}, "
                             f"{cov.shape}")
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "cov", cov)
        object.__setattr__(self, "names", tuple(self.names))

    @classmethod
    def _of_tracker(cls, mean: NDArray[np.float64], cov: NDArray[np.float64],
                    names: tuple[str, ...], load_model: LoadModel, time: float,
                    diagnostics: Mapping[str, Any]) -> "Estimate":
        """An Estimate of a tracker's step: ``mean`` (n,) and ``cov`` (n, n) float arrays
        of the tracker's state, copied read-only, ``names`` a tuple of n names — the
        checks of ``__init__`` hold by construction and are skipped (a step at kHz
        rates; the dataclass's own ``__init__`` costs about twice this)."""
        est = object.__new__(cls)
        m = mean.copy()
        m.setflags(write=False)
        c = cov.copy()
        c.setflags(write=False)
        object.__setattr__(est, "__dict__", {
            "mean": m, "cov": c, "names": names, "load_model": load_model, "time": time,
            "diagnostics": diagnostics, "sensor": None, "fit": None})
        return est

    @property
    def hypotheses(self) -> tuple:
        """For a load-count search ("auto"): every hypothesis compared, each with its
        spec, evidence and posterior probability (``fg.Hypothesis``); else empty."""
        return tuple(self.diagnostics.get("hypotheses", ()))

    @property
    def theta(self) -> NDArray[np.float64]:
        """The load part of the mean (without nuisance parameters), (n_loads_params,)."""
        return self.mean[: self.load_model.n_params]

    @property
    def std(self) -> NDArray[np.float64]:
        """Standard deviations, (n,)."""
        return np.sqrt(np.maximum(np.diag(self.cov), 0.0))

    @property
    def loads(self) -> list:
        """The loads at the estimate as PointLoad / DistributedLoad objects."""
        return self.load_model.loads(self.theta)

    @property
    def magnitudes(self) -> NDArray[np.float64]:
        """Force magnitude of each load, (K,) N (distributed: total force)."""
        k = self.load_model.n_params
        return self.load_model.magnitudes(self.theta, self.cov[:k, :k])[0]

    @property
    def magnitude_std(self) -> NDArray[np.float64]:
        """Standard deviation of each load's magnitude (delta method), (K,) N."""
        k = self.load_model.n_params
        return self.load_model.magnitudes(self.theta, self.cov[:k, :k])[1]

    @property
    def locations(self) -> NDArray[np.float64]:
        """Location (point: s, distributed: centre c) of each load, (K,) m."""
        return self.mean[self.load_model.location_index()]

    def shape(self, s=None, *, method: str = "sigma"):
        """The rod's shape under these loads with uncertainty: ``fg.shape(self.sensor,
        self, s, method=method)`` (a :class:`~fbgfilter.Shape`; positions (K, 3) m and
        covariances (K, 3, 3) at arc lengths s, default the stations and the tip).

        Raises ValueError when no sensor is attached (use ``fg.shape(sensor, est)``)."""
        from .shape import shape

        return shape(_attached(self, "est.shape()", "fg.shape(sensor, est)"), self, s,
                     method=method)


@dataclass(frozen=True, eq=False)
class EstimateSeries:
    """Estimates over a recording.

    Attributes
    ----------
    times : (T,) s
    mean : (T, n_state) state per frame: θ, then "dT" and rates where tracked
    cov : (T, n_state, n_state)
    names : tuple of str, the n_state names
    load_model : LoadModel
    nis : (T,) normalised innovation squared per step (NaN where not updated)
    log_likelihood : float
        Total innovation log-likelihood (NaN for estimators without one).
    rejected : (T,) bool — frames rejected as outliers (or dropped)
    diagnostics : mapping
        Estimator-specific information (string keys).
    method : str or None
        The tracking method that produced the series ("ukf", "ekf-rts", "smoother", ...).
    process : ProcessModel or None
        The process model used (chosen and tuned by :func:`fbgfilter.track`).
    tuning : NoiseTuning or None
        The process-noise fit of :func:`fbgfilter.track` (None when not tuned).
    filtered_mean : (T, n_state) or None
        For a smoother (the "-rts" methods, "fixed-lag"): the filtered means that
        ``mean`` smooths; None otherwise.
    filtered_cov : (T, n_state, n_state) or None
        The filtered covariances, alongside ``filtered_mean``.
    noise : (M, ch) or None
        The measurement noise the estimates assume, in the sensor's units (curvature
        1/m, wavelengths pm): the sensor's own, or the one measured from the recording
        when the sensor's noise is "auto".
    noise_level : NoiseLevel or None
        That measurement (:func:`fbgfilter.estimate_noise`), when the noise was "auto".
    sensor : Sensor or None
        The instrument the estimates belong to (attached by ``fg.track``), used by
        :meth:`shapes`.
    fit : GoodnessOfFit or None
        The run's goodness of fit (:mod:`fbgfilter.misfit`): for a track Σ ``nis`` over
        the accepted frames on Σ rows, with the count of frames whose NIS p-value is
        below ``MISFIT_P`` and of frames rejected as beyond the rod's elastic range; for
        per-frame snapshots the sums of their χ² and dof. None when not computed.
    present : (T, K) bool or None
        For a changing set of loads (``fg.track(..., loads="auto")``): which load slots
        of ``load_model`` (padded to the largest hypothesis) are present in each frame.
        The present loads of a kind fill the first slots of that kind; an absent load's
        mean and covariance entries (and its rates') are NaN. None: every load of
        ``load_model`` is present in every frame.
    hypothesis_specs : tuple of str or None
        The load hypotheses compared ("point:1", "point:2", ...), (H,).
    hypothesis_probabilities : (T, H) or None
        Posterior probability of each hypothesis per frame (smoothed for a smoother).
    """

    times: NDArray[np.float64]
    mean: NDArray[np.float64]
    cov: NDArray[np.float64]
    names: tuple[str, ...]
    load_model: LoadModel
    nis: NDArray[np.float64] | None = None
    log_likelihood: float = float("nan")
    rejected: NDArray[np.bool_] | None = None
    diagnostics: Mapping[str, Any] = field(default_factory=dict)
    method: str | None = None
    process: ProcessModel | None = None
    tuning: Any = None
    filtered_mean: NDArray[np.float64] | None = None
    filtered_cov: NDArray[np.float64] | None = None
    noise: NDArray[np.float64] | None = None
    noise_level: Any = None
    sensor: Any = None
    fit: GoodnessOfFit | None = None
    present: NDArray[np.bool_] | None = None
    hypothesis_specs: tuple[str, ...] | None = None
    hypothesis_probabilities: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        t = _readonly(self.times)
        mean = _readonly(self.mean)
        cov = _readonly(self.cov)
        n = len(self.names)
        T = t.shape[0]
        if t.ndim != 1 or mean.shape != (T, n) or cov.shape != (T, n, n):
            raise ValueError(f"inconsistent shapes: times {t.shape}, mean {mean.shape}, "
                             f"cov {cov.shape} for {n} names")
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "cov", cov)
        object.__setattr__(self, "names", tuple(self.names))
        nis = np.full(T, np.nan) if self.nis is None else np.asarray(self.nis, dtype=float)
        rej = np.zeros(T, bool) if self.rejected is None else np.asarray(self.rejected, bool)
        object.__setattr__(self, "nis", nis)
        object.__setattr__(self, "rejected", rej)
        if (self.filtered_mean is None) != (self.filtered_cov is None):
            raise ValueError("give filtered_mean and filtered_cov together")
        if self.filtered_mean is not None:
            fm, fc = _readonly(self.filtered_mean), _readonly(self.filtered_cov)
            if fm.shape != mean.shape or fc.shape != cov.shape:
                raise ValueError(f"filtered_mean {fm.shape} and filtered_cov {fc.shape} must "
                                 f"have the shapes of mean {mean.shape} and cov {cov.shape}")
            object.__setattr__(self, "filtered_mean", fm)
            object.__setattr__(self, "filtered_cov", fc)
        self._check_changing_set(T)

    def _check_changing_set(self, T: int) -> None:
        """Validate ``present`` and the hypothesis fields (a changing set of loads)."""
        if (self.hypothesis_specs is None) != (self.hypothesis_probabilities is None):
            raise ValueError("give hypothesis_specs and hypothesis_probabilities together")
        if self.hypothesis_specs is not None:
            specs = tuple(str(s) for s in self.hypothesis_specs)
            prob = _readonly(self.hypothesis_probabilities)
            if prob.shape != (T, len(specs)):
                raise ValueError(f"hypothesis_probabilities must be ({T}, {len(specs)}), "
                                 f"got {prob.shape}")
            object.__setattr__(self, "hypothesis_specs", specs)
            object.__setattr__(self, "hypothesis_probabilities", prob)
        if self.present is None:
            return
        lm = self.load_model
        pr = np.array(self.present, dtype=bool)
        if pr.shape != (T, lm.n_loads):
            raise ValueError(f"present must be ({T}, {lm.n_loads}) (frames, loads of "
                             f"{lm.spec}), got {pr.shape}")
        for part in (pr[:, : lm.n_point], pr[:, lm.n_point:]):
            # the present loads of a kind fill its first slots
            if part.shape[1] > 1 and np.any(part[:, 1:] & ~part[:, :-1]):
                raise ValueError("present loads of a kind must fill the first slots of "
                                 "that kind")
        pr.setflags(write=False)
        object.__setattr__(self, "present", pr)

    def _present_index(self, k: int) -> NDArray[np.int64]:
        """State indices of the loads present in frame k (and of the nuisance
        parameters and rates that belong to no load)."""
        labels = {b.label: bool(p) for b, p in zip(self.load_model.blocks, self.present[k])}
        keep = [i for i, nm in enumerate(self.names) if labels.get(nm.split(".")[0], True)]
        return np.asarray(keep, dtype=np.int64)

    def frame_load_model(self, k: int) -> LoadModel:
        """The load model of frame k: ``load_model`` itself, or for a changing set the
        loads present in frame k."""
        lm = self.load_model
        if self.present is None:
            return lm
        pr = self.present[k]
        return LoadModel(lm.length, int(pr[: lm.n_point].sum()),
                         int(pr[lm.n_point:].sum()), lm.axial)

    @property
    def frame_specs(self) -> tuple[str, ...]:
        """The load spec of every frame, (T,) ("point:2", "point:1", ...)."""
        return tuple(self.frame_load_model(k).spec for k in range(len(self)))

    @property
    def n_loads(self) -> NDArray[np.int64]:
        """(T,) number of loads present in each frame."""
        if self.present is None:
            return np.full(len(self), self.load_model.n_loads, dtype=np.int64)
        return self.present.sum(axis=1).astype(np.int64)

    def __len__(self) -> int:
        return self.times.shape[0]

    def __getitem__(self, k: int) -> Estimate:
        if self.present is not None:
            # a changing set: the frame's own load model, names, mean and covariance
            idx = self._present_index(k)
            return Estimate(self.mean[k, idx], self.cov[k][np.ix_(idx, idx)],
                            tuple(self.names[i] for i in idx), self.frame_load_model(k),
                            float(self.times[k]))
        return Estimate(self.mean[k], self.cov[k], self.names, self.load_model,
                        float(self.times[k]), sensor=self.sensor)

    @property
    def filtered(self) -> "EstimateSeries | None":
        """The filtered series a smoother's estimates were smoothed from (same times,
        names, NIS and rejections), or None when the series is not a smoother's. For a
        changing set of loads, the filter's own series in the same padded layout (its
        most probable hypothesis per frame may differ from the smoother's)."""
        if self.filtered_mean is None:
            # a changing set's smoother keeps its filtered series (own layout) here
            return self.diagnostics.get("filtered")
        return EstimateSeries(self.times, self.filtered_mean, self.filtered_cov, self.names,
                              self.load_model, nis=self.nis,
                              log_likelihood=self.log_likelihood, rejected=self.rejected,
                              method=self.method, process=self.process,
                              sensor=self.sensor)

    @property
    def std(self) -> NDArray[np.float64]:
        """(T, n) standard deviations."""
        return np.sqrt(np.maximum(np.diagonal(self.cov, axis1=1, axis2=2), 0.0))

    @property
    def theta(self) -> NDArray[np.float64]:
        """(T, n) the load parameters θ of ``load_model`` per frame: the leading columns
        of ``mean`` (a state may append a temperature change "dT" and, with a
        constant-velocity process, the rates "<name>.rate")."""
        return self.mean[:, : self.load_model.n_params]

    def shapes(self, s=None, frames=None, *, method: str = "sigma"):
        """The rod's shape with uncertainty at every frame (or at ``frames``):
        ``fg.shapes(self.sensor, self, s, frames=frames, method=method)``, a
        :class:`~fbgfilter.ShapeSeries` (positions (T, K, 3) m, covariances
        (T, K, 3, 3), tip frames and their rotation covariances).

        Raises ValueError when no sensor is attached (use ``fg.shapes(sensor, series)``)."""
        from .shape import shapes

        return shapes(_attached(self, "series.shapes()", "fg.shapes(sensor, series)"),
                      self, s, frames=frames, method=method)

    def loads(self, k: int) -> list:
        """Load objects at frame k (for a changing set, the loads present)."""
        if self.present is not None:
            return self[k].loads
        return self.load_model.loads(self.mean[k, : self.load_model.n_params])

    @property
    def magnitudes(self) -> NDArray[np.float64]:
        """(T, K) force magnitude of each load, N."""
        k = self.load_model.n_params
        return self.load_model.magnitudes(self.mean[:, :k], self.cov[:, :k, :k])[0]

    @property
    def magnitude_std(self) -> NDArray[np.float64]:
        """(T, K) standard deviation of each magnitude, N."""
        k = self.load_model.n_params
        return self.load_model.magnitudes(self.mean[:, :k], self.cov[:, :k, :k])[1]

    @property
    def locations(self) -> NDArray[np.float64]:
        """(T, K) location of each load (s or centre c), m."""
        return self.mean[:, self.load_model.location_index()]
