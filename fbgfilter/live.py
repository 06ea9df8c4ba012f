"""Online estimation of a stream of frames: one CSV line in, one estimate line out.

The stream has the columns of a recording (``docs/file-formats.md``, named as
:func:`fbgfilter.io.classify_columns` reads them): a header line (``t,u1_0,u2_0,...`` or
``t,wl_0_0,wl_0_1,...``; other columns, e.g. ``true_*``, are ignored) followed by one
line per frame. Lines starting with ``#`` and blank lines are skipped. Three pieces,
each usable alone:

* :class:`FrameFormat` maps a header to the measurement layout and parses one line into
  ``(t, z)`` — ``z`` the 1-D measurement vector of :class:`~fbgfilter.MeasurementModel`
  (NaN for an empty cell) — or raises :class:`FrameError` with a one-line reason;
  :func:`header_level` tells from a header whether the stream is at curvature or
  wavelength level;
* :class:`LiveEstimator` runs an online tracker (``ekf``, ``iekf``, ``ukf``, ``isam2``,
  ``fixed-lag``) for a :class:`~fbgfilter.Sensor` (which holds the noise) frame by
  frame. It starts from the snapshot estimate of the first usable
  frame (as :func:`fbgfilter.estimators.tracking.track`). The process noise is either tuned
  on the first ``warmup`` frames (held back, then all emitted at once) exactly as ``track``
  tunes it, or, with ``warmup=0``, the rod-scale default for a ``timescale``;
  :meth:`LiveEstimator.offline_tracker` builds the identical tracker for an offline
  ``run`` over the same data (the reference the live output must reproduce);
* :func:`run_stream` drives the two over an iterable of lines, writes the header and one
  estimate line per frame to a text stream (flushed per line) and reports malformed
  lines on an error stream without stopping; given a function of the level instead of
  an estimator, it builds the estimator for the level the stream's header names.
  :func:`socket_lines` turns a TCP connection into such an iterable, with timeouts: a
  silent or dropped connection ends the stream with :class:`StreamError`, never a hang.

The estimate lines are the rows of the estimates CSV of
:func:`fbgfilter.io.write_estimates`, written by the same code
(:func:`fbgfilter.io.estimate_columns`, :func:`fbgfilter.io.estimate_rows`): ``t``, every
state entry and its standard deviation, per load its magnitude and location with 95 %
intervals, ``nis`` and ``rejected`` (0/1).
"""

from __future__ import annotations

import functools
import math
import re
import socket
import time as _time
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Iterator, Sequence, TextIO

import numpy as np
from numpy.typing import NDArray

from .estimate import Estimate
from .io.estimates import estimate_columns, estimate_row, format_estimate_row
from .io.recordings import RecordingColumns, classify_columns
from .loads import LoadModel
from .sensor import Sensor

__all__ = [
    "ONLINE_METHODS",
    "FrameError",
    "StreamError",
    "FrameFormat",
    "header_level",
    "LiveEstimator",
    "StreamSummary",
    "format_estimate",
    "run_stream",
    "socket_lines",
    "connect",
    "listen",
]

#: trackers with an online ``step``
ONLINE_METHODS = ("ekf", "iekf", "ukf", "isam2", "fixed-lag")
#: default seconds without data after which a socket stream is given up
DEFAULT_TIMEOUT = 10.0
#: synthetic frames :meth:`LiveEstimator.warm_up` estimates: beyond the Kalman trackers'
#: first five (settling) updates, ``estimators.kalman.BROAD_FRAMES``, whose later plain
#: frames call compiled functions of their own (the UKF's lean frame)
WARM_UP_FRAMES = 8


class FrameError(ValueError):
    """A line of the stream that is not a valid frame (one-line message)."""


class StreamError(OSError):
    """The stream itself failed: timeout, connection refused or lost (one-line message)."""


# =========================================================================== parsing
def _header_columns(header: str | Sequence[str]) -> tuple[list[str], str, RecordingColumns]:
    """Names, separator and column roles of a header line (or list of names)."""
    if isinstance(header, str):
        sep = "," if "," in header or (";" not in header and "\t" not in header) \
            else (";" if ";" in header else "\t")
        names = [h.strip() for h in header.strip().split(sep)]
    else:
        sep = ","
        names = [str(h).strip() for h in header]
    try:
        columns = classify_columns(names)
    except ValueError as e:
        raise FrameError(f"header: {e}") from None
    return names, sep, columns


def _kind_of(columns: RecordingColumns) -> str:
    if columns.curvature and columns.wavelength:
        raise FrameError("header: both curvature (u1_*, u2_*) and wavelength (wl_*_*) "
                         "columns; send one kind")
    if not columns.curvature and not columns.wavelength:
        raise FrameError("header: no measurement columns (expected u1_0, u2_0, ... in "
                         "1/m or wl_0_0, wl_0_1, ... in nm)")
    return "curvature" if columns.curvature else "wavelength"


def header_level(header: str | Sequence[str]) -> str:
    """The measurement level a header line names: its curvature or wavelength columns.

    Parameters
    ----------
    header : str or sequence of str
        E.g. ``"t,u1_0,u2_0,..."`` (-> "curvature") or ``"t,wl_0_0,wl_0_1,..."``
        (-> "wavelength"); the names of :func:`fbgfilter.io.classify_columns`.

    Returns
    -------
    str
        "curvature" or "wavelength".

    Raises
    ------
    FrameError
        No measurement columns, both kinds, or duplicate columns. Whether the columns
        fit a configuration is checked by :meth:`FrameFormat.from_header`.
    """
    return _kind_of(_header_columns(header)[2])


@dataclass(frozen=True)
class FrameFormat:
    """Where the time and each measurement row sit in a line of the stream.

    Attributes
    ----------
    kind : "curvature" or "wavelength"
    n_columns : int
        Cells per line.
    time_column : int
    columns : tuple of int
        Cell index of each measurement row, in ``MeasurementModel`` order (station-major:
        u1_0, u2_0, u1_1, ... or wl_0_0, wl_0_1, ...).
    separator : str
    """

    kind: str
    n_columns: int
    time_column: int
    columns: tuple[int, ...]
    separator: str = ","

    @functools.cached_property
    def _index(self) -> "slice | NDArray[np.int64]":
        """``columns`` as an index array (a slice where they are consecutive)."""
        c = np.asarray(self.columns, dtype=np.int64)
        if c.size and np.array_equal(c, np.arange(c[0], c[0] + c.size)):
            return slice(int(c[0]), int(c[0]) + c.size)
        return c

    @classmethod
    def from_header(cls, header: str | Sequence[str], *, n_stations: int,
                    n_cores: int | None = None) -> "FrameFormat":
        """Read the column layout from a header line (or a list of column names).

        Parameters
        ----------
        header : str or sequence of str
            E.g. ``"t,u1_0,u2_0,u1_1,u2_1"``; names are matched without case and spaces,
            in any order; ``true_*`` and unknown columns are ignored.
        n_stations : int
            Stations M of the configuration: the header must have exactly these.
        n_cores : int, optional
            Cores C of the fiber, for a wavelength stream.

        Raises
        ------
        FrameError
            No time column, missing or extra measurement columns, both kinds, duplicates.
        """
        names, sep, columns = _header_columns(header)
        if columns.time is None:
            raise FrameError(f"header: no time column 't' (seconds) in "
                             f"'{','.join(names)[:80]}'")
        kind = _kind_of(columns)
        time_col = columns.time
        found = columns.curvature if kind == "curvature" else columns.wavelength
        if kind == "curvature":
            expected = [(i, c) for i in range(n_stations) for c in range(2)]
            name = lambda i, c: f"u{c + 1}_{i}"  # noqa: E731
        else:
            if n_cores is None:
                raise FrameError("header: wavelength columns (wl_*_*), but the estimator "
                                 "works at curvature level (u1_*, u2_* columns)")
            expected = [(i, c) for i in range(n_stations) for c in range(n_cores)]
            name = lambda i, c: f"wl_{i}_{c}"  # noqa: E731
        missing = [name(i, c) for i, c in expected if (i, c) not in found]
        extra = sorted(set(found) - set(expected))
        if missing or extra:
            what = []
            if missing:
                what.append(f"missing {', '.join(missing[:6])}"
                            + (f" ... ({len(missing)} in all)" if len(missing) > 6 else ""))
            if extra:
                what.append(f"unexpected {', '.join(name(*e) for e in extra[:6])}")
            shape = f"{n_stations} stations" + (f" x {n_cores} cores"
                                                 if kind == "wavelength" else "")
            raise FrameError(f"header: {'; '.join(what)} (the configuration has {shape})")
        return cls(kind=kind, n_columns=len(names), time_column=time_col,
                   columns=tuple(found[e] for e in expected), separator=sep)

    @classmethod
    def for_sensor(cls, header: str | Sequence[str], sensor: Sensor) -> "FrameFormat":
        """:meth:`from_header` with the stations (and cores, at wavelength level) of
        ``sensor``; a header of the other level raises :class:`FrameError`."""
        n_cores = sensor.n_channels if sensor.level == "wavelength" else None
        return cls.from_header(header, n_stations=sensor.n_stations, n_cores=n_cores)

    def parse(self, line: str) -> tuple[float, NDArray[np.float64]]:
        """One data line -> (t s, z (m,)); an empty or ``nan`` cell is a missing value.

        Raises
        ------
        FrameError
            Wrong number of cells, a cell that is not a number, infinite values, or a
            time that is missing or not finite.
        """
        cells = line.rstrip("\r\n").split(self.separator)
        if len(cells) != self.n_columns:
            raise FrameError(f"{len(cells)} cells, expected {self.n_columns}")
        try:  # fast path: every cell a number (no empty cell, no text column)
            values = np.array(cells, dtype=float)
        except ValueError:
            values = None
        if values is not None:
            t = float(values[self.time_column])
            if not math.isfinite(t):
                raise FrameError("time is not finite")
            z = values[self._index]
            # one dot product finds NaN or inf (or overflows: then the test below);
            # NaN (a missing value) is allowed, inf is not
            if not math.isfinite(float(z @ z)) and np.isinf(z).any():
                raise FrameError("infinite value (use an empty cell for a missing grating)")
            return t, z
        try:
            t = float(cells[self.time_column])
        except ValueError:
            raise FrameError(f"time '{cells[self.time_column].strip()[:20]}' is not a "
                             f"number") from None
        if not math.isfinite(t):
            raise FrameError("time is not finite")
        z = np.empty(len(self.columns))
        for r, j in enumerate(self.columns):
            c = cells[j].strip()
            if not c:
                z[r] = np.nan
                continue
            try:
                z[r] = float(c)
            except ValueError:
                raise FrameError(f"cell {j + 1}: '{c[:20]}' is not a number") from None
        if np.any(np.isinf(z)):
            raise FrameError("infinite value (use an empty cell for a missing grating)")
        return t, z


# =========================================================================== output
def format_estimate(est: Estimate) -> str:
    """One CSV line for an estimate: the row :func:`fbgfilter.io.write_estimates` writes
    for it (columns :func:`fbgfilter.io.estimate_columns`), with ``nis`` and
    ``rejected`` from its diagnostics."""
    d = est.diagnostics
    return format_estimate_row(estimate_row(float(est.time), est.mean, est.cov,
                                            float(d.get("nis", np.nan)),
                                            bool(d.get("rejected", False)), est.load_model))


# =========================================================================== estimator
class LiveEstimator:
    """An online tracker fed one frame at a time.

    Parameters
    ----------
    sensor : Sensor
        The instrument, with its noise (curvature level: ``noise_std`` 1/m; wavelength
        level: ``noise_pm`` pm, and ``temperature`` for a dT state).
    method : str
        One of ``ONLINE_METHODS``.
    loads : str or LoadModel
        The load model ("point:1", ...), or "auto": a changing set of loads — the bank
        of :func:`~fbgfilter.estimators.tracking.make_multiple_model_tracker` over
        ``hypotheses`` steps online (methods ekf, iekf, ukf; each hypothesis with the
        rod-scale process noise over ``timescale``, so ``warmup`` must be 0), and each
        estimate is written padded to the largest hypothesis with ``n_loads`` and
        ``p_<spec>`` columns, as ``fg.track(..., loads="auto")`` is.
    hypotheses : sequence of str, optional
        With ``loads="auto"``: the load hypotheses (default: those of ``fg.track``,
        :data:`~fbgfilter.estimators.multiple_model.DEFAULT_HYPOTHESES`).
    process : {"random_walk", "constant_velocity"} or ProcessModel
        The motion model; a ProcessModel (e.g. ``fg.read_process("run1.csv")``, chosen
        and tuned on an earlier recording) is used as it is, and the session starts
        tuned (``warmup`` must then be 0).
    warmup : int
        Frames held back to tune the process noise as
        :func:`~fbgfilter.estimators.tracking.track` does (``tune_frames``); 0: no
        tuning, the rod-scale default over ``timescale``. The held-back frames are
        then filtered and emitted together.
    timescale : float
        With ``warmup=0``: the process noise lets every component wander by 10 % of its
        rod scale over this many seconds.
    lag : float
        Smoother lag of "fixed-lag", s (its online output is the filtered estimate).
    tracker_kwargs
        Passed to the tracker.
    """

    def __init__(self, sensor: Sensor, method: str = "ukf", *,
                 loads: str | LoadModel = "point:1", process: str = "random_walk",
                 warmup: int = 0, timescale: float = 1.0, lag: float = 0.1,
                 hypotheses: Sequence[str] | None = None, **tracker_kwargs: Any) -> None:
        if not isinstance(sensor, Sensor):
            raise TypeError(f"LiveEstimator takes a fbgfilter.Sensor first, got "
                            f"{type(sensor).__name__}: sensor = fg.Sensor(rod, stations, "
                            f"noise_std=0.02); live.LiveEstimator(sensor, 'ukf')")
        method = str(method).lower()
        if method not in ONLINE_METHODS:
            raise ValueError(f"method must be an online method ({', '.join(ONLINE_METHODS)})"
                             f", got {method!r}")
        from .process import ProcessModel

        if isinstance(process, ProcessModel):
            if warmup:
                raise ValueError("a given process model needs no warm-up tuning: warmup "
                                 "must be 0")
        elif process not in ("random_walk", "constant_velocity"):
            raise ValueError(f"process must be 'random_walk', 'constant_velocity' or a "
                             f"ProcessModel, got {process!r}")
        if isinstance(warmup, bool) or int(warmup) != warmup or warmup < 0 or warmup in (1, 2):
            raise ValueError(f"warmup must be 0 or an integer >= 3 (frames), got {warmup!r}")
        if not (np.isfinite(timescale) and timescale > 0):
            raise ValueError(f"timescale must be positive (s), got {timescale}")
        sensor.require_noise("live estimation")
        self.sensor = sensor
        changing = isinstance(loads, str) and loads.strip().lower() == "auto"
        if hypotheses is not None and not changing:
            raise ValueError("hypotheses apply to loads='auto' only")
        #: the hypotheses of a changing set of loads (loads="auto"), else None
        self.hypotheses: tuple[str, ...] | None = None
        if changing:
            from .estimators.multiple_model import DEFAULT_HYPOTHESES, padded_load_model

            if method not in ("ekf", "iekf", "ukf"):
                raise ValueError(f"loads='auto' steps a bank of Kalman filters: method must "
                                 f"be ekf, iekf or ukf, got {method!r}")
            if isinstance(process, ProcessModel) or warmup:
                raise ValueError("loads='auto' uses the rod-scale process noise of every "
                                 "hypothesis over timescale: give no process model and "
                                 "warmup=0")
            specs = DEFAULT_HYPOTHESES if hypotheses is None else hypotheses
            if isinstance(specs, str) or not all(isinstance(h, str) for h in specs):
                raise ValueError(f"hypotheses must be a sequence of load specs such as "
                                 f"('point:1', 'point:2'), got {hypotheses!r}")
            self.hypotheses = tuple(specs)
            self.models = [sensor.model(h) for h in self.hypotheses]
            self.padding = padded_load_model([m.load_model for m in self.models])
            # the largest hypothesis: the compiled solver and the usable-frame test
            self.model = max(self.models, key=lambda m: m.n_params)
        else:
            self.model = sensor.model(loads)
            self.padding = self.model.load_model
        self.method = method
        self.process_model = process if isinstance(process, ProcessModel) else None
        self.process_kind = process.kind if self.process_model is not None else process
        self.warmup = int(warmup)
        self.timescale = float(timescale)
        self.lag = float(lag)
        self.tracker_kwargs = dict(tracker_kwargs)
        # import the estimators now, not when the first frame arrives
        from .estimators import tracking  # noqa: F401
        if method in ("isam2", "fixed-lag"):
            from .estimators import graph  # noqa: F401
        else:
            from .estimators import kalman  # noqa: F401
        self.tracker: Any = None
        self._held: list[tuple[float, NDArray[np.float64]]] = []
        self._last_t: float | None = None
        self._n_usable = 0
        # per estimate emitted: NIS, measurement rows, rejected, restarted (for fit)
        self._nis: list[float] = []
        self._rows: list[int] = []
        self._rejected: list[bool] = []
        self._restarted: list[bool] = []

    def warm_up(self) -> None:
        """Load what the first frames call before they arrive.

        In a fresh process the first frame otherwise costs 40–90 ms more than its
        snapshot fit (the compiled rod solver, filter algebra and fit routines load from
        numba's cache on their first call), and the frames behind it queue. A throwaway
        estimator with the same sensor, method, loads and process (no warm-up tuning)
        estimates :data:`WARM_UP_FRAMES` synthetic frames of a load at 60 % of the rod —
        past the Kalman filters' settling frames, so that a plain frame's own compiled
        calls (the UKF's lean frame) load too; this estimator's state is untouched. Best
        effort: a failure there only leaves the first frames slower."""
        from .rod import ConvergenceError

        loads: Any = "auto" if self.hypotheses is not None else self.model.load_model
        process = self.process_model if self.process_model is not None else self.process_kind
        try:
            clone = LiveEstimator(self.sensor, self.method, loads=loads, process=process,
                                  timescale=self.timescale, lag=self.lag,
                                  hypotheses=self.hypotheses, **self.tracker_kwargs)
            model = self.model
            lm = model.load_model
            L, EI = lm.length, model.rod.EI
            theta = np.zeros(model.n_params)
            f = 0.5 * EI / L ** 2  # a curvature of about 0.3 / L at the base
            for i, b in enumerate(lm.point_blocks):
                theta[b.location] = L * (0.3 + 0.6 * (i + 1) / (lm.n_point + 1))
                theta[b.force] = (f, 0.3 * f)
            for b in lm.dist_blocks:
                theta[b.location], theta[b.width] = 0.5 * L, 0.25 * L
                theta[b.force] = (f, 0.3 * f)
            z = model.h(theta)
            for k in range(WARM_UP_FRAMES):
                clone.step(1e-3 * k, z)
        except (ValueError, ConvergenceError, np.linalg.LinAlgError):
            pass

    @property
    def level(self) -> str:
        """The sensor's measurement level, "curvature" or "wavelength"."""
        return self.sensor.level

    @property
    def names(self) -> tuple[str, ...]:
        """State names of the estimates (θ names, "dT", "<name>.rate"); for a changing
        set, of the padded layout."""
        lm = self.model.load_model
        names = tuple(self.padding.names) + tuple(self.model.names[lm.n_params:])
        if self.process_kind == "constant_velocity":
            names += tuple(f"{n}.rate" for n in names)
        return names

    @property
    def columns(self) -> list[str]:
        return estimate_columns(self.names, self.padding, self.hypotheses)

    def format_estimate(self, est: Estimate) -> str:
        """One CSV line for an estimate of this estimator (:func:`format_estimate`; for a
        changing set the estimate of the most probable hypothesis is padded to the
        largest one, absent loads NaN, with ``n_loads`` and ``p_<spec>``)."""
        if self.hypotheses is None:
            return format_estimate(est)
        d = est.diagnostics
        names = self.names
        idx = [names.index(n) for n in est.names]
        n = len(names)
        mean = np.full(n, np.nan)
        cov = np.full((n, n), np.nan)
        mean[idx] = est.mean
        cov[np.ix_(idx, idx)] = est.cov
        probs = d["hypothesis_probabilities"]
        row = estimate_row(float(est.time), mean, cov, float(d.get("nis", np.nan)),
                           bool(d.get("rejected", False)), self.padding,
                           n_loads=int(d["n_loads"]),
                           hypothesis_probabilities=[probs[h] for h in self.hypotheses])
        return format_estimate_row(row)

    @property
    def fit(self):
        """The goodness of fit of the frames estimated so far
        (:func:`fbgfilter.misfit.innovation_fit` of their NIS; frames where a changing
        set restarted its hypothesis are left out, as ``fg.track`` does), or None before
        the first estimate."""
        from .misfit import innovation_fit

        if not self._nis:
            return None
        nis = np.where(self._restarted, np.nan, self._nis)
        return innovation_fit(nis, self._rows, ~np.asarray(self._rejected, bool)
                              & ~np.asarray(self._restarted, bool))

    @property
    def rejected_frames(self) -> int:
        """Estimates so far that the tracker rejected (gated, dropped or failed)."""
        return int(np.sum(self._rejected))

    def _record(self, estimates: list[Estimate], rows: list[int]) -> list[Estimate]:
        for est, r in zip(estimates, rows):
            d = est.diagnostics
            self._nis.append(float(d.get("nis", np.nan)))
            self._rows.append(int(r))
            self._rejected.append(bool(d.get("rejected", False)))
            self._restarted.append(self.hypotheses is not None
                                   and bool(d.get("reacquired", False)))
        return estimates

    def offline_tracker(self, times: Sequence[float], measurements: NDArray[np.float64]):
        """A new tracker in the state the live one starts from, given the first frames.

        ``times`` (k,) and ``measurements`` (k, m) are the frames seen before the tracker
        starts: the ``warmup`` frames (or just the first usable one). Calling
        ``.run(all_times, all_measurements)`` on the result reproduces the live output.

        Raises
        ------
        ValueError
            No frame with enough valid rows to initialise (fewer frames than needed).
        """
        t = np.asarray(times, dtype=float)
        Z = np.asarray(measurements, dtype=float)
        from .estimators.tuning import choose_process, default_process_noise

        if self.hypotheses is not None:
            from .estimators.tracking import make_multiple_model_tracker

            procs = [default_process_noise(m, self.process_kind, self.timescale)
                     for m in self.models]
            return make_multiple_model_tracker(self.models, Z, procs, method=self.method,
                                               **self.tracker_kwargs)
        if self.process_model is not None:
            if self.process_model.n_params != self.model.n_params:
                raise ValueError(f"the given process model has {self.process_model.n_params} "
                                 f"parameters, the load model {self.model.n_params}")
            proc = self.process_model
        elif self.warmup:
            # tuned on the held-back frames as fg.track tunes on its tuning frames
            proc = choose_process(self.model, t, Z, process=self.process_kind,
                                  tune_frames=t.size).process
        else:
            proc = default_process_noise(self.model, self.process_kind, self.timescale)
        return _start_tracker(self.model, self.method, proc, Z,
                              self.lag if self.method == "fixed-lag" else None,
                              self.tracker_kwargs)

    def _usable(self, z: NDArray[np.float64]) -> bool:
        need = max(self.model.n_params + 1, 2 * self.model.load_model.n_params)
        return int(np.count_nonzero(~np.isnan(z))) >= need

    def step(self, t: float, z: NDArray[np.float64]) -> list[Estimate]:
        """Feed one frame; returns the estimates that became available (none while frames
        are held back, several when the warm-up completes, else one).

        Raises
        ------
        FrameError
            A time that does not increase, or a measurement of the wrong length.
        """
        z = np.asarray(z, dtype=float)
        if z.shape != (self.model.n_meas,):
            raise FrameError(f"{z.size} measurement values, expected {self.model.n_meas}")
        if self._last_t is not None and not t > self._last_t:
            raise FrameError(f"time {float(t)!r} s does not increase (previous frame at "
                             f"{float(self._last_t)!r} s)")
        if self.tracker is None:
            self._held.append((t, z))
            self._last_t = t
            self._n_usable += self._usable(z)
            if not self._n_usable or len(self._held) < self.warmup:
                return []
            ts = np.array([h[0] for h in self._held])
            Z = np.array([h[1] for h in self._held])
            self.tracker = self.offline_tracker(ts, Z)
            held, self._held = self._held, []
            return self._record([self.tracker.step(tk, zk) for tk, zk in held],
                                [int(np.count_nonzero(~np.isnan(zk))) for _, zk in held])
        self._last_t = t
        # one dot product: every row present (the common case), else count the NaN rows
        rows = z.size if math.isfinite(float(z @ z)) else int(np.count_nonzero(z == z))
        return self._record([self.tracker.step(t, z)], [rows])


# The calls into the estimators, each in one place: the switch to the Sensor forms of
# fg.track / initial_state / make_tracker is a change here only.
def _start_tracker(model, method: str, process, Z: NDArray[np.float64], lag: float | None,
                   tracker_kwargs: dict):
    """A tracker started from the snapshot estimate of the first usable frame of Z."""
    from .estimators.tracking import initial_state, make_tracker, snapshot_reinitialiser

    x0, P0, _ = initial_state(model, Z, process)
    kwargs = dict(tracker_kwargs)
    if method in ("ekf", "iekf", "ukf") and "reinitialise" not in kwargs:
        kwargs["reinitialise"] = snapshot_reinitialiser(model)
    return make_tracker(method, model=model, process=process, prior_mean=x0, prior_cov=P0,
                        lag=lag, **kwargs)


# =========================================================================== streams
@dataclass(frozen=True)
class StreamSummary:
    """What :func:`run_stream` did: frames read, lines skipped, estimates written, the
    seconds it took, the estimates the tracker rejected (gated, dropped or failed) and
    the run's goodness of fit (:attr:`LiveEstimator.fit`; None without estimates)."""

    frames: int
    skipped: int
    estimates: int
    seconds: float
    rejected: int = 0
    fit: Any = None

    @property
    def rate(self) -> float:
        """Frames per second over the whole stream (waiting for input included)."""
        return self.frames / self.seconds if self.seconds > 0 else float("inf")

    def line(self, prog: str = "fbgfilter") -> str:
        """The run in one line: ``<prog> live: F frames, S lines skipped, E estimates in
        X s (R frames/s); N rejected`` and the goodness of fit — with the misfit
        warning's text (:func:`fbgfilter.misfit.misfit_message`) when it does not fit."""
        from .misfit import misfit_message

        text = (f"{prog} live: {self.frames} frames, {self.skipped} lines skipped, "
                f"{self.estimates} estimates in {self.seconds:.2f} s ({self.rate:.0f} "
                f"frames/s); {self.rejected} rejected (gated, dropped or failed)")
        fit = self.fit
        if fit is not None and fit.dof > 0:
            text += f"; fit χ²/dof {fit.reduced_chi2:.3g} (p {fit.p_value:.2g})"
        msg = misfit_message(fit, "misfit") if fit is not None else None
        if msg is not None:
            text += f"; {msg}"
        return text


def run_stream(lines: Iterable[str],
               estimator: LiveEstimator | Callable[[str], LiveEstimator], out: TextIO,
               err: TextIO, *, frame_format: FrameFormat | None = None,
               prog: str = "fbgfilter", write_header: bool = True) -> StreamSummary:
    """Estimate every frame of a line stream, writing one estimate line per frame.

    Parameters
    ----------
    lines : iterable of str
        The stream: a header line first unless ``frame_format`` is given, then one line
        per frame; '#' comments and blank lines are skipped.
    estimator : LiveEstimator or callable
        The estimator, or a function ``level -> LiveEstimator`` called once with the
        level ("curvature" or "wavelength") that the header line (or ``frame_format``)
        names (see :func:`header_level`); a :class:`FrameError` it raises (e.g. the
        level is not the one asked for) is reported like a bad header.
    out : text stream
        Receives the estimate header line, then one line per frame, each flushed. With
        a callable ``estimator`` the header line follows the stream's header line.
    err : text stream
        Receives one line per malformed line (``<prog>: line N: <reason> (skipped)``).
    frame_format : FrameFormat, optional
        The layout when the stream has no header line.
    prog : str
        Prefix of the messages.
    write_header : bool
        Write the estimate column names first.

    Returns
    -------
    StreamSummary

    Raises
    ------
    FrameError
        A bad header line, or a stream that starts with a frame instead (the stream
        cannot be interpreted); with a callable ``estimator``, also a stream that ends
        before its header line.
    StreamError
        From the line source (timeout, lost connection).
    """
    est = estimator if isinstance(estimator, LiveEstimator) else None
    fmt = frame_format
    start = _time.perf_counter()
    frames = skipped = written = 0

    def begin(e: LiveEstimator) -> LiveEstimator:
        if write_header:
            out.write(",".join(e.columns) + "\n")
            out.flush()
        return e

    if est is None and fmt is not None:
        est = begin(estimator(fmt.kind))
    elif est is not None:
        begin(est)
    for no, line in enumerate(lines, start=1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        if fmt is None:
            try:
                chosen = est if est is not None else estimator(header_level(text))
                fmt = FrameFormat.for_sensor(text, chosen.sensor)
            except FrameError as e:
                if _is_number(re.split(r"[,;\t]", text, maxsplit=1)[0]):
                    raise FrameError(f"line {no}: no header line: the stream starts with a "
                                     f"frame ('{text[:40]}'); send the column names first "
                                     f"(t,u1_0,u2_0,... or t,wl_0_0,...) or give them "
                                     f"separately (fbgfilter live --columns)") from None
                raise FrameError(f"line {no}: {e}") from None
            if fmt.kind != chosen.level:
                raise FrameError(f"line {no}: header: a {fmt.kind} stream, but the "
                                 f"estimator works at {chosen.level} level")
            if est is None:
                est = begin(chosen)
            continue
        try:
            t, z = fmt.parse(line)
            estimates = est.step(t, z)
        except FrameError as e:
            skipped += 1
            err.write(f"{prog}: line {no}: {e} (skipped)\n")
            err.flush()
            continue
        frames += 1
        for estimate in estimates:
            out.write(est.format_estimate(estimate) + "\n")
            out.flush()
            written += 1
    if est is None:
        raise FrameError("the stream ended before its header line: no frames, and no "
                         "measurement level to estimate at")
    return StreamSummary(frames, skipped, written, _time.perf_counter() - start,
                         est.rejected_frames, est.fit)


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _split_address(address: str, default_host: str | None = None) -> tuple[str, int]:
    host, sep, port = str(address).rpartition(":")
    if not sep:
        host, port = "", address
    if not host:
        if default_host is None:
            raise ValueError(f"address must be HOST:PORT, got {address!r}")
        host = default_host
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"bad port in {address!r}: {port!r} is not an integer") from None
    if not (0 <= p <= 65535):
        raise ValueError(f"port must be in 0-65535, got {p}")
    return host, p


def connect(address: str, timeout: float = DEFAULT_TIMEOUT) -> socket.socket:
    """Open a TCP connection to ``HOST:PORT`` (with a connect and read timeout, s).

    Raises
    ------
    StreamError
        The connection is refused or times out.
    """
    host, port = _split_address(address)
    try:
        sock = socket.create_connection((host, port), timeout=timeout)
    except OSError as e:
        raise StreamError(f"cannot connect to {host}:{port}: {e.strerror or e}") from None
    sock.settimeout(timeout)
    return sock


def listen(address: str, timeout: float = DEFAULT_TIMEOUT,
           on_listening: Callable[[str, int], None] | None = None) -> socket.socket:
    """Listen on ``[HOST:]PORT`` (default host 127.0.0.1) and accept one connection.

    Parameters
    ----------
    address : str
        ``PORT`` or ``HOST:PORT``; port 0 picks a free port.
    timeout : float
        Seconds to wait for the connection, and afterwards for each read.
    on_listening : callable, optional
        Called with (host, port) once the socket listens (e.g. to print the port).

    Raises
    ------
    StreamError
        Nobody connects within ``timeout``, or the address cannot be bound.
    """
    host, port = _split_address(address, default_host="127.0.0.1")
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        server.bind((host, port))
        server.listen(1)
        server.settimeout(timeout)
        if on_listening is not None:
            on_listening(*server.getsockname()[:2])
        conn, _ = server.accept()
    except socket.timeout:
        raise StreamError(f"no connection on {host}:{port} within {timeout:g} s") from None
    except OSError as e:
        raise StreamError(f"cannot listen on {host}:{port}: {e.strerror or e}") from None
    finally:
        server.close()
    conn.settimeout(timeout)
    return conn


def socket_lines(sock: socket.socket, timeout: float = DEFAULT_TIMEOUT) -> Iterator[str]:
    """The lines of a TCP stream until the peer closes it (the socket is closed at the end).

    Raises
    ------
    StreamError
        No data for ``timeout`` seconds, the connection was reset, or it was closed in
        the middle of a line.
    """
    sock.settimeout(timeout)
    buf = b""
    try:
        while True:
            try:
                chunk = sock.recv(65536)
            except socket.timeout:
                raise StreamError(f"no data for {timeout:g} s: the sender stopped; giving "
                                  f"up") from None
            except OSError as e:
                raise StreamError(f"connection lost: {e.strerror or e}") from None
            if not chunk:
                if buf.strip():
                    raise StreamError("connection closed in the middle of a line")
                return
            buf += chunk
            *complete, buf = buf.split(b"\n")
            for raw in complete:
                yield raw.decode("utf-8", errors="replace")
    finally:
        sock.close()
