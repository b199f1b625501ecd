"""The DESPOT belief tree as preallocated arrays (mctx-style, static capacity).

Belief nodes `[N]` and action nodes `[N, A]`; nothing is stored per scenario: a node's
scenario states, membership and importance weights are replayed from the root along its
path (scenarios are deterministic given their keys), see `search.node_scenarios`.
All values are, as in the C++ DESPOT, *weighted and discounted to the root*: a node's lower bound is
`gamma^depth * sum_k w_k * value_k`, so the root's bounds are the value estimates directly
(root weights sum to 1) and a node's gap can be compared with `xi * weight * gap(root)`.

The obs-children of action node `(b, a)` are the contiguous node ids
`child_start[b, a] .. child_start[b, a] + child_count[b, a] - 1`, sorted by observation key
(every expansion allocates the children of all actions of a node at once).
"""

from __future__ import annotations

from typing import ClassVar

import jax
import jax.numpy as jnp
from flax import struct

from cidjax.despot.base import State


@struct.dataclass
class Tree:
    """A DESPOT search tree (unbatched). N nodes, A actions, K scenarios.

    parent: int32[N] parent belief node (NO_PARENT for the root and unused slots).
    action, obs: int32[N] the edge (action, observation key) from the parent.
    depth: int32[N] tree depth (root 0).
    weight: f32[N] sum of the node's scenario weights (root 1).
    lower, upper: f32[N] DESPOT's (regularised) lower / upper bounds, weighted, discounted.
    util_upper: f32[N] DESPOT's unregularised ("utility") upper bound.
    default_value: f32[N] the default policy's value (weighted, discounted).
    expanded: bool[N].
    child_start, child_count: int32[N + 1, A] the node's obs-children per action (the
        action-node arrays have N + 1 rows, the belief-node arrays N + A*K slots).
    q_reward: f32[N + 1, A] weighted discounted step reward minus lambda.
    q_lower, q_upper, q_util: f32[N + 1, A] action-node bounds (-inf: illegal or unexpanded).
    q_sum_lower, q_sum_upper, q_sum_util: f32[N + 1, A] reward + sum of the children's bounds.
    num_nodes, num_expansions: int32[] slots used.
    path_bound: bool[D + 2] a static-shape marker: its length bounds a root-to-node path.
    """

    ROOT_INDEX: ClassVar[int] = 0
    NO_PARENT: ClassVar[int] = -1
    UNVISITED: ClassVar[int] = -1

    parent: jax.Array
    action: jax.Array
    obs: jax.Array
    depth: jax.Array
    weight: jax.Array
    lower: jax.Array
    upper: jax.Array
    util_upper: jax.Array
    default_value: jax.Array
    expanded: jax.Array
    child_start: jax.Array
    child_count: jax.Array
    q_reward: jax.Array
    q_lower: jax.Array
    q_upper: jax.Array
    q_util: jax.Array
    q_sum_lower: jax.Array
    q_sum_upper: jax.Array
    q_sum_util: jax.Array
    num_nodes: jax.Array
    num_expansions: jax.Array
    path_bound: jax.Array

    @property
    def capacity(self) -> int:
        """N, the static node capacity."""
        return self.parent.shape[-1]

    @property
    def max_levels(self) -> int:
        """Longest root-to-node path a backup may walk (static bound: the path depth + 1)."""
        return self.path_bound.shape[-1]

    @property
    def num_actions(self) -> int:
        """A."""
        return self.q_lower.shape[-1]


def empty_tree(num_nodes: int, num_actions: int, max_depth: int, slack: int = 0) -> Tree:
    """An empty tree of static capacity (every slot unused, bounds -inf).

    Belief-node arrays get `num_nodes + slack` slots (the slack keeps an expansion's
    window write in range); action-node arrays `[num_nodes + 1, A]` (only nodes below
    `num_nodes` are expanded; the last row takes the writes of a no-op expansion).
    """
    n, a = num_nodes + slack, num_actions
    rows = num_nodes + 1
    neg = jnp.full((rows, a), -jnp.inf, jnp.float32)
    zeros_n = jnp.zeros((n,), jnp.float32)
    return Tree(
        parent=jnp.full((n,), Tree.NO_PARENT, jnp.int32),
        action=jnp.full((n,), Tree.UNVISITED, jnp.int32),
        obs=jnp.zeros((n,), jnp.int32),
        depth=jnp.zeros((n,), jnp.int32),
        weight=zeros_n,
        lower=zeros_n,
        upper=zeros_n,
        util_upper=zeros_n,
        default_value=zeros_n,
        expanded=jnp.zeros((n,), bool),
        child_start=jnp.zeros((rows, a), jnp.int32),
        child_count=jnp.zeros((rows, a), jnp.int32),
        q_reward=neg,
        q_lower=neg,
        q_upper=neg,
        q_util=neg,
        q_sum_lower=neg,
        q_sum_upper=neg,
        q_sum_util=neg,
        num_nodes=jnp.int32(0),
        num_expansions=jnp.int32(0),
        path_bound=jnp.zeros((max_depth + 2,), bool),
    )


def gap(tree: Tree, node: jax.Array) -> jax.Array:
    """Upper minus lower bound of belief node(s) (weighted, discounted)."""
    return tree.upper[node] - tree.lower[node]


def excess_uncertainty(
    upper: jax.Array, lower: jax.Array, weight: jax.Array, root_gap: jax.Array, xi: float
) -> jax.Array:
    """DESPOT's weighted excess uncertainty from node bounds and weights (any shape)."""
    return (upper - lower) - xi * weight * root_gap


def weu(tree: Tree, node: jax.Array, xi: float) -> jax.Array:
    """DESPOT's weighted excess uncertainty: gap(b) - xi * weight(b) * gap(root)."""
    return excess_uncertainty(
        tree.upper[node], tree.lower[node], tree.weight[node], gap(tree, Tree.ROOT_INDEX), xi
    )


def take_state(states: State, index: jax.Array | int) -> State:
    """Index the leading axis of every leaf of a batched state pytree."""
    return jax.tree_util.tree_map(lambda x: x[index], states)
