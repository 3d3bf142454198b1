"""Training of SB3 agents on the FCIRW environment (used by ``train.py``).

- :class:`TrainConfig`: algorithm, budget, environment settings and hyperparameters; loaded from
  the built-in defaults (``agents/configs/<algo>.json``) updated by a JSON/TOML file (RL Zoo
  style: flat hyperparameters plus ``n_timesteps``, ``n_envs``, ``env_kwargs``, ``normalize``).
- :func:`train`: builds the vectorised environment (the native batched env through its SB3
  adapter when available), trains with a progress bar, TensorBoard logs when tensorboard is
  importable, checkpoints, an evaluation callback on validation tracks of the held-out split that
  keeps the best model, and saves the model with its environment configuration (JSON beside the
  zip). ``resume`` continues from a checkpoint.
- :class:`RunLock`: one training per output folder (``filelock``).

The wrappers it puts on the training env (residual actions, fair termination) are
:class:`agents.sb3_wrappers.VecResidualAction` / :class:`agents.sb3_wrappers.VecFairTermination`,
the SB3 forms of :mod:`agents.wrappers`.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import json
import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

try:  # Python 3.11+
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser from PyPI
    import tomli as tomllib

from filelock import FileLock, Timeout

from agents.envs import make_env
from agents.evaluate import fleet_of, scenario_set, write_json_atomic
from agents.policies import (
    ALGOS,
    HeuristicParams,
    algorithm_class,
    model_config_path,
    monitor_for,
    residual_base,
    supervisor_for,
)
from agents.wrappers import episode_steps
from fcirw_gym.env.registration import BENCHMARK_SETTINGS

CONFIG_DIR = Path(__file__).resolve().parent / "configs"
#: Keys of a config file that are not algorithm hyperparameters.
SPECIAL_KEYS = ("algo", "n_timesteps", "n_envs", "env_kwargs", "normalize", "policy",
                "eval_freq", "eval_episodes", "checkpoint_freq", "vec_env", "fair_termination",
                "seed", "device", "residual", "motion_penalty",
                "stability_supervisor", "hunting_constraint",
                "stability_monitor")  # fmt: skip
#: Environment settings of every run unless the config overrides them: FCIRW-Service-v0's (the
#: service fleet and the benchmark actuator, fcirw_gym.env.registration.BENCHMARK_SETTINGS).
DEFAULT_ENV: dict[str, Any] = {
    "action_mode": "per_wheelset",
    "observation": "sensors",
    **copy.deepcopy(BENCHMARK_SETTINGS),
}


class LockError(RuntimeError):
    """The output folder is in use by another running training."""


class RunLock:
    """An exclusive lock on an output folder, one training per folder (``filelock``).

    The lock is ``<out>/.train.lock``, held by the operating system (``flock``) for as long as
    the holder runs: a process that ends, even killed, releases it, so there is no stale lock
    to take over. The lock file itself may stay behind and means nothing when not held.
    ``<out>/.train.owner`` names the holder (pid and start time) for the refusal's message.
    :meth:`acquire` does not wait: a folder held by another training (or by another
    ``RunLock`` of this process) raises :class:`LockError` at once. Use as a context manager
    (or keep a reference: the lock is released when the object is garbage-collected).
    """

    def __init__(self, out: str | Path) -> None:
        self.out = Path(out)
        self.path = self.out / ".train.lock"
        self.owner_path = self.out / ".train.owner"
        self._lock: FileLock | None = None

    def acquire(self) -> RunLock:
        if self._lock is not None:
            raise LockError(f"this RunLock already holds {self.path}")
        self.out.mkdir(parents=True, exist_ok=True)
        lock = FileLock(self.path, thread_local=False)
        try:
            lock.acquire(timeout=0)
        except Timeout:
            raise LockError(
                f"output folder {str(self.out)!r} is locked by a running training "
                f"({self._owner()}, lock file {self.path}); wait for it to finish or choose "
                "another --out"
            ) from None
        self._lock = lock
        try:
            self.owner_path.write_text(f"{os.getpid()} {time.strftime('%Y-%m-%dT%H:%M:%S')}\n")
        except OSError:
            pass
        return self

    def _owner(self) -> str:
        try:
            pid, started = (self.owner_path.read_text().split() + ["?"])[:2]
            return f"pid {int(pid)}, started {started}"
        except (OSError, ValueError):
            return "owner unknown"

    def release(self) -> None:
        if self._lock is not None:
            self.owner_path.unlink(missing_ok=True)
            self._lock.release()
            self._lock = None

    @property
    def is_locked(self) -> bool:
        """Whether this object holds the lock."""
        return self._lock is not None

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


# ---------------------------------------------------------------------------------------------
# Configuration
# ---------------------------------------------------------------------------------------------
@dataclass
class TrainConfig:
    """Everything that defines a training run (JSON-able via :meth:`to_dict`).

    hyperparams: keyword arguments of the SB3 algorithm (``policy_kwargs`` as a dict; an
    ``activation_fn`` given as a name such as "tanh" or "relu").
    env: FCIRWEnv keyword settings (scenario "random" from the training split).
    normalize: VecNormalize the rewards (not the observations, which the environment scales).
    fair_termination: during training only, charge a terminated episode the cost it would still
    have incurred (remaining steps x its mean step cost so far), so ending an episode early by a
    derailment-risk termination never pays (see docs/agents.md).
    """

    algo: str = "ppo"
    timesteps: int = 200_000
    n_envs: int = 8
    seed: int = 0
    device: str = "cpu"
    policy: str = "MlpPolicy"
    hyperparams: dict[str, Any] = field(default_factory=dict)
    env: dict[str, Any] = field(default_factory=lambda: dict(DEFAULT_ENV))
    normalize: bool = True
    fair_termination: bool = True
    eval_freq: int = 50_000  # timesteps between evaluations on the validation tracks
    eval_episodes: int = 3  # validation tracks (held-out split, disjoint from the test tracks)
    checkpoint_freq: int = 50_000  # timesteps between checkpoints
    vec_env: str = "auto"  # "native" (batched env + SB3 adapter), "dummy", or "auto"
    #: residual learning: {"base": "heuristic"|"passive", "scale": s}; the agent's action a is
    #: applied as clip(base(obs) + s * a); None: the agent commands the forces directly
    residual: dict[str, Any] | None = None
    #: stability shaping during training only: {"weight": w} and optionally "band_hz",
    #: "limit_m", "window_s" charge each step w * mean_j max(a_j / limit - 1, 0), a_j the
    #: amplitude of wheelset j's band-passed lateral motion (agents.wrappers.
    #: LateralMotionFilter); the evaluation's cost is unchanged. None: off
    motion_penalty: dict[str, Any] | None = None
    #: the stability supervisor on the final command (agents.stability.StabilitySupervisor):
    #: {} for its defaults, or any of "fallback_force" [N], "onset_m", "full_m" [m],
    #: "band_hz", "window_s"; part of the agent, saved with the model, in training and
    #: evaluation alike. None: off
    stability_supervisor: dict[str, Any] | None = None
    #: Lagrangian training against hunting (agents.stability.HuntingConstraint): {"budget":
    #: b} and optionally "multiplier_lr", "initial_multiplier", "max_multiplier",
    #: "amplitude_m", "band_hz", "window_s". The training reward is r - lam c, c = 1 on a step
    #: whose band-passed lateral envelope exceeds the hunting amplitude; lam follows dual
    #: ascent on the rollouts' rate of such steps against b; the best model is the best
    #: validation within b. Training only: the evaluation's cost is unchanged. None: off
    hunting_constraint: dict[str, Any] | None = None
    #: the stability monitor's envelopes in the model's observation (agents.stability.
    #: StabilityMonitor): {} for its defaults, or any of "scale_m" [m], "band_hz",
    #: "window_s"; part of the agent, saved with the model. None: off
    stability_monitor: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"algo = {self.algo!r} is not allowed; valid: {list(ALGOS)}")
        for name in ("timesteps", "n_envs", "eval_freq", "eval_episodes", "checkpoint_freq"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < (0 if "freq" in name else 1):
                raise ValueError(f"{name} = {v!r} is not allowed: must be a positive int")
        if self.vec_env not in ("auto", "native", "dummy"):
            raise ValueError(f"vec_env = {self.vec_env!r}; valid: auto, native, dummy")
        if self.motion_penalty is not None:
            motion_filter(self, 1)  # checks the keys and values now, not at the first step
        if self.stability_supervisor is not None:
            supervisor_for(self.stability_supervisor, env_config_for(self))  # checks them now
        if self.hunting_constraint is not None:
            hunting_constraint(self, 1)  # checks them now
        if self.stability_monitor is not None:
            monitor_for(self.stability_monitor, env_config_for(self))  # checks them now

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> TrainConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        bad = sorted(set(d) - names)
        if bad:
            raise ValueError(f"unknown TrainConfig field(s) {bad}; valid: {sorted(names)}")
        return cls(**copy.deepcopy(dict(d)))


def read_config_file(path: str | Path) -> dict[str, Any]:
    """A JSON or TOML hyperparameter file as a dict (errors name the file)."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"config file {str(p)!r} does not exist")
    try:
        if p.suffix.lower() == ".json":
            data = json.loads(p.read_text())
        elif p.suffix.lower() == ".toml":
            data = tomllib.loads(p.read_text())
        else:
            raise ValueError(f"config file {str(p)!r}: suffix must be .json or .toml")
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as e:
        raise ValueError(f"config file {str(p)!r} is not valid: {e}") from e
    if not isinstance(data, dict):
        raise ValueError(f"config file {str(p)!r} must hold a table/object")
    return data


def apply_zoo_dict(cfg: TrainConfig, data: Mapping[str, Any]) -> TrainConfig:
    """Update cfg by an RL-Zoo-style dict: special keys (see SPECIAL_KEYS) and hyperparameters."""
    d = cfg.to_dict()
    hp = dict(d["hyperparams"])
    for k, v in data.items():
        if k == "algo":
            d["algo"] = str(v).lower()
        elif k == "n_timesteps":
            d["timesteps"] = int(v)
        elif k == "env_kwargs":
            if not isinstance(v, Mapping):
                raise ValueError("env_kwargs must be a table/object of FCIRWEnv settings")
            d["env"] = {**d["env"], **v}
        elif k in ("residual", "motion_penalty", "hunting_constraint"):
            d[k] = dict(v) if v else None
        elif k in ("stability_supervisor", "stability_monitor"):
            d[k] = None if v is None or v is False else dict(v)
        elif k in ("normalize", "fair_termination"):
            d[k] = bool(v)
        elif k in SPECIAL_KEYS:
            d[k] = v
        else:
            hp[k] = v
    d["hyperparams"] = hp
    return TrainConfig.from_dict(d)


def default_config(algo: str = "ppo") -> TrainConfig:
    """The built-in defaults of an algorithm (agents/configs/<algo>.json)."""
    if algo not in ALGOS:
        raise ValueError(f"algo = {algo!r} is not allowed; valid: {list(ALGOS)}")
    cfg = TrainConfig(algo=algo)
    path = CONFIG_DIR / f"{algo}.json"
    if path.is_file():
        cfg = apply_zoo_dict(cfg, read_config_file(path))
    return cfg


def env_config_for(cfg: TrainConfig) -> dict[str, Any]:
    """The environment settings a model trained with cfg runs in (no scenario/split)."""
    env = dict(cfg.env)
    env.pop("scenario", None)
    env.pop("split", None)
    return env


def save_model_with_config(model: Any, path: str | Path, cfg: TrainConfig) -> Path:
    """Save model to <path>.zip and its environment/training configuration to <path>.json."""
    p = Path(path)
    if p.suffix == ".zip":
        p = p.with_suffix("")
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp.zip")
    model.save(str(tmp))
    os.replace(tmp, p.with_name(p.name + ".zip"))
    write_model_config(p, cfg, extra={"num_timesteps": int(model.num_timesteps)})
    return p.with_name(p.name + ".zip")


def write_model_config(path: str | Path, cfg: TrainConfig, extra: Mapping[str, Any] | None = None
                       ) -> Path:  # fmt: skip
    data = {"algo": cfg.algo, "env": env_config_for(cfg), "residual": residual_spec(cfg),
            "supervisor": supervisor_spec(cfg), "stability_monitor": monitor_spec(cfg),
            "training": cfg.to_dict(), **(extra or {})}  # fmt: skip
    return write_json_atomic(model_config_path(path), data)


def residual_spec(cfg: TrainConfig) -> dict[str, Any] | None:
    """The residual configuration with the base policy's parameters written out."""
    if not cfg.residual:
        return None
    spec = dict(cfg.residual)
    if spec.get("base", "heuristic") == "heuristic" and not spec.get("params"):
        spec["params"] = HeuristicParams().to_dict()
    return spec


def monitor_spec(cfg: TrainConfig) -> dict[str, Any] | None:
    """The stability monitor's settings with every default written out (None: off)."""
    mon = monitor_for(cfg.stability_monitor, env_config_for(cfg))
    return None if mon is None else mon.settings()


def supervisor_spec(cfg: TrainConfig) -> dict[str, Any] | None:
    """The stability supervisor's settings with every default written out (None: off)."""
    sup = supervisor_for(cfg.stability_supervisor, env_config_for(cfg))
    return None if sup is None else sup.settings()


# ---------------------------------------------------------------------------------------------
# Environments
# ---------------------------------------------------------------------------------------------
def monitor_wrapper(venv: Any, cfg: TrainConfig) -> Any:
    """``VecStabilityMonitor`` of cfg.stability_monitor, one monitor per sub-env."""
    from agents.sb3_wrappers import VecStabilityMonitor

    mon = monitor_for(cfg.stability_monitor, env_config_for(cfg), venv.num_envs)
    assert mon is not None
    return VecStabilityMonitor(venv, mon)


def supervisor_wrapper(venv: Any, cfg: TrainConfig) -> Any:
    """``VecStabilitySupervisor`` of cfg.stability_supervisor, one monitor per sub-env."""
    from agents.sb3_wrappers import VecStabilitySupervisor

    sup = supervisor_for(cfg.stability_supervisor, env_config_for(cfg), venv.num_envs)
    assert sup is not None
    return VecStabilitySupervisor(venv, sup)


def residual_wrapper(venv: Any, cfg: TrainConfig) -> Any:
    """``VecResidualAction`` applying clip(base(obs) + scale * action): the agent learns a
    correction of the base policy (see TrainConfig.residual)."""
    from agents.sb3_wrappers import VecResidualAction

    base, scale = residual_base(residual_spec(cfg), env_config_for(cfg))
    assert base is not None
    return VecResidualAction(venv, base, scale)


def control_period_of(cfg: TrainConfig) -> float:
    """The control period [s] of cfg's environment."""
    return float(cfg.env.get("control_period", 0.01))


def motion_filter(cfg: TrainConfig, num_envs: int) -> Any:
    """The :class:`agents.wrappers.LateralMotionFilter` of cfg.motion_penalty (errors name
    the key and the value)."""
    from agents.wrappers import (
        MOTION_BAND_HZ,
        MOTION_LIMIT_M,
        MOTION_WINDOW_S,
        LateralMotionFilter,
    )

    spec = cfg.motion_penalty
    if not isinstance(spec, Mapping):
        raise ValueError(f"motion_penalty = {spec!r} must be a table (weight, ...) or None")
    allowed = {"weight", "band_hz", "limit_m", "window_s"}
    bad = sorted(set(spec) - allowed)
    if bad or "weight" not in spec:
        raise ValueError(
            f"motion_penalty = {dict(spec)!r}: needs 'weight'; allowed keys {sorted(allowed)}"
        )
    return LateralMotionFilter(
        num_envs, control_period_of(cfg), spec["weight"], spec.get("band_hz", MOTION_BAND_HZ),
        spec.get("limit_m", MOTION_LIMIT_M), spec.get("window_s", MOTION_WINDOW_S),
    )  # fmt: skip


def hunting_constraint(cfg: TrainConfig, num_envs: int) -> Any:
    """The :class:`agents.stability.HuntingConstraint` of cfg.hunting_constraint."""
    from agents.stability import constraint_from_spec

    return constraint_from_spec(cfg.hunting_constraint, num_envs, control_period_of(cfg))


def hunting_constraint_wrapper(venv: Any, cfg: TrainConfig, price: bool = True) -> Any:
    """``VecHuntingConstraint`` of cfg.hunting_constraint (price False: count only)."""
    from agents.sb3_wrappers import VecHuntingConstraint

    return VecHuntingConstraint(venv, hunting_constraint(cfg, venv.num_envs), price=price)


def motion_penalty_wrapper(venv: Any, cfg: TrainConfig) -> Any:
    """``VecLateralMotionPenalty`` of cfg.motion_penalty (see TrainConfig.motion_penalty)."""
    from agents.sb3_wrappers import VecLateralMotionPenalty

    return VecLateralMotionPenalty(venv, motion_filter(cfg, venv.num_envs))


class ScenarioListEnv:
    """A gymnasium Env cycling through a fixed list of scenarios, one per reset (evaluation)."""

    def __init__(self, scenarios: Sequence[Any], env_config: Mapping[str, Any]) -> None:
        import gymnasium as gym

        self._envs = [make_env(env_config, sc) for sc in scenarios]
        self._k = -1
        self._gym = gym
        self.observation_space = self._envs[0].observation_space
        self.action_space = self._envs[0].action_space

    def make(self) -> Any:
        outer = self
        gym = self._gym

        class _Env(gym.Env):  # a real gym.Env subclass for SB3's checks
            metadata: dict[str, Any] = {"render_modes": []}

            def __init__(self) -> None:
                self.observation_space = outer.observation_space
                self.action_space = outer.action_space

            def reset(self, *, seed: int | None = None, options: Any = None) -> Any:
                outer._k = (outer._k + 1) % len(outer._envs)
                return outer._envs[outer._k].reset(seed=0)

            def step(self, action: Any) -> Any:
                return outer._envs[outer._k].step(action)

        return _Env()


def fair_termination_wrapper(venv: Any, max_steps: int) -> Any:
    """``VecFairTermination``: at a termination (not a truncation), add the remaining steps
    times the episode's mean step reward so far: a derailment-risk stop never shortens the
    bill."""
    from agents.sb3_wrappers import VecFairTermination

    return VecFairTermination(venv, max_steps)


def native_vec_available() -> bool:
    try:
        import fcirw_gym.env.sb3  # noqa: F401
    except ImportError:
        return False
    return True


def make_train_env(cfg: TrainConfig) -> Any:
    """The training VecEnv: random lines from the training split, seeded from cfg.seed."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor, VecNormalize

    env_kw = {**cfg.env, "scenario": cfg.env.get("scenario", "random"), "split": "train"}
    kind = cfg.vec_env
    if kind == "auto":
        kind = "native" if native_vec_available() else "dummy"
    if kind == "native":
        from fcirw_gym.env.sb3 import DEFAULT_INFO_KEYS, make_sb3_vec_env

        needs_y = cfg.motion_penalty or cfg.hunting_constraint is not None
        keys = DEFAULT_INFO_KEYS + (("y_rel",) if needs_y else ())
        venv = make_sb3_vec_env(cfg.n_envs, info_keys=keys, **env_kw)
    else:
        from fcirw_gym.env import FCIRWEnv

        venv = DummyVecEnv([lambda: FCIRWEnv(**env_kw) for _ in range(cfg.n_envs)])
    venv.seed(cfg.seed)
    venv = VecMonitor(venv)
    if cfg.stability_monitor is not None:
        venv = monitor_wrapper(venv, cfg)
    if cfg.stability_supervisor is not None:
        venv = supervisor_wrapper(venv, cfg)
    if cfg.residual:
        venv = residual_wrapper(venv, cfg)
    if cfg.motion_penalty:
        venv = motion_penalty_wrapper(venv, cfg)
    if cfg.hunting_constraint is not None:
        venv = hunting_constraint_wrapper(venv, cfg)
    if cfg.fair_termination:
        venv = fair_termination_wrapper(venv, max_steps_of(cfg))
    if cfg.normalize:
        venv = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=_gamma(cfg))
    return venv


def _gamma(cfg: TrainConfig) -> float:
    return float(cfg.hyperparams.get("gamma", 0.99))


def max_steps_of(cfg: TrainConfig) -> int:
    from fcirw_gym.env.scenarios import RANDOM_DURATION_S

    dur = cfg.env.get("duration_s") or RANDOM_DURATION_S
    return episode_steps(dur, control_period_of(cfg))


#: Most validation environments stepped side by side (one policy call for all of them).
EVAL_ENVS_MAX = 16


def spread_episodes(items: Sequence[Any], max_envs: int) -> list[list[Any]]:
    """items in order over min(len(items), max_envs) environments, env i getting the
    ``(len(items) + i) // n_envs`` episodes SB3's ``evaluate_policy`` runs on it."""
    n_envs = max(1, min(int(max_envs), len(items)))
    parts, start = [], 0
    for i in range(n_envs):
        count = (len(items) + i) // n_envs
        parts.append(list(items[start : start + count]))
        start += count
    return parts


def make_eval_env(cfg: TrainConfig, episodes: int) -> Any:
    """The validation VecEnv: the first ``episodes`` validation tracks, each run once.

    The tracks are spread over up to EVAL_ENVS_MAX environments stepped side by side, in the
    numbers SB3's ``evaluate_policy`` asks of each (``(episodes + i) // n_envs``), so one
    policy call serves all of them.
    """
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor, VecNormalize

    env = env_config_for(cfg)
    scen = [sc for sc, _ in scenario_set("validation", episodes, fleet_of(env))]
    lists = [ScenarioListEnv(part, env) for part in spread_episodes(scen, EVAL_ENVS_MAX)]
    # The same wrapper chain as the training env (SB3 syncs VecNormalize level by level); the
    # episode rewards evaluate_policy reads come from VecMonitor: the environment's own reward.
    venv = VecMonitor(DummyVecEnv([lst.make for lst in lists]))
    if cfg.stability_monitor is not None:
        venv = monitor_wrapper(venv, cfg)
    if cfg.stability_supervisor is not None:
        venv = supervisor_wrapper(venv, cfg)
    if cfg.residual:
        venv = residual_wrapper(venv, cfg)
    if cfg.motion_penalty:
        venv = motion_penalty_wrapper(venv, cfg)
    if cfg.hunting_constraint is not None:  # counts the unsafe steps for the model choice
        venv = hunting_constraint_wrapper(venv, cfg, price=False)
    if cfg.fair_termination:
        venv = fair_termination_wrapper(venv, max_steps_of(cfg))
    if cfg.normalize:
        venv = VecNormalize(venv, training=False, norm_obs=False, norm_reward=False)
    return venv


# ---------------------------------------------------------------------------------------------
# Training
# ---------------------------------------------------------------------------------------------
def _resolve_hyperparams(cfg: TrainConfig) -> dict[str, Any]:
    hp = copy.deepcopy(cfg.hyperparams)
    pk = dict(hp.get("policy_kwargs", {}) or {})
    act = pk.get("activation_fn")
    if isinstance(act, str):
        import torch.nn as nn

        acts = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU}
        if act.lower() not in acts:
            raise ValueError(f"activation_fn = {act!r}; valid: {sorted(acts)}")
        pk["activation_fn"] = acts[act.lower()]
    if pk:
        hp["policy_kwargs"] = pk
    if cfg.algo in ("sac", "td3"):
        for key in ("train_freq",):
            if isinstance(hp.get(key), list):
                hp[key] = tuple(hp[key])
        noise = hp.pop("action_noise_std", None)
        if noise:
            from stable_baselines3.common.noise import NormalActionNoise

            n = (
                4
                if cfg.env.get("action_mode", "per_wheelset") == "per_wheelset"
                else (2 if cfg.env.get("action_mode") == "per_bogie" else 1)
            )
            hp["action_noise"] = NormalActionNoise(np.zeros(n), float(noise) * np.ones(n))
    return hp


def _read_constraint_log(path: Path) -> dict[str, Any]:
    try:
        d = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return d if isinstance(d, dict) else {}


def _last_multiplier(log: Mapping[str, Any]) -> float | None:
    """The multiplier after the last rollout of a run's constraint log (None: none)."""
    rows = log.get("rollouts") or []
    try:
        lam = float(rows[-1]["multiplier"])
    except (IndexError, KeyError, TypeError, ValueError):
        return None
    return lam if math.isfinite(lam) and lam >= 0.0 else None


def tensorboard_available() -> bool:
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        return False
    return True


@dataclass
class TrainResult:
    model_path: Path
    best_model_path: Path | None
    timesteps: int
    wall_time_s: float
    steps_per_s: float
    validation: list[dict[str, float]]
    #: the hunting constraint's log (settings, rollouts, validations; out/constraint.json)
    constraint: dict[str, Any] | None = None


def train(
    cfg: TrainConfig,
    out: str | Path,
    resume: str | Path | None = None,
    progress_bar: bool = True,
    verbose: int = 0,
    lock: bool = True,
) -> TrainResult:
    """Train cfg into folder out (which must not be locked by another training).

    Writes out/model.zip + model.json (final), out/best/best_model.zip + .json (best on the
    validation tracks), out/checkpoints/, out/env.json, out/train_config.json, out/tb/ (when
    tensorboard is importable). resume: a checkpoint .zip to continue from (its timesteps count
    towards cfg.timesteps). lock: take the folder's RunLock (False when the caller holds it).
    """
    import torch
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, EvalCallback
    from stable_baselines3.common.utils import set_random_seed

    from agents.sb3_wrappers import AtomicCheckpointCallback, parse_checkpoint

    out = Path(out)
    with RunLock(out) if lock else contextlib.nullcontext():
        torch.set_num_threads(1)  # the environment uses the other core(s)
        set_random_seed(cfg.seed)
        write_json_atomic(out / "train_config.json", cfg.to_dict())
        write_model_config(out / "env", cfg)  # out/env.json: for checkpoints/ and best/
        venv = make_train_env(cfg)
        eval_env = make_eval_env(cfg, cfg.eval_episodes) if cfg.eval_freq > 0 else None
        cls = algorithm_class(cfg.algo)
        tb = str(out / "tb") if tensorboard_available() else None
        if resume is not None:
            rp = Path(resume)
            if not rp.is_file():
                raise ValueError(f"--resume {str(rp)!r}: no such checkpoint file")
            model = cls.load(str(rp), env=venv, device=cfg.device, tensorboard_log=tb)
            # The replay buffer and VecNormalize files beside a checkpoint, by SB3's names.
            ck = parse_checkpoint(rp)
            if ck is not None and hasattr(model, "load_replay_buffer") and \
                    ck.replay_buffer.is_file():  # fmt: skip
                model.load_replay_buffer(str(ck.replay_buffer))
            if ck is not None and cfg.normalize and ck.vecnormalize.is_file():
                from stable_baselines3.common.vec_env import VecNormalize

                stats = VecNormalize.load(str(ck.vecnormalize), venv.venv)
                venv.ret_rms = stats.ret_rms
            reset = False
        else:
            model = cls(
                cfg.policy, venv, seed=cfg.seed, device=cfg.device, verbose=verbose,
                tensorboard_log=tb, **_resolve_hyperparams(cfg),
            )  # fmt: skip
            reset = True
        remaining = max(cfg.timesteps - (0 if reset else int(model.num_timesteps)), 0)
        n = cfg.n_envs
        callbacks: list[BaseCallback] = [
            AtomicCheckpointCallback(
                save_freq=max(cfg.checkpoint_freq // n, 1),
                save_path=str(out / "checkpoints"),
                name_prefix="rl_model",
                save_vecnormalize=cfg.normalize,
                save_replay_buffer=cfg.algo in ("sac", "td3"),
            )  # fmt: skip
        ]
        constrained = cfg.hunting_constraint is not None
        lagrange = feasible = None
        # a resumed run continues the log and the multiplier where it left them
        prev = _read_constraint_log(out / "constraint.json") if resume is not None else {}
        if constrained:
            from agents.sb3_wrappers import (
                FeasibleBestCallback,
                LagrangeMultiplierCallback,
                hunting_constraint_of,
            )

            lagrange = LagrangeMultiplierCallback()
            callbacks.append(lagrange)
            con = hunting_constraint_of(venv)
            last = _last_multiplier(prev)
            if last is not None:
                con.multiplier = min(last, con.max_multiplier)
            feasible = FeasibleBestCallback(out / "best", con.budget)
        if eval_env is not None:
            callbacks.append(
                EvalCallback(
                    eval_env,
                    n_eval_episodes=cfg.eval_episodes,
                    eval_freq=max(cfg.eval_freq // n, 1),
                    # constrained: the best model is the best validation within the budget
                    best_model_save_path=None if constrained else str(out / "best"),
                    log_path=str(out / "best"),
                    deterministic=True,
                    verbose=0,
                    callback_after_eval=feasible,
                )  # fmt: skip
            )
        t0 = time.time()
        steps0 = int(model.num_timesteps)
        if remaining > 0:
            model.learn(
                total_timesteps=remaining, callback=CallbackList(callbacks),
                progress_bar=progress_bar,
                reset_num_timesteps=reset, tb_log_name=cfg.algo,
            )  # fmt: skip
        wall = time.time() - t0
        done = int(model.num_timesteps) - steps0
        constraint_log = None
        if lagrange is not None:
            constraint_log = {
                "settings": hunting_constraint_of(venv).settings(),
                "rollouts": prev.get("rollouts", []) + lagrange.history,
                "validations": prev.get("validations", [])
                + (feasible.history if feasible is not None else []),
            }  # fmt: skip
            write_json_atomic(out / "constraint.json", constraint_log)
        model_path = save_model_with_config(model, out / "model", cfg)
        best = out / "best" / "best_model.zip"
        best_path = None
        if best.is_file():
            write_model_config(best, cfg)
            best_path = best
        validation = []
        ev = out / "best" / "evaluations.npz"
        if ev.is_file():
            d = np.load(ev)
            for ts, res in zip(d["timesteps"], d["results"], strict=True):
                validation.append({"timesteps": int(ts), "mean_reward": float(np.mean(res))})
        venv.close()
        if eval_env is not None:
            eval_env.close()
        return TrainResult(
            model_path,
            best_path,
            int(model.num_timesteps),
            wall,
            done / max(wall, 1e-9),
            validation,
            constraint_log,
        )
