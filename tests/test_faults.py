"""Fault injection (issue 12): the simulator's fault model, every tracking method with its
defaults on a faulty recording, and the factor graphs on recordings that used to make
gtsam fail ("Indeterminate linear system").

References: the binomial distribution of the simulator's draws, the stated targets of
the issue (force RMSE ≤ 0.5 % of the largest force, 95 % coverage within 93–98 %), and
the Kalman filters on the same recordings.
"""

from __future__ import annotations

import time
import warnings

import numpy as np
import pytest

import fbgfilter as fg
from fbgfilter import metrics, simulate
from fbgfilter import scenarios as sc
from fbgfilter.estimators import tracking
from fbgfilter.estimators.graph import DEFAULT_ROBUST

L = 0.2
ROD = fg.Rod(length=L, diameter=1e-3, youngs_modulus=60e9)
STATIONS = np.linspace(0.005, 0.195, 20)
SIGMA = 0.02  # 1/m
CLI_LAG = 0.1  # s, the CLI's default lag of "fixed-lag"


def _binomial_band(n: int, p: float) -> tuple[float, float]:
    """Count range n p ± 3 sqrt(n p (1 − p)) (± 3 binomial σ)."""
    sd = np.sqrt(n * p * (1 - p))
    return n * p - 3 * sd, n * p + 3 * sd


# --------------------------------------------------------------------------- simulator
def _static_recording(rng, **faults):
    T = 400
    times = np.arange(T) / 100.0
    lm = fg.LoadModel(L, n_point=1)
    truth = np.tile([0.12, 0.2, 0.1], (T, 1))
    clean = simulate.simulate_recording(ROD, STATIONS, lm, truth, times, SIGMA,
                                        np.random.default_rng(5))
    rec = simulate.simulate_recording(ROD, STATIONS, lm, truth, times, SIGMA, rng, **faults)
    return clean, rec


def test_component_outliers_rate_and_sizes():
    """1 % of the 400 × 20 × 2 = 16,000 values are hit (± 3 binomial σ); each error is
    uniform in [25, 100] σ with a random sign; nothing else moves."""
    _, rec = _static_recording(np.random.default_rng(1), component_outliers=0.01,
                               outlier_scale=(25.0, 100.0))
    mask = rec.outlier_mask
    assert mask.shape == rec.data.shape and mask.dtype == bool
    lo, hi = _binomial_band(mask.size, 0.01)
    assert lo <= mask.sum() <= hi, mask.sum()
    np.testing.assert_array_equal(rec.outlier, mask.any(axis=(1, 2)))
    # sizes: the residual against the noise-free curvature, in σ
    truth = simulate.truth_curvature(ROD, STATIONS, rec.load_model, rec.truth,
                                     fg.SolverOptions())[:, :, :2]
    r = (rec.data - truth) / SIGMA
    hit = np.abs(r[mask])
    assert hit.min() >= 25.0 - 6 and hit.max() <= 100.0 + 6  # size ± the 6 σ noise
    # uniform in [25, 100]: each quarter of the range holds a quarter of the hits
    counts = np.histogram(np.clip(hit, 25, 100), bins=[25, 43.75, 62.5, 81.25, 100])[0]
    for c in counts:
        qlo, qhi = _binomial_band(mask.sum(), 0.25)
        assert qlo - 4 <= c <= qhi + 4, counts  # ± 4: values within the noise of an edge
    # random signs: the positive fraction within ± 3 binomial σ of one half
    plo, phi = _binomial_band(mask.sum(), 0.5)
    assert plo <= np.count_nonzero(r[mask] > 0) <= phi
    assert np.abs(r[~mask]).max() < 6.0  # clean values are noise only


def test_component_outliers_skip_missing_and_dropped_values():
    _, rec = _static_recording(np.random.default_rng(2), component_outliers=0.05,
                               missing=0.1, dropout=0.05, outlier_scale=50.0)
    mask = rec.outlier_mask
    assert not np.any(mask & np.isnan(rec.data))
    assert not np.any(rec.outlier & rec.dropped)
    present = np.isfinite(rec.data).sum()
    lo, hi = _binomial_band(present, 0.05)
    assert lo <= mask.sum() <= hi
    # a scalar scale is the size itself
    truth = simulate.truth_curvature(ROD, STATIONS, rec.load_model, rec.truth,
                                     fg.SolverOptions())[:, :, :2]
    r = np.abs(rec.data - truth)[mask] / SIGMA
    assert np.all(np.abs(r - 50.0) < 6.0)


def test_outlier_frames_keep_their_draws_and_take_a_scale_range():
    """Without component outliers and with a scalar scale the recording is the same as
    before (same draws); a range draws each frame error's size in it."""
    a = simulate.simulate_recording(ROD, STATIONS, fg.LoadModel(L, n_point=1),
                                    np.tile([0.12, 0.2, 0.1], (50, 1)), np.arange(50) / 100,
                                    SIGMA, np.random.default_rng(3), outliers=0.3)
    assert a.outlier.any() and np.array_equal(a.outlier, a.outlier_mask.any(axis=(1, 2)))
    b = simulate.simulate_recording(ROD, STATIONS, fg.LoadModel(L, n_point=1),
                                    np.tile([0.12, 0.2, 0.1], (50, 1)), np.arange(50) / 100,
                                    SIGMA, np.random.default_rng(3), outliers=0.3,
                                    outlier_scale=(30.0, 30.0))
    np.testing.assert_array_equal(a.data, b.data)
    clean, rec = _static_recording(np.random.default_rng(4), outliers=0.2,
                                   outlier_scale=(25.0, 100.0))
    truth = simulate.truth_curvature(ROD, STATIONS, rec.load_model, rec.truth,
                                     fg.SolverOptions())[:, :, :2]
    r = np.abs(rec.data - truth)[rec.outlier_mask] / SIGMA
    assert r.min() >= 19 and r.max() <= 106 and r.max() - r.min() > 50


@pytest.mark.parametrize("level", ["curvature", "wavelength"])
def test_scenarios_take_the_fault_options(level):
    rec = sc.simulate_scenario("moving-contact", rng=np.random.default_rng(0), frames=100,
                               level=level, component_outliers=0.02,
                               outlier_scale=(25.0, 100.0))
    mask = rec.outlier_mask
    assert mask.shape == rec.data.shape
    lo, hi = _binomial_band(mask.size, 0.02)
    assert lo <= mask.sum() <= hi


@pytest.mark.parametrize("kwargs, fragment", [
    (dict(component_outliers=1.5), "component_outliers must be a probability"),
    (dict(outlier_scale=(50.0, 25.0)), "outlier_scale"),
    (dict(outlier_scale=(0.0, 25.0)), "outlier_scale"),
    (dict(outlier_scale=(1.0, 2.0, 3.0)), "outlier_scale"),
    (dict(outlier_scale=-1.0), "outlier_scale"),
])
def test_fault_options_bad_input(kwargs, fragment):
    with pytest.raises(ValueError, match=fragment):
        sc.simulate_scenario(rng=np.random.default_rng(0), frames=4, **kwargs)


# --------------------------------------------------------------------------- acceptance
ACCEPT_FRAMES, ACCEPT_RATE = 400, 50.0


@pytest.fixture(scope="module")
def faulty():
    """A moving, rotating point load (``moving_point_load``: the location sweeps 0.08 →
    0.16 m, the force 0.15 → 0.35 N and its direction 0 → 1.5 rad, all smoothly) over
    400 frames at 50 Hz, with 10 % of the gratings missing per frame, 5 % of the frames
    dropped and 1 % of the values hit by gross errors of 25–100 σ."""
    times = np.arange(ACCEPT_FRAMES) / ACCEPT_RATE
    lm = fg.LoadModel(L, n_point=1)
    truth = simulate.moving_point_load(times)
    rec = simulate.simulate_recording(ROD, STATIONS, lm, truth, times, SIGMA,
                                      np.random.default_rng(0), missing=0.1, dropout=0.05,
                                      component_outliers=0.01, outlier_scale=(25.0, 100.0))
    # the process is tuned once (process="auto") and passed to every method
    process = tracking.choose_process(rec.sensor.model(lm, False), rec.times,
                                      rec.sensor.model_measurements(rec.data)).process
    return rec, process


@pytest.mark.parametrize("method", tracking.METHODS)
def test_every_method_with_its_defaults_survives_the_faults(faulty, method):
    """Force RMSE ≤ 0.5 % of the largest true force and 95 % coverage within 93–98 %.

    Coverage is :func:`fbgfilter.metrics.score`'s: the fraction of the 400 frames × 3
    components (s, fx, fy) whose truth lies in mean ± 1.96 σ. The frames are strongly
    correlated (the estimates follow a smooth truth and share a process model), so the
    effective number of independent draws is far below 1200 — which is why the band is
    the issue's 93–98 % rather than a binomial one.
    """
    rec, process = faulty
    options = {"lag": CLI_LAG} if method == "fixed-lag" else {}
    series = fg.track(rec.sensor, rec.times, rec.data, loads=rec.load_model, method=method,
                      process=process, **options)
    assert np.all(np.isfinite(series.mean)) and np.all(np.isfinite(series.cov))
    acc = metrics.score(series, rec.truth)
    f_max = np.max(np.linalg.norm(rec.truth[:, 1:], axis=1))
    assert acc.n_frames == ACCEPT_FRAMES
    assert acc.force_rmse <= 0.005 * f_max, 100 * acc.force_rmse / f_max
    assert 0.93 <= acc.coverage <= 0.98, acc.coverage
    if method in tracking.GRAPH_METHODS:
        # the default Huber loss caught the gross errors: every hit value has a weight
        # below DOWNWEIGHT, and (almost) no clean value does
        d = series.diagnostics
        assert d["robust"] == DEFAULT_ROBUST
        n_hit = int(rec.outlier_mask.sum())
        assert 0.95 * n_hit <= d["downweighted"] <= n_hit + 5, (d["downweighted"], n_hit)
        # and the frames with down-weighted rows are those with a gross error
        flagged = d["downweighted_rows"] > 0
        assert np.count_nonzero(flagged & ~rec.outlier) <= 2
        assert np.count_nonzero(rec.outlier & ~rec.dropped & ~flagged) <= 2


def test_graph_without_the_robust_loss_is_overconfident(faulty):
    """The default matters: the same smoother with ``robust=False`` loses coverage."""
    rec, process = faulty
    series = fg.track(rec.sensor, rec.times, rec.data, loads=rec.load_model,
                      method="smoother", process=process, robust=False)
    assert metrics.score(series, rec.truth).coverage < 0.9
    assert series.diagnostics["downweighted"] == 0


# --------------------------------------------------------------------------- regressions
def _track(sim, method, **kw):
    if method == "fixed-lag":
        kw["lag"] = CLI_LAG
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the tuner's "at its bound"
        return fg.track(sim.sensor, sim.times, sim.data, loads=sim.load_model,
                        method=method, **kw)


@pytest.fixture(scope="module")
def ramp():
    """The "ramp" scenario (a point load at a fixed place whose force rises, holds and
    falls): the constant-velocity model is chosen and the location's process factor
    ends at the tuner's lower bound, ~1e-15 of its rate's prior variance — gtsam's
    Cholesky then failed with "Indeterminate linear system ... x0" (issue 12)."""
    sim = sc.simulate_scenario("ramp", rng=np.random.default_rng(0), frames=250, rate=100.0)
    ekf = _track(sim, "ekf")
    return sim, ekf


@pytest.mark.parametrize("method", tracking.GRAPH_METHODS)
def test_ramp_with_a_load_that_stops(ramp, method):
    sim, ekf = ramp
    assert ekf.process.kind == "constant_velocity"
    series = _track(sim, method, process=ekf.process)
    assert np.all(np.isfinite(series.mean)) and np.all(np.isfinite(series.cov))
    # as accurate as the Kalman filter on the same recording (within 50 %)
    f_ref = metrics.score(ekf, sim.truth).force_rmse
    assert metrics.score(series, sim.truth).force_rmse <= 1.5 * f_ref


@pytest.fixture(scope="module")
def vanishing():
    """"appear-disappear": a load whose force is exactly zero for a while (its location
    is then unobservable, held only by the process model), then reappears elsewhere;
    both process kinds tuned once each. With the tuned random walk (location density at
    ~1e2 m²/s) the fixed-lag smoother's location used to drift to the base and stay
    there (force RMSE 60 % of max)."""
    sim = sc.simulate_scenario("appear-disappear", rng=np.random.default_rng(1), frames=150,
                               rate=100.0)
    model = sim.sensor.model(sim.load_model, False)
    Z = sim.sensor.model_measurements(sim.data)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        procs = {kind: tracking.choose_process(model, sim.times, Z, process=kind).process
                 for kind in ("constant_velocity", "random_walk")}
    return sim, procs


@pytest.mark.parametrize("kind", ["constant_velocity", "random_walk"])
@pytest.mark.parametrize("method", tracking.GRAPH_METHODS)
def test_load_that_goes_to_zero(vanishing, method, kind):
    sim, procs = vanishing
    assert np.min(np.linalg.norm(sim.truth[:, 1:], axis=1)) == 0.0
    series = _track(sim, method, process=procs[kind])
    assert np.all(np.isfinite(series.mean)) and np.all(np.isfinite(series.cov))
    # the EKF (gating, re-acquisition) reaches ~0.25 % of max here
    f_max = np.max(np.linalg.norm(sim.truth[:, 1:], axis=1))
    assert metrics.score(series, sim.truth).force_rmse <= 0.01 * f_max


def test_cli_ramp_isam2(tmp_path):
    """The command line of issue 12: ``simulate ramp`` then ``estimate --method isam2``."""
    from fbgfilter import cli

    rec, out = tmp_path / "ramp.csv", tmp_path / "est.csv"
    assert cli.main(["simulate", "ramp", "--frames", "250", "--out", str(rec)]) == 0
    t0 = time.perf_counter()
    assert cli.main(["estimate", str(rec), "--config", str(rec.with_suffix(".toml")),
                     "--method", "isam2", "--out", str(out), "--quiet"]) == 0
    assert out.exists() and time.perf_counter() - t0 < 30


def test_recording_outlier_mask_is_optional_and_checked():
    rec = sc.simulate_scenario(rng=np.random.default_rng(0), frames=4)
    assert rec.outlier_mask.shape == rec.data.shape and not rec.outlier_mask.any()
    bare = fg.Recording(times=rec.times, data=rec.data, level="curvature")
    assert bare.outlier_mask is None  # a file, or older code: not known
    with pytest.raises(ValueError, match="outlier_mask must have the shape of data"):
        fg.Recording(times=rec.times, data=rec.data, level="curvature",
                     outlier_mask=np.zeros((4, 3), bool))
    assert not rec.outlier_mask.flags.writeable


@pytest.mark.parametrize("method", ["ekf-rts", "ukf-rts"])
def test_smoother_never_widens_the_filter_where_a_location_is_capped(method):
    """A load that vanishes and comes back, tracked with the fixed "point:1" model and the
    defaults (wavelength level, 3 % dropped frames, 5 % missing cores, 1 % gross errors):
    while the load is absent its location is unobservable and the filter caps its
    variance at (L²/12). The RTS pass takes the process model's prediction (F P Fᵀ + Q,
    before the cap) for its gain: then, as for a linear-Gaussian smoother, no smoothed
    variance exceeds the filtered one, and the smoother's force error is no worse than
    the filter's. With the capped prediction the gain reached ~6e3 and the smoothed force
    was 9 N ± 79 N on frames the filter had at 0 ± 0.3 mN (RMSE 1.35 N, ukf-rts)."""
    rec = sc.simulate_scenario("appear-disappear", rng=np.random.default_rng(7), frames=300,
                               level="wavelength", dropout=0.03, missing=0.05,
                               outliers=0.01)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = fg.track(rec.sensor, rec.times, rec.data, method=method)
    var_s = np.einsum("tii->ti", s.cov)
    var_f = np.einsum("tii->ti", s.filtered_cov)
    # (to 2 %: the filter's consider update of a weak load's location is not the
    # optimal posterior, and a rate's smoothed variance then exceeds its filtered one by
    # up to 4e-4 where the load vanishes)
    assert np.all(var_s <= 1.02 * var_f + 1e-18)
    fi = [s.names.index("p0.fx"), s.names.index("p0.fy")]
    truth = rec.truth[:, [1, 2]]

    def rmse(mean):
        return float(np.sqrt(np.mean((mean[:, fi] - truth) ** 2)))
    assert rmse(s.mean) <= 1.05 * rmse(s.filtered_mean)
