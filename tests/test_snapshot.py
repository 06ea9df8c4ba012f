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
    estimate_snapshot,
    estimate_snapshot_wavelengths,
)

ROD = fg.Rod(length=0.2, diameter=1e-3, youngs_modulus=60e9)
STATIONS = np.linspace(0.005, 0.195, 20)
SIGMA = 0.02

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


# ----------------------------------------------------------------------------- recovery
@pytest.mark.parametrize("spec", list(CASES))
def test_recovers_theta_on_noise_free_data(spec):
    loads = CASES[spec]
    est = estimate_snapshot(ROD, STATIONS, fg.solve_static(ROD, loads, STATIONS).curvature,
                            SIGMA, spec, tol=1e-12)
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
    est = estimate_snapshot(ROD, STATIONS, y, SIGMA, "dist:1+point:1")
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
    # (M, 3) input with u3 ignored, and station-major (2M,) input
    y3 = np.column_stack([y, np.full(20, 123.0)])
    est3 = estimate_snapshot(ROD, STATIONS, y3, SIGMA, "point:1+dist:1", initial=est)
    est1 = estimate_snapshot(ROD, STATIONS, y.reshape(-1), SIGMA, "point:1+dist:1",
                             initial=est)
    assert np.all(np.abs(est3.mean - est.mean) < 1e-2 * est.std)
    assert np.all(np.abs(est1.mean - est.mean) < 1e-2 * est.std)


def test_scipy_least_squares_agrees_with_own_solver():
    rng = np.random.default_rng(11)
    loads = CASES["point:2"]
    y = curvature(loads) + SIGMA * rng.standard_normal((20, 2))
    a = estimate_snapshot(ROD, STATIONS, y, SIGMA, "point:2")
    b = estimate_snapshot(ROD, STATIONS, y, SIGMA, "point:2", solver="scipy")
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
    A = rng.normal(size=(20, 2, 2)) * 0.01
    noise_cov = np.einsum("mij,mkj->mik", A, A) + SIGMA ** 2 * np.eye(2)
    F = fd_fisher(loads, noise_cov)
    opts = fg.SolverOptions(steps=64, tol=1e-13)
    C = crlb(ROD, STATIONS, loads, noise_cov=noise_cov, options=opts)
    ref = np.linalg.inv(F)
    np.testing.assert_allclose(np.sqrt(np.diag(C)), np.sqrt(np.diag(ref)), rtol=2e-4)
    scale = np.sqrt(np.outer(np.diag(ref), np.diag(ref)))
    np.testing.assert_allclose(C / scale, ref / scale, rtol=0, atol=2e-4)
    # theta + load_model form, and a scalar noise
    lm = fg.LoadModel.from_spec(spec, ROD.length)
    C2 = crlb(ROD, STATIONS, theta=lm.theta(loads), load_model=lm, noise_std=SIGMA)
    F2 = fd_fisher(loads, np.broadcast_to(SIGMA ** 2 * np.eye(2), (20, 2, 2)))
    np.testing.assert_allclose(np.sqrt(np.diag(C2)), np.sqrt(np.diag(np.linalg.inv(F2))),
                               rtol=2e-4)


def test_crlb_with_fiber_uses_the_propagated_curvature_covariance():
    fiber = fg.MulticoreFiber(STATIONS)
    loads = CASES["point:1"]
    C = crlb(ROD, loads=loads, fiber=fiber, noise_pm=2.0)
    C2 = crlb(ROD, STATIONS, loads, noise_cov=fiber.curvature_noise_covariance(2.0))
    np.testing.assert_allclose(C, C2)
    with pytest.raises(ValueError, match="either loads"):
        crlb(ROD, STATIONS)


def test_crlb_is_large_for_unresolvable_loads():
    # two loads inside one grating interval: the sensor sees their total force and
    # moment only (in the small-deflection limit: a 2-D null space)
    loads = [fg.PointLoad(0.097, (0.03, 0.01, 0.0)), fg.PointLoad(0.103, (0.02, -0.02, 0.0))]
    sd = np.sqrt(np.diag(crlb(ROD, STATIONS, loads, noise_std=SIGMA)))
    sd_far = np.sqrt(np.diag(crlb(ROD, STATIONS, [loads[0], fg.PointLoad(0.153, (0.02, -0.02, 0))],
                                  noise_std=SIGMA)))
    assert np.all(sd[[1, 2, 4, 5]] > 100 * sd_far[[1, 2, 4, 5]])


# ----------------------------------------------------------------------------- Monte Carlo
def monte_carlo(spec, loads, n, seed):
    rng = np.random.default_rng(seed)
    u = curvature(loads)
    truth = theta_of(spec, loads)
    first = estimate_snapshot(ROD, STATIONS, u, SIGMA, spec)
    est, covs = [], []
    for _ in range(n):
        y = u + SIGMA * rng.standard_normal(u.shape)
        e = estimate_snapshot(ROD, STATIONS, y, SIGMA, spec, initial=first)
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
    bound = np.sqrt(np.diag(crlb(ROD, STATIONS, [fg.PointLoad(0.1334, (0.5, 0.3, 0.0))],
                                 noise_std=SIGMA)))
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
    est = estimate_snapshot(ROD, STATIONS, y, SIGMA, "point:1", prior=(mu, P), tol=1e-14)
    mm = fg.MeasurementModel(ROD, STATIONS, fg.LoadModel(ROD.length, 1, 0))
    h, H = mm.h_and_jacobian(est.mean)
    grad = H.T @ (h - y.reshape(-1)) / SIGMA ** 2 + np.linalg.solve(P, est.mean - mu)
    info = H.T @ H / SIGMA ** 2 + np.linalg.inv(P)
    # stationary: the remaining Newton step is far below the standard deviations
    assert np.max(np.abs(np.linalg.solve(info, grad)) / est.std) < 1e-5
    np.testing.assert_allclose(est.cov, np.linalg.inv(info), rtol=1e-6)
    ml = estimate_snapshot(ROD, STATIONS, y, SIGMA, "point:1")
    assert np.all(est.std < ml.std)
    with pytest.raises(ValueError, match="prior"):
        estimate_snapshot(ROD, STATIONS, y, SIGMA, "point:1", prior=(mu, -P))
    with pytest.raises(ValueError, match="prior"):
        estimate_snapshot(ROD, STATIONS, y, SIGMA, "auto", prior=(mu, P))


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
        est = estimate_snapshot(ROD, STATIONS, y, SIGMA, "auto")
        hyps = est.diagnostics["hypotheses"]
        assert all(isinstance(h, Hypothesis) for h in hyps)
        assert [h.spec for h in hyps] == ["none", "point:1", "dist:1", "point:2",
                                          "point:1+dist:1", "dist:2"]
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
    est = estimate_snapshot(ROD, STATIONS, y, SIGMA, "auto", criterion="bic",
                            hypotheses=["point:1", "point:2", "point:3"])
    assert est.load_model.spec == "point:2"
    assert [h.spec for h in est.diagnostics["hypotheses"]] == ["point:1", "point:2", "point:3"]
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
        cold = estimate_snapshot(ROD, STATIONS, y, SIGMA, "point:1")
        if prev is not None:
            warm = estimate_snapshot(ROD, STATIONS, y, SIGMA, "point:1", initial=prev)
            assert warm.diagnostics["start"] == "warm" and not warm.diagnostics["refit"]
            assert warm.diagnostics["nfev"] <= 5
            assert np.all(np.abs(warm.mean - cold.mean) < 1e-2 * cold.std)
            cold = warm
        prev = cold
    # a θ vector works as well as an Estimate
    warm = estimate_snapshot(ROD, STATIONS, y, SIGMA, "point:1", initial=prev.mean)
    assert np.all(np.abs(warm.mean - prev.mean) < 1e-2 * prev.std)


def test_auto_warm_start_follows_a_change_in_the_number_of_loads():
    rng = np.random.default_rng(13)
    one = [fg.PointLoad(0.15, (0.4, -0.2, 0.0))]
    two = one + [fg.PointLoad(0.08, (-0.3, 0.3, 0.0))]
    e1 = estimate_snapshot(ROD, STATIONS, curvature(one) + SIGMA * rng.standard_normal((20, 2)),
                           SIGMA, "auto")
    assert e1.load_model.spec == "point:1"
    e2 = estimate_snapshot(ROD, STATIONS, curvature(two) + SIGMA * rng.standard_normal((20, 2)),
                           SIGMA, "auto", initial=e1)
    assert e2.load_model.spec == "point:2"
    np.testing.assert_allclose(e2.locations, [0.08, 0.15], atol=1e-3)
    # and back: the load at 0.08 goes, then the other
    e3 = estimate_snapshot(ROD, STATIONS, curvature(one) + SIGMA * rng.standard_normal((20, 2)),
                           SIGMA, "auto", initial=e2)
    assert e3.load_model.spec == "point:1"
    np.testing.assert_allclose(e3.locations, [0.15], atol=1e-3)
    e4 = estimate_snapshot(ROD, STATIONS, SIGMA * rng.standard_normal((20, 2)), SIGMA, "auto",
                           initial=e3)
    assert e4.load_model.spec == "none"


def test_warm_start_far_from_the_solution_falls_back_to_cold_starts():
    rng = np.random.default_rng(14)
    loads = [fg.PointLoad(0.17, (0.6, 0.3, 0.0))]
    y = curvature(loads) + SIGMA * rng.standard_normal((20, 2))
    est = estimate_snapshot(ROD, STATIONS, y, SIGMA, "point:1",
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
    est = estimate_snapshot(ROD, STATIONS, y, SIGMA, "point:2")
    d = est.diagnostics
    assert d["missing_stations"] == (3, 11, 16) and d["n_valid"] == 35
    assert np.all(np.isnan(d["residuals"][[3, 11]])) and np.isnan(d["residuals"][16, 0])
    assert np.isfinite(d["residuals"][16, 1])
    # identical to removing the stations (and the one row) by hand
    keep = np.setdiff1d(np.arange(20), [3, 11])
    ref = estimate_snapshot(ROD, STATIONS[keep], y[keep], SIGMA, "point:2", initial=est)
    assert np.all(np.abs(ref.mean - est.mean) < 1e-2 * est.std)
    np.testing.assert_allclose(ref.cov, est.cov, rtol=1e-3)


def test_bad_input_raises_clear_errors():
    y = curvature(CASES["point:1"])
    with pytest.raises(ValueError, match="every station is missing"):
        estimate_snapshot(ROD, STATIONS, np.full((20, 2), np.nan), SIGMA, "point:1")
    few = np.full((20, 2), np.nan)
    few[4] = y[4]
    with pytest.raises(ValueError, match="parameters but only 2 valid"):
        estimate_snapshot(ROD, STATIONS, few, SIGMA, "point:1")
    with pytest.raises(ValueError, match="curvature must have shape"):
        estimate_snapshot(ROD, STATIONS, y[:10], SIGMA, "point:1")
    with pytest.raises(ValueError, match="noise_std"):
        estimate_snapshot(ROD, STATIONS, y, 0.0, "point:1")
    with pytest.raises(ValueError, match="noise_cov"):
        estimate_snapshot(ROD, STATIONS, y, None, "point:1", noise_cov=np.ones((20, 2, 2)))
    with pytest.raises(ValueError, match="unknown load kind"):
        estimate_snapshot(ROD, STATIONS, y, SIGMA, "moment:1")
    with pytest.raises(ValueError, match="initial must have shape"):
        estimate_snapshot(ROD, STATIONS, y, SIGMA, "point:1", initial=np.zeros(4))
    with pytest.raises(ValueError, match="inf"):
        estimate_snapshot(ROD, STATIONS, np.where(y > 0, np.inf, y), SIGMA, "point:1")
    with pytest.raises(ValueError, match="criterion"):
        estimate_snapshot(ROD, STATIONS, y, SIGMA, "auto", criterion="aic")
    # "auto" with few measurements skips the hypotheses it cannot fit
    est = estimate_snapshot(ROD, STATIONS, few, SIGMA, "auto")
    assert est.load_model.spec == "none"
    assert "point:1" in est.diagnostics["skipped_hypotheses"]


def test_unresolvable_loads_get_a_large_covariance_not_a_confident_wrong_answer():
    # two point loads inside one 10 mm grating interval
    rng = np.random.default_rng(1)
    loads = [fg.PointLoad(0.097, (0.3, 0.1, 0.0)), fg.PointLoad(0.103, (0.2, -0.2, 0.0))]
    y = curvature(loads) + SIGMA * rng.standard_normal((20, 2))
    truth = theta_of("point:2", loads)
    est = estimate_snapshot(ROD, STATIONS, y, SIGMA, "point:2")
    z = (est.mean - truth) / est.std
    assert np.all(np.abs(z) < 3.0)
    single = estimate_snapshot(ROD, STATIONS, curvature(loads[:1]) + SIGMA * rng.standard_normal(
        (20, 2)), SIGMA, "point:1")
    # individual forces: uncertain at the level of the forces themselves
    assert np.all(est.std[[1, 2, 4, 5]] > 0.1) and np.all(single.std[1:] < 0.005)
    # flagged: either several optima were found or the information is (near) singular
    assert est.diagnostics["ambiguous"] or est.diagnostics["rcond"] < 1e-6
    # while their sum is still well determined
    total = est.mean[[1, 2]] + est.mean[[4, 5]]
    np.testing.assert_allclose(total, [0.5, -0.1], atol=0.02)


# ----------------------------------------------------------------------------- noise models
def test_noise_cov_equals_noise_std_when_diagonal():
    rng = np.random.default_rng(16)
    y = curvature(CASES["point:1"]) + SIGMA * rng.standard_normal((20, 2))
    a = estimate_snapshot(ROD, STATIONS, y, SIGMA, "point:1")
    b = estimate_snapshot(ROD, STATIONS, y, None, "point:1",
                          noise_cov=np.broadcast_to(SIGMA ** 2 * np.eye(2), (20, 2, 2)))
    assert np.all(np.abs(b.mean - a.mean) < 1e-2 * a.std)
    np.testing.assert_allclose(b.cov, a.cov, rtol=1e-3)
    np.testing.assert_allclose(b.diagnostics["log_evidence"], a.diagnostics["log_evidence"],
                               rtol=1e-9)


def test_wavelength_level_estimate():
    fiber = fg.MulticoreFiber(STATIONS)
    loads = CASES["point:1+dist:1"]
    u = curvature(loads)
    # a uniform temperature change is a common mode: rejected by the fiber inversion
    wl = fiber.wavelengths(u, temperature_change=3.0)
    est = estimate_snapshot_wavelengths(ROD, fiber, wl, noise_pm=1.0, loads="point:1+dist:1",
                                        tol=1e-12)
    truth = theta_of("point:1+dist:1", loads)
    assert np.max(np.abs(est.mean - truth) / est.std) < 1e-4
    # the covariance is the curvature-level one with the propagated noise
    ref = estimate_snapshot(ROD, STATIONS, u, None, "point:1+dist:1",
                            noise_cov=fiber.curvature_noise_covariance(1.0), tol=1e-12)
    np.testing.assert_allclose(est.cov, ref.cov, rtol=1e-6)
    np.testing.assert_allclose(est.diagnostics["common_mode"], 6.45e-6 * 3.0, rtol=1e-6)
    # two missing cores at a station make it invalid; it is left out
    wl = np.array(wl)
    wl[7, 1:3] = np.nan
    est = estimate_snapshot_wavelengths(ROD, fiber, wl, noise_pm=1.0, loads="point:1+dist:1")
    assert est.diagnostics["missing_stations"] == (7,)
    with pytest.raises(ValueError, match="noise_pm"):
        estimate_snapshot_wavelengths(ROD, fiber, wl, noise_std=0.02)
