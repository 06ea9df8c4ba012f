"""axial="auto" (the default): the axial force of a point load is estimated when the
data call for it (fbgfilter/estimators/axial.py).

Targets of issue 10 (demo rod, 20 gratings, σ = 0.02 1/m):

* an oblique point load (0.3 N at s = 0.185 m, axial direction cosine up to 0.6),
  estimated with the defaults: force error ≤ 1 % of its magnitude, location ≤ 1 mm —
  on frames of the library's simulator and on frames of an independent scipy shooting
  solution (tests/analytic.py);
* a tip load whose axial compression grows to 0.45 of the buckling load, tracked with
  the defaults: transverse force RMSE ≤ 1 % of its maximum, axial RMSE ≤ 5 % of its
  maximum;
* a purely transverse load: the defaults keep the model without the axial force in
  most frames, and the interval coverage.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

import fbgfilter as fg
from fbgfilter.estimators.axial import AxialChoice, check_axial, score_test
from fbgfilter.estimators.initialisation import recording_axial_choice
from fbgfilter.estimators.snapshot import FORCE_SCALE
from fbgfilter.scenarios import DEFAULT_ROD, DEFAULT_STATIONS
from fbgfilter.simulate import simulate_recording

try:  # tests/ importable as a (namespace) package
    from tests import analytic as an
except ImportError:  # prepend import mode puts tests/ itself on sys.path
    import analytic as an

ROD = DEFAULT_ROD
L = ROD.length
SIGMA = 0.02
SENSOR = fg.Sensor(ROD, DEFAULT_STATIONS, noise_std=SIGMA)
#: buckling load of the clamped-free column, N
P_CR = np.pi ** 2 * ROD.EI / (4 * L ** 2)
AXIAL = fg.LoadModel(L, 1, 0, axial=True)


def _oblique(magnitude: float, cosine: float, azimuth: float = 0.0) -> np.ndarray:
    """Force of the given magnitude with axial direction cosine ``cosine``, (3,) N."""
    t = magnitude * np.sqrt(1.0 - cosine ** 2)
    return np.array([t * np.cos(azimuth), t * np.sin(azimuth), magnitude * cosine])


def _frame(theta: np.ndarray, rng: np.random.Generator, lm=AXIAL) -> np.ndarray:
    u = SENSOR.model(lm).evaluate(theta).z.reshape(-1, 2)
    return u + SIGMA * rng.standard_normal(u.shape)


def _force_and_location_error(est: fg.Estimate, s: float, f: np.ndarray):
    """|f̂ − f| (3-D, fz = 0 when not estimated) and |ŝ − s| of the estimate's point load
    nearest to s."""
    lm = est.load_model
    best = min(lm.point_blocks, key=lambda b: abs(est.mean[b.location] - s))
    fhat = np.zeros(3)
    fhat[:2] = est.mean[best.force]
    if best.axial is not None:
        fhat[2] = est.mean[best.axial]
    return float(np.linalg.norm(fhat - f)), float(abs(est.mean[best.location] - s))


# ---------------------------------------------------------------- one frame
@pytest.mark.parametrize("cosine", [0.3, 0.6, -0.3, -0.6])
def test_oblique_load_with_the_defaults(cosine):
    """10 seeded frames per direction (0.3 N at s = 0.185 m, azimuth 0.4 rad), fixed
    spec "point:1" with the default axial="auto": the RMS transverse force error ≤ 1 %
    of the magnitude, location RMS ≤ 1 mm, and the 3-D force error at the Cramér–Rao
    bound (RMS within 1.3 × its CRLB value), which is itself ≤ 1 % except at cosine
    +0.6 (tension): there the CRLB of the 3-D force is 1.16 % of the magnitude (σ of
    fz 3.1 mN at σ = 0.02 1/m), so no estimator reaches 1 % there on average."""
    s, F = 0.185, 0.3
    f = _oblique(F, cosine, azimuth=0.4)
    th = np.array([s, *f])
    crlb = fg.crlb(SENSOR, theta=th, load_model=AXIAL)
    crlb_rms = float(np.sqrt(np.trace(crlb[1:, 1:])))
    rng = np.random.default_rng(7 + int(10 * cosine))
    f_err, t_err, s_err = [], [], []
    for _ in range(10):
        est = fg.estimate_snapshot(SENSOR, _frame(th, rng), "point:1")
        assert est.load_model.spec == "pointz:1"
        choice = est.diagnostics["axial"]
        assert isinstance(choice, AxialChoice) and choice.axial
        assert choice.probabilities["pointz:1"] > 0.99
        d = est.mean - th
        f_err.append(np.sum(d[1:] ** 2))
        t_err.append(np.sum(d[1:3] ** 2))
        s_err.append(d[0] ** 2)
    rms = lambda e: float(np.sqrt(np.mean(e)))  # noqa: E731
    assert rms(t_err) <= 0.01 * F, rms(t_err)
    assert rms(s_err) <= 1e-3, rms(s_err)
    assert rms(f_err) <= 1.3 * crlb_rms, (rms(f_err), crlb_rms)
    if cosine != 0.6:
        assert crlb_rms <= 0.009 * F and rms(f_err) <= 0.01 * F


def test_oblique_load_with_auto_loads():
    """loads="auto" (every default): the hypotheses include the axial variants, which
    win with their posterior probability reported; error within 1 % / 1 mm on each of
    3 seeded frames at cosine −0.6 and 0.3, and the evidence of the plain hypotheses
    (the two-load explanations without axial force) far below."""
    s, F = 0.185, 0.3
    for cosine, seed in ((-0.6, 1), (0.3, 2)):
        f = _oblique(F, cosine)
        rng = np.random.default_rng(seed)
        for _ in range(3):
            est = fg.estimate_snapshot(SENSOR, _frame(np.array([s, *f]), rng))
            assert est.load_model.spec == "pointz:1"
            probs = est.diagnostics["probabilities"]
            assert probs["pointz:1"] > 0.99 and probs["point:1"] < 1e-6
            assert "pointz:1" in [h.spec for h in est.hypotheses]
            ferr, serr = _force_and_location_error(est, s, f)
            assert ferr <= 0.01 * F and serr <= 1e-3


def test_oblique_load_on_an_independent_scipy_elastica():
    """Frames from a scipy shooting solution of the planar elastica (tests/analytic.py),
    not from the library's solver: 0.3 N at s = 0.185 m, axial direction cosine −0.6
    (compression) and +0.6; RMS over 4 seeded frames: 3-D force ≤ 1 % of the magnitude
    in compression (≤ 1.3 × its Cramér–Rao value in tension, where that bound is 1.16 %),
    location ≤ 1 mm."""
    s, F = 0.185, 0.3
    for cosine in (-0.6, 0.6):
        f = _oblique(F, cosine)
        u2 = an.inclined_point_load_curvature(DEFAULT_STATIONS, s, f[0], f[2], ROD.EI)
        exact = np.column_stack([np.zeros_like(u2), u2])
        # the independent solution agrees with the library's rod solve
        lib = fg.solve_static(ROD, [fg.PointLoad(s, f)], DEFAULT_STATIONS).curvature[:, :2]
        np.testing.assert_allclose(lib, exact, atol=1e-6 * np.abs(u2).max())
        crlb = fg.crlb(SENSOR, theta=np.array([s, *f]), load_model=AXIAL)
        limit = max(0.01 * F, 1.3 * float(np.sqrt(np.trace(crlb[1:, 1:]))))
        rng = np.random.default_rng(11)
        f_err, s_err = [], []
        for _ in range(4):
            y = exact + SIGMA * rng.standard_normal(exact.shape)
            est = fg.estimate_snapshot(SENSOR, y)
            assert est.load_model.spec == "pointz:1"
            ferr, serr = _force_and_location_error(est, s, f)
            f_err.append(ferr ** 2)
            s_err.append(serr ** 2)
        assert np.sqrt(np.mean(f_err)) <= limit and np.sqrt(np.mean(s_err)) <= 1e-3
        if cosine < 0:
            assert limit == 0.01 * F


def test_oblique_load_in_tension_tracked_with_the_defaults():
    """The issue's target "force ≤ 1 % of its magnitude, location ≤ 1 mm" at the
    direction cosine +0.6 (tension), where one frame cannot reach it (its Cramér–Rao
    bound is 1.16 %): a held contact recorded for 0.5 s at 100 Hz, frames from the
    independent scipy elastica (tests/analytic.py) plus noise, tracked by ``fg.track``
    with every default (process chosen and tuned, axial="auto"). The axial variant is
    chosen for the recording and the RMS 3-D force error over the frames after the
    first 0.1 s is ≤ 1 % of the magnitude, the location ≤ 1 mm; the 95 % intervals of
    the last frame contain the truth in every component (3-σ check of the scale: the
    errors are at most 3 reported σ)."""
    s, F, cosine = 0.185, 0.3, 0.6
    f = _oblique(F, cosine)
    u2 = an.inclined_point_load_curvature(DEFAULT_STATIONS, s, f[0], f[2], ROD.EI)
    exact = np.column_stack([np.zeros_like(u2), u2])
    T = 50
    times = np.arange(T) / 100.0
    rng = np.random.default_rng(5)
    z = exact[None] + SIGMA * rng.standard_normal((T, *exact.shape))
    series = fg.track(SENSOR, times, z, loads="point:1")
    assert series.load_model.spec == "pointz:1"
    truth = np.array([s, *f])
    d = series.theta[10:] - truth
    f_rms = float(np.sqrt(np.mean(np.sum(d[:, 1:] ** 2, axis=1))))
    s_rms = float(np.sqrt(np.mean(d[:, 0] ** 2)))
    crlb_one = float(np.sqrt(np.trace(fg.crlb(SENSOR, theta=truth,
                                              load_model=AXIAL)[1:, 1:])))
    assert crlb_one > 0.01 * F                  # one frame cannot reach the target
    assert f_rms <= 0.01 * F, (f_rms, crlb_one)
    assert s_rms <= 1e-3, s_rms
    last = series[T - 1]
    assert np.all(np.abs(last.mean - truth) <= 3.0 * last.std), (last.mean - truth,
                                                                   last.std)


def test_without_axial_the_same_frame_is_wrong_and_implausible():
    """The motivation: the model without the axial force misses by centimetres."""
    s, F = 0.185, 0.3
    f = _oblique(F, 0.6)
    y = _frame(np.array([s, *f]), np.random.default_rng(3))
    est = fg.estimate_snapshot(SENSOR, y, "point:1", axial=False)
    ferr, serr = _force_and_location_error(est, s, f)
    assert serr > 5e-3 and ferr > 0.1 * F and est.diagnostics["p_value"] < 1e-10


def test_transverse_loads_keep_the_plain_model_and_its_coverage():
    """200 independent seeded frames of one transverse point load (random location,
    magnitude 0.02–0.4 N, direction): the defaults choose the model without the axial
    force in at least 90 % (measured 97 % on the first 40), and the 95 % ellipsoid of
    (s, fx, fy) covers the truth in 90–99.6 % (±3 binomial σ at n = 200 around 95 %)."""
    rng = np.random.default_rng(2026)
    plain = fg.LoadModel(L, 1, 0)
    n, axial, covered, fitted = 200, 0, 0, 0
    q = chi2.ppf(0.95, 3)
    for _ in range(n):
        s = rng.uniform(0.05, L)
        F, a = rng.uniform(0.02, 0.4), rng.uniform(0, 2 * np.pi)
        th = np.array([s, F * np.cos(a), F * np.sin(a)])
        est = fg.estimate_snapshot(SENSOR, _frame(th, rng, plain), "point:1")
        choice = est.diagnostics["axial"]
        axial += choice.axial
        fitted += bool(choice.fitted)
        idx = [est.load_model.index(k) for k in ("p0.s", "p0.fx", "p0.fy")]
        d = est.mean[idx] - th
        covered += float(d @ np.linalg.solve(est.cov[np.ix_(idx, idx)], d)) <= q
    assert axial <= 0.1 * n, axial
    assert 0.90 * n <= covered <= 0.996 * n, covered
    # the score test spares most of the axial refits
    assert fitted <= 0.5 * n, fitted


def test_score_test_predicts_the_fitted_evidence_for_a_transverse_load():
    """The linearised Bayes factor of the score test against the Laplace evidences of
    both fits (a transverse load: the linearisation holds)."""
    from fbgfilter.estimators.snapshot_problem import prepare_frame
    from fbgfilter.estimators.snapshot_runner import Runner

    rng = np.random.default_rng(5)
    plain = fg.LoadModel(L, 1, 0)
    y = _frame(np.array([0.15, 0.25, -0.1]), rng, plain)
    base = fg.estimate_snapshot(SENSOR, y, "point:1", axial=False)
    full = fg.estimate_snapshot(SENSOR, y, "pointz:1")
    data = prepare_frame(DEFAULT_STATIONS, y, SENSOR.curvature_noise_cov())
    runner = Runner(ROD, data, axial=False, options=SENSOR.options, solver="lm",
                    max_iter=60, tol=1e-6, n_starts=2)
    pred = score_test(runner.problem("pointz:1"), plain, base.theta,
                      base.diagnostics["base_moment"], FORCE_SCALE)
    log_bf = full.diagnostics["log_evidence"] - base.diagnostics["log_evidence"]
    assert pred["pointz:1"][0] == pytest.approx(log_bf, abs=0.2)
    # its Gauss–Newton start is next to the fitted axial estimate
    np.testing.assert_allclose(pred["pointz:1"][1], full.mean, atol=3 * full.std.max())


def test_axial_options_and_explicit_layouts():
    rng = np.random.default_rng(9)
    y = _frame(np.array([0.185, *_oblique(0.3, 0.6)]), rng)
    # False: the spec as written; True: every point load axial; pointz names it
    assert fg.estimate_snapshot(SENSOR, y, "point:1", axial=False).load_model.spec == "point:1"
    assert fg.estimate_snapshot(SENSOR, y, "point:1", axial=True).load_model.spec == "pointz:1"
    est = fg.estimate_snapshot(SENSOR, y, "pointz:1", axial=False)
    assert est.names == ("p0.s", "p0.fx", "p0.fy", "p0.fz") and "axial" not in est.diagnostics
    # a θ vector as initial fixes the variant by its length
    e3 = fg.estimate_snapshot(SENSOR, y, "point:1", initial=[0.18, 0.2, 0.0])
    e4 = fg.estimate_snapshot(SENSOR, y, "point:1", initial=[0.18, 0.2, 0.0, 0.1])
    assert e3.load_model.spec == "point:1" and e4.load_model.spec == "pointz:1"
    with pytest.raises(ValueError, match="entries"):
        fg.estimate_snapshot(SENSOR, y, "point:1", initial=[0.18, 0.2])
    # a previous estimate of the axial variant warm-starts the same decision
    warm = fg.estimate_snapshot(SENSOR, y, "point:1", initial=e4)
    assert warm.load_model.spec == "pointz:1"
    np.testing.assert_allclose(warm.mean, e4.mean, atol=1e-2 * e4.std.max())
    with pytest.raises(ValueError, match="axial"):
        fg.estimate_snapshot(SENSOR, y, "point:1", axial="yes")
    assert check_axial("AUTO") == "auto" and check_axial(np.True_) is True


# ---------------------------------------------------------------- a recording
def _tip_recording(T: int = 150, seed: int = 3):
    """A tip load: transverse 0.05 → 0.1 N, axial compression 0 → 0.45 P_cr, 100 Hz."""
    times = np.arange(T) / 100.0
    tau = times / times[-1]
    fx = 0.05 + 0.05 * tau
    fz = -0.45 * P_CR * tau
    truth = np.column_stack([np.full(T, L), fx, np.zeros(T), fz])
    rec = simulate_recording(ROD, DEFAULT_STATIONS, AXIAL, truth, times, SIGMA,
                             np.random.default_rng(seed))
    return times, rec.data, truth


def test_tip_load_with_growing_compression_tracked_with_the_defaults():
    times, z, truth = _tip_recording()
    series = fg.track(SENSOR, times, z, loads="point:1")
    choice = series.diagnostics["axial"]
    assert choice.axial and choice.spec == "pointz:1" and len(choice.frames) == 8
    assert series.load_model.spec == "pointz:1"
    th = series.theta
    f_err = np.sqrt(np.mean(np.sum((th[:, 1:3] - truth[:, 1:3]) ** 2, axis=1)))
    fz_err = np.sqrt(np.mean((th[:, 3] - truth[:, 3]) ** 2))
    assert f_err <= 0.01 * np.max(np.hypot(truth[:, 1], truth[:, 2])), f_err
    assert fz_err <= 0.05 * np.max(np.abs(truth[:, 3])), fz_err


def test_transverse_recording_tracks_the_plain_model_at_its_own_cost():
    T = 60
    times = np.arange(T) / 100.0
    fx = 0.1 + 0.1 * np.sin(2 * np.pi * times)
    truth = np.column_stack([np.full(T, 0.15), fx, 0.5 * fx])
    plain = fg.LoadModel(L, 1, 0)
    rec = simulate_recording(ROD, DEFAULT_STATIONS, plain, truth, times, SIGMA,
                             np.random.default_rng(4))
    auto = fg.track(SENSOR, times, rec.data, loads="point:1", method="ekf")
    off = fg.track(SENSOR, times, rec.data, loads="point:1", method="ekf", axial=False)
    choice = auto.diagnostics["axial"]
    assert not choice.axial and choice.probabilities["point:1"] > 0.99
    # the same filter as without the option: identical estimates
    assert auto.names == off.names
    np.testing.assert_array_equal(auto.mean, off.mean)


def test_given_process_or_prior_fixes_the_axial_variant_by_size():
    times, z, _ = _tip_recording(T=40)
    proc4 = fg.ProcessModel("random_walk", np.full(4, 1e-4))
    s4 = fg.track(SENSOR, times, z, loads="point:1", method="ekf", process=proc4)
    assert s4.load_model.spec == "pointz:1" and s4.diagnostics["axial"] is None
    proc3 = fg.ProcessModel("random_walk", np.full(3, 1e-4))
    s3 = fg.track(SENSOR, times, z, loads="point:1", method="ekf", process=proc3)
    assert s3.load_model.spec == "point:1"
    with pytest.raises(ValueError, match="size 5"):
        fg.track(SENSOR, times, z, loads="point:1", method="ekf",
                 process=fg.ProcessModel("random_walk", np.full(5, 1e-4)))
    # no point load: nothing to decide
    sd = fg.track(SENSOR, times, z, loads="dist:1", method="ekf",
                  process=fg.ProcessModel("random_walk", np.full(4, 1e-4)))
    assert sd.diagnostics["axial"] is None


def test_recording_choice_sums_the_frames_evidence():
    times, z, _ = _tip_recording(T=40)
    model = SENSOR.model("point:1")
    choice = recording_axial_choice(model, SENSOR.model_measurements(z), n_frames=3)
    assert len(choice.frames) == 3 and choice.spec == "pointz:1"
    # the sum of the per-frame comparisons
    total = 0.0
    for k in choice.frames:
        est = fg.estimate_snapshot(SENSOR, z[k], "point:1")
        ev = est.diagnostics["axial"].log_evidence
        total += ev["pointz:1"] - ev["point:1"]
    assert choice.log_evidence["pointz:1"] == pytest.approx(total, rel=1e-6)


def test_saved_axial_process_is_read_back_for_the_plain_spec(tmp_path):
    """A process tuned with the axial force chosen by axial="auto" is read back for the
    same spec string (CLI --process-from), and refused when the axial force is excluded."""
    from fbgfilter.io import read_estimates, write_estimates

    times, z, _ = _tip_recording(T=40)
    proc4 = fg.ProcessModel("random_walk", np.full(4, 1e-4))
    series = fg.track(SENSOR, times, z, loads="pointz:1", method="ekf", process=proc4)
    csv, _ = write_estimates(tmp_path / "run.csv", series)
    assert read_estimates(csv).load_model.spec == "pointz:1"
    proc = fg.read_process(csv, sensor=SENSOR, loads="point:1")
    assert proc.n_params == 4
    assert fg.read_process(csv, loads=fg.LoadModel.from_spec("pointz:1", L)).n_params == 4
    with pytest.raises(ValueError, match="tuned for loads pointz:1"):
        fg.read_process(csv, loads="point:1", axial=False)
    with pytest.raises(ValueError, match="tuned for loads"):
        fg.read_process(csv, loads="point:2")


def test_cli_snapshot_series_decides_the_axial_force_once():
    """The CLI's per-frame snapshot method needs one layout for the recording: the axial
    force is decided once (as fg.track does) and every frame is fitted with it."""
    from fbgfilter import cli

    T = 6
    times = np.arange(T) / 10.0
    f = _oblique(0.3, -0.6)
    truth = np.tile([0.185, *f], (T, 1))
    rec = simulate_recording(ROD, DEFAULT_STATIONS, AXIAL, truth, times, SIGMA,
                             np.random.default_rng(8))
    run = cli.estimate_recording(SENSOR, rec, "snapshot", "point:1")
    series = run.series
    assert series.load_model.spec == "pointz:1" and series.diagnostics["axial"].axial
    assert series.theta.shape == (T, 4) and not series.rejected.any()
    assert np.max(np.abs(series.theta[:, 3] - f[2])) < 0.01 * 0.3


def test_cli_axial_option_and_config_key(tmp_path):
    """--axial auto|on|off over the configuration's [estimation] axial key; the
    tracker and snapshot runs honour it."""
    import argparse
    import dataclasses

    from fbgfilter import cli, io

    opts = cli.estimation_options(argparse.Namespace(axial="off"), None)
    assert opts.axial is False and "axial" in opts.explicit
    assert cli.estimation_options(argparse.Namespace(axial="on"), None).axial is True
    assert cli.estimation_options(argparse.Namespace(), None).axial == "auto"
    cfg = dataclasses.replace(io.default_config(), axial=False)
    path = io.write_config(cfg, tmp_path / "c.toml")
    assert io.load_config(path).axial is False
    assert cli.estimation_options(argparse.Namespace(axial=None), io.load_config(path)).axial \
        is False
    bad = path.read_text().replace("axial = false", "axial = \"yes\"")
    (tmp_path / "bad.toml").write_text(bad)
    with pytest.raises(Exception, match="axial"):
        io.load_config(tmp_path / "bad.toml")
    times, _, truth = _tip_recording(T=30)
    rec = simulate_recording(ROD, DEFAULT_STATIONS, AXIAL, truth, times, SIGMA,
                             np.random.default_rng(3))
    off = cli.estimate_recording(SENSOR, rec, "snapshot", "point:1", axial=False)
    assert off.series.load_model.spec == "point:1" and "axial" not in off.series.diagnostics
    on = cli.estimate_recording(SENSOR, rec, "ekf", "point:1", axial=True,
                                process=fg.ProcessModel("random_walk", np.full(4, 1e-4)))
    assert on.series.load_model.spec == "pointz:1"


def test_oblique_load_covariance_is_calibrated():
    """100 independent seeded frames of the oblique load (25 per axial direction cosine
    0.3, 0.6, −0.3, −0.6), defaults: the 95 % ellipsoid of (s, fx, fy, fz) covers the
    truth in 88–100 % of the frames (±3 binomial σ at n = 100; measured 97)."""
    q = chi2.ppf(0.95, 4)
    rng = np.random.default_rng(99)
    covered = 0
    for cosine in (0.3, 0.6, -0.3, -0.6):
        th = np.array([0.185, *_oblique(0.3, cosine, 0.4)])
        for _ in range(25):
            est = fg.estimate_snapshot(SENSOR, _frame(th, rng), "point:1")
            assert est.load_model.spec == "pointz:1"
            d = est.mean - th
            covered += float(d @ np.linalg.solve(est.cov, d)) <= q
    assert 88 <= covered <= 100, covered


def test_recording_choice_is_not_swayed_by_gross_errors():
    """2 % of the frames with a gross error (30 σ) and 10 % missing values: the recording
    decision stays with the truth, axial for the compressed tip load, plain for a
    transverse one (frames chosen by their median, not their norm)."""
    times, _, truth = _tip_recording(T=80)
    rec = simulate_recording(ROD, DEFAULT_STATIONS, AXIAL, truth, times, SIGMA,
                             np.random.default_rng(21), outliers=0.02, missing=0.1)
    model = SENSOR.model("point:1")
    assert recording_axial_choice(model, SENSOR.model_measurements(rec.data)).axial
    plain = fg.LoadModel(L, 1, 0)
    flat = np.column_stack([np.full(80, 0.12), 0.1 + 0.05 * np.sin(times), np.full(80, 0.05)])
    rec0 = simulate_recording(ROD, DEFAULT_STATIONS, plain, flat, times, SIGMA,
                              np.random.default_rng(22), outliers=0.02, missing=0.1)
    choice = recording_axial_choice(model, SENSOR.model_measurements(rec0.data))
    assert not choice.axial and choice.probabilities["point:1"] > 0.99
