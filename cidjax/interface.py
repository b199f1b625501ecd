"""The contract between a world and an agent: the `Observation` an agent is shown every
0.25 s and the `EgoCommand` it answers with.

Nothing here knows a simulator. cidjax's own world (`cidjax.world`), an external one
(SUMO, highway-env), a replayed log or a real car's perception build an `Observation`;
the planners and `cidjax.planning.Agent` read only this. Unbatched pytrees (a batch axis
comes from `jax.vmap`); `V` is the fixed maximum number of vehicles, index 0 the ego.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import flax.struct
import jax
import jax.numpy as jnp

from cidjax import road as rd
from cidjax.road import Road, lane_index
from cidjax.types import Action


class SpeedMode(enum.IntEnum):
    """How the ego's speed is chosen for the next 0.25 s (`EgoCommand.speed_mode`)."""

    TTC_DEFAULT = 0
    """Paper eq. 3/4 with the ego's default d_safe (`EgoConfig.d_safe`)."""
    TARGET_SPEED = 1
    """`speed_value` is a target speed in m/s (capped by the ego's v_max)."""
    SAFE_DISTANCE = 2
    """Eq. 3/4 with d_safe = `speed_value` m."""


@flax.struct.dataclass
class EgoCommand:
    """What a planner hands the world every 0.25 s.

    Attributes:
        action: int32[] `cidjax.types.Action` code.
        speed_mode: int32[] `SpeedMode` code.
        speed_value: f32[] m/s for TARGET_SPEED, m for SAFE_DISTANCE, ignored otherwise.
    """

    action: jax.Array
    speed_mode: jax.Array
    speed_value: jax.Array

    @classmethod
    def lane(cls, action) -> EgoCommand:
        """A command for `action` (an `Action` or int32 array) with the default TTC rule."""
        action = jnp.asarray(action, jnp.int32)
        return cls(
            action=action,
            speed_mode=jnp.zeros_like(action) + jnp.int32(SpeedMode.TTC_DEFAULT),
            speed_value=jnp.zeros(action.shape, jnp.float32),
        )


@flax.struct.dataclass
class Observation:
    """What the ego sees (noise-free, as in the paper); index 0 = ego.

    Attributes:
        road: the road context.
        time_s: f32[] s since reset.
        x, y, heading, speed, accel: f32[V] m, m, rad, m/s (longitudinal dx/dt), m/s^2.
        length, width: f32[V] m.
        valid: bool[V] vehicle present.
        ego_target_lane: int32[] the lane the ego's lateral controller steers to.
        ego_lateral_speed: f32[] m/s, ego_lateral_accel: f32[] m/s^2 (dy/dt, d2y/dt2): the
            start state of the ego's lateral polynomial.
    """

    road: Road
    time_s: jax.Array
    x: jax.Array
    y: jax.Array
    heading: jax.Array
    speed: jax.Array
    accel: jax.Array
    length: jax.Array
    width: jax.Array
    valid: jax.Array
    ego_target_lane: jax.Array
    ego_lateral_speed: jax.Array
    ego_lateral_accel: jax.Array

    @classmethod
    def of_vehicles(
        cls,
        road: Road,
        x,
        y,
        speed,
        valid=None,
        *,
        accel=None,
        time_s: float = 0.0,
        ego_target_lane: int | None = None,
        length: float = 4.5,
        width: float = 1.8,
    ) -> Observation:
        """A hand-made observation (tests, benchmarks, a planner called outside the world):
        vehicles `x, y, speed: [V]` (m, m, m/s; index 0 = ego) driving straight, all of one
        size, the ego steering to `ego_target_lane` (default: the lane it is in)."""
        x = jnp.asarray(x, jnp.float32)
        v = x.shape[-1]
        y = jnp.asarray(y, jnp.float32)
        target = lane_index(road, y[0]) if ego_target_lane is None else ego_target_lane
        return cls(
            road=road,
            time_s=jnp.float32(time_s),
            x=x,
            y=y,
            heading=jnp.zeros(v, jnp.float32),
            speed=jnp.asarray(speed, jnp.float32),
            accel=jnp.zeros(v, jnp.float32) if accel is None else jnp.asarray(accel, jnp.float32),
            length=jnp.full(v, length, jnp.float32),
            width=jnp.full(v, width, jnp.float32),
            valid=jnp.ones(v, bool) if valid is None else jnp.asarray(valid, bool),
            ego_target_lane=jnp.asarray(target, jnp.int32),
            ego_lateral_speed=jnp.float32(0.0),
            ego_lateral_accel=jnp.float32(0.0),
        )


def nearest_vehicle_indices(obs: Observation, count: int) -> jax.Array:
    """int32[count]: the ego (index 0), then the `count - 1` nearest valid exo-vehicles by
    centre distance, nearest first. With fewer valid vehicles the last slots hold invalid
    ones (check `obs.valid`). The neighbourhood planners and RL observations look at."""
    dist = jnp.hypot(obs.x - obs.x[0], obs.y - obs.y[0])
    dist = jnp.where(obs.valid, dist, jnp.inf).at[0].set(-1.0)
    _, index = jax.lax.top_k(-dist, count)
    return index


def apply_ego_action(
    road: Road, x: jax.Array, y: jax.Array, target_lane: jax.Array, action: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """New target lane (int32[]) and whether the action was executed (bool[]).

    What an `Action` does to the lane the ego steers to, in every world and in the
    planner's model: a lane change to a lane that does not exist at `x` is not executed.
    Unbatched; `x`, `y` m are the ego's centre, `action` an `Action` code.
    """
    action = jnp.asarray(action, jnp.int32)
    current = rd.lane_index(road, y)
    delta = jnp.where(
        action == Action.LEFT_LANE_CHANGE, 1, jnp.where(action == Action.RIGHT_LANE_CHANGE, -1, 0)
    )
    candidate = current + delta
    is_change = delta != 0
    allowed = rd.lane_exists(road, candidate, x)
    executed = jnp.where(is_change, allowed, True)
    new_target = jnp.where(is_change & allowed, candidate, target_lane).astype(jnp.int32)
    return new_target, executed


PolicyFn = Callable[[jax.Array, Observation], EgoCommand]
"""`policy_fn(key, obs) -> EgoCommand`, unbatched, jit-compatible: a stateless agent."""


def lane_keep_policy(key: jax.Array, obs: Observation) -> EgoCommand:
    """The built-in ego policy: always LANE_KEEP with the default TTC speed rule."""
    del key, obs
    return EgoCommand.lane(Action.LANE_KEEP)


@runtime_checkable
class AgentProtocol(Protocol):
    """What drives the ego in any world: a pytree (its arrays are traced, its static
    settings live in the tree structure) with two pure, unbatched, jit- and vmap-able
    functions. `cidjax.planning.Agent` (inference plus a planner) and `PolicyAgent` are
    the shipped ones; a world calls `act` every 0.25 s with what it observes."""

    def init(self, road: Road, key: jax.Array) -> Any:
        """The agent's state before its first observation of an episode on `road`."""
        ...

    def act(
        self, key: jax.Array, state: Any, obs: Observation
    ) -> tuple[EgoCommand, Any, dict[str, jax.Array]]:
        """One decision: the command, the new state and an info dict of arrays (fixed
        keys per agent, so that the steps of an episode and batches of episodes stack)."""
        ...


@flax.struct.dataclass
class PolicyAgent:
    """A stateless `PolicyFn` as an agent (no state, no info)."""

    policy: PolicyFn = flax.struct.field(pytree_node=False)

    def init(self, road: Road, key: jax.Array) -> tuple[()]:
        del road, key
        return ()

    def act(
        self, key: jax.Array, state: tuple[()], obs: Observation
    ) -> tuple[EgoCommand, tuple[()], dict[str, jax.Array]]:
        return self.policy(key, obs), state, {}


LANE_KEEP_AGENT = PolicyAgent(lane_keep_policy)
"""The built-in ego: always LANE_KEEP with the default speed rule."""


def as_agent(agent_or_policy: AgentProtocol | PolicyFn) -> AgentProtocol:
    """`agent_or_policy` as an agent: an object with `init`/`act` as is, a bare
    `policy_fn(key, obs)` wrapped in `PolicyAgent`.

    Raises:
      TypeError: neither an agent nor a callable.
    """
    if hasattr(agent_or_policy, "act") and hasattr(agent_or_policy, "init"):
        return agent_or_policy
    if callable(agent_or_policy):
        return PolicyAgent(agent_or_policy)
    raise TypeError(
        "expected an agent (init(road, key), act(key, state, obs)) or a policy_fn(key, obs) "
        f"-> EgoCommand, got {type(agent_or_policy).__name__}"
    )
