"""Scenarios: the track, speed, friction and duration of one episode.

A :class:`Scenario` is plain data (JSON/TOML-able). Sections use the format of
:func:`fcirw_gym.sim.track.section_to_dict` (``{"type": "curve", "radius_m": 3000.0, ...}``) and
the irregularity that of :meth:`fcirw_gym.sim.irregularity.Irregularity.to_dict`.

Named scenarios (:data:`SCENARIO_NAMES`) ship as files in ``fcirw_gym/scenarios/*.json``.
:func:`random_scenario` draws a random line from a seed split: ``"train"`` uses scenario seeds
``[0, 1_000_000)``, ``"test"`` (held out) ``[1_000_000, 2_000_000)``. Every random scenario is a
deterministic function of its seed (:func:`scenario_from_seed`), so the two splits never share
a track.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

try:  # Python 3.11+
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser from PyPI
    import tomli as tomllib

from fcirw_gym.sim.irregularity import Irregularity
from fcirw_gym.sim.track import (
    Track,
    build_track,
    equilibrium_cant_mm,
    section_from_dict,
    section_to_dict,
)

SCENARIO_DIR = Path(__file__).resolve().parent.parent / "scenarios"
SCENARIO_NAMES = (
    "paper_reset",
    "paper_critical_speed",
    "paper_curving",
    "straight_hunting",
    "mixed_line",
)
#: Disjoint scenario-seed ranges [start, stop) of the random splits.
SPLITS: dict[str, tuple[int, int]] = {"train": (0, 1_000_000), "test": (1_000_000, 2_000_000)}

# Limits of the random generator (documented in docs/env.md).
RANDOM_RADIUS_M = (400.0, 10000.0)
RANDOM_SPEED_KMH = (80.0, 350.0)  # speed cap 350 km/h: above the paper's rigid critical speed
MAX_CANT_DEFICIENCY_MM = 150.0  # EN 13803 order of magnitude for high-speed lines
MAX_CANT_MM = 180.0  # EN 13803 normal limit on ballasted track
MAX_CANT_RATE_MMS = 50.0  # cant change per second of running on transitions
RANDOM_FRICTION = (0.2, 0.4)
RANDOM_DURATION_S = 15.0


def _field_error(name: str, value: Any, why: str) -> ValueError:
    return ValueError(f"Scenario.{name} = {value!r} is not allowed: {why}")


def _number(name: str, value: Any, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise _field_error(name, value, "must be a number")
    v = float(value)
    if not (math.isfinite(v) and lo <= v <= hi):
        raise _field_error(name, value, f"must be finite and in [{lo}, {hi}]")
    return v


@dataclass(frozen=True)
class Scenario:
    """One episode's line and running conditions.

    name: label. sections: track sections as dicts (``sim.track.section_to_dict`` format).
    speed_kmh: constant running speed [km/h]. irregularity: ``Irregularity.to_dict`` dict
    (spectrum, seed, amplitude_scale, start_m, end_m, ...) or None for smooth track.
    friction_coefficient: wheel-rail friction [-]. conicity: conical-profile conicity [-] (None:
    the environment's default; ignored by real profiles). profile: "conical", "s1002" or None
    (the environment's choice). duration_s: longest episode [s]; the episode also ends when the
    leading wheelset reaches the end of the sections.
    """

    name: str
    sections: tuple[dict[str, Any], ...]
    speed_kmh: float
    irregularity: dict[str, Any] | None = None
    friction_coefficient: float = 0.3
    conicity: float | None = None
    profile: str | None = None
    duration_s: float = 15.0
    description: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise _field_error("name", self.name, "must be a non-empty string")
        if isinstance(self.sections, (str, bytes)) or not isinstance(self.sections, (list, tuple)):
            raise _field_error("sections", self.sections, "must be a list of section dicts")
        secs = []
        for i, s in enumerate(self.sections):
            if not isinstance(s, Mapping):
                raise _field_error(f"sections[{i}]", s, "must be a dict with a 'type' key")
            try:
                secs.append(section_to_dict(section_from_dict(dict(s))))
            except (ValueError, TypeError) as e:
                raise ValueError(f"Scenario.sections[{i}]: {e}") from e
        if not secs:
            raise _field_error("sections", self.sections, "needs at least one section")
        object.__setattr__(self, "sections", tuple(secs))
        object.__setattr__(self, "speed_kmh", _number("speed_kmh", self.speed_kmh, 10.0, 600.0))
        object.__setattr__(
            self,
            "friction_coefficient",
            _number("friction_coefficient", self.friction_coefficient, 0.01, 1.0),
        )
        if self.conicity is not None:
            object.__setattr__(self, "conicity", _number("conicity", self.conicity, 0.001, 1.0))
        if self.profile is not None and self.profile not in ("conical", "s1002"):
            raise _field_error("profile", self.profile, 'must be "conical", "s1002" or null')
        object.__setattr__(self, "duration_s", _number("duration_s", self.duration_s, 0.01, 3600.0))
        if self.irregularity is not None:
            if not isinstance(self.irregularity, Mapping):
                raise _field_error("irregularity", self.irregularity, "must be a dict or null")
            try:
                irr = Irregularity.from_dict(dict(self.irregularity)).to_dict()
            except (ValueError, TypeError) as e:
                raise ValueError(f"Scenario.irregularity: {e}") from e
            object.__setattr__(self, "irregularity", irr)
        # Validate the section order now, not at the first reset.
        try:
            from fcirw_gym.sim.track import validate_sections

            validate_sections([section_from_dict(s) for s in secs])
        except ValueError as e:
            raise ValueError(f"Scenario.sections: {e}") from e

    # -- derived ---------------------------------------------------------------------------
    @property
    def speed(self) -> float:
        """Running speed [m/s]."""
        return self.speed_kmh / 3.6

    @property
    def length_m(self) -> float:
        """Length of the sections [m]."""
        return float(sum(s["length_m"] for s in self.sections))

    def build_track(self) -> Track:
        """The sampled track (ds 0.1 m, 20 m straight lead-in, 50 m lead-out)."""
        irr = None if self.irregularity is None else Irregularity.from_dict(self.irregularity)
        return build_track([section_from_dict(s) for s in self.sections], irr)

    def replace(self, **changes: Any) -> Scenario:
        """A copy with some fields changed; unknown names raise ValueError."""
        names = {f.name for f in dataclasses.fields(self)}
        bad = sorted(set(changes) - names)
        if bad:
            raise ValueError(f"unknown Scenario field(s) {bad}; valid: {sorted(names)}")
        return dataclasses.replace(self, **changes)

    # -- serialisation -----------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict that :meth:`from_dict` rebuilds."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["sections"] = [dict(s) for s in self.sections]
        d["irregularity"] = None if self.irregularity is None else dict(self.irregularity)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Scenario:
        """Build from a dict; unknown or missing keys raise ValueError naming them."""
        if not isinstance(d, Mapping):
            raise ValueError(f"a scenario must be a mapping, got {type(d).__name__}")
        names = [f.name for f in dataclasses.fields(cls)]
        extra = sorted(set(d) - set(names))
        if extra:
            raise ValueError(f"Scenario: unknown field(s) {extra}; valid: {names}")
        missing = [n for n in ("name", "sections", "speed_kmh") if n not in d]
        if missing:
            raise ValueError(f"Scenario: missing required field(s) {missing}")
        kw = dict(d)
        kw["sections"] = (
            tuple(kw["sections"]) if isinstance(kw["sections"], list) else kw["sections"]
        )
        return cls(**kw)

    def to_json(self, path: str | Path) -> Path:
        path = Path(path)
        path.write_text(json.dumps(self.to_dict(), indent=2) + "\n")
        return path


def load_scenario(path: str | Path) -> Scenario:
    """Read a scenario from a ``.json`` or ``.toml`` file (same fields as :meth:`Scenario.to_dict`;
    TOML has no null: leave optional fields out). Errors name the file and the bad field."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"scenario file {str(path)!r} does not exist")
    suffix = path.suffix.lower()
    try:
        if suffix == ".json":
            data = json.loads(path.read_text())
        elif suffix == ".toml":
            data = tomllib.loads(path.read_text())
        else:
            raise ValueError(f"scenario file {str(path)!r}: suffix must be .json or .toml")
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as e:
        raise ValueError(f"scenario file {str(path)!r} is not valid {suffix[1:]}: {e}") from e
    try:
        return Scenario.from_dict(data)
    except (ValueError, TypeError) as e:
        raise ValueError(f"scenario file {str(path)!r}: {e}") from e


# ---------------------------------------------------------------------------------------------
# Named scenarios
# ---------------------------------------------------------------------------------------------
def _s(length: float) -> dict[str, Any]:
    return {"type": "straight", "length_m": length}


def _t(length: float) -> dict[str, Any]:
    return {"type": "transition", "length_m": length}


def _c(radius: float, length: float, cant: float = 0.0, direction: str = "left") -> dict[str, Any]:
    return {
        "type": "curve",
        "radius_m": radius,
        "length_m": length,
        "cant_mm": cant,
        "direction": direction,
    }


def _irr(seed: int, start: float = 0.0, end: float | None = None, scale: float = 1.0) -> dict:
    return Irregularity(
        "german_high_speed_low", seed=seed, amplitude_scale=scale, start_m=start, end_m=end
    ).to_dict()


def builtin_scenarios() -> dict[str, Scenario]:
    """The named scenarios as objects (the same content as the shipped JSON files)."""
    return {
        "paper_reset": Scenario(
            name="paper_reset",
            description="Paper 4.1: R 400 m arc without cant at 60 km/h, then straight track; "
            "the wheelsets should return to the track centre.",
            sections=(_s(20.0), _c(400.0, 100.0), _s(300.0)),
            speed_kmh=60.0,
            duration_s=20.0,
        ),
        "paper_critical_speed": Scenario(
            name="paper_critical_speed",
            description="Paper 4.2: straight track with irregularity from 30 m to 100 m, then "
            "smooth track, at constant speed (the paper decelerates; the environment keeps "
            "the speed constant so the controller faces one operating point).",
            sections=(_s(1800.0),),
            speed_kmh=400.0,
            irregularity=_irr(seed=1, start=30.0, end=100.0),
            duration_s=15.0,
        ),
        "paper_curving": Scenario(
            name="paper_curving",
            description="Paper 4.3 / Table 2: 290 km/h, R 3000 m, 300 m transitions, 200 m arc, "
            "270 mm cant (61 mm cant deficiency).",
            sections=(_s(100.0), _t(300.0), _c(3000.0, 200.0, 270.0), _t(300.0), _s(200.0)),
            speed_kmh=290.0,
            duration_s=14.0,
        ),
        "straight_hunting": Scenario(
            name="straight_hunting",
            description="Straight track with the low-interference irregularity throughout at "
            "300 km/h (change speed_kmh to move the operating point).",
            sections=(_s(1500.0),),
            speed_kmh=300.0,
            irregularity=_irr(seed=2),
            duration_s=15.0,
        ),
        "mixed_line": Scenario(
            name="mixed_line",
            description="Straights and two curves (R 2500 m left, R 5000 m right) with "
            "irregularity at 230 km/h.",
            sections=(
                _s(150.0),
                _t(200.0),
                _c(2500.0, 300.0, 120.0),
                _t(200.0),
                _s(100.0),
                _t(150.0),
                _c(5000.0, 250.0, 60.0, "right"),
                _t(150.0),
                _s(200.0),
            ),
            speed_kmh=230.0,
            irregularity=_irr(seed=3),
            duration_s=20.0,
        ),
    }


def get_scenario(name: str) -> Scenario:
    """A named scenario, read from its shipped JSON file (ValueError lists the valid names)."""
    if name not in SCENARIO_NAMES:
        raise ValueError(
            f"unknown scenario {name!r}; valid: {list(SCENARIO_NAMES)}, 'random', or a path to "
            "a .json/.toml scenario file"
        )
    path = SCENARIO_DIR / f"{name}.json"
    if path.is_file():
        return load_scenario(path)
    return builtin_scenarios()[name]  # the files are missing only in a broken install


def write_builtin_scenarios(directory: str | Path = SCENARIO_DIR) -> list[Path]:
    """(Re)write the named scenarios' JSON files (a maintenance helper)."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    return [sc.to_json(d / f"{name}.json") for name, sc in builtin_scenarios().items()]


# ---------------------------------------------------------------------------------------------
# Random lines
# ---------------------------------------------------------------------------------------------
def _round10(x: float) -> float:
    # Section lengths on multiples of 10 m keep every boundary on the track grid (ds 0.1 m).
    return float(max(10.0, 10.0 * round(x / 10.0)))


def transition_length_m(speed_mps: float, cant_mm: float) -> float:
    """A random line's transition [m] into or out of a curve of cant cant_mm [mm] run at
    speed_mps [m/s]: long enough for a cant rate of at most MAX_CANT_RATE_MMS, at least 40 m, on
    a multiple of 10 m (increasing in both arguments)."""
    return _round10(max(40.0, speed_mps * cant_mm / MAX_CANT_RATE_MMS))


def scenario_from_seed(
    seed: int,
    duration_s: float = RANDOM_DURATION_S,
    conicity_range: tuple[float, float] | None = None,
) -> Scenario:
    """The random line of one scenario seed (deterministic).

    Speed uniform in RANDOM_SPEED_KMH; then zero to two curves of radius log-uniform in
    [max(400 m, R_min(V)), 10000 m] where R_min keeps the cant deficiency <= 150 mm with the
    cant <= 180 mm; cant = equilibrium cant minus a deficiency uniform in [0, 150] mm, clipped to
    [0, 180] mm (so never excess cant); transitions long enough for <= 50 mm/s cant rate (>= 40
    m); arcs 100..400 m; random direction. German high-speed low-interference irregularity
    with amplitude scale 0.5..1.5 over the whole line; wheel-rail friction 0.2..0.4; conicity
    uniform in conicity_range when given (conical profile only).
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed = {seed!r} is not allowed: must be a non-negative int")
    rng = np.random.default_rng([int(seed), 0x5CE4])
    v_kmh = float(rng.uniform(*RANDOM_SPEED_KMH))
    v = v_kmh / 3.6
    need = v * duration_s + 30.0  # leading wheelset is ~8 m ahead of the car centre
    r_min = max(RANDOM_RADIUS_M[0], 11.8 * v_kmh**2 / (MAX_CANT_MM + MAX_CANT_DEFICIENCY_MM))
    n_curves = int(rng.choice([0, 1, 1, 2])) if r_min < RANDOM_RADIUS_M[1] else 0
    sections: list[dict[str, Any]] = [_s(_round10(rng.uniform(0.05, 0.25) * need))]
    length = sections[0]["length_m"]
    for _ in range(n_curves):
        if length >= need:
            break
        radius = float(np.exp(rng.uniform(np.log(r_min), np.log(RANDOM_RADIUS_M[1]))))
        radius = float(round(radius, -1))
        deficiency = rng.uniform(0.0, MAX_CANT_DEFICIENCY_MM)
        cant = float(np.clip(equilibrium_cant_mm(v, radius) - deficiency, 0.0, MAX_CANT_MM))
        cant = float(round(cant))
        trans = transition_length_m(v, cant)
        arc = _round10(rng.uniform(100.0, 400.0))
        direction = "left" if rng.random() < 0.5 else "right"
        sections += [_t(trans), _c(radius, arc, cant, direction), _t(trans)]
        straight = _round10(rng.uniform(0.1, 0.3) * need)
        sections.append(_s(straight))
        length += 2 * trans + arc + straight
    if length < need:
        sections.append(_s(_round10(need - length + 10.0)))
    # Merge consecutive straights (the generator can append one after another).
    merged: list[dict[str, Any]] = []
    for s in sections:
        if merged and s["type"] == "straight" and merged[-1]["type"] == "straight":
            merged[-1] = _s(merged[-1]["length_m"] + s["length_m"])
        else:
            merged.append(s)
    conicity = None
    if conicity_range is not None:
        conicity = float(round(rng.uniform(*conicity_range), 3))
    return Scenario(
        name=f"random_{int(seed)}",
        sections=tuple(merged),
        speed_kmh=round(v_kmh, 1),
        irregularity=_irr(seed=int(seed), scale=float(round(rng.uniform(0.5, 1.5), 3))),
        friction_coefficient=float(round(rng.uniform(*RANDOM_FRICTION), 3)),
        conicity=conicity,
        duration_s=float(duration_s),
        description=f"random line, scenario seed {int(seed)}",
    )


def random_scenario(
    rng: np.random.Generator,
    split: str = "train",
    duration_s: float = RANDOM_DURATION_S,
    conicity_range: tuple[float, float] | None = None,
) -> Scenario:
    """Draw a scenario seed from the split's range with rng and return its line
    (:func:`scenario_from_seed`). split: "train" or "test" (held out, disjoint seeds)."""
    if split not in SPLITS:
        raise ValueError(f"split = {split!r} is not allowed; valid: {sorted(SPLITS)}")
    lo, hi = SPLITS[split]
    seed = int(rng.integers(lo, hi))
    return scenario_from_seed(seed, duration_s=duration_s, conicity_range=conicity_range)


def split_of_seed(seed: int) -> str:
    """The split a scenario seed belongs to."""
    for name, (lo, hi) in SPLITS.items():
        if lo <= seed < hi:
            return name
    raise ValueError(f"seed {seed} is in no split; splits: {SPLITS}")


__all__ = [
    "SCENARIO_DIR",
    "SCENARIO_NAMES",
    "SPLITS",
    "Scenario",
    "builtin_scenarios",
    "get_scenario",
    "load_scenario",
    "random_scenario",
    "scenario_from_seed",
    "split_of_seed",
    "write_builtin_scenarios",
]
