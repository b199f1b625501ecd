"""Behaviour of the generic DESPOT search on Tiger: bounds, weights, IS, batching, errors."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cidjax.despot import (
    Model,
    SearchParams,
    node_scenarios,
    sample_scenarios,
    search,
    search_batch,
    search_for_time,
    search_with_state,
)
from cidjax.despot.problems.tiger import LISTEN, tiger, tiger_model

K = 32
PARAMS = SearchParams(num_scenarios=K, max_depth=12, num_nodes=256, num_trials=25)
SEARCH = jax.jit(search_with_state, static_argnums=(1, 2))
NODE_SCENARIOS = jax.jit(node_scenarios, static_argnums=(0, 1))


def _scenarios(seed: int):
    belief = tiger().initial_belief(jnp.int32(0))
    return sample_scenarios(jax.random.PRNGKey(seed), belief, K)


def _proposal_model(ratio_fn) -> Model:
    base = tiger_model()

    def proposal_step(params, state, action, key):
        out = base.step(params, state, action, key)
        return out, ratio_fn(state, action, out)

    return dataclasses.replace(base, proposal_step=proposal_step, name="tiger-is")


@pytest.fixture(scope="module")
def tiger_run():
    states, weights = _scenarios(0)
    out, state = SEARCH(jax.random.PRNGKey(1), tiger_model(), PARAMS, None, states, weights)
    return out, jax.device_get(state.tree), state


def test_bounds_stay_ordered(tiger_run):
    out, tree, _ = tiger_run
    n = int(tree.num_nodes)
    assert n > 1 and int(out.num_trials) > 0
    tol = 1e-4
    assert np.all(tree.lower[:n] <= tree.upper[:n] + tol)
    assert np.all(tree.upper[:n] <= tree.util_upper[:n] + tol)
    expanded = tree.expanded[:n]
    ql, qu = tree.q_lower[:n][expanded], tree.q_upper[:n][expanded]
    assert np.all(ql <= qu + tol)
    assert float(out.root_lower) <= float(out.root_upper) + tol


def _check_weights(model, state, tree):
    n = int(tree.num_nodes)
    for node in range(n):
        _, w, _ = NODE_SCENARIOS(model, PARAMS, None, state, jnp.int32(node))
        assert float(jnp.sum(w)) == pytest.approx(float(tree.weight[node]), rel=1e-5, abs=1e-6)
    assert tree.weight[0] == pytest.approx(1.0, abs=1e-6)
    # Listening never terminates: its children's weights add up to the parent's weight.
    for node in np.nonzero(tree.expanded[:n])[0]:
        start, count = tree.child_start[node, LISTEN], tree.child_count[node, LISTEN]
        total = tree.weight[start : start + count].sum()
        assert total == pytest.approx(tree.weight[node], rel=1e-5)


def test_weights_stay_normalised(tiger_run):
    _, tree, state = tiger_run
    _check_weights(tiger_model(), state, tree)


def test_first_action_from_uniform_belief_is_listen(tiger_run):
    out, _, _ = tiger_run
    assert int(out.action) == LISTEN


def test_importance_sampling_with_q_equal_p_is_plain_despot(tiger_run):
    _, plain, _ = tiger_run
    model = _proposal_model(lambda s, a, out: jnp.float32(1.0))
    states, weights = _scenarios(0)
    _, state = SEARCH(jax.random.PRNGKey(1), model, PARAMS, None, states, weights)
    tree = jax.device_get(state.tree)
    for field in dataclasses.fields(plain):
        np.testing.assert_array_equal(getattr(tree, field.name), getattr(plain, field.name))


def test_importance_weights_renormalised_per_action_node():
    # A proposal that over-samples hearing correctly: ratio depends on the outcome.
    def ratio(state, action, out):
        return jnp.where(out.obs == state, 0.8, 1.6).astype(jnp.float32)

    model = _proposal_model(ratio)
    states, weights = _scenarios(3)
    _, state = SEARCH(jax.random.PRNGKey(2), model, PARAMS, None, states, weights)
    tree = jax.device_get(state.tree)
    _check_weights(model, state, tree)
    # Weights differ from plain DESPOT's (the proposal had an effect).
    child = jnp.int32(int(tree.child_start[0, LISTEN]))
    _, w, _ = NODE_SCENARIOS(model, PARAMS, None, state, child)
    member = np.asarray(w) > 0
    assert not np.allclose(np.asarray(w)[member], 1.0 / K)


def test_same_seed_same_tree(tiger_run):
    _, first, _ = tiger_run
    states, weights = _scenarios(0)
    _, again = SEARCH(jax.random.PRNGKey(1), tiger_model(), PARAMS, None, states, weights)
    again = jax.device_get(again.tree)
    for field in dataclasses.fields(first):
        np.testing.assert_array_equal(getattr(again, field.name), getattr(first, field.name))


def test_batched_equals_unbatched():
    keys = jax.random.split(jax.random.PRNGKey(5), 3)
    seeds = [0, 1, 2]
    scen = [_scenarios(s) for s in seeds]
    states = jnp.stack([s for s, _ in scen])
    weights = jnp.stack([w for _, w in scen])
    batched = jax.jit(jax.vmap(lambda k, s, w: search(k, tiger_model(), PARAMS, None, s, w)))(
        keys, states, weights
    )
    for i in range(3):
        single, _ = SEARCH(keys[i], tiger_model(), PARAMS, None, scen[i][0], scen[i][1])
        assert int(batched.action[i]) == int(single.action)
        assert int(batched.num_trials[i]) == int(single.num_trials)
        assert int(batched.num_nodes[i]) == int(single.num_nodes)
        assert float(batched.root_lower[i]) == pytest.approx(float(single.root_lower), abs=1e-5)
        assert float(batched.root_upper[i]) == pytest.approx(float(single.root_upper), abs=1e-5)


def _lockstep_matches_separate(model, params, states, weights, keys):
    """`search_batch(vectorize=True)` (lockstep, params.batch_axis) gives each search the
    tree it gets alone: same nodes, same actions, bounds equal to float rounding."""
    lockstep = dataclasses.replace(params, batch_axis="searches")

    def one(k, st, w):
        out, state = search_with_state(k, model, lockstep, None, st, w)
        return out, state.tree

    batched, trees = jax.jit(jax.vmap(one, axis_name="searches"))(keys, states, weights)
    via_api = jax.jit(lambda k, st, w: search_batch(k, model, params, None, st, w, vectorize=True))(
        keys, states, weights
    )
    via_map = jax.jit(lambda k, st, w: search_batch(k, model, params, None, st, w))(
        keys, states, weights
    )
    np.testing.assert_array_equal(via_map.action, batched.action)
    np.testing.assert_array_equal(via_api.action, batched.action)
    trees = jax.device_get(trees)
    for i in range(keys.shape[0]):
        pick = lambda x, i=i: x[i]  # noqa: E731
        out, state = SEARCH(keys[i], model, params, None, *jax.tree.map(pick, (states, weights)))
        assert int(batched.action[i]) == int(out.action)
        assert int(batched.num_trials[i]) == int(out.num_trials)
        assert int(batched.scenario_steps[i]) == int(out.scenario_steps)
        tree = jax.device_get(state.tree)
        n = int(tree.num_nodes)
        assert int(trees.num_nodes[i]) == n
        for name in ("parent", "action", "obs", "depth", "expanded", "child_count"):
            np.testing.assert_array_equal(getattr(trees, name)[i][:n], getattr(tree, name)[:n])
        for name in ("lower", "upper", "weight"):
            np.testing.assert_allclose(
                getattr(trees, name)[i][:n], getattr(tree, name)[:n], atol=1e-4
            )


def test_lockstep_batch_equals_separate_searches_with_pruning():
    """Tiger with lambda > 0 (ExploitBlockers in lockstep) and scenario compaction."""
    params = dataclasses.replace(PARAMS, pruning_constant=0.5)
    scen = [_scenarios(s) for s in range(3)]
    states = jnp.stack([s for s, _ in scen])
    weights = jnp.stack([w for _, w in scen])
    keys = jax.random.split(jax.random.PRNGKey(11), 3)
    _lockstep_matches_separate(tiger_model(), params, states, weights, keys)


def test_lockstep_batch_equals_separate_searches_on_rocksample():
    """Searches that differ in depth, compaction width and grouping path (RockSample)."""
    from cidjax.despot.problems import get_problem

    problem = get_problem("rocksample-7-8")
    k = 64
    params = SearchParams(num_scenarios=k, max_depth=30, num_nodes=1024, num_trials=6)
    starts = jax.random.split(jax.random.PRNGKey(3), 3)
    scen = [
        sample_scenarios(
            jax.random.fold_in(key, 1), problem.initial_belief(problem.sample_state(key)), k
        )
        for key in starts
    ]
    states = jax.tree.map(lambda *x: jnp.stack(x), *[s for s, _ in scen])
    weights = jnp.stack([w for _, w in scen])
    keys = jax.random.split(jax.random.PRNGKey(4), 3)
    _lockstep_matches_separate(problem.model, params, states, weights, keys)


def test_batch_axis_is_validated():
    with pytest.raises(ValueError, match="batch_axis"):
        SearchParams(batch_axis="")


def test_capacity_exhaustion_is_reported():
    params = dataclasses.replace(PARAMS, num_nodes=6)
    states, weights = _scenarios(0)
    out, state = SEARCH(jax.random.PRNGKey(1), tiger_model(), params, None, states, weights)
    tree = state.tree
    assert bool(out.capacity_exhausted)
    assert int(out.num_nodes) <= 6
    assert np.all(np.isfinite(np.asarray(tree.lower)))
    assert int(out.action) in (0, 1, 2)


def _bad_model(**changes) -> Model:
    base = tiger_model()

    def step(params, state, action, key):
        out = base.step(params, state, action, key)
        return dataclasses.replace(out, **{k: f(out) for k, f in changes.items()})

    return dataclasses.replace(base, step=step, name="bad-tiger")


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"reward": lambda o: jnp.stack([o.reward, o.reward])}, "reward must be a scalar"),
        ({"obs": lambda o: o.obs.astype(jnp.float32)}, "obs must have a integer dtype"),
        ({"state": lambda o: o.state.astype(jnp.float32)}, "StepOutput.state leaf"),
        ({"terminal": lambda o: o.terminal.astype(jnp.int32)}, "terminal must have a bool"),
    ],
)
def test_wrong_shape_or_dtype_is_a_clear_error(changes, message):
    states, weights = _scenarios(0)
    with pytest.raises(ValueError, match=message):
        search(jax.random.PRNGKey(0), _bad_model(**changes), PARAMS, None, states, weights)


def test_wrong_scenario_count_is_a_clear_error():
    states, weights = _scenarios(0)
    with pytest.raises(ValueError, match="num_scenarios=32"):
        search(jax.random.PRNGKey(0), tiger_model(), PARAMS, None, states[:5], weights[:5])


def test_params_validation():
    with pytest.raises(ValueError, match="xi"):
        SearchParams(xi=1.5)
    with pytest.raises(ValueError, match="pruning_constant"):
        SearchParams(pruning_constant=-1.0)
    with pytest.raises(ValueError, match="num_nodes"):
        SearchParams(num_nodes=1)


def test_regularised_search_with_pruning_runs(tiger_run):
    # With lambda > 0 DESPOT's regularised bounds need not stay ordered (the C++ code
    # behaves the same), so this checks that the search runs, is finite and differs.
    _, plain, _ = tiger_run
    params = dataclasses.replace(PARAMS, pruning_constant=0.5)
    states, weights = _scenarios(0)
    out, state = SEARCH(jax.random.PRNGKey(1), tiger_model(), params, None, states, weights)
    tree = jax.device_get(state.tree)
    n = int(tree.num_nodes)
    assert int(out.num_trials) > 0 and int(out.action) in (0, 1, 2)
    assert np.all(np.isfinite(tree.lower[:n])) and np.all(np.isfinite(tree.upper[:n]))
    assert not np.array_equal(tree.q_reward[:n], plain.q_reward[:n])


def test_timed_search_runs_trials_within_its_budget():
    states, weights = _scenarios(0)
    model = tiger_model()
    # The first call compiles; the second is timed.
    search_for_time(jax.random.PRNGKey(1), model, PARAMS, None, states, weights, 0.05)
    out, used = search_for_time(jax.random.key(1), model, PARAMS, None, states, weights, 0.05)
    assert int(out.num_trials) >= 1 and int(out.action) == LISTEN
    assert used < 5.0
    batched, _ = search_for_time(
        jax.random.split(jax.random.PRNGKey(1), 2),
        model,
        PARAMS,
        None,
        jnp.stack([states, states]),
        jnp.stack([weights, weights]),
        0.05,
        batched=True,
    )
    assert batched.action.shape == (2,) and np.all(np.asarray(batched.num_trials) >= 1)


def test_typed_and_raw_keys_give_the_same_search(tiger_run):
    out, _, _ = tiger_run
    states, weights = _scenarios(0)
    typed, _ = SEARCH(jax.random.key(1), tiger_model(), PARAMS, None, states, weights)
    for field in dataclasses.fields(out):
        np.testing.assert_array_equal(getattr(typed, field.name), getattr(out, field.name))
    keys = jax.random.split(jax.random.key(5), 2)
    batch = jax.tree.map(lambda x: jnp.stack([x, x]), (states, weights))
    run = jax.jit(lambda k, st, w: search_batch(k, tiger_model(), PARAMS, None, st, w))
    np.testing.assert_array_equal(
        run(keys, *batch).root_lower, run(jax.random.key_data(keys), *batch).root_lower
    )


def test_model_params_are_traced_not_static():
    """A model parameter (Tiger's listening accuracy) reaches every model call as a traced
    value: new values give new searches without a new compilation."""
    base = tiger_model()

    def step(params, state, action, random):
        out = base.step(params["unused"], state, action, random)
        heard = jnp.where(random[0] < params["accuracy"], state, 1 - state)
        return out.replace(obs=jnp.where(action == LISTEN, heard, out.obs).astype(jnp.int32))

    model = dataclasses.replace(base, step=step, name="tiger-accuracy")
    states, weights = _scenarios(0)
    run = jax.jit(search, static_argnums=(1, 2))
    outs = [
        run(jax.random.PRNGKey(1), model, PARAMS, {"accuracy": a, "unused": None}, states, weights)
        for a in (jnp.float32(0.85), jnp.float32(0.5))
    ]
    assert run._cache_size() == 1
    plain = SEARCH(jax.random.PRNGKey(1), base, PARAMS, None, states, weights)[0]
    np.testing.assert_array_equal(outs[0].q_lower, plain.q_lower)
    assert not np.array_equal(outs[1].q_lower, plain.q_lower)
