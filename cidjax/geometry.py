"""Oriented-rectangle overlap (separating axis test) for vehicle collisions.

Vehicles are rectangles centred at (x, y), `length` along `heading`, `width` across.
Two rectangles collide when their projections overlap on all four candidate axes (each
box's own two axes) by more than `tolerance` m: touching boxes (zero overlap) do not
collide. Vectorised over all pairs; no Python loop over vehicles.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

TOUCH_TOLERANCE = 1.0e-4
"""m: projections must overlap by more than this to count (float32 round-off margin)."""

MAX_SLIP_HEADING = 0.5
"""rad: exo lateral speed is limited to tan(this) x longitudinal speed (no sideways
sliding of slow or stopped cars), and headings to +-this."""

MAX_SLIP_SLOPE = float(np.tan(MAX_SLIP_HEADING))
"""The largest |lateral speed / longitudinal speed|, tan(MAX_SLIP_HEADING)."""


def velocity_heading(lat_speed: jax.Array, speed: jax.Array) -> jax.Array:
    """Heading (rad) of the velocity, limited to +-MAX_SLIP_HEADING. Broadcasts.

    The ego's lateral quintic does not slow down with the longitudinal speed, so a
    nearly stopped ego still moving sideways would otherwise turn by up to 90 degrees
    and sweep its rectangle into cars beside it (phantom collisions).
    """
    raw = jnp.arctan2(lat_speed, jnp.maximum(speed, 1e-3))
    return jnp.clip(raw, -MAX_SLIP_HEADING, MAX_SLIP_HEADING)


def velocity_direction(lat_speed: jax.Array, speed: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(cos, sin) of `velocity_heading` without trigonometric functions. Broadcasts."""
    slope = jnp.clip(lat_speed / jnp.maximum(speed, 1e-3), -MAX_SLIP_SLOPE, MAX_SLIP_SLOPE)
    cos = jax.lax.rsqrt(1.0 + slope**2)
    return cos, slope * cos


def boxes_overlap(
    x1, y1, heading1, length1, width1, x2, y2, heading2, length2, width2, tolerance=TOUCH_TOLERANCE
) -> jax.Array:
    """Whether rectangle 1 and rectangle 2 overlap (separating axis test). Broadcasts.

    Positions m, headings rad, sizes m. Returns bool[...].
    """
    return directed_boxes_overlap(
        x1,
        y1,
        (jnp.cos(heading1), jnp.sin(heading1)),
        length1,
        width1,
        x2,
        y2,
        (jnp.cos(heading2), jnp.sin(heading2)),
        length2,
        width2,
        tolerance,
    )


def directed_boxes_overlap(
    x1,
    y1,
    direction1,
    length1,
    width1,
    x2,
    y2,
    direction2,
    length2,
    width2,
    tolerance=TOUCH_TOLERANCE,
) -> jax.Array:
    """`boxes_overlap` with each heading given as its unit (cos, sin) pair. Broadcasts.

    On a box's own axes its half-extents are its half length and half width, and the
    other box's follow from the cosine and sine of the relative heading alone, so the
    four axes cost two products of directions instead of sixteen (the collision test
    is the hottest part of CID's leaf value).
    """
    c1, s1 = direction1
    c2, s2 = direction2
    dx, dy = x2 - x1, y2 - y1
    cos_rel = jnp.abs(c1 * c2 + s1 * s2)
    sin_rel = jnp.abs(s1 * c2 - c1 * s2)
    half_l1, half_w1 = 0.5 * length1, 0.5 * width1
    half_l2, half_w2 = 0.5 * length2, 0.5 * width2
    axes = (
        (c1 * dx + s1 * dy, half_l1 + half_l2 * cos_rel + half_w2 * sin_rel),
        (c1 * dy - s1 * dx, half_w1 + half_l2 * sin_rel + half_w2 * cos_rel),
        (c2 * dx + s2 * dy, half_l2 + half_l1 * cos_rel + half_w1 * sin_rel),
        (c2 * dy - s2 * dx, half_w2 + half_l1 * sin_rel + half_w1 * cos_rel),
    )
    separated = jnp.zeros(jnp.broadcast_shapes(jnp.shape(dx), jnp.shape(c1), jnp.shape(c2)), bool)
    for distance, reach in axes:
        separated = separated | (jnp.abs(distance) >= reach - tolerance)
    return ~separated


def pairwise_overlaps(x, y, heading, length, width, valid) -> jax.Array:
    """bool[V, V]: which pairs of valid vehicles overlap (diagonal False). Unbatched."""
    overlap = boxes_overlap(
        x[:, None],
        y[:, None],
        heading[:, None],
        length[:, None],
        width[:, None],
        x[None, :],
        y[None, :],
        heading[None, :],
        length[None, :],
        width[None, :],
    )
    both = valid[:, None] & valid[None, :]
    return overlap & both & ~jnp.eye(x.shape[-1], dtype=bool)
