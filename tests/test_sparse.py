"""Sparse and irregular layouts (issue 11, item 3): 3–4 stations at irregular positions.

The instrument is a needle: L = 0.2 m, solid, 1.27 mm, E = 83 GPa (EI = 0.0106 N·m²),
curvature noise σ = 0.05 1/m per component (docs/estimators.md, "Sparse layouts"), a
point load in the tip region. Every estimator works with 3 and 4 active areas and with
one of them missing (NaN), ``loads="auto"`` skips the hypotheses such a frame cannot
support and says why, and the snapshot estimate of a tip load is efficient (RMS error
within 1.2 × the Cramér–Rao bound) with calibrated 95 % intervals.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import fbgfilter as fg
from fbgfilter.estimators.identifiability import unsupported_reason
from fbgfilter.estimators.tracking import METHODS

ROD = fg.Rod(length=0.2, diameter=1.27e-3, youngs_modulus=83e9)
SIGMA = 0.05
LAYOUTS = {3: np.array([0.04, 0.11, 0.155]), 4: np.array([0.050, 0.105, 0.145, 0.185])}
TIP_LOAD = fg.PointLoad(0.18, (0.08, -0.05, 0.0))
POINT = fg.LoadModel.from_spec("point:1", ROD.length)
#: the hypotheses of loads="auto" with k_max = 2 (without axial variants)
BASE_SPECS = {"none", "point:1", "point:2", "dist:1", "point:1+dist:1", "dist:2"}


def _frame(stations, load, rng, missing=None):
    u = fg.solve_static(ROD, [load], stations).curvature[:, :2]
    z = u + SIGMA * rng.standard_normal(u.shape)
    if missing is not None:
        z[missing] = np.nan
    return z


def _rows(M, missing=()):
    return np.array([r for r in range(2 * M) if r // 2 not in missing])


# ------------------------------------------------------------------ identifiability
def test_too_many_parameters_is_a_stated_reason():
    st = LAYOUTS[3]
    reason = unsupported_reason(fg.LoadModel.from_spec("point:1+dist:1", 0.2), st, _rows(3))
    assert "7 parameters but only 6 valid measurements" in reason
    assert "3 valid stations at 40, 110, 155 mm" in reason


def test_two_stations_cannot_locate_a_distributed_load():
    # 4 parameters, 4 measurements, but in small deflection station 1 sees
    # (fx, fy)·(c − s₁) and station 2 (inside the patch) (fx, fy)·w/8: the force
    # direction twice, so only 3 combinations of (c, w, fx, fy)
    st = LAYOUTS[3]
    rows = _rows(3, missing=(1,))
    reason = unsupported_reason(fg.LoadModel.from_spec("dist:1", 0.2), st, rows)
    assert reason is not None and "cannot be told apart" in reason
    assert unsupported_reason(POINT, st, rows) is None


def test_small_deflection_rank_agrees_with_the_rod_model():
    """Independent reference: the exact Jacobian of the rod model at a tiny load (small
    deflection), in the parameters' natural scales (lengths in L, forces in the applied
    force). Unidentifiable per the test ⇒ rank deficient there; identifiable ⇒ full
    rank at some placement."""
    def rcond(stations, rows, spec, theta):
        sensor = fg.Sensor(ROD, stations, noise_std=SIGMA)
        lm = fg.LoadModel.from_spec(spec, ROD.length)
        _, H = sensor.model(spec).h_and_jacobian(np.asarray(theta))
        scale = np.array([ROD.length if u == "m" else f for u in lm.units])
        J = H[rows] * scale
        sv = np.linalg.svd(J, compute_uv=False)
        return sv[-1] / sv[0]

    st = LAYOUTS[3]
    f = 1e-5   # N: deflection ~1e-6 of the length
    # dist:1 on the stations at 40 and 155 mm, wherever it is
    rows2 = _rows(3, missing=(1,))
    for c, w in ((0.155, 0.01), (0.1, 0.03), (0.17, 0.02)):
        assert rcond(st, rows2, "dist:1", [c, w, f, 0.6 * f]) < 1e-6
    # point:2 on 3 stations: one load between the 2nd and 3rd station, one beyond: 6
    # parameters, 6 measurements, full rank
    assert unsupported_reason(fg.LoadModel.from_spec("point:2", 0.2), st, _rows(3)) is None
    assert rcond(st, _rows(3), "point:2", [0.13, f, 0.5 * f, 0.18, -0.4 * f, f]) > 1e-6


@pytest.mark.parametrize("M", [3, 4])
@pytest.mark.parametrize("missing", [None, 1])
def test_auto_on_sparse_layouts_reports_what_it_skips(M, missing):
    st = LAYOUTS[M]
    rng = np.random.default_rng(10 * M + (missing or 0))
    sensor = fg.Sensor(ROD, st, noise_std=SIGMA)
    z = _frame(st, TIP_LOAD, rng, missing)
    est = fg.estimate_snapshot(sensor, z, loads="auto")
    diag = est.diagnostics
    fitted = {h.spec for h in diag["hypotheses"]}
    skipped = set(diag["skipped_hypotheses"])
    assert set(diag["skipped_reasons"]) == skipped
    assert BASE_SPECS <= fitted | skipped
    assert not fitted & skipped
    rows = _rows(M, () if missing is None else (missing,))
    for spec, reason in diag["skipped_reasons"].items():
        assert isinstance(reason, str) and reason
        if spec in BASE_SPECS:
            assert reason == unsupported_reason(fg.LoadModel.from_spec(spec, 0.2), st,
                                                rows)
    # every hypothesis with more parameters than valid measurements is skipped
    m = rows.size
    for spec in fitted:
        assert fg.LoadModel.from_spec(spec, 0.2).n_params <= m
    assert est.load_model.spec == "point:1"
    err = est.mean - POINT.theta([TIP_LOAD])
    assert np.all(np.abs(err) < 4.0 * np.sqrt(np.diag(est.cov)))


def test_auto_on_one_station_says_why_nothing_fits():
    st = LAYOUTS[3]
    sensor = fg.Sensor(ROD, st, noise_std=SIGMA)
    z = _frame(st, TIP_LOAD, np.random.default_rng(1), missing=[0, 1])
    est = fg.estimate_snapshot(sensor, z, loads="auto")
    # one station: 2 measurements, "none" is the only hypothesis left
    assert est.load_model.spec == "none"
    assert "3 parameters but only 2 valid measurements" in \
        est.diagnostics["skipped_reasons"]["point:1"]


# ------------------------------------------------------------------ snapshot and CRLB
@pytest.mark.parametrize("M", [3, 4])
@pytest.mark.parametrize("missing", [None, 1])
def test_point_snapshot_and_crlb_on_sparse_layouts(M, missing):
    st = LAYOUTS[M]
    sensor = fg.Sensor(ROD, st, noise_std=SIGMA)
    if missing is not None:
        kept = np.delete(st, missing)
        reduced = fg.Sensor(ROD, kept, noise_std=SIGMA)
    else:
        reduced = sensor
    bound = fg.crlb(reduced, [TIP_LOAD])
    sd = np.sqrt(np.diag(bound))
    assert np.all(np.isfinite(sd)) and sd[0] < 0.02     # located to within 2 cm
    # the bound is (JᵀR⁻¹J)⁻¹: a station's worth of noise less information with NaN
    assert np.all(sd >= np.sqrt(np.diag(fg.crlb(sensor, [TIP_LOAD]))) * (1 - 1e-9))
    rng = np.random.default_rng(3 + M)
    est = fg.estimate_snapshot(sensor, _frame(st, TIP_LOAD, rng, missing), loads="point:1")
    # (s, fx, fy) by name: with the default axial="auto" the estimate may carry p0.fz
    # (on 3-4 stations the evidence for or against it is weak: 5-40 % posterior mass)
    idx = [est.names.index(nm) for nm in POINT.names]
    err = est.mean[idx] - POINT.theta([TIP_LOAD])
    assert np.all(np.abs(err) < 4.0 * sd)
    assert est.diagnostics["n_valid"] == 2 * (M - (missing is not None))


def test_fixed_hypothesis_with_too_few_measurements_is_refused():
    st = LAYOUTS[3]
    sensor = fg.Sensor(ROD, st, noise_std=SIGMA)
    z = _frame(st, TIP_LOAD, np.random.default_rng(2), missing=[1])
    with pytest.raises(ValueError, match="6 parameters but only 4 valid measurements"):
        fg.estimate_snapshot(sensor, z, loads="point:2")


def test_tip_load_on_a_4_active_area_needle_is_efficient_and_calibrated():
    """Issue 11 target. 1100 independent draws, each its own truth: s ~ U[0.17, 0.20] m
    (either side of the last active area at 185 mm), |F| ~ U[0.05, 0.2] N in a random
    transverse direction (tip deflection 6–25 mm), one noisy frame. At 1100 draws the
    binomial σ of a 95 % coverage is 0.66 %: the band 93–97 % is ±3.0 σ. The fits are
    warm-started at the truth to keep the test fast (cold starts: 2000 draws in
    benchmarks/bench_sparse.py give the same figures: RMS/CRLB 1.03, 1.03, 1.01,
    coverage 94.6, 95.5, 95.5 %)."""
    st = LAYOUTS[4]
    sensor = fg.Sensor(ROD, st, noise_std=SIGMA)
    rng = np.random.default_rng(2026)
    n = 1100
    z95 = 1.959963984540054
    err, sd, bound = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    for k in range(n):
        a = rng.uniform(0.0, 2.0 * np.pi)
        f = rng.uniform(0.05, 0.2)
        load = fg.PointLoad(rng.uniform(0.17, 0.2), (f * np.cos(a), f * np.sin(a), 0.0))
        truth = POINT.theta([load])
        est = fg.estimate_snapshot(sensor, _frame(st, load, rng), loads="point:1",
                                   initial=truth)
        err[k] = est.mean - truth
        sd[k] = np.sqrt(np.diag(est.cov))
        bound[k] = np.sqrt(np.diag(fg.crlb(sensor, [load], load_model=POINT)))
    ratio = np.sqrt(np.mean((err / bound) ** 2, axis=0))
    cover = np.mean(np.abs(err) <= z95 * sd, axis=0)
    assert np.all(ratio < 1.2), ratio
    assert np.all((cover >= 0.93) & (cover <= 0.97)), cover


# ------------------------------------------------------------------ tracking
def _recording(M, rng, T=150):
    times = np.arange(T) / 50.0
    truth = np.column_stack([0.18 + 0.012 * np.sin(2.0 * times),
                             0.08 * np.cos(1.0 * times),
                             -0.05 + 0.02 * np.sin(1.5 * times)])
    rec = fg.simulate_recording(ROD, LAYOUTS[M], POINT, truth, times, SIGMA, rng)
    z = rec.data.copy()
    z[T // 2:, 1] = np.nan      # one active area lost half-way: 3 -> 2 or 4 -> 3 remain
    return rec.sensor, times, z, truth


@pytest.mark.parametrize("M", [3, 4])
@pytest.mark.parametrize("method", METHODS)
def test_track_on_sparse_layouts(method, M):
    sensor, times, z, truth = _recording(M, np.random.default_rng(7 * M))
    kw = {"lag": 0.2} if method == "fixed-lag" else {}   # fixed-lag has no default lag
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # a tuning factor at its bound
        series = fg.track(sensor, times, z, method=method, **kw)
    th = series.theta
    assert np.all(np.isfinite(th))
    sd = np.sqrt(np.array([np.diag(c)[:3] for c in series.cov]))
    # the per-frame precision limit of the layout with the station lost
    reduced = fg.Sensor(ROD, np.delete(LAYOUTS[M], 1), noise_std=SIGMA)
    lim = np.sqrt(np.diag(fg.crlb(reduced, [fg.PointLoad(0.18, (0.06, -0.04, 0.0))])))
    rmse = np.sqrt(np.mean((th - truth) ** 2, axis=0))
    # filtering many frames does at least as well as one frame's bound
    assert np.all(rmse < 1.5 * lim), (rmse, lim)
    # no divergence: the errors stay within 4 reported σ nearly everywhere
    assert np.mean(np.all(np.abs(th - truth) < 4.0 * sd, axis=1)) > 0.9


@pytest.mark.parametrize("method, options", [("ekf", {}), ("smoother", {}),
                                             ("ukf", {"alpha": 0.3})])
def test_track_with_two_stations_throughout(method, options):
    """3 areas, one lost for the whole recording: 4 rows for 3 parameters in every frame
    (the tracker starts from a frame with one more row than parameters). The UKF's
    default spread (±√3 σ) reaches deep into the nonlinearity of the broad first prior
    here (force RMSE 3–7 × the EKF's, inside its own wide intervals); a narrower one
    (alpha=0.3) tracks as the EKF does (docs/estimators.md, "Sparse layouts")."""
    sensor, times, z, truth = _recording(3, np.random.default_rng(1))
    z[:, 1] = np.nan
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        series = fg.track(sensor, times, z, method=method, **options)
    assert series.diagnostics["initial"]["source"] == "snapshot"
    reduced = fg.Sensor(ROD, np.delete(LAYOUTS[3], 1), noise_std=SIGMA)
    lim = np.sqrt(np.diag(fg.crlb(reduced, [fg.PointLoad(0.18, (0.06, -0.04, 0.0))])))
    rmse = np.sqrt(np.mean((series.theta - truth) ** 2, axis=0))
    assert np.all(rmse < 1.5 * lim), (rmse, lim)


@pytest.mark.parametrize("M", [3, 4])
def test_smoother_location_is_not_pulled_to_the_middle(M):
    """The batch factor graph on a sparse layout with a tip-region load: its weak
    location prior (uniform over the rod) is added only to frames whose location is
    unobserved. On every frame it pulled the location towards the middle of the rod
    by (σ₁ / (L/√12))² of its offset — 2–3 mm on 3 gratings — and added rows the fit
    did not count: measured before the change (4 seeded recordings) a mean
    standardised location error of −1.45 (M = 3) and −1.77 (M = 4), 95 % coverage of
    the location 0.63 / 0.59, and fit p-values of 0 (a false misfit warning); after:
    −0.10 / −0.39, 0.98 / 0.97, p 0.28–0.77. Three recordings (frames of one track are
    correlated, so the bounds are loose: no coverage claim is made here)."""
    z_loc, cover = [], []
    for seed in range(3):
        sensor, times, z, truth = _recording(M, np.random.default_rng(100 + seed))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)   # a tuning factor at its bound
            series = fg.track(sensor, times, z, method="smoother", axial=False)
        sd = np.sqrt(np.array([np.diag(c)[:3] for c in series.cov]))
        e = (series.theta - truth) / sd
        z_loc.append(e[:, 0])
        cover.append(np.mean(np.abs(e) < 1.96, axis=0))
        assert series.fit.p_value > 1e-3, series.fit       # no false misfit
        assert series.diagnostics["location_prior_rows"] == 0   # the load is always seen
    assert abs(np.mean(np.concatenate(z_loc))) < 0.8, np.mean(np.concatenate(z_loc))
    assert np.all(np.mean(cover, axis=0) > 0.85), cover


def test_location_prior_only_where_the_location_is_unobserved():
    """``needs_location_prior``: a location known to 5 mm does not get the prior; one
    known to no better than a third of the prior's σ (L/√12) does."""
    from fbgfilter.estimators.graph import LOCATION_PRIOR_FRACTION, _GraphProblem
    model = fg.Sensor(ROD, LAYOUTS[4], noise_std=SIGMA).model("point:1", False)
    proc = fg.ProcessModel("random_walk", np.ones(3))
    p = _GraphProblem(model, proc, np.array([0.1, 0.0, 0.0]), np.eye(3), None)
    sd_prior = ROD.length / np.sqrt(12.0)
    assert not p.needs_location_prior(np.diag([5e-3 ** 2, 1.0, 1.0]))
    assert p.needs_location_prior(np.diag([(1.01 * LOCATION_PRIOR_FRACTION * sd_prior) ** 2,
                                           1e-6, 1e-6]))
    assert not p.needs_location_prior(np.diag([(0.99 * LOCATION_PRIOR_FRACTION
                                                * sd_prior) ** 2, 1.0, 1.0]))


# --------------------------------------------------- the axial force on sparse layouts
def test_axial_auto_does_not_invent_an_axial_force_on_four_gratings():
    """A transverse tip-region load on the 4-grating needle, one frame each, the default
    axial="auto": the axial variant must not be chosen. With the evidence alone it was
    in 11 of 300 seeded frames (3.7 %: tensions of 1–3 N, |fz| / σ 1.4–2.9, transverse
    forces 2–3 × too large, by log Bayes factors just above ln 10); with the Wald test
    of ``AXIAL_MIN_SIGNIFICANCE`` 1 of 300. 100 independent frames here; at most 2
    allowed (at 3.7 % the expected count is 3.7)."""
    rng = np.random.default_rng(0)
    sensor = fg.Sensor(ROD, LAYOUTS[4], noise_std=SIGMA)
    chosen = 0
    for _ in range(100):
        a, f = rng.uniform(0, 2 * np.pi), rng.uniform(0.03, 0.2)
        load = fg.PointLoad(rng.uniform(0.15, 0.2), (f * np.cos(a), f * np.sin(a), 0.0))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            est = fg.estimate_snapshot(sensor, _frame(LAYOUTS[4], load, rng), "point:1")
        chosen += est.load_model.spec != "point:1"
    assert chosen <= 2, chosen


def test_axial_variant_beyond_buckling_is_rejected():
    """A recording of a transverse tip-region load on 4 gratings (one lost half-way)
    where one of the 8 frames of the recording's axial decision fits a buckled branch
    (fz = −0.96 N, 1.5 × the buckling load of the column, fx, fy ≈ 0 ± 0.1 mN, log
    Bayes factor +320): the variant is rejected, the plain model tracked. ``fg.track``'s
    default decides from the tuning pass' linearised screen (no snapshot fit of the
    variant, see docs/estimators.md); the snapshot comparison it falls back to
    (``recording_axial_choice``) fits the buckled branch and rejects it."""
    from fbgfilter.estimators.axial import AXIAL_BUCKLING_FRACTION, beyond_buckling
    from fbgfilter.estimators.initialisation import recording_axial_choice
    sensor, times, z, truth = _recording(4, np.random.default_rng(101))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        series = fg.track(sensor, times, z, method="ekf")
        choice = recording_axial_choice(sensor.model("point:1"), sensor.model_measurements(z))
    assert series.load_model.spec == "point:1", series.diagnostics["axial"]
    assert choice.spec == "point:1", choice
    assert "pointz:1" in choice.fitted, choice
    # the criterion itself: the clamped column up to s buckles at π² EI / (4 s²)
    lm = fg.LoadModel(ROD.length, 1, 0, axial=True)
    s = 0.18
    p_cr = np.pi ** 2 * ROD.EI / (4 * s ** 2)
    for fz, beyond in ((-0.95 * AXIAL_BUCKLING_FRACTION * p_cr, False),
                       (-1.01 * AXIAL_BUCKLING_FRACTION * p_cr, True),
                       (+3.0 * p_cr, False)):                    # tension never buckles
        est = fg.Estimate(np.array([s, 0.05, 0.0, fz]), np.eye(4) * 1e-6,
                          lm.names, lm)
        assert beyond_buckling(est, ROD) is beyond, fz
