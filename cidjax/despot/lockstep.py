"""Lockstep batches of searches: the helpers that make a search's control flow agree
across a batch run side by side under `jax.vmap(..., axis_name=params.batch_axis)`.

Without `SearchParams.batch_axis` every helper is the identity on one search's values.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from cidjax.despot.base import SearchParams

BATCH_AXIS = "search_batch"
"""The vmap axis name `search_batch(vectorize=True)` gives a lockstep batch of searches."""


def lockstep_params(params: SearchParams) -> SearchParams:
    """`params` for a lockstep batch: its `batch_axis`, or `BATCH_AXIS` when it has none."""
    if params.batch_axis is not None:
        return params
    return dataclasses.replace(params, batch_axis=BATCH_AXIS)


def any_search(params: SearchParams, x: jax.Array) -> jax.Array:
    """bool[] `x` of this search, or whether it holds for ANY search of the batch when the
    search runs under `params.batch_axis` (then the result is the same for all)."""
    if params.batch_axis is None:
        return x
    return jax.lax.pmax(x.astype(jnp.int32), params.batch_axis) > 0


def all_searches(params: SearchParams, x: jax.Array) -> jax.Array:
    """bool[] `x` of this search, or whether it holds for EVERY search of the batch."""
    if params.batch_axis is None:
        return x
    return jax.lax.pmin(x.astype(jnp.int32), params.batch_axis) > 0


def batch_max(params: SearchParams, x: jax.Array) -> jax.Array:
    """int32[] `x` of this search, or its maximum over the batch."""
    if params.batch_axis is None:
        return x
    return jax.lax.pmax(x, params.batch_axis)


def keep_unless(active: jax.Array, new, old):
    """`new` where this search is active, else `old` (a pytree select; cheap for scalars)."""
    return jax.tree_util.tree_map(lambda n, o: jnp.where(active, n, o), new, old)
