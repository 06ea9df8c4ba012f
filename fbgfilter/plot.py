"""Plots of rod solutions and curvature profiles (matplotlib).

Every plotting function draws into a matplotlib ``Axes`` passed as ``ax`` (a new one
is created with :mod:`matplotlib.pyplot` when ``ax`` is None) and returns that ``Axes``.
Nothing here calls ``plt.show()``. :func:`rod_figure` builds a complete figure on an
Agg canvas without touching pyplot's global state, for scripts and the command line;
:func:`save_figure` writes it.

This module imports matplotlib; ``import fbgfilter`` does not import this module.
Sections: static rod (:func:`plot_rod_3d`, :func:`plot_curvature_profile`), figures
(:func:`rod_figure`, :func:`save_figure`), estimates over time
(:func:`plot_force_history`, :func:`plot_location_history`, :func:`tracking_figure`,
:func:`frame_figure`) and method comparisons (:func:`plot_method_comparison`,
:func:`comparison_figure`).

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

    from .estimate import Estimate, EstimateSeries
    from .rod import Rod

__all__ = [
    "plot_rod_3d",
    "plot_curvature_profile",
    "rod_figure",
    "save_figure",
    "plot_force_history",
    "plot_location_history",
    "plot_method_comparison",
    "tracking_figure",
    "comparison_figure",
    "frame_figure",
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


# ---------------------------------------------------------------------------
# estimates over time
# ---------------------------------------------------------------------------
#: loads whose true force is below this (N) are absent: their true location is not drawn
_MIN_FORCE = 0.01
_TRUTH_STYLE = dict(color="k", linestyle="--", linewidth=1.0, zorder=3)
#: line style of load k (the colour tells the method)
_LOAD_STYLES = ("-", ":", "-.", (0, (5, 1, 1, 1, 1, 1)))


def _style(color: str | None, k: int) -> dict:
    style = {"linestyle": _LOAD_STYLES[k % len(_LOAD_STYLES)]}
    if color is not None:
        style["color"] = color
    return style


def _figure(figsize: tuple[float, float]) -> "Figure":
    """A constrained-layout figure on an Agg canvas (no pyplot state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _check_series(series: "EstimateSeries") -> None:
    from .estimate import EstimateSeries

    if not isinstance(series, EstimateSeries):
        raise ValueError(f"series must be an EstimateSeries, got {type(series).__name__}")
    if series.load_model.n_loads == 0:
        raise ValueError("series has no loads to plot (load model 'none')")


def _truth(series: "EstimateSeries", truth: ArrayLike | None) -> NDArray[np.float64] | None:
    if truth is None:
        return None
    tr = _array(truth, "truth")
    n = series.load_model.n_params
    if tr.shape != (len(series), n):
        raise ValueError(f"truth must have shape ({len(series)}, {n}) (θ of "
                         f"{series.load_model.spec} per frame), got {tr.shape}")
    return tr


def _loads_to_draw(series: "EstimateSeries", load: int | None) -> list[int]:
    K = series.load_model.n_loads
    if load is None:
        return list(range(K))
    if isinstance(load, bool) or int(load) != load or not (0 <= load < K):
        raise ValueError(f"load must be an index in [0, {K}), got {load!r}")
    return [int(load)]


def _band_label(label: str | None, k: int, n_drawn: int) -> str | None:
    if label is None:
        return None
    return label if n_drawn == 1 else f"{label}, load {k}"


def plot_force_history(series: "EstimateSeries", ax: "Axes | None" = None, *,
                       truth: ArrayLike | None = None, load: int | None = None,
                       band: float = 2.0, label: str | None = None,
                       color: str | None = None, error: bool = False) -> "Axes":
    """Force magnitude of each load against time, with a ±``band``·σ band and the truth.

    Parameters
    ----------
    series : EstimateSeries
    ax : matplotlib Axes, optional
        Created when None.
    truth : (T, n) array_like, optional
        True θ per frame (same load model), drawn dashed black.
    load : int, optional
        Draw only this load (default: every load).
    band : float
        Half-width of the shaded band in standard deviations (delta method,
        ``LoadModel.magnitudes``), clipped at 0 N; 0 draws no band.
    label, color : str, optional
        Legend label and colour of the estimate.
    error : bool
        Draw the error (estimate − truth) in mN with its ±``band``·σ band around zero
        instead of the values (needs ``truth``): errors are usually far smaller than
        the forces, and this shows whether the bands cover them.

    Returns
    -------
    Axes
        Time in s, force magnitude in N (point: |(fx, fy)|; distributed: the resultant |(fx, fy)|).
    """
    _check_series(series)
    tr = _truth(series, truth)
    if not (np.isfinite(band) and band >= 0):
        raise ValueError(f"band must be >= 0 (standard deviations), got {band}")
    if ax is None:
        ax = _new_axes()
    lm = series.load_model
    t = series.times
    mag, sd = series.magnitudes, series.magnitude_std
    true_mag = None if tr is None else lm.magnitudes(tr)[0]
    ks = _loads_to_draw(series, load)
    if error:
        if true_mag is None:
            raise ValueError("error=True needs truth")
        _error_lines(ax, t, 1e3 * (mag - true_mag), 1e3 * sd, ks, band, label, color)
        ax.set_ylabel("force magnitude error [mN]")
        return ax
    for i, k in enumerate(ks):
        (line,) = ax.plot(t, mag[:, k], linewidth=1.4, label=_band_label(label, k, len(ks)),
                          **_style(color, k))
        if band > 0:
            ax.fill_between(t, np.maximum(mag[:, k] - band * sd[:, k], 0.0),
                            mag[:, k] + band * sd[:, k], color=line.get_color(), alpha=0.25,
                            linewidth=0)
        if true_mag is not None:
            ax.plot(t, true_mag[:, k], label="truth" if i == 0 else None, **_TRUTH_STYLE)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("force magnitude [N]")
    ax.set_ylim(bottom=0.0)
    if label is not None or true_mag is not None:
        ax.legend(fontsize="small")
    return ax


def plot_location_history(series: "EstimateSeries", ax: "Axes | None" = None, *,
                          truth: ArrayLike | None = None, load: int | None = None,
                          band: float = 2.0, label: str | None = None,
                          color: str | None = None, error: bool = False) -> "Axes":
    """Location of each load (point: s; distributed: centre c) against time, in mm, with a
    ±``band``·σ band (clipped to the rod) and the truth.

    The true location is not drawn while the true load is absent (resultant force below
    0.01 N). Parameters as :func:`plot_force_history`; ``error=True`` draws the
    location error in mm (absent loads left out).

    Returns
    -------
    Axes
        Time in s, arc length in mm (0 = clamped base, L = tip).
    """
    _check_series(series)
    tr = _truth(series, truth)
    if not (np.isfinite(band) and band >= 0):
        raise ValueError(f"band must be >= 0 (standard deviations), got {band}")
    if ax is None:
        ax = _new_axes()
    lm = series.load_model
    L = lm.length
    t = series.times
    idx = lm.location_index()
    loc, sd = series.mean[:, idx], series.std[:, idx]
    ks = _loads_to_draw(series, load)
    true_loc = None
    if tr is not None:
        true_loc = np.where(lm.magnitudes(tr)[0] >= _MIN_FORCE, tr[:, idx], np.nan)
    if error:
        if true_loc is None:
            raise ValueError("error=True needs truth")
        _error_lines(ax, t, 1e3 * (loc - true_loc), 1e3 * sd, ks, band, label, color)
        ax.set_ylabel("location error [mm]")
        return ax
    for i, k in enumerate(ks):
        (line,) = ax.plot(t, 1e3 * loc[:, k], linewidth=1.4,
                          label=_band_label(label, k, len(ks)), **_style(color, k))
        if band > 0:
            ax.fill_between(t, 1e3 * np.clip(loc[:, k] - band * sd[:, k], 0.0, L),
                            1e3 * np.clip(loc[:, k] + band * sd[:, k], 0.0, L),
                            color=line.get_color(), alpha=0.25, linewidth=0)
        if true_loc is not None:
            ax.plot(t, 1e3 * true_loc[:, k], label="truth" if i == 0 else None,
                    **_TRUTH_STYLE)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("load location s [mm]")
    ax.set_ylim(0.0, 1e3 * L)
    if label is not None or true_loc is not None:
        ax.legend(fontsize="small")
    return ax


def _error_lines(ax: "Axes", t, err, sd, ks: list[int], band: float, label, color) -> None:
    """Errors (T, K) with ±band·sd bands around zero, in display units."""
    for k in ks:
        (line,) = ax.plot(t, err[:, k], linewidth=1.0, label=_band_label(label, k, len(ks)),
                          **_style(color, k))
        if band > 0:
            ax.fill_between(t, -band * sd[:, k], band * sd[:, k], color=line.get_color(),
                            alpha=0.2, linewidth=0)
    ax.axhline(0.0, color="k", linewidth=0.8)
    ax.set_xlabel("time t [s]")
    if label is not None:
        ax.legend(fontsize="small")


def tracking_figure(series: "EstimateSeries | dict[str, EstimateSeries]", *,
                    truth: ArrayLike | None = None, band: float = 2.0,
                    title: str | None = None) -> "Figure":
    """Force magnitude (top) and location (bottom) against time for one or several
    estimate series of the same recording, with ±``band``·σ bands and the truth.

    Parameters
    ----------
    series : EstimateSeries or dict of name -> EstimateSeries
        Several series are overlaid, one colour each, labelled by name.
    truth : (T, n) array_like, optional
        True θ per frame (of the series' load model).
    band : float
        Band half-width in standard deviations.
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
        On an Agg canvas (save with :func:`save_figure`). With ``truth`` a second column
        shows the errors (estimate − truth) with their bands.
    """
    runs = series if isinstance(series, dict) else {None: series}
    if not runs:
        raise ValueError("series must not be empty")
    with_errors = truth is not None
    fig = _figure((13.0, 6.0) if with_errors else (9.0, 6.0))
    axes = np.atleast_2d(fig.subplots(2, 2 if with_errors else 1, sharex=True))
    if not with_errors:
        axes = axes.T
    for i, (name, s) in enumerate(runs.items()):
        color = f"C{i}"
        plot_force_history(s, axes[0, 0], truth=truth if i == 0 else None, band=band,
                           label=name, color=color)
        plot_location_history(s, axes[1, 0], truth=truth if i == 0 else None, band=band,
                              label=name, color=color)
        if with_errors:
            plot_force_history(s, axes[0, 1], truth=truth, band=band, label=name,
                               color=color, error=True)
            plot_location_history(s, axes[1, 1], truth=truth, band=band, label=name,
                                  color=color, error=True)
    shade = f"±{band:g}σ bands" if band > 0 else "no bands"
    axes[0, 0].set_title(f"force magnitude ({shade})", fontsize="medium")
    axes[1, 0].set_title("load location along the rod", fontsize="medium")
    if with_errors:
        axes[0, 1].set_title(f"force error ({shade})", fontsize="medium")
        axes[1, 1].set_title(f"location error ({shade})", fontsize="medium")
    for ax in axes[0]:
        ax.set_xlabel("")
    if title:
        fig.suptitle(title)
    return fig


def frame_figure(rod: "Rod", stations: ArrayLike, measured: ArrayLike,
                 estimate: "Estimate", *, measured_std: ArrayLike | None = None,
                 true_loads: Sequence[Load] | None = None,
                 title: str | None = None) -> "Figure":
    """One frame: the rod bent by the estimated loads (3D, with load arrows) and the
    measured curvature against the curvature the estimate predicts.

    Parameters
    ----------
    rod : Rod
    stations : (M,) array_like
        Grating arc lengths, m.
    measured : (M, 2) array_like
        Measured curvature (u1, u2) at the gratings, 1/m (NaN for a missing grating).
    estimate : Estimate
        The frame's estimate; its loads are drawn and their curvature predicted.
    measured_std : (M, 2) array_like, optional
        One standard deviation of the measurement, 1/m (error bars).
    true_loads : sequence of loads, optional
        The true loads: their curvature is drawn as solid lines (else the estimate's
        dense curvature is).
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    from .rod import solve_static

    st = _array(stations, "stations")
    loads = estimate.loads
    dense_s = np.linspace(0.0, rod.length, 101)
    dense = solve_static(rod, loads, dense_s)
    predicted = solve_static(rod, loads, st).curvature[:, :2]
    fig = _figure((11.0, 5.0))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    plot_rod_3d(dense, loads, ax=ax3)
    ax3.set_title("rod under the estimated loads (arrows not to scale)", fontsize="medium")
    ax2 = fig.add_subplot(1, 2, 2)
    if true_loads is not None:
        line = solve_static(rod, list(true_loads), st).curvature
        ax2.set_title("curvature: truth (solid), estimate (dashed), measured (points)",
                      fontsize="medium")
    else:
        line = predicted
        ax2.set_title("curvature: estimate (lines), measured (points)", fontsize="medium")
    plot_curvature_profile(st, line, ax=ax2, measured=measured, measured_std=measured_std,
                           predicted=predicted if true_loads is not None else None)
    if title:
        fig.suptitle(title)
    return fig


# ---------------------------------------------------------------------------
# method comparison
# ---------------------------------------------------------------------------
def plot_method_comparison(methods: Sequence[str], values: ArrayLike,
                           ax: "Axes | None" = None, *, ylabel: str = "",
                           log: bool = False, fmt: str = "{:.3g}") -> "Axes":
    """A bar chart of one figure of merit per method (e.g. force RMSE, frames/s).

    Parameters
    ----------
    methods : sequence of str
        Bar labels.
    values : (len(methods),) array_like
        One value per method; NaN draws no bar (e.g. no truth to score against).
    ax : matplotlib Axes, optional
    ylabel : str
        Axis label, with the unit (e.g. "force RMSE [mN]").
    log : bool
        Logarithmic value axis (for rates spanning decades).
    fmt : str
        Format of the value printed above each bar.

    Returns
    -------
    Axes
    """
    names = [str(m) for m in methods]
    v = _array(values, "values")
    if v.shape != (len(names),):
        raise ValueError(f"values must have one entry per method ({len(names)}), "
                         f"got shape {v.shape}")
    if log and np.any(v[np.isfinite(v)] <= 0):
        raise ValueError("log=True needs positive values")
    if ax is None:
        ax = _new_axes()
    x = np.arange(len(names))
    shown = np.where(np.isfinite(v), v, 0.0)
    bars = ax.bar(x, shown, color=[f"C{i}" for i in range(len(names))])
    for b, value in zip(bars, v):
        if np.isfinite(value):
            ax.annotate(fmt.format(value), (b.get_x() + 0.5 * b.get_width(), b.get_height()),
                        ha="center", va="bottom", fontsize="small", xytext=(0, 2),
                        textcoords="offset points")
        else:
            b.set_visible(False)
    ax.set_xticks(x, names, rotation=30 if len(names) > 4 else 0)
    if log:
        ax.set_yscale("log")
    ax.set_ylabel(ylabel)
    ax.margins(y=0.15)
    return ax


def comparison_figure(methods: Sequence[str], force_rmse: ArrayLike,
                      location_rmse: ArrayLike, rate: ArrayLike, *,
                      title: str | None = None) -> "Figure":
    """Three bar charts side by side: force RMSE (mN), location RMSE (mm) and speed
    (frames/s, log scale) per method.

    Parameters
    ----------
    methods : sequence of str
    force_rmse : (K,) N, location_rmse : (K,) m, rate : (K,) frames/s
        NaN where a method was not scored.
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = _figure((12.0, 4.0))
    axes = fig.subplots(1, 3)
    plot_method_comparison(methods, 1e3 * _array(force_rmse, "force_rmse"), axes[0],
                           ylabel="force RMSE [mN]")
    plot_method_comparison(methods, 1e3 * _array(location_rmse, "location_rmse"), axes[1],
                           ylabel="location RMSE [mm]")
    plot_method_comparison(methods, rate, axes[2], ylabel="speed [frames/s]", log=True,
                           fmt="{:.0f}")
    axes[0].set_title("force error", fontsize="medium")
    axes[1].set_title("location error", fontsize="medium")
    axes[2].set_title("speed", fontsize="medium")
    if title:
        fig.suptitle(title)
    return fig
