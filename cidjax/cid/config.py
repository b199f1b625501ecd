"""Static settings of the CID POMDP model and of the IS-DESPOT search that solves it.

`CIDConfig` is a frozen (hashable) dataclass: it fixes shapes (K scenarios, depth) and
control flow, so it is a static argument of every jitted function. It holds the search's
own `cidjax.despot.SearchParams` (`search`) and one section per part of the model:
`PredictorConfig` (the exo-vehicles' style-enhanced TTC predictor), `EgoSpeedConfig` (the
ego's speed rule), `RewardConfig` and `ProposalConfig` (importance sampling). The
per-style values (`PredictorConfig.exo_d_safe`, `sigma_lon`, `sigma_lat`) reach the model
as traced arrays (`cidjax.cid.model.StyleParams`, part of `CIDParams`), so that a sweep
over them need not recompile. Style-indexed tuples follow `cidjax.types.Style` order:
(NORMAL, LONGITUDINALLY_ERRATIC, LATERALLY_ERRATIC, BOTH_ERRATIC).

Settings by name: `config_from_dict` / `load_config` take the flat names of
`FLAT_SETTINGS` (what `configs/planners/*.yaml`, `make_planner(name, **overrides)` and the
evaluation's `planner_overrides` use, e.g. `num_scenarios`, `depth`, `ego_a_max`) and
nested sections (`search: {...}`, `predictor: {...}`, ...); unknown keys are errors.
"""

from __future__ import annotations

import dataclasses
import math
import os
from typing import Any

from cidjax.despot.base import SearchParams
from cidjax.planning import PLANNER_CONFIG_DIR, read_planner_config
from cidjax.types import NUM_STYLES

CONFIG_DIR = PLANNER_CONFIG_DIR
"""Where the shipped planner configs live (`configs/planners/` via the package symlink)."""

DEFAULT_SEARCH = SearchParams(
    num_scenarios=128,
    max_depth=20,
    discount=0.95,
    pruning_constant=0.1,
    xi=0.95,
    num_nodes=1024,
    num_trials=64,
    max_policy_sim_len=6,
)
"""CID's search defaults: K = 128, depth 20 (5 s), gamma 0.95, lambda 0.1, xi 0.95, 1024
nodes, 64 trials, 6-step rollouts (the rest of the horizon is valued by the leaf value)."""


def _check(section: str, values: dict[str, float], rule: str) -> None:
    """ValueError naming `section.field` unless every value is finite and > 0 ("positive")
    or >= 0 ("non-negative")."""
    for name, value in values.items():
        ok = math.isfinite(value) and (value > 0 if rule == "positive" else value >= 0)
        if not ok:
            bound = "> 0" if rule == "positive" else ">= 0"
            raise ValueError(f"{section}.{name} must be a finite number {bound}, got {value!r}")


@dataclasses.dataclass(frozen=True)
class PredictorConfig:
    """The exo-vehicles' style-enhanced TTC predictor (paper IV-B-4, eq. 3-5).

    a_max: m/s^2 (eq. 3); longitudinal_time: t1 s, end time of the quartic (eq. 4);
    lane_change_time: s, lateral quintic duration for one lane width; min_lateral_time: s,
    shortest lateral quintic (re-fitted every step); exo_d_safe: m per style (smaller if
    erratic); sigma_lon, sigma_lat: m per 0.25 s step, the pose noise of eq. 5 per style.
    """

    a_max: float = 3.0
    longitudinal_time: float = 2.0
    lane_change_time: float = 3.0
    min_lateral_time: float = 1.0
    exo_d_safe: tuple[float, ...] = (10.0, 4.0, 7.0, 4.0)
    sigma_lon: tuple[float, ...] = (0.05, 0.6, 0.05, 0.6)
    sigma_lat: tuple[float, ...] = (0.02, 0.02, 0.3, 0.3)

    def __post_init__(self) -> None:
        _check(
            "PredictorConfig",
            {
                "a_max": self.a_max,
                "longitudinal_time": self.longitudinal_time,
                "lane_change_time": self.lane_change_time,
                "min_lateral_time": self.min_lateral_time,
            },
            "positive",
        )
        for name in ("exo_d_safe", "sigma_lon", "sigma_lat"):
            values = getattr(self, name)
            if not isinstance(values, tuple) or len(values) != NUM_STYLES:
                raise ValueError(
                    f"PredictorConfig.{name} must be {NUM_STYLES} numbers, one per style "
                    f"(NORMAL, LONGITUDINALLY_ERRATIC, LATERALLY_ERRATIC, BOTH_ERRATIC), "
                    f"got {values!r}"
                )
            if not all(math.isfinite(v) and v >= 0 for v in values):
                raise ValueError(f"PredictorConfig.{name} must be finite and >= 0, got {values!r}")
        if min(self.sigma_lon + self.sigma_lat) <= 0:
            raise ValueError("PredictorConfig.sigma_lon and sigma_lat must be > 0 for every style")


@dataclasses.dataclass(frozen=True)
class EgoSpeedConfig:
    """The ego's speed rule, mirroring the world's ego controller (its `ego:` section).

    a_max: m/s^2 (eq. 3); longitudinal_time: s, t1 of the ego's quartic; max_accel,
    max_decel: m/s^2 actuator limits; d_safe: m behind a normal driver, plus
    d_safe_lon_erratic (m) times the leader's P(longitudinally erratic) and
    d_safe_lat_erratic (m) times its P(laterally erratic); lateral_threat_probability:
    P(laterally erratic) from which a vehicle in an adjacent lane ahead counts as a leader
    (it may swerve in); beliefs reach exactly 1.0 in float32, so only a value above 1
    turns the rule off.
    """

    a_max: float = 2.0
    longitudinal_time: float = 0.5
    max_accel: float = 3.0
    max_decel: float = 8.0
    d_safe: float = 8.0
    d_safe_lon_erratic: float = 8.0
    d_safe_lat_erratic: float = 4.0
    lateral_threat_probability: float = 0.5

    def __post_init__(self) -> None:
        _check(
            "EgoSpeedConfig",
            {
                "a_max": self.a_max,
                "longitudinal_time": self.longitudinal_time,
                "max_accel": self.max_accel,
                "max_decel": self.max_decel,
                "d_safe": self.d_safe,
            },
            "positive",
        )
        _check(
            "EgoSpeedConfig",
            {
                "d_safe_lon_erratic": self.d_safe_lon_erratic,
                "d_safe_lat_erratic": self.d_safe_lat_erratic,
            },
            "non-negative",
        )
        if not self.lateral_threat_probability >= 0.0:
            raise ValueError(
                "EgoSpeedConfig.lateral_threat_probability must be >= 0 (above 1: the rule "
                f"is off), got {self.lateral_threat_probability!r}"
            )


@dataclasses.dataclass(frozen=True)
class RewardConfig:
    """The reward (paper IV-B-5) and the route-aware lane term (a cidjax choice).

    lane_weight, speed_weight, collision_weight: reward weights; collision_distance: m, d
    in -1000 max((4 - d)^2, 1). collision_margin: m the planner's ego box grows by on
    every side in its collision test (room for the model's error against the world;
    0 is the world's own test). The lane term has its full weight within
    route_lane_distance m of the goal and route_lane_factor (in [0, 1]) times it farther
    away; route_lane_factor = 1 is the paper's reward read literally.
    """

    lane_weight: float = 100.0
    speed_weight: float = 20.0
    collision_weight: float = 1000.0
    collision_distance: float = 4.0
    collision_margin: float = 0.0
    route_lane_distance: float = 150.0
    route_lane_factor: float = 1.0

    def __post_init__(self) -> None:
        _check("RewardConfig", {"collision_distance": self.collision_distance}, "positive")
        _check("RewardConfig", {"collision_margin": self.collision_margin}, "non-negative")
        if not 0.0 <= self.route_lane_factor <= 1.0:
            raise ValueError(
                f"RewardConfig.route_lane_factor must be in [0, 1], got {self.route_lane_factor!r}"
            )
        if not self.route_lane_distance >= 0:
            raise ValueError(
                f"RewardConfig.route_lane_distance must be >= 0 m, got {self.route_lane_distance!r}"
            )


@dataclasses.dataclass(frozen=True)
class ProposalConfig:
    """The importance proposal q (paper IV-C).

    range: m, erratic vehicles closer than this to the ego have their noise biased;
    shift: the noise mean's shift toward the ego, in units of sigma; style_mix: the root
    proposal q(style) = (1 - mix) p + mix * (p restricted to the erratic styles), in [0, 1).
    """

    range: float = 25.0
    shift: float = 0.5
    style_mix: float = 0.3

    def __post_init__(self) -> None:
        _check("ProposalConfig", {"range": self.range, "shift": self.shift}, "non-negative")
        if not 0.0 <= self.style_mix < 1.0:
            raise ValueError(f"ProposalConfig.style_mix must be in [0, 1), got {self.style_mix!r}")


@dataclasses.dataclass(frozen=True)
class CIDConfig:
    """Settings of the CID model and search (all static).

    search: the IS-DESPOT settings (`SearchParams`; its `discount` is the model's gamma,
        `max_depth` the depth D in 0.25 s steps, `max_policy_sim_len` the rollout length).
    use_importance: IS-DESPOT (True) or plain DESPOT (False).
    max_exo_vehicles: the planner models the ego + this many nearest vehicles.
    leaf_tail_steps: steps past the depth that leaf values and upper bounds cover.
    leaf_conflict_steps: steps over which a leaf checks the lane change under way for a
        collision (`model.lane_change_conflict`); 0 = no check.
    lane_change_margin: a lane change must beat LANE_KEEP's lower bound by this much
        (reward units) to be chosen; 0 = DESPOT's rule (best lower bound).
    lane_change_rear_gap: m; a lane change may not start while a vehicle in the target
        lane is beside the ego or behind it with less than this gap between its front
        bumper and the ego's rear (`model.lane_change_blocked`); None = no such rule.
    lane_change_front_decel: m/s^2; a lane change may not start when the ego would have
        to brake harder than this to match the speed of the nearest car ahead in the
        target lane within the gap to it (`model.lane_change_cuts_in`); None = no rule.
    lane_change_rear_decel: m/s^2; a lane change may not start when the nearest car
        behind in the target lane would have to brake harder than this to match the
        ego's speed within the gap (`model.lane_change_squeezes_follower`, MOBIL's
        safety criterion); None = no rule (configs/planners/cid.yaml sets 4.0).
    obs_position_resolution (m), obs_speed_resolution (m/s): the observation key's grid.
    predictor, ego, reward, proposal: the model's sections (see their classes).
    """

    search: SearchParams = DEFAULT_SEARCH
    use_importance: bool = True
    max_exo_vehicles: int = 6
    leaf_tail_steps: int = 0
    leaf_conflict_steps: int = 0
    lane_change_margin: float = 0.0
    lane_change_rear_gap: float | None = None
    lane_change_front_decel: float | None = None
    lane_change_rear_decel: float | None = None
    obs_position_resolution: float = 2.0
    obs_speed_resolution: float = 1.0
    predictor: PredictorConfig = PredictorConfig()
    ego: EgoSpeedConfig = EgoSpeedConfig()
    reward: RewardConfig = RewardConfig()
    proposal: ProposalConfig = ProposalConfig()

    @property
    def depth(self) -> int:
        """D, the search depth in 0.25 s steps (`search.max_depth`)."""
        return self.search.max_depth

    @property
    def discount(self) -> float:
        """gamma (`search.discount`)."""
        return float(self.search.discount or 0.0)  # never None: checked in __post_init__

    @property
    def value_steps(self) -> int:
        """Steps from the root that values cover: the search depth plus the leaf tail."""
        return self.depth + self.leaf_tail_steps

    def __post_init__(self) -> None:
        for name, cls in (
            ("search", SearchParams),
            ("predictor", PredictorConfig),
            ("ego", EgoSpeedConfig),
            ("reward", RewardConfig),
            ("proposal", ProposalConfig),
        ):
            if not isinstance(getattr(self, name), cls):
                raise ValueError(
                    f"CIDConfig.{name} must be a {cls.__name__}, got {getattr(self, name)!r}"
                )
        if self.search.discount is None or not 0.0 < self.search.discount <= 1.0:
            raise ValueError(f"CIDConfig discount must be in (0, 1], got {self.search.discount!r}")
        if not 0.0 < self.search.xi <= 1.0:
            raise ValueError(f"CIDConfig gap_xi must be in (0, 1], got {self.search.xi!r}")
        if (
            not isinstance(self.search.max_policy_sim_len, int)
            or self.search.max_policy_sim_len < 1
        ):
            raise ValueError(
                "CIDConfig rollout_steps must be an integer > 0, "
                f"got {self.search.max_policy_sim_len!r}"
            )
        value = self.max_exo_vehicles
        if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
            raise ValueError(f"CIDConfig.max_exo_vehicles must be an integer > 0, got {value!r}")
        for name in ("leaf_tail_steps", "leaf_conflict_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"CIDConfig.{name} must be an integer >= 0, got {value!r}")
        if self.leaf_conflict_steps > self.value_steps:
            raise ValueError(
                f"CIDConfig.leaf_conflict_steps ({self.leaf_conflict_steps}) must be at most "
                f"depth + leaf_tail_steps ({self.value_steps})"
            )
        _check("CIDConfig", {"lane_change_margin": self.lane_change_margin}, "non-negative")
        if self.lane_change_rear_gap is not None:
            _check("CIDConfig", {"lane_change_rear_gap": self.lane_change_rear_gap}, "non-negative")
        for name in ("lane_change_front_decel", "lane_change_rear_decel"):
            if getattr(self, name) is not None:
                _check("CIDConfig", {name: getattr(self, name)}, "positive")
        _check(
            "CIDConfig",
            {
                "obs_position_resolution": self.obs_position_resolution,
                "obs_speed_resolution": self.obs_speed_resolution,
            },
            "positive",
        )


FLAT_SETTINGS: dict[str, tuple[str | None, str]] = {
    # search (the planner YAML's DESPOT names -> SearchParams)
    "num_scenarios": ("search", "num_scenarios"),
    "depth": ("search", "max_depth"),
    "discount": ("search", "discount"),
    "pruning": ("search", "pruning_constant"),
    "gap_xi": ("search", "xi"),
    "num_trials": ("search", "num_trials"),
    "max_nodes": ("search", "num_nodes"),
    "rollout_steps": ("search", "max_policy_sim_len"),
    # top level
    "use_importance": (None, "use_importance"),
    "max_exo_vehicles": (None, "max_exo_vehicles"),
    "leaf_tail_steps": (None, "leaf_tail_steps"),
    "leaf_conflict_steps": (None, "leaf_conflict_steps"),
    "lane_change_margin": (None, "lane_change_margin"),
    "lane_change_rear_gap": (None, "lane_change_rear_gap"),
    "lane_change_front_decel": (None, "lane_change_front_decel"),
    "lane_change_rear_decel": (None, "lane_change_rear_decel"),
    "obs_position_resolution": (None, "obs_position_resolution"),
    "obs_speed_resolution": (None, "obs_speed_resolution"),
    # predictor
    "a_max": ("predictor", "a_max"),
    "longitudinal_time": ("predictor", "longitudinal_time"),
    "lane_change_time": ("predictor", "lane_change_time"),
    "min_lateral_time": ("predictor", "min_lateral_time"),
    "exo_d_safe": ("predictor", "exo_d_safe"),
    "sigma_lon": ("predictor", "sigma_lon"),
    "sigma_lat": ("predictor", "sigma_lat"),
    # ego speed rule
    "ego_a_max": ("ego", "a_max"),
    "ego_longitudinal_time": ("ego", "longitudinal_time"),
    "ego_max_accel": ("ego", "max_accel"),
    "ego_max_decel": ("ego", "max_decel"),
    "ego_d_safe": ("ego", "d_safe"),
    "ego_d_safe_lon_erratic": ("ego", "d_safe_lon_erratic"),
    "ego_d_safe_lat_erratic": ("ego", "d_safe_lat_erratic"),
    "lateral_threat_probability": ("ego", "lateral_threat_probability"),
    # reward
    "lane_weight": ("reward", "lane_weight"),
    "speed_weight": ("reward", "speed_weight"),
    "collision_weight": ("reward", "collision_weight"),
    "collision_distance": ("reward", "collision_distance"),
    "collision_margin": ("reward", "collision_margin"),
    "route_lane_distance": ("reward", "route_lane_distance"),
    "route_lane_factor": ("reward", "route_lane_factor"),
    # importance proposal
    "proposal_range": ("proposal", "range"),
    "proposal_shift": ("proposal", "shift"),
    "style_mix": ("proposal", "style_mix"),
}
"""Flat setting name -> (section of `CIDConfig`, None for a top-level field; field name).
The one mapping between the planner YAML's flat keys and the nested config."""

_SECTIONS = {
    "search": SearchParams,
    "predictor": PredictorConfig,
    "ego": EgoSpeedConfig,
    "reward": RewardConfig,
    "proposal": ProposalConfig,
}
_TUPLE_FIELDS = {"exo_d_safe", "sigma_lon", "sigma_lat"}


def _clean(field: str, value: Any) -> Any:
    if field in _TUPLE_FIELDS and isinstance(value, (list, tuple)):
        return tuple(float(x) for x in value)
    return value


def with_settings(config: CIDConfig, values: dict[str, Any], source: str = "config") -> CIDConfig:
    """`config` with settings replaced: flat names (`FLAT_SETTINGS`), top-level fields, or
    nested sections given as mappings (`{"search": {"num_trials": 2}}`) or objects.

    Raises:
      ValueError: an unknown key (named, with `source` and the allowed keys) or a bad value.
    """
    allowed = sorted(set(FLAT_SETTINGS) | set(_SECTIONS))
    unknown = sorted(k for k in values if k not in FLAT_SETTINGS and k not in _SECTIONS)
    if unknown:
        raise ValueError(
            f"{source}: unknown CID setting(s) {', '.join(unknown)}; allowed: {', '.join(allowed)}"
        )
    sections: dict[str | None, dict[str, Any]] = {}
    for key, value in values.items():
        if key in _SECTIONS and isinstance(value, dict):
            names = {f.name for f in dataclasses.fields(_SECTIONS[key])}
            bad = sorted(set(value) - names)
            if bad:
                raise ValueError(
                    f"{source}: unknown CID setting(s) {', '.join(f'{key}.{b}' for b in bad)}; "
                    f"allowed in {key}: {', '.join(sorted(names))}"
                )
            sections.setdefault(key, {}).update({f: _clean(f, v) for f, v in value.items()})
        elif key in _SECTIONS:
            sections.setdefault(None, {})[key] = value
        else:
            section, field = FLAT_SETTINGS[key]
            sections.setdefault(section, {})[field] = _clean(field, value)
    top = dict(sections.pop(None, {}))
    for section, fields in sections.items():
        assert section is not None  # the top-level entries were popped above
        top[section] = dataclasses.replace(top.get(section, getattr(config, section)), **fields)
    return dataclasses.replace(config, **top)


def config_from_dict(values: dict[str, Any], source: str = "config") -> CIDConfig:
    """A `CIDConfig` from a mapping of settings (see `with_settings`) over the defaults."""
    return with_settings(CIDConfig(), values, source)


def load_config(name_or_path: str | os.PathLike = "cid", **overrides: Any) -> CIDConfig:
    """Read a planner config (a name in `configs/planners/` or a YAML path) plus overrides.

    Raises:
      FileNotFoundError: no such config.
      ValueError: unknown keys or bad values (named).
    """
    path, values = read_planner_config(name_or_path)
    return config_from_dict({**values, **overrides}, source=str(path))
