"""`SearchState`: the carry of a resumable search (tree, random streams, trial state,
scenario cache)."""

from __future__ import annotations

import jax
from flax import struct

from cidjax.despot.base import State
from cidjax.despot.tree import Tree


@struct.dataclass
class SearchState:
    """Everything a (resumable) search carries between chunks of trials (unbatched).

    tree: the belief tree. keys: `[K, D]` per-scenario, per-depth random keys.
    root_states: pytree `[K, ...]` scenario start states; root_weights: f32[K] (sum 1).
    cur: int32[] node of the current trial; in_trial, pending (cur needs an expansion), done,
    exhausted: bool[]; num_trials, max_depth, scenario_steps: int32[]; root_obs: int32[].
    root_action: int32[] the default policy's action at the root.
    cache_node: int32[] the node whose scenarios `cache_states` / `cache_weights` hold (the
    last one expanded; a trial expands a path, so the next expansion is usually its child
    and replays one step instead of the whole path from the root).
    """

    tree: Tree
    keys: jax.Array
    root_states: State
    root_weights: jax.Array
    cur: jax.Array
    in_trial: jax.Array
    pending: jax.Array
    done: jax.Array
    exhausted: jax.Array
    num_trials: jax.Array
    max_depth: jax.Array
    scenario_steps: jax.Array
    root_obs: jax.Array
    root_action: jax.Array
    cache_node: jax.Array
    cache_states: State
    cache_weights: jax.Array
