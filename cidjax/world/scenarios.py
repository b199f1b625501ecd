"""Scenarios as data: YAML files under `configs/scenarios/`, sampled on the host.

A scenario is a recipe for `ScenarioParams`; an episode is fully determined by
(scenario name, seed): `sample_scenario(name, seed)` draws every random choice from a
NumPy generator seeded by (seed, name), and the same seed keys the episode
(`episode_key(seed)`). All scenarios fill the same static `config.max_vehicles` slots,
so suites of different scenarios stack and batch.

Three kinds of file (`kind:` key):

- `fixed` (default): a road, an ego and a list of vehicles whose fields are values;
- `mixture`: picks one of `of:` per episode and jitters positions, speeds, intensities;
- `traffic`: random normal traffic (`count`, placement window, speeds, spacing) on a
  road picked from `roads:`.

A value is a number, `{uniform: [lo, hi]}`, `{choice: [a, b, ...]}` or
`{randint: [lo, hi]}` (inclusive). Unknown keys, bad values, negative speeds, vehicles
that overlap at the start or sit where no lane exists are `ValueError`s naming the field.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import zlib
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import yaml

from cidjax import road as rd
from cidjax.errors import UserError, UserFileNotFoundError
from cidjax.types import Style
from cidjax.world.config import WorldConfig, default_world_config
from cidjax.world.types import ScenarioParams

SCENARIO_DIR = Path(__file__).resolve().parent.parent / "configs" / "scenarios"
"""Where the shipped scenario files live (`cidjax/configs` links to `configs/`)."""

DEFAULT_LENGTH, DEFAULT_WIDTH = 4.5, 1.8
"""m: vehicle body unless a scenario says otherwise."""

_ROAD_KEYS = {
    "num_lanes",
    "lane_width",
    "length",
    "speed_limit",
    "lane_start_x",
    "lane_end_x",
    "goal_x",
    "dest_lane",
}
_EGO_KEYS = {"x", "lane", "speed", "y_offset"}
_VEHICLE_KEYS = {
    "style",
    "lane",
    "x",
    "speed",
    "desired_speed",
    "intensity",
    "style_after",
    "switch_time_s",
    "y_offset",
    "length",
    "width",
    "keeps_lane",
}
_COMMON_KEYS = {"name", "description", "kind"}
_KIND_KEYS = {
    "fixed": {"road", "ego", "vehicles"},
    "mixture": {"of", "jitter"},
    "traffic": {"roads", "ego", "traffic"},
}
_JITTER_KEYS = {"x", "speed", "intensity"}
_TRAFFIC_KEYS = {"count", "x", "speed_factor", "min_spacing", "styles"}


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A loaded scenario file: `name`, one-line `description`, `kind`, and its `spec`."""

    name: str
    description: str
    kind: str
    spec: dict


def _check_flag(value: Any, where: str) -> None:
    if not isinstance(value, bool):
        raise UserError(f"{where} must be true or false, got {value!r}")


def _check_keys(data: Any, allowed: set[str], where: str, required: set[str] = frozenset()):
    if not isinstance(data, dict):
        raise UserError(f"{where} must be a mapping, got {type(data).__name__}")
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise UserError(f"unknown key(s) {unknown} in {where}; allowed: {sorted(allowed)}")
    missing = sorted(set(required) - set(data))
    if missing:
        raise UserError(f"missing key(s) {missing} in {where}")


def _validate_value(value: Any, where: str) -> None:
    if isinstance(value, bool):
        raise UserError(f"{where} must be a number or a sampler, got {value!r}")
    if isinstance(value, int | float):
        return
    if isinstance(value, dict) and len(value) == 1:
        ((op, arg),) = value.items()
        if op in ("uniform", "randint"):
            if not (isinstance(arg, list) and len(arg) == 2 and arg[0] <= arg[1]):
                raise UserError(f"{where}.{op} must be [lo, hi] with lo <= hi, got {arg!r}")
            return
        if op == "choice":
            if not (isinstance(arg, list) and arg):
                raise UserError(f"{where}.choice must be a non-empty list, got {arg!r}")
            return
    raise UserError(
        f"{where} must be a number, {{uniform: [lo, hi]}}, {{randint: [lo, hi]}} or "
        f"{{choice: [...]}}, got {value!r}"
    )


def _draw(value: Any, rng: np.random.Generator):
    """Resolve a value (number or sampler) with `rng`."""
    if isinstance(value, dict):
        ((op, arg),) = value.items()
        if op == "uniform":
            return float(rng.uniform(arg[0], arg[1]))
        if op == "randint":
            return int(rng.integers(arg[0], arg[1] + 1))
        return arg[int(rng.integers(len(arg)))]
    return value


def _style_code(value: Any, where: str) -> int:
    if isinstance(value, str) and value.upper() in Style.__members__:
        return int(Style[value.upper()])
    raise UserError(f"{where} must be one of {list(Style.__members__)}, got {value!r}")


def _validate_road_spec(spec: Any, where: str) -> None:
    _check_keys(spec, _ROAD_KEYS, where, required={"num_lanes"})
    for key, value in spec.items():
        if key in ("lane_start_x", "lane_end_x"):
            if not isinstance(value, list):
                raise UserError(f"{where}.{key} must be a list of numbers, got {value!r}")
        else:
            _validate_value(value, f"{where}.{key}")


def _validate(scenario: Scenario) -> None:
    spec, name = scenario.spec, scenario.name
    _check_keys(
        spec,
        _COMMON_KEYS | _KIND_KEYS[scenario.kind],
        f"scenario '{name}'",
        required=_KIND_KEYS[scenario.kind] - {"jitter"},
    )
    if scenario.kind == "fixed":
        _validate_road_spec(spec["road"], f"scenario '{name}'.road")
        _check_keys(spec["ego"], _EGO_KEYS, f"scenario '{name}'.ego", required={"x", "lane"})
        for key, value in spec["ego"].items():
            _validate_value(value, f"scenario '{name}'.ego.{key}")
        if not isinstance(spec["vehicles"], list):
            raise UserError(f"scenario '{name}'.vehicles must be a list")
        for i, vehicle in enumerate(spec["vehicles"]):
            where = f"scenario '{name}'.vehicles[{i}]"
            _check_keys(vehicle, _VEHICLE_KEYS, where, required={"style", "lane", "x"})
            for key, value in vehicle.items():
                if key in ("style", "style_after"):
                    _style_code(value, f"{where}.{key}")
                elif key == "keeps_lane":
                    _check_flag(value, f"{where}.keeps_lane")
                else:
                    _validate_value(value, f"{where}.{key}")
    elif scenario.kind == "mixture":
        if not (isinstance(spec["of"], list) and spec["of"]):
            raise UserError(f"scenario '{name}'.of must be a non-empty list of scenario names")
        jitter = spec.get("jitter", {})
        _check_keys(jitter, _JITTER_KEYS, f"scenario '{name}'.jitter")
        for key, value in jitter.items():
            if key == "intensity":
                if not (isinstance(value, list) and len(value) == 2 and 0 < value[0] <= value[1]):
                    raise UserError(
                        f"scenario '{name}'.jitter.intensity must be [lo, hi], 0 < lo <= hi"
                    )
            elif not (isinstance(value, int | float) and value >= 0):
                raise UserError(f"scenario '{name}'.jitter.{key} must be a number >= 0")
    else:
        roads = spec["roads"]
        if not (isinstance(roads, list) and roads):
            raise UserError(f"scenario '{name}'.roads must be a non-empty list of roads")
        for i, road in enumerate(roads):
            _validate_road_spec(road, f"scenario '{name}'.roads[{i}]")
        _check_keys(spec["ego"], _EGO_KEYS, f"scenario '{name}'.ego", required={"x", "lane"})
        traffic = spec["traffic"]
        _check_keys(
            traffic,
            _TRAFFIC_KEYS,
            f"scenario '{name}'.traffic",
            required={"count", "x", "speed_factor"},
        )
        for key in ("count", "speed_factor", "min_spacing"):
            if key in traffic:
                _validate_value(traffic[key], f"scenario '{name}'.traffic.{key}")
        window = traffic["x"]
        if not (isinstance(window, list) and len(window) == 2 and window[0] < window[1]):
            raise UserError(f"scenario '{name}'.traffic.x must be [lo, hi] m relative to the ego")


def load_scenario_file(path: str | Path) -> Scenario:
    """Load and validate one scenario YAML file."""
    path = Path(path)
    if not path.is_file():
        raise UserFileNotFoundError(f"scenario file not found: {path}")
    with path.open() as handle:
        spec = yaml.safe_load(handle)
    if not isinstance(spec, dict):
        raise UserError(f"scenario file {path} must hold a mapping")
    name = spec.get("name", path.stem)
    kind = spec.get("kind", "fixed")
    if kind not in _KIND_KEYS:
        raise UserError(f"scenario '{name}'.kind must be one of {sorted(_KIND_KEYS)}, got {kind!r}")
    description = spec.get("description", "")
    if not isinstance(description, str):
        raise UserError(f"scenario '{name}'.description must be a string")
    scenario = Scenario(
        name=str(name), description=" ".join(description.split()), kind=kind, spec=spec
    )
    _validate(scenario)
    return scenario


@functools.cache
def _registry() -> dict[str, Scenario]:
    scenarios = {}
    for path in sorted(SCENARIO_DIR.glob("*.yaml")):
        scenario = load_scenario_file(path)
        if scenario.name in scenarios:
            raise ValueError(f"scenario name '{scenario.name}' defined twice (in {path})")
        scenarios[scenario.name] = scenario
    for scenario in scenarios.values():
        if scenario.kind == "mixture":
            for part in scenario.spec["of"]:
                if part not in scenarios or scenarios[part].kind == "mixture":
                    raise ValueError(
                        f"scenario '{scenario.name}'.of names '{part}', which is not a fixed "
                        f"or traffic scenario; known: {sorted(scenarios)}"
                    )
    return scenarios


def list_scenarios() -> list[str]:
    """Names of the shipped scenarios, sorted."""
    return sorted(_registry())


def get_scenario(name: str) -> Scenario:
    """The shipped scenario `name`; unknown names list the known ones."""
    registry = _registry()
    if name not in registry:
        raise UserError(
            f"unknown scenario {name!r}; known scenarios: {', '.join(sorted(registry))}"
        )
    return registry[name]


def _rng(name: str, seed: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), zlib.crc32(name.encode())]))


def _lane_exists_host(road: rd.Road, lane: int, x: float) -> bool:
    """`cidjax.road.lane_exists` on the host (NumPy, no device round trip)."""
    if not 0 <= lane < int(road.num_lanes):
        return False
    return float(road.lane_start_x[lane]) <= x <= float(road.lane_end_x[lane])


def _make_road(spec: dict, rng: np.random.Generator, where: str) -> rd.Road:
    kwargs = {}
    for key, value in spec.items():
        kwargs[key] = value if key in ("lane_start_x", "lane_end_x") else _draw(value, rng)
    try:
        return rd.make_road(**kwargs)
    except ValueError as error:
        raise UserError(f"{where}: {error}") from None


@dataclasses.dataclass
class _Vehicle:
    x: float
    lane: int
    speed: float
    style: int = int(Style.NORMAL)
    style_after: int | None = None
    switch_time_s: float = math.inf
    desired_speed: float = math.nan
    intensity: float = 1.0
    y_offset: float = 0.0
    length: float = DEFAULT_LENGTH
    width: float = DEFAULT_WIDTH
    keeps_lane: bool = False


def _vehicle_from_spec(spec: dict, rng, road: rd.Road, ego: bool) -> _Vehicle:
    values = {
        key: _draw(value, rng)
        for key, value in spec.items()
        if key not in ("style", "style_after", "keeps_lane")
    }
    vehicle = _Vehicle(
        x=float(values["x"]),
        lane=values["lane"],
        speed=float(values.get("speed", 0.8 * float(road.speed_limit))),
        y_offset=float(values.get("y_offset", 0.0)),
    )
    if not ego:
        vehicle.style = _style_code(spec["style"], "style")
        if "style_after" in spec:
            vehicle.style_after = _style_code(spec["style_after"], "style_after")
        for key in ("switch_time_s", "desired_speed", "intensity", "length", "width"):
            if key in values:
                setattr(vehicle, key, float(values[key]))
        vehicle.keeps_lane = spec.get("keeps_lane", False)
    return vehicle


def _sample_fixed(scenario: Scenario, rng) -> tuple[rd.Road, list[_Vehicle]]:
    spec = scenario.spec
    road = _make_road(spec["road"], rng, f"scenario '{scenario.name}'.road")
    vehicles = [_vehicle_from_spec(spec["ego"], rng, road, ego=True)]
    vehicles += [_vehicle_from_spec(v, rng, road, ego=False) for v in spec["vehicles"]]
    return road, vehicles


def _sample_traffic(scenario: Scenario, rng, max_vehicles: int) -> tuple[rd.Road, list[_Vehicle]]:
    spec = scenario.spec
    road_spec = spec["roads"][int(rng.integers(len(spec["roads"])))]
    road = _make_road(road_spec, rng, f"scenario '{scenario.name}'.roads")
    road_np = jax.tree.map(np.asarray, road)
    ego = _vehicle_from_spec(spec["ego"], rng, road, ego=True)
    traffic = spec["traffic"]
    count = min(int(_draw(traffic["count"], rng)), max_vehicles - 1)
    lo, hi = traffic["x"]
    spacing = float(_draw(traffic.get("min_spacing", 10.0), rng))
    vehicles = [ego]
    attempts = 0
    while len(vehicles) < count + 1 and attempts < 200 * (count + 1):
        attempts += 1
        x = ego.x + float(rng.uniform(lo, hi))
        lane = int(rng.integers(int(road_np.num_lanes)))
        if not (0.0 <= x <= float(road_np.length)) or not _lane_exists_host(road_np, lane, x):
            continue
        if any(v.lane == lane and abs(v.x - x) < DEFAULT_LENGTH + spacing for v in vehicles):
            continue
        speed = float(_draw(traffic["speed_factor"], rng)) * float(road_np.speed_limit)
        vehicles.append(_Vehicle(x=x, lane=lane, speed=speed))
    return road, vehicles


def _jitter(vehicles: list[_Vehicle], jitter: dict, rng) -> None:
    dx = float(jitter.get("x", 0.0))
    dv = float(jitter.get("speed", 0.0))
    lo, hi = jitter.get("intensity", [1.0, 1.0])
    for vehicle in vehicles[1:]:
        vehicle.x += float(rng.uniform(-dx, dx))
        scale = 1.0 + float(rng.uniform(-dv, dv))
        vehicle.speed *= scale
        if math.isfinite(vehicle.desired_speed):
            vehicle.desired_speed *= scale
        vehicle.intensity *= float(rng.uniform(lo, hi))
    vehicles[0].speed *= 1.0 + float(rng.uniform(-dv, dv))


def build_scenario_params(
    road: rd.Road,
    vehicles: list[dict] | list[_Vehicle],
    config: WorldConfig,
    name: str = "scenario",
) -> ScenarioParams:
    """Validate vehicles (index 0 = ego) on `road` and pack them into `ScenarioParams`.

    Each vehicle is a `dict` with keys x, lane, speed and optionally style, style_after,
    switch_time_s, desired_speed, intensity, y_offset, length, width, keeps_lane (units as in
    `ScenarioParams`), or an internal record. Raises `ValueError` naming the field.
    """
    records = [
        v if isinstance(v, _Vehicle) else _record(v, i, name) for i, v in enumerate(vehicles)
    ]
    num = config.max_vehicles
    if not 1 <= len(records) <= num:
        raise UserError(
            f"scenario '{name}' has {len(records)} vehicles (ego included); allowed 1..{num} "
            f"(world.max_vehicles)"
        )
    road_np = jax.tree.map(np.asarray, road)
    lane_width = float(road_np.lane_width)
    for i, v in enumerate(records):
        where = f"scenario '{name}'.{'ego' if i == 0 else f'vehicles[{i - 1}]'}"
        for key in ("x", "speed", "y_offset", "length", "width", "intensity"):
            if not math.isfinite(getattr(v, key)):
                raise UserError(f"{where}.{key} must be finite, got {getattr(v, key)}")
        if v.speed < 0:
            raise UserError(f"{where}.speed must be >= 0 m/s, got {v.speed}")
        if math.isfinite(v.desired_speed) and v.desired_speed <= 0:
            raise UserError(f"{where}.desired_speed must be > 0 m/s, got {v.desired_speed}")
        if v.length <= 0 or v.width <= 0:
            raise UserError(f"{where}.length and width must be > 0 m")
        if v.intensity < 0:
            raise UserError(f"{where}.intensity must be >= 0, got {v.intensity}")
        if isinstance(v.lane, bool) or int(v.lane) != v.lane:
            raise UserError(f"{where}.lane must be an integer, got {v.lane!r}")
        v.lane = int(v.lane)
        if not 0.0 <= v.x <= float(road_np.length):
            raise UserError(f"{where}.x={v.x} is off the road [0, {float(road_np.length)}] m")
        if not _lane_exists_host(road_np, v.lane, v.x):
            raise UserError(f"{where}.lane={v.lane} does not exist at x={v.x} m")
        if abs(v.y_offset) > 0.5 * lane_width:
            raise UserError(f"{where}.y_offset must be within +-{0.5 * lane_width} m")
        _check_flag(v.keeps_lane, f"{where}.keeps_lane")
    x = np.array([v.x for v in records], np.float32)
    y = np.array([(v.lane + 0.5) * lane_width + v.y_offset for v in records], np.float32)
    length = np.array([v.length for v in records], np.float32)
    width = np.array([v.width for v in records], np.float32)
    overlap_x = np.abs(x[:, None] - x[None, :]) < 0.5 * (length[:, None] + length[None, :])
    overlap_y = np.abs(y[:, None] - y[None, :]) < 0.5 * (width[:, None] + width[None, :])
    overlap = overlap_x & overlap_y & ~np.eye(len(records), dtype=bool)
    if overlap.any():
        i, j = (int(k) for k in np.argwhere(overlap)[0])
        names = ["ego" if k == 0 else f"vehicles[{k - 1}]" for k in (i, j)]
        raise UserError(
            f"scenario '{name}': {names[0]} and {names[1]} overlap at the start (x, lane): "
            f"({x[i]:.1f} m, {records[i].lane}) and ({x[j]:.1f} m, {records[j].lane})"
        )

    def pad(values, fill, dtype):
        out = np.full(num, fill, dtype)
        out[: len(values)] = values
        return jnp.asarray(out)

    styles = [int(Style.NORMAL)] + [v.style for v in records[1:]]
    after = [int(Style.NORMAL)] + [
        v.style if v.style_after is None else v.style_after for v in records[1:]
    ]
    return ScenarioParams(
        road=road,
        x=pad(x, 0.0, np.float32),
        y=pad(y, 0.0, np.float32),
        speed=pad([v.speed for v in records], 0.0, np.float32),
        length=pad(length, DEFAULT_LENGTH, np.float32),
        width=pad(width, DEFAULT_WIDTH, np.float32),
        valid=pad([True] * len(records), False, bool),
        style=pad(styles, int(Style.NORMAL), np.int32),
        style_after=pad(after, int(Style.NORMAL), np.int32),
        switch_time_s=pad(
            [math.inf] + [v.switch_time_s for v in records[1:]], math.inf, np.float32
        ),
        desired_speed=pad(
            [math.nan] + [v.desired_speed for v in records[1:]], math.nan, np.float32
        ),
        intensity=pad([1.0] + [v.intensity for v in records[1:]], 1.0, np.float32),
        keeps_lane=pad([False] + [v.keeps_lane for v in records[1:]], False, bool),
    )


def _record(spec: dict, index: int, name: str) -> _Vehicle:
    where = f"scenario '{name}'.{'ego' if index == 0 else f'vehicles[{index - 1}]'}"
    allowed = _VEHICLE_KEYS if index else _EGO_KEYS
    _check_keys(spec, allowed, where, required={"x", "lane"})
    vehicle = _Vehicle(x=float(spec["x"]), lane=spec["lane"], speed=float(spec.get("speed", 0.0)))
    for key in ("switch_time_s", "desired_speed", "intensity", "y_offset", "length", "width"):
        if key in spec:
            setattr(vehicle, key, float(spec[key]))
    vehicle.keeps_lane = spec.get("keeps_lane", False)
    if "style" in spec:
        vehicle.style = _style_code(spec["style"], f"{where}.style")
    if "style_after" in spec:
        vehicle.style_after = _style_code(spec["style_after"], f"{where}.style_after")
    return vehicle


def sample_scenario(name: str, seed: int, config: WorldConfig | None = None) -> ScenarioParams:
    """The `ScenarioParams` of episode (name, seed), validated. Host-side."""
    config = config or default_world_config()
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise UserError(f"seed must be a non-negative integer, got {seed!r}")
    scenario = get_scenario(name)
    rng = _rng(scenario.name, seed)
    if scenario.kind == "mixture":
        part = get_scenario(_mixture_part(scenario, rng))
        road, vehicles = _sample_part(part, rng, config)
        _jitter(vehicles, scenario.spec.get("jitter", {}), rng)
        label = f"{scenario.name}/{part.name}"
    else:
        road, vehicles = _sample_part(scenario, rng, config)
        label = scenario.name
    return build_scenario_params(road, vehicles, config, name=label)


def scenario_label(name: str, seed: int) -> str:
    """Which scenario episode (name, seed) is: `name`, or `name/part` for a mixture
    (e.g. "adversarial/scenario-3"); the same draw as `sample_scenario`. Host-side."""
    scenario = get_scenario(name)
    if scenario.kind != "mixture":
        return scenario.name
    return f"{scenario.name}/{_mixture_part(scenario, _rng(scenario.name, int(seed)))}"


def _mixture_part(scenario: Scenario, rng: np.random.Generator) -> str:
    """The first draw of a mixture episode: the name of the scenario it samples."""
    parts = scenario.spec["of"]
    return parts[int(rng.integers(len(parts)))]


def _sample_part(scenario: Scenario, rng, config: WorldConfig):
    if scenario.kind == "traffic":
        return _sample_traffic(scenario, rng, config.max_vehicles)
    return _sample_fixed(scenario, rng)


def sample_suite(name: str, seeds, config: WorldConfig | None = None) -> ScenarioParams:
    """`sample_scenario` for each seed, stacked along a leading axis [len(seeds)]."""
    params = [sample_scenario(name, int(s), config) for s in seeds]
    if not params:
        raise ValueError("seeds must not be empty")
    return jax.tree.map(lambda *leaves: jnp.stack(leaves), *params)


def episode_key(seed: int) -> jax.Array:
    """The PRNG key of episode `seed` (the same seed as `sample_scenario`)."""
    return jax.random.PRNGKey(int(seed))


def episode_keys(seeds) -> jax.Array:
    """Keys [len(seeds), 2] for a suite."""
    return jnp.stack([episode_key(s) for s in seeds])
