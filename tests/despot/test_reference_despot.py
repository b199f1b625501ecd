"""The solver against an independent pointer-tree DESPOT (`despot_reference`): the same
scenarios and random numbers must give the same tree, bound for bound, on Tag (DESPOT's
MODE-MDP belief rollout and the per-scenario SHR rollout) and Tiger, with and without
regularisation (lambda > 0: ExploitBlockers).

Not RockSample: its check actions leave the state as it is, so their upper bounds are
equal sums of the same values, grouped differently by the observation; which of them is
"the first maximum" is then decided by rounding (float32 here, double in C++), and the
trees part at the first such tie (seen at depth 2 of a 2-trial search)."""

from __future__ import annotations

import jax
import numpy as np
import pytest
from despot_reference import ReferenceDespot, per_scenario_rollout, tag_mode_mdp_simulate

from cidjax.despot import SearchParams, sample_scenarios, search_with_state
from cidjax.despot.problems import get_problem
from cidjax.despot.problems.tag import _tag_instance

SEARCH = jax.jit(search_with_state, static_argnums=(1, 2))


def _scenarios(problem, k: int, seed: int):
    belief = problem.initial_belief(problem.sample_state(jax.random.PRNGKey(seed)))
    return sample_scenarios(jax.random.PRNGKey(seed + 1), belief, k)


def _rollout(name, model, params, randoms):
    if name == "tag":
        t = _tag_instance()

        def mode_rollout(states, weights, members, depth, last_obs):
            w = np.zeros_like(weights)
            w[members] = weights[members]
            stop = min(params.max_depth, depth + params.max_policy_sim_len)
            return tag_mode_mdp_simulate(t, states, w, randoms, depth, stop)

        return mode_rollout
    if model.lower_bound is not None:  # a closed-form lower bound (RockSample: go east)
        bound = jax.jit(lambda s: jax.vmap(model.lower_bound, in_axes=(None, 0))(None, s))

        def closed_form(states, weights, members, depth, last_obs):
            values = np.asarray(bound(states), np.float64)
            return float(np.sum(values[members] * weights[members]))

        return closed_form
    return per_scenario_rollout(model, params, np.asarray(randoms))


@pytest.mark.parametrize(
    "name, k, trials, sim_len, seed, lam",
    [
        ("tag", 32, 10, 20, 3, 0.0),
        ("tag-shr", 32, 10, 20, 4, 0.0),
        ("tiger", 32, 12, 20, 5, 0.0),
        ("tag", 32, 10, 20, 3, 0.5),  # 7 prunings by ExploitBlockers
    ],
)
def test_search_is_the_reference_despot(name, k, trials, sim_len, seed, lam):
    """lam > 0: DESPOT's regularisation, ExploitBlockers at every node visit of a trial."""
    problem = get_problem(name)
    model = problem.model
    params = SearchParams(
        num_scenarios=k,
        max_depth=30,
        num_nodes=2048,
        num_trials=trials,
        max_policy_sim_len=sim_len,
        pruning_constant=lam,
    )
    states, weights = _scenarios(problem, k, seed)
    out, s = SEARCH(jax.random.PRNGKey(seed + 2), model, params, None, states, weights)
    ref = ReferenceDespot(
        model, params, np.asarray(states), np.asarray(weights), np.asarray(s.keys),
        _rollout(name, model, params, s.keys),
    )  # fmt: skip
    ref.run(trials)
    if lam > 0:
        assert ref.num_blocked > 0  # the regularised case does prune
    assert int(out.num_trials) == ref.num_trials
    assert int(out.num_nodes) == ref.num_nodes
    assert int(out.num_expansions) > 3
    close = dict(rel=1e-4, abs=1e-4)
    assert float(out.root_lower) == pytest.approx(ref.root.lower, **close)
    assert float(out.root_upper) == pytest.approx(ref.root.upper, **close)
    assert float(out.root_default) == pytest.approx(ref.root.default, **close)
    q_lower, q_upper = ref.q_bounds()
    np.testing.assert_allclose(np.asarray(out.q_lower), q_lower, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(np.asarray(out.q_upper), q_upper, rtol=1e-4, atol=1e-4)
    # DESPOT's OptimalAction: the best lower-bound action, or the default policy's when
    # that is better (with lambda > 0 here: the regularised bounds pay lambda per node).
    if lam == 0:
        assert ref.root.default < q_lower.max()
    if ref.root.default < q_lower.max():
        assert int(out.action) == int(np.argmax(q_lower))
    else:
        assert int(out.action) == int(s.root_action)
