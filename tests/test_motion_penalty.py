"""The training's stability shaping (agents.wrappers.LateralMotionFilter and its wrappers) and
the side-by-side validation env: analytic responses of the band-pass, the wrappers' bookkeeping,
configuration errors."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

from agents.sb3_wrappers import VecLateralMotionPenalty  # noqa: E402
from agents.training import (  # noqa: E402
    EVAL_ENVS_MAX,
    TrainConfig,
    default_config,
    make_eval_env,
    motion_filter,
    spread_episodes,
)
from agents.wrappers import (  # noqa: E402
    MOTION_LIMIT_M,
    LateralMotionFilter,
    LateralMotionPenalty,
)
from fcirw_gym.env import FCIRWEnv  # noqa: E402

PERIOD = 0.01  # s, the environment's default control period


def _feed(f: LateralMotionFilter, y: np.ndarray) -> np.ndarray:
    """Penalties (n_steps, num_envs) for displacements y (n_steps, num_envs, 4)."""
    return np.array([f.penalty(row) for row in y])


def _sine(freq_hz: float, amp_m: float, seconds: float, n_envs: int = 1) -> np.ndarray:
    t = np.arange(int(round(seconds / PERIOD))) * PERIOD
    y = amp_m * np.sin(2 * np.pi * freq_hz * t)
    return np.broadcast_to(y[:, None, None], (t.size, n_envs, 4)).copy()


def test_oscillation_above_the_limit_costs_weight_times_the_relative_excess() -> None:
    # At the band's centre (sqrt(1 x 10) Hz) a Butterworth band-pass has unit gain: a steady
    # oscillation of amplitude A has the envelope sqrt(2 <y^2>) = A and costs
    # w (A / limit - 1) per step; 3 mm against the 2 mm limit: w / 2.
    w, amp = 2.0, 0.003
    f = LateralMotionFilter(1, PERIOD, w)
    pen = _feed(f, _sine(math.sqrt(10.0), amp, 20.0))[:, 0]
    assert pen[1000:].mean() == pytest.approx(w * (amp / MOTION_LIMIT_M - 1.0), rel=0.03)
    np.testing.assert_allclose(f.amplitude()[0], amp, rtol=0.05)


def test_motion_below_the_limit_and_position_cost_nothing() -> None:
    # Irregularity-sized motion (1.5 mm in the band), a held curving offset and one changing
    # at 0.1 Hz (a transition) are not charged once the filter has settled.
    for y in (
        _sine(3.0, 0.0015, 20.0),
        np.full((2000, 1, 4), 0.006),
        _sine(0.1, 0.006, 40.0),
    ):
        pen = _feed(LateralMotionFilter(1, PERIOD, 1.0), y)[:, 0]
        assert np.all(pen[600:] == 0.0)


def test_envs_are_independent_and_clear_restarts_one() -> None:
    f = LateralMotionFilter(3, PERIOD, 1.0)
    y = _sine(3.0, 0.004, 5.0, n_envs=3)
    y[:, 1] = 0.0
    pen = _feed(f, y)
    assert np.all(pen[:, 1] == 0.0)
    np.testing.assert_array_equal(pen[:, 0], pen[:, 2])
    f.clear(2)
    nxt = f.penalty(np.zeros((3, 4)))
    assert nxt[2] == 0.0 and nxt[0] > 0.0


def test_non_finite_displacement_gives_a_finite_penalty() -> None:
    f = LateralMotionFilter(2, PERIOD, 1.0)
    pen = f.penalty(np.array([[np.nan, 0.0, np.inf, 0.0], [0.001] * 4]))
    assert np.all(np.isfinite(pen)) and np.all(pen >= 0.0)


@pytest.mark.parametrize(
    ("kwargs", "names"),
    [
        ({"weight": -1.0}, "weight"),
        ({"weight": float("nan")}, "weight"),
        ({"weight": 1.0, "band_hz": (10.0, 1.0)}, "band_hz"),
        ({"weight": 1.0, "band_hz": (1.0, 60.0)}, "band_hz"),
        ({"weight": 1.0, "band_hz": "wide"}, "band_hz"),
        ({"weight": 1.0, "limit_m": 0.0}, "limit_m"),
        ({"weight": 1.0, "window_s": 0.001}, "window_s"),
    ],
)
def test_filter_errors_name_the_parameter(kwargs: dict[str, Any], names: str) -> None:
    with pytest.raises(ValueError, match=names):
        LateralMotionFilter(1, PERIOD, **kwargs)


@pytest.mark.parametrize(
    "spec",
    [
        {"wieght": 1.0},
        {"weight": 1.0, "band": [1, 10]},
        {"weight": -2.0},
        3.0,
        {"weight": 1.0, "limit_m": -0.002},
    ],  # fmt: skip
)
def test_train_config_rejects_a_bad_motion_penalty_when_built(spec: Any) -> None:
    d = default_config("ppo").to_dict()
    d["motion_penalty"] = spec
    with pytest.raises(ValueError, match="motion_penalty|weight|limit_m"):
        TrainConfig.from_dict(d)


def test_a_short_training_with_the_penalty_runs_and_records_it(tmp_path: Any) -> None:
    # The training chain with the shaping (native adapter with y_rel in the infos) and the
    # validation env mirroring it (evaluation every 128 steps on 2 tracks side by side).
    from agents.training import train

    d = default_config("ppo").to_dict()
    d.update(timesteps=256, n_envs=2, eval_freq=128, eval_episodes=2, checkpoint_freq=128)
    d["hyperparams"] = {**d["hyperparams"], "n_steps": 64, "batch_size": 64, "n_epochs": 1}
    d["env"] = {**d["env"], "duration_s": 1.0}
    d["motion_penalty"] = {"weight": 3.0, "limit_m": 0.001}
    cfg = TrainConfig.from_dict(d)
    assert motion_filter(cfg, 2).limit_m == 0.001
    res = train(cfg, tmp_path / "run", progress_bar=False)
    assert res.timesteps >= 256 and len(res.validation) == 2
    assert all(np.isfinite(v["mean_reward"]) for v in res.validation)
    import json

    saved = json.loads((tmp_path / "run" / "train_config.json").read_text())
    assert saved["motion_penalty"] == {"weight": 3.0, "limit_m": 0.001}


KW: dict[str, Any] = {"scenario": "straight_hunting", "duration_s": 3.0}


def test_gym_and_sb3_wrappers_charge_the_same_penalty() -> None:
    # Full-force coupling at 300 km/h on irregular straight track, with a limit of 10 um so
    # that the irregularity-driven motion is charged (the bookkeeping is what is tested).
    action = np.ones(4, dtype=np.float32)
    single = LateralMotionPenalty(FCIRWEnv(**KW), weight=2.0, limit_m=1e-5)
    plain = FCIRWEnv(**KW)
    single.reset(seed=1)
    plain.reset(seed=1)
    vec = VecLateralMotionPenalty(
        DummyVecEnv([lambda: FCIRWEnv(**KW)]), LateralMotionFilter(1, PERIOD, 2.0, limit_m=1e-5)
    )
    vec.seed(1)
    vec.reset()
    total = 0.0
    for _ in range(300):
        _, r, term, trunc, info = single.step(action)
        _, r0, _, _, info0 = plain.step(action)
        _, rv, done, infos = vec.step(action[None, :])
        pen = info["lateral_motion_penalty"]
        assert pen >= 0.0 and r == pytest.approx(r0 - pen, abs=1e-9)
        assert infos[0]["lateral_motion_penalty"] == pytest.approx(pen, rel=1e-6, abs=1e-12)
        assert float(rv[0]) == pytest.approx(r0 - pen, rel=1e-5, abs=1e-6)
        total += pen
        if term or trunc:
            break
    assert total > 0.0


def test_sb3_wrapper_needs_y_rel_in_the_infos() -> None:
    from fcirw_gym.env.sb3 import make_sb3_vec_env

    with pytest.raises(ValueError, match="num_envs"):
        VecLateralMotionPenalty(make_sb3_vec_env(2, **KW), LateralMotionFilter(3, PERIOD, 1.0))
    v = VecLateralMotionPenalty(make_sb3_vec_env(2, **KW), LateralMotionFilter(2, PERIOD, 1.0))
    v.reset()
    with pytest.raises(KeyError, match="y_rel"):
        v.step(np.zeros((2, 4), dtype=np.float32))
    v.close()


@pytest.mark.parametrize("episodes", [1, 6, EVAL_ENVS_MAX + 4])
def test_validation_env_runs_each_track_once_side_by_side(episodes: int) -> None:
    from stable_baselines3.common.evaluation import evaluate_policy

    d = default_config("ppo").to_dict()
    d["env"] = {**d["env"], "duration_s": 0.2}
    d["residual"] = None
    cfg = TrainConfig.from_dict(d)
    venv = make_eval_env(cfg, episodes)
    assert venv.num_envs == min(episodes, EVAL_ENVS_MAX)

    class Zero:
        def predict(self, obs: Any, state: Any = None, episode_start: Any = None,
                    deterministic: bool = True) -> Any:  # fmt: skip
            return np.zeros((obs.shape[0], 4), dtype=np.float32), None

    rewards, _ = evaluate_policy(Zero(), venv, n_eval_episodes=episodes,
                                 return_episode_rewards=True)  # fmt: skip
    assert len(rewards) == episodes and np.all(np.isfinite(rewards))
    venv.close()


@pytest.mark.parametrize(("n", "max_envs"), [(1, 16), (6, 16), (20, 16), (33, 4), (5, 1)])
def test_spread_episodes_gives_each_env_what_evaluate_policy_runs(n: int, max_envs: int) -> None:
    parts = spread_episodes(list(range(n)), max_envs)
    k = len(parts)
    assert k == min(n, max_envs)
    assert [x for p in parts for x in p] == list(range(n))  # each once, in order
    assert [len(p) for p in parts] == [(n + i) // k for i in range(k)]  # SB3's targets


def test_evaluation_band_motion_of_a_sine_on_an_offset() -> None:
    from agents.evaluate import hunting_band_passed

    t = np.arange(2000) * PERIOD
    y = 0.004 + 0.002 * np.sin(2 * np.pi * 3.0 * t)  # a curving offset and a 3 Hz motion
    yb = hunting_band_passed(y, PERIOD)
    assert yb is not None
    rms = float(np.sqrt(np.mean(yb[200:-200] ** 2)))
    assert rms == pytest.approx(0.002 / math.sqrt(2.0), rel=0.02)
    assert hunting_band_passed(y[:100], PERIOD) is None  # under three periods of 1 Hz
