"""Equivalence guards for performance work on the compiled core (docs/performance.md).

Every fast path must give the same numbers as the plain one (the batched integrator against the
single-car one is in tests/test_batch.py): the stepwise runner as one long advance, and the
allocating derivative as the in-place rhs. Tolerance 1e-10 relative (in practice these are
bit-identical). No test here measures time.
"""

import numpy as np
import pytest

from fcirw_gym.core import layout as L
from fcirw_gym.core import model as M
from fcirw_gym.sim.runner import Simulation
from fcirw_gym.sim.track import Irregularity, Straight, build_track
from fcirw_gym.sim.vehicle import ContactSettings, Vehicle, VehicleConfig

RTOL = 1e-10


@pytest.fixture(scope="module")
def track():
    irr = Irregularity("german_high_speed_low", seed=3, start_m=0.0, end_m=150.0)
    return build_track([Straight(200.0)], irregularity=irr)


def _vehicle(kind, law="polach"):
    return Vehicle(
        VehicleConfig(wheelset_kind=kind, contact=ContactSettings(profile="conical", creep_law=law))
    )


def _close(a, b):
    scale = np.maximum(np.abs(a), np.abs(b))
    scale = np.where(scale > 0.0, scale, 1.0)
    return float(np.max(np.abs(a - b) / scale))


@pytest.mark.parametrize("law", ["linear", "shen_hedrick_elkins", "polach"])
def test_stepwise_runner_equals_one_long_advance(law, track):
    veh = _vehicle("fcirw", law)
    a = Simulation(veh, track, speed=50.0)
    b = Simulation(veh, track, speed=50.0)
    for _ in range(10):
        assert a.advance(20) == (0, 20)
    assert b.advance(200) == (0, 200)
    assert _close(a.x, b.x) <= RTOL
    assert abs(a.t - b.t) < 1e-12


def test_derivative_equals_outputs_derivative(track):
    veh = _vehicle("fcirw")
    sim = Simulation(veh, track, speed=60.0)
    sim.advance(400)
    tab = veh.table
    common = (sim.x, sim.u, veh.params, tab.values, tab.y_min, tab.dy, sim._trk, track.s0,
              track.ds)  # fmt: skip
    d1 = M.derivative(*common)
    ws = M.new_workspace()
    M.outputs(*common, sim.wheel_out, sim.ws_out, sim.body_out, ws)
    d2 = M.workspace_part(ws, "stages")[0]
    assert np.all(np.isfinite(d1))
    assert _close(d1, d2) <= RTOL


def _periods(sim, cmds, forget):
    """Control periods as the environments run them: new commands, advance, outputs. forget:
    make each advance recompute its first derivative (the plain path)."""
    hdr = M.workspace_part(sim._ws, "hdr")
    for cmd in cmds:
        sim.set_inputs(cmd)
        if forget:
            hdr[2] = 0.0
        assert sim.advance(10)[0] == 0
        sim.compute_outputs()
    return sim.x.copy(), sim.wheel_out.copy()


@pytest.mark.parametrize("kind", ["rigid", "irw", "fcirw"])
def test_first_stage_reuse_of_the_outputs_derivative_is_exact(kind, track):
    """advance_etdrk4 takes its first stage's derivative from outputs() when only the
    normal-force commands changed since: the same numbers bit for bit as computing it."""
    veh = _vehicle(kind)
    rng = np.random.default_rng(5)
    cmds = rng.uniform(0.0, veh.params[M.P_N_MAX], (30, 4))
    a = Simulation(veh, track, speed=50.0)
    b = Simulation(veh, track, speed=50.0)
    xa, wa = _periods(a, cmds, forget=False)
    xb, wb = _periods(b, cmds, forget=True)
    assert np.array_equal(xa, xb) and np.array_equal(wa, wb)
    assert M.workspace_part(a._ws, "hdr")[2] == 1.0  # outputs() left its derivative


@pytest.mark.parametrize("change", ["state", "accel", "params"])
def test_first_stage_reuse_is_refused_after_a_change(change, track):
    """A changed state, acceleration input or parameter after outputs() makes the next advance
    recompute its first derivative: the result equals the plain path's, not a stale one."""
    veh = _vehicle("fcirw")
    runs = []
    for forget in (False, True):
        sim = Simulation(veh, track, speed=50.0)
        sim.advance(50)
        sim.compute_outputs()
        if change == "state":
            sim.x[M.WS0] += 1e-4
        elif change == "accel":
            sim.set_inputs(sim.u[:4].copy(), accel=0.5)
        else:
            sim.params = sim.params.copy()
            sim.params[M.P_KPY] *= 1.5
        if forget:
            M.workspace_part(sim._ws, "hdr")[2] = 0.0
        sim.advance(20)
        runs.append(sim.x.copy())
    assert np.array_equal(runs[0], runs[1])


def _reference_run(veh, track, v_of_t, cmds, x0, dt, n_out, n_sub):
    """simulate()'s loop written with Simulation's public steps (set_inputs, advance,
    compute_outputs) and copies: what its leaner loop must reproduce."""
    sim = Simulation(veh, track, v_of_t(0.0), dt=dt, initial_state=x0)
    if x0 is None:
        sim.x[M.NORMAL0 : M.NORMAL0 + 4] = cmds[0]
    out_dt = n_sub * sim.dt
    ts, xs, wheels = [], [], []

    def record():
        sim.compute_outputs()
        ts.append(sim.t)
        xs.append(sim.x.copy())
        wheels.append(sim.wheel_out.copy())

    sim.set_inputs(cmds[0])
    record()
    for k in range(n_out):
        accel = (v_of_t(sim.t + out_dt) - sim.x[L.SPEED]) / out_dt
        sim.set_inputs(cmds[k], accel)
        status, _ = sim.advance(n_sub)
        record()
        if status != 0:
            break
    return np.array(ts), np.array(xs), np.array(wheels)


@pytest.mark.parametrize(
    "case",
    ["constant", "speed_profile", "schedule", "derails", "progress", "derails_progress", "stop"],
)
def test_simulate_loop_equals_the_simulation_steps(case, track):
    """simulate() has the kernel run its intervals, writing the outputs and states into its
    records (in one call, or in chunks of 1 % under a progress bar; a stop_when callable runs
    them one call each): the same records, bit for bit, as the Simulation's own steps, also
    for a run that ends early by derailment."""
    from fcirw_gym.sim.runner import simulate

    veh = _vehicle("fcirw")
    n_out, dt = 100, 1e-3
    cmds = np.broadcast_to(veh.default_normal_force(), (n_out, 4)).copy()
    x0 = None
    kw: dict = {}
    v_of_t = lambda t: 50.0  # noqa: E731
    speed: object = 50.0
    if case == "speed_profile":
        speed = (np.array([0.0, 1.0]), np.array([45.0, 55.0]))
        v_of_t = lambda t: float(np.interp(t, [0.0, 1.0], [45.0, 55.0]))  # noqa: E731
    elif case == "schedule":
        cmds = np.random.default_rng(2).uniform(0.0, veh.params[M.P_N_MAX], (n_out, 4))
        kw["normal_force"] = cmds
    elif case.startswith("derails"):
        x0 = veh.initial_state(50.0, normal_force=cmds[0])
        x0[M.WS0] = 0.9 * veh.y_limit
        x0[M.VEL + M.WS0] = 2.0  # m/s towards the flange: off the table within the run
        kw["initial_state"] = x0
    if case.endswith("progress"):
        kw["progress"] = True
    elif case == "stop":
        kw["stop_when"] = lambda t, x: False
    res = simulate(veh, track, speed, 1.0, dt=dt, raise_on_failure=False, **kw)
    ts, xs, wheels = _reference_run(veh, track, v_of_t, cmds, x0, dt, n_out, 10)
    assert (res.status == "derailed") == case.startswith("derails")
    if case.startswith("derails"):
        assert 1 < len(res.t) < n_out + 1  # it ended inside the run
    assert np.array_equal(res.t, ts) and np.array_equal(res.state, xs)
    assert np.array_equal(res.wheel, wheels)


@pytest.mark.parametrize("integrator", ["etdrk4", "rk4"])
def test_control_period_equals_its_three_steps(integrator, track):
    """Simulation.control_period (the environments' step) is set_inputs(cmd, 0), advance and
    compute_outputs in one call: the same state and outputs bit for bit."""
    veh = _vehicle("fcirw")
    cmds = np.random.default_rng(4).uniform(0.0, veh.params[M.P_N_MAX], (20, 4))
    a = Simulation(veh, track, speed=50.0, integrator=integrator)
    b = Simulation(veh, track, speed=50.0, integrator=integrator)
    for cmd in cmds:
        assert a.control_period(cmd, 6) == (0, 6)
        b.set_inputs(cmd, 0.0)
        assert b.advance(6) == (0, 6)
        b.compute_outputs()
    assert np.array_equal(a.x, b.x) and a.t == b.t
    assert np.array_equal(a.wheel_out, b.wheel_out) and np.array_equal(a.ws_out, b.ws_out)
    assert np.array_equal(a.body_out, b.body_out)


@pytest.mark.parametrize("integrator", ["etdrk4", "rk4"])
def test_period_stepper_equals_control_period(integrator, track):
    """Simulation.period_stepper (the single environment's step, bound once) is advance with
    fresh outputs at the inputs u holds: control_period's state, time and outputs bit for bit;
    it sees the bound arrays changed in place; n_steps is checked."""
    veh = _vehicle("fcirw")
    cmds = np.random.default_rng(6).uniform(0.0, veh.params[M.P_N_MAX], (20, 4))
    a = Simulation(veh, track, speed=50.0, integrator=integrator)
    b = Simulation(veh, track, speed=50.0, integrator=integrator)
    run = b.period_stepper(6)
    for k, cmd in enumerate(cmds):
        if k == 10:  # an in-place change of the bound state is seen
            a.x[M.WS0] += 1e-4
            b.x[M.WS0] += 1e-4
        assert a.control_period(cmd, 6) == (0, 6)
        b.u[M.U_NORMAL_CMD0 : M.U_NORMAL_CMD0 + 4] = cmd
        b.u[M.U_ACCEL] = 0.0
        assert run() == (0, 6)
    assert np.array_equal(a.x, b.x) and a.t == b.t
    assert np.array_equal(a.wheel_out, b.wheel_out) and np.array_equal(a.ws_out, b.ws_out)
    assert np.array_equal(a.body_out, b.body_out)
    for bad in (-1, 2.5, "6"):
        with pytest.raises(ValueError, match="n_steps"):
            b.period_stepper(bad)
