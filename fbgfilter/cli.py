"""Command-line interface: ``fbgfilter <command> [options]``.

Each subcommand is a :class:`Command` (a name, help text, a function that adds its
arguments and a function that runs it) listed in ``COMMANDS``; adding one is adding
an entry. Errors from bad input (``ValueError``), failed rod solves
(:class:`fbgfilter.ConvergenceError`) and file problems (``OSError``) end the program
with exit status 1 and a one-line message on stderr; usage errors exit with status 2.
matplotlib is imported only by the commands that draw.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from . import __version__
from .rod import (ConvergenceError, DistributedLoad, Load, PointLoad, Rod, RodSolution,
                  solve_static)

__all__ = ["main", "Command", "COMMANDS"]

PROG = "fbgfilter"
UNITS = ("Units are SI: lengths and arc lengths in m, forces in N, distributed loads in "
         "N/m, curvature in 1/m (printed tables show arc length s in mm).")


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
# demo
# ---------------------------------------------------------------------------
DEMO_ROD = Rod(length=0.2, diameter=1e-3, youngs_modulus=60e9)
DEMO_LOADS: tuple[Load, ...] = (
    PointLoad(0.12, (0.1, 0.0, 0.0)),
    DistributedLoad(0.04, 0.08, (0.0, 2.0, 0.0)),
)
DEMO_GRATINGS = 20
#: gratings are spread uniformly over [margin, L - margin], m
GRATING_MARGIN = 0.005
#: stations of the solution drawn in the figure
DENSE_STATIONS = 201
FIGURE_NAME = "demo_rod.png"


def grating_stations(rod: Rod, n: int) -> np.ndarray:
    """``n`` grating arc lengths (m) spread uniformly over [5 mm, L - 5 mm]."""
    if n < 1:
        raise ValueError(f"--gratings must be at least 1, got {n}")
    if n == 1:
        return np.array([0.5 * rod.length])
    return np.linspace(GRATING_MARGIN, rod.length - GRATING_MARGIN, n)


def _demo_arguments(p: argparse.ArgumentParser) -> None:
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


def _demo_loads(args: argparse.Namespace) -> list[Load]:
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


def _run_demo(args: argparse.Namespace) -> int:
    rod = DEMO_ROD
    loads = _demo_loads(args)
    gratings = grating_stations(rod, args.gratings)
    at_gratings = solve_static(rod, loads, gratings)
    dense: RodSolution = solve_static(rod, loads, np.linspace(0.0, rod.length, DENSE_STATIONS))
    tip = 1e3 * dense.positions[-1]

    print("fbgfilter demo: static Kirchhoff rod under dead loads (world frame)")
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
                              title="fbgfilter demo: bent rod and curvature")
        path = plot.save_figure(fig, out / FIGURE_NAME)
        print(f"figure: {path}")
    return 0


COMMANDS: tuple[Command, ...] = (
    Command(
        name="demo",
        help="bend the default rod under default loads; print curvature, draw a figure",
        description=("Solve the default Nitinol rod (L = 0.2 m, diameter 1 mm, E = 60 GPa, "
                     "clamped at the origin, straight along +z) under dead loads, print the "
                     "body-frame curvature (u1, u2, u3) at the gratings and the tip "
                     "position, and write a PNG of the bent rod and its curvature profile. "
                     + UNITS),
        add_arguments=_demo_arguments,
        run=_run_demo,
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
        return int(args.run(args))
    except ConvergenceError as err:
        print(f"{PROG}: rod solve failed: {_one_line(err)}", file=sys.stderr)
    except ValueError as err:
        print(f"{PROG}: error: {_one_line(err)}", file=sys.stderr)
    except OSError as err:
        print(f"{PROG}: error: {_one_line(err)}", file=sys.stderr)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
