"""Plots of rod solutions and curvature profiles (matplotlib).

Every plotting function draws into a matplotlib ``Axes`` passed as ``ax`` (a new one
is created with :mod:`matplotlib.pyplot` when ``ax`` is None) and returns that ``Axes``.
Nothing here calls ``plt.show()``. :func:`rod_figure` builds a complete figure on an
Agg canvas without touching pyplot's global state, for scripts and the command line;
:func:`save_figure` writes it.

This module imports matplotlib; ``import fbgfilter`` does not import this module.
Sections: static rod (:func:`plot_rod_3d`, :func:`plot_curvature_profile`), figures
(:func:`rod_figure`, :func:`save_figure`). Time-series plots of estimates belong in a
section of their own below.

Conventions (``docs/conventions.md``): SI units in the data; the plots show arc length
in mm and curvature in 1/m. The base is clamped at the world origin and the undeformed
rod lies along +z.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .rod import DistributedLoad, Load, PointLoad, PointMoment, RodSolution

if TYPE_CHECKING:  # pragma: no cover - typing only
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "plot_rod_3d",
    "plot_curvature_profile",
    "rod_figure",
    "save_figure",
]

#: colours of u1 and u2 in every curvature plot
_COMPONENT_COLORS = ("C0", "C1")
_FORCE_COLOR = "C3"
_DIST_COLOR = "C2"
_MOMENT_COLOR = "C4"
#: longest arrow of each load kind, as a fraction of the rod length
_ARROW_FRACTION = 0.3
_DIST_ARROW_FRACTION = 0.15
#: spacing of the small arrows of a distributed load, as a fraction of the rod length
_DIST_ARROW_SPACING = 0.025


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------
def _new_axes(projection: str | None = None) -> "Axes":
    import matplotlib.pyplot as plt

    fig = plt.figure()
    return fig.add_subplot(projection=projection)


def _array(value: ArrayLike, name: str, shape_tail: tuple[int, ...] | None = None,
           length: int | None = None) -> NDArray[np.float64]:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a numeric array, got {value!r}") from None
    if length is not None and (a.ndim == 0 or a.shape[0] != length):
        raise ValueError(f"{name} must have {length} rows (one per station), got shape {a.shape}")
    if shape_tail is not None and a.shape[1:] != shape_tail:
        raise ValueError(f"{name} must have shape (M, {', '.join(map(str, shape_tail))}), "
                         f"got {a.shape}")
    return a


def _point_at(solution: RodSolution, s: float) -> NDArray[np.float64]:
    """Centreline position at arc length s (m), linear between the solution's stations."""
    st = solution.stations
    return np.array([np.interp(s, st, solution.positions[:, c]) for c in range(3)])


def _arrows(ax: "Axes", heads: NDArray[np.float64], vectors: NDArray[np.float64],
            color: str, label: str, linestyle: str = "solid") -> None:
    """Arrows ending at ``heads`` (K, 3) with the given (K, 3) display vectors."""
    tails = heads - vectors
    ax.quiver(tails[:, 0], tails[:, 1], tails[:, 2], vectors[:, 0], vectors[:, 1],
              vectors[:, 2], color=color, arrow_length_ratio=0.25, linewidth=1.5,
              linestyle=linestyle, label=label)


def _scaled(vectors: NDArray[np.float64], length: float) -> NDArray[np.float64]:
    """Scale (K, 3) vectors so that the longest has the given length."""
    big = float(np.max(np.linalg.norm(vectors, axis=1), initial=0.0))
    return vectors * (length / big) if big > 0.0 else vectors


# ---------------------------------------------------------------------------
# static rod
# ---------------------------------------------------------------------------
def plot_rod_3d(solution_dense: RodSolution, loads: Sequence[Load] = (),
                ax: "Axes | None" = None, *, show_undeformed: bool = True,
                show_shadow: bool = True) -> "Axes":
    """Draw the bent centreline in 3D with arrows for the loads.

    Arrows point along the world-frame load vectors and end at the point of
    application (a force pushes on the rod where its head is). A distributed load is
    drawn as several small arrows over its interval; a point moment as a dashed
    arrow along its axis. Arrow lengths are display lengths, normalised per load kind
    (the largest point force, the largest distributed load and the largest moment
    each get a fixed fraction of the rod length); they are not to scale between kinds.

    Parameters
    ----------
    solution_dense : RodSolution
        A solution at enough stations to draw a smooth curve (e.g. 101 stations on
        [0, L]); load positions are interpolated between its stations.
    loads : sequence of PointLoad, PointMoment, DistributedLoad
        The loads the solution was computed for.
    ax : matplotlib Axes with ``projection="3d"``, optional
        Created when None.
    show_undeformed : bool
        Also draw the straight rod (along +z) as a dashed grey line.
    show_shadow : bool
        Also draw the centreline's projection on the floor of the box (an x-y view
        that makes the direction of the deflection easy to read).

    Returns
    -------
    Axes
        ``ax``, with axes labelled in m and equal scaling.

    Raises
    ------
    ValueError
        If ``ax`` is not a 3-D axes or a load is not a known load type.
    """
    if ax is None:
        ax = _new_axes("3d")
    elif getattr(ax, "name", None) != "3d":
        raise ValueError("ax must be a 3-D axes (created with projection='3d')")
    pos = solution_dense.positions
    length = float(solution_dense.stations[-1] - solution_dense.stations[0])
    if show_undeformed:
        s = solution_dense.stations
        ax.plot(np.zeros_like(s), np.zeros_like(s), s, color="0.6", linestyle="--",
                linewidth=1.0, label="undeformed")
    ax.plot(pos[:, 0], pos[:, 1], pos[:, 2], color="k", linewidth=2.5, label="rod")
    ax.scatter([pos[0, 0]], [pos[0, 1]], [pos[0, 2]], color="k", marker="s", s=30)

    points = [ld for ld in loads if isinstance(ld, PointLoad)]
    moments = [ld for ld in loads if isinstance(ld, PointMoment)]
    dists = [ld for ld in loads if isinstance(ld, DistributedLoad)]
    if len(points) + len(moments) + len(dists) != len(loads):
        raise ValueError("loads must be PointLoad, PointMoment or DistributedLoad objects")
    drawn = [pos]
    if points:
        heads = np.array([_point_at(solution_dense, ld.s) for ld in points])
        vec = _scaled(np.array([ld.force for ld in points]), _ARROW_FRACTION * length)
        _arrows(ax, heads, vec, _FORCE_COLOR, "point force")
        drawn.append(heads - vec)
    if dists:
        heads_list, vec_list = [], []
        for ld in dists:
            n = max(3, int(np.ceil((ld.end - ld.start) / (_DIST_ARROW_SPACING * length))) + 1)
            for s in np.linspace(ld.start, ld.end, n):
                heads_list.append(_point_at(solution_dense, s))
                vec_list.append(ld.force_per_length)
        heads = np.array(heads_list)
        vec = _scaled(np.array(vec_list), _DIST_ARROW_FRACTION * length)
        _arrows(ax, heads, vec, _DIST_COLOR, "distributed force")
        drawn.append(heads - vec)
    if moments:
        heads = np.array([_point_at(solution_dense, ld.s) for ld in moments])
        vec = _scaled(np.array([ld.moment for ld in moments]), _ARROW_FRACTION * length)
        _arrows(ax, heads + vec, vec, _MOMENT_COLOR, "point moment", linestyle="dashed")
        drawn.append(heads + vec)

    # equal scaling: a cube around everything drawn
    pts = np.vstack(drawn + [np.zeros((1, 3))])
    centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    half = 0.5 * float(np.max(pts.max(axis=0) - pts.min(axis=0))) * 1.05
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1.0, 1.0, 1.0))
    if show_shadow:
        floor = np.full(pos.shape[0], centre[2] - half)
        ax.plot(pos[:, 0], pos[:, 1], floor, color="0.55", linewidth=1.2,
                label="projection on x-y")
        ax.scatter([0.0], [0.0], [floor[0]], color="0.55", marker="+", s=30)
    from matplotlib.ticker import MaxNLocator

    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(4))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]", labelpad=8)
    ax.legend(loc="upper left", fontsize="small")
    return ax


def plot_curvature_profile(stations: ArrayLike, curvature: ArrayLike,
                           ax: "Axes | None" = None, measured: ArrayLike | None = None,
                           predicted: ArrayLike | None = None, *,
                           measured_std: ArrayLike | None = None,
                           predicted_std: ArrayLike | None = None,
                           gratings: ArrayLike | None = None) -> "Axes":
    """Plot the bending curvatures u1 and u2 along the rod.

    Parameters
    ----------
    stations : (M,) array_like
        Arc lengths, m (shown in mm).
    curvature : (M, 2) or (M, 3) array_like
        Body-frame curvature (u1, u2[, u3]) at ``stations``, 1/m; the twist is not
        plotted. Drawn as solid lines.
    ax : matplotlib Axes, optional
        Created when None.
    measured : (M, 2) array_like, optional
        Measured curvature at ``stations``, 1/m, drawn as points.
    predicted : (M, 2) array_like, optional
        Model prediction at ``stations`` (e.g. from an estimate), 1/m, drawn dashed.
    measured_std, predicted_std : (M, 2) array_like, optional
        One standard deviation of ``measured`` (error bars) and ``predicted``
        (shaded band), 1/m.
    gratings : (G,) array_like, optional
        Arc lengths of the gratings, m, marked as faint vertical lines.

    Returns
    -------
    Axes

    Raises
    ------
    ValueError
        On inconsistent shapes, or a standard deviation without its values.
    """
    s = _array(stations, "stations")
    if s.ndim != 1 or s.size == 0:
        raise ValueError(f"stations must be a non-empty 1-D array, got shape {s.shape}")
    m = s.size
    u = _array(curvature, "curvature", length=m)
    if u.ndim != 2 or u.shape[1] not in (2, 3):
        raise ValueError(f"curvature must have shape ({m}, 2) or ({m}, 3), got {u.shape}")
    if measured_std is not None and measured is None:
        raise ValueError("measured_std given without measured")
    if predicted_std is not None and predicted is None:
        raise ValueError("predicted_std given without predicted")
    if ax is None:
        ax = _new_axes()
    smm = 1e3 * s
    for c in range(2):
        ax.plot(smm, u[:, c], color=_COMPONENT_COLORS[c], linewidth=1.8, label=f"u{c + 1}")
    if predicted is not None:
        pred = _array(predicted, "predicted", (2,), length=m)
        pstd = None if predicted_std is None else _array(predicted_std, "predicted_std",
                                                         (2,), length=m)
        for c in range(2):
            ax.plot(smm, pred[:, c], color=_COMPONENT_COLORS[c], linestyle="--",
                    linewidth=1.2, label=f"u{c + 1} predicted")
            if pstd is not None:
                ax.fill_between(smm, pred[:, c] - pstd[:, c], pred[:, c] + pstd[:, c],
                                color=_COMPONENT_COLORS[c], alpha=0.2, linewidth=0)
    if measured is not None:
        meas = _array(measured, "measured", (2,), length=m)
        mstd = None if measured_std is None else _array(measured_std, "measured_std",
                                                        (2,), length=m)
        for c in range(2):
            ax.errorbar(smm, meas[:, c], yerr=None if mstd is None else mstd[:, c],
                        color=_COMPONENT_COLORS[c], marker="o", markersize=3.5,
                        linestyle="none", capsize=2,
                        label=f"u{c + 1} measured" + ("" if mstd is None else " ±1σ"))
    if gratings is not None:
        g = _array(gratings, "gratings")
        if g.ndim != 1:
            raise ValueError(f"gratings must be a 1-D array, got shape {g.shape}")
        ax.vlines(1e3 * g, 0.0, 1.0, transform=ax.get_xaxis_transform(), colors="0.85",
                  linewidth=0.8, linestyles="dotted", zorder=0, label="gratings")
    ax.axhline(0.0, color="0.8", linewidth=0.8, zorder=0)
    ax.set_xlabel("arc length s [mm]")
    ax.set_ylabel("curvature [1/m]")
    ax.legend(fontsize="small")
    return ax


# ---------------------------------------------------------------------------
# figures
# ---------------------------------------------------------------------------
def rod_figure(solution_dense: RodSolution, loads: Sequence[Load] = (), *,
               gratings: ArrayLike | None = None, title: str | None = None) -> "Figure":
    """Two panels: the bent rod in 3D with its loads, and its curvature profile.

    The figure lives on an Agg canvas and is not registered with pyplot, so it
    needs no display and is freed when no longer referenced.

    Parameters
    ----------
    solution_dense : RodSolution
        Solution at many stations (the curvature profile is drawn at them).
    loads : sequence of loads
    gratings : (G,) array_like, optional
        Grating arc lengths, m, marked on the profile.
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11.0, 5.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    plot_rod_3d(solution_dense, loads, ax=ax3)
    ax3.set_title("bent rod and loads (arrows not to scale)", fontsize="medium")
    ax2 = fig.add_subplot(1, 2, 2)
    plot_curvature_profile(solution_dense.stations, solution_dense.curvature, ax=ax2,
                           gratings=gratings)
    ax2.set_title("body-frame curvature", fontsize="medium")
    if title:
        fig.suptitle(title)
    return fig


def save_figure(fig: "Figure", path: str | Path, dpi: int = 120) -> Path:
    """Write ``fig`` to ``path`` (format from the suffix, e.g. .png), creating folders.

    Returns
    -------
    Path
        The path written.

    Raises
    ------
    OSError
        If the file cannot be written.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=dpi)
    return p
