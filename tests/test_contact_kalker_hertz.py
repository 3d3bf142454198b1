"""Kalker coefficients (table points and interpolation) and Hertz semi-axes."""

import math

import numpy as np
import pytest

from fcirw_gym.contact import (
    KALKER_A_OVER_B,
    KALKER_POISSON,
    KALKER_TABLE,
    hertz_coefficients,
    hertz_semi_axes,
    kalker_coefficients,
)

# Values printed in Kalker (1990) Table E3 / Knothe & Stichel / Iwnicki: (a/b, nu) -> C11..C33.
PRINTED = {
    (0.1, 0.0): (2.51, 2.51, 0.334, 6.42),
    (0.3, 0.25): (3.44, 2.75, 0.715, 2.96),
    (0.6, 0.5): (4.91, 3.31, 1.18, 1.86),
    (1.0, 0.25): (4.12, 3.67, 1.47, 1.19),
    (1.0 / 0.5, 0.0): (4.37, 4.37, 2.35, 0.958),
    (1.0 / 0.3, 0.25): (6.34, 6.40, 4.32, 0.674),
    (1.0 / 0.1, 0.5): (12.9, 16.0, 18.0, 0.228),
}


# Kalker's table (Kalker 1967; Knothe & Stichel, Rail Vehicle Dynamics, Table 4.x; Iwnicki,
# Handbook, ch. 7), nu = 0.25, typed in: a/b -> (C11, C22, C23, C33).
PUBLISHED_NU_025 = {
    0.1: (3.31, 2.52, 0.473, 8.28),
    0.2: (3.37, 2.63, 0.603, 4.27),
    0.5: (3.62, 3.01, 0.929, 1.93),
    0.8: (3.91, 3.41, 1.25, 1.37),
    1.0: (4.12, 3.67, 1.47, 1.19),
}


@pytest.mark.parametrize(("ab", "expected"), list(PUBLISHED_NU_025.items()))
def test_kalker_equals_published_values_nu_025(ab, expected):
    """The coefficients at nu = 0.25 (the steel wheel and rail's ~0.28 is nearest this column)
    equal Kalker's published three-figure values to half a unit of the last printed digit."""
    got = kalker_coefficients(ab, 0.25)
    for g, e in zip(got, expected, strict=True):
        last = 10.0 ** (math.floor(math.log10(e)) - 2)  # unit of the third significant figure
        assert abs(g - e) <= 0.5 * last + 1e-12, (ab, got, expected)


@pytest.mark.parametrize(("key", "expected"), list(PRINTED.items()))
def test_kalker_equals_printed_table(key, expected):
    got = kalker_coefficients(*key)
    # exact at table points (floating point only)
    assert np.allclose(got, expected, rtol=1e-12, atol=1e-12)


def test_kalker_every_table_point():
    """Internal consistency only (the function returns its own table's nodes); the values
    themselves are checked against the published ones above."""
    for i, ab in enumerate(KALKER_A_OVER_B):
        for j, nu in enumerate(KALKER_POISSON):
            assert np.allclose(kalker_coefficients(ab, nu), KALKER_TABLE[:, i, j], rtol=1e-12)


def test_kalker_interpolation_between_points_and_clamped():
    lo, hi = np.array(kalker_coefficients(0.4, 0.25)), np.array(kalker_coefficients(0.5, 0.25))
    mid = np.array(kalker_coefficients(math.sqrt(0.2), 0.25))  # log-midpoint of 0.4 and 0.5
    assert np.allclose(mid, 0.5 * (lo + hi), rtol=1e-12)
    assert kalker_coefficients(0.01, 0.25) == kalker_coefficients(0.1, 0.25)
    assert kalker_coefficients(100.0, 0.25) == kalker_coefficients(10.0, 0.25)
    # Poisson between columns: between the column values for monotone rows (C11 rises with nu)
    c = kalker_coefficients(1.0, 0.28)
    assert 4.12 < c[0] < 5.20


@pytest.mark.parametrize(
    ("ab", "nu", "name"),
    [
        (0.0, 0.25, "a_over_b"),
        (-1, 0.25, "a_over_b"),
        (1.0, 0.6, "poisson"),
        (math.nan, 0.2, "a_over_b"),
    ],
)
def test_kalker_bad_input(ab, nu, name):
    with pytest.raises(ValueError, match=name):
        kalker_coefficients(ab, nu)


E, NU = 2.1e11, 0.28
E_STAR = E / (2 * (1 - NU**2))


def test_hertz_circle_matches_closed_form():
    # Sphere of R = 0.5 m on a plane: a^3 = 3 N R / (4 E*), to 1e-9 relative.
    a, b = hertz_semi_axes(2.0, 2.0, 1.0e5, E, NU)
    ref = (3 * 1.0e5 * 0.5 / (4 * E_STAR)) ** (1 / 3)
    assert a == pytest.approx(ref, rel=1e-9) and b == pytest.approx(ref, rel=1e-9)


def test_hertz_ellipse_pressure_and_limits():
    # Wheel r = 0.46 m on a R300 rail crown, 75 kN: about 6.5 x 4.9 mm, p0 ~ 1.1 GPa
    # (Knothe & Stichel / Johnson order of magnitude).
    a, b = hertz_semi_axes(1 / 0.46, 1 / 0.3, 75e3, E, NU)
    assert 6.0e-3 < a < 7.0e-3 and 4.5e-3 < b < 5.3e-3
    p0 = 3 * 75e3 / (2 * math.pi * a * b)
    assert 0.9e9 < p0 < 1.3e9
    # swapping curvatures swaps the axes; continuity towards a circle (1e-4 relative)
    b2, a2 = hertz_semi_axes(1 / 0.3, 1 / 0.46, 75e3, E, NU)
    assert (a2, b2) == pytest.approx((a, b), rel=1e-12)
    c1 = hertz_coefficients(2.0, 2.0 * (1 + 1e-6))
    c0 = hertz_coefficients(2.0, 2.0)
    assert c1 == pytest.approx(c0, rel=1e-4)
    # load scaling N^(1/3)
    a8, _ = hertz_semi_axes(1 / 0.46, 1 / 0.3, 8 * 75e3, E, NU)
    assert a8 == pytest.approx(2 * a, rel=1e-12)


@pytest.mark.parametrize(
    ("args", "name"),
    [
        ((1.0, 1.0, -5.0), "normal_load"),
        ((0.0, 1.0, 5.0), "curv_x_sum"),
        ((1.0, -1.0, 5.0), "curv_y_sum"),
        ((1.0, 1.0, math.nan), "normal_load"),
    ],
)
def test_hertz_bad_input(args, name):
    with pytest.raises(ValueError, match=name):
        hertz_semi_axes(*args)


def test_array_hertz_coefficients_match_the_scalar_solver():
    """The tables' vectorised solve (scipy.optimize.newton on an array) against the scalar
    brentq one: 1e-12 relative over wheel-rail curvature ratios 1.001-1e4 (both axis orders,
    a circle, and near-circles to 1e-9, where q/p is ill-conditioned)."""

    from fcirw_gym.contact.hertz import hertz_coefficients_array

    rng = np.random.default_rng(7)
    ratio = np.exp(rng.uniform(np.log(1.001), np.log(1e4), 400))
    base = rng.uniform(0.5, 5.0, 400)
    cx = np.concatenate([base, base * ratio, [2.0, 2.0]])
    cy = np.concatenate([base * ratio, base, [2.0, 2.0 * (1 + 1e-6)]])
    a, b = hertz_coefficients_array(cx, cy)
    ref = np.array([hertz_coefficients(float(x), float(y)) for x, y in zip(cx, cy, strict=True)])
    np.testing.assert_allclose(a[:-1], ref[:-1, 0], rtol=1e-12)
    np.testing.assert_allclose(b[:-1], ref[:-1, 1], rtol=1e-12)
    np.testing.assert_allclose([a[-1], b[-1]], ref[-1], rtol=1e-9)
    with pytest.raises(ValueError, match="curv_y_sum"):
        hertz_coefficients_array(np.array([1.0, 2.0]), np.array([1.0, -2.0]))
