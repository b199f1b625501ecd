"""Self-contained labelled trajectories for tests and for training without the world.

A minimal kinematic generator of independent drivers on a straight multi-lane road, one
style each (the paper's four), writing the `EpisodeRecord` fields the datasets read
(`road, x, y, valid, intent, style`, `[T, V]`). It is not the traffic world (no
interaction, no ego); `cidjax.world` is the source of the shipped datasets when present.

Driver model per 0.25 s step:
- longitudinal: normal drivers relax to a cruise speed with small acceleration noise;
  longitudinally erratic drivers switch between hard acceleration and hard braking
  (|a| in [1.5, 3.5] m/s^2, a new draw with probability 0.3 per step);
- lateral: lane changes follow a quintic over 3-4 s (intent label LEFT/RIGHT while it
  runs); laterally erratic drivers weave around the lane centre (amplitude 0.5-1.1 m,
  period 1.5-3 s) and change lanes more often.
"""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp

from cidjax.road import Road, make_road
from cidjax.types import STEP_SECONDS, Intent, is_lat_erratic, is_lon_erratic


@flax.struct.dataclass
class SyntheticRecord:
    """The `EpisodeRecord` fields the datasets read; arrays `[T, V]` (m, bool, int32)."""

    road: Road
    x: jax.Array
    y: jax.Array
    valid: jax.Array
    intent: jax.Array
    style: jax.Array


def make_synthetic_road(num_lanes: int = 3, lane_width: float = 3.0) -> Road:
    """A straight road long enough (10 km) for any synthetic episode."""
    return make_road(num_lanes, lane_width=lane_width, length=10_000.0)


def _smoothstep(tau):
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


def _driver(key, style, num_steps: int, road: Road):
    """One driver's track: `x, y, intent: [T]` (unbatched)."""
    w = road.lane_width
    n = road.num_lanes
    keys = jax.random.split(key, 8)
    lon = is_lon_erratic(style)
    lat = is_lat_erratic(style)
    v0 = jax.random.uniform(keys[0], (), minval=8.0, maxval=16.0)
    lane0 = jax.random.randint(keys[1], (), 0, n)
    amp = jnp.where(lat, jax.random.uniform(keys[2], (), minval=0.5, maxval=1.1), 0.0)
    period = jax.random.uniform(keys[3], (), minval=1.5, maxval=3.0)
    phase = jax.random.uniform(keys[4], (), maxval=2 * jnp.pi)
    p_change = jnp.where(lat, 0.05, 0.025)
    x0 = jax.random.uniform(keys[5], (), maxval=50.0)
    y0 = (lane0 + 0.5) * w

    def step(carry, inp):
        x, v, a, lane, y_from, y_to, tau, dur, drift = carry
        k, t = inp
        ks = jax.random.split(k, 6)
        # Longitudinal.
        redraw = jax.random.uniform(ks[0]) < 0.3
        mag = jax.random.uniform(ks[1], minval=1.5, maxval=3.5)
        sign = jnp.where(jax.random.uniform(ks[2]) < 0.5 - 0.05 * (v - v0), 1.0, -1.0)
        a_err = jnp.where(redraw, sign * mag, a)
        a_norm = 0.5 * (v0 - v) + 0.25 * jax.random.normal(ks[3])
        a = jnp.where(lon, a_err, a_norm)
        v = jnp.clip(v + a * STEP_SECONDS, 0.0, 25.0)
        x = x + v * STEP_SECONDS
        # Lane changes.
        changing = tau < 1.0
        start = (~changing) & (jax.random.uniform(ks[4]) < p_change)
        go_left = jax.random.uniform(ks[5]) < 0.5
        target = jnp.where(go_left, lane + 1, lane - 1)
        target = jnp.where((target < 0) | (target >= n), lane, target)
        start = start & (target != lane)
        y_from = jnp.where(start, (lane + 0.5) * w, y_from)
        y_to = jnp.where(start, (target + 0.5) * w, y_to)
        dur = jnp.where(start, jax.random.uniform(ks[5], minval=12.0, maxval=16.0), dur)
        lane = jnp.where(start, target, lane)
        tau = jnp.where(start, 0.0, tau)
        tau = jnp.minimum(tau + 1.0 / dur, 1.0)
        still = tau < 1.0
        intent = jnp.where(
            still,
            jnp.where(y_to > y_from, Intent.LEFT_LANE_CHANGE, Intent.RIGHT_LANE_CHANGE),
            Intent.LANE_KEEP,
        )
        y_base = y_from + (y_to - y_from) * _smoothstep(tau)
        drift = 0.9 * drift + 0.02 * jax.random.normal(ks[3])
        weave = amp * jnp.sin(2 * jnp.pi * t * STEP_SECONDS / period + phase)
        y = jnp.clip(y_base + weave + drift, 0.2, n * w - 0.2)
        carry = (x, v, a, lane, y_from, y_to, tau, dur, drift)
        return carry, (x, y, intent.astype(jnp.int32))

    init = (x0, v0, 0.0, lane0, y0, y0, 1.0, 14.0, 0.0)
    init = tuple(jnp.asarray(c, jnp.float32) for c in init)
    init = init[:3] + (lane0,) + init[4:]
    ks = jax.random.split(keys[6], num_steps)
    _, (x, y, intent) = jax.lax.scan(step, init, (ks, jnp.arange(num_steps)))
    return x, y, intent


def synthetic_episode(
    key: jax.Array,
    styles: jax.Array,
    num_steps: int,
    road: Road | None = None,
) -> SyntheticRecord:
    """One episode of independent drivers (unbatched; vmap over keys for a batch).

    Args:
      key: PRNG key.
      styles: `int32[V]` style of each driver (`Style` codes).
      num_steps: T, steps of 0.25 s.
      road: defaults to 3 lanes of 3.5 m.

    Returns:
      A `SyntheticRecord` with `[T, V]` arrays; a driver enters at a random step in
      `[0, T/4)` (invalid before).
    """
    road = make_synthetic_road() if road is None else road
    v = styles.shape[0]
    k_drv, k_enter = jax.random.split(key)
    x, y, intent = jax.vmap(lambda k, s: _driver(k, s, num_steps, road), out_axes=1)(
        jax.random.split(k_drv, v), styles
    )
    enter = jax.random.randint(k_enter, (v,), 0, max(1, num_steps // 4))
    valid = jnp.arange(num_steps)[:, None] >= enter[None, :]
    return SyntheticRecord(
        road=road,
        x=x,
        y=y,
        valid=valid,
        intent=intent,
        style=jnp.broadcast_to(styles.astype(jnp.int32), (num_steps, v)),
    )
