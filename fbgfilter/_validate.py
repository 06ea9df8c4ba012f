"""Input checks shared by the estimators and the file readers."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def check_times(times: ArrayLike) -> NDArray[np.float64]:
    """Time stamps (T,) in s: finite and strictly increasing, else ValueError."""
    t = np.asarray(times, dtype=float)
    if t.ndim != 1 or t.size == 0:
        raise ValueError(f"times must be a non-empty 1-D array (T,), got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("times must be finite")
    if np.any(np.diff(t) <= 0):
        i = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
        raise ValueError(f"times must be strictly increasing; times[{i}] = {t[i]} follows "
                         f"times[{i - 1}] = {t[i - 1]}")
    return t


def check_curvature_std(noise_std: ArrayLike, n_stations: int,
                        name: str = "noise_std") -> NDArray[np.float64]:
    """Curvature noise standard deviations per station and component, (M, 2) in 1/m.

    Parameters
    ----------
    noise_std : float or array_like
        A scalar, (2,) per component (u1, u2) or (M, 2); broadcast to (M, 2).
    n_stations : int
        Stations M.
    name : str
        The argument's name in the messages.

    Raises
    ------
    ValueError
        ``noise_std`` does not broadcast to (M, 2), or has a value that is not positive
        and finite.
    """
    sd = np.asarray(noise_std, dtype=float)
    try:
        sd = np.broadcast_to(sd, (n_stations, 2))
    except ValueError:
        raise ValueError(f"{name} must be a scalar, (2,) per component or ({n_stations}, "
                         f"2); got shape {sd.shape}") from None
    if not np.all(np.isfinite(sd)) or np.any(sd <= 0):
        raise ValueError(f"{name} must be positive and finite (1/m)")
    return sd.copy()


def check_covariance(name: str, value: ArrayLike, n: int) -> NDArray[np.float64]:
    """A covariance (n, n): finite, symmetric (to 1e-10 relative) and positive definite,
    else ValueError naming ``name``; returned exactly symmetrised."""
    c = np.array(value, dtype=float)
    if c.shape != (n, n):
        raise ValueError(f"{name} must have shape ({n}, {n}), got {c.shape}")
    if not np.all(np.isfinite(c)):
        raise ValueError(f"{name} must be finite (NaN or inf found)")
    if not np.allclose(c, c.T, rtol=1e-10, atol=1e-300):
        raise ValueError(f"{name} must be symmetric")
    c = 0.5 * (c + c.T)
    try:
        np.linalg.cholesky(c)
    except np.linalg.LinAlgError:
        raise ValueError(f"{name} must be positive definite") from None
    return c
