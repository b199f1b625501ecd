"""What the rule-based baselines see around the ego: lanes, leaders and followers.

Both baselines read the same `Surroundings`, built from an `Observation` with the road
queries of `cidjax.road` and the leader search of `cidjax.trajectory` (a follower is the
leader of the mirrored road, `x -> -x`). Lanes are indexed by side: `RIGHT = 0`,
`CURRENT = 1`, `LEFT = 2` (offsets -1, 0, +1 from the lane containing the ego's centre).

A vehicle counts in a lane when its body overlaps the lane by more than `margin` m
laterally (not only when its centre is in it), so a swerving or lane-changing car blocks
both lanes it straddles. Unbatched; jit/vmap-safe.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from cidjax import road as rd
from cidjax import trajectory as tj
from cidjax.interface import EgoCommand, Observation, SpeedMode
from cidjax.planning import PlannerInputs
from cidjax.types import STEP_SECONDS, Action

RIGHT, CURRENT, LEFT = 0, 1, 2
"""Side indices into the `[3]` arrays of `Surroundings`."""

SIDE_OFFSETS = (-1, 0, 1)
"""Lane offset of each side index (lane 0 is the rightmost lane; left = +1)."""

_ALONGSIDE_M = 1e-3

SIDE_ACTIONS = (Action.RIGHT_LANE_CHANGE, Action.LANE_KEEP, Action.LEFT_LANE_CHANGE)
"""The ego action that leads to each side."""


@struct.dataclass
class BaselineState:
    """Per-episode state of the rule-based planners.

    Attributes:
      last_change_s: f32[] s, observation time of the last lane change commanded
        (-1e9 before the first), for the minimum time between lane changes.
    """

    last_change_s: jax.Array


def initial_state() -> BaselineState:
    """The state at the start of an episode (no lane change yet)."""
    return BaselineState(last_change_s=jnp.float32(-1.0e9))


@struct.dataclass
class Surroundings:
    """The ego's neighbourhood, per side (right, current, left lane). Unbatched.

    Attributes:
      lane: int32[] lane containing the ego's centre.
      changing: bool[] a lane change is under way (the ego's target lane is not `lane`).
      exists: bool[3] the side's lane exists at the ego's x.
      room: f32[3] m from the ego's front bumper to where that lane drops
        (`cidjax.road.NO_LANE_END` minus half a length when it does not).
      lead_gap: f32[3] m bumper to bumper to the nearest vehicle ahead in that lane
        (`cidjax.trajectory.NO_LEADER_GAP` when none; negative when overlapping).
      lead_speed, lead_accel: f32[3] m/s, m/s^2 of that vehicle (0 when none).
      lead_index: int32[3] its index (-1 when none).
      lag_gap: f32[3] m from the nearest vehicle behind in that lane (its front bumper)
        to the ego's rear bumper (`NO_LEADER_GAP` when none).
      lag_speed: f32[3] m/s of that vehicle (0 when none); lag_index: int32[3].
    """

    lane: jax.Array
    changing: jax.Array
    exists: jax.Array
    room: jax.Array
    lead_gap: jax.Array
    lead_speed: jax.Array
    lead_accel: jax.Array
    lead_index: jax.Array
    lag_gap: jax.Array
    lag_speed: jax.Array
    lag_index: jax.Array


def lane_occupancy(road: rd.Road, y, width, lanes, margin: float) -> jax.Array:
    """bool[..., V, L]: vehicle body (centre `y` f32[..., V], `width` m) overlaps lane
    `lanes` int32[L] by more than `margin` m laterally."""
    w = road.lane_width
    lo = jnp.asarray(lanes, jnp.float32) * w + margin
    hi = (jnp.asarray(lanes, jnp.float32) + 1.0) * w - margin
    top = (y + 0.5 * width)[..., None]
    bottom = (y - 0.5 * width)[..., None]
    return (top > lo) & (bottom < hi)


def lateral_speed(inputs: PlannerInputs) -> jax.Array:
    """f32[V] m/s, each vehicle's lateral speed over the last step of the pose history
    (0 where either pose is missing)."""
    hy, ok = inputs.history_y, inputs.history_valid
    return jnp.where(ok[-1] & ok[-2], (hy[-1] - hy[-2]) / STEP_SECONDS, 0.0)


def surroundings(inputs: PlannerInputs, margin: float, lookahead_s: float = 0.0) -> Surroundings:
    """Leaders, followers, existence and room of the ego's right / current / left lanes.

    A vehicle occupies the lanes its body overlaps (by more than `margin` m) now or at any
    time within the next `lookahead_s` s if it kept its current lateral speed (from the
    pose history): a car already moving into a lane counts there. `lookahead_s = 0`: now.
    """
    obs = inputs.obs
    road = obs.road
    lane = rd.lane_index(road, obs.y[0])
    lanes = lane + jnp.asarray(SIDE_OFFSETS, jnp.int32)
    x0, len0 = obs.x[0], obs.length[0]
    others = obs.valid & (jnp.arange(obs.x.shape[-1]) != 0)
    drift = lateral_speed(inputs) * lookahead_s
    low = jnp.minimum(obs.y, obs.y + drift)
    high = jnp.maximum(obs.y, obs.y + drift)
    swept = 0.5 * (low + high)
    occupied = lane_occupancy(road, swept, obs.width + (high - low), lanes, margin)
    candidate = occupied.T & others  # [3, V]
    x3 = jnp.broadcast_to(x0, (3,))
    len3 = jnp.broadcast_to(len0, (3,))
    # find_leader wants centres strictly ahead; shifting the query back by _ALONGSIDE_M
    # (and lengthening it so that its front bumper stays put) makes a car exactly
    # alongside a leader with a negative gap instead of neither leader nor follower.
    lead = tj.find_leader(
        x3 - _ALONGSIDE_M, len3 + 2 * _ALONGSIDE_M, obs.x, obs.length, obs.speed, candidate
    )
    lag = tj.find_leader(-x3, len3, -obs.x, obs.length, obs.speed, candidate)
    lead_accel = jnp.where(lead.index >= 0, obs.accel[jnp.maximum(lead.index, 0)], 0.0)
    exists = rd.lane_exists(road, lanes, x0)
    room = rd.distance_to_lane_end(road, lanes, x0) - 0.5 * len0
    return Surroundings(
        lane=lane,
        changing=obs.ego_target_lane != lane,
        exists=exists,
        room=room,
        lead_gap=lead.gap,
        lead_speed=lead.speed,
        lead_accel=lead_accel,
        lead_index=lead.index,
        lag_gap=lag.gap,
        lag_speed=lag.speed,
        lag_index=lag.index,
    )


def front_obstacle(s: Surroundings, side) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(gap m, speed m/s, accel m/s^2) of what is ahead in lane `side`: the leader, or the
    lane's end as a stopped obstacle when that is nearer."""
    gap, speed, accel = s.lead_gap[side], s.lead_speed[side], s.lead_accel[side]
    end_nearer = (s.room[side] < gap) & lane_drops(s)[side]
    return (
        jnp.where(end_nearer, s.room[side], gap),
        jnp.where(end_nearer, 0.0, speed),
        jnp.where(end_nearer, 0.0, accel),
    )


def lane_drops(s: Surroundings) -> jax.Array:
    """bool[3]: the side's lane ends before the road does (its `room` is finite)."""
    return s.room < 0.5 * rd.NO_LANE_END


def nothing_ahead(gap) -> jax.Array:
    """bool[...]: a gap from `front_obstacle` that means no leader and no lane end."""
    return jnp.asarray(gap) >= 0.5 * tj.NO_LEADER_GAP


def target_side(obs: Observation, s: Surroundings) -> jax.Array:
    """int32[] side index of the lane the ego is steering to (CURRENT when not changing)."""
    return jnp.clip(obs.ego_target_lane - s.lane, -1, 1).astype(jnp.int32) + CURRENT


def destination_side(obs: Observation, s: Surroundings) -> jax.Array:
    """int32[] side index toward the destination lane (CURRENT when already in it)."""
    return jnp.sign(obs.road.dest_lane - s.lane).astype(jnp.int32) + CURRENT


def side_action(side) -> jax.Array:
    """int32[] `Action` code that moves to side index `side`."""
    return jnp.asarray(SIDE_ACTIONS, jnp.int32)[side]


def speed_command(action, target_speed) -> EgoCommand:
    """An `EgoCommand` with the lane `action` and a TARGET_SPEED of `target_speed` m/s."""
    return EgoCommand(
        action=jnp.asarray(action, jnp.int32),
        speed_mode=jnp.int32(SpeedMode.TARGET_SPEED),
        speed_value=jnp.maximum(jnp.asarray(target_speed, jnp.float32), 0.0),
    )
