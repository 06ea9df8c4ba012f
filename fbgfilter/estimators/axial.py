"""``axial="auto"``: whether a point load's axial force is estimated, decided by the data.

The axial force fz of a point load bends the rod only through its lever arm, the
deflection: it is resolved at large deflection and invisible on a straight rod. A
model without it is the simpler one and right for a transverse contact; a model with it
is needed for an oblique load (needle insertion, a tip pushed along the rod), where
leaving it out moves the fitted location by centimetres with a small reported σ.

One frame (:func:`choose_axial_variant`, used by ``estimate_snapshot(...,
axial="auto")`` for a fixed spec and for every hypothesis of ``loads="auto"``):

1. the hypothesis is fitted without the axial forces its spec does not name (its
   *base*);
2. a **score test** at that fit predicts the evidence of each *axial variant* (the same
   loads with 1..K of its K point loads axial) without fitting it: with the Jacobian of
   the all-axial model at the base fit (fz = 0, one rod solve with sensitivities), the
   linearised model gives for the axial forces S of a variant the profiled score g̃ and
   information I_S (Schur complement), and with their prior N(0, τ² I), τ =
   ``force_scale``, the exact Bayes factor of the linear-Gaussian model

       log B_S = ½ g̃ᵀ (I_S + τ⁻² I)⁻¹ g̃ − ½ log det(I + τ² I_S)

   (plus the exchangeability factors of the evidence, :mod:`.snapshot_posterior`);
3. when the base fits (χ² p-value ≥ ``AXIAL_P_VALUE``) and no variant's predicted
   log Bayes factor reaches ``AXIAL_SCREEN_LOG_BF``, the base is kept without another
   fit: the variants' probabilities are the predicted ones ("screened"). With
   ``loads="auto"`` the prediction is compared with the best hypothesis, and a base
   that neither fits nor leads has its variants fitted only when their predicted gain
   × (1 + ``AXIAL_PREDICTION_SLACK``) comes near the best (the linearisation
   underestimates far from the linear regime: by 0–12 % on the oblique loads of
   tests/test_axial.py, whose predicted gains are hundreds of nats);
4. otherwise every variant is fitted (from the score test's Gauss–Newton step and from
   the cold starts) and the Laplace evidences (or BIC) decide, as between the
   hypotheses of ``loads="auto"`` — among the base and the variants that *fit* (χ²
   p-value ≥ ``AXIAL_P_VALUE``): an axial force that does not make the model fit the
   frame is absorbing something else (gross errors, a load the spec lacks) and would be
   a confident wrong value, so such a variant is "rejected" and the misfit stays the
   base's to report. So is one that compresses a load to near its Euler buckling load
   (:func:`beyond_buckling`: the equilibrium is not unique there and the Laplace
   evidence diverges), and a variant is chosen only when the axial forces it adds are
   significant in its own posterior (|fz| / σ ≥ ``AXIAL_MIN_SIGNIFICANCE``): the
   Laplace evidence of a weakly identified fz (3–4 gratings) is not to be trusted
   alone.

A recording (:func:`choose_axial_recording`, used by ``track(..., axial="auto")``)
decides once: the same per-frame comparison on a few informative frames spread over the
recording (``AXIAL_FRAMES``: in each of as many equal stretches the frame with the
largest median whitened measurement), their log evidences summed per variant — the evidence of a
model whose θ is free in each frame — and the variant with the largest sum is tracked.
The decision is :class:`AxialChoice`, in ``diagnostics["axial"]`` of the estimate or the
series. With the default tuning, ``track`` first screens it without a fit
(:func:`screen_axial_recording`): the score test's linear Bayes factors at 8 informative
frames of the tuning's following EKF pass; only when that cannot keep the base with
confidence does the snapshot comparison run.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import combinations
from math import lgamma
from typing import Any, Callable, Mapping

import numpy as np
from numpy.typing import NDArray

from ..estimate import Estimate
from ..loads import LoadModel
from ..rod import ConvergenceError
from .snapshot_problem import (FORCE_SCALE, Problem, location_and_force_index,
                               weak_prior_information)

__all__ = ["AxialChoice", "AXIAL_BUCKLING_FRACTION", "AXIAL_MIN_SIGNIFICANCE", "AXIAL_P_VALUE", "AXIAL_SCREEN_LOG_BF",
           "AXIAL_FRAMES", "AXIAL_DECISIVE_LOG_BF", "AXIAL_ROWS_PER_PARAMETER", "axial_unsupported_reason",
           "axial_variants", "check_axial", "score_test", "choose_axial_variant",
           "choose_axial_recording", "informative_frames", "posterior_probabilities",
           "linear_bayes_factors", "screen_axial_recording"]

#: a base fit with a χ² p-value below this is refitted with its axial variants
#: whatever the score test predicts (the linearisation at a fit that does not fit the
#: data is not to be trusted)
AXIAL_P_VALUE = 1e-3
#: a fitted axial variant that compresses a point load to this fraction of the Euler
#: buckling load of the clamped column up to it is rejected (:func:`beyond_buckling`)
AXIAL_BUCKLING_FRACTION = 0.9
#: an axial variant is chosen only when each axial force it adds is at least this many
#: of its own σ from zero (a Wald test beside the evidence): on a 4-grating needle
#: with a transverse tip load, 3.7 % of 300 frames otherwise "found" a tension of
#: 1–3 N (|fz| / σ 1.4–2.9) by a Laplace log Bayes factor just above ln 10 — the
#: posterior of a weakly identified fz is far from Gaussian there
AXIAL_MIN_SIGNIFICANCE = 3.0
#: a variant whose predicted log Bayes factor against the base is below this (posterior
#: probability below ~5 %) is not fitted when the base fits
AXIAL_SCREEN_LOG_BF = -3.0
#: a base that does not fit and does not lead (``loads="auto"``) has its variants fitted
#: when their predicted gain, × (1 + this), comes near the best hypothesis: far from the
#: linear regime the score test underestimates the gain (by up to 12 % on the oblique
#: loads of tests/test_axial.py)
AXIAL_PREDICTION_SLACK = 0.5
#: frames of a recording compared by ``track(..., axial="auto")``
AXIAL_FRAMES = 8
#: an axial variant is chosen over its base only when its log Bayes factor exceeds this
#: (Jeffreys' "strong" evidence, a factor of 10). On 3-4 gratings under a transverse load
#: fz is weakly determined, its Laplace evidence pays almost no Occam factor and noise
#: alone gives it log Bayes factors of 1-1.5 against the base in a few frames of ten;
#: a real axial force scores in the tens to thousands (tests/test_axial.py). With
#: weaker evidence the simpler model is kept; the posterior probabilities are reported
#: as they are
AXIAL_DECISIVE_LOG_BF = float(np.log(10.0))
#: axial variants are compared only on frames with at least this many valid rows per
#: parameter of the variant: on fewer (e.g. 3 gratings, 6 rows, for "pointz:1") a tip
#: load with a large axial force and a larger transverse one mimics a transverse load
#: and the Laplace evidence, at the location's bound, cannot tell them apart
AXIAL_ROWS_PER_PARAMETER = 2


def axial_unsupported_reason(n_params: int, n_valid: int) -> str | None:
    """Why a frame with ``n_valid`` rows cannot compare an axial variant of
    ``n_params`` parameters (None when it can)."""
    if AXIAL_ROWS_PER_PARAMETER * n_params > n_valid:
        return (f"axial variant not compared: {n_valid} valid rows for {n_params} "
                f"parameters (fewer than {AXIAL_ROWS_PER_PARAMETER} per parameter)")
    return None


@dataclass(frozen=True)
class AxialChoice:
    """Which point loads carry an estimated axial force, and why (``axial="auto"``).

    Attributes
    ----------
    spec : str
        The chosen load spec (e.g. "pointz:1": the axial force is estimated).
    base : str
        The spec without the axial forces it was not asked for (e.g. "point:1").
    axial : bool
        True when the chosen spec has more axial point loads than ``base``.
    log_evidence : mapping {spec: float}
        Log evidence (or −BIC/2 with ``criterion="bic"``) of the base and of each axial
        variant; a recording's is the sum over ``frames`` relative to the base. Screened
        variants have the score test's prediction.
    probabilities : mapping {spec: float}
        Posterior probability of each (equal prior odds; 0 for a rejected variant).
    fitted : tuple of str
        The variants that were fitted; the others were screened by the score test
        (for a recording: the variants compared).
    rejected : tuple of str
        Fitted variants that do not fit the frame either (χ² p-value below
        ``AXIAL_P_VALUE``): never chosen.
    frames : tuple of int
        For a recording: the frames compared (empty for one frame).
    insignificant : tuple of str
        Fitted variants that fit but whose added axial forces are within
        ``AXIAL_MIN_SIGNIFICANCE`` of their own σ from zero: never chosen, whatever their
        evidence (their probabilities are the evidence's).
    """

    spec: str
    base: str
    axial: bool
    log_evidence: Mapping[str, float] = field(default_factory=dict)
    probabilities: Mapping[str, float] = field(default_factory=dict)
    fitted: tuple[str, ...] = ()
    rejected: tuple[str, ...] = ()
    frames: tuple[int, ...] = ()
    insignificant: tuple[str, ...] = ()


def check_axial(axial) -> bool | str:
    """``axial`` as True, False or "auto"; ValueError otherwise."""
    if isinstance(axial, (bool, np.bool_)):
        return bool(axial)
    if isinstance(axial, str) and axial.strip().lower() == "auto":
        return "auto"
    raise ValueError(f"axial must be True, False or 'auto', got {axial!r}")


def axial_variants(lm: LoadModel) -> list[LoadModel]:
    """The load model with 1, 2, ... more of its point loads axial (none when every
    point load is already axial)."""
    return [lm.with_axial(j) for j in range(lm.n_axial + 1, lm.n_point + 1)]


def posterior_probabilities(score: Mapping[str, float], rejected: tuple[str, ...] = ()
                   ) -> dict[str, float]:
    """Posterior probabilities from log scores (equal prior odds); rejected variants
    (which do not fit the frame) get 0."""
    s = np.array([-np.inf if k in rejected else v for k, v in score.items()], dtype=float)
    if not np.isfinite(s).any():
        s = np.array(list(score.values()), dtype=float)
    w = np.exp(s - np.max(s))
    w /= w.sum()
    return {k: float(p) for k, p in zip(score, w)}


def score_test(prob_full: Problem, lm_base: LoadModel, theta: NDArray[np.float64],
               base_moment: NDArray[np.float64] | None, force_scale: float,
               criterion: str = "evidence") -> dict[str, tuple[float, NDArray[np.float64]]]:
    """Predicted log Bayes factor of each axial variant of ``lm_base`` against it, from
    the linearisation at the base fit, and the Gauss–Newton start of each variant.

    Parameters
    ----------
    prob_full : Problem
        The all-axial hypothesis of the same loads in this frame.
    lm_base : LoadModel
    theta : (n_base,)
        The base fit.
    base_moment : (3,) or None
        Its base moment (warm start of the one rod solve).
    force_scale : float
        Prior standard deviation τ of an axial force, N.
    criterion : {"evidence", "bic"}
        "bic": the prediction is −ΔBIC/2 instead.

    Returns
    -------
    {variant spec: (log Bayes factor, θ start of the variant (n_variant,))}; empty when
    the rod solve fails.
    """
    lm_full = prob_full.lm
    th_full = lm_full.join(lm_base.split(theta))
    phi = prob_full.phi(th_full)
    m0 = None if base_moment is None or not np.all(np.isfinite(base_moment)) \
        else np.asarray(base_moment, dtype=float).reshape(1, 3)
    try:
        r, J, _ = prob_full.evaluate(phi[None, :], m0)
    except ConvergenceError:
        return {}
    m = prob_full.data.n_valid
    r, J = r[0, :m], J[0, :m]
    if not np.all(np.isfinite(r)):
        return {}
    H = J.T @ J + np.diag(weak_prior_information(prob_full, force_scale))
    g = J.T @ r                                   # gradient of ½χ²
    out: dict[str, tuple[float, NDArray[np.float64]]] = {}
    for spec, (logbf, _, S, A, step) in linear_bayes_factors(
            H, g, lm_full, lm_base, m, force_scale, criterion).items():
        th_v = th_full.copy()
        th_v[A] += step
        variant = next(v for v in axial_variants(lm_base) if v.spec == spec)
        # θ of the variant's layout: the loads made axial move to its axial blocks
        base_axial = set(range(lm_base.n_plain, lm_base.n_point))
        parts = lm_full.split(th_v)
        keep = [p if (i in S or i in base_axial) else
                type(p)(p.kind, p.location, p.force, width=p.width, fz=None)
                for i, p in enumerate(parts)]
        out[spec] = (float(logbf), variant.join(keep))
    return out


def linear_bayes_factors(H: NDArray[np.float64], g: NDArray[np.float64], lm_full: LoadModel,
                         lm_base: LoadModel, m: int, force_scale: float,
                         criterion: str = "evidence"
                         ) -> dict[str, tuple[float, float, tuple[int, ...], list[int],
                                              NDArray[np.float64]]]:
    """The linear-Gaussian log Bayes factor of each axial variant of ``lm_base`` from
    the Gauss–Newton information ``H`` (N, N) and gradient ``g`` (N,) of ½χ² of the
    all-axial model ``lm_full`` at a point with fz = 0 (module docstring, step 2).

    The first ``lm_full.n_params`` entries are ``lm_full``'s θ (or φ); entries beyond
    (e.g. a temperature change "dT") are free parameters of every variant. ``m``:
    measurement rows (BIC).

    Returns
    -------
    {variant spec: (log Bayes factor, its Occam term ½ log det(I + τ² I_S) (0 for BIC),
    the point loads S made axial, the free indices A, the Gauss–Newton step on A)}
    """
    fz_all = [b.axial for b in lm_full.point_blocks]
    base_axial = set(range(lm_base.n_plain, lm_base.n_point))
    plain = [i for i in range(lm_full.n_point) if i not in base_axial]
    fixed = [fz_all[i] for i in plain]             # fz = 0 in the base
    free = [k for k in range(H.shape[0]) if k not in fixed]
    out = {}
    tau2 = float(force_scale) ** 2
    n_m = max(m, 1)
    for variant in axial_variants(lm_base):
        extra = variant.n_axial - lm_base.n_axial
        best = None
        for S in combinations(plain, extra):
            s_idx = [fz_all[i] for i in S]
            R = free
            A = R + s_idx
            HRR = H[np.ix_(R, R)]
            HSR = H[np.ix_(s_idx, R)]
            X = np.linalg.solve(HRR, np.column_stack([HSR.T, g[R]]))
            I_S = H[np.ix_(s_idx, s_idx)] - HSR @ X[:, :-1]
            g_S = g[s_idx] - HSR @ X[:, -1]
            I_S = 0.5 * (I_S + I_S.T)
            if criterion == "bic":
                occam = 0.5 * extra * np.log(n_m)
                logbf = 0.5 * float(g_S @ np.linalg.solve(I_S, g_S)) - occam
                occam = 0.0
            else:
                post = I_S + np.eye(extra) / tau2
                occam = 0.5 * float(np.linalg.slogdet(np.eye(extra) + tau2 * I_S)[1])
                logbf = 0.5 * float(g_S @ np.linalg.solve(post, g_S)) - occam
            if best is None or logbf > best[0]:
                # the Gauss–Newton step with the variant's parameters free
                step = -np.linalg.solve(H[np.ix_(A, A)], g[A])
                best = (logbf, occam, S, A, step)
        assert best is not None
        logbf, occam, S, A, step = best
        # exchangeable loads within a kind (the evidence's K! labellings)
        if criterion == "evidence":
            exch = (lgamma(variant.n_plain + 1) + lgamma(variant.n_axial + 1)
                    - lgamma(lm_base.n_plain + 1) - lgamma(lm_base.n_axial + 1))
            logbf += exch
            occam -= exch
        out[variant.spec] = (float(logbf), float(occam), S, A, step)
    return out


def _score(est: Estimate, criterion: str) -> float:
    d = est.diagnostics
    return float(d["log_evidence"]) if criterion == "evidence" else -0.5 * float(d["bic"])


def choose_axial_variant(base: Estimate, prob_full: Problem, *,
                         fit_variant: Callable[[str, NDArray[np.float64]], Estimate],
                         force_scale: float, criterion: str = "evidence",
                         best_other: float = -np.inf
                         ) -> tuple[Estimate, AxialChoice, list[Estimate]]:
    """The base estimate or one of its axial variants (module docstring, steps 2–4).

    Parameters
    ----------
    base : Estimate
        The base fit, with "log_evidence", "bic", "p_value" and "base_moment" in its
        diagnostics.
    prob_full : Problem
        The all-axial hypothesis of the same loads in this frame.
    fit_variant : callable (spec, θ start) -> Estimate
        Fits a variant (from that start and the cold starts).
    force_scale : float
    criterion : {"evidence", "bic"}
    best_other : float
        The best score of competing hypotheses (``loads="auto"``): a variant is fitted
        when its prediction comes within ``-AXIAL_SCREEN_LOG_BF`` of the better of this
        and the base.

    Returns
    -------
    (chosen Estimate, AxialChoice, the fitted variants' Estimates that fit the frame)
    """
    lm0 = base.load_model
    d = base.diagnostics
    z0 = _score(base, criterion)
    pred = score_test(prob_full, lm0, np.asarray(base.theta), d.get("base_moment"),
                      force_scale, criterion)
    scores = {lm0.spec: z0}
    plausible = _fits(base)
    ref = max(z0, best_other)
    # a base that does not fit has its variants fitted whatever the prediction when it
    # leads (a fixed spec; the best hypothesis of "auto"); a trailing one only when the
    # prediction, which underestimates far from the linear regime, comes near the lead
    leads = z0 >= best_other
    slack = 1.0 if plausible else 1.0 + AXIAL_PREDICTION_SLACK
    to_fit = [s for s, (lb, _) in pred.items()
              if (leads and not plausible) or z0 + slack * lb >= ref + AXIAL_SCREEN_LOG_BF]
    if not pred and not plausible and leads:
        # no score test (failed rod solve): fit every variant from its cold starts
        to_fit = [v.spec for v in axial_variants(lm0)]
    fitted: list[Estimate] = []
    for v in axial_variants(lm0):
        s = v.spec
        if s in to_fit:
            start = pred[s][1] if s in pred else v.join(lm0.split(np.asarray(base.theta)))
            est = fit_variant(s, start)
            fitted.append(est)
            scores[s] = _score(est, criterion)
        elif s in pred:
            scores[s] = z0 + pred[s][0]
    rod = prob_full.model.rod
    valid = [e for e in fitted if _fits(e) and not beyond_buckling(e, rod)]
    rejected = tuple(e.load_model.spec for e in fitted if e not in valid)
    fits = [e for e in valid if axial_significance(e, lm0) >= AXIAL_MIN_SIGNIFICANCE]
    insignificant = tuple(e.load_model.spec for e in valid if e not in fits)
    probs = posterior_probabilities(scores, rejected)
    fitted_scores = {lm0.spec: z0, **{e.load_model.spec: _score(e, criterion) for e in fits}}
    chosen_spec = max(fitted_scores, key=fitted_scores.get)
    if fitted_scores[chosen_spec] - z0 < AXIAL_DECISIVE_LOG_BF:
        chosen_spec = lm0.spec  # not decisive: keep the simpler model
    chosen = base if chosen_spec == lm0.spec else \
        next(e for e in fits if e.load_model.spec == chosen_spec)
    choice = AxialChoice(chosen_spec, lm0.spec, chosen_spec != lm0.spec, scores, probs,
                         tuple(e.load_model.spec for e in fitted), rejected,
                         insignificant=insignificant)
    return chosen, choice, fits


def axial_significance(est: Estimate, base: LoadModel) -> float:
    """How far from zero, in its own σ, the weakest of the axial forces a variant adds
    to its base is: the k-th largest |fz| / σ_fz of the variant, k the number of axial
    point loads it adds (inf when it adds none)."""
    lm = est.load_model
    k = lm.n_axial - base.n_axial
    if k <= 0:
        return float("inf")
    th = np.asarray(est.mean, dtype=float)
    sd = np.sqrt(np.maximum(np.diag(np.asarray(est.cov, dtype=float)), 0.0))
    z = sorted((abs(th[b.axial]) / sd[b.axial] if sd[b.axial] > 0 else np.inf
                for b in lm.point_blocks if b.axial is not None), reverse=True)
    return float(z[k - 1]) if len(z) >= k else 0.0


def beyond_buckling(est: Estimate, rod: Any) -> bool:
    """Does a fitted variant compress a point load to ``AXIAL_BUCKLING_FRACTION`` or
    more of the Euler buckling load of the clamped column up to it, π² EI / (4 s²)?

    The compression at a point load at s is −Σ fz of the axial point loads at or
    beyond s (fz < 0 pushes towards the base, docs/conventions.md). Near and beyond
    buckling the rod's equilibrium is not unique: a buckled branch with almost no
    transverse force explains a bent rod, the curvature's sensitivity to the
    transverse force diverges and the Laplace evidence with it (seen: a transverse
    0.09 N tip load on a 4-grating needle "found" as fz = −0.96 N, 1.5 × the buckling
    load, with fx, fy ≈ 0 ± 0.1 mN and a log Bayes factor of +320). Such a variant is
    rejected like one that does not fit."""
    lm = est.load_model
    blocks = [b for b in lm.point_blocks if b.axial is not None]
    if not blocks:
        return False
    th = np.asarray(est.mean, dtype=float)
    loc = np.array([th[b.location] for b in blocks])
    fz = np.array([th[b.axial] for b in blocks])
    for s_i in loc:
        compression = -float(np.sum(fz[loc >= s_i]))
        critical = np.pi ** 2 * float(rod.EI) / (4.0 * max(float(s_i), 1e-12) ** 2)
        if compression >= AXIAL_BUCKLING_FRACTION * critical:
            return True
    return False


def _fits(est: Estimate) -> bool:
    """Does a fitted variant fit its frame (χ² p-value ≥ AXIAL_P_VALUE)? (Whether the
    optimiser flagged convergence does not matter here: a fit that explains the data
    does.)"""
    p = est.diagnostics.get("p_value", np.nan)
    return bool(np.isfinite(p) and p >= AXIAL_P_VALUE)


def choose_axial_recording(frames: NDArray[np.int64],
                           compare: Callable[[int], AxialChoice | None],
                           base: LoadModel) -> AxialChoice:
    """One decision for a recording: the per-frame comparisons (``compare(k)``, None for
    a frame that could not be fitted) summed per variant (module docstring).

    A variant missing from a frame's comparison (screened without a prediction) counts
    with the frame's lowest score, and a rejected one (it does not fit that frame
    either) at most with the base's: neither supports the axial force.
    """
    total = {base.spec: 0.0, **{v.spec: 0.0 for v in axial_variants(base)}}
    used = []
    for k in frames:
        ch = compare(int(k))
        if ch is None:
            continue
        lo = min(ch.log_evidence.values())
        z0 = float(ch.log_evidence[base.spec])
        for s in total:
            z = float(ch.log_evidence.get(s, lo))
            unsupported = s in ch.rejected or s in ch.insignificant
            total[s] += (min(z, z0) if unsupported else z) - z0
        used.append(int(k))
    if not used:
        return AxialChoice(base.spec, base.spec, False, {}, {}, (), (), ())
    spec = max(total, key=total.get)
    if total[spec] - total[base.spec] < AXIAL_DECISIVE_LOG_BF:
        spec = base.spec  # not decisive: keep the simpler model
    return AxialChoice(spec, base.spec, spec != base.spec, total,
                       posterior_probabilities(total),
                       tuple(s for s in total if s != base.spec), (), tuple(used))


def informative_frames(Z: NDArray[np.float64], n: int = AXIAL_FRAMES,
                       scale: NDArray[np.float64] | None = None) -> NDArray[np.int64]:
    """Up to ``n`` frames of a recording (T, m) spread over it: in each of n equal
    stretches the frame with the largest median |scaled measurement| (NaN ignored; the
    median, so that a frame with a few gross errors does not look informative)."""
    Zs = np.asarray(Z, dtype=float)
    if scale is not None:
        Zs = Zs / scale
    empty = np.all(np.isnan(Zs), axis=1)
    norm = np.full(Zs.shape[0], -np.inf)
    if (~empty).any():
        norm[~empty] = np.nanmedian(np.abs(Zs[~empty]), axis=1)
    T = Zs.shape[0]
    out = []
    for chunk in np.array_split(np.arange(T), min(n, T)):
        if chunk.size and np.isfinite(norm[chunk]).any():
            out.append(int(chunk[np.argmax(norm[chunk])]))
    return np.asarray(out, dtype=np.int64)


def screen_axial_recording(model_full, Z: NDArray[np.float64], theta: NDArray[np.float64],
                           frames: NDArray[np.int64], lm_base: LoadModel, *,
                           force_scale: float = FORCE_SCALE) -> AxialChoice | None:
    """A recording's axial decision from the linearised evidence at points already
    known — e.g. the tuning's following EKF pass — without a snapshot fit; None when
    it cannot decide (then :func:`choose_axial_recording` decides by fitting).

    At each frame k of ``frames`` the all-axial model ``model_full`` (its R) is solved
    once, with sensitivities, at θ_k of the base (fz = 0), and
    :func:`linear_bayes_factors` gives each variant's predicted log Bayes factor
    (the base's location, forces and any "dT" profiled out — exact for the linearised
    model whatever the base point). The base is kept without any fit when, for every
    variant, the sum over the frames of (1 + ``AXIAL_PREDICTION_SLACK``) × the
    predicted gain minus the Occam term stays below ``AXIAL_DECISIVE_LOG_BF``: even a
    prediction that underestimates the gain by a third (the linearisation does by at
    most 12 % on the oblique loads of tests/test_axial.py) would not make the variant
    win. It cannot decide when a frame's linearised base fit does not fit (χ² p-value
    below ``AXIAL_P_VALUE``), when a rod solve fails, or when no frame is usable.

    Parameters
    ----------
    model_full : MeasurementModel
        The all-axial model of the same loads (with noise_cov); its θ is the load
        model's followed by any extra entries ("dT").
    Z : (K, m)
        The frames' model-space measurements.
    theta : (K, n_base)
        θ of the base model at the frames (load parameters, then the extra entries).
    frames : (K,) int
        The frames' indices in the recording (reported in the choice).
    lm_base : LoadModel
    force_scale : float
        Prior standard deviation τ of an axial force, N.
    """
    from scipy.special import chdtrc

    lm_full = model_full.load_model
    variants = axial_variants(lm_base)
    if not variants or len(frames) == 0:
        return None
    n_l = lm_base.n_params
    th = np.asarray(theta, dtype=float)
    full = np.array([np.concatenate([lm_full.join(lm_base.split(row[:n_l])), row[n_l:]])
                     for row in th])
    try:
        ev = model_full.evaluate(full, jacobian=True)
    except ConvergenceError:
        return None
    R = np.asarray(model_full.noise_cov, dtype=float)
    # the weak prior of the snapshot's evidence on the load parameters (locations
    # 12/L², forces 1/τ²); none on extra entries
    n_full = full.shape[1]
    prior = np.zeros(n_full)
    loc, frc, fpl = location_and_force_index(lm_full)
    prior[loc] = 12.0 / lm_full.length ** 2
    prior[frc] = prior[fpl] = 1.0 / force_scale ** 2
    base_free = [k for k in range(n_full)
                 if k not in {b.axial for b in lm_full.point_blocks[:lm_base.n_plain]}]
    total = {v.spec: 0.0 for v in variants}
    bound = {v.spec: 0.0 for v in variants}
    for k in range(full.shape[0]):
        z = np.asarray(Z[k], dtype=float)
        v = np.isfinite(z)
        if not np.all(np.isfinite(ev.z[k])):
            return None
        L = np.linalg.cholesky(R[np.ix_(v, v)])
        r = np.linalg.solve(L, ev.z[k][v] - z[v])
        J = np.linalg.solve(L, ev.jacobian[k][v])
        H = J.T @ J + np.diag(prior)
        g = J.T @ r
        m = int(v.sum())
        # χ² of the base's Gauss–Newton fit from this point (fz held at 0)
        Hb = J[:, base_free].T @ J[:, base_free]
        gb = g[base_free]
        chi2 = float(r @ r - gb @ np.linalg.lstsq(Hb, gb, rcond=None)[0])
        if not chdtrc(max(m - len(base_free), 1), max(chi2, 0.0)) >= AXIAL_P_VALUE:
            return None
        for spec, (logbf, occam, *_) in linear_bayes_factors(
                H, g, lm_full, lm_base, m, force_scale).items():
            total[spec] += logbf
            bound[spec] += (1.0 + AXIAL_PREDICTION_SLACK) * (logbf + occam) - occam
    if max(bound.values()) >= AXIAL_DECISIVE_LOG_BF:
        return None
    scores = {lm_base.spec: 0.0, **total}
    return AxialChoice(lm_base.spec, lm_base.spec, False, scores,
                       posterior_probabilities(scores), (), (),
                       tuple(int(f) for f in frames))
