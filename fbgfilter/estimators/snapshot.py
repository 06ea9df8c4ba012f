"""Snapshot (per-frame) load estimation from one curvature profile, with uncertainty.

Model-based estimation inverts the full Cosserat measurement model
(:class:`fbgfilter.MeasurementModel`, exact Jacobian) frame by frame. This module is
the façade; the parts live where their concern is, imports running one way:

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
* here: :func:`estimate_snapshot`, :func:`estimate_frame` and the **precision limit**
  :func:`crlb`, the Cramér–Rao bound (JᵀR⁻¹J)⁻¹ on θ.

Wavelength-level input: :func:`estimate_snapshot_wavelengths` converts wavelengths to
curvature with :meth:`fbgfilter.MulticoreFiber.curvature_from_wavelengths` (per-station
weighted least squares that rejects the common mode) and passes the curvature and its
propagated per-station 2×2 covariance (``noise_cov``) to :func:`estimate_snapshot`.
For a linear fiber model with a per-station common mode this loses no information on
the curvature.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..estimate import Estimate
from ..fiber import MulticoreFiber
from ..loads import LoadModel
from ..model import MeasurementModel
from ..rod import DistributedLoad, PointLoad, Rod, SolverOptions, check_stations
from .hypotheses import Hypothesis, _estimate_auto
from .snapshot_posterior import _estimate, _log_evidence, _robust_inverse
from .snapshot_problem import FORCE_SCALE, _prepare, _station_cov
from .snapshot_runner import _initial_for, _Runner

__all__ = [
    "estimate_snapshot",
    "estimate_snapshot_wavelengths",
    "crlb",
    "Hypothesis",
    "FORCE_SCALE",
]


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


def estimate_snapshot(rod: Rod, stations: ArrayLike, curvature: ArrayLike,
                      noise_std: float | ArrayLike | None = 0.02, loads: str = "auto", *,
                      noise_cov: ArrayLike | None = None,
                      prior: tuple[ArrayLike, ArrayLike] | None = None,
                      initial: ArrayLike | Estimate | None = None,
                      k_max: int = 2, kinds: tuple[str, ...] = ("point", "dist"),
                      hypotheses: Sequence[str] | None = None,
                      criterion: str = "evidence", axial: bool = False,
                      n_starts: int = 2, solver: str = "lm", max_iter: int = 60,
                      tol: float = 1e-6, warm_check: float | None = 1e-6,
                      force_scale: float = FORCE_SCALE,
                      options: SolverOptions = SolverOptions(),
                      time: float | None = None) -> Estimate:
    """Estimate the loads on the rod from one measured curvature profile.

    Parameters
    ----------
    rod : Rod
    stations : (M,) array_like
        Grating arc lengths, m.
    curvature : (M, 2) or (M, 3) array_like
        Measured (u1, u2[, u3]) at the stations, 1/m, body frame; u3 is ignored.
        NaN marks a missing value: those rows are left out (see ``diagnostics``).
    noise_std : float or array_like broadcastable to (M, 2)
        Standard deviation of each curvature component, 1/m (independent noise).
    loads : str
        A fixed hypothesis ("point:1", "point:2", "dist:2", "point:1+dist:1", ...) or
        "auto": compare ``hypotheses`` (default: every combination of 0..``k_max``
        loads of ``kinds``) and return the most probable one.
    noise_cov : (M, 2, 2) array_like, optional
        Per-station covariance of (u1, u2), (1/m)²; replaces ``noise_std`` (e.g. the
        covariance propagated from wavelengths, see
        :func:`estimate_snapshot_wavelengths`).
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
        How "auto" weighs hypotheses: Laplace evidence (prior in the module docstring,
        hypotheses equally probable) or BIC (posterior ∝ exp(−BIC/2)).
    axial : bool
        Also estimate the axial force component of point loads (only resolved through
        large deflection).
    n_starts : int
        Distinct segmentation starts per hypothesis when started cold (plus the scaled,
        exchanged-role and greedy starts of the module docstring).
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
    options : SolverOptions
        Rod discretisation.
    time : float, optional
        Time stamp stored in the estimate, s.

    Returns
    -------
    Estimate
        ``mean``, ``cov``, ``names``, ``loads``, ``magnitudes``, ``magnitude_std`` and
        ``diagnostics`` with: "spec", "cost" (½ whitened χ², incl. prior), "chi2",
        "dof", "p_value", "nfev", "nit", "converged", "n_valid" (valid measurement
        rows), "missing_stations", "residuals" ((M, 2) measured − fitted, NaN where
        missing), "whitened_residuals", "rcond" (reciprocal condition of the scaled
        information; tiny → some directions are not resolved and have very large
        variance), "base_moment", "start", "log_evidence", "bic", "refit"; for "auto"
        also "hypotheses" (tuple of :class:`Hypothesis`, in the order compared),
        "probabilities" ({spec: probability}) and "criterion".

    Raises
    ------
    ValueError
        Bad shapes or values; every station missing; a fixed hypothesis with more
        parameters than valid measurements.
    """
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
    st = check_stations(rod, stations)
    data = _prepare(st, curvature, noise_std, noise_cov)
    runner = _Runner(rod, data, axial=axial, options=options, solver=solver,
                     max_iter=int(max_iter), tol=float(tol), n_starts=int(n_starts),
                     force_scale=float(force_scale))
    L = rod.length

    if not isinstance(loads, str):
        raise ValueError(f"loads must be a spec string such as 'point:1' or 'auto', got "
                         f"{loads!r}")
    if loads.strip().lower() != "auto":
        spec = LoadModel.from_spec(loads, L, axial=axial).spec
        lm = LoadModel.from_spec(spec, L, axial=axial)
        if lm.n_params > data.n_valid:
            raise ValueError(f"loads={loads!r} has {lm.n_params} parameters but only "
                             f"{data.n_valid} valid measurements remain")
        prob = runner.problem(spec, _check_prior(prior, lm.n_params))
        fit, refit = runner.fit(prob, _initial_for(initial, spec), warm_check)
        fit, modes = runner.explore(prob, fit, force_scale)
        logz, bic, _ = _log_evidence(prob, fit, force_scale)
        return _estimate(prob, fit, time=time, force_scale=force_scale, modes=modes,
                         extra={"log_evidence": logz, "bic": bic, "refit": refit,
                                "solver": solver})

    # ------------------------------------------------------------------ "auto"
    if prior is not None:
        raise ValueError("prior applies to one hypothesis: pass a fixed loads spec")
    if initial is not None and not isinstance(initial, Estimate):
        raise ValueError("for loads='auto', initial must be an Estimate (a θ vector does "
                         "not say which hypothesis it belongs to)")
    return _estimate_auto(runner, data, L, hypotheses=hypotheses, k_max=k_max, kinds=kinds,
                          axial=axial, initial=initial, tol=tol, warm_check=warm_check,
                          criterion=criterion, force_scale=force_scale, solver=solver,
                          time=time)


def estimate_snapshot_wavelengths(rod: Rod, fiber: MulticoreFiber, wavelengths: ArrayLike,
                                  reference: ArrayLike | None = None,
                                  noise_pm: float | ArrayLike = 1.0, loads: str = "auto",
                                  **kwargs: Any) -> Estimate:
    """Estimate the loads from one multicore-FBG read-out (wavelength level).

    The wavelengths are converted to curvature per station by
    :meth:`MulticoreFiber.curvature_from_wavelengths` (which rejects the common mode:
    temperature and axial strain); the curvature and its propagated (M, 2, 2)
    covariance go to :func:`estimate_snapshot` as ``curvature`` and ``noise_cov``.
    Stations with fewer than three usable cores are missing (NaN).

    Parameters
    ----------
    rod : Rod
    fiber : MulticoreFiber
        Its stations are the measurement stations.
    wavelengths : (M, C) array_like
        Measured Bragg wavelengths, nm (NaN for a missing core).
    reference : (M, C) array_like, optional
        Zero-strain wavelengths, nm (default the fiber's Bragg wavelengths).
    noise_pm : float or array_like (C,) or (M, C)
        Wavelength noise standard deviation, pm.
    loads : str
        As in :func:`estimate_snapshot`.
    **kwargs
        Passed on to :func:`estimate_snapshot` (not ``noise_std`` / ``noise_cov``).

    Returns
    -------
    Estimate
        As :func:`estimate_snapshot`, with ``diagnostics["common_mode"]`` (M,) and
        ``diagnostics["curvature"]`` (M, 2).
    """
    if "noise_std" in kwargs or "noise_cov" in kwargs:
        raise ValueError("estimate_snapshot_wavelengths takes noise_pm; the curvature "
                         "covariance follows from it")
    meas = fiber.curvature_from_wavelengths(wavelengths, reference=reference,
                                            noise_pm=noise_pm)
    if meas.curvature.shape != (fiber.n_stations, 2):
        raise ValueError(f"wavelengths must have shape ({fiber.n_stations}, "
                         f"{fiber.n_cores}) (one read-out)")
    cov = np.where(meas.valid[:, None, None], meas.covariance, np.eye(2))
    est = estimate_snapshot(rod, fiber.stations, meas.curvature, None, loads,
                            noise_cov=cov, **kwargs)
    diag = dict(est.diagnostics)
    diag["common_mode"] = np.array(meas.common_mode)
    diag["curvature"] = np.array(meas.curvature)
    return Estimate(est.mean, est.cov, est.names, est.load_model, time=est.time,
                    diagnostics=diag)


def crlb(rod: Rod, stations: ArrayLike | None = None, loads: Sequence | None = None,
         noise_std: float | ArrayLike | None = 0.02, *,
         theta: ArrayLike | None = None, load_model: LoadModel | None = None,
         noise_cov: ArrayLike | None = None,
         fiber: MulticoreFiber | None = None, noise_pm: float | ArrayLike = 1.0,
         options: SolverOptions = SolverOptions()) -> NDArray[np.float64]:
    """Cramér–Rao bound on θ: the inverse Fisher information (JᵀR⁻¹J)⁻¹, (n, n).

    The load configuration is given either as ``loads`` (PointLoad / DistributedLoad
    objects; θ and the load model follow, with the axial component included when a
    point load has a non-zero fz) or as ``theta`` with ``load_model``. Rows and columns
    are ordered as ``load_model.names``. Directions the sensor cannot resolve get very
    large variances (see the module docstring).

    Parameters
    ----------
    rod : Rod
    stations : (M,) array_like, optional
        Grating arc lengths, m (not needed with ``fiber``).
    loads : sequence of PointLoad, DistributedLoad, optional
    theta : (n,) array_like, optional
    load_model : LoadModel, optional
    noise_std : float or array_like broadcastable to (M, 2)
        Curvature noise per component, 1/m.
    noise_cov : (M, 2, 2) array_like, optional
        Per-station curvature covariance, (1/m)²; replaces ``noise_std``.
    fiber : MulticoreFiber, optional
        Use its stations and the curvature covariance propagated from ``noise_pm``
        (:meth:`MulticoreFiber.curvature_noise_covariance`).
    noise_pm : float or array_like
        Wavelength noise std, pm (with ``fiber``).
    options : SolverOptions

    Returns
    -------
    (n, n) array
    """
    L = rod.length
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
        th = load_model.theta(loads)
    else:
        if load_model is None:
            raise ValueError("theta needs its load_model")
        th = np.asarray(theta, dtype=float)
        if th.shape != (load_model.n_params,):
            raise ValueError(f"theta must have shape ({load_model.n_params},) for "
                             f"{load_model.names}; got {th.shape}")
    if fiber is not None:
        st = np.asarray(fiber.stations, dtype=float)
        if stations is not None and not np.allclose(np.asarray(stations, float), st):
            raise ValueError("stations differ from fiber.stations")
        noise_cov = fiber.curvature_noise_covariance(noise_pm)
    else:
        if stations is None:
            raise ValueError("give stations or a fiber")
        st = np.asarray(stations, dtype=float)
    st = check_stations(rod, st)
    M = st.size
    cov = _station_cov(M, noise_std, noise_cov, np.zeros(2 * M, bool))
    Rinv = np.zeros((2 * M, 2 * M))
    for j in range(M):
        Rinv[2 * j:2 * j + 2, 2 * j:2 * j + 2] = np.linalg.inv(cov[j])
    mm = MeasurementModel(rod, st, load_model, options=options)
    _, H = mm.h_and_jacobian(th)
    return _robust_inverse(H.T @ Rinv @ H)[0]


def estimate_frame(model: MeasurementModel, z: ArrayLike,
                   loads: str | LoadModel | None = None, **kwargs: Any) -> Estimate:
    """Snapshot estimate from one model-space frame, with the model's own noise R.

    The entry point for code that holds a :class:`MeasurementModel` (the trackers'
    initialisation and re-acquisition); :func:`estimate_snapshot` is the same for a
    :class:`~fbgfilter.Sensor` and a frame in the sensor's units.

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
        Passed to the snapshot estimator (``initial``, ``warm_check``, ``k_max``, ...).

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
    kwargs.setdefault("options", model.options)
    R = model.noise_cov
    M = model.n_stations
    if model.level == "curvature":
        cov = np.stack([R[2 * j:2 * j + 2, 2 * j:2 * j + 2] for j in range(M)])
        return estimate_snapshot(model.rod, model.stations, zz.reshape(M, 2), None, loads,
                                 noise_cov=cov, **kwargs)
    fib = model.fiber
    noise_pm = np.sqrt(np.diag(R)).reshape(M, fib.n_cores) * 1e3
    return estimate_snapshot_wavelengths(model.rod, fib, zz.reshape(M, fib.n_cores),
                                         noise_pm=noise_pm, loads=loads, **kwargs)
