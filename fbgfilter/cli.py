"""Command-line interface: ``fbgfilter <command> [options]``.

Each subcommand is a :class:`Command` (a name, help text, a function that adds its
arguments and a function that runs it) listed in ``COMMANDS``; adding one is adding
an entry:

* ``demo`` — simulate the built-in scenario, track it with the UKF and the factor-graph
  smoother, write estimates and figures, print accuracy and speed per method;
* ``bend`` — solve the static rod under given loads, print its curvature, draw it;
* ``simulate`` — a named scenario -> a recording CSV and its configuration TOML;
* ``estimate`` — a recording -> estimates (CSV + NPZ) with one method;
* ``compare`` — several methods on one recording: accuracy (with truth) and speed; a
  method that fails is listed with its reason, the others are written (exit status 1);
* ``plot`` — estimates -> figures of force and location over time;
* ``live`` — frames from stdin or TCP -> one estimate line per frame on stdout.

The estimation knobs (``--process``, ``--process-noise``, ``--tune-frames``,
``--robust``, ``--gate``, ``--lag``) override the configuration's ``[estimation]`` keys
(:class:`EstimationOptions`). Every command that writes creates a missing output folder
and says so on the line that names the file (:func:`ensure_folder`).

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
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence, TextIO

import numpy as np

from . import __version__
# the trackers' method names and tuning default (no filterpy or gtsam behind them)
from .estimators.snapshot import ROBUST_REJECT, estimate_snapshot
from .misfit import MisfitWarning, combine_fits, warn_misfit
# --loads auto: the loads present are estimated per frame (a changing set); --loads
# auto-fixed: one hypothesis, the most probable over AUTO_SAMPLES frames
from .io.config import AUTO_LOADS
from .estimators.tracking import DEFAULT_TUNE_FRAMES, METHODS as TRACK_METHODS, track
from .rod import (ConvergenceError, DistributedLoad, ElasticRangeError, Load, PointLoad, Rod, RodSolution,
                  solve_static)
from .scenarios import DEFAULT_ROD as DEMO_ROD

__all__ = ["main", "Command", "COMMANDS", "METHODS", "MethodRun", "Progress",
           "EstimationOptions", "estimation_options", "estimate_recording", "tune_process",
           "read_inputs", "recording_sensor", "accuracy_table", "ensure_folder"]

PROG = "fbgfilter"
UNITS = ("Units are SI: lengths and arc lengths in m, forces in N, curvature in 1/m, "
         "time in s; Bragg wavelengths in nm and wavelength noise in pm.")
#: the units paragraph of each command's help (only what applies to that command)
COMMAND_UNITS = {
    "demo": ("Units: forces in N, locations in m (the table shows the force RMSE in mN and "
             "the location RMSE in mm), curvature in 1/m, time in s, frame rate in Hz."),
    "bend": ("Units: arc lengths in m, point forces in N, distributed forces per length "
             "in N/m, curvature in 1/m; the table shows the arc length s in mm and the tip "
             "position in mm."),
    "simulate": ("Units: curvature in 1/m, Bragg wavelengths in nm, curvature noise in "
                 "1/m, wavelength noise in pm, temperature drift in K, frame rate in Hz; "
                 "the truth columns in m and N."),
    "estimate": ("Units: the recording's t in s, curvature in 1/m or Bragg wavelengths in "
                 "nm; the estimates' forces in N (a distributed load's estimate is its "
                 "resultant) and locations in m; --lag in s; --robust in standard "
                 "deviations of the whitened residual; --process-noise per θ component in "
                 "θ²/s (random walk) or θ²/s³ (constant velocity), e.g. m²/s for a "
                 "location and N²/s for a force."),
    "compare": ("Units: the table shows the force RMSE in mN and the location RMSE in mm; "
                "the recording's t in s, curvature in 1/m or wavelengths in nm; --lag in "
                "s; --robust in standard deviations of the whitened residual; "
                "--process-noise per θ component in θ²/s (random walk) or θ²/s³ (constant "
                "velocity)."),
    "batch": ("Units: as for estimate; the summary shows the force RMSE in mN, the "
              "location RMSE in mm and the coverage in %."),
    "plot": "Units: force magnitude in N, location in mm, time in s.",
    "live": ("Units: t in s, curvature in 1/m or Bragg wavelengths in nm; the estimates' "
             "forces in N and locations in m; --timeout, --timescale and --lag in s."),
}
#: seed of the simulated noise of demo and simulate
DEFAULT_SEED = 1

#: every estimation method: the per-frame snapshot estimator and the trackers
METHODS = ("snapshot",) + tuple(TRACK_METHODS)
#: default smoother lag of "fixed-lag", s
DEFAULT_LAG = 0.1
#: frames sampled by --loads auto-fixed to choose the one load hypothesis of a recording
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
    if not args.no_figure:
        check_folder(args.out)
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
        created = ensure_folder(out)
        fig = plot.rod_figure(dense, loads, gratings=gratings,
                              title="fbgfilter bend: bent rod and curvature")
        path = plot.save_figure(fig, out / FIGURE_NAME)
        print(f"figure: {path}{created}")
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
    error : str
        Why the method failed (one line); ``series`` is then None.
    """

    method: str
    series: Any
    seconds: float
    note: str = ""
    error: str = ""

    @property
    def failed(self) -> bool:
        """The method raised (``error`` says why; ``series`` is None)."""
        return self.series is None

    @property
    def rate(self) -> float:
        """Frames per second (NaN for a failed run)."""
        if self.series is None:
            return float("nan")
        return len(self.series) / self.seconds if self.seconds > 0 else float("inf")


def _check_method(method: str) -> str:
    m = str(method).strip().lower()
    if m not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    return m


def _check_loads(spec: str, method: str) -> str:
    from .estimators.tracking import KALMAN_METHODS
    from .loads import parse_load_spec

    text = str(spec).strip().lower()
    if text == "auto-fixed":
        return text
    if text == "auto":
        if method != "snapshot" and method not in KALMAN_METHODS:
            raise ValueError(f"--loads auto (a changing set of loads: a bank of Kalman "
                             f"filters over the load hypotheses) needs snapshot or a Kalman "
                             f"method ({', '.join(KALMAN_METHODS)}), not {method}; "
                             f"--loads auto-fixed chooses one hypothesis for the whole "
                             f"recording and works with every method")
        return text
    try:
        n_point, n_dist = parse_load_spec(text)
    except ValueError as err:
        raise ValueError(f"--loads: {err}") from None
    if n_point + n_dist == 0:
        raise ValueError("--loads: the load model has no loads to estimate; give e.g. "
                         "point:1, point:2, dist:1 or point:1+dist:1")
    return text


def read_inputs(recording: Path, config_path: Path, instrument: Path | None = None):
    """Read a recording and its configuration and check that they belong together.

    ``instrument``: an instrument file (TOML or needle ``.json``) that replaces the
    configuration's rod, fiber and noise (``estimate --instrument``).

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
    if instrument is not None:
        inst = io.read_instrument(instrument)
        config = replace(config, rod=inst.rod, fiber=inst.fiber, instrument=inst)
        config_path = instrument
    data = io.read_recording(recording)
    M = config.stations.size
    if data.n_stations != M:
        raise ValueError(f"{recording}: the recording has {data.n_stations} stations but "
                         f"the configuration {config_path} has {M} gratings "
                         f"([fiber] stations_m); use the configuration written with the "
                         f"recording")
    if data.level == "wavelength" and data.n_cores != config.n_cores:
        raise ValueError(f"{recording}: the recording has {data.n_cores} cores per grating "
                         f"but the configuration {config_path} describes "
                         f"{config.n_cores or 'no'} cores (a fiber or calibration)")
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


def process_note(kind: str, *, kind_given: str, process_noise: Any, span: str,
                 seconds: float) -> str:
    """What the process step did, in words: tuned, chosen between the kinds, or taken as
    given."""
    if isinstance(process_noise, str) and process_noise == "auto":
        how = "chosen and tuned" if kind_given == "auto" else "tuned"
        return f"process {kind} {how} on {span} in {seconds:.1f} s"
    noise = ("the rod-scale process noise (untuned)" if isinstance(process_noise, str)
             else "the given process noise")
    if kind_given == "auto" and isinstance(process_noise, str):
        return f"process {kind} with {noise}, chosen on {span} in {seconds:.1f} s"
    return f"process {kind} with {noise}"


def _plural(n: int, word: str) -> str:
    """``"1 frame"``, ``"3 frames"``."""
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


# ---------------------------------------------------------------------------
# the estimation options (command line over configuration over defaults)
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class EstimationOptions:
    """The knobs of the estimators, resolved: a command-line option overrides the
    configuration's ``[estimation]`` key, which overrides the default.

    Attributes
    ----------
    process : str
        "auto", "random_walk" or "constant_velocity" (trackers).
    process_noise : "auto", "rod" or (n,) array
        Spectral density per θ component: θ²/s (random walk), θ²/s³ (constant velocity).
    robust : float, False or None
        Huber threshold, σ, of the factor graphs and the snapshot estimator; False: off;
        None: the method's default.
    gate : float, False or None
        NIS gate probability of the Kalman filters; False: off; None: the default.
    lag : float
        Smoother lag of "fixed-lag", s.
    tune_frames : int
        Frames the process tuning scores.
    axial : "auto", True or False
        Point loads' axial forces (``axial`` of :func:`fbgfilter.track`).
    explicit : frozenset of str
        The options given on the command line: one that applies to none of the methods
        run is an error (a configuration key that does not apply is not used).
    """

    process: str = "auto"
    process_noise: Any = "auto"
    robust: float | bool | None = None
    gate: float | bool | None = None
    lag: float = DEFAULT_LAG
    tune_frames: int = DEFAULT_TUNE_FRAMES
    axial: bool | str = "auto"
    explicit: frozenset = frozenset()

    def for_method(self, method: str) -> dict[str, Any]:
        """The options that apply to ``method`` (as keyword arguments of
        :func:`estimate_recording`)."""
        kw: dict[str, Any] = {}
        if method in TRACK_METHODS:
            kw.update(process=self.process, process_noise=self.process_noise,
                      tune_frames=self.tune_frames)
        if _applies("robust", method):
            kw["robust"] = self.robust
        if _applies("gate", method):
            kw["gate"] = self.gate
        if _applies("lag", method):
            kw["lag"] = self.lag
        kw["axial"] = self.axial
        return kw


#: the command-line option of each estimation option
OPTION_FLAGS = {"process": "--process", "process_noise": "--process-noise",
                "robust": "--robust", "gate": "--gate", "lag": "--lag",
                "tune_frames": "--tune-frames", "axial": "--axial"}
#: the methods each option applies to, in words (for the messages)
_APPLIES_TO = {
    "process": "the trackers (every method but snapshot)",
    "process_noise": "the trackers (every method but snapshot)",
    "tune_frames": "the trackers (every method but snapshot)",
    "robust": "the factor graphs (smoother, isam2, fixed-lag) and snapshot; the Kalman "
              "filters gate outliers instead (--gate)",
    "gate": "the Kalman filters (ekf, iekf, ukf and their -rts smoothers); the factor "
            "graphs and snapshot use --robust instead",
    "lag": "fixed-lag",
    "axial": "every method",
}


def _applies(option: str, method: str) -> bool:
    from .estimators.tracking import GRAPH_METHODS, KALMAN_METHODS

    if option in ("process", "process_noise", "tune_frames"):
        return method in TRACK_METHODS
    if option == "robust":
        return method in GRAPH_METHODS or method == "snapshot"
    if option == "gate":
        return method in KALMAN_METHODS
    if option == "axial":
        return True
    return method == "fixed-lag"


def check_applicable(options: EstimationOptions, methods: Sequence[str]) -> None:
    """Refuse a command-line option that applies to none of ``methods``."""
    for name in sorted(options.explicit):
        if not any(_applies(name, m) for m in methods):
            which = ", ".join(methods)
            raise ValueError(f"{OPTION_FLAGS[name]} does not apply to {which}: it is for "
                             f"{_APPLIES_TO[name]}")


def _parse_off_or_number(text: str, flag: str, what: str, check) -> float | bool:
    t = str(text).strip().lower()
    if t in ("off", "false", "none", "no"):
        return False
    try:
        value = float(t)
    except ValueError:
        raise ValueError(f"{flag} must be {what} or 'off', got {text!r}") from None
    if not (np.isfinite(value) and check(value)):
        raise ValueError(f"{flag} must be {what} or 'off', got {text!r}")
    return value


def parse_robust(text: str) -> float | bool:
    """``--robust T`` (a Huber threshold in σ) or ``off``."""
    return _parse_off_or_number(text, "--robust", "a positive Huber threshold in σ "
                                "(e.g. 1.345)", lambda v: v > 0)


def parse_gate(text: str) -> float | bool:
    """``--gate P`` (a probability in (0, 1)) or ``off``."""
    return _parse_off_or_number(text, "--gate", "a gate probability in (0, 1) (e.g. "
                                "0.999)", lambda v: 0 < v < 1)


def parse_process_noise(text: str) -> str | tuple[float, ...]:
    """``--process-noise auto|rod|q1,q2,...`` (densities per θ component)."""
    t = str(text).strip().lower()
    if t in ("auto", "rod"):
        return t
    try:
        q = tuple(float(v) for v in t.split(","))
    except ValueError:
        raise ValueError(f"--process-noise must be auto, rod or comma-separated densities "
                         f"(one per θ component: θ²/s for a random walk, θ²/s³ for "
                         f"constant velocity), got {text!r}") from None
    if not all(np.isfinite(v) and v >= 0 for v in q):
        raise ValueError(f"--process-noise densities must be non-negative and finite, got "
                         f"{text!r}")
    return q


def estimation_options(args: argparse.Namespace, config) -> EstimationOptions:
    """The options of a run: each command-line option given (not None) over the
    configuration's key (not None) over the default."""
    from .io.config import check_estimation_option

    parsers = {"robust": parse_robust, "gate": parse_gate,
               "process_noise": parse_process_noise,
               "axial": lambda t: {"on": True, "off": False}.get(str(t).strip().lower(), t)}
    values: dict[str, Any] = {}
    explicit = set()
    for name, flag in OPTION_FLAGS.items():
        given = getattr(args, name, None)
        if given is not None:
            value = parsers[name](given) if name in parsers else given
            try:
                value = check_estimation_option(name, value)
            except ValueError as err:
                raise ValueError(f"{flag}: {err}") from None
            values[name] = value
            explicit.add(name)
        elif config is not None and getattr(config, name) is not None:
            values[name] = getattr(config, name)
    return EstimationOptions(explicit=frozenset(explicit), **values)


def saved_process(path: Path | None, args: argparse.Namespace, sensor, loads: str):
    """The process model of ``--process-from`` (None without it), checked against the
    sensor's noise and the loads; an error if --process, --process-noise or
    --tune-frames is given too (they would be ignored)."""
    if path is None:
        return None
    if str(loads).strip().lower() == "auto":
        raise ValueError("--process-from does not apply to --loads auto: the changing set "
                         "tracks a bank of load hypotheses, each with its own process model "
                         "tuned on the recording, and the file holds one load model's; drop "
                         "--process-from, or give that load model (--loads SPEC)")
    clash = [flag for name, flag in (("process", "--process"),
                                     ("process_noise", "--process-noise"),
                                     ("tune_frames", "--tune-frames"))
             if getattr(args, name, None) is not None]
    if clash:
        raise ValueError(f"--process-from takes the place of {', '.join(clash)}: give one "
                         f"or the other")
    from .io.estimates import read_process

    fixed = None if str(loads).strip().lower() in AUTO_LOADS else loads
    return read_process(path, sensor=sensor, loads=fixed)


def _check_process_noise(q, sensor, loads: str) -> Any:
    """Densities of the right length (one per θ component of the model, dT included)."""
    if isinstance(q, str):
        return q
    names = list(sensor.model(loads).names)
    if len(q) != len(names):
        raise ValueError(f"--process-noise / process_noise: {len(q)} values for "
                         f"{len(names)} θ components ({', '.join(names)}); give one density "
                         f"per component (θ²/s for a random walk, θ²/s³ for constant "
                         f"velocity)")
    return np.asarray(q, dtype=float)


def _graph_robust(robust: float | bool | None) -> float | bool | None:
    """The ``robust`` argument :func:`track` gets for a factor graph: a threshold, None
    (the graph's default) or False (``--robust off``: no robust loss).

    Graphs with a robust default (``graph.DEFAULT_ROBUST``) take False for "off". Graphs
    without one take only a threshold or None — None is Gaussian there — so False is
    passed as None (tests/test_cli.py::test_robust_off_and_on_reach_the_smoother checks
    that "off" is Gaussian either way).
    """
    from .estimators import graph

    if robust is False and not hasattr(graph, "DEFAULT_ROBUST"):
        return None
    return robust


def tune_process(sensor, data, loads: str, *, process: str = "auto",
                 process_noise: Any = "auto", gate: float | bool | None = None,
                 tune_frames: int = DEFAULT_TUNE_FRAMES, axial: bool | str = "auto"):
    """The process model :func:`~fbgfilter.estimators.tracking.track` chooses and tunes on
    ``tune_frames`` frames spread over the recording (shared by every tracker in a
    comparison); ``process`` is "auto", "random_walk" or "constant_velocity",
    ``process_noise`` "auto", "rod" or the densities per θ component, ``gate`` the
    gate of the tuning's EKF passes.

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
    process_noise = _check_process_noise(process_noise, sensor, loads)
    start = time.perf_counter()
    # the frames track() itself would tune on; one EKF pass over them afterwards
    idx = tuning_frames(data.n_frames, k)
    with warnings.catch_warnings():
        # the run with the tuned process says how the track fits, once
        warnings.simplefilter("ignore", MisfitWarning)
        warnings.filterwarnings("ignore", "the track was re-acquired", RuntimeWarning)
        series = track(sensor, data.times[idx], np.asarray(data.data)[idx], loads=loads,
                       method="ekf", process=process, process_noise=process_noise,
                       gate=gate, tune_frames=idx.size, axial=axial)
    return series.diagnostics["process"], time.perf_counter() - start


def _choose_hypothesis(sensor, data, robust: float | None = None) -> tuple[str, str]:
    """The most frequent "auto" hypothesis over up to AUTO_SAMPLES evenly spaced frames
    (each fitted with the Huber threshold ``robust``, if given)."""
    frames = np.unique(np.linspace(0, data.n_frames - 1, AUTO_SAMPLES).round().astype(int))
    votes: Counter[str] = Counter()
    for k in frames:
        try:
            with warnings.catch_warnings():   # the chosen spec's run reports the misfit
                warnings.simplefilter("ignore", MisfitWarning)
                est = estimate_snapshot(sensor, data.data[k], "auto", robust=robust)
        except (ValueError, ConvergenceError):
            continue
        spec = est.load_model.spec
        if spec != "none":
            votes[spec] += 1
    if not votes:
        raise ValueError("--loads auto-fixed: no sampled frame shows a load; give a fixed "
                         "load model such as point:1, or --loads auto (a changing set)")
    spec, n = votes.most_common(1)[0]
    return spec, (f"loads auto-fixed: {spec} (most probable in {n} of {len(frames)} "
                  f"sampled frames)")


def _snapshot_series(sensor, data, spec: str, progress: Progress,
                     robust: float | None = None, axial: bool | str = "auto"):
    """Per-frame snapshot estimates, each warm-started from the previous one; frames that
    cannot be estimated (dropped, too few gratings, failed fit) are NaN and rejected.
    With ``robust`` (Huber threshold, σ) the diagnostics hold "downweighted" (T,), the
    whitened components down-weighted per frame. The axial forces are decided once for
    the recording (``axial="auto"`` as in ``fg.track``: the point loads of ``spec`` get
    theirs when the evidence on a few informative frames calls for it), so that every
    frame has the same layout; the decision is ``diagnostics["axial"]``."""
    from .estimate import EstimateSeries
    from .estimators.initialisation import recording_axial_choice

    lm = sensor.load_model(spec, axial is True)
    choice = None
    if lm.n_plain and axial == "auto":
        choice = recording_axial_choice(sensor.model(lm),
                                        sensor.model_measurements(np.asarray(data.data)))
        lm = sensor.load_model(choice.spec)
        spec = lm.spec
    T, n = data.n_frames, lm.n_params
    mean = np.full((T, n), np.nan)
    cov = np.full((T, n, n), np.nan)
    rejected = np.ones(T, bool)
    downweighted = np.zeros(T, int)
    dropped = np.zeros(T, int)
    components = np.zeros(T, int)
    prev = None
    fits = []
    beyond = np.zeros(T, bool)
    with warnings.catch_warnings():
        # one summary line for the run instead of one per frame (below)
        warnings.simplefilter("ignore", MisfitWarning)
        for k in range(T):
            frame = data.data[k]
            if np.all(np.isnan(frame)):  # dropped frame: keep the warm start
                progress.count(k + 1, T)
                continue
            try:
                est = estimate_snapshot(sensor, frame, spec, initial=prev, robust=robust,
                                        time=float(data.times[k]), axial=False)
            except ElasticRangeError:
                beyond[k] = True
                prev = None
            except (ValueError, ConvergenceError):
                prev = None
            else:
                mean[k], cov[k], rejected[k] = est.mean, est.cov, False
                downweighted[k] = est.diagnostics.get("downweighted", 0)
                components[k] = est.diagnostics["n_valid"]
                dropped[k] = est.diagnostics.get("rejected_components", 0)
                fits.append(est.fit)
                prev = est
            progress.count(k + 1, T)
    fit = combine_fits(fits, beyond_elastic=int(beyond.sum()))
    warn_misfit(fit, "snapshot")
    diag: dict[str, Any] = {"method": "snapshot", "beyond_elastic_range": beyond}
    if choice is not None:
        diag["axial"] = choice
    if robust is not None:
        diag.update(robust=robust, downweighted=downweighted, components=components,
                    rejected_components=dropped)
    return EstimateSeries(data.times, mean, cov, lm.names, lm, rejected=rejected,
                          diagnostics=diag, sensor=sensor, fit=fit)


def _snapshot_changing_series(sensor, data, progress: Progress, robust: float | None = None,
                              axial: bool | str = "auto"):
    """Per-frame snapshot estimates with the hypothesis chosen per frame among the
    changing set's (:data:`~fbgfilter.estimators.multiple_model.DEFAULT_HYPOTHESES`),
    in the padded layout of ``fg.track(..., loads="auto")`` (``present``,
    ``hypothesis_specs``, ``hypothesis_probabilities``; absent loads NaN). Each frame
    is warm-started from the previous one; ``axial=True`` makes every point load axial
    (else none: a layout of one axial flag)."""
    from .estimate import EstimateSeries
    from .estimators.multiple_model import DEFAULT_HYPOTHESES, padded_load_model, slot_index

    flag = axial is True
    specs = tuple(DEFAULT_HYPOTHESES)
    models = [sensor.load_model(h, flag) for h in specs]
    padded = padded_load_model(models)
    T, H = data.n_frames, len(specs)
    prob = np.full((T, H), np.nan)
    present = np.zeros((T, padded.n_loads), bool)
    rejected = np.ones(T, bool)
    rows: list[tuple[int, Any]] = []
    fits, prev = [], None
    beyond = np.zeros(T, bool)
    counts = {(lm.n_point, lm.n_dist): i for i, lm in enumerate(models)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MisfitWarning)   # one line for the run (below)
        for k in range(T):
            frame = data.data[k]
            if np.all(np.isnan(frame)):
                progress.count(k + 1, T)
                continue
            try:
                est = estimate_snapshot(sensor, frame, "auto", hypotheses=specs,
                                        initial=prev, robust=robust,
                                        time=float(data.times[k]), axial=flag)
            except ElasticRangeError:
                beyond[k], prev = True, None
            except (ValueError, ConvergenceError):
                prev = None
            else:
                rows.append((k, est))
                for hyp in est.diagnostics.get("hypotheses", ()):
                    lm = sensor.load_model(hyp.spec, flag)
                    i = counts.get((lm.n_point, lm.n_dist))
                    if i is not None:
                        prob[k, i] = np.nansum([prob[k, i], hyp.probability])
                rejected[k] = False
                fits.append(est.fit)
                prev = est
            progress.count(k + 1, T)
    extra = list(rows[0][1].names[rows[0][1].load_model.n_params:]) if rows else []
    names = tuple(padded.names) + tuple(extra)
    n = len(names)
    mean = np.full((T, n), np.nan)
    cov = np.full((T, n, n), np.nan)
    for k, est in rows:
        lm = est.load_model
        idx = np.r_[slot_index(lm, padded), padded.n_params + np.arange(len(extra))]
        idx = idx.astype(int)
        mean[k, idx] = est.mean
        cov[k][np.ix_(idx, idx)] = est.cov
        present[k, :lm.n_point] = True
        present[k, padded.n_point:padded.n_point + lm.n_dist] = True
    # frames without an estimate: no hypothesis is preferred
    prob[rejected] = 1.0 / H
    prob = np.nan_to_num(prob, nan=0.0)
    fit = combine_fits(fits, beyond_elastic=int(beyond.sum()))
    warn_misfit(fit, "snapshot (loads auto)")
    diag: dict[str, Any] = {"method": "snapshot", "beyond_elastic_range": beyond}
    return EstimateSeries(data.times, mean, cov, names, padded, rejected=rejected,
                          diagnostics=diag, sensor=sensor, fit=fit, present=present,
                          hypothesis_specs=specs, hypothesis_probabilities=prob)


def changing_set_note(series) -> str:
    """One line on a changing set of loads: the hypotheses, the share of the frames
    (with an estimate) per number of loads, the changes of that number and, for a
    tracker, where its process noise was tuned."""
    n = np.asarray(series.n_loads)
    valid = ~np.asarray(series.rejected, bool)
    counts = np.bincount(n[valid], minlength=series.load_model.n_loads + 1) \
        if valid.any() else np.zeros(series.load_model.n_loads + 1, int)
    share = ", ".join(f"{_plural(c, 'load')} {100 * m / max(1, valid.sum()):.1f} %"
                      for c, m in enumerate(counts))
    changes = int(np.sum(np.diff(n[valid]) != 0)) if valid.sum() > 1 else 0
    text = (f"loads auto: hypotheses {', '.join(series.hypothesis_specs)}; frames per "
            f"count: {share} (of {_plural(int(valid.sum()), 'frame')} with an estimate); "
            f"{_plural(changes, 'change')} of the count")
    tuned = series.diagnostics.get("tuned_on")
    if tuned:
        a, b = tuned["frames"]
        text += f"; process noise tuned on frames {a}-{b} ({tuned['hypothesis']})"
    elif series.diagnostics.get("method", series.method) != "snapshot":
        text += "; rod-scale process noise (not tuned)"
    return text


def _changing_set_run(sensor, data, method: str, *, process, process_noise, gate,
                      tune_frames: int, axial, progress: Progress) -> MethodRun:
    """``fg.track(..., loads="auto")`` over a recording (a bank of Kalman filters over
    load hypotheses, each tuned on the recording)."""
    if not (process is None or isinstance(process, str)):
        raise ValueError("--loads auto tracks a bank of load hypotheses, each with its own "
                         "process model tuned on the recording: a saved process model "
                         "(--process-from) is of one load model; drop --process-from, or "
                         "give a fixed --loads")
    if not isinstance(process_noise, str):
        raise ValueError("--loads auto takes --process-noise auto or rod (the hypotheses "
                         "have different numbers of θ components); give a fixed --loads "
                         "to set the densities")
    start = time.perf_counter()
    with progress.stage(f"{method}, loads auto"):
        series = track(sensor, data.times, np.asarray(data.data), loads="auto",
                       method=method, process=process or "auto",
                       process_noise=process_noise, gate=gate, tune_frames=tune_frames,
                       axial=axial)
    return MethodRun(method, series, time.perf_counter() - start, changing_set_note(series))


def estimate_recording(sensor, data, method: str, loads: str, *, process=None,
                       process_noise: Any = "auto", robust: float | bool | None = None,
                       gate: float | bool | None = None, lag: float = DEFAULT_LAG,
                       tune_frames: int = DEFAULT_TUNE_FRAMES,
                       progress: Progress | None = None,
                       axial: bool | str = "auto") -> MethodRun:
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
        Load-model spec ("point:1", ...), "auto" (snapshot: the hypothesis chosen per
        frame; Kalman methods: ``fg.track(..., loads="auto")``, a changing set of loads)
        or "auto-fixed" (one hypothesis, the most probable over AUTO_SAMPLES frames, for
        the whole recording; every method).
    process : ProcessModel or str, optional
        Trackers: a tuned process model (e.g. from :func:`tune_process`), or the kind
        ("auto", "random_walk", "constant_velocity") to tune here (a given kind with
        ``process_noise`` "rod" or densities has nothing to tune: the run builds it).
        Default: "auto" (as :func:`~fbgfilter.estimators.tracking.track`).
    process_noise : "auto", "rod" or (n,) array
        Trackers, when the process is tuned here: the densities per θ component (θ²/s
        random walk, θ²/s³ constant velocity) or how to find them.
    robust : float, False or None
        Huber threshold (σ) of the factor graphs and snapshot; False: off; None: the
        method's default (robust for the graphs as their tracker defines it, Gaussian
        for snapshot).
    gate : float, False or None
        NIS gate probability of the Kalman filters (and the tuning passes); False: off.
    lag : float
        Smoother lag of "fixed-lag", s.
    tune_frames : int
        Frames used when the process noise is tuned here.
    progress : Progress, optional
    axial : "auto", True or False
        Point loads' axial forces, as :func:`fbgfilter.track` (snapshot: decided once for
        the recording too).

    Returns
    -------
    MethodRun
    """
    from .estimators.tracking import GRAPH_METHODS, KALMAN_METHODS

    method = _check_method(method)
    loads = _check_loads(loads, method)
    progress = progress or Progress(enabled=False)
    note = ""
    if method == "fixed-lag" and not (np.isfinite(lag) and lag > 0):
        raise ValueError(f"--lag must be positive (s), got {lag}")
    if loads == "auto-fixed":
        loads, note = _choose_hypothesis(sensor, data, robust if method == "snapshot"
                                         and robust else None)
    if method == "snapshot":
        robust = robust if robust else None   # False (off) and None (default): Gaussian
        start = time.perf_counter()
        with progress.stage("snapshot"):
            if loads == "auto":
                series = _snapshot_changing_series(sensor, data, progress, robust=robust,
                                                   axial=axial)
            else:
                series = _snapshot_series(sensor, data, loads, progress, robust=robust,
                                          axial=axial)
        if loads == "auto":
            note = changing_set_note(series)
        return MethodRun(method, series, time.perf_counter() - start, note)
    if loads == "auto":
        return _changing_set_run(sensor, data, method, process=process,
                                 process_noise=process_noise, gate=gate,
                                 tune_frames=tune_frames, axial=axial, progress=progress)
    options: dict[str, Any] = {}
    if process is None or isinstance(process, str):
        process_kind = process or "auto"
        if process_kind == "auto" or isinstance(process_noise, str) and process_noise == "auto":
            with progress.stage("tuning the process noise"):
                process, tune_s = tune_process(sensor, data, loads, process=process_kind,
                                               process_noise=process_noise,
                                               gate=gate if method in KALMAN_METHODS
                                               else None, tune_frames=tune_frames,
                                               axial=axial)
            note = process_note(process.kind, kind_given=process_kind,
                                process_noise=process_noise,
                                span=_tuning_span(tune_frames, data.n_frames),
                                seconds=tune_s)
        else:
            # nothing to choose or tune: the run builds the process model of the given
            # kind and noise itself (no separate pass over the recording)
            process = process_kind
            options["process_noise"] = _check_process_noise(process_noise, sensor, loads)
            note = process_note(process_kind, kind_given=process_kind,
                                process_noise=process_noise, span="", seconds=0.0)
    if method in KALMAN_METHODS:
        options["gate"] = gate
    if method in GRAPH_METHODS:
        options["robust"] = _graph_robust(robust)
    if method == "fixed-lag":
        options["lag"] = lag
    start = time.perf_counter()
    with progress.stage(method):
        series = track(sensor, data.times, np.asarray(data.data), loads=loads,
                       method=method, process=process, axial=axial, **options)
    return MethodRun(method, series, time.perf_counter() - start, note)


def _truth_for(data, series):
    """The recording's truth (T, n) if it is of the series' load model, else None."""
    lm = series.load_model
    if data.truth is None or tuple(data.truth_names) != tuple(lm.names):
        return None
    return np.asarray(data.truth)


def accuracy_table(runs: Sequence[MethodRun], truth_of: Callable[[Any], Any] | None = None
                   ) -> str:
    """A text table: force RMSE (mN), location RMSE (mm), 95 % coverage, the frames
    scored and speed (frames/s) per method; accuracy columns show "-" without a matching
    truth, and a failed method shows its reason. RMSE and coverage are over the frames
    that have an estimate (and a finite truth): "frames scored"."""
    from .metrics import score

    head = (f"{'method':<10} {'force RMSE [mN]':>16} {'location RMSE [mm]':>19} "
            f"{'95% coverage':>13} {'frames scored':>14} {'speed [frames/s]':>17}")
    lines = [head, "-" * len(head)]
    for r in runs:
        if r.failed:
            lines.append(f"{r.method:<10} failed: {r.error}")
            continue
        truth = truth_of(r.series) if truth_of is not None else None
        if truth is not None:
            acc = score(r.series, truth)
            cells = (_fixed(1e3 * acc.force_rmse, 16, 3), _fixed(1e3 * acc.location_rmse, 19, 3),
                     _fixed(100 * acc.coverage, 11, 1) + " %",
                     f"{f'{acc.n_frames}/{len(r.series)}':>14}")
        else:
            cells = (f"{'-':>16}", f"{'-':>19}", f"{'-':>13}", f"{'-':>14}")
        lines.append(f"{r.method:<10} {' '.join(cells)} {r.rate:17.0f}")
    return "\n".join(lines)


def _fixed(x: float, width: int, digits: int) -> str:
    """A number, or "-" when it could not be computed (e.g. no present load)."""
    return f"{x:{width}.{digits}f}" if np.isfinite(x) else f"{'-':>{width}}"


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


#: what a method may raise on a recording (reported per method by compare)
ESTIMATION_ERRORS = (ValueError, ConvergenceError, RuntimeError, ArithmeticError,
                     np.linalg.LinAlgError)


def _run_methods(sensor, data, methods: Sequence[str], loads: str,
                 options: EstimationOptions, *, progress: Progress, process=None
                 ) -> tuple[list[MethodRun], float]:
    """Run several methods; the trackers share one tuned process model (or ``process``,
    a saved one). A method that fails (or a tuning that fails, for the trackers) gives a
    run with its one-line ``error``; the others still run."""
    for m in methods:
        _check_loads(loads, m)
    check_applicable(options, methods)
    loads = str(loads).strip().lower() if str(loads).strip().lower() in AUTO_LOADS \
        else loads
    if loads == "auto-fixed":   # one choice for every method
        loads, note = _choose_hypothesis(sensor, data, None)
        print(note)
    proc, tune_s, tune_error = process, 0.0, ""
    trackers = [m for m in methods if m != "snapshot"]
    # loads auto: each method's bank tunes its own hypotheses' process noise
    if trackers and proc is None and loads != "auto":
        gate = options.gate if any(_applies("gate", m) for m in trackers) else None
        try:
            with progress.stage("tuning the process noise"):
                proc, tune_s = tune_process(sensor, data, loads, process=options.process,
                                            process_noise=options.process_noise,
                                            gate=gate, tune_frames=options.tune_frames,
                                            axial=options.axial)
        except ESTIMATION_ERRORS as err:
            tune_error = f"process tuning failed: {_one_line(err)}"
    runs = []
    for m in methods:
        if m != "snapshot" and tune_error:
            runs.append(MethodRun(m, None, 0.0, error=tune_error))
            continue
        kw = options.for_method(m)
        if loads != "auto" or proc is not None:
            kw["process"] = proc
        try:
            runs.append(estimate_recording(sensor, data, m, loads, progress=progress, **kw))
        except ESTIMATION_ERRORS as err:
            runs.append(MethodRun(m, None, 0.0, error=_one_line(err)))
    return runs, tune_s


def _recording_report(data) -> list[str]:
    """What the reader found, said once: the missing data (NaN cells, frames with a
    missing value, dropped frames: every value NaN) in one line, then the reader's other
    warnings (its own count of NaN cells is this line)."""
    z = np.asarray(data.data, dtype=float)
    nan = np.isnan(z)
    cells = int(nan.sum())
    dropped = int(np.all(nan, axis=tuple(range(1, z.ndim))).sum())
    partial = int(np.any(nan, axis=tuple(range(1, z.ndim))).sum()) - dropped
    lines = []
    if cells:
        kept = z[~np.all(nan, axis=tuple(range(1, z.ndim)))]
        n_cells = int(np.isnan(kept).sum())
        lines.append(f"missing data: {_plural(dropped, 'dropped frame')} (every value NaN) "
                     f"and {_plural(n_cells, 'NaN cell')} in "
                     f"{_plural(partial, 'other frame')} (missing gratings), of "
                     f"{_plural(data.n_frames, 'frame')}")
    lines += [w for w in data.warnings if "kept as NaN" not in w]
    return lines


def _expected_huber_fraction(c: float) -> float:
    """P(|e| > c) for a standard normal e: the share of clean components a Huber
    threshold c down-weights."""
    from math import erfc, sqrt

    return erfc(c / sqrt(2.0))


def _dropped_frames(data) -> np.ndarray:
    z = np.asarray(data.data, dtype=float)
    return np.all(np.isnan(z), axis=tuple(range(1, z.ndim)))


def _run_summary(run: MethodRun, data) -> str:
    """``<method>: T frames, loads …, seconds (rate); R rejected frames (D dropped
    frames have no data)`` and what a robust method down-weighted."""
    dropped = _dropped_frames(data)
    rejected = int(np.sum(np.asarray(run.series.rejected, bool) & ~dropped))
    what = ("without an estimate (the fit failed or too few gratings)"
            if run.method == "snapshot" else "rejected as outliers")
    spec = run.series.load_model.spec
    if run.series.hypothesis_specs is not None:
        spec = f"auto (up to {spec})"
    text = (f"{run.method}: {data.n_frames} frames, loads {spec}, "
            f"{run.seconds:.2f} s ({run.rate:.0f} frames/s); "
            f"{_plural(rejected, 'frame')} {what}")
    if dropped.any():
        text += f", {_plural(int(dropped.sum()), 'dropped frame')} (no data)"
    fit = run.series.fit
    if fit is not None and fit.dof > 0:
        text += f"; fit χ²/dof {fit.reduced_chi2:.3g} (p {fit.p_value:.2g})"
    diag = run.series.diagnostics
    if run.method == "snapshot" and "components" in diag:   # snapshot with --robust
        dw = np.asarray(diag["downweighted"])
        text += (f"; robust (Huber, {diag['robust']:g} σ): {int(dw.sum())} of "
                 f"{_plural(int(np.sum(diag['components'])), 'component')} down-weighted "
                 f"({100 * _expected_huber_fraction(diag['robust']):.0f} % expected "
                 f"without outliers), {int(np.sum(diag['rejected_components']))} of them "
                 f"beyond {ROBUST_REJECT:g} σ dropped")
    elif "downweighted_rows" in diag:   # a factor graph that counts its rows
        rows = np.asarray(diag["downweighted_rows"])
        if diag.get("robust"):
            text += (f"; robust (Huber, {diag['robust']:g} σ): "
                     f"{_plural(int(rows.sum()), 'measurement row')} down-weighted in "
                     f"{_plural(int(np.sum(rows > 0)), 'frame')}")
    elif "robust_weight" in diag:   # a factor graph
        w = np.asarray(diag["robust_weight"], dtype=float)
        n = int(np.sum(np.isfinite(w) & (w < 1.0 - 1e-9)))
        if n:
            text += f"; robust: {_plural(n, 'frame')} down-weighted"
    return text


# ---------------------------------------------------------------------------
# shared arguments
# ---------------------------------------------------------------------------
def _add_estimation_arguments(p: argparse.ArgumentParser) -> None:
    """The estimation options; each overrides the configuration's [estimation] key,
    which overrides the default (docs/file-formats.md)."""
    g = p.add_argument_group(
        "estimation options", "each overrides the configuration's [estimation] key of the "
        "same name (lag: lag_s), which overrides the default. An option is used by the "
        "methods it applies to; given here for none of the methods run, it is an error "
        "(a configuration key is then not used)")
    g.add_argument("--process", choices=("auto", "random_walk", "constant_velocity"),
                   default=None,
                   help="trackers: motion model of the loads; auto: the one with the "
                        "larger innovation likelihood (default: auto)")
    g.add_argument("--process-noise", metavar="auto|rod|Q1,Q2,...", default=None,
                   help="trackers: process-noise spectral density, one value per θ "
                        "component in the order of the estimates' columns (e.g. p0.s, "
                        "p0.fx, p0.fy[, dT]): θ²/s for a random walk, θ²/s³ for constant "
                        "velocity (m²/s, N²/s, K²/s, ...; with --process auto values are a "
                        "random walk's); auto: rod-scale density tuned on --tune-frames "
                        "frames; rod: the rod-scale density untuned (default: auto)")
    g.add_argument("--tune-frames", metavar="N", type=int, default=None,
                   help=f"trackers: frames, spread over the recording, used to choose and "
                        f"tune the process noise (default: {DEFAULT_TUNE_FRAMES})")
    g.add_argument("--process-from", metavar="ESTIMATES.csv", type=Path, default=None,
                   help="trackers: use the process model saved with earlier estimates "
                        "(chosen and tuned there) instead of tuning; it must have been "
                        "tuned for the same loads and noise. Takes the place of --process, "
                        "--process-noise and --tune-frames (giving one of them too is an "
                        "error)")
    g.add_argument("--robust", metavar="T|off", default=None,
                   help="factor graphs (smoother, isam2, fixed-lag) and snapshot: Huber "
                        "threshold in standard deviations of the whitened residual, e.g. "
                        "1.345; off: Gaussian (default: the method's own — the factor "
                        "graphs' robust default, snapshot: off)")
    g.add_argument("--gate", metavar="P|off", default=None,
                   help="Kalman filters (ekf, iekf, ukf, *-rts): NIS gate probability, a "
                        "frame beyond it is rejected as an outlier; off: no gating "
                        "(default: 0.999)")
    g.add_argument("--lag", metavar="S", type=float, default=None,
                   help=f"fixed-lag: smoother lag, s (default: {DEFAULT_LAG})")
    g.add_argument("--axial", choices=("auto", "on", "off"), default=None,
                   help="point loads' axial force: auto: estimated when the recording calls "
                        "for it (decided once from a few informative frames); on: every "
                        "point load; off: only the loads written pointz (default: auto)")
    p.add_argument("--no-temperature", action="store_true",
                   help="wavelength recordings: do not track a uniform temperature "
                        "change dT (K)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")


def ensure_folder(folder: Path) -> str:
    """Create a missing output folder (the one rule of every command that writes).

    Returns
    -------
    str
        " (created folder <folder>)" when it was created, else "" — appended to the
        summary line that names the file written.

    Raises
    ------
    ValueError
        ``folder`` exists and is not a folder.
    """
    folder = Path(folder)
    if folder.exists():
        if not folder.is_dir():
            raise ValueError(f"{folder}: exists and is not a folder")
        return ""
    folder.mkdir(parents=True)
    return f" (created folder {folder})"


def check_folder(folder: Path, flag: str = "--out") -> None:
    """Fail early (before any work) when an output folder cannot be one: the path, or
    its nearest existing parent, is a file."""
    folder = Path(folder)
    for f in (folder, *folder.parents):
        if f.exists():
            if not f.is_dir():
                raise ValueError(f"{flag} {folder}: {f} exists and is not a folder")
            return


#: the help of --loads (estimate, compare, batch)
LOADS_HELP = ("load model: point:1, point:2, dist:1, point:1+dist:1, ...; auto: the loads "
              "present are estimated in every frame, a changing set (snapshot: the most "
              "probable of none, point:1, point:2 per frame; ekf, iekf, ukf and their -rts "
              "smoothers: a bank of Kalman filters over those hypotheses, fg.track(..., "
              "loads='auto'), writing n_loads and p_<spec> columns; not with --process-from "
              "or explicit --process-noise densities); auto-fixed: one hypothesis, the most "
              "probable over 10 sampled frames, for the whole recording: for the factor "
              "graphs, a saved process (--process-from), or a count known not to change "
              "(default: the configuration's [estimation] loads)")


def _recording_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("recording", metavar="RECORDING.csv", type=Path,
                   help="recording: t (s) and u1_<j>, u2_<j> (1/m) or wl_<j>_<k> (nm) "
                        "columns (docs/file-formats.md)")
    p.add_argument("--config", metavar="CONFIG.toml", type=Path, required=True,
                   help="rod, fiber (grating stations in m), noise (1/m, pm) and "
                        "estimation settings")
    p.add_argument("--loads", metavar="SPEC", default=None, help=LOADS_HELP)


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
    p.add_argument("--seed", metavar="N", type=int, default=DEFAULT_SEED,
                   help="seed of the simulated noise (default: %(default)s, as simulate)")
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
    check_folder(out)
    with progress.stage(f"simulating {DEMO_SCENARIO}"):
        sim = simulate_scenario(DEMO_SCENARIO, rng=np.random.default_rng(args.seed),
                                frames=args.frames, rate=args.rate)
    created = ensure_folder(out)
    rec_path, cfg_path = out / "demo_recording.csv", out / "demo_config.toml"
    config = _write_simulation(sim, rec_path, cfg_path)
    data = io.read_recording(rec_path)
    spec = sim.load_model.spec

    print(f"fbgfilter demo: {DEMO_SCENARIO} — {SCENARIOS[DEMO_SCENARIO].description}")
    print(f"rod: L = {config.rod.length:g} m, diameter {1e3 * config.rod.diameter:g} mm, "
          f"E = {config.rod.youngs_modulus / 1e9:g} GPa; {config.fiber.n_stations} gratings; "
          f"curvature noise {config.noise_std:g} 1/m")
    print(f"recording: {sim.n_frames} frames at {args.rate:g} Hz -> {rec_path} "
          f"(config {cfg_path}){created}")
    runs, tune_s = _run_methods(recording_sensor(config, data), data, methods, spec,
                                EstimationOptions(tune_frames=DEMO_TUNE_FRAMES),
                                progress=progress)
    failed = [r for r in runs if r.failed]
    runs_ok = [r for r in runs if not r.failed]
    kind = next((r.series.diagnostics["process"].kind for r in runs_ok
                 if "process" in r.series.diagnostics), "")
    if kind:
        print(f"process {kind} chosen and tuned on "
              f"{_tuning_span(DEMO_TUNE_FRAMES, sim.n_frames)} in {tune_s:.1f} s (shared by "
              f"the trackers)")
    print(accuracy_table(runs, lambda s: _truth_for(data, s)))
    for r in runs_ok:
        csv_path, _ = io.write_estimates(out / f"demo_{r.method}.csv", r.series)
        print(f"estimates ({r.method}): {csv_path}")
    if not args.no_figure and runs_ok:
        for path in _demo_figures(sim, data, runs_ok, out):
            print(f"figure: {path}")
    print(f"total time {time.perf_counter() - wall:.1f} s")
    return _report_failures(failed, len(runs))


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
    p.add_argument("--seed", metavar="N", type=int, default=DEFAULT_SEED,
                   help="seed of every random draw (default: %(default)s, as demo)")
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
    p.add_argument("--component-outliers", metavar="P", type=float, default=None,
                   help="probability of a gross error on each measured value (a curvature "
                        "component or a core's wavelength), independently (default: 0)")
    p.add_argument("--outlier-scale", metavar=("LO", "HI"), type=float, nargs=2,
                   default=None,
                   help="size range of the gross errors, in noise standard deviations, "
                        "drawn uniformly with a random sign (default: the simulator's)")
    p.add_argument("--force-scale", metavar="X", type=float, default=1.0,
                   help="factor on every force of the scenario (default: %(default)s)")


def _outlier_options(args: argparse.Namespace, simulate) -> dict[str, Any]:
    """``component_outliers`` / ``outlier_scale`` for the simulator, when given."""
    import inspect

    given = {name: value for name, value in
             (("component_outliers", args.component_outliers),
              ("outlier_scale", None if args.outlier_scale is None
               else tuple(args.outlier_scale)))
             if value is not None}
    params = inspect.signature(simulate).parameters
    for name in given:
        if name not in params:
            raise ValueError(f"--{name.replace('_', '-')}: this version's simulator has no "
                             f"{name} option")
    return given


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
    check_folder(out.parent)
    check_folder(cfg.parent, "--config")
    stations = grating_stations(DEMO_ROD, args.gratings)
    faults = _outlier_options(args, simulate_scenario)
    sim = simulate_scenario(args.scenario, rng=np.random.default_rng(args.seed),
                            stations=stations, frames=args.frames, rate=args.rate,
                            level=args.level, noise_std=args.noise_std,
                            noise_pm=args.noise_pm, drift=args.drift, dropout=args.dropout,
                            missing=args.missing, outliers=args.outliers,
                            force_scale=args.force_scale, **faults)
    created_out = ensure_folder(out.parent)
    created_cfg = ensure_folder(cfg.parent)
    _write_simulation(sim, out, cfg)
    noise = f"{sim.noise:g} {sim.sensor.noise_unit}"
    if sim.level == "wavelength":
        noise += f", drift up to {args.drift:g} K"
    print(f"{args.scenario}: {sim.n_frames} frames at {args.rate:g} Hz, {sim.level} level, "
          f"{sim.stations.size} gratings, noise {noise}; loads {sim.load_model.spec}")
    print(f"recording: {out}{created_out}")
    print(f"config: {cfg}{created_cfg}")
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
    p.add_argument("--tip-track", metavar="TIP.csv", type=Path, default=None,
                   help="also write the tip position ± σ per frame (m; docs/file-formats.md)")
    p.add_argument("--instrument", metavar="INSTRUMENT.toml", type=Path, default=None,
                   help="instrument file (TOML, or a needle .json) whose rod, stations, "
                        "fiber or calibration and noise replace the configuration's "
                        "(docs/file-formats.md)")
    _add_estimation_arguments(p)


def _run_estimate(args: argparse.Namespace) -> int:
    from . import io

    method = _check_method(args.method) if args.method is not None else None
    if args.loads is not None:
        _check_loads(args.loads, method or "snapshot")
    if Path(args.out).suffix.lower() == ".npz":
        raise ValueError(f"--out must be the CSV file (the .npz is written next to it), "
                         f"got {args.out}")
    check_folder(Path(args.out).parent)
    if args.tip_track is not None:
        if Path(args.tip_track).resolve() == Path(args.out).resolve():
            raise ValueError("--tip-track must be another file than --out")
        check_folder(Path(args.tip_track).parent, "--tip-track")
    options = estimation_options(args, None)   # the command line's, checked early
    if method is not None:
        check_applicable(options, [method])
    data, config = read_inputs(args.recording, args.config, args.instrument)
    method = method or _check_method(config.method)
    options = estimation_options(args, config)
    check_applicable(options, [method])
    loads = args.loads or config.loads
    progress = Progress(quiet=args.quiet)
    sensor = recording_sensor(config, data, args.no_temperature)
    if method != "snapshot" and str(loads).strip().lower() not in AUTO_LOADS:
        _check_process_noise(options.process_noise, sensor, loads)
    for line in _recording_report(data):
        print(line)
    kw = options.for_method(method)
    saved = saved_process(args.process_from, args, sensor, loads) \
        if method != "snapshot" else None
    if saved is not None:
        kw["process"] = saved
        print(f"process {saved.kind} from {args.process_from} (not tuned)")
    run = estimate_recording(sensor, data, method, loads, progress=progress, **kw)
    created = ensure_folder(Path(args.out).parent)
    csv_path, npz_path = io.write_estimates(args.out, run.series)
    if run.note:
        print(run.note)
    print(_run_summary(run, data))
    if _truth_for(data, run.series) is not None:
        print(accuracy_table([run], lambda s: _truth_for(data, s)))
    print(f"estimates: {csv_path} (covariances: {npz_path}){created}")
    if args.tip_track is not None:
        _write_tip_track(Path(args.tip_track), sensor, run.series)
    return 0


def _absent_as_zero_force(series):
    """A changing set's series with every absent load as a load of zero force (and no
    variance) at a valid place: the rod it bends is that of the present loads alone, so
    the shape of the padded layout is the frame's own. Other series are returned as
    they are."""
    if series.present is None:
        return series
    lm = series.load_model
    lo, hi = lm.bounds()
    bounded = np.isfinite(lo) & np.isfinite(hi)
    place = np.where(bounded, 0.5 * (np.where(bounded, lo, 0.0) + np.where(bounded, hi, 0.0)),
                     0.0)
    mean, cov = series.mean.copy(), series.cov.copy()
    finite = np.all(np.isfinite(mean), axis=1)
    for k, block in enumerate(lm.blocks):
        absent = ~series.present[:, k] & ~series.rejected
        idx = block.index
        rows = np.flatnonzero(absent)
        mean[np.ix_(rows, idx)] = place[idx]
        cov[rows[:, None], idx[None, :], :] = 0.0
        cov[rows[:, None], :, idx[None, :]] = 0.0
    # a frame is valid when its present loads (and nuisance entries) are finite
    keep = np.all(np.isfinite(mean), axis=1) | finite
    mean[~keep] = np.nan
    return replace(series, mean=mean, cov=cov, present=None, hypothesis_specs=None,
                   hypothesis_probabilities=None)


def _write_tip_track(path: Path, sensor, series) -> None:
    """The tip position ± σ of every frame (``--tip-track``)."""
    from .io.tip_track import write_tip_track
    from .shape import shapes

    created = ensure_folder(path.parent)
    track = shapes(sensor, _absent_as_zero_force(series), [sensor.rod.length])
    write_tip_track(path, track)
    bad = int(np.sum(~track.valid))
    note = f" ({_plural(bad, 'frame')} without a shape: NaN)" if bad else ""
    print(f"tip track: {path}{note}{created}")


def _report_failures(failed: Sequence[MethodRun], n_runs: int) -> int:
    """Exit status of a command that ran several methods: 0, or 1 with one line on
    stderr when some failed (their reasons are in the table)."""
    if not failed:
        return 0
    names = ", ".join(r.method for r in failed)
    print(f"{PROG}: error: {len(failed)} of {n_runs} methods failed ({names}); the others "
          f"were written", file=sys.stderr)
    return 1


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
                   help="also write each method's estimates (<recording>_<method>.csv) and "
                        "a comparison figure (<recording>_compare.png) to this folder "
                        "(created if missing)")
    _add_estimation_arguments(p)


def _run_compare(args: argparse.Namespace) -> int:
    from . import io

    methods = _method_list(args.methods)
    if args.loads is not None:
        for m in methods:
            _check_loads(args.loads, m)
    out = Path(args.out) if args.out is not None else None
    if out is not None:
        check_folder(out)
    check_applicable(estimation_options(args, None), methods)
    data, config = read_inputs(args.recording, args.config)
    options = estimation_options(args, config)
    loads = args.loads or config.loads
    progress = Progress(quiet=args.quiet)
    sensor = recording_sensor(config, data, args.no_temperature)
    if any(m != "snapshot" for m in methods):
        if str(loads).strip().lower() not in AUTO_LOADS:
            _check_process_noise(options.process_noise, sensor, loads)
    print(f"{args.recording}: {data.n_frames} frames, {data.level} level, loads {loads}")
    for line in _recording_report(data):
        print(line)
    saved = saved_process(args.process_from, args, sensor, loads) \
        if any(m != "snapshot" for m in methods) else None
    if saved is not None:
        print(f"process {saved.kind} from {args.process_from} (not tuned; shared by the "
              f"trackers)")
    runs, tune_s = _run_methods(sensor, data, methods, loads, options, progress=progress,
                                process=saved)
    ok = [r for r in runs if not r.failed]
    truth_of = lambda s: _truth_for(data, s)  # noqa: E731
    for r in ok:
        if r.note:
            # a changing set's line is each method's own
            print(f"{r.method}: {r.note}" if r.series.hypothesis_specs is not None
                  else r.note)
    if tune_s:
        kind = next((r.series.diagnostics["process"].kind for r in ok
                     if "process" in r.series.diagnostics), "")
        print(process_note(kind, kind_given=options.process,
                           process_noise=options.process_noise,
                           span=_tuning_span(options.tune_frames, data.n_frames),
                           seconds=tune_s) + " (shared by the trackers)")
    for r in ok:
        print(_run_summary(r, data))
    if data.truth is None:
        print("no truth columns in the recording: accuracy not scored")
    elif any(truth_of(r.series) is None for r in ok):
        print(f"the truth ({', '.join(data.truth_names)}) is not of the estimated load "
              f"model: accuracy not scored for those methods")
    print(accuracy_table(runs, truth_of))
    if out is not None and ok:
        created = ensure_folder(out)
        stem = Path(args.recording).stem
        for r in ok:
            io.write_estimates(out / f"{stem}_{r.method}.csv", r.series)
        path = _compare_figure(ok, truth_of, out, stem)
        print(f"estimates and figure: {out} ({len(ok)} methods, {path.name}){created}")
    return _report_failures([r for r in runs if r.failed], len(runs))


# ---------------------------------------------------------------------------
# batch
# ---------------------------------------------------------------------------
def estimate_file(recording, config, out_dir, options=None):
    """Estimate one recording and write its estimates; never raises for a bad recording
    (the error is the row's ``error``).

    Parameters
    ----------
    recording, config : path-like
        The recording CSV and the configuration TOML (read where this runs).
    out_dir : path-like
        Folder of the estimates (must exist): ``<recording stem>_<method>.csv``.
    options : fbgfilter.batch.BatchOptions, optional

    Returns
    -------
    fbgfilter.batch.BatchItem
    """
    from . import io
    from .batch import BatchItem, BatchOptions
    from .metrics import score

    options = options or BatchOptions()
    rec = Path(recording)
    start = time.perf_counter()
    method = options.method or "?"
    try:
        data, cfg = read_inputs(rec, Path(config))
        method = _check_method(options.method or cfg.method)
        loads = options.loads or cfg.loads
        sensor = recording_sensor(cfg, data, options.no_temperature)
        kw = dict(options.extra)
        for name in ("process", "lag", "tune_frames"):
            if getattr(options, name) is not None:
                kw[name] = getattr(options, name)
        run = estimate_recording(sensor, data, method, loads, **kw)
        out = Path(out_dir) / f"{rec.stem}_{method}.csv"
        csv_path, _ = io.write_estimates(out, run.series)
        acc = {}
        truth = _truth_for(data, run.series)
        if truth is not None:
            a = score(run.series, truth)
            acc = {"force_rmse": a.force_rmse, "location_rmse": a.location_rmse,
                   "coverage": a.coverage}
        return BatchItem(str(rec), str(csv_path), method, data.n_frames,
                         time.perf_counter() - start, **acc)
    except Exception as err:  # noqa: BLE001 - a failing recording is data in the summary
        reason = " ".join(str(err).split()) or type(err).__name__
        return BatchItem(str(rec), None, method, 0, time.perf_counter() - start,
                         error=f"{type(err).__name__}: {reason}")

def batch_estimate(recordings, config, out_dir, options=None, **kwargs):
    """:func:`fbgfilter.batch.run_batch` of :func:`estimate_file`: every recording
    estimated (in this process, on a local pool or a Dask cluster: ``workers=``,
    ``scheduler=``), one estimates file each and ``batch_summary.csv``."""
    from .batch import BatchOptions, run_batch

    return run_batch(recordings, config, out_dir, options or BatchOptions(),
                     work=estimate_file, **kwargs)


def _batch_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("recordings", metavar="RECORDING.csv", type=Path, nargs="+",
                   help="recording CSVs (on a filesystem every worker can read)")
    p.add_argument("--config", metavar="CONFIG.toml", type=Path, required=True,
                   help="the configuration of all the recordings")
    p.add_argument("--method", metavar="METHOD", default=None,
                   help=f"one of {', '.join(METHODS)} (default: the configuration's)")
    p.add_argument("--loads", metavar="SPEC", default=None, help=LOADS_HELP)
    p.add_argument("--out", metavar="DIR", type=Path, required=True,
                   help="folder of the estimates (<recording>_<method>.csv + .npz) and "
                        "of batch_summary.csv")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", metavar="N", type=int, default=None,
                       help="local processes (default: the machine's cores; 0: in this "
                            "process, one recording after the other)")
    where.add_argument("--scheduler", metavar="tcp://HOST:PORT", default=None,
                       help="run on a Dask distributed cluster (started with `dask "
                            "scheduler` and `dask worker`; pip install \"fbgfilter[dask]\")")
    _add_estimation_arguments(p)


def _run_batch(args: argparse.Namespace) -> int:
    from . import batch, io

    method = _check_method(args.method) if args.method is not None else None
    check_folder(args.out)
    config = io.load_config(args.config)
    method = method or _check_method(config.method)
    loads = args.loads or config.loads
    _check_loads(loads, method)
    options = estimation_options(args, config)
    check_applicable(options, [method])
    kw = options.for_method(method)
    if args.process_from is not None and method != "snapshot":
        # checked against the loads here; the noise is each recording's sensor's
        kw["process"] = saved_process(args.process_from, args, None, loads)
    if args.workers is not None and args.workers < 0:
        raise ValueError(f"--workers must be >= 0, got {args.workers}")
    progress = Progress(quiet=args.quiet)
    created = ensure_folder(args.out)
    n = len(args.recordings)
    done = []

    def tick(item) -> None:
        done.append(item)
        progress.count(len(done), n)

    opts = batch.BatchOptions(method=method, loads=loads,
                              no_temperature=args.no_temperature, extra=kw)
    with progress.stage(f"{method} on {n} recordings"):
        items = batch_estimate(args.recordings, args.config, args.out, opts,
                               workers=args.workers, scheduler=args.scheduler,
                               on_done=tick)
    head = (f"{'recording':<28} {'frames':>7} {'seconds':>8} {'force RMSE [mN]':>16} "
            f"{'location RMSE [mm]':>19} {'95% coverage':>13}")
    print(head)
    print("-" * len(head))
    for it in items:
        name = Path(it.recording).name
        if not it.ok:
            print(f"{name:<28} failed: {it.error}")
            continue
        acc = (f"{_fixed(1e3 * it.force_rmse, 16, 3)} {_fixed(1e3 * it.location_rmse, 19, 3)} "
               f"{_fixed(100 * it.coverage, 11, 1)} %") if np.isfinite(it.force_rmse) \
            else f"{'-':>16} {'-':>19} {'-':>13}"
        print(f"{name:<28} {it.frames:>7} {it.seconds:>8.2f} {acc}")
    failed = [it for it in items if not it.ok]
    print(f"estimates and summary: {args.out / batch.SUMMARY_NAME} "
          f"({n - len(failed)} of {n} recordings){created}")
    if failed:
        sys.stderr.write(f"{PROG}: {len(failed)} of {n} recordings failed (see the "
                         f"summary); the others were written\n")
        return 1
    return 0


def _compare_figure(runs: Sequence[MethodRun], truth_of, out: Path, stem: str) -> Path:
    from . import plot

    f_rmse, s_rmse = _scores(runs, truth_of)
    fig = plot.comparison_figure([r.method for r in runs], f_rmse, s_rmse,
                                 [r.rate for r in runs], title=f"{stem}: methods")
    return plot.save_figure(fig, out / f"{stem}_compare.png")


# ---------------------------------------------------------------------------
# plot
# ---------------------------------------------------------------------------
def _plot_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("estimates", metavar="ESTIMATES.csv", type=Path, nargs="+",
                   help="estimates written by 'fbgfilter estimate' (the .csv or its .npz)")
    p.add_argument("--recording", metavar="RECORDING.csv", type=Path, default=None,
                   help="the recording, to draw its truth columns (simulated recordings)")
    p.add_argument("--out", metavar="DIR", type=Path, default=Path("."),
                   help="folder for the figures (created if missing; default: the current "
                        "folder): <name>.png per estimates file, and for several files of "
                        "one load model an overlay <name1>_vs_<name2>[...].png")
    p.add_argument("--band", metavar="K", type=float, default=2.0,
                   help="half-width of the uncertainty bands in standard deviations "
                        "(default: %(default)s)")


def _run_plot(args: argparse.Namespace) -> int:
    from . import io

    stems = [Path(p).stem for p in args.estimates]
    if len(set(stems)) != len(stems):
        raise ValueError(f"two estimates files have the same name "
                         f"({', '.join(sorted(n for n in set(stems) if stems.count(n) > 1))}): "
                         f"their figures would overwrite each other; rename one")
    out = Path(args.out)
    check_folder(out)
    all_series = {Path(p).stem: io.read_estimates(p) for p in args.estimates}
    data = io.read_recording(args.recording) if args.recording is not None else None
    from . import plot

    written = []
    groups = [(name, {name: s}) for name, s in all_series.items()]
    if len(all_series) > 1:
        first = next(iter(all_series.values()))
        same = all(s.load_model.spec == first.load_model.spec and len(s) == len(first)
                   for s in all_series.values())
        if same:
            groups.append((overlay_name(list(all_series)), all_series))
    for name, group in groups:
        first = next(iter(group.values()))
        truth = None
        if data is not None:
            if data.n_frames != len(first):
                raise ValueError(f"{args.recording}: {data.n_frames} frames but the "
                                 f"estimates have {len(first)}")
            truth = _truth_for(data, first)
        if not written:
            created = ensure_folder(out)
        fig = plot.tracking_figure(group, truth=truth, band=args.band, title=name)
        written.append(plot.save_figure(fig, out / f"{name}.png"))
    for i, path in enumerate(written):
        print(f"figure: {path}{created if i == 0 else ''}")
    return 0


#: longest overlay file name made from the inputs' names (without .png)
OVERLAY_NAME_MAX = 80


def overlay_name(stems: Sequence[str]) -> str:
    """The overlay figure's name from its inputs: ``a_vs_b_vs_c``, or ``a_vs_b_and_3_more``
    when that would be longer than OVERLAY_NAME_MAX characters."""
    name = "_vs_".join(stems)
    if len(name) <= OVERLAY_NAME_MAX:
        return name
    return f"{stems[0]}_vs_{stems[1]}_and_{len(stems) - 2}_more"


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
                   help="load model, e.g. point:1, or auto: a changing set of loads (a "
                        "bank of Kalman filters over none, point:1, point:2 stepping "
                        "online; ekf, iekf, ukf; rod-scale process noise over "
                        "--timescale, no warm-up tuning; rows gain n_loads and p_<spec> "
                        "columns) (default: the configuration's)")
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
    p.add_argument("--warmup", metavar="N", type=int, default=None,
                   help=f"tune the process noise on the first N frames (held back, then "
                        f"emitted together); 0: no tuning, see --timescale (default: "
                        f"{LIVE_WARMUP}; --loads auto: 0, the only choice)")
    p.add_argument("--process-from", metavar="ESTIMATES.csv", type=Path, default=None,
                   help="start tuned: use the process model saved with earlier estimates "
                        "(fbgfilter estimate --out ...) instead of a warm-up (--warmup is "
                        "then not used); it must have been tuned for the same loads and "
                        "noise")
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

    if loads == "auto-fixed":
        raise ValueError("--loads auto-fixed chooses one hypothesis from a recording's "
                         "frames; a live stream has none in advance: use --loads auto (a "
                         "changing set, stepped online) or a fixed load model")
    changing = loads == "auto"
    if changing:
        if args.process_from is not None:
            saved_process(args.process_from, args, None, loads)   # refuses, with why
        if args.warmup:
            raise ValueError("--warmup does not apply to --loads auto: the bank's "
                             "hypotheses use the rod-scale process noise over --timescale "
                             "(no warm-up tuning); drop --warmup")
    warmup = LIVE_WARMUP if args.warmup is None else args.warmup
    lm = None if changing else LoadModel.from_spec(loads, config.rod.length)

    def estimator_for(level: str) -> "live.LiveEstimator":
        sensor = config.sensor(level, temperature=False if args.no_temperature else None)
        if changing:
            return live.LiveEstimator(sensor, method, loads="auto", warmup=0,
                                      timescale=args.timescale)
        if args.process_from is not None:
            from .io.estimates import read_process

            saved = read_process(args.process_from, sensor=sensor, loads=lm)
            return live.LiveEstimator(sensor, method, loads=lm, process=saved, warmup=0,
                                      lag=args.lag)
        return live.LiveEstimator(sensor, method, loads=lm, warmup=warmup,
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
        fmt = live.FrameFormat.from_header(args.columns, n_stations=config.stations.size,
                                           n_cores=config.n_cores)
    # load the compiled solver, filter and fit before the first frame arrives
    ready.warm_up()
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
        print(summary.line(PROG), file=sys.stderr)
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
                     "and speed (frames/s). " + COMMAND_UNITS["demo"]),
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
                     + COMMAND_UNITS["bend"]),
        add_arguments=_bend_arguments,
        run=_run_bend,
    ),
    Command(
        name="simulate",
        help="simulate a scenario: write a recording CSV and its configuration TOML",
        description=("Simulate a named load scenario on the default rod and write a "
                     "recording (curvature in 1/m or Bragg wavelengths in nm, with truth "
                     "columns) and the configuration that describes it. "
                     + COMMAND_UNITS["simulate"]),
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
                     "fixed-lag (incremental). " + COMMAND_UNITS["estimate"]),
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
                     "over the recording. A method that fails is listed in the table with "
                     "its reason and the others are still written; the exit status is then "
                     "1. " + COMMAND_UNITS["compare"]),
        add_arguments=_compare_arguments,
        run=_run_compare,
    ),
    Command(
        name="batch",
        help="estimate many recordings (local processes or a Dask cluster)",
        description=("Estimate every recording with one method and the options of "
                     "estimate, and write one estimates file per recording plus a summary "
                     "table (batch_summary.csv). By default on a pool of local processes "
                     "(--workers), or on a running Dask distributed cluster (--scheduler): "
                     "the workers read the recordings from and write the estimates to "
                     "paths they share with this command. Results equal a serial run "
                     "(--workers 0) to the last digit. A recording that fails is listed "
                     "with its reason and the others are still written; the exit status is "
                     "then 1. " + COMMAND_UNITS["batch"]),
        add_arguments=_batch_arguments,
        run=_run_batch,
    ),
    Command(
        name="plot",
        help="draw force magnitude and location over time from estimates",
        description=("Draw the force magnitude (N) and location (mm) of each load against "
                     "time (s) with uncertainty bands, one PNG per estimates file (and an "
                     "overlay of several), with the truth when --recording has it. "
                     + COMMAND_UNITS["plot"]),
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
                     "connection ends the run with a message. " + COMMAND_UNITS["live"]),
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


#: a message longer than this is cut after its first sentence (gtsam's run to ~600)
LONG_MESSAGE = 200


def _one_line(err: BaseException) -> str:
    """The message on one line; a very long one (a library's essay) cut to its first
    sentence."""
    text = " ".join((str(err) or type(err).__name__).split())
    if len(text) > LONG_MESSAGE:
        end = text.find(". ", 40)
        if 0 < end < LONG_MESSAGE:
            text = text[:end + 1]
    return text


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
    except (RuntimeError, ArithmeticError) as err:  # e.g. gtsam: an indeterminate system
        print(f"{PROG}: estimation failed: {_one_line(err)}", file=sys.stderr)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
