"""Tracking a changing set of loads: a bank of trackers over load hypotheses with a
Markov chain of switches between them (``fg.track(sensor, times, z, loads="auto")``).

Design (why this and not an IMM with padded states or birth/death in a factor graph):

* **One tracker per hypothesis** ("point:1", "point:2", ...), each an ordinary
  sequential tracker of :mod:`fbgfilter.estimators.kalman` (EKF, IEKF or UKF) with its
  own state size, gating, constraints and snapshot re-acquisition. The hypotheses have
  different state sizes; an IMM would have to pad them and mix Gaussians across
  hypotheses in which the padded entries mean nothing (an absent load has no location),
  and its moment-matched mixture of "one load here" and "two loads there" is a state no
  hypothesis describes. Birth/death moves in the factor graph would need a
  trans-dimensional sampler. The bank keeps every hypothesis' posterior Gaussian and
  exact in its own parameters.
* **A Markov chain over the hypotheses.** Between frames t and t + dt the hypothesis
  switches with probability ``1 − exp(−switch_rate·dt)``, spread evenly over the other
  hypotheses. Its emission at a frame is each tracker's innovation log-likelihood
  log N(z; h(x̂⁻), S) from the Gaussian core (Huber-type tail beyond the gate,
  :func:`~fbgfilter.estimators.gaussian.robust_log_likelihood`, so that one outlier
  frame cannot flip the count); on a frame where a tracker was re-acquired (its
  prediction replaced), the likelihood under the re-acquired prediction, which carries
  the Occam factor of that prior (about ½·n·ln 100 nats for n parameters). The
  filtered hypothesis probabilities are the chain's forward recursion; offline, the
  forward–backward recursion gives the smoothed ones. This is the GPB1 approximation:
  each tracker conditions on its own hypothesis having held throughout, and a change
  of the load set is absorbed by re-acquisition instead of a mixing step.
* **Re-initialisation.** A tracker whose frames leave its gate is re-acquired. A
  hypothesis with fewer loads than the currently most probable one is re-acquired from
  that one's estimate, predicted to the frame, with loads dropped (a "death" proposal;
  every choice of the dropped loads is tried and the best kept if its χ² p-value is at
  least 1 − gate; with constant velocity the kept loads keep their rates): cheap, no
  snapshot fit, and it leaves a hypothesis that cannot explain the frame rejected at
  the cost of one rod solve per choice — unless the most probable hypothesis is itself
  reducible to fewer loads (two at one place: dropping either is not their
  resultant). Otherwise the snapshot re-initialiser of
  :mod:`fbgfilter.estimators.initialisation` fits the frame (a "birth": the new load's
  location is unknown), with rates (constant velocity) of mean zero and the tracker's
  prior rate covariance: the tracker's own predicted rates belong to the loads it
  followed before.
* **Nested hypotheses.** "point:2" contains "point:1" (a second load of zero force).
  While one load acts, the two-load tracker fits as well as the one-load tracker but
  predicts with the extra load's uncertainty (its force variance and the process noise
  on it), so its predictive likelihood is lower by a small amount every frame and the
  chain moves to the simpler hypothesis: the Bayesian Occam factor of a tracker.
* **Output.** Per frame the estimate of the most probable hypothesis (filtered, or
  RTS-smoothed per hypothesis with the re-acquired frames as breaks,
  :func:`~fbgfilter.estimators.gaussian.rts_smooth`), laid out in an
  :class:`~fbgfilter.EstimateSeries` padded to the largest hypothesis with a per-frame
  presence mask (``series.present``); an absent load's entries are NaN. Loads present
  in a frame fill the first slots of their kind, ordered by location. ``series[k]`` is
  an Estimate in the frame's own load model. See ``docs/file-formats.md``.
"""

from __future__ import annotations

import itertools
from typing import Any, Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import chdtrc, logsumexp

from ..estimate import Estimate, EstimateSeries
from ..loads import LoadModel
from ..rod import ConvergenceError
from .gaussian import robust_log_likelihood, rts_smooth
from .initialisation import PRIOR_INFLATION
from .sequential import (DEFAULT_FREEZE_SNR, DEFAULT_GATE, SequentialTracker,
                         guard_covariance, nis_threshold)

__all__ = ["DEFAULT_HYPOTHESES", "DEFAULT_SWITCH_RATE", "MultipleModelTracker",
           "padded_load_model", "reduce_probabilities", "reducible", "slot_index",
           "support_floor", "switch_log_matrix"]

#: hypotheses of ``track(..., loads="auto")`` unless given
DEFAULT_HYPOTHESES = ("none", "point:1", "point:2")
#: a load whose force magnitude is below this many standard deviations is not
#: detectable (the trackers' ``freeze_snr``)
WEAK_SNR = DEFAULT_FREEZE_SNR
#: two loads of a kind closer than this many standard deviations of their separation
#: (or than ``RESOLUTION_FRACTION`` × L) cannot be told apart
MERGE_SIGMAS = 3.0
RESOLUTION_FRACTION = 0.005
#: in a hypothesis of two or more loads, a load with fewer than this many gratings
#: between it and the clamp is not counted as a load: a point load at s bends the rod
#: only on [0, s], with a curvature F (s − x) falling linearly to zero at s, so with one
#: grating below it (two rows, three parameters) or two (s just beyond the second puts
#: nearly all of it on the first) its fit cannot be told from a gross error of one
#: grating's read-out. A grating counts when the load lies at least half the median
#: grating spacing beyond it (nearer, it carries almost none of the load's curvature)
MIN_SUPPORT_STATIONS = 3
#: expected number of changes of the load set per second (the Markov chain's rate):
#: at 100 Hz a switch between two frames has prior probability 0.005, so a change
#: needs about 5.3 nats of evidence
DEFAULT_SWITCH_RATE = 0.5


def switch_log_matrix(dt: float, rate: float, n: int) -> NDArray[np.float64]:
    """Log transition matrix (n, n) of the hypothesis chain over a step dt (s): stay with
    probability exp(−rate·dt), else switch to one of the other n − 1 hypotheses
    uniformly."""
    if n == 1:
        return np.zeros((1, 1))
    p = -np.expm1(-rate * max(float(dt), 0.0))
    with np.errstate(divide="ignore"):
        off = np.log(p / (n - 1)) if p > 0 else -np.inf
        out = np.full((n, n), off)
        np.fill_diagonal(out, np.log1p(-p))
    return out


def padded_load_model(models: Sequence[LoadModel]) -> LoadModel:
    """The smallest load model that holds every one of ``models`` (the most point loads
    and the most distributed loads of any), the layout of a changing set."""
    lms = list(models)
    axial = {lm.axial for lm in lms}
    lengths = {lm.length for lm in lms}
    if len(axial) != 1 or len(lengths) != 1:
        raise ValueError("the hypotheses must share the rod length and the axial flag")
    return LoadModel(lms[0].length, max(lm.n_point for lm in lms),
                     max(lm.n_dist for lm in lms), lms[0].axial)


def slot_index(lm: LoadModel, padded: LoadModel) -> NDArray[np.int64]:
    """θ indices (lm.n_params,) of the loads of ``lm`` in the padded layout: point load i
    in padded point slot i, distributed load j in padded distributed slot j."""
    if lm.n_point > padded.n_point or lm.n_dist > padded.n_dist or lm.axial != padded.axial:
        raise ValueError(f"{lm.spec} does not fit in the padded layout {padded.spec}")
    blocks = list(padded.point_blocks[: lm.n_point]) + list(padded.dist_blocks[: lm.n_dist])
    if not blocks:
        return np.zeros(0, dtype=np.int64)
    return np.concatenate([b.index for b in blocks]).astype(np.int64)


def _state_index(lm: LoadModel, padded: LoadModel, n_extra: int, rates: bool
                 ) -> NDArray[np.int64]:
    """State indices of a hypothesis' state in the padded state (θ, extras such as dT,
    then the rates of all of them for constant velocity)."""
    idx = np.concatenate([slot_index(lm, padded), padded.n_params + np.arange(n_extra)])
    if rates:
        idx = np.concatenate([idx, padded.n_params + n_extra + idx])
    return idx.astype(np.int64)


def _sort_state(lm: LoadModel, n_params: int, n_state: int, x: NDArray[np.float64]
                ) -> NDArray[np.int64]:
    """State permutation that orders the loads of each kind by location; the state is
    θ (``lm.n_params``), nuisance parameters up to ``n_params``, then (constant
    velocity, ``n_state = 2 n_params``) the rates, which move with their loads."""
    k = lm.n_params
    perm = np.arange(n_state)
    order = lm.sort_order(x[:k])
    perm[:k] = order
    if n_state > n_params:
        perm[n_params: n_params + k] = n_params + order
    return perm


def support_floor(stations: ArrayLike) -> float:
    """The arc length (m) a load must lie beyond to bend ``MIN_SUPPORT_STATIONS``
    gratings by more than half the median grating spacing each; inf when there are
    fewer gratings."""
    st = np.sort(np.asarray(stations, dtype=float))
    if st.size < MIN_SUPPORT_STATIONS:
        return np.inf
    margin = 0.5 * float(np.median(np.diff(st))) if st.size > 1 else 0.0
    return float(st[MIN_SUPPORT_STATIONS - 1] + margin)


def reducible(lm: LoadModel, x: NDArray[np.float64], P: NDArray[np.float64],
              floor: float | None = None) -> str | None:
    """The kind ("point" or "dist") of a load that the estimate (x, P) of hypothesis
    ``lm`` does not need, or None: a load whose force is not detectable (magnitude
    below ``WEAK_SNR`` standard deviations), two loads of a kind that cannot be told
    apart (locations closer than ``MERGE_SIGMAS`` standard deviations of their
    difference, or than ``RESOLUTION_FRACTION`` × L), or — given the
    :func:`support_floor` of the gratings (m) and two or more loads — a load not beyond
    it (a point load's location, a distributed load's far end). Such an estimate is one of the hypothesis
    with that load fewer (a zero force, the two loads' resultant, or a gross error of
    one grating)."""
    k = lm.n_params
    mag, sd = lm.magnitudes(x[:k], P[:k, :k])
    for b, m, s_ in zip(lm.blocks, mag, sd):
        if m < WEAK_SNR * s_:
            return b.kind
    if floor is not None and lm.n_loads >= 2:
        for b in lm.blocks:
            reach = x[b.location] + (0.5 * x[b.location + 1] if b.kind == "dist" else 0.0)
            if not reach > floor:
                return b.kind
    floor = RESOLUTION_FRACTION * lm.length
    for group in (lm.point_blocks, lm.dist_blocks):
        for a, b in itertools.combinations(group, 2):
            i, j = a.location, b.location
            var = P[i, i] + P[j, j] - 2.0 * P[i, j]
            if abs(x[i] - x[j]) < max(MERGE_SIGMAS * np.sqrt(max(var, 0.0)), floor):
                return a.kind
    return None


def reduce_probabilities(specs: Sequence[str], models: Sequence[LoadModel],
                         prob: NDArray[np.float64], states: Sequence[tuple],
                         floor: float | None = None) -> NDArray[np.float64]:
    """Hypothesis probabilities (H,) with the mass of every hypothesis whose estimate is
    :func:`reducible` moved to the hypothesis with that load fewer (when it is among
    ``specs``), the hypotheses with more loads first (so reductions cascade). The
    result is the probability of each number of *distinguishable* loads."""
    out = np.array(prob, dtype=float)
    where = {sp: h for h, sp in enumerate(specs)}
    for h in sorted(range(len(specs)), key=lambda i: -models[i].n_loads):
        if out[h] == 0.0:
            continue
        lm = models[h]
        kind = reducible(lm, *states[h], floor)
        if kind is None:
            continue
        fewer = LoadModel(lm.length, lm.n_point - (kind == "point"),
                          lm.n_dist - (kind == "dist"), lm.axial).spec
        g = where.get(fewer)
        if g is not None:
            out[g] += out[h]
            out[h] = 0.0
    return out


class MultipleModelTracker:
    """A bank of trackers over load hypotheses with a Markov chain of switches (see the
    module docstring for the design).

    Parameters
    ----------
    trackers : sequence of SequentialTracker
        One per hypothesis (distinct load models of one rod — "none", a tracker of the
        nuisance parameters alone, included — one process kind and the same nuisance
        parameters), e.g. built by
        :func:`fbgfilter.estimators.tracking.make_tracker`. Their ``reinitialise`` hooks
        are kept as the "birth" re-initialisers and wrapped with the death proposals.
    switch_rate : float
        Expected changes of the load set per second, 1/s (> 0).
    prior_probabilities : (H,) array_like, optional
        Probabilities of the hypotheses at the first frame (default: uniform).
    smooth : bool
        :meth:`run` returns smoothed estimates and hypothesis probabilities.
    death_proposals : bool
        Re-acquire a hypothesis from the most probable one with loads dropped.
    """

    def __init__(self, *, trackers: Sequence[SequentialTracker],
                 switch_rate: float = DEFAULT_SWITCH_RATE,
                 prior_probabilities: ArrayLike | None = None, smooth: bool = False,
                 death_proposals: bool = True) -> None:
        trs = list(trackers)
        if not trs:
            raise ValueError("trackers must hold at least one tracker")
        for tr in trs:
            if not isinstance(tr, SequentialTracker) or tr.load_model is None:
                raise ValueError("every tracker must be a SequentialTracker with a load "
                                 "model (a Kalman filter: ekf, iekf, ukf)")
        specs = tuple(tr.load_model.spec for tr in trs)
        if len(set(specs)) != len(specs):
            raise ValueError(f"hypotheses must be distinct, got {specs}")
        kinds = {tr.process.kind for tr in trs}
        extras = {tr.n_params - tr.load_model.n_params for tr in trs}
        if len(kinds) != 1 or len(extras) != 1:
            raise ValueError("the trackers must share the process kind and the nuisance "
                             "parameters (e.g. dT)")
        if not (np.isfinite(switch_rate) and switch_rate > 0):
            raise ValueError(f"switch_rate must be positive (changes per second), got "
                             f"{switch_rate!r}")
        H = len(trs)
        if prior_probabilities is None:
            p0 = np.full(H, 1.0 / H)
        else:
            p0 = np.asarray(prior_probabilities, dtype=float)
            if p0.shape != (H,) or np.any(p0 < 0) or not np.isclose(p0.sum(), 1.0):
                raise ValueError(f"prior_probabilities must be {H} non-negative numbers "
                                 f"summing to 1, got {prior_probabilities!r}")
        self.trackers = trs
        self.specs = specs
        self.switch_rate = float(switch_rate)
        # where a load bends enough gratings to count (one layout for every hypothesis)
        self._floor = support_floor(trs[0].model.stations)
        self.smooth = bool(smooth)
        self.padding = padded_load_model([tr.load_model for tr in trs])
        self.n_extra = extras.pop()
        self.rates = kinds.pop() == "constant_velocity"
        self.process_kind = trs[0].process.kind
        self._index = [_state_index(tr.load_model, self.padding, self.n_extra, self.rates)
                       for tr in trs]
        base = list(self.padding.names) + [nm for nm in trs[0].model.names
                                           [trs[0].load_model.n_params:]]
        self.names = tuple(base + ([f"{nm}.rate" for nm in base] if self.rates else []))
        with np.errstate(divide="ignore"):
            self._log_prior = np.log(p0)
        self._births: list[Callable | None] = [tr.reinitialise for tr in trs]
        for i, tr in enumerate(trs):
            tr.reinitialise = self._hook(i, death_proposals)
        self._reset_chain()

    # ------------------------------------------------------------------ chain state
    def _reset_chain(self) -> None:
        self._log_alpha: NDArray[np.float64] | None = None
        self._t: float | None = None
        self._last: list[tuple[NDArray[np.float64], NDArray[np.float64]] | None] = \
            [None] * len(self.trackers)

    def reset(self) -> None:
        """Return every tracker to its prior and the chain to its prior probabilities."""
        for tr in self.trackers:
            tr.reset()
        self._reset_chain()

    @property
    def probabilities(self) -> NDArray[np.float64]:
        """Current (filtered) probabilities of the hypotheses, (H,)."""
        la = self._log_prior if self._log_alpha is None else self._log_alpha
        return np.exp(la - logsumexp(la))

    # ------------------------------------------------------------------ re-initialisation
    def _hook(self, i: int, death: bool) -> Callable:
        birth = self._births[i]

        def reinitialise(t, z, theta_pred, n_gated):
            if death:
                src = self._death_source(i)
                if src is not None:
                    new = self._death_proposal(i, src, t, z)
                    if new is not None:
                        return new
                    if self.probabilities[src] >= 0.5 and \
                            reducible(self.trackers[src].load_model, *self._last[src],
                              self._floor) is None:
                        # the most probable hypothesis explains the frame only with all
                        # its loads, all of them distinguishable: this one cannot (no
                        # snapshot fit needed to say so). Two loads at one place (or one
                        # without a detectable force) are one load that dropping either
                        # does not give: the snapshot fit below finds it
                        return None
            if birth is None:
                return None
            return self._with_rates(i, birth(t, z, theta_pred, n_gated))

        return reinitialise

    def _with_rates(self, i: int, new):
        """A birth's θ (mean, cov) as the full state of tracker i: with constant
        velocity, rates of mean zero and the tracker's prior rate covariance — its own
        predicted rates belong to the loads it tracked before (possibly lost, or other
        loads in another order), not to the fitted ones."""
        tr = self.trackers[i]
        n = tr.n_params
        if new is None or tr.n_state == n:
            return new
        x = np.zeros(tr.n_state)
        x[:n] = new[0]
        P = np.array(tr.prior_cov, dtype=float)
        P[:n, :] = 0.0
        P[:, :n] = 0.0
        P[:n, :n] = new[1]
        return x, P

    def _death_source(self, i: int) -> int | None:
        """The most probable hypothesis (at the previous frame) that holds every load of
        hypothesis i and more, if it has a state."""
        lm = self.trackers[i].load_model
        best, p_best = None, -1.0
        probs = self.probabilities
        for j, tr in enumerate(self.trackers):
            o = tr.load_model
            if (j == i or self._last[j] is None or o.n_point < lm.n_point
                    or o.n_dist < lm.n_dist or o.n_loads == lm.n_loads):
                continue
            if probs[j] > p_best:
                best, p_best = j, probs[j]
        return best

    def _death_proposal(self, i: int, j: int, t: float, z: NDArray[np.float64]):
        """The state of hypothesis i from hypothesis j's last estimate, predicted to the
        frame, with loads dropped (θ and, with constant velocity, the kept loads' rates),
        its covariance × PRIOR_INFLATION; the best choice of dropped loads by χ², or
        None when it does not fit the frame (p-value below 1 − gate)."""
        tr, src = self.trackers[i], self.trackers[j]
        lm, lj = tr.load_model, src.load_model
        x, P = self._last[j]
        F, Q = src._transition(max(float(t) - self._t, 0.0))
        x, P = F @ x, F @ P @ F.T + Q
        n_extra = self.n_extra
        extra = lj.n_params + np.arange(n_extra)
        ok = ~np.isnan(z)
        dof = int(ok.sum()) - tr.n_params
        if dof < 1:
            return None
        R = tr.noise_cov[np.ix_(ok, ok)]
        best = None
        for keep_p in itertools.combinations(range(lj.n_point), lm.n_point):
            for keep_d in itertools.combinations(range(lj.n_dist), lm.n_dist):
                blocks = [lj.point_blocks[k] for k in keep_p] + \
                         [lj.dist_blocks[k] for k in keep_d]
                idx = np.concatenate([b.index for b in blocks] + [extra]).astype(int)
                theta = x[idx]
                try:
                    h = tr.model.evaluate(theta[None], jacobian=False).z[0]
                except (ConvergenceError, ValueError):
                    continue
                r = z[ok] - h[ok]
                chi2 = float(r @ np.linalg.solve(R, r))
                if best is None or chi2 < best[0]:
                    best = (chi2, idx)
        if best is None:
            return None
        gate = DEFAULT_GATE if tr.gate is None else tr.gate
        if not chdtrc(dof, best[0]) >= 1.0 - gate:
            return None
        idx = best[1]
        if self.rates:
            idx = np.concatenate([idx, src.n_params + idx])
        cov = guard_covariance(P[np.ix_(idx, idx)] * PRIOR_INFLATION)
        return tr.constraints.clip(x[idx]), cov

    # ------------------------------------------------------------------ stepping
    def _frame_log_likelihood(self, recs: list[dict]) -> NDArray[np.float64]:
        """Emission of the chain at a frame: each tracker's (robust) innovation
        log-likelihood, 0 for all on a dropped frame; a tracker whose update failed
        gets the lowest of the others."""
        ll = np.zeros(len(recs))
        for h, (tr, rec) in enumerate(zip(self.trackers, recs)):
            if rec["dropped"]:
                ll[h] = 0.0
                continue
            if rec["solver_failed"]:
                ll[h] = np.nan
                continue
            nis = rec.get("reacquired_nis", rec["nis"])
            logdet = rec.get("reacquired_logdet", rec["logdet"])
            dof = int(rec["n_valid"])
            thr = nis_threshold(tr.gate, dof)
            ll[h] = robust_log_likelihood(nis, logdet, dof, thr)
        bad = ~np.isfinite(ll)
        if bad.any():
            ll[bad] = np.min(ll[~bad]) if (~bad).any() else 0.0
        return ll

    def _advance(self, t: float, z: ArrayLike | None) -> dict:
        recs = [tr._advance(t, z) for tr in self.trackers]
        ll = self._frame_log_likelihood(recs)
        H = len(self.trackers)
        if self._log_alpha is None:
            log_pi = np.zeros((H, H))
            log_pred = self._log_prior.copy()
        else:
            log_pi = switch_log_matrix(float(t) - self._t, self.switch_rate, H)
            log_pred = logsumexp(self._log_alpha[:, None] + log_pi, axis=0)
        la = log_pred + ll
        norm = float(logsumexp(la))
        self._log_alpha = la - norm
        self._t = float(t)
        self._last = [(rec["x"], rec["P"]) for rec in recs]
        reported = self._reduce(np.exp(self._log_alpha), self._last)
        return {"recs": recs, "ll": ll, "log_alpha": self._log_alpha.copy(),
                "log_pi": log_pi, "log_norm": norm, "reported": reported}

    def _reduce(self, prob, states):
        return reduce_probabilities(self.specs, [tr.load_model for tr in self.trackers],
                                    prob, states, self._floor)

    def _estimate(self, h: int, x: NDArray[np.float64], P: NDArray[np.float64],
                  t: float, diag: dict) -> Estimate:
        tr = self.trackers[h]
        perm = _sort_state(tr.load_model, tr.n_params, tr.n_state, x)
        return Estimate(x[perm], P[np.ix_(perm, perm)], tr.names, tr.load_model, t, diag)

    def step(self, t: float, z: ArrayLike | None) -> Estimate:
        """Process one frame online: every hypothesis' tracker steps, the chain is
        updated, and the filtered estimate of the most probable hypothesis is returned.

        Returns
        -------
        Estimate
            In the most probable hypothesis' own load model (``estimate.loads``), loads
            of a kind ordered by location. Diagnostics: "hypothesis" (its spec),
            "n_loads", "hypothesis_probabilities" (spec -> probability), "nis",
            "rejected", "reacquired" of its tracker.
        """
        out = self._advance(t, z)
        probs = out["reported"]
        h = int(np.argmax(probs))
        rec = out["recs"][h]
        diag = {"hypothesis": self.specs[h], "n_loads": self.trackers[h].load_model.n_loads,
                "hypothesis_probabilities": dict(zip(self.specs, probs.tolist())),
                "nis": rec["nis"], "reacquired": rec["reacquired"],
                "rejected": rec["dropped"] or rec["gated"] or rec["solver_failed"]}
        return self._estimate(h, rec["x"], rec["P"], rec["t"], diag)

    # ------------------------------------------------------------------ offline
    def run(self, times: ArrayLike, measurements: ArrayLike) -> EstimateSeries:
        """Track a recording (continuing from the current state: a new tracker starts
        from the priors).

        Parameters
        ----------
        times : (T,) strictly increasing, s
        measurements : (T, m); NaN rows missing, all-NaN rows dropped frames

        Returns
        -------
        EstimateSeries
            Padded to the largest hypothesis (``load_model``) with ``present`` (T, K),
            ``hypothesis_specs`` (H,) and ``hypothesis_probabilities`` (T, H) —
            smoothed (forward–backward) with ``smooth``, else filtered — and per frame
            the estimate of the most probable hypothesis (RTS-smoothed with
            ``smooth``); absent loads' entries NaN. The probabilities are those of
            the distinguishable loads (:func:`reduce_probabilities`); the chain's own
            are in diagnostics "chain_log_probabilities" (filtered, log) and
            "chain_probabilities" (smoothed). ``log_likelihood`` is the chain's
            total log marginal likelihood. Diagnostics: "hypothesis_log_likelihood"
            (T, H) emissions, "filtered_probabilities" (T, H), "hypothesis_series"
            (spec -> that hypothesis' own EstimateSeries over the whole recording),
            "reacquired" (T,) of the chosen hypothesis' tracker, and with ``smooth``
            "filtered" (the filtered EstimateSeries in the same layout).
        """
        t, Z = self.trackers[0]._check_run(times, measurements)
        T, H = t.size, len(self.trackers)
        fw = [{k: [] for k in ("x", "P", "x_pred_model", "P_pred_model", "F", "reacquired",
                               "nis", "rejected")} for _ in range(H)]
        ll = np.empty((T, H))
        log_alpha = np.empty((T, H))
        filt_prob = np.empty((T, H))
        log_pi = np.empty((T, H, H))
        total = 0.0
        for k in range(T):
            out = self._advance(t[k], Z[k])
            ll[k], log_alpha[k], log_pi[k] = out["ll"], out["log_alpha"], out["log_pi"]
            filt_prob[k] = out["reported"]
            total += out["log_norm"]
            for h, rec in enumerate(out["recs"]):
                d = fw[h]
                for key in ("x", "P", "x_pred_model", "P_pred_model", "F", "reacquired",
                            "nis"):
                    d[key].append(rec[key])
                d["rejected"].append(rec["dropped"] or rec["gated"] or rec["solver_failed"])
        arrays = [{k: np.asarray(v) for k, v in d.items()} for d in fw]
        own = {}
        for h, (tr, d) in enumerate(zip(self.trackers, arrays)):
            xs, Ps = d["x"], d["P"]
            if self.smooth:
                xs, Ps = rts_smooth(d["x"], d["P"], d["x_pred_model"], d["P_pred_model"],
                                    d["F"], breaks=d["reacquired"].astype(bool))
                # a hypothesis' track where it is wrong (lost, widened again and again)
                # can smooth to overflow: keep the filtered moments there
                bad = ~(np.all(np.isfinite(xs), axis=1) & np.all(np.isfinite(Ps), axis=(1, 2)))
                xs[bad], Ps[bad] = d["x"][bad], d["P"][bad]
                xs = tr.constraints.clip(xs)
                Ps = np.stack([tr.constraints.cap(guard_covariance(P)) for P in Ps])
            d["xs"], d["Ps"] = xs, Ps
            own[self.specs[h]] = EstimateSeries(t, xs, Ps, tr.names, tr.load_model,
                                                nis=d["nis"], rejected=d["rejected"],
                                                process=tr.process)
        diag: dict[str, Any] = {"hypothesis_log_likelihood": ll,
                                "filtered_probabilities": filt_prob,
                                "chain_log_probabilities": log_alpha,
                                "hypothesis_series": own, "switch_rate": self.switch_rate,
                                "smoothed": self.smooth}
        filtered = self._layout(t, filt_prob, arrays, "x", "P", total,
                                dict(diag, smoothed=False))
        if not self.smooth:
            return filtered
        # backward recursion of the chain: log β_k = logsumexp_j(π_kj + ℓ_{k+1,j} + β_{k+1,j})
        log_beta = np.zeros((T, H))
        for k in range(T - 2, -1, -1):
            log_beta[k] = logsumexp(log_pi[k + 1] + (ll[k + 1] + log_beta[k + 1])[None, :],
                                    axis=1)
        lg = log_alpha + log_beta
        chain = np.exp(lg - logsumexp(lg, axis=1, keepdims=True))
        prob = np.stack([self._reduce(chain[k], [(d["xs"][k], d["Ps"][k]) for d in arrays])
                         for k in range(T)])
        diag["filtered"] = filtered
        diag["chain_probabilities"] = chain
        return self._layout(t, prob, arrays, "xs", "Ps", total, diag)

    def _layout(self, t, prob, arrays, xkey, Pkey, total, diag) -> EstimateSeries:
        """The padded series of the most probable hypothesis per frame."""
        T = t.size
        n = len(self.names)
        K = self.padding.n_loads
        mean = np.full((T, n), np.nan)
        cov = np.full((T, n, n), np.nan)
        present = np.zeros((T, K), bool)
        nis = np.full(T, np.nan)
        rejected = np.zeros(T, bool)
        reacquired = np.zeros(T, bool)
        choice = np.argmax(prob, axis=1)
        slots = [np.r_[np.arange(tr.load_model.n_point),
                       self.padding.n_point + np.arange(tr.load_model.n_dist)].astype(int)
                 for tr in self.trackers]
        for k in range(T):
            h = int(choice[k])
            tr, d = self.trackers[h], arrays[h]
            x, P = d[xkey][k], d[Pkey][k]
            perm = _sort_state(tr.load_model, tr.n_params, tr.n_state, x)
            idx = self._index[h]
            mean[k, idx] = x[perm]
            cov[k][np.ix_(idx, idx)] = P[np.ix_(perm, perm)]
            present[k, slots[h]] = True
            nis[k], rejected[k] = d["nis"][k], d["rejected"][k]
            reacquired[k] = d["reacquired"][k]
        diag = dict(diag)
        diag["reacquired"] = reacquired
        diag["hypothesis_index"] = choice
        return EstimateSeries(t, mean, cov, self.names, self.padding, nis=nis,
                              log_likelihood=float(total), rejected=rejected,
                              diagnostics=diag, present=present,
                              hypothesis_specs=self.specs, hypothesis_probabilities=prob)
