"""Evaluate normal-force policies on scenario sets, with 95 % confidence intervals.

CLI (``fcirw-evaluate`` is the same command)::

    python -m agents.evaluate --policy runs/default/model.zip --policy passive \
        --policy best-constant --policy heuristic --scenarios heldout --episodes 10 \
        --json out/eval.json [--markdown out/eval.md] [--plots out/]

Policy specs: a model path (``.zip``; its environment configuration is read from the JSON saved
beside it), ``passive``, ``best-constant`` (runs the constant-force sweep on the training split
first), ``constant:<newtons>``, ``heuristic``, or ``supervised:<any of these>`` (that policy
with the stability supervisor, settings from ``--supervisor '{...}'``). Scenario sets:
``heldout`` (scenario seeds of the held-out split, the first ``--episodes`` of them), ``train``
(training-split seeds, as the sweep uses), ``validation`` (held-out seeds disjoint from
``heldout``, used while training), a named scenario or a ``.json``/``.toml`` scenario file (then
``--episodes`` repeats it with reset seeds 0, 1, ...).

Metrics per episode (definitions in docs/agents.md): combined cost (= minus the episode reward),
wear energy per km [kJ/km], RMS and peak wheelset lateral displacement [mm], peak Y/Q, share of
time in flange contact, friction-pair energy [kJ], lateral motion (the displacement band-passed
1-10 Hz, RMS) [mm], hunting (0/1), terminated (0/1). Each is summarised over episodes by its
mean and a 95 % t-interval.

``--per-line`` also sweeps the constant forces (``SWEEP_FORCES`` and N0) on the evaluation lines
themselves and reports each policy's per-line relative cost: the mean over lines of its episode
cost over that line's best constant's (1.0 = as good as the line's best constant; lower is
better; every line weighs the same). That reference is non-causal: it picks the force knowing
the line (:func:`per_line_relative`).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.envs import env_action_info, make_env
from agents.policies import (
    ConstantPolicy,
    HeuristicPolicy,
    PassivePolicy,
    Policy,
    SB3Policy,
    SupervisedPolicy,
    load_model_config,
    supervisor_for,
)
from agents.rllib_policy import is_rllib_checkpoint, read_policy_marker
from fcirw_gym.env.scenarios import SPLITS, Scenario, get_scenario, load_scenario
from fcirw_gym.env.scenarios import scenario_from_seed as _scenario_from_seed

#: Offset of the validation seeds inside the held-out split (disjoint from the heldout set).
VALIDATION_OFFSET = 500_000
#: Hunting: band-passed lateral displacement amplitude above this [m] ...
HUNTING_AMPLITUDE_M = 0.003
#: ... in this frequency band [Hz] ...
HUNTING_BAND_HZ = (1.0, 10.0)
#: ... for at least this long without a break [s].
HUNTING_MIN_DURATION_S = 1.0
#: Forces of the constant-force sweep [N].
SWEEP_FORCES = (0.0, 1000.0, 2500.0, 5000.0, 7500.0, 10000.0, 15000.0, 20000.0)
#: ... and beyond 20 kN, for an actuator whose N_max allows them (the benchmark's 80 kN).
SWEEP_FORCES_WIDE = (30000.0, 40000.0, 50000.0, 65000.0, 80000.0)

#: Metric name -> (label, unit, lower is better)
METRICS: dict[str, tuple[str, str, bool]] = {
    "cost": ("combined cost", "-", True),
    "reward": ("episode reward", "-", False),
    "wear_kj_per_km": ("wear energy", "kJ/km", True),
    "y_rms_mm": ("RMS lateral displacement", "mm", True),
    "y_peak_mm": ("peak lateral displacement", "mm", True),
    "yq_peak": ("peak Y/Q", "-", True),
    "flange_share": ("time in flange contact", "-", True),
    "friction_kj": ("friction-pair energy", "kJ", True),
    "y_band_rms_mm": ("lateral motion, 1-10 Hz RMS", "mm", True),
    "hunting": ("hunting", "share", True),
    "terminated": ("terminated", "share", True),
    "cost_wear": ("wear cost", "-", True),
    "cost_lateral": ("lateral cost", "-", True),
    "cost_action_rate": ("command-change cost", "-", True),
}
TABLE_METRICS = (
    "cost", "wear_kj_per_km", "y_rms_mm", "y_peak_mm", "yq_peak", "flange_share",
    "friction_kj", "y_band_rms_mm", "hunting", "terminated",
)  # fmt: skip


# ---------------------------------------------------------------------------------------------
# Scenario sets
# ---------------------------------------------------------------------------------------------
def scenario_from_seed(seed: int, fleet: str = "nominal") -> Scenario:
    """The random line of a scenario seed; fleet "service" with the seed's service condition
    (the condition random training draws for that line; an env with fleet="service" keeps it)."""
    return _scenario_from_seed(int(seed), fleet=fleet)


def fleet_of(env_config: Mapping[str, Any] | None) -> str:
    """The fleet an environment configuration runs ("nominal" when it names none)."""
    return str((env_config or {}).get("fleet", "nominal"))


def split_seeds(split: str, n: int) -> list[int]:
    """The first n scenario seeds of a set: "train", "heldout" or "validation"."""
    if split == "train":
        lo = SPLITS["train"][0]
    elif split == "heldout":
        lo = SPLITS["test"][0]
    elif split == "validation":
        lo = SPLITS["test"][0] + VALIDATION_OFFSET
    else:
        raise ValueError(f"split = {split!r}; valid: train, heldout, validation")
    return [lo + k for k in range(n)]


def scenario_set(spec: str, episodes: int, fleet: str = "nominal") -> list[tuple[Scenario, int]]:
    """(scenario, reset seed) pairs of a scenario-set spec (see the module docstring). fleet:
    the environment's (``env_config.get("fleet")``): the random lines of "heldout", "train"
    and "validation" then carry their seed's service condition, the same for every policy."""
    if episodes < 1:
        raise ValueError(f"episodes = {episodes} must be >= 1")
    if spec in ("heldout", "train", "validation"):
        return [(scenario_from_seed(s, fleet), 0) for s in split_seeds(spec, episodes)]
    if spec.endswith((".json", ".toml")) or Path(spec).is_file():
        sc = load_scenario(spec)
    else:
        sc = get_scenario(spec)
    return [(sc, k) for k in range(episodes)]


# ---------------------------------------------------------------------------------------------
# Policies from specs
# ---------------------------------------------------------------------------------------------
PolicySpec = str | Policy
#: Prefix of a policy spec that puts the stability supervisor on the policy after it.
SUPERVISED = "supervised:"


def inner_spec(spec: str) -> str:
    """The spec without its ``supervised:`` prefix (unchanged if it has none)."""
    return spec[len(SUPERVISED) :] if spec.startswith(SUPERVISED) else spec


def make_policy(
    spec: PolicySpec,
    env_config: Mapping[str, Any] | None = None,
    best_force: float | None = None,
    supervisor: Mapping[str, Any] | None = None,
) -> Policy:
    """A policy from a spec string (or a policy, returned as is). ``supervised:<spec>``: the
    policy of <spec> with the stability supervisor of the settings ``supervisor`` (None or {}:
    its defaults; :class:`agents.policies.SupervisedPolicy`)."""
    if not isinstance(spec, str):
        return spec
    if spec.startswith(SUPERVISED):
        inner = make_policy(inner_spec(spec), env_config, best_force)
        sup = supervisor_for(dict(supervisor or {}), dict(env_config or {}))
        assert sup is not None
        return SupervisedPolicy(inner, sup)
    n_actions, nmax, elements = env_action_info(env_config)
    if spec == "passive":
        return PassivePolicy(n_actions, max_normal_force=nmax)
    if spec == "heuristic":
        return HeuristicPolicy(elements=elements, n_actions=n_actions, max_normal_force=nmax)
    if spec.startswith("constant:"):
        return ConstantPolicy(float(spec.split(":", 1)[1]), n_actions, nmax)
    if spec == "best-constant":
        if best_force is None:
            raise ValueError("best-constant needs the sweep's force (best_force)")
        pol = ConstantPolicy(best_force, n_actions, nmax)
        pol.name = f"best constant ({best_force / 1e3:g} kN)"
        return pol
    p = Path(spec)
    if p.suffix == ".zip" or p.with_name(p.name + ".zip").is_file():
        return SB3Policy.load(p, name=f"agent ({p.stem})")
    if is_rllib_checkpoint(p):
        from agents.rllib_policy import RLlibPolicy

        return RLlibPolicy.load(p)
    raise ValueError(
        f"policy spec {spec!r} is not allowed; valid: a model .zip path, an RLlib checkpoint "
        "folder of agents.rllib_train, passive, best-constant, constant:<N>, heuristic, and "
        "supervised:<any of these>"
    )


def policy_env_config(spec: PolicySpec, default: Mapping[str, Any] | None) -> dict[str, Any]:
    """The environment configuration a policy must run in (a model's own, else the default)."""
    if isinstance(spec, str):
        spec = inner_spec(spec)
    if isinstance(spec, SB3Policy) or type(spec).__name__ == "RLlibPolicy":
        return dict(spec.env_config)
    if isinstance(spec, str) and (spec.endswith(".zip") or Path(spec + ".zip").is_file()):
        return dict(load_model_config(spec)["env"])
    if isinstance(spec, str) and is_rllib_checkpoint(spec):
        return dict(read_policy_marker(spec)["env"])
    return dict(default or {})


def is_model_spec(spec: str) -> bool:
    """A saved agent: an SB3 model .zip or an RLlib checkpoint folder of agents.rllib_train."""
    if spec.startswith(SUPERVISED):
        return False
    return spec.endswith(".zip") or Path(spec + ".zip").is_file() or is_rllib_checkpoint(spec)


# ---------------------------------------------------------------------------------------------
# Episodes
# ---------------------------------------------------------------------------------------------
@dataclass
class EpisodeResult:
    """Metrics of one episode (physical units) and, when recorded, its traces."""

    policy: str
    scenario: str
    metrics: dict[str, float]
    traces: dict[str, list[Any]] = field(default_factory=dict)


def unique_labels(named: Sequence[tuple[str, str]]) -> list[str] | None:
    """Table labels of (spec, policy name) pairs: the name, or, where several policies share a
    name (two models both called best_model, say), "name (spec)" for each of them; None when
    a spec is repeated."""
    specs = [spec for spec, _ in named]
    if len(set(specs)) != len(specs):
        return None
    names = [name for _, name in named]
    return [name if names.count(name) == 1 else f"{name} ({spec})" for spec, name in named]


def hunting_band_passed(
    y: np.ndarray, dt: float, band: tuple[float, float] = HUNTING_BAND_HZ
) -> np.ndarray | None:
    """y (n, n_wheelsets) [m] sampled every dt [s], band-passed to ``band`` (4th-order
    Butterworth, zero phase; the upper edge capped at 0.45 of the sampling rate); None when
    the record is shorter than three periods of the band's low edge (too short to tell)."""
    from scipy.signal import butter, sosfiltfilt

    y = np.asarray(y, dtype=float)
    if y.ndim == 1:
        y = y[:, None]
    fs = 1.0 / dt
    hi = min(band[1], 0.45 * fs)
    if y.shape[0] < int(3 * fs / band[0]):
        return None
    sos = butter(4, [band[0], hi], btype="bandpass", fs=fs, output="sos")
    return sosfiltfilt(sos, y, axis=0)


def hunting_detected(
    y: np.ndarray,
    dt: float,
    amplitude: float = HUNTING_AMPLITUDE_M,
    band: tuple[float, float] = HUNTING_BAND_HZ,
    min_duration: float = HUNTING_MIN_DURATION_S,
) -> bool:
    """Sustained oscillation of any wheelset's lateral displacement.

    y: (n, n_wheelsets) [m] sampled every dt [s]. The signal is band-passed
    (:func:`hunting_band_passed`) to ``band``; its amplitude envelope is sqrt(2) times the RMS
    over a moving window of one period of the band's low edge (1 s). Hunting: the envelope
    stays above ``amplitude`` for at least ``min_duration`` without a break.
    """
    yb = hunting_band_passed(y, dt, band)
    if yb is None:
        return False
    fs = 1.0 / dt
    win = max(1, int(round(fs / band[0])))
    kernel = np.ones(win) / win
    need = int(math.ceil(min_duration / dt))
    for j in range(yb.shape[1]):
        env = np.sqrt(2.0 * np.convolve(yb[:, j] ** 2, kernel, mode="same"))
        over = env > amplitude
        run = 0
        for o in over:
            run = run + 1 if o else 0
            if run >= need:
                return True
    return False


def _band_rms_mm(y: np.ndarray, dt: float) -> float:
    """RMS over time and wheelsets of the hunting-band lateral motion [mm] (0 if too short)."""
    yb = hunting_band_passed(y, dt)
    return 0.0 if yb is None else float(np.sqrt(np.mean(yb**2)) * 1e3)


def run_episode(
    policy: Policy,
    scenario: Scenario,
    env_config: Mapping[str, Any] | None = None,
    seed: int = 0,
    record: bool = False,
) -> EpisodeResult:
    """Run one episode of policy on scenario and measure it (traces kept when record)."""
    env = make_env(env_config, scenario)
    try:
        obs, info = env.reset(seed=seed)
        policy.reset()
        period = float(env.control_period)
        ys, yq, wear_p, fric_p, flange = [], [], [], [], []
        terms: dict[str, float] = {}
        reward = 0.0
        d0 = float(info["distance"])
        traces: dict[str, list[Any]] = {}
        if record:
            traces = {k: [] for k in ("t", "y_mm", "normal_kn", "wear_kw", "yq_max", "speed_kmh",
                                      "curvature")}  # fmt: skip
        terminated = truncated = False
        failure = ""
        while not (terminated or truncated):
            action = policy.predict(obs)
            obs, r, terminated, truncated, info = env.step(action)
            reward += float(r)
            y = np.asarray(info["y_rel"], dtype=float)
            ys.append(y)
            yq.append(float(info["yq_max"]))
            wear_p.append(float(info["wear_power"]))
            fric_p.append(float(info["friction_power"]))
            flange.append(bool(np.any(info["flange_contact"])))
            for k, v in info["reward_terms"].items():
                terms[k] = terms.get(k, 0.0) + float(v)
            if record:
                traces["t"].append(float(info["time"]))
                traces["y_mm"].append((y * 1e3).tolist())
                traces["normal_kn"].append((np.asarray(info["normal_force"]) / 1e3).tolist())
                traces["wear_kw"].append(float(info["wear_power"]) / 1e3)
                traces["yq_max"].append(float(info["yq_max"]))
                traces["speed_kmh"].append(float(info["speed"]) * 3.6)
                traces["curvature"].append(float(np.mean(info["curvature"])))
            if terminated:
                failure = str(info.get("failure", ""))
        y_arr = np.asarray(ys)
        dist_km = max(float(info["distance"]) - d0, 1e-9) / 1e3
        metrics = {
            "reward": reward,
            "cost": -reward,
            "wear_kj_per_km": float(np.sum(wear_p) * period / 1e3 / dist_km),
            "y_rms_mm": float(np.sqrt(np.mean(y_arr**2)) * 1e3),
            "y_peak_mm": float(np.max(np.abs(y_arr)) * 1e3),
            "yq_peak": float(np.max(yq)),
            "flange_share": float(np.mean(flange)),
            "friction_kj": float(np.sum(fric_p) * period / 1e3),
            "y_band_rms_mm": _band_rms_mm(y_arr, period),
            "hunting": float(hunting_detected(y_arr, period)),
            "terminated": float(terminated),
            "distance_km": dist_km,
            "steps": float(len(ys)),
            "speed_kmh": float(scenario.speed_kmh),
        }
        for k, v in terms.items():
            metrics[f"cost_{k}"] = -v
        res = EpisodeResult(policy.name, scenario.name, metrics, traces)
        if failure:
            res.traces["failure"] = [failure]
        return res
    finally:
        env.close()


# ---------------------------------------------------------------------------------------------
# Statistics
# ---------------------------------------------------------------------------------------------
def mean_ci(values: Sequence[float], confidence: float = 0.95) -> dict[str, float]:
    """Mean and the half-width of its t-interval over episodes (0 for a single episode)."""
    from scipy.stats import t as student_t

    x = np.asarray(values, dtype=float)
    n = x.size
    m = float(np.mean(x)) if n else float("nan")
    if n < 2:
        return {"mean": m, "ci": 0.0, "n": float(n), "std": 0.0}
    s = float(np.std(x, ddof=1))
    h = float(student_t.ppf(0.5 + confidence / 2.0, n - 1) * s / math.sqrt(n))
    return {"mean": m, "ci": h, "n": float(n), "std": s}


def summarize(episodes: Sequence[EpisodeResult]) -> dict[str, dict[str, float]]:
    """Per metric: mean, CI half-width, n, std over the episodes."""
    keys = [k for k in episodes[0].metrics if k not in ("distance_km", "steps", "speed_kmh")]
    return {k: mean_ci([e.metrics[k] for e in episodes]) for k in keys}


def paired_improvement(
    a: Sequence[EpisodeResult], b: Sequence[EpisodeResult], metric: str = "cost"
) -> dict[str, float]:
    """Relative reduction of the total of metric by a over b, with a 95 % CI of the mean paired
    per-episode difference (same scenarios in the same order)."""
    xa = np.array([e.metrics[metric] for e in a])
    xb = np.array([e.metrics[metric] for e in b])
    if xa.shape != xb.shape:
        raise ValueError("paired comparison needs the same episodes")
    d = mean_ci(xb - xa)
    tot_b = float(np.sum(xb))
    rel = float((np.sum(xb) - np.sum(xa)) / tot_b) if tot_b != 0 else float("nan")
    return {"relative": rel, "mean_diff": d["mean"], "ci_diff": d["ci"]}


# ---------------------------------------------------------------------------------------------
# Parallel evaluation
# ---------------------------------------------------------------------------------------------
def _worker_init() -> None:
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a dependency of SB3
        pass


_POLICY_CACHE: dict[str, Policy] = {}


def _job(args: tuple[Any, dict[str, Any], Scenario, int, bool]) -> EpisodeResult:
    ref, env_config, scenario, seed, record = args
    if isinstance(ref, str):
        pol = _POLICY_CACHE.get(ref)
        if pol is None:
            pol = make_policy(ref, env_config)
            _POLICY_CACHE[ref] = pol
    else:
        pol = ref
    return run_episode(pol, scenario, env_config, seed=seed, record=record)


def _picklable_ref(policy: Policy) -> Any:
    if isinstance(policy, SB3Policy) or type(policy).__name__ == "RLlibPolicy":
        path = getattr(policy, "path", None)
        return str(path) if path else policy
    return policy


def evaluate_policies(
    policies: Mapping[str, Policy | str],
    scenarios: Sequence[tuple[Scenario, int]],
    env_configs: Mapping[str, Mapping[str, Any]],
    workers: int = 1,
    record_first: int = 1,
    progress: Callable[[str], None] | None = None,
) -> dict[str, list[EpisodeResult]]:
    """Episodes of every policy on every scenario (the first record_first recorded).

    policies: label -> policy object or a model path string (loaded once per worker).
    env_configs: label -> the policy's environment configuration.
    """
    jobs: list[tuple[str, tuple[Any, dict[str, Any], Scenario, int, bool]]] = []
    for label, pol in policies.items():
        ref = pol if isinstance(pol, str) else _picklable_ref(pol)
        for k, (sc, seed) in enumerate(scenarios):
            jobs.append((label, (ref, dict(env_configs[label]), sc, seed, k < record_first)))
    results: dict[str, list[EpisodeResult]] = {label: [] for label in policies}
    if workers <= 1 or len(jobs) <= 1:
        _worker_init_local()
        out = []
        for _label, j in jobs:
            out.append(_job(j))
            if progress:
                progress(f"{_label}: {out[-1].scenario} cost {out[-1].metrics['cost']:.1f}")
    else:
        import multiprocessing as mp

        ctx = mp.get_context("fork") if sys.platform.startswith("linux") else None
        with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_worker_init) as ex:
            out = list(ex.map(_job, [j for _, j in jobs], chunksize=1))
    for (label, _), res in zip(jobs, out, strict=True):
        res.policy = label
        results[label].append(res)
    return results


def _worker_init_local() -> None:
    return None


# ---------------------------------------------------------------------------------------------
# Constant-force sweep
# ---------------------------------------------------------------------------------------------
def sweep_policies(
    forces: Sequence[float] | None = None, env_config: Mapping[str, Any] | None = None
) -> tuple[list[float], dict[str, ConstantPolicy], int, float]:
    """The constant-force sweep's forces (by default ``SWEEP_FORCES`` and those of
    ``SWEEP_FORCES_WIDE`` within the environment's N_max; the passive N0 =
    ActuatorParams.passive_normal_force always added), one ConstantPolicy per force labelled
    f"{force:g}", the action size and N_max of env_config."""
    n_actions, nmax, _ = env_action_info(env_config)
    if forces is None:
        forces = [f for f in (*SWEEP_FORCES, *SWEEP_FORCES_WIDE) if f <= nmax + 1e-9]
    forces = list(forces)
    n0 = PassivePolicy(n_actions).normal_force
    if not any(abs(f - n0) < 1e-6 for f in forces):
        forces = sorted([*forces, n0])  # the passive N0 is always among the swept forces
    pols = {f"{f:g}": ConstantPolicy(f, n_actions, nmax) for f in forces}
    return forces, pols, n_actions, nmax


def sweep_report(
    forces: Sequence[float],
    episodes: Sequence[Sequence[EpisodeResult]],
    scenarios: Sequence[tuple[Scenario, int]],
    n_actions: int,
    max_normal_force: float,
) -> dict[str, Any]:
    """The sweep's report from each force's episodes (episodes[i]: forces[i]'s, on scenarios in
    order); see :func:`constant_sweep`."""
    rows = []
    for f, eps in zip(forces, episodes, strict=True):
        s = summarize(eps)
        rows.append(
            {
                "force_n": float(f),
                **{
                    m: s[m] for m in ("cost", "wear_kj_per_km", "y_rms_mm", "yq_peak", "terminated")
                },  # fmt: skip
                "per_episode_cost": [e.metrics["cost"] for e in eps],
            }
        )
    best = min(rows, key=lambda r: r["cost"]["mean"])
    return {
        "forces": list(forces),
        "rows": rows,
        "best_force": best["force_n"],
        "scenarios": [sc.name for sc, _ in scenarios],
        "n_actions": n_actions,
        "max_normal_force": max_normal_force,
    }


def constant_sweep(
    forces: Sequence[float] | None = None,
    n_scenarios: int = 6,
    env_config: Mapping[str, Any] | None = None,
    workers: int = 1,
    scenarios: Sequence[tuple[Scenario, int]] | None = None,
) -> dict[str, Any]:
    """Mean combined cost of constant normal forces on the first n training-split scenarios
    (the passive N0 = ActuatorParams.passive_normal_force is always added to the forces), or on
    the given (scenario, reset seed) pairs (e.g. the evaluation lines, for the per-line score).

    Returns {"forces", "rows": [{force_n, cost mean/ci, wear, yq_peak, ..., per_episode_cost}],
    "best_force", "scenarios", "n_actions", "max_normal_force"}.
    """
    forces, pols, n_actions, nmax = sweep_policies(forces, env_config)
    fleet = fleet_of(env_config)
    scen = scenario_set("train", n_scenarios, fleet) if scenarios is None else list(scenarios)
    cfgs = {k: dict(env_config or {}) for k in pols}
    res = evaluate_policies(pols, scen, cfgs, workers=workers, record_first=0)
    return sweep_report(forces, [res[k] for k in pols], scen, n_actions, nmax)


def best_constant(
    forces: Sequence[float] | None = None,
    n_scenarios: int = 6,
    env_config: Mapping[str, Any] | None = None,
    workers: int = 1,
) -> tuple[ConstantPolicy, dict[str, Any]]:
    """The constant normal force with the least mean combined cost on training-split scenarios.

    Returns the policy and the sweep report (every force's mean cost with its 95 % CI and the
    scenarios used). See :func:`constant_sweep`.
    """
    report = constant_sweep(forces, n_scenarios=n_scenarios, env_config=env_config, workers=workers)
    n_actions = int(report["n_actions"])
    pol = ConstantPolicy(
        report["best_force"], n_actions, report["max_normal_force"], name="best constant"
    )
    pol.name = f"best constant ({report['best_force'] / 1e3:g} kN)"
    return pol, report


def sweep_markdown(sweep: Mapping[str, Any]) -> str:
    lines = [
        f"Constant-force sweep on {len(sweep['scenarios'])} training-split scenarios "
        f"({', '.join(sweep['scenarios'])}); mean +- 95 % CI over scenarios.",
        "",
        "| N [kN] | combined cost | wear [kJ/km] | RMS y [mm] | peak Y/Q | terminated |",
        "|---:|---:|---:|---:|---:|---:|",
    ]
    for r in sweep["rows"]:
        mark = " **best**" if r["force_n"] == sweep["best_force"] else ""
        lines.append(
            f"| {r['force_n'] / 1e3:g}{mark} | {_fmt(r['cost'])} | {_fmt(r['wear_kj_per_km'])} | "
            f"{_fmt(r['y_rms_mm'], 2)} | {_fmt(r['yq_peak'], 2)} | "
            f"{_fmt(r['terminated'], 2)} |"
        )
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# Per-line relative cost
# ---------------------------------------------------------------------------------------------
#: Label prefix of the on-line sweep's constant policies inside the joint evaluation.
LINE_SWEEP_PREFIX = "line sweep "
#: What the per-line reference is (in the JSON and the markdown).
PER_LINE_REFERENCE = (
    "each line's best constant normal force, chosen after the fact from a constant-force sweep "
    "on that line itself: a non-causal reference (it knows the line), not a policy"
)


def evaluate_with_line_sweep(
    policies: Mapping[str, Policy | str],
    scenarios: Sequence[tuple[Scenario, int]],
    env_configs: Mapping[str, Mapping[str, Any]],
    sweep_env_config: Mapping[str, Any] | None = None,
    forces: Sequence[float] | None = None,
    workers: int = 1,
    record_first: int = 1,
    progress: Callable[[str], None] | None = None,
) -> tuple[dict[str, list[EpisodeResult]], dict[str, Any]]:
    """:func:`evaluate_policies` plus the constant-force sweep (:func:`sweep_policies`' forces)
    on the same lines, as one batch of jobs in the same process pool.

    A sweep force that one of the policies already commands as a constant (a ConstantPolicy,
    e.g. the passive N0 or the best constant, in the sweep's environment configuration) is not
    run again: its episodes are that policy's (the runs are deterministic). Returns (the
    policies' results, the on-line sweep in :func:`constant_sweep`'s form, its scenarios the
    evaluation lines).
    """
    cfg = dict(sweep_env_config or {})
    forces, spols, n_actions, nmax = sweep_policies(forces, cfg)
    reuse: dict[str, str] = {}  # sweep label -> the evaluated policy's label
    for label, pol in policies.items():
        if (
            isinstance(pol, ConstantPolicy)
            and dict(env_configs[label]) == cfg
            and pol.n_actions == n_actions
            and pol.max_normal_force == nmax
        ):
            for k, sp in spols.items():
                if k not in reuse and sp.normal_force == pol.normal_force:
                    reuse[k] = label
    joint: dict[str, Policy | str] = dict(policies)
    cfgs = {k: dict(v) for k, v in env_configs.items()}
    for k, sp in spols.items():
        if k in reuse:
            continue
        name = LINE_SWEEP_PREFIX + k
        if name in joint:
            raise ValueError(f"policy label {name!r} is reserved for the on-line sweep")
        joint[name] = sp
        cfgs[name] = cfg
    res = evaluate_policies(joint, scenarios, cfgs, workers=workers, record_first=record_first,
                            progress=progress)  # fmt: skip
    results = {label: res[label] for label in policies}
    eps = [res[reuse[k]] if k in reuse else res[LINE_SWEEP_PREFIX + k] for k in spols]
    return results, sweep_report(forces, eps, scenarios, n_actions, nmax)


def line_best_constants(line_sweep: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Per line of an on-line sweep (in order): {"scenario", "force_n", "cost"} of the force
    with the least combined cost on that line (the first of equals)."""
    rows = line_sweep["rows"]
    out = []
    for k, name in enumerate(line_sweep["scenarios"]):
        costs = [float(r["per_episode_cost"][k]) for r in rows]
        i = int(np.argmin(costs))
        out.append({"scenario": name, "force_n": float(rows[i]["force_n"]), "cost": costs[i]})
    return out


def _line_costs(line_best: Sequence[Mapping[str, Any] | float]) -> list[float]:
    return [float(b["cost"]) if isinstance(b, Mapping) else float(b) for b in line_best]


def _relative_costs(
    eps: Sequence[EpisodeResult], line_best: Sequence[Mapping[str, Any] | float]
) -> list[float]:
    """Each episode's combined cost over its line's best constant (NaN where that is <= 0)."""
    if len(eps) != len(line_best):
        raise ValueError(f"{len(eps)} episodes but {len(line_best)} lines: not paired")
    out = []
    for e, b, c in zip(eps, line_best, _line_costs(line_best), strict=True):
        if isinstance(b, Mapping) and "scenario" in b and b["scenario"] != e.scenario:
            raise ValueError(f"episode on {e.scenario!r} paired with line {b['scenario']!r}")
        out.append(e.metrics["cost"] / c if c > 0 else float("nan"))
    return out


def per_line_relative(
    results: Mapping[str, Sequence[EpisodeResult]],
    line_best: Sequence[Mapping[str, Any] | float],
) -> dict[str, dict[str, float]]:
    """Per policy, the mean over lines of its episode's combined cost relative to the best
    constant force on the same line (1.0: as good as that line's best constant; lower is
    better), with the 95 % t-interval over lines (:func:`mean_ci`).

    results: policy -> its episodes, one per line, in the order of line_best. line_best: per
    line, its best constant's combined cost (a float, or a mapping with "cost" and optionally
    "scenario", checked against the episode's, as :func:`line_best_constants` gives). Every
    line weighs the same, whatever its cost, so a few lines that no force controls (where every
    policy's cost is large) do not decide the result. A line whose reference cost is not
    positive is left out (``n`` counts the lines used). The reference is non-causal: it picks
    the force knowing the line.

    Returns {policy: {"mean", "ci_low", "ci_high", "n"}}.
    """
    out: dict[str, dict[str, float]] = {}
    for label, eps in results.items():
        rel = [x for x in _relative_costs(eps, line_best) if math.isfinite(x)]
        s = mean_ci(rel)
        out[label] = {"mean": s["mean"], "ci_low": s["mean"] - s["ci"],
                      "ci_high": s["mean"] + s["ci"], "n": s["n"]}  # fmt: skip
    return out


def per_line_rows(
    results: Mapping[str, Sequence[EpisodeResult]], line_best: Sequence[Mapping[str, Any]]
) -> list[dict[str, Any]]:
    """One row per line: its name, best constant force [N] and cost, and each policy's combined
    cost and relative cost on it."""
    rel = {label: _relative_costs(eps, line_best) for label, eps in results.items()}
    return [
        {
            "scenario": b["scenario"],
            "best_force_n": b["force_n"],
            "best_cost": b["cost"],
            "cost": {label: eps[k].metrics["cost"] for label, eps in results.items()},
            "relative": {label: rel[label][k] for label in results},
        }
        for k, b in enumerate(line_best)
    ]


def per_line_section(
    results: Mapping[str, Sequence[EpisodeResult]], line_sweep: Mapping[str, Any]
) -> dict[str, Any]:
    """The per-line score of the results against an on-line sweep (JSON-able): the reference's
    description, the swept forces, per_line_relative, per_line_rows and the sweep's rows (each
    force's cost per line, "per_episode_cost")."""
    best = line_best_constants(line_sweep)
    return {
        "reference": PER_LINE_REFERENCE,
        "forces": [float(f) for f in line_sweep["forces"]],
        "relative": per_line_relative(results, best),
        "lines": per_line_rows(results, best),
        "sweep_rows": [
            {"force_n": float(r["force_n"]), "per_episode_cost": list(r["per_episode_cost"])}
            for r in line_sweep["rows"]
        ],
    }


def per_line_markdown(section: Mapping[str, Any]) -> str:
    """The per-line section as markdown: the relative cost per policy, then one row per line."""
    rel, lines = section["relative"], section["lines"]
    names = list(rel)
    forces = ", ".join(f"{f / 1e3:g}" for f in section["forces"])
    out = [
        "Per-line relative cost: each episode's combined cost over that of the best constant "
        f"force on the same line (swept: {forces} kN), averaged over the {len(lines)} lines "
        "with equal weight; 1.0 = as good as each line's best constant, lower is better. The "
        "reference is non-causal: it picks the force knowing the line.",
        "",
        "| policy | per-line relative cost | 95 % CI |",
        "|---|---:|---:|",
    ]
    for n in names:
        r = rel[n]
        out.append(f"| {n} | {r['mean']:.3f} | [{r['ci_low']:.3f}, {r['ci_high']:.3f}] |")
    out += [
        "",
        "| line | best constant [kN] | its cost | " + " | ".join(names) + " |",
        "|---|---:|---:|" + "---:|" * len(names),
    ]
    for row in lines:
        cells = [f"{row['cost'][n]:.0f} ({row['relative'][n]:.2f})" for n in names]
        out.append(
            f"| {row['scenario']} | {row['best_force_n'] / 1e3:g} | {row['best_cost']:.0f} | "
            + " | ".join(cells)
            + " |"
        )
    return "\n".join(out)


# ---------------------------------------------------------------------------------------------
# Reporting
# ---------------------------------------------------------------------------------------------
def _fmt(s: Mapping[str, float], digits: int | None = None) -> str:
    m, h = s["mean"], s["ci"]
    if digits is None:
        mag = max(abs(m), 1e-12)
        digits = 0 if mag >= 100 else 1 if mag >= 10 else 2 if mag >= 1 else 3
    return f"{m:.{digits}f} ± {h:.{digits}f}"


def comparison_table(
    summaries: Mapping[str, Mapping[str, Mapping[str, float]]],
    metrics: Sequence[str] = TABLE_METRICS,
    reference: str | None = None,
) -> str:
    """Markdown table: one row per policy, mean ± 95 % CI per metric; with a reference policy,
    a column of the combined cost's change against it. A metric some summary lacks (results
    saved before it was measured) is left out."""
    metrics = [m for m in metrics if all(m in s for s in summaries.values())]
    head = ["policy"] + [
        f"{METRICS[m][0]} [{METRICS[m][1]}]" if METRICS[m][1] != "-" else METRICS[m][0]
        for m in metrics
    ]
    if reference is not None:
        head.append(f"cost vs {reference}")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" + "---:|" * (len(head) - 1)]
    ref_cost = summaries[reference]["cost"]["mean"] if reference in summaries else None
    for name, s in summaries.items():
        cells = [name] + [_fmt(s[m]) for m in metrics]
        if reference is not None:
            if ref_cost:
                cells.append(f"{100.0 * (s['cost']['mean'] - ref_cost) / ref_cost:+.1f} %")
            else:
                cells.append("-")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot_traces(results: Mapping[str, Sequence[EpisodeResult]], path: str | Path) -> Path | None:
    """Side-by-side traces (one column per policy) of the first recorded episode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = [(k, next((e for e in v if e.traces.get("t")), None)) for k, v in results.items()]
    cols = [(k, e) for k, e in cols if e is not None]
    if not cols:
        return None
    rows = (("y_mm", "lateral displacement [mm]"), ("normal_kn", "normal force [kN]"),
            ("wear_kw", "wear power [kW]"), ("yq_max", "max Y/Q [-]"))  # fmt: skip
    fig, axes = plt.subplots(
        len(rows), len(cols), figsize=(4.2 * len(cols), 2.2 * len(rows)), sharex=True,
        sharey="row", squeeze=False,
    )  # fmt: skip
    for j, (name, ep) in enumerate(cols):
        t = np.asarray(ep.traces["t"])
        for i, (key, label) in enumerate(rows):
            ax = axes[i][j]
            v = np.asarray(ep.traces[key])
            if v.ndim == 2:
                for w in range(v.shape[1]):
                    ax.plot(t, v[:, w], lw=0.7, label=f"ws{w + 1}")
            else:
                ax.plot(t, v, lw=0.7)
            if i == 0:
                ax.set_title(f"{name}\n{ep.scenario}", fontsize=9)
            if j == 0:
                ax.set_ylabel(label, fontsize=8)
            if i == len(rows) - 1:
                ax.set_xlabel("t [s]")
            ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=6, loc="upper right")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_comparison(
    summaries: Mapping[str, Mapping[str, Mapping[str, float]]], path: str | Path
) -> Path:
    """Bars of the main metrics with 95 % CI error bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ms = ("cost", "wear_kj_per_km", "y_rms_mm", "yq_peak")
    fig, axes = plt.subplots(1, len(ms), figsize=(4 * len(ms), 3.2))
    names = list(summaries)
    for ax, m in zip(axes, ms, strict=True):
        mean = [summaries[n][m]["mean"] for n in names]
        ci = [summaries[n][m]["ci"] for n in names]
        ax.bar(range(len(names)), mean, yerr=ci, capsize=3, color="C0")
        ax.set_xticks(range(len(names)))
        ax.set_xticklabels(names, rotation=30, ha="right", fontsize=7)
        ax.set_title(f"{METRICS[m][0]} [{METRICS[m][1]}]", fontsize=9)
        ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_json_atomic(path: str | Path, data: Any) -> Path:
    """Write JSON through a temporary file and os.replace (never a half-written file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=2, default=_json_default) + "\n")
    os.replace(tmp, path)
    return path


def write_text_atomic(path: str | Path, text: str) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Scenario):
        return o.to_dict()
    return str(o)


def results_to_json(results: Mapping[str, Sequence[EpisodeResult]]) -> dict[str, Any]:
    return {
        label: {
            "summary": summarize(eps),
            "episodes": [{"scenario": e.scenario, **e.metrics} for e in eps],
        }
        for label, eps in results.items()
    }


# ---------------------------------------------------------------------------------------------
# CLI
# ---------------------------------------------------------------------------------------------
def main(argv: Sequence[str] | None = None) -> int:
    # the fcirw-evaluate console script names itself; python -m agents.evaluate would not
    run_as_module = Path(sys.argv[0]).name == "evaluate.py"
    ap = argparse.ArgumentParser(
        prog="python -m agents.evaluate" if run_as_module else None,
        description="Evaluate normal-force policies with 95 %% confidence intervals.",
    )
    ap.add_argument("--policy", action="append", required=True,
                    help="model .zip path, RLlib checkpoint folder, passive, best-constant, "
                         "constant:<N>, heuristic, supervised:<any of these> (repeatable)"
                    )  # fmt: skip
    ap.add_argument("--supervisor", default="{}",
                    help="settings of the supervised: policies' stability supervisor, a JSON "
                         "object (fallback_force, onset_m, full_m, band_hz, window_s; default "
                         "{}: its defaults)")  # fmt: skip
    ap.add_argument(
        "--scenarios",
        default="heldout",
        help="heldout | train | validation | scenario name | .json/.toml file",
    )
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--fleet", choices=("nominal", "service"), default=None,
                    help="the env's fleet (default: the model's, else nominal)")  # fmt: skip
    ap.add_argument("--json", dest="json_out", default=None, help="write the results here")
    ap.add_argument("--markdown", default=None, help="write the markdown table here")
    ap.add_argument("--plots", default=None, help="folder for the PNG plots")
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--sweep-scenarios", type=int, default=6,
                    help="training scenarios of the best-constant sweep")  # fmt: skip
    ap.add_argument("--per-line", action="store_true",
                    help="also sweep the constant forces on the evaluation lines and report "
                         "each policy's cost relative to each line's best constant")  # fmt: skip
    args = ap.parse_args(argv)
    try:
        sup_settings = json.loads(args.supervisor)
    except json.JSONDecodeError as e:
        ap.error(f"--supervisor {args.supervisor!r} is not a JSON object: {e}")
    if not isinstance(sup_settings, dict):
        ap.error(f"--supervisor {args.supervisor!r} must be a JSON object")
    t0 = time.time()
    default_cfg: dict[str, Any] = {}
    for spec in args.policy:
        inner = inner_spec(spec)
        if is_model_spec(inner):
            default_cfg = policy_env_config(inner, None)
            break
    if args.fleet is not None:
        default_cfg = {**default_cfg, "fleet": args.fleet}
    try:
        scen = scenario_set(args.scenarios, args.episodes, fleet_of(default_cfg))
    except ValueError as e:
        ap.error(str(e))
    sweep = None
    if any(inner_spec(spec) == "best-constant" for spec in args.policy):
        sweep = constant_sweep(
            n_scenarios=args.sweep_scenarios, env_config=default_cfg, workers=args.workers
        )
        print(sweep_markdown(sweep), "\n")
    built = []
    for spec in args.policy:
        try:
            cfg = policy_env_config(spec, default_cfg)
            pol = make_policy(spec, cfg, best_force=sweep["best_force"] if sweep else None,
                              supervisor=sup_settings)  # fmt: skip
        except ValueError as e:
            ap.error(str(e))
        built.append((spec, pol, cfg))
    labels = unique_labels([(spec, pol.name) for spec, pol, _ in built])
    if labels is None:
        ap.error(f"--policy: a spec is given twice ({list(args.policy)})")
    policies: dict[str, Policy | str] = {}
    cfgs: dict[str, dict[str, Any]] = {}
    for label, (spec, pol, cfg) in zip(labels, built, strict=True):
        policies[label] = spec if is_model_spec(spec) else pol
        cfgs[label] = cfg
    per_line = None
    if args.per_line:
        res, line_sweep = evaluate_with_line_sweep(
            policies, scen, cfgs, sweep_env_config=default_cfg, workers=args.workers
        )
        per_line = per_line_section(res, line_sweep)
    else:
        res = evaluate_policies(policies, scen, cfgs, workers=args.workers)
    sums = {k: summarize(v) for k, v in res.items()}
    ref = next((k for k in sums if k.startswith("passive")), None)
    table = comparison_table(sums, reference=ref)
    text = table
    if per_line is not None:
        text = f"{table}\n\n{per_line_markdown(per_line)}"
    out = {
        "scenarios": args.scenarios,
        "episodes": args.episodes,
        "policies": results_to_json(res),
        "sweep": sweep,
        "per_line": per_line,
        "wall_time_s": time.time() - t0,
    }
    if args.json_out:
        write_json_atomic(args.json_out, out)
    if args.markdown:
        write_text_atomic(args.markdown, text + "\n")
    if args.plots:
        plot_traces(res, Path(args.plots) / "traces.png")
        plot_comparison(sums, Path(args.plots) / "comparison.png")
    print(f"{len(scen)} episode(s) per policy on '{args.scenarios}', mean ± 95 % CI:\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
