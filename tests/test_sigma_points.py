"""The cheap sigma-point evaluation (MeasurementModel.evaluate_sigma_points, issue 13).

Reference: the same model's full solve (``evaluate``, every sigma point solved on its own
to a tip-moment tolerance of 1e-13 relative, far below the accuracy asked of the cheap
path). The cheap path solves the points after the mean only as accurately as the noise
needs; its curvature error is bounded by ``curvature_tol`` (default 1 % of the noise σ,
the issue's requirement), checked here over the demo's load range (forces up to 0.45 N,
locations 0.4 L to L, axial compression up to 0.45 of the buckling load) at the UKF's
sigma-point spread around each mean, from the spread of a converged tracker up to 100×.
"""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import MerweScaledSigmaPoints

import fbgfilter as fg
from fbgfilter.model import SIGMA_POINT_ACCURACY
from fbgfilter.rod import LoadStructure, solve_batch, solve_sigma_points

ROD = fg.Rod(length=0.2, diameter=1e-3, youngs_modulus=60e9)
L = ROD.length
P_CR = np.pi ** 2 * ROD.EI / (4 * L ** 2)  # clamped-free buckling load, N
STATIONS = np.linspace(0.005, 0.195, 20)
TIGHT = fg.SolverOptions(tol=1e-13)

# means over the demo's load range: (s, fx, fy) [, fz]
MEANS = [(0.08, 0.15, 0.0), (0.12, 0.25, 0.1), (0.16, 0.24, 0.16), (0.2, 0.45, 0.0),
         (0.2, 0.3, -0.3)]
AXIAL = [0.0, -0.45 * P_CR]
# the spread of a converged curvature-level tracker (σ = 0.02 1/m): std of s, fx, fy
# [, fz] and of their rates (from the moving-contact demo); scaled up to 100x
STD = np.array([1.1e-4, 2.6e-4, 2.1e-4, 2.6e-4])
RATE_STD = np.array([5e-3, 1e-2, 1e-2, 1e-2])


def sigma_points(mean, scale):
    """Merwe sigma points (alpha = sqrt(3/n), as the UKF tracker) of a constant-velocity
    state (θ, θ') with a correlated covariance; rows (2n+1, p) of the θ part."""
    p = len(mean)
    n = 2 * p
    rng = np.random.default_rng(p + int(100 * scale))
    sd = np.r_[STD[:p], RATE_STD[:p]] * scale
    c = rng.uniform(-0.5, 0.5, (n, n))
    corr = np.eye(n) + 0.5 * (c + c.T) / n
    P = corr * np.outer(sd, sd)
    pts = MerweScaledSigmaPoints(n, alpha=min(1.0, np.sqrt(3.0 / n)), beta=2.0, kappa=0.0)
    x = np.r_[mean, np.zeros(p)]
    return pts.sigma_points(x, P)[:, :p]


def model(axial, noise):
    sensor = fg.Sensor(ROD, STATIONS, noise_std=noise)
    return sensor.model("point:1", axial=axial)


@pytest.mark.parametrize("noise", [0.02, 0.005])
@pytest.mark.parametrize("scale", [1.0, 10.0, 100.0])
@pytest.mark.parametrize("fz", AXIAL, ids=["no_axial", "axial_0.45_buckling"])
def test_cheap_sigma_points_match_full_solves_to_the_noise_accuracy(noise, scale, fz):
    axial = fz != 0.0
    mdl = model(axial, noise)
    full = fg.MeasurementModel(mdl.rod, mdl.stations, mdl.load_model, options=TIGHT)
    tol = SIGMA_POINT_ACCURACY * noise
    worst = 0.0
    for mean in MEANS:
        th = sigma_points(mean + ((fz,) if axial else ()), scale)
        ref = full.evaluate(th).z
        m0 = full.evaluate(th[0]).base_moment[0] * (1 + 1e-3)  # a nearby warm start
        cheap = mdl.evaluate_sigma_points(th, initial_moment=m0)
        err = np.abs(cheap.z - ref).max()
        worst = max(worst, err)
        # the mean is solved to the solver's own tolerance (1e-9 relative)
        assert np.abs(cheap.z[0] - ref[0]).max() < 1e-7 * np.abs(ref[0]).max()
        np.testing.assert_allclose(cheap.base_moment, full.evaluate(th).base_moment,
                                   rtol=0, atol=tol * ROD.EI)  # u(0) = m0 / EI
    assert worst < tol, (worst, tol)


def test_without_noise_every_point_gets_the_solver_tolerance():
    mdl = model(False, None)
    th = sigma_points((0.16, 0.24, 0.16), 10.0)
    ref = solve_batch(ROD, LoadStructure(("point",)), mdl.load_model.raw(th)[0], STATIONS,
                      options=TIGHT).curvature[:, :, :2].reshape(th.shape[0], -1)
    z = mdl.evaluate_sigma_points(th).z
    assert np.abs(z - ref).max() < 1e-7 * np.abs(ref).max()


def test_explicit_curvature_tol_is_met():
    mdl = model(False, 0.02)
    full = fg.MeasurementModel(mdl.rod, mdl.stations, mdl.load_model, options=TIGHT)
    for tol in (1e-3, 1e-4, 1e-6):
        th = sigma_points((0.2, 0.45, 0.0), 30.0)
        err = np.abs(mdl.evaluate_sigma_points(th, curvature_tol=tol).z
                     - full.evaluate(th).z).max()
        assert err < tol


def test_points_equal_to_the_mean_are_not_solved_and_mirrors_are_cheaper():
    S = LoadStructure(("point",))
    th = sigma_points((0.16, 0.24, 0.16), 1.0)  # 13 points: 6 equal the mean's θ
    raw = model(False, None).load_model.raw(th)[0]
    m0 = solve_batch(ROD, S, raw[0], STATIONS).base_moment[0]
    old = solve_batch(ROD, S, raw, STATIONS, initial_moment=m0)
    new = solve_sigma_points(ROD, S, raw, STATIONS, theta=th, initial_moment=m0,
                             moment_tol=0.25 * 0.01 * 0.02 * ROD.EI)
    same = np.all(th == th[0], axis=1)
    assert same[1:].sum() == 6
    assert np.all(new.iterations[1:][same[1:]] == 0)
    np.testing.assert_array_equal(new.curvature[same], np.broadcast_to(
        new.curvature[0], new.curvature[same].shape))
    # the sigma points (2 per direction) take fewer integrations than the warm chain
    assert new.iterations.sum() <= 0.6 * old.iterations.sum(), (new.iterations,
                                                                 old.iterations)


def test_a_sigma_point_that_cannot_be_solved_raises_convergence_error():
    mdl = model(False, 0.02)
    th = sigma_points((0.16, 0.24, 0.16), 1.0)
    th[4] = (L, 1e3, 0.0)  # far beyond the model's range
    with pytest.raises(fg.ConvergenceError, match=f"load set 4 of {th.shape[0]}"):
        mdl.evaluate_sigma_points(th)
    # a failing mean is reported as set 0
    th[0] = (L, 1e3, 0.0)
    with pytest.raises(fg.ConvergenceError, match="load set 0 of"):
        mdl.evaluate_sigma_points(th)
    # max_iter=1 cannot reach the tolerance from the default guess
    with pytest.raises(fg.ConvergenceError, match="did not reach the tolerance"):
        solve_sigma_points(ROD, LoadStructure(("point",)), [[L, 0.45, 0.0, 0.0]],
                           STATIONS, options=fg.SolverOptions(max_iter=1))


@pytest.mark.parametrize("bad, match", [
    (dict(theta=np.zeros((2, 3))), "theta must have shape"),
    (dict(moment_tol=-1.0), "moment_tol"),
    (dict(moment_tol=np.nan), "moment_tol"),
    (dict(initial_moment=[0.0, np.nan, 0.0]), "initial_moment"),
    (dict(initial_moment=np.zeros((3, 3))), "initial_moment"),
])
def test_bad_input_is_refused(bad, match):
    params = np.array([[0.1, 0.2, 0.0, 0.0]] * 3)
    with pytest.raises(ValueError, match=match):
        solve_sigma_points(ROD, LoadStructure(("point",)), params, STATIONS, **bad)


def test_model_refuses_bad_theta_and_tolerance():
    mdl = model(False, 0.02)
    with pytest.raises(ValueError, match="theta must have shape"):
        mdl.evaluate_sigma_points(np.zeros(3))
    with pytest.raises(ValueError, match="curvature_tol"):
        mdl.evaluate_sigma_points(np.zeros((1, 3)) + 0.1, curvature_tol=0.0)


def test_wavelength_level_equals_the_fiber_of_the_curvature():
    # without a curvature-level noise, every point is solved to the solver's tolerance;
    # with temperature, dT rides along (it is not a load parameter)
    rng = np.random.default_rng(5)
    fiber = fg.MulticoreFiber(stations=STATIONS, angular_offset=0.3,
                              bragg_wavelength=1550 + rng.uniform(-2, 2, size=(20, 4)),
                              temperature_sensitivity=6.7e-6)
    mdl = fg.Sensor(ROD, fiber=fiber, noise_pm=1.0).model("point:1")
    th = sigma_points((0.16, 0.24, 0.16), 1.0)
    if mdl.temperature:
        th = np.c_[th, np.linspace(-1.0, 1.0, th.shape[0])]
    ref = mdl.evaluate(th).z
    np.testing.assert_allclose(mdl.evaluate_sigma_points(th).z, ref, rtol=0, atol=1e-7)  # nm


@pytest.mark.parametrize("level", ["curvature", "wavelength"])
@pytest.mark.parametrize("method", ["ukf", "ukf-rts"])
def test_ukf_track_with_the_cheap_sigma_points_is_the_full_solves_track(method, level,
                                                                       monkeypatch):
    """The UKF tracker evaluates its sigma points with ``evaluate_sigma_points``; on the
    demo recording (300 frames, fixed process) its track differs from the track with
    every sigma point solved to the solver's tolerance by < 1 % of σ in every mean and
    < 1 % in every standard deviation (measured at curvature level: 8e-4 σ and 1e-4),
    with the same gating and re-acquisitions — the issue's accuracy cost. At wavelength
    level the update runs in curvature space and its points are solved to 1e-3 of the
    curvature-space σ (readout.ReadoutModel)."""
    from fbgfilter.scenarios import simulate_scenario
    sim = simulate_scenario("moving-contact", rng=np.random.default_rng(4), frames=300,
                            level=level)
    proc = fg.track(sim.sensor, sim.times, sim.data, method="ekf").process
    cheap = fg.track(sim.sensor, sim.times, sim.data, method=method, process=proc)
    monkeypatch.setattr("fbgfilter.model.SIGMA_POINT_ACCURACY", 0.0)
    full = fg.track(sim.sensor, sim.times, sim.data, method=method, process=proc)
    sd = np.sqrt(np.einsum("tii->ti", full.cov))
    assert np.max(np.abs(cheap.mean - full.mean) / sd) < 0.01
    assert np.max(np.abs(np.sqrt(np.einsum("tii->ti", cheap.cov)) / sd - 1)) < 0.01
    np.testing.assert_array_equal(cheap.rejected, full.rejected)
