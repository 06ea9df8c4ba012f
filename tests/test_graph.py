"""Tests of the gtsam factor-graph estimators (fbgfilter/estimators/graph.py).

References are independent of gtsam: the textbook Kalman filter + Rauch–Tung–Striebel
smoother of tests/reference.py (reductions on its linear-Gaussian stand-in model),
scipy's nonlinear least squares (static problems with the rod model), and seeded
Monte Carlo runs with chi-square bounds (consistency with the rod model).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import optimize, stats

import fbgfilter as fg
from fbgfilter.estimators.graph import (DEFAULT_ROBUST, FixedLagTracker, GraphSmoother,
                                        ISAM2Tracker)
from fbgfilter.process import ProcessModel

try:  # tests/ importable as a (namespace) package
    from tests.reference import LinearModel, kalman_rts
except ImportError:  # prepend import mode puts tests/ itself on sys.path
    from reference import LinearModel, kalman_rts

L = 0.2
STATIONS = np.linspace(0.005, 0.195, 20)
SIGMA = 0.02  # 1/m per curvature component


def linear_problem(kind: str, seed: int = 0, T: int = 25):
    """A linear-Gaussian recording with irregular steps, NaN rows and a dropped frame."""
    rng = np.random.default_rng(seed)
    n, m = 3, 6
    H = rng.normal(size=(m, n))
    process = ProcessModel(kind, [0.5, 0.2, 1.0])
    ns = process.n_state
    times = np.cumsum(rng.uniform(0.05, 0.15, T))
    A = rng.normal(size=(m, m))
    R = 0.05 * (A @ A.T / m + np.eye(m))  # correlated noise
    model = LinearModel(H, noise_cov=R)
    x0 = rng.normal(size=ns)
    P0 = np.diag(rng.uniform(0.5, 2.0, ns))
    x = rng.multivariate_normal(x0, P0)
    Z = np.zeros((T, m))
    for k in range(T):
        if k:
            dt = times[k] - times[k - 1]
            x = process.transition(dt) @ x + rng.multivariate_normal(np.zeros(ns),
                                                                     process.noise(dt))
        Z[k] = model.H @ x[:n] + rng.multivariate_normal(np.zeros(m), R)
    Z[3, [1, 4]] = np.nan
    Z[7, :5] = np.nan
    Z[10] = np.nan  # dropped frame
    return model, process, x0, P0, R, times, Z


KINDS = ["random_walk", "constant_velocity"]


# --------------------------------------------------------------------------- reductions
@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("from_zero", [False, True])
def test_batch_equals_rts_on_linear_model(kind, from_zero):
    model, process, x0, P0, R, times, Z = linear_problem(kind)
    *_, xs, Ps = kalman_rts(model, process, x0, P0, times, Z)
    initial = np.zeros((len(times), process.n_state)) if from_zero else None
    series = GraphSmoother(model=model, process=process, prior_mean=x0,
                           prior_cov=P0, robust=False).run(times, Z, initial=initial)
    np.testing.assert_allclose(series.mean, xs, atol=1e-7 * np.abs(xs).max())
    np.testing.assert_allclose(series.cov, Ps, rtol=1e-6, atol=1e-9 * np.abs(Ps).max())
    assert series.names[:3] == model.names
    assert len(series.names) == process.n_state
    assert series.rejected[10] and series.rejected.sum() == 1  # only the dropped frame


@pytest.mark.parametrize("kind", KINDS)
def test_isam2_equals_kalman_filter_on_linear_model(kind):
    model, process, x0, P0, R, times, Z = linear_problem(kind, seed=1)
    xf, Pf, nis, ll, xs, Ps = kalman_rts(model, process, x0, P0, times, Z)
    tracker = ISAM2Tracker(model=model, process=process, prior_mean=x0, prior_cov=P0,
                           robust=False)
    series = tracker.run(times, Z)
    np.testing.assert_allclose(series.mean, xf, atol=1e-7 * np.abs(xf).max())
    np.testing.assert_allclose(series.cov, Pf, rtol=1e-6, atol=1e-9 * np.abs(Pf).max())
    np.testing.assert_allclose(series.nis, nis, rtol=1e-7)  # NaN at the dropped frame too
    assert series.log_likelihood == pytest.approx(ll, rel=1e-9)
    # the last filtered estimate is the last smoothed one, and the tree holds the smoother
    np.testing.assert_allclose(series.mean[-1], xs[-1], atol=1e-7 * np.abs(xs).max())
    smoothed = tracker.smoothed()
    np.testing.assert_allclose(smoothed.mean, xs, atol=1e-6 * np.abs(xs).max())
    np.testing.assert_allclose(smoothed.cov, Ps, rtol=1e-5, atol=1e-8 * np.abs(Ps).max())


@pytest.mark.parametrize("kind", KINDS)
def test_fixed_lag_equals_truncated_rts_on_linear_model(kind):
    model, process, x0, P0, R, times, Z = linear_problem(kind, seed=2)
    lag = 0.35
    series = FixedLagTracker(model=model, process=process, prior_mean=x0, prior_cov=P0,
                             lag=lag, robust=False).run(times, Z)
    for j in range(len(times)):
        # frame j leaves the window at the first frame later than t_j + lag, so its
        # estimate uses the frames up to the last one within t_j + lag
        last = np.flatnonzero(times <= times[j] + lag)[-1]
        *_, xs, Ps = kalman_rts(model, process, x0, P0, times[: last + 1],
                                Z[: last + 1])
        np.testing.assert_allclose(series.mean[j], xs[j], atol=1e-7 * np.abs(xs).max())
        np.testing.assert_allclose(series.cov[j], Ps[j], rtol=1e-6,
                                   atol=1e-9 * np.abs(Ps).max())
    # the per-step (filtered) estimates are those of the Kalman filter
    xf, Pf, nis, *_ = kalman_rts(model, process, x0, P0, times, Z)
    np.testing.assert_allclose(series.diagnostics["filtered_mean"], xf,
                               atol=1e-7 * np.abs(xf).max())
    np.testing.assert_allclose(series.nis, nis, rtol=1e-7)


@pytest.mark.parametrize("kind", KINDS)
def test_fixed_lag_longer_than_recording_equals_batch(kind):
    model, process, x0, P0, R, times, Z = linear_problem(kind, seed=3)
    batch = GraphSmoother(model=model, process=process, prior_mean=x0, prior_cov=P0,
                          robust=False).run(times, Z)
    lagged = FixedLagTracker(model=model, process=process, prior_mean=x0, prior_cov=P0,
                             lag=2 * (times[-1] - times[0]), robust=False).run(times, Z)
    np.testing.assert_allclose(lagged.mean, batch.mean, atol=1e-7 * np.abs(batch.mean).max())
    np.testing.assert_allclose(lagged.cov, batch.cov, rtol=1e-6,
                               atol=1e-9 * np.abs(batch.cov).max())


# --------------------------------------------------------------------------- rod model
@pytest.fixture(scope="module")
def rod_model():
    rod = fg.Rod(length=L, diameter=1e-3, youngs_modulus=60e9)
    return fg.Sensor(rod, STATIONS, noise_std=SIGMA).model("point:1")  # R = SIGMA² I


def _static_lsq(model, Z, prior_mean, prior_cov):
    """MAP of one θ seen in every row of Z (scipy least squares), and its Gauss–Newton cov."""
    Wp = np.linalg.cholesky(np.linalg.inv(prior_cov)).T  # Wpᵀ Wp = P⁻¹

    def residual(th):
        r = [((model.h(th) - z) / SIGMA) for z in Z]
        return np.concatenate(r + [Wp @ (th - prior_mean)])

    def jac(th):
        H = model.h_and_jacobian(th)[1] / SIGMA
        return np.vstack([H] * len(Z) + [Wp])

    lo, hi = model.load_model.bounds()
    x0 = np.clip(prior_mean, lo + 1e-3, hi - 1e-3)
    sol = optimize.least_squares(residual, x0, jac=jac, xtol=1e-14, ftol=1e-14, gtol=1e-14)
    J = jac(sol.x)
    return sol.x, np.linalg.inv(J.T @ J)


@pytest.mark.parametrize("n_frames", [1, 5])
def test_static_problem_equals_nonlinear_least_squares(rod_model, n_frames):
    rng = np.random.default_rng(10 + n_frames)
    theta = np.array([0.14, 0.4, -0.25])  # large deflection: F L² / EI ≈ 6
    Z = rod_model.h(theta) + rng.normal(scale=SIGMA, size=(n_frames, rod_model.n_meas))
    prior_mean = np.array([0.1, 0.0, 0.0])
    prior_cov = np.diag([0.05, 1.0, 1.0]) ** 2
    ref, ref_cov = _static_lsq(rod_model, Z, prior_mean, prior_cov)
    std = np.sqrt(np.diag(ref_cov))
    # a random walk whose step noise is 1e-3 of the posterior std is a static problem
    # (much smaller would make the chain numerically indeterminate)
    dt = 0.01
    process = ProcessModel("random_walk", (1e-3 * std) ** 2 / dt)
    series = GraphSmoother(model=rod_model, process=process, prior_mean=prior_mean,
                           prior_cov=prior_cov, robust=False,
                           step_tolerance=1e-6).run(dt * np.arange(n_frames), Z)
    for k in range(n_frames):
        assert np.all(np.abs(series.mean[k] - ref) < 1e-2 * std), (series.mean[k] - ref) / std
        np.testing.assert_allclose(series.cov[k], ref_cov, rtol=1e-3, atol=1e-6 * std.min() ** 2)
    assert np.all(np.abs(series.mean[-1] - theta) < 5 * std)


def _rod_recording(model, process, prior_mean, prior_cov, T, dt, rng):
    """Truth drawn from the process model, measurements with Gaussian noise."""
    n = process.n_params
    x = rng.multivariate_normal(prior_mean, prior_cov)
    xs = np.zeros((T, process.n_state))
    for k in range(T):
        if k:
            x = process.transition(dt) @ x + rng.multivariate_normal(
                np.zeros(process.n_state), process.noise(dt))
        xs[k] = x
    Z = model.evaluate(xs[:, :n]).z + rng.normal(scale=SIGMA, size=(T, model.n_meas))
    return dt * np.arange(T), xs, Z


METHODS = ["smoother", "isam2", "fixed-lag"]


def make(method, model, process, prior_mean, prior_cov, robust=False):
    """The estimator of a method name (as fg.track names them); Gaussian rows unless
    ``robust`` is given (None: the default Huber threshold)."""
    kw = dict(model=model, process=process, prior_mean=prior_mean, prior_cov=prior_cov,
              robust=robust)
    if method == "smoother":
        return GraphSmoother(**kw)
    if method == "isam2":
        return ISAM2Tracker(**kw)
    return FixedLagTracker(**kw, lag=0.1)


@pytest.mark.parametrize("method", METHODS)
def test_monte_carlo_consistency_with_rod(rod_model, method):
    """Mean NEES inside the 95 % chi-square band and 95 % interval coverage in [93, 97] %.

    The process noise per step (s: 2 mm, forces: 0.01 N) is much larger than one frame's
    measurement resolution (~0.1 mm, ~0.5 mN), so consecutive estimation errors are
    nearly independent and the pooled chi-square band applies.
    """
    rng = np.random.default_rng(2024)
    runs, T, dt = 20, 30, 0.02
    n = rod_model.n_params
    process = ProcessModel("random_walk", np.array([2e-3, 1e-2, 1e-2]) ** 2 / dt)
    prior_mean = np.array([0.12, 0.3, -0.25])
    prior_cov = np.diag([0.01, 0.05, 0.05]) ** 2
    nees, inside = [], []
    for _ in range(runs):
        times, truth, Z = _rod_recording(rod_model, process, prior_mean, prior_cov, T, dt, rng)
        series = make(method, rod_model, process, prior_mean, prior_cov).run(times, Z)
        e = series.mean[:, :n] - truth[:, :n]
        nees.append(np.einsum("ti,tij,tj->t", e, np.linalg.inv(series.cov[:, :n, :n]), e))
        inside.append(np.abs(e) <= 1.96 * series.std[:, :n])
    nees = np.concatenate(nees)
    dof = nees.size * n
    lo, hi = stats.chi2.ppf([0.025, 0.975], dof) / nees.size
    assert lo <= nees.mean() <= hi, (nees.mean(), lo, hi)
    coverage = np.concatenate(inside).mean()
    assert 0.93 <= coverage <= 0.97, coverage


def test_monte_carlo_smoothing_consistency_with_rod(rod_model):
    """With a small process noise the smoother pools many frames and its errors are
    correlated in time, so the test uses one statistic per run (iid across runs): the
    run's mean NEES and its 95 % interval coverage, each against a Student-t interval."""
    rng = np.random.default_rng(11)
    runs, T, dt = 20, 30, 0.02
    n = rod_model.n_params
    process = ProcessModel("random_walk", np.array([1e-4, 5e-4, 5e-4]) ** 2 / dt)
    prior_mean = np.array([0.12, 0.3, -0.25])
    prior_cov = np.diag([0.01, 0.05, 0.05]) ** 2
    nees, coverage = np.zeros(runs), np.zeros(runs)
    for r in range(runs):
        times, truth, Z = _rod_recording(rod_model, process, prior_mean, prior_cov, T, dt, rng)
        series = GraphSmoother(model=rod_model, process=process, prior_mean=prior_mean,
                               prior_cov=prior_cov, robust=False).run(times, Z)
        e = series.mean - truth
        nees[r] = np.einsum("ti,tij,tj->t", e, np.linalg.inv(series.cov), e).mean()
        coverage[r] = np.mean(np.abs(e) <= 1.96 * series.std)
    t99 = stats.t.ppf(0.995, runs - 1)
    for values, expected in ((nees, n), (coverage, 0.95)):
        se = values.std(ddof=1) / np.sqrt(runs)
        assert abs(values.mean() - expected) < t99 * se, (values.mean(), expected, se)


def _faulty_recording(model, rng):
    """A slowly moving point load with lost gratings, dropped frames and outliers."""
    T, dt = 50, 0.02
    t = dt * np.arange(T)
    truth = np.column_stack([0.13 + 0.02 * np.sin(3 * t), 0.3 + 0.1 * np.cos(4 * t),
                             -0.2 + 0.1 * np.sin(5 * t)])
    Z = model.evaluate(truth).z + rng.normal(scale=SIGMA, size=(T, model.n_meas))
    Z[5:30, [6, 7, 22, 23]] = np.nan  # gratings 3 and 11 lost
    Z[[12, 13, 40]] = np.nan  # dropped frames
    Z[18] += 3.0  # a corrupted frame: 150 σ on every row
    Z[33, 10] += 2.0  # one grating spike of 100 σ
    return t, truth, Z


@pytest.mark.parametrize("method", METHODS)
def test_faults_do_not_lose_track(rod_model, method):
    rng = np.random.default_rng(7)
    t, truth, Z = _faulty_recording(rod_model, rng)
    process = ProcessModel("random_walk", np.array([2e-3, 2e-2, 2e-2]) ** 2 / 0.02)
    prior_mean, prior_cov = np.array([0.1, 0.0, 0.0]), np.diag([0.05, 1.0, 1.0]) ** 2
    args = (rod_model, process, prior_mean, prior_cov)
    series = make(method, *args, robust=None).run(t, Z)  # the default Huber loss
    err = np.abs(series.mean - truth)
    assert np.all((series.locations >= 0) & (series.locations <= L))
    np.testing.assert_array_equal(series.cov, np.swapaxes(series.cov, 1, 2))
    assert np.all(np.linalg.eigvalsh(series.cov) > 0)
    # the corrupted frame is partly absorbed by the model (a convex loss bounds but does
    # not remove it); everywhere else the track holds within 5 σ, also at the spike
    others = np.delete(np.arange(len(t)), 18)
    assert np.all(err[others] < 5 * series.std[others]), (err / series.std).max(0)
    assert np.all(err[others, 0] < 3e-3) and np.all(err[others, 1:] < 3e-2)
    assert set(np.flatnonzero(series.rejected)) == {12, 13, 18, 40}
    # the spike's row is counted as down-weighted; the total is the per-frame sum
    down = series.diagnostics["downweighted_rows"]
    assert down.shape == (len(t),) and down[33] >= 1
    assert series.diagnostics["downweighted"] == down.sum()
    assert series.diagnostics["robust"] == DEFAULT_ROBUST
    # without the Huber loss the single grating spike pulls the estimate off
    plain = make(method, *args, robust=False).run(t, Z)
    assert plain.diagnostics["downweighted"] == 0 and plain.diagnostics["robust"] is None
    assert np.abs(plain.mean[33] - truth[33]).max() > 3 * err[33].max()
    assert not plain.rejected[18]


def test_locations_stay_on_and_return_to_the_rod(rod_model):
    rng = np.random.default_rng(3)
    T, dt = 20, 0.02
    truth = np.tile([0.2, 0.35, 0.2], (T, 1))  # a tip load: s = L on the bound
    truth[:, 1] += 0.05 * np.linspace(0, 1, T)
    Z = rod_model.evaluate(truth).z + rng.normal(scale=SIGMA, size=(T, rod_model.n_meas))
    t = dt * np.arange(T)
    process = ProcessModel("random_walk", np.array([1e-3, 2e-2, 2e-2]) ** 2 / dt)
    prior_mean, prior_cov = np.array([0.1, 0.0, 0.0]), np.diag([0.05, 1.0, 1.0]) ** 2
    smoother = GraphSmoother(model=rod_model, process=process, prior_mean=prior_mean,
                             prior_cov=prior_cov)
    # start Levenberg–Marquardt off the rod: the linear extension pulls it back
    initial = np.tile([0.35, 0.1, 0.1], (T, 1))
    series = smoother.run(t, Z, initial=initial)
    assert np.all(series.locations <= L) and np.all(series.locations > L - 2e-3)
    np.testing.assert_allclose(series.mean[:, 1:], truth[:, 1:], atol=5e-3)
    # a prior far beyond the tip: the trackers come back onto the rod and converge
    far = np.array([0.3, 0.0, 0.0])
    for cls in (ISAM2Tracker, GraphSmoother):
        s = cls(model=rod_model, process=process, prior_mean=far, prior_cov=prior_cov).run(t, Z)
        assert np.all(s.locations <= L)
        assert np.all(np.abs(s.mean[3:, 0] - L) < 2e-3)


def test_constant_velocity_tracks_a_ramp(rod_model):
    rng = np.random.default_rng(5)
    T, dt = 30, 0.02
    t = dt * np.arange(T)
    truth = np.column_stack([np.full(T, 0.15), 0.1 + 2.0 * t, -0.3 + 1.0 * t])  # N/s ramps
    Z = rod_model.evaluate(truth).z + rng.normal(scale=SIGMA, size=(T, rod_model.n_meas))
    process = ProcessModel("constant_velocity", [1e-4, 1e-1, 1e-1])
    prior_mean = np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
    prior_cov = np.diag([0.05, 1.0, 1.0, 0.1, 5.0, 5.0]) ** 2
    kw = dict(model=rod_model, process=process, prior_mean=prior_mean, prior_cov=prior_cov)
    for est in (GraphSmoother(**kw), ISAM2Tracker(**kw)):
        series = est.run(t, Z)
        assert series.names[3:] == ("p0.s.rate", "p0.fx.rate", "p0.fy.rate")
        assert np.all(np.abs(series.mean[5:, :3] - truth[5:]) < [1e-3, 2e-3, 2e-3])
        assert np.all(np.abs(series.mean[-10:, 4:] - [2.0, 1.0]) < 0.3)


# --------------------------------------------------------------------------- interface
def test_step_returns_estimates_with_diagnostics():
    model, process, x0, P0, R, times, Z = linear_problem("random_walk", seed=4)
    tracker = FixedLagTracker(model=model, process=process, prior_mean=x0, prior_cov=P0, lag=0.3)
    e0 = tracker.step(times[0], Z[0])
    assert isinstance(e0, fg.Estimate) and e0.time == times[0]
    e1 = tracker.step(times[1], None)  # dropped frame: predict only
    assert np.isnan(e1.diagnostics["nis"]) and e1.diagnostics["rejected"]
    assert np.all(np.linalg.eigvalsh(e1.cov) > 0)
    assert np.all(np.diag(e1.cov) > np.diag(e0.cov))


def test_invalid_input_raises_naming_the_argument():
    model, process, x0, P0, R, times, Z = linear_problem("random_walk")
    with pytest.raises(ValueError, match="prior_mean"):
        GraphSmoother(model=model, process=process, prior_mean=x0[:2], prior_cov=P0)
    with pytest.raises(ValueError, match="prior_cov"):
        GraphSmoother(model=model, process=process, prior_mean=x0, prior_cov=-P0)
    with pytest.raises(ValueError, match="noise_cov"):
        GraphSmoother(model=LinearModel(model.H, noise_cov=R[:3, :3]), process=process,
                      prior_mean=x0, prior_cov=P0)
    with pytest.raises(ValueError, match="process"):
        GraphSmoother(model=model, process=ProcessModel("random_walk", [1.0, 1.0]),
                      prior_mean=x0[:2], prior_cov=P0[:2, :2])
    for bad_robust in (-1.0, np.nan, True, "huber"):
        with pytest.raises(ValueError, match="robust"):
            ISAM2Tracker(model=model, process=process, prior_mean=x0, prior_cov=P0,
                         robust=bad_robust)
    with pytest.raises(ValueError, match="lag"):
        FixedLagTracker(model=model, process=process, prior_mean=x0, prior_cov=P0, lag=0.0)
    smoother = GraphSmoother(model=model, process=process, prior_mean=x0, prior_cov=P0)
    with pytest.raises(ValueError, match="times"):
        smoother.run(times[::-1], Z)
    with pytest.raises(ValueError, match="measurements"):
        smoother.run(times, Z[:, :3])
    bad = Z.copy()
    bad[0, 0] = np.inf
    with pytest.raises(ValueError, match="measurements"):
        smoother.run(times, bad)
    with pytest.raises(ValueError, match="initial"):
        smoother.run(times, Z, initial=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="noise_cov"):  # a model without R
        GraphSmoother(model=LinearModel(model.H), process=process, prior_mean=x0, prior_cov=P0)
    with pytest.raises(TypeError):  # one keyword-only signature: no positional arguments
        ISAM2Tracker(model, process, x0, P0)
    tracker = ISAM2Tracker(model=model, process=process, prior_mean=x0, prior_cov=P0)
    tracker.step(1.0, Z[0])
    with pytest.raises(ValueError, match="t must increase"):
        tracker.step(1.0, Z[1])
    with pytest.raises(ValueError, match="z"):
        tracker.step(2.0, Z[1, :2])
