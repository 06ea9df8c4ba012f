"""Benchmark of the rod kernel per tracker frame (issue 13): old vs new in the same run.

Scenario: the demo sensor (20 gratings, curvature level, σ = 0.02 1/m), the
``moving-contact`` demo scenario tracked by the UKF; the sigma points and the warm start
(the previous frame's base moment) are taken from frames of that run.

Rows (µs per call, and the kernel-only bound in frames/s = 1 / time):

* UKF sigma points, old: ``model.evaluate`` on the mean and the points whose θ moved
  (the tracker's call today: 1 + 2·3 = 7 sets, warm chain);
* UKF sigma points, new: ``model.evaluate_sigma_points`` on all 2n + 1 = 13 points (the
  rate directions copied, mirrors reflected, 1 % of σ for the points after the mean);
* EKF: ``model.evaluate(θ, jacobian=True)`` warm-started (one solve + parameter
  Jacobian);
* each with the default grid (``SolverOptions.steps`` = 32) and with 20 steps (the
  coarsest grid whose curvature error stays below 1 % of σ = 0.005 1/m over the demo's
  load range, tests/test_grid.py); the stations are knots, so 20 gratings make the
  20-step grid 21 RK4 steps instead of 41.

Variants are timed in interleaved rounds (each round every variant, ``--calls`` calls),
and the median over ``--rounds`` rounds is printed, so that the machine's load affects
them alike; wall time (µs/call and the kernel-only bound 1/time) and the process's CPU
time (less sensitive to other processes on a shared machine). Also printed: rod integrations per call and the largest curvature difference
to a tight (1e-13) full solve, in units of σ.

Run: ``python benchmarks/bench_kernel.py [--rounds 9] [--calls 200] [--frames 40]``.
"""

from __future__ import annotations

import argparse
import time
import warnings
from dataclasses import replace

import numpy as np

import fbgfilter as fg
from fbgfilter.estimators.tracking import make_tracker
from fbgfilter.rod import solve_batch, solve_sigma_points
from fbgfilter.scenarios import simulate_scenario


def frames_of_a_track(frames: int):
    """(sigma points (13, 3), previous frame's base moment (3,)) for a few frames."""
    rec = simulate_scenario("moving-contact", rng=np.random.default_rng(3), frames=300)
    T = rec.times.size
    Z = rec.data.reshape(T, -1)
    base = fg.track(rec.sensor, rec.times, rec.data, loads="point:1", method="ekf")
    model = rec.sensor.model("point:1")
    trk = make_tracker("ukf", model=model, process=base.process, prior_mean=base.mean[0],
                       prior_cov=base.cov[0], t0=rec.times[0] - 0.01)
    out = []
    keep = set(np.linspace(T // 3, T - 1, frames).astype(int))
    prev_m0 = None
    for k, (t, z) in enumerate(zip(rec.times, Z)):
        trk.step(t, z)
        kf = trk._kf
        if k in keep and prev_m0 is not None:
            sig = kf.points_fn.sigma_points(kf.x, kf.P)[:, :model.n_params]
            out.append((np.ascontiguousarray(sig), prev_m0))
        prev_m0 = model.evaluate(kf.x[:model.n_params]).base_moment[0]
    return model, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=9)
    ap.add_argument("--calls", type=int, default=200)
    ap.add_argument("--frames", type=int, default=40)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    model, cases = frames_of_a_track(args.frames)
    sigma = float(np.sqrt(np.diag(model.noise_cov).min()))
    models = {steps: replace(model, options=fg.SolverOptions(steps=steps))
              for steps in (32, 20)}
    lm = model.load_model

    def moved(sig):
        keep = np.r_[0, np.flatnonzero(np.any(sig[1:] != sig[0], axis=1)) + 1]
        return sig[keep]

    variants = {}
    for steps, mdl in models.items():
        variants[f"UKF sigma points, old ({steps} steps)"] = (
            lambda sig, m0, mdl=mdl: mdl.evaluate(moved(sig), initial_moment=m0))
        variants[f"UKF sigma points, new ({steps} steps)"] = (
            lambda sig, m0, mdl=mdl: mdl.evaluate_sigma_points(sig, initial_moment=m0))
        variants[f"EKF solve + Jacobian ({steps} steps)"] = (
            lambda sig, m0, mdl=mdl: mdl.evaluate(sig[0], jacobian=True, initial_moment=m0))

    # integrations per call and accuracy against a tight full solve
    tight = replace(model, options=fg.SolverOptions(tol=1e-13, steps=2048))
    info = {}
    for steps, mdl in models.items():
        opts = mdl.options
        n_old = n_new = n_ekf = 0
        e_old = e_new = 0.0
        for sig, m0 in cases:
            raw = lm.raw(sig)[0]
            n_old += solve_batch(mdl.rod, lm.structure, lm.raw(moved(sig))[0], mdl.stations,
                                 options=opts, initial_moment=m0).iterations.sum()
            n_new += solve_sigma_points(mdl.rod, lm.structure, raw, mdl.stations, theta=sig,
                                        options=opts, initial_moment=m0,
                                        moment_tol=0.25 * 1e-2 * sigma * mdl.rod.EI
                                        ).iterations.sum()
            n_ekf += solve_batch(mdl.rod, lm.structure, raw[:1], mdl.stations, options=opts,
                                 initial_moment=m0, jacobian=True).iterations.sum()
            ref = tight.evaluate(sig).z
            e_old = max(e_old, np.abs(mdl.evaluate(sig, initial_moment=m0).z - ref).max())
            e_new = max(e_new, np.abs(mdl.evaluate_sigma_points(sig, initial_moment=m0).z
                                      - ref).max())
        c = len(cases)
        info[f"UKF sigma points, old ({steps} steps)"] = (n_old / c, e_old / sigma)
        info[f"UKF sigma points, new ({steps} steps)"] = (n_new / c, e_new / sigma)
        info[f"EKF solve + Jacobian ({steps} steps)"] = (n_ekf / c, np.nan)

    for fn in variants.values():  # warm-up (compilation)
        fn(*cases[0])
    times = {name: [] for name in variants}
    cpu = {name: [] for name in variants}
    for _ in range(args.rounds):
        for name, fn in variants.items():
            t0, c0 = time.perf_counter(), time.process_time()
            for i in range(args.calls):
                fn(*cases[i % len(cases)])
            times[name].append((time.perf_counter() - t0) / args.calls)
            cpu[name].append((time.process_time() - c0) / args.calls)
    print(f"{len(cases)} frames of the moving-contact UKF, 20 gratings, σ = {sigma} 1/m; "
          f"median of {args.rounds} interleaved rounds of {args.calls} calls")
    print(f"{'variant':<38}{'µs/call':>9}{'kernel f/s':>12}{'CPU µs':>8}{'CPU f/s':>9}"
          f"{'integr.':>9}{'max err/σ':>11}")
    med = {name: float(np.median(t)) for name, t in times.items()}
    medc = {name: float(np.median(t)) for name, t in cpu.items()}
    for name, t in med.items():
        n, e = info[name]
        err = "" if np.isnan(e) else f"{e:.1e}"
        c = medc[name]
        print(f"{name:<38}{t * 1e6:>9.0f}{1 / t:>12.0f}{c * 1e6:>8.0f}{1 / c:>9.0f}"
              f"{n:>9.1f}{err:>11}")
    old_u, old_e = med["UKF sigma points, old (32 steps)"], med["EKF solve + Jacobian (32 steps)"]
    for steps in (32, 20):
        print(f"speed-up vs old at 32 steps, {steps} steps: UKF "
              f"{old_u / med[f'UKF sigma points, new ({steps} steps)']:.2f}x, EKF "
              f"{old_e / med[f'EKF solve + Jacobian ({steps} steps)']:.2f}x")


if __name__ == "__main__":
    main()
