"""CID planners on hand-made situations: behaviour, legality, registry, bad input.

One jitted, vmapped CID `act` (small K, short horizon) decides every situation of the
module in a single call; optimistic = CID with every style belief set to NORMAL, which is
exactly what the `optimistic` planner feeds its search (checked separately).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cidjax import planning
from cidjax.cid import (
    CIDPlanner,
    MaxLikelihoodPlanner,
    keep_lane_unless_better,
    model,
    planner_beliefs,
)
from cidjax.cid.belief import make_params, root_state
from cidjax.cid.config import with_settings
from cidjax.planning import lockstep_planner
from cidjax.types import Action
from cidjax.world import SpeedMode

from .scenes import scene

N, LON, LAT, BOTH = [1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]
MOSTLY_NORMAL = [0.9, 0.04, 0.03, 0.03]
SMALL = dict(num_scenarios=32, depth=12, num_trials=6, max_nodes=256, rollout_steps=3)
V = 3


def _optimistic(inputs):
    return inputs.replace(style_probs=planner_beliefs("optimistic", inputs)[1])


def _situations():
    """name -> PlannerInputs, all with V = 3 so that they batch."""
    s = {}
    # Slow longitudinally erratic car ahead in the destination lane, the left lane free
    # (paper scenario 2): far from the goal CID passes, 100 m before it CID stays.
    slow_ahead = [(50.0, 1.5, 10.0), (70.0, 1.5, 5.0)]
    s["lon_erratic_ahead"] = scene(slow_ahead, styles=[N, LON], num_vehicles=V)
    near_goal = [(x + 300.0, y, v) for x, y, v in slow_ahead]
    s["lon_erratic_ahead_near_goal"] = scene(near_goal, styles=[N, LON], num_vehicles=V)
    # A laterally erratic car alongside-ahead in the left lane, another car behind it.
    alongside = [(50.0, 1.5, 10.0), (52.0, 4.5, 10.0), (42.0, 4.5, 10.0)]
    s["lat_erratic_alongside"] = scene(alongside, styles=[N, LAT, N], lateral_swing=0.5)
    s["lat_erratic_alongside_optimistic"] = _optimistic(s["lat_erratic_alongside"])
    # A car right beside the ego in the destination lane, 150 m before the goal: the lane
    # term pulls left, but a lane change now drives into its side.
    s["car_beside_in_destination_lane"] = scene(
        [(350.0, 1.5, 11.0), (350.0, 4.5, 11.0)], dest_lane=1, num_vehicles=V
    )
    # A car stopped 25 m ahead in the next lane, most likely changing into the ego's lane
    # (normal-dense episode 52: it waited at its lane's end, then merged in ahead).
    merging = [(50.0, 1.5, 10.0), (75.0, 4.5, 0.0)]
    s["car_merging_in_ahead"] = scene(merging, intents=[[1, 0, 0], [0.2, 0, 0.8]], num_vehicles=V)
    s["car_keeping_its_lane_ahead"] = scene(merging, num_vehicles=V)
    # Only normal traffic, several layouts, believed mostly normal (inferred) vs NORMAL.
    layouts = [
        [(50.0, 1.5, 10.0), (80.0, 1.5, 8.0), (60.0, 4.5, 11.0)],
        [(50.0, 4.5, 9.0), (75.0, 4.5, 9.0), (40.0, 1.5, 10.0)],
        [(50.0, 1.5, 12.0), (100.0, 1.5, 10.0), (20.0, 4.5, 10.0)],
        [(50.0, 1.5, 6.0), (70.0, 4.5, 6.0), (58.0, 1.5, 6.0)],
        [(50.0, 4.5, 10.0), (65.0, 1.5, 10.0), (90.0, 4.5, 12.0)],
        [(50.0, 1.5, 10.0), (66.0, 1.5, 7.0), (45.0, 4.5, 10.0)],
    ]
    for i, veh in enumerate(layouts):
        dest = i % 2
        inferred = scene(veh, styles=[N, MOSTLY_NORMAL, MOSTLY_NORMAL], dest_lane=dest)
        s[f"normal_{i}"] = inferred
        s[f"normal_{i}_optimistic"] = _optimistic(inferred)
    # Legality: leftmost lane of two, and a one-lane road.
    s["leftmost_lane"] = scene(
        [(50.0, 4.5, 10.0), (70.0, 4.5, 5.0)], styles=[N, LON], num_vehicles=V
    )
    s["one_lane"] = scene(
        [(50.0, 1.5, 10.0), (60.0, 1.5, 3.0)], num_lanes=1, styles=[N, BOTH], num_vehicles=V
    )
    return s


@pytest.fixture(scope="module")
def family_act():
    """`act(planner, keys [S, 2], batch [S])`: one jitted program for every planner of the
    CID family (the planner is a traced argument)."""

    def one(planner, key, inputs):
        return planner.act(key, (), inputs)

    return jax.jit(jax.vmap(jax.vmap(one, in_axes=(None, 0, None)), in_axes=(None, 0, 0)))


@pytest.fixture(scope="module")
def decisions(family_act):
    """Every situation decided by CID with 2 keys each (one compiled call)."""
    situations = _situations()
    names = list(situations)
    batch = jax.tree.map(lambda *xs: jnp.stack(xs), *situations.values())
    keys = jax.random.split(jax.random.key(0), (len(names), 2))
    command, _, info = family_act(planning.make_planner("cid", **SMALL), keys, batch)
    return names, situations, command, info


def test_cid_family_shares_one_compiled_program(decisions, family_act):
    """cid-despot, pessimistic and optimistic run in CID's program (belief mode and
    importance sampling are traced), each with its own semantics: optimistic on a scene
    decides what CID decides on that scene with every belief set to NORMAL."""
    names, situations, command, info = decisions
    batch = jax.tree.map(lambda *xs: jnp.stack(xs), *situations.values())
    keys = jax.random.split(jax.random.key(0), (len(names), 2))
    runs = {
        name: family_act(planning.make_planner(name, **SMALL), keys, batch)
        for name in ("cid-despot", "pessimistic", "optimistic")
    }
    assert family_act._cache_size() == 1
    optimistic = np.asarray(runs["optimistic"][0].action)
    for i, name in enumerate(names):
        if name + "_optimistic" in names:
            j = names.index(name + "_optimistic")
            np.testing.assert_array_equal(optimistic[i], np.asarray(command.action)[j], name)
    # Without importance sampling every root scenario weighs 1/K; with it they do not.
    np.testing.assert_allclose(runs["cid-despot"][2]["weight_sum"], 1.0, atol=1e-5)
    assert np.abs(np.asarray(info["weight_sum"]) - 1.0).max() > 1e-3
    # Believing everyone erratic never makes the ego faster than CID's belief does.
    pessimistic_speed = np.asarray(runs["pessimistic"][2]["target_speed"])
    assert np.all(pessimistic_speed <= np.asarray(info["target_speed"]) + 1e-3)


@pytest.mark.slow  # its own lockstep compile; tests/despot/test_search.py checks lockstep fast
def test_lockstep_batch_gives_the_same_decisions(decisions):
    """The evaluation's "vmap" mode runs CID's searches in lockstep (one vmap axis): each
    situation gets the decision and root bounds it gets in the plain vmap."""
    names, situations, command, info = decisions
    batch = jax.tree.map(lambda *xs: jnp.stack(xs), *situations.values())
    planner = lockstep_planner(planning.make_planner("cid", **SMALL), "decisions")
    assert planner.batch_axis == "decisions"
    act = jax.jit(jax.vmap(planner.act, in_axes=(0, None, 0), axis_name="decisions"))
    keys = jax.random.split(jax.random.key(0), (len(names), 2))[:, 0]
    lock_command, _, lock_info = act(keys, (), batch)
    np.testing.assert_array_equal(lock_command.action, np.asarray(command.action)[:, 0])
    for name in ("num_trials", "num_nodes"):
        np.testing.assert_array_equal(lock_info[name], np.asarray(info[name])[:, 0])
    np.testing.assert_allclose(lock_info["q_lower"], np.asarray(info["q_lower"])[:, 0], atol=1e-3)


def _get(decisions, name):
    names, situations, command, info = decisions
    i = names.index(name)
    return (
        situations[name],
        jax.tree.map(lambda a: a[i], command),
        {k: v[i] for k, v in info.items()},
    )


def test_changes_lane_behind_a_slow_longitudinally_erratic_car(decisions):
    inputs, command, _ = _get(decisions, "lon_erratic_ahead")
    assert np.all(np.asarray(command.action) == Action.LEFT_LANE_CHANGE)
    # Within route_lane_distance of the goal the destination lane has its full weight.
    _, command, _ = _get(decisions, "lon_erratic_ahead_near_goal")
    assert np.all(np.asarray(command.action) == Action.LANE_KEEP)


def test_keeps_lane_and_slows_next_to_a_laterally_erratic_car(decisions):
    inputs, command, info = _get(decisions, "lat_erratic_alongside")
    assert np.all(np.asarray(command.action) == Action.LANE_KEEP)
    speed_now = float(inputs.obs.speed[0])
    target = np.asarray(info["target_speed"])
    assert np.all(target < speed_now - 2.0)
    # The world's ego controller would not follow a car in the next lane: CID hands it
    # the target speed itself.
    assert np.all(np.asarray(command.speed_mode) == SpeedMode.TARGET_SPEED)
    np.testing.assert_allclose(np.asarray(command.speed_value), target)
    # An optimistic view of the same car does not slow down as much.
    _, optimistic, opt_info = _get(decisions, "lat_erratic_alongside_optimistic")
    assert np.all(np.asarray(opt_info["target_speed"]) > target + 2.0)


def test_slows_for_a_car_changing_into_its_lane(decisions):
    """The world's ego controller follows cars in its lanes only, so CID hands it the
    model's end speed behind the merging car; a car that keeps its lane does not slow it."""
    inputs, command, info = _get(decisions, "car_merging_in_ahead")
    target = np.asarray(info["target_speed"])
    assert np.all(target < float(inputs.obs.speed[0]) - 1.0), target
    assert np.all(np.asarray(command.speed_mode) == SpeedMode.TARGET_SPEED)
    np.testing.assert_allclose(np.asarray(command.speed_value), target)
    _, _, keep_info = _get(decisions, "car_keeping_its_lane_ahead")
    assert np.all(np.asarray(keep_info["target_speed"]) > target + 2.0)


def test_no_lane_change_into_the_side_of_a_car(decisions):
    # Without the leaf's lane-change check (leaf_conflict_steps: 0) CID chose LEFT here:
    # its 3-step rollouts end before the ego's corner reaches the next lane.
    _, command, info = _get(decisions, "car_beside_in_destination_lane")
    assert np.all(np.asarray(command.action) == Action.LANE_KEEP), info["q_lower"]


def test_a_lane_change_must_beat_lane_keep_by_the_margin():
    q = jnp.array([-37.4, -36.9, -37.4])  # an open road: the bounds differ by noise
    choose = jax.jit(keep_lane_unless_better)
    assert int(choose(jnp.int32(Action.LEFT_LANE_CHANGE), q, 2.0)) == Action.LANE_KEEP
    assert int(choose(jnp.int32(Action.LEFT_LANE_CHANGE), q, 0.0)) == Action.LEFT_LANE_CHANGE
    q = jnp.array([-36.6, -35.1, -34.3])
    assert int(choose(jnp.int32(Action.RIGHT_LANE_CHANGE), q, 2.0)) == Action.RIGHT_LANE_CHANGE
    q = jnp.array([-19.2, -14.6, -jnp.inf])  # a pass worth 4.6
    assert int(choose(jnp.int32(Action.LEFT_LANE_CHANGE), q, 2.0)) == Action.LEFT_LANE_CHANGE
    assert int(choose(jnp.int32(Action.LANE_KEEP), q, 2.0)) == Action.LANE_KEEP


def test_cid_and_optimistic_agree_in_normal_traffic(decisions):
    names = decisions[0]
    agree = []
    for name in names:
        if name.startswith("normal_") and not name.endswith("_optimistic"):
            _, cid, _ = _get(decisions, name)
            _, opt, _ = _get(decisions, name + "_optimistic")
            agree.extend(np.asarray(cid.action) == np.asarray(opt.action))
    assert np.mean(agree) >= 0.75, agree


def test_illegal_actions_are_never_chosen(decisions):
    names, situations, command, info = decisions
    for i, name in enumerate(names):
        inputs = situations[name]
        params = make_params(model_config(), inputs, inputs.style_probs)
        root = root_state(inputs, params, jnp.zeros(V, jnp.int32), jnp.zeros(V, jnp.int32))
        legal = np.asarray(model.legal_actions(model_config(), params, root))
        chosen = np.asarray(command.action[i])
        assert legal[chosen].all(), (name, chosen, legal)
        assert np.all(np.isneginf(np.asarray(info["q_lower"][i])[:, ~legal]))
    _, one_lane, _ = _get(decisions, "one_lane")
    assert np.all(np.asarray(one_lane.action) == Action.LANE_KEEP)
    _, leftmost, _ = _get(decisions, "leftmost_lane")
    assert np.all(np.asarray(leftmost.action) != Action.LEFT_LANE_CHANGE)


def test_commands_and_info_are_well_formed(decisions):
    names, _, command, info = decisions
    assert command.action.shape == (len(names), 2)
    assert np.all(np.isfinite(np.asarray(command.speed_value)))
    assert np.all(np.asarray(command.speed_value) >= 0.0)
    assert np.all(np.asarray(info["num_trials"]) >= 1)
    np.testing.assert_allclose(np.asarray(info["weight_sum"]), 1.0, atol=0.6)


def model_config():
    return planning.make_planner("cid", **SMALL).config


def test_max_likelihood_planner_simulates_every_legal_branch():
    ml = planning.make_planner("max-likelihood", **SMALL)
    assert isinstance(ml, MaxLikelihoodPlanner)
    act = jax.jit(ml.act)
    inputs = scene([(50.0, 1.5, 10.0), (62.0, 1.5, 4.0)], styles=[N, LON], dest_lane=1)
    command, _, info = act(jax.random.key(0), (), inputs)
    returns = np.asarray(info["returns"])
    assert np.isneginf(returns[Action.RIGHT_LANE_CHANGE])
    assert int(command.action) == int(np.argmax(returns)) == Action.LEFT_LANE_CHANGE
    again, _, _ = act(jax.random.key(1), (), inputs)
    assert int(again.action) == int(command.action)  # deterministic


def test_registry_variants_and_bad_settings():
    names = planning.planner_names()
    for name in ("cid", "cid-despot", "pessimistic", "optimistic", "max-likelihood"):
        assert name in names
    assert bool(planning.make_planner("cid").use_importance)
    assert not bool(planning.make_planner("cid-despot").use_importance)
    assert planning.make_planner("pessimistic").belief_mode == "pessimistic"
    assert planning.make_planner("optimistic").belief_mode == "optimistic"
    with pytest.raises(ValueError, match="num_scenarios must be an int >= 1"):
        planning.make_planner("cid", num_scenarios=0)
    with pytest.raises(ValueError, match="unknown CID setting"):
        planning.make_planner("cid", scenarios=10)
    with pytest.raises(ValueError, match="unknown planner 'cdi'"):
        planning.make_planner("cdi")
    with pytest.raises(ValueError, match="belief must be one of"):
        CIDPlanner.create(belief="paranoid")
    config = with_settings(model_config(), {"num_scenarios": 7})
    assert planning.make_planner("cid", config=config).config.search.num_scenarios == 7
    nested = planning.make_planner("cid", search={"num_trials": 3}, ego_d_safe=9.0).config
    assert nested.search.num_trials == 3 and nested.ego.d_safe == 9.0
    assert repr(planning.make_planner("cid")) == repr(planning.make_planner("cid"))


def test_fixed_beliefs_of_the_variants():
    inputs = scene([(50.0, 1.5, 10.0), (62.0, 1.5, 4.0)], styles=[N, [0.5, 0.5, 0, 0]])
    _, pess = planner_beliefs("pessimistic", inputs)
    _, opt = planner_beliefs("optimistic", inputs)
    intents, inferred = planner_beliefs("inferred", inputs)
    np.testing.assert_array_equal(pess[:, 3], 1.0)
    np.testing.assert_array_equal(opt[:, 0], 1.0)
    np.testing.assert_array_equal(inferred, inputs.style_probs)
    np.testing.assert_array_equal(intents, inputs.intent_probs)


def test_wrong_number_of_vehicles_in_the_beliefs_is_an_error():
    inputs = scene([(50.0, 1.5, 10.0), (62.0, 1.5, 4.0)])
    bad = inputs.replace(intent_probs=jnp.ones((3, 3)) / 3)
    planner = planning.make_planner("max-likelihood", **SMALL)
    with pytest.raises(ValueError, match="intent_probs"):
        planner.act(jax.random.key(0), (), bad)
