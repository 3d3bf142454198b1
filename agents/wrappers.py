"""Gymnasium wrappers of the training: residual actions and fair termination.

Module-level classes, so they can be imported, named in an RL Zoo hyperparameter file
(``env_wrapper: [{agents.wrappers.ResidualAction: {base: heuristic, scale: 0.5}}]``) and pickled
by name.

- :class:`ResidualAction` / :class:`ResidualActionVector`: the agent's action is a correction
  of a base policy's: the environment receives ``clip(base(obs) + scale * action, -1, 1)``.
- :class:`FairTermination` / :class:`FairTerminationVector`: at a termination (a derailment-risk
  stop, not a truncation at the time limit) the reward is charged the cost the episode would
  still have incurred, so that ending an episode early never pays.
- :class:`StabilitySupervision` / :class:`StabilitySupervisionVector`: the stability supervisor
  (:class:`agents.stability.StabilitySupervisor`) on the command that reaches the car; wrap
  it inside :class:`ResidualAction`, so it supervises the final command.
- :class:`LateralMotionPenalty`: training-only shaping that charges the wheelsets' lateral
  *motion* above a stability limit (the amplitude of their displacement band-passed to the
  hunting band, causally), so an agent is taught not to buy a smaller curving offset with a
  sustained oscillation (docs/agents.md, "Stability shaping").

The first of each pair wraps a single ``gymnasium.Env`` (``FCIRWEnv``), the second a
``gymnasium.vector.VectorEnv`` (``FCIRWVectorEnv``, either autoreset mode). Stable-Baselines3's
``VecEnv`` counterparts the training uses, on the same arithmetic, are in
:mod:`agents.sb3_wrappers`.

Units and signs: actions are the environment's, Box [-1, 1] per actuator, mapped linearly to
a normal-force command ``N = (a + 1) / 2 * N_max`` (N_max = ``ActuatorParams.max_normal_force``,
20 kN by default); a positive correction raises the normal force (a stiffer coupling). Rewards
are the environment's (minus the weighted cost terms, <= 0 per step).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper

from agents.policies import (
    Policy,
    make_base_policy,
    monitor_for_layout,
    residual_action,
    supervisor_for_layout,
)
from agents.stability import (
    MOTION_BAND_HZ,
    MOTION_LIMIT_M,
    MOTION_WINDOW_S,
    LateralMotionFilter,
    StabilitySupervisor,
)
from agents.stability import check_positive_int as _positive_int

__all__ = [
    "FairTermination",
    "FairTerminationVector",
    "LateralMotionFilter",
    "LateralMotionPenalty",
    "ResidualAction",
    "ResidualActionVector",
    "StabilityMonitorObservation",
    "StabilitySupervision",
    "StabilitySupervisionVector",
    "episode_steps",
    "fair_termination_extra",
]


# ---------------------------------------------------------------------------------------------
# Shared arithmetic (also used by agents.sb3_wrappers)
# ---------------------------------------------------------------------------------------------
def episode_steps(duration_s: float, control_period: float) -> int:
    """Control steps of an episode that runs to its time limit: floor(duration / period)."""
    return int(math.floor(duration_s / control_period + 1e-9))


def fair_termination_extra(episode_return: float, steps: int, max_steps: int) -> float:
    """The reward added at a termination after ``steps`` steps of ``max_steps``:
    remaining steps x the episode's mean step reward so far, if that mean is negative (a cost);
    0 otherwise. <= 0 (the sign of a reward)."""
    remaining = max(max_steps - int(steps), 0)
    mean_r = episode_return / max(int(steps), 1)
    return remaining * min(mean_r, 0.0)


class FairTerminationLedger:
    """Per-env running return and step count of the current episodes (float64, int64)."""

    def __init__(self, num_envs: int, max_steps: int) -> None:
        self.max_steps = _positive_int("max_steps", max_steps)
        self.ret = np.zeros(int(num_envs))
        self.steps = np.zeros(int(num_envs), dtype=np.int64)

    def clear(self, idx: Any = slice(None)) -> None:
        self.ret[idx] = 0.0
        self.steps[idx] = 0

    def charge(self, i: int) -> float:
        """The extra reward of env i terminating now (see :func:`fair_termination_extra`)."""
        return fair_termination_extra(self.ret[i], int(self.steps[i]), self.max_steps)


def _base_from_spec(
    base: Policy | str,
    params: Mapping[str, Any] | None,
    n_actions: int,
    max_normal_force: float,
    elements: Any,
) -> Policy:
    if isinstance(base, str):
        return make_base_policy(base, n_actions, max_normal_force, elements, params)
    if params:
        raise ValueError("params applies to a base given by name ('heuristic'), not a Policy")
    if not isinstance(base, Policy):
        raise TypeError(f"base = {base!r} must be a Policy or 'heuristic' / 'passive'")
    return base


def _check_scale(scale: float) -> float:
    s = float(scale)
    if not (math.isfinite(s) and s >= 0.0):
        raise ValueError(f"scale = {scale!r} must be finite and >= 0")
    return s


# ---------------------------------------------------------------------------------------------
# Residual actions
# ---------------------------------------------------------------------------------------------
class ResidualAction(gym.ActionWrapper[np.ndarray, np.ndarray, np.ndarray]):
    """The agent corrects a base policy: the env receives ``clip(base(obs) + scale * a, -1, 1)``.

    Args:
        env: an FCIRW environment (or any env whose observations the base policy reads).
        base: the base policy, a :class:`agents.policies.Policy` or a name: "heuristic"
            (:class:`agents.policies.HeuristicPolicy`, its observation indices looked up in the
            env's ``observation_elements``) or "passive" (the constant N0).
        scale: the correction's gain, in action units per action unit (>= 0): with the action
            box [-1, 1] the correction reaches +-scale, i.e. +-scale/2 * N_max in normal force
            (the shipped configs' 0.5: +-5 kN of the default 20 kN; 1: the whole range). A
            positive action raises the normal force.
        params: :class:`agents.policies.HeuristicParams` fields for base="heuristic".

    The action space is unchanged (Box [-1, 1], float32); ``obs`` is the observation the agent
    acted on (the last one returned by reset/step). The applied action is float32.
    """

    def __init__(
        self,
        env: gym.Env,
        base: Policy | str = "heuristic",
        scale: float = 1.0,
        params: Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__(env)
        u = env.unwrapped
        n_actions = int(env.action_space.shape[0])
        self.base = _base_from_spec(
            base, params, n_actions, float(u.max_normal_force), tuple(u.observation_elements)
        )
        self.scale = _check_scale(scale)
        self._last_obs: np.ndarray | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        obs, info = self.env.reset(seed=seed, options=options)
        self._last_obs = obs
        self.base.reset()
        return obs, info

    def step(self, action: np.ndarray) -> Any:
        obs, reward, terminated, truncated, info = self.env.step(self.action(action))
        self._last_obs = obs
        return obs, reward, terminated, truncated, info

    def action(self, action: np.ndarray) -> np.ndarray:
        """The applied action for the agent's ``action`` at the last observation."""
        if self._last_obs is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        return residual_action(self.base, self._last_obs, action, self.scale)


class ResidualActionVector(VectorWrapper):
    """:class:`ResidualAction` for a vector env: every sub-env's action is corrected at once.

    Args:
        env: an ``FCIRWVectorEnv`` (either autoreset mode: the action of a car that the step
            resets is ignored by the env, so its correction does not matter).
        base, scale, params: as in :class:`ResidualAction`.
        max_normal_force: N_max [N] for a base given by name (None: the env's
            ``max_normal_force`` if it has one, else ``ActuatorParams().max_normal_force``).
    """

    def __init__(
        self,
        env: VectorEnv,
        base: Policy | str = "heuristic",
        scale: float = 1.0,
        params: Mapping[str, Any] | None = None,
        max_normal_force: float | None = None,
    ) -> None:
        super().__init__(env)
        u = env.unwrapped
        n_actions = int(env.single_action_space.shape[0])
        elements = tuple(getattr(u, "observation_elements", ()))
        nmax = _env_max_normal_force(u, max_normal_force)
        self.base = _base_from_spec(base, params, n_actions, nmax, elements)
        self.scale = _check_scale(scale)
        self._last_obs: np.ndarray | None = None

    def reset(self, *, seed: Any = None, options: dict[str, Any] | None = None) -> Any:
        obs, info = self.env.reset(seed=seed, options=options)
        self._last_obs = obs
        self.base.reset()
        return obs, info

    def step(self, actions: np.ndarray) -> Any:
        if self._last_obs is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        applied = residual_action(self.base, self._last_obs, actions, self.scale)
        obs, rew, term, trunc, info = self.env.step(applied)
        self._last_obs = obs  # SAME_STEP: after an autoreset, the new episode's first one
        return obs, rew, term, trunc, info


# ---------------------------------------------------------------------------------------------
# Stability supervision
# ---------------------------------------------------------------------------------------------
def _env_max_normal_force(u: Any, given: float | None) -> float:
    """N_max [N]: the given one, else the env's, else ActuatorParams' default."""
    if given is not None:
        return float(given)
    from fcirw_gym.params import ActuatorParams

    return float(getattr(u, "max_normal_force", ActuatorParams().max_normal_force))


def _supervisor_for_env(
    u: Any, num_envs: int, n_actions: int, max_normal_force: float | None, spec: Mapping[str, Any]
) -> StabilitySupervisor:
    sup = supervisor_for_layout(
        spec, num_envs, float(u.control_period), _env_max_normal_force(u, max_normal_force),
        n_actions, tuple(u.observation_elements),
    )  # fmt: skip
    assert sup is not None
    return sup


class StabilityMonitorObservation(gym.Wrapper[np.ndarray, np.ndarray, np.ndarray, np.ndarray]):
    """The env's observation with the stability monitor's four envelopes appended
    (``ws1..4_motion_envelope``: :class:`agents.stability.StabilityMonitor`, fed every
    observation of an episode in order, from rest at its reset): what a model trained with
    ``TrainConfig.stability_monitor`` sees, for other RL code. The wrappers of this module
    read the environment's elements where they are, so they may sit outside it.

    Args: the env (an FCIRW env), then the monitor's settings (``scale_m`` [m], ``band_hz``,
    ``window_s``; all optional).
    """

    def __init__(self, env: gym.Env, **settings: Any) -> None:
        super().__init__(env)
        u = env.unwrapped
        mon = monitor_for_layout(settings, 1, float(u.control_period),
                                 tuple(u.observation_elements))  # fmt: skip
        assert mon is not None
        self.monitor = mon
        self.observation_space = mon.observation_space(env.observation_space)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        obs, info = self.env.reset(seed=seed, options=options)
        self.monitor.clear()
        return self.monitor.augment(np.asarray(obs)[None])[0], info

    def step(self, action: np.ndarray) -> Any:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self.monitor.augment(np.asarray(obs)[None])[0], reward, terminated, truncated, info


class StabilitySupervision(gym.ActionWrapper[np.ndarray, np.ndarray, np.ndarray]):
    """The env receives the command after the stability supervisor: while a bogie's wheelsets
    oscillate in the hunting band its coupling is released towards the fallback force
    (:class:`agents.stability.StabilitySupervisor`, fed the observations the commands are
    chosen on; ``info["supervisor_release"]`` per actuator, 0 none to 1 full).

    Args: the env (an FCIRW env), then the supervisor's settings (``fallback_force`` [N],
    ``onset_m``, ``full_m`` [m], ``band_hz``, ``window_s``; all optional).
    """

    def __init__(self, env: gym.Env, **settings: Any) -> None:
        super().__init__(env)
        n_actions = int(env.action_space.shape[0])
        self.supervisor = _supervisor_for_env(env.unwrapped, 1, n_actions, None, settings)
        self._started = False

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        obs, info = self.env.reset(seed=seed, options=options)
        self.supervisor.clear()
        self.supervisor.observe_observation(np.asarray(obs)[None])
        self._started = True
        return obs, info

    def step(self, action: np.ndarray) -> Any:
        release = self.supervisor.release[0].copy()
        obs, reward, terminated, truncated, info = self.env.step(self.action(action))
        self.supervisor.observe_observation(np.asarray(obs)[None])
        return obs, reward, terminated, truncated, {**info, "supervisor_release": release}

    def action(self, action: np.ndarray) -> np.ndarray:
        """The supervised command for ``action`` at the last observation."""
        if not self._started:
            raise gym.error.ResetNeeded("call reset() before step()")
        return self.supervisor.limit(np.asarray(action)[None])[0]


class StabilitySupervisionVector(VectorWrapper):
    """:class:`StabilitySupervision` for a vector env (one monitor per sub-env; a sub-env's
    monitor restarts from rest with its episode, in either autoreset mode).

    Args: the vector env, ``max_normal_force`` [N] (None: the env's), then the supervisor's
    settings as in :class:`StabilitySupervision`.
    """

    def __init__(self, env: VectorEnv, max_normal_force: float | None = None, **settings: Any
                 ) -> None:  # fmt: skip
        super().__init__(env)
        mode = AutoresetMode(env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP))
        if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
            raise ValueError(f"autoreset mode {mode} is not supported (NEXT_STEP, SAME_STEP)")
        self._next_step = mode == AutoresetMode.NEXT_STEP
        n_actions = int(env.single_action_space.shape[0])
        self.supervisor = _supervisor_for_env(
            env.unwrapped, self.num_envs, n_actions, max_normal_force, settings
        )
        self._ended = np.zeros(self.num_envs, dtype=bool)
        self._started = False

    def reset(self, *, seed: Any = None, options: dict[str, Any] | None = None) -> Any:
        obs, info = self.env.reset(seed=seed, options=options)
        self.supervisor.clear()
        self.supervisor.observe_observation(obs)
        self._ended[:] = False
        self._started = True
        return obs, info

    def step(self, actions: np.ndarray) -> Any:
        if not self._started:
            raise gym.error.ResetNeeded("call reset() before step()")
        release = self.supervisor.release.copy()
        obs, rew, term, trunc, info = self.env.step(self.supervisor.limit(actions))
        ended = np.asarray(term, dtype=bool) | np.asarray(trunc, dtype=bool)
        if self._next_step:
            self.supervisor.clear(np.nonzero(self._ended)[0])  # this step reset them
            self._ended = ended & ~self._ended
        else:
            self.supervisor.clear(np.nonzero(ended)[0])  # obs: the new episodes' first
        self.supervisor.observe_observation(obs)
        return obs, rew, term, trunc, {**info, "supervisor_release": release}


# ---------------------------------------------------------------------------------------------
# Fair termination
# ---------------------------------------------------------------------------------------------
class FairTermination(gym.Wrapper[np.ndarray, np.ndarray, np.ndarray, np.ndarray]):
    """At a termination, charge the episode the cost it would still have incurred.

    When the env terminates after k of ``max_steps`` steps (a derailment-risk stop; not a
    truncation), the step's reward gets ``(max_steps - k) * min(R_k / k, 0)`` added, R_k the
    episode's return so far (rewards are minus costs, so this is <= 0); ``info`` then holds
    ``"fair_termination_cost"`` = minus that (>= 0, in reward units). Other steps are unchanged.

    Args:
        env: an FCIRW environment.
        max_steps: the episode's length at its time limit, in control steps (>= 1). None: from
            the env at every reset, ``floor(duration_s / control_period)`` with the env's
            ``duration_s`` setting or else the scenario's duration.
    """

    def __init__(self, env: gym.Env, max_steps: int | None = None) -> None:
        super().__init__(env)
        self.max_steps = None if max_steps is None else _positive_int("max_steps", max_steps)
        self._ret = 0.0
        self._steps = 0
        self._max = self.max_steps

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        obs, info = self.env.reset(seed=seed, options=options)
        self._ret = 0.0
        self._steps = 0
        if self.max_steps is None:
            u = self.env.unwrapped
            dur = u.settings.duration_s or u.scenario.duration_s
            self._max = episode_steps(float(dur), float(u.control_period))
        return obs, info

    def step(self, action: np.ndarray) -> Any:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._ret += float(reward)
        self._steps += 1
        if terminated:
            assert self._max is not None, "reset() before step()"
            extra = fair_termination_extra(self._ret, self._steps, self._max)
            reward = float(reward) + extra
            info = {**info, "fair_termination_cost": -extra}
        return obs, reward, terminated, truncated, info


class LateralMotionPenalty(gym.Wrapper[np.ndarray, np.ndarray, np.ndarray, np.ndarray]):
    """Training-only shaping: subtract :class:`LateralMotionFilter`'s penalty from each step's
    reward, computed from ``info["y_rel"]`` (the wheelsets' true lateral displacement); the
    penalty is put in ``info["lateral_motion_penalty"]`` (>= 0, reward units).

    The evaluation's combined cost stays the environment's own reward; this wrapper only
    changes what the agent is trained on. Args: the env, then :class:`LateralMotionFilter`'s
    weight, band_hz, limit_m and window_s.
    """

    def __init__(
        self,
        env: gym.Env,
        weight: float,
        band_hz: tuple[float, float] = MOTION_BAND_HZ,
        limit_m: float = MOTION_LIMIT_M,
        window_s: float = MOTION_WINDOW_S,
    ) -> None:
        super().__init__(env)
        period = float(env.unwrapped.control_period)
        self.filter = LateralMotionFilter(1, period, weight, band_hz, limit_m, window_s)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        self.filter.clear()
        return self.env.reset(seed=seed, options=options)

    def step(self, action: np.ndarray) -> Any:
        obs, reward, terminated, truncated, info = self.env.step(action)
        pen = float(self.filter.penalty(np.asarray(info["y_rel"])[None, :])[0])
        return (obs, float(reward) - pen, terminated, truncated,
                {**info, "lateral_motion_penalty": pen})  # fmt: skip


class FairTerminationVector(VectorWrapper):
    """:class:`FairTermination` for a vector env (per sub-env episode returns).

    Args:
        env: a vector env in ``AutoresetMode.NEXT_STEP`` (the step after an episode's end
            resets that sub-env and is not counted) or ``SAME_STEP``.
        max_steps: the episode's length at its time limit, in control steps (>= 1), the same for
            every sub-env.

    ``info["fair_termination_cost"]`` (float64, per sub-env, 0 where not charged) with the mask
    ``info["_fair_termination_cost"]``; rewards are float64.
    """

    def __init__(self, env: VectorEnv, max_steps: int) -> None:
        super().__init__(env)
        mode = AutoresetMode(env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP))
        if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
            raise ValueError(f"autoreset mode {mode} is not supported (NEXT_STEP, SAME_STEP)")
        self._next_step = mode == AutoresetMode.NEXT_STEP
        self.ledger = FairTerminationLedger(self.num_envs, max_steps)
        self.max_steps = self.ledger.max_steps
        self._resetting = np.zeros(self.num_envs, dtype=bool)

    def reset(self, *, seed: Any = None, options: dict[str, Any] | None = None) -> Any:
        obs, info = self.env.reset(seed=seed, options=options)
        self.ledger.clear()
        self._resetting[:] = False
        return obs, info

    def step(self, actions: np.ndarray) -> Any:
        obs, rew, term, trunc, info = self.env.step(actions)
        rew = np.asarray(rew, dtype=np.float64).copy()
        live = ~self._resetting  # NEXT_STEP: a resetting sub-env's step is no episode step
        led = self.ledger
        led.ret[live] += rew[live]
        led.steps[live] += 1
        charged = np.asarray(term, dtype=bool) & live
        cost = np.zeros(self.num_envs)
        for i in np.nonzero(charged)[0]:
            extra = led.charge(int(i))
            rew[i] += extra
            cost[i] = -extra
        ended = (np.asarray(term, dtype=bool) | np.asarray(trunc, dtype=bool)) & live
        led.clear(ended)
        if self._next_step:
            self._resetting = ended
        info = {**info, "fair_termination_cost": cost, "_fair_termination_cost": charged}
        return obs, rew, term, trunc, info
