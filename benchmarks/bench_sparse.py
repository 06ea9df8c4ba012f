"""Monte Carlo of the snapshot estimate on a 4-active-area needle (issue 11, item 3).

The needle: L = 0.2 m, solid, diameter 1.27 mm, E = 83 GPa (EI = 0.0106 N·m²), four
active areas at irregular arc lengths ``STATIONS`` (55, 40 and 35 mm apart, the last
15 mm from the tip), curvature noise σ = ``SIGMA`` per component (see
``docs/estimators.md``, "Sparse layouts", for the choice). Each draw has its own truth:
a point load at s ~ U[0.17, 0.20] m (the tip region: on either side of the last active
area) with |F| ~ U[``F_MIN``, ``F_MAX``] N in a uniformly random transverse direction
(tip deflection 6–25 mm, i.e. 3–12 % of the length) and one noisy frame of it.

For each draw: the fixed-hypothesis snapshot ``fg.estimate_snapshot(sensor, z,
"point:1")``, its error, its own 95 % intervals, and the Cramér–Rao bound
``fg.crlb(sensor, [load])`` at the truth. Printed per component (s, fx, fy) and for the
force vector: RMS of the error divided by the bound's σ (1 = efficient), the fraction of
draws inside the 95 % interval, and (``--auto``) how often ``loads="auto"`` chose one
point load.

Run:  python benchmarks/bench_sparse.py [--draws 2000] [--sigma 0.05] [--auto [--auto-draws 300]]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import fbgfilter as fg  # noqa: E402

ROD = fg.Rod(length=0.2, diameter=1.27e-3, youngs_modulus=83e9)
STATIONS = np.array([0.050, 0.105, 0.145, 0.185])
SIGMA = 0.05
F_MIN, F_MAX = 0.05, 0.2
S_RANGE = (0.17, 0.20)
Z95 = 1.959963984540054


def draw_load(rng: np.random.Generator) -> fg.PointLoad:
    a = rng.uniform(0.0, 2.0 * np.pi)
    f = rng.uniform(F_MIN, F_MAX)
    return fg.PointLoad(rng.uniform(*S_RANGE), (f * np.cos(a), f * np.sin(a), 0.0))


def monte_carlo(n_draws: int, seed: int = 11, sigma: float = SIGMA,
                stations: np.ndarray = STATIONS, loads: str = "point:1") -> dict:
    """Per draw: truth θ, estimate θ̂, the estimate's σ, the CRLB σ (n_draws, 3) each,
    and the force-block CRLB and estimate covariances (n_draws, 2, 2)."""
    sensor = fg.Sensor(ROD, stations, noise_std=sigma)
    lm = fg.LoadModel.from_spec("point:1", ROD.length)
    rng = np.random.default_rng(seed)
    out = {k: [] for k in ("truth", "mean", "sd", "crlb_sd", "crlb_f", "cov_f", "spec")}
    for _ in range(n_draws):
        load = draw_load(rng)
        u = fg.solve_static(ROD, [load], stations).curvature[:, :2]
        z = u + sigma * rng.standard_normal(u.shape)
        est = fg.estimate_snapshot(sensor, z, loads=loads)
        bound = fg.crlb(sensor, [load], load_model=lm)
        out["truth"].append(lm.theta([load]))
        out["spec"].append(est.load_model.spec)
        if est.load_model.spec == "point:1":
            out["mean"].append(est.mean)
            out["sd"].append(np.sqrt(np.diag(est.cov)))
            out["cov_f"].append(est.cov[1:, 1:])
        else:
            out["mean"].append(np.full(3, np.nan))
            out["sd"].append(np.full(3, np.nan))
            out["cov_f"].append(np.full((2, 2), np.nan))
        out["crlb_sd"].append(np.sqrt(np.diag(bound)))
        out["crlb_f"].append(bound[1:, 1:])
    return {k: (np.array(v) if k != "spec" else v) for k, v in out.items()}


def summary(mc: dict) -> dict:
    """RMS of error / CRLB σ and 95 % coverage per component (s, fx, fy) and for the
    force vector (error² / trace of the CRLB force block; Mahalanobis coverage with 2
    degrees of freedom)."""
    ok = np.all(np.isfinite(mc["mean"]), axis=1)
    err = (mc["mean"] - mc["truth"])[ok]
    ratio = np.sqrt(np.mean((err / mc["crlb_sd"][ok]) ** 2, axis=0))
    cover = np.mean(np.abs(err) <= Z95 * mc["sd"][ok], axis=0)
    ef = err[:, 1:]
    f_ratio = np.sqrt(np.mean(np.sum(ef ** 2, axis=1))
                      / np.mean(np.trace(mc["crlb_f"][ok], axis1=1, axis2=2)))
    d2 = np.einsum("ki,kij,kj->k", ef, np.linalg.inv(mc["cov_f"][ok]), ef)
    f_cover = float(np.mean(d2 <= -2.0 * np.log(0.05)))     # χ²₂ 95 % quantile
    return {"n": int(ok.sum()), "ratio": ratio, "cover": cover, "force_ratio": f_ratio,
            "force_cover": f_cover}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=2000)
    ap.add_argument("--sigma", type=float, default=SIGMA)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--auto", action="store_true", help="also run loads='auto'")
    ap.add_argument("--auto-draws", type=int, default=300,
                    help="draws of the loads='auto' run (default: %(default)s)")
    args = ap.parse_args()
    t0 = time.perf_counter()
    mc = monte_carlo(args.draws, args.seed, args.sigma)
    dt = time.perf_counter() - t0
    r = summary(mc)
    print(f"4-AA needle, stations {1e3 * STATIONS} mm, σ = {args.sigma} 1/m, "
          f"{args.draws} draws (seed {args.seed}), {dt:.1f} s")
    print(f"  CRLB σ (median): s {1e3 * np.median(mc['crlb_sd'][:, 0]):.2f} mm, "
          f"fx {1e3 * np.median(mc['crlb_sd'][:, 1]):.2f} mN, "
          f"fy {1e3 * np.median(mc['crlb_sd'][:, 2]):.2f} mN")
    for name, ra, co in zip(("s", "fx", "fy"), r["ratio"], r["cover"]):
        print(f"  {name:>2}: RMS error / CRLB σ = {ra:.3f}, 95 % coverage {100 * co:.1f} %")
    print(f"  force vector: RMS |Δf| / sqrt(tr CRLB) = {r['force_ratio']:.3f}, 95 % "
          f"ellipse coverage {100 * r['force_cover']:.1f} %")
    if args.auto:
        n = args.auto_draws
        mca = monte_carlo(n, args.seed, args.sigma, loads="auto")
        chose = np.mean([s == "point:1" for s in mca["spec"]])
        ra = summary(mca)
        print(f"  auto ({n} draws): point:1 chosen in {100 * chose:.1f} %; on those, "
              f"RMS/CRLB s {ra['ratio'][0]:.3f}, coverage s {100 * ra['cover'][0]:.1f} %")


if __name__ == "__main__":
    main()
