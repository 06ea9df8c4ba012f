"""Which load hypotheses one frame can support: the reason ``loads="auto"`` skips one.

A hypothesis is unsupportable by a frame when

* it has more parameters than the frame has valid measurements (2 per station with both
  curvature components; a missing grating removes its two), or
* its loads cannot be located from the valid stations: in the small-deflection limit
  the curvature in each bending plane is a linear spline of the arc length with a knot
  at every point load (slope jump F/EI), quadratic over a distributed load, zero beyond
  the most distal load. Two point loads with no valid station between them are then
  seen as one force and one moment (4 numbers for 6 parameters); a distributed load's
  width is seen only by a station inside it. The test is the rank of the
  small-deflection Jacobian of the locations, widths and transverse forces on the
  valid rows, at every placement of the loads in the gaps between the valid stations
  (and beyond the last one): if no placement gives full rank, no data from this
  layout can tell the hypothesis' parameters apart, whatever the loads are.

Axial force components are not part of the test: they act on the curvature only
through the deflection (second order) and the Laplace covariance reports how well a
frame determines them.

The nonlinear rod model does add weak information where the small-deflection
Jacobian is singular, of relative size (deflection / length)²; a hypothesis that
depends on it would be decided by the prior, not by the data, which is why it is
skipped rather than fitted.
"""

from __future__ import annotations

import functools
import itertools

import numpy as np
from numpy.typing import NDArray

from ..loads import LoadModel

__all__ = ["unsupported_reason", "IDENTIFIABLE_RCOND"]

#: a column-scaled small-deflection Jacobian whose smallest singular value is below this
#: fraction of its largest is rank deficient (structural zeros give ~1e-16)
IDENTIFIABLE_RCOND = 1e-9


def unsupported_reason(load_model: LoadModel, stations: NDArray[np.float64],
                       rows: NDArray[np.int64]) -> str | None:
    """Why one frame cannot support a load hypothesis, or None when it can.

    Parameters
    ----------
    load_model : LoadModel
        The hypothesis.
    stations : (M,) float
        Grating arc lengths, m.
    rows : (m,) int
        Valid rows of the frame's station-major (u1, u2) vector (2 per station).

    Returns
    -------
    str or None
        A sentence for ``diagnostics["skipped_reasons"]``.
    """
    rows = np.asarray(rows, dtype=np.int64)
    m = int(rows.size)
    n = load_model.n_params
    if n > m:
        return (f"{n} parameters but only {m} valid measurements "
                f"({_stations_text(stations, rows)})")
    if load_model.n_loads == 0:
        return None
    if not _identifiable(load_model.n_point, load_model.n_dist, float(load_model.length),
                         tuple(float(s) for s in stations), tuple(int(r) for r in rows)):
        return (f"the loads' locations and forces cannot be told apart from "
                f"{_stations_text(stations, rows)}: for every placement of the loads the "
                f"small-deflection curvature at the valid stations depends on fewer "
                f"combinations of the parameters than there are (e.g. two loads without a "
                f"valid station between them, or a distributed load's width with no "
                f"station inside it)")
    return None


def _stations_text(stations: NDArray[np.float64], rows: NDArray[np.int64]) -> str:
    used = sorted({int(r) // 2 for r in rows})
    where = ", ".join(f"{1e3 * stations[j]:.0f}" for j in used)
    return f"{len(used)} valid station{'s' if len(used) != 1 else ''} at {where} mm"


@functools.lru_cache(maxsize=256)
def _identifiable(n_point: int, n_dist: int, length: float, stations: tuple[float, ...],
                  rows: tuple[int, ...]) -> bool:
    """Is some placement of the loads identifiable in the small-deflection limit?
    (cached: "auto" asks for every frame, with the same few layouts of valid rows)"""
    st = np.asarray(stations)
    r = np.asarray(rows, dtype=np.int64)
    seen = np.unique(st[np.unique(r // 2)])
    gaps = [0.5 * (a + b) for a, b in zip(seen[:-1], seen[1:])]
    if length > seen[-1]:
        gaps.append(0.5 * (seen[-1] + length))
    spacing = np.diff(np.concatenate([seen, [length]]))
    half = 0.25 * float(np.min(spacing[spacing > 0])) if np.any(spacing > 0) else 0.25 * length
    # point loads in the gaps; distributed loads in the gaps (narrow) or centred on a
    # station (its width then seen)
    point_at = [(c,) for c in gaps]
    dist_at = [(float(s), half) for s in seen] + [(c, half) for c in gaps]
    choices = [point_at] * n_point + [dist_at] * n_dist
    n = 3 * n_point + 4 * n_dist
    k = len(choices)
    # the loads spread along the rod first (full rank at once on a dense layout; the
    # distributed loads centred on stations), then every placement
    spread = tuple(c[min(len(c) - 1, (size * (2 * i + 1)) // (2 * k))]
                   for i, (c, size) in enumerate(zip(choices, [len(point_at)] * n_point
                                                     + [len(seen)] * n_dist)))
    for placement in itertools.chain([spread], itertools.product(*choices)):
        J = _small_deflection_jacobian(placement, n_point, st, r)
        norms = np.linalg.norm(J, axis=0)
        if np.any(norms == 0):
            continue
        sv = np.linalg.svd(J / norms, compute_uv=False)
        if sv.size == n and sv[-1] > IDENTIFIABLE_RCOND * sv[0]:
            return True
    return False


def _small_deflection_jacobian(placement, n_point: int, stations: NDArray[np.float64],
                               rows: NDArray[np.int64]) -> NDArray[np.float64]:
    """Jacobian (m, n) of the small-deflection curvature (unit EI) on the valid rows with
    respect to each load's (s, fx, fy) or (c, w, fx, fy), at the given placement; each
    load gets its own force direction. Row 2j is u1 (bent by fy), 2j + 1 is u2 (by fx)."""
    M = stations.size
    cols = []
    for i, where in enumerate(placement):
        ang = 0.7 + 1.3 * i
        f = np.array([np.cos(ang), np.sin(ang)])       # (fx, fy)
        plane = [1, 0]                                  # fx -> u2 rows, fy -> u1 rows
        if i < n_point:
            (s,) = where
            arm = np.maximum(s - stations, 0.0)
            step = (s > stations).astype(float)
            d_loc = np.zeros((M, 2))
            d_fx = np.zeros((M, 2))
            d_fy = np.zeros((M, 2))
            for k, comp in enumerate(plane):
                d_loc[:, comp] = f[k] * step
            d_fx[:, plane[0]] = arm
            d_fy[:, plane[1]] = arm
            block = [d_loc, d_fx, d_fy]
        else:
            c, w = where
            a, b = c - 0.5 * w, c + 0.5 * w
            pa, pb = np.maximum(a - stations, 0.0), np.maximum(b - stations, 0.0)
            G = 0.5 * (pb ** 2 - pa ** 2)              # ∫_a^b (t − s_j)_+ dt
            d_c = np.zeros((M, 2))
            d_w = np.zeros((M, 2))
            d_fx = np.zeros((M, 2))
            d_fy = np.zeros((M, 2))
            for k, comp in enumerate(plane):
                d_c[:, comp] = f[k] / w * (pb - pa)
                d_w[:, comp] = f[k] * (-G / w ** 2 + 0.5 * (pb + pa) / w)
            d_fx[:, plane[0]] = G / w
            d_fy[:, plane[1]] = G / w
            block = [d_c, d_w, d_fx, d_fy]
        cols.extend(col.reshape(-1)[rows] for col in block)
    return np.column_stack(cols)
