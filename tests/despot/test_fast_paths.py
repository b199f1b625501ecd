"""The search's fast paths give the same results as the plain computations they replace.

Scenario compaction (an expansion gathers its node's scenarios into fewer lanes), rollout
compaction, grouping by binning instead of a sort, the scenario cache of the last
expanded node, and the lookup tables of RockSample and Tag.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cidjax.despot import SearchParams, sample_scenarios, search_with_state
from cidjax.despot.expansion import compaction_sizes
from cidjax.despot.grouping import group_pairs
from cidjax.despot.problems.rocksample import rocksample
from cidjax.despot.problems.tag import (
    EAST,
    NORTH,
    SOUTH,
    TAG,
    WEST,
    _tag_instance,
    tag_model,
)
from cidjax.despot.problems.tiger import tiger, tiger_model
from cidjax.despot.rollout import rollout_values

SEARCH = jax.jit(search_with_state, static_argnums=(1, 2))


def _reference_groups(valid, act, obs):
    keys = sorted({(int(a), int(o)) for v, a, o in zip(valid, act, obs, strict=True) if v})
    gid = {key: i for i, key in enumerate(keys)}
    groups = [
        gid[(int(a), int(o))] if v else len(valid) for v, a, o in zip(valid, act, obs, strict=True)
    ]
    return groups, keys


@pytest.mark.parametrize("span", [1, 3, 31, 33, 64, 65, 1000, 2**32])
def test_group_pairs_binned_and_sorted_agree_with_a_reference(span):
    rng = np.random.default_rng(span % 1000)
    a_num, k = 5, 40
    m = a_num * k
    if span < 2**32:
        base = int(rng.integers(-(2**31), 2**31 - span))
        obs = (base + rng.integers(0, span, m)).astype(np.int32)
    else:
        obs = rng.integers(-(2**31), 2**31, m).astype(np.int32)
    act = np.repeat(np.arange(a_num), k).astype(np.int32)
    valid = rng.random(m) < 0.7
    fn = jax.jit(functools.partial(group_pairs, SearchParams()))
    group, g_act, g_obs, num = fn(
        jnp.asarray(valid).reshape(a_num, k), jnp.asarray(obs).reshape(a_num, k)
    )
    _assert_groups(group, g_act, g_obs, num, _reference_groups(valid, act, obs))


def _assert_groups(group, g_act, g_obs, num, reference):
    groups, keys = reference
    assert np.asarray(group).tolist() == groups
    assert int(num) == len(keys)
    g_act, g_obs = np.asarray(g_act)[: len(keys)], np.asarray(g_obs)[: len(keys)]
    assert [(int(a), int(o)) for a, o in zip(g_act, g_obs, strict=True)] == keys


def test_group_pairs_in_a_lockstep_batch_with_mixed_key_spans():
    """A lockstep batch (batch_axis) takes the sort for all when one search's keys span
    too many values for the bit masks; every search still gets its own groups."""
    rng = np.random.default_rng(7)
    a_num, k = 4, 16
    m = a_num * k
    act = np.repeat(np.arange(a_num), k).astype(np.int32)
    obs = np.stack([rng.integers(0, 3, m), rng.integers(-(2**31), 2**31, m)]).astype(np.int32)
    valid = rng.random((2, m)) < 0.7
    params = SearchParams(batch_axis="b")
    fn = jax.jit(jax.vmap(functools.partial(group_pairs, params), axis_name="b"))
    out = fn(jnp.asarray(valid).reshape(2, a_num, k), jnp.asarray(obs).reshape(2, a_num, k))
    for i in range(2):
        _assert_groups(*(x[i] for x in out), _reference_groups(valid[i], act, obs[i]))


def test_compaction_sizes():
    assert compaction_sizes(SearchParams(num_scenarios=500)) == (64, 128, 256, 500)
    assert compaction_sizes(SearchParams(num_scenarios=500, compaction_levels=1)) == (500,)
    assert compaction_sizes(SearchParams(num_scenarios=10)) == (8, 10)
    with pytest.raises(ValueError, match="compaction_levels"):
        SearchParams(compaction_levels=0)
    with pytest.raises(ValueError, match="rollout_compaction_levels"):
        SearchParams(rollout_compaction_levels=0)


def _same_tree(a, b):
    for field in ("parent", "action", "obs", "depth", "expanded", "child_start", "child_count"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    for field in ("weight", "lower", "upper", "util_upper", "q_lower", "q_upper", "q_reward"):
        np.testing.assert_allclose(
            getattr(a, field), getattr(b, field), rtol=1e-5, atol=1e-5, err_msg=field
        )


def test_scenario_compaction_gives_the_same_tree():
    # Tiger: listening splits the scenarios, so deeper nodes use the small lane counts.
    k = 32
    params = SearchParams(num_scenarios=k, max_depth=12, num_nodes=256, num_trials=25)
    belief = tiger().initial_belief(jnp.int32(0))
    states, weights = sample_scenarios(jax.random.PRNGKey(0), belief, k)
    trees = []
    for levels in (1, 4):
        p = dataclasses.replace(params, compaction_levels=levels)
        out, state = SEARCH(jax.random.PRNGKey(1), tiger_model(), p, None, states, weights)
        trees.append((out, jax.device_get(state.tree)))
    (out1, tree1), (out4, tree4) = trees
    assert int(out1.num_nodes) == int(out4.num_nodes) and int(out1.action) == int(out4.action)
    assert int(out1.scenario_steps) == int(out4.scenario_steps)
    _same_tree(tree1, tree4)
    # Some expanded node really had few scenarios (the compacted lanes were used).
    n = int(tree4.num_nodes)
    assert np.min(tree4.weight[:n][tree4.expanded[:n]]) * k <= 8


@pytest.mark.parametrize("default", ["shr", "mode-mdp"])
def test_rollout_compaction_gives_the_same_values(default):
    # Per-scenario (SHR) and belief-level (MODE-MDP, sets of entries) rollouts.
    model = tag_model(default)
    k, m = 64, 256
    params = SearchParams(num_scenarios=k, max_depth=40, max_policy_sim_len=40)
    keys = jax.random.PRNGKey(3)
    randoms = jax.random.uniform(keys, (k, params.max_depth, model.num_random))
    cells = jax.random.randint(jax.random.PRNGKey(4), (m, 2), 0, 29, dtype=jnp.int32)
    states = jnp.concatenate([cells, jnp.full((m, 1), -1, jnp.int32)], axis=1)
    scenario = jnp.arange(m, dtype=jnp.int32) % k
    active = jnp.arange(m) % 5 != 0
    obs = jnp.where(cells[:, 0] == cells[:, 1], 29, cells[:, 0]).astype(jnp.int32)
    weight = jnp.where(active, 1.0 / m, 0.0)
    sets = jnp.arange(m, dtype=jnp.int32) % 3
    results = []
    # compaction_levels 1 and 4; rollout_compaction_levels 7 (down to 8 lanes) overrides.
    for levels, rollout_levels in ((1, None), (4, None), (1, 7)):
        p = dataclasses.replace(
            params, compaction_levels=levels, rollout_compaction_levels=rollout_levels
        )
        fn = jax.jit(
            lambda st, p=p: rollout_values(
                model, p, None, randoms, st, obs, scenario, active, jnp.int32(2), weight, sets, 3
            )
        )
        results.append(fn(states))
    (v1, s1), (v4, s4), (v7, s7) = results
    assert int(s1) == int(s4) == int(s7) > 0
    np.testing.assert_allclose(np.asarray(v4), np.asarray(v1), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(v7), np.asarray(v1), rtol=1e-5, atol=1e-5)
    assert np.all(np.asarray(v1)[~np.asarray(active)] == 0.0)


def test_rocksample_upper_bound_table_is_the_direct_bound():
    problem = rocksample(7, 8)
    rs_states = jnp.arange(49 << 8, dtype=jnp.int32)
    table = jax.vmap(problem.model.upper_bound, in_axes=(None, 0))(None, rs_states)
    model_obj = problem.model.upper_bound.__wrapped__.__self__
    direct = jax.vmap(model_obj.upper_bound_direct)(rs_states)
    np.testing.assert_allclose(np.asarray(table), np.asarray(direct), rtol=1e-6)


def test_tag_tables_match_the_definition():
    t = _tag_instance()
    n = 200_000
    k1, k2, k3, k4, k5 = jax.random.split(jax.random.PRNGKey(0), 5)
    rob = jax.random.randint(k1, (n,), 0, t.num_cells)
    opp = jax.random.randint(k2, (n,), 0, t.num_cells)
    u = jax.random.randint(k3, (n,), 0, 1 << 24).astype(jnp.float32) / (1 << 24)
    # Include the exact cumulative probabilities (the boundaries).
    levels = jnp.asarray(np.unique(np.asarray(t.opp_cdf)), jnp.float32)
    u = u.at[: 4 * levels.shape[0]].set(jnp.tile(levels, 4))
    last = jax.random.randint(k4, (n,), -1, 5)
    random = jnp.stack([u, jax.random.uniform(k5, (n,))], axis=1)
    states = jnp.stack([rob, opp, last], axis=1).astype(jnp.int32)

    def opponent(s, r):
        cdf = t.opp_cdf[s[0], s[1]]
        return t.opp_next[s[0], s[1], jnp.minimum(jnp.sum(cdf < r[0]), 4)]

    def policy(s, last_obs, r):
        opposite = jnp.array([SOUTH, WEST, NORTH, EAST, -1], jnp.int32)[jnp.clip(s[2], 0, 4)]
        ok = t.inside[s[0]] & (jnp.arange(4) != opposite)
        ok = jnp.where(jnp.any(ok), ok, t.inside[s[0]])
        rank = jnp.floor(r[1] * jnp.sum(ok)).astype(jnp.int32)
        move = jnp.argmax(jnp.cumsum(ok) > rank).astype(jnp.int32)
        return jnp.where(last_obs == t.num_cells, TAG, move)

    fast = jax.jit(jax.vmap(lambda s, r: t.step(s, jnp.int32(0), r).state[1]))(states, random)
    slow = jax.jit(jax.vmap(opponent))(states, random)
    np.testing.assert_array_equal(np.asarray(fast), np.asarray(slow))
    last_obs = jnp.where(jax.random.bernoulli(k1, 0.2, (n,)), t.num_cells, 3)
    fast = jax.jit(jax.vmap(t.default_policy))(states, last_obs, random)
    slow = jax.jit(jax.vmap(policy))(states, last_obs, random)
    np.testing.assert_array_equal(np.asarray(fast), np.asarray(slow))


@pytest.mark.parametrize(("n", "k"), [(7, 8), (15, 15)])
def test_rocksample_step_tables_are_the_definition(n, k):
    rs = rocksample(n, k).model.step.__wrapped__.__self__
    count = 50_000
    keys = jax.random.split(jax.random.PRNGKey(n), 3)
    states = jax.random.randint(keys[0], (count,), 0, n * n << k, dtype=jnp.int32)
    actions = jax.random.randint(keys[1], (count,), 0, 5 + k, dtype=jnp.int32)
    randoms = jax.random.uniform(keys[2], (count, 1))
    fast = jax.jit(jax.vmap(rs.step))(states, actions, randoms)
    direct = jax.jit(jax.vmap(rs.step_direct))(states, actions, randoms)
    for field in ("state", "reward", "obs", "terminal"):
        np.testing.assert_array_equal(getattr(fast, field), getattr(direct, field), field)
