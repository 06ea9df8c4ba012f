"""Named time-varying load scenarios, simulated recordings and scoring against the truth.

A **scenario** is a truth trajectory θ(t) of a fixed :class:`~fbgfilter.LoadModel`
spanning the recording (its shape is defined on the normalised time
τ = (t − t₀)/(t_end − t₀) ∈ [0, 1], so a short and a long recording show the same
story). The built-in scenarios (``SCENARIOS``), with forces sized for the demo rod
(0.2 m Nitinol, 1 mm; scale them with ``force_scale``):

* ``"moving-contact"`` (``point:1``, the default demo): a contact that slides from
  0.4 L to 0.8 L and back while its force grows 0.15 → ~0.33 N and turns;
* ``"ramp"`` (``point:1``): a fixed contact at 0.6 L whose force ramps linearly
  0.05 → 0.40 N, holds, and ramps down to 0.15 N;
* ``"appear-disappear"`` (``point:1``): a 0.25 N contact at 0.7 L fades out, is absent
  (force exactly 0 — the load model keeps its size, zero force means absent) and comes
  back as a 0.30 N contact at 0.45 L in another direction;
* ``"distributed-contact"`` (``dist:1``): a contact patch whose centre moves
  0.55 L → 0.70 L while it widens 0.15 L → 0.30 L, total force 0.20 → 0.30 N;
* ``"two-point"`` (``point:2``): a steady 0.12 N contact at 0.35 L and a second one
  sliding 0.65 L → 0.90 L while growing 0.10 → 0.25 N.

Recordings (a :class:`~fbgfilter.Recording` holding ``times``, ``data``, ``truth``,
``load_model`` and the ``sensor`` it was simulated with):

* curvature level — :func:`simulate_scenario` with ``level="curvature"`` uses
  :func:`fbgfilter.simulate.simulate_recording` (Gaussian curvature noise in 1/m,
  optional dropped frames, missing gratings and outlier frames);
* wavelength level — :func:`simulate_wavelengths` (and ``simulate_scenario(...,
  level="wavelength")``) maps the noise-free curvature through a
  :class:`~fbgfilter.MulticoreFiber` to Bragg wavelengths (nm), adds a slow temperature
  drift common to all cores and gratings (:func:`temperature_drift`, K) and white
  wavelength noise (pm), with the same kinds of faults.

Scoring against the truth lives in :mod:`fbgfilter.metrics` (:func:`~fbgfilter.metrics.score`,
re-exported here).

Every random draw comes from the ``numpy.random.Generator`` passed in.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .fiber import MulticoreFiber
from .loads import LoadModel
from .metrics import MIN_FORCE, Z95, Accuracy, score  # noqa: F401 (re-exported)
from .recording import Recording
from .rod import Rod, SolverOptions, check_stations
from .sensor import Sensor
from ._validate import check_times
from .simulate import (add_component_outliers, check_faults, check_outlier_scale,
                       moving_point_load, outlier_sizes, simulate_recording, truth_curvature)

__all__ = [
    "SCENARIOS",
    "DEFAULT_SCENARIO",
    "DEFAULT_ROD",
    "DEFAULT_STATIONS",
    "Scenario",
    "Accuracy",
    "scenario_truth",
    "simulate_scenario",
    "simulate_wavelengths",
    "temperature_drift",
    "score",
]

#: the demo rod: 0.2 m Nitinol, 1 mm diameter, E = 60 GPa
DEFAULT_ROD = Rod(length=0.2, diameter=1e-3, youngs_modulus=60e9)
#: the demo gratings: 20 stations on [5 mm, 195 mm], m
DEFAULT_STATIONS = np.linspace(0.005, 0.195, 20)
DEFAULT_STATIONS.setflags(write=False)
DEFAULT_SCENARIO = "moving-contact"


# =========================================================================== scenarios
def _phase(times: ArrayLike) -> NDArray[np.float64]:
    """Normalised time τ ∈ [0, 1] over the recording (0 for a single frame)."""
    t = check_times(times)
    span = float(t[-1] - t[0])
    return (t - t[0]) / span if span > 0 else np.zeros_like(t)


def _ramp(tau: NDArray[np.float64], knots: tuple[float, ...], values: tuple[float, ...]
          ) -> NDArray[np.float64]:
    """Piecewise-linear profile through (knots, values), constant outside."""
    return np.interp(tau, knots, values)


def _smooth(tau: NDArray[np.float64], lo: float, hi: float) -> NDArray[np.float64]:
    """Half-cosine from lo (τ = 0) to hi (τ = 1)."""
    return lo + (hi - lo) * 0.5 * (1.0 - np.cos(np.pi * tau))


def _point_block(s, magnitude, angle) -> list[NDArray[np.float64]]:
    return [np.asarray(s, float), magnitude * np.cos(angle), magnitude * np.sin(angle)]


def _moving_contact(times, length, k):
    t = np.asarray(times, dtype=float)
    span = float(t[-1] - t[0]) if t.size > 1 else 1.0
    return moving_point_load(t - t[0], length=length, location=(0.4 * length, 0.8 * length),
                             force=(0.15 * k, 0.35 * k), angle=(0.0, 1.5), period=span)


def _ramp_load(times, length, k):
    tau = _phase(times)
    mag = k * _ramp(tau, (0.1, 0.5, 0.7, 0.9), (0.05, 0.40, 0.40, 0.15))
    return np.stack(_point_block(np.full_like(tau, 0.6 * length), mag,
                                 np.full_like(tau, 0.6)), axis=1)


def _appear_disappear(times, length, k):
    tau = _phase(times)
    first = tau < 0.5
    mag = np.where(first, k * _ramp(tau, (0.30, 0.35), (0.25, 0.0)),
                   k * _ramp(tau, (0.60, 0.65), (0.0, 0.30)))
    s = np.where(first, 0.7 * length, 0.45 * length)
    angle = np.where(first, 0.3, 2.0)
    return np.stack(_point_block(s, mag, angle), axis=1)


def _distributed_contact(times, length, k):
    tau = _phase(times)
    c = _smooth(tau, 0.55 * length, 0.70 * length)
    w = _smooth(tau, 0.15 * length, 0.30 * length)
    total = k * _smooth(tau, 0.20, 0.30)
    angle = 1.0
    return np.stack([c, w, total * np.cos(angle), total * np.sin(angle)], axis=1)


def _two_point(times, length, k):
    tau = _phase(times)
    first = _point_block(np.full_like(tau, 0.35 * length), np.full_like(tau, 0.12 * k),
                         np.full_like(tau, 0.4))
    second = _point_block(_smooth(tau, 0.65 * length, 0.90 * length),
                          k * _smooth(tau, 0.10, 0.25), _smooth(tau, 2.0, 2.6))
    return np.stack(first + second, axis=1)


@dataclass(frozen=True)
class Scenario:
    """A named truth trajectory.

    Attributes
    ----------
    name : str
    loads : str
        Load-model spec of the truth, e.g. "point:1".
    description : str
        One sentence (sizes for the demo rod).
    trajectory : callable
        ``trajectory(times (T,), length m, force_scale) -> θ (T, n)``.
    """

    name: str
    loads: str
    description: str
    trajectory: Callable[[NDArray[np.float64], float, float], NDArray[np.float64]]


SCENARIOS: dict[str, Scenario] = {sc.name: sc for sc in (
    Scenario("moving-contact", "point:1",
             "a contact sliding 0.4 L -> 0.8 L and back, force 0.15 -> 0.33 N, turning",
             _moving_contact),
    Scenario("ramp", "point:1",
             "a fixed contact at 0.6 L, force ramping 0.05 -> 0.40 N, holding, down to 0.15 N",
             _ramp_load),
    Scenario("appear-disappear", "point:1",
             "a 0.25 N contact at 0.7 L fades out, is absent (zero force), and returns as "
             "0.30 N at 0.45 L",
             _appear_disappear),
    Scenario("distributed-contact", "dist:1",
             "a contact patch moving 0.55 L -> 0.70 L while widening 0.15 L -> 0.30 L, "
             "total force 0.20 -> 0.30 N",
             _distributed_contact),
    Scenario("two-point", "point:2",
             "a steady 0.12 N contact at 0.35 L and a second sliding 0.65 L -> 0.90 L, "
             "growing 0.10 -> 0.25 N",
             _two_point),
)}


def _scenario(name: str) -> Scenario:
    try:
        return SCENARIOS[str(name)]
    except KeyError:
        raise ValueError(f"unknown scenario {name!r}; choose one of "
                         f"{', '.join(SCENARIOS)}") from None


def scenario_truth(name: str, times: ArrayLike, *, length: float = 0.2,
                   force_scale: float = 1.0) -> tuple[LoadModel, NDArray[np.float64]]:
    """The load model and truth trajectory of a named scenario.

    Parameters
    ----------
    name : str
        A key of ``SCENARIOS``.
    times : (T,) array_like
        Strictly increasing frame times, s; the scenario spans them.
    length : float
        Rod length L, m (locations are fractions of L).
    force_scale : float
        Factor on every force (the sizes in ``SCENARIOS`` suit the demo rod).

    Returns
    -------
    load_model : LoadModel
    truth : (T, n) θ per frame, in the units of ``load_model.units``
    """
    sc = _scenario(name)
    if not (np.isfinite(length) and length > 0):
        raise ValueError(f"length must be positive (m), got {length}")
    if not (np.isfinite(force_scale) and force_scale > 0):
        raise ValueError(f"force_scale must be positive, got {force_scale}")
    _phase(times)  # validates
    lm = LoadModel.from_spec(sc.loads, float(length))
    truth = np.asarray(sc.trajectory(np.asarray(times, dtype=float), float(length),
                                     float(force_scale)), dtype=float)
    return lm, truth


# =========================================================================== recordings
def _check_rng(rng) -> None:
    if not isinstance(rng, np.random.Generator):
        raise ValueError("rng must be a numpy.random.Generator (np.random.default_rng(seed))")


def temperature_drift(times: ArrayLike, amplitude: float, rng: np.random.Generator
                      ) -> NDArray[np.float64]:
    """A slow, smooth random temperature change (T,) K, zero at the first frame.

    Three sinusoids with periods 4, 2 and 4/3 × the recording's duration, random
    amplitudes and phases, shifted to start at 0 and scaled so that the largest
    excursion |ΔT| equals ``amplitude`` (K); 0 gives no drift.
    """
    _check_rng(rng)
    tau = _phase(times)
    if not (np.isfinite(amplitude) and amplitude >= 0):
        raise ValueError(f"drift amplitude must be >= 0 (K), got {amplitude}")
    a = rng.normal(size=3)
    phi = rng.uniform(0.0, 2.0 * np.pi, size=3)
    k = np.arange(1, 4)
    g = np.sum(a[:, None] * np.sin(0.5 * np.pi * k[:, None] * tau[None, :] + phi[:, None]),
               axis=0)
    g -= g[0]
    peak = float(np.max(np.abs(g)))
    if amplitude == 0 or peak == 0:
        return np.zeros_like(tau)
    return amplitude * g / peak


def simulate_wavelengths(rod: Rod, fiber: MulticoreFiber, load_model: LoadModel,
                         truth: ArrayLike, times: ArrayLike, noise_pm: float,
                         rng: np.random.Generator, *, temperature: ArrayLike | float = 0.0,
                         dropout: float = 0.0, missing: float = 0.0, outliers: float = 0.0,
                         outlier_scale: float | tuple[float, float] = 30.0,
                         component_outliers: float = 0.0,
                         options: SolverOptions = SolverOptions()) -> Recording:
    """Simulate a noisy multicore-FBG read-out (Bragg wavelengths) of a load trajectory.

    λ = fiber.wavelengths(u(θ), temperature_change=ΔT) + noise, with u the noise-free
    curvature of the rod at the fiber's stations.

    Parameters
    ----------
    rod : Rod
    fiber : MulticoreFiber
        Its stations (M,) are the gratings; C cores.
    load_model : LoadModel
    truth : (T, n) array_like
        θ per frame.
    times : (T,) array_like
        Strictly increasing frame times, s.
    noise_pm : float
        Standard deviation of the white wavelength noise per grating and core, pm (> 0).
    rng : numpy.random.Generator
    temperature : float or (T,) array_like
        Temperature change common to every grating and core, K (e.g. from
        :func:`temperature_drift`).
    dropout : float
        Probability that a frame is dropped (all NaN).
    missing : float
        Probability that a single core's peak is missing (NaN) in a frame.
    outliers : float
        Probability that a (not dropped) frame gets a gross error: a random quarter of
        its present gratings (at least one) get ± ``outlier_scale`` × ``noise_pm`` on
        every core (random signs).
    outlier_scale : float or (lo, hi)
        Size of the gross errors in noise standard deviations: a number, or a range
        from which each error's size is drawn uniformly.
    component_outliers : float
        Probability that a single present wavelength (one core of one grating in a frame
        that is not dropped), independently of all others, gets a gross error of
        ± ``outlier_scale`` × ``noise_pm`` (random sign).
    options : SolverOptions

    Returns
    -------
    Recording
        ``level="wavelength"``, ``data`` (T, M, C) nm, ``temperature`` (T,) K, and the
        ``sensor`` (rod, fiber, ``noise_pm``) it was simulated with; ``outlier`` marks
        the frames with any gross error, ``outlier_mask`` (T, M, C) the values hit.
    """
    _check_rng(rng)
    if not isinstance(fiber, MulticoreFiber):
        raise ValueError(f"fiber must be a MulticoreFiber, got {type(fiber).__name__}")
    st = check_stations(rod, fiber.stations)
    tau = _phase(times)  # validates
    t = np.asarray(times, dtype=float)
    T, M, C = tau.size, st.size, fiber.n_cores
    th = np.asarray(truth, dtype=float)
    if th.shape != (T, load_model.n_params):
        raise ValueError(f"truth must have shape ({T}, {load_model.n_params}) for "
                         f"{load_model.names}, got {th.shape}")
    if not np.all(np.isfinite(th)):
        raise ValueError("truth must be finite")
    if not (np.isfinite(noise_pm) and noise_pm > 0):
        raise ValueError(f"noise_pm must be positive (pm), got {noise_pm}")
    dT = np.broadcast_to(np.asarray(temperature, dtype=float), (T,)).copy()
    if not np.all(np.isfinite(dT)):
        raise ValueError("temperature must be finite (K)")
    dropout, missing, outliers = check_faults(dropout, missing, outliers, outlier_scale,
                                              component_outliers)
    scale = check_outlier_scale(outlier_scale)
    curv = truth_curvature(rod, st, load_model, th, options)
    wl = fiber.wavelengths(curv[:, :, :2],
                           temperature_change=np.broadcast_to(dT[:, None], (T, M)))
    sd = 1e-3 * float(noise_pm)  # nm
    wl = wl + sd * rng.standard_normal((T, M, C))
    miss = rng.random((T, M, C)) < missing
    drop = rng.random(T) < dropout
    out = (rng.random(T) < outliers) & ~drop
    mask = np.zeros((T, M, C), bool)
    for k in np.flatnonzero(out):
        present = np.flatnonzero(~np.all(miss[k], axis=1))
        if present.size == 0:
            out[k] = False
            continue
        hit = present[rng.random(present.size) < 0.25]
        if hit.size == 0:
            hit = present[[rng.integers(present.size)]]
        wl[k, hit] += (outlier_sizes(scale, (hit.size, C), rng) * sd
                       * rng.choice([-1.0, 1.0], size=(hit.size, C)))
        mask[k, hit] = ~miss[k, hit]
    if component_outliers > 0:
        mask |= add_component_outliers(wl, sd, component_outliers, scale, rng,
                                       ~miss & ~drop[:, None, None])
        out = out | mask.any(axis=(1, 2))
    wl[miss] = np.nan
    wl[drop] = np.nan
    sensor = Sensor(rod, fiber=fiber, noise_pm=float(noise_pm), options=options)
    return Recording(times=t, data=wl, level="wavelength", sensor=sensor, truth=th,
                     load_model=load_model, temperature=dT, dropped=drop, outlier=out,
                     outlier_mask=mask)


def simulate_scenario(name: str = DEFAULT_SCENARIO, *, rng: np.random.Generator,
                      rod: Rod = DEFAULT_ROD, stations: ArrayLike | None = None,
                      frames: int = 250, rate: float = 100.0, level: str = "curvature",
                      noise_std: float = 0.02, fiber: MulticoreFiber | None = None,
                      noise_pm: float = 1.0, drift: float = 0.5, dropout: float = 0.0,
                      missing: float = 0.0, outliers: float = 0.0,
                      outlier_scale: float | tuple[float, float] = 30.0,
                      component_outliers: float = 0.0, force_scale: float = 1.0,
                      options: SolverOptions = SolverOptions()) -> Recording:
    """Simulate a named scenario as a curvature or wavelength recording.

    Parameters
    ----------
    name : str
        A key of ``SCENARIOS`` (default "moving-contact").
    rng : numpy.random.Generator
        Source of every random draw (noise, drift, faults).
    rod : Rod
        Default: the demo rod (``DEFAULT_ROD``).
    stations : (M,) array_like, optional
        Grating arc lengths, m (default ``DEFAULT_STATIONS``; ignored with ``fiber``).
    frames : int
        Number of frames T (≥ 2).
    rate : float
        Frame rate, Hz; frame k is at t = k / rate s.
    level : {"curvature", "wavelength"}
    noise_std : float
        Curvature noise per component, 1/m (curvature level).
    fiber : MulticoreFiber, optional
        Wavelength level: the fiber (default: the 4-core ``MulticoreFiber(stations)``).
    noise_pm : float
        Wavelength noise per grating and core, pm (wavelength level).
    drift : float
        Largest excursion of the common temperature drift, K (wavelength level).
    dropout, missing, outliers : float
        Fault probabilities per frame (dropped frame), per grating or core (missing
        value) and per frame (gross error), see :func:`simulate_wavelengths` and
        :func:`fbgfilter.simulate.simulate_recording`.
    outlier_scale : float or (lo, hi)
        Size of the gross errors in noise standard deviations (a range: uniform).
    component_outliers : float
        Probability of a gross error on each single present value (u1 or u2 of a
        grating, or one core's wavelength), independently.
    force_scale : float
        Factor on every force of the scenario.
    options : SolverOptions

    Returns
    -------
    Recording
        With ``scenario`` set to ``name``.
    """
    _check_rng(rng)
    if isinstance(frames, bool) or int(frames) != frames or frames < 2:
        raise ValueError(f"frames must be an integer >= 2, got {frames!r}")
    if not (np.isfinite(rate) and rate > 0):
        raise ValueError(f"rate must be positive (Hz), got {rate}")
    times = np.arange(int(frames)) / float(rate)
    lm, truth = scenario_truth(name, times, length=rod.length, force_scale=force_scale)
    if level == "curvature":
        if fiber is not None:
            stations = fiber.stations
        st = DEFAULT_STATIONS if stations is None else stations
        rec = simulate_recording(rod, st, lm, truth, times, noise_std, rng, dropout=dropout,
                                 missing=missing, outliers=outliers,
                                 outlier_scale=outlier_scale,
                                 component_outliers=component_outliers, options=options)
        return replace(rec, scenario=str(name))
    if level == "wavelength":
        if fiber is None:
            fiber = MulticoreFiber(DEFAULT_STATIONS if stations is None else stations)
        dT = temperature_drift(times, drift, rng)
        rec = simulate_wavelengths(rod, fiber, lm, truth, times, noise_pm, rng,
                                   temperature=dT, dropout=dropout, missing=missing,
                                   outliers=outliers, outlier_scale=outlier_scale,
                                   component_outliers=component_outliers, options=options)
        return replace(rec, scenario=str(name))
    raise ValueError(f"level must be 'curvature' or 'wavelength', got {level!r}")
