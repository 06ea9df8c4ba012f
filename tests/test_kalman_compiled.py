"""The compiled per-frame algebra of the Kalman trackers (``estimators.gaussian_compiled``)
against the reference it replaces.

* Each compiled function against its numpy / filterpy counterpart on random matrices:
  the prediction F P Fᵀ + Q, Merwe sigma points (filterpy's), the EKF update (the core's
  ``condition``, Joseph form, with missing rows, a dense R and a constant-velocity
  state), the unscented update (filterpy's ``UnscentedKalmanFilter.update``), the
  covariance test and the force-significance test.
* Whole recordings with faults — NaN gratings, dropped frames, an outlier that gates,
  a burst that loses the track — through EKF, iterated EKF and UKF with
  ``algebra="compiled"`` (the default) and ``algebra="filterpy"``: the same means,
  covariances, NIS, log|S| and flags frame by frame (to ~1e-10 relative), through
  ``run`` and through ``step``; and at wavelength level (the curvature-space reduction).
* The EKF = UKF = textbook Kalman filter reduction on a linear model holds for both.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from fbgfilter.estimators import gaussian_compiled as gc
from fbgfilter.estimators.gaussian import condition
from fbgfilter.estimators.kalman import EKFTracker, UKFTracker
from fbgfilter.estimators.tracking import make_tracker
from fbgfilter.process import ProcessModel
from fbgfilter.rod import SolverOptions
from fbgfilter.scenarios import simulate_scenario

try:  # tests/ importable as a (namespace) package
    from tests.reference import LinearModel, textbook_kf
except ImportError:  # prepend import mode puts tests/ itself on sys.path
    from reference import LinearModel, textbook_kf


def _spd(rng, n, scale=1.0):
    A = rng.standard_normal((n, n))
    return scale * (A @ A.T + n * np.eye(n))


# --------------------------------------------------------------------------- functions
def test_predict_and_sigma_points_equal_numpy_and_filterpy():
    rng = np.random.default_rng(0)
    n = 6
    x, P, Q = rng.standard_normal(n), _spd(rng, n), _spd(rng, n, 0.1)
    F = np.eye(n) + 0.01 * np.eye(n, k=3)
    xp, Pp = gc.predict_linear(x, P, F, Q)
    np.testing.assert_allclose(xp, F @ x, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(Pp, F @ P @ F.T + Q, rtol=1e-13)
    assert np.array_equal(Pp, Pp.T)
    pts = MerweScaledSigmaPoints(n, alpha=0.7, beta=2.0, kappa=0.0)
    sig, ok = gc.merwe_sigma_points(x, P, pts.alpha ** 2 * (n + pts.kappa))
    assert ok
    np.testing.assert_allclose(sig, pts.sigma_points(x, P), rtol=1e-13, atol=1e-13)
    _, ok = gc.merwe_sigma_points(x, -P, 3.0)
    assert not ok


@pytest.mark.parametrize("noise", ["dense", "diagonal"])
def test_linear_update_equals_the_cores_condition(noise):
    """A dense R takes the innovation form (S factorised); a diagonal R the
    information form (p × p factors only): both equal the core's Joseph-form update."""
    rng = np.random.default_rng(1)
    n, p, M = 6, 3, 12  # constant-velocity state: J is with respect to θ only
    x, P = rng.standard_normal(n), _spd(rng, n, 0.1)
    J, h = rng.standard_normal((M, p)), rng.standard_normal(M)
    rows = np.array([0, 2, 3, 5, 6, 7, 9, 11])
    if noise == "dense":
        R = _spd(rng, rows.size, 0.05)  # dense R on the present rows
    else:
        R = np.diag(rng.uniform(0.01, 0.3, rows.size))
    z = rng.standard_normal(rows.size)
    H = np.zeros((rows.size, n))
    H[:, :p] = J[rows]
    ref = condition(x, P, z, h[rows], H, R)
    mean, cov, K, C, y, nis, logdet, ok = gc.linear_update(x, P, z, h, J, rows, R)
    assert ok
    for got, want in ((mean, ref.mean), (cov, ref.cov), (K, ref.gain), (C, ref.gain @ ref.S),
                      (y, ref.y)):
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-13)
    assert nis == pytest.approx(ref.nis, rel=1e-11)
    assert logdet == pytest.approx(ref.logdet, rel=1e-11)
    # S not positive definite: flagged, not a wrong number
    *_, ok = gc.linear_update(x, P, z, h, J, rows, -np.eye(rows.size) * 1e3)
    assert not ok


@pytest.mark.parametrize("noise", ["dense", "diagonal"])
def test_unscented_update_equals_filterpys(noise):
    """A dense R factorises S; a diagonal R uses Woodbury's identity with the U × U
    matrix of the distinct measurement points: both equal filterpy's update."""
    rng = np.random.default_rng(2)
    n, p, m = 6, 3, 10
    x, P = rng.standard_normal(n), _spd(rng, n, 0.1)
    R = _spd(rng, m, 0.02) if noise == "dense" else np.diag(rng.uniform(0.01, 0.1, m))
    A = rng.standard_normal((m, p))

    def hx(s):
        return np.sin(A @ s[:p])

    pts = MerweScaledSigmaPoints(n, alpha=min(1.0, np.sqrt(3.0 / n)), beta=2.0, kappa=0.0)
    ukf = UnscentedKalmanFilter(dim_x=n, dim_z=m, dt=0.0, hx=hx, fx=lambda s, dt: s,
                                points=pts)
    ukf.x, ukf.P = x.copy(), P.copy()
    ukf.sigmas_f = pts.sigma_points(x, P)
    z = rng.standard_normal(m)
    ukf.update(z, R=R)
    sig, _ = gc.merwe_sigma_points(x, P, pts.alpha ** 2 * n)
    # only the points that move θ are evaluated: 0, 1..p, n+1..n+p
    solved = np.r_[0, 1:p + 1, n + 1:n + p + 1]
    src = np.zeros(2 * n + 1, dtype=np.int64)
    src[1:p + 1] = np.arange(1, p + 1)
    src[n + 1:n + p + 1] = np.arange(p + 1, 2 * p + 1)
    Zu = np.array([hx(s) for s in sig[solved]])
    mean, cov, K, C, y, nis, logdet, ok = gc.unscented_update(
        x, P, sig, Zu, src, np.arange(m), z, R, pts.Wm, pts.Wc)
    assert ok
    for got, want in ((mean, ukf.x), (cov, ukf.P), (K, ukf.K), (C, ukf.K @ ukf.S),
                      (y, ukf.y)):
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-13)
    assert nis == pytest.approx(float(ukf.y @ ukf.SI @ ukf.y), rel=1e-10)
    assert logdet == pytest.approx(np.linalg.slogdet(ukf.S)[1], rel=1e-11)


def test_covariance_and_force_tests():
    rng = np.random.default_rng(3)
    P = _spd(rng, 5)
    Ps, ok = gc.symmetric_positive_definite(P + 1e-9 * np.triu(np.ones((5, 5)), 1))
    assert ok and np.array_equal(Ps, Ps.T)
    _, ok = gc.symmetric_positive_definite(np.diag([1.0, -1e-9, 1.0]))
    assert not ok
    _, ok = gc.symmetric_positive_definite(np.full((2, 2), np.nan))
    assert not ok
    x = np.array([0.1, 0.3, -0.2, 0.0])
    fi = np.array([1, 2])
    for snr in (0.5, 3.0, 30.0):
        f = x[fi]
        g = f / np.linalg.norm(f)
        want = f @ f >= snr ** 2 * (g @ P[np.ix_(fi, fi)] @ g)
        assert gc.force_significant(x, P[:4, :4], fi, snr) == want
    assert not gc.force_significant(np.zeros(4), P[:4, :4], fi, 3.0)


# --------------------------------------------------------------------------- recordings
def _faulty_recording(level="curvature", frames=120):
    rng = np.random.default_rng(11)
    rec = simulate_scenario("moving-contact", rng=rng, frames=frames, level=level)
    Z = rec.data.reshape(frames, -1).copy()
    m = Z.shape[1]
    Z[10, :m // 3] = np.nan  # NaN gratings
    Z[25, [1, 5, 6]] = np.nan
    Z[40] = np.nan  # dropped frames
    Z[41] = np.nan
    scale = np.nanstd(Z[:, 0])
    Z[60, 3:9] += 40.0 * scale  # an outlier that gates
    Z[90:95, :] += 25.0 * scale  # a burst: the track is lost, re-acquired at frame 95
    return rec, Z


def _assert_same(a, b, rtol=1e-9):
    """Frame-by-frame agreement of two EstimateSeries to ``rtol`` of each component's
    scale over the recording (largest |mean| and largest standard deviation)."""
    sd = np.sqrt(np.max(np.einsum("tii->ti", a.cov), axis=0))
    scale = np.max(np.abs(a.mean), axis=0) + sd
    np.testing.assert_allclose(a.mean / scale, b.mean / scale, rtol=0, atol=rtol)
    np.testing.assert_allclose(a.cov / np.outer(sd, sd), b.cov / np.outer(sd, sd),
                               rtol=0, atol=rtol)
    np.testing.assert_allclose(a.nis, b.nis, rtol=rtol)
    np.testing.assert_allclose(a.diagnostics["log_likelihood_steps"],
                               b.diagnostics["log_likelihood_steps"], rtol=rtol)
    for key in ("gated", "dropped", "solver_failed", "reacquired"):
        assert np.array_equal(a.diagnostics[key], b.diagnostics[key]), key


@pytest.mark.parametrize("method", ["ekf", "iekf", "ukf"])
def test_compiled_algebra_equals_filterpy_on_a_faulty_recording(method, monkeypatch):
    # the UKF's sigma points solved to the solver's tolerance (not to 1e-3 of the
    # curvature noise, the default): the two algebras then see the same rod to ~1e-13
    # and agree to rounding (with the default accuracy they agree to ~1e-8 of scale)
    monkeypatch.setattr("fbgfilter.model.SIGMA_POINT_ACCURACY", 0.0)
    rec, Z = _faulty_recording()
    # shooting to 1e-12: filterpy's and the compiled sigma points differ in rounding,
    # and Newton from the previous frame's shooting Jacobian can then stop one
    # iteration apart, which at the default 1e-9 leaves differences of that size
    model = dataclasses.replace(rec.sensor.model("point:1"),
                                options=SolverOptions(tol=1e-12))
    proc = ProcessModel("constant_velocity", np.array([3e-3, 9e-3, 9e-3]))
    x0 = np.r_[rec.truth[0, :3], 0.0, 0.0, 0.0]
    P0 = np.diag([1e-5, 1e-4, 1e-4, 1e-3, 1e-3, 1e-3])
    runs = {}
    for algebra in ("compiled", "filterpy"):
        trk = make_tracker(method, model=model, process=proc, prior_mean=x0,
                           prior_cov=P0, algebra=algebra)
        runs[algebra] = trk.run(rec.times, Z)
    a, b = runs["compiled"], runs["filterpy"]
    d = a.diagnostics
    # the faults were exercised: missing rows, dropped frames, a gated outlier, a lost
    # track re-acquired
    assert d["n_valid"][10] < model.n_meas and d["dropped"][40] and d["gated"][60]
    assert d["gated"][90:95].all() and d["reacquired"][95] and not d["gated"][96:].any()
    _assert_same(a, b)
    # online: step gives the same as run
    trk = make_tracker(method, model=model, process=proc, prior_mean=x0, prior_cov=P0)
    ests = [trk.step(t, z) for t, z in zip(rec.times, Z)]
    np.testing.assert_allclose(np.array([e.mean for e in ests]), a.mean, rtol=1e-12,
                               atol=1e-15)
    np.testing.assert_allclose(np.array([e.diagnostics["nis"] for e in ests]), a.nis,
                               rtol=1e-12)


@pytest.mark.parametrize("method", ["ekf", "ukf"])
def test_compiled_algebra_equals_filterpy_at_wavelength_level(method, monkeypatch):
    monkeypatch.setattr("fbgfilter.model.SIGMA_POINT_ACCURACY", 0.0)
    rec, Z = _faulty_recording(level="wavelength")
    # every point and the shooting to 1e-12, as on the curvature-level recording
    model = dataclasses.replace(rec.sensor.model("point:1"),
                                options=SolverOptions(tol=1e-12))
    proc = ProcessModel("random_walk", np.array([3e-3, 9e-3, 9e-3, 1e-2]))  # with dT
    x0, P0 = np.r_[rec.truth[0, :3], 0.0], np.diag([1e-5, 1e-4, 1e-4, 1.0])
    a, b = (make_tracker(method, model=model, process=proc, prior_mean=x0, prior_cov=P0,
                         algebra=algebra).run(rec.times, Z)
            for algebra in ("compiled", "filterpy"))
    _assert_same(a, b)


@pytest.mark.parametrize("level,scenario", [("curvature", "moving-contact"),
                                            ("wavelength", "moving-contact"),
                                            ("curvature", "appear-disappear")])
def test_lean_ukf_frame_equals_the_general_path(level, scenario, monkeypatch):
    """The UKF's lean frame (two compiled calls around the rod, for a plain frame) gives
    the general path's track, with every default: on faulty recordings (missing rows,
    dropped frames, a gated outlier, a lost track re-acquired) at both levels and on a
    load that comes and goes (its location frozen by the consider update while absent).
    The lean path must take the plain frames and hand every event to the general one."""
    import warnings

    from fbgfilter.estimators.tracking import track
    rng = np.random.default_rng(5)
    rec = simulate_scenario(scenario, rng=rng, frames=160, level=level)
    Z = rec.data.reshape(160, -1).copy()
    sd = np.sqrt(np.diag(rec.sensor.model("point:1").noise_cov))
    Z[30, :5] = np.nan
    Z[50] = np.nan
    Z[70, 3:9] += 40.0 * sd[3:9]  # an outlier
    # a burst of gross errors (signs alternating: no common mode, which at wavelength
    # level a temperature change would explain) that loses the track
    Z[100:106, :] += 25.0 * sd * np.where(np.arange(Z.shape[1]) % 2, 1.0, -1.0)
    data = Z.reshape(rec.data.shape)
    taken = []
    lean = UKFTracker._lean_frame

    def counted(self, t, z):
        out = lean(self, t, z)
        taken.append(out is not None)
        return out

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        proc = track(rec.sensor, rec.times, data, loads="point:1", method="ekf").process
        monkeypatch.setattr(UKFTracker, "_lean_frame", counted)
        a = track(rec.sensor, rec.times, data, loads="point:1", method="ukf", process=proc)
        monkeypatch.setattr(UKFTracker, "_lean_frame", lambda self, t, z: None)
        b = track(rec.sensor, rec.times, data, loads="point:1", method="ukf", process=proc)
    taken = np.array(taken)
    d = a.diagnostics
    events = d["dropped"] | d["gated"] | d["reacquired"] | (d["n_valid"] < Z.shape[1])
    # the general path: the first (settling) frames, the events and their settling
    # frames, and while a load is absent its location's variance at its cap (a bound)
    assert taken.size == 160 and taken.mean() > (0.5 if scenario == "appear-disappear"
                                                 else 0.8)
    assert not np.any(taken & (d["dropped"] | (d["n_valid"] < Z.shape[1])))
    assert d["gated"][70] and d["gated"][100:105].all() and d["reacquired"][105]
    # ... and then settles: re-acquired at most twice more (a settling frame beyond the
    # gate is judged by its nonlinear NIS, ``_KalmanTracker._rescued``; without it the
    # UKF re-acquired on every frame up to frame 153 of this recording)
    assert d["reacquired"][106:].sum() <= 2 and not d["gated"][106:].any()
    assert events.sum() >= 8
    if scenario == "appear-disappear":  # the load's absence exercised the consider update
        absent = ~np.any(rec.truth[:, 1:3] != 0, axis=1)
        assert absent.sum() > 20
    _assert_same(a, b, rtol=1e-12)
    np.testing.assert_array_equal(a.rejected, b.rejected)


def test_lean_frame_points_flags_a_bound_an_indefinite_prediction_and_missing_rows():
    x = np.array([0.05, 1.0, 0.1, 0.0])
    P = np.diag([1e-4, 1e-2, 1e-2, 1e-3])
    F, Q = np.eye(4), np.diag([1e-6, 1e-6, 1e-6, 1e-6])
    solved = np.array([0, 1, 2, 3, 4, 5, 6], dtype=np.int64)
    sig, theta = np.empty((9, 4)), np.empty((7, 3))
    idx = np.array([0], dtype=np.int64)
    # a plain prediction: the sigma points of filterpy's construction
    xp, Pp = np.empty(4), np.empty((4, 4))
    z = np.ones(5)
    status = gc.unscented_frame_points(x, P, F, Q, 3.0, solved, idx,
                                       np.array([[0.0], [0.2], [1.0]]), sig, theta, xp,
                                       Pp, z)
    assert status == 0
    np.testing.assert_allclose(xp, F @ x, rtol=1e-15)
    np.testing.assert_allclose(Pp, F @ P @ F.T + Q, rtol=1e-14)
    ref = MerweScaledSigmaPoints(4, alpha=np.sqrt(3 / 4), beta=2.0, kappa=0.0)
    np.testing.assert_allclose(sig, ref.sigma_points(xp, Pp), rtol=1e-13, atol=1e-15)
    np.testing.assert_array_equal(theta, sig[solved, :3])
    # the location's variance above its cap, the mean outside the bounds, P' indefinite
    for lo, hi, cap in ((0.0, 0.2, 1e-5), (0.06, 0.2, 1.0)):
        assert gc.unscented_frame_points(x, P, F, Q, 3.0, solved, idx,
                                         np.array([[lo], [hi], [cap]]), sig, theta, xp,
                                         Pp, z) == 1
    bad = P.copy()
    bad[1, 2] = bad[2, 1] = 1.0
    assert gc.unscented_frame_points(x, bad, F, Q, 3.0, solved, idx,
                                     np.array([[0.0], [0.2], [1.0]]), sig, theta, xp,
                                     Pp, z) == 2
    # a missing row (NaN) or an infinity in the frame: the general path
    for bad_z in (np.array([1.0, np.nan, 2.0]), np.array([np.inf, 1.0])):
        assert gc.unscented_frame_points(x, P, F, Q, 3.0, solved, idx,
                                         np.array([[0.0], [0.2], [1.0]]), sig, theta, xp,
                                         Pp, bad_z) == 3


def _linear_problem(kind, rng, T=30, m=6, n=3):
    A = rng.standard_normal((m, n))
    b = rng.standard_normal(m)
    R = np.diag(rng.uniform(0.05, 0.2, m))
    proc = ProcessModel(kind, np.array([0.3, 0.1, 0.05]))
    times = np.cumsum(rng.uniform(0.05, 0.3, T))
    Z = A @ rng.standard_normal((n, T)) + b[:, None]
    Z = Z.T + 0.3 * rng.standard_normal((T, m))
    Z[5, [1, 4]] = np.nan
    Z[9] = np.nan
    return LinearModel(A, b, noise_cov=R), proc, times, Z, R


@pytest.mark.parametrize("algebra", ["compiled", "filterpy"])
@pytest.mark.parametrize("kind", ["random_walk", "constant_velocity"])
def test_ekf_equals_ukf_equals_kalman_filter_for_both_algebras(kind, algebra):
    model, proc, times, Z, R = _linear_problem(kind, np.random.default_rng(4))
    ns = proc.n_state
    x0, P0 = np.zeros(ns), 4.0 * np.eye(ns)
    ref = textbook_kf(model, proc, x0, P0, times, Z)
    for cls in (EKFTracker, UKFTracker):
        s = cls(model=model, process=proc, prior_mean=x0, prior_cov=P0, gate=None,
                algebra=algebra).run(times, Z)
        np.testing.assert_allclose(s.mean, ref["x"], rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(s.cov, ref["P"], rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(s.nis, ref["nis"], rtol=1e-8)
        assert s.log_likelihood == pytest.approx(ref["log_likelihood"], rel=1e-8)


def test_unknown_algebra_is_a_value_error():
    model, proc, times, Z, R = _linear_problem("random_walk", np.random.default_rng(5))
    for cls in (EKFTracker, UKFTracker):
        with pytest.raises(ValueError, match="algebra"):
            cls(model=model, process=proc, prior_mean=np.zeros(3), prior_cov=np.eye(3),
                algebra="numpy")
