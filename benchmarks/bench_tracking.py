"""Benchmark of load tracking (issue 4, Kalman half): accuracy, speed, covariance health.

Scenario (accuracy): the default demo rod (L = 0.2 m, d = 1 mm, E = 60 GPa), 20 stations
np.linspace(0.005, 0.195, 20), σ = 0.02 1/m, one slowly moving point load
(:func:`fbgfilter.simulate.moving_point_load` with period 20 s: location 8→16 cm, force
0.15→0.35 N, direction swinging 1.5 rad) sampled at 100 Hz for 10 s.

Sections:

1. Accuracy table: force RMSE (fx, fy pooled), location RMSE, 95 % interval coverage (all
   components) and frames per second of every estimator, against the per-frame snapshot
   estimate (``estimate_frame`` warm-started from the previous frame). All estimators
   share the process model chosen and tuned by ``fg.track``'s default (``process="auto"``);
   the table also shows ``fg.track`` with its defaults end to end and the random-walk
   alternative; then the default against the speed of the load, and a changing
   distributed contact (coverage of every θ component and of the resultant).
   Graph methods are included when ``fbgfilter.estimators.graph`` imports.
2. Speed: median step rate (online ``step``) of the UKF and EKF with one point load, and
   of the UKF with two distributed loads, with the cost of the bare rod evaluations of
   one step measured in the same run as the baseline.
3. Covariance health: 10⁵ steps of EKF and UKF on a small ill-conditioned linear model
   with NaN rows, dropped frames and outliers; every covariance checked symmetric
   positive definite.

Run: ``python benchmarks/bench_tracking.py [--frames 1000] [--runs 5] [--long 100000]``.
"""

from __future__ import annotations

import argparse
import time
import warnings
from dataclasses import dataclass

import numpy as np

import fbgfilter as fg
from fbgfilter.estimators.kalman import EKFTracker, UKFTracker
from fbgfilter.process import ProcessModel
from fbgfilter.estimators.initialisation import initial_state
from fbgfilter.estimators.snapshot import estimate_frame
from fbgfilter.estimators.tracking import make_tracker, track
from fbgfilter.simulate import moving_point_load, simulate_recording

ROD = fg.Rod(length=0.2, diameter=1e-3, youngs_modulus=60e9)
STATIONS = np.linspace(0.005, 0.195, 20)
SIGMA = 0.02
SENSOR = fg.Sensor(ROD, STATIONS, noise_std=SIGMA)
RATE = 100.0  # Hz

TARGET_FILTER_VS_SNAPSHOT = 0.5
TARGET_HZ = {"ukf-point": 1000.0, "ekf-point": 1500.0, "ukf-dist2": 250.0}


def median_time(fn, runs: int) -> float:
    out = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return float(np.median(out))


def metrics(mean, cov, truth, lm) -> dict:
    fi = np.concatenate(lm.force_index())
    li = lm.location_index()
    n = truth.shape[1]
    err = mean[:, :n] - truth
    sd = np.sqrt(np.diagonal(cov, axis1=1, axis2=2))[:, :n]
    return {"force_rmse": float(np.sqrt(np.mean(err[:, fi] ** 2))),
            "loc_rmse": float(np.sqrt(np.mean(err[:, li] ** 2))),
            "coverage": float(np.mean(np.abs(err / sd) < 1.959964))}


# --------------------------------------------------------------------------- 1. accuracy
def accuracy(frames: int) -> None:
    lm = fg.LoadModel.from_spec("point:1", ROD.length)
    times = np.arange(frames) / RATE
    truth = moving_point_load(times, period=20.0)
    rec = simulate_recording(ROD, STATIONS, lm, truth, times, SIGMA, np.random.default_rng(2024))
    C = rec.curvature

    model1 = SENSOR.model(lm)
    rows = []
    t0 = time.perf_counter()
    prev = None
    snap_m, snap_c = [], []
    for k in range(frames):
        prev = estimate_frame(model1, C[k].reshape(-1), initial=prev)
        snap_m.append(prev.mean)
        snap_c.append(prev.cov)
    el = time.perf_counter() - t0
    snap = metrics(np.array(snap_m), np.array(snap_c), truth, lm)
    rows.append(("snapshot (per frame)", snap, frames / el, ""))

    t0 = time.perf_counter()
    default = track(SENSOR, times, C)
    el = time.perf_counter() - t0
    tun = default.tuning
    rows.append(("fg.track defaults (ukf)", metrics(default.mean, default.cov, truth, lm),
                 frames / el, f"incl. choice + tuning ({default.diagnostics['tuning_passes']} "
                              f"EKF passes over 300 frames)"))
    proc = default.process
    model = default.diagnostics["model"]
    # every estimator from the same prior and process model as the default call
    x0, P0, _ = initial_state(model, rec.measurements, proc)
    methods = ["ekf", "iekf", "ukf", "ekf-rts", "iekf-rts", "ukf-rts"]
    try:
        from fbgfilter.estimators import graph  # noqa: F401
        methods += ["smoother", "isam2", "fixed-lag"]
    except ImportError as err:
        print(f"(graph methods skipped: {err})")
    results = {}
    for m in methods:
        kw = {"lag": 0.2} if m == "fixed-lag" else {}
        trk = make_tracker(m, model=model, process=proc, prior_mean=x0, prior_cov=P0, **kw)
        t0 = time.perf_counter()
        s = trk.run(times, rec.measurements)
        el = time.perf_counter() - t0
        results[m] = metrics(s.mean, s.cov, truth, lm)
        rows.append((m, results[m], frames / el, "lag 0.2 s" if m == "fixed-lag" else ""))
    rw = track(SENSOR, times, C, method="ukf", process="random_walk")
    rows.append(("fg.track ukf, random walk", metrics(rw.mean, rw.cov, truth, lm),
                 float("nan"), "tuned RW process"))
    rws = track(SENSOR, times, C, method="ukf-rts", process=rw.process)
    rows.append(("ukf-rts, random walk", metrics(rws.mean, rws.cov, truth, lm),
                 float("nan"), ""))

    print(f"== 1. accuracy: slowly moving point load, {frames} frames at {RATE:.0f} Hz, "
          f"sigma = {SIGMA} 1/m")
    q = np.array2string(proc.spectral_density, precision=3)
    lls = {k: round(v, 1) for k, v in default.diagnostics["process_log_likelihood"].items()}
    print(f"process chosen by fg.track: {proc.kind} (innovation log-likelihoods {lls}); "
          f"q = {q} (factors {np.array2string(tun.process_scale, precision=3)} on the "
          f"rod-scale default)")
    print(f"{'estimator':<30} {'force RMSE mN':>14} {'/snapshot':>10} {'loc RMSE mm':>12} "
          f"{'coverage95':>11} {'frames/s':>10}  notes")
    for name, r, hz, note in rows:
        print(f"{name:<30} {1e3 * r['force_rmse']:>14.3f} "
              f"{r['force_rmse'] / snap['force_rmse']:>10.2f} {1e3 * r['loc_rmse']:>12.3f} "
              f"{r['coverage']:>11.3f} {hz:>10.0f}  {note}")
    print("\nfg.track defaults vs the speed of the load (same scenario, other periods; "
          "snapshot every 5th frame):")
    print(f"{'period s':>9} {'process':<18} {'filtered/snap':>14} {'smoothed/snap':>14} "
          f"{'coverage':>9} {'smoothed cov':>13}")
    for period in (5.0, 20.0, 60.0):
        tr = moving_point_load(times, period=period)
        rc = simulate_recording(ROD, STATIONS, lm, tr, times, SIGMA, np.random.default_rng(7))
        prev, sm = None, []
        for k in range(0, frames, 5):
            prev = estimate_frame(model1, rc.curvature[k].reshape(-1), initial=prev)
            sm.append(prev.mean[1:])
        rs = np.sqrt(np.mean((np.array(sm) - tr[::5, 1:]) ** 2))
        for kind in ("auto", "random_walk", "constant_velocity"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                f = track(SENSOR, times, rc.curvature, process=kind)
            sm_ = track(SENSOR, times, rc.curvature, method="ukf-rts", process=f.process)
            a, b = metrics(f.mean, f.cov, tr, lm), metrics(sm_.mean, sm_.cov, tr, lm)
            bound = " (tuning at bound)" if f.tuning.diagnostics["at_bound"] else ""
            if kind == "auto":
                bound += f" -> {f.process.kind}"
            print(f"{period:>9.0f} {kind:<18} {a['force_rmse'] / rs:>14.2f} "
                  f"{b['force_rmse'] / rs:>14.2f} {a['coverage']:>9.3f} "
                  f"{b['coverage']:>13.3f}{bound}")
    f_ratio = results["ukf"]["force_rmse"] / snap["force_rmse"]
    s_ok = all(results[f"{b}-rts"]["force_rmse"] <= results[b]["force_rmse"]
               for b in ("ekf", "iekf", "ukf"))
    print(f"target: filtered force RMSE <= {TARGET_FILTER_VS_SNAPSHOT} x snapshot: UKF "
          f"{f_ratio:.2f} ({'met' if f_ratio <= TARGET_FILTER_VS_SNAPSHOT else 'NOT met'}); "
          f"EKF {results['ekf']['force_rmse'] / snap['force_rmse']:.2f}; "
          f"smoothed <= filtered: {'met' if s_ok else 'NOT met'}")


def distributed_contact() -> None:
    """Coverage of a changing distributed contact with the defaults."""
    from fbgfilter import scenarios

    print("\ndistributed contact (scenario 'distributed-contact', 250 frames, dist:1, "
          "fg.track defaults): 95 % coverage per component and of the resultant |F|")
    print(f"{'seed':>5} {'method':<9} {'process':<18} {'c':>6} {'w':>6} {'fx':>6} {'fy':>6} "
          f"{'|F|':>6} {'|F| RMSE mN':>12}")
    for seed in (0, 1):
        sim = scenarios.simulate_scenario("distributed-contact",
                                          rng=np.random.default_rng(seed), frames=250)
        res = np.hypot(sim.truth[:, 2], sim.truth[:, 3])
        for method in ("ukf", "ukf-rts"):
            sensor = fg.Sensor(sim.rod, sim.stations, noise_std=sim.noise)
            s = track(sensor, sim.times, sim.data, loads="dist:1", method=method)
            cov = np.mean(np.abs(s.theta - sim.truth) / s.std[:, :4] < 1.959964, axis=0)
            cm = np.mean(np.abs(s.magnitudes[:, 0] - res) / s.magnitude_std[:, 0] < 1.959964)
            rm = 1e3 * np.sqrt(np.mean((s.magnitudes[:, 0] - res) ** 2))
            print(f"{seed:>5} {method:<9} {s.process.kind:<18} "
                  + " ".join(f"{v:>6.3f}" for v in cov) + f" {cm:>6.3f} {rm:>12.3f}")


# --------------------------------------------------------------------------- 2. speed
@dataclass
class SpeedCase:
    name: str
    spec: str
    theta0: np.ndarray
    cls: type


def _dist2_truth(times):
    # two patches 40 and 50 mm wide; θ holds their resultants (force per length × width)
    w = 2 * np.pi * times / 20.0
    return np.stack([0.06 + 0.01 * np.sin(w), 0.04 + 0 * w, 0.04 * (4.0 + np.sin(w)),
                     0.04 * (2.0 + 0 * w), 0.15 + 0.01 * np.cos(w), 0.05 + 0 * w,
                     0.05 * (-3.0 + 0 * w), 0.05 * (3.0 + np.cos(w))], 1)


def speed(runs: int, steps: int = 400) -> None:
    print(f"\n== 2. speed: online step rate, 20 stations (median of {runs} runs of {steps} "
          f"steps after {steps // 4} warm-up steps)")
    print(f"{'case':<28} {'step us':>9} {'rate Hz':>9} {'target Hz':>10} {'rod us':>8} "
          f"{'rod share':>10}  status")
    times = np.arange(steps + steps // 4) / RATE
    cases = [("ukf-point", "point:1", UKFTracker), ("ekf-point", "point:1", EKFTracker),
             ("ukf-dist2", "dist:2", UKFTracker)]
    for name, spec, cls in cases:
        lm = fg.LoadModel.from_spec(spec, ROD.length)
        model = SENSOR.model(lm)
        if spec == "point:1":
            truth = moving_point_load(times, period=20.0)
            q = np.array([1e-6, 1e-4, 1e-4])
        else:
            truth = _dist2_truth(times)
            q = np.tile([1e-6, 1e-7, 1e-2, 1e-2], 2)
        rec = simulate_recording(ROD, STATIONS, lm, truth, times, SIGMA,
                                 np.random.default_rng(7))
        Z = rec.measurements
        proc = ProcessModel("random_walk", q)
        P0 = np.diag(np.maximum(1e-3 * np.abs(truth[0]), 1e-4) ** 2)
        per_step = []
        for _ in range(runs):
            trk = cls(model=model, process=proc, prior_mean=truth[0], prior_cov=P0)
            w = steps // 4
            for k in range(w):
                trk.step(times[k], Z[k])
            t0 = time.perf_counter()
            for k in range(w, w + steps):
                trk.step(times[k], Z[k])
            per_step.append((time.perf_counter() - t0) / steps)
        step_s = float(np.median(per_step))
        # baseline: the rod evaluations of one step, same warm starts, same run
        x_state, P_state = trk._get_state()
        x = x_state[: model.n_params]
        if cls is UKFTracker:
            sig = trk._kf.points_fn.sigma_points(x_state, P_state)[:, : model.n_params]
            rod_s = median_time(lambda: model.evaluate(sig), 200)
        else:
            m0 = model.evaluate(x).base_moment[0]
            rod_s = median_time(lambda: model.evaluate(x, jacobian=True, initial_moment=m0),
                                200)
        hz = 1.0 / step_s
        ok = "met" if hz >= TARGET_HZ[name] else "NOT met"
        print(f"{name:<28} {1e6 * step_s:>9.0f} {hz:>9.0f} {TARGET_HZ[name]:>10.0f} "
              f"{1e6 * rod_s:>8.0f} {rod_s / step_s:>10.2f}  {ok}")


# --------------------------------------------------------------------------- 3. health
class _Linear:
    def __init__(self, A, noise_cov):
        self.A = A
        self.n_meas, self.n_params = A.shape
        self.names = tuple(f"t{i}" for i in range(self.n_params))
        self.load_model = None
        self.noise_cov = noise_cov

    def evaluate(self, theta, jacobian=False, initial_moment=None):
        th = np.atleast_2d(theta)

        class E:
            pass

        e = E()
        e.z = th @ self.A.T
        e.jacobian = np.broadcast_to(self.A, (th.shape[0],) + self.A.shape) if jacobian else None
        e.base_moment = np.zeros((th.shape[0], 3))
        return e


def health(T: int) -> None:
    print(f"\n== 3. covariance health: {T} steps, ill-conditioned linear model "
          f"(scales 1e-4..1e2, a nearly unobservable direction, R = 1e-8), 10 % NaN rows, "
          f"5 % dropped frames, 2 % outliers")
    rng = np.random.default_rng(8)
    scale = np.array([1e-4, 1.0, 1e2])
    A = rng.standard_normal((8, 3)) / scale
    A[:, 2] *= 1e-6
    model = _Linear(A, 1e-8 * np.eye(8))
    proc = ProcessModel("constant_velocity", (1e-3 * scale) ** 2)
    times = np.cumsum(rng.uniform(1e-4, 1e-2, T))
    Z = 1e-4 * rng.standard_normal((T, 8))
    Z[rng.random((T, 8)) < 0.1] = np.nan
    Z[rng.random(T) < 0.05] = np.nan
    Z[rng.random(T) < 0.02] += 1e3
    for cls in (EKFTracker, UKFTracker):
        trk = cls(model=model, process=proc, prior_mean=np.zeros(6),
                  prior_cov=np.diag(np.r_[scale, scale] ** 2))
        bad = 0
        worst = np.inf
        gated = 0
        t0 = time.perf_counter()
        for k in range(T):
            est = trk.step(times[k], Z[k])
            P = est.cov
            gated += est.diagnostics["gated"]
            if not np.array_equal(P, P.T):
                bad += 1
                continue
            d = np.sqrt(np.diag(P))
            worst = min(worst, float(np.linalg.eigvalsh(P / np.outer(d, d)).min()))
        el = time.perf_counter() - t0
        print(f"{cls.__name__:<12} {T} steps in {el:.1f} s: non-symmetric {bad}, smallest "
              f"eigenvalue of the correlation matrix {worst:.2e} "
              f"({'SPD throughout' if bad == 0 and worst > 0 else 'NOT SPD'}), gated {gated}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--long", type=int, default=100_000)
    args = ap.parse_args()
    accuracy(args.frames)
    distributed_contact()
    speed(args.runs)
    health(args.long)


if __name__ == "__main__":
    main()
