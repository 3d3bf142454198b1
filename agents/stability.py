"""Lateral-motion stability: the band-passed motion filter and the on-board stability supervisor.

- :class:`LateralMotionFilter`: per env and wheelset, a causal band-pass of the lateral
  displacement to the hunting band and its amplitude envelope; the training's optional
  stability shaping (``TrainConfig.motion_penalty``) charges its excess over a limit.
- :class:`StabilityMonitor`: that envelope as a sensor signal, appended to the observation
  (``TrainConfig.stability_monitor``): what an on-board instability monitor measures.
- :class:`HuntingConstraint`: the hunting constraint of Lagrangian training
  (``TrainConfig.hunting_constraint``): a per-step cost when the envelope exceeds the
  evaluation's hunting amplitude, and the Lagrange multiplier that prices it.
- :class:`StabilitySupervisor`: an instability monitor with a fallback to the passive coupling,
  the part of a semi-active controller that keeps it from sustaining an oscillation
  (``TrainConfig.stability_supervisor``; docs/agents.md, "Stability supervisor"). It reads only
  the sensors (the wheelsets' lateral displacement relative to the track) and acts after the
  learned and heuristic parts of the command.

Units: displacements [m], forces [N], periods [s], frequencies [Hz]. Of the rest of ``agents``
it imports only the leaf :mod:`agents.envs` (wrappers, policies and the SB3 wrappers all import
from here).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from agents.envs import action_to_force, force_to_action

__all__ = [
    "MOTION_BAND_HZ",
    "MOTION_LIMIT_M",
    "MOTION_WINDOW_S",
    "CONSTRAINT_AMPLITUDE_M",
    "HuntingConstraint",
    "LateralMotionFilter",
    "StabilityMonitor",
    "StabilitySupervisor",
    "constraint_from_spec",
    "monitor_from_spec",
    "check_positive_int",
    "supervisor_from_spec",
]


#: Band [Hz] of the lateral-motion penalty: the hunting band of agents.evaluate.
MOTION_BAND_HZ = (1.0, 10.0)
#: Amplitude [m] above which the band-passed motion is charged: two thirds of the evaluation's
#: hunting amplitude (3 mm), so the agent is taught to stay clear of it.
MOTION_LIMIT_M = 0.002
#: Averaging time [s] of the amplitude envelope: one period of the band's low edge, as in the
#: evaluation's hunting detection.
MOTION_WINDOW_S = 1.0


class LateralMotionFilter:
    """The lateral-motion penalty's arithmetic: per env and wheelset, a causal band-pass of the
    lateral displacement y to the hunting band, its amplitude envelope
    a = sqrt(2 <y_band^2>) (<.>: an exponential moving mean over ``window_s``), and the penalty
    ``weight * mean_j max(a_j / limit_m - 1, 0)`` per step.

    A stability limit, not a price on all motion: below ``limit_m`` (irregularity-driven
    motion, a quasi-static curving offset, which the band-pass removes) nothing is charged; a
    sustained oscillation of amplitude A > limit costs ``weight * (A / limit - 1)`` per step
    and wheelset (mean over wheelsets). The band-pass is a 2nd-order Butterworth
    (``scipy.signal.butter``, second-order sections) sampled at the control period. Units: y
    [m], period [s], band [Hz].

    Args:
        num_envs: sub-environments (>= 1).
        control_period: the environment's control period [s] (> 0).
        weight: the penalty's weight in reward units per step (finite, >= 0).
        band_hz: (low, high) pass band [Hz], 0 < low < high < half the control rate.
        limit_m: the amplitude [m] above which motion is charged (> 0).
        window_s: the envelope's averaging time [s] (>= the control period).
        n_wheelsets: wheelsets per car (4).
    """

    def __init__(
        self,
        num_envs: int,
        control_period: float,
        weight: float,
        band_hz: tuple[float, float] = MOTION_BAND_HZ,
        limit_m: float = MOTION_LIMIT_M,
        window_s: float = MOTION_WINDOW_S,
        n_wheelsets: int = 4,
    ) -> None:
        from scipy.signal import butter

        self.num_envs = check_positive_int("num_envs", num_envs)
        self.n_wheelsets = check_positive_int("n_wheelsets", n_wheelsets)
        period = float(control_period)
        if not (math.isfinite(period) and period > 0.0):
            raise ValueError(f"control_period = {control_period!r} must be finite and > 0 (s)")
        w = float(weight)
        if not (math.isfinite(w) and w >= 0.0):
            raise ValueError(f"weight = {weight!r} must be finite and >= 0")
        try:
            lo, hi = (float(b) for b in band_hz)
        except (TypeError, ValueError):
            raise ValueError(
                f"band_hz = {band_hz!r} must be two frequencies (low, high) in Hz"
            ) from None
        nyquist = 0.5 / period
        if not (0.0 < lo < hi < nyquist):
            raise ValueError(
                f"band_hz = {band_hz!r} must satisfy 0 < low < high < {nyquist:g} Hz "
                f"(half the control rate)"
            )
        lim = float(limit_m)
        if not (math.isfinite(lim) and lim > 0.0):
            raise ValueError(f"limit_m = {limit_m!r} must be finite and > 0 (m)")
        win = float(window_s)
        if not (math.isfinite(win) and win >= period):
            raise ValueError(
                f"window_s = {window_s!r} must be finite and >= the control period {period:g} s"
            )
        self.weight, self.band_hz, self.limit_m, self.window_s = w, (lo, hi), lim, win
        self.sos = butter(2, [lo, hi], btype="bandpass", fs=1.0 / period, output="sos")
        self._alpha = period / win
        self.zi = np.zeros((self.sos.shape[0], 2, self.num_envs, self.n_wheelsets))
        self.mean_square = np.zeros((self.num_envs, self.n_wheelsets))

    def clear(self, idx: Any = slice(None)) -> None:
        """Forget the history of env(s) idx (a new episode starts from rest)."""
        self.zi[:, :, idx, :] = 0.0
        self.mean_square[idx, :] = 0.0

    def amplitude(self) -> np.ndarray:
        """The current amplitude envelopes a [m], (num_envs, n_wheelsets)."""
        return np.sqrt(2.0 * self.mean_square)

    def update(self, y_rel: np.ndarray, rows: Any = None) -> np.ndarray:
        """Feed one control step's displacements y_rel (num_envs, n_wheelsets) [m]; returns
        the amplitude envelopes after it (num_envs, n_wheelsets) [m] (non-finite displacements
        count as 0: the environment's own termination handles a blow-up). rows: feed only
        these envs (y_rel then has one row per listed env); the others keep their state."""
        from scipy.signal import sosfilt

        idx = slice(None) if rows is None else np.asarray(rows, dtype=np.intp).reshape(-1)
        n = self.num_envs if rows is None else len(idx)  # type: ignore[arg-type]
        y = np.asarray(y_rel, dtype=np.float64).reshape(1, n, self.n_wheelsets)
        y = np.where(np.isfinite(y), y, 0.0)
        yb, zi = sosfilt(self.sos, y, axis=0, zi=self.zi[:, :, idx, :])
        self.zi[:, :, idx, :] = zi
        ms = self.mean_square[idx]
        self.mean_square[idx] = ms + self._alpha * (yb[0] ** 2 - ms)
        return self.amplitude()

    def penalty(self, y_rel: np.ndarray) -> np.ndarray:
        """Feed one control step's displacements (see :meth:`update`); returns each env's
        penalty (num_envs,), >= 0."""
        excess = np.maximum(self.update(y_rel) / self.limit_m - 1.0, 0.0)
        return self.weight * np.mean(excess, axis=1)


#: Envelope amplitude [m] whose exceedance the hunting constraint counts: the evaluation's
#: hunting amplitude (agents.evaluate.HUNTING_AMPLITUDE_M, checked equal by a test).
CONSTRAINT_AMPLITUDE_M = 0.003
#: Default step of the Lagrange multiplier per unit of excess unsafe-step rate [reward per
#: step]: at a 0.3 rate against a 0.12 budget the price rises by 1.8 per rollout, reaching
#: the ceiling in about six.
CONSTRAINT_MULTIPLIER_LR = 10.0
#: Default ceiling of the multiplier [reward per unsafe step], about 5 typical steps' cost: a
#: ceiling of 50 gave the same cost and more hunting (docs/agents.md, "Stability monitor and
#: hunting constraint").
CONSTRAINT_MAX_MULTIPLIER = 10.0


#: Amplitude [m] the monitor's envelopes are divided by in the observation: the evaluation's
#: hunting amplitude, so 1.0 is the edge of hunting.
MONITOR_SCALE_M = 0.003
#: Largest scaled envelope in the observation: the environment's bound on its elements.
MONITOR_BOUND = 10.0


class StabilityMonitor:
    """The on-board stability monitor's signal as four more observation elements.

    Per car and wheelset, the amplitude envelope of the lateral displacement relative to the
    track (read from the observation's ``ws*_y_rel``) band-passed to the hunting band, sqrt 2
    x the RMS over ``window_s``, causal (:class:`LateralMotionFilter`), divided by
    ``scale_m`` and clipped to [0, 10]: what a bogie instability monitor measures (EN 14363
    stability assessment, TSI LOC&PAS on-board instability detection). A memoryless policy
    cannot tell a sustained oscillation, nor the worn wheels or failed dampers that cause one,
    from a single sensor sample; this signal can. Every observation of an episode is fed once,
    in order, from rest at its first (:meth:`augment`).

    Args:
        num_envs: cars side by side (>= 1).
        control_period: the environment's control period [s] (> 0).
        y_index, y_scale: where the four wheelsets' lateral displacements are in an
            observation and their scale [m per unit] (``agents.policies.monitor_for`` reads
            them from the observation elements).
        scale_m: the amplitude [m] that reads 1.0 (> 0).
        band_hz, window_s: the monitor's pass band [Hz] and averaging time [s].
    """

    n_elements = 4
    names = tuple(f"ws{i}_motion_envelope" for i in range(1, 5))

    def __init__(
        self,
        num_envs: int,
        control_period: float,
        y_index: Sequence[int],
        y_scale: float,
        scale_m: float = MONITOR_SCALE_M,
        band_hz: tuple[float, float] = MOTION_BAND_HZ,
        window_s: float = MOTION_WINDOW_S,
    ) -> None:
        if not _finite("scale_m", scale_m) > 0.0:
            raise ValueError(f"scale_m = {scale_m!r} must be > 0 (m)")
        # the filter's envelopes only, with the scale as its limit
        self.filter = LateralMotionFilter(num_envs, control_period, 0.0, band_hz, scale_m,
                                          window_s)  # fmt: skip
        self.num_envs = self.filter.num_envs
        self.y_index = np.asarray(y_index, dtype=np.intp).reshape(4)
        self.y_scale = _finite("y_scale", y_scale)

    @property
    def scale_m(self) -> float:
        return self.filter.limit_m

    def settings(self) -> dict[str, Any]:
        """The constructor's settings (JSON-able) without num_envs and the layout."""
        f = self.filter
        return {"scale_m": f.limit_m, "band_hz": list(f.band_hz), "window_s": f.window_s}

    def clear(self, idx: Any = slice(None)) -> None:
        """Forget the history of env(s) idx (a new episode starts from rest)."""
        self.filter.clear(idx)

    def augment(self, observation: np.ndarray, rows: Any = None) -> np.ndarray:
        """Feed observations (num_envs, n_obs) (or, with ``rows``, those envs' rows only) to
        the monitor; returns them with the four scaled envelopes appended, float32."""
        idx = None if rows is None else np.asarray(rows, dtype=np.intp).reshape(-1)
        obs = np.asarray(observation, dtype=np.float32)
        obs = obs.reshape(self.num_envs if idx is None else len(idx), -1)
        amp = self.filter.update(obs[:, self.y_index].astype(np.float64) * self.y_scale, idx)
        amp = amp if idx is None else amp[idx]
        env = np.clip(amp / self.filter.limit_m, 0.0, MONITOR_BOUND).astype(np.float32)
        return np.concatenate([obs, env], axis=1)

    def observation_space(self, space: Any) -> Any:
        """The observation Box of an env with the monitor, from the env's own Box."""
        from gymnasium import spaces

        lo = np.concatenate([space.low, np.zeros(4, dtype=space.dtype)])
        hi = np.concatenate([space.high, np.full(4, MONITOR_BOUND, dtype=space.dtype)])
        return spaces.Box(lo, hi, dtype=space.dtype)


def monitor_from_spec(
    spec: Mapping[str, Any] | None,
    num_envs: int,
    control_period: float,
    y_index: Sequence[int],
    y_scale: float,
) -> StabilityMonitor | None:
    """A :class:`StabilityMonitor` from a configuration table ``{scale_m, band_hz, window_s}``
    (every key optional; {}: the defaults; None: no monitor). Unknown keys raise ValueError."""
    if spec is None:
        return None
    table = _checked_table("stability_monitor", spec, ("scale_m", "band_hz", "window_s"))
    return StabilityMonitor(num_envs, control_period, y_index, y_scale, **table)


class HuntingConstraint:
    """The hunting constraint of Lagrangian training, in the form of PPO-Lagrangian (Ray,
    Achiam & Amodei 2019, "Benchmarking Safe Exploration in Deep RL", sec. 5; Altman's
    constrained MDP): maximise the return subject to the rate of unsafe steps <= ``budget``.

    Per env and step, the cost c = 1 when any wheelset's amplitude envelope a_j (the causal
    band-pass and envelope of :class:`LateralMotionFilter`) is above ``amplitude_m`` (the
    evaluation's hunting amplitude), else 0. The training reward is r - lam c. After each
    rollout, the dual ascent step lam <- clip(lam + lr (rate - budget), 0, max_multiplier),
    rate = the mean of c over the rollout's steps, raises the price of an unsafe step while the
    constraint is violated and lowers it while there is slack.

    Args:
        num_envs: sub-environments (>= 1).
        control_period: the environment's control period [s] (> 0).
        budget: the allowed rate of unsafe steps (0 <= budget < 1).
        multiplier_lr: the dual step per unit of excess rate [reward per step] (> 0).
        initial_multiplier: lam at the start [reward per unsafe step] (0 <= it <= max).
        max_multiplier: lam's ceiling [reward per unsafe step] (> 0).
        amplitude_m: the envelope amplitude [m] above which a step is unsafe (> 0).
        band_hz, window_s: the envelope's pass band [Hz] and averaging time [s].
        start_timesteps: training timesteps before the first dual step (lam stays at its
            initial value until then): the agent first learns what pays, then the price of
            the motion it costs (>= 0).
    """

    def __init__(
        self,
        num_envs: int,
        control_period: float,
        budget: float,
        multiplier_lr: float = CONSTRAINT_MULTIPLIER_LR,
        initial_multiplier: float = 0.0,
        max_multiplier: float = CONSTRAINT_MAX_MULTIPLIER,
        amplitude_m: float = CONSTRAINT_AMPLITUDE_M,
        band_hz: tuple[float, float] = MOTION_BAND_HZ,
        window_s: float = MOTION_WINDOW_S,
        start_timesteps: int = 0,
    ) -> None:
        b = _finite("budget", budget)
        if isinstance(start_timesteps, bool) or not isinstance(
            start_timesteps, (int, np.integer)
        ) or start_timesteps < 0:  # fmt: skip
            raise ValueError(f"start_timesteps = {start_timesteps!r} must be an int >= 0")
        self.start_timesteps = int(start_timesteps)
        if not 0.0 <= b < 1.0:
            raise ValueError(f"budget = {budget!r} must be in [0, 1) (a rate of unsafe steps)")
        lr = _finite("multiplier_lr", multiplier_lr)
        top = _finite("max_multiplier", max_multiplier)
        lam = _finite("initial_multiplier", initial_multiplier)
        if lr <= 0.0 or top <= 0.0:
            raise ValueError(
                f"multiplier_lr = {multiplier_lr!r}, max_multiplier = {max_multiplier!r} "
                "must both be > 0"
            )
        if not 0.0 <= lam <= top:
            raise ValueError(
                f"initial_multiplier = {initial_multiplier!r} must be in [0, {top:g}] "
                "(max_multiplier)"
            )
        if not _finite("amplitude_m", amplitude_m) > 0.0:
            raise ValueError(f"amplitude_m = {amplitude_m!r} must be > 0 (m)")
        # the filter's envelopes only, with the amplitude as its limit
        self.filter = LateralMotionFilter(
            num_envs, control_period, 0.0, band_hz, amplitude_m, window_s
        )
        self.num_envs = self.filter.num_envs
        self.budget, self.multiplier_lr, self.max_multiplier = b, lr, top
        self.multiplier = lam
        self.cost_steps = 0.0
        self.steps = 0

    @property
    def amplitude_m(self) -> float:
        return self.filter.limit_m

    def settings(self) -> dict[str, Any]:
        """The constructor's settings (JSON-able), num_envs and the current lam left out."""
        f = self.filter
        return {
            "budget": self.budget,
            "multiplier_lr": self.multiplier_lr,
            "max_multiplier": self.max_multiplier,
            "amplitude_m": f.limit_m,
            "band_hz": list(f.band_hz),
            "window_s": f.window_s,
            "start_timesteps": self.start_timesteps,
        }

    def clear(self, idx: Any = slice(None)) -> None:
        """Forget the motion history of env(s) idx (a new episode starts from rest)."""
        self.filter.clear(idx)

    def cost(self, y_rel: np.ndarray) -> np.ndarray:
        """Feed one control step's displacements (num_envs, n_wheelsets) [m]; returns each
        env's cost c (num_envs,), 1.0 on an unsafe step else 0.0, and counts it."""
        c = (self.filter.update(y_rel).max(axis=1) > self.filter.limit_m).astype(np.float64)
        self.cost_steps += float(c.sum())
        self.steps += self.num_envs
        return c

    def take_rate(self) -> float:
        """The rate of unsafe steps since the last call (0.0 when none were counted); the
        counts restart."""
        rate = self.cost_steps / self.steps if self.steps else 0.0
        self.cost_steps, self.steps = 0.0, 0
        return rate

    def update_multiplier(self, rate: float) -> float:
        """The dual ascent step on a measured rate of unsafe steps; returns the new lam."""
        r = _finite("rate", rate)
        self.multiplier = float(
            np.clip(self.multiplier + self.multiplier_lr * (r - self.budget), 0.0,
                    self.max_multiplier)
        )  # fmt: skip
        return self.multiplier


def constraint_from_spec(
    spec: Mapping[str, Any] | None, num_envs: int, control_period: float
) -> HuntingConstraint | None:
    """A :class:`HuntingConstraint` from a configuration table (``budget`` required; the other
    constructor keywords optional; None: no constraint). Unknown keys raise ValueError."""
    if spec is None:
        return None
    allowed = ("budget", "multiplier_lr", "initial_multiplier", "max_multiplier",
               "amplitude_m", "band_hz", "window_s", "start_timesteps")  # fmt: skip
    table = _checked_table("hunting_constraint", spec, allowed, required=("budget",))
    return HuntingConstraint(num_envs, control_period, **table)


def _checked_table(
    name: str, spec: Any, allowed: Sequence[str], required: Sequence[str] = ()
) -> dict[str, Any]:
    """spec as a dict, after checking it is a table of allowed keys with the required ones;
    ValueError naming the setting, the keys at fault and the allowed ones otherwise."""
    if not isinstance(spec, Mapping):
        raise ValueError(f"{name} = {spec!r} must be a table or None")
    bad = sorted(set(spec) - set(allowed))
    missing = [k for k in required if k not in spec]
    if bad or missing:
        raise ValueError(
            f"{name} = {dict(spec)!r}: "
            + "; ".join(
                ([f"needs {', '.join(repr(k) for k in missing)}"] if missing else [])
                + ([f"unknown key(s) {bad}"] if bad else [])
            )
            + f"; allowed {list(allowed)}"
        )
    return dict(spec)


def _finite(name: str, v: Any) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {v!r} must be a finite number") from None
    if isinstance(v, bool) or not math.isfinite(x):
        raise ValueError(f"{name} = {v!r} must be a finite number")
    return x


#: Envelope amplitude [m] at which the supervisor starts to release the coupling: half the
#: evaluation's hunting amplitude (3 mm), above the ~1 mm that track irregularity drives.
SUPERVISOR_ONSET_M = 0.0015
#: Envelope amplitude [m] at which the command is fully the fallback: below the evaluation's
#: 3 mm, so a released oscillation decays before it counts as hunting.
SUPERVISOR_FULL_M = 0.0025


class StabilitySupervisor:
    """On-board instability monitor with a fallback to the passive coupling.

    For each env and bogie, a = the larger amplitude envelope of its two wheelsets' lateral
    displacement band-passed to the hunting band (:class:`LateralMotionFilter`, causal). Each
    normal-force command N of that bogie's actuators becomes

        N' = (1 - c) N + c min(N, N_fallback),  c = clip((a - onset) / (full - onset), 0, 1)

    so a sustained oscillation releases a stiff coupling towards the passive design point
    (``fallback_force``, by default ``ActuatorParams.passive_normal_force``), and commands at
    or below the fallback pass unchanged. It is how a semi-active running gear is made safe: a
    bogie instability monitor (lateral motion in the hunting band, EN 14363 / TSI LOC&PAS
    4.2.3.4.1) with a fail-safe to passive operation, here acting continuously.

    Args:
        num_envs: cars supervised side by side (>= 1).
        control_period: the environment's control period [s] (> 0).
        max_normal_force: N_max of the actions' map N = (a + 1) / 2 * N_max [N] (> 0).
        n_actions: actuators per car: 4 (per wheelset), 2 (per bogie) or 1 (per car).
        fallback_force: the force commands are released to [N] (0 <= it <= N_max).
        onset_m, full_m: envelope amplitudes [m] where the release starts and is complete
            (0 < onset < full).
        band_hz, window_s: the monitor's pass band [Hz] and averaging time [s].
        y_index, y_scale: where the four wheelsets' lateral displacements are in an
            observation and their scale [m per unit], needed by :meth:`observe_observation`
            (``agents.policies.supervisor_for`` reads them from the observation elements).
    """

    def __init__(
        self,
        num_envs: int,
        control_period: float,
        max_normal_force: float,
        n_actions: int = 4,
        fallback_force: float | None = None,
        onset_m: float = SUPERVISOR_ONSET_M,
        full_m: float = SUPERVISOR_FULL_M,
        band_hz: tuple[float, float] = MOTION_BAND_HZ,
        window_s: float = MOTION_WINDOW_S,
        y_index: Sequence[int] | None = None,
        y_scale: float | None = None,
    ) -> None:
        from fcirw_gym.params import ActuatorParams

        nmax = float(max_normal_force)
        if not (math.isfinite(nmax) and nmax > 0.0):
            raise ValueError(f"max_normal_force = {max_normal_force!r} must be finite and > 0 (N)")
        if isinstance(n_actions, bool) or n_actions not in (1, 2, 4):
            raise ValueError(f"n_actions = {n_actions!r} must be 1, 2 or 4")
        fb = ActuatorParams().passive_normal_force if fallback_force is None else fallback_force
        fb = float(fb)
        if not (math.isfinite(fb) and 0.0 <= fb <= nmax):
            raise ValueError(
                f"fallback_force = {fallback_force!r} must be finite and in [0, {nmax:g}] N"
            )
        on, full = float(onset_m), float(full_m)
        if not (math.isfinite(on) and math.isfinite(full) and 0.0 < on < full):
            raise ValueError(
                f"onset_m = {onset_m!r}, full_m = {full_m!r} must be finite with "
                "0 < onset_m < full_m (m)"
            )
        # the filter's envelopes only: its penalty (weight 0, any limit) is never used here
        self.filter = LateralMotionFilter(num_envs, control_period, 0.0, band_hz, 1e-3, window_s)
        self.num_envs = self.filter.num_envs
        self.max_normal_force, self.n_actions, self.fallback_force = nmax, int(n_actions), fb
        self.onset_m, self.full_m = on, full
        self.release = np.zeros((self.num_envs, self.n_actions))
        self.y_index = None if y_index is None else np.asarray(y_index, dtype=np.intp).reshape(4)
        self.y_scale = None if y_scale is None else float(y_scale)

    def settings(self) -> dict[str, Any]:
        """The constructor's settings (JSON-able), num_envs and the action map left out."""
        f = self.filter
        return {
            "fallback_force": self.fallback_force,
            "onset_m": self.onset_m,
            "full_m": self.full_m,
            "band_hz": list(f.band_hz),
            "window_s": f.window_s,
        }

    def clear(self, idx: Any = slice(None)) -> None:
        """Forget the history of env(s) idx (a new episode starts from rest)."""
        self.filter.clear(idx)
        self.release[idx, :] = 0.0

    def observe(self, y_rel: np.ndarray) -> np.ndarray:
        """Feed one control step's wheelset displacements (num_envs, 4) [m]; returns the
        release c per actuator (num_envs, n_actions), 0 (none) to 1 (full fallback)."""
        amp = self.filter.update(y_rel)
        bogie = np.stack([amp[:, 0:2].max(axis=1), amp[:, 2:4].max(axis=1)], axis=1)
        if self.n_actions == 4:
            a = np.repeat(bogie, 2, axis=1)
        elif self.n_actions == 2:
            a = bogie
        else:
            a = bogie.max(axis=1, keepdims=True)
        self.release = np.clip((a - self.onset_m) / (self.full_m - self.onset_m), 0.0, 1.0)
        return self.release

    def observe_observation(self, observation: np.ndarray) -> np.ndarray:
        """:meth:`observe` on the displacements read from observations (num_envs, n_obs)."""
        if self.y_index is None or self.y_scale is None:
            raise ValueError(
                "observe_observation needs y_index and y_scale (the observation layout); "
                "build the supervisor with agents.policies.supervisor_for"
            )
        obs = np.asarray(observation, dtype=np.float64).reshape(self.num_envs, -1)
        return self.observe(obs[:, self.y_index] * self.y_scale)

    def limit(self, actions: np.ndarray) -> np.ndarray:
        """The supervised actions (num_envs, n_actions), float32, for the last observed step."""
        a = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, self.n_actions)
        n = action_to_force(a, self.max_normal_force)
        c = self.release
        return force_to_action((1.0 - c) * n + c * np.minimum(n, self.fallback_force),
                               self.max_normal_force)  # fmt: skip

    def supervise(self, observation: np.ndarray, action: np.ndarray) -> np.ndarray:
        """One car (num_envs 1): observe ``observation`` (n_obs,), then the supervised
        ``action`` (n_actions,) chosen on it."""
        obs = np.asarray(observation)
        if obs.ndim != 1 or self.num_envs != 1:
            raise ValueError(
                f"supervise acts on one car at a time: observation shape {obs.shape}, "
                f"num_envs {self.num_envs}"
            )
        self.observe_observation(obs[None])
        return self.limit(np.asarray(action)[None])[0]


def supervisor_from_spec(
    spec: Mapping[str, Any] | None,
    num_envs: int,
    control_period: float,
    max_normal_force: float,
    n_actions: int,
    y_index: Sequence[int] | None = None,
    y_scale: float | None = None,
) -> StabilitySupervisor | None:
    """A :class:`StabilitySupervisor` from a configuration table ``{fallback_force, onset_m,
    full_m, band_hz, window_s}`` (every key optional; {} gives the defaults; None: no
    supervisor). Unknown keys raise ValueError naming them."""
    if spec is None:
        return None
    allowed = ("fallback_force", "onset_m", "full_m", "band_hz", "window_s")
    table = _checked_table("stability_supervisor", spec, allowed)
    return StabilitySupervisor(
        num_envs, control_period, max_normal_force, n_actions, y_index=y_index, y_scale=y_scale,
        **table,
    )  # fmt: skip


def check_positive_int(name: str, v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
        raise ValueError(f"{name} = {v!r} must be an int >= 1")
    return int(v)
