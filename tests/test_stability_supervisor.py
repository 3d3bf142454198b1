"""The stability supervisor (agents.stability.StabilitySupervisor): its release law against
analytic inputs, properties of the supervised command, the SB3 wrapper = the policy side,
configuration errors and the saved model configuration."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.stability import (
    SUPERVISOR_FULL_M,
    SUPERVISOR_ONSET_M,
    StabilitySupervisor,
    supervisor_from_spec,
)
from fcirw_gym.params import ActuatorParams

PERIOD = 0.01  # s
NMAX = 80_000.0  # N, the benchmark actuator's N_max


def _action(force_n: Any) -> np.ndarray:
    return (np.asarray(force_n, dtype=np.float64) / (0.5 * NMAX) - 1.0).astype(np.float32)


def _force(action: np.ndarray) -> np.ndarray:
    return (np.asarray(action, dtype=np.float64) + 1.0) * 0.5 * NMAX


def _run(sup: StabilitySupervisor, y: np.ndarray) -> np.ndarray:
    """Releases (n_steps, num_envs, n_actions) for displacements y (n_steps, num_envs, 4)."""
    return np.array([sup.observe(row) for row in y])


def _sine(amp_m: float, seconds: float = 20.0, freq_hz: float = math.sqrt(10.0)) -> np.ndarray:
    t = np.arange(int(round(seconds / PERIOD))) * PERIOD
    return amp_m * np.sin(2 * np.pi * freq_hz * t)


def test_no_motion_no_release_and_commands_pass_unchanged() -> None:
    sup = StabilitySupervisor(2, PERIOD, NMAX)
    rel = _run(sup, np.zeros((300, 2, 4)))
    assert np.all(rel == 0.0)
    a = _action([[40e3, 20e3, 1e3, 80e3], [0.0, 5e3, 60e3, 2e3]])
    np.testing.assert_allclose(_force(sup.limit(a)), _force(a), rtol=1e-6)


def test_oscillation_of_one_bogie_releases_its_actuators_to_the_fallback() -> None:
    # 3 mm at the band's centre on wheelset 2 (bogie 1) only: after the 1 s envelope has
    # settled, bogie 1's commands above the passive N0 become N0, those below it pass, and
    # bogie 2 is untouched.
    n0 = ActuatorParams().passive_normal_force
    y = np.zeros((2000, 1, 4))
    y[:, 0, 1] = _sine(0.003)
    sup = StabilitySupervisor(1, PERIOD, NMAX)
    rel = _run(sup, y)
    np.testing.assert_array_equal(rel[-1, 0], [1.0, 1.0, 0.0, 0.0])
    out = _force(sup.limit(_action([[40e3, 1e3, 40e3, 1e3]])))[0]
    np.testing.assert_allclose(out, [n0, 1e3, 40e3, 1e3], rtol=1e-5)


@pytest.mark.parametrize("amp", [0.0018, 0.002, 0.0023])
def test_release_between_onset_and_full_is_linear_in_the_amplitude(amp: float) -> None:
    # A steady sine of amplitude A has the envelope A (unit gain at the band's centre, 5 %
    # ripple of the 1 s moving mean): c = (A - onset) / (full - onset), and the command is
    # blended, N' = (1 - c) N + c N0.
    n0 = ActuatorParams().passive_normal_force
    y = np.broadcast_to(_sine(amp)[:, None, None], (2000, 1, 4))
    sup = StabilitySupervisor(1, PERIOD, NMAX)
    rel = _run(sup, y)[1000:, 0, 0]
    expected = (amp - SUPERVISOR_ONSET_M) / (SUPERVISOR_FULL_M - SUPERVISOR_ONSET_M)
    assert rel.mean() == pytest.approx(expected, abs=0.06)
    c = float(sup.release[0, 0])
    out = _force(sup.limit(_action([[30e3] * 4])))[0, 0]
    assert out == pytest.approx((1 - c) * 30e3 + c * n0, rel=1e-5)


def test_curving_offset_slow_transitions_and_irregularity_motion_release_nothing() -> None:
    # A held 8 mm curving offset, a 0.1 Hz change of 6 mm and 1 mm in the band (irregularity
    # level) stay below the onset once the band-pass has settled.
    t = np.arange(3000) * PERIOD
    for y in (np.full(3000, 0.008), 0.006 * np.sin(2 * np.pi * 0.1 * t), _sine(0.001, 30.0)):
        sup = StabilitySupervisor(1, PERIOD, NMAX)
        rel = _run(sup, np.broadcast_to(y[:, None, None], (3000, 1, 4)))
        assert np.all(rel[1000:] == 0.0)


def test_action_modes_group_the_monitor_per_bogie_or_car() -> None:
    y = np.zeros((2000, 1, 4))
    y[:, 0, 3] = _sine(0.003)
    per_bogie = StabilitySupervisor(1, PERIOD, NMAX, n_actions=2)
    per_car = StabilitySupervisor(1, PERIOD, NMAX, n_actions=1)
    np.testing.assert_array_equal(_run(per_bogie, y)[-1, 0], [0.0, 1.0])
    np.testing.assert_array_equal(_run(per_car, y)[-1, 0], [1.0])


def test_clear_restarts_one_env_and_non_finite_input_stays_finite() -> None:
    y = np.zeros((1500, 2, 4))
    y[:, :, 0] = _sine(0.003, 15.0)[:, None]
    y[700, 1, 2] = np.nan
    sup = StabilitySupervisor(2, PERIOD, NMAX)
    _run(sup, y)
    assert np.all(np.isfinite(sup.release)) and np.all(sup.release[:, :2] == 1.0)
    sup.clear(0)
    np.testing.assert_array_equal(sup.release[0], 0.0)
    np.testing.assert_array_equal(sup.release[1, :2], 1.0)
    assert np.all(sup.filter.mean_square[0] == 0.0)


@settings(max_examples=60, deadline=None)
@given(
    forces=st.lists(st.floats(0.0, NMAX), min_size=4, max_size=4),
    amp=st.floats(0.0, 0.006),
    fallback=st.floats(0.0, 20e3),
)
def test_supervised_command_never_exceeds_the_command_nor_lowers_one_below_the_fallback(
    forces: list[float], amp: float, fallback: float
) -> None:
    sup = StabilitySupervisor(1, PERIOD, NMAX, fallback_force=fallback)
    _run(sup, np.broadcast_to(_sine(amp, 3.0)[:, None, None], (300, 1, 4)))
    a = _action([forces])
    out = sup.limit(a)
    assert out.dtype == np.float32 and np.all(np.abs(out) <= 1.0 + 1e-6)
    n_in, n_out = _force(a)[0], _force(out)[0]
    assert np.all(n_out <= n_in + 1e-2)
    assert np.all(n_out >= np.minimum(n_in, fallback) - 1e-2)


@pytest.mark.parametrize(
    ("kwargs", "names"),
    [
        ({"fallback_force": 90e3}, "fallback_force"),
        ({"fallback_force": -1.0}, "fallback_force"),
        ({"onset_m": 0.003, "full_m": 0.002}, "onset_m"),
        ({"onset_m": 0.0}, "onset_m"),
        ({"n_actions": 3}, "n_actions"),
        ({"max_normal_force": 0.0}, "max_normal_force"),
        ({"band_hz": (5.0, 2.0)}, "band_hz"),
        ({"window_s": 0.001}, "window_s"),
    ],
)
def test_supervisor_errors_name_the_parameter(kwargs: dict[str, Any], names: str) -> None:
    kw: dict[str, Any] = {"num_envs": 1, "control_period": PERIOD, "max_normal_force": NMAX}
    kw.update(kwargs)
    with pytest.raises(ValueError, match=names):
        StabilitySupervisor(**kw)


def test_spec_with_an_unknown_key_or_a_bad_band_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown key.*onset"):
        supervisor_from_spec({"onset": 0.001}, 1, PERIOD, NMAX, 4)
    with pytest.raises(ValueError, match="band_hz"):
        supervisor_from_spec({"band_hz": 3.0}, 1, PERIOD, NMAX, 4)
    assert supervisor_from_spec(None, 1, PERIOD, NMAX, 4) is None
    sup = supervisor_from_spec({"band_hz": [2, 8]}, 1, PERIOD, NMAX, 4)
    assert sup is not None and sup.settings()["band_hz"] == [2.0, 8.0]


# --- the training chain ------------------------------------------------------------------------
sb3 = pytest.importorskip("stable_baselines3")

KW: dict[str, Any] = {"scenario": "straight_hunting", "duration_s": 2.0}
LOW = {"onset_m": 1e-4, "full_m": 5e-4}  # releases on irregularity-sized motion: it acts here


class _FixedModel:
    """An SB3-like model commanding the same action at every step."""

    def __init__(self, action: np.ndarray) -> None:
        self.action = action

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> tuple[np.ndarray, None]:
        return np.broadcast_to(self.action, (*obs.shape[:-1], 4)).copy(), None


def test_sb3_wrapper_supervises_as_the_agent_does_in_evaluation() -> None:
    # The same fixed command through VecStabilitySupervisor (training) and SB3Policy with the
    # supervisor (evaluation) gives the same episode, step by step, across an autoreset.
    from stable_baselines3.common.vec_env import DummyVecEnv

    from agents.policies import SB3Policy, supervisor_for
    from agents.sb3_wrappers import VecStabilitySupervisor
    from fcirw_gym.env import FCIRWEnv

    env_cfg = {"actuator_params": {"max_normal_force": NMAX}}
    kw = {**KW, **env_cfg}
    full = np.ones(4, dtype=np.float32)
    vec = VecStabilitySupervisor(
        DummyVecEnv([lambda: FCIRWEnv(**kw)]), supervisor_for(LOW, env_cfg, 1)
    )
    vec.seed(3)
    obs_v = vec.reset()
    agent = SB3Policy(
        _FixedModel(full), env_config=env_cfg, supervisor=supervisor_for(LOW, env_cfg)
    )
    env = FCIRWEnv(**kw)
    released = 0.0
    for _episode in range(2):
        obs, _ = env.reset(seed=3)
        agent.reset()
        np.testing.assert_allclose(obs_v[0], obs, rtol=0, atol=0)
        while True:
            a = agent.predict(obs)
            obs, r, term, trunc, _ = env.step(a)
            obs_v, rv, done, infos = vec.step(full[None])
            released = max(released, float(np.max(infos[0]["supervisor_release"])))
            if term or trunc:
                assert done[0]
                obs_v = np.asarray(obs_v)
                break
            np.testing.assert_allclose(obs_v[0], obs, rtol=1e-6, atol=1e-6)
            assert float(rv[0]) == pytest.approx(r, rel=1e-5, abs=1e-6)
    assert released == 1.0  # the supervisor acted
    with pytest.raises(ValueError, match="num_envs"):
        VecStabilitySupervisor(
            DummyVecEnv([lambda: FCIRWEnv(**kw)]), supervisor_for(LOW, env_cfg, 2)
        )


def test_train_config_checks_the_supervisor_and_the_model_keeps_it(tmp_path: Any) -> None:
    from agents.policies import SB3Policy
    from agents.training import TrainConfig, default_config, train

    d = default_config("ppo").to_dict()
    bad = {**d, "stability_supervisor": {"fallback_force": 1e6}}
    with pytest.raises(ValueError, match="fallback_force"):
        TrainConfig.from_dict(bad)
    d.update(timesteps=128, n_envs=2, eval_freq=128, eval_episodes=2, checkpoint_freq=128)
    d["hyperparams"] = {**d["hyperparams"], "n_steps": 64, "batch_size": 64, "n_epochs": 1}
    d["env"] = {**d["env"], "duration_s": 1.0}
    d["stability_supervisor"] = {"onset_m": 0.001, "full_m": 0.002}
    res = train(TrainConfig.from_dict(d), tmp_path / "run", progress_bar=False)
    assert res.timesteps >= 128 and all(np.isfinite(v["mean_reward"]) for v in res.validation)
    saved = json.loads((tmp_path / "run" / "model.json").read_text())["supervisor"]
    assert saved["onset_m"] == 0.001 and saved["full_m"] == 0.002
    assert saved["fallback_force"] == ActuatorParams().passive_normal_force
    agent = SB3Policy.load(tmp_path / "run" / "model.zip")
    assert agent.supervisor is not None and agent.supervisor.settings() == saved


def test_supervisor_stops_the_hunting_of_a_stiff_coupling_on_worn_wheels() -> None:
    # Held-out line 1000013 of the service fleet: a constant 40 kN coupling hunts (1-10 Hz
    # motion 4.2 mm RMS, sustained above the 3 mm detection amplitude); the same command through
    # the supervisor released towards the passive N0 does not (1.2 mm) and costs less. The
    # assertions leave a wide margin to the measured values (physics, not bits).
    from agents.evaluate import run_episode, scenario_from_seed
    from agents.policies import ConstantPolicy, SupervisedPolicy, supervisor_for
    from agents.training import default_config, env_config_for

    env = env_config_for(default_config())
    line = scenario_from_seed(1_000_013, "service")
    stiff = ConstantPolicy(40e3, 4, NMAX)
    plain = run_episode(stiff, line, env).metrics
    supervised = run_episode(SupervisedPolicy(stiff, supervisor_for({}, env)), line, env).metrics
    assert plain["hunting"] == 1.0 and plain["y_band_rms_mm"] > 3.0
    assert supervised["hunting"] == 0.0 and supervised["y_band_rms_mm"] < 2.0
    assert supervised["cost"] < 0.8 * plain["cost"]
    with pytest.raises(ValueError, match="num_envs"):
        SupervisedPolicy(stiff, supervisor_for({}, env, 2))


@pytest.mark.parametrize("mode", ["same_step", "next_step"])
def test_gym_wrappers_single_and_vector_supervise_alike_across_an_autoreset(mode: str) -> None:
    # The vector wrapper, in either autoreset mode, gives each car the episode the single-env
    # wrapper gives it: the same observations step by step over two episodes (the second
    # after an autoreset, its monitor restarted from rest).
    from gymnasium.vector import AutoresetMode

    from agents.wrappers import StabilitySupervision, StabilitySupervisionVector
    from fcirw_gym.env import FCIRWEnv
    from fcirw_gym.env.vector_env import FCIRWVectorEnv

    kw = {**KW, "actuator_params": {"max_normal_force": NMAX}}
    full = np.ones(4, dtype=np.float32)
    single = StabilitySupervision(FCIRWEnv(**kw), **LOW)
    episodes, released = [], 0.0
    for k in range(2):
        obs, _ = single.reset(seed=3 if k == 0 else None)
        trace = [obs]
        while True:
            obs, _, term, trunc, info = single.step(full)
            released = max(released, float(np.max(info["supervisor_release"])))
            trace.append(obs)
            if term or trunc:
                break
        episodes.append(np.array(trace))
    assert released == 1.0
    am = AutoresetMode.SAME_STEP if mode == "same_step" else AutoresetMode.NEXT_STEP
    vec = StabilitySupervisionVector(FCIRWVectorEnv(1, autoreset_mode=am, **kw), **LOW)
    obs, _ = vec.reset(seed=3)
    got = [obs[0]]
    n_first = len(episodes[0])
    for _ in range(n_first + len(episodes[1]) - 1):
        obs, _, term, trunc, info = vec.step(full[None])
        got.append(obs[0])
    got_a = np.array(got)
    first, second = episodes
    np.testing.assert_allclose(got_a[: n_first - 1], first[:-1], rtol=1e-6, atol=1e-7)
    offset = n_first if mode == "next_step" else n_first - 1  # NEXT_STEP: a reset step
    np.testing.assert_allclose(got_a[offset : offset + 50], second[:50], rtol=1e-6, atol=1e-7)


def test_evaluate_builds_supervised_policies_from_specs() -> None:
    from agents.evaluate import is_model_spec, main, make_policy, policy_env_config
    from agents.policies import HeuristicPolicy, SupervisedPolicy

    env = {"actuator_params": {"max_normal_force": NMAX}}
    pol = make_policy("supervised:heuristic", env, supervisor={"onset_m": 0.002, "full_m": 0.003})
    assert isinstance(pol, SupervisedPolicy) and isinstance(pol.inner, HeuristicPolicy)
    assert pol.name == "heuristic + supervisor" and pol.supervisor.onset_m == 0.002
    assert pol.supervisor.max_normal_force == NMAX
    assert not is_model_spec("supervised:runs/x/model.zip")
    assert policy_env_config("supervised:heuristic", env) == env
    with pytest.raises(ValueError, match="unknown key"):
        make_policy("supervised:passive", env, supervisor={"onset": 1.0})
    with pytest.raises(SystemExit):
        main(["--policy", "supervised:heuristic", "--supervisor", "[1, 2]", "--episodes", "1"])


def test_train_job_reports_the_heuristic_with_the_agents_supervisor(tmp_path: Any) -> None:
    # The whole job in miniature (128 steps, 1 s lines, 2 held-out lines): a supervised agent's
    # report carries the like-for-like row and its paired reduction.
    from agents.cli import main

    cfg = tmp_path / "sup.toml"
    cfg.write_text(
        "n_steps = 64\nbatch_size = 64\nn_epochs = 1\neval_freq = 128\neval_episodes = 1\n"
        "[stability_supervisor]\n[env_kwargs]\nduration_s = 1.0\n"
    )
    out = tmp_path / "run"
    main(["--out", str(out), "--timesteps", "128", "--n-envs", "2", "--config", str(cfg),
          "--sweep-scenarios", "1", "--eval-episodes", "2", "--no-further", "--no-progress",
          "--no-per-line"])  # fmt: skip
    report = json.loads((out / "report.json").read_text())
    assert "heuristic + supervisor" in report["results"]
    assert np.isfinite(report["verdict"]["vs_heuristic_supervised"]["relative"])
    assert "with the agent's stability supervisor" in (out / "report.md").read_text()


def test_rl_zoo_callback_validates_and_saves_with_the_supervisor(tmp_path: Any) -> None:
    from agents.rl_zoo import HeldoutEvalCallback
    from agents.training import write_model_config

    cb = HeldoutEvalCallback(env_kwargs={"duration_s": 1.0}, residual={"base": "heuristic",
                             "scale": 0.5}, stability_supervisor={"onset_m": 0.001,
                             "full_m": 0.002}, n_eval_episodes=1, verbose=0)  # fmt: skip
    chain, env = [], cb.eval_env
    while hasattr(env, "venv"):
        chain.append(type(env).__name__)
        env = env.venv
    assert chain.index("VecStabilitySupervisor") > chain.index("VecResidualAction")
    path = write_model_config(tmp_path / "best_model", cb.train_config)
    assert json.loads(path.read_text())["supervisor"]["onset_m"] == 0.001
    with pytest.raises(ValueError, match="unknown key"):
        HeldoutEvalCallback(stability_supervisor={"onset": 1.0}, n_eval_episodes=1)
