"""FCIRWEnv: API conformance, determinism, equivalence with the runner, bad input."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import fcirw_gym  # noqa: F401  (registers the ids)
from fcirw_gym.core import layout as L
from fcirw_gym.env import FCIRWEnv
from fcirw_gym.env.registration import ENV_IDS
from fcirw_gym.params import VehicleParams
from fcirw_gym.sim.runner import simulate
from fcirw_gym.sim.vehicle import ContactSettings, Vehicle, VehicleConfig

SHORT = {"duration_s": 0.3}


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_checkers_pass_for_every_id(env_id: str) -> None:
    env = gym.make(env_id, **SHORT)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # checker hints about unbounded-free Box etc.
        gym_check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(FCIRWEnv(action_mode=ENV_IDS[env_id]["action_mode"], **SHORT), warn=False)
    assert env.action_space.shape == (
        {"per_wheelset": 4, "per_bogie": 2, "shared": 1}[ENV_IDS[env_id]["action_mode"]],
    )
    env.close()


def test_full_observation_and_noise_delay_pass_checker() -> None:
    env = FCIRWEnv(observation="full", obs_noise=0.05, obs_delay=2, **SHORT)
    gym_check_env(env, skip_render_check=True)
    assert env.observation_space.shape == (len(env.observation_elements),)


def _rollout(env: gym.Env, seed: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    os_, rs = [obs], []
    for _ in range(n):
        obs, r, te, tr, _ = env.step(rng.uniform(-1, 1, env.action_space.shape))
        os_.append(obs)
        rs.append(r)
        if te or tr:
            obs, _ = env.reset()
    return np.array(os_), np.array(rs)


def test_same_seed_same_episode_in_process() -> None:
    kw = {"obs_noise": 0.1, "initial_offset_mm": 2.0, "duration_s": 0.5}
    a = _rollout(FCIRWEnv(**kw), 7, 80)
    b = _rollout(FCIRWEnv(**kw), 7, 80)
    c = _rollout(FCIRWEnv(**kw), 8, 80)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])


_SCRIPT = """
import hashlib, numpy as np, gymnasium as gym
env = gym.make("fcirw_gym:FCIRW-v0", obs_noise=0.1, initial_offset_mm=2.0, duration_s=0.5)
obs, _ = env.reset(seed=7)
rng = np.random.default_rng(7)
h = hashlib.sha256(obs.tobytes())
for _ in range(80):
    obs, r, te, tr, _ = env.step(rng.uniform(-1, 1, 4))
    h.update(obs.tobytes()); h.update(np.float64(r).tobytes())
    if te or tr:
        obs, _ = env.reset()
print(h.hexdigest())
"""


def test_same_seed_same_episode_across_processes() -> None:
    """Two fresh interpreters and this one give byte-identical episodes: the same machine and
    library versions (numba compiles for the host CPU; across CPUs results may move in the last
    bits)."""
    # The subprocess also shows that make("fcirw_gym:...") works without a prior import.
    out = [
        subprocess.run([sys.executable, "-c", _SCRIPT], capture_output=True, text=True, check=True)
        .stdout.strip()
        .splitlines()[-1]
        for _ in range(2)
    ]
    import hashlib

    env = gym.make("FCIRW-v0", obs_noise=0.1, initial_offset_mm=2.0, duration_s=0.5)
    obs, _ = env.reset(seed=7)
    rng = np.random.default_rng(7)
    h = hashlib.sha256(obs.tobytes())
    for _ in range(80):
        obs, r, te, tr, _ = env.step(rng.uniform(-1, 1, 4))
        h.update(obs.tobytes())
        h.update(np.float64(r).tobytes())
        if te or tr:
            obs, _ = env.reset()
    assert out[0] == out[1] == h.hexdigest()


# Actions -0.75 and 0.5 are exact in float32, so the commands are exactly these forces.
@pytest.mark.parametrize("normal_force", [2500.0, 15000.0])
def test_constant_action_reproduces_simulate(normal_force: float) -> None:
    scenario = {
        "name": "eq",
        "sections": [
            {"type": "straight", "length_m": 100.0},
            {"type": "curve", "radius_m": 1200.0, "length_m": 300.0, "cant_mm": 100.0},
        ],
        "speed_kmh": 180.0,
        "irregularity": {"spectrum": "german_high_speed_low", "seed": 4},
        "friction_coefficient": 0.27,
        "duration_s": 1.0,
    }
    env = FCIRWEnv(scenario=scenario, action_mode="shared")
    env.reset(seed=0)
    car = env.car
    x0 = env.sim.x.copy()
    states, ws = [], []
    action = env.command_to_action(normal_force)
    while True:
        _, _, te, tr, info = env.step(action)
        states.append(env.sim.x.copy())
        ws.append(env.sim.ws_out.copy())
        if te or tr:
            break
    vehicle = Vehicle(
        VehicleConfig(contact=ContactSettings(profile=env._r.profile, friction_coefficient=0.27))
    )
    res = simulate(
        vehicle, car.track, car.speed, duration=len(states) * 0.01, normal_force=normal_force,
        output_dt=0.01, initial_state=x0, dt=env.settings.dt,
    )  # fmt: skip
    assert res.state.shape[0] == len(states) + 1
    assert np.array_equal(res.state[1:], np.array(states))
    assert np.array_equal(res.wheelset[1:], np.array(ws))
    assert info["normal_force"] == pytest.approx(res.state[-1, L.NORMAL0 : L.NORMAL0 + 4])


def test_bad_actions() -> None:
    env = FCIRWEnv(**SHORT)
    env.reset(seed=0)
    for bad in ([np.nan, 0, 0, 0], [np.inf, 0, 0, 0], [0.0, 0.0], np.zeros((2, 4))):
        with pytest.raises(ValueError):
            env.step(np.array(bad, dtype=float))
    # Out of range is clipped: the same as the bound.
    a = FCIRWEnv(**SHORT)
    b = FCIRWEnv(**SHORT)
    a.reset(seed=1)
    b.reset(seed=1)
    oa = a.step(np.array([5.0, -7.0, 1.0, -1.0]))
    ob = b.step(np.array([1.0, -1.0, 1.0, -1.0]))
    assert np.array_equal(oa[0], ob[0]) and oa[1] == ob[1]
    assert oa[4]["normal_force_cmd"].tolist() == [20000.0, 0.0, 20000.0, 0.0]


def test_action_forms_agree_and_infos_do_not_share_memory() -> None:
    """The float-array fast path of the action map gives what every other accepted form gives;
    the info arrays are views of buffers made afresh every step, so no two steps share memory."""
    forms = (
        lambda a: a.astype(np.float32),  # what the action space samples (fast path)
        lambda a: a.astype(np.float64),
        lambda a: a.tolist(),
    )
    acts = np.random.default_rng(5).uniform(-1.2, 1.2, (6, 4)).astype(np.float32)
    runs = []
    for form in forms:
        env = FCIRWEnv(**SHORT)
        env.reset(seed=2)
        runs.append([env.step(form(a)) for a in acts])
    for run in runs[1:]:
        for (o0, r0, *_, i0), (o1, r1, *_, i1) in zip(runs[0], run, strict=True):
            assert np.array_equal(o0, o1) and r0 == r1
            assert np.array_equal(i0["normal_force_cmd"], i1["normal_force_cmd"])
    steps = runs[0]
    for (_, *_, i0), (o1, *_, i1) in zip(steps[:-1], steps[1:], strict=True):
        for key in ("y_rel", "yq", "normal_force_cmd", "flange_contact"):
            assert not np.shares_memory(i0[key], i1[key])
            assert not np.shares_memory(i0[key], o1)
    env = FCIRWEnv(**SHORT)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.array([0.0, np.nan, 0.0, 0.0], dtype=np.float32))


def test_bad_settings_list_valid_choices() -> None:
    with pytest.raises(ValueError, match="paper_curving"):
        FCIRWEnv(scenario="no_such_line")
    with pytest.raises(ValueError, match="action_mode"):
        FCIRWEnv(bogus=1)
    with pytest.raises(ValueError, match="per_bogie"):
        FCIRWEnv(action_mode="left_only")
    with pytest.raises(ValueError, match="wear"):
        FCIRWEnv(reward_weights={"comfort": 1.0})
    with pytest.raises(ValueError, match="control_period"):
        FCIRWEnv(control_period=0.0101, dt=5e-4)
    with pytest.raises(ValueError, match="obs_noise"):
        FCIRWEnv(obs_noise=[0.1, 0.2])
    with pytest.raises(ValueError, match="valid"):
        gym.make("FCIRW-v0", nonsense=True)


def test_kwargs_pass_through_make() -> None:
    env = gym.make("FCIRW-Shared-v0", scenario="paper_curving", control_period=0.02)
    assert env.unwrapped.control_period == pytest.approx(0.02)
    assert env.action_space.shape == (1,)
    env.reset(seed=0)
    assert env.unwrapped.scenario.name == "paper_curving"


def test_reward_weights_and_info_terms() -> None:
    env = FCIRWEnv(scenario="paper_curving", reward_weights={"friction": 0.5, "wear": 2.0})
    env.reset(seed=0)
    _, r, _, _, info = env.step(env.command_to_action(5000.0))
    terms = info["reward_terms"]
    assert sum(terms.values()) == pytest.approx(r)
    assert terms["wear"] == pytest.approx(-2.0 * info["wear_power"] / 2000.0)
    assert terms["friction"] == pytest.approx(-0.5 * info["friction_power"] / 1000.0)
    for key in ("yq_max", "lateral_force", "angle_of_attack", "flange_contact", "distance",
                "speed", "wear_power", "friction_power", "y_rel"):  # fmt: skip
        assert key in info
    assert info["wear_power"] >= 0 and info["friction_power"] >= 0


def test_derailment_terminates_with_finite_observation() -> None:
    # Rigid wheelsets at 500 km/h without yaw dampers (the paper's Table 1 suspension alone)
    # hunt violently and climb the flange within a second. Not 400 km/h: there the hunting
    # rides the flange at ~9 mm and whether it climbs within 15 s turns on the last bits of
    # the contact table (a 1e-14 change of its Hertz columns flipped it).
    table1 = VehicleParams(yaw_damper_c=0.0, secondary_lateral_damper_c=0.0)
    env = FCIRWEnv(
        scenario="paper_critical_speed", wheelset_kind="rigid", yq_duration=10.0,
        vehicle_params=table1, speed_kmh=500.0,
    )  # fmt: skip
    env.reset(seed=0)
    for _ in range(1500):
        obs, r, te, tr, info = env.step(env.action_space.sample())
        assert np.all(np.isfinite(obs)) and np.isfinite(r)
        assert env.observation_space.contains(obs)
        if te or tr:
            break
    assert te and "derailed" in info["failure"]
    assert info["reward_terms"]["termination"] < 0

    env = FCIRWEnv(scenario="paper_critical_speed", wheelset_kind="rigid", vehicle_params=table1)
    env.reset(seed=0)
    for _ in range(1500):
        _, _, te, tr, info = env.step(env.action_space.sample())
        if te or tr:
            break
    assert te and "Y/Q" in info["failure"]
    assert info["yq_exceed_time"] >= 0.05 - 1e-9


def test_truncation_at_scenario_end() -> None:
    env = FCIRWEnv(scenario="paper_curving", duration_s=0.25)
    env.reset(seed=0)
    n = 0
    while True:
        n += 1
        _, _, te, tr, _ = env.step(env.command_to_action(2500.0))
        if te or tr:
            break
    assert tr and not te and n == 25
    # The end of the sections ends the episode too (leading wheelset at the track end).
    sc = {"name": "short", "sections": [{"type": "straight", "length_m": 50.0}], "speed_kmh": 72}
    env = FCIRWEnv(scenario=sc)
    env.reset(seed=0)
    while True:
        _, _, te, tr, info = env.step(env.command_to_action(2500.0))
        if te or tr:
            break
    assert tr and info["distance"] + 6.15 + 1.15 >= 50.0 - 0.2


def test_render_modes() -> None:
    env = gym.make("FCIRW-v0", render_mode="rgb_array", **SHORT)
    env.reset(seed=0)
    env.step(env.action_space.sample())
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    env.close()
    human = FCIRWEnv(render_mode="human", **SHORT)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        human.reset(seed=0)
        human.step(human.action_space.sample())
    human.close()


def test_observation_elements_documented() -> None:
    env = FCIRWEnv(observation="full")
    names = [e.name for e in env.observation_elements]
    assert len(set(names)) == len(names)
    assert all(e.scale > 0 or "normal_force" in e.name or "command" in e.name
               for e in env.observation_elements)  # fmt: skip
    doc = (Path(__file__).resolve().parents[1] / "docs" / "env.md").read_text()
    for e in FCIRWEnv().observation_elements:
        assert f"`{e.name}`" in doc, e.name
    json.dumps(env.reward_weights)


def test_copies_and_pickles_step_on_their_own_arrays() -> None:
    """A deep copy or an unpickled copy of a stepping environment continues exactly as the
    original does, and stepping it leaves the original untouched (the step's bound calls are
    rebound to the copy's arrays); an environment not yet reset copies too."""
    import copy
    import pickle

    env = FCIRWEnv(profile="conical", duration_s=1.0)
    copy.deepcopy(env)  # before any reset
    env.reset(seed=3)
    a = np.full(env.action_space.shape, 0.2, dtype=np.float32)
    for _ in range(3):
        env.step(a)
    for clone in (copy.deepcopy(env), pickle.loads(pickle.dumps(env))):
        x0 = env.sim.x.copy()
        got = [clone.step(a) for _ in range(4)]
        assert np.array_equal(env.sim.x, x0)  # the original did not move
        saved = copy.deepcopy(env)
        want = [env.step(a) for _ in range(4)]
        for g, w in zip(got, want, strict=True):
            assert np.array_equal(g[0], w[0]) and g[1:4] == w[1:4]
            assert g[4]["time"] == w[4]["time"]
            assert np.array_equal(g[4]["y_rel"], w[4]["y_rel"])
        env = saved
