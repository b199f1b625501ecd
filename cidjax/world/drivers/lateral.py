"""Lateral motion of exo-vehicles: lane-change reference, oscillation, tracking controller.

A lane change moves the lateral reference from `lc_from_y` to `lc_to_y` along a cosine
(half-period) profile over `lc_duration` s: smooth, zero lateral speed at both ends, and
deliberately not the planner's quintic (the world and the planner's model are different
programs). Laterally erratic drivers add an in-lane sinusoid. The vehicle tracks the
reference with a critically damped second-order controller (natural frequency
`lat_omega`, feed-forward of the reference speed) and a lateral acceleration limit.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from cidjax import road as rd
from cidjax.road import Road


def lane_change_reference(from_y, to_y, elapsed, duration, active):
    """Reference lateral position (m) and speed (m/s) of the lane-change profile. f32[V]."""
    u = jnp.clip(elapsed / jnp.maximum(duration, 1e-3), 0.0, 1.0)
    span = to_y - from_y
    y_ref = from_y + span * 0.5 * (1.0 - jnp.cos(jnp.pi * u))
    v_ref = span * 0.5 * jnp.pi / jnp.maximum(duration, 1e-3) * jnp.sin(jnp.pi * u)
    return jnp.where(active, y_ref, to_y), jnp.where(active & (u < 1.0), v_ref, 0.0)


def oscillation(amplitude, frequency, phase):
    """In-lane sinusoid: offset (m) and its rate (m/s) for amplitude m, frequency Hz."""
    return amplitude * jnp.sin(phase), amplitude * 2.0 * jnp.pi * frequency * jnp.cos(phase)


def track(y, lat_speed, y_ref, v_ref, omega, max_lat_accel):
    """Critically damped tracking: lateral acceleration (m/s^2) toward the reference."""
    accel = omega**2 * (y_ref - y) + 2.0 * omega * (v_ref - lat_speed)
    return jnp.clip(accel, -max_lat_accel, max_lat_accel)


def edge_accel_limit(y, lat_speed, road_top, max_lat_accel, hard_lat_accel):
    """Lateral acceleration limit (m/s^2, f32[V]): `max_lat_accel`, raised to
    `hard_lat_accel` when braking at it would not stop the vehicle's sideways motion before
    its centre crosses a road edge (y = 0 or `road_top` m). Why: a driver whose style
    switched mid-swerve (laterally erratic to normal) keeps its lateral speed but gets the
    gentler normal limit, and overshot the road by up to 2 m without this."""
    room = jnp.where(lat_speed > 0.0, road_top - y, y)
    overshoots = lat_speed**2 > 2.0 * max_lat_accel * jnp.maximum(room, 0.0)
    return jnp.where(overshoots, jnp.maximum(max_lat_accel, hard_lat_accel), max_lat_accel)


def keep_on_road(y, lat_speed, road_top):
    """Clamp every centre to the road, [0, `road_top`] m, stopping sideways motion at
    the edge: `(y, lat_speed)` f32[V]. The last guard: a body may hang over the edge line
    by half its width, never leave the road."""
    clamped = jnp.clip(y, 0.0, road_top)
    outward = ((y <= 0.0) & (lat_speed < 0.0)) | ((y >= road_top) & (lat_speed > 0.0))
    return clamped, jnp.where(outward, 0.0, lat_speed)


def occupied_lanes(road: Road, y, lc_to_y, lc_active) -> tuple[jax.Array, jax.Array]:
    """The lane each vehicle is in, and the lane it is moving into (= the first if none)."""
    current = rd.lane_index(road, y)
    target = jnp.where(lc_active, rd.lane_index(road, lc_to_y), current)
    return current, target


def lane_change_intent(lc_from_y, lc_to_y, lc_active) -> jax.Array:
    """Ground-truth intent (int32[V]): the direction of an active lane change, else KEEP.

    An aborted change, turning back, counts as a change toward the lane it returns to.
    """
    span = lc_to_y - lc_from_y
    left = lc_active & (span > 1e-3)
    right = lc_active & (span < -1e-3)
    return jnp.where(left, 1, jnp.where(right, 2, 0)).astype(jnp.int32)
