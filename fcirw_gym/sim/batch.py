"""Batched simulation: n cars, each with its own vehicle, contact table and track, advanced as one.

The split follows MuJoCo's model/data:

- :class:`BatchModel` is what stays fixed while a car runs its line (set by
  :meth:`BatchSimulation.load`): the packed vehicle parameters, the contact table, the track
  table, the lateral limit of the contact table, and what changes along the line
  (:class:`LineConditions`: friction patches, a speed profile);
- :class:`BatchData` is what every step changes: state, inputs, the outputs at the state, the
  integrator workspaces, the status and step count of the last advance, the time.

:meth:`BatchSimulation.advance` runs one stretch (a control period) for every car whose
``skip`` flag is off: the line conditions first (friction coefficient at the car centre, the
acceleration that follows the speed profile), then ``core.batch.advance_many`` (the exponential
integrator, GIL released) over contiguous chunks of the batch that this thread and a
``concurrent.futures`` pool of physics threads take in turn. Each car's arithmetic is
independent of the split and of the batch's size: a car gives bit for bit the same results in a
batch of one (the single environment) and in a batch of 64 (the vector environment).

Every array has a leading car axis; :meth:`BatchSimulation.car` is a view of one car (``x``,
``u``, ``params``, outputs, ``track``, ``vehicle``, ``t``) for code that reads or writes one car
(rendering, tests, diagnostics).
"""

from __future__ import annotations

import math
import os
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np

from fcirw_gym.contact.table import N_COLUMNS
from fcirw_gym.core import layout as L
from fcirw_gym.core import model as M
from fcirw_gym.core.batch import advance_many
from fcirw_gym.sim.track import Track
from fcirw_gym.sim.vehicle import Vehicle, check_actuator_step


def physics_threads() -> int:
    """Threads that share a batch's physics: NUMBA_NUM_THREADS (numba's default: the CPUs this
    process may run on), so the one knob users know for numba's parallelism still applies."""
    return max(1, int(numba.config.NUMBA_NUM_THREADS))


def chunk_bounds(n_cars: int, threads: int) -> list[int]:
    """Bounds of the contiguous chunks the physics threads take in turn: guided scheduling, each
    chunk half the remaining cars' share per thread (at least one car), so the first chunks are
    large and the last ones a car each. A thread that ends early (or starts late: a pool thread
    woken from sleep) waits for at most about one car, where with one fixed chunk per thread it
    would wait for up to a whole chunk."""
    bounds = [0]
    left = n_cars
    while left > 0:
        size = min(left, max(1, left // (2 * threads)))
        bounds.append(bounds[-1] + size)
        left -= size
    return bounds


# ---- what changes along a line -------------------------------------------------------------------
@dataclass(frozen=True)
class LineConditions:
    """What changes along one car's line, applied before each advance.

    friction: the line's wheel-rail friction coefficient [-] outside the patches;
    friction_patches: (k, 3) [start_m, end_m, mu] by car-centre track distance (the whole car
    switches at once: the core has one coefficient per car); speed_knots: (k, 2) [s_m, target
    speed m/s], followed with dV/dt = clip((v_target(s) - V) / speed_tau, +-max_accel) (k = 0:
    the speed input is left as the caller wrote it). speed_tau [s], max_accel [m/s^2].
    """

    friction: float
    friction_patches: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    speed_knots: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    speed_tau: float = 2.0
    max_accel: float = 0.8

    def __post_init__(self) -> None:
        fp = np.asarray(self.friction_patches, dtype=float).reshape(-1, 3)
        sk = np.asarray(self.speed_knots, dtype=float).reshape(-1, 2)
        object.__setattr__(self, "friction_patches", fp)
        object.__setattr__(self, "speed_knots", sk)
        if not (math.isfinite(self.friction) and self.friction > 0.0):
            raise ValueError(f"friction = {self.friction!r} is not allowed: must be > 0")
        if not np.all(np.isfinite(fp)) or np.any(fp[:, 2] <= 0.0) or np.any(fp[:, 1] < fp[:, 0]):
            raise ValueError(
                "friction_patches must be finite [start_m, end_m, mu] rows with end >= start "
                f"and mu > 0, got {fp.tolist()}"
            )
        if not np.all(np.isfinite(sk)) or (sk.shape[0] and np.any(np.diff(sk[:, 0]) < 0.0)):
            raise ValueError(f"speed_knots must be finite, s increasing, got {sk.tolist()}")
        if not (self.speed_tau > 0.0 and self.max_accel > 0.0):
            raise ValueError(
                f"speed_tau = {self.speed_tau!r} s and max_accel = {self.max_accel!r} m/s^2 "
                "must be > 0"
            )

    @property
    def varies(self) -> bool:
        """Whether anything changes along the line (else apply() is a no-op)."""
        return bool(self.friction_patches.shape[0] or self.speed_knots.shape[0])

    def friction_at(self, s_m: float) -> float:
        """The friction coefficient at car-centre track distance s_m [m]."""
        tab = self.friction_patches
        for k in range(tab.shape[0]):
            if tab[k, 0] <= s_m < tab[k, 1]:
                return float(tab[k, 2])
        return self.friction

    def apply(self, params: np.ndarray, u: np.ndarray, x: np.ndarray) -> None:
        """Write the friction coefficient at the car centre into the packed parameters (with
        patches) and the speed profile's acceleration into the inputs (with knots)."""
        if self.friction_patches.shape[0]:
            params[M.P_MU] = self.friction_at(x[L.S_POS])
        knots = self.speed_knots
        if knots.shape[0]:
            target = float(np.interp(x[L.S_POS], knots[:, 0], knots[:, 1]))
            a = (target - x[L.SPEED]) / self.speed_tau
            u[M.U_ACCEL] = min(max(a, -self.max_accel), self.max_accel)


# ---- model and data ------------------------------------------------------------------------------
class BatchModel:
    """What stays fixed while each car runs its line; one row (leading axis) per car.

    params (n, N_PARAMS): the packed vehicle parameters (``Vehicle.params``; the friction
    coefficient slot follows the line's patches); contact (n, rows, N_COLUMNS) on lateral grids
    from contact_y0 step contact_dy [m]; track (n, rows, N_TRACK_COLUMNS) from track_s0 step
    track_ds [m], track_rows (n,) the rows each car's track has (the rest repeat its last row);
    y_limit (n,) [m]: the contact table's lateral reach. vehicles, tracks, lines: the objects
    they were packed from.
    """

    def __init__(self, n: int, track_rows: int = 2) -> None:
        self.params = np.zeros((n, M.N_PARAMS))
        self.contact = np.zeros((n, 2, N_COLUMNS))
        self.contact_y0 = np.zeros(n)
        self.contact_dy = np.ones(n)
        self.track = np.zeros((n, max(2, int(track_rows)), L.N_TRACK_COLUMNS))
        self.track_rows = np.full(n, 2, dtype=np.int64)
        self.track_s0 = np.zeros(n)
        self.track_ds = np.ones(n)
        self.y_limit = np.zeros(n)
        self.vehicles: list[Vehicle | None] = [None] * n
        self.tracks: list[Track | None] = [None] * n
        self.lines: list[LineConditions | None] = [None] * n


class BatchData:
    """What every step changes; one row per car.

    x (n, N_STATE) state; u (n, N_INPUTS) inputs (normal-force commands [N], dV/dt [m/s^2]);
    wheel_out (n, 8, N_WHEEL_OUT), ws_out (n, 4, N_WS_OUT), body_out (n, 3, N_BODY_OUT): the
    outputs at x; workspace: the integrator's (kept between advances, so a run does not depend
    on how it is cut into calls); status (n,): 0 ran to the end, 1 non-finite state, 2 left
    the contact table (the last advance's; -1 marks a skipped car); steps (n,): steps done in
    the last advance; t (n,) [s]: simulated time since the car was loaded.
    """

    def __init__(self, n: int) -> None:
        self.x = np.zeros((n, L.N_STATE))
        self.u = np.zeros((n, M.N_INPUTS))
        self.wheel_out = np.zeros((n, 8, L.N_WHEEL_OUT))
        self.ws_out = np.zeros((n, 4, L.N_WS_OUT))
        self.body_out = np.zeros((n, 3, L.N_BODY_OUT))
        self.workspace = M.new_workspace(n)
        self.status = np.zeros(n, dtype=np.int64)
        self.steps = np.zeros(n, dtype=np.int64)
        self.t = np.zeros(n)


class CarView:
    """One car of a batch: views of its rows (x, u, params, outputs are writable views; a write
    changes the batch) and its vehicle, track and time. Properties, so a view stays right after
    the batch re-allocates its tables."""

    __slots__ = ("_sim", "_c")

    def __init__(self, sim: BatchSimulation, c: int) -> None:
        self._sim = sim
        self._c = c

    x = property(lambda self: self._sim.data.x[self._c])
    u = property(lambda self: self._sim.data.u[self._c])
    params = property(lambda self: self._sim.model.params[self._c])
    wheel_out = property(lambda self: self._sim.data.wheel_out[self._c])
    ws_out = property(lambda self: self._sim.data.ws_out[self._c])
    body_out = property(lambda self: self._sim.data.body_out[self._c])
    vehicle = property(lambda self: self._sim.model.vehicles[self._c])
    track = property(lambda self: self._sim.model.tracks[self._c])
    line = property(lambda self: self._sim.model.lines[self._c])
    t = property(lambda self: float(self._sim.data.t[self._c]))
    dt = property(lambda self: self._sim.dt)


# ---- the threads --------------------------------------------------------------------------------
class _Chunks:
    """Hands out the chunks of one advance, each to one thread (under a lock: a few microseconds
    a chunk, against the chunk's milliseconds without the GIL)."""

    __slots__ = ("_lock", "_next", "_n")

    def __init__(self, n: int) -> None:
        self._lock = threading.Lock()
        self._next = 0
        self._n = n

    def take(self) -> int:
        """The next chunk's index, or -1 when none is left."""
        with self._lock:
            k = self._next
            if k >= self._n:
                return -1
            self._next = k + 1
            return k

    def close(self) -> None:
        """No chunk is handed out any more (after an error)."""
        with self._lock:
            self._next = self._n


def _take_chunks(chunks: _Chunks, bounds: list[int], args: tuple[Any, ...]) -> None:
    """Advance chunks of the batch (GIL released) until none is left; on an error no other thread
    starts another chunk."""
    try:
        k = chunks.take()
        while k >= 0:
            advance_many(bounds[k], bounds[k + 1], *args)
            k = chunks.take()
    except BaseException:
        chunks.close()
        raise


# ---- the simulation -----------------------------------------------------------------------------
class BatchSimulation:
    """n cars advanced together with the exponential integrator (``core.batch``).

    dt: integration step [s]; track_rows: rows to allocate for the track tables up front (a
    longer track grows them, which re-allocates the model's table); threads: physics threads
    (default :func:`physics_threads`, at most n).
    """

    def __init__(self, n: int, dt: float, track_rows: int = 2, threads: int | None = None) -> None:
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n = {n!r} is not allowed: must be an int >= 1")
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and 1e-6 <= dt <= 5e-3):
            raise ValueError(f"dt = {dt!r} s is not allowed: must be in [1e-6, 5e-3] s")
        self.n = int(n)
        self.dt = float(dt)
        self.model = BatchModel(self.n, track_rows)
        self.data = BatchData(self.n)
        self.threads = max(1, min(self.n, physics_threads() if threads is None else int(threads)))
        self._bounds = chunk_bounds(self.n, self.threads)
        self._varying: set[int] = set()  # cars whose line conditions change along the line
        self._args: tuple[Any, ...] | None = None  # advance_many's arguments after (lo, hi, ...)
        self._n_steps = -1
        self._pool: ThreadPoolExecutor | None = None  # started on first use
        self._pool_pid = 0  # the process that started it (a forked child has the object only)

    # ---- cars ------------------------------------------------------------------------------------
    def load(
        self,
        c: int,
        vehicle: Vehicle,
        track: Track,
        x0: np.ndarray,
        line: LineConditions | None = None,
    ) -> None:
        """Put a car on its line at state x0: pack the vehicle, its contact table and the track
        into row c, start the integrator afresh, set the commands to the state's normal forces
        (dV/dt = 0) and compute the outputs at x0."""
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (L.N_STATE,) or not np.all(np.isfinite(x0)):
            raise ValueError(f"x0 must be {L.N_STATE} finite floats")
        if int(vehicle.params[M.P_SCHEME]) != M.SCHEME_ETDRK4:
            raise ValueError("BatchSimulation runs the exponential integrator (SCHEME_ETDRK4)")
        check_actuator_step(vehicle.config.actuator.time_constant, self.dt)
        m, d = self.model, self.data
        tab = vehicle.table
        m.contact = self._fit(m.contact, c, tab.values)
        m.contact_y0[c], m.contact_dy[c] = tab.y_min, tab.dy
        m.track = self._fit(m.track, c, track.values)
        m.track_rows[c] = track.values.shape[0]
        m.track_s0[c], m.track_ds[c] = track.s0, track.ds
        m.y_limit[c] = vehicle.y_limit
        m.params[c] = vehicle.params
        m.vehicles[c], m.tracks[c] = vehicle, track
        m.lines[c] = line
        self._varying.discard(c)
        if line is not None and line.varies:
            self._varying.add(c)
        d.x[c] = x0
        M.reset_workspace(d.workspace, c)
        d.u[c] = 0.0
        d.u[c, M.U_NORMAL_CMD0 : M.U_NORMAL_CMD0 + 4] = x0[L.NORMAL0 : L.NORMAL0 + 4]
        d.status[c] = 0
        d.steps[c] = 0
        d.t[c] = 0.0
        M.outputs(
            d.x[c], d.u[c], m.params[c], m.contact[c], m.contact_y0[c], m.contact_dy[c],
            m.track[c], m.track_s0[c], m.track_ds[c], d.wheel_out[c], d.ws_out[c],
            d.body_out[c], tuple(w[c] for w in d.workspace),
        )  # fmt: skip

    def _fit(self, stack: np.ndarray, c: int, values: np.ndarray) -> np.ndarray:
        """stack (n, rows, k) with values in row c, padded by repeating its last row. A batch
        of one is cut to the table exactly; a larger batch only grows (a new array), so that
        cars loaded later do not re-allocate it as longer tracks turn up."""
        rows = values.shape[0]
        if self.n == 1 and stack.shape[1] != rows:
            stack = np.empty((1, rows, stack.shape[2]))
            self._args = None
        elif stack.shape[1] < rows:
            extra = np.repeat(stack[:, -1:, :], rows - stack.shape[1], axis=1)
            stack = np.ascontiguousarray(np.concatenate([stack, extra], axis=1))
            self._args = None
        stack[c, :rows] = values
        stack[c, rows:] = values[-1]
        return stack

    def car(self, c: int) -> CarView:
        """A view of car c."""
        if not 0 <= c < self.n:
            raise IndexError(f"car {c} is not in a batch of {self.n}")
        return CarView(self, c)

    @property
    def track_tables(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(track (n, rows, cols), track_rows (n,), track_s0 (n,), track_ds (n,)): the whole
        stack, no copy (a car's lookups use its own row count)."""
        m = self.model
        return m.track, m.track_rows, m.track_s0, m.track_ds

    # ---- stepping --------------------------------------------------------------------------------
    def advance(self, n_steps: int, skip: np.ndarray | None = None) -> None:
        """Advance every car not in skip (bool (n,)) by n_steps steps of dt, at the inputs u
        holds (after the line conditions); data.status, data.steps and data.t receive the
        outcome, the outputs are those at the final state. A skipped car keeps its state and
        gets status -1."""
        d = self.data
        args = self._bound_args(n_steps)
        if self.n == 1:  # the single environment's step: as little Python as possible
            if skip is not None and skip[0]:
                d.status[0] = -1
                d.steps[0] = 0
                return
            d.status[0] = 0
            if self._varying:
                self.model.lines[0].apply(self.model.params[0], d.u[0], d.x[0])  # type: ignore[union-attr]
            advance_many(0, 1, *args)
            return
        d.status[:] = 0
        if skip is not None:
            d.status[skip] = -1  # advance_many skips cars with a non-zero status
        d.steps[:] = 0
        m = self.model
        for c in self._varying:
            m.lines[c].apply(m.params[c], d.u[c], d.x[c])  # type: ignore[union-attr]
        self._run(args)

    def _bound_args(self, n_steps: int) -> tuple[Any, ...]:
        """advance_many's arguments after (lo, hi), bound to the arrays held now (re-bound after
        load re-allocates a table, or for another n_steps)."""
        if self._args is None or n_steps != self._n_steps:
            if not (isinstance(n_steps, (int, np.integer)) and n_steps >= 0):
                raise ValueError(f"n_steps = {n_steps!r} is not allowed: must be an integer >= 0")
            m, d = self.model, self.data
            self._args = (
                d.x, d.u, m.params, m.contact, m.contact_y0, m.contact_dy, m.track, m.track_s0,
                m.track_ds, self.dt, int(n_steps), m.y_limit, d.status, d.steps, d.t,
                d.wheel_out, d.ws_out, d.body_out, d.workspace,
            )  # fmt: skip
            self._n_steps = int(n_steps)
        return self._args

    def _run(self, args: tuple[Any, ...]) -> None:
        """advance_many over the batch's chunks, taken in turn by this thread and the pool's:
        a thread that starts late (woken from sleep) or is slowed down by other load takes
        fewer chunks instead of holding the step up."""
        if self.threads == 1:
            advance_many(0, self.n, *args)
            return
        pool = self._physics_pool()
        chunks = _Chunks(len(self._bounds) - 1)
        futures: list[Future[None]] = []
        try:
            for _ in range(self.threads - 1):
                futures.append(pool.submit(_take_chunks, chunks, self._bounds, args))
            _take_chunks(chunks, self._bounds, args)
        finally:
            # The arrays stay in use until every chunk taken has ended (also when this thread's
            # chunk raised, or an interrupt came): let no thread take another, wait for all,
            # then raise the first error. A task no thread has started yet is cancelled (no
            # chunk is left for it): this thread does not wait for a worker to wake up.
            error: BaseException | None = None
            for f in futures:
                if f.cancel():
                    continue
                while True:
                    try:
                        f.result()
                        break
                    except BaseException as e:  # noqa: BLE001 - re-raised below
                        chunks.close()
                        error = error or e
                        if f.done():
                            break  # its error; else an interrupt came: wait on
            if error is not None:
                raise error

    def _physics_pool(self) -> ThreadPoolExecutor:
        """The pool of threads - 1 physics threads, started on first use in this process (a
        forked child, or an unpickled copy, starts its own; a child drops the parent's object
        without touching it: its threads are not in the child)."""
        pid = os.getpid()
        if self._pool is None or self._pool_pid != pid:
            self._pool = ThreadPoolExecutor(
                max_workers=self.threads - 1, thread_name_prefix="fcirw-physics"
            )
            self._pool_pid = pid
        return self._pool

    def close(self) -> None:
        """Stop the physics threads (a later advance starts them again)."""
        pool = getattr(self, "_pool", None)
        if pool is not None:
            if self._pool_pid == os.getpid():
                pool.shutdown(wait=True)
            self._pool = None

    def __getstate__(self) -> dict[str, Any]:
        # Threads are not copied or pickled (a copy starts its own pool on first use), and the
        # bound arguments refer to this object's arrays (a copy binds its own).
        state = self.__dict__.copy()
        state["_pool"] = None
        state["_pool_pid"] = 0
        state["_args"] = None
        return state
