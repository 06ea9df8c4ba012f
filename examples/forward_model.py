"""Forward model: loads → rod → curvature → fiber → wavelengths, and back to curvature.

Bends the default Nitinol rod under a point force, a distributed force and a point
moment, prints the curvature at 20 gratings and the Bragg wavelength shifts of a
4-core fiber, simulates a noisy read-out, recovers the curvature from it, and saves a
figure of the bent rod and the true vs. measured curvature.

Run::

    python examples/forward_model.py --out out/

Convention for every script in examples/: a ``main(argv=None) -> int`` that accepts
``--out DIR`` (where all output files go) and an ``if __name__ == "__main__":`` guard;
``tests/test_examples.py`` runs each one with a temporary folder.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Sequence

import numpy as np

import fbgfilter as fg
from fbgfilter import plot

#: wavelength noise of the interrogator, pm (1 pm gives about 0.02-0.03 1/m of curvature noise)
NOISE_PM = 1.0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out"),
                        help="output folder (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the read-out noise")
    args = parser.parse_args(argv)

    # loads -> rod -> curvature
    rod = fg.Rod(length=0.2, diameter=1.0e-3, youngs_modulus=60e9, poisson_ratio=0.33)
    loads = [
        fg.PointLoad(s=0.15, force=(-0.05, 0.03, 0.0)),                  # N, world frame
        fg.DistributedLoad(start=0.03, end=0.09, force_per_length=(0.0, 1.5, 0.0)),  # N/m
        fg.PointMoment(s=0.2, moment=(0.0, 0.0, 2e-4)),                   # N·m: tip twist
    ]
    stations = np.linspace(0.005, 0.195, 20)
    sol = fg.solve_static(rod, loads, stations)

    # curvature -> fiber -> wavelengths (nm), a noisy read-out, and back to curvature
    fiber = fg.MulticoreFiber(stations)
    sensor = fg.Sensor(rod, fiber=fiber, noise_pm=NOISE_PM)              # the instrument
    wavelengths = fiber.wavelengths(sol.curvature)                        # (M, C) nm
    rng = np.random.default_rng(args.seed)
    readout = wavelengths + 1e-3 * NOISE_PM * rng.standard_normal(sensor.frame_shape)
    meas = sensor.curvature_from_wavelengths(readout)
    std = np.sqrt(np.diagonal(meas.covariance, axis1=-2, axis2=-1))       # (M, 2) 1/m

    shift_pm = np.round(1e3 * (wavelengths - fiber.bragg_wavelength), 2) + 0.0  # no "-0.00"
    print(f"{'s [mm]':>7} {'u1 [1/m]':>9} {'u2 [1/m]':>9} {'u3 [1/m]':>9} | "
          f"wavelength shift of cores 0-3 [pm]")
    for s, u, d in zip(stations, sol.curvature, shift_pm):
        print(f"{1e3 * s:7.1f} {u[0]:9.4f} {u[1]:9.4f} {u[2]:9.4f} | "
              + " ".join(f"{x:8.2f}" for x in d))
    err = meas.curvature - sol.curvature[:, :2]
    print(f"read-out noise {NOISE_PM} pm -> curvature noise std {std.mean():.4f} 1/m "
          f"(rms error of this read-out {np.sqrt(np.mean(err ** 2)):.4f} 1/m)")

    # figure: the bent rod, and true vs measured curvature at the gratings
    dense = fg.solve_static(rod, loads, np.linspace(0.0, rod.length, 201))
    print(f"tip position p(L) = {np.array2string(1e3 * dense.positions[-1], precision=3)} mm")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11.0, 5.0), layout="constrained")
    FigureCanvasAgg(fig)
    plot.plot_rod_3d(dense, loads, ax=fig.add_subplot(1, 2, 1, projection="3d"))
    plot.plot_curvature_profile(stations, sol.curvature, ax=fig.add_subplot(1, 2, 2),
                                measured=meas.curvature, measured_std=std)
    path = plot.save_figure(fig, args.out / "forward_model.png")
    print(f"figure: {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
