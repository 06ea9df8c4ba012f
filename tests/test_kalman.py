"""Kalman trackers (fbgfilter.estimators.kalman) against independent references.

* Reductions on a linear-Gaussian model: EKF = iterated EKF = UKF = the textbook Kalman
  filter of tests/reference.py, and their RTS versions = its textbook RTS smoother (random walk and
  constant velocity, irregular time steps, missing rows, dropped frames).
* The batched UKF equals filterpy's own UnscentedKalmanFilter (hx called per sigma
  point) on a nonlinear model.
* NIS gating, re-acquisition, location constraints, covariance health over 10⁴ steps with
  faults (the 10⁵-step run is in benchmarks/bench_tracking.py), input validation.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

import fbgfilter as fg
from fbgfilter.estimators.kalman import EKFTracker, UKFTracker, rts_smooth
from fbgfilter.process import ProcessModel

try:  # tests/ importable as a (namespace) package
    from tests.reference import LinearModel, SineModel, textbook_kf, textbook_rts
except ImportError:  # prepend import mode puts tests/ itself on sys.path
    from reference import LinearModel, SineModel, textbook_kf, textbook_rts


def _linear_problem(kind, rng, T=40, m=6, n=3):
    A = rng.standard_normal((m, n))
    b = rng.standard_normal(m)
    R = np.diag(rng.uniform(0.05, 0.2, m))
    model = LinearModel(A, b, noise_cov=R)
    q = np.array([0.3, 0.1, 0.05])[:n]
    proc = ProcessModel(kind, q)
    ns = proc.n_state
    times = np.cumsum(rng.uniform(0.05, 0.3, T))  # irregular steps
    x_true = rng.standard_normal(ns)
    Z = np.empty((T, m))
    for k in range(T):
        if k:
            dt = times[k] - times[k - 1]
            x_true = proc.transition(dt) @ x_true + np.linalg.cholesky(proc.noise(dt)) @ \
                rng.standard_normal(ns)
        Z[k] = A @ x_true[:n] + b + np.sqrt(np.diag(R)) * rng.standard_normal(m)
    Z[5, [1, 4]] = np.nan  # missing rows
    Z[9] = np.nan  # dropped frame
    Z[17, 0] = np.nan
    x0 = np.zeros(ns)
    P0 = 4.0 * np.eye(ns)
    return model, proc, x0, P0, R, times, Z


TRACKERS = {
    "ekf": lambda **kw: EKFTracker(**kw),
    "iekf": lambda **kw: EKFTracker(iterations=4, **kw),
    "ukf": lambda **kw: UKFTracker(**kw),
    "ukf-small-alpha": lambda **kw: UKFTracker(alpha=0.3, kappa=1.0, **kw),
}


# --------------------------------------------------------------------------- reductions
@pytest.mark.parametrize("kind", ["random_walk", "constant_velocity"])
@pytest.mark.parametrize("name", list(TRACKERS))
def test_filters_equal_textbook_kalman_filter_on_linear_model(kind, name):
    rng = np.random.default_rng(1)
    model, proc, x0, P0, R, times, Z = _linear_problem(kind, rng)
    ref = textbook_kf(model, proc, x0, P0, times, Z)
    trk = TRACKERS[name](model=model, process=proc, prior_mean=x0, prior_cov=P0,
                         gate=None)
    s = trk.run(times, Z)
    np.testing.assert_allclose(s.mean, ref["x"], rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(s.cov, ref["P"], rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(s.nis, ref["nis"], rtol=1e-8, equal_nan=True)
    assert s.log_likelihood == pytest.approx(ref["log_likelihood"], rel=1e-9)
    assert s.rejected[9] and not s.rejected[5] and s.rejected.sum() == 1
    assert s.names[: model.n_params] == model.names
    if kind == "constant_velocity":
        assert s.names[model.n_params:] == tuple(f"{nm}.rate" for nm in model.names)


@pytest.mark.parametrize("kind", ["random_walk", "constant_velocity"])
@pytest.mark.parametrize("name", ["ekf", "iekf", "ukf"])
def test_rts_equals_textbook_smoother_on_linear_model(kind, name):
    rng = np.random.default_rng(2)
    model, proc, x0, P0, R, times, Z = _linear_problem(kind, rng)
    ref = textbook_kf(model, proc, x0, P0, times, Z)
    xs, Ps = textbook_rts(ref["x"], ref["P"], ref["xp"], ref["Pp"], ref["F"])
    trk = TRACKERS[name](model=model, process=proc, prior_mean=x0, prior_cov=P0,
                         gate=None, smooth=True)
    s = trk.run(times, Z)
    np.testing.assert_allclose(s.mean, xs, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(s.cov, Ps, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(s.diagnostics["filtered_mean"], ref["x"], rtol=1e-8, atol=1e-10)
    assert s.diagnostics["smoothed"]
    # the last smoothed frame is the filtered one; earlier ones are more certain
    np.testing.assert_allclose(s.mean[-1], ref["x"][-1], rtol=1e-10)
    assert np.all(np.trace(s.cov, axis1=1, axis2=2) <= np.trace(ref["P"], axis1=1, axis2=2)
                  * (1 + 1e-9))


def test_rts_smooth_function_uses_each_steps_transition():
    """A 1-D constant-velocity example with very different steps: the backward pass must
    use F(dt_k) per step (what filterpy's UKF.rts_smoother gets wrong for Q)."""
    rng = np.random.default_rng(3)
    model, proc, x0, P0, R, times, Z = _linear_problem("constant_velocity", rng, T=20)
    Z = Z[:12]
    times = np.array([0.0, 0.01, 0.02, 1.0, 1.01, 3.0, 3.5, 3.51, 5.0, 5.2, 9.0, 9.1])
    ref = textbook_kf(model, proc, x0, P0, times, Z)
    xs, Ps = rts_smooth(ref["x"], ref["P"], ref["xp"], ref["Pp"], ref["F"])
    xs_ref, Ps_ref = textbook_rts(ref["x"], ref["P"], ref["xp"], ref["Pp"], ref["F"])
    np.testing.assert_allclose(xs, xs_ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(Ps, Ps_ref, rtol=1e-9, atol=1e-12)


def test_batched_ukf_equals_filterpy_ukf_on_nonlinear_model():
    """The plain update (``posterior_check`` off) equals filterpy's UKF."""
    from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

    rng = np.random.default_rng(4)
    A = 0.5 * rng.standard_normal((5, 3))
    R = 0.01 * np.eye(5)
    model = SineModel(A, rng.standard_normal(5), noise_cov=R)
    proc = ProcessModel("constant_velocity", [0.2, 0.1, 0.3])
    times = np.cumsum(rng.uniform(0.05, 0.2, 25))
    Z = np.sin(rng.standard_normal((25, 3)) @ A.T) + 0.1 * rng.standard_normal((25, 5))
    x0, P0 = np.zeros(6), np.eye(6)
    for alpha, beta, kappa in [(1.0, 2.0, 0.0), (0.5, 2.0, 1.0)]:
        ours = UKFTracker(model=model, process=proc, prior_mean=x0, prior_cov=P0,
                          gate=None, alpha=alpha, beta=beta, kappa=kappa)
        ours.posterior_check = False  # the plain unscented update, as filterpy's
        pts = MerweScaledSigmaPoints(6, alpha=alpha, beta=beta, kappa=kappa)
        ref = UnscentedKalmanFilter(dim_x=6, dim_z=5, dt=0.1,
                                    hx=lambda x: model.evaluate(x[None, :3]).z[0],
                                    fx=lambda x, dt: proc.transition(dt) @ x, points=pts)
        ref.x, ref.P, ref.R = x0.copy(), P0.copy(), R
        for k, t in enumerate(times):
            dt = 0.0 if k == 0 else t - times[k - 1]
            ref.Q = proc.noise(dt)
            ref.predict(dt=dt)
            ref.update(Z[k])
            est = ours.step(t, Z[k])
            np.testing.assert_allclose(est.mean, ref.x, rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(est.cov, ref.P, rtol=1e-8, atol=1e-12)


def _map_gradient(model, x, x0, P0, z, R):
    ev = model.evaluate(x, jacobian=True)
    return np.linalg.solve(P0, x - x0) - ev.jacobian[0].T @ np.linalg.solve(R, z - ev.z[0])


@pytest.mark.parametrize("name", ["ekf", "ukf"])
def test_broad_prediction_update_reaches_the_map_where_one_linearisation_does_not(name):
    """One very informative measurement from a vague prior (the first frame, a
    re-acquisition, a load's birth): the single EKF linearisation and the single UKF
    spread land far from the posterior mode — the plain update (``posterior_check`` off)
    is off by > 1e-2, the default checks its posterior against the nonlinear model and
    reaches the MAP (its optimality condition, independent of the filter's algebra);
    the iterated EKF reaches it too. The frame's NIS stays the prediction's."""
    A = np.array([[1.0, 0.2], [0.3, 1.0], [0.5, -0.4]])
    R = 1e-6 * np.eye(3)
    model = SineModel(A, np.zeros(3), noise_cov=R)
    proc = ProcessModel("random_walk", [1e-3, 1e-3])
    theta = np.array([0.6, -0.3])
    z = model.evaluate(theta).z[0]
    x0, P0 = np.zeros(2), 0.5 * np.eye(2)
    kw = dict(model=model, process=proc, prior_mean=x0, prior_cov=P0, gate=None)
    plain = TRACKERS[name](**kw)
    plain.posterior_check = False
    one = plain.step(0.0, z)
    checked = TRACKERS[name](**kw).step(0.0, z)
    iekf = EKFTracker(iterations=30, step_tol=1e-9, **kw).step(0.0, z)
    assert np.linalg.norm(one.mean - theta) > 1e-2
    assert np.linalg.norm(iekf.mean - theta) < 1e-3
    assert np.linalg.norm(checked.mean - theta) < 1e-3
    scale = np.linalg.norm(np.linalg.solve(P0, theta - x0))
    for est in (iekf, checked):
        assert np.linalg.norm(_map_gradient(model, est.mean, x0, P0, z, R)) < 1e-4 * scale
    assert checked.diagnostics["nis"] == pytest.approx(one.diagnostics["nis"], rel=1e-12)
    # its covariance is the Laplace one at the MAP: (P0⁻¹ + JᵀR⁻¹J)⁻¹
    J = model.evaluate(checked.mean, jacobian=True).jacobian[0]
    laplace = np.linalg.inv(np.linalg.inv(P0) + J.T @ np.linalg.solve(R, J))
    np.testing.assert_allclose(checked.cov, laplace, rtol=1e-2)


def test_posterior_check_leaves_a_narrow_prediction_alone():
    """A steady track (prediction hardly wider than the posterior): no update is redone,
    the results equal the plain filter's exactly."""
    A = np.array([[1.0, 0.2], [0.3, 1.0], [0.5, -0.4]])
    R = 1e-4 * np.eye(3)
    model = SineModel(A, np.zeros(3), noise_cov=R)
    proc = ProcessModel("random_walk", [1e-4, 1e-4])
    rng = np.random.default_rng(5)
    times = np.arange(30) * 0.01
    truth = np.array([0.6, -0.3]) + 1e-3 * np.cumsum(rng.standard_normal((30, 2)), axis=0)
    Z = np.stack([model.evaluate(x).z[0] for x in truth]) + 1e-2 * rng.standard_normal((30, 3))
    kw = dict(model=model, process=proc, prior_mean=truth[0], prior_cov=1e-4 * np.eye(2))
    for name in ("ekf", "ukf"):
        checked = TRACKERS[name](**kw)
        plain = TRACKERS[name](**kw)
        plain.posterior_check = False
        a, b = checked.run(times, Z), plain.run(times, Z)
        assert a.diagnostics["n_refined"] == 0
        np.testing.assert_array_equal(a.mean, b.mean)


# --------------------------------------------------------------------------- gating
@pytest.mark.parametrize("name", ["ekf", "iekf", "ukf"])
def test_outlier_frame_is_gated_and_equals_skipping_it(name):
    rng = np.random.default_rng(5)
    model, proc, x0, P0, R, times, Z = _linear_problem("random_walk", rng)
    Z = Z.copy()
    Z[20] += 40.0 * np.sqrt(np.diag(R))  # gross error
    ref = textbook_kf(model, proc, x0, P0, times, Z, skip=(20,))
    trk = TRACKERS[name](model=model, process=proc, prior_mean=x0, prior_cov=P0)
    s = trk.run(times, Z)
    assert s.rejected[20] and s.diagnostics["gated"][20]
    assert s.diagnostics["gated"].sum() == 1
    assert s.nis[20] > chi2.ppf(0.999, model.n_meas)
    np.testing.assert_allclose(s.mean, ref["x"], rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(s.cov, ref["P"], rtol=1e-8, atol=1e-10)


def test_gate_none_accepts_everything_and_jump_is_reacquired():
    rng = np.random.default_rng(6)
    A = rng.standard_normal((6, 2))
    model = LinearModel(A, np.zeros(6), noise_cov=0.01 * np.eye(6))
    proc = ProcessModel("random_walk", [1e-4, 1e-4])
    times = np.arange(60) * 0.1
    theta = np.where(times[:, None] < 3.0, [0.0, 0.0], [5.0, -5.0])  # a real jump
    Z = theta @ A.T + 0.1 * rng.standard_normal((60, 6))
    kw = dict(model=model, process=proc, prior_mean=np.zeros(2), prior_cov=np.eye(2))
    s = EKFTracker(max_rejections=5, **kw).run(times, Z)
    gated = s.diagnostics["gated"]
    assert gated[30:35].all() and not gated[35:].any()  # 5 rejections, then re-acquired
    np.testing.assert_allclose(s.mean[-1], [5.0, -5.0], atol=0.1)
    s_none = EKFTracker(gate=None, **kw).run(times, Z)
    assert not s_none.rejected.any()
    s_never = EKFTracker(max_rejections=None, **kw).run(times, Z)
    assert s_never.diagnostics["gated"][30:].all()  # lost for good without re-acquisition


# --------------------------------------------------------------------------- constraints, health
@pytest.mark.parametrize("cls", [EKFTracker, UKFTracker])
def test_unobservable_location_is_clipped_and_its_variance_bounded(cls):
    """θ = (s, fx, fy) with s unobservable (zero column): s stays on the rod, its variance
    is capped at L²/12 while the forces are still estimated."""
    L = 0.2
    lm = fg.LoadModel(length=L, n_point=1)
    rng = np.random.default_rng(7)
    A = np.zeros((6, 3))
    A[:, 1:] = rng.standard_normal((6, 2))
    model = LinearModel(A, np.zeros(6), noise_cov=1e-4 * np.eye(6), load_model=lm)
    proc = ProcessModel("random_walk", [1.0, 1e-4, 1e-4])  # s would wander far
    times = np.arange(400) * 0.05
    f = np.array([0.3, -0.2])
    Z = (A[:, 1:] @ f)[None] + 0.01 * rng.standard_normal((400, 6))
    trk = cls(model=model, process=proc, prior_mean=[0.1, 0.0, 0.0],
              prior_cov=np.diag([1e-4, 1.0, 1.0]))
    s = trk.run(times, Z)
    assert np.all((s.mean[:, 0] >= 0) & (s.mean[:, 0] <= L))
    assert s.cov[:, 0, 0].max() <= L ** 2 / 12 * (1 + 1e-12)
    assert s.cov[-1, 0, 0] == pytest.approx(L ** 2 / 12, rel=1e-9)
    np.testing.assert_allclose(s.mean[-1, 1:], f, atol=0.01)
    for P in s.cov[::50]:
        np.linalg.cholesky(P)


def _is_spd(P):
    if not np.array_equal(P, P.T):
        return False
    try:
        np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        return False
    return True


@pytest.mark.parametrize("cls", [EKFTracker, UKFTracker])
def test_covariance_stays_spd_over_many_steps_with_faults(cls):
    """10⁴ steps of an ill-conditioned problem (very precise measurements, a direction
    measured only weakly, state scales 1e-4..1e2, irregular steps) with NaN rows, dropped
    frames and outliers injected. (The 10⁵-step version runs in the benchmark.)"""
    rng = np.random.default_rng(8)
    T = 10_000
    scale = np.array([1e-4, 1.0, 1e2])
    A = rng.standard_normal((8, 3)) / scale
    A[:, 2] *= 1e-6  # nearly unobservable component
    model = LinearModel(A, np.zeros(8), noise_cov=1e-8 * np.eye(8))
    proc = ProcessModel("constant_velocity", (1e-3 * scale) ** 2)
    times = np.cumsum(rng.uniform(1e-4, 1e-2, T))
    Z = 1e-4 * rng.standard_normal((T, 8))
    Z[rng.random((T, 8)) < 0.1] = np.nan
    Z[rng.random(T) < 0.05] = np.nan
    bad = rng.random(T) < 0.02
    Z[bad] += 1e3
    trk = cls(model=model, process=proc, prior_mean=np.zeros(6),
              prior_cov=np.diag(np.r_[scale, scale] ** 2))
    ok = True
    for k in range(T):
        est = trk.step(times[k], Z[k])
        if k % 97 == 0 or k == T - 1:
            ok &= _is_spd(est.cov) and np.all(np.isfinite(est.mean))
    assert ok
    assert np.all(np.isfinite(est.cov))


# --------------------------------------------------------------------------- interface
def test_step_and_run_agree_and_step_diagnostics():
    rng = np.random.default_rng(9)
    model, proc, x0, P0, R, times, Z = _linear_problem("random_walk", rng, T=20)
    kw = dict(model=model, process=proc, prior_mean=x0, prior_cov=P0)
    s = UKFTracker(**kw).run(times, Z)
    trk = UKFTracker(**kw)
    ests = [trk.step(t, z if np.isfinite(z).any() else None) for t, z in zip(times, Z)]
    np.testing.assert_allclose(np.array([e.mean for e in ests]), s.mean, rtol=1e-12)
    assert ests[9].diagnostics["dropped"] and ests[9].diagnostics["rejected"]
    assert np.isnan(ests[9].diagnostics["nis"])
    assert ests[5].diagnostics["n_valid"] == model.n_meas - 2
    assert ests[3].time == times[3]
    trk.reset()
    np.testing.assert_allclose(trk.step(times[0], Z[0]).mean, s.mean[0], rtol=1e-12)


def test_bad_arguments_raise_value_errors():
    model = LinearModel(np.eye(3), np.zeros(3), noise_cov=np.eye(3))
    proc = ProcessModel("random_walk", [1.0, 1.0, 1.0])
    good = dict(model=model, process=proc, prior_mean=np.zeros(3), prior_cov=np.eye(3))
    for key, value, word in [("prior_mean", np.zeros(2), "prior_mean"),
                             ("prior_cov", -np.eye(3), "prior_cov"),
                             ("model", LinearModel(np.eye(3), noise_cov=np.eye(2)), "noise_cov"),
                             ("model", LinearModel(np.eye(3)), "noise_cov"),  # R unknown
                             ("prior_mean", [np.nan, 0, 0], "prior_mean"),
                             ("gate", 1.5, "gate"),
                             ("process", ProcessModel("random_walk", [1.0]), "process")]:
        with pytest.raises(ValueError, match=word):
            EKFTracker(**{**good, key: value})
    with pytest.raises(ValueError, match="iterations"):
        EKFTracker(**good, iterations=0)
    with pytest.raises(ValueError, match="alpha"):
        UKFTracker(**good, alpha=-1.0)
    with pytest.raises(ValueError, match="noise_cov"):
        UKFTracker(**{**good, "model": LinearModel(np.eye(3))})
    with pytest.raises(TypeError):  # one keyword-only signature: no positional arguments
        EKFTracker(model, proc, np.zeros(3), np.eye(3))
    trk = EKFTracker(**good)
    trk.step(1.0, np.zeros(3))
    with pytest.raises(ValueError, match="t must increase"):
        trk.step(0.5, np.zeros(3))
    with pytest.raises(ValueError, match="shape"):
        trk.step(2.0, np.zeros(4))
    with pytest.raises(ValueError, match="inf"):
        trk.step(2.0, [np.inf, 0, 0])
    with pytest.raises(ValueError, match="measurements"):
        EKFTracker(**good).run([0.0, 1.0], np.zeros((3, 3)))
    with pytest.raises(ValueError, match="increasing"):
        EKFTracker(**good).run([0.0, 0.0], np.zeros((2, 3)))


def test_guard_covariance_floors_eigenvalues_and_stays_exactly_symmetric():
    from fbgfilter.estimators.sequential import guard_covariance

    rng = np.random.default_rng(12)
    V = np.linalg.qr(rng.standard_normal((6, 6)))[0]
    P = (V * np.array([1e2, 1.0, 1e-3, 1e-9, -1e-6, -2.0])) @ V.T   # indefinite
    G = guard_covariance(P)
    assert np.array_equal(G, G.T)
    w = np.linalg.eigvalsh(G)
    assert w.min() > 0 and w.min() == pytest.approx(1e-12 * 1e2, rel=1e-3)
    np.testing.assert_allclose(w[-3:], [1e-3, 1.0, 1e2], rtol=1e-9)
    # a positive-definite input comes back (symmetrised) unchanged
    S = (V * np.array([3.0, 2.0, 1.0, 0.5, 0.1, 0.01])) @ V.T
    np.testing.assert_allclose(guard_covariance(S), 0.5 * (S + S.T), rtol=0, atol=0)


def test_ekf_update_is_the_gaussian_core():
    """One EKF in the code: the tracker's update is gaussian.condition (checked against
    filterpy's ExtendedKalmanFilter.update in tests/test_gaussian.py)."""
    from fbgfilter.estimators import gaussian, kalman

    assert kalman.condition is gaussian.condition
    assert kalman.rts_smooth is gaussian.rts_smooth
