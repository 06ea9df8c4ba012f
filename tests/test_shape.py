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
    # what a user reads: the 95 % ellipsoid. The sigma-point one holds 93 % of the tips of
    # the exact map (nominal 95 %: the cloud is a curved banana, not an ellipsoid); the
    # delta method's, centred on the central solve, 52 % (20 000 draws: ±0.2 %)
    def held(sh):
        d = pos - sh.positions[-1]
        m2 = np.einsum("ni,ni->n", d, np.linalg.solve(sh.cov[-1], d.T).T)
        return np.mean(m2 < CHI2_3_95)
    assert 0.92 <= held(sig) <= 0.97
    assert held(lin) < 0.6


def _gauss_newton_fits(model, Z, theta0, sigma, iterations=8):
    """Least-squares fits of many frames Z (N, m) at once (Gauss-Newton from theta0, in
    batched model evaluations) with their Laplace covariances σ² (JᵀJ)⁻¹, (N, n, n)."""
    x = np.tile(theta0, (Z.shape[0], 1))
    for _ in range(iterations):
        ev = model.evaluate(x, jacobian=True)
        J = ev.jacobian
        x = x + np.linalg.solve(np.einsum("nmi,nmj->nij", J, J),
                                np.einsum("nmi,nm->ni", J, Z - ev.z)[..., None])[..., 0]
    J = model.evaluate(x, jacobian=True).jacobian
    return x, sigma ** 2 * np.linalg.inv(np.einsum("nmi,nmj->nij", J, J))


def test_tip_ellipsoid_covers_the_truth_in_large_deflection():
    # end to end at 85° tip slope: noisy curvature frames (20 gratings, σ = 0.02 1/m) →
    # least-squares fits with their covariances → the shapes of all frames in one
    # batched call; the 95 % ellipsoid of the tip position (and the 95 % region of the
    # tip rotation) covers the truth. 2000 independent draws: binomial σ = 0.49 %, the
    # band 93-97 % is ±4σ. The fits are batched Gauss-Newton (fast); that they are
    # estimate_snapshot's is checked on the first draws.
    F = _tip_force_for_slope(85.0)
    theta = np.array([0.195, F, 0.3 * F])
    s = np.array([0.1, ROD.length])
    sol = fg.solve_static(ROD, LM.loads(theta), np.append(STATIONS, s))
    u, true_tip, true_rot = sol.curvature[:-2, :2], sol.positions[-1], sol.rotations[-1]
    rng = np.random.default_rng(1)
    n = 2000
    Z = u + 0.02 * rng.standard_normal((n,) + u.shape)
    mean, cov = _gauss_newton_fits(SENSOR.model(LM), Z.reshape(n, -1), theta, 0.02)
    for i in range(5):
        est = fg.estimate_snapshot(SENSOR, Z[i], "point:1", initial=theta)
        assert np.all(np.abs(est.mean - mean[i]) < 1e-2 * est.std), (est.mean, mean[i])
        # the forces' covariance is the Gauss-Newton one; the load sits on the last
        # grating (s = 0.195 m), where estimate_snapshot marginalises the location on
        # a grid (snapshot_marginal.py): its variance may differ from the Laplace one by
        # the asymmetry of the likelihood there (up to ~35 % here; both cover s in
        # 94.3 % of 400 draws, checked when this was written)
        np.testing.assert_allclose(est.cov[1:, 1:], cov[i][1:, 1:], rtol=1e-2,
                                   atol=1e-2 * np.abs(cov[i]).max())
        assert 0.6 < est.cov[0, 0] / cov[i][0, 0] < 1.5
    series = fg.EstimateSeries(np.arange(n, dtype=float), mean, cov, LM.names, LM,
                               sensor=SENSOR)
    sh = series.shapes(s)
    assert sh.valid.all()
    d = true_tip - sh.positions[:, -1]
    m2 = np.einsum("ni,ni->n", d, np.linalg.solve(sh.cov[:, -1], d[..., None])[..., 0])
    assert 0.93 <= np.mean(m2 < CHI2_3_95) <= 0.97
    # the tip frame: δφ spans only the directions the loads move (a point load without a
    # moment can hardly twist the tip): the pseudo-inverse of its rank
    from scipy.spatial.transform import Rotation
    phi = Rotation.from_matrix(np.einsum("nji,jk->nik", sh.tip_rotation,
                                         true_rot)).as_rotvec()
    inside_rot = 0
    for p, C in zip(phi, sh.tip_rotation_cov):
        w, V = np.linalg.eigh(C)
        keep = w > 1e-9 * w.max()
        q = V[:, keep].T @ p
        inside_rot += np.sum(q ** 2 / w[keep]) < float(chdtri(keep.sum(), 0.05))
    assert 0.93 <= inside_rot / n <= 0.97
    # the fits themselves are calibrated here (so the test is of the propagation)
    e = mean - theta
    assert 0.93 <= np.mean(np.einsum("ni,ni->n", e, np.linalg.solve(
        cov, e[..., None])[..., 0]) < CHI2_3_95) <= 0.97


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


# ------------------------------------------------- est.shape(), series.shapes(), fg.shapes
def _noisy_frames(theta, n, sigma=0.02, seed=5):
    sol = fg.solve_static(ROD, LM.loads(theta), STATIONS)
    rng = np.random.default_rng(seed)
    return sol.curvature[:, :2] + sigma * rng.standard_normal((n, STATIONS.size, 2))


def test_an_estimate_knows_its_sensor():
    z = _noisy_frames(np.array([0.18, 0.4, -0.2]), 1)[0]
    est = fg.estimate_snapshot(SENSOR, z, "point:1")
    assert est.sensor is SENSOR
    s = np.array([0.05, 0.2])
    a, b = est.shape(s), shape(SENSOR, est, s)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.cov, b.cov)
    np.testing.assert_array_equal(est.shape(method="linear").cov,
                                  shape(SENSOR, est, method="linear").cov)
    bare = _estimate(est.mean, est.cov)
    with pytest.raises(ValueError, match=r"none is attached.*fg\.shape\(sensor, est\)"):
        bare.shape()


def test_series_shapes_equal_the_shape_of_each_frame():
    theta = np.array([0.18, 0.4, -0.2])
    T = 12
    Z = _noisy_frames(theta, T)
    times = 0.01 * np.arange(T)
    series = fg.track(SENSOR, times, Z, loads="point:1", method="ekf",
                      process="random_walk", process_noise=[1e-4, 1e-2, 1e-2])
    assert series.sensor is SENSOR and series[3].sensor is SENSOR
    s = np.array([0.07, 0.2])
    sh = series.shapes(s)
    assert isinstance(sh, fg.ShapeSeries) and len(sh) == T
    assert sh.positions.shape == (T, 2, 3) and sh.cov.shape == (T, 2, 3, 3)
    assert sh.tip_rotation.shape == (T, 3, 3) and sh.tip_rotation_cov.shape == (T, 3, 3)
    np.testing.assert_array_equal(sh.times, times)
    for k in (0, 5, T - 1):
        one = series[k].shape(s)
        # one batched solve vs per-frame solves: the same to the solver's tolerance
        np.testing.assert_allclose(sh.positions[k], one.positions, rtol=0, atol=1e-12)
        np.testing.assert_allclose(sh.cov[k], one.cov, rtol=1e-6,
                                   atol=1e-6 * np.abs(one.cov).max())
        np.testing.assert_allclose(sh.tip_rotation[k], one.tip_rotation, atol=1e-10)
        np.testing.assert_allclose(sh.tip_rotation_cov[k], one.tip_rotation_cov, rtol=1e-6,
                                   atol=1e-6 * np.abs(one.tip_rotation_cov).max())
        np.testing.assert_array_equal(sh[k].positions, sh.positions[k])
    sub = series.shapes(s, frames=[2, -1])
    np.testing.assert_array_equal(sub.times, times[[2, -1]])
    np.testing.assert_allclose(sub.positions, sh.positions[[2, -1]], atol=1e-12)
    mask = np.zeros(T, bool)
    mask[[1, 4]] = True
    np.testing.assert_array_equal(series.shapes(s, frames=mask).times, times[[1, 4]])
    np.testing.assert_array_equal(fg.shapes(SENSOR, series, s).positions, sh.positions)


def test_a_frame_without_an_estimate_has_no_shape():
    mean = np.array([[0.18, 0.4, -0.2], [np.nan] * 3, [0.17, 0.3, 0.1]])
    cov = np.stack([np.eye(3) * 1e-8, np.full((3, 3), np.nan), np.eye(3) * 1e-8])
    series = fg.EstimateSeries([0.0, 0.1, 0.2], mean, cov, LM.names, LM, sensor=SENSOR)
    sh = series.shapes([0.2])
    np.testing.assert_array_equal(sh.valid, [True, False, True])
    assert np.isnan(sh.positions[1]).all() and np.isnan(sh.cov[1]).all()
    assert np.isfinite(sh.positions[[0, 2]]).all()
    with pytest.raises(ValueError, match="not finite"):
        shape(SENSOR, series[1])


def test_a_series_without_a_sensor_or_with_bad_frames_is_refused():
    series = fg.EstimateSeries([0.0], [[0.18, 0.4, -0.2]], [np.eye(3) * 1e-8], LM.names, LM)
    with pytest.raises(ValueError, match=r"fg\.shapes\(sensor, series\)"):
        series.shapes()
    with pytest.raises(ValueError, match="indices"):
        fg.shapes(SENSOR, series, frames=[3])
    with pytest.raises(ValueError, match="mask"):
        fg.shapes(SENSOR, series, frames=[True, False])
    with pytest.raises(TypeError, match=r"shapes\(\)"):
        shape(SENSOR, series)
    with pytest.raises(TypeError, match="Sensor"):
        fg.shapes(ROD, series)


def test_nuisance_entries_after_theta_are_ignored():
    # a tracker's state may append dT and rates: the shape is that of θ alone
    est = _estimate([0.15, 0.1, 0.05], np.diag([1e-8, 1e-6, 1e-6]))
    ext = fg.Estimate(np.append(est.mean, [0.3, 9.0]),
                      np.pad(est.cov, ((0, 2), (0, 2))) + np.diag([0, 0, 0, 1.0, 4.0]),
                      LM.names + ("dT", "x.rate"), LM)
    np.testing.assert_array_equal(shape(SENSOR, ext).cov, shape(SENSOR, est).cov)


def test_plot_shape_draws_the_tube_and_the_ellipsoid(tmp_path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from fbgfilter.plot import plot_shape, save_figure

    est = _estimate([0.19, 0.6, 0.2], np.diag([1e-3, 1e-2, 1e-2]) ** 2)
    sh = shape(SENSOR, est, np.linspace(0.0, ROD.length, 21))
    fig = plt.figure()
    ax = fig.add_subplot(projection="3d")
    assert plot_shape(sh, ax, scale=5.0, truth=sh.positions) is ax
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("±2σ tube (uncertainty ×5)" in t for t in labels)
    assert any("95 % ellipsoid" in t for t in labels) and "truth" in labels
    assert ax.get_xlabel() == "x [mm]" and ax.get_zlabel() == "z [mm]"
    lo, hi = np.array([ax.get_xlim(), ax.get_ylim(), ax.get_zlim()]).T
    np.testing.assert_allclose(hi - lo, (hi - lo)[0])       # equal scaling
    assert save_figure(fig, tmp_path / "shape.png").stat().st_size > 10_000
    with pytest.raises(ValueError, match="3-D"):
        plot_shape(sh, fig.add_subplot(2, 2, 1))
    with pytest.raises(ValueError, match="truth"):
        plot_shape(sh, ax, truth=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="scale"):
        plot_shape(sh, ax, scale=0)
    plt.close(fig)
