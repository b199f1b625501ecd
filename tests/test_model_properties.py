"""Property tests (hypothesis) of the CID model, the planner, the Bayes filter, the planner
input check and the loaders (NGSIM CSV, atomic JSON).

Every jitted function is compiled once (module fixtures, V = 4 vehicles, one planner with
K = 8 scenarios and 2 trials); hypothesis varies only array values and keys.
"""

from __future__ import annotations

import csv
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from cid.scenes import scene
from hypothesis import given, settings
from hypothesis import strategies as st

from cidjax.cid import belief as belief_lib
from cidjax.cid import model as cid_model
from cidjax.cid.planners import despot_model
from cidjax.despot import search_init
from cidjax.inference import bayes_filter as bf
from cidjax.inference.ngsim import FEET, FRAME_SECONDS, NGSIM_COLUMNS, load_ngsim
from cidjax.io import atomic_write_json
from cidjax.planning import make_planner, validate_inputs
from cidjax.types import NUM_ACTIONS, STEP_SECONDS, Action, Intent

V = 4
FEW = settings(max_examples=15, deadline=None, database=None)


# ---------------------------------------------------------------- strategies


def prob_row(size: int):
    """A probability row f32[size] (exact zeros allowed, sums to 1)."""
    weights = st.lists(
        st.one_of(st.just(0.0), st.floats(1e-3, 1.0)), min_size=size, max_size=size
    ).filter(lambda w: sum(w) > 0.05)
    return weights.map(lambda w: (np.asarray(w, np.float64) / np.sum(w)).tolist())


exo_st = st.fixed_dictionaries(
    {
        "dx": st.floats(-50.0, 60.0),
        "lane": st.integers(0, 2),
        "offset": st.floats(-1.0, 1.0),
        "speed": st.floats(0.0, 14.0),
        "intent": prob_row(3),
        "style": prob_row(4),
    }
)
scene_st = st.fixed_dictionaries(
    {
        "num_lanes": st.integers(1, 3),
        "dest_lane": st.integers(0, 2),
        "ego_x": st.floats(20.0, 445.0),
        "ego_lane": st.integers(0, 2),
        "ego_offset": st.floats(-1.0, 1.0),
        "ego_speed": st.floats(0.0, 13.0),
        "exos": st.lists(exo_st, min_size=0, max_size=V - 1),
        "swing": st.floats(0.0, 0.5),
    }
)


def build(spec):
    """`PlannerInputs` (V = 4 slots) of a drawn scene (absent slots invalid)."""
    n = spec["num_lanes"]
    ego_lane = min(spec["ego_lane"], n - 1)
    vehicles = [(spec["ego_x"], 3.0 * ego_lane + 1.5 + spec["ego_offset"], spec["ego_speed"])]
    intents, styles = [[1.0, 0.0, 0.0]], [[1.0, 0.0, 0.0, 0.0]]
    for e in spec["exos"]:
        lane = min(e["lane"], n - 1)
        vehicles.append((spec["ego_x"] + e["dx"], 3.0 * lane + 1.5 + e["offset"], e["speed"]))
        intents.append(e["intent"])
        styles.append(e["style"])
    return scene(
        vehicles,
        num_lanes=n,
        dest_lane=min(spec["dest_lane"], n - 1),
        intents=intents,
        styles=styles,
        num_vehicles=V,
        lateral_swing=spec["swing"],
    )


# ---------------------------------------------------------------- fixtures (compiled once)


@pytest.fixture(scope="module")
def planner():
    return make_planner("cid", num_scenarios=8, num_trials=2)


@pytest.fixture(scope="module")
def act(planner):
    return jax.jit(planner.act)


@pytest.fixture(scope="module")
def roots(planner):
    """(key, inputs) -> (root legal actions bool[3], states [K], importance weights [K],
    plain weights [K]) as the planner builds them."""
    config = planner.config

    @jax.jit
    def fn(key, inputs):
        params = belief_lib.make_params(config, inputs, inputs.style_probs)
        k_belief = jax.random.split(key)[0]
        states, weights = belief_lib.sample_scenarios(
            k_belief, config, inputs, params, inputs.intent_probs, inputs.style_probs, True
        )
        _, plain = belief_lib.sample_scenarios(
            k_belief, config, inputs, params, inputs.intent_probs, inputs.style_probs, False
        )
        legal = cid_model.legal_actions(config, params, jax.tree.map(lambda a: a[0], states))
        return legal, states, weights, plain

    return fn


@pytest.fixture(scope="module")
def root_weights(planner):
    """(key, inputs, weights [K]) -> the search's renormalised root weights (`search_init`)."""
    config = planner.config

    @jax.jit
    def fn(key, inputs, weights):
        params = belief_lib.make_params(config, inputs, inputs.style_probs)
        states, _ = belief_lib.sample_scenarios(
            key, config, inputs, params, inputs.intent_probs, inputs.style_probs, True
        )
        s = search_init(key, despot_model(config), config.search, params, states, weights)
        return s.root_weights

    return fn


@pytest.fixture(scope="module")
def paths(planner):
    """(key, inputs, actions int32[value_steps]) -> per scenario [K]: rewards [T], weight
    ratios [T], terminal [T], leaf values [T], the root's upper bound; the ego takes
    `actions[t]` when legal (else LANE_KEEP), the exo noise comes from the proposal."""
    config = planner.config

    @jax.jit
    def fn(key, inputs, actions):
        params = belief_lib.make_params(config, inputs, inputs.style_probs)
        k_belief, k_path = jax.random.split(key)
        states, _ = belief_lib.sample_scenarios(
            k_belief, config, inputs, params, inputs.intent_probs, inputs.style_probs, True
        )

        def path(key, root):
            def body(s, xs):
                k, a = xs
                a = jnp.where(cid_model.legal_actions(config, params, s)[a], a, Action.LANE_KEEP)
                out = cid_model.step(config, params, k, s, a, use_proposal=True)
                leaf = cid_model.leaf_value(config, params, out.state)
                return out.state, (out.reward, out.weight_ratio, out.state.terminal, leaf)

            keys = jax.random.split(key, actions.shape[0])
            _, rows = jax.lax.scan(body, root, (keys, actions))
            return rows, cid_model.upper_bound(config, params, root)

        keys = jax.random.split(k_path, config.search.num_scenarios)
        return jax.vmap(path)(keys, states)

    return fn


@pytest.fixture(scope="module")
def filter_step():
    return jax.jit(bf.update_filter)


# ---------------------------------------------------------------- model invariants


@pytest.fixture(scope="module")
def act_max_likelihood():
    return jax.jit(make_planner("max-likelihood").act)


@FEW
@given(spec=scene_st, seed=st.integers(0, 2**31 - 1))
def test_max_likelihood_planner_chooses_a_legal_action(act_max_likelihood, roots, spec, seed):
    inputs = build(spec)
    key = jax.random.key(seed)
    command, _, info = act_max_likelihood(key, (), inputs)
    legal = np.asarray(roots(key, inputs)[0])
    action = int(info["action"])
    assert int(command.action) == action
    assert 0 <= action < NUM_ACTIONS and legal[action], (action, legal)
    returns = np.asarray(info["returns"])
    assert np.all(np.isneginf(returns[~legal]))
    assert np.all(np.isfinite(returns[legal])) and returns[action] == returns[legal].max()
    assert np.isfinite(float(command.speed_value)) and float(command.speed_value) >= 0.0


@pytest.mark.slow  # compiling the IS-DESPOT search takes about a minute on 2 cores
@FEW
@given(spec=scene_st, seed=st.integers(0, 2**31 - 1))
def test_planner_chooses_a_legal_action_with_ordered_bounds(act, roots, root_weights, spec, seed):
    inputs = build(spec)
    validate_inputs(inputs)
    key = jax.random.key(seed)
    command, _, info = act(key, (), inputs)
    legal = np.asarray(roots(key, inputs)[0])
    action = int(info["action"])
    assert int(command.action) == action
    assert 0 <= action < NUM_ACTIONS and legal[action], (action, legal)
    assert legal[Action.LANE_KEEP]
    q_lower, q_upper = np.asarray(info["q_lower"]), np.asarray(info["q_upper"])
    tol = 1e-3 * (1.0 + np.abs(q_upper))
    assert np.all(q_lower[legal] <= q_upper[legal] + tol[legal]), (q_lower, q_upper)
    assert np.all(np.isfinite(q_lower[legal]))
    # Ordered, unless regularisation pruned the root (its upper is then the default value).
    pruned = float(info["root_upper"]) == float(info["root_default"])
    assert pruned or float(info["root_lower"]) <= float(info["root_upper"]) + 1e-3 * (
        1.0 + abs(float(info["root_upper"]))
    )
    assert np.isfinite(float(command.speed_value)) and float(command.speed_value) >= 0.0
    assert np.isfinite(float(info["weight_sum"])) and float(info["weight_sum"]) > 0.0
    # The search renormalises the root scenarios' importance weights to sum to 1.
    weights = np.asarray(roots(key, inputs)[2])
    renormalised = np.asarray(root_weights(key, inputs, jnp.asarray(weights)))
    assert abs(float(renormalised.sum()) - 1.0) <= 1e-5
    np.testing.assert_allclose(renormalised, weights / weights.sum(), rtol=1e-5, atol=1e-7)


@FEW
@given(spec=scene_st, seed=st.integers(0, 2**31 - 1))
def test_root_importance_weights_are_positive_within_the_support(roots, planner, spec, seed):
    inputs = build(spec)
    _, states, weights, plain = roots(jax.random.key(seed), inputs)
    weights, plain = np.asarray(weights), np.asarray(plain)
    k = planner.config.search.num_scenarios
    assert np.all(np.isfinite(weights)) and np.all(weights > 0.0), weights
    np.testing.assert_array_equal(plain, np.full(k, 1.0 / k, np.float32))
    # Styles are only drawn within the belief's support (valid exo-vehicles).
    style = np.asarray(states.style)
    probs = np.asarray(inputs.style_probs)
    exo = np.asarray(inputs.obs.valid).copy()
    exo[0] = False
    drawn = np.take_along_axis(probs[None], style[..., None], -1)[..., 0]
    assert np.all(drawn[:, exo] > 0.0)


@FEW
@given(
    spec=scene_st,
    seed=st.integers(0, 2**31 - 1),
    actions=st.lists(st.integers(0, NUM_ACTIONS - 1), min_size=60, max_size=60),
)
def test_rewards_within_bounds_and_below_the_upper_bound(paths, planner, spec, seed, actions):
    config = planner.config
    assert config.value_steps == 60
    inputs = build(spec)
    (reward, ratio, terminal, leaf), upper = jax.tree.map(
        np.asarray, paths(jax.random.key(seed), inputs, jnp.asarray(actions, jnp.int32))
    )
    rw = config.reward
    gamma = config.discount
    # Every term is <= 0: lane -lane_weight d/d_max in [-lane_weight, 0], speed
    # speed_weight (v - v_max)/v_max in [-speed_weight, 0] (ego speed in [0, limit]),
    # collisions -collision_weight max((dist - d)^2, 1) per exo-vehicle with d >= 0, and
    # the arrival lane value at most the lane term over the value horizon.
    arrival = rw.lane_weight * sum(gamma**k for k in range(1, config.value_steps + 1))
    worst = (
        rw.lane_weight
        + rw.speed_weight
        + rw.collision_weight * max(rw.collision_distance**2, 1.0) * (V - 1)
        + arrival
    )
    assert np.all(np.isfinite(reward))
    assert np.all(reward <= 1e-4), reward.max()
    assert np.all(reward >= -worst - 1e-3), reward.min()
    # Terminal states stay put with reward 0.
    after = np.concatenate([np.zeros_like(terminal[:, :1]), terminal[:, :-1]], axis=1)
    assert np.all(reward[after] == 0.0)
    assert not np.any(terminal[:, :-1] & ~terminal[:, 1:]), "a terminal state resumed"
    # Importance ratios p/q are positive and finite (1 once terminal).
    assert np.all(np.isfinite(ratio)) and np.all(ratio > 0.0)
    assert np.all(ratio[after] == 1.0)
    # Leaf values and upper bounds are <= 0 (every reward term is).
    assert np.all(np.isfinite(leaf)) and np.all(leaf <= 1e-4)
    assert np.all(upper <= 1e-4)
    # The upper bound bounds the discounted return of any legal action sequence over the
    # span it covers (value_steps from the root).
    ret = np.sum(reward * gamma ** np.arange(reward.shape[1]), axis=1)
    assert np.all(ret <= upper + 1e-3 * (1.0 + np.abs(upper))), (ret, upper)


# ---------------------------------------------------------------- Bayes filter


@settings(max_examples=25, deadline=None, database=None)
@given(
    prior=st.lists(st.floats(0.05, 1.0), min_size=4, max_size=4).map(
        lambda w: (np.asarray(w) / np.sum(w)).tolist()
    ),
    phis=st.lists(
        st.lists(st.lists(st.floats(0.0, 1.0), min_size=4, max_size=4), min_size=V, max_size=V),
        min_size=6,
        max_size=6,
    ),
    updates=st.lists(st.lists(st.booleans(), min_size=V, max_size=V), min_size=6, max_size=6),
    present=st.lists(st.lists(st.booleans(), min_size=V, max_size=V), min_size=6, max_size=6),
    forgetting=st.floats(0.05, 1.0),
)
def test_bayes_filter_beliefs_stay_distributions(
    filter_step, prior, phis, updates, present, forgetting
):
    prior = np.asarray(prior, np.float32)
    state = bf.init_filter(prior, V)
    for phi, upd, pres in zip(phis, updates, present, strict=True):
        phi = np.asarray(phi, np.float32)
        upd, pres = np.asarray(upd), np.asarray(pres)
        fresh = np.asarray(state.num_updates) == 0
        state = filter_step(state, phi, prior, upd, pres, np.float32(forgetting))
        b = np.asarray(bf.belief(state))
        assert np.all(np.isfinite(b)) and np.all(b >= 0.0)
        np.testing.assert_allclose(b.sum(-1), 1.0, atol=1e-5)
        # Absent vehicles are back at the prior, with no updates counted.
        np.testing.assert_allclose(b[~pres], np.broadcast_to(prior, b[~pres].shape), rtol=1e-5)
        assert np.all(np.asarray(state.num_updates)[~pres] == 0)
        # The first update of a fresh vehicle is its (floored, normalised) phi.
        first = fresh & upd & pres
        floored = np.maximum(phi, bf.PROB_FLOOR)
        expected = floored / floored.sum(-1, keepdims=True)
        np.testing.assert_allclose(b[first], expected[first], rtol=1e-4, atol=1e-6)


# ---------------------------------------------------------------- validate_inputs


@FEW
@given(
    spec=scene_st.filter(lambda s: len(s["exos"]) >= 1),
    which=st.integers(0, V - 2),
    field=st.sampled_from(["intent_probs", "style_probs"]),
    scale=st.one_of(st.floats(0.5, 0.99), st.floats(1.01, 2.0)),
)
def test_validate_inputs_accepts_distributions_and_rejects_bad_rows(spec, which, field, scale):
    inputs = build(spec)
    validate_inputs(inputs)  # valid beliefs pass
    validate_inputs(jax.tree.map(np.asarray, inputs), num_vehicles=V)
    probs = np.asarray(getattr(inputs, field)).copy()
    # The ego's row and the rows of absent vehicles are ignored.
    ignored = probs.copy()
    ignored[0] *= scale
    ignored[len(spec["exos"]) + 1 :] *= scale
    validate_inputs(inputs.replace(**{field: jnp.asarray(ignored)}))
    # A valid exo-vehicle's row that does not sum to 1 is rejected, naming the field.
    vehicle = 1 + which % len(spec["exos"])
    probs[vehicle] *= scale
    with pytest.raises(ValueError, match=field):
        validate_inputs(inputs.replace(**{field: jnp.asarray(probs)}))
    negative = np.asarray(getattr(inputs, field)).copy()
    negative[vehicle, 1] += negative[vehicle, 0] + 0.25  # still sums to 1
    negative[vehicle, 0] = -0.25
    with pytest.raises(ValueError, match=field):
        validate_inputs(inputs.replace(**{field: jnp.asarray(negative)}))


# ---------------------------------------------------------------- loaders


track_st = st.fixed_dictionaries(
    {
        "frames": st.integers(13, 60),
        "first_frame": st.integers(0, 500),
        "lane": st.integers(1, 3),
        "y0": st.floats(0.0, 500.0),
        "dy": st.lists(st.floats(0.0, 6.0), min_size=60, max_size=60),
        "dx": st.lists(st.floats(-0.3, 0.3), min_size=60, max_size=60),
    }
)


@settings(max_examples=20, deadline=None, database=None)
@given(tracks=st.lists(track_st, min_size=1, max_size=3))
def test_ngsim_loader_returns_the_written_trajectories(tmp_path_factory, tracks):
    """A CSV of lane-keeping tracks (hypothesis rows, feet, 10 Hz) -> the windows hold the
    0.25 s-resampled displacements of exactly what was written."""
    lane_width = 3.6
    lane_centre_ft = {k: (k - 0.5) * lane_width / FEET for k in (1, 2, 3)}
    path = tmp_path_factory.mktemp("ngsim") / "tracks.csv"
    written = {}
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(NGSIM_COLUMNS))
        writer.writeheader()
        for vid, t in enumerate(tracks, start=1):
            n = t["frames"]
            frames = t["first_frame"] + np.arange(n)
            ly = t["y0"] + np.concatenate([[0.0], np.cumsum(t["dy"][: n - 1])])
            lx = lane_centre_ft[t["lane"]] + np.asarray(t["dx"][:n])
            written[vid] = (frames, lx, ly, t["lane"])
            for f, x, y in zip(frames, lx, ly, strict=True):
                row = dict.fromkeys(NGSIM_COLUMNS, 0)
                row.update(
                    Vehicle_ID=vid,
                    Frame_ID=int(f),
                    Local_X=float(x),
                    Local_Y=float(y),
                    Lane_ID=t["lane"],
                    Total_Frames=n,
                    Global_Time=int(f) * 100,
                )
                writer.writerow(row)
    out = load_ngsim(path, lane_width=lane_width)
    assert out.lane_width == pytest.approx(lane_width)
    assert out.gaps == 0
    assert np.all(out.intent == Intent.LANE_KEEP) and np.all(out.style == -1)
    assert out.windows.shape[1:] == (4, 5) and np.all(np.isfinite(out.windows))
    ratio = STEP_SECONDS / FRAME_SECONDS
    first_frame = min(int(w[0][0]) for w in written.values())
    for vid, (frames, lx, ly, lane) in written.items():
        grid = np.arange(frames[0], frames[-1] + 1e-9, ratio)
        mine = out.vehicle_id == vid
        assert mine.sum() == len(grid) - 4
        gy = np.interp(grid, frames, ly) * FEET  # along the road: our x
        gx = np.interp(grid, frames, lx)
        lateral = -gx * FEET  # Local_X grows to the right, our y to the left
        windows = out.windows[mine]
        idx = np.arange(len(grid) - 4)[:, None] + np.arange(4)[None, :]
        np.testing.assert_allclose(windows[..., 1], np.diff(gy)[idx], atol=2e-3)
        np.testing.assert_allclose(windows[..., 0], np.diff(lateral)[idx], atol=2e-3)
        # Lanes of other vehicles' Lane_IDs exist where they were observed; the lane centre
        # is the median Local_X of the samples of that lane.
        samples = np.concatenate([w[1] for w in written.values() if w[3] == lane])
        centre = np.median(samples)
        d_center = np.clip((centre - gx) * FEET, -0.5 * lane_width, 0.5 * lane_width)
        np.testing.assert_allclose(windows[..., 4], d_center[1:][idx], atol=2e-3)
        t_end = (grid[4:] - first_frame) * FRAME_SECONDS
        np.testing.assert_allclose(out.t_end_s[mine], t_end, atol=1e-3)


json_st = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**62), 2**62)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=20),
    lambda children: (
        st.lists(children, max_size=5) | st.dictionaries(st.text(max_size=10), children, max_size=5)
    ),
    max_leaves=30,
)


@settings(max_examples=25, deadline=None, database=None)
@given(obj=json_st, sort_keys=st.booleans())
def test_atomic_json_round_trip(tmp_path_factory, obj, sort_keys):
    folder = tmp_path_factory.mktemp("json")
    path = folder / "out.json"
    path.write_text("old content")
    atomic_write_json(path, obj, sort_keys=sort_keys)
    assert json.loads(path.read_text(encoding="utf-8")) == obj
    assert sorted(p.name for p in folder.iterdir()) == ["out.json"]  # no temporary left
