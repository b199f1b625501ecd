"""cidjax's four driving styles as highway-env vehicles (subclasses of its `IDMVehicle`).

Use them through highway-env's own setting, e.g. ::

    env = gymnasium.make("highway-v0", config={
        "other_vehicles_type": "cidjax.external.highway_env.vehicles.LonErraticVehicle"})

or mix them into any scene after `reset` with `apply_style_mix(env, fractions, rng)`
(`cidjax evaluate --world highway-env` does: 30 % erratic drivers in `erratic` traffic).

Every parameter comes from cidjax's world config (`configs/world/default.yaml`, sections
`normal`, `lon_erratic`, `lat_erratic`); ranges are sampled per vehicle from the road's
`np_random` when the vehicle is made and again by `randomize_behavior` (which highway-v0
calls), so a seeded `env.reset(seed=...)` gives the same drivers.

- `NormalVehicle`: IDM + MOBIL with cidjax's normal parameters (time headway, jam gap,
  comfortable acceleration and deceleration, politeness, lane-change threshold, safe
  braking, MOBIL period = `lc_cooldown_s`).
- `LonErraticVehicle`: stays in its lane; random hard braking, hard acceleration and
  speed jumps (cidjax's `lon_erratic` manoeuvres), bounded by an emergency IDM that keeps
  it off the car ahead.
- `LatErraticVehicle`: IDM speed; oscillates in its lane and starts lane changes at
  random to an adjacent lane with no gap check, over a short cosine profile, aborting
  some half-way (cidjax's `lat_erratic`).
- `BothErraticVehicle`: both.

The lateral motion of the erratic drivers is cidjax's world's (a cosine lane-change
profile plus an in-lane sinusoid, tracked with natural frequency `lat_omega`), turned
into a steering angle through the kinematic bicycle model highway-env integrates.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.objects import Obstacle

from cidjax.types import Style
from cidjax.world.config import WorldConfig, default_world_config

_MAX_HEADING_OFFSET = np.pi / 4
"""rad: largest heading a lateral controller asks for relative to its lane."""
_MAX_STEERING = np.pi / 4
"""rad: steering limit of a vehicle without one of its own (the ego's `Vehicle`)."""
_HEADING_TAU = 0.2
"""s: time constant of the heading loop of `steering_for_lateral_speed`."""


@functools.cache
def _config() -> WorldConfig:
    return default_world_config()


def _uniform(rng, bounds) -> float:
    lo, hi = bounds
    if rng is None:
        return 0.5 * (lo + hi)
    return float(rng.uniform(lo, hi))


def blocked_ahead(road, vehicle, within_m: float = 20.0) -> bool:
    """Whether the next thing ahead of `vehicle` in its lane, within `within_m` m, is an
    obstacle (the end of merge-v0's merge lane) or a crashed car: what a car can stand
    behind for ever, since highway-env's `IDMVehicle` never changes lanes below 1 m/s."""
    front, _ = road.neighbour_vehicles(vehicle)
    if front is None or vehicle.lane_distance_to(front) > within_m:
        return False
    return isinstance(front, Obstacle) or bool(getattr(front, "crashed", False))


def steering_for_lateral_speed(vehicle, lateral_speed: float, lane_heading: float) -> float:
    """Steering angle (rad) that turns `vehicle` toward `lateral_speed` m/s across a lane
    of heading `lane_heading` rad (highway-env frame: + = to the right), through the
    kinematic bicycle model (heading rate = v sin(beta) / (L / 2), tan(delta) = 2 tan(beta))."""
    speed = max(float(vehicle.speed), 0.5)
    offset = np.arcsin(np.clip(lateral_speed / speed, -1.0, 1.0))
    heading_ref = lane_heading + np.clip(offset, -_MAX_HEADING_OFFSET, _MAX_HEADING_OFFSET)
    error = (heading_ref - vehicle.heading + np.pi) % (2.0 * np.pi) - np.pi
    rate = error / _HEADING_TAU
    beta = np.arcsin(np.clip(rate * 0.5 * vehicle.LENGTH / speed, -1.0, 1.0))
    delta = np.arctan(2.0 * np.tan(beta))
    limit = getattr(vehicle, "MAX_STEERING_ANGLE", _MAX_STEERING)
    return float(np.clip(delta, -limit, limit))


class NormalVehicle(IDMVehicle):
    """cidjax's NORMAL style: IDM + MOBIL with the `normal` parameters of the world config."""

    STYLE = Style.NORMAL
    RENDER_COLOR: tuple[int, int, int] = (138, 43, 226)
    """highway-env's rendering colour (RGB): cidjax's renderer's style colours."""

    def __init__(self, road, position, *args, **kwargs):
        super().__init__(road, position, *args, **kwargs)
        self._sample_style(getattr(road, "np_random", None))

    @property
    def color(self):
        """What highway-env's renderer draws this vehicle in (None when crashed: red)."""
        if getattr(self, "crashed", False):
            return None
        return getattr(self, "_color", None) or self.RENDER_COLOR

    @color.setter
    def color(self, value) -> None:
        self._color = value

    def randomize_behavior(self) -> None:
        """Draw this vehicle's parameters from the config ranges (the road's `np_random`)."""
        self._sample_style(self.road.np_random)

    def _sample_style(self, rng) -> None:
        n = _config().normal
        self.TIME_WANTED = _uniform(rng, n.time_headway)
        self.DISTANCE_WANTED = _uniform(rng, n.min_gap) + self.LENGTH
        self.COMFORT_ACC_MAX = _uniform(rng, n.max_accel)
        self.COMFORT_ACC_MIN = -_uniform(rng, n.comfort_decel)
        self.POLITENESS = _uniform(rng, n.politeness)
        self.LANE_CHANGE_MIN_ACC_GAIN = _uniform(rng, n.lc_threshold)
        self.LANE_CHANGE_MAX_BRAKING_IMPOSED = _uniform(rng, n.safe_decel)
        self.LANE_CHANGE_DELAY = n.lc_cooldown_s
        self.DELTA = n.idm_delta
        self.ACC_MAX = n.max_decel


class LonErraticVehicle(NormalVehicle):
    """cidjax's LONGITUDINALLY_ERRATIC style: in-lane hard braking, boosts, speed jumps."""

    STYLE = Style.LONGITUDINALLY_ERRATIC
    RENDER_COLOR = (255, 212, 0)
    LON_ERRATIC = True

    def __init__(self, road, position, *args, **kwargs):
        super().__init__(road, position, *args, **kwargs)
        self.enable_lane_change = False
        self._rng = getattr(road, "np_random", None) or np.random.default_rng(0)
        self._new_maneuver()

    def _sample_style(self, rng) -> None:
        super()._sample_style(rng)
        lon = _config().lon_erratic
        self.event_rate = _uniform(rng, lon.event_rate)
        self.brake = _uniform(rng, lon.brake)
        self.boost = _uniform(rng, lon.boost)
        self.speed_lo = _uniform(rng, lon.speed_lo)
        self.speed_hi = _uniform(rng, lon.speed_hi)

    def _new_maneuver(self) -> None:
        lon = _config().lon_erratic
        u = self._rng.uniform()
        if u < lon.p_brake:
            self.maneuver = "brake"
        else:
            self.maneuver = "boost" if u < lon.p_brake + lon.p_boost else "jump"
        duration = self._rng.exponential(1.0 / self.event_rate)
        self.maneuver_left_s = float(np.clip(duration, 0.3, 6.0))
        self.jump_speed = self._desired() * self._rng.uniform(self.speed_lo, self.speed_hi)

    def _desired(self) -> float:
        return max(float(self.target_speed), 1.0)

    def _maneuver_accel(self) -> float:
        lon = _config().lon_erratic
        v0, v = self._desired(), float(self.speed)
        lo, hi = self.speed_lo * v0, self.speed_hi * v0

        def toward(target: float) -> float:
            return float(np.clip(lon.speed_gain * (target - v), -self.brake, self.boost))

        if self.maneuver == "brake":
            return -self.brake if v > lo else toward(lo)
        if self.maneuver == "boost":
            return self.boost if v < hi else toward(hi)
        return toward(self.jump_speed)

    def _emergency_accel(self) -> float:
        """IDM with cidjax's emergency headway and gap and no free-road term (m/s^2)."""
        lon = _config().lon_erratic
        front, _ = self.road.neighbour_vehicles(self, self.lane_index)
        if front is None:
            return np.inf
        gap = max(self.lane_distance_to(front) - 0.5 * (self.LENGTH + front.LENGTH), 0.1)
        v = max(float(self.speed), 0.0)
        dv = v - float(front.speed)
        dynamic = v * lon.time_headway + v * dv / (2 * np.sqrt(self.boost * self.brake))
        s_star = lon.min_gap + max(0.0, dynamic)
        return float(self.boost * (1.0 - (s_star / gap) ** 2))

    def act(self, action=None) -> None:
        super().act(action)
        if self.crashed:
            return
        accel = min(self._maneuver_accel(), self._emergency_accel())
        self.action["acceleration"] = float(max(accel, -_config().normal.max_decel))

    def step(self, dt: float) -> None:
        self.maneuver_left_s -= dt
        if self.maneuver_left_s <= 0.0:
            self._new_maneuver()
        super().step(dt)


class LatErraticVehicle(NormalVehicle):
    """cidjax's LATERALLY_ERRATIC style: in-lane oscillation, random lane changes with no
    gap check (some aborted), IDM speed."""

    STYLE = Style.LATERALLY_ERRATIC
    RENDER_COLOR = (255, 255, 255)
    target_lane_index: Any

    def __init__(self, road, position, *args, **kwargs):
        super().__init__(road, position, *args, **kwargs)
        self.enable_lane_change = False
        self._lat_rng = getattr(road, "np_random", None) or np.random.default_rng(0)
        self.phase = float(self._lat_rng.uniform(0.0, 2.0 * np.pi))
        self.change_from = None
        self.change_elapsed = 0.0
        self.change_abort_at = np.inf

    def _sample_style(self, rng) -> None:
        super()._sample_style(rng)
        lat = _config().lat_erratic
        self.osc_amplitude = _uniform(rng, lat.osc_amplitude)
        self.osc_frequency = _uniform(rng, lat.osc_frequency)
        self.lat_event_rate = _uniform(rng, lat.event_rate)
        self.abort_prob = _uniform(rng, lat.abort_prob)
        self.change_duration = _uniform(rng, lat.lc_duration)
        self.lat_omega = _uniform(rng, lat.lat_omega)

    def _start_change(self) -> None:
        sides = [
            lane
            for lane in self.road.network.side_lanes(self.lane_index)
            if self.road.network.get_lane(lane).is_reachable_from(self.position)
        ]
        if not sides or abs(self.speed) < 1.0:
            return
        self.change_from = self.target_lane_index
        self.target_lane_index = sides[int(self._lat_rng.integers(len(sides)))]
        self.change_elapsed = 0.0
        lo, hi = _config().lat_erratic.abort_fraction
        aborts = self._lat_rng.uniform() < self.abort_prob
        frac = lo + (hi - lo) * self._lat_rng.uniform()
        self.change_abort_at = frac * self.change_duration if aborts else np.inf

    def step(self, dt: float) -> None:
        self.phase += 2.0 * np.pi * self.osc_frequency * dt
        if self.change_from is None:
            if self._lat_rng.uniform() < 1.0 - np.exp(-self.lat_event_rate * dt):
                self._start_change()
        else:
            self.change_elapsed += dt
            if self.change_elapsed >= self.change_abort_at:
                # Turn back: the change now runs from where it is to the lane it left.
                self.change_from, self.target_lane_index = self.target_lane_index, self.change_from
                self.change_elapsed = self.change_duration - self.change_abort_at
                self.change_abort_at = np.inf
            elif self.change_elapsed >= self.change_duration:
                self.change_from = None
        super().step(dt)

    def _lateral_reference(self, lane) -> tuple[float, float]:
        """(offset m, rate m/s) from the centre of `lane` the vehicle should be at now."""
        offset = self.osc_amplitude * np.sin(self.phase)
        rate = self.osc_amplitude * 2.0 * np.pi * self.osc_frequency * np.cos(self.phase)
        if self.change_from is not None:
            start = self.road.network.get_lane(self.change_from)
            s, _ = start.local_coordinates(self.position)
            span = -lane.local_coordinates(start.position(s, 0.0))[1]
            u = float(np.clip(self.change_elapsed / self.change_duration, 0.0, 1.0))
            offset -= span * 0.5 * (1.0 + np.cos(np.pi * u))
            rate += span * 0.5 * np.pi / self.change_duration * np.sin(np.pi * u)
        return offset, rate

    def act(self, action=None) -> None:
        super().act(action)
        if self.crashed:
            return
        lane = self.road.network.get_lane(self.target_lane_index)
        s, lateral = lane.local_coordinates(self.position)
        offset, rate = self._lateral_reference(lane)
        command = rate + self.lat_omega * (offset - lateral)
        heading = lane.heading_at(s + self.speed * 0.1)
        self.action["steering"] = steering_for_lateral_speed(self, command, heading)


class BothErraticVehicle(LatErraticVehicle, LonErraticVehicle):
    """cidjax's BOTH_ERRATIC style: the longitudinal and the lateral erratic behaviour."""

    STYLE = Style.BOTH_ERRATIC
    RENDER_COLOR = (255, 140, 0)


STYLE_CLASSES: dict[str, type[IDMVehicle]] = {
    "normal": NormalVehicle,
    "lon_erratic": LonErraticVehicle,
    "lat_erratic": LatErraticVehicle,
    "both_erratic": BothErraticVehicle,
}
"""cidjax style name -> highway-env vehicle class (the names of the world config)."""


def vehicle_path(style: str) -> str:
    """The dotted path of a style's class, for highway-env's `other_vehicles_type`."""
    from cidjax.errors import UserError

    if style not in STYLE_CLASSES:
        raise UserError(f"unknown driving style {style!r}; allowed: {', '.join(STYLE_CLASSES)}")
    return f"{__name__}.{STYLE_CLASSES[style].__name__}"


def apply_style_mix(env, fractions: dict[str, float], rng: np.random.Generator) -> list[str]:
    """Give every vehicle of `env` (but the ego) a cidjax style drawn from `fractions`
    (style name -> probability; the rest stays as it is), in place, right after
    `env.reset`. Returns the style name of each road vehicle (`"ego"` for the ego,
    `"env"` for one left unchanged), in `env.unwrapped.road.vehicles` order."""
    from cidjax.errors import UserError

    unknown = sorted(set(fractions) - set(STYLE_CLASSES))
    if unknown:
        raise UserError(f"unknown driving style(s) {unknown}; allowed: {', '.join(STYLE_CLASSES)}")
    total = float(sum(fractions.values()))
    if any(p < 0 for p in fractions.values()) or total > 1.0 + 1e-9:
        raise UserError(f"style fractions must be >= 0 and sum to <= 1, got {fractions}")
    base = env.unwrapped
    names = list(fractions)
    cumulative = np.cumsum([fractions[n] for n in names])
    labels = []
    for i, vehicle in enumerate(base.road.vehicles):
        if vehicle is base.vehicle:
            labels.append("ego")
            continue
        u = rng.uniform()
        pick = int(np.searchsorted(cumulative, u, side="right"))
        if pick >= len(names):
            labels.append("env")
            continue
        styled = STYLE_CLASSES[names[pick]].create_from(vehicle)
        base.road.vehicles[i] = styled
        labels.append(names[pick])
    return labels
