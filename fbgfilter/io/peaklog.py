"""Interrogator peak logs: one row per sample — a timestamp and the peak wavelength of
every grating in every channel — read into a wavelength-level
:class:`~fbgfilter.Recording`.

Which column is which (grating, core) is not taken from the column order or names but
from the instrument's peak map (the ``[peaks]`` section of an instrument file,
:class:`~fbgfilter.io.PeakMap`). The layout: ``docs/file-formats.md`` and
``docs/examples/peak_log.csv`` with ``docs/examples/needle_instrument.toml``.

Parsing is vectorised: after empty cells are filled with ``nan``, the rows are converted
in one :func:`numpy.loadtxt` call (numpy's C parser, correctly rounded, which also
checks that every row has the same width); a file with text columns outside the map has
its row widths counted with numpy and only the mapped columns converted; only a cell
that is not a number falls back to a row-by-row pass, which names its line and column.
"""

from __future__ import annotations

import csv
import io as _stdio
from os import PathLike
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..recording import Recording
from ..sensor import Sensor
from ._common import WAVELENGTH_RANGE_NM, FileFormatError, _fmt, _list, read_text
from .config import read_instrument_file
from .instrument_sections import PeakMap

__all__ = ["read_peak_log"]

PathType = str | PathLike


def _sensor_and_map(instrument: Any, peak_map: PeakMap | None) -> tuple[Sensor, PeakMap]:
    if isinstance(instrument, Sensor):
        if peak_map is None:
            raise ValueError("read_peak_log with a Sensor needs peak_map= (a "
                             "fbgfilter.io.PeakMap, e.g. fbgfilter.io.read_peak_map(file)); "
                             "or pass the instrument file, whose [peaks] section is the map")
        sensor = instrument
    elif isinstance(instrument, (str, PathLike)):
        parts = read_instrument_file(instrument)
        sensor = parts.sensor
        peak_map = peak_map if peak_map is not None else parts.peak_map
        if peak_map is None:
            raise ValueError(f"{instrument}: the instrument file has no [peaks] section "
                             f"(the map of the log's columns to grating and core); add one "
                             f"or pass peak_map=")
    else:
        raise TypeError(f"instrument must be an instrument file or a fbgfilter.Sensor, got "
                        f"{type(instrument).__name__}")
    if not isinstance(peak_map, PeakMap):
        raise TypeError(f"peak_map must be a fbgfilter.io.PeakMap, got "
                        f"{type(peak_map).__name__}")
    peak_map.check_sensor(sensor)
    return sensor, peak_map


def _fill_empty(body: str, d: str) -> str:
    """Every empty cell of a delimited block written as ``nan``."""
    dd = d + d
    fill = d + "nan" + d
    while dd in body:                      # twice covers runs of any length
        body = body.replace(dd, fill)
    if "\n" + d in body:
        body = body.replace("\n" + d, "\nnan" + d)
    if d + "\n" in body:
        body = body.replace(d + "\n", d + "nan\n")
    if body.startswith(d):
        body = "nan" + body
    if body.endswith(d):
        body = body + "nan"
    return body


def _cells_per_row(body: str, d: str, n_rows: int) -> NDArray[np.int64]:
    """Cells of each ``\\n``-separated row (delimiters + 1), counted vectorised."""
    b = np.frombuffer(body.encode("utf-8"), dtype=np.uint8)
    ends = np.append(np.flatnonzero(b == 10), b.size)
    before = np.searchsorted(np.flatnonzero(b == ord(d)), ends)   # delimiters before each end
    return (np.diff(before, prepend=0) + 1)[:n_rows]


def _slow_parse(p: str, rows: list[str], line_no: list[int], d: str, header: list[str],
                cols: list[int]) -> NDArray[np.float64]:
    """Row-by-row parse of the needed columns with exact error positions."""
    width = len(header)
    out = np.empty((len(rows), len(cols)))
    for i, cells in enumerate(csv.reader(_stdio.StringIO("\n".join(rows)), delimiter=d)):
        if len(cells) != width:
            raise FileFormatError(f"{p}: line {line_no[i]}: {len(cells)} cells but the "
                                  f"header has {width} columns")
        for k, j in enumerate(cols):
            cell = cells[j].strip()
            try:
                out[i, k] = float(cell) if cell else np.nan
            except ValueError:
                raise FileFormatError(f"{p}: line {line_no[i]}, column '{header[j]}': "
                                      f"'{cell}' is not a number") from None
    return out


def read_peak_log(path: PathType, instrument: Any, *, peak_map: PeakMap | None = None,
                  reference: ArrayLike | None = None) -> Recording:
    """Read an interrogator's wavelength peak log into a wavelength-level Recording.

    Parameters
    ----------
    path : str or path-like
        The log: a header line of column names, then one row per sample. ``,``
        separated (``;`` or a tab when the header has no comma); lines starting with
        ``#`` and blank lines are skipped; no quoted cells. Peak wavelengths in nm; an
        empty cell or ``nan`` is a missing peak.
    instrument : str, path-like or Sensor
        An instrument file with a ``[peaks]`` section (the sensor and the map), or a
        wavelength-level Sensor together with ``peak_map``.
    peak_map : PeakMap, optional
        Overrides (or, with a Sensor, gives) the map of log columns to (grating, core).
    reference : (M, C) array_like, optional
        Wavelengths (nm) subtracted from every sample: the data become wavelength shifts,
        the input of a calibration without reference wavelengths (``reference_nm`` all
        0). Required for such an instrument, refused otherwise.

    Returns
    -------
    Recording
        ``times`` (T,) s (the time column × ``time_scale_s``), ``data`` (T, M, C) nm in the
        sensor's (grating, core) order with NaN for missing peaks (a row without any peak
        is a dropped frame), ``sensor`` the instrument, ``warnings`` (ignored columns,
        missing peaks).

    Raises
    ------
    FileFormatError
        A mapped column missing from the log, a column named twice in the header, a row
        of another width, a cell that is not a number, timestamps that do not increase,
        or a wavelength outside 800-1700 nm (with its line and column).
    ValueError, TypeError
        A bad instrument, map or reference.
    """
    sensor, pm = _sensor_and_map(instrument, peak_map)
    M, C = sensor.frame_shape
    shifts_in = sensor.calibration is not None and not np.any(sensor.calibration.reference)
    if reference is not None:
        if not shifts_in:
            raise ValueError("reference= turns wavelengths into shifts for a calibration "
                             "without reference wavelengths; this instrument takes "
                             "wavelengths as they are (its fiber's or calibration's "
                             "reference is used)")
        ref = np.asarray(reference, dtype=float)
        if ref.shape != (M, C) or not np.all(np.isfinite(ref)):
            raise ValueError(f"reference must be finite wavelengths (nm) of shape ({M}, {C})")
    elif shifts_in:
        raise ValueError("the instrument's calibration has no reference wavelengths (its "
                         "input is wavelength shifts, nm) but a peak log holds wavelengths: "
                         "give reference= (M, C) nm, e.g. the mean of an unloaded stretch, "
                         "or add reference_nm to its [[calibration.station]] tables")
    p = str(path)
    text = read_text(p)
    if "\r" in text:
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    # header: the first line that is neither blank nor a comment
    start, n_line = 0, 1
    while True:
        end = text.find("\n", start)
        line = text[start:] if end < 0 else text[start:end]
        if line.strip() and not line.lstrip().startswith("#"):
            break
        if end < 0:
            raise FileFormatError(f"{p}: the file is empty (expected a header line with the "
                                  f"time column '{pm.time_column}' and the peak columns)")
        start, n_line = end + 1, n_line + 1
    header_line, header_no = line, n_line
    body = "" if end < 0 else text[end + 1:]
    d = "," if "," in header_line else ";" if ";" in header_line else \
        "\t" if "\t" in header_line else ","
    header = [h.strip() for h in header_line.split(d)]
    index: dict[str, int] = {}
    for j, name in enumerate(header):
        key = name.lower()
        if key and key in index:
            raise FileFormatError(f"{p}: line {header_no}: column '{name}' appears twice in "
                                  f"the header (columns {index[key] + 1} and {j + 1})")
        index[key] = j
    wanted = [pm.time_column] + [name for row in pm.columns for name in row]
    missing = [n for n in wanted if n.lower() not in index]
    if missing:
        raise FileFormatError(f"{p}: the peak map names column(s) {_list(missing)} that the "
                              f"log does not have (its columns: {_list(header)})")
    cols = [index[n.lower()] for n in wanted]
    used = set(cols)
    extra = [header[j] for j in range(len(header)) if j not in used]
    # data rows: one vectorised conversion; a row-by-row pass only to name a bad cell
    body = body.rstrip("\n")
    if not body.strip():
        raise FileFormatError(f"{p}: the file has a header but no data rows")
    first_line = header_no + 1
    rows: list[str] | None = None
    line_no = None                       # row i is on line first_line + i
    if "#" in body or "\n\n" in body or not body.split("\n", 1)[0].strip():
        pairs = [(first_line + i, ln) for i, ln in enumerate(body.split("\n"))
                 if ln.strip() and not ln.lstrip().startswith("#")]
        line_no = [n for n, _ in pairs]
        rows = [ln for _, ln in pairs]
        body = "\n".join(rows)
    n_rows = len(rows) if rows is not None else body.count("\n") + 1
    width = len(header)
    # (numpy's parser reads a bytes stream faster than a text one)
    filled = _fill_empty(body, d).encode("utf-8")
    try:
        # all columns numeric: loadtxt itself refuses rows of different widths
        values = np.loadtxt(_stdio.BytesIO(filled), delimiter=d, ndmin=2, comments=None,
                            dtype=float, encoding="utf-8")
        if values.shape != (n_rows, width):
            raise ValueError("not the header's width")
        values = values[:, cols]
    except ValueError:
        cells = _cells_per_row(body, d, n_rows)
        if np.any(cells != width):
            i = int(np.flatnonzero(cells != width)[0])
            n = line_no[i] if line_no is not None else first_line + i
            raise FileFormatError(f"{p}: line {n}: {cells[i]} cells but the header (line "
                                  f"{header_no}) has {width} columns") from None
        try:                             # text columns outside the map are not converted
            values = np.loadtxt(_stdio.BytesIO(filled), delimiter=d, usecols=cols,
                                ndmin=2, comments=None, dtype=float, encoding="utf-8")
        except ValueError:
            if rows is None:
                rows = body.split("\n")
            if line_no is None:
                line_no = list(range(first_line, first_line + n_rows))
            values = _slow_parse(p, rows, line_no, d, header, cols)

    def where(i: int) -> int:
        return line_no[i] if line_no is not None else first_line + i

    t = values[:, 0]
    if np.isnan(t).any():
        i = int(np.flatnonzero(np.isnan(t))[0])
        raise FileFormatError(f"{p}: line {where(i)}, column '{pm.time_column}': no "
                              f"timestamp")
    times = t * pm.time_scale_s
    if times.size > 1:
        step = np.diff(times)
        if np.any(step <= 0):
            i = int(np.flatnonzero(step <= 0)[0]) + 1
            raise FileFormatError(f"{p}: line {where(i)}: timestamp {_fmt(t[i])} after "
                                  f"{_fmt(t[i - 1])} on line {where(i - 1)}; timestamps "
                                  f"must be strictly increasing")
    peaks = values[:, 1:]
    lo, hi = WAVELENGTH_RANGE_NM
    bad = np.isinf(peaks) | (peaks < lo) | (peaks > hi)      # NaN compares False
    if bad.any():
        i, k = (int(v[0]) for v in np.nonzero(bad))
        v = peaks[i, k]
        hint = ("; it looks like pm (divide by 1000)" if lo <= v / 1e3 <= hi else
                "; it looks like µm (multiply by 1000)" if lo <= v * 1e3 <= hi else "")
        raise FileFormatError(f"{p}: line {where(i)}, column '{wanted[k + 1]}': wavelength "
                              f"{_fmt(v)} nm is outside the plausible range {_fmt(lo)}-"
                              f"{_fmt(hi)} nm{hint}")
    data = peaks.reshape(n_rows, M, C)
    if reference is not None:
        data = data - ref
    notes = []
    if extra:
        notes.append(f"ignored column(s) not in the peak map: {_list(extra)}")
    n_nan = int(np.isnan(peaks).sum())
    if n_nan:
        dropped = int(np.isnan(peaks).all(axis=1).sum())
        notes.append(f"{n_nan} missing peak(s) (NaN), {dropped} row(s) without any peak "
                     f"(dropped frames)")
    return Recording(times=times, data=data, level="wavelength", sensor=sensor,
                     warnings=tuple(notes))
