"""Load parameterisations for estimation: a 1-D parameter vector θ ↔ load objects.

A load model is a list of load blocks, written as a spec string shared by the API and
the CLI: ``"point:1"``, ``"point:2"``, ``"dist:2"``, ``"point:1+dist:1"``, ``"none"``.

* point load ``p<i>``: (s, fx, fy) — location m, transverse force N (world frame);
  with ``axial=True`` also fz.
* distributed load ``d<i>``: (c, w, fx, fy) — centre m, width m, resultant (total)
  transverse force N (world frame); it acts uniformly on [c − w/2, c + w/2] clipped to
  [0, L], with force per length (fx, fy) / (length of that interval) N/m.

The resultant rather than the force per length is the parameter of a distributed load
because it is what the curvature determines: a patch's curvature signature is that of
a point load of the same resultant at its centre plus a correction of order w², so
(c, fx, fy) are well determined and decorrelated from the weakly determined width,
whereas the force per length q and the width w lie on the ridge q·w = const — a
curved posterior that Gaussian filters and Laplace covariances represent badly.

θ is ordered block by block: all point loads first, then all distributed loads
(the order of the spec's kinds is normalised so that "dist:1+point:1" equals
"point:1+dist:1"). Names are "p0.s", "p0.fx", "p0.fy", "d0.c", "d0.w", "d0.fx", ...
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .rod import DistributedLoad, LoadStructure, PointLoad

__all__ = ["LoadBlock", "LoadModel", "LoadParams", "parse_load_spec"]

#: smallest width of a distributed load, as a fraction of the rod length
MIN_WIDTH_FRACTION = 1e-3


@functools.lru_cache(maxsize=64)
def _layout(n_point: int, n_dist: int, axial: bool) -> tuple["LoadBlock", ...]:
    """The blocks of a load model (they do not depend on the rod length; built once per
    layout, as estimators build load models per frame; the blocks are immutable)."""
    point = ("s", "fx", "fy", "fz") if axial else ("s", "fx", "fy")
    dist = ("c", "w", "fx", "fy")
    out = []
    k = 0
    for i in range(n_point):
        out.append(LoadBlock("point", f"p{i}", np.arange(k, k + len(point)), point))
        k += len(point)
    for j in range(n_dist):
        out.append(LoadBlock("dist", f"d{j}", np.arange(k, k + len(dist)), dist))
        k += len(dist)
    return tuple(out)


def parse_load_spec(spec: str) -> tuple[int, int]:
    """Parse "point:2+dist:1" -> (number of point loads, number of distributed loads)."""
    if not isinstance(spec, str):
        raise ValueError(f"loads spec must be a string like 'point:1', got {spec!r}")
    text = spec.strip().lower()
    if text in ("none", "", "0"):
        return 0, 0
    n_point = n_dist = 0
    for part in text.split("+"):
        kind, _, count = part.strip().partition(":")
        kind = kind.strip()
        try:
            k = int(count) if count else 1
        except ValueError:
            raise ValueError(f"bad load count in spec {spec!r}: {count!r}") from None
        if k < 0:
            raise ValueError(f"load count must be >= 0 in spec {spec!r}")
        if kind == "point":
            n_point += k
        elif kind in ("dist", "distributed"):
            n_dist += k
        else:
            raise ValueError(f"unknown load kind {kind!r} in spec {spec!r}; "
                             f"use 'point:K', 'dist:K', their sum with '+', or 'none'")
    return n_point, n_dist


@dataclass(frozen=True, eq=False)
class LoadBlock:
    """Where one load's parameters sit in θ (a view of the layout; owned by LoadModel).

    Attributes
    ----------
    kind : {"point", "dist"}
    label : str
        "p<i>" or "d<j>", the prefix of the load's θ names.
    index : (width,) int array
        θ indices of the block, in the order of ``components``.
    components : tuple of str
        ("s", "fx", "fy"[, "fz"]) for a point load, ("c", "w", "fx", "fy") for a
        distributed load.
    """

    kind: str
    label: str
    index: NDArray[np.int64]
    components: tuple[str, ...]

    def __post_init__(self) -> None:
        idx = np.asarray(self.index, dtype=np.int64).copy()
        idx.setflags(write=False)
        object.__setattr__(self, "index", idx)

    @property
    def slice(self) -> slice:
        """The block as a slice of θ."""
        return slice(int(self.index[0]), int(self.index[-1]) + 1)

    def of(self, component: str) -> int:
        """θ index of one component ("s", "c", "w", "fx", "fy", "fz")."""
        try:
            return int(self.index[self.components.index(component)])
        except ValueError:
            raise KeyError(f"load {self.label} ({self.kind}) has no component "
                           f"{component!r}; it has {self.components}") from None

    @property
    def location(self) -> int:
        """θ index of the location (a point load's s, a distributed load's centre c)."""
        return int(self.index[0])

    @property
    def force(self) -> NDArray[np.int64]:
        """θ indices of the transverse force (fx, fy) (a distributed load's resultant)."""
        return np.array([self.of("fx"), self.of("fy")], dtype=np.int64)

    @property
    def width(self) -> int | None:
        """θ index of a distributed load's width, None for a point load."""
        return self.of("w") if "w" in self.components else None

    @property
    def axial(self) -> int | None:
        """θ index of a point load's axial force fz, None without one."""
        return self.of("fz") if "fz" in self.components else None

    @property
    def forces(self) -> NDArray[np.int64]:
        """θ indices of every force component: (fx, fy) and a point load's fz."""
        fz = self.axial
        return self.force if fz is None else np.append(self.force, fz)


@dataclass(frozen=True, eq=False)
class LoadParams:
    """One load's entries of θ by meaning, for code that moves loads between load
    models (:meth:`LoadModel.split`, :meth:`LoadModel.join`).

    Attributes
    ----------
    kind : {"point", "dist"}
    location : float
        A point load's s or a distributed load's centre c, m.
    force : (2,) array
        Transverse force (fx, fy) (a distributed load's resultant), N.
    width : float or None
        A distributed load's width w, m (None for a point load).
    fz : float or None
        A point load's axial force, N (None: not in θ; 0 when joined into an axial
        model).
    """

    kind: str
    location: float
    force: NDArray[np.float64]
    width: float | None = None
    fz: float | None = None


@dataclass(frozen=True)
class LoadModel:
    """A parameterisation of K point loads and J distributed loads on a rod.

    Parameters
    ----------
    length : float
        Rod length L, m (bounds of the locations).
    n_point, n_dist : int
        Number of point and distributed loads.
    axial : bool
        Include the axial (z) force component of point loads in θ.
    """

    length: float
    n_point: int = 1
    n_dist: int = 0
    axial: bool = False

    def __post_init__(self) -> None:
        if not (np.isfinite(self.length) and self.length > 0):
            raise ValueError(f"length must be positive and finite, got {self.length}")
        if self.n_point < 0 or self.n_dist < 0:
            raise ValueError("n_point and n_dist must be >= 0")

    @classmethod
    def from_spec(cls, spec: str, length: float, axial: bool = False) -> "LoadModel":
        """Build from a spec string such as "point:1+dist:1"."""
        n_point, n_dist = parse_load_spec(spec)
        return cls(length=float(length), n_point=n_point, n_dist=n_dist, axial=axial)

    # ----------------------------------------------------------------- description
    @property
    def spec(self) -> str:
        parts = []
        if self.n_point:
            parts.append(f"point:{self.n_point}")
        if self.n_dist:
            parts.append(f"dist:{self.n_dist}")
        return "+".join(parts) if parts else "none"

    @property
    def point_width(self) -> int:
        return 4 if self.axial else 3

    @property
    def n_params(self) -> int:
        return self.point_width * self.n_point + 4 * self.n_dist

    @property
    def n_loads(self) -> int:
        return self.n_point + self.n_dist

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(f"{b.label}.{c}" for b in self.blocks for c in b.components)

    @property
    def units(self) -> tuple[str, ...]:
        unit = {"s": "m", "fx": "N", "fy": "N", "fz": "N", "c": "m", "w": "m"}
        return tuple(unit[n.split(".")[1]] for n in self.names)

    @property
    def structure(self) -> LoadStructure:
        """Raw rod-solver structure of these loads."""
        return LoadStructure(("point",) * self.n_point + ("dist",) * self.n_dist)

    @property
    def blocks(self) -> tuple[LoadBlock, ...]:
        """The θ layout: one :class:`LoadBlock` per load, point loads first, then
        distributed loads. Every other module asks this instead of computing indices."""
        return _layout(self.n_point, self.n_dist, self.axial)

    @property
    def point_blocks(self) -> tuple[LoadBlock, ...]:
        """The point loads' blocks, (n_point,)."""
        return self.blocks[: self.n_point]

    @property
    def dist_blocks(self) -> tuple[LoadBlock, ...]:
        """The distributed loads' blocks, (n_dist,)."""
        return self.blocks[self.n_point:]

    def index(self, name: str) -> int:
        """θ index of a parameter name such as "p0.fx" or "d1.w"."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no parameter {name!r} in {self.spec} (names "
                           f"{self.names})") from None

    def location_index(self) -> NDArray[np.int64]:
        """Indices of each load's location parameter (s or c), (K,)."""
        return np.asarray([b.location for b in self.blocks], dtype=np.int64)

    def force_index(self) -> list[NDArray[np.int64]]:
        """For each load, the indices of its transverse force (a distributed load's
        resultant)."""
        return [b.force for b in self.blocks]

    def width_index(self) -> NDArray[np.int64]:
        """Indices of the distributed loads' widths, (n_dist,)."""
        return np.asarray([b.width for b in self.dist_blocks], dtype=np.int64)

    def split(self, theta: ArrayLike) -> tuple[LoadParams, ...]:
        """θ (n,) as one :class:`LoadParams` per load, in the order of ``blocks``."""
        th = np.asarray(theta, dtype=float)
        if th.shape != (self.n_params,):
            raise ValueError(f"theta must have shape ({self.n_params},) for {self.spec}, "
                             f"got {th.shape}")
        out = []
        for b in self.blocks:
            out.append(LoadParams(
                b.kind, float(th[b.location]), th[b.force].copy(),
                width=None if b.width is None else float(th[b.width]),
                fz=None if b.axial is None else float(th[b.axial])))
        return tuple(out)

    def join(self, loads: Sequence[LoadParams]) -> NDArray[np.float64]:
        """θ (n,) from one :class:`LoadParams` per load (the inverse of :meth:`split`):
        point loads fill the point blocks and distributed loads the distributed blocks,
        each in the order given; a missing fz is 0 in an axial model.

        Raises
        ------
        ValueError
            Not n_point point loads and n_dist distributed loads, a point load with
            fz for a model without it, or a distributed load without a width.
        """
        points = [p for p in loads if p.kind == "point"]
        dists = [p for p in loads if p.kind == "dist"]
        if len(points) != self.n_point or len(dists) != self.n_dist or \
                len(points) + len(dists) != len(loads):
            raise ValueError(f"{len(points)} point and {len(dists)} distributed loads do "
                             f"not fill the load model {self.spec}")
        th = np.zeros(self.n_params)
        for b, p in zip(self.point_blocks, points):
            th[b.location] = p.location
            th[b.force] = p.force
            if p.fz is not None:
                if b.axial is None:
                    raise ValueError(f"{self.spec} has no axial force (axial=False)")
                th[b.axial] = p.fz
        for b, p in zip(self.dist_blocks, dists):
            if p.width is None:
                raise ValueError("a distributed load needs its width")
            th[b.location] = p.location
            th[b.width] = p.width
            th[b.force] = p.force
        return th

    def sort_order(self, theta: ArrayLike) -> NDArray[np.int64]:
        """Permutation of θ (n,) that sorts the point loads by s and the distributed
        loads by c (loads of one kind are exchangeable; ties keep their order)."""
        th = np.asarray(theta, dtype=float)
        points = sorted(self.point_blocks, key=lambda b: th[b.location])
        dists = sorted(self.dist_blocks, key=lambda b: th[b.location])
        blocks = [b.index for b in points + dists]
        return np.concatenate(blocks) if blocks else np.zeros(0, dtype=np.int64)

    def bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Box bounds (lower, upper), each (n,): locations in [0, L], widths in
        [L·1e-3, L], forces unbounded."""
        L = self.length
        lo = np.full(self.n_params, -np.inf)
        hi = np.full(self.n_params, np.inf)
        pw = self.point_width
        for i in range(self.n_point):
            lo[pw * i], hi[pw * i] = 0.0, L
        base = pw * self.n_point
        for j in range(self.n_dist):
            lo[base + 4 * j], hi[base + 4 * j] = 0.0, L
            lo[base + 4 * j + 1], hi[base + 4 * j + 1] = MIN_WIDTH_FRACTION * L, L
        return lo, hi

    def clip(self, theta: ArrayLike) -> NDArray[np.float64]:
        """θ with locations and widths moved into their bounds, (..., n)."""
        lo, hi = self.bounds()
        return np.clip(np.asarray(theta, dtype=float), lo, hi)

    # ----------------------------------------------------------------- mappings
    @functools.cached_property
    def _linear_map(self):
        """θ -> raw as a matrix A (P, n) where no bound is active (with each distributed
        load's resultant in its force-per-length slots, divided by the interval length
        afterwards), and the bounds on θ (widths) and on raw (locations, interval ends)
        within which that holds."""
        P = self.structure.n_params
        A = np.zeros((P, self.n_params))
        th_lo = np.full(self.n_params, -np.inf)
        raw_lo = np.full(P, -np.inf)
        raw_hi = np.full(P, np.inf)
        L = self.length
        pw = self.point_width
        for i in range(self.n_point):
            t0, r0 = pw * i, 4 * i
            A[r0, t0] = 1.0
            for c in range(pw - 1):
                A[r0 + 1 + c, t0 + 1 + c] = 1.0
            raw_lo[r0], raw_hi[r0] = 0.0, L
        tb, rb = pw * self.n_point, 4 * self.n_point
        for j in range(self.n_dist):
            t0, r0 = tb + 4 * j, rb + 5 * j
            A[r0, t0], A[r0, t0 + 1] = 1.0, -0.5
            A[r0 + 1, t0], A[r0 + 1, t0 + 1] = 1.0, 0.5
            A[r0 + 2, t0 + 2] = A[r0 + 3, t0 + 3] = 1.0
            th_lo[t0 + 1] = MIN_WIDTH_FRACTION * L
            raw_lo[r0], raw_hi[r0 + 1] = 0.0, L
        for arr in (A, th_lo, raw_lo, raw_hi):
            arr.setflags(write=False)
        return A, th_lo, raw_lo, raw_hi

    def raw(self, theta: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Raw rod-solver parameters and their derivative.

        Parameters
        ----------
        theta : (..., n) array_like

        Returns
        -------
        raw : (..., P) rod parameters in the order of ``structure``
        draw : (..., P, n) d raw / d θ (exact; its location and width entries are
            piecewise constant because of clipping)
        """
        th = np.asarray(theta, dtype=float)
        if th.shape[-1] != self.n_params:
            raise ValueError(f"theta must have {self.n_params} entries ({self.spec}), "
                             f"got shape {th.shape}")
        if not np.isfinite(th).all():
            raise ValueError("theta must be finite (NaN or inf found)")
        raw, draw = self._raw_with_resultants(th)
        # distributed loads: force per length = resultant / length of the applied interval
        pw = self.point_width
        tb, rb = pw * self.n_point, 4 * self.n_point
        for j in range(self.n_dist):
            t0, r0 = tb + 4 * j, rb + 5 * j
            length = raw[..., r0 + 1] - raw[..., r0]
            dlength = draw[..., r0 + 1, :] - draw[..., r0, :]
            for c in (2, 3):
                f = th[..., t0 + c]
                raw[..., r0 + c] = f / length
                draw[..., r0 + c, :] = -(f / length ** 2)[..., None] * dlength
                draw[..., r0 + c, t0 + c] = 1.0 / length
        return raw, draw

    def _raw_with_resultants(self, th: NDArray[np.float64]
                             ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`raw` with each distributed load's resultant still in its force-per-
        length slots."""
        # fast path (the common case): nothing to clip, so the map is linear
        A, th_lo, raw_lo, raw_hi = self._linear_map
        raw = th @ A.T
        if (th >= th_lo).all() and (raw >= raw_lo).all() and (raw <= raw_hi).all():
            return raw, np.broadcast_to(A, th.shape[:-1] + A.shape).copy()
        lead = th.shape[:-1]
        P = self.structure.n_params
        raw = np.zeros(lead + (P,))
        draw = np.zeros(lead + (P, self.n_params))
        L = self.length
        pw = self.point_width
        for i in range(self.n_point):
            t0, r0 = pw * i, 4 * i
            s = th[..., t0]
            raw[..., r0] = np.clip(s, 0.0, L)
            draw[..., r0, t0] = ((s >= 0.0) & (s <= L)).astype(float)
            for c in range(pw - 1):
                raw[..., r0 + 1 + c] = th[..., t0 + 1 + c]
                draw[..., r0 + 1 + c, t0 + 1 + c] = 1.0
        tb, rb = pw * self.n_point, 4 * self.n_point
        wmin = MIN_WIDTH_FRACTION * L
        for j in range(self.n_dist):
            t0, r0 = tb + 4 * j, rb + 5 * j
            c = th[..., t0]
            w = np.maximum(th[..., t0 + 1], wmin)
            # a value a rounding step outside a bound keeps its derivative (eps)
            eps = 1e-12 * L
            dw = (th[..., t0 + 1] >= wmin - eps).astype(float)
            a = c - 0.5 * w
            b = c + 0.5 * w
            # keep a minimal interval on the rod when clipped
            a_c = np.clip(a, 0.0, L - wmin)
            b_c = np.clip(b, a_c + wmin, L)
            in_a = ((a >= -eps) & (a <= L - wmin + eps)).astype(float)
            in_b = ((b >= a_c + wmin - eps) & (b <= L + eps)).astype(float)
            raw[..., r0] = a_c
            raw[..., r0 + 1] = b_c
            draw[..., r0, t0] = in_a
            draw[..., r0, t0 + 1] = -0.5 * dw * in_a
            draw[..., r0 + 1, t0] = in_b
            draw[..., r0 + 1, t0 + 1] = 0.5 * dw * in_b
            raw[..., r0 + 2] = th[..., t0 + 2]
            raw[..., r0 + 3] = th[..., t0 + 3]
            draw[..., r0 + 2, t0 + 2] = 1.0
            draw[..., r0 + 3, t0 + 3] = 1.0
        return raw, draw

    def loads(self, theta: ArrayLike) -> list:
        """Load objects (PointLoad, DistributedLoad) at θ (n,)."""
        th = np.asarray(theta, dtype=float)
        if th.shape != (self.n_params,):
            raise ValueError(f"theta must have shape ({self.n_params},), got {th.shape}")
        raw, _ = self.raw(th)
        return self.structure.loads(raw)

    def theta(self, loads: Sequence) -> NDArray[np.float64]:
        """θ (n,) of a list of loads: point loads first, then distributed loads."""
        points = [ld for ld in loads if isinstance(ld, PointLoad)]
        dists = [ld for ld in loads if isinstance(ld, DistributedLoad)]
        if len(points) != self.n_point or len(dists) != self.n_dist or \
                len(points) + len(dists) != len(loads):
            raise ValueError(f"loads do not match the load model {self.spec}")
        out: list[float] = []
        for p in points:
            out += [p.s, *p.force[: self.point_width - 1]]
        for d in dists:
            w = d.end - d.start
            out += [0.5 * (d.start + d.end), w, d.force_per_length[0] * w,
                    d.force_per_length[1] * w]
        return np.asarray(out, dtype=float)

    # ----------------------------------------------------------------- summaries
    def magnitudes(self, theta: ArrayLike, cov: ArrayLike | None = None
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Each load's force magnitude and its standard deviation (delta method).

        Point loads: |(fx, fy)| in N. Distributed loads: the resultant |(fx, fy)| in N
        (the total force the rod model applies, also when the interval is clipped).

        Parameters
        ----------
        theta : (..., n)
        cov : (..., n, n), optional

        Returns
        -------
        magnitude, std : (..., K) each (std is NaN without ``cov``)
        """
        th = np.asarray(theta, dtype=float)
        lead = th.shape[:-1]
        K = self.n_loads
        mag = np.zeros(lead + (K,))
        grad = np.zeros(lead + (K, self.n_params))
        fidx = self.force_index()
        for k in range(K):
            f = th[..., fidx[k]]
            norm = np.sqrt(np.sum(f ** 2, axis=-1))
            safe = np.where(norm > 0, norm, 1.0)[..., None]
            unit = np.where(norm[..., None] > 0, f / safe, 0.0)
            mag[..., k] = norm
            grad[..., k, fidx[k]] = unit
        if cov is None:
            return mag, np.full_like(mag, np.nan)
        c = np.asarray(cov, dtype=float)
        var = np.einsum("...ki,...ij,...kj->...k", grad, c, grad)
        return mag, np.sqrt(np.maximum(var, 0.0))
