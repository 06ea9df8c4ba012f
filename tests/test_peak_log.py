"""Interrogator peak logs: the instrument's peak map, not the column order, decides which
column is which (grating, core); missing peaks are NaN; the vectorised path and the
row-by-row path give the same numbers; bad logs and maps are refused with the reason."""

from pathlib import Path

import numpy as np
import pytest

import fbgfilter as fg
from fbgfilter import io

ROD = fg.Rod(length=0.2, diameter=1.27e-3, youngs_modulus=83e9)
STATIONS = np.array([0.05, 0.12, 0.19])
FIBER = fg.MulticoreFiber(STATIONS, bragg_wavelength=[[1530.0, 1540.0, 1550.0, 1560.0]] * 3)
SENSOR = fg.Sensor(ROD, fiber=FIBER, noise_pm=1.0)
# interrogator channel c + 1 carries core c; peak j + 1 is grating j
MAP = fg.PeakMap([[f"CH{c + 1}_P{j + 1}" for c in range(4)] for j in range(3)],
                 time_column="Timestamp", time_scale_s=1e-3)
EXAMPLES = Path(__file__).resolve().parent.parent / "docs" / "examples"


def _truth(rng, T=50):
    u = rng.normal(0.0, 2.0, (T, 3, 2))
    return np.arange(T) * 1.0 + 1000.0, FIBER.wavelengths(u)      # ms, (T, 3, 4) nm


def _write_log(path, t_ms, wl, order, extra=None, blank=(), sep=","):
    """A log with the map's columns in ``order`` (a permutation of the (j, c) pairs);
    ``blank`` lists (row, j, c) written as empty cells; ``extra`` adds a column."""
    names = ["Timestamp"] + [MAP.columns[j][c] for j, c in order]
    if extra:
        names.insert(2, extra[0])
    lines = [sep.join(names)]
    for k in range(t_ms.size):
        cells = [repr(float(t_ms[k]))] + [
            "" if (k, j, c) in blank else repr(float(wl[k, j, c])) for j, c in order]
        if extra:
            cells.insert(2, extra[1](k))
        lines.append(sep.join(cells))
    path.write_text("\n".join(lines) + "\n")
    return path


def _pairs(rng):
    pairs = [(j, c) for j in range(3) for c in range(4)]
    return [pairs[i] for i in rng.permutation(len(pairs))]


def test_the_map_not_the_column_order_decides(tmp_path):
    rng = np.random.default_rng(1)
    t, wl = _truth(rng)
    for trial in range(3):
        log = _write_log(tmp_path / f"log{trial}.csv", t, wl, _pairs(rng),
                         extra=("temperature_C", lambda k: "21.5"))
        rec = fg.read_peak_log(log, SENSOR, peak_map=MAP)
        assert rec.level == "wavelength" and rec.sensor is SENSOR
        np.testing.assert_array_equal(rec.data, wl)          # exact: repr round trip
        np.testing.assert_allclose(rec.times, t * 1e-3, rtol=1e-15)
        assert any("temperature_C" in w for w in rec.warnings)


def test_missing_peaks_are_nan_and_an_empty_row_is_a_dropped_frame(tmp_path):
    rng = np.random.default_rng(2)
    t, wl = _truth(rng, T=20)
    order = _pairs(rng)
    blank = {(3, 0, 0), (3, 2, 1), (7, 1, 3)} | {(10, j, c) for j in range(3)
                                                 for c in range(4)}
    first, last = order[0], order[-1]
    blank |= {(4, *first), (5, *last), (6, *first), (6, *last)}   # first / last cells too
    log = _write_log(tmp_path / "log.csv", t, wl, order, blank=blank)
    rec = fg.read_peak_log(log, SENSOR, peak_map=MAP)
    want = wl.copy()
    for k, j, c in blank:
        want[k, j, c] = np.nan
    np.testing.assert_array_equal(rec.data, want)
    assert np.isnan(rec.data[10]).all()
    assert any("1 row(s) without any peak" in w for w in rec.warnings)
    # "nan" written out means the same
    text = log.read_text().replace(",,", ",nan,")
    log.write_text(text)
    np.testing.assert_array_equal(fg.read_peak_log(log, SENSOR, peak_map=MAP).data, want)


def test_fast_and_row_by_row_paths_agree(tmp_path):
    rng = np.random.default_rng(3)
    t, wl = _truth(rng, T=30)
    order = _pairs(rng)
    fast = fg.read_peak_log(_write_log(tmp_path / "a.csv", t, wl, order,
                                       blank={(2, 1, 1)}), SENSOR, peak_map=MAP)
    # comments and blank lines, a text column and ';' separators take the slow path
    p = _write_log(tmp_path / "b.csv", t, wl, order, blank={(2, 1, 1)},
                   extra=("status", lambda k: "OK"), sep=";")
    lines = p.read_text().splitlines()
    lines.insert(5, "# a comment in the middle")
    lines.insert(9, "")
    p.write_text("# header comment\n" + "\n".join(lines) + "\n")
    slow = fg.read_peak_log(p, SENSOR, peak_map=MAP)
    np.testing.assert_array_equal(slow.data, fast.data)
    np.testing.assert_array_equal(slow.times, fast.times)


def test_instrument_file_with_its_peak_map(tmp_path):
    rng = np.random.default_rng(4)
    t, wl = _truth(rng, T=10)
    inst = fg.write_instrument(tmp_path / "inst.toml", SENSOR, peak_map=MAP)
    assert io.read_peak_map(inst) == MAP
    rec = fg.read_peak_log(_write_log(tmp_path / "l.csv", t, wl, _pairs(rng)), inst)
    np.testing.assert_array_equal(rec.data, wl)
    assert rec.sensor.frame_shape == (3, 4)


def test_the_documented_example_reads(tmp_path):
    rec = fg.read_peak_log(EXAMPLES / "peak_log.csv", EXAMPLES / "needle_instrument.toml")
    assert rec.data.shape == (12, 4, 3) and np.isnan(rec.data).sum() == 1
    np.testing.assert_allclose(np.diff(rec.times), 1e-3)
    # the last sample carries the 20 mN tip load (fy 6 mN) of the generator script
    est = fg.estimate_snapshot(rec.sensor, rec.data[-1], "point:1")
    np.testing.assert_allclose(est.mean[1:], [0.02, 0.006], atol=2e-3)


def test_calibration_without_reference_needs_one(tmp_path):
    rng = np.random.default_rng(5)
    t, wl = _truth(rng, T=40)
    u = rng.uniform(-3, 3, (100, 3, 2))
    jig = FIBER.wavelengths(u) - FIBER.bragg_wavelength            # shifts
    cal = fg.calibrate(jig, u, reference=np.zeros((3, 4)), common_mode="mean")
    shifts_sensor = fg.Sensor(ROD, STATIONS, calibration=cal, noise_pm=1.0)
    log = _write_log(tmp_path / "l.csv", t, wl, _pairs(rng))
    with pytest.raises(ValueError, match="give reference="):
        fg.read_peak_log(log, shifts_sensor, peak_map=MAP)
    rec = fg.read_peak_log(log, shifts_sensor, peak_map=MAP,
                           reference=FIBER.bragg_wavelength)
    np.testing.assert_allclose(rec.data, wl - FIBER.bragg_wavelength, atol=1e-12)
    with pytest.raises(ValueError, match="takes wavelengths as they are"):
        fg.read_peak_log(log, SENSOR, peak_map=MAP, reference=FIBER.bragg_wavelength)


def test_bad_maps_are_refused():
    with pytest.raises(ValueError, match="mapped twice"):
        fg.PeakMap([["a", "b"], ["c", "A"]])
    with pytest.raises(ValueError, match="unmapped"):
        fg.PeakMap([["a", "b"], ["c", ""]])
    with pytest.raises(ValueError, match="same number of cores"):
        fg.PeakMap([["a", "b"], ["c"]])
    with pytest.raises(ValueError, match="also the peak column"):
        fg.PeakMap([["a", "b"]], time_column="b")
    with pytest.raises(ValueError, match="time_scale_s"):
        fg.PeakMap([["a", "b"]], time_scale_s=0)
    with pytest.raises(ValueError, match="3 × 4"):
        fg.PeakMap([["a", "b"]]).check_sensor(SENSOR)
    with pytest.raises(ValueError, match="curvature level"):
        MAP.check_sensor(fg.Sensor(ROD, STATIONS, noise_std=0.02))
    with pytest.raises(ValueError, match="needs peak_map"):
        fg.read_peak_log("x.csv", SENSOR)


@pytest.mark.parametrize("edit, message", [
    (lambda s: s.replace("CH2_P3", "CH2_P9"), "names column(s) CH2_P3"),
    (lambda s: s.replace("CH2_P3", "CH1_P1"), "appears twice in the header"),
    (lambda s: s.replace("\n1003.0,", "\n1003.0,1.0,"), "line 5: 14 cells but the header (line 1) "
                                                      "has 13"),
    (lambda s: s.replace("\n1002.0,", "\n1002.0,x"), "line 4, column"),
    (lambda s: s.replace("\n1004.0,", "\n1001.0,"), "line 6: timestamp 1001 after 1003"),
    (lambda s: s.replace("\n1002.0,1", "\n1002.0,1e3*1"), "is not a number"),
    (lambda s: s.split("\n", 1)[0] + "\n", "no data rows"),
])
def test_bad_logs_are_refused_with_line_and_column(tmp_path, edit, message):
    rng = np.random.default_rng(6)
    t, wl = _truth(rng, T=8)
    p = _write_log(tmp_path / "l.csv", t, wl, _pairs(rng))
    p.write_text(edit(p.read_text()))
    with pytest.raises(io.FileFormatError) as err:
        fg.read_peak_log(p, SENSOR, peak_map=MAP)
    assert message in str(err.value) and str(p) in str(err.value)


def test_wavelengths_in_pm_are_refused_with_the_unit_hint(tmp_path):
    rng = np.random.default_rng(7)
    t, wl = _truth(rng, T=5)
    wl = wl.copy()
    wl[2, 1, 1] *= 1e3
    p = _write_log(tmp_path / "l.csv", t, wl, _pairs(rng))
    with pytest.raises(io.FileFormatError, match=r"line 4, column 'CH2_P2'.*looks like pm"):
        fg.read_peak_log(p, SENSOR, peak_map=MAP)
