"""Process models for tracking load parameters over time (float seconds).

The state is θ (random walk) or (θ, θ̇) (constant velocity, rates after all θ).
Process noise is given as the spectral density q_i of each θ component's driving
white noise (units of θ² / s for the random walk, θ² / s³ for constant velocity),
so irregular time steps are handled exactly: Q(dt) = q dt (random walk) or the
continuous white-noise-acceleration blocks [[dt³/3, dt²/2], [dt²/2, dt]] q.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["ProcessModel"]


@dataclass(frozen=True, eq=False)
class ProcessModel:
    """Linear Gaussian process model x_{k+1} = F(dt) x_k + w, w ~ N(0, Q(dt)).

    Parameters
    ----------
    kind : {"random_walk", "constant_velocity"}
    spectral_density : (n,) array_like
        q per θ component (see module docstring); must be > 0.
    """

    kind: str
    spectral_density: NDArray[np.float64]

    def __post_init__(self) -> None:
        if self.kind not in ("random_walk", "constant_velocity"):
            raise ValueError(f"kind must be 'random_walk' or 'constant_velocity', "
                             f"got {self.kind!r}")
        q = np.atleast_1d(np.asarray(self.spectral_density, dtype=float)).copy()
        if q.ndim != 1 or not np.all(np.isfinite(q)) or np.any(q <= 0):
            raise ValueError("spectral_density must be a 1-D array of positive finite values")
        q.setflags(write=False)
        object.__setattr__(self, "spectral_density", q)

    @property
    def n_params(self) -> int:
        """Number of θ components."""
        return self.spectral_density.size

    @property
    def n_state(self) -> int:
        return self.n_params * (2 if self.kind == "constant_velocity" else 1)

    def theta_index(self) -> NDArray[np.int64]:
        """Indices of θ within the state vector."""
        return np.arange(self.n_params)

    def transition(self, dt: float) -> NDArray[np.float64]:
        """F(dt), (n_state, n_state)."""
        if not np.isfinite(dt) or dt < 0:
            raise ValueError(f"time step must be finite and >= 0, got {dt}")
        n = self.n_params
        if self.kind == "random_walk":
            return np.eye(n)
        F = np.eye(2 * n)
        F[:n, n:] = dt * np.eye(n)
        return F

    def noise(self, dt: float) -> NDArray[np.float64]:
        """Q(dt), (n_state, n_state)."""
        if not np.isfinite(dt) or dt < 0:
            raise ValueError(f"time step must be finite and >= 0, got {dt}")
        q = self.spectral_density
        n = self.n_params
        if self.kind == "random_walk":
            return np.diag(q * dt)
        Q = np.zeros((2 * n, 2 * n))
        Q[:n, :n] = np.diag(q * dt ** 3 / 3.0)
        Q[:n, n:] = Q[n:, :n] = np.diag(q * dt ** 2 / 2.0)
        Q[n:, n:] = np.diag(q * dt)
        return Q

    def with_density(self, spectral_density: ArrayLike) -> "ProcessModel":
        return ProcessModel(self.kind, np.asarray(spectral_density, dtype=float))
