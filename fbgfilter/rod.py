"""Static Kirchhoff (Cosserat) rod clamped at its base, under dead loads.

The conventions (frames, signs, units) are stated once in ``docs/conventions.md``:
the base is clamped at the world origin with the body frame equal to the world frame,
the undeformed straight rod lies along +z, loads are dead loads in the world frame and
the curvature u is expressed in the body frame.

The equations solved are

    p' = d3,   R' = R û,   n' = -f,   m' = -d3 × n,   Rᵀ m = K (u - u*),

with K = diag(EI, EI, GJ), p(0) = 0, R(0) = I and m(L⁺) = n(L⁺) = 0. Because the loads
are dead loads, n(s) is explicit (the sum of the forces beyond s); the base moment
m(0) is found by Newton shooting with the exact variational Jacobian (compiled with
numba in :mod:`fbgfilter._kernel`). Sensitivities of the curvature with respect to the
load parameters follow from the variational equations and the implicit function
theorem — they are the exact derivative of the continuous problem up to the RK4
discretisation error.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Sequence, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _kernel

__all__ = [
    "Rod",
    "PointLoad",
    "PointMoment",
    "DistributedLoad",
    "SolverOptions",
    "RodSolution",
    "ConvergenceError",
    "ElasticRangeError",
    "DEFAULT_STRAIN_LIMIT",
    "COARSE_GRID_STEPS",
    "solve_static",
    "LoadStructure",
    "solve_batch",
    "solve_sigma_points",
    "BatchSolution",
]


class ConvergenceError(RuntimeError):
    """The shooting iteration of the rod solve did not converge."""


class ElasticRangeError(ValueError):
    """A measured curvature the rod cannot take elastically: a surface strain at or
    beyond its ``strain_limit`` (see :attr:`Rod.max_curvature`)."""


#: default surface-strain limit of a rod's elastic range, 8 %: the largest recoverable
#: strain of the common instrument materials (superelastic Nitinol, 6–8 %; spring
#: steel ≈ 1 %, medical stainless steel and polymers less or comparable). Curvature
#: beyond it is data no elastic instrument of that diameter produces (a unit mistake,
#: a faulty interrogator); set ``Rod(strain_limit=...)`` tighter for a steel instrument
DEFAULT_STRAIN_LIMIT = 0.08


def _finite_scalar(name: str, value: float, *, positive: bool = False,
                   nonnegative: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not np.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v}")
    if positive and v <= 0.0:
        raise ValueError(f"{name} must be positive, got {v}")
    if nonnegative and v < 0.0:
        raise ValueError(f"{name} must be non-negative, got {v}")
    return v


def _vector3(name: str, value: ArrayLike) -> tuple[float, float, float]:
    a = np.asarray(value, dtype=float)
    if a.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a}")
    return (float(a[0]), float(a[1]), float(a[2]))


@dataclass(frozen=True)
class Rod:
    """A straight (or uniformly precurved) elastic rod with a circular section.

    Parameters
    ----------
    length : float
        Arc length L, m.
    diameter : float
        Outer diameter, m.
    youngs_modulus : float
        E, Pa.
    poisson_ratio : float
        ν; the shear modulus is G = E / (2 (1 + ν)).
    inner_diameter : float
        Inner diameter of a tube, m (0 for a solid rod).
    precurvature : (3,) array_like
        Intrinsic body-frame curvature u* (uniform along the rod), 1/m.
    density : float
        Mass density, kg/m³ (used with ``gravity`` for self-weight).
    gravity : (3,) array_like
        Gravitational acceleration in the world frame, m/s² (e.g. (0, -9.81, 0)).
    bending_stiffness, torsional_stiffness : float, optional
        EI (N·m²) and GJ (N·m²) given directly; they override the values computed
        from the section.
    strain_limit : float
        Largest surface strain of the elastic range (default ``DEFAULT_STRAIN_LIMIT`` =
        0.08): a measured bending curvature |u − u*| ≥ :attr:`max_curvature` =
        strain_limit / (diameter / 2) is refused by the estimators (a single frame: an
        :class:`ElasticRangeError`; a track: the frame is rejected and counted).
    """

    length: float
    diameter: float
    youngs_modulus: float
    poisson_ratio: float = 0.33
    inner_diameter: float = 0.0
    precurvature: tuple[float, float, float] = (0.0, 0.0, 0.0)
    density: float = 0.0
    gravity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    bending_stiffness: float | None = None
    torsional_stiffness: float | None = None
    strain_limit: float = DEFAULT_STRAIN_LIMIT

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "length", _finite_scalar("length", self.length, positive=True))
        set_(self, "diameter", _finite_scalar("diameter", self.diameter, positive=True))
        set_(self, "youngs_modulus",
             _finite_scalar("youngs_modulus", self.youngs_modulus, positive=True))
        nu = _finite_scalar("poisson_ratio", self.poisson_ratio)
        if not -1.0 < nu < 0.5:
            raise ValueError(f"poisson_ratio must lie in (-1, 0.5), got {nu}")
        set_(self, "poisson_ratio", nu)
        di = _finite_scalar("inner_diameter", self.inner_diameter, nonnegative=True)
        if di >= self.diameter:
            raise ValueError(
                f"inner_diameter ({di}) must be smaller than diameter ({self.diameter})")
        set_(self, "inner_diameter", di)
        set_(self, "precurvature", _vector3("precurvature", self.precurvature))
        set_(self, "density", _finite_scalar("density", self.density, nonnegative=True))
        set_(self, "gravity", _vector3("gravity", self.gravity))
        if self.bending_stiffness is not None:
            set_(self, "bending_stiffness",
                 _finite_scalar("bending_stiffness", self.bending_stiffness, positive=True))
        if self.torsional_stiffness is not None:
            set_(self, "torsional_stiffness",
                 _finite_scalar("torsional_stiffness", self.torsional_stiffness,
                                positive=True))
        set_(self, "strain_limit",
             _finite_scalar("strain_limit", self.strain_limit, positive=True))

    @property
    def max_curvature(self) -> float:
        """Largest bending curvature of the elastic range, strain_limit / (diameter / 2),
        1/m (|u − u*| of (u1, u2); 160 1/m for a 1 mm rod at 8 %)."""
        return self.strain_limit / (0.5 * self.diameter)

    def beyond_elastic_range(self, curvature: ArrayLike) -> NDArray[np.bool_]:
        """Which stations bend beyond the elastic range.

        Parameters
        ----------
        curvature : (..., M, 2) or (..., M, 3) array_like
            Body-frame curvature (u1, u2[, u3]), 1/m; NaN where missing.

        Returns
        -------
        (..., M) bool
            |(u1, u2) − (u1*, u2*)| ≥ :attr:`max_curvature` (False where missing).
        """
        u = np.asarray(curvature, dtype=float)
        if u.ndim < 2 or u.shape[-1] not in (2, 3):
            raise ValueError(f"curvature must be (..., M, 2) or (..., M, 3), got {u.shape}")
        d = u[..., :2] - np.asarray(self.precurvature[:2])
        with np.errstate(invalid="ignore"):
            bend = np.hypot(d[..., 0], d[..., 1])
            return np.isfinite(bend) & (bend >= self.max_curvature)

    @property
    def area(self) -> float:
        """Cross-section area, m²."""
        return np.pi / 4.0 * (self.diameter ** 2 - self.inner_diameter ** 2)

    @property
    def second_moment(self) -> float:
        """Second moment of area I about a diameter, m⁴."""
        return np.pi / 64.0 * (self.diameter ** 4 - self.inner_diameter ** 4)

    @property
    def shear_modulus(self) -> float:
        """G = E / (2 (1 + ν)), Pa."""
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))

    @property
    def EI(self) -> float:
        """Bending stiffness, N·m²."""
        if self.bending_stiffness is not None:
            return self.bending_stiffness
        return self.youngs_modulus * self.second_moment

    @property
    def GJ(self) -> float:
        """Torsional stiffness, N·m² (J = 2 I for a circular section)."""
        if self.torsional_stiffness is not None:
            return self.torsional_stiffness
        return self.shear_modulus * 2.0 * self.second_moment

    @property
    def weight_per_length(self) -> NDArray[np.float64]:
        """Self-weight as a distributed force, (3,) N/m, world frame."""
        return self.density * self.area * np.asarray(self.gravity)

    @functools.cached_property
    def _kernel_base(self) -> NDArray[np.float64]:
        ei = self.EI
        return np.array([self.length, ei, ei, self.GJ, *self.precurvature,
                         *self.weight_per_length, 0.0])

    def _kernel_props(self, options: "SolverOptions"):
        """Packed scalars for the compiled solver (see _kernel.solve_batch); fresh
        copies, the caller sets the flags in ``ints``."""
        cache = self.__dict__.setdefault("_props_cache", {})
        hit = cache.get(options)
        if hit is None:
            props = self._kernel_base.copy()
            props[10] = options.tol
            ints = np.array([options.steps, options.max_iter, 0, 0, 0], dtype=np.int64)
            if len(cache) > 16:
                cache.clear()
            hit = cache[options] = (props, ints)
        return hit[0].copy(), hit[1].copy()


@dataclass(frozen=True)
class PointLoad:
    """A dead point force at arc length ``s`` (m), ``force`` (3,) N in the world frame."""

    s: float
    force: tuple[float, float, float]

    def __post_init__(self) -> None:
        object.__setattr__(self, "s", _finite_scalar("PointLoad.s", self.s))
        object.__setattr__(self, "force", _vector3("PointLoad.force", self.force))


@dataclass(frozen=True)
class PointMoment:
    """A dead point moment at arc length ``s`` (m), ``moment`` (3,) N·m, world frame."""

    s: float
    moment: tuple[float, float, float]

    def __post_init__(self) -> None:
        object.__setattr__(self, "s", _finite_scalar("PointMoment.s", self.s))
        object.__setattr__(self, "moment", _vector3("PointMoment.moment", self.moment))


@dataclass(frozen=True)
class DistributedLoad:
    """A uniform dead force per length (3,) N/m on [start, end] (m), world frame."""

    start: float
    end: float
    force_per_length: tuple[float, float, float]

    def __post_init__(self) -> None:
        a = _finite_scalar("DistributedLoad.start", self.start)
        b = _finite_scalar("DistributedLoad.end", self.end)
        if not b > a:
            raise ValueError(f"DistributedLoad.end ({b}) must be greater than start ({a})")
        object.__setattr__(self, "start", a)
        object.__setattr__(self, "end", b)
        object.__setattr__(self, "force_per_length",
                           _vector3("DistributedLoad.force_per_length",
                                    self.force_per_length))


Load = Union[PointLoad, PointMoment, DistributedLoad]

#: names of each load kind's raw parameters, in the order of the Jacobian columns
PARAMETERS = {
    "point": ("s", "fx", "fy", "fz"),
    "moment": ("s", "mx", "my", "mz"),
    "dist": ("start", "end", "qx", "qy", "qz"),
}
_KIND_OF = {PointLoad: "point", PointMoment: "moment", DistributedLoad: "dist"}


#: the coarsest uniform grid whose curvature error stays below 1 % of a precise
#: instrument's curvature noise (σ = 0.005 1/m: 5e-5 1/m) over the demo's load range
#: (point forces up to 0.45 N at 0.4 L … L, axial compression up to 0.45 of buckling,
#: 3 to 20 gratings; tests/test_grid.py). ``SolverOptions(steps=COARSE_GRID_STEPS)``
#: roughly halves a solve with 20 gratings (21 RK4 steps instead of 41)
COARSE_GRID_STEPS = 20


@dataclass(frozen=True)
class SolverOptions:
    """Discretisation and convergence settings of the rod solve.

    Parameters
    ----------
    steps : int
        Number of uniform RK4 steps over the rod; the stations and the load
        boundaries are added as extra knots, so the step never exceeds L/steps.
        The default 32 gives curvature within ~1e-7 relative for loads up to
        FL²/EI ≈ 5 (see ``tests/test_rod.py::test_convergence_with_step_size``).
        ``COARSE_GRID_STEPS`` (20) keeps the curvature error below 5e-5 1/m (1 % of
        the noise of a precise instrument) over the demo's load range, at about half
        the cost with 20 gratings (``tests/test_grid.py``).
    tol : float
        Shooting tolerance on the tip moment m(L⁺), relative to the loads' moment scale
        max(|straight-rod base moment|, |guess|, EI/L · 1e-3). The curvature error it
        leaves is of the same relative size (1e-9 by default, far below the RK4 error);
        tighter values cost Newton/Broyden iterations near round-off.
    max_iter : int
        Newton iterations per continuation step.
    """

    steps: int = 32
    tol: float = 1e-9
    max_iter: int = 40

    def __post_init__(self) -> None:
        if int(self.steps) != self.steps or self.steps < 1:
            raise ValueError(f"steps must be a positive integer, got {self.steps}")
        _finite_scalar("tol", self.tol, positive=True)
        if int(self.max_iter) != self.max_iter or self.max_iter < 1:
            raise ValueError(f"max_iter must be a positive integer, got {self.max_iter}")


@dataclass(frozen=True)
class LoadStructure:
    """The kinds of a list of loads, in order: e.g. ("point", "dist").

    A batch of load sets shares one structure; its raw parameter vector concatenates
    each load's parameters (see ``PARAMETERS``) in the order of ``kinds``.
    """

    kinds: tuple[str, ...]

    def __post_init__(self) -> None:
        kinds = tuple(self.kinds)
        for k in kinds:
            if k not in PARAMETERS:
                raise ValueError(f"load kind must be one of {sorted(PARAMETERS)}, got {k!r}")
        object.__setattr__(self, "kinds", kinds)

    @classmethod
    def of(cls, loads: Sequence[Load]) -> "LoadStructure":
        """The structure of a list of load objects."""
        try:
            return cls(tuple(_KIND_OF[type(ld)] for ld in loads))
        except KeyError as err:
            raise ValueError(f"loads must be PointLoad, PointMoment or DistributedLoad, "
                             f"got {err.args[0]!r}") from None

    @property
    def n_params(self) -> int:
        return sum(len(PARAMETERS[k]) for k in self.kinds)

    @property
    def names(self) -> tuple[str, ...]:
        """Raw parameter names such as "0.s", "0.fx", "1.start"."""
        return _names_for(self.kinds)

    def params(self, loads: Sequence[Load], _checked: bool = False) -> NDArray[np.float64]:
        """The raw parameter vector (P,) of a list of loads of this structure."""
        if not _checked and LoadStructure.of(loads) != self:
            raise ValueError("loads do not match the structure")
        out = []
        for ld in loads:
            if isinstance(ld, PointLoad):
                out += [ld.s, *ld.force]
            elif isinstance(ld, PointMoment):
                out += [ld.s, *ld.moment]
            else:
                out += [ld.start, ld.end, *ld.force_per_length]
        return np.asarray(out, dtype=float)

    def loads(self, params: ArrayLike) -> list[Load]:
        """Load objects from a raw parameter vector (P,)."""
        p = np.asarray(params, dtype=float)
        if p.shape != (self.n_params,):
            raise ValueError(f"params must have shape ({self.n_params},), got {p.shape}")
        out: list[Load] = []
        i = 0
        for k in self.kinds:
            if k == "point":
                out.append(PointLoad(p[i], p[i + 1:i + 4]))
                i += 4
            elif k == "moment":
                out.append(PointMoment(p[i], p[i + 1:i + 4]))
                i += 4
            else:
                out.append(DistributedLoad(p[i], p[i + 1], p[i + 2:i + 5]))
                i += 5
        return out

    @property
    def _plan(self):
        return _plan_for(self.kinds)

    @property
    def _keeps_order(self) -> bool:
        """Whether the kernel's column order is this structure's (see _is_identity)."""
        return _keeps_order_for(self.kinds)

    def _split(self, params: NDArray[np.float64]):
        """(B, P) raw parameters -> kernel arrays pf (B,Kp,4), pm (B,Km,4), dl (B,Kd,5)
        and the permutation from kernel column order to this structure's order."""
        b = params.shape[0]
        plan, perm, _, _ = self._plan
        arrays = []
        for (count, cols), width in zip(plan, (4, 4, 5)):
            if count:
                arrays.append(np.ascontiguousarray(params[:, cols].reshape(b, count, width)))
            else:
                arrays.append(np.zeros((b, 0, width)))
        return arrays[0], arrays[1], arrays[2], perm


@functools.lru_cache(maxsize=256)
def _names_for(kinds: tuple[str, ...]) -> tuple[str, ...]:
    return tuple(f"{i}.{p}" for i, k in enumerate(kinds) for p in PARAMETERS[k])


@functools.lru_cache(maxsize=256)
def _plan_for(kinds: tuple[str, ...]):
    """Column plan of a structure: kernel arrays <- structure columns, and the
    columns of the locations and distributed-load starts (for the checks)."""
    offs = np.cumsum([0] + [len(PARAMETERS[k]) for k in kinds])
    cols = {"point": [], "moment": [], "dist": []}
    for i, k in enumerate(kinds):
        cols[k].append(np.arange(offs[i], offs[i + 1]))
    plan = []
    for k in ("point", "moment", "dist"):
        plan.append((len(cols[k]), np.concatenate(cols[k]) if cols[k] else None))
    perm = np.concatenate([c for _, c in plan if c is not None]) if kinds \
        else np.zeros(0, dtype=int)
    loc = np.asarray([offs[i] for i, k in enumerate(kinds) if k != "dist"], int)
    starts = np.asarray([offs[i] for i, k in enumerate(kinds) if k == "dist"], int)
    return plan, perm, loc, starts


@functools.lru_cache(maxsize=256)
def _keeps_order_for(kinds: tuple[str, ...]) -> bool:
    return _is_identity(_plan_for(kinds)[1])


def check_stations(rod: Rod, stations: ArrayLike) -> NDArray[np.float64]:
    """Grating stations (M,) in m as a writable C-contiguous float array: non-empty,
    1-D, finite and inside [0, L]; else ValueError."""
    st = np.ascontiguousarray(stations, dtype=float)
    if not st.flags.writeable:
        # numba compiles a separate specialisation for read-only arrays (~10 s)
        st = st.copy()
    if st.ndim != 1 or st.size == 0:
        raise ValueError(f"stations must be a non-empty 1-D array, got shape {st.shape}")
    lo, hi = st.min(), st.max()
    # NaN fails both comparisons, so this also rejects non-finite stations
    if not (lo >= 0.0 and hi <= rod.length):
        if not np.isfinite(st).all():
            raise ValueError("stations must be finite")
        raise ValueError(
            f"stations must lie in [0, L] = [0, {rod.length}], got [{lo}, {hi}]")
    return st


@functools.lru_cache(maxsize=256)
def _bounds_for(kinds: tuple[str, ...], length: float):
    """Raw-parameter bounds (lo, hi), (P,): locations and interval ends in [0, L]."""
    _, _, loc, starts = _plan_for(kinds)
    P = sum(len(PARAMETERS[k]) for k in kinds)
    lo = np.full(P, -np.inf)
    hi = np.full(P, np.inf)
    for cols in (loc, starts, starts + 1):
        lo[cols] = 0.0
        hi[cols] = length
    return lo, hi


def _check_params(rod: Rod, structure: LoadStructure, params: NDArray[np.float64]) -> None:
    # one sum finds NaN/inf (an overflowing sum of finite values is re-checked)
    if not np.isfinite(params.sum()) and not np.isfinite(params).all():
        raise ValueError("load parameters must be finite (NaN or inf found)")
    L = rod.length
    lo, hi = _bounds_for(structure.kinds, L)
    if not ((params >= lo).all() and (params <= hi).all()):
        _, _, loc, starts = structure._plan
        s = params[:, loc]
        if loc.size and (s.min() < 0.0 or s.max() > L):
            bad = s[(s < 0) | (s > L)][0]
            raise ValueError(f"load location s must lie in [0, L] = [0, {L}], got {bad}")
        raise ValueError(f"distributed load interval must lie in [0, L] = [0, {L}]")
    _, _, _, starts = structure._plan
    if starts.size and (params[:, starts + 1] <= params[:, starts]).any():
        raise ValueError("distributed load end must be greater than start")


@dataclass(frozen=True)
class BatchSolution:
    """Solutions of a batch of B load sets at M stations.

    Attributes
    ----------
    positions : (B, M, 3) m, world frame
    rotations : (B, M, 3, 3) columns d1, d2, d3 in world coordinates
    curvature : (B, M, 3) 1/m, body frame
    internal_force, internal_moment : (B, M, 3) N and N·m, world frame
    curvature_jacobian : (B, M, 3, P) or None
        d curvature / d raw load parameters, columns in the structure's order.
    base_moment : (B, 3) N·m, m(0) (a warm start for a nearby solve)
    iterations : (B,) number of rod integrations used
    """

    positions: NDArray[np.float64]
    rotations: NDArray[np.float64]
    curvature: NDArray[np.float64]
    internal_force: NDArray[np.float64]
    internal_moment: NDArray[np.float64]
    curvature_jacobian: NDArray[np.float64] | None
    base_moment: NDArray[np.float64]
    iterations: NDArray[np.int64]


def solve_batch(rod: Rod, structure: LoadStructure, params: ArrayLike,
                stations: ArrayLike, *, jacobian: bool = False,
                options: SolverOptions = SolverOptions(),
                initial_moment: ArrayLike | None = None,
                warm: bool = True, _checked: bool = False,
                _valid_params: bool = False) -> BatchSolution:
    """Solve the rod for B load sets of one structure in one compiled call.

    Parameters
    ----------
    rod : Rod
    structure : LoadStructure
    params : (B, P) or (P,) array_like
        Raw load parameters (see ``LoadStructure``): per point load (s, fx, fy, fz),
        per point moment (s, mx, my, mz), per distributed load (start, end, qx, qy, qz).
    stations : (M,) array_like
        Arc lengths in [0, L] at which the solution is returned, m.
    jacobian : bool
        Also return d curvature / d params (B, M, 3, P).
    options : SolverOptions
    initial_moment : (B, 3) or (3,) array_like, optional
        Guess of the base moment m(0), N·m (e.g. the previous frame's solution): a
        (3,) guess starts the first set, a (B, 3) guess each set. Default: the
        straight-rod moment shrunk by the elastica's moment-arm ratio.
    warm : bool
        Start each set after the first from the first set's solution and shooting
        Jacobian (good for sigma points and nearby multi-starts); ignored with a
        (B, 3) ``initial_moment``.

    Raises
    ------
    ValueError
        Invalid shapes, non-finite values, loads or stations outside [0, L].
    ConvergenceError
        When the shooting iteration fails for any set, naming it.
    """
    return BatchSolution(*_solve_arrays(rod, structure, params, stations, jacobian, options,
                                        initial_moment, warm, _checked, _valid_params))


def _params_2d(structure, params) -> NDArray[np.float64]:
    """Load parameters as a (B, n_params) array ((n_params,) is one set), or ValueError."""
    p = np.asarray(params, dtype=float)
    if p.ndim == 1:
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != structure.n_params:
        raise ValueError(f"params must have shape (B, {structure.n_params}) for structure "
                         f"{structure.kinds}, got {np.shape(params)}")
    return p


def _solve_arrays(rod, structure, params, stations, jacobian, options, initial_moment,
                  warm, _checked, _valid_params=False):
    """solve_batch without the result object: the fields of BatchSolution in order."""
    p = _params_2d(structure, params)
    st = stations if _checked else check_stations(rod, stations)
    if not st.flags.writeable:
        st = st.copy()  # a read-only array would compile a second numba signature
    if not _valid_params:  # a LoadModel's raw() is valid by construction (clipped)
        _check_params(rod, structure, p)
    b = p.shape[0]
    m = st.size
    pf, pm, dl, perm = structure._split(p)
    m0, guess, warm = _initial_moments(initial_moment, b, warm)
    npar = structure.n_params if jacobian else 0
    st_y = np.empty((b, m, 15))
    st_u = np.empty((b, m, 3))
    st_n = np.empty((b, m, 3))
    st_du = np.empty((b, m, 3, max(npar, 1)))  # filled by the kernel when jacobian
    status = np.zeros(b, dtype=np.int64)
    nint = np.zeros(b, dtype=np.int64)
    props, ints = rod._kernel_props(options)
    ints[2] = int(jacobian)
    ints[3] = int(warm)
    ints[4] = int(guess)
    _kernel.solve_batch(props, ints, pf, pm, dl, st, m0, st_y, st_u, st_n, st_du, status,
                        nint)
    _raise_failed(status, b)
    rot = st_y[:, :, 3:12].reshape(b, m, 3, 3).transpose(0, 1, 3, 2)  # columns d_i
    mom = st_y[:, :, 12:15]
    curv = st_u
    jac = None
    if jacobian:
        if npar and structure._keeps_order:
            jac = st_du
        else:
            jac = np.empty((b, m, 3, npar))
            jac[..., perm] = st_du
    return (st_y[:, :, 0:3], rot, curv, st_n, mom, jac, m0, nint)


def _initial_moments(initial_moment, b: int, warm: bool):
    """The kernel's (B, 3) base-moment array, whether it holds a guess, and the warm
    flag: one (3,) guess starts the first set and the warm chain (if on) the rest from
    the first set's solution; a (B, 3) guess starts each set."""
    m0 = np.empty((b, 3))  # a fresh C array: one numba signature, not the caller's
    if initial_moment is None:
        return m0, False, warm
    given = np.asarray(initial_moment, dtype=float)
    if given.shape not in ((3,), (b, 3)):
        raise ValueError(f"initial_moment must have shape (3,) or ({b}, 3), "
                         f"got {given.shape}")
    m0[...] = given
    if not math.isfinite(float(m0.sum())):  # NaN or inf in any entry
        raise ValueError("initial_moment must be finite")
    return m0, True, warm and given.shape == (3,)


def _is_identity(perm: NDArray[np.int64]) -> bool:
    """Whether a column permutation keeps the order (one kind of load, or kinds in the
    kernel's order point, moment, dist)."""
    return bool(perm.size > 0 and perm[0] == 0 and (np.diff(perm) == 1).all())


def _raise_failed(status: NDArray[np.int64], b: int) -> None:
    """ConvergenceError naming the first load set whose solve failed (if any)."""
    if status.any():
        bad = np.flatnonzero(status != _kernel.STATUS_OK)
        why = {_kernel.STATUS_MAXITER: "Newton shooting did not reach the tolerance "
                                       "(even with load continuation)",
               _kernel.STATUS_SINGULAR: "the shooting Jacobian became singular",
               _kernel.STATUS_NONFINITE: "the integration produced non-finite values"}
        raise ConvergenceError(
            f"rod solve failed for load set {bad[0]} of {b}: {why[int(status[bad[0]])]}; "
            f"loads may be beyond the model's range (e.g. a buckling compressive load)")


def solve_sigma_points(rod: Rod, structure: LoadStructure, params: ArrayLike,
                       stations: ArrayLike, *, theta: ArrayLike | None = None,
                       options: SolverOptions = SolverOptions(),
                       initial_moment: ArrayLike | None = None,
                       moment_tol: float = 0.0, _checked: bool = False,
                       _valid_params: bool = False) -> BatchSolution:
    """Solve the sigma points of an unscented transform (set 0 the mean) in one call.

    Cheaper than :func:`solve_batch` for points spread symmetrically about the first
    set: set 0 is solved as ``solve_batch`` solves it; a set equal to it is not solved
    again; a set that is the mirror image of an earlier one about set 0 starts from the
    reflected base moment 2 m0(mean) − m0(mirror), which is exact to second order in
    the spread; every set after the first starts from the mean's shooting Jacobian.

    Parameters
    ----------
    rod, structure, params, stations, options
        As for :func:`solve_batch`; params (B, P), set 0 the mean.
    theta : (B, n) array_like, optional
        The parameters in which the points are symmetric (e.g. a load model's θ, of
        which ``params`` is a smooth function); default ``params``.
    initial_moment : (3,) array_like, optional
        Guess of the mean's base moment m(0), N·m (e.g. the previous frame's).
    moment_tol : float
        Absolute shooting tolerance on the tip moment |m(L⁺)|, N·m, for the sets after
        the first (the larger of it and ``options.tol`` × the moment scale is used;
        the mean always gets ``options.tol``). A residual r leaves a curvature error of
        about |r| / EI; ``MeasurementModel.evaluate_sigma_points`` derives it from the
        curvature noise. 0: ``options.tol`` for every set (the results then equal
        ``solve_batch``'s to that tolerance).

    Returns
    -------
    BatchSolution
        ``curvature_jacobian`` is None.

    Raises
    ------
    ValueError
        Invalid input as for :func:`solve_batch`, or a negative ``moment_tol``.
    ConvergenceError
        When the shooting iteration fails for any set, naming it.
    """
    p = _params_2d(structure, params)
    b = p.shape[0]
    th = p if theta is None else np.asarray(theta, dtype=float)
    if th.ndim != 2 or th.shape[0] != b:
        raise ValueError(f"theta must have shape ({b}, n), got {th.shape}")
    th = np.ascontiguousarray(th)
    if not th.flags.writeable:
        th = th.copy()
    tol_abs = float(moment_tol)
    if not (np.isfinite(tol_abs) and tol_abs >= 0.0):
        raise ValueError(f"moment_tol must be finite and >= 0, got {moment_tol!r}")
    st = stations if _checked else check_stations(rod, stations)
    if not st.flags.writeable:
        st = st.copy()
    if not _valid_params:
        _check_params(rod, structure, p)
    m = st.size
    pf, pm, dl, _ = structure._split(p)
    m0 = np.empty((b, 3))
    guess = initial_moment is not None
    if guess:
        g = np.asarray(initial_moment, dtype=float)
        if g.shape != (3,) or not np.isfinite(g).all():
            raise ValueError(f"initial_moment must be a finite (3,) array, got {g!r}")
        m0[0] = g
    st_y = np.empty((b, m, 15))
    st_u = np.empty((b, m, 3))
    st_n = np.empty((b, m, 3))
    status = np.zeros(b, dtype=np.int64)
    nint = np.zeros(b, dtype=np.int64)
    props, ints = rod._kernel_props(options)
    ints[4] = int(guess)
    _kernel.solve_sigma_batch(props, ints, pf, pm, dl, th, st, m0, tol_abs, st_y, st_u,
                              st_n, status, nint)
    _raise_failed(status, b)
    rot = st_y[:, :, 3:12].reshape(b, m, 3, 3).transpose(0, 1, 3, 2)
    return BatchSolution(st_y[:, :, 0:3], rot, st_u, st_n, st_y[:, :, 12:15], None, m0, nint)


@dataclass(frozen=True)
class RodSolution:
    """The static solution of one load set at the stations.

    Attributes
    ----------
    stations : (M,) m
    positions : (M, 3) m, world frame
    rotations : (M, 3, 3) columns d1, d2, d3 in world coordinates
    curvature : (M, 3) 1/m, body-frame u = (u1, u2, u3)
    internal_force : (M, 3) N, world frame (limit from the base side, s⁻)
    internal_moment : (M, 3) N·m, world frame (s⁻)
    curvature_jacobian : (M, 3, P) or None
        d curvature / d load parameters, columns named by ``parameter_names``.
    parameter_names : tuple of str
        "<load index>.<parameter>", e.g. "0.s", "0.fx", "1.start".
    base_moment : (3,) N·m
    iterations : int
    """

    stations: NDArray[np.float64]
    positions: NDArray[np.float64]
    rotations: NDArray[np.float64]
    curvature: NDArray[np.float64]
    internal_force: NDArray[np.float64]
    internal_moment: NDArray[np.float64]
    curvature_jacobian: NDArray[np.float64] | None
    parameter_names: tuple[str, ...]
    base_moment: NDArray[np.float64]
    iterations: int


def solve_static(rod: Rod, loads: Sequence[Load], stations: ArrayLike, *,
                 jacobian: bool = False, options: SolverOptions = SolverOptions(),
                 initial_moment: ArrayLike | None = None) -> RodSolution:
    """Solve the clamped rod under a list of dead loads.

    Parameters
    ----------
    rod : Rod
    loads : sequence of PointLoad, PointMoment, DistributedLoad
        Dead loads in the world frame; a tip load is a load at s = L.
    stations : (M,) array_like
        Arc lengths in [0, L] at which to report the solution, m.
    jacobian : bool
        Also compute d curvature / d (each load's location and components).
    options : SolverOptions
    initial_moment : (3,) array_like, optional
        Guess of the base moment m(0), N·m (warm start).

    Returns
    -------
    RodSolution

    Raises
    ------
    ValueError
        Bad input (non-finite values, stations or loads outside [0, L], wrong shapes).
    ConvergenceError
        If the solve did not converge.
    """
    structure = LoadStructure.of(loads)
    params = structure.params(loads, _checked=True)
    st = check_stations(rod, stations)
    pos, rot, curv, n, m, jac, m0, nint = _solve_arrays(
        rod, structure, params[None, :], st, jacobian, options, initial_moment, True, True)
    return RodSolution(st, pos[0], rot[0], curv[0], n[0], m[0],
                       None if jac is None else jac[0], structure.names, m0[0], int(nint[0]))
