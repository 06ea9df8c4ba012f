"""Tests for fbgfilter.estimators.segmentation (curvature segmentation).

References: the Euler–Bernoulli closed forms of ``tests/analytic.py`` (independent of
the package) and the nonlinear rod solver in the small-load limit.
"""

from __future__ import annotations

import numpy as np
import pytest

import fbgfilter as fg
from fbgfilter.estimators.segmentation import (
    hypothesis_specs,
    segment_curvature,
    small_deflection_curvature,
)

try:  # tests/ importable as a (namespace) package
    from tests import analytic as an
except ImportError:  # prepend import mode puts tests/ itself on sys.path
    try:
        import analytic as an
    except ImportError:
        import sys
        from pathlib import Path

        sys.path.insert(0, str(Path(__file__).resolve().parent))
        import analytic as an

ROD = fg.Rod(length=0.2, diameter=1e-3, youngs_modulus=60e9)
STATIONS = np.linspace(0.005, 0.195, 20)
EI = ROD.EI
SENSOR = fg.Sensor(ROD, STATIONS, noise_std=0.02)


def analytic_curvature(loads, s=STATIONS):
    """(M, 2) linear curvature from the closed forms: fx drives +u2, fy drives −u1."""
    u = np.zeros((np.size(s), 2))
    for ld in loads:
        if isinstance(ld, fg.PointLoad):
            fx, fy = ld.force[0], ld.force[1]
            u[:, 1] += an.euler_bernoulli_point_load_curvature(s, fx, ld.s, EI)
            u[:, 0] -= an.euler_bernoulli_point_load_curvature(s, fy, ld.s, EI)
        else:
            qx, qy = ld.force_per_length[0], ld.force_per_length[1]
            u[:, 1] += an.euler_bernoulli_interval_load_curvature(s, qx, ld.start, ld.end, EI)
            u[:, 0] -= an.euler_bernoulli_interval_load_curvature(s, qy, ld.start, ld.end, EI)
    return u


CASES = {
    "point:1": [fg.PointLoad(0.1234, (0.3, -0.2, 0.0))],
    "point:2": [fg.PointLoad(0.0831, (0.3, -0.2, 0.0)), fg.PointLoad(0.1717, (-0.1, 0.4, 0.0))],
    "dist:1": [fg.DistributedLoad(0.0412, 0.0893, (5.0, -3.0, 0.0))],
    "dist:2": [fg.DistributedLoad(0.0313, 0.0722, (5.0, -3.0, 0.0)),
               fg.DistributedLoad(0.1188, 0.1679, (-2.0, 6.0, 0.0))],
    "point:1+dist:1": [fg.PointLoad(0.1834, (0.3, -0.2, 0.0)),
                       fg.DistributedLoad(0.0313, 0.0722, (5.0, -3.0, 0.0))],
}


def theta_of(spec, loads):
    return fg.LoadModel.from_spec(spec, ROD.length).theta(loads)


def test_small_deflection_curvature_matches_closed_forms():
    loads = CASES["point:1+dist:1"] + CASES["point:2"]
    np.testing.assert_allclose(small_deflection_curvature(ROD, loads, STATIONS),
                               analytic_curvature(loads), rtol=1e-12, atol=1e-12)


def test_small_deflection_curvature_is_the_limit_of_the_rod_solver():
    loads = CASES["point:1+dist:1"]
    scale = 1e-4            # FL²/EI ~ 1e-5: nonlinear terms ~1e-5 relative
    small = [fg.PointLoad(ld.s, np.asarray(ld.force) * scale) if isinstance(ld, fg.PointLoad)
             else fg.DistributedLoad(ld.start, ld.end, np.asarray(ld.force_per_length) * scale)
             for ld in loads]
    u = fg.solve_static(ROD, small, STATIONS).curvature[:, :2] / scale
    lin = small_deflection_curvature(ROD, loads, STATIONS)
    np.testing.assert_allclose(u, lin, rtol=0, atol=1e-4 * np.abs(lin).max())


@pytest.mark.parametrize("spec", list(CASES))
def test_segmentation_is_exact_on_small_deflection_profiles(spec):
    loads = CASES[spec]
    u = analytic_curvature(loads)
    seg = segment_curvature(SENSOR, u, loads="auto")
    assert seg.spec == spec
    truth = theta_of(spec, loads)
    np.testing.assert_allclose(seg.theta, truth, rtol=1e-6, atol=1e-7)
    assert seg.best.chi2 < 1e-10
    np.testing.assert_allclose(seg.best.fitted, u, atol=1e-9)
    # BIC strictly prefers the true hypothesis over every other
    others = [f.bic for f in seg.fits if f.spec != spec]
    assert seg.best.bic < min(others)


def test_fixed_hypothesis_and_breakpoints():
    loads = CASES["point:1+dist:1"]
    seg = segment_curvature(SENSOR, analytic_curvature(loads), loads="dist:1+point:1")
    assert seg.spec == "point:1+dist:1" and len(seg.fits) == 1
    np.testing.assert_allclose(seg.breakpoints, [0.0313, 0.0722, 0.1834], atol=1e-8)
    kinds = [type(ld) for ld in seg.loads]
    assert kinds == [fg.PointLoad, fg.DistributedLoad]
    np.testing.assert_allclose(seg.loads[1].force_per_length[:2], (5.0, -3.0), rtol=1e-6)


def test_segmentation_in_the_small_load_limit_of_the_rod_solver():
    loads = CASES["point:2"]
    scale = 1e-3
    small = [fg.PointLoad(ld.s, np.asarray(ld.force) * scale) for ld in loads]
    u = fg.solve_static(ROD, small, STATIONS).curvature[:, :2]
    seg = segment_curvature(fg.Sensor(ROD, STATIONS, noise_std=0.02 * scale), u, loads="auto")
    assert seg.spec == "point:2"
    th = seg.theta
    truth = theta_of("point:2", small)
    np.testing.assert_allclose(th[[0, 3]], truth[[0, 3]], atol=2e-5)           # < 0.02 mm
    np.testing.assert_allclose(th[[1, 2, 4, 5]], truth[[1, 2, 4, 5]], atol=2e-3 * scale)


def test_noisy_profiles_select_the_number_of_loads():
    rng = np.random.default_rng(7)
    correct = 0
    trials = 0
    for spec in ("point:1", "point:2", "dist:1", "point:1+dist:1"):
        for _ in range(3):
            u = analytic_curvature(CASES[spec]) + 0.02 * rng.standard_normal((20, 2))
            seg = segment_curvature(SENSOR, u, loads="auto")
            trials += 1
            correct += (fg.LoadModel.from_spec(seg.spec, 0.2).n_loads
                        == fg.LoadModel.from_spec(spec, 0.2).n_loads)
    assert correct == trials


def test_missing_stations_are_left_out():
    loads = CASES["point:2"]
    u = analytic_curvature(loads)
    u[[2, 9, 15]] = np.nan
    u[5, 1] = np.nan
    seg = segment_curvature(SENSOR, u, loads="point:2")
    np.testing.assert_allclose(seg.theta, theta_of("point:2", loads), rtol=1e-6, atol=1e-7)
    assert seg.n_valid == 40 - 7
    assert np.all(np.isfinite(seg.best.fitted))


def test_precurvature_baseline_is_removed():
    rod = fg.Rod(length=0.2, diameter=1e-3, youngs_modulus=60e9, precurvature=(0.0, 2.0, 0.0))
    # unloaded (a zero tip force: see /work/notes/snapshot_bugs.md)
    u = fg.solve_static(rod, [fg.PointLoad(0.2, (0.0, 0.0, 0.0))], STATIONS).curvature
    assert np.abs(u[:, 1] - 2.0).max() < 1e-12
    seg = segment_curvature(fg.Sensor(rod, STATIONS, noise_std=0.02), u)
    assert seg.spec == "none"


def test_hypothesis_specs():
    assert hypothesis_specs(2) == ["none", "point:1", "dist:1", "point:2", "point:1+dist:1",
                                   "dist:2"]
    assert hypothesis_specs(2, kinds=("point",)) == ["none", "point:1", "point:2"]
    with pytest.raises(ValueError, match="k_max"):
        hypothesis_specs(-1)
    with pytest.raises(ValueError, match="kinds"):
        hypothesis_specs(1, kinds=("moment",))


def test_bad_input():
    u = analytic_curvature(CASES["point:1"])
    with pytest.raises(ValueError, match="measurements must be curvature"):
        segment_curvature(SENSOR, u[:5])
    with pytest.raises(ValueError, match="no finite value"):
        segment_curvature(SENSOR, np.full((20, 2), np.nan))
    with pytest.raises(ValueError, match="noise_std"):
        segment_curvature(fg.Sensor(ROD, STATIONS, noise_std=-1.0), u)
    with pytest.raises(ValueError, match=r"noise_std must be a scalar, \(2,\) per "
                                         r"component or \(20, 2\); got shape \(3,\)"):
        segment_curvature(fg.Sensor(ROD, STATIONS, noise_std=[0.02, 0.02, 0.02]), u)
    with pytest.raises(ValueError, match="noise"):
        segment_curvature(fg.Sensor(ROD, STATIONS), u)
    few = np.full((20, 2), np.nan)
    few[0] = u[0]
    with pytest.raises(ValueError, match="more parameters"):
        segment_curvature(SENSOR, few, loads="point:1")
    with pytest.raises(ValueError, match="inf"):
        segment_curvature(SENSOR, np.where(u > 0, np.inf, u))
    # the old form shows the Sensor form
    with pytest.raises(TypeError, match=r"fg\.segment_curvature\(sensor, curvature\)"):
        segment_curvature(ROD, STATIONS, u, 0.02)


def test_wavelength_sensor_segments_the_converted_curvature():
    """At wavelength level the frame is converted (common mode rejected) and segmented
    with the propagated per-component variances."""
    fiber = fg.MulticoreFiber(STATIONS)
    loads = CASES["point:1+dist:1"]
    u = analytic_curvature(loads)
    wl = fiber.wavelengths(u, temperature_change=5.0)
    seg = segment_curvature(fg.Sensor(ROD, fiber=fiber, noise_pm=1.0), wl, loads="auto")
    assert seg.spec == "point:1+dist:1"
    np.testing.assert_allclose(seg.theta, theta_of("point:1+dist:1", loads), rtol=1e-5,
                               atol=1e-6)


def test_reconstructed_shape_matches_the_rod_solver_at_large_deflection():
    from fbgfilter.estimators.segmentation import reconstruct_shape

    loads = [fg.PointLoad(0.16, (0.6, -0.4, 0.0))]           # FL²/EI ≈ 6: large deflection
    fine = np.linspace(0.0, 0.2, 101)
    sol = fg.solve_static(ROD, loads, fine)
    sol_st = fg.solve_static(ROD, loads, STATIONS)
    shape = reconstruct_shape(STATIONS, sol_st.curvature[:, :2], ROD.length)
    # positions from 20 sampled curvatures: within 1 % of the tip deflection
    tip = np.linalg.norm(sol.positions[-1] - [0, 0, 0.2])
    err = np.abs(shape.p - sol.positions).max()
    assert err < 0.01 * tip
    np.testing.assert_allclose(shape.R[-1], sol.rotations[-1], atol=0.02)


def test_large_deflection_starts_locate_the_loads():
    from fbgfilter.estimators.segmentation import SegmentationStarts

    loads = [fg.PointLoad(0.0361, (-0.557, 0.543, 0.0)),
             fg.PointLoad(0.1905, (0.072, -0.885, 0.0))]
    u = fg.solve_static(ROD, loads, STATIONS).curvature[:, :2]
    var = np.full((20, 2), 0.02 ** 2)
    lm = fg.LoadModel(ROD.length, 2, 0)
    truth = lm.theta(loads)
    large = SegmentationStarts(ROD, STATIONS, u, var)(lm, 1)[0]
    small = SegmentationStarts(ROD, STATIONS, u, var, large_deflection=False)(lm, 1)[0]
    # within a grid step in location and 5 % in force: a start in the right basin
    np.testing.assert_allclose(large[[0, 3]], truth[[0, 3]], atol=0.004)
    np.testing.assert_allclose(large[[1, 2, 4, 5]], truth[[1, 2, 4, 5]], atol=0.05)
    # (the small-deflection segmentation is far off at FL²/EI ≈ 11)
    assert np.max(np.abs(small[[1, 2, 4, 5]] - truth[[1, 2, 4, 5]])) > 0.2
