"""The sections an instrument file adds to the configuration schema: ``[calibration]``,
the per-station noise of ``[noise]``, ``[peaks]`` (the interrogator's channel map), and
their writers.

The section tables arrive as validated tables of :mod:`fbgfilter.io.config` (its
``_Section``: ``.table``, ``.error(key, message)``, ``.plausible(key, values)``), so the
messages name the file, the section and the key like every other configuration message.
:mod:`fbgfilter.io.config` assembles a :class:`~fbgfilter.Sensor` from them;
:mod:`fbgfilter.io.instrument` is the public façade. Format: ``docs/file-formats.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from numpy.typing import NDArray

from ..fiber import Calibration
from ..sensor import Sensor
from ._common import WAVELENGTH_RANGE_NM, _fmt

__all__ = ["PeakMap", "read_calibration_tables", "read_noise_values", "read_peaks_table",
           "calibration_lines", "noise_lines", "peaks_lines", "toml_value"]


@dataclass(frozen=True)
class PeakMap:
    """Which column of an interrogator's peak log holds which grating and core.

    Parameters
    ----------
    columns : sequence of M sequences of C str
        ``columns[j][c]`` is the header name of the log column that carries the peak
        wavelength (nm) of grating ``j`` (counted from the base, the sensor's station
        order) in core / channel ``c`` (the sensor's core order). Every name must be
        different.
    time_column : str
        Header name of the timestamp column.
    time_scale_s : float
        Seconds per unit of the timestamp column (1 for s, 1e-3 for ms, 1e-6 for µs).

    Header names are matched without case and surrounding spaces.
    """

    columns: tuple[tuple[str, ...], ...]
    time_column: str = "t"
    time_scale_s: float = 1.0

    def __post_init__(self) -> None:
        rows = tuple(tuple(r) for r in self.columns) if not isinstance(self.columns, str) \
            else ()
        if not rows or any(len(r) == 0 for r in rows):
            raise ValueError("columns must be M lists of C column names (grating j, core c)")
        width = len(rows[0])
        if any(len(r) != width for r in rows):
            raise ValueError(f"columns must have the same number of cores on every grating: "
                             f"row lengths {[len(r) for r in rows]}")
        for j, r in enumerate(rows):
            for c, name in enumerate(r):
                if not isinstance(name, str) or not name.strip():
                    raise ValueError(f"columns[{j}][{c}] (grating {j}, core {c}) must be a "
                                     f"non-empty column name, got {name!r}: every grating "
                                     f"and core needs a log column (unmapped)")
        seen: dict[str, tuple[int, int]] = {}
        for j, r in enumerate(rows):
            for c, name in enumerate(r):
                key = name.strip().lower()
                if key in seen:
                    raise ValueError(f"column {name!r} is mapped twice: to grating "
                                     f"{seen[key][0]}, core {seen[key][1]} and to grating {j}, "
                                     f"core {c}; each log column carries one peak")
                seen[key] = (j, c)
        if not isinstance(self.time_column, str) or not self.time_column.strip():
            raise ValueError(f"time_column must be a column name, got {self.time_column!r}")
        if self.time_column.strip().lower() in seen:
            j, c = seen[self.time_column.strip().lower()]
            raise ValueError(f"time_column {self.time_column!r} is also the peak column of "
                             f"grating {j}, core {c}")
        scale = self.time_scale_s
        if isinstance(scale, bool) or not isinstance(scale, (int, float, np.floating)) or \
                not math.isfinite(scale) or scale <= 0:
            raise ValueError(f"time_scale_s must be a positive number of seconds per unit, "
                             f"got {scale!r}")
        object.__setattr__(self, "columns", tuple(tuple(n.strip() for n in r) for r in rows))
        object.__setattr__(self, "time_column", self.time_column.strip())
        object.__setattr__(self, "time_scale_s", float(scale))

    @property
    def n_stations(self) -> int:
        """Gratings M."""
        return len(self.columns)

    @property
    def n_cores(self) -> int:
        """Cores (channels) per grating C."""
        return len(self.columns[0])

    def check_sensor(self, sensor: Sensor) -> None:
        """ValueError unless the map has the sensor's (M, C) at wavelength level."""
        if sensor.level != "wavelength":
            raise ValueError("a peak log holds wavelengths: the sensor must have a fiber or a "
                             "calibration (wavelength level), this one is at curvature level")
        if (self.n_stations, self.n_cores) != sensor.frame_shape:
            raise ValueError(f"the peak map has {self.n_stations} gratings × {self.n_cores} "
                             f"cores, the sensor {sensor.frame_shape[0]} × "
                             f"{sensor.frame_shape[1]}")


# --------------------------------------------------------------------------- reading
def _matrix(sec: Any, key: str, value: Any, shape: tuple[int, ...], what: str,
            allow_nan: bool = False) -> NDArray[np.float64]:
    def numeric(v: Any) -> bool:
        if isinstance(v, list):
            return all(numeric(x) for x in v)
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    if not isinstance(value, list) or not numeric(value):
        raise sec.error(key, f"must be {what}")
    try:
        a = np.asarray(value, dtype=float)
    except ValueError:
        raise sec.error(key, f"must be {what} (rows of equal length)") from None
    if a.shape != shape:
        raise sec.error(key, f"must be {what}, got shape {a.shape}")
    if np.any(np.isinf(a)) or (not allow_nan and np.any(np.isnan(a))):
        raise sec.error(key, "must be finite")
    return a


def read_calibration_tables(sec: Any, stations: NDArray[np.float64],
                            station_section: Callable[[int, Any], Any]) -> Calibration:
    """The :class:`~fbgfilter.Calibration` of a ``[calibration]`` section.

    Parameters
    ----------
    sec : validated ``[calibration]`` table
        Its ``station`` key: one table per grating station, in the order of the
        stations (from the base).
    stations : (M,) m
        The instrument's stations (their count must match).
    station_section : callable (index, table) -> validated table
        Validates one ``[[calibration.station]]`` table (config's ``_Section``).
    """
    tables = sec.table.get("station")
    if not isinstance(tables, list) or not tables or \
            not all(isinstance(t, dict) for t in tables):
        raise sec.error("station", "needs one [[calibration.station]] table per grating "
                                   "station (gain_1_m_nm, offset_1_m, reference_nm)")
    m = stations.size
    if len(tables) != m:
        raise sec.error("station", f"the file contradicts itself: {len(tables)} "
                                   f"[[calibration.station]] tables for {m} stations "
                                   f"([sensor] stations_m); give one per station, in order "
                                   f"from the base")
    gains, offsets, refs, stds, covs = [], [], [], [], []
    n_c = None
    for j, table in enumerate(tables):
        st = station_section(j, table)
        if "gain_1_m_nm" not in st.table:
            raise st.error("gain_1_m_nm", "missing required key (the 2 × C matrix "
                                          "wavelength shift (nm) → curvature (1/m))")
        g = st.table["gain_1_m_nm"]
        width = len(g[0]) if isinstance(g, list) and g and isinstance(g[0], list) else 0
        gain = _matrix(st, "gain_1_m_nm", g, (2, max(width, 1)),
                       "a 2 × C matrix (two rows u1, u2 of one number per core), 1/(m nm)")
        if n_c is None:
            n_c = gain.shape[1]
        elif gain.shape[1] != n_c:
            raise st.error("gain_1_m_nm", f"the file contradicts itself: {gain.shape[1]} "
                                          f"columns (cores) where station 0 has {n_c}")
        offset = _matrix(st, "offset_1_m", st.table.get("offset_1_m", [0.0, 0.0]), (2,),
                         "a list of 2 numbers (u1, u2), 1/m")
        ref = _matrix(st, "reference_nm", st.table.get("reference_nm", [0.0] * n_c), (n_c,),
                      f"a list of {n_c} numbers (one per core, as the gain's columns), nm")
        if np.any(ref != 0):
            lo, hi = WAVELENGTH_RANGE_NM
            if np.any((ref < lo) | (ref > hi)):
                raise st.error("reference_nm", f"must be all 0 (the input is wavelength "
                                               f"shifts) or wavelengths within {_fmt(lo)}-"
                                               f"{_fmt(hi)} nm, got {ref.tolist()}")
        std = _matrix(st, "residual_std_1_m", st.table.get("residual_std_1_m",
                                                           [math.nan, math.nan]),
                      (2,), "a list of 2 numbers (u1, u2), 1/m", allow_nan=True)
        n = 2 * (n_c + 1)
        if "parameter_cov" in st.table:
            cov = _matrix(st, "parameter_cov", st.table["parameter_cov"], (n, n),
                          f"a {n} × {n} matrix (gain row u1, offset u1, gain row u2, "
                          f"offset u2)", allow_nan=True)
            if not np.allclose(cov, cov.T, rtol=1e-9, atol=0, equal_nan=True):
                raise st.error("parameter_cov", "must be symmetric")
        else:
            cov = np.full((n, n), math.nan)
        gains.append(gain)
        offsets.append(offset)
        refs.append(ref)
        stds.append(std)
        covs.append(cov)
    zero = [bool(np.all(r == 0)) for r in refs]
    if any(zero) and not all(zero):
        raise sec.error("station", "the file contradicts itself: some stations have "
                                   "reference wavelengths and others none (shifts); give "
                                   "reference_nm at every station or at none")
    cov_all = np.array(covs)             # a station without parameter_cov: NaN (unknown)
    try:
        return Calibration(gain=np.array(gains), offset=np.array(offsets),
                           residual_std=np.array(stds), reference=np.array(refs),
                           parameter_cov=None if np.isnan(cov_all).all() else cov_all)
    except ValueError as err:
        raise sec.error(None, str(err)) from None


def read_noise_values(sec: Any, key: str, n_stations: int,
                      n_channels: int | None) -> Any:
    """One noise key of an instrument's ``[noise]``: None (absent: unknown), "auto", or an
    (M, ch) array from a number, a list per channel or a list of lists per station.

    ``n_channels`` None: the key does not apply to this instrument (an error when given).
    """
    if key not in sec.table:
        return None
    value = sec.table[key]
    unit = "1/m" if key == "curvature_std_1_m" else "pm"
    if n_channels is None:
        raise sec.error(key, "the file contradicts itself: a wavelength noise for an "
                             "instrument without [fiber] or [calibration] (curvature level: "
                             "give curvature_std_1_m)")
    if isinstance(value, str):
        if value.strip().lower() != "auto":
            raise sec.error(key, f"must be a number in {unit}, a list, or \"auto\" "
                                 f"(measured from the recording), got {value!r}")
        return "auto"
    shape = (n_stations, n_channels)
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        a = np.full(shape, float(value))
    elif isinstance(value, list) and value and not isinstance(value[0], list):
        a = _matrix(sec, key, value, (n_channels,), f"a number, a list of {n_channels} "
                    f"(per channel) or {n_stations} lists of {n_channels}, {unit}")
        a = np.broadcast_to(a, shape).copy()
    else:
        a = _matrix(sec, key, value, shape, f"a number, a list of {n_channels} (per "
                    f"channel) or {n_stations} lists of {n_channels} (per station), {unit}")
    if np.any(a <= 0):
        raise sec.error(key, "must be positive")
    sec.plausible(key, a.reshape(-1))
    return a


def read_peaks_table(sec: Any) -> PeakMap:
    """The :class:`PeakMap` of a ``[peaks]`` section."""
    if "peak_columns" not in sec.table:
        raise sec.error("peak_columns", "missing required key (M lists of C log column "
                                        "names: grating j from the base, core c)")
    cols = sec.table["peak_columns"]
    if not isinstance(cols, list) or not all(isinstance(r, list) for r in cols):
        raise sec.error("peak_columns", "must be a list of lists of column names (one list "
                                        "per grating, one name per core)")
    t_col = sec.table.get("time_column", "t")
    scale = sec.table.get("time_scale_s", 1.0)
    try:
        return PeakMap(columns=tuple(tuple(r) for r in cols), time_column=t_col,
                       time_scale_s=scale)
    except ValueError as err:
        raise sec.error("peak_columns" if "column" in str(err) and "time" not in str(err)
                        else None, str(err)) from None


# --------------------------------------------------------------------------- writing
def toml_value(x: Any) -> str:
    """One TOML value: bool, string, number (full precision; ``nan`` allowed) or a
    (nested) list."""
    if isinstance(x, (bool, np.bool_)):
        return "true" if x else "false"
    if isinstance(x, str):
        return '"' + x.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(x, (list, tuple, np.ndarray)):
        return "[" + ", ".join(toml_value(v) for v in x) + "]"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    v = float(x)
    if math.isnan(v):
        return "nan"
    if math.isinf(v):
        raise ValueError("cannot write an infinite value to an instrument file")
    return repr(v)


def _uniform_value(a: NDArray[np.float64]) -> Any:
    if np.all(a == a.reshape(-1)[0]):
        return float(a.reshape(-1)[0])
    if np.all(a == a[0]):
        return a[0]
    return a


def noise_lines(sensor: Sensor, curvature_std: Any = None) -> list[str]:
    """The ``[noise]`` section of a sensor (its level's noise; ``curvature_std`` adds a
    curvature noise to a wavelength-level one); empty when the noise is unknown."""
    lines: list[str] = []
    if sensor.level == "curvature":
        value = sensor.noise_std
        key, comment = "curvature_std_1_m", "per station and component (u1, u2), 1/m"
    else:
        value = sensor.noise_pm
        key, comment = "wavelength_std_pm", "per grating and core, pm"
    if value is not None:
        shown = value if isinstance(value, str) else _uniform_value(np.asarray(value))
        lines.append(f"{key} = {toml_value(shown)}  # {comment}")
    if curvature_std is not None and sensor.level == "wavelength":
        lines.append(f"curvature_std_1_m = {toml_value(curvature_std)}  # used at curvature "
                     f"level")
    return (["", "[noise]"] + lines) if lines else []


def calibration_lines(cal: Calibration) -> list[str]:
    """``[[calibration.station]]`` tables, one per station, at full precision."""
    lines = ["", "# per station, from the base: curvature (1/m) = gain_1_m_nm @ "
                 "(wavelength - reference_nm) + offset_1_m"]
    for j in range(cal.n_stations):
        lines += ["[[calibration.station]]",
                  f"gain_1_m_nm = {toml_value(cal.gain[j])}",
                  f"offset_1_m = {toml_value(cal.offset[j])}",
                  f"reference_nm = {toml_value(cal.reference[j])}"]
        if not np.all(np.isnan(cal.residual_std[j])):
            lines.append(f"residual_std_1_m = {toml_value(cal.residual_std[j])}")
        if cal.parameter_cov is not None and not np.isnan(cal.parameter_cov[j]).any():
            cov = cal.parameter_cov[j]
            lines.append("parameter_cov = [  # (gain row u1, offset u1, gain row u2, "
                         "offset u2)")
            lines += [f"    {toml_value(row)}," for row in cov]
            lines.append("]")
    return lines


def peaks_lines(peaks: PeakMap) -> list[str]:
    """The ``[peaks]`` section of a peak map."""
    lines = ["", "[peaks]", f"time_column = {toml_value(peaks.time_column)}",
             f"time_scale_s = {toml_value(peaks.time_scale_s)}  # seconds per unit of the "
             f"time column",
             "peak_columns = [  # one row per grating (from the base), one column per core"]
    lines += [f"    {toml_value(list(row))}," for row in peaks.columns]
    lines.append("]")
    return lines
