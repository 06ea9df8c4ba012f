"""LoadModel: θ ↔ raw rod parameters, with a distributed load's resultant in θ."""

import numpy as np
import pytest

import fbgfilter as fg

L = 0.2


def _applied_resultant(lm, theta):
    """Total transverse force of each distributed load as the rod model applies it."""
    loads = lm.loads(theta)
    out = []
    for ld in loads:
        if isinstance(ld, fg.DistributedLoad):
            out.append(np.asarray(ld.force_per_length[:2]) * (ld.end - ld.start))
    return np.array(out)


@pytest.mark.parametrize("dist", [
    [0.10, 0.04, 0.20, -0.10],     # inside the rod
    [0.01, 0.05, 0.20, -0.10],     # clipped at the base
    [0.19, 0.06, -0.30, 0.05],     # clipped at the tip
])
def test_distributed_resultant_is_the_applied_total_force(dist):
    lm = fg.LoadModel.from_spec("point:1+dist:1", L)
    th = np.array([0.15, 0.3, -0.1] + dist)
    np.testing.assert_allclose(_applied_resultant(lm, th)[0], dist[2:], rtol=1e-13)
    mag, _ = lm.magnitudes(th)
    np.testing.assert_allclose(mag, [np.hypot(0.3, -0.1), np.hypot(*dist[2:])], rtol=1e-13)


@pytest.mark.parametrize("dist", [
    [0.10, 0.04, 0.20, -0.10],
    [0.01, 0.05, 0.20, -0.10],
    [0.19, 0.06, -0.30, 0.05],
])
def test_raw_derivative_matches_central_differences(dist):
    lm = fg.LoadModel.from_spec("point:1+dist:1", L)
    th = np.array([0.15, 0.3, -0.1] + dist)
    raw, draw = lm.raw(th)
    fd = np.zeros_like(draw)
    for k in range(th.size):
        h = 1e-7
        e = np.zeros(th.size)
        e[k] = h
        fd[:, k] = (lm.raw(th + e)[0] - lm.raw(th - e)[0]) / (2 * h)
    np.testing.assert_allclose(draw, fd, rtol=1e-6, atol=1e-6)


def test_raw_batched_equals_single_and_theta_round_trip():
    lm = fg.LoadModel.from_spec("dist:2", L)
    rng = np.random.default_rng(1)
    th = np.column_stack([rng.uniform(0.04, 0.08, 5), rng.uniform(0.01, 0.05, 5),
                          rng.normal(0, 0.2, 5), rng.normal(0, 0.2, 5),
                          rng.uniform(0.12, 0.16, 5), rng.uniform(0.01, 0.05, 5),
                          rng.normal(0, 0.2, 5), rng.normal(0, 0.2, 5)])
    raw_b, draw_b = lm.raw(th)
    for k in range(5):
        raw_1, draw_1 = lm.raw(th[k])
        np.testing.assert_allclose(raw_b[k], raw_1, rtol=1e-15)
        np.testing.assert_allclose(draw_b[k], draw_1, rtol=1e-15)
        np.testing.assert_allclose(lm.theta(lm.loads(th[k])), th[k], rtol=1e-12, atol=1e-15)


def test_names_and_units_of_the_distributed_block():
    lm = fg.LoadModel.from_spec("point:1+dist:1", L)
    assert lm.names == ("p0.s", "p0.fx", "p0.fy", "d0.c", "d0.w", "d0.fx", "d0.fy")
    assert lm.units == ("m", "N", "N", "m", "m", "N", "N")
    assert [list(i) for i in lm.force_index()] == [[1, 2], [5, 6]]


def test_magnitude_std_is_the_delta_method_of_the_resultant():
    lm = fg.LoadModel.from_spec("dist:1", L)
    th = np.array([0.1, 0.04, 0.3, 0.4])
    cov = np.diag([1e-6, 1e-5, 1e-4, 4e-4])
    _, sd = lm.magnitudes(th, cov)
    g = np.array([0.0, 0.0, 0.6, 0.8])      # d|F| / dθ
    assert sd[0] == pytest.approx(np.sqrt(g @ cov @ g), rel=1e-12)


def test_forces_of_a_block_include_the_axial_component():
    lm = fg.LoadModel.from_spec("point:2+dist:1", L, axial=True)
    p1, d0 = lm.point_blocks[1], lm.dist_blocks[0]
    assert list(p1.forces) == [lm.index("p1.fx"), lm.index("p1.fy"), lm.index("p1.fz")]
    assert list(d0.forces) == [lm.index("d0.fx"), lm.index("d0.fy")]
    plain = fg.LoadModel.from_spec("point:1", L)
    assert list(plain.point_blocks[0].forces) == [1, 2]


def test_split_and_join_are_inverse_and_place_loads_by_kind():
    lm = fg.LoadModel.from_spec("point:2+dist:1", L, axial=True)
    th = np.arange(1.0, lm.n_params + 1.0)
    parts = lm.split(th)
    assert [p.kind for p in parts] == ["point", "point", "dist"]
    assert parts[1].location == th[lm.index("p1.s")] and parts[1].fz == th[lm.index("p1.fz")]
    assert parts[2].width == th[lm.index("d0.w")]
    np.testing.assert_array_equal(parts[2].force, th[[lm.index("d0.fx"), lm.index("d0.fy")]])
    np.testing.assert_array_equal(lm.join(parts), th)
    # kinds go to their own blocks whatever the order given; each kind keeps its order
    np.testing.assert_array_equal(lm.join([parts[2], parts[0], parts[1]]), th)
    # into an axial model a load without fz gets fz = 0
    plain = fg.LoadModel.from_spec("point:2+dist:1", L)
    th2 = lm.join(plain.split(np.arange(1.0, plain.n_params + 1.0)))
    assert th2[lm.index("p0.fz")] == 0.0 and th2[lm.index("p1.fz")] == 0.0
    assert th2[lm.index("p1.fy")] == 6.0 and th2[lm.index("d0.c")] == 7.0
    with pytest.raises(ValueError, match="axial"):
        plain.join(parts)
    with pytest.raises(ValueError, match="do not fill"):
        lm.join(parts[:2])
    with pytest.raises(ValueError, match="shape"):
        lm.split(th[:-1])


def test_sort_order_sorts_each_kind_by_location():
    lm = fg.LoadModel.from_spec("point:2+dist:2", L)
    th = np.array([0.15, 1.0, 2.0, 0.05, 3.0, 4.0,
                   0.12, 0.02, 5.0, 6.0, 0.08, 0.03, 7.0, 8.0])
    order = lm.sort_order(th)
    np.testing.assert_array_equal(order, [3, 4, 5, 0, 1, 2, 10, 11, 12, 13, 6, 7, 8, 9])
    sorted_th = th[order]
    assert sorted_th[lm.index("p0.s")] == 0.05 and sorted_th[lm.index("d0.c")] == 0.08
    # already sorted, and ties: unchanged
    np.testing.assert_array_equal(lm.sort_order(sorted_th), np.arange(lm.n_params))
    tie = fg.LoadModel.from_spec("point:2", L)
    np.testing.assert_array_equal(tie.sort_order([0.1, 1, 2, 0.1, 3, 4]), np.arange(6))
    assert fg.LoadModel.from_spec("none", L).sort_order(np.zeros(0)).size == 0


# ---------------------------------------------------------------- axial point loads
def test_pointz_spec_names_units_bounds_and_round_trip():
    lm = fg.LoadModel.from_spec("dist:1+pointz:1+point:1", L)
    assert (lm.n_point, lm.n_axial, lm.n_plain, lm.n_dist) == (2, 1, 1, 1)
    assert lm.spec == "point:1+pointz:1+dist:1" and not lm.axial
    assert lm.names == ("p0.s", "p0.fx", "p0.fy", "p1.s", "p1.fx", "p1.fy", "p1.fz",
                        "d0.c", "d0.w", "d0.fx", "d0.fy")
    assert lm.units == ("m", "N", "N", "m", "N", "N", "N", "m", "m", "N", "N")
    assert lm.n_params == 11
    assert [b.axial for b in lm.point_blocks] == [None, 6]
    lo, hi = lm.bounds()
    assert lo[lm.index("p1.s")] == 0.0 and hi[lm.index("p1.s")] == L
    assert lo[lm.index("d0.w")] == pytest.approx(1e-3 * L) and lo[lm.index("d0.c")] == 0.0
    assert np.all(np.isinf(lo[[lm.index("p1.fz"), lm.index("d0.fx")]]))
    assert fg.LoadModel.from_spec(lm.spec, L) == lm
    # the global flag: every point load axial, the same model as written with pointz
    assert fg.LoadModel.from_spec("point:2", L, axial=True) == fg.LoadModel.from_spec("pointz:2", L)
    assert fg.LoadModel(L, 2, 0, axial=True).spec == "pointz:2"
    assert fg.LoadModel.from_spec("pointz:2", L).axial
    assert fg.LoadModel.from_spec("point:1+pointz:1", L, axial=True).n_axial == 2
    # without point loads the flag changes nothing
    assert fg.LoadModel(L, 0, 1, axial=True) == fg.LoadModel(L, 0, 1)
    assert fg.loads.parse_load_counts("pointz:2+point") == (1, 2, 0)
    assert fg.loads.parse_load_spec("pointz:2+point") == (3, 0)


def test_bad_axial_specs_are_errors():
    with pytest.raises(ValueError, match="pointz"):
        fg.LoadModel.from_spec("point+axial:1", L)
    with pytest.raises(ValueError, match="n_axial"):
        fg.LoadModel(L, 1, 0, n_axial=2)
    with pytest.raises(ValueError, match="contradicts"):
        fg.LoadModel(L, 2, 0, axial=True, n_axial=1)


def test_mixed_model_maps_theta_to_rod_loads_with_the_right_axial_force():
    lm = fg.LoadModel.from_spec("point:1+pointz:1+dist:1", L)
    th = np.array([0.08, 0.1, -0.2, 0.15, 0.3, 0.05, -0.4, 0.1, 0.04, 0.2, -0.1])
    loads = lm.loads(th)
    assert isinstance(loads[0], fg.PointLoad) and isinstance(loads[1], fg.PointLoad)
    np.testing.assert_allclose(loads[0].force, [0.1, -0.2, 0.0])
    np.testing.assert_allclose(loads[1].force, [0.3, 0.05, -0.4])
    assert loads[1].s == 0.15
    np.testing.assert_allclose(lm.theta(loads), th, rtol=1e-13)
    # the derivative is exact (central differences) also off the fast path (clipped s)
    for t in (th, np.where(np.arange(th.size) == 3, L + 0.01, th)):
        raw, draw = lm.raw(t)
        fd = np.zeros_like(draw)
        for k in range(t.size):
            e = np.zeros(t.size)
            e[k] = 1e-7
            fd[:, k] = (lm.raw(t + e)[0] - lm.raw(t - e)[0]) / 2e-7
        np.testing.assert_allclose(draw, fd, rtol=1e-6, atol=1e-6)
    # the magnitudes stay transverse
    np.testing.assert_allclose(lm.magnitudes(th)[0][:2], [np.hypot(0.1, -0.2),
                                                         np.hypot(0.3, 0.05)])


def test_mixed_model_split_join_and_sort_keep_the_axial_loads_apart():
    lm = fg.LoadModel.from_spec("point:2+pointz:1", L)
    th = np.array([0.15, 1.0, 2.0, 0.05, 3.0, 4.0, 0.01, 5.0, 6.0, 7.0])
    parts = lm.split(th)
    assert [p.fz for p in parts] == [None, None, 7.0]
    np.testing.assert_array_equal(lm.join(parts), th)
    # a load with fz goes to the axial block wherever it is listed
    np.testing.assert_array_equal(lm.join([parts[2], parts[0], parts[1]]), th)
    # more loads with fz than axial blocks: an error
    all_axial = fg.LoadModel.from_spec("pointz:3", L)
    with pytest.raises(ValueError, match="axial"):
        lm.join(all_axial.split(np.arange(1.0, 13.0)))
    # sorting: the two plain loads are exchanged, the axial one stays (another kind)
    np.testing.assert_array_equal(lm.sort_order(th), [3, 4, 5, 0, 1, 2, 6, 7, 8, 9])
