"""The CID POMDP model (paper IV-B): state, legal actions, transition, reward, observation key.

Everything here is unbatched (one scenario, V vehicles, index 0 = ego) and pure; the
search vmaps it over scenarios and actions. Dynamic per-decision context (road, vehicle
sizes, the ego's belief about each vehicle's erratic-ness) lives in `CIDParams`; static
settings in `cidjax.cid.config.CIDConfig`.

Transition (`step`): every vehicle follows the paper's TTC trajectory predictor
(`cidjax.trajectory`): a quintic in y toward the centre of its target lane (zero lateral
speed and acceleration at the end) and a quartic in x toward the eq. 3 end speed behind
its leader with the eq. 4 end acceleration; the polynomials are re-fitted every 0.25 s
from the current state (receding horizon) and evaluated at 0.25 s. Exo-vehicles use the
d_safe of their (hidden) style and get Gaussian pose noise (eq. 5) with a style-dependent
spread. The ego follows the same rules for the chosen action, noise-free, with a d_safe
that grows with the *believed* erratic-ness of its leader (the ego does not know the
sampled style). Under the importance proposal q the noise mean of erratic vehicles near
the ego is shifted toward the ego and `step` returns the likelihood ratio p/q.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from cidjax import geometry, trajectory
from cidjax import road as road_lib
from cidjax.cid.config import CIDConfig
from cidjax.interface import apply_ego_action
from cidjax.types import (
    HISTORY_STEPS,
    STEP_SECONDS,
    Action,
    Intent,
    is_lat_erratic,
    is_lon_erratic,
)

LANE_OFFSET = jnp.array([0, 1, -1], jnp.int32)
"""Lane index change of each `Action` / `Intent` (LEFT = +1 lane, RIGHT = -1 lane)."""

MAX_EXO_LATERAL_SPEED = 2.0
"""m/s, clip of an exo-vehicle's lateral speed estimated from its pose history."""

ARRIVAL_MARGIN = 0.4
"""m: an exo-vehicle less than this past its lane's centre, in its intent's direction,
still counts as arriving in that lane. The world's cars overshoot the new lane's centre
at the end of a lane change (64 normal episodes, 249 changes: median 0.16 m, 99th
percentile 0.30 m) while the classifier still reports the change."""

ARRIVAL_MIN_MOVE = 0.02
"""m: a signalling exo-vehicle within `ARRIVAL_MARGIN` of its lane centre counts as
arriving there only if it moved at least this far in its intent's direction over its
pose history (0.75 s) and its lateral motion is slowing (the second half of a lane
change), or it is still `ARRIVAL_APPROACH` short of the centre. One that holds still is
waiting to change (at a lane end, or for a gap); one whose lateral motion grows is
starting to change. Both head for the next lane (`benchmarks/exo_target_lanes.py`)."""

ARRIVAL_APPROACH = 0.3
"""m: an exo-vehicle this far short of its lane centre, in its intent's direction, is
arriving there whether or not it moves (a laterally erratic car that paused mid-swerve)."""

MERGE_YIELD_GAP = 3.0
"""m, bumper to bumper: a car that signals a change into a vehicle's lane but has not
started moving toward it leads that vehicle only if its rear is at least this far ahead
of the vehicle's front. Closer, the changing car waits for it: MOBIL starts a change only
with more than `min_gap` (2-3 m in the world's configs) behind it. Without this bound
the ego stopped beside the rear of a car waiting at its lane's end and each waited for
the other (normal-dense episode 17, 200 s). A car already moving in leads at any gap."""


@struct.dataclass
class StyleParams:
    """The per-style values of the predictor (traced: a sweep over them does not
    recompile), each f32[4] in `Style` order: exo_d_safe (m, eq. 3), sigma_lon and
    sigma_lat (m per 0.25 s step, the pose noise of eq. 5)."""

    exo_d_safe: jax.Array
    sigma_lon: jax.Array
    sigma_lat: jax.Array

    @classmethod
    def of(cls, config: CIDConfig) -> StyleParams:
        """The values of `config.predictor`."""
        p = config.predictor
        return cls(
            exo_d_safe=jnp.asarray(p.exo_d_safe, jnp.float32),
            sigma_lon=jnp.asarray(p.sigma_lon, jnp.float32),
            sigma_lat=jnp.asarray(p.sigma_lat, jnp.float32),
        )


@struct.dataclass
class CIDParams:
    """Per-decision context shared by all scenarios (unbatched; V vehicles, 0 = ego): the
    `params` of the solver's `Model` protocol.

    Attributes:
      road: the road context.
      length, width: f32[V] m, vehicle sizes.
      valid: bool[V], vehicle present.
      lon_erratic: f32[V], believed P(LONGITUDINALLY or BOTH erratic) (the ego's d_safe).
      lat_erratic: f32[V], believed P(LATERALLY or BOTH erratic).
      desired_speed: f32[V] m/s, v_max of eq. 3 per vehicle: the speed limit for the
        ego; an exo-vehicle's speed at the root (capped by the limit) -- a driver keeps
        the speed it chose when the road ahead is free (velocity keeping).
      style: `StyleParams`, the per-style d_safe and pose noise.
      use_importance: bool[], the search's tree edges draw from the importance proposal
        (IS-DESPOT) or from the model (plain DESPOT): traced, so that both share one
        compiled program.
    """

    road: road_lib.Road
    length: jax.Array
    width: jax.Array
    valid: jax.Array
    lon_erratic: jax.Array
    lat_erratic: jax.Array
    desired_speed: jax.Array
    style: StyleParams
    use_importance: jax.Array


@struct.dataclass
class CIDState:
    """One scenario of the CID POMDP (unbatched; V vehicles, index 0 = ego).

    Attributes:
      x, y: f32[V] m, centre position (x along the road, y to the left).
      speed, accel: f32[V] m/s, m/s^2, longitudinal.
      lat_speed, lat_accel: f32[V] m/s, m/s^2, lateral.
      target_lane: int32[V], lane each vehicle heads for (exo: from its intent at the
        root; ego: from the last action).
      intent, style: int32[V], hidden intent (`Intent`) and style (`Style`) of each
        exo-vehicle (ego entries are 0 and unused).
      hist_x, hist_y: f32[4, V] m, last 4 poses, oldest first, last row = (x, y).
      terminal: bool[], the ego collided or reached the goal.
      collided: bool[], the ego collided.
      depth: int32[], steps simulated since the root (the search's tree depth).
    """

    x: jax.Array
    y: jax.Array
    speed: jax.Array
    accel: jax.Array
    lat_speed: jax.Array
    lat_accel: jax.Array
    target_lane: jax.Array
    intent: jax.Array
    style: jax.Array
    hist_x: jax.Array
    hist_y: jax.Array
    terminal: jax.Array
    collided: jax.Array
    depth: jax.Array


def lateral_progress(direction: jax.Array, y: jax.Array, hist_y: jax.Array) -> jax.Array:
    """f32[...] m each vehicle moved in `direction` (+1 left, -1 right) over its pose
    history: from the oldest pose `hist_y[0]` (f32[4, ...]) to `y` (f32[...])."""
    return direction * (y - hist_y[0])


def arrives_in_lane(
    direction: jax.Array, past_centre: jax.Array, y: jax.Array, hist_y: jax.Array
) -> jax.Array:
    """bool[...]: a car signalling a change in `direction` (+1 left, -1 right) is arriving
    in its current lane rather than heading for the next one (`initial_state`).

    It is less than `ARRIVAL_MARGIN` past the lane centre (`past_centre`, m in
    `direction`) and either moved `ARRIVAL_MIN_MOVE` toward it over its poses with its
    lateral motion slowing, or is still `ARRIVAL_APPROACH` short of the centre. `y`:
    f32[...] m now; `hist_y`: f32[4, ...] m, the last 4 poses, oldest first, the newest
    being `y`'s.
    """
    moved = lateral_progress(direction, y, hist_y)
    slowing = direction * (hist_y[-1] - hist_y[-2]) <= direction * (hist_y[1] - hist_y[0])
    return (past_centre < ARRIVAL_MARGIN) & (
        ((moved >= ARRIVAL_MIN_MOVE) & slowing) | (past_centre < -ARRIVAL_APPROACH)
    )


def _exo_lanes(params: CIDParams, state: CIDState) -> tuple[jax.Array, jax.Array]:
    """(int32[V] every vehicle's lane by its observed y, bool[V] valid exo-vehicles)."""
    lane = road_lib.lane_index(params.road, state.y)
    return lane, params.valid & (jnp.arange(state.x.shape[0]) > 0)


def legal_actions(config: CIDConfig, params: CIDParams, state: CIDState) -> jax.Array:
    """bool[3]: which `Action`s the road and the traffic allow for the ego now (paper:
    context prunes).

    LANE_KEEP is always legal; a lane change is legal when the neighbouring lane exists at
    the ego's position and still exists where the manoeuvre would end (x + v * T_lc), and
    (with `config.lane_change_rear_gap`) no car there blocks it (`lane_change_blocked`),
    (with `config.lane_change_front_decel`) it does not cut in behind a much slower car
    (`lane_change_cuts_in`), and (with `config.lane_change_rear_decel`) it does not cut
    in front of a much faster one (`lane_change_squeezes_follower`).
    """
    road = params.road
    lane = road_lib.lane_index(road, state.y[0])
    x_end = state.x[0] + state.speed[0] * config.predictor.lane_change_time
    target = lane + LANE_OFFSET
    ok = road_lib.lane_exists(road, target, state.x[0]) & road_lib.lane_exists(road, target, x_end)
    if config.lane_change_rear_gap is not None:
        ok = ok & ~lane_change_blocked(params, state, target, config.lane_change_rear_gap)
    if config.lane_change_front_decel is not None:
        ok = ok & ~lane_change_cuts_in(params, state, target, config.lane_change_front_decel)
    if config.lane_change_rear_decel is not None:
        ok = ok & ~lane_change_squeezes_follower(
            params, state, target, config.lane_change_rear_decel
        )
    return ok.at[Action.LANE_KEEP].set(True)


def lane_change_cuts_in(
    params: CIDParams, state: CIDState, target: jax.Array, max_decel: float
) -> jax.Array:
    """bool[...] for lanes `target` (int32[...]): the ego, at its speed now, would have to
    brake harder than `max_decel` m/s^2 to match the speed of the nearest valid car ahead
    in that lane (by its observed y) within the bumper-to-bumper gap: (v_ego - v_lead)^2
    / (2 gap). A car beside (gap <= 0) counts as needing infinite braking.

    Why: the model's ego may brake at its actuator limit (8 m/s^2), so cutting in at
    12 m/s 5 m behind a 4.6 m/s queue looked safe; in the human-like world the ego then
    braked next to the queue's cars, which sit up to 1 m toward its lane, and hit one
    (normal-queue episode 2), or cut in and out of the queue for a minute (episode 24).
    """
    lane, others = _exo_lanes(params, state)
    candidate = others & (lane == target[..., None])
    lead = trajectory.find_leader(
        state.x[0], params.length[0], state.x, params.length, state.speed, candidate
    )
    closing = jnp.maximum(state.speed[0] - lead.speed, 0.0)
    needed = closing**2 / (2.0 * jnp.maximum(lead.gap, 1e-3))
    return (lead.index >= 0) & ((lead.gap <= 0.0) | (needed > max_decel))


def lane_change_squeezes_follower(
    params: CIDParams, state: CIDState, target: jax.Array, max_decel: float
) -> jax.Array:
    """bool[...] for lanes `target` (int32[...]): the nearest valid car behind the ego in
    that lane (by its observed y) would have to brake harder than `max_decel` m/s^2 to
    match the ego's speed within the gap from its front bumper to the ego's rear:
    (v_follower - v_ego)^2 / (2 gap). A car beside (gap <= 0) counts as needing infinite
    braking. MOBIL's safety criterion on the new follower (b_safe), kinematically.

    Why: `lane_change_blocked` tests the gap alone. In the human-like world's
    normal-dense episode 25 the ego, stopped at the end of its lane, started a change
    with a car 2.0 m behind in the target lane closing at 7.2 m/s (13 m/s^2 needed); the
    car stopped with its front 1.2 m past the ego's rear, and they touched.
    """
    lane, others = _exo_lanes(params, state)
    candidate = others & (lane == target[..., None])
    follower = trajectory.find_leader(  # the nearest car behind: find_leader with x mirrored
        -state.x[0], params.length[0], -state.x, params.length, state.speed, candidate
    )
    closing = jnp.maximum(follower.speed - state.speed[0], 0.0)
    needed = closing**2 / (2.0 * jnp.maximum(follower.gap, 1e-3))
    return (follower.index >= 0) & ((follower.gap <= 0.0) | (needed > max_decel))


def lane_change_blocked(
    params: CIDParams, state: CIDState, target: jax.Array, rear_gap: float
) -> jax.Array:
    """bool[...] for lanes `target` (int32[...]): a valid exo-vehicle in that lane (by
    its observed y, not its hidden intent) is beside the ego, or behind it with less
    than `rear_gap` m from its front bumper to the ego's rear bumper (all m).

    Why: MOBIL's safety test on the new follower, in its simplest form. The planners' leaf
    check (`lane_change_conflict`) moves the other cars at constant speed, so a car almost
    beside the ego looked clear as long as the ego was faster; in SUMO the ego then braked
    for its new leader, the car behind did not yield, and the two touched (docs/sumo.md).
    """
    lane, others = _exo_lanes(params, state)
    half = 0.5 * params.length
    ego_front = state.x[0] + half[0]
    ego_rear = state.x[0] - half[0] - rear_gap
    overlaps = (state.x - half < ego_front) & (state.x + half > ego_rear) & others
    return jnp.any((lane == target[..., None]) & overlaps, -1)


def ego_target_lane(params: CIDParams, state: CIDState, action: jax.Array) -> jax.Array:
    """int32[], the lane the ego heads for under `action`: the world's own lane rule
    (`cidjax.interface.apply_ego_action`; LANE_KEEP keeps the current target)."""
    target, _ = apply_ego_action(params.road, state.x[0], state.y[0], state.target_lane[0], action)
    return target


def _lateral_time(config: CIDConfig, lane_width: jax.Array, dy: jax.Array) -> jax.Array:
    """Duration (s) of the lateral quintic: proportional to the lateral distance left."""
    t = config.predictor.lane_change_time * jnp.abs(dy) / lane_width
    return jnp.clip(t, config.predictor.min_lateral_time, config.predictor.lane_change_time)


def lateral_plan(config: CIDConfig, road: road_lib.Road, state: CIDState) -> trajectory.Quintic:
    """Every vehicle's lateral quintic (fields [V]) from its lateral state to its target
    lane, over `_lateral_time` of the distance left (the predictor's y motion).

    The target is the lane centre for the ego and for a vehicle changing lanes (or
    arriving in its new lane); an exo-vehicle whose intent is LANE_KEEP keeps its offset
    from the centre. Why: people hold an
    offset (median 0.27 m on US-101), and sending a car 0.6 m off centre back to the
    centre predicted 0.6 m of room that was not there (CID hit a nearly stopped car in
    the human-like world; `docs/evaluation.md`).
    """
    lane_now = road_lib.lane_index(road, state.y)
    offset = state.y - road_lib.lane_center_y(road, lane_now)
    keeps_lane = (state.intent == Intent.LANE_KEEP) & (state.target_lane == lane_now)
    keeps_lane = keeps_lane.at[0].set(False)
    y_target = road_lib.lane_center_y(road, state.target_lane) + jnp.where(keeps_lane, offset, 0.0)
    t_lat = _lateral_time(config, road.lane_width, y_target - state.y)
    return trajectory.quintic(state.y, state.lat_speed, state.lat_accel, y_target, t_lat)


def ego_d_safe(config: CIDConfig, params: CIDParams, leader: jax.Array) -> jax.Array:
    """The ego's safe distance (m) behind vehicle `leader` (int32[], -1 = none).

    d_safe = ego_d_safe + lon_extra * P(lon. erratic) + lat_extra * P(lat. erratic), with
    the believed probabilities of the leader: the ego keeps more room from drivers it
    believes erratic (paper V-B: CID "slows down to keep a safe distance").
    """
    index = jnp.maximum(leader, 0)
    extra = (
        config.ego.d_safe_lon_erratic * params.lon_erratic[index]
        + config.ego.d_safe_lat_erratic * params.lat_erratic[index]
    )
    return config.ego.d_safe + jnp.where(leader >= 0, extra, 0.0)


def _lateral_threats(
    config: CIDConfig, params: CIDParams, lane: jax.Array, ego_lane: jax.Array
) -> jax.Array:
    """bool[V]: vehicles in a lane next to `ego_lane` that the ego believes laterally
    erratic (P >= lateral_threat_probability): they may swerve in, so they count as its
    leaders (`lane` int32[V] is every vehicle's lane)."""
    threat = params.lat_erratic >= config.ego.lateral_threat_probability
    return threat & (jnp.abs(lane - ego_lane) == 1)


def _leaders(
    config: CIDConfig, params: CIDParams, state: CIDState
) -> tuple[trajectory.Leader, trajectory.Leader]:
    """The leader of every vehicle (fields [V]) in its current or target lane, and the
    ego's nearest lateral threat ahead (fields []): a vehicle in a lane adjacent to its
    target lane that it believes laterally erratic (P >= lateral_threat_probability),
    which may swerve in.

    A leader is a vehicle whose centre is in one of those two lanes, or an exo-vehicle
    changing lanes (target lane != its lane) *into* one of them that is moving toward it
    (`ARRIVAL_MIN_MOVE` over the history) or, still, has its rear `MERGE_YIELD_GAP` or
    more ahead of the follower's front: the world's drivers yield to a car that moves
    into their lane, and without this the model's ego drove up to a car merging in ahead
    of it until it crossed the line (normal-dense episodes 4 and 52).
    """
    road = params.road
    lane = road_lib.lane_index(road, state.y)
    v = state.x.shape[0]
    other_lane = lane[None, :]
    in_lane = (other_lane == lane[:, None]) | (other_lane == state.target_lane[:, None])
    merging = (state.target_lane != lane) & (jnp.arange(v) > 0)
    toward = jnp.sign(state.target_lane - lane)
    moving_in = lateral_progress(toward, state.y, state.hist_y) >= ARRIVAL_MIN_MOVE
    other_target = state.target_lane[None, :]
    gap = trajectory.bumper_gap(state.x, params.length, state.x[None, :], params.length[None, :])
    merges_in = (
        merging[None, :]
        & ((other_target == lane[:, None]) | (other_target == state.target_lane[:, None]))
        & (moving_in[None, :] | (gap >= MERGE_YIELD_GAP))
    )
    candidate = (in_lane | merges_in) & params.valid[None, :] & ~jnp.eye(v, dtype=bool)
    leader = trajectory.find_leader(
        state.x, params.length, state.x, params.length, state.speed, candidate
    )
    threat = _lateral_threats(config, params, lane, state.target_lane[0])
    threat = threat & params.valid & (jnp.arange(v) > 0)
    ego_threat = trajectory.find_leader(
        state.x[0], params.length[0], state.x, params.length, state.speed, threat
    )
    return leader, ego_threat


def _per_vehicle(ego_value: float, exo_value: float, v: int) -> jax.Array:
    """f32[V]: `ego_value` at index 0, `exo_value` elsewhere."""
    return jnp.full((v,), exo_value, jnp.float32).at[0].set(ego_value)


def end_speeds(config: CIDConfig, params: CIDParams, state: CIDState) -> tuple:
    """Eq. 3 end speeds f32[V] m/s of every vehicle, their leaders and d_safe f32[V] m.

    Exo-vehicles: d_safe of their style, `a_max`; the ego: belief-dependent d_safe
    (`ego_d_safe`) and `ego_a_max`, as the world's ego controller. The ego's end speed is
    the lower of eq. 3 behind its leader in its lane and behind its nearest lateral
    threat (`_leaders`), and its leader is the one that sets it: a threat nearer than a
    hard-braking leader further ahead must not hide that leader.
    """
    v = state.x.shape[0]
    leader, threat = _leaders(config, params, state)
    d_safe = params.style.exo_d_safe[state.style]
    d_safe = d_safe.at[0].set(ego_d_safe(config, params, leader.index[0]))
    a_max = _per_vehicle(config.ego.a_max, config.predictor.a_max, v)
    v1 = trajectory.ttc_end_speed(leader.speed, leader.gap, a_max, d_safe, params.desired_speed)
    threat_d_safe = ego_d_safe(config, params, threat.index)
    threat_v1 = trajectory.ttc_end_speed(
        threat.speed, threat.gap, config.ego.a_max, threat_d_safe, params.desired_speed[0]
    )
    binds = (threat.index >= 0) & (threat_v1 < v1[0])
    leader = jax.tree.map(
        lambda all_, ego: all_.at[0].set(jnp.where(binds, ego, all_[0])), leader, threat
    )
    v1 = v1.at[0].set(jnp.where(binds, threat_v1, v1[0]))
    d_safe = d_safe.at[0].set(jnp.where(binds, threat_d_safe, d_safe[0]))
    return v1, leader, d_safe


def predict(config: CIDConfig, params: CIDParams, state: CIDState):
    """Noise-free (x, y, speed, accel, lat_speed, lat_accel) after one step, and the eq. 3
    end speeds v1.

    Each a f32[V]; quartic in x toward the eq. 3/4 end state, quintic in y toward the
    target lane centre, both re-fitted from the current state and evaluated at 0.25 s.
    The ego's quartic (t1 = `ego_longitudinal_time`) gives its new speed, clipped to the
    actuator limits and the speed limit; its x advances at the mean of old and new speed.
    """
    road = params.road
    t1 = _per_vehicle(
        config.ego.longitudinal_time, config.predictor.longitudinal_time, state.x.shape[0]
    )
    v1, _, _ = end_speeds(config, params, state)
    a1 = trajectory.ttc_end_acceleration(v1, state.speed, t1)
    lon = trajectory.quartic(state.x, state.speed, state.accel, v1, a1, t1)
    x, speed, accel = trajectory.evaluate_quartic(lon, STEP_SECONDS)
    y, lat_speed, lat_accel = trajectory.evaluate_quintic(
        lateral_plan(config, road, state), STEP_SECONDS
    )
    speed = jnp.maximum(speed, 0.0)
    # The ego: actuator limits and the speed limit, integrated like the world's ego.
    v0 = state.speed[0]
    lo = v0 - config.ego.max_decel * STEP_SECONDS
    hi = v0 + config.ego.max_accel * STEP_SECONDS
    ego_speed = jnp.clip(speed[0], jnp.maximum(lo, 0.0), jnp.minimum(hi, road.speed_limit))
    x = x.at[0].set(state.x[0] + 0.5 * (v0 + ego_speed) * STEP_SECONDS)
    accel = accel.at[0].set((ego_speed - v0) / STEP_SECONDS)
    speed = speed.at[0].set(ego_speed)
    return (x, y, speed, accel, lat_speed, lat_accel), v1


def noise_shift(config: CIDConfig, params: CIDParams, state: CIDState) -> tuple:
    """The importance proposal q's noise means (mu_x, mu_y), f32[V] m each.

    An exo-vehicle within `proposal_range` m of the ego (longitudinally) has its noise
    mean moved toward the ego by `proposal_shift` sigma: in x when it is longitudinally
    erratic and in the ego's lane or the one it heads for (it brakes in front of / speeds
    into the ego), in y when it is laterally erratic and in an adjacent lane (it swerves
    toward the ego). Normal vehicles and far ones keep the true noise (mu = 0).
    """
    road = params.road
    dx = state.x[0] - state.x
    dy = state.y[0] - state.y
    near = params.valid & (jnp.abs(dx) < config.proposal.range)
    near = near.at[0].set(False)
    lane = road_lib.lane_index(road, state.y)
    ego_lanes = (lane == lane[0]) | (lane == state.target_lane[0])
    adjacent = jnp.abs(lane - lane[0]) <= 1
    sigma_x = params.style.sigma_lon[state.style]
    sigma_y = params.style.sigma_lat[state.style]
    shift = config.proposal.shift
    mu_x = jnp.where(near & ego_lanes & is_lon_erratic(state.style), jnp.sign(dx), 0.0)
    mu_y = jnp.where(near & adjacent & is_lat_erratic(state.style), jnp.sign(dy), 0.0)
    return shift * sigma_x * mu_x, shift * sigma_y * mu_y


def _log_ratio(eps: jax.Array, mu: jax.Array, sigma: jax.Array) -> jax.Array:
    """log N(eps; 0, s) - log N(eps; mu, s), elementwise."""
    return ((eps - mu) ** 2 - eps**2) / (2.0 * sigma**2)


def lane_term_factor(config: CIDConfig, road: road_lib.Road, ego_x: jax.Array) -> jax.Array:
    """Weight (f32, ego_x's shape) of the lane term at ego position `ego_x` m: 1 within
    `route_lane_distance` of the goal, `route_lane_factor` farther away.

    Non-decreasing in x, so the factor at the current position bounds every later one.
    """
    near_goal = road.goal_x - ego_x <= config.reward.route_lane_distance
    return jnp.where(near_goal, 1.0, config.reward.route_lane_factor).astype(jnp.float32)


def lane_term(
    config: CIDConfig, road: road_lib.Road, ego_x: jax.Array, ego_y: jax.Array
) -> jax.Array:
    """The reward's lane term (f32[], <= 0) of an ego at (`ego_x`, `ego_y`) m:
    -lane_weight d / d_max (d: lanes to the destination lane, d_max = num_lanes - 1, at
    least 1), times `lane_term_factor`."""
    d = road_lib.lanes_to_destination(road, ego_y).astype(jnp.float32)
    d_max = jnp.maximum(road.num_lanes - 1, 1).astype(jnp.float32)
    return -config.reward.lane_weight * d / d_max * lane_term_factor(config, road, ego_x)


def reward(config: CIDConfig, params: CIDParams, state: CIDState) -> tuple[jax.Array, jax.Array]:
    """Paper IV-B-5 reward of the ego in `state` and whether it is in collision.

    R = -100 d/d_max (d: lanes from the ego's lane to the destination lane, d_max = the
    widest lane distance, num_lanes - 1) + 20 (v - v_max)/v_max (ego speed, v_max = speed
    limit) - 1000 max((4 - d)^2, 1) summed over exo-vehicles in collision (oriented boxes
    overlap, as in the world; d = centre distance, m). Weights and the 4 m are `CIDConfig`
    fields; the lane term is scaled by `lane_term_factor` (1 everywhere with
    route_lane_factor = 1).

    Returns: (f32[] reward, bool[] collided).
    """
    road = params.road
    lane = lane_term(config, road, state.x[0], state.y[0])
    v_max = road.speed_limit
    speed_term = config.reward.speed_weight * (state.speed[0] - v_max) / v_max
    hit, distance = collisions(config, params, state)
    collision_term = -config.reward.collision_weight * collision_penalty(config, hit, distance)
    return lane + speed_term + collision_term, jnp.any(hit)


def arrival_lane_value(config: CIDConfig, params: CIDParams, state: CIDState) -> jax.Array:
    """Discounted lane term (f32[], <= 0) of the value horizon left after the ego reaches
    `goal_x` in `state`: the lane it arrives in is its lane for good.

    Without it, reaching the goal ends the lane term, and a lane change away from the
    destination lane a few metres before the goal costs only those few steps (seen: CID
    missed its destination once in 90 adversarial episodes, leaving the destination lane
    9 m before the goal to pass a slow car). With it, arriving in the wrong lane costs as
    much as driving on in it, and the upper bound (which assumes no more than that) stays
    an upper bound. 0 in the destination lane.
    """
    lane = lane_term(config, params.road, state.x[0], state.y[0])
    steps_after = jnp.maximum(config.value_steps - state.depth, 0).astype(jnp.float32)
    k = jnp.arange(1, config.value_steps + 1, dtype=jnp.float32)
    discounted = jnp.sum(jnp.where(k <= steps_after, config.discount**k, 0.0))
    return lane * discounted


def collisions(
    config: CIDConfig, params: CIDParams, state: CIDState
) -> tuple[jax.Array, jax.Array]:
    """bool[V] ego-exo overlap and f32[V] centre distance m (`ego_overlaps` of `state`)."""
    return ego_overlaps(config, params, state.x, state.y, state.lat_speed, state.speed)


def ego_overlaps(
    config: CIDConfig, params: CIDParams, x, y, lat_speed, speed
) -> tuple[jax.Array, jax.Array]:
    """Which valid exo-vehicles overlap the ego (bool[..., V]) and their centre distance
    (f32[..., V] m), for poses and speeds f32[..., V] with the ego at index 0. The ego's
    box is `config.reward.collision_margin` m larger on every side.

    The world's test (`cidjax.geometry.directed_boxes_overlap`): rectangles
    oriented along each vehicle's velocity (`velocity_direction`). Axis-aligned boxes
    missed the corners of a car turning into the next lane: about 0.4 m of lateral reach
    at 10 degrees, enough for CID to start a lane change beside a car that the world then
    counted as a collision.
    """
    cos, sin = geometry.velocity_direction(lat_speed, speed)
    margin = 2.0 * config.reward.collision_margin
    hit = geometry.directed_boxes_overlap(
        x[..., :1],
        y[..., :1],
        (cos[..., :1], sin[..., :1]),
        params.length[0] + margin,
        params.width[0] + margin,
        x,
        y,
        (cos, sin),
        params.length,
        params.width,
    )
    hit = hit & params.valid.at[0].set(False)
    return hit, jnp.hypot(x - x[..., :1], y - y[..., :1])


def collision_penalty(config: CIDConfig, hit: jax.Array, distance: jax.Array) -> jax.Array:
    """f32[...]: sum over vehicles (last axis) in collision of max((4 - d)^2, 1) (IV-B-5)."""
    penalty = jnp.maximum((config.reward.collision_distance - distance) ** 2, 1.0)
    return jnp.sum(jnp.where(hit, penalty, 0.0), -1)


def observation_key(config: CIDConfig, params: CIDParams, state: CIDState) -> jax.Array:
    """int32[] hash of the discretised poses and speeds of the valid vehicles.

    Positions are rounded to `obs_position_resolution` m and speeds to
    `obs_speed_resolution` m/s (the paper's observation is noise-free poses + speeds;
    discretisation only decides which scenarios share a DESPOT observation branch).
    Terminal states share one key per outcome.
    """
    qx = jnp.round(state.x / config.obs_position_resolution).astype(jnp.int32)
    qy = jnp.round(state.y / config.obs_position_resolution).astype(jnp.int32)
    qv = jnp.round(state.speed / config.obs_speed_resolution).astype(jnp.int32)
    fields = jnp.stack([qx, qy, qv], -1)
    fields = jnp.where(params.valid[:, None], fields, -1).reshape(-1).astype(jnp.uint32)
    # A vectorised multiplicative hash (odd multipliers, uint32 wrap-around) + one mix.
    multipliers = (2 * jnp.arange(fields.shape[0], dtype=jnp.uint32) + 1) * jnp.uint32(2654435761)
    h = jnp.sum(fields * multipliers, dtype=jnp.uint32)
    h = (h ^ (h >> 15)) * jnp.uint32(2246822519)
    h = h ^ (h >> 13)
    h = jnp.where(state.terminal, jnp.where(state.collided, 1, 2).astype(jnp.uint32), h)
    return jax.lax.bitcast_convert_type(h >> 1, jnp.int32)


@struct.dataclass
class ModelStep:
    """What one model step returns (unbatched).

    Attributes:
      state: the next `CIDState`.
      reward: f32[], paper IV-B-5 reward of the next state (0 once terminal).
      obs_key: int32[], discretised observation of the next state.
      weight_ratio: f32[], p/q of the sampled transition (1 under the true model).
      ego_speed_target: f32[] m/s, the eq. 3 end speed the ego aimed for this step.
    """

    state: CIDState
    reward: jax.Array
    obs_key: jax.Array
    weight_ratio: jax.Array
    ego_speed_target: jax.Array


def step(
    config: CIDConfig,
    params: CIDParams,
    key: jax.Array,
    state: CIDState,
    action: jax.Array,
    use_proposal: bool | jax.Array = False,
    noise: bool = True,
) -> ModelStep:
    """One 0.25 s transition of the CID POMDP for ego `action` (unbatched, pure).

    With `use_proposal` (a Python bool or a traced bool[]) the exo noise is drawn from the
    importance proposal q (`noise_shift`) and `weight_ratio` = p/q; otherwise from the
    model (ratio exactly 1, the same draw as with the proposal's shift at 0). With
    `noise=False` the step is the noise-free mean prediction (max-likelihood planner).
    A collision or reaching `goal_x` ends the episode; arriving in another lane than the
    destination adds `arrival_lane_value`. A terminal state stays put with reward 0.
    """
    action = jnp.asarray(action, jnp.int32)
    state_a = state.replace(
        target_lane=state.target_lane.at[0].set(ego_target_lane(params, state, action))
    )
    (x, y, speed, accel, lat_speed, lat_accel), v1 = predict(config, params, state_a)
    exo = params.valid.at[0].set(False) & noise
    sigma_x = params.style.sigma_lon[state.style]
    sigma_y = params.style.sigma_lat[state.style]
    if use_proposal is False:
        mu_x = mu_y = jnp.zeros_like(x)
    else:
        shift_x, shift_y = noise_shift(config, params, state_a)
        mu_x = jnp.where(use_proposal, shift_x, 0.0)
        mu_y = jnp.where(use_proposal, shift_y, 0.0)
    kx, ky = jax.random.split(key)
    eps_x = mu_x + sigma_x * jax.random.normal(kx, x.shape)
    eps_y = mu_y + sigma_y * jax.random.normal(ky, y.shape)
    eps_x = jnp.where(exo, eps_x, 0.0)
    eps_y = jnp.where(exo, eps_y, 0.0)
    log_ratio = jnp.sum(
        jnp.where(exo, _log_ratio(eps_x, mu_x, sigma_x) + _log_ratio(eps_y, mu_y, sigma_y), 0.0)
    )
    x = x + eps_x
    y = y + eps_y
    hist_x = jnp.concatenate([state.hist_x[1:], x[None]], 0)
    hist_y = jnp.concatenate([state.hist_y[1:], y[None]], 0)
    moved = state_a.replace(
        x=x,
        y=y,
        speed=speed,
        accel=accel,
        lat_speed=lat_speed,
        lat_accel=lat_accel,
        hist_x=hist_x,
        hist_y=hist_y,
        depth=state.depth + 1,
    )
    r, hit = reward(config, params, moved)
    arrived = x[0] >= params.road.goal_x
    r = r + jnp.where(arrived & ~hit, arrival_lane_value(config, params, moved), 0.0)
    done = hit | arrived
    moved = moved.replace(terminal=done, collided=hit)
    next_state = jax.tree.map(lambda old, new: jnp.where(state.terminal, old, new), state, moved)
    return ModelStep(
        state=next_state,
        reward=jnp.where(state.terminal, 0.0, r),
        obs_key=observation_key(config, params, next_state),
        weight_ratio=jnp.where(state.terminal, 1.0, jnp.exp(log_ratio)),
        ego_speed_target=v1[0],
    )


def default_action(config: CIDConfig, params: CIDParams, state: CIDState) -> jax.Array:
    """The default (rollout) policy: LANE_KEEP, with the TTC speed rule. int32[]."""
    del config, params, state
    return jnp.int32(Action.LANE_KEEP)


def upper_bound(config: CIDConfig, params: CIDParams, state: CIDState) -> jax.Array:
    """Best-case discounted return of the `depth + leaf_tail_steps - state.depth` steps
    left (f32[]), the span that leaf values cover.

    An upper bound: every reward term is <= 0 and here no collision, speed term 0 (the
    ego at v_max), lane distance to the destination dropping by one lane at the first
    step and then one per `lane_change_time`, weighted by the lane-term factor at the
    current position (the smallest one ahead).
    """
    steps_left = config.value_steps - state.depth
    road = params.road
    d0 = road_lib.lanes_to_destination(road, state.y[0]).astype(jnp.float32)
    d_max = jnp.maximum(road.num_lanes - 1, 1).astype(jnp.float32)
    k = jnp.arange(config.value_steps + 1, dtype=jnp.float32)
    per_lane = config.predictor.lane_change_time / STEP_SECONDS
    d = jnp.maximum(d0 - 1.0 - jnp.floor(k / per_lane), 0.0)
    weight = config.reward.lane_weight * lane_term_factor(config, road, state.x[0])
    gains = -weight * d / d_max * config.discount**k
    total = jnp.sum(jnp.where(k < steps_left, gains, 0.0))
    return jnp.where(state.terminal, 0.0, total)


def lane_speed(config: CIDConfig, params: CIDParams, state: CIDState) -> jax.Array:
    """f32[] m/s, the speed the ego can hold in its *target* lane for the rest of the
    value horizon: the speed limit, or the speed of the leader there when the ego would
    catch up with it before the horizon ends.

    Leader candidates: vehicles in the target lane and, as in the predictor, believed
    laterally erratic ones (P >= lateral_threat_probability) in a lane next to it. Cars
    in the ego's current lane only are ignored: a lane change under way counts as done.
    """
    road = params.road
    lane = road_lib.lane_index(road, state.y)
    target = state.target_lane[0]
    candidate = (lane == target) | _lateral_threats(config, params, lane, target)
    candidate = (candidate & params.valid).at[0].set(False)
    leader = trajectory.find_leader(
        state.x[0], params.length[0], state.x, params.length, state.speed, candidate
    )
    v_max = road.speed_limit
    horizon_s = (config.value_steps - state.depth) * STEP_SECONDS
    closing = jnp.maximum(v_max - leader.speed, 0.0)
    caught = (leader.index >= 0) & (leader.gap < closing * horizon_s)
    return jnp.where(caught, jnp.minimum(leader.speed, v_max), v_max)


def lane_change_conflict(
    config: CIDConfig,
    params: CIDParams,
    state: CIDState,
    ego_x: jax.Array,
    ego_speed: jax.Array,
) -> jax.Array:
    """Discounted collision term (f32[] <= 0) of finishing the lane change under way.

    Over the next n = `leaf_conflict_steps` steps the ego follows its lateral quintic to
    its target lane along `ego_x`, `ego_speed` (f32[n] m, m/s: the leaf value's speed
    profile); every exo-vehicle that is in that lane or heading for it follows its own
    quintic at constant speed. The first step j (1..n) with a box overlap scores the
    paper's collision term, discounted by gamma^(j-1). 0 without a lane change under way.
    Why: a 3-step rollout ends before the ego's corner reaches the next lane (about 1.2
    s into a 3 s change), so a lane change into the side of a car looked free and, in
    the world, cannot be aborted before the ego crosses the lane line.
    """
    n = config.leaf_conflict_steps
    road = params.road
    t = STEP_SECONDS * jnp.arange(1, n + 1, dtype=jnp.float32)[:, None]
    lane = road_lib.lane_index(road, state.y)
    target = state.target_lane[0]
    y, lat_speed, _ = trajectory.evaluate_quintic(lateral_plan(config, road, state), t)
    x = state.x + state.speed * t
    x = x.at[:, 0].set(ego_x)
    speed = jnp.broadcast_to(state.speed, x.shape).at[:, 0].set(ego_speed)
    hit, distance = ego_overlaps(config, params, x, y, lat_speed, speed)
    hit = hit & ((lane == target) | (state.target_lane == target))
    penalty = collision_penalty(config, hit, distance)
    any_hit = jnp.any(hit, -1)
    first = jnp.argmax(any_hit)
    under_way = lane[0] != target
    value = (
        -config.reward.collision_weight
        * penalty[first]
        * config.discount ** first.astype(jnp.float32)
    )
    return jnp.where(under_way & any_hit[first], value, 0.0)


def leaf_value(config: CIDConfig, params: CIDParams, state: CIDState) -> jax.Array:
    """Value (f32[]) of the horizon left after a cut rollout, plus `leaf_tail_steps`
    steps past the search depth (0 if terminal).

    The ego is taken to finish its lane change to its *target* lane and to drive there
    at `lane_speed`, reached from its current speed at `ego_a_max`; each step scores the
    lane term (with `lane_term_factor` along that path) and the speed term, discounted.
    The only collision term is `lane_change_conflict` (with `leaf_conflict_steps` > 0):
    the rollout covered the near future of lane keeping. A cheap stand-in for rolling the
    default policy out to the end of the route, so that a pass that pays off after the
    search horizon is still seen.
    """
    road = params.road
    d = jnp.abs(state.target_lane[0] - road.dest_lane).astype(jnp.float32)
    d_max = jnp.maximum(road.num_lanes - 1, 1).astype(jnp.float32)
    v_max = road.speed_limit
    v0 = jnp.minimum(state.speed[0], v_max)
    v_lane = lane_speed(config, params, state)
    k = jnp.arange(config.value_steps, dtype=jnp.float32)
    ramp = config.ego.a_max * STEP_SECONDS * (k + 1.0)
    speed = jnp.where(v_lane >= v0, jnp.minimum(v0 + ramp, v_lane), jnp.maximum(v0 - ramp, v_lane))
    x_ahead = state.x[0] + jnp.cumsum(speed) * STEP_SECONDS
    per_step = (
        -config.reward.lane_weight * d / d_max * lane_term_factor(config, road, x_ahead)
        + config.reward.speed_weight * (speed - v_max) / v_max
    )
    left = jnp.maximum(config.value_steps - state.depth, 0)
    total = jnp.sum(jnp.where(k < left, per_step * config.discount**k, 0.0))
    if config.leaf_conflict_steps:
        n = config.leaf_conflict_steps
        total = total + lane_change_conflict(config, params, state, x_ahead[:n], speed[:n])
    return jnp.where(state.terminal, 0.0, total)


def rollout_value(
    config: CIDConfig,
    params: CIDParams,
    key: jax.Array,
    state: CIDState,
    steps_left: jax.Array,
    use_proposal: bool | jax.Array = False,
    noise: bool = True,
) -> tuple[jax.Array, jax.Array]:
    """Discounted return of the default policy for `steps_left` steps (f32[]) and the
    product of the weight ratios along the way (f32[], 1 without the proposal).

    Runs `config.depth` steps under `lax.scan` and masks those past `steps_left`.
    """

    def body(carry, k):
        s, total, ratio = carry
        out = step(
            config,
            params,
            jax.random.fold_in(key, k),
            s,
            default_action(config, params, s),
            use_proposal,
        )
        live = k < steps_left
        total = total + jnp.where(live, config.discount**k * out.reward, 0.0)
        ratio = ratio * jnp.where(live, out.weight_ratio, 1.0)
        s = jax.tree.map(lambda a, b: jnp.where(live, b, a), s, out.state)
        return (s, total, ratio), None

    steps = jnp.arange(config.depth)
    (_, total, ratio), _ = jax.lax.scan(body, (state, jnp.float32(0.0), jnp.float32(1.0)), steps)
    return total, ratio


def initial_state(
    params: CIDParams,
    x: jax.Array,
    y: jax.Array,
    speed: jax.Array,
    accel: jax.Array,
    lat_speed: jax.Array,
    lat_accel: jax.Array,
    ego_target_lane_now: jax.Array,
    hist_x: jax.Array,
    hist_y: jax.Array,
    intent: jax.Array,
    style: jax.Array,
) -> CIDState:
    """A `CIDState` from observed kinematics (f32[V] each, hist f32[4, V]) and sampled
    hidden intent/style (int32[V]). The ego's target lane is `ego_target_lane_now`.

    An exo-vehicle's target lane is the next lane centre in its intent's direction: the
    world labels a lane change with its direction until the car settles in the new lane,
    so a car that has crossed into a lane and is not yet `ARRIVAL_MARGIN` past its centre
    is arriving there, not going on to the next lane (docs/cid.md, "Exo target lanes"),
    unless near the centre it holds still (it waits to change) or its lateral motion
    grows (it starts to change): `ARRIVAL_MIN_MOVE`.
    A target off the road keeps the current lane.
    """
    road = params.road
    lane = road_lib.lane_index(road, y)
    offset = LANE_OFFSET[intent]
    past_centre = offset * road_lib.distance_to_lane_center(road, y)
    hist = jnp.asarray(hist_y).reshape(HISTORY_STEPS, -1)
    arriving = arrives_in_lane(offset, past_centre, jnp.asarray(y), hist)
    target = jnp.where(arriving, lane, lane + offset)
    target = jnp.where(road_lib.lane_exists(road, target, x), target, lane)
    target = target.at[0].set(ego_target_lane_now)
    return CIDState(
        x=jnp.asarray(x, jnp.float32),
        y=jnp.asarray(y, jnp.float32),
        speed=jnp.asarray(speed, jnp.float32),
        accel=jnp.asarray(accel, jnp.float32),
        lat_speed=jnp.asarray(lat_speed, jnp.float32),
        lat_accel=jnp.asarray(lat_accel, jnp.float32),
        target_lane=target.astype(jnp.int32),
        intent=jnp.asarray(intent, jnp.int32).at[0].set(0),
        style=jnp.asarray(style, jnp.int32).at[0].set(0),
        hist_x=jnp.asarray(hist_x, jnp.float32).reshape(HISTORY_STEPS, -1),
        hist_y=jnp.asarray(hist_y, jnp.float32).reshape(HISTORY_STEPS, -1),
        terminal=jnp.bool_(False),
        collided=jnp.bool_(False),
        depth=jnp.int32(0),
    )
