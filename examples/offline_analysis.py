"""Offline analysis: a recording file -> smoothed load estimates with intervals -> figures.

The workflow of ``fbgfilter estimate`` / ``fbgfilter plot`` as a script:

1. simulate a recording with faults (a contact that fades out, is absent and comes back
   elsewhere; 2 % dropped frames, 2 % missing gratings, 1 % outlier frames) and write it
   the way an interrogator log would be stored: a recording CSV and a configuration TOML;
2. read both back (``fbgfilter.io``), as one would with real data;
3. smooth the whole recording with the unscented Kalman filter + Rauch–Tung–Striebel
   smoother and report, at a few times, each load's force and location with its 95 %
   interval (and the truth, which the simulated file carries);
4. write the estimates (CSV + NPZ) and figures: force and location over time with ±2σ
   bands, and the rod under the estimated load at the frame of the largest force.

Run::

    python examples/offline_analysis.py --out out/
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Sequence

import numpy as np

import fbgfilter as fg
from fbgfilter import io, plot
from fbgfilter.fiber import MulticoreFiber
from fbgfilter.scenarios import score, simulate_scenario

Z95 = 1.959963984540054


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out"),
                        help="output folder (default: %(default)s)")
    parser.add_argument("--frames", type=int, default=300, help="frames at 100 Hz")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    # 1. a recording and its configuration on disk
    sim = simulate_scenario("appear-disappear", rng=np.random.default_rng(args.seed),
                            frames=args.frames, rate=100.0, dropout=0.02, missing=0.02,
                            outliers=0.01)
    rec_path, cfg_path = args.out / "recording.csv", args.out / "recording.toml"
    io.write_recording(rec_path, sim.times, curvature=sim.data, truth=sim.truth,
                       truth_names=sim.load_model.names)
    io.write_config(io.Config(rod=sim.rod, fiber=MulticoreFiber(sim.stations),
                              noise_std=sim.noise, loads=sim.load_model.spec,
                              method="ukf-rts"), cfg_path)
    print(f"recording: {rec_path} ({sim.n_frames} frames; {int(sim.dropped.sum())} dropped, "
          f"{int(sim.outlier.sum())} with outliers)")

    # 2. read them back
    config = io.load_config(cfg_path)
    data = io.read_recording(rec_path, n_stations=config.fiber.n_stations)
    for w in data.warnings:
        print(f"note: {w}")

    # 3. smooth, with intervals: the configuration's instrument at the recording's level
    sensor = config.sensor(data.level)
    series = fg.track(sensor, data.times, data.data, loads=config.loads,
                      method=config.method, tune_frames=100)
    mag, mag_sd = series.magnitudes[:, 0], series.magnitude_std[:, 0]
    loc, loc_sd = series.locations[:, 0], series.std[:, 0]
    true_mag = series.load_model.magnitudes(data.truth)[0][:, 0]
    print(f"\nsmoothed with {config.method}; {int(series.rejected.sum())} frames rejected "
          f"(dropped or gated outliers)")
    print(f"{'t [s]':>6} {'force [N] (95 % interval)':>28} {'true':>7}   "
          f"{'location [mm] (95 % interval)':>31} {'true':>6}")
    for k in np.linspace(0, sim.n_frames - 1, 7).round().astype(int):
        present = true_mag[k] >= 0.01
        true_loc = f"{1e3 * data.truth[k, 0]:6.1f}" if present else "absent"
        print(f"{data.times[k]:6.2f} {mag[k]:8.4f} [{max(mag[k] - Z95 * mag_sd[k], 0):.4f}, "
              f"{mag[k] + Z95 * mag_sd[k]:.4f}] {true_mag[k]:7.4f}   "
              f"{1e3 * loc[k]:7.1f} [{1e3 * (loc[k] - Z95 * loc_sd[k]):6.1f}, "
              f"{1e3 * (loc[k] + Z95 * loc_sd[k]):6.1f}] {true_loc:>6}")
    acc = score(series, data.truth)
    print(f"over the recording: force RMSE {1e3 * acc.force_rmse:.2f} mN, location RMSE "
          f"{1e3 * acc.location_rmse:.2f} mm (present loads), 95 % coverage "
          f"{100 * acc.coverage:.1f} %")

    # 4. files and figures
    csv_path, npz_path = io.write_estimates(args.out / "estimates.csv", series)
    print(f"\nestimates: {csv_path} (+ {npz_path.name})")
    fig = plot.tracking_figure({config.method: series}, truth=data.truth,
                               title="appear-disappear: smoothed estimates (UKF + RTS)")
    print(f"figure: {plot.save_figure(fig, args.out / 'offline_tracks.png')}")
    k = int(np.argmax(true_mag))
    fig = plot.frame_figure(config.rod, config.stations, data.data[k], series[k],
                            measured_std=np.full((config.stations.size, 2), config.noise_std),
                            true_loads=series.load_model.loads(data.truth[k]),
                            title=f"t = {data.times[k]:.2f} s: the frame of the largest force")
    print(f"figure: {plot.save_figure(fig, args.out / 'offline_frame.png')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
