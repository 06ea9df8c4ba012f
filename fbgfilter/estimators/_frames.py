"""What the per-frame estimators take from a :class:`~fbgfilter.Sensor`: one frame as
curvature with its per-station covariance."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..fiber import CurvatureMeasurement
from ..sensor import Sensor

def curvature_frame(sensor: Sensor, z: ArrayLike, what: str
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64],
                               CurvatureMeasurement | None]:
    """One frame of ``sensor`` as curvature and its per-station covariance.

    Parameters
    ----------
    sensor : Sensor
        Its noise must be known.
    z : (M, 2) or (M, C) array_like
        Curvature (u1, u2) in 1/m ((M, 3) with u3 accepted, u3 ignored) or Bragg
        wavelengths in nm, per ``sensor.level``; NaN marks a missing value.
    what : str
        The estimator's name, for the messages.

    Returns
    -------
    curvature : (M, 2)
        1/m, NaN at missing values (at wavelength level: a station with too few usable
        cores).
    cov : (M, 2, 2)
        Per-station covariance of (u1, u2), (1/m)² (the identity at missing stations).
    conversion : CurvatureMeasurement or None
        The wavelength conversion (None at curvature level).
    """
    sensor.require_noise(what)
    zz = np.asarray(z, dtype=float)
    if sensor.level == "curvature" and zz.shape == (sensor.n_stations, 3):
        # (u1, u2, u3) as the rod solver gives it: the torsion u3 is not measured
        zz = zz[:, :2]
    zz = sensor.check_measurements(zz, frames=False)
    if sensor.level == "curvature":
        return zz, sensor.curvature_noise_cov(), None
    meas = sensor.curvature_from_wavelengths(zz)
    return meas.curvature, converted_cov(meas), meas


def converted_cov(meas: CurvatureMeasurement) -> NDArray[np.float64]:
    """The per-station covariance (M, 2, 2) of one converted frame, the identity at
    its invalid stations (whose curvature is NaN)."""
    return np.where(meas.valid[:, None, None], meas.covariance, np.eye(2))
