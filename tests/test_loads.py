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
