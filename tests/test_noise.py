"""The model-free noise level of a recording (second differences + MAD): recovered within
10 % on 1000 frames of a moving load, per station, robust to outliers, NaN and irregular
time steps."""

import numpy as np
import pytest

import fbgfilter as fg
from fbgfilter.noise import estimate_noise

ROD = fg.Rod(length=0.2, diameter=1e-3, youngs_modulus=60e9)
STATIONS = np.linspace(0.005, 0.195, 20)


def _clean(times, period=20.0):
    theta = fg.moving_point_load(times, period=period)
    model = fg.MeasurementModel(ROD, STATIONS, fg.LoadModel.from_spec("point:1", 0.2))
    return model.evaluate(theta).z.reshape(times.size, -1, 2)


@pytest.fixture(scope="module")
def clean():
    times = np.arange(1000) / 100.0
    return times, _clean(times)


def test_recovers_a_uniform_noise_within_ten_percent(clean):
    times, z0 = clean
    rng = np.random.default_rng(0)
    for sigma in (0.005, 0.02, 0.1):
        z = z0 + rng.normal(0, sigma, z0.shape)
        lvl = estimate_noise(times, z)
        assert abs(lvl.pooled / sigma - 1) < 0.03
        assert np.all(np.abs(lvl.std / sigma - 1) < 0.10)
        assert lvl.std.shape == (20, 2) and np.all(lvl.n_differences == 998)
        # Gaussian tails beyond 3.5 σ: 4.65e-4 of 39 920 differences ≈ 19 expected
        assert lvl.homogeneous and lvl.n_clipped < 45


def test_per_station_levels_and_their_reported_error(clean):
    times, z0 = clean
    rng = np.random.default_rng(1)
    sigma = np.linspace(0.01, 0.05, 20)[:, None] * np.array([1.0, 1.5])
    errs = []
    for _ in range(20):  # 20 recordings × 40 channels = 800 independent estimates
        lvl = estimate_noise(times, z0 + rng.normal(size=z0.shape) * sigma)
        assert not lvl.homogeneous  # a factor 5 between stations is detected
        np.testing.assert_array_equal(lvl.std, lvl.per_channel)
        errs.append((lvl.std / sigma - 1) / lvl.relative_error)
    errs = np.concatenate([e.ravel() for e in errs])
    # the reported relative error is the spread of the estimate (800 draws: the sample
    # std of a unit normal is 1 ± 0.025, band ±4 of that)
    assert abs(np.std(errs) - 1) < 0.1
    assert abs(np.mean(errs)) < 0.15


def test_one_percent_outliers_at_fifty_sigma_do_not_inflate_it(clean):
    times, z0 = clean
    rng = np.random.default_rng(2)
    sigma = 0.02
    z = z0 + rng.normal(0, sigma, z0.shape)
    hit = rng.random(z.shape) < 0.01
    z[hit] += 50 * sigma * rng.choice([-1, 1], size=hit.sum())
    lvl = estimate_noise(times, z)
    assert abs(lvl.pooled / sigma - 1) < 0.03
    assert np.all(np.abs(lvl.std / sigma - 1) < 0.10)
    assert lvl.n_clipped >= 0.02 * z.size  # ≈ 3 differences per outlier
    # the non-robust standard deviation of the same differences would be ~5× off
    d = np.diff(z, 2, axis=0) / np.sqrt(6)
    assert np.std(d) > 3 * sigma


def test_nan_gratings_dropped_frames_and_irregular_steps(clean):
    _, z0 = clean
    rng = np.random.default_rng(3)
    times = np.cumsum(rng.uniform(0.005, 0.015, 1000))
    z0 = _clean(times)
    sigma = 0.02
    z = z0 + rng.normal(0, sigma, z0.shape)
    z[rng.random(z.shape[:2]) < 0.1] = np.nan      # 10 % missing gratings
    z[rng.random(1000) < 0.05] = np.nan             # 5 % dropped frames
    lvl = estimate_noise(times, z)
    assert np.all(np.isfinite(lvl.std))
    assert abs(lvl.pooled / sigma - 1) < 0.05
    assert np.all(np.abs(lvl.std / sigma - 1) < 0.10)
    assert np.all(lvl.n_differences < 998)


def test_a_load_that_jumps_and_a_slow_drift_are_not_noise():
    times = np.arange(1000) / 100.0
    z0 = _clean(times)
    z0[500:] *= 1.5                                   # a sudden change of load
    z0 = z0 + 0.3 * np.sin(times / 3.0)[:, None, None]  # slow common drift
    z = z0 + np.random.default_rng(4).normal(0, 0.02, z0.shape)
    assert abs(estimate_noise(times, z).pooled / 0.02 - 1) < 0.05


def test_a_short_recording_falls_back_to_the_pooled_value():
    times = np.arange(12) / 100.0
    z = _clean(times) + np.random.default_rng(5).normal(0, 0.02, (12, 20, 2))
    lvl = estimate_noise(times, z)
    assert np.all(lvl.std == lvl.pooled) and np.all(np.isnan(lvl.per_channel))
    assert np.all(lvl.relative_error == lvl.relative_error.flat[0])
    assert abs(lvl.pooled / 0.02 - 1) < 0.2


@pytest.mark.parametrize("times,z,match", [
    (np.arange(5.0), np.zeros((5, 2, 2)), "at least 30"),
    (np.arange(5.0), np.zeros((4, 2, 2)), "shape"),
    (np.arange(50.0), np.full((50, 2, 2), np.inf), "inf"),
    (np.arange(50.0), np.ones((50, 2, 2)), "zero noise"),
    (np.r_[0.0, 0.0, 1.0], np.zeros((3, 2, 2)), "strictly increasing"),
])
def test_bad_input(times, z, match):
    with pytest.raises(ValueError, match=match):
        estimate_noise(times, z)
