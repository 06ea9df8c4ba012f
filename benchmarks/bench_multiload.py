"""Benchmark of ``fg.track(sensor, times, z, loads="auto")`` (issue 10 item 3): the bank of
Kalman filters over load hypotheses.

Sections:

1. Calibration where the model holds: 1 → 2 → 1 loads over 10 s at 100 Hz (σ = 0.02 1/m,
   the changes at 3 s and 7 s, as in tests/test_multiload.py) with every load parameter
   drawn from a constant-velocity process (white accelerations, seeded), tracked with
   the defaults (``method="ekf-rts"``, ``process="auto"``) and with the true process
   model given. Count accuracy outside ±0.3 s of a change, force and location RMSE,
   and the 95 % coverage of the present loads' parameters (filtered and smoothed) on
   every 10th frame. On the sinusoidal truths of the test the smoother over-covers
   (98–99 %); here, where the truth is a realisation of the model class, it does not.
2. 1 → 0 → 1 (the "appear-disappear" scenario, 300 frames): count accuracy, force and
   location RMSE of ekf-rts, iekf-rts and ukf-rts with ``loads="auto"``.

Run: ``python benchmarks/bench_multiload.py [--seeds 11 12]``.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import fbgfilter as fg
from fbgfilter.metrics import score
from fbgfilter.scenarios import simulate_scenario

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_multiload import (Q_FORCE, Q_LOCATION, _far_from_changes,  # noqa: E402
                            _thinned_coverage, _true_count, drawn_one_two_one)

def calibration(seeds) -> None:
    cases = {11: (0.30, 2.0), 12: (0.88, -1.2)}
    q = np.array([Q_LOCATION, Q_FORCE, Q_FORCE] * 2)
    for label, kwargs in (("defaults", {}),
                          ("true process", {"process": "constant_velocity",
                                            "process_noise": q})):
        tracked = []
        print(f"\n1. CV-drawn truths, {label}")
        for seed in seeds:
            at, angle = cases.get(seed, (0.30, 2.0))
            rec, truth = drawn_one_two_one(seed, at, angle)
            t0 = time.perf_counter()
            s = fg.track(rec.sensor, rec.times, rec.data, loads="auto", method="ekf-rts",
                         **kwargs)
            dt = time.perf_counter() - t0
            tracked.append((rec, truth, s))
            for name, ser in (("filtered", s.filtered), ("smoothed", s)):
                far = _far_from_changes(ser.times)
                acc = score(ser, truth)
                print(f"  seed {seed} {name:8s}: count {np.mean((ser.n_loads == _true_count(truth))[far]):.3f}"
                      f"  force {acc.force_rmse * 1e3:.2f} mN  location "
                      f"{acc.location_rmse * 1e3:.2f} mm  ({dt:.0f} s, "
                      f"{s.diagnostics['process_kind']})")
        for which in ("filtered", "smoothed"):
            cov, parts = _thinned_coverage(tracked, which)
            print(f"  coverage {which}: {100 * cov:.1f} % "
                  f"({', '.join(f'{100 * c:.1f} % of {n}' for c, n in parts)} nominal draws)")


def appear_disappear(seeds) -> None:
    print("\n2. appear-disappear (1 -> 0 -> 1), 300 frames")
    for seed in seeds:
        rec = simulate_scenario("appear-disappear", rng=np.random.default_rng(seed),
                                frames=300, level="curvature")
        truth = np.column_stack([rec.truth, np.zeros((300, 3))])
        f_max = float(np.max(np.hypot(rec.truth[:, 1], rec.truth[:, 2])))
        for method in ("ekf-rts", "iekf-rts", "ukf-rts"):
            s = fg.track(rec.sensor, rec.times, rec.data, loads="auto", method=method)
            for name, ser in (("filtered", s.filtered), ("smoothed", s)):
                acc = score(ser, truth)
                print(f"  seed {seed} {method:8s} {name:8s}: count {acc.count_accuracy:.3f}  "
                      f"force {acc.force_rmse * 1e3:.2f} mN ({100 * acc.force_rmse / f_max:.1f} %)"
                      f"  location {acc.location_rmse * 1e3:.2f} mm "
                      f"({s.diagnostics['process_kind']})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[11, 12])
    parser.add_argument("--section", choices=["all", "calibration", "appear"],
                        default="all")
    args = parser.parse_args()
    warnings.simplefilter("ignore", fg.MisfitWarning)
    if args.section in ("all", "calibration"):
        calibration(args.seeds)
    if args.section in ("all", "appear"):
        appear_disappear([2, 3])


if __name__ == "__main__":
    main()
