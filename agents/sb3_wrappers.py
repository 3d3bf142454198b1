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
from agents.stability import StabilitySupervisor
from agents.wrappers import FairTerminationLedger, LateralMotionFilter

__all__ = [
    "AtomicCheckpointCallback",
    "CheckpointFiles",
    "VecFairTermination",
    "VecLateralMotionPenalty",
    "VecResidualAction",
    "VecStabilitySupervisor",
    "checkpoint_files",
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
        try:
            y = np.stack([np.asarray(info["y_rel"], dtype=np.float64) for info in infos])
        except KeyError:
            raise KeyError(
                "VecLateralMotionPenalty needs infos[i]['y_rel']: build the native VecEnv with "
                "info_keys including 'y_rel'"
            ) from None
        pen = self.filter.penalty(y)
        for i, info in enumerate(infos):
            info["lateral_motion_penalty"] = float(pen[i])
        self.filter.clear(np.nonzero(done)[0])
        rew = (np.asarray(rew, dtype=np.float64) - pen).astype(np.float32)
        return obs, rew, done, infos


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
