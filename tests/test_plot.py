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
    tru = [ln for ln in lines if ln.get_linestyle() == "--"]
    assert len(est) == 2 and len(tru) == 2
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
    ax = plot.plot_location_history(s, _axes(), truth=truth, error=True)
    err = ax.get_lines()[0].get_ydata()
    assert np.isnan(err[2])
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
    fig2 = plot.tracking_figure(s)
    assert len(fig2.axes) == 2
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
    predicted = [ln for ln in ax2.get_lines() if "predicted" in ln.get_label()]
    np.testing.assert_allclose(predicted[0].get_ydata(), measured[:, 0], atol=1e-9)
    np.testing.assert_allclose(predicted[1].get_ydata(), measured[:, 1], atol=1e-9)


# =========================================================================== comparison
def test_method_comparison_bars():
    ax = plot.plot_method_comparison(["a", "b", "c"], [1.0, np.nan, 3.0], _axes(),
                                     ylabel="force RMSE [mN]")
    bars = ax.patches
    assert [b.get_height() for b in bars] == [1.0, 0.0, 3.0]
    assert [b.get_visible() for b in bars] == [True, False, True]
    assert [t.get_text() for t in ax.texts] == ["1", "3"]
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
    assert rate.get_yscale() == "log"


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
