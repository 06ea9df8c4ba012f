"""Command-line interface: ``fbgfilter <command> [options]``.

Each subcommand is a :class:`Command` (a name, help text, a function that adds its
arguments and a function that runs it) listed in ``COMMANDS``; adding one is adding
an entry:

* ``demo`` — simulate the built-in scenario, track it with the UKF and the factor-graph
  smoother, write estimates and figures, print accuracy and speed per method;
* ``bend`` — solve the static rod under given loads, print its curvature, draw it;
* ``simulate`` — a named scenario -> a recording CSV and its configuration TOML;
* ``estimate`` — a recording -> estimates (CSV + NPZ) with one method;
* ``compare`` — several methods on one recording: accuracy (with truth) and speed;
* ``plot`` — estimates -> figures of force and location over time;
* ``live`` — frames from stdin or TCP -> one estimate line per frame on stdout.

Errors from bad input (``ValueError``), failed rod solves
(:class:`fbgfilter.ConvergenceError`) and file or stream problems (``OSError``) end the
program with exit status 1 and a one-line message on stderr; usage errors exit with
status 2. matplotlib, filterpy and gtsam are imported only by the commands that use
them.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
import warnings
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence, TextIO

import numpy as np

from . import __version__
# the trackers' method names and tuning default (no filterpy or gtsam behind them)
from .estimators.snapshot import estimate_snapshot
from .estimators.tracking import DEFAULT_TUNE_FRAMES, METHODS as TRACK_METHODS, track
from .rod import (ConvergenceError, DistributedLoad, Load, PointLoad, Rod, RodSolution,
                  solve_static)
from .scenarios import DEFAULT_ROD as DEMO_ROD

__all__ = ["main", "Command", "COMMANDS", "METHODS", "MethodRun", "Progress",
           "estimate_recording", "tune_process", "read_inputs", "recording_sensor",
           "accuracy_table"]

PROG = "fbgfilter"
UNITS = ("Units are SI: lengths and arc lengths in m, forces in N (a distributed load's "
         "estimate is its resultant; the bend command takes its force per length in N/m), "
         "curvature in 1/m, time in s; Bragg wavelengths in nm and wavelength noise in pm "
         "(printed tables show arc length s in mm).")

#: every estimation method: the per-frame snapshot estimator and the trackers
METHODS = ("snapshot",) + tuple(TRACK_METHODS)
#: default smoother lag of "fixed-lag", s
DEFAULT_LAG = 0.1
#: frames sampled by --loads auto (snapshot) to choose the load hypothesis
AUTO_SAMPLES = 10


class UsageError(Exception):
    """Bad command-line syntax (raised by the parser instead of exiting)."""


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser that raises :class:`UsageError` instead of printing usage."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(message)


@dataclass(frozen=True)
class Command:
    """One subcommand: ``add_arguments(parser)`` declares it, ``run(args)`` executes it."""

    name: str
    help: str
    description: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


# ---------------------------------------------------------------------------
# progress
# ---------------------------------------------------------------------------
class Progress:
    """Progress of the steps that can take more than a second, on stderr.

    On a terminal a progress bar (tqdm) per counted stage (``progress.count(k, total)``)
    and one "<stage>: done in X s" line per stage (``with progress.stage("tuning"):``); in
    a pipe (a log file) only those summary lines; nothing with ``quiet`` or
    ``enabled=False``. A stage that fails prints nothing (the error line follows).
    """

    def __init__(self, enabled: bool | None = None, stream: TextIO | None = None,
                 quiet: bool = False) -> None:
        self.stream = sys.stderr if stream is None else stream
        terminal = bool(getattr(self.stream, "isatty", lambda: False)())
        #: progress bars (a terminal, or asked for)
        self.enabled = (not quiet) and (terminal if enabled is None else bool(enabled))
        #: summary lines only (a pipe)
        self.summary = (not quiet) and enabled is None and not terminal
        self._label = ""
        self._bar: Any = None

    @contextlib.contextmanager
    def stage(self, label: str) -> Iterator[None]:
        """A step: a bar while it counts (terminal), one line when it is done."""
        self._label = label
        self._bar = None
        start = time.perf_counter()
        if self.enabled:
            self.stream.write(f"{label} ...\n")
            self.stream.flush()
        ok = False
        try:
            yield
            ok = True
        finally:
            if self._bar is not None:
                self._bar.close()
                self._bar = None
            if ok and (self.enabled or self.summary):
                self.stream.write(f"{label}: done in {time.perf_counter() - start:.1f} s\n")
                self.stream.flush()

    def count(self, k: int, total: int) -> None:
        """``k`` of ``total`` items done: the stage's progress bar (terminal only)."""
        if not self.enabled:
            return
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=self._label, file=self.stream, leave=False,
                             unit="frame", mininterval=0.1, dynamic_ncols=True)
        self._bar.update(k - self._bar.n)


# ---------------------------------------------------------------------------
# bend: the static rod (the forward model)
# ---------------------------------------------------------------------------
DEMO_LOADS: tuple[Load, ...] = (
    PointLoad(0.12, (0.1, 0.0, 0.0)),
    DistributedLoad(0.04, 0.08, (0.0, 2.0, 0.0)),
)
DEMO_GRATINGS = 20
#: gratings are spread uniformly over [margin, L - margin], m
GRATING_MARGIN = 0.005
#: stations of the solution drawn in the figure
DENSE_STATIONS = 201
#: figure written by ``bend``
FIGURE_NAME = "bend_rod.png"


def grating_stations(rod: Rod, n: int) -> np.ndarray:
    """``n`` grating arc lengths (m) spread uniformly over [5 mm, L - 5 mm]."""
    if n < 1:
        raise ValueError(f"--gratings must be at least 1, got {n}")
    if n == 1:
        return np.array([0.5 * rod.length])
    return np.linspace(GRATING_MARGIN, rod.length - GRATING_MARGIN, n)


def _bend_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", metavar="DIR", type=Path, default=Path("fbgfilter_out"),
                   help="output folder for the figure (created if missing; "
                        "default: %(default)s)")
    p.add_argument("--gratings", metavar="N", type=int, default=DEMO_GRATINGS,
                   help="number of grating stations, spread uniformly over "
                        "[5 mm, L - 5 mm] (default: %(default)s)")
    p.add_argument("--point", metavar=("S", "FX", "FY", "FZ"), nargs=4, type=float,
                   action="append",
                   help="a point force at arc length S (m) with world-frame components "
                        "FX FY FZ (N); repeatable. Giving --point or --dist replaces the "
                        "default loads")
    p.add_argument("--dist", metavar=("START", "END", "QX", "QY", "QZ"), nargs=5,
                   type=float, action="append",
                   help="a uniform distributed force on [START, END] (m) with world-frame "
                        "components QX QY QZ (N/m); repeatable")
    p.add_argument("--no-figure", action="store_true", help="do not draw the figure")


def _bend_loads(args: argparse.Namespace) -> list[Load]:
    if not args.point and not args.dist:
        return list(DEMO_LOADS)
    loads: list[Load] = [PointLoad(v[0], v[1:4]) for v in args.point or []]
    loads += [DistributedLoad(v[0], v[1], v[2:5]) for v in args.dist or []]
    return loads


def _fmt(x: float, width: int, digits: int) -> str:
    """Fixed-point number without a spurious minus sign on values that round to 0."""
    return f"{round(float(x), digits) + 0.0:{width}.{digits}f}"


def _describe_load(ld: Load) -> str:
    if isinstance(ld, PointLoad):
        f = ", ".join(_fmt(c, 0, 4) for c in ld.force)
        return f"point force at s = {ld.s:.4f} m: F = ({f}) N"
    q = ", ".join(_fmt(c, 0, 4) for c in ld.force_per_length)
    return f"distributed force on [{ld.start:.4f}, {ld.end:.4f}] m: q = ({q}) N/m"


def curvature_table(stations: np.ndarray, curvature: np.ndarray) -> str:
    """The curvature at the stations as a text table (s in mm, u in 1/m)."""
    lines = [f"{'s [mm]':>8} {'u1 [1/m]':>11} {'u2 [1/m]':>11} {'u3 [1/m]':>11}"]
    for s, u in zip(stations, curvature):
        lines.append(f"{_fmt(1e3 * s, 8, 1)} {_fmt(u[0], 11, 4)} {_fmt(u[1], 11, 4)} "
                     f"{_fmt(u[2], 11, 4)}")
    return "\n".join(lines)


def _run_bend(args: argparse.Namespace) -> int:
    rod = DEMO_ROD
    loads = _bend_loads(args)
    gratings = grating_stations(rod, args.gratings)
    at_gratings = solve_static(rod, loads, gratings)
    dense: RodSolution = solve_static(rod, loads, np.linspace(0.0, rod.length, DENSE_STATIONS))
    tip = 1e3 * dense.positions[-1]

    print("fbgfilter bend: static Kirchhoff rod under dead loads (world frame)")
    print(f"rod: L = {rod.length:g} m, diameter = {1e3 * rod.diameter:g} mm, "
          f"E = {rod.youngs_modulus / 1e9:g} GPa, EI = {rod.EI:.4e} N m^2")
    print("loads:")
    for ld in loads:
        print(f"  {_describe_load(ld)}")
    print(f"curvature at the {gratings.size} gratings (body frame):")
    print(curvature_table(gratings, at_gratings.curvature))
    print(f"tip position p(L) = ({tip[0]:.3f}, {tip[1]:.3f}, {tip[2]:.3f}) mm")
    if not args.no_figure:
        from . import plot  # matplotlib only when drawing

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        fig = plot.rod_figure(dense, loads, gratings=gratings,
                              title="fbgfilter bend: bent rod and curvature")
        path = plot.save_figure(fig, out / FIGURE_NAME)
        print(f"figure: {path}")
    return 0


# ---------------------------------------------------------------------------
# estimation on recordings (shared by demo, estimate, compare)
# ---------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class MethodRun:
    """One method run on a recording: its estimates and how long it took.

    Attributes
    ----------
    method : str
    series : EstimateSeries
    seconds : float
        Wall time of the estimation (process-noise tuning, shared by the trackers, not
        included).
    note : str
        Extra information (e.g. the hypothesis chosen by ``--loads auto``, the tuning).
    """

    method: str
    series: Any
    seconds: float
    note: str = ""

    @property
    def rate(self) -> float:
        """Frames per second."""
        return len(self.series) / self.seconds if self.seconds > 0 else float("inf")


def _check_method(method: str) -> str:
    m = str(method).strip().lower()
    if m not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    return m


def _check_loads(spec: str, method: str) -> str:
    from .loads import parse_load_spec

    text = str(spec).strip().lower()
    if text == "auto":
        if method != "snapshot":
            raise ValueError(f"--loads auto (the load model chosen from the data) is only "
                             f"available with --method snapshot, not {method}; give a fixed "
                             f"load model such as point:1")
        return text
    try:
        n_point, n_dist = parse_load_spec(text)
    except ValueError as err:
        raise ValueError(f"--loads: {err}") from None
    if n_point + n_dist == 0:
        raise ValueError("--loads: the load model has no loads to estimate; give e.g. "
                         "point:1, point:2, dist:1 or point:1+dist:1")
    return text


def read_inputs(recording: Path, config_path: Path):
    """Read a recording and its configuration and check that they belong together.

    Returns
    -------
    (Recording, Config)

    Raises
    ------
    ValueError
        A file problem (one line naming the file), or a recording whose stations (or
        cores) differ from the configuration's.
    FileNotFoundError
        A missing file.
    """
    from . import io

    config = io.load_config(config_path)
    data = io.read_recording(recording)
    M = config.fiber.n_stations
    if data.n_stations != M:
        raise ValueError(f"{recording}: the recording has {data.n_stations} stations but "
                         f"the configuration {config_path} has {M} gratings "
                         f"([fiber] stations_m); use the configuration written with the "
                         f"recording")
    if data.level == "wavelength" and data.n_cores != config.fiber.n_cores:
        raise ValueError(f"{recording}: the recording has {data.n_cores} cores per grating "
                         f"but the configuration {config_path} describes a fiber with "
                         f"{config.fiber.n_cores}")
    return data, config


def recording_sensor(config, data, no_temperature: bool = False):
    """The sensor of ``config`` at the recording's level; ``--no-temperature`` turns the
    dT state off (else the configuration's ``temperature``, by default on)."""
    return config.sensor(data.level, temperature=False if no_temperature else None)


def _tuning_span(tune_frames: int, n_frames: int) -> str:
    """Which frames the process tuning scores, in words."""
    if n_frames <= tune_frames:
        return f"all {n_frames} frames"
    return f"{tune_frames} frames spread over the recording's {n_frames}"


def tune_process(sensor, data, loads: str, *, process: str = "auto",
                 tune_frames: int = DEFAULT_TUNE_FRAMES):
    """The process model :func:`~fbgfilter.estimators.tracking.track` chooses and tunes on
    ``tune_frames`` frames spread over the recording (shared by every tracker in a
    comparison); ``process`` is "auto", "random_walk" or "constant_velocity".

    Returns
    -------
    (ProcessModel, seconds)
    """
    from .estimators.tracking import tuning_frames

    if isinstance(tune_frames, bool) or int(tune_frames) != tune_frames or tune_frames < 3:
        raise ValueError(f"--tune-frames must be an integer >= 3, got {tune_frames}")
    k = min(data.n_frames, int(tune_frames))
    if k < 3:
        raise ValueError(f"the recording has {data.n_frames} frames; tuning the process "
                         f"noise needs at least 3")
    start = time.perf_counter()
    # the frames track() itself would tune on; one EKF pass over them afterwards
    idx = tuning_frames(data.n_frames, k)
    series = track(sensor, data.times[idx], np.asarray(data.data)[idx], loads=loads,
                    method="ekf", process=process, tune_frames=idx.size)
    return series.diagnostics["process"], time.perf_counter() - start


def _choose_hypothesis(sensor, data) -> tuple[str, str]:
    """The most frequent "auto" hypothesis over up to AUTO_SAMPLES evenly spaced frames."""
    frames = np.unique(np.linspace(0, data.n_frames - 1, AUTO_SAMPLES).round().astype(int))
    votes: Counter[str] = Counter()
    for k in frames:
        try:
            est = estimate_snapshot(sensor, data.data[k], "auto")
        except (ValueError, ConvergenceError):
            continue
        spec = est.load_model.spec
        if spec != "none":
            votes[spec] += 1
    if not votes:
        raise ValueError("--loads auto: no sampled frame shows a load; give a fixed load "
                         "model such as point:1")
    spec, n = votes.most_common(1)[0]
    return spec, f"loads auto: {spec} (most probable in {n} of {len(frames)} sampled frames)"


def _snapshot_series(sensor, data, spec: str, progress: Progress):
    """Per-frame snapshot estimates, each warm-started from the previous one; frames that
    cannot be estimated (dropped, too few gratings, failed fit) are NaN and rejected."""
    from .estimate import EstimateSeries

    lm = sensor.load_model(spec)
    T, n = data.n_frames, lm.n_params
    mean = np.full((T, n), np.nan)
    cov = np.full((T, n, n), np.nan)
    rejected = np.ones(T, bool)
    prev = None
    for k in range(T):
        frame = data.data[k]
        if np.all(np.isnan(frame)):  # dropped frame: keep the warm start
            progress.count(k + 1, T)
            continue
        try:
            est = estimate_snapshot(sensor, frame, spec, initial=prev,
                                    time=float(data.times[k]))
        except (ValueError, ConvergenceError):
            prev = None
        else:
            mean[k], cov[k], rejected[k] = est.mean, est.cov, False
            prev = est
        progress.count(k + 1, T)
    return EstimateSeries(data.times, mean, cov, lm.names, lm, rejected=rejected,
                          diagnostics={"method": "snapshot"})


def estimate_recording(sensor, data, method: str, loads: str, *, process=None,
                       lag: float = DEFAULT_LAG, tune_frames: int = DEFAULT_TUNE_FRAMES,
                       progress: Progress | None = None) -> MethodRun:
    """Run one estimation method over a recording.

    Parameters
    ----------
    sensor : fbgfilter.Sensor
        The instrument at the recording's level, with its noise (and, at wavelength
        level, whether a uniform temperature change dT is tracked), e.g. from
        :func:`recording_sensor`.
    data : fbgfilter.Recording
    method : str
        One of ``METHODS``.
    loads : str
        Load-model spec ("point:1", ...); "auto" only with "snapshot".
    process : ProcessModel or str, optional
        Trackers: a tuned process model (e.g. from :func:`tune_process`), or the kind
        ("auto", "random_walk", "constant_velocity") to tune here. Default: "auto" (as
        :func:`~fbgfilter.estimators.tracking.track`).
    lag : float
        Smoother lag of "fixed-lag", s.
    tune_frames : int
        Frames used when the process noise is tuned here.
    progress : Progress, optional

    Returns
    -------
    MethodRun
    """
    method = _check_method(method)
    loads = _check_loads(loads, method)
    progress = progress or Progress(enabled=False)
    note = ""
    if method == "fixed-lag" and not (np.isfinite(lag) and lag > 0):
        raise ValueError(f"--lag must be positive (s), got {lag}")
    if method == "snapshot":
        if loads == "auto":
            loads, note = _choose_hypothesis(sensor, data)
        start = time.perf_counter()
        with progress.stage("snapshot"):
            series = _snapshot_series(sensor, data, loads, progress)
        return MethodRun(method, series, time.perf_counter() - start, note)
    if process is None or isinstance(process, str):
        with progress.stage("tuning the process noise"):
            process, tune_s = tune_process(sensor, data, loads, process=process or "auto",
                                           tune_frames=tune_frames)
        note = (f"process {process.kind} tuned on {_tuning_span(tune_frames, data.n_frames)} "
                f"in {tune_s:.1f} s")
    start = time.perf_counter()
    with progress.stage(method):
        series = track(sensor, data.times, np.asarray(data.data), loads=loads,
                        method=method, process=process,
                        lag=lag if method == "fixed-lag" else None)
    return MethodRun(method, series, time.perf_counter() - start, note)


def _truth_for(data, series):
    """The recording's truth (T, n) if it is of the series' load model, else None."""
    lm = series.load_model
    if data.truth is None or tuple(data.truth_names) != tuple(lm.names):
        return None
    return np.asarray(data.truth)


def accuracy_table(runs: Sequence[MethodRun], truth_of: Callable[[Any], Any] | None = None
                   ) -> str:
    """A text table: force RMSE (mN), location RMSE (mm), 95 % coverage and speed
    (frames/s) per method; accuracy columns show "-" without a matching truth."""
    from .metrics import score

    head = (f"{'method':<10} {'force RMSE [mN]':>16} {'location RMSE [mm]':>19} "
            f"{'95% coverage':>13} {'speed [frames/s]':>17}")
    lines = [head, "-" * len(head)]
    for r in runs:
        truth = truth_of(r.series) if truth_of is not None else None
        if truth is not None:
            acc = score(r.series, truth)
            cells = (f"{1e3 * acc.force_rmse:16.3f}", f"{1e3 * acc.location_rmse:19.3f}",
                     f"{100 * acc.coverage:11.1f} %")
        else:
            cells = (f"{'-':>16}", f"{'-':>19}", f"{'-':>13}")
        lines.append(f"{r.method:<10} {cells[0]} {cells[1]} {cells[2]} {r.rate:17.0f}")
    return "\n".join(lines)


def _scores(runs: Sequence[MethodRun], truth_of) -> tuple[np.ndarray, np.ndarray]:
    from .metrics import score

    f, s = [], []
    for r in runs:
        truth = truth_of(r.series)
        if truth is None:
            f.append(np.nan)
            s.append(np.nan)
        else:
            acc = score(r.series, truth)
            f.append(acc.force_rmse)
            s.append(acc.location_rmse)
    return np.array(f), np.array(s)


def _method_list(text: str) -> list[str]:
    methods = [m.strip().lower() for m in str(text).split(",") if m.strip()]
    if not methods:
        raise ValueError("--methods must name at least one method")
    for m in methods:
        _check_method(m)
    if len(set(methods)) != len(methods):
        raise ValueError(f"--methods names a method twice: {text}")
    return methods


def _run_methods(sensor, data, methods: Sequence[str], loads: str, *, process: str,
                 lag: float, tune_frames: int,
                 progress: Progress) -> tuple[list[MethodRun], float]:
    """Run several methods; the trackers share one tuned process model."""
    for m in methods:
        _check_loads(loads, m)
    proc, tune_s = None, 0.0
    if any(m != "snapshot" for m in methods):
        with progress.stage("tuning the process noise"):
            proc, tune_s = tune_process(sensor, data, loads, process=process,
                                        tune_frames=tune_frames)
    runs = [estimate_recording(sensor, data, m, loads, process=proc, lag=lag,
                               progress=progress) for m in methods]
    return runs, tune_s


# ---------------------------------------------------------------------------
# shared arguments
# ---------------------------------------------------------------------------
def _add_estimation_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--lag", metavar="S", type=float, default=DEFAULT_LAG,
                   help="smoother lag of fixed-lag, s (default: %(default)s)")
    p.add_argument("--process", choices=("auto", "random_walk", "constant_velocity"),
                   default="auto",
                   help="motion model of the loads for the trackers; auto: the one with "
                        "the larger innovation likelihood (default: %(default)s)")
    p.add_argument("--tune-frames", metavar="N", type=int, default=DEFAULT_TUNE_FRAMES,
                   help="frames, spread over the recording, used to choose and tune the "
                        "process noise (default: %(default)s)")
    p.add_argument("--no-temperature", action="store_true",
                   help="wavelength recordings: do not track a uniform temperature "
                        "change dT (K)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")


def _recording_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("recording", metavar="RECORDING.csv", type=Path,
                   help="recording: t (s) and u1_<j>, u2_<j> (1/m) or wl_<j>_<k> (nm) "
                        "columns (docs/file-formats.md)")
    p.add_argument("--config", metavar="CONFIG.toml", type=Path, required=True,
                   help="rod, fiber (grating stations in m), noise (1/m, pm) and "
                        "estimation settings")
    p.add_argument("--loads", metavar="SPEC", default=None,
                   help="load model: point:1, point:2, dist:1, point:1+dist:1, ...; auto "
                        "(snapshot only) takes the hypothesis most probable over 10 sampled "
                        "frames (default: the configuration's [estimation] loads)")


# ---------------------------------------------------------------------------
# demo
# ---------------------------------------------------------------------------
DEMO_SCENARIO = "moving-contact"
DEMO_FRAMES = 250
DEMO_RATE = 100.0
DEMO_METHODS = "ukf,smoother"
#: frames the demo chooses and tunes the process model on (a fifth of the default, for speed;
#: on the demo scenario 60 frames and all 250 give the same accuracy to 2 %)
DEMO_TUNE_FRAMES = 60


def _demo_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", metavar="DIR", type=Path, default=Path("fbgfilter_out"),
                   help="output folder (created if missing; default: %(default)s)")
    p.add_argument("--frames", metavar="N", type=int, default=DEMO_FRAMES,
                   help="frames to simulate (default: %(default)s)")
    p.add_argument("--rate", metavar="HZ", type=float, default=DEMO_RATE,
                   help="frame rate, Hz (default: %(default)s)")
    p.add_argument("--seed", metavar="N", type=int, default=1,
                   help="seed of the simulated noise (default: %(default)s)")
    p.add_argument("--methods", metavar="LIST", default=DEMO_METHODS,
                   help=f"comma-separated methods ({', '.join(METHODS)}; default: "
                        f"%(default)s)")
    p.add_argument("--no-figure", action="store_true", help="do not draw the figures")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")


def _write_simulation(sim, out_csv: Path, out_toml: Path, method: str = "ukf"):
    """Write a simulated recording and the configuration of its sensor (the noise of the
    other level is the default)."""
    from . import io
    from .fiber import MulticoreFiber
    from .io.config import DEFAULT_NOISE_PM, DEFAULT_NOISE_STD

    fiber = sim.fiber if sim.fiber is not None else MulticoreFiber(sim.stations)
    noise = {"noise_std": DEFAULT_NOISE_STD, "noise_pm": DEFAULT_NOISE_PM,
             sim.sensor.noise_name: sim.noise}
    config = io.Config(rod=sim.rod, fiber=fiber, loads=sim.load_model.spec, method=method,
                       **noise)
    io.write_recording(out_csv, sim)
    io.write_config(config, out_toml)
    return config


def _run_demo(args: argparse.Namespace) -> int:
    from . import io
    from .scenarios import SCENARIOS, simulate_scenario

    wall = time.perf_counter()
    methods = _method_list(args.methods)
    progress = Progress(quiet=args.quiet)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out}: exists and is not a folder")
    with progress.stage(f"simulating {DEMO_SCENARIO}"):
        sim = simulate_scenario(DEMO_SCENARIO, rng=np.random.default_rng(args.seed),
                                frames=args.frames, rate=args.rate)
    out.mkdir(parents=True, exist_ok=True)
    rec_path, cfg_path = out / "demo_recording.csv", out / "demo_config.toml"
    config = _write_simulation(sim, rec_path, cfg_path)
    data = io.read_recording(rec_path)
    spec = sim.load_model.spec

    print(f"fbgfilter demo: {DEMO_SCENARIO} — {SCENARIOS[DEMO_SCENARIO].description}")
    print(f"rod: L = {config.rod.length:g} m, diameter {1e3 * config.rod.diameter:g} mm, "
          f"E = {config.rod.youngs_modulus / 1e9:g} GPa; {config.fiber.n_stations} gratings; "
          f"curvature noise {config.noise_std:g} 1/m")
    print(f"recording: {sim.n_frames} frames at {args.rate:g} Hz -> {rec_path} "
          f"(config {cfg_path})")
    runs, tune_s = _run_methods(recording_sensor(config, data), data, methods, spec,
                                process="auto", lag=DEFAULT_LAG,
                                tune_frames=DEMO_TUNE_FRAMES, progress=progress)
    kind = next((r.series.diagnostics["process"].kind for r in runs
                 if "process" in r.series.diagnostics), "")
    print(f"process {kind} chosen and tuned on {_tuning_span(DEMO_TUNE_FRAMES, sim.n_frames)} "
          f"in {tune_s:.1f} s (shared by the trackers)")
    print(accuracy_table(runs, lambda s: _truth_for(data, s)))
    for r in runs:
        csv_path, _ = io.write_estimates(out / f"demo_{r.method}.csv", r.series)
        print(f"estimates ({r.method}): {csv_path}")
    if not args.no_figure:
        for path in _demo_figures(sim, data, runs, out):
            print(f"figure: {path}")
    print(f"total time {time.perf_counter() - wall:.1f} s")
    return 0


def _demo_figures(sim, data, runs: Sequence[MethodRun], out: Path) -> list[Path]:
    from . import plot

    paths = []
    series = {r.method: r.series for r in runs}
    fig = plot.tracking_figure(series, truth=sim.truth,
                               title=f"fbgfilter demo: {DEMO_SCENARIO}, estimates with ±2σ")
    paths.append(plot.save_figure(fig, out / "demo_tracking.png"))
    f_rmse, s_rmse = _scores(runs, lambda s: _truth_for(data, s))
    fig = plot.comparison_figure([r.method for r in runs], f_rmse, s_rmse,
                                 [r.rate for r in runs], title="accuracy and speed per method")
    paths.append(plot.save_figure(fig, out / "demo_compare.png"))
    k = int(np.argmax(sim.load_model.magnitudes(sim.truth)[0][:, 0]))
    best = runs[-1].series
    fig = plot.frame_figure(sim.rod, sim.stations, sim.data[k], best[k],
                            measured_std=sim.sensor.noise_std,
                            true_loads=sim.load_model.loads(sim.truth[k]),
                            title=f"frame at t = {sim.times[k]:.2f} s ({runs[-1].method})")
    paths.append(plot.save_figure(fig, out / "demo_frame.png"))
    return paths


# ---------------------------------------------------------------------------
# simulate
# ---------------------------------------------------------------------------
def _simulate_arguments(p: argparse.ArgumentParser) -> None:
    from .scenarios import SCENARIOS

    p.add_argument("scenario", nargs="?", default=DEMO_SCENARIO, choices=tuple(SCENARIOS),
                   metavar="SCENARIO",
                   help=f"one of {', '.join(SCENARIOS)} (default: %(default)s; --list "
                        f"describes them)")
    p.add_argument("--out", metavar="RECORDING.csv", type=Path,
                   help="recording to write (required unless --list)")
    p.add_argument("--config", metavar="CONFIG.toml", type=Path,
                   help="configuration to write (default: the recording's name with .toml)")
    p.add_argument("--list", action="store_true", help="list the scenarios and exit")
    p.add_argument("--frames", metavar="N", type=int, default=DEMO_FRAMES,
                   help="frames (default: %(default)s)")
    p.add_argument("--rate", metavar="HZ", type=float, default=DEMO_RATE,
                   help="frame rate, Hz (default: %(default)s)")
    p.add_argument("--seed", metavar="N", type=int, default=0,
                   help="seed of every random draw (default: %(default)s)")
    p.add_argument("--level", choices=("curvature", "wavelength"), default="curvature",
                   help="record curvature (1/m) or Bragg wavelengths (nm) "
                        "(default: %(default)s)")
    p.add_argument("--gratings", metavar="N", type=int, default=DEMO_GRATINGS,
                   help="gratings spread uniformly over [5 mm, L - 5 mm] "
                        "(default: %(default)s)")
    p.add_argument("--noise-std", metavar="1/M", type=float, default=0.02,
                   help="curvature noise per component, 1/m (default: %(default)s)")
    p.add_argument("--noise-pm", metavar="PM", type=float, default=1.0,
                   help="wavelength noise per grating and core, pm (default: %(default)s)")
    p.add_argument("--drift", metavar="K", type=float, default=0.5,
                   help="largest excursion of the slow temperature drift common to all "
                        "cores, K (wavelength level; default: %(default)s)")
    p.add_argument("--dropout", metavar="P", type=float, default=0.0,
                   help="probability of a dropped frame (default: %(default)s)")
    p.add_argument("--missing", metavar="P", type=float, default=0.0,
                   help="probability of a missing grating (curvature) or core "
                        "(wavelength) per frame (default: %(default)s)")
    p.add_argument("--outliers", metavar="P", type=float, default=0.0,
                   help="probability of a frame with gross errors (default: %(default)s)")
    p.add_argument("--force-scale", metavar="X", type=float, default=1.0,
                   help="factor on every force of the scenario (default: %(default)s)")


def _run_simulate(args: argparse.Namespace) -> int:
    from .scenarios import SCENARIOS, simulate_scenario

    if args.list:
        width = max(map(len, SCENARIOS))
        for sc in SCENARIOS.values():
            print(f"{sc.name:<{width}}  {sc.loads:<8} {sc.description}")
        return 0
    if args.out is None:
        raise UsageError("simulate: --out RECORDING.csv is required")
    out = Path(args.out)
    cfg = Path(args.config) if args.config is not None else out.with_suffix(".toml")
    if cfg.resolve() == out.resolve():
        raise ValueError(f"--config {cfg} would overwrite the recording")
    stations = grating_stations(DEMO_ROD, args.gratings)
    sim = simulate_scenario(args.scenario, rng=np.random.default_rng(args.seed),
                            stations=stations, frames=args.frames, rate=args.rate,
                            level=args.level, noise_std=args.noise_std,
                            noise_pm=args.noise_pm, drift=args.drift, dropout=args.dropout,
                            missing=args.missing, outliers=args.outliers,
                            force_scale=args.force_scale)
    out.parent.mkdir(parents=True, exist_ok=True)
    cfg.parent.mkdir(parents=True, exist_ok=True)
    _write_simulation(sim, out, cfg)
    noise = f"{sim.noise:g} {sim.sensor.noise_unit}"
    if sim.level == "wavelength":
        noise += f", drift up to {args.drift:g} K"
    print(f"{args.scenario}: {sim.n_frames} frames at {args.rate:g} Hz, {sim.level} level, "
          f"{sim.stations.size} gratings, noise {noise}; loads {sim.load_model.spec}")
    print(f"recording: {out}")
    print(f"config: {cfg}")
    return 0


# ---------------------------------------------------------------------------
# estimate
# ---------------------------------------------------------------------------
def _estimate_arguments(p: argparse.ArgumentParser) -> None:
    _recording_arguments(p)
    p.add_argument("--method", metavar="METHOD", default=None,
                   help=f"one of {', '.join(METHODS)} (default: the configuration's "
                        f"[estimation] method)")
    p.add_argument("--out", metavar="ESTIMATES.csv", type=Path, required=True,
                   help="estimates CSV to write (an .npz with the covariances is written "
                        "next to it)")
    _add_estimation_arguments(p)


def _run_estimate(args: argparse.Namespace) -> int:
    from . import io

    method = _check_method(args.method) if args.method is not None else None
    if args.loads is not None:
        _check_loads(args.loads, method or "snapshot")
    if Path(args.out).suffix.lower() == ".npz":
        raise ValueError(f"--out must be the CSV file (the .npz is written next to it), "
                         f"got {args.out}")
    data, config = read_inputs(args.recording, args.config)
    method = method or _check_method(config.method)
    loads = args.loads or config.loads
    progress = Progress(quiet=args.quiet)
    sensor = recording_sensor(config, data, args.no_temperature)
    run = estimate_recording(sensor, data, method, loads, process=args.process,
                             lag=args.lag,
                             tune_frames=args.tune_frames, progress=progress)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    csv_path, npz_path = io.write_estimates(args.out, run.series)
    if run.note:
        print(run.note)
    print(f"{method}: {data.n_frames} frames, loads {run.series.load_model.spec}, "
          f"{run.seconds:.2f} s ({run.rate:.0f} frames/s); rejected "
          f"{int(np.sum(run.series.rejected))} frames")
    if _truth_for(data, run.series) is not None:
        print(accuracy_table([run], lambda s: _truth_for(data, s)))
    print(f"estimates: {csv_path} (covariances: {npz_path})")
    return 0


# ---------------------------------------------------------------------------
# compare
# ---------------------------------------------------------------------------
COMPARE_METHODS = "snapshot,ekf,ukf,smoother,isam2"


def _compare_arguments(p: argparse.ArgumentParser) -> None:
    _recording_arguments(p)
    p.add_argument("--methods", metavar="LIST", default=COMPARE_METHODS,
                   help=f"comma-separated methods ({', '.join(METHODS)}; default: "
                        f"%(default)s)")
    p.add_argument("--out", metavar="DIR", type=Path, default=None,
                   help="also write each method's estimates and a comparison figure here")
    _add_estimation_arguments(p)


def _run_compare(args: argparse.Namespace) -> int:
    from . import io

    methods = _method_list(args.methods)
    if args.loads is not None:
        for m in methods:
            _check_loads(args.loads, m)
    out = Path(args.out) if args.out is not None else None
    if out is not None and out.exists() and not out.is_dir():
        raise ValueError(f"--out {out}: exists and is not a folder")
    data, config = read_inputs(args.recording, args.config)
    loads = args.loads or config.loads
    progress = Progress(quiet=args.quiet)
    sensor = recording_sensor(config, data, args.no_temperature)
    runs, tune_s = _run_methods(sensor, data, methods, loads, process=args.process,
                                lag=args.lag,
                                tune_frames=args.tune_frames, progress=progress)
    truth_of = lambda s: _truth_for(data, s)  # noqa: E731
    print(f"{args.recording}: {data.n_frames} frames, {data.level} level, loads {loads}")
    for r in runs:
        if r.note:
            print(r.note)
    if tune_s:
        kind = next((r.series.diagnostics["process"].kind for r in runs
                     if "process" in r.series.diagnostics), "")
        print(f"process {kind} chosen and tuned on "
              f"{_tuning_span(args.tune_frames, data.n_frames)} in {tune_s:.1f} s (shared by "
              f"the trackers)")
    if data.truth is None:
        print("no truth columns in the recording: accuracy not scored")
    elif any(truth_of(r.series) is None for r in runs):
        print(f"the truth ({', '.join(data.truth_names)}) is not of the estimated load "
              f"model: accuracy not scored for those methods")
    print(accuracy_table(runs, truth_of))
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        stem = Path(args.recording).stem
        for r in runs:
            io.write_estimates(out / f"{stem}_{r.method}.csv", r.series)
        from . import plot

        f_rmse, s_rmse = _scores(runs, truth_of)
        fig = plot.comparison_figure([r.method for r in runs], f_rmse, s_rmse,
                                     [r.rate for r in runs], title=f"{stem}: methods")
        path = plot.save_figure(fig, out / f"{stem}_compare.png")
        print(f"estimates and figure: {out} ({path.name})")
    return 0


# ---------------------------------------------------------------------------
# plot
# ---------------------------------------------------------------------------
def _plot_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("estimates", metavar="ESTIMATES.csv", type=Path, nargs="+",
                   help="estimates written by 'fbgfilter estimate' (the .csv or its .npz)")
    p.add_argument("--recording", metavar="RECORDING.csv", type=Path, default=None,
                   help="the recording, to draw its truth columns (simulated recordings)")
    p.add_argument("--out", metavar="DIR", type=Path, default=Path("."),
                   help="folder for the figures <name>.png (default: the current folder)")
    p.add_argument("--band", metavar="K", type=float, default=2.0,
                   help="half-width of the uncertainty bands in standard deviations "
                        "(default: %(default)s)")


def _run_plot(args: argparse.Namespace) -> int:
    from . import io

    all_series = {Path(p).stem: io.read_estimates(p) for p in args.estimates}
    data = io.read_recording(args.recording) if args.recording is not None else None
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out}: exists and is not a folder")
    from . import plot

    written = []
    groups = [(name, {name: s}) for name, s in all_series.items()]
    if len(all_series) > 1:
        first = next(iter(all_series.values()))
        same = all(s.load_model.spec == first.load_model.spec and len(s) == len(first)
                   for s in all_series.values())
        if same:
            groups.append(("overlay", all_series))
    for name, group in groups:
        first = next(iter(group.values()))
        truth = None
        if data is not None:
            if data.n_frames != len(first):
                raise ValueError(f"{args.recording}: {data.n_frames} frames but the "
                                 f"estimates have {len(first)}")
            truth = _truth_for(data, first)
        fig = plot.tracking_figure(group, truth=truth, band=args.band, title=name)
        written.append(plot.save_figure(fig, out / f"{name}.png"))
    for path in written:
        print(f"figure: {path}")
    return 0


# ---------------------------------------------------------------------------
# live
# ---------------------------------------------------------------------------
#: frames a live stream holds back to tune the process noise
LIVE_WARMUP = 200


def _live_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="CONFIG.toml", type=Path, required=True,
                   help="rod, fiber (grating stations in m), noise (1/m, pm), loads, method")
    p.add_argument("--method", metavar="METHOD", default=None,
                   help="online method: ekf, iekf, ukf, isam2 or fixed-lag (default: the "
                        "configuration's; fixed-lag streams its filtered estimates)")
    p.add_argument("--loads", metavar="SPEC", default=None,
                   help="load model, e.g. point:1 (default: the configuration's)")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--connect", metavar="HOST:PORT", default=None,
                     help="read frames from this TCP server (default: stdin)")
    src.add_argument("--listen", metavar="[HOST:]PORT", default=None,
                     help="accept one TCP connection on this port (host default 127.0.0.1) "
                          "and read frames from it")
    p.add_argument("--columns", metavar="NAMES", default=None,
                   help="comma-separated column names when the stream has no header line, "
                        "e.g. t,u1_0,u2_0,u1_1,u2_1,...")
    p.add_argument("--level", choices=("curvature", "wavelength"), default=None,
                   help="measurement level of the stream (default: from the header line "
                        "or --columns: curvature for u1_*, u2_* columns, wavelength for "
                        "wl_*_*; an explicit level must agree with them)")
    p.add_argument("--timeout", metavar="S", type=float, default=10.0,
                   help="give up when a TCP stream sends nothing for this long, s "
                        "(default: %(default)s)")
    p.add_argument("--warmup", metavar="N", type=int, default=LIVE_WARMUP,
                   help="tune the process noise on the first N frames (held back, then "
                        "emitted together); 0: no tuning, see --timescale "
                        "(default: %(default)s)")
    p.add_argument("--timescale", metavar="S", type=float, default=1.0,
                   help="without --warmup: the loads may change by 10%% of their rod "
                        "scale over this many seconds (default: %(default)s)")
    p.add_argument("--lag", metavar="S", type=float, default=DEFAULT_LAG,
                   help="smoother lag of fixed-lag, s (default: %(default)s)")
    p.add_argument("--no-temperature", action="store_true",
                   help="wavelength level: do not track a uniform temperature change dT")
    p.add_argument("--quiet", action="store_true", help="no summary on stderr")


def _run_live(args: argparse.Namespace) -> int:
    from . import io, live

    config = io.load_config(args.config)
    method = (args.method or config.method).strip().lower()
    if method not in live.ONLINE_METHODS:
        raise ValueError(f"--method {method}: live needs an online method "
                         f"({', '.join(live.ONLINE_METHODS)})")
    loads = _check_loads(args.loads or config.loads, method)
    if not (np.isfinite(args.timeout) and args.timeout > 0):
        raise ValueError(f"--timeout must be positive (s), got {args.timeout}")
    from .loads import LoadModel

    lm = LoadModel.from_spec(loads, config.rod.length)

    def estimator_for(level: str) -> "live.LiveEstimator":
        sensor = config.sensor(level, temperature=False if args.no_temperature else None)
        return live.LiveEstimator(sensor, method, loads=lm, warmup=args.warmup,
                                  timescale=args.timescale, lag=args.lag)

    # the level comes from --level, else from --columns or the stream's header line
    # (read by run_stream); the estimator of the likely level is ready in advance
    ready = estimator_for(args.level or "curvature")

    def estimator_of(level: str) -> "live.LiveEstimator":
        if args.level is not None and level != args.level:
            what = ("curvature columns (u1_*, u2_*)" if level == "curvature"
                    else "wavelength columns (wl_*_*)")
            source = "--columns" if args.columns is not None else "header"
            raise live.FrameError(f"{source}: {what}, but --level {args.level}; drop "
                                  f"--level to take the level from the {source}")
        return ready if level == ready.level else estimator_for(level)

    fmt = None
    if args.columns is not None:
        fmt = live.FrameFormat.from_header(args.columns, n_stations=config.fiber.n_stations,
                                           n_cores=config.fiber.n_cores)
    # load the compiled rod solver before the first frame arrives
    model = ready.model
    lo, hi = lm.bounds()
    finite = np.isfinite(lo) & np.isfinite(hi)
    theta = np.where(finite, 0.5 * (np.where(finite, lo, 0.0) + np.where(finite, hi, 0.0)),
                     0.01)
    model.evaluate(np.concatenate([theta, np.zeros(model.n_params - lm.n_params)]),
                   jacobian=True)
    if args.connect is not None:
        lines = live.socket_lines(live.connect(args.connect, args.timeout), args.timeout)
    elif args.listen is not None:
        def announce(host: str, port: int) -> None:
            print(f"{PROG} live: listening on {host}:{port}", file=sys.stderr, flush=True)

        lines = live.socket_lines(live.listen(args.listen, args.timeout, announce),
                                  args.timeout)
    else:
        lines = sys.stdin
    summary = live.run_stream(lines, estimator_of, sys.stdout, sys.stderr, frame_format=fmt,
                              prog=PROG)
    if not args.quiet:
        print(f"{PROG} live: {summary.frames} frames, {summary.skipped} lines skipped, "
              f"{summary.estimates} estimates in {summary.seconds:.2f} s", file=sys.stderr)
    return 0


# ---------------------------------------------------------------------------
# the command table
# ---------------------------------------------------------------------------
COMMANDS: tuple[Command, ...] = (
    Command(
        name="demo",
        help="simulate a moving contact, track it (UKF, smoother); print accuracy and speed",
        description=("Simulate the built-in scenario (a point contact sliding along the "
                     "default Nitinol rod, L = 0.2 m, diameter 1 mm, 20 gratings, curvature "
                     "noise 0.02 1/m), track it with the unscented Kalman filter and the "
                     "factor-graph smoother, write the recording, its configuration, the "
                     "estimates (CSV + NPZ) and figures to --out, and print per method the "
                     "force RMSE (mN), location RMSE (mm), coverage of the 95 % intervals "
                     "and speed (frames/s). " + UNITS),
        add_arguments=_demo_arguments,
        run=_run_demo,
    ),
    Command(
        name="bend",
        help="bend the default rod under given loads; print curvature, draw a figure",
        description=("Solve the default Nitinol rod (L = 0.2 m, diameter 1 mm, E = 60 GPa, "
                     "clamped at the origin, straight along +z) under dead loads, print the "
                     "body-frame curvature (u1, u2, u3) at the gratings and the tip "
                     "position, and write a PNG of the bent rod and its curvature profile. "
                     + UNITS),
        add_arguments=_bend_arguments,
        run=_run_bend,
    ),
    Command(
        name="simulate",
        help="simulate a scenario: write a recording CSV and its configuration TOML",
        description=("Simulate a named load scenario on the default rod and write a "
                     "recording (curvature in 1/m or Bragg wavelengths in nm, with truth "
                     "columns) and the configuration that describes it. " + UNITS),
        add_arguments=_simulate_arguments,
        run=_run_simulate,
    ),
    Command(
        name="estimate",
        help="estimate the loads over a recording with one method",
        description=("Estimate the loads in every frame of a recording and write them as "
                     "CSV (means, standard deviations, 95 % intervals of force magnitude "
                     "in N and location in m) plus an NPZ with the covariances. Methods: "
                     "snapshot (per frame), ekf, iekf, ukf (filters), ekf-rts, iekf-rts, "
                     "ukf-rts (filter + smoother), smoother (factor graph, batch), isam2, "
                     "fixed-lag (incremental). " + UNITS),
        add_arguments=_estimate_arguments,
        run=_run_estimate,
    ),
    Command(
        name="compare",
        help="run several methods on one recording; print accuracy and speed",
        description=("Run several estimation methods on one recording and print per method "
                     "the force RMSE (mN), location RMSE (mm) and 95 % interval coverage "
                     "(when the recording has truth columns) and the speed (frames/s). The "
                     "trackers share one process model, chosen and tuned on frames spread "
                     "over the recording. " + UNITS),
        add_arguments=_compare_arguments,
        run=_run_compare,
    ),
    Command(
        name="plot",
        help="draw force magnitude and location over time from estimates",
        description=("Draw the force magnitude (N) and location (mm) of each load against "
                     "time (s) with uncertainty bands, one PNG per estimates file (and an "
                     "overlay of several), with the truth when --recording has it. " + UNITS),
        add_arguments=_plot_arguments,
        run=_run_plot,
    ),
    Command(
        name="live",
        help="estimate frames streamed on stdin or TCP; one estimate line per frame",
        description=("Read frames, one CSV line each with the columns of a recording "
                     "(t in s, u1_<j>, u2_<j> in 1/m or wl_<j>_<k> in nm; a header line "
                     "first or --columns, which also tell the measurement level), from "
                     "stdin or a TCP socket, run an online filter and write one estimate "
                     "line per frame to stdout as it arrives "
                     "(the columns of the estimates CSV: forces in N, locations in m). A "
                     "malformed line is reported on stderr and skipped; a silent or dropped "
                     "connection ends the run with a message. " + UNITS),
        add_arguments=_live_arguments,
        run=_run_live,
    ),
)


# ---------------------------------------------------------------------------
# entry point
# ---------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with one subparser per entry of ``COMMANDS``."""
    parser = _Parser(
        prog=PROG,
        description=("Estimate the external loads on a flexible instrument from the "
                     "curvature measured by fiber Bragg gratings. " + UNITS),
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for cmd in COMMANDS:
        p = sub.add_parser(cmd.name, help=cmd.help, description=cmd.description)
        cmd.add_arguments(p)
        p.set_defaults(run=cmd.run)
    return parser


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Warnings as one line on stderr, without the source line."""
    print(f"{PROG}: warning: {_one_line(message)}", file=sys.stderr)


def _one_line(err: BaseException) -> str:
    text = str(err) or type(err).__name__
    return " ".join(text.split())


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit status (0 on success).

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments without the program name (default: ``sys.argv[1:]``).
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except UsageError as err:
        print(f"{PROG}: error: {_one_line(err)} (see '{PROG} --help')", file=sys.stderr)
        return 2
    except SystemExit as exc:  # --help and --version
        return exc.code if isinstance(exc.code, int) else 0
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _show_warning
            return int(args.run(args))
    except UsageError as err:
        print(f"{PROG}: error: {_one_line(err)} (see '{PROG} {args.command} --help')",
              file=sys.stderr)
        return 2
    except ConvergenceError as err:
        print(f"{PROG}: rod solve failed: {_one_line(err)}", file=sys.stderr)
    except ValueError as err:
        print(f"{PROG}: error: {_one_line(err)}", file=sys.stderr)
    except FileNotFoundError as err:
        text = f"{err.filename}: no such file" if err.filename is not None else _one_line(err)
        print(f"{PROG}: error: {text}", file=sys.stderr)
    except OSError as err:
        print(f"{PROG}: error: {_one_line(err)}", file=sys.stderr)
    except RuntimeError as err:  # e.g. gtsam: an indeterminate system
        print(f"{PROG}: estimation failed: {_one_line(err)}", file=sys.stderr)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
