"""Snapshot (per-frame) load estimation from one frame of a sensor, with uncertainty.

Model-based estimation inverts the full Cosserat measurement model
(:class:`fbgfilter.MeasurementModel`, exact Jacobian) frame by frame. This module is
the façade; the parts live where their concern is, imports running one way
(façade → hypotheses → runner → posterior, optimiser → problem):

* :mod:`.snapshot_problem` — one frame's whitened data and the problem of one
  hypothesis in internal variables φ, its bounds and its evaluation;
* :mod:`.snapshot_optimiser` — **fixed hypothesis** (``loads="point:1"``, ...):
  bounded nonlinear least squares on the whitened residuals (maximum likelihood, or MAP
  with an optional Gaussian prior on θ) by a batched projected Levenberg–Marquardt, or
  ``solver="scipy"``;
* :mod:`.snapshot_posterior` — **covariance** (Gauss–Newton / Laplace, with the weak
  prior bounding unresolved directions), Laplace evidence and BIC, and the prior the
  evidence uses;
* :mod:`.snapshot_runner` — cold, greedy and warm starts, the race between them, and
  the escapes from ambiguous or collapsed optima;
* :mod:`.hypotheses` — **number of loads** (``loads="auto"``): hypotheses compared by
  their evidence (or BIC);
* here: :func:`estimate_snapshot` (a :class:`~fbgfilter.Sensor` and one frame in its
  units), :func:`estimate_frame` (a :class:`~fbgfilter.MeasurementModel` and one
  model-space frame; both share :func:`_fit_frame`) and the **precision limit**
  :func:`crlb`, the Cramér–Rao bound (JᵀR⁻¹J)⁻¹ on θ.

The noise is the sensor's (or the model's R): the fit works on the curvature (u1, u2)
per station with its per-station 2×2 covariance.

Wavelength-level input (a sensor with a fiber or a calibration): the wavelengths are
converted to curvature by :meth:`fbgfilter.Sensor.curvature_from_wavelengths` — with a
fiber :meth:`fbgfilter.MulticoreFiber.curvature_from_wavelengths` (per-station weighted
least squares that rejects the common mode: temperature and axial strain, whatever the
sensor's ``temperature`` setting), with a calibration its gains — and the curvature
with its propagated per-station 2×2 covariance is fitted. For a linear fiber model with
a per-station common mode this loses no information on the curvature.
"""

from __future__ import annotations

import dataclasses
from dataclasses import replace
from typing import Any, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..estimate import Estimate
from ..fiber import CurvatureMeasurement
from ..loads import LoadModel
from ..model import MeasurementModel
from ..misfit import goodness_of_fit, inflation, warn_misfit
from ..rod import DistributedLoad, ElasticRangeError, PointLoad, Rod, SolverOptions
from ..sensor import Sensor, sensor_first
from ._frames import converted_cov, curvature_frame
from .axial import (AXIAL_DECISIVE_LOG_BF, AxialChoice, axial_unsupported_reason,
                    axial_variants, check_axial, choose_axial_variant,
                    posterior_probabilities)
from .hypotheses import Hypothesis, estimate_auto
from .snapshot_posterior import make_estimate, log_evidence, robust_inverse
from .snapshot_problem import FORCE_SCALE, prepare_frame
from .snapshot_runner import RACE_ITERATIONS, warm_start_for, Runner

__all__ = [
    "estimate_snapshot",
    "estimate_frame",
    "crlb",
    "Hypothesis",
    "FORCE_SCALE",
]

_SNAPSHOT_FORM = "fg.estimate_snapshot(sensor, curvature, loads='auto')"
_CRLB_FORM = "fg.crlb(sensor, loads)"


@sensor_first("estimate_snapshot", _SNAPSHOT_FORM)
def estimate_snapshot(sensor: Sensor, z: ArrayLike, loads: str = "auto", *,
                      prior: tuple[ArrayLike, ArrayLike] | None = None,
                      initial: ArrayLike | Estimate | None = None,
                      k_max: int = 2, kinds: tuple[str, ...] = ("point", "dist"),
                      hypotheses: Sequence[str] | None = None,
                      criterion: str = "evidence", axial: bool | str = "auto",
                      n_starts: int = 2, solver: str = "lm", max_iter: int = 60,
                      tol: float = 1e-6, warm_check: float | None = 1e-6,
                      force_scale: float = FORCE_SCALE,
                      robust: float | None = None,
                      time: float | None = None, inflate: bool = False) -> Estimate:
    """Estimate the loads on the rod from one frame of a sensor.

    Parameters
    ----------
    sensor : Sensor
        The rod, the stations (or fiber / calibration), the noise (must be known) and
        the rod solver options.
    z : (M, 2) or (M, C) array_like
        One frame in the sensor's units: curvature (u1, u2) in 1/m, body frame, at a
        curvature-level sensor ((M, 3) with u3 is accepted, u3 ignored); Bragg
        wavelengths in nm of the C cores at a wavelength-level sensor. NaN marks a
        missing value: those rows are left out (see ``diagnostics``); a station with
        fewer than three usable cores is missing.
    loads : str
        A fixed hypothesis ("point:1", "point:2", "dist:2", "point:1+dist:1",
        "pointz:1" (a point load with its axial force), ...) or "auto": compare
        ``hypotheses`` (default: every combination of 0..``k_max`` loads of ``kinds``)
        and return the most probable one.
    prior : (mean (n,), cov (n, n)), optional
        Gaussian prior on θ for a fixed hypothesis: the estimate is then the MAP.
    initial : (n,) array_like or Estimate, optional
        Warm start, e.g. the previous frame's estimate. With an Estimate its base
        moment warm-starts the rod solve too, and for "auto" every hypothesis it
        carries (``diagnostics["hypotheses"]``) warm-starts the same hypothesis.
        Hypotheses without a warm start are started cold (segmentation).
    k_max : int
        Largest number of loads tried by "auto".
    kinds : tuple of {"point", "dist"}
        Load kinds tried by "auto".
    hypotheses : sequence of str, optional
        Explicit list of hypotheses for "auto" (overrides ``k_max`` and ``kinds``).
    criterion : {"evidence", "bic"}
        How "auto" weighs hypotheses: Laplace evidence (prior in
        :mod:`.snapshot_posterior`, hypotheses equally probable) or BIC (posterior ∝
        exp(−BIC/2)).
    axial : {"auto", True, False}
        The axial force component of point loads (only resolved through large
        deflection). "auto" (default): estimated when the evidence calls for it — the
        hypothesis is fitted without it, a score test at that fit predicts the evidence
        of its axial variants (1..K of its point loads axial, spec kind "pointz"), and
        they are fitted and compared by evidence (or ``criterion``) when the fit is
        implausible or a variant may win (:mod:`.axial`); with "auto" loads the axial
        variants of every hypothesis take part. The decision is
        ``diagnostics["axial"]`` (an :class:`~fbgfilter.estimators.axial.AxialChoice`
        with the variants' probabilities). True: every point load axial; False: only
        the spec's "pointz" loads. A θ vector as ``initial`` fixes the variant by its
        length.
    n_starts : int
        Distinct segmentation starts per hypothesis when started cold (plus the scaled,
        exchanged-role and greedy starts of :mod:`.snapshot_runner`).
    solver : {"lm", "scipy"}
        Own batched projected Levenberg–Marquardt (default, fastest) or
        ``scipy.optimize.least_squares(method="trf")`` with the exact Jacobian.
    max_iter : int
        Iterations (rod solves) per start.
    tol : float
        Convergence: the remaining Gauss–Newton improvement of ½χ² is below ``tol``
        (1e-6: the parameters are within ~0.0014 standard deviations of the optimum).
        For ``tol`` ≥ 1e-7 a last Gauss–Newton step predicted to gain less than 1e-3
        is applied without another rod solve (its error is second order).
    warm_check : float or None
        After a warm start, refit from cold starts if the fit's χ² p-value is below
        this (the frame no longer fits the warm-started solution). None disables.
    force_scale : float
        Prior standard deviation of each force component (point force, or resultant of
        a distributed load) in the evidence, N.
    robust : float, optional
        Huber threshold c in whitened units (standard deviations), e.g. 1.345: the fit
        is repeated by iteratively reweighted least squares. Each station's residual
        (u1, u2) is whitened by the Cholesky factor L of its covariance (for a diagonal
        covariance: each component divided by its σ); a whitened component e with
        |e| > c gets the Huber weight c / |e| (its variance × |e| / c), until the
        weights settle; then a component beyond ``ROBUST_REJECT`` = 6 σ (a gross
        error: 2e-9 probable under Gaussian noise) is dropped and the frame refitted
        (at most ``ROBUST_ITERATIONS`` refits in all). The covariance is that
        of the final weighted fit: a down-weighted component carries less
        information, so σ grows rather than being claimed from an outlier. Without
        outliers about 18 % of the components exceed c = 1.345 (P(|e| > c)) and the estimate is
        nearly the Gaussian one. None (default): Gaussian, no reweighting.
    time : float, optional
        Time stamp stored in the estimate, s.
    inflate : bool
        Scale the covariance by the fit's reduced χ² (χ²/dof, up or down), as
        ``scipy.optimize.curve_fit`` does without ``absolute_sigma``: the noise level is
        then taken as relative only (``est.fit.scale`` holds the factor). Off by
        default: the sensor's noise is taken as known and a misfit is reported, not
        absorbed. For "auto" only the chosen hypothesis' covariance is scaled.

    Returns
    -------
    Estimate
        ``mean``, ``cov``, ``names``, ``loads``, ``magnitudes``, ``magnitude_std``,
        ``fit`` (a :class:`~fbgfilter.GoodnessOfFit`: χ², dof, p-value, converged) and
        ``diagnostics`` with: "spec", "cost" (½ whitened χ², incl. prior), "chi2",
        "dof", "p_value", "nfev", "nit", "converged", "n_valid" (valid measurement
        rows), "missing_stations", "residuals" ((M, 2) measured − fitted curvature, NaN
        where missing), "whitened_residuals", "rcond" (reciprocal condition of the
        scaled information; tiny → some directions are not resolved and have very
        large variance), "base_moment", "start", "log_evidence", "bic", "refit"; for
        "auto" also "hypotheses" (tuple of :class:`Hypothesis`, in the order
        compared), "probabilities" ({spec: probability}) and "criterion". At
        wavelength level also "common_mode" (M,) (NaN with a calibration) and
        "curvature" (M, 2), the converted frame. With ``robust``: "robust" (c),
        "robust_weight" (M, 2) (weight of each whitened
        component: 1 = full, NaN at missing stations), "downweighted" (how many
        components have a weight < 1), "rejected_components" (how many were dropped
        as gross errors) and "robust_iterations" (refits). With ``axial="auto"`` and
        point loads: "axial" (:class:`~fbgfilter.estimators.axial.AxialChoice`); the
        fitted axial variants of "auto" are among "hypotheses".

    Warns
    -----
    MisfitWarning
        One line when the fit is implausible (χ² p-value below
        :data:`fbgfilter.misfit.MISFIT_P` = 1e-3) or did not converge, with what to try
        (axial, more loads, the noise level). The estimate is returned all the same,
        with ``est.fit`` saying so (a non-converged fit is the best point found; an
        error would lose it in a loop over frames).

    Raises
    ------
    TypeError
        ``sensor`` is not a :class:`~fbgfilter.Sensor` (the old form
        ``estimate_snapshot(rod, stations, curvature, noise_std, ...)``).
    ValueError
        Unknown noise; bad shapes or values; every station missing; a fixed hypothesis
        with more parameters than valid measurements.
    ElasticRangeError
        (a ValueError) A station's curvature bends the rod beyond its elastic range:
        |u − u*| ≥ :attr:`fbgfilter.Rod.max_curvature` (a surface strain of
        ``rod.strain_limit``).
    """
    curvature, cov, meas = curvature_frame(sensor, z, "estimate_snapshot")
    opts = dict(prior=prior, initial=initial, k_max=k_max, kinds=kinds,
                hypotheses=hypotheses, criterion=criterion, axial=axial,
                n_starts=n_starts, solver=solver, max_iter=max_iter, tol=tol,
                warm_check=warm_check, force_scale=force_scale, robust=robust, time=time,
                inflate=inflate)
    if meas is None:
        est = _fit_frame(sensor.rod, sensor.stations, sensor.options, curvature, cov,
                         loads, **opts)
    else:
        est = _fit_converted(sensor.rod, sensor.stations, sensor.options, meas, loads,
                             **opts)
    # stacklevel: warn_misfit, here, the sensor_first wrapper, the caller
    warn_misfit(est.fit, "estimate_snapshot", stacklevel=3)
    return dataclasses.replace(est, sensor=sensor)   # est.shape() needs it


def inflated(est: Estimate, inflate: bool = True) -> Estimate:
    """``est`` with its covariance scaled by its fit's χ²/dof (``fit.scale``), when
    ``inflate``."""
    if not inflate or est.fit is None:
        return est
    s = inflation(est.fit)
    return Estimate(est.mean, est.cov * s, est.names, est.load_model, time=est.time,
                    diagnostics=est.diagnostics, fit=replace(est.fit, scale=s),
                    sensor=est.sensor)


def check_elastic_range(rod: Rod, stations: NDArray[np.float64],
                        curvature: NDArray[np.float64]) -> None:
    """Raise :class:`ElasticRangeError` when a station of one curvature frame (M, 2)
    bends beyond the rod's elastic range."""
    beyond = rod.beyond_elastic_range(curvature)
    if np.any(beyond):
        j = int(np.flatnonzero(beyond)[0])
        bend = float(np.hypot(*(curvature[j, :2] - np.asarray(rod.precurvature[:2]))))
        raise ElasticRangeError(
            f"the curvature at station {j} (s = {stations[j]:.4g} m) bends the rod beyond "
            f"its elastic range: |u - u*| = {bend:.4g} 1/m, a surface strain of "
            f"{100 * bend * rod.diameter / 2:.3g} % >= strain_limit "
            f"{100 * rod.strain_limit:.3g} % (max_curvature {rod.max_curvature:.4g} 1/m "
            f"for a {1e3 * rod.diameter:.3g} mm rod; {int(beyond.sum())} of "
            f"{beyond.size} stations); check the units (1/m), the rod's diameter and "
            f"Rod(strain_limit=...)")


def estimate_frame(model: MeasurementModel, z: ArrayLike,
                   loads: str | LoadModel | None = None, **kwargs: Any) -> Estimate:
    """Snapshot estimate from one model-space frame, with the model's own noise R.

    The entry point for code that holds a :class:`MeasurementModel` (the trackers'
    initialisation and re-acquisition); :func:`estimate_snapshot` is the same for a
    :class:`~fbgfilter.Sensor` and a frame in the sensor's units (both call
    :func:`_fit_frame`).

    Parameters
    ----------
    model : MeasurementModel
        With ``noise_cov`` set (curvature level: 2×2 blocks per station are used;
        wavelength level: the diagonal, per station and core).
    z : (m,) array_like
        One 1-D frame in the model's layout (see :mod:`fbgfilter.model`), NaN allowed.
    loads : str or LoadModel, optional
        Hypothesis ("auto", "point:1", ...); default the model's load model.
    **kwargs
        The keyword options of :func:`estimate_snapshot` (``initial``, ``warm_check``,
        ``k_max``, ...).

    Returns
    -------
    Estimate
        θ of the loads only: a wavelength-level model's "dT" is not part of it.
    """
    if model.noise_cov is None:
        raise ValueError("estimate_frame needs a model with noise_cov (the sensor's noise "
                         "is unknown)")
    zz = np.asarray(z, dtype=float)
    if zz.shape != (model.n_meas,):
        raise ValueError(f"z must have shape ({model.n_meas},), got {zz.shape}")
    if loads is None:
        loads = model.load_model
    if isinstance(loads, LoadModel):
        kwargs.setdefault("axial", loads.axial)
        loads = loads.spec
    R = model.noise_cov
    M = model.n_stations
    if model.level == "curvature":
        cov = np.stack([R[2 * j:2 * j + 2, 2 * j:2 * j + 2] for j in range(M)])
        return _fit_frame(model.rod, model.stations, model.options, zz.reshape(M, 2), cov,
                          loads, **kwargs)
    fib = model.fiber
    noise_pm = np.sqrt(np.diag(R)).reshape(M, fib.n_cores) * 1e3
    meas = fib.curvature_from_wavelengths(zz.reshape(M, fib.n_cores), noise_pm=noise_pm)
    return _fit_converted(model.rod, model.stations, model.options, meas, loads, **kwargs)


def _fit_converted(rod: Rod, stations: NDArray[np.float64], options: SolverOptions,
                   meas: CurvatureMeasurement, loads: str, **kwargs: Any) -> Estimate:
    """:func:`_fit_frame` of one wavelength frame converted to curvature (``meas``:
    (M, 2) curvature, (M, 2, 2) covariance); the conversion's common mode and curvature
    go to the diagnostics."""
    M = stations.size
    if meas.curvature.shape != (M, 2):
        raise ValueError(f"one wavelength frame must give curvature of shape ({M}, 2), "
                         f"got {meas.curvature.shape}")
    est = _fit_frame(rod, stations, options, meas.curvature, converted_cov(meas), loads,
                     **kwargs)
    diag = dict(est.diagnostics)
    diag["common_mode"] = np.array(meas.common_mode)
    diag["curvature"] = np.array(meas.curvature)
    return Estimate(est.mean, est.cov, est.names, est.load_model, time=est.time,
                    diagnostics=diag, fit=est.fit)


def _fit_frame(rod: Rod, stations: NDArray[np.float64], options: SolverOptions,
               curvature: NDArray[np.float64], cov: NDArray[np.float64],
               loads: str = "auto", *,
               prior: tuple[ArrayLike, ArrayLike] | None = None,
               initial: ArrayLike | Estimate | None = None,
               k_max: int = 2, kinds: tuple[str, ...] = ("point", "dist"),
               hypotheses: Sequence[str] | None = None,
               criterion: str = "evidence", axial: bool | str = "auto",
               n_starts: int = 2, solver: str = "lm", max_iter: int = 60,
               tol: float = 1e-6, warm_check: float | None = 1e-6,
               force_scale: float = FORCE_SCALE,
               robust: float | None = None,
               time: float | None = None, inflate: bool = False) -> Estimate:
    """The snapshot fit of one curvature frame: the implementation behind
    :func:`estimate_snapshot` and :func:`estimate_frame`.

    Parameters
    ----------
    rod : Rod
    stations : (M,) checked station arc lengths, m
    options : SolverOptions
    curvature : (M, 2)
        (u1, u2), 1/m, NaN at missing values.
    cov : (M, 2, 2)
        Per-station covariance of (u1, u2), (1/m)² (used at the valid rows only).
    loads, prior, ... : as :func:`estimate_snapshot`

    Raises
    ------
    ElasticRangeError
        A station bends beyond the rod's elastic range.
    """
    check_elastic_range(rod, stations, curvature)
    if robust is not None:
        return inflated(_fit_huber(rod, stations, options, curvature, cov, loads, robust,
                                   dict(prior=prior, initial=initial, k_max=k_max,
                                        kinds=kinds, hypotheses=hypotheses,
                                        criterion=criterion, axial=axial,
                                        n_starts=n_starts, solver=solver,
                                        max_iter=max_iter, tol=tol, warm_check=warm_check,
                                        force_scale=force_scale, time=time)), inflate)
    if criterion not in ("evidence", "bic"):
        raise ValueError(f"criterion must be 'evidence' or 'bic', got {criterion!r}")
    if solver not in ("lm", "scipy"):
        raise ValueError(f"solver must be 'lm' or 'scipy', got {solver!r}")
    if int(n_starts) != n_starts or n_starts < 1:
        raise ValueError(f"n_starts must be a positive integer, got {n_starts}")
    if int(max_iter) != max_iter or max_iter < 1:
        raise ValueError(f"max_iter must be a positive integer, got {max_iter}")
    if not force_scale > 0:
        raise ValueError(f"force_scale must be positive, got {force_scale}")
    axial = check_axial(axial)
    data = prepare_frame(stations, curvature, cov)
    # with "auto" the axial loads are named in the specs themselves ("pointz")
    runner = Runner(rod, data, axial=axial is True, options=options, solver=solver,
                    max_iter=int(max_iter), tol=float(tol), n_starts=int(n_starts),
                    force_scale=float(force_scale))
    L = rod.length

    if not isinstance(loads, str):
        raise ValueError(f"loads must be a spec string such as 'point:1' or 'auto', got "
                         f"{loads!r}")
    if loads.strip().lower() != "auto":
        lm = LoadModel.from_spec(loads, L, axial=axial is True)
        if axial == "auto" and prior is not None:
            # a prior belongs to one layout: the one of its length
            lm = _variant_of_size(lm, np.asarray(prior[0]).size if isinstance(
                prior, (tuple, list)) and len(prior) == 2 else lm.n_params, "prior mean")
            axial = False
        if axial == "auto" and initial is not None and not isinstance(initial, Estimate):
            lm = _variant_of_size(lm, np.asarray(initial).size, "initial")
            axial = False
        spec = lm.spec
        if lm.n_params > data.n_valid:
            raise ValueError(f"loads={loads!r} has {lm.n_params} parameters but only "
                             f"{data.n_valid} valid measurements remain")

        def fit_fixed(spec: str, warm, starts=()) -> Estimate:
            prob = runner.problem(spec, _check_prior(
                prior, LoadModel.from_spec(spec, L, axial=runner.axial).n_params))
            if starts:
                cold = runner.starts(prob, None)
                fit = runner.race(prob, list(starts) + cold[0],
                                  ["axial:score"] * len(starts) + cold[1], None,
                                  RACE_ITERATIONS)
                fit, refit = runner.escape(prob, runner.finish(prob, fit)), False
            else:
                fit, refit = runner.fit(prob, warm, warm_check)
            return _explored_estimate(runner, prob, fit, refit, force_scale=force_scale,
                                      solver=solver, time=time)

        base = fit_fixed(spec, _warm_base(initial, lm))
        if axial != "auto" or lm.n_plain == 0:
            return inflated(base, inflate)
        why = axial_unsupported_reason(lm.with_axial(lm.n_point).n_params, data.n_valid)
        if why is not None:
            return inflated(_with_diagnostics(base, axial_skipped=why), inflate)
        full = runner.problem(lm.with_axial(lm.n_point).spec)
        chosen, choice, _ = choose_axial_variant(
            base, full, force_scale=force_scale, criterion=criterion,
            fit_variant=lambda s, th: fit_fixed(s, warm_start_for(initial, s), [th]
                                                if warm_start_for(initial, s) is None
                                                else ()))
        return inflated(_with_diagnostics(chosen, axial=choice), inflate)

    # ------------------------------------------------------------------ "auto"
    if prior is not None:
        raise ValueError("prior applies to one hypothesis: pass a fixed loads spec")
    if initial is not None and not isinstance(initial, Estimate):
        raise ValueError("for loads='auto', initial must be an Estimate (a θ vector does "
                         "not say which hypothesis it belongs to)")
    est = estimate_auto(runner, data, L, hypotheses=hypotheses, k_max=k_max, kinds=kinds,
                        axial=axial is True, initial=initial, tol=tol,
                        warm_check=warm_check, criterion=criterion,
                        force_scale=force_scale, solver=solver, time=time)
    if axial != "auto":
        return inflated(est, inflate)
    return inflated(_auto_with_axial_variants(runner, data, est, initial=initial,
                                              warm_check=warm_check, criterion=criterion,
                                              force_scale=force_scale, solver=solver,
                                              time=time), inflate)


def _variant_of_size(lm: LoadModel, n: int, what: str) -> LoadModel:
    """The axial variant of ``lm`` (or ``lm``) with n parameters; ValueError if none."""
    for v in [lm] + axial_variants(lm):
        if v.n_params == n:
            return v
    sizes = " or ".join(f"({v.n_params},)" for v in [lm] + axial_variants(lm))
    raise ValueError(f"{what} must have shape {sizes} for loads={lm.spec!r} (or its axial "
                     f"variants, axial='auto'); got {n} entries")


def _warm_base(initial, lm: LoadModel):
    """The warm start of the base hypothesis: the initial Estimate's θ when it is of
    ``lm``, or of an axial variant of it (its fz left out)."""
    warm = warm_start_for(initial, lm.spec)
    if warm is not None or not isinstance(initial, Estimate):
        return warm
    ilm = initial.load_model
    if (ilm.n_point, ilm.n_dist) == (lm.n_point, lm.n_dist) and ilm.n_axial > lm.n_axial \
            and lm.n_axial == 0:
        parts = [p if p.fz is None else type(p)(p.kind, p.location, p.force, width=p.width,
                                                fz=None)
                 for p in ilm.split(np.asarray(initial.theta))]
        m0 = initial.diagnostics.get("base_moment")
        m0 = None if m0 is None or not np.all(np.isfinite(m0)) else np.asarray(m0)
        return lm.join(parts), m0
    return None


def _explored_estimate(runner: Runner, prob, fit, refit: bool, *, force_scale: float,
                       solver: str, time) -> Estimate:
    """The Estimate of a fitted hypothesis after exploring its other optima, with its
    Laplace evidence and BIC."""
    fit, modes = runner.explore(prob, fit, force_scale)
    logz, bic, _ = log_evidence(prob, fit, force_scale)
    return make_estimate(prob, fit, time=time, force_scale=force_scale, modes=modes,
                         extra={"log_evidence": logz, "bic": bic, "refit": refit,
                                "solver": solver})


def _with_diagnostics(est: Estimate, **extra: Any) -> Estimate:
    diag = dict(est.diagnostics)
    diag.update(extra)
    return replace(est, diagnostics=diag)  # keeps its fit (and sensor)


def _auto_with_axial_variants(runner: Runner, data, est: Estimate, *, initial,
                              warm_check, criterion: str, force_scale: float, solver: str,
                              time) -> Estimate:
    """``loads="auto"`` with ``axial="auto"``: the axial variants of the compared
    hypotheses (:func:`~fbgfilter.estimators.axial.choose_axial_variant` on each with
    point loads, the best other hypothesis as reference) join the comparison."""
    hyps = list(est.diagnostics["hypotheses"])

    def score(e: Estimate) -> float:
        d = e.diagnostics
        return float(d["log_evidence"]) if criterion == "evidence" else -0.5 * float(d["bic"])

    best = max(score(h.estimate) for h in hyps)
    new, scores, fitted_specs, rejected = [], {}, [], []
    for h in hyps:
        lm = h.estimate.load_model
        full = lm.with_axial(lm.n_point)
        if lm.n_plain == 0 or axial_unsupported_reason(full.n_params, data.n_valid):
            continue

        def fit_variant(spec: str, th) -> Estimate:
            prob = runner.problem(spec)
            warm = warm_start_for(initial, spec)
            if warm is not None:
                fit, refit = runner.fit(prob, warm, warm_check)
            else:
                cold = runner.starts(prob, None, scaled=False)
                fit = runner.race(prob, [th] + cold[0], ["axial:score"] + cold[1], None,
                                  RACE_ITERATIONS)
                fit, refit = runner.escape(prob, runner.finish(prob, fit)), False
            return _explored_estimate(runner, prob, fit, refit, force_scale=force_scale,
                                      solver=solver, time=time)

        _, choice, fitted = choose_axial_variant(
            h.estimate, runner.problem(full.spec), fit_variant=fit_variant,
            force_scale=force_scale, criterion=criterion, best_other=best)
        scores.update(choice.log_evidence)
        fitted_specs += choice.fitted
        rejected += choice.rejected
        new += fitted
    if not scores:
        return est
    all_est = [h.estimate for h in hyps] + new
    specs = [e.load_model.spec for e in all_est]
    z = np.array([score(e) for e in all_est])
    p = np.exp(z - z.max())
    p /= p.sum()
    hyps_out = tuple(
        Hypothesis(s, e.load_model.n_params, float(e.diagnostics["log_evidence"]),
                   float(e.diagnostics["bic"]), float(pk), e)
        for s, e, pk in zip(specs, all_est, p))
    # an axial variant wins only by a decisive margin over its base (AXIAL_DECISIVE_LOG_BF)
    axial_extra = np.array([e.load_model.n_axial for e in all_est]) > 0
    axial_extra[: len(hyps)] = False
    k = int(np.argmax(z - AXIAL_DECISIVE_LOG_BF * axial_extra))
    chosen = all_est[k]
    for h in hyps:
        scores.setdefault(h.spec, score(h.estimate))
    base_spec = chosen.load_model.with_axial(0).spec if chosen.load_model.n_point else \
        chosen.load_model.spec
    choice = AxialChoice(specs[k], base_spec, chosen.load_model.n_axial > 0, dict(scores),
                         posterior_probabilities(scores, tuple(rejected)), tuple(fitted_specs),
                         tuple(rejected))
    diag = dict(est.diagnostics) if k < len(hyps) else dict(chosen.diagnostics)
    if k >= len(hyps):
        for key in ("criterion", "skipped_hypotheses", "skipped_reasons", "refit",
                    "nfev_total"):
            if key in est.diagnostics:
                diag[key] = est.diagnostics[key]
    diag.update({"hypotheses": hyps_out, "probabilities": dict(zip(specs, map(float, p))),
                 "axial": choice,
                 "nfev_total": int(est.diagnostics.get("nfev_total", 0))
                 + int(sum(e.diagnostics["nfev"] for e in new))})
    return replace(chosen, time=time, diagnostics=diag)  # keeps the chosen one's fit


#: refits of the robust snapshot fit at most (IRLS)
ROBUST_ITERATIONS = 12
#: whitened residual (σ) beyond which the robust fit, once its Huber weights have
#: settled, drops a component (P(|e| > 6) = 2e-9 for Gaussian noise): a gross error then
#: neither biases the estimate by its bounded Huber influence nor its covariance
ROBUST_REJECT = 6.0
#: weight of a dropped component (its variance × 1e12: no information, still PD)
REJECTED_WEIGHT = 1e-12
#: the robust weights have settled when none changes by more than this (relative)
ROBUST_WEIGHT_TOL = 1e-3


def _whitened_residuals(residuals: NDArray[np.float64], chol: NDArray[np.float64]
                        ) -> NDArray[np.float64]:
    """Each station's residual in its whitened basis, L_j⁻¹ r_j (M, 2) with
    C_j = L_j L_jᵀ; NaN at missing stations."""
    e = np.full(residuals.shape, np.nan)
    for j, (r, L) in enumerate(zip(residuals, chol)):
        if np.all(np.isfinite(r)):
            e[j] = np.linalg.solve(L, r)
    return e


def _fit_huber(rod: Rod, stations: NDArray[np.float64], options: SolverOptions,
               curvature: NDArray[np.float64], cov: NDArray[np.float64], loads: str,
               c: Any, kwargs: dict[str, Any]) -> Estimate:
    """The Huber M-estimate of one frame by iteratively reweighted least squares.

    Each station's residual is whitened by the Cholesky factor of its covariance,
    C_j = L_j L_jᵀ (for a diagonal C_j: u1 and u2 divided by their σ); a whitened
    component e with |e| > c gets the Huber weight w = c / |e|, i.e. the covariance
    L_j diag(1 / w) L_jᵀ, and the frame is refitted from the previous estimate until the
    weights settle. Then the components beyond ROBUST_REJECT are dropped (weight
    REJECTED_WEIGHT) and the reweighting continues: Huber's bounded influence of a gross
    error would otherwise still bias the estimate by about c σ per outlier, which the
    covariance does not contain.
    """
    try:
        ok = not isinstance(c, bool) and np.isfinite(float(c)) and float(c) > 0
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"robust must be a positive Huber threshold (whitened units, "
                         f"e.g. 1.345) or None, got {c!r}")
    c = float(c)
    cov = np.asarray(cov, dtype=float)
    chol = np.linalg.cholesky(cov)
    weight = np.ones(curvature.shape)
    est = _fit_frame(rod, stations, options, curvature, cov, loads, **kwargs)
    refits = 0
    reject = False
    for _ in range(ROBUST_ITERATIONS):
        e = np.abs(_whitened_residuals(np.asarray(est.diagnostics["residuals"]), chol))
        e = np.where(np.isfinite(e), e, 0.0)
        gross = e > max(ROBUST_REJECT, c)
        new = np.where(e > c, c / np.where(e > 0, e, 1.0), 1.0)
        if reject:
            new = np.where(gross, REJECTED_WEIGHT, new)
        if np.allclose(new, weight, rtol=ROBUST_WEIGHT_TOL, atol=0.0):
            if reject or not gross.any():
                break
            # the Huber fit has settled: drop the gross errors it found, refit
            reject = True
            new = np.where(gross, REJECTED_WEIGHT, new)
        weight = new
        inflated = np.einsum("jab,jb,jcb->jac", chol, 1.0 / weight, chol)
        est = _fit_frame(rod, stations, options, curvature, inflated, loads,
                         **dict(kwargs, initial=est))
        refits += 1
    missing = ~np.all(np.isfinite(curvature), axis=1)
    shown = np.where(missing[:, None], np.nan, weight)
    diag = dict(est.diagnostics)
    valid = ~missing[:, None]
    n_dropped = int(np.sum(valid & (weight <= REJECTED_WEIGHT)))
    diag.update({"robust": float(c), "robust_weight": shown,
                 "downweighted": int(np.sum(valid & (weight < 1.0))),
                 "rejected_components": n_dropped,
                 "robust_iterations": refits})
    # a dropped component carries no information: it is no degree of freedom either
    fit = est.fit
    if fit is not None and n_dropped:
        fit = goodness_of_fit(fit.chi2, fit.dof - n_dropped, fit.converged)
        diag.update({"dof": fit.dof, "p_value": fit.p_value})
    return Estimate(est.mean, est.cov, est.names, est.load_model, time=est.time,
                    diagnostics=diag, fit=fit)


# ============================================================================ public API
def _check_prior(prior, n: int):
    if prior is None:
        return None
    try:
        mu, P = prior
    except (TypeError, ValueError):
        raise ValueError("prior must be a pair (mean (n,), covariance (n, n))") from None
    mu = np.asarray(mu, dtype=float)
    P = np.asarray(P, dtype=float)
    if mu.shape != (n,) or P.shape != (n, n):
        raise ValueError(f"prior mean must be ({n},) and covariance ({n}, {n}); got "
                         f"{mu.shape}, {P.shape}")
    if not (np.all(np.isfinite(mu)) and np.all(np.isfinite(P))):
        raise ValueError("prior must be finite")
    if not np.allclose(P, P.T, rtol=1e-9, atol=0.0) or np.any(np.linalg.eigvalsh(P) <= 0):
        raise ValueError("prior covariance must be symmetric positive definite")
    return mu, P


@sensor_first("crlb", _CRLB_FORM)
def crlb(sensor: Sensor, loads: Sequence | None = None, *,
         theta: ArrayLike | None = None,
         load_model: LoadModel | None = None) -> NDArray[np.float64]:
    """Cramér–Rao bound on θ: the inverse Fisher information (JᵀR⁻¹J)⁻¹, (n, n).

    The load configuration is given either as ``loads`` (PointLoad / DistributedLoad
    objects; θ and the load model follow, with the axial component included when a
    point load has a non-zero fz) or as ``theta`` with ``load_model``. Rows and columns
    are ordered as ``load_model.names``. Directions the sensor cannot resolve get very
    large variances (see :mod:`.snapshot_posterior`).

    Parameters
    ----------
    sensor : Sensor
        Its noise must be known: R is the per-station curvature covariance
        (:meth:`Sensor.curvature_noise_cov`: the curvature noise, or the wavelength
        noise propagated through the fiber's common-mode-rejecting inverse or the
        calibration gains); its stations and rod solver options are used.
    loads : sequence of PointLoad, DistributedLoad, optional
    theta : (n,) array_like, optional
    load_model : LoadModel, optional

    Returns
    -------
    (n, n) array

    Raises
    ------
    TypeError
        ``sensor`` is not a Sensor (the old form ``crlb(rod, stations, loads, ...)``).
    ValueError
        The sensor's noise is unknown; neither or both of ``loads`` and ``theta``.
    """
    sensor.require_noise("crlb")
    L = sensor.rod.length
    if (loads is None) == (theta is None):
        raise ValueError("give either loads (load objects) or theta with load_model")
    if loads is not None:
        loads = list(loads)
        for ld in loads:
            if not isinstance(ld, (PointLoad, DistributedLoad)):
                raise ValueError(f"loads must be PointLoad or DistributedLoad, got {ld!r}")
        if load_model is None:
            pts = [ld for ld in loads if isinstance(ld, PointLoad)]
            axial = any(ld.force[2] != 0 for ld in pts)
            load_model = LoadModel(L, len(pts), len(loads) - len(pts), axial=axial)
        load_model = sensor.load_model(load_model)
        th = load_model.theta(loads)
    else:
        if load_model is None:
            raise ValueError("theta needs its load_model")
        load_model = sensor.load_model(load_model)
        th = np.asarray(theta, dtype=float)
        if th.shape != (load_model.n_params,):
            raise ValueError(f"theta must have shape ({load_model.n_params},) for "
                             f"{load_model.names}; got {th.shape}")
    cov = sensor.curvature_noise_cov()
    M = sensor.n_stations
    Rinv = np.zeros((2 * M, 2 * M))
    for j in range(M):
        Rinv[2 * j:2 * j + 2, 2 * j:2 * j + 2] = np.linalg.inv(cov[j])
    mm = MeasurementModel(sensor.rod, sensor.stations, load_model, options=sensor.options)
    _, H = mm.h_and_jacobian(th)
    return robust_inverse(H.T @ Rinv @ H)[0]
