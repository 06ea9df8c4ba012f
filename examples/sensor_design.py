"""Sensor design: the precision limit of load estimation over grating layouts (Cramér–Rao).

For a 0.2 N point contact anywhere along the demo rod, the Cramér–Rao bound
(:func:`fbgfilter.crlb` of a :class:`fbgfilter.Sensor`, the inverse Fisher information of
one frame)
gives the smallest standard deviation any unbiased estimator can reach for its location
and force. Compared layouts of gratings on [5 mm, 195 mm]:

* uniform spacing with 5, 10, 20 and 40 gratings;
* 20 gratings crowded towards the base (quadratic spacing) or towards the tip.

A contact with fewer than two gratings between it and the base cannot be located: the
curvature there is F·(s − s_j)/EI at a single station, which fixes only the product of
force and lever arm (the bound is then effectively infinite; shown as "unresolved").

Prints the bounds at three contact locations and how they scale with the number of
gratings and with the curvature noise, and saves a figure of σ_s and σ_F along the rod.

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

import fbgfilter as fg
from fbgfilter import plot
from fbgfilter.scenarios import DEFAULT_ROD

FORCE = 0.2        # N, along +x
NOISE = 0.02       # 1/m per component
FIRST, LAST = 0.005, 0.195
#: a location standard deviation above this (m, the rod length) means "cannot be located"
UNRESOLVED = DEFAULT_ROD.length
#: one point load (s, fx, fy); the force along the load is fx
LOAD_MODEL = fg.LoadModel.from_spec("point:1", DEFAULT_ROD.length)


def layouts() -> dict[str, np.ndarray]:
    """Grating arc lengths (m) of each layout."""
    u = np.linspace(0.0, 1.0, 20)
    out = {f"uniform {n}": np.linspace(FIRST, LAST, n) for n in (5, 10, 20, 40)}
    out["20, dense at base"] = FIRST + (LAST - FIRST) * u ** 2
    out["20, dense at tip"] = LAST - (LAST - FIRST) * (1.0 - u) ** 2
    return out


def bounds(stations: np.ndarray, locations: np.ndarray, noise: float = NOISE) -> np.ndarray:
    """(K, 2) Cramér–Rao standard deviations (σ_s m, σ_F N) at each contact location."""
    sensor = fg.Sensor(DEFAULT_ROD, stations, noise_std=noise)
    idx = [LOAD_MODEL.index("p0.s"), LOAD_MODEL.index("p0.fx")]
    out = []
    for s in locations:
        cov = fg.crlb(sensor, [fg.PointLoad(float(s), (FORCE, 0.0, 0.0))],
                      load_model=LOAD_MODEL)
        out.append(np.sqrt(np.diag(cov)[idx]))
    return np.array(out)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out"),
                        help="output folder (default: %(default)s)")
    parser.add_argument("--points", type=int, default=60,
                        help="contact locations along the rod")
    args = parser.parse_args(argv)

    locations = np.linspace(0.02, 0.195, args.points)
    results = {name: bounds(st, locations) for name, st in layouts().items()}

    probe = np.array([0.05, 0.10, 0.18])
    print(f"Cramér–Rao bound for a {FORCE} N point contact, curvature noise {NOISE} 1/m")
    print(f"{'layout':<19}" + "".join(f"  s = {1e3 * s:3.0f} mm: σ_s [mm], σ_F [mN]"
                                      for s in probe))
    for name, st in layouts().items():
        b = bounds(st, probe)
        print(f"{name:<19}" + "".join(f"  {1e3 * b_[0]:21.3f} {1e3 * b_[1]:9.3f}"
                                      if b_[0] < UNRESOLVED else f"  {'unresolved':>31}"
                                      for b_ in b))

    # scaling checks: σ ∝ noise, and ≈ 1/√n for uniform layouts far from the gratings' ends
    b20 = bounds(layouts()["uniform 20"], probe[1:2])[0]
    b20_noisy = bounds(layouts()["uniform 20"], probe[1:2], noise=2 * NOISE)[0]
    b40 = bounds(layouts()["uniform 40"], probe[1:2])[0]
    print(f"\nat s = 100 mm: doubling the noise multiplies σ by "
          f"{b20_noisy[0] / b20[0]:.3f} (location) and {b20_noisy[1] / b20[1]:.3f} (force);")
    print(f"doubling the gratings 20 -> 40 multiplies σ by {b40[0] / b20[0]:.3f} (location) "
          f"and {b40[1] / b20[1]:.3f} (force) (1/√2 = {1 / np.sqrt(2):.3f})")

    args.out.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(12.0, 4.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax_s, ax_f = fig.subplots(1, 2)
    for i, (name, b) in enumerate(results.items()):
        style = "-" if name.startswith("uniform") else "--"
        shown = np.where(b[:, :1] < UNRESOLVED, b, np.nan)  # gaps where unresolved
        ax_s.semilogy(1e3 * locations, 1e3 * shown[:, 0], style, color=f"C{i}", label=name)
        ax_f.semilogy(1e3 * locations, 1e3 * shown[:, 1], style, color=f"C{i}", label=name)
    ax_s.set_xlabel("contact location s [mm]")
    ax_s.set_ylabel("σ_s, location [mm]")
    ax_f.set_xlabel("contact location s [mm]")
    ax_f.set_ylabel("σ_F, force [mN]")
    ax_s.set_title("location precision limit", fontsize="medium")
    ax_f.set_title("force precision limit", fontsize="medium")
    from matplotlib.ticker import FuncFormatter, LogLocator

    plain = FuncFormatter(lambda v, _: f"{v:g}")
    for ax in (ax_s, ax_f):  # plain numbers (0.2, 0.3, 2, 3) instead of 2×10⁻¹ on log axes
        ax.yaxis.set_minor_locator(LogLocator(subs=(2.0, 3.0, 5.0)))
        ax.yaxis.set_major_formatter(plain)
        ax.yaxis.set_minor_formatter(plain)
    ax_f.legend(fontsize="small", title="gratings (same in both panels)",
                title_fontsize="small")
    fig.suptitle(f"Cramér–Rao bounds for a {FORCE} N contact, noise {NOISE} 1/m per "
                 f"component (gaps: fewer than two gratings below the contact)")
    print(f"\nfigure: {plot.save_figure(fig, args.out / 'sensor_design.png')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
