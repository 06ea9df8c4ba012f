"""Independent checks of the closed-form references in ``tests/analytic.py``.

Each reference is checked against something computed a different way:
quadrature for the linear beam formulas, a shooting solution of the elastica
ODE, and asymptotic expansions. A tested reference can then be used to
validate the rod solver.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp
from scipy.optimize import brentq

try:  # tests/ importable as a (namespace) package
    from tests import analytic as an
except ImportError:  # prepend import mode puts tests/ itself on sys.path
    try:
        import analytic as an
    except ImportError:  # e.g. --import-mode=importlib without rootdir on sys.path
        import sys
        from pathlib import Path

        sys.path.insert(0, str(Path(__file__).resolve().parent))
        import analytic as an


# ---------------------------------------------------------------------------
# Euler-Bernoulli
# ---------------------------------------------------------------------------

L, EI = 0.8, 0.37
S = np.linspace(0.0, L, 41)


def test_tip_force_curvature_values():
    F = 1.3
    k = an.euler_bernoulli_tip_force_curvature(S, F, L, EI)
    assert k[0] == pytest.approx(F * L / EI)
    assert k[-1] == pytest.approx(0.0, abs=1e-15)
    assert np.all(np.diff(k) < 0)


def test_tip_deflection_moment_area():
    # Moment-area theorem: w(L) = ∫_0^L kappa(s) (L - s) ds.
    F = 2.1
    w, _ = quad(lambda s: an.euler_bernoulli_tip_force_curvature(s, F, L, EI) * (L - s),
                0.0, L, epsabs=1e-14, epsrel=1e-13)
    assert an.euler_bernoulli_tip_deflection(F, L, EI) == pytest.approx(w, rel=1e-12)
    assert an.euler_bernoulli_tip_force_deflection(L, F, L, EI) == pytest.approx(w, rel=1e-12)


def test_tip_force_deflection_profile():
    F = 0.7
    w = lambda s: an.euler_bernoulli_tip_force_deflection(s, F, L, EI)  # noqa: E731
    assert w(0.0) == 0.0
    h = 1e-4
    s = np.linspace(0.1, 0.7, 7)
    slope0 = (w(h) - w(-h)) / (2 * h)
    assert slope0 == pytest.approx(-F * h**2 / (6 * EI), abs=1e-12)  # cubic term
    w2 = (w(s + h) - 2 * w(s) + w(s - h)) / h**2
    np.testing.assert_allclose(w2, an.euler_bernoulli_tip_force_curvature(s, F, L, EI),
                               rtol=1e-6)


def test_uniform_load_tip_deflection_moment_area():
    q = 3.3
    w, _ = quad(lambda s: an.euler_bernoulli_uniform_load_curvature(s, q, L, EI) * (L - s),
                0.0, L, epsabs=1e-14, epsrel=1e-13)
    assert an.euler_bernoulli_uniform_load_tip_deflection(q, L, EI) == pytest.approx(w, rel=1e-12)


def test_point_load_at_tip_equals_tip_force():
    F = -0.9
    np.testing.assert_allclose(
        an.euler_bernoulli_point_load_curvature(S[:-1], F, L, EI),
        an.euler_bernoulli_tip_force_curvature(S[:-1], F, L, EI), rtol=1e-14)


def test_point_load_piecewise():
    F, a = 1.5, 0.3
    k = an.euler_bernoulli_point_load_curvature(S, F, a, EI)
    assert np.all(k[S >= a] == 0.0)
    np.testing.assert_allclose(k[S < a], F * (a - S[S < a]) / EI, rtol=1e-14)


def test_interval_load_full_span_equals_uniform():
    q = 2.2
    np.testing.assert_allclose(
        an.euler_bernoulli_interval_load_curvature(S, q, 0.0, L, EI),
        an.euler_bernoulli_uniform_load_curvature(S, q, L, EI), rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize("a,b", [(0.1, 0.5), (0.0, 0.3), (0.45, 0.8), (0.2, 0.2)])
def test_interval_load_is_integral_of_point_loads(a, b):
    # Superposition: a uniform load q on [a, b] is a continuum of point loads
    # q dt at t in [a, b].
    q = -1.7
    for s in np.linspace(0.0, L, 17):
        ref, _ = quad(lambda t: float(an.euler_bernoulli_point_load_curvature(s, q, t, EI)),
                      a, b, points=[s] if a < s < b else None, epsabs=1e-14, epsrel=1e-12)
        got = float(an.euler_bernoulli_interval_load_curvature(s, q, a, b, EI))
        assert got == pytest.approx(ref, rel=1e-10, abs=1e-13)


def test_interval_load_continuous():
    q, a, b, e = 1.0, 0.2, 0.6, 1e-12
    f = lambda s: float(an.euler_bernoulli_interval_load_curvature(s, q, a, b, EI))  # noqa: E731
    assert f(a - e) == pytest.approx(f(a + e), abs=1e-9)
    assert f(b - e) == pytest.approx(f(b + e), abs=1e-9)
    with pytest.raises(ValueError):
        an.euler_bernoulli_interval_load_curvature(0.0, q, b, a, EI)


def test_superposition_tip_plus_uniform():
    # Two loads = sum of the two curvatures; the interval load on [0, L] plus a
    # point load at L is what a solver sees for "self-weight + tip force".
    F, q = 0.4, 1.1
    total = (an.euler_bernoulli_point_load_curvature(S, F, L, EI)
             + an.euler_bernoulli_interval_load_curvature(S, q, 0.0, L, EI))
    ref = F * (L - S) / EI + q * (L - S) ** 2 / (2 * EI)
    np.testing.assert_allclose(total, ref, rtol=1e-13, atol=1e-15)


# ---------------------------------------------------------------------------
# Elastica
# ---------------------------------------------------------------------------


def _elastica_rhs(s, y, alpha):
    theta, dtheta, x, z = y
    return [dtheta, -alpha * np.cos(theta), np.sin(theta), np.cos(theta)]


def _shoot(c, alpha, t_eval=None):
    return solve_ivp(_elastica_rhs, (0.0, 1.0), [0.0, c, 0.0, 0.0], args=(alpha,),
                     method="DOP853", rtol=1e-12, atol=1e-13, t_eval=t_eval)


def _elastica_ode(alpha, t_eval=None):
    """Shooting solution of EI theta'' = -F cos(theta), theta(0)=0, theta'(1)=0.

    The unknown is c = theta'(0), which is also the base moment alpha * z_tip.
    It lies in (0, alpha), since theta'(1) = c - alpha ∫ cos(theta) ds. The
    lower end of the bracket is kept well above zero so that only the
    fundamental (monotone) branch is enclosed.
    """
    res = lambda c: _shoot(c, alpha).y[1, -1]  # noqa: E731
    c = brentq(res, 0.1 * alpha, alpha, xtol=1e-14, rtol=1e-15)
    return c, _shoot(c, alpha, t_eval=t_eval)


@pytest.mark.parametrize("alpha", [1.0, 2.0, 5.0, 10.0])
def test_elastica_matches_ode(alpha):
    sol = an.elastica_tip_force(alpha)
    c, ode = _elastica_ode(alpha)
    theta, dtheta, x, z = ode.y[:, -1]
    assert abs(dtheta) < 1e-10
    assert np.all(ode.y[1] >= -1e-10)  # fundamental branch: theta monotone
    assert sol.tip_rotation == pytest.approx(theta, abs=1e-9)
    assert sol.x_tip == pytest.approx(x, abs=1e-9)
    assert sol.z_tip == pytest.approx(z, abs=1e-9)
    assert sol.base_moment == pytest.approx(c, abs=1e-9)
    # Internal consistency of the closed form.
    assert sol.k == pytest.approx(np.sin(np.pi / 4 + sol.tip_rotation / 2), rel=1e-14)
    assert np.sin(sol.phi1) == pytest.approx(1 / (sol.k * np.sqrt(2)), rel=1e-14)
    assert sol.base_moment == pytest.approx(alpha * sol.z_tip, rel=1e-14)


@pytest.mark.parametrize("alpha", [1.0, 5.0, 10.0])
def test_elastica_profile_matches_ode(alpha):
    s = np.linspace(0.0, 1.0, 21)
    sol = an.elastica_tip_force(alpha)
    _, ode = _elastica_ode(alpha, t_eval=s)
    x, z = sol.position(s)
    np.testing.assert_allclose(sol.angle(s), ode.y[0], atol=1e-9)
    np.testing.assert_allclose(sol.curvature(s), ode.y[1], atol=1e-9)
    np.testing.assert_allclose(x, ode.y[2], atol=1e-9)
    np.testing.assert_allclose(z, ode.y[3], atol=1e-9)
    # Curvature = alpha (z_tip - z(s)), base and tip values.
    np.testing.assert_allclose(sol.curvature(s), alpha * (sol.z_tip - z), atol=1e-12)
    assert sol.curvature(0.0) == pytest.approx(sol.base_moment, rel=1e-12)
    assert sol.curvature(1.0) == pytest.approx(0.0, abs=1e-12)
    assert sol.angle(1.0) == pytest.approx(sol.tip_rotation, abs=1e-12)
    assert x[-1] == pytest.approx(sol.x_tip, abs=1e-12)
    assert z[-1] == pytest.approx(sol.z_tip, abs=1e-12)
    assert x[0] == pytest.approx(0.0, abs=1e-14) and z[0] == pytest.approx(0.0, abs=1e-14)


# Values computed with the closed form and independently with the shooting ODE
# solution (DOP853, rtol 1e-13); the two agreed to better than 2e-14. For alpha = 1,
# x_tip = 0.30172 matches the Bisshopp & Drucker (1945) table.
#   alpha: (tip rotation [rad], x_tip / L, z_tip / L)
ELASTICA_TABLE = {
    1.0: (0.461351949711879, 0.301720773799813, 0.943566763716623),
    2.0: (0.781749831556543, 0.493457480396712, 0.839358279174833),
    5.0: (1.215368117611680, 0.713791523611913, 0.612371639275570),
    10.0: (1.430285538803856, 0.810609024880296, 0.445004402246249),
}


@pytest.mark.parametrize("alpha", sorted(ELASTICA_TABLE))
def test_elastica_table(alpha):
    th0, x, z = ELASTICA_TABLE[alpha]
    sol = an.elastica_tip_force(alpha)
    assert sol.tip_rotation == pytest.approx(th0, abs=1e-12)
    assert sol.x_tip == pytest.approx(x, abs=1e-12)
    assert sol.z_tip == pytest.approx(z, abs=1e-12)


@pytest.mark.parametrize("alpha", [1e-3, 1e-2])
def test_elastica_small_load_limit(alpha):
    sol = an.elastica_tip_force(alpha)
    # Linear theory: deflection alpha/3, rotation alpha/2; the relative
    # corrections are O(alpha^2).
    assert sol.x_tip == pytest.approx(an.euler_bernoulli_tip_deflection(alpha, 1.0, 1.0),
                                      rel=0.2 * alpha**2 + 1e-11)
    assert sol.tip_rotation == pytest.approx(alpha / 2, rel=0.2 * alpha**2 + 1e-12)
    # Second order axial shortening: 1 - z_tip = (1/2) ∫ theta^2 ds with the
    # linear theta = alpha (s - s^2/2), giving alpha^2 / 15.
    assert 1.0 - sol.z_tip == pytest.approx(alpha**2 / 15, rel=1e-2)
    s = np.linspace(0.0, 1.0, 11)
    np.testing.assert_allclose(sol.curvature(s),
                               an.euler_bernoulli_tip_force_curvature(s, alpha, 1.0, 1.0),
                               atol=alpha**3)


def test_elastica_monotone_and_bounded():
    alphas = [0.5, 1, 2, 5, 10, 50, 200]
    sols = [an.elastica_tip_force(a) for a in alphas]
    th = [r.tip_rotation for r in sols]
    x = [r.x_tip for r in sols]
    assert np.all(np.diff(th) > 0) and th[-1] < np.pi / 2
    assert np.all(np.diff(x) > 0) and x[-1] < 1.0
    for r in sols:  # inextensible: the tip stays within the unit circle
        assert r.x_tip**2 + r.z_tip**2 < 1.0


def test_elastica_edge_cases():
    r = an.elastica_tip_force(0.0)
    assert (r.tip_rotation, r.x_tip, r.z_tip, r.base_moment) == (0.0, 0.0, 1.0, 0.0)
    with pytest.raises(ValueError):
        an.elastica_tip_force(-1.0)
    with pytest.raises(ValueError):
        an.elastica_tip_force(np.nan)
    with pytest.raises(ValueError):
        an.elastica_tip_force(1.0).curvature(1.5)


# ---------------------------------------------------------------------------
# Circular arc
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("kappa", [2.5, -1.3, 40.0])
def test_constant_curvature_arc_geometry(kappa):
    s = np.linspace(0.0, 0.5, 51)
    x, z = an.constant_curvature_arc(kappa, s)
    np.testing.assert_allclose(x, (1 - np.cos(kappa * s)) / kappa, atol=1e-13)
    np.testing.assert_allclose(z, np.sin(kappa * s) / kappa, atol=1e-13)
    # On the circle of radius 1/|kappa| centred at (1/kappa, 0).
    np.testing.assert_allclose(np.hypot(x - 1 / kappa, z), 1 / abs(kappa), rtol=1e-12)
    # Unit-speed tangent (sin(kappa s), cos(kappa s)): starts along +z and
    # bends towards sign(kappa) * x.
    h = 1e-6
    xp, zp = an.constant_curvature_arc(kappa, s + h)
    xm, zm = an.constant_curvature_arc(kappa, s - h)
    tx, tz = (xp - xm) / (2 * h), (zp - zm) / (2 * h)
    np.testing.assert_allclose(tx, np.sin(kappa * s), atol=1e-6)
    np.testing.assert_allclose(tz, np.cos(kappa * s), atol=1e-6)


def test_constant_curvature_arc_straight_and_small():
    s = np.linspace(0.0, 1.0, 5)
    x, z = an.constant_curvature_arc(0.0, s)
    np.testing.assert_array_equal(x, 0.0)
    np.testing.assert_array_equal(z, s)
    kappa = 1e-9  # series: x = kappa s^2 / 2, z = s - kappa^2 s^3 / 6
    x, z = an.constant_curvature_arc(kappa, s)
    np.testing.assert_allclose(x, kappa * s**2 / 2, rtol=1e-12, atol=0)
    np.testing.assert_allclose(z, s, rtol=1e-15)
