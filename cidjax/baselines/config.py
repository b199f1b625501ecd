"""Static settings of the rule-based baselines, read from `configs/planners/<name>.yaml`.

`ReactiveConfig` and `SimMobilityConfig` are frozen (hashable) dataclasses, so a planner
holding one can be closed over by `jax.jit`. Every key of the YAML must be a field
(unknown keys are errors), missing keys are errors too: the shipped files are the
defaults. Keyword overrides replace single fields. Units: m, s, m/s, m/s^2.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable
from typing import Any, TypeVar

from cidjax.errors import UserError
from cidjax.planning import PLANNER_CONFIG_DIR, read_planner_config

CONFIG_DIR = PLANNER_CONFIG_DIR
"""Where the shipped planner configs live (`configs/planners/` via the package link)."""


@dataclasses.dataclass(frozen=True)
class ReactiveConfig:
    """The reactive controller (distance rules; see `cidjax.baselines.reactive`).

    Attributes:
      desired_speed_factor: desired speed as a fraction of the road's speed limit.
      stop_gap_m: gap ahead (m, bumper to bumper) under which the target speed is 0.
      near_gap_m, near_headway_s: slow down while the gap < near_gap_m + near_headway_s * v.
      far_gap_m, far_headway_s: speed up to the desired speed while the gap >=
        far_gap_m + far_headway_s * v; keep the current speed in between.
      brake_decel: m/s^2 (> 0), rate of the slowdown; accel: m/s^2 (> 0), of the speed-up.
      block_gap_m, block_headway_s, speed_margin: the lane is blocked when the gap <
        block_gap_m + block_headway_s * v and what is ahead is slower than the desired
        speed minus speed_margin (m/s).
      side_lead_gap_m, side_lead_headway_s: a side lane is clear ahead when its lead gap
        >= side_lead_gap_m + side_lead_headway_s * v.
      side_lag_gap_m, side_lag_time_gap_s, side_lag_headway_s: and clear behind when its
        lag gap >= side_lag_gap_m + side_lag_time_gap_s * v_lag + side_lag_headway_s *
        max(0, v_lag - v).
      min_lane_room_m: never change into a lane that drops within this distance.
      lane_margin_m: lateral overlap (m) above which a vehicle counts in a lane.
      lateral_lookahead_s: a vehicle also counts in the lanes it would overlap within this
        time at its current lateral speed (s; 0 = only where it is now).
      min_time_between_changes_s: s between two lane-change commands.
      return_to_destination: when not blocked, move toward the destination lane whenever
        that side is clear and not blocked itself.
      destination_stop_distance_m: within this distance of the goal per lane still to
        cross, outside the destination lane, the goal is a stopped obstacle in the ego's
        lane (it slows down and waits for a gap rather than pass the goal in a wrong lane).
      command_horizon_s: s over which a speed change is commanded (target = v + a * this;
        the world's ego reaches a TARGET_SPEED over its `lon_horizon_s`, 2 s by default).
    """

    desired_speed_factor: float
    stop_gap_m: float
    near_gap_m: float
    near_headway_s: float
    far_gap_m: float
    far_headway_s: float
    brake_decel: float
    accel: float
    block_gap_m: float
    block_headway_s: float
    speed_margin: float
    side_lead_gap_m: float
    side_lead_headway_s: float
    side_lag_gap_m: float
    side_lag_time_gap_s: float
    side_lag_headway_s: float
    min_lane_room_m: float
    lane_margin_m: float
    lateral_lookahead_s: float
    min_time_between_changes_s: float
    return_to_destination: bool
    destination_stop_distance_m: float
    command_horizon_s: float

    def __post_init__(self) -> None:
        _check_numbers(
            self, positive=("desired_speed_factor", "brake_decel", "accel", "command_horizon_s")
        )
        if not self.stop_gap_m <= self.near_gap_m <= self.far_gap_m:
            raise UserError(
                "ReactiveConfig: need stop_gap_m <= near_gap_m <= far_gap_m, got "
                f"{self.stop_gap_m}, {self.near_gap_m}, {self.far_gap_m}"
            )
        if self.near_headway_s > self.far_headway_s:
            raise UserError(
                f"ReactiveConfig: near_headway_s={self.near_headway_s} must be <= "
                f"far_headway_s={self.far_headway_s}"
            )


GAP_PARAMETER_NAMES = ("beta0", "beta_dv", "beta_dv_neg", "beta_dv_pos", "sigma")
"""Order of a critical-gap parameter list: ln G = beta0 + beta_dv dv + beta_dv_neg
min(0, dv) + beta_dv_pos max(0, dv) + sigma eps (Ahmed 1996)."""

CF_PARAMETER_NAMES = ("alpha", "beta", "gamma", "lambda")
"""Order of a car-following parameter list: a = alpha v^beta / g^gamma |dv|^lambda."""


@dataclasses.dataclass(frozen=True)
class SimMobilityConfig:
    """The SimMobility-like MITSIM driver (see `cidjax.baselines.simmobility`).

    Attributes:
      desired_speed_factor: desired speed as a fraction of the road's speed limit.
      max_accel, normal_decel, max_decel: m/s^2 (> 0): free-flow acceleration, normal
        and maximum braking.
      headway_upper_s, headway_lower_s: time-headway thresholds (s) of the free-flow /
        car-following / emergency regimes (lower < upper).
      cf_accel, cf_decel: (alpha, beta, gamma, lambda) of the car-following regime when the
        leader is faster / slower (`CF_PARAMETER_NAMES`; SI units, alpha signed).
      min_response_distance_m: floor of the normal stopping distance v^2 / (2 normal_decel)
        within which the free-flow regime already brakes toward the leader's speed.
      satisfied_gap_m: no discretionary lane change while the gap ahead is at least this.
      speed_indifference: m/s; nor while what is ahead is no slower than the desired
        speed minus this.
      dlc_lead, dlc_lag, mlc_lead, mlc_lag: critical-gap parameters (`GAP_PARAMETER_NAMES`)
        of discretionary / mandatory changes for the lead and lag gaps (m).
      min_critical_gap_m: floor of every critical gap (m).
      gap_noise_scale: multiplies the sigma eps term (1 = MITSIM's random critical gaps,
        0 = the median gap); eps is drawn from the planner's key each decision.
      mandatory_distance_m: a change toward the destination lane (or away from a lane that
        drops) becomes mandatory this far before the goal (or the drop).
      wait_margin_m: while a mandatory change finds no gap, brake to stop this far before
        the goal / lane end (MITSIM's wait-for-gap).
      min_lane_room_m: never change into a lane that drops within this distance.
      lane_margin_m: lateral overlap (m) above which a vehicle counts in a lane.
      lateral_lookahead_s: a vehicle also counts in the lanes it would overlap within this
        time at its current lateral speed (s; 0 = MITSIM: the lanes it overlaps now).
      min_time_between_changes_s: s between two lane-change commands (MITSIM's minimum
        time in lane, plus the manoeuvre).
      command_horizon_s: s over which the chosen acceleration is commanded (target speed
        = v + a * this; matches the world ego's `lon_horizon_s`).
    """

    desired_speed_factor: float
    max_accel: float
    normal_decel: float
    max_decel: float
    headway_upper_s: float
    headway_lower_s: float
    cf_accel: tuple[float, ...]
    cf_decel: tuple[float, ...]
    min_response_distance_m: float
    satisfied_gap_m: float
    speed_indifference: float
    dlc_lead: tuple[float, ...]
    dlc_lag: tuple[float, ...]
    mlc_lead: tuple[float, ...]
    mlc_lag: tuple[float, ...]
    min_critical_gap_m: float
    gap_noise_scale: float
    mandatory_distance_m: float
    wait_margin_m: float
    min_lane_room_m: float
    lane_margin_m: float
    lateral_lookahead_s: float
    min_time_between_changes_s: float
    command_horizon_s: float

    def __post_init__(self) -> None:
        for name, size in (
            ("cf_accel", 4),
            ("cf_decel", 4),
            ("dlc_lead", 5),
            ("dlc_lag", 5),
            ("mlc_lead", 5),
            ("mlc_lag", 5),
        ):
            value = getattr(self, name)
            names = CF_PARAMETER_NAMES if size == 4 else GAP_PARAMETER_NAMES
            if not isinstance(value, tuple) or len(value) != size:
                raise UserError(
                    f"SimMobilityConfig.{name} must be a list of {size} numbers "
                    f"({', '.join(names)}), got {value!r}"
                )
            if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in value):
                raise UserError(f"SimMobilityConfig.{name} must be finite numbers, got {value}")
            if size == 5 and value[4] < 0:
                raise UserError(f"SimMobilityConfig.{name}: sigma must be >= 0, got {value[4]}")
        _check_numbers(
            self,
            positive=(
                "desired_speed_factor",
                "max_accel",
                "normal_decel",
                "max_decel",
                "headway_upper_s",
                "command_horizon_s",
            ),
        )
        if not self.headway_lower_s < self.headway_upper_s:
            raise UserError(
                f"SimMobilityConfig: headway_lower_s={self.headway_lower_s} must be < "
                f"headway_upper_s={self.headway_upper_s}"
            )
        if self.normal_decel > self.max_decel:
            raise UserError(
                f"SimMobilityConfig: normal_decel={self.normal_decel} must be <= "
                f"max_decel={self.max_decel}"
            )


def _check_numbers(config: Any, positive: tuple[str, ...]) -> None:
    """Every float field finite and >= 0; those in `positive` > 0; bools are bools."""
    kind = type(config).__name__
    for field in dataclasses.fields(config):
        value = getattr(config, field.name)
        if field.type in ("bool", bool):
            if not isinstance(value, bool):
                raise UserError(f"{kind}.{field.name} must be true or false, got {value!r}")
            continue
        if isinstance(value, tuple):
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise UserError(f"{kind}.{field.name} must be a number, got {value!r}")
        if not math.isfinite(value) or value < 0:
            raise UserError(f"{kind}.{field.name} must be finite and >= 0, got {value!r}")
        if field.name in positive and value <= 0:
            raise UserError(f"{kind}.{field.name} must be > 0, got {value!r}")


ConfigT = TypeVar("ConfigT", ReactiveConfig, SimMobilityConfig)


def config_from_dict(cls: type[ConfigT], values: dict[str, Any], source: str = "config"):
    """A `cls` from a mapping; unknown or missing keys -> UserError naming them."""
    fields = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - fields)
    if unknown:
        raise UserError(
            f"{source}: unknown {cls.__name__} setting(s) {', '.join(unknown)}; "
            f"allowed: {', '.join(sorted(fields))}"
        )
    missing = sorted(fields - set(values))
    if missing:
        raise UserError(f"{source}: missing {cls.__name__} setting(s) {', '.join(missing)}")
    clean = {k: tuple(float(x) for x in v) if isinstance(v, list) else v for k, v in values.items()}
    for key, value in clean.items():
        if isinstance(value, int) and not isinstance(value, bool):
            clean[key] = float(value)
    return cls(**clean)


def load_config(cls: type[ConfigT], name_or_path: str | os.PathLike, **overrides: Any):
    """Read a `cls` from a name in `configs/planners/` or a YAML path, plus overrides.

    Raises:
      FileNotFoundError: no such config file.
      UserError (a ValueError): unknown / missing keys or bad values (named).
    """
    path, values = read_planner_config(name_or_path)
    return config_from_dict(cls, {**values, **overrides}, source=str(path))


PlannerT = TypeVar("PlannerT")


def baseline_factory(
    planner_cls: Callable[..., PlannerT], config_cls: type[ConfigT], config_name: str
) -> Callable[..., PlannerT]:
    """The planner factory `make_<config_name>_planner(**overrides)`: `planner_cls` with
    `configs/planners/<config_name>.yaml` plus `overrides` (`config_cls` fields), or
    `config=` a ready `config_cls` (overrides then replace its fields)."""

    def make(**overrides: Any) -> PlannerT:
        config = overrides.pop("config", None)
        if config is None:
            config = load_config(config_cls, config_name, **overrides)
        elif overrides:
            unknown = sorted(set(overrides) - {f.name for f in dataclasses.fields(config_cls)})
            if unknown:
                raise UserError(f"unknown {config_cls.__name__} setting(s) {', '.join(unknown)}")
            config = dataclasses.replace(config, **overrides)
        if not isinstance(config, config_cls):
            raise UserError(f"config must be a {config_cls.__name__}, got {type(config).__name__}")
        return planner_cls(config=config)

    make.__name__ = make.__qualname__ = f"make_{config_name}_planner"
    make.__module__ = planner_cls.__module__
    make.__doc__ = (
        f"`{config_name}`: the planner with `configs/planners/{config_name}.yaml` plus "
        f"`overrides` (`{config_cls.__name__}` fields), or `config=` a ready "
        f"`{config_cls.__name__}`."
    )
    return make
