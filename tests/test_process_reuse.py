"""Reusing a tuned process model: saved with the estimates, read back by fg.read_process."""

import numpy as np
import pytest


def test_tuned_process_round_trips_through_the_estimates_file(tmp_path):
    """A tracker's chosen and tuned process is saved with its estimates; read back with
    fg.read_process it reproduces the run without tuning, and it refuses to be used
    with other loads or another noise."""
    import fbgfilter as fg
    from fbgfilter import io
    from fbgfilter.scenarios import simulate_scenario

    sim = simulate_scenario("moving-contact", rng=np.random.default_rng(4), frames=60,
                            rate=100.0)
    series = fg.track(sim.sensor, sim.times, sim.data, loads=sim.load_model, method="ekf")
    csv, npz = io.write_estimates(tmp_path / "run.csv", series)
    back = io.read_estimates(csv)
    assert back.process.kind == series.process.kind
    np.testing.assert_array_equal(back.process.spectral_density,
                                  series.process.spectral_density)
    proc = fg.read_process(csv, sensor=sim.sensor, loads=sim.load_model)
    again = fg.track(sim.sensor, sim.times, sim.data, loads=sim.load_model, method="ekf",
                     process=proc)
    assert again.tuning is None  # nothing was tuned
    np.testing.assert_allclose(again.mean, series.mean, rtol=1e-12, atol=1e-15)
    with pytest.raises(ValueError, match="tuned for loads point:1"):
        fg.read_process(csv, loads="point:2")
    with pytest.raises(ValueError, match="another measurement noise"):
        fg.read_process(npz, sensor=sim.sensor.with_noise(0.05))
    snap = fg.EstimateSeries(series.times, series.theta, series.cov[:, :3, :3],
                             series.load_model.names, series.load_model)
    io.write_estimates(tmp_path / "snap.csv", snap)
    with pytest.raises(io.FileFormatError, match="holds no process model"):
        fg.read_process(tmp_path / "snap.csv")
    with pytest.raises(FileNotFoundError):
        fg.read_process(tmp_path / "missing.csv")
