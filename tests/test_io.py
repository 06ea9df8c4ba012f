"""File formats (fbgfilter.io): configuration TOML, recording CSV, estimates CSV + NPZ.

Round trips are checked for exact equality; the CSV contents are checked by reading
them back with the standard ``csv`` module (independent of the reader under test);
every kind of bad input is tried and its one-line message checked for the place
(file, section/key or line/column) and the hint.
"""

from __future__ import annotations

import csv
import re
from pathlib import Path

import numpy as np
import pytest

import fbgfilter as fg
from fbgfilter import io

DOCS = Path(__file__).resolve().parents[1] / "docs" / "file-formats.md"

BASE = """\
[rod]
length_m = 0.2
diameter_m = 0.001
youngs_modulus_pa = 60e9

[fiber]
stations_m = [0.05, 0.1, 0.15]
"""


def _doc_blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", DOCS.read_text(encoding="utf-8"), re.S)


def _write(tmp_path: Path, text: str, name: str = "cfg.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def _config_error(path: Path) -> str:
    with pytest.raises(io.ConfigError) as info:
        io.load_config(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(str(path))
    return msg


def _assert_same_config(a: io.Config, b: io.Config) -> None:
    assert a.rod == b.rod
    fa, fb = a.fiber, b.fiber
    np.testing.assert_array_equal(fa.stations, fb.stations)
    # degrees in the file: exact for round degree values, else within an ulp or two
    np.testing.assert_allclose(fa.core_angles, fb.core_angles, rtol=1e-15, atol=0)
    np.testing.assert_array_equal(fa.core_radii, fb.core_radii)
    assert fa.center_core == fb.center_core
    assert fa.angular_offset == pytest.approx(fb.angular_offset, rel=1e-15, abs=0)
    np.testing.assert_array_equal(fa.axis_offset, fb.axis_offset)
    np.testing.assert_array_equal(fa.bragg_wavelength, fb.bragg_wavelength)
    assert fa.gauge_factor == fb.gauge_factor
    assert fa.temperature_sensitivity == fb.temperature_sensitivity
    assert (a.noise_std, a.noise_pm, a.loads, a.method) == \
        (b.noise_std, b.noise_pm, b.loads, b.method)


# =========================================================================== config
def test_default_config_is_the_demo_setup():
    c = io.default_config()
    assert (c.rod.length, c.rod.diameter, c.rod.youngs_modulus) == (0.2, 1e-3, 60e9)
    # EI = E π d⁴ / 64
    assert c.rod.EI == pytest.approx(60e9 * np.pi * 1e-3 ** 4 / 64, rel=1e-14)
    assert c.rod.EI == pytest.approx(2.945e-3, rel=1e-3)
    np.testing.assert_array_equal(c.stations, np.linspace(0.005, 0.195, 20))
    assert c.fiber.n_cores == 4 and c.fiber.center_core
    assert (c.noise_std, c.noise_pm, c.loads, c.method) == (0.02, 1.0, "point:1", "ukf")
    assert c.load_model.names == ("p0.s", "p0.fx", "p0.fy")
    assert c.load_model.length == 0.2


def test_docs_example_config_is_the_default(tmp_path):
    block = _doc_blocks("toml")[0]          # the first TOML example: the default config
    c = io.load_config(_write(tmp_path, block))
    _assert_same_config(c, io.default_config())


def test_default_config_round_trip(tmp_path):
    c = io.default_config()
    path = io.write_config(c, tmp_path / "c.toml")
    _assert_same_config(io.load_config(path), c)
    text = path.read_text()
    assert "n_gratings = 20" in text  # uniform stations written as a table
    assert "core_angles_deg = [0.0, 120.0, 240.0]" in text


def test_full_config_round_trip(tmp_path):
    rod = fg.Rod(length=0.35, diameter=2.1e-3, youngs_modulus=2.0e11, poisson_ratio=0.29,
                 inner_diameter=1.3e-3, precurvature=(0.5, -1.25, 0.0), density=7850.0,
                 gravity=(0.0, -9.81, 0.0), bending_stiffness=0.0123,
                 torsional_stiffness=0.0091)
    stations = np.array([0.01, 0.025, 0.07, 0.2, 0.33])
    lam = 1530.0 + np.arange(5 * 3).reshape(5, 3) * 0.7
    fiber = fg.MulticoreFiber(stations, core_angles=[0.1, 2.2, 4.3],  # rad, not round in °
                              core_radii=[35e-6, 36e-6, 37e-6], center_core=False,
                              angular_offset=np.radians(7.5), axis_offset=(1e-4, -2e-5),
                              bragg_wavelength=lam, gauge_factor=0.8,
                              temperature_sensitivity=6.7e-6)
    c = io.Config(rod=rod, fiber=fiber, noise_std=0.05, noise_pm=2.5,
                  loads="point:1+dist:1", method="ISAM2")
    assert c.method == "isam2"
    path = io.write_config(c, tmp_path / "full.toml")
    back = io.load_config(path)
    _assert_same_config(back, c)
    # and the physics agrees: same wavelengths for the same curvature
    u = np.random.default_rng(3).normal(size=(5, 2))
    np.testing.assert_allclose(back.fiber.wavelengths(u), fiber.wavelengths(u), rtol=1e-15)


def test_per_core_bragg_wavelengths_round_trip(tmp_path):
    fiber = fg.MulticoreFiber([0.05, 0.1], bragg_wavelength=[1540.0, 1545.0, 1550.0, 1555.0])
    c = io.Config(rod=fg.Rod(0.2, 1e-3, 60e9), fiber=fiber)
    path = io.write_config(c, tmp_path / "c.toml")
    assert "bragg_wavelength_nm = [1540.0, 1545.0, 1550.0, 1555.0]" in path.read_text()
    _assert_same_config(io.load_config(path), c)


def test_bending_stiffness_without_youngs_modulus(tmp_path):
    text = BASE.replace("youngs_modulus_pa = 60e9", "bending_stiffness_nm2 = 2.5e-3")
    c = io.load_config(_write(tmp_path, text))
    assert c.rod.EI == 2.5e-3
    # E = EI / I, so GJ = G · 2I = EI / (1 + ν)
    assert c.rod.GJ == pytest.approx(2.5e-3 / 1.33, rel=1e-12)


def test_station_table_and_integers(tmp_path):
    text = BASE.replace("stations_m = [0.05, 0.1, 0.15]",
                        "stations_m = { n_gratings = 5, first_m = 0.01, last_m = 0.19 }")
    text = text.replace("60e9", "60_000_000_000")
    c = io.load_config(_write(tmp_path, text))
    np.testing.assert_array_equal(c.stations, np.linspace(0.01, 0.19, 5))
    assert c.rod.youngs_modulus == 60e9


@pytest.mark.parametrize("edit, where, expect", [
    # unknown keys and sections
    (("length_m", "lenght_m"), "[rod] lenght_m", "did you mean 'length_m'"),
    (("[fiber]", "[fiber]\ncore_angle_deg = [0, 120, 240]"), "[fiber] core_angle_deg",
     "did you mean 'core_angles_deg'"),
    (("[rod]", "[rods]"), "unknown section [rods]", "did you mean [rod]"),
    (("[rod]", "length_m = 0.2\n[rod]"), "top-level key 'length_m'", "section"),
    # missing keys and sections
    (("length_m = 0.2\n", ""), "[rod] length_m", "missing required key"),
    (("youngs_modulus_pa = 60e9\n", ""), "[rod] youngs_modulus_pa", "bending_stiffness_nm2"),
    (("stations_m = [0.05, 0.1, 0.15]\n", ""), "[fiber] stations_m", "missing"),
    (("[fiber]\nstations_m = [0.05, 0.1, 0.15]\n", ""), "missing required section [fiber]",
     ""),
    (("[0.05, 0.1, 0.15]", "{ n_gratings = 3, first_m = 0.05 }"), "[fiber] stations_m",
     "missing key 'last_m'"),
    # wrong types
    (("length_m = 0.2", 'length_m = "0.2"'), "[rod] length_m", "must be a number (in m)"),
    (("length_m = 0.2", "length_m = true"), "[rod] length_m", "must be a number"),
    (("[fiber]", "[fiber]\ncenter_core = 1"), "[fiber] center_core", "true or false"),
    (("[fiber]", "[fiber]\ncore_angles_deg = [0, \"120\", 240]"), "[fiber] core_angles_deg",
     "entry 1 must be a number"),
    (("[fiber]", "[fiber]\naxis_offset_m = [0.0]"), "[fiber] axis_offset_m",
     "list of 2 numbers"),
    (("[rod]", "[estimation]\nloads = 1\n[rod]"), "[estimation] loads", "must be a string"),
    (("[rod]", "[estimation]\nloads = \"pont:1\"\n[rod]"), "[estimation] loads",
     "unknown load kind 'pont'"),
    (("[rod]", "[noise]\ncurvature_std_1_m = [0.02]\n[rod]"), "[noise] curvature_std_1_m",
     "must be a number"),
    # the estimation options
    (("[rod]", "[estimation]\nprocess = \"brownian\"\n[rod]"), "[estimation] process",
     "must be one of auto, random_walk, constant_velocity"),
    (("[rod]", "[estimation]\nprocess_noise = \"lots\"\n[rod]"), "[estimation] process_noise",
     "list of densities"),
    (("[rod]", "[estimation]\nprocess_noise = [1e-6, -1]\n[rod]"),
     "[estimation] process_noise", "non-negative finite"),
    (("[rod]", "[estimation]\nrobust = 0\n[rod]"), "[estimation] robust",
     "positive Huber threshold"),
    (("[rod]", "[estimation]\nrobust = true\n[rod]"), "[estimation] robust",
     "or false (off)"),
    (("[rod]", "[estimation]\ngate = 99.9\n[rod]"), "[estimation] gate", "in (0, 1)"),
    (("[rod]", "[estimation]\nlag_s = -0.1\n[rod]"), "[estimation] lag_s", "positive time in s"),
    (("[rod]", "[estimation]\nlag = 0.1\n[rod]"), "[estimation] lag",
     "did you mean 'lag_s'?"),
    (("[rod]", "[estimation]\ntune_frames = 2.5\n[rod]"), "[estimation] tune_frames",
     "integer >= 3"),
    # unphysical values
    (("diameter_m = 0.001", "diameter_m = -0.001"), "[rod] diameter_m", "positive"),
    (("[rod]", "[rod]\npoisson_ratio = 0.6"), "[rod] poisson_ratio", "(-1, 0.5)"),
    (("[rod]", "[rod]\ninner_diameter_m = 0.002"), "[rod] inner_diameter_m",
     "smaller than diameter_m"),
    (("[0.05, 0.1, 0.15]", "[0.05, 0.15, 0.1]"), "[fiber] stations_m", "strictly increasing"),
    (("[0.05, 0.1, 0.15]", "[0.05, 0.1, 0.25]"), "[fiber] stations_m", "within [0, 0.2] m"),
    (("[rod]", "[noise]\ncurvature_std_1_m = 0\n[rod]"), "[noise] curvature_std_1_m",
     "positive"),
    # wrong units: values off by 1e3 (or 1e6, 1e9) give a hint at the unit
    (("diameter_m = 0.001", "diameter_m = 1.0"), "[rod] diameter_m",
     "was it given in mm (1 mm = 0.001 m)?"),
    (("length_m = 0.2", "length_m = 200"), "[rod] length_m", "mm (200 mm = 0.2 m)"),
    (("youngs_modulus_pa = 60e9", "youngs_modulus_pa = 60"), "[rod] youngs_modulus_pa",
     "GPa (60 GPa = 6e+10 Pa)"),
    (("[rod]", "[rod]\ndensity_kg_m3 = 6.45"), "[rod] density_kg_m3",
     "g/cm³ (6.45 g/cm³ = 6450 kg/m³)"),
    (("[rod]", "[rod]\ngravity_m_s2 = [0, -9810, 0]"), "[rod] gravity_m_s2", "mm/s²"),
    (("[0.05, 0.1, 0.15]", "[50, 100, 150]"), "[fiber] stations_m",
     "mm (150 mm = 0.15 m)"),
    (("[fiber]", "[fiber]\ncore_radius_m = 37.5"), "[fiber] core_radius_m",
     "µm (37.5 µm = 3.75e-05 m)"),
    (("[fiber]", "[fiber]\nbragg_wavelength_nm = 1550000"), "[fiber] bragg_wavelength_nm",
     "pm (1.55e+06 pm = 1550 nm)"),
    (("[fiber]", "[fiber]\ncore_angles_deg = [0, 2.0944, 4.1888]"), "[fiber] core_angles_deg",
     "look like radians"),
    (("[fiber]", "[fiber]\ntemperature_sensitivity_1_k = 10"),
     "[fiber] temperature_sensitivity_1_k", "pm/K"),
    (("[rod]", "[noise]\nwavelength_std_pm = 0.001\n[rod]"), "[noise] wavelength_std_pm",
     "nm (0.001 nm = 1 pm)"),
])
def test_config_errors(tmp_path, edit, where, expect):
    old, new = edit
    assert old in BASE
    msg = _config_error(_write(tmp_path, BASE.replace(old, new, 1)))
    assert where in msg
    assert expect in msg


def test_config_invalid_toml_and_empty_file(tmp_path):
    msg = _config_error(_write(tmp_path, "[rod\nlength_m = 0.2\n"))
    assert "not valid TOML" in msg and "line 1" in msg
    msg = _config_error(_write(tmp_path, ""))
    assert "missing required section [rod]" in msg


def test_config_constructor_checks():
    rod = fg.Rod(0.2, 1e-3, 60e9)
    with pytest.raises(ValueError, match="stations must lie on the rod"):
        io.Config(rod=rod, fiber=fg.MulticoreFiber([0.1, 0.3]))
    with pytest.raises(ValueError, match="noise_std"):
        io.Config(rod=rod, fiber=fg.MulticoreFiber([0.1]), noise_std=0.0)
    with pytest.raises(ValueError, match="unknown load kind"):
        io.Config(rod=rod, fiber=fg.MulticoreFiber([0.1]), loads="beam:1")


def test_config_sensor_is_what_the_cli_used():
    """The Sensor of the default config has the rod, stations and noise the CLI and live
    passed to the estimators before (rod, config.stations, noise_std / fiber, noise_pm,
    a dT state by default), and the R they computed from them."""
    c = io.default_config()
    curv = c.sensor("curvature")
    assert curv.level == "curvature" and curv.rod is c.rod and curv.fiber is None
    np.testing.assert_array_equal(curv.stations, c.stations)
    np.testing.assert_array_equal(curv.noise_std, np.full((20, 2), c.noise_std))
    assert curv.temperature is False and curv.frame_shape == (20, 2)
    model = fg.MeasurementModel(c.rod, c.stations, c.load_model)
    np.testing.assert_array_equal(curv.model(c.loads).noise_cov,
                                  model.noise_covariance(c.noise_std))
    wl = c.sensor("wavelength")
    assert wl.level == "wavelength" and wl.rod is c.rod and wl.fiber is c.fiber
    np.testing.assert_array_equal(wl.noise_pm, np.full((20, 4), c.noise_pm))
    assert wl.temperature is True and wl.frame_shape == (20, 4)  # the CLI's default
    wl_model = fg.MeasurementModel(c.rod, c.stations, c.load_model, fiber=c.fiber,
                                   level="wavelength", temperature=True)
    np.testing.assert_array_equal(wl.model(c.loads).noise_cov,
                                  wl_model.noise_covariance(c.noise_pm))
    assert c.sensor("wavelength", temperature=False).temperature is False  # --no-temperature
    with pytest.raises(ValueError, match="level must be"):
        c.sensor("strain")


def test_config_temperature_key(tmp_path):
    c = io.default_config()
    text = io.write_config(c, tmp_path / "d.toml").read_text()
    assert c.temperature is None and "\ntemperature =" not in text  # the default: no key
    off = io.Config(rod=c.rod, fiber=c.fiber, temperature=False)
    back = io.load_config(io.write_config(off, tmp_path / "off.toml"))
    assert back.temperature is False
    assert back.sensor("wavelength").temperature is False
    assert back.sensor("wavelength", temperature=True).temperature is True
    assert back.sensor("curvature").temperature is False  # no dT at curvature level
    text = (tmp_path / "off.toml").read_text().replace("temperature = false",
                                                       'temperature = "no"')
    with pytest.raises(io.ConfigError, match=r"\[estimation\] temperature: must be true or "
                                             r"false, got the string 'no'"):
        io.load_config(_write(tmp_path, text, "bad.toml"))


def test_config_estimation_options_round_trip(tmp_path):
    """The estimation options: absent (None) by default and not written; set, they are
    written and read back as given (False switches robust and gate off)."""
    c = io.default_config()
    text = io.write_config(c, tmp_path / "d.toml").read_text()
    assert all(getattr(c, name) is None for name in io.config.ESTIMATION_OPTIONS)
    for key in ("process", "process_noise", "robust", "gate", "lag_s", "tune_frames"):
        assert f"\n{key} =" not in text
    for opts in (dict(process="constant_velocity", process_noise=(1e-6, 2e-3, 2e-3),
                      robust=1.345, gate=0.99, lag=0.25, tune_frames=120),
                 dict(process="auto", process_noise="rod", robust=False, gate=False)):
        given = io.Config(rod=c.rod, fiber=c.fiber, **opts)
        back = io.load_config(io.write_config(given, tmp_path / "o.toml"))
        assert {k: getattr(back, k) for k in opts} == opts
    with pytest.raises(ValueError, match="gate: must be a gate probability"):
        io.Config(rod=c.rod, fiber=c.fiber, gate=2.0)


def test_section_readers_serve_a_second_reader(tmp_path):
    """The [rod], [fiber] and [noise] readers take a parsed table and a source name, as
    an instrument-file reader would call them."""
    path = io.write_config(io.default_config(), tmp_path / "c.toml")
    import tomllib

    doc = tomllib.loads(path.read_text())
    rod = io.read_rod_section(doc["rod"], "instrument.toml")
    fiber = io.read_fiber_section(doc["fiber"], rod, "instrument.toml")
    c = io.load_config(path)
    assert rod.EI == c.rod.EI and rod.length == c.rod.length
    np.testing.assert_array_equal(fiber.stations, c.fiber.stations)
    assert io.read_noise_section(doc["noise"], "instrument.toml") == (0.02, 1.0)
    assert io.read_noise_section({}, "instrument.toml") == (0.02, 1.0)
    with pytest.raises(io.ConfigError, match=r"^instrument.toml: \[rod\] lenght_m: unknown"):
        io.read_rod_section({"lenght_m": 0.2}, "instrument.toml")


# =========================================================================== recordings
def _csv_rows(path: Path) -> list[list[str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return [r for r in csv.reader(fh) if r and not r[0].startswith("#")]


def _curvature_recording(rng, T=6, M=4):
    times = 0.01 * np.arange(T) + 0.5
    u = rng.normal(scale=5.0, size=(T, M, 2))
    u[2, 1, 0] = np.nan
    u[4, 3, :] = np.nan
    truth = rng.normal(size=(T, 3))
    return times, u, truth


def test_curvature_recording_round_trip(tmp_path):
    times, u, truth = _curvature_recording(np.random.default_rng(0))
    names = ("p0.s", "p0.fx", "p0.fy")
    path = io.write_recording(tmp_path / "r.csv", times, curvature=u, truth=truth,
                              truth_names=names)
    rows = _csv_rows(path)
    assert rows[0] == ["t", "u1_0", "u2_0", "u1_1", "u2_1", "u1_2", "u2_2", "u1_3", "u2_3",
                       "true_p0.s", "true_p0.fx", "true_p0.fy"]
    assert rows[3][3] == "nan"  # u1 of station 1 at frame 2
    rec = io.read_recording(path)
    assert rec.level == "curvature" and rec.n_stations == 4 and rec.n_cores is None
    np.testing.assert_array_equal(rec.times, times)
    np.testing.assert_array_equal(rec.data, u)  # NaN positions equal too
    np.testing.assert_array_equal(rec.truth, truth)
    assert rec.truth_names == names
    assert len(rec.warnings) == 1 and "3 empty or nan" in rec.warnings[0]
    # measurement layout: station-major (u1_0, u2_0, u1_1, ...)
    assert rec.measurements.shape == (6, 8)
    np.testing.assert_array_equal(rec.measurements[:, 2], u[:, 1, 0])
    np.testing.assert_array_equal(rec.measurements[:, 7], u[:, 3, 1])


def test_wavelength_recording_round_trip(tmp_path):
    fiber = io.default_config().fiber
    rng = np.random.default_rng(1)
    u = rng.normal(scale=10.0, size=(5, fiber.n_stations, 2))
    wl = fiber.wavelengths(u)
    wl[1, 7, 2] = np.nan
    times = np.linspace(0.0, 0.4, 5)
    path = io.write_recording(tmp_path / "w.csv", times, wavelengths=wl)
    header = _csv_rows(path)[0]
    assert header[:6] == ["t", "wl_0_0", "wl_0_1", "wl_0_2", "wl_0_3", "wl_1_0"]
    rec = io.read_recording(path)
    assert rec.level == "wavelength"
    assert (rec.n_stations, rec.n_cores) == (20, 4)
    np.testing.assert_array_equal(rec.data, wl)
    assert rec.truth is None and rec.truth_names == ()
    assert rec.measurements.shape == (5, 80)
    np.testing.assert_array_equal(rec.measurements[:, 4 * 7 + 2], wl[:, 7, 2])


def test_docs_example_recordings(tmp_path):
    blocks = [b for b in _doc_blocks("text") if b.lstrip("#").lstrip().startswith(
        ("t,", "fbgfilter recording"))]
    curv = io.read_recording(_write(tmp_path, blocks[0], "c.csv"))
    assert curv.data.shape == (3, 3, 2) and np.isnan(curv.data[1, 1, 0])
    wave = io.read_recording(_write(tmp_path, blocks[1], "w.csv"))
    assert wave.data.shape == (2, 2, 4) and np.isnan(wave.data[1, 1, 2])


def test_column_order_extra_columns_and_dialect(tmp_path):
    times, u, truth = _curvature_recording(np.random.default_rng(2))
    path = io.write_recording(tmp_path / "r.csv", times, curvature=u, truth=truth,
                              truth_names=("p0.s", "p0.fx", "p0.fy"))
    rows = _csv_rows(path)
    perm = np.random.default_rng(3).permutation(len(rows[0]))
    shuffled = [[r[j] for j in perm] + [f"status{i}", ""] for i, r in enumerate(rows)]
    shuffled[0][-2:] = ["Status", "temperature_C"]
    shuffled[0] = [h.upper() if h.startswith("u") else h for h in shuffled[0]]
    text = "\ufeff# exported by an interrogator\n\n" + "\n".join(
        ";".join(r) for r in shuffled) + "\n"
    rec = io.read_recording(_write(tmp_path, text, "s.csv"))
    np.testing.assert_array_equal(rec.times, times)
    np.testing.assert_array_equal(rec.data, u)
    np.testing.assert_array_equal(rec.truth[:, [rec.truth_names.index(n) for n in
                                                ("p0.s", "p0.fx", "p0.fy")]], truth)
    ignored = [w for w in rec.warnings if w.startswith("ignored")]
    assert len(ignored) == 1 and "Status" in ignored[0] and "temperature_C" in ignored[0]


def test_time_alias_and_empty_cells(tmp_path):
    text = "time,u2_0,u1_0,u1_1,u2_1\n0,1,2,,4\n0.5,1.5, ,3,nan\n"
    rec = io.read_recording(_write(tmp_path, text, "r.csv"))
    np.testing.assert_array_equal(rec.times, [0.0, 0.5])
    np.testing.assert_array_equal(rec.data, [[[2, 1], [np.nan, 4]], [[np.nan, 1.5],
                                                                       [3, np.nan]]])
    assert "3 empty or nan curvature cell(s) in 2 row(s)" in rec.warnings[0]


def test_expected_counts(tmp_path):
    text = "t,u1_0,u2_0,u1_1,u2_1\n0,1,2,3,4\n"
    p = _write(tmp_path, text, "r.csv")
    rec = io.read_recording(p, n_stations=1)
    assert rec.data.shape == (1, 1, 2)
    assert "u1_1" in rec.warnings[0] and "ignored 2 column(s)" in rec.warnings[0]
    with pytest.raises(io.FileFormatError, match=r"missing curvature column\(s\) u1_2, u2_2"):
        io.read_recording(p, n_stations=3)
    w = _write(tmp_path, "t,wl_0_0,wl_0_1,wl_0_2\n0,1550,1550.1,1549.9\n", "w.csv")
    with pytest.raises(io.FileFormatError, match=r"missing wavelength column\(s\) wl_0_3"):
        io.read_recording(w, n_cores=4)
    assert io.read_recording(w, n_cores=2).data.shape == (1, 1, 2)
    both = _write(tmp_path, "t,u1_0,u2_0,wl_0_0\n0,1,2,1550\n", "b.csv")
    with pytest.raises(io.FileFormatError, match="both curvature"):
        io.read_recording(both)
    assert io.read_recording(both, level="curvature").data.shape == (1, 1, 2)
    assert io.read_recording(both, level="wavelength").data.shape == (1, 1, 1)


def _recording_error(tmp_path: Path, text: str) -> str:
    p = _write(tmp_path, text, "bad.csv")
    with pytest.raises(io.FileFormatError) as info:
        io.read_recording(p)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(str(p))
    return msg


@pytest.mark.parametrize("text, expect", [
    ("", "the file is empty"),
    ("\n  \n# only a comment\n", "the file is empty"),
    ("t,u1_0,u2_0\n", "header but no data rows"),
    ("t,u1_0,u2_0\n# a comment\n\n", "header but no data rows"),
    ("t,u1_0\n0,1\n", "missing curvature column(s) u2_0"),
    ("t,u1_0,u2_0,u1_2,u2_2\n0,1,2,3,4\n", "missing curvature column(s) u1_1, u2_1"),
    ("t,u1_0,u2-0\n0,1,2\n", "missing curvature column(s) u2_0 (expected 1 stations); "
                             "unrecognised columns: u2-0"),
    ("t,k1_0,k2_0\n0,1,2\n", "no measurement columns"),
    ("s,u1_0,u2_0\n0,1,2\n", "missing time column 't'"),
    ("t,u1_0,u2_0,U1_0\n0,1,2,3\n", "duplicate column 'U1_0' (columns 2 and 4)"),
    ("t,u1_0,u2_0,u1_00\n0,1,2,3\n", "same curvature component"),
    ("t,u1_0,u2_0\n0,1,2\n0.1,1,2\n0.1,1,2\n",
     "line 4 (data row 3): duplicate timestamp 0.1 s"),
    ("t,u1_0,u2_0\n0,1,2\n\n0.2,1,2\n0.1,1,2\n",
     "line 5 (data row 3): timestamp goes backwards: 0.1 s after 0.2 s on line 4"),
    ("t,u1_0,u2_0\n0,1,2\n,1,2\n", "line 3 (data row 2): the time cell is empty"),
    ("t,u1_0,u2_0\n0,1,2\n0.1,1,x\n", "line 3, column 'u2_0': 'x' is not a number"),
    ("t,u1_0,u2_0\n0,1,2\n0.1,1\n", "line 3: 2 cells but the header (line 1) has 3"),
    ("t,u1_0,u2_0\n0,1,inf\n", "line 2, column 'u2_0': infinite value"),
    ("t,u1_0,u2_0\n0,1,2\n0.1,-2e4,2\n", "line 3, column 'u1_0': curvature -20000 1/m is "
                                         "implausible"),
    ("t,wl_0_0,wl_0_1\n0,1550000,1550100\n", "it looks like pm"),
    ("t,wl_0_0,wl_0_1\n0,1550,1550.1\n0.1,1.55,1.5501\n",
     "line 3, column 'wl_0_0': wavelength 1.55 nm is outside the plausible range 800-1700 "
     "nm; it looks like µm"),
    ("t,wl_0_0,wl_0_1\n0,1550,500\n", "outside the plausible range 800-1700 nm"),
])
def test_recording_errors(tmp_path, text, expect):
    assert expect in _recording_error(tmp_path, text)


def test_classify_columns():
    cols = io.classify_columns([" T ", "U2_1", "u1_0", "wl_3_2", "true_p0.fx", "u2_0",
                                "Time", "u3_0", "u1-1", "wl_0", "true_", "", "WL_0_10"])
    assert cols.time == 0
    assert dict(cols.curvature) == {(1, 1): 1, (0, 0): 2, (0, 1): 5}
    assert dict(cols.wavelength) == {(3, 2): 3, (0, 10): 12}
    assert dict(cols.truth) == {"p0.fx": 4}
    # a second time column, malformed names and an empty name are other columns
    assert cols.other == (6, 7, 8, 9, 10, 11)
    every = sorted([cols.time, *cols.curvature.values(), *cols.wavelength.values(),
                    *cols.truth.values(), *cols.other])
    assert every == list(range(13))  # each column has exactly one role
    with pytest.raises(TypeError):
        cols.curvature[(5, 0)] = 1  # read-only
    assert io.classify_columns(["a", "b"]).time is None


@pytest.mark.parametrize("names, fragment", [
    (["t", "u1_0", "U1_0"], "duplicate column 'U1_0' (columns 2 and 3)"),
    (["t", "u1_0", "u1_00"], "columns 'u1_0' and 'u1_00' are the same curvature component"),
    (["t", "wl_1_2", "wl_01_2"], "columns 'wl_1_2' and 'wl_01_2' are the same grating and "
                                 "core"),
    (["t", "true_a", "TRUE_A"], "duplicate column 'TRUE_A'"),
])
def test_classify_columns_rejects_ambiguous_names(tmp_path, names, fragment):
    with pytest.raises(ValueError) as info:
        io.classify_columns(names)
    assert fragment in str(info.value)
    # the recording reader reports the same, after the file name
    row = ",".join(["0"] + ["1550"] * (len(names) - 1))
    assert fragment in _recording_error(tmp_path, ",".join(names) + "\n" + row + "\n")


def test_write_recording_checks(tmp_path):
    p = tmp_path / "r.csv"
    u = np.zeros((3, 2, 2))
    with pytest.raises(ValueError, match="strictly increasing"):
        io.write_recording(p, [0.0, 0.2, 0.1], curvature=u)
    with pytest.raises(ValueError, match=r"curvature must have shape \(3, M, 2\)"):
        io.write_recording(p, [0.0, 0.1, 0.2], curvature=np.zeros((3, 2, 3)))
    with pytest.raises(ValueError, match="curvature .* or wavelengths"):
        io.write_recording(p, [0.0, 0.1, 0.2])
    with pytest.raises(ValueError, match="together"):
        io.write_recording(p, [0.0, 0.1, 0.2], curvature=u, truth=np.zeros((3, 1)))
    with pytest.raises(ValueError, match="truth must have shape"):
        io.write_recording(p, [0.0, 0.1, 0.2], curvature=u, truth=np.zeros((3, 2)),
                           truth_names=["a"])
    with pytest.raises(ValueError, match="inf"):
        io.write_recording(p, [0.0, 0.1, 0.2], curvature=np.full((3, 2, 2), np.inf))
    assert not p.exists()


@pytest.mark.parametrize("level", ["curvature", "wavelength"])
def test_simulated_recording_round_trip(tmp_path, level):
    """One Recording type: simulate -> write_recording -> read_recording gives the same
    frames and truth, attributed to the same sensor."""
    from fbgfilter.scenarios import simulate_scenario

    sim = simulate_scenario("two-point", rng=np.random.default_rng(4), frames=6,
                            level=level, missing=0.1)
    assert isinstance(sim, fg.Recording)
    path = io.write_recording(tmp_path / "r.csv", sim)
    back = io.read_recording(path, sensor=sim.sensor)
    assert isinstance(back, fg.Recording) and back.level == sim.level == level
    assert back.sensor is sim.sensor
    np.testing.assert_array_equal(back.times, sim.times)
    np.testing.assert_array_equal(back.data, sim.data)
    np.testing.assert_array_equal(back.measurements, sim.measurements)
    np.testing.assert_array_equal(back.truth, sim.truth)
    assert back.truth_names == sim.load_model.names
    assert back.dropped is None and back.outlier is None  # not known from a file
    plain = io.read_recording(path)
    assert plain.sensor is None and plain.n_stations == sim.n_stations
    np.testing.assert_array_equal(plain.data, sim.data)
    with pytest.raises(AttributeError, match="no sensor"):
        plain.stations
    with pytest.raises(ValueError, match="nothing else"):
        io.write_recording(tmp_path / "x.csv", sim, truth=sim.truth)
    with pytest.raises(ValueError, match="not both"):
        io.read_recording(path, n_stations=20, sensor=sim.sensor)


# =========================================================================== estimates
def _series(rng, spec="point:1+dist:1", extra=("dT",), T=5):
    lm = fg.LoadModel.from_spec(spec, 0.2)
    names = lm.names + tuple(extra)
    n = len(names)
    a = rng.normal(size=(T, n, n))
    cov = a @ a.transpose(0, 2, 1) * 1e-4 + 1e-6 * np.eye(n)
    mean = rng.normal(scale=0.3, size=(T, n))
    for k, i in enumerate(lm.location_index()):
        mean[:, i] = 0.05 + 0.1 * k
    if lm.n_loads:
        mean[0, lm.location_index()[0]] = 0.001      # interval clipped at the base
    if lm.n_dist:
        mean[:, lm.location_index()[-1] + 1] = 0.03   # widths
    nis = rng.chisquare(2, size=T)
    nis[0] = np.nan
    return fg.EstimateSeries(0.02 * np.arange(T), mean, cov, names, lm, nis=nis,
                             log_likelihood=-12.5, rejected=[False, True, False, False, True])


def test_estimates_round_trip(tmp_path):
    s = _series(np.random.default_rng(4))
    csv_path, npz_path = io.write_estimates(tmp_path / "est.csv", s)
    assert npz_path == tmp_path / "est.npz" and npz_path.exists()
    for p in (csv_path, npz_path):
        back = io.read_estimates(p)
        np.testing.assert_array_equal(back.times, s.times)
        np.testing.assert_array_equal(back.mean, s.mean)
        np.testing.assert_array_equal(back.cov, s.cov)
        np.testing.assert_array_equal(back.nis, s.nis)
        np.testing.assert_array_equal(back.rejected, s.rejected)
        assert back.names == s.names
        assert back.load_model == s.load_model
        assert back.log_likelihood == s.log_likelihood


def test_estimates_csv_columns_and_intervals(tmp_path):
    s = _series(np.random.default_rng(5))
    csv_path, _ = io.write_estimates(tmp_path / "est.csv", s)
    rows = _csv_rows(csv_path)
    header = rows[0]
    names = s.names
    expected = ["t"] + [c for n in names for c in (n, f"{n}_std")]
    for k in range(2):
        expected += [f"load{k}_{q}{b}" for q in ("magnitude", "location")
                     for b in ("", "_lo95", "_hi95")]
    assert header == expected + ["nis", "rejected"]
    cols = {h: np.array([float(r[j]) for r in rows[1:]]) for j, h in enumerate(header)}
    np.testing.assert_array_equal(cols["t"], s.times)
    np.testing.assert_array_equal(cols["rejected"], [0, 1, 0, 0, 1])
    for i, n in enumerate(names):
        np.testing.assert_array_equal(cols[n], s.mean[:, i])
        np.testing.assert_allclose(cols[f"{n}_std"], np.sqrt(s.cov[:, i, i]), rtol=1e-15)

    # point load: |(fx, fy)|, its std by the delta method with a finite-difference gradient
    fx, fy = s.mean[:, 1], s.mean[:, 2]
    mag = np.hypot(fx, fy)
    np.testing.assert_allclose(cols["load0_magnitude"], mag, rtol=1e-14)
    # distributed load: its resultant |(fx, fy)|
    np.testing.assert_allclose(cols["load1_magnitude"],
                               np.hypot(s.mean[:, 5], s.mean[:, 6]), rtol=1e-14)
    for t in range(len(s)):
        h = 1e-7
        grad = np.zeros(len(names))
        for j in (1, 2):
            e = np.zeros(len(names))
            e[j] = h
            grad[j] = (np.hypot(*(s.mean[t] + e)[1:3]) - np.hypot(*(s.mean[t] - e)[1:3])) / (2 * h)
        sd = np.sqrt(grad @ s.cov[t] @ grad)
        lo = max(mag[t] - 1.959964 * sd, 0.0)
        assert cols["load0_magnitude_lo95"][t] == pytest.approx(lo, rel=1e-6, abs=1e-12)
        assert cols["load0_magnitude_hi95"][t] == pytest.approx(mag[t] + 1.959964 * sd,
                                                                rel=1e-6)
    # location: s ± 1.96 σ_s, clipped to [0, L]
    sd_s = np.sqrt(s.cov[:, 0, 0])
    np.testing.assert_allclose(cols["load0_location"], s.mean[:, 0])
    np.testing.assert_allclose(cols["load0_location_lo95"],
                               np.clip(s.mean[:, 0] - 1.959964 * sd_s, 0, 0.2), rtol=1e-6)
    np.testing.assert_allclose(cols["load0_location_hi95"],
                               np.clip(s.mean[:, 0] + 1.959964 * sd_s, 0, 0.2), rtol=1e-6)
    assert cols["load0_location_lo95"][0] == 0.0
    assert np.isnan(cols["nis"][0])
    np.testing.assert_array_equal(cols["nis"][1:], s.nis[1:])


def test_estimates_without_loads_and_with_rates(tmp_path):
    s = _series(np.random.default_rng(6), spec="none", extra=("dT", "dT.rate"))
    csv_path, _ = io.write_estimates(tmp_path / "e.csv", s)
    assert _csv_rows(csv_path)[0] == ["t", "dT", "dT_std", "dT.rate", "dT.rate_std", "nis",
                                      "rejected"]
    back = io.read_estimates(csv_path)
    assert back.load_model.n_loads == 0 and back.names == ("dT", "dT.rate")


def test_estimates_errors(tmp_path):
    s = _series(np.random.default_rng(7))
    with pytest.raises(ValueError, match="must be the CSV file"):
        io.write_estimates(tmp_path / "e.npz", s)
    with pytest.raises(ValueError, match="EstimateSeries"):
        io.write_estimates(tmp_path / "e.csv", s.mean)
    with pytest.raises(FileNotFoundError, match="needs the .npz"):
        io.read_estimates(tmp_path / "nothing.csv")
    np.savez(tmp_path / "other.npz", times=s.times)
    with pytest.raises(io.FileFormatError, match="not an fbgfilter estimates file"):
        io.read_estimates(tmp_path / "other.csv")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(io.FileFormatError, match="not a readable .npz"):
        io.read_estimates(tmp_path / "junk.npz")


def test_one_estimate_row_writer_for_files_and_live(tmp_path):
    """live.format_estimate of an estimate is the line write_estimates writes for it
    (two loads, a dT state, a rejected frame without a NIS)."""
    from fbgfilter import live

    series = _series(np.random.default_rng(7), spec="point:1+dist:1", extra=("dT",))
    series = fg.EstimateSeries(series.times, series.mean, series.cov, series.names,
                               series.load_model, nis=[1.5, np.nan, 0.2, 3.0, 2.0],
                               rejected=[False, True, False, False, True])
    csv_path, _ = io.write_estimates(tmp_path / "e.csv", series)
    lines = [ln for ln in csv_path.read_text().splitlines() if not ln.startswith("#")]
    assert lines[0] == ",".join(io.estimate_columns(series.names, series.load_model))
    for k, line in enumerate(lines[1:]):
        e = series[k]
        e = fg.Estimate(e.mean, e.cov, e.names, e.load_model, e.time,
                        diagnostics={"nis": series.nis[k], "rejected": series.rejected[k]})
        assert live.format_estimate(e) == line


def test_single_estimate_row_equals_the_rows_of_a_series():
    """``estimate_row`` (one frame, on scalars: the stream's) gives the numbers of
    ``estimate_rows`` (arrays: the file's) — point, axial and distributed loads, a zero
    force, intervals clipped at 0 and at the rod's ends, an absent load (NaN) of a
    changing set with its hypothesis probabilities."""
    from fbgfilter.io.estimates import estimate_row, estimate_rows, format_estimate_row
    rng = np.random.default_rng(3)
    lm = fg.LoadModel(0.2, 2, 1, axial=False)
    lmz = fg.LoadModel(0.2, 1, 0, axial=True)
    cases = []
    for model in (lm, lmz):
        n = model.n_params + 1  # one extra state entry (e.g. dT)
        A = rng.standard_normal((n, n))
        P = A @ A.T * 1e-4
        x = rng.standard_normal(n) * 0.05
        x[model.location_index()] = [0.001, 0.199, 0.1][: model.n_loads]  # near the ends
        cases.append((model, x, P, None, None))
        x0 = x.copy()
        x0[model.force_index()[0]] = 0.0  # no force: no direction
        cases.append((model, x0, P, None, None))
    xa, Pa = cases[0][1].copy(), cases[0][2].copy()
    absent = np.r_[lm.point_blocks[1].index]
    xa[absent] = np.nan
    Pa[absent, :] = np.nan
    Pa[:, absent] = np.nan
    cases.append((lm, xa, Pa, 2, [0.1, 0.2, 0.7]))
    for model, x, P, n_loads, probs in cases:
        ref = estimate_rows([1.25], x[None], P[None], [3.5], [True], model,
                            n_loads=None if n_loads is None else [n_loads],
                            hypothesis_probabilities=None if probs is None else [probs])[0]
        row = estimate_row(1.25, x, P, 3.5, True, model, n_loads=n_loads,
                           hypothesis_probabilities=probs)
        np.testing.assert_allclose(row, ref, rtol=1e-13, atol=0, equal_nan=True)
        assert format_estimate_row(row).count(",") == ref.size - 1
    with pytest.raises(ValueError, match="together"):
        estimate_row(0.0, cases[0][1], cases[0][2], 1.0, False, lm, n_loads=1)
