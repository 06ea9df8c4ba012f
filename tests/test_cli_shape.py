"""``fbgfilter estimate --tip-track``: the tip position ± σ per frame beside the force
estimates, equal to fg.shapes on the estimates read back, NaN at a dropped frame."""

import numpy as np
import pytest

import fbgfilter as fg
from fbgfilter import cli, io
from fbgfilter.io.tip_track import TIP_TRACK_COLUMNS

FRAMES = 20


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A simulated curvature recording (moving contact) with frame 5 dropped."""
    folder = tmp_path_factory.mktemp("rec")
    rec, cfg = folder / "sim.csv", folder / "sim.toml"
    assert cli.main(["simulate", "moving-contact", "--out", str(rec), "--frames",
                     str(FRAMES), "--seed", "4"]) == 0
    data = io.read_recording(rec)
    u = np.array(data.data, dtype=float)
    u[5] = np.nan
    dropped = folder / "rec.csv"
    io.write_recording(dropped, data.times, curvature=u)
    return dropped, cfg


def _read(path):
    with open(path, encoding="utf-8") as fh:
        first, header = fh.readline(), fh.readline().strip().split(",")
    return first, header, np.loadtxt(path, delimiter=",", skiprows=2, ndmin=2)


@pytest.mark.parametrize("method", ["snapshot", "ekf"])
def test_tip_track_is_the_shape_of_the_estimates_written(recording, tmp_path, method,
                                                         capsys):
    rec, cfg = recording
    out, tip = tmp_path / "est.csv", tmp_path / "tracks" / "tip.csv"
    assert cli.main(["estimate", str(rec), "--config", str(cfg), "--method", method,
                     "--loads", "point:1", "--out", str(out), "--tip-track", str(tip),
                     "--quiet"]) == 0
    assert f"tip track: {tip}" in capsys.readouterr().out
    first, header, table = _read(tip)
    assert first.startswith("# fbgfilter tip track") and "s = 0.2 m" in first
    assert tuple(header) == TIP_TRACK_COLUMNS
    assert table.shape == (FRAMES, len(TIP_TRACK_COLUMNS))
    # the independent route: the estimates read back, the sensor from the configuration
    series = io.read_estimates(out)
    sensor = io.load_config(cfg).sensor("curvature")
    ref = fg.shapes(sensor, series, [sensor.rod.length])
    np.testing.assert_array_equal(table[:, 0], series.times)
    ok = table[:, -1] == 1
    np.testing.assert_array_equal(ok, ref.valid)
    np.testing.assert_allclose(table[ok, 1:4], ref.positions[ok, -1], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(table[ok, 4:7], ref.std[ok, -1], rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(table[ok, 7], ref.cov[ok, -1, 0, 1], rtol=1e-9, atol=1e-20)
    if method == "snapshot":   # the dropped frame has no estimate, so no shape
        assert not ok[5] and np.all(np.isnan(table[5, 1:10]))
        assert ok.sum() == FRAMES - 1
    else:                      # a tracker predicts through it, less certain there
        assert ok.all()
        assert np.all(table[5, 4:7] > 3 * table[[4, 6], 4:7])
    # a bent rod: the tip is off the axis by millimetres, known to about 0.1 mm
    assert np.all(np.hypot(table[ok, 1], table[ok, 2]) > 1e-3)
    measured = ok.copy()
    measured[5] = False
    assert np.all(table[measured, 4:7] < 2e-4)


def test_tip_track_must_not_overwrite_the_estimates(recording, tmp_path, capsys):
    rec, cfg = recording
    out = tmp_path / "est.csv"
    assert cli.main(["estimate", str(rec), "--config", str(cfg), "--method", "snapshot",
                     "--out", str(out), "--tip-track", str(out), "--quiet"]) == 1
    assert "--tip-track must be another file than --out" in capsys.readouterr().err
    assert not out.exists()                       # refused before any work
