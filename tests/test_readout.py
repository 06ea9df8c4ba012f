"""The wavelength-level Kalman update done in curvature space (``estimators.readout``)
is the same update: the same means, covariances, NIS and log-likelihoods as the update on
the wavelength rows, with missing cores, a grating without any core, dropped frames and
an outlier frame in the recording (independent reference: the same filter with the
reduction switched off, i.e. the textbook update on the full measurement)."""

import numpy as np
import pytest

import fbgfilter as fg
from fbgfilter.estimators.kalman import EKFTracker, UKFTracker
from fbgfilter.estimators.readout import (ReadoutModel, linear_readout,
                                          reduce_measurement)
from fbgfilter.estimators.tracking import track
from fbgfilter.scenarios import simulate_scenario


@pytest.fixture(scope="module")
def recording():
    rec = simulate_scenario("moving-contact", rng=np.random.default_rng(11), frames=200,
                            level="wavelength", dropout=0.03, missing=0.03, outliers=0.02)
    data = np.array(rec.data)
    data[40, 3, :] = np.nan  # a grating with no core left
    data[41, 5, :3] = np.nan  # a grating with one outer core left: not reducible
    return rec, data


def test_the_readout_is_the_model():
    sensor = fg.Sensor(fg.Rod(0.2, 1e-3, 60e9), fiber=fg.MulticoreFiber(
        np.linspace(0.01, 0.19, 6)), noise_pm=1.0)
    model = sensor.model("point:1")
    ro, inner = linear_readout(model), ReadoutModel(model)
    th = np.array([[0.12, 0.21, -0.13, 0.7], [0.05, -0.1, 0.3, -1.2]])
    ev, evi = model.evaluate(th, jacobian=True), inner.evaluate(th, jacobian=True)
    np.testing.assert_allclose(ev.z, ro.offset + evi.z @ ro.matrix.T, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ev.jacobian, np.einsum("mq,bqn->bmn", ro.matrix,
                                                      evi.jacobian), rtol=1e-12, atol=1e-12)
    assert linear_readout(fg.Sensor(sensor.rod, sensor.stations, noise_std=0.02)
                          .model("point:1")) is None


def test_reduced_statistics_equal_the_full_ones():
    """Posterior, NIS and log|S| of a linear update: reduced vs full (a random prior)."""
    rng = np.random.default_rng(3)
    sensor = fg.Sensor(fg.Rod(0.2, 1e-3, 60e9), fiber=fg.MulticoreFiber(
        np.linspace(0.01, 0.19, 5)), noise_pm=np.linspace(0.8, 1.5, 20).reshape(5, 4))
    model = sensor.model("point:1")
    ro, R = linear_readout(model), model.noise_cov
    G = rng.normal(size=(ro.matrix.shape[1], 3))
    P = np.cov(rng.normal(size=(3, 10)))
    rows = np.setdiff1d(np.arange(20), [2, 8, 9, 10, 11])  # grating 2 gone entirely
    z = ro.offset[rows] + 1e-3 * rng.normal(size=rows.size)
    H = ro.matrix[rows] @ G
    S = H @ P @ H.T + R[np.ix_(rows, rows)]
    y = z - ro.offset[rows]
    red = reduce_measurement(ro, z, rows, R[np.ix_(rows, rows)])
    assert red is not None and red.rows.size == ro.matrix.shape[1] - 2
    Gr = G[red.rows]
    Sr = Gr @ P @ Gr.T + red.noise_cov
    np.testing.assert_allclose(y @ np.linalg.solve(S, y),
                               red.w @ np.linalg.solve(Sr, red.w) + red.chi2_perp, rtol=1e-9)
    np.testing.assert_allclose(np.linalg.slogdet(S)[1],
                               np.linalg.slogdet(Sr)[1] + red.logdet_offset, rtol=1e-9)
    K, Kr = P @ H.T @ np.linalg.inv(S), P @ Gr.T @ np.linalg.inv(Sr)
    np.testing.assert_allclose(K @ y, Kr @ red.w, rtol=1e-8, atol=1e-14)
    np.testing.assert_allclose(K @ H @ P, Kr @ Gr @ P, rtol=1e-8, atol=1e-18)
    # one outer core of a grating left: u1, u2 of it not identifiable -> the full update
    # (core 0 of the default fiber is the centre core: it sees dT only)
    one = np.setdiff1d(np.arange(20), [4, 5, 6])
    assert reduce_measurement(ro, ro.offset[one], one, R[np.ix_(one, one)]) is None


def test_whitened_full_frame_gives_the_full_statistics():
    """A full frame reduced and whitened (T ŵ with identity noise and the model T w):
    the posterior, NIS (+ χ²⊥) and log|S| (+ log|R|) of the full update (a random
    prior, a dense R so that the complement basis is not trivially diagonal)."""
    from fbgfilter.estimators.readout import Reducer
    rng = np.random.default_rng(4)
    sensor = fg.Sensor(fg.Rod(0.2, 1e-3, 60e9), fiber=fg.MulticoreFiber(
        np.linspace(0.01, 0.19, 5)), noise_pm=1.0)
    model = sensor.model("point:1")
    ro = linear_readout(model)
    A = rng.normal(size=(20, 20))
    R = model.noise_cov + 1e-8 * (A @ A.T) / 20
    red = Reducer(ro, R)
    G = rng.normal(size=(ro.matrix.shape[1], 3))
    P = np.cov(rng.normal(size=(3, 10)))
    z = ro.offset + 1e-3 * rng.normal(size=20)
    H = ro.matrix @ G
    S = H @ P @ H.T + R
    y = z - ro.offset
    assert red.whitened(z, np.arange(20), R) is None  # not a full frame
    w, eye, chi2_perp, logdet_R = red.whitened(z, None, R)
    np.testing.assert_array_equal(eye, np.eye(G.shape[0]))
    Gw = red.whitening @ G
    Sw = Gw @ P @ Gw.T + eye
    np.testing.assert_allclose(y @ np.linalg.solve(S, y),
                               w @ np.linalg.solve(Sw, w) + chi2_perp, rtol=1e-9)
    np.testing.assert_allclose(np.linalg.slogdet(S)[1],
                               np.linalg.slogdet(Sw)[1] + logdet_R, rtol=1e-9)
    K, Kw = P @ H.T @ np.linalg.inv(S), P @ Gw.T @ np.linalg.inv(Sw)
    np.testing.assert_allclose(K @ y, Kw @ w, rtol=1e-8, atol=1e-14)
    np.testing.assert_allclose(K @ H @ P, Kw @ Gw @ P, rtol=1e-8, atol=1e-18)
    # χ²⊥ against its definition, the residual of the generalised least squares
    full = reduce_measurement(ro, z, None, R)
    assert chi2_perp == pytest.approx(full.chi2_perp, rel=1e-9)


@pytest.mark.parametrize("method", ["ekf", "ukf", "ekf-rts", "iekf"])
def test_reduced_track_equals_the_full_track(recording, method, monkeypatch):
    rec, data = recording
    import dataclasses
    import warnings

    from fbgfilter.rod import SolverOptions
    # every sigma point solved to the solver's tolerance on both paths (the reduced UKF
    # solves the points after the mean to 1e-3 of the curvature-space σ by default, which
    # moves its track by up to 6e-4 σ from the full one; tests/test_sigma_points.py)
    monkeypatch.setattr("fbgfilter.model.SIGMA_POINT_ACCURACY", 0.0)
    # shooting to 1e-12: the two paths solve the rod from different warm starts (the
    # reduced one also from the last solve's shooting Jacobian), so at the default 1e-9
    # Newton can stop one iteration apart, which moves the tracks by ~2e-6 σ
    sensor = dataclasses.replace(rec.sensor, options=SolverOptions(tol=1e-12))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        # one tuned process for both (a well-conditioned S: with the broad rod-scale
        # process the full update's 80 × 80 S has a condition number ~1e10 and its own
        # rounding, not the reduction, sets the agreement)
        tuned = track(sensor, rec.times, data, loads="point:1", method="ekf").process
        kw = dict(loads="point:1", method=method, process=tuned)
        fast = track(sensor, rec.times, data, **kw)
        monkeypatch.setattr(EKFTracker, "reduce_readout", False)
        monkeypatch.setattr(UKFTracker, "reduce_readout", False)
        full = track(sensor, rec.times, data, **kw)
    np.testing.assert_array_equal(fast.rejected, full.rejected)
    # the EKF agrees to rounding on every frame. The UKF's first frames after the
    # snapshot start have a broad prediction (rates unknown): its S, 80 × 80 or 41 × 41,
    # then has a condition number ~1e9 and the two roundings differ by up to ~0.2 σ at
    # frame 3; the difference decays as the filter converges (1e-6 σ by frame 50), so
    # the UKF is compared from frame 50 on.
    start = 50 if method.startswith("ukf") else 0
    scale = np.sqrt(np.diagonal(full.cov, axis1=1, axis2=2))[start:]
    tol = 1e-4 if start else 1e-6
    assert np.max(np.abs(fast.mean - full.mean)[start:] / scale) < tol
    norm = scale[:, :, None] * scale[:, None, :]  # compare as correlations
    assert np.max(np.abs(fast.cov - full.cov)[start:] / norm) < tol
    ok = np.isfinite(full.nis)
    np.testing.assert_array_equal(np.isfinite(fast.nis), ok)
    ok[:start] = False
    np.testing.assert_allclose(fast.nis[ok], full.nis[ok], rtol=tol)
    np.testing.assert_allclose(fast.log_likelihood, full.log_likelihood, rtol=1e-5)
