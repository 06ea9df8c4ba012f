"""Compiled inner loop of the static Kirchhoff rod solver (numba).

This module holds only arithmetic on plain arrays; the public, validated interface
is :mod:`fbgfilter.rod`. Conventions (docs/conventions.md): the base is clamped at
the world origin with R(0) = I; p' = d3, d_i' = (R u) x d_i, n' = -f,
m' = -d3 x n, R^T m = K (u - u*), K = diag(EI1, EI2, GJ). Loads are dead loads in
the world frame; the internal force n(s) is therefore explicit and only the base
moment m(0) is unknown. It is found by Newton shooting on the tip condition
m(L+) = 0 with the exact variational Jacobian.

State layout (15 floats): p (0:3), d1 (3:6), d2 (6:9), d3 (9:12), m (12:15).
Variation layout (6 floats per direction): the small rotation w (0:3) with
dd_i = w x d_i, and dm (3:6). (The frame's variation is a rotation, so 3 numbers
carry it; the variational equations are then w' = R du, du = K^-1 R^T (dm - w x m),
dm' = -(w x d3) x n - d3 x dn. RK4 on them gives the derivative of the continuous
problem to the RK4 discretisation error, about half the work of the 9 + 3 layout.)

Load arrays (one load set):
    pf (Kp, 4)  point forces   [s, fx, fy, fz]
    pm (Km, 4)  point moments  [s, mx, my, mz]
    dl (Kd, 5)  uniform distributed forces [start, end, qx, qy, qz]
Parameter columns of the Jacobian are grouped by kind in that order:
    pf: 4 per load (s, fx, fy, fz); pm: 4 per load (s, mx, my, mz);
    dl: 5 per load (start, end, qx, qy, qz).
"""

from __future__ import annotations

import numpy as np
from numba import njit

# event kinds; the order fixes how coincident events are processed
_GRID, _STATION, _PFORCE, _PMOMENT, _DSTART, _DEND = 0, 1, 2, 3, 4, 5

#: floats per variational direction (rotation w, moment dm)
NV = 6

STATUS_OK = 0
STATUS_MAXITER = 1
STATUS_SINGULAR = 2
STATUS_NONFINITE = 3
#: the fused evaluations' input checks (fbgfilter.model turns them into ValueError)
STATUS_THETA_NONFINITE = 4
STATUS_MOMENT_NONFINITE = 5


@njit(cache=True)
def _n_left(s, L, pf, dl, fsw, out):
    """Internal force at s- (all forces applied at or beyond s), world frame."""
    for c in range(3):
        out[c] = fsw[c] * (L - s)
    for i in range(pf.shape[0]):
        if pf[i, 0] >= s:
            for c in range(3):
                out[c] += pf[i, 1 + c]
    for j in range(dl.shape[0]):
        lo = max(s, dl[j, 0])
        w = dl[j, 1] - lo
        if w > 0.0:
            for c in range(3):
                out[c] += dl[j, 2 + c] * w


@njit(cache=True)
def build_events(L, pf, pm, dl, fsw, stations, nbase, with_params):
    """Sort the knots and precompute the internal force on every step.

    Returns
    -------
    kind, index : (E,) event kind and the index of the load/station it belongs to
    h : (E,) length of the RK4 step taken *before* the event
    n0, dn : (E, 3) internal force at the start of that step and its slope
    pn0, pdn : (E, P, 3) the same for the derivative of n w.r.t. each parameter
    """
    kp = pf.shape[0]
    km = pm.shape[0]
    kd = dl.shape[0]
    m = stations.shape[0]
    # uniform steps of at most L/nbase between consecutive fixed knots (0, the
    # stations, L); the grid depends on the stations only, so the discrete solution
    # is continuous in the load parameters
    fixed = np.empty(m + 2)
    fixed[0] = 0.0
    fixed[1:m + 1] = np.sort(stations)
    fixed[m + 1] = L
    hmax = L / nbase
    ngrid = 2
    for k in range(m + 1):
        seg = fixed[k + 1] - fixed[k]
        if seg > 0.0:
            ngrid += max(int(np.ceil(seg / hmax - 1e-9)), 1) - 1
    ne = ngrid + m + kp + km + 2 * kd
    pos = np.empty(ne)
    kind = np.empty(ne, np.int64)
    index = np.empty(ne, np.int64)
    e = 0
    pos[e] = 0.0
    kind[e] = _GRID
    index[e] = 0
    e += 1
    for k in range(m + 1):
        seg = fixed[k + 1] - fixed[k]
        if seg > 0.0:
            nsub = max(int(np.ceil(seg / hmax - 1e-9)), 1)
            for j in range(1, nsub):
                pos[e] = fixed[k] + seg * j / nsub
                kind[e] = _GRID
                index[e] = e
                e += 1
    pos[e] = L
    kind[e] = _GRID
    index[e] = e
    e += 1
    for k in range(m):
        pos[e] = stations[k]
        kind[e] = _STATION
        index[e] = k
        e += 1
    for i in range(kp):
        pos[e] = pf[i, 0]
        kind[e] = _PFORCE
        index[e] = i
        e += 1
    for i in range(km):
        pos[e] = pm[i, 0]
        kind[e] = _PMOMENT
        index[e] = i
        e += 1
    for j in range(kd):
        pos[e] = dl[j, 0]
        kind[e] = _DSTART
        index[e] = j
        e += 1
        pos[e] = dl[j, 1]
        kind[e] = _DEND
        index[e] = j
        e += 1
    # stable insertion sort: the knots come in a few sorted runs
    for i in range(1, ne):
        pv = pos[i]
        kv = kind[i]
        iv = index[i]
        j = i - 1
        while j >= 0 and pos[j] > pv:
            pos[j + 1] = pos[j]
            kind[j + 1] = kind[j]
            index[j + 1] = index[j]
            j -= 1
        pos[j + 1] = pv
        kind[j + 1] = kv
        index[j + 1] = iv

    npar = 4 * kp + 4 * km + 5 * kd if with_params else 0
    h = np.empty(ne)
    n0 = np.zeros((ne, 3))
    dn = np.zeros((ne, 3))
    pn0 = np.zeros((ne, npar, 3))
    pdn = np.zeros((ne, npar, 3))
    nmid = np.empty(3)
    prev = 0.0
    for e in range(ne):
        hh = pos[e] - prev
        h[e] = hh
        smid = prev + 0.5 * hh
        # slope of n on this step: minus the distributed load active here
        for c in range(3):
            dn[e, c] = -fsw[c]
        for j in range(kd):
            if dl[j, 0] < smid < dl[j, 1]:
                for c in range(3):
                    dn[e, c] -= dl[j, 2 + c]
        # value at the midpoint (point forces strictly beyond the midpoint)
        for c in range(3):
            nmid[c] = fsw[c] * (L - smid)
        for i in range(kp):
            if pf[i, 0] > smid:
                for c in range(3):
                    nmid[c] += pf[i, 1 + c]
        for j in range(kd):
            lo = max(smid, dl[j, 0])
            w = dl[j, 1] - lo
            if w > 0.0:
                for c in range(3):
                    nmid[c] += dl[j, 2 + c] * w
        for c in range(3):
            n0[e, c] = nmid[c] - 0.5 * hh * dn[e, c]
        if with_params:
            for i in range(kp):
                if pf[i, 0] > smid:
                    for c in range(3):
                        pn0[e, 4 * i + 1 + c, c] = 1.0
            base = 4 * kp + 4 * km
            for j in range(kd):
                a = dl[j, 0]
                b = dl[j, 1]
                col = base + 5 * j
                if smid < a:
                    for c in range(3):
                        pn0[e, col, c] = -dl[j, 2 + c]
                        pn0[e, col + 1, c] = dl[j, 2 + c]
                        pn0[e, col + 2 + c, c] = b - a
                elif smid < b:
                    for c in range(3):
                        pn0[e, col + 1, c] = dl[j, 2 + c]
                        pn0[e, col + 2 + c, c] = b - prev
                        pdn[e, col + 2 + c, c] = -1.0
        prev = pos[e]
    return pos, kind, index, h, n0, dn, pn0, pdn


@njit(cache=True, inline="always")
def _rhs(y, v, nd, n, pn, k1, k2, k3, us, dy, dv):
    """Right-hand side of the rod equations and of nd variations.

    Everything read is loaded into locals first: a store to dv could alias y or v for
    the compiler, which would otherwise reload them after every store.
    """
    # multiply by the compliances: one division each per call, not per direction
    c1 = 1.0 / k1
    c2 = 1.0 / k2
    c3 = 1.0 / k3
    d10, d11, d12 = y[3], y[4], y[5]
    d20, d21, d22 = y[6], y[7], y[8]
    d30, d31, d32 = y[9], y[10], y[11]
    m0_, m1_, m2_ = y[12], y[13], y[14]
    n0_, n1_, n2_ = n[0], n[1], n[2]
    u0 = us[0] + (d10 * m0_ + d11 * m1_ + d12 * m2_) * c1
    u1 = us[1] + (d20 * m0_ + d21 * m1_ + d22 * m2_) * c2
    u2 = us[2] + (d30 * m0_ + d31 * m1_ + d32 * m2_) * c3
    # angular velocity in the world frame w = u1 d1 + u2 d2 + u3 d3
    w0 = u0 * d10 + u1 * d20 + u2 * d30
    w1 = u0 * d11 + u1 * d21 + u2 * d31
    w2 = u0 * d12 + u1 * d22 + u2 * d32
    dy[0] = d30
    dy[1] = d31
    dy[2] = d32
    dy[3] = w1 * d12 - w2 * d11
    dy[4] = w2 * d10 - w0 * d12
    dy[5] = w0 * d11 - w1 * d10
    dy[6] = w1 * d22 - w2 * d21
    dy[7] = w2 * d20 - w0 * d22
    dy[8] = w0 * d21 - w1 * d20
    dy[9] = w1 * d32 - w2 * d31
    dy[10] = w2 * d30 - w0 * d32
    dy[11] = w0 * d31 - w1 * d30
    dy[12] = -(d31 * n2_ - d32 * n1_)
    dy[13] = -(d32 * n0_ - d30 * n2_)
    dy[14] = -(d30 * n1_ - d31 * n0_)
    for d in range(nd):
        om0 = v[d, 0]
        om1 = v[d, 1]
        om2 = v[d, 2]
        # a = dm - w x m; du_i = d_i . a / K_i
        a0 = v[d, 3] - (om1 * m2_ - om2 * m1_)
        a1 = v[d, 4] - (om2 * m0_ - om0 * m2_)
        a2 = v[d, 5] - (om0 * m1_ - om1 * m0_)
        du0 = (d10 * a0 + d11 * a1 + d12 * a2) * c1
        du1 = (d20 * a0 + d21 * a1 + d22 * a2) * c2
        du2 = (d30 * a0 + d31 * a1 + d32 * a2) * c3
        # dm' = -dd3 x n - d3 x dn, dd3 = w x d3
        e0 = om1 * d32 - om2 * d31
        e1 = om2 * d30 - om0 * d32
        e2 = om0 * d31 - om1 * d30
        r3 = -(e1 * n2_ - e2 * n1_)
        r4 = -(e2 * n0_ - e0 * n2_)
        r5 = -(e0 * n1_ - e1 * n0_)
        if d >= 3:
            q = d - 3
            p0, p1, p2 = pn[q, 0], pn[q, 1], pn[q, 2]
            r3 -= d31 * p2 - d32 * p1
            r4 -= d32 * p0 - d30 * p2
            r5 -= d30 * p1 - d31 * p0
        # w' = R du
        dv[d, 0] = du0 * d10 + du1 * d20 + du2 * d30
        dv[d, 1] = du0 * d11 + du1 * d21 + du2 * d31
        dv[d, 2] = du0 * d12 + du1 * d22 + du2 * d32
        dv[d, 3] = r3
        dv[d, 4] = r4
        dv[d, 5] = r5


@njit(cache=True)
def _rk4(y, v, nd, h, n0a, dna, pn0a, pdna, e, npar, k1, k2, k3, us, w):
    """One classical RK4 step of length h, in place. w: work arrays tuple."""
    ky1, ky2, ky3, ky4, yt, kv1, kv2, kv3, kv4, vt, n, pn = w
    for c in range(3):
        n[c] = n0a[e, c]
    for q in range(npar):
        for c in range(3):
            pn[q, c] = pn0a[e, q, c]
    _rhs(y, v, nd, n, pn, k1, k2, k3, us, ky1, kv1)
    hh = 0.5 * h
    for c in range(3):
        n[c] = n0a[e, c] + hh * dna[e, c]
    for q in range(npar):
        for c in range(3):
            pn[q, c] = pn0a[e, q, c] + hh * pdna[e, q, c]
    for i in range(15):
        yt[i] = y[i] + hh * ky1[i]
    for d in range(nd):
        for i in range(NV):
            vt[d, i] = v[d, i] + hh * kv1[d, i]
    _rhs(yt, vt, nd, n, pn, k1, k2, k3, us, ky2, kv2)
    for i in range(15):
        yt[i] = y[i] + hh * ky2[i]
    for d in range(nd):
        for i in range(NV):
            vt[d, i] = v[d, i] + hh * kv2[d, i]
    _rhs(yt, vt, nd, n, pn, k1, k2, k3, us, ky3, kv3)
    for c in range(3):
        n[c] = n0a[e, c] + h * dna[e, c]
    for q in range(npar):
        for c in range(3):
            pn[q, c] = pn0a[e, q, c] + h * pdna[e, q, c]
    for i in range(15):
        yt[i] = y[i] + h * ky3[i]
    for d in range(nd):
        for i in range(NV):
            vt[d, i] = v[d, i] + h * kv3[d, i]
    _rhs(yt, vt, nd, n, pn, k1, k2, k3, us, ky4, kv4)
    h6 = h / 6.0
    for i in range(15):
        y[i] += h6 * (ky1[i] + 2.0 * (ky2[i] + ky3[i]) + ky4[i])
    for d in range(nd):
        for i in range(NV):
            v[d, i] += h6 * (kv1[d, i] + 2.0 * (kv2[d, i] + kv3[d, i]) + kv4[d, i])


@njit(cache=True, inline="always")
def _f_base(d10, d11, d12, d20, d21, d22, d30, d31, d32, m0_, m1_, m2_, n0_, n1_, n2_,
            c1, c2, c3, us0, us1, us2):
    """Scalar right-hand side of the rod equations (no variations): registers only.
    c1, c2, c3 are the compliances 1/EI1, 1/EI2, 1/GJ."""
    u0 = us0 + (d10 * m0_ + d11 * m1_ + d12 * m2_) * c1
    u1 = us1 + (d20 * m0_ + d21 * m1_ + d22 * m2_) * c2
    u2 = us2 + (d30 * m0_ + d31 * m1_ + d32 * m2_) * c3
    w0 = u0 * d10 + u1 * d20 + u2 * d30
    w1 = u0 * d11 + u1 * d21 + u2 * d31
    w2 = u0 * d12 + u1 * d22 + u2 * d32
    return (w1 * d12 - w2 * d11, w2 * d10 - w0 * d12, w0 * d11 - w1 * d10,
            w1 * d22 - w2 * d21, w2 * d20 - w0 * d22, w0 * d21 - w1 * d20,
            w1 * d32 - w2 * d31, w2 * d30 - w0 * d32, w0 * d31 - w1 * d30,
            -(d31 * n2_ - d32 * n1_), -(d32 * n0_ - d30 * n2_), -(d30 * n1_ - d31 * n0_))


@njit(cache=True, inline="always")
def _rk4_base(y, h, n0a, dna, e, k1, k2, k3, us0, us1, us2):
    """One RK4 step of the rod state alone (the Newton trial path), in place."""
    c1, c2, c3 = 1.0 / k1, 1.0 / k2, 1.0 / k3
    p0, p1, p2 = y[0], y[1], y[2]
    a = (y[3], y[4], y[5], y[6], y[7], y[8], y[9], y[10], y[11], y[12], y[13], y[14])
    na0, na1, na2 = n0a[e, 0], n0a[e, 1], n0a[e, 2]
    hh = 0.5 * h
    nb0, nb1, nb2 = na0 + hh * dna[e, 0], na1 + hh * dna[e, 1], na2 + hh * dna[e, 2]
    nc0, nc1, nc2 = na0 + h * dna[e, 0], na1 + h * dna[e, 1], na2 + h * dna[e, 2]
    f1 = _f_base(a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9], a[10], a[11],
                 na0, na1, na2, c1, c2, c3, us0, us1, us2)
    b = (a[0] + hh * f1[0], a[1] + hh * f1[1], a[2] + hh * f1[2], a[3] + hh * f1[3],
         a[4] + hh * f1[4], a[5] + hh * f1[5], a[6] + hh * f1[6], a[7] + hh * f1[7],
         a[8] + hh * f1[8], a[9] + hh * f1[9], a[10] + hh * f1[10], a[11] + hh * f1[11])
    f2 = _f_base(b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7], b[8], b[9], b[10], b[11],
                 nb0, nb1, nb2, c1, c2, c3, us0, us1, us2)
    c = (a[0] + hh * f2[0], a[1] + hh * f2[1], a[2] + hh * f2[2], a[3] + hh * f2[3],
         a[4] + hh * f2[4], a[5] + hh * f2[5], a[6] + hh * f2[6], a[7] + hh * f2[7],
         a[8] + hh * f2[8], a[9] + hh * f2[9], a[10] + hh * f2[10], a[11] + hh * f2[11])
    f3 = _f_base(c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], c[9], c[10], c[11],
                 nb0, nb1, nb2, c1, c2, c3, us0, us1, us2)
    d = (a[0] + h * f3[0], a[1] + h * f3[1], a[2] + h * f3[2], a[3] + h * f3[3],
         a[4] + h * f3[4], a[5] + h * f3[5], a[6] + h * f3[6], a[7] + h * f3[7],
         a[8] + h * f3[8], a[9] + h * f3[9], a[10] + h * f3[10], a[11] + h * f3[11])
    f4 = _f_base(d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7], d[8], d[9], d[10], d[11],
                 nc0, nc1, nc2, c1, c2, c3, us0, us1, us2)
    h6 = h / 6.0
    # p' = d3 at each stage
    y[0] = p0 + h6 * (a[6] + 2.0 * (b[6] + c[6]) + d[6])
    y[1] = p1 + h6 * (a[7] + 2.0 * (b[7] + c[7]) + d[7])
    y[2] = p2 + h6 * (a[8] + 2.0 * (b[8] + c[8]) + d[8])
    for i in range(12):
        y[3 + i] = a[i] + h6 * (f1[i] + 2.0 * (f2[i] + f3[i]) + f4[i])


@njit(cache=True)
def _integrate(m0, nd, npar, ev, pf, pm, k1, k2, k3, us, w, y, v, record,
               st_y, st_v):
    """Integrate from the base moment m0 to the tip.

    On return y holds the state at L+ (after the tip events), so y[12:15] is the
    shooting residual m(L+), and v the variations there. With ``record`` the state
    and variations at each station (proximal limit) are stored in st_y (M, 15) and
    st_v (M, nd, NV).
    """
    pos, kind, index, h, n0, dn, pn0, pdn = ev
    kp = pf.shape[0]
    for i in range(15):
        y[i] = 0.0
    y[3] = 1.0
    y[7] = 1.0
    y[11] = 1.0
    y[12] = m0[0]
    y[13] = m0[1]
    y[14] = m0[2]
    for d in range(nd):
        for i in range(NV):
            v[d, i] = 0.0
    for d in range(min(nd, 3)):
        v[d, 3 + d] = 1.0
    ne = pos.shape[0]
    for e in range(ne):
        if h[e] > 0.0:
            if nd == 0:
                _rk4_base(y, h[e], n0, dn, e, k1, k2, k3, us[0], us[1], us[2])
            else:
                _rk4(y, v, nd, h[e], n0, dn, pn0, pdn, e, npar, k1, k2, k3, us, w)
        kd = kind[e]
        idx = index[e]
        if kd == _STATION:
            if record:
                for i in range(15):
                    st_y[idx, i] = y[i]
                for d in range(nd):
                    for i in range(NV):
                        st_v[idx, d, i] = v[d, i]
        elif kd == _PFORCE:
            if npar > 0:
                # moving the force distally extends the region where it loads n:
                # dm(+) += (m'(-) - m'(+)) ds = -d3 x F ds
                col = 3 + 4 * idx
                f0 = pf[idx, 1]
                f1 = pf[idx, 2]
                f2 = pf[idx, 3]
                v[col, 3] -= y[10] * f2 - y[11] * f1
                v[col, 4] -= y[11] * f0 - y[9] * f2
                v[col, 5] -= y[9] * f1 - y[10] * f0
        elif kd == _PMOMENT:
            mx = pm[idx, 1]
            my = pm[idx, 2]
            mz = pm[idx, 3]
            if npar > 0:
                col = 3 + 4 * kp + 4 * idx
                # jump of the angular velocity across the moment: R K^-1 R^T M
                b0 = (y[3] * mx + y[4] * my + y[5] * mz) / k1
                b1 = (y[6] * mx + y[7] * my + y[8] * mz) / k2
                b2 = (y[9] * mx + y[10] * my + y[11] * mz) / k3
                o0 = b0 * y[3] + b1 * y[6] + b2 * y[9]
                o1 = b0 * y[4] + b1 * y[7] + b2 * y[10]
                o2 = b0 * y[5] + b1 * y[8] + b2 * y[11]
                # the frame turns by it: w += R K^-1 R^T M
                v[col, 0] += o0
                v[col, 1] += o1
                v[col, 2] += o2
                for c in range(3):
                    v[col + 1 + c, 3 + c] -= 1.0
            y[12] -= mx
            y[13] -= my
            y[14] -= mz


@njit(cache=True)
def _work(nd, npar):
    return (np.empty(15), np.empty(15), np.empty(15), np.empty(15), np.empty(15),
            np.empty((nd, NV)), np.empty((nd, NV)), np.empty((nd, NV)), np.empty((nd, NV)),
            np.empty((nd, NV)), np.empty(3), np.empty((max(npar, 1), 3)))


@njit(cache=True)
def _solve3(a, b, out):
    """out = a^-1 b for a 3x3 matrix (Cramer); returns the determinant."""
    c00 = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
    c01 = a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]
    c02 = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]
    det = a[0, 0] * c00 + a[0, 1] * c01 + a[0, 2] * c02
    if det == 0.0 or not np.isfinite(det):
        return det
    inv = np.empty((3, 3))
    inv[0, 0] = c00
    inv[1, 0] = c01
    inv[2, 0] = c02
    inv[0, 1] = a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2]
    inv[1, 1] = a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0]
    inv[2, 1] = a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1]
    inv[0, 2] = a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]
    inv[1, 2] = a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2]
    inv[2, 2] = a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]
    for col in range(b.shape[1]):
        for r in range(3):
            out[r, col] = (inv[r, 0] * b[0, col] + inv[r, 1] * b[1, col]
                           + inv[r, 2] * b[2, col]) / det
    return det


@njit(cache=True)
def _scaled(pf, pm, dl, fsw, lam):
    pfs = pf.copy()
    pms = pm.copy()
    dls = dl.copy()
    if lam != 1.0:
        pfs[:, 1:] *= lam
        pms[:, 1:] *= lam
        dls[:, 2:] *= lam
    return pfs, pms, dls, fsw * lam


@njit(cache=True)
def _newton(m0, a, have_a, ev, pfs, pms, k1, k2, k3, us, stations, tol, maxiter, st_y):
    """Quasi-Newton shooting on m(L+) = 0 for loads scaled by lam.

    The Jacobian a = dm(L+)/dm0 (3, 3) is computed exactly from the variational
    equations on the first iteration (unless ``have_a``: a warm start passes the
    Jacobian of a nearby solve) and refreshed by Broyden updates afterwards; it is
    recomputed exactly whenever a Broyden step fails to reduce the residual by half.
    m0 and a are updated in place; the station states of the accepted iterate are
    left in st_y. Returns (status, integrations).
    """
    # numba compiles a separate specialisation of a callee for each literal constant
    # argument; runtime-typed values keep one (compile time matters: see README)
    three = st_y.shape[1] // 5
    zero = three - three
    yes = three > zero
    w = _work(three, zero)
    y = np.empty(15)
    v = np.empty((3, NV))
    st_v = np.empty((stations.shape[0], 3, NV))
    r = np.empty((3, 1))
    step = np.empty((3, 1))
    trial = np.empty(3)
    rold = np.empty(3)
    nd = zero if have_a else three
    _integrate(m0, nd, zero, ev, pfs, pms, k1, k2, k3, us, w, y, v, yes, st_y, st_v)
    nint = 1
    exact = nd == 3
    if nd == 3:
        for i in range(3):
            for j in range(3):
                a[i, j] = v[j, 3 + i]
    res = np.sqrt(y[12] ** 2 + y[13] ** 2 + y[14] ** 2)
    for it in range(maxiter):
        if not np.isfinite(res):
            return STATUS_NONFINITE, nint
        if res <= tol:
            return STATUS_OK, nint
        for i in range(3):
            rold[i] = y[12 + i]
            r[i, 0] = -y[12 + i]
        det = _solve3(a, r, step)
        if det == 0.0 or not np.isfinite(det):
            return STATUS_SINGULAR, nint
        t = 1.0
        accepted = False
        for _ls in range(12 if exact else 4):
            for i in range(3):
                trial[i] = m0[i] + t * step[i, 0]
            _integrate(trial, zero, zero, ev, pfs, pms, k1, k2, k3, us, w, y, v, yes, st_y, st_v)
            nint += 1
            rn = np.sqrt(y[12] ** 2 + y[13] ** 2 + y[14] ** 2)
            if np.isfinite(rn) and rn <= (1.0 - 1e-4 * t) * res:
                accepted = True
                break
            t *= 0.5
        if not accepted:
            if exact:
                return STATUS_MAXITER, nint
            # the Broyden matrix gave no descent: restart from the exact Jacobian
            _integrate(m0, three, zero, ev, pfs, pms, k1, k2, k3, us, w, y, v, yes, st_y, st_v)
            nint += 1
            for i in range(3):
                for j in range(3):
                    a[i, j] = v[j, 3 + i]
            exact = True
            continue
        # Broyden update with the secant pair (t*step, r_new - r_old)
        ss = 0.0
        for i in range(3):
            ss += (t * step[i, 0]) ** 2
        if ss > 0.0:
            for i in range(3):
                pred = 0.0
                for j in range(3):
                    pred += a[i, j] * t * step[j, 0]
                corr = (y[12 + i] - rold[i] - pred) / ss
                for j in range(3):
                    a[i, j] += corr * t * step[j, 0]
        exact = False
        for i in range(3):
            m0[i] = trial[i]
        if rn > 0.5 * res and rn > tol:
            # slow progress: refresh the exact Jacobian at the new iterate
            _integrate(m0, three, zero, ev, pfs, pms, k1, k2, k3, us, w, y, v, yes, st_y, st_v)
            nint += 1
            for i in range(3):
                for j in range(3):
                    a[i, j] = v[j, 3 + i]
            exact = True
        res = rn
    if res <= tol:
        return STATUS_OK, nint
    return STATUS_MAXITER, nint


@njit(cache=True)
def linear_base_moment(L, pf, pm, dl, fsw, out):
    """Base moment of the loads applied to the straight (undeformed) rod."""
    for c in range(3):
        out[c] = 0.0
    # e3 x F = (-Fy, Fx, 0)
    for i in range(pf.shape[0]):
        s = pf[i, 0]
        out[0] -= s * pf[i, 2]
        out[1] += s * pf[i, 1]
    for i in range(pm.shape[0]):
        for c in range(3):
            out[c] += pm[i, 1 + c]
    for j in range(dl.shape[0]):
        a = dl[j, 0]
        b = dl[j, 1]
        arm = 0.5 * (b * b - a * a)
        out[0] -= arm * dl[j, 3]
        out[1] += arm * dl[j, 2]
    arm = 0.5 * L * L
    out[0] -= arm * fsw[1]
    out[1] += arm * fsw[0]


@njit(cache=True)
def effective_alpha(L, ei, pf, dl, fsw, m_lin):
    """alpha_eff = |m_lin,perp|^2 / (EI sum|F_perp|): F L^2/EI for one tip force."""
    fsum = 0.0
    for i in range(pf.shape[0]):
        fsum += np.sqrt(pf[i, 1] ** 2 + pf[i, 2] ** 2)
    for j in range(dl.shape[0]):
        fsum += np.sqrt(dl[j, 2] ** 2 + dl[j, 3] ** 2) * (dl[j, 1] - dl[j, 0])
    fsum += np.sqrt(fsw[0] ** 2 + fsw[1] ** 2) * L
    mt2 = m_lin[0] ** 2 + m_lin[1] ** 2
    if fsum > 0.0 and mt2 > 0.0:
        return mt2 / (ei * fsum)
    return 0.0


@njit(cache=True)
def initial_base_moment(L, ei, pf, pm, dl, fsw, out):
    """A guess of m(0): the straight-rod moment shrunk by the elastica's arm ratio.

    For a tip force the exact base moment is F z_tip, and z_tip/L falls from 1 to
    0.45 as alpha = F L^2/EI goes from 0 to 10; the straight-rod moment overshoots
    and Newton can wander from it. With alpha_eff (see effective_alpha) the guess is
    m_lin / sqrt(1 + 0.1231 alpha^1.517), a fit of the elastica within 5% for
    alpha <= 10.
    """
    linear_base_moment(L, pf, pm, dl, fsw, out)
    alpha = effective_alpha(L, ei, pf, dl, fsw, out)
    g = 1.0 / np.sqrt(1.0 + 0.1231 * alpha ** 1.517)
    for c in range(3):
        out[c] *= g


#: RK4 steps of the coarse grid that gives the first Newton matrix of a cold solve
COARSE_STEPS = 4

#: above this alpha_eff a cold solve goes straight to load continuation: Newton from
#: the guess can land on another (unstable, looping) equilibrium branch
ALPHA_DIRECT = 12.0


@njit(cache=True)
def solve_one(L, k1, k2, k3, us, fsw, pf, pm, dl, stations, nbase, m0, a, have_a, tol,
              maxiter, want_jac, st_y, st_n, st_du, trust_guess, dm0_out):
    """Solve one load set.

    m0 : (3,) initial guess, overwritten with the converged base moment. Unless
        ``trust_guess`` (a warm start from a nearby solution), loads with
        alpha_eff > ALPHA_DIRECT are solved by continuation from the straight rod.
    a : (3, 3) shooting Jacobian dm(L+)/dm0; used as the first Newton matrix when
        ``have_a`` and overwritten with the one at the solution.
    st_y : (M, 15) state at the stations; st_n : (M, 3) internal force (s-);
    st_du : (M, 3, P) d u / d params (filled when want_jac).
    dm0_out : (≥3, P) its rows 0..2 receive d m0 / d params (when want_jac).
    Returns (status, integrations, continuation steps).
    """
    guess = np.empty(3)
    no = want_jac and not want_jac  # runtime-typed False (see _newton)
    ev = build_events(L, pf, pm, dl, fsw, stations, nbase, want_jac)
    linear_base_moment(L, pf, pm, dl, fsw, guess)
    alpha = effective_alpha(L, k1, pf, dl, fsw, guess)
    nint = 0
    nsteps = 1
    status = STATUS_MAXITER
    if alpha <= ALPHA_DIRECT or have_a or trust_guess:
        have = have_a
        nint = 0
        if not have:
            # first Newton matrix from a coarse grid (COARSE_STEPS, no station knots):
            # it only steers the iteration, the residual is always the fine grid's
            evc = build_events(L, pf, pm, dl, fsw, stations[:0], COARSE_STEPS + 0 * nbase, no)
            wc = _work(nbase - nbase + 3, nbase - nbase)
            yc = np.empty(15)
            vc = np.empty((3, NV))
            dummy = np.empty((0, 15))
            dummy_v = np.empty((0, 3, NV))
            zero = nbase - nbase  # runtime-typed ints (see _newton)
            _integrate(m0, zero + 3, zero, evc, pf, pm, k1, k2, k3, us, wc, yc, vc, no,
                       dummy, dummy_v)
            for i in range(3):
                for j in range(3):
                    a[i, j] = vc[j, 3 + i]
            have = not no
            nint = 1
        status, its = _newton(m0, a, have, ev, pf, pm, k1, k2, k3, us, stations, tol,
                              maxiter, st_y)
        nint += its
        if status != STATUS_OK:
            nsteps = 2
    if status != STATUS_OK:
        # load continuation from the straight rod, in steps of alpha_eff <= 1
        nsteps = max(nsteps, int(np.ceil(alpha)))
        while True:
            initial_base_moment(L, k1, pf, pm, dl, fsw, guess)
            for c in range(3):
                m0[c] = guess[c] / nsteps
            for k in range(1, nsteps + 1):
                if k > 1:
                    for c in range(3):
                        m0[c] *= k / (k - 1.0)
                pfs, pms, dls, fs = _scaled(pf, pm, dl, fsw, k / nsteps)
                evs = build_events(L, pfs, pms, dls, fs, stations, nbase, no)
                status, its = _newton(m0, a, no, evs, pfs, pms, k1, k2, k3, us,
                                      stations, tol, maxiter, st_y)
                nint += its
                if status != STATUS_OK:
                    break
            if status == STATUS_OK or nsteps >= 256:
                break
            nsteps *= 4
        if status == STATUS_OK and nsteps > 1:
            # the last continuation step solved the full load on the unscaled events
            status, its = _newton(m0, a, not no, ev, pf, pm, k1, k2, k3, us, stations, tol,
                                  maxiter, st_y)
            nint += its
    if status != STATUS_OK:
        return status, nint, nsteps
    m = stations.shape[0]
    nk = np.empty(3)
    for k in range(m):
        _n_left(stations[k], L, pf, dl, fsw, nk)
        for c in range(3):
            st_n[k, c] = nk[c]
    if not want_jac:
        return STATUS_OK, nint, nsteps

    kp = pf.shape[0]
    km = pm.shape[0]
    kd = dl.shape[0]
    npar = 4 * kp + 4 * km + 5 * kd
    nd = 3 + npar
    w = _work(nd, npar)
    y = np.empty(15)
    v = np.empty((nd, NV))
    st_v = np.empty((m, nd, NV))
    _integrate(m0, nd, npar, ev, pf, pm, k1, k2, k3, us, w, y, v, nd > 0, st_y, st_v)
    nint += 1
    # implicit function theorem on m(L+; m0, theta) = 0
    b = np.empty((3, npar))
    for i in range(3):
        for j in range(3):
            a[i, j] = v[j, 3 + i]
        for q in range(npar):
            b[i, q] = -v[3 + q, 3 + i]
    dm0 = np.empty((3, npar))
    det = _solve3(a, b, dm0)
    if det == 0.0 or not np.isfinite(det):
        return STATUS_SINGULAR, nint, nsteps
    for i in range(3):
        for q in range(npar):
            dm0_out[i, q] = dm0[i, q]
    kk = (k1, k2, k3)
    dv = np.empty(NV)
    for k in range(m):
        yk = st_y[k]
        for q in range(npar):
            # total variation of parameter q at the station
            for i in range(NV):
                dv[i] = st_v[k, 3 + q, i] + (st_v[k, 0, i] * dm0[0, q]
                                             + st_v[k, 1, i] * dm0[1, q]
                                             + st_v[k, 2, i] * dm0[2, q])
            # du_c = d_c . (dm - w x m) / K_c
            a0 = dv[3] - (dv[1] * yk[14] - dv[2] * yk[13])
            a1 = dv[4] - (dv[2] * yk[12] - dv[0] * yk[14])
            a2 = dv[5] - (dv[0] * yk[13] - dv[1] * yk[12])
            for c in range(3):
                o = 3 + 3 * c
                st_du[k, c, q] = (yk[o] * a0 + yk[o + 1] * a1 + yk[o + 2] * a2) / kk[c]
    return STATUS_OK, nint, nsteps


@njit(cache=True)
def solve_batch(props, ints, pf, pm, dl, stations, m0, st_y, st_u, st_n, st_du, status,
                nint):
    """Solve B load sets of one structure: pf (B, Kp, 4), pm (B, Km, 4), dl (B, Kd, 5).

    props : (11,) L, EI1, EI2, GJ, u*(3), self-weight per length (3), relative tol
    ints : (5,) steps, max_iter, want_jac, warm, guess
        warm: every set after the first starts from the first set's solution and
        shooting Jacobian (sigma points and multi-starts are close to each other);
        guess: m0 holds trusted initial moments (else the elastica-scaled guess).
    m0 (B, 3): base moments out (in with ``guess``). Outputs have a leading B axis;
    st_u (B, M, 3) is the body-frame curvature at the stations.
    """
    npar = 4 * pf.shape[1] + 4 * pm.shape[1] + 5 * dl.shape[1]
    _solve_batch(props, ints, pf, pm, dl, stations, m0, st_y, st_u, st_n, st_du, status,
                 nint, np.empty((3, 3)), np.empty((4, max(npar, 1))),
                 np.zeros(1, dtype=np.int64))


@njit(cache=True)
def _raw_param(pf, pm, dl, q):
    """Raw parameter q of one load set in kernel column order (pf, pm, dl flattened)."""
    kp = pf.shape[0] * 4
    km = pm.shape[0] * 4
    if q < kp:
        return pf[q // 4, q % 4]
    if q < kp + km:
        return pm[(q - kp) // 4, (q - kp) % 4]
    return dl[(q - kp - km) // 5, (q - kp - km) % 5]


@njit(cache=True)
def _warm_first(pf, pm, dl, m0, a, a_first, sens, level):
    """Set 0's warm start from a previous solve (``level`` ≥ 1: its shooting Jacobian
    a_first is the first Newton matrix; ``level`` 2: also its sensitivities, rows 0..2
    of sens = d m0 / d params at the parameters in row 3, move the given base moment m0
    (that solve's) to first order: m0 += dm0/dp · (p − p_prev), so Newton starts a
    second-order distance from the solution)."""
    a[:, :] = a_first
    npar = sens.shape[1]
    if level[0] >= 2 and npar == 4 * pf.shape[0] + 4 * pm.shape[0] + 5 * dl.shape[0]:
        for q in range(npar):
            dp = _raw_param(pf, pm, dl, q) - sens[3, q]
            if dp != 0.0:
                for c in range(3):
                    m0[c] += sens[c, q] * dp


@njit(cache=True)
def _solve_batch(props, ints, pf, pm, dl, stations, m0, st_y, st_u, st_n, st_du, status,
                 nint, a_first, sens, level):
    """solve_batch with a warm start of the first set from a previous solve, in and
    out: with ``level`` ≥ 1 (and a trusted guess, ints[4]) see :func:`_warm_first`
    (a_first (3, 3), sens (4, P)); on return a_first is set 0's shooting Jacobian at its
    solution and, with the Jacobian computed, sens its sensitivities (``level`` 2; else
    1, or 0 when set 0 failed)."""
    L = props[0]
    k1 = props[1]
    k2 = props[2]
    k3 = props[3]
    us = props[4:7].copy()
    fsw = props[7:10].copy()
    rtol = props[10]
    nbase = ints[0]
    maxiter = ints[1]
    want_jac = ints[2] != 0
    warm = ints[3] != 0
    trust = ints[4] != 0
    a = np.empty((3, 3))
    a0 = np.empty((3, 3))
    kk = (k1, k2, k3)
    m = stations.shape[0]
    for b in range(pf.shape[0]):
        have = False
        if b == 0 and level[0] >= 1 and trust:
            _warm_first(pf[0], pm[0], dl[0], m0[0], a, a_first, sens, level)
            have = True
        elif warm and b > 0 and status[0] == STATUS_OK:
            for c in range(3):
                m0[b, c] = m0[0, c]
            a[:, :] = a0
            have = True
        elif not trust:
            initial_base_moment(L, k1, pf[b], pm[b], dl[b], fsw, m0[b])
        # shooting tolerance relative to the moment scale of the loads: the larger of
        # the straight-rod base moment, the guess and EI/L * 1e-3
        lin = np.empty(3)
        linear_base_moment(L, pf[b], pm[b], dl[b], fsw, lin)
        scale = max(np.sqrt(lin[0] ** 2 + lin[1] ** 2 + lin[2] ** 2),
                    np.sqrt(m0[b, 0] ** 2 + m0[b, 1] ** 2 + m0[b, 2] ** 2), 1e-3 * k1 / L)
        tol = rtol * scale
        st, ni, _ns = solve_one(L, k1, k2, k3, us, fsw, pf[b], pm[b], dl[b], stations,
                                nbase, m0[b], a, have, tol, maxiter, want_jac, st_y[b],
                                st_n[b], st_du[b], trust or have, sens)
        status[b] = st
        nint[b] = ni
        if b == 0:
            a0[:, :] = a
            a_first[:, :] = a
            if st != STATUS_OK:
                level[0] = 0
            elif want_jac and sens.shape[1] == 4 * pf.shape[1] + 4 * pm.shape[1] \
                    + 5 * dl.shape[1]:
                for q in range(sens.shape[1]):
                    sens[3, q] = _raw_param(pf[0], pm[0], dl[0], q)
                level[0] = 2
            else:
                level[0] = 1
        for k in range(m):
            for c in range(3):
                o = 3 + 3 * c
                st_u[b, k, c] = us[c] + (st_y[b, k, o] * st_y[b, k, 12]
                                         + st_y[b, k, o + 1] * st_y[b, k, 13]
                                         + st_y[b, k, o + 2] * st_y[b, k, 14]) / kk[c]


@njit(cache=True)
def _mirror_of(theta, b):
    """Index j in [1, b) with theta_j - theta_0 = -(theta_b - theta_0) (a sigma point's
    mirror image about the mean), 0 when theta_b equals theta_0, else -1."""
    n = theta.shape[1]
    big = 0.0
    for c in range(n):
        big = max(big, abs(theta[b, c] - theta[0, c]))
    if big == 0.0:
        return 0
    for j in range(1, b):
        ok = True
        for c in range(n):
            if abs((theta[j, c] - theta[0, c]) + (theta[b, c] - theta[0, c])) > 1e-12 * big:
                ok = False
                break
        if ok:
            return j
    return -1


@njit(cache=True)
def solve_sigma_batch(props, ints, pf, pm, dl, theta, stations, m0, tol_abs, st_y, st_u,
                      st_n, status, nint):
    """See _solve_sigma_batch (without a first Newton matrix)."""
    _solve_sigma_batch(props, ints, pf, pm, dl, theta, stations, m0, tol_abs, st_y, st_u,
                       st_n, status, nint, np.empty((3, 3)), np.empty((4, 1)),
                       np.zeros(1, dtype=np.int64))


@njit(cache=True)
def _solve_sigma_batch(props, ints, pf, pm, dl, theta, stations, m0, tol_abs, st_y, st_u,
                       st_n, status, nint, a_first, sens, level):
    """Solve the sigma points of an unscented transform: set 0 is the mean.

    Set 0 is solved as :func:`solve_batch` solves a set (from m0[0] when ints[4],
    to the relative tolerance props[10]). Every later set b starts from the mean's
    shooting Jacobian and a predicted base moment, and iterates to the tolerance
    max(rtol * scale, tol_abs) on the tip moment (N·m):

    * theta_b == theta_0 (a rate direction of the state): the mean's solution is
      copied, no integration;
    * theta_b - theta_0 == -(theta_j - theta_0) for an earlier set j (the mirror of a
      sigma point): m0_b = 2 m0_0 - m0_j, the second-order accurate reflection
      (m0(theta) is smooth, so the odd terms cancel and the error is O(|dtheta|^2));
    * otherwise m0_0 (the first integration gives the chord step).

    A set whose iteration fails falls back to solve_one's load continuation; its
    status is reported as by solve_batch. theta (B, n) are the load parameters that
    define the mirror relation (any smooth parameterisation of the raw loads).
    Outputs as solve_batch's (no Jacobian).
    """
    L = props[0]
    k1 = props[1]
    k2 = props[2]
    k3 = props[3]
    us = props[4:7].copy()
    fsw = props[7:10].copy()
    rtol = props[10]
    nbase = ints[0]
    maxiter = ints[1]
    trust = ints[4] != 0
    no = ints[2] != ints[2]  # runtime-typed False (see _newton)
    a = np.empty((3, 3))
    a0 = np.empty((3, 3))
    kk = (k1, k2, k3)
    m = stations.shape[0]
    dummy_du = np.empty((m, 3, 1))
    lin = np.empty(3)
    for b in range(pf.shape[0]):
        have = False
        if b == 0:
            if not trust:
                initial_base_moment(L, k1, pf[b], pm[b], dl[b], fsw, m0[b])
            elif level[0] >= 1:
                _warm_first(pf[0], pm[0], dl[0], m0[0], a, a_first, sens, level)
                have = True
        elif status[0] == STATUS_OK:
            j = _mirror_of(theta, b)
            if j == 0:
                # the mean's load: its solution
                for c in range(3):
                    m0[b, c] = m0[0, c]
                st_y[b, :, :] = st_y[0]
                st_n[b, :, :] = st_n[0]
                st_u[b, :, :] = st_u[0]
                status[b] = STATUS_OK
                nint[b] = 0
                continue
            if j > 0 and status[j] == STATUS_OK:
                for c in range(3):
                    m0[b, c] = 2.0 * m0[0, c] - m0[j, c]
            else:
                for c in range(3):
                    m0[b, c] = m0[0, c]
            a[:, :] = a0
            have = True
        else:
            initial_base_moment(L, k1, pf[b], pm[b], dl[b], fsw, m0[b])
        linear_base_moment(L, pf[b], pm[b], dl[b], fsw, lin)
        scale = max(np.sqrt(lin[0] ** 2 + lin[1] ** 2 + lin[2] ** 2),
                    np.sqrt(m0[b, 0] ** 2 + m0[b, 1] ** 2 + m0[b, 2] ** 2), 1e-3 * k1 / L)
        tol = rtol * scale
        if b > 0:
            tol = max(tol, tol_abs)
        st, ni, _ns = solve_one(L, k1, k2, k3, us, fsw, pf[b], pm[b], dl[b], stations,
                                nbase, m0[b], a, have, tol, maxiter, no, st_y[b],
                                st_n[b], dummy_du, trust or have, sens)
        status[b] = st
        nint[b] = ni
        if b == 0:
            a0[:, :] = a
            a_first[:, :] = a
            level[0] = 1 if st == STATUS_OK else 0  # no sensitivities computed
        for k in range(m):
            for c in range(3):
                o = 3 + 3 * c
                st_u[b, k, c] = us[c] + (st_y[b, k, o] * st_y[b, k, 12]
                                         + st_y[b, k, o + 1] * st_y[b, k, 13]
                                         + st_y[b, k, o + 2] * st_y[b, k, 14]) / kk[c]


# ----------------------------------------------------------------- fused evaluations
# A load model of point loads only (the common case) maps θ to the raw point-force
# array by selection: raw column r of load i (r = 4 i + c, c = s, fx, fy, fz) is θ
# column src[r] (-1: zero, e.g. fz of a load without an axial component), the location
# clipped to [0, L] (derivative 0 outside). These functions do that map, the solve and
# the measurement rows in one compiled call (fbgfilter.model.MeasurementModel.evaluate
# and evaluate_sigma_points use them), so the Python work per evaluation is one call.

@njit(cache=True)
def _point_forces(theta, src, L):
    """Raw point-force array (B, Kp, 4) of θ (B, n) and the location masks (B, Kp)
    (1 inside [0, L], 0 where the location was clipped)."""
    nb = theta.shape[0]
    kp = src.shape[0] // 4
    pf = np.zeros((nb, kp, 4))
    inside = np.ones((nb, kp))
    for b in range(nb):
        for i in range(kp):
            s = theta[b, src[4 * i]]
            if s < 0.0:
                pf[b, i, 0] = 0.0
                inside[b, i] = 0.0
            elif s > L:
                pf[b, i, 0] = L
                inside[b, i] = 0.0
            else:
                pf[b, i, 0] = s
            for c in range(1, 4):
                j = src[4 * i + c]
                if j >= 0:
                    pf[b, i, c] = theta[b, j]
    return pf, inside


@njit(cache=True)
def _inputs_finite(theta, m0, guess):
    """0, or the status of a non-finite θ or (with a guess) base moment."""
    for b in range(theta.shape[0]):
        for c in range(theta.shape[1]):
            if not np.isfinite(theta[b, c]):
                return STATUS_THETA_NONFINITE
    if guess:
        for b in range(m0.shape[0]):
            for c in range(3):
                if not np.isfinite(m0[b, c]):
                    return STATUS_MOMENT_NONFINITE
    return STATUS_OK


@njit(cache=True)
def _worst(status):
    """The first set's failing status, or STATUS_OK."""
    for b in range(status.shape[0]):
        if status[b] != STATUS_OK:
            return status[b]
    return STATUS_OK


@njit(cache=True)
def _point_load_buffers(nb, m):
    """The kernel's empty moment and distributed-load arrays of a point-load model and
    its station outputs (state, curvature, internal force) for nb sets at m stations."""
    return (np.zeros((nb, 0, 4)), np.zeros((nb, 0, 5)), np.empty((nb, m, 15)),
            np.empty((nb, m, 3)), np.empty((nb, m, 3)))


@njit(cache=True)
def _bending_rows(st_u):
    """The (u1, u2) part of the station curvatures (B, M, 3) as a C array (B, M, 2)."""
    nb, m = st_u.shape[0], st_u.shape[1]
    curv = np.empty((nb, m, 2))
    for b in range(nb):
        for k in range(m):
            curv[b, k, 0] = st_u[b, k, 0]
            curv[b, k, 1] = st_u[b, k, 1]
    return curv


@njit(cache=True)
def evaluate_point_loads(props, ints, theta, src, n_theta, stations, m0, status, nint,
                         a_first, sens, level):
    """Curvature (u1, u2) at the stations for θ (B, ·) of a point-load model.

    props, ints, m0, status, nint as for solve_batch (ints[2] selects the Jacobian);
    a_first, sens, level as for _solve_batch. Returns curv (B, M, 2), dcurv and the
    first failing status (STATUS_OK when every
    set converged; STATUS_THETA_NONFINITE / STATUS_MOMENT_NONFINITE for non-finite
    input, nothing solved). With the Jacobian, dcurv (B, M, 2, n_theta) = d(u1, u2) / dθ
    (columns of θ not referenced by src are zero); else an empty (B, M, 2, 0).
    """
    nb = theta.shape[0]
    m = stations.shape[0]
    npar = src.shape[0]
    want_jac = ints[2] != 0
    bad = _inputs_finite(theta, m0, ints[4] != 0)
    if bad != STATUS_OK:
        return np.zeros((nb, m, 2)), np.zeros((nb, m, 2, 0)), bad
    pf, inside = _point_forces(theta, src, props[0])
    pm, dl, st_y, st_u, st_n = _point_load_buffers(nb, m)
    st_du = np.empty((nb, m, 3, npar if want_jac else 1))
    _solve_batch(props, ints, pf, pm, dl, stations, m0, st_y, st_u, st_n, st_du, status,
                 nint, a_first, sens, level)
    curv = _bending_rows(st_u)
    worst = _worst(status)
    if not want_jac or worst != STATUS_OK:
        return curv, np.zeros((nb, m, 2, 0)), worst
    dcurv = np.zeros((nb, m, 2, n_theta))
    for b in range(nb):
        for r in range(npar):
            j = src[r]
            if j < 0:
                continue
            w = inside[b, r // 4] if r % 4 == 0 else 1.0
            if w == 0.0:
                continue
            for k in range(m):
                dcurv[b, k, 0, j] += w * st_du[b, k, 0, r]
                dcurv[b, k, 1, j] += w * st_du[b, k, 1, r]
    return curv, dcurv, worst


@njit(cache=True)
def sigma_point_loads(props, ints, theta, src, stations, m0, tol_abs, status, nint,
                      a_first, sens, level):
    """solve_sigma_batch for the sigma points θ (B, n) of a point-load model (set 0 the
    mean; θ holds the load parameters only; a_first, sens, level as for _solve_batch).
    Returns curv (B, M, 2) and the first failing status (as evaluate_point_loads)."""
    nb = theta.shape[0]
    m = stations.shape[0]
    bad = _inputs_finite(theta, m0[:1], ints[4] != 0)
    if bad != STATUS_OK:
        return np.zeros((nb, m, 2)), bad
    pf, _inside = _point_forces(theta, src, props[0])
    pm, dl, st_y, st_u, st_n = _point_load_buffers(nb, m)
    _solve_sigma_batch(props, ints, pf, pm, dl, theta, stations, m0, tol_abs, st_y, st_u,
                       st_n, status, nint, a_first, sens, level)
    curv = _bending_rows(st_u)
    return curv, _worst(status)
