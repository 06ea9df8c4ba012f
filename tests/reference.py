"""Independent references for the tracker tests: linear stand-in measurement models and
the textbook Kalman filter / Rauch–Tung–Striebel smoother, written from the equations
in numpy (no code shared with fbgfilter).

Used by tests/test_gaussian.py, test_kalman.py, test_graph.py and test_tracking.py.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import multivariate_normal

import fbgfilter as fg


@dataclass
class Evaluation:
    """What ``MeasurementModel.evaluate`` returns: z (B, m), jacobian (B, m, n) or None,
    base_moment (B, 3)."""

    z: np.ndarray
    jacobian: np.ndarray | None
    base_moment: np.ndarray


class LinearModel:
    """z = A θ + b + v, v ~ N(0, noise_cov), with the MeasurementModel's interface
    (``evaluate``, ``n_meas``, ``n_params``, ``names``, ``load_model``, ``noise_cov``).

    Without a load model, θ has no load parameters (an empty ``LoadModel``): nothing is
    clipped and the names are "t0", "t1", ...
    """

    def __init__(self, A, b=None, noise_cov=None, load_model=None):
        self.A = np.asarray(A, float)
        self.n_meas, self.n_params = self.A.shape
        self.b = np.zeros(self.n_meas) if b is None else np.asarray(b, float)
        self.noise_cov = None if noise_cov is None else np.asarray(noise_cov, float)
        self.load_model = fg.LoadModel(length=1.0, n_point=0) if load_model is None \
            else load_model
        self.names = tuple(f"t{i}" for i in range(self.n_params)) if load_model is None \
            else load_model.names

    @property
    def H(self) -> np.ndarray:
        return self.A

    def evaluate(self, theta, *, jacobian=False, initial_moment=None):
        th = np.atleast_2d(np.asarray(theta, float))
        z = th @ self.A.T + self.b
        jac = np.broadcast_to(self.A, (th.shape[0],) + self.A.shape).copy() if jacobian else None
        return Evaluation(z, jac, np.zeros((th.shape[0], 3)))


class SineModel(LinearModel):
    """z = sin(A θ) + b: a smooth nonlinear stand-in."""

    def evaluate(self, theta, *, jacobian=False, initial_moment=None):
        th = np.atleast_2d(np.asarray(theta, float))
        u = th @ self.A.T
        jac = None
        if jacobian:
            jac = np.cos(u)[:, :, None] * self.A[None]
        return Evaluation(np.sin(u) + self.b, jac, np.zeros((th.shape[0], 3)))


def kalman_update(x, P, z, H, R, h=None):
    """One textbook Kalman update of N(x, P) by z = H x (+ offset: ``h`` is the predicted
    measurement, default H x). Returns x, P (= (I − K H) P), K, S, y."""
    y = z - (H @ x if h is None else h)
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    return x + K @ y, (np.eye(x.size) - K @ H) @ P, K, S, y


def textbook_kf(model, process, x0, P0, times, Z, skip=(), R=None):
    """Kalman filter from the textbook equations (no gating) on a LinearModel; NaN rows are
    left out, all-NaN frames and frames in ``skip`` are dropped (predict only).

    Returns a dict of arrays: "x", "P" (filtered), "xp", "Pp" (predicted), "F"
    (transition into each frame), "nis" (NaN where not updated) and the float
    "log_likelihood" (scipy's multivariate normal log-density of the innovations).
    """
    R = model.noise_cov if R is None else R
    n, p = process.n_state, model.n_params
    H_full = np.zeros((model.n_meas, n))
    H_full[:, :p] = model.A
    x, P = np.array(x0, float), np.array(P0, float)
    out = {k: [] for k in ("x", "P", "xp", "Pp", "F", "nis")}
    ll = 0.0
    for k, t in enumerate(times):
        dt = 0.0 if k == 0 else t - times[k - 1]
        F = process.transition(dt)
        x = F @ x
        P = F @ P @ F.T + process.noise(dt)
        out["xp"].append(x.copy())
        out["Pp"].append(P.copy())
        out["F"].append(F)
        ok = np.isfinite(Z[k])
        if ok.any() and k not in skip:
            H = H_full[ok]
            x, P, _, S, y = kalman_update(x, P, Z[k][ok], H, R[np.ix_(ok, ok)],
                                          h=H @ x + model.b[ok])
            out["nis"].append(y @ np.linalg.solve(S, y))
            ll += multivariate_normal(np.zeros(y.size), S).logpdf(y)
        else:
            out["nis"].append(np.nan)
        out["x"].append(x.copy())
        out["P"].append(P.copy())
    res = {k: np.array(v) for k, v in out.items()}
    res["log_likelihood"] = ll
    return res


def textbook_rts(xf, Pf, xp, Pp, F):
    """Rauch–Tung–Striebel smoother from the textbook equations; returns xs, Ps."""
    xs, Ps = xf.copy(), Pf.copy()
    for k in range(len(xf) - 2, -1, -1):
        G = Pf[k] @ F[k + 1].T @ np.linalg.inv(Pp[k + 1])
        xs[k] = xf[k] + G @ (xs[k + 1] - xp[k + 1])
        Ps[k] = Pf[k] + G @ (Ps[k + 1] - Pp[k + 1]) @ G.T
    return xs, Ps


def kalman_rts(model, process, x0, P0, times, Z):
    """Textbook KF + RTS: (xf, Pf, nis, log_likelihood, xs, Ps)."""
    ref = textbook_kf(model, process, x0, P0, times, Z)
    xs, Ps = textbook_rts(ref["x"], ref["P"], ref["xp"], ref["Pp"], ref["F"])
    return ref["x"], ref["P"], ref["nis"], ref["log_likelihood"], xs, Ps


def previous_default_process(model, times, Z, gate=0.999, tune_frames=300):
    """The process ``fg.track`` chose and tuned before the shared-linearisation tuning
    (the reference of the side-by-side comparison): per candidate kind (random walk,
    constant velocity) the factors fitted on its own linearised recording
    (``fit_scales``, up to 3 rounds around its own smoothed trajectory) from a following
    EKF pass, each candidate then scored by one EKF pass over the tuning frames, the one
    with the larger robust log-likelihood kept. Returns (ProcessModel, prior mean, prior
    cov, {kind: log-likelihood})."""
    from fbgfilter.estimators import tuning as tu
    from fbgfilter.estimators.initialisation import initial_state
    from fbgfilter.estimators.kalman import EKFTracker
    from fbgfilter.estimators.linearised import fit_scales
    from fbgfilter.estimators.sequential import StateConstraints

    t = np.asarray(times, dtype=float)
    n = model.n_params
    duration = float(t[-1] - t[0])
    idx = tu.tuning_frames(t.size, tune_frames)
    rw = tu.default_process_noise(model, "random_walk", duration)
    x0, P0, _ = initial_state(model, Z, rw)
    follow = rw.with_density(rw.spectral_density * tu.TRAJECTORY_INFLATION)

    def ekf(proc, m0, C0):
        return EKFTracker(model=model, process=proc, prior_mean=m0, prior_cov=C0,
                          gate=gate).forward(t[idx], Z[idx])

    traj = ekf(follow, x0, P0)["x"][:, :n]
    best, lls = None, {}
    for kind in tu.AUTO_PROCESSES:
        proc = tu.default_process_noise(model, kind, duration)
        m0, C0, _ = initial_state(model, Z, proc, prior=(x0, P0))
        fit = fit_scales(model, proc, t[idx], Z[idx], m0, C0, tu._default_groups(model),
                         traj, gate=gate, xtol=tu.LINEARISED_XTOL, ftol=tu.LINEARISED_FTOL,
                         clip=StateConstraints.from_model(model).clip)
        ll = float(np.nansum(ekf(fit.process, m0, C0)["robust_log_likelihood"]))
        lls[kind] = ll
        if best is None or ll > best[0]:
            best = (ll, fit.process, m0, C0)
    return best[1], best[2], best[3], lls
