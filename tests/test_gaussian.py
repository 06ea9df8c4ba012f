"""The Gaussian-update core (fbgfilter.estimators.gaussian) against textbook references.

* condition = the textbook Kalman update (and filterpy's ExtendedKalmanFilter.update,
  Joseph form, with or without a subset of rows);
* iterated condition on a linear model = one update; on a nonlinear one it reaches the
  MAP (gradient of the posterior cost vanishes); Huber reweighting of R;
* NIS and log-likelihood = scipy.stats.multivariate_normal; the robust log-likelihood
  equals the Gaussian one inside the threshold and is continuous at it;
* RTS = the textbook RTS smoother; predict = F x, F P Fᵀ + Q.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2, multivariate_normal

from fbgfilter.estimators import gaussian as gs
from fbgfilter.process import ProcessModel

try:  # tests/ importable as a (namespace) package
    from tests.reference import LinearModel, SineModel, kalman_update, textbook_kf, textbook_rts
except ImportError:  # prepend import mode puts tests/ itself on sys.path
    from reference import LinearModel, SineModel, kalman_update, textbook_kf, textbook_rts


def _spd(rng, n, scale=1.0):
    A = rng.standard_normal((n, n))
    return scale * (A @ A.T + 0.1 * np.eye(n))


def _problem(rng, n=4, m=7):
    x = rng.standard_normal(n)
    P = _spd(rng, n)
    H = rng.standard_normal((m, n))
    R = _spd(rng, m, 0.1)
    z = rng.standard_normal(m)
    return x, P, H, R, z


def test_condition_equals_textbook_kalman_update():
    rng = np.random.default_rng(0)
    for n, m in [(1, 1), (3, 8), (6, 4)]:
        x, P, H, R, z = _problem(rng, n, m)
        h = rng.standard_normal(m)
        up = gs.condition(x, P, z, h, H, R)
        xr, Pr, Kr, Sr, yr = kalman_update(x, P, z, H, R, h=h)
        np.testing.assert_allclose(up.mean, xr, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(up.cov, Pr, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(up.gain, Kr, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(up.S, Sr, rtol=1e-12)
        np.testing.assert_allclose(up.y, yr, rtol=1e-12)
        assert up.nis == pytest.approx(yr @ np.linalg.solve(Sr, yr), rel=1e-10)
        assert up.logdet == pytest.approx(np.linalg.slogdet(Sr)[1], rel=1e-10, abs=1e-12)
        # the optimal gain's covariance form, without log|S|: the same update
        lite = gs.condition(x, P, z, h, H, R, joseph=False, statistics=False)
        np.testing.assert_allclose(lite.cov, Pr, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(lite.mean, up.mean, rtol=1e-12, atol=1e-14)
        assert lite.nis == pytest.approx(up.nis, rel=1e-12) and np.isnan(lite.logdet)


def test_condition_equals_filterpys_ekf_update():
    """The update reproduces filterpy's own ExtendedKalmanFilter.update (Joseph form),
    with or without a subset of rows; S not positive definite raises LinAlgError."""
    from filterpy.kalman import ExtendedKalmanFilter

    rng = np.random.default_rng(21)
    n, m = 5, 12
    P = _spd(rng, n)
    x = rng.standard_normal(n)
    for rows in (np.arange(m), np.array([0, 3, 4, 9])):
        H = rng.standard_normal((rows.size, n))
        h = rng.standard_normal(rows.size)
        R = _spd(rng, rows.size, 1.0) + 0.4 * np.eye(rows.size)
        z = rng.standard_normal(rows.size)
        ref = ExtendedKalmanFilter(n, m)
        ref.x, ref.P = x.copy(), P.copy()
        ref.update(z, HJacobian=lambda _x: H, Hx=lambda _x: h, R=R)
        up = gs.condition(x, P, z, h, H, R)
        for name, got in (("x", up.mean), ("P", up.cov), ("K", up.gain), ("S", up.S),
                          ("y", up.y)):
            np.testing.assert_allclose(got, getattr(ref, name), rtol=1e-10, atol=1e-12,
                                       err_msg=name)
        assert up.nis == pytest.approx(float(ref.y @ np.linalg.solve(ref.S, ref.y)),
                                       rel=1e-12)
        assert up.logdet == pytest.approx(np.linalg.slogdet(ref.S)[1], rel=1e-12)
    with pytest.raises(np.linalg.LinAlgError):
        gs.condition(x, -np.eye(n), np.zeros(2), np.zeros(2), np.ones((2, n)),
                     1e-3 * np.eye(2))


def test_iterated_condition_on_a_linear_model_is_one_update():
    rng = np.random.default_rng(1)
    x, P, H, R, z = _problem(rng)
    b = rng.standard_normal(z.size)
    calls = []

    def linearise(xl):
        calls.append(xl.copy())
        return H @ xl + b, H

    first, last, x_lin, it = gs.iterated_condition(
        x, P, z, linearise, R, max_iter=6,
        converged=lambda xl, u: bool(np.allclose(u.mean, xl, rtol=0, atol=1e-12)))
    ref = gs.condition(x, P, z, H @ x + b, H, R)
    xr, Pr, *_ = kalman_update(x, P, z, H, R, h=H @ x + b)
    np.testing.assert_allclose(first.mean, xr, rtol=1e-10, atol=1e-12)
    # every relinearisation of a linear model gives the same update
    np.testing.assert_allclose(last.mean, ref.mean, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(last.cov, ref.cov, rtol=1e-10, atol=1e-12)
    assert first.nis == pytest.approx(ref.nis, rel=1e-12)
    assert it == 2 and len(calls) == 2  # converged at the second linearisation
    np.testing.assert_allclose(x_lin, ref.mean, rtol=1e-12)
    # max_iter=1 is the EKF update, and a given first update is not recomputed
    one = gs.iterated_condition(x, P, z, linearise, R, max_iter=1,
                                converged=lambda xl, u: False)
    np.testing.assert_array_equal(one[1].mean, ref.mean)
    calls.clear()
    again = gs.iterated_condition(x, P, z, linearise, R, max_iter=3,
                                  converged=lambda xl, u: False, first=ref)
    assert len(calls) == 2 and again[0] is ref


def test_iterated_condition_reaches_the_map_on_a_nonlinear_model():
    A = np.array([[1.0, 0.2], [0.3, 1.0], [0.5, -0.4]])
    model = SineModel(A)
    theta = np.array([0.6, -0.3])
    z = model.evaluate(theta).z[0]
    R = 1e-6 * np.eye(3)
    x0, P0 = np.zeros(2), 0.5 * np.eye(2)

    def linearise(x):
        ev = model.evaluate(x, jacobian=True)
        return ev.z[0], ev.jacobian[0]

    first, last, _, _ = gs.iterated_condition(
        x0, P0, z, linearise, R, max_iter=30,
        converged=lambda xl, u: bool(np.all(np.abs(u.mean - xl) < 1e-12)))
    assert np.linalg.norm(last.mean - theta) < 1e-3 < np.linalg.norm(first.mean - theta)
    ev = model.evaluate(last.mean, jacobian=True)
    grad = np.linalg.solve(P0, last.mean - x0) - ev.jacobian[0].T @ np.linalg.solve(
        R, z - ev.z[0])
    assert np.linalg.norm(grad) < 1e-4 * np.linalg.norm(np.linalg.solve(P0, theta - x0))


def test_iterated_condition_projects_and_reweights():
    rng = np.random.default_rng(2)
    x, P, H, R, z = _problem(rng, n=3, m=6)
    R = np.diag(np.diag(R))
    seen = []

    def linearise(xl):
        seen.append(xl.copy())
        return H @ xl, H

    gs.iterated_condition(x, P, z, linearise, R, max_iter=3, converged=lambda xl, u: False,
                          project=lambda v: np.clip(v, -0.1, 0.1))
    assert np.all(np.abs(seen[1]) <= 0.1) and np.all(np.abs(seen[2]) <= 0.1)
    # Huber: rows beyond the threshold get their variance inflated by |r| / (k σ)
    r = np.array([0.0, 0.5, -3.0, 10.0, 0.1, -0.2]) * np.sqrt(np.diag(R))
    Rw = gs.huber_noise(R, r, 1.345)
    w = np.minimum(1.0, 1.345 / np.maximum(np.abs(r) / np.sqrt(np.diag(R)), 1e-300))
    np.testing.assert_allclose(np.diag(Rw), np.diag(R) / w, rtol=1e-12)
    robust = gs.iterated_condition(x, P, z, lambda xl: (z - r, H), R, max_iter=1,
                                   converged=lambda xl, u: False, robust=1.345)[1]
    np.testing.assert_allclose(robust.S, H @ P @ H.T + Rw, rtol=1e-12)


def test_innovation_statistics_and_log_likelihood_equal_scipy():
    rng = np.random.default_rng(3)
    for m in (1, 4, 20):
        S = _spd(rng, m, 0.3)
        y = rng.multivariate_normal(np.zeros(m), S)
        nis, logdet = gs.innovation_statistics(y, S)
        assert nis == pytest.approx(y @ np.linalg.solve(S, y), rel=1e-10)
        assert logdet == pytest.approx(np.linalg.slogdet(S)[1], rel=1e-10, abs=1e-12)
        # with S⁻¹ given (filterpy's UKF has it) the statistics are the same
        nis_i, logdet_i = gs.innovation_statistics(y, S, np.linalg.inv(S))
        assert (nis_i, logdet_i) == pytest.approx((nis, logdet), rel=1e-9, abs=1e-12)
        ll = gs.log_likelihood(nis, logdet, m)
        assert ll == pytest.approx(multivariate_normal(np.zeros(m), S).logpdf(y), rel=1e-10)
        # the update's own NIS and log|S| are the same statistics
        up = gs.condition(np.zeros(m), S, y, np.zeros(m), np.eye(m), 1e-9 * np.eye(m))
        assert (up.nis, up.logdet) == pytest.approx(gs.innovation_statistics(up.y, up.S),
                                                    rel=1e-9)
    with pytest.raises(np.linalg.LinAlgError):
        gs.innovation_statistics(np.ones(2), -np.eye(2))
    with pytest.raises(np.linalg.LinAlgError):
        gs.innovation_statistics(np.ones(3), -np.eye(3), -np.eye(3))


def test_robust_log_likelihood_has_a_huber_tail():
    thr = chi2.ppf(0.999, 6)
    logdet = 1.7
    for nis in (0.0, 3.0, thr):
        assert gs.robust_log_likelihood(nis, logdet, 6, thr) == pytest.approx(
            gs.log_likelihood(nis, logdet, 6), rel=1e-14)
    eps = 1e-7
    assert gs.robust_log_likelihood(thr + eps, logdet, 6, thr) == pytest.approx(
        gs.log_likelihood(thr, logdet, 6), abs=1e-6)
    big = 1e4 * thr
    # beyond the threshold it grows like the innovation's norm, not its square
    assert gs.robust_log_likelihood(big, logdet, 6, thr) > gs.log_likelihood(big, logdet, 6)
    assert gs.robust_log_likelihood(big, logdet, 6, np.inf) == gs.log_likelihood(big, logdet, 6)


@pytest.mark.parametrize("kind", ["random_walk", "constant_velocity"])
def test_rts_and_predict_equal_textbook(kind):
    rng = np.random.default_rng(4)
    n, m, T = 3, 5, 15
    model = LinearModel(rng.standard_normal((m, n)), rng.standard_normal(m),
                        noise_cov=np.diag(rng.uniform(0.05, 0.2, m)))
    proc = ProcessModel(kind, [0.3, 0.1, 0.05])
    times = np.cumsum(rng.uniform(0.01, 0.5, T))
    Z = rng.standard_normal((T, m))
    Z[4] = np.nan
    ref = textbook_kf(model, proc, np.zeros(proc.n_state), 2 * np.eye(proc.n_state), times, Z)
    xs, Ps = gs.rts_smooth(ref["x"], ref["P"], ref["xp"], ref["Pp"], ref["F"])
    xr, Pr = textbook_rts(ref["x"], ref["P"], ref["xp"], ref["Pp"], ref["F"])
    np.testing.assert_allclose(xs, xr, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(Ps, Pr, rtol=1e-9, atol=1e-12)
    assert all(np.array_equal(P, P.T) for P in Ps[:-1])  # the last is the filtered one
    dt = times[3] - times[2]
    F, Q = proc.transition(dt), proc.noise(dt)
    xp, Pp = gs.predict(ref["x"][2], ref["P"][2], F, Q)
    np.testing.assert_allclose(xp, ref["xp"][3], rtol=1e-12)
    np.testing.assert_allclose(Pp, ref["Pp"][3], rtol=1e-12)
    assert np.array_equal(Pp, Pp.T)


def test_rts_does_not_smooth_across_a_re_acquisition():
    """A break (the filter replaced frame k's prediction) splits the RTS pass: the result
    equals two independent passes over the stretches before and after it."""
    rng = np.random.default_rng(5)
    T, n = 12, 2
    F = np.broadcast_to(np.eye(n), (T, n, n)).copy()
    xf = rng.normal(size=(T, n))
    Pf = np.stack([np.eye(n) * (0.5 + rng.random()) for _ in range(T)])
    xp = xf + 0.1 * rng.normal(size=(T, n))
    Pp = Pf + 0.2 * np.eye(n)
    breaks = np.zeros(T, bool)
    breaks[7] = True
    xs, Ps = gs.rts_smooth(xf, Pf, xp, Pp, F, breaks=breaks)
    a = gs.rts_smooth(xf[:7], Pf[:7], xp[:7], Pp[:7], F[:7])
    b = gs.rts_smooth(xf[7:], Pf[7:], xp[7:], Pp[7:], F[7:])
    np.testing.assert_allclose(xs, np.concatenate([a[0], b[0]]), rtol=1e-12)
    np.testing.assert_allclose(Ps, np.concatenate([a[1], b[1]]), rtol=1e-12)
