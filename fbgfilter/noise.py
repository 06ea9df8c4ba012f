"""The measurement noise level from a recording, without a load model.

A user rarely knows the noise of an interrogator and a glued fiber; a σ that is too large
makes every interval too wide, one that is too small makes every estimate overconfident.
:func:`estimate_noise` measures it from the recording itself, **model-free**, so a wrong
load model cannot absorb it into its residuals:

* per station and channel, the second divided differences in time
  ``d_k = h₂ z_{k−1} − (h₁ + h₂) z_k + h₁ z_{k+1}`` (h₁, h₂ the two time steps; for even
  steps the familiar z_{k−1} − 2 z_k + z_{k+1}) cancel everything that is constant or
  linear in time over three frames — the loads' signal, a temperature drift — and leave
  white noise of variance σ² (h₁² + (h₁ + h₂)² + h₂²);
* the differences, scaled to unit variance, are summarised **robustly**: a first scale
  from their median absolute deviation (1.4826 · MAD, which ignores up to half of the
  values), then the variance of the differences within ±3.5 of that scale, corrected
  for the truncation and iterated twice. Gross errors (an outlier enters only the three
  differences around it) are thus cut off entirely, while the estimate keeps nearly the
  efficiency of the plain variance (MAD alone has 37 %);
* per station and channel where the data allow: when the per-channel values are
  consistent with one common level (a χ² homogeneity test at the 1 % level), the pooled
  value over all channels is reported everywhere, since it is far more precise;
* missing values (NaN gratings, dropped frames) only remove the differences that touch
  them.

What is left of a smoothly moving load is its curvature's second derivative times dt²;
at interrogator rates (≥ 100 Hz) that is far below the noise. A load that jumps
contaminates the three differences around the jump, like an outlier. Correlation of the
noise from frame to frame (a low-pass interrogator) would bias σ̂ low: the differences
see only the white part.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from scipy.special import chdtrc, ndtr

from ._validate import check_times

__all__ = ["NoiseLevel", "estimate_noise", "MAD_TO_STD", "MIN_DIFFERENCES", "CLIP"]

#: σ of a normal distribution per median absolute deviation, 1 / Φ⁻¹(3/4)
MAD_TO_STD = 1.482602218505602
#: differences per station and channel below which a per-station value is not given and
#: the pooled value of all stations is used instead
MIN_DIFFERENCES = 30
#: differences beyond this many (robust) standard deviations are treated as gross errors
CLIP = 3.5
#: p-value below which the channels' levels are taken to differ (else: pooled)
HOMOGENEITY_P = 0.01
#: Var(d²)/(2σ⁴) of overlapping second differences (MA(2), lag correlations −2/3, 1/6):
#: 1 + 2(4/9 + 1/36); the relative standard error of σ̂ is √(this / 2n)
_OVERLAP_FACTOR = 1.0 + 2.0 * (4.0 / 9.0 + 1.0 / 36.0)


@dataclass(frozen=True, eq=False)
class NoiseLevel:
    """A noise level measured from a recording.

    Attributes
    ----------
    std : (M, ch) array
        Standard deviation per station and channel, in the recording's units (1/m for
        curvature, nm for wavelengths): the pooled value everywhere when the channels
        are consistent with one level (``homogeneous``) or where a channel had fewer
        than :data:`MIN_DIFFERENCES` usable differences.
    pooled : float
        One value for all stations and channels.
    per_channel : (M, ch) array
        Each channel's own value (NaN with too few differences), whatever ``std`` uses.
    n_differences : (M, ch) int array
        Usable second differences per station and channel.
    relative_error : (M, ch) array
        Approximate relative standard error of ``std``.
    homogeneous : bool
        The per-channel values are consistent with one level.
    n_clipped : int
        Differences cut off as gross errors (beyond :data:`CLIP` σ).
    """

    std: NDArray[np.float64]
    pooled: float
    per_channel: NDArray[np.float64]
    n_differences: NDArray[np.int64]
    relative_error: NDArray[np.float64]
    homogeneous: bool
    n_clipped: int

    def __post_init__(self) -> None:
        for name in ("std", "per_channel", "n_differences", "relative_error"):
            a = np.array(getattr(self, name))
            a.setflags(write=False)
            object.__setattr__(self, name, a)


def _unit_differences(times: NDArray[np.float64], z: NDArray[np.float64]
                      ) -> NDArray[np.float64]:
    """Second divided differences scaled to unit noise variance, (T−2, ...) (NaN where
    any of the three frames is missing)."""
    h1 = np.diff(times)[:-1]
    h2 = np.diff(times)[1:]
    shape = (-1,) + (1,) * (z.ndim - 1)
    a, b, c = h2.reshape(shape), -(h1 + h2).reshape(shape), h1.reshape(shape)
    d = a * z[:-2] + b * z[1:-1] + c * z[2:]
    return d / np.sqrt(a ** 2 + b ** 2 + c ** 2)


def estimate_noise(times: ArrayLike, measurements: ArrayLike) -> NoiseLevel:
    """Measure the white-noise level of a recording per station and channel.

    Parameters
    ----------
    times : (T,) array_like
        Strictly increasing time stamps, s.
    measurements : (T, M, ch) array_like
        Curvature (T, M, 2) in 1/m or wavelengths (T, M, C) in nm; NaN marks a missing
        value, an all-NaN frame a dropped frame.

    Returns
    -------
    NoiseLevel

    Raises
    ------
    ValueError
        Wrong shapes, infinite values, or fewer than :data:`MIN_DIFFERENCES` usable
        differences in the whole recording (too short to tell the noise).
    """
    t = check_times(times)
    z = np.asarray(measurements, dtype=float)
    if z.ndim != 3 or z.shape[0] != t.size:
        raise ValueError(f"measurements must have shape ({t.size}, M, channels), got "
                         f"{z.shape}")
    if np.any(np.isinf(z)):
        raise ValueError("measurements must not contain inf (use NaN for missing values)")
    if t.size < 3:
        raise ValueError("the noise level needs at least 3 frames")
    d = _unit_differences(t, z)
    ok = np.isfinite(d)
    n = ok.sum(axis=0)
    if n.sum() < MIN_DIFFERENCES:
        raise ValueError(f"only {int(n.sum())} usable second differences in the "
                         f"recording; the noise level needs at least {MIN_DIFFERENCES} "
                         f"(a longer recording, or give the noise)")
    pooled, clipped = _robust_scale(d[ok])
    enough = n >= MIN_DIFFERENCES
    per = np.full(n.shape, np.nan)
    for idx in zip(*np.nonzero(enough)):
        col = d[(slice(None),) + idx]
        per[idx] = _robust_scale(col[np.isfinite(col)])[0]
    if not (pooled > 0 and np.all(per[enough] > 0)):
        raise ValueError("the recording has channels whose values do not change at all "
                         "(zero noise): a quantised or constant channel cannot give a "
                         "noise level; give the noise")
    rel_each = np.sqrt(_OVERLAP_FACTOR / (2.0 * np.maximum(n, 1)))
    rel_pooled = float(np.sqrt(_OVERLAP_FACTOR / (2.0 * n.sum())))
    homogeneous = True
    if np.count_nonzero(enough) > 1:
        zz = (per[enough] / pooled - 1.0) / rel_each[enough]
        homogeneous = bool(chdtrc(zz.size - 1, float(np.sum(zz ** 2))) >= HOMOGENEITY_P)
    if homogeneous:
        std = np.full(n.shape, pooled)
        rel = np.full(n.shape, rel_pooled)
    else:
        std = np.where(enough, per, pooled)
        rel = np.where(enough, rel_each, rel_pooled)
    return NoiseLevel(std=std, pooled=pooled, per_channel=per, n_differences=n,
                      relative_error=rel, homogeneous=homogeneous, n_clipped=clipped)


def _robust_scale(d: NDArray[np.float64]) -> tuple[float, int]:
    """Scale of unit-variance differences: MAD start, then the truncation-corrected
    variance within ±CLIP scales (twice). Returns (σ̂, number cut off)."""
    sigma = MAD_TO_STD * float(np.median(np.abs(d)))
    # E[X² | |X| < k] for a standard normal
    k = CLIP
    phi = np.exp(-0.5 * k * k) / np.sqrt(2.0 * np.pi)
    mass = float(ndtr(k) - ndtr(-k))
    ratio = 1.0 - 2.0 * k * phi / mass
    keep = np.ones(d.size, bool)
    for _ in range(2):
        if sigma <= 0:
            break
        keep = np.abs(d) < k * sigma
        sigma = float(np.sqrt(np.mean(d[keep] ** 2) / ratio))
    return sigma, int(d.size - np.count_nonzero(keep))
