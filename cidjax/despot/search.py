"""IS-DESPOT search as one XLA computation (unbatched; vmap it for a batch of beliefs).

DESPOT (Ye, Somani, Hsu, Lee, JAIR 2017) with importance sampling (Luo, Bai, Hsu, Lee, IJRR
2019). One search builds a sparse belief tree over K scenarios: trials descend from the root
by the best upper bound (action) and the weighted excess uncertainty WEU (observation
branch), expand leaves, and back the bounds up; the answer is the action with the best
lower bound.

How it maps onto arrays:

- The search is a state machine in `jax.lax.while_loop`: every iteration of the outer loop
  performs exactly one expansion; between expansions a cheap inner loop walks the tree
  (selection, trial ends, backups, new trials). Under `vmap` the costly expansion therefore
  runs once per iteration for the whole batch instead of once per descent step.
- An expansion gathers the leaf's member scenarios into the smallest static lane count
  that holds them (`compaction_sizes`: K, K/2, K/4, K/8), steps all (action, scenario)
  pairs at once, groups them by (action, observation key) (bit masks and population
  counts for small key spans, else one sort), and creates all children at once (contiguous
  ids). Lower bounds come from default-policy rollouts of all valid pairs together (live
  rollouts compacted as others end), upper bounds from the model's per-state bound.
- A node's scenarios are replayed along its path, from the cached scenarios of the last
  expanded node when that is its parent (the usual case within a trial), else from the
  root.
- Backups are incremental: an action node keeps `reward + sum of children bounds` and adds
  the change of the one child that changed, so a backup costs O(depth * A).
- Capacity: if the children of an expansion do not fit in the N node slots, nothing is
  written, `capacity_exhausted` is set and the search stops.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from cidjax.despot import base
from cidjax.despot.base import Model, SearchOutput, SearchParams, State, StepOutput
from cidjax.despot.tree import Tree, empty_tree, excess_uncertainty, gap, take_state, weu

_ROOT = Tree.ROOT_INDEX
BATCH_AXIS = "search_batch"
"""The vmap axis name `search_batch(vectorize=True)` gives a lockstep batch of searches."""
_POLICY_KEY_SALT = 0x0D5EED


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


def _compact_indices(mask: jax.Array, size: int) -> tuple[jax.Array, jax.Array]:
    """Indices of the True entries of `mask` (bool[n]), in order, in `size` lanes.

    Returns (int32[size] indices, 0 past the count; bool[size] lane holds an entry).
    Entries past `size` are dropped: the caller checks that the count fits.
    """
    pos = jnp.cumsum(mask, dtype=jnp.int32) - 1
    indices = (
        jnp.zeros((size,), jnp.int32)
        .at[jnp.where(mask, pos, size)]
        .set(jnp.arange(mask.shape[0], dtype=jnp.int32), mode="drop")
    )
    return indices, jnp.arange(size) < jnp.sum(mask, dtype=jnp.int32)


def _discount(model: Model, params: SearchParams) -> float:
    return float(model.discount if params.discount is None else params.discount)


def _any(params: SearchParams, x: jax.Array) -> jax.Array:
    """bool[] `x` of this search, or whether it holds for ANY search of the batch when the
    search runs under `params.batch_axis` (then the result is the same for all)."""
    if params.batch_axis is None:
        return x
    return jax.lax.pmax(x.astype(jnp.int32), params.batch_axis) > 0


def _all(params: SearchParams, x: jax.Array) -> jax.Array:
    """bool[] `x` of this search, or whether it holds for EVERY search of the batch."""
    if params.batch_axis is None:
        return x
    return jax.lax.pmin(x.astype(jnp.int32), params.batch_axis) > 0


def _batch_max(params: SearchParams, x: jax.Array) -> jax.Array:
    """int32[] `x` of this search, or its maximum over the batch."""
    if params.batch_axis is None:
        return x
    return jax.lax.pmax(x, params.batch_axis)


def lockstep_params(params: SearchParams) -> SearchParams:
    """`params` for a lockstep batch: its `batch_axis`, or `BATCH_AXIS` when it has none."""
    if params.batch_axis is not None:
        return params
    return dataclasses.replace(params, batch_axis=BATCH_AXIS)


def _keep_unless(active: jax.Array, new, old):
    """`new` where this search is active, else `old` (a pytree select; cheap for scalars)."""
    return jax.tree_util.tree_map(lambda n, o: jnp.where(active, n, o), new, old)


def _policy_random(model: Model, step_random: jax.Array) -> jax.Array:
    """The default policy's randomness at a (scenario, depth): a key derived from the step's
    key, or the same uniform vector (with `num_random`). Works batched or unbatched."""
    if model.num_random is not None:
        return step_random
    fold = lambda k: jax.random.fold_in(k, _POLICY_KEY_SALT)  # noqa: E731
    if step_random.ndim > 1:
        return jax.vmap(fold)(step_random)
    return fold(step_random)


def _step_fn(model: Model) -> Callable[[State, jax.Array, jax.Array], tuple[StepOutput, jax.Array]]:
    """The tree's step: the proposal (with its p/q ratio) if the model has one, else p."""
    if model.proposal_step is not None:
        return model.proposal_step
    return lambda s, a, key: (model.step(s, a, key), jnp.float32(1.0))


def check_model(model: Model, state: State, key: jax.Array) -> None:
    """Trace-time checks of every model callback on one scenario state.

    Raises ValueError naming the callback and the field whose shape or dtype is wrong.
    """
    action = jnp.int32(0)
    out = jax.eval_shape(model.step, state, action, key)
    base.check_step_output(out, state, f"{model.name}: step")
    if model.proposal_step is not None:
        res = jax.eval_shape(model.proposal_step, state, action, key)
        if not (isinstance(res, tuple) and len(res) == 2):
            raise ValueError(f"{model.name}: proposal_step must return (StepOutput, ratio)")
        base.check_step_output(res[0], state, f"{model.name}: proposal_step")
        base.check_scalar(res[1], jnp.floating, f"{model.name}: proposal_step ratio")
    ub = jax.eval_shape(model.upper_bound, state)
    base.check_scalar(ub, jnp.floating, f"{model.name}: upper_bound")
    if model.lower_bound is not None:
        lb = jax.eval_shape(model.lower_bound, state)
        base.check_scalar(lb, jnp.floating, f"{model.name}: lower_bound")
    if model.leaf_value is not None:
        lv = jax.eval_shape(model.leaf_value, state)
        base.check_scalar(lv, jnp.floating, f"{model.name}: leaf_value")
    if model.default_policy is not None:
        act = jax.eval_shape(model.default_policy, state, jnp.int32(0), key)
        base.check_scalar(act, jnp.integer, f"{model.name}: default_policy")
    if model.belief_policy is not None:
        pair = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), state)
        obs2 = jnp.zeros((2,), jnp.int32)
        acts = jax.eval_shape(
            lambda st: model.belief_policy(
                st, jnp.ones((2,), jnp.float32), jnp.array([0, 1], jnp.int32), obs2, 3
            ),
            pair,
        )
        base.check_array(acts, (2,), jnp.integer, f"{model.name}: belief_policy")
    if model.legal_actions is not None:
        legal = jax.eval_shape(model.legal_actions, state)
        base.check_array(legal, (model.num_actions,), jnp.bool_, f"{model.name}: legal_actions")


def _lane_sizes(total: int, levels: int) -> tuple[int, ...]:
    """Static lane counts total, total/2, total/4, ... (multiples of 8, at least 8; at most
    `levels` of them), descending: the widths a compacting loop steps through."""
    sizes = [total]
    for j in range(1, levels):
        size = math.ceil(math.ceil(total / (1 << j)) / 8) * 8
        if size < 8 or size >= sizes[-1]:
            break
        sizes.append(size)
    return tuple(sizes)


def _rollout_values(
    model: Model,
    params: SearchParams,
    keys: jax.Array,
    states: State,
    last_obs: jax.Array,
    scenario: jax.Array,
    active: jax.Array,
    start_depth: jax.Array,
    weight: jax.Array | None = None,
    sets: jax.Array | None = None,
    num_sets: int = 1,
) -> tuple[jax.Array, jax.Array]:
    """Lower-bound values of M scenario states (flat batch), relative to `start_depth`.

    states: pytree [M, ...]; last_obs, scenario: int32[M]; active: bool[M] (others get 0).
    Returns (values f32[M], scenario_steps int32[]). The default policy runs from depth
    `start_depth` until termination, the end of the random stream (depth D) or
    `max_policy_sim_len` steps, then `leaf_value` is added.

    With a `model.belief_policy`, the entries form particle sets (`sets`: int32[M] in
    `[0, num_sets)`, `weight`: f32[M] the scenario weights) and at every step the running
    entries take the actions the belief policy gives them from their set's running
    entries and their last observations (DESPOT's rollout of a belief-level default
    policy over a node's particles).

    The rollouts still running are compacted as they end: the loop runs at width M until
    at most M/2 are alive, gathers those into M/2 lanes, and so on
    (`rollout_compaction_levels` widths), so that the cost follows the live rollouts.
    """
    if model.lower_bound is not None:
        values = jax.vmap(model.lower_bound)(states)
        return jnp.where(active, values, 0.0).astype(jnp.float32), jnp.int32(0)
    gamma = _discount(model, params)
    stop = jnp.minimum(params.max_depth, start_depth + params.max_policy_sim_len)
    m = last_obs.shape[0]
    levels = params.rollout_compaction_levels
    widths = _lane_sizes(m, params.compaction_levels if levels is None else levels)

    belief = model.belief_policy is not None

    def body(c):
        t, s, obs, alive, value, disc, steps, scen, extra = c
        step_keys = keys[scen, t]
        if belief:
            wgt, own = extra
            act = model.belief_policy(s, jnp.where(alive, wgt, 0.0), own, obs, num_sets)
            act = act.astype(jnp.int32)
        else:
            policy_keys = _policy_random(model, step_keys)
            act = jax.vmap(model.default_policy)(s, obs, policy_keys).astype(jnp.int32)
        out = jax.vmap(model.step)(s, act, step_keys)
        value = value + jnp.where(alive, disc * out.reward, 0.0)
        steps = steps + jnp.sum(alive, dtype=jnp.int32)
        alive = alive & ~out.terminal
        obs = out.obs.astype(jnp.int32)
        return t + 1, out.state, obs, alive, value, disc * gamma, steps, scen, extra

    total = jnp.zeros((m,), jnp.float32)
    lanes = jnp.arange(m, dtype=jnp.int32)
    c = (
        start_depth.astype(jnp.int32),
        states,
        last_obs,
        active,
        jnp.zeros((m,), jnp.float32),
        jnp.float32(1.0),
        jnp.int32(0),
        scenario,
        (weight.astype(jnp.float32), sets.astype(jnp.int32)) if belief else (),
    )
    for i in range(len(widths)):
        nxt = widths[i + 1] if i + 1 < len(widths) else 0

        def cond(c, nxt=nxt):
            return (c[0] < stop) & (jnp.sum(c[3], dtype=jnp.int32) > nxt)

        c = jax.lax.while_loop(cond, body, c)
        t, s, obs, alive, value, disc, steps, scen, extra = c
        # Rollouts cut at the end of the stream get the leaf value; every lane's value
        # so far goes to its entry (lanes of an earlier compaction's padding add 0).
        ended = t >= stop
        if model.leaf_value is not None:
            leaf = jax.vmap(model.leaf_value)(s)
            value = value + jnp.where(alive & ended, disc * leaf, 0.0)
        total = total.at[lanes].add(value)
        if i + 1 == len(widths):
            break
        # At most `nxt` rollouts are still running: gather them into `nxt` lanes.
        alive = alive & ~ended
        pick, live = _compact_indices(alive, nxt)
        lanes = jnp.where(live, lanes[pick], 0)
        c = (
            t,
            take_state(s, pick),
            obs[pick],
            live,
            jnp.zeros((nxt,), jnp.float32),
            disc,
            steps,
            scen[pick],
            take_state(extra, pick),
        )
    return total, c[6]


def _init_bounds(model: Model, params: SearchParams, lb: jax.Array, ub: jax.Array, depth):
    """DESPOT's InitBounds for node(s): weighted sums -> (lower, upper, util) discounted."""
    gamma = _discount(model, params)
    lam = params.pruning_constant
    disc = jnp.asarray(gamma, jnp.float32) ** depth.astype(jnp.float32)
    lower = disc * lb
    util = disc * ub
    upper = util - lam
    close = (upper < lower) | (depth == params.max_depth - 1)
    upper = jnp.where(close, lower, upper)
    return lower, upper, util


def search_init(
    key: jax.Array,
    model: Model,
    params: SearchParams,
    states: State,
    weights: jax.Array,
    root_obs: jax.Array | int = -1,
) -> SearchState:
    """Set up a search over K given scenarios (unbatched): root bounds, keys, empty tree.

    key: PRNG key of the scenarios' random streams. states: pytree with leading axis K
    (= params.num_scenarios). weights: f32[K] >= 0, renormalised to sum to 1.
    root_obs: int32[] the last real observation (passed to the default policy at the root).
    """
    k = params.num_scenarios
    leaves = jax.tree_util.tree_leaves(states)
    if not leaves:
        raise ValueError("search: states must be a non-empty pytree of arrays")
    for leaf in leaves:
        if jnp.ndim(leaf) < 1 or jnp.shape(leaf)[0] != k:
            raise ValueError(
                f"search: every leaf of states needs a leading axis of num_scenarios={k}, "
                f"got shape {list(jnp.shape(leaf))}"
            )
    base.check_array(weights, (k,), jnp.floating, "search: weights")
    if model.num_random is None:
        keys = base.scenario_keys(key, k, params.max_depth)
    else:
        keys = base.scenario_randoms(key, k, params.max_depth, model.num_random)
    check_model(model, take_state(states, 0), keys[0, 0])

    a = model.num_actions
    n = params.num_nodes
    w = jnp.maximum(weights.astype(jnp.float32), 0.0)
    w = w / jnp.maximum(jnp.sum(w), 1e-30)
    root_obs = jnp.asarray(root_obs, jnp.int32)

    root_set = jnp.zeros((k,), jnp.int32)  # belief_policy: the root's scenarios, one set
    lb, steps = _rollout_values(
        model,
        params,
        keys,
        states,
        jnp.full((k,), root_obs),
        jnp.arange(k, dtype=jnp.int32),
        w > 0,
        jnp.int32(0),
        weight=w,
        sets=root_set,
    )
    ub = jnp.where(w > 0, jax.vmap(model.upper_bound)(states), 0.0)
    lower, upper, util = _init_bounds(model, params, jnp.sum(w * lb), jnp.sum(w * ub), jnp.int32(0))
    # A*K slack slots: one expansion's window always fits.
    tree = empty_tree(n, a, params.max_depth, slack=a * k)
    tree = tree.replace(
        weight=tree.weight.at[_ROOT].set(1.0),
        lower=tree.lower.at[_ROOT].set(lower),
        upper=tree.upper.at[_ROOT].set(upper),
        util_upper=tree.util_upper.at[_ROOT].set(util),
        default_value=tree.default_value.at[_ROOT].set(lower),
        obs=tree.obs.at[_ROOT].set(root_obs),
        num_nodes=jnp.int32(1),
    )
    if model.belief_policy is not None:
        root_action = model.belief_policy(states, w, root_set, jnp.full((k,), root_obs), 1)
        root_action = root_action[jnp.argmax(w)].astype(jnp.int32)
    elif model.default_policy is not None:
        best = jnp.argmax(w)
        root_action = model.default_policy(
            take_state(states, best), root_obs, _policy_random(model, keys[best, 0])
        ).astype(jnp.int32)
    else:
        root_action = jnp.int32(-1)
    return SearchState(
        tree=tree,
        keys=keys,
        root_states=states,
        root_weights=w,
        cur=jnp.int32(_ROOT),
        in_trial=jnp.bool_(False),
        pending=jnp.bool_(False),
        done=jnp.bool_(False),
        exhausted=jnp.bool_(False),
        num_trials=jnp.int32(0),
        max_depth=jnp.int32(0),
        scenario_steps=steps,
        root_obs=root_obs,
        root_action=root_action,
        cache_node=jnp.int32(_ROOT),
        cache_states=states,
        cache_weights=w,
    )


# --------------------------------------------------------------------------------------
# Backup


def _backup(tree: Tree, node: jax.Array, active: jax.Array) -> Tree:
    """DESPOT's Backup from `node` to the root (no-op when not `active`).

    Per level: Update(VNode) (bounds from the action nodes; lower only rises, upper only
    falls), then Update(QNode) of the parent action node through its running sums. The loop
    up the path reads the tree and carries only scalars and a record of the updates (so
    that under `vmap` it never selects over whole tree arrays); one scatter per array
    writes the record afterwards.
    """
    levels = tree.max_levels
    a_num = tree.num_actions
    big = tree.capacity  # out-of-range index: the write is dropped

    def cond(c):
        return c[0]

    def body(c):
        go, i, v, child_a, cl, cu, ct, rec = c
        exp = tree.expanded[v]
        default = tree.default_value[v]
        hit = jnp.arange(a_num) == child_a
        row_l = jnp.where(hit, cl, tree.q_lower[v])
        row_u = jnp.where(hit, cu, tree.q_upper[v])
        row_t = jnp.where(hit, ct, tree.q_util[v])
        old_l, old_u, old_t = tree.lower[v], tree.upper[v], tree.util_upper[v]
        new_l = jnp.where(exp, jnp.maximum(old_l, jnp.maximum(default, jnp.max(row_l))), old_l)
        new_u = jnp.where(exp, jnp.minimum(old_u, jnp.maximum(default, jnp.max(row_u))), old_u)
        new_t = jnp.where(exp, jnp.minimum(old_t, jnp.max(row_t)), old_t)
        p = tree.parent[v]
        has_parent = p >= 0
        pi = jnp.maximum(p, 0)
        a = jnp.maximum(tree.action[v], 0)
        sl = tree.q_sum_lower[pi, a] + (new_l - old_l)
        su = tree.q_sum_upper[pi, a] + (new_u - old_u)
        st = tree.q_sum_util[pi, a] + (new_t - old_t)
        ql = jnp.maximum(tree.q_lower[pi, a], sl)
        qu = jnp.minimum(tree.q_upper[pi, a], su)
        qt = jnp.minimum(tree.q_util[pi, a], st)
        vals = jnp.stack([new_l, new_u, new_t, sl, su, st, ql, qu, qt])
        rec = (
            rec[0].at[i].set(v),
            rec[1].at[i].set(jnp.where(has_parent, pi, big)),
            rec[2].at[i].set(a),
            rec[3].at[i].set(vals),
        )
        return has_parent, i + 1, pi, a, ql, qu, qt, rec

    rec = (
        jnp.full((levels,), big, jnp.int32),
        jnp.full((levels,), big, jnp.int32),
        jnp.zeros((levels,), jnp.int32),
        jnp.zeros((levels, 9), jnp.float32),
    )
    inf = jnp.float32(jnp.inf)
    init = (active, jnp.int32(0), node.astype(jnp.int32), jnp.int32(-1), -inf, inf, inf, rec)
    v, p, a, x = jax.lax.while_loop(cond, body, init)[-1]
    return tree.replace(
        lower=tree.lower.at[v].set(x[:, 0], mode="drop"),
        upper=tree.upper.at[v].set(x[:, 1], mode="drop"),
        util_upper=tree.util_upper.at[v].set(x[:, 2], mode="drop"),
        q_sum_lower=tree.q_sum_lower.at[p, a].set(x[:, 3], mode="drop"),
        q_sum_upper=tree.q_sum_upper.at[p, a].set(x[:, 4], mode="drop"),
        q_sum_util=tree.q_sum_util.at[p, a].set(x[:, 5], mode="drop"),
        q_lower=tree.q_lower.at[p, a].set(x[:, 6], mode="drop"),
        q_upper=tree.q_upper.at[p, a].set(x[:, 7], mode="drop"),
        q_util=tree.q_util.at[p, a].set(x[:, 8], mode="drop"),
    )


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


def _put2(arr: jax.Array, i: jax.Array, j: jax.Array, value) -> jax.Array:
    """`arr[i, j] = value` as an in-place dynamic-update-slice (see `_put`)."""
    block = jnp.reshape(jnp.asarray(value, arr.dtype), (1, 1))
    return jax.lax.dynamic_update_slice(arr, block, (i, j))


def _recompute_qsum(tree: Tree, p: jax.Array, a: jax.Array, lam: float, active) -> Tree:
    """Exact `reward + sum of children` of action node (p, a), after siblings changed
    (no-op unless `active`)."""
    ids = jnp.arange(tree.capacity)
    start = tree.child_start[p, a]
    mask = (ids >= start) & (ids < start + tree.child_count[p, a])
    r = tree.q_reward[p, a]
    sl = r + jnp.sum(jnp.where(mask, tree.lower, 0.0))
    su = r + jnp.sum(jnp.where(mask, tree.upper, 0.0))
    st = r + lam + jnp.sum(jnp.where(mask, tree.util_upper, 0.0))
    put = lambda arr, v: arr.at[p, a].set(jnp.where(active, v, arr[p, a]))  # noqa: E731
    return tree.replace(
        q_sum_lower=put(tree.q_sum_lower, sl),
        q_sum_upper=put(tree.q_sum_upper, su),
        q_sum_util=put(tree.q_sum_util, st),
        q_lower=put(tree.q_lower, jnp.maximum(tree.q_lower[p, a], sl)),
        q_upper=put(tree.q_upper, jnp.minimum(tree.q_upper[p, a], su)),
        q_util=put(tree.q_util, jnp.minimum(tree.q_util[p, a], st)),
    )


def _find_blocker(tree: Tree, node: jax.Array, lam: float) -> jax.Array:
    """DESPOT's FindBlocker: first ancestor b (from node up) with util(b) - count*lam <= default."""

    def cond(c):
        cur, count, found = c
        return (cur >= 0) & (found < 0)

    def body(c):
        cur, count, found = c
        blocked = tree.util_upper[cur] - count * lam <= tree.default_value[cur]
        found = jnp.where(blocked, cur, found)
        nxt = tree.parent[cur]
        return jnp.where(blocked, cur, nxt), count + 1, found

    _, _, found = jax.lax.while_loop(cond, body, (node, jnp.float32(1.0), jnp.int32(-1)))
    return found


def _exploit_blockers(
    params: SearchParams, tree: Tree, node: jax.Array, lam: float, active: jax.Array
) -> Tree:
    """DESPOT's ExploitBlockers (regularisation with lambda > 0): prune dominated subtrees.

    No-op unless `active`; in a lockstep batch the loop runs while any search climbs.
    """

    def cond(c):
        _, cur, go = c
        return _any(params, go)

    def body(c):
        tree, cur, go = c
        blocker = _find_blocker(tree, cur, lam)
        found = (blocker >= 0) & go
        is_root = tree.parent[cur] < 0
        own = is_root | (blocker == cur)
        ids = jnp.arange(tree.capacity)
        p = jnp.maximum(tree.parent[cur], 0)
        a = jnp.maximum(tree.action[cur], 0)
        start = tree.child_start[p, a]
        siblings = (ids >= start) & (ids < start + tree.child_count[p, a])
        target = jnp.where(own, ids == cur, siblings) & found
        dv = tree.default_value
        tree = tree.replace(
            lower=jnp.where(target, dv, tree.lower),
            upper=jnp.where(target, dv, tree.upper),
            util_upper=jnp.where(target, dv, tree.util_upper),
        )
        recompute = found & ~is_root
        tree = jax.lax.cond(
            _any(params, recompute),
            lambda t: _recompute_qsum(t, p, a, lam, recompute),
            lambda t: t,
            tree,
        )
        tree = _backup(tree, cur, found)
        up = tree.parent[cur]  # DESPOT: cur = cur->parent()->parent(), one belief level up
        return tree, jnp.maximum(up, 0), found & (up >= 0)

    tree, _, _ = jax.lax.while_loop(cond, body, (tree, node, active))
    return tree


# --------------------------------------------------------------------------------------
# Expansion


def _tree_step(model: Model, states: State, action: jax.Array, keys: jax.Array, w: jax.Array):
    """Step K scenarios with one action (tree edges use the proposal if there is one).

    Returns (StepOutput [K], new weights f32[K]): weights times p/q, renormalised to the
    parent's total weight (IS-DESPOT); exactly the parent's weights without a proposal.
    """
    step = _step_fn(model)
    out, ratio = jax.vmap(step, in_axes=(0, None, 0))(states, action, keys)
    if model.proposal_step is None:
        return out, w
    w_raw = w * jnp.maximum(ratio.astype(jnp.float32), 0.0)
    total = jnp.sum(w)
    raw_total = jnp.sum(w_raw)
    w_new = jnp.where(raw_total > 0, w_raw * (total / jnp.maximum(raw_total, 1e-30)), 0.0)
    return out, w_new


def node_scenarios(model: Model, params: SearchParams, s: SearchState, node: jax.Array):
    """The K scenarios at belief node `node`, replayed from the root along its path.

    Returns (states pytree [K, ...], weights f32[K] (0 for scenarios not in the node),
    scenario_steps int32[]).
    Scenario k is in the node when, at every edge (a, o) of the path, its step with
    action a gave observation key o and did not terminate.
    """
    return _replay(model, params, s, node, jnp.int32(0), s.root_states, s.root_weights)


def _replay(
    model: Model,
    params: SearchParams,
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
        out, w = _tree_step(model, states, path_a[t], s.keys[:, t], w)
        steps = steps + jnp.sum(w > 0, dtype=jnp.int32)
        keep = (out.obs.astype(jnp.int32) == path_o[t]) & ~out.terminal.astype(bool)
        return out.state, jnp.where(keep, w, 0.0), steps

    return jax.lax.fori_loop(start, depth, replay, (states, w, jnp.int32(0)))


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
        fits = _all(params, ~jnp.any(valid) | (hi - lo < jnp.uint32(1 << obs_bits)))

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


def _group_pairs(params: SearchParams, valid: jax.Array, obs: jax.Array):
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
    fits = _all(params, ~jnp.any(valid) | (hi - lo < jnp.uint32(OBS_BINS)))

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


def compaction_sizes(params: SearchParams) -> tuple[int, ...]:
    """The static scenario counts an expansion compacts into (ascending, the last is K)."""
    return tuple(sorted(_lane_sizes(params.num_scenarios, params.compaction_levels)))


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
    gamma = _discount(model, params)
    member = w > 0
    if size < k:
        # The members, in scenario order, into `size` lanes (the caller checked the count).
        lanes, lane_ok = _compact_indices(member, size)
        states = take_state(states, lanes)
        w = jnp.where(lane_ok, w[lanes], 0.0)
        member = w > 0
    else:
        lanes = jnp.arange(k, dtype=jnp.int32)
    m = a_num * size
    keys_d = keys[lanes, jnp.minimum(depth, params.max_depth - 1)]
    actions = jnp.arange(a_num, dtype=jnp.int32)

    out, w_a = jax.vmap(_tree_step, in_axes=(None, None, 0, None, None))(
        model, states, actions, keys_d, w
    )  # out: [A, size]; w_a: [A, size] weights after the step, renormalised per action node
    reward = out.reward.astype(jnp.float32)
    obs = out.obs.astype(jnp.int32).reshape(m)
    terminal = out.terminal.astype(bool)

    if model.legal_actions is not None:
        legal_k = jax.vmap(model.legal_actions)(states)  # [size, A]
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
    ub = jnp.where(valid, jax.vmap(model.upper_bound)(flat_state), 0.0)

    # Group the (action, obs) pairs into the children: group ids in pair order.
    pair_group, g_action, g_obs, num_groups = _group_pairs(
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
        lb = jnp.where(valid, jax.vmap(model.lower_bound)(flat_state), 0.0)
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
    model: Model, params: SearchParams, keys: jax.Array, ch: _Children, depth: jax.Array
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
        lb, st = _rollout_values(
            model,
            params,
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


def _expand(
    model: Model,
    params: SearchParams,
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
    states, w, replay_steps = _cached_node_scenarios(model, params, s, node)
    member_count = jnp.sum(w > 0, dtype=jnp.int32)
    sizes = compaction_sizes(params)
    branches = [functools.partial(_expand_children, model, params, size) for size in sizes]
    operands = (s.keys, states, w, depth)
    if len(branches) == 1:
        ch = branches[0](*operands)
    else:
        which = jnp.sum(member_count > jnp.asarray(sizes[:-1], jnp.int32), dtype=jnp.int32)
        # A batch takes the widest size any of its searches needs (results do not change).
        ch = jax.lax.switch(_batch_max(params, which), branches, *operands)
    m_full = ch.g_action.shape[0]
    g_lb, roll_steps = ch.g_lb, jnp.int32(0)
    if ch.pair_state is not None:
        # Default-policy rollouts of all valid (action, scenario) pairs together; their
        # lanes are compacted as rollouts end (`_rollout_values`).
        if model.belief_policy is None:
            lb, roll_steps = _rollout_values(
                model,
                params,
                s.keys,
                ch.pair_state,
                ch.pair_obs,
                ch.pair_scenario,
                ch.pair_valid,
                child_depth,
            )
        else:
            lb, roll_steps = _belief_rollouts(model, params, s.keys, ch, child_depth)
        g_lb = jax.ops.segment_sum(ch.pair_weight * lb, ch.pair_group, m_full)
    g_valid = jnp.arange(m_full) < ch.num_groups
    lower, upper, util = _init_bounds(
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
    model: Model, params: SearchParams, s: SearchState, node: jax.Array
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
    return _replay(model, params, s, node, start, states0, w0)


def _with_cache(
    s: SearchState, node: jax.Array, states: State, w: jax.Array, active: jax.Array | bool
) -> SearchState:
    """`s` with the scenario cache set to `node`'s scenarios (kept unless `active`)."""
    cache = (node.astype(jnp.int32), states, w)
    if active is not True:
        cache = _keep_unless(active, cache, (s.cache_node, s.cache_states, s.cache_weights))
    return s.replace(cache_node=cache[0], cache_states=cache[1], cache_weights=cache[2])


def _refresh_cache(
    model: Model, params: SearchParams, s: SearchState, node: jax.Array, active: jax.Array | bool
) -> SearchState:
    """What `_expand` does to `s` when it does not expand: the cache takes `node`'s
    scenarios (a replay from the cache, usually one step)."""
    states, w, _ = _cached_node_scenarios(model, params, s, node)
    return _with_cache(s, node, states, w, active)


# Trials


@struct.dataclass
class _WalkState:
    """The small carry of the read-only tree walk (all scalars)."""

    cur: jax.Array
    in_trial: jax.Array
    pending: jax.Array  # cur is a leaf that needs an expansion
    ending: jax.Array  # the trial ended: back up from backup_at
    backup_at: jax.Array
    check: jax.Array  # lambda > 0: cur needs ExploitBlockers before its visit
    checked: jax.Array
    done: jax.Array
    num_trials: jax.Array
    max_depth: jax.Array


def _walk(
    params: SearchParams, tree: Tree, w: _WalkState, exhausted: jax.Array, trial_limit: jax.Array
) -> _WalkState:
    """Walk the tree (read-only) until some work is due: an expansion, a backup at the end
    of a trial, ExploitBlockers (lambda > 0), or the end of the search.

    One iteration is one node visit of DESPOT's Trial loop: starting a trial at the root,
    the gap test, selection (best upper bound, then best WEU) and the loop condition
    (depth < D and WEU > 0). The loop carries only scalars, so that under `vmap` it does
    not select over the whole tree at every step.
    """
    xi = params.xi
    lam = params.pruning_constant
    d_max = params.max_depth
    width = min(params.num_scenarios, tree.capacity)

    def cond(c):
        return ~(c.done | c.pending | c.ending | c.check)

    def body(c):
        root_gap = gap(tree, _ROOT)
        can_start = (c.num_trials < trial_limit) & (root_gap > 1e-6) & ~exhausted
        start = ~c.in_trial
        cur = jnp.where(start, _ROOT, c.cur)
        in_trial = c.in_trial | (start & can_start)
        done = start & ~can_start
        num_trials = c.num_trials + (start & can_start).astype(jnp.int32)
        visiting = in_trial & ~done
        max_depth = jnp.where(visiting, jnp.maximum(c.max_depth, tree.depth[cur]), c.max_depth)
        checked = c.checked & ~start
        if lam > 0:
            check = visiting & ~checked
            visiting = visiting & ~check
        else:
            check = jnp.bool_(False)
        closed = gap(tree, cur) <= 0
        leaf = ~tree.expanded[cur]
        pending = visiting & ~closed & leaf
        selecting = visiting & ~closed & ~leaf
        # Best upper bound action (first maximum, as DESPOT's strict >).
        a_star = jnp.argmax(tree.q_upper[cur]).astype(jnp.int32)
        start_id = tree.child_start[cur, a_star]
        count = tree.child_count[cur, a_star]
        # The children are contiguous: read them with slices (cheaper than gathers). The
        # A*K slack slots past N keep the slice in range (dynamic_slice would clamp).
        lo = jnp.minimum(start_id, tree.capacity - width)
        sl = lambda x: jax.lax.dynamic_slice(x, (lo,), (width,))  # noqa: E731
        ids = lo + jnp.arange(width, dtype=jnp.int32)
        scores = excess_uncertainty(sl(tree.upper), sl(tree.lower), sl(tree.weight), root_gap, xi)
        in_range = (ids >= start_id) & (ids < start_id + count)
        scores = jnp.where(in_range, scores, -jnp.inf)
        # DESPOT keeps the last child with the maximal WEU (>=), children in obs order.
        child = ids[width - 1 - jnp.argmax(scores[::-1])]
        has_child = count > 0
        moved = selecting & has_child
        nxt = jnp.where(moved, child, cur)
        go_on = (tree.depth[nxt] < d_max) & (weu(tree, nxt, xi) > 0)
        ending = visiting & (closed | (selecting & ~has_child) | (moved & ~go_on))
        max_depth = jnp.where(moved, jnp.maximum(max_depth, tree.depth[nxt]), max_depth)
        return _WalkState(
            cur=nxt,
            in_trial=in_trial,
            pending=pending,
            ending=ending,
            backup_at=jnp.where(moved, nxt, cur),
            check=check,
            checked=jnp.where(moved, False, checked),
            done=done,
            num_trials=num_trials,
            max_depth=max_depth,
        )

    return jax.lax.while_loop(cond, body, w)


def search_continue(
    model: Model, params: SearchParams, s: SearchState, trial_limit: jax.Array | int
) -> SearchState:
    """Run trials until `trial_limit` trials in total have run (or the search ends).

    trial_limit is dynamic (no retrace): a host loop calls this with growing limits to
    spend a wall-clock budget. Each iteration of the loop does one unit of work found by
    the read-only walk: one expansion, or one backup (end of a trial), or ExploitBlockers.
    Unbatched; vmap for batches.
    """
    trial_limit = jnp.asarray(trial_limit, jnp.int32)
    lam = params.pruning_constant
    f = jnp.bool_(False)
    w = _WalkState(
        cur=s.cur,
        in_trial=s.in_trial,
        pending=f,
        ending=f,
        backup_at=s.cur,
        check=f,
        checked=f,
        done=s.exhausted,
        num_trials=s.num_trials,
        max_depth=s.max_depth,
    )
    w = _walk(params, s.tree, w, s.exhausted, trial_limit)
    batched = params.batch_axis is not None

    def busy(w):
        return (w.pending | w.ending | w.check) & ~w.done

    def cond(c):
        return _any(params, busy(c[1]))

    def body(c):
        s, w0 = c
        # In a lockstep batch (params.batch_axis) a search that is not busy idles: every
        # tree write below is masked by `active`, its walk state is kept.
        active = busy(w0) if batched else True
        w = w0
        # 1. The end of a trial: DESPOT's Backup, then walk on (a new trial from the root).
        s = s.replace(tree=_backup(s.tree, w.backup_at, w.ending & w.in_trial & active))
        w = w.replace(
            cur=jnp.where(w.ending, _ROOT, w.cur),
            in_trial=w.in_trial & ~w.ending,
            ending=f,
        )
        w = _walk(params, s.tree, w, s.exhausted, trial_limit)
        # 2. ExploitBlockers before a visit (lambda > 0 only).
        if lam > 0:
            check = w.check & active
            tree = jax.lax.cond(
                _any(params, check),
                lambda t: _exploit_blockers(params, t, w.cur, lam, check),
                lambda t: t,
                s.tree,
            )
            s = s.replace(tree=tree)
            w = w.replace(check=f, checked=w.checked | w.check)
            # Walk on from the checked node (gap test, selection), so that an expansion it
            # needs happens in this iteration and not in the next.
            w = _walk(params, s.tree, w, s.exhausted, trial_limit)
        # 3. One expansion; a capacity stop ends the trial (backed up next iteration) and,
        # since no new trial can start, the search.
        go = w.pending & active
        if lam > 0:
            # Most iterations here are node visits without an expansion: skip its cost.
            s = jax.lax.cond(
                _any(params, go),
                lambda s: _expand(model, params, s, w.cur, go, active),
                lambda s: _refresh_cache(model, params, s, w.cur, active),
                s,
            )
        else:
            s = _expand(model, params, s, w.cur, go, active)
        stop = s.exhausted & w.pending
        w = w.replace(
            pending=f, ending=w.ending | stop, backup_at=jnp.where(stop, w.cur, w.backup_at)
        )
        w = _walk(params, s.tree, w, s.exhausted, trial_limit)
        if batched:
            w = _keep_unless(active, w, w0)
        return s, w

    s, w = jax.lax.while_loop(cond, body, (s, w))
    return s.replace(
        cur=w.cur,
        in_trial=w.in_trial,
        done=w.done,
        num_trials=w.num_trials,
        max_depth=w.max_depth,
    )


def search_output(model: Model, s: SearchState) -> SearchOutput:
    """DESPOT's OptimalAction and the statistics of a search state."""
    tree = s.tree
    q_lower = tree.q_lower[_ROOT]
    a_star = jnp.argmax(q_lower).astype(jnp.int32)
    best = q_lower[a_star]
    expanded = tree.expanded[_ROOT]
    use_default = ~expanded | (tree.default_value[_ROOT] > best)
    default_action = s.root_action
    action = jnp.where(use_default & (default_action >= 0), default_action, a_star)
    return SearchOutput(
        action=action.astype(jnp.int32),
        root_lower=tree.lower[_ROOT],
        root_upper=tree.upper[_ROOT],
        q_lower=q_lower,
        q_upper=tree.q_upper[_ROOT],
        num_trials=s.num_trials,
        num_nodes=tree.num_nodes,
        num_expansions=tree.num_expansions,
        max_depth_reached=s.max_depth,
        capacity_exhausted=s.exhausted,
        scenario_steps=s.scenario_steps,
    )


def search(
    key: jax.Array,
    model: Model,
    params: SearchParams,
    states: State,
    weights: jax.Array,
    root_obs: jax.Array | int = -1,
) -> SearchOutput:
    """One DESPOT search with a budget of `params.num_trials` trials (unbatched, pure).

    key: PRNG key of the scenarios' random streams (same key -> same tree).
    states: pytree with leading axis K, the scenarios' start states; weights: f32[K].
    Use `jax.jit(search, static_argnums=(1, 2))`, and `jax.vmap` over (key, states,
    weights) for a batch of independent beliefs.
    """
    s = search_init(key, model, params, states, weights, root_obs)
    s = search_continue(model, params, s, params.num_trials)
    return search_output(model, s)


def search_with_state(
    key: jax.Array,
    model: Model,
    params: SearchParams,
    states: State,
    weights: jax.Array,
    root_obs: jax.Array | int = -1,
) -> tuple[SearchOutput, SearchState]:
    """Like `search`, also returning the final `SearchState` (tree, random streams) for
    tests and inspection (e.g. `node_scenarios` of any node)."""
    s = search_init(key, model, params, states, weights, root_obs)
    s = search_continue(model, params, s, params.num_trials)
    return search_output(model, s), s


def _map(fn):
    """`fn` over a leading batch axis with `jax.lax.map` (one search after the other)."""
    return lambda *xs: jax.lax.map(lambda x: fn(*x), xs)


def _map_first(fn):
    """Map over the first argument only; the others are shared."""
    return lambda x, *rest: jax.lax.map(lambda xi: fn(xi, *rest), x)


def search_batch(
    keys: jax.Array,
    model: Model,
    params: SearchParams,
    states: State,
    weights: jax.Array,
    root_obs: jax.Array | None = None,
    vectorize: bool = False,
) -> SearchOutput:
    """B independent searches (leading batch axis on keys, states, weights, root_obs).

    vectorize=False runs them one after the other inside one XLA computation
    (`jax.lax.map`); vectorize=True runs them side by side in lockstep (`jax.vmap` with
    `params.batch_axis`, default "search_batch": every operation works on the whole
    batch). Both give the B separate results. Which is faster depends on the hardware
    and on how alike the searches are (docs/despot.md, "Batching").
    """
    if root_obs is None:
        root_obs = jnp.full(weights.shape[:1], -1, jnp.int32)
    if vectorize:
        params = lockstep_params(params)

    def one(k, st, w, ob):
        return search(k, model, params, st, w, ob)

    if vectorize:
        return jax.vmap(one, axis_name=params.batch_axis)(keys, states, weights, root_obs)
    return _map(one)(keys, states, weights, root_obs)


@functools.lru_cache(maxsize=32)
def timed_search_fns(model: Model, params: SearchParams, batched: bool, lockstep: bool = False):
    """Jitted (init, continue, output) for `search_for_time`, cached per (model, params).

    batched: a leading batch axis, searched with `lax.map`, or in lockstep (`vmap` over
    `params.batch_axis`, which must be set) with `lockstep`."""
    init = functools.partial(search_init, model=model, params=params)

    def init_fn(key, states, weights, root_obs):
        return init(key, states=states, weights=weights, root_obs=root_obs)

    def cont_fn(s, limit):
        return search_continue(model, params, s, limit)

    def out_fn(s):
        return search_output(model, s)

    if batched and lockstep:
        vmap = functools.partial(jax.vmap, axis_name=params.batch_axis)
        init_fn, out_fn = vmap(init_fn), vmap(out_fn)
        cont_fn = vmap(cont_fn, in_axes=(0, None))
    elif batched:
        init_fn = _map(init_fn)
        cont_fn = _map_first(cont_fn)
        out_fn = _map(out_fn)
    return jax.jit(init_fn), jax.jit(cont_fn, donate_argnums=(0,)), jax.jit(out_fn)


def search_for_time(
    key: jax.Array,
    model: Model,
    params: SearchParams,
    states: State,
    weights: jax.Array,
    seconds: float,
    root_obs: jax.Array | int = -1,
    chunk: int = 4,
    batched: bool = False,
    lockstep: bool = False,
) -> tuple[SearchOutput, float]:
    """DESPOT's timed search: trials in jitted chunks until `seconds` of wall time are spent.

    As in the C++ DESPOT, a new chunk starts only when the time used so far, extrapolated
    by one more chunk, stays within the budget; `params.num_trials` is ignored (the trial
    budget is the time). Returns (output, wall seconds used). With `batched=True` the inputs
    carry a leading batch axis and the budget is shared: each chunk advances every search
    of the batch (one after the other; side by side with `lockstep`), so the time per
    episode-move is seconds / B.
    Compile time is not counted if the functions were compiled before (call once to warm).
    """
    if seconds <= 0:
        raise ValueError(f"search_for_time: seconds must be > 0, got {seconds}")
    if lockstep:
        params = lockstep_params(params)
    init_fn, cont_fn, out_fn = timed_search_fns(model, params, batched, batched and lockstep)
    root_obs = jnp.asarray(root_obs, jnp.int32)
    if batched and root_obs.ndim == 0:
        root_obs = jnp.full(jnp.shape(weights)[:1], root_obs)
    start = time.perf_counter()
    s = init_fn(key, states, weights, root_obs)
    jax.block_until_ready(s.tree.lower)
    limit = 0
    chunks = 0
    while True:
        used = time.perf_counter() - start
        # At least one chunk always runs (DESPOT's do-while runs at least one trial).
        if chunks > 0 and used * (chunks + 1.0) / chunks >= seconds:
            break
        limit += chunk
        s = cont_fn(s, jnp.int32(limit))
        # Host numpy checks: a jnp call here would dispatch small XLA computations per chunk.
        done, trials = jax.device_get((s.done, s.num_trials))
        chunks += 1
        if bool(np.all(done)) and bool(np.all(np.asarray(trials) < limit)):
            break
    out = out_fn(s)
    jax.block_until_ready(out.action)
    return out, time.perf_counter() - start
