"""Scenario files: NeuroNCAP-style safety-critical scenarios on the synthetic world's roads.

A scenario file is JSON: {"scenarios": [entry, ...]}, each entry
    name         unique name
    type         "stationary" | "frontal" | "side"
    location     a synthetic map (rctad.synth.world.LOCATIONS); world_seed (default 0) as `rctad synth --seed`
    lane         "auto" (default) or a lane index of that map (roads.py says which lanes fit)
    ego_speed    m/s at the start (default 8)
    duration     s simulated (default 8; NeuroNCAP's scenarios run 8 s after priming)
    time_to_collision  s after the start at which the unreacting ego would hit the actor (default 4:
                 NeuroNCAP measures its reference speed 4 s into the scenario)
    actor        {"cls": a detection class (default "car"), "speed": m/s (moving types), "lateral": m
                 left of the ego's lane centre (default 0), "yaw": rad added to its heading (default 0)}
    jitter       {"longitudinal": m, "lateral": m}: uniform +- shifts of the actor per seed (NeuroNCAP's
                 random permutations)
    seeds        how many seeded permutations (default 5)
The actor's placement: stationary, standing in the ego's lane so that the ego's front bumper reaches its
rear at time_to_collision at constant speed; frontal, driving against the ego in the ego's lane, front
bumpers meeting then; side, crossing from the right on the next intersection's cross road, both box
centres on the crossing point then. `neuroncap.json` beside this module is the shipped set; a user
file is any path ending in .json. Every actor pose must lie on the map's drivable area and inside its
extent, else the file is refused (UserError).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rctad.errors import UserError

TYPES = ("stationary", "frontal", "side")
BUILTIN = {"neuroncap": Path(__file__).with_name("neuroncap.json")}
_ACTOR_KEYS = {"cls", "speed", "lateral", "yaw"}
_KEYS = {"name", "type", "location", "world_seed", "lane", "ego_speed", "duration", "time_to_collision",
         "actor", "jitter", "seeds"}


@dataclass(frozen=True)
class ScenarioSpec:
    name: str
    type: str
    location: str
    world_seed: int = 0
    lane: int | None = None
    ego_speed: float = 8.0
    duration: float = 8.0
    time_to_collision: float = 4.0
    actor: dict = field(default_factory=dict)
    jitter: dict = field(default_factory=dict)
    seeds: int = 5


def load_scenarios(source: str) -> list[ScenarioSpec]:
    """A shipped set's name ("neuroncap") or a .json path -> its validated entries (UserError if bad)."""
    path = BUILTIN.get(source)
    if path is None:
        path = Path(source)
        if path.suffix != ".json" or not path.is_file():
            raise UserError(f"unknown scenario set '{source}'; use {', '.join(BUILTIN)} or a .json scenario file")
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise UserError(f"scenario file '{path}' is not readable JSON: {err}") from None
    if not isinstance(data, dict) or not isinstance(data.get("scenarios"), list) or not data["scenarios"]:
        raise UserError(f"scenario file '{path}' needs a non-empty list \"scenarios\"")
    specs = [_spec(e, i) for i, e in enumerate(data["scenarios"])]
    names = [s.name for s in specs]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise UserError(f"scenario file '{path}' names {dup[0]} twice")
    return specs


def select(specs: list[ScenarioSpec], names: str | None) -> list[ScenarioSpec]:
    """Keep the entries whose name or type is in the comma list `names` (None: all)."""
    if not names:
        return specs
    want = [n.strip() for n in names.split(",") if n.strip()]
    known = {s.name for s in specs} | {s.type for s in specs}
    bad = [n for n in want if n not in known]
    if bad:
        raise UserError(f"unknown scenario '{bad[0]}'; the file has {', '.join(sorted(known))}")
    return [s for s in specs if s.name in want or s.type in want]


def _spec(entry, i: int) -> ScenarioSpec:
    from rctad.config import DETECTION_CLASSES
    from rctad.synth.world import LOCATIONS
    where = f"scenario {i}"
    if not isinstance(entry, dict):
        raise UserError(f"{where} is not an object")
    extra = set(entry) - _KEYS
    if extra:
        raise UserError(f"{where}: unknown key '{sorted(extra)[0]}' (known: {', '.join(sorted(_KEYS))})")
    name = str(entry.get("name", ""))
    where = f"scenario '{name}'" if name else where
    if not name:
        raise UserError(f"{where} has no name")
    if entry.get("type") not in TYPES:
        raise UserError(f"{where}: unknown scenario type '{entry.get('type')}' (known: {', '.join(TYPES)})")
    if entry.get("location") not in LOCATIONS:
        raise UserError(f"{where}: unknown location '{entry.get('location')}' (known: {', '.join(LOCATIONS)})")
    actor = dict(entry.get("actor", {}))
    if set(actor) - _ACTOR_KEYS:
        raise UserError(f"{where}: unknown actor key '{sorted(set(actor) - _ACTOR_KEYS)[0]}'")
    if actor.setdefault("cls", "car") not in DETECTION_CLASSES:
        raise UserError(f"{where}: unknown actor class '{actor['cls']}'")
    lane = entry.get("lane", "auto")
    spec = ScenarioSpec(name, entry["type"], entry["location"], int(entry.get("world_seed", 0)),
                        None if lane == "auto" else _int(lane, where, "lane"),
                        _num(entry, "ego_speed", 8.0, where, 0.0, 30.0), _num(entry, "duration", 8.0, where, 1.0, 60.0),
                        _num(entry, "time_to_collision", 4.0, where, 1.5, 30.0), actor,
                        {k: float(v) for k, v in dict(entry.get("jitter", {})).items()},
                        _int(entry.get("seeds", 5), where, "seeds"))
    if spec.seeds < 1 or spec.ego_speed <= 0:
        raise UserError(f"{where}: seeds must be >= 1 and ego_speed > 0")
    if spec.type != "stationary" and float(actor.get("speed", 0.0)) <= 0:
        raise UserError(f"{where}: a {spec.type} actor needs a speed > 0 (m/s)")
    return spec


def _num(entry: dict, key: str, default: float, where: str, lo: float, hi: float) -> float:
    try:
        v = float(entry.get(key, default))
    except (TypeError, ValueError):
        raise UserError(f"{where}: {key} must be a number") from None
    if not lo <= v <= hi:
        raise UserError(f"{where}: {key} must be in [{lo}, {hi}], got {v}")
    return v


def _int(v, where: str, key: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        alt = ' or "auto"' if key == "lane" else ""
        raise UserError(f"{where}: {key} must be an integer{alt}, got {v!r}")
    return v


def jitter_draw(spec: ScenarioSpec, seed: int) -> tuple[float, float]:
    """(longitudinal, lateral) shift of the actor for permutation `seed` (uniform, NeuroNCAP style)."""
    rng = np.random.default_rng([seed, *spec.name.encode()])
    lon, lat = spec.jitter.get("longitudinal", 0.0), spec.jitter.get("lateral", 0.0)
    return float(rng.uniform(-lon, lon)), float(rng.uniform(-lat, lat))
