"""What the policies, the wrappers, the evaluation and the training all need of the environment.

A leaf of ``agents``: it imports nothing else from the package, so :mod:`agents.policies`,
:mod:`agents.wrappers` and :mod:`agents.evaluate` can all depend on it without importing one
another in a circle.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from fcirw_gym.env.scenarios import Scenario


def force_to_action(normal_force: Any, max_normal_force: float) -> np.ndarray:
    """The environment's action for a normal-force command [N] (inverse of its linear map)."""
    return (np.asarray(normal_force, dtype=np.float64) / (0.5 * max_normal_force) - 1.0).astype(
        np.float32
    )


def action_to_force(action: Any, max_normal_force: float) -> np.ndarray:
    """The normal-force command [N] of an action, the environment's map N = (a + 1) / 2 * N_max
    (a clipped to [-1, 1] first, as the environment does); float64."""
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    return (a + 1.0) * (0.5 * max_normal_force)


def env_action_info(env_config: Mapping[str, Any] | None) -> tuple[int, float, tuple[Any, ...]]:
    """(n_actions, N_max [N], observation elements) of an environment configuration."""
    from fcirw_gym.env import FCIRWEnv

    kw = {k: v for k, v in (env_config or {}).items() if k not in ("scenario", "split")}
    env = FCIRWEnv(**kw)  # cheap: the car is built at reset
    try:
        n = int(env.action_space.shape[0])
        return n, float(env.max_normal_force), tuple(env.observation_elements)
    finally:
        env.close()


def make_env(env_config: Mapping[str, Any] | None, scenario: Scenario | str) -> Any:
    """A single FCIRWEnv with this configuration on this scenario."""
    from fcirw_gym.env import FCIRWEnv

    kw = dict(env_config or {})
    kw.pop("split", None)
    kw["scenario"] = scenario
    return FCIRWEnv(**kw)
