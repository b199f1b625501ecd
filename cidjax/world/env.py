"""The stateless environment: `reset`, `step`, `observe` (pure, unbatched).

Write for one episode, `jax.vmap` for a batch; `config` (a `WorldConfig`) is static.
Whole episodes with an agent driving the ego: `cidjax.world.loop`. One `step`
advances 0.25 s in `config.substeps` sub-steps:

1. styles switch where `time_s >= switch_time_s`;
2. the ego's command is applied (`cidjax.world.ego.plan_ego`: target lane, eq. 3/4);
3. exo lane-change decisions, once per step: NORMAL drivers by MOBIL; laterally erratic
   ones by random events; longitudinally erratic ones only when their lane drops;
4. each sub-step: ego along its polynomials; exos by IDM (normal) or erratic manoeuvres
   capped by an emergency following rule, lateral tracking of their reference;
   exo-vehicles past the road's end leave; oriented-box collisions of every pair;
5. outcome: COLLISION (ego overlapped anything) > SUCCESS (ego x >= goal_x in the
   destination lane) > MISSED_DESTINATION (x >= goal_x in another lane) > TIMEOUT.

A finished episode is frozen: `step` returns it unchanged with `StepReport.alive` False.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from cidjax import road as rd
from cidjax import trajectory as tj
from cidjax.geometry import MAX_SLIP_SLOPE, pairwise_overlaps, velocity_heading
from cidjax.interface import EgoCommand, Observation
from cidjax.types import Intent, Style, is_lat_erratic, is_lon_erratic
from cidjax.world import ego as ego_lib
from cidjax.world.config import WorldConfig
from cidjax.world.drivers import erratic, human, lateral, mobil, sample_range
from cidjax.world.drivers.idm import idm_acceleration
from cidjax.world.types import (
    DriverParams,
    Outcome,
    ScenarioParams,
    StepReport,
    WorldState,
)

EGO_INTENT_THRESHOLD = 0.25
"""m: the ego's intent is a lane change while its target centre is farther than this."""

HUMAN_SALT = 0x4855
"""`jax.random.fold_in` data of the human-variability keys (`drivers.human`): folded into
existing keys, so that the draws of the world without it are unchanged."""


def sample_driver_params(key, scenario: ScenarioParams, config: WorldConfig) -> DriverParams:
    """Per-vehicle driver parameters, uniform in the config's ranges. f32[V] fields."""
    n, lon, lat = config.normal, config.lon_erratic, config.lat_erratic
    shape = scenario.x.shape
    ranges = {
        "time_headway": n.time_headway,
        "min_gap": n.min_gap,
        "max_accel": n.max_accel,
        "comfort_decel": n.comfort_decel,
        "politeness": n.politeness,
        "lc_threshold": n.lc_threshold,
        "safe_decel": n.safe_decel,
        "lc_duration": n.lc_duration,
        "lat_omega": n.lat_omega,
        "lon_event_rate": lon.event_rate,
        "lon_brake": lon.brake,
        "lon_boost": lon.boost,
        "lon_speed_lo": lon.speed_lo,
        "lon_speed_hi": lon.speed_hi,
        "osc_amplitude": lat.osc_amplitude,
        "osc_frequency": lat.osc_frequency,
        "lat_event_rate": lat.event_rate,
        "abort_prob": lat.abort_prob,
        "err_lc_duration": lat.lc_duration,
        "err_lat_omega": lat.lat_omega,
    }
    keys = jax.random.split(key, len(ranges) + 1)
    values = {
        name: sample_range(k, shape, r)
        for k, (name, r) in zip(keys[1:], ranges.items(), strict=True)
    }
    sampled_speed = sample_range(keys[0], shape, n.desired_speed_factor) * scenario.road.speed_limit
    desired = jnp.where(jnp.isfinite(scenario.desired_speed), scenario.desired_speed, sampled_speed)
    if n.human:
        values |= human.sample_params(jax.random.fold_in(key, HUMAN_SALT), shape, n)
    else:
        zeros = jnp.zeros(shape, jnp.float32)
        values |= {"lane_bias": zeros, "wander_std": zeros, "accel_noise_std": zeros}
    values["lc_threshold"] = jnp.where(scenario.keeps_lane, jnp.inf, values["lc_threshold"])
    return DriverParams(desired_speed=desired, intensity=scenario.intensity, **values)


def reset(key: jax.Array, scenario: ScenarioParams, config: WorldConfig) -> WorldState:
    """The initial `WorldState` of an episode (unbatched; `config` static).

    `key` samples the per-vehicle driver parameters and the first erratic manoeuvres.
    """
    k_params, k_man = jax.random.split(key)
    params = sample_driver_params(k_params, scenario, config)
    road = scenario.road
    shape = scenario.x.shape
    f32 = jnp.float32
    lane = rd.lane_index(road, scenario.y)
    centre = rd.lane_center_y(road, lane)
    mode, timer, target = erratic.next_maneuver(k_man, params, config.lon_erratic)
    zeros = jnp.zeros(shape, f32)
    wander, noise = zeros, zeros
    if config.normal.human:
        k_wander, k_noise = (jax.random.fold_in(k_man, HUMAN_SALT + i) for i in range(2))
        wander = human.stationary_draw(k_wander, params.wander_std)
        noise = human.stationary_draw(k_noise, params.accel_noise_std)
    return WorldState(
        road=road,
        time_s=f32(0.0),
        step=jnp.int32(0),
        x=scenario.x.astype(f32),
        y=scenario.y.astype(f32),
        heading=zeros,
        speed=scenario.speed.astype(f32),
        accel=zeros,
        lat_speed=zeros,
        lat_accel=zeros,
        length=scenario.length.astype(f32),
        width=scenario.width.astype(f32),
        valid=scenario.valid,
        intent=jnp.full(shape, Intent.LANE_KEEP, jnp.int32),
        style=scenario.style.astype(jnp.int32),
        style_after=scenario.style_after.astype(jnp.int32),
        switch_time_s=scenario.switch_time_s.astype(f32),
        driver=params,
        lc_from_y=centre,
        lc_to_y=centre,
        lc_elapsed=zeros,
        lc_duration=params.lc_duration,
        lc_active=jnp.zeros(shape, bool),
        lc_cooldown=zeros,
        lc_abort_at=jnp.full(shape, jnp.inf, f32),
        osc_phase=2.0 * jnp.pi * jax.random.uniform(jax.random.fold_in(k_man, 1), shape),
        err_mode=mode,
        err_timer=timer,
        err_target_speed=target,
        lat_wander=wander,
        lat_offset=zeros,
        accel_noise=noise,
        lc_pause_at=jnp.full(shape, jnp.inf, f32),
        lc_pause_left=zeros,
        ego_target_lane=lane[0],
        collided=jnp.zeros(shape, bool),
        outcome=jnp.int32(Outcome.RUNNING),
        travel_time_s=f32(0.0),
    )


def observe(state: WorldState) -> Observation:
    """The ego's noise-free `Observation` of a state (unbatched)."""
    return Observation(
        road=state.road,
        time_s=state.time_s,
        x=state.x,
        y=state.y,
        heading=state.heading,
        speed=state.speed,
        accel=state.accel,
        length=state.length,
        width=state.width,
        valid=state.valid,
        ego_target_lane=state.ego_target_lane,
        ego_lateral_speed=state.lat_speed[0],
        ego_lateral_accel=state.lat_accel[0],
    )


def _lane_targets(state: WorldState):
    """(lc_to_y, lc_active) with the ego's entry taken from its target lane, so that the
    exo drivers see the lane the ego is moving into."""
    ego_to = rd.lane_center_y(state.road, state.ego_target_lane)
    return state.lc_to_y.at[0].set(ego_to), state.lc_active.at[0].set(True)


def _with_lane_end(road, leader: tj.Leader, lane, x, length) -> tj.Leader:
    """`leader`, or the end of `lane` (a stopped obstacle) where that is nearer."""
    end = rd.distance_to_lane_end(road, lane, x) - 0.5 * length
    nearer = end < leader.gap
    return tj.Leader(
        index=jnp.where(nearer, -1, leader.index),
        gap=jnp.where(nearer, end, leader.gap),
        speed=jnp.where(nearer, 0.0, leader.speed),
    )


def _exo_leaders(state: WorldState, y, x, speed, valid, margin):
    """Leaders of every vehicle (`Leader`s of shape [V]): (attentive, inattentive).

    Attentive (normal drivers): vehicle j is in i's path if they share a lane (either
    one's current lane or the lane it is changing into) or their lateral clearance is
    under `margin` m. Inattentive (longitudinally erratic drivers' emergency rule): only
    vehicles whose centre is already in i's lane (or the lane i moves into): cut-ins are
    not anticipated. Ends of dropping lanes count as stopped obstacles for both (while
    changing lanes, only the end of the target lane).
    """
    road = state.road
    num = x.shape[-1]
    lc_to_y, lc_active = _lane_targets(state)
    occ_a, occ_b = lateral.occupied_lanes(road, y, lc_to_y, lc_active)
    in_mine = (occ_a[None, :] == occ_a[:, None]) | (occ_a[None, :] == occ_b[:, None])
    share = in_mine | (occ_b[None, :] == occ_a[:, None]) | (occ_b[None, :] == occ_b[:, None])
    width = state.width
    close = jnp.abs(y[:, None] - y[None, :]) < 0.5 * (width[:, None] + width[None, :]) + margin
    others = valid[None, :] & ~jnp.eye(num, dtype=bool)
    length = state.length
    # A vehicle stops only for the end of the lane it is in or, changing lanes, moves into
    # (occ_b): a car stopped at its lane's end can move sideways only while it creeps
    # forward (lateral speed <= tan(0.5 rad) x speed), so the end of the lane it leaves
    # would hold it there forever, half in the next lane, and the lane behind it too.
    leaders = []
    for candidate in (others & (share | close), others & in_mine):
        leader = tj.find_leader(x, length, x[None, :], length[None, :], speed[None, :], candidate)
        leaders.append(_with_lane_end(road, leader, occ_b, x, length))
    return leaders[0], leaders[1]


def _lane_decisions(key, state: WorldState, style, config: WorldConfig) -> WorldState:
    """Start lane changes (MOBIL for NORMAL, random for laterally erratic), once a step."""
    road = state.road
    params = state.driver
    n = config.normal
    is_exo = jnp.arange(state.x.shape[-1]) != 0
    free = state.valid & is_exo & ~state.lc_active
    occ_a, occ_b = lateral.occupied_lanes(road, state.y, *_lane_targets(state))
    drops = rd.distance_to_lane_end(road, occ_a, state.x) < n.mandatory_distance
    lat_err = is_lat_erratic(style)
    mobil_ok = free & ((style == Style.NORMAL) & (state.lc_cooldown <= 0.0) | (~lat_err & drops))
    start_m, lane_m = mobil.mobil_decisions(
        road, state.x, state.speed, state.length, state.valid, occ_a, occ_b, params, mobil_ok, n
    )
    start_e, lane_e, abort_e = erratic.lateral_events(
        key,
        road,
        state.x,
        state.lc_to_y,
        state.speed,
        params,
        free & lat_err,
        config.step_s,
        config.lat_erratic,
    )
    start_e = start_e & ~start_m
    start = start_m | start_e
    new_lane = jnp.where(start_m, lane_m, lane_e)
    if n.human:
        pause_at, pause_left = human.hesitation_plan(
            jax.random.fold_in(key, HUMAN_SALT), start_m, params.lc_duration, n
        )
        state = state.replace(
            lc_pause_at=jnp.where(start, pause_at, state.lc_pause_at),
            lc_pause_left=jnp.where(start, pause_left, state.lc_pause_left),
        )
    return state.replace(
        lc_from_y=jnp.where(start, state.lc_to_y, state.lc_from_y),
        lc_to_y=jnp.where(start, rd.lane_center_y(road, new_lane), state.lc_to_y),
        lc_elapsed=jnp.where(start, 0.0, state.lc_elapsed),
        lc_duration=jnp.where(
            start_m,
            params.lc_duration,
            jnp.where(start_e, params.err_lc_duration, state.lc_duration),
        ),
        lc_active=state.lc_active | start,
        lc_abort_at=jnp.where(start_e, abort_e, jnp.where(start_m, jnp.inf, state.lc_abort_at)),
        lc_cooldown=jnp.where(start, n.lc_cooldown_s, state.lc_cooldown - config.step_s),
    )


def _substep(
    state: WorldState, fresh, plan: ego_lib.EgoPlan, tau, hkey, style, config: WorldConfig
):
    """Advance every vehicle by one sub-step; returns (state, collided bool[V]).

    `fresh` = (mode, duration, target) of the manoeuvre an erratic driver starts when its
    current one runs out (drawn once per step: a manoeuvre lasts longer than a step).
    `hkey` keys the human variability's noise of this sub-step (None when it is off).
    """
    is_human = config.normal.human
    dt = config.dt
    road = state.road
    params = state.driver
    n, lon = config.normal, config.lon_erratic
    lon_err = is_lon_erratic(style)
    lat_err = is_lat_erratic(style)
    x, y, speed, valid = state.x, state.y, state.speed, state.valid

    # Longitudinal: IDM, or erratic manoeuvres capped by emergency car following.
    leader, inattentive = _exo_leaders(state, y, x, speed, valid, n.path_margin)
    idm_kwargs = {
        "time_headway": params.time_headway,
        "min_gap": params.min_gap,
        "max_accel": params.max_accel,
        "comfort_decel": params.comfort_decel,
        "delta": n.idm_delta,
    }
    a_idm = idm_acceleration(speed, params.desired_speed, leader.gap, leader.speed, **idm_kwargs)
    timer = state.err_timer - dt
    renew = timer <= 0.0
    mode_new, timer_new, target_new = fresh
    mode = jnp.where(renew, mode_new, state.err_mode)
    timer = jnp.where(renew, timer_new, timer)
    target = jnp.where(renew, target_new, state.err_target_speed)
    a_err = erratic.maneuver_accel(mode, target, speed, params, lon)
    a_emergency = idm_acceleration(
        speed,
        1.0e3,
        inattentive.gap,
        inattentive.speed,
        time_headway=lon.time_headway,
        min_gap=lon.min_gap,
        max_accel=jnp.maximum(params.lon_boost * params.intensity, 0.1),
        comfort_decel=params.lon_brake,
        delta=n.idm_delta,
    )
    if is_human:
        k_noise, k_wander = (jax.random.fold_in(hkey, i) for i in range(2))
        accel_noise = human.ou_step(
            state.accel_noise, params.accel_noise_std, n.accel_noise_tau, dt, k_noise
        )
        kick = accel_noise * human.noise_fade(speed)
        accel = jnp.where(lon_err, jnp.minimum(a_err + kick, a_emergency), a_idm + kick)
    else:
        accel_noise = state.accel_noise
        accel = jnp.where(lon_err, jnp.minimum(a_err, a_emergency), a_idm)
    accel = jnp.maximum(accel, -n.max_decel)
    new_speed = jnp.maximum(speed + accel * dt, 0.0)
    new_x = x + 0.5 * (speed + new_speed) * dt

    # Lateral: lane-change profile (+ abort / completion) and in-lane oscillation.
    active = state.lc_active
    pause_left = state.lc_pause_left
    if is_human:  # a hesitating lane change holds its profile while the pause lasts
        pausing = active & (state.lc_elapsed >= state.lc_pause_at) & (pause_left > 0.0)
        elapsed = state.lc_elapsed + jnp.where(active & ~pausing, dt, 0.0)
        pause_left = jnp.where(pausing, pause_left - dt, pause_left)
    else:
        elapsed = state.lc_elapsed + jnp.where(active, dt, 0.0)
    abort = active & (elapsed >= state.lc_abort_at)
    y_abort, _ = lateral.lane_change_reference(
        state.lc_from_y, state.lc_to_y, elapsed, state.lc_duration, active
    )
    from_y = jnp.where(abort, y_abort, state.lc_from_y)
    to_y = jnp.where(abort, state.lc_from_y, state.lc_to_y)
    duration = jnp.where(abort, jnp.maximum(elapsed, 0.5), state.lc_duration)
    elapsed = jnp.where(abort, 0.0, elapsed)
    abort_at = jnp.where(abort, jnp.inf, state.lc_abort_at)
    done = active & (elapsed >= duration)
    active = active & ~done
    from_y = jnp.where(done, to_y, from_y)
    y_ref, v_ref = lateral.lane_change_reference(from_y, to_y, elapsed, duration, active)
    phase = state.osc_phase + 2.0 * jnp.pi * params.osc_frequency * dt
    amplitude = jnp.where(lat_err, params.osc_amplitude * params.intensity, 0.0)
    offset, offset_rate = lateral.oscillation(amplitude, params.osc_frequency, phase)
    if is_human:
        wander = human.ou_step(state.lat_wander, params.wander_std, n.wander_tau, dt, k_wander)
        lo, hi = human.offset_bounds(
            x,
            y,
            state.length,
            state.width,
            valid,
            y_ref + offset,
            road.num_lanes * road.lane_width,
            n,
        )
        # Laterally erratic drivers weave by their own rule instead (their fast changes
        # already overshoot the lane centre; an offset toward the edge would add to it).
        target = jnp.where(lat_err, 0.0, jnp.clip(params.lane_bias + wander, lo, hi))
        lat_offset, lat_offset_rate = human.follow_offset(state.lat_offset, target, speed, dt)
        offset = offset + lat_offset
        offset_rate = offset_rate + lat_offset_rate
    else:
        wander, lat_offset = state.lat_wander, state.lat_offset
    omega = jnp.where(lat_err, params.err_lat_omega, params.lat_omega)
    max_lat = jnp.where(lat_err, config.lat_erratic.max_lat_accel, n.max_lat_accel)
    road_top = road.num_lanes * road.lane_width
    max_lat = lateral.edge_accel_limit(
        y, state.lat_speed, road_top, max_lat, config.lat_erratic.max_lat_accel
    )
    lat_accel = lateral.track(
        y, state.lat_speed, y_ref + offset, v_ref + offset_rate, omega, max_lat
    )
    slip = MAX_SLIP_SLOPE * new_speed
    if is_human:
        slip = jnp.where(active | lat_err, slip, human.KEEP_SLIP_SLOPE * new_speed)
    lat_speed = jnp.clip(state.lat_speed + lat_accel * dt, -slip, slip)
    new_y = y + 0.5 * (state.lat_speed + lat_speed) * dt
    new_y, lat_speed = lateral.keep_on_road(new_y, lat_speed, road_top)
    lat_accel = (lat_speed - state.lat_speed) / dt

    # The ego: speed loop on the leader observed at the step's start, lateral quintic.
    e_dx, e_speed, e_accel = ego_lib.ego_longitudinal(
        plan, road, x[0], speed[0], state.accel[0], tau, dt, config.ego
    )
    e_y, e_vy, e_ay = ego_lib.ego_lateral(plan, tau + dt)
    new_x = new_x.at[0].set(x[0] + e_dx)
    new_speed = new_speed.at[0].set(e_speed)
    accel = ((new_speed - speed) / dt).at[0].set(e_accel)
    new_y = new_y.at[0].set(e_y)
    lat_speed = lat_speed.at[0].set(e_vy)
    lat_accel = lat_accel.at[0].set(e_ay)

    is_exo = jnp.arange(x.shape[-1]) != 0
    still = valid & ~(is_exo & (new_x > road.length + config.exit_margin))
    keep = lambda new, old: jnp.where(valid, new, old)  # noqa: E731
    new_state = state.replace(
        x=keep(new_x, x),
        y=keep(new_y, y),
        speed=keep(new_speed, speed),
        accel=keep(accel, state.accel),
        lat_speed=keep(lat_speed, state.lat_speed),
        lat_accel=keep(lat_accel, state.lat_accel),
        heading=keep(velocity_heading(lat_speed, new_speed), state.heading),
        valid=still,
        lc_from_y=from_y,
        lc_to_y=to_y,
        lc_elapsed=elapsed,
        lc_duration=duration,
        lc_active=active,
        lc_abort_at=abort_at,
        osc_phase=jnp.mod(phase, 2.0 * jnp.pi),
        err_mode=mode,
        err_timer=timer,
        err_target_speed=target,
        lat_wander=wander,
        lat_offset=lat_offset,
        accel_noise=accel_noise,
        lc_pause_left=pause_left,
    )
    overlaps = pairwise_overlaps(
        new_state.x, new_state.y, new_state.heading, state.length, state.width, still
    )
    return new_state, overlaps


def _advance(key, state: WorldState, command: EgoCommand, config: WorldConfig):
    """One step of a running episode (see the module docstring)."""
    road = state.road
    style = jnp.where(state.time_s >= state.switch_time_s, state.style_after, state.style)
    style = style.at[0].set(state.style[0])
    plan = ego_lib.plan_ego(road, observe(state), command, config.ego)
    k_lane, k_man = jax.random.split(key)
    state = _lane_decisions(k_lane, state, style, config)
    state = state.replace(style=style, ego_target_lane=plan.target_lane)
    fresh = erratic.next_maneuver(k_man, state.driver, config.lon_erratic)

    def body(carry, xs):
        st, hits = carry
        tau, hkey = xs
        st, overlaps = _substep(st, fresh, plan, tau, hkey, style, config)
        return (st, hits | overlaps), None

    taus = jnp.arange(config.substeps, dtype=jnp.float32) * config.dt
    hkeys = None
    if config.normal.human:
        hkeys = jax.random.split(jax.random.fold_in(key, HUMAN_SALT), config.substeps)
    hits0 = jnp.zeros((state.x.shape[-1],) * 2, bool)
    (state, hits), _ = jax.lax.scan(body, (state, hits0), (taus, hkeys))

    num = state.x.shape[-1]
    is_exo = jnp.arange(num) != 0
    ego_collision = jnp.any(hits[0])
    exo_collision = jnp.any(hits & is_exo[:, None] & is_exo[None, :])
    collided = jnp.any(hits, axis=-1)

    intent = lateral.lane_change_intent(state.lc_from_y, state.lc_to_y, state.lc_active)
    offset = rd.lane_center_y(road, plan.target_lane) - state.y[0]
    ego_intent = jnp.where(
        offset > EGO_INTENT_THRESHOLD,
        Intent.LEFT_LANE_CHANGE,
        jnp.where(offset < -EGO_INTENT_THRESHOLD, Intent.RIGHT_LANE_CHANGE, Intent.LANE_KEEP),
    )
    intent = intent.at[0].set(ego_intent)

    time_s = state.time_s + config.step_s
    reached = state.x[0] >= road.goal_x
    in_dest = rd.lane_index(road, state.y[0]) == road.dest_lane
    outcome = jnp.where(
        ego_collision,
        Outcome.COLLISION,
        jnp.where(
            reached & in_dest,
            Outcome.SUCCESS,
            jnp.where(
                reached,
                Outcome.MISSED_DESTINATION,
                jnp.where(time_s >= config.time_limit_s - 1e-4, Outcome.TIMEOUT, Outcome.RUNNING),
            ),
        ),
    ).astype(jnp.int32)
    state = state.replace(
        time_s=time_s,
        step=state.step + 1,
        intent=intent,
        collided=state.collided | collided,
        outcome=outcome,
        travel_time_s=jnp.where(outcome != Outcome.RUNNING, time_s, 0.0),
    )
    output = StepReport(
        outcome=outcome,
        done=outcome != Outcome.RUNNING,
        alive=jnp.bool_(True),
        ego_collision=ego_collision,
        exo_collision=exo_collision,
        collided=collided,
        action_executed=plan.executed,
    )
    return state, output


def step(
    key: jax.Array, state: WorldState, command: EgoCommand, config: WorldConfig
) -> tuple[WorldState, StepReport]:
    """Advance one episode by `config.step_s` s (unbatched; `config` static).

    A finished episode is returned unchanged, with `StepReport.alive` False and no
    collisions reported.
    """
    new_state, output = _advance(key, state, command, config)
    alive = ~state.done
    new_state = jax.tree.map(lambda new, old: jnp.where(alive, new, old), new_state, state)
    output = StepReport(
        outcome=new_state.outcome,
        done=new_state.done,
        alive=alive,
        ego_collision=output.ego_collision & alive,
        exo_collision=output.exo_collision & alive,
        collided=output.collided & alive,
        action_executed=output.action_executed & alive,
    )
    return new_state, output
