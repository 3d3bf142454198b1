"""Hertz normal contact: semi-axes of the contact ellipse from the principal curvatures.

Theory (K. L. Johnson, "Contact Mechanics", CUP 1985, section 4.2; Knothe & Stichel ch. 4):
with the relative curvatures A = (k_wx + k_rx)/2 along the rolling direction x and
B = (k_wy + k_ry)/2 across it (wheel and rail principal axes aligned, as for a wheelset
running without large yaw), the ellipse with semi-axes p >= q and eccentricity
e^2 = 1 - (q/p)^2 obeys

    (larger curvature)/(smaller curvature) = ((p/q)^2 E(e) - K(e)) / (K(e) - E(e))
    p^3 = 3 N (K(e) - E(e)) / (2 pi E* e^2 * smaller curvature)

where K, E are the complete elliptic integrals (scipy.special.ellipk/ellipe take m = e^2) and
E* = E / (2 (1 - nu^2)) for wheel and rail of the same steel. The semi-axis p lies along the
direction of the smaller relative curvature. Curvatures are positive when convex (centre of
curvature inside the body); a concave wheel throat has a negative transverse curvature.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq
from scipy.special import ellipe, ellipk

#: Steel, Young's modulus (Pa) and Poisson's ratio (Knothe & Stichel; typical rail steel).
YOUNG_MODULUS_STEEL = 2.1e11
POISSON_STEEL = 0.28
#: Shear modulus G = E / (2 (1 + nu)) = 8.2e10 Pa for the values above.
SHEAR_MODULUS_STEEL = YOUNG_MODULUS_STEEL / (2.0 * (1.0 + POISSON_STEEL))


def _curvature_ratio(g: float) -> float:
    """(larger/smaller) relative curvature for axis ratio g = q/p in (0, 1)."""
    m = 1.0 - g * g
    k, e = ellipk(m), ellipe(m)
    return (e / (g * g) - k) / (k - e)


def _axis_ratio(ratio: float) -> float:
    """Inverse of _curvature_ratio: q/p for a curvature ratio >= 1."""
    if ratio <= 1.0 + 1e-10:
        return 1.0
    # ratio grows like ~ (p/q)^1.5 ... bracket the root generously.
    return brentq(lambda g: _curvature_ratio(g) - ratio, 1e-6, 1.0 - 1e-12, xtol=1e-14, rtol=1e-13)


def _check_elastic(young_modulus: float, poisson: float) -> None:
    if not (young_modulus > 0.0):
        raise ValueError(f"young_modulus={young_modulus!r}: must be > 0 (Pa)")
    if not (0.0 <= poisson < 0.5):
        raise ValueError(f"poisson={poisson!r}: must be within 0 <= poisson < 0.5")


def hertz_coefficients(
    curv_x_sum: float,
    curv_y_sum: float,
    young_modulus: float = YOUNG_MODULUS_STEEL,
    poisson: float = POISSON_STEEL,
) -> tuple[float, float]:
    """(a, b) / N^(1/3): Hertz semi-axes per cube root of the normal load, m N^-1/3.

    curv_x_sum: k_wheel_x + k_rail_x, sum of the principal curvatures along the rolling
    direction, 1/m (wheel: 1/(rolling radius * cos(contact angle)) to first order; rail: 0).
    curv_y_sum: k_wheel_y + k_rail_y across it, 1/m (rail head 1/R_rail, wheel tread 1/R_wheel,
    negative when the wheel is concave). Both must be > 0.
    """
    if not (math.isfinite(curv_x_sum) and curv_x_sum > 0.0):
        raise ValueError(f"curv_x_sum={curv_x_sum!r}: must be a finite curvature sum > 0 (1/m)")
    if not (math.isfinite(curv_y_sum) and curv_y_sum > 0.0):
        raise ValueError(f"curv_y_sum={curv_y_sum!r}: must be a finite curvature sum > 0 (1/m)")
    _check_elastic(young_modulus, poisson)
    A = 0.5 * curv_x_sum
    B = 0.5 * curv_y_sum
    e_star = young_modulus / (2.0 * (1.0 - poisson * poisson))
    small, large = min(A, B), max(A, B)
    g = _axis_ratio(large / small)
    if g >= 1.0 - 1e-9:
        # Circle: p^3 = 3 N R / (4 E*), R = 1/(A + B).
        p = (3.0 / (4.0 * e_star * (A + B))) ** (1.0 / 3.0)
    else:
        m = 1.0 - g * g
        p = (3.0 * (ellipk(m) - ellipe(m)) / (2.0 * math.pi * e_star * m * small)) ** (1.0 / 3.0)
    q = g * p
    # p lies along the smaller curvature.
    return (p, q) if A <= B else (q, p)


def hertz_semi_axes(
    curv_x_sum: float,
    curv_y_sum: float,
    normal_load: float,
    young_modulus: float = YOUNG_MODULUS_STEEL,
    poisson: float = POISSON_STEEL,
) -> tuple[float, float]:
    """Hertz semi-axes (a longitudinal, b lateral) in m for a normal load in N (>= 0).

    See hertz_coefficients for the curvature arguments. The maximum pressure is
    p0 = 3 N / (2 pi a b).
    """
    normal_load = float(normal_load)
    if not (math.isfinite(normal_load) and normal_load >= 0.0):
        raise ValueError(f"normal_load={normal_load!r}: must be a finite load >= 0 (N)")
    ca, cb = hertz_coefficients(curv_x_sum, curv_y_sum, young_modulus, poisson)
    s = normal_load ** (1.0 / 3.0)
    return ca * s, cb * s


def hertz_coefficients_array(
    curv_x_sum: np.ndarray,
    curv_y_sum: np.ndarray,
    young_modulus: float = YOUNG_MODULUS_STEEL,
    poisson: float = POISSON_STEEL,
) -> tuple[np.ndarray, np.ndarray]:
    """hertz_coefficients for arrays of curvature sums (same shapes; each element > 0), solved
    for all elements at once: the axis ratio by ``scipy.optimize.newton`` on an array (secant
    steps in log(q/p), where the curvature ratio is nearly a power law, ~ (p/q)^1.5). Agrees
    with the scalar solver within 1e-12 relative for curvature ratios 1.001 to 1e4 (1e-9 near
    a circle, where q/p is ill-conditioned). Used when building contact tables."""
    cx = np.asarray(curv_x_sum, dtype=float)
    cy = np.asarray(curv_y_sum, dtype=float)
    if cx.shape != cy.shape:
        raise ValueError(f"curv_x_sum {cx.shape} and curv_y_sum {cy.shape} must have one shape")
    for name, c in (("curv_x_sum", cx), ("curv_y_sum", cy)):
        bad = ~(np.isfinite(c) & (c > 0.0))
        if np.any(bad):
            raise ValueError(f"{name}={c[bad].flat[0]!r}: must be a finite curvature sum > 0 (1/m)")
    _check_elastic(young_modulus, poisson)
    from scipy.optimize import newton

    A, B = 0.5 * cx, 0.5 * cy
    e_star = young_modulus / (2.0 * (1.0 - poisson * poisson))
    small, large = np.minimum(A, B), np.maximum(A, B)
    ratio = large / small
    g = np.ones(ratio.shape)
    ell = ratio > 1.0 + 1e-10
    if np.any(ell):
        log_r = np.log(ratio[ell])

        def residual(u: np.ndarray) -> np.ndarray:
            gg = np.exp(u)
            m = 1.0 - gg * gg
            k, e = ellipk(m), ellipe(m)
            return np.log((e / (gg * gg) - k) / (k - e)) - log_r

        g[ell] = np.exp(newton(residual, -2.0 / 3.0 * log_r, tol=1e-13, maxiter=100))
    circle = g >= 1.0 - 1e-9
    m = 1.0 - g * g
    with np.errstate(divide="ignore", invalid="ignore"):
        p_ell = (3.0 * (ellipk(m) - ellipe(m)) / (2.0 * math.pi * e_star * m * small)) ** (1 / 3)
    p_circ = (3.0 / (4.0 * e_star * (A + B))) ** (1.0 / 3.0)
    p = np.where(circle, p_circ, p_ell)
    q = g * p
    # p lies along the smaller curvature.
    return np.where(A <= B, p, q), np.where(A <= B, q, p)
