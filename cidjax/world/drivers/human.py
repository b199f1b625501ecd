"""Human variability of exo drivers: acceleration noise, in-lane offset and wander,
lane-change hesitation (vectorised over vehicles, unbatched).

Off in the shipped `configs/world/default.yaml` (`NormalConfig.human` is False: every
magnitude is zero), on in `configs/world/human.yaml`. The pieces, each calibrated in
docs/world.md against published trajectory statistics:

- acceleration noise: an Ornstein-Uhlenbeck process (stationary std `accel_noise_std`
  m/s^2 per driver, correlation time `accel_noise_tau` s) added to the IDM acceleration,
  the coloured-noise form of the stochastic IDM (Treiber and Kesting 2017); it fades
  out below 1 m/s so that a queue at rest does not creep;
- lateral offset (not for laterally erratic drivers, who weave by their own rule): a
  per-driver bias from the lane centre (Laplace, scale
  `lane_bias_scale` m) plus a mean-reverting wander (Ornstein-Uhlenbeck, std
  `wander_std` m per driver, correlation time `wander_tau` s), clipped to
  `max_lane_offset` m, kept inside the road and `shy_clearance` m away from vehicles
  beside (`shy_distance` m longitudinally) and followed at most `OFFSET_SLOPE` x speed;
  the clip only shrinks the offset, so it never pushes a vehicle off its lane-change path;
- hesitation: with probability `hesitation_prob` a MOBIL lane change pauses for
  `hesitation_s` s at a fraction `hesitation_at` of its profile (the vehicle holds its
  lateral reference, near the lane line, then completes).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from cidjax.world.config import NormalConfig
from cidjax.world.drivers import sample_range

MIN_TAU_S = 1e-2
"""s: correlation times are floored here (a zero time means white noise)."""

NOISE_FADE_SPEED = 1.0
"""m/s: below this speed the acceleration noise fades linearly to zero."""

OFFSET_SLOPE = 0.05
"""The in-lane offset moves at most this x the speed (m/s): a heading of 0.05 rad, and
none at rest (a stopped car does not drift sideways, nor yaw toward its neighbour)."""

KEEP_SLIP_SLOPE = 0.1
"""Lateral speed / speed of a vehicle keeping its lane (not changing, not laterally
erratic) at most: tracking residuals of a slow or stopped car do not yaw it (the world's
general cap, `cidjax.geometry.MAX_SLIP_SLOPE`, is tan(0.5 rad))."""

EDGE_OVERHANG = 0.3
"""m: an offset may put the body this far over the road's outer edge lines (onto the
shoulder), not farther."""


def sample_params(key, shape, cfg: NormalConfig) -> dict[str, jax.Array]:
    """Per-driver human parameters (f32 arrays of `shape`): `lane_bias` m (signed, +left),
    `wander_std` m, `accel_noise_std` m/s^2."""
    k_bias, k_wander, k_noise = (jax.random.fold_in(key, i) for i in range(3))
    return {
        "lane_bias": cfg.lane_bias_scale * jax.random.laplace(k_bias, shape),
        "wander_std": sample_range(k_wander, shape, cfg.wander_std),
        "accel_noise_std": sample_range(k_noise, shape, cfg.accel_noise_std),
    }


def ou_step(value, std, tau, dt: float, key) -> jax.Array:
    """One exact step of an Ornstein-Uhlenbeck process with stationary std `std` and
    correlation time `tau` s over `dt` s. f32, shapes broadcast."""
    decay = jnp.exp(-dt / jnp.maximum(tau, MIN_TAU_S))
    kick = std * jnp.sqrt(1.0 - decay**2) * jax.random.normal(key, jnp.shape(value))
    return value * decay + kick


def stationary_draw(key, std) -> jax.Array:
    """A draw from an OU process's stationary law (its state at reset). f32 like `std`."""
    return std * jax.random.normal(key, jnp.shape(std))


def noise_fade(speed) -> jax.Array:
    """Factor in [0, 1] on the acceleration noise: 0 at rest, 1 from 1 m/s."""
    return jnp.clip(speed / NOISE_FADE_SPEED, 0.0, 1.0)


def offset_bounds(x, y, length, width, valid, nominal_y, road_top, cfg: NormalConfig):
    """The range (lo, hi) m an in-lane offset may take around `nominal_y` (f32[V] each).

    The body stays on the road ([0, road_top] m, `EDGE_OVERHANG` m of slack), at most
    `max_lane_offset` m from the nominal path, and `shy_clearance` m clear of every valid
    vehicle beside it (centres closer than half the lengths + `shy_distance` m
    longitudinally). lo <= 0 <= hi: the bound shrinks the offset, never the nominal path.
    """
    num = x.shape[-1]
    beside = (
        valid[None, :]
        & ~jnp.eye(num, dtype=bool)
        & (
            jnp.abs(x[:, None] - x[None, :])
            < 0.5 * (length[:, None] + length[None, :]) + cfg.shy_distance
        )
    )
    reach = 0.5 * (width[:, None] + width[None, :]) + cfg.shy_clearance
    left = beside & (y[None, :] > y[:, None])
    right = beside & (y[None, :] <= y[:, None])
    hi_y = jnp.min(jnp.where(left, y[None, :] - reach, jnp.inf), axis=-1)
    lo_y = jnp.max(jnp.where(right, y[None, :] + reach, -jnp.inf), axis=-1)
    half = 0.5 * width
    hi_y = jnp.minimum(hi_y, road_top - half + EDGE_OVERHANG)
    lo_y = jnp.maximum(lo_y, half - EDGE_OVERHANG)
    cap = cfg.max_lane_offset
    hi = jnp.clip(hi_y - nominal_y, 0.0, cap)
    lo = jnp.clip(lo_y - nominal_y, -cap, 0.0)
    return lo, hi


def follow_offset(applied, target, speed, dt: float):
    """The applied in-lane offset (m) one sub-step on, moving toward `target` at most
    `OFFSET_SLOPE` x speed; returns (offset m, its rate m/s). f32[V]."""
    reach = OFFSET_SLOPE * jnp.maximum(speed, 0.0) * dt
    new = applied + jnp.clip(target - applied, -reach, reach)
    return new, (new - applied) / dt


def hesitation_plan(key, start, duration, cfg: NormalConfig):
    """Hesitations of the lane changes starting now: (pause_at s of elapsed profile time,
    inf = none; pause_left s). f32[V]; meaningful where `start`."""
    k_go, k_at, k_len = (jax.random.fold_in(key, i) for i in range(3))
    shape = start.shape
    go = start & (jax.random.uniform(k_go, shape) < cfg.hesitation_prob)
    at = sample_range(k_at, shape, cfg.hesitation_at) * duration
    length = sample_range(k_len, shape, cfg.hesitation_s)
    return jnp.where(go, at, jnp.inf), jnp.where(go, length, 0.0)
