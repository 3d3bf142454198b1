"""The environment's default integration step (docs/performance.md, "The environment's step").

The default is the largest step dividing the control period that is at most 1/600 s and at most
0.4 ms per 10 km/h of the slowest speed the episodes can run at. These tests check the rule and
that episodes at the default step stay within 1 % of a four times finer step where the step
matters most: the flange's Y/Q in a curve at 290 km/h and the wear power at 10 km/h. No test
measures time.
"""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest

import fcirw_gym  # noqa: F401  (registers the ids)
from fcirw_gym.core import layout as L
from fcirw_gym.core import model as M
from fcirw_gym.env import _engine as E
from fcirw_gym.env.scenarios import RANDOM_SPEED_KMH
from fcirw_gym.sim.runner import Simulation
from fcirw_gym.sim.track import Irregularity, Straight, build_track
from fcirw_gym.sim.vehicle import ContactSettings, Vehicle, VehicleConfig


@pytest.mark.parametrize(
    ("kwargs", "dt"),
    [
        ({}, 1.0 / 600.0),  # random scenarios: 80 km/h and up
        ({"scenario": "paper_reset"}, 1.0 / 600.0),  # 60 km/h
        ({"speed_kmh": 10.0}, 0.01 / 25),  # 0.4 ms
        ({"speed_kmh": 20.0}, 0.01 / 13),  # cap 0.8 ms
        ({"scenario": "paper_curving", "speed_kmh": 30.0}, 0.01 / 9),  # the override decides
        ({"control_period": 0.02}, 0.02 / 12),
        ({"dt": 5e-4}, 5e-4),  # an explicit step is kept
    ],
)
def test_default_step_rule(kwargs, dt):
    r = E.resolve(kwargs)
    assert math.isclose(r.s.dt, dt, rel_tol=1e-12)
    assert math.isclose(r.n_sub * r.s.dt, r.period, rel_tol=1e-12)


def test_a_large_explicit_step_at_low_speed_warns():
    with pytest.warns(UserWarning, match="dt = 0.002 s is more than twice"):
        E.resolve({"speed_kmh": 10.0, "dt": 2e-3})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        E.resolve({"speed_kmh": 10.0, "dt": 5e-4})  # within twice the cap: quiet
        E.resolve({"dt": 2e-3})  # 80 km/h and up: the cap is 1/600 s


def test_default_step_caps():
    cap = min(E.DEFAULT_MAX_DT, E.DEFAULT_DT_PER_SPEED * RANDOM_SPEED_KMH[0] / 3.6)
    assert E.resolve({}).s.dt <= cap
    for v in (10.0, 12.5, 17.0, 33.0, 41.0, 600.0):
        dt = E.default_dt(0.01, v)
        assert dt <= min(E.DEFAULT_MAX_DT, E.DEFAULT_DT_PER_SPEED * v / 3.6) * (1 + 1e-12)
        n = round(0.01 / dt)
        assert math.isclose(n * dt, 0.01, rel_tol=1e-12)
        # ... and the largest such step: one fewer step per period would break a cap.
        if n > 1:
            assert 0.01 / (n - 1) > min(E.DEFAULT_MAX_DT, E.DEFAULT_DT_PER_SPEED * v / 3.6)


def _episode(dt_factor: float, **kw):
    """Mean wear power, RMS y_rel and peak Y/Q of a passive FCIRW episode at the default step
    divided by dt_factor."""
    dt = E.resolve(kw).s.dt / dt_factor
    env = gym.make("FCIRW-v0", dt=dt, **kw)
    env.reset(seed=0)
    a = np.full(env.action_space.shape, env.unwrapped.command_to_action(1500.0), np.float32)
    wear = y2 = 0.0
    yq = 0.0
    n = 0
    done = False
    while not done:
        _, _, term, trunc, info = env.step(a)
        done = term or trunc
        wear += info["wear_power"]
        y2 += float(np.mean(info["y_rel"] ** 2))
        yq = max(yq, info["yq_max"])
        n += 1
    env.close()
    return np.array([wear / n, math.sqrt(y2 / n), yq])


@pytest.mark.parametrize(
    "kw",
    [
        # Flange contact at 290 km/h: the peak Y/Q asks for micrometre accuracy at the flange.
        {"scenario": "paper_curving", "duration_s": 6.0},
        # Low speed: the creep damping left in the explicit part grows as 1 / V.
        {"scenario": "mixed_line", "speed_kmh": 10.0, "duration_s": 3.0},
        {"scenario": "mixed_line", "speed_kmh": 25.0, "duration_s": 3.0},
    ],
    ids=["paper_curving", "mixed_line_10kmh", "mixed_line_25kmh"],
)
def test_default_step_is_within_1_percent_of_a_four_times_finer_one(kw):
    coarse = _episode(1.0, **kw)
    fine = _episode(4.0, **kw)
    np.testing.assert_allclose(coarse, fine, rtol=0.01)


def test_lateral_creep_damping_is_in_the_linear_part():
    """Regression: the lateral velocity's creep-damping rate must enter the linear part at the
    first step of a new workspace (a held value of inf once kept it out for good, and the
    environment's wear power at 10 km/h came out 25 times too high at 1 ms)."""
    veh = Vehicle(VehicleConfig(wheelset_kind="fcirw", contact=ContactSettings(profile="s1002")))
    irr = Irregularity("german_high_speed_low", seed=1, start_m=10.0, end_m=250.0)
    trk = build_track([Straight(300.0)], irregularity=irr)
    v = 60.0 / 3.6
    sim = Simulation(veh, trk, v, dt=1e-3)
    sim.advance(1)
    c = M.workspace_part(sim._ws, "diag")[0]
    rates = np.array([c[L.VEL + L.WS0 + 2 * i] for i in range(4)])
    # -(f22_L + f22_R) / (V m) - 2 c_py / m, with f22 = G a b C22 at the nominal load: order
    # -10^2..-10^3 1/s at 60 km/h; all four wheelsets alike on straight track.
    m_ws = veh.params[M.P_M_WS]
    assert np.all(rates < -2.0 * veh.params[M.P_CPY] / m_ws)
    assert np.all(rates < -100.0)
    np.testing.assert_allclose(rates, rates[0], rtol=0.1)
