"""Load tracking over time: the one-call façade :func:`track` and :func:`make_tracker`.

The pieces live below this module, imports running one way:

* :mod:`~fbgfilter.estimators.gaussian` — the Gaussian update core (pure functions);
* :mod:`~fbgfilter.estimators.sequential` — the sequential-tracker base (gating,
  constraints, covariance guard, defaults);
* :mod:`~fbgfilter.estimators.kalman` (filterpy) and :mod:`~fbgfilter.estimators.graph`
  (gtsam) — the trackers, imported here only when a method asks for them;
* :mod:`~fbgfilter.estimators.initialisation` — the prior and re-acquisition from
  snapshots;
* :mod:`~fbgfilter.estimators.tuning` — process noise and process choice;
* :mod:`~fbgfilter.estimators.multiple_model` — a changing set of loads
  (``loads="auto"``): a bank of the Kalman trackers over load hypotheses.

Every tracker is built the same way, ``Tracker(*, model, process, prior_mean, prior_cov,
<method options>)`` with R from ``model.noise_cov``.
"""

from __future__ import annotations

import dataclasses
import inspect
import warnings
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import chdtrc

from ..estimate import Estimate, EstimateSeries
from ..loads import LoadModel
from ..misfit import (GoodnessOfFit, MisfitWarning, innovation_fit, inflation,
                      misfit_message, warn_misfit)
from ..process import ProcessModel
from ..rod import ElasticRangeError
from ..sensor import Sensor, sensor_first
from .._validate import check_times as _check_times
from .axial import axial_variants, check_axial
from .initialisation import (initial_state, recording_axial_choice, screened_axial_choice,
                             snapshot_frame, snapshot_reinitialiser)
from .multiple_model import (DEFAULT_HYPOTHESES, DEFAULT_SWITCH_RATE, MultipleModelTracker,
                             padded_load_model, slot_index)
from .sequential import (DEFAULT_FREEZE_SNR, DEFAULT_GATE, DEFAULT_MAX_REJECTIONS,
                         Innovation, SequentialTracker, StateConstraints, guard_covariance,
                         nis_threshold, state_names)
from .tuning import (AUTO_PROCESSES, DEFAULT_TUNE_FRAMES, NoiseTuning, ProcessChoice,
                     choose_process, default_process_noise, rod_scales, tune_noise,
                     tuning_frames, tuning_start)

__all__ = ["METHODS", "make_multiple_model_tracker", "make_tracker", "track"]

# names that moved to the modules below, still importable from here (old import paths
# such as ``from fbgfilter.estimators.tracking import choose_process`` keep working)
_MOVED = (DEFAULT_FREEZE_SNR, DEFAULT_MAX_REJECTIONS, DEFAULT_TUNE_FRAMES, Innovation,
              SequentialTracker, StateConstraints, guard_covariance, nis_threshold,
              state_names, NoiseTuning, ProcessChoice, choose_process, default_process_noise,
              rod_scales, tune_noise, tuning_frames, initial_state, snapshot_frame,
              snapshot_reinitialiser)

#: methods of :func:`track`
METHODS = ("ekf", "iekf", "ukf", "ekf-rts", "iekf-rts", "ukf-rts", "smoother", "isam2",
           "fixed-lag")
KALMAN_METHODS = METHODS[:6]
GRAPH_METHODS = METHODS[6:]
#: :func:`track` warns when more than this fraction of the frames was re-acquired
REACQUIRE_WARN_FRACTION = 0.1
#: ``loads="auto"`` with tuned noise: the first pass (which finds where the set of loads
#: holds still) runs on every this-many-th frame
PASS_STRIDE = 4
#: iterations of the iterated EKF ("iekf", "iekf-rts") unless given
IEKF_ITERATIONS = 5


class ReacquiredMisfitWarning(MisfitWarning, RuntimeWarning):
    """The misfit of a track that also kept being re-acquired from snapshots, in one
    line: a :class:`~fbgfilter.misfit.MisfitWarning` and the RuntimeWarning a
    re-acquiring track raises alone."""


def _check_method(method: str) -> str:
    m = str(method).lower()
    if m not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    return m


def _tracker_class(method: str):
    if method in KALMAN_METHODS:
        from . import kalman

        return kalman.UKFTracker if method.startswith("ukf") else kalman.EKFTracker
    from . import graph

    return {"smoother": graph.GraphSmoother, "isam2": graph.ISAM2Tracker,
            "fixed-lag": graph.FixedLagTracker}[method]


def _kalman_gate(gate: float | bool | None) -> float | None:
    """The Kalman filters' gate from :func:`track`'s: None → the default, False → off."""
    if gate is None:
        return DEFAULT_GATE
    if gate is False:
        return None
    return gate


def _method_options(method: str, gate: float | bool | None, robust: float | bool | None,
                    lag: float | None, method_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The method-specific constructor options of a :func:`track` method, checked.

    Raises ValueError for an explicit ``gate``, ``robust`` or ``lag`` that does not apply
    to the method, a missing ``lag`` for "fixed-lag", and keyword arguments the tracker
    does not take.
    """
    kalman = method in KALMAN_METHODS
    wrong = [name for name, value, applies in (("gate", gate, kalman),
                                               ("robust", robust, not kalman),
                                               ("lag", lag, method == "fixed-lag"))
             if value is not None and not applies]
    if wrong:
        where = {"gate": "the Kalman filters (" + ", ".join(KALMAN_METHODS) + ")",
                 "robust": "the factor graphs (" + ", ".join(GRAPH_METHODS) + ")",
                 "lag": "method='fixed-lag'"}
        raise ValueError("; ".join(f"{name} applies to {where[name]} only, not to "
                                   f"method={method!r}" for name in wrong))
    if method == "fixed-lag" and lag is None:
        raise ValueError("method='fixed-lag' needs lag (seconds)")
    opts = dict(method_kwargs)
    fixed: dict[str, Any] = {}
    if kalman:
        fixed["smooth"] = method.endswith("-rts")
        opts["gate"] = _kalman_gate(gate)
        if method.startswith("iekf"):
            opts.setdefault("iterations", IEKF_ITERATIONS)
    else:
        opts["robust"] = robust
        if method == "fixed-lag":
            opts["lag"] = lag
    cls = _tracker_class(method)
    params = inspect.signature(cls.__init__).parameters
    allowed = [p for p in params if p not in ("self", "model", "process", "prior_mean",
                                              "prior_cov") and p not in fixed]
    unknown = sorted(set(opts) - set(allowed))
    if unknown:
        clash = [k for k in unknown if k in fixed]
        hint = f" ({', '.join(clash)} follows from the method name)" if clash else ""
        raise ValueError(f"method={method!r} does not take {', '.join(unknown)}{hint}; "
                         f"its options are {', '.join(allowed)}")
    opts.update(fixed)
    return opts


def make_tracker(method: str, *, model: Any, process: ProcessModel, prior_mean: ArrayLike,
                 prior_cov: ArrayLike, gate: float | bool | None = None,
                 robust: float | bool | None = None, lag: float | None = None,
                 **method_kwargs: Any):
    """The tracker of a :func:`track` method name.

    Parameters
    ----------
    method : str
        "ekf", "iekf", "ukf", "ekf-rts", "iekf-rts", "ukf-rts" (Kalman filters of
        :mod:`~fbgfilter.estimators.kalman`), "smoother", "isam2", "fixed-lag" (factor
        graphs of :mod:`~fbgfilter.estimators.graph`).
    model : MeasurementModel
        With ``noise_cov`` (R) set.
    process : ProcessModel
    prior_mean : (n_state,), prior_cov : (n_state, n_state)
    gate : float, False or None
        NIS gate probability of the Kalman filters; None: the default (0.999), False:
        no gating.
    robust : float, False or None
        Huber threshold of the factor graphs, in standard deviations of a whitened
        measurement row; None: the default (``graph.DEFAULT_ROBUST`` = 3.0); False
        (or 0): no robust loss (Gaussian rows). Any value other than None is an error
        for the Kalman filters, which gate instead.
    lag : float, optional
        Smoother lag, s (required by "fixed-lag").
    **method_kwargs
        Further options of the chosen tracker's constructor (e.g. ``alpha`` for the
        UKF, ``iterations`` for the IEKF, ``reinitialise`` for the Kalman filters).

    Raises
    ------
    ValueError
        An unknown method; an explicit ``gate``, ``robust`` or ``lag`` that does not
        apply to the method; "fixed-lag" without ``lag``; an option the tracker does not
        take.
    """
    method = _check_method(method)
    opts = _method_options(method, gate, robust, lag, method_kwargs)
    return _tracker_class(method)(model=model, process=process, prior_mean=prior_mean,
                                  prior_cov=prior_cov, **opts)


def make_multiple_model_tracker(models: Any, measurements: ArrayLike, processes: Any, *,
                                method: str = "ekf", gate: float | bool | None = None,
                                switch_rate: float = DEFAULT_SWITCH_RATE,
                                smooth: bool = False, rate_horizon: float | None = None,
                                **method_kwargs: Any) -> MultipleModelTracker:
    """The bank of :func:`track` with ``loads="auto"``, for online use (``step``).

    ``bank = make_multiple_model_tracker([sensor.model(h) for h in ("point:1",
    "point:2")], Z_first, processes)``, then ``bank.step(t, z)`` per frame.

    Parameters
    ----------
    models : sequence of MeasurementModel
        One per load hypothesis (``sensor.model(spec)``), each with at least one load.
    measurements : (T0, m) array_like
        Model-space frames (``sensor.model_measurements``) of which the first usable
        one starts every hypothesis (its snapshot fit, covariance × 100).
    processes : sequence of ProcessModel
        The process model of each hypothesis (one kind for all).
    method : {"ekf", "iekf", "ukf"}
        The filter of every hypothesis.
    gate : float, False or None
        NIS gate probability (None: 0.999; False: none).
    switch_rate : float
        Expected changes of the load set per second.
    smooth : bool
        ``run`` smooths (forward–backward and RTS per hypothesis).
    rate_horizon : float, optional
        Constant velocity: the prior of the rates (at the start, and of a load born by
        re-acquisition) has mean zero and the spread the process itself gives a rate
        over this time, s: standard deviation sqrt(q · rate_horizon) per component
        (:func:`track` uses the recording's duration). Default: that of
        :func:`~fbgfilter.estimators.initialisation.initial_state` (10 × rod scale / s).
    **method_kwargs
        Further options of the filter (e.g. ``iterations``, ``alpha``).

    Returns
    -------
    MultipleModelTracker
    """
    m = _check_method(method)
    if m not in ("ekf", "iekf", "ukf"):
        raise ValueError(f"method must be 'ekf', 'iekf' or 'ukf' (the filter of each "
                         f"hypothesis; smooth=True smooths), got {method!r}")
    models, processes = list(models), list(processes)
    if len(models) != len(processes):
        raise ValueError(f"give one process per model: {len(models)} models, "
                         f"{len(processes)} processes")
    options = _method_options(m, gate, None, None, method_kwargs)
    options.pop("smooth", None)
    gate_kf = _kalman_gate(gate)
    Z = np.asarray(measurements, dtype=float)
    trackers = []
    if rate_horizon is not None and not (np.isfinite(rate_horizon) and rate_horizon > 0):
        raise ValueError(f"rate_horizon must be a positive time (s), got {rate_horizon!r}")
    for model, proc in zip(models, processes):
        rate_std = None if rate_horizon is None else \
            np.sqrt(proc.spectral_density * float(rate_horizon))
        x0, P0, _ = initial_state(model, Z, proc, rate_std=rate_std)
        # "none" of a curvature sensor has no state: nothing to linearise or to spread
        # sigma points over, so its exact filter is the EKF's update (z against h(∅))
        cls, opts = _tracker_class(m), options
        if proc.n_state == 0 and m != "ekf":
            cls = _tracker_class("ekf")
            opts = {k: v for k, v in options.items() if k in ("gate",)}
        trackers.append(cls(
            model=model, process=proc, prior_mean=x0, prior_cov=P0, smooth=False,
            reinitialise=snapshot_reinitialiser(model, gate=gate_kf), **opts))
    return MultipleModelTracker(trackers=trackers, switch_rate=switch_rate, smooth=smooth)


def measured_noise(sensor: Sensor, times: ArrayLike, frames: ArrayLike):
    """The sensor with its noise measured from a recording (model-free,
    :func:`fbgfilter.estimate_noise` on the frames in the sensor's units), and that
    measurement (a NoiseLevel; wavelengths in nm, the sensor's noise in pm)."""
    from ..noise import estimate_noise

    level = estimate_noise(times, frames)
    scale = 1.0 if sensor.level == "curvature" else 1e3     # nm -> pm
    return sensor.with_noise(level.std * scale), level


def _axial_model(sensor: Sensor, loads: str | LoadModel, axial, Z, process, process_noise,
                 prior, start_for=None):
    """The measurement model :func:`track` tracks and its AxialChoice (False when
    ``axial`` is not "auto", None when there was nothing to decide).

    ``start_for(model)``: the tuning's start (a TuningStart) of a model, or None; with
    it the decision is first screened on the start's following pass (no snapshot fit,
    :func:`~fbgfilter.estimators.initialisation.screened_axial_choice`) and the start
    is returned for the tuning of the chosen model (third value; None otherwise)."""
    axial = check_axial(axial)
    if axial != "auto":
        return sensor.model(loads, axial), False, None
    if isinstance(loads, LoadModel):
        return sensor.model(loads), None, None
    lm = sensor.load_model(loads)
    variants = [lm] + axial_variants(lm)
    if len(variants) == 1:
        return sensor.model(lm), None, None
    # something given fixes the state size, and with it the variant
    extra = sensor.model(lm).n_params - lm.n_params      # "dT"
    sizes = []
    if isinstance(process, ProcessModel):
        sizes.append(process.n_params)
    if not isinstance(process_noise, str):
        sizes.append(np.asarray(process_noise).size)
    if prior is not None:
        mean = prior.mean if isinstance(prior, Estimate) else np.asarray(prior[0])
        sizes.append(np.asarray(mean).size)
    for n in sizes:
        fits = [v for v in variants
                if n in (v.n_params, v.n_params + extra, 2 * (v.n_params + extra))]
        if not fits:
            raise ValueError(f"a given process, process_noise or prior of size {n} fits "
                             f"none of {', '.join(v.spec for v in variants)} (axial='auto'); "
                             f"give loads of its size")
        return sensor.model(fits[0]), None, None
    base = sensor.model(lm)
    start = start_for(base) if start_for is not None else None
    if start is not None and start.trajectory is not None:
        f = start.followed
        choice = screened_axial_choice(base, sensor.model(lm.with_axial(lm.n_point)), Z,
                                       start.frames[f], start.trajectory[f])
        if choice is not None:
            return base, choice, start
    choice = recording_axial_choice(base, Z)
    return sensor.model(choice.spec), choice, (start if choice.spec == lm.spec else None)


@sensor_first("track", "fg.track(sensor, times, z, loads='point:1')")
def track(sensor: Sensor, times: ArrayLike, z: ArrayLike, *,
          loads: str | LoadModel = "point:1", method: str = "ukf",
          process: str | ProcessModel | dict = "auto",
          process_noise: str | ArrayLike = "auto",
          prior: Estimate | tuple[ArrayLike, ArrayLike] | None = None,
          gate: float | bool | None = None, robust: float | bool | None = None,
          lag: float | None = None, tune_frames: int | None = None,
          axial: bool | str = "auto", inflate: bool = False,
          **tracker_kwargs: Any) -> EstimateSeries:
    """Track the loads on a rod over a recording — the one-call entry point.

    ``series = fg.track(sensor, times, z, loads="point:1", method="ukf")``

    Parameters
    ----------
    sensor : Sensor
        The instrument: rod, stations or fiber (or calibration), noise (must be known),
        temperature (a fiber sensor tracks a uniform temperature change "dT" by
        default), solver options.
    times : (T,) array_like
        Strictly increasing time stamps, s (irregular steps allowed).
    z : (T, M, 2) or (T, M, C) array_like
        The recording in the sensor's units: curvature (u1, u2) in 1/m per frame and
        station, or Bragg wavelengths in nm per frame, station and core (a fiber or
        calibration sensor). NaN for a missing value; an all-NaN frame is dropped.
    loads : str or LoadModel
        Load hypothesis tracked, e.g. "point:1", "point:2", "point:1+dist:1",
        "pointz:1" (a point load with its axial force); or "auto":
        loads that appear and leave, followed by a bank of Kalman filters over the
        hypotheses ``hypotheses=`` (default ("none", "point:1", "point:2")) with a Markov chain
        of switches at ``switch_rate=`` changes per second (default 0.5)
        (:class:`~fbgfilter.estimators.multiple_model.MultipleModelTracker`; Kalman
        methods only, no ``prior``; ``process="auto"`` chooses the kind by likelihood
        on the run of one hypothesis the noise is tuned on; an explicit process noise is
        ``process={spec: ProcessModel}`` for every hypothesis or ``process_noise`` the
        densities of the largest hypothesis, whose point load i gives those of point
        load i of every other). The series is then
        padded to the largest hypothesis with ``present``, ``n_loads``,
        ``hypothesis_specs`` and ``hypothesis_probabilities``; ``series[k]`` is the
        frame's own Estimate and an absent load's entries are NaN
        (docs/estimators.md, "A changing set of loads").
    method : str
        "ekf", "iekf" (iterated EKF), "ukf", "ekf-rts", "iekf-rts", "ukf-rts" (filter +
        Rauch–Tung–Striebel smoother), or the factor graphs "smoother" (gtsam batch),
        "isam2", "fixed-lag" (needs ``lag``, s).
    process : {"auto", "random_walk", "constant_velocity"} or ProcessModel
        Motion model of θ. "auto" (default): both kinds are fitted (see
        ``process_noise``) and the one with the larger innovation log-likelihood on the
        tuning frames is used (:func:`~fbgfilter.estimators.tuning.choose_process`) —
        constant velocity for loads that move smoothly, random walk for loads that jump
        or jitter. With constant velocity the state holds θ and its rates
        ("<name>.rate"): ``mean`` is then (T, 2n), and ``series.theta`` is always θ
        (T, n). A ProcessModel fixes the process noise too.
    process_noise : "auto", "rod" or (n,) array_like
        Spectral density of the process noise.

        * "auto" (default): start from the rod-scale density of
          :func:`~fbgfilter.estimators.tuning.default_process_noise` (every component
          wanders by 10 % of its rod scale — L for locations and widths, EI/L² for
          forces and resultants, 1 K for dT — over the recording's duration), then fit
          one factor for the locations, one for the widths of distributed loads and one
          for everything else to ``tune_frames`` frames (the whole recording if
          shorter, else that many spread evenly over it) by maximising the EKF
          innovation log-likelihood (R stays the sensor's). Costs about 30–60 EKF passes
          over those frames per candidate kind.
        * "rod": the rod-scale density, untuned.
        * an array: q per θ component (θ²/s for a random walk, θ²/s³ for constant
          velocity; with ``process="auto"`` an array is a random walk's density).
    prior : Estimate or (mean, cov), optional
        Prior of θ (or of the full state) at the first frame. Default: the snapshot
        estimate of the first usable frame with its covariance × 100.
    gate : float, False or None
        NIS gate probability of the Kalman filters; None: the default 0.999; False: no
        gating. Not for the factor graphs (ValueError).
    robust : float, False or None
        Huber threshold of the factor graphs in whitened standard deviations; None:
        the default 3.0 (every graph method is robust to gross errors of single
        values; the series' diagnostics "downweighted" counts the measurement rows
        whose Huber weight ended below 0.25, "downweighted_rows" per frame); False or
        0: Gaussian rows. Not for the Kalman filters (ValueError), which gate instead.
    lag : float, optional
        Smoother lag, s; "fixed-lag" only, and required there.
    tune_frames : int, optional
        Frames scored by the "auto" tuning (default 300).
    axial : {"auto", True, False}
        The axial force component of point loads. "auto" (default): decided once for
        the recording from the data — the snapshot comparison of the spec's point loads
        with and without their axial force on ``AXIAL_FRAMES`` = 8 informative frames
        spread over it, log evidences summed
        (:func:`~fbgfilter.estimators.initialisation.recording_axial_choice`), first
        screened without a fit on the default tuning's following pass (the linearised
        Bayes factors at 8 of its frames decide when they clearly keep the plain
        model); the decision is ``diagnostics["axial"]`` (an
        :class:`~fbgfilter.estimators.axial.AxialChoice`) and the filter tracks the
        chosen model at the cost of that model only. A given ``process``
        (ProcessModel), ``process_noise`` array or ``prior`` fixes the variant by its
        size instead; a LoadModel in ``loads`` is tracked as it is. True: every point
        load axial; False: only the spec's "pointz" loads.
    inflate : bool
        Scale the covariances (and the filtered ones of a smoother) by the run's χ²/dof
        (``series.fit.reduced_chi2``, Σ NIS / Σ rows; for "smoother" its cost): the
        posterior a run with R, Q and the prior all scaled by that factor would give,
        which leaves the means of the EKF, IEKF and the factor graphs unchanged (their
        gains are scale-free) and those of the UKF to first order; gating and the Huber
        thresholds are not re-run. The factor is ``series.fit.scale``. Off by default.
    **tracker_kwargs
        Passed to the tracker (e.g. ``alpha`` for the UKF, ``iterations`` for the IEKF);
        an option the method's tracker does not take is a ValueError.

    Returns
    -------
    EstimateSeries
        ``times``, ``mean`` (T, n_state), ``cov`` (T, n_state, n_state), ``theta``
        (T, n), ``names``, ``loads(k)``, ``magnitudes``/``magnitude_std``, ``nis``,
        ``log_likelihood``, ``rejected``; typed fields ``method``, ``process`` (the
        ProcessModel used), ``tuning`` (a NoiseTuning or None), and for smoothers
        ``filtered_mean``/``filtered_cov`` (also as ``series.filtered``). Diagnostics
        also hold "method", "process", "noise_cov", "initial" (how the prior was
        obtained), "tuning", "process_log_likelihood" (kind -> log-likelihood of the
        candidates of ``process="auto"``), "tuning_passes" (EKF passes the choice took),
        "model" and, with ``axial="auto"``, "axial" (the AxialChoice; None when the
        loads have no point load to decide for).

        ``fit`` (a :class:`~fbgfilter.GoodnessOfFit`) is the run's goodness of fit:
        Σ NIS over the accepted frames on Σ rows, the number of those frames whose own
        NIS p-value is below ``MISFIT_P``, and the frames rejected as beyond the rod's
        elastic range (those are also ``rejected``; diagnostics
        "beyond_elastic_range" (T,) bool).

    Warns
    -----
    MisfitWarning
        One line per run when the track does not fit (its total p-value, or the count
        of implausible frames, below :data:`fbgfilter.misfit.MISFIT_P`), the graph
        optimiser did not converge, or frames were rejected as beyond the rod's elastic
        range — with what to try.

    Raises
    ------
    TypeError
        The first argument is not a Sensor (the old ``track(times, curvature, rod=...)``
        form).
    ValueError
        Unknown sensor noise, bad shapes, an option that does not apply to the method.
    ElasticRangeError
        (a ValueError) Every frame bends the rod beyond its elastic range.
    """
    if isinstance(loads, str) and loads.strip().lower() == "auto":
        # the hypotheses are tracked as named ("pointz" for an axial load): "auto" adds
        # no axial variants to the bank, True makes every point load axial
        series = _track_changing_set(sensor, times, z, method=method, process=process,
                                     process_noise=process_noise, prior=prior, gate=gate,
                                     robust=robust, lag=lag, tune_frames=tune_frames,
                                     axial=check_axial(axial) is True, **tracker_kwargs)
        Z = series.sensor.model_measurements(series.sensor.check_measurements(z, frames=True))
        # a frame where the chosen hypothesis was (re)started — a load came or left, the
        # change the bank models — is not a test of the model: its NIS is against the
        # previous set of loads
        restarted = np.asarray(series.diagnostics.get("reacquired", np.zeros(len(series))),
                               dtype=bool)
        fit = innovation_fit(np.where(restarted, np.nan, series.nis),
                             np.sum(np.isfinite(Z), axis=1), ~series.rejected & ~restarted)
        fit, cov, fcov = _inflated(fit, series.cov, series.filtered_cov, inflate)
        warn_misfit(fit, f"track ({series.method}, loads='auto')", stacklevel=3)
        return dataclasses.replace(series, cov=cov, filtered_cov=fcov, fit=fit)
    method = _check_method(method)
    options = _method_options(method, gate, robust, lag, tracker_kwargs)  # fail early
    if not sensor.noise_auto:
        sensor.require_noise("track")
    t = _check_times(times)
    T = t.size
    data = sensor.check_measurements(z, frames=True)
    if data.shape[0] != T:
        raise ValueError(f"z has {data.shape[0]} frames but times has {T}: one frame per "
                         f"time stamp")
    # frames no elastic rod of this diameter can produce are rejected (dropped), counted
    beyond = np.any(sensor.beyond_elastic_range(data), axis=-1)
    if np.any(beyond):
        if np.all(beyond | np.all(np.isnan(data), axis=(1, 2))):
            raise ElasticRangeError(
                f"every frame bends the rod beyond its elastic range (|u - u*| >= "
                f"{sensor.rod.max_curvature:.4g} 1/m, a surface strain of "
                f"{100 * sensor.rod.strain_limit:.3g} %): check the units (curvature in "
                f"1/m, wavelengths in nm), the rod's diameter and Rod(strain_limit=...)")
        data = np.where(beyond[:, None, None], np.nan, data)
    noise_level = None
    if sensor.noise_auto:
        sensor, noise_level = measured_noise(sensor, t, data)
    Z = sensor.model_measurements(data)
    if tune_frames is None:
        tune_frames = DEFAULT_TUNE_FRAMES
    gate_kf = _kalman_gate(gate)

    def start_for(m):
        # the default tuning's start, computed once: its following pass also screens
        # the axial decision
        if not (isinstance(process, str) and process in ("auto",) + AUTO_PROCESSES
                and isinstance(process_noise, str) and process_noise == "auto" and T > 2):
            return None
        duration = float(t[-1] - t[0])
        first = default_process_noise(m, "random_walk" if process == "auto" else process,
                                      duration)
        return tuning_start(m, t, Z, first, prior=prior, gate=gate_kf,
                            tune_frames=tune_frames)

    model, axial_choice, start = _axial_model(sensor, loads, axial, Z, process,
                                              process_noise, prior, start_for)
    choice = choose_process(model, t, Z, process=process, process_noise=process_noise,
                            prior=prior, gate=gate_kf, tune_frames=tune_frames, start=start)
    proc, x0, P0 = choice.process, choice.prior_mean, choice.prior_cov

    if method in KALMAN_METHODS and "reinitialise" not in options:
        options["reinitialise"] = snapshot_reinitialiser(model, gate=gate_kf)
    tracker = _tracker_class(method)(model=model, process=proc, prior_mean=x0,
                                     prior_cov=P0, **options)
    series = tracker.run(t, Z)
    diag = dict(series.diagnostics)
    n_reacq = int(np.sum(diag.get("reacquired", 0)))
    reacquired = None
    if n_reacq > max(5, REACQUIRE_WARN_FRACTION * T):
        reacquired = (f"the track was re-acquired from a snapshot in {n_reacq} of {T} "
                      f"frames: the frames keep disagreeing with the prediction (a load "
                      f"model with too few loads, too little process noise, or a sensor "
                      f"noise too small); the estimates are then close to per-frame "
                      f"snapshots")
    diag.update({"method": method, "process": proc, "noise_cov": model.noise_cov,
                 "initial": choice.initial, "tuning": choice.tuning,
                 "process_log_likelihood": dict(choice.log_likelihood),
                 "tuning_passes": choice.n_evaluations, "model": model,
                 "beyond_elastic_range": beyond})
    fit = track_fit(series, Z, int(beyond.sum()))
    fit, cov, fcov = _inflated(fit, series.cov, series.filtered_cov, inflate)
    if axial_choice is not False:
        diag["axial"] = axial_choice
    # one line per run: the re-acquisitions join the misfit warning when there is one
    # (stacklevel: here, the sensor_first wrapper, the caller)
    msg = misfit_message(fit, f"track ({method})")
    if msg is not None and reacquired is not None:
        warnings.warn(f"{msg}; {reacquired}", ReacquiredMisfitWarning, stacklevel=3)
    elif msg is not None:
        warnings.warn(msg, MisfitWarning, stacklevel=3)
    elif reacquired is not None:
        warnings.warn(reacquired, RuntimeWarning, stacklevel=3)
    return EstimateSeries(series.times, series.mean, cov, series.names,
                          series.load_model, nis=series.nis,
                          log_likelihood=series.log_likelihood,
                          rejected=series.rejected | beyond,
                          diagnostics=diag, method=method, process=proc,
                          tuning=choice.tuning, filtered_mean=series.filtered_mean,
                          filtered_cov=fcov, noise=sensor.noise,
                          noise_level=noise_level, fit=fit,
                          sensor=sensor)


def _inflated(fit: GoodnessOfFit, cov: NDArray[np.float64], fcov: NDArray[np.float64] | None,
              inflate: bool):
    """(fit, cov, filtered cov), the covariances scaled by the run's χ²/dof when
    ``inflate`` (the factor recorded as ``fit.scale``)."""
    if not inflate:
        return fit, cov, fcov
    s = inflation(fit)
    return (dataclasses.replace(fit, scale=s), cov * s,
            None if fcov is None else fcov * s)


def track_fit(series: EstimateSeries, Z: NDArray[np.float64], beyond_elastic: int = 0
              ) -> GoodnessOfFit:
    """The goodness of fit of a tracker's run over the model-space frames Z (T, m).

    Trackers with innovations (the Kalman filters, "isam2", "fixed-lag"): Σ NIS over the
    accepted frames (:func:`fbgfilter.misfit.innovation_fit`), a robust factor graph's
    frames with down-weighted rows left out like gated ones; frames whose rod solve
    failed (diagnostics "solver_failed") count as fits that did not converge. The batch "smoother" has
    none: its χ² is twice its final cost (whitened measurement, process and prior rows;
    with the Huber loss at most the Gaussian χ², so the test is conservative) on as many
    dof as it has measurement rows in the frames it did not gate, plus its weak location
    prior's rows (the process and prior rows are as many as its unknowns).
    """
    rows = np.sum(np.isfinite(Z), axis=1)
    diag = series.diagnostics
    converged = bool(diag.get("converged", True))
    # frames whose rod solve failed were skipped (predict only): a fit that did not
    # converge, counted
    failed = int(np.sum(diag.get("solver_failed", 0)))
    if np.any(np.isfinite(series.nis)):
        # a robust tracker's frames with down-weighted rows are outliers it handled, as
        # gated frames are: left out of the total like those (their Gaussian NIS holds
        # the gross errors the Huber loss bounded)
        down = np.asarray(diag.get("downweighted_rows", np.zeros(rows.size)), dtype=float)
        accepted = ~series.rejected & ~(down > 0)
        fit = innovation_fit(series.nis, rows, accepted, beyond_elastic, converged)
        if failed:
            fit = dataclasses.replace(fit, converged=False,
                                      nonconverged_frames=fit.nonconverged_frames + failed)
        return fit
    gated = np.asarray(diag.get("gated", np.zeros(rows.size, bool)), bool)
    use = (rows > 0) & ~gated
    chi2 = 2.0 * float(diag.get("final_error", np.nan))
    # the weak location prior's rows (frames whose location is unobserved) are rows of
    # the cost beyond the measurement rows
    dof = int(rows[use].sum()) + int(diag.get("location_prior_rows", 0))
    p = float(chdtrc(dof, chi2)) if dof > 0 and np.isfinite(chi2) else float("nan")
    # no per-frame statistic: no count of implausible frames
    return GoodnessOfFit(chi2, dof, p, converged, int(use.sum()), 0, int(not converged),
                         int(beyond_elastic))


def _hypothesis_process(model: Any, kind: str, duration: float,
                        factors: dict[str, float]) -> ProcessModel:
    """The rod-scale process noise of a hypothesis with the tuned factors of the
    largest hypothesis per kind of component ("loc": s and c, "width": w, "rest")."""
    base = default_process_noise(model, kind, duration).spectral_density
    kinds = [_component_kind(nm) for nm in model.names]
    return ProcessModel(kind, base * np.array([factors.get(k, 1.0) for k in kinds]))


def _given_processes(models: Any, process: Any, process_noise: Any
                     ) -> list[ProcessModel] | None:
    """The process models of the hypotheses of ``loads="auto"`` when the user gives
    them (None when they are to be tuned or the rod-scale ones): ``process`` a dict
    {spec: ProcessModel}, or ``process_noise`` the densities of the largest hypothesis,
    point load i (distributed load j) of every hypothesis taking those of the largest
    one's point load i (distributed load j), the nuisance parameters (dT) theirs."""
    specs = [m.load_model.spec for m in models]
    largest = max(models, key=lambda m: m.n_params)
    if isinstance(process, ProcessModel):
        raise ValueError(
            f"loads='auto' tracks hypotheses of different state sizes ({', '.join(specs)}): "
            f"one ProcessModel cannot serve them all; give process={{spec: ProcessModel}} "
            f"for each hypothesis, or process_noise as the {largest.n_params} densities of "
            f"the largest hypothesis {largest.load_model.spec!r} ({', '.join(largest.names)}) "
            f"with process='random_walk' or 'constant_velocity'")
    if isinstance(process, dict):
        if not isinstance(process_noise, str) or process_noise != "auto":
            raise ValueError("give the process noise either in process={spec: ProcessModel} "
                             "or as process_noise, not both")
        unknown = sorted(set(process) - set(specs))
        if unknown:
            raise ValueError(f"process names hypotheses {unknown} that are not among "
                             f"{tuple(specs)}")
        if not all(isinstance(p, ProcessModel) for p in process.values()):
            raise ValueError("process={spec: ProcessModel}: every value must be a "
                             "ProcessModel")
        kinds = {p.kind for p in process.values()}
        if len(kinds) > 1:
            raise ValueError(f"the hypotheses' process models must be of one kind, got "
                             f"{sorted(kinds)}")
        kind = kinds.pop() if kinds else "random_walk"
        out = []
        for spec, m in zip(specs, models):
            p = process.get(spec)
            if p is None and m.n_params == 0:
                p = ProcessModel(kind, np.zeros(0))   # "none" of a curvature sensor
            if p is None:
                raise ValueError(f"process has no ProcessModel for the hypothesis {spec!r} "
                                 f"({m.n_params} parameters: {', '.join(m.names)})")
            if p.n_params != m.n_params:
                raise ValueError(f"the process of {spec!r} has {p.n_params} parameters, the "
                                 f"hypothesis {m.n_params} ({', '.join(m.names)})")
            out.append(p)
        return out
    if isinstance(process_noise, str):
        return None
    kind = "random_walk" if process == "auto" else str(process)
    if kind not in ("random_walk", "constant_velocity"):
        raise ValueError(f"process must be 'auto', 'random_walk', 'constant_velocity' or a "
                         f"dict {{spec: ProcessModel}}, got {process!r}")
    padding = padded_load_model([m.load_model for m in models])
    if largest.load_model.spec != padding.spec:
        raise ValueError(f"process_noise as an array needs one hypothesis that holds all "
                         f"the others' loads ({padding.spec!r} is not among "
                         f"{tuple(specs)}): give process={{spec: ProcessModel}} instead")
    q = np.asarray(process_noise, dtype=float)
    if q.shape != (largest.n_params,):
        raise ValueError(f"process_noise must hold the {largest.n_params} densities of the "
                         f"largest hypothesis {largest.load_model.spec!r} "
                         f"({', '.join(largest.names)}), got shape {q.shape}")
    n_pad = padding.n_params
    out = []
    for m in models:
        n_extra = m.n_params - m.load_model.n_params
        idx = np.concatenate([slot_index(m.load_model, padding), n_pad + np.arange(n_extra)])
        out.append(ProcessModel(kind, q[idx.astype(int)]))
    return out


def _component_kind(name: str) -> str:
    part = name.split(".")[-1]
    return {"s": "loc", "c": "loc", "w": "width"}.get(part, "rest")


def _track_changing_set(sensor: Sensor, times: ArrayLike, z: ArrayLike, *, method: str,
                        process: str | ProcessModel, process_noise: str | ArrayLike,
                        prior: Any, gate: float | bool | None, robust: Any, lag: Any,
                        tune_frames: int | None, axial: bool,
                        hypotheses: Any = None, switch_rate: float = DEFAULT_SWITCH_RATE,
                        **tracker_kwargs: Any) -> EstimateSeries:
    """``track(..., loads="auto")``: a bank of Kalman filters over load hypotheses
    (:class:`~fbgfilter.estimators.multiple_model.MultipleModelTracker`)."""
    method = _check_method(method)
    if method not in KALMAN_METHODS:
        raise ValueError(f"loads='auto' tracks with a bank of Kalman filters: method must "
                         f"be one of {KALMAN_METHODS}, got {method!r}")
    if prior is not None:
        raise ValueError("prior does not apply to loads='auto': every hypothesis starts "
                         "from a snapshot fit of the first usable frame")
    if isinstance(process_noise, str) and process_noise not in ("auto", "rod"):
        raise ValueError(f"process_noise must be 'auto', 'rod' or an array of densities of "
                         f"the largest hypothesis, got {process_noise!r}")
    filt = method[:-4] if method.endswith("-rts") else method
    _method_options(filt, gate, robust, lag, tracker_kwargs)   # fail early
    specs = DEFAULT_HYPOTHESES if hypotheses is None else hypotheses
    if isinstance(specs, str) or not all(isinstance(h, str) for h in specs):
        raise ValueError(f"hypotheses must be a sequence of load specs such as "
                         f"('point:1', 'point:2'), got {hypotheses!r}")
    if not sensor.noise_auto:
        sensor.require_noise("track")
    t = _check_times(times)
    data = sensor.check_measurements(z, frames=True)
    if data.shape[0] != t.size:
        raise ValueError(f"z has {data.shape[0]} frames but times has {t.size}: one frame "
                         f"per time stamp")
    noise_level = None
    if sensor.noise_auto:
        sensor, noise_level = measured_noise(sensor, t, data)
    Z = sensor.model_measurements(data)
    models = [sensor.model(h, axial) for h in specs]
    largest = max(models, key=lambda m: m.n_params)
    gate_kf = _kalman_gate(gate)
    given = _given_processes(models, process, process_noise)
    if given is not None:
        process = given[0].kind if given else "random_walk"
    # "auto": the first pass (which finds the runs) is a random walk; the kind is chosen
    # with the noise on the tuned run, as track() chooses it for a fixed set of loads
    kind = "random_walk" if process == "auto" else str(process)
    if kind not in ("random_walk", "constant_velocity"):
        raise ValueError(f"process must be 'auto', 'random_walk' or 'constant_velocity', "
                         f"got {process!r}")
    duration = float(t[-1] - t[0]) if t.size > 1 else 1.0
    smooth = method.endswith("-rts")

    def bank_of(factors: dict[str, float], smoothed: bool) -> MultipleModelTracker:
        procs = given if given is not None else \
            [_hypothesis_process(model, kind, duration, factors) for model in models]
        return make_multiple_model_tracker(models, Z, procs, method=filt, gate=gate,
                                           switch_rate=switch_rate, smooth=smoothed,
                                           rate_horizon=duration, **tracker_kwargs)

    factors: dict[str, float] = {}
    tuning, tuned_on, process_ll = None, None, {}
    if given is None and process_noise == "auto" and t.size > 2:
        # tune where the set of loads holds still: a first (filter) pass with the
        # rod-scale noise finds the hypothesis of each frame; the noise is tuned on the
        # longest run of one hypothesis (its ends trimmed) and its factors per kind of
        # component (locations, widths, forces) used by every hypothesis
        # (every PASS_STRIDE-th frame: the runs only need to be found)
        sub = np.arange(0, t.size, PASS_STRIDE)
        first = bank_of({}, False).run(t[sub], Z[sub])
        h, rows = _longest_run(first.diagnostics["hypothesis_index"],
                               [m.load_model.n_loads > 0 for m in models])
        trim = max(1, rows.size // 10)
        rows = rows[trim:-trim]
        rows = np.arange(sub[rows[0]], sub[rows[-1]] + 1) if rows.size else rows
        if rows.size >= 20:
            model = models[h]
            choice = choose_process(model, t[rows], Z[rows], process=process,
                                    process_noise="auto", gate=gate_kf,
                                    tune_frames=DEFAULT_TUNE_FRAMES
                                    if tune_frames is None else tune_frames)
            tuning, process_ll = choice.tuning, dict(choice.log_likelihood)
            kind = choice.process.kind
            ref = default_process_noise(model, kind, duration).spectral_density
            ratio = choice.process.spectral_density[: ref.size] / ref
            for nm, r in zip(model.names, ratio):
                factors.setdefault(_component_kind(nm), float(r))
            tuned_on = {"hypothesis": specs[h], "frames": (int(rows[0]), int(rows[-1]))}
    bank = bank_of(factors, smooth)
    trackers = bank.trackers
    series = bank.run(t, Z)
    diag = dict(series.diagnostics)
    diag.update({"method": method, "tuning": tuning, "tuned_on": tuned_on,
                 "process_factors": factors, "process_kind": kind,
                 "process_log_likelihood": process_ll,
                 "hypothesis_processes": {h: tr.process for h, tr in zip(bank.specs,
                                                                          trackers)},
                 "noise_cov": largest.noise_cov})
    return dataclasses.replace(series, diagnostics=diag, method=method,
                               process=None, tuning=tuning, noise=sensor.noise,
                               noise_level=noise_level, sensor=sensor)


def _longest_run(labels, eligible) -> tuple[int, NDArray]:
    """The label and the frame indices of the longest run of equal labels among the
    ``eligible`` labels (a hypothesis with loads: "none" has no noise to tune); no
    frames when none is eligible."""
    lab = np.asarray(labels)
    edges = np.flatnonzero(np.diff(lab)) + 1
    starts = np.concatenate([[0], edges])
    ends = np.concatenate([edges, [lab.size]])
    length = np.where([eligible[int(lab[a])] for a in starts], ends - starts, -1)
    i = int(np.argmax(length))
    if length[i] < 0:
        return int(lab[0]), np.zeros(0, dtype=int)
    return int(lab[starts[i]]), np.arange(starts[i], ends[i])
