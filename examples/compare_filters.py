"""Compare the estimators on one simulated scenario: snapshot, EKF, UKF, smoother, iSAM2.

Simulates a named scenario (default: a contact sliding along the demo rod, 20 gratings,
curvature noise 0.02 1/m), chooses and tunes the process model once on frames spread
over the recording (shared by every tracker, so the comparison is about the estimators,
not the tuning), runs

* ``snapshot`` — each frame on its own (least squares, warm-started from the previous),
* ``ekf`` / ``ukf`` — extended / unscented Kalman filter (online),
* ``smoother`` — batch factor-graph smoother (gtsam, uses every frame),
* ``isam2`` — incremental factor graph (online),

prints force RMSE, location RMSE, 95 % interval coverage and frames per second, and saves
a bar chart of the comparison and the force/location tracks with ±2σ bands.

Run::

    python examples/compare_filters.py --out out/ [--scenario two-point] [--frames 300]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Sequence

import numpy as np

import fbgfilter as fg
from fbgfilter import plot
from fbgfilter.estimate import EstimateSeries
from fbgfilter.estimators.snapshot import estimate_frame
from fbgfilter.estimators.tuning import tuning_frames
from fbgfilter.scenarios import SCENARIOS, score, simulate_scenario

METHODS = ("snapshot", "ekf", "ukf", "smoother", "isam2")


def snapshot_series(sensor: fg.Sensor, sim) -> EstimateSeries:
    """Per-frame snapshot estimates, each warm-started from the previous frame."""
    lm = sim.load_model
    model = sensor.model(lm)  # h, its Jacobian and the sensor's noise R
    frames = sensor.model_measurements(sim.data)
    mean, cov, prev = [], [], None
    for k in range(sim.n_frames):
        prev = estimate_frame(model, frames[k], lm, initial=prev, time=float(sim.times[k]))
        mean.append(prev.mean)
        cov.append(prev.cov)
    return EstimateSeries(sim.times, np.array(mean), np.array(cov), lm.names, lm)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out"),
                        help="output folder (default: %(default)s)")
    parser.add_argument("--scenario", choices=tuple(SCENARIOS), default="moving-contact")
    parser.add_argument("--frames", type=int, default=200, help="frames at 100 Hz")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    sim = simulate_scenario(args.scenario, rng=np.random.default_rng(args.seed),
                            frames=args.frames, rate=100.0)
    sensor = sim.sensor  # rod, stations and noise of the simulated instrument
    print(f"{args.scenario}: {SCENARIOS[args.scenario].description}")
    print(f"{sim.n_frames} frames at 100 Hz, {sim.stations.size} gratings, "
          f"noise {sim.noise} 1/m, loads {sim.load_model.spec}")

    # one process model for every tracker: random walk or constant velocity, whichever
    # explains 100 frames spread over the recording better, with its noise tuned there
    t0 = time.perf_counter()
    idx = tuning_frames(sim.n_frames, 100)
    tuned = fg.track(sensor, sim.times[idx], sim.data[idx], loads=sim.load_model,
                     method="ekf", tune_frames=idx.size)
    process = tuned.process
    print(f"process {process.kind} chosen and tuned on {idx.size} frames in "
          f"{time.perf_counter() - t0:.1f} s")

    runs: dict[str, EstimateSeries] = {}
    rates = []
    for method in METHODS:
        t0 = time.perf_counter()
        if method == "snapshot":
            runs[method] = snapshot_series(sensor, sim)
        else:
            runs[method] = fg.track(sensor, sim.times, sim.data, loads=sim.load_model,
                                    method=method, process=process)
        rates.append(sim.n_frames / (time.perf_counter() - t0))

    print(f"\n{'method':<10} {'force RMSE [mN]':>16} {'location RMSE [mm]':>19} "
          f"{'95% coverage':>13} {'frames/s':>9}")
    scores = [score(s, sim.truth) for s in runs.values()]
    for (method, s), acc, rate in zip(runs.items(), scores, rates):
        print(f"{method:<10} {1e3 * acc.force_rmse:16.3f} {1e3 * acc.location_rmse:19.3f} "
              f"{100 * acc.coverage:11.1f} % {rate:9.0f}")

    args.out.mkdir(parents=True, exist_ok=True)
    fig = plot.comparison_figure(list(runs), [a.force_rmse for a in scores],
                                 [a.location_rmse for a in scores], rates,
                                 title=f"{args.scenario}: estimators compared")
    print(f"\nfigure: {plot.save_figure(fig, args.out / 'compare_filters.png')}")
    shown = {m: runs[m] for m in ("snapshot", "ukf", "smoother")}
    fig = plot.tracking_figure(shown, truth=sim.truth,
                               title=f"{args.scenario}: snapshot vs filter vs smoother")
    print(f"figure: {plot.save_figure(fig, args.out / 'compare_filters_tracks.png')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
