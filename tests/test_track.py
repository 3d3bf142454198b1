"""Tests of the track module: geometry, lookups, irregularity spectra, validation, helpers."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fcirw_gym.sim import track as T
from fcirw_gym.sim.irregularity import (
    TAPER_M,
    Irregularity,
    band_rms,
    psd_alignment,
    psd_cross_level,
)


def table2_sections():
    """Paper Table 2: R 3000 m, 200 m arc, 300 m transitions, 270 mm cant (left curve)."""
    return T.curve_with_transitions(3000.0, 200.0, 300.0, 270.0, "left", 100.0, 100.0)


# ---------------------------------------------------------------------------------------------
# Geometry
# ---------------------------------------------------------------------------------------------
def test_table_layout_and_lead_in_out():
    tr = T.build_track(table2_sections())
    assert tr.values.dtype == np.float64 and tr.values.flags.c_contiguous
    assert tr.values.shape[1] == T.N_TRACK_COLUMNS == len(T.COLUMN_NAMES)
    assert tr.s0 == -20.0 and tr.ds == 0.1
    assert tr.length_m == pytest.approx(1000.0)
    assert tr.s_end >= tr.length_m + 50.0 - 1e-9
    # lead-in is straight; lead-out continues the last (straight) section
    assert tr.at(-15.0)["curvature"] == 0.0
    assert tr.at(1040.0)["curvature"] == 0.0
    # clamped outside the table
    np.testing.assert_array_equal(tr.row(-1e6), tr.values[0])
    np.testing.assert_array_equal(tr.row(1e6), tr.values[-1])


def test_transition_curvature_and_cant_linear():
    tr = T.build_track(table2_sections())
    k, th = 1.0 / 3000.0, 0.270 / T.RAIL_CENTRE_DISTANCE_M
    for u in np.linspace(0.0, 300.0, 37):
        r = tr.at(100.0 + u)  # entry transition 100..400 m
        assert r["curvature"] == pytest.approx(k * u / 300.0, abs=1e-12)
        assert r["cant"] == pytest.approx(th * u / 300.0, abs=1e-12)
        r = tr.at(600.0 + u)  # exit transition 600..900 m
        assert r["curvature"] == pytest.approx(k * (1.0 - u / 300.0), abs=1e-12)
    mid = tr.at(250.0)
    assert mid["curvature_rate"] == pytest.approx(k / 300.0, rel=1e-12)
    assert mid["cant_rate"] == pytest.approx(th / 300.0, rel=1e-12)
    assert tr.at(500.0)["curvature_rate"] == 0.0
    # right curve: curvature and cant both negative
    right = T.build_track(T.curve_with_transitions(3000.0, 200.0, 300.0, 270.0, "right"))
    assert right.at(500.0)["curvature"] == pytest.approx(-k)
    assert right.at(500.0)["cant"] == pytest.approx(-th)


def test_heading_on_circle_equals_arc_over_radius():
    # Tolerance 1e-12 rad: heading is stored exactly and Hermite-interpolated (exact for a
    # quadratic), so only round-off remains.
    R = 400.0
    tr = T.build_track([T.Straight(50.0), T.Curve(R, 300.0)])
    for s in (50.0, 73.456, 201.01, 349.99):
        assert tr.at(s)["heading"] == pytest.approx((s - 50.0) / R, abs=1e-12)


def test_chord_offset_equals_L2_over_2R():
    # Versine of a chord: offset of a point L ahead from the tangent = L^2 / (2 R) (1 %).
    for R, L in ((400.0, 9.0), (3000.0, 9.0), (3000.0, 2.3), (400.0, 25.0)):
        tr = T.build_track([T.Curve(R, 200.0, direction="left")])
        for s_from in (40.0, 77.77):
            dy, dpsi = tr.relative_offset(s_from, s_from + L)
            assert dy == pytest.approx(L**2 / (2 * R), rel=0.01)
            assert dpsi == pytest.approx(L / R, rel=1e-9)
            dy_back, _ = tr.relative_offset(s_from, s_from - L)
            assert dy_back == pytest.approx(L**2 / (2 * R), rel=0.01)
    tr = T.build_track([T.Curve(400.0, 200.0, direction="right")])
    assert tr.relative_offset(50.0, 59.0)[0] == pytest.approx(-(81.0 / 800.0), rel=0.01)


def test_hermite_lateral_matches_exact_geometry_between_grid_points():
    # Inside a clothoid the lateral position is cubic in s: the Hermite-interpolated value between
    # grid points equals the analytic one to round-off (1e-9 m over ~60 m of lateral offset);
    # heading is linear-interpolated: error <= |dkappa/ds| ds^2 / 8 = 1.4e-9 rad here.
    secs = table2_sections()
    tr = T.build_track(secs)
    seg = T._segments(tuple(secs), 20.0, 50.0)
    s = np.array([123.4567, 250.0311, 401.05, 777.777])
    exact = T._evaluate_geometry(seg, s)
    for i, si in enumerate(s):
        row = tr.row(si)
        assert row[T.LATERAL] == pytest.approx(exact[i, T.LATERAL], abs=1e-9)
        assert row[T.HEADING] == pytest.approx(exact[i, T.HEADING], abs=2e-9)


@pytest.mark.parametrize("first_m", [150.0, 150.05])
def test_relative_offset_across_curvature_jump(first_m):
    # A wheelset pair 9 m apart straddling a straight -> R 400 m jump. On-grid boundary: exact
    # to round-off; off-grid (warned): error bounded by |jump| * ds / 4 * 9 m = 0.56 mm.
    secs = [T.Straight(first_m), T.Curve(400.0, 100.0), T.Straight(100.0)]
    if first_m == 150.0:
        tr = T.build_track(secs)
        tol = 1e-12
    else:
        with pytest.warns(UserWarning, match=r"sections\[0\]/sections\[1\] at s = 150.05 m"):
            tr = T.build_track(secs)
        tol = 0.1 / 400.0 / 4.0 * 9.0 + 1e-12
    seg = T._segments(tuple(secs), tr.lead_in_m, 50.0)
    worst = 0.0
    for x in np.linspace(135.0, 165.0, 301):
        ex = T._evaluate_geometry(seg, np.array([x, x + 9.0]))
        exact = ex[1, T.LATERAL] - ex[0, T.LATERAL] - ex[0, T.HEADING] * 9.0
        worst = max(worst, abs(tr.relative_offset(x, x + 9.0)[0] - exact))
    assert worst <= tol


def test_njit_lookups_callable_from_njit():
    from numba import njit

    tr = T.build_track(table2_sections())

    @njit
    def probe(values, s0, ds):
        out = np.empty(T.N_TRACK_COLUMNS)
        T.track_row(values, s0, ds, 500.0, out)
        dy, dpsi = T.relative_offset(values, s0, ds, 500.0, 509.0)
        return out[T.CURVATURE], dy, dpsi, T.track_value(values, s0, ds, 500.0, T.CANT)

    k, dy, dpsi, cant = probe(tr.values, tr.s0, tr.ds)
    assert k == pytest.approx(1 / 3000.0)
    assert dy == pytest.approx(81.0 / 6000.0, rel=1e-6)
    assert dpsi == pytest.approx(9.0 / 3000.0, rel=1e-9)
    assert cant == pytest.approx(0.18)


# ---------------------------------------------------------------------------------------------
# Cant helpers (paper Table 2)
# ---------------------------------------------------------------------------------------------
def test_table2_cant_deficiency_about_60_mm():
    V = 290.0 / 3.6
    assert T.equilibrium_cant_mm(V, 3000.0) == pytest.approx(11.8 * 290.0**2 / 3000.0, rel=2e-3)
    d = T.cant_deficiency_mm(V, 3000.0, 270.0)
    assert d == pytest.approx(60.7, abs=0.1)  # paper: 60 mm
    tr = T.build_track(table2_sections())
    r = tr.at(500.0)
    a_u = T.unbalanced_acceleration(V, r["curvature"], r["cant"])
    assert a_u / T.GRAVITY * T.RAIL_CENTRE_DISTANCE_M * 1e3 == pytest.approx(d, rel=1e-9)


# ---------------------------------------------------------------------------------------------
# Irregularity
# ---------------------------------------------------------------------------------------------
def test_irregularity_deterministic_for_seed():
    s = np.arange(0.0, 400.0, 0.1)
    a1 = Irregularity("german_high_speed_low", seed=7, end_m=400.0).evaluate(s)
    a2 = Irregularity("german_high_speed_low", seed=7, end_m=400.0).evaluate(s)
    b = Irregularity("german_high_speed_low", seed=8, end_m=400.0).evaluate(s)
    for x, y, z in zip(a1, a2, b, strict=True):
        np.testing.assert_array_equal(x, y)
        assert np.abs(x - z).max() > 0.1 * np.abs(x).max()


@pytest.mark.parametrize("spectrum", ["german_high_speed_low", "german_high_speed_high"])
def test_harmonic_variance_equals_spectrum_integral(spectrum):
    # By construction sum(amp^2)/2 equals the PSD integral over the band (tolerance 1e-6).
    irr = Irregularity(spectrum, seed=0)
    _, amp_a, _, amp_c, _ = irr.harmonics()
    rms_a, rms_c = band_rms(spectrum, 1.0, 120.0)
    assert math.sqrt(0.5 * np.sum(amp_a**2)) == pytest.approx(rms_a, rel=1e-6)
    assert math.sqrt(0.5 * np.sum(amp_c**2)) == pytest.approx(rms_c, rel=1e-6)


def test_sample_rms_matches_spectrum_integral():
    # Sample RMS of 3 seeds x 4 km records (ensemble of 12 km) within 8 % of the spectrum
    # integral: with 120 m waves dominating alignment a single 3 km record scatters by ~10 %.
    rms_a, rms_c = band_rms("german_high_speed_low", 1.0, 120.0)
    assert rms_a == pytest.approx(1.863e-3, rel=1e-3)  # documented in docs/track.md
    assert rms_c == pytest.approx(1.209e-3, rel=1e-3)
    s = np.arange(0.0, 4000.0, 0.1)
    va = vc = 0.0
    for seed in (0, 1, 2):
        a, _, c, _ = Irregularity("german_high_speed_low", seed=seed).evaluate(s, taper=False)
        va += np.mean(a**2) / 3
        vc += np.mean(c**2) / 3
    assert math.sqrt(va) == pytest.approx(rms_a, rel=0.08)
    assert math.sqrt(vc) == pytest.approx(rms_c, rel=0.08)


def test_sample_psd_follows_spectrum_shape():
    # Periodogram averaged over octave bands within a factor 1.6 of the one-sided PSD.
    ds, n = 0.1, 2**16
    s = ds * np.arange(n)
    a, _, c, _ = Irregularity("german_high_speed_high", seed=3).evaluate(s, taper=False)
    omega = 2 * np.pi * np.fft.rfftfreq(n, ds)
    d_omega = 2 * np.pi / (n * ds)
    for x, psd in ((a, psd_alignment), (c, psd_cross_level)):
        p = 2.0 * np.abs(np.fft.rfft(x)) ** 2 / n**2 / d_omega  # one-sided, rad/m
        for lam_hi, lam_lo in ((64.0, 32.0), (16.0, 8.0), (4.0, 2.0)):
            band = (omega > 2 * np.pi / lam_hi) & (omega < 2 * np.pi / lam_lo)
            ratio = p[band].mean() / psd(omega[band], "german_high_speed_high").mean()
            assert 1 / 1.6 < ratio < 1.6


def test_irregularity_window_and_rates():
    irr = Irregularity("german_high_speed_high", seed=5, start_m=30.0, end_m=100.0)
    tr = T.build_track([T.Straight(200.0)], irregularity=irr)
    v = tr.values
    s = tr.s0 + tr.ds * np.arange(v.shape[0])
    outside = (s <= 30.0) | (s >= 100.0)
    assert np.all(v[outside, T.ALIGN] == 0.0) and np.all(v[outside, T.CROSS_LEVEL] == 0.0)
    inside = (s > 30.0 + TAPER_M) & (s < 100.0 - TAPER_M)
    assert np.abs(v[inside, T.ALIGN]).max() > 1e-4
    # no step at the taper: neighbouring samples differ by no more than rate * ds
    for col, rate in ((T.ALIGN, T.ALIGN_RATE), (T.CROSS_LEVEL, T.CROSS_LEVEL_RATE)):
        step = np.abs(np.diff(v[:, col]))
        assert np.all(step <= 1.5 * tr.ds * np.abs(v[:, rate]).max() + 1e-15)
        # rate column is the derivative of the value column (central difference, 2 %)
        fd = (v[2:, col] - v[:-2, col]) / (2 * tr.ds)
        err = np.abs(fd - v[1:-1, rate]).max()
        assert err < 0.02 * np.abs(v[:, rate]).max()
    none = T.build_track([T.Straight(200.0)], Irregularity("none", seed=1))
    assert not none.values[:, T.ALIGN : T.CROSS_LEVEL_RATE + 1].any()


# ---------------------------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("make", "words"),
    [
        (lambda: T.Curve(50.0, 100.0), ["radius_m", "50.0", "100"]),
        (lambda: T.Curve(400.0, 100.0, cant_mm=350.0), ["cant_mm", "350.0", "300"]),
        (lambda: T.Curve(400.0, 100.0, direction="up"), ["direction", "'up'"]),
        (lambda: T.Straight(float("nan")), ["length_m", "nan"]),
        (lambda: T.Transition(-5.0), ["length_m", "-5.0", "> 0"]),
        (lambda: T.Curve(float("nan"), 10.0), ["radius_m", "nan"]),
        (lambda: Irregularity("swiss", seed=1), ["spectrum", "swiss"]),
        (lambda: Irregularity("none", seed=-1), ["seed", "-1"]),
        (lambda: Irregularity("none", seed=1, start_m=10.0, end_m=5.0), ["end_m", "5.0"]),
        (lambda: Irregularity("none", seed=1, wavelength_min_m=0.01), ["wavelength_min_m"]),
        (lambda: T.build_track([T.Straight(10.0)], ds=1.0), ["ds", "1.0"]),
    ],
)
def test_bad_parameters_raise_value_error_naming_them(make, words):
    with pytest.raises(ValueError) as exc:
        make()
    for w in words:
        assert w in str(exc.value)


@pytest.mark.parametrize(
    ("sections", "index"),
    [
        ([T.Transition(10.0), T.Curve(400.0, 10.0)], "sections[0]"),
        ([T.Straight(10.0), T.Transition(10.0)], "sections[1]"),
        ([T.Straight(10.0), T.Transition(5.0), T.Transition(5.0), T.Curve(400, 9)], "sections[2]"),
    ],
)
def test_bad_section_order_names_index(sections, index):
    with pytest.raises(ValueError, match=index.replace("[", r"\[").replace("]", r"\]")):
        T.build_track(sections)


def test_bad_section_list_types():
    with pytest.raises(ValueError, match="empty"):
        T.build_track([])
    with pytest.raises(TypeError, match=r"sections\[1\]"):
        T.build_track([T.Straight(10.0), "curve"])


def test_curvature_jump_allowed_reset_test_track():
    # Paper 4.1: R 400 m without cant ending directly on straight track.
    tr = T.build_track(T.curve_with_transitions(400.0, 150.0, 0.0, 0.0, "left", 0.0, 300.0))
    assert tr.at(100.0)["curvature"] == pytest.approx(1 / 400.0)
    assert tr.at(151.0)["curvature"] == 0.0
    assert tr.at(151.0)["heading"] == pytest.approx(150.0 / 400.0, abs=1e-9)


# ---------------------------------------------------------------------------------------------
# Serialisation
# ---------------------------------------------------------------------------------------------
def test_to_dict_round_trip_through_json():
    irr = Irregularity("german_high_speed_low", seed=11, amplitude_scale=0.5, start_m=30.0)
    tr = T.build_track(table2_sections(), irregularity=irr, ds=0.2)
    d = json.loads(json.dumps(tr.to_dict()))
    tr2 = T.Track.from_dict(d)
    assert tr2.sections == tr.sections and tr2.irregularity == tr.irregularity
    assert tr2.ds == 0.2
    np.testing.assert_array_equal(tr2.values, tr.values)
    with pytest.raises(ValueError, match="unknown keys"):
        T.Track.from_dict({**d, "radius": 3})
    with pytest.raises(ValueError, match="section type"):
        T.section_from_dict({"type": "spiral", "length_m": 3.0})


def test_irregularity_sums_in_two_threads_equal_the_serial_ones(monkeypatch):
    from fcirw_gym.sim import irregularity as irr_mod

    irr = Irregularity("german_high_speed_low", seed=4, start_m=5.0, end_m=900.0)
    s = np.arange(0.0, 950.0, 0.1)
    monkeypatch.setattr(irr_mod, "FFT_SUM_POINTS", 10**9)  # the rotation sums, not the FFT
    monkeypatch.setattr(irr_mod, "PARALLEL_SUM_POINTS", 10**9)
    serial = irr.evaluate(s)
    monkeypatch.setattr(irr_mod, "PARALLEL_SUM_POINTS", 1)
    threaded = irr.evaluate(s)
    for a, b in zip(serial, threaded, strict=True):
        assert np.array_equal(a, b)


def _extended_direct_sum(s, omega, amp, phase):
    """sum_k amp_k cos(omega_k s + phase_k) and its d/ds, term by term in long double."""
    ld = np.longdouble
    s = s.astype(ld)
    value = np.zeros(s.size, ld)
    rate = np.zeros(s.size, ld)
    for w, a, p in zip(omega.astype(ld), amp.astype(ld), phase.astype(ld), strict=True):
        arg = w * s + p
        value += a * np.cos(arg)
        rate -= a * w * np.sin(arg)
    return value.astype(float), rate.astype(float)


@pytest.mark.skipif(
    np.finfo(np.longdouble).eps > 1e-18, reason="needs an extended-precision long double"
)
def test_harmonic_sums_match_an_extended_precision_direct_sum():
    # 1 km along the line, where the phases are large. Tolerances relative to each column's
    # RMS: the FFT sums 3e-12 (measured <= 1.0e-12 for seeds 1-4, both spectra), the rotation
    # sums 5e-10 (measured <= 1.6e-10: each re-seed's cos(omega s + phase) is rounded in double).
    from fcirw_gym.sim import irregularity as irr_mod

    omega, amp_a, ph_a, amp_c, ph_c = Irregularity("german_high_speed_low", seed=2).harmonics()
    s = 0.1 * np.arange(10_000, 10_601)
    exact = _extended_direct_sum(s, omega, amp_a, ph_a) + _extended_direct_sum(
        s, omega, amp_c, ph_c
    )
    fft = irr_mod._fft_sums(s, 0.1, omega, (amp_a, ph_a), (amp_c, ph_c))
    rotation = (irr_mod._harmonic_sum(s, omega, amp_a, ph_a),
                irr_mod._harmonic_sum(s, omega, amp_c, ph_c))  # fmt: skip
    for got, tol in ((fft, 3e-12), (rotation, 5e-10)):
        for column, ref in zip(got[0] + got[1], exact, strict=True):
            assert np.abs(column - ref).max() <= tol * np.sqrt(np.mean(ref**2))


def _direct_sum(s, omega, amp, phase):
    """The same sums in double precision, every cosine evaluated (no recurrence)."""
    arg = np.outer(s, omega) + phase
    return np.cos(arg) @ amp, -(np.sin(arg) @ (amp * omega))


@settings(max_examples=15, deadline=None)
@given(
    n=st.integers(1536, 2500),
    step=st.floats(0.02, 0.25),
    start=st.floats(-60.0, 1500.0),
    seed=st.integers(0, 2**31),
    descending=st.booleans(),
)
def test_fft_sums_equal_a_direct_sum_on_any_uniform_grid(n, step, start, seed, descending):
    # Within 1e-11 of each column's RMS: the direct sum's own error is its phases' rounding
    # (|omega s| up to 1e4 rad: ~1e-12). The rotation sums are not the reference here: they take
    # the step from the first two points, whose rounding they accumulate over 1024 steps (up to
    # 3e-10 at 0.5 km, above).
    from fcirw_gym.sim import irregularity as irr_mod

    omega, amp_a, ph_a, amp_c, ph_c = Irregularity("german_high_speed_high", seed=seed).harmonics()
    s = start + step * np.arange(n)
    if descending:
        s = s[::-1].copy()
    h = irr_mod._uniform_step(s)
    assert h == pytest.approx(-step if descending else step, rel=1e-9)
    fft = irr_mod._fft_sums(s, h, omega, (amp_a, ph_a), (amp_c, ph_c))
    direct = _direct_sum(s, omega, amp_a, ph_a) + _direct_sum(s, omega, amp_c, ph_c)
    for got, ref in zip(fft[0] + fft[1], direct, strict=True):
        assert np.abs(got - ref).max() <= 1e-11 * np.sqrt(np.mean(ref**2))


def test_evaluate_picks_the_fft_sums_on_long_uniform_grids_only(monkeypatch):
    from fcirw_gym.sim import irregularity as irr_mod

    calls = []
    real_fft, real_two = irr_mod._fft_sums, irr_mod._two_sums
    monkeypatch.setattr(irr_mod, "_fft_sums", lambda *a: calls.append("fft") or real_fft(*a))
    monkeypatch.setattr(irr_mod, "_two_sums", lambda *a: calls.append("rot") or real_two(*a))
    irr = Irregularity("german_high_speed_low", seed=1)
    n = irr_mod.FFT_SUM_POINTS
    irr.evaluate(0.1 * np.arange(n), taper=False)
    irr.evaluate(0.1 * np.arange(n - 1), taper=False)
    uneven = 0.1 * np.arange(n) + 1e-3 * (np.arange(n) % 2)
    irr.evaluate(uneven, taper=False)
    assert calls == ["fft", "rot", "rot"]
    assert irr_mod._uniform_step(uneven) is None and irr_mod._uniform_step(np.zeros(2)) is None


def test_design_geometry_by_runs_equals_per_point_coefficients():
    # The ascending grid's per-segment path and the per-point path are the same operations:
    # equal bit for bit, on the grid and on shuffled points.
    secs = table2_sections()
    seg = T._segments(T.validate_sections(secs), 20.0, 50.0)
    s = 0.1 * np.arange(-200, 7501)
    by_runs = T._evaluate_geometry(seg, s)
    order = np.random.default_rng(0).permutation(s.size)
    per_point = T._evaluate_geometry(seg, s[order])
    np.testing.assert_array_equal(by_runs[order], per_point)


def test_irregularity_of_a_2d_array_is_the_flat_one_reshaped():
    irr = Irregularity("german_high_speed_low", seed=3, start_m=10.0, end_m=250.0)
    s = 0.1 * np.arange(-200, 3000)
    flat = irr.evaluate(s)
    square = irr.evaluate(s.reshape(2, -1))
    for a, b in zip(flat, square, strict=True):
        np.testing.assert_array_equal(a, b.reshape(-1))
