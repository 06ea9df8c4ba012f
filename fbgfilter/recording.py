"""The one recording type: frames of an FBG instrument over time, with the truth of a
simulation when there is one.

A :class:`Recording` is what the simulators (:func:`fbgfilter.simulate_recording`,
:func:`fbgfilter.scenarios.simulate_scenario`, :func:`fbgfilter.scenarios.simulate_wavelengths`)
return and what :func:`fbgfilter.io.read_recording` reads from a CSV file; the
estimators take its ``times`` and ``data`` (``fg.track(sensor, rec.times, rec.data)``).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .loads import LoadModel
from .sensor import Sensor

__all__ = ["Recording", "LEVELS"]

#: the measurement levels of a recording
LEVELS = ("curvature", "wavelength")


def _readonly(a: ArrayLike, dtype: Any = float) -> NDArray:
    arr = np.array(a, dtype=dtype)
    arr.setflags(write=False)
    return arr


def _uniform(a: NDArray[np.float64] | None) -> float | NDArray[np.float64] | None:
    """A scalar when every entry is the same (the noise the simulation was given)."""
    if a is None:
        return None
    return float(a.reshape(-1)[0]) if np.all(a == a.reshape(-1)[0]) else a


@dataclass(frozen=True, eq=False)
class Recording:
    """Frames of an FBG instrument over time (simulated, or read from a file).

    Attributes
    ----------
    times : (T,) s, strictly increasing
    data : (T, M, 2) curvature (u1, u2) in 1/m, or (T, M, C) Bragg wavelengths in nm,
        per ``level``; NaN marks a missing grating (or core) and a whole-NaN frame a
        dropped one. These are the measurements ``z`` of the estimators.
    level : "curvature" or "wavelength"
    sensor : Sensor or None
        The instrument that recorded it (rod, stations, fiber, noise): set by the
        simulators; None for a file read without one (see :meth:`with_sensor`).
    truth : (T, n) or None
        True θ per frame (simulations, or a file's ``true_<name>`` columns), in the
        units of each parameter.
    load_model : LoadModel or None
        The load model of ``truth`` (simulations; a file only names its truth columns).
    truth_names : tuple of str, (n,)
        Names of the truth entries, e.g. ("p0.s", "p0.fx", "p0.fy"); those of
        ``load_model`` when it is given.
    temperature : (T,) K or None
        The true common temperature change of a simulated wavelength recording.
    dropped : (T,) bool or None
        Frames a simulation dropped (all NaN); None when not known (a file).
    outlier : (T,) bool or None
        Frames a simulation gave a gross error (never a dropped frame); None when not
        known.
    outlier_mask : (T, M, ch) bool or None
        The values (grating, component or core) a simulation gave a gross error, the
        shape of ``data``; None when not known (a file, or an older simulation).
    scenario : str
        Name of the simulated scenario ("" otherwise).
    warnings : tuple of str
        What a file reader tolerated (ignored columns, missing cells), one sentence each.
    """

    times: NDArray[np.float64]
    data: NDArray[np.float64]
    level: str
    sensor: Sensor | None = None
    truth: NDArray[np.float64] | None = None
    load_model: LoadModel | None = None
    truth_names: tuple[str, ...] = ()
    temperature: NDArray[np.float64] | None = None
    dropped: NDArray[np.bool_] | None = None
    outlier: NDArray[np.bool_] | None = None
    scenario: str = ""
    warnings: tuple[str, ...] = field(default_factory=tuple)
    outlier_mask: NDArray[np.bool_] | None = None

    def __post_init__(self) -> None:
        if self.level not in LEVELS:
            raise ValueError(f"level must be 'curvature' or 'wavelength', got {self.level!r}")
        t = _readonly(self.times)
        d = _readonly(self.data)
        T = t.shape[0] if t.ndim == 1 else -1
        if t.ndim != 1 or d.ndim != 3 or d.shape[0] != T or \
                (self.level == "curvature" and d.shape[2] != 2):
            want = "(T, M, 2)" if self.level == "curvature" else "(T, M, C)"
            raise ValueError(f"data must have shape {want} with T = len(times) for a "
                             f"{self.level} recording; got times {t.shape}, data {d.shape}")
        if self.sensor is not None:
            if not isinstance(self.sensor, Sensor):
                raise TypeError(f"sensor must be a fbgfilter.Sensor, got "
                                f"{type(self.sensor).__name__}")
            if self.sensor.level != self.level:
                raise ValueError(f"a {self.level} recording with a {self.sensor.level}-level "
                                 f"sensor")
            if d.shape[1:] != self.sensor.frame_shape:
                raise ValueError(f"data frames are {d.shape[1:]}, the sensor's "
                                 f"{self.sensor.frame_shape}")
        names = tuple(str(n) for n in self.truth_names)
        if self.load_model is not None:
            if not isinstance(self.load_model, LoadModel):
                raise TypeError("load_model must be a fbgfilter.LoadModel")
            if names and names != self.load_model.names:
                raise ValueError(f"truth_names {names} differ from the load model's "
                                 f"{self.load_model.names}")
            names = self.load_model.names
        if self.truth is not None:
            tr = _readonly(self.truth)
            if tr.shape != (T, len(names)):
                raise ValueError(f"truth must have shape ({T}, {len(names)}) for "
                                 f"{names}, got {tr.shape}")
            object.__setattr__(self, "truth", tr)
        elif names and self.load_model is None:
            raise ValueError("truth_names given without truth")
        for name, dtype in (("temperature", float), ("dropped", bool), ("outlier", bool)):
            v = getattr(self, name)
            if v is not None:
                a = _readonly(v, dtype)
                if a.shape != (T,):
                    raise ValueError(f"{name} must have shape ({T},), got {a.shape}")
                object.__setattr__(self, name, a)
        if self.outlier_mask is not None:
            om = _readonly(self.outlier_mask, bool)
            if om.shape != d.shape:
                raise ValueError(f"outlier_mask must have the shape of data {d.shape}, "
                                 f"got {om.shape}")
            object.__setattr__(self, "outlier_mask", om)
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "data", d)
        object.__setattr__(self, "truth_names", names)
        object.__setattr__(self, "scenario", str(self.scenario))
        object.__setattr__(self, "warnings", tuple(self.warnings))

    # ----------------------------------------------------------------- shape
    @property
    def n_frames(self) -> int:
        """Number of frames T."""
        return int(self.times.shape[0])

    @property
    def n_stations(self) -> int:
        """Number of stations (gratings) M."""
        return int(self.data.shape[1])

    @property
    def n_channels(self) -> int:
        """Values per station: 2 (u1, u2) or the number of cores C."""
        return int(self.data.shape[2])

    @property
    def n_cores(self) -> int | None:
        """Number of cores C (wavelength recordings), else None."""
        return self.n_channels if self.level == "wavelength" else None

    @property
    def rate(self) -> float:
        """Mean frame rate, Hz (NaN for a single frame)."""
        if self.n_frames < 2:
            return float("nan")
        return float((self.n_frames - 1) / (self.times[-1] - self.times[0]))

    # ----------------------------------------------------------------- views
    @property
    def measurements(self) -> NDArray[np.float64]:
        """(T, m) frames flattened, the layout of ``MeasurementModel`` z (station-major
        (u1_0, u2_0, u1_1, ...) or (wl_0_0, wl_0_1, ...))."""
        return self.data.reshape(self.n_frames, -1)

    @property
    def curvature(self) -> NDArray[np.float64]:
        """(T, M, 2) curvature in 1/m (curvature recordings only)."""
        if self.level != "curvature":
            raise AttributeError("a wavelength recording has no curvature; its data are "
                                 "Bragg wavelengths (T, M, C) in nm")
        return self.data

    @property
    def wavelengths(self) -> NDArray[np.float64]:
        """(T, M, C) Bragg wavelengths in nm (wavelength recordings only)."""
        if self.level != "wavelength":
            raise AttributeError("a curvature recording has no wavelengths; its data are "
                                 "curvatures (T, M, 2) in 1/m")
        return self.data

    def _need_sensor(self, what: str) -> Sensor:
        if self.sensor is None:
            raise AttributeError(f"this recording has no sensor, hence no {what}; attach "
                                 f"one with recording.with_sensor(sensor)")
        return self.sensor

    @property
    def rod(self):
        """The sensor's rod."""
        return self._need_sensor("rod").rod

    @property
    def stations(self) -> NDArray[np.float64]:
        """The sensor's grating stations (M,), m."""
        return self._need_sensor("stations").stations

    @property
    def fiber(self):
        """The sensor's fiber (None at curvature level)."""
        return self._need_sensor("fiber").fiber

    @property
    def noise(self) -> float | NDArray[np.float64] | None:
        """The sensor's noise in its units — 1/m (curvature) or pm (wavelength) — as a
        float when uniform, else (M, 2) or (M, C); None when unknown."""
        return _uniform(self._need_sensor("noise").noise)

    @property
    def noise_std(self) -> float | NDArray[np.float64] | None:
        """Curvature noise, 1/m (curvature recordings; as :attr:`noise`)."""
        if self.level != "curvature":
            raise AttributeError("a wavelength recording's noise is noise_pm (pm)")
        return self.noise

    @property
    def noise_pm(self) -> float | NDArray[np.float64] | None:
        """Wavelength noise, pm (wavelength recordings; as :attr:`noise`)."""
        if self.level != "wavelength":
            raise AttributeError("a curvature recording's noise is noise_std (1/m)")
        return self.noise

    def with_sensor(self, sensor: Sensor) -> "Recording":
        """The same recording attributed to ``sensor`` (its level and frame shape must
        match the data)."""
        return replace(self, sensor=sensor)
