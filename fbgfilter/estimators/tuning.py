"""Process noise and process choice of the trackers.

:func:`default_process_noise` sets the process noise from the rod's scales;
:func:`tune_noise` fits scale factors of the process (and measurement) noise to a
recording by maximising the innovation log-likelihood of an EKF pass;
:func:`choose_process` picks the motion model ("auto": random walk or constant velocity,
whichever has the larger likelihood on :func:`tuning_frames`) and the prior of
:func:`fbgfilter.track`; it fits the factors on the linearised recording
(:mod:`fbgfilter.estimators.linearised`: one rod batch per round instead of a rod solve
per frame and evaluation) and scores each candidate with one EKF pass. The EKF is imported inside the functions that run it, so that
``import fbgfilter`` does not load filterpy.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..estimate import Estimate
from ..process import ProcessModel
from ..rod import ConvergenceError
from .._validate import check_times as _check_times
from .initialisation import initial_state
from .sequential import (DEFAULT_GATE, StateConstraints, model_noise_cov, rod_scales,
                         with_noise_cov)

__all__ = [
    "AUTO_PROCESSES",
    "DEFAULT_TUNE_FRAMES",
    "NoiseTuning",
    "ProcessChoice",
    "WANDER_FRACTION",
    "choose_process",
    "default_process_noise",
    "rod_scales",
    "tune_noise",
    "tuning_frames",
]

#: frames of a recording used by the automatic process-noise tuning of :func:`fbgfilter.track`
DEFAULT_TUNE_FRAMES = 300
#: tolerances of the automatic tuning on the linearised recording: the log factors to
#: about 5 %, the log-likelihood to 0.05
LINEARISED_XTOL = 0.05
LINEARISED_FTOL = 0.05
#: process noise of the EKF pass whose filtered trajectory the tuning linearises around,
#: relative to the rod-scale random walk (large: the pass follows the frames)
TRAJECTORY_INFLATION = 100.0
#: the following pass filters every this-many-th tuning frame (and the last)
FOLLOW_STRIDE = 2


# --------------------------------------------------------------------------- defaults
#: default process noise: each θ component wanders by this fraction of its rod scale
#: over the recording
WANDER_FRACTION = 0.1


def default_process_noise(model: Any, kind: str = "random_walk", duration: float = 1.0,
                          fraction: float = WANDER_FRACTION) -> ProcessModel:
    """Process model whose components wander by ``fraction`` of their rod scale over
    ``duration`` seconds.

    Spectral densities q_i = (fraction · scale_i)² / duration (random walk, θ²/s) or
    (fraction · scale_i)² / duration³ (constant velocity, θ²/s³), with the scales of
    :func:`rod_scales`. :func:`fbgfilter.track` multiplies these by factors tuned on the recording.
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
    loc = np.sort(np.asarray([b.location for b in lm.blocks], dtype=int))
    width = np.sort(np.asarray([b.width for b in lm.blocks if b.width is not None],
                               dtype=int))
    rest = np.setdiff1d(np.arange(n), np.concatenate([loc, width]))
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
               prior_mean: ArrayLike, prior_cov: ArrayLike, *,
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
    model, process, prior_mean, prior_cov
        As for the trackers (the starting point of the fit); R is ``model.noise_cov``.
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
    R0 = model_noise_cov(model)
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
                trk = EKFTracker(model=model if rs == 1.0 else with_noise_cov(model, R0 * rs),
                                 process=proc, prior_mean=m0, prior_cov=P0, gate=gate)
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


def _ekf_pass(model: Any, process: ProcessModel, times, Z, prior_mean, prior_cov,
              gate: float | None) -> dict:
    """One EKF pass (the trackers' own filter) over the frames: its forward record."""
    from .kalman import EKFTracker

    return EKFTracker(model=model, process=process, prior_mean=prior_mean,
                      prior_cov=prior_cov, gate=gate).forward(times, Z)


#: relinearisations at most of the automatic tuning (the loop stops earlier once a
#: relinearisation moves no factor of the leading candidate by more than the tolerance)
MAX_LINEARISATIONS = 3


def _linearised_tunings(model: Any, candidates: Sequence[tuple[ProcessModel, Any, Any]],
                        times, Z, trajectory, gate: float | None) -> list[NoiseTuning]:
    """The process factors of every candidate of :func:`choose_process`, fitted and
    compared on **one** linearised recording.

    Round 1 linearises around ``trajectory`` (the following EKF pass of
    :func:`tuning_start`) and fits every candidate's factors there
    (:func:`~fbgfilter.estimators.linearised.maximise_on`: decade grid, then local
    search; compiled passes only); each further round relinearises around the
    RTS-smoothed trajectory of the leading candidate and refits every candidate there
    from its factors, until the leader and its factors settle. The candidates' log
    likelihoods are those of the last, shared, linearised recording: a comparison on the
    same data and the same linearisation (no EKF scoring pass per candidate).
    """
    from .linearised import linearise, maximise_on, scaled_process, smoothed_on

    groups = _default_groups(model)
    cons = StateConstraints.from_model(model)
    n = int(model.n_params)
    box = (np.log(1e-6), np.log(1e6))
    us = [np.zeros(len(groups)) for _ in candidates]
    fs = [np.nan] * len(candidates)
    evals = [0] * len(candidates)
    th = np.asarray(trajectory, dtype=float)[:, :n]
    leader, rounds = -1, 0
    for rounds in range(1, MAX_LINEARISATIONS + 1):
        lin = linearise(model, Z, cons.clip(th), gate)
        prev = [u.copy() for u in us]
        for i, (proc, m0, C0) in enumerate(candidates):
            us[i], fs[i], k = maximise_on(lin, proc, times, m0, C0, groups, us[i],
                                          grid=rounds == 1, xtol=LINEARISED_XTOL,
                                          ftol=LINEARISED_FTOL)
            evals[i] += k
        new_leader = int(np.argmin(fs))
        moved = np.max(np.abs(us[new_leader] - prev[new_leader])) if rounds > 1 else np.inf
        settled = new_leader == leader and moved < np.log1p(LINEARISED_XTOL)
        leader = new_leader
        if settled or rounds == MAX_LINEARISATIONS:
            break
        proc, m0, C0 = candidates[leader]
        th = smoothed_on(lin, scaled_process(proc, groups, us[leader]), times, m0,
                         C0)[:, :n]
    out = []
    R = model_noise_cov(model)
    for (proc, _, _), u, f, k in zip(candidates, us, fs, evals):
        at_bound = bool(np.any(np.isclose(u, box[0]) | np.isclose(u, box[1])))
        out.append(NoiseTuning(process_scale=np.exp(u), measurement_scale=1.0,
                               groups=tuple(groups),
                               process=scaled_process(proc, groups, u), noise_cov=R,
                               log_likelihood=-float(f), n_evaluations=k,
                               diagnostics={"at_bound": at_bound, "method": "linearised",
                                            "linearisations": rounds,
                                            "linearised_log_likelihood": -float(f)}))
    return out


@dataclass(frozen=True, eq=False)
class TuningStart:
    """What the automatic tuning starts from, computed once and shared with the
    recording's axial decision (:func:`tuning_start`).

    Attributes
    ----------
    frames : (K,) int
        The tuning frames (:func:`tuning_frames`).
    prior_mean : (n_state,), prior_cov : (n_state, n_state)
        Prior of the state of ``process`` at the first frame
        (:func:`~.initialisation.initial_state`).
    process : ProcessModel
        The process model that prior belongs to (the first candidate).
    initial : dict
        How it was obtained ("source", "frame").
    trajectory : (K, n) or None
        θ of the following EKF pass (a random walk with ``TRAJECTORY_INFLATION`` × the
        rod-scale noise) at the tuning frames: filtered at the ``followed`` ones,
        interpolated in time between them; the first linearisation points of the
        tuning. None when the noise is not tuned.
    n_params : int
        θ size of the model it belongs to.
    followed : (K2,) int
        Positions in ``frames`` of the frames the following pass filtered (every
        ``FOLLOW_STRIDE``-th and the last).
    """

    frames: NDArray[np.int64]
    prior_mean: NDArray[np.float64]
    prior_cov: NDArray[np.float64]
    initial: dict
    trajectory: NDArray[np.float64] | None
    n_params: int
    process: ProcessModel
    followed: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))


def tuning_start(model: Any, times: ArrayLike, measurements: ArrayLike,
                 process: ProcessModel, *,
                 prior: Estimate | tuple[ArrayLike, ArrayLike] | None = None,
                 gate: float | None = DEFAULT_GATE,
                 tune_frames: int = DEFAULT_TUNE_FRAMES, follow: bool = True
                 ) -> TuningStart:
    """The prior and the linearisation points of :func:`choose_process`'s tuning.

    Parameters
    ----------
    model : MeasurementModel (with noise_cov)
    times : (T,) s, measurements : (T, m)
    process : ProcessModel
        The first candidate (its state layout is the prior's).
    prior : as for :func:`fbgfilter.track` (default: the snapshot fit of the first
        usable frame)
    gate : NIS gate of the following pass
    tune_frames : frames of :func:`tuning_frames`
    follow : run the following EKF pass over the tuning frames (the tuned noise needs
        it; "rod" or given noise does not)
    """
    t = _check_times(times)
    Z = np.asarray(measurements, dtype=float)
    n = int(model.n_params)
    if int(tune_frames) != tune_frames or tune_frames < 3:
        raise ValueError(f"tune_frames must be an integer >= 3, got {tune_frames}")
    model_noise_cov(model)  # R is needed: fail before the snapshot fit
    duration = float(t[-1] - t[0]) if t.size > 1 else 1.0
    rw = default_process_noise(model, "random_walk", duration)
    x0, P0, info = initial_state(model, Z, process, prior=prior)
    idx = tuning_frames(t.size, int(tune_frames))
    trajectory = None
    if follow and t.size > 2:
        # linearisation points of the fast tuning (shared by the candidates): one EKF
        # pass that follows the data closely — a random walk with TRAJECTORY_INFLATION ×
        # the rod-scale noise — so that the points are near the truth whatever the
        # load's speed
        # on every FOLLOW_STRIDE-th tuning frame, interpolated in time to the others (the
        # tuning relinearises around its own smoothed trajectory from the second round)
        fast = rw.with_density(rw.spectral_density * TRAJECTORY_INFLATION)
        followed = np.unique(np.r_[np.arange(0, idx.size, FOLLOW_STRIDE), idx.size - 1])
        sub = _ekf_pass(model, fast, t[idx[followed]], Z[idx[followed]], x0[:n],
                        P0[:n, :n], gate)["x"][:, :n]
        trajectory = np.column_stack([np.interp(t[idx], t[idx[followed]], sub[:, j])
                                      for j in range(n)]).reshape(idx.size, n)
    else:
        followed = np.zeros(0, dtype=np.int64)
    return TuningStart(idx, x0, P0, info, trajectory, n, process, followed)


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
        EKF passes over the tuning frames, all candidates together (the compiled
        passes of the linearised fit are ``tuning.n_evaluations``).
    """

    process: ProcessModel
    prior_mean: NDArray[np.float64]
    prior_cov: NDArray[np.float64]
    initial: dict
    tuning: NoiseTuning | None
    log_likelihood: Mapping[str, float]
    n_evaluations: int = 0


def choose_process(model: Any, times: ArrayLike, measurements: ArrayLike,
                   *, process: str | ProcessModel = "auto",
                   process_noise: str | ArrayLike = "auto",
                   prior: Estimate | tuple[ArrayLike, ArrayLike] | None = None,
                   gate: float | None = DEFAULT_GATE,
                   tune_frames: int = DEFAULT_TUNE_FRAMES,
                   start: TuningStart | None = None) -> ProcessChoice:
    """The process model (motion model and noise) and prior of :func:`fbgfilter.track`.

    Parameters
    ----------
    model : MeasurementModel
    times : (T,) s, measurements : (T, m)
    process : {"auto", "random_walk", "constant_velocity"} or ProcessModel
        "auto": fit both kinds and keep the one with the larger innovation
        log-likelihood on the tuning frames (both have one noise factor per group, so
        this is also the AIC choice). A ProcessModel is used as it is.
    process_noise : "auto", "rod" or (n,) array_like
        "auto": rod-scale density tuned on the frames of :func:`tuning_frames`; "rod":
        the rod-scale density untuned ("auto" kinds then compared by the likelihood of
        one pass each); an array: q per θ component of the named kind (of a random
        walk with ``process="auto"``).
    prior : as for :func:`fbgfilter.track`
    gate : NIS gate of the tuning passes
    tune_frames : int, frames scored (spread over the recording)
    start : TuningStart, optional
        The prior and linearisation points when already computed (by
        :func:`tuning_start` with the same arguments, e.g. for the recording's axial
        decision); computed here otherwise.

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
        x0, P0, info = initial_state(model, Z, process, prior=prior)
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
    if start is None or start.n_params != n or start.process.kind != candidates[0].kind \
            or (tune and start.trajectory is None) or start.frames.size > T \
            or (start.frames.size and start.frames[-1] >= T):
        start = tuning_start(model, t, Z, candidates[0], prior=prior, gate=gate,
                             tune_frames=tune_frames, follow=tune)
    idx = start.frames
    x0, P0, info = start.prior_mean, start.prior_cov, start.initial
    passes = 0 if start.trajectory is None else 1
    starts = []
    for proc in candidates:
        if proc.n_state == x0.size:
            m0, C0 = x0, P0
        else:   # the same θ prior, with (or without) rates
            m0, C0, _ = initial_state(model, Z, proc, prior=(x0[:n], P0[:n, :n]))
        starts.append((proc, m0, C0))
    results = []
    if tune:
        tunings = _linearised_tunings(model, starts, t[idx], Z[idx], start.trajectory, gate)
        for (proc, m0, C0), tuning in zip(starts, tunings):
            results.append((tuning.process, m0, C0, tuning, tuning.log_likelihood))
    else:
        for proc, m0, C0 in starts:
            ll = float("nan")
            if len(candidates) > 1:
                fw = _ekf_pass(model, proc, t[idx], Z[idx], m0, C0, gate)
                ll = float(np.nansum(fw["robust_log_likelihood"]))
                passes += 1
            results.append((proc, m0, C0, None, ll))
    best = max(range(len(results)),
               key=lambda i: results[i][4] if np.isfinite(results[i][4]) else -np.inf)
    proc, m0, C0, tuning, _ = results[best]
    if tuning is not None and tuning.diagnostics["at_bound"]:
        warnings.warn(f"the tuned process-noise factors {tuning.process_scale} "
                      f"({proc.kind}) reached their bounds: the tuning frames hardly "
                      f"constrain the noise (e.g. a load that does not move within them); "
                      f"check the result or give the process noise explicitly "
                      f"(--process-noise / [estimation] process_noise in the CLI, "
                      f"process_noise= in fg.track)",
                      RuntimeWarning, stacklevel=3)
    lls = {r[0].kind: r[4] for r in results} if len(results) > 1 else {}
    return ProcessChoice(proc, m0, C0, info, tuning, lls, passes)
