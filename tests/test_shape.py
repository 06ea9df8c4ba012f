"""Shape with uncertainty: positions against the exact elastica in large deflection,
the sigma-point covariance against the delta method and Monte Carlo, and coverage of the
95 % tip ellipsoid."""

import numpy as np
import pytest
from scipy.optimize import brentq
from scipy.special import chdtri

import fbgfilter as fg
from fbgfilter.shape import shape

from analytic import elastica_tip_force

ROD = fg.Rod(length=0.2, diameter=1e-3, youngs_modulus=60e9)
STATIONS = np.linspace(0.005, 0.195, 20)
SENSOR = fg.Sensor(ROD, STATIONS, noise_std=0.02)
LM = fg.LoadModel.from_spec("point:1", ROD.length)
CHI2_3_95 = float(chdtri(3, 0.05))


def _estimate(theta, cov, lm=LM):
    return fg.Estimate(np.asarray(theta, float), np.asarray(cov, float), lm.names, lm)


def _fisher_cov(theta, sigma=0.02):
    _, H = SENSOR.model(LM).h_and_jacobian(theta)
    return np.linalg.inv(H.T @ H / sigma ** 2)


def _tip_force_for_slope(degrees):
    alpha = brentq(lambda a: elastica_tip_force(a).tip_rotation - np.radians(degrees),
                   0.01, 50.0)
    return alpha * ROD.EI / ROD.length ** 2


@pytest.mark.parametrize("degrees", [30.0, 60.0, 85.0])
def test_tip_position_matches_the_exact_elastica(degrees):
    F = _tip_force_for_slope(degrees)
    theta = np.array([ROD.length, F, 0.0])
    sh = shape(SENSOR, _estimate(theta, np.zeros((3, 3))))
    exact = elastica_tip_force(F * ROD.length ** 2 / ROD.EI)
    tip = np.array([exact.x_tip, 0.0, exact.z_tip]) * ROD.length
    assert np.linalg.norm(sh.positions[-1] - tip) < 1e-3        # the target: 1 mm
    assert np.linalg.norm(sh.positions[-1] - tip) < 1e-5        # what the solver gives
    # tip frame: d3 is the tip tangent at the elastica's slope
    d3 = sh.tip_rotation[:, 2]
    np.testing.assert_allclose(d3, [np.sin(exact.tip_rotation), 0.0,
                                    np.cos(exact.tip_rotation)], atol=1e-6)
    assert np.all(sh.cov == 0) and np.all(sh.tip_rotation_cov == 0)


def test_default_arc_lengths_are_the_stations_and_the_tip():
    sh = shape(SENSOR, _estimate([0.15, 0.1, 0.05], np.diag([1e-8, 1e-8, 1e-8])))
    np.testing.assert_array_equal(sh.s, np.append(STATIONS, ROD.length))
    assert sh.positions.shape == (21, 3) and sh.cov.shape == (21, 3, 3)
    sol = fg.solve_static(ROD, [fg.PointLoad(0.15, (0.1, 0.05, 0.0))], sh.s)
    # the mean differs from the central solve only by second-order terms
    np.testing.assert_allclose(sh.positions, sol.positions, atol=1e-6)
    assert np.all(np.linalg.eigvalsh(sh.cov[1:]) >= -1e-18)


def test_small_uncertainty_reduces_to_the_delta_method_with_a_finite_difference_jacobian():
    theta = np.array([0.17, 0.3, -0.2])
    P = np.diag([1e-4, 1e-3, 1e-3]) ** 2
    est = _estimate(theta, P)
    s = np.array([0.05, 0.12, 0.2])
    sig, lin = shape(SENSOR, est, s), shape(SENSOR, est, s, method="linear")
    J = np.zeros((3, 3, 3))
    for i in range(3):
        e = np.zeros(3)
        e[i] = 1e-6
        up = fg.solve_static(ROD, LM.loads(theta + e), s).positions
        dn = fg.solve_static(ROD, LM.loads(theta - e), s).positions
        J[:, :, i] = (up - dn) / 2e-6
    ref = np.einsum("kai,ij,kbj->kab", J, P, J)
    scale = np.abs(ref).max()
    np.testing.assert_allclose(lin.cov, ref, rtol=0, atol=1e-3 * scale)
    np.testing.assert_allclose(sig.cov, ref, rtol=0, atol=1e-2 * scale)


def test_sigma_points_match_monte_carlo_where_the_map_is_curved():
    # 85° tip slope with a large uncertainty: the delta method misses the curvature of
    # the map; the sigma points follow it (20 000 Monte Carlo draws)
    F = _tip_force_for_slope(85.0)
    theta = np.array([0.19, F, 0.0])
    P = np.diag([0.004, 0.08 * F, 0.08 * F]) ** 2
    est = _estimate(theta, P)
    s = np.array([0.1, 0.2])
    sig, lin = shape(SENSOR, est, s), shape(SENSOR, est, s, method="linear")
    rng = np.random.default_rng(0)
    draws = rng.multivariate_normal(theta, P, size=20000)
    raw, _ = LM.raw(draws)
    pos = fg.solve_batch(ROD, LM.structure, raw, s).positions[:, -1]
    mc_mean, mc_cov = pos.mean(axis=0), np.cov(pos.T)
    err_sig = np.linalg.norm(sig.positions[-1] - mc_mean)
    err_lin = np.linalg.norm(lin.positions[-1] - mc_mean)
    assert err_sig < 0.2 * err_lin
    rel = lambda c: np.linalg.norm(c - mc_cov) / np.linalg.norm(mc_cov)
    assert rel(sig.cov[-1]) < 0.05
    assert rel(sig.cov[-1]) < rel(lin.cov[-1])


def test_tip_ellipsoid_covers_the_truth_in_large_deflection():
    # an estimator with the Fisher covariance of 20 gratings at σ = 0.02 1/m: the 95 %
    # ellipsoid of the propagated tip position covers the true tip. 2000 independent
    # draws: binomial σ = 0.49 %, the band 93-97 % is wider than ±3σ.
    F = _tip_force_for_slope(85.0)
    theta = np.array([0.195, F, 0.3 * F])
    P = _fisher_cov(theta)
    s = np.array([0.1, ROD.length])
    true_tip = fg.solve_static(ROD, LM.loads(theta), s).positions[-1]
    true_rot = fg.solve_static(ROD, LM.loads(theta), s).rotations[-1]
    rng = np.random.default_rng(1)
    draws = rng.multivariate_normal(theta, P, size=2000)
    inside = inside_rot = 0
    from scipy.spatial.transform import Rotation
    for th in draws:
        sh = shape(SENSOR, _estimate(th, P), s)
        d = true_tip - sh.positions[-1]
        inside += d @ np.linalg.solve(sh.cov[-1], d) < CHI2_3_95
        phi = Rotation.from_matrix(sh.tip_rotation.T @ true_rot).as_rotvec()
        # δφ spans only the directions the loads move (a point load without a moment
        # cannot twist much): use the pseudo-inverse of its rank
        w, V = np.linalg.eigh(sh.tip_rotation_cov)
        keep = w > 1e-9 * w.max()
        q = V[:, keep].T @ phi
        inside_rot += np.sum(q ** 2 / w[keep]) < float(chdtri(keep.sum(), 0.05))
    assert 0.93 <= inside / 2000 <= 0.97
    assert 0.93 <= inside_rot / 2000 <= 0.97


def test_bad_input():
    est = _estimate([0.15, 0.1, 0.05], np.eye(3) * 1e-8)
    with pytest.raises(ValueError, match=r"\[0, L\]"):
        shape(SENSOR, est, [0.1, 0.3])
    with pytest.raises(ValueError, match="strictly increasing"):
        shape(SENSOR, est, [0.1, 0.1])
    with pytest.raises(ValueError, match="method"):
        shape(SENSOR, est, method="mc")
    with pytest.raises(ValueError, match="positive semi-definite"):
        shape(SENSOR, _estimate([0.15, 0.1, 0.05], -np.eye(3)))
    with pytest.raises(TypeError, match="Sensor"):
        shape(ROD, est)
