"""Frenet-frame polynomials (Werling et al., ICRA 2010) and the paper's TTC speed rule.

Shared by the world's ego controller and the CID planner's trajectory predictor, so it
is generic: plain functions of scalars or arrays that broadcast elementwise, unbatched
in spirit (no hidden batch axis), jit- and vmap-safe.

- Lateral: a quintic d(t) from (d0, d0', d0'') at t = 0 to (d1, d1', d1'') at t = t1
  (Werling's lateral movement; the paper uses d1' = d1'' = 0 at the target lane centre).
- Longitudinal: a quartic s(t) from (s0, s0', s0'') to (s1', s1'') at t1 with the end
  position left free (Werling's velocity keeping).
- Paper eq. 3 (`ttc_end_speed`) and eq. 4 (`ttc_end_acceleration`) give s1' and s1''.
- `find_leader`: the nearest vehicle ahead among candidates, with bumper-to-bumper gap.

Polynomials are evaluated for 0 <= t <= t1; beyond t1 they are extended with the end
state's constant velocity (lateral: d held at d1 + d1' (t - t1); longitudinal:
s(t1) + s1' (t - t1)), with zero acceleration, so that long predictions stay bounded.
Units: m, s, m/s, m/s^2.
"""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp

NO_LEADER_GAP = 1.0e4
"""Gap (m) reported when there is no vehicle ahead: large enough that eq. 3 gives v_max."""


@flax.struct.dataclass
class Quintic:
    """d(t) = sum_k coeffs[..., k] t^k, k = 0..5, valid on [0, t1]. f32[..., 6] and f32[...]."""

    coeffs: jax.Array
    t1: jax.Array


@flax.struct.dataclass
class Quartic:
    """s(t) = sum_k coeffs[..., k] t^k, k = 0..4, valid on [0, t1]. f32[..., 5] and f32[...]."""

    coeffs: jax.Array
    t1: jax.Array


@flax.struct.dataclass
class Leader:
    """The vehicle ahead: `index` int32 (-1 = none), bumper-to-bumper `gap` m
    (`NO_LEADER_GAP` when none) and its `speed` m/s (0 when none)."""

    index: jax.Array
    gap: jax.Array
    speed: jax.Array


def _f32(value) -> jax.Array:
    return jnp.asarray(value, jnp.float32)


def quintic(d0, d0_dot, d0_ddot, d1, t1, d1_dot=0.0, d1_ddot=0.0) -> Quintic:
    """The quintic from (d0, d0', d0'') at t = 0 to (d1, d1', d1'') at t = t1 (> 0 s).

    All arguments broadcast; m, m/s, m/s^2, s.
    """
    d0, v0, a0, d1, v1, a1, t = (_f32(v) for v in (d0, d0_dot, d0_ddot, d1, d1_dot, d1_ddot, t1))
    h = d1 - d0
    c3 = (20.0 * h - (8.0 * v1 + 12.0 * v0) * t - (3.0 * a0 - a1) * t**2) / (2.0 * t**3)
    c4 = (-30.0 * h + (14.0 * v1 + 16.0 * v0) * t + (3.0 * a0 - 2.0 * a1) * t**2) / (2.0 * t**4)
    c5 = (12.0 * h - 6.0 * (v1 + v0) * t + (a1 - a0) * t**2) / (2.0 * t**5)
    shape = jnp.broadcast_shapes(*(jnp.shape(v) for v in (d0, v0, a0, c3, c4, c5)))
    coeffs = jnp.stack([jnp.broadcast_to(c, shape) for c in (d0, v0, 0.5 * a0, c3, c4, c5)], -1)
    return Quintic(coeffs=coeffs, t1=jnp.broadcast_to(t, shape))


def quartic(s0, s0_dot, s0_ddot, s1_dot, s1_ddot, t1) -> Quartic:
    """The quartic from (s0, s0', s0'') at t = 0 to speed s1' and acceleration s1'' at t1.

    The end position is free (velocity keeping). All arguments broadcast; m, m/s, m/s^2, s.
    """
    s0, v0, a0, v1, a1, t = (_f32(v) for v in (s0, s0_dot, s0_ddot, s1_dot, s1_ddot, t1))
    dv = v1 - v0 - a0 * t
    da = a1 - a0
    c4 = (da * t - 2.0 * dv) / (4.0 * t**3)
    c3 = (3.0 * dv - da * t) / (3.0 * t**2)
    shape = jnp.broadcast_shapes(*(jnp.shape(v) for v in (s0, v0, a0, c3, c4)))
    coeffs = jnp.stack([jnp.broadcast_to(c, shape) for c in (s0, v0, 0.5 * a0, c3, c4)], -1)
    return Quartic(coeffs=coeffs, t1=jnp.broadcast_to(t, shape))


def _poly_eval(coeffs: jax.Array, t: jax.Array):
    """Position, first and second derivative of sum_k coeffs[..., k] t^k at t.

    Horner's scheme: multiplications and additions only (`t ** k` costs a transcendental
    power per term on XLA:CPU, and the CID model evaluates these polynomials for every
    vehicle of every scenario at every step).
    """
    n = coeffs.shape[-1]
    pos = coeffs[..., n - 1]
    vel = jnp.zeros_like(pos)
    acc = jnp.zeros_like(pos)
    for k in range(n - 2, -1, -1):
        acc = acc * t + 2.0 * vel
        vel = vel * t + pos
        pos = pos * t + coeffs[..., k]
    return pos, vel, acc


def _evaluate(coeffs: jax.Array, t1: jax.Array, t) -> tuple[jax.Array, jax.Array, jax.Array]:
    t = _f32(t)
    shape = jnp.broadcast_shapes(jnp.shape(t), jnp.shape(t1))
    t = jnp.broadcast_to(t, shape)
    coeffs = jnp.broadcast_to(coeffs, (*shape, coeffs.shape[-1]))
    t1 = jnp.broadcast_to(t1, shape)
    inside = jnp.clip(t, 0.0, t1)
    pos, vel, acc = _poly_eval(coeffs, inside)
    beyond = jnp.maximum(t - t1, 0.0)
    after = t > t1
    return pos + vel * beyond, vel, jnp.where(after, 0.0, acc)


def evaluate_quintic(poly: Quintic, t) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(d, d', d'') at time t s after the start (broadcast with the polynomial's shape)."""
    return _evaluate(poly.coeffs, poly.t1, t)


def evaluate_quartic(poly: Quartic, t) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(s, s', s'') at time t s after the start (broadcast with the polynomial's shape)."""
    return _evaluate(poly.coeffs, poly.t1, t)


def ttc_end_speed(v_front, gap, a_max, d_safe, v_max) -> jax.Array:
    """Paper eq. 3: s1' = min(v_max, sqrt(max(0, v_f^2 + 2 a_max (d_f - d_safe)))).

    Args: front vehicle speed v_f m/s, bumper-to-bumper gap d_f m, a_max m/s^2 (> 0),
    safe distance d_safe m, speed cap v_max m/s. Broadcasts. Returns f32 m/s.
    """
    v_front, gap, a_max, d_safe, v_max = (_f32(v) for v in (v_front, gap, a_max, d_safe, v_max))
    radicand = jnp.maximum(0.0, v_front**2 + 2.0 * a_max * (gap - d_safe))
    return jnp.minimum(v_max, jnp.sqrt(radicand))


def ttc_end_acceleration(v_end, v_start, t1) -> jax.Array:
    """Paper eq. 4: s1'' = (s1' - s0') / t1 (m/s^2). Broadcasts."""
    return (_f32(v_end) - _f32(v_start)) / _f32(t1)


def bumper_gap(x, length, other_x, other_length) -> jax.Array:
    """f32[..., V] m from a query vehicle's front bumper to each other vehicle's rear
    bumper (negative when they overlap or the other is behind).

    `x`, `length`: f32[...] m, the query's centre and length; `other_x`, `other_length`:
    f32[..., V] m (broadcast against `x[..., None]`).
    """
    x = _f32(x)[..., None]
    length = _f32(length)[..., None]
    return (_f32(other_x) - 0.5 * _f32(other_length)) - (x + 0.5 * length)


def find_leader(x, length, other_x, other_length, other_speed, candidate) -> Leader:
    """The nearest candidate vehicle ahead of a query vehicle.

    A vehicle is ahead when its centre is ahead of the query's centre (`other_x > x`).
    Args:
        x: f32[...] m, centre of the query vehicle; length: f32[...] m, its length.
        other_x, other_length, other_speed: f32[..., V] m, m, m/s (broadcast against
            `x[..., None]`).
        candidate: bool[..., V], which vehicles may be the leader (e.g. valid, in the
            query's lane, not the query itself); the caller decides what "in the lane"
            means.
    Returns:
        `Leader` with fields of shape [...]: index into V (-1 if none), gap between the
        query's front bumper and the leader's rear bumper (m, may be negative when they
        overlap; `NO_LEADER_GAP` if none), leader speed (m/s, 0 if none).
    """
    gap = bumper_gap(x, length, other_x, other_length)
    ahead = jnp.asarray(candidate, bool) & (_f32(other_x) > _f32(x)[..., None])
    gap = jnp.where(ahead, gap, jnp.inf)
    index = jnp.argmin(gap, axis=-1)
    best = jnp.min(gap, axis=-1)
    found = jnp.isfinite(best)
    onehot = jnp.arange(gap.shape[-1]) == index[..., None]  # a select, not a gather
    speed = jnp.sum(jnp.where(onehot, _f32(other_speed), 0.0), axis=-1)
    return Leader(
        index=jnp.where(found, index, -1).astype(jnp.int32),
        gap=jnp.where(found, best, NO_LEADER_GAP).astype(jnp.float32),
        speed=jnp.where(found, speed, 0.0).astype(jnp.float32),
    )


def find_leader_in_lane(
    x, length, lane, other_x, other_length, other_lane, other_speed, other_valid
) -> Leader:
    """`find_leader` with candidates = valid vehicles whose lane equals `lane`.

    `lane` int32[...] and `other_lane` int32[..., V] (lane indices, e.g. from
    `cidjax.road.lane_index`). Exclude the query vehicle itself through `other_valid`.
    """
    candidate = jnp.asarray(other_valid, bool) & (
        jnp.asarray(other_lane) == jnp.asarray(lane)[..., None]
    )
    return find_leader(x, length, other_x, other_length, other_speed, candidate)
