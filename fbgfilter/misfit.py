"""Goodness of fit: is the load model plausible for the data, and the one-line warning
when it is not.

Every estimate carries a :class:`GoodnessOfFit` (``est.fit``, ``series.fit``):

* **one frame** (:func:`fbgfilter.estimate_snapshot`): χ² = the whitened residual sum
  of squares at the estimate, dof = valid measurement rows − parameters, p = P(χ²(dof)
  ≥ χ²);
* **a track** (:func:`fbgfilter.track`): the normalised innovations squared NIS_k of the
  accepted frames (each χ²(rows_k) under the model, independent across frames), χ² =
  Σ NIS_k on dof = Σ rows_k;
* **many frames** fitted one by one (the CLI's snapshot method): χ² and dof summed over
  the frames (independent fits).

The fit is **implausible** at the documented threshold :data:`MISFIT_P` (see
:attr:`GoodnessOfFit.implausible`): its total p-value is below it, or (several frames)
so many frames have a p-value below it that this count is itself that improbable
(binomial tail at MISFIT_P per frame: one frame of one is enough, 6 of 1000 frames are
needed), or a fit did not converge, or frames were rejected as beyond the rod's elastic
range. The estimators then warn once per run, in one line (:class:`MisfitWarning`),
with what to try. Misfit is judged against the sensor's noise (given, or measured from
the recording by ``noise_std="auto"``), never against a σ fitted to the same residuals.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Iterable

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import bdtrc, chdtrc

__all__ = ["MISFIT_P", "GoodnessOfFit", "MisfitWarning", "goodness_of_fit",
           "combine_fits", "innovation_fit", "misfit_message", "warn_misfit"]

#: a fit whose χ² p-value is below this is implausible (the false-alarm rate of one fit
#: under the model: 1 in 1000)
MISFIT_P = 1e-3


class MisfitWarning(UserWarning):
    """The load model does not fit the data (χ² p-value below :data:`MISFIT_P`), a fit
    did not converge, or frames were beyond the rod's elastic range: one line per run,
    with what to try."""


@dataclass(frozen=True)
class GoodnessOfFit:
    """χ² goodness of fit of an estimate (one frame) or of a run (a track, many frames).

    Attributes
    ----------
    chi2 : float
        One frame: Σ of the squared whitened residuals at the estimate. A track: Σ NIS
        over the accepted frames. NaN when nothing was fitted.
    dof : int
        Degrees of freedom: valid rows − parameters (one frame), Σ rows (a track).
    p_value : float
        P(χ²(dof) ≥ chi2); NaN for dof ≤ 0.
    converged : bool
        Every fit converged (one frame: the optimiser's Gauss–Newton decrement reached
        ``tol``).
    frames : int
        Frames tested (1 for one frame).
    implausible_frames : int
        Frames whose own p-value (χ² or NIS) is below :data:`MISFIT_P`.
    nonconverged_frames : int
        Frames whose fit did not converge.
    beyond_elastic : int
        Frames rejected because a station's curvature is beyond the rod's elastic range
        (:attr:`fbgfilter.Rod.max_curvature`).
    gated_frames : int
        A track: frames of ``frames`` the tracker rejected (gated) or, robust, whose rows
        it down-weighted as outliers; they count in ``implausible_frames`` but not in
        ``chi2``.
    scale : float
        Factor applied to the covariance: χ²/dof with ``inflate=True`` (as
        ``scipy.optimize.curve_fit`` without ``absolute_sigma``), else 1.
    """

    chi2: float
    dof: int
    p_value: float
    converged: bool = True
    frames: int = 1
    implausible_frames: int = 0
    nonconverged_frames: int = 0
    beyond_elastic: int = 0
    scale: float = 1.0
    gated_frames: int = 0

    @property
    def reduced_chi2(self) -> float:
        """χ²/dof (≈ 1 when the model and the noise level fit; NaN for dof ≤ 0)."""
        return self.chi2 / self.dof if self.dof > 0 else float("nan")

    @property
    def count_p_value(self) -> float:
        """P(at least ``implausible_frames`` of ``frames`` frames below MISFIT_P) when
        every frame fits: the binomial tail (1 for none)."""
        k = self.implausible_frames
        if k <= 0:
            return 1.0
        return float(bdtrc(k - 1, self.frames, MISFIT_P))

    @property
    def implausible(self) -> bool:
        """The model does not fit: total p-value below MISFIT_P, or a count of
        implausible frames with a binomial tail at or below MISFIT_P (for one frame: its
        p-value below MISFIT_P)."""
        low_total = np.isfinite(self.p_value) and self.p_value < MISFIT_P
        return bool(low_total or self.count_p_value <= MISFIT_P)

    @property
    def ok(self) -> bool:
        """Nothing to warn about: plausible, converged, no frame beyond the elastic
        range."""
        return not (self.implausible or not self.converged or self.beyond_elastic)


def _p_value(chi2: float, dof: int) -> float:
    if dof <= 0 or not np.isfinite(chi2):
        return float("nan") if dof <= 0 else 0.0
    return float(chdtrc(dof, chi2))


def goodness_of_fit(chi2: float, dof: int, converged: bool = True) -> GoodnessOfFit:
    """The goodness of fit of one frame's fit (χ² of its whitened residuals, dof =
    valid rows − parameters)."""
    chi2, dof = float(chi2), int(dof)
    p = _p_value(chi2, dof)
    bad = int(np.isfinite(p) and p < MISFIT_P) if dof > 0 else 0
    return GoodnessOfFit(chi2, dof, p, bool(converged), 1, bad, int(not converged), 0)


def combine_fits(fits: Iterable[GoodnessOfFit | None], beyond_elastic: int = 0
                 ) -> GoodnessOfFit:
    """One run's goodness of fit from independent per-frame fits (e.g. a snapshot
    estimate per frame): χ² and dof summed, counts added; None entries (frames not
    fitted) are left out. ``beyond_elastic``: frames rejected as beyond the rod's
    elastic range."""
    fits = [f for f in fits if f is not None]
    ok = [f for f in fits if f.dof > 0 and np.isfinite(f.chi2)]
    chi2 = float(sum(f.chi2 for f in ok))
    dof = int(sum(f.dof for f in ok))
    nonconv = int(sum(f.nonconverged_frames for f in fits))
    return GoodnessOfFit(chi2 if ok else float("nan"), dof, _p_value(chi2, dof) if ok
                         else float("nan"), nonconv == 0, len(fits),
                         int(sum(f.implausible_frames for f in fits)), nonconv,
                         int(beyond_elastic) + int(sum(f.beyond_elastic for f in fits)))


def innovation_fit(nis: ArrayLike, rows: ArrayLike, accepted: ArrayLike,
                   beyond_elastic: int = 0, converged: bool = True) -> GoodnessOfFit:
    """A track's goodness of fit from its normalised innovations squared.

    Parameters
    ----------
    nis : (T,) NIS per frame (NaN where not updated)
    rows : (T,) int, measurement rows of each frame's innovation
    accepted : (T,) bool, frames the track accepted (not gated, dropped or failed; for
        a robust tracker also without down-weighted rows)
    beyond_elastic : int, frames rejected as beyond the rod's elastic range
    converged : bool, whether the tracker's optimiser (if any) converged

    Returns
    -------
    GoodnessOfFit
        ``frames``: the frames with a NIS (updated or gated); ``implausible_frames``:
        those whose NIS p-value is below MISFIT_P (under the model each NIS is χ²(rows),
        independent across frames: the count is binomial), ``gated_frames`` those not
        accepted. χ² = Σ NIS and dof = Σ rows over the accepted frames (the gate removes
        about 0.1 % of the frames from the top of the distribution, which makes the
        total test slightly conservative).
    """
    nis = np.asarray(nis, dtype=float)
    rows = np.asarray(rows, dtype=int)
    tested = np.isfinite(nis) & (rows > 0)
    use = np.asarray(accepted, dtype=bool) & tested
    n_bad = int(np.sum(chdtrc(rows[tested], nis[tested]) < MISFIT_P)) if np.any(tested) \
        else 0
    n_gated = int(np.sum(tested & ~use))
    if not np.any(use):
        return GoodnessOfFit(float("nan"), 0, float("nan"), bool(converged),
                             int(tested.sum()), n_bad, int(not converged),
                             int(beyond_elastic), gated_frames=n_gated)
    chi2 = float(np.sum(nis[use]))
    dof = int(np.sum(rows[use]))
    return GoodnessOfFit(chi2, dof, _p_value(chi2, dof), bool(converged), int(tested.sum()),
                         n_bad, int(not converged), int(beyond_elastic),
                         gated_frames=n_gated)


def _fmt_p(p: float) -> str:
    return "nan" if not np.isfinite(p) else (f"{p:.1g}" if p < 0.01 else f"{p:.2f}")


def misfit_message(fit: GoodnessOfFit, what: str = "the fit") -> str | None:
    """The one-line summary of what is wrong with ``fit`` and what to try; None when
    :attr:`GoodnessOfFit.ok`. ``what`` names the run ("estimate_snapshot", "track
    (ukf)", ...)."""
    if fit.ok:
        return None
    parts = []
    total_ok = not (np.isfinite(fit.p_value) and fit.p_value < MISFIT_P)
    outliers = fit.implausible and total_ok and fit.gated_frames > 0
    if outliers:
        # the accepted frames fit; the implausible ones were gated out
        parts.append(f"{fit.implausible_frames} of {fit.frames} frames do not fit (p < "
                     f"{MISFIT_P:g}; {fit.gated_frames} rejected or down-weighted as outliers), "
                     f"more than chance gives; the accepted frames fit (χ²/dof = "
                     f"{fit.reduced_chi2:.3g} on {fit.dof} dof, p = {_fmt_p(fit.p_value)})")
    elif fit.implausible:
        if fit.frames > 1:
            gated = f", {fit.gated_frames} of them rejected" if fit.gated_frames else ""
            parts.append(f"the load model does not fit ({fit.implausible_frames} of "
                         f"{fit.frames} frames with p < {MISFIT_P:g}{gated}; total χ²/dof "
                         f"= {fit.reduced_chi2:.3g} on {fit.dof} dof, p = "
                         f"{_fmt_p(fit.p_value)})")
        else:
            parts.append(f"the load model does not fit (χ²/dof = {fit.reduced_chi2:.3g} "
                         f"on {fit.dof} dof, p = {_fmt_p(fit.p_value)} < {MISFIT_P:g})")
    if not fit.converged:
        parts.append("the fit did not converge" if fit.frames <= 1 else
                     f"{fit.nonconverged_frames} of {fit.frames} frames' fits (or rod "
                     f"solves) did not converge")
    if fit.beyond_elastic:
        parts.append(f"{fit.beyond_elastic} frame(s) beyond the rod's elastic range "
                     f"rejected (check the curvature units, 1/m, and the rod's diameter "
                     f"and strain_limit)")
    hint = ""
    if fit.implausible or not fit.converged:
        hint = "; if they are not gross errors of the read-out, try" if outliers \
            else "; try"
        hint += (" axial=True (an axial force component), more loads "
                "(loads='auto' or a larger count), or a larger noise level (noise_std, or "
                "'auto' to measure it); inflate=True scales the covariance by χ²/dof")
    return f"{what}: " + "; ".join(parts) + hint


def warn_misfit(fit: GoodnessOfFit | None, what: str, stacklevel: int = 2) -> None:
    """Issue the one-line :class:`MisfitWarning` of :func:`misfit_message` (nothing when
    the fit is fine or None)."""
    if fit is None:
        return
    msg = misfit_message(fit, what)
    if msg is not None:
        warnings.warn(msg, MisfitWarning, stacklevel=stacklevel + 1)


def inflation(fit: GoodnessOfFit) -> float:
    """χ²/dof: the covariance factor of ``inflate=True`` (1 when undefined)."""
    s = fit.reduced_chi2
    return float(s) if math.isfinite(s) and s > 0 else 1.0
