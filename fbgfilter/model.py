"""The measurement model h(θ) = fiber ∘ rod ∘ loads and its exact Jacobian.

Measurement vectors are 1-D and station-major:

* curvature level: z = (u1_0, u2_0, u1_1, u2_1, ...) in 1/m, length 2M;
* wavelength level: z = (λ_0_0, λ_0_1, ..., λ_0_{C-1}, λ_1_0, ...) in nm, length M·C
  (grating-major, core-minor), optionally with a uniform temperature change
  ``dT`` (K) appended to θ as a nuisance parameter.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .fiber import MulticoreFiber
from .loads import LoadModel
from . import _kernel
from .rod import (Rod, SolverOptions, _initial_moments, _raise_failed, check_stations,
                  solve_batch, solve_sigma_points)

__all__ = ["MeasurementModel", "ModelEvaluation", "SIGMA_POINT_ACCURACY"]

#: curvature accuracy of :meth:`MeasurementModel.evaluate_sigma_points` by default, as a
#: fraction of the smallest curvature noise standard deviation (curvature level with a
#: known ``noise_cov``): the sigma points after the mean are solved to a tip-moment
#: residual that leaves at most this curvature error (tests/test_sigma_points.py)
SIGMA_POINT_ACCURACY = 1e-3

#: tip-moment residual allowed per unit of curvature error, in units of min(EI1, EI2):
#: the curvature error a residual r leaves is |G A⁻¹ r| (G = du/dm0 at the stations, A
#: the shooting Jacobian); it stays below |r| / EI in the tested range up to 0.45 of
#: the buckling load, and the factor 1/4 keeps a margin (tests/test_sigma_points.py)
_RESIDUAL_PER_CURVATURE = 0.25


@dataclass(frozen=True)
class ModelEvaluation:
    """h(θ) for a batch: z (B, m), jacobian (B, m, n) or None, base_moment (B, 3)."""

    z: NDArray[np.float64]
    jacobian: NDArray[np.float64] | None
    base_moment: NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class MeasurementModel:
    """Loads → rod → curvature (→ fiber → wavelengths) at the grating stations.

    Parameters
    ----------
    rod : Rod
    stations : (M,) array_like
        Grating arc lengths, m (ignored when ``fiber`` is given: its stations are used).
    load_model : LoadModel
    fiber : MulticoreFiber, optional
        Given with ``level="wavelength"``.
    level : {"curvature", "wavelength"}
    temperature : bool
        At wavelength level, append a uniform temperature change dT (K) to θ.
    options : SolverOptions
    noise_cov : (m, m) array_like, optional
        Measurement noise covariance R in the units of z squared ((1/m)² or nm²), as
        :meth:`fbgfilter.Sensor.model` sets it; None when the noise is unknown.
    """

    rod: Rod
    stations: NDArray[np.float64]
    load_model: LoadModel
    fiber: MulticoreFiber | None = None
    level: str = "curvature"
    temperature: bool = False
    options: SolverOptions = field(default_factory=SolverOptions)
    noise_cov: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        if self.level not in ("curvature", "wavelength"):
            raise ValueError(f"level must be 'curvature' or 'wavelength', got {self.level!r}")
        if self.level == "wavelength":
            if self.fiber is None:
                raise ValueError("level='wavelength' needs a fiber (MulticoreFiber)")
            st = np.asarray(self.fiber.stations, dtype=float)
        else:
            if self.temperature:
                raise ValueError("temperature is a wavelength-level parameter")
            st = np.asarray(self.stations, dtype=float)
        st = check_stations(self.rod, st).copy()
        st.setflags(write=False)
        object.__setattr__(self, "stations", st)
        if abs(self.load_model.length - self.rod.length) > 1e-12 * self.rod.length:
            raise ValueError("load_model.length must equal rod.length")
        if self.noise_cov is not None:
            from ._validate import check_covariance
            R = check_covariance("noise_cov", self.noise_cov, self.n_meas)
            R.setflags(write=False)
            object.__setattr__(self, "noise_cov", R)

    def with_load_model(self, load_model: LoadModel) -> "MeasurementModel":
        """The same sensor model for another load model (e.g. another hypothesis)."""
        return replace(self, load_model=load_model)

    # ----------------------------------------------------------------- sizes
    @property
    def n_stations(self) -> int:
        return self.stations.size

    @property
    def n_params(self) -> int:
        return self.load_model.n_params + (1 if self.temperature else 0)

    @property
    def names(self) -> tuple[str, ...]:
        return self.load_model.names + (("dT",) if self.temperature else ())

    @property
    def n_meas(self) -> int:
        if self.level == "curvature":
            return 2 * self.n_stations
        return self.n_stations * self.fiber.n_cores

    def _split_theta(self, th: NDArray[np.float64]):
        if self.temperature:
            return th[..., :-1], th[..., -1]
        return th, None

    # ----------------------------------------------------------------- evaluation
    def evaluate(self, theta: ArrayLike, *, jacobian: bool = False,
                 initial_moment: ArrayLike | None = None) -> ModelEvaluation:
        """Evaluate h for a batch of parameter vectors in one compiled call.

        Parameters
        ----------
        theta : (B, n) or (n,)
        jacobian : bool
            Also return dh/dθ (B, m, n).
        initial_moment : (B, 3) or (3,), optional
            Warm start of the rod's base moment (e.g. ``base_moment`` of a previous
            evaluation).

        Returns
        -------
        ModelEvaluation with a leading batch axis (B = 1 for 1-D θ).
        """
        th = np.asarray(theta, dtype=float)
        if th.ndim == 1:
            th = th[None, :]
        if th.ndim != 2 or th.shape[1] != self.n_params:
            raise ValueError(f"theta must have shape (B, {self.n_params}) with names "
                             f"{self.names}, got {np.shape(theta)}")
        lm = self.load_model
        th_loads, dT = self._split_theta(th)
        b = th.shape[0]
        M = self.n_stations
        if lm.n_loads == 0:
            curv2 = np.zeros((b, M, 2))
            dcurv = np.zeros((b, M, 2, 0))
            m0 = np.zeros((b, 3))
            if np.any(np.asarray(self.rod.precurvature) != 0) or np.any(
                    self.rod.weight_per_length != 0):
                sol = solve_batch(self.rod, lm.structure, np.zeros((b, 0)), self.stations,
                                  options=self.options)
                curv2 = sol.curvature[:, :, :2]
                m0 = sol.base_moment
        elif lm._point_source is not None:
            curv2, dcurv, m0 = self._solve_point_loads(th, jacobian, initial_moment)
        else:
            raw, draw = lm.raw(th_loads)
            sol = solve_batch(self.rod, lm.structure, raw, self.stations, jacobian=jacobian,
                              options=self.options, initial_moment=initial_moment,
                              _checked=True, _valid_params=True)
            curv2 = sol.curvature[:, :, :2]
            m0 = sol.base_moment
            dcurv = None
            if jacobian:
                # (B, M, 2, P) @ (B, 1, P, n): matmul is cheaper than einsum here
                dcurv = sol.curvature_jacobian[:, :, :2, :] @ draw[:, None, :, :]
        if self.level == "curvature":
            z = curv2.reshape(b, 2 * M)
            jac = dcurv.reshape(b, 2 * M, lm.n_params) if jacobian else None
            return ModelEvaluation(z, jac, m0)
        fib = self.fiber
        temp = 0.0 if dT is None else dT[:, None]
        z = fib.wavelengths(curv2, temperature_change=temp).reshape(b, -1)
        jac = None
        if jacobian:
            g = fib.wavelength_jacobian()  # (M, C, 2)
            # explicit rows: with no load parameters ("none") -1 would be ambiguous
            jl = np.einsum("mck,bmkn->bmcn", g, dcurv).reshape(b, z.shape[1], lm.n_params)
            if self.temperature:
                lam0 = np.broadcast_to(np.asarray(fib.bragg_wavelength, dtype=float),
                                       (M, fib.n_cores))
                dz_dT = (lam0 * fib.temperature_sensitivity).reshape(-1)
                jl = np.concatenate([jl, np.broadcast_to(dz_dT[None, :, None],
                                                         (b, dz_dT.size, 1))], axis=2)
            jac = jl
        return ModelEvaluation(z, jac, m0)

    def evaluate_sigma_points(self, theta: ArrayLike, *,
                              initial_moment: ArrayLike | None = None,
                              curvature_tol: float | None = None) -> ModelEvaluation:
        """h at the sigma points of an unscented transform, θ[0] the mean, in one call.

        Same values as :meth:`evaluate` (``jacobian=False``) to within ``curvature_tol``,
        cheaper for points spread symmetrically about θ[0] (see
        :func:`fbgfilter.rod.solve_sigma_points`): a point equal to the mean is not
        solved again, the mirror image of an earlier point starts from the reflected base
        moment, every point after the mean from the mean's shooting Jacobian, and those
        points are solved only as accurately as the curvature noise needs.

        Parameters
        ----------
        theta : (B, n)
            Sigma points (rows), θ[0] the mean.
        initial_moment : (3,), optional
            Warm start of the mean's base moment (e.g. the previous frame's).
        curvature_tol : float, optional
            Curvature accuracy (1/m) of the points after the mean. Default:
            ``SIGMA_POINT_ACCURACY`` (1e-3) × the smallest curvature noise standard
            deviation of ``noise_cov`` at curvature level; else (wavelength level or no
            ``noise_cov``) the solver's own tolerance for every point. The mean is
            always solved to the solver's tolerance.

        Returns
        -------
        ModelEvaluation
            z (B, m), jacobian None, base_moment (B, 3).
        """
        th = np.asarray(theta, dtype=float)
        if th.ndim != 2 or th.shape[1] != self.n_params:
            raise ValueError(f"theta must have shape (B, {self.n_params}) with names "
                             f"{self.names}, got {np.shape(theta)}")
        lm = self.load_model
        if lm.n_loads == 0:
            return self.evaluate(th, initial_moment=initial_moment)
        if curvature_tol is None:
            tol_u = 0.0
            if self.level == "curvature" and self.noise_cov is not None:
                tol_u = SIGMA_POINT_ACCURACY * float(np.sqrt(np.diag(self.noise_cov).min()))
        else:
            tol_u = float(curvature_tol)
            if not (np.isfinite(tol_u) and tol_u > 0.0):
                raise ValueError(f"curvature_tol must be positive and finite, got "
                                 f"{curvature_tol!r}")
        th_loads, dT = self._split_theta(th)
        b = th.shape[0]
        if lm._point_source is not None:
            curv2, m0 = self._sigma_point_loads(th_loads, initial_moment,
                                                _RESIDUAL_PER_CURVATURE * tol_u * self.rod.EI)
            if self.level == "curvature":
                return ModelEvaluation(curv2.reshape(b, -1), None, m0)
            temp = 0.0 if dT is None else dT[:, None]
            z = self.fiber.wavelengths(curv2, temperature_change=temp).reshape(b, -1)
            return ModelEvaluation(z, None, m0)
        raw, _ = lm.raw(th_loads)
        sol = solve_sigma_points(self.rod, lm.structure, raw, self.stations,
                                 theta=th_loads, options=self.options,
                                 initial_moment=initial_moment,
                                 moment_tol=_RESIDUAL_PER_CURVATURE * tol_u * self.rod.EI,
                                 _checked=True, _valid_params=True)
        curv2 = sol.curvature[:, :, :2]
        if self.level == "curvature":
            return ModelEvaluation(curv2.reshape(b, -1), None, sol.base_moment)
        temp = 0.0 if dT is None else dT[:, None]
        z = self.fiber.wavelengths(curv2, temperature_change=temp).reshape(b, -1)
        return ModelEvaluation(z, None, sol.base_moment)

    # ----------------------------------------------------------------- fused path
    @functools.cached_property
    def _fused(self) -> "_FusedPointLoads | None":
        """The compiled one-call evaluation of a point-load model (None otherwise)."""
        if self.load_model._point_source is None:
            return None
        return _FusedPointLoads(self)

    @property
    def _lean_linearise(self):
        """``_linearise_curvature`` where this model has it (a curvature-level point-load
        model), else None: the trackers' lean path (``_WarmEvaluator``)."""
        return self._linearise_curvature if (self._fused is not None
                                             and self.level == "curvature") else None

    @property
    def _lean_sigma_points(self):
        """``_sigma_point_curvature`` where this model has it, else None."""
        return self._sigma_point_curvature if (self._fused is not None
                                               and self.level == "curvature") else None

    def _solve_point_loads(self, th: NDArray[np.float64], jacobian: bool,
                           initial_moment: ArrayLike | None):
        """Curvature (B, M, 2), its θ-Jacobian (B, M, 2, n_loads) or None and the base
        moments (B, 3) of a point-load model in one compiled call (the load map, the
        solve and the rows: ``_kernel.evaluate_point_loads``; the same numbers as
        ``LoadModel.raw`` followed by ``solve_batch``)."""
        m0, guess, warm = _initial_moments(initial_moment, th.shape[0], True)
        curv2, dcurv = self._fused.solve(th, jacobian, m0, guess, warm)
        return curv2, dcurv, m0

    def _sigma_point_loads(self, th_loads: NDArray[np.float64],
                           initial_moment: ArrayLike | None, moment_tol: float):
        """``solve_sigma_points`` of a point-load model in one compiled call: the
        curvature (B, M, 2) and base moments (B, 3)."""
        b = th_loads.shape[0]
        m0 = np.empty((b, 3))
        if initial_moment is not None:
            g = np.asarray(initial_moment, dtype=float)
            if g.shape != (3,) or not np.isfinite(g).all():
                raise ValueError(f"initial_moment must be a finite (3,) array, got {g!r}")
            m0[0] = g
        return self._fused.sigma_points(th_loads, m0, initial_moment is not None,
                                        float(moment_tol)), m0

    def _linearise_curvature(self, theta: NDArray[np.float64],
                             initial_moment: NDArray[np.float64] | None,
                             shooting: "_WarmState | None" = None):
        """h (m,), dh/dθ (m, n) and the base moment (3,) at one θ (n,) of a curvature-
        level point-load model with the least Python around the compiled call (the
        trackers' EKF step; the values of :meth:`evaluate` to the shooting tolerance).
        ``shooting`` (a :class:`_WarmState`), with ``initial_moment``: the previous
        solve's shooting Jacobian as the first Newton matrix and, after a solve with
        the Jacobian, its sensitivities d m0 / d θ, which move ``initial_moment`` to
        first order in the change of θ; updated with this solve's and returned fourth
        (a new one without)."""
        m0 = np.empty((1, 3))
        guess = initial_moment is not None
        if guess:
            m0[0] = initial_moment
        fused = self._fused
        state = shooting if shooting is not None else fused.warm_state()
        if not guess:
            state.level[0] = 0
        curv2, dcurv = fused.solve(theta.reshape(1, -1), True, m0, guess, True, state)
        M2 = 2 * self.stations.size
        return curv2.reshape(M2), dcurv.reshape(M2, -1), m0[0], state

    def _sigma_point_curvature(self, theta: NDArray[np.float64],
                               initial_moment: NDArray[np.float64] | None,
                               shooting: "_WarmState | None" = None,
                               curvature_tol: float | None = None):
        """(z (B, m), None, the mean's base moment (3,), warm state) at sigma points
        θ (B, n), θ[0] the mean, of a curvature-level point-load model (the trackers' UKF
        step; the values of :meth:`evaluate_sigma_points` with ``curvature_tol``, by
        default its default accuracy); ``shooting`` as :meth:`_linearise_curvature`'s,
        for the mean."""
        b = theta.shape[0]
        m0 = np.empty((b, 3))
        guess = initial_moment is not None
        if guess:
            m0[0] = initial_moment
        fused = self._fused
        if curvature_tol is None:
            moment_tol = SIGMA_POINT_ACCURACY * fused.moment_tol_per_accuracy
        else:
            moment_tol = curvature_tol * fused.moment_tol_per_curvature
        if shooting is None:
            shooting = fused.warm_state()
        if not guess:
            shooting.level[0] = 0
        curv2 = fused.sigma_points(theta, m0, guess, moment_tol, shooting)
        return curv2.reshape(b, -1), None, m0[0], shooting

    def h(self, theta: ArrayLike) -> NDArray[np.float64]:
        """h(θ) for one θ (n,) -> z (m,)."""
        return self.evaluate(np.asarray(theta, dtype=float)[None, :]).z[0]

    def h_and_jacobian(self, theta: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """h(θ) (m,) and dh/dθ (m, n) for one θ (n,)."""
        ev = self.evaluate(np.asarray(theta, dtype=float)[None, :], jacobian=True)
        return ev.z[0], ev.jacobian[0]

    def noise_covariance(self, noise_std: float | ArrayLike) -> NDArray[np.float64]:
        """Measurement noise covariance R (m, m).

        ``noise_std`` is in 1/m at curvature level and in pm at wavelength level;
        a scalar or one value per measurement row.
        """
        sd = np.broadcast_to(np.asarray(noise_std, dtype=float), (self.n_meas,)).copy()
        if not np.all(np.isfinite(sd)) or np.any(sd <= 0):
            raise ValueError("noise_std must be positive and finite")
        if self.level == "wavelength":
            sd = sd * 1e-3  # pm -> nm
        return np.diag(sd ** 2)


class _WarmState:
    """What a rod solve leaves for the next nearby one (see ``_kernel._solve_batch``):
    the shooting Jacobian dm(L+)/dm0 ``a`` (3, 3), the sensitivities d m0 / d p (rows
    0..2 of ``sens``, (4, P)) at the raw parameters p in its row 3, and ``level`` (1,):
    0 nothing, 1 ``a``, 2 ``a`` and the sensitivities."""

    __slots__ = ("a", "sens", "level")

    def __init__(self, n_raw: int) -> None:
        self.a = np.empty((3, 3))
        self.sens = np.empty((4, n_raw))
        self.level = np.zeros(1, dtype=np.int64)

    def downgrade(self) -> None:
        """The base moment passed next is not this solve's: keep only ``a`` (a Newton
        matrix is still a good one; the first-order move would be from the wrong
        parameters)."""
        self.level[0] = min(int(self.level[0]), 1)


class _FusedPointLoads:
    """A point-load model's compiled evaluation with its constant arrays built once
    (``MeasurementModel._fused``): the rod's packed properties, one flag array per
    (Jacobian, warm chain, guess) combination (never mutated: a model may be shared by
    threads), the θ → raw map and the stations as a writable array (numba compiles
    read-only arrays separately)."""

    __slots__ = ("props", "flags", "src", "n", "stations", "moment_tol_per_accuracy",
                 "moment_tol_per_curvature")

    def __init__(self, model: MeasurementModel) -> None:
        props, ints = model.rod._kernel_props(model.options)
        self.props = props
        self.flags = []
        for code in range(8):
            f = ints.copy()
            f[2], f[3], f[4] = (code >> 2) & 1, (code >> 1) & 1, code & 1
            self.flags.append(f)
        self.src = model.load_model._point_source
        self.n = model.load_model.n_params
        self.stations = model.stations.copy()
        # tip-moment residual per unit of SIGMA_POINT_ACCURACY (read at each call)
        sd = 0.0
        if model.level == "curvature" and model.noise_cov is not None:
            sd = float(np.sqrt(np.diag(model.noise_cov).min()))
        self.moment_tol_per_accuracy = _RESIDUAL_PER_CURVATURE * sd * model.rod.EI
        # tip-moment residual per 1/m of curvature accuracy asked for
        self.moment_tol_per_curvature = _RESIDUAL_PER_CURVATURE * model.rod.EI

    def _call_arrays(self, th: NDArray[np.float64], state: "_WarmState | None"):
        """θ as a writable C array (one numba signature), the status and integration
        counters of its sets and a warm state (a new one for None)."""
        if not th.flags.c_contiguous:
            th = np.ascontiguousarray(th)
        elif not th.flags.writeable:
            th = th.copy()
        counters = np.zeros((2, th.shape[0]), dtype=np.int64)  # one allocation for both
        return (th, counters[0], counters[1],
                self.warm_state() if state is None else state)

    @staticmethod
    def _raise(worst: int, status: NDArray[np.int64]) -> None:
        if worst == _kernel.STATUS_THETA_NONFINITE:
            raise ValueError("theta must be finite (NaN or inf found)")
        if worst == _kernel.STATUS_MOMENT_NONFINITE:
            raise ValueError("initial_moment must be finite")
        _raise_failed(status, status.size)

    def warm_state(self) -> "_WarmState":
        """An empty warm start for :meth:`solve` and :meth:`sigma_points`."""
        return _WarmState(self.src.size)

    def solve(self, th, jacobian: bool, m0, guess: bool, warm: bool,
              state: "_WarmState | None" = None):
        """(curvature (B, M, 2), its θ-Jacobian (B, M, 2, n) or None); m0 (B, 3) in
        (with ``guess``) and out; ``state``, optional: the first set's warm start from a
        previous solve in (with ``guess``), this solve's out (``_kernel._solve_batch``).
        ValueError / ConvergenceError as ``solve_batch``."""
        th, status, nint, state = self._call_arrays(th, state)
        curv2, dcurv, worst = _kernel.evaluate_point_loads(
            self.props, self.flags[4 * bool(jacobian) + 2 * bool(warm) + bool(guess)], th,
            self.src, self.n, self.stations, m0, status, nint, state.a, state.sens,
            state.level)
        if worst:
            self._raise(worst, status)
        return curv2, (dcurv if jacobian else None)

    def sigma_points(self, th, m0, guess: bool, moment_tol: float,
                     state: "_WarmState | None" = None):
        """Curvature (B, M, 2) at sigma points (``solve_sigma_points``); m0 and
        ``state`` (the mean's warm start) as solve's; ``guess`` a bool and
        ``moment_tol`` a float (the callers' own: not converted here)."""
        th, status, nint, state = self._call_arrays(th, state)
        curv2, worst = _kernel.sigma_point_loads(self.props, self.flags[guess], th, self.src,
                                                 self.stations, m0, moment_tol, status,
                                                 nint, state.a, state.sens, state.level)
        if worst:
            self._raise(worst, status)
        return curv2
