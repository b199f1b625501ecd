"""A highway-env env as a world for cidjax's agents.

`HighwayEnvWorld(scenario, traffic)` owns one highway-env env (`highway-v0` or
`merge-v0`) and speaks the world-agent contract of `cidjax.interface`:

- `reset(seed)`: resets the env with `seed`, mixes cidjax's driving styles into its
  traffic (`vehicles.apply_style_mix`), and builds the `Road` of its lanes
  (`road.lane_geometry`, goal and destination lane from the scenario).
- `observe()`: the `Observation`: the ego in slot 0 and the `num_vehicles - 1` nearest
  other vehicles, in cidjax's frame (y to the left). A vehicle keeps its slot while it
  stays among the nearest; a freed slot stays empty for one observation before another
  vehicle takes it, so the agent's pose history never joins two vehicles.
- `step(command)`: drives the ego for 0.25 s (one 4 Hz decision) through
  `simulation_frequency / 4` env steps of highway-env's `ContinuousAction`
  (acceleration and steering at the simulation frequency).

**The ego controller (the design choice).** An `EgoCommand` is executed by cidjax's own
ego controller (`cidjax.world.ego`): the action sets the target lane
(`apply_ego_action`), a lateral quintic to its centre is planned once per decision
(3 s for a full lane change) and the TTC speed rule's quartic is re-planned at every
simulation step. Its acceleration is applied as is; its lateral position and speed are
tracked through the steering of highway-env's kinematic bicycle
(`vehicles.steering_for_lateral_speed`). This keeps the ego doing what the CID model
predicts it does (the planner's model mirrors this controller), so the comparison with
cidjax's own world is one of traffic, not of ego dynamics. The alternative, highway-env's
lane and speed targets (`DiscreteMetaAction`: a P controller on the lane centre and on a
target speed), would change lane changes to ~2 s exponential approaches and replace the
TTC rule by a target speed with no car following, so `SpeedMode.TTC_DEFAULT` and the
planner's model of its own motion would no longer hold.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from highway_env import utils
from highway_env.envs.merge_env import MergeEnv

from cidjax.errors import UserError
from cidjax.external.highway_env import road as he_road
from cidjax.external.highway_env.vehicles import (
    apply_style_mix,
    blocked_ahead,
    steering_for_lateral_speed,
)
from cidjax.interface import EgoCommand, Observation
from cidjax.road import Road
from cidjax.types import STEP_SECONDS
from cidjax.world.config import EgoConfig, default_world_config
from cidjax.world.ego import EgoPlan, ego_lateral, ego_longitudinal, plan_ego

SIMULATION_FREQUENCY = 12
"""Hz: highway-env steps per second (3 per 0.25 s decision; highway-env's default is 15,
which does not divide into 4 Hz decisions)."""

ACCELERATION_RANGE = 10.0
"""m/s^2: the ego's `ContinuousAction` acceleration range is [-this, this]."""
STEERING_RANGE = np.pi / 4
"""rad: the ego's `ContinuousAction` steering range is [-this, this]."""
STUCK_REMOVE_S = 5.0
"""s an other car may be crashed, or creep behind an obstacle or a crashed car, before
it leaves the road (`HighwayEnvWorld._clear_stuck`)."""
STUCK_SPEED = 2.0
"""m/s: below this, a car behind an obstacle or a crashed car counts as stuck (a
laterally erratic one jitters at up to ~1.3 m/s there)."""
LATERAL_GAIN = 4.0
"""1/s: the ego's lateral speed command is the quintic's plus this x its position error."""


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A highway-env scene for cidjax's agents.

    Attributes:
      name: `highway` or `merge`.
      env_id: the gymnasium id.
      env_config: highway-env config overrides (on top of the env's defaults).
      duration_s: s, the episode's time limit.
      goal_distance_m: m ahead of the ego's start of the `Road`'s goal (clipped to the
        road's length); `goal_x_m` if set instead, an absolute x.
      success_at_time_limit: whether surviving to the time limit is a success (highway:
        no goal to reach, the distance covered is the measure) or a timeout (merge).
      dest_lane: cidjax destination lane, or None for the ego's lane at reset.
    """

    name: str
    env_id: str
    env_config: Mapping[str, Any]
    duration_s: float
    goal_distance_m: float | None = None
    goal_x_m: float | None = None
    success_at_time_limit: bool = True
    dest_lane: int | None = None


SCENARIOS: dict[str, Scenario] = {
    "highway": Scenario(
        name="highway",
        env_id="highway-v0",
        env_config={"lanes_count": 3, "vehicles_count": 15, "duration": 20},
        duration_s=20.0,
        goal_distance_m=5000.0,
        success_at_time_limit=True,
    ),
    "merge": Scenario(
        name="merge",
        env_id="merge-v0",
        # merge-v0's road and traffic (`ContinuousMergeEnv`); neighbours across connected
        # lane pieces (what merge-v1 turns on), or vehicles at the b->c boundary do not
        # see each other.
        env_config={"neighbour_vehicles_connected_lanes": True},
        duration_s=40.0,
        goal_x_m=370.0,
        success_at_time_limit=False,
        dest_lane=None,
    ),
    "merge-dense": Scenario(
        name="merge-dense",
        env_id="merge-v0",
        # merge-v0's road with denser traffic (`ContinuousMergeEnv`'s keys): merge-v0's
        # own 3 + 1 vehicles leave every ego nearly alone.
        env_config={
            "neighbour_vehicles_connected_lanes": True,
            "main_vehicles": 8,
            "ramp_vehicles": 3,
        },
        duration_s=40.0,
        goal_x_m=370.0,
        success_at_time_limit=False,
        dest_lane=None,
    ),
}
"""`--scenario` names."""

TRAFFIC: dict[str, dict[str, float]] = {
    "erratic": {"normal": 0.7, "lon_erratic": 0.1, "lat_erratic": 0.1, "both_erratic": 0.1},
    "normal": {"normal": 1.0},
    "highway-env": {},
}
"""`--traffic` names: fractions of cidjax styles among the other vehicles (`highway-env`
leaves highway-env's own IDM vehicles)."""


def get_scenario(name: str) -> Scenario:
    """The scenario called `name`. Raises UserError naming the allowed ones."""
    if name not in SCENARIOS:
        raise UserError(f"unknown highway-env scenario {name!r}; allowed: {', '.join(SCENARIOS)}")
    return SCENARIOS[name]


def get_traffic(name: str) -> dict[str, float]:
    """The style fractions called `name`. Raises UserError naming the allowed ones."""
    if name not in TRAFFIC:
        raise UserError(f"unknown traffic {name!r}; allowed: {', '.join(TRAFFIC)}")
    return TRAFFIC[name]


def make_env(scenario: Scenario, render_mode: str | None = None, **config: Any):
    """The highway-env env of `scenario` (the ego on `ContinuousAction` at
    `SIMULATION_FREQUENCY`), with extra config overrides `config`.

    Raises:
      UserError: highway-env is not installed, or a vehicle type in the config does
        not exist.
    """
    try:
        import gymnasium
        import highway_env  # noqa: F401  (registers the envs)
    except ImportError as error:
        raise UserError(
            "the highway-env world needs the highway extra: "
            f"pip install 'cidjax[highway]' ({error})"
        ) from None
    full = {
        **dict(scenario.env_config),
        **config,
        "action": {
            "type": "ContinuousAction",
            "acceleration_range": [-ACCELERATION_RANGE, ACCELERATION_RANGE],
            "steering_range": [-STEERING_RANGE, STEERING_RANGE],
            "speed_range": [0.0, 40.0],
        },
        # The agent reads the vehicles, not highway-env's observation: an empty one
        # (its Kinematics table costs half of a step).
        "observation": {"type": "AttributesObservation", "attributes": []},
        "simulation_frequency": SIMULATION_FREQUENCY,
        "policy_frequency": SIMULATION_FREQUENCY,
    }
    check_vehicle_type(full.get("other_vehicles_type"))
    if scenario.env_id == "merge-v0":
        return gymnasium.wrappers.OrderEnforcing(
            ContinuousMergeEnv(config=full, render_mode=render_mode)
        )
    return gymnasium.make(
        scenario.env_id, config=full, render_mode=render_mode, disable_env_checker=True
    )


class ContinuousMergeEnv(MergeEnv):
    """merge-v0 (`highway_env.envs.merge_env.MergeEnv`) for a continuous-action ego: its
    reward's lane-change term tests `action in [0, 2]`, which only a discrete action
    can answer, so that term is 0 here (the reward is not used by cidjax).

    Two config keys add traffic on merge-v0's road: `main_vehicles` (vehicles on the two
    main lanes) and `ramp_vehicles` (on the on-ramp). None for both (the default) is
    merge-v0's own traffic (3 on the main road, 1 on the ramp); otherwise the main
    vehicles spread over x in [0, 145] m, alternating lanes at least `MIN_GAP_M` apart
    and clear of the ego, at 27-31 m/s, and the ramp vehicles over the ramp's
    [40, 140] m at 18-22 m/s heading for 30 m/s, as merge-v0's one ramp vehicle does.
    """

    MIN_GAP_M = 14.0
    """m between two vehicles' positions in one lane (centre to centre) when placed."""

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        config.update({"main_vehicles": None, "ramp_vehicles": None})
        return config

    def _rewards(self, action) -> dict[str, float]:
        del action
        return super()._rewards(None)

    def _make_vehicles(self) -> None:
        main, ramp = self.config["main_vehicles"], self.config["ramp_vehicles"]
        if main is None and ramp is None:
            super()._make_vehicles()
            return
        main, ramp = main or 0, ramp or 0
        for name, value in (("main_vehicles", main), ("ramp_vehicles", ramp)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise UserError(f"{name} must be a non-negative integer, got {value!r}")
        road, rng = self.road, self.np_random
        ego = self.action_type.vehicle_class(
            road, road.network.get_lane(("a", "b", 1)).position(30.0, 0.0), speed=30.0
        )
        road.vehicles.append(ego)
        self.vehicle = ego
        other = utils.class_from_path(self.config["other_vehicles_type"])
        taken: dict[tuple, list[float]] = {("a", "b", 1): [30.0]}

        def place(lane_index: tuple, low: float, high: float, speed: float):
            """A vehicle at a free position of `lane_index` in [low, high] m (None if
            50 draws found none)."""
            lane = road.network.get_lane(lane_index)
            for _ in range(50):
                s = float(rng.uniform(low, high))
                if all(abs(s - t) >= self.MIN_GAP_M for t in taken.get(lane_index, [])):
                    taken.setdefault(lane_index, []).append(s)
                    vehicle = other(road, lane.position(s, 0.0), speed=speed)
                    road.vehicles.append(vehicle)
                    return vehicle
            return None

        for i in range(main):
            place(("a", "b", i % 2), 0.0, 145.0, float(rng.uniform(27.0, 31.0)))
        for _ in range(ramp):
            vehicle = place(("j", "k", 0), 40.0, 140.0, float(rng.uniform(18.0, 22.0)))
            if vehicle is not None:
                vehicle.target_speed = 30.0


def check_vehicle_type(path: str | None) -> None:
    """Refuse an `other_vehicles_type` that does not import (UserError naming it)."""
    if path is None:
        return
    try:
        cls = utils.class_from_path(path)
    except (ImportError, AttributeError, ValueError) as error:
        from cidjax.external.highway_env.vehicles import STYLE_CLASSES, vehicle_path

        allowed = ", ".join(vehicle_path(s) for s in STYLE_CLASSES)
        raise UserError(
            f"other_vehicles_type {path!r} does not exist ({error}); a dotted path to a "
            f"highway-env vehicle class, e.g. highway_env.vehicle.behavior.IDMVehicle or {allowed}"
        ) from None
    if not isinstance(cls, type):
        raise UserError(f"other_vehicles_type {path!r} is not a class")


@functools.partial(jax.jit, static_argnames="cfg")
def _plan(road: Road, obs: Observation, command: EgoCommand, cfg: EgoConfig) -> EgoPlan:
    return plan_ego(road, obs, command, cfg)


@functools.partial(jax.jit, static_argnames=("cfg", "dt"))
def _control(plan: EgoPlan, road: Road, x, speed, accel, tau, cfg: EgoConfig, dt: float):
    """(applied acceleration m/s^2, y, lateral speed m/s, lateral accel m/s^2 of the
    quintic at tau + dt): one sub-step of the ego controller."""
    _, _, applied = ego_longitudinal(plan, road, x, speed, accel, tau, dt, cfg)
    y, vy, ay = ego_lateral(plan, tau + dt)
    return applied, y, vy, ay


@dataclasses.dataclass
class StepReport:
    """What one 0.25 s step did.

    Attributes:
      crashed: the ego collided (highway-env's `crashed`).
      done: the episode is over (crashed, the goal reached or the time limit).
      outcome: "running", "success", "collision" or "timeout".
      executed: whether the command's lane change was possible.
    """

    crashed: bool
    done: bool
    outcome: str
    executed: bool


class HighwayEnvWorld:
    """One highway-env env driven by a cidjax agent (or by highway-env's IDM/MOBIL ego).

    Args:
      scenario: a `Scenario` or a name of `SCENARIOS`.
      traffic: a name of `TRAFFIC` or a style-fraction mapping.
      num_vehicles: V, the observation's slots (the ego and V-1 nearest others).
      render_mode: None or "rgb_array" (frames for a GIF).
      env_config: extra highway-env config overrides (e.g. `vehicles_count`).
    """

    def __init__(
        self,
        scenario: Scenario | str = "highway",
        traffic: str | Mapping[str, float] = "erratic",
        num_vehicles: int = 12,
        render_mode: str | None = None,
        env_config: Mapping[str, Any] | None = None,
        duration_s: float | None = None,
    ):
        self.scenario = get_scenario(scenario) if isinstance(scenario, str) else scenario
        self.traffic = dict(get_traffic(traffic) if isinstance(traffic, str) else traffic)
        if isinstance(num_vehicles, bool) or int(num_vehicles) != num_vehicles or num_vehicles < 2:
            raise UserError(f"num_vehicles must be an integer >= 2, got {num_vehicles!r}")
        self.num_vehicles = int(num_vehicles)
        self.duration_s = float(duration_s or self.scenario.duration_s)
        if not self.duration_s > 0:
            raise UserError(f"duration must be > 0 s, got {duration_s!r}")
        self.env = make_env(self.scenario, render_mode=render_mode, **dict(env_config or {}))
        self.ego_config = default_world_config().ego
        self.frames = int(round(SIMULATION_FREQUENCY * STEP_SECONDS))
        self.dt = 1.0 / SIMULATION_FREQUENCY

    # -- episode -------------------------------------------------------------------
    def reset(self, seed: int, ego: str = "agent") -> Observation:
        """Reset with `seed` (env, traffic styles); `ego` is "agent" (a cidjax agent
        drives) or "idm-mobil" (highway-env's own IDM/MOBIL vehicle drives)."""
        if ego not in ("agent", "idm-mobil"):
            raise UserError(f"ego must be 'agent' or 'idm-mobil', got {ego!r}")
        self.env.reset(seed=int(seed))
        base = self.env.unwrapped
        rng = np.random.default_rng([int(seed), 0xC1D])
        self.styles = apply_style_mix(self.env, self.traffic, rng) if self.traffic else []
        if ego == "idm-mobil":
            from highway_env.vehicle.behavior import IDMVehicle

            old = base.vehicle
            own = IDMVehicle(base.road, old.position, old.heading, old.speed)
            base.road.vehicles[base.road.vehicles.index(base.vehicle)] = own
            base.vehicle = own
        self.ego_kind = ego
        self.geometry = he_road.lane_geometry(base.road.network)
        ego_vehicle = base.vehicle
        self.start_x = float(ego_vehicle.position[0])
        y0 = float(he_road.to_cidjax_y(self.geometry, ego_vehicle.position[1]))
        start_lane = he_road.cidjax_lane(self.geometry, y0)
        dest = self.scenario.dest_lane if self.scenario.dest_lane is not None else start_lane
        goal = (
            self.scenario.goal_x_m
            if self.scenario.goal_x_m is not None
            else self.start_x + float(self.scenario.goal_distance_m or 0.0)
        )
        self.road = he_road.make_env_road(self.geometry, goal, dest)
        self.goal_x = float(self.road.goal_x)
        self.time_s = 0.0
        self.target_lane = start_lane
        self.lat_speed = 0.0
        self.lat_accel = 0.0
        self.ego_accel = 0.0
        self.slots: list[Any] = [ego_vehicle] + [None] * (self.num_vehicles - 1)
        self.cooling: set[int] = set()
        self.stuck_s: dict[int, float] = {}
        self.crashed = False
        return self.observe()

    @property
    def ego(self):
        return self.env.unwrapped.vehicle

    @property
    def distance_m(self) -> float:
        """m the ego drove along x since reset."""
        return float(self.ego.position[0]) - self.start_x

    def _assign_slots(self) -> None:
        """Keep the V-1 nearest other vehicles in stable slots (see the module doc)."""
        ego = self.ego
        others = [v for v in self.env.unwrapped.road.vehicles if v is not ego]
        others.sort(key=lambda v: float(np.linalg.norm(v.position - ego.position)))
        nearest = others[: self.num_vehicles - 1]
        keep = {id(v) for v in nearest}
        freed = set()
        for i in range(1, self.num_vehicles):
            vehicle = self.slots[i]
            if vehicle is not None and id(vehicle) not in keep:
                self.slots[i] = None
                freed.add(i)
        placed = {id(v) for v in self.slots if v is not None}
        free = [
            i
            for i in range(1, self.num_vehicles)
            if self.slots[i] is None and i not in self.cooling
        ]
        for vehicle in nearest:
            if id(vehicle) not in placed and free:
                self.slots[free.pop(0)] = vehicle
        self.slots[0] = ego
        self.cooling = freed

    def observe(self) -> Observation:
        """The agent's `Observation` now (cidjax frame; see the module doc)."""
        self._assign_slots()
        v = self.num_vehicles
        x, y, heading, speed, accel = (np.zeros(v, np.float32) for _ in range(5))
        length = np.full(v, 5.0, np.float32)
        width = np.full(v, 2.0, np.float32)
        valid = np.zeros(v, bool)
        for i, vehicle in enumerate(self.slots):
            if vehicle is None:
                continue
            x[i] = vehicle.position[0]
            y[i] = he_road.to_cidjax_y(self.geometry, vehicle.position[1])
            heading[i] = -vehicle.heading
            speed[i] = vehicle.speed * np.cos(vehicle.heading)
            accel[i] = (vehicle.action or {}).get("acceleration", 0.0)
            length[i] = vehicle.LENGTH
            width[i] = vehicle.WIDTH
            valid[i] = True
        accel[0] = self.ego_accel
        return Observation(
            road=self.road,
            time_s=jnp.float32(self.time_s),
            x=jnp.asarray(x),
            y=jnp.asarray(y),
            heading=jnp.asarray(heading),
            speed=jnp.asarray(speed),
            accel=jnp.asarray(accel),
            length=jnp.asarray(length),
            width=jnp.asarray(width),
            valid=jnp.asarray(valid),
            ego_target_lane=jnp.int32(self.target_lane),
            ego_lateral_speed=jnp.float32(self.lat_speed),
            ego_lateral_accel=jnp.float32(self.lat_accel),
        )

    def step(self, command: EgoCommand | None, obs: Observation | None = None) -> StepReport:
        """Drive 0.25 s: the agent's `command` through cidjax's ego controller (`obs`,
        the observation it decided on, default: observed now), or highway-env's own
        IDM/MOBIL ego when reset with `ego="idm-mobil"` (`command` ignored)."""
        executed = True
        if self.ego_kind == "agent":
            if command is None:
                raise UserError("step(command): an EgoCommand is required when an agent drives")
            obs = obs if obs is not None else self.observe()
            plan = _plan(self.road, obs, command, self.ego_config)
            self.target_lane = int(plan.target_lane)
            executed = bool(plan.executed)
        terminated = truncated = False
        for k in range(self.frames):
            if self.ego_kind == "agent":
                action = self._ego_action(plan, k * self.dt)
            else:
                action = np.zeros(2, np.float32)
            _, _, terminated, truncated, _ = self.env.step(action)
            if terminated or self.ego.crashed:
                break
        self.time_s += STEP_SECONDS
        self._clear_stuck()
        self.crashed = bool(self.ego.crashed)
        if self.crashed:
            outcome = "collision"
        elif float(self.ego.position[0]) >= self.goal_x:
            outcome = "success"
        elif self.time_s >= self.duration_s - 1e-6:
            outcome = "success" if self.scenario.success_at_time_limit else "timeout"
        else:
            outcome = "running"
        return StepReport(self.crashed, outcome != "running", outcome, executed)

    def _clear_stuck(self) -> None:
        """Take off the road each other car that has been crashed, or has crept (below
        `STUCK_SPEED`) behind an obstacle or a crashed car (`vehicles.blocked_ahead`),
        for `STUCK_REMOVE_S`. highway-env never clears a crash and its cars never change
        lanes from a standstill, so either would block a lane, and every ego that
        yields to it, for the rest of the episode; SUMO's `time-to-teleport` clears
        stuck vehicles the same way. The ego is never removed: its crash ends the
        episode."""
        road = self.env.unwrapped.road
        stuck: dict[int, float] = {}
        for vehicle in list(road.vehicles):
            if vehicle is self.ego:
                continue
            if vehicle.crashed or (
                abs(float(vehicle.speed)) < STUCK_SPEED and blocked_ahead(road, vehicle)
            ):
                stuck[id(vehicle)] = self.stuck_s.get(id(vehicle), 0.0) + STEP_SECONDS
                if stuck[id(vehicle)] >= STUCK_REMOVE_S - 1e-9:
                    road.vehicles.remove(vehicle)
                    del stuck[id(vehicle)]
        self.stuck_s = stuck

    def _ego_action(self, plan: EgoPlan, tau: float) -> np.ndarray:
        """The normalised `ContinuousAction` [acceleration, steering] of one sub-step."""
        ego = self.ego
        applied, y_ref, vy_ref, ay_ref = _control(
            plan,
            self.road,
            jnp.float32(ego.position[0]),
            jnp.float32(ego.speed),
            jnp.float32(self.ego_accel),
            jnp.float32(tau),
            self.ego_config,
            self.dt,
        )
        applied, y_ref, vy_ref = float(applied), float(y_ref), float(vy_ref)
        self.ego_accel, self.lat_speed, self.lat_accel = applied, vy_ref, float(ay_ref)
        y_now = float(he_road.to_cidjax_y(self.geometry, ego.position[1]))
        lateral_speed = vy_ref + LATERAL_GAIN * (y_ref - y_now)  # cidjax frame, + = left
        steering = steering_for_lateral_speed(ego, -lateral_speed, 0.0)
        return np.array([applied / ACCELERATION_RANGE, steering / STEERING_RANGE], np.float32).clip(
            -1.0, 1.0
        )

    def render(self) -> np.ndarray | None:
        """highway-env's rgb_array frame (when made with render_mode="rgb_array")."""
        return self.env.render()

    def close(self) -> None:
        self.env.close()
