"""Contact tables from real profiles (with an on-disk cache) and the make_table dispatcher."""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

import numpy as np

from . import geometry as geo
from .hertz import POISSON_STEEL, YOUNG_MODULUS_STEEL
from .profiles import BUILTIN_RAILS, BUILTIN_WHEELS, Profile, read_profile_file
from .table import (
    DELTA_L,
    DELTA_R,
    N_COLUMNS,
    N_INTERPOLATED,
    R_L,
    R_R,
    ROLL,
    YC_L,
    YC_R,
    ContactTable,
    conical_table,
    fill_angle_columns,
    fill_elastic_columns,
    hash_inputs,
    shape_columns,
)

#: Bump when the table algorithm changes, so old cache files are not reused.
TABLE_VERSION = 3
#: Lower bound of the transverse relative curvature, as a fraction of the longitudinal one:
#: keeps a/b within Kalker's table (a/b >= ~0.1) in conformal (flange-root) contact, where Hertz
#: is anyway only an approximation.
MIN_CURVATURE_RATIO = 1.0 / 30.0
#: Default regularisation: moving average over this width (m) of the raw columns.
DEFAULT_TRANSITION_WIDTH = 5.0e-4


#: Read-only tables shipped with the package (tests/test_contact_table.py checks they equal a
#: fresh build).
SHIPPED_DIR = Path(__file__).resolve().parent.parent / "data" / "tables"


def cache_dir() -> Path:
    """Directory of cached tables: $FCIRW_CACHE_DIR, else fcirw_gym/data/cache if writable,
    else the system temp dir."""
    env = os.environ.get("FCIRW_CACHE_DIR")
    if env:
        p = Path(env)
    else:
        p = Path(__file__).resolve().parent.parent / "data" / "cache"
    try:
        p.mkdir(parents=True, exist_ok=True)
        probe = p / ".write_probe"
        probe.touch()
        probe.unlink()
        return p
    except OSError:
        q = Path(tempfile.gettempdir()) / "fcirw_gym_cache"
        q.mkdir(parents=True, exist_ok=True)
        return q


def _resolve(name_or_path, kind: str) -> Profile:
    if isinstance(name_or_path, Profile):
        if name_or_path.kind != kind:
            raise ValueError(f"{kind}={name_or_path.name!r}: is a {name_or_path.kind} profile")
        return name_or_path
    builtin = BUILTIN_WHEELS if kind == "wheel" else BUILTIN_RAILS
    key = str(name_or_path).strip().lower()
    if key in builtin:
        return builtin[key]()
    if os.path.isfile(os.fspath(name_or_path)):
        return read_profile_file(name_or_path, kind)
    valid = sorted(builtin) + (["conical"] if kind == "wheel" else [])
    raise ValueError(
        f"{kind}={name_or_path!r}: unknown {kind} profile; valid names: {valid}, "
        "or the path of a two-column profile file (lateral, vertical in mm)"
    )


def smooth_columns(raw: np.ndarray, dy: float, width: float) -> np.ndarray:
    """Moving average of every column over `width` (m), edges held (mode 'nearest').

    A step in a column becomes a linear ramp of the same width: the table is continuous.
    """
    n = int(round(width / dy))
    if n < 2:
        return raw.copy()
    if n % 2 == 0:
        n += 1
    h = n // 2
    pad = np.pad(raw, ((h, h), (0, 0)), mode="edge")
    c = np.cumsum(np.vstack([np.zeros((1, raw.shape[1])), pad]), axis=0)
    return (c[n:] - c[:-n]) / n


def profile_table(
    wheel="s1002",
    rail="uic60",
    rail_inclination: float = 1.0 / 40.0,
    gauge: float = 1.435,
    back_to_back: float = 1.360,
    nominal_radius: float = 0.5,
    y_range: float = 0.02,
    dy: float = 5.0e-5,
    transition_width: float = DEFAULT_TRANSITION_WIDTH,
    young_modulus: float = YOUNG_MODULUS_STEEL,
    poisson: float = POISSON_STEEL,
    use_cache: bool = True,
) -> ContactTable:
    """Contact table of a wheel profile on a rail profile (built-in names or file paths).

    nominal_radius: rolling radius at the tape circle, m. Default 0.5 m, the paper's wheel
    radius (Table 1); the S1002 shape itself is defined independently of the diameter (its
    usual new diameter is 920 mm: pass 0.46). rail_inclination: tan of the rail cant towards the
    track centre (1/40). gauge: between gauge points 14 mm below the top of rail, m.
    back_to_back: between the inner faces of the wheels, m. transition_width: regularisation
    width (m) of the dynamics table (moving average of the raw table; 0 disables).
    """
    for nm, v in (
        ("gauge", gauge),
        ("back_to_back", back_to_back),
        ("nominal_radius", nominal_radius),
        ("y_range", y_range),
        ("dy", dy),
    ):
        if not (math.isfinite(v) and v > 0.0):
            raise ValueError(f"{nm}={v!r}: must be a finite number > 0 (m)")
    if not (math.isfinite(rail_inclination) and 0.0 <= rail_inclination < 0.2):
        raise ValueError(f"rail_inclination={rail_inclination!r}: must be within 0 <= i < 0.2")
    if back_to_back >= gauge:
        raise ValueError(f"back_to_back={back_to_back!r}: must be smaller than gauge={gauge!r}")
    if not (transition_width >= 0.0):
        raise ValueError(f"transition_width={transition_width!r}: must be >= 0 (m)")
    wp = _resolve(wheel, "wheel")
    rp = _resolve(rail, "rail")
    settings = dict(
        version=TABLE_VERSION,
        inclination=rail_inclination,
        gauge=gauge,
        b2b=back_to_back,
        r0=nominal_radius,
        y_range=y_range,
        dy=dy,
        tw=transition_width,
        E=young_modulus,
        nu=poisson,
    )
    key = hash_inputs(settings, wp.u, wp.z, rp.u, rp.z)
    name = (
        f"{wp.name}/{rp.name} 1:{1 / rail_inclination:.0f}"
        if rail_inclination
        else (f"{wp.name}/{rp.name} vertical")
    )
    fname = f"contact_{wp.name}_{rp.name}_{key}.npz"
    path = cache_dir() / fname
    if use_cache:
        # The package ships the default S1002/UIC60 table (the key covers every input and
        # TABLE_VERSION, so it is used only when it is exactly the table asked for): a fresh
        # install does not spend ~3 s compiling and running the contact search for it.
        for p in (path, SHIPPED_DIR / fname):
            if not p.is_file():
                continue
            try:
                d = np.load(p)
                return _table_from_arrays(name, key, d, settings, young_modulus, poisson)
            except Exception:  # corrupt or partial file: rebuild
                pass
    arrays = _build(wp, rp, settings)
    if use_cache:
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
        np.savez(tmp, **arrays)
        os.replace(tmp, path)  # atomic: concurrent builders never see half a file
    return _table_from_arrays(name, key, arrays, settings, young_modulus, poisson)


def _build(wp: Profile, rp: Profile, st: dict) -> dict:
    r0 = st["r0"]
    ry0, rdy, rz, rang, rkap = geo.place_rail(rp, st["inclination"], st["gauge"])
    ws = np.ascontiguousarray(0.5 * st["b2b"] + geo.TAPE_CIRCLE_OFFSET + wp.u)
    wz = np.ascontiguousarray(-r0 + wp.z)
    n = int(round(2.0 * st["y_range"] / st["dy"])) + 1
    y = -st["y_range"] + st["dy"] * np.arange(n)
    res = np.empty((n, 15))
    geo.build_raw(
        y,
        ws,
        wz,
        np.ascontiguousarray(wp.dz),
        np.ascontiguousarray(wp.kappa),
        r0,
        ry0,
        rdy,
        np.ascontiguousarray(rz),
        np.ascontiguousarray(rkap),
        res,
    )
    if not np.all(np.isfinite(res[:, 0])):
        bad = y[~np.isfinite(res[:, 0])]
        raise ValueError(
            f"contact search failed (no roll angle brings both wheels into contact) for "
            f"y = {bad[0] * 1e3:.2f} mm ...: check gauge, back_to_back and the profiles"
        )
    raw = np.zeros((n, N_COLUMNS))
    curv = np.zeros((n, 4))
    for side, off, (cr, cd, cy) in ((0, 1, (R_L, DELTA_L, YC_L)), (1, 8, (R_R, DELTA_R, YC_R))):
        idx = res[:, off]
        # rolling radius r0 - z_wheel at the contact (wheel profile frame)
        raw[:, cr] = r0 - np.interp(idx, np.arange(wp.z.size), wp.z)
        raw[:, cd] = res[:, off + 1]
        raw[:, cy] = res[:, off + 2] if side == 0 else -res[:, off + 2]
        aw = res[:, off + 3]
        kx = np.cos(aw) / raw[:, cr]  # circumferential curvature of a surface of revolution
        ky = res[:, off + 4] + res[:, off + 5]
        curv[:, 2 * side] = kx
        curv[:, 2 * side + 1] = np.maximum(ky, MIN_CURVATURE_RATIO * kx)
    raw[:, ROLL] = res[:, 0]
    return dict(y=y, raw=raw, curv=curv, res=res)


def _table_from_arrays(name, key, d, st, young_modulus, poisson) -> ContactTable:
    y = np.asarray(d["y"])
    raw = np.zeros((y.size, N_COLUMNS))
    # The elastic columns are recomputed here, so a stored table may have fewer of them (one
    # written before the spin-factor columns were added): the geometry is all it must hold.
    stored = np.asarray(d["raw"], dtype=np.float64)
    raw[:, : min(N_INTERPOLATED, stored.shape[1])] = stored[:, :N_INTERPOLATED]
    curv = np.array(d["curv"], dtype=np.float64)
    fill_elastic_columns(raw, curv, young_modulus, poisson)
    fill_angle_columns(raw)
    dy = float(st["dy"])
    tw = float(st["tw"])
    vals = smooth_columns(raw, dy, tw)
    fill_angle_columns(vals)  # of the smoothed angles
    # The shape's columns from the smoothed a/b (consistent with the smoothed semi-axes).
    ck = np.empty(4)
    for i in range(vals.shape[0]):
        for side in range(2):
            shape_columns(vals, i, side, poisson, ck)
    i0 = int(np.argmin(np.abs(y)))
    b0 = 0.5 * (raw[i0, YC_L] - raw[i0, YC_R])
    return ContactTable(
        name=name,
        y_min=float(y[0]),
        dy=dy,
        values=np.ascontiguousarray(vals),
        raw=np.ascontiguousarray(raw),
        nominal_radius=float(st["r0"]),
        half_gauge_contact=float(b0),
        flange_clearance=math.inf,
        flange_stiffness=0.0,
        shear_modulus=float(young_modulus / (2.0 * (1.0 + poisson))),
        poisson=float(poisson),
        key=key,
        curvatures=curv,
        transition_width=tw,
    )


def make_table(wheel: str, rail: str | None = None, **kw) -> ContactTable:
    """Table by name: wheel "conical" (rail ignored; kw as conical_table), or a wheel
    ("s1002" or a file path) on a rail ("uic60"/"60e1" or a file path; default uic60), kw as
    profile_table. ValueError listing the valid names otherwise."""
    w = str(wheel).strip().lower() if not isinstance(wheel, Profile) else None
    if w == "conical":
        if rail not in (None, "", "knife-edge", "knife_edge"):
            raise ValueError(
                f"rail={rail!r}: the conical wheel runs on knife-edge rails; pass rail=None"
            )
        return conical_table(**kw)
    return profile_table(wheel=wheel, rail="uic60" if rail is None else rail, **kw)
