"""Load-count selection (``loads="auto"``): hypotheses compared by their evidence.

Every hypothesis with 0..``k_max`` loads (point and distributed) is fitted and compared
by its Laplace evidence (or BIC; :mod:`.snapshot_posterior`); the result is the most
probable hypothesis' estimate, with every hypothesis (:class:`Hypothesis`) and its
posterior probability in ``diagnostics["hypotheses"]``. Hypotheses are fitted with
fewer loads first. Cold, once a hypothesis fits the data (χ² p-value ≥
``SCREEN_P_VALUE``), every hypothesis with more loads is first fitted quickly from its
greedy starts only; if that fit is already far below the best log evidence
(``PRUNE_MARGIN``, allowing for its remaining Gauss–Newton improvement) it is not
refined (``diagnostics["pruned"]``), otherwise it gets all its starts. The starts with
the forces scaled up are not used by "auto" (see ``AUTO_SCALED_START``). Warm (from
the previous frame's estimate), the other hypotheses start from the chosen one's loads
when the leading hypothesis changes. Hypotheses the frame cannot support (more
parameters than valid measurements, loads that cannot be located from the valid
stations: :mod:`.identifiability`) are not fitted; ``diagnostics["skipped_hypotheses"]``
names them and ``diagnostics["skipped_reasons"]`` says why.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..estimate import Estimate
from ..loads import LoadModel
from .identifiability import unsupported_reason
from .segmentation import hypothesis_specs
from .snapshot_posterior import make_estimate, log_evidence
from .snapshot_problem import FrameData, Problem, fit_acceptable
from .snapshot_runner import RACE_ITERATIONS, RACE_ITERATIONS_WARM, Runner, nested_start, \
    warm_start_for

#: "auto": a hypothesis whose log evidence is this far below the best after the race
#: (allowing for its remaining Gauss–Newton improvement) is not refined further
PRUNE_MARGIN = 3.0
#: "auto": convergence tolerance (½χ²) and iteration limit of the hypotheses while they
#: are compared; the chosen one is then refined to the full ``tol`` / ``max_iter``
AUX_TOL = 1e-2
AUX_MAX_ITER = 12
#: with warm starts (tracking) the hypotheses other than the chosen one are refined a
#: few iterations per frame only (see ``RACE_ITERATIONS_WARM``)
AUX_MAX_ITER_WARM = 6
#: "auto", cold: a hypothesis is first fitted only from its greedy starts (``Runner.screen``)
#: when a hypothesis with fewer loads fits with a χ² p-value at least this; it gets the
#: full set of starts unless that quick fit is already pruned (PRUNE_MARGIN)
SCREEN_P_VALUE = 1e-3
#: "auto": include the segmentation start with the forces scaled up. Off: with the
#: large-deflection segmentation basis, leaving it out changed neither the chosen
#: hypothesis nor its fit (½χ² within 0.05) on 300 seeded frames with 0–2 loads of the
#: benchmark's range, and it costs about a quarter of the rod solves; fixed hypotheses
#: keep it
AUTO_SCALED_START = False


@dataclass(frozen=True, eq=False)
class Hypothesis:
    """One load hypothesis compared by ``estimate_snapshot(..., loads="auto")``.

    Attributes
    ----------
    spec : str
        e.g. "none", "point:1", "point:1+dist:1".
    n_params : int
    log_evidence : float
        Laplace approximation of log p(y | hypothesis) (prior in the module docstring).
    bic : float
        χ² + n ln(m) at the estimate (m valid measurements).
    probability : float
        Posterior probability among the compared hypotheses (by ``criterion``).
    estimate : Estimate
        The hypothesis' estimate.
    """

    spec: str
    n_params: int
    log_evidence: float
    bic: float
    probability: float
    estimate: Estimate


def _screen_eligible(runner: "Runner", prob: Problem, fitted) -> bool:
    """Screen a hypothesis (quick fit first, :meth:`Runner.screen`)? When a fitted
    hypothesis with fewer loads already explains the data (χ² p-value ≥
    SCREEN_P_VALUE)."""
    if runner.solver != "lm" or prob.lm.n_loads < 1:
        return False
    return any(e[1].lm.n_loads < prob.lm.n_loads and fit_acceptable(e[1], e[2], SCREEN_P_VALUE)
               for e in fitted)



def estimate_auto(runner: Runner, data: FrameData, L: float, *,
                  hypotheses: Sequence[str] | None, k_max: int, kinds: tuple[str, ...],
                  axial: bool, initial: Estimate | None, tol: float,
                  warm_check: float | None, criterion: str, force_scale: float,
                  solver: str, time: float | None) -> Estimate:
    """The "auto" estimate: every hypothesis fitted and compared (see the module
    docstring); the most probable one's estimate with all of them in its
    diagnostics."""
    specs = list(hypotheses) if hypotheses is not None else hypothesis_specs(k_max, kinds)
    specs = [LoadModel.from_spec(s, L, axial=axial).spec for s in specs]
    specs = list(dict.fromkeys(specs))
    # hypotheses this frame cannot support (too many parameters, loads that cannot be
    # located from the valid stations) are not fitted; their reasons are reported
    reasons = {s: unsupported_reason(LoadModel.from_spec(s, L, axial=axial), data.stations,
                                     data.rows) for s in specs}
    skipped = [s for s in specs if reasons[s] is not None]
    specs = [s for s in specs if reasons[s] is None]
    if not specs:
        raise ValueError("no hypothesis can be supported by this frame: "
                         + "; ".join(f"{s}: {reasons[s]}" for s in skipped))

    # hypotheses are compared at a looser tolerance (their log evidence to ~0.01); the
    # chosen one is then refined to ``tol``
    aux_tol = max(float(tol), AUX_TOL)

    def fit_all(use_warm: bool):
        runner.fitted = {}
        entries: dict[str, list] = {}
        best_z = -np.inf
        # fewer loads first: their fits are the bases of the greedy starts and decide
        # whether hypotheses with more loads are screened (stable: ties keep their order)
        for s in sorted(specs, key=lambda x: LoadModel.from_spec(x, L).n_loads):
            prob = runner.problem(s)
            warm = warm_start_for(initial, s) if use_warm else None
            fit, screened = None, False
            if not use_warm and _screen_eligible(runner, prob, entries.values()):
                fit = runner.screen(prob, tol=aux_tol)
                z = log_evidence(prob, fit, force_scale, secant=False)[0]
                screened = z + 10.0 * fit.decrement + 2.0 < best_z - PRUNE_MARGIN
                if not screened:
                    fit = None
            if fit is None:
                starts, labels, m0 = runner.starts(prob, warm, scaled=AUTO_SCALED_START)
                if use_warm:
                    nest = nested_start(initial.load_model, initial.theta, prob.lm,
                                        None if warm is None else warm[0], runner.spacing())
                    if nest is not None and warm is not None:
                        starts, labels, m0 = starts + [nest], labels + ["warm:nested"], None
                    elif nest is not None:
                        # no own warm start: the chosen hypothesis' loads instead of a cold
                        # start
                        starts, labels, m0 = [nest], ["warm:nested"], None
                        warm = (nest, None)
                iters = RACE_ITERATIONS_WARM if warm is not None else RACE_ITERATIONS
                fit = runner.race(prob, starts, labels, m0, iters, tol=aux_tol)
            z = log_evidence(prob, fit, force_scale, secant=False)[0]
            best_z = max(best_z, z)
            runner.fitted[s] = (prob, fit)
            entries[s] = [s, prob, fit, warm is not None, z, screened]
        out = []
        for s in specs:
            _, prob, fit, warm, lz, screened = entries[s]
            if not screened and (fit.converged
                                 or lz + 10.0 * fit.decrement + 2.0 >= best_z - PRUNE_MARGIN):
                fit = runner.finish(prob, fit, tol=aux_tol,
                                    max_iter=AUX_MAX_ITER_WARM if warm else AUX_MAX_ITER)
                if not warm:
                    fit = runner.escape(prob, fit, max_iter=AUX_MAX_ITER, tol=aux_tol)
            else:
                fit.pruned = True
            z, bic, chi2 = log_evidence(prob, fit, force_scale)
            out.append((s, prob, fit, z, bic, chi2, False, warm))
        return out

    def score_of(t):
        return t[3] if criterion == "evidence" else -0.5 * t[4]

    def renest(results, ref):
        """Re-fit the other hypotheses from the loads of ``ref`` (a new leader)."""
        s_ref, prob_ref, fit_ref = ref[0], ref[1], ref[2]
        th_ref = prob_ref.theta(fit_ref.phi)
        out = []
        for t in results:
            s, prob, fit = t[0], t[1], t[2]
            nest = None
            if s != s_ref and prob.n:
                nest = nested_start(prob_ref.lm, th_ref, prob.lm, prob.theta(fit.phi),
                                    runner.spacing())
            if nest is None:
                out.append(t)
                continue
            f2 = runner.race(prob, [nest], ["warm:renested"], None, RACE_ITERATIONS_WARM,
                             tol=aux_tol)
            f2 = runner.finish(prob, f2, tol=aux_tol, max_iter=AUX_MAX_ITER_WARM)
            if f2.cost < fit.cost:
                z, bic, chi2 = log_evidence(prob, f2, force_scale)
                t = (s, prob, f2, z, bic, chi2, t[6], t[7])
            out.append(t)
        return out

    results = fit_all(initial is not None)
    refit = False
    if initial is not None and warm_check is not None:
        best = max(results, key=score_of)
        if not fit_acceptable(best[1], best[2], warm_check):
            cold = fit_all(False)
            results = [c if c[2].cost < w[2].cost else w for w, c in zip(results, cold)]
            refit = True
    if initial is not None:
        best = max(results, key=score_of)
        if best[0] != initial.load_model.spec:
            # the leading hypothesis changed (a load appeared or went): the others start
            # again from its loads, in this frame
            results = renest(results, best)
    score = np.array([score_of(t) for t in results])
    prob_h = np.exp(score - score.max())
    prob_h /= prob_h.sum()
    k = int(np.argmax(prob_h))
    hyps = []
    for i, ((s, prob, fit, logz, bic, chi2, rf, warm), p) in enumerate(zip(results, prob_h)):
        modes = ()
        if i == k:
            fit0 = fit
            fit = runner.finish(prob, fit)
            fit, modes = runner.explore(prob, fit, force_scale)
            if modes or fit is not fit0:
                logz, bic, _ = log_evidence(prob, fit, force_scale)
        est = make_estimate(prob, fit, time=time, force_scale=force_scale, modes=modes,
                            extra={"log_evidence": logz, "bic": bic, "refit": rf,
                               "solver": solver, "pruned": fit.pruned})
        hyps.append(Hypothesis(s, prob.n, logz, bic, float(p), est))
    chosen = hyps[k].estimate
    diag = dict(chosen.diagnostics)
    diag.update({
        "hypotheses": tuple(hyps),
        "probabilities": {h.spec: h.probability for h in hyps},
        "criterion": criterion,
        "skipped_hypotheses": tuple(skipped),
        "skipped_reasons": {s: reasons[s] for s in skipped},
        "refit": refit or diag.get("refit", False),
        "nfev_total": int(sum(h.estimate.diagnostics["nfev"] for h in hyps)),
    })
    return Estimate(chosen.mean, chosen.cov, chosen.names, chosen.load_model, time=time,
                    diagnostics=diag, fit=chosen.fit)
