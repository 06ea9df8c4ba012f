"""Configuration files (TOML): the rod, the fiber, the noise and the estimation settings.

:func:`load_config` / :func:`write_config` / :func:`default_config` give a
:class:`Config`; :meth:`Config.sensor` builds the :class:`~fbgfilter.Sensor` of one
measurement level from it. Key names carry their unit (``length_m``,
``youngs_modulus_pa``, ``bragg_wavelength_nm``) and values outside a plausible range are
refused with a hint at the likely unit mistake. The sections ``[rod]``, ``[fiber]`` and
``[noise]`` are read by :func:`read_rod_section`, :func:`read_fiber_section` and
:func:`read_noise_section`, which a second reader of the same schema (instrument files)
calls as they are. The format: ``docs/file-formats.md``.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, replace
from os import PathLike
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from ..fiber import (DEFAULT_BRAGG_WAVELENGTH_NM, DEFAULT_CORE_RADIUS, DEFAULT_GAUGE_FACTOR,
                     DEFAULT_TEMPERATURE_SENSITIVITY, MulticoreFiber)
from ..loads import LoadModel, parse_load_spec
from ..needle import read_needle_json
from ..rod import DEFAULT_STRAIN_LIMIT, Rod
from ..sensor import Sensor
from ._common import CURVATURE_LIMIT, WAVELENGTH_RANGE_NM, ConfigError, _fmt, read_toml
from .instrument_sections import (PeakMap, calibration_lines, noise_lines, peaks_lines,
                                  read_calibration_tables, read_noise_values,
                                  read_peaks_table)

__all__ = ["AUTO_LOADS", "Config", "check_loads_spec", "ESTIMATION_OPTIONS",
           "check_estimation_option", "default_config", "load_config", "write_config",
           "read_rod_section", "read_fiber_section", "read_noise_section", "DEFAULT_NOISE_STD",
           "DEFAULT_NOISE_PM", "INSTRUMENT_SECTIONS", "InstrumentParts", "instrument_lines",
           "read_instrument_document", "read_instrument_file"]

PathType = str | PathLike

#: the ``loads`` values that let the data choose the load model: "auto" (a changing set
#: of loads, per frame) and "auto-fixed" (one hypothesis for the whole recording)
AUTO_LOADS = ("auto", "auto-fixed")


def check_loads_spec(spec: str) -> str:
    """``spec`` (a load-model spec or one of :data:`AUTO_LOADS`), or ValueError."""
    if isinstance(spec, str) and spec.strip().lower() in AUTO_LOADS:
        return spec.strip().lower()
    parse_load_spec(spec)
    return spec


#: curvature noise of a configuration without [noise] curvature_std_1_m, 1/m
DEFAULT_NOISE_STD = 0.02
#: wavelength noise of a configuration without [noise] wavelength_std_pm, pm
DEFAULT_NOISE_PM = 1.0


@dataclass(frozen=True, eq=False)
class Config:
    """Everything a run needs besides the recording: rod, fiber, noise, estimation.

    Parameters
    ----------
    rod : Rod
    fiber : MulticoreFiber or None
        Its ``stations`` (M,) m are the grating (measurement) stations. None only with an
        ``instrument`` that has no fiber (a calibration, or curvature level).
    noise_std : float
        Curvature noise standard deviation per component, 1/m (curvature level).
    noise_pm : float
        Wavelength noise standard deviation per grating and core, pm (wavelength level).
    loads : str
        Load-model spec, e.g. ``"point:1"``, ``"point:1+dist:1"`` (see
        :func:`fbgfilter.parse_load_spec`), or one of :data:`AUTO_LOADS`: ``"auto"`` (the
        loads present are estimated per frame: a changing set) or ``"auto-fixed"`` (one
        hypothesis chosen from sampled frames for the whole recording).
    method : str
        Estimation method name, passed on to the estimator (which validates it).
    temperature : bool, optional
        Wavelength level: estimate a uniform temperature change dT (K) as a nuisance
        parameter. None (the default, no key in the file): the :class:`~fbgfilter.Sensor`
        default, True with a fiber.
    process : str, optional
        Motion model of the trackers: "auto", "random_walk" or "constant_velocity".
    process_noise : "auto", "rod" or tuple of float, optional
        Process-noise spectral density per θ component (θ²/s for a random walk, θ²/s³
        for constant velocity), or "auto" (tuned) / "rod" (the rod-scale density).
    robust : float or False, optional
        Huber threshold of the factor graphs and the snapshot estimator, in whitened
        units (σ); False: off (Gaussian).
    gate : float or False, optional
        NIS gate probability of the Kalman filters, in (0, 1); False: no gating.
    lag : float, optional
        Smoother lag of "fixed-lag", s (key ``lag_s``).
    tune_frames : int, optional
        Frames the process tuning scores (>= 3).
    instrument : Sensor, optional
        The instrument the file points at (``[instrument] file = ...``) or embeds
        (``[sensor]`` / ``[calibration]`` sections): then ``rod`` and ``fiber`` are its
        own and :meth:`sensor` returns it at its level; ``noise_std`` is the curvature
        noise used at curvature level and ``noise_pm`` is not used.
    axial : "auto", bool, optional
        Point loads' axial forces: "auto" (decided from the recording), true (every point
        load axial) or false (only the spec's "pointz" loads).

    The estimation options are None when the file does not set them: the method's
    default applies (and a command-line option overrides the file).
    """

    rod: Rod
    fiber: MulticoreFiber | None
    noise_std: float = DEFAULT_NOISE_STD
    noise_pm: float = DEFAULT_NOISE_PM
    loads: str = "point:1"
    method: str = "ukf"
    temperature: bool | None = None
    process: str | None = None
    process_noise: str | tuple[float, ...] | None = None
    robust: float | bool | None = None
    gate: float | bool | None = None
    lag: float | None = None
    tune_frames: int | None = None
    instrument: Sensor | None = None
    axial: bool | str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.rod, Rod):
            raise ValueError(f"rod must be a Rod, got {type(self.rod).__name__}")
        if self.instrument is not None:
            if not isinstance(self.instrument, Sensor):
                raise ValueError(f"instrument must be a Sensor, got "
                                 f"{type(self.instrument).__name__}")
            if self.rod is not self.instrument.rod or self.fiber is not self.instrument.fiber:
                raise ValueError("with an instrument, rod and fiber must be the instrument's "
                                 "(Config(rod=s.rod, fiber=s.fiber, instrument=s))")
        elif not isinstance(self.fiber, MulticoreFiber):
            raise ValueError(f"fiber must be a MulticoreFiber, got {type(self.fiber).__name__}")
        st = self.stations
        if st[-1] > self.rod.length:
            raise ValueError(f"fiber stations must lie on the rod [0, {self.rod.length}] m, "
                             f"got up to {st[-1]} m")
        for name in ("noise_std", "noise_pm"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or \
                    not math.isfinite(v) or v <= 0:
                raise ValueError(f"{name} must be a positive finite number, got {v!r}")
            object.__setattr__(self, name, float(v))
        check_loads_spec(self.loads)
        if not isinstance(self.method, str) or not self.method.strip():
            raise ValueError(f"method must be a non-empty string, got {self.method!r}")
        object.__setattr__(self, "method", self.method.strip().lower())
        if self.temperature is not None:
            if not isinstance(self.temperature, (bool, np.bool_)):
                raise ValueError(f"temperature must be True, False or None, got "
                                 f"{self.temperature!r}")
            object.__setattr__(self, "temperature", bool(self.temperature))
        for name in ESTIMATION_OPTIONS:
            value = getattr(self, name)
            if value is not None:
                try:
                    object.__setattr__(self, name, check_estimation_option(name, value))
                except ValueError as err:
                    raise ValueError(f"{name}: {err}") from None

    @property
    def stations(self) -> NDArray[np.float64]:
        """Grating stations (M,), m (the fiber's, or the instrument's)."""
        if self.instrument is not None:
            return self.instrument.stations
        return self.fiber.stations

    @property
    def n_cores(self) -> int | None:
        """Cores per grating C of a wavelength recording (None: curvature only)."""
        if self.fiber is not None:
            return self.fiber.n_cores
        if self.instrument is not None and self.instrument.level == "wavelength":
            return self.instrument.n_channels
        return None

    @property
    def load_model(self) -> LoadModel:
        """The load model of ``loads`` on this rod (a fixed spec; not for
        :data:`AUTO_LOADS`)."""
        if self.loads in AUTO_LOADS:
            raise ValueError(f"loads = {self.loads!r} names no fixed load model: the loads "
                             f"are chosen from the data")
        return LoadModel.from_spec(self.loads, self.rod.length)

    def sensor(self, level: str, *, temperature: bool | None = None) -> Sensor:
        """The :class:`~fbgfilter.Sensor` this configuration describes at one level.

        A configuration describes the instrument at both levels (the fiber, and a noise
        for each level); the recording says which one is measured.

        Parameters
        ----------
        level : {"curvature", "wavelength"}
            "curvature": the rod, the fiber's stations and ``noise_std`` (1/m); the
            fiber's cores are not part of the model. "wavelength": the rod, the fiber
            and ``noise_pm`` (pm).
        temperature : bool, optional
            Wavelength level: estimate dT. None: the configuration's ``temperature``,
            else the Sensor default (True with a fiber). Ignored at curvature level
            (there is no dT to estimate).

        Returns
        -------
        Sensor
            With an ``instrument``: the instrument itself at its own level (``temperature``
            applied to a fiber), or its rod and stations with ``noise_std`` at curvature
            level.
        """
        inst = self.instrument
        if inst is not None and level == inst.level and level in ("curvature", "wavelength"):
            temp = self.temperature if temperature is None else bool(temperature)
            if inst.fiber is not None and temp is not None and temp != inst.temperature:
                return replace(inst, temperature=temp)
            return inst
        if inst is not None and level == "wavelength":
            raise ValueError("the configuration's instrument is at curvature level (no fiber "
                             "nor calibration); it cannot read a wavelength recording")
        if level == "curvature":
            return Sensor(self.rod, self.stations, noise_std=self.noise_std)
        if level == "wavelength":
            temp = self.temperature if temperature is None else bool(temperature)
            return Sensor(self.rod, fiber=self.fiber, noise_pm=self.noise_pm,
                          temperature=temp)
        raise ValueError(f"level must be 'curvature' or 'wavelength', got {level!r}")


def default_config() -> Config:
    """The demo configuration.

    A 0.2 m long, 1 mm diameter Nitinol rod (E = 60 GPa), a 4-core fiber (centre core
    plus cores at 0°, 120°, 240°, r = 37.5 µm, 1550 nm) with 20 gratings at
    ``np.linspace(0.005, 0.195, 20)`` m, curvature noise 0.02 1/m, wavelength noise
    1 pm, one point load, the UKF.
    """
    from ..scenarios import DEFAULT_ROD, DEFAULT_STATIONS  # the one demo instrument

    return Config(rod=DEFAULT_ROD, fiber=MulticoreFiber(np.array(DEFAULT_STATIONS)),
                  noise_std=DEFAULT_NOISE_STD, noise_pm=DEFAULT_NOISE_PM, loads="point:1",
                  method="ukf")


# --- the schema ------------------------------------------------------------------
_REQUIRED_SECTIONS = ("rod", "fiber")
_SECTIONS: dict[str, tuple[str, ...]] = {
    "rod": ("length_m", "diameter_m", "youngs_modulus_pa", "poisson_ratio",
            "inner_diameter_m", "density_kg_m3", "gravity_m_s2", "precurvature_1_m",
            "bending_stiffness_nm2", "torsional_stiffness_nm2", "strain_limit"),
    "fiber": ("stations_m", "core_radius_m", "core_angles_deg", "center_core",
              "angular_offset_deg", "axis_offset_m", "bragg_wavelength_nm", "gauge_factor",
              "temperature_sensitivity_1_k"),
    "noise": ("curvature_std_1_m", "wavelength_std_pm"),
    "estimation": ("loads", "method", "temperature", "process", "process_noise",
                   "robust", "gate", "lag_s", "tune_frames", "axial"),
    # instrument files (docs/file-formats.md), also embedded in a configuration
    "sensor": ("name", "stations_m", "temperature"),
    "calibration": ("station",),
    "calibration.station": ("gain_1_m_nm", "offset_1_m", "reference_nm",
                            "residual_std_1_m", "parameter_cov"),
    "peaks": ("time_column", "time_scale_s", "peak_columns"),
    # a configuration that points at an instrument file
    "instrument": ("file",),
}
#: the sections of an instrument file
INSTRUMENT_SECTIONS = ("rod", "sensor", "fiber", "calibration", "noise", "peaks")
#: the estimation options of a Config (field names; the key of ``lag`` is ``lag_s``)
ESTIMATION_OPTIONS = ("process", "process_noise", "robust", "gate", "lag", "tune_frames",
                      "axial")
_OPTION_KEY = {"lag": "lag_s"}
PROCESS_KINDS = ("auto", "random_walk", "constant_velocity")


def check_estimation_option(name: str, value: Any) -> Any:
    """A checked estimation option (a :class:`Config` field of ``ESTIMATION_OPTIONS``).

    ``process``: one of PROCESS_KINDS; ``process_noise``: "auto", "rod" or a non-empty
    sequence of non-negative finite numbers (a tuple); ``robust``: a positive finite
    threshold or False; ``gate``: a probability in (0, 1) or False; ``lag``: a
    positive finite time, s; ``tune_frames``: an integer >= 3; ``axial``: "auto", True
    or False.

    Raises
    ------
    ValueError
        A one-line message without the file or option name (the caller adds it).
    """
    def number(v: Any) -> float | None:
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
            return None
        return float(v) if math.isfinite(float(v)) else None

    if name == "process":
        if not isinstance(value, str) or value.strip().lower() not in PROCESS_KINDS:
            raise ValueError(f"must be one of {', '.join(PROCESS_KINDS)}, got "
                             f"{_describe(value)}")
        return value.strip().lower()
    if name == "process_noise":
        if isinstance(value, str):
            if value.strip().lower() not in ("auto", "rod"):
                raise ValueError(f"must be \"auto\", \"rod\" or a list of densities "
                                 f"(one per θ component), got {_describe(value)}")
            return value.strip().lower()
        if not isinstance(value, (list, tuple, np.ndarray)) or len(value) == 0:
            raise ValueError(f"must be \"auto\", \"rod\" or a list of densities (one per "
                             f"θ component), got {_describe(value)}")
        q = [number(v) for v in value]
        if any(v is None or v < 0 for v in q):
            raise ValueError(f"densities must be non-negative finite numbers (θ²/s for a "
                             f"random walk, θ²/s³ for constant velocity), got {list(value)}")
        return tuple(q)
    if name in ("robust", "gate"):
        if value is False:
            return False
        v = number(value)
        if name == "robust" and (v is None or v <= 0):
            raise ValueError(f"must be a positive Huber threshold in σ (e.g. 1.345) or "
                             f"false (off), got {_describe(value)}")
        if name == "gate" and (v is None or not 0 < v < 1):
            raise ValueError(f"must be a gate probability in (0, 1) (e.g. 0.999) or false "
                             f"(no gating), got {_describe(value)}")
        return v
    if name == "lag":
        v = number(value)
        if v is None or v <= 0:
            raise ValueError(f"must be a positive time in s, got {_describe(value)}")
        return v
    if name == "tune_frames":
        v = number(value)
        if v is None or v != int(v) or v < 3:
            raise ValueError(f"must be an integer >= 3, got {_describe(value)}")
        return int(v)
    if name == "axial":
        if isinstance(value, (bool, np.bool_)):
            return bool(value)
        if isinstance(value, str) and value.strip().lower() == "auto":
            return "auto"
        raise ValueError(f"must be \"auto\", true or false, got {_describe(value)}")
    raise ValueError(f"unknown estimation option {name!r}")
_STATION_TABLE_KEYS = ("n_gratings", "first_m", "last_m")

# plausible ranges (lo, hi) and the unit mistakes to suggest: (factor to SI, unit name)
_LENGTH_HINTS = ((1e-3, "mm"), (1e-2, "cm"))
_SMALL_LENGTH_HINTS = ((1e-3, "mm"), (1e-6, "µm"))
_PLAUSIBLE: dict[str, tuple[float, float, tuple[tuple[float, str], ...]]] = {
    "length_m": (1e-3, 10.0, _LENGTH_HINTS),
    "diameter_m": (1e-5, 0.05, _SMALL_LENGTH_HINTS),
    "inner_diameter_m": (0.0, 0.05, _SMALL_LENGTH_HINTS),
    "youngs_modulus_pa": (1e4, 1e12, ((1e9, "GPa"), (1e6, "MPa"))),
    "density_kg_m3": (100.0, 3e4, ((1e3, "g/cm³"),)),
    "gravity_m_s2": (0.0, 100.0, ((1e-3, "mm/s²"),)),
    "precurvature_1_m": (0.0, CURVATURE_LIMIT, ()),
    "bending_stiffness_nm2": (1e-15, 1e6, ()),
    "torsional_stiffness_nm2": (1e-15, 1e6, ()),
    "strain_limit": (1e-4, 0.2, ((1e-2, "%"),)),
    "core_radius_m": (0.0, 1e-3, ((1e-6, "µm"), (1e-3, "mm"))),
    "axis_offset_m": (0.0, 0.05, _SMALL_LENGTH_HINTS),
    "bragg_wavelength_nm": (WAVELENGTH_RANGE_NM[0], WAVELENGTH_RANGE_NM[1],
                            ((1e-3, "pm"), (1e3, "µm"))),
    "gauge_factor": (1e-3, 2.0, ()),
    "temperature_sensitivity_1_k": (0.0, 1e-4,
                                    ((1e-3 / DEFAULT_BRAGG_WAVELENGTH_NM, "pm/K at 1550 nm"),)),
    "curvature_std_1_m": (1e-9, 100.0, ()),
    "wavelength_std_pm": (1e-2, 1e3, ((1e3, "nm"),)),
}
#: keys whose value 0 means "none" (no weight, no offset, ...) and is not range-checked
_ZERO_MEANS_ABSENT = frozenset(("density_kg_m3", "gravity_m_s2", "axis_offset_m",
                                "precurvature_1_m", "core_radius_m", "inner_diameter_m",
                                "temperature_sensitivity_1_k"))
_UNIT_OF = {"length_m": "m", "diameter_m": "m", "inner_diameter_m": "m",
            "youngs_modulus_pa": "Pa", "density_kg_m3": "kg/m³", "gravity_m_s2": "m/s²",
            "precurvature_1_m": "1/m", "bending_stiffness_nm2": "N·m²",
            "torsional_stiffness_nm2": "N·m²", "core_radius_m": "m", "axis_offset_m": "m",
            "bragg_wavelength_nm": "nm", "gauge_factor": "", "poisson_ratio": "",
            "temperature_sensitivity_1_k": "1/K", "strain_limit": "", "curvature_std_1_m": "1/m",
            "wavelength_std_pm": "pm", "stations_m": "m", "core_angles_deg": "°",
            "angular_offset_deg": "°", "first_m": "m", "last_m": "m", "n_gratings": ""}


class _Section:
    """Validated access to one TOML table; errors name file, section and key."""

    def __init__(self, path: str, name: str, table: Any):
        self.path = path
        self.name = name
        if not isinstance(table, dict):
            raise self.error(None, f"must be a table ([{name}]), got {_describe(table)}")
        self.table = table
        allowed = _SECTIONS[name]
        for key in table:
            if key not in allowed:
                close = difflib.get_close_matches(key, allowed, n=1)
                hint = f"; did you mean '{close[0]}'?" if close else ""
                raise self.error(key, f"unknown key{hint} (known keys: {', '.join(allowed)})")

    def error(self, key: str | None, message: str) -> ConfigError:
        where = f"[{self.name}]" + (f" {key}" if key else "")
        return ConfigError(f"{self.path}: {where}: {message}")

    def has(self, key: str) -> bool:
        return key in self.table

    def require(self, key: str, what: str = "") -> Any:
        if key not in self.table:
            raise self.error(key, f"missing required key{what}")
        return self.table[key]

    def number(self, key: str, default: float | None = None, *, positive: bool = False,
               nonnegative: bool = False) -> float:
        """A real number (int or float in TOML), checked for its plausible range;
        required when ``default`` is None."""
        value = self.table.get(key, default) if default is not None else self.require(key)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(key, f"must be a number{_unit_text(key)}, got {_describe(value)}")
        v = float(value)
        if not math.isfinite(v):
            raise self.error(key, f"must be finite, got {v}")
        if positive and v <= 0:
            raise self.error(key, f"must be positive, got {_fmt(v)}")
        if nonnegative and v < 0:
            raise self.error(key, f"must be non-negative, got {_fmt(v)}")
        self.plausible(key, np.array([v]))
        return v

    def numbers(self, key: str, default: float | Sequence[float] | None = None, *,
                length: int | None = None, scalar_ok: bool = False) -> NDArray[np.float64]:
        """A list of numbers (optionally of a fixed length, or a scalar)."""
        value = self.table[key] if key in self.table else default
        if value is None:
            value = self.require(key)
        if isinstance(value, tuple):  # a default
            value = list(value)
        if scalar_ok and isinstance(value, (int, float)) and not isinstance(value, bool):
            value = [value]
            scalar = True
        else:
            scalar = False
        if not isinstance(value, list) or not value:
            kind = "a number or a list of numbers" if scalar_ok else "a list of numbers"
            raise self.error(key, f"must be {kind}{_unit_text(key)}, got {_describe(value)}")
        for i, x in enumerate(value):
            if isinstance(x, bool) or not isinstance(x, (int, float)):
                raise self.error(key, f"entry {i} must be a number{_unit_text(key)}, "
                                      f"got {_describe(x)}")
        a = np.asarray(value, dtype=float)
        if length is not None and a.shape != (length,):
            raise self.error(key, f"must be a list of {length} numbers, got {a.size}")
        if not np.all(np.isfinite(a)):
            raise self.error(key, "must be finite (no inf or nan)")
        self.plausible(key, a)
        return a[0:1].reshape(()) if scalar else a

    def plausible(self, key: str, a: NDArray[np.float64], *, norm: bool = False) -> None:
        """Refuse values outside the plausible range of ``key`` (entries, or the vector
        norm with ``norm``), suggesting the unit mistake that would explain them."""
        if key not in _PLAUSIBLE:
            return
        lo, hi, hints = _PLAUSIBLE[key]
        mags = np.array([np.linalg.norm(a)]) if norm else np.abs(a)
        check = mags[mags != 0] if key in _ZERO_MEANS_ABSENT else mags
        bad = (check < lo) | (check > hi)
        if not np.any(bad):
            return
        unit = _UNIT_OF.get(key, "")
        worst = float(check[bad][0])
        if norm:
            shown = f"|value| = {_fmt(worst)}"
        elif a.size == 1:
            shown = _fmt(worst)
        else:
            shown = f"an entry of {_fmt(worst)}"
        suggestions = [f"{u} ({_fmt(worst)} {u} = {_fmt(worst * f)} {unit})"
                       for f, u in hints if np.all((check * f >= lo) & (check * f <= hi))]
        hint = f"; was it given in {' or '.join(suggestions)}?" if suggestions else ""
        tail = f" Values must be in {unit}." if unit else ""
        raise self.error(key, f"{shown} {unit} is implausible (expected {_fmt(lo)} to "
                              f"{_fmt(hi)} {unit}){hint}{tail}".replace("  ", " "))


def _unit_text(key: str) -> str:
    unit = _UNIT_OF.get(key, "")
    return f" (in {unit})" if unit else ""


def _describe(value: Any) -> str:
    if isinstance(value, str):
        return f"the string {value!r}"
    if isinstance(value, bool):
        return f"the boolean {str(value).lower()}"
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    return f"{type(value).__name__} {value!r}"


def load_config(path: PathType) -> Config:
    """Read and validate a TOML configuration file.

    Parameters
    ----------
    path : str or path-like
        A ``.toml`` file with sections ``[rod]``, ``[fiber]`` and optionally ``[noise]``
        and ``[estimation]``; keys and units in ``docs/file-formats.md``.

    Returns
    -------
    Config

    Raises
    ------
    ConfigError
        Invalid TOML, an unknown section or key, a missing key, a wrong type or an
        implausible value (e.g. a length in mm given as m). The one-line message names
        the file, the section and the key.
    OSError
        The file cannot be read.
    """
    p = str(path)
    doc = read_toml(p)
    return _config_from_dict(doc, p)


def _config_from_dict(doc: dict, p: str) -> Config:
    for key, value in doc.items():
        if key not in _SECTIONS:
            if not isinstance(value, dict):
                raise ConfigError(f"{p}: top-level key '{key}' outside any section; keys "
                                  f"belong in a section ({', '.join(f'[{s}]' for s in _SECTIONS)})")
            close = difflib.get_close_matches(key, list(_SECTIONS), n=1)
            hint = f"; did you mean [{close[0]}]?" if close else ""
            raise ConfigError(f"{p}: unknown section [{key}]{hint} (known sections: "
                              f"{', '.join(_SECTIONS)})")
    if "calibration.station" in doc:
        raise ConfigError(f"{p}: unknown section [calibration.station]; calibration tables "
                          f"are written [[calibration.station]]")
    instrument = _config_instrument(doc, p)
    if instrument is not None:
        sensor = instrument.sensor
        rod, fiber = sensor.rod, sensor.fiber
        noise_std = DEFAULT_NOISE_STD
        curv = sensor.noise_std if sensor.level == "curvature" else instrument.curvature_std
        if isinstance(curv, np.ndarray):
            if not np.all(curv == curv.reshape(-1)[0]):
                raise ConfigError(f"{p}: [noise] curvature_std_1_m: a configuration's "
                                  f"curvature noise is one number; give one value")
            noise_std = float(curv.reshape(-1)[0])
        noise_pm = DEFAULT_NOISE_PM
    else:
        for name in _REQUIRED_SECTIONS:
            if name not in doc:
                raise ConfigError(f"{p}: missing required section [{name}]")
        rod = read_rod_section(doc["rod"], p)
        fiber = read_fiber_section(doc["fiber"], rod, p)
        noise_std, noise_pm = read_noise_section(doc.get("noise", {}), p)
    est = _Section(p, "estimation", doc.get("estimation", {}))
    loads = est.table.get("loads", "point:1")
    if not isinstance(loads, str):
        raise est.error("loads", f"must be a string such as \"point:1\", got {_describe(loads)}")
    try:
        check_loads_spec(loads)
    except ValueError as err:
        raise est.error("loads", str(err)) from None
    method = est.table.get("method", "ukf")
    if not isinstance(method, str) or not method.strip():
        raise est.error("method", f"must be a non-empty string such as \"ukf\", got "
                                  f"{_describe(method)}")
    temperature = est.table.get("temperature")
    if temperature is not None and not isinstance(temperature, bool):
        raise est.error("temperature", f"must be true or false, got {_describe(temperature)}")
    options = {}
    for name in ESTIMATION_OPTIONS:
        key = _OPTION_KEY.get(name, name)
        if key in est.table:
            try:
                options[name] = check_estimation_option(name, est.table[key])
            except ValueError as err:
                raise est.error(key, str(err)) from None
    return Config(rod=rod, fiber=fiber, noise_std=noise_std, noise_pm=noise_pm,
                  loads=check_loads_spec(loads.strip()), method=method, temperature=temperature, **options,
                  instrument=None if instrument is None else instrument.sensor)


# --- instrument files -------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class InstrumentParts:
    """What an instrument file holds: the Sensor at its own level, the interrogator's
    peak map (None without ``[peaks]``), its name, and the curvature noise of a
    wavelength-level instrument (None, "auto" or (M, 2) in 1/m)."""

    sensor: Sensor
    peak_map: PeakMap | None = None
    name: str = ""
    curvature_std: Any = None


def _config_instrument(doc: dict, p: str) -> InstrumentParts | None:
    """The instrument a configuration points at (``[instrument] file``) or embeds
    (``[sensor]``, ``[calibration]`` or ``[peaks]``); None for a plain configuration."""
    if "instrument" in doc:
        sec = _Section(p, "instrument", doc["instrument"])
        file = sec.require("file", " (the instrument file, .toml or .json, relative to "
                                   "this configuration)")
        if not isinstance(file, str) or not file.strip():
            raise sec.error("file", f"must be a file name, got {_describe(file)}")
        both = [f"[{s}]" for s in INSTRUMENT_SECTIONS if s in doc and s != "noise"]
        if both:
            raise sec.error("file", f"the configuration contradicts itself: it points at an "
                                    f"instrument file and also has {', '.join(both)}; "
                                    f"describe the instrument in one place")
        path = Path(p).parent / file.strip()
        parts = read_instrument_file(path)
        if "noise" in doc:
            if parts.sensor.noise_known or parts.sensor.noise_auto:
                raise ConfigError(f"{p}: [noise]: the instrument {path} has its own noise; "
                                  f"remove [noise] from the configuration (or the noise "
                                  f"from the instrument file)")
            nsec = _Section(p, "noise", doc["noise"])
            s = parts.sensor
            ch = s.n_channels if s.level == "wavelength" else None
            wl = read_noise_values(nsec, "wavelength_std_pm", s.n_stations, ch)
            curv = read_noise_values(nsec, "curvature_std_1_m", s.n_stations, 2)
            noise = wl if s.level == "wavelength" else curv
            parts = InstrumentParts(s.with_noise(noise), parts.peak_map, parts.name,
                                    curv if s.level == "wavelength" else None)
        return parts
    if any(k in doc for k in ("sensor", "calibration", "peaks")):
        return read_instrument_document({k: v for k, v in doc.items() if k != "estimation"},
                                        p)
    return None


def read_instrument_file(path: PathType) -> InstrumentParts:
    """An instrument file: TOML (this package's format) or ``.json`` (the needle files of
    python-needle-shape-sensing, :func:`fbgfilter.needle.read_needle_json`, noise unknown).
    A configuration file gives the instrument it describes, embeds or points at.

    Raises
    ------
    ConfigError
        As :func:`read_instrument_document`; a needle file's NeedleFileError as it is.
    OSError
        The file cannot be read.
    """
    p = str(path)
    if Path(p).suffix.lower() == ".json":
        sensor = read_needle_json(p)
        return InstrumentParts(sensor)
    doc = read_toml(p)
    if "instrument" in doc or "estimation" in doc:
        # a configuration: the instrument it points at or embeds ([estimation] is not
        # part of the instrument)
        parts = _config_instrument(doc, p)
        if parts is None:
            doc = {k: v for k, v in doc.items() if k != "estimation"}
        else:
            return parts
    return read_instrument_document(doc, p)


class _StationSection(_Section):
    """One ``[[calibration.station]]`` table; messages name its index."""

    def __init__(self, path: str, index: int, table: Any):
        super().__init__(path, "calibration.station", table)
        self.name = f"calibration.station {index} (from the base)"


def read_instrument_document(doc: Mapping[str, Any], p: str) -> InstrumentParts:
    """The instrument of a parsed instrument file (sections ``INSTRUMENT_SECTIONS``).

    Stations come from ``[sensor] stations_m`` (or ``[fiber] stations_m``, as in a
    configuration; both must then agree); the wavelengths map to curvature through
    ``[fiber]`` *or* ``[calibration]``; ``[noise]`` is per level (absent: unknown);
    ``[peaks]`` maps a peak log's columns to (grating, core).

    Raises
    ------
    ConfigError
        An unknown, missing, mistyped or implausible key, or a file that contradicts
        itself (stations beyond the rod, stations given twice and different, both
        [fiber] and [calibration], calibration tables or matrices that do not match the
        stations or cores, a peak map or noise of another shape, a temperature state
        without a fiber).
    """
    for key, value in doc.items():
        if key not in INSTRUMENT_SECTIONS:
            close = difflib.get_close_matches(key, list(INSTRUMENT_SECTIONS), n=1)
            hint = f"; did you mean [{close[0]}]?" if close else ""
            raise ConfigError(f"{p}: unknown section [{key}] of an instrument file{hint} "
                              f"(known sections: {', '.join(INSTRUMENT_SECTIONS)})")
    if "rod" not in doc:
        raise ConfigError(f"{p}: missing required section [rod]")
    rod = read_rod_section(doc["rod"], p)
    sen = _Section(p, "sensor", doc.get("sensor", {}))
    fiber_table = doc.get("fiber")
    if fiber_table is not None and not isinstance(fiber_table, dict):
        raise ConfigError(f"{p}: [fiber]: must be a table, got {_describe(fiber_table)}")
    if fiber_table is not None and "calibration" in doc:
        raise ConfigError(f"{p}: the file contradicts itself: it has both [fiber] and "
                          f"[calibration]; the wavelengths map to curvature through the "
                          f"fiber model or through the calibration matrices, not both: "
                          f"remove one")
    fiber_stations = None
    if fiber_table is not None and "stations_m" in fiber_table:
        fiber_stations = _read_stations(_Section(p, "fiber", fiber_table), rod.length)
    if sen.has("stations_m"):
        stations = _read_stations(sen, rod.length)
        if fiber_stations is not None and (
                fiber_stations.shape != stations.shape
                or not np.allclose(fiber_stations, stations, rtol=0, atol=1e-12)):
            raise sen.error("stations_m", f"the file contradicts itself: [sensor] "
                                          f"stations_m {stations.tolist()} differs from "
                                          f"[fiber] stations_m {fiber_stations.tolist()}; "
                                          f"give the stations once, in [sensor]")
    elif fiber_stations is not None:
        stations = fiber_stations
    else:
        raise sen.error("stations_m", "missing required key (the grating arc lengths from "
                                      "the base, m: a list or {n_gratings, first_m, last_m})")
    fiber = None
    if fiber_table is not None:
        table = dict(fiber_table)
        table["stations_m"] = stations.tolist()
        fiber = read_fiber_section(table, rod, p)
    calibration = None
    if "calibration" in doc:
        calibration = read_calibration_tables(
            _Section(p, "calibration", doc["calibration"]), stations,
            lambda j, t: _StationSection(p, j, t))
    level = "curvature" if fiber is None and calibration is None else "wavelength"
    n_ch = (fiber.n_cores if fiber is not None else
            calibration.n_cores if calibration is not None else None)
    M = stations.size
    nsec = _Section(p, "noise", doc.get("noise", {}))
    wl_noise = read_noise_values(nsec, "wavelength_std_pm", M, n_ch)
    curv_noise = read_noise_values(nsec, "curvature_std_1_m", M, 2)
    temperature = sen.table.get("temperature")
    if temperature is not None:
        if not isinstance(temperature, bool):
            raise sen.error("temperature", f"must be true or false, got "
                                           f"{_describe(temperature)}")
        if temperature and fiber is None:
            raise sen.error("temperature", "the file contradicts itself: a temperature "
                                           "state (dT) needs a [fiber]; with a calibration "
                                           "or at curvature level it does not apply")
    name = sen.table.get("name", "")
    if not isinstance(name, str):
        raise sen.error("name", f"must be a string, got {_describe(name)}")
    peak_map = None
    if "peaks" in doc:
        psec = _Section(p, "peaks", doc["peaks"])
        peak_map = read_peaks_table(psec)
        if n_ch is None:
            raise psec.error(None, "the file contradicts itself: a peak map for an "
                                   "instrument without [fiber] or [calibration] (a peak log "
                                   "holds wavelengths)")
        if (peak_map.n_stations, peak_map.n_cores) != (M, n_ch):
            raise psec.error("peak_columns", f"the file contradicts itself: "
                                             f"{peak_map.n_stations} rows × "
                                             f"{peak_map.n_cores} columns where the "
                                             f"instrument has {M} stations × {n_ch} cores")
    try:
        if level == "wavelength":
            sensor = Sensor(rod, stations, fiber=fiber, calibration=calibration,
                            noise_pm=wl_noise, temperature=temperature)
        else:
            sensor = Sensor(rod, stations, noise_std=curv_noise)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"{p}: {err}") from None
    return InstrumentParts(sensor, peak_map, name,
                           curv_noise if level == "wavelength" else None)


def read_rod_section(table: Mapping[str, Any], source: str) -> Rod:
    """The :class:`~fbgfilter.Rod` of a ``[rod]`` table (keys of docs/file-formats.md).

    Parameters
    ----------
    table : mapping
        The parsed TOML table.
    source : str
        The file name, for the messages.

    Raises
    ------
    ConfigError
        An unknown, missing, mistyped or implausible key (one line naming source,
        section and key).
    """
    return _read_rod(_Section(source, "rod", table))


def read_fiber_section(table: Mapping[str, Any], rod: Rod, source: str) -> MulticoreFiber:
    """The :class:`~fbgfilter.MulticoreFiber` of a ``[fiber]`` table, its stations on
    ``rod``; errors as :func:`read_rod_section`."""
    return _read_fiber(_Section(source, "fiber", table), rod)


def read_noise_section(table: Mapping[str, Any], source: str) -> tuple[float, float]:
    """(curvature noise 1/m, wavelength noise pm) of a ``[noise]`` table, each with its
    default (``DEFAULT_NOISE_STD``, ``DEFAULT_NOISE_PM``) when absent; errors as
    :func:`read_rod_section`."""
    noise = _Section(source, "noise", table)
    return (noise.number("curvature_std_1_m", DEFAULT_NOISE_STD, positive=True),
            noise.number("wavelength_std_pm", DEFAULT_NOISE_PM, positive=True))


def _read_rod(sec: _Section) -> Rod:
    length = sec.number("length_m", positive=True)
    diameter = sec.number("diameter_m", positive=True)
    if diameter >= length:
        raise sec.error("diameter_m", f"{_fmt(diameter)} m is not smaller than length_m "
                                      f"({_fmt(length)} m); check the units (both in m)")
    nu = sec.number("poisson_ratio", 0.33)
    if not -1.0 < nu < 0.5:
        raise sec.error("poisson_ratio", f"must lie in (-1, 0.5), got {_fmt(nu)}")
    inner = sec.number("inner_diameter_m", 0.0, nonnegative=True)
    if inner >= diameter:
        raise sec.error("inner_diameter_m", f"{_fmt(inner)} m must be smaller than "
                                            f"diameter_m ({_fmt(diameter)} m)")
    ei = sec.number("bending_stiffness_nm2", positive=True) \
        if sec.has("bending_stiffness_nm2") else None
    gj = sec.number("torsional_stiffness_nm2", positive=True) \
        if sec.has("torsional_stiffness_nm2") else None
    if ei is None and not sec.has("youngs_modulus_pa"):
        sec.require("youngs_modulus_pa", " (or give bending_stiffness_nm2)")
    if sec.has("youngs_modulus_pa"):
        youngs = sec.number("youngs_modulus_pa", positive=True)
    else:
        # E consistent with the given EI; it only matters for GJ when GJ is not given
        second_moment = np.pi / 64.0 * (diameter ** 4 - inner ** 4)
        youngs = ei / second_moment
    density = sec.number("density_kg_m3", 0.0, nonnegative=True)
    gravity = sec.numbers("gravity_m_s2", (0.0, 0.0, 0.0), length=3)
    sec.plausible("gravity_m_s2", gravity, norm=True)
    precurvature = sec.numbers("precurvature_1_m", (0.0, 0.0, 0.0), length=3)
    strain_limit = sec.number("strain_limit", DEFAULT_STRAIN_LIMIT, positive=True)
    try:
        return Rod(length=length, diameter=diameter, youngs_modulus=youngs, poisson_ratio=nu,
                   inner_diameter=inner, precurvature=tuple(precurvature), density=density,
                   gravity=tuple(gravity), bending_stiffness=ei, torsional_stiffness=gj,
                   strain_limit=strain_limit)
    except ValueError as err:  # pragma: no cover - the checks above come first
        raise sec.error(None, str(err)) from None


def _read_stations(sec: _Section, length: float) -> NDArray[np.float64]:
    value = sec.require("stations_m", " (a list of grating arc lengths in m, or "
                                      "{n_gratings, first_m, last_m})")
    key = "stations_m"
    if isinstance(value, dict):
        for k in value:
            if k not in _STATION_TABLE_KEYS:
                close = difflib.get_close_matches(k, _STATION_TABLE_KEYS, n=1)
                hint = f"; did you mean '{close[0]}'?" if close else ""
                raise sec.error(key, f"unknown key '{k}'{hint} (a station table has "
                                     f"{', '.join(_STATION_TABLE_KEYS)})")
        for k in _STATION_TABLE_KEYS:
            if k not in value:
                raise sec.error(key, f"missing key '{k}' (a station table needs "
                                     f"{', '.join(_STATION_TABLE_KEYS)})")
        n = value["n_gratings"]
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise sec.error(key, f"n_gratings must be a positive integer, got {_describe(n)}")
        ends = []
        for k in ("first_m", "last_m"):
            v = value[k]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise sec.error(key, f"{k} must be a finite number (in m), got {_describe(v)}")
            ends.append(float(v))
        if n > 1 and not ends[1] > ends[0]:
            raise sec.error(key, f"last_m ({_fmt(ends[1])}) must be greater than first_m "
                                 f"({_fmt(ends[0])})")
        if n == 1 and ends[1] != ends[0]:
            raise sec.error(key, "with n_gratings = 1, first_m and last_m must be equal")
        stations = np.linspace(ends[0], ends[1], n)
    else:
        stations = sec.numbers(key)
        if np.any(np.diff(stations) <= 0):
            i = int(np.flatnonzero(np.diff(stations) <= 0)[0])
            raise sec.error(key, f"must be strictly increasing (from the base), but entry "
                                 f"{i + 1} ({_fmt(stations[i + 1])}) follows {_fmt(stations[i])}")
    if stations[0] < 0 or stations[-1] > length:
        mm = stations * 1e-3
        hint = (f"; was it given in mm ({_fmt(stations[-1])} mm = {_fmt(mm[-1])} m)?"
                if stations[0] >= 0 and mm[-1] <= length and stations[-1] > 10 * length
                else "")
        raise sec.error(key, f"stations must lie on the rod, within [0, {_fmt(length)}] m "
                             f"(length_m), got [{_fmt(stations[0])}, {_fmt(stations[-1])}]"
                             f"{hint}")
    return stations


def _read_fiber(sec: _Section, rod: Rod) -> MulticoreFiber:
    stations = _read_stations(sec, rod.length)
    angles_deg = sec.numbers("core_angles_deg", (0.0, 120.0, 240.0))
    if angles_deg.size >= 2 and 0 < np.max(np.abs(angles_deg)) <= 2 * np.pi + 1e-9:
        raise sec.error("core_angles_deg", f"{angles_deg.tolist()} look like radians; give the "
                                           f"angles in degrees (e.g. [0, 120, 240])")
    radius = sec.numbers("core_radius_m", DEFAULT_CORE_RADIUS, scalar_ok=True)
    if radius.ndim == 1 and radius.shape != angles_deg.shape:
        raise sec.error("core_radius_m", f"must be one number or a list like core_angles_deg "
                                         f"({angles_deg.size} entries), got {radius.size}")
    if np.any(radius < 0):
        raise sec.error("core_radius_m", "must be non-negative")
    center = sec.table.get("center_core", True)
    if not isinstance(center, bool):
        raise sec.error("center_core", f"must be true or false, got {_describe(center)}")
    offset_deg = sec.number("angular_offset_deg", 0.0)
    axis = sec.numbers("axis_offset_m", (0.0, 0.0), length=2)
    sec.plausible("axis_offset_m", axis, norm=True)
    n_cores = angles_deg.size + int(center)
    lam = _read_bragg(sec, stations.size, n_cores)
    gauge = sec.number("gauge_factor", DEFAULT_GAUGE_FACTOR, positive=True)
    k_t = sec.number("temperature_sensitivity_1_k", DEFAULT_TEMPERATURE_SENSITIVITY)
    try:
        return MulticoreFiber(stations=stations, core_angles=np.radians(angles_deg),
                              core_radii=radius, center_core=center,
                              angular_offset=float(np.radians(offset_deg)), axis_offset=axis,
                              bragg_wavelength=lam, gauge_factor=gauge,
                              temperature_sensitivity=k_t)
    except ValueError as err:
        raise sec.error(None, str(err)) from None


def _read_bragg(sec: _Section, m: int, c: int) -> Any:
    key = "bragg_wavelength_nm"
    value = sec.table.get(key, DEFAULT_BRAGG_WAVELENGTH_NM)
    if isinstance(value, list) and value and all(isinstance(r, list) for r in value):
        try:
            a = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise sec.error(key, f"must be a number, a list of {c} numbers (per core) or "
                                 f"{m} lists of {c} (per grating and core)") from None
        if a.shape != (m, c):
            raise sec.error(key, f"a per-grating table must have {m} rows of {c} numbers, "
                                 f"got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise sec.error(key, "must be finite")
        sec.plausible(key, a.reshape(-1))
        return a
    a = sec.numbers(key, DEFAULT_BRAGG_WAVELENGTH_NM, scalar_ok=True)
    if a.ndim == 1 and a.shape != (c,):
        raise sec.error(key, f"a per-core list must have {c} entries (one per core, centre "
                             f"core first), got {a.size}")
    return a


# --- writing ---------------------------------------------------------------------
def _toml_value(x: Any) -> str:
    if isinstance(x, (bool, np.bool_)):
        return "true" if x else "false"
    if isinstance(x, str):
        return '"' + x.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(x, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(v) for v in x) + "]"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    v = float(x)
    if not math.isfinite(v):
        raise ValueError(f"cannot write the non-finite value {v} to a configuration")
    return repr(v)


def _degrees(rad: float) -> float:
    """The shortest decimal degree value that converts back to exactly ``rad``."""
    deg = float(np.degrees(rad))
    for digits in range(1, 18):
        candidate = float(f"{deg:.{digits}g}")
        if float(np.radians(candidate)) == rad:
            return candidate
    return deg


def _same(a: NDArray[np.float64]) -> bool:
    return bool(np.all(a == a.reshape(-1)[0]))


def _rod_lines(rod: Rod) -> list[str]:
    lines = ["[rod]"]
    put = _putter(lines)
    put("length_m", rod.length)
    put("diameter_m", rod.diameter)
    put("youngs_modulus_pa", rod.youngs_modulus)
    put("poisson_ratio", rod.poisson_ratio)
    put("inner_diameter_m", rod.inner_diameter)
    put("density_kg_m3", rod.density)
    put("gravity_m_s2", list(rod.gravity), "world frame")
    put("precurvature_1_m", list(rod.precurvature), "body frame (u1, u2, u3)")
    if rod.bending_stiffness is not None:
        put("bending_stiffness_nm2", rod.bending_stiffness, "overrides E·I")
    if rod.torsional_stiffness is not None:
        put("torsional_stiffness_nm2", rod.torsional_stiffness, "overrides G·J")
    if rod.strain_limit != DEFAULT_STRAIN_LIMIT:
        put("strain_limit", rod.strain_limit, "surface strain of the elastic range")
    return lines


def _putter(lines: list[str]):
    def put(key: str, value: Any, comment: str = "") -> None:
        lines.append(f"{key} = {_toml_value(value)}" + (f"  # {comment}" if comment else ""))
    return put


def _stations_line(key: str, st: NDArray[np.float64]) -> str:
    if st.size > 1 and np.array_equal(st, np.linspace(st[0], st[-1], st.size)):
        return (f"{key} = {{ n_gratings = {st.size}, first_m = {_toml_value(st[0])}, "
                f"last_m = {_toml_value(st[-1])} }}")
    return f"{key} = {_toml_value(st)}"


def _fiber_lines(fib: MulticoreFiber, stations: bool = True) -> list[str]:
    lines = ["[fiber]"]
    put = _putter(lines)
    if stations:
        lines.append(_stations_line("stations_m", fib.stations))
    radii = fib.core_radii
    put("core_radius_m", float(radii[0]) if radii.size and _same(radii) else radii)
    put("core_angles_deg", [_degrees(a) for a in fib.core_angles])
    put("center_core", fib.center_core)
    put("angular_offset_deg", _degrees(fib.angular_offset))
    put("axis_offset_m", fib.axis_offset)
    lam = fib.bragg_wavelength
    if _same(lam):
        put("bragg_wavelength_nm", float(lam[0, 0]))
    elif np.all(lam == lam[0]):
        put("bragg_wavelength_nm", lam[0], "per core, centre core first")
    else:
        lines.append("bragg_wavelength_nm = [  # per grating (rows) and core (columns)")
        lines += [f"    {_toml_value(row)}," for row in lam]
        lines.append("]")
    put("gauge_factor", fib.gauge_factor)
    put("temperature_sensitivity_1_k", fib.temperature_sensitivity)
    return lines


def instrument_lines(sensor: Sensor, *, peak_map: PeakMap | None = None, name: str = "",
                     curvature_std: Any = None) -> list[str]:
    """The sections of an instrument file for ``sensor`` (``[rod]``, ``[sensor]``,
    ``[fiber]`` or ``[calibration]``, ``[noise]``, ``[peaks]``), as TOML lines that
    :func:`read_instrument_document` reads back to the same sensor.

    Raises
    ------
    ValueError
        A peak map of another shape than the sensor's frames.
    """
    if not isinstance(sensor, Sensor):
        raise TypeError(f"sensor must be a fbgfilter.Sensor, got {type(sensor).__name__}")
    if peak_map is not None:
        peak_map.check_sensor(sensor)
    lines = _rod_lines(sensor.rod) + ["", "[sensor]"]
    if name:
        lines.append(f"name = {_toml_value(str(name))}")
    lines.append(_stations_line("stations_m", sensor.stations)
                 + "  # grating arc lengths from the base, m")
    if sensor.fiber is not None:
        lines.append(f"temperature = {_toml_value(sensor.temperature)}  # estimate a "
                     f"uniform dT (K)")
        lines += [""] + _fiber_lines(sensor.fiber, stations=False)
    if sensor.calibration is not None:
        lines += calibration_lines(sensor.calibration)
    lines += noise_lines(sensor, curvature_std)
    if peak_map is not None:
        lines += peaks_lines(peak_map)
    return lines


def write_config(config: Config, path: PathType) -> Path:
    """Write a configuration as TOML that :func:`load_config` reads back.

    Every value is written explicitly (defaults included), floats with full precision.
    A configuration with an ``instrument`` embeds it (the sections of an instrument
    file, :func:`instrument_lines`).

    Parameters
    ----------
    config : Config
    path : str or path-like
        Destination ``.toml`` file (overwritten).

    Returns
    -------
    Path
        The file written.
    """
    if not isinstance(config, Config):
        raise ValueError(f"config must be a Config, got {type(config).__name__}")
    lines = ["# fbgfilter configuration (docs/file-formats.md). SI units unless the key",
             "# name says otherwise; the unit is the suffix of each key.", ""]
    put = _putter(lines)
    if config.instrument is not None:
        inst = config.instrument
        curv = config.noise_std if inst.level == "wavelength" else None
        lines += instrument_lines(inst, curvature_std=curv)
    else:
        lines += _rod_lines(config.rod) + [""] + _fiber_lines(config.fiber)
        lines += ["", "[noise]"]
        put("curvature_std_1_m", config.noise_std, "per component, curvature level")
        put("wavelength_std_pm", config.noise_pm, "per grating and core, wavelength level")
    lines += ["", "[estimation]"]
    put("loads", config.loads)
    put("method", config.method)
    if config.temperature is not None:
        put("temperature", config.temperature, "wavelength level: estimate dT")
    comments = {"process_noise": "per θ component: θ²/s (random walk), θ²/s³ (constant "
                                 "velocity)",
                "robust": "Huber threshold, σ (false: off)",
                "gate": "NIS gate probability (false: off)",
                "axial": "point loads' axial force: \"auto\", true or false"}
    for name in ESTIMATION_OPTIONS:
        value = getattr(config, name)
        if value is not None:
            put(_OPTION_KEY.get(name, name),
                list(value) if isinstance(value, tuple) else value, comments.get(name, ""))
    out = Path(path)
    out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return out
