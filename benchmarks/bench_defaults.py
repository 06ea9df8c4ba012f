"""Benchmark of the defaults' work before the filter (issue 13), side by side with the
previous defaults, every figure from the same run.

For each scenario (1000 frames, 20 gratings, curvature level, one point load unless the
scenario has two): ``fg.track`` with every default (process chosen and tuned on one
shared linearised recording, the axial decision screened from the tuning's following
pass, UKF) against the previous defaults (per-candidate linearisations, one EKF scoring
pass per candidate, the snapshot axial comparison on 8 frames:
``tests/reference.py::previous_default_process`` and ``recording_axial_choice``, then
the same UKF). Columns: CPU time of this process (``time.process_time``: less swayed
than the wall time by other work on a shared machine) of the work before the filter
(axial decision, prior, process choice and tuning — for "now" the steps ``fg.track``
takes, called one by one) and of the filter pass (``fg.track`` with the chosen process
and axial setting given), end-to-end frames/s (before + filter), force / location RMSE
and 95 % coverage of the UKF run with each choice.

Run: ``python benchmarks/bench_defaults.py [--frames 1000] [--runs 3]``.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import fbgfilter as fg
from fbgfilter.estimators.initialisation import recording_axial_choice, screened_axial_choice
from fbgfilter.estimators.tuning import choose_process, default_process_noise, tuning_start
from fbgfilter.metrics import score
from fbgfilter.scenarios import simulate_scenario

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from reference import previous_default_process  # noqa: E402

SCENARIOS = (("moving-contact", "point:1", 3), ("ramp", "point:1", 5),
             ("two-point", "point:2", 7))


def _median(fn, runs: int):
    out, value = [], None
    for _ in range(runs):
        t0 = time.process_time()
        value = fn()
        out.append(time.process_time() - t0)
    return float(np.median(out)), value


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    T, runs = args.frames, args.runs
    print(f"{T} frames, 20 gratings, curvature level, UKF, CPU s, median of {runs} runs")
    print(f"{'scenario':<16}{'defaults':<10}{'before s':>9}{'filter s':>9}{'f/s':>7}"
          f"{'kind':>6}{'F rmse mN':>11}{'s rmse mm':>11}{'cover %':>9}")
    for name, loads, seed in SCENARIOS:
        rec = simulate_scenario(name, rng=np.random.default_rng(seed), frames=T)
        sensor, times, data = rec.sensor, rec.times, rec.data
        Z = sensor.model_measurements(data)
        fg.track(sensor, times[:50], data[:50], loads=loads)      # warm caches
        new = fg.track(sensor, times, data, loads=loads)
        spec = new.load_model.spec
        t_filt, _ = _median(lambda: fg.track(sensor, times, data, loads=spec, axial=False,
                                             process=new.process), runs)

        def now():
            # what fg.track does before its filter pass, step by step
            base = sensor.model(loads)
            start = tuning_start(base, times, Z,
                                 default_process_noise(base, "random_walk", times[-1]))
            lm = base.load_model
            f = start.followed
            choice = screened_axial_choice(base, sensor.model(lm.with_axial(lm.n_point)),
                                           Z, start.frames[f], start.trajectory[f])
            if choice is None:
                choice = recording_axial_choice(base, Z)
                if choice.spec != lm.spec:
                    start = None
            return choose_process(sensor.model(choice.spec), times, Z, start=start)
        t_new_pre, chosen = _median(now, runs)
        assert chosen.process.kind == new.process.kind

        def previous():
            choice = recording_axial_choice(sensor.model(loads), Z)
            proc = previous_default_process(sensor.model(choice.spec), times, Z)[0]
            return choice.spec, proc
        t_old_pre, (old_spec, old_proc) = _median(previous, runs)
        old = fg.track(sensor, times, data, loads=old_spec, axial=False, process=old_proc)
        for label, series, pre in (("previous", old, t_old_pre),
                                   ("now", new, t_new_pre)):
            acc = score(series, rec.truth)
            kind = "CV" if series.process.kind == "constant_velocity" else "RW"
            print(f"{name:<16}{label:<10}{pre:>9.2f}{t_filt:>9.2f}"
                  f"{T / (pre + t_filt):>7.0f}{kind:>6}{1e3 * acc.force_rmse:>11.2f}"
                  f"{1e3 * acc.location_rmse:>11.3f}{100 * acc.coverage:>9.1f}")
        ratio = new.process.spectral_density / old_proc.spectral_density
        print(f"{'':<16}tuned density now / previous: "
              f"{', '.join(f'{r:.3f}' for r in ratio)}; axial {spec} / {old_spec}; "
              f"before-filter time now / previous: {t_new_pre / t_old_pre:.2f}, "
              f"now / filter pass: {t_new_pre / t_filt:.2f}")


if __name__ == "__main__":
    main()
