"""The one recording type, :class:`fbgfilter.Recording`: what the simulators and the CSV
reader return (their round trips are in test_io and test_scenarios)."""

from __future__ import annotations

import numpy as np
import pytest

import fbgfilter as fg

ROD = fg.Rod(length=0.2, diameter=1e-3, youngs_modulus=60e9)
STATIONS = np.array([0.05, 0.1, 0.15])


def _curvature_recording(**kw):
    data = np.arange(4 * 3 * 2, dtype=float).reshape(4, 3, 2)
    return fg.Recording(times=np.arange(4) * 0.01, data=data, level="curvature", **kw)


def test_views_and_shapes():
    sensor = fg.Sensor(ROD, STATIONS, noise_std=[0.02, 0.03])
    rec = _curvature_recording(sensor=sensor)
    assert (rec.n_frames, rec.n_stations, rec.n_channels, rec.n_cores) == (4, 3, 2, None)
    assert rec.rate == pytest.approx(100.0)
    assert rec.curvature is rec.data and rec.measurements.shape == (4, 6)
    np.testing.assert_array_equal(rec.measurements[1], rec.data[1].reshape(-1))
    np.testing.assert_array_equal(rec.stations, STATIONS)
    assert rec.rod is ROD and rec.fiber is None
    np.testing.assert_array_equal(rec.noise_std, np.tile([0.02, 0.03], (3, 1)))  # not uniform
    with pytest.raises(AttributeError, match="no wavelengths"):
        rec.wavelengths
    with pytest.raises(AttributeError, match="noise_std"):
        rec.noise_pm
    assert not rec.data.flags.writeable and not rec.times.flags.writeable


def test_wavelength_recording_and_uniform_noise():
    fiber = fg.MulticoreFiber(STATIONS)
    sensor = fg.Sensor(ROD, fiber=fiber, noise_pm=1.5)
    rec = fg.Recording(times=[0.0, 0.5], data=np.full((2, 3, 4), 1550.0),
                       level="wavelength", sensor=sensor, temperature=[0.0, 0.2])
    assert rec.n_cores == 4 and rec.wavelengths is rec.data and rec.noise_pm == 1.5
    assert rec.fiber is fiber and rec.rate == pytest.approx(2.0)
    np.testing.assert_array_equal(rec.temperature, [0.0, 0.2])
    with pytest.raises(AttributeError, match="no curvature"):
        rec.curvature


def test_truth_names_follow_the_load_model():
    lm = fg.LoadModel.from_spec("point:1", ROD.length)
    rec = _curvature_recording(truth=np.zeros((4, 3)), load_model=lm)
    assert rec.truth_names == lm.names
    named = _curvature_recording(truth=np.zeros((4, 1)), truth_names=["p0.s"])
    assert named.truth_names == ("p0.s",) and named.load_model is None
    with pytest.raises(ValueError, match="differ from the load model"):
        _curvature_recording(truth=np.zeros((4, 3)), load_model=lm, truth_names=["a", "b", "c"])
    with pytest.raises(ValueError, match="without truth"):
        _curvature_recording(truth_names=["p0.s"])
    with pytest.raises(ValueError, match=r"dropped must have shape \(4,\)"):
        _curvature_recording(dropped=np.zeros(3, bool))


def test_with_sensor_checks_the_frames():
    rec = _curvature_recording()
    with pytest.raises(AttributeError, match="no sensor"):
        rec.rod
    sensor = fg.Sensor(ROD, STATIONS, noise_std=0.02)
    attached = rec.with_sensor(sensor)
    assert attached.sensor is sensor and attached.noise == 0.02 and rec.sensor is None
    with pytest.raises(ValueError, match="the sensor's"):
        rec.with_sensor(fg.Sensor(ROD, STATIONS[:2], noise_std=0.02))
    with pytest.raises(ValueError, match="curvature recording with a wavelength-level"):
        rec.with_sensor(fg.Sensor(ROD, fiber=fg.MulticoreFiber(STATIONS), noise_pm=1.0))
    with pytest.raises(TypeError, match="Sensor"):
        rec.with_sensor("rod")
