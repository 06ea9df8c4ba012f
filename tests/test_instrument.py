"""Instrument files: write → read gives the same Sensor (rod, stations, fiber or
calibration with its covariance, noise) and the same model output; self-contradictory
files are refused with a message saying what contradicts; a configuration points at or
embeds an instrument; and the calibration fitted on simulated jig data recovers the true
matrices within its reported uncertainty (seeded Monte Carlo)."""

import json
from dataclasses import replace

import numpy as np
import pytest
from scipy import stats

import fbgfilter as fg
from fbgfilter import io

ROD = fg.Rod(length=0.2, diameter=1.27e-3, youngs_modulus=83e9, poisson_ratio=0.33,
             inner_diameter=0.3e-3, precurvature=(0.0, 0.5, 0.0))
STATIONS = np.array([0.031, 0.087, 0.152, 0.191])          # irregular, 4 active areas


def _fiber():
    lam = 1545.0 + np.arange(16.0).reshape(4, 4) * 0.37
    return fg.MulticoreFiber(STATIONS, core_angles=np.radians([0.0, 118.0, 243.0]),
                             core_radii=[37e-6, 38e-6, 36.5e-6], angular_offset=0.1,
                             axis_offset=(1e-6, -2e-6), bragg_wavelength=lam,
                             gauge_factor=0.79, temperature_sensitivity=6.6e-6)


def _jig(fiber, rng, frames=200, noise_nm=1e-3, span=3.0):
    u = rng.uniform(-span, span, (frames, fiber.n_stations, 2))
    wl = fiber.wavelengths(u) + rng.normal(0.0, noise_nm, (frames, fiber.n_stations,
                                                           fiber.n_cores))
    return wl, u


def _same_arrays(a, b):
    if a is None or b is None:
        assert a is None and b is None
    elif isinstance(a, str):
        assert a == b
    else:
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def _assert_same_sensor(a: fg.Sensor, b: fg.Sensor):
    assert a.rod == b.rod
    np.testing.assert_array_equal(a.stations, b.stations)
    assert a.level == b.level and a.temperature == b.temperature
    _same_arrays(a.noise_std, b.noise_std)
    _same_arrays(a.noise_pm, b.noise_pm)
    assert (a.fiber is None) == (b.fiber is None)
    if a.fiber is not None:
        for name in ("core_radii", "axis_offset", "bragg_wavelength"):
            np.testing.assert_array_equal(getattr(a.fiber, name), getattr(b.fiber, name))
        # angles are written in degrees: exact up to an ulp
        np.testing.assert_allclose(a.fiber.core_angles, b.fiber.core_angles, rtol=1e-15)
        assert a.fiber.angular_offset == pytest.approx(b.fiber.angular_offset, rel=1e-15)
        assert a.fiber.center_core == b.fiber.center_core
        assert a.fiber.gauge_factor == b.fiber.gauge_factor
        assert a.fiber.temperature_sensitivity == b.fiber.temperature_sensitivity
    assert (a.calibration is None) == (b.calibration is None)
    if a.calibration is not None:
        for name in ("gain", "offset", "reference", "residual_std", "parameter_cov"):
            _same_arrays(getattr(a.calibration, name), getattr(b.calibration, name))


def _same_model_output(a: fg.Sensor, b: fg.Sensor):
    ma, mb = a.model("point:1"), b.model("point:1")
    theta = np.array([0.17, 0.02, -0.015] + ([0.5] if a.temperature else []))
    np.testing.assert_allclose(ma.h(theta), mb.h(theta), rtol=1e-13, atol=1e-12)
    np.testing.assert_allclose(a.noise_cov(), b.noise_cov(), rtol=1e-13)


# ----------------------------------------------------------------------------- round trip
def test_round_trip_fiber_instrument(tmp_path):
    noise = np.linspace(0.8, 1.6, 16).reshape(4, 4)          # per grating and core, pm
    s = fg.Sensor(ROD, fiber=_fiber(), noise_pm=noise, temperature=False)
    path = fg.write_instrument(tmp_path / "mcf.toml", s, name="MCF needle 4AA")
    back = fg.read_instrument(path)
    _assert_same_sensor(s, back)
    _same_model_output(s, back)
    wl = _fiber().wavelengths(np.full((4, 2), 0.7)) + 0.01
    a, b = s.curvature_from_wavelengths(wl), back.curvature_from_wavelengths(wl)
    np.testing.assert_allclose(a.curvature, b.curvature, rtol=1e-12)
    np.testing.assert_allclose(a.covariance, b.covariance, rtol=1e-12)


def test_round_trip_calibrated_instrument_with_covariance(tmp_path):
    rng = np.random.default_rng(11)
    fiber = _fiber()
    wl, u = _jig(fiber, rng)
    cal = fg.calibrate(wl, u, common_mode="mean", noise_pm=1.0)
    assert cal.parameter_cov is not None and np.isfinite(cal.parameter_cov).all()
    s = fg.Sensor(ROD, STATIONS, calibration=cal, noise_pm=[1.0, 1.1, 0.9, 1.2])
    path = fg.write_instrument(tmp_path / "cal.toml", s)
    back = fg.read_instrument(path)
    _assert_same_sensor(s, back)
    _same_model_output(s, back)
    z = wl[3]
    np.testing.assert_array_equal(s.model_measurements(z), back.model_measurements(z))


def test_round_trip_curvature_level_and_unknown_or_auto_noise(tmp_path):
    for noise in (np.array([[0.02, 0.03]] * 4), "auto", None):
        s = fg.Sensor(ROD, STATIONS, noise_std=noise)
        back = fg.read_instrument(fg.write_instrument(tmp_path / "c.toml", s))
        _assert_same_sensor(s, back)
    s = fg.Sensor(ROD, STATIONS, noise_std=0.02)
    _same_model_output(s, fg.read_instrument(fg.write_instrument(tmp_path / "c.toml", s)))


def test_a_configuration_is_an_instrument_file_with_a_fiber(tmp_path):
    cfg = io.default_config()
    path = io.write_config(cfg, tmp_path / "cfg.toml")
    # the configuration's [noise] has both levels: the instrument takes its level's;
    # [estimation] is not part of the instrument
    s = fg.read_instrument(path)
    assert s.level == "wavelength" and s.fiber.n_stations == 20
    np.testing.assert_array_equal(s.noise_pm, np.full((20, 4), cfg.noise_pm))
    _same_model_output(s, cfg.sensor("wavelength"))


# ----------------------------------------------------------------------------- json dispatch
def test_json_path_dispatches_to_the_needle_reader(tmp_path):
    doc = {"serial number": "T", "length": 200.0, "diameter": 1.27, "Emod": 83000,
           "pratio": 0.33, "# channels": 3, "# active areas": 2,
           "Sensor Locations": {"1": 100.0, "2": 150.0},
           "Calibration Matrices": {"100.0": [[1, 2, 3], [4, 5, 6]],
                                    "150.0": [[1, 0, -1], [0, 1, -1]]}}
    p = tmp_path / "needle.json"
    p.write_text(json.dumps(doc))
    s = fg.read_instrument(p, noise_pm=2.0)
    assert s.level == "wavelength" and s.calibration is not None
    np.testing.assert_allclose(s.stations, [0.1, 0.15])
    # and it round-trips through an instrument TOML
    back = fg.read_instrument(fg.write_instrument(tmp_path / "needle.toml", s))
    _assert_same_sensor(s, back)


# ----------------------------------------------------------------------------- contradictions
BASE = """
[rod]
length_m = 0.2
diameter_m = 0.00127
youngs_modulus_pa = 83e9

[sensor]
stations_m = [0.05, 0.1, 0.15]
"""
CAL3 = """
[[calibration.station]]
gain_1_m_nm = [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]
[[calibration.station]]
gain_1_m_nm = [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]
[[calibration.station]]
gain_1_m_nm = [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]
"""


@pytest.mark.parametrize("text, message", [
    (BASE.replace("[0.05, 0.1, 0.15]", "[0.1, 0.19, 0.25]"), "stations must lie on the rod"),
    (BASE + "[fiber]\ncore_radius_m = 37.5e-6\n" + CAL3, "both [fiber] and [calibration]"),
    (BASE + "[fiber]\nstations_m = [0.05, 0.1, 0.16]\n", "differs from [fiber] stations_m"),
    (BASE + CAL3.rsplit("[[calibration.station]]", 1)[0], "2 [[calibration.station]] tables "
                                                          "for 3 stations"),
    (BASE + CAL3.replace("[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]\n[[",
                         "[[1.0, 2.0], [4.0, 5.0]]\n[[", 1), "columns (cores)"),
    (BASE + CAL3.replace("[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]", "[[1.0, 2.0, 3.0]]", 1),
     "2 × C matrix"),
    (BASE + CAL3 + "[noise]\nwavelength_std_pm = [1.0, 1.0]\n", "a list of 3"),
    (BASE + "[noise]\nwavelength_std_pm = 1.0\n", "without [fiber] or [calibration]"),
    (BASE + "temperature = true\n" + CAL3, "needs a [fiber]"),
    (BASE + CAL3 + "[peaks]\npeak_columns = [['a', 'b', 'c'], ['d', 'e', 'f']]\n",
     "2 rows × 3 columns where the instrument has 3 stations × 3 cores"),
    (BASE + CAL3 + "[peaks]\npeak_columns = [['a','b','c'],['d','e','f'],['g','h','a']]\n",
     "mapped twice"),
    (BASE + CAL3.replace("gain_1_m_nm", "reference_nm = [1550.0, 1550.0, 1550.0]\n"
                                        "gain_1_m_nm", 1), "some stations have reference"),
    (BASE + "[calibrate]\n", "unknown section [calibrate]"),
])
def test_self_contradictory_files_are_refused_with_the_reason(tmp_path, text, message):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(io.ConfigError) as err:
        fg.read_instrument(p)
    assert message in str(err.value) and str(p) in str(err.value)


# ----------------------------------------------------------------------------- config hook
def test_configuration_points_at_or_embeds_an_instrument(tmp_path):
    rng = np.random.default_rng(3)
    wl, u = _jig(_fiber(), rng, frames=60)
    cal = fg.calibrate(wl, u, common_mode="mean")
    s = fg.Sensor(ROD, STATIONS, calibration=cal, noise_pm=1.0)
    fg.write_instrument(tmp_path / "needle.toml", s)
    cfg_path = tmp_path / "run.toml"
    cfg_path.write_text('[instrument]\nfile = "needle.toml"\n\n[estimation]\n'
                        'loads = "point:1"\nmethod = "ekf"\n')
    cfg = io.load_config(cfg_path)
    assert cfg.instrument is not None and cfg.fiber is None and cfg.method == "ekf"
    _assert_same_sensor(fg.read_instrument(cfg_path), s)      # the pointer is followed
    _assert_same_sensor(cfg.sensor("wavelength"), s)
    assert cfg.n_cores == 4 and cfg.stations.size == 4
    assert cfg.sensor("curvature").level == "curvature"
    # embedded: write_config writes the instrument's sections, load_config reads them back
    emb = io.load_config(io.write_config(cfg, tmp_path / "embedded.toml"))
    _assert_same_sensor(emb.sensor("wavelength"), s)
    assert emb.method == "ekf"
    # the same instrument in two places is refused
    bad = tmp_path / "bad.toml"
    bad.write_text('[instrument]\nfile = "needle.toml"\n\n[rod]\nlength_m = 0.2\n'
                   'diameter_m = 0.001\nyoungs_modulus_pa = 6e10\n')
    with pytest.raises(io.ConfigError, match="describe the instrument in one place"):
        io.load_config(bad)
    # a needle JSON without noise takes the configuration's [noise]
    doc = {"length": 200.0, "diameter": 1.27, "Emod": 83000, "# channels": 3,
           "# active areas": 1, "Sensor Locations": {"1": 100.0},
           "Calibration Matrices": {"100.0": [[1, 2, 3], [4, 5, 6]]}}
    (tmp_path / "n.json").write_text(json.dumps(doc))
    cfg_path.write_text('[instrument]\nfile = "n.json"\n[noise]\nwavelength_std_pm = 2.0\n')
    np.testing.assert_array_equal(io.load_config(cfg_path).sensor("wavelength").noise_pm,
                                  np.full((1, 3), 2.0))


# ----------------------------------------------------------------------------- calibration
def test_calibration_recovers_the_true_matrices_within_their_uncertainty():
    """Seeded Monte Carlo: 500 jig calibrations (200 frames each, curvature uniform in
    ±3 1/m, 1 pm noise, constant temperature) of a 4-station, 4-core fiber with
    irregular core angles. The true gain is the fiber's least-squares inverse; the fit's
    gain along the common mode (1, 1, 1, 1) is not identifiable, so fit and truth are
    compared projected off it (G P, P = I - 11ᵀ/4, rank 2 (C - 1) = 6).

    With the noise given (exact covariance): the Mahalanobis distance of G P per station
    is χ²(6); its 95 % region covers the truth in 0.95 ± 3σ of the 2000 independent
    draws (500 fits × 4 stations with independent data; binomial σ = 0.0049 → band
    [0.935, 0.965]). With the covariance from the residuals: one entry per station,
    its t-interval (dof 200 - 4) covers in the same band over the same 2000 draws."""
    rng = np.random.default_rng(20261218)
    fiber = fg.MulticoreFiber(STATIONS, core_angles=np.radians([0.0, 115.0, 245.0]),
                              bragg_wavelength=[[1550.0, 1551.0, 1549.0, 1552.0]] * 4)
    C = fiber.n_cores
    P = np.eye(C) - 1.0 / C
    truth = fiber.inverse_matrix() @ P
    k = 2 * (C - 1)
    chi2_given, z_resid = [], []
    for _ in range(500):
        wl, u = _jig(fiber, rng)
        given = fg.calibrate(wl, u, common_mode="mean", noise_pm=1.0)
        resid = fg.calibrate(wl, u, common_mode="mean")
        # the two fits share the estimate, not the covariance
        np.testing.assert_allclose(given.gain, resid.gain, rtol=0, atol=0)
        np.testing.assert_allclose(given.gain.sum(axis=-1), 0.0, atol=1e-9)
        gp, cov = given.projected_gain()
        gr, cov_r = resid.projected_gain()
        for m in range(fiber.n_stations):
            d = (gp[m] - truth[m]).reshape(-1)
            chi2_given.append(d @ np.linalg.pinv(cov[m], rcond=1e-10, hermitian=True) @ d)
            z_resid.append(d[1] / np.sqrt(cov_r[m][1, 1]))
    chi2_given, z_resid = np.array(chi2_given), np.array(z_resid)
    n = chi2_given.size
    assert n == 2000
    band = 3 * np.sqrt(0.95 * 0.05 / n)
    cover_given = np.mean(chi2_given < stats.chi2.ppf(0.95, k))
    cover_resid = np.mean(np.abs(z_resid) < stats.t.ppf(0.975, 200 - C))
    assert abs(cover_given - 0.95) < band, cover_given
    assert abs(cover_resid - 0.95) < band, cover_resid
    # the mean χ² is its dof within 3 standard errors (sd of χ²(6) = √12)
    assert abs(chi2_given.mean() - k) < 3 * np.sqrt(2 * k / n), chi2_given.mean()
    # unbiased: the mean z of the one entry within 3 standard errors of 0
    assert abs(z_resid.mean()) < 3 / np.sqrt(n)


def test_calibrate_covariance_matches_the_monte_carlo_spread_fit_mode():
    """common_mode="fit" (the default): the reported covariance of the projected gain
    equals the spread of 300 seeded fits within 25 % per entry (3σ of a variance
    estimated from 300 independent draws, ±8 % each)."""
    rng = np.random.default_rng(5)
    fiber = fg.MulticoreFiber(STATIONS[:1])
    C = fiber.n_cores
    gains, covs = [], []
    for _ in range(300):
        wl, u = _jig(fiber, rng, frames=200)
        cal = fg.calibrate(wl, u, noise_pm=1.0)
        gp, cov = cal.projected_gain()
        gains.append(gp[0].reshape(-1))
        covs.append(np.diag(cov[0]))
    spread = np.var(np.array(gains), axis=0, ddof=1)
    reported = np.mean(np.array(covs), axis=0)
    keep = reported > 1e-6 * reported.max()          # the common-mode entries are 0
    assert np.all(np.abs(spread[keep] / reported[keep] - 1) < 0.25), spread / reported
    assert keep.sum() == 2 * C


def test_calibrate_input_checks():
    wl = np.full((10, 2, 3), 1550.0)
    u = np.zeros((10, 2, 2))
    with pytest.raises(ValueError, match="common_mode"):
        fg.calibrate(wl, u, common_mode="centre")
    with pytest.raises(ValueError, match="noise_pm"):
        fg.calibrate(wl, u, noise_pm=-1.0)
    with pytest.raises(ValueError, match="parameter_cov"):
        fg.Calibration(gain=np.zeros((2, 2, 3)), offset=np.zeros((2, 2)),
                       residual_std=np.zeros((2, 2)), reference=np.zeros((2, 3)),
                       parameter_cov=np.zeros((2, 6, 6)))


def test_cli_estimate_with_an_instrument_file(tmp_path, capsys):
    """``fbgfilter estimate REC --config C --instrument I``: the calibrated instrument
    replaces the configuration's rod, fiber and noise; a snapshot fit of a simulated tip
    load through it recovers the load."""
    from fbgfilter import cli

    rng = np.random.default_rng(8)
    fiber = _fiber()
    cal = fg.calibrate(*_jig(fiber, rng), common_mode="mean", noise_pm=1.0)
    inst = fg.Sensor(ROD, STATIONS, calibration=cal, noise_pm=1.0)
    fg.write_instrument(tmp_path / "inst.toml", inst)
    truth = fg.Sensor(ROD, fiber=fiber, noise_pm=1.0, temperature=False).model("point:1")
    theta = np.array([0.2, 0.03, -0.01])
    z = truth.h(theta).reshape(4, 4)
    wl = z + rng.normal(0, 1e-3, (5, 4, 4))
    io.write_recording(tmp_path / "rec.csv", np.arange(5) * 0.01, wavelengths=wl)
    io.write_config(io.default_config(), tmp_path / "cfg.toml")
    out = tmp_path / "est.csv"
    assert cli.main(["estimate", str(tmp_path / "rec.csv"), "--config",
                     str(tmp_path / "cfg.toml"), "--instrument", str(tmp_path / "inst.toml"),
                     "--method", "snapshot", "--loads", "point:1", "--out", str(out),
                     "--quiet"]) == 0
    series = io.read_estimates(out)
    err = np.abs(np.median(series.theta, axis=0) - theta)
    assert np.all(err < [5e-3, 2e-3, 2e-3]), err
    # the same instrument embedded in the configuration gives the same estimates
    cfg = io.load_config(tmp_path / "cfg.toml")
    embedded = io.write_config(replace(cfg, rod=inst.rod, fiber=None, instrument=inst),
                               tmp_path / "embedded.toml")
    out2 = tmp_path / "est2.csv"
    assert cli.main(["estimate", str(tmp_path / "rec.csv"), "--config", str(embedded),
                     "--method", "snapshot", "--loads", "point:1", "--out", str(out2),
                     "--quiet"]) == 0
    np.testing.assert_allclose(io.read_estimates(out2).theta, series.theta, rtol=1e-9,
                               atol=1e-12)
