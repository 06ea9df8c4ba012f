"""Scenarios and simulated recordings (curvature and wavelength level); scoring is in
test_metrics.

References: the scenario sizes stated in the docstrings (closed-form profiles), the rod
solved frame by frame with ``solve_static`` (an independent path to the batched
simulation), the fiber's wavelength law written out by hand, χ² and binomial bounds for
the seeded noise and faults.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

import fbgfilter as fg
from fbgfilter import scenarios as sc
from fbgfilter.simulate import moving_point_load

ROD = sc.DEFAULT_ROD
L = ROD.length
P_LOW, P_HIGH = 1e-4, 1 - 1e-4  # two-sided bounds of the seeded statistical checks


def _times(T=101, rate=100.0):
    return np.arange(T) / rate


def _chi2_ok(x: np.ndarray) -> bool:
    """Is sum(x²) of standard normal draws within the 1e-4 / 1 - 1e-4 χ² quantiles?"""
    x = x[np.isfinite(x)]
    q = float(np.sum(x ** 2))
    return stats.chi2.ppf(P_LOW, x.size) < q < stats.chi2.ppf(P_HIGH, x.size)


# =========================================================================== truth
@pytest.mark.parametrize("name", list(sc.SCENARIOS))
def test_truth_shape_bounds_and_time_invariance(name):
    t = _times()
    lm, truth = sc.scenario_truth(name, t)
    assert lm.spec == sc.SCENARIOS[name].loads
    assert truth.shape == (t.size, lm.n_params) and np.all(np.isfinite(truth))
    lo, hi = lm.bounds()
    assert np.all(truth >= lo) and np.all(truth <= hi)
    # the scenario spans the recording: the same frames over a longer time, a later
    # start, or another frame rate give the same truth
    _, slow = sc.scenario_truth(name, 10.0 * t + 3.0)
    np.testing.assert_allclose(slow, truth, rtol=1e-12, atol=1e-15)
    # forces scale with force_scale, locations (and widths) do not
    lm2, double = sc.scenario_truth(name, t, force_scale=2.0)
    forces = np.concatenate(lm.force_index())
    geo = np.setdiff1d(np.arange(lm.n_params), forces)
    np.testing.assert_allclose(double[:, forces], 2.0 * truth[:, forces], rtol=1e-12)
    np.testing.assert_allclose(double[:, geo], truth[:, geo], rtol=1e-12)
    # locations are fractions of the rod length
    _, long = sc.scenario_truth(name, t, length=0.4)
    np.testing.assert_allclose(long[:, lm.location_index()],
                               2.0 * truth[:, lm.location_index()], rtol=1e-12)


def test_moving_contact_is_one_period_of_moving_point_load():
    t = _times()
    _, truth = sc.scenario_truth("moving-contact", t)
    ref = moving_point_load(t, length=L, location=(0.4 * L, 0.8 * L), force=(0.15, 0.35),
                            angle=(0.0, 1.5), period=t[-1])
    np.testing.assert_allclose(truth, ref, rtol=1e-12)
    assert truth[0, 0] == pytest.approx(0.4 * L) and truth[50, 0] == pytest.approx(0.8 * L)
    assert truth[-1, 0] == pytest.approx(0.4 * L)


def test_ramp_profile():
    t = np.linspace(0.0, 1.0, 11)  # τ = 0, 0.1, ..., 1
    lm, truth = sc.scenario_truth("ramp", t)
    mag = lm.magnitudes(truth)[0][:, 0]
    np.testing.assert_allclose(mag, [0.05, 0.05, 0.1375, 0.225, 0.3125, 0.40, 0.40, 0.40,
                                     0.275, 0.15, 0.15], rtol=1e-12)
    np.testing.assert_allclose(truth[:, 0], 0.6 * L)
    np.testing.assert_allclose(np.arctan2(truth[:, 2], truth[:, 1]), 0.6, rtol=1e-12)


def test_appear_disappear_force_is_exactly_zero_while_absent():
    t = np.linspace(0.0, 1.0, 201)
    lm, truth = sc.scenario_truth("appear-disappear", t)
    mag = lm.magnitudes(truth)[0][:, 0]
    absent = (t >= 0.35) & (t <= 0.60)
    assert np.all(truth[absent, 1:] == 0.0)
    assert np.all(mag[t < 0.30] == pytest.approx(0.25)) and np.all(mag[t >= 0.65] == 0.30)
    np.testing.assert_allclose(truth[t < 0.5, 0], 0.7 * L)
    np.testing.assert_allclose(truth[t >= 0.5, 0], 0.45 * L)
    assert lm.n_params == 3  # the load model keeps its size


def test_distributed_contact_total_force_and_patch():
    t = np.linspace(0.0, 1.0, 3)
    lm, truth = sc.scenario_truth("distributed-contact", t)
    c, w = truth[:, 0], truth[:, 1]
    total = np.hypot(truth[:, 2], truth[:, 3])
    np.testing.assert_allclose(c, [0.55 * L, 0.625 * L, 0.70 * L], rtol=1e-12)
    np.testing.assert_allclose(w, [0.15 * L, 0.225 * L, 0.30 * L], rtol=1e-12)
    np.testing.assert_allclose(total, [0.20, 0.25, 0.30], rtol=1e-12)
    np.testing.assert_allclose(lm.magnitudes(truth)[0][:, 0], total, rtol=1e-12)
    assert np.all(c + w / 2 <= L)


def test_two_point_loads_keep_their_order():
    _, truth = sc.scenario_truth("two-point", _times())
    assert np.all(truth[:, 0] < truth[:, 3])
    np.testing.assert_allclose(np.hypot(truth[:, 1], truth[:, 2]), 0.12)
    np.testing.assert_allclose(truth[[0, -1], 3], [0.65 * L, 0.90 * L])


@pytest.mark.parametrize("kwargs, fragment", [
    (dict(name="nope", times=_times()), "unknown scenario 'nope'"),
    (dict(name="ramp", times=[0.0, 0.1, 0.1]), "strictly increasing"),
    (dict(name="ramp", times=[[0.0, 1.0]]), "1-D"),
    (dict(name="ramp", times=_times(), length=-1.0), "length must be positive"),
    (dict(name="ramp", times=_times(), force_scale=0.0), "force_scale must be positive"),
])
def test_truth_bad_input(kwargs, fragment):
    with pytest.raises(ValueError, match=fragment):
        sc.scenario_truth(**kwargs)


# =========================================================================== curvature level
def _noise_free_curvature(sim) -> np.ndarray:
    """Frame by frame with solve_static (not the batched path of the simulation)."""
    lm = sim.load_model
    return np.array([fg.solve_static(sim.rod, lm.loads(th), sim.stations).curvature[:, :2]
                     for th in sim.truth])


def test_curvature_recording_is_the_rod_plus_white_noise():
    sim = sc.simulate_scenario("two-point", rng=np.random.default_rng(7), frames=40,
                               noise_std=0.05)
    assert sim.level == "curvature" and sim.data.shape == (40, 20, 2)
    assert sim.measurements.shape == (40, 40) and sim.scenario == "two-point"
    np.testing.assert_array_equal(sim.times, np.arange(40) / 100.0)
    r = (sim.data - _noise_free_curvature(sim)) / 0.05
    assert _chi2_ok(r)
    assert abs(float(np.mean(r))) < 4.0 / np.sqrt(r.size)


def test_same_seed_same_recording_other_seed_differs():
    a = sc.simulate_scenario(rng=np.random.default_rng(1), frames=5)
    b = sc.simulate_scenario(rng=np.random.default_rng(1), frames=5)
    c = sc.simulate_scenario(rng=np.random.default_rng(2), frames=5)
    np.testing.assert_array_equal(a.data, b.data)
    assert not np.array_equal(a.data, c.data)
    np.testing.assert_array_equal(a.truth, c.truth)


def test_curvature_faults():
    T = 400
    sim = sc.simulate_scenario("ramp", rng=np.random.default_rng(3), frames=T, dropout=0.1,
                               missing=0.05, outliers=0.1)
    # dropped frames are all NaN; their count is binomial
    assert np.all(np.isnan(sim.data[sim.dropped]))
    n_drop = int(sim.dropped.sum())
    assert stats.binom.ppf(P_LOW, T, 0.1) <= n_drop <= stats.binom.ppf(P_HIGH, T, 0.1)
    kept = ~sim.dropped
    miss = np.isnan(sim.data[kept, :, 0])
    assert np.array_equal(miss, np.isnan(sim.data[kept, :, 1]))  # a grating is both or none
    n = miss.size
    assert stats.binom.ppf(P_LOW, n, 0.05) <= miss.sum() <= stats.binom.ppf(P_HIGH, n, 0.05)
    # outlier frames are never dropped and carry 30σ errors; clean frames stay within 6σ
    assert not np.any(sim.outlier & sim.dropped) and sim.outlier.any()
    r = np.abs(sim.data - _noise_free_curvature(sim)) / sim.noise
    assert np.all(np.nanmax(r[sim.outlier], axis=(1, 2)) > 20.0)
    clean = kept & ~sim.outlier
    assert np.nanmax(r[clean]) < 6.0


# =========================================================================== wavelength level
def _wavelengths_by_hand(fiber, u, dT):
    """λ = λ0 (1 + g ε + k_T ΔT), ε_k = u1 y_k − u2 x_k (docs/models.md)."""
    x, y = fiber.core_positions[:, 0], fiber.core_positions[:, 1]
    eps = u[..., 0:1] * y - u[..., 1:2] * x
    return fiber.bragg_wavelength * (1.0 + fiber.gauge_factor * eps
                                     + fiber.temperature_sensitivity * dT[:, None, None])


def test_wavelength_recording_is_the_fiber_law_plus_noise_and_drift():
    stations = np.linspace(0.01, 0.19, 8)
    sim = sc.simulate_scenario("moving-contact", rng=np.random.default_rng(5), frames=60,
                               level="wavelength", stations=stations, noise_pm=2.0,
                               drift=0.8)
    fiber = sim.fiber
    assert sim.level == "wavelength" and sim.data.shape == (60, 8, fiber.n_cores)
    assert sim.noise == 2.0
    dT = sim.temperature
    assert dT[0] == 0.0 and np.max(np.abs(dT)) == pytest.approx(0.8)
    ref = _wavelengths_by_hand(fiber, _noise_free_curvature(sim), dT)
    r = (sim.data - ref) / 2e-3  # nm -> units of σ
    assert _chi2_ok(r)
    # the drift is common to every core: the curvature recovered with common-mode
    # rejection is the true curvature within its propagated noise
    u_true = _noise_free_curvature(sim)
    hottest = int(np.argmax(np.abs(dT)))
    for k in (0, 30, hottest):
        meas = fiber.curvature_from_wavelengths(sim.data[k], noise_pm=2.0)
        white = np.linalg.solve(np.linalg.cholesky(meas.covariance),
                                (meas.curvature - u_true[k])[..., None])[..., 0]
        assert np.max(np.abs(white)) < 5.0
        # the common mode (fractional shift) is k_T ΔT at every station: its mean over the
        # 8 stations has σ ≈ (2 pm / 1550 nm) / sqrt(4 cores · 8) ≈ 2.3e-7
        expected = fiber.temperature_sensitivity * dT[k]
        assert float(np.mean(meas.common_mode)) == pytest.approx(expected, abs=1.2e-6)
    assert abs(fiber.temperature_sensitivity * dT[hottest]) > 5e-6  # a visible drift


def test_temperature_drift_is_slow_and_starts_at_zero():
    t = np.linspace(0.0, 5.0, 501)
    dT = sc.temperature_drift(t, 0.5, np.random.default_rng(0))
    assert dT[0] == 0.0 and np.max(np.abs(dT)) == pytest.approx(0.5)
    # slow and smooth: periods of 4/3 of the duration and longer, so over 500 steps the
    # second difference is ~ (2π·0.75/500)² · 0.5 K ≈ 4e-5 K, far below any noise
    assert np.max(np.abs(np.diff(dT, 2))) < 1e-3
    np.testing.assert_array_equal(sc.temperature_drift(t, 0.0, np.random.default_rng(0)), 0)
    with pytest.raises(ValueError, match="drift amplitude"):
        sc.temperature_drift(t, -1.0, np.random.default_rng(0))


def test_wavelength_faults():
    fiber = fg.MulticoreFiber(np.linspace(0.01, 0.19, 6))
    lm, truth = sc.scenario_truth("ramp", _times(200))
    sim = sc.simulate_wavelengths(ROD, fiber, lm, truth, _times(200), 1.0,
                                  np.random.default_rng(9), dropout=0.1, missing=0.1,
                                  outliers=0.2)
    assert np.all(np.isnan(sim.data[sim.dropped]))
    kept = ~sim.dropped
    miss = np.isnan(sim.data[kept])
    n = miss.size
    assert stats.binom.ppf(P_LOW, n, 0.1) <= miss.sum() <= stats.binom.ppf(P_HIGH, n, 0.1)
    assert not np.any(sim.outlier & sim.dropped) and sim.outlier.any()
    ref = _wavelengths_by_hand(fiber, _noise_free_curvature(sim), np.zeros(200))
    r = np.abs(sim.data - ref) / 1e-3
    assert np.all(np.nanmax(r[sim.outlier], axis=(1, 2)) > 20.0)
    assert np.nanmax(r[kept & ~sim.outlier]) < 6.0


@pytest.mark.parametrize("kwargs, fragment", [
    (dict(rng=np.random.default_rng(0), frames=1), "frames must be an integer >= 2"),
    (dict(rng=np.random.default_rng(0), rate=0.0), "rate must be positive"),
    (dict(rng=np.random.default_rng(0), level="strain"), "level must be"),
    (dict(rng=0), "numpy.random.Generator"),
    (dict(rng=np.random.default_rng(0), dropout=1.5), "dropout must be a probability"),
    (dict(rng=np.random.default_rng(0), level="wavelength", noise_pm=0.0), "noise_pm"),
    (dict(rng=np.random.default_rng(0), level="wavelength", missing=-0.1), "missing"),
    (dict(name="bogus", rng=np.random.default_rng(0)), "unknown scenario"),
])
def test_simulate_bad_input(kwargs, fragment):
    with pytest.raises(ValueError, match=fragment):
        sc.simulate_scenario(**{"frames": 4, **kwargs})


def test_simulations_are_recordings_with_their_sensor():
    """Both levels return the one Recording type, with the sensor they simulated."""
    curv = sc.simulate_scenario("ramp", rng=np.random.default_rng(0), frames=4)
    wl = sc.simulate_scenario("ramp", rng=np.random.default_rng(0), frames=4,
                              level="wavelength", noise_pm=2.0)
    for rec in (curv, wl):
        assert isinstance(rec, fg.Recording) and rec.scenario == "ramp"
        assert rec.sensor.level == rec.level and rec.data.shape[1:] == rec.sensor.frame_shape
        assert rec.truth_names == rec.load_model.names and rec.rod is ROD
    assert curv.noise == 0.02 and curv.fiber is None and curv.temperature is None
    assert wl.noise == 2.0 and wl.fiber is wl.sensor.fiber and wl.temperature.shape == (4,)
    np.testing.assert_array_equal(wl.stations, sc.DEFAULT_STATIONS)
    with pytest.raises(AttributeError, match="no curvature"):
        wl.curvature


def test_recording_checks_shapes():
    lm = fg.LoadModel.from_spec("point:1", L)
    sensor = fg.Sensor(ROD, np.full(4, 0.1) + 0.01 * np.arange(4), noise_std=0.02)
    with pytest.raises(ValueError, match="truth must have shape"):
        fg.Recording(times=np.arange(3.0), data=np.zeros((3, 4, 2)), level="curvature",
                     sensor=sensor, truth=np.zeros((3, 2)), load_model=lm)
    with pytest.raises(ValueError, match="wavelength recording with a curvature-level"):
        fg.Recording(times=np.arange(3.0), data=np.zeros((3, 4, 4)), level="wavelength",
                     sensor=sensor, truth=np.zeros((3, 3)), load_model=lm)
    with pytest.raises(ValueError, match=r"data frames are \(5, 2\), the sensor's \(4, 2\)"):
        fg.Recording(times=np.arange(3.0), data=np.zeros((3, 5, 2)), level="curvature",
                     sensor=sensor)
    with pytest.raises(ValueError, match=r"data must have shape \(T, M, 2\)"):
        fg.Recording(times=np.arange(3.0), data=np.zeros((3, 4, 4)), level="curvature")
    with pytest.raises(ValueError, match="level must be"):
        fg.Recording(times=np.arange(3.0), data=np.zeros((3, 4, 2)), level="strain")
