"""Static settings of the CID POMDP model and of the IS-DESPOT search that solves it.

`CIDConfig` is a frozen (hashable) dataclass: it fixes shapes (K scenarios, depth) and
control flow, so it is a static argument of every jitted function. Style-indexed tuples
follow `cidjax.types.Style` order: (NORMAL, LONGITUDINALLY_ERRATIC, LATERALLY_ERRATIC,
BOTH_ERRATIC). `load_config` reads `configs/planners/<name>.yaml` (unknown keys are
errors) and applies keyword overrides.
"""

from __future__ import annotations

import dataclasses
import math
import os
from typing import Any

from cidjax.planning import PLANNER_CONFIG_DIR, read_planner_config
from cidjax.types import NUM_STYLES

CONFIG_DIR = PLANNER_CONFIG_DIR
"""Where the shipped planner configs live (`configs/planners/` via the package symlink)."""


@dataclasses.dataclass(frozen=True)
class CIDConfig:
    """Settings of the CID model and search (all static; units in the field comments)."""

    # --- search (IS-DESPOT names) ---
    num_scenarios: int = 128  # K, sampled scenarios per decision
    depth: int = 20  # D, search depth in 0.25 s steps (20 = 5 s horizon)
    discount: float = 0.95  # gamma
    pruning: float = 0.1  # lambda, regularisation per policy-tree node
    gap_xi: float = 0.95  # xi, target gap fraction at the root
    num_trials: int = 64  # trial budget per decision (deterministic given the key)
    max_nodes: int = 1024  # belief-node capacity of the search tree
    use_importance: bool = True  # IS-DESPOT (True) or plain DESPOT (False)
    max_exo_vehicles: int = 6  # the planner models the ego + this many nearest vehicles
    rollout_steps: int = 6  # default-policy rollout length; the rest of the horizon is
    # valued by `leaf_value` (the leaf's lane + speed reward held for the steps left)
    leaf_tail_steps: int = 0  # steps past `depth` that leaf values and upper bounds cover
    leaf_conflict_steps: int = 0  # steps over which a leaf checks the lane change under
    # way for a collision (`model.lane_change_conflict`); 0 = no check
    lane_change_margin: float = 0.0  # a lane change must beat LANE_KEEP's lower bound by
    # this much (reward units) to be chosen; 0 = DESPOT's rule (best lower bound)

    # --- observation discretisation (DESPOT branching key) ---
    obs_position_resolution: float = 2.0  # m
    obs_speed_resolution: float = 1.0  # m/s

    # --- predictor (paper IV-B-4) ---
    a_max: float = 3.0  # m/s^2, eq. 3
    longitudinal_time: float = 2.0  # t1 s, end time of the quartic (eq. 4)
    lane_change_time: float = 3.0  # s, lateral quintic duration for one lane width
    min_lateral_time: float = 1.0  # s, shortest lateral quintic (re-fitted every step)
    exo_d_safe: tuple[float, ...] = (10.0, 4.0, 7.0, 4.0)  # m per style: smaller if erratic
    sigma_lon: tuple[float, ...] = (0.05, 0.6, 0.05, 0.6)  # m per step, eq. 5, by style
    sigma_lat: tuple[float, ...] = (0.02, 0.02, 0.3, 0.3)  # m per step, eq. 5, by style

    # --- ego speed rule: d_safe grows with the believed erratic-ness of its leader ---
    ego_a_max: float = 2.0  # m/s^2, eq. 3 for the ego (the world's ego.a_max)
    ego_longitudinal_time: float = 0.5  # s, t1 of the ego's quartic (world's ego.lon_horizon_s)
    ego_max_accel: float = 3.0  # m/s^2, actuator limits (the world's ego.max_accel, max_decel)
    ego_max_decel: float = 8.0
    ego_d_safe: float = 8.0  # m, behind a normal driver (the world's ego.d_safe)
    ego_d_safe_lon_erratic: float = 8.0  # m added times P(longitudinally erratic)
    ego_d_safe_lat_erratic: float = 4.0  # m added times P(laterally erratic)
    lateral_threat_probability: float = 0.5  # P(lat. erratic) from which a vehicle in an
    # adjacent lane ahead counts as a leader of the ego (it may swerve in); beliefs reach
    # exactly 1.0 in float32, so only a value above 1 turns the rule off

    # --- reward (paper IV-B-5) ---
    lane_weight: float = 100.0
    speed_weight: float = 20.0
    collision_weight: float = 1000.0
    collision_distance: float = 4.0  # m, d in -1000 max((4 - d)^2, 1)
    # Route-aware lane term (a cidjax choice, see docs/cid.md): the lane term has its full
    # weight within `route_lane_distance` m of the goal and `route_lane_factor` times it
    # farther away. route_lane_factor = 1 is the paper's reward read literally.
    route_lane_distance: float = 150.0  # m before goal_x
    route_lane_factor: float = 1.0  # in [0, 1]

    # --- importance proposal q (paper IV-C) ---
    proposal_range: float = 25.0  # m, erratic vehicles closer than this to the ego are biased
    proposal_shift: float = 0.5  # noise mean shift toward the ego, in units of sigma
    style_mix: float = 0.3  # root proposal: q(style) = (1 - mix) p + mix * uniform(erratic)

    @property
    def value_steps(self) -> int:
        """Steps from the root that values cover: the search depth plus the leaf tail."""
        return self.depth + self.leaf_tail_steps

    def __post_init__(self) -> None:
        def positive_int(name: str) -> None:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
                raise ValueError(f"CIDConfig.{name} must be an integer > 0, got {value!r}")

        for name in (
            "num_scenarios",
            "depth",
            "num_trials",
            "max_nodes",
            "rollout_steps",
            "max_exo_vehicles",
        ):
            positive_int(name)
        for name in ("leaf_tail_steps", "leaf_conflict_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"CIDConfig.{name} must be an integer >= 0, got {value!r}")
        if self.leaf_conflict_steps > self.value_steps:
            raise ValueError(
                f"CIDConfig.leaf_conflict_steps ({self.leaf_conflict_steps}) must be at most "
                f"depth + leaf_tail_steps ({self.value_steps})"
            )
        if not 0.0 < self.discount <= 1.0:
            raise ValueError(f"CIDConfig.discount must be in (0, 1], got {self.discount!r}")
        if not 0.0 < self.gap_xi <= 1.0:
            raise ValueError(f"CIDConfig.gap_xi must be in (0, 1], got {self.gap_xi!r}")
        if not 0.0 <= self.style_mix < 1.0:
            raise ValueError(f"CIDConfig.style_mix must be in [0, 1), got {self.style_mix!r}")
        for name in (
            "pruning",
            "lane_change_margin",
            "ego_d_safe_lon_erratic",
            "ego_d_safe_lat_erratic",
            "proposal_shift",
            "proposal_range",
        ):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"CIDConfig.{name} must be a finite number >= 0, got {value!r}")
        for name in (
            "obs_position_resolution",
            "obs_speed_resolution",
            "a_max",
            "longitudinal_time",
            "ego_a_max",
            "ego_longitudinal_time",
            "ego_max_accel",
            "ego_max_decel",
            "lane_change_time",
            "min_lateral_time",
            "ego_d_safe",
            "collision_distance",
        ):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0:
                raise ValueError(f"CIDConfig.{name} must be a finite number > 0, got {value!r}")
        if not 0.0 <= self.route_lane_factor <= 1.0:
            raise ValueError(
                f"CIDConfig.route_lane_factor must be in [0, 1], got {self.route_lane_factor!r}"
            )
        if not self.route_lane_distance >= 0:
            raise ValueError(
                f"CIDConfig.route_lane_distance must be >= 0 m, got {self.route_lane_distance!r}"
            )
        if not self.lateral_threat_probability >= 0.0:
            raise ValueError(
                "CIDConfig.lateral_threat_probability must be >= 0 (above 1: the rule is "
                f"off), got {self.lateral_threat_probability!r}"
            )
        for name in ("exo_d_safe", "sigma_lon", "sigma_lat"):
            values = getattr(self, name)
            if not isinstance(values, tuple) or len(values) != NUM_STYLES:
                raise ValueError(
                    f"CIDConfig.{name} must be {NUM_STYLES} numbers, one per style "
                    f"(NORMAL, LONGITUDINALLY_ERRATIC, LATERALLY_ERRATIC, BOTH_ERRATIC), "
                    f"got {values!r}"
                )
            if not all(math.isfinite(v) and v >= 0 for v in values):
                raise ValueError(f"CIDConfig.{name} must be finite and >= 0, got {values!r}")
        if min(self.sigma_lon + self.sigma_lat) <= 0:
            raise ValueError("CIDConfig.sigma_lon and sigma_lat must be > 0 for every style")


_FIELDS = {f.name: f for f in dataclasses.fields(CIDConfig)}
_TUPLE_FIELDS = {"exo_d_safe", "sigma_lon", "sigma_lat"}


def config_from_dict(values: dict[str, Any], source: str = "config") -> CIDConfig:
    """A `CIDConfig` from a mapping; unknown keys -> ValueError naming them and `source`."""
    unknown = sorted(set(values) - set(_FIELDS))
    if unknown:
        raise ValueError(
            f"{source}: unknown CID setting(s) {', '.join(unknown)}; "
            f"allowed: {', '.join(sorted(_FIELDS))}"
        )
    clean = {k: tuple(float(x) for x in v) if k in _TUPLE_FIELDS else v for k, v in values.items()}
    return CIDConfig(**clean)


def load_config(name_or_path: str | os.PathLike = "cid", **overrides: Any) -> CIDConfig:
    """Read a planner config (a name in `configs/planners/` or a YAML path) plus overrides.

    Raises:
      FileNotFoundError: no such config.
      ValueError: unknown keys or bad values (named).
    """
    path, values = read_planner_config(name_or_path)
    return config_from_dict({**values, **overrides}, source=str(path))
