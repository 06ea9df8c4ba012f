"""The composed measurement model h(θ) = fiber ∘ rod ∘ loads: its exact Jacobian against
central finite differences at both levels (with the temperature nuisance dT), its noise
covariance and its batch evaluation."""

import numpy as np
import pytest

import fbgfilter as fg

ROD = fg.Rod(length=0.2, diameter=1e-3, youngs_modulus=60e9)
STATIONS = np.linspace(0.005, 0.195, 12)


def _fiber(rng):
    return fg.MulticoreFiber(stations=STATIONS, angular_offset=0.3, axis_offset=(1e-5, -2e-5),
                             bragg_wavelength=1550 + rng.uniform(-2, 2, size=(12, 4)),
                             temperature_sensitivity=6.7e-6)


def _fd_jacobian(model, theta, steps):
    n = theta.size
    cols = []
    for i in range(n):
        e = np.zeros(n)
        e[i] = steps[i]
        cols.append((model.h(theta + e) - model.h(theta - e)) / (2 * steps[i]))
    return np.column_stack(cols)


CASES = [
    ("point:1", False, np.array([0.13, 0.12, -0.05])),
    ("point:1", True, np.array([0.13, 0.12, -0.05, -0.4])),
    ("point:2", False, np.array([0.08, 0.05, 0.02, 0.17, -0.04, 0.06])),
    ("point:1+dist:1", False, np.array([0.16, 0.05, 0.03, 0.07, 0.04, -0.03, 0.06])),
]


@pytest.mark.parametrize("spec,axial,theta", CASES)
def test_curvature_level_jacobian_matches_finite_differences(spec, axial, theta):
    model = fg.Sensor(ROD, STATIONS, noise_std=0.02).model(spec, axial=axial)
    z, H = model.h_and_jacobian(theta)
    assert z.shape == (2 * STATIONS.size,) and H.shape == (z.size, theta.size)
    H_fd = _fd_jacobian(model, theta, np.full(theta.size, 1e-6))
    scale = np.max(np.abs(H_fd), axis=0)
    np.testing.assert_allclose(H / scale, H_fd / scale, atol=2e-5)


@pytest.mark.parametrize("spec,axial,theta", CASES)
def test_wavelength_level_jacobian_with_temperature_matches_finite_differences(spec, axial,
                                                                               theta):
    rng = np.random.default_rng(3)
    sensor = fg.Sensor(ROD, fiber=_fiber(rng), noise_pm=1.0)
    assert sensor.temperature  # the default with a fiber
    model = sensor.model(spec, axial=axial)
    assert model.names[-1] == "dT" and model.n_params == theta.size + 1
    th = np.concatenate([theta, [3.5]])
    z, H = model.h_and_jacobian(th)
    assert z.shape == (STATIONS.size * 4,)
    H_fd = _fd_jacobian(model, th, np.full(th.size, 1e-6))
    scale = np.max(np.abs(H_fd), axis=0)
    np.testing.assert_allclose(H / scale, H_fd / scale, atol=2e-5)
    # dT column is exactly λ0 k_T per row (linear in dT)
    lam0 = sensor.fiber.bragg_wavelength.reshape(-1)
    np.testing.assert_allclose(H[:, -1], lam0 * 6.7e-6, rtol=1e-12)


def test_wavelength_model_composes_fiber_and_curvature_model():
    rng = np.random.default_rng(4)
    fiber = _fiber(rng)
    theta = np.array([0.13, 0.12, -0.05])
    u = fg.Sensor(ROD, STATIONS, noise_std=0.02).model("point:1").h(theta).reshape(-1, 2)
    wl = fg.Sensor(ROD, fiber=fiber, noise_pm=1.0, temperature=False).model("point:1").h(theta)
    np.testing.assert_allclose(wl, fiber.wavelengths(u).reshape(-1), rtol=0, atol=1e-12)


def test_batch_evaluation_equals_single_evaluations():
    model = fg.Sensor(ROD, STATIONS, noise_std=0.02).model("point:1")
    thetas = np.array([[0.1, 0.05, 0.0], [0.15, -0.1, 0.2], [0.19, 0.0, -0.3]])
    ev = model.evaluate(thetas, jacobian=True)
    for b, th in enumerate(thetas):
        z, H = model.h_and_jacobian(th)
        # the same solve up to the shooting tolerance (1e-8 relative)
        np.testing.assert_allclose(ev.z[b], z, rtol=0, atol=1e-8 * np.abs(z).max())
        np.testing.assert_allclose(ev.jacobian[b], H, rtol=0, atol=1e-7 * np.abs(H).max())


def test_noise_covariance_is_part_of_the_model():
    model = fg.Sensor(ROD, STATIONS, noise_std=(0.02, 0.03)).model("point:1")
    np.testing.assert_allclose(np.diag(model.noise_cov), np.tile([0.02 ** 2, 0.03 ** 2], 12))
    assert not model.noise_cov.flags.writeable
    rng = np.random.default_rng(5)
    wmodel = fg.Sensor(ROD, fiber=_fiber(rng), noise_pm=2.0).model("point:1")
    np.testing.assert_allclose(np.diag(wmodel.noise_cov), (2.0e-3) ** 2)  # pm -> nm
    assert fg.Sensor(ROD, STATIONS).model("point:1").noise_cov is None


def test_bad_noise_covariance_and_theta_are_refused():
    lm = fg.LoadModel.from_spec("point:1", ROD.length)
    with pytest.raises(ValueError, match="noise_cov must have shape"):
        fg.MeasurementModel(ROD, STATIONS, lm, noise_cov=np.eye(3))
    bad = np.eye(24)
    bad[0, 0] = -1.0
    with pytest.raises(ValueError, match="positive definite"):
        fg.MeasurementModel(ROD, STATIONS, lm, noise_cov=bad)
    model = fg.MeasurementModel(ROD, STATIONS, lm)
    with pytest.raises(ValueError, match="theta must have shape"):
        model.h([0.1, 0.2])
    with pytest.raises(ValueError, match="finite"):
        model.h([0.1, np.nan, 0.0])


def test_with_load_model_keeps_sensor_parts():
    model = fg.Sensor(ROD, STATIONS, noise_std=0.02).model("point:1")
    other = model.with_load_model(fg.LoadModel.from_spec("point:2", ROD.length))
    assert other.load_model.spec == "point:2"
    assert other.noise_cov is model.noise_cov or np.array_equal(other.noise_cov,
                                                                model.noise_cov)
    np.testing.assert_array_equal(other.stations, model.stations)


@pytest.mark.parametrize("spec,axial", [("point:1", False), ("point:2", True),
                                        ("point:2", False)])
def test_fused_point_load_path_equals_load_map_then_solve(spec, axial):
    """A point-load model evaluates in one compiled call (load map, solve and rows);
    it must give the numbers of LoadModel.raw followed by solve_batch (and by
    solve_sigma_points), also where a location is clipped to the rod."""
    from fbgfilter.rod import solve_batch, solve_sigma_points
    rng = np.random.default_rng(11)
    sensor = fg.Sensor(ROD, fiber=_fiber(rng), noise_pm=1.0)
    for model in (fg.Sensor(ROD, STATIONS, noise_std=0.02).model(spec, axial=axial),
                  sensor.model(spec, axial=axial)):
        lm = model.load_model
        assert lm._point_source is not None
        th = np.zeros((4, model.n_params))
        for blk in lm.point_blocks:
            th[:, blk.index[0]] = [0.05, 0.15, -0.01, 0.23]  # two outside [0, L]
            th[:, blk.index[1:]] = rng.normal(0.0, 0.1, (4, len(blk.index) - 1))
        if model.temperature:
            th[:, -1] = 2.0
        ev = model.evaluate(th, jacobian=True)
        raw, draw = lm.raw(th[:, : lm.n_params])
        sol = solve_batch(model.rod, lm.structure, raw, model.stations, jacobian=True,
                          options=model.options)
        u = sol.curvature[:, :, :2]
        du = sol.curvature_jacobian[:, :, :2, :] @ draw[:, None, :, :]
        if model.level == "curvature":
            np.testing.assert_array_equal(ev.z, u.reshape(4, -1))
            np.testing.assert_array_equal(ev.jacobian, du.reshape(4, -1, lm.n_params))
        else:
            np.testing.assert_allclose(
                ev.z, model.fiber.wavelengths(u, temperature_change=2.0).reshape(4, -1),
                rtol=1e-15)
        np.testing.assert_array_equal(ev.base_moment, sol.base_moment)
        # a clipped location has no derivative
        loc = lm.point_blocks[0].index[0]
        assert np.all(ev.jacobian[2:, :, loc] == 0.0) and np.any(ev.jacobian[:2, :, loc])
        sig = np.vstack([th[0], th[0] + 0.002, th[0] - 0.002])
        es = model.evaluate_sigma_points(sig, curvature_tol=1e-6)
        ss = solve_sigma_points(model.rod, lm.structure, lm.raw(sig[:, : lm.n_params])[0],
                                model.stations, theta=sig[:, : lm.n_params],
                                options=model.options,
                                moment_tol=0.25 * 1e-6 * model.rod.EI)
        if model.level == "curvature":
            np.testing.assert_array_equal(es.z, ss.curvature[:, :, :2].reshape(3, -1))
        np.testing.assert_array_equal(es.base_moment, ss.base_moment)
    with pytest.raises(ValueError, match="finite"):
        model.evaluate(np.full(model.n_params, np.nan))
