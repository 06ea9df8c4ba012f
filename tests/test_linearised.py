"""The linearised-recording tuner: its information-form filter against a textbook
covariance-form Kalman filter (NaN rows, dropped frames, both process kinds, gating),
exactness on a linear model, and its maximum against a direct search."""

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.special import chdtri

from fbgfilter.estimators.linearised import (fit_scales, information_log_likelihood,
                                             information_moments, linearise, rts_trajectory)
from fbgfilter.process import ProcessModel


class LinearModel:
    """z = H θ with one H (m, n) for all frames and noise R; the linearisation of a
    linear model is exact, so the tuner's filter must equal the textbook one."""

    def __init__(self, H, R):
        self.H = np.asarray(H, float)
        self.noise_cov = np.asarray(R, float)
        self.n_params = self.H.shape[1]

    def evaluate(self, theta, jacobian=False):
        th = np.atleast_2d(theta)
        z = th @ self.H.T
        jac = np.broadcast_to(self.H, (th.shape[0],) + self.H.shape).copy()
        return SimpleNamespace(z=z, jacobian=jac if jacobian else None)


def textbook_kf(H, R, process, times, Z, x0, P0, gate=None):
    """Covariance-form Kalman filter on the valid rows; robust log-likelihood as the
    trackers score it."""
    x, P = np.array(x0, float), np.array(P0, float)
    n = H.shape[1]
    ns = x.size
    E = np.zeros((n, ns))
    E[:, :n] = np.eye(n)
    total = 0.0
    means = []
    for k, z in enumerate(Z):
        if k:
            dt = times[k] - times[k - 1]
            F = process.transition(dt)
            x, P = F @ x, F @ P @ F.T + process.noise(dt)
        v = np.isfinite(z)
        if v.any():
            Hk = H[v] @ E
            S = Hk @ P @ Hk.T + R[np.ix_(v, v)]
            r = z[v] - Hk @ x
            nis = r @ np.linalg.solve(S, r)
            thr = np.inf if gate is None else chdtri(v.sum(), 1 - gate)
            if nis <= thr:
                K = P @ Hk.T @ np.linalg.inv(S)
                x, P = x + K @ r, P - K @ Hk @ P
                rho = 0.5 * nis
            else:
                rho = np.sqrt(thr * nis) - 0.5 * thr
            total += -rho - 0.5 * (np.linalg.slogdet(S)[1] + v.sum() * np.log(2 * np.pi))
        means.append(x.copy())
    return total, np.array(means)


def _recording(kind, rng, T=120, m=8, n=3, nan=0.1, drop=0.05, outliers=0.0):
    H = rng.normal(size=(m, n))
    R = np.diag(rng.uniform(0.5, 2.0, m) ** 2) * 0.01
    t = np.cumsum(rng.uniform(0.005, 0.02, T))
    q = rng.uniform(0.5, 2.0, n)
    process = ProcessModel(kind, q)
    x = np.zeros(process.n_state)
    Z = np.zeros((T, m))
    for k in range(T):
        if k:
            dt = t[k] - t[k - 1]
            x = process.transition(dt) @ x + rng.multivariate_normal(
                np.zeros(process.n_state), process.noise(dt))
        Z[k] = H @ x[:n] + rng.multivariate_normal(np.zeros(m), R)
    Z[rng.random((T, m)) < nan] = np.nan
    Z[rng.random(T) < drop] = np.nan
    hit = rng.random((T, m)) < outliers
    Z[hit] += 50 * np.sqrt(R[0, 0]) * rng.choice([-1, 1], hit.sum())
    x0 = np.zeros(process.n_state)
    P0 = np.eye(process.n_state)
    return LinearModel(H, R), process, t, Z, x0, P0


@pytest.mark.parametrize("kind", ["random_walk", "constant_velocity"])
@pytest.mark.parametrize("gate,outliers", [(None, 0.0), (0.999, 0.02)])
def test_information_filter_equals_the_covariance_form(kind, gate, outliers):
    rng = np.random.default_rng(1)
    model, process, t, Z, x0, P0 = _recording(kind, rng, outliers=outliers)
    n = model.n_params
    lin = linearise(model, Z, rng.normal(size=(t.size, n)), gate)   # any point: linear
    ll = information_log_likelihood(lin, process, t, x0, P0)
    ref, ref_means = textbook_kf(model.H, model.noise_cov, process, t, Z, x0, P0, gate)
    assert ll == pytest.approx(ref, rel=1e-10, abs=1e-8)
    xs, Ps, xps, Pps, ll2 = information_moments(lin, process, t, x0, P0)
    assert ll2 == pytest.approx(ll, rel=1e-12)
    np.testing.assert_allclose(xs, ref_means, rtol=1e-8, atol=1e-10)


def test_rts_trajectory_equals_the_textbook_smoother():
    rng = np.random.default_rng(2)
    model, process, t, Z, x0, P0 = _recording("constant_velocity", rng, nan=0.0, drop=0.0)
    lin = linearise(model, Z, np.zeros((t.size, 3)))
    xs, Ps, xps, Pps, _ = information_moments(lin, process, t, x0, P0)
    smooth = rts_trajectory(process, t, xs, Ps, xps, Pps)
    # textbook RTS, written out
    ref = xs.copy()
    for k in range(t.size - 2, -1, -1):
        F = process.transition(t[k + 1] - t[k])
        C = Ps[k] @ F.T @ np.linalg.inv(Pps[k + 1])
        ref[k] = xs[k] + C @ (ref[k + 1] - xps[k + 1])
    np.testing.assert_allclose(smooth, ref, rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("kind", ["random_walk", "constant_velocity"])
def test_fit_scales_finds_the_maximum_likelihood_of_a_direct_search(kind):
    rng = np.random.default_rng(3)
    model, truth, t, Z, x0, P0 = _recording(kind, rng, T=400)
    start = truth.with_density(truth.spectral_density * np.array([10.0, 10.0, 0.1]))
    groups = [np.array([0]), np.array([1, 2])]
    fit = fit_scales(model, start, t, Z, x0, P0, groups, np.zeros((t.size, 3)),
                     xtol=0.01, ftol=0.001)

    def neg(u):
        q = start.spectral_density.copy()
        q[0] *= np.exp(u[0])
        q[1:] *= np.exp(u[1])
        return -textbook_kf(model.H, model.noise_cov, start.with_density(q), t, Z, x0, P0)[0]

    ref = minimize(neg, np.zeros(2), method="Nelder-Mead",
                   options={"xatol": 1e-3, "fatol": 1e-4})
    np.testing.assert_allclose(np.log(fit.scales), ref.x, atol=0.03)
    assert fit.log_likelihood == pytest.approx(-ref.fun, abs=0.01)
    assert not fit.at_bound and fit.linearisations >= 1
