"""Starts, races and escapes: fitting the hypotheses of one frame (:class:`Runner`).

Cold starts: the curvature segmentation (:mod:`fbgfilter.estimators.segmentation`),
the same with the forces scaled up (large deflection), for mixed hypotheses the point
and distributed roles exchanged, and greedy starts (the fit with one load fewer plus
the segmentation of its residual); all starts run a few iterations (a race) and the
best one is finished. A warm start (the previous frame's estimate) replaces them; if
its fit is statistically unacceptable the cold starts run as well. Two point loads
closer than two grating spacings are also re-fitted inside one grating interval, and
distributed loads that collapsed to zero width are restarted wider
(:meth:`Runner.explore`, :meth:`Runner.escape`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..estimate import Estimate
from ..loads import LoadModel, LoadParams
from ..model import MeasurementModel
from ..rod import Rod, SolverOptions
from .segmentation import SegmentationStarts, unloaded_curvature
from .snapshot_optimiser import levenberg_marquardt, scipy_fit, unloaded_fit
from .snapshot_posterior import covariance, log_evidence
from .snapshot_problem import FORCE_SCALE, FrameData, Fit, Problem, fit_acceptable, \
    location_and_force_index, weak_prior_information

#: iterations all starts (and, for "auto", all hypotheses) run before only the best
#: start of each hypothesis, and only hypotheses that can still matter, continue
RACE_ITERATIONS = 8
#: with warm starts (tracking) the hypotheses other than the chosen one are refined a
#: few iterations per frame only: they keep converging over the following frames
RACE_ITERATIONS_WARM = 4
#: a start of a race stops when it cannot end more than this (½χ²) below another start
#: (its cost less its Gauss–Newton decrement); None: every start runs to convergence
RACE_TIE: float | None = 0.05
#: iterations of the screening race and in total (race + finish)
SCREEN_ITERATIONS = (3, 3)


def warm_start_for(initial, spec: str) -> tuple[NDArray[np.float64], NDArray | None] | None:
    """(θ0, base moment) for a hypothesis from a previous Estimate (or its hypotheses)."""
    if initial is None:
        return None
    if isinstance(initial, Estimate):
        cands = [initial]
        for h in initial.diagnostics.get("hypotheses", ()) or ():
            cands.append(h.estimate)
        for e in cands:
            if e.load_model.spec == spec:
                m0 = e.diagnostics.get("base_moment")
                m0 = None if m0 is None or not np.all(np.isfinite(m0)) else np.asarray(m0)
                return np.asarray(e.theta, dtype=float), m0
        return None
    return np.asarray(initial, dtype=float), None


def nested_start(lm_w: LoadModel, th_w: NDArray[np.float64], lm_t: LoadModel,
                 th_t: NDArray[np.float64] | None, spacing: float
                 ) -> NDArray[np.float64] | None:
    """Warm start for hypothesis T built from the previous frame's chosen hypothesis W.

    W's loads fill T's slots of the same kind, strongest (resultant) first; a load that
    has no slot of its kind left takes one of the other kind (a point load becomes a
    distributed load 1.5 grating spacings wide with the same resultant, a distributed
    load a point load at its centre); T's remaining slots take the loads of T's previous
    estimate farthest from those. A hypothesis that is not chosen may drift away from
    the data between frames; this keeps every hypothesis next to them."""
    if lm_t.n_axial != lm_w.n_axial or (lm_t.n_point, lm_t.n_dist) == (lm_w.n_point,
                                                                    lm_w.n_dist):
        return None
    L = lm_t.length
    w2 = min(1.5 * spacing, L)
    loads = sorted(lm_w.split(th_w), key=lambda p: -float(np.hypot(*p.force)))
    points, dists = [], []
    for p in loads:
        if p.kind == "point" and len(points) < lm_t.n_point:
            points.append(p)
        elif p.kind == "dist" and len(dists) < lm_t.n_dist:
            dists.append(p)
        elif p.kind == "point" and len(dists) < lm_t.n_dist:
            c = float(np.clip(p.location, w2 / 2, L - w2 / 2))
            dists.append(LoadParams("dist", c, p.force, width=w2))
        elif p.kind == "dist" and len(points) < lm_t.n_point:
            points.append(LoadParams("point", p.location, p.force))
    if len(points) < lm_t.n_point or len(dists) < lm_t.n_dist:
        if th_t is None:
            return None
        own = lm_t.split(th_t)
        pt = [p for p in own if p.kind == "point"]
        dt = [p for p in own if p.kind == "dist"]

        def farthest(cands, k):
            cands, out = list(cands), []
            for _ in range(k):
                ref = [p.location for p in points + dists + out]
                far = max(cands, key=lambda p: min([abs(p.location - x) for x in ref]
                                                   or [np.inf]))
                out.append(far)
                cands = [c for c in cands if c is not far]
            return out

        points += farthest(pt, lm_t.n_point - len(points))
        dists += farthest(dt, lm_t.n_dist - len(dists))
    points.sort(key=lambda p: p.location)
    dists.sort(key=lambda p: p.location)
    return lm_t.join(points + dists)


def _extra_starts(lm: LoadModel, theta: NDArray[np.float64]) -> list[NDArray[np.float64]]:
    """A variant of a segmentation start with the forces scaled up (segmentation tends to
    underestimate forces when the lever arms shorten at large deflection)."""
    out = []
    _, frc, fpl = location_and_force_index(lm)
    for scale in (1.6,):
        t = theta.copy()
        t[frc] *= scale
        t[fpl] *= scale
        out.append(t)
    return out


def _swap_roles(lm: LoadModel, theta: NDArray[np.float64]) -> NDArray[np.float64]:
    """A start with the first point load and the first distributed load exchanged
    (a narrow distributed load can take the part of a point load and vice versa)."""
    t = theta.copy()
    p, d = lm.point_blocks[0], lm.dist_blocks[0]
    s, f = theta[p.location], theta[p.force]
    c, w, F = theta[d.location], max(theta[d.width], 1e-3 * lm.length), theta[d.force]
    t[p.location], t[p.force] = c, F
    t[d.location], t[d.width], t[d.force] = s, w, f
    return t



class Runner:
    """Fits hypotheses of one frame."""

    def __init__(self, rod: Rod, data: FrameData, *, axial: bool, options: SolverOptions,
                 solver: str, max_iter: int, tol: float, n_starts: int,
                 force_scale: float = FORCE_SCALE):
        self.rod = rod
        self.force_scale = force_scale
        self.data = data
        self.axial = axial
        self.options = options
        self.solver = solver
        self.max_iter = max_iter
        self.tol = tol
        self.n_starts = n_starts
        self._seg = None
        self._seg_starts: dict[tuple[int, int], list[NDArray[np.float64]]] = {}
        self._baseline = None
        self._base_guess: NDArray[np.float64] | None | bool = False   # False: not yet
        #: fits of hypotheses done in this frame (spec -> (problem, fit)), reused as the
        #: base of greedy starts for hypotheses with one load more
        self.fitted: dict[str, tuple[Problem, Fit]] = {}

    def problem(self, spec: str, prior=None) -> Problem:
        lm = LoadModel.from_spec(spec, self.rod.length, axial=self.axial)
        mm = MeasurementModel(self.rod, self.data.stations, lm, options=self.options)
        prob = Problem(mm, self.data, prior)
        prob.base_guess = self.base_guess()
        if prior is None:
            prob.ridge = weak_prior_information(prob, self.force_scale)
        return prob

    def spacing(self) -> float:
        """Median spacing of the stations with a valid measurement, m."""
        valid = np.isfinite(self.data.curvature).any(axis=1)
        st = self.data.stations[valid]
        return float(np.median(np.diff(st))) if st.size > 1 else self.rod.length / 10

    def base_guess(self) -> NDArray[np.float64] | None:
        """m(0) = EI (u(0) − u*) from the curvature extrapolated linearly to the base
        (R(0) = I): a starting point of the rod solve on the measured equilibrium
        branch (at very large deflection a dead-load rod can have several)."""
        if self._base_guess is False:
            u = self.data.curvature
            st = self.data.stations
            out = np.zeros(3)
            for k in range(2):
                ok = np.flatnonzero(np.isfinite(u[:, k]))
                if ok.size == 0:
                    continue
                if ok.size == 1:
                    u0 = u[ok[0], k]
                else:
                    i, j = ok[0], ok[1]
                    u0 = u[i, k] - st[i] * (u[j, k] - u[i, k]) / (st[j] - st[i])
                out[k] = self.rod.EI * (u0 - self.rod.precurvature[k])
            self._base_guess = out if np.all(np.isfinite(out)) else None
        return self._base_guess

    def baseline(self) -> NDArray[np.float64]:
        if self._baseline is None:
            self._baseline = unloaded_curvature(self.rod, self.data.stations, self.options)
        return self._baseline

    def segmenter(self) -> SegmentationStarts:
        """The segmentation of this frame's profile (built once)."""
        if self._seg is None:
            u = self.data.curvature - self.baseline()
            self._seg = SegmentationStarts(self.rod, self.data.stations, u,
                                           self.data.variance)
        return self._seg

    def segmentation(self, lm: LoadModel) -> list[NDArray[np.float64]]:
        """Segmentation starts of a load model (computed once per kind of model)."""
        key = (lm.n_point, lm.n_dist)
        if key not in self._seg_starts:
            lm0 = LoadModel(lm.length, lm.n_point, lm.n_dist)
            self._seg_starts[key] = self.segmenter()(lm0, self.n_starts)
        return [_pad_axial(t, lm) for t in self._seg_starts[key]]

    def starts(self, prob: Problem, warm, scaled: bool = True
               ) -> tuple[list, list, NDArray | None]:
        """Starts (θ list), their labels and the warm base moment (``scaled``: include
        the segmentation start with the forces scaled up)."""
        if warm is not None:
            th0, m0 = warm
            if th0.shape != (prob.n,):
                raise ValueError(f"initial must have shape ({prob.n},) for loads="
                                 f"{prob.lm.spec!r} (names {prob.lm.names}); got {th0.shape}")
            if not np.all(np.isfinite(th0)):
                raise ValueError("initial must be finite")
            th0 = np.clip(th0, *prob.lm.bounds())
            return [th0], ["warm"], m0
        lm = prob.lm
        starts, labels = [], []
        for k, t in enumerate(self.segmentation(lm)):
            starts.append(t)
            labels.append(f"segmentation:{k}")
            if k == 0 and scaled:
                for e in _extra_starts(lm, t):
                    starts.append(e)
                    labels.append("segmentation:scaled")
                if lm.n_point and lm.n_dist:
                    starts.append(_swap_roles(lm, t))
                    labels.append("segmentation:swapped")
        for t, lab in self.greedy_starts(lm):
            starts.append(t)
            labels.append(lab)
        return starts, labels, None

    def sub_fit(self, spec: str) -> tuple[Problem, Fit]:
        if spec not in self.fitted:
            prob = self.problem(spec)
            fit = self.finish(prob, self.race(prob, *self.starts(prob, None), RACE_ITERATIONS))
            self.fitted[spec] = (prob, fit)
        return self.fitted[spec]

    def greedy_starts(self, lm: LoadModel) -> list[tuple[NDArray[np.float64], str]]:
        """Starts from the model-based fit with one load fewer plus the segmentation of
        its residual (the kinks of a load added to a deformed rod are where the load is,
        which the segmentation of the raw profile may miss at large deflection)."""
        if lm.n_loads < 2:
            return []
        out = []
        data = self.data
        m = data.n_valid
        for kind in ("point", "dist"):
            if (lm.n_point if kind == "point" else lm.n_dist) == 0:
                continue
            # one load fewer (a point load without fz while there is one)
            sub = LoadModel(lm.length, lm.n_point - (kind == "point"),
                            lm.n_dist - (kind == "dist"),
                            n_axial=lm.n_axial - (kind == "point" and lm.n_plain == 0))
            prob_s, fit_s = self.sub_fit(sub.spec)
            if not np.all(np.isfinite(fit_s.r[:m])):
                continue
            res = np.full(2 * data.stations.size, np.nan)
            res[data.rows] = -data.unwhiten(fit_s.r[:m])
            one = LoadModel(lm.length, int(kind == "point"), int(kind == "dist"))
            new = self.segmenter().one_more(res.reshape(-1, 2), kind)
            th_s = prob_s.theta(fit_s.phi)
            # the new load is the last of its kind
            t = lm.join(sub.split(th_s) + one.split(new))
            out.append((t, f"greedy:{sub.spec}+{kind}"))
        return out

    def race(self, prob: Problem, starts: list, labels: list, m0, iters: int,
             tol: float | None = None) -> Fit:
        """Run every start for up to ``iters`` iterations; the lowest-cost one."""
        tol = self.tol if tol is None else tol
        if prob.n == 0:
            return unloaded_fit(prob)
        phis = prob.project(np.asarray([prob.phi(t) for t in starts]))
        if self.solver == "scipy":
            fits = [scipy_fit(prob, p, m0 if k == 0 else None, lab, max_iter=self.max_iter,
                              tol=self.tol) for k, (p, lab) in enumerate(zip(phis, labels))]
        else:
            # a warm base moment belongs to a single warm start; otherwise
            # levenberg_marquardt starts the rod solves from the measured base moment
            mom = None if m0 is None or len(starts) > 1 else np.asarray(m0).reshape(1, 3)
            fits = levenberg_marquardt(prob, phis, mom, labels,
                                       max_iter=min(iters, self.max_iter), tol=tol,
                                       race_tie=RACE_TIE)
        return min(fits, key=lambda f: (f.cost if np.isfinite(f.cost) else np.inf))

    def screen(self, prob: Problem, tol: float | None = None) -> Fit:
        """A quick fit of a hypothesis from its greedy starts only (the fits with one
        load fewer plus the segmentation of their residual; for a single load the best
        segmentation start), a few iterations: enough to show that a load more than the
        data need does not pay for its Occam factor."""
        greedy = self.greedy_starts(prob.lm)
        if not greedy:
            greedy = [(self.segmentation(prob.lm)[0], "segmentation:0")]
        fit = self.race(prob, [t for t, _ in greedy], [lab for _, lab in greedy], None,
                        SCREEN_ITERATIONS[0], tol=tol)
        return self.finish(prob, fit, tol=tol, max_iter=SCREEN_ITERATIONS[1])

    def finish(self, prob: Problem, fit: Fit, tol: float | None = None,
               max_iter: int | None = None) -> Fit:
        """Continue the best start to convergence (or max_iter in total)."""
        tol = self.tol if tol is None else tol
        left = (self.max_iter if max_iter is None else max_iter) - fit.nit
        done = fit.converged and fit.decrement < tol
        if done or left <= 0 or self.solver == "scipy" or not np.isfinite(fit.cost):
            return fit
        m0 = fit.base_moment[None, :] if np.all(np.isfinite(fit.base_moment)) else None
        f = levenberg_marquardt(prob, fit.phi[None, :], m0, [fit.start], max_iter=left, tol=tol,
                                lam0=fit.lam)[0]
        f.nit += fit.nit
        f.nfev += fit.nfev
        return f

    def explore(self, prob: Problem, fit: Fit, force_scale: float
                ) -> tuple[Fit, list[tuple[Fit, float]]]:
        """Look for other optima of point loads closer than two grating spacings.

        Within one interval between gratings two point loads act on the curvature
        only through their total force and first moment: the data cannot tell them
        apart, but a local optimum elsewhere can look sharp. Each close pair is
        restarted with both loads inside the interval of their centroid (with the
        total force split evenly, and as fitted); optima fitting about as well (½χ²
        within 5) are returned with their log evidence, together with the best fit
        found (which may replace ``fit``). Optima found by :meth:`escape` are included.
        """
        lm = prob.lm
        known = [(f, log_evidence(prob, f, force_scale)[0]) for f in fit.alternatives]
        if lm.n_point < 2 or not np.isfinite(fit.cost) or self.solver == "scipy":
            return fit, known
        valid = np.isfinite(self.data.curvature).any(axis=1)
        st = self.data.stations[valid]
        if st.size < 2:
            return fit, known
        spacing = float(np.median(np.diff(st)))
        th = prob.theta(fit.phi)
        pts = lm.point_blocks
        loc = th[[b.location for b in pts]]
        starts = []
        for i in range(lm.n_point):
            for j in range(i + 1, lm.n_point):
                if abs(loc[i] - loc[j]) >= 2.0 * spacing:
                    continue
                c = 0.5 * (loc[i] + loc[j])
                k = int(np.searchsorted(st, c))
                lo = st[k - 1] if k > 0 else 0.0
                hi = st[k] if k < st.size else lm.length
                fi, fj = pts[i].forces, pts[j].forces
                if fi.size != fj.size:      # one with fz, one without: split (fx, fy)
                    fi, fj = pts[i].force, pts[j].force
                half = 0.5 * (th[fi] + th[fj])
                for u, v, split in ((0.3, 0.7, True), (0.15, 0.85, True), (0.3, 0.7, False)):
                    t = th.copy()
                    t[pts[i].location] = lo + u * (hi - lo)
                    t[pts[j].location] = lo + v * (hi - lo)
                    if split:
                        t[fi], t[fj] = half, half
                    starts.append(t)
        if not starts:
            return fit, known
        phis = prob.project(np.asarray([prob.phi(t) for t in starts]))
        alts = levenberg_marquardt(prob, phis, None, ["ambiguity"] * len(starts),
                                   max_iter=self.max_iter, tol=self.tol,
                                   anchor=fit if fit.converged else None)
        alts = [a for a in alts if np.isfinite(a.cost) and a.cost < fit.cost + 5.0]
        if not alts:
            return fit, known
        allf = [fit] + alts
        best = min(allf, key=lambda f: f.cost)
        base_th, base_cov, _ = covariance(prob, best, force_scale)
        sd = np.sqrt(np.maximum(np.diag(base_cov), 1e-300))
        others = []
        for f in allf:
            if f is best:
                continue
            th_f = covariance(prob, f, force_scale)[0]
            if np.max(np.abs(th_f - base_th) / sd) > 1.0:
                others.append((f, log_evidence(prob, f, force_scale)[0]))
        return best, others + known

    def escape(self, prob: Problem, fit: Fit, max_iter: int | None = None,
               tol: float | None = None) -> Fit:
        """Restart distributed loads that collapsed to (nearly) zero width.

        At w → 0 a distributed load acts like a point load and the cost is stationary
        in w (the curvature changes like w²), so a descent method that got there stays
        there even when a wider load fits better. Loads narrower than a grating spacing
        are restarted wider (1.5 grating spacings) in place, and in the place of each
        point load (roles exchanged); the best result is kept.
        """
        lm = prob.lm
        if lm.n_dist == 0 or not np.isfinite(fit.cost) or self.solver == "scipy":
            return fit
        valid = np.isfinite(self.data.curvature).any(axis=1)
        st = self.data.stations[valid]
        spacing = float(np.median(np.diff(st))) if st.size > 1 else lm.length / 10
        th = prob.theta(fit.phi)
        L = lm.length
        starts = []
        for d in lm.dist_blocks:
            c, w, Q = th[d.location], th[d.width], th[d.force]
            if w >= spacing:
                continue
            w2 = min(1.5 * spacing, L)
            t = th.copy()
            t[d.location], t[d.width] = np.clip(c, w2 / 2, L - w2 / 2), w2
            starts.append(t)
            for p in lm.point_blocks:
                s, f = th[p.location], th[p.force]
                t = th.copy()
                t[p.location], t[p.force] = c, Q
                t[d.location], t[d.width], t[d.force] = np.clip(s, w2 / 2, L - w2 / 2), w2, f
                starts.append(t)
        if not starts:
            return fit
        phis = prob.project(np.asarray([prob.phi(t) for t in starts]))
        alts = levenberg_marquardt(prob, phis, None, ["escape"] * len(starts),
                                   max_iter=self.max_iter if max_iter is None else max_iter,
                                   tol=self.tol if tol is None else tol,
                                   anchor=fit if fit.converged else None)
        alts = [f for f in alts if np.isfinite(f.cost)]
        best = min([fit] + alts, key=lambda f: f.cost)
        if best is not fit:
            best.nfev += fit.nfev
            best.nit += fit.nit
        # optima that fit about as well but differ: the data do not decide between them
        th_b, cov_b, _ = covariance(prob, best, self.force_scale)
        sd = np.sqrt(np.maximum(np.diag(cov_b), 1e-300))
        kept: list[Fit] = []
        kept_th: list[NDArray[np.float64]] = []
        for f in [fit] + alts:
            if f is best or f.cost > best.cost + 2.0:
                continue
            th_f = covariance(prob, f, self.force_scale)[0]
            if np.max(np.abs(th_f - th_b) / sd) > 1.0 and all(
                    np.max(np.abs(th_f - t) / sd) > 1.0 for t in kept_th):
                kept.append(f)
                kept_th.append(th_f)
        best.alternatives = kept
        return best

    def fit(self, prob: Problem, warm, warm_check: float | None) -> tuple[Fit, bool]:
        """Best fit of one hypothesis; returns (fit, whether a cold refit happened)."""
        if warm is not None:
            fit = self.finish(prob, self.race(prob, *self.starts(prob, warm), RACE_ITERATIONS))
            if warm_check is None or fit_acceptable(prob, fit, warm_check):
                return fit, False
        cold = self.finish(prob, self.race(prob, *self.starts(prob, None), RACE_ITERATIONS))
        cold = self.escape(prob, cold)
        if warm is None:
            return cold, False
        return (cold if cold.cost < fit.cost else fit), True



def _pad_axial(theta: NDArray[np.float64], lm: LoadModel) -> NDArray[np.float64]:
    """θ of ``lm`` from θ of the same loads without the axial force (fz = 0)."""
    if not lm.n_axial or theta.size == lm.n_params:
        return theta
    plain = LoadModel(lm.length, lm.n_point, lm.n_dist)
    return lm.join(plain.split(theta))
