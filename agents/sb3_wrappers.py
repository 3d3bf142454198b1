"""Stable-Baselines3 counterparts of :mod:`agents.wrappers`, and the training's checkpoints.

- :class:`VecResidualAction`, :class:`VecFairTermination`: ``VecEnvWrapper`` versions of
  :class:`agents.wrappers.ResidualActionVector` / :class:`agents.wrappers.FairTerminationVector`
  on the same arithmetic (:func:`agents.policies.residual_action`,
  :class:`agents.wrappers.FairTerminationLedger`), for SB3's autoresetting ``VecEnv`` (episode
  ends read from ``dones`` and ``infos[i]["TimeLimit.truncated"]``). The training puts them
  above ``VecMonitor``, so logged episode rewards and the evaluation callback's mean reward
  stay the environment's own; rewards leave as float32, as SB3's VecEnvs hand them over.
- :class:`VecLateralMotionPenalty`: the training's stability shaping
  (:class:`agents.wrappers.LateralMotionFilter`), from ``infos[i]["y_rel"]``.
- :class:`VecHuntingConstraint`, :class:`LagrangeMultiplierCallback`,
  :class:`FeasibleBestCallback`: Lagrangian training against the hunting constraint
  (:class:`agents.stability.HuntingConstraint`): the priced reward, the dual ascent after each
  rollout, and the choice of the best model among the validations within the budget.
- :class:`VecStabilityMonitor`: the stability monitor's envelopes appended to each
  sub-env's observation (:class:`agents.stability.StabilityMonitor`).
- :class:`VecStabilitySupervisor`: the stability supervisor on each sub-env's command
  (:class:`agents.stability.StabilitySupervisor`), from the observations.
- :class:`AtomicCheckpointCallback`: checkpoints under SB3's documented names
  (:func:`checkpoint_files`), each written to a temporary name and renamed.

Importing this module needs stable-baselines3 (the ``train`` extra).
"""

from __future__ import annotations

import inspect
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from agents.policies import Policy, residual_action
from agents.stability import HuntingConstraint, StabilityMonitor, StabilitySupervisor
from agents.wrappers import FairTerminationLedger, LateralMotionFilter

__all__ = [
    "AtomicCheckpointCallback",
    "CheckpointFiles",
    "FeasibleBestCallback",
    "LagrangeMultiplierCallback",
    "VecHuntingConstraint",
    "VecFairTermination",
    "VecLateralMotionPenalty",
    "VecResidualAction",
    "VecStabilityMonitor",
    "VecStabilitySupervisor",
    "checkpoint_files",
    "hunting_constraint_of",
    "parse_checkpoint",
]


class _PicklableVecEnvWrapper(VecEnvWrapper):
    """A VecEnvWrapper that pickles: VecEnvWrapper keeps its class's members (unpicklable
    mapping proxies among them) in ``class_attributes``, rebuilt here after unpickling, and
    its attribute forwarding (``__getattr__``) must not run on a half-built object."""

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state.pop("class_attributes", None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.class_attributes = dict(inspect.getmembers(self.__class__))


def _one_row_per_env(name: str, rows: Any, num_envs: int) -> Any:
    """rows (a per-env filter or supervisor), checked to have num_envs rows."""
    if rows.num_envs != num_envs:
        raise ValueError(
            f"{name}.num_envs = {rows.num_envs} must equal the VecEnv's num_envs = {num_envs}"
        )
    return rows


class VecResidualAction(_PicklableVecEnvWrapper):
    """The agent corrects a base policy: each sub-env receives
    ``clip(base(obs) + scale * action, -1, 1)`` (float32), obs the observation it acted on.

    Args:
        venv: the VecEnv (FCIRW cars; observations as the base policy reads them).
        base: the base policy (:func:`agents.policies.residual_base` builds it from a config).
        scale: the correction's gain in action units (>= 0; 0.5: +-5 kN of a 20 kN N_max). A
            positive action raises the normal force.
    """

    def __init__(self, venv: VecEnv, base: Policy, scale: float) -> None:
        super().__init__(venv)
        self.base = base
        self.scale = float(scale)
        self.last_obs: np.ndarray | None = None

    def reset(self) -> Any:
        self.last_obs = self.venv.reset()
        return self.last_obs

    def step_async(self, actions: np.ndarray) -> None:
        assert self.last_obs is not None, "reset() before step()"
        self.venv.step_async(residual_action(self.base, self.last_obs, actions, self.scale))

    def step_wait(self) -> Any:
        obs, rew, done, infos = self.venv.step_wait()
        self.last_obs = obs  # after an autoreset: the new episode's first observation
        return obs, rew, done, infos


class VecFairTermination(_PicklableVecEnvWrapper):
    """At a termination (``done`` and not ``TimeLimit.truncated``) after k of ``max_steps``
    steps, add ``(max_steps - k) * min(R_k / k, 0)`` to the reward (R_k: the episode's return
    so far, <= 0 in sum) and put minus that in ``infos[i]["fair_termination_cost"]``.

    Args:
        venv: the VecEnv.
        max_steps: the episode's length at its time limit, in control steps (>= 1).
    """

    def __init__(self, venv: VecEnv, max_steps: int) -> None:
        super().__init__(venv)
        self.ledger = FairTerminationLedger(self.num_envs, max_steps)
        self.max_steps = self.ledger.max_steps

    def reset(self) -> Any:
        self.ledger.clear()
        return self.venv.reset()

    def step_wait(self) -> Any:
        obs, rew, done, infos = self.venv.step_wait()
        rew = np.asarray(rew, dtype=np.float64).copy()
        led = self.ledger
        led.ret += rew
        led.steps += 1
        for i in np.nonzero(done)[0]:
            if not infos[i].get("TimeLimit.truncated", False):
                extra = led.charge(int(i))
                rew[i] += extra
                infos[i]["fair_termination_cost"] = -extra
            led.clear(i)
        return obs, rew.astype(np.float32), done, infos


class VecLateralMotionPenalty(_PicklableVecEnvWrapper):
    """Subtract each sub-env's lateral-motion penalty (:class:`LateralMotionFilter`: the
    amplitude of the wheelsets' displacement band-passed to the hunting band, causally, above
    a stability limit) from its reward; the
    penalty goes to ``infos[i]["lateral_motion_penalty"]``. The sub-envs' infos must carry
    ``"y_rel"`` (the native adapter: ``info_keys`` with "y_rel"). A finished episode's filter
    restarts from rest.

    Args:
        venv: the VecEnv.
        motion_filter: the penalty's arithmetic, one filter row per sub-env
            (``LateralMotionFilter(venv.num_envs, control_period, weight, ...)``).
    """

    def __init__(self, venv: VecEnv, motion_filter: LateralMotionFilter) -> None:
        super().__init__(venv)
        self.filter = _one_row_per_env("motion_filter", motion_filter, self.num_envs)

    def reset(self) -> Any:
        self.filter.clear()
        return self.venv.reset()

    def step_wait(self) -> Any:
        obs, rew, done, infos = self.venv.step_wait()
        pen = self.filter.penalty(_y_rel_of(infos, "VecLateralMotionPenalty"))
        for i, info in enumerate(infos):
            info["lateral_motion_penalty"] = float(pen[i])
        self.filter.clear(np.nonzero(done)[0])
        rew = (np.asarray(rew, dtype=np.float64) - pen).astype(np.float32)
        return obs, rew, done, infos


def _y_rel_of(infos: Any, who: str) -> np.ndarray:
    try:
        return np.stack([np.asarray(info["y_rel"], dtype=np.float64) for info in infos])
    except KeyError:
        raise KeyError(
            f"{who} needs infos[i]['y_rel']: build the native VecEnv with info_keys including "
            "'y_rel'"
        ) from None


class VecHuntingConstraint(_PicklableVecEnvWrapper):
    """Price each sub-env's unsafe steps (:class:`agents.stability.HuntingConstraint`: an
    envelope of the wheelsets' band-passed lateral motion above the hunting amplitude): the
    reward becomes r - lam c, lam the constraint's current multiplier (set by
    :class:`LagrangeMultiplierCallback`); c goes to ``infos[i]["hunting_cost"]``. With
    ``price=False`` it only counts (the validation env: its unsafe-step rate for
    :class:`FeasibleBestCallback`). The sub-envs' infos must carry ``"y_rel"``; a finished
    episode's filter restarts from rest.
    """

    def __init__(self, venv: VecEnv, constraint: HuntingConstraint, price: bool = True) -> None:
        super().__init__(venv)
        self.constraint = _one_row_per_env("constraint", constraint, self.num_envs)
        self.price = bool(price)

    def reset(self) -> Any:
        self.constraint.clear()
        return self.venv.reset()

    def step_wait(self) -> Any:
        obs, rew, done, infos = self.venv.step_wait()
        c = self.constraint.cost(_y_rel_of(infos, "VecHuntingConstraint"))
        for i, info in enumerate(infos):
            info["hunting_cost"] = float(c[i])
        self.constraint.clear(np.nonzero(done)[0])
        if self.price:
            rew = (np.asarray(rew, dtype=np.float64) - self.constraint.multiplier * c).astype(
                np.float32
            )
        return obs, rew, done, infos


def hunting_constraint_of(venv: Any) -> HuntingConstraint:
    """The constraint of the ``VecHuntingConstraint`` in venv's wrapper chain."""
    from stable_baselines3.common.vec_env import unwrap_vec_wrapper

    w = unwrap_vec_wrapper(venv, VecHuntingConstraint)
    if w is None:
        raise ValueError("the VecEnv has no VecHuntingConstraint wrapper")
    return w.constraint


class LagrangeMultiplierCallback(BaseCallback):
    """After each rollout, the dual ascent step of the training env's hunting constraint on the
    rollout's rate of unsafe steps (:meth:`HuntingConstraint.update_multiplier`), from the
    constraint's ``start_timesteps`` on. ``history``
    keeps (timesteps, rate, multiplier) per rollout; the logger gets ``constraint/unsafe_rate``
    and ``constraint/multiplier``."""

    def __init__(self, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.history: list[dict[str, float]] = []

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        con = hunting_constraint_of(self.training_env)
        rate = con.take_rate()
        if self.num_timesteps >= con.start_timesteps:
            lam = con.update_multiplier(rate)
        else:
            lam = con.multiplier
        self.history.append(
            {"timesteps": int(self.num_timesteps), "unsafe_rate": rate, "multiplier": lam}
        )
        self.logger.record("constraint/unsafe_rate", rate)
        self.logger.record("constraint/multiplier", lam)


class FeasibleBestCallback(BaseCallback):
    """The ``callback_after_eval`` of an ``EvalCallback`` whose eval env counts unsafe steps
    (``VecHuntingConstraint(price=False)``): keeps as best model the validation with the
    highest mean reward among those whose unsafe-step rate is within the budget; until one is,
    the one with the smallest excess (ties: the higher reward). Saves ``<save_path>/
    best_model.zip`` and appends each validation's (timesteps, mean_reward, unsafe_rate,
    feasible, saved) to ``history``. Like SB3's ``EvalCallback``, a resumed training starts
    its choice afresh.

    Args:
        save_path: folder of the best model.
        budget: the allowed rate of unsafe steps (as the training constraint's).
    """

    def __init__(self, save_path: str | Path, budget: float, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.save_path = Path(save_path)
        self.budget = float(budget)
        self.best_key: tuple[float, float] | None = None
        self.history: list[dict[str, Any]] = []

    def _on_step(self) -> bool:
        parent = self.parent
        if parent is None or not hasattr(parent, "last_mean_reward"):
            raise ValueError("FeasibleBestCallback must be an EvalCallback's callback_after_eval")
        rate = hunting_constraint_of(parent.eval_env).take_rate()
        reward = float(parent.last_mean_reward)
        excess = max(rate - self.budget, 0.0)
        key = (excess, -reward)
        better = self.best_key is None or key < self.best_key
        self.history.append({"timesteps": int(self.num_timesteps), "mean_reward": reward,
                             "unsafe_rate": rate, "feasible": excess == 0.0,
                             "saved": better})  # fmt: skip
        if better:
            self.best_key = key
            self.save_path.mkdir(parents=True, exist_ok=True)
            self.model.save(str(self.save_path / "best_model"))
        return True


class VecStabilityMonitor(_PicklableVecEnvWrapper):
    """Append the stability monitor's four scaled envelopes to each sub-env's observation
    (:class:`agents.stability.StabilityMonitor`), as ``SB3Policy`` with the monitor does in
    evaluation: every observation is fed once, a new episode's first from rest. At an
    autoreset the terminal observation (``infos[i]["terminal_observation"]``) gets the ended
    episode's envelopes. Put it directly above ``VecMonitor``: the wrappers above read the
    environment's elements where they are, the model sees the longer observation.
    """

    def __init__(self, venv: VecEnv, monitor: StabilityMonitor) -> None:
        self.monitor = _one_row_per_env("monitor", monitor, venv.num_envs)
        super().__init__(venv, observation_space=monitor.observation_space(venv.observation_space))

    def reset(self) -> Any:
        self.monitor.clear()
        return self.monitor.augment(self.venv.reset())

    def step_wait(self) -> Any:
        obs, rew, done, infos = self.venv.step_wait()
        obs = np.asarray(obs, dtype=np.float32)
        ended = np.nonzero(done)[0]
        # an ended episode's last observation is fed to its monitor, then the new one's first
        last = [i for i in ended if infos[i].get("terminal_observation") is not None]
        fed = obs.copy()
        for i in last:
            fed[i] = np.asarray(infos[i]["terminal_observation"], dtype=np.float32)
        out = self.monitor.augment(fed)
        for i in last:
            infos[i]["terminal_observation"] = out[i].copy()
        if len(ended):
            self.monitor.clear(ended)
            out[ended] = self.monitor.augment(obs[ended], rows=ended)
        return out, rew, done, infos


class VecStabilitySupervisor(_PicklableVecEnvWrapper):
    """Each sub-env's command passes the stability supervisor before the car: it releases a
    bogie's coupling towards the fallback force while its wheelsets' band-passed lateral motion
    is large (:class:`agents.stability.StabilitySupervisor`, fed the observations the commands
    were chosen on; a finished episode's monitor restarts from rest). The release per actuator
    goes to ``infos[i]["supervisor_release"]`` (0: none, 1: full fallback).

    Wrap it *inside* ``VecResidualAction``, so it supervises the final command.

    Args:
        venv: the VecEnv.
        supervisor: one supervisor row per sub-env (``num_envs`` equal to the VecEnv's).
    """

    def __init__(self, venv: VecEnv, supervisor: StabilitySupervisor) -> None:
        super().__init__(venv)
        self.supervisor = _one_row_per_env("supervisor", supervisor, self.num_envs)

    def reset(self) -> Any:
        obs = self.venv.reset()
        self.supervisor.clear()
        self.supervisor.observe_observation(obs)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self.venv.step_async(self.supervisor.limit(actions))

    def step_wait(self) -> Any:
        release = self.supervisor.release.copy()
        obs, rew, done, infos = self.venv.step_wait()
        for i, info in enumerate(infos):
            info["supervisor_release"] = release[i]
        self.supervisor.clear(np.nonzero(done)[0])
        self.supervisor.observe_observation(obs)  # after an autoreset: the new episode's first
        return obs, rew, done, infos


# ---------------------------------------------------------------------------------------------
# Checkpoints
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CheckpointFiles:
    """The files of one checkpoint, under CheckpointCallback's documented names."""

    model: Path  # <prefix>_<steps>_steps.zip
    replay_buffer: Path  # <prefix>_replay_buffer_<steps>_steps.pkl
    vecnormalize: Path  # <prefix>_vecnormalize_<steps>_steps.pkl
    num_timesteps: int


def checkpoint_files(save_path: str | Path, name_prefix: str, num_timesteps: int
                     ) -> CheckpointFiles:  # fmt: skip
    """The files SB3's ``CheckpointCallback(save_path, name_prefix)`` writes at num_timesteps."""
    d, n = Path(save_path), int(num_timesteps)
    return CheckpointFiles(
        model=d / f"{name_prefix}_{n}_steps.zip",
        replay_buffer=d / f"{name_prefix}_replay_buffer_{n}_steps.pkl",
        vecnormalize=d / f"{name_prefix}_vecnormalize_{n}_steps.pkl",
        num_timesteps=n,
    )


_CHECKPOINT_RE = re.compile(r"^(?P<prefix>.+)_(?P<steps>\d+)_steps\.zip$")


def parse_checkpoint(path: str | Path) -> CheckpointFiles | None:
    """The files of the checkpoint whose model is ``path`` (``<prefix>_<steps>_steps.zip``);
    None for a model zip not named so (e.g. ``model.zip``, ``best_model.zip``)."""
    p = Path(path)
    m = _CHECKPOINT_RE.match(p.name)
    if m is None:
        return None
    return checkpoint_files(p.parent, m["prefix"], int(m["steps"]))


class AtomicCheckpointCallback(BaseCallback):
    """A checkpoint every ``save_freq`` calls (per sub-env steps, as SB3's CheckpointCallback):
    the model, the replay buffer (off-policy algorithms, ``save_replay_buffer``) and the
    VecNormalize statistics (``save_vecnormalize``), under CheckpointCallback's names
    (:func:`checkpoint_files`).

    Each file is written to a temporary name and renamed, so an interrupted checkpoint never
    leaves a truncated file that a resume would pick. The save waits for the rollout's end
    (SB3 calls ``on_step`` before the step's transitions enter the buffers), so model, counters
    and replay buffer match at a checkpoint.
    """

    def __init__(
        self,
        save_freq: int,
        save_path: str | Path,
        name_prefix: str = "rl_model",
        save_replay_buffer: bool = False,
        save_vecnormalize: bool = False,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        self.save_freq = int(save_freq)
        self.save_path = Path(save_path)
        self.name_prefix = name_prefix
        self.save_replay_buffer = save_replay_buffer
        self.save_vecnormalize = save_vecnormalize
        self._due = False

    def _init_callback(self) -> None:
        self.save_path.mkdir(parents=True, exist_ok=True)

    @staticmethod
    def _atomic(final: Path, save: Any) -> None:
        tmp = final.with_name(f".{final.stem}.{os.getpid()}.tmp{final.suffix}")
        try:
            save(str(tmp))
            os.replace(tmp, final)
        finally:
            if tmp.exists():
                tmp.unlink()

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            self._due = True
        return True

    def _on_rollout_end(self) -> None:
        if not self._due:
            return
        self._due = False
        files = checkpoint_files(self.save_path, self.name_prefix, self.num_timesteps)
        self._atomic(files.model, self.model.save)
        if self.save_replay_buffer and getattr(self.model, "replay_buffer", None):
            self._atomic(files.replay_buffer, self.model.save_replay_buffer)
        vn = self.model.get_vec_normalize_env()
        if self.save_vecnormalize and vn is not None:
            self._atomic(files.vecnormalize, vn.save)
