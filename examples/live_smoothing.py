"""Live estimation: frames streamed one by one into an online filter, with smoothing.

A simulated recording (a contact sliding along the rod, 500 Hz) is sent frame by
frame, as CSV lines — what ``fbgfilter live`` reads from a socket — through
:class:`fbgfilter.live.LiveEstimator`:

1. the first 100 frames are held back to tune the process noise, then the iSAM2 tracker
   returns one filtered estimate per frame; the per-frame latency is measured;
2. at the end of the stream the same tracker's Bayes tree gives the *smoothed* estimate of
   every frame so far (``ISAM2Tracker.smoothed()``): each estimate then uses the frames
   after it too, and its errors and intervals shrink;
3. the live output is checked against the offline run of the identical tracker.

Prints latency and accuracy of filtered vs smoothed estimates and saves a figure.

Run::

    python examples/live_smoothing.py --out out/
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Sequence

import numpy as np

from fbgfilter import plot
from fbgfilter.estimate import EstimateSeries
from fbgfilter.live import FrameFormat, LiveEstimator
from fbgfilter.scenarios import score, simulate_scenario

RATE = 500.0  # Hz
WARMUP = 100  # frames held back to tune the process noise


def csv_lines(sim) -> list[str]:
    """The recording as the lines of a stream: a header, then one line per frame."""
    M = sim.stations.size
    header = ",".join(["t"] + [f"u{c + 1}_{j}" for j in range(M) for c in range(2)])
    rows = [",".join([repr(float(t))] + [repr(float(v)) for v in z])
            for t, z in zip(sim.times, sim.measurements)]
    return [header] + rows


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out"),
                        help="output folder (default: %(default)s)")
    parser.add_argument("--frames", type=int, default=400)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    sim = simulate_scenario("moving-contact", rng=np.random.default_rng(args.seed),
                            frames=args.frames, rate=RATE)
    # the simulation's sensor: rod, stations and noise (the tracker's R comes from it)
    live = LiveEstimator(sim.sensor, "isam2", loads=sim.load_model, warmup=WARMUP)
    lines = csv_lines(sim)
    fmt = FrameFormat.from_header(lines[0], n_stations=sim.stations.size)

    # 1. stream: parse a line, step the estimator, time it
    filtered, latency = [], []
    for line in lines[1:]:
        t0 = time.perf_counter()
        t, z = fmt.parse(line)
        out = live.step(t, z)
        latency.append(time.perf_counter() - t0)
        filtered += out
    lat = 1e3 * np.array(latency[WARMUP:])
    print(f"streamed {len(lines) - 1} frames at {RATE:g} Hz into iSAM2 "
          f"({WARMUP} held back to tune the process noise: {1e3 * latency[WARMUP - 1]:.0f} ms)")
    print(f"latency per frame after the warm-up: median {np.median(lat):.2f} ms, "
          f"99th percentile {np.percentile(lat, 99):.2f} ms (the budget at {RATE:g} Hz is "
          f"{1e3 / RATE:.1f} ms)")
    lm = sim.load_model
    online = EstimateSeries(sim.times, np.array([e.mean for e in filtered]),
                            np.array([e.cov for e in filtered]), filtered[0].names, lm)

    # 2. the smoothed history from the same Bayes tree
    smoothed = live.tracker.smoothed()
    rows = [("filtered (online)", online), ("smoothed (end of stream)", smoothed)]
    print(f"\n{'':<26} {'force RMSE [mN]':>16} {'location RMSE [mm]':>19} {'coverage':>9}")
    for name, s in rows:
        acc = score(s, sim.truth)
        print(f"{name:<26} {1e3 * acc.force_rmse:16.3f} {1e3 * acc.location_rmse:19.3f} "
              f"{100 * acc.coverage:7.1f} %")
    ratio = np.median(smoothed.magnitude_std / online.magnitude_std)
    print(f"smoothing shrinks the force standard deviation by a median factor {ratio:.2f}")

    # 3. the live output equals the offline run of the same tracker
    offline = live.offline_tracker(sim.times[:WARMUP], sim.measurements[:WARMUP]).run(
        sim.times, sim.measurements)
    diff = float(np.max(np.abs(offline.mean - online.mean)))
    print(f"live vs offline run: largest difference {diff:.1e}")

    args.out.mkdir(parents=True, exist_ok=True)
    fig = plot.tracking_figure({"filtered": online, "smoothed": smoothed}, truth=sim.truth,
                               title="moving contact streamed at 500 Hz: iSAM2 filtered "
                                     "vs smoothed")
    print(f"figure: {plot.save_figure(fig, args.out / 'live_smoothing.png')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
