"""RL Zoo 3 trains the project's default agent from the shipped hyperparameter file (issue 25,
item 3), evaluates it on the held-out validation lines, and agents.evaluate reads its models."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("rl_zoo3")
pytest.importorskip("stable_baselines3")
import yaml  # noqa: E402  (rl_zoo3 depends on it)

from agents.evaluate import make_policy, run_episode, scenario_set  # noqa: E402
from agents.policies import SB3Policy, load_model_config  # noqa: E402
from agents.rl_zoo import ZOO_CONFIG, HeldoutEvalCallback  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def zoo_train(tmp_path: Path, *extra: str) -> Path:
    """Run the documented command (plus extra arguments) into tmp_path/logs; its run folder."""
    cmd = [sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", "FCIRW-Service-v0",
           "--gym-packages", "fcirw_gym", "--conf-file", str(ZOO_CONFIG),
           "-f", str(tmp_path / "logs"), "--seed", "3", *extra]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".numba_cache"))
    r = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    runs = sorted((tmp_path / "logs" / "ppo").glob("FCIRW-Service-v0_*"))
    assert len(runs) == 1
    return runs[0]


def check_run(run: Path, steps: int) -> None:
    best = run / "best_heldout"
    rep = json.loads((best / "heldout_evaluations.json").read_text())
    assert rep["scenarios"] == "validation"
    assert rep["evaluations"][-1]["timesteps"] == steps
    assert (best / "heldout_evaluations.png").stat().st_size > 1000
    for model in (best / "best_model.zip", run / "FCIRW-Service-v0.zip"):
        cfg = load_model_config(model)
        assert cfg["algo"] == "ppo" and cfg["residual"]["scale"] == 0.5
        pol = make_policy(str(model), cfg["env"])
        assert isinstance(pol, SB3Policy) and pol.base is not None
        sc, seed = scenario_set("heldout", 1, cfg["env"].get("fleet", "nominal"))[0]
        ep = run_episode(pol, sc, cfg["env"], seed=seed)
        assert ep.metrics["steps"] > 0


def test_shipped_file_is_the_default_agents_first_phase() -> None:
    # The default's PPO, residual and environment, for the timesteps before its hunting
    # constraint starts; RL Zoo's wrappers and callbacks carry neither the stability monitor
    # nor the constraint (docs/agents.md, "Stability monitor and hunting constraint").
    hp = yaml.safe_load(ZOO_CONFIG.read_text())["FCIRW-Service-v0"]
    ppo = json.loads((ROOT / "agents" / "configs" / "ppo.json").read_text())
    for k in ("n_envs", "n_steps", "batch_size", "n_epochs", "learning_rate", "gamma",
              "gae_lambda", "clip_range", "ent_coef", "max_grad_norm"):  # fmt: skip
        assert hp[k] == ppo[k], k
    assert hp["n_timesteps"] == ppo["hunting_constraint"]["start_timesteps"]
    assert "stability_monitor" not in hp and "hunting_constraint" not in hp
    assert hp["env_wrapper"][0] == {"agents.wrappers.ResidualAction": ppo["residual"]}
    assert hp["env_wrapper"][1] == "agents.wrappers.FairTermination"
    # the file repeats FCIRW-Service-v0's settings for the held-out callback: the same ones
    from fcirw_gym.env.registration import BENCHMARK_SETTINGS

    assert {k: hp["env_kwargs"][k] for k in BENCHMARK_SETTINGS} == BENCHMARK_SETTINGS
    cb = hp["callback"][0]["agents.rl_zoo.HeldoutEvalCallback"]
    assert cb["residual"] == ppo["residual"] and cb["env_kwargs"] == hp["env_kwargs"]


def test_callback_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError, match="n_eval_episodes"):
        HeldoutEvalCallback(n_eval_episodes=0)
    with pytest.raises(ValueError, match="eval_freq"):
        HeldoutEvalCallback(eval_freq=-5)
    with pytest.raises(ValueError, match="env_kwargs"):
        HeldoutEvalCallback(env_kwargs=["split", "test"])


def test_rl_zoo_short(tmp_path: Path) -> None:
    """CI's short form: 1 s episodes, 2 envs, 1024 steps, one validation line."""
    cb = ("[{'agents.rl_zoo.HeldoutEvalCallback': {'env_kwargs': {'duration_s': 1.0}, "
          "'residual': {'base': 'heuristic', 'scale': 0.5}, 'n_eval_episodes': 1, "
          "'eval_freq': 512}}]")  # fmt: skip
    run = zoo_train(tmp_path, "-n", "1024", "--eval-freq", "-1", "--env-kwargs", "duration_s:1.0",
                    "--hyperparams", "n_envs:2", "n_steps:128", "batch_size:128",
                    f"callback:{cb}")  # fmt: skip
    rep = json.loads((run / "best_heldout" / "heldout_evaluations.json").read_text())
    assert [e["timesteps"] for e in rep["evaluations"]] == [512, 1024]
    check_run(run, 1024)


def test_rl_zoo_documented_command(tmp_path: Path) -> None:
    """The documented command as it is, for 4096 steps (32 envs, 15 s lines, 6 validation lines;
    under a minute here, so not marked slow)."""
    run = zoo_train(tmp_path, "-n", "4096")
    check_run(run, 4096)
