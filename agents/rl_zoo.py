"""RL Zoo 3 support: the shipped hyperparameter file and its held-out evaluation callback.

The project's default agent's first phase (PPO, residual on the heuristic, fair termination,
reward normalisation, the 4 M timesteps before the hunting constraint starts;
agents/configs/ppo.json; RL Zoo carries neither the stability monitor nor the constraint)
trains under RL Zoo 3 with the file shipped in the package, ``agents/configs/rl_zoo3_ppo.yml``::

    python -m rl_zoo3.train --algo ppo --env FCIRW-Service-v0 --gym-packages fcirw_gym \
        --conf-file "$(python -m agents.rl_zoo)"

(``python -m agents.rl_zoo`` prints the file's path.) The file names the Gymnasium wrappers of
:mod:`agents.wrappers` by import path (``env_wrapper``) and adds
:class:`HeldoutEvalCallback`: RL Zoo's own evaluation runs on its ``--eval-env-kwargs`` (by
default the training env's settings, i.e. random lines of the *training* split), and a Zoo
hyperparameter file cannot set those, so the callback evaluates on the validation lines of the
held-out split that ``train.py`` validates on (:func:`agents.evaluate.scenario_set`
``("validation", n)``, disjoint from the ``heldout`` test lines), keeps the best model on them
(``<log folder>/best_heldout/best_model.zip``) and writes the model configuration beside it and
beside RL Zoo's final model, so ``python -m agents.evaluate --policy <that zip>`` evaluates
either on the held-out test lines next to the SB3 and RLlib agents. It also evaluates once at
the end of training and writes ``heldout_evaluations.json`` and a PNG plot of the held-out
return against timesteps.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import EvalCallback

from agents.evaluate import write_json_atomic
from agents.training import DEFAULT_ENV, TrainConfig, make_eval_env, write_model_config

#: The shipped RL Zoo 3 hyperparameter file.
ZOO_CONFIG = Path(__file__).resolve().parent / "configs" / "rl_zoo3_ppo.yml"

__all__ = ["ZOO_CONFIG", "HeldoutEvalCallback", "zoo_config_path"]


def zoo_config_path() -> Path:
    """The path of the shipped RL Zoo 3 hyperparameter file."""
    return ZOO_CONFIG


def _positive(name: str, v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
        raise ValueError(f"{name} = {v!r} must be an int >= 1")
    return int(v)


class HeldoutEvalCallback(EvalCallback):
    """EvalCallback on the validation lines of the held-out split (as ``train.py``'s).

    Args:
        env_kwargs: the training env's FCIRWEnv settings (the scenario and split are replaced
            by the validation lines); the shipped file passes the same mapping as its
            ``env_kwargs`` (a YAML anchor).
        residual: the residual spec of the training wrappers, ``{base, scale[, params]}``
            (None: not residual); the same mapping as ``agents.wrappers.ResidualAction``'s.
        fair_termination: whether the training env has ``agents.wrappers.FairTermination``.
        stability_supervisor: the settings of ``agents.wrappers.StabilitySupervision`` when the
            training env has it (put it before ``ResidualAction`` in ``env_wrapper``; {}: its
            defaults; None: none): the validation runs with it and the saved model
            configuration carries it, so ``agents.evaluate`` applies it too.
        n_eval_episodes: validation lines (one episode each, reset seed 0).
        eval_freq: timesteps between evaluations (divided by the training env's ``num_envs``
            here, as RL Zoo does for its own callbacks); the callback also evaluates once at the
            end of training.
        best_model_save_path: folder of the best model; "auto": ``best_heldout/`` in RL Zoo's
            log folder (where the training env's Monitor writes), None: not saved.
    """

    def __init__(
        self,
        env_kwargs: Mapping[str, Any] | None = None,
        residual: Mapping[str, Any] | None = None,
        fair_termination: bool = True,
        stability_supervisor: Mapping[str, Any] | None = None,
        n_eval_episodes: int = 3,
        eval_freq: int = 50_000,
        best_model_save_path: str | None = "auto",
        gamma: float = 0.99,
        verbose: int = 1,
    ) -> None:
        n = _positive("n_eval_episodes", n_eval_episodes)
        self._eval_freq_steps = _positive("eval_freq", eval_freq)
        if env_kwargs is not None and not isinstance(env_kwargs, Mapping):
            raise ValueError(f"env_kwargs = {env_kwargs!r} must be a mapping of FCIRWEnv settings")
        env = {**DEFAULT_ENV, **dict(env_kwargs or {})}
        env.pop("scenario", None)
        env.pop("split", None)
        self.train_config = TrainConfig(
            algo="ppo",
            env=env,
            residual=dict(residual) if residual else None,
            fair_termination=bool(fair_termination),
            stability_supervisor=None
            if stability_supervisor is None
            else dict(stability_supervisor),
            normalize=True,
            eval_episodes=n,
            hyperparams={"gamma": float(gamma)},
        )
        super().__init__(
            make_eval_env(self.train_config, n),
            n_eval_episodes=n,
            eval_freq=self._eval_freq_steps,
            deterministic=True,
            verbose=verbose,
        )
        self._auto_path = best_model_save_path == "auto"
        self.best_model_save_path = None if self._auto_path else best_model_save_path
        self.zoo_log_folder: Path | None = None
        self._reported_at = -1

    def _init_callback(self) -> None:
        self.eval_freq = max(self._eval_freq_steps // max(self.training_env.num_envs, 1), 1)
        algo = type(self.model).__name__.lower()
        if algo in ("ppo", "sac", "td3"):
            self.train_config.algo = algo
        self.zoo_log_folder = self._monitor_folder()
        if self._auto_path and self.zoo_log_folder is not None:
            self.best_model_save_path = str(self.zoo_log_folder / "best_heldout")
        if self.best_model_save_path is not None:
            self.log_path = os.path.join(self.best_model_save_path, "evaluations")
            write_model_config(Path(self.best_model_save_path) / "best_model", self.train_config)
        if self.zoo_log_folder is not None:
            # RL Zoo saves its final model as <log folder>/<env id>.zip
            try:
                env_id = self.training_env.get_attr("spec", indices=[0])[0].id
            except (AttributeError, IndexError):
                env_id = "FCIRW-Service-v0"
            write_model_config(self.zoo_log_folder / env_id, self.train_config)
        super()._init_callback()

    def _monitor_folder(self) -> Path | None:
        """RL Zoo's log folder: where the training env's Monitor writes (None if it doesn't)."""
        try:
            writer = self.training_env.get_attr("results_writer", indices=[0])[0]
        except (AttributeError, IndexError):
            return None
        fh = getattr(writer, "file_handler", None)
        return None if fh is None else Path(fh.name).resolve().parent

    def _on_training_end(self) -> None:
        if not self.evaluations_timesteps or self.evaluations_timesteps[-1] != self.num_timesteps:
            calls = self.n_calls
            self.n_calls = self.eval_freq  # evaluate now, whatever the step count
            try:
                self._on_step()
            finally:
                self.n_calls = calls
        if self._reported_at != self.num_timesteps:  # RL Zoo ends its first callback twice
            self.write_report()
            self._reported_at = self.num_timesteps

    def write_report(self) -> Path | None:
        """heldout_evaluations.json and heldout_evaluations.png in the best-model folder."""
        if self.best_model_save_path is None or not self.evaluations_timesteps:
            return None
        folder = Path(self.best_model_save_path)
        rows = [
            {"timesteps": int(t), "mean_reward": float(np.mean(r)), "rewards": list(map(float, r))}
            for t, r in zip(self.evaluations_timesteps, self.evaluations_results, strict=True)
        ]
        data = {"scenarios": "validation", "episodes": self.n_eval_episodes,
                "best_mean_reward": float(self.best_mean_reward), "evaluations": rows}  # fmt: skip
        path = write_json_atomic(folder / "heldout_evaluations.json", data)
        plot_heldout(rows, folder / "heldout_evaluations.png")
        if self.verbose:
            print(f"held-out validation return: {rows[-1]['mean_reward']:.2f} ({path})")
        return path


def plot_heldout(rows: list[dict[str, Any]], path: Path) -> Path:
    """Mean held-out validation return (and the episodes') against timesteps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    ts = [r["timesteps"] for r in rows]
    ax.plot(ts, [r["mean_reward"] for r in rows], "o-", label="mean")
    for r in rows:
        ax.plot([r["timesteps"]] * len(r["rewards"]), r["rewards"], ".", color="0.6")
    ax.set_xlabel("timesteps")
    ax.set_ylabel("return on validation lines (held-out split)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    """Print the shipped file's path (for ``--conf-file "$(python -m agents.rl_zoo)"``)."""
    args = sys.argv[1:] if argv is None else argv
    if args:
        print("usage: python -m agents.rl_zoo   (prints the shipped RL Zoo 3 file's path)")
        return 2
    print(ZOO_CONFIG)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
