"""The defaults' work before the filter (issue 13): process choice and tuning on one shared
linearised recording, and the recording's axial decision screened from the tuning's
following pass — side by side with the previous defaults (per-candidate linearisations
scored by one EKF pass each, tests/reference.py; the snapshot comparison of
``recording_axial_choice``): the same process and axial decision, the same accuracy and
coverage within noise."""

import numpy as np
import pytest

import fbgfilter as fg
from fbgfilter.estimators.initialisation import recording_axial_choice, screened_axial_choice
from fbgfilter.estimators.kalman import EKFTracker
from fbgfilter.estimators.tuning import choose_process, default_process_noise, tuning_start
from fbgfilter.metrics import score
from fbgfilter.scenarios import DEFAULT_ROD, DEFAULT_STATIONS, simulate_scenario
from fbgfilter.simulate import simulate_recording

try:  # tests/ importable as a (namespace) package
    from tests.reference import previous_default_process
except ImportError:  # prepend import mode puts tests/ itself on sys.path
    from reference import previous_default_process

ROD = DEFAULT_ROD
L = ROD.length
SIGMA = 0.02
SENSOR = fg.Sensor(ROD, DEFAULT_STATIONS, noise_std=SIGMA)
P_CR = np.pi ** 2 * ROD.EI / (4 * L ** 2)
AXIAL = fg.LoadModel(L, 1, 0, axial=True)


@pytest.mark.parametrize("scenario,seed", [("moving-contact", 3), ("ramp", 5)])
def test_defaults_match_the_previous_defaults_side_by_side(scenario, seed):
    """The demo scenario and a force ramp at a fixed contact, 600 frames: the defaults
    choose the process kind the previous defaults chose, with factors within 25 %, the
    same axial decision, and the UKF with either process gives force and location RMSE
    within 10 % and 95 % coverage within 2 points of each other. The comparison is
    paired (the same recording, the same filter; only the process differs), so the
    band is on the effect of the tuning, not on the recording's own scatter (its errors
    are correlated over ~100 frames: a few tens of independent draws, ±3 binomial σ of
    the coverage itself would be ±10 points)."""
    rec = simulate_scenario(scenario, rng=np.random.default_rng(seed), frames=600)
    new = fg.track(rec.sensor, rec.times, rec.data)
    assert new.diagnostics["tuning_passes"] == 1
    Z = rec.sensor.model_measurements(rec.data)
    base = rec.sensor.model("point:1")
    old_axial = recording_axial_choice(base, Z)
    assert new.diagnostics["axial"].spec == old_axial.spec == "point:1"
    model = rec.sensor.model(old_axial.spec)
    proc, _, _, old_ll = previous_default_process(model, rec.times, Z)
    assert new.process.kind == proc.kind
    new_ll = new.diagnostics["process_log_likelihood"]
    assert (new_ll["constant_velocity"] > new_ll["random_walk"]) == \
        (old_ll["constant_velocity"] > old_ll["random_walk"])
    ratio = new.process.spectral_density / proc.spectral_density
    assert np.all((ratio > 0.8) & (ratio < 1.25)), ratio
    old = fg.track(rec.sensor, rec.times, rec.data, loads=old_axial.spec, axial=False,
                   process=proc)
    a, b = score(new, rec.truth), score(old, rec.truth)
    assert abs(a.force_rmse / b.force_rmse - 1) < 0.1, (a, b)
    assert abs(a.location_rmse / b.location_rmse - 1) < 0.1, (a, b)
    assert abs(a.coverage - b.coverage) < 0.02, (a, b)
    assert 0.85 < a.coverage < 1.0, a


def test_shared_linearisation_ranks_the_candidates_as_the_ekf_passes_do():
    """The candidates' log-likelihoods on the shared linearised recording are within a
    few nats of one EKF pass each over the same frames with the same tuned process
    (what the previous defaults scored with), far below the gap between the kinds."""
    rec = simulate_scenario("moving-contact", rng=np.random.default_rng(8), frames=400)
    model = rec.sensor.model("point:1", False)
    Z = rec.sensor.model_measurements(rec.data)
    t = rec.times
    start = tuning_start(model, t, Z, default_process_noise(model, "random_walk", t[-1]))
    ch = choose_process(model, t, Z, start=start)
    assert ch.n_evaluations == 1
    lin = dict(ch.log_likelihood)
    idx = start.frames
    for kind, tun in ((ch.process.kind, ch.tuning),):
        fw = EKFTracker(model=model, process=tun.process, prior_mean=ch.prior_mean,
                        prior_cov=ch.prior_cov).forward(t[idx], Z[idx])
        ekf = float(np.nansum(fw["robust_log_likelihood"]))
        assert abs(lin[kind] - ekf) < 5.0, (lin[kind], ekf)
    gap = abs(lin["constant_velocity"] - lin["random_walk"])
    assert gap > 50.0, lin


def _tip(fz_fraction: float, T: int = 150, seed: int = 3):
    times = np.arange(T) / 100.0
    tau = times / times[-1]
    truth = np.column_stack([np.full(T, L), 0.05 + 0.05 * tau, np.zeros(T),
                             -fz_fraction * P_CR * tau])
    rec = simulate_recording(ROD, DEFAULT_STATIONS, AXIAL, truth, times, SIGMA,
                             np.random.default_rng(seed))
    return times, SENSOR.model_measurements(rec.data)


@pytest.mark.parametrize("fz_fraction", [0.0, 0.02, 0.05, 0.45])
def test_axial_screen_never_overrules_the_snapshot_comparison(fz_fraction):
    """A tip load with a growing axial compression (0, 2, 5 and 45 % of the buckling
    load at the end): the screen from the tuning's following pass either leaves the
    decision to the snapshot comparison (None) or agrees with it; without compression
    it decides by itself, for the plain model, without a fit."""
    times, Z = _tip(fz_fraction)
    model = SENSOR.model("point:1")
    full = SENSOR.model(AXIAL)
    start = tuning_start(model, times, Z, default_process_noise(model, "random_walk", 1.5))
    f = start.followed
    screened = screened_axial_choice(model, full, Z, start.frames[f], start.trajectory[f])
    reference = recording_axial_choice(model, Z)
    if screened is not None:
        assert screened.spec == reference.spec == "point:1"
        assert screened.fitted == () and len(screened.frames) == 8
    if fz_fraction == 0.0:
        assert screened is not None and screened.probabilities["point:1"] > 0.99
    if fz_fraction == 0.45:
        assert screened is None and reference.spec == "pointz:1"


def test_track_defaults_use_the_screen_and_fall_back_to_the_comparison():
    """fg.track with axial="auto": a transverse recording is decided by the screen (no
    variant fitted), a compressed tip load by the snapshot comparison, as before."""
    times, Z = _tip(0.0, T=80)
    s = fg.track(SENSOR, times, Z.reshape(80, -1, 2), method="ekf")
    assert s.diagnostics["axial"].fitted == () and s.load_model.spec == "point:1"
    times, Z = _tip(0.45, T=80)
    s = fg.track(SENSOR, times, Z.reshape(80, -1, 2), method="ekf")
    assert s.diagnostics["axial"].fitted == ("pointz:1",)
    assert s.load_model.spec == "pointz:1"
