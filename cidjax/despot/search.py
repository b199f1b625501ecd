"""IS-DESPOT search as one XLA computation (unbatched; vmap it for a batch of beliefs).

DESPOT (Ye, Somani, Hsu, Lee, JAIR 2017) with importance sampling (Luo, Bai, Hsu, Lee, IJRR
2019). One search builds a sparse belief tree over K scenarios: trials descend from the root
by the best upper bound (action) and the weighted excess uncertainty WEU (observation
branch), expand leaves, and back the bounds up; the answer is the action with the best
lower bound.

How it maps onto arrays, and where each part lives:

- `search.py` (this module): the search is a state machine in `jax.lax.while_loop`: every
  iteration of the outer loop performs exactly one expansion; between expansions a cheap
  inner loop (`walk.py`) walks the tree (selection, trial ends, new trials). Under `vmap`
  the costly expansion therefore runs once per iteration for the whole batch instead of
  once per descent step (`lockstep.py`: the batch-wide control-flow agreements).
- `expansion.py`: an expansion gathers the leaf's member scenarios into the smallest static
  lane count that holds them (`compaction_sizes`: K, K/2, K/4, K/8), steps all (action,
  scenario) pairs at once, groups them by (action, observation key) (`grouping.py`: bit
  masks and population counts for small key spans, else one sort), and creates all
  children at once (contiguous ids). Lower bounds come from default-policy rollouts of
  all valid pairs together (`rollout.py`: live rollouts compacted as others end), upper
  bounds from the model's per-state bound. A node's scenarios are replayed along its
  path, from the cached scenarios of the last expanded node when that is its parent (the
  usual case within a trial), else from the root.
- `backup.py`: backups are incremental: an action node keeps `reward + sum of children
  bounds` and adds the change of the one child that changed, so a backup costs
  O(depth * A); ExploitBlockers (lambda > 0) prunes dominated subtrees.
- Capacity: if the children of an expansion do not fit in the N node slots, nothing is
  written, `capacity_exhausted` is set and the search stops.
"""

from __future__ import annotations

import dataclasses
import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from cidjax.despot import base
from cidjax.despot.backup import backup, exploit_blockers
from cidjax.despot.base import Model, Params, SearchOutput, SearchParams, State
from cidjax.despot.expansion import expand, init_bounds, refresh_cache
from cidjax.despot.lockstep import any_search, keep_unless, lockstep_params
from cidjax.despot.rollout import policy_random, rollout_values
from cidjax.despot.search_state import SearchState
from cidjax.despot.tree import Tree, empty_tree, take_state
from cidjax.despot.walk import WalkState, walk

_ROOT = Tree.ROOT_INDEX


def check_model(model: Model, model_params: Params, state: State, key: jax.Array) -> None:
    """Trace-time checks of every model callback on one scenario state.

    Raises ValueError naming the callback and the field whose shape or dtype is wrong.
    """
    action = jnp.int32(0)
    mp = model_params
    out = jax.eval_shape(model.step, mp, state, action, key)
    base.check_step_output(out, state, f"{model.name}: step")
    if model.proposal_step is not None:
        res = jax.eval_shape(model.proposal_step, mp, state, action, key)
        if not (isinstance(res, tuple) and len(res) == 2):
            raise ValueError(f"{model.name}: proposal_step must return (StepOutput, ratio)")
        base.check_step_output(res[0], state, f"{model.name}: proposal_step")
        base.check_scalar(res[1], jnp.floating, f"{model.name}: proposal_step ratio")
    ub = jax.eval_shape(model.upper_bound, mp, state)
    base.check_scalar(ub, jnp.floating, f"{model.name}: upper_bound")
    if model.lower_bound is not None:
        lb = jax.eval_shape(model.lower_bound, mp, state)
        base.check_scalar(lb, jnp.floating, f"{model.name}: lower_bound")
    if model.leaf_value is not None:
        lv = jax.eval_shape(model.leaf_value, mp, state)
        base.check_scalar(lv, jnp.floating, f"{model.name}: leaf_value")
    if model.default_policy is not None:
        act = jax.eval_shape(model.default_policy, mp, state, jnp.int32(0), key)
        base.check_scalar(act, jnp.integer, f"{model.name}: default_policy")
    belief_policy = model.belief_policy
    if belief_policy is not None:
        pair = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), state)
        obs2 = jnp.zeros((2,), jnp.int32)
        acts = jax.eval_shape(
            lambda p, st: belief_policy(
                p, st, jnp.ones((2,), jnp.float32), jnp.array([0, 1], jnp.int32), obs2, 3
            ),
            mp,
            pair,
        )
        base.check_array(acts, (2,), jnp.integer, f"{model.name}: belief_policy")
    if model.legal_actions is not None:
        legal = jax.eval_shape(model.legal_actions, mp, state)
        base.check_array(legal, (model.num_actions,), jnp.bool_, f"{model.name}: legal_actions")


def search_init(
    key: jax.Array,
    model: Model,
    params: SearchParams,
    model_params: Params,
    states: State,
    weights: jax.Array,
    root_obs: jax.Array | int = -1,
) -> SearchState:
    """Set up a search over K given scenarios (unbatched): root bounds, keys, empty tree.

    key: PRNG key of the scenarios' random streams (typed or raw). model_params: the
    model's parameters (`Params`), passed to every model call. states: pytree with leading axis K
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
    key = base.raw_key(key)
    if model.num_random is None:
        keys = base.scenario_keys(key, k, params.max_depth)
    else:
        keys = base.scenario_randoms(key, k, params.max_depth, model.num_random)
    check_model(model, model_params, take_state(states, 0), keys[0, 0])

    a = model.num_actions
    n = params.num_nodes
    w = jnp.maximum(weights.astype(jnp.float32), 0.0)
    w = w / jnp.maximum(jnp.sum(w), 1e-30)
    root_obs = jnp.asarray(root_obs, jnp.int32)

    root_set = jnp.zeros((k,), jnp.int32)  # belief_policy: the root's scenarios, one set
    lb, steps = rollout_values(
        model,
        params,
        model_params,
        keys,
        states,
        jnp.full((k,), root_obs),
        jnp.arange(k, dtype=jnp.int32),
        w > 0,
        jnp.int32(0),
        weight=w,
        sets=root_set,
    )
    ub = jax.vmap(model.upper_bound, in_axes=(None, 0))(model_params, states)
    ub = jnp.where(w > 0, ub, 0.0)
    lower, upper, util = init_bounds(model, params, jnp.sum(w * lb), jnp.sum(w * ub), jnp.int32(0))
    # A*K slack slots: one expansion's window always fits.
    tree = empty_tree(n, a, params.max_depth, slack=a * k)
    tree = dataclasses.replace(
        tree,
        weight=tree.weight.at[_ROOT].set(1.0),
        lower=tree.lower.at[_ROOT].set(lower),
        upper=tree.upper.at[_ROOT].set(upper),
        util_upper=tree.util_upper.at[_ROOT].set(util),
        default_value=tree.default_value.at[_ROOT].set(lower),
        obs=tree.obs.at[_ROOT].set(root_obs),
        num_nodes=jnp.int32(1),
    )
    if model.belief_policy is not None:
        root_action = model.belief_policy(
            model_params, states, w, root_set, jnp.full((k,), root_obs), 1
        )
        root_action = root_action[jnp.argmax(w)].astype(jnp.int32)
    elif model.default_policy is not None:
        best = jnp.argmax(w)
        root_action = model.default_policy(
            model_params, take_state(states, best), root_obs, policy_random(model, keys[best, 0])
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


def search_continue(
    model: Model,
    params: SearchParams,
    model_params: Params,
    s: SearchState,
    trial_limit: jax.Array | int,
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
    w = WalkState(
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
    w = walk(params, s.tree, w, s.exhausted, trial_limit)
    batched = params.batch_axis is not None

    def busy(w):
        return (w.pending | w.ending | w.check) & ~w.done

    def cond(c):
        return any_search(params, busy(c[1]))

    def body(c):
        s, w0 = c
        # In a lockstep batch (params.batch_axis) a search that is not busy idles: every
        # tree write below is masked by `active`, its walk state is kept.
        active = busy(w0) if batched else True
        w = w0
        # 1. The end of a trial: DESPOT's Backup, then walk on (a new trial from the root).
        s = s.replace(tree=backup(s.tree, w.backup_at, w.ending & w.in_trial & active))
        w = w.replace(
            cur=jnp.where(w.ending, _ROOT, w.cur),
            in_trial=w.in_trial & ~w.ending,
            ending=f,
        )
        w = walk(params, s.tree, w, s.exhausted, trial_limit)
        # 2. ExploitBlockers before a visit (lambda > 0 only).
        if lam > 0:
            check = w.check & active
            tree = jax.lax.cond(
                any_search(params, check),
                lambda t: exploit_blockers(params, t, w.cur, lam, check),
                lambda t: t,
                s.tree,
            )
            s = s.replace(tree=tree)
            w = w.replace(check=f, checked=w.checked | w.check)
            # Walk on from the checked node (gap test, selection), so that an expansion it
            # needs happens in this iteration and not in the next.
            w = walk(params, s.tree, w, s.exhausted, trial_limit)
        # 3. One expansion; a capacity stop ends the trial (backed up next iteration) and,
        # since no new trial can start, the search.
        go = w.pending & active
        if lam > 0:
            # Most iterations here are node visits without an expansion: skip its cost.
            s = jax.lax.cond(
                any_search(params, go),
                lambda s: expand(model, params, model_params, s, w.cur, go, active),
                lambda s: refresh_cache(model, params, model_params, s, w.cur, active),
                s,
            )
        else:
            s = expand(model, params, model_params, s, w.cur, go, active)
        stop = s.exhausted & w.pending
        w = w.replace(
            pending=f, ending=w.ending | stop, backup_at=jnp.where(stop, w.cur, w.backup_at)
        )
        w = walk(params, s.tree, w, s.exhausted, trial_limit)
        if batched:
            w = keep_unless(active, w, w0)
        return s, w

    s, w = jax.lax.while_loop(cond, body, (s, w))
    return dataclasses.replace(
        s,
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
        root_default=tree.default_value[_ROOT],
        q_lower=q_lower,
        q_upper=tree.q_upper[_ROOT],
        num_trials=s.num_trials,
        num_nodes=tree.num_nodes,
        num_expansions=tree.num_expansions,
        max_depth_reached=s.max_depth,
        capacity_exhausted=s.exhausted,
        scenario_steps=s.scenario_steps,
    )


def search_with_state(
    key: jax.Array,
    model: Model,
    params: SearchParams,
    model_params: Params,
    states: State,
    weights: jax.Array,
    root_obs: jax.Array | int = -1,
) -> tuple[SearchOutput, SearchState]:
    """One DESPOT search with a budget of `params.num_trials` trials (unbatched, pure), and
    its final `SearchState` (tree, random streams) for inspection (e.g. `node_scenarios`).

    key: PRNG key of the scenarios' random streams (typed or raw; same key -> same tree).
    model_params: the model's parameters (`Params`, traced). states: pytree with leading
    axis K, the scenarios' start states; weights: f32[K]; root_obs: int32[] the last
    real observation.
    """
    s = search_init(key, model, params, model_params, states, weights, root_obs)
    s = search_continue(model, params, model_params, s, params.num_trials)
    return search_output(model, s), s


def search(
    key: jax.Array,
    model: Model,
    params: SearchParams,
    model_params: Params,
    states: State,
    weights: jax.Array,
    root_obs: jax.Array | int = -1,
) -> SearchOutput:
    """`search_with_state(...)[0]`: one search's `SearchOutput`.

    Use `jax.jit(search, static_argnums=(1, 2))`, and `jax.vmap` over (key, model_params,
    states, weights) for a batch of independent beliefs.
    """
    return search_with_state(key, model, params, model_params, states, weights, root_obs)[0]


def _map(fn, shared: tuple = ()):
    """`fn(*shared, *x)` over a leading batch axis of the `xs` with `jax.lax.map` (one
    search after the other); the `shared` arguments are the same for every entry."""
    return lambda *xs: jax.lax.map(lambda x: fn(*shared, *x), xs)


def search_batch(
    keys: jax.Array,
    model: Model,
    params: SearchParams,
    model_params: Params,
    states: State,
    weights: jax.Array,
    root_obs: jax.Array | None = None,
    vectorize: bool = False,
    batched_params: bool = False,
) -> SearchOutput:
    """B independent searches (leading batch axis on keys, states, weights, root_obs).

    keys: B typed keys or raw `uint32[B, 2]`. model_params: shared by the B searches, or
    with a leading batch axis B when `batched_params`.
    vectorize=False runs them one after the other inside one XLA computation
    (`jax.lax.map`); vectorize=True runs them side by side in lockstep (`jax.vmap` with
    `params.batch_axis`, default "search_batch": every operation works on the whole
    batch). Both give the B separate results. Which is faster depends on the hardware
    and on how alike the searches are (docs/despot.md, "Batching").
    """
    keys = base.raw_key(keys)
    if root_obs is None:
        root_obs = jnp.full(weights.shape[:1], -1, jnp.int32)
    if vectorize:
        params = lockstep_params(params)

    def one(mp, k, st, w, ob):
        return search(k, model, params, mp, st, w, ob)

    if vectorize:
        axes = (0 if batched_params else None, 0, 0, 0, 0)
        return jax.vmap(one, in_axes=axes, axis_name=params.batch_axis)(
            model_params, keys, states, weights, root_obs
        )
    if batched_params:
        return _map(one)(model_params, keys, states, weights, root_obs)
    return _map(one, (model_params,))(keys, states, weights, root_obs)


@functools.lru_cache(maxsize=32)
def timed_search_fns(model: Model, params: SearchParams, batched: bool, lockstep: bool = False):
    """Jitted (init, continue, output) for `search_for_time`, cached per (model, params):
    `init(key, model_params, states, weights, root_obs)`, `continue(s, model_params,
    limit)`, `output(s)`.

    batched: a leading batch axis (not on model_params, which the batch shares), searched
    with `lax.map`, or in lockstep (`vmap` over `params.batch_axis`, which must be set)
    with `lockstep`."""

    def init_fn(key, model_params, states, weights, root_obs):
        return search_init(key, model, params, model_params, states, weights, root_obs)

    def cont_fn(s, model_params, limit):
        return search_continue(model, params, model_params, s, limit)

    def out_fn(s):
        return search_output(model, s)

    if batched and lockstep:
        vmap = functools.partial(jax.vmap, axis_name=params.batch_axis)
        init_fn = vmap(init_fn, in_axes=(0, None, 0, 0, 0))
        out_fn = vmap(out_fn)
        cont_fn = vmap(cont_fn, in_axes=(0, None, None))
    elif batched:
        init_one, cont_one = init_fn, cont_fn

        def init_fn(key, model_params, states, weights, root_obs):
            one = lambda *x: init_one(x[0], model_params, *x[1:])  # noqa: E731
            return _map(one)(key, states, weights, root_obs)

        def cont_fn(s, model_params, limit):
            return jax.lax.map(lambda si: cont_one(si, model_params, limit), s)

        out_fn = _map(out_fn)
    return jax.jit(init_fn), jax.jit(cont_fn, donate_argnums=(0,)), jax.jit(out_fn)


def search_for_time(
    key: jax.Array,
    model: Model,
    params: SearchParams,
    model_params: Params,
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
    episode-move is seconds / B (`model_params` is then shared by the batch).
    Compile time is not counted if the functions were compiled before (call once to warm).
    """
    if seconds <= 0:
        raise ValueError(f"search_for_time: seconds must be > 0, got {seconds}")
    if lockstep:
        params = lockstep_params(params)
    init_fn, cont_fn, out_fn = timed_search_fns(model, params, batched, batched and lockstep)
    key = base.raw_key(key)
    root_obs = jnp.asarray(root_obs, jnp.int32)
    if batched and root_obs.ndim == 0:
        root_obs = jnp.full(jnp.shape(weights)[:1], root_obs)
    start = time.perf_counter()
    s = init_fn(key, model_params, states, weights, root_obs)
    jax.block_until_ready(s.tree.lower)
    limit = 0
    chunks = 0
    while True:
        used = time.perf_counter() - start
        # At least one chunk always runs (DESPOT's do-while runs at least one trial).
        if chunks > 0 and used * (chunks + 1.0) / chunks >= seconds:
            break
        limit += chunk
        s = cont_fn(s, model_params, jnp.int32(limit))
        # Host numpy checks: a jnp call here would dispatch small XLA computations per chunk.
        done, trials = jax.device_get((s.done, s.num_trials))
        chunks += 1
        if bool(np.all(done)) and bool(np.all(np.asarray(trials) < limit)):
            break
    out = out_fn(s)
    jax.block_until_ready(out.action)
    return out, time.perf_counter() - start
