"""The ego vehicle's controller: high-level action -> target lane, TTC speed, polynomials.

The lane rule (`apply_ego_action`) is importable on its own so that a planner's model can
mirror the world exactly:

- the ego holds a `target_lane`;
- LEFT_LANE_CHANGE sets it to `lane_index(y) + 1` and RIGHT_LANE_CHANGE to
  `lane_index(y) - 1`, if that lane exists at the ego's `x`; otherwise the action is not
  executed and the target is unchanged;
- LANE_KEEP leaves the target unchanged, so a lane change already started completes;
  it is always executed.

Lateral: once per step (`plan_ego`) a quintic toward the target lane centre, t1 from
`lateral_horizon`; the ego follows it exactly. Speed: the leader is observed once per
step (`ego_leader`), and a low-level loop at every integration sub-step
(`ego_longitudinal`) re-plans the quartic to eq. 3's end speed and eq. 4's end
acceleration with that leader's gap extrapolated by odometry, and applies its initial
acceleration. Re-planning at the sub-step rate matters: with one plan per 0.25 s the
quartic's lag makes the ego overshoot d_safe by metres (see docs/world.md). Everything
reads observables only, so a planner's model can run the same controller.
"""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp

from cidjax import road as rd
from cidjax import trajectory as tj
from cidjax.interface import EgoCommand, Observation, SpeedMode, apply_ego_action
from cidjax.road import Road
from cidjax.world.config import EgoConfig


@flax.struct.dataclass
class EgoPlan:
    """The ego's plan for the next step (unbatched).

    Attributes:
        target_lane: int32[] after the action; executed: bool[].
        speed_mode: int32[] and speed_value: f32[], copied from the command.
        leader: the `Leader` observed at the start of the step (`ego_leader`).
        start_x: f32[] m, the ego's x at the start of the step.
        lateral: `Quintic` in y from (y, lateral speed, lateral accel) to the target lane
            centre with zero lateral speed and acceleration, t1 from `lateral_horizon`.
    """

    target_lane: jax.Array
    executed: jax.Array
    speed_mode: jax.Array
    speed_value: jax.Array
    leader: tj.Leader
    start_x: jax.Array
    lateral: tj.Quintic


def ego_leader(road: Road, x, y, length, speed, valid, target_lane) -> tj.Leader:
    """The vehicle (or lane end) the TTC rule follows. Arrays f32/bool[V], index 0 = ego.

    Candidates: valid exo-vehicles whose centre is in the ego's current lane or in its
    target lane (by `lane_index` of their y: what the ego can observe); the end of either
    lane counts as a stopped obstacle where that lane drops.
    """
    lanes = rd.lane_index(road, y)
    current = rd.lane_index(road, y[0])
    others = valid & (jnp.arange(x.shape[-1]) != 0)
    candidate = others & ((lanes == current) | (lanes == target_lane))
    leader = tj.find_leader(x[0], length[0], x, length, speed, candidate)
    end = (
        jnp.minimum(
            rd.distance_to_lane_end(road, current, x[0]),
            rd.distance_to_lane_end(road, target_lane, x[0]),
        )
        - 0.5 * length[0]
    )
    nearer = end < leader.gap
    return tj.Leader(
        index=jnp.where(nearer, -1, leader.index),
        gap=jnp.where(nearer, end, leader.gap),
        speed=jnp.where(nearer, 0.0, leader.speed),
    )


def ego_end_speed(road: Road, leader: tj.Leader, speed_mode, speed_value, cfg: EgoConfig):
    """End speed s1' (m/s) of the longitudinal quartic.

    TTC_DEFAULT -> eq. 3 with `cfg.d_safe`; SAFE_DISTANCE -> eq. 3 with d_safe =
    `speed_value` m; TARGET_SPEED -> `speed_value` m/s clipped to [0, v_max] (no TTC cap:
    the planner owns its speed). v_max = `cfg.v_max_factor` x the speed limit.
    """
    v_max = cfg.v_max_factor * road.speed_limit
    mode = jnp.asarray(speed_mode, jnp.int32)
    d_safe = jnp.where(mode == SpeedMode.SAFE_DISTANCE, speed_value, cfg.d_safe)
    ttc = tj.ttc_end_speed(leader.speed, leader.gap, cfg.a_max, d_safe, v_max)
    return jnp.where(mode == SpeedMode.TARGET_SPEED, jnp.clip(speed_value, 0.0, v_max), ttc)


def lateral_horizon(road: Road, y: jax.Array, target_lane: jax.Array, cfg: EgoConfig):
    """t1 (s) of the lateral quintic: lc_duration_s x (distance to the target centre / lane
    width), at least lat_min_horizon_s. A function of observables only, so a planner's
    model can reproduce it; a full lane change gets lc_duration_s."""
    remaining = jnp.abs(rd.lane_center_y(road, target_lane) - y) / road.lane_width
    return jnp.maximum(cfg.lc_duration_s * remaining, cfg.lat_min_horizon_s)


def plan_ego(road: Road, obs: Observation, command: EgoCommand, cfg: EgoConfig) -> EgoPlan:
    """Apply the command's action and build the step's lateral quintic (unbatched)."""
    y = obs.y[0]
    target_lane, executed = apply_ego_action(road, obs.x[0], y, obs.ego_target_lane, command.action)
    lateral = tj.quintic(
        y,
        obs.ego_lateral_speed,
        obs.ego_lateral_accel,
        rd.lane_center_y(road, target_lane),
        lateral_horizon(road, y, target_lane, cfg),
    )
    leader = ego_leader(road, obs.x, obs.y, obs.length, obs.speed, obs.valid, target_lane)
    return EgoPlan(
        target_lane=target_lane,
        executed=executed,
        speed_mode=jnp.asarray(command.speed_mode, jnp.int32),
        speed_value=jnp.asarray(command.speed_value, jnp.float32),
        leader=leader,
        start_x=obs.x[0],
        lateral=lateral,
    )


def ego_longitudinal(plan: EgoPlan, road: Road, x, speed, accel, tau, dt, cfg: EgoConfig):
    """One sub-step of the ego's speed loop (runs every dt s on the ego's own state).

    The ego observes the others every step only: the leader is the one observed at the
    start of the step, its gap extrapolated at constant speed with the ego's own odometry,
    gap(tau) = gap_0 + v_leader tau - (x - start_x). The quartic is re-planned from the
    ego's (x, speed, accel) to eq. 3's end speed and eq. 4's end acceleration over
    t1 = `cfg.lon_horizon_s`, and its acceleration at dt / 2 is applied, clipped to
    [-max_decel, max_accel]; the speed is floored at 0 (the ego never reverses).
    `x`, `speed`, `accel` are the ego's (scalars); `tau` s into the step.
    Returns (dx m, new speed m/s, applied acceleration m/s^2).
    """
    gap = plan.leader.gap + plan.leader.speed * tau - (x - plan.start_x)
    leader = plan.leader.replace(gap=gap)
    end_speed = ego_end_speed(road, leader, plan.speed_mode, plan.speed_value, cfg)
    end_accel = tj.ttc_end_acceleration(end_speed, speed, cfg.lon_horizon_s)
    poly = tj.quartic(0.0, speed, accel, end_speed, end_accel, cfg.lon_horizon_s)
    _, _, accel_cmd = tj.evaluate_quartic(poly, 0.5 * dt)
    applied = jnp.clip(accel_cmd, -cfg.max_decel, cfg.max_accel)
    new_speed = jnp.maximum(speed + applied * dt, 0.0)
    return 0.5 * (speed + new_speed) * dt, new_speed, (new_speed - speed) / dt


def ego_lateral(plan: EgoPlan, tau):
    """The ego's (y m, lateral speed m/s, lateral accel m/s^2) tau s into the step: exact
    values of the step's quintic."""
    return tj.evaluate_quintic(plan.lateral, tau)
