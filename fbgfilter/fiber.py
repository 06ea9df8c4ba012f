"""Multicore fiber Bragg grating (FBG) shape-sensing fiber model.

This module maps the body-frame curvature of a rod to the Bragg wavelengths
of the gratings of a multicore fiber glued along the rod, and back.

Conventions
-----------
* SI units everywhere, except wavelengths (nm) and wavelength noise (pm).
* The rod's body frame is ``(d1, d2, d3)`` with ``d3`` the tangent.  The
  body-frame curvature is ``u = (u1, u2, u3)`` in 1/m: ``u1`` is bending
  about ``d1``, ``u2`` bending about ``d2`` and ``u3`` twist.
* A core at cross-section coordinates ``(x, y)`` (``x`` along ``d1``, ``y``
  along ``d2``, metres, relative to the rod's neutral axis) has bending
  strain ``eps = u1 * y - u2 * x``; this follows from
  ``d/ds (p + x d1 + y d2) . d3 = 1 - x u2 + y u1``.
* Core ``k`` sits at ``x_k = ox + r_k cos(phi_k + phi0)``,
  ``y_k = oy + r_k sin(phi_k + phi0)``.
* Bragg wavelength:
  ``lambda = lambda0 * (1 + gauge_factor * eps + temperature_sensitivity * dT)``.

The model is linear in ``(u1, u2)``, in the axial strain and in the
temperature change.  Per station and core the wavelength shift relative to
the strain-free wavelength ``lambda0`` is::

    lambda - lambda0 = lambda0 * (gauge_factor * (y u1 - x u2) + c)

with the *common mode* ``c = gauge_factor * eps_axial +
temperature_sensitivity * dT`` (dimensionless fractional shift) shared by all
cores of a station.  :meth:`MulticoreFiber.curvature_from_wavelengths`
solves this per station by weighted least squares for ``(u1, u2, c)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "DEFAULT_BRAGG_WAVELENGTH_NM",
    "DEFAULT_CORE_RADIUS",
    "DEFAULT_GAUGE_FACTOR",
    "DEFAULT_TEMPERATURE_SENSITIVITY",
    "Calibration",
    "CurvatureMeasurement",
    "MulticoreFiber",
    "calibrate",
]

#: Default strain-free Bragg wavelength, nm.
DEFAULT_BRAGG_WAVELENGTH_NM: float = 1550.0
#: Default radial offset of the outer cores, m.
DEFAULT_CORE_RADIUS: float = 37.5e-6
#: Default gauge factor ``1 - p_e`` (dimensionless).
DEFAULT_GAUGE_FACTOR: float = 0.78
#: Default temperature sensitivity, 1/K (about 10 pm/K at 1550 nm).
DEFAULT_TEMPERATURE_SENSITIVITY: float = 6.45e-6

_PM_TO_NM = 1e-3
# Relative eigenvalue threshold of the column-scaled normal matrix below which
# the (u1, u2, common-mode) system of a station is considered rank deficient.
_RANK_TOL = 1e-9


# ---------------------------------------------------------------------------
# validation helpers
# ---------------------------------------------------------------------------
def _readonly(a: NDArray[Any]) -> NDArray[Any]:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


def _float_array(value: ArrayLike, name: str) -> NDArray[np.float64]:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numeric array-like; got {value!r}") from exc
    return a


def _finite(a: NDArray[np.float64], name: str) -> None:
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite (no NaN or inf)")


def _finite_scalar(value: Any, name: str) -> float:
    a = _float_array(value, name)
    if a.ndim != 0:
        raise ValueError(f"{name} must be a scalar; got shape {a.shape}")
    _finite(a, name)
    return float(a)


def _broadcast(a: NDArray[np.float64], shape: tuple[int, ...], name: str,
               expected: str) -> NDArray[np.float64]:
    try:
        return np.broadcast_to(a, shape)
    except ValueError as exc:
        raise ValueError(
            f"{name} must be {expected}; got shape {a.shape} "
            f"(cannot broadcast to {shape})") from exc


# ---------------------------------------------------------------------------
# results
# ---------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class CurvatureMeasurement:
    """Curvature estimated from one (or a batch of) multicore FBG read-out(s).

    ``...`` denotes the optional leading batch shape of the wavelengths the
    measurement was computed from (empty for a single ``(M, C)`` read-out).

    Attributes
    ----------
    curvature : NDArray, shape (..., M, 2)
        Estimated bending curvature ``(u1, u2)`` per station, 1/m.  NaN at
        invalid stations.
    covariance : NDArray, shape (..., M, 2, 2)
        Covariance of ``curvature`` propagated from the wavelength noise,
        (1/m)^2.  At invalid stations the diagonal is ``inf`` and the
        off-diagonal is 0 (no information; the information matrix is zero).
    common_mode : NDArray, shape (..., M)
        Estimated common mode
        ``gauge_factor * eps_axial + temperature_sensitivity * dT``
        (dimensionless fractional wavelength shift).  NaN at invalid stations.
    valid : NDArray of bool, shape (..., M)
        True where at least 3 cores with a finite wavelength and a
        non-degenerate geometry were available.
    n_cores_used : NDArray of int, shape (..., M)
        Number of cores with a finite wavelength at each station.
    """

    curvature: NDArray[np.float64]
    covariance: NDArray[np.float64]
    common_mode: NDArray[np.float64]
    valid: NDArray[np.bool_]
    n_cores_used: NDArray[np.int_]

    def __post_init__(self) -> None:
        for name in ("curvature", "covariance", "common_mode", "valid", "n_cores_used"):
            object.__setattr__(self, name, _readonly(getattr(self, name)))


@dataclass(frozen=True, eq=False)
class Calibration:
    """Per-station linear map from wavelength shifts to curvature.

    ``curvature = gain @ (wavelengths - reference) + offset`` per station.

    Attributes
    ----------
    gain : NDArray, shape (M, 2, C)
        Gain matrices, 1/(m nm).
    offset : NDArray, shape (M, 2)
        Curvature offsets, 1/m.
    residual_std : NDArray, shape (M, 2)
        Standard deviation of the fit residuals of ``(u1, u2)`` per station,
        1/m (NaN where the fit has no residual degrees of freedom).
    reference : NDArray, shape (M, C)
        Reference wavelengths subtracted before applying ``gain``, nm.
    parameter_cov : NDArray, shape (M, 2 (C + 1), 2 (C + 1)), optional
        Covariance of the fitted parameters of each station (:func:`calibrate`), in the
        order ``(gain[m, 0, :], offset[m, 0], gain[m, 1, :], offset[m, 1])``: entry
        ``i (C + 1) + a`` is ``gain[m, i, a]`` (1/(m nm)) for ``a < C`` and
        ``offset[m, i]`` (1/m) for ``a = C``. None: not known (e.g. matrices read from
        a file without it). A station whose covariance could not be estimated (no
        residual degrees of freedom and no given noise) is NaN.
    """

    gain: NDArray[np.float64]
    offset: NDArray[np.float64]
    residual_std: NDArray[np.float64]
    reference: NDArray[np.float64]
    parameter_cov: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        gain = _float_array(self.gain, "gain")
        if gain.ndim != 3 or gain.shape[1] != 2:
            raise ValueError(f"gain must have shape (M, 2, C); got {gain.shape}")
        m, _, c = gain.shape
        _finite(gain, "gain")
        offset = _float_array(self.offset, "offset")
        if offset.shape != (m, 2):
            raise ValueError(f"offset must have shape ({m}, 2); got {offset.shape}")
        _finite(offset, "offset")
        residual_std = _float_array(self.residual_std, "residual_std")
        if residual_std.shape != (m, 2):
            raise ValueError(
                f"residual_std must have shape ({m}, 2); got {residual_std.shape}")
        reference = _float_array(self.reference, "reference")
        if reference.shape != (m, c):
            raise ValueError(
                f"reference must have shape ({m}, {c}); got {reference.shape}")
        _finite(reference, "reference")
        for name, value in (("gain", gain), ("offset", offset),
                            ("residual_std", residual_std), ("reference", reference)):
            object.__setattr__(self, name, _readonly(value))
        if self.parameter_cov is not None:
            cov = _float_array(self.parameter_cov, "parameter_cov")
            n = 2 * (c + 1)
            if cov.shape != (m, n, n):
                raise ValueError(f"parameter_cov must have shape ({m}, {n}, {n}) (per "
                                 f"station: gain row u1, offset u1, gain row u2, offset "
                                 f"u2); got {cov.shape}")
            if np.any(np.isinf(cov)):
                raise ValueError("parameter_cov must not contain inf (NaN marks a station "
                                 "without a covariance)")
            known = ~np.isnan(cov).any(axis=(1, 2))
            if np.isnan(cov[~known]).sum() != (~known).sum() * n * n:
                raise ValueError("parameter_cov: a station's covariance must be all NaN "
                                 "(unknown) or all finite")
            ck = cov[known]
            if not np.allclose(ck, np.swapaxes(ck, 1, 2), rtol=1e-9,
                               atol=1e-12 * max(float(np.abs(ck).max(initial=0.0)), 1e-300)):
                raise ValueError("parameter_cov must be symmetric per station")
            object.__setattr__(self, "parameter_cov", _readonly(cov))

    def projected_gain(self) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        """The gains projected off the common-mode direction, with their covariance.

        A shift common to every core of a station (temperature, axial strain) moves the
        wavelengths along ``1 = (1, ..., 1)``. When that common mode does not vary in the
        calibration frames, or after the mean over the cores has been subtracted
        (``calibrate(..., common_mode="mean")``, the needle package's default), the
        gain's component along ``1`` is not identifiable from the data: gains that
        differ only along it map every measured (mean-free) shift to the same
        curvature. Compare gains (a fit with the truth, two fits) by ``G P`` with
        ``P = I - 1 1ᵀ / C``, which is what this returns.

        Returns
        -------
        gain : NDArray, shape (M, 2, C)
            ``gain[m] @ P``, 1/(m nm).
        cov : NDArray, shape (M, 2 C, 2 C) or None
            Covariance of ``gain.reshape(M, 2 C)`` (row-major: the u1 row, then the
            u2 row), propagated from :attr:`parameter_cov` (None without it). It is
            singular along the common mode (rank at most 2 (C - 1)).
        """
        m, _, c = self.gain.shape
        proj = np.eye(c) - np.full((c, c), 1.0 / c)
        gp = self.gain @ proj
        if self.parameter_cov is None:
            return gp, None
        # vec(G P) = J vec([G, o]) with J = I_2 ⊗ [P 0]
        sel = np.zeros((c, c + 1))
        sel[:, :c] = proj
        jac = np.kron(np.eye(2), sel)                                   # (2C, 2(C+1))
        cov = jac @ self.parameter_cov @ jac.T
        return gp, 0.5 * (cov + np.swapaxes(cov, 1, 2))

    @property
    def n_stations(self) -> int:
        """Number of stations ``M``."""
        return int(self.gain.shape[0])

    @property
    def n_cores(self) -> int:
        """Number of cores ``C``."""
        return int(self.gain.shape[2])

    def apply(self, wavelengths: ArrayLike) -> NDArray[np.float64]:
        """Map wavelengths to curvature with the calibrated linear model.

        Parameters
        ----------
        wavelengths : array_like, shape (..., M, C)
            Bragg wavelengths, nm.  NaN propagates to the curvature of the
            affected station.

        Returns
        -------
        NDArray, shape (..., M, 2)
            Curvature ``(u1, u2)``, 1/m.
        """
        wl = _float_array(wavelengths, "wavelengths")
        if wl.ndim < 2 or wl.shape[-2:] != (self.n_stations, self.n_cores):
            raise ValueError(
                f"wavelengths must have shape (..., {self.n_stations}, {self.n_cores}); "
                f"got {wl.shape}")
        if np.any(np.isinf(wl)):
            raise ValueError("wavelengths must not contain inf")
        shift = wl - self.reference
        return np.einsum("mkc,...mc->...mk", self.gain, shift) + self.offset


# ---------------------------------------------------------------------------
# fiber model
# ---------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class MulticoreFiber:
    """Multicore fiber with Bragg gratings at common arc-length stations.

    All array fields are stored as read-only float arrays; the instance has
    no mutable state.

    Parameters
    ----------
    stations : array_like, shape (M,)
        Arc-length positions of the gratings along the rod, m.  Finite,
        ``>= 0`` and strictly increasing.
    core_angles : array_like, shape (K,)
        Angles of the outer cores, rad, measured from ``d1`` towards ``d2``
        (before adding ``angular_offset``).  Default ``(0, 2 pi/3, 4 pi/3)``.
    core_radii : float or array_like, shape (K,)
        Radial offsets of the outer cores from the fiber axis, m, ``>= 0``.
        A scalar applies to every outer core.  Default 37.5e-6.
    center_core : bool
        Whether the fiber has a centre core at ``r = 0``.  When present it is
        core index 0 and the outer cores follow.  Default True.
    angular_offset : float
        Angle ``phi0`` of the fiber's core pattern relative to ``d1``, rad.
    axis_offset : array_like, shape (2,)
        Offset ``(ox, oy)`` of the fiber axis from the rod's neutral axis in
        the ``(d1, d2)`` cross-section, m.
    bragg_wavelength : float or array_like, shape (C,) or (M, C)
        Strain-free Bragg wavelength ``lambda0`` at the reference
        temperature per station and core, nm, positive.  Default 1550.0.
        Stored with shape (M, C).
    gauge_factor : float
        Strain sensitivity ``1 - p_e`` (dimensionless), positive.  Default
        0.78.
    temperature_sensitivity : float
        Fractional wavelength shift per kelvin, 1/K.  Default 6.45e-6.

    Notes
    -----
    ``C = K + 1`` with a centre core, ``C = K`` otherwise.  Recovering
    curvature requires at least three cores whose positions are not
    collinear (e.g. the default 3 outer cores, with or without centre core).
    """

    stations: NDArray[np.float64]
    core_angles: NDArray[np.float64] = (0.0, 2.0 * np.pi / 3.0, 4.0 * np.pi / 3.0)  # type: ignore[assignment]
    core_radii: NDArray[np.float64] | float = DEFAULT_CORE_RADIUS
    center_core: bool = True
    angular_offset: float = 0.0
    axis_offset: NDArray[np.float64] = (0.0, 0.0)  # type: ignore[assignment]
    bragg_wavelength: NDArray[np.float64] | float = DEFAULT_BRAGG_WAVELENGTH_NM
    gauge_factor: float = DEFAULT_GAUGE_FACTOR
    temperature_sensitivity: float = DEFAULT_TEMPERATURE_SENSITIVITY
    _positions: NDArray[np.float64] = field(init=False, repr=False)
    # a memo of :meth:`_operator` (a pure function of the fields and its arguments)
    _operators: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        stations = _float_array(self.stations, "stations")
        if stations.ndim != 1 or stations.size == 0:
            raise ValueError(
                f"stations must be a non-empty 1-D array of shape (M,); got shape {stations.shape}")
        _finite(stations, "stations")
        if np.any(stations < 0):
            raise ValueError("stations must be >= 0 (arc length in m)")
        if np.any(np.diff(stations) <= 0):
            raise ValueError("stations must be strictly increasing")

        angles = _float_array(self.core_angles, "core_angles")
        if angles.ndim != 1:
            raise ValueError(
                f"core_angles must be a 1-D array of shape (K,); got shape {angles.shape}")
        _finite(angles, "core_angles")

        radii = _float_array(self.core_radii, "core_radii")
        if radii.ndim > 1 or (radii.ndim == 1 and radii.shape != angles.shape):
            raise ValueError(
                f"core_radii must be a scalar or have shape {angles.shape} like "
                f"core_angles; got shape {radii.shape}")
        _finite(radii, "core_radii")
        if np.any(radii < 0):
            raise ValueError("core_radii must be >= 0 (radial offsets in m)")
        radii = np.broadcast_to(radii, angles.shape).astype(float)

        if not isinstance(self.center_core, (bool, np.bool_)):
            raise ValueError(f"center_core must be a bool; got {self.center_core!r}")
        center = bool(self.center_core)
        n_cores = angles.size + int(center)
        if n_cores == 0:
            raise ValueError("core_angles must not be empty when center_core is False")

        phi0 = _finite_scalar(self.angular_offset, "angular_offset")
        axis = _float_array(self.axis_offset, "axis_offset")
        if axis.shape != (2,):
            raise ValueError(f"axis_offset must have shape (2,); got shape {axis.shape}")
        _finite(axis, "axis_offset")

        m = stations.size
        lam0 = _float_array(self.bragg_wavelength, "bragg_wavelength")
        if lam0.ndim not in (0, 1, 2) or (lam0.ndim == 1 and lam0.shape != (n_cores,)) or (
                lam0.ndim == 2 and lam0.shape != (m, n_cores)):
            raise ValueError(
                f"bragg_wavelength must be a scalar or have shape ({n_cores},) or "
                f"({m}, {n_cores}) (nm); got shape {lam0.shape}")
        _finite(lam0, "bragg_wavelength")
        if np.any(lam0 <= 0):
            raise ValueError("bragg_wavelength must be positive (nm)")
        lam0 = np.broadcast_to(lam0, (m, n_cores))

        gauge = _finite_scalar(self.gauge_factor, "gauge_factor")
        if gauge <= 0:
            raise ValueError(f"gauge_factor must be positive; got {gauge}")
        k_t = _finite_scalar(self.temperature_sensitivity, "temperature_sensitivity")

        r_all = np.concatenate([np.zeros(int(center)), radii])
        a_all = np.concatenate([np.zeros(int(center)), angles]) + phi0
        positions = np.column_stack([axis[0] + r_all * np.cos(a_all),
                                     axis[1] + r_all * np.sin(a_all)])

        setattr_ = object.__setattr__
        setattr_(self, "stations", _readonly(stations))
        setattr_(self, "core_angles", _readonly(angles))
        setattr_(self, "core_radii", _readonly(radii))
        setattr_(self, "center_core", center)
        setattr_(self, "angular_offset", phi0)
        setattr_(self, "axis_offset", _readonly(axis))
        setattr_(self, "bragg_wavelength", _readonly(lam0))
        setattr_(self, "gauge_factor", gauge)
        setattr_(self, "temperature_sensitivity", k_t)
        setattr_(self, "_positions", _readonly(positions))
        setattr_(self, "_operators", {})

    # -- geometry ----------------------------------------------------------
    @property
    def n_cores(self) -> int:
        """Number of cores ``C`` (centre core included)."""
        return int(self._positions.shape[0])

    @property
    def n_stations(self) -> int:
        """Number of grating stations ``M``."""
        return int(self.stations.size)

    @property
    def core_positions(self) -> NDArray[np.float64]:
        """Core positions ``(x, y)`` relative to the rod's neutral axis.

        Returns
        -------
        NDArray, shape (C, 2)
            ``x`` along ``d1`` and ``y`` along ``d2``, m (read-only).
        """
        return self._positions

    @property
    def strain_matrix(self) -> NDArray[np.float64]:
        """Bending-strain matrix ``S`` with ``eps_bending = S @ (u1, u2)``.

        Returns
        -------
        NDArray, shape (C, 2)
            Row ``k`` is ``(y_k, -x_k)``, m.
        """
        s = np.column_stack([self._positions[:, 1], -self._positions[:, 0]])
        s.setflags(write=False)
        return s

    # -- forward model -----------------------------------------------------
    def _check_curvature(self, curvature: ArrayLike) -> NDArray[np.float64]:
        u = _float_array(curvature, "curvature")
        if u.ndim < 2 or u.shape[-2] != self.n_stations or u.shape[-1] not in (2, 3):
            raise ValueError(
                f"curvature must have shape ({self.n_stations}, 2) or ({self.n_stations}, 3) "
                f"(optionally with leading batch dimensions); got shape {u.shape}")
        _finite(u, "curvature")
        return u[..., :2]

    def _per_station(self, value: ArrayLike, name: str,
                     shape: tuple[int, ...]) -> NDArray[np.float64]:
        a = _float_array(value, name)
        _finite(a, name)
        return _broadcast(a, shape, name, f"a scalar or an array of shape ({self.n_stations},)")

    def core_strains(self, curvature: ArrayLike,
                     axial_strain: ArrayLike = 0.0) -> NDArray[np.float64]:
        """Total strain of every core at every station.

        Parameters
        ----------
        curvature : array_like, shape (M, 2) or (M, 3)
            Body-frame curvature per station, 1/m; the twist ``u3`` is
            ignored.  Leading batch dimensions ``(..., M, 2|3)`` are allowed.
        axial_strain : float or array_like, shape (M,)
            Axial strain common to all cores (dimensionless).

        Returns
        -------
        NDArray, shape (M, C)
            Core strains ``axial_strain + u1 * y_k - u2 * x_k``
            (dimensionless), with the same leading batch dimensions as
            ``curvature``.
        """
        u = self._check_curvature(curvature)
        axial = self._per_station(axial_strain, "axial_strain", u.shape[:-1])
        return u @ self.strain_matrix.T + axial[..., None]

    def wavelengths(self, curvature: ArrayLike, axial_strain: ArrayLike = 0.0,
                    temperature_change: ArrayLike = 0.0) -> NDArray[np.float64]:
        """Bragg wavelengths for a given curvature, axial strain and temperature.

        Parameters
        ----------
        curvature : array_like, shape (M, 2) or (M, 3)
            Body-frame curvature per station, 1/m (``u3`` ignored).  Leading
            batch dimensions are allowed.
        axial_strain : float or array_like, shape (M,)
            Axial strain (dimensionless).
        temperature_change : float or array_like, shape (M,)
            Temperature change from the reference temperature, K.

        Returns
        -------
        NDArray, shape (M, C)
            ``lambda0 * (1 + gauge_factor * eps + temperature_sensitivity * dT)``,
            nm, with the same leading batch dimensions as ``curvature``.
        """
        eps = self.core_strains(curvature, axial_strain)
        d_t = self._per_station(temperature_change, "temperature_change", eps.shape[:-1])
        return self.bragg_wavelength * (
            1.0 + self.gauge_factor * eps + self.temperature_sensitivity * d_t[..., None])

    def wavelength_jacobian(self) -> NDArray[np.float64]:
        """Derivative of the wavelengths with respect to ``(u1, u2)``.

        The model is linear, so the Jacobian is exact and independent of the
        operating point.

        Returns
        -------
        NDArray, shape (M, C, 2)
            ``d lambda[m, k] / d u[m, j] = lambda0[m, k] * gauge_factor * S[k, j]``,
            nm m.
        """
        return self.bragg_wavelength[:, :, None] * self.gauge_factor * self.strain_matrix[None]

    def measurement_matrix(self) -> NDArray[np.float64]:
        """Design matrix of the wavelength shifts in ``(u1, u2, c)``.

        ``lambda - lambda0 = H @ (u1, u2, c)`` per station, with ``c`` the
        common mode (dimensionless).

        Returns
        -------
        NDArray, shape (M, C, 3)
            Columns: ``lambda0 * gauge_factor * S`` (nm m) and ``lambda0``
            (nm).
        """
        return np.concatenate(
            [self.wavelength_jacobian(), self.bragg_wavelength[:, :, None]], axis=-1)

    # -- inverse model -----------------------------------------------------
    def _noise_nm(self, noise_pm: ArrayLike) -> NDArray[np.float64]:
        sigma = _float_array(noise_pm, "noise_pm")
        _finite(sigma, "noise_pm")
        if np.any(sigma <= 0):
            raise ValueError("noise_pm must be positive (wavelength noise std in pm)")
        if sigma.ndim > 2:
            raise ValueError(
                f"noise_pm must be a scalar or have shape ({self.n_cores},) or "
                f"({self.n_stations}, {self.n_cores}); got shape {sigma.shape}")
        sigma = _broadcast(sigma, (self.n_stations, self.n_cores), "noise_pm",
                           f"a scalar or have shape ({self.n_cores},) or "
                           f"({self.n_stations}, {self.n_cores})")
        return sigma * _PM_TO_NM

    def _operator(self, mask: NDArray[np.bool_], sigma_nm: NDArray[np.float64]
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
        """:meth:`_solve` for one set of cores (M, C), remembered per (cores, noise):
        the trackers' snapshot fits and the recordings' conversions ask for the same few
        (read-only arrays; at most 16 kept)."""
        key = (mask.tobytes(), sigma_nm.tobytes())
        cache = self._operators
        hit = cache.get(key)
        if hit is None:
            hit = tuple(_readonly(a) for a in self._solve(mask, sigma_nm))
            if len(cache) >= 16:
                cache.clear()
            cache[key] = hit
        return hit

    def _solve(self, mask: NDArray[np.bool_], sigma_nm: NDArray[np.float64]
               ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
        """Weighted least-squares operator per station.

        Parameters
        ----------
        mask : shape (..., M, C)
            Cores used.
        sigma_nm : shape (M, C)
            Wavelength noise std, nm.

        Returns
        -------
        gain : shape (..., M, 3, C)
            Map from wavelength shift (nm) to ``(u1, u2, c)``; zero columns for
            unused cores, NaN at invalid stations.
        cov : shape (..., M, 3, 3)
            Covariance of ``(u1, u2, c)``; NaN at invalid stations.
        valid : shape (..., M)
        """
        h = self.measurement_matrix()                           # (M, C, 3)
        w = np.where(mask, 1.0 / sigma_nm**2, 0.0)              # (..., M, C)
        hw = np.swapaxes(h, -1, -2) * w[..., None, :]          # (..., M, 3, C)
        normal = hw @ h                                         # (..., M, 3, 3)
        # Fixed physical column scaling (not Jacobi scaling, which would hide
        # a column that is zero up to round-off, e.g. collinear cores):
        # curvature columns in units of lambda0 * gauge * spread, common mode
        # in units of lambda0.
        pos = self._positions
        spread = float(np.sqrt(np.mean(np.sum((pos - pos.mean(axis=0)) ** 2, axis=1))))
        lam = float(np.mean(self.bragg_wavelength))
        ok = mask.sum(axis=-1) >= 3
        if spread == 0.0:
            ok &= False
            spread = 1.0
        scale = np.array([1.0 / (lam * self.gauge_factor * spread)] * 2 + [1.0 / lam])
        scaled = normal * scale[:, None] * scale[None, :]
        eye = np.eye(3)
        scaled = np.where(ok[..., None, None], scaled, eye)
        eig = np.linalg.eigvalsh(scaled)
        ok &= eig[..., 0] > _RANK_TOL * eig[..., -1]
        scaled = np.where(ok[..., None, None], scaled, eye)
        inv = np.linalg.inv(scaled)
        inv = 0.5 * (inv + np.swapaxes(inv, -1, -2)) * scale[:, None] * scale[None, :]
        gain = inv @ hw
        gain = np.where(ok[..., None, None], gain, np.nan)
        cov = np.where(ok[..., None, None], inv, np.nan)
        return gain, cov, ok

    def _require_identifiable(self, ok: NDArray[np.bool_]) -> None:
        if not np.all(ok):
            raise ValueError(
                "fiber: the core geometry cannot separate (u1, u2, common mode); at least 3 "
                "cores with non-collinear positions are required")

    def inverse_matrix(self, noise_pm: ArrayLike = 1.0) -> NDArray[np.float64]:
        """Linear map from wavelength shifts to curvature, all cores valid.

        This is the weighted least-squares estimator used by
        :meth:`curvature_from_wavelengths` when every core is present:
        ``curvature[m] = G[m] @ (wavelengths[m] - reference[m])``.  It rejects
        the common mode exactly (``G[m] @ bragg_wavelength[m] == 0``).

        Parameters
        ----------
        noise_pm : float or array_like, shape (C,) or (M, C)
            Wavelength noise std, pm (only relative values matter).

        Returns
        -------
        NDArray, shape (M, 2, C)
            Gain ``G``, 1/(m nm).

        Raises
        ------
        ValueError
            If the core geometry is not identifiable (fewer than 3 cores or
            collinear cores).
        """
        sigma = self._noise_nm(noise_pm)
        gain, _, ok = self._solve(np.ones((self.n_stations, self.n_cores), bool), sigma)
        self._require_identifiable(ok)
        return gain[:, :2, :]

    def curvature_noise_covariance(self, noise_pm: ArrayLike = 1.0) -> NDArray[np.float64]:
        """Covariance of the curvature estimate caused by wavelength noise.

        Assumes every core is valid and independent Gaussian wavelength noise.

        Parameters
        ----------
        noise_pm : float or array_like, shape (C,) or (M, C)
            Wavelength noise std, pm.

        Returns
        -------
        NDArray, shape (M, 2, 2)
            Covariance of ``(u1, u2)``, (1/m)^2.

        Raises
        ------
        ValueError
            If the core geometry is not identifiable.
        """
        sigma = self._noise_nm(noise_pm)
        _, cov, ok = self._solve(np.ones((self.n_stations, self.n_cores), bool), sigma)
        self._require_identifiable(ok)
        return cov[:, :2, :2]

    def curvature_from_wavelengths(self, wavelengths: ArrayLike,
                                   reference: ArrayLike | None = None,
                                   noise_pm: ArrayLike = 1.0) -> CurvatureMeasurement:
        """Estimate curvature and common mode from measured wavelengths.

        Per station, solves by weighted least squares
        ``wavelengths - reference = H @ (u1, u2, c)`` (see
        :meth:`measurement_matrix`) using every core with a finite
        wavelength.  The common mode ``c`` absorbs axial strain and
        temperature, so it is rejected by the centre core or, without one, by
        the mean of the outer cores.

        Parameters
        ----------
        wavelengths : array_like, shape (M, C)
            Measured Bragg wavelengths, nm.  NaN marks a missing grating or
            core.  Leading batch dimensions ``(..., M, C)`` are allowed and
            each read-out is solved independently.
        reference : array_like, shape (M, C), optional
            Wavelengths at zero strain and the reference temperature, nm.
            Defaults to :attr:`bragg_wavelength`.  The sensitivities always
            come from :attr:`bragg_wavelength`; ``reference`` only sets the
            zero.
        noise_pm : float or array_like, shape (C,) or (M, C)
            Wavelength noise std, pm; sets the weights and the covariance.

        Returns
        -------
        CurvatureMeasurement
            Curvature ``(..., M, 2)``, covariance ``(..., M, 2, 2)``, common
            mode ``(..., M)``, validity ``(..., M)`` and cores used.  A
            station with fewer than 3 finite cores (or collinear valid cores)
            gets NaN curvature/common mode, ``valid=False`` and an ``inf``
            diagonal covariance; no exception is raised.
        """
        wl = _float_array(wavelengths, "wavelengths")
        mc = (self.n_stations, self.n_cores)
        if wl.ndim < 2 or wl.shape[-2:] != mc:
            raise ValueError(
                f"wavelengths must have shape {mc} (optionally with leading batch "
                f"dimensions); got shape {wl.shape}")
        if np.any(np.isinf(wl)):
            raise ValueError("wavelengths must not contain inf (use NaN for missing cores)")
        if reference is None:
            ref = self.bragg_wavelength
        else:
            ref = _float_array(reference, "reference")
            if ref.shape != mc:
                raise ValueError(f"reference must have shape {mc}; got shape {ref.shape}")
            _finite(ref, "reference")
            if np.any(ref <= 0):
                raise ValueError("reference must be positive (nm)")
        sigma = self._noise_nm(noise_pm)

        mask = np.isfinite(wl)
        shift = np.where(mask, wl - ref, 0.0)
        first = mask[(0,) * (mask.ndim - 2)]
        if mask.ndim == 2 or np.array_equal(np.broadcast_to(first, mask.shape), mask):
            # same set of cores in every read-out: one operator for the batch, as a
            # product batched over the stations (M gemms of (frames, C) x (C, 3))
            gain, cov, ok = self._operator(first, sigma)
            batch = mask.shape[:-2]
            flat = shift.reshape((-1,) + mc).transpose(1, 0, 2)       # (M, N, C)
            theta = np.matmul(flat, gain.transpose(0, 2, 1))          # (M, N, 3)
            theta = theta.transpose(1, 0, 2).reshape(batch + (mc[0], 3))
            cov2 = np.broadcast_to(_curvature_cov(cov, ok), batch + (mc[0], 2, 2))
            ok = np.broadcast_to(ok, batch + ok.shape)
        else:
            gain, cov, ok = self._solve(mask, sigma)
            theta = np.einsum("...ij,...j->...i", gain, shift)      # (..., M, 3)
            cov2 = _curvature_cov(cov, ok)
        return CurvatureMeasurement(
            curvature=theta[..., :2],
            covariance=cov2,
            common_mode=theta[..., 2],
            valid=ok,
            n_cores_used=mask.sum(axis=-1),
        )


def _curvature_cov(cov: NDArray[np.float64], ok: NDArray[np.bool_]) -> NDArray[np.float64]:
    """The (u1, u2) block of the (u1, u2, c) covariance (..., M, 3, 3); at an invalid
    station an infinite diagonal (no information)."""
    inf_cov = np.where(np.eye(2, dtype=bool), np.inf, 0.0)
    return np.where(ok[..., None, None], cov[..., :2, :2], inf_cov)


# ---------------------------------------------------------------------------
# calibration
# ---------------------------------------------------------------------------
def calibrate(wavelengths: ArrayLike, curvature: ArrayLike,
              reference: ArrayLike | None = None,
              rcond: float | None = None, *, common_mode: str = "fit",
              noise_pm: ArrayLike | None = None) -> Calibration:
    """Fit per-station gain matrices and offsets, with their covariance, from frames of
    known curvature (jig data).

    For every station ``m`` solves by ordinary linear least squares
    ``curvature[f, m] ≈ gain[m] @ (wavelengths[f, m] - reference[m]) + offset[m]``
    over the frames ``f``.  The model needs no fiber geometry, so it absorbs
    errors in core angles, radii, gauge factor and Bragg wavelengths.

    Parameters
    ----------
    wavelengths : array_like, shape (F, M, C)
        Measured wavelengths (or wavelength shifts), nm.  Frames with a NaN at a
        station are excluded from that station's fit.
    curvature : array_like, shape (F, M, 2) or (F, M, 3)
        Known curvature of every frame, 1/m (``u3`` ignored); finite.
    reference : array_like, shape (M, C), optional
        Reference wavelengths, nm.  Defaults to the mean wavelength over the
        frames (which centres the data; ``offset`` is then the curvature at
        the mean wavelengths).  Passing the zero-strain wavelengths makes
        ``offset`` the curvature offset at zero strain (zeros: the input is shifts).
    rcond : float, optional
        Cut-off ratio for small singular values of the design matrix
        ``[wavelengths - reference, 1]``, passed to :func:`numpy.linalg.lstsq`
        (default: numpy's machine-precision cut-off).  See Notes.
    common_mode : {"fit", "mean"}
        "fit" (default): the gain acts on the shifts as measured, so it rejects a
        common shift only if the common mode varies in the frames (Notes).
        "mean": the mean over the C cores of each station's shifts is subtracted
        before the fit (the default temperature compensation of the
        python-needle-shape-sensing package, over all C channels here), so the gain
        rejects a common shift exactly (``gain[m] @ 1 = 0``) and its component along
        ``1`` is not a fitted parameter.
    noise_pm : float or array_like, shape (C,) or (M, C), optional
        Wavelength noise std of the jig frames, pm.  Given: the parameter covariance
        follows from it (the residual curvature covariance is
        ``gain diag(σ²) gainᵀ``).  None: from the fit residuals (needs more complete
        frames than parameters).

    Returns
    -------
    Calibration
        Gain ``(M, 2, C)``, offset ``(M, 2)``, residual std ``(M, 2)``,
        reference ``(M, C)`` and ``parameter_cov`` ``(M, 2 (C + 1), 2 (C + 1))``.

    Notes
    -----
    **Uncertainty.**  Per station and output component ``i`` the coefficients
    ``β_i = (gain[m, i], offset[m, i])`` are an ordinary least-squares fit on the
    design matrix ``X = [shifts, 1]``, so ``cov(β_i, β_j) = Σ_ij (Xᵀ X)⁻¹`` with
    ``Σ`` the 2 × 2 covariance of the curvature residuals (from the residuals, or
    from ``noise_pm`` through the gain).  The jig curvatures are taken as exact; the
    noise is in the measured shifts, which makes the least-squares gain biased
    towards zero by the relative amount ``σ² / var(shift)`` (errors in variables:
    about 4e-5 for 1 pm noise on a jig that bends to ±3 1/m with 37.5 µm cores),
    negligible against its standard error unless the frames are very many.

    **Common mode.**  With a centre core (or without temperature changes on the jig)
    the shifts of the frames span fewer directions than there are cores: the gain
    along the unexcited directions is fitted to wavelength noise alone (estimate
    near zero, with the large standard error the covariance reports).  A shift
    common to all cores (``1``) is such a direction whenever temperature and axial
    strain stay constant on the jig; compare gains projected off it
    (:meth:`Calibration.projected_gain`).  With ``common_mode="fit"`` and no
    common-mode variation the gain does not reject the common mode in general.
    Directions whose singular values fall below ``rcond`` are truncated (minimum
    norm): pass an ``rcond`` somewhat above (noise / range of the wavelength shifts)
    to drop directions that carry only noise or round-off (about 1e-13 nm for
    wavelengths near 1550 nm); their covariance is then not represented (zero).

    Raises
    ------
    ValueError
        On inconsistent shapes, non-finite curvature or reference, a station with
        no complete frame, or an unknown ``common_mode``.
    """
    wl = _float_array(wavelengths, "wavelengths")
    if wl.ndim != 3:
        raise ValueError(f"wavelengths must have shape (F, M, C); got shape {wl.shape}")
    n_f, n_m, n_c = wl.shape
    if np.any(np.isinf(wl)):
        raise ValueError("wavelengths must not contain inf (use NaN for missing values)")
    u = _float_array(curvature, "curvature")
    if u.ndim != 3 or u.shape[:2] != (n_f, n_m) or u.shape[2] not in (2, 3):
        raise ValueError(
            f"curvature must have shape ({n_f}, {n_m}, 2) or ({n_f}, {n_m}, 3); "
            f"got shape {u.shape}")
    _finite(u, "curvature")
    if common_mode not in ("fit", "mean"):
        raise ValueError(f"common_mode must be 'fit' or 'mean', got {common_mode!r}")
    u = u[..., :2]
    complete = np.all(np.isfinite(wl), axis=-1)                 # (F, M)
    if np.any(complete.sum(axis=0) == 0):
        bad = np.flatnonzero(complete.sum(axis=0) == 0)
        raise ValueError(f"wavelengths: no complete frame at station(s) {bad.tolist()}")
    if reference is None:
        ref = np.stack([wl[complete[:, m], m].mean(axis=0) for m in range(n_m)])
    else:
        ref = _float_array(reference, "reference")
        if ref.shape != (n_m, n_c):
            raise ValueError(f"reference must have shape ({n_m}, {n_c}); got shape {ref.shape}")
        _finite(ref, "reference")
    var_nm = None
    if noise_pm is not None:
        sd = _broadcast(_float_array(noise_pm, "noise_pm"), (n_m, n_c), "noise_pm",
                        f"a scalar or have shape ({n_c},) or ({n_m}, {n_c})")
        _finite(sd, "noise_pm")
        if np.any(sd <= 0):
            raise ValueError("noise_pm must be positive (wavelength noise std in pm)")
        var_nm = (sd * _PM_TO_NM) ** 2

    # the fitted shift directions: all cores, or an orthonormal basis of 1-perp
    if common_mode == "mean":
        basis = np.linalg.svd(np.eye(n_c) - 1.0 / n_c)[0][:, :n_c - 1]   # (C, C-1)
    else:
        basis = np.eye(n_c)
    n_b = basis.shape[1]
    lift = np.zeros((n_c + 1, n_b + 1))          # reduced coefficients -> (gain row, offset)
    lift[:n_c, :n_b] = basis
    lift[n_c, n_b] = 1.0

    gain = np.empty((n_m, 2, n_c))
    offset = np.empty((n_m, 2))
    residual_std = np.full((n_m, 2), np.nan)
    parameter_cov = np.full((n_m, 2 * (n_c + 1), 2 * (n_c + 1)), np.nan)
    for m in range(n_m):
        rows = complete[:, m]
        x = np.column_stack([(wl[rows, m] - ref[m]) @ basis, np.ones(rows.sum())])
        y = u[rows, m]                                                    # (F', 2)
        coef, _, rank, _ = np.linalg.lstsq(x, y, rcond=rcond)
        full = lift @ coef                                                # (C+1, 2)
        gain[m] = full[:n_c].T
        offset[m] = full[n_c]
        dof = x.shape[0] - rank
        resid = y - x @ coef
        if dof > 0:
            residual_std[m] = np.sqrt(np.sum(resid**2, axis=0) / dof)
        if var_nm is not None:
            sigma = np.einsum("kc,c,jc->kj", gain[m], var_nm[m], gain[m])
        elif dof > 0:
            sigma = resid.T @ resid / dof
        else:
            continue
        # (X^T X)^-1 on the directions lstsq kept (the same cut-off)
        _, sv, vt = np.linalg.svd(x, full_matrices=False)
        keep = sv > (rcond if rcond is not None else np.finfo(float).eps * max(x.shape)) \
            * sv[0]
        inv = (vt[keep].T / sv[keep] ** 2) @ vt[keep]
        inv_full = lift @ inv @ lift.T                                    # (C+1, C+1)
        cov = np.kron(sigma, inv_full)
        parameter_cov[m] = 0.5 * (cov + cov.T)
    return Calibration(gain=gain, offset=offset, residual_std=residual_std, reference=ref,
                       parameter_cov=parameter_cov)
