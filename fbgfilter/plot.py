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
:func:`frame_figure`, :func:`plot_load_count` for a changing set of loads), method
comparisons (:func:`plot_method_comparison`, :func:`comparison_figure`) and the shape
with uncertainty (:func:`plot_shape`).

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
    from .shape import Shape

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
    "plot_shape",
    "plot_load_count",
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


#: tick labels within this fraction of the axis span of the 3-D box's front corner are left out
_CORNER = 0.15


def _hide_tick_labels(axis, hide) -> None:
    """Blank the major tick labels of ``axis`` at the values where ``hide(value)`` holds
    (the ticks stay); the other labels are formatted as before."""
    from matplotlib.ticker import Formatter

    base = axis.get_major_formatter()

    class _Blanked(Formatter):
        def __call__(self, x, pos=None):
            return "" if hide(x) else base(x, pos)

        def set_axis(self, ax_):
            super().set_axis(ax_)
            base.set_axis(ax_)

        def set_locs(self, locs):
            base.set_locs(locs)

        def format_data_short(self, value):
            return base.format_data_short(value)

    axis.set_major_formatter(_Blanked())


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
    # the x axis ends and the y axis starts at the front corner of the default view,
    # where their tick labels would collide: leave those out
    span = 2.0 * half
    _hide_tick_labels(ax.xaxis, lambda v: v > centre[0] + half - _CORNER * span)
    _hide_tick_labels(ax.yaxis, lambda v: v < centre[1] - half + _CORNER * span)
    ax.set_xlabel("x [m]", labelpad=10)  # clear of the tick labels
    ax.set_ylabel("y [m]", labelpad=10)
    ax.set_zlabel("z [m]", labelpad=8)
    ax.legend(loc="upper left", fontsize="small")
    return ax


def plot_curvature_profile(stations: ArrayLike, curvature: ArrayLike,
                           ax: "Axes | None" = None, measured: ArrayLike | None = None,
                           predicted: ArrayLike | None = None, *,
                           measured_std: ArrayLike | None = None,
                           predicted_std: ArrayLike | None = None,
                           gratings: ArrayLike | None = None, label: str | None = None,
                           predicted_label: str = "predicted") -> "Axes":
    """Plot the bending curvatures u1 and u2 along the rod.

    u1 is the bending about the body axis d1, u2 about d2 (``docs/conventions.md``);
    the value axis says so.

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
    measured_std, predicted_std : (M, 2) array_like or float, optional
        One standard deviation of ``measured`` (error bars) and ``predicted``
        (shaded band), 1/m.
    gratings : (G,) array_like, optional
        Arc lengths of the gratings, m, marked as faint vertical lines.
    label : str, optional
        What ``curvature`` is (e.g. "truth"): its legend entries read "u1 truth";
        default "u1", "u2".
    predicted_label : str
        What ``predicted`` is: legend entries "u1 <predicted_label>".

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
        ax.plot(smm, u[:, c], color=_COMPONENT_COLORS[c], linewidth=1.8,
                label=f"u{c + 1}" if label is None else f"u{c + 1} {label}")
    if predicted is not None:
        pred = _array(predicted, "predicted", (2,), length=m)
        pstd = None if predicted_std is None else _std(predicted_std, "predicted_std", m)
        for c in range(2):
            ax.plot(smm, pred[:, c], color=_COMPONENT_COLORS[c], linestyle="--",
                    linewidth=1.2, label=f"u{c + 1} {predicted_label}")
            if pstd is not None:
                ax.fill_between(smm, pred[:, c] - pstd[:, c], pred[:, c] + pstd[:, c],
                                color=_COMPONENT_COLORS[c], alpha=0.2, linewidth=0,
                                label=f"u{c + 1} {predicted_label} ±1σ")
    if measured is not None:
        meas = _array(measured, "measured", (2,), length=m)
        mstd = None if measured_std is None else _std(measured_std, "measured_std", m)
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
    ax.set_ylabel(_CURVATURE_LABEL)
    _legend(ax)
    return ax


#: the value axis of every curvature plot (u1, u2 as in docs/conventions.md)
_CURVATURE_LABEL = "bending curvature [1/m]\nu1: about body axis d1, u2: about d2"


def _std(value: ArrayLike, name: str, m: int) -> NDArray[np.float64]:
    """A standard deviation per station and component, (M, 2), from a scalar or (M, 2)."""
    a = _array(value, name)
    if a.ndim == 0:
        return np.full((m, 2), float(a))
    return _array(a, name, (2,), length=m)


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
#: the truth: a thin black line drawn over the (wider, coloured) estimates
_TRUTH_STYLE = dict(color="k", linestyle="-", linewidth=0.9, zorder=4)
#: an estimate: wider than the truth and translucent, so the truth stays visible on it
_ESTIMATE_WIDTH = 2.4
_ESTIMATE_ALPHA = 0.75
#: opacity of the ±band·σ shading
_BAND_ALPHA = 0.25
#: legend label of an estimate drawn without a label
_DEFAULT_LABEL = "estimate"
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


def _band_label(label: str | None, k: int, n_drawn: int) -> str:
    """Legend label of load k's estimate (``label`` defaults to "estimate")."""
    label = _DEFAULT_LABEL if label is None else label
    return label if n_drawn == 1 else f"{label}, load {k}"


def _sigma_label(label: str | None, band: float) -> str:
    """Legend label of a ±band·σ shading: "±2σ", or "ukf ±2σ" for a named estimate."""
    text = f"±{band:g}σ"
    return text if label is None else f"{label} {text}"


def _legend(ax: "Axes") -> None:
    """One legend with every labelled artist (lines, bands), the truth last."""
    handles, labels = ax.get_legend_handles_labels()
    order = sorted(range(len(labels)), key=lambda i: labels[i] == "truth")
    ax.legend([handles[i] for i in order], [labels[i] for i in order], fontsize="small",
              framealpha=0.85)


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
        True θ per frame (same load model), drawn as a thin black line over the wider,
        coloured estimate; NaN rows (no truth for that frame) leave gaps.
    load : int, optional
        Draw only this load (default: every load).
    band : float
        Half-width of the shaded band in standard deviations (delta method,
        ``LoadModel.magnitudes``), clipped at 0 N; 0 draws no band. The band has its own
        legend entry ("±2σ", or "<label> ±2σ").
    label, color : str, optional
        Legend label (default "estimate") and colour of the estimate.
    error : bool
        Draw the error (estimate − truth) in mN with its ±``band``·σ band around zero
        instead of the values (needs ``truth``): errors are usually far smaller than
        the forces, and this shows whether the bands cover them.

    Returns
    -------
    Axes
        Time in s, force magnitude in N (point: |(fx, fy)|; distributed: the resultant
        |(fx, fy)|), with a legend of every series drawn. Frames whose estimate is NaN
        (e.g. dropped by a per-frame method) are gaps.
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
    _value_lines(ax, t, mag, band * sd, ks, band, label, color, true_mag,
                 lower=0.0, upper=np.inf)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("force magnitude [N]")
    ax.set_ylim(bottom=0.0)
    return ax


def plot_location_history(series: "EstimateSeries", ax: "Axes | None" = None, *,
                          truth: ArrayLike | None = None, load: int | None = None,
                          band: float = 2.0, label: str | None = None,
                          color: str | None = None, error: bool = False) -> "Axes":
    """Location of each load (point: s; distributed: centre c) against time, in mm, with a
    ±``band``·σ band (clipped to the rod) and the truth.

    The true location is not drawn while the true load is absent (resultant force below
    0.01 N). Parameters as :func:`plot_force_history`; ``error=True`` draws the
    location error in mm (absent loads left out). Frames where no true load acts are
    shaded grey ("true load absent").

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
        true_mag = lm.magnitudes(tr)[0]
        true_loc = np.where(true_mag >= _MIN_FORCE, tr[:, idx], np.nan)
        # frames where no drawn true load acts: the location is undefined there (and the
        # estimate's arbitrary); a NaN truth row is unknown, not absent
        absent = np.all(true_mag[:, ks] < _MIN_FORCE, axis=1)
    if error:
        if true_loc is None:
            raise ValueError("error=True needs truth")
        _shade_runs(ax, t, absent, "true load absent")
        # no error, and no band, where the location is undefined
        _error_lines(ax, t, 1e3 * (loc - true_loc),
                     np.where(np.isnan(true_loc), np.nan, 1e3 * sd), ks, band, label, color)
        ax.set_ylabel("location error [mm]")
        return ax
    if tr is not None:
        _shade_runs(ax, t, absent, "true load absent")
    _value_lines(ax, t, 1e3 * loc, 1e3 * band * sd, ks, band, label, color,
                 None if true_loc is None else 1e3 * true_loc, lower=0.0, upper=1e3 * L)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("load location s [mm]")
    ax.set_ylim(0.0, 1e3 * L)
    return ax


def _shade_runs(ax: "Axes", t, mask, label: str) -> None:
    """Grey spans over the runs of frames where ``mask`` holds (one legend entry)."""
    mask = np.asarray(mask, dtype=bool)
    if not mask.any() or any(a.get_label() == label for a in ax.patches):
        return  # nothing to shade, or shaded already (several series on one axes)
    edges = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    step = 0.5 * float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    for i, (a, b) in enumerate(zip(starts, ends)):
        ax.axvspan(t[a] - step, t[b] + step, color="0.9", zorder=0, linewidth=0,
                   label=label if i == 0 else None)


def _value_lines(ax: "Axes", t, value, half, ks: list[int], band: float, label, color,
                 truth, *, lower: float, upper: float) -> None:
    """Values (T, K) with their ±half bands (clipped to [lower, upper]) and the truth
    (T, K) or None, in display units; the legend names every series and band."""
    for i, k in enumerate(ks):
        (line,) = ax.plot(t, value[:, k], linewidth=_ESTIMATE_WIDTH, alpha=_ESTIMATE_ALPHA,
                          label=_band_label(label, k, len(ks)), **_style(color, k))
        if band > 0:
            ax.fill_between(t, np.clip(value[:, k] - half[:, k], lower, upper),
                            np.clip(value[:, k] + half[:, k], lower, upper),
                            color=line.get_color(), alpha=_BAND_ALPHA, linewidth=0,
                            label=_sigma_label(label, band) if i == 0 else None)
        if truth is not None:
            ax.plot(t, truth[:, k], label="truth" if i == 0 else None, **_TRUTH_STYLE)
    _legend(ax)


def _error_lines(ax: "Axes", t, err, sd, ks: list[int], band: float, label, color) -> None:
    """Errors (T, K) with ±band·sd bands around zero, in display units."""
    for i, k in enumerate(ks):
        (line,) = ax.plot(t, err[:, k], linewidth=1.0, label=_band_label(label, k, len(ks)),
                          **_style(color, k))
        if band > 0:
            ax.fill_between(t, -band * sd[:, k], band * sd[:, k], color=line.get_color(),
                            alpha=_BAND_ALPHA, linewidth=0,
                            label=_sigma_label(label, band) if i == 0 else None)
    ax.axhline(0.0, color="0.35", linewidth=0.8, zorder=1)
    ax.set_xlabel("time t [s]")
    _legend(ax)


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
        On an Agg canvas (save with :func:`save_figure`). The left column shows the
        values: each estimate as a wide coloured line with its shaded band, the truth
        as a thin black line over it. The bands are usually far narrower than the
        values, so the right column shows them at their own scale: with ``truth`` the
        errors (estimate − truth) with the bands as ±``band``·σ around zero, without it
        the bands alone around zero. A value panel whose bands would be thinner than a
        line says so in its title. With ``band=0`` and no truth there is one column. One
        legend under the panels names every series, band and the truth.
    """
    runs = series if isinstance(series, dict) else {None: series}
    if not runs:
        raise ValueError("series must not be empty")
    with_errors = truth is not None
    two = with_errors or band > 0
    fig = _figure((13.0, 6.5) if two else (9.0, 6.5))
    # the right column (errors or bands at their own scale) is the one to read: wider
    axes = np.atleast_2d(fig.subplots(2, 2 if two else 1, sharex=True,
                                      width_ratios=(1.0, 1.3) if two else None))
    if not two:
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
        elif two:
            ks = list(range(s.load_model.n_loads))
            _spread(axes[0, 1], s.times, 1e3 * band * s.magnitude_std, ks, band, name, color)
            _spread(axes[1, 1], s.times,
                    1e3 * band * s.std[:, s.load_model.location_index()], ks, band, name,
                    color)
    shade = f"±{band:g}σ band" if band > 0 else "no band"
    for ax, what, half in ((axes[0, 0], "force magnitude",
                            [band * s.magnitude_std for s in runs.values()]),
                           (axes[1, 0], "load location",
                            [1e3 * band * s.std[:, s.load_model.location_index()]
                             for s in runs.values()])):
        if band > 0 and _too_narrow(ax, half):
            note = f"{shade} too thin to see: right panel"
        else:
            note = shade
        ax.set_title(f"{what} ({note})", fontsize="medium")
    if with_errors:
        axes[0, 1].set_title(f"force error = estimate − truth ({shade})", fontsize="medium")
        axes[1, 1].set_title(f"location error = estimate − truth ({shade})",
                             fontsize="medium")
    elif two:
        axes[0, 1].set_title(f"force uncertainty: {shade} around the estimate",
                             fontsize="medium")
        axes[1, 1].set_title(f"location uncertainty: {shade} around the estimate",
                             fontsize="medium")
        axes[0, 1].set_ylabel("force magnitude − estimate [mN]")
        axes[1, 1].set_ylabel("location − estimate [mm]")
    for ax in axes[0]:
        ax.set_xlabel("")
    _figure_legend(fig)
    if title:
        fig.suptitle(title)
    return fig


def _figure_legend(fig: "Figure") -> None:
    """Replace the panels' legends by one under the figure: every series, band and marker
    of every panel once, the truth last (the panels share their series and colours)."""
    handles, labels = [], []
    for ax in fig.axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
        if ax.get_legend() is not None:
            ax.get_legend().remove()
    order = sorted(range(len(labels)), key=lambda i: labels[i] == "truth")
    fig.legend([handles[i] for i in order], [labels[i] for i in order],
               loc="outside lower center", ncol=min(len(labels), 8), fontsize="small")


def _spread(ax: "Axes", t, half, ks: list[int], band: float, label, color) -> None:
    """Bands ±half (T, K) around zero (no truth to draw errors against), display units."""
    for i, k in enumerate(ks):
        ax.fill_between(t, -half[:, k], half[:, k], color=color, alpha=_BAND_ALPHA,
                        linewidth=0, label=_sigma_label(label, band) if i == 0 else None)
    ax.axhline(0.0, color="0.35", linewidth=0.8, zorder=1)
    ax.set_xlabel("time t [s]")
    _legend(ax)


def _too_narrow(ax: "Axes", halves: list) -> bool:
    """Whether bands of half-widths ``halves`` (display units) are too thin to see on
    ``ax``: their typical full width is below 1 % of the axis span."""
    finite = [np.asarray(h)[np.isfinite(h)] for h in halves]
    finite = np.concatenate([h.ravel() for h in finite]) if finite else np.zeros(0)
    if finite.size == 0:
        return False
    lo, hi = ax.get_ylim()
    return bool(2.0 * np.median(finite) < 0.01 * (hi - lo))


def frame_figure(rod: "Rod", stations: ArrayLike, measured: ArrayLike,
                 estimate: "Estimate", *, measured_std: ArrayLike | None = None,
                 true_loads: Sequence[Load] | None = None,
                 title: str | None = None) -> "Figure":
    """One frame: the rod bent by the estimated loads (3D, with load arrows), the
    measured curvature against the curvature the estimate predicts, and the residuals.

    The measurement noise is usually far smaller than the curvature, so a third panel
    under the curvature shows the residuals (measured − estimate, with the ±1σ error
    bars of the measurement, and truth − estimate when the truth is given) at a scale
    where the error bars can be seen.

    Parameters
    ----------
    rod : Rod
    stations : (M,) array_like
        Grating arc lengths, m.
    measured : (M, 2) array_like
        Measured curvature (u1, u2) at the gratings, 1/m (NaN for a missing grating).
    estimate : Estimate
        The frame's estimate; its loads are drawn and their curvature predicted.
    measured_std : (M, 2) array_like or float, optional
        One standard deviation of the measurement, 1/m (error bars).
    true_loads : sequence of loads, optional
        The true loads: their curvature is drawn as solid lines, the estimate's dashed
        (without them the estimate's curvature is the solid line).
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
        Axes in order: the 3-D rod, the curvature, the residuals.

    Raises
    ------
    ValueError
        On inconsistent shapes, or an estimate with NaN parameters.
    """
    from .rod import solve_static

    st = _array(stations, "stations")
    meas = _array(measured, "measured", (2,), length=st.size)
    mstd = None if measured_std is None else _std(measured_std, "measured_std", st.size)
    if not np.all(np.isfinite(estimate.mean)):
        raise ValueError("estimate has NaN parameters (a dropped or failed frame): "
                         "draw another frame")
    loads = estimate.loads
    dense_s = np.linspace(0.0, rod.length, 101)
    dense = solve_static(rod, loads, dense_s)
    predicted = solve_static(rod, loads, st).curvature[:, :2]
    fig = _figure((12.5, 6.5))
    # constrained layout does not see the 3-D axis labels: keep the columns apart by hand
    fig.get_layout_engine().set(wspace=0.12)
    grid = fig.add_gridspec(2, 2, height_ratios=(2.2, 1.0), width_ratios=(1.0, 1.1))
    ax3 = fig.add_subplot(grid[:, 0], projection="3d")
    plot_rod_3d(dense, loads, ax=ax3)
    ax3.set_title("rod under the estimated loads (arrows not to scale)", fontsize="medium")
    ax2 = fig.add_subplot(grid[0, 1])
    if true_loads is not None:
        truth = solve_static(rod, list(true_loads), st).curvature[:, :2]
        plot_curvature_profile(st, truth, ax=ax2, measured=meas, measured_std=mstd,
                               predicted=predicted, label="truth",
                               predicted_label="estimate")
        ax2.set_title("curvature at the gratings: truth (solid), estimate (dashed), "
                      "measured (points)", fontsize="medium")
    else:
        truth = None
        plot_curvature_profile(st, predicted, ax=ax2, measured=meas, measured_std=mstd,
                               label="estimate")
        ax2.set_title("curvature at the gratings: estimate (lines), measured (points)",
                      fontsize="medium")
    ax2.set_xlabel("")
    ax2.tick_params(labelbottom=False)
    ax_r = fig.add_subplot(grid[1, 1], sharex=ax2)
    smm = 1e3 * st
    for c in range(2):
        ax_r.errorbar(smm, meas[:, c] - predicted[:, c],
                      yerr=None if mstd is None else mstd[:, c],
                      color=_COMPONENT_COLORS[c], marker="o", markersize=3.5,
                      linestyle="none", capsize=2.5, elinewidth=1.0,
                      label=f"u{c + 1} measured − estimate"
                            + ("" if mstd is None else " ±1σ"))
        if truth is not None:
            ax_r.plot(smm, truth[:, c] - predicted[:, c], color=_COMPONENT_COLORS[c],
                      linewidth=1.5, label=f"u{c + 1} truth − estimate")
    ax_r.axhline(0.0, color="0.6", linewidth=0.8, zorder=0)
    spread = np.abs(meas - predicted) + (0.0 if mstd is None else mstd)
    if truth is not None:
        spread = np.vstack([spread, np.abs(truth - predicted)])
    top = float(np.nanmax(spread, initial=0.0))
    if top > 0:  # room above the points for the legend
        ax_r.set_ylim(-1.1 * top, 2.1 * top)
    ax_r.set_xlabel("arc length s [mm]")
    ax_r.set_ylabel("residual [1/m]")
    ax_r.set_title("residuals, at a scale where the ±1σ error bars show", fontsize="medium")
    ax_r.legend(fontsize="x-small", ncol=2, loc="upper center", framealpha=0.85)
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

    The value axis is linear and starts at 0 (bar heights compare as ratios) unless
    ``log`` is set; every bar carries its value as text.

    Parameters
    ----------
    methods : sequence of str
        Bar labels.
    values : (len(methods),) array_like
        One value per method; NaN draws no bar but the text "n/a" (e.g. no truth to
        score against, or the method failed).
    ax : matplotlib Axes, optional
    ylabel : str
        Axis label, with the unit (e.g. "force RMSE [mN]").
    log : bool
        Logarithmic value axis (for values spanning decades; bar lengths then no
        longer compare as ratios).
    fmt : str
        Format of the value printed on each bar.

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
    ax.bar_label(bars, labels=[fmt.format(value) if np.isfinite(value) else "n/a"
                               for value in v], padding=2, fontsize="small")
    for b, value in zip(bars, v):
        if not np.isfinite(value):
            b.set_visible(False)
    ax.set_xticks(x, names, rotation=30 if len(names) > 4 else 0,
                  ha="right" if len(names) > 4 else "center")
    if log:
        ax.set_yscale("log")
        ax.margins(y=0.15)
    else:
        top = float(np.max(v[np.isfinite(v)], initial=0.0))
        ax.set_ylim(0.0, 1.15 * top if top > 0 else 1.0)  # room for the labels
    ax.set_ylabel(ylabel)
    return ax


def comparison_figure(methods: Sequence[str], force_rmse: ArrayLike,
                      location_rmse: ArrayLike, rate: ArrayLike, *,
                      title: str | None = None) -> "Figure":
    """Three bar charts side by side: force RMSE (mN), location RMSE (mm) and speed
    (frames/s) per method, each on a linear axis from 0 with the values on the bars.

    Parameters
    ----------
    methods : sequence of str
    force_rmse : (K,) N, location_rmse : (K,) m, rate : (K,) frames/s
        NaN where a method was not scored (the bar reads "n/a").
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
    plot_method_comparison(methods, rate, axes[2], ylabel="speed [frames/s]", fmt="{:.0f}")
    axes[0].set_title("force error (lower is better)", fontsize="medium")
    axes[1].set_title("location error (lower is better)", fontsize="medium")
    axes[2].set_title("speed (higher is better)", fontsize="medium")
    if title:
        fig.suptitle(title)
    return fig


# ---------------------------------------------------------------------------
# shape with uncertainty
# ---------------------------------------------------------------------------
#: points around each cross-section of the uncertainty tube / each ellipsoid parallel
_TUBE_POINTS = 24
_TUBE_COLOR = "C0"
_ELLIPSOID_COLOR = "C3"


def _ellipse_ring(centre: NDArray[np.float64], cov: NDArray[np.float64],
                  tangent: NDArray[np.float64], radius: float) -> NDArray[np.float64]:
    """(N, 3) points of the radius-σ ellipse of ``cov`` in the plane normal to ``tangent``
    (the marginal covariance of the position across the rod)."""
    t = tangent / np.linalg.norm(tangent)
    a = np.cross(t, [1.0, 0.0, 0.0] if abs(t[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    B = np.stack([a, np.cross(t, a)], axis=1)                 # (3, 2) basis of the plane
    w, V = np.linalg.eigh(B.T @ cov @ B)
    ang = np.linspace(0.0, 2.0 * np.pi, _TUBE_POINTS)
    circle = np.stack([np.cos(ang), np.sin(ang)])            # (2, N)
    offsets = B @ (V * (radius * np.sqrt(np.maximum(w, 0.0)))) @ circle
    return centre + offsets.T


def plot_shape(shape: "Shape", ax: "Axes | None" = None, *, n_sigma: float = 2.0,
               scale: float = 1.0, truth: ArrayLike | None = None,
               label: str = "estimated centreline") -> "Axes":
    """Draw an estimated shape in 3D: the centreline, a ±n_sigma tube and the tip's 95 %
    ellipsoid.

    The tube's cross-section at each arc length is the n_sigma ellipse of the position
    covariance across the rod (projected on the plane normal to the centreline); the
    ellipsoid is the tip position's 95 % region (χ²₃: 2.80 σ). Positions are drawn in mm
    with equal scaling on the three axes.

    Parameters
    ----------
    shape : Shape
        From :func:`fbgfilter.shape` or ``est.shape(s)``; give dense arc lengths (e.g.
        ``np.linspace(0, L, 41)``) for a smooth tube. The tip ellipsoid is drawn when
        the last arc length is the tip.
    ax : matplotlib Axes with ``projection="3d"``, optional
        Created when None.
    n_sigma : float
        Half-width of the tube in standard deviations.
    scale : float
        Magnification of the uncertainty (tube and ellipsoid) about the mean, for
        uncertainties too small to see at the rod's scale; the legend states it.
    truth : (K, 3) array_like, optional
        True positions at ``shape.s`` (m), drawn as a thin black line.
    label : str
        Legend label of the centreline.

    Returns
    -------
    Axes

    Raises
    ------
    ValueError
        ``ax`` not 3-D, ``n_sigma`` or ``scale`` not positive, ``truth`` of the wrong
        shape.
    """
    from scipy.special import chdtri

    if ax is None:
        ax = _new_axes("3d")
    elif getattr(ax, "name", None) != "3d":
        raise ValueError("ax must be a 3-D axes (created with projection='3d')")
    for name, v in (("n_sigma", n_sigma), ("scale", scale)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive number, got {v!r}")
    mm = 1e3
    pos = np.asarray(shape.positions) * mm
    cov = np.asarray(shape.cov) * (mm * scale) ** 2
    s = np.asarray(shape.s)
    magnified = f" (uncertainty ×{scale:g})" if scale != 1.0 else ""
    L = float(s[-1])
    ax.plot([0.0, 0.0], [0.0, 0.0], [0.0, L * mm], color="0.6", linestyle="--",
            linewidth=1.0, label="undeformed")
    ax.plot(pos[:, 0], pos[:, 1], pos[:, 2], color="k", linewidth=2.0, label=label)
    drawn = [pos, np.array([[0.0, 0.0, 0.0], [0.0, 0.0, L * mm]])]
    if pos.shape[0] >= 2:
        tangents = np.gradient(pos, axis=0)
        rings = np.stack([_ellipse_ring(p, c, t, n_sigma)
                          for p, c, t in zip(pos, cov, tangents)])   # (K, N, 3)
        ax.plot_surface(rings[..., 0], rings[..., 1], rings[..., 2], color=_TUBE_COLOR,
                        alpha=0.25, linewidth=0, shade=False)
        ax.plot([], [], color=_TUBE_COLOR, alpha=0.4, linewidth=6,
                label=f"±{n_sigma:g}σ tube{magnified}")
        drawn.append(rings.reshape(-1, 3))
    if np.all(np.isfinite(cov[-1])):
        r95 = float(np.sqrt(chdtri(3, 0.05)))
        w, V = np.linalg.eigh(cov[-1])
        u, v = np.meshgrid(np.linspace(0, 2 * np.pi, _TUBE_POINTS),
                           np.linspace(0, np.pi, _TUBE_POINTS // 2))
        sphere = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)], -1)
        ell = pos[-1] + sphere @ (V * (r95 * np.sqrt(np.maximum(w, 0.0)))).T
        ax.plot_wireframe(ell[..., 0], ell[..., 1], ell[..., 2], color=_ELLIPSOID_COLOR,
                          linewidth=0.6, alpha=0.8)
        sd = np.sqrt(np.maximum(np.diag(np.asarray(shape.cov)[-1]), 0.0)) * mm
        ax.plot([], [], color=_ELLIPSOID_COLOR, linewidth=1.5,
                label=f"s = {L * mm:.0f} mm: 95 % ellipsoid{magnified}\n"
                      f"σ(x, y, z) = {sd[0]:.2f}, {sd[1]:.2f}, {sd[2]:.2f} mm")
        drawn.append(ell.reshape(-1, 3))
    if truth is not None:
        tr = np.asarray(truth, dtype=float)
        if tr.shape != pos.shape:
            raise ValueError(f"truth must have shape {pos.shape} (positions at shape.s, "
                             f"m), got {tr.shape}")
        tr = tr * mm
        ax.plot(tr[:, 0], tr[:, 1], tr[:, 2], color="k", linewidth=0.8, linestyle=":",
                label="truth")
        drawn.append(tr)
    pts = np.vstack(drawn)
    centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    half = 0.5 * float(np.max(pts.max(axis=0) - pts.min(axis=0))) * 1.05
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1.0, 1.0, 1.0))
    from matplotlib.ticker import MaxNLocator

    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(4))
    ax.set_xlabel("x [mm]", labelpad=8)
    ax.set_ylabel("y [mm]", labelpad=8)
    ax.set_zlabel("z [mm]", labelpad=8)
    ax.legend(loc="upper left", fontsize="small")
    return ax


def plot_load_count(series: "EstimateSeries", ax: "Axes | None" = None, *,
                    truth_count: ArrayLike | None = None) -> "Axes":
    """The number of loads and the probability of each load hypothesis over time (a
    series of ``fg.track(..., loads="auto")``).

    Parameters
    ----------
    series : EstimateSeries
        With ``hypothesis_specs`` and ``hypothesis_probabilities`` (a changing set).
    ax : matplotlib Axes, optional
        Created when None. The probabilities are drawn on it (left axis, 0–1); the
        estimated number of loads as a black step line on a twin axis (right).
    truth_count : (T,) array_like, optional
        The true number of loads per frame, drawn dashed on the count axis.

    Returns
    -------
    Axes
        The probability axes (the count axes is ``ax.count_axes``).
    """
    from .estimate import EstimateSeries

    if not isinstance(series, EstimateSeries) or series.hypothesis_specs is None:
        raise ValueError("series must be an EstimateSeries of a changing set of loads "
                         "(fg.track(..., loads='auto')), with hypothesis probabilities")
    t = series.times
    if ax is None:
        ax = _new_axes()
    prob = series.hypothesis_probabilities
    for h, spec in enumerate(series.hypothesis_specs):
        ax.plot(t, prob[:, h], color=f"C{h}", lw=1.5, label=f"P({spec})")
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("hypothesis probability")
    counts = series.n_loads
    top = int(max(counts.max(), 1))
    twin = ax.twinx()
    twin.step(t, counts, where="mid", color="k", lw=1.2, label="loads (estimate)")
    if truth_count is not None:
        tc = _array(truth_count, "truth_count")
        if tc.shape != t.shape:
            raise ValueError(f"truth_count must have shape {t.shape}, got {tc.shape}")
        twin.step(t, tc, where="mid", color="0.4", lw=1.0, ls="--", label="loads (truth)")
        top = max(top, int(np.nanmax(tc)))
    twin.set_ylim(-0.1, top + 0.6)
    twin.set_yticks(range(0, top + 1))
    twin.set_ylabel("number of loads")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = twin.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize="small", framealpha=0.85, loc="center left")
    ax.count_axes = twin
    return ax
