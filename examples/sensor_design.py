"""Sensor design: 20 gratings or a 4-active-area needle? Their precision limits compared.

For one point contact anywhere along a needle (L = 0.2 m, solid, 1.27 mm, E = 83 GPa),
the Cramér–Rao bound (:func:`fbgfilter.crlb` of a :class:`fbgfilter.Sensor`, the inverse
Fisher information of one frame) gives the smallest standard deviation any unbiased
estimator can reach for the contact's location and force. Compared layouts, each with
the same curvature noise per grating and component:

* 20 gratings evenly spaced on [5 mm, 195 mm] (a multicore fibre with a grating array);
* 4 active areas at irregular stations (50, 105, 145, 185 mm: a typical FBG needle);
* the same needle with its 105 mm active area lost (a broken channel).

With 4 active areas a contact proximal of the second one cannot be located (its
curvature F·(s − s_j)/EI is seen by one station at most, which fixes only the product
of force and lever arm: shown as gaps); distal of the last one it is located by
extrapolating the curvature line to zero, with σ_s growing with the distance.

Prints the bounds at a few contact locations and the ratio of the layouts, and saves
``sensor_design.png`` (σ_s and σ_F along the rod, station positions marked).

Run::

    python examples/sensor_design.py --out out/
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, LogLocator

import fbgfilter as fg
from fbgfilter import plot

NEEDLE = fg.Rod(length=0.2, diameter=1.27e-3, youngs_modulus=83e9)
FORCE = 0.1        # N, along +x: tip deflection ≈ 25 mm for a tip contact
NOISE = 0.05       # 1/m per grating and component
#: a location standard deviation above this (m, the needle's length): "cannot be located"
UNRESOLVED = NEEDLE.length
LOAD_MODEL = fg.LoadModel.from_spec("point:1", NEEDLE.length)
NEEDLE_STATIONS = np.array([0.050, 0.105, 0.145, 0.185])


def layouts() -> dict[str, np.ndarray]:
    """Grating arc lengths (m) of each layout."""
    return {
        "20 gratings, 5–195 mm": np.linspace(0.005, 0.195, 20),
        "4 active areas (50, 105, 145, 185 mm)": NEEDLE_STATIONS,
        "4 active areas, 105 mm lost": np.delete(NEEDLE_STATIONS, 1),
    }


def bounds(stations: np.ndarray, locations: np.ndarray, noise: float = NOISE) -> np.ndarray:
    """(K, 2) Cramér–Rao standard deviations (σ_s m, σ_F N) at each contact location."""
    sensor = fg.Sensor(NEEDLE, stations, noise_std=noise)
    idx = [LOAD_MODEL.index("p0.s"), LOAD_MODEL.index("p0.fx")]
    out = []
    for s in locations:
        cov = fg.crlb(sensor, [fg.PointLoad(float(s), (FORCE, 0.0, 0.0))],
                      load_model=LOAD_MODEL)
        out.append(np.sqrt(np.diag(cov)[idx]))
    return np.array(out)


def _cell(b: np.ndarray) -> str:
    if b[0] >= UNRESOLVED:
        return f"{'unresolved':>17}"
    return f"{1e3 * b[0]:8.2f} {1e3 * b[1]:8.2f}"


def figure(locations: np.ndarray, results: dict[str, np.ndarray]) -> Figure:
    fig = Figure(figsize=(12.0, 5.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax_s, ax_f = fig.subplots(1, 2, sharex=True)
    styles = ["-", "-", "--"]
    for i, ((name, b), st) in enumerate(zip(results.items(), layouts().values())):
        shown = np.where(b[:, :1] < UNRESOLVED, b, np.nan)  # gaps where unresolved
        for ax, col in ((ax_s, 0), (ax_f, 1)):
            ax.semilogy(1e3 * locations, 1e3 * shown[:, col], styles[i], color=f"C{i}",
                        lw=2.0, label=name)
            # the layout's stations as a rug along the bottom, one row per layout
            ax.plot(1e3 * st, np.full(st.shape, 0.03 + 0.045 * i), "|", color=f"C{i}",
                    ms=9, mew=2.0, transform=ax.get_xaxis_transform())
    ax_s.set_ylabel("σ_s, contact location [mm]")
    ax_f.set_ylabel("σ_F, contact force [mN]")
    ax_s.set_title("location precision limit", fontsize="medium")
    ax_f.set_title("force precision limit", fontsize="medium")
    plain = FuncFormatter(lambda v, _: f"{v:g}")
    for ax in (ax_s, ax_f):
        ax.set_xlabel("contact location s from the base [mm] (ticks: stations)")
        ax.set_xlim(0.0, 1e3 * NEEDLE.length)
        lo, hi = ax.get_ylim()
        ax.set_ylim(lo / 1.6, hi)       # room for the station rugs
        ax.grid(True, which="major", alpha=0.3)
        ax.yaxis.set_minor_locator(LogLocator(subs=(2.0, 3.0, 5.0, 7.0)))
        ax.yaxis.set_major_formatter(plain)
        ax.yaxis.set_minor_formatter(plain)
    ax_s.legend(fontsize="small", loc="upper right")
    fig.suptitle(f"Cramér–Rao bounds for a {FORCE} N point contact on a 0.2 m, 1.27 mm "
                 f"needle (E = 83 GPa), curvature noise {NOISE} 1/m per component "
                 f"(gaps: cannot be located)", fontsize="medium")
    return fig


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out"),
                        help="output folder (default: %(default)s)")
    parser.add_argument("--points", type=int, default=80,
                        help="contact locations along the needle")
    args = parser.parse_args(argv)

    locations = np.linspace(0.01, 0.2, args.points)
    results = {name: bounds(st, locations) for name, st in layouts().items()}

    probe = np.array([0.08, 0.13, 0.17, 0.19, 0.20])
    print(f"Cramér–Rao bound for a {FORCE} N point contact, curvature noise {NOISE} 1/m")
    short = ("20 gratings", "4 active areas", "4 AAs, 105 mm lost")
    print(f"{'contact s [mm]':<16}" + "".join(f"{name:>22}" for name in short))
    print(f"{'':<16}" + f"{'σ_s [mm]  σ_F [mN]':>22}" * len(results))
    table = {name: bounds(st, probe) for name, st in layouts().items()}
    for k, s in enumerate(probe):
        print(f"{1e3 * s:<16.0f}" + "".join(f"{_cell(table[name][k]):>22}"
                                           for name in results))
    dense, needle = (table[n] for n in list(results)[:2])
    tip = probe >= 0.17
    print(f"\nin the tip region (s ≥ 170 mm) the 4-active-area needle's bounds are "
          f"{np.min(needle[tip, 0] / dense[tip, 0]):.1f}–{np.max(needle[tip, 0] / dense[tip, 0]):.1f}"
          f" × (location) and "
          f"{np.min(needle[tip, 1] / dense[tip, 1]):.1f}–{np.max(needle[tip, 1] / dense[tip, 1]):.1f}"
          f" × (force) those of 20 gratings")

    args.out.mkdir(parents=True, exist_ok=True)
    fig = figure(locations, results)
    print(f"\nfigure: {plot.save_figure(fig, args.out / 'sensor_design.png')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
