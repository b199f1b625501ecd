"""Default-policy rollouts: the lower bounds of new belief nodes (DESPOT's
DefaultPolicy::Value), vectorised over scenarios, with live rollouts compacted into fewer
lanes as others end.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from cidjax.despot.base import Model, Params, SearchParams, State, search_discount
from cidjax.despot.lockstep import any_search
from cidjax.despot.tree import take_state

_POLICY_KEY_SALT = 0x0D5EED


def compact_indices(mask: jax.Array, size: int) -> tuple[jax.Array, jax.Array]:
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


def policy_random(model: Model, step_random: jax.Array) -> jax.Array:
    """The default policy's randomness at a (scenario, depth): a key derived from the step's
    key, or the same uniform vector (with `num_random`). Works batched or unbatched."""
    if model.num_random is not None:
        return step_random
    fold = lambda k: jax.random.fold_in(k, _POLICY_KEY_SALT)  # noqa: E731
    if step_random.ndim > 1:
        return jax.vmap(fold)(step_random)
    return fold(step_random)


def lane_sizes(total: int, levels: int) -> tuple[int, ...]:
    """Static lane counts total, total/2, total/4, ... (multiples of 8, at least 8; at most
    `levels` of them), descending: the widths a compacting loop steps through."""
    sizes = [total]
    for j in range(1, levels):
        size = math.ceil(math.ceil(total / (1 << j)) / 8) * 8
        if size < 8 or size >= sizes[-1]:
            break
        sizes.append(size)
    return tuple(sizes)


def rollout_values(
    model: Model,
    params: SearchParams,
    model_params: Params,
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
    model_params: the model's parameters, passed to every model call.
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
        values = jax.vmap(model.lower_bound, in_axes=(None, 0))(model_params, states)
        return jnp.where(active, values, 0.0).astype(jnp.float32), jnp.int32(0)
    gamma = search_discount(model, params)
    stop = jnp.minimum(params.max_depth, start_depth + params.max_policy_sim_len)
    m = last_obs.shape[0]
    levels = params.rollout_compaction_levels
    widths = lane_sizes(m, params.compaction_levels if levels is None else levels)

    belief = model.belief_policy is not None

    def body(c):
        t, s, obs, alive, value, disc, steps, scen, extra = c
        step_keys = keys[scen, t]
        if belief:
            wgt, own = extra
            act = model.belief_policy(
                model_params, s, jnp.where(alive, wgt, 0.0), own, obs, num_sets
            )
            act = act.astype(jnp.int32)
        else:
            policy_keys = policy_random(model, step_keys)
            act = jax.vmap(model.default_policy, in_axes=(None, 0, 0, 0))(
                model_params, s, obs, policy_keys
            ).astype(jnp.int32)
        out = jax.vmap(model.step, in_axes=(None, 0, 0, 0))(model_params, s, act, step_keys)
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
            # Only when some rollout of this width was cut: usually all are cut together
            # in the first width, and the narrower widths hold padding only.
            cut = alive & ended
            leaf = jax.lax.cond(
                any_search(params, jnp.any(cut)),
                lambda s: jax.vmap(model.leaf_value, in_axes=(None, 0))(model_params, s),
                lambda s, width=cut.shape: jnp.zeros(width, jnp.float32),
                s,
            )
            value = value + jnp.where(cut, disc * leaf, 0.0)
        total = total.at[lanes].add(value)
        if i + 1 == len(widths):
            break
        # At most `nxt` rollouts are still running: gather them into `nxt` lanes.
        alive = alive & ~ended
        pick, live = compact_indices(alive, nxt)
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
