"""Plots: every function draws what it says into the Axes it returns.

The data drawn are read back from the matplotlib artists (line data, band polygons, bar
heights) and compared with the numbers they must show: magnitudes and locations from the
load model, ±2σ bands from the delta-method standard deviations, errors against the
truth, and unit conversions (mm, mN).
"""

from __future__ import annotations

import numpy as np
import pytest

matplotlib = pytest.importorskip("matplotlib")
matplotlib.use("Agg")

from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

import fbgfilter as fg  # noqa: E402
from fbgfilter import plot  # noqa: E402

ROD = fg.Rod(length=0.2, diameter=1e-3, youngs_modulus=60e9)
L = ROD.length
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _axes(projection=None):
    fig = Figure()
    FigureCanvasAgg(fig)
    return fig.add_subplot(projection=projection)


def _series(spec="point:1", T=6, seed=0):
    """A synthetic estimate series with known means and (diagonal) covariances."""
    lm = fg.LoadModel.from_spec(spec, L)
    rng = np.random.default_rng(seed)
    n = lm.n_params
    truth = np.zeros((T, n))
    for k, loc in enumerate(lm.location_index()):
        truth[:, loc] = np.linspace(0.05, 0.15, T) + 0.01 * k
    for fi in lm.force_index():
        truth[:, fi] = [0.2, 0.1]
    if lm.n_dist:
        truth[:, lm.location_index()[lm.n_point:] + 1] = 0.04  # widths
    mean = truth + 1e-3 * rng.standard_normal(truth.shape)
    sd = np.full(n, 2e-3)
    cov = np.zeros((T, n, n))
    cov[:, np.arange(n), np.arange(n)] = sd ** 2
    times = np.arange(T) * 0.01
    return fg.EstimateSeries(times, mean, cov, lm.names, lm), truth


# =========================================================================== time series
def test_force_history_draws_magnitude_band_and_truth():
    s, truth = _series("point:2")
    ax = plot.plot_force_history(s, _axes(), truth=truth, label="ukf")
    lines = ax.get_lines()
    # load 0, truth, load 1, truth (drawn once per load, labelled once)
    est = [ln for ln in lines if ln.get_label().startswith("ukf")]
    tru = [ln for ln in lines if ln.get_color() == "k"]
    assert len(est) == 2 and len(tru) == 2
    # the truth is a thin black line drawn over the wider, coloured estimate
    assert tru[0].get_linewidth() < est[0].get_linewidth()
    assert tru[0].get_zorder() > est[0].get_zorder()
    np.testing.assert_allclose(est[0].get_ydata(), s.magnitudes[:, 0])
    np.testing.assert_allclose(est[1].get_ydata(), s.magnitudes[:, 1])
    np.testing.assert_allclose(tru[0].get_ydata(), s.load_model.magnitudes(truth)[0][:, 0])
    np.testing.assert_allclose(est[0].get_xdata(), s.times)
    assert est[0].get_linestyle() != est[1].get_linestyle()  # loads told apart
    # the band spans mean ± 2σ (delta method)
    verts = ax.collections[0].get_paths()[0].vertices
    lo = s.magnitudes[:, 0] - 2 * s.magnitude_std[:, 0]
    hi = s.magnitudes[:, 0] + 2 * s.magnitude_std[:, 0]
    assert verts[:, 1].min() == pytest.approx(lo.min())
    assert verts[:, 1].max() == pytest.approx(hi.max())
    assert ax.get_ylabel() == "force magnitude [N]" and ax.get_ylim()[0] == 0.0


def _legend_labels(ax):
    return [t.get_text() for t in ax.get_legend().get_texts()]


def _drawn_labels(ax):
    """Labels of every line and band drawn with a label (matplotlib's '_' = no label)."""
    return [a.get_label() for a in [*ax.get_lines(), *ax.collections]
            if not a.get_label().startswith("_")]


@pytest.mark.parametrize("error", [False, True])
def test_band_has_its_own_legend_entry_and_the_legend_lists_every_series(error):
    s, truth = _series("point:2")
    ax = _axes()
    for name, color in (("ukf", "C0"), ("smoother", "C1")):
        plot.plot_force_history(s, ax, truth=truth, label=name, color=color, error=error)
    bands = [c for c in ax.collections if "±2σ" in c.get_label()]
    # one labelled band per method (the second load's band is unlabelled)
    assert [b.get_label() for b in bands] == ["ukf ±2σ", "smoother ±2σ"]
    labels = _legend_labels(ax)
    assert sorted(labels) == sorted(_drawn_labels(ax))
    assert {"ukf, load 0", "ukf, load 1", "ukf ±2σ", "smoother ±2σ"} <= set(labels)
    assert ("truth" in labels) is (not error)
    if not error:
        assert labels[-1] == "truth"


def test_unnamed_estimate_is_in_the_legend():
    """The offline example drew a single unnamed series: its legend listed only the truth."""
    s, truth = _series()
    ax = plot.plot_location_history(s, _axes(), truth=truth)
    assert _legend_labels(ax) == ["estimate", "±2σ", "truth"]
    ax = plot.plot_force_history(s, _axes())  # no truth: still a legend
    assert _legend_labels(ax) == ["estimate", "±2σ"]


def test_nan_frames_and_nan_truth_leave_gaps():
    s, truth = _series(T=8)
    mean, cov = np.array(s.mean), np.array(s.cov)
    mean[3] = np.nan  # a dropped frame of a per-frame method
    cov[3] = np.nan
    gappy = fg.EstimateSeries(s.times, mean, cov, s.names, s.load_model)
    truth = truth.copy()
    truth[5] = np.nan  # a frame without truth
    fig = plot.tracking_figure({"snapshot": gappy}, truth=truth)
    force = fig.axes[0]
    est = [ln for ln in force.get_lines() if ln.get_label() == "snapshot"][0]
    assert np.isnan(est.get_ydata()[3]) and np.isfinite(np.delete(est.get_ydata(), 3)).all()
    err = [ln for ln in fig.axes[1].get_lines() if ln.get_label() == "snapshot"][0]
    assert np.isnan(err.get_ydata()[[3, 5]]).all()
    assert np.isfinite(np.delete(err.get_ydata(), [3, 5])).all()
    # the band splits at the gap: two polygons, both finite
    band = [c for c in force.collections if c.get_label() == "snapshot ±2σ"][0]
    assert len(band.get_paths()) == 2
    assert all(np.isfinite(p.vertices).all() for p in band.get_paths())
    fig.canvas.draw()  # renders without error
    all_nan = fg.EstimateSeries(s.times, np.full_like(mean, np.nan), np.full_like(cov, np.nan),
                                s.names, s.load_model)
    plot.tracking_figure(all_nan).canvas.draw()


def test_force_error_in_mN_with_band_around_zero():
    s, truth = _series()
    ax = plot.plot_force_history(s, _axes(), truth=truth, error=True, band=2.0)
    err = 1e3 * (s.magnitudes[:, 0] - s.load_model.magnitudes(truth)[0][:, 0])
    np.testing.assert_allclose(ax.get_lines()[0].get_ydata(), err)
    verts = ax.collections[0].get_paths()[0].vertices
    assert verts[:, 1].max() == pytest.approx(2e3 * s.magnitude_std[:, 0].max())
    assert verts[:, 1].min() == pytest.approx(-2e3 * s.magnitude_std[:, 0].max())
    assert "mN" in ax.get_ylabel()


def test_location_history_in_mm_and_truth_hidden_while_absent():
    s, truth = _series()
    truth = truth.copy()
    truth[2, 1:] = 0.0  # absent at frame 2
    ax = plot.plot_location_history(s, _axes(), truth=truth, band=0.0)
    est, tru = ax.get_lines()
    np.testing.assert_allclose(est.get_ydata(), 1e3 * s.locations[:, 0])
    expected = 1e3 * truth[:, 0]
    expected[2] = np.nan
    np.testing.assert_allclose(tru.get_ydata(), expected)
    assert not ax.collections  # band=0: no band
    assert ax.get_ylim() == pytest.approx((0.0, 1e3 * L))
    # the frame without a true load is shaded and says why, over frame 2 ± half a step
    (span,) = [p for p in ax.patches if p.get_label() == "true load absent"]
    x = span.get_x()
    assert (x, x + span.get_width()) == pytest.approx((0.015, 0.025))
    assert "true load absent" in [t.get_text() for t in ax.get_legend().get_texts()]
    ax = _axes()
    for name in ("a", "b"):
        plot.plot_location_history(s, ax, truth=truth, error=True, label=name)
    err = ax.get_lines()[0].get_ydata()
    assert np.isnan(err[2])
    # no band where the error is undefined; the absent frame shaded once for both series
    band = [c for c in ax.collections if c.get_label() == "a ±2σ"][0]
    assert len(band.get_paths()) == 2  # split at frame 2
    assert [p.get_label() for p in ax.patches].count("true load absent") == 1
    np.testing.assert_allclose(np.delete(err, 2), np.delete(1e3 * (s.locations[:, 0]
                                                                  - truth[:, 0]), 2))


def test_location_band_is_clipped_to_the_rod():
    s, _ = _series()
    cov = np.array(s.cov)
    cov[:, 0, 0] = 1.0  # σ_s = 1 m: the band would leave the rod
    wide = fg.EstimateSeries(s.times, s.mean, cov, s.names, s.load_model)
    ax = plot.plot_location_history(wide, _axes())
    verts = ax.collections[0].get_paths()[0].vertices
    assert verts[:, 1].min() == 0.0 and verts[:, 1].max() == pytest.approx(1e3 * L)


def test_distributed_load_magnitude_is_the_total_force():
    s, truth = _series("dist:1")
    ax = plot.plot_force_history(s, _axes(), band=0.0)
    f = s.mean[:, 2:4]  # the resultant (fx, fy) of θ, N
    np.testing.assert_allclose(ax.get_lines()[0].get_ydata(), np.hypot(f[:, 0], f[:, 1]))


def test_single_load_selection():
    s, truth = _series("point:2")
    ax = plot.plot_force_history(s, _axes(), load=1, band=0.0)
    assert len(ax.get_lines()) == 1
    np.testing.assert_allclose(ax.get_lines()[0].get_ydata(), s.magnitudes[:, 1])


@pytest.mark.parametrize("fn", [plot.plot_force_history, plot.plot_location_history])
def test_time_series_bad_input(fn):
    s, truth = _series()
    with pytest.raises(ValueError, match="truth must have shape"):
        fn(s, _axes(), truth=truth[:, :2])
    with pytest.raises(ValueError, match="needs truth"):
        fn(s, _axes(), error=True)
    with pytest.raises(ValueError, match="band must be >= 0"):
        fn(s, _axes(), band=-1.0)
    with pytest.raises(ValueError, match="load must be an index"):
        fn(s, _axes(), load=1)
    with pytest.raises(ValueError, match="EstimateSeries"):
        fn(truth, _axes())
    none = fg.LoadModel.from_spec("none", L)
    empty = fg.EstimateSeries([0.0], np.zeros((1, 0)), np.zeros((1, 0, 0)), (), none)
    with pytest.raises(ValueError, match="no loads"):
        fn(empty, _axes())


def test_tracking_figure_panels(tmp_path):
    s, truth = _series("point:2")
    fig = plot.tracking_figure({"a": s, "b": s}, truth=truth, title="t")
    assert len(fig.axes) == 4  # values and errors, force and location
    # one legend for the figure: every series, band and the truth drawn in any panel, once
    (legend,) = fig.legends
    labels = [t.get_text() for t in legend.get_texts()]
    drawn = {lab for ax in fig.axes for lab in _drawn_labels(ax)}
    assert sorted(labels) == sorted(drawn)
    assert labels == ["a, load 0", "a ±2σ", "a, load 1", "b, load 0", "b ±2σ", "b, load 1",
                      "truth"]
    assert all(ax.get_legend() is None for ax in fig.axes)
    # σ ≈ 2 mN on forces of ~0.22 N: a ±2σ band 3 % of the axis high, visible
    assert fig.axes[0].get_title() == "force magnitude (±2σ band)"
    # σ ≈ 0.2 mN: a band 0.3 % of the axis high; the value panel says it cannot be seen
    thin = fg.EstimateSeries(s.times, s.mean, 1e-2 * np.asarray(s.cov), s.names,
                             s.load_model)
    title = plot.tracking_figure(thin, truth=truth).axes[0].get_title()
    assert "too thin to see" in title
    assert "estimate − truth" in fig.axes[1].get_title()
    # without a truth the right column shows the bands alone, ±2σ around zero, in mN
    fig2 = plot.tracking_figure(s)
    assert len(fig2.axes) == 4
    verts = fig2.axes[1].collections[0].get_paths()[0].vertices
    assert verts[:, 1].max() == pytest.approx(2e3 * s.magnitude_std[:, 0].max())
    assert verts[:, 1].min() == pytest.approx(-2e3 * s.magnitude_std[:, 0].max())
    assert [t.get_text() for t in fig2.legends[0].get_texts()] == ["estimate, load 0", "±2σ",
                                                                  "estimate, load 1"]
    assert len(plot.tracking_figure(s, band=0.0).axes) == 2  # nothing for a second column
    path = plot.save_figure(fig, tmp_path / "sub" / "track.png")
    assert path.read_bytes()[:8] == PNG_MAGIC
    with pytest.raises(ValueError, match="must not be empty"):
        plot.tracking_figure({})


def test_frame_figure_predicts_the_estimated_curvature():
    stations = np.linspace(0.005, 0.195, 20)
    lm = fg.LoadModel.from_spec("point:1", L)
    theta = np.array([0.12, 0.2, -0.1])
    est = fg.Estimate(theta, np.eye(3) * 1e-8, lm.names, lm)
    measured = fg.solve_static(ROD, lm.loads(theta), stations).curvature[:, :2]
    fig = plot.frame_figure(ROD, stations, measured, est, true_loads=lm.loads(theta))
    ax3, ax2 = fig.axes[:2]
    assert ax3.name == "3d"
    predicted = [ln for ln in ax2.get_lines() if ln.get_label().endswith("estimate")]
    np.testing.assert_allclose(predicted[0].get_ydata(), measured[:, 0], atol=1e-9)
    np.testing.assert_allclose(predicted[1].get_ydata(), measured[:, 1], atol=1e-9)


def test_frame_figure_wording_error_bars_and_labels():
    stations = np.linspace(0.005, 0.195, 20)
    lm = fg.LoadModel.from_spec("point:1", L)
    theta = np.array([0.12, 0.2, -0.1])
    est = fg.Estimate(theta + [0.002, 0.0, 0.0], np.eye(3) * 1e-8, lm.names, lm)
    measured = fg.solve_static(ROD, lm.loads(theta), stations).curvature[:, :2]
    measured[4] = np.nan  # a missing grating
    fig = plot.frame_figure(ROD, stations, measured, est, measured_std=0.02,
                            true_loads=lm.loads(theta))
    ax3, ax2, res = fig.axes
    title = ax2.get_title()
    labels = _legend_labels(ax2)
    # the title's words are the legend's words
    assert "truth" in title and "estimate" in title and "measured" in title
    assert {"u1 truth", "u1 estimate", "u1 measured ±1σ"} <= set(labels)
    assert not any("predicted" in t for t in labels)
    assert "d1" in ax2.get_ylabel() and "d2" in ax2.get_ylabel()
    # the residual panel shows measured − estimate with ±1σ = 0.02 1/m error bars, at a
    # scale where they are visible (each bar ≥ 2 % of the axis span)
    predicted = fg.solve_static(ROD, est.loads, stations).curvature[:, :2]
    bars = [c for c in res.containers if c.get_label() == "u1 measured − estimate ±1σ"][0]
    points, _, (ybars,) = bars.lines
    np.testing.assert_allclose(points.get_ydata(), measured[:, 0] - predicted[:, 0])
    lengths = [seg[1][1] - seg[0][1] for seg in ybars.get_segments() if len(seg) == 2]
    assert len(lengths) == 19 and np.allclose(lengths, 0.04)  # the NaN grating has none
    lo, hi = res.get_ylim()
    assert 0.04 >= 0.02 * (hi - lo)
    assert {"u1 truth − estimate", "u2 measured − estimate ±1σ"} <= set(_legend_labels(res))
    # without a truth the estimate is the solid line; a NaN (dropped) frame is an error
    fig = plot.frame_figure(ROD, stations, measured, est)
    assert {"u1 estimate", "u1 measured"} <= set(_legend_labels(fig.axes[1]))
    dropped = fg.Estimate(np.full(3, np.nan), np.full((3, 3), np.nan), lm.names, lm)
    with pytest.raises(ValueError, match="NaN parameters"):
        plot.frame_figure(ROD, stations, measured, dropped)


def test_3d_tick_labels_leave_the_front_corner_free():
    """x's last and y's first tick labels met at the front corner of the 3-D box."""
    loads = [fg.PointLoad(0.12, (0.3, 0.2, 0.0))]
    dense = fg.solve_static(ROD, loads, np.linspace(0.0, L, 51))
    fig = plot.rod_figure(dense, loads)
    fig.canvas.draw()
    ax3 = fig.axes[0]
    for axis, (lo, hi), corner_high in ((ax3.xaxis, ax3.get_xlim(), True),
                                        (ax3.yaxis, ax3.get_ylim(), False)):
        locs = axis.get_majorticklocs()
        texts = [t.get_text() for t in axis.get_ticklabels()]
        shown = [v for v, t in zip(locs, texts) if t and lo <= v <= hi]
        assert len(shown) >= 2
        near = [abs((hi if corner_high else lo) - v) < 0.15 * (hi - lo) for v in shown]
        assert not any(near)
        assert all(t in ("", f"{v:.2f}".replace("-", "−")) for v, t in zip(locs, texts))


# =========================================================================== comparison
def test_method_comparison_bars():
    ax = plot.plot_method_comparison(["a", "b", "c"], [1.0, np.nan, 3.0], _axes(),
                                     ylabel="force RMSE [mN]")
    bars = ax.patches
    assert [b.get_height() for b in bars] == [1.0, 0.0, 3.0]
    assert [b.get_visible() for b in bars] == [True, False, True]
    assert [t.get_text() for t in ax.texts] == ["1", "n/a", "3"]  # the numbers on the bars
    assert ax.get_yscale() == "linear" and ax.get_ylim()[0] == 0.0
    assert [t.get_text() for t in ax.get_xticklabels()] == ["a", "b", "c"]
    ax = plot.plot_method_comparison(["a", "b"], [10.0, 1000.0], _axes(), log=True)
    assert ax.get_yscale() == "log"
    with pytest.raises(ValueError, match="one entry per method"):
        plot.plot_method_comparison(["a"], [1.0, 2.0], _axes())
    with pytest.raises(ValueError, match="positive"):
        plot.plot_method_comparison(["a"], [0.0], _axes(), log=True)


def test_comparison_figure_units():
    fig = plot.comparison_figure(["ukf", "smoother"], [1e-3, 5e-4], [2e-4, 1e-4],
                                 [1000.0, 400.0])
    force, loc, rate = fig.axes
    assert [b.get_height() for b in force.patches] == pytest.approx([1.0, 0.5])  # mN
    assert [b.get_height() for b in loc.patches] == pytest.approx([0.2, 0.1])    # mm
    assert [b.get_height() for b in rate.patches] == pytest.approx([1000.0, 400.0])
    # speed bars compare as ratios: a linear axis from 0, the rates written on the bars
    assert rate.get_yscale() == "linear" and rate.get_ylim()[0] == 0.0
    assert rate.get_ylim()[1] >= 1000.0
    assert [t.get_text() for t in rate.texts] == ["1000", "400"]
    for ax in (force, loc):
        assert ax.get_yscale() == "linear" and ax.get_ylim()[0] == 0.0
        assert len(ax.texts) == 2


# =========================================================================== static rod
def test_rod_3d_and_curvature_profile():
    loads = [fg.PointLoad(0.12, (0.1, 0.0, 0.0))]
    dense = fg.solve_static(ROD, loads, np.linspace(0.0, L, 51))
    ax = plot.plot_rod_3d(dense, loads, _axes("3d"))
    rod_line = [ln for ln in ax.get_lines() if ln.get_label() == "rod"][0]
    x, y, z = rod_line.get_data_3d()
    np.testing.assert_allclose(np.column_stack([x, y, z]), dense.positions)
    with pytest.raises(ValueError, match="3-D axes"):
        plot.plot_rod_3d(dense, loads, _axes())
    ax = plot.plot_curvature_profile(dense.stations, dense.curvature, _axes())
    np.testing.assert_allclose(ax.get_lines()[1].get_ydata(), dense.curvature[:, 1])
    np.testing.assert_allclose(ax.get_lines()[0].get_xdata(), 1e3 * dense.stations)
