"""Contact table: wheel-rail geometry and Hertz/Kalker data over the wheelset lateral shift.

Axes: x forward, y to the left, z up. y is the wheelset's lateral displacement to the left
relative to the track centre line; the left wheel sits at +b0. Every row holds, per side,
the quantities below (integer column constants), for one value of y on a uniform grid.

Contact angle sign: positive when the rail's normal force on the wheel has a lateral component
towards the track centre (left wheel pushed to -y, right wheel pushed to +y), in the track
frame: arctan(lambda) plus (left) and minus (right) the wheelset's roll for conical wheels,
about +0.03..0.05 rad for a centred S1002/UIC60 1:40 wheelset, about +1.2 rad on the flange.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from .creep import polach_spin_factor
from .hertz import (
    POISSON_STEEL,
    SHEAR_MODULUS_STEEL,
    YOUNG_MODULUS_STEEL,
    hertz_coefficients_array,
)
from .kalker import _LN_AB, KALKER_TABLE, kalker_coefficients_nb

R_L, R_R = 0, 1  # rolling radius, m
DELTA_L, DELTA_R = 2, 3  # contact angle, rad (sign: see module docstring)
YC_L, YC_R = 4, 5  # lateral position of the contact point relative to the wheelset centre, m
ROLL = 6  # wheelset roll angle relative to the track plane, rad, positive lifts the left wheel
A_COEF_L, A_COEF_R = 7, 8  # Hertz longitudinal semi-axis per cube root of load, m N^-1/3
B_COEF_L, B_COEF_R = 9, 10  # Hertz lateral semi-axis per cube root of load, m N^-1/3
C11_L, C11_R, C22_L, C22_R, C23_L, C23_R, C33_L, C33_R = 11, 12, 13, 14, 15, 16, 17, 18
KS_L, KS_R = 19, 20  # Polach's spin factor 1 + 6.3 (1 - exp(-a/b)) of the ellipse's shape, -
N_INTERPOLATED = 21  # the columns above are interpolated linearly between grid points
# sin and cos of the contact angle at the grid points, -: between them they are not interpolated
# but follow from the interpolated angle (table_row), so that the vehicle code evaluates the
# sine and cosine of the angle it uses by angle addition instead of library calls.
SIN_DELTA_L, SIN_DELTA_R, COS_DELTA_L, COS_DELTA_R = 21, 22, 23, 24
N_COLUMNS = 25

COLUMN_NAMES = (
    "r_l",
    "r_r",
    "delta_l",
    "delta_r",
    "yc_l",
    "yc_r",
    "roll",
    "a_coef_l",
    "a_coef_r",
    "b_coef_l",
    "b_coef_r",
    "c11_l",
    "c11_r",
    "c22_l",
    "c22_r",
    "c23_l",
    "c23_r",
    "c33_l",
    "c33_r",
    "ks_l",
    "ks_r",
    "sin_delta_l",
    "sin_delta_r",
    "cos_delta_l",
    "cos_delta_r",
)


@dataclass(frozen=True)
class ContactTable:
    """Precomputed wheel-rail contact geometry over the wheelset lateral displacement y.

    values: (n, N_COLUMNS) regularised table used for dynamics (continuous in y).
    raw: (n, N_COLUMNS) table straight from the rigid contact search (keeps the flange jump).
    y_min (m) is the first grid point, dy (m) the uniform spacing.
    nominal_radius r0 (m), half_gauge_contact b0 (m): half the lateral distance between the
    two contact points at y = 0.
    flange_clearance (m) and flange_stiffness (N/m): conical tables only (math.inf / 0.0 for
    real profiles, where the flange is in the geometry): the vehicle code adds the lateral
    force k * (|y| - clearance), directed towards the track centre, on the flanging wheel.
    shear_modulus (Pa) and poisson: the elastic constants the Hertz and Kalker columns were
    computed with. key: content hash of the inputs (profiles and settings).
    curvatures: (n, 4) raw curvature sums [kx_L, ky_L, kx_R, ky_R] (1/m) behind the Hertz
    columns, or None. transition_width: smoothing width (m) of the regularisation, 0 if none.
    """

    name: str
    y_min: float
    dy: float
    values: np.ndarray
    raw: np.ndarray
    nominal_radius: float
    half_gauge_contact: float
    flange_clearance: float
    flange_stiffness: float
    shear_modulus: float
    poisson: float
    key: str
    curvatures: np.ndarray | None = field(default=None, repr=False, compare=False)
    transition_width: float = 0.0

    def __post_init__(self) -> None:
        # The compiled vehicle code reads the columns without bounds checks (the angle's sine
        # and cosine are the last four): a table of another layout must not get that far.
        for name in ("values", "raw"):
            a = getattr(self, name)
            if not (
                isinstance(a, np.ndarray)
                and a.dtype == np.float64
                and a.ndim == 2
                and a.shape[0] >= 2
                and a.shape[1] == N_COLUMNS
            ):
                got = (a.dtype, a.shape) if isinstance(a, np.ndarray) else type(a).__name__
                raise ValueError(
                    f"ContactTable.{name} = {got} is not allowed: a float64 array of shape "
                    f"(n >= 2, {N_COLUMNS}) (contact.table's columns; fill_angle_columns "
                    "fills the last four)"
                )
            for side in range(2):
                angle = a[:, DELTA_L + side]
                if not (
                    np.allclose(a[:, SIN_DELTA_L + side], np.sin(angle), rtol=0.0, atol=1e-12)
                    and np.allclose(a[:, COS_DELTA_L + side], np.cos(angle), rtol=0.0, atol=1e-12)
                ):
                    raise ValueError(
                        f"ContactTable.{name}: the sine and cosine columns are not those of the "
                        "contact angles (fill_angle_columns computes them)"
                    )
        if self.raw.shape != self.values.shape:
            raise ValueError(
                f"ContactTable.raw has shape {self.raw.shape}, values {self.values.shape}: "
                "they must be equal (one grid)"
            )
        if not (math.isfinite(self.dy) and self.dy > 0.0 and math.isfinite(self.y_min)):
            raise ValueError(
                f"ContactTable: y_min = {self.y_min!r}, dy = {self.dy!r} m is not allowed: "
                "finite, dy > 0"
            )

    def y_grid(self) -> np.ndarray:
        """Grid of lateral displacements, m."""
        return self.y_min + self.dy * np.arange(self.values.shape[0])

    @property
    def y_max(self) -> float:
        return self.y_min + self.dy * (self.values.shape[0] - 1)

    def at(self, y: float, raw: bool = False) -> dict[str, float]:
        """Row at y (m), linearly interpolated and clamped to the table ends, by column name."""
        out = np.empty(N_COLUMNS)
        table_row(self.raw if raw else self.values, self.y_min, self.dy, float(y), out)
        return {name: float(v) for name, v in zip(COLUMN_NAMES, out, strict=True)}


@njit(cache=True)
def table_row(values, y_min, dy, y, out):
    """Write the row of values at y (linear interpolation, y clamped to the ends) into out;
    the angle's sine and cosine are those of the interpolated angle."""
    n = values.shape[0]
    s = (y - y_min) / dy
    if not s > 0.0:  # also catches NaN: clamp to the first row
        i = 0
        t = 0.0
    elif s >= n - 1:
        i = n - 2
        t = 1.0
    else:
        i = int(s)
        t = s - i
    for k in range(N_INTERPOLATED):
        v0 = values[i, k]
        out[k] = v0 + t * (values[i + 1, k] - v0)
    for side in range(2):
        out[SIN_DELTA_L + side] = math.sin(out[DELTA_L + side])
        out[COS_DELTA_L + side] = math.cos(out[DELTA_L + side])


def fill_angle_columns(tab: np.ndarray) -> None:
    """The contact angles' sine and cosine columns of tab from its angle columns, in place."""
    for side in range(2):
        tab[:, SIN_DELTA_L + side] = np.sin(tab[:, DELTA_L + side])
        tab[:, COS_DELTA_L + side] = np.cos(tab[:, DELTA_L + side])


def hash_inputs(*parts) -> str:
    """Content hash (sha256, 16 hex digits) of json-able parts and numpy arrays."""
    h = hashlib.sha256()
    for p in parts:
        if isinstance(p, np.ndarray):
            h.update(np.ascontiguousarray(p, dtype=np.float64).tobytes())
        else:
            h.update(json.dumps(p, sort_keys=True, default=str).encode())
    return h.hexdigest()[:16]


def fill_elastic_columns(
    tab: np.ndarray, curv: np.ndarray, young_modulus: float, poisson: float
) -> None:
    """Fill the Hertz, Kalker and spin-factor columns of tab from curvature sums curv (n, 4)
    in place.

    a/b from Hertz does not depend on the load, so the Kalker coefficients and Polach's spin
    factor can be tabulated.
    """
    ck = np.empty(4)
    for side in range(2):
        a, b = hertz_coefficients_array(
            curv[:, 2 * side], curv[:, 2 * side + 1], young_modulus, poisson
        )
        tab[:, A_COEF_L + side] = a
        tab[:, B_COEF_L + side] = b
    for i in range(tab.shape[0]):
        for side in range(2):
            shape_columns(tab, i, side, poisson, ck)


def shape_columns(tab: np.ndarray, i: int, side: int, poisson: float, ck: np.ndarray) -> None:
    """Row i's columns that follow from the ellipse's shape a/b (A_COEF / B_COEF) on one side
    (0 left, 1 right): Kalker's C11..C33 and Polach's spin factor. ck: scratch (4,)."""
    ab = tab[i, A_COEF_L + side] / tab[i, B_COEF_L + side]
    kalker_coefficients_nb(ab, poisson, KALKER_TABLE, _LN_AB, ck)
    for j, col in enumerate((C11_L, C22_L, C23_L, C33_L)):
        tab[i, col + side] = ck[j]
    tab[i, KS_L + side] = polach_spin_factor(ab)


def conical_table(
    conicity: float = 0.2,
    nominal_radius: float = 0.5,
    half_gauge_contact: float = 0.7465,
    flange_clearance: float = 0.008,
    flange_stiffness: float = 2.0e7,
    rail_head_radius: float = 0.3,
    y_range: float = 0.02,
    dy: float = 5.0e-5,
    young_modulus: float = YOUNG_MODULUS_STEEL,
    poisson: float = POISSON_STEEL,
) -> ContactTable:
    """Conical wheels (conicity lambda = tan delta) on knife-edge rails.

    The linearised knife-edge geometry of a wheelset displaced by y (its centre, at axle
    height): the contact point stays on the rail crown at +/- b0 in the track, i.e. at
    +/- b0 - y relative to the wheelset centre, and, the axle being rolled by phi, meets each
    cone at the point displaced by y + r0 phi along it; both wheels touching gives the roll
    phi = lambda y / (b0 - lambda r0) and the rolling radii r_L,R = r0 +/- lambda (y + r0 phi)
    = r0 +/- lambda y b0 / (b0 - lambda r0) (cf. Wickens, Fundamentals of Rail Vehicle
    Dynamics, ch. 2; Knothe & Stichel, Rail Vehicle Dynamics, ch. 6). Klingel's kinematic
    wavelength 2 pi sqrt(r0 b0 / lambda) is then exact with the creepages' roll-rate term. On a
    knife edge the contact normal is the cone's, which rolls with the wheelset: contact angles
    arctan(lambda) + phi (left) and arctan(lambda) - phi (right) in the track frame, whose
    lateral normal forces give the gravitational stiffness W lambda / (b0 - lambda r0) (W the
    axle load).
    Hertz: wheel longitudinal curvature cos(delta)/r (surface of revolution), transverse 0
    (straight cone generator); rail transverse 1/rail_head_radius (UIC60 crown R300 by
    default), longitudinal 0 (straight rail).

    The flange is not in the table: it is a lateral spring of flange_stiffness (N/m) acting
    past flange_clearance (m), applied by the vehicle code. Default 2.0e7 N/m: the order of
    the lateral rail/flange stiffness of the classic Cooperrider benchmark (1.82e7 N/m with a
    9.1 mm deadband; Cooperrider, ASME J. Eng. Ind. 1972; True, VSD 1999) and of the lateral
    rail-head stiffness of ballasted track (1e7..5e7 N/m); 8 mm clearance is about the free
    lateral play of a new S1002 wheelset in 1435 mm gauge (7..9 mm to flange contact).
    """
    for name, v, lo in (
        ("conicity", conicity, 0.0),
        ("nominal_radius", nominal_radius, 0.0),
        ("half_gauge_contact", half_gauge_contact, 0.0),
        ("rail_head_radius", rail_head_radius, 0.0),
        ("y_range", y_range, 0.0),
        ("dy", dy, 0.0),
    ):
        if not (math.isfinite(v) and v > lo):
            raise ValueError(f"{name}={v!r}: must be a finite number > {lo}")
    if not conicity * nominal_radius < 0.9 * half_gauge_contact:
        raise ValueError(
            f"conicity={conicity!r} with nominal_radius={nominal_radius!r} m is not allowed: "
            f"conicity * nominal_radius must be below 0.9 half_gauge_contact = "
            f"{0.9 * half_gauge_contact!r} m (the knife-edge roll lambda y / (b0 - lambda r0))"
        )
    if not (flange_clearance > 0.0):
        raise ValueError(f"flange_clearance={flange_clearance!r}: must be > 0 (m)")
    if not (math.isfinite(flange_stiffness) and flange_stiffness >= 0.0):
        raise ValueError(f"flange_stiffness={flange_stiffness!r}: must be finite and >= 0 (N/m)")
    n = int(round(2.0 * y_range / dy)) + 1
    y = -y_range + dy * np.arange(n)
    tab = np.zeros((n, N_COLUMNS))
    delta = math.atan(conicity)
    shift = y * half_gauge_contact / (half_gauge_contact - conicity * nominal_radius)
    tab[:, R_L] = nominal_radius + conicity * shift
    tab[:, R_R] = nominal_radius - conicity * shift
    tab[:, YC_L] = half_gauge_contact - y
    tab[:, YC_R] = -half_gauge_contact - y
    tab[:, ROLL] = conicity * y / (half_gauge_contact - conicity * nominal_radius)
    tab[:, DELTA_L] = delta + tab[:, ROLL]
    tab[:, DELTA_R] = delta - tab[:, ROLL]
    curv = np.empty((n, 4))
    curv[:, 0] = math.cos(delta) / tab[:, R_L]
    curv[:, 2] = math.cos(delta) / tab[:, R_R]
    curv[:, 1] = 1.0 / rail_head_radius
    curv[:, 3] = 1.0 / rail_head_radius
    fill_elastic_columns(tab, curv, young_modulus, poisson)
    fill_angle_columns(tab)
    g = young_modulus / (2.0 * (1.0 + poisson))
    settings = dict(
        kind="conical",
        conicity=conicity,
        r0=nominal_radius,
        b0=half_gauge_contact,
        clearance=flange_clearance,
        k=flange_stiffness,
        rail_head_radius=rail_head_radius,
        y_range=y_range,
        dy=dy,
        E=young_modulus,
        nu=poisson,
    )
    values = np.ascontiguousarray(tab)
    return ContactTable(
        name=f"conical(lambda={conicity:g})",
        y_min=float(y[0]),
        dy=float(dy),
        values=values,
        raw=values.copy(),
        nominal_radius=float(nominal_radius),
        half_gauge_contact=float(half_gauge_contact),
        flange_clearance=float(flange_clearance),
        flange_stiffness=float(flange_stiffness),
        shear_modulus=float(g),
        poisson=float(poisson),
        key=hash_inputs(settings),
        curvatures=curv,
        transition_width=0.0,
    )


__all__ = [
    "R_L",
    "R_R",
    "DELTA_L",
    "DELTA_R",
    "YC_L",
    "YC_R",
    "ROLL",
    "A_COEF_L",
    "A_COEF_R",
    "B_COEF_L",
    "B_COEF_R",
    "C11_L",
    "C11_R",
    "C22_L",
    "C22_R",
    "C23_L",
    "C23_R",
    "C33_L",
    "C33_R",
    "KS_L",
    "KS_R",
    "N_INTERPOLATED",
    "SIN_DELTA_L",
    "SIN_DELTA_R",
    "COS_DELTA_L",
    "COS_DELTA_R",
    "N_COLUMNS",
    "COLUMN_NAMES",
    "ContactTable",
    "table_row",
    "fill_angle_columns",
    "conical_table",
    "SHEAR_MODULUS_STEEL",
]
