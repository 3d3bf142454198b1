"""Tests of agents/ and train.py: policies, evaluation, training, saved models, the run lock."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from agents.evaluate import (  # noqa: E402
    EpisodeResult,
    comparison_table,
    hunting_detected,
    mean_ci,
    run_episode,
    summarize,
)
from agents.evaluate import main as evaluate_main
from agents.policies import (  # noqa: E402
    ConstantPolicy,
    HeuristicPolicy,
    PassivePolicy,
    Policy,
    SB3Policy,
    force_to_action,
    residual_action,
)
from agents.training import LockError, RunLock, TrainConfig, default_config, train  # noqa: E402
from fcirw_gym.core import layout as L  # noqa: E402
from fcirw_gym.env.scenarios import Scenario  # noqa: E402
from fcirw_gym.params import ActuatorParams  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent

# A short line (2 s at 200 km/h on a curve entry) keeps every episode cheap.
SHORT = Scenario(
    name="short_test_line",
    sections=(
        {"type": "straight", "length_m": 40.0},
        {"type": "transition", "length_m": 60.0},
        {"type": "curve", "radius_m": 2500.0, "length_m": 100.0, "cant_mm": 100.0},
    ),
    speed_kmh=200.0,
    irregularity={"spectrum": "german_high_speed_low", "seed": 7},
    duration_s=2.0,
)


def tiny_config(**kw: object) -> TrainConfig:
    cfg = default_config("ppo")
    d = cfg.to_dict()
    d.update(timesteps=256, n_envs=2, eval_freq=0, checkpoint_freq=128)
    d["hyperparams"] = {**d["hyperparams"], "n_steps": 64, "batch_size": 64, "n_epochs": 1}
    d["env"] = {**d["env"], "duration_s": 1.0}
    d.update(kw)
    return TrainConfig.from_dict(d)


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("run")
    train(tiny_config(), out, progress_bar=False)
    return out


# ---- policies -----------------------------------------------------------------------------
def test_policies_follow_the_protocol() -> None:
    obs = np.zeros(30, dtype=np.float32)
    for pol in (PassivePolicy(), ConstantPolicy(5000.0), HeuristicPolicy()):
        assert isinstance(pol, Policy)
        pol.reset()
        a = pol.predict(obs)
        assert a.shape == (4,) and a.dtype in (np.float32, np.float64)
        assert np.all(np.abs(a) <= 1.0)
        assert pol.predict(np.zeros((3, 30))).shape == (3, 4)


def test_passive_action_commands_n0() -> None:
    n0 = ActuatorParams().passive_normal_force
    nmax = ActuatorParams().max_normal_force
    a = PassivePolicy().predict(np.zeros(30))
    np.testing.assert_allclose((a + 1.0) * 0.5 * nmax, n0)
    assert ConstantPolicy(0.0).predict(np.zeros(30))[0] == -1.0
    assert force_to_action(nmax, nmax) == 1.0
    with pytest.raises(ValueError, match="normal_force"):
        ConstantPolicy(-1.0)


def test_heuristic_schedules_on_speed_and_curvature() -> None:
    from fcirw_gym.env import FCIRWEnv

    elements = FCIRWEnv().observation_elements
    names = [e.name for e in elements]
    pol = HeuristicPolicy(elements=elements)
    o = np.zeros((2, len(names)))
    o[0, names.index("speed")] = 100 / 3.6 / 100.0  # 100 km/h
    o[1, names.index("speed")] = 320 / 3.6 / 100.0  # 320 km/h
    n = pol.normal_force(o)
    assert n[0, 0] > n[1, 0]  # stiffer coupling at low speed, released near hunting speeds
    o2 = o.copy()
    o2[:, names.index("curvature")] = 1 / 3000 / 1e-3
    assert np.all(pol.normal_force(o2)[:, 0] >= n[:, 0])
    assert HeuristicPolicy(n_actions=1).predict(o).shape == (2, 1)


# ---- evaluation -------------------------------------------------------------------------------
def test_passive_episode_matches_the_simulator() -> None:
    """The environment driven by the passive action wears the wheels exactly as simulate()."""
    from fcirw_gym.env import _engine as E
    from fcirw_gym.sim.runner import simulate

    res = run_episode(PassivePolicy(), SHORT, {})
    r = E.resolve({"scenario": SHORT})
    veh = E.vehicle_for(r, SHORT)
    sim = simulate(
        veh,
        SHORT.build_track(),
        SHORT.speed,
        SHORT.duration_s,
        normal_force=ActuatorParams().passive_normal_force,
        dt=r.s.dt,  # the environment's integration step and control period
        output_dt=r.period,
    )
    dist_km = (sim.s[-1] - sim.s[0]) / 1e3
    wear = sim.state[-1, L.WEAR_ENERGY] / 1e3 / dist_km
    assert res.metrics["steps"] == 200
    assert res.metrics["wear_kj_per_km"] == pytest.approx(wear, rel=1e-9)
    y = sim.wheelset_series("y_rel")[1:]
    assert res.metrics["y_rms_mm"] == pytest.approx(np.sqrt(np.mean(y**2)) * 1e3, rel=1e-9)
    fr = sim.state[-1, L.FRICTION_ENERGY] / 1e3
    assert res.metrics["friction_kj"] == pytest.approx(fr, rel=1e-9)


def test_mean_ci_is_a_t_interval() -> None:
    s = mean_ci([1.0, 2.0, 3.0])
    # t_{0.975, 2} = 4.3027; s = 1; half-width = 4.3027 / sqrt(3)
    assert s["mean"] == 2.0
    assert s["ci"] == pytest.approx(4.302653 / np.sqrt(3), rel=1e-5)
    assert mean_ci([5.0])["ci"] == 0.0


def test_hunting_detector() -> None:
    dt = 0.01
    t = np.arange(0, 10, dt)
    hunt = 0.005 * np.sin(2 * np.pi * 4.0 * t)  # 5 mm at 4 Hz
    quasi_static = 0.006 + 0.0005 * np.sin(2 * np.pi * 4.0 * t)  # curve offset, small ripple
    assert hunting_detected(np.stack([hunt] * 4, axis=1), dt)
    assert not hunting_detected(np.stack([quasi_static] * 4, axis=1), dt)
    assert not hunting_detected(0.005 * np.sin(2 * np.pi * 0.2 * t), dt)  # too slow


def test_comparison_table_has_every_policy() -> None:
    eps = [
        EpisodeResult(
            "a",
            "s",
            {
                k: float(v)
                for k, v in zip(
                    (
                        "reward",
                        "cost",
                        "wear_kj_per_km",
                        "y_rms_mm",
                        "y_peak_mm",
                        "yq_peak",
                        "flange_share",
                        "friction_kj",
                        "y_band_rms_mm",
                        "hunting",
                        "terminated",
                    ),
                    range(11),
                    strict=True,
                )
            },
        )  # fmt: skip
    ]
    table = comparison_table({"p": summarize(eps), "q": summarize(eps)}, reference="p")
    assert table.count("\n") == 3 and "| q |" in table and "+0.0 %" in table
    assert "lateral motion" in table
    for e in eps:
        del e.metrics["y_band_rms_mm"]  # results saved before the metric existed
    old = comparison_table({"p": summarize(eps)})
    assert "lateral motion" not in old and "hunting" in old


def test_evaluate_cli_on_a_scenario_file(tmp_path: Path) -> None:
    path = SHORT.to_json(tmp_path / "line.json")
    out = tmp_path / "eval.json"
    rc = evaluate_main([
        "--policy", "passive", "--policy", "heuristic", "--policy", "constant:8000",
        "--scenarios", str(path), "--episodes", "2", "--json", str(out), "--workers", "1",
        "--plots", str(tmp_path / "plots"),
    ])  # fmt: skip
    assert rc == 0
    data = json.loads(out.read_text())
    pols = data["policies"]
    assert set(pols) == {"passive FCIRW", "heuristic", "constant 8 kN"}
    s = pols["passive FCIRW"]["summary"]
    for k in ("cost", "wear_kj_per_km", "y_rms_mm", "y_peak_mm", "yq_peak", "flange_share",
              "friction_kj", "y_band_rms_mm", "hunting"):  # fmt: skip
        assert np.isfinite(s[k]["mean"]) and s[k]["ci"] >= 0.0
    assert (tmp_path / "plots" / "traces.png").is_file()


# ---- training, saved models ------------------------------------------------------------------
def test_short_training_run_completes(trained_run: Path) -> None:
    for f in ("model.zip", "model.json", "env.json", "train_config.json"):
        assert (trained_run / f).is_file(), f
    cfg = json.loads((trained_run / "model.json").read_text())
    assert cfg["algo"] == "ppo" and cfg["env"]["action_mode"] == "per_wheelset"
    assert cfg["num_timesteps"] >= 256
    assert list((trained_run / "checkpoints").glob("rl_model_*_steps.zip"))
    assert not (trained_run / ".train.owner").exists()
    RunLock(trained_run).acquire().release()  # the folder's lock was released


def test_saved_model_reloads_with_the_same_actions(trained_run: Path) -> None:
    from stable_baselines3 import PPO

    pol = SB3Policy.load(trained_run / "model.zip")
    assert pol.env_config["action_mode"] == "per_wheelset"
    model = PPO.load(str(trained_run / "model.zip"), device="cpu")
    obs = np.random.default_rng(0).uniform(-2, 2, (16, 30)).astype(np.float32)
    # the default agent is a residual on the heuristic: clip(heuristic + 0.5 * model action),
    # the model seeing the sensors and the stability monitor's envelopes (fed in order)
    assert isinstance(pol.base, HeuristicPolicy) and pol.residual_scale == 0.5
    assert pol.monitor is not None and model.observation_space.shape == (34,)
    # ... in the default environment's range (the benchmark actuator's N_max)
    from agents.policies import monitor_for
    from fcirw_gym.params import BENCHMARK_ACTUATOR

    heur = HeuristicPolicy(max_normal_force=BENCHMARK_ACTUATOR["max_normal_force"])
    mon = monitor_for({}, pol.env_config)
    for o in obs:
        raw, _ = model.predict(mon.augment(o[None])[0], deterministic=True)
        np.testing.assert_array_equal(pol.predict(o), residual_action(heur, o, raw, 0.5))
    with pytest.raises(ValueError, match="one car at a time"):
        pol.predict(obs[:3])
    again = SB3Policy.load(trained_run / "model")
    pol.reset()  # the monitor restarts from rest
    for o in obs[:3]:
        np.testing.assert_array_equal(again.predict(o), pol.predict(o))
    # the model's environment configuration (duration_s 1 s here) is rebuilt for evaluation
    res = run_episode(pol, SHORT, pol.env_config)
    assert res.metrics["steps"] == 100


def test_resume_from_a_checkpoint(trained_run: Path, tmp_path: Path) -> None:
    ck = sorted((trained_run / "checkpoints").glob("rl_model_*_steps.zip"))[0]
    r = train(tiny_config(timesteps=384), tmp_path / "resumed", resume=ck, progress_bar=False)
    assert r.timesteps >= 384


# ---- lock --------------------------------------------------------------------------------------
def test_lock_refuses_a_second_training(tmp_path: Path) -> None:
    with RunLock(tmp_path) as lk:
        assert lk.is_locked
        assert int((tmp_path / ".train.owner").read_text().split()[0]) == os.getpid()
        with pytest.raises(LockError, match="locked by a running training") as ei:
            RunLock(tmp_path).acquire()
        assert str(tmp_path) in str(ei.value) and f"pid {os.getpid()}" in str(ei.value)
        with pytest.raises(LockError):
            train(tiny_config(), tmp_path, progress_bar=False)
    assert not (tmp_path / ".train.owner").exists()
    # a lock file left behind (its holder gone) holds nothing: the OS lock ended with its holder
    (tmp_path / ".train.lock").write_text("999999999 stale\n")
    (tmp_path / ".train.owner").write_text("999999999 stale\n")
    with RunLock(tmp_path):
        pass
    assert not (tmp_path / ".train.owner").exists()


def _lock_holder(folder: Path) -> subprocess.Popen[str]:
    """A process holding RunLock(folder) until its stdin closes."""
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys; from agents.training import RunLock; "
         f"l = RunLock({str(folder)!r}).acquire(); print('locked', flush=True); "
         "sys.stdin.read(); l.release()"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )  # fmt: skip
    assert holder.stdout is not None and holder.stdout.readline().strip() == "locked"
    return holder


def test_train_py_refuses_a_locked_folder(tmp_path: Path) -> None:
    holder = _lock_holder(tmp_path)
    try:
        p = subprocess.run(
            [sys.executable, str(ROOT / "train.py"), "--out", str(tmp_path), "--timesteps", "64"],
            capture_output=True, text=True, timeout=120, cwd=ROOT,
            env={**os.environ, "PYTHONPATH": str(ROOT)},
        )  # fmt: skip
    finally:
        assert holder.stdin is not None
        holder.stdin.close()
        holder.wait(timeout=60)
    assert p.returncode == 3, p.stderr[-2000:]
    assert "locked by a running training" in p.stderr and str(holder.pid) in p.stderr
    assert str(tmp_path) in p.stderr


def test_config_files_load(tmp_path: Path) -> None:
    from agents.training import apply_zoo_dict, read_config_file

    for algo in ("ppo", "sac", "td3"):
        assert default_config(algo).algo == algo
    toml = tmp_path / "c.toml"
    toml.write_text('n_timesteps = 1000\nlearning_rate = 0.001\n[env_kwargs]\naction_mode = '
                    '"shared"\n')  # fmt: skip
    cfg = apply_zoo_dict(default_config("ppo"), read_config_file(toml))
    assert cfg.timesteps == 1000 and cfg.hyperparams["learning_rate"] == 0.001
    assert cfg.env["action_mode"] == "shared"
    with pytest.raises(ValueError, match="unknown TrainConfig"):
        TrainConfig.from_dict({"nope": 1})
