"""Tests for fbgfilter.estimators.snapshot (model-based snapshot load estimation).

References: noise-free data from the rod solver (recovery to solver tolerance), an
independent finite-difference Fisher information built from ``fg.solve_static`` (CRLB),
seeded Monte Carlo (covariance, efficiency, coverage, load-count selection) and the
first-order optimality conditions of the MAP problem.
"""

from __future__ import annotations

import numpy as np
import pytest

import fbgfilter as fg
from fbgfilter.estimators.snapshot import (
    Hypothesis,
    crlb,
    estimate_frame,
    estimate_snapshot,
)

ROD = fg.Rod(length=0.2, diameter=1e-3, youngs_modulus=60e9)
STATIONS = np.linspace(0.005, 0.195, 20)
SIGMA = 0.02
SENSOR = fg.Sensor(ROD, STATIONS, noise_std=SIGMA)

CASES = {
    "point:1": [fg.PointLoad(0.1534, (0.8, -0.5, 0.0))],
    "point:2": [fg.PointLoad(0.0831, (0.6, -0.2, 0.0)), fg.PointLoad(0.1717, (-0.1, 0.4, 0.0))],
    "dist:1": [fg.DistributedLoad(0.0412, 0.0893, (8.0, -3.0, 0.0))],
    "dist:2": [fg.DistributedLoad(0.0313, 0.0722, (5.0, -3.0, 0.0)),
               fg.DistributedLoad(0.1188, 0.1679, (-2.0, 6.0, 0.0))],
    "point:1+dist:1": [fg.PointLoad(0.1834, (0.3, -0.2, 0.0)),
                       fg.DistributedLoad(0.0313, 0.0722, (5.0, -3.0, 0.0))],
}


def curvature(loads):
    return fg.solve_static(ROD, loads, STATIONS).curvature[:, :2]


def theta_of(spec, loads):
    return fg.LoadModel.from_spec(spec, ROD.length).theta(loads)


def curvature_model(spec, cov):
    """A curvature-level model whose R holds the per-station 2×2 blocks ``cov`` (M, 2, 2):
    the way to fit curvature with a correlated per-station noise."""
    R = np.zeros((2 * STATIONS.size, 2 * STATIONS.size))
    for j in range(STATIONS.size):
        R[2 * j:2 * j + 2, 2 * j:2 * j + 2] = cov[j]
    return fg.MeasurementModel(ROD, STATIONS, fg.LoadModel.from_spec(spec, ROD.length),
                               noise_cov=R)


# ----------------------------------------------------------------------------- recovery
@pytest.mark.parametrize("spec", list(CASES))
def test_recovers_theta_on_noise_free_data(spec):
    loads = CASES[spec]
    est = estimate_snapshot(SENSOR, fg.solve_static(ROD, loads, STATIONS).curvature, spec,
                            tol=1e-12)
    truth = theta_of(spec, loads)
    assert est.names == fg.LoadModel.from_spec(spec, ROD.length).names
    assert est.diagnostics["converged"]
    # to solver tolerance: far below the statistical precision (std) of every parameter
    assert np.max(np.abs(est.mean - truth) / est.std) < 1e-6
    np.testing.assert_allclose(est.mean, truth, rtol=1e-7, atol=1e-9)
    assert est.diagnostics["chi2"] < 1e-10


def test_estimate_api_and_diagnostics():
    loads = CASES["point:1+dist:1"]
    rng = np.random.default_rng(3)
    y = curvature(loads) + SIGMA * rng.standard_normal((20, 2))
    est = estimate_snapshot(SENSOR, y, "dist:1+point:1")
    assert isinstance(est, fg.Estimate)
    assert est.mean.shape == (7,) and est.cov.shape == (7, 7)
    assert [type(ld) for ld in est.loads] == [fg.PointLoad, fg.DistributedLoad]
    np.testing.assert_allclose(est.cov, est.cov.T)
    assert np.all(np.linalg.eigvalsh(est.cov) > 0)
    mag, mag_sd = est.magnitudes, est.magnitude_std
    assert np.all(np.abs(mag - [np.hypot(0.3, 0.2), np.hypot(5, 3) * 0.0409]) < 4 * mag_sd)
    d = est.diagnostics
    for key in ("cost", "chi2", "nfev", "converged", "n_valid", "missing_stations",
                "residuals", "log_evidence", "bic", "rcond", "base_moment"):
        assert key in d
    assert d["n_valid"] == 40 and d["missing_stations"] == ()
    np.testing.assert_allclose(d["residuals"].reshape(-1) / SIGMA, d["whitened_residuals"],
                               atol=1e-9)
    # the fitted curvature plus the residual is the measurement (to 1e-3 σ: the last
    # Gauss–Newton step may update the residuals linearly)
    fitted = fg.MeasurementModel(ROD, STATIONS, est.load_model).h(est.mean).reshape(20, 2)
    np.testing.assert_allclose(fitted + d["residuals"], y, rtol=0, atol=1e-3 * SIGMA)
    # (M, 3) input with u3 ignored, and the station-major (2M,) model-space frame
    y3 = np.column_stack([y, np.full(20, 123.0)])
    est3 = estimate_snapshot(SENSOR, y3, "point:1+dist:1", initial=est)
    est1 = estimate_frame(SENSOR.model("point:1+dist:1"), y.reshape(-1), initial=est)
    assert np.all(np.abs(est3.mean - est.mean) < 1e-2 * est.std)
    assert np.all(np.abs(est1.mean - est.mean) < 1e-2 * est.std)


def test_scipy_least_squares_agrees_with_own_solver():
    rng = np.random.default_rng(11)
    loads = CASES["point:2"]
    y = curvature(loads) + SIGMA * rng.standard_normal((20, 2))
    a = estimate_snapshot(SENSOR, y, "point:2")
    b = estimate_snapshot(SENSOR, y, "point:2", solver="scipy")
    assert b.diagnostics["solver"] == "scipy"
    assert np.all(np.abs(b.mean - a.mean) < 1e-2 * a.std)
    np.testing.assert_allclose(b.std, a.std, rtol=1e-3)


# ----------------------------------------------------------------------------- CRLB
def fd_fisher(loads, noise_cov, h=1e-6):
    """Independent Fisher information by central differences of fg.solve_static in the
    documented θ: point (s, fx, fy), distributed (c, w, fx, fy) with the resultant
    (fx, fy) spread uniformly over [c − w/2, c + w/2]."""
    def build(th):
        out, i = [], 0
        for ld in loads:
            if isinstance(ld, fg.PointLoad):
                out.append(fg.PointLoad(th[i], (th[i + 1], th[i + 2], 0.0)))
                i += 3
            else:
                c, w = th[i], th[i + 1]
                out.append(fg.DistributedLoad(c - w / 2, c + w / 2,
                                              (th[i + 2] / w, th[i + 3] / w, 0.0)))
                i += 4
        return out

    th0 = []
    for ld in loads:
        if isinstance(ld, fg.PointLoad):
            th0 += [ld.s, ld.force[0], ld.force[1]]
        else:
            w = ld.end - ld.start
            th0 += [(ld.start + ld.end) / 2, w, *(w * np.asarray(ld.force_per_length[:2]))]
    th0 = np.array(th0)
    J = np.empty((2 * STATIONS.size, th0.size))
    opts = fg.SolverOptions(steps=64, tol=1e-13)
    for k in range(th0.size):
        step = h * max(abs(th0[k]), 0.01)
        tp, tm = th0.copy(), th0.copy()
        tp[k] += step
        tm[k] -= step
        up = fg.solve_static(ROD, build(tp), STATIONS, options=opts).curvature[:, :2]
        um = fg.solve_static(ROD, build(tm), STATIONS, options=opts).curvature[:, :2]
        J[:, k] = (up - um).reshape(-1) / (2 * step)
    Rinv = np.zeros((J.shape[0],) * 2)
    for j in range(STATIONS.size):
        Rinv[2 * j:2 * j + 2, 2 * j:2 * j + 2] = np.linalg.inv(noise_cov[j])
    return J.T @ Rinv @ J


@pytest.mark.parametrize("spec", ["point:2", "point:1+dist:1"])
def test_crlb_matches_finite_difference_fisher_information(spec):
    loads = CASES[spec]
    rng = np.random.default_rng(5)
    # a correlated per-station curvature noise: wavelength noise differing per core,
    # propagated through the fiber's inverse
    fiber = fg.MulticoreFiber(STATIONS)
    noise_pm = rng.uniform(0.5, 3.0, (20, fiber.n_cores))
    noise_cov = fiber.curvature_noise_covariance(noise_pm)
    assert np.min(np.abs(noise_cov[:, 0, 1]) / noise_cov[:, 0, 0]) > 1e-3
    F = fd_fisher(loads, noise_cov)
    opts = fg.SolverOptions(steps=64, tol=1e-13)
    C = crlb(fg.Sensor(ROD, fiber=fiber, noise_pm=noise_pm, options=opts), loads)
    ref = np.linalg.inv(F)
    np.testing.assert_allclose(np.sqrt(np.diag(C)), np.sqrt(np.diag(ref)), rtol=2e-4)
    scale = np.sqrt(np.outer(np.diag(ref), np.diag(ref)))
    np.testing.assert_allclose(C / scale, ref / scale, rtol=0, atol=2e-4)
    # theta + load_model form, and a scalar noise
    lm = fg.LoadModel.from_spec(spec, ROD.length)
    C2 = crlb(SENSOR, theta=lm.theta(loads), load_model=lm)
    F2 = fd_fisher(loads, np.broadcast_to(SIGMA ** 2 * np.eye(2), (20, 2, 2)))
    np.testing.assert_allclose(np.sqrt(np.diag(C2)), np.sqrt(np.diag(np.linalg.inv(F2))),
                               rtol=2e-4)


def test_crlb_with_fiber_uses_the_propagated_curvature_covariance():
    fiber = fg.MulticoreFiber(STATIONS)
    loads = CASES["point:1"]
    C = crlb(fg.Sensor(ROD, fiber=fiber, noise_pm=2.0), loads)
    cov = fiber.curvature_noise_covariance(2.0)
    Rinv = np.zeros((40, 40))
    for j in range(20):
        Rinv[2 * j:2 * j + 2, 2 * j:2 * j + 2] = np.linalg.inv(cov[j])
    _, H = fg.MeasurementModel(ROD, STATIONS, fg.LoadModel(ROD.length, 1, 0)).h_and_jacobian(
        theta_of("point:1", loads))
    np.testing.assert_allclose(C, np.linalg.inv(H.T @ Rinv @ H), rtol=1e-9)
    with pytest.raises(ValueError, match="either loads"):
        crlb(SENSOR)


def test_crlb_refuses_a_sensor_with_unknown_noise_and_the_old_form():
    loads = CASES["point:1"]
    with pytest.raises(ValueError, match="noise"):
        crlb(fg.Sensor(ROD, STATIONS), loads)
    with pytest.raises(ValueError, match="noise"):
        crlb(fg.Sensor(ROD, fiber=fg.MulticoreFiber(STATIONS)), loads)
    with pytest.raises(TypeError, match="Sensor"):
        crlb(ROD, STATIONS, loads)


def test_crlb_is_large_for_unresolvable_loads():
    # two loads inside one grating interval: the sensor sees their total force and
    # moment only (in the small-deflection limit: a 2-D null space)
    loads = [fg.PointLoad(0.097, (0.03, 0.01, 0.0)), fg.PointLoad(0.103, (0.02, -0.02, 0.0))]
    sd = np.sqrt(np.diag(crlb(SENSOR, loads)))
    sd_far = np.sqrt(np.diag(crlb(SENSOR, [loads[0], fg.PointLoad(0.153, (0.02, -0.02, 0))])))
    assert np.all(sd[[1, 2, 4, 5]] > 100 * sd_far[[1, 2, 4, 5]])


# ----------------------------------------------------------------------------- Monte Carlo
def monte_carlo(spec, loads, n, seed):
    rng = np.random.default_rng(seed)
    u = curvature(loads)
    truth = theta_of(spec, loads)
    first = estimate_snapshot(SENSOR, u, spec)
    est, covs = [], []
    for _ in range(n):
        y = u + SIGMA * rng.standard_normal(u.shape)
        e = estimate_snapshot(SENSOR, y, spec, initial=first)
        est.append(e.mean)
        covs.append(e.cov)
    return truth, np.array(est), np.array(covs)


@pytest.fixture(scope="module")
def mc_point1():
    return monte_carlo("point:1", [fg.PointLoad(0.1334, (0.5, 0.3, 0.0))], 1000, seed=2024)


def test_covariance_matches_monte_carlo_spread(mc_point1):
    truth, est, covs = mc_point1
    sd_mc = est.std(axis=0, ddof=1)
    sd_pred = np.sqrt(np.mean(np.diagonal(covs, axis1=1, axis2=2), axis=0))
    # sd of a sample sd ~ 1/sqrt(2N) = 2.2 %: 10 % is > 4 sigma
    np.testing.assert_allclose(sd_mc, sd_pred, rtol=0.10)
    corr_mc = np.corrcoef(est.T)
    mean_cov = covs.mean(axis=0)
    corr_pred = mean_cov / np.sqrt(np.outer(np.diag(mean_cov), np.diag(mean_cov)))
    np.testing.assert_allclose(corr_mc, corr_pred, atol=0.08)


def test_efficiency_and_coverage(mc_point1):
    truth, est, covs = mc_point1
    bound = np.sqrt(np.diag(crlb(SENSOR, [fg.PointLoad(0.1334, (0.5, 0.3, 0.0))])))
    rmse = np.sqrt(np.mean((est - truth) ** 2, axis=0))
    assert np.all(rmse <= 1.1 * bound)
    z = (est - truth) / np.sqrt(np.diagonal(covs, axis1=1, axis2=2))
    coverage = np.mean(np.abs(z) <= 1.959964)          # 3000 intervals: sd 0.4 %
    assert 0.93 <= coverage <= 0.97
    # normalised estimation error squared ~ chi2(3): mean 3 within 4 sigma
    nees = np.array([(e - truth) @ np.linalg.solve(c, e - truth) for e, c in zip(est, covs)])
    assert abs(nees.mean() - 3.0) < 4 * np.sqrt(6.0 / len(nees))


def test_covariance_matches_monte_carlo_two_distributed_loads():
    spec = "dist:2"
    truth, est, covs = monte_carlo(spec, CASES[spec], 400, seed=99)
    sd_mc = est.std(axis=0, ddof=1)
    sd_pred = np.sqrt(np.mean(np.diagonal(covs, axis1=1, axis2=2), axis=0))
    np.testing.assert_allclose(sd_mc, sd_pred, rtol=0.15)     # N=400: sd of sd 3.5 %
    assert np.all(np.abs(est.mean(axis=0) - truth) < 4 * sd_mc / np.sqrt(len(est)) + 0.1 * sd_mc)


# ----------------------------------------------------------------------------- prior (MAP)
def test_map_with_gaussian_prior_satisfies_optimality():
    rng = np.random.default_rng(8)
    loads = CASES["point:1"]
    y = curvature(loads) + SIGMA * rng.standard_normal((20, 2))
    mu = np.array([0.15, 0.79, -0.49])
    P = np.diag([1e-4, 1e-4, 4e-4]) ** 2
    est = estimate_snapshot(SENSOR, y, "point:1", prior=(mu, P), tol=1e-14)
    mm = fg.MeasurementModel(ROD, STATIONS, fg.LoadModel(ROD.length, 1, 0))
    h, H = mm.h_and_jacobian(est.mean)
    grad = H.T @ (h - y.reshape(-1)) / SIGMA ** 2 + np.linalg.solve(P, est.mean - mu)
    info = H.T @ H / SIGMA ** 2 + np.linalg.inv(P)
    # stationary: the remaining Newton step is far below the standard deviations
    assert np.max(np.abs(np.linalg.solve(info, grad)) / est.std) < 1e-5
    np.testing.assert_allclose(est.cov, np.linalg.inv(info), rtol=1e-6)
    ml = estimate_snapshot(SENSOR, y, "point:1")
    assert np.all(est.std < ml.std)
    with pytest.raises(ValueError, match="prior"):
        estimate_snapshot(SENSOR, y, "point:1", prior=(mu, -P))
    with pytest.raises(ValueError, match="prior"):
        estimate_snapshot(SENSOR, y, "auto", prior=(mu, P))


# ----------------------------------------------------------------------------- load count
def random_force(rng, lo=0.1, hi=1.0):
    a = rng.uniform(0, 2 * np.pi)
    return rng.uniform(lo, hi) * np.array([np.cos(a), np.sin(a), 0.0])


def random_dist(rng, lo, hi):
    w = rng.uniform(0.02, min(0.05, hi - lo))
    a = rng.uniform(lo, hi - w)
    ang = rng.uniform(0, 2 * np.pi)
    q = rng.uniform(2.0, 10.0) * np.array([np.cos(ang), np.sin(ang), 0.0])
    return fg.DistributedLoad(a, a + w, q)


def test_load_count_selection_on_seeded_data():
    rng = np.random.default_rng(31)
    frames = []
    for _ in range(2):
        frames.append([])
        frames.append([fg.PointLoad(rng.uniform(0.04, 0.2), random_force(rng))])
        frames.append([random_dist(rng, 0.02, 0.2)])
        s1 = rng.uniform(0.04, 0.12)
        frames.append([fg.PointLoad(s1, random_force(rng)),
                       fg.PointLoad(rng.uniform(s1 + 0.03, 0.2), random_force(rng))])
        frames.append([random_dist(rng, 0.02, 0.09), random_dist(rng, 0.11, 0.2)])
    correct = 0
    for loads in frames:
        u = curvature(loads) if loads else np.zeros((20, 2))
        y = u + SIGMA * rng.standard_normal(u.shape)
        est = estimate_snapshot(SENSOR, y, "auto")
        hyps = est.diagnostics["hypotheses"]
        assert all(isinstance(h, Hypothesis) for h in hyps)
        assert [h.spec for h in hyps][:6] == ["none", "point:1", "dist:1", "point:2",
                                              "point:1+dist:1", "dist:2"]
        # axial="auto": axial variants fitted where the score test asked for them
        assert all("pointz" in h.spec for h in hyps[6:])
        probs = np.array([h.probability for h in hyps])
        assert abs(probs.sum() - 1.0) < 1e-12
        assert est.load_model.spec == hyps[int(np.argmax(probs))].spec
        assert est.diagnostics["probabilities"][est.load_model.spec] == probs.max()
        correct += est.load_model.n_loads == len(loads)
    assert correct == len(frames)


def test_auto_with_bic_and_explicit_hypotheses():
    rng = np.random.default_rng(4)
    loads = CASES["point:2"]
    y = curvature(loads) + SIGMA * rng.standard_normal((20, 2))
    est = estimate_snapshot(SENSOR, y, "auto", criterion="bic",
                            hypotheses=["point:1", "point:2", "point:3"])
    assert est.load_model.spec == "point:2"
    specs = [h.spec for h in est.diagnostics["hypotheses"]]
    assert specs[:3] == ["point:1", "point:2", "point:3"]
    # axial="auto": the axial variants the score test asked for follow, compared alike
    assert all("pointz" in s for s in specs[3:])
    bic = np.array([h.bic for h in est.diagnostics["hypotheses"]])
    p = np.exp(-0.5 * (bic - bic.min()))
    np.testing.assert_allclose([h.probability for h in est.diagnostics["hypotheses"]],
                               p / p.sum(), rtol=1e-9, atol=1e-300)


# ----------------------------------------------------------------------------- warm start
def test_warm_start_tracking_matches_cold_start():
    rng = np.random.default_rng(12)
    prev = None
    for k in range(6):
        loads = [fg.PointLoad(0.12 + 0.002 * k, (0.4 + 0.01 * k, -0.2, 0.0))]
        y = curvature(loads) + SIGMA * rng.standard_normal((20, 2))
        cold = estimate_snapshot(SENSOR, y, "point:1")
        if prev is not None:
            warm = estimate_snapshot(SENSOR, y, "point:1", initial=prev)
            assert warm.diagnostics["start"] == "warm" and not warm.diagnostics["refit"]
            assert warm.diagnostics["nfev"] <= 5
            assert np.all(np.abs(warm.mean - cold.mean) < 1e-2 * cold.std)
            cold = warm
        prev = cold
    # a θ vector works as well as an Estimate
    warm = estimate_snapshot(SENSOR, y, "point:1", initial=prev.mean)
    assert np.all(np.abs(warm.mean - prev.mean) < 1e-2 * prev.std)


def test_auto_warm_start_follows_a_change_in_the_number_of_loads():
    rng = np.random.default_rng(13)
    one = [fg.PointLoad(0.15, (0.4, -0.2, 0.0))]
    two = one + [fg.PointLoad(0.08, (-0.3, 0.3, 0.0))]
    e1 = estimate_snapshot(SENSOR, curvature(one) + SIGMA * rng.standard_normal((20, 2)),
                           "auto")
    assert e1.load_model.spec == "point:1"
    e2 = estimate_snapshot(SENSOR, curvature(two) + SIGMA * rng.standard_normal((20, 2)),
                           "auto", initial=e1)
    assert e2.load_model.spec == "point:2"
    np.testing.assert_allclose(e2.locations, [0.08, 0.15], atol=1e-3)
    # and back: the load at 0.08 goes, then the other
    e3 = estimate_snapshot(SENSOR, curvature(one) + SIGMA * rng.standard_normal((20, 2)),
                           "auto", initial=e2)
    assert e3.load_model.spec == "point:1"
    np.testing.assert_allclose(e3.locations, [0.15], atol=1e-3)
    e4 = estimate_snapshot(SENSOR, SIGMA * rng.standard_normal((20, 2)), "auto",
                           initial=e3)
    assert e4.load_model.spec == "none"


def test_warm_start_far_from_the_solution_falls_back_to_cold_starts():
    rng = np.random.default_rng(14)
    loads = [fg.PointLoad(0.17, (0.6, 0.3, 0.0))]
    y = curvature(loads) + SIGMA * rng.standard_normal((20, 2))
    est = estimate_snapshot(SENSOR, y, "point:1",
                            initial=np.array([0.03, -0.5, -0.5]))
    np.testing.assert_allclose(est.mean, theta_of("point:1", loads), atol=5 * est.std.max())
    assert est.diagnostics["p_value"] > 1e-3


# ----------------------------------------------------------------------------- bad input
def test_missing_stations_are_dropped_and_reported():
    rng = np.random.default_rng(15)
    loads = CASES["point:2"]
    y = curvature(loads) + SIGMA * rng.standard_normal((20, 2))
    y[[3, 11]] = np.nan
    y[16, 0] = np.nan
    est = estimate_snapshot(SENSOR, y, "point:2")
    d = est.diagnostics
    assert d["missing_stations"] == (3, 11, 16) and d["n_valid"] == 35
    assert np.all(np.isnan(d["residuals"][[3, 11]])) and np.isnan(d["residuals"][16, 0])
    assert np.isfinite(d["residuals"][16, 1])
    # identical to removing the stations (and the one row) by hand
    keep = np.setdiff1d(np.arange(20), [3, 11])
    ref = estimate_snapshot(fg.Sensor(ROD, STATIONS[keep], noise_std=SIGMA), y[keep],
                            "point:2", initial=est)
    assert np.all(np.abs(ref.mean - est.mean) < 1e-2 * est.std)
    np.testing.assert_allclose(ref.cov, est.cov, rtol=1e-3)


def test_bad_input_raises_clear_errors():
    y = curvature(CASES["point:1"])
    with pytest.raises(ValueError, match="every station is missing"):
        estimate_snapshot(SENSOR, np.full((20, 2), np.nan), "point:1")
    few = np.full((20, 2), np.nan)
    few[4] = y[4]
    with pytest.raises(ValueError, match="parameters but only 2 valid"):
        estimate_snapshot(SENSOR, few, "point:1")
    with pytest.raises(ValueError, match="measurements must be curvature"):
        estimate_snapshot(SENSOR, y[:10], "point:1")
    with pytest.raises(ValueError, match="noise_std"):
        estimate_snapshot(fg.Sensor(ROD, STATIONS, noise_std=0.0), y, "point:1")
    with pytest.raises(ValueError, match="positive definite"):
        estimate_frame(curvature_model("point:1", np.ones((20, 2, 2))), y.reshape(-1))
    with pytest.raises(ValueError, match="unknown load kind"):
        estimate_snapshot(SENSOR, y, "moment:1")
    with pytest.raises(ValueError, match="initial must have shape"):
        estimate_snapshot(SENSOR, y, "point:1", initial=np.zeros(4), axial=False)
    with pytest.raises(ValueError, match="initial must have shape"):
        estimate_snapshot(SENSOR, y, "point:1", initial=np.zeros(5))
    with pytest.raises(ValueError, match="inf"):
        estimate_snapshot(SENSOR, np.where(y > 0, np.inf, y), "point:1")
    with pytest.raises(ValueError, match="criterion"):
        estimate_snapshot(SENSOR, y, "auto", criterion="aic")
    # "auto" with few measurements skips the hypotheses it cannot fit
    est = estimate_snapshot(SENSOR, few, "auto")
    assert est.load_model.spec == "none"
    assert "point:1" in est.diagnostics["skipped_hypotheses"]


def test_unresolvable_loads_get_a_large_covariance_not_a_confident_wrong_answer():
    # two point loads inside one 10 mm grating interval
    rng = np.random.default_rng(1)
    loads = [fg.PointLoad(0.097, (0.3, 0.1, 0.0)), fg.PointLoad(0.103, (0.2, -0.2, 0.0))]
    y = curvature(loads) + SIGMA * rng.standard_normal((20, 2))
    truth = theta_of("point:2", loads)
    est = estimate_snapshot(SENSOR, y, "point:2")
    z = (est.mean - truth) / est.std
    assert np.all(np.abs(z) < 3.0)
    single = estimate_snapshot(SENSOR, curvature(loads[:1]) + SIGMA * rng.standard_normal(
        (20, 2)), "point:1")
    # individual forces: uncertain at the level of the forces themselves
    assert np.all(est.std[[1, 2, 4, 5]] > 0.1) and np.all(single.std[1:] < 0.005)
    # flagged: either several optima were found or the information is (near) singular
    assert est.diagnostics["ambiguous"] or est.diagnostics["rcond"] < 1e-6
    # while their sum is still well determined
    total = est.mean[[1, 2]] + est.mean[[4, 5]]
    np.testing.assert_allclose(total, [0.5, -0.1], atol=0.02)


# ----------------------------------------------------------------------------- noise models
def test_full_covariance_path_equals_noise_std_when_diagonal():
    rng = np.random.default_rng(16)
    y = curvature(CASES["point:1"]) + SIGMA * rng.standard_normal((20, 2))
    a = estimate_snapshot(SENSOR, y, "point:1")
    # a negligible correlation takes the per-station 2×2 whitening instead of the
    # element-wise one of an independent noise
    cov = np.broadcast_to(SIGMA ** 2 * np.array([[1.0, 1e-12], [1e-12, 1.0]]), (20, 2, 2))
    b = estimate_frame(curvature_model("point:1", cov), y.reshape(-1))
    assert np.all(np.abs(b.mean - a.mean) < 1e-2 * a.std)
    np.testing.assert_allclose(b.cov, a.cov, rtol=1e-3)
    np.testing.assert_allclose(b.diagnostics["log_evidence"], a.diagnostics["log_evidence"],
                               rtol=1e-9)
    # and a model with a diagonal R is the sensor's own fit
    c = estimate_frame(SENSOR.model("point:1"), y.reshape(-1))
    np.testing.assert_array_equal(c.mean, a.mean)
    np.testing.assert_array_equal(c.cov, a.cov)


def test_sensor_and_model_forms_share_their_defaults():
    import inspect
    from fbgfilter.estimators import snapshot
    pub = inspect.signature(snapshot.estimate_snapshot).parameters
    imp = inspect.signature(snapshot._fit_frame).parameters
    for name, par in pub.items():
        if name not in ("sensor", "z"):
            assert imp[name].default == par.default, name
    assert set(imp) - set(pub) == {"rod", "stations", "options", "curvature", "cov"}


def test_old_call_forms_raise_a_type_error_showing_the_sensor_form():
    y = curvature(CASES["point:1"])
    with pytest.raises(TypeError, match=r"fg\.estimate_snapshot\(sensor, curvature"):
        estimate_snapshot(ROD, STATIONS, y, SIGMA, "point:1")
    with pytest.raises(TypeError, match=r"fg\.crlb\(sensor"):
        crlb(ROD, STATIONS, CASES["point:1"], noise_std=SIGMA)
    with pytest.raises(ValueError, match="noise"):
        estimate_snapshot(fg.Sensor(ROD, STATIONS), y, "point:1")
    assert not hasattr(fg, "estimate_snapshot_wavelengths")


def test_wavelength_level_estimate():
    fiber = fg.MulticoreFiber(STATIONS)
    sensor = fg.Sensor(ROD, fiber=fiber, noise_pm=1.0)
    loads = CASES["point:1+dist:1"]
    u = curvature(loads)
    # a uniform temperature change is a common mode: rejected by the fiber inversion
    wl = fiber.wavelengths(u, temperature_change=3.0)
    est = estimate_snapshot(sensor, wl, "point:1+dist:1", tol=1e-12)
    truth = theta_of("point:1+dist:1", loads)
    assert np.max(np.abs(est.mean - truth) / est.std) < 1e-4
    # the covariance is the curvature-level one with the propagated noise
    ref = estimate_frame(curvature_model("point:1+dist:1", fiber.curvature_noise_covariance(1.0)),
                         u.reshape(-1), tol=1e-12)
    np.testing.assert_allclose(est.cov, ref.cov, rtol=1e-6)
    np.testing.assert_allclose(est.diagnostics["common_mode"], 6.45e-6 * 3.0, rtol=1e-6)
    np.testing.assert_allclose(est.diagnostics["curvature"], u, rtol=1e-6, atol=1e-9)
    # two missing cores at a station make it invalid; it is left out
    wl = np.array(wl)
    wl[7, 1:3] = np.nan
    est = estimate_snapshot(sensor, wl, "point:1+dist:1")
    assert est.diagnostics["missing_stations"] == (7,)
    with pytest.raises(ValueError, match="noise_pm"):
        estimate_snapshot(sensor.with_noise(None), wl, "point:1+dist:1")


def test_wavelength_sensor_equals_the_old_wavelength_path():
    """estimate_snapshot(fiber sensor, wavelengths) is the curvature fit of the
    fiber's conversion with its propagated per-station covariance (what
    estimate_snapshot_wavelengths did), for a fixed hypothesis and for "auto"; the
    model form (estimate_frame on the sensor's wavelength model) is the same fit."""
    rng = np.random.default_rng(21)
    fiber = fg.MulticoreFiber(STATIONS)
    noise_pm = 1.5
    sensor = fg.Sensor(ROD, fiber=fiber, noise_pm=noise_pm)
    wl = fiber.wavelengths(curvature(CASES["point:2"]), temperature_change=-2.0)
    wl = wl + 1e-3 * noise_pm * rng.standard_normal(wl.shape)
    meas = fiber.curvature_from_wavelengths(wl, noise_pm=noise_pm)
    model = curvature_model("point:2", meas.covariance)
    for loads in ("point:2", "auto"):
        est = estimate_snapshot(sensor, wl, loads)
        old = estimate_frame(model, meas.curvature.reshape(-1), loads)
        np.testing.assert_array_equal(est.mean, old.mean)
        np.testing.assert_array_equal(est.cov, old.cov)
        assert est.load_model.spec == old.load_model.spec == "point:2"
        np.testing.assert_array_equal(est.diagnostics["common_mode"], meas.common_mode)
        np.testing.assert_array_equal(est.diagnostics["curvature"], meas.curvature)
        frame = estimate_frame(sensor.model("point:2"), sensor.model_measurements(wl), loads)
        np.testing.assert_allclose(frame.mean, est.mean, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(frame.cov, est.cov, rtol=1e-9)


def test_calibration_sensor_gives_the_fiber_sensor_estimate():
    """A sensor calibrated on simulated jig frames (known curvature, varying common mode)
    estimates the same loads as the fiber sensor it was calibrated on, within σ."""
    rng = np.random.default_rng(22)
    fiber = fg.MulticoreFiber(STATIONS)
    n_jig = 300
    u_jig = rng.uniform(-10, 10, size=(n_jig, 20, 2))
    d_t = rng.uniform(-20, 20, size=(n_jig, 20))
    wl_jig = fiber.wavelengths(u_jig, 0.0, d_t) + rng.normal(0, 0.05e-3, (n_jig, 20, 4))
    cal = fg.calibrate(wl_jig, u_jig, reference=fiber.bragg_wavelength)
    by_fiber = fg.Sensor(ROD, fiber=fiber, noise_pm=1.0)
    by_cal = fg.Sensor(ROD, STATIONS, calibration=cal, noise_pm=1.0)
    loads = CASES["point:1+dist:1"]
    wl = fiber.wavelengths(curvature(loads), temperature_change=4.0)
    wl = wl + 1e-3 * rng.standard_normal(wl.shape)
    a = estimate_snapshot(by_fiber, wl, "point:1+dist:1")
    b = estimate_snapshot(by_cal, wl, "point:1+dist:1")
    assert np.all(np.abs(b.mean - a.mean) < a.std)
    np.testing.assert_allclose(b.std, a.std, rtol=0.05)
    assert np.all(np.isnan(b.diagnostics["common_mode"]))
    np.testing.assert_allclose(b.diagnostics["curvature"], a.diagnostics["curvature"],
                               atol=3 * SIGMA)
    # and by "auto" the same hypothesis
    assert estimate_snapshot(by_cal, wl, "auto").load_model.spec == "point:1+dist:1"


# ----------------------------------------------------------------------------- robust
def test_robust_snapshot_is_not_pulled_by_outlier_components():
    """Two components at 50 σ: the Gaussian fit is pulled several σ off, the Huber fit
    (c = 1.345) stays within 2 reported σ of the truth in every component (3 components
    of one seeded frame) and reports the outliers as down-weighted; on the clean frame
    robust and Gaussian agree within 0.5 σ and their σ within 10 %."""
    loads = [fg.PointLoad(0.12, (0.05, 0.03, 0.0))]
    theta = theta_of("point:1", loads)
    rng = np.random.default_rng(4)
    clean = curvature(loads) + SIGMA * rng.standard_normal((STATIONS.size, 2))
    bad = clean.copy()
    bad[5, 0] += 50 * SIGMA
    bad[13, 1] -= 50 * SIGMA

    gauss = estimate_snapshot(SENSOR, bad, "point:1")
    robust = estimate_snapshot(SENSOR, bad, "point:1", robust=1.345)
    z_gauss = (gauss.mean - theta) / np.sqrt(np.diag(gauss.cov))
    z_robust = (robust.mean - theta) / np.sqrt(np.diag(robust.cov))
    assert np.max(np.abs(z_gauss)) > 5          # measurably pulled without robust
    assert np.all(np.abs(z_robust) < 2)
    w = robust.diagnostics["robust_weight"]
    assert w.shape == (STATIONS.size, 2)
    assert w[5, 0] < 0.05 and w[13, 1] < 0.05  # c / 50 σ ≈ 0.027
    assert robust.diagnostics["downweighted"] >= 2
    assert robust.diagnostics["rejected_components"] == 2   # beyond 6 σ: dropped

    g0 = estimate_snapshot(SENSOR, clean, "point:1")
    r0 = estimate_snapshot(SENSOR, clean, "point:1", robust=1.345)
    sd = np.sqrt(np.diag(g0.cov))
    assert np.all(np.abs(r0.mean - g0.mean) < 0.5 * sd)
    np.testing.assert_allclose(np.sqrt(np.diag(r0.cov)), sd, rtol=0.1)


def test_robust_snapshot_threshold_is_checked():
    z = curvature(CASES["point:1"])
    for bad in (0.0, -1.0, np.nan, True):
        with pytest.raises(ValueError, match="robust must be a positive Huber threshold"):
            estimate_snapshot(SENSOR, z, "point:1", robust=bad)
