"""Files: configurations (TOML), recordings (CSV) and estimates (CSV + NPZ).

The formats are documented in ``docs/file-formats.md``; this module is their reference
implementation. Three pairs of functions:

* :func:`load_config` / :func:`write_config` / :func:`default_config` — the rod, the
  fiber, the noise and the estimation settings as a :class:`Config`. Key names carry
  their unit (``length_m``, ``youngs_modulus_pa``, ``bragg_wavelength_nm``) and values
  outside a plausible range are refused with a hint at the likely unit mistake.
* :func:`read_recording` / :func:`write_recording` — a time series of curvatures
  (``t, u1_0, u2_0, ...``, 1/m) or Bragg wavelengths (``t, wl_0_0, wl_0_1, ...``, nm),
  optionally with truth columns ``true_<name>``, as :class:`RecordingData`;
  :func:`classify_columns` gives the role of each header column (also used by the
  live stream of :mod:`fbgfilter.live`).
* :func:`write_estimates` / :func:`read_estimates` — an :class:`~fbgfilter.EstimateSeries`
  as a readable CSV plus an ``.npz`` with the full covariances (the round-trip source).

Bad files raise :class:`FileFormatError` (a ``ValueError``); configuration problems
raise its subclass :class:`ConfigError`. Every message is one line that starts with
the file name and says where the problem is (section and key, or line and column).
"""

from __future__ import annotations

import csv
import difflib
import io as _stdio
import math
import re
import tomllib
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .estimate import EstimateSeries
from .fiber import (DEFAULT_BRAGG_WAVELENGTH_NM, DEFAULT_CORE_RADIUS, DEFAULT_GAUGE_FACTOR,
                    DEFAULT_TEMPERATURE_SENSITIVITY, MulticoreFiber)
from .loads import LoadModel, parse_load_spec
from .rod import Rod
from ._validate import check_times as _check_times

__all__ = [
    "FileFormatError",
    "ConfigError",
    "Config",
    "default_config",
    "load_config",
    "write_config",
    "RecordingData",
    "RecordingColumns",
    "classify_columns",
    "read_recording",
    "write_recording",
    "write_estimates",
    "read_estimates",
    "CURVATURE_LIMIT",
    "WAVELENGTH_RANGE_NM",
]

PathType = str | PathLike

#: largest plausible |curvature| in a recording or configuration, 1/m (bend radius 0.1 mm)
CURVATURE_LIMIT = 1e4
#: plausible Bragg wavelengths, nm (silica-fiber interrogators work within this band)
WAVELENGTH_RANGE_NM = (800.0, 1700.0)
#: two-sided 95 % quantile of the standard normal distribution
Z95 = 1.959963984540054
#: version of the estimates .npz layout
ESTIMATES_FORMAT_VERSION = 1

_TIME_NAMES = ("t", "time", "time_s", "t_s")
_CURVATURE_RE = re.compile(r"^u([12])_(\d+)$")
_WAVELENGTH_RE = re.compile(r"^wl_(\d+)_(\d+)$")
_TRUTH_PREFIX = "true_"


class FileFormatError(ValueError):
    """A file that cannot be read as the expected fbgfilter format (one-line message)."""


class ConfigError(FileFormatError):
    """An invalid configuration: unknown, missing or mistyped key, or implausible value."""


def _fmt(x: float) -> str:
    """Short human-readable number (for messages)."""
    return f"{x:.6g}"


# =========================================================================== config
@dataclass(frozen=True, eq=False)
class Config:
    """Everything a run needs besides the recording: rod, fiber, noise, estimation.

    Parameters
    ----------
    rod : Rod
    fiber : MulticoreFiber
        Its ``stations`` (M,) m are the grating (measurement) stations.
    noise_std : float
        Curvature noise standard deviation per component, 1/m (curvature level).
    noise_pm : float
        Wavelength noise standard deviation per grating and core, pm (wavelength level).
    loads : str
        Load-model spec, e.g. ``"point:1"``, ``"point:1+dist:1"`` (see
        :func:`fbgfilter.parse_load_spec`).
    method : str
        Estimation method name, passed on to the estimator (which validates it).
    """

    rod: Rod
    fiber: MulticoreFiber
    noise_std: float = 0.02
    noise_pm: float = 1.0
    loads: str = "point:1"
    method: str = "ukf"

    def __post_init__(self) -> None:
        if not isinstance(self.rod, Rod):
            raise ValueError(f"rod must be a Rod, got {type(self.rod).__name__}")
        if not isinstance(self.fiber, MulticoreFiber):
            raise ValueError(f"fiber must be a MulticoreFiber, got {type(self.fiber).__name__}")
        st = self.fiber.stations
        if st[-1] > self.rod.length:
            raise ValueError(f"fiber stations must lie on the rod [0, {self.rod.length}] m, "
                             f"got up to {st[-1]} m")
        for name in ("noise_std", "noise_pm"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or \
                    not math.isfinite(v) or v <= 0:
                raise ValueError(f"{name} must be a positive finite number, got {v!r}")
            object.__setattr__(self, name, float(v))
        parse_load_spec(self.loads)
        if not isinstance(self.method, str) or not self.method.strip():
            raise ValueError(f"method must be a non-empty string, got {self.method!r}")
        object.__setattr__(self, "method", self.method.strip().lower())

    @property
    def stations(self) -> NDArray[np.float64]:
        """Grating stations (M,), m (the fiber's)."""
        return self.fiber.stations

    @property
    def load_model(self) -> LoadModel:
        """The load model of ``loads`` on this rod."""
        return LoadModel.from_spec(self.loads, self.rod.length)


def default_config() -> Config:
    """The demo configuration.

    A 0.2 m long, 1 mm diameter Nitinol rod (E = 60 GPa), a 4-core fiber (centre core
    plus cores at 0°, 120°, 240°, r = 37.5 µm, 1550 nm) with 20 gratings at
    ``np.linspace(0.005, 0.195, 20)`` m, curvature noise 0.02 1/m, wavelength noise
    1 pm, one point load, the UKF.
    """
    rod = Rod(length=0.2, diameter=1e-3, youngs_modulus=60e9)
    fiber = MulticoreFiber(np.linspace(0.005, 0.195, 20))
    return Config(rod=rod, fiber=fiber, noise_std=0.02, noise_pm=1.0, loads="point:1",
                  method="ukf")


# --- the schema ------------------------------------------------------------------
_REQUIRED_SECTIONS = ("rod", "fiber")
_SECTIONS: dict[str, tuple[str, ...]] = {
    "rod": ("length_m", "diameter_m", "youngs_modulus_pa", "poisson_ratio",
            "inner_diameter_m", "density_kg_m3", "gravity_m_s2", "precurvature_1_m",
            "bending_stiffness_nm2", "torsional_stiffness_nm2"),
    "fiber": ("stations_m", "core_radius_m", "core_angles_deg", "center_core",
              "angular_offset_deg", "axis_offset_m", "bragg_wavelength_nm", "gauge_factor",
              "temperature_sensitivity_1_k"),
    "noise": ("curvature_std_1_m", "wavelength_std_pm"),
    "estimation": ("loads", "method"),
}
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
            "temperature_sensitivity_1_k": "1/K", "curvature_std_1_m": "1/m",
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
    with open(path, "rb") as fh:
        raw = fh.read()
    try:
        doc = tomllib.loads(raw.decode("utf-8-sig"))
    except UnicodeDecodeError as err:
        raise ConfigError(f"{p}: not a UTF-8 text file ({err.reason})") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{p}: not valid TOML: {err}") from None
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
    for name in _REQUIRED_SECTIONS:
        if name not in doc:
            raise ConfigError(f"{p}: missing required section [{name}]")
    rod = _read_rod(_Section(p, "rod", doc["rod"]))
    fiber = _read_fiber(_Section(p, "fiber", doc["fiber"]), rod)
    noise = _Section(p, "noise", doc.get("noise", {}))
    noise_std = noise.number("curvature_std_1_m", 0.02, positive=True)
    noise_pm = noise.number("wavelength_std_pm", 1.0, positive=True)
    est = _Section(p, "estimation", doc.get("estimation", {}))
    loads = est.table.get("loads", "point:1")
    if not isinstance(loads, str):
        raise est.error("loads", f"must be a string such as \"point:1\", got {_describe(loads)}")
    try:
        parse_load_spec(loads)
    except ValueError as err:
        raise est.error("loads", str(err)) from None
    method = est.table.get("method", "ukf")
    if not isinstance(method, str) or not method.strip():
        raise est.error("method", f"must be a non-empty string such as \"ukf\", got "
                                  f"{_describe(method)}")
    return Config(rod=rod, fiber=fiber, noise_std=noise_std, noise_pm=noise_pm,
                  loads=loads.strip(), method=method)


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
    try:
        return Rod(length=length, diameter=diameter, youngs_modulus=youngs, poisson_ratio=nu,
                   inner_diameter=inner, precurvature=tuple(precurvature), density=density,
                   gravity=tuple(gravity), bending_stiffness=ei, torsional_stiffness=gj)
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
                if stations[0] >= 0 and mm[-1] <= length else "")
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


def write_config(config: Config, path: PathType) -> Path:
    """Write a configuration as TOML that :func:`load_config` reads back.

    Every value is written explicitly (defaults included), floats with full precision.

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
    rod, fib = config.rod, config.fiber
    lines = ["# fbgfilter configuration (docs/file-formats.md). SI units unless the key",
             "# name says otherwise; the unit is the suffix of each key.", "", "[rod]"]

    def put(key: str, value: Any, comment: str = "") -> None:
        lines.append(f"{key} = {_toml_value(value)}" + (f"  # {comment}" if comment else ""))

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

    lines += ["", "[fiber]"]
    st = fib.stations
    if st.size > 1 and np.array_equal(st, np.linspace(st[0], st[-1], st.size)):
        lines.append(f"stations_m = {{ n_gratings = {st.size}, first_m = {_toml_value(st[0])}, "
                     f"last_m = {_toml_value(st[-1])} }}")
    else:
        put("stations_m", st)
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

    lines += ["", "[noise]"]
    put("curvature_std_1_m", config.noise_std, "per component, curvature level")
    put("wavelength_std_pm", config.noise_pm, "per grating and core, wavelength level")
    lines += ["", "[estimation]"]
    put("loads", config.loads)
    put("method", config.method)
    out = Path(path)
    out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return out


# =========================================================================== recordings
@dataclass(frozen=True, eq=False)
class RecordingData:
    """A recording read from CSV.

    Attributes
    ----------
    times : (T,) s, strictly increasing
    kind : "curvature" or "wavelength"
    data : (T, M, 2) curvature (u1, u2) in 1/m, or (T, M, C) Bragg wavelengths in nm;
        NaN marks a missing grating (an empty or ``nan`` cell).
    truth : (T, n) or None
        Truth columns ``true_<name>`` (simulated recordings), units of each parameter.
    truth_names : tuple of str, (n,)
        Parameter names of the truth columns, e.g. ("p0.s", "p0.fx", "p0.fy").
    warnings : tuple of str
        What was tolerated (ignored columns, missing cells), one sentence each.
    """

    times: NDArray[np.float64]
    kind: str
    data: NDArray[np.float64]
    truth: NDArray[np.float64] | None = None
    truth_names: tuple[str, ...] = ()
    warnings: tuple[str, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        if self.kind not in ("curvature", "wavelength"):
            raise ValueError(f"kind must be 'curvature' or 'wavelength', got {self.kind!r}")
        t = _readonly(self.times)
        d = _readonly(self.data)
        if t.ndim != 1 or d.ndim != 3 or d.shape[0] != t.shape[0] or \
                (self.kind == "curvature" and d.shape[2] != 2):
            raise ValueError(f"inconsistent shapes: times {t.shape}, data {d.shape} "
                             f"({self.kind})")
        names = tuple(self.truth_names)
        if self.truth is not None:
            tr = _readonly(self.truth)
            if tr.shape != (t.shape[0], len(names)):
                raise ValueError(f"truth must have shape ({t.shape[0]}, {len(names)}), "
                                 f"got {tr.shape}")
            object.__setattr__(self, "truth", tr)
        elif names:
            raise ValueError("truth_names given without truth")
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "data", d)
        object.__setattr__(self, "truth_names", names)
        object.__setattr__(self, "warnings", tuple(self.warnings))

    @property
    def n_frames(self) -> int:
        """Number of frames T."""
        return int(self.times.shape[0])

    @property
    def n_stations(self) -> int:
        """Number of stations (gratings) M."""
        return int(self.data.shape[1])

    @property
    def n_cores(self) -> int | None:
        """Number of cores C (wavelength recordings), else None."""
        return int(self.data.shape[2]) if self.kind == "wavelength" else None

    @property
    def measurements(self) -> NDArray[np.float64]:
        """(T, m) data flattened per frame: the layout of ``MeasurementModel`` z
        (station-major (u1_0, u2_0, u1_1, ...) or (wl_0_0, wl_0_1, ...))."""
        return self.data.reshape(self.n_frames, -1)


def _readonly(a: ArrayLike) -> NDArray[np.float64]:
    arr = np.array(a, dtype=float)
    arr.setflags(write=False)
    return arr


def _list(names: Sequence[str], limit: int = 8) -> str:
    names = [n or "(unnamed)" for n in names]
    if len(names) <= limit:
        return ", ".join(names)
    return ", ".join(names[:limit]) + f", ... ({len(names)} in all)"


def _read_table(path: PathType, what: str) -> tuple[list[str], list[list[str]], list[int]]:
    """Header (stripped names), data rows (cells) and their 1-based line numbers.

    Blank lines and lines starting with '#' are skipped; the delimiter is ',' unless
    the header has none and has ';' or tabs.
    """
    p = str(path)
    with open(path, "rb") as fh:
        raw = fh.read()
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise FileFormatError(f"{p}: not a UTF-8 text file ({err.reason})") from None
    lines = text.splitlines()
    content = [(i + 1, ln) for i, ln in enumerate(lines)
               if ln.strip() and not ln.lstrip().startswith("#")]
    if not content:
        raise FileFormatError(f"{p}: the file is empty (expected a header line such as "
                              f"{what} followed by one row per frame)")
    header_line = content[0][1]
    delim = ","
    if "," not in header_line:
        if ";" in header_line:
            delim = ";"
        elif "\t" in header_line:
            delim = "\t"
    reader = csv.reader(_stdio.StringIO("\n".join(ln for _, ln in content)), delimiter=delim)
    rows = list(reader)
    header = [h.strip() for h in rows[0]]
    data_rows = rows[1:]
    line_no = [n for n, _ in content[1:]]
    if not data_rows:
        raise FileFormatError(f"{p}: the file has a header but no data rows")
    width = len(header)
    for r, n in zip(data_rows, line_no):
        if len(r) != width:
            raise FileFormatError(f"{p}: line {n}: {len(r)} cells but the header (line "
                                  f"{content[0][0]}) has {width} columns")
    return header, data_rows, line_no


def _parse_columns(p: str, header: list[str], rows: list[list[str]], line_no: list[int],
                   cols: Sequence[int]) -> NDArray[np.float64]:
    """The numeric (T, len(cols)) block of the given columns; empty cells are NaN."""
    cells = np.array([[r[j].strip() or "nan" for j in cols] for r in rows],
                     dtype=str).reshape(len(rows), len(cols))
    try:
        return cells.astype(float)
    except ValueError:
        for i in range(cells.shape[0]):
            for k in range(cells.shape[1]):
                try:
                    float(cells[i, k])
                except ValueError:
                    raise FileFormatError(
                        f"{p}: line {line_no[i]}, column '{header[cols[k]]}': "
                        f"'{cells[i, k]}' is not a number") from None
        raise  # pragma: no cover


@dataclass(frozen=True)
class RecordingColumns:
    """What each column of a recording header holds (see :func:`classify_columns`).

    Column indices are 0-based positions in the header.

    Attributes
    ----------
    time : int or None
        The time column (s): the first one named ``t``, ``time``, ``time_s`` or ``t_s``;
        None when there is none.
    curvature : mapping (station j, component c) -> column
        ``u1_<j>`` (c = 0) and ``u2_<j>`` (c = 1), curvature in 1/m; j counts from the base.
    wavelength : mapping (grating j, core k) -> column
        ``wl_<j>_<k>``, Bragg wavelength in nm.
    truth : mapping name -> column
        ``true_<name>`` truth columns, in header order, ``name`` as spelled in the header
        (e.g. "p0.fx").
    other : tuple of int
        Every other column (unrecognised or empty names, further time columns), in
        header order.
    """

    time: int | None
    curvature: Mapping[tuple[int, int], int]
    wavelength: Mapping[tuple[int, int], int]
    truth: Mapping[str, int]
    other: tuple[int, ...]

    def __post_init__(self) -> None:
        for name in ("curvature", "wavelength", "truth"):
            object.__setattr__(self, name, MappingProxyType(dict(getattr(self, name))))
        object.__setattr__(self, "other", tuple(self.other))


def classify_columns(names: Sequence[str]) -> RecordingColumns:
    """Sort the column names of a recording header into time, curvature (station,
    component), wavelength (grating, core), truth and other columns.

    The naming rules of ``docs/file-formats.md``, shared by :func:`read_recording` and
    the live stream of :mod:`fbgfilter.live`: names are matched without case and
    surrounding spaces, and station, grating and core numbers are decimal integers
    (``u1_07`` is station 7). Names that follow no rule (``u3_0``, ``u1-0``, ``wl_0``)
    are "other" columns, not errors.

    Parameters
    ----------
    names : sequence of str
        The header cells, in column order.

    Returns
    -------
    RecordingColumns

    Raises
    ------
    ValueError
        A name appears twice (ignoring case), or two names denote the same curvature
        component (``u1_0`` and ``u1_00``) or the same grating and core; the message
        names both columns.
    """
    time_col = None
    curv: dict[tuple[int, int], int] = {}
    wave: dict[tuple[int, int], int] = {}
    truth: dict[str, int] = {}
    other: list[int] = []
    seen: dict[str, int] = {}
    labels = [str(n).strip() for n in names]
    for j, h in enumerate(labels):
        key = h.lower()
        if key and key in seen:
            raise ValueError(f"duplicate column '{h}' (columns {seen[key] + 1} and "
                             f"{j + 1})")
        seen[key] = j
        if key in _TIME_NAMES and time_col is None:
            time_col = j
        elif (m := _CURVATURE_RE.match(key)):
            idx = (int(m.group(2)), int(m.group(1)) - 1)
            if idx in curv:
                raise ValueError(f"columns '{labels[curv[idx]]}' and '{h}' are the same "
                                 f"curvature component")
            curv[idx] = j
        elif (m := _WAVELENGTH_RE.match(key)):
            idx = (int(m.group(1)), int(m.group(2)))
            if idx in wave:
                raise ValueError(f"columns '{labels[wave[idx]]}' and '{h}' are the same "
                                 f"grating and core")
            wave[idx] = j
        elif key.startswith(_TRUTH_PREFIX) and len(key) > len(_TRUTH_PREFIX):
            truth[h[len(_TRUTH_PREFIX):]] = j
        else:
            other.append(j)
    return RecordingColumns(time=time_col, curvature=curv, wavelength=wave, truth=truth,
                            other=tuple(other))


def read_recording(path: PathType, n_stations: int | None = None, n_cores: int | None = None,
                   kind: str | None = None) -> RecordingData:
    """Read a recording CSV (curvature or Bragg wavelengths per frame).

    Parameters
    ----------
    path : str or path-like
        CSV with a header line: ``t`` (s), then ``u1_<j>, u2_<j>`` (curvature, 1/m, station
        ``j`` from the base) or ``wl_<j>_<k>`` (wavelength, nm, grating ``j``, core ``k``),
        optionally ``true_<name>`` truth columns. Column order is free; other columns are
        ignored (listed in ``warnings``); lines starting with '#' are comments.
    n_stations : int, optional
        Expected number of stations M; inferred from the header (largest index + 1)
        when not given. Columns of stations >= M are then ignored.
    n_cores : int, optional
        Expected number of cores C (wavelength recordings); inferred when not given.
    kind : {"curvature", "wavelength"}, optional
        Which columns to read when a file holds both (the other set is ignored);
        inferred when not given.

    Returns
    -------
    RecordingData

    Raises
    ------
    FileFormatError
        Empty file, header only, missing columns (named), duplicate columns, ragged or
        non-numeric rows, non-increasing or duplicate timestamps (with the line number),
        infinite values, implausible curvature (|u| > 1e4 1/m) or wavelengths outside
        800–1700 nm (with a hint when they look like pm or µm).
    """
    p = str(path)
    for name, v in (("n_stations", n_stations), ("n_cores", n_cores)):
        if v is not None and (isinstance(v, bool) or int(v) != v or v < 1):
            raise ValueError(f"{name} must be a positive integer, got {v!r}")
    if kind not in (None, "curvature", "wavelength"):
        raise ValueError(f"kind must be None, 'curvature' or 'wavelength', got {kind!r}")
    header, rows, line_no = _read_table(path, "'t,u1_0,u2_0,...' or 't,wl_0_0,wl_0_1,...'")

    try:
        columns = classify_columns(header)
    except ValueError as err:
        raise FileFormatError(f"{p}: {err}") from None
    time_col = columns.time
    curv, wave = columns.curvature, columns.wavelength
    truth_cols = list(columns.truth.values())
    other = columns.other
    unknown = [header[j] or f"(unnamed column {j + 1})" for j in other]
    if time_col is None:
        raise FileFormatError(f"{p}: missing time column 't' (seconds); found columns "
                              f"{_list(header)}")
    if kind is None:
        if curv and wave:
            raise FileFormatError(f"{p}: the file has both curvature (u1_*, u2_*) and "
                                  f"wavelength (wl_*_*) columns; pass kind='curvature' or "
                                  f"kind='wavelength'")
        if not curv and not wave:
            found = f"; unrecognised columns: {_list(unknown)}" if unknown else ""
            raise FileFormatError(f"{p}: no measurement columns: expected curvature columns "
                                  f"u1_0, u2_0, u1_1, ... (1/m) or wavelength columns wl_0_0, "
                                  f"wl_0_1, ... (nm){found}")
        kind = "curvature" if curv else "wavelength"
    cols_of = curv if kind == "curvature" else wave
    ignored_kind = wave if kind == "curvature" else curv
    if not cols_of:
        raise FileFormatError(f"{p}: no {kind} columns found (expected "
                              f"{'u1_0, u2_0, ...' if kind == 'curvature' else 'wl_0_0, ...'})")
    m_found = max(i for i, _ in cols_of) + 1
    M = int(n_stations) if n_stations is not None else m_found
    if kind == "curvature":
        C = 2
        expected = [(i, c) for i in range(M) for c in range(2)]
        name_of = lambda i, c: f"u{c + 1}_{i}"  # noqa: E731
    else:
        C = int(n_cores) if n_cores is not None else max(c for _, c in cols_of) + 1
        expected = [(i, c) for i in range(M) for c in range(C)]
        name_of = lambda i, c: f"wl_{i}_{c}"  # noqa: E731
    missing = [name_of(i, c) for i, c in expected if (i, c) not in cols_of]
    if missing:
        count = f"{M} stations" + (f" x {C} cores" if kind == "wavelength" else "")
        found = f"; unrecognised columns: {_list(unknown)}" if unknown else ""
        raise FileFormatError(f"{p}: missing {kind} column(s) {_list(missing)} (expected "
                              f"{count}){found}")
    wanted = set(expected)
    beyond = [header[j] for idx, j in cols_of.items() if idx not in wanted]
    warnings: list[str] = []
    ignored = unknown + beyond + [header[j] for j in ignored_kind.values()]
    if ignored:
        plural = "s" if M != 1 else ""
        warnings.append(f"ignored {len(ignored)} column(s) not used for a {kind} recording "
                        f"of {M} station{plural}: {_list(ignored)}")

    data_cols = [cols_of[idx] for idx in expected]
    all_cols = [time_col] + data_cols + truth_cols
    values = _parse_columns(p, header, rows, line_no, all_cols)
    times = values[:, 0]
    data = values[:, 1:1 + len(data_cols)].reshape(len(rows), M, C)
    truth = values[:, 1 + len(data_cols):] if truth_cols else None

    # timestamps
    bad_t = np.flatnonzero(~np.isfinite(times))
    if bad_t.size:
        i = int(bad_t[0])
        raise FileFormatError(f"{p}: line {line_no[i]} (data row {i + 1}): the time cell is "
                              f"empty or not finite")
    dt = np.diff(times)
    if np.any(dt <= 0):
        i = int(np.flatnonzero(dt <= 0)[0]) + 1
        what = "duplicate timestamp" if dt[i - 1] == 0 else "timestamp goes backwards:"
        raise FileFormatError(f"{p}: line {line_no[i]} (data row {i + 1}): {what} "
                              f"{_fmt(times[i])} s after {_fmt(times[i - 1])} s on line "
                              f"{line_no[i - 1]}; timestamps must be strictly increasing")

    # values
    flat = data.reshape(len(rows), -1)
    inf = np.argwhere(np.isinf(flat))
    if inf.size:
        i, k = inf[0]
        raise FileFormatError(f"{p}: line {line_no[i]}, column '{header[data_cols[k]]}': "
                              f"infinite value (use an empty cell or nan for a missing grating)")
    if truth is not None and np.any(np.isinf(truth)):
        i, k = np.argwhere(np.isinf(truth))[0]
        raise FileFormatError(f"{p}: line {line_no[i]}, column '{header[truth_cols[k]]}': "
                              f"infinite truth value")
    finite = np.isfinite(flat)
    if kind == "curvature":
        bad = finite & (np.abs(np.where(finite, flat, 0.0)) > CURVATURE_LIMIT)
        if np.any(bad):
            i, k = np.argwhere(bad)[0]
            raise FileFormatError(
                f"{p}: line {line_no[i]}, column '{header[data_cols[k]]}': curvature "
                f"{_fmt(flat[i, k])} 1/m is implausible (|u| must not exceed "
                f"{_fmt(CURVATURE_LIMIT)} 1/m, a bend radius of 0.1 mm); curvature columns "
                f"must be in 1/m")
    else:
        lo, hi = WAVELENGTH_RANGE_NM
        w = np.where(finite, flat, 0.5 * (lo + hi))
        bad = (w < lo) | (w > hi)
        if np.any(bad):
            i, k = np.argwhere(bad)[0]
            v = flat[i, k]
            hint = ""
            if lo <= v * 1e-3 <= hi:
                hint = (f"; it looks like pm: wavelength columns must be in nm "
                        f"({_fmt(v)} pm = {_fmt(v * 1e-3)} nm, divide by 1000)")
            elif lo <= v * 1e3 <= hi:
                hint = (f"; it looks like µm: wavelength columns must be in nm "
                        f"({_fmt(v)} µm = {_fmt(v * 1e3)} nm, multiply by 1000)")
            raise FileFormatError(
                f"{p}: line {line_no[i]}, column '{header[data_cols[k]]}': wavelength "
                f"{_fmt(v)} nm is outside the plausible range {_fmt(lo)}-{_fmt(hi)} nm{hint}")
    n_missing = int(flat.size - finite.sum())
    if n_missing:
        rows_missing = int(np.any(~finite, axis=1).sum())
        warnings.append(f"{n_missing} empty or nan {kind} cell(s) in {rows_missing} row(s), "
                        f"kept as NaN (missing gratings)")
    truth_names = tuple(columns.truth)
    return RecordingData(times=times, kind=kind, data=data, truth=truth,
                         truth_names=truth_names, warnings=tuple(warnings))


def _write_csv(path: PathType, header: Sequence[str], columns: NDArray[np.float64],
               comments: Sequence[str] = ()) -> Path:
    out = Path(path)
    with open(out, "w", encoding="utf-8", newline="") as fh:
        for c in comments:
            fh.write(f"# {c}\n")
        fh.write(",".join(header) + "\n")
        for row in columns.tolist():
            fh.write(",".join(map(repr, row)) + "\n")
    return out


def write_recording(path: PathType, times: ArrayLike, curvature: ArrayLike | None = None,
                    wavelengths: ArrayLike | None = None, truth: ArrayLike | None = None,
                    truth_names: Sequence[str] | None = None) -> Path:
    """Write a recording CSV that :func:`read_recording` reads back exactly.

    Columns: ``t``, then ``u1_<j>, u2_<j>`` per station (if ``curvature``), then
    ``wl_<j>_<k>`` per grating and core (if ``wavelengths``), then ``true_<name>``.
    NaN is written as ``nan``; floats with full precision.

    Parameters
    ----------
    path : str or path-like
    times : (T,) s, strictly increasing
    curvature : (T, M, 2), 1/m, optional
    wavelengths : (T, M, C), nm, optional
    truth : (T, n), optional
        True parameters (e.g. ``Recording.truth`` of a simulation).
    truth_names : sequence of n str, required with ``truth`` (e.g. ``load_model.names``)

    Returns
    -------
    Path
        The file written.
    """
    t = _check_times(times)
    T = t.size
    header = ["t"]
    blocks = [t[:, None]]
    comments = ["fbgfilter recording (docs/file-formats.md): t in s"]
    if curvature is None and wavelengths is None:
        raise ValueError("give curvature (T, M, 2) or wavelengths (T, M, C) (or both)")
    if curvature is not None:
        u = np.asarray(curvature, dtype=float)
        if u.ndim != 3 or u.shape[0] != T or u.shape[2] != 2:
            raise ValueError(f"curvature must have shape ({T}, M, 2) (u1, u2 in 1/m; drop "
                             f"u3), got {u.shape}")
        if np.any(np.isinf(u)):
            raise ValueError("curvature must not contain inf (NaN marks a missing grating)")
        header += [f"u{c + 1}_{j}" for j in range(u.shape[1]) for c in range(2)]
        blocks.append(u.reshape(T, -1))
        comments.append("u1_<j>, u2_<j>: body-frame curvature at station j (from the base) "
                        "in 1/m")
    if wavelengths is not None:
        w = np.asarray(wavelengths, dtype=float)
        if w.ndim != 3 or w.shape[0] != T:
            raise ValueError(f"wavelengths must have shape ({T}, M, C) (nm), got {w.shape}")
        if np.any(np.isinf(w)):
            raise ValueError("wavelengths must not contain inf (NaN marks a missing grating)")
        header += [f"wl_{j}_{k}" for j in range(w.shape[1]) for k in range(w.shape[2])]
        blocks.append(w.reshape(T, -1))
        comments.append("wl_<j>_<k>: Bragg wavelength of grating j, core k in nm")
    if truth is not None or truth_names is not None:
        if truth is None or truth_names is None:
            raise ValueError("truth and truth_names must be given together")
        tr = np.asarray(truth, dtype=float)
        names = [str(n) for n in truth_names]
        if tr.ndim != 2 or tr.shape != (T, len(names)):
            raise ValueError(f"truth must have shape ({T}, {len(names)}) to match times and "
                             f"truth_names, got {tr.shape}")
        for n in names:
            if not n or any(ch in n for ch in ",;\t\n\r\"") or n != n.strip():
                raise ValueError(f"truth name {n!r} must be non-empty without separators "
                                 f"or surrounding spaces")
        if len({n.lower() for n in names}) != len(names):
            raise ValueError(f"truth_names must be unique, got {names}")
        header += [_TRUTH_PREFIX + n for n in names]
        blocks.append(tr)
        comments.append("true_<name>: true value of parameter <name> (simulated recordings)")
    return _write_csv(path, header, np.hstack(blocks), comments)


# =========================================================================== estimates
def _npz_path(path: PathType) -> Path:
    return Path(path).with_suffix(".npz")


def write_estimates(path: PathType, series: EstimateSeries) -> tuple[Path, Path]:
    """Write an estimate series as CSV (for reading) and ``.npz`` (for round trips).

    The CSV has the columns ``t``, ``<name>, <name>_std`` for every state name, then per
    load ``k``: ``load<k>_magnitude, load<k>_magnitude_lo95, load<k>_magnitude_hi95,
    load<k>_location, load<k>_location_lo95, load<k>_location_hi95``, then ``nis`` and
    ``rejected`` (0/1). Intervals are Gaussian, mean ± 1.96 std (delta method for the
    magnitude), the magnitude's clipped at 0 and the location's to [0, L].

    The ``.npz`` next to it (same name, suffix ``.npz``) holds ``times`` (T,), ``mean``
    (T, n), ``cov`` (T, n, n), ``names`` (n,), ``load_spec``, ``rod_length`` (m),
    ``axial``, ``nis`` (T,), ``rejected`` (T,), ``log_likelihood`` and
    ``format_version``. Diagnostics are not stored.

    Parameters
    ----------
    path : str or path-like
        The CSV file (its ``.npz`` sibling is written too; both are overwritten).
    series : EstimateSeries

    Returns
    -------
    (csv_path, npz_path) : tuple of Path
    """
    if not isinstance(series, EstimateSeries):
        raise ValueError(f"series must be an EstimateSeries, got {type(series).__name__}")
    csv_path = Path(path)
    if csv_path.suffix.lower() == ".npz":
        raise ValueError(f"path must be the CSV file (the .npz is written next to it), "
                         f"got {csv_path}")
    npz_path = _npz_path(csv_path)
    lm = series.load_model
    names = list(series.names)
    for n in names:
        if any(ch in n for ch in ",\n\r\""):
            raise ValueError(f"parameter name {n!r} must not contain separators")
    header = ["t"]
    blocks = [series.times[:, None]]
    std = series.std
    for i, n in enumerate(names):
        header += [n, f"{n}_std"]
        blocks += [series.mean[:, i:i + 1], std[:, i:i + 1]]
    k_par = lm.n_params
    if lm.n_loads:
        mag, mag_std = lm.magnitudes(series.mean[:, :k_par], series.cov[:, :k_par, :k_par])
        loc_idx = lm.location_index()
        loc = series.mean[:, loc_idx]
        loc_std = std[:, loc_idx]
        for k in range(lm.n_loads):
            header += [f"load{k}_{q}{s}" for q in ("magnitude", "location")
                       for s in ("", "_lo95", "_hi95")]
            m_, ms = mag[:, k], mag_std[:, k]
            l_, ls = loc[:, k], loc_std[:, k]
            blocks.append(np.column_stack([
                m_, np.maximum(m_ - Z95 * ms, 0.0), m_ + Z95 * ms,
                l_, np.clip(l_ - Z95 * ls, 0.0, lm.length), np.clip(l_ + Z95 * ls, 0.0,
                                                                     lm.length)]))
    header += ["nis", "rejected"]
    blocks += [series.nis[:, None], series.rejected.astype(float)[:, None]]
    table = np.hstack(blocks)
    out = Path(csv_path)
    rejected_col = table.shape[1] - 1
    with open(out, "w", encoding="utf-8", newline="") as fh:
        fh.write(f"# fbgfilter estimates (docs/file-formats.md): loads {lm.spec} on a "
                 f"{_fmt(lm.length)} m rod; full covariances in {npz_path.name}\n")
        fh.write(",".join(header) + "\n")
        for row in table.tolist():
            cells = list(map(repr, row))
            cells[rejected_col] = "1" if row[rejected_col] else "0"
            fh.write(",".join(cells) + "\n")
    np.savez(npz_path, format_version=np.int64(ESTIMATES_FORMAT_VERSION),
             times=series.times, mean=series.mean, cov=series.cov,
             names=np.array(names, dtype=str), load_spec=np.array(lm.spec),
             rod_length=np.float64(lm.length), axial=np.bool_(lm.axial),
             nis=series.nis, rejected=series.rejected,
             log_likelihood=np.float64(series.log_likelihood))
    return out, npz_path


_NPZ_KEYS = ("format_version", "times", "mean", "cov", "names", "load_spec", "rod_length",
             "axial", "nis", "rejected", "log_likelihood")


def read_estimates(path: PathType) -> EstimateSeries:
    """Read an estimate series written by :func:`write_estimates`.

    Parameters
    ----------
    path : str or path-like
        The CSV or the ``.npz`` file; the data come from the ``.npz`` (which has the full
        covariances and the load model).

    Returns
    -------
    EstimateSeries
        ``diagnostics`` is empty.

    Raises
    ------
    FileNotFoundError
        The ``.npz`` is missing.
    FileFormatError
        The ``.npz`` lacks a field or has inconsistent shapes.
    """
    npz_path = _npz_path(path)
    if not npz_path.exists():
        raise FileNotFoundError(f"{npz_path}: not found; read_estimates needs the .npz that "
                                f"write_estimates writes next to the CSV (the CSV alone has no "
                                f"covariances)")
    try:
        with np.load(npz_path, allow_pickle=False) as z:
            missing = [k for k in _NPZ_KEYS if k not in z.files]
            if missing:
                raise FileFormatError(f"{npz_path}: not an fbgfilter estimates file (missing "
                                      f"{_list(missing)})")
            d = {k: z[k] for k in _NPZ_KEYS}
    except (OSError, ValueError) as err:
        if isinstance(err, FileFormatError):
            raise
        raise FileFormatError(f"{npz_path}: not a readable .npz file ({err})") from None
    if int(d["format_version"]) != ESTIMATES_FORMAT_VERSION:
        raise FileFormatError(f"{npz_path}: format_version {int(d['format_version'])} is not "
                              f"supported (expected {ESTIMATES_FORMAT_VERSION})")
    try:
        lm = LoadModel.from_spec(str(d["load_spec"]), float(d["rod_length"]),
                                 axial=bool(d["axial"]))
        names = tuple(str(n) for n in d["names"])
        if names[: lm.n_params] != lm.names:
            raise ValueError(f"names {names[: lm.n_params]} do not start with the load "
                             f"model's {lm.names}")
        return EstimateSeries(times=d["times"], mean=d["mean"], cov=d["cov"], names=names,
                              load_model=lm, nis=d["nis"], rejected=d["rejected"],
                              log_likelihood=float(d["log_likelihood"]))
    except ValueError as err:
        raise FileFormatError(f"{npz_path}: {err}") from None
