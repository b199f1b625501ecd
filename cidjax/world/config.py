"""Static configuration of the world: time step, sizes, the ego controller, driver styles.

Every number that shapes driver behaviour lives in `configs/world/*.yaml` (the default is
`configs/world/default.yaml`, loaded by `default_world_config()`), not in code: the
dataclasses have no defaults and every key must be present. A config is a frozen,
hashable dataclass so that it can be a static argument of jitted functions. Ranges
`(lo, hi)` are sampled uniformly per vehicle at reset. Unknown or missing YAML keys are
`ValueError`s.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
from pathlib import Path
from typing import Any

import yaml

from cidjax.errors import UserError, UserFileNotFoundError
from cidjax.io import atomic_write_text

Range = tuple[float, float]

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs" / "world"
"""Where the shipped world configs live (`cidjax/configs` is a link to `configs/`)."""


@dataclasses.dataclass(frozen=True)
class EgoConfig:
    """The ego controller (paper IV-B-4 and eq. 3/4).

    Attributes:
        length, width: m.
        a_max: m/s^2, the a_max of eq. 3.
        d_safe: m, the default safe distance of eq. 3 (SpeedMode.TTC_DEFAULT).
        v_max_factor: the eq. 3 v_max as a fraction of the road's speed limit.
        lon_horizon_s: s, t1 of the longitudinal quartic (re-planned every step).
        lc_duration_s: s, duration of a lane change's lateral quintic.
        lat_min_horizon_s: s, smallest t1 of the lateral quintic (lane keeping).
        max_accel, max_decel: m/s^2 (> 0), actuator limits on the commanded acceleration.
    """

    length: float
    width: float
    a_max: float
    d_safe: float
    v_max_factor: float
    lon_horizon_s: float
    lc_duration_s: float
    lat_min_horizon_s: float
    max_accel: float
    max_decel: float


@dataclasses.dataclass(frozen=True)
class NormalConfig:
    """NORMAL drivers: IDM car following + MOBIL lane changes (ranges per vehicle).

    The human-variability keys (`cidjax.world.drivers.human`; zero magnitudes turn it off,
    as in default.yaml, and every exo-vehicle gets it when on, erratic ones included):
    `accel_noise_std` m/s^2 (range per driver) and `accel_noise_tau` s, the
    Ornstein-Uhlenbeck acceleration noise; `lane_bias_scale` m, the Laplace scale of a
    per-driver offset from the lane centre; `wander_std` m (range per driver) and
    `wander_tau` s, the in-lane wander; `max_lane_offset` m, the cap on bias + wander;
    `shy_clearance` m, the lateral clearance an offset keeps from a vehicle beside
    (`shy_distance` m longitudinally); `hesitation_prob`, `hesitation_s` s and
    `hesitation_at` (fraction of the profile), the pauses of MOBIL lane changes.
    """

    desired_speed_factor: Range
    time_headway: Range
    min_gap: Range
    max_accel: Range
    comfort_decel: Range
    politeness: Range
    lc_threshold: Range
    safe_decel: Range
    lc_duration: Range
    lat_omega: Range
    lc_cooldown_s: float
    idm_delta: float
    max_lat_accel: float
    max_decel: float
    mandatory_distance: float
    path_margin: float
    accel_noise_std: Range
    accel_noise_tau: float
    lane_bias_scale: float
    wander_std: Range
    wander_tau: float
    max_lane_offset: float
    shy_clearance: float
    shy_distance: float
    hesitation_prob: float
    hesitation_s: Range
    hesitation_at: Range

    @property
    def human(self) -> bool:
        """Whether the human variability is on (any of its magnitudes is nonzero)."""
        return bool(
            self.accel_noise_std[1] > 0
            or self.lane_bias_scale > 0
            or self.wander_std[1] > 0
            or self.hesitation_prob > 0
        )


@dataclasses.dataclass(frozen=True)
class LonErraticConfig:
    """LONGITUDINALLY_ERRATIC: random hard braking / acceleration, frequent speed jumps."""

    event_rate: Range
    brake: Range
    boost: Range
    speed_lo: Range
    speed_hi: Range
    p_brake: float
    p_boost: float
    speed_gain: float
    min_gap: float
    time_headway: float


@dataclasses.dataclass(frozen=True)
class LatErraticConfig:
    """LATERALLY_ERRATIC: in-lane oscillation, frequent lane changes without gap checks."""

    osc_amplitude: Range
    osc_frequency: Range
    event_rate: Range
    abort_prob: Range
    lc_duration: Range
    lat_omega: Range
    abort_fraction: Range
    max_lat_accel: float


@dataclasses.dataclass(frozen=True)
class WorldConfig:
    """Everything static about the world (hashable: pass as a jit static argument).

    Attributes:
        max_vehicles: V, slots per episode (index 0 = ego); shared by all scenarios.
        step_s: s per step (the paper's 0.25 s).
        substeps: integration sub-steps per step (collisions are checked at each).
        time_limit_s: s, episode time limit (TIMEOUT).
        exit_margin: m, an exo-vehicle this far past the road's end leaves (valid False).
    """

    max_vehicles: int
    step_s: float
    substeps: int
    time_limit_s: float
    exit_margin: float
    ego: EgoConfig
    normal: NormalConfig
    lon_erratic: LonErraticConfig
    lat_erratic: LatErraticConfig

    def __post_init__(self):
        if int(self.max_vehicles) != self.max_vehicles or self.max_vehicles < 1:
            raise UserError(f"world.max_vehicles must be an integer >= 1, got {self.max_vehicles}")
        if int(self.substeps) != self.substeps or self.substeps < 1:
            raise UserError(f"world.substeps must be an integer >= 1, got {self.substeps}")
        for name in ("step_s", "time_limit_s"):
            if not getattr(self, name) > 0:
                raise UserError(f"world.{name} must be > 0, got {getattr(self, name)}")
        _check_positive(self.ego, "world.ego", skip=())
        for section in ("normal", "lon_erratic", "lat_erratic"):
            _check_ranges(getattr(self, section), f"world.{section}")

    @property
    def dt(self) -> float:
        """s per integration sub-step."""
        return self.step_s / self.substeps

    @property
    def max_steps(self) -> int:
        """Steps until the time limit."""
        return int(math.ceil(self.time_limit_s / self.step_s))


def _check_positive(section, prefix: str, skip: tuple[str, ...]) -> None:
    for field in dataclasses.fields(section):
        value = getattr(section, field.name)
        if field.name in skip:
            continue
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise UserError(f"{prefix}.{field.name} must be a finite number > 0, got {value!r}")


def _check_ranges(section, prefix: str) -> None:
    for field in dataclasses.fields(section):
        value = getattr(section, field.name)
        if isinstance(value, tuple):
            if len(value) != 2 or not all(math.isfinite(v) for v in value):
                raise UserError(f"{prefix}.{field.name} must be [lo, hi], got {list(value)}")
            if value[0] > value[1] or value[0] < 0:
                raise UserError(
                    f"{prefix}.{field.name} must be [lo, hi] with 0 <= lo <= hi, got {list(value)}"
                )
        elif not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
            raise UserError(f"{prefix}.{field.name} must be a finite number >= 0, got {value!r}")


_SECTIONS = {
    "ego": EgoConfig,
    "normal": NormalConfig,
    "lon_erratic": LonErraticConfig,
    "lat_erratic": LatErraticConfig,
}


HUMAN_OFF: dict[str, Any] = {
    "accel_noise_std": [0.0, 0.0],
    "accel_noise_tau": 1.0,
    "lane_bias_scale": 0.0,
    "wander_std": [0.0, 0.0],
    "wander_tau": 1.0,
    "max_lane_offset": 0.0,
    "shy_clearance": 0.0,
    "shy_distance": 0.0,
    "hesitation_prob": 0.0,
    "hesitation_s": [0.0, 0.0],
    "hesitation_at": [0.0, 0.0],
}
"""The `normal:` human-variability keys with the values that turn it off (default.yaml's).
A world file saved before they existed (cidjax 0.4, e.g. an evaluation folder's
`world.yaml`) has none of them and loads with these; a file with only some is an error."""


def _build_section(cls, data: Any, prefix: str):
    if not isinstance(data, dict):
        raise UserError(f"{prefix} must be a mapping, got {type(data).__name__}")
    if cls is NormalConfig and not set(HUMAN_OFF) & set(data):
        data = {**data, **HUMAN_OFF}
    fields = {f.name: f for f in dataclasses.fields(cls)}
    _check_keys(data, fields, prefix)
    kwargs = {}
    for name, value in data.items():
        kind = fields[name].type
        if kind == "Range":
            if not (isinstance(value, list | tuple) and len(value) == 2):
                raise UserError(f"{prefix}.{name} must be a list [lo, hi], got {value!r}")
            value = (float(value[0]), float(value[1]))
        elif kind == "int":
            if not isinstance(value, int) or isinstance(value, bool):
                raise UserError(f"{prefix}.{name} must be an integer, got {value!r}")
        else:
            if not isinstance(value, int | float) or isinstance(value, bool):
                raise UserError(f"{prefix}.{name} must be a number, got {value!r}")
            value = float(value)
        kwargs[name] = value
    return cls(**kwargs)


def _check_keys(data: dict, allowed, prefix: str) -> None:
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        raise UserError(f"unknown key(s) {unknown} in {prefix}; allowed: {sorted(allowed)}")
    missing = sorted(set(allowed) - set(data))
    if missing:
        raise UserError(f"missing key(s) {missing} in {prefix}")


def world_config_from_dict(data: dict[str, Any], source: str = "world config") -> WorldConfig:
    """Build a `WorldConfig` from a parsed YAML mapping; unknown keys are errors."""
    if not isinstance(data, dict):
        raise UserError(f"{source} must be a mapping at the top level")
    _check_keys(data, {f.name for f in dataclasses.fields(WorldConfig)}, "world")
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        if name in _SECTIONS:
            kwargs[name] = _build_section(_SECTIONS[name], value, f"world.{name}")
        elif name in ("max_vehicles", "substeps"):
            if not isinstance(value, int) or isinstance(value, bool):
                raise UserError(f"world.{name} must be an integer, got {value!r}")
            kwargs[name] = value
        else:
            if not isinstance(value, int | float) or isinstance(value, bool):
                raise UserError(f"world.{name} must be a number, got {value!r}")
            kwargs[name] = float(value)
    return WorldConfig(**kwargs)


def load_world_config(path: str | os.PathLike | None = None) -> WorldConfig:
    """Load a world config YAML (default: the shipped `configs/world/default.yaml`)."""
    path = Path(path) if path is not None else CONFIG_DIR / "default.yaml"
    if not path.is_file():
        raise UserFileNotFoundError(f"world config not found: {path}")
    with path.open() as handle:
        data = yaml.safe_load(handle) or {}
    return world_config_from_dict(data, source=str(path))


@functools.cache
def default_world_config() -> WorldConfig:
    """The shipped `configs/world/default.yaml` (cached)."""
    return load_world_config()


def world_config_to_dict(config: WorldConfig) -> dict[str, Any]:
    """The YAML-ready mapping of a config (ranges as lists)."""

    def convert(value):
        if isinstance(value, tuple):
            return [float(v) for v in value]
        return value

    out: dict[str, Any] = {}
    for field in dataclasses.fields(config):
        value = getattr(config, field.name)
        if dataclasses.is_dataclass(value):
            out[field.name] = {
                f.name: convert(getattr(value, f.name)) for f in dataclasses.fields(value)
            }
        else:
            out[field.name] = value
    return out


def save_world_config(config: WorldConfig, path: str | os.PathLike) -> None:
    """Write a config as YAML atomically (temp file in the same folder, then rename)."""
    text = yaml.safe_dump(world_config_to_dict(config), sort_keys=False)
    atomic_write_text(path, text, make_parents=False)
