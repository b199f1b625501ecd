"""Grouping an expansion's (action, scenario) pairs into children by (action,
observation key), in DESPOT's order: bit masks for small key spans, else one packed sort."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from cidjax.despot.base import SearchParams
from cidjax.despot.lockstep import all_searches


def _bits(n: int) -> int:
    """Bits needed to hold the values 0 .. n - 1."""
    return max(int(n - 1).bit_length(), 1)


def _ordered_u32(keys: jax.Array) -> jax.Array:
    """An order-preserving map of int32 keys onto uint32 (inverse: `_from_ordered_u32`)."""
    return keys.astype(jnp.int32).view(jnp.uint32) ^ jnp.uint32(0x80000000)


def _from_ordered_u32(u: jax.Array) -> jax.Array:
    return (u ^ jnp.uint32(0x80000000)).view(jnp.int32)


def _valid_span(valid: jax.Array, keys_u: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(lowest, highest) uint32 key among the valid entries ((0, 0) when none is valid)."""
    lo = jnp.min(jnp.where(valid, keys_u, jnp.uint32(0xFFFFFFFF)))
    hi = jnp.max(jnp.where(valid, keys_u, jnp.uint32(0)))
    return jnp.where(jnp.any(valid), lo, jnp.uint32(0)), hi


def _group_sort(params: SearchParams, inv, act, obs, idx, a_num: int):
    """Sort M entries by (invalid, action, observation key), carrying the entry index.

    XLA:CPU sorts one int operand about 10x faster than a multi-operand lexicographic sort
    (measured: 0.26 ms vs 10.9 ms for 6500 entries), so the key is packed into one uint32.
    When the valid entries' observation keys span fewer than 2^b values (b: the bits left
    beside the group and the index), the key is ((group << b) | (obs - min obs)) << bits(M)
    | index: ONE sort. Otherwise ((invalid * A + action) * M + rank of obs) * M + index,
    with the obs rank taken from a sort of the obs keys and a binary search (three times
    the cost); if even that cannot fit, the lexicographic sort.
    """
    m = idx.shape[0]
    idx_bits = _bits(m)
    group_bits = _bits(a_num + 1)
    obs_bits = 32 - idx_bits - group_bits
    valid = inv == 0
    group = jnp.where(valid, act, a_num).astype(jnp.uint32)
    obs_u = _ordered_u32(obs)
    idx_u = idx.astype(jnp.uint32)

    def by_rank(_):
        if (a_num + 1) * m * m >= 2**32:
            return jax.lax.sort((inv, act, obs, idx), num_keys=3)[3]
        rank = jnp.searchsorted(jnp.sort(obs), obs, side="left").astype(jnp.uint32)
        key = (group * jnp.uint32(m) + rank) * jnp.uint32(m) + idx_u
        return (jnp.sort(key) % jnp.uint32(m)).astype(jnp.int32)

    if obs_bits < 1:
        idx_s = by_rank(None)
    else:
        lo, hi = _valid_span(valid, obs_u)
        fits = all_searches(params, ~jnp.any(valid) | (hi - lo < jnp.uint32(1 << obs_bits)))

        def packed(_):
            rel = jnp.where(valid, obs_u - lo, jnp.uint32(0))
            key = (((group << obs_bits) | rel) << idx_bits) | idx_u
            return (jnp.sort(key) & jnp.uint32((1 << idx_bits) - 1)).astype(jnp.int32)

        idx_s = jax.lax.cond(fits, packed, by_rank, None)
    return inv[idx_s], act[idx_s], obs[idx_s], idx_s


OBS_BINS = 64
"""Observation-key spans up to this many values are grouped with bit masks, without a sort."""


def _popcount(x: jax.Array) -> jax.Array:
    return jax.lax.population_count(x).astype(jnp.int32)


def group_pairs(params: SearchParams, valid: jax.Array, obs: jax.Array):
    """Children of an expansion: group the valid (action, obs) pairs, groups ordered by
    (action, observation key) as DESPOT's obs-children are.

    valid: bool[A, S]; obs: int32[A, S] (row a: the pairs of action a). Returns (group
    int32[A*S] of each pair in row-major order, A*S for invalid pairs; action int32[A*S]
    and obs int32[A*S] of each group; the number of groups). When the valid observation
    keys span at most `OBS_BINS` values, each action's present keys are a 64-bit mask
    (an OR-reduction) and a pair's group is a population count below its bit (no sort,
    no scatter over the pairs); otherwise one packed-key sort (`_group_sort`).
    """
    a_num, size = valid.shape
    m = a_num * size
    obs_u = _ordered_u32(obs)
    lo, hi = _valid_span(valid, obs_u)
    # Both branches give the same groups; a batch takes the sort unless all searches fit.
    fits = all_searches(params, ~jnp.any(valid) | (hi - lo < jnp.uint32(OBS_BINS)))

    def masked(_):
        rel = jnp.where(valid, obs_u - lo, jnp.uint32(0))
        low = rel < 32
        one = jnp.uint32(1)
        bit_lo = jnp.where(valid & low, one << jnp.where(low, rel, 0), jnp.uint32(0))
        bit_hi = jnp.where(valid & ~low, one << jnp.where(low, 0, rel - 32), jnp.uint32(0))
        mask_lo = jax.lax.reduce(bit_lo, jnp.uint32(0), jax.lax.bitwise_or, (1,))  # [A]
        mask_hi = jax.lax.reduce(bit_hi, jnp.uint32(0), jax.lax.bitwise_or, (1,))
        count = _popcount(mask_lo) + _popcount(mask_hi)
        offset = jnp.cumsum(count) - count  # [A] first group of each action
        below_lo = jnp.where(low, (one << jnp.where(low, rel, 0)) - one, jnp.uint32(0xFFFFFFFF))
        below_hi = jnp.where(low, jnp.uint32(0), (one << jnp.where(low, 0, rel - 32)) - one)
        rank = _popcount(mask_lo[:, None] & below_lo) + _popcount(mask_hi[:, None] & below_hi)
        group = jnp.where(valid, offset[:, None] + rank, m).reshape(m)
        # Each present (action, key) bin is one group: its id from the same counts.
        v = jnp.arange(OBS_BINS, dtype=jnp.uint32)
        v_low = v < 32
        bin_bit_lo = jnp.where(v_low, one << jnp.where(v_low, v, 0), jnp.uint32(0))
        bin_bit_hi = jnp.where(v_low, jnp.uint32(0), one << jnp.where(v_low, 0, v - 32))
        present = ((mask_lo[:, None] & bin_bit_lo) | (mask_hi[:, None] & bin_bit_hi)) != 0
        bin_rank = (
            _popcount(mask_lo[:, None] & (bin_bit_lo - one)) * v_low
            + (_popcount(mask_lo[:, None]) + _popcount(mask_hi[:, None] & (bin_bit_hi - one)))
            * ~v_low
        )
        gid = jnp.where(present, offset[:, None] + bin_rank, m).reshape(-1)  # [A * BINS]
        bins = jnp.arange(a_num * OBS_BINS, dtype=jnp.int32)
        bin_of = jnp.zeros((m,), jnp.int32).at[gid].set(bins, mode="drop")
        num = jnp.sum(count)
        g_valid = jnp.arange(m) < num
        g_obs = _from_ordered_u32(lo + (bin_of % OBS_BINS).astype(jnp.uint32))
        return (
            group.astype(jnp.int32),
            jnp.where(g_valid, bin_of // OBS_BINS, 0),
            jnp.where(g_valid, g_obs, 0),
            num.astype(jnp.int32),
        )

    def sorted_(_):
        flat_valid = valid.reshape(m)
        act = jnp.repeat(jnp.arange(a_num, dtype=jnp.int32), size)
        inv = (~flat_valid).astype(jnp.int32)
        idx = jnp.arange(m, dtype=jnp.int32)
        inv_s, act_s, obs_s, idx_s = _group_sort(params, inv, act, obs.reshape(m), idx, a_num)
        valid_s = inv_s == 0
        prev_differs = jnp.concatenate(
            [jnp.ones((1,), bool), (act_s[1:] != act_s[:-1]) | (obs_s[1:] != obs_s[:-1])]
        )
        new_seg = valid_s & prev_differs
        seg = jnp.where(valid_s, jnp.cumsum(new_seg, dtype=jnp.int32) - 1, m)
        group = jnp.zeros((m,), jnp.int32).at[idx_s].set(seg)
        g_action = jnp.zeros((m,), jnp.int32).at[seg].set(act_s, mode="drop")
        g_obs = jnp.zeros((m,), jnp.int32).at[seg].set(obs_s, mode="drop")
        return group, g_action, g_obs, jnp.sum(new_seg, dtype=jnp.int32)

    return jax.lax.cond(fits, masked, sorted_, None)
