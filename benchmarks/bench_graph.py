"""Benchmark of the gtsam factor-graph estimators (fbgfilter/estimators/graph.py).

Tracks one point load on the default demo rod (Nitinol, L = 0.2 m, 20 stations,
σ = 0.02 1/m, 100 Hz) moving smoothly (location 0.09–0.17 m, forces up to ~0.4 N):

* iSAM2 and fixed-lag (0.1 s) step time, one frame per step (target ≤ 5 ms);
* batch smoothing of a long recording (target: 10,000 frames ≤ 60 s), with its
  Levenberg–Marquardt iterations and model evaluations;
* accuracy: force RMSE, location RMSE, and the coverage of the 95 % intervals;
* the robust default (Huber 1.345 per whitened row) against ``robust=False`` on clean
  data (its efficiency cost) and under the fault model of issue 12 (a moving, rotating
  point load, 10 % missing gratings, 5 % dropped frames, 1 % outlier values of 25–100 σ):
  force RMSE in % of the largest force, 95 % coverage, rows down-weighted vs values hit.

The baseline, measured in the same run, is one warm-started rod solve with Jacobian
(``MeasurementModel.evaluate``), the unavoidable work per frame and linearisation.

Run:  python benchmarks/bench_graph.py [--frames 10000] [--online-frames 1000]
      [--repeats 3] [--batch-repeats 1] [--long-frames 5000] [--quick]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import fbgfilter as fg
from fbgfilter import metrics, simulate
from fbgfilter.estimators import tracking
from fbgfilter.estimators.graph import (DEFAULT_ROBUST, FixedLagTracker, GraphSmoother,
                                        ISAM2Tracker)
from fbgfilter.process import ProcessModel

DT = 0.01
SIGMA = 0.02
LAG = 0.1


def scenario(model, T: int, rng: np.random.Generator):
    """Times (T,), true θ (T, 3) and noisy curvature measurements (T, 40)."""
    t = DT * np.arange(T)
    truth = np.column_stack([0.13 + 0.04 * np.sin(2 * np.pi * 0.05 * t),
                             0.1 + 0.3 * np.cos(2 * np.pi * 0.07 * t),
                             0.3 * np.sin(2 * np.pi * 0.09 * t)])
    Z = model.evaluate(truth).z + rng.normal(scale=SIGMA, size=(T, model.n_meas))
    return t, truth, Z


def accuracy(series, truth) -> dict:
    e = series.mean[:, :3] - truth
    return {"force_rmse": float(np.sqrt(np.mean(np.sum(e[:, 1:] ** 2, axis=1)))),
            "location_rmse": float(np.sqrt(np.mean(e[:, 0] ** 2))),
            "coverage": float(np.mean(np.abs(e) <= 1.96 * series.std[:, :3]))}


def robust_default(frames: int, rate: float, seed: int = 0) -> None:
    """Clean vs faulty data, robust default vs robust=False, the three graph methods and
    the EKF (gating) for reference; one tuned process per recording."""
    rod = fg.Rod(length=0.2, diameter=1e-3, youngs_modulus=60e9)
    stations = np.linspace(0.005, 0.195, 20)
    lm = fg.LoadModel(0.2, n_point=1)
    times = np.arange(frames) / rate
    truth = simulate.moving_point_load(times)
    f_max = np.max(np.linalg.norm(truth[:, 1:], axis=1))
    faults = dict(missing=0.1, dropout=0.05, component_outliers=0.01,
                  outlier_scale=(25.0, 100.0))
    print(f"\nrobust default (Huber {DEFAULT_ROBUST}) vs robust=False: moving_point_load, "
          f"{frames} frames at {rate:g} Hz, seed {seed}")
    print(f"{'data':<7} {'method':<10} {'robust':<7} {'F rmse %max':>11} {'cover95':>8} "
          f"{'downweighted':>12} {'hit':>5} {'seconds':>8}")
    clean_rmse: dict = {}
    for name, kw in (("clean", {}), ("faulty", faults)):
        rec = simulate.simulate_recording(rod, stations, lm, truth, times, SIGMA,
                                          np.random.default_rng(seed), **kw)
        process = tracking.choose_process(rec.sensor.model(lm, False), rec.times,
                                          rec.sensor.model_measurements(rec.data)).process
        hit = int(rec.outlier_mask.sum())
        for method in ("ekf",) + tracking.GRAPH_METHODS:
            for robust in ((None,) if method == "ekf" else (None, False)):
                opts = {"lag": LAG} if method == "fixed-lag" else {}
                if method != "ekf":
                    opts["robust"] = robust
                t0 = time.perf_counter()
                series = fg.track(rec.sensor, rec.times, rec.data, loads=lm, method=method,
                                  process=process, **opts)
                sec = time.perf_counter() - t0
                acc = metrics.score(series, truth)
                rmse = 100 * acc.force_rmse / f_max
                label = "gate" if method == "ekf" else ("default" if robust is None else "off")
                down = series.diagnostics.get("downweighted", "")
                if name == "clean":
                    clean_rmse[(method, label)] = rmse
                print(f"{name:<7} {method:<10} {label:<7} {rmse:>11.3f} "
                      f"{100 * acc.coverage:>7.1f}% {down!s:>12} {hit:>5} {sec:>8.2f}")
    for method in tracking.GRAPH_METHODS:
        on, off = clean_rmse[(method, "default")], clean_rmse[(method, "off")]
        print(f"clean-data cost of the robust default, {method}: force RMSE "
              f"{on:.4f} % vs {off:.4f} % of max ({100 * (on / off - 1):+.1f} %)")


def time_online(tracker, t, Z) -> np.ndarray:
    """Wall time of every step, s."""
    tracker.reset()
    out = np.empty(t.size)
    for k in range(t.size):
        t0 = time.perf_counter()
        tracker.step(t[k], Z[k])
        out[k] = time.perf_counter() - t0
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=10_000, help="batch recording length")
    ap.add_argument("--online-frames", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3, help="repeats of the online runs")
    ap.add_argument("--batch-repeats", type=int, default=1)
    ap.add_argument("--long-frames", type=int, default=5000,
                    help="one long iSAM2 run: step time grows with the states kept")
    ap.add_argument("--robust-frames", type=int, default=1000,
                    help="frames of the robust-default comparison (at --robust-rate Hz)")
    ap.add_argument("--robust-rate", type=float, default=100.0)
    ap.add_argument("--quick", action="store_true", help="small sizes (smoke run)")
    args = ap.parse_args()
    if args.quick:
        args.frames, args.online_frames, args.repeats, args.long_frames = 500, 200, 1, 0
        args.robust_frames, args.robust_rate = 400, 50.0

    rod = fg.Rod(length=0.2, diameter=1e-3, youngs_modulus=60e9)
    sensor = fg.Sensor(rod, np.linspace(0.005, 0.195, 20), noise_std=SIGMA)
    model = sensor.model("point:1")  # with R = SIGMA² I
    process = ProcessModel("random_walk", [1e-5, 1e-3, 1e-3])
    prior_mean = np.array([0.1, 0.0, 0.0])
    prior_cov = np.diag([0.05, 1.0, 1.0]) ** 2
    problem = dict(model=model, process=process, prior_mean=prior_mean, prior_cov=prior_cov)
    rng = np.random.default_rng(0)

    # baseline: one warm-started rod solve with Jacobian
    th = np.array([[0.13, 0.3, 0.1]])
    m0 = model.evaluate(th).base_moment
    base = []
    for i in range(300):
        t0 = time.perf_counter()
        model.evaluate(th + 1e-6 * (i % 7), jacobian=True, initial_moment=m0)
        base.append(time.perf_counter() - t0)
    base_ms = 1e3 * float(np.median(base))

    rows = []  # (name, time text, ratio to baseline, accuracy dict, notes)
    t_on, truth_on, Z_on = scenario(model, args.online_frames, rng)
    for name, tracker in (
            ("iSAM2 step", ISAM2Tracker(**problem)),
            (f"fixed-lag {LAG:g} s step", FixedLagTracker(**problem, lag=LAG))):
        med, p95, late = [], [], []
        for _ in range(args.repeats):
            dt = time_online(tracker, t_on, Z_on)
            med.append(np.median(dt))
            p95.append(np.percentile(dt, 95))
            late.append(np.median(dt[-100:]))
        series = tracker.run(t_on, Z_on)
        ms = 1e3 * float(np.median(med))
        rows.append((name, f"{ms:.2f} ms (p95 {1e3 * np.median(p95):.2f}, last 100: "
                           f"{1e3 * np.median(late):.2f})", ms / base_ms,
                     accuracy(series, truth_on),
                     f"{args.online_frames} frames, "
                     f"{series.diagnostics['n_evaluations'] / args.online_frames:.1f} evals/frame, "
                     f"target 5 ms: {'met' if ms <= 5 else 'NOT met'}"))

    # the batch smoother on the same frames as the trackers, for accuracy side by side
    series = GraphSmoother(**problem).run(t_on, Z_on)
    sec = series.diagnostics["seconds"]
    rows.append((f"batch, same {args.online_frames}", f"{sec:.2f} s", 1e3 * sec /
                 args.online_frames / base_ms, accuracy(series, truth_on),
                 f"{series.diagnostics['iterations']} LM iterations (accuracy vs the trackers)"))

    if args.long_frames:
        t_l, truth_l, Z_l = scenario(model, args.long_frames, rng)
        tracker = ISAM2Tracker(**problem)
        dt = time_online(tracker, t_l, Z_l)
        ms = 1e3 * float(np.median(dt[-200:]))
        rows.append((f"iSAM2 step @{args.long_frames}", f"{ms:.2f} ms (median of last 200 steps, "
                     f"first 200: {1e3 * np.median(dt[:200]):.2f})", ms / base_ms, None,
                     f"one run; target 5 ms: {'met' if ms <= 5 else 'NOT met'}"))

    t_b, truth_b, Z_b = scenario(model, args.frames, rng)
    smoother = GraphSmoother(**problem)
    runs = []
    for _ in range(args.batch_repeats):
        series = smoother.run(t_b, Z_b)
        runs.append(series.diagnostics)
    d = runs[int(np.argsort([r["seconds"] for r in runs])[len(runs) // 2])]
    sec = d["seconds"]
    rows.append((f"batch {args.frames} frames", f"{sec:.1f} s (init {d['seconds_initial']:.1f}, "
                 f"LM {d['seconds_optimize']:.1f}, marginals {d['seconds_marginals']:.1f})",
                 1e3 * sec / args.frames / base_ms, accuracy(series, truth_b),
                 f"{d['iterations']} LM iterations, {d['n_evaluations'] / args.frames:.1f} "
                 f"evals/frame, target 60 s for 10,000: "
                 f"{'met' if sec * 10_000 / args.frames <= 60 else 'NOT met'}"))

    print(f"baseline: one rod solve + Jacobian (warm) = {base_ms:.3f} ms (median of 300)")
    print(f"{'estimator':<24} {'time (median of runs)':<48} {'x base/frame':>12} "
          f"{'F rmse mN':>10} {'s rmse mm':>10} {'cover95':>8}  notes")
    for name, text, ratio, acc, notes in rows:
        if acc is None:
            accs = f"{'':>10} {'':>10} {'':>8}"
        else:
            accs = (f"{1e3 * acc['force_rmse']:>10.3f} {1e3 * acc['location_rmse']:>10.4f} "
                    f"{acc['coverage']:>8.3f}")
        print(f"{name:<24} {text:<48} {ratio:>12.1f} {accs}  {notes}")
    robust_default(args.robust_frames, args.robust_rate)


if __name__ == "__main__":
    main()
