"""Time-varying load scenarios → simulated curvature recordings (with faults).

Every simulator returns a :class:`~fbgfilter.Recording` (the one recording type).

A scenario is a truth trajectory θ(t) of a :class:`~fbgfilter.LoadModel` sampled at the
frame times; :func:`simulate_recording` solves the rod for every frame in one batched
call and adds measurement noise and, optionally, faults: dropped frames, missing
gratings, outlier frames and outlier values (single components). Scenario helpers: :func:`moving_point_load` (a slowly
moving, slowly varying point load) and :func:`sample_process` (a trajectory drawn from
a process model).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .process import ProcessModel
from .loads import LoadModel
from .recording import Recording
from .rod import Rod, SolverOptions, check_stations, solve_batch
from .sensor import Sensor
from ._validate import check_curvature_std, check_times

__all__ = ["Recording", "add_component_outliers", "moving_point_load", "sample_process",
           "simulate_recording"]


def _probability(name: str, p: float) -> float:
    p = float(p)
    if not (0.0 <= p <= 1.0):
        raise ValueError(f"{name} must be a probability in [0, 1], got {p}")
    return p


def check_outlier_scale(outlier_scale: float | tuple[float, float]) -> tuple[float, float]:
    """The range (lo, hi) of gross-error sizes, in noise standard deviations, from a
    scalar (lo = hi) or a pair 0 < lo <= hi."""
    arr = np.atleast_1d(np.asarray(outlier_scale, dtype=float))
    if arr.shape not in ((1,), (2,)):
        raise ValueError(f"outlier_scale must be a number or a (lo, hi) pair of noise "
                         f"standard deviations, got {outlier_scale!r}")
    lo, hi = float(arr[0]), float(arr[-1])
    if not (np.isfinite(lo) and np.isfinite(hi) and 0 < lo <= hi):
        raise ValueError(f"outlier_scale must be positive (a (lo, hi) range needs "
                         f"0 < lo <= hi), got {outlier_scale!r}")
    return lo, hi


def check_faults(dropout: float, missing: float, outliers: float,
                 outlier_scale: float | tuple[float, float],
                 component_outliers: float = 0.0) -> tuple[float, float, float]:
    """Validated fault probabilities (dropout, missing, outliers) of a simulation; also
    checks ``outlier_scale`` and ``component_outliers``."""
    check_outlier_scale(outlier_scale)
    _probability("component_outliers", component_outliers)
    return (_probability("dropout", dropout), _probability("missing", missing),
            _probability("outliers", outliers))


def outlier_sizes(scale: tuple[float, float], shape: tuple[int, ...],
                  rng: np.random.Generator) -> NDArray[np.float64] | float:
    """Gross-error sizes in noise standard deviations: the scalar itself when lo = hi
    (no random draw, today's outlier frames), else uniform in [lo, hi]."""
    lo, hi = scale
    return lo if lo == hi else rng.uniform(lo, hi, size=shape)


def add_component_outliers(data: NDArray[np.float64], sd: NDArray[np.float64] | float,
                           probability: float, scale: tuple[float, float],
                           rng: np.random.Generator, present: NDArray[np.bool_]
                           ) -> NDArray[np.bool_]:
    """Add gross errors to single values, in place: every present value of ``data``
    (T, M, ch) independently with ``probability`` gets ± size × ``sd`` (size uniform in
    ``scale``, random sign). Returns the mask (T, M, ch) of the values hit."""
    hit = (rng.random(data.shape) < probability) & present
    n = int(np.count_nonzero(hit))
    if n:
        size = outlier_sizes(scale, (n,), rng)
        sign = rng.choice([-1.0, 1.0], size=n)
        sd_full = np.broadcast_to(sd, data.shape[1:])
        idx = np.nonzero(hit)
        data[idx] += size * sign * sd_full[idx[1], idx[2]]
    return hit


def truth_curvature(rod: Rod, stations: NDArray[np.float64], load_model: LoadModel,
                    theta: NDArray[np.float64], options: SolverOptions) -> NDArray[np.float64]:
    """Noise-free body-frame curvature (T, M, 3) of each frame's θ (T, n).

    Every frame is solved from the straight-rod guess (frames may differ a lot)."""
    raw, _ = load_model.raw(theta)
    return solve_batch(rod, load_model.structure, raw, stations, options=options,
                       warm=False).curvature


def simulate_recording(rod: Rod, stations: ArrayLike, load_model: LoadModel,
                       truth: ArrayLike, times: ArrayLike, noise_std: float | ArrayLike,
                       rng: np.random.Generator, *, dropout: float = 0.0,
                       missing: float = 0.0, outliers: float = 0.0,
                       outlier_scale: float | tuple[float, float] = 30.0,
                       component_outliers: float = 0.0,
                       options: SolverOptions = SolverOptions()) -> Recording:
    """Simulate a noisy curvature recording of a load trajectory.

    Parameters
    ----------
    rod : Rod
    stations : (M,) array_like
        Grating arc lengths, m.
    load_model : LoadModel
    truth : (T, n) array_like
        θ per frame (locations outside the rod are clipped by the load model).
    times : (T,) array_like
        Strictly increasing frame times, s.
    noise_std : float or array_like broadcastable to (M, 2)
        Standard deviation of the additive Gaussian curvature noise, 1/m (> 0).
    rng : numpy.random.Generator
    dropout : float
        Probability that a frame is dropped (all NaN).
    missing : float
        Probability that a grating (both components) is missing (NaN) in a frame.
    outliers : float
        Probability that a (not dropped) frame gets a gross error: a random quarter of
        its present gratings (at least one) get ± ``outlier_scale`` × ``noise_std``
        added to both components (random signs).
    outlier_scale : float or (lo, hi)
        Size of the gross errors in noise standard deviations: a number, or a range
        from which each error's size is drawn uniformly.
    component_outliers : float
        Probability that a single present value (one u1 or u2 of one grating in a frame
        that is not dropped), independently of all others, gets a gross error of
        ± ``outlier_scale`` × ``noise_std`` (random sign).
    options : SolverOptions
        Rod discretisation.

    Returns
    -------
    Recording
        ``level="curvature"``, ``data`` (T, M, 2) in 1/m, the truth, and the
        ``sensor`` (rod, stations, ``noise_std``) it was simulated with; ``outlier``
        marks the frames with any gross error and ``outlier_mask`` (T, M, 2) the values
        that got one.
    """
    if not isinstance(rng, np.random.Generator):
        raise ValueError("rng must be a numpy.random.Generator")
    st = check_stations(rod, stations)
    M = st.size
    t = check_times(times)
    T = t.size
    th = np.asarray(truth, dtype=float)
    if th.shape != (T, load_model.n_params):
        raise ValueError(f"truth must have shape ({T}, {load_model.n_params}) for "
                         f"{load_model.names}, got {th.shape}")
    if not np.all(np.isfinite(th)):
        raise ValueError("truth must be finite")
    sd = check_curvature_std(noise_std, M)
    dropout, missing, outliers = check_faults(dropout, missing, outliers, outlier_scale,
                                              component_outliers)
    scale = check_outlier_scale(outlier_scale)
    curv = truth_curvature(rod, st, load_model, th, options)[:, :, :2]
    curv = curv + sd * rng.standard_normal((T, M, 2))
    miss = rng.random((T, M)) < missing
    drop = rng.random(T) < dropout
    out = (rng.random(T) < outliers) & ~drop
    mask = np.zeros((T, M, 2), bool)
    for k in np.flatnonzero(out):
        present = np.flatnonzero(~miss[k])
        if present.size == 0:
            out[k] = False
            continue
        hit = present[rng.random(present.size) < 0.25]
        if hit.size == 0:
            hit = present[[rng.integers(present.size)]]
        sign = rng.choice([-1.0, 1.0], size=(hit.size, 2))
        curv[k, hit] += outlier_sizes(scale, (hit.size, 2), rng) * sd[hit] * sign
        mask[k, hit] = True
    if component_outliers > 0:
        present = np.broadcast_to((~miss & ~drop[:, None])[:, :, None], (T, M, 2))
        mask |= add_component_outliers(curv, sd, component_outliers, scale, rng, present)
        out = out | mask.any(axis=(1, 2))
    curv[miss] = np.nan
    curv[drop] = np.nan
    sensor = Sensor(rod, st, noise_std=sd, options=options)
    return Recording(times=t, data=curv, level="curvature", sensor=sensor, truth=th,
                     load_model=load_model, dropped=drop, outlier=out, outlier_mask=mask)


def moving_point_load(times: ArrayLike, *, length: float = 0.2,
                      location: tuple[float, float] = (0.08, 0.16),
                      force: tuple[float, float] = (0.15, 0.35),
                      angle: tuple[float, float] = (0.0, 1.5), period: float = 10.0,
                      axial: bool = False) -> NDArray[np.float64]:
    """θ trajectory (T, 3) — (s, fx, fy) — of one slowly moving point load.

    The location oscillates over ``location`` (m) with period ``period`` (s), the force
    magnitude over ``force`` (N) with period 1.6 × ``period``, and its direction in the
    (x, y) plane swings over ``angle`` (rad) with period 2.3 × ``period``; all start at
    the lower end (t = 0) and vary smoothly.

    Returns
    -------
    (T, 3) array for ``LoadModel(length, n_point=1)``, or (T, 4) with a zero fz when
    ``axial``.
    """
    t = np.asarray(times, dtype=float)
    if t.ndim != 1 or not np.all(np.isfinite(t)):
        raise ValueError("times must be a finite 1-D array")
    if not (np.isfinite(period) and period > 0):
        raise ValueError(f"period must be positive, got {period}")
    (s0, s1), (f0, f1), (a0, a1) = location, force, angle
    if not (0.0 <= s0 <= length and 0.0 <= s1 <= length):
        raise ValueError(f"location range must lie on the rod [0, {length}], got {location}")

    def wave(lo, hi, per):
        return lo + (hi - lo) * 0.5 * (1.0 - np.cos(2.0 * np.pi * t / per))

    s = wave(s0, s1, period)
    mag = wave(f0, f1, 1.6 * period)
    ang = wave(a0, a1, 2.3 * period)
    cols = [s, mag * np.cos(ang), mag * np.sin(ang)]
    if axial:
        cols.append(np.zeros_like(t))
    return np.stack(cols, axis=1)


def sample_process(process: ProcessModel, x0: ArrayLike, times: ArrayLike,
                   rng: np.random.Generator) -> NDArray[np.float64]:
    """A state trajectory (T, n_state) drawn from the process model, starting at x0 at
    ``times[0]`` (x_{k+1} = F(dt) x_k + w_k, w_k ~ N(0, Q(dt)))."""
    if not isinstance(rng, np.random.Generator):
        raise ValueError("rng must be a numpy.random.Generator")
    t = check_times(times)
    x = np.asarray(x0, dtype=float)
    if x.shape != (process.n_state,):
        raise ValueError(f"x0 must have shape ({process.n_state},), got {x.shape}")
    out = np.empty((t.size, x.size))
    out[0] = x
    for k in range(1, t.size):
        dt = t[k] - t[k - 1]
        L = np.linalg.cholesky(process.noise(dt))
        out[k] = process.transition(dt) @ out[k - 1] + L @ rng.standard_normal(x.size)
    return out
