"""Batched physics for the vector environment: serial, GIL-free chunks of cars.

:func:`advance_many` advances cars ``lo..hi-1`` of a batch and records their outputs: per car
``model.advance_etdrk4`` (the exponential scheme: the vehicles' default and the only one the
environments run; it also fills the outputs at the final state) with the car's own integrator
workspace (kept between calls, as ``sim.runner.Simulation`` keeps its own). It replaced a numba
``parallel=True`` kernel: the caller runs contiguous chunks of the batch in its own threads
(``fcirw_gym.env.vector_env``), and a serial kernel compiles in a fraction of the time of a
parfor one (no gufunc, no threading layer) and needs no idle worker threads between calls
(docs/performance.md).

The on-disk numba cache of a function is invalidated only by edits of its own source file, but
the cached machine code of :func:`advance_many` contains ``model.advance_etdrk4`` and everything it
calls. The kernel is therefore built as a closure over a hash of the sources it is compiled
from: numba puts the closure's contents into the cache key, so an edit of the core or the
contact library compiles it afresh instead of loading a stale copy.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
from numba import njit

from fcirw_gym.core.model import N_STATE, WS_SHAPES, advance_etdrk4

_PACKAGE = Path(__file__).resolve().parent.parent
#: Directories whose Python sources the compiled batch kernel depends on (model.advance_etdrk4,
#: its layout constants, the creep laws and the contact-table columns).
_SOURCE_DIRS = ("core", "contact")


def source_stamp(package: Path = _PACKAGE) -> str:
    """sha256 (16 hex digits) of the Python sources in package's core/ and contact/ (package:
    the fcirw_gym directory)."""
    h = hashlib.sha256()
    for d in _SOURCE_DIRS:
        for p in sorted((package / d).glob("*.py")):
            h.update(p.name.encode())
            h.update(p.read_bytes())
    return h.hexdigest()[:16]


def _build(stamp: str):
    @njit(cache=True, nogil=True)
    def advance_many(
        lo, hi, X, U, Ps, ctabs, cy0s, cdys, trks, ts0s, tdss, dt, n_steps, y_limits, status,
        steps, wheel_out, ws_out, body_out, wss,
    ):  # fmt: skip
        """Advance cars lo..hi-1 of the batch by n_steps steps of dt [s]; record their outputs.

        Arrays: X (B, N_STATE) in place; U (B, N_INPUTS); Ps (B,
        N_PARAMS); ctabs (B, n_y, N_COLUMNS) on grids from cy0s step cdys [m]; trks (B, n_s,
        N_TRACK_COLUMNS) from ts0s step tdss [m]; y_limits (B,) [m]; status, steps (B,) int64
        receive advance()'s (status, steps_done); wheel_out, ws_out, body_out the outputs at
        the final state; wss the cars' integrator workspaces (``model.new_workspace(B)``: a
        tuple of arrays with a leading car axis), kept between calls (``model.reset_workspace(
        wss, c)`` when car c is reset). Cars whose status is nonzero on entry are
        skipped. Runs without the GIL, so threads can share a batch as long as their [lo, hi)
        ranges do not overlap.
        """
        stamp  # noqa: B018 - keeps the source hash in the closure, hence in the cache key
        no_drive = np.empty((0, 5))  # advance_etdrk4: u as it is, no state record
        no_states = np.empty((0, N_STATE))
        for c in range(lo, hi):
            if status[c] != 0:
                continue
            ws = (wss[0][c], wss[1][c], wss[2][c])
            st, done, _ = advance_etdrk4(
                X[c], U[c], Ps[c], ctabs[c], cy0s[c], cdys[c], trks[c], ts0s[c], tdss[c], dt,
                n_steps, y_limits[c], ws, wheel_out[c:c + 1], ws_out[c:c + 1],
                body_out[c:c + 1], no_drive, no_states,
            )  # fmt: skip
            status[c] = st
            steps[c] = done

    return advance_many


# advance_many unpacks a car's workspace element by element (numba cannot build the tuple in a
# loop): it must list every array of the workspace.
assert len(WS_SHAPES) == 3, "update the per-car workspace tuple in advance_many"

#: The sources' hash the kernel below is keyed by (taken at import).
STAMP = source_stamp()
advance_many = _build(STAMP)
