"""The tip track: the tip position with its uncertainty per frame, as CSV
(``fbgfilter estimate --tip-track FILE.csv``; format in ``docs/file-formats.md``)."""

from __future__ import annotations

from os import PathLike
from pathlib import Path

import numpy as np

from ..shape import ShapeSeries

__all__ = ["TIP_TRACK_COLUMNS", "write_tip_track"]

PathType = str | PathLike

#: the columns of a tip-track CSV (positions and σ in m, covariances in m²)
TIP_TRACK_COLUMNS = ("t", "tip_x", "tip_y", "tip_z", "tip_x_std", "tip_y_std", "tip_z_std",
                     "tip_cov_xy", "tip_cov_xz", "tip_cov_yz", "valid")


def write_tip_track(path: PathType, shapes: ShapeSeries) -> Path:
    """Write the tip position ± σ per frame of a shape series whose last arc length is
    the tip (e.g. ``fg.shapes(sensor, series, [L])``).

    Parameters
    ----------
    path : str or path-like
        The CSV file (overwritten).
    shapes : ShapeSeries

    Returns
    -------
    Path

    Raises
    ------
    TypeError
        ``shapes`` is not a ShapeSeries.
    """
    if not isinstance(shapes, ShapeSeries):
        raise TypeError(f"shapes must be a fbgfilter.ShapeSeries, got "
                        f"{type(shapes).__name__}")
    p = shapes.positions[:, -1]
    c = shapes.cov[:, -1]
    sd = np.sqrt(np.maximum(np.diagonal(c, axis1=1, axis2=2), 0.0))
    sd = np.where(np.isfinite(p), sd, np.nan)
    table = np.column_stack([shapes.times, p, sd, c[:, 0, 1], c[:, 0, 2], c[:, 1, 2]])
    out = Path(path)
    with open(out, "w", encoding="utf-8", newline="") as fh:
        fh.write(f"# fbgfilter tip track (docs/file-formats.md): the position at s = "
                 f"{float(shapes.s[-1])!r} m, in m, covariances in m^2, propagated by "
                 f"{shapes.method}\n")
        fh.write(",".join(TIP_TRACK_COLUMNS) + "\n")
        for row, ok in zip(table.tolist(), shapes.valid):
            fh.write(",".join(map(repr, row)) + ("," + ("1" if ok else "0")) + "\n")
    return out
