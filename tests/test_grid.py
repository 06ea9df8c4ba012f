"""How coarse the RK4 grid may be (issue 13): ``SolverOptions(steps=COARSE_GRID_STEPS)``.

Claim (documented in ``SolverOptions`` and docs/models.md): with 20 uniform steps (the
stations and load boundaries are extra knots) the curvature error stays below 1 % of the
curvature noise of a precise instrument (σ = 0.005 1/m, i.e. 5e-5 1/m) over the demo's
load range — point forces up to 0.45 N at 0.4 L … L in any transverse direction, with an
axial compression up to 0.45 of the buckling load, on the demo rod (L = 0.2 m, d = 1 mm,
E = 60 GPa) — for 20, 8 and 3 gratings. The measured worst cases (tip, 0.45 N, 0.45
buckling) are ≈ 2.7e-5 1/m for 20 and 3 gratings, ≈ 2.0e-5 for 8; 16 steps exceed the
bound with 3 gratings (6.5e-5).

References: the elastica closed form (tests/analytic.py, itself checked against an
independent scipy shooting in tests/test_analytic.py) for the planar tip force, and the
same solver at 2048 steps and tolerance 1e-13 for the 3-D and compressed cases (its
convergence to the elastica is tests/test_rod.py's).
"""

from __future__ import annotations

import numpy as np
import pytest

import analytic as an
import fbgfilter as fg
from fbgfilter.rod import COARSE_GRID_STEPS

ROD = fg.Rod(length=0.2, diameter=1e-3, youngs_modulus=60e9)
L = ROD.length
EI = ROD.EI
P_CR = np.pi ** 2 * EI / (4 * L ** 2)
BOUND = 0.01 * 0.005  # 1 % of σ = 0.005 1/m
LAYOUTS = {"20": np.linspace(0.005, 0.195, 20), "8": np.linspace(0.02, 0.18, 8),
           "3": np.array([0.05, 0.1, 0.15])}
COARSE = fg.SolverOptions(steps=COARSE_GRID_STEPS, tol=1e-13)
FINE = fg.SolverOptions(steps=2048, tol=1e-13)


def test_coarse_grid_constant():
    assert COARSE_GRID_STEPS == 20


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
@pytest.mark.parametrize("force", [0.1, 0.25, 0.45])
def test_tip_force_matches_the_elastica(layout, force):
    st = LAYOUTS[layout]
    alpha = force * L ** 2 / EI  # 0.45 N: alpha ≈ 6.1
    ref = an.elastica_tip_force(alpha).curvature(st / L) / L
    u = fg.solve_static(ROD, [fg.PointLoad(L, (force, 0.0, 0.0))], st,
                        options=COARSE).curvature
    err = np.abs(np.hypot(u[:, 0], u[:, 1]) - np.abs(ref)).max()
    assert err < BOUND, err


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
@pytest.mark.parametrize("axial", [0.0, 0.45], ids=["no_axial", "axial_0.45_buckling"])
def test_demo_load_range_within_one_percent_of_sigma(layout, axial):
    st = LAYOUTS[layout]
    worst = 0.0
    for s in (0.08, 0.12, 0.16, 0.2):
        for force in (0.1, 0.25, 0.45):
            for angle in (0.0, 0.7, 2.0):
                f = (force * np.cos(angle), force * np.sin(angle), -axial * P_CR)
                loads = [fg.PointLoad(s, f)]
                ref = fg.solve_static(ROD, loads, st, options=FINE).curvature
                u = fg.solve_static(ROD, loads, st, options=COARSE).curvature
                worst = max(worst, np.abs(u - ref)[:, :2].max())
    assert worst < BOUND, worst


def test_sixteen_steps_would_not_do_for_three_gratings():
    # the bound is not met by a coarser grid everywhere: why the constant is 20
    st = LAYOUTS["3"]
    loads = [fg.PointLoad(L, (0.45, 0.0, -0.45 * P_CR))]
    ref = fg.solve_static(ROD, loads, st, options=FINE).curvature
    u = fg.solve_static(ROD, loads, st, options=fg.SolverOptions(steps=16, tol=1e-13))
    assert np.abs(u.curvature - ref)[:, :2].max() > BOUND
