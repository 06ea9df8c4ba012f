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
