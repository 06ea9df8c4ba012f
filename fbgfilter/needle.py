"""Needle-parameter JSON files of the public ``python-needle-shape-sensing`` package.

That package describes an FBG needle in one JSON file; :func:`read_needle_json` turns it
into a :class:`~fbgfilter.Sensor` (wavelength level, with a per-station
:class:`~fbgfilter.Calibration`), so a needle calibrated on that package's jig is used
here without re-calibration. The keys read (units as that package uses them):

=========================  ==================================================================
``"serial number"``        the needle's name (kept for messages)
``"length"``               needle length, mm
``"diameter"``             outer diameter, mm
``"Emod"``                 Young's modulus, MPa (N/mm²)
``"pratio"``               Poisson's ratio
``"# channels"``           C, FBG channels (cores or single-core fibres) per active area
``"# active areas"``       number of active areas (grating stations)
``"Sensor Locations"``     {"1": s₁, "2": s₂, ...}: arc length of each active area, mm from
                           the base (the clamped end)
``"Calibration Matrices"`` {"<location>": 2 × k matrix}: compensated wavelength shifts (nm)
                           of the k outer channels → curvature (1/m)
``"Central Core CH"``      optional, 1-based channel number of a centre core
``"Reference Wavelengths"`` optional: a flat list of C × (active areas) values in the
                           package's signal order (channel-major: CH1|AA1, CH1|AA2, ...,
                           CH2|AA1, ...), or {"<location>": [C values]}, nm
=========================  ==================================================================

``"weights"`` (the package's per-station weights in its shape optimiser) is not used.

How a frame becomes curvature (the package's default processing):

1. shift = wavelengths − reference (nm); without reference wavelengths in the file, the
   sensor's input **is** the shifts (reference 0);
2. temperature compensation per active area: the centre core channel (if any) is removed
   and the mean over the k outer channels is subtracted from each of them
   (``compensation="mean"``, the default); ``compensation="central"`` subtracts the centre
   core's shift instead (that package's ``MCFNeedle`` processing);
3. curvature (κx, κy) = matrix · compensated shifts. Their x and y are the needle's body
   axes; fbgfilter identifies them with d1 and d2: (u1, u2) = (κx, κy), so the needle's
   x axis must be the body axis d1 of docs/conventions.md (rotate the frame with the
   ``angular_offset`` of the fiber otherwise).

The three steps are one linear map per station, stored as the calibration's gain
(2 × C): the compensation matrix folded into the calibration matrix; the propagated
curvature covariance follows from it exactly.

Frame layout in fbgfilter: one frame is (M, C) — row j the j-th active area in order of
**increasing arc length from the base** (the file's AA numbers may run from the tip),
column c the package's channel c + 1.
"""

from __future__ import annotations

import json
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .fiber import Calibration
from .rod import Rod
from .sensor import Sensor

__all__ = ["read_needle_json", "needle_gain", "NeedleFileError"]

_MM = 1e-3
_MPA = 1e6
_REQUIRED = ("length", "diameter", "Emod", "# channels", "# active areas",
             "Sensor Locations")


class NeedleFileError(ValueError):
    """A needle-parameter file that cannot be read or contradicts itself."""


def _number(doc: dict, key: str, where: str, positive: bool = True) -> float:
    value = doc[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise NeedleFileError(f"{where}: {key!r} must be a number, got {value!r}")
    x = float(value)
    if not np.isfinite(x) or (positive and x <= 0):
        raise NeedleFileError(f"{where}: {key!r} must be positive and finite, got {value!r}")
    return x


def _count(doc: dict, key: str, where: str) -> int:
    value = doc[key]
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise NeedleFileError(f"{where}: {key!r} must be a whole number ≥ 1, got {value!r}")
    return int(value)


def needle_gain(matrix: NDArray[np.float64], n_channels: int, central: int | None,
                compensation: str = "mean") -> NDArray[np.float64]:
    """One station's gain (2, C): the calibration matrix (2, k) applied after the
    temperature compensation of the module docstring (``central`` 0-based or None)."""
    outer = [c for c in range(n_channels) if c != central]
    k = len(outer)
    if matrix.shape != (2, k):
        raise ValueError(f"calibration matrix must be 2 × {k} (the outer channels), got "
                         f"{matrix.shape[0]} × {matrix.shape[1]}")
    T = np.zeros((k, n_channels))
    if compensation == "mean":
        for i, c in enumerate(outer):
            T[i, outer] = -1.0 / k
            T[i, c] += 1.0
    elif compensation == "central":
        if central is None:
            raise ValueError("compensation='central' needs a centre core "
                             "(\"Central Core CH\")")
        for i, c in enumerate(outer):
            T[i, c] = 1.0
            T[i, central] = -1.0
    else:
        raise ValueError(f"compensation must be 'mean' or 'central', got {compensation!r}")
    return matrix @ T


def _location_key(key: str, locations_mm: NDArray[np.float64], where: str, what: str) -> int:
    try:
        x = float(key)
    except ValueError:
        raise NeedleFileError(f"{where}: {what} key {key!r} is not a sensor location "
                              f"(mm)") from None
    hit = np.flatnonzero(np.isclose(locations_mm, x, rtol=0, atol=1e-6))
    if hit.size != 1:
        raise NeedleFileError(f"{where}: {what} key {key!r} matches no entry of "
                              f"'Sensor Locations' {sorted(locations_mm.tolist())}")
    return int(hit[0])


def read_needle_json(path: str | PathLike, *, noise_pm: Any = None,
                     compensation: str = "mean") -> Sensor:
    """Read a ``python-needle-shape-sensing`` needle file into a Sensor.

    Parameters
    ----------
    path : str or PathLike
        The JSON file.
    noise_pm : float or array_like, optional
        Wavelength noise, pm (the file has none; ``None`` = unknown).
    compensation : {"mean", "central"}
        Temperature compensation (module docstring).

    Returns
    -------
    Sensor
        Wavelength level with a Calibration when the file has calibration matrices
        (frames (M, C) of wavelengths, or of shifts without reference wavelengths);
        curvature level (rod and stations only) when it has none.

    Raises
    ------
    NeedleFileError
        Unreadable JSON, a missing or ill-typed key, or a file that contradicts itself
        (sensor locations beyond the needle, counts that disagree, matrices of the wrong
        size or for unknown locations).
    """
    p = Path(path)
    where = str(p)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except OSError as err:
        raise NeedleFileError(f"{where}: cannot read ({err.strerror})") from None
    except json.JSONDecodeError as err:
        raise NeedleFileError(f"{where}: not valid JSON (line {err.lineno}, column "
                              f"{err.colno}: {err.msg})") from None
    if not isinstance(doc, dict):
        raise NeedleFileError(f"{where}: the top level must be a JSON object")
    missing = [k for k in _REQUIRED if k not in doc]
    if missing:
        raise NeedleFileError(f"{where}: missing key(s) {missing} of a needle-parameter file")
    length_mm = _number(doc, "length", where)
    diameter_mm = _number(doc, "diameter", where)
    emod = _number(doc, "Emod", where)
    pratio = _number(doc, "pratio", where, positive=False) if "pratio" in doc else 0.33
    n_ch = _count(doc, "# channels", where)
    n_aa = _count(doc, "# active areas", where)
    locs = doc["Sensor Locations"]
    if not isinstance(locs, dict) or not locs:
        raise NeedleFileError(f"{where}: 'Sensor Locations' must be an object "
                              f"{{\"1\": mm, ...}}")
    try:
        order = sorted(locs, key=lambda k: int(k))
    except ValueError:
        raise NeedleFileError(f"{where}: 'Sensor Locations' keys must be active-area "
                              f"numbers \"1\", \"2\", ...") from None
    loc_mm = np.array([_number(locs, k, f"{where}: 'Sensor Locations'", positive=False)
                       for k in order])
    if loc_mm.size != n_aa:
        raise NeedleFileError(f"{where}: '# active areas' is {n_aa} but 'Sensor Locations' "
                              f"lists {loc_mm.size}")
    if np.any(loc_mm < 0) or np.any(loc_mm > length_mm):
        raise NeedleFileError(
            f"{where}: the file contradicts itself: the needle is {length_mm:g} mm long "
            f"but its sensor locations lie at {loc_mm.min():g}-{loc_mm.max():g} mm from "
            f"the base; correct 'length' or 'Sensor Locations'")
    if np.unique(loc_mm).size != loc_mm.size:
        raise NeedleFileError(f"{where}: two active areas share a location")
    central = None
    if "Central Core CH" in doc:
        cc = doc["Central Core CH"]
        if isinstance(cc, bool) or not isinstance(cc, int) or not 1 <= cc <= n_ch:
            raise NeedleFileError(f"{where}: 'Central Core CH' must be a channel number in "
                                  f"1..{n_ch}, got {cc!r}")
        central = cc - 1
    try:
        rod = Rod(length=length_mm * _MM, diameter=diameter_mm * _MM,
                  youngs_modulus=emod * _MPA, poisson_ratio=pratio)
    except ValueError as err:
        raise NeedleFileError(f"{where}: {err}") from None
    rows = np.argsort(loc_mm, kind="stable")      # frame rows: increasing arc length
    stations = loc_mm[rows] * _MM
    mats = doc.get("Calibration Matrices")
    if not mats:
        return Sensor(rod, stations)
    if not isinstance(mats, dict):
        raise NeedleFileError(f"{where}: 'Calibration Matrices' must be an object keyed by "
                              f"sensor location")
    gain = np.full((n_aa, 2, n_ch), np.nan)
    for key, m in mats.items():
        aa = _location_key(key, loc_mm, where, "'Calibration Matrices'")
        try:
            mat = np.asarray(m, dtype=float)
            if mat.ndim != 2:
                raise ValueError(f"must be a 2 × k matrix, got shape {mat.shape}")
            gain[aa] = needle_gain(mat, n_ch, central, compensation)
        except (TypeError, ValueError) as err:
            raise NeedleFileError(f"{where}: 'Calibration Matrices' {key!r}: {err}") from None
    if np.isnan(gain).any():
        lack = [f"{loc_mm[i]:g}" for i in range(n_aa) if np.isnan(gain[i]).any()]
        raise NeedleFileError(f"{where}: no calibration matrix for the sensor location(s) "
                              f"{lack} mm")
    reference = _reference(doc, loc_mm, n_ch, where)
    cal = Calibration(gain=gain[rows], offset=np.zeros((n_aa, 2)),
                      residual_std=np.full((n_aa, 2), np.nan), reference=reference[rows])
    return Sensor(rod, stations, calibration=cal, noise_pm=noise_pm)


def _reference(doc: dict, loc_mm: NDArray[np.float64], n_ch: int, where: str
               ) -> NDArray[np.float64]:
    """Reference wavelengths (n_aa, C) in the file's AA order; zeros without any."""
    n_aa = loc_mm.size
    ref = doc.get("Reference Wavelengths")
    if ref is None:
        return np.zeros((n_aa, n_ch))
    if isinstance(ref, dict):
        out = np.full((n_aa, n_ch), np.nan)
        for key, values in ref.items():
            aa = _location_key(key, loc_mm, where, "'Reference Wavelengths'")
            v = np.asarray(values, dtype=float)
            if v.shape != (n_ch,):
                raise NeedleFileError(f"{where}: 'Reference Wavelengths' {key!r} must list "
                                      f"{n_ch} values")
            out[aa] = v
        if np.isnan(out).any():
            raise NeedleFileError(f"{where}: 'Reference Wavelengths' lacks some sensor "
                                  f"locations")
    else:
        v = np.asarray(ref, dtype=float)
        if v.shape != (n_ch * n_aa,):
            raise NeedleFileError(f"{where}: 'Reference Wavelengths' must list C × active "
                                  f"areas = {n_ch * n_aa} values (CH1|AA1, CH1|AA2, ...), "
                                  f"got {v.size}")
        out = v.reshape(n_ch, n_aa).T            # channel-major -> (AA, CH)
    if not np.all(np.isfinite(out)) or np.any(out <= 0):
        raise NeedleFileError(f"{where}: 'Reference Wavelengths' must be positive, finite "
                              f"wavelengths in nm")
    return out
