"""Scoring estimates against the truth, and the Gaussian intervals the outputs report.

:func:`score` compares an :class:`~fbgfilter.EstimateSeries` with the true θ of a
simulated recording — force RMSE (N), location RMSE (m) and the coverage of the 95 %
intervals — matching estimated loads to true loads per frame (loads of one kind may be
reported in any order). :func:`intervals95` gives the mean ± 1.96 σ interval of a
value that is clipped to its range (a magnitude at 0, a location to the rod), the
interval of the estimates CSV and the live stream.

The θ layout (which entries belong to which load, where the location and the force sit)
is asked from :attr:`fbgfilter.LoadModel.blocks`.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .estimate import EstimateSeries
from .loads import LoadModel

__all__ = ["Z95", "MIN_FORCE", "Accuracy", "score", "match_loads", "coverage",
           "intervals95"]

#: two-sided 95 % quantile of the standard normal distribution
Z95 = 1.959963984540054
#: loads whose true force is below this (N) are "absent": their location is not scored
MIN_FORCE = 0.01


@dataclass(frozen=True)
class Accuracy:
    """Errors of an estimate series against the truth.

    Attributes
    ----------
    force_rmse : float
        RMS over frames and loads of the error of each load's resultant force vector
        |F̂ − F| (point and distributed loads: (fx, fy)), N.
    location_rmse : float
        RMS error of each present load's location (point: s; distributed: centre c), m.
        Loads with a true force below ``min_force`` are absent and not scored.
    coverage : float
        Fraction of the θ components (absent loads' locations and widths excluded) whose
        true value lies in the estimate's 95 % Gaussian interval, mean ± 1.96 σ.
    n_frames : int
        Frames scored: frames without an estimate (a NaN mean or σ, e.g. a dropped frame
        of the snapshot estimator) or without a finite truth are left out, so no RMSE or
        coverage is NaN because of them.
    count_accuracy : float
        For a changing set of loads (a series with ``present``): the fraction of the
        scored frames whose number of estimated loads equals the number of true loads
        (force at least ``min_force``); NaN for a fixed load model.
    """

    force_rmse: float
    location_rmse: float
    coverage: float
    n_frames: int
    count_accuracy: float = float("nan")


def intervals95(value: ArrayLike, std: ArrayLike, lower: float = -np.inf,
                upper: float = np.inf) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The Gaussian 95 % interval value ± 1.96 std, clipped to [lower, upper].

    Parameters
    ----------
    value, std : array_like, same shape
    lower, upper : float
        The range of the quantity (0 for a magnitude; 0 and L for a location, m).

    Returns
    -------
    lo95, hi95 : arrays of the shape of ``value``
    """
    v = np.asarray(value, dtype=float)
    s = np.asarray(std, dtype=float)
    return np.clip(v - Z95 * s, lower, upper), np.clip(v + Z95 * s, lower, upper)


def _resultants(lm: LoadModel, theta: NDArray[np.float64]) -> NDArray[np.float64]:
    """(T, K, 2) resultant force vector of each load, N."""
    out = [theta[:, b.force] for b in lm.blocks]
    return np.stack(out, axis=1) if out else np.zeros((theta.shape[0], 0, 2))


def match_loads(lm: LoadModel, estimate: ArrayLike, truth: ArrayLike) -> NDArray[np.int64]:
    """θ index permutation per frame that relabels the estimated loads of each kind to
    the true loads with the nearest locations (sum of squared differences).

    Parameters
    ----------
    lm : LoadModel
    estimate, truth : (T, n) array_like
        Estimated and true θ per frame.

    Returns
    -------
    (T, n) int array
        ``estimate[t, perm[t]]`` is the estimate in the truth's load order.
    """
    est = np.asarray(estimate, dtype=float)
    tr = np.asarray(truth, dtype=float)
    T, n = tr.shape
    perm = np.tile(np.arange(n), (T, 1))
    blocks = lm.blocks
    loc = lm.location_index()
    for kinds in (range(lm.n_point), range(lm.n_point, lm.n_loads)):
        kinds = list(kinds)
        if len(kinds) < 2:
            continue
        options = list(itertools.permutations(kinds))
        cost = np.stack([np.sum((est[:, loc[list(p)]] - tr[:, loc[kinds]]) ** 2, axis=1)
                         for p in options], axis=1)
        best = np.argmin(cost, axis=1)
        for i, p in enumerate(options):
            rows = best == i
            for dst, src in zip(kinds, p):
                perm[np.ix_(rows, blocks[dst].index)] = blocks[src].index
    return perm


def coverage(mean: ArrayLike, std: ArrayLike, truth: ArrayLike,
             where: ArrayLike | None = None) -> float:
    """Fraction of the entries whose true value lies in mean ± 1.96 std.

    Parameters
    ----------
    mean, std, truth : array_like, same shape
    where : bool array_like of that shape, optional
        The entries to count (default: all).

    Returns
    -------
    float
        NaN when no entry is counted.
    """
    m, s, t = (np.asarray(a, dtype=float) for a in (mean, std, truth))
    mask = np.ones(m.shape, bool) if where is None else np.asarray(where, bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        inside = np.abs(m - t) <= Z95 * s
    return float(np.mean(inside[mask])) if mask.any() else float("nan")


def score(series: EstimateSeries, truth: ArrayLike, *, min_force: float = MIN_FORCE
          ) -> Accuracy:
    """Force and location errors and interval coverage of an estimate series.

    Parameters
    ----------
    series : EstimateSeries
        Estimates; only the load parameters θ (the first ``load_model.n_params`` state
        entries) are scored.
    truth : (T, n) array_like
        True θ per frame of the same load model.
    min_force : float
        A load whose true resultant force is below this (N) is absent in that frame:
        its location (and width) is not scored.

    Returns
    -------
    Accuracy
        NaN entries when nothing could be scored (e.g. no present load).
    """
    if not isinstance(series, EstimateSeries):
        raise ValueError(f"series must be an EstimateSeries, got {type(series).__name__}")
    lm = series.load_model
    n = lm.n_params
    tr = np.asarray(truth, dtype=float)
    if tr.shape != (len(series), n):
        raise ValueError(f"truth must have shape ({len(series)}, {n}) for {lm.names}, "
                         f"got {tr.shape}")
    if series.present is not None:
        return _score_changing_set(series, tr, min_force)
    mean = np.asarray(series.mean[:, :n])
    std = np.asarray(series.std[:, :n])
    ok = (np.all(np.isfinite(mean), axis=1) & np.all(np.isfinite(std), axis=1)
          & np.all(np.isfinite(tr), axis=1))
    mean, std, tr = mean[ok], std[ok], tr[ok]
    T = int(ok.sum())
    if T == 0 or lm.n_loads == 0:
        return Accuracy(np.nan, np.nan, np.nan, T)
    perm = match_loads(lm, mean, tr)
    rows = np.arange(T)[:, None]
    mean, std = mean[rows, perm], std[rows, perm]

    f_err = np.linalg.norm(_resultants(lm, mean) - _resultants(lm, tr), axis=2)  # (T, K)
    present = np.linalg.norm(_resultants(lm, tr), axis=2) >= min_force
    loc = lm.location_index()
    l_err = (mean[:, loc] - tr[:, loc])[present]

    scored = np.ones_like(tr, dtype=bool)
    for k, blk in enumerate(lm.blocks):
        # an absent load's geometry (location, and a patch's width) is not scored
        geo = [blk.location] + ([blk.width] if blk.width is not None else [])
        scored[np.ix_(~present[:, k], geo)] = False
    return Accuracy(force_rmse=float(np.sqrt(np.mean(f_err ** 2))),
                    location_rmse=float(np.sqrt(np.mean(l_err ** 2))) if l_err.size
                    else float("nan"),
                    coverage=coverage(mean, std, tr, scored),
                    n_frames=T)


def _score_changing_set(series: EstimateSeries, tr: NDArray[np.float64], min_force: float
                        ) -> Accuracy:
    """:func:`score` of a series whose set of loads changes (``series.present``): the
    truth is in the padded layout ``series.load_model`` with absent loads' forces below
    ``min_force``. Per frame the estimated loads of each kind are matched to the true
    ones (present to present by location; a load present on one side only costs L²).
    Force errors count every load present in the truth or the estimate (an absent
    load's force is 0); locations and coverage the loads present in both."""
    lm = series.load_model
    n = lm.n_params
    mean = np.asarray(series.mean[:, :n])
    std = np.asarray(series.std[:, :n])
    est_on = np.asarray(series.present, bool)
    true_on = np.linalg.norm(_resultants(lm, np.nan_to_num(tr)), axis=2) >= min_force
    ok = np.all(np.isfinite(tr), axis=1)
    T = int(ok.sum())
    if T == 0 or lm.n_loads == 0:
        return Accuracy(np.nan, np.nan, np.nan, T)
    blocks = lm.blocks
    L2 = lm.length ** 2
    f_err, l_err, inside = [], [], []
    for k in np.flatnonzero(ok):
        assign = list(range(lm.n_loads))   # assign[true slot] = estimated slot
        for kinds in (range(lm.n_point), range(lm.n_point, lm.n_loads)):
            kinds = list(kinds)
            best, best_cost = None, np.inf
            for p in itertools.permutations(kinds):
                cost = 0.0
                for dst, src in zip(kinds, p):
                    a, b = est_on[k, src], true_on[k, dst]
                    if a and b:
                        cost += (mean[k, blocks[src].location] - tr[k, blocks[dst].location]) ** 2
                    elif a or b:
                        cost += L2
                if cost < best_cost:
                    best, best_cost = p, cost
            for dst, src in zip(kinds, best or ()):
                assign[dst] = src
        for dst, src in enumerate(assign):
            a, b = est_on[k, src], true_on[k, dst]
            if not (a or b):
                continue
            fe = mean[k, blocks[src].force] if a else np.zeros(2)
            f_err.append(float(np.linalg.norm(fe - tr[k, blocks[dst].force])))
            if a and b:
                l_err.append(mean[k, blocks[src].location] - tr[k, blocks[dst].location])
                i_s, i_t = blocks[src].index, blocks[dst].index
                inside.extend((np.abs(mean[k, i_s] - tr[k, i_t]) <= Z95 * std[k, i_s]).tolist())
    counts = est_on[ok].sum(axis=1) == true_on[ok].sum(axis=1)
    return Accuracy(force_rmse=float(np.sqrt(np.mean(np.square(f_err)))) if f_err else np.nan,
                    location_rmse=float(np.sqrt(np.mean(np.square(l_err)))) if l_err
                    else float("nan"),
                    coverage=float(np.mean(inside)) if inside else float("nan"),
                    n_frames=T, count_accuracy=float(np.mean(counts)))
