"""Benchmark of the snapshot (per-frame) load estimation of issue 3.

Simulated with the default rod (L = 0.2 m, 1 mm Nitinol, E = 60 GPa), 20 gratings at
np.linspace(0.005, 0.195, 20) and Gaussian curvature noise σ = 0.02 1/m per component
(fg.solve_static + a seeded np.random.default_rng). Test ranges:

* point loads: s ~ U[0.03, 0.2] m, |F| ~ U[0.1, 1] N in a uniformly random transverse
  direction (up to FL²/EI ≈ 13.6: very large deflection); two point loads ≥ 30 mm apart;
* distributed loads: width U[20, 60] mm, |q| ~ U[2, 10] N/m, random direction, not
  starting before 20 mm (a load covering the first gratings is barely observable); two
  distributed loads at least 10 mm apart (one in each half of the rod);
* load-count set: equal numbers of frames with 0, 1 (point or distributed) and 2 loads
  (point+point, dist+dist, point+dist).

Prints accuracy (mean force error as % of the maximum applied force, mean location
error), load-count accuracy, efficiency (RMSE / √CRLB and 95 % coverage) and speed
(frames/s, median of several runs, with scipy.optimize.least_squares as the baseline
measured in the same run).

Run:  python benchmarks/bench_snapshot.py [--quick]
"""

from __future__ import annotations

import os

# small matrices on a shared 2-core machine: BLAS threads only add contention
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import fbgfilter as fg  # noqa: E402
from fbgfilter.estimators.snapshot import crlb, estimate_snapshot  # noqa: E402

ROD = fg.Rod(length=0.2, diameter=1e-3, youngs_modulus=60e9)
STATIONS = np.linspace(0.005, 0.195, 20)
SIGMA = 0.02
SENSOR = fg.Sensor(ROD, STATIONS, noise_std=SIGMA)
L = ROD.length


# ----------------------------------------------------------------------------- scenarios
def direction(rng):
    a = rng.uniform(0.0, 2.0 * np.pi)
    return np.array([np.cos(a), np.sin(a), 0.0])


def point(rng, lo=0.03, hi=0.2):
    return fg.PointLoad(rng.uniform(lo, hi), rng.uniform(0.1, 1.0) * direction(rng))


def two_points(rng):
    while True:
        s1, s2 = np.sort(rng.uniform(0.03, 0.2, 2))
        if s2 - s1 >= 0.03:
            return [fg.PointLoad(s1, rng.uniform(0.1, 1.0) * direction(rng)),
                    fg.PointLoad(s2, rng.uniform(0.1, 1.0) * direction(rng))]


def dist(rng, lo=0.02, hi=0.2):
    w = rng.uniform(0.02, min(0.06, hi - lo))
    a = rng.uniform(lo, hi - w)
    return fg.DistributedLoad(a, a + w, rng.uniform(2.0, 10.0) * direction(rng))


def two_dists(rng):
    while True:
        d1, d2 = dist(rng, 0.02, 0.1), dist(rng, 0.1, 0.2)
        if d2.start - d1.end >= 0.01:
            return [d1, d2]


def point_and_dist(rng):
    while True:
        d = dist(rng)
        p = point(rng)
        if p.s > d.end + 0.01 or p.s < d.start - 0.01:
            return [p, d]


def spec_of(loads):
    n_p = sum(isinstance(ld, fg.PointLoad) for ld in loads)
    return fg.LoadModel(L, n_p, len(loads) - n_p).spec


def measure(loads, rng):
    u = fg.solve_static(ROD, loads, STATIONS).curvature[:, :2] if loads else np.zeros((20, 2))
    return u + SIGMA * rng.standard_normal(u.shape)


def timed(fn):
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


# ----------------------------------------------------------------------------- accuracy
def accuracy(name, make, n, rng):
    """Fixed-hypothesis, cold-started estimates of n random frames.

    Force error per load: |ΔF| of the transverse force vector (point loads) or of the
    resultant (fx, fy) of θ (distributed loads), as a fraction of the largest applied
    force (resultant) in the set; the error of the force per length q = F / w is
    reported too."""
    f_err, f_rel, f_max, loc_err, w_err, q_err, q_max, times = [], [], [], [], [], [], [], []
    conv = 0
    for _ in range(n):
        loads = make(rng)
        spec = spec_of(loads)
        lm = fg.LoadModel.from_spec(spec, L)
        y = measure(loads, rng)
        # the fixed hypothesis as written (axial=False): the plain model's accuracy
        est, dt = timed(lambda: estimate_snapshot(SENSOR, y, spec, axial=False))
        times.append(dt)
        conv += bool(est.diagnostics["converged"])
        truth = lm.theta(sorted([ld for ld in loads if isinstance(ld, fg.PointLoad)],
                                key=lambda p: p.s)
                         + sorted([ld for ld in loads if isinstance(ld, fg.DistributedLoad)],
                                  key=lambda d: d.start))
        fidx = lm.force_index()
        lidx = lm.location_index()
        blocks = lm.blocks

        def resultant(th, k):
            return th[fidx[k]]

        def per_length(th, k):
            return th[blocks[k].force] / th[blocks[k].width]

        frame_max = max(np.linalg.norm(resultant(truth, k)) for k in range(lm.n_loads))
        for k in range(lm.n_loads):
            e = np.linalg.norm(resultant(est.mean, k) - resultant(truth, k))
            f_err.append(e)
            f_rel.append(e / frame_max)
            f_max.append(np.linalg.norm(resultant(truth, k)))
            loc_err.append(abs(est.mean[lidx[k]] - truth[lidx[k]]))
            if k >= lm.n_point:
                wk = blocks[k].width
                w_err.append(abs(est.mean[wk] - truth[wk]))
                q_err.append(np.linalg.norm(per_length(est.mean, k) - per_length(truth, k)))
                q_max.append(np.linalg.norm(per_length(truth, k)))
    f_err, loc_err = np.array(f_err), np.array(loc_err)
    print(f"  {name:<18} n={n:4d}  mean |ΔF| = {1e3 * f_err.mean():.2f} mN = "
          f"{100 * f_err.mean() / max(f_max):.2f} % of the max applied force "
          f"({max(f_max):.2f} N); per-frame relative {100 * np.mean(f_rel):.2f} %; "
          f"mean location error {1e3 * loc_err.mean():.3f} mm "
          f"(95th pct {1e3 * np.quantile(loc_err, 0.95):.3f} mm)")
    if w_err:
        print(f"  {'':<18}         distributed: centre error above; width error "
              f"{1e3 * np.mean(w_err):.2f} mm; |Δq| {np.mean(q_err):.3f} N/m = "
              f"{100 * np.mean(q_err) / max(q_max):.2f} % of the max |q| ({max(q_max):.1f} N/m)")
    print(f"  {'':<18}         converged {conv}/{n}; median time {1e3 * np.median(times):.1f} ms")
    return f_err.mean() / max(f_max), loc_err.mean()


# ----------------------------------------------------------------------------- load count
def load_count(n_per, rng):
    makers = [lambda r: [],
              lambda r: [point(r)], lambda r: [dist(r)],
              two_points, two_dists, point_and_dist]
    weights = [2, 1, 1, 2 / 3, 2 / 3, 2 / 3]          # 0, 1 and 2 loads equally often
    counts = np.round(np.array(weights) * n_per / sum(weights)).astype(int)
    ok_count = ok_spec = total = 0
    confusion: dict = {}
    per_k = {0: [0, 0], 1: [0, 0], 2: [0, 0]}
    times = []
    for make, c in zip(makers, counts):
        for _ in range(c):
            loads = make(rng)
            y = measure(loads, rng)
            est, dt = timed(lambda: estimate_snapshot(SENSOR, y, "auto"))
            times.append(dt)
            truth = spec_of(loads)
            total += 1
            hit = est.load_model.n_loads == len(loads)
            ok_count += hit
            ok_spec += est.load_model.spec == truth
            per_k[len(loads)][0] += hit
            per_k[len(loads)][1] += 1
            if est.load_model.spec != truth:
                key = (truth, est.load_model.spec)
                confusion[key] = confusion.get(key, 0) + 1
    print(f"  frames {total}: number of loads correct {ok_count}/{total} = "
          f"{100 * ok_count / total:.1f} %  (0: {per_k[0][0]}/{per_k[0][1]}, 1: "
          f"{per_k[1][0]}/{per_k[1][1]}, 2: {per_k[2][0]}/{per_k[2][1]}); hypothesis (kinds "
          f"too) correct {100 * ok_spec / total:.1f} %")
    for (t, e), c in sorted(confusion.items(), key=lambda kv: -kv[1]):
        print(f"      {t:>15} -> {e:<15} x{c}")
    print(f"  cold 'auto' time per frame: median {1e3 * np.median(times):.1f} ms "
          f"({1 / np.median(times):.0f} frames/s)")
    return ok_count / total


# ----------------------------------------------------------------------------- efficiency
def efficiency(name, loads, n, rng):
    spec = spec_of(loads)
    lm = fg.LoadModel.from_spec(spec, L)
    truth = lm.theta(loads)
    u = fg.solve_static(ROD, loads, STATIONS).curvature[:, :2]
    est, sd = [], []
    for _ in range(n):
        e = estimate_snapshot(SENSOR, u + SIGMA * rng.standard_normal(u.shape), spec,
                              axial=False)
        est.append(e.mean)
        sd.append(e.std)
    est, sd = np.array(est), np.array(sd)
    bound = np.sqrt(np.diag(crlb(SENSOR, loads)))
    rmse = np.sqrt(np.mean((est - truth) ** 2, axis=0))
    cover = np.abs(est - truth) <= 1.959964 * sd
    ratio = rmse / bound
    sd_ratio = est.std(axis=0, ddof=1) / np.sqrt(np.mean(sd ** 2, axis=0))
    print(f"  {name:<16} n={n}: RMSE/√CRLB max {ratio.max():.3f} (per parameter "
          f"{np.array2string(ratio, precision=3)}); 95 % coverage {100 * cover.mean():.1f} % "
          f"(per parameter {np.array2string(100 * cover.mean(axis=0), precision=1)}); "
          f"MC sd / predicted sd {sd_ratio.min():.3f}..{sd_ratio.max():.3f}")
    return ratio.max(), cover.mean()


# ----------------------------------------------------------------------------- speed
def track_frames(make_loads, n, rng):
    frames = []
    for k in range(n):
        frames.append(measure(make_loads(k), rng))
    return frames


def run_tracking(frames, loads, **kw):
    prev = estimate_snapshot(SENSOR, frames[0], loads, **kw)
    t = time.perf_counter()
    nfev = 0
    for y in frames[1:]:
        prev = estimate_snapshot(SENSOR, y, loads, initial=prev, **kw)
        nfev += prev.diagnostics.get("nfev_total", prev.diagnostics["nfev"])
    dt = time.perf_counter() - t
    return (len(frames) - 1) / dt, nfev / (len(frames) - 1)


def run_cold(frames, loads, **kw):
    t = time.perf_counter()
    for y in frames:
        estimate_snapshot(SENSOR, y, loads, **kw)
    return len(frames) / (time.perf_counter() - t)


def tracking_count(rng, n_seg):
    """Warm-started 'auto' over a recording whose number of loads changes every n_seg
    frames (0 → 1 → 2 → 2 (dist) → 1 → 0), loads drifting slowly."""
    def loads_at(k):
        seg = (k // n_seg) % 6
        ph = 2 * np.pi * k / (4 * n_seg)
        p1 = fg.PointLoad(0.15 + 0.02 * np.sin(ph), (0.5 * np.cos(ph), 0.3, 0.0))
        p2 = fg.PointLoad(0.07, (-0.2, 0.4 * np.sin(ph) + 0.1, 0.0))
        d1 = fg.DistributedLoad(0.05, 0.09, (6.0 * np.cos(ph), -4.0, 0.0))
        return [[], [p1], [p1, p2], [p1, d1], [d1], []][seg]

    frames = [(loads_at(k), measure(loads_at(k), rng)) for k in range(6 * n_seg)]
    prev = None
    ok = 0
    refits = 0
    t = time.perf_counter()
    for loads, y in frames:
        prev = estimate_snapshot(SENSOR, y, "auto", initial=prev)
        ok += prev.load_model.n_loads == len(loads)
        refits += bool(prev.diagnostics["refit"])
    dt = time.perf_counter() - t
    n = len(frames)
    print(f"  tracking with changing load count: {n} frames, number of loads correct "
          f"{ok}/{n} = {100 * ok / n:.1f} %, {refits} cold refits, {n / dt:.0f} frames/s")
    return ok / n


def speed(rng, repeats, n_frames):
    def moving_one(k):
        s = 0.13 + 0.03 * np.sin(2 * np.pi * k / 200)
        a = 2 * np.pi * k / 400
        return [fg.PointLoad(s, 0.5 * np.array([np.cos(a), np.sin(a), 0.0]))]

    def moving_two(k):
        return moving_one(k) + [fg.PointLoad(0.07, (0.2, -0.3 + 0.001 * k, 0.0))]

    one = track_frames(moving_one, n_frames, rng)
    two = track_frames(moving_two, n_frames // 2, rng)
    res = {}
    for label, fn in [
        ("warm point:1 (own LM)", lambda: run_tracking(one, "point:1")),
        ("warm point:1 (scipy trf)", lambda: run_tracking(one, "point:1", solver="scipy")),
        ("cold point:1", lambda: (run_cold(one[:40], "point:1"), float("nan"))),
        ("warm auto, 1 load", lambda: run_tracking(one[: n_frames // 2], "auto")),
        ("warm auto, 2 loads", lambda: run_tracking(two, "auto")),
        ("cold auto", lambda: (run_cold(one[:15] + two[:15], "auto"), float("nan"))),
    ]:
        runs = [fn() for _ in range(repeats)]
        fps = np.median([r[0] for r in runs])
        res[label] = fps
        extra = "" if np.isnan(runs[0][1]) else f", {np.median([r[1] for r in runs]):.1f} " \
                                                 f"rod solves per frame"
        print(f"  {label:<26} {fps:8.0f} frames/s  ({1e3 / fps:6.2f} ms per frame{extra}; "
              f"median of {repeats} runs)")
    print(f"  own LM vs scipy least_squares (warm point:1): "
          f"{res['warm point:1 (own LM)'] / res['warm point:1 (scipy trf)']:.2f}x")
    return res


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer frames (smoke run)")
    args = parser.parse_args()
    q = args.quick
    rng = np.random.default_rng(20240603)
    estimate_snapshot(SENSOR, measure([point(rng)], rng), "auto")  # JIT load

    print("Accuracy (fixed hypothesis, cold start: segmentation + model-based fit)")
    a1 = accuracy("point:1", lambda r: [point(r)], 20 if q else 200, rng)
    a2 = accuracy("point:2 (≥30 mm)", two_points, 15 if q else 150, rng)
    a3 = accuracy("dist:2", two_dists, 10 if q else 100, rng)
    accuracy("point:1+dist:1", point_and_dist, 10 if q else 60, rng)

    print("\nNumber of loads ('auto', K_max = 2, Laplace evidence, cold start)")
    lc = load_count(30 if q else 300, rng)

    lt = tracking_count(rng, 10 if q else 40)

    print("\nEfficiency (Monte Carlo, cold-started model-based estimate)")
    n_mc = 60 if q else 500
    e1 = efficiency("point:1", [fg.PointLoad(0.1334, (0.5, 0.3, 0.0))], n_mc, rng)
    e2 = efficiency("point:2", [fg.PointLoad(0.0831, (0.6, -0.2, 0.0)),
                                fg.PointLoad(0.1717, (-0.1, 0.4, 0.0))], n_mc, rng)
    e3 = efficiency("dist:2", [fg.DistributedLoad(0.0313, 0.0722, (5.0, -3.0, 0.0)),
                               fg.DistributedLoad(0.1188, 0.1679, (-2.0, 6.0, 0.0))], n_mc, rng)

    print("\nSpeed (everything included: input checks, fit, covariance, Estimate)")
    sp = speed(rng, 3 if q else 5, 60 if q else 300)

    print("\nTargets")
    rows = [
        ("one point load: force error ≤ 1 % of max", f"{100 * a1[0]:.2f} %", a1[0] <= 0.01),
        ("one point load: location error ≤ 1 mm", f"{1e3 * a1[1]:.3f} mm", a1[1] <= 1e-3),
        ("two point loads: force error ≤ 2 %", f"{100 * a2[0]:.2f} %", a2[0] <= 0.02),
        ("two point loads: location error ≤ 2 mm", f"{1e3 * a2[1]:.3f} mm", a2[1] <= 2e-3),
        ("two distributed loads: force error ≤ 1 %", f"{100 * a3[0]:.2f} %", a3[0] <= 0.01),
        ("number of loads correct ≥ 95 % (cold)", f"{100 * lc:.1f} %", lc >= 0.95),
        ("number of loads correct ≥ 95 % (tracking)", f"{100 * lt:.1f} %", lt >= 0.95),
        ("RMSE ≤ 1.1 √CRLB", f"{max(e1[0], e2[0], e3[0]):.3f}",
         max(e1[0], e2[0], e3[0]) <= 1.1),
        ("95 % coverage in 93–97 %",
         f"{100 * min(e1[1], e2[1], e3[1]):.1f}..{100 * max(e1[1], e2[1], e3[1]):.1f} %",
         all(0.93 <= c <= 0.97 for c in (e1[1], e2[1], e3[1]))),
        ("warm point:1 ≥ 500 frames/s", f"{sp['warm point:1 (own LM)']:.0f}",
         sp["warm point:1 (own LM)"] >= 500),
        ("load-count search ≥ 50 frames/s (warm)",
         f"{min(sp['warm auto, 1 load'], sp['warm auto, 2 loads']):.0f}",
         min(sp["warm auto, 1 load"], sp["warm auto, 2 loads"]) >= 50),
        ("load-count search ≥ 50 frames/s (cold)", f"{sp['cold auto']:.0f}",
         sp["cold auto"] >= 50),
    ]
    for name, value, ok in rows:
        print(f"  {'met ' if ok else 'MISS'}  {name:<44} {value}")


if __name__ == "__main__":
    main()
