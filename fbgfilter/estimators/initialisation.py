"""Initialisation of the trackers: the prior of the first frame and re-acquisition.

Both come from the snapshot estimator on one frame
(:func:`fbgfilter.estimators.snapshot.estimate_frame`, with the model's own noise R):
:func:`initial_state` fits the first usable frame (covariance × ``PRIOR_INFLATION``, since
the tracker processes that frame again) or takes a given prior; :func:`snapshot_reinitialiser`
is the ``reinitialise`` hook of the sequential trackers, which re-acquires the track from
a gated frame that fits the load model on its own.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..estimate import Estimate
from ..model import MeasurementModel
from ..process import ProcessModel
from ..rod import ConvergenceError
from .._validate import check_covariance as _check_covariance
from .sequential import (DEFAULT_GATE, StateConstraints, check_vector, guard_covariance,
                         rod_scales)
from .axial import (AXIAL_FRAMES, AxialChoice, choose_axial_recording, informative_frames,
                    screen_axial_recording)
from .snapshot import estimate_frame

__all__ = ["PRIOR_INFLATION", "initial_state", "snapshot_frame", "snapshot_reinitialiser",
           "recording_axial_choice", "screened_axial_choice"]

#: the snapshot covariance is inflated by this factor to become the tracker's prior
#: (so that the first frame, which the tracker also processes, is not double counted)
PRIOR_INFLATION = 100.0
#: prior standard deviation of a temperature change "dT" the snapshot does not fit, K
DT_PRIOR_STD = 10.0


def initial_state(model: MeasurementModel, measurements: NDArray[np.float64],
                  process: ProcessModel, *,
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
        With ``noise_cov`` (R) set, as :meth:`fbgfilter.Sensor.model` builds it.
    measurements : (T, m)
        1-D model-space frames of the recording.
    process : ProcessModel
    prior : Estimate or (mean, cov), optional
    rate_std : (n,) array_like, optional
        Prior standard deviation of the rates, θ units / s.
    inflation : float
        Factor on the snapshot covariance.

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
            return (check_vector("prior mean", mean, ns),
                    _check_covariance("prior cov", cov, ns), {"source": "prior", "frame": None})
        mean = check_vector("prior mean", mean, n)
        cov = _check_covariance("prior cov", cov, n)
        info = {"source": "prior", "frame": None}
    else:
        mean, cov, info = _snapshot_prior(model, measurements)
        cov = cov * float(inflation)
    if ns > n:
        mean = np.concatenate([mean, np.zeros(n)])
        full = np.zeros((ns, ns))
        full[:n, :n] = cov
        full[n:, n:] = np.diag(rate_std ** 2)
        cov = full
    cons = StateConstraints.from_model(model)
    return cons.clip(mean), guard_covariance(cons.cap(cov)), info


def snapshot_frame(model: MeasurementModel, z: NDArray[np.float64], *,
                   initial: ArrayLike | None = None, warm_check: float | None = None
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """Snapshot estimate of θ from one 1-D measurement vector: (mean (n,), cov (n, n),
    χ² p-value of the fit).

    The one place where the trackers call the snapshot estimator, through
    :func:`~fbgfilter.estimators.snapshot.estimate_frame` with the model's R. Its θ has
    no "dT": a wavelength-level model's temperature change gets 0 ± ``DT_PRIOR_STD`` K.
    ``initial`` (θ of the loads) warm-starts the fit; with ``warm_check`` a poor warm fit
    is refitted from cold starts (see ``estimate_snapshot``); without ``initial`` the fit
    starts cold. Raises ValueError or ConvergenceError when the fit is impossible.
    """
    lm = model.load_model
    n = int(model.n_params)
    kw: dict[str, Any] = {"warm_check": warm_check}
    if initial is not None:
        kw["initial"] = np.asarray(initial, dtype=float)[: lm.n_params]
    est = estimate_frame(model, z, lm, **kw)
    mean = np.asarray(est.mean, dtype=float)
    cov = np.asarray(est.cov, dtype=float)
    if n > mean.size:  # "dT"
        mean = np.concatenate([mean, [0.0]])
        full = np.zeros((n, n))
        full[:-1, :-1] = cov
        full[-1, -1] = DT_PRIOR_STD ** 2
        cov = full
    return mean, cov, float(est.diagnostics.get("p_value", np.nan))


def _snapshot_prior(model: MeasurementModel, Z: NDArray[np.float64]
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64], dict]:
    """Snapshot estimate of the first frame with enough valid rows (tries up to five):
    at least twice as many rows as load parameters when a frame has that many, else at
    least one more than the parameters (a sparse layout with a missing grating: 3
    stations of which 2 remain give 4 rows for the 3 parameters of a point load)."""
    n = int(model.n_params)
    counts = np.sum(~np.isnan(Z), axis=1)
    need = max(n + 1, 2 * model.load_model.n_params)
    usable = np.flatnonzero(counts >= need)
    if usable.size == 0:
        need = n + 1
        usable = np.flatnonzero(counts >= need)
    if usable.size == 0:
        raise ValueError(f"no frame has the {need} valid measurement rows needed to "
                         f"initialise {n} parameters (at least one more than the "
                         f"parameters); pass a prior")
    last_err: Exception | None = None
    for k in usable[:5]:
        try:
            mean, cov, _ = snapshot_frame(model, Z[k])
        except (ValueError, ConvergenceError) as err:
            last_err = err
            continue
        return mean, cov, {"source": "snapshot", "frame": int(k)}
    raise ValueError(f"the snapshot estimator failed on the first usable frames "
                     f"({last_err}); pass a prior") from last_err


def snapshot_reinitialiser(model: MeasurementModel, *, gate: float | None = DEFAULT_GATE,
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

    Parameters
    ----------
    model : MeasurementModel
        With ``noise_cov`` (R) set.
    gate : float or None
        The trackers' NIS gate probability (None: the default's).
    inflation : float
        Factor on the snapshot covariance.
    """
    if getattr(model, "noise_cov", None) is None:
        raise ValueError("snapshot_reinitialiser needs a model with noise_cov (R)")
    # one more row than parameters: the χ² test of the frame's fit then has a degree of
    # freedom (a sparse layout with a missing grating may never give more)
    need = int(model.n_params) + 1
    p_min = 1.0 - (DEFAULT_GATE if gate is None else float(gate))

    def reinitialise(t: float, z: NDArray[np.float64], theta_pred: NDArray[np.float64],
                     n_gated: int):
        if np.count_nonzero(~np.isnan(z)) < need:
            return None
        try:
            mean, cov, p = snapshot_frame(model, z, initial=theta_pred,
                                          warm_check=p_min if n_gated > 1 else None)
        except (ValueError, ConvergenceError):
            return None
        if not (p >= p_min):
            return None
        return mean, cov * float(inflation)

    return reinitialise


def recording_axial_choice(model: MeasurementModel, measurements: NDArray[np.float64],
                           n_frames: int = AXIAL_FRAMES) -> AxialChoice:
    """``axial="auto"`` for a recording: which point loads of ``model``'s load model get
    their axial force, decided once from the data (:mod:`.axial`).

    The snapshot comparison of the load model and its axial variants (``axial="auto"``
    of :func:`~fbgfilter.estimators.snapshot.estimate_frame`) on ``n_frames``
    informative frames spread over the recording (in each of as many equal stretches
    the frame with the largest median |measurement|, whitened by the noise; at
    wavelength level about each channel's median over time), their log evidences summed
    per variant.

    Parameters
    ----------
    model : MeasurementModel
        With ``noise_cov`` (R); its load model is the base (e.g. "point:1").
    measurements : (T, m)
        1-D model-space frames of the recording.
    n_frames : int
        Frames compared.

    Returns
    -------
    AxialChoice
        ``spec`` is the load model to track; ``frames`` the frames compared.
    """
    lm = model.load_model
    Z = np.asarray(measurements, dtype=float)
    frames = _axial_frames(model, Z, np.arange(Z.shape[0]), n_frames)

    def compare(k: int) -> AxialChoice | None:
        try:
            est = estimate_frame(model, Z[k], lm.spec, axial="auto")
        except (ValueError, ConvergenceError):
            return None
        return est.diagnostics.get("axial")

    return choose_axial_recording(frames, compare, lm)


def _axial_frames(model: MeasurementModel, Z: NDArray[np.float64], candidates: NDArray[np.int64],
                  n_frames: int) -> NDArray[np.int64]:
    """The informative frames of :func:`recording_axial_choice` among ``candidates``
    (indices into Z): in each of ``n_frames`` equal stretches of the candidates the one
    with the largest median |measurement| whitened by the noise (at wavelength level
    about each channel's median over the recording), among those with enough valid
    rows for the all-axial variant."""
    lm = model.load_model
    sd = np.sqrt(np.diag(model.noise_cov))
    dev = Z if model.level == "curvature" else Z - np.nanmedian(Z, axis=0)
    dev = dev[candidates]
    need = max(int(model.n_params) + 1, 2 * lm.with_axial(lm.n_point).n_params)
    usable = np.sum(~np.isnan(dev), axis=1) >= need
    dev = np.where(usable[:, None], dev, np.nan)
    return np.asarray(candidates)[informative_frames(dev, n_frames, scale=sd)]


def screened_axial_choice(model: MeasurementModel, full_model: MeasurementModel,
                          measurements: NDArray[np.float64], frames: NDArray[np.int64],
                          trajectory: NDArray[np.float64], n_frames: int = AXIAL_FRAMES
                          ) -> AxialChoice | None:
    """:func:`recording_axial_choice` without a snapshot fit when the data clearly do
    not call for an axial force: the linearised evidence
    (:func:`~fbgfilter.estimators.axial.screen_axial_recording`) at ``n_frames``
    informative frames among ``frames``, at the points ``trajectory`` (θ of ``model``
    at each of ``frames``, e.g. the tuning's following EKF pass). None when it does not
    decide (the caller then runs :func:`recording_axial_choice`).

    Parameters
    ----------
    model : MeasurementModel
        The base (its load model, e.g. "point:1"), with noise_cov.
    full_model : MeasurementModel
        The same loads all axial (``sensor.model(lm.with_axial(lm.n_point))``).
    measurements : (T, m)
    frames : (K,) int
        Frames of the recording where ``trajectory`` is known.
    trajectory : (K, n)
    n_frames : int
    """
    Z = np.asarray(measurements, dtype=float)
    frames = np.asarray(frames, dtype=np.int64)
    pick = _axial_frames(model, Z, frames, n_frames)
    if pick.size == 0:
        return None
    pos = np.searchsorted(frames, pick)
    th = np.asarray(trajectory, dtype=float)[pos, : model.n_params]
    return screen_axial_recording(full_model, Z[pick], th, pick, model.load_model)
