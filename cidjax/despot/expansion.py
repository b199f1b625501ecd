"""Expansion of a belief node with all its actions at once (DESPOT's Expand and
InitBounds): replay of the node's scenarios, stepping every (action, scenario) pair,
grouping into children, their bounds, and one window write of the new nodes."""

from __future__ import annotations

import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp
from flax import struct

from cidjax.despot.base import Model, Params, SearchParams, State, StepOutput, search_discount
from cidjax.despot.grouping import group_pairs
from cidjax.despot.lockstep import batch_max, keep_unless
from cidjax.despot.rollout import compact_indices, lane_sizes, rollout_values
from cidjax.despot.search_state import SearchState
from cidjax.despot.tree import Tree, take_state

_ROOT = Tree.ROOT_INDEX


def _step_fn(
    model: Model, model_params: Params
) -> Callable[[State, jax.Array, jax.Array], tuple[StepOutput, jax.Array]]:
    """The tree's step: the proposal (with its p/q ratio) if the model has one, else p."""
    if model.proposal_step is not None:
        return functools.partial(model.proposal_step, model_params)
    return lambda s, a, key: (model.step(model_params, s, a, key), jnp.float32(1.0))


def _tree_step(
    model: Model,
    model_params: Params,
    states: State,
    action: jax.Array,
    keys: jax.Array,
    w: jax.Array,
):
    """Step K scenarios with one action (tree edges use the proposal if there is one).

    Returns (StepOutput [K], new weights f32[K]): weights times p/q, renormalised to the
    parent's total weight (IS-DESPOT); exactly the parent's weights without a proposal.
    """
    step = _step_fn(model, model_params)
    out, ratio = jax.vmap(step, in_axes=(0, None, 0))(states, action, keys)
    if model.proposal_step is None:
        return out, w
    w_raw = w * jnp.maximum(ratio.astype(jnp.float32), 0.0)
    total = jnp.sum(w)
    raw_total = jnp.sum(w_raw)
    w_new = jnp.where(raw_total > 0, w_raw * (total / jnp.maximum(raw_total, 1e-30)), 0.0)
    return out, w_new


def node_scenarios(
    model: Model, params: SearchParams, model_params: Params, s: SearchState, node: jax.Array
):
    """The K scenarios at belief node `node`, replayed from the root along its path.

    Returns (states pytree [K, ...], weights f32[K] (0 for scenarios not in the node),
    scenario_steps int32[]).
    Scenario k is in the node when, at every edge (a, o) of the path, its step with
    action a gave observation key o and did not terminate.
    """
    return _replay(
        model, params, model_params, s, node, jnp.int32(0), s.root_states, s.root_weights
    )


def _replay(
    model: Model,
    params: SearchParams,
    model_params: Params,
    s: SearchState,
    node: jax.Array,
    start: jax.Array,
    states: State,
    w: jax.Array,
):
    """`node_scenarios` from the scenarios (`states`, `w`) of the node's ancestor at
    depth `start` (0: the root's): replays only the path's edges below that ancestor."""
    tree = s.tree
    depth = tree.depth[node]
    d_max = params.max_depth

    def walk(c):
        path_a, path_o, v = c
        t = jnp.maximum(tree.depth[v] - 1, 0)
        path_a = path_a.at[t].set(tree.action[v])
        path_o = path_o.at[t].set(tree.obs[v])
        return path_a, path_o, tree.parent[v]

    zeros = jnp.zeros((d_max,), jnp.int32)
    path_a, path_o, _ = jax.lax.while_loop(
        lambda c: (c[2] > _ROOT) & (tree.depth[c[2]] > start), walk, (zeros, zeros, node)
    )

    def replay(t, c):
        states, w, steps = c
        out, w = _tree_step(model, model_params, states, path_a[t], s.keys[:, t], w)
        steps = steps + jnp.sum(w > 0, dtype=jnp.int32)
        keep = (out.obs.astype(jnp.int32) == path_o[t]) & ~out.terminal.astype(bool)
        return out.state, jnp.where(keep, w, 0.0), steps

    return jax.lax.fori_loop(start, depth, replay, (states, w, jnp.int32(0)))


def init_bounds(model: Model, params: SearchParams, lb: jax.Array, ub: jax.Array, depth):
    """DESPOT's InitBounds for node(s): weighted sums -> (lower, upper, util) discounted."""
    gamma = search_discount(model, params)
    lam = params.pruning_constant
    disc = jnp.asarray(gamma, jnp.float32) ** depth.astype(jnp.float32)
    lower = disc * lb
    util = disc * ub
    upper = util - lam
    close = (upper < lower) | (depth == params.max_depth - 1)
    upper = jnp.where(close, lower, upper)
    return lower, upper, util


def compaction_sizes(params: SearchParams) -> tuple[int, ...]:
    """The static scenario counts an expansion compacts into (ascending, the last is K)."""
    return tuple(sorted(lane_sizes(params.num_scenarios, params.compaction_levels)))


@struct.dataclass
class _Children:
    """What the stepping and grouping of one expansion give (padded to M = A * K).

    Groups g < num_groups are the children, in (action, observation key) order. With
    rollouts (no `lower_bound`), the lower bounds come later from the `pair_*` entries:
    the (action, scenario) pairs in pair order with their group (`pair_group`, M when
    the pair starts no child), so that the rollouts run once, outside the size switch.
    """

    g_action: jax.Array  # int32[M]
    g_obs: jax.Array  # int32[M]
    g_weight: jax.Array  # f32[M] sum of the group's weights
    g_lb: jax.Array  # f32[M] weighted sum of the lower bounds (zeros with rollouts)
    g_ub: jax.Array  # f32[M] weighted sum of the upper bounds
    num_groups: jax.Array  # int32[]
    legal: jax.Array  # bool[A]
    q_reward: jax.Array  # f32[A]
    pair_state: State  # pytree [M, ...] (None without rollouts)
    pair_obs: jax.Array | None  # int32[M]
    pair_scenario: jax.Array | None  # int32[M]
    pair_valid: jax.Array | None  # bool[M]
    pair_weight: jax.Array | None  # f32[M]
    pair_group: jax.Array | None  # int32[M]


def _expand_children(
    model: Model,
    params: SearchParams,
    size: int,
    model_params: Params,
    keys: jax.Array,
    states: State,
    w: jax.Array,
    depth: jax.Array,
) -> _Children:
    """Step the node's member scenarios (gathered into `size` lanes) with every action and
    group the results into children by (action, observation key)."""
    a_num, k = model.num_actions, params.num_scenarios
    m_full = a_num * k
    lam = params.pruning_constant
    gamma = search_discount(model, params)
    member = w > 0
    if size < k:
        # The members, in scenario order, into `size` lanes (the caller checked the count).
        lanes, lane_ok = compact_indices(member, size)
        states = take_state(states, lanes)
        w = jnp.where(lane_ok, w[lanes], 0.0)
        member = w > 0
    else:
        lanes = jnp.arange(k, dtype=jnp.int32)
    m = a_num * size
    keys_d = keys[lanes, jnp.minimum(depth, params.max_depth - 1)]
    actions = jnp.arange(a_num, dtype=jnp.int32)

    out, w_a = jax.vmap(_tree_step, in_axes=(None, None, None, 0, None, None))(
        model, model_params, states, actions, keys_d, w
    )  # out: [A, size]; w_a: [A, size] weights after the step, renormalised per action node
    reward = out.reward.astype(jnp.float32)
    obs = out.obs.astype(jnp.int32).reshape(m)
    terminal = out.terminal.astype(bool)

    if model.legal_actions is not None:
        legal_k = jax.vmap(model.legal_actions, in_axes=(None, 0))(model_params, states)
        legal = jnp.all(legal_k | ~member[:, None], axis=0)
    else:
        legal = jnp.ones((a_num,), bool)
    w_a = jnp.where(member[None, :], w_a, 0.0)

    disc_d = jnp.asarray(gamma, jnp.float32) ** depth.astype(jnp.float32)
    q_reward = disc_d * jnp.sum(w_a * reward, axis=1) - lam
    q_reward = jnp.where(legal, q_reward, -jnp.inf)

    valid = (member[None, :] & ~terminal & legal[:, None] & (w_a > 0)).reshape(m)
    w_flat = w_a.reshape(m)
    flat_state = jax.tree_util.tree_map(lambda x: x.reshape((m,) + x.shape[2:]), out.state)
    ub = jax.vmap(model.upper_bound, in_axes=(None, 0))(model_params, flat_state)
    ub = jnp.where(valid, ub, 0.0)

    # Group the (action, obs) pairs into the children: group ids in pair order.
    pair_group, g_action, g_obs, num_groups = group_pairs(
        params, valid.reshape(a_num, size), obs.reshape(a_num, size)
    )
    g_weight = jax.ops.segment_sum(w_flat, pair_group, m)
    g_ub = jax.ops.segment_sum(w_flat * ub, pair_group, m)

    def pad(x, value=0):
        if m == m_full:
            return x
        widths = ((0, m_full - m),) + ((0, 0),) * (x.ndim - 1)
        return jnp.pad(x, widths, constant_values=value)

    rollouts = model.lower_bound is None
    if rollouts:
        g_lb = jnp.zeros((m_full,), jnp.float32)
        pair_group = jnp.where(pair_group < m, pair_group, m_full)
    else:
        lb = jax.vmap(model.lower_bound, in_axes=(None, 0))(model_params, flat_state)
        lb = jnp.where(valid, lb, 0.0)
        g_lb = pad(jax.ops.segment_sum(w_flat * lb, pair_group, m))
    return _Children(
        g_action=pad(g_action),
        g_obs=pad(g_obs),
        g_weight=pad(g_weight),
        g_lb=g_lb,
        g_ub=pad(g_ub),
        num_groups=num_groups,
        legal=legal,
        q_reward=q_reward,
        pair_state=jax.tree_util.tree_map(pad, flat_state) if rollouts else None,
        pair_obs=pad(obs) if rollouts else None,
        pair_scenario=pad(jnp.tile(lanes, a_num)) if rollouts else None,
        pair_valid=pad(valid, False) if rollouts else None,
        pair_weight=pad(w_flat) if rollouts else None,
        pair_group=pad(pair_group, m_full) if rollouts else None,
    )


def _belief_rollouts(
    model: Model,
    params: SearchParams,
    model_params: Params,
    keys: jax.Array,
    ch: _Children,
    depth: jax.Array,
) -> tuple[jax.Array, jax.Array]:
    """Rollout values of the children's pairs under `model.belief_policy`: each child
    (group) is one particle set; `params.belief_policy_sets` children at a time (a loop
    over chunks of children, usually one)."""
    m_full = ch.pair_group.shape[0]
    chunk = min(params.belief_policy_sets, m_full)

    def cond(c):
        return c[0] < ch.num_groups

    def body(c):
        lo, total, steps = c
        own = ch.pair_group - lo
        in_chunk = ch.pair_valid & (own >= 0) & (own < chunk)
        lb, st = rollout_values(
            model,
            params,
            model_params,
            keys,
            ch.pair_state,
            ch.pair_obs,
            ch.pair_scenario,
            in_chunk,
            depth,
            weight=ch.pair_weight,
            sets=jnp.where(in_chunk, own, chunk),
            num_sets=chunk,
        )
        return lo + chunk, total + jnp.where(in_chunk, lb, 0.0), steps + st

    init = (jnp.int32(0), jnp.zeros((m_full,), jnp.float32), jnp.int32(0))
    _, total, steps = jax.lax.while_loop(cond, body, init)
    return total, steps


def _put(arr: jax.Array, i: jax.Array, value) -> jax.Array:
    """`arr[i] = value` (or the row `arr[i, :] = value`) as an in-place dynamic-update-slice.

    Out-of-range indices are clamped by XLA onto the last slot, which never holds a node
    (a slack slot of the belief-node arrays, row N of the action-node arrays). (Scatters
    on loop-carried buffers were measured to copy the whole array on XLA:CPU, an O(N)
    cost per write.)
    """
    value = jnp.asarray(value, arr.dtype)
    block = jnp.reshape(value, (1,) + arr.shape[1:])
    return jax.lax.dynamic_update_slice(arr, block, (i,) + (0,) * (arr.ndim - 1))


def expand(
    model: Model,
    params: SearchParams,
    model_params: Params,
    s: SearchState,
    node: jax.Array,
    go: jax.Array,
    active: jax.Array | bool = True,
):
    """Expand belief node `node` with all its actions at once (no-op unless `go`).

    The scenario cache is refreshed with `node`'s scenarios even without `go`, unless the
    search is not `active` (an idle search of a lockstep batch keeps its state).

    The node's scenarios are replayed from the root, gathered into the smallest static
    lane count of `compaction_sizes` that holds them (a `lax.switch` over the sizes), and
    stepped with every action there; the children are written with one window write.
    """
    tree = s.tree
    n, a_num = params.num_nodes, model.num_actions
    lam = params.pruning_constant
    depth = tree.depth[node]
    child_depth = depth + 1
    states, w, replay_steps = _cached_node_scenarios(model, params, model_params, s, node)
    member_count = jnp.sum(w > 0, dtype=jnp.int32)
    sizes = compaction_sizes(params)
    branches = [functools.partial(_expand_children, model, params, size) for size in sizes]
    operands = (model_params, s.keys, states, w, depth)
    if len(branches) == 1:
        ch = branches[0](*operands)
    else:
        which = jnp.sum(member_count > jnp.asarray(sizes[:-1], jnp.int32), dtype=jnp.int32)
        # A batch takes the widest size any of its searches needs (results do not change).
        ch = jax.lax.switch(batch_max(params, which), branches, *operands)
    m_full = ch.g_action.shape[0]
    g_lb, roll_steps = ch.g_lb, jnp.int32(0)
    if ch.pair_state is not None:
        # Default-policy rollouts of all valid (action, scenario) pairs together; their
        # lanes are compacted as rollouts end (`rollout_values`).
        if model.belief_policy is None:
            lb, roll_steps = rollout_values(
                model,
                params,
                model_params,
                s.keys,
                ch.pair_state,
                ch.pair_obs,
                ch.pair_scenario,
                ch.pair_valid,
                child_depth,
            )
        else:
            lb, roll_steps = _belief_rollouts(model, params, model_params, s.keys, ch, child_depth)
        g_lb = jax.ops.segment_sum(ch.pair_weight * lb, ch.pair_group, m_full)
    g_valid = jnp.arange(m_full) < ch.num_groups
    lower, upper, util = init_bounds(
        model, params, g_lb, ch.g_ub, jnp.broadcast_to(child_depth, (m_full,))
    )
    lower = jnp.where(g_valid, lower, 0.0)
    upper = jnp.where(g_valid, upper, 0.0)
    util = jnp.where(g_valid, util, 0.0)
    seg_a = jnp.where(g_valid, ch.g_action, a_num)
    counts = jax.ops.segment_sum(g_valid.astype(jnp.int32), seg_a, a_num)

    base_id = tree.num_nodes
    e = tree.num_expansions
    fits = base_id + ch.num_groups <= n
    ok = go & fits
    exhausted = go & ~fits
    g_write = g_valid & ok

    def window(arr, values, empty):
        # The new children are the contiguous slots base_id .. base_id + G - 1: one
        # contiguous window write (slots past G get the empty value; they are unused).
        vals = jnp.where(g_write, values, empty).astype(arr.dtype)
        return jax.lax.dynamic_update_slice(arr, vals, (base_id,))

    legal, q_reward = ch.legal, ch.q_reward
    starts = base_id + jnp.cumsum(counts) - counts
    sum_lower = q_reward + jax.ops.segment_sum(lower, seg_a, a_num)
    sum_upper = q_reward + jax.ops.segment_sum(upper, seg_a, a_num)
    q_util_init = sum_upper + lam
    sum_util = q_reward + lam + jax.ops.segment_sum(util, seg_a, a_num)
    q_util_init = jnp.where(legal, q_util_init, -jnp.inf)
    sum_lower = jnp.where(legal, sum_lower, -jnp.inf)
    sum_upper = jnp.where(legal, sum_upper, -jnp.inf)
    sum_util = jnp.where(legal, sum_util, -jnp.inf)

    nw = jnp.where(ok, node, n)
    tree = tree.replace(
        parent=window(tree.parent, node, Tree.NO_PARENT),
        action=window(tree.action, ch.g_action, Tree.UNVISITED),
        obs=window(tree.obs, ch.g_obs, 0),
        depth=window(tree.depth, child_depth, 0),
        weight=window(tree.weight, ch.g_weight, 0.0),
        lower=window(tree.lower, lower, 0.0),
        upper=window(tree.upper, upper, 0.0),
        util_upper=window(tree.util_upper, util, 0.0),
        default_value=window(tree.default_value, lower, 0.0),
        expanded=_put(tree.expanded, nw, True),
        child_start=_put(tree.child_start, nw, starts),
        child_count=_put(tree.child_count, nw, counts),
        q_reward=_put(tree.q_reward, nw, q_reward),
        q_lower=_put(tree.q_lower, nw, sum_lower),
        q_upper=_put(tree.q_upper, nw, sum_upper),
        q_util=_put(tree.q_util, nw, q_util_init),
        q_sum_lower=_put(tree.q_sum_lower, nw, sum_lower),
        q_sum_upper=_put(tree.q_sum_upper, nw, sum_upper),
        q_sum_util=_put(tree.q_sum_util, nw, sum_util),
        num_nodes=jnp.where(ok, base_id + ch.num_groups, base_id),
        num_expansions=jnp.where(ok, e + 1, e),
    )
    steps = jnp.where(go, a_num * member_count + roll_steps + replay_steps, 0)
    s = s.replace(
        tree=tree, exhausted=s.exhausted | exhausted, scenario_steps=s.scenario_steps + steps
    )
    return _with_cache(s, node, states, w, active)


def _cached_node_scenarios(
    model: Model, params: SearchParams, model_params: Params, s: SearchState, node: jax.Array
) -> tuple[State, jax.Array, jax.Array]:
    """`node`'s scenarios (states, f32[K] weights) and the steps replayed to get them:
    from the cache when it holds the node's parent (the usual case within a trial) or the
    node itself, else replayed from the root."""
    tree = s.tree
    from_cache = (s.cache_node == tree.parent[node]) | (s.cache_node == node)
    start = jnp.where(from_cache, tree.depth[s.cache_node], 0)
    states0 = jax.tree_util.tree_map(
        lambda c, r: jnp.where(from_cache, c, r), s.cache_states, s.root_states
    )
    w0 = jnp.where(from_cache, s.cache_weights, s.root_weights)
    return _replay(model, params, model_params, s, node, start, states0, w0)


def _with_cache(
    s: SearchState, node: jax.Array, states: State, w: jax.Array, active: jax.Array | bool
) -> SearchState:
    """`s` with the scenario cache set to `node`'s scenarios (kept unless `active`)."""
    cache = (node.astype(jnp.int32), states, w)
    if active is not True:
        cache = keep_unless(active, cache, (s.cache_node, s.cache_states, s.cache_weights))
    return s.replace(cache_node=cache[0], cache_states=cache[1], cache_weights=cache[2])


def refresh_cache(
    model: Model,
    params: SearchParams,
    model_params: Params,
    s: SearchState,
    node: jax.Array,
    active: jax.Array | bool,
) -> SearchState:
    """What `expand` does to `s` when it does not expand: the cache takes `node`'s
    scenarios (a replay from the cache, usually one step)."""
    states, w, _ = _cached_node_scenarios(model, params, model_params, s, node)
    return _with_cache(s, node, states, w, active)
