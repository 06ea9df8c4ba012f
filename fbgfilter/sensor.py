"""What a physical instrument is: the rod, its grating stations, optionally the fiber or
a per-station calibration, and the measurement noise.

A :class:`Sensor` is the first argument of every public estimator
(:func:`fbgfilter.estimate_snapshot`, :func:`fbgfilter.crlb`, :func:`fbgfilter.track`).
It owns its noise, as a Stone Soup measurement model owns its ``covar()``: the
estimators never take a noise beside it. Its measurement level follows from what it
holds:

* **curvature level** (rod and stations only): a frame is the measured bending
  curvature (u1, u2) per station, (M, 2) in 1/m; the noise ``noise_std`` is in 1/m.
* **wavelength level** (with a :class:`~fbgfilter.MulticoreFiber` or a
  :class:`~fbgfilter.Calibration`): a frame is the Bragg wavelength per station and
  core, (M, C) in nm; the noise ``noise_pm`` is in pm. With a fiber the measurement
  model predicts the wavelengths (optionally with a uniform temperature change dT as a
  nuisance parameter, ``temperature``); with a calibration the wavelengths are mapped
  to curvature by its gain matrices and the model works on curvature with the
  propagated per-station covariance.

A noise of ``None`` means *unknown*: estimators that need it say so; :func:`crlb`
refuses such a sensor.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace
from typing import Any, Callable, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .fiber import Calibration, CurvatureMeasurement, MulticoreFiber
from .loads import LoadModel
from .model import MeasurementModel
from .rod import Rod, SolverOptions, check_stations

__all__ = ["Sensor", "require_sensor", "sensor_first"]

_PM_TO_NM = 1e-3


def _readonly(a: ArrayLike) -> NDArray[np.float64]:
    arr = np.array(a, dtype=float)
    arr.setflags(write=False)
    return arr


def _is_auto(value: Any) -> bool:
    return isinstance(value, str) and value == "auto"


def _positive_noise(value: ArrayLike, shape: tuple[int, int], name: str, unit: str,
                    layout: str) -> NDArray[np.float64]:
    if isinstance(value, str):
        raise ValueError(f"{name} must be a number in {unit}, an array, 'auto' or None; got "
                         f"the text {value!r}")
    sd = np.asarray(value, dtype=float)
    try:
        sd = np.broadcast_to(sd, shape)
    except ValueError:
        raise ValueError(f"{name} must be a scalar, {layout} or {shape}; got shape "
                         f"{sd.shape}") from None
    if not np.all(np.isfinite(sd)) or np.any(sd <= 0):
        raise ValueError(f"{name} must be positive and finite ({unit})")
    return _readonly(sd)


@dataclass(frozen=True, eq=False)
class Sensor:
    """A physical FBG instrument: rod, grating stations, fiber or calibration, noise.

    Parameters
    ----------
    rod : Rod
    stations : (M,) array_like, optional
        Grating arc lengths from the clamped base, m, inside [0, L]. Taken from the
        fiber when one is given (a given ``stations`` must then agree with it).
    fiber : MulticoreFiber, optional
        Wavelength level: the fiber's core geometry and Bragg wavelengths define the
        measurement model.
    calibration : Calibration, optional
        Wavelength level: per-station gain matrices map wavelengths (nm) to curvature
        (1/m); mutually exclusive with ``fiber``.
    noise_std : float, array_like broadcastable to (M, 2), "auto" or None
        Curvature noise standard deviation per station and component, 1/m (curvature
        level). ``"auto"``: measured from the recording by :func:`fbgfilter.track`
        (:func:`fbgfilter.estimate_noise`); ``None``: unknown.
    noise_pm : float, array_like broadcastable to (M, C), "auto" or None
        Wavelength noise standard deviation per station and core, pm (wavelength
        level); ``"auto"`` and ``None`` as for ``noise_std``.
    temperature : bool, optional
        With a fiber: estimate a uniform temperature change dT (K) as a nuisance
        parameter (default ``True``, the same for the API, the config file and the
        CLI). Not available at curvature level or with a calibration.
    options : SolverOptions
        Rod discretisation and solver tolerances.

    Examples
    --------
    >>> sensor = Sensor(rod, stations, noise_std=0.02)                     # doctest: +SKIP
    >>> sensor = Sensor(rod, fiber=fiber, noise_pm=1.0)                    # doctest: +SKIP
    """

    rod: Rod
    stations: NDArray[np.float64] | None = None
    fiber: MulticoreFiber | None = None
    calibration: Calibration | None = None
    noise_std: NDArray[np.float64] | None = None
    noise_pm: NDArray[np.float64] | None = None
    temperature: bool | None = None
    options: SolverOptions = field(default_factory=SolverOptions)

    def __post_init__(self) -> None:
        if not isinstance(self.rod, Rod):
            raise TypeError(f"rod must be a fbgfilter.Rod, got {type(self.rod).__name__}")
        if self.fiber is not None and self.calibration is not None:
            raise ValueError("give a fiber or a calibration, not both")
        if self.fiber is not None and not isinstance(self.fiber, MulticoreFiber):
            raise TypeError("fiber must be a fbgfilter.MulticoreFiber")
        if self.calibration is not None and not isinstance(self.calibration, Calibration):
            raise TypeError("calibration must be a fbgfilter.Calibration")
        if not isinstance(self.options, SolverOptions):
            raise TypeError("options must be a fbgfilter.SolverOptions")
        # stations
        if self.fiber is not None:
            st = np.asarray(self.fiber.stations, dtype=float)
            if self.stations is not None:
                given = np.asarray(self.stations, dtype=float)
                if given.shape != st.shape or not np.allclose(given, st, rtol=0,
                                                              atol=1e-12):
                    raise ValueError("stations differ from fiber.stations; give one of them")
        else:
            if self.stations is None:
                raise ValueError("a sensor without a fiber needs stations (M,), m")
            st = np.asarray(self.stations, dtype=float)
        st = check_stations(self.rod, st)
        if self.calibration is not None and self.calibration.n_stations != st.size:
            raise ValueError(f"the calibration has {self.calibration.n_stations} stations, "
                             f"stations has {st.size}")
        object.__setattr__(self, "stations", _readonly(st))
        M = st.size
        # noise
        if self.level == "curvature":
            if self.noise_pm is not None:
                raise ValueError("noise_pm is a wavelength-level noise; a curvature-level "
                                 "sensor takes noise_std (1/m)")
            if self.noise_std is not None and not _is_auto(self.noise_std):
                object.__setattr__(self, "noise_std", _positive_noise(
                    self.noise_std, (M, 2), "noise_std", "1/m", "(2,) per component"))
        else:
            if self.noise_std is not None:
                raise ValueError("noise_std is a curvature-level noise; a sensor with a "
                                 "fiber or calibration takes noise_pm (pm)")
            if self.noise_pm is not None and not _is_auto(self.noise_pm):
                object.__setattr__(self, "noise_pm", _positive_noise(
                    self.noise_pm, (M, self.n_channels), "noise_pm", "pm",
                    "(C,) per core"))
        # temperature
        if self.temperature is None:
            object.__setattr__(self, "temperature", self.fiber is not None)
        elif not isinstance(self.temperature, (bool, np.bool_)):
            raise TypeError("temperature must be True, False or None")
        elif self.temperature and self.fiber is None:
            raise ValueError("temperature (a uniform dT in the model) needs a fiber; at "
                             "curvature level or with a calibration it does not apply")
        object.__setattr__(self, "temperature", bool(self.temperature))

    # ----------------------------------------------------------------- description
    @property
    def level(self) -> str:
        """"curvature" or "wavelength": what one frame of this sensor holds."""
        if self.fiber is None and self.calibration is None:
            return "curvature"
        return "wavelength"

    @property
    def n_stations(self) -> int:
        return int(self.stations.size)

    @property
    def n_channels(self) -> int:
        """Values per station in a frame: 2 (u1, u2) or the number of cores C."""
        if self.fiber is not None:
            return self.fiber.n_cores
        if self.calibration is not None:
            return self.calibration.n_cores
        return 2

    @property
    def frame_shape(self) -> tuple[int, int]:
        """Shape of one frame: (M, 2) curvature in 1/m or (M, C) wavelengths in nm."""
        return (self.n_stations, self.n_channels)

    @property
    def noise(self) -> NDArray[np.float64] | None:
        """The noise in the sensor's own units, (M, 2) 1/m or (M, C) pm; None if
        unknown (also when it is to be estimated, ``noise_auto``)."""
        value = self.noise_std if self.level == "curvature" else self.noise_pm
        return None if _is_auto(value) else value

    @property
    def noise_auto(self) -> bool:
        """The noise is to be measured from the recording (``noise_std="auto"`` or
        ``noise_pm="auto"``): :func:`fbgfilter.track` does so with
        :func:`fbgfilter.estimate_noise` and reports the value it used."""
        value = self.noise_std if self.level == "curvature" else self.noise_pm
        return _is_auto(value)

    @property
    def noise_known(self) -> bool:
        return self.noise is not None

    @property
    def noise_name(self) -> str:
        """"noise_std" or "noise_pm"."""
        return "noise_std" if self.level == "curvature" else "noise_pm"

    @property
    def noise_unit(self) -> str:
        """The unit of the sensor's noise: "1/m" (curvature) or "pm" (wavelength)."""
        return "1/m" if self.level == "curvature" else "pm"

    def require_noise(self, what: str) -> None:
        """Raise a ValueError saying that ``what`` needs a known noise."""
        if self.noise_auto:
            raise ValueError(f"{what} needs the sensor's measurement noise, which is to "
                             f"be measured from a recording ({self.noise_name}='auto'): "
                             f"one frame cannot tell noise from signal. Measure it with "
                             f"fg.estimate_noise(times, z) on a recording (fg.track does "
                             f"this itself), take it from the instrument's file, or give "
                             f"{self.noise_name}=<σ in {self.noise_unit}>")
        if not self.noise_known:
            raise ValueError(f"{what} needs the sensor's measurement noise, which is "
                             f"unknown ({self.noise_name}=None); build the sensor with "
                             f"{self.noise_name}=<σ in {self.noise_unit}>, e.g. "
                             f"sensor.with_noise(...)")

    def with_noise(self, noise: ArrayLike | None) -> "Sensor":
        """The same sensor with another noise (in its own units: 1/m or pm)."""
        return replace(self, **{self.noise_name: noise})

    def load_model(self, loads: str | LoadModel, axial: bool = False) -> LoadModel:
        """A :class:`LoadModel` on this rod from a spec ("point:1", ...) or as given."""
        if isinstance(loads, LoadModel):
            if abs(loads.length - self.rod.length) > 1e-12 * self.rod.length:
                raise ValueError(f"the load model is for a rod of length {loads.length} m, "
                                 f"the sensor's rod is {self.rod.length} m")
            return loads
        return LoadModel.from_spec(loads, self.rod.length, axial=axial)

    # ----------------------------------------------------------------- noise
    def curvature_noise_cov(self) -> NDArray[np.float64]:
        """Per-station covariance of the curvature (u1, u2) the sensor delivers,
        (M, 2, 2) in (1/m)²: the curvature noise itself, or the wavelength noise
        propagated through the fiber's inverse or the calibration gains."""
        self.require_noise("the curvature covariance")
        if self.level == "curvature":
            sd = self.noise_std
            cov = np.zeros((self.n_stations, 2, 2))
            cov[:, 0, 0] = sd[:, 0] ** 2
            cov[:, 1, 1] = sd[:, 1] ** 2
            return cov
        if self.fiber is not None:
            return self.fiber.curvature_noise_covariance(self.noise_pm)
        g = self.calibration.gain
        var = (self.noise_pm * _PM_TO_NM) ** 2
        return np.einsum("mkc,mc,mjc->mkj", g, var, g)

    def noise_cov(self) -> NDArray[np.float64]:
        """Measurement noise covariance R of the model space, (m, m): curvature
        (2M, 1/m²), fiber wavelengths (M·C, nm²), or curvature from a calibration
        (2M, block-diagonal)."""
        self.require_noise("the measurement covariance")
        if self.calibration is not None:
            blocks = self.curvature_noise_cov()
            M = self.n_stations
            R = np.zeros((2 * M, 2 * M))
            for j in range(M):
                R[2 * j:2 * j + 2, 2 * j:2 * j + 2] = blocks[j]
            return R
        if self.level == "curvature":
            return np.diag(self.noise_std.reshape(-1) ** 2)
        return np.diag((self.noise_pm.reshape(-1) * _PM_TO_NM) ** 2)

    # ----------------------------------------------------------------- models
    def model(self, loads: str | LoadModel, axial: bool = False) -> MeasurementModel:
        """The measurement model h(θ), its Jacobian and its noise R for these loads.

        With a calibration the model is the curvature-level one: frames are mapped to
        curvature first (:meth:`model_measurements`). R is None when the noise is
        unknown.
        """
        lm = self.load_model(loads, axial)
        R = self.noise_cov() if self.noise_known else None
        if self.fiber is not None:
            return MeasurementModel(self.rod, self.stations, lm, fiber=self.fiber,
                                    level="wavelength", temperature=self.temperature,
                                    options=self.options, noise_cov=R)
        return MeasurementModel(self.rod, self.stations, lm, options=self.options,
                                noise_cov=R)

    # ----------------------------------------------------------------- measurements
    def check_measurements(self, z: ArrayLike, frames: bool | None = None
                           ) -> NDArray[np.float64]:
        """Measurements as a float array of shape (M, ch) or (T, M, ch), checked.

        Parameters
        ----------
        z : array_like
            One frame (M, 2) / (M, C) or a recording (T, M, 2) / (T, M, C); NaN marks a
            missing value (a whole-NaN frame is a dropped frame).
        frames : bool, optional
            True: require (T, M, ch); False: require one frame; None: either.

        Raises
        ------
        ValueError
            Wrong shape, or an infinite value.
        """
        a = np.asarray(z, dtype=float)
        M, ch = self.frame_shape
        what = "curvature (u1, u2) in 1/m" if self.level == "curvature" else \
            "wavelengths in nm"
        ok_one = a.shape == (M, ch)
        ok_rec = a.ndim == 3 and a.shape[1:] == (M, ch)
        if (frames is None and not (ok_one or ok_rec)) or (frames is True and not ok_rec) \
                or (frames is False and not ok_one):
            want = {None: f"({M}, {ch}) or (T, {M}, {ch})", True: f"(T, {M}, {ch})",
                    False: f"({M}, {ch})"}[frames]
            raise ValueError(f"measurements must be {what} of shape {want} for this "
                             f"sensor ({M} stations, {self.level} level); got {a.shape}")
        if np.any(np.isinf(a)):
            raise ValueError("measurements must not contain inf (use NaN for missing "
                             "values)")
        return a

    def beyond_elastic_range(self, z: ArrayLike) -> NDArray[np.bool_]:
        """Which stations of checked measurements bend beyond the rod's elastic range
        (:meth:`fbgfilter.Rod.beyond_elastic_range`; wavelengths are converted to
        curvature first).

        Parameters
        ----------
        z : (M, ch) or (T, M, ch)
            Measurements in the sensor's units (see :meth:`check_measurements`).

        Returns
        -------
        (M,) or (T, M) bool
        """
        a = np.asarray(z, dtype=float)
        if self.level == "wavelength":
            # the noise only sets the covariance, which is not used here
            a = self.curvature_from_wavelengths(a, noise_pm=1.0).curvature
        return self.rod.beyond_elastic_range(a)

    def model_measurements(self, z: ArrayLike) -> NDArray[np.float64]:
        """Frames in the model space as 1-D vectors: (m,) for one frame, (T, m) for a
        recording (station-major; see :mod:`fbgfilter.model`). With a calibration the
        wavelengths are mapped to curvature (a station with a missing core is missing)."""
        a = self.check_measurements(z)
        if self.calibration is not None:
            a = self.calibration.apply(a)
        lead = a.shape[:-2]
        return a.reshape(lead + (-1,))

    def curvature_from_wavelengths(self, wavelengths: ArrayLike,
                                   reference: ArrayLike | None = None,
                                   noise_pm: ArrayLike | None = None
                                   ) -> CurvatureMeasurement:
        """Curvature and its propagated covariance from wavelengths, as the sensor's
        fiber or calibration defines them.

        Parameters
        ----------
        wavelengths : (..., M, C) array_like
            Bragg wavelengths, nm (NaN for a missing core).
        reference : (M, C) array_like, optional
            Zero-strain wavelengths, nm: the fiber's Bragg wavelengths or the
            calibration's reference by default.
        noise_pm : float or array_like, optional
            Wavelength noise, pm (default: the sensor's).

        Returns
        -------
        CurvatureMeasurement
        """
        if self.level != "wavelength":
            raise ValueError("curvature_from_wavelengths needs a sensor with a fiber or a "
                             "calibration")
        if noise_pm is None:
            self.require_noise("curvature_from_wavelengths")
            noise_pm = self.noise_pm
        if self.fiber is not None:
            return self.fiber.curvature_from_wavelengths(wavelengths, reference=reference,
                                                         noise_pm=noise_pm)
        cal = self.calibration
        if reference is not None:
            cal = replace(cal, reference=np.asarray(reference, dtype=float))
        wl = np.asarray(wavelengths, dtype=float)
        u = cal.apply(wl)
        M, C = self.frame_shape
        sd = _positive_noise(noise_pm, (M, C), "noise_pm", "pm", "(C,) per core")
        var = (sd * _PM_TO_NM) ** 2
        cov = np.einsum("mkc,mc,mjc->mkj", cal.gain, var, cal.gain)
        valid = np.all(np.isfinite(wl), axis=-1)
        cov = np.broadcast_to(cov, wl.shape[:-2] + cov.shape).copy()
        cov[~valid] = np.where(np.eye(2, dtype=bool), np.inf, 0.0)
        return CurvatureMeasurement(curvature=u, covariance=cov,
                                    common_mode=np.full(wl.shape[:-1], np.nan),
                                    valid=valid,
                                    n_cores_used=np.isfinite(wl).sum(axis=-1))


def require_sensor(value: Any, function: str, example: str) -> Sensor:
    """``value`` if it is a Sensor, else a TypeError that shows the Sensor form.

    Parameters
    ----------
    value : object
        The first argument a public estimator received.
    function : str
        The estimator's name, for the message.
    example : str
        The call in the Sensor form, e.g. ``"fg.track(sensor, times, z)"``.
    """
    if isinstance(value, Sensor):
        return value
    raise TypeError(
        f"{function}() takes a fbgfilter.Sensor as its first argument, got "
        f"{type(value).__name__}. The sensor holds the rod, the stations (or fiber) and "
        f"the noise: sensor = fg.Sensor(rod, stations, noise_std=0.02); {example}")


_F = TypeVar("_F", bound=Callable[..., Any])


def sensor_first(function: str, example: str) -> Callable[[_F], _F]:
    """Decorate a public estimator whose first parameter is a Sensor: any other first
    argument raises :func:`require_sensor`'s TypeError, whatever else was passed (the old
    forms had more positional arguments and other keywords, which Python would reject
    first with a less helpful message). ``inspect`` sees the estimator's own
    signature."""
    def decorate(f: _F) -> _F:
        @functools.wraps(f)
        def checked(sensor: Any = None, *args: Any, **kwargs: Any) -> Any:
            require_sensor(sensor, function, example)
            return f(sensor, *args, **kwargs)
        return checked  # type: ignore[return-value]
    return decorate
