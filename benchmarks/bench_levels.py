"""Benchmark (issue 13): the cost of a wavelength-level track against a curvature-level
one, with the update reduced exactly to curvature space (the default,
:mod:`fbgfilter.estimators.readout`) and on the wavelength rows themselves (the
baseline, ``reduce_readout = False``), measured in the same run.

Scenario: the demo sensor (20 gratings; the 4-core fiber at wavelength level, with the
temperature change dT estimated), the "moving-contact" demo scenario at 100 Hz, one point
load, the process that ``fg.track`` tunes for each level passed back in (no tuning in
the timed runs). Runs alternate between the configurations; figures are medians.

Run: ``python benchmarks/bench_levels.py [--frames 1000] [--runs 5]``.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

import fbgfilter as fg
from fbgfilter.estimators.kalman import EKFTracker, UKFTracker
from fbgfilter.scenarios import simulate_scenario


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--runs", type=int, default=5)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    T = args.frames
    recs = {lvl: simulate_scenario("moving-contact", rng=np.random.default_rng(1), frames=T,
                                   level=lvl) for lvl in ("curvature", "wavelength")}
    procs = {lvl: fg.track(r.sensor, r.times, r.data, loads="point:1", method="ekf",
                           axial=False).process
             for lvl, r in recs.items()}
    configs = [("curvature", "curvature", True), ("wavelength, reduced", "wavelength", True),
               ("wavelength, full rows", "wavelength", False)]
    times: dict[tuple[str, str], list[float]] = {}
    for _ in range(args.runs):
        for name, lvl, reduce in configs:
            EKFTracker.reduce_readout = UKFTracker.reduce_readout = reduce
            rec = recs[lvl]
            for method in ("ekf", "ukf"):
                t0 = time.perf_counter()
                fg.track(rec.sensor, rec.times, rec.data, loads="point:1", method=method,
                         process=procs[lvl], axial=False)
                times.setdefault((name, method), []).append((time.perf_counter() - t0) / T)
    EKFTracker.reduce_readout = UKFTracker.reduce_readout = True
    print(f"fg.track, fixed process, one point load, {T} frames, median of {args.runs}")
    print(f"{'level':<24}{'method':<8}{'µs/frame':>10}{'frames/s':>10}{'vs curvature':>14}")
    for method in ("ekf", "ukf"):
        base = float(np.median(times[("curvature", method)]))
        for name, _, _ in configs:
            m = float(np.median(times[(name, method)]))
            print(f"{name:<24}{method:<8}{m * 1e6:>10.0f}{1 / m:>10.0f}{m / base:>13.2f}×")
    print("target: wavelength level within 1.3× of curvature level")


if __name__ == "__main__":
    main()
