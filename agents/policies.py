"""Policies that drive the friction-pair normal forces of ``FCIRWEnv``.

Every controller here serves one protocol, :class:`Policy`: ``predict(observation) -> action``
(the environment's action, Box [-1, 1] mapped linearly to [0, N_max] N per action element) and
``reset()`` at the start of every episode. ``predict`` accepts one observation ``(n_obs,)`` or a
batch ``(B, n_obs)`` and answers with ``(n_actions,)`` or ``(B, n_actions)`` (float32; float64
for the constant policies, so that N0 is commanded exactly).

- :class:`PassivePolicy`: the paper's passive FCIRW, a constant N0
  (``ActuatorParams.passive_normal_force``).
- :class:`ConstantPolicy`: any constant normal force; :func:`agents.evaluate.best_constant` finds
  the best one by a sweep on the training split.
- :class:`HeuristicPolicy`: an engineer's gain-scheduled controller on speed and curvature with
  feedback from wheelset lateral displacement and yaw (observation indices looked up by name).
- :class:`SB3Policy`: a trained Stable-Baselines3 model (PPO, SAC, TD3), deterministic.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from agents.envs import env_action_info, force_to_action
from agents.stability import (
    StabilityMonitor,
    StabilitySupervisor,
    monitor_from_spec,
    supervisor_from_spec,
)
from fcirw_gym.params import ActuatorParams

#: SB3 algorithms a saved model may come from.
ALGOS = ("ppo", "sac", "td3")


@runtime_checkable
class Policy(Protocol):
    """A normal-force controller: observation(s) in, environment action(s) out."""

    name: str

    def predict(self, observation: np.ndarray) -> np.ndarray:
        """The action for one observation (n_obs,) or a batch (B, n_obs)."""
        ...

    def reset(self) -> None:
        """Forget any internal state (called at the start of every episode)."""
        ...


def _batched(observation: np.ndarray) -> tuple[np.ndarray, bool]:
    obs = np.asarray(observation, dtype=np.float64)
    if obs.ndim == 1:
        return obs[None], True
    if obs.ndim == 2:
        return obs, False
    raise ValueError(f"observation must be (n_obs,) or (B, n_obs), got shape {obs.shape}")


class ConstantPolicy:
    """A constant normal-force command on every actuator.

    normal_force: N, in [0, max_normal_force]. n_actions: the environment's action size (4, 2 or
    1 for action_mode per_wheelset, per_bogie, shared).
    """

    def __init__(
        self,
        normal_force: float,
        n_actions: int = 4,
        max_normal_force: float | None = None,
        name: str | None = None,
    ) -> None:
        nmax = ActuatorParams().max_normal_force if max_normal_force is None else max_normal_force
        nf = float(normal_force)
        if not (np.isfinite(nf) and 0.0 <= nf <= nmax):
            raise ValueError(f"normal_force = {normal_force!r} N must be in [0, {nmax}] N")
        if n_actions not in (1, 2, 4):
            raise ValueError(f"n_actions = {n_actions!r} must be 1, 2 or 4")
        self.normal_force = nf
        self.n_actions = int(n_actions)
        self.max_normal_force = float(nmax)
        self.name = name or f"constant {nf / 1e3:g} kN"
        # float64: a float32 action cannot express every force exactly (N0 = 1500 N of 20 kN
        # becomes 1499.99976 N); the environment maps float64 actions without rounding.
        self._action = np.full(self.n_actions, nf / (0.5 * nmax) - 1.0, dtype=np.float64)

    def predict(self, observation: np.ndarray) -> np.ndarray:
        obs, single = _batched(observation)
        out = np.broadcast_to(self._action, (obs.shape[0], self.n_actions)).copy()
        return out[0] if single else out

    def reset(self) -> None:
        return None


class PassivePolicy(ConstantPolicy):
    """The paper's passive FCIRW: the compressed spring's constant N0."""

    def __init__(
        self,
        n_actions: int = 4,
        actuator: ActuatorParams | None = None,
        max_normal_force: float | None = None,
    ) -> None:
        """max_normal_force: the environment's N_max [N], which scales the action (None: the
        actuator's); N0 is the actuator's passive force whatever the range."""
        a = actuator or ActuatorParams()
        nmax = a.max_normal_force if max_normal_force is None else max_normal_force
        super().__init__(a.passive_normal_force, n_actions, nmax, name="passive FCIRW")


# ---------------------------------------------------------------------------------------------
# Heuristic
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class HeuristicParams:
    """Gains and schedules of :class:`HeuristicPolicy` (forces in N, speeds in km/h).

    The schedules were read off sweeps of constant normal forces per line on the training split
    (docs/agents.md): a stiff coupling (a near-rigid wheelset centres itself and steers through
    curves by conicity) costs least at low speed and on curves; on straight track towards the
    rigid wheelset's critical speed the best force falls (to 5-10 kN at 300 km/h), as a
    stiffer coupling there hunts and wears.
    """

    speed_kmh: tuple[float, ...] = (80.0, 160.0, 220.0, 260.0, 300.0, 350.0)
    straight_force: tuple[float, ...] = (15000.0, 14000.0, 12000.0, 11000.0, 9000.0, 8000.0)
    curve_force: tuple[float, ...] = (20000.0, 20000.0, 20000.0, 17000.0, 15000.0, 13000.0)
    #: curvature [1/m] at and above which the curve schedule applies fully (R 5000 m)
    curve_full_curvature: float = 2.0e-4
    #: feedback: extra force per mm of |lateral displacement| beyond the dead band [N/mm]
    gain_y: float = 0.0
    dead_band_y_mm: float = 3.0
    #: feedback: extra force per mrad of |angle of attack| beyond the dead band [N/mrad]
    gain_yaw: float = 0.0
    dead_band_yaw_mrad: float = 1.0
    #: above this speed the feedback acts the other way (releases the coupling), since stiffening
    #: a hunting wheelset near the rigid critical speed feeds the oscillation
    feedback_reverse_kmh: float = 270.0
    min_force: float = 0.0
    max_force: float = 20000.0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> HeuristicParams:
        kw = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        return cls(**kw)


def _element_index(elements: Sequence[Any], name: str) -> int:
    names = [getattr(e, "name", e) for e in elements]
    if name not in names:
        raise ValueError(f"observation element {name!r} not found; elements: {names}")
    return names.index(name)


@dataclass
class _ObsMap:
    y: np.ndarray  # indices of ws1..4 y_rel
    yaw: np.ndarray
    speed: int
    curvature: int
    curvature_preview: int
    y_scale: float
    yaw_scale: float
    speed_scale: float
    curvature_scale: float

    @classmethod
    def from_elements(cls, elements: Sequence[Any]) -> _ObsMap:
        def idx(n: str) -> int:
            return _element_index(elements, n)

        def scale(n: str) -> float:
            return float(elements[idx(n)].scale)

        return cls(
            y=np.array([idx(f"ws{i}_y_rel") for i in range(1, 5)]),
            yaw=np.array([idx(f"ws{i}_yaw") for i in range(1, 5)]),
            speed=idx("speed"),
            curvature=idx("curvature"),
            curvature_preview=idx("curvature_preview"),
            y_scale=scale("ws1_y_rel"),
            yaw_scale=scale("ws1_yaw"),
            speed_scale=scale("speed"),
            curvature_scale=scale("curvature"),
        )


def default_observation_elements() -> tuple[Any, ...]:
    """The default environment's observation elements (name, unit, scale), in order."""
    return env_action_info({})[2]


class HeuristicPolicy:
    """Gain-scheduled normal force with lateral-displacement and yaw feedback, per wheelset.

    N_i = schedule(V, |kappa|)
          + s(V) * (g_y * max(|y_i| - d_y, 0) + g_psi * max(|psi_i| - d_psi, 0))

    where schedule interpolates ``straight_force`` and ``curve_force`` over ``speed_kmh`` and
    blends them by |kappa| / ``curve_full_curvature`` (kappa: the larger of the curvature at the
    car and ``preview_distance`` ahead, so the coupling changes before the transition), and
    s(V) = +1 below ``feedback_reverse_kmh`` and -1 above it. Observation indices are looked up
    by name in ``elements`` (the environment's ``observation_elements``).
    """

    def __init__(
        self,
        params: HeuristicParams | None = None,
        elements: Sequence[Any] | None = None,
        n_actions: int = 4,
        max_normal_force: float | None = None,
    ) -> None:
        self.params = params or HeuristicParams()
        self.name = "heuristic"
        self.n_actions = int(n_actions)
        if self.n_actions not in (1, 2, 4):
            raise ValueError(f"n_actions = {n_actions!r} must be 1, 2 or 4")
        self.max_normal_force = float(
            ActuatorParams().max_normal_force if max_normal_force is None else max_normal_force
        )
        self._m = _ObsMap.from_elements(elements or default_observation_elements())

    def normal_force(self, observation: np.ndarray) -> np.ndarray:
        """Commanded normal force per wheelset [N], shape (B, 4) (or (4,) for one observation)."""
        obs, single = _batched(observation)
        p, m = self.params, self._m
        v_kmh = obs[:, m.speed] * m.speed_scale * 3.6
        kappa = (
            np.maximum(np.abs(obs[:, m.curvature]), np.abs(obs[:, m.curvature_preview]))
            * m.curvature_scale
        )
        blend = np.clip(kappa / p.curve_full_curvature, 0.0, 1.0)
        straight = np.interp(v_kmh, p.speed_kmh, p.straight_force)
        curve = np.interp(v_kmh, p.speed_kmh, p.curve_force)
        base = (1.0 - blend) * straight + blend * curve
        y_mm = np.abs(obs[:, m.y]) * m.y_scale * 1e3
        yaw_mrad = np.abs(obs[:, m.yaw]) * m.yaw_scale * 1e3
        fb = p.gain_y * np.maximum(y_mm - p.dead_band_y_mm, 0.0) + p.gain_yaw * np.maximum(
            yaw_mrad - p.dead_band_yaw_mrad, 0.0
        )
        sign = np.where(v_kmh < p.feedback_reverse_kmh, 1.0, -1.0)
        n = base[:, None] + sign[:, None] * fb
        n = np.clip(n, max(p.min_force, 0.0), min(p.max_force, self.max_normal_force))
        return n[0] if single else n

    def predict(self, observation: np.ndarray) -> np.ndarray:
        obs, single = _batched(observation)
        n = self.normal_force(obs)
        if self.n_actions == 2:
            n = np.stack([n[:, 0:2].mean(axis=1), n[:, 2:4].mean(axis=1)], axis=1)
        elif self.n_actions == 1:
            n = n.mean(axis=1, keepdims=True)
        a = force_to_action(n, self.max_normal_force)
        return a[0] if single else a

    def reset(self) -> None:
        return None


# ---------------------------------------------------------------------------------------------
# Trained agents
# ---------------------------------------------------------------------------------------------
def model_config_path(model_path: str | Path) -> Path:
    """The JSON file saved beside a model zip: ``<stem>.json``."""
    p = Path(model_path)
    if p.suffix == ".zip":
        p = p.with_suffix("")
    return p.with_name(p.name + ".json")


def load_model_config(model_path: str | Path) -> dict[str, Any]:
    """The environment/algorithm configuration saved with a model.

    Looks for ``<stem>.json`` beside the zip, then ``env.json`` in the same folder and in its
    parent (checkpoints/ and best/ live inside a run folder).
    """
    p = Path(model_path)
    candidates = [model_config_path(p), p.parent / "env.json", p.parent.parent / "env.json"]
    for c in candidates:
        if c.is_file():
            data = json.loads(c.read_text())
            if not isinstance(data, dict) or "env" not in data:
                raise ValueError(f"{c}: not a model configuration (needs an 'env' key)")
            return data
    raise ValueError(
        f"no environment configuration found for model {str(p)!r}; looked for "
        f"{[str(c) for c in candidates]}"
    )


@dataclass
class SB3Policy:
    """A Stable-Baselines3 model acting deterministically.

    Build with :meth:`load` (reads the zip and the environment configuration saved beside it) or
    directly from a model object.
    """

    model: Any
    algo: str = "ppo"
    env_config: dict[str, Any] = field(default_factory=dict)
    name: str = "agent"
    path: str | None = None
    #: residual agents: the base policy the model's action is added to, and the scale of it
    base: Policy | None = None
    residual_scale: float = 1.0
    #: the stability supervisor acting on the final command (one car; None: none)
    supervisor: StabilitySupervisor | None = None
    #: the stability monitor whose envelopes the model's observation carries (one car; None:
    #: the model sees the environment's observation as it is)
    monitor: StabilityMonitor | None = None

    def predict(self, observation: np.ndarray) -> np.ndarray:
        obs = np.asarray(observation, dtype=np.float32)
        if self.monitor is None:
            seen = obs
        elif obs.ndim == 1:
            seen = self.monitor.augment(obs[None])[0]
        else:
            raise ValueError(
                f"observation shape {obs.shape}: a model with the stability monitor acts on one "
                "car at a time (the monitor keeps each car's motion history)"
            )
        action, _ = self.model.predict(seen, deterministic=True)
        action = np.asarray(action, dtype=np.float32)
        if self.base is not None:
            action = residual_action(self.base, obs, action, self.residual_scale)
        if self.supervisor is not None:
            action = self.supervisor.supervise(obs, action)
        return action

    def reset(self) -> None:
        if self.supervisor is not None:
            self.supervisor.clear()
        if self.monitor is not None:
            self.monitor.clear()

    @classmethod
    def load(cls, path: str | Path, device: str = "cpu", name: str | None = None) -> SB3Policy:
        """Load ``path`` (.zip; the suffix may be left out) with its saved configuration."""
        p = Path(path)
        if p.suffix != ".zip":
            p = p.with_name(p.name + ".zip")
        if not p.is_file():
            raise ValueError(f"model file {str(p)!r} does not exist")
        cfg = load_model_config(p)
        algo = str(cfg.get("algo", "ppo")).lower()
        if algo not in ALGOS:
            raise ValueError(f"{p}: algo {algo!r} in its configuration is not one of {ALGOS}")
        model_cls = algorithm_class(algo)
        model = model_cls.load(str(p), device=device)
        base, scale = residual_base(cfg.get("residual"), cfg["env"])
        return cls(
            model=model,
            algo=algo,
            env_config=dict(cfg["env"]),
            name=name or algo,
            path=str(p),
            base=base,
            residual_scale=scale,
            supervisor=supervisor_for(cfg.get("supervisor"), cfg["env"]),
            monitor=monitor_for(cfg.get("stability_monitor"), cfg["env"]),
        )


def residual_action(
    base: Policy, observation: np.ndarray, action: np.ndarray, scale: float
) -> np.ndarray:
    """base(observation) + scale * action, clipped to the action box [-1, 1]."""
    a = base.predict(observation) + scale * np.asarray(action, dtype=np.float32)
    return np.clip(a, -1.0, 1.0).astype(np.float32)


def make_base_policy(
    kind: str,
    n_actions: int,
    max_normal_force: float,
    elements: Sequence[Any],
    params: Mapping[str, Any] | None = None,
) -> Policy:
    """The base policy of a residual agent: "heuristic" (with ``params``, a
    :class:`HeuristicParams` dict; None: the defaults) or "passive"."""
    if kind == "heuristic":
        hp = HeuristicParams.from_dict(params) if params else None
        return HeuristicPolicy(hp, elements, n_actions, max_normal_force)
    if kind == "passive":
        return PassivePolicy(n_actions, max_normal_force=max_normal_force)
    raise ValueError(f"residual base {kind!r} is not allowed; valid: heuristic, passive")


def residual_base(
    spec: Mapping[str, Any] | None, env_config: Mapping[str, Any]
) -> tuple[Policy | None, float]:
    """The base policy and scale of a residual configuration
    ``{"base": "heuristic", "scale": 0.5, "params": {...}}`` (None: not residual)."""
    if not spec:
        return None, 1.0
    n_actions, nmax, elements = env_action_info(env_config)
    base = make_base_policy(
        spec.get("base", "heuristic"), n_actions, nmax, elements, spec.get("params")
    )
    return base, float(spec.get("scale", 1.0))


def supervisor_for(
    spec: Mapping[str, Any] | None, env_config: Mapping[str, Any], num_envs: int = 1
) -> StabilitySupervisor | None:
    """The :class:`agents.stability.StabilitySupervisor` of a configuration table for cars
    of ``env_config`` (None: no supervisor); it reads the displacements from observations."""
    if spec is None:
        return None
    n_actions, nmax, elements = env_action_info(env_config)
    period = float(env_config.get("control_period", 0.01))
    return supervisor_for_layout(spec, num_envs, period, nmax, n_actions, elements)


def monitor_for(
    spec: Mapping[str, Any] | None, env_config: Mapping[str, Any], num_envs: int = 1
) -> StabilityMonitor | None:
    """The :class:`agents.stability.StabilityMonitor` of a configuration table for cars of
    ``env_config`` (None: no monitor); it reads the displacements from observations."""
    if spec is None:
        return None
    _, _, elements = env_action_info(env_config)
    period = float(env_config.get("control_period", 0.01))
    return monitor_for_layout(spec, num_envs, period, elements)


def monitor_for_layout(
    spec: Mapping[str, Any] | None, num_envs: int, control_period: float, elements: Sequence[Any]
) -> StabilityMonitor | None:
    """:func:`monitor_for` for an environment already built: its control period [s] and
    observation elements (where the displacements are read)."""
    if spec is None:
        return None
    m = _ObsMap.from_elements(elements)
    return monitor_from_spec(spec, num_envs, control_period, m.y, m.y_scale)


def supervisor_for_layout(
    spec: Mapping[str, Any] | None,
    num_envs: int,
    control_period: float,
    max_normal_force: float,
    n_actions: int,
    elements: Sequence[Any],
) -> StabilitySupervisor | None:
    """:func:`supervisor_for` for an environment already built: its control period [s], N_max
    [N], action size and observation elements (where the displacements are read)."""
    m = _ObsMap.from_elements(elements)
    return supervisor_from_spec(
        spec, num_envs, control_period, max_normal_force, n_actions, m.y, m.y_scale
    )


class SupervisedPolicy:
    """Any policy with the stability supervisor on its command (one car at a time): e.g. the
    heuristic with the supervisor a trained agent carries, for a like-for-like comparison.

    Args:
        inner: the supervised policy.
        supervisor: a one-car :class:`agents.stability.StabilitySupervisor`
            (:func:`supervisor_for`).
        name: the label (default ``"<inner> + supervisor"``).
    """

    def __init__(self, inner: Policy, supervisor: StabilitySupervisor, name: str | None = None
                 ) -> None:  # fmt: skip
        if supervisor.num_envs != 1:
            raise ValueError(f"supervisor.num_envs = {supervisor.num_envs} must be 1 (one car)")
        self.inner, self.supervisor = inner, supervisor
        self.name = name or f"{getattr(inner, 'name', 'policy')} + supervisor"

    def predict(self, observation: np.ndarray) -> np.ndarray:
        obs = np.asarray(observation, dtype=np.float32)
        return self.supervisor.supervise(obs, self.inner.predict(obs))

    def reset(self) -> None:
        self.inner.reset()
        self.supervisor.clear()


def algorithm_class(algo: str) -> Any:
    """The SB3 class of "ppo", "sac" or "td3"."""
    import stable_baselines3 as sb3

    classes = {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3}
    if algo not in classes:
        raise ValueError(f"algo = {algo!r} is not allowed; valid: {list(classes)}")
    return classes[algo]
