"""Belief-level default policies (`Model.belief_policy`): the rollouts over particle sets,
the generic `mode_state_policy` and Tag's MODE-MDP lower bound (DESPOT's default for Tag).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from despot_reference import despot_mode, tag_mode_mdp_simulate

from cidjax.despot import (
    Model,
    SearchParams,
    mode_state_policy,
    node_scenarios,
    sample_scenarios,
    search_with_state,
)
from cidjax.despot.problems.tag import DISCOUNT, TAG, _tag_instance, tag, tag_model

SEARCH = jax.jit(search_with_state, static_argnums=(1, 2))
NODE_SCENARIOS = jax.jit(node_scenarios, static_argnums=(0, 1))
NC = 29


def _tag_scenarios(k: int, seed: int):
    problem = tag()
    belief = problem.initial_belief(problem.sample_state(jax.random.PRNGKey(seed)))
    return sample_scenarios(jax.random.PRNGKey(seed + 1), belief, k)


def _same_tree(a, b):
    for field in ("parent", "action", "obs", "depth", "expanded", "child_start", "child_count"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    for field in ("weight", "lower", "upper", "default_value", "q_lower", "q_upper"):
        np.testing.assert_allclose(
            getattr(a, field), getattr(b, field), rtol=1e-5, atol=1e-5, err_msg=field
        )


def test_belief_rollouts_equal_per_scenario_rollouts_of_the_same_policy():
    # A policy of the robot cell and the last observation only is the same policy whether
    # given per scenario or per set: the trees must be identical, for any chunk size.
    table = jnp.asarray(np.random.default_rng(0).integers(0, 4, NC), jnp.int32)

    def per_obs(rob, last_obs):
        return jnp.where(last_obs == NC, TAG, table[rob]).astype(jnp.int32)

    base = tag_model("shr")
    scenario_model = dataclasses.replace(
        base, default_policy=lambda p, s, obs, r: per_obs(s[0], obs), name="tag-table"
    )
    belief_model = dataclasses.replace(
        base,
        default_policy=None,
        belief_policy=lambda p, st, w, sets, obs, n: per_obs(st[:, 0], obs),
        name="tag-table-belief",
    )
    k = 64
    states, weights = _tag_scenarios(k, 0)
    params = SearchParams(num_scenarios=k, max_depth=30, num_nodes=1024, num_trials=12)
    out_s, s_s = SEARCH(jax.random.PRNGKey(2), scenario_model, params, None, states, weights)
    tree_s = jax.device_get(s_s.tree)
    assert int(out_s.num_expansions) > 5
    for sets in (1, 3, 16):
        p = dataclasses.replace(params, belief_policy_sets=sets)
        out_b, s_b = SEARCH(jax.random.PRNGKey(2), belief_model, p, None, states, weights)
        assert int(out_b.scenario_steps) == int(out_s.scenario_steps)
        assert int(out_b.action) == int(out_s.action)
        _same_tree(tree_s, jax.device_get(s_b.tree))


def test_mode_state_policy_is_despots_mode():
    rng = np.random.default_rng(1)
    m, num_sets, num_indices = 300, 7, 11  # weights k/8: sums exact, ties as in DESPOT
    idx = rng.integers(0, num_indices, m).astype(np.int32)
    weights = np.where(rng.random(m) < 0.8, rng.integers(1, 4, m) / 8.0, 0.0).astype(np.float32)
    sets = rng.integers(-1, num_sets + 1, m).astype(np.int32)  # -1, num_sets: in no set
    states = np.stack([idx, np.arange(m)], axis=1).astype(np.int32)
    # The action reveals which entry was the mode: its position.
    policy = mode_state_policy(lambda p, s: s[0], num_indices, lambda p, s: s[1])
    acts = np.asarray(
        jax.jit(policy, static_argnums=5)(
            None,
            jnp.asarray(states),
            jnp.asarray(weights),
            jnp.asarray(sets),
            jnp.zeros(m, jnp.int32),
            7,
        )
    )
    checked = 0
    for j in range(num_sets):
        entries = [i for i in range(m) if sets[i] == j and weights[i] > 0]
        mode = despot_mode(entries, idx, weights)
        for i in entries:
            assert acts[i] == mode, (j, i)
            checked += 1
    assert checked > 150


def test_tag_mdp_policy():
    t = _tag_instance()
    v = t.mdp_value
    actions = np.asarray(t.mdp_action).reshape(NC, NC)
    # TAG is the MDP action wherever robot and opponent share a cell (so the part of a set
    # that just saw the opponent tags), and never elsewhere (it would cost -10).
    assert np.all(np.diag(actions) == TAG)
    assert np.all(actions[~np.eye(NC, dtype=bool)] != TAG)
    # The MDP value is below the shortest-path bound (it assumes the opponent stays) and
    # above the value of never tagging.
    sp = np.asarray(jax.vmap(t.upper_bound)(_all_states()), np.float64).reshape(NC, NC)
    assert np.all(v <= sp + 1e-4)
    assert np.all(v >= -1.0 / (1.0 - DISCOUNT) - 1e-6)
    assert np.allclose(np.diag(v), 10.0)


def _all_states():
    rob, opp = np.meshgrid(np.arange(NC), np.arange(NC), indexing="ij")
    return jnp.asarray(np.stack([rob.ravel(), opp.ravel(), -np.ones(NC * NC)], 1), jnp.int32)


def test_tag_mode_mdp_lower_bound_is_despots_observation_split_rollout():
    # The solver's set rollouts (one set per node, TAG for the part that saw the opponent)
    # give exactly DESPOT's recursive rollout: the value of a policy of the history.
    model = tag_model()
    k = 48
    states, weights = _tag_scenarios(k, 5)
    params = SearchParams(
        num_scenarios=k, max_depth=40, num_nodes=1024, num_trials=6, max_policy_sim_len=25
    )
    out, s = SEARCH(jax.random.PRNGKey(7), model, params, None, states, weights)
    tree = jax.device_get(s.tree)
    randoms = jnp.asarray(s.keys)
    n = int(tree.num_nodes)
    assert n > 20
    t = _tag_instance()
    rng = np.random.default_rng(0)
    nodes = [0] + sorted(rng.choice(np.arange(1, n), 6, replace=False).tolist())
    for node in nodes:
        st, w, _ = NODE_SCENARIOS(model, params, None, s, jnp.int32(node))
        st, w = np.asarray(st).copy(), np.asarray(w, np.float64)
        depth = int(tree.depth[node])
        stop = min(params.max_depth, depth + params.max_policy_sim_len)
        ref = DISCOUNT**depth * tag_mode_mdp_simulate(t, st, w, randoms, depth, stop)
        assert float(tree.default_value[node]) == pytest.approx(ref, rel=1e-4, abs=1e-4), node
    assert np.all(tree.lower[:n] <= tree.upper[:n] + 1e-4)
    # The root's default action is the MDP action of the root's mode state.
    index = {i: int(states[i, 0]) * NC + int(states[i, 1]) for i in range(k)}
    mode = despot_mode(range(k), index, np.asarray(weights))
    root_default = int(np.asarray(t.mdp_action)[index[mode]])
    assert int(s.root_action) == root_default


def test_belief_policy_contract_errors():
    base = tag_model()
    with pytest.raises(ValueError, match="exclude each other"):
        dataclasses.replace(base, lower_bound=lambda p, s: jnp.float32(0.0))
    bad = dataclasses.replace(
        base, belief_policy=lambda p, st, w, sets, obs, n: jnp.zeros((n,), jnp.int32), name="bad"
    )
    states, weights = _tag_scenarios(16, 0)
    params = SearchParams(num_scenarios=16, max_depth=5, num_nodes=64, num_trials=1)
    with pytest.raises(ValueError, match="belief_policy must have shape"):
        SEARCH(jax.random.PRNGKey(0), bad, params, None, states, weights)
    assert isinstance(base, Model)
