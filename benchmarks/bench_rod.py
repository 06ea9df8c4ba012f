"""Benchmark of the static rod solve (issue 2): fbgfilter vs scipy, single and batched.

Problem: the default demo rod (L = 0.2 m, d = 1 mm, E = 60 GPa), one point load
F = (0.5, 0.2, 0) N at s = 0.12 m (3-D bending, FL²/EI ≈ 2.7 with |F|), curvature at the
20 stations np.linspace(0.005, 0.195, 20).

Rows:

* ``fbgfilter.solve_static`` with the default SolverOptions, without and with the
  Jacobian;
* ``scipy.integrate.solve_ivp`` shooting (DOP853, rtol chosen for 1e-6 curvature
  accuracy) with ``scipy.optimize.root`` on the base moment — the baseline of the
  issue — and ``scipy.integrate.solve_bvp``;
* 13 load sets of two point loads (sigma-point-like perturbations of 6 parameters) in
  one ``fbgfilter.solve_batch`` call vs 13 separate ``solve_static`` calls.

Every timing is the median of repeated runs after warm-up, all measured in this run;
accuracy is max |u − u_ref| / max |u_ref| against a ``SolverOptions(steps=2048)`` solve.

Run: ``python benchmarks/bench_rod.py [--runs 200]``.
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Callable

import numpy as np
from scipy.integrate import solve_bvp, solve_ivp
from scipy.optimize import root

import fbgfilter as fg

ROD = fg.Rod(length=0.2, diameter=1e-3, youngs_modulus=60e9)
STATIONS = np.linspace(0.005, 0.195, 20)
LOAD_S = 0.12
LOAD_F = np.array([0.5, 0.2, 0.0])
LOADS = [fg.PointLoad(LOAD_S, LOAD_F)]

TARGET_SINGLE_US = 50.0
TARGET_JACOBIAN_US = 150.0
TARGET_SPEEDUP = 200.0


def median_time(fn: Callable[[], object], runs: int, warmup: int = 5) -> float:
    """Median wall time of ``fn()`` in seconds over ``runs`` calls after ``warmup``."""
    for _ in range(warmup):
        fn()
    times = np.empty(runs)
    for i in range(runs):
        t0 = time.perf_counter()
        fn()
        times[i] = time.perf_counter() - t0
    return float(np.median(times))


# --------------------------------------------------------------------------- scipy
def _rod_rhs(k: np.ndarray, n: np.ndarray):
    """Kirchhoff rod ODE y = (p, R row-major, m world) with constant internal force n."""
    def rhs(_s, y):
        r = y[3:12].reshape(3, 3)
        m = y[12:15]
        u = r.T @ m / k
        d3 = r[:, 2]
        u_hat = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
        return np.concatenate([d3, (r @ u_hat).ravel(), -np.cross(d3, n)])
    return rhs


def scipy_shooting(rtol: float) -> np.ndarray:
    """Curvature (M, 3) at the stations by solve_ivp shooting + root on m(0)."""
    k = np.array([ROD.EI, ROD.EI, ROD.GJ])
    L = ROD.length
    segments = [(0.0, LOAD_S, LOAD_F), (LOAD_S, L, np.zeros(3))]  # n(s) per segment
    rhs = [_rod_rhs(k, n) for *_, n in segments]
    y0 = np.concatenate([np.zeros(3), np.eye(3).ravel(), np.zeros(3)])
    atol = rtol * 1e-2

    def integrate(m0, record=False):
        y = y0.copy()
        y[12:15] = m0
        out = []
        for (a, b, _), f in zip(segments, rhs):
            t_eval = None
            if record:  # the stations in [a, b) and the segment end
                t_eval = np.append(STATIONS[(STATIONS >= a) & (STATIONS < b)], b)
            sol = solve_ivp(f, (a, b), y, method="DOP853", rtol=rtol, atol=atol,
                            t_eval=t_eval)
            if record:
                out.append(sol.y[:, :-1].T)
            y = sol.y[:, -1]
        return y, out

    m_lin = np.cross(LOAD_S * np.array([0.0, 0.0, 1.0]), LOAD_F)
    scale = np.abs(m_lin).max()
    sol = root(lambda m0: integrate(m0 * scale)[0][12:15] / scale, m_lin / scale,
               method="hybr", options={"xtol": 1e-12})
    _, rec = integrate(sol.x * scale, record=True)
    ys = np.vstack(rec)
    rot = ys[:, 3:12].reshape(-1, 3, 3)
    return np.einsum("mji,mj->mi", rot, ys[:, 12:15]) / k


def scipy_bvp(tol: float) -> np.ndarray:
    """Curvature (M, 3) at the stations by solve_bvp.

    The internal force jumps at the load, so the rod is split there and both pieces
    are mapped to τ ∈ [0, 1]: 30 states (15 per piece), 12 clamp conditions, 15
    continuity conditions at the load and 3 free-tip conditions.
    """
    k = np.array([ROD.EI, ROD.EI, ROD.GJ])
    L = ROD.length
    pieces = [(0.0, LOAD_S, LOAD_F), (LOAD_S, L, np.zeros(3))]

    def piece_rhs(y, n):
        r = y[3:12].reshape(3, 3, -1)
        u = np.einsum("jin,jn->in", r, y[12:15]) / k[:, None]
        d3 = r[:, 2, :]
        uh = np.zeros((3, 3, y.shape[1]))
        uh[0, 1], uh[0, 2] = -u[2], u[1]
        uh[1, 0], uh[1, 2] = u[2], -u[0]
        uh[2, 0], uh[2, 1] = -u[1], u[0]
        dr = np.einsum("ikn,kjn->ijn", r, uh).reshape(9, -1)  # R' = R û
        dm = -np.cross(d3, n[:, None], axis=0)
        return np.vstack([d3, dr, dm])

    def fun(_tau, y):
        return np.vstack([(b - a) * piece_rhs(y[15 * i:15 * i + 15], n)
                          for i, (a, b, n) in enumerate(pieces)])

    def bc(ya, yb):
        return np.concatenate([ya[0:3], ya[3:12] - np.eye(3).ravel(),
                               ya[15:30] - yb[0:15], yb[27:30]])

    tau = np.linspace(0.0, 1.0, 9)
    guess = np.zeros((30, tau.size))
    for i, (a, b, _) in enumerate(pieces):
        s = a + (b - a) * tau
        guess[15 * i + 2] = s
        guess[15 * i + 3:15 * i + 12] = np.eye(3).ravel()[:, None]
        arm = np.clip(LOAD_S - s, 0.0, None)
        guess[15 * i + 12:15 * i + 15] = np.cross(arm[:, None] * [0.0, 0.0, 1.0], LOAD_F).T
    sol = solve_bvp(fun, bc, tau, guess, tol=tol, max_nodes=20000)
    if not sol.success:
        raise RuntimeError(sol.message)
    ys = np.empty((STATIONS.size, 15))
    for i, (a, b, _) in enumerate(pieces):
        sel = (STATIONS >= a) & (STATIONS < b)
        ys[sel] = sol.sol((STATIONS[sel] - a) / (b - a))[15 * i:15 * i + 15].T
    rot = ys[:, 3:12].reshape(-1, 3, 3)
    return np.einsum("mji,mj->mi", rot, ys[:, 12:15]) / k


# --------------------------------------------------------------------------- batch
def sigma_point_params() -> tuple[fg.LoadStructure, np.ndarray]:
    """13 load sets of two point loads: θ0 and θ0 ± sqrt(1.5) σ_i e_i (6 parameters)."""
    theta0 = np.array([0.08, 0.4, -0.2, 0.15, -0.3, 0.25])  # (s, fx, fy) for 2 loads
    std = np.array([0.005, 0.05, 0.05, 0.005, 0.05, 0.05])
    c = np.sqrt(1.5)
    theta = np.array([theta0] + [theta0 + sg * c * std[i] * np.eye(6)[i]
                                 for i in range(6) for sg in (1, -1)])
    params = np.zeros((13, 8))
    params[:, [0, 1, 2]] = theta[:, :3]
    params[:, [4, 5, 6]] = theta[:, 3:]
    return fg.LoadStructure(("point", "point")), params


def rel_err(u: np.ndarray, ref: np.ndarray) -> float:
    return float(np.abs(u - ref).max() / np.abs(ref).max())


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=200, help="timed runs per fast row")
    parser.add_argument("--scipy-runs", type=int, default=15, help="timed runs per scipy row")
    args = parser.parse_args(argv)

    ref = fg.solve_static(ROD, LOADS, STATIONS, options=fg.SolverOptions(steps=2048)).curvature

    rows = []  # (name, seconds, relative error, note)
    t_single = median_time(lambda: fg.solve_static(ROD, LOADS, STATIONS), args.runs)
    u = fg.solve_static(ROD, LOADS, STATIONS).curvature
    rows.append(("fbgfilter solve_static", t_single, rel_err(u, ref), "default options"))
    t_jac = median_time(lambda: fg.solve_static(ROD, LOADS, STATIONS, jacobian=True),
                        args.runs)
    rows.append(("fbgfilter solve_static jacobian=True", t_jac, rel_err(u, ref),
                 "+ (20,3,4) Jacobian"))

    # loosest scipy tolerances that still give 1e-6 curvature accuracy
    ivp_rtol = next(r for r in (1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10)
                    if rel_err(scipy_shooting(r), ref) < 1e-6)
    t_ivp = median_time(lambda: scipy_shooting(ivp_rtol), args.scipy_runs, warmup=2)
    rows.append(("scipy solve_ivp DOP853 + root", t_ivp, rel_err(scipy_shooting(ivp_rtol), ref),
                 f"rtol={ivp_rtol:.0e}"))
    bvp_tol = next((t for t in (1e-4, 1e-5, 1e-6, 1e-7, 1e-8) if rel_err(scipy_bvp(t), ref) < 1e-6),
                   1e-8)
    t_bvp = median_time(lambda: scipy_bvp(bvp_tol), max(3, args.scipy_runs // 3), warmup=1)
    rows.append(("scipy solve_bvp", t_bvp, rel_err(scipy_bvp(bvp_tol), ref),
                 f"tol={bvp_tol:.0e}"))

    structure, params = sigma_point_params()
    loads13 = [structure.loads(p) for p in params]
    ref13 = fg.solve_batch(ROD, structure, params, STATIONS,
                           options=fg.SolverOptions(steps=2048)).curvature
    t_batch = median_time(lambda: fg.solve_batch(ROD, structure, params, STATIONS), args.runs)
    t_13 = median_time(lambda: [fg.solve_static(ROD, ld, STATIONS) for ld in loads13],
                       max(20, args.runs // 4))
    t_batch_j = median_time(lambda: fg.solve_batch(ROD, structure, params, STATIONS,
                                                   jacobian=True), args.runs)
    u13 = fg.solve_batch(ROD, structure, params, STATIONS).curvature
    rows.append(("fbgfilter solve_batch, 13 sets", t_batch, rel_err(u13, ref13),
                 "2 point loads, sigma points"))
    rows.append(("fbgfilter 13 x solve_static", t_13, rel_err(u13, ref13), "same 13 sets"))
    rows.append(("fbgfilter solve_batch, 13 sets, jacobian", t_batch_j, rel_err(u13, ref13),
                 "+ (13,20,3,8) Jacobian"))

    print(f"rod: L={ROD.length} m, d={ROD.diameter} m, E={ROD.youngs_modulus:.3g} Pa, "
          f"EI={ROD.EI:.4g} N m^2; load F={tuple(float(f) for f in LOAD_F)} N at s={LOAD_S} m; "
          f"{STATIONS.size} stations; median of {args.runs} runs "
          f"({args.scipy_runs} for scipy); load average {os.getloadavg()[0]:.2f} "
          f"on {os.cpu_count()} cores")
    print(f"{'case':42s} {'median':>12s} {'rel. error':>11s}  note")
    for name, t, err, note in rows:
        unit = f"{t * 1e6:9.1f} us" if t < 1e-2 else f"{t * 1e3:9.2f} ms"
        print(f"{name:42s} {unit:>12s} {err:11.1e}  {note}")
    print()
    speed_ivp = t_ivp / t_single
    speed_bvp = t_bvp / t_single
    print(f"speed-up vs scipy solve_ivp shooting: {speed_ivp:8.0f}x   "
          f"(vs solve_bvp: {speed_bvp:.0f}x)")
    print(f"batch of 13 / (13 x single solve_static): {t_batch / (13 * t_single):.2f}   "
          f"(/ measured 13-call loop: {t_batch / t_13:.2f})")
    print()
    checks = [
        (f"single solve <= {TARGET_SINGLE_US:.0f} us", t_single * 1e6 <= TARGET_SINGLE_US,
         f"{t_single * 1e6:.1f} us"),
        (f"with Jacobian <= {TARGET_JACOBIAN_US:.0f} us", t_jac * 1e6 <= TARGET_JACOBIAN_US,
         f"{t_jac * 1e6:.1f} us"),
        (f">= {TARGET_SPEEDUP:.0f}x faster than scipy", speed_ivp >= TARGET_SPEEDUP,
         f"{speed_ivp:.0f}x"),
        ("batch of 13 <= 13 x single", t_batch <= 13 * t_single,
         f"{t_batch * 1e6:.0f} us vs {13 * t_single * 1e6:.0f} us"),
        ("default accuracy <= 1e-6", rel_err(u, ref) <= 1e-6, f"{rel_err(u, ref):.1e}"),
    ]
    print("issue-2 targets:")
    for name, ok, value in checks:
        print(f"  [{'met' if ok else 'NOT met':7s}] {name:34s} {value}")


if __name__ == "__main__":
    main()
