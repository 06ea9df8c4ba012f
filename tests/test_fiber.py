"""Tests for fbgfilter.fiber (multicore FBG fiber model)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import stats

from fbgfilter.fiber import (
    Calibration,
    CurvatureMeasurement,
    MulticoreFiber,
    calibrate,
)

GAUGE = 0.78
K_T = 6.45e-6
R = 37.5e-6


def reference_wavelengths(stations, angles, radii, center, phi0, axis, lam0, gauge, k_t,
                          curvature, axial, d_t):
    """Independent, loop-based implementation of the documented conventions."""
    m_count = len(stations)
    cores = ([(0.0, 0.0)] if center else []) + list(zip(radii, angles))
    lam0 = np.broadcast_to(np.asarray(lam0, float), (m_count, len(cores)))
    axial = np.broadcast_to(np.asarray(axial, float), (m_count,))
    d_t = np.broadcast_to(np.asarray(d_t, float), (m_count,))
    out = np.empty((m_count, len(cores)))
    for m in range(m_count):
        u1, u2 = curvature[m][0], curvature[m][1]
        for k, (r, phi) in enumerate(cores):
            x = axis[0] + r * np.cos(phi + phi0)
            y = axis[1] + r * np.sin(phi + phi0)
            eps = axial[m] + u1 * y - u2 * x
            out[m, k] = lam0[m, k] * (1.0 + gauge * eps + k_t * d_t[m])
    return out


def make_fiber(center=True, phi0=0.0, axis=(0.0, 0.0), m_count=20, **kw):
    return MulticoreFiber(stations=np.linspace(0.005, 0.195, m_count), center_core=center,
                          angular_offset=phi0, axis_offset=axis, **kw)


# ---------------------------------------------------------------------------
# geometry and forward model
# ---------------------------------------------------------------------------
def test_defaults_and_geometry():
    fiber = make_fiber()
    assert fiber.n_cores == 4 and fiber.n_stations == 20
    np.testing.assert_allclose(fiber.core_positions[0], [0.0, 0.0])
    np.testing.assert_allclose(fiber.core_positions[1], [R, 0.0], atol=1e-20)
    np.testing.assert_allclose(fiber.core_positions[2], [R * np.cos(2 * np.pi / 3),
                                                         R * np.sin(2 * np.pi / 3)])
    np.testing.assert_allclose(fiber.strain_matrix,
                               np.column_stack([fiber.core_positions[:, 1],
                                                -fiber.core_positions[:, 0]]))
    assert fiber.bragg_wavelength.shape == (20, 4)
    assert np.all(fiber.bragg_wavelength == 1550.0)
    assert fiber.gauge_factor == GAUGE and fiber.temperature_sensitivity == K_T
    assert make_fiber(center=False).n_cores == 3


def test_immutable():
    fiber = make_fiber()
    with pytest.raises(dataclasses.FrozenInstanceError):
        fiber.gauge_factor = 0.5  # type: ignore[misc]
    for arr in (fiber.stations, fiber.core_positions, fiber.bragg_wavelength,
                fiber.core_radii, fiber.strain_matrix):
        with pytest.raises(ValueError):
            arr[0] = 1.0
    # input arrays are copied
    st = np.array([0.0, 0.1])
    f2 = MulticoreFiber(stations=st)
    st[0] = 5.0
    assert f2.stations[0] == 0.0


def test_hand_computed_single_core():
    # single outer core on +d2; u1 = 1/m bends the fibre so that +d2 is stretched
    fiber = MulticoreFiber(stations=[0.1], core_angles=[np.pi / 2], center_core=False)
    strain = fiber.core_strains([[1.0, 0.0]])
    assert strain.shape == (1, 1)
    np.testing.assert_allclose(strain[0, 0], 37.5e-6, rtol=1e-12)
    shift = fiber.wavelengths([[1.0, 0.0, 123.0]]) - 1550.0  # u3 ignored
    np.testing.assert_allclose(shift[0, 0], 1550.0 * 0.78 * 37.5e-6, rtol=1e-9)
    # core on +d1 with u2 = 1/m is compressed: eps = -u2 * x
    fiber_x = MulticoreFiber(stations=[0.1], core_angles=[0.0], center_core=False)
    np.testing.assert_allclose(fiber_x.core_strains([[0.0, 1.0]])[0, 0], -37.5e-6, rtol=1e-12)


@pytest.mark.parametrize("center", [True, False])
@pytest.mark.parametrize("phi0,axis", [(0.0, (0.0, 0.0)), (0.37, (1.2e-4, -0.8e-4))])
def test_forward_model_and_round_trip(center, phi0, axis):
    rng = np.random.default_rng(1)
    lam0 = 1550.0 + rng.uniform(-2, 2, size=(20, 4 if center else 3))
    fiber = make_fiber(center, phi0, axis, bragg_wavelength=lam0)
    u = rng.uniform(-20, 20, size=(20, 3))
    axial = rng.uniform(-1e-4, 1e-4, size=20)
    d_t = rng.uniform(-5, 5, size=20)
    wl = fiber.wavelengths(u, axial, d_t)
    expected = reference_wavelengths(fiber.stations, [0, 2 * np.pi / 3, 4 * np.pi / 3],
                                     [R] * 3, center, phi0, axis, lam0, GAUGE, K_T,
                                     u, axial, d_t)
    np.testing.assert_allclose(wl, expected, rtol=1e-14)

    # pure bending round trip
    wl0 = fiber.wavelengths(u[:, :2])
    meas = fiber.curvature_from_wavelengths(wl0)
    assert isinstance(meas, CurvatureMeasurement)
    assert meas.curvature.shape == (20, 2) and meas.covariance.shape == (20, 2, 2)
    assert meas.common_mode.shape == (20,) and meas.valid.all()
    np.testing.assert_allclose(meas.curvature, u[:, :2], rtol=1e-9, atol=1e-9 * 20)
    np.testing.assert_allclose(meas.common_mode, 0.0, atol=1e-12)

    # the exposed linear map reproduces the estimate
    g = fiber.inverse_matrix()
    assert g.shape == (20, 2, fiber.n_cores)
    np.testing.assert_allclose(np.einsum("mkc,mc->mk", g, wl0 - lam0), meas.curvature,
                               rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("center", [True, False])
def test_common_mode_rejection(center):
    rng = np.random.default_rng(2)
    fiber = make_fiber(center, phi0=0.2, axis=(5e-5, 2e-5))
    u = rng.uniform(-15, 15, size=(20, 2))
    axial = rng.uniform(-3e-4, 3e-4, size=20)
    d_t = rng.uniform(-30, 30, size=20)
    clean = fiber.curvature_from_wavelengths(fiber.wavelengths(u))
    meas = fiber.curvature_from_wavelengths(fiber.wavelengths(u, axial, d_t))
    np.testing.assert_allclose(meas.curvature, clean.curvature, rtol=1e-9, atol=1e-8)
    np.testing.assert_allclose(meas.curvature, u, rtol=1e-9, atol=1e-8)
    np.testing.assert_allclose(meas.common_mode, GAUGE * axial + K_T * d_t, rtol=1e-8)
    # the inverse map annihilates a pure common-mode shift
    g = fiber.inverse_matrix()
    np.testing.assert_allclose(np.einsum("mkc,mc->mk", g, fiber.bragg_wavelength), 0.0,
                               atol=1e-8)
    # scalar axial strain / temperature are broadcast
    wl_s = fiber.wavelengths(u, 1e-4, 2.0)
    np.testing.assert_allclose(fiber.curvature_from_wavelengths(wl_s).common_mode,
                               GAUGE * 1e-4 + K_T * 2.0, rtol=1e-8)


def test_reference_argument():
    rng = np.random.default_rng(3)
    fiber = make_fiber()
    u = rng.uniform(-10, 10, size=(20, 2))
    # reference measured at a pre-strain / temperature: shift relative to it
    ref = fiber.wavelengths(np.zeros((20, 2)), 0.0, 4.0)
    meas = fiber.curvature_from_wavelengths(fiber.wavelengths(u, 0.0, 4.0), reference=ref)
    np.testing.assert_allclose(meas.curvature, u, rtol=1e-9, atol=1e-8)
    np.testing.assert_allclose(meas.common_mode, 0.0, atol=1e-12)


def test_wavelength_jacobian_finite_differences():
    rng = np.random.default_rng(4)
    fiber = make_fiber(phi0=0.5, axis=(1e-4, 3e-5),
                       bragg_wavelength=1550 + rng.uniform(-3, 3, size=(20, 4)))
    jac = fiber.wavelength_jacobian()
    assert jac.shape == (20, 4, 2)
    u0 = rng.uniform(-10, 10, size=(20, 2))
    h = 1e-3
    for j in range(2):
        du = np.zeros((20, 2))
        du[:, j] = h
        fd = (fiber.wavelengths(u0 + du, 1e-4, 3.0) - fiber.wavelengths(u0 - du, 1e-4, 3.0)) / (2 * h)
        np.testing.assert_allclose(jac[:, :, j], fd, rtol=1e-6, atol=1e-9)


# ---------------------------------------------------------------------------
# noise propagation
# ---------------------------------------------------------------------------
def test_covariance_three_core_closed_form():
    # exactly determined case: covariance = G diag(sigma^2) G^T with G = inv(H)
    fiber = make_fiber(center=False, phi0=0.1, m_count=2)
    sigma_pm = np.array([0.7, 1.0, 1.6])
    pos = fiber.core_positions
    h = np.column_stack([1550 * GAUGE * pos[:, 1], -1550 * GAUGE * pos[:, 0], 1550 * np.ones(3)])
    g = np.linalg.inv(h)[:2]
    expected = g @ np.diag((sigma_pm * 1e-3) ** 2) @ g.T
    cov = fiber.curvature_noise_covariance(sigma_pm)
    assert cov.shape == (2, 2, 2)
    np.testing.assert_allclose(cov, np.broadcast_to(expected, (2, 2, 2)), rtol=1e-8)
    np.testing.assert_allclose(fiber.inverse_matrix(sigma_pm), np.broadcast_to(g, (2, 2, 3)),
                               rtol=1e-8, atol=1e-6 * np.abs(g).max())


def test_covariance_monte_carlo_and_coverage():
    rng = np.random.default_rng(5)
    fiber = make_fiber(center=True, phi0=0.3, m_count=3)
    sigma_pm = np.array([0.5, 1.0, 1.5, 2.0])
    u = rng.uniform(-10, 10, size=(3, 2))
    wl = fiber.wavelengths(u, 2e-4, 1.5)
    n_frames = 20000
    noisy = wl + rng.normal(size=(n_frames, 3, 4)) * sigma_pm * 1e-3
    meas = fiber.curvature_from_wavelengths(noisy, noise_pm=sigma_pm)
    assert meas.curvature.shape == (n_frames, 3, 2) and meas.valid.all()
    predicted = fiber.curvature_noise_covariance(sigma_pm)
    np.testing.assert_allclose(meas.covariance, np.broadcast_to(predicted, meas.covariance.shape),
                               rtol=1e-10)
    err = meas.curvature - u
    for m in range(3):
        sample = np.cov(err[:, m].T)
        p = predicted[m]
        np.testing.assert_allclose(np.diag(sample), np.diag(p), rtol=0.05)
        assert abs(sample[0, 1] - p[0, 1]) / np.sqrt(p[0, 0] * p[1, 1]) < 0.05
        assert np.all(np.abs(err[:, m].mean(axis=0)) < 5 * np.sqrt(np.diag(p) / n_frames))
    d2 = np.einsum("...i,...ij,...j->...", err, np.linalg.inv(predicted), err)
    coverage = np.mean(d2 <= stats.chi2.ppf(0.95, df=2))
    assert 0.93 <= coverage <= 0.97
    # (M, C) noise specification gives the same answer
    np.testing.assert_allclose(fiber.curvature_noise_covariance(np.tile(sigma_pm, (3, 1))),
                               predicted, rtol=1e-12)
    # scaling the noise scales the covariance quadratically
    np.testing.assert_allclose(fiber.curvature_noise_covariance(2.0),
                               4 * fiber.curvature_noise_covariance(1.0), rtol=1e-10)


# ---------------------------------------------------------------------------
# missing cores
# ---------------------------------------------------------------------------
def test_nan_cores():
    rng = np.random.default_rng(6)
    fiber = make_fiber(center=True, phi0=0.4, m_count=4)
    u = rng.uniform(-10, 10, size=(4, 2))
    wl = fiber.wavelengths(u, 1e-4, 5.0)
    full_cov = fiber.curvature_noise_covariance(1.0)
    wl[0, 1] = np.nan             # one outer core missing -> 3 cores left
    wl[1, 0] = np.nan             # centre core missing -> 3 outer cores left
    wl[2, [1, 3]] = np.nan        # only 2 cores left -> invalid
    meas = fiber.curvature_from_wavelengths(wl)
    np.testing.assert_array_equal(meas.valid, [True, True, False, True])
    np.testing.assert_array_equal(meas.n_cores_used, [3, 3, 2, 4])
    np.testing.assert_allclose(meas.curvature[[0, 1, 3]], u[[0, 1, 3]], rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(meas.common_mode[[0, 1, 3]], GAUGE * 1e-4 + K_T * 5.0, rtol=1e-8)
    assert np.all(np.isnan(meas.curvature[2])) and np.isnan(meas.common_mode[2])
    assert np.all(np.isinf(np.diag(meas.covariance[2])))
    # fewer cores -> larger uncertainty; all cores -> nominal covariance
    assert np.all(np.diag(meas.covariance[0]) > np.diag(full_cov[0]))
    np.testing.assert_allclose(meas.covariance[3], full_cov[3], rtol=1e-10,
                               atol=1e-12 * full_cov[3].max())

    # no centre core: losing one of the 3 cores makes the station invalid
    fiber3 = make_fiber(center=False, m_count=2)
    wl3 = fiber3.wavelengths(u[:2])
    wl3[1, 2] = np.nan
    meas3 = fiber3.curvature_from_wavelengths(wl3)
    np.testing.assert_array_equal(meas3.valid, [True, False])
    np.testing.assert_allclose(meas3.curvature[0], u[0], rtol=1e-8)

    # batch with differing NaN patterns per frame
    batch = np.stack([fiber.wavelengths(u), wl])
    mb = fiber.curvature_from_wavelengths(batch)
    np.testing.assert_array_equal(mb.valid[0], True)
    np.testing.assert_array_equal(mb.valid[1], meas.valid)
    np.testing.assert_allclose(mb.curvature[1][meas.valid], meas.curvature[meas.valid])


def test_batch_with_one_core_set_equals_per_frame_least_squares():
    """The batched conversion (one operator for every frame when the same cores are
    present; remembered per core set) against a per-frame weighted least squares by
    numpy's lstsq on the measurement matrix: curvature, common mode, covariance and
    validity, with a core missing at one station in every frame and a station with
    too few cores."""
    rng = np.random.default_rng(11)
    fiber = make_fiber(center=True, phi0=0.3, m_count=5)
    u = rng.uniform(-8, 8, size=(6, 5, 2))
    wl = np.stack([fiber.wavelengths(u[k], rng.uniform(-1e-4, 1e-4), rng.uniform(-3, 3))
                   for k in range(6)])
    wl = wl + rng.normal(0, 2e-3, wl.shape)  # 2 pm noise: the fit is not exact
    wl[:, 1, 2] = np.nan                     # the same core missing in every frame
    wl[:, 3, [1, 2]] = np.nan                # two cores left: invalid station
    sigma_pm = rng.uniform(1.0, 3.0, size=fiber.n_cores)
    for _ in range(2):  # the second call uses the remembered operator
        mb = fiber.curvature_from_wavelengths(wl, noise_pm=sigma_pm)
    H = fiber.measurement_matrix()  # (M, C, 3): shift = H @ (u1, u2, c)
    for k in range(6):
        for m in range(5):
            use = np.isfinite(wl[k, m])
            if use.sum() < 3:
                assert not mb.valid[k, m] and np.all(np.isnan(mb.curvature[k, m]))
                continue
            w = 1.0 / (sigma_pm[use] * 1e-3)
            A = H[m, use] * w[:, None]
            b = (wl[k, m, use] - fiber.bragg_wavelength[m, use]) * w
            sol = np.linalg.lstsq(A, b, rcond=None)[0]
            cov = np.linalg.inv(A.T @ A)
            assert mb.valid[k, m]
            np.testing.assert_allclose(mb.curvature[k, m], sol[:2], rtol=1e-7, atol=1e-9)
            np.testing.assert_allclose(mb.common_mode[k, m], sol[2], rtol=1e-7, atol=1e-12)
            np.testing.assert_allclose(mb.covariance[k, m], cov[:2, :2], rtol=1e-7)
    # a single frame gives the batch's row
    one = fiber.curvature_from_wavelengths(wl[2], noise_pm=sigma_pm)
    np.testing.assert_allclose(one.curvature, mb.curvature[2], rtol=1e-12, atol=1e-12)


def test_collinear_cores_invalid():
    # centre core + two opposite outer cores are collinear: curvature along the
    # line is observable only together with the common mode -> not identifiable
    fiber = MulticoreFiber(stations=[0.1], core_angles=[0.0, np.pi])
    meas = fiber.curvature_from_wavelengths(fiber.wavelengths([[1.0, 2.0]]))
    assert not meas.valid[0]
    with pytest.raises(ValueError, match="fiber"):
        fiber.inverse_matrix()


# ---------------------------------------------------------------------------
# calibration
# ---------------------------------------------------------------------------
def _perturbed_fiber(rng, m_count):
    return MulticoreFiber(
        stations=np.linspace(0.01, 0.2, m_count),
        core_angles=np.array([0, 2 * np.pi / 3, 4 * np.pi / 3]) + rng.normal(0, 0.03, 3),
        core_radii=R * (1 + rng.normal(0, 0.03, 3)),
        angular_offset=0.15,
        axis_offset=(2e-5, -1e-5),
        bragg_wavelength=1550 + rng.uniform(-1, 1, size=(m_count, 4)),
        gauge_factor=0.8,
        temperature_sensitivity=6.7e-6,
    )


def test_calibrate_recovers_gain_and_offset():
    rng = np.random.default_rng(7)
    m_count, n_frames, sigma_pm = 4, 400, 1.0
    true = _perturbed_fiber(rng, m_count)
    u = rng.uniform(-10, 10, size=(n_frames, m_count, 2))
    axial = rng.uniform(-2e-4, 2e-4, size=(n_frames, m_count))
    d_t = rng.uniform(-20, 20, size=(n_frames, m_count))
    wl = true.wavelengths(u, axial, d_t) + rng.normal(0, sigma_pm * 1e-3, (n_frames, m_count, 4))

    cal = calibrate(wl, u)
    assert isinstance(cal, Calibration)
    assert cal.gain.shape == (m_count, 2, 4) and cal.offset.shape == (m_count, 2)
    assert cal.residual_std.shape == (m_count, 2) and cal.reference.shape == (m_count, 4)

    # true map: BLUE of the true fiber (equal noise); offset follows from the reference
    g_true = true.inverse_matrix(sigma_pm)
    off_true = np.einsum("mkc,mc->mk", g_true, cal.reference - true.bragg_wavelength)
    # standard errors from the noise: residual std of the true map times sqrt(diag((X^T X)^-1))
    s = np.sqrt(np.diagonal(true.curvature_noise_covariance(sigma_pm), axis1=1, axis2=2))
    np.testing.assert_allclose(cal.residual_std, s, rtol=0.15)
    for m in range(m_count):
        x = np.column_stack([wl[:, m] - cal.reference[m], np.ones(n_frames)])
        se = np.sqrt(np.diag(np.linalg.inv(x.T @ x)))            # (C+1,)
        z_gain = (cal.gain[m] - g_true[m]) / (s[m][:, None] * se[None, :4])
        z_off = (cal.offset[m] - off_true[m]) / (s[m] * se[4])
        assert np.all(np.abs(z_gain) < 5), z_gain
        assert np.all(np.abs(z_off) < 5), z_off

    # the calibrated gain rejects the common mode nearly as well as the true one
    cm = np.einsum("mkc,mc->mk", cal.gain, true.bragg_wavelength * (K_T * 10.0))
    assert np.all(np.abs(cm) < 5 * s)

    # apply() on fresh frames (with batch dimension) recovers the curvature
    u_new = rng.uniform(-10, 10, size=(50, m_count, 2))
    wl_new = true.wavelengths(u_new, 0.0, 7.0) + rng.normal(0, sigma_pm * 1e-3, (50, m_count, 4))
    est = cal.apply(wl_new)
    assert est.shape == (50, m_count, 2)
    assert np.all(np.abs(est - u_new) < 6 * s)
    assert cal.apply(wl_new[0]).shape == (m_count, 2)


def test_calibrate_without_common_mode_variation_is_min_norm():
    rng = np.random.default_rng(8)
    true = _perturbed_fiber(rng, 2)
    u = rng.uniform(-10, 10, size=(30, 2, 2))
    wl = true.wavelengths(u, 1e-4, 3.0)          # constant common mode, noise free
    # default reference centres the data; rcond truncates the round-off-level
    # singular value of the (otherwise exactly) missing common-mode direction
    cal = calibrate(wl, u, rcond=1e-9)
    np.testing.assert_allclose(cal.apply(wl), u, atol=1e-8)
    jac = true.wavelength_jacobian()
    for m in range(2):
        # minimum-norm gain rows lie in the span of the bending columns
        q, _ = np.linalg.qr(jac[m])
        rows = cal.gain[m].T
        np.testing.assert_allclose(rows - q @ (q.T @ rows), 0.0, atol=1e-8 * np.abs(rows).max())


# ---------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs,match", [
    (dict(stations=[0.0, np.nan, 0.2]), "stations"),
    (dict(stations=[0.0, 0.2, 0.1]), "stations"),
    (dict(stations=[0.1, 0.1]), "stations"),
    (dict(stations=[-0.1, 0.2]), "stations"),
    (dict(stations=[[0.1, 0.2]]), "stations"),
    (dict(stations=[]), "stations"),
    (dict(stations=[0.1], core_radii=-1e-6), "core_radii"),
    (dict(stations=[0.1], core_radii=[1e-5, 1e-5]), "core_radii"),
    (dict(stations=[0.1], core_angles=[0.0, np.inf, 1.0]), "core_angles"),
    (dict(stations=[0.1], core_angles=[], center_core=False), "core_angles"),
    (dict(stations=[0.1], axis_offset=(0.0, 0.0, 0.0)), "axis_offset"),
    (dict(stations=[0.1], axis_offset=(np.nan, 0.0)), "axis_offset"),
    (dict(stations=[0.1], angular_offset=np.nan), "angular_offset"),
    (dict(stations=[0.1, 0.2], bragg_wavelength=np.ones((3, 4))), "bragg_wavelength"),
    (dict(stations=[0.1], bragg_wavelength=-1550.0), "bragg_wavelength"),
    (dict(stations=[0.1], gauge_factor=0.0), "gauge_factor"),
    (dict(stations=[0.1], temperature_sensitivity=np.inf), "temperature_sensitivity"),
])
def test_bad_construction(kwargs, match):
    with pytest.raises(ValueError, match=match):
        MulticoreFiber(**kwargs)


def test_bad_method_input():
    fiber = make_fiber(m_count=3)
    u = np.zeros((3, 2))
    wl = fiber.wavelengths(u)
    with pytest.raises(ValueError, match="curvature"):
        fiber.core_strains(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="curvature"):
        fiber.wavelengths(np.zeros((3, 4)))
    with pytest.raises(ValueError, match="curvature"):
        fiber.wavelengths(np.array([[np.nan, 0.0]] * 3))
    with pytest.raises(ValueError, match="axial_strain"):
        fiber.core_strains(u, axial_strain=np.zeros(5))
    with pytest.raises(ValueError, match="temperature_change"):
        fiber.wavelengths(u, temperature_change=np.zeros(2))
    with pytest.raises(ValueError, match="wavelengths"):
        fiber.curvature_from_wavelengths(wl[:, :3])
    with pytest.raises(ValueError, match="wavelengths"):
        fiber.curvature_from_wavelengths(np.where(np.eye(3, 4, dtype=bool), np.inf, wl))
    with pytest.raises(ValueError, match="reference"):
        fiber.curvature_from_wavelengths(wl, reference=np.ones((3, 3)))
    with pytest.raises(ValueError, match="noise_pm"):
        fiber.curvature_from_wavelengths(wl, noise_pm=-1.0)
    with pytest.raises(ValueError, match="noise_pm"):
        fiber.curvature_noise_covariance(np.ones(5))
    with pytest.raises(ValueError, match="fiber"):
        MulticoreFiber(stations=[0.1], core_angles=[0.0], center_core=True).curvature_noise_covariance()


def test_bad_calibration_input():
    wl = np.full((10, 3, 4), 1550.0)
    u = np.zeros((10, 3, 2))
    with pytest.raises(ValueError, match="wavelengths"):
        calibrate(wl[0], u)
    with pytest.raises(ValueError, match="curvature"):
        calibrate(wl, u[:5])
    with pytest.raises(ValueError, match="curvature"):
        calibrate(wl, np.full((10, 3, 2), np.nan))
    with pytest.raises(ValueError, match="reference"):
        calibrate(wl, u, reference=np.ones((3, 3)))
    bad = wl.copy()
    bad[:, 1, 0] = np.nan
    with pytest.raises(ValueError, match="wavelengths"):
        calibrate(bad, u)
    cal = calibrate(wl + np.random.default_rng(9).normal(0, 1e-3, wl.shape), u)
    with pytest.raises(ValueError, match="wavelengths"):
        cal.apply(np.ones((3, 3)))
