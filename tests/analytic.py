"""Closed-form reference solutions for validating the static rod solver.

Everything in this module is independent of the ``fbgfilter`` package: it only
uses numpy/scipy and textbook formulas. The rod conventions are the ones in
``docs/conventions.md``: the base is clamped at the world origin, the
undeformed rod lies along +z, arc length ``s`` runs from the base (``s = 0``)
to the tip (``s = L``), and all loads are dead loads fixed in the world frame.

Two groups of references are provided:

* **Linear (Euler–Bernoulli) cantilever.** These are small-deflection
  bending-moment/curvature distributions. The sign is the one of the body
  curvature ``u2`` for a load along world +x (bending about ``d2 = +y``). For a
  load along +y the same magnitude appears in ``u1`` with the opposite sign.
  Curvatures depend only linearly on the load, so they superpose.
* **Large-deflection planar elastica** for a cantilever with a dead tip force
  perpendicular to the undeformed axis (Bisshopp & Drucker 1945 /
  Frisch-Fay 1962). This is exact for an inextensible, unshearable rod, and the
  elliptic-integral solution is solved to machine precision. Use it to check
  the nonlinear solver.

Plus the exact circular arc of a rod under a pure end moment
(:func:`constant_curvature_arc`).

All functions are pure. Array arguments broadcast through numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq
from scipy.special import ellipe, ellipeinc, ellipj, ellipkinc, ellipkm1

__all__ = [
    "euler_bernoulli_tip_force_curvature",
    "euler_bernoulli_tip_deflection",
    "euler_bernoulli_tip_force_deflection",
    "euler_bernoulli_uniform_load_curvature",
    "euler_bernoulli_uniform_load_tip_deflection",
    "euler_bernoulli_point_load_curvature",
    "euler_bernoulli_interval_load_curvature",
    "ElasticaTipForce",
    "elastica_tip_force",
    "constant_curvature_arc",
    "inclined_point_load_curvature",
]


# ---------------------------------------------------------------------------
# Linear (Euler-Bernoulli) cantilever, clamped at s = 0, free at s = L
# ---------------------------------------------------------------------------


def euler_bernoulli_tip_force_curvature(s, F, L, EI):
    """Curvature of a linear cantilever with a transverse tip force.

    Parameters
    ----------
    s : float or array_like
        Arc length from the clamped base, in m, ``0 <= s <= L``.
    F : float
        Transverse tip force, in N (positive along world +x).
    L : float
        Rod length, in m.
    EI : float
        Bending stiffness, in N·m².

    Returns
    -------
    numpy.ndarray or float
        Curvature ``kappa(s) = F (L - s) / EI``, in 1/m. This is the body
        curvature ``u2`` for a force along +x.
    """
    s = np.asarray(s, dtype=float)
    return F * (L - s) / EI


def euler_bernoulli_tip_deflection(F, L, EI):
    """Transverse tip deflection of a linear cantilever under a tip force.

    Parameters
    ----------
    F : float
        Transverse tip force, in N.
    L : float
        Rod length, in m.
    EI : float
        Bending stiffness, in N·m².

    Returns
    -------
    float
        Tip deflection ``F L^3 / (3 EI)``, in m, in the direction of the force.
    """
    return F * L**3 / (3.0 * EI)


def euler_bernoulli_tip_force_deflection(s, F, L, EI):
    """Linear deflection profile of a cantilever under a transverse tip force.

    Parameters
    ----------
    s : float or array_like
        Arc length from the clamped base, in m, ``0 <= s <= L``.
    F : float
        Transverse tip force, in N.
    L : float
        Rod length, in m.
    EI : float
        Bending stiffness, in N·m².

    Returns
    -------
    numpy.ndarray or float
        Transverse deflection ``w(s) = F s^2 (3 L - s) / (6 EI)``, in m. This
        is the double integral of
        :func:`euler_bernoulli_tip_force_curvature` with ``w(0) = w'(0) = 0``.
        It equals :func:`euler_bernoulli_tip_deflection` at ``s = L``.
    """
    s = np.asarray(s, dtype=float)
    return F * s**2 * (3.0 * L - s) / (6.0 * EI)


def euler_bernoulli_uniform_load_curvature(s, q, L, EI):
    """Curvature of a linear cantilever under a uniform load on ``[0, L]``.

    Parameters
    ----------
    s : float or array_like
        Arc length from the clamped base, in m, ``0 <= s <= L``.
    q : float
        Transverse force per unit length, in N/m.
    L : float
        Rod length, in m.
    EI : float
        Bending stiffness, in N·m².

    Returns
    -------
    numpy.ndarray or float
        Curvature ``kappa(s) = q (L - s)^2 / (2 EI)``, in 1/m.
    """
    s = np.asarray(s, dtype=float)
    return q * (L - s) ** 2 / (2.0 * EI)


def euler_bernoulli_uniform_load_tip_deflection(q, L, EI):
    """Tip deflection of a linear cantilever under a uniform load on ``[0, L]``.

    Parameters
    ----------
    q : float
        Transverse force per unit length, in N/m.
    L : float
        Rod length, in m.
    EI : float
        Bending stiffness, in N·m².

    Returns
    -------
    float
        Tip deflection ``q L^4 / (8 EI)``, in m.
    """
    return q * L**4 / (8.0 * EI)


def euler_bernoulli_point_load_curvature(s, F, a, EI):
    """Curvature of a linear cantilever under a transverse point load at ``a``.

    The length of the rod does not matter: the rod beyond ``a`` carries no
    load, so its curvature is zero.

    Parameters
    ----------
    s : float or array_like
        Arc length from the clamped base, in m.
    F : float
        Transverse point force, in N.
    a : float
        Arc length where the force is applied, in m.
    EI : float
        Bending stiffness, in N·m².

    Returns
    -------
    numpy.ndarray or float
        Curvature ``F (a - s) / EI`` for ``s < a`` and ``0`` for ``s >= a``,
        in 1/m. The curvature is continuous at ``s = a``.
    """
    s = np.asarray(s, dtype=float)
    return np.where(s < a, F * (a - s) / EI, 0.0)


def euler_bernoulli_interval_load_curvature(s, q, a, b, EI):
    """Curvature of a linear cantilever under a uniform load on ``[a, b]``.

    The bending moment at ``s`` is ``∫_{max(s,a)}^{b} q (t - s) dt``, which
    gives the piecewise expression below.

    Parameters
    ----------
    s : float or array_like
        Arc length from the clamped base, in m.
    q : float
        Transverse force per unit length on ``[a, b]``, in N/m.
    a, b : float
        Start and end of the loaded interval, in m, ``a <= b``.
    EI : float
        Bending stiffness, in N·m².

    Returns
    -------
    numpy.ndarray or float
        Curvature in 1/m::

            q (b - a) ((a + b)/2 - s) / EI   for s < a
            q (b - s)^2 / (2 EI)             for a <= s < b
            0                                for s >= b

        With ``a = 0`` and ``b = L`` this is
        :func:`euler_bernoulli_uniform_load_curvature`.
    """
    if b < a:
        raise ValueError(f"need a <= b, got a={a}, b={b}")
    s = np.asarray(s, dtype=float)
    before = q * (b - a) * (0.5 * (a + b) - s) / EI
    inside = q * (b - s) ** 2 / (2.0 * EI)
    return np.where(s < a, before, np.where(s < b, inside, 0.0))


# ---------------------------------------------------------------------------
# Large-deflection elastica: cantilever with a perpendicular dead tip force
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ElasticaTipForce:
    """Exact planar elastica of a cantilever with a perpendicular tip force.

    The problem is nondimensional: ``L = 1``, ``EI = 1``, and the dead force
    ``F = alpha`` acts along +x at the tip. The rod is clamped at the origin
    along +z. For a physical rod, lengths scale with ``L``, curvatures with
    ``1/L`` and moments with ``EI/L``.

    Attributes
    ----------
    alpha : float
        Load parameter ``F L^2 / EI`` (dimensionless).
    k : float
        Elliptic modulus, ``k = sin(pi/4 + theta0/2)``, with
        ``1/sqrt(2) <= k < 1``. The scipy parameter is ``m = k**2``.
    phi1 : float
        Lower amplitude (rad), ``sin(phi1) = 1 / (k sqrt(2))``.
    tip_rotation : float
        Tip rotation ``theta0`` (rad). This is the angle between the tip
        tangent and +z, positive towards +x, i.e. a rotation about +y.
    x_tip : float
        Tip deflection along the force direction (+x), divided by ``L``.
    z_tip : float
        Tip position along the undeformed axis (+z), divided by ``L``.
    base_moment : float
        Reaction bending moment at the clamp, ``M0 L / EI = alpha * z_tip``
        (dimensionless). It is about +y, so ``M0 = F z_tip``.
    """

    alpha: float
    k: float
    phi1: float
    tip_rotation: float
    x_tip: float
    z_tip: float
    base_moment: float

    @property
    def m(self) -> float:
        """Elliptic parameter ``m = k**2`` (scipy convention)."""
        return self.k**2

    def _jacobi(self, s):
        s = np.asarray(s, dtype=float)
        if np.any((s < 0.0) | (s > 1.0)):
            raise ValueError("s must lie in [0, 1] (arc length / L)")
        sa = np.sqrt(self.alpha)
        u = ellipkinc(self.phi1, self.m) + sa * s
        sn, cn, dn, ph = ellipj(u, self.m)
        return s, sa, sn, cn, dn, ph

    def curvature(self, s):
        """Curvature ``theta'(s) = kappa(s) L`` (dimensionless).

        Parameters
        ----------
        s : float or array_like
            Arc length divided by ``L``, in ``[0, 1]``.

        Returns
        -------
        numpy.ndarray or float
            ``kappa(s) = 2 k sqrt(alpha) cn(u, m)``, which equals
            ``alpha (z_tip - z(s))``. It is the body curvature ``u2``, always
            ``>= 0``, and zero at the tip.
        """
        if self.alpha == 0.0:
            return np.zeros_like(np.asarray(s, dtype=float))
        _, sa, _, cn, _, _ = self._jacobi(s)
        return 2.0 * self.k * sa * cn

    def angle(self, s):
        """Tangent angle ``theta(s)`` from +z towards +x (rad).

        Parameters
        ----------
        s : float or array_like
            Arc length divided by ``L``, in ``[0, 1]``.

        Returns
        -------
        numpy.ndarray or float
            ``theta(s)``, with ``sin(theta) = 2 m sn^2 - 1`` and
            ``cos(theta) = 2 k sn dn``.
        """
        if self.alpha == 0.0:
            return np.zeros_like(np.asarray(s, dtype=float))
        _, _, sn, _, dn, _ = self._jacobi(s)
        return np.arctan2(2.0 * self.m * sn**2 - 1.0, 2.0 * self.k * sn * dn)

    def position(self, s):
        """Centreline position ``(x(s), z(s)) / L``.

        Parameters
        ----------
        s : float or array_like
            Arc length divided by ``L``, in ``[0, 1]``.

        Returns
        -------
        x, z : numpy.ndarray or float
            ``x = s - 2 (E(phi(s), m) - E(phi1, m)) / sqrt(alpha)`` and
            ``z = z_tip - kappa(s) / alpha``. Here ``phi(s) = am(u, m)`` and
            ``u = F(phi1, m) + sqrt(alpha) s``.
        """
        s_arr = np.asarray(s, dtype=float)
        if self.alpha == 0.0:
            return np.zeros_like(s_arr), s_arr.copy()
        s_arr, sa, _, cn, _, ph = self._jacobi(s_arr)
        x = s_arr - 2.0 * (ellipeinc(ph, self.m) - ellipeinc(self.phi1, self.m)) / sa
        z = self.z_tip - 2.0 * self.k * cn / sa
        return x, z


def _elastica_residual(theta0: float, sqrt_alpha: float) -> float:
    """``K(k) - F(phi1, k) - sqrt(alpha)`` as a function of the tip angle."""
    # k^2 = (1 + sin theta0)/2 = sin^2(pi/4 + theta0/2);
    # 1 - k^2 = sin^2(pi/4 - theta0/2), which is accurate near theta0 = pi/2.
    m = np.sin(0.25 * np.pi + 0.5 * theta0) ** 2
    p = np.sin(0.25 * np.pi - 0.5 * theta0) ** 2
    k = np.sqrt(m)
    phi1 = np.arcsin(min(1.0, 1.0 / (k * np.sqrt(2.0))))
    return float(ellipkm1(p) - ellipkinc(phi1, m) - sqrt_alpha)


def elastica_tip_force(alpha: float) -> ElasticaTipForce:
    """Large-deflection cantilever with a perpendicular dead tip force.

    The cantilever has length ``L = 1`` and bending stiffness ``EI = 1``. It is
    clamped at the origin along +z, and its tip carries a dead force
    ``F = alpha`` along +x, perpendicular to the undeformed rod. The rod is
    inextensible and unshearable.

    Parameters
    ----------
    alpha : float
        Load parameter ``alpha = F L^2 / EI`` (dimensionless),
        ``0 <= alpha <= 1e4``. The upper limit avoids float underflow of
        ``1 - k^2``.

    Returns
    -------
    ElasticaTipForce
        Tip rotation (rad), tip position ``x_tip``, ``z_tip`` (units of ``L``),
        base moment (units of ``EI/L``), the elliptic modulus, and methods for
        the curvature, angle and position along the rod.

    Notes
    -----
    Let ``theta(s)`` be the angle between the tangent and +z, positive towards
    +x. Then ``x' = sin(theta)`` and ``z' = cos(theta)``. The moment about +y
    of the tip force on the part beyond ``s`` is ``F (z_tip - z(s))``, so::

        EI theta'(s) = F (z_tip - z(s)),   EI theta'' = -F cos(theta),
        theta(0) = 0,                      theta'(L) = 0.

    The first integral is ``theta'^2 = 2 alpha (sin(theta0) - sin(theta))``,
    with the tip angle ``theta0 = theta(1)``. Substitute::

        1 + sin(theta) = 2 k^2 sin^2(phi),   k^2 = (1 + sin(theta0)) / 2,

    so that ``k = sin((pi/2 + theta0)/2)``. The amplitude runs from ``phi1``
    at the base to ``pi/2`` at the tip, with ``sin(phi1) = 1/(k sqrt 2)``.
    The arc-length element becomes
    ``ds = dphi / (sqrt(alpha) sqrt(1 - k^2 sin^2 phi))``, which gives

    * length:    ``sqrt(alpha) = K(k) - F(phi1, k)``, solved for ``theta0``
      (and hence ``k``) by :func:`scipy.optimize.brentq` with
      ``xtol = 1e-14``;
    * axial tip: ``z_tip = theta'(0) / alpha = sqrt(2 sin(theta0) / alpha)``;
    * deflection: ``x_tip = 1 - 2 (E(k) - E(phi1, k)) / sqrt(alpha)``;
    * base moment: ``M0 L / EI = alpha z_tip``.

    Along the rod, ``phi(s) = am(F(phi1, k) + sqrt(alpha) s, k)``, and the
    curvature is ``theta'(s) = 2 k sqrt(alpha) cos(phi(s))``.

    ``x_tip`` is computed as a difference of two nearly equal numbers, so for
    ``alpha -> 0`` it loses relative accuracy like ``eps / alpha``
    (about 1e-13 at ``alpha = 1e-3``).

    References
    ----------
    K. E. Bisshopp and D. C. Drucker, "Large deflection of cantilever beams",
    Quarterly of Applied Mathematics 3 (1945) 272-275.
    R. Frisch-Fay, *Flexible Bars*, Butterworths, 1962.
    """
    alpha = float(alpha)
    if not np.isfinite(alpha) or alpha < 0.0:
        raise ValueError(f"alpha must be a finite number >= 0, got {alpha}")
    if alpha > 1e4:
        raise ValueError(f"alpha={alpha} too large for double precision (max 1e4)")
    if alpha == 0.0:
        k = 1.0 / np.sqrt(2.0)
        return ElasticaTipForce(0.0, k, 0.5 * np.pi, 0.0, 0.0, 1.0, 0.0)

    sa = np.sqrt(alpha)
    lo = 0.0  # residual(0) = K(1/sqrt2) - F(pi/2, .) - sqrt(alpha) = -sqrt(alpha) < 0
    # The residual -> +inf as theta0 -> pi/2 (K diverges logarithmically).
    gap = 1e-2
    while _elastica_residual(0.5 * np.pi - gap, sa) <= 0.0:
        gap *= 1e-2
        if gap < 1e-300:  # pragma: no cover - excluded by the alpha limit
            raise RuntimeError("could not bracket the elastica root")
    hi = 0.5 * np.pi - gap
    theta0 = brentq(_elastica_residual, lo, hi, args=(sa,), xtol=1e-14,
                    rtol=4 * np.finfo(float).eps, maxiter=500)

    m = np.sin(0.25 * np.pi + 0.5 * theta0) ** 2
    k = np.sqrt(m)
    phi1 = float(np.arcsin(min(1.0, 1.0 / (k * np.sqrt(2.0)))))
    z_tip = float(np.sqrt(2.0 * np.sin(theta0) / alpha))
    x_tip = float(1.0 - 2.0 * (ellipe(m) - ellipeinc(phi1, m)) / sa)
    return ElasticaTipForce(
        alpha=alpha,
        k=float(k),
        phi1=phi1,
        tip_rotation=float(theta0),
        x_tip=x_tip,
        z_tip=z_tip,
        base_moment=float(alpha * z_tip),
    )


# ---------------------------------------------------------------------------
# Pure end moment: circular arc
# ---------------------------------------------------------------------------


def constant_curvature_arc(kappa, s):
    """Position on a circular arc in the x–z plane (pure end moment).

    The arc starts at the origin with tangent +z and bends towards +x for
    ``kappa > 0``. This is a rotation about +y, i.e. body curvature
    ``u2 = kappa``. A rod with a tip moment ``M e_y`` has ``kappa = M / EI``.

    Parameters
    ----------
    kappa : float or array_like
        Curvature, in 1/m (may be zero or negative).
    s : float or array_like
        Arc length from the base, in m.

    Returns
    -------
    x, z : numpy.ndarray or float
        ``x = (1 - cos(kappa s)) / kappa = 2 sin^2(kappa s / 2) / kappa`` and
        ``z = sin(kappa s) / kappa``, in m. The half-angle form keeps full
        accuracy for small ``kappa s``, and the ``kappa -> 0`` limit
        ``(0, s)`` is exact.
    """
    kappa = np.asarray(kappa, dtype=float)
    s = np.asarray(s, dtype=float)
    # x = s * (kappa s / 2) * sinc(kappa s / 2)^2 ... written with numpy's
    # normalised sinc: sinc(t) = sin(pi t)/(pi t).
    half = 0.5 * kappa * s
    sinc_half = np.sinc(half / np.pi)
    x = s * half * sinc_half**2
    z = s * np.sinc(kappa * s / np.pi)
    return x, z


# ---------------------------------------------------------------------------
# Large-deflection planar elastica: an inclined dead point load, scipy shooting
# ---------------------------------------------------------------------------


def inclined_point_load_curvature(s, a, fx, fz, EI):
    """Curvature of a cantilever under an inclined dead point load, by shooting.

    The rod (clamped at the origin along +z, inextensible and unshearable, bending
    stiffness ``EI``) carries a dead force ``(fx, 0, fz)`` at arc length ``a``. Beyond
    ``a`` it is unloaded and straight. With ``theta(s)`` the tangent angle from +z
    towards +x, the moment about +y of the load on the part beyond ``s < a`` is
    ``EI theta' = (z_a - z) fx - (x_a - x) fz``, so::

        EI theta'' = -fx cos(theta) + fz sin(theta),  theta(0) = 0,  theta'(a) = 0.

    The base curvature ``theta'(0)`` is the first root (smallest, on the stable branch
    where the rod bends towards the force without turning back) of ``theta'(a)`` found
    on a grid and refined with :func:`scipy.optimize.brentq`; the initial-value problem
    is solved by :func:`scipy.integrate.solve_ivp` (DOP853, rtol 1e-12).

    Parameters
    ----------
    s : array_like
        Arc lengths, m (``0 <= s``).
    a : float
        Arc length of the load, m (> 0).
    fx, fz : float
        Force components, N (fz < 0 pushes along the rod towards the base).
    EI : float
        Bending stiffness, N m².

    Returns
    -------
    numpy.ndarray
        ``theta'(s)``, 1/m: the body curvature ``u2`` (``u1 = 0``), zero beyond ``a``.
    """
    s = np.asarray(s, dtype=float)

    def rhs(_s, y):
        th, k = y
        return [k, (-fx * np.cos(th) + fz * np.sin(th)) / EI]

    def shoot(k0, dense=False):
        return solve_ivp(rhs, (0.0, a), [0.0, k0], method="DOP853", rtol=1e-12,
                         atol=1e-14, dense_output=dense)

    kmax = 3.0 * np.hypot(fx, fz) * a / EI
    grid = np.linspace(0.0, kmax, 31) * np.sign(fx or 1.0)
    res = np.array([shoot(k).y[1, -1] for k in grid])
    i = int(np.flatnonzero(np.sign(res[:-1]) != np.sign(res[1:]))[0])
    lo, hi = sorted((grid[i], grid[i + 1]))
    k0 = brentq(lambda k: shoot(k).y[1, -1], lo, hi, xtol=1e-15 * kmax, rtol=1e-15)
    sol = shoot(k0, dense=True)
    inside = s <= a
    out = np.zeros_like(s)
    out[inside] = sol.sol(s[inside])[1]
    return out
