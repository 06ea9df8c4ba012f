"""The Gaussian core's per-frame algebra compiled with numba (the trackers' hot path).

The same operations as :mod:`fbgfilter.estimators.gaussian` and filterpy's UKF, written
as explicit loops over small dense matrices (state n ≤ ~12, measurement rows ≤ ~100) so
that one frame costs a few compiled calls instead of dozens of numpy calls, each of
which costs microseconds of interpreter overhead:

* :func:`predict_linear` — x' = F x, P' = F P Fᵀ + Q (exactly symmetric);
* :func:`merwe_sigma_points` — Merwe's scaled sigma points x, x ± columns of the lower
  Cholesky factor of (λ + n) P (filterpy's ``MerweScaledSigmaPoints.sigma_points``);
* :func:`linear_update` — the EKF update of :func:`~fbgfilter.estimators.gaussian.condition`
  (Joseph form) for a Jacobian with respect to the first p state components;
* :func:`unscented_update` — filterpy's ``UnscentedKalmanFilter.update`` (unscented
  transform of the measurement sigma points, cross-covariance, gain, P − K S Kᵀ);
* :func:`symmetric_positive_definite` — the test of ``guard_covariance``;
* :func:`force_significant` — the tracker's test of a load's force magnitude against
  ``freeze_snr`` (delta method);
* :func:`unscented_frame_points`, :func:`unscented_frame_update` — a UKF frame without
  events in two calls around the measurement model (the tracker's lean frame:
  prediction and sigma points; the update with the checks that say the frame needs
  nothing more);
* :func:`whitened_linear_update` — the EKF update of a whitened wavelength frame with
  its read-out.

With a diagonal R (independent rows, the usual case) the updates never factorise the
k × k innovation covariance S: the EKF update works in information form (p × p factors
of the load parameters' block) and the unscented update by Woodbury's identity (a U × U
matrix of the U distinct measurement points), so their cost grows linearly in the rows;
log|S| follows from the determinant lemma. With a dense R, S is factorised once by
Cholesky and the gain, the NIS and log|S| all come from that factor. filterpy inverts
S and the core solves it by LU; the results agree to rounding, which
tests/test_kalman_compiled.py checks for both forms and frame by frame. A function returns ``ok = False``
where the numpy code raises ``LinAlgError`` (S not positive definite, a NIS that is not
finite); the caller raises. Nothing here imports filterpy.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: the floating-point freedom of the updates' inner products: reassociation and fused
#: multiply–add only (vectorised sums; rounding-level differences), never the flags that
#: assume no NaN or inf (the updates' finiteness tests must stay)
_REASSOCIATE = {"reassoc", "contract"}

__all__ = ["force_significant", "linear_update", "merwe_sigma_points", "predict_linear",
           "inverse_diagonal", "symmetric_positive_definite", "unscented_frame_points",
           "unscented_frame_update", "unscented_update", "whitened_frame",
           "whitened_linear_update", "whitened_readout"]


@njit(cache=True)
def _cholesky(A, L):
    """Lower Cholesky factor of A into L (zeros above the diagonal); False when A is
    not positive definite (or not finite)."""
    n = A.shape[0]
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:  # also NaN
            return False
        d = np.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
        for i in range(j):
            L[i, j] = 0.0
    return True


@njit(cache=True)
def _forward_rows(L, B):
    """Each row b of B (r, k) replaced by L⁻¹ b, for lower-triangular L (k, k)."""
    r, k = B.shape
    for c in range(r):
        for i in range(k):
            t = B[c, i]
            for j in range(i):
                t -= L[i, j] * B[c, j]
            B[c, i] = t / L[i, i]


@njit(cache=True)
def _backward_rows(L, B):
    """Each row b of B (r, k) replaced by L⁻ᵀ b, for lower-triangular L (k, k)."""
    r, k = B.shape
    for c in range(r):
        for i in range(k - 1, -1, -1):
            B[c, i] /= L[i, i]
            t = B[c, i]
            for j in range(i):
                B[c, j] -= L[i, j] * t


@njit(cache=True)
def _factor_statistics(S, y):
    """Cholesky factor L of S, log|S| and the NIS yᵀ S⁻¹ y; ok False when S is not
    positive definite or the NIS is not finite."""
    k = S.shape[0]
    L = np.empty((k, k))
    if not _cholesky(S, L):
        return L, np.nan, np.nan, False
    logdet = 0.0
    for j in range(k):
        logdet += 2.0 * np.log(L[j, j])
    w = y.reshape(1, k).copy()
    _forward_rows(L, w)
    nis = 0.0
    for j in range(k):
        nis += w[0, j] * w[0, j]
    return L, nis, logdet, np.isfinite(nis)


@njit(cache=True)
def symmetric_positive_definite(P):
    """(½(P + Pᵀ), is it positive definite): the test of ``guard_covariance``."""
    n = P.shape[0]
    Ps = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            Ps[i, j] = 0.5 * (P[i, j] + P[j, i])
    L = np.empty((n, n))
    return Ps, _cholesky(Ps, L)


@njit(cache=True)
def predict_linear(x, P, F, Q):
    """Prediction through x' = F x + w, w ~ N(0, Q): (F x, F P Fᵀ + Q symmetrised)."""
    n = x.size
    xp = np.zeros(n)
    FP = np.zeros((n, n))
    for i in range(n):
        for k in range(n):
            f = F[i, k]
            if f != 0.0:
                xp[i] += f * x[k]
                for j in range(n):
                    FP[i, j] += f * P[k, j]
    Pp = np.empty((n, n))
    for i in range(n):
        for j in range(i + 1):
            s = 0.0
            for k in range(n):
                s += FP[i, k] * F[j, k]
            Pp[i, j] = s
    for i in range(n):
        for j in range(i + 1):
            v = Pp[i, j] + 0.5 * (Q[i, j] + Q[j, i])
            Pp[i, j] = v
            Pp[j, i] = v
    return xp, Pp


@njit(cache=True)
def merwe_sigma_points(x, P, scale):
    """Sigma points (2n + 1, n): x, x + L[:, k], x − L[:, k] with L the lower Cholesky
    factor of ``scale`` · P (scale = λ + n); ok False when that is not positive
    definite. The θ part of column k of a lower factor is zero for k ≥ p, so with θ
    first the points 1..p and n+1..n+p are the only ones whose θ differs from x's."""
    sig = np.empty((2 * x.size + 1, x.size))
    return sig, _merwe_points_into(x, P, scale, sig)


@njit(cache=True)
def _merwe_points_into(x, P, scale, sig):
    """:func:`merwe_sigma_points` written to ``sig`` (2n + 1, n); returns ok."""
    n = x.size
    L = np.empty((n, n))
    ok = _cholesky(scale * P, L)
    for j in range(n):
        sig[0, j] = x[j]
    for k in range(n):
        for j in range(n):
            sig[k + 1, j] = x[j] + L[j, k]
            sig[n + k + 1, j] = x[j] - L[j, k]
    return ok


@njit(cache=True, fastmath=_REASSOCIATE)
def _unscented_information_update(P, G, D, wc, y, w_diag, logdet_R, mean, cov, K, gain):
    """The update of :func:`unscented_update` by Woodbury's identity, for a diagonal R
    and positive merged weights: S = R + Dᵀ Λ D (Λ = diag(wc), D the U distinct
    measurement deviations) has S⁻¹ = W − W Dᵀ C⁻¹ D W with W = R⁻¹ and the U × U
    matrix C = Λ⁻¹ + M, M = D W Dᵀ, so nothing k × k is factorised and, beyond the
    terms linear in the rows k (M, t), everything is U × U or n × U:

    * NIS = yᵀ W y − tᵀ C⁻¹ t with t = D W y; log|S| = log|R| + log|Λ| + log|C|;
    * mean = x + Q t with Q = Gᵀ Λ⁻¹ C⁻¹ (n × U);
    * cov = P − Q M G (symmetrised) = P − K S Kᵀ, as Pxz = Gᵀ D;
    * with ``gain``: K = Pxz S⁻¹ = Q D W (n × k), written to K.

    ``w_diag`` (k,) is W's diagonal 1 / R_jj and ``logdet_R`` log|R|. Writes mean
    (holding x), cov (holding P) and K; returns (done, nis, logdet), done False when C
    is not positive definite (the caller uses the innovation form)."""
    n = P.shape[0]
    U, k = D.shape
    DW = np.empty((U, k))
    yWy = 0.0
    logdet = logdet_R
    for j in range(k):
        w = w_diag[j]
        yWy += y[j] * y[j] * w
        for u in range(U):
            DW[u, j] = D[u, j] * w
    M = np.empty((U, U))
    C = np.empty((U, U))
    t = np.zeros(U)
    for u in range(U):
        for v in range(u + 1):
            s = 0.0
            for j in range(k):
                s += DW[u, j] * D[v, j]
            M[u, v] = s
            M[v, u] = s
            C[u, v] = s
            C[v, u] = s
        C[u, u] += 1.0 / wc[u]
        logdet += np.log(wc[u])
        for j in range(k):
            t[u] += DW[u, j] * y[j]
    Lc = np.empty((U, U))
    if not _cholesky(C, Lc):
        return False, np.nan, np.nan
    for u in range(U):
        logdet += 2.0 * np.log(Lc[u, u])
    q = t.reshape(1, U).copy()
    _forward_rows(Lc, q)
    nis = yWy
    for u in range(U):
        nis -= q[0, u] * q[0, u]
    Q = np.empty((n, U))  # Gᵀ Λ⁻¹ C⁻¹
    for c in range(n):
        for u in range(U):
            Q[c, u] = G[u, c] / wc[u]
    _forward_rows(Lc, Q)
    _backward_rows(Lc, Q)
    QM = np.zeros((n, U))
    for c in range(n):
        s = 0.0
        for u in range(U):
            s += Q[c, u] * t[u]
            for v in range(U):
                QM[c, v] += Q[c, u] * M[u, v]
        mean[c] += s
    for a in range(n):
        for b in range(a + 1):
            s = 0.0
            for u in range(U):
                s += QM[a, u] * G[u, b] + QM[b, u] * G[u, a]
            v = 0.5 * (P[a, b] + P[b, a]) - 0.5 * s
            cov[a, b] = v
            cov[b, a] = v
    if gain:
        for c in range(n):
            for j in range(k):
                s = 0.0
                for u in range(U):
                    s += Q[c, u] * DW[u, j]
                K[c, j] = s
    return True, nis, logdet


@njit(cache=True, fastmath=_REASSOCIATE)
def _cross_covariance(G, D, Pxz):
    """Pxz = Gᵀ D (n, k), written: the merged sigma points' cross-covariance."""
    U, n = G.shape
    Pxz[:, :] = 0.0
    for u in range(U):
        for c in range(n):
            g = G[u, c]
            if g != 0.0:
                for j in range(D.shape[1]):
                    Pxz[c, j] += g * D[u, j]


@njit(cache=True)
def unscented_update(x, P, sig, Zu, src, rows, z, R, Wm, Wc):
    """filterpy's unscented measurement update with additive noise R (see
    :func:`_unscented_update`, which this calls with R's diagonal tested here).

    Returns
    -------
    mean (n,), cov (n, n) symmetrised, K (n, k), Pxz (n, k) (the cross-covariance,
    K S), y (k,), nis, logdet, ok
    """
    n = x.size
    k = rows.size
    w_diag, logdet_R = inverse_diagonal(R)
    K = np.empty((n, k))
    Pxz = np.empty((n, k))
    y = np.empty(k)
    mean, cov, nis, logdet, ok = _unscented_update(x, P, sig, Zu, src, rows, z, R, Wm, Wc,
                                                   w_diag, logdet_R, K, Pxz, y, True)
    return mean, cov, K, Pxz, y, nis, logdet, ok


@njit(cache=True)
def inverse_diagonal(R):
    """(1 / diag(R) (k,), log|R|) for an R that is diagonal with a positive diagonal;
    (an empty array, NaN) for any other."""
    if not _diagonal_positive(R):
        return np.empty(0), np.nan
    k = R.shape[0]
    w = np.empty(k)
    logdet = 0.0
    for j in range(k):
        w[j] = 1.0 / R[j, j]
        logdet += np.log(R[j, j])
    return w, logdet


@njit(cache=True, fastmath=_REASSOCIATE)
def _unscented_update(x, P, sig, Zu, src, rows, z, R, Wm, Wc, w_diag, logdet_R, K, Pxz, y,
                      gain):
    """filterpy's unscented measurement update with additive noise R.

    Sigma points that share a measurement (``src``) are merged: the unscented
    transform is Σ_i W_i Z_i = Σ_u (Σ_{src_i = u} W_i) Z_u, so its cost grows with the
    distinct measurements u, not the 2n + 1 points.

    Parameters
    ----------
    x : (n,), P : (n, n)
        Prediction (the sigma points' mean and covariance).
    sig : (N, n)
        Sigma points (N = 2n + 1).
    Zu : (u, M)
        Distinct measurement sigma points (full measurement rows).
    src : (N,) int
        Row of ``Zu`` that is sigma point i's measurement.
    rows : (k,) int
        Measurement rows used, increasing (all M of them: 0..M-1); z (k,), R (k, k) on
        those rows.
    Wm, Wc : (N,)
        Mean and covariance weights.

    w_diag, logdet_R : (k,), float
        :func:`inverse_diagonal` of R (an empty ``w_diag``: R is not diagonal).
    K, Pxz : (n, k); y : (k,)
        Written: the gain, the cross-covariance K S (both only with ``gain``, or when
        the update falls back to factorising S) and the innovation.
    gain : bool
        Whether K and Pxz are wanted (the consider update needs them; a plain frame of
        the tracker's lean path does not).

    Returns
    -------
    mean (n,), cov (n, n) symmetrised, nis, logdet, ok
    """
    N, n = sig.shape
    U = Zu.shape[0]
    k = rows.size
    wm = np.zeros(U)
    wc = np.zeros(U)
    G = np.zeros((U, n))  # Σ_{src_i = u} Wc_i (σ_i − x)
    for i in range(N):
        u = src[i]
        wm[u] += Wm[i]
        wc[u] += Wc[i]
        for c in range(n):
            G[u, c] += Wc[i] * (sig[i, c] - x[c])
    # the rows used: every row (rows = 0..k-1, as the callers' sorted row indices are
    # when they number Zu's columns) read directly, else gathered
    Zr = Zu if k == Zu.shape[1] else np.empty((U, k))
    if k != Zu.shape[1]:
        for u in range(U):
            for j in range(k):
                Zr[u, j] = Zu[u, rows[j]]
    zp = np.zeros(k)
    for u in range(U):
        for j in range(k):
            zp[j] += wm[u] * Zr[u, j]
    D = np.empty((U, k))
    for u in range(U):
        for j in range(k):
            D[u, j] = Zr[u, j] - zp[j]
    for j in range(k):
        y[j] = z[j] - zp[j]
    mean = x.copy()
    cov = P.copy()
    positive = True
    for u in range(U):
        positive = positive and wc[u] > 0.0
    if gain or not (positive and w_diag.size == k):
        _cross_covariance(G, D, Pxz)
    if positive and w_diag.size == k:
        done, nis, logdet = _unscented_information_update(P, G, D, wc, y, w_diag, logdet_R,
                                                          mean, cov, K, gain)
        if done:
            return mean, cov, nis, logdet, np.isfinite(nis)
        mean[:] = x
        cov[:, :] = P
        if not gain:
            _cross_covariance(G, D, Pxz)
    S = np.empty((k, k))
    for a in range(k):
        for b in range(a + 1):
            S[a, b] = R[a, b]
    for u in range(U):
        for a in range(k):
            f = wc[u] * D[u, a]
            for b in range(a + 1):
                S[a, b] += f * D[u, b]
    for a in range(k):
        for b in range(a):
            S[b, a] = S[a, b] - R[a, b] + R[b, a]
    L, nis, logdet, ok = _factor_statistics(S, y)
    if not ok:
        return mean, cov, nis, logdet, False
    A = Pxz.copy()  # then L⁻¹-rows
    _forward_rows(L, A)  # rows of (L⁻¹ Pxzᵀ)ᵀ
    K[:, :] = A
    _backward_rows(L, K)  # rows of S⁻¹ Pxzᵀ: K = Pxz S⁻¹
    for c in range(n):
        s = 0.0
        for j in range(k):
            s += K[c, j] * y[j]
        mean[c] += s
    # P − K S Kᵀ = P − (L⁻¹Pxzᵀ)ᵀ (L⁻¹Pxzᵀ)
    for a in range(n):
        for b in range(a + 1):
            s = 0.0
            for j in range(k):
                s += A[a, j] * A[b, j]
            v = 0.5 * (P[a, b] + P[b, a]) - s
            cov[a, b] = v
            cov[b, a] = v
    return mean, cov, nis, logdet, True


@njit(cache=True)
def _sparse_product(A, B):
    """A B for small dense matrices, skipping A's zeros (I − K H is mostly identity)."""
    n, m = A.shape
    out = np.zeros((n, B.shape[1]))
    for a in range(n):
        for c in range(m):
            f = A[a, c]
            if f != 0.0:
                for b in range(B.shape[1]):
                    out[a, b] += f * B[c, b]
    return out


@njit(cache=True)
def _diagonal_positive(R):
    """Is R diagonal with a positive diagonal (the usual independent-row noise)?"""
    k = R.shape[0]
    for i in range(k):
        if not R[i, i] > 0.0:
            return False
        for j in range(k):
            if i != j and R[i, j] != 0.0:
                return False
    return True


@njit(cache=True)
def _linear_information_update(x, P, Jr, y, R, mean, cov):
    """The EKF update of :func:`linear_update` in information form, for a diagonal R:
    every step is p × p or linear in the rows k (the innovation form factorises the
    k × k matrix S). With W = R⁻¹, A = Hθᵀ W Hθ, b = Hθᵀ W y, Pθ = U Uᵀ and
    D = I + Uᵀ A U = Lc Lcᵀ (p × p, positive definite):

    * C = (Pθ⁻¹ + A)⁻¹ = U D⁻¹ Uᵀ, the posterior θ covariance; E = P[:, :p] Pθ⁻¹;
    * mean = x + E C b; NIS = yᵀ W y − bᵀ C b (Woodbury);
    * log|S| = log|R| + log|D| (determinant lemma);
    * cov = (I − K H) P (I − K H)ᵀ + K R Kᵀ with K H = [E C A, 0] and
      K R Kᵀ = E C A C Eᵀ (Joseph form, as the innovation form).

    Writes mean and cov; returns (done, nis, logdet); done is False when Pθ is not
    positive definite (the caller then uses the innovation form)."""
    n = x.size
    p, k = Jr.shape
    Pt = np.empty((p, p))
    for a in range(p):
        for b in range(p):
            Pt[a, b] = P[a, b]
    U = np.empty((p, p))
    if not _cholesky(Pt, U):
        return False, np.nan, np.nan
    A = np.zeros((p, p))
    bvec = np.zeros(p)
    yWy = 0.0
    logdet = 0.0
    for j in range(k):
        w = 1.0 / R[j, j]
        logdet += np.log(R[j, j])
        yWy += y[j] * y[j] * w
        for a in range(p):
            f = Jr[a, j] * w
            bvec[a] += f * y[j]
            for b in range(a + 1):
                A[a, b] += f * Jr[b, j]
    for a in range(p):
        for b in range(a):
            A[b, a] = A[a, b]
    # D = I + Uᵀ A U
    AU = np.zeros((p, p))
    for a in range(p):
        for c in range(p):
            s = 0.0
            for b in range(c, p):  # U lower: U[b, c] = 0 for b < c
                s += A[a, b] * U[b, c]
            AU[a, c] = s
    D = np.empty((p, p))
    for a in range(p):
        for c in range(a + 1):
            s = 0.0
            for b in range(a, p):
                s += U[b, a] * AU[b, c]
            D[a, c] = s + (1.0 if a == c else 0.0)
            D[c, a] = D[a, c]
    Lc = np.empty((p, p))
    if not _cholesky(D, Lc):
        return False, np.nan, np.nan
    for a in range(p):
        logdet += 2.0 * np.log(Lc[a, a])
    # V = Lc⁻¹ Uᵀ (rows of Uᵀ are columns of U): C = Vᵀ V
    Vt = U.copy()  # rows: the columns of Uᵀ, solved into the columns of V
    _forward_rows(Lc, Vt)
    C = np.empty((p, p))
    for a in range(p):
        for b in range(a + 1):
            s = 0.0
            for c in range(p):
                s += Vt[a, c] * Vt[b, c]
            C[a, b] = s
            C[b, a] = s
    # E = P[:, :p] Pθ⁻¹ (n, p), rows solved with U
    E = np.empty((n, p))
    for a in range(n):
        for b in range(p):
            E[a, b] = P[a, b]
    _forward_rows(U, E)
    _backward_rows(U, E)
    for a in range(p):  # exactly the identity on θ
        for b in range(p):
            E[a, b] = 1.0 if a == b else 0.0
    g = np.zeros(p)  # C b
    for a in range(p):
        for b in range(p):
            g[a] += C[a, b] * bvec[b]
    nis = yWy
    for a in range(p):
        nis -= bvec[a] * g[a]
    for a in range(n):
        s = 0.0
        for b in range(p):
            s += E[a, b] * g[b]
        mean[a] = x[a] + s
    CA = np.zeros((p, p))
    for a in range(p):
        for c in range(p):
            s = 0.0
            for b in range(p):
                s += C[a, b] * A[b, c]
            CA[a, c] = s
    CAC = np.zeros((p, p))
    for a in range(p):
        for c in range(p):
            s = 0.0
            for b in range(p):
                s += CA[a, b] * C[b, c]
            CAC[a, c] = s
    # I − K H: K H = [E C A, 0]
    IKH = np.zeros((n, n))
    for a in range(n):
        IKH[a, a] = 1.0
        for c in range(p):
            s = 0.0
            for b in range(p):
                s += E[a, b] * CA[b, c]
            IKH[a, c] -= s
    T = _sparse_product(IKH, P)  # (I − K H) P
    ECAC = np.zeros((n, p))
    for a in range(n):
        for c in range(p):
            s = 0.0
            for b in range(p):
                s += E[a, b] * CAC[b, c]
            ECAC[a, c] = s
    for a in range(n):
        for b in range(a + 1):
            s = 0.0
            for c in range(n):
                s += T[a, c] * IKH[b, c]
            for c in range(p):
                s += ECAC[a, c] * E[b, c]
            cov[a, b] = s
    for a in range(n):
        for b in range(a):
            cov[b, a] = cov[a, b]
    # the mean's E C b and the gain both use C: the gain is built by _information_gain
    return True, nis, logdet


@njit(cache=True)
def _information_gain(P, Jr, R, cov, K):
    """K = E C Hθᵀ W (n, k) of :func:`_linear_information_update`; C and E recomputed
    from the posterior: K = P⁺[:, :p] Hθᵀ W (the gain in information form)."""
    n = P.shape[0]
    p, k = Jr.shape
    for a in range(n):
        for j in range(k):
            s = 0.0
            for b in range(p):
                s += cov[a, b] * Jr[b, j]
            K[a, j] = s / R[j, j]


@njit(cache=True)
def linear_update(x, P, z, h, J, rows, R):
    """EKF update (Joseph form) of N(x, P) by z = h[rows] + H (x' − x) + v, v ~ N(0, R),
    with H = [J[rows], 0]: the Jacobian J (M, p) is with respect to the first p state
    components (the rates of a constant-velocity state are not observed).

    Returns
    -------
    mean (n,), cov (n, n), K (n, k), C (n, k), y (k,), nis, logdet, ok —
    the fields of :class:`~fbgfilter.estimators.gaussian.Update` with the cross-
    covariance C = P Hᵀ = K S in place of S; the covariance is
    (I − K H) P (I − K H)ᵀ + K R Kᵀ as in :func:`~fbgfilter.estimators.gaussian.condition`.
    """
    return _linear_update(x, P, z, h, J, rows, R, _diagonal_positive(R))


@njit(cache=True)
def whitened_linear_update(x, P, wz, T, zc, Jc, temperature, dT, rows, eye):
    """:func:`linear_update` of a whitened full wavelength frame in one call: the model
    rows h = T w and H = T dw/dθ of :func:`whitened_readout` (curvature rows ``zc``
    (m,), their Jacobian ``Jc`` (m, p)), the measurement ``wz`` (q,) with identity noise
    ``eye`` (q, q) (known diagonal: not scanned), ``rows`` all q. Same returns."""
    h, H = whitened_readout(T, zc, Jc, temperature, dT)
    return _linear_update(x, P, wz, h, H, rows, eye, True)


@njit(cache=True)
def _linear_update(x, P, z, h, J, rows, R, diagonal_R):
    """:func:`linear_update`, told whether R is diagonal with a positive diagonal (then
    in information form, else by the Cholesky factor of S)."""
    n = x.size
    p = J.shape[1]
    k = rows.size
    Jr = np.empty((p, k))  # H's nonzero columns, transposed
    for j in range(k):
        for b in range(p):
            Jr[b, j] = J[rows[j], b]
    PHT = np.zeros((n, k))  # P Hᵀ
    for a in range(n):
        for b in range(p):
            f = P[a, b]
            for j in range(k):
                PHT[a, j] += f * Jr[b, j]
    y = np.empty(k)
    for j in range(k):
        y[j] = z[j] - h[rows[j]]
    mean = x.copy()
    cov = P.copy()
    if diagonal_R:
        done, nis, logdet = _linear_information_update(x, P, Jr, y, R, mean, cov)
        if done:
            K = np.empty((n, k))
            _information_gain(P, Jr, R, cov, K)
            return mean, cov, K, PHT, y, nis, logdet, np.isfinite(nis)
        mean[:] = x
        cov[:, :] = P
    S = np.empty((k, k))
    for i in range(k):
        for j in range(i + 1):
            s = R[i, j]
            for b in range(p):
                s += Jr[b, i] * PHT[b, j]
            S[i, j] = s
    for i in range(k):
        for j in range(i):
            S[j, i] = S[i, j] - R[i, j] + R[j, i]
    K = np.empty((n, k))
    L, nis, logdet, ok = _factor_statistics(S, y)
    if not ok:
        return mean, cov, K, PHT, y, nis, logdet, False
    M = Jr.copy()
    _forward_rows(L, M)
    _backward_rows(L, M)  # rows of S⁻¹ H_θ: K = P[:, :p] M
    for a in range(n):
        for j in range(k):
            K[a, j] = 0.0
        for b in range(p):
            f = P[a, b]
            for j in range(k):
                K[a, j] += f * M[b, j]
    for c in range(n):
        s = 0.0
        for j in range(k):
            s += K[c, j] * y[j]
        mean[c] += s
    # I − K H (n, n); H has p nonzero columns
    IKH = np.zeros((n, n))
    for a in range(n):
        IKH[a, a] = 1.0
        for b in range(p):
            s = 0.0
            for j in range(k):
                s += K[a, j] * Jr[b, j]
            IKH[a, b] -= s
    T = _sparse_product(IKH, P)  # (I − K H) P
    diagonal = True
    for i in range(k):
        for j in range(k):
            if i != j and R[i, j] != 0.0:
                diagonal = False
    KR = np.zeros((n, k))  # K R
    for a in range(n):
        if diagonal:
            for j in range(k):
                KR[a, j] = K[a, j] * R[j, j]
        else:
            for j in range(k):
                f = K[a, j]
                for i in range(k):
                    KR[a, i] += f * R[j, i]
    for a in range(n):
        for b in range(n):
            s = 0.0
            for c in range(n):
                s += T[a, c] * IKH[b, c]
            for i in range(k):
                s += KR[a, i] * K[b, i]
            cov[a, b] = s
    return mean, cov, K, PHT, y, nis, logdet, True


@njit(cache=True)
def force_significant(x, P, fi, snr):
    """Is the force x[fi] of magnitude |f| at least ``snr`` standard deviations (delta
    method: var|f| = gᵀ P_ff g with g = f / |f|)?"""
    k = fi.size
    ss = 0.0
    for a in range(k):
        ss += x[fi[a]] * x[fi[a]]
    norm = np.sqrt(ss)
    if norm == 0.0:
        return False
    var = 0.0
    for a in range(k):
        ga = x[fi[a]] / norm
        for b in range(k):
            var += ga * P[fi[a], fi[b]] * (x[fi[b]] / norm)
    return norm * norm >= snr * snr * var


@njit(cache=True)
def whitened_readout(T, z, J, temperature, dT):
    """T w and T dw/dθ of the curvature-space model w(θ) = (z[, dT]) of a wavelength
    frame (the EKF's whitened reduced update): z (m,) and J (m, p) are the curvature
    rows and their Jacobian in the load parameters; with ``temperature`` w has m + 1
    rows (dT last) and θ p + 1 columns (dw/d dT the last unit vector). T (q, q),
    q = m [+ 1]; the products by BLAS."""
    q = T.shape[0]
    m, p = J.shape
    n = p + 1 if temperature else p
    w = np.empty(q)
    jac = np.zeros((q, n))
    w[:m] = z
    jac[:m, :p] = J
    if temperature:
        w[m] = dT
        jac[m, p] = 1.0
    return np.dot(T, w), np.dot(T, jac)


@njit(cache=True)
def whitened_frame(stacked, z, offset, q):
    """(the first q rows of stacked @ (z − offset), the squared norm of the others): the
    whitened reduced measurement T ŵ and χ²⊥ of a full wavelength frame in one call
    (:meth:`~fbgfilter.estimators.readout.Reducer.whitened`)."""
    out = np.dot(stacked, z - offset)  # BLAS: ~3x the loops at 80 x 80
    chi2 = 0.0
    for i in range(q, out.size):
        chi2 += out[i] * out[i]
    return out[:q].copy(), chi2


@njit(cache=True)
def _inside_bounds(x, P, index, bounds):
    """Every constrained component strictly inside its bounds with a variance within
    its cap (``StateConstraints.binding`` is False)? ``bounds`` (3, k): the lower and
    upper bounds and the variance caps of the components ``index`` (k,)."""
    for a in range(index.size):
        i = index[a]
        if not (bounds[0, a] < x[i] < bounds[1, a]) or not (P[i, i] <= bounds[2, a]):
            return False
    return True


@njit(cache=True)
def unscented_frame_points(x, P, F, Q, scale, solved, index, bounds, sig, theta, xp, Pp, z):
    """A UKF frame's prediction and sigma points in one call (the tracker's lean frame):
    x' = F x, P' = F P Fᵀ + Q (:func:`predict_linear`), its Merwe sigma points
    (:func:`merwe_sigma_points`) written to ``sig`` (2n + 1, n) and the θ (first p
    components, p = theta.shape[1]) of the points ``solved`` (U,) that need a
    measurement written to ``theta`` (U, p); the prediction written to ``xp`` (n,) and
    ``Pp`` (n, n) (arrays given rather than returned: a returned array costs numba more
    than one allocated by the caller).

    Returns
    -------
    status — 0: done; 1: a bound binds on the prediction (``index`` (k,) and
    ``bounds`` (3, k): the ``StateConstraints`` fields ``index`` and ``lower``, ``upper``,
    ``variance_cap`` stacked; the caller's general path clips and caps); 2: P' is not positive definite; 3: the frame ``z`` (its rows)
    holds a NaN or an infinity (missing rows: the general path; nothing written).
    """
    for j in range(z.size):
        if not np.isfinite(z[j]):
            return 3
    xn, Pn = predict_linear(x, P, F, Q)
    xp[:] = xn
    Pp[:, :] = Pn
    if not _inside_bounds(xp, Pp, index, bounds):
        return 1
    if not _merwe_points_into(xp, Pp, scale, sig):
        return 2
    for u in range(solved.size):
        for c in range(theta.shape[1]):
            theta[u, c] = sig[solved[u], c]
    return 0


@njit(cache=True)
def unscented_frame_update(x, P, sig, Zu, src, rows, z, R, Wm, Wc, w_diag, logdet_R,
                           force_index, force_start, snr, index, bounds, mean, cov):
    """:func:`unscented_update` followed by the checks of a tracker's plain frame: the
    update's covariance symmetrised and positive definite (``guard_covariance`` leaves
    it), every load's force at least ``snr`` standard deviations (no consider update;
    load k's force indices ``force_index[force_start[k]:force_start[k + 1]]``) and no
    bound binding on the posterior (``index``, ``bounds`` as
    :func:`unscented_frame_points`).

    The arguments up to ``logdet_R`` are :func:`_unscented_update`'s (R's ``w_diag``
    and ``logdet_R`` given); the gain and cross-covariance are not formed (a frame that
    needs them, one that fails a check, is updated again by :func:`unscented_update`).

    The posterior is written to ``mean`` (n,) and ``cov`` (n, n) (symmetrised).

    Returns
    -------
    nis, logdet, ok as :func:`_unscented_update`, and ``plain``: True when every check
    passed (the posterior is the frame's final state).
    """
    n, k = x.size, rows.size
    mn, cv, nis, logdet, ok = _unscented_update(x, P, sig, Zu, src, rows, z, R, Wm, Wc,
                                                w_diag, logdet_R, np.empty((n, k)),
                                                np.empty((n, k)), np.empty(k), False)
    mean[:] = mn
    plain = ok
    if plain:
        for b in range(force_start.size - 1):
            if not force_significant(mn, cv, force_index[force_start[b]:force_start[b + 1]],
                                     snr):
                plain = False
                break
    if plain:
        cv, plain = symmetric_positive_definite(cv)
    cov[:, :] = cv
    if plain:
        plain = _inside_bounds(mean, cov, index, bounds)
    return nis, logdet, ok, plain
