"""Benchmark of the issue-13 speed targets, every figure measured in the same run.

Scenario: the demo sensor (20 gratings, curvature level, σ = 0.02 1/m), one moving point
load (``moving-contact`` demo scenario) at 100 Hz, the process ``fg.track`` tunes passed
back in (fixed process, no tuning in the timed runs).

Rows:

* ``fg.track`` end to end with every default (process chosen and tuned), frames/s;
* ``fg.track`` with the fixed process, UKF and EKF, axial off (3 parameters) and on
  (4 parameters), frames/s;
* ``step`` (online, one frame at a time) for the same;
* the kernel-only bound: the time per frame spent in the compiled calls that evaluate
  the model (EKF: one solve with its Jacobian; UKF: the distinct θ of the 2n + 1 sigma
  points — 2p + 1 of them — in one call; load map, rod solve and rows fused), timed
  inside the ``step`` loop; "outside/kernel" is the rest of a ``step`` loop against it,
  both from the same run (the median over the runs of each run's ratio);
* the plain filterpy UKF baseline: filterpy's ``UnscentedKalmanFilter`` with the same
  sigma points and process, calling ``MeasurementModel.h`` once per sigma point (the
  "ten-line" UKF of the issue), and the library's UKF as a multiple of it.

Targets (issue 13): defaults ≥ 500 frames/s; fixed process UKF ≥ 5000, EKF ≥ 8000
frames/s through ``fg.track`` and ``step``; UKF ≥ 3 × the plain filterpy UKF.

Run: ``python benchmarks/bench_speed.py [--frames 1000] [--runs 5]``.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

import fbgfilter as fg
import fbgfilter.model
from fbgfilter.estimators.tracking import make_tracker
from fbgfilter.scenarios import simulate_scenario


def _median(fn, runs: int) -> float:
    out = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return float(np.median(out))


_KERNELS = ("evaluate_point_loads", "sigma_point_loads")


def _kernel_time(fn) -> tuple[float, float]:
    """(seconds ``fn()`` took, seconds of it spent in the compiled model evaluations):
    each evaluation timed by a wrapper around it (~0.2 µs per call, counted in the
    total, i.e. as work outside the kernel)."""
    spent = [0.0]
    saved = {name: getattr(fbgfilter.model._kernel, name) for name in _KERNELS}

    def timed(f):
        def call(*args):
            t0 = time.perf_counter()
            out = f(*args)
            spent[0] += time.perf_counter() - t0
            return out
        return call

    try:
        for name, f in saved.items():
            setattr(fbgfilter.model._kernel, name, timed(f))
        t0 = time.perf_counter()
        fn()
        total = time.perf_counter() - t0
    finally:
        for name, f in saved.items():
            setattr(fbgfilter.model._kernel, name, f)
    return total, spent[0]


def plain_filterpy_ukf(model, process, x0, P0, times, Z) -> None:
    """filterpy's UKF, h once per sigma point (the issue's naive baseline)."""
    n = process.n_state
    p = model.n_params
    pts = MerweScaledSigmaPoints(n, alpha=min(1.0, np.sqrt(3.0 / n)), beta=2.0, kappa=0.0)

    def hx(x):
        return model.h(x[:p])

    def fx(x, dt):
        return process.transition(dt) @ x

    ukf = UnscentedKalmanFilter(dim_x=n, dim_z=Z.shape[1], dt=0.01, hx=hx, fx=fx, points=pts)
    ukf.x, ukf.P, ukf.R = x0.copy(), P0.copy(), model.noise_cov
    last = times[0]
    for t, z in zip(times, Z):
        dt = t - last
        last = t
        ukf.Q = process.noise(dt) if dt > 0 else np.zeros((n, n))
        ukf.predict(dt=dt)
        ukf.update(z)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--runs", type=int, default=5)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    T, runs = args.frames, args.runs
    rec = simulate_scenario("moving-contact", rng=np.random.default_rng(3), frames=T)
    sensor, times, Z3 = rec.sensor, rec.times, rec.data
    Z = Z3.reshape(T, -1)

    t_default = _median(lambda: fg.track(sensor, times, Z3), max(1, runs // 2))
    print(f"{T} frames, 20 gratings, curvature level, median of {runs} runs")
    print(f"fg.track, every default (process='auto', tuned; method "
          f"{fg.track(sensor, times[:50], Z3[:50]).method}): {T / t_default:.0f} frames/s "
          f"(target 500)")
    print(f"\n{'case':<22}{'track f/s':>10}{'step f/s':>10}{'kernel f/s':>11}"
          f"{'outside/kernel':>15}{'target':>8}")
    for axial in (False, True):
        base = fg.track(sensor, times, Z3, loads="point:1", method="ekf", axial=axial)
        proc = base.process
        model = sensor.model("point:1", axial=axial)
        for method in ("ukf", "ekf"):
            t_track = _median(lambda: fg.track(sensor, times, Z3, loads="point:1",
                                               method=method, axial=axial, process=proc),
                              runs)
            trk = make_tracker(method, model=model, process=proc, prior_mean=base.mean[0],
                               prior_cov=base.cov[0], t0=times[0] - 0.01)

            def stepping():
                trk.reset()  # each run a new recording from the same prior (as track)
                for t, z in zip(times, Z):
                    trk.step(t, z)
            t_step = _median(stepping, runs)
            # the compiled calls that evaluate the model (load map, rod solve, rows fused),
            # timed inside the step loop: their share of a frame, the ratio of each run's
            # rest to its own kernel time (both from the same run: the machine's drift
            # between runs does not enter it), the median over the runs
            split = np.array([_kernel_time(stepping) for _ in range(runs)])
            t_kernel = float(np.median(split[:, 1])) / T
            outside = float(np.median((split[:, 0] - split[:, 1]) / split[:, 1]))
            target = 5000 if method == "ukf" else 8000
            name = f"{method}, axial {'on' if axial else 'off'} ({model.n_params} par)"
            print(f"{name:<22}{T / t_track:>10.0f}{T / t_step:>10.0f}{1 / t_kernel:>11.0f}"
                  f"{outside:>15.2f}{target:>8}")
        if not axial:
            t_plain = _median(lambda: plain_filterpy_ukf(model, proc, base.mean[0],
                                                         base.cov[0], times, Z), runs)
            t_ukf = _median(lambda: fg.track(sensor, times, Z3, loads="point:1",
                                             method="ukf", process=proc, axial=False),
                            runs)
            print(f"{'plain filterpy UKF':<22}{T / t_plain:>10.0f}"
                  f"{'':>10}{'':>11}{'':>15}{'':>8}   library UKF / plain: "
                  f"{t_plain / t_ukf:.2f}× (target 3×)")


if __name__ == "__main__":
    main()
