"""A sensor whose noise is "auto": fg.track measures it from the recording (model-free)
and reports it; the intervals that follow from it are calibrated; one frame alone is
refused with what to do instead."""

import numpy as np
import pytest

import fbgfilter as fg
from fbgfilter.scenarios import simulate_scenario


@pytest.fixture(scope="module")
def recording():
    return simulate_scenario("moving-contact", rng=np.random.default_rng(11), frames=1000,
                             rate=100.0, noise_std=0.03)


def test_track_measures_the_noise_and_reports_it(recording):
    sim = recording
    auto = sim.sensor.with_noise("auto")
    assert auto.noise_auto and not auto.noise_known
    series = fg.track(auto, sim.times, sim.data, loads=sim.load_model, method="ekf")
    assert series.noise.shape == (sim.n_stations, 2)
    assert np.all(np.abs(series.noise / 0.03 - 1) < 0.10)       # the target: 10 %
    assert series.noise_level.homogeneous
    # the same as tracking with that noise given
    given = fg.track(sim.sensor.with_noise(series.noise), sim.times, sim.data,
                     loads=sim.load_model, method="ekf")
    np.testing.assert_allclose(series.mean, given.mean, rtol=1e-12, atol=1e-15)
    assert given.noise_level is None
    np.testing.assert_array_equal(given.noise, series.noise)


def test_wavelength_noise_is_measured_in_pm_despite_a_temperature_drift():
    sim = simulate_scenario("ramp", rng=np.random.default_rng(12), frames=600, rate=100.0,
                            level="wavelength", noise_pm=2.0, drift=2.0)
    series = fg.track(sim.sensor.with_noise("auto"), sim.times, sim.data,
                      loads=sim.load_model, method="ekf")
    assert np.all(np.abs(series.noise / 2.0 - 1) < 0.10)


def test_intervals_from_the_measured_noise_are_calibrated(recording):
    """σ measured on a 1000-frame recording, then 2000 independent frames of a fixed
    load estimated with it: each θ component's 95 % interval covers the truth in
    93-97 % of them (2000 independent draws: binomial σ = 0.49 %, ±3σ = 93.5-96.5 %)."""
    sim = recording
    level = fg.estimate_noise(sim.times, sim.data)
    sensor = sim.sensor.with_noise(level.std)
    lm = sim.load_model
    theta = np.array([0.13, 0.25, -0.1])
    clean = sensor.model(lm).h(theta).reshape(-1, 2)
    rng = np.random.default_rng(13)
    inside = np.zeros(3)
    prev = None
    n = 2000
    for _ in range(n):
        z = clean + rng.normal(0.0, 0.03, clean.shape)
        est = fg.estimate_snapshot(sensor, z, "point:1", initial=prev)
        prev = est
        # (s, fx, fy) by name: with the default axial="auto" a frame may carry p0.fz too
        idx = [est.names.index(nm) for nm in ("p0.s", "p0.fx", "p0.fy")]
        inside += np.abs(est.mean[idx] - theta) <= 1.959963984540054 * est.std[idx]
    coverage = inside / n
    assert np.all((0.93 <= coverage) & (coverage <= 0.97)), coverage


def test_one_frame_with_auto_noise_is_refused_with_what_to_do(recording):
    sim = recording
    auto = sim.sensor.with_noise("auto")
    with pytest.raises(ValueError, match=r"noise_std='auto'.*fg.estimate_noise"):
        fg.estimate_snapshot(auto, sim.data[0], "point:1")
    with pytest.raises(ValueError, match="'auto'"):
        fg.crlb(auto, [fg.PointLoad(0.1, (0.1, 0.0, 0.0))])
