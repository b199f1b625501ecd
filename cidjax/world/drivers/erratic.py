"""Erratic drivers: longitudinal manoeuvres and lateral lane-change events, vectorised.

Longitudinally erratic (paper scenario 2): a manoeuvre lasts an exponential time (mean
1 / (event_rate x intensity)) and is one of
  HARD_BRAKE  (-brake x intensity until the speed falls to speed_lo x v0),
  HARD_BOOST  (+boost x intensity until speed_hi x v0),
  SPEED_JUMP  (track a random target in [speed_lo, speed_hi] x v0 with gain speed_gain,
               limited only by the brake/boost magnitudes: no comfort).
It stays in lane and keeps only an emergency car-following margin (IDM with a short
headway), so it does not drive into the vehicle ahead.

Laterally erratic (paper scenario 1): while not changing lanes it starts a change at
rate event_rate x intensity per second, to a random adjacent lane that exists, with no
gap acceptance, over a short duration; with probability abort_prob it turns back at a
random fraction of the way. (Its in-lane oscillation is in `lateral`.)
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from cidjax import road as rd
from cidjax.road import Road
from cidjax.world.config import LatErraticConfig, LonErraticConfig
from cidjax.world.drivers import sample_range
from cidjax.world.types import DriverParams

SPEED_JUMP, HARD_BRAKE, HARD_BOOST = 0, 1, 2
"""`WorldState.err_mode` codes."""

MIN_MANEUVER_S, MAX_MANEUVER_S = 0.3, 6.0
"""s: bounds on a longitudinal manoeuvre's duration."""


def next_maneuver(key, params: DriverParams, cfg: LonErraticConfig):
    """A fresh manoeuvre for every vehicle: (mode int32[V], duration s, target m/s)."""
    k_type, k_time, k_target = jax.random.split(key, 3)
    shape = params.desired_speed.shape
    u = jax.random.uniform(k_type, shape)
    mode = jnp.where(
        u < cfg.p_brake,
        HARD_BRAKE,
        jnp.where(u < cfg.p_brake + cfg.p_boost, HARD_BOOST, SPEED_JUMP),
    ).astype(jnp.int32)
    rate = jnp.maximum(params.lon_event_rate * params.intensity, 1e-3)
    duration = jnp.clip(
        jax.random.exponential(k_time, shape) / rate, MIN_MANEUVER_S, MAX_MANEUVER_S
    )
    frac = jax.random.uniform(k_target, shape)
    target = params.desired_speed * (
        params.lon_speed_lo + frac * (params.lon_speed_hi - params.lon_speed_lo)
    )
    return mode, duration, target


def maneuver_accel(mode, target_speed, speed, params: DriverParams, cfg: LonErraticConfig):
    """Commanded acceleration (m/s^2) of the current manoeuvre. f32[V]."""
    brake = params.lon_brake * params.intensity
    boost = params.lon_boost * params.intensity
    lo = params.lon_speed_lo * params.desired_speed
    hi = params.lon_speed_hi * params.desired_speed

    def toward(v_target):
        return jnp.clip(cfg.speed_gain * (v_target - speed), -brake, boost)

    return jnp.where(
        mode == HARD_BRAKE,
        jnp.where(speed > lo, -brake, toward(lo)),
        jnp.where(
            mode == HARD_BOOST, jnp.where(speed < hi, boost, toward(hi)), toward(target_speed)
        ),
    )


def lateral_events(
    key,
    road: Road,
    x,
    y_anchor,
    speed,
    params: DriverParams,
    eligible,
    step_s: float,
    cfg: LatErraticConfig,
):
    """Random lane-change starts of laterally erratic drivers (once per step).

    Args:
        y_anchor: f32[V] m, the centre of the lane each vehicle is anchored to.
        eligible: bool[V] laterally erratic vehicles not already changing lanes.
    Returns:
        start bool[V], target lane int32[V], abort_at f32[V] s (inf = no abort).
    """
    k_go, k_side, k_abort, k_frac = jax.random.split(key, 4)
    shape = x.shape
    lane = rd.lane_index(road, y_anchor)
    rate = params.lat_event_rate * params.intensity
    go = jax.random.uniform(k_go, shape) < 1.0 - jnp.exp(-rate * step_s)
    ahead = x + speed * params.err_lc_duration
    left_ok = rd.lane_exists(road, lane + 1, x) & rd.lane_exists(road, lane + 1, ahead)
    right_ok = rd.lane_exists(road, lane - 1, x) & rd.lane_exists(road, lane - 1, ahead)
    pick_left = jax.random.uniform(k_side, shape) < 0.5
    go_left = left_ok & (pick_left | ~right_ok)
    target = jnp.where(go_left, lane + 1, lane - 1)
    start = eligible & go & (left_ok | right_ok)
    aborts = jax.random.uniform(k_abort, shape) < params.abort_prob
    frac = sample_range(k_frac, shape, cfg.abort_fraction)
    abort_at = jnp.where(aborts, frac * params.err_lc_duration, jnp.inf)
    return start, target.astype(jnp.int32), abort_at
