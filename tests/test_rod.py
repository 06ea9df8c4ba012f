"""Tests of the static Kirchhoff rod solver (``fbgfilter.rod``).

Every numerical claim is checked against something computed another way:

* closed forms from ``tests/analytic.py`` (circular arc under an end moment,
  Euler–Bernoulli cantilever, Bisshopp–Drucker elastica) and two textbook
  closed forms written out below (the beam-column with axial load and the
  invariants of a rod under a pure end moment);
* an independent planar elastica for an inclined tip force, solved here with
  ``scipy.integrate.solve_ivp`` shooting and checked against ``analytic.py``;
* equilibrium recomputed from the solver's own positions (sums of distal loads
  and quadrature of the moment arms), kinematics recomputed by finite
  differences of positions and rotations;
* symmetry (rotation about the rod axis), superposition in the small-load limit,
  RK4 convergence order, and central finite differences for the Jacobian.

Conventions are those of ``docs/conventions.md``.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

import fbgfilter as fg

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


ROD = fg.Rod(length=0.2, diameter=1e-3, youngs_modulus=60e9)  # demo Nitinol rod
L = ROD.length
EI = ROD.EI
GJ = ROD.GJ
STATIONS = np.linspace(0.005, 0.195, 20)
#: load that bends the rod by FL²/EI = alpha at the tip
ALPHA_FORCE = EI / L ** 2


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------


def _rz(phi: float) -> np.ndarray:
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _transform(loads, q: np.ndarray):
    """Loads with every force/moment vector replaced by q @ vector."""
    out = []
    for ld in loads:
        if isinstance(ld, fg.PointLoad):
            out.append(fg.PointLoad(ld.s, q @ np.asarray(ld.force)))
        elif isinstance(ld, fg.PointMoment):
            out.append(fg.PointMoment(ld.s, q @ np.asarray(ld.moment)))
        else:
            out.append(fg.DistributedLoad(ld.start, ld.end,
                                          q @ np.asarray(ld.force_per_length)))
    return out


def _scaled(loads, c: float):
    return _transform(loads, c * np.eye(3))


def _tip_angle(rotation: np.ndarray) -> float:
    """Angle of d3 from +z towards +x (rad) for a planar x–z deformation."""
    return float(np.arctan2(rotation[0, 2], rotation[2, 2]))


def _index(stations: np.ndarray, s: float) -> int:
    idx = np.flatnonzero(np.abs(stations - s) < 1e-12)
    assert idx.size == 1, f"{s} is not a station"
    return int(idx[0])


@functools.lru_cache(maxsize=None)
def _inclined_elastica(fx: float, fz: float, length: float, ei: float):
    """Planar elastica with a dead tip force (fx, 0, fz), by scipy shooting.

    θ(s) is the angle of the tangent from +z towards +x; the moment about +y of the
    tip force on the part beyond s is EI θ' = (z_L − z) fx − (x_L − x) fz, so
    EI θ'' = −fx cos θ + fz sin θ with θ(0) = 0, θ'(L) = 0. The stable branch is the
    first root in the base curvature θ'(0) > 0 (θ' ≥ 0 along the rod: the rod bends
    towards the force without turning back).

    Returns (tip angle rad, x_L m, z_L m, base moment about +y N·m).
    """
    def rhs(_s, y):
        th, k = y[0], y[1]
        return [k, (-fx * np.cos(th) + fz * np.sin(th)) / ei, np.sin(th), np.cos(th)]

    def shoot(k0, dense=False):
        return solve_ivp(rhs, (0.0, length), [0.0, k0, 0.0, 0.0], method="DOP853",
                         rtol=1e-12, atol=1e-14, dense_output=dense)

    kmax = 1.5 * np.hypot(fx, fz) * length / ei
    grid = np.linspace(0.0, kmax, 61)
    res = np.array([shoot(k).y[1, -1] for k in grid])
    i = int(np.flatnonzero(np.sign(res[:-1]) != np.sign(res[1:]))[0])
    k0 = brentq(lambda k: shoot(k).y[1, -1], grid[i], grid[i + 1], xtol=1e-15 * kmax,
                rtol=1e-15)
    sol = shoot(k0, dense=True)
    kappa = sol.sol(np.linspace(0.0, length, 401))[1]
    assert kappa.min() > -1e-6 * kmax, "reference is not on the monotone (stable) branch"
    th, _, x, z = sol.y[:, -1]
    return float(th), float(x), float(z), float(ei * k0)


def _beam_column_tip_deflection(h: float, p: float, length: float, ei: float) -> float:
    """Linear tip deflection of a cantilever with a lateral tip force h and an axial
    tip force p (p > 0 compression, p < 0 tension), in m along h.

    EI w'' = h (L − x) + p (δ − w), w(0) = w'(0) = 0 gives
    δ = h (tan kL − kL) / (p k) in compression and h (kL − tanh kL) / (|p| k) in
    tension, k = sqrt(|p| / EI) (Timoshenko & Gere, Theory of Elastic Stability, ch. 1).
    """
    k = np.sqrt(abs(p) / ei)
    if p > 0:
        return h * (np.tan(k * length) - k * length) / (p * k)
    return h * (k * length - np.tanh(k * length)) / (-p * k)


# ---------------------------------------------------------------------------
# pure end moments: exact constant curvature on circular arcs
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("psi", [0.0, 0.5 * np.pi, 2.3], ids=["about_x", "about_y", "oblique"])
@pytest.mark.parametrize("angle, steps, pos_tol", [
    (0.3, 32, 1e-9),
    (0.5 * np.pi, 32, 1e-7),
    (np.pi, 32, 1e-6),
    (1.5 * np.pi, 128, 1e-7),
], ids=["0.3rad", "90deg", "180deg", "270deg"])
def test_end_moment_gives_constant_curvature_on_circular_arc(psi, angle, steps, pos_tol):
    # A tip moment M a with a ⟂ e3 bends the rod about the fixed axis a: R(s) is the
    # rotation about a by κ s, so Rᵀ m = M a and u = (M/EI) a exactly.
    kappa = angle / L
    axis = np.array([np.cos(psi), np.sin(psi), 0.0])
    st = np.linspace(0.0, L, 21)
    sol = fg.solve_static(ROD, [fg.PointMoment(L, kappa * EI * axis)], st,
                          options=fg.SolverOptions(steps=steps))
    np.testing.assert_allclose(sol.curvature, np.tile(kappa * axis, (st.size, 1)),
                               rtol=0, atol=1e-9 * kappa)
    # the tangent tilts towards a × e3 (u2 > 0 bends towards +x, u1 > 0 towards −y)
    bend = np.cross(axis, [0.0, 0.0, 1.0])
    x, z = an.constant_curvature_arc(kappa, st)
    expected = x[:, None] * bend + z[:, None] * np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(sol.positions, expected, rtol=0, atol=pos_tol * L)
    # d3 is the tangent of the arc
    d3 = np.sin(kappa * st)[:, None] * bend + np.cos(kappa * st)[:, None] * [0, 0, 1]
    np.testing.assert_allclose(sol.rotations[:, :, 2], d3, rtol=0, atol=10 * pos_tol)
    # internal moment is the dead tip moment everywhere, no internal force
    np.testing.assert_allclose(sol.internal_moment, np.tile(kappa * EI * axis, (st.size, 1)),
                               rtol=1e-12, atol=0)
    np.testing.assert_array_equal(sol.internal_force, 0.0)
    np.testing.assert_allclose(sol.base_moment, kappa * EI * axis, rtol=1e-12)


@pytest.mark.parametrize("rod", [ROD, fg.Rod(0.2, 1e-3, 60e9, torsional_stiffness=1e-3)],
                         ids=["solid", "GJ_override"])
def test_twist_moment_gives_u3_equal_m_over_gj(rod):
    mz = 2e-3
    st = np.linspace(0.0, L, 11)
    sol = fg.solve_static(rod, [fg.PointMoment(L, (0.0, 0.0, mz))], st)
    np.testing.assert_allclose(sol.curvature[:, 2], mz / rod.GJ, rtol=1e-12)
    np.testing.assert_allclose(sol.curvature[:, :2], 0.0, atol=1e-12)
    np.testing.assert_allclose(sol.positions, np.outer(st, [0, 0, 1]), atol=1e-15)
    # the directors turn by u3 s about e3
    np.testing.assert_allclose(sol.rotations[:, 0, 0], np.cos(mz / rod.GJ * st), atol=1e-9)


def test_twist_moment_mid_rod_acts_only_proximally():
    mz, sm = 1e-3, 0.1
    st = np.array([0.02, 0.05, 0.1, 0.15, 0.19])
    sol = fg.solve_static(ROD, [fg.PointMoment(sm, (0.0, 0.0, mz))], st)
    # stations report the proximal limit s⁻, so s = sm still carries the moment
    expected = np.where(st <= sm, mz / GJ, 0.0)
    np.testing.assert_allclose(sol.curvature[:, 2], expected, rtol=1e-12, atol=1e-15)


def test_general_end_moment_conserves_rod_invariants():
    # Tip moment with bending and twist on a rod with EI != GJ: the shape is a helix
    # whose body curvature precesses, but u3 = m·d3 / GJ and |(u1, u2)| are constant
    # (K u' = Ku × u has no e3 component and |m| is constant). Exact for the
    # continuous problem; RK4 keeps them to its truncation error.
    rod = fg.Rod(0.2, 1e-3, 60e9, bending_stiffness=1e-3, torsional_stiffness=4e-4)
    m = np.array([3e-3, 4e-3, 4e-3])  # |u⊥| = 5 1/m, u3 = 10 1/m: precesses by 1.2 rad
    st = np.linspace(0.0, L, 41)
    sol = fg.solve_static(rod, [fg.PointMoment(L, m)], st, options=fg.SolverOptions(steps=64))
    np.testing.assert_allclose(sol.curvature[:, 2], m[2] / rod.GJ, rtol=1e-7)
    np.testing.assert_allclose(np.hypot(sol.curvature[:, 0], sol.curvature[:, 1]),
                               np.hypot(m[0], m[1]) / rod.EI, rtol=1e-7)
    # the body curvature does precess: the test is not trivially planar
    assert np.ptp(sol.curvature[:, 0]) > 0.1 * np.hypot(m[0], m[1]) / rod.EI


# ---------------------------------------------------------------------------
# small loads: Euler–Bernoulli
# ---------------------------------------------------------------------------

SMALL = 1e-4  # FL²/EI of the "small" loads: nonlinear corrections are O(SMALL²)


@pytest.mark.parametrize("psi", [0.0, 0.5 * np.pi, 4.0], ids=["+x", "+y", "oblique"])
def test_small_tip_force_matches_euler_bernoulli(psi):
    f = SMALL * ALPHA_FORCE
    direction = np.array([np.cos(psi), np.sin(psi), 0.0])
    st = np.append(STATIONS, L)
    sol = fg.solve_static(ROD, [fg.PointLoad(L, f * direction)], st)
    kappa = an.euler_bernoulli_tip_force_curvature(st, f, L, EI)
    # force +x gives u2 > 0; force +y gives u1 < 0 (docs/conventions.md §6)
    np.testing.assert_allclose(sol.curvature[:, 0], -direction[1] * kappa,
                               rtol=0, atol=1e-6 * kappa.max())
    np.testing.assert_allclose(sol.curvature[:, 1], direction[0] * kappa,
                               rtol=0, atol=1e-6 * kappa.max())
    np.testing.assert_allclose(sol.curvature[:, 2], 0.0, atol=1e-9 * kappa.max())
    w = an.euler_bernoulli_tip_force_deflection(st, f, L, EI)
    np.testing.assert_allclose(sol.positions[:, :2], np.outer(w, direction[:2]),
                               rtol=0, atol=1e-6 * w.max())
    assert sol.positions[-1, :2] @ direction[:2] == pytest.approx(
        an.euler_bernoulli_tip_deflection(f, L, EI), rel=1e-6)


def test_small_uniform_load_matches_euler_bernoulli():
    q = SMALL * ALPHA_FORCE / L
    st = np.append(STATIONS, L)
    sol = fg.solve_static(ROD, [fg.DistributedLoad(0.0, L, (q, 0.0, 0.0))], st)
    kappa = an.euler_bernoulli_uniform_load_curvature(st, q, L, EI)
    np.testing.assert_allclose(sol.curvature[:, 1], kappa, rtol=0, atol=1e-6 * kappa.max())
    np.testing.assert_allclose(sol.curvature[:, [0, 2]], 0.0, atol=1e-9 * kappa.max())
    assert sol.positions[-1, 0] == pytest.approx(
        an.euler_bernoulli_uniform_load_tip_deflection(q, L, EI), rel=1e-6)


@pytest.mark.parametrize("a", [0.0625, 0.1, 0.137])
def test_small_point_load_mid_rod_matches_euler_bernoulli(a):
    f = SMALL * ALPHA_FORCE
    sol = fg.solve_static(ROD, [fg.PointLoad(a, (0.0, f, 0.0))], STATIONS)
    kappa = an.euler_bernoulli_point_load_curvature(STATIONS, f, a, EI)
    np.testing.assert_allclose(sol.curvature[:, 0], -kappa, rtol=0, atol=1e-6 * kappa.max())
    np.testing.assert_allclose(sol.curvature[:, 1:], 0.0, atol=1e-9 * kappa.max())
    # the rod beyond the load is unloaded: straight up to the shooting residual, which is
    # relative to the moment scale max(|m(0)|, 1e-3 EI/L) (SolverOptions.tol)
    scale = max(kappa.max(), 1e-3 / L)
    np.testing.assert_allclose(sol.curvature[STATIONS > a], 0.0, atol=10 * fg.SolverOptions().tol * scale)


@pytest.mark.parametrize("a, b", [(0.0, 0.07), (0.043, 0.151), (0.12, 0.2)])
def test_small_interval_load_matches_euler_bernoulli(a, b):
    q = SMALL * ALPHA_FORCE / L
    sol = fg.solve_static(ROD, [fg.DistributedLoad(a, b, (q, 0.0, 0.0))], STATIONS)
    kappa = an.euler_bernoulli_interval_load_curvature(STATIONS, q, a, b, EI)
    np.testing.assert_allclose(sol.curvature[:, 1], kappa, rtol=0, atol=1e-6 * kappa.max())
    np.testing.assert_allclose(sol.curvature[:, [0, 2]], 0.0, atol=1e-9 * kappa.max())


@pytest.mark.parametrize("ratio", [0.3, 0.7, -0.5, -3.0, -30.0])
def test_axial_tip_force_matches_beam_column(ratio):
    # lateral tip force h plus an axial force p = ratio · P_cr (compression > 0):
    # the axial force amplifies (compression) or stiffens (tension) the deflection
    p_cr = np.pi ** 2 * EI / (4 * L ** 2)
    p = ratio * p_cr
    h = 1e-6
    sol = fg.solve_static(ROD, [fg.PointLoad(L, (h, 0.0, -p))], [L])
    assert sol.positions[0, 0] == pytest.approx(
        _beam_column_tip_deflection(h, p, L, EI), rel=1e-6)


# ---------------------------------------------------------------------------
# large deflection
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("alpha", [1.0, 2.0, 5.0, 10.0])
def test_tip_force_matches_elastica(alpha):
    ref = an.elastica_tip_force(alpha)
    st = np.append(STATIONS, L)
    sol = fg.solve_static(ROD, [fg.PointLoad(L, (alpha * ALPHA_FORCE, 0.0, 0.0))], st)
    # tip position within 1e-6 L with the default options
    np.testing.assert_allclose(sol.positions[-1], [ref.x_tip * L, 0.0, ref.z_tip * L],
                               rtol=0, atol=1e-6 * L)
    assert _tip_angle(sol.rotations[-1]) == pytest.approx(ref.tip_rotation, abs=1e-6)
    np.testing.assert_allclose(sol.base_moment, [0.0, ref.base_moment * EI / L, 0.0],
                               rtol=0, atol=1e-6 * ref.base_moment * EI / L)
    kappa = ref.curvature(st / L) / L
    np.testing.assert_allclose(sol.curvature[:, 1], kappa, rtol=0, atol=1e-6 * kappa.max())
    np.testing.assert_allclose(sol.curvature[:, [0, 2]], 0.0, atol=1e-12)
    x, z = ref.position(st / L)
    np.testing.assert_allclose(sol.positions[:, 0], x * L, rtol=0, atol=1e-6 * L)
    np.testing.assert_allclose(sol.positions[:, 2], z * L, rtol=0, atol=1e-6 * L)
    np.testing.assert_allclose(sol.positions[:, 1], 0.0, atol=1e-15)


@pytest.mark.parametrize("alpha", [20.0, 30.0])
def test_tip_force_beyond_the_nominal_range_stays_on_the_stable_branch(alpha):
    # 1.5–2.2 N at the tip: the cold solve must not land on a higher-mode equilibrium
    ref = an.elastica_tip_force(alpha)
    sol = fg.solve_static(ROD, [fg.PointLoad(L, (alpha * ALPHA_FORCE, 0.0, 0.0))], [L],
                          options=fg.SolverOptions(steps=64))
    np.testing.assert_allclose(sol.positions[0], [ref.x_tip * L, 0.0, ref.z_tip * L],
                               rtol=0, atol=1e-6 * L)
    assert _tip_angle(sol.rotations[0]) == pytest.approx(ref.tip_rotation, abs=1e-6)


@pytest.mark.xfail(strict=True, reason="rod_bugs.md #1: for a very large tip force Newton "
                   "shooting from the straight-rod guess converges to an unstable "
                   "higher-mode equilibrium; no error is raised")
@pytest.mark.parametrize("alpha", [50.0])
def test_tip_force_matches_elastica_very_large(alpha):
    ref = an.elastica_tip_force(alpha)
    sol = fg.solve_static(ROD, [fg.PointLoad(L, (alpha * ALPHA_FORCE, 0.0, 0.0))], [L])
    np.testing.assert_allclose(sol.positions[0], [ref.x_tip * L, 0.0, ref.z_tip * L],
                               rtol=0, atol=1e-6 * L)


def test_inclined_elastica_reference_reduces_to_bisshopp_drucker():
    # validates the scipy reference used below on the perpendicular case
    ref = an.elastica_tip_force(10.0)
    th, x, z, m0 = _inclined_elastica(10.0 * ALPHA_FORCE, 0.0, L, EI)
    assert th == pytest.approx(ref.tip_rotation, abs=1e-9)
    assert x == pytest.approx(ref.x_tip * L, abs=1e-10 * L)
    assert z == pytest.approx(ref.z_tip * L, abs=1e-10 * L)
    assert m0 == pytest.approx(ref.base_moment * EI / L, rel=1e-9)


@pytest.mark.parametrize("beta_deg", [10.0, 20.0])
def test_tip_force_inclined_backwards_rotates_tip_beyond_90_degrees(beta_deg):
    # dead tip force FL²/EI = 10 inclined by beta beyond the perpendicular (towards −z):
    # the tip turns past 90° (≈ 91° and ≈ 100°)
    beta = np.radians(beta_deg)
    force = 10.0 * ALPHA_FORCE * np.array([np.cos(beta), 0.0, -np.sin(beta)])
    th, x, z, m0 = _inclined_elastica(force[0], force[2], L, EI)
    assert th > 0.5 * np.pi
    sol = fg.solve_static(ROD, [fg.PointLoad(L, force)], [L])
    assert _tip_angle(sol.rotations[0]) == pytest.approx(th, abs=1e-6)
    np.testing.assert_allclose(sol.positions[0], [x, 0.0, z], rtol=0, atol=1e-6 * L)
    np.testing.assert_allclose(sol.base_moment, [0.0, m0, 0.0], rtol=0, atol=1e-6 * abs(m0))


@pytest.mark.xfail(strict=True, reason="rod_bugs.md #1: a tip force with a supercritical "
                   "compressive component converges to the unstable branch bent away from "
                   "the force (tip at -100 deg instead of +118 deg); no error is raised")
def test_tip_force_inclined_far_backwards_finds_stable_branch():
    beta = np.radians(40.0)
    force = 10.0 * ALPHA_FORCE * np.array([np.cos(beta), 0.0, -np.sin(beta)])
    th, x, z, _ = _inclined_elastica(force[0], force[2], L, EI)
    sol = fg.solve_static(ROD, [fg.PointLoad(L, force)], [L])
    assert _tip_angle(sol.rotations[0]) == pytest.approx(th, abs=1e-6)


@pytest.mark.xfail(strict=True, reason="rod_bugs.md #1: a supercritical compressive tip load "
                   "with a small lateral force returns the unstable near-straight equilibrium "
                   "deflected against the lateral force, instead of raising ConvergenceError")
def test_supercritical_compression_is_not_silently_unstable():
    p_cr = np.pi ** 2 * EI / (4 * L ** 2)
    h = 1e-3
    try:
        sol = fg.solve_static(ROD, [fg.PointLoad(L, (h, 0.0, -3.0 * p_cr))], [L])
    except fg.ConvergenceError:
        return
    # the stable (buckled) equilibrium deflects along the lateral force, far from straight
    assert sol.positions[0, 0] > 0.1 * L


@pytest.mark.parametrize("loads", [
    [fg.PointLoad(0.12, (0.5, 0.2, 0.0)), fg.DistributedLoad(0.02, 0.09, (-1.0, 2.0, 0.0))],
    [fg.PointLoad(0.15, (0.8, -0.4, 0.3)), fg.PointMoment(L, (0.006, -0.003, 0.003))],
    [fg.PointLoad(L, (10 * ALPHA_FORCE, 0.0, 0.0))],
], ids=["point+dist", "3d_point+moment", "elastica_alpha10"])
def test_directors_stay_orthonormal_at_large_deflection(loads):
    # RK4 does not preserve orthonormality exactly; the drift is a truncation error
    # (same order as the curvature error) and vanishes like h⁴
    st = np.linspace(0.0, L, 41)

    def drift(steps):
        rot = fg.solve_static(ROD, loads, st, options=fg.SolverOptions(steps=steps)).rotations
        gram = np.einsum("mji,mjk->mik", rot, rot)
        return np.abs(gram - np.eye(3)).max(), rot

    d32, rot = drift(32)
    assert d32 < 2e-6
    assert drift(128)[0] < d32 / 100
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=2e-6)


# ---------------------------------------------------------------------------
# equilibrium and kinematics recomputed from the solution
# ---------------------------------------------------------------------------

MIXED = [
    fg.PointLoad(0.12, (0.5, 0.2, 0.1)),
    fg.PointMoment(0.17, (0.01, -0.005, 0.003)),
    fg.DistributedLoad(0.03, 0.09, (-3.0, 2.0, 1.0)),
    fg.DistributedLoad(0.1, 0.2, (0.8, 1.2, -0.4)),
    fg.PointLoad(L, (0.2, -0.1, 0.05)),
    fg.PointMoment(L, (0.0, 0.004, -0.002)),
]


def test_internal_force_and_moment_equal_distal_loads():
    # n(s⁻) = Σ forces at or beyond s; m(s⁻) = Σ (p_i − p(s)) × F_i + M_i + ∫ (p − p(s)) × q,
    # with ∫ p dt from the dense positions by the end-corrected trapezoid rule
    # (h/2 (p_k + p_k+1) + h²/12 (p'_k − p'_k+1), p' = d3), which is O(h⁴).
    st = np.linspace(0.0, L, 401)  # every load boundary is a station
    sol = fg.solve_static(ROD, MIXED, st)
    p, tangent = sol.positions, sol.rotations[:, :, 2]
    h = np.diff(st)[:, None]
    seg = 0.5 * h * (p[:-1] + p[1:]) + h ** 2 / 12.0 * (tangent[:-1] - tangent[1:])
    ip = np.vstack([np.zeros(3), np.cumsum(seg, axis=0)])
    n_ref = np.zeros_like(p)
    m_ref = np.zeros_like(p)
    for i, s in enumerate(st):
        for ld in MIXED:
            if isinstance(ld, fg.PointLoad) and ld.s >= s:
                n_ref[i] += ld.force
                m_ref[i] += np.cross(p[_index(st, ld.s)] - p[i], ld.force)
            elif isinstance(ld, fg.PointMoment) and ld.s >= s:
                m_ref[i] += ld.moment
            elif isinstance(ld, fg.DistributedLoad) and ld.end > s:
                a = max(ld.start, s)
                q = np.asarray(ld.force_per_length)
                n_ref[i] += q * (ld.end - a)
                arm = ip[_index(st, ld.end)] - ip[_index(st, a)] - (ld.end - a) * p[i]
                m_ref[i] += np.cross(arm, q)
    np.testing.assert_allclose(sol.internal_force, n_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sol.internal_moment, m_ref, rtol=0,
                               atol=1e-9 * np.abs(m_ref).max())
    np.testing.assert_allclose(sol.base_moment, m_ref[0], rtol=0,
                               atol=1e-9 * np.abs(m_ref).max())
    # constitutive law Rᵀ m = K u
    k = np.array([EI, EI, GJ])
    np.testing.assert_allclose(np.einsum("mji,mj->mi", sol.rotations, sol.internal_moment),
                               k * sol.curvature, rtol=1e-12, atol=1e-15)


def test_kinematics_p_prime_is_d3_and_r_prime_is_r_u_hat():
    # loads only at the tip and uniform over [0, L]: the solution is smooth inside,
    # so 5-point central differences (error O(h⁴)) recover p' and R'
    loads = [fg.PointLoad(L, (0.3, -0.2, 0.05)), fg.PointMoment(L, (0.003, 0.002, 0.001)),
             fg.DistributedLoad(0.0, L, (1.0, 0.5, 0.0))]
    st = np.linspace(0.0, L, 401)
    sol = fg.solve_static(ROD, loads, st)
    h = st[1] - st[0]

    def deriv(a):
        return (-a[4:] + 8 * a[3:-1] - 8 * a[1:-3] + a[:-4]) / (12 * h)

    np.testing.assert_allclose(deriv(sol.positions), sol.rotations[2:-2, :, 2], atol=1e-9)
    u_hat = np.einsum("mji,mjk->mik", sol.rotations[2:-2], deriv(sol.rotations))
    u = np.stack([u_hat[:, 2, 1], u_hat[:, 0, 2], u_hat[:, 1, 0]], axis=1)
    scale = np.abs(sol.curvature).max()
    np.testing.assert_allclose(u, sol.curvature[2:-2], rtol=0, atol=1e-8 * scale)
    np.testing.assert_allclose(u_hat + np.transpose(u_hat, (0, 2, 1)), 0.0, atol=1e-8 * scale)


def test_solution_shapes_and_boundary_values():
    st = np.array([0.0, 0.05, L])
    sol = fg.solve_static(ROD, MIXED, st, jacobian=True)
    assert sol.positions.shape == (3, 3) and sol.rotations.shape == (3, 3, 3)
    assert sol.curvature.shape == sol.internal_force.shape == sol.internal_moment.shape == (3, 3)
    assert sol.curvature_jacobian.shape == (3, 3, 4 + 4 + 5 + 5 + 4 + 4)
    assert sol.parameter_names[:5] == ("0.s", "0.fx", "0.fy", "0.fz", "1.s")
    assert sol.parameter_names[8:10] == ("2.start", "2.end")
    np.testing.assert_array_equal(sol.stations, st)
    # clamp: p(0) = 0, R(0) = I; the tip (s = L⁻) carries exactly the tip loads
    np.testing.assert_array_equal(sol.positions[0], 0.0)
    np.testing.assert_array_equal(sol.rotations[0], np.eye(3))
    np.testing.assert_allclose(sol.internal_force[-1], MIXED[4].force, atol=1e-15)
    np.testing.assert_allclose(sol.internal_moment[-1], MIXED[5].moment, rtol=0,
                               atol=1e-9 * np.abs(MIXED[5].moment).max())
    assert sol.iterations >= 1


def test_unsorted_and_repeated_stations_give_the_same_values():
    st = np.array([0.15, 0.02, 0.1, 0.02, 0.19])
    a = fg.solve_static(ROD, MIXED, st, jacobian=True)
    order = np.argsort(st, kind="stable")
    b = fg.solve_static(ROD, MIXED, st[order], jacobian=True)
    np.testing.assert_allclose(a.curvature[order], b.curvature, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(a.curvature_jacobian[order], b.curvature_jacobian,
                               rtol=1e-10, atol=1e-10)


# ---------------------------------------------------------------------------
# symmetry and superposition
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("phi", [0.3, 2.0, -1.1])
def test_rotating_loads_about_the_rod_axis_rotates_the_solution(phi):
    # With R(0) = I and an isotropic section, loads Q·f (Q = Rz(φ)) give p → Q p,
    # R → Q R Qᵀ and u = Rᵀ m / K → Q u: (u1, u2) turn by φ, u3 is unchanged.
    q = _rz(phi)
    g = np.array([0.3, -9.81, 0.0])
    rod_a = fg.Rod(0.2, 1e-3, 60e9, density=6450.0 * 20, gravity=g)
    rod_b = fg.Rod(0.2, 1e-3, 60e9, density=6450.0 * 20, gravity=q @ g)
    a = fg.solve_static(rod_a, MIXED, STATIONS, jacobian=True)
    b = fg.solve_static(rod_b, _transform(MIXED, q), STATIONS)
    scale = np.abs(a.curvature).max()
    np.testing.assert_allclose(b.positions, a.positions @ q.T, rtol=0, atol=1e-12 * L)
    np.testing.assert_allclose(b.rotations, q @ a.rotations @ q.T, rtol=0, atol=1e-11)
    np.testing.assert_allclose(b.curvature, a.curvature @ q.T, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(b.internal_moment, a.internal_moment @ q.T, rtol=0,
                               atol=1e-12 * np.abs(a.internal_moment).max())
    assert np.abs(a.curvature[:, 2]).max() > 1e-3 * scale  # 3-D case: twist present


def test_superposition_in_the_small_load_limit():
    f1 = [fg.PointLoad(0.12, (1.0, 0.3, 0.0))]
    f2 = [fg.DistributedLoad(0.05, 0.15, (-2.0, 4.0, 0.0)), fg.PointMoment(0.18, (0, 0, 0.01))]
    errs = []
    for eps in (1e-1, 1e-2, 1e-3):
        u1 = fg.solve_static(ROD, _scaled(f1, eps), STATIONS).curvature
        u2 = fg.solve_static(ROD, _scaled(f2, eps), STATIONS).curvature
        u12 = fg.solve_static(ROD, _scaled(f1 + f2, eps), STATIONS).curvature
        errs.append(np.abs(u12 - u1 - u2).max() / np.abs(u12).max())
    errs = np.array(errs)
    # the remainder is O(load): it falls at least in proportion to the load
    assert errs[0] > 1e-3  # large enough to be nonlinear
    assert np.all(errs[1:] < 0.11 * errs[:-1]), errs
    assert errs[-1] < 1e-3


# ---------------------------------------------------------------------------
# discretisation
# ---------------------------------------------------------------------------

TYPICAL = [fg.PointLoad(0.12, (0.5, 0.2, 0.0)),
           fg.DistributedLoad(0.02, 0.09, (-1.0, 2.0, 0.0)),
           fg.DistributedLoad(0.14, 0.2, (0.5, -1.5, 0.0))]


@pytest.mark.parametrize("loads", [TYPICAL, [fg.PointLoad(L, (5 * ALPHA_FORCE, 0, 0))]],
                         ids=["point+2dist", "elastica_alpha5"])
def test_rk4_converges_with_fourth_order(loads):
    st = np.array([0.05, 0.1, 0.15])  # few stations: the uniform grid sets the step
    ref = fg.solve_static(ROD, loads, st, options=fg.SolverOptions(steps=2048)).curvature
    steps = np.array([16, 32, 64, 128])
    err = np.array([np.abs(fg.solve_static(ROD, loads, st, options=fg.SolverOptions(steps=int(n)))
                           .curvature - ref).max() for n in steps]) / np.abs(ref).max()
    assert np.all(np.diff(err) < 0)
    order = -np.polyfit(np.log(steps), np.log(err), 1)[0]
    assert 3.5 < order < 4.5, (order, err)


def test_default_steps_give_curvature_within_1e6():
    ref = fg.solve_static(ROD, TYPICAL, STATIONS, options=fg.SolverOptions(steps=1024))
    sol = fg.solve_static(ROD, TYPICAL, STATIONS)
    err = np.abs(sol.curvature - ref.curvature).max() / np.abs(ref.curvature).max()
    assert err < 1e-6
    jerr = (np.abs(fg.solve_static(ROD, TYPICAL, STATIONS, jacobian=True).curvature_jacobian
                   - fg.solve_static(ROD, TYPICAL, STATIONS, jacobian=True,
                                     options=fg.SolverOptions(steps=1024)).curvature_jacobian)
            .max(axis=(0, 1)))
    jscale = np.abs(fg.solve_static(ROD, TYPICAL, STATIONS, jacobian=True)
                    .curvature_jacobian).max(axis=(0, 1))
    assert np.all(jerr <= 1e-5 * jscale)


# ---------------------------------------------------------------------------
# Jacobian
# ---------------------------------------------------------------------------

FINE = fg.SolverOptions(steps=256, tol=1e-13)
JAC_CASES = {
    "point": (ROD, [fg.PointLoad(0.12, (0.5, 0.2, 0.1))]),
    "moment": (ROD, [fg.PointMoment(0.13, (0.01, -0.02, 0.005))]),
    "dist": (ROD, [fg.DistributedLoad(0.033, 0.151, (3.0, -2.0, 0.5))]),
    "mixed": (ROD, [fg.PointLoad(0.072, (0.3, -0.4, 0.05)),
                    fg.PointMoment(0.187, (0.004, 0.006, -0.002)),
                    fg.DistributedLoad(0.101, 0.163, (-2.0, 1.5, 0.0))]),
    "large": (ROD, [fg.PointLoad(0.183, (1.5, 0.5, 0.0)),
                    fg.DistributedLoad(0.01, 0.19, (2.0, 0.0, 0.0))]),
    "precurved_heavy_tube": (
        fg.Rod(0.2, 1.2e-3, 60e9, inner_diameter=0.5e-3, precurvature=(2.0, -3.0, 1.0),
               density=6450.0 * 50, gravity=(0.0, -9.81, 0.0)),
        [fg.PointLoad(0.09, (0.4, 0.3, -0.1)), fg.DistributedLoad(0.11, 0.17, (1.0, -2.0, 0.3))]),
}


#: typical magnitude of each raw parameter kind, a floor for the finite-difference step
_FD_FLOOR = {"fx": 0.1, "fy": 0.1, "fz": 0.1, "mx": 1e-3, "my": 1e-3, "mz": 1e-3,
             "qx": 1.0, "qy": 1.0, "qz": 1.0}


def _fd_jacobian(rod, loads, stations, options):
    structure = fg.LoadStructure.of(loads)
    p0 = structure.params(loads)
    fd = np.empty((stations.size, 3, p0.size))
    for q, name in enumerate(structure.names):
        kind = name.split(".")[1]
        h = 1e-5 if kind in ("s", "start", "end") else 1e-4 * max(abs(p0[q]), _FD_FLOOR[kind])
        plus, minus = p0.copy(), p0.copy()
        plus[q] += h
        minus[q] -= h
        up = fg.solve_static(rod, structure.loads(plus), stations, options=options).curvature
        um = fg.solve_static(rod, structure.loads(minus), stations, options=options).curvature
        fd[..., q] = (up - um) / (2 * h)
    return fd


def _column_errors(jac, fd):
    """Relative error of each column; columns that vanish are compared absolutely."""
    out = []
    for q in range(fd.shape[-1]):
        norm = np.linalg.norm(fd[..., q])
        diff = np.linalg.norm(jac[..., q] - fd[..., q])
        out.append(diff / norm if norm > 1e-8 else diff)
    return np.array(out)


@pytest.mark.parametrize("case", list(JAC_CASES))
def test_curvature_jacobian_matches_finite_differences(case):
    rod, loads = JAC_CASES[case]
    sol = fg.solve_static(rod, loads, STATIONS, jacobian=True, options=FINE)
    fd = _fd_jacobian(rod, loads, STATIONS, FINE)
    err = _column_errors(sol.curvature_jacobian, fd)
    assert np.all(err <= 1e-5), dict(zip(sol.parameter_names, err))
    # the Jacobian does not change the solution
    plain = fg.solve_static(rod, loads, STATIONS, options=FINE)
    np.testing.assert_allclose(sol.curvature, plain.curvature, rtol=1e-12, atol=1e-12)


def test_batched_jacobian_equals_single_jacobians():
    rod, loads = JAC_CASES["mixed"]
    structure = fg.LoadStructure.of(loads)
    p0 = structure.params(loads)
    rng = np.random.default_rng(7)
    params = p0 + rng.normal(scale=0.02, size=(5, p0.size)) * np.maximum(np.abs(p0), 0.01)
    batch = fg.solve_batch(rod, structure, params, STATIONS, jacobian=True)
    assert batch.curvature_jacobian.shape == (5, STATIONS.size, 3, p0.size)
    for b in range(5):
        single = fg.solve_static(rod, structure.loads(params[b]), STATIONS, jacobian=True)
        scale = np.abs(single.curvature_jacobian).max(axis=(0, 1))  # per parameter
        diff = np.abs(batch.curvature_jacobian[b] - single.curvature_jacobian).max(axis=(0, 1))
        # both agree to the shooting tolerance (SolverOptions.tol = 1e-9 relative); the
        # warm-started batch stops at a slightly different iterate
        assert np.all(diff <= 1e-7 * scale + 1e-8 * scale.max()), diff / scale


# ---------------------------------------------------------------------------
# batches
# ---------------------------------------------------------------------------


def _sigma_point_params():
    """13 sigma-point-like load sets of two point loads (6 θ → 2·6 + 1 sets)."""
    theta0 = np.array([0.08, 0.4, -0.2, 0.15, -0.3, 0.25])  # (s, fx, fy) × 2
    std = np.array([0.005, 0.05, 0.05, 0.005, 0.05, 0.05])
    c = np.sqrt(1.5)
    sets = [theta0] + [theta0 + sg * c * std[i] * np.eye(6)[i] for i in range(6) for sg in (1, -1)]
    theta = np.array(sets)
    params = np.zeros((13, 8))
    params[:, [0, 1, 2]] = theta[:, :3]
    params[:, [4, 5, 6]] = theta[:, 3:]
    return params


@pytest.mark.parametrize("warm", [True, False])
def test_batch_of_13_equals_separate_solves(warm):
    structure = fg.LoadStructure(("point", "point"))
    params = _sigma_point_params()
    batch = fg.solve_batch(ROD, structure, params, STATIONS, warm=warm)
    assert batch.curvature.shape == (13, STATIONS.size, 3)
    for b in range(13):
        single = fg.solve_static(ROD, structure.loads(params[b]), STATIONS)
        scale = np.abs(single.curvature).max()
        # equal to the shooting tolerance (1e-9 relative by default)
        tol = 10 * fg.SolverOptions().tol
        np.testing.assert_allclose(batch.curvature[b], single.curvature, rtol=0,
                                   atol=tol * scale)
        np.testing.assert_allclose(batch.positions[b], single.positions, rtol=0, atol=tol * L)
        np.testing.assert_allclose(batch.rotations[b], single.rotations, rtol=0, atol=tol)
        np.testing.assert_allclose(batch.internal_force[b], single.internal_force, atol=1e-15)
        np.testing.assert_allclose(batch.internal_moment[b], single.internal_moment, rtol=0,
                                   atol=tol * np.abs(single.internal_moment).max())
        np.testing.assert_allclose(batch.base_moment[b], single.base_moment, rtol=0,
                                   atol=tol * np.abs(single.base_moment).max())


def test_batch_accepts_one_dimensional_params_and_broadcast_initial_moment():
    structure = fg.LoadStructure(("point", "dist"))
    p = np.array([0.12, 0.5, 0.2, 0.0, 0.02, 0.09, -1.0, 2.0, 0.0])
    single = fg.solve_static(ROD, structure.loads(p), STATIONS)
    one = fg.solve_batch(ROD, structure, p, STATIONS)
    assert one.curvature.shape == (1, STATIONS.size, 3)
    np.testing.assert_allclose(one.curvature[0], single.curvature, rtol=0, atol=1e-12)
    three = fg.solve_batch(ROD, structure, np.tile(p, (3, 1)), STATIONS,
                           initial_moment=single.base_moment)
    np.testing.assert_allclose(three.curvature, np.broadcast_to(single.curvature, (3, 20, 3)),
                               rtol=0, atol=1e-9 * np.abs(single.curvature).max())


# ---------------------------------------------------------------------------
# rod properties: tubes, overrides, precurvature, self-weight
# ---------------------------------------------------------------------------


def test_tube_section_properties():
    e, nu, d, di = 60e9, 0.33, 1.0e-3, 0.6e-3
    tube = fg.Rod(0.2, d, e, poisson_ratio=nu, inner_diameter=di)
    i_area = np.pi * (d ** 4 - di ** 4) / 64.0
    assert tube.EI == pytest.approx(e * i_area, rel=1e-14)
    assert tube.GJ == pytest.approx(e / (2 * (1 + nu)) * 2 * i_area, rel=1e-14)
    assert tube.area == pytest.approx(np.pi * (d ** 2 - di ** 2) / 4, rel=1e-14)
    assert ROD.EI == pytest.approx(e * np.pi * d ** 4 / 64, rel=1e-14)
    # the solver uses the tube stiffness: a tip moment gives M / EI_tube
    sol = fg.solve_static(tube, [fg.PointMoment(L, (0.0, 1e-3, 0.0))], STATIONS)
    np.testing.assert_allclose(sol.curvature[:, 1], 1e-3 / (e * i_area), rtol=1e-12)


def test_stiffness_overrides_are_used():
    rod = fg.Rod(0.2, 1e-3, 60e9, bending_stiffness=1.5e-3, torsional_stiffness=7e-4)
    assert (rod.EI, rod.GJ) == (1.5e-3, 7e-4)
    f = SMALL * 1.5e-3 / L ** 2
    sol = fg.solve_static(rod, [fg.PointLoad(L, (f, 0.0, 0.0)),
                                fg.PointMoment(L, (0.0, 0.0, 1e-6))], STATIONS)
    kappa = an.euler_bernoulli_tip_force_curvature(STATIONS, f, L, 1.5e-3)
    np.testing.assert_allclose(sol.curvature[:, 1], kappa, rtol=0, atol=1e-6 * kappa.max())
    np.testing.assert_allclose(sol.curvature[:, 2], 1e-6 / 7e-4, rtol=1e-6)


@pytest.mark.parametrize("u_star", [(0.0, 8.0, 0.0), (-5.0, 0.0, 0.0), (3.0, -4.0, 2.0)])
def test_precurvature_without_loads(u_star):
    rod = fg.Rod(0.2, 1e-3, 60e9, precurvature=u_star)
    st = np.linspace(0.0, L, 21)
    sol = fg.solve_static(rod, [], st)
    np.testing.assert_allclose(sol.curvature, np.tile(u_star, (st.size, 1)), rtol=1e-14)
    np.testing.assert_allclose(sol.internal_moment, 0.0, atol=1e-15)
    assert sol.curvature_jacobian is None
    u1, u2, u3 = u_star
    if u3 == 0.0:  # planar arc bending towards a × e3 with a = (u1, u2, 0)/|.|
        kappa = np.hypot(u1, u2)
        bend = np.cross(np.array([u1, u2, 0.0]) / kappa, [0.0, 0.0, 1.0])
        x, z = an.constant_curvature_arc(kappa, st)
        np.testing.assert_allclose(sol.positions, np.outer(x, bend) + np.outer(z, [0, 0, 1]),
                                   rtol=0, atol=1e-7 * L)
    else:  # helix R(s) = exp(s û): along u/|u| it advances c s (c = u3/|u|), across it
        # turns on a circle of radius sqrt(1 − c²)/|u|, so
        # |p(s)|² = c² s² + 2 (1 − c²) (1 − cos |u| s) / |u|²
        w = np.linalg.norm(u_star)
        c = u3 / w
        chord2 = (c * st) ** 2 + 2 * (1 - c ** 2) * (1 - np.cos(w * st)) / w ** 2
        np.testing.assert_allclose(np.linalg.norm(sol.positions, axis=1), np.sqrt(chord2),
                                   rtol=0, atol=1e-7 * L)


def test_self_weight_equals_distributed_load_over_the_rod():
    for density in (6450.0, 6450.0 * 300):
        heavy = fg.Rod(0.2, 1e-3, 60e9, density=density, gravity=(0.0, -9.81, 0.0))
        w = heavy.weight_per_length
        np.testing.assert_allclose(w, density * ROD.area * np.array([0.0, -9.81, 0.0]))
        loads = [fg.PointLoad(0.12, (0.5, 0.2, 0.0))]
        a = fg.solve_static(heavy, loads, STATIONS, jacobian=True)
        b = fg.solve_static(ROD, loads + [fg.DistributedLoad(0.0, L, w)], STATIONS,
                            jacobian=True)
        # same problem, so equal up to the shooting tolerance
        scale = np.abs(b.curvature).max()
        np.testing.assert_allclose(a.curvature, b.curvature, rtol=0, atol=1e-10 * scale)
        np.testing.assert_allclose(a.positions, b.positions, rtol=0, atol=1e-10 * L)
        np.testing.assert_allclose(a.internal_force, b.internal_force, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(a.internal_moment, b.internal_moment, rtol=0,
                                   atol=1e-10 * np.abs(b.internal_moment).max())
        jscale = np.abs(b.curvature_jacobian[..., :4]).max(axis=(0, 1))
        jdiff = np.abs(a.curvature_jacobian - b.curvature_jacobian[..., :4]).max(axis=(0, 1))
        assert np.all(jdiff <= 1e-8 * jscale), jdiff / jscale


def test_self_weight_alone_matches_euler_bernoulli_uniform_load():
    g = 9.81
    # light enough for the linear regime: q L³/EI ~ 1e-4
    density = SMALL * EI / (L ** 3 * ROD.area * g)
    rod = fg.Rod(0.2, 1e-3, 60e9, density=density, gravity=(0.0, -g, 0.0))
    sol = fg.solve_static(rod, [], STATIONS)
    q = density * ROD.area * g
    kappa = an.euler_bernoulli_uniform_load_curvature(STATIONS, q, L, EI)
    np.testing.assert_allclose(sol.curvature[:, 0], kappa, rtol=0, atol=1e-6 * kappa.max())


# ---------------------------------------------------------------------------
# warm start
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("loads, perturb", [
    (TYPICAL, 0.0),
    (TYPICAL, 0.01),
    ([fg.PointLoad(L, (5 * ALPHA_FORCE, 0.0, 0.0))], 0.0),
    ([fg.PointLoad(L, (5 * ALPHA_FORCE, 0.0, 0.0))], 0.01),
    (MIXED, 0.01),
], ids=["typical_same", "typical_next_frame", "alpha5_same", "alpha5_next_frame",
        "mixed_next_frame"])
def test_warm_start_gives_same_answer_with_fewer_iterations(loads, perturb):
    previous = fg.solve_static(ROD, loads, STATIONS)
    current_loads = _scaled(loads, 1.0 + perturb)
    cold = fg.solve_static(ROD, current_loads, STATIONS)
    warm = fg.solve_static(ROD, current_loads, STATIONS, initial_moment=previous.base_moment)
    scale = np.abs(cold.curvature).max()
    np.testing.assert_allclose(warm.curvature, cold.curvature, rtol=0, atol=1e-9 * scale)
    if perturb == 0.0:
        assert warm.iterations < cold.iterations
    else:
        assert warm.iterations <= cold.iterations


# ---------------------------------------------------------------------------
# bad input and failed solves
# ---------------------------------------------------------------------------

_LOAD = [fg.PointLoad(0.12, (0.5, 0.2, 0.0))]
_POINT = fg.LoadStructure(("point",))

BAD_INPUT = {
    "nan_station": (lambda: fg.solve_static(ROD, _LOAD, [0.1, np.nan]), "stations"),
    "station_beyond_tip": (lambda: fg.solve_static(ROD, _LOAD, [0.1, 0.21]), "stations"),
    "negative_station": (lambda: fg.solve_static(ROD, _LOAD, [-0.01, 0.1]), "stations"),
    "stations_2d": (lambda: fg.solve_static(ROD, _LOAD, np.full((2, 2), 0.1)), "stations"),
    "no_stations": (lambda: fg.solve_static(ROD, _LOAD, []), "stations"),
    "load_beyond_tip": (lambda: fg.solve_static(ROD, [fg.PointLoad(0.25, (1, 0, 0))],
                                                STATIONS), r"location s"),
    "moment_beyond_tip": (lambda: fg.solve_static(ROD, [fg.PointMoment(0.25, (1, 0, 0))],
                                                  STATIONS), r"location s"),
    "dist_beyond_tip": (lambda: fg.solve_static(
        ROD, [fg.DistributedLoad(0.1, 0.25, (1, 0, 0))], STATIONS), "distributed load"),
    "dist_before_base": (lambda: fg.solve_static(
        ROD, [fg.DistributedLoad(-0.1, 0.15, (1, 0, 0))], STATIONS), "distributed load"),
    "negative_diameter": (lambda: fg.Rod(0.2, -1e-3, 60e9), "diameter"),
    "inner_equal_outer": (lambda: fg.Rod(0.2, 1e-3, 60e9, inner_diameter=1e-3),
                          "inner_diameter"),
    "inner_larger": (lambda: fg.Rod(0.2, 1e-3, 60e9, inner_diameter=2e-3), "inner_diameter"),
    "negative_inner": (lambda: fg.Rod(0.2, 1e-3, 60e9, inner_diameter=-1e-4), "inner_diameter"),
    "negative_length": (lambda: fg.Rod(-0.2, 1e-3, 60e9), "length"),
    "zero_modulus": (lambda: fg.Rod(0.2, 1e-3, 0.0), "youngs_modulus"),
    "poisson_half": (lambda: fg.Rod(0.2, 1e-3, 60e9, poisson_ratio=0.5), "poisson_ratio"),
    "poisson_nan": (lambda: fg.Rod(0.2, 1e-3, 60e9, poisson_ratio=np.nan), "poisson_ratio"),
    "nan_precurvature": (lambda: fg.Rod(0.2, 1e-3, 60e9, precurvature=(np.nan, 0, 0)),
                         "precurvature"),
    "gravity_shape": (lambda: fg.Rod(0.2, 1e-3, 60e9, gravity=(0, 9.81)), "gravity"),
    "negative_density": (lambda: fg.Rod(0.2, 1e-3, 60e9, density=-1.0), "density"),
    "negative_bending_stiffness": (lambda: fg.Rod(0.2, 1e-3, 60e9, bending_stiffness=-1.0),
                                   "bending_stiffness"),
    "nan_force": (lambda: fg.PointLoad(0.1, (np.nan, 0, 0)), "PointLoad.force"),
    "force_shape": (lambda: fg.PointLoad(0.1, (1.0, 0.0)), "PointLoad.force"),
    "nan_location": (lambda: fg.PointLoad(np.nan, (1, 0, 0)), "PointLoad.s"),
    "inf_moment": (lambda: fg.PointMoment(0.1, (0, np.inf, 0)), "PointMoment.moment"),
    "dist_end_equals_start": (lambda: fg.DistributedLoad(0.1, 0.1, (1, 0, 0)),
                              "DistributedLoad.end"),
    "dist_end_before_start": (lambda: fg.DistributedLoad(0.15, 0.1, (1, 0, 0)),
                              "DistributedLoad.end"),
    "dist_nan_q": (lambda: fg.DistributedLoad(0.1, 0.2, (np.inf, 0, 0)),
                   "DistributedLoad.force_per_length"),
    "not_a_load": (lambda: fg.solve_static(ROD, [(0.1, 1.0, 0.0, 0.0)], STATIONS), "loads"),
    "bad_kind": (lambda: fg.LoadStructure(("force",)), "load kind"),
    "batch_params_width": (lambda: fg.solve_batch(ROD, _POINT, np.zeros((3, 5)), STATIONS),
                           "params"),
    "batch_params_3d": (lambda: fg.solve_batch(ROD, _POINT, np.zeros((3, 4, 1)), STATIONS),
                        "params"),
    "batch_nan_params": (lambda: fg.solve_batch(ROD, _POINT, [[0.1, np.nan, 0, 0]], STATIONS),
                         "load parameters"),
    "batch_location": (lambda: fg.solve_batch(ROD, _POINT, [[0.3, 1, 0, 0]], STATIONS),
                       "location s"),
    "nan_initial_moment": (lambda: fg.solve_static(ROD, _LOAD, STATIONS,
                                                   initial_moment=[np.nan, 0, 0]),
                           "initial_moment"),
    "zero_steps": (lambda: fg.SolverOptions(steps=0), "steps"),
    "fractional_steps": (lambda: fg.SolverOptions(steps=2.5), "steps"),
    "negative_tol": (lambda: fg.SolverOptions(tol=-1.0), "tol"),
    "zero_max_iter": (lambda: fg.SolverOptions(max_iter=0), "max_iter"),
}


@pytest.mark.parametrize("case", list(BAD_INPUT))
def test_bad_input_raises_value_error_naming_the_argument(case):
    call, name = BAD_INPUT[case]
    with pytest.raises(ValueError, match=name):
        call()


@pytest.mark.parametrize("call", [
    lambda: fg.solve_static(ROD, _LOAD, STATIONS, initial_moment=[0.0, 0.0]),
    lambda: fg.solve_batch(ROD, _POINT, np.tile([0.12, 0.5, 0.2, 0.0], (3, 1)), STATIONS,
                           initial_moment=np.zeros((2, 3))),
], ids=["single_len2", "batch_2_for_3"])
def test_bad_initial_moment_shape_names_the_argument(call):
    with pytest.raises(ValueError, match="initial_moment"):
        call()


@pytest.mark.parametrize("force, options", [
    (50.0, fg.SolverOptions(max_iter=1)),
    (1e3, fg.SolverOptions()),
], ids=["max_iter_1", "huge_load"])
def test_failed_solve_raises_convergence_error(force, options):
    reason = "(did not reach the tolerance|singular|non-finite)"
    with pytest.raises(fg.ConvergenceError, match=f"load set 0 of 1: .*{reason}"):
        fg.solve_static(ROD, [fg.PointLoad(L, (force, 0.0, 0.0))], STATIONS, options=options)
    assert issubclass(fg.ConvergenceError, RuntimeError)


def test_convergence_error_names_the_failing_load_set():
    params = np.array([[0.12, 0.5, 0.2, 0.0], [0.1, 0.3, 0.0, 0.0], [L, 1e3, 0.0, 0.0]])
    with pytest.raises(fg.ConvergenceError, match="load set 2 of 3"):
        fg.solve_batch(ROD, _POINT, params, STATIONS)
