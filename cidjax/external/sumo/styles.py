"""cidjax's four driving styles in SUMO: vTypes of SUMO's own models, plus TraCI commands.

**Normal drivers are SUMO's.** Car following is SUMO's Krauss model (its default, with
`sigma` speed noise) and lane changing the SL2015 sublane model (continuous lateral
motion at `--lateral-resolution` <= 0.5 m). Heterogeneity comes from a SUMO
`vTypeDistribution` of `NORMAL_TYPES` vTypes drawn per episode from `NORMAL_RANGES`;
SUMO picks each normal vehicle's vType from it with its own seeded generator. The
scenario's desired speed (or `world.normal.desired_speed_factor` x the limit) becomes the
vehicle's `speedFactor`. Nothing of cidjax's IDM/MOBIL is used.

**Erratic styles** get their own vType (SUMO parameters where SUMO has one) and a TraCI
controller, `ErraticDrivers`, for what SUMO has no parameter for. Every number comes
from `configs/world/*.yaml` (the same ranges as cidjax's world, drawn per vehicle with
the episode's generator and scaled by the scenario's `intensity`):

- longitudinally erratic: `sigma` `LON_SIGMA` (SUMO's dawdling), `tau` and `minGap` of
  `lon_erratic.time_headway` / `min_gap` (the short emergency following), `accel` and
  `decel` = boost and brake; no discretionary lane changes (`lcSpeedGain`,
  `lcCooperative`, `lcKeepRight` 0). TraCI: cidjax's manoeuvre process (exponential
  durations at `event_rate`): a hard brake is `slowDown` to speed_lo x desired at the
  brake rate, a boost `setSpeed` to speed_hi x desired, a speed jump `setSpeed` to a
  random target; SUMO's safe speed (speed mode 31) still keeps it off the car ahead.
- laterally erratic: `lcSigma` `LAT_LC_SIGMA` (lateral wander), `lcImpatience` 1,
  `lcAssertive` `LAT_ASSERTIVE` and `lcCooperative` 0 (accepts any gap), `maxSpeedLat`
  `LAT_MAX_SPEED`, `lcAccelLat` = `lat_erratic.max_lat_accel`, and lane-change mode
  `LAT_ERRATIC_LC_MODE` (SUMO's own strategic and speed-gain changes, with those
  parameters, and its sublane motion; TraCI's requests without regard for others).
  TraCI: the in-lane oscillation (`osc_amplitude`, `osc_frequency`) and lane
  changes to a random adjacent lane at `event_rate` with no gap check, along cidjax's
  cosine profile over `lc_duration`, turned back with `abort_prob` at `abort_fraction`
  of the way, each as `changeSublane` toward the profile's next position every 0.25 s.
- both erratic: both.
- style switches (scenario 5): at `switch_time_s` the vehicle gets a normal vType of the
  distribution (`setType`), SUMO's default lane-change mode and free speed.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from cidjax.types import STEP_SECONDS, Style
from cidjax.world.config import WorldConfig

NORMAL_TYPES = 16
"""vTypes in the normal drivers' `vTypeDistribution` (drawn anew per episode)."""

NORMAL_RANGES: dict[str, tuple[float, float]] = {
    "sigma": (0.0, 0.3),
    "lcSpeedGain": (0.5, 1.5),
    "lcCooperative": (0.5, 1.0),
    "lcAssertive": (1.0, 1.5),
    "lcKeepRight": (0.0, 0.5),
}
"""SUMO-only parameters of the normal vTypes, uniform [lo, hi] (SUMO's defaults: sigma
0.5, lcSpeedGain 1, lcCooperative 1, lcAssertive 1, lcKeepRight 1). The others come
from `world.normal` (see `normal_vtype`)."""

LON_SIGMA = 0.9
"""Krauss dawdling of a longitudinally erratic driver (0 none, 1 most)."""
LAT_LC_SIGMA = 0.4
"""SL2015 `lcSigma` of a laterally erratic driver (lateral positioning noise)."""
LAT_ASSERTIVE = 5.0
"""SL2015 `lcAssertive` of a laterally erratic driver (accepts gaps 5x smaller)."""
LAT_MAX_SPEED = 4.0
"""m/s: `maxSpeedLat` of a laterally erratic driver (cidjax's fastest change: 3 m over
1.2 s peaks at 3.9 m/s)."""
NORMAL_LC_MODE = 0b011001010101
"""SUMO's default lane-change mode (1621), restored when a driver turns normal."""
KEEPS_LANE_LC_MODE = 0b011000000000
"""Lane-change mode of a driver that keeps its lane (`keeps_lane` in a scenario; 1536):
no strategic, cooperative, speed-gain or keep-right changes; sublane motion within the
lane and TraCI's requests as in the default mode."""
LAT_ERRATIC_LC_MODE = 0b010000010001
"""Lane-change mode of a laterally erratic driver (1041): SUMO's strategic and
speed-gain changes (with the assertive, uncooperative parameters above) and its sublane
motion (where `lcSigma` acts) on, cooperative and keep-right changes off, and TraCI's
`changeSublane` requests executed without regard for other drivers (bits 8-9 = 0) and
before SUMO's own sublane wishes."""

EGO_TYPE = "ego"
NORMAL_DIST = "normal"


def _fmt(value: float) -> str:
    return f"{value:.4g}"


def vtype_xml(type_id: str, attrs: dict[str, Any]) -> str:
    """One `<vType>` element."""
    body = " ".join(f'{k}="{_fmt(v) if isinstance(v, float) else v}"' for k, v in attrs.items())
    return f'  <vType id="{type_id}" {body}/>'


def _uniform(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    return float(rng.uniform(bounds[0], bounds[1]))


CAR_FOLLOWING = ("Krauss", "IDM")
"""Car-following models of the normal drivers: SUMO's Krauss (the default) or SUMO's IDM
(with `world.normal.idm_delta` and no `sigma`)."""


def normal_vtype(
    rng: np.random.Generator, config: WorldConfig, lane_width: float, car_following="Krauss"
) -> dict:
    """The attributes of one normal vType: `car_following` (Krauss or IDM) + SL2015,
    `world.normal` ranges for tau (time_headway), minGap, accel (max_accel), decel
    (comfort_decel), emergencyDecel (max_decel), maxSpeedLat (lane width / lc_duration)
    and lcAccelLat (max_lat_accel), `NORMAL_RANGES` for the rest."""
    n = config.normal
    attrs: dict[str, Any] = {
        "vClass": "passenger",
        "carFollowModel": car_following,
        "laneChangeModel": "SL2015",
        "latAlignment": "center",
        "tau": _uniform(rng, n.time_headway),
        "minGap": _uniform(rng, n.min_gap),
        "accel": _uniform(rng, n.max_accel),
        "decel": _uniform(rng, n.comfort_decel),
        "emergencyDecel": float(n.max_decel),
        "maxSpeedLat": lane_width / _uniform(rng, n.lc_duration),
        "lcAccelLat": float(n.max_lat_accel),
        "lcSigma": 0.0,
    }
    for key, bounds in NORMAL_RANGES.items():
        attrs[key] = _uniform(rng, bounds)
    if car_following == "IDM":
        attrs["delta"] = float(n.idm_delta)
        attrs["sigma"] = 0.0
    return attrs


def ego_vtype() -> dict:
    """The ego's vType (its motion comes from cidjax's controller through `moveToXY`)."""
    return {
        "vClass": "passenger",
        "laneChangeModel": "SL2015",
        "accel": 3.0,
        "decel": 8.0,
        "emergencyDecel": 9.0,
        "maxSpeedLat": 10.0,
        "sigma": 0.0,
        "color": "0,255,255",
    }


@dataclasses.dataclass
class Driver:
    """One exo-vehicle's style and erratic parameters (drawn from `world.*` ranges).

    Attributes: slot (index in the observation), style, style_after, switch_time_s,
    desired_speed m/s, intensity, and the erratic parameters of `cidjax.world.config`
    (`lon_*`: event_rate 1/s, brake/boost m/s^2, speed_lo/hi fractions; `lat_*`:
    osc_amplitude m, osc_frequency Hz, event_rate 1/s, abort_prob, lc_duration s,
    abort_fraction).
    """

    slot: int
    style: int
    style_after: int
    switch_time_s: float
    desired_speed: float
    intensity: float
    lon_event_rate: float = 0.0
    lon_brake: float = 0.0
    lon_boost: float = 0.0
    lon_speed_lo: float = 0.0
    lon_speed_hi: float = 0.0
    osc_amplitude: float = 0.0
    osc_frequency: float = 0.0
    lat_event_rate: float = 0.0
    abort_prob: float = 0.0
    lat_lc_duration: float = 0.0
    abort_fraction: float = 0.0
    # controller state
    maneuver_left_s: float = 0.0
    maneuver_target: float = 0.0
    osc_phase: float = 0.0
    lc_from: float = 0.0
    lc_to: float = 0.0
    lc_elapsed: float = 0.0
    lc_abort_at: float = math.inf
    lc_active: bool = False
    anchor_lane: int = 0

    @property
    def lon_erratic(self) -> bool:
        return self.style in (Style.LONGITUDINALLY_ERRATIC, Style.BOTH_ERRATIC)

    @property
    def lat_erratic(self) -> bool:
        return self.style in (Style.LATERALLY_ERRATIC, Style.BOTH_ERRATIC)


def make_driver(
    rng: np.random.Generator,
    slot: int,
    style: int,
    style_after: int,
    switch_time_s: float,
    desired_speed: float,
    intensity: float,
    config: WorldConfig,
) -> Driver:
    """A driver with its erratic parameters drawn uniformly from the world's ranges."""
    lon, lat = config.lon_erratic, config.lat_erratic
    return Driver(
        slot=slot,
        style=int(style),
        style_after=int(style_after),
        switch_time_s=float(switch_time_s),
        desired_speed=float(desired_speed),
        intensity=float(intensity),
        lon_event_rate=_uniform(rng, lon.event_rate),
        lon_brake=_uniform(rng, lon.brake),
        lon_boost=_uniform(rng, lon.boost),
        lon_speed_lo=_uniform(rng, lon.speed_lo),
        lon_speed_hi=_uniform(rng, lon.speed_hi),
        osc_amplitude=_uniform(rng, lat.osc_amplitude),
        osc_frequency=_uniform(rng, lat.osc_frequency),
        lat_event_rate=_uniform(rng, lat.event_rate),
        abort_prob=_uniform(rng, lat.abort_prob),
        lat_lc_duration=_uniform(rng, lat.lc_duration),
        abort_fraction=_uniform(rng, lat.abort_fraction),
        osc_phase=float(rng.uniform(0.0, 2.0 * math.pi)),
    )


def erratic_vtype(driver: Driver, config: WorldConfig, normal: dict) -> dict:
    """The vType of an erratic driver: a normal vType (`normal`) with the SUMO
    parameters of its style (see the module doc)."""
    attrs = dict(normal)
    attrs["carFollowModel"] = "Krauss"  # the erratic styles are defined on Krauss
    attrs.pop("delta", None)
    if driver.lon_erratic:
        attrs.update(
            sigma=LON_SIGMA,
            tau=float(config.lon_erratic.time_headway),
            minGap=float(config.lon_erratic.min_gap),
            accel=driver.lon_boost * driver.intensity,
            decel=driver.lon_brake * driver.intensity,
            lcSpeedGain=0.0,
            lcCooperative=0.0,
            lcKeepRight=0.0,
        )
    if driver.lat_erratic:
        attrs.update(
            lcSigma=LAT_LC_SIGMA,
            lcImpatience=1.0,
            lcAssertive=LAT_ASSERTIVE,
            lcCooperative=0.0,
            maxSpeedLat=LAT_MAX_SPEED,
            lcAccelLat=float(config.lat_erratic.max_lat_accel),
        )
    attrs["emergencyDecel"] = max(float(attrs["emergencyDecel"]), float(attrs["decel"]))
    return attrs


def speed_factor(driver: Driver, speed_limit: float) -> float:
    """SUMO `speedFactor` of a driver: its desired speed over the limit, and room for a
    longitudinally erratic driver's boosts (up to speed_hi x desired)."""
    factor = driver.desired_speed / speed_limit
    if driver.lon_erratic:
        factor *= max(driver.lon_speed_hi, 1.0) * 1.05
    return factor


class ErraticDrivers:
    """The TraCI side of the erratic styles: call `control(traci, t, lanes, ys)` once per
    0.25 s decision, before SUMO's steps of that decision.

    Args:
      drivers: the exo-vehicles (any style; normal ones are left to SUMO).
      vehicle_ids: SUMO id per driver.
      lane_width: m; lane_exists(lane, x) -> bool: where a lane change may go.
      normal_types: ids of the normal vTypes (a switching driver gets one).
      rng: the episode's generator (manoeuvre draws, lane-change sides and aborts).
    """

    def __init__(
        self, drivers, vehicle_ids, lane_width, lane_exists, normal_types, rng, config
    ) -> None:
        self.drivers: list[Driver] = list(drivers)
        self.ids: list[str] = list(vehicle_ids)
        self.lane_width = float(lane_width)
        self.lane_exists = lane_exists
        self.normal_types = list(normal_types)
        self.rng = rng
        self.config = config
        self.started = False

    def style_of(self, slot: int) -> int:
        for d in self.drivers:
            if d.slot == slot:
                return d.style
        return int(Style.NORMAL)

    def start(self, traci) -> None:
        """First call: `LAT_ERRATIC_LC_MODE` for the laterally erratic drivers."""
        for d, vid in zip(self.drivers, self.ids, strict=True):
            if d.lat_erratic:
                traci.vehicle.setLaneChangeMode(vid, LAT_ERRATIC_LC_MODE)
            d.anchor_lane = -1
        self.started = True

    def control(self, traci, time_s: float, present: set[str], poses: dict[str, tuple]) -> None:
        """Issue the TraCI commands of the next 0.25 s.

        `present`: ids in the simulation; `poses[id]` = (x, y, speed) of each, cidjax
        frame (centre m, m, m/s)."""
        if not self.started:
            self.start(traci)
        for d, vid in zip(self.drivers, self.ids, strict=True):
            if vid not in present:
                continue
            if d.style != d.style_after and time_s >= d.switch_time_s:
                self._switch(traci, d, vid)
            x, y, speed = poses[vid]
            if d.lon_erratic:
                self._longitudinal(traci, d, vid, speed)
            if d.lat_erratic:
                self._lateral(traci, d, vid, x, y, speed)

    def _switch(self, traci, d: Driver, vid: str) -> None:
        was_lat = d.lat_erratic
        d.style = d.style_after
        if d.style == Style.NORMAL:
            traci.vehicle.setType(
                vid, self.normal_types[int(self.rng.integers(len(self.normal_types)))]
            )
            traci.vehicle.setSpeed(vid, -1.0)
        if was_lat and not d.lat_erratic:
            traci.vehicle.setLaneChangeMode(vid, NORMAL_LC_MODE)
        elif d.lat_erratic and not was_lat:
            # A switch into a laterally erratic style (its vType has been erratic since 0 s).
            traci.vehicle.setLaneChangeMode(vid, LAT_ERRATIC_LC_MODE)

    def _longitudinal(self, traci, d: Driver, vid: str, speed: float) -> None:
        cfg = self.config.lon_erratic
        d.maneuver_left_s -= STEP_SECONDS
        if d.maneuver_left_s > 0.0:
            return
        rate = max(d.lon_event_rate * d.intensity, 1e-3)
        d.maneuver_left_s = float(np.clip(self.rng.exponential(1.0 / rate), 0.3, 6.0))
        u = float(self.rng.uniform())
        lo, hi = d.lon_speed_lo * d.desired_speed, d.lon_speed_hi * d.desired_speed
        if u < cfg.p_brake:  # hard brake: SUMO's slowDown at the brake rate
            target = lo
            duration = max((speed - target) / max(d.lon_brake * d.intensity, 0.1), STEP_SECONDS)
            traci.vehicle.setSpeed(vid, target)
            if speed > target:
                traci.vehicle.slowDown(vid, target, duration)
        elif u < cfg.p_brake + cfg.p_boost:  # hard boost: setSpeed, SUMO's accel = boost
            traci.vehicle.setSpeed(vid, hi)
        else:  # speed jump to a random target
            traci.vehicle.setSpeed(vid, float(self.rng.uniform(lo, hi)))

    def _lateral(self, traci, d: Driver, vid: str, x: float, y: float, speed: float) -> None:
        w = self.lane_width
        if not d.lc_active:  # SUMO's own changes move it too: anchor where it is
            d.anchor_lane = int(max(np.floor(y / w), 0))
        centre = (d.anchor_lane + 0.5) * w
        if not d.lc_active:
            rate = d.lat_event_rate * d.intensity
            if float(self.rng.uniform()) < 1.0 - math.exp(-rate * STEP_SECONDS):
                ahead = x + speed * d.lat_lc_duration
                options = [
                    lane
                    for lane in (d.anchor_lane + 1, d.anchor_lane - 1)
                    if self.lane_exists(lane, x) and self.lane_exists(lane, ahead)
                ]
                if options:
                    lane = options[int(self.rng.integers(len(options)))]
                    d.lc_active, d.lc_elapsed = True, 0.0
                    d.lc_from, d.lc_to = centre, (lane + 0.5) * w
                    aborts = float(self.rng.uniform()) < d.abort_prob
                    lo, hi = self.config.lat_erratic.abort_fraction
                    frac = lo + (hi - lo) * float(self.rng.uniform())
                    d.lc_abort_at = frac * d.lat_lc_duration if aborts else math.inf
        if d.lc_active:
            d.lc_elapsed += STEP_SECONDS
            if d.lc_elapsed >= d.lc_abort_at:  # turn back: a change toward the old lane
                u = min(d.lc_abort_at / d.lat_lc_duration, 1.0)
                here = d.lc_from + (d.lc_to - d.lc_from) * 0.5 * (1.0 - math.cos(math.pi * u))
                d.lc_from, d.lc_to = here, d.lc_from
                d.lc_elapsed, d.lc_abort_at = STEP_SECONDS, math.inf
            u = min(d.lc_elapsed / d.lat_lc_duration, 1.0)
            ref = d.lc_from + (d.lc_to - d.lc_from) * 0.5 * (1.0 - math.cos(math.pi * u))
            if u >= 1.0:
                d.lc_active = False
                d.anchor_lane = int(np.floor(d.lc_to / w))
        else:
            d.osc_phase += 2.0 * math.pi * d.osc_frequency * STEP_SECONDS
            amplitude = min(d.osc_amplitude * d.intensity, 0.45 * w)
            ref = centre + amplitude * math.sin(d.osc_phase)
        traci.vehicle.changeSublane(vid, float(ref - y))
