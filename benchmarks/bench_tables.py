"""Contact-table builds of the service fleet: the vectorised Hertz solve against the scalar one,
side by side in one run.

    python benchmarks/bench_tables.py [--tables 12] [--resets 40]

The service fleet draws a worn-wheel conicity per line, so every reset builds a conical table
(``fcirw_gym.contact.table.conical_table``): 1600 rows of Hertz ellipses per wheel. The table's
Hertz columns are solved for all rows at once (``hertz_coefficients_array``: scipy's newton on
an array); the reference is the row-by-row scalar solve (brentq) the tables used before,
reproduced here. Builds alternate between the two (this machine's speed drifts within
minutes), and the median ratio is printed, with the largest relative difference of the Hertz
columns. Then the service fleet's resets per second with the present code.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # run as a script: make the repository importable
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from fcirw_gym.contact import table as T  # noqa: E402
from fcirw_gym.contact.hertz import hertz_coefficients  # noqa: E402


def _scalar_fill(tab: np.ndarray, curv: np.ndarray, young_modulus: float, poisson: float) -> None:
    """The row-by-row fill of the Hertz and shape columns (the reference)."""
    ck = np.empty(4)
    for i in range(tab.shape[0]):
        for side in range(2):
            a, b = hertz_coefficients(
                float(curv[i, 2 * side]), float(curv[i, 2 * side + 1]), young_modulus, poisson
            )
            tab[i, T.A_COEF_L + side] = a
            tab[i, T.B_COEF_L + side] = b
            T.shape_columns(tab, i, side, poisson, ck)


def _build(conicity: float, scalar: bool) -> tuple[float, Any]:
    fill = T.fill_elastic_columns
    if scalar:
        T.fill_elastic_columns = _scalar_fill
    try:
        t = time.perf_counter()
        tab = T.conical_table(conicity=conicity)
        return time.perf_counter() - t, tab
    finally:
        T.fill_elastic_columns = fill


def run(tables: int, resets: int) -> dict[str, float]:
    rng = np.random.default_rng(0)
    ratios, diff = [], 0.0
    t_vec, t_sca = [], []
    for k in range(tables):
        lam = float(rng.uniform(0.05, 0.5))
        order = (False, True) if k % 2 == 0 else (True, False)
        got: dict[bool, Any] = {}
        for scalar in order:
            dt, tab = _build(lam, scalar)
            got[scalar] = (dt, tab)
        t_vec.append(got[False][0])
        t_sca.append(got[True][0])
        ratios.append(got[True][0] / got[False][0])
        cols = [T.A_COEF_L, T.A_COEF_L + 1, T.B_COEF_L, T.B_COEF_L + 1]
        a = np.asarray(got[False][1].values)[:, cols]
        b = np.asarray(got[True][1].values)[:, cols]
        diff = max(diff, float(np.max(np.abs(a / b - 1.0))))
    out = {
        "table_ms_vectorised": 1e3 * statistics.median(t_vec),
        "table_ms_scalar": 1e3 * statistics.median(t_sca),
        "speedup_median": statistics.median(ratios),
        "hertz_max_rel_diff": diff,
    }
    if resets > 0:
        from fcirw_gym.env import FCIRWEnv

        env = FCIRWEnv(fleet="service")
        env.reset(seed=0)
        t = time.perf_counter()
        for i in range(resets):
            env.reset(seed=i + 1)
        out["service_resets_per_s"] = resets / (time.perf_counter() - t)
        env.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tables", type=int, default=12, help="conical tables per method")
    ap.add_argument("--resets", type=int, default=40, help="service-fleet resets (0: skip)")
    args = ap.parse_args()
    r = run(args.tables, args.resets)
    print(
        f"conical table build, median of {args.tables}: vectorised "
        f"{r['table_ms_vectorised']:.1f} ms, scalar {r['table_ms_scalar']:.1f} ms, "
        f"speed-up {r['speedup_median']:.1f}x (side by side); Hertz columns agree to "
        f"{r['hertz_max_rel_diff']:.1e} relative"
    )
    if "service_resets_per_s" in r:
        print(f"service fleet: {r['service_resets_per_s']:.0f} resets/s")


if __name__ == "__main__":
    main()
