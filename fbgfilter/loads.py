"""Load parameterisations for estimation: a 1-D parameter vector θ ↔ load objects.

A load model is a list of load blocks, written as a spec string shared by the API and
the CLI: ``"point:1"``, ``"point:2"``, ``"dist:2"``, ``"point:1+dist:1"``, ``"none"``,
and with axial point loads ``"pointz:1"``, ``"point:1+pointz:1"``.

* point load ``p<i>`` (kind ``point``): (s, fx, fy) — location m, transverse force N
  (world frame);
* axial point load ``p<i>`` (kind ``pointz``): (s, fx, fy, fz) — the same with its axial
  force fz, N (world z: along the undeformed rod; fz < 0 pushes the tip towards the
  base, i.e. compresses the rod). ``LoadModel(..., axial=True)`` (and
  ``from_spec(spec, L, axial=True)``) makes every point load axial: ``"point:2"`` with
  ``axial=True`` is ``"pointz:2"``.
* distributed load ``d<i>``: (c, w, fx, fy) — centre m, width m, resultant (total)
  transverse force N (world frame); it acts uniformly on [c − w/2, c + w/2] clipped to
  [0, L], with force per length (fx, fy) / (length of that interval) N/m.

The resultant rather than the force per length is the parameter of a distributed load
because it is what the curvature determines: a patch's curvature signature is that of
a point load of the same resultant at its centre plus a correction of order w², so
(c, fx, fy) are well determined and decorrelated from the weakly determined width,
whereas the force per length q and the width w lie on the ridge q·w = const — a
curved posterior that Gaussian filters and Laplace covariances represent badly.

θ is ordered block by block: the point loads without axial force first, then the axial
point loads, then the distributed loads (the order of the spec's kinds is normalised so
that "dist:1+point:1" equals "point:1+dist:1" and "pointz:1+point:1" equals
"point:1+pointz:1"). Names are "p0.s", "p0.fx", "p0.fy", "p1.s", ..., "p1.fz",
"d0.c", "d0.w", "d0.fx", ... (point loads are numbered across both point kinds).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .rod import DistributedLoad, LoadStructure, PointLoad

__all__ = ["LoadBlock", "LoadModel", "LoadParams", "parse_load_spec", "parse_load_counts"]

#: smallest width of a distributed load, as a fraction of the rod length
MIN_WIDTH_FRACTION = 1e-3


#: the kinds of a load spec string and what they count: (point, axial point, distributed)
SPEC_KINDS = {"point": (1, 0, 0), "pointz": (0, 1, 0), "dist": (0, 0, 1),
              "distributed": (0, 0, 1)}


@functools.lru_cache(maxsize=64)
def _layout(n_point: int, n_dist: int, n_axial: int) -> tuple["LoadBlock", ...]:
    """The blocks of a load model (they do not depend on the rod length; built once per
    layout, as estimators build load models per frame; the blocks are immutable): the
    n_point − n_axial point loads without fz, the n_axial with fz, the distributed
    loads."""
    plain = ("s", "fx", "fy")
    axial = ("s", "fx", "fy", "fz")
    dist = ("c", "w", "fx", "fy")
    out = []
    k = 0
    for i in range(n_point):
        point = axial if i >= n_point - n_axial else plain
        out.append(LoadBlock("point", f"p{i}", np.arange(k, k + len(point)), point))
        k += len(point)
    for j in range(n_dist):
        out.append(LoadBlock("dist", f"d{j}", np.arange(k, k + len(dist)), dist))
        k += len(dist)
    return tuple(out)


def parse_load_spec(spec: str) -> tuple[int, int]:
    """Parse "point:2+dist:1" -> (number of point loads, number of distributed loads);
    axial point loads ("pointz:K") count as point loads (:func:`parse_load_counts`
    tells them apart)."""
    n_plain, n_axial, n_dist = parse_load_counts(spec)
    return n_plain + n_axial, n_dist


def parse_load_counts(spec: str) -> tuple[int, int, int]:
    """Parse "point:1+pointz:1+dist:1" -> (point loads without axial force, axial point
    loads, distributed loads).

    A spec is kinds ``point`` (s, fx, fy), ``pointz`` (s, fx, fy, fz) and ``dist`` (c, w,
    fx, fy), each with an optional count ``:K`` (default 1), joined by ``+``; or
    ``"none"``. Raises ValueError on anything else.
    """
    if not isinstance(spec, str):
        raise ValueError(f"loads spec must be a string like 'point:1', got {spec!r}")
    text = spec.strip().lower()
    if text in ("none", "", "0"):
        return 0, 0, 0
    counts = np.zeros(3, dtype=int)
    for part in text.split("+"):
        kind, _, count = part.strip().partition(":")
        kind = kind.strip()
        try:
            k = int(count) if count else 1
        except ValueError:
            raise ValueError(f"bad load count in spec {spec!r}: {count!r}") from None
        if k < 0:
            raise ValueError(f"load count must be >= 0 in spec {spec!r}")
        if kind not in SPEC_KINDS:
            raise ValueError(f"unknown load kind {kind!r} in spec {spec!r}; use 'point:K', "
                             f"'pointz:K' (point loads with their axial force), 'dist:K', "
                             f"their sum with '+', or 'none'")
        counts += k * np.asarray(SPEC_KINDS[kind])
    return int(counts[0]), int(counts[1]), int(counts[2])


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
        Number of point loads (with and without axial force) and of distributed loads.
    axial : bool
        Every point load has its axial (z) force component in θ (sets ``n_axial`` to
        ``n_point``). After construction: True exactly when there are point loads and
        all of them are axial.
    n_axial : int
        How many of the point loads have their axial force in θ (0..n_point; the last
        ones of the layout, spec kind ``pointz``).
    """

    length: float
    n_point: int = 1
    n_dist: int = 0
    axial: bool = False
    n_axial: int = 0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.length) and self.length > 0):
            raise ValueError(f"length must be positive and finite, got {self.length}")
        if self.n_point < 0 or self.n_dist < 0:
            raise ValueError("n_point and n_dist must be >= 0")
        if not 0 <= self.n_axial <= self.n_point:
            raise ValueError(f"n_axial must be in [0, n_point = {self.n_point}], got "
                             f"{self.n_axial}")
        if self.axial:
            if self.n_axial not in (0, self.n_point):
                raise ValueError(f"axial=True makes every point load axial; n_axial="
                                 f"{self.n_axial} of {self.n_point} contradicts it")
            object.__setattr__(self, "n_axial", int(self.n_point))
        # canonical: equal models compare equal however they were written
        object.__setattr__(self, "axial", bool(self.n_point and self.n_axial == self.n_point))

    @classmethod
    def from_spec(cls, spec: str, length: float, axial: bool = False) -> "LoadModel":
        """Build from a spec string such as "point:1+dist:1" or "point:1+pointz:1"
        (``axial=True``: every point load axial)."""
        n_plain, n_axial, n_dist = parse_load_counts(spec)
        n_point = n_plain + n_axial
        return cls(length=float(length), n_point=n_point, n_dist=n_dist,
                   n_axial=n_point if axial else n_axial)

    # ----------------------------------------------------------------- description
    @property
    def spec(self) -> str:
        """The canonical spec string, e.g. "point:1+pointz:1+dist:1" (round-trips through
        :meth:`from_spec`)."""
        parts = []
        if self.n_plain:
            parts.append(f"point:{self.n_plain}")
        if self.n_axial:
            parts.append(f"pointz:{self.n_axial}")
        if self.n_dist:
            parts.append(f"dist:{self.n_dist}")
        return "+".join(parts) if parts else "none"

    @property
    def n_plain(self) -> int:
        """Point loads without axial force in θ."""
        return self.n_point - self.n_axial

    def with_axial(self, n_axial: int) -> "LoadModel":
        """The same loads with ``n_axial`` of the point loads axial."""
        return LoadModel(self.length, self.n_point, self.n_dist, n_axial=int(n_axial))

    @property
    def n_params(self) -> int:
        return 3 * self.n_point + self.n_axial + 4 * self.n_dist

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
        return _layout(self.n_point, self.n_dist, self.n_axial)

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
        each in the order given — point loads with an fz take the axial blocks first —
        and a missing fz is 0 in an axial block.

        Raises
        ------
        ValueError
            Not n_point point loads and n_dist distributed loads, more point loads with
            fz than axial blocks, or a distributed load without a width.
        """
        points = [p for p in loads if p.kind == "point"]
        dists = [p for p in loads if p.kind == "dist"]
        if len(points) != self.n_point or len(dists) != self.n_dist or \
                len(points) + len(dists) != len(loads):
            raise ValueError(f"{len(points)} point and {len(dists)} distributed loads do "
                             f"not fill the load model {self.spec}")
        with_fz = [p for p in points if p.fz is not None]
        if len(with_fz) > self.n_axial:
            raise ValueError(f"{len(with_fz)} point loads with an axial force fz do not fit "
                             f"the {self.n_axial} axial point loads of {self.spec}")
        if with_fz and self.n_plain:
            # the loads with fz take the axial (last) blocks, the others keep their order
            points = [p for p in points if p.fz is None] + with_fz
        th = np.zeros(self.n_params)
        for b, p in zip(self.point_blocks, points):
            th[b.location] = p.location
            th[b.force] = p.force
            if p.fz is not None:
                th[b.axial] = p.fz
        for b, p in zip(self.dist_blocks, dists):
            if p.width is None:
                raise ValueError("a distributed load needs its width")
            th[b.location] = p.location
            th[b.width] = p.width
            th[b.force] = p.force
        return th

    def sort_order(self, theta: ArrayLike) -> NDArray[np.int64]:
        """Permutation of θ (n,) that sorts the point loads by s (those without and
        those with fz each among themselves) and the distributed loads by c (loads of
        one kind are exchangeable; ties keep their order)."""
        th = np.asarray(theta, dtype=float)
        pts = self.point_blocks
        plain = sorted(pts[: self.n_plain], key=lambda b: th[b.location])
        axial = sorted(pts[self.n_plain:], key=lambda b: th[b.location])
        dists = sorted(self.dist_blocks, key=lambda b: th[b.location])
        blocks = [b.index for b in plain + axial + dists]
        return np.concatenate(blocks) if blocks else np.zeros(0, dtype=np.int64)

    def bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Box bounds (lower, upper), each (n,): locations in [0, L], widths in
        [L·1e-3, L], forces unbounded."""
        L = self.length
        lo = np.full(self.n_params, -np.inf)
        hi = np.full(self.n_params, np.inf)
        for b in self.point_blocks:
            lo[b.location], hi[b.location] = 0.0, L
        for b in self.dist_blocks:
            lo[b.location], hi[b.location] = 0.0, L
            lo[b.width], hi[b.width] = MIN_WIDTH_FRACTION * L, L
        return lo, hi

    def clip(self, theta: ArrayLike) -> NDArray[np.float64]:
        """θ with locations and widths moved into their bounds, (..., n)."""
        lo, hi = self.bounds()
        return np.clip(np.asarray(theta, dtype=float), lo, hi)

    # ----------------------------------------------------------------- mappings
    @functools.cached_property
    def _point_source(self) -> NDArray[np.int64] | None:
        """For a model of point loads only: the θ column of each raw point-force column
        (s, fx, fy, fz per load; -1 where θ has none, e.g. fz without an axial
        component), the map of the fused compiled evaluation; None otherwise."""
        if self.n_dist or not self.n_point:
            return None
        src = np.full(4 * self.n_point, -1, dtype=np.int64)
        for i, b in enumerate(self.point_blocks):
            src[4 * i: 4 * i + len(b.index)] = b.index
        return src  # writable: numba compiles read-only arrays separately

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
        for i, b in enumerate(self.point_blocks):
            r0 = 4 * i
            for c, k in enumerate(b.index):     # (s, fx, fy[, fz]) -> raw (s, fx, fy, fz)
                A[r0 + c, k] = 1.0
            raw_lo[r0], raw_hi[r0] = 0.0, L
        rb = 4 * self.n_point
        for j, b in enumerate(self.dist_blocks):
            t0, r0 = b.location, rb + 5 * j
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
        rb = 4 * self.n_point
        for j, b in enumerate(self.dist_blocks):
            t0, r0 = b.location, rb + 5 * j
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
        inside = ((raw - raw_lo) >= 0.0) & ((raw_hi - raw) >= 0.0)  # ±inf bounds: True
        if inside.all() and (not self.n_dist or (th >= th_lo).all()):
            draw = np.empty(th.shape[:-1] + A.shape)
            draw[...] = A
            return raw, draw
        lead = th.shape[:-1]
        P = self.structure.n_params
        raw = np.zeros(lead + (P,))
        draw = np.zeros(lead + (P, self.n_params))
        L = self.length
        for i, b in enumerate(self.point_blocks):
            t0, r0 = b.location, 4 * i
            s = th[..., t0]
            raw[..., r0] = np.clip(s, 0.0, L)
            draw[..., r0, t0] = ((s >= 0.0) & (s <= L)).astype(float)
            for c, k in enumerate(b.index[1:]):
                raw[..., r0 + 1 + c] = th[..., k]
                draw[..., r0 + 1 + c, k] = 1.0
        rb = 4 * self.n_point
        wmin = MIN_WIDTH_FRACTION * L
        for j, b in enumerate(self.dist_blocks):
            t0, r0 = b.location, rb + 5 * j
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
        """θ (n,) of a list of loads: the point loads fill the point blocks in the order
        given (those without fz first, so list an axial model's axial loads last; a
        block without fz leaves the load's fz out), then the distributed loads."""
        points = [ld for ld in loads if isinstance(ld, PointLoad)]
        dists = [ld for ld in loads if isinstance(ld, DistributedLoad)]
        if len(points) != self.n_point or len(dists) != self.n_dist or \
                len(points) + len(dists) != len(loads):
            raise ValueError(f"loads do not match the load model {self.spec}")
        out: list[float] = []
        for b, p in zip(self.point_blocks, points):
            out += [p.s, *p.force[: len(b.components) - 1]]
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
