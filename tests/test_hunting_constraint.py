"""Lagrangian training against hunting (agents.stability.HuntingConstraint): the per-step cost
against analytic sines and the evaluation's hunting detection, the dual ascent step, the SB3
wrapper's priced reward, the choice of the best model within the budget, and the training
configuration."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.stability import (
    CONSTRAINT_AMPLITUDE_M,
    HuntingConstraint,
    constraint_from_spec,
)

PERIOD = 0.01  # s


def _sine(amp_m: float, seconds: float = 10.0, freq_hz: float = math.sqrt(10.0)) -> np.ndarray:
    t = np.arange(int(round(seconds / PERIOD))) * PERIOD
    return amp_m * np.sin(2 * np.pi * freq_hz * t)


def _costs(con: HuntingConstraint, y: np.ndarray) -> np.ndarray:
    return np.array([con.cost(row) for row in y])


def test_the_unsafe_amplitude_is_the_evaluations_hunting_amplitude() -> None:
    from agents.evaluate import HUNTING_AMPLITUDE_M, HUNTING_BAND_HZ

    con = HuntingConstraint(1, PERIOD, 0.1)
    assert CONSTRAINT_AMPLITUDE_M == HUNTING_AMPLITUDE_M == con.amplitude_m
    assert con.filter.band_hz == HUNTING_BAND_HZ


@pytest.mark.parametrize(("amp", "unsafe"), [(0.002, False), (0.0027, False), (0.0034, True),
                                             (0.005, True)])  # fmt: skip
def test_a_steady_oscillation_is_unsafe_exactly_when_the_evaluation_calls_it_hunting(
    amp: float, unsafe: bool
) -> None:
    # A 3.2 Hz sine of amplitude A on one wheelset: after the 1 s envelope settles, every step
    # is unsafe when A is above the 3 mm hunting amplitude and none when below (the envelope's
    # ripple is 5 %: amplitudes within 10 % of 3 mm are left out), and the evaluation's
    # non-causal detector on the same record agrees.
    from agents.evaluate import hunting_detected

    y = np.zeros((1000, 1, 4))
    y[:, 0, 2] = _sine(amp)
    c = _costs(HuntingConstraint(1, PERIOD, 0.1), y)[300:, 0]
    assert np.all(c == (1.0 if unsafe else 0.0))
    assert hunting_detected(y[:, 0, :], PERIOD) == unsafe


def test_curving_offsets_slow_transitions_and_irregularity_motion_cost_nothing() -> None:
    t = np.arange(1500) * PERIOD
    offset = 0.008 * np.clip((t - 2.0) / 3.0, 0.0, 1.0)  # 8 mm curving offset over 3 s
    rng = np.random.default_rng(0)
    rough = 0.001 * rng.standard_normal(t.size)  # 1 mm RMS broadband
    y = np.stack([offset, offset + 0.01 * np.sin(2 * np.pi * 0.1 * t), rough, offset], axis=1)
    con = HuntingConstraint(1, PERIOD, 0.1)
    assert _costs(con, y[:, None, :]).sum() == 0.0
    assert con.take_rate() == 0.0 and con.take_rate() == 0.0  # counts restart


def test_rate_counts_every_env_and_step_and_restarts() -> None:
    con = HuntingConstraint(2, PERIOD, 0.1)
    y = np.zeros((1000, 2, 4))
    y[:, 0, 0] = _sine(0.005)  # env 0 unsafe after the envelope settles, env 1 never
    c = _costs(con, y)
    assert con.take_rate() == pytest.approx(c.sum() / (1000 * 2))
    assert 0.4 < c.sum() / 2000 < 0.5
    con.clear(0)
    np.testing.assert_array_equal(con.cost(np.zeros((2, 4))), [0.0, 0.0])  # env 0 from rest
    assert con.take_rate() == 0.0


@settings(max_examples=50, deadline=None)
@given(
    lam=st.floats(0.0, 50.0),
    rate=st.floats(0.0, 1.0),
    budget=st.floats(0.0, 0.99),
    lr=st.floats(0.01, 500.0),
)
def test_dual_ascent_moves_the_price_towards_the_budget_within_its_bounds(
    lam: float, rate: float, budget: float, lr: float
) -> None:
    con = HuntingConstraint(
        1, PERIOD, budget, multiplier_lr=lr, initial_multiplier=lam, max_multiplier=50.0
    )
    new = con.update_multiplier(rate)
    assert 0.0 <= new <= con.max_multiplier
    assert new == pytest.approx(float(np.clip(lam + lr * (rate - budget), 0.0, 50.0)))
    if rate > budget:
        assert new >= lam
    elif rate < budget:
        assert new <= lam


@pytest.mark.parametrize(
    ("kwargs", "names"),
    [
        ({"budget": 1.0}, "budget"),
        ({"budget": -0.1}, "budget"),
        ({"budget": float("nan")}, "budget"),
        ({"budget": True}, "budget"),
        ({"budget": 0.1, "multiplier_lr": 0.0}, "multiplier_lr"),
        ({"budget": 0.1, "max_multiplier": -1.0}, "max_multiplier"),
        ({"budget": 0.1, "initial_multiplier": 11.0}, "initial_multiplier"),
        ({"budget": 0.1, "amplitude_m": 0.0}, "amplitude_m"),
        ({"budget": 0.1, "band_hz": (10.0, 1.0)}, "band_hz"),
        ({"budget": 0.1, "window_s": 0.001}, "window_s"),
        ({"budget": 0.1, "start_timesteps": -1}, "start_timesteps"),
        ({"budget": 0.1, "start_timesteps": 1.5}, "start_timesteps"),
    ],
)
def test_constraint_errors_name_the_parameter(kwargs: dict[str, Any], names: str) -> None:
    with pytest.raises(ValueError, match=names):
        HuntingConstraint(1, PERIOD, **kwargs)


def test_spec_needs_a_budget_and_refuses_unknown_keys() -> None:
    assert constraint_from_spec(None, 1, PERIOD) is None
    with pytest.raises(ValueError, match="needs 'budget'"):
        constraint_from_spec({}, 1, PERIOD)
    with pytest.raises(ValueError, match="unknown key.*'lambda'"):
        constraint_from_spec({"budget": 0.1, "lambda": 1.0}, 1, PERIOD)
    with pytest.raises(ValueError, match="must be a table"):
        constraint_from_spec(0.1, 1, PERIOD)  # type: ignore[arg-type]
    con = constraint_from_spec({"budget": 0.1, "multiplier_lr": 5.0}, 3, PERIOD)
    assert con is not None and con.num_envs == 3 and con.settings()["multiplier_lr"] == 5.0


KW: dict[str, Any] = {"scenario": "straight_hunting", "duration_s": 2.0,
                      "actuator_params": {"max_normal_force": 80_000.0}}  # fmt: skip


def test_sb3_wrapper_prices_unsafe_steps_and_counts_only_when_told() -> None:
    # With a tiny amplitude every step after the first few is unsafe: the priced reward is the
    # environment's minus lam, the counting wrapper leaves it as it is; both report the cost.
    from stable_baselines3.common.vec_env import DummyVecEnv

    from agents.sb3_wrappers import VecHuntingConstraint
    from fcirw_gym.env import FCIRWEnv

    def make(price: bool) -> VecHuntingConstraint:
        con = HuntingConstraint(1, PERIOD, 0.0, initial_multiplier=2.5, amplitude_m=1e-6)
        return VecHuntingConstraint(DummyVecEnv([lambda: FCIRWEnv(**KW)]), con, price=price)

    priced, counted, plain = make(True), make(False), DummyVecEnv([lambda: FCIRWEnv(**KW)])
    for v in (priced, counted, plain):
        v.seed(4)
        v.reset()
    a = np.zeros((1, 4), dtype=np.float32)
    n_unsafe = 0
    for _ in range(150):
        _, rp, _, ip = priced.step(a)
        _, rc, _, ic = counted.step(a)
        _, r0, _, _ = plain.step(a)
        c = ip[0]["hunting_cost"]
        assert c == ic[0]["hunting_cost"] and c in (0.0, 1.0)
        n_unsafe += int(c)
        assert float(rc[0]) == pytest.approx(float(r0[0]), rel=1e-6)
        assert float(rp[0]) == pytest.approx(float(r0[0]) - 2.5 * c, rel=1e-5, abs=1e-5)
    assert n_unsafe > 100
    assert counted.constraint.take_rate() == pytest.approx(n_unsafe / 150)
    with pytest.raises(ValueError, match="num_envs"):
        VecHuntingConstraint(DummyVecEnv([lambda: FCIRWEnv(**KW)]),
                             HuntingConstraint(2, PERIOD, 0.1))  # fmt: skip


class _FakeEval:
    """What FeasibleBestCallback reads of its parent EvalCallback."""

    def __init__(self, eval_env: Any) -> None:
        self.eval_env = eval_env
        self.last_mean_reward = -np.inf


class _FakeModel:
    def __init__(self) -> None:
        self.saved: list[str] = []
        self.num_timesteps = 0
        self.tag = ""

    def save(self, path: str) -> None:
        self.saved.append(self.tag)


def test_best_model_is_the_best_validation_within_the_budget(tmp_path: Any) -> None:
    # Validations (reward, unsafe rate) in order; budget 0.2: the first is kept until a
    # feasible one comes, then only better feasible ones replace it.
    from stable_baselines3.common.vec_env import DummyVecEnv

    from agents.sb3_wrappers import FeasibleBestCallback, VecHuntingConstraint
    from fcirw_gym.env import FCIRWEnv

    venv = VecHuntingConstraint(DummyVecEnv([lambda: FCIRWEnv(**KW)]),
                                HuntingConstraint(1, PERIOD, 0.2), price=False)  # fmt: skip
    parent, model = _FakeEval(venv), _FakeModel()
    cb = FeasibleBestCallback(tmp_path / "best", 0.2)
    cb.parent, cb.model = parent, model  # what EvalCallback and SB3's init_callback set
    runs = [("a", -100.0, 0.5), ("b", -200.0, 0.3), ("c", -300.0, 0.1), ("d", -50.0, 0.25),
            ("e", -250.0, 0.2), ("f", -260.0, 0.05)]  # fmt: skip
    for tag, reward, rate in runs:
        parent.last_mean_reward = reward
        venv.constraint.cost_steps, venv.constraint.steps = rate * 1000, 1000
        model.tag = tag
        assert cb.on_step()
    # a (first), b (smaller excess), c (feasible), e (feasible and better); d and f are not
    assert model.saved == ["a", "b", "c", "e"]
    assert [h["feasible"] for h in cb.history] == [False, False, True, False, True, True]
    assert [h["saved"] for h in cb.history] == [True, True, True, False, True, False]


def test_training_with_the_constraint_logs_the_multiplier_and_resumes_it(tmp_path: Any) -> None:
    from agents.training import TrainConfig, default_config, train

    d = default_config("ppo").to_dict()
    with pytest.raises(ValueError, match="budget"):
        TrainConfig.from_dict({**d, "hunting_constraint": {"budget": 2.0}})
    d.update(timesteps=128, n_envs=2, eval_freq=64, eval_episodes=2, checkpoint_freq=128)
    d["hyperparams"] = {**d["hyperparams"], "n_steps": 32, "batch_size": 32, "n_epochs": 1}
    d["env"] = {**d["env"], "duration_s": 1.0}
    d["hunting_constraint"] = {"budget": 0.0, "multiplier_lr": 2.0, "amplitude_m": 1e-5,
                               "start_timesteps": 100}  # fmt: skip
    cfg = TrainConfig.from_dict(d)
    res = train(cfg, tmp_path / "run", progress_bar=False)
    log = json.loads((tmp_path / "run" / "constraint.json").read_text())
    assert log["settings"]["budget"] == 0.0 and log["settings"]["amplitude_m"] == 1e-5
    rows = log["rollouts"]
    assert len(rows) == 2 and all(r["unsafe_rate"] > 0.5 for r in rows)  # tiny amplitude
    lam = [r["multiplier"] for r in rows]
    assert rows[0]["timesteps"] == 64 and lam[0] == 0.0  # before start_timesteps: no dual step
    assert lam[1] == pytest.approx(2.0 * rows[1]["unsafe_rate"]) and lam[1] > 0.0
    assert len(log["validations"]) >= 1 and res.best_model_path is not None
    assert res.best_model_path.is_file()
    # resumed: the multiplier continues from the last logged value
    ck = sorted((tmp_path / "run" / "checkpoints").glob("rl_model_*_steps.zip"))[-1]
    more = TrainConfig.from_dict({**cfg.to_dict(), "timesteps": 192})
    train(more, tmp_path / "run", resume=ck, progress_bar=False)
    rows2 = json.loads((tmp_path / "run" / "constraint.json").read_text())["rollouts"]
    assert len(rows2) == 3 and rows2[2]["multiplier"] > rows2[1]["multiplier"]


# ---- the stability monitor in the observation -----------------------------------------------
Y_INDEX = (0, 1, 2, 3)  # the sensors' ws1..4_y_rel come first
Y_SCALE = 0.01  # m per unit (fields.Y_REF_M)


def _obs_with_y(y_m: np.ndarray, n_obs: int = 30) -> np.ndarray:
    """Observations (n, n_obs) whose first four elements are y [m] in sensor units."""
    obs = np.zeros((y_m.shape[0], n_obs), dtype=np.float32)
    obs[:, :4] = y_m / Y_SCALE
    return obs


def test_monitor_reads_one_at_the_hunting_amplitude_and_zero_at_rest() -> None:
    from agents.stability import MONITOR_BOUND, StabilityMonitor

    y = np.zeros((1000, 4))
    y[:, 1] = _sine(0.003)
    y[:, 3] = _sine(0.3)  # far beyond any bound: clipped
    mon = StabilityMonitor(1, PERIOD, Y_INDEX, Y_SCALE)
    out = np.array([mon.augment(o[None])[0] for o in _obs_with_y(y)])
    assert out.shape == (1000, 34) and out.dtype == np.float32
    np.testing.assert_array_equal(out[:, :30], _obs_with_y(y))  # the sensors pass unchanged
    assert out[-300:, 30].max() == 0.0 and out[-300:, 32].max() == 0.0
    assert out[-300:, 31].mean() == pytest.approx(1.0, abs=0.05)
    assert out[-1, 33] == MONITOR_BOUND
    mon.clear()
    assert mon.augment(_obs_with_y(np.zeros((1, 4))))[0, 30:].max() == 0.0


def test_filter_update_of_some_rows_equals_the_full_update_of_those_rows() -> None:
    from agents.stability import LateralMotionFilter

    rng = np.random.default_rng(1)
    full = LateralMotionFilter(3, PERIOD, 0.0)
    part = LateralMotionFilter(3, PERIOD, 0.0)
    for _ in range(50):
        y = 0.004 * rng.standard_normal((3, 4))
        a = full.update(y)
        part.update(y[[0, 2]], rows=[0, 2])
        b = part.update(y[[1]], rows=[1])
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=0.0)


def test_monitor_spec_errors_name_the_parameter() -> None:
    from agents.stability import StabilityMonitor, monitor_from_spec

    assert monitor_from_spec(None, 1, PERIOD, Y_INDEX, Y_SCALE) is None
    with pytest.raises(ValueError, match="unknown key.*'gain'"):
        monitor_from_spec({"gain": 1.0}, 1, PERIOD, Y_INDEX, Y_SCALE)
    with pytest.raises(ValueError, match="scale_m"):
        StabilityMonitor(1, PERIOD, Y_INDEX, Y_SCALE, scale_m=-1.0)
    with pytest.raises(ValueError, match="window_s"):
        StabilityMonitor(1, PERIOD, Y_INDEX, Y_SCALE, window_s=0.0)


class _RecordingModel:
    """An SB3-like model commanding a fixed action and keeping the observations it sees."""

    def __init__(self, action: np.ndarray) -> None:
        self.action = action
        self.seen: list[np.ndarray] = []

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> tuple[np.ndarray, None]:
        self.seen.append(np.array(obs, dtype=np.float32))
        return self.action, None


def test_sb3_wrapper_shows_the_model_what_it_sees_in_evaluation() -> None:
    # VecStabilityMonitor (training) and SB3Policy with the monitor (evaluation) give the model
    # the same observations, step by step, across an autoreset; the terminal observation
    # carries the ended episode's envelopes.
    from stable_baselines3.common.vec_env import DummyVecEnv

    from agents.policies import SB3Policy, monitor_for
    from agents.sb3_wrappers import VecStabilityMonitor
    from fcirw_gym.env import FCIRWEnv

    env_cfg = {"actuator_params": {"max_normal_force": 80_000.0}}
    kw = {**KW, **env_cfg, "duration_s": 1.5}
    full = np.ones(4, dtype=np.float32)
    vec = VecStabilityMonitor(DummyVecEnv([lambda: FCIRWEnv(**kw)]), monitor_for({}, env_cfg, 1))
    assert vec.observation_space.shape[0] == FCIRWEnv(**kw).observation_space.shape[0] + 4
    vec.seed(5)
    obs_v = vec.reset()
    model = _RecordingModel(full)
    agent = SB3Policy(model, env_config=env_cfg, monitor=monitor_for({}, env_cfg))
    env = FCIRWEnv(**kw)
    moved = 0.0
    for _episode in range(2):
        obs, _ = env.reset(seed=5)
        agent.reset()
        while True:
            agent.predict(obs)
            np.testing.assert_allclose(obs_v[0], model.seen[-1], rtol=1e-5, atol=1e-6)
            assert vec.observation_space.contains(obs_v[0])
            obs, r, term, trunc, _ = env.step(full)
            obs_v, rv, done, infos = vec.step(full[None])
            moved = max(moved, float(np.max(obs_v[0, -4:])))
            if term or trunc:
                assert done[0]
                seen_last = agent.monitor.augment(obs[None])[0]  # what the policy would see
                np.testing.assert_allclose(infos[0]["terminal_observation"], seen_last,
                                           rtol=1e-5, atol=1e-6)  # fmt: skip
                break
    assert moved > 0.01  # the envelopes are not all zero here


def test_training_saves_the_monitor_and_loading_restores_it(tmp_path: Any) -> None:
    from agents.evaluate import make_policy, run_episode, scenario_set
    from agents.policies import SB3Policy
    from agents.training import TrainConfig, default_config, train

    d = default_config("ppo").to_dict()
    with pytest.raises(ValueError, match="scale_m"):
        TrainConfig.from_dict({**d, "stability_monitor": {"scale_m": 0.0}})
    d.update(timesteps=128, n_envs=2, eval_freq=128, eval_episodes=2, checkpoint_freq=128)
    d["hyperparams"] = {**d["hyperparams"], "n_steps": 64, "batch_size": 64, "n_epochs": 1}
    d["env"] = {**d["env"], "duration_s": 1.0}
    d["stability_monitor"] = {"window_s": 0.5}
    train(TrainConfig.from_dict(d), tmp_path / "run", progress_bar=False)
    saved = json.loads((tmp_path / "run" / "model.json").read_text())["stability_monitor"]
    assert saved == {"scale_m": 0.003, "band_hz": [1.0, 10.0], "window_s": 0.5}
    agent = SB3Policy.load(tmp_path / "run" / "model.zip")
    assert agent.monitor is not None and agent.monitor.settings() == saved
    assert agent.model.observation_space.shape[0] == 34
    sc, seed = scenario_set("validation", 1, "service")[0]
    m = run_episode(make_policy(str(tmp_path / "run" / "model.zip")), sc,
                    {**agent.env_config, "duration_s": 0.5}, seed=seed).metrics  # fmt: skip
    assert math.isfinite(m["cost"])


def test_gym_wrapper_gives_the_observation_the_model_sees() -> None:
    # agents.wrappers.StabilityMonitorObservation (for other RL code) = SB3Policy's view, step
    # by step over two episodes; the wrapped env passes Gymnasium's env checker.
    from gymnasium.utils.env_checker import check_env

    from agents.policies import SB3Policy, monitor_for
    from agents.wrappers import StabilityMonitorObservation
    from fcirw_gym.env import FCIRWEnv

    env_cfg = {"actuator_params": {"max_normal_force": 80_000.0}}
    kw = {**KW, **env_cfg, "duration_s": 1.0}
    check_env(StabilityMonitorObservation(FCIRWEnv(**kw)), skip_render_check=True)
    wrapped = StabilityMonitorObservation(FCIRWEnv(**kw), window_s=0.5)
    assert wrapped.monitor.settings()["window_s"] == 0.5
    full = np.ones(4, dtype=np.float32)
    model = _RecordingModel(full)
    agent = SB3Policy(model, env_config=env_cfg, monitor=monitor_for({"window_s": 0.5}, env_cfg))
    env = FCIRWEnv(**kw)
    for _episode in range(2):
        obs_w, _ = wrapped.reset(seed=6)
        obs, _ = env.reset(seed=6)
        agent.reset()
        done = False
        while not done:
            agent.predict(obs)
            np.testing.assert_allclose(obs_w, model.seen[-1], rtol=1e-5, atol=1e-6)
            assert wrapped.observation_space.contains(obs_w)
            obs_w, _, term_w, trunc_w, _ = wrapped.step(full)
            obs, _, term, trunc, _ = env.step(full)
            assert (term_w, trunc_w) == (term, trunc)
            done = term or trunc
    assert np.max(obs_w[-4:]) > 0.01
    with pytest.raises(ValueError, match="unknown key"):
        StabilityMonitorObservation(FCIRWEnv(**kw), gain=2.0)
