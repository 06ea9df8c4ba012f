"""Scoring estimates against the truth (:mod:`fbgfilter.metrics`): hand-built estimate
series with known errors, load matching, coverage and the 95 % intervals."""

from __future__ import annotations

import numpy as np
import pytest

import fbgfilter as fg
from fbgfilter import metrics
from fbgfilter import scenarios as sc
from fbgfilter.estimate import EstimateSeries

L = sc.DEFAULT_ROD.length


def _times(T=101, rate=100.0):
    return np.arange(T) / rate


def _series(lm, mean, std) -> EstimateSeries:
    T, n = mean.shape
    cov = np.zeros((T, n, n))
    idx = np.arange(n)
    cov[:, idx, idx] = np.broadcast_to(std, (T, n)) ** 2
    return EstimateSeries(np.arange(T, dtype=float), mean, cov, lm.names, lm)


def test_score_of_known_offsets():
    lm = fg.LoadModel.from_spec("point:1", L)
    T = 10
    truth = np.column_stack([np.full(T, 0.1), np.full(T, 0.2), np.zeros(T)])
    # location +1 mm (σ 1 mm: inside), fx +3 mN (σ 1 mN: outside), fy -4 mN (σ 10 mN: inside)
    mean = truth + [1e-3, 3e-3, -4e-3]
    acc = metrics.score(_series(lm, mean, np.array([1e-3, 1e-3, 10e-3])), truth)
    assert acc.force_rmse == pytest.approx(5e-3, rel=1e-12)   # |(3, -4)| mN
    assert acc.location_rmse == pytest.approx(1e-3, rel=1e-12)
    assert acc.coverage == pytest.approx(2 / 3)
    assert acc.n_frames == T


def test_score_matches_loads_whatever_their_order():
    lm = fg.LoadModel.from_spec("point:2", L)
    _, truth = sc.scenario_truth("two-point", _times(20))
    rng = np.random.default_rng(0)
    mean = truth + 1e-3 * rng.standard_normal(truth.shape)
    std = np.full(6, 2e-3)
    swapped = mean[:, [3, 4, 5, 0, 1, 2]]
    a = metrics.score(_series(lm, mean, std), truth)
    b = metrics.score(_series(lm, swapped, std), truth)
    assert a == b


def test_score_ignores_absent_locations_and_failed_frames():
    lm = fg.LoadModel.from_spec("point:1", L)
    truth = np.array([[0.1, 0.2, 0.0], [0.1, 0.0, 0.0], [0.1, 0.2, 0.0]])
    mean = truth.copy()
    mean[1, 0] = 0.15  # the location of an absent load is anything
    mean[2] = np.nan   # a frame the estimator could not do
    acc = metrics.score(_series(lm, mean, np.full(3, 1e-3)), truth)
    assert acc.location_rmse == 0.0 and acc.force_rmse == 0.0
    assert acc.coverage == 1.0 and acc.n_frames == 2


def test_score_distributed_uses_the_resultant():
    lm = fg.LoadModel.from_spec("dist:1", L)
    truth = np.array([[0.1, 0.04, 0.2, 0.0]])  # 0.2 N total over 4 cm
    mean = np.array([[0.1, 0.05, 0.2, 0.0]])   # 0.2 N over 5 cm: no force error
    acc = metrics.score(_series(lm, mean, np.full(4, 1e-3)), truth)
    assert acc.force_rmse == pytest.approx(0.0, abs=1e-15)
    assert acc.coverage == pytest.approx(0.75)  # only w is off by > 1.96σ
    mean2 = np.array([[0.1, 0.04, 0.23, 0.04]])  # resultant off by (0.03, 0.04) N
    acc2 = metrics.score(_series(lm, mean2, np.full(4, 1e-3)), truth)
    assert acc2.force_rmse == pytest.approx(0.05, rel=1e-12)


def test_score_bad_input():
    lm = fg.LoadModel.from_spec("point:1", L)
    s = _series(lm, np.zeros((2, 3)), np.ones(3))
    with pytest.raises(ValueError, match="truth must have shape"):
        metrics.score(s, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="EstimateSeries"):
        metrics.score("not a series", np.zeros((2, 3)))


def test_scenarios_reexport_the_scoring():
    assert sc.score is metrics.score and sc.Accuracy is metrics.Accuracy
    assert sc.Z95 == metrics.Z95 == pytest.approx(1.959963984540054, rel=1e-15)


def test_intervals95_clip_to_the_range():
    lo, hi = metrics.intervals95([0.01, 0.5], [0.01, 0.01], lower=0.0)
    np.testing.assert_allclose(lo, [0.0, 0.5 - metrics.Z95 * 0.01])
    np.testing.assert_allclose(hi, [0.01 + metrics.Z95 * 0.01, 0.5 + metrics.Z95 * 0.01])
    lo, hi = metrics.intervals95([0.19], [0.01], 0.0, 0.2)
    assert hi[0] == 0.2 and lo[0] == pytest.approx(0.19 - metrics.Z95 * 0.01)
    lo, hi = metrics.intervals95([np.nan], [1.0], 0.0)
    assert np.isnan(lo[0]) and np.isnan(hi[0])


def test_match_loads_uses_the_load_blocks():
    lm = fg.LoadModel.from_spec("point:2+dist:2", L)
    truth = np.array([[0.05, 1, 2, 0.15, 3, 4, 0.08, 0.02, 5, 6, 0.12, 0.03, 7, 8]], float)
    b = lm.blocks
    swapped = truth.copy()
    swapped[0, b[0].index], swapped[0, b[1].index] = truth[0, b[1].index], truth[0, b[0].index]
    swapped[0, b[2].index], swapped[0, b[3].index] = truth[0, b[3].index], truth[0, b[2].index]
    perm = metrics.match_loads(lm, swapped, truth)
    np.testing.assert_array_equal(swapped[0, perm[0]], truth[0])


def test_coverage_counts_the_chosen_entries():
    mean = np.array([0.0, 0.0, 0.0])
    assert metrics.coverage(mean, [1.0, 1.0, 1.0], [1.0, 3.0, -1.9]) == pytest.approx(2 / 3)
    assert metrics.coverage(mean, [1.0, 1.0, 1.0], [1.0, 3.0, -1.9],
                            [False, True, False]) == 0.0
    assert np.isnan(metrics.coverage(mean, mean, mean, [False] * 3))


def test_frames_without_an_estimate_or_a_truth_are_left_out_not_nan():
    """Dropped frames (NaN estimate) and NaN truth rows are not scored: the RMSEs are
    those of the remaining frames (known offsets) and n_frames counts them."""
    lm = fg.LoadModel.from_spec("point:1", L)
    T = 10
    truth = np.column_stack([np.full(T, 0.1), np.full(T, 0.2), np.zeros(T)])
    mean = truth + [1e-3, 3e-3, -4e-3]
    mean[[2, 5]] = np.nan            # dropped: no estimate
    truth[7] = np.nan                # a truth row a file left empty
    acc = metrics.score(_series(lm, mean, np.array([1e-3, 1e-3, 10e-3])), truth)
    assert acc.n_frames == T - 3
    assert acc.force_rmse == pytest.approx(5e-3, rel=1e-12)
    assert acc.location_rmse == pytest.approx(1e-3, rel=1e-12)
    assert acc.coverage == pytest.approx(2 / 3)
