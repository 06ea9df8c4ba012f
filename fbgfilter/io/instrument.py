"""Instrument files: one TOML file that describes a physical FBG instrument completely
and builds its :class:`~fbgfilter.Sensor`.

The file reuses the configuration's sections (``[rod]``, ``[fiber]``, ``[noise]``, same
keys and units) and adds ``[sensor]`` (stations, name, temperature state),
``[calibration]`` (per-station gain matrices fitted on a jig, with their covariance) and
``[peaks]`` (which column of an interrogator's peak log is which grating and core; see
:func:`fbgfilter.io.read_peak_log`). A configuration may point at an instrument file
(``[instrument] file = "needle.toml"``) or embed its sections. The format:
``docs/file-formats.md``.
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path
from typing import Any

from ..needle import read_needle_json
from ..sensor import Sensor
from .config import instrument_lines, read_instrument_file
from ._common import ConfigError
from .instrument_sections import PeakMap

__all__ = ["PeakMap", "read_instrument", "read_peak_map", "write_instrument"]

PathType = str | PathLike


def read_instrument(path: PathType, *, noise_pm: Any = None,
                    compensation: str = "mean") -> Sensor:
    """Read an instrument file into a :class:`~fbgfilter.Sensor`.

    Parameters
    ----------
    path : str or path-like
        A TOML instrument file (``docs/file-formats.md``), or a ``.json`` needle file of
        python-needle-shape-sensing (:func:`fbgfilter.needle.read_needle_json`).
    noise_pm : float or array_like, optional
        ``.json`` only (those files carry no noise): wavelength noise, pm.
    compensation : {"mean", "central"}
        ``.json`` only: the temperature compensation of a needle file.

    Returns
    -------
    Sensor
        At wavelength level with a fiber or a calibration, else at curvature level; its
        noise is the file's ``[noise]`` (None: unknown; "auto": measured from the
        recording).

    Raises
    ------
    fbgfilter.io.ConfigError
        A bad key or value, or a file that contradicts itself (the message says what
        contradicts what: stations beyond the rod, [fiber] and [calibration] together,
        matrices or noise that do not match the stations and cores, ...).
    fbgfilter.needle.NeedleFileError
        A bad needle file.
    """
    if Path(str(path)).suffix.lower() == ".json":
        return read_needle_json(path, noise_pm=noise_pm, compensation=compensation)
    if noise_pm is not None or compensation != "mean":
        raise ValueError("noise_pm and compensation apply to .json needle files; a TOML "
                         "instrument file has its own [noise] and calibration")
    return read_instrument_file(path).sensor


def read_peak_map(path: PathType) -> PeakMap:
    """The ``[peaks]`` section of an instrument file: which log column carries which
    (grating, core).

    Raises
    ------
    fbgfilter.io.ConfigError
        A bad file, or one without a ``[peaks]`` section.
    """
    parts = read_instrument_file(path)
    if parts.peak_map is None:
        raise ConfigError(f"{path}: no [peaks] section (the map of a peak log's columns to "
                          f"grating and core: peak_columns = [[...], ...])")
    return parts.peak_map


def write_instrument(path: PathType, sensor: Sensor, *, peak_map: PeakMap | None = None,
                     name: str = "") -> Path:
    """Write ``sensor`` as an instrument file that :func:`read_instrument` reads back to
    the same sensor (rod, stations, fiber or calibration with its covariance, noise,
    temperature state); floats at full precision.

    Parameters
    ----------
    path : str or path-like
        Destination ``.toml`` file (overwritten).
    sensor : Sensor
    peak_map : PeakMap, optional
        Written as ``[peaks]``; must have the sensor's (M, C).
    name : str
        The instrument's name (``[sensor] name``).

    Returns
    -------
    Path
        The file written.

    Notes
    -----
    The solver options (``sensor.options``) are numerical settings, not part of the
    instrument, and are not written. Angles are written in degrees (an angle that is not
    a round number of degrees can come back one or two ulps off).
    """
    lines = ["# fbgfilter instrument file (docs/file-formats.md). SI units unless the key",
             "# name says otherwise; the unit is the suffix of each key.", ""]
    lines += instrument_lines(sensor, peak_map=peak_map, name=name)
    out = Path(path)
    out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return out
