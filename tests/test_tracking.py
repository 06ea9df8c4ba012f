"""Load tracking on the rod model: simulator, consistency, faults, tuning, the façade.

References: fg.solve_static per frame (simulator), χ² bounds on seeded Monte Carlo runs
drawn from the process model itself (NEES and interval coverage), per-frame snapshot
estimates (accuracy of the default), simulated noise levels (tuning).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.stats import binom, chi2

import dataclasses

import fbgfilter as fg
from fbgfilter.estimators.kalman import EKFTracker, UKFTracker
from fbgfilter.process import ProcessModel
from fbgfilter.estimators.snapshot import estimate_frame
from fbgfilter.estimators.tracking import make_tracker, track
from fbgfilter.estimators.tuning import default_process_noise, tune_noise, tuning_frames
from fbgfilter.simulate import (Recording, moving_point_load, sample_process,
                                simulate_recording)

ROD = fg.Rod(length=0.2, diameter=1e-3, youngs_modulus=60e9)
STATIONS = np.linspace(0.005, 0.195, 20)
SIGMA = 0.02
SENSOR = fg.Sensor(ROD, STATIONS, noise_std=SIGMA)
LM = fg.LoadModel.from_spec("point:1", 0.2)
MODEL = SENSOR.model(LM)  # with R = SIGMA² I
R = MODEL.noise_cov
# per-step (10 ms) random-walk std: location 0.2 mm, forces 2 mN
Q_RW = np.array([4e-6, 4e-4, 4e-4])


# --------------------------------------------------------------------------- simulator
def test_simulate_recording_matches_solve_static_and_noise_level():
    rng = np.random.default_rng(0)
    T = 400
    times = np.arange(T) * 0.01
    truth = moving_point_load(times, period=2.0)
    rec = simulate_recording(ROD, STATIONS, LM, truth, times, SIGMA, rng)
    assert isinstance(rec, Recording)
    assert rec.curvature.shape == (T, 20, 2) and rec.measurements.shape == (T, 40)
    clean = np.empty((T, 20, 2))
    for k in range(T):
        if k % 50 == 0:
            sol = fg.solve_static(ROD, LM.loads(truth[k]), STATIONS)
            clean[k] = sol.curvature[:, :2]
    idx = np.arange(0, T, 50)
    # noise of 20 frames: the noise-free part is solve_static's curvature
    resid = (rec.curvature[idx] - clean[idx]).reshape(-1) / SIGMA
    dof = resid.size
    assert chi2.ppf(0.001, dof) < np.sum(resid ** 2) < chi2.ppf(0.999, dof)
    assert not rec.dropped.any() and not rec.outlier.any()
    assert rec.noise_std == SIGMA and rec.load_model is LM


def test_simulate_recording_faults_have_the_requested_rates():
    rng = np.random.default_rng(1)
    T, M = 3000, 20
    times = np.arange(T) * 0.01
    truth = np.tile([0.12, 0.2, -0.1], (T, 1))
    rec = simulate_recording(ROD, STATIONS, LM, truth, times, SIGMA, rng, dropout=0.05,
                             missing=0.1, outliers=0.03)
    nan_frame = np.all(np.isnan(rec.curvature), axis=(1, 2))
    assert np.array_equal(nan_frame & rec.dropped, rec.dropped)
    assert not np.any(rec.dropped & rec.outlier)
    for count, n, p in [(rec.dropped.sum(), T, 0.05), (rec.outlier.sum(), T, 0.95 * 0.03),
                        (np.isnan(rec.curvature[~rec.dropped, :, 0]).sum(),
                         (~rec.dropped).sum() * M, 0.1)]:
        assert binom.ppf(0.0005, n, p) <= count <= binom.ppf(0.9995, n, p)
    # a gratings' two components are missing together
    assert np.array_equal(np.isnan(rec.curvature[..., 0]), np.isnan(rec.curvature[..., 1]))
    # outlier frames carry gross errors
    clean = fg.solve_static(ROD, LM.loads(truth[0]), STATIONS).curvature[:, :2]
    err = np.nanmax(np.abs(rec.curvature[rec.outlier] - clean) / SIGMA, axis=(1, 2))
    assert np.all(err > 30 - 5)
    err_ok = np.nanmax(np.abs(rec.curvature[~rec.outlier & ~rec.dropped] - clean) / SIGMA,
                       axis=(1, 2))
    assert np.all(err_ok < 6)


def test_simulate_recording_bad_arguments():
    rng = np.random.default_rng(2)
    times = np.arange(5) * 0.1
    truth = np.tile([0.1, 0.1, 0.0], (5, 1))
    with pytest.raises(ValueError, match="truth"):
        simulate_recording(ROD, STATIONS, LM, truth[:, :2], times, SIGMA, rng)
    with pytest.raises(ValueError, match="times"):
        simulate_recording(ROD, STATIONS, LM, truth, times[::-1], SIGMA, rng)
    with pytest.raises(ValueError, match="noise_std"):
        simulate_recording(ROD, STATIONS, LM, truth, times, -1.0, rng)
    with pytest.raises(ValueError, match="dropout"):
        simulate_recording(ROD, STATIONS, LM, truth, times, SIGMA, rng, dropout=1.5)
    with pytest.raises(ValueError, match="rng"):
        simulate_recording(ROD, STATIONS, LM, truth, times, SIGMA, 0)


def test_moving_point_load_and_sample_process():
    times = np.linspace(0.0, 50.0, 5001)
    th = moving_point_load(times, location=(0.05, 0.15), force=(0.1, 0.3), period=10.0)
    assert th.shape == (5001, 3)
    np.testing.assert_allclose(th[0], [0.05, 0.1, 0.0], atol=1e-12)
    assert th[:, 0].min() >= 0.05 - 1e-12 and th[:, 0].max() == pytest.approx(0.15, abs=1e-6)
    mag = np.hypot(th[:, 1], th[:, 2])
    assert mag.min() >= 0.1 - 1e-12 and mag.max() == pytest.approx(0.3, abs=1e-5)
    # sample_process: whitened increments are standard normal
    proc = ProcessModel("constant_velocity", [2.0, 0.5])
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.01, 0.1, 2000))
    X = sample_process(proc, np.zeros(4), t, rng)
    stat = 0.0
    for k in range(1, t.size):
        dt = t[k] - t[k - 1]
        w = X[k] - proc.transition(dt) @ X[k - 1]
        stat += w @ np.linalg.solve(proc.noise(dt), w)
    dof = 4 * (t.size - 1)
    assert chi2.ppf(0.001, dof) < stat < chi2.ppf(0.999, dof)


# --------------------------------------------------------------------------- consistency
def _mc_runs(kind, make, n_runs, T, seed):
    """Seeded Monte Carlo: truth drawn from the process model and the prior, the filter
    given the true model. Returns errors and covariances (filtered, smoothed)."""
    rng = np.random.default_rng(seed)
    times = np.arange(T) * 0.01
    if kind == "random_walk":
        proc = ProcessModel(kind, Q_RW)
        m0 = np.array([0.12, 0.3, -0.2])
        P0 = np.diag([2e-3, 1e-2, 1e-2]) ** 2
    else:
        proc = ProcessModel(kind, 100 * Q_RW)
        m0 = np.array([0.12, 0.3, -0.2, 0.01, 0.1, 0.1])
        P0 = np.diag([2e-3, 1e-2, 1e-2, 0.01, 0.2, 0.2]) ** 2
    out = {"filtered": ([], []), "smoothed": ([], [])}
    for _ in range(n_runs):
        x0 = m0 + np.linalg.cholesky(P0) @ rng.standard_normal(m0.size)
        X = sample_process(proc, x0, times, rng)
        rec = simulate_recording(ROD, STATIONS, LM, X[:, :3], times, SIGMA, rng)
        trk = make(model=MODEL, process=proc, prior_mean=m0, prior_cov=P0, smooth=True)
        s = trk.run(times, rec.measurements)
        out["filtered"][0].append(s.filtered_mean - X)
        out["filtered"][1].append(s.filtered_cov)
        out["smoothed"][0].append(s.mean - X)
        out["smoothed"][1].append(s.cov)
    return {k: (np.array(e), np.array(c)) for k, (e, c) in out.items()}


MAKERS = {
    "ekf": lambda **kw: EKFTracker(**kw),
    "iekf": lambda **kw: EKFTracker(iterations=5, **kw),
    "ukf": lambda **kw: UKFTracker(**kw),
}


@pytest.mark.parametrize("kind,name", [("random_walk", "ekf"), ("random_walk", "iekf"),
                                       ("random_walk", "ukf"),
                                       ("constant_velocity", "ekf"),
                                       ("constant_velocity", "ukf")])
def test_filters_and_smoothers_are_consistent_on_the_rod(kind, name):
    """Mean NEES inside the two-sided 95 % χ² band and 95 % interval coverage in
    [93 %, 97 %], for the filter and its RTS smoother (frames from 5 on, after the first
    updates from the prior; NEES pooled over frames 10 apart, which are nearly
    independent because the filters' memory is a few frames)."""
    n_runs, T = 40, 41
    res = _mc_runs(kind, MAKERS[name], n_runs, T, seed=100)
    for label, (err, cov) in res.items():
        n = err.shape[2]
        frames = np.arange(5, T, 10)
        e, P = err[:, frames], cov[:, frames]
        nees = np.einsum("rti,rtij,rtj->rt", e, np.linalg.inv(P), e)
        N = nees.size
        lo, hi = chi2.ppf([0.025, 0.975], N * n) / N
        assert lo < nees.mean() < hi, (label, nees.mean(), lo, hi)
        z = err[:, 5:] / np.sqrt(np.diagonal(cov[:, 5:], axis1=2, axis2=3))
        coverage = np.mean(np.abs(z) < 1.959964)
        assert 0.93 <= coverage <= 0.97, (label, coverage)


LM_DIST = fg.LoadModel.from_spec("dist:1", 0.2)
MODEL_DIST = SENSOR.model(LM_DIST)


@pytest.mark.parametrize("name", ["ekf", "ukf"])
def test_distributed_load_filters_are_consistent(name):
    """One distributed load (c, w, fx, fy) whose centre, width and resultant wander as a
    random walk: mean NEES in the 95 % χ² band and coverage in [93 %, 97 %] for the
    filter and its RTS smoother — the width, whose curvature signature is of second
    order, included."""
    rng = np.random.default_rng(200)
    n_runs, T = 40, 41
    times = np.arange(T) * 0.01
    proc = ProcessModel("random_walk", np.array([2e-3, 2e-3, 0.05, 0.05]) ** 2)
    m0 = np.array([0.12, 0.05, 0.25, -0.15])
    P0 = np.diag([2e-3, 4e-3, 1e-2, 1e-2]) ** 2
    res = {"filtered": ([], []), "smoothed": ([], [])}
    for _ in range(n_runs):
        X = sample_process(proc, m0 + np.linalg.cholesky(P0) @ rng.standard_normal(4),
                           times, rng)
        rec = simulate_recording(ROD, STATIONS, LM_DIST, X, times, SIGMA, rng)
        s = MAKERS[name](model=MODEL_DIST, process=proc, prior_mean=m0, prior_cov=P0,
                         smooth=True).run(times, rec.measurements)
        res["filtered"][0].append(s.filtered.mean - X)
        res["filtered"][1].append(s.filtered.cov)
        res["smoothed"][0].append(s.mean - X)
        res["smoothed"][1].append(s.cov)
    for label, (err, cov) in res.items():
        err, cov = np.array(err), np.array(cov)
        frames = np.arange(5, T, 10)
        nees = np.einsum("rti,rtij,rtj->rt", err[:, frames],
                         np.linalg.inv(cov[:, frames]), err[:, frames])
        N = nees.size
        lo, hi = chi2.ppf([0.025, 0.975], N * 4) / N
        assert lo < nees.mean() < hi, (label, nees.mean(), lo, hi)
        z = err[:, 5:] / np.sqrt(np.diagonal(cov[:, 5:], axis1=2, axis2=3))
        assert 0.93 <= np.mean(np.abs(z) < 1.959964) <= 0.97, label
        # every component, the width included, within a wider per-component band
        per = np.mean(np.abs(z) < 1.959964, axis=(0, 1))
        assert np.all((per > 0.92) & (per < 0.98)), (label, per)


# --------------------------------------------------------------------------- faults
def _moving_recording(seed, T=300, period=3.0, **faults):
    rng = np.random.default_rng(seed)
    times = np.arange(T) * 0.01
    truth = moving_point_load(times, period=period)
    return simulate_recording(ROD, STATIONS, LM, truth, times, SIGMA, rng, **faults)


#: process noise for the moving-load recordings (as tuned on a clean one)
Q_MOVING = default_process_noise(MODEL, "random_walk", 3.0).spectral_density * [0.3, 12, 12]


@pytest.mark.parametrize("method", ["ekf", "iekf", "ukf"])
def test_faults_are_handled_without_loss_of_track(method):
    clean = _moving_recording(5)
    faulty = _moving_recording(5, dropout=0.05, missing=0.1, outliers=0.04)
    kw = dict(method=method, process_noise=Q_MOVING)
    s0 = track(SENSOR, clean.times, clean.curvature, **kw)
    s1 = track(SENSOR, faulty.times, faulty.curvature, **kw)
    truth = faulty.truth
    # every outlier frame is rejected, dropped frames are reported, few false alarms
    assert np.all(s1.rejected[faulty.outlier])
    assert np.all(s1.rejected[faulty.dropped])
    assert np.all(s1.diagnostics["dropped"] == faulty.dropped)
    false_alarm = s1.rejected & ~faulty.outlier & ~faulty.dropped
    assert false_alarm.sum() <= 2
    # on the frames that were updated, the 10 % missing gratings cost little accuracy;
    # frames predicted through (dropped, rejected) are less accurate, and say so
    upd = ~s1.rejected
    rmse0 = np.sqrt(np.mean((s0.mean[upd] - truth[upd]) ** 2, axis=0))
    rmse1 = np.sqrt(np.mean((s1.mean[upd] - truth[upd]) ** 2, axis=0))
    assert np.all(rmse1 < 1.3 * rmse0), (rmse0, rmse1)
    z = (s1.mean - truth) / s1.std
    assert 0.93 <= np.mean(np.abs(z) < 1.96) <= 0.99
    assert np.all(np.abs(z[-50:]) < 4.5)
    assert np.all(np.isfinite(s1.cov)) and not s1.diagnostics["solver_failed"].any()


def _zero_force_recording():
    T = 400
    times = np.arange(T) * 0.01
    u = np.clip(np.abs(times - 2.0) / 1.0 - 0.5, 0.0, 1.0)  # force 0 for 1.5 s < t < 2.5 s
    s = 0.08 + 0.07 * np.clip((times - 1.5) / 1.0, 0.0, 1.0)  # load moves while invisible
    truth = np.stack([s, 0.24 * u, 0.18 * u], axis=1)
    rng = np.random.default_rng(7)
    return simulate_recording(ROD, STATIONS, LM, truth, times, SIGMA, rng), u


@pytest.mark.parametrize("method", ["ekf", "ukf"])
def test_zero_force_does_not_make_the_filter_diverge(method):
    rec, u = _zero_force_recording()
    s = track(SENSOR, rec.times, rec.curvature, method=method, process_noise=Q_MOVING)
    loc = s.mean[:, 0]
    assert np.all((loc >= 0) & (loc <= ROD.length))
    assert np.all(s.cov[:, 0, 0] <= ROD.length ** 2 / 12 * (1 + 1e-9))
    zero = np.flatnonzero(u == 0)
    # while the force is zero the location is kept (not pulled to the base) ...
    assert np.ptp(loc[zero[5:]]) < 2e-3 and loc[zero].min() > 0.05
    # ... its uncertainty grows, the force is estimated as zero
    assert s.std[zero[-1], 0] > 3 * s.std[zero[0], 0]
    assert np.all(s.magnitudes[zero[5:], 0] < 5 * s.magnitude_std[zero[5:], 0])
    # and the track is re-acquired at the new location when the force returns
    err = s.mean[-100:] - rec.truth[-100:]
    assert np.all(np.abs(err[:, 0]) < 2e-3)
    assert np.all(np.abs(err / s.std[-100:]) < 4.5)
    assert s.diagnostics["reacquired"].sum() <= 2


# --------------------------------------------------------------------------- tuning
def test_tune_noise_recovers_simulated_noise_levels():
    rng = np.random.default_rng(11)
    T = 300
    times = np.arange(T) * 0.01
    proc = ProcessModel("random_walk", Q_RW)
    X = sample_process(proc, np.array([0.12, 0.3, -0.2]), times, rng)
    rec = simulate_recording(ROD, STATIONS, LM, X, times, SIGMA, rng)
    m0, P0 = X[0], np.diag([1e-3, 1e-2, 1e-2]) ** 2
    wrong = proc.with_density(4.0 * Q_RW)  # start 4x too large in Q, 4x too small in R
    model = dataclasses.replace(MODEL, noise_cov=R / 4.0)  # R 4x too small
    res = tune_noise(model, wrong, times, rec.measurements, m0, P0, xtol=0.03, ftol=0.01)
    q_ratio = res.process_scale[0] * 4.0
    r_ratio = res.measurement_scale / 4.0
    assert abs(q_ratio - 1) < 0.2 and abs(r_ratio - 1) < 0.2, (q_ratio, r_ratio)
    np.testing.assert_allclose(res.process.spectral_density, Q_RW * q_ratio)
    np.testing.assert_allclose(res.noise_cov, R * r_ratio)
    assert res.n_evaluations < 150 and not res.diagnostics["at_bound"]


# --------------------------------------------------------------------------- façade
def test_track_default_is_accurate_and_consistent():
    """A newcomer's first call: only the sensor (with its noise). On a slowly moving load
    the default chooses the constant-velocity process, the filtered force RMSE is at most
    half the per-frame snapshot RMSE (issue 4's target), smoothed is below filtered, and
    the intervals are roughly calibrated (the truth is neither process exactly)."""
    T = 1000
    rec = _moving_recording(21, T=T, period=20.0)
    truth = rec.truth
    s = track(SENSOR, rec.times, rec.curvature)
    ll = s.diagnostics["process_log_likelihood"]
    assert s.process.kind == "constant_velocity" and s.diagnostics["process"] is s.process
    assert ll["constant_velocity"] > ll["random_walk"]
    # the fast tuning: one EKF pass for the linearisation points; the candidates are
    # fitted and compared on one shared linearised recording (2-3 rod batches in all)
    assert s.diagnostics["tuning_passes"] == 1 and s.diagnostics["tuning"] is s.tuning
    assert s.tuning.diagnostics["method"] == "linearised"
    assert 1 <= s.tuning.diagnostics["linearisations"] <= 3
    assert s.names == LM.names + tuple(f"{n}.rate" for n in LM.names)
    assert s.theta.shape == (T, 3) and s.mean.shape == (T, 6)
    np.testing.assert_array_equal(s.theta, s.mean[:, :3])
    assert s.diagnostics["initial"]["source"] == "snapshot"
    assert s.tuning is not None and s.method == "ukf" and s.diagnostics["method"] == "ukf"
    assert s.filtered is None  # a filter, not a smoother
    snap = []
    prev = None
    for k in range(0, T, 5):
        prev = estimate_frame(MODEL, rec.curvature[k].reshape(-1), "point:1", initial=prev)
        snap.append(prev.mean)
    snap = np.array(snap)
    rmse_snap = np.sqrt(np.mean((snap[:, 1:] - truth[::5, 1:]) ** 2))
    rmse_filt = np.sqrt(np.mean((s.theta[:, 1:] - truth[:, 1:]) ** 2))
    assert rmse_filt < 0.5 * rmse_snap, (rmse_filt, rmse_snap)
    z = (s.theta - truth) / s.std[:, :3]
    coverage = np.mean(np.abs(z) < 1.96)
    assert 0.88 < coverage < 0.995
    sm = track(SENSOR, rec.times, rec.curvature, method="ukf-rts", process=s.process)
    rmse_smooth = np.sqrt(np.mean((sm.theta[:, 1:] - truth[:, 1:]) ** 2))
    assert rmse_smooth < rmse_filt
    # the smoother's filtered values are typed fields (and still in the diagnostics)
    assert sm.method == "ukf-rts" and sm.filtered.mean.shape == sm.mean.shape
    np.testing.assert_array_equal(sm.filtered_mean, sm.diagnostics["filtered_mean"])
    # series API
    loads = s.loads(150)
    assert len(loads) == 1 and isinstance(loads[0], fg.PointLoad)
    assert loads[0].s == pytest.approx(truth[150, 0], abs=2e-3)
    assert s.magnitudes.shape == (T, 1) and np.all(s.magnitude_std > 0)
    assert s[10].names == s.names and s[10].time == rec.times[10]
    np.testing.assert_array_equal(s[10].theta, s.theta[10])


def test_track_wavelength_level_with_temperature():
    fiber = fg.MulticoreFiber(STATIONS)
    rng = np.random.default_rng(31)
    T = 120
    times = np.arange(T) * 0.01
    truth = moving_point_load(times, period=3.0)
    clean = simulate_recording(ROD, STATIONS, LM, truth, times, 1e-9, rng).curvature
    dT = 1.5  # K, uniform temperature offset
    noise_pm = 2.0
    wl = fiber.wavelengths(clean, temperature_change=dT)
    wl = wl + 1e-3 * noise_pm * rng.standard_normal(wl.shape)
    wl[40, 3] = np.nan  # a missing core
    q = np.r_[Q_MOVING, 1e-2]
    sensor = fg.Sensor(ROD, fiber=fiber, noise_pm=noise_pm, temperature=True)
    s = track(sensor, times, wl, method="ekf", process_noise=q)
    assert s.names == LM.names + ("dT",)
    err = s.mean - np.c_[truth, np.full(T, dT)]
    assert np.all(np.abs(err[20:] / s.std[20:]) < 4.5)
    assert np.abs(err[-1, 3]) < 0.1
    # without the temperature parameter the wavelength level tracks the loads too
    sensor2 = fg.Sensor(ROD, fiber=fiber, noise_pm=noise_pm, temperature=False)
    s2 = track(sensor2, times, fiber.wavelengths(clean) + 1e-3 * noise_pm *
               rng.standard_normal(wl.shape), method="ukf", process_noise=Q_MOVING)
    assert np.all(np.abs((s2.mean[20:] - truth[20:]) / s2.std[20:]) < 4.5)


def test_track_constant_velocity_prior_and_methods():
    rec = _moving_recording(41, T=60)
    est0 = estimate_frame(MODEL, rec.curvature[0].reshape(-1), "point:1")
    s = track(SENSOR, rec.times, rec.curvature, method="ekf-rts",
              process="constant_velocity", prior=(est0.mean, 4 * est0.cov))
    assert s.names == LM.names + tuple(f"{n}.rate" for n in LM.names)
    assert s.diagnostics["initial"]["source"] == "prior" and s.diagnostics["smoothed"]
    assert s.mean.shape == (60, 6)
    assert np.all(np.abs((s.mean[:, :3] - rec.truth) / s.std[:, :3]) < 4.5)


def test_track_graph_methods_agree_with_rts():
    pytest.importorskip("gtsam")
    try:
        from fbgfilter.estimators import graph  # noqa: F401
    except ImportError:
        pytest.skip("graph module not available")
    rec = _moving_recording(51, T=25)
    kw = dict(process_noise=Q_MOVING)
    ref = track(SENSOR, rec.times, rec.curvature, method="ekf-rts", **kw)
    for method, extra in [("smoother", {}), ("isam2", {}), ("fixed-lag", {"lag": 0.05})]:
        s = track(SENSOR, rec.times, rec.curvature, method=method, **kw, **extra)
        assert s.mean.shape == ref.mean.shape and s.names == ref.names
        assert s.method == method and s.process is not None
        assert (s.filtered is not None) == (method == "fixed-lag")
        if method == "smoother":
            assert np.all(np.abs(s.mean - ref.mean) < 0.5 * ref.std)


def test_track_bad_arguments():
    rec = _moving_recording(61, T=5)
    kw = dict(process_noise=Q_MOVING)
    with pytest.raises(ValueError, match="method"):
        track(SENSOR, rec.times, rec.curvature, method="particle", **kw)
    with pytest.raises(ValueError, match="curvature"):
        track(SENSOR, rec.times, rec.curvature[:, :, :1], **kw)
    with pytest.raises(ValueError, match="times"):
        track(SENSOR, rec.times[::-1], rec.curvature, **kw)
    with pytest.raises(ValueError, match="frames"):  # one frame per time stamp
        track(SENSOR, rec.times[:4], rec.curvature, **kw)
    with pytest.raises(ValueError, match="wavelengths"):  # the sensor fixes the level
        track(fg.Sensor(ROD, fiber=fg.MulticoreFiber(STATIONS), noise_pm=1.0), rec.times,
              rec.curvature, **kw)
    with pytest.raises(ValueError, match="stations"):
        fg.Sensor(ROD, noise_std=SIGMA)
    with pytest.raises(ValueError, match="process"):
        track(SENSOR, rec.times, rec.curvature, process="jerk", **kw)
    with pytest.raises(ValueError, match="prior"):
        track(SENSOR, rec.times, rec.curvature, prior=(np.zeros(2), np.eye(2)), **kw)
    with pytest.raises(ValueError, match="lag"):
        track(SENSOR, rec.times, rec.curvature, method="fixed-lag", **kw)
    with pytest.raises(ValueError, match="noise"):  # a sensor whose noise is unknown
        track(fg.Sensor(ROD, STATIONS), rec.times, rec.curvature, **kw)


def test_track_old_call_form_raises_type_error_showing_the_sensor_form():
    rec = _moving_recording(62, T=5)
    with pytest.raises(TypeError, match=r"Sensor.*fg\.track\(sensor, times, z"):
        track(rec.times, rec.curvature, rod=ROD, stations=STATIONS, noise_std=SIGMA)
    with pytest.raises(TypeError, match="Sensor"):
        fg.track(rec.times, rec.curvature, rod=ROD, stations=STATIONS)


def test_options_that_do_not_apply_to_the_method_are_errors():
    """None means the method's default; an explicit gate for a factor graph, robust or
    lag for a Kalman filter, lag for anything but fixed-lag, or an option the tracker
    does not take, is a ValueError that says so — also through fg.track, before any
    tuning."""
    kw = dict(model=MODEL, process=ProcessModel("random_walk", Q_RW),
              prior_mean=[0.1, 0.2, 0.0], prior_cov=np.diag([1e-3, 1e-2, 1e-2]))
    for method, bad, word in [("smoother", {"gate": 0.99}, "gate"),
                              ("isam2", {"gate": 0.99}, "gate"),
                              ("ekf", {"robust": 1.345}, "robust"),
                              ("ukf-rts", {"robust": 1.345}, "robust"),
                              ("ukf", {"lag": 0.1}, "lag"),
                              ("isam2", {"lag": 0.1}, "lag"),
                              ("ekf", {"alpha": 0.5}, "alpha"),          # a UKF option
                              ("ukf", {"iterations": 3}, "iterations"),  # an EKF option
                              ("ekf", {"smooth": True}, "smooth"),       # from the name
                              ("smoother", {"reinitialise": None}, "reinitialise"),
                              ("fixed-lag", {}, "lag")]:
        with pytest.raises(ValueError, match=word):
            make_tracker(method, **kw, **bad)
    with pytest.raises(ValueError, match="gate applies to the Kalman filters"):
        make_tracker("smoother", **kw, gate=0.99)
    rec = _moving_recording(63, T=5)
    with pytest.raises(ValueError, match="robust"):
        track(SENSOR, rec.times, rec.curvature, method="ukf", robust=1.345)
    # None is each method's default
    ekf = make_tracker("ekf", **kw, gate=None)
    assert ekf.gate == 0.999 and ekf.iterations == 1 and not ekf.smooth
    assert make_tracker("iekf-rts", **kw).iterations == 5
    assert make_tracker("ukf", **kw, gate=False).gate is None  # False: no gating
    assert make_tracker("ukf", **kw, alpha=0.5).__class__ is UKFTracker
    lagged = make_tracker("fixed-lag", **kw, lag=0.2, robust=None)
    assert lagged.lag == 0.2


@pytest.mark.parametrize("method", ["ekf", "ukf"])
def test_load_jump_is_reacquired_at_once_and_outliers_are_not(method):
    """A load that really jumps fits the load model on its own: fg.track re-initialises
    from the frame's snapshot instead of gating it; gross-error frames stay rejected."""
    T = 200
    times = np.arange(T) * 0.01
    truth = np.where(times[:, None] < 1.0, [0.08, 0.2, 0.0], [0.14, 0.3, 0.15])
    rng = np.random.default_rng(71)
    rec = simulate_recording(ROD, STATIONS, LM, truth, times, SIGMA, rng, outliers=0.05)
    s = track(SENSOR, times, rec.curvature, method=method, process_noise=Q_MOVING)
    assert s.diagnostics["reacquired"][100] and not s.rejected[100]
    assert s.diagnostics["reacquired"].sum() == 1
    assert np.array_equal(s.rejected, rec.outlier)
    z = (s.mean - truth) / s.std
    assert np.all(np.abs(z) < 4.5)


def test_track_warns_when_the_tuning_reaches_its_bounds():
    """A load that never moves: the likelihood wants no process noise at all; the tuned
    factors stop at their bound, fg.track says so, and the estimate is still right."""
    T = 100
    times = np.arange(T) * 0.01
    truth = np.tile([0.12, 0.25, -0.1], (T, 1))
    rec = simulate_recording(ROD, STATIONS, LM, truth, times, SIGMA, np.random.default_rng(81))
    with pytest.warns(RuntimeWarning, match="bounds"):
        s = track(SENSOR, times, rec.curvature, method="ekf")
    assert s.tuning.diagnostics["at_bound"]
    assert np.all(np.abs((s.mean[-1] - truth[-1]) / s.std[-1]) < 4)


def test_tuning_frames_spread_over_the_recording():
    np.testing.assert_array_equal(tuning_frames(200, 300), np.arange(200))
    idx = tuning_frames(1000, 300)
    assert idx.size == 300 and idx[0] == 0 and idx[-1] == 999
    assert np.all(np.diff(idx) >= 3) and np.all(np.diff(idx) <= 4)


def test_auto_process_chooses_random_walk_for_a_random_walk_truth():
    """Loads that wander as a random walk: the likelihood prefers the random walk, and
    its tuned density is close to the true one."""
    T = 250
    times = np.arange(T) * 0.01
    true_proc = ProcessModel("random_walk", Q_MOVING)
    truth = sample_process(true_proc, [0.12, 0.25, -0.1], times, np.random.default_rng(4))
    rec = simulate_recording(ROD, STATIONS, LM, truth, times, SIGMA,
                             np.random.default_rng(5))
    s = track(SENSOR, rec.times, rec.curvature, method="ekf")
    ll = s.diagnostics["process_log_likelihood"]
    assert s.process.kind == "random_walk", ll
    assert ll["random_walk"] > ll["constant_velocity"]
    assert s.mean.shape == (T, 3)
    ratio = s.process.spectral_density / Q_MOVING
    assert np.all((ratio > 0.4) & (ratio < 2.5)), ratio
    z = (s.theta - truth) / s.std
    assert 0.90 < np.mean(np.abs(z) < 1.96) < 0.99


def test_auto_process_on_a_very_slow_load_is_calibrated():
    """A load that moves with a period six times the recording: tuned on frames spread
    over the recording, the constant-velocity noise does not collapse to its bound (it
    did when tuned on short stretches), and the intervals stay calibrated."""
    T = 1000
    times = np.arange(T) * 0.01
    truth = moving_point_load(times, period=60.0)
    rec = simulate_recording(ROD, STATIONS, LM, truth, times, SIGMA,
                             np.random.default_rng(7))
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)   # no "reached their bounds"
        s = track(SENSOR, rec.times, rec.curvature, method="ekf")
    assert s.process.kind == "constant_velocity"
    assert not s.tuning.diagnostics["at_bound"]
    z = (s.theta - truth) / s.std[:, :3]
    assert 0.93 < np.mean(np.abs(z[50:]) < 1.96) < 0.995


def test_distributed_contact_default_is_calibrated():
    """A contact patch that moves, widens and grows (scenario "distributed-contact"):
    with the resultant in θ every component's 95 % interval covers the truth (the width
    weakest: its signature is of second order), and so does the resultant magnitude.
    With the force per length in θ the width and intensity intervals covered ≈ 20 %, and
    a location test on |q|·w froze the patch in the UKF."""
    from fbgfilter import scenarios

    sim = scenarios.simulate_scenario("distributed-contact", rng=np.random.default_rng(0),
                                      frames=250)
    sensor = fg.Sensor(sim.rod, sim.stations, noise_std=sim.noise)
    s = track(sensor, sim.times, sim.data, loads="dist:1", method="ukf")
    z = np.abs(s.theta - sim.truth) / s.std[:, :4]
    coverage = np.mean(z < 1.959964, axis=0)
    assert np.all(coverage > 0.85) and np.mean(coverage) < 0.99, coverage
    resultant = np.hypot(sim.truth[:, 2], sim.truth[:, 3])
    zm = np.abs(s.magnitudes[:, 0] - resultant) / s.magnitude_std[:, 0]
    assert 0.93 < np.mean(zm < 1.959964) <= 1.0
    rmse = np.sqrt(np.mean((s.magnitudes[:, 0] - resultant) ** 2))
    assert rmse < 0.01 * resultant.max()


def test_track_warns_when_it_keeps_reacquiring():
    """Two loads tracked as one: the frames keep failing the gate and the track keeps
    being re-acquired from snapshots — reported, not silent."""
    from fbgfilter import scenarios

    sim = scenarios.simulate_scenario("two-point", rng=np.random.default_rng(3), frames=120)
    with pytest.warns(RuntimeWarning, match="re-acquired from a snapshot"):
        s = track(fg.Sensor(sim.rod, sim.stations, noise_std=sim.noise), sim.times,
                  sim.data, loads="point:1", method="ekf", process="random_walk")
    assert np.sum(s.diagnostics["reacquired"]) > 12 and s.rejected.sum() > 50


def test_track_and_simulation_reject_bad_noise_std():
    rec = _moving_recording(1, T=5)
    for bad, msg in (([0.02, 0.02, 0.02], r"noise_std must be a scalar, \(2,\) per"),
                     (-0.02, "noise_std must be positive and finite"),
                     (np.nan, "noise_std must be positive and finite")):
        with pytest.raises(ValueError, match=msg):  # the sensor checks its noise
            track(fg.Sensor(ROD, STATIONS, noise_std=bad), rec.times, rec.curvature)
        with pytest.raises(ValueError, match=msg):
            simulate_recording(ROD, STATIONS, LM, rec.truth, rec.times, bad,
                               np.random.default_rng(0))
