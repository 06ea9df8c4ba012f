"""Misfit is reported (issue 10, item 1): goodness of fit on every estimate, one-line
MisfitWarning, inflate=True, non-convergence flagged, the rod's elastic range.

References: scipy.stats (χ² and binomial tails), scipy.optimize.curve_fit without
absolute_sigma (the inflated covariance, its own finite-difference Jacobian), seeded
Monte Carlo (false-alarm rate), the issue's own examples.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy import optimize, stats

import fbgfilter as fg
from fbgfilter import cli
from fbgfilter.misfit import MISFIT_P, combine_fits, goodness_of_fit, innovation_fit

ROD = fg.Rod(length=0.2, diameter=1e-3, youngs_modulus=60e9)
STATIONS = np.linspace(0.005, 0.195, 20)
SIGMA = 0.02
SENSOR = fg.Sensor(ROD, STATIONS, noise_std=SIGMA)


def curvature(loads):
    return fg.solve_static(ROD, loads, STATIONS).curvature[:, :2]


def misfit_warnings(record):
    return [w for w in record if issubclass(w.category, fg.MisfitWarning)]


def snapshot(*args, **kwargs):
    """estimate_snapshot and the MisfitWarnings it issued."""
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        est = fg.estimate_snapshot(*args, **kwargs)
    return est, misfit_warnings(rec)


# ----------------------------------------------------------------------------- the type
def test_goodness_of_fit_matches_scipy_tails():
    fit = goodness_of_fit(50.0, 37)
    assert fit.p_value == pytest.approx(stats.chi2.sf(50.0, 37), rel=1e-12)
    assert fit.reduced_chi2 == pytest.approx(50.0 / 37)
    assert not fit.implausible and fit.ok
    bad = goodness_of_fit(stats.chi2.isf(1e-4, 37), 37)
    assert bad.implausible and bad.implausible_frames == 1 and not bad.ok
    # many frames: the count of implausible frames is judged by its binomial tail
    ok5 = combine_fits([goodness_of_fit(20.0, 37)] * 995 + [bad] * 5)
    assert ok5.frames == 1000 and ok5.implausible_frames == 5
    assert ok5.count_p_value == pytest.approx(stats.binom.sf(4, 1000, MISFIT_P), rel=1e-10)
    assert ok5.count_p_value > MISFIT_P            # 5 of 1000: plausible
    bad6 = combine_fits([goodness_of_fit(20.0, 37)] * 994 + [bad] * 6)
    assert bad6.count_p_value <= MISFIT_P and bad6.implausible      # 6 of 1000: not
    nonconv = combine_fits([goodness_of_fit(37.0, 37, converged=False),
                            goodness_of_fit(37.0, 37)])
    assert not nonconv.converged and nonconv.nonconverged_frames == 1 and not nonconv.ok


def test_innovation_fit_sums_accepted_frames_and_counts_gated():
    nis = np.array([40.0, 38.0, np.nan, 500.0, 41.0])
    rows = np.array([40, 40, 0, 40, 40])
    accepted = np.array([True, True, False, False, True])
    fit = innovation_fit(nis, rows, accepted, beyond_elastic=2)
    assert fit.chi2 == pytest.approx(119.0) and fit.dof == 120
    assert fit.p_value == pytest.approx(stats.chi2.sf(119.0, 120))
    assert fit.frames == 4 and fit.implausible_frames == 1 and fit.gated_frames == 1
    assert fit.beyond_elastic == 2 and not fit.ok
    # gated outliers beyond chance, accepted frames fine: said so, outliers first
    nis = np.r_[np.full(990, 40.0), np.full(10, 400.0)]
    gated = np.r_[np.ones(990, bool), np.zeros(10, bool)]
    out = innovation_fit(nis, np.full(1000, 40), gated)
    assert out.implausible and out.gated_frames == 10 and out.p_value > MISFIT_P
    msg = fg.misfit.misfit_message(out, "track (ekf)")
    assert "10 rejected or down-weighted as outliers" in msg and "not gross errors" in msg


# ----------------------------------------------------------------------------- snapshot
def test_estimate_carries_its_fit():
    rng = np.random.default_rng(5)
    y = curvature([fg.PointLoad(0.15, (0.5, -0.3, 0.0))]) + SIGMA * rng.standard_normal((20, 2))
    est, warned = snapshot(SENSOR, y, "point:1")
    assert isinstance(est.fit, fg.GoodnessOfFit) and est.fit.converged
    assert est.fit.chi2 == pytest.approx(est.diagnostics["chi2"])
    assert est.fit.dof == est.diagnostics["dof"] == 40 - 3
    assert est.fit.p_value == pytest.approx(est.diagnostics["p_value"])
    assert est.fit.scale == 1.0 and not warned
    auto, _ = snapshot(SENSOR, y, "auto")
    assert auto.fit is not None and auto.fit.dof == 40 - auto.load_model.n_params


def test_axial_load_without_axial_model_warns():
    """The issue's oblique load: 0.3 N at s = 0.185 m, direction cosine 0.6 along +z."""
    rng = np.random.default_rng(0)
    f = 0.3 * np.array([0.8 * 0.8, 0.8 * 0.6, 0.6])
    y = curvature([fg.PointLoad(0.185, f)]) + SIGMA * rng.standard_normal((20, 2))
    est, warned = snapshot(SENSOR, y, "point:1", axial=False)
    assert est.fit.p_value < MISFIT_P and est.fit.implausible
    assert len(warned) == 1                                     # one line
    msg = str(warned[0].message)
    assert "\n" not in msg and "axial=True" in msg and "noise" in msg and "loads=" in msg
    est_ax, warned_ax = snapshot(SENSOR, y, "point:1", axial=True)
    assert est_ax.fit.p_value > MISFIT_P and not warned_ax


def test_two_loads_fit_with_one_warns():
    rng = np.random.default_rng(1)
    loads = [fg.PointLoad(0.08, (0.6, -0.2, 0.0)), fg.PointLoad(0.17, (-0.3, 0.4, 0.0))]
    y = curvature(loads) + SIGMA * rng.standard_normal((20, 2))
    est, warned = snapshot(SENSOR, y, "point:1")
    assert est.fit.implausible and len(warned) == 1
    est2, warned2 = snapshot(SENSOR, y, "point:2")
    assert not est2.fit.implausible and not warned2


def test_false_alarm_rate_of_well_modelled_frames():
    """1000 independent draws (load state and noise): a single point load fitted with
    point:1 at the true noise level. Under the model the alarm probability is MISFIT_P
    = 1e-3 (mean 1 alarm in 1000, binomial σ 1): at most 4 alarms (mean + 3σ) are
    accepted, and at most 4 of 1000 bounds the false-alarm rate by 0.91 % at 95 %
    confidence (Clopper–Pearson), i.e. ≤ 1 %. The warm start at the true state only
    saves the cold starts: the optimum (and its χ²) is the same (checked on 200 draws
    when this test was written)."""
    rng = np.random.default_rng(20261218)
    n, alarms, chi2 = 1000, 0, []
    for _ in range(n):
        s = rng.uniform(0.06, 0.19)
        f = rng.uniform(-0.8, 0.8, 2)
        y = curvature([fg.PointLoad(s, (*f, 0.0))]) + SIGMA * rng.standard_normal((20, 2))
        est, warned = snapshot(SENSOR, y, "point:1", initial=np.array([s, *f]))
        alarms += len(warned)
        chi2.append(est.fit.chi2)
        assert est.fit.converged
    assert alarms <= 4
    assert stats.beta.ppf(0.95, alarms + 1, n - alarms) <= 0.01
    # and the statistic itself is χ²(37): Kolmogorov–Smirnov on the 1000 fits
    assert stats.kstest(chi2, stats.chi2(37).cdf).pvalue > 1e-3


def test_inflate_matches_curve_fit_without_absolute_sigma():
    """Noise 3× the sensor's stated σ: the model is right up to the noise scale, where
    scipy's curve_fit (absolute_sigma=False) scales its covariance by χ²/dof."""
    rng = np.random.default_rng(11)
    truth = np.array([0.1534, 0.8, -0.5])
    y = curvature([fg.PointLoad(truth[0], (truth[1], truth[2], 0.0))]) \
        + 3 * SIGMA * rng.standard_normal((20, 2))
    est, warned = snapshot(SENSOR, y, "point:1", tol=1e-10, inflate=True)
    plain, _ = snapshot(SENSOR, y, "point:1", tol=1e-10)
    assert est.names == ("p0.s", "p0.fx", "p0.fy")
    assert len(warned) == 1 and "inflate" in str(warned[0].message)   # still reported
    assert est.fit.scale == pytest.approx(est.fit.reduced_chi2) and est.fit.scale > 4
    np.testing.assert_allclose(est.cov, plain.cov * est.fit.scale, rtol=1e-12)
    np.testing.assert_array_equal(est.mean, plain.mean)

    def model(_, s, fx, fy):
        return curvature([fg.PointLoad(s, (fx, fy, 0.0))]).ravel()

    popt, pcov = optimize.curve_fit(model, None, y.ravel(), p0=truth,
                                    sigma=np.full(40, SIGMA), absolute_sigma=False,
                                    method="trf", jac="3-point", diff_step=1e-4,
                                    xtol=1e-14, ftol=1e-14, gtol=1e-14)
    sd = np.sqrt(np.diag(pcov))
    assert np.max(np.abs(popt - est.mean) / sd) < 1e-3
    np.testing.assert_allclose(np.sqrt(np.diag(est.cov)), sd, rtol=2e-3)
    corr = pcov / np.outer(sd, sd)
    np.testing.assert_allclose(est.cov / np.outer(est.std, est.std), corr, atol=2e-3)


def test_non_converged_fit_is_flagged_and_warned():
    rng = np.random.default_rng(3)
    y = curvature([fg.PointLoad(0.12, (1.5, -1.0, 0.0))]) + SIGMA * rng.standard_normal((20, 2))
    est, warned = snapshot(SENSOR, y, "point:1", max_iter=1, warm_check=None,
                           initial=np.array([0.05, 0.0, 0.1]))
    assert not est.fit.converged and not est.diagnostics["converged"]
    assert len(warned) == 1 and "did not converge" in str(warned[0].message)


# ----------------------------------------------------------------------------- elastic range
def test_rod_elastic_range():
    assert fg.rod.DEFAULT_STRAIN_LIMIT == 0.08
    assert ROD.max_curvature == pytest.approx(0.08 / 0.5e-3)          # 160 1/m
    steel = fg.Rod(length=0.2, diameter=1e-3, youngs_modulus=200e9, strain_limit=0.01)
    assert steel.max_curvature == pytest.approx(20.0)
    u = np.zeros((3, 2))
    u[1] = (ROD.max_curvature * 0.6, ROD.max_curvature * 0.8)        # |u| exactly at it
    u[2] = (ROD.max_curvature * (1 - 1e-9), 0.0)
    np.testing.assert_array_equal(ROD.beyond_elastic_range(u), [False, True, False])
    bent = fg.Rod(length=0.2, diameter=1e-3, youngs_modulus=60e9, precurvature=(150.0, 0, 0))
    # the strain is of the bending from the precurved shape
    np.testing.assert_array_equal(bent.beyond_elastic_range([[200.0, 0.0], [-20.0, 0.0]]),
                                  [False, True])
    with pytest.raises(ValueError, match="strain_limit"):
        fg.Rod(length=0.2, diameter=1e-3, youngs_modulus=60e9, strain_limit=0.0)


def test_snapshot_refuses_curvature_beyond_the_elastic_range():
    """The issue's example: 1e4 1/m at every station returned a 7.3 N force, σ 5.5 mN."""
    with pytest.raises(fg.ElasticRangeError, match="elastic range"):
        fg.estimate_snapshot(SENSOR, np.full((20, 2), 1e4), "point:1")
    y = curvature([fg.PointLoad(0.15, (0.5, -0.3, 0.0))])
    y[7] = (ROD.max_curvature, 0.0)
    with pytest.raises(ValueError, match="station 7"):
        fg.estimate_snapshot(SENSOR, y, "auto")


def _recording(T=150, seed=4, axial_force=0.0, second_load=False):
    t = np.arange(T) / 50.0
    theta = fg.moving_point_load(t, period=4.0)
    lm = fg.LoadModel(ROD.length, 1)
    if second_load or axial_force:
        lm = fg.LoadModel(ROD.length, 2 if second_load else 1, axial=bool(axial_force))
        extra = []
        if axial_force:
            theta = np.column_stack([theta, np.full(T, axial_force)])
        if second_load:
            extra = np.tile([0.06, 0.5, 0.4] + ([0.0] if axial_force else []), (T, 1))
            theta = np.column_stack([extra, theta])
    rec = fg.simulate_recording(ROD, STATIONS, lm, theta, t, SIGMA,
                                np.random.default_rng(seed))
    return t, np.array(rec.data)


def _track(t, Z, **kwargs):
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        series = fg.track(SENSOR, t, Z, loads="point:1", method="ekf", **kwargs)
    return series, misfit_warnings(rec)


def test_track_reports_its_fit_and_stays_quiet_when_well_modelled():
    t, Z = _recording()
    series, warned = _track(t, Z)
    fit = series.fit
    assert isinstance(fit, fg.GoodnessOfFit) and not warned
    ok = ~series.rejected
    assert fit.chi2 == pytest.approx(np.nansum(series.nis[ok]))
    assert fit.dof == 40 * int(np.sum(ok & np.isfinite(series.nis)))
    assert 0.8 < fit.reduced_chi2 < 1.2
    # inflate: the covariances scaled by the run's χ²/dof, the means unchanged
    inflated, _ = _track(t, Z, inflate=True)
    assert inflated.fit.scale == pytest.approx(fit.reduced_chi2)
    np.testing.assert_allclose(inflated.mean, series.mean, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(inflated.cov, series.cov * inflated.fit.scale, rtol=1e-12)


@pytest.mark.parametrize("method", ["smoother", "isam2"])
def test_factor_graph_tracks_report_a_plausible_fit(method):
    """The batch smoother has no innovations: its χ² is twice its final cost on its
    measurement rows; iSAM2 sums its NIS like the filters."""
    t, Z = _recording(T=100)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        series = fg.track(SENSOR, t, Z, loads="point:1", method=method)
    assert not misfit_warnings(rec)
    assert series.fit.dof == 40 * 100 and 0.85 < series.fit.reduced_chi2 < 1.15


def test_track_with_a_second_unmodelled_load_warns_once():
    t, Z = _recording(T=60, second_load=True)
    series, warned = _track(t, Z)
    assert series.fit.implausible
    assert len(warned) == 1
    msg = str(warned[0].message)
    assert "track (ekf)" in msg and f"of {series.fit.frames} frames" in msg


def test_track_rejects_and_counts_frames_beyond_the_elastic_range():
    t, Z = _recording()
    Z = Z.copy()
    bad = [20, 21, 90]
    Z[bad] = 1e4
    series, warned = _track(t, Z)
    assert series.fit.beyond_elastic == 3
    assert np.all(series.rejected[bad])
    np.testing.assert_array_equal(np.flatnonzero(series.diagnostics["beyond_elastic_range"]),
                                  bad)
    assert len(warned) == 1 and "3 frame(s) beyond the rod's elastic range" in \
        str(warned[0].message)
    # the other frames are tracked as without them
    assert np.all(np.isfinite(series.mean))
    with pytest.raises(fg.ElasticRangeError, match="every frame"):
        fg.track(SENSOR, t, np.full_like(Z, 1e4), loads="point:1", method="ekf")


def test_cli_snapshot_run_gives_one_summary_line(capsys):
    t, Z = _recording(T=40, second_load=True)
    Z[5] = 1e4
    data = fg.Recording(times=t, data=Z, level="curvature", sensor=SENSOR)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        series = cli._snapshot_series(SENSOR, data, "point:1", cli.Progress(enabled=False))
    warned = misfit_warnings(rec)
    assert len(warned) == 1
    msg = str(warned[0].message)
    assert msg.startswith("snapshot:") and "1 frame(s) beyond" in msg
    assert series.fit.frames == 39 and series.fit.implausible and series.rejected[5]


def test_recording_reader_limits(tmp_path):
    path = tmp_path / "rec.csv"
    header = "t," + ",".join(f"u1_{j},u2_{j}" for j in range(20))
    rows = [",".join(["0.0"] + ["1.0"] * 40), ",".join(["0.01"] + ["1.0"] * 40)]
    big = rows[1].split(",")
    big[3] = "10000"                   # exactly CURVATURE_LIMIT: refused since now
    path.write_text("\n".join([header, rows[0], ",".join(big)]) + "\n")
    with pytest.raises(fg.io.FileFormatError, match="10000 1/m is implausible"):
        fg.io.read_recording(path)
    big[3] = "200"                     # beyond a 1 mm rod's 160 1/m: kept, counted
    path.write_text("\n".join([header, rows[0], ",".join(big)]) + "\n")
    assert not fg.io.read_recording(path).warnings
    rec = fg.io.read_recording(path, sensor=SENSOR)
    assert any("1 frame(s) bend beyond the rod's elastic range" in w for w in rec.warnings)


def test_wavelength_sensor_elastic_range():
    fiber = fg.MulticoreFiber(STATIONS)
    sensor = fg.Sensor(ROD, fiber=fiber, noise_pm=1.0)
    u = np.zeros((3, 20, 2))
    u[1, 4] = (1.05 * ROD.max_curvature, 0.0)
    u[2, 7] = (0.95 * ROD.max_curvature, 0.0)
    wl = np.array([fiber.wavelengths(x) for x in u])
    np.testing.assert_array_equal(sensor.beyond_elastic_range(wl).any(axis=-1),
                                  [False, True, False])
    with pytest.raises(fg.ElasticRangeError, match="station 4"):
        fg.estimate_snapshot(sensor, wl[1], "point:1")


def test_config_strain_limit(tmp_path):
    steel = fg.Rod(length=0.2, diameter=1e-3, youngs_modulus=200e9, strain_limit=0.01)
    c = fg.io.Config(rod=steel, fiber=fg.MulticoreFiber(STATIONS))
    path = fg.io.write_config(c, tmp_path / "c.toml")
    assert "strain_limit = 0.01" in path.read_text()
    assert fg.io.load_config(path).rod.strain_limit == 0.01
    default = fg.io.write_config(fg.io.default_config(), tmp_path / "d.toml")
    assert "strain_limit" not in default.read_text()          # the default: not written
    assert fg.io.load_config(default).rod.strain_limit == fg.rod.DEFAULT_STRAIN_LIMIT
    bad = path.read_text().replace("strain_limit = 0.01", "strain_limit = 8")
    (tmp_path / "bad.toml").write_text(bad)
    with pytest.raises(fg.io.ConfigError, match=r"strain_limit.*%"):
        fg.io.load_config(tmp_path / "bad.toml")
