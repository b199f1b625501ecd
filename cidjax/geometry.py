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
    """`boxes_overlap` with each heading given as its (cos, sin) pair. Broadcasts."""
    c1, s1 = direction1
    c2, s2 = direction2
    dx, dy = x2 - x1, y2 - y1
    axes = ((c1, s1), (-s1, c1), (c2, s2), (-s2, c2))
    separated = jnp.zeros(jnp.broadcast_shapes(jnp.shape(dx), jnp.shape(c1), jnp.shape(c2)), bool)
    for ax, ay in axes:
        r1 = 0.5 * length1 * jnp.abs(ax * c1 + ay * s1) + 0.5 * width1 * jnp.abs(-ax * s1 + ay * c1)
        r2 = 0.5 * length2 * jnp.abs(ax * c2 + ay * s2) + 0.5 * width2 * jnp.abs(-ax * s2 + ay * c2)
        distance = jnp.abs(ax * dx + ay * dy)
        separated = separated | (distance >= r1 + r2 - tolerance)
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
