"""Estimate files: an :class:`~fbgfilter.EstimateSeries` as a readable CSV plus an
``.npz`` with the full covariances (the round-trip source).

One estimate row — its columns (:func:`estimate_columns`), values
(:func:`estimate_rows`) and text (:func:`format_estimate_row`) — is defined here once,
for :func:`write_estimates` and the live stream of :mod:`fbgfilter.live`. The format:
``docs/file-formats.md``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from os import PathLike
from pathlib import Path
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..estimate import EstimateSeries
from ..loads import LoadModel
from ..metrics import Z95, intervals95
from ..misfit import GoodnessOfFit
from ..process import ProcessModel
from ..sensor import Sensor
from ._common import FileFormatError, _fmt, _list

__all__ = ["estimate_columns", "estimate_rows", "estimate_row", "format_estimate_row", "write_estimates",
           "read_estimates", "read_process", "ESTIMATES_FORMAT_VERSION"]

PathType = str | PathLike

#: version of the estimates .npz layout
ESTIMATES_FORMAT_VERSION = 1


def estimate_columns(names: Sequence[str], load_model: LoadModel,
                     hypothesis_specs: Sequence[str] | None = None) -> list[str]:
    """Column names of an estimate row.

    ``t``, then ``<name>, <name>_std`` for every state name, then per load ``k``:
    ``load<k>_magnitude, load<k>_magnitude_lo95, load<k>_magnitude_hi95,
    load<k>_location, load<k>_location_lo95, load<k>_location_hi95``, then for a
    changing set of loads ``n_loads`` and ``p_<spec>`` per hypothesis, then ``nis`` and
    ``rejected``.

    Parameters
    ----------
    names : sequence of str, (n,)
        State names (θ names first, then e.g. "dT", "<name>.rate").
    load_model : LoadModel
        Padded to the largest hypothesis for a changing set.
    hypothesis_specs : sequence of str, optional
        The hypotheses of a changing set of loads (``fg.track(..., loads="auto")``).
    """
    cols = ["t"]
    for n in names:
        cols += [n, f"{n}_std"]
    for k in range(load_model.n_loads):
        cols += [f"load{k}_{q}{s}" for q in ("magnitude", "location")
                 for s in ("", "_lo95", "_hi95")]
    if hypothesis_specs is not None:
        cols += ["n_loads"] + [f"p_{h}" for h in hypothesis_specs]
    return cols + ["nis", "rejected"]


def estimate_rows(times: ArrayLike, mean: ArrayLike, cov: ArrayLike, nis: ArrayLike,
                  rejected: ArrayLike, load_model: LoadModel,
                  n_loads: ArrayLike | None = None,
                  hypothesis_probabilities: ArrayLike | None = None) -> NDArray[np.float64]:
    """The values of estimate rows, in the columns of :func:`estimate_columns`.

    Intervals are Gaussian, mean ± 1.96 std (delta method for the magnitude), the
    magnitude's clipped at 0 and the location's to [0, L]; an absent load's are NaN.

    Parameters
    ----------
    times : (T,) s
    mean : (T, n) state means
    cov : (T, n, n) state covariances
    nis : (T,) normalised innovation squared (NaN when none)
    rejected : (T,) bool
    load_model : LoadModel
        Of the first ``load_model.n_params`` state entries.
    n_loads : (T,) int, optional
        A changing set of loads: the loads present per frame (with
        ``hypothesis_probabilities``).
    hypothesis_probabilities : (T, H), optional
        A changing set of loads: the probability of each hypothesis per frame.

    Returns
    -------
    (T, 1 + 2 n + 6 K [+ 1 + H] + 2) array
        ``rejected`` as 0.0 / 1.0.
    """
    t = np.asarray(times, dtype=float)
    mu = np.asarray(mean, dtype=float)
    P = np.asarray(cov, dtype=float)
    std = np.sqrt(np.maximum(np.diagonal(P, axis1=1, axis2=2), 0.0))
    blocks = [t[:, None]]
    for i in range(mu.shape[1]):
        blocks += [mu[:, i:i + 1], std[:, i:i + 1]]
    lm = load_model
    if lm.n_loads:
        k_par = lm.n_params
        # an absent load's entries (a changing set) are NaN: zeros in its covariance
        # keep them out of the present loads' delta-method σ (its magnitude stays NaN)
        mag, mag_std = lm.magnitudes(mu[:, :k_par], np.nan_to_num(P[:, :k_par, :k_par]))
        loc_idx = lm.location_index()
        loc, loc_std = mu[:, loc_idx], std[:, loc_idx]
        mag_lo, mag_hi = intervals95(mag, mag_std, lower=0.0)
        loc_lo, loc_hi = intervals95(loc, loc_std, 0.0, lm.length)
        for k in range(lm.n_loads):
            blocks.append(np.column_stack([mag[:, k], mag_lo[:, k], mag_hi[:, k],
                                           loc[:, k], loc_lo[:, k], loc_hi[:, k]]))
    if (n_loads is None) != (hypothesis_probabilities is None):
        raise ValueError("give n_loads and hypothesis_probabilities together (a changing "
                         "set of loads) or neither")
    if n_loads is not None:
        blocks += [np.asarray(n_loads, dtype=float).reshape(-1, 1),
                   np.atleast_2d(np.asarray(hypothesis_probabilities, dtype=float))]
    blocks += [np.asarray(nis, dtype=float)[:, None],
               np.asarray(rejected, dtype=bool).astype(float)[:, None]]
    return np.hstack(blocks)


def _clipped(v: float, lower: float, upper: float) -> float:
    return v if v != v else min(max(v, lower), upper)  # NaN stays NaN (as np.clip)


@functools.lru_cache(maxsize=64)
def _row_blocks(load_model: LoadModel) -> tuple[tuple[int, int, int], ...]:
    """Per load: the θ indices (fx, fy, location) an estimate row reads."""
    return tuple((int(b.force[0]), int(b.force[1]), int(b.location))
                 for b in load_model.blocks)


def estimate_row(time: float, mean: NDArray[np.float64], cov: NDArray[np.float64],
                 nis: float, rejected: bool, load_model: LoadModel,
                 n_loads: int | None = None,
                 hypothesis_probabilities: Sequence[float] | None = None) -> list[float]:
    """One row of :func:`estimate_rows` for a single estimate — the same numbers, built
    on scalars (a stream writes one line per frame: about 10 µs instead of 130 µs of
    array calls for one row).

    Parameters
    ----------
    time : float, s
    mean : (n,) state mean
    cov : (n, n) state covariance
    nis : float (NaN when none)
    rejected : bool
    load_model : LoadModel
        Of the first ``load_model.n_params`` state entries.
    n_loads, hypothesis_probabilities : int and (H,), optional
        A changing set of loads (together or neither).

    Returns
    -------
    list of float
        In the columns of :func:`estimate_columns`; ``rejected`` as 0.0 / 1.0.
    """
    m = np.asarray(mean, dtype=float).tolist()
    P = np.asarray(cov, dtype=float).tolist()  # nested lists: scalar access is cheap
    # np.sqrt(np.maximum(diag, 0)): a negative variance 0, NaN stays NaN
    std = [math.sqrt(d) if d > 0.0 else (d if d != d else 0.0)
           for d in (P[i][i] for i in range(len(m)))]
    row = [float(time)]
    for v, sd in zip(m, std):
        row += [v, sd]
    L = float(load_model.length)
    for i, j, k in _row_blocks(load_model):
        fx, fy = m[i], m[j]
        norm = math.sqrt(fx * fx + fy * fy)
        if norm > 0:
            ux, uy = fx / norm, fy / norm
            pij = P[i][j] if P[i][j] == P[i][j] else 0.0
            pii = P[i][i] if P[i][i] == P[i][i] else 0.0
            pjj = P[j][j] if P[j][j] == P[j][j] else 0.0
            var = ux * (pii * ux + pij * uy) + uy * (pij * ux + pjj * uy)
        else:  # no force (or an absent load, NaN): no direction, as estimate_rows
            var = 0.0
        msd = math.sqrt(max(var, 0.0))
        loc, lsd = m[k], std[k]
        row += [norm, _clipped(norm - Z95 * msd, 0.0, math.inf),
                _clipped(norm + Z95 * msd, 0.0, math.inf),
                loc, _clipped(loc - Z95 * lsd, 0.0, L), _clipped(loc + Z95 * lsd, 0.0, L)]
    if (n_loads is None) != (hypothesis_probabilities is None):
        raise ValueError("give n_loads and hypothesis_probabilities together (a changing "
                         "set of loads) or neither")
    if n_loads is not None:
        row.append(float(n_loads))
        row += [float(q) for q in hypothesis_probabilities]
    row += [float(nis), 1.0 if rejected else 0.0]
    return row


def format_estimate_row(row: ArrayLike) -> str:
    """One CSV line (without the newline) of an estimate row of :func:`estimate_rows`:
    floats at full precision (``repr``), ``nan`` for NaN, ``rejected`` as 0 or 1."""
    values = row if isinstance(row, list) else np.asarray(row, dtype=float).tolist()
    cells = list(map(repr, values[:-1]))
    cells.append("1" if values[-1] else "0")
    return ",".join(cells)


def _npz_path(path: PathType) -> Path:
    return Path(path).with_suffix(".npz")


def write_estimates(path: PathType, series: EstimateSeries) -> tuple[Path, Path]:
    """Write an estimate series as CSV (for reading) and ``.npz`` (for round trips).

    The CSV has the columns of :func:`estimate_columns` (``t``, ``<name>, <name>_std``
    for every state name, per load its magnitude and location with 95 % intervals,
    ``nis`` and ``rejected`` 0/1), one row per frame as :func:`estimate_rows` computes
    it.

    The ``.npz`` next to it (same name, suffix ``.npz``) holds ``times`` (T,), ``mean``
    (T, n), ``cov`` (T, n, n), ``names`` (n,), ``load_spec``, ``rod_length`` (m),
    ``axial``, ``nis`` (T,), ``rejected`` (T,), ``log_likelihood`` and
    ``format_version``; with a goodness of fit (``series.fit``) also ``fit_<field>`` for
    every field of :class:`~fbgfilter.GoodnessOfFit` (``fit_chi2``, ``fit_dof``,
    ``fit_p_value``, ``fit_frames``, ``fit_implausible_frames``, ...), which the CSV's
    comment line repeats (``; fit chi2=... dof=... p_value=...``); when the series has a
    process model (the trackers' output), also
    ``process_kind``, ``process_density`` (n,) and the measurement noise covariance
    ``process_noise_cov`` (m, m) it was tuned with, which :func:`read_process` reads back
    (so a live session can start tuned). Other diagnostics are not stored.

    A changing set of loads (``fg.track(..., loads="auto")``, a series with ``present``)
    is padded to its largest hypothesis: absent loads' columns are ``nan``, and the CSV
    gains ``n_loads`` and ``p_<spec>`` (the probability of each hypothesis) before
    ``nis``; the ``.npz`` gains ``present`` (T, K), ``hypothesis_specs`` (H,) and
    ``hypothesis_probabilities`` (T, H).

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
    # a changing set of loads: the count and the hypothesis probabilities before
    # nis/rejected; absent loads' columns are nan
    specs = series.hypothesis_specs
    header = estimate_columns(names, lm, specs)
    table = estimate_rows(series.times, series.mean, series.cov, series.nis,
                          series.rejected, lm,
                          n_loads=None if specs is None else series.n_loads,
                          hypothesis_probabilities=None if specs is None
                          else series.hypothesis_probabilities)
    changing = {}
    if specs is not None:
        changing = {"hypothesis_specs": np.array(specs, dtype=str),
                    "hypothesis_probabilities": series.hypothesis_probabilities}
    if series.present is not None:
        changing["present"] = series.present
    out = Path(csv_path)
    with open(out, "w", encoding="utf-8", newline="") as fh:
        fh.write(f"# fbgfilter estimates (docs/file-formats.md): loads {lm.spec} on a "
                 f"{_fmt(lm.length)} m rod; full covariances in {npz_path.name}"
                 f"{fit_comment(series.fit)}\n")
        fh.write(",".join(header) + "\n")
        for row in table:
            fh.write(format_estimate_row(row) + "\n")
    extra = {}
    if series.process is not None:
        extra = {"process_kind": np.array(series.process.kind),
                 "process_density": np.asarray(series.process.spectral_density, float)}
        R = series.diagnostics.get("noise_cov")
        if R is not None:
            extra["process_noise_cov"] = np.asarray(R, dtype=float)
    np.savez(npz_path, format_version=np.int64(ESTIMATES_FORMAT_VERSION),
             times=series.times, mean=series.mean, cov=series.cov,
             names=np.array(names, dtype=str), load_spec=np.array(lm.spec),
             rod_length=np.float64(lm.length), axial=np.bool_(lm.axial),
             nis=series.nis, rejected=series.rejected,
             log_likelihood=np.float64(series.log_likelihood), **extra, **changing,
             **_fit_arrays(series.fit))
    return out, npz_path


#: the GoodnessOfFit fields stored in an estimates .npz (as ``fit_<field>``) and their
#: types
_FIT_FIELDS = {f.name: f.type for f in dataclasses.fields(GoodnessOfFit)}
_FIT_TYPES = {"float": float, "int": int, "bool": bool}


def fit_comment(fit: GoodnessOfFit | None) -> str:
    """The goodness of fit as the end of the CSV's comment line: ``; fit chi2=...
    dof=... p_value=... frames=... implausible_frames=... ...`` (every field of
    :class:`~fbgfilter.GoodnessOfFit`, ``name=value``), empty without a fit."""
    if fit is None:
        return ""
    cells = []
    for name in _FIT_FIELDS:
        v = getattr(fit, name)
        cells.append(f"{name}={repr(float(v)) if isinstance(v, float) else str(v).lower()}")
    return "; fit " + " ".join(cells)


def _fit_arrays(fit: GoodnessOfFit | None) -> dict:
    if fit is None:
        return {}
    return {f"fit_{name}": np.asarray(getattr(fit, name)) for name in _FIT_FIELDS}


def _fit_of(d: dict) -> GoodnessOfFit | None:
    """The GoodnessOfFit of an estimates .npz (None when it has none: a file written
    before the fit was stored, or a series without one)."""
    if "fit_chi2" not in d:
        return None
    values = {}
    for name, typ in _FIT_FIELDS.items():
        key = f"fit_{name}"
        if key not in d:
            raise ValueError(f"the goodness of fit lacks {key}")
        values[name] = _FIT_TYPES[str(typ)](d[key].item())
    return GoodnessOfFit(**values)


#: keys every estimates .npz has (a tracker's adds process_kind, process_density,
#: process_noise_cov)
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
        ``diagnostics`` is empty; ``fit`` the run's goodness of fit when the file has
        one.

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
    d = _load_npz(npz_path)
    try:
        lm = LoadModel.from_spec(str(d["load_spec"]), float(d["rod_length"]),
                                 axial=bool(d["axial"]))
        names = tuple(str(n) for n in d["names"])
        if names[: lm.n_params] != lm.names:
            raise ValueError(f"names {names[: lm.n_params]} do not start with the load "
                             f"model's {lm.names}")
        process = _process_of(d)
        specs = d.get("hypothesis_specs")
        return EstimateSeries(times=d["times"], mean=d["mean"], cov=d["cov"], names=names,
                              load_model=lm, nis=d["nis"], rejected=d["rejected"],
                              log_likelihood=float(d["log_likelihood"]), process=process,
                              fit=_fit_of(d), present=d.get("present"),
                              hypothesis_specs=None if specs is None
                              else tuple(str(h) for h in specs),
                              hypothesis_probabilities=d.get("hypothesis_probabilities"))
    except ValueError as err:
        raise FileFormatError(f"{npz_path}: {err}") from None


def _load_npz(npz_path: Path) -> dict:
    """The arrays of an estimates .npz (required keys checked, optional ones kept)."""
    try:
        with np.load(npz_path, allow_pickle=False) as z:
            missing = [k for k in _NPZ_KEYS if k not in z.files]
            if missing:
                raise FileFormatError(f"{npz_path}: not an fbgfilter estimates file (missing "
                                      f"{_list(missing)})")
            d = {k: z[k] for k in z.files}
    except (OSError, ValueError) as err:
        if isinstance(err, FileFormatError):
            raise
        raise FileFormatError(f"{npz_path}: not a readable .npz file ({err})") from None
    if int(d["format_version"]) != ESTIMATES_FORMAT_VERSION:
        raise FileFormatError(f"{npz_path}: format_version {int(d['format_version'])} is not "
                              f"supported (expected {ESTIMATES_FORMAT_VERSION})")
    return d


def _process_of(d: dict) -> ProcessModel | None:
    if "process_kind" not in d:
        return None
    return ProcessModel(str(d["process_kind"]), d["process_density"])


def read_process(path: PathType, *, sensor: Sensor | None = None,
                 loads: str | LoadModel | None = None, axial: bool | None = None
                 ) -> ProcessModel:
    """The process model a tracker chose and tuned, read back from its estimates file.

    ``fg.track(sensor, times, z, process=fg.read_process("run1.csv"))`` then starts tuned
    (no tuning); the CLI's ``--process-from FILE`` does the same.

    Parameters
    ----------
    path : str or path-like
        An estimates CSV or ``.npz`` written by :func:`write_estimates` from a tracker's
        series.
    sensor : Sensor, optional
        With it, the measurement noise the process was tuned for must equal the sensor's
        (a process tuned against another noise level weighs the data differently).
    loads : str or LoadModel, optional
        With it, the load model (spec and axial setting) must equal the one tuned for.
        A spec string without ``axial`` also matches a model tuned with some of its
        point loads axial (the choice of ``track(..., axial="auto")``).
    axial : bool, optional
        The axial setting to check (with a spec string in ``loads``): True every point
        load axial, False exactly the spec's.

    Returns
    -------
    ProcessModel

    Raises
    ------
    FileNotFoundError, FileFormatError
        No readable estimates file, or one without a process model (snapshot estimates).
    ValueError
        The process was tuned for other loads, another axial setting or another noise.
    """
    npz_path = _npz_path(path)
    if not npz_path.exists():
        raise FileNotFoundError(f"{npz_path}: not found (read_process reads the .npz that "
                                f"write_estimates writes next to the CSV)")
    d = _load_npz(npz_path)
    process = _process_of(d)
    if process is None:
        raise FileFormatError(f"{npz_path}: holds no process model (estimates of a tracker "
                              f"have one; snapshot estimates do not)")
    spec, tuned_axial = str(d["load_spec"]), bool(d["axial"])
    tuned = LoadModel.from_spec(spec, float(d["rod_length"]), axial=tuned_axial)
    if loads is not None:
        if isinstance(loads, LoadModel):
            want = loads
        else:
            want = LoadModel.from_spec(loads, float(d["rod_length"]), axial=bool(axial))
        want_spec, want_axial = want.spec, want.axial
        variant = (axial is None and not isinstance(loads, LoadModel)
                   and (want.n_point, want.n_dist) == (tuned.n_point, tuned.n_dist)
                   and tuned.n_axial >= want.n_axial)
        if (want.n_point, want.n_dist, want.n_axial) != \
                (tuned.n_point, tuned.n_dist, tuned.n_axial) and not variant:
            raise ValueError(f"{npz_path}: the process was tuned for loads {spec} "
                             f"(axial {tuned_axial}), this run uses {want_spec} (axial "
                             f"{want_axial}); tune again or use matching loads")
    if sensor is not None:
        R = d.get("process_noise_cov")
        if R is None:
            raise ValueError(f"{npz_path}: the file does not record the noise the process "
                             f"was tuned for; cannot check it against the sensor")
        lm = LoadModel.from_spec(spec, float(d["rod_length"]), axial=tuned_axial)
        mine = sensor.model(lm).noise_cov
        if mine is None or mine.shape != R.shape or not np.allclose(mine, R, rtol=1e-9,
                                                                    atol=0.0):
            raise ValueError(f"{npz_path}: the process was tuned for another measurement "
                             f"noise than this sensor's ({sensor.noise_name}); tune again")
    return process
