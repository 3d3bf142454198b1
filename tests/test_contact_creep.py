"""Creep force laws: linear limit, saturation, mutual agreement, conventions, validation."""

import math

import numpy as np
import pytest
from numba import njit

from fcirw_gym.contact import (
    FASTSIM_DEFAULT_GRID,
    LAW_FASTSIM,
    LAW_IDS,
    LAW_LINEAR,
    creep_force_ks,
    creep_force_nb,
    creep_forces,
    kalker_coefficients,
    polach_spin_factor,
)

A, B, Q, MU, G = 6.0e-3, 4.0e-3, 80e3, 0.3, 8.0e10
K = kalker_coefficients(A / B, 0.28)


def f(law, xx, xy, sp, **kw):
    return np.array(creep_forces(law, xx, xy, sp, A, B, Q, MU, G, kalker=K, **kw))


def test_linear_matches_kalker_formula():
    c = math.sqrt(A * B)
    c11, c22, c23, c33 = K
    tx, ty, mz = f("linear", 1e-4, 2e-4, 0.05)
    assert tx == pytest.approx(-G * c * c * c11 * 1e-4, rel=1e-14)
    assert ty == pytest.approx(-G * c * c * (c22 * 2e-4 + c * c23 * 0.05), rel=1e-14)
    assert mz == pytest.approx(-G * c**3 * (-c23 * 2e-4 + c * c33 * 0.05), rel=1e-14)


@pytest.mark.parametrize("law", ["shen_hedrick_elkins", "polach", "fastsim"])
def test_small_creepage_slope_equals_linear(law):
    eps = 1e-7  # |T| ~ 1e-3 mu N: deep in the linear range
    lin_x = f("linear", eps, 0, 0)[0]
    lin_y = f("linear", 0, eps, 0)[1]
    # Tx and the xi_y part of Ty: 1e-3 relative (FASTSIM is exact by construction of its
    # strip widths; SHE and Polach deviate by O(|T|/(mu N)) ~ 1e-3 from saturation).
    assert f(law, eps, 0, 0)[0] == pytest.approx(lin_x, rel=2e-3)
    assert f(law, 0, eps, 0)[1] == pytest.approx(lin_y, rel=2e-3)
    # spin part of Ty: 3 % (FASTSIM: discretisation of the quadratic x-profile of the spin slip)
    sp = 1e-4
    assert f(law, 0, 0, sp)[1] == pytest.approx(f("linear", 0, 0, sp)[1], rel=3e-2)


def test_fastsim_slope_converges_with_grid():
    sp = 1e-4
    lin = f("linear", 0, 0, sp)[1]
    e10 = abs(f("fastsim", 0, 0, sp, fastsim_grid=(10, 10))[1] / lin - 1)
    e40 = abs(f("fastsim", 0, 0, sp, fastsim_grid=(40, 40))[1] / lin - 1)
    assert e40 < e10 and e40 < 2e-3


@pytest.mark.parametrize("law", ["shen_hedrick_elkins", "polach", "fastsim"])
@pytest.mark.parametrize("direction", [(1, 0), (0, 1), (0.6, -0.8)])
def test_large_creepage_tends_to_mu_q(law, direction):
    t = f(law, 0.2 * direction[0], 0.2 * direction[1], 0.0)
    # |T| -> mu Q: FASTSIM exact (normalised pressures), SHE exact, Polach within 1 %
    assert math.hypot(t[0], t[1]) == pytest.approx(MU * Q, rel=1e-2)
    assert math.hypot(t[0], t[1]) <= MU * Q * (1 + 1e-9)


@pytest.mark.parametrize("law", ["shen_hedrick_elkins", "polach"])
def test_saturating_laws_within_band_of_fastsim(law):
    # Band 0.06 mu Q over the whole sweep: SHE is a cubic fit to Kalker's (FASTSIM-like)
    # curves and Polach is an analytic solution of the same strip model with a parabolic
    # pressure, so both track FASTSIM to a few % of mu Q in the transition region.
    for d in [(1, 0), (0, 1)]:
        for xi in np.linspace(0.0, 1e-2, 41):
            ref = f("fastsim", xi * d[0], xi * d[1], 0.0, fastsim_grid=(40, 40))
            got = f(law, xi * d[0], xi * d[1], 0.0)
            assert abs(got[0] - ref[0]) < 0.06 * MU * Q
            assert abs(got[1] - ref[1]) < 0.06 * MU * Q


@pytest.mark.parametrize("law", list(LAW_IDS))
def test_signs_oppose_creepage_and_zero_load(law):
    t = f(law, 1e-3, 1e-3, 0.0)
    assert t[0] < 0 and t[1] < 0
    t = f(law, -1e-3, -1e-3, 0.0)
    assert t[0] > 0 and t[1] > 0
    assert creep_forces(law, 1e-3, 1e-3, 0.1, A, B, 0.0, MU) == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("law", range(4))
def test_no_nan_for_finite_extremes(law):
    for xx, xy, sp in [(0, 0, 0), (1e3, -1e3, 1e3), (1e-300, 0, 0), (0, 0, 1e-300), (0, 0, 50)]:
        for q in (1e-9, 1.0, 1e7):
            out = creep_force_nb(law, xx, xy, sp, A, B, q, MU, G, *K, 8, 8)
            assert all(math.isfinite(v) for v in out)
    assert creep_force_nb(law, 1e-3, 0, 0, A, B, 0.0, MU, G, *K, 8, 8) == (0.0, 0.0, 0.0)


@njit
def _from_compiled(law):
    return creep_force_nb(
        law, 1e-3, 0.0, 0.0, 6e-3, 4e-3, 8e4, 0.3, 8e10, 4.5, 4.0, 1.6, 1.0, 20, 20
    )


@pytest.mark.parametrize("law", sorted(LAW_IDS))
def test_given_spin_factor_equals_the_computed_one(law):
    """creep_force_ks (the spin factor given, as the vehicle code takes it from the contact
    table) equals creep_force_nb (the factor computed from a/b) bit for bit; only Polach uses
    the factor."""
    lid = LAW_IDS[law]
    for xx, xy, sp in ((1e-3, -2e-3, 0.1), (-4e-3, 1e-3, -0.5), (0.0, 0.0, 0.3)):
        ref = creep_force_nb(lid, xx, xy, sp, A, B, Q, MU, G, *K, 8, 8)
        ks = polach_spin_factor(A / B)
        assert creep_force_ks(lid, xx, xy, sp, A, B, Q, MU, G, *K, ks, 8, 8) == ref
        other = creep_force_ks(lid, xx, xy, sp, A, B, Q, MU, G, *K, 2.0 * ks, 8, 8)
        assert (other != ref) == (law == "polach" and sp != 0.0)
    assert polach_spin_factor(A / B) == pytest.approx(1.0 + 6.3 * (1.0 - math.exp(-1.5)))


def test_callable_from_njit():
    assert _from_compiled(LAW_LINEAR)[0] < 0
    assert _from_compiled(LAW_FASTSIM)[0] < 0
    assert FASTSIM_DEFAULT_GRID == (20, 20)


@pytest.mark.parametrize(
    ("kw", "name"),
    [
        (dict(normal_load=-1.0), "normal_load"),
        (dict(a=0.0), "a="),
        (dict(b=-1e-3), "b="),
        (dict(mu=0.0), "mu"),
        (dict(mu=-0.1), "mu"),
        (dict(xi_x=math.nan), "xi_x"),
        (dict(xi_y=math.inf), "xi_y"),
        (dict(spin=math.nan), "spin"),
        (dict(law="coulomb"), "law"),
        (dict(law=7), "law"),
        (dict(fastsim_grid=(0, 5)), "fastsim_grid"),
    ],
)
def test_bad_input_names_parameter(kw, name):
    args = dict(law="polach", xi_x=1e-3, xi_y=0.0, spin=0.0, a=A, b=B, normal_load=Q, mu=MU)
    args.update(kw)
    with pytest.raises(ValueError, match=name):
        creep_forces(**args)


def test_branch_free_atan_equals_libm():
    """atan_nonneg (Cephes' rational form with selects, so that loops of it vectorise) is
    within 3e-16 relative of math.atan on [0, 1e8], across its reduction points 0.66 and
    tan(3 pi / 8)."""
    from fcirw_gym.contact.creep import atan_nonneg

    @njit(error_model="numpy")
    def worst(xs):
        e = 0.0
        for x in xs:
            t = math.atan(x)
            if t != 0.0:
                e = max(e, abs(atan_nonneg(x) / t - 1.0))
            elif atan_nonneg(x) != 0.0:
                return 1.0
        return e

    xs = np.concatenate([[0.0, 0.66, 2.414213562373095, 1e-300], np.linspace(0.0, 5.0, 200001),
                         np.geomspace(1e-12, 1e8, 100001)])  # fmt: skip
    assert worst(xs) < 3e-16


def test_vectorised_polach_equals_the_scalar_law():
    """creep_wheels_polach (the vehicle's eight wheels in one vectorised loop) gives what
    creep_force_ks gives wheel by wheel (both evaluate _polach_point; the law itself is held by
    the slope, saturation and FASTSIM-band tests above, its atan by the test before), within
    1e-13 relative of the force scale, including unloaded wheels, zero creepage, pure spin and
    full saturation."""
    from fcirw_gym.contact import creep as C

    @njit(error_model="numpy")
    def batch(W, n):
        C.creep_wheels_polach(W, n, MU, G)

    rng = np.random.default_rng(7)
    n = 400
    W = np.zeros((C.N_CW, n))
    W[C.CW_XI_X] = rng.normal(0.0, 3e-3, n) * rng.choice([0.0, 1.0, 30.0], n)
    W[C.CW_XI_Y] = rng.normal(0.0, 3e-3, n) * rng.choice([0.0, 1.0, 30.0], n)
    W[C.CW_SPIN] = rng.normal(0.0, 0.3, n) * rng.choice([0.0, 1.0, 10.0], n)
    W[C.CW_A] = rng.uniform(2e-3, 9e-3, n)
    W[C.CW_B] = rng.uniform(2e-3, 9e-3, n)
    W[C.CW_N] = rng.uniform(0.0, 1.5e5, n) * rng.choice([0.0, 1.0], n, p=[0.1, 0.9])
    ab = W[C.CW_A] / W[C.CW_B]
    W[[C.CW_C11, C.CW_C22, C.CW_C23, C.CW_C33]] = np.array(
        [kalker_coefficients(r, 0.28) for r in ab]
    ).T
    W[C.CW_KS] = [polach_spin_factor(r) for r in ab]
    batch(W, n)
    for j in range(n):
        args = [W[r, j] for r in (C.CW_XI_X, C.CW_XI_Y, C.CW_SPIN, C.CW_A, C.CW_B, C.CW_N)]
        kal = [W[r, j] for r in (C.CW_C11, C.CW_C22, C.CW_C23, C.CW_C33)]
        ref = creep_force_ks(C.LAW_POLACH, *args, MU, G, *kal, W[C.CW_KS, j], 8, 8)
        got = (W[C.CW_TX, j], W[C.CW_TY, j], W[C.CW_MZ, j])
        scale = max(MU * W[C.CW_N, j], 1.0)
        assert np.all(np.isfinite(got))
        np.testing.assert_allclose(got[:2], ref[:2], rtol=0, atol=1e-13 * scale)
        np.testing.assert_allclose(got[2], ref[2], rtol=1e-12, atol=1e-13 * scale * W[C.CW_A, j])


def test_vectorised_semi_axes_equal_the_cube_root():
    """hertz_semi_axes_wheels (Halley steps, vectorised; pow outside 10-350 kN) scales the
    table's coefficients by N^(1/3) within 1e-15 relative of pow, from 0 to 10 MN; NaN stays
    NaN."""
    from fcirw_gym.contact import creep as C

    @njit
    def semi_axes(W, n):
        C.hertz_semi_axes_wheels(W, n)

    loads = np.concatenate([[0.0, 1e-3, 1e4, 3.5e5, np.nan], np.linspace(0.0, 4e5, 20001),
                            np.geomspace(1e-3, 1e7, 2001)])  # fmt: skip
    W = np.zeros((C.N_CW, loads.size))
    W[C.CW_N] = loads
    W[C.CW_A] = 2.0e-4
    W[C.CW_B] = 1.5e-4
    semi_axes(W, loads.size)
    root = loads ** (1.0 / 3.0)
    ok = np.isfinite(loads)
    np.testing.assert_allclose(W[C.CW_A, ok], 2.0e-4 * root[ok], rtol=1e-15, atol=0.0)
    np.testing.assert_allclose(W[C.CW_B, ok], 1.5e-4 * root[ok], rtol=1e-15, atol=0.0)
    assert np.isnan(W[C.CW_A, ~ok]).all()
