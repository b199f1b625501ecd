"""One cidjax scenario in SUMO, driven by a cidjax agent: `SumoWorld`.

`SumoWorld(config)` speaks the world-agent contract of `cidjax.interface`:

- `reset(params, seed)`: a `ScenarioParams` (a cidjax scenario episode,
  `cidjax.world.scenarios.sample_scenario`) becomes a SUMO run: the road's network
  (`network.build_network`, cached per road), a route file with the ego, the exo
  vehicles at their start poses and speeds and their vTypes (`styles`), and
  `libsumo.start` (first episode) or `libsumo.load` (later ones) with step length
  `step_s` (0.05 s: 5 SUMO steps per 0.25 s decision), the sublane model at
  `LATERAL_RESOLUTION`, collisions reported (`--collision.action warn`,
  `--collision.mingap-factor 0`) and no teleports.
- `observe()`: the `Observation`: slot 0 the ego, slot i the scenario's vehicle i
  (slots are fixed: SUMO adds no traffic), valid while it is in the simulation and
  within `sensor_range_m` of the ego; poses from SUMO (front bumper to centre), heading
  from SUMO's angle, speed and acceleration along the lane.
- `step(command, obs)`: 0.25 s. The erratic drivers' TraCI commands
  (`styles.ErraticDrivers`), then per SUMO step cidjax's ego controller
  (`cidjax.world.ego`: the action's target lane, the lateral quintic planned once per
  decision, the TTC quartic of eq. 3/4 re-planned every step) moves the ego with
  `moveToXY` (keepRoute 2: exactly there; SUMO's speed and lane-change safety off for
  it, `setSpeedMode 0`, `setLaneChangeMode 0`), SUMO steps, and both collision checks
  run: SUMO's own (`simulation.getCollisions`) and cidjax's oriented boxes
  (`cidjax.geometry.pairwise_overlaps`) on SUMO's poses. Either, for the ego, ends the
  episode as COLLISION.

Outcomes as in cidjax's world: COLLISION > SUCCESS (the ego's centre reaches `goal_x` in
the destination lane) > MISSED_DESTINATION (in another lane) > TIMEOUT (`time_limit_s`).
`record()` returns the episode as a `cidjax.world.EpisodeRecord` (host arrays), which
cidjax's renderer draws.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from cidjax.errors import UserError
from cidjax.external.sumo import styles
from cidjax.external.sumo.network import Network, build_network, road_values
from cidjax.external.sumo.runtime import import_libsumo
from cidjax.geometry import pairwise_overlaps, velocity_heading
from cidjax.interface import EgoCommand, Observation
from cidjax.road import Road
from cidjax.types import STEP_SECONDS, Action, Intent, Style
from cidjax.world.config import EgoConfig, WorldConfig, default_world_config
from cidjax.world.ego import EgoPlan, ego_lateral, ego_longitudinal, plan_ego
from cidjax.world.types import EpisodeRecord, Outcome, ScenarioParams

STEP_LENGTH_S = 0.05
"""s: SUMO's step (5 per 0.25 s decision, as cidjax's world's integration sub-steps)."""
LATERAL_RESOLUTION = 0.25
"""m: SL2015's sublane width (continuous lateral motion needs <= 0.5 m)."""
SENSOR_RANGE_M = 150.0
"""m: vehicles farther from the ego (centre to centre) are not observed."""
EGO_ID = "ego"
INTENT_SPEED = 0.3
"""m/s: a recorded vehicle's intent is a lane change while its lateral speed exceeds this."""


def vehicle_id(slot: int) -> str:
    """SUMO id of observation slot `slot` (0 = the ego)."""
    return EGO_ID if slot == 0 else f"v{slot}"


@functools.partial(jax.jit, static_argnames="cfg")
def _plan(road: Road, obs: Observation, command: EgoCommand, cfg: EgoConfig) -> EgoPlan:
    return plan_ego(road, obs, command, cfg)


@functools.partial(jax.jit, static_argnames=("cfg", "dt", "substeps"))
def _ego_steps(
    plan: EgoPlan, road: Road, x, speed, accel, cfg: EgoConfig, dt: float, substeps: int
):
    """The ego controller over one decision's SUMO steps: f32[substeps] x m, y m, heading
    rad, speed m/s, applied accel m/s^2, lateral speed m/s, lateral accel m/s^2 at the end
    of each step (the ego's own odometry: it does not depend on SUMO within a decision)."""

    def body(carry, k):
        x, speed, accel = carry
        tau = k * dt
        dx, new_speed, applied = ego_longitudinal(plan, road, x, speed, accel, tau, dt, cfg)
        y, vy, ay = ego_lateral(plan, tau + dt)
        heading = velocity_heading(vy, new_speed)
        return (x + dx, new_speed, applied), (x + dx, y, heading, new_speed, applied, vy, ay)

    _, out = jax.lax.scan(body, (x, speed, accel), jnp.arange(substeps, dtype=jnp.float32))
    return out


@jax.jit
def _overlaps(x, y, heading, length, width, valid):
    """bool[S, V, V] oriented-box overlaps of S poses (`cidjax.geometry.pairwise_overlaps`
    of each): x, y, heading f32[S, V] m, m, rad; length, width f32[V] m; valid bool[S, V]."""
    return jax.vmap(pairwise_overlaps, in_axes=(0, 0, 0, None, None, 0))(
        x, y, heading, length, width, valid
    )


@dataclasses.dataclass
class StepReport:
    """What one 0.25 s step did.

    Attributes:
      outcome: `Outcome` after the step (RUNNING while not done); done: it ended.
      executed: whether the command's lane change was possible.
      sumo_collision, box_collision: the ego collided by SUMO's check / by cidjax's box
        test during the step; exo_collision: two exo-vehicles did (either check).
    """

    outcome: int
    done: bool
    executed: bool
    sumo_collision: bool
    box_collision: bool
    exo_collision: bool


class SumoWorld:
    """cidjax scenarios in SUMO (one at a time: libsumo holds one simulation).

    Args:
      config: the world config (sizes, time limit, the ego controller, the style ranges);
        default the shipped one.
      step_length_s: SUMO's step, s; must divide 0.25 s.
      sensor_range_m: observation range, m.
      car_following: the normal drivers' SUMO car-following model, "Krauss" (default)
        or "IDM" (`styles.CAR_FOLLOWING`).

    `reset(params, seed)` seeds SUMO (its vType draws and Krauss noise) with `seed`.
    """

    def __init__(
        self,
        config: WorldConfig | None = None,
        step_length_s: float = STEP_LENGTH_S,
        sensor_range_m: float = SENSOR_RANGE_M,
        car_following: str = "Krauss",
    ):
        self.config = config or default_world_config()
        if car_following not in styles.CAR_FOLLOWING:
            raise UserError(
                f"car_following must be one of {', '.join(styles.CAR_FOLLOWING)}, "
                f"got {car_following!r}"
            )
        self.car_following = car_following
        substeps = STEP_SECONDS / step_length_s
        if not step_length_s > 0 or abs(substeps - round(substeps)) > 1e-6:
            raise UserError(f"step_length_s must divide {STEP_SECONDS} s, got {step_length_s!r}")
        if not sensor_range_m > 0:
            raise UserError(f"sensor_range_m must be > 0 m, got {sensor_range_m!r}")
        self.step_length_s = float(step_length_s)
        self.substeps = int(round(substeps))
        self.sensor_range_m = float(sensor_range_m)
        self.num_vehicles = int(self.config.max_vehicles)
        self.ego_config = self.config.ego
        self.traci = import_libsumo()
        self.folder = Path(tempfile.mkdtemp(prefix="cidjax-sumo-"))
        self._networks: dict[str, Network] = {}
        self._running = False
        self.sumo_s = 0.0

    # -- episode ---------------------------------------------------------------------
    def network_for(self, road: Road) -> Network:
        """The SUMO network of `road` (built once per distinct road)."""
        key = repr(sorted(road_values(road).items()))
        if key not in self._networks:
            self._networks[key] = build_network(road, self.folder, f"road{len(self._networks)}")
        return self._networks[key]

    def reset(self, params: ScenarioParams, seed: int) -> Observation:
        """Start the episode of `params` (unbatched `ScenarioParams`); `seed` draws the
        drivers (vTypes, erratic parameters, manoeuvres) and seeds SUMO."""
        host = jax.tree.map(np.asarray, params)
        self.road = params.road
        self.road_host = road_values(params.road)
        self.net = self.network_for(params.road)
        v = int(host.x.shape[0])
        if v != self.num_vehicles:
            raise UserError(
                f"scenario has {v} vehicle slots; this SUMO world has {self.num_vehicles} "
                "(world.max_vehicles)"
            )
        rng = np.random.default_rng([int(seed), 0x5C0])
        self.length = host.length.astype(np.float64)
        self.width = host.width.astype(np.float64)
        self.present_slots = np.asarray(host.valid, bool)
        lane_width = self.road_host["lane_width"]
        normal_types = [
            styles.normal_vtype(rng, self.config, lane_width, self.car_following)
            for _ in range(styles.NORMAL_TYPES)
        ]
        normal_ids = [f"normal{k}" for k in range(styles.NORMAL_TYPES)]
        drivers, driver_ids, lines, vehicles = [], [], [], []
        lines.append(styles.vtype_xml(styles.EGO_TYPE, styles.ego_vtype()))
        dist = " ".join(
            styles.vtype_xml(tid, attrs).strip()
            for tid, attrs in zip(normal_ids, normal_types, strict=True)
        )
        lines.append(f'  <vTypeDistribution id="{styles.NORMAL_DIST}">{dist}</vTypeDistribution>')
        limit = self.road_host["speed_limit"]
        desired_lo, desired_hi = self.config.normal.desired_speed_factor
        self.styles_now = np.zeros(v, np.int64)
        routes_needed = set()
        for i in range(v):
            if not host.valid[i]:
                continue
            where = "ego" if i == 0 else f"vehicles[{i - 1}]"
            lane = int(np.floor(host.y[i] / lane_width))
            offset = float(host.y[i] - (lane + 0.5) * lane_width)
            front = float(host.x[i] + 0.5 * host.length[i])
            k, sumo_lane, pos = self.net.place(min(front, self.net.length - 0.1), lane, where)
            routes_needed.add(k)
            attrs = {
                "route": f"r{k}",
                "depart": "0",
                "departLane": str(sumo_lane),
                "departPos": f"{pos:.3f}",
                "departSpeed": f"{float(host.speed[i]):.3f}",
                "departPosLat": f"{offset:.3f}",
                "insertionChecks": "none",
            }
            if i == 0:
                attrs["type"] = styles.EGO_TYPE
            else:
                desired = float(host.desired_speed[i])
                if not math.isfinite(desired):
                    desired = float(rng.uniform(desired_lo, desired_hi)) * limit
                driver = styles.make_driver(
                    rng,
                    i,
                    int(host.style[i]),
                    int(host.style_after[i]),
                    float(host.switch_time_s[i]),
                    desired,
                    float(host.intensity[i]),
                    self.config,
                )
                self.styles_now[i] = driver.style
                normal_throughout = driver.style == driver.style_after == Style.NORMAL
                if host.keeps_lane[i] and not normal_throughout:
                    raise UserError(
                        f"scenario {where}: keeps_lane is supported in SUMO for drivers that "
                        "are NORMAL throughout only (style and style_after)"
                    )
                attrs["speedFactor"] = f"{styles.speed_factor(driver, limit):.4f}"
                if normal_throughout:
                    attrs["type"] = styles.NORMAL_DIST
                else:
                    type_id = f"erratic{i}"
                    base = normal_types[int(rng.integers(len(normal_types)))]
                    lines.append(
                        styles.vtype_xml(type_id, styles.erratic_vtype(driver, self.config, base))
                    )
                    attrs["type"] = type_id
                    drivers.append(driver)
                    driver_ids.append(vehicle_id(i))
            body = " ".join(f'{key}="{value}"' for key, value in attrs.items())
            vehicles.append(f'  <vehicle id="{vehicle_id(i)}" {body}/>')
        for k in sorted(routes_needed):
            lines.append(f'  <route id="r{k}" edges="{" ".join(self.net.route(k))}"/>')
        routes = self.folder / "episode.rou.xml"
        routes.write_text("<routes>\n" + "\n".join(lines + vehicles) + "\n</routes>\n")
        self.erratic = styles.ErraticDrivers(
            drivers,
            driver_ids,
            lane_width,
            self._lane_exists,
            normal_ids,
            rng,
            self.config,
        )
        self._start(routes, seed)
        self.time_s = 0.0
        self.sumo_s = 0.0
        self.outcome = int(Outcome.RUNNING)
        # The insertion step put every vehicle in; the ego's state is read from it.
        t0 = time.perf_counter()
        self.traci.simulationStep()
        tc = self.traci
        # A <vehicle> element has no length or width (SUMO takes them from the vType, 5 m
        # by 1.8 m by default, and ignores the attributes): set each vehicle's own.
        inserted = set(tc.vehicle.getIDList())
        for slot in range(v):
            if host.valid[slot] and vehicle_id(slot) in inserted:
                tc.vehicle.setLength(vehicle_id(slot), float(host.length[slot]))
                tc.vehicle.setWidth(vehicle_id(slot), float(host.width[slot]))
                if host.keeps_lane[slot]:
                    tc.vehicle.setLaneChangeMode(vehicle_id(slot), styles.KEEPS_LANE_LC_MODE)
        tc.vehicle.setSpeedMode(EGO_ID, 0)
        tc.vehicle.setLaneChangeMode(EGO_ID, 0)
        self.sumo_s += time.perf_counter() - t0
        self._read_poses()
        self.ego_x, self.ego_y = float(self.x[0]), float(self.y[0])
        self.ego_speed = float(host.speed[0])
        self.ego_accel = 0.0
        self.lat_speed = self.lat_accel = 0.0
        self.ego_heading = 0.0
        self.target_lane = int(
            np.clip(np.floor(self.ego_y / lane_width), 0, self.road_host["num_lanes"] - 1)
        )
        self.rows: list[dict[str, Any]] = []
        self.sumo_collisions: list[tuple[float, str, str]] = []
        self.box_collisions: list[tuple[float, str, str]] = []
        self._record_row(int(Action.LANE_KEEP), True, False, False)
        return self.observe()

    def _start(self, routes: Path, seed: int) -> None:
        args = [
            "-n", str(self.net.path),
            "-r", str(routes),
            "--step-length", f"{self.step_length_s}",
            "--lateral-resolution", f"{LATERAL_RESOLUTION}",
            "--collision.action", "warn",
            "--collision.mingap-factor", "0",
            "--collision.check-junctions", "true",
            "--time-to-teleport", "-1",
            "--seed", str(int(seed) % 2**31),
            "--no-step-log", "true",
            "--no-warnings", "true",
            "--begin", "0",
        ]  # fmt: skip
        t0 = time.perf_counter()
        if self._running:
            self.traci.load(args)
        else:
            self.traci.start(["sumo", *args])
            self._running = True
        self.start_s = time.perf_counter() - t0

    def _lane_exists(self, lane: int, x: float) -> bool:
        r = self.road_host
        return 0 <= lane < r["num_lanes"] and r["lane_start_x"][lane] <= x <= r["lane_end_x"][lane]

    def _read_poses(self) -> None:
        """SUMO's poses of every slot now (cidjax frame), into self.x, y, heading, ..."""
        t0 = time.perf_counter()
        tc = self.traci.vehicle
        present = set(tc.getIDList())
        v = self.num_vehicles
        self.present = present
        self.x, self.y, self.heading = np.zeros(v), np.zeros(v), np.zeros(v)
        self.speed, self.accel = np.zeros(v), np.zeros(v)
        self.in_sim = np.zeros(v, bool)
        for i in range(v):
            vid = vehicle_id(i)
            if vid not in present:
                continue
            fx, fy = tc.getPosition(vid)
            heading = math.radians(90.0 - tc.getAngle(vid))
            half = 0.5 * self.length[i]
            self.x[i] = fx - half * math.cos(heading)
            self.y[i] = fy - half * math.sin(heading)
            self.heading[i] = heading
            self.speed[i] = tc.getSpeed(vid)
            self.accel[i] = tc.getAcceleration(vid)
            self.in_sim[i] = True
        self.sumo_s += time.perf_counter() - t0

    def observe(self) -> Observation:
        """The agent's `Observation` now (see the module doc)."""
        x, y = self.x.copy(), self.y.copy()
        heading, speed, accel = self.heading.copy(), self.speed.copy(), self.accel.copy()
        x[0], y[0], speed[0], accel[0] = self.ego_x, self.ego_y, self.ego_speed, self.ego_accel
        heading[0] = self.ego_heading
        near = np.hypot(x - x[0], y - y[0]) <= self.sensor_range_m
        valid = self.in_sim & near
        valid[0] = True
        f32 = np.float32
        return Observation(
            road=self.road,
            time_s=jnp.float32(self.time_s),
            x=jnp.asarray(x.astype(f32)),
            y=jnp.asarray(y.astype(f32)),
            heading=jnp.asarray(heading.astype(f32)),
            speed=jnp.asarray(speed.astype(f32)),
            accel=jnp.asarray(accel.astype(f32)),
            length=jnp.asarray(self.length.astype(f32)),
            width=jnp.asarray(self.width.astype(f32)),
            valid=jnp.asarray(valid),
            ego_target_lane=jnp.int32(self.target_lane),
            ego_lateral_speed=jnp.float32(self.lat_speed),
            ego_lateral_accel=jnp.float32(self.lat_accel),
        )

    @property
    def done(self) -> bool:
        return self.outcome != Outcome.RUNNING

    def step(self, command: EgoCommand, obs: Observation | None = None) -> StepReport:
        """Drive 0.25 s with the agent's `command` (decided on `obs`, default: now)."""
        if self.done:
            raise UserError("step() after the episode ended; reset() first")
        obs = obs if obs is not None else self.observe()
        plan = _plan(self.road, obs, command, self.ego_config)
        self.target_lane = int(plan.target_lane)
        executed = bool(plan.executed)
        tc = self.traci
        t0 = time.perf_counter()
        poses = {
            vehicle_id(i): (self.x[i], self.y[i], self.speed[i])
            for i in range(1, self.num_vehicles)
            if self.in_sim[i]
        }
        self.erratic.control(tc, self.time_s, self.present, poses)
        self.sumo_s += time.perf_counter() - t0
        sumo_hit = box_hit = exo_hit = False
        dt = self.step_length_s
        ego = np.asarray(
            jnp.stack(
                _ego_steps(
                    plan,
                    self.road,
                    jnp.float32(self.ego_x),
                    jnp.float32(self.ego_speed),
                    jnp.float32(self.ego_accel),
                    self.ego_config,
                    dt,
                    self.substeps,
                )
            ),
            np.float64,
        )
        frames: list[tuple[np.ndarray, ...]] = []
        half = 0.5 * self.length[0]
        for k in range(self.substeps):
            x, y, heading, speed, applied, vy, ay = ego[:, k]
            self.ego_x, self.ego_y, self.ego_heading = x, y, heading
            self.ego_speed, self.ego_accel, self.lat_speed, self.lat_accel = speed, applied, vy, ay
            t0 = time.perf_counter()
            tc.vehicle.moveToXY(
                EGO_ID,
                "",
                -1,
                x + half * math.cos(heading),
                y + half * math.sin(heading),
                angle=90.0 - math.degrees(heading),
                keepRoute=2,
            )
            tc.simulationStep()
            collisions = tc.simulation.getCollisions()
            self.sumo_s += time.perf_counter() - t0
            for c in collisions:
                self.sumo_collisions.append((self.time_s + (k + 1) * dt, c.collider, c.victim))
                if EGO_ID in (c.collider, c.victim):
                    sumo_hit = True
                else:
                    exo_hit = True
            self._read_poses()
            self.x[0], self.y[0], self.heading[0] = x, y, heading
            frames.append((self.x.copy(), self.y.copy(), self.heading.copy(), self.in_sim.copy()))
            if sumo_hit or not self.in_sim[0]:
                break  # SUMO's collision, or the ego left SUMO's road (the outcome decides)
        xs, ys, hs, valid = (np.stack(a) for a in zip(*frames, strict=True))
        hits = np.asarray(
            _overlaps(
                jnp.asarray(xs, jnp.float32),
                jnp.asarray(ys, jnp.float32),
                jnp.asarray(hs, jnp.float32),
                jnp.asarray(self.length, jnp.float32),
                jnp.asarray(self.width, jnp.float32),
                jnp.asarray(valid),
            )
        )
        ego_hits = hits[:, 0, :].any(axis=0)
        if ego_hits.any():
            box_hit = True
            first = int(np.nonzero(hits[:, 0, :].any(axis=1))[0][0])
            for j in np.nonzero(ego_hits)[0]:
                self.box_collisions.append(
                    (self.time_s + (first + 1) * dt, EGO_ID, vehicle_id(int(j)))
                )
        exo_hit = exo_hit or bool(hits[:, 1:, 1:].any())
        self.time_s += STEP_SECONDS
        self._update_styles()
        self.outcome = int(self._outcome(sumo_hit or box_hit))
        self._record_row(int(command.action), executed, sumo_hit or box_hit, exo_hit)
        return StepReport(self.outcome, self.done, executed, sumo_hit, box_hit, exo_hit)

    def _update_styles(self) -> None:
        for d in self.erratic.drivers:
            self.styles_now[d.slot] = d.style

    def _outcome(self, collided: bool) -> Outcome:
        r = self.road_host
        if collided:
            return Outcome.COLLISION
        if self.ego_x >= r["goal_x"]:
            lane = int(np.clip(np.floor(self.ego_y / r["lane_width"]), 0, r["num_lanes"] - 1))
            return Outcome.SUCCESS if lane == r["dest_lane"] else Outcome.MISSED_DESTINATION
        if self.time_s >= self.config.time_limit_s - 1e-6:
            return Outcome.TIMEOUT
        return Outcome.RUNNING

    # -- the record ------------------------------------------------------------------
    def _record_row(self, action: int, executed: bool, ego_hit: bool, exo_hit: bool) -> None:
        x, y, heading = self.x.copy(), self.y.copy(), self.heading.copy()
        x[0], y[0], heading[0] = self.ego_x, self.ego_y, self.ego_heading
        speed = self.speed.copy()
        speed[0] = self.ego_speed
        accel = self.accel.copy()
        accel[0] = self.ego_accel
        self.rows.append(
            {
                "time_s": self.time_s,
                "x": x,
                "y": y,
                "heading": heading,
                "speed": speed,
                "accel": accel,
                "valid": self.in_sim.copy() | (np.arange(self.num_vehicles) == 0),
                "style": self.styles_now.copy(),
                "ego_action": action,
                "action_executed": executed,
                "ego_collision": ego_hit,
                "exo_collision": exo_hit,
            }
        )

    def record(self, info: dict[str, np.ndarray] | None = None) -> EpisodeRecord:
        """The episode so far as an `EpisodeRecord` of host arrays (row 0 = reset; the
        action of row t is the one decided on row t's observation). Intent is derived
        from the recorded lateral motion (`INTENT_SPEED`)."""
        rows = self.rows
        stack = {k: np.stack([np.asarray(r[k]) for r in rows]) for k in rows[0]}
        actions = np.append(stack["ego_action"][1:], stack["ego_action"][-1]).astype(np.int32)
        executed = np.append(stack["action_executed"][1:], True)
        vy = np.zeros_like(stack["y"])
        vy[1:] = np.diff(stack["y"], axis=0) / STEP_SECONDS
        intent = np.where(
            vy > INTENT_SPEED,
            int(Intent.LEFT_LANE_CHANGE),
            np.where(vy < -INTENT_SPEED, int(Intent.RIGHT_LANE_CHANGE), int(Intent.LANE_KEEP)),
        ).astype(np.int32)
        alive = np.ones(len(rows), bool)  # every row is a reset or a step that ran
        outcome = self.outcome if self.done else int(Outcome.RUNNING)
        f32 = np.float32
        fields: dict[str, Any] = dict(
            road=jax.tree.map(np.asarray, self.road),
            time_s=stack["time_s"].astype(f32),
            x=stack["x"].astype(f32),
            y=stack["y"].astype(f32),
            heading=stack["heading"].astype(f32),
            speed=stack["speed"].astype(f32),
            accel=stack["accel"].astype(f32),
            length=self.length.astype(f32),
            width=self.width.astype(f32),
            valid=stack["valid"].astype(bool),
            alive=alive,
            intent=intent,
            style=stack["style"].astype(np.int32),
            ego_action=actions,
            action_executed=executed.astype(bool),
            ego_collision=stack["ego_collision"].astype(bool),
            exo_collision=stack["exo_collision"].astype(bool),
            outcome=np.int32(outcome),
            travel_time_s=np.float32(self.time_s if self.done else 0.0),
            info=dict(info or {}),
        )
        return EpisodeRecord(**fields)

    def close(self) -> None:
        """End SUMO and remove the temporary network folder."""
        if self._running:
            self.traci.close()
            self._running = False
        shutil.rmtree(self.folder, ignore_errors=True)

    def __enter__(self) -> SumoWorld:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
