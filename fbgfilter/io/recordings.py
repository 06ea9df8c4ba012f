"""Recording files (CSV): a time series of curvatures or Bragg wavelengths per frame.

:func:`read_recording` / :func:`write_recording` — ``t, u1_0, u2_0, ...`` (1/m) or
``t, wl_0_0, wl_0_1, ...`` (nm), optionally with truth columns ``true_<name>``, as a
:class:`~fbgfilter.Recording`; :func:`classify_columns` gives the role of each header
column (also used by the live stream of :mod:`fbgfilter.live`). The format:
``docs/file-formats.md``.
"""

from __future__ import annotations

import csv
import io as _stdio
import re
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from types import MappingProxyType
from typing import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..recording import Recording
from ..sensor import Sensor
from .._validate import check_times as _check_times
from ._common import (CURVATURE_LIMIT, WAVELENGTH_RANGE_NM, FileFormatError, _fmt, _list,
                      read_text)

__all__ = ["RecordingColumns", "classify_columns", "read_recording", "write_recording"]

PathType = str | PathLike

_TIME_NAMES = ("t", "time", "time_s", "t_s")
_CURVATURE_RE = re.compile(r"^u([12])_(\d+)$")
_WAVELENGTH_RE = re.compile(r"^wl_(\d+)_(\d+)$")
_TRUTH_PREFIX = "true_"


def _read_table(path: PathType, what: str) -> tuple[list[str], list[list[str]], list[int]]:
    """Header (stripped names), data rows (cells) and their 1-based line numbers.

    Blank lines and lines starting with '#' are skipped; the delimiter is ',' unless
    the header has none and has ';' or tabs.
    """
    p = str(path)
    text = read_text(p)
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
                   level: str | None = None, *, sensor: Sensor | None = None) -> Recording:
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
    level : {"curvature", "wavelength"}, optional
        Which columns to read when a file holds both (the other set is ignored);
        inferred when not given.
    sensor : Sensor, optional
        The instrument of the recording: gives ``n_stations``, ``n_cores`` and
        ``level`` (which must then not be given) and is attached to the result; its
        rod's elastic range is checked (see Raises).

    Returns
    -------
    Recording
        ``sensor`` as given (else None); ``dropped`` and ``outlier`` are None (not
        known from a file); ``truth`` and ``truth_names`` from the ``true_*`` columns.

    Raises
    ------
    FileFormatError
        Empty file, header only, missing columns (named), duplicate columns, ragged or
        non-numeric rows, non-increasing or duplicate timestamps (with the line number),
        infinite values, implausible curvature (|u| ≥ ``CURVATURE_LIMIT`` = 1e4 1/m, a
        unit mistake) or wavelengths outside 800–1700 nm (with a hint when they look
        like pm or µm). With a ``sensor`` (a curvature recording), frames that bend a
        station beyond the rod's elastic range (:attr:`fbgfilter.Rod.max_curvature`)
        are kept and counted in ``warnings``: the estimators reject them.
    """
    p = str(path)
    if sensor is not None:
        if not isinstance(sensor, Sensor):
            raise TypeError(f"sensor must be a fbgfilter.Sensor, got {type(sensor).__name__}")
        if n_stations is not None or n_cores is not None or level is not None:
            raise ValueError("give a sensor or n_stations/n_cores/level, not both")
        n_stations, level = sensor.n_stations, sensor.level
        n_cores = sensor.n_channels if level == "wavelength" else None
    kind = level
    for name, v in (("n_stations", n_stations), ("n_cores", n_cores)):
        if v is not None and (isinstance(v, bool) or int(v) != v or v < 1):
            raise ValueError(f"{name} must be a positive integer, got {v!r}")
    if kind not in (None, "curvature", "wavelength"):
        raise ValueError(f"level must be None, 'curvature' or 'wavelength', got {kind!r}")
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
                                  f"wavelength (wl_*_*) columns; pass level='curvature' or "
                                  f"level='wavelength'")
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
        bad = finite & (np.abs(np.where(finite, flat, 0.0)) >= CURVATURE_LIMIT)
        if np.any(bad):
            i, k = np.argwhere(bad)[0]
            raise FileFormatError(
                f"{p}: line {line_no[i]}, column '{header[data_cols[k]]}': curvature "
                f"{_fmt(flat[i, k])} 1/m is implausible (|u| must be below "
                f"{_fmt(CURVATURE_LIMIT)} 1/m, a bend radius of 0.1 mm); curvature columns "
                f"must be in 1/m")
        if sensor is not None:
            # the rod's elastic range: such frames are data (the estimators reject and
            # count them), not a reason to refuse the file
            beyond = np.any(sensor.rod.beyond_elastic_range(data), axis=1)
            if np.any(beyond):
                i = int(np.flatnonzero(beyond)[0])
                warnings.append(
                    f"{int(beyond.sum())} frame(s) bend beyond the rod's elastic range "
                    f"(|u - u*| >= {_fmt(sensor.rod.max_curvature)} 1/m, a surface strain "
                    f"of {_fmt(100 * sensor.rod.strain_limit)} %; first on line "
                    f"{line_no[i]}): the estimators reject them")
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
    return Recording(times=times, data=data, level=kind, sensor=sensor, truth=truth,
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


def write_recording(path: PathType, times: ArrayLike | Recording,
                    curvature: ArrayLike | None = None, wavelengths: ArrayLike | None = None,
                    truth: ArrayLike | None = None,
                    truth_names: Sequence[str] | None = None) -> Path:
    """Write a recording CSV that :func:`read_recording` reads back exactly.

    ``write_recording(path, recording)`` writes a :class:`~fbgfilter.Recording` (its
    data at its level and its truth); the array form
    ``write_recording(path, times, curvature=..., wavelengths=..., truth=..., truth_names=...)``
    can also write both levels into one file.

    Columns: ``t``, then ``u1_<j>, u2_<j>`` per station (if ``curvature``), then
    ``wl_<j>_<k>`` per grating and core (if ``wavelengths``), then ``true_<name>``.
    NaN is written as ``nan``; floats with full precision.

    Parameters
    ----------
    path : str or path-like
    times : (T,) s, strictly increasing, or a Recording (then nothing else is given)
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
    if isinstance(times, Recording):
        rec = times
        if any(v is not None for v in (curvature, wavelengths, truth, truth_names)):
            raise ValueError("write_recording(path, recording) takes nothing else; the "
                             "recording holds its data and truth")
        key = "curvature" if rec.level == "curvature" else "wavelengths"
        names = rec.truth_names if rec.truth is not None else None
        return write_recording(path, rec.times, truth=rec.truth, truth_names=names,
                               **{key: rec.data})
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
