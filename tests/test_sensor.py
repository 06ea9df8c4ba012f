"""fg.Sensor: what an instrument is (rod, stations, fiber or calibration, noise), its
level, its noise in model space, and its clear errors."""

import numpy as np
import pytest

import fbgfilter as fg

ROD = fg.Rod(length=0.2, diameter=1e-3, youngs_modulus=60e9)
STATIONS = np.linspace(0.005, 0.195, 8)


def test_curvature_sensor_holds_its_noise_per_station_and_component():
    s = fg.Sensor(ROD, STATIONS, noise_std=0.02)
    assert s.level == "curvature" and s.frame_shape == (8, 2) and not s.temperature
    assert s.noise_std.shape == (8, 2) and not s.noise_std.flags.writeable
    np.testing.assert_allclose(s.noise_cov(), np.eye(16) * 0.02 ** 2)
    cov = s.curvature_noise_cov()
    assert cov.shape == (8, 2, 2)
    np.testing.assert_allclose(cov[3], np.eye(2) * 0.02 ** 2)
    per = fg.Sensor(ROD, STATIONS, noise_std=(0.01, 0.03))
    np.testing.assert_allclose(np.diag(per.noise_cov())[:2], [1e-4, 9e-4])


def test_fiber_sensor_is_wavelength_level_with_temperature_by_default():
    fiber = fg.MulticoreFiber(stations=STATIONS)
    s = fg.Sensor(ROD, fiber=fiber, noise_pm=1.0)
    assert s.level == "wavelength" and s.frame_shape == (8, 4) and s.temperature
    np.testing.assert_array_equal(s.stations, STATIONS)
    np.testing.assert_allclose(s.noise_cov(), np.eye(32) * 1e-6)  # (1 pm)^2 in nm^2
    # the curvature covariance is the fiber's propagated one
    np.testing.assert_allclose(s.curvature_noise_cov(), fiber.curvature_noise_covariance(1.0))
    assert not fg.Sensor(ROD, fiber=fiber, noise_pm=1.0, temperature=False).temperature


def test_calibration_sensor_maps_wavelengths_to_curvature_with_propagated_covariance():
    rng = np.random.default_rng(11)
    fiber = fg.MulticoreFiber(stations=STATIONS)
    u = rng.uniform(-10, 10, size=(300, 8, 2))
    dT = rng.uniform(-5, 5, size=(300, 8))
    wl = fiber.wavelengths(u, 0.0, dT) + rng.normal(0, 1e-3, size=(300, 8, 4))
    cal = fg.calibrate(wl, u)
    s = fg.Sensor(ROD, STATIONS, calibration=cal, noise_pm=1.0)
    assert s.level == "wavelength" and s.frame_shape == (8, 4) and not s.temperature
    model = s.model("point:1")
    assert model.level == "curvature" and model.noise_cov.shape == (16, 16)
    # block-diagonal G Σ Gᵀ
    G = cal.gain
    expect = G[2] @ G[2].T * 1e-6
    np.testing.assert_allclose(model.noise_cov[4:6, 4:6], expect, rtol=1e-12)
    assert np.all(model.noise_cov[0:2, 2:] == 0)
    # frames are mapped to curvature (NaN core -> that station missing)
    frame = wl[7].copy()
    frame[3, 1] = np.nan
    zm = s.model_measurements(frame)
    assert zm.shape == (16,)
    assert np.all(np.isnan(zm[6:8])) and np.all(np.isfinite(np.delete(zm, [6, 7])))
    meas = s.curvature_from_wavelengths(frame)
    np.testing.assert_allclose(meas.curvature.reshape(-1), zm, equal_nan=True)
    assert not meas.valid[3] and np.isinf(meas.covariance[3, 0, 0])
    np.testing.assert_allclose(meas.covariance[2], expect, rtol=1e-12)
    # Monte Carlo: the propagated covariance is that of the mapped noise (400 draws)
    clean = fiber.wavelengths(u[0])
    draws = np.stack([s.model_measurements(clean + rng.normal(0, 1e-3, clean.shape))
                      for _ in range(400)])
    emp = np.cov(draws[:, 4:6].T)
    # sampling error of a covariance entry from 400 draws ≈ σ²·√(2/400) ≈ 0.07 σ²
    np.testing.assert_allclose(emp, expect, rtol=0, atol=0.25 * expect.diagonal().max())


def test_measurement_shapes_are_checked_with_the_sensor_layout():
    s = fg.Sensor(ROD, STATIONS, noise_std=0.02)
    assert s.check_measurements(np.zeros((8, 2))).shape == (8, 2)
    assert s.check_measurements(np.zeros((5, 8, 2)), frames=True).shape == (5, 8, 2)
    assert s.model_measurements(np.zeros((5, 8, 2))).shape == (5, 16)
    with pytest.raises(ValueError, match=r"shape \(8, 2\) or \(T, 8, 2\)"):
        s.check_measurements(np.zeros((7, 2)))
    with pytest.raises(ValueError, match=r"\(T, 8, 2\)"):
        s.check_measurements(np.zeros((8, 2)), frames=True)
    with pytest.raises(ValueError, match="inf"):
        s.check_measurements(np.full((8, 2), np.inf))
    # NaN is data (a missing grating), not an error
    z = np.zeros((8, 2))
    z[2] = np.nan
    assert np.isnan(s.model_measurements(z)[4:6]).all()


@pytest.mark.parametrize("kwargs,err,match", [
    (dict(stations=[0.1, 0.3]), ValueError, r"stations must lie in \[0, L\]"),
    (dict(stations=None), ValueError, "needs stations"),
    (dict(stations=STATIONS, noise_std=-1.0), ValueError, "positive and finite"),
    (dict(stations=STATIONS, noise_std=np.nan), ValueError, "positive and finite"),
    (dict(stations=STATIONS, noise_std=np.ones(3)), ValueError, "must be a scalar"),
    (dict(stations=STATIONS, noise_pm=1.0), ValueError, "takes noise_std"),
    (dict(stations=STATIONS, temperature=True), ValueError, "needs a fiber"),
])
def test_bad_sensors_get_clear_errors(kwargs, err, match):
    with pytest.raises(err, match=match):
        fg.Sensor(ROD, **kwargs)


def test_bad_fiber_sensors_get_clear_errors():
    fiber = fg.MulticoreFiber(stations=STATIONS)
    with pytest.raises(ValueError, match="takes noise_pm"):
        fg.Sensor(ROD, fiber=fiber, noise_std=0.02)
    with pytest.raises(ValueError, match="differ from fiber.stations"):
        fg.Sensor(ROD, STATIONS + 0.001, fiber=fiber)
    with pytest.raises(TypeError, match="fbgfilter.Rod"):
        fg.Sensor("rod", STATIONS)
    long_fiber = fg.MulticoreFiber(stations=np.linspace(0.01, 0.25, 4))
    with pytest.raises(ValueError, match=r"\[0, L\]"):
        fg.Sensor(ROD, fiber=long_fiber)


def test_unknown_noise_is_an_explicit_state():
    s = fg.Sensor(ROD, STATIONS)
    assert not s.noise_known and s.noise is None
    assert s.model("point:1").noise_cov is None
    with pytest.raises(ValueError, match=r"unknown \(noise_std=None\).*1/m"):
        s.noise_cov()
    known = s.with_noise(0.05)
    assert known.noise_known and known.noise_std[0, 0] == 0.05
    fs = fg.Sensor(ROD, fiber=fg.MulticoreFiber(stations=STATIONS))
    with pytest.raises(ValueError, match=r"noise_pm=None.*pm"):
        fs.curvature_noise_cov()


def test_load_model_is_built_on_the_sensor_rod():
    s = fg.Sensor(ROD, STATIONS, noise_std=0.02)
    lm = s.load_model("point:1+dist:1", axial=True)
    assert lm.length == ROD.length and lm.axial and lm.spec == "pointz:1+dist:1"
    with pytest.raises(ValueError, match="rod of length"):
        s.load_model(fg.LoadModel.from_spec("point:1", 0.3))


def test_require_sensor_shows_the_sensor_form():
    from fbgfilter.sensor import require_sensor

    s = fg.Sensor(ROD, STATIONS, noise_std=0.02)
    assert require_sensor(s, "track", "fg.track(sensor, times, z)") is s
    with pytest.raises(TypeError, match=r"track\(\) takes a fbgfilter.Sensor.*"
                                        r"fg.track\(sensor, times, z\)"):
        require_sensor(ROD, "track", "fg.track(sensor, times, z)")


def test_auto_noise_is_a_state_of_the_sensor():
    s = fg.Sensor(ROD, STATIONS, noise_std="auto")
    assert s.noise_auto and not s.noise_known and s.noise is None
    assert s.model("point:1").noise_cov is None
    assert s.with_noise(0.02).noise_known and not s.with_noise(0.02).noise_auto
    w = fg.Sensor(ROD, fiber=fg.MulticoreFiber(stations=STATIONS), noise_pm="auto")
    assert w.noise_auto and w.noise_name == "noise_pm"
    with pytest.raises(ValueError, match="'auto' or None; got the text '0.02'"):
        fg.Sensor(ROD, STATIONS, noise_std="0.02")
