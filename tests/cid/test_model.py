"""The CID POMDP model on hand-made states: predictor, eq. 3, reward, proposal, belief."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cidjax import trajectory
from cidjax.cid import belief, model
from cidjax.cid.config import config_from_dict, load_config, with_settings
from cidjax.types import STEP_SECONDS, Action, Intent

from .scenes import scene

CFG = config_from_dict(dict(num_scenarios=16, depth=8, num_trials=4, max_nodes=64))
N, LON, LAT, BOTH = [1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]


def _root(inputs, intent=None, style=None):
    params = belief.make_params(CFG, inputs, inputs.style_probs)
    intent = jnp.argmax(inputs.intent_probs, -1) if intent is None else jnp.asarray(intent)
    style = jnp.argmax(inputs.style_probs, -1) if style is None else jnp.asarray(style)
    return params, belief.root_state(inputs, params, intent, style)


def test_predictor_polynomials_meet_boundary_conditions():
    # The lateral quintic and longitudinal quartic the predictor fits, at t=0 and t=t1.
    lat = trajectory.quintic(1.2, 0.3, -0.1, 4.5, 2.5)
    d0, v0, a0 = trajectory.evaluate_quintic(lat, 0.0)
    d1, v1, a1 = trajectory.evaluate_quintic(lat, 2.5)
    np.testing.assert_allclose([d0, v0, a0], [1.2, 0.3, -0.1], atol=1e-5)
    np.testing.assert_allclose([d1, v1, a1], [4.5, 0.0, 0.0], atol=1e-4)
    end_v = trajectory.ttc_end_speed(5.0, 20.0, CFG.predictor.a_max, 10.0, 13.0)
    end_a = trajectory.ttc_end_acceleration(end_v, 8.0, CFG.predictor.longitudinal_time)
    lon = trajectory.quartic(50.0, 8.0, 0.5, end_v, end_a, CFG.predictor.longitudinal_time)
    s0, sv0, sa0 = trajectory.evaluate_quartic(lon, 0.0)
    _, sv1, sa1 = trajectory.evaluate_quartic(lon, CFG.predictor.longitudinal_time)
    np.testing.assert_allclose([s0, sv0, sa0], [50.0, 8.0, 0.5], atol=1e-5)
    np.testing.assert_allclose([sv1, sa1], [end_v, end_a], atol=1e-4)


def test_model_step_follows_the_polynomials_and_eq3():
    inputs = scene([(50.0, 1.5, 10.0), (80.0, 1.5, 6.0), (40.0, 4.5, 9.0)])
    params, root = _root(inputs)
    (x, y, speed, _, _, _), v1 = model.predict(CFG, params, root)
    # Ego: leader = vehicle 1 (gap 80-50-4.5 = 25.5 m), normal -> d_safe = ego_d_safe.
    expected_ego = min(13.0, np.sqrt(6.0**2 + 2 * CFG.ego.a_max * (25.5 - CFG.ego.d_safe)))
    np.testing.assert_allclose(v1[0], expected_ego, rtol=1e-5)
    # Vehicles 1 and 2 have no leader -> their v_max: the speed they drive at now.
    np.testing.assert_allclose(v1[1:], [6.0, 9.0], rtol=1e-6)
    # Exo: one step of the quartic toward (v1, eq. 4) from (x, v, a=0).
    t1 = CFG.predictor.longitudinal_time
    a1 = (v1 - root.speed) / t1
    lon = trajectory.quartic(root.x, root.speed, root.accel, v1, a1, t1)
    ex, ev, _ = trajectory.evaluate_quartic(lon, STEP_SECONDS)
    np.testing.assert_allclose(x[1:], ex[1:], rtol=1e-6)
    np.testing.assert_allclose(speed[1:], ev[1:], rtol=1e-6)
    # Ego: its own quartic (t1 = ego_longitudinal_time), within the actuator limits.
    t1e = CFG.ego.longitudinal_time
    ego = trajectory.quartic(50.0, 10.0, 0.0, v1[0], (v1[0] - 10.0) / t1e, t1e)
    _, ev0, _ = trajectory.evaluate_quartic(ego, STEP_SECONDS)
    ev0 = np.clip(ev0, 10.0 - CFG.ego.max_decel * STEP_SECONDS, 10.0 + CFG.ego.max_accel * 0.25)
    np.testing.assert_allclose(speed[0], min(float(ev0), 13.0), rtol=1e-5)
    np.testing.assert_allclose(x[0], 50.0 + 0.5 * (10.0 + speed[0]) * STEP_SECONDS, rtol=1e-6)
    np.testing.assert_allclose(y, root.y, atol=1e-5)  # everyone keeps the lane centre
    # The end speed respects eq. 3 for every vehicle when the gap is short too.
    close = scene([(50.0, 1.5, 10.0), (60.0, 1.5, 4.0)], styles=[N, LON])
    params, root = _root(close)
    v1, leader, d_safe = model.end_speeds(CFG, params, root)
    assert int(leader.index[0]) == 1 and int(leader.index[1]) == -1
    np.testing.assert_allclose(d_safe[0], CFG.ego.d_safe + CFG.ego.d_safe_lon_erratic)
    np.testing.assert_allclose(d_safe[1], CFG.predictor.exo_d_safe[1])
    gap = 10.0 - 4.5
    radicand = 16 + 2 * CFG.ego.a_max * (gap - float(d_safe[0]))
    np.testing.assert_allclose(v1[0], np.sqrt(max(0.0, radicand)))


def test_lane_keepers_keep_their_offset_and_lane_changers_reach_the_centre():
    """Predicted y over 2 s: a LANE_KEEP car 0.6 m off its lane centre stays 0.6 m off
    (people hold an offset); a car with a RIGHT intent arriving in lane 1 above its centre
    and the ego (0.4 m off) go to the centre."""
    inputs = scene([(50.0, 1.9, 10.0), (80.0, 2.1, 6.0), (110.0, 5.1, 8.0)], num_lanes=3)
    _, root = _root(inputs, intent=[Intent.LANE_KEEP, Intent.LANE_KEEP, Intent.RIGHT_LANE_CHANGE])
    params, _ = _root(inputs)
    state = root
    for k in range(8):
        state = model.step(
            CFG, params, jax.random.PRNGKey(k), state, Action.LANE_KEEP, noise=False
        ).state
    np.testing.assert_allclose(float(state.y[1]), 2.1, atol=1e-3)
    np.testing.assert_allclose(float(state.y[2]), 4.5, atol=0.05)
    np.testing.assert_allclose(float(state.y[0]), 1.5, atol=0.05)


def test_ego_safe_distance_grows_with_believed_erratic_ness():
    speeds = []
    for style in (N, LON, LAT, BOTH):
        inputs = scene([(50.0, 1.5, 10.0), (75.0, 1.5, 8.0)], styles=[N, style])
        params, root = _root(inputs)
        speeds.append(float(model.end_speeds(CFG, params, root)[0][0]))
    assert speeds[0] > speeds[2] > speeds[3]
    assert speeds[0] > speeds[1] > speeds[3]


def test_lateral_threat_rule_is_off_only_above_one():
    """A slow car in the next lane believed laterally erratic with P = 1.0 (what the
    filter's float32 beliefs reach) caps the ego's lane speed at its speed, also at the
    threshold 1.0; only a threshold above 1 turns the rule off."""
    inputs = scene([(50.0, 1.5, 10.0), (62.0, 4.5, 5.0)], styles=[N, LAT])
    params, root = _root(inputs)
    assert float(params.lat_erratic[1]) == 1.0
    for threshold, expected in ((0.5, 5.0), (1.0, 5.0), (1.01, 13.0)):
        cfg = with_settings(CFG, dict(lateral_threat_probability=threshold))
        assert float(model.lane_speed(cfg, params, root)) == pytest.approx(expected), threshold
    with pytest.raises(ValueError, match="lateral_threat_probability must be >= 0"):
        config_from_dict(dict(lateral_threat_probability=-0.1))


def test_reward_terms_match_the_paper():
    cfg = CFG
    # 3 lanes, destination lane 0, ego in lane 2 at 6 m/s, v_max 12: no collision.
    inputs = scene([(50.0, 7.5, 6.0), (90.0, 1.5, 6.0)], num_lanes=3, speed_limit=12.0)
    params, root = _root(inputs)
    r, hit = model.reward(cfg, params, root)
    assert not bool(hit)
    np.testing.assert_allclose(r, -100.0 * 2 / 2 + 20.0 * (6.0 - 12.0) / 12.0, rtol=1e-6)
    # Collision: exo 3 m ahead in the same lane (boxes overlap), d = 3 -> max(1, 1) = 1.
    inputs = scene([(50.0, 1.5, 12.0), (53.0, 1.5, 6.0)], speed_limit=12.0)
    params, root = _root(inputs)
    r, hit = model.reward(cfg, params, root)
    assert bool(hit)
    np.testing.assert_allclose(r, -1000.0 * 1.0, rtol=1e-6)
    # d = 1.5 m -> -1000 (4 - 1.5)^2 = -6250, plus speed term 20 (6 - 12) / 12 = -10.
    inputs = scene([(50.0, 1.5, 6.0), (51.5, 1.5, 6.0)], speed_limit=12.0)
    params, root = _root(inputs)
    r, _ = model.reward(cfg, params, root)
    np.testing.assert_allclose(r, -6250.0 - 10.0, rtol=1e-6)
    # Side by side in adjacent lanes (3 m apart, boxes do not overlap): no collision.
    inputs = scene([(50.0, 1.5, 12.0), (50.0, 4.5, 12.0)], speed_limit=12.0)
    params, root = _root(inputs)
    r, hit = model.reward(cfg, params, root)
    assert not bool(hit)
    np.testing.assert_allclose(r, 0.0, atol=1e-6)


def test_collisions_use_oriented_boxes_like_the_world():
    """A car turning into the next lane reaches past its axis-aligned box: the model's
    test is the world's oriented-rectangle test."""
    # Ego at 10 m/s with 2 m/s lateral speed (11.3 degrees), exo 3.75 m to the side and
    # 4.3 m ahead: the axis-aligned boxes are 0.15 m apart, the turned ego's corner is in.
    inputs = scene([(50.0, 1.5, 10.0), (54.3, 5.25, 10.0)], speed_limit=12.0)
    params, root = _root(inputs)
    root = root.replace(lat_speed=root.lat_speed.at[0].set(2.0), y=root.y.at[0].set(3.3))
    exact = with_settings(CFG, dict(collision_margin=0.0))
    hit, _ = model.collisions(exact, params, root)
    assert bool(hit[1])
    straight = root.replace(lat_speed=root.lat_speed * 0.0)
    assert not bool(model.collisions(exact, params, straight)[0][1])


def test_the_collision_margin_grows_the_ego_box():
    """A near miss by 0.3 m is a hit with a 0.5 m margin and not without one."""
    inputs = scene([(50.0, 1.5, 10.0), (54.8, 1.5, 10.0)], speed_limit=12.0)  # 0.3 m gap
    params, root = _root(inputs)
    for margin, expected in ((0.0, False), (0.2, False), (0.5, True)):
        cfg = with_settings(CFG, dict(collision_margin=margin))
        assert bool(model.collisions(cfg, params, root)[0][1]) is expected


def test_lane_change_conflict_scores_the_first_overlap():
    """The leaf check of a lane change under way: a car beside in the target lane costs
    the paper's collision term at the first overlapping step; no change, no car, or a car
    in the ego's own lane cost nothing."""
    cfg = with_settings(CFG, dict(leaf_conflict_steps=8))
    n = cfg.leaf_conflict_steps
    # Both at the speed limit, so that the leaf value's speed profile is this one too.
    inputs = scene([(50.0, 1.5, 12.0), (50.0, 4.5, 12.0)], speed_limit=12.0)
    params, root = _root(inputs)
    ego_x = 50.0 + 12.0 * STEP_SECONDS * jnp.arange(1, n + 1, dtype=jnp.float32)
    ego_v = jnp.full((n,), 12.0)
    changing = root.replace(target_lane=root.target_lane.at[0].set(1))
    value = float(model.lane_change_conflict(cfg, params, changing, ego_x, ego_v))
    # Reference: step the same extrapolation by hand and find the first overlap.
    y_end = 4.5
    lat = trajectory.quintic(1.5, 0.0, 0.0, y_end, cfg.predictor.lane_change_time)
    expected = 0.0
    for j in range(1, n + 1):
        y, vy, _ = trajectory.evaluate_quintic(lat, j * STEP_SECONDS)
        state = changing.replace(
            y=changing.y.at[0].set(y), lat_speed=changing.lat_speed.at[0].set(vy)
        )
        hit, d = model.collisions(cfg, params, state)
        if bool(hit[1]):
            expected = -1000.0 * max((4.0 - float(d[1])) ** 2, 1.0) * cfg.discount ** (j - 1)
            break
    assert expected < 0.0
    np.testing.assert_allclose(value, expected, rtol=1e-4)
    assert float(model.lane_change_conflict(cfg, params, root, ego_x, ego_v)) == 0.0
    alone = params.replace(valid=params.valid.at[1].set(False))
    assert float(model.lane_change_conflict(cfg, alone, changing, ego_x, ego_v)) == 0.0
    # The same car in the ego's own lane, 30 m ahead: not part of the lane change.
    ahead = scene([(50.0, 1.5, 12.0), (80.0, 1.5, 12.0)], speed_limit=12.0)
    params_a, root_a = _root(ahead)
    changing_a = root_a.replace(target_lane=root_a.target_lane.at[0].set(1))
    assert float(model.lane_change_conflict(cfg, params_a, changing_a, ego_x, ego_v)) == 0.0
    # The leaf value includes the term only when leaf_conflict_steps > 0.
    with_check = float(model.leaf_value(cfg, params, changing))
    without = float(model.leaf_value(CFG, params, changing))
    np.testing.assert_allclose(with_check - without, value, rtol=1e-3)


def test_route_aware_lane_term():
    """route_lane_factor scales the lane term until route_lane_distance before the goal."""
    cfg = with_settings(CFG, dict(route_lane_factor=0.05, route_lane_distance=150.0))
    # Goal at 450 m: the ego in lane 1 (destination 0) at 6 m/s, v_max 12.
    for ego_x, factor in [(50.0, 0.05), (299.0, 0.05), (301.0, 1.0), (440.0, 1.0)]:
        inputs = scene([(ego_x, 4.5, 6.0), (ego_x - 40.0, 1.5, 6.0)], speed_limit=12.0)
        params, root = _root(inputs)
        r, _ = model.reward(cfg, params, root)
        np.testing.assert_allclose(r, -100.0 * factor - 10.0, rtol=1e-6)
        np.testing.assert_allclose(r, model.reward(CFG, params, root)[0] + 100.0 * (1 - factor))
    # The upper bound stays above every rollout when the factor switches on the way.
    inputs = scene([(290.0, 4.5, 12.0), (250.0, 1.5, 6.0)], speed_limit=12.0)
    params, root = _root(inputs)
    keys = jax.random.split(jax.random.key(5), 16)
    values, _ = jax.vmap(lambda k: model.rollout_value(cfg, params, k, root, cfg.depth))(keys)
    assert float(jnp.max(values)) <= float(model.upper_bound(cfg, params, root)) + 1e-4
    with pytest.raises(ValueError, match="route_lane_factor"):
        config_from_dict(dict(route_lane_factor=1.5))


def test_arriving_in_another_lane_keeps_its_lane_term():
    """Reaching goal_x (450 m) ends the episode; arriving one lane off the destination
    scores that lane's term for the rest of the value horizon, in the destination lane
    nothing more. The upper bound stays above every rollout that arrives off it."""
    key = jax.random.key(0)
    tail = sum(CFG.discount**j for j in range(1, CFG.value_steps))  # depth 1 after the step
    for ego_y, lanes_off in [(4.5, 1), (1.5, 0)]:
        inputs = scene([(448.0, ego_y, 12.0), (400.0, 1.5, 6.0)], speed_limit=12.0)
        params, root = _root(inputs)
        out = model.step(CFG, params, key, root, Action.LANE_KEEP, noise=False)
        assert bool(out.state.terminal) and float(out.state.x[0]) >= 450.0
        plain, _ = model.reward(CFG, params, out.state)
        np.testing.assert_allclose(out.reward, plain - 100.0 * lanes_off * tail, rtol=1e-5)
    inputs = scene([(430.0, 4.5, 12.0), (400.0, 1.5, 6.0)], speed_limit=12.0)
    params, root = _root(inputs)
    keys = jax.random.split(jax.random.key(5), 16)
    values, _ = jax.vmap(lambda k: model.rollout_value(CFG, params, k, root, CFG.depth))(keys)
    assert float(jnp.max(values)) <= float(model.upper_bound(CFG, params, root)) + 1e-4
    assert float(jnp.max(values)) < -100.0 * tail * CFG.discount**2  # it arrived off


def test_exo_target_lane_is_the_next_lane_centre_in_the_intent_direction():
    """A car with a RIGHT intent that has crossed into lane 1 from lane 2 (above lane 1's
    centre, 4.5 m) and moves right is arriving in lane 1, and so is one overshooting that
    centre by less than ARRIVAL_MARGIN (0.4 m); farther past it, it is heading for lane 0.
    A car that holds still near its centre waits to change, and one whose lateral speed
    grows starts to: both head for the next lane unless still ARRIVAL_APPROACH (0.3 m)
    short of the centre. LEFT mirrors it; a
    target off the road keeps the lane; KEEP keeps the lane."""
    keep, left, right = Intent.LANE_KEEP, Intent.LEFT_LANE_CHANGE, Intent.RIGHT_LANE_CHANGE
    cases = [  # (exo y m, its lateral motion over the history m, intent, target lane)
        (5.1, -0.3, right, 1),
        (4.2, -0.3, right, 1),
        (4.0, -0.3, right, 0),
        (3.9, 0.3, left, 1),
        (4.8, 0.3, left, 1),
        (5.0, 0.3, left, 2),
        (7.9, 0.3, left, 2),
        (1.2, -0.3, right, 0),
        (5.1, 0.0, keep, 1),
        (4.5, 0.0, right, 0),
        (4.2, 0.01, right, 0),
        (4.5, 0.0, left, 2),
        (4.9, 0.0, right, 1),
        (4.0, 0.0, left, 1),
        # Moving right 0.2 m with a growing lateral speed: starting to change, not arriving.
        (4.3, [0.2, 0.19, 0.15, 0.0], right, 0),
        (4.3, [0.2, 0.05, 0.01, 0.0], right, 1),
    ]
    for y, moved, intent, expected in cases:
        inputs = scene([(100.0, 1.5, 10.0), (120.0, y, 10.0)], num_lanes=3)
        if isinstance(moved, list):  # poses relative to y now, oldest first
            profile = jnp.asarray(moved)
        else:
            profile = moved * jnp.linspace(-1.0, 0.0, 4)
        history_y = inputs.history_y.at[:, 1].add(profile)
        _, root = _root(inputs.replace(history_y=history_y), intent=[Intent.LANE_KEEP, intent])
        assert int(root.target_lane[1]) == expected, (y, moved, intent)


def test_upper_bound_is_above_rollouts_and_steps_are_deterministic():
    inputs = scene([(50.0, 4.5, 10.0), (70.0, 1.5, 8.0)], styles=[N, BOTH])
    params, root = _root(inputs)
    ub = model.upper_bound(CFG, params, root)
    keys = jax.random.split(jax.random.key(3), 32)
    values, _ = jax.vmap(lambda k: model.rollout_value(CFG, params, k, root, CFG.depth))(keys)
    assert float(jnp.max(values)) <= float(ub) + 1e-4
    a = model.step(CFG, params, keys[0], root, Action.RIGHT_LANE_CHANGE)
    b = model.step(CFG, params, keys[0], root, Action.RIGHT_LANE_CHANGE)
    assert jax.tree.all(jax.tree.map(lambda u, v: bool(jnp.all(u == v)), a, b))
    assert int(a.state.target_lane[0]) == 0
    assert a.obs_key.dtype == jnp.int32


def test_illegal_actions_are_masked_by_the_road():
    inputs = scene([(50.0, 1.5, 10.0)], num_lanes=2)
    params, root = _root(inputs)
    assert model.legal_actions(CFG, params, root).tolist() == [True, True, False]
    inputs = scene([(50.0, 1.5, 10.0)], num_lanes=1)
    params, root = _root(inputs)
    assert model.legal_actions(CFG, params, root).tolist() == [True, False, False]


@pytest.mark.parametrize(
    ("other_x", "blocked"),
    [
        (48.8, True),  # centre 1.2 m behind: beside the ego (SUMO's cut-in, docs/sumo.md)
        (54.0, True),  # centre 4 m ahead: its rear is still beside the ego's front
        (44.0, True),  # 1.5 m from its front bumper to the ego's rear: closer than 2 m
        (43.0, False),  # 2.5 m behind
        (55.0, False),  # fully ahead
    ],
)
def test_a_lane_change_may_not_start_beside_a_car_in_the_target_lane(other_x, blocked):
    """Ego at x = 50 m in lane 0, one car in lane 1; both 4.5 m long, rear gap 2 m."""
    inputs = scene([(50.0, 1.5, 13.0), (other_x, 4.5, 11.2)], num_lanes=2)
    params, root = _root(inputs)
    gated = with_settings(CFG, {"lane_change_rear_gap": 2.0})
    assert model.legal_actions(gated, params, root).tolist() == [True, not blocked, False]
    assert model.legal_actions(CFG, params, root).tolist() == [True, True, False]


def test_a_car_beside_in_the_ego_lane_does_not_block_a_lane_change():
    inputs = scene([(50.0, 1.5, 13.0), (49.0, 1.5, 11.0)], num_lanes=2)
    params, root = _root(inputs)
    gated = with_settings(CFG, {"lane_change_rear_gap": 2.0})
    assert model.legal_actions(gated, params, root).tolist() == [True, True, False]


@pytest.mark.parametrize(
    ("lead_x", "lead_speed", "blocked"),
    [
        (61.0, 4.6, True),  # gap 6.5 m, closing 7.4 m/s: 4.2 m/s^2 needed
        (66.0, 4.6, False),  # gap 11.5 m: 2.4 m/s^2
        (61.0, 12.0, False),  # as fast as the ego: no braking
        (53.0, 12.0, True),  # its rear beside the ego's front
    ],
)
def test_a_lane_change_may_not_cut_in_behind_a_much_slower_car(lead_x, lead_speed, blocked):
    """Ego at x = 50 m, 12 m/s in lane 1; one car ahead in lane 0; both 4.5 m long; at
    most 4 m/s^2 of braking behind the target lane's car (normal-queue, human world)."""
    inputs = scene([(50.0, 4.5, 12.0), (lead_x, 1.5, lead_speed)], num_lanes=2)
    params, root = _root(inputs)
    gated = with_settings(CFG, {"lane_change_front_decel": 4.0})
    assert model.legal_actions(gated, params, root).tolist() == [True, False, not blocked]
    assert model.legal_actions(CFG, params, root).tolist() == [True, False, True]


@pytest.mark.parametrize(
    ("rear_x", "rear_speed", "blocked"),
    [
        (43.5, 7.2, True),  # 2.0 m behind, closing 7.2 m/s: 13 m/s^2 (human normal-dense ep 25)
        (25.0, 7.2, False),  # 20.5 m behind: 1.3 m/s^2
        (43.5, 0.5, False),  # as slow as the ego
        (48.0, 0.0, True),  # its front beside the ego's rear
    ],
)
def test_a_lane_change_may_not_cut_in_front_of_a_much_faster_car(rear_x, rear_speed, blocked):
    """Ego stopped at x = 50 m in lane 0 (0.5 m/s); one car behind in lane 1; both 4.5 m
    long; the follower may need at most 4 m/s^2 of braking (MOBIL's safety criterion)."""
    inputs = scene([(50.0, 1.5, 0.5), (rear_x, 4.5, rear_speed)], num_lanes=2)
    params, root = _root(inputs)
    gated = with_settings(CFG, {"lane_change_rear_decel": 4.0})
    assert model.legal_actions(gated, params, root).tolist() == [True, not blocked, False]
    assert model.legal_actions(CFG, params, root).tolist() == [True, True, False]


@pytest.fixture(scope="module")
def close_erratic():
    """Ego 7 m (centres) behind a longitudinally erratic car; a laterally erratic one ahead
    in the next lane."""
    inputs = scene(
        [(50.0, 1.5, 10.0), (57.0, 1.5, 8.0), (56.0, 4.5, 10.0)],
        styles=[N, LON, LAT],
        lateral_swing=0.3,
    )
    params, root = _root(inputs)
    return params, root


def _collision_estimates(cfg, params, root, use_proposal, n=2048):
    keys = jax.random.split(jax.random.key(11), n)

    def run(key):
        def body(s, k):
            out = model.step(cfg, params, k, s[0], Action.LANE_KEEP, use_proposal)
            return (out.state, s[1] * out.weight_ratio), None

        (final, ratio), _ = jax.lax.scan(body, (root, jnp.float32(1.0)), jax.random.split(key, 8))
        return final.collided.astype(jnp.float32), ratio

    return jax.jit(jax.vmap(run))(keys)


def test_proposal_raises_collisions_and_stays_unbiased(close_erratic):
    params, root = close_erratic
    hit_p, ratio_p = _collision_estimates(CFG, params, root, False)
    hit_q, ratio_q = _collision_estimates(CFG, params, root, True)
    np.testing.assert_allclose(ratio_p, 1.0)
    # Weights average to 1 under q (8-step path likelihood ratios; heavy-tailed).
    n = ratio_q.shape[0]
    assert abs(float(ratio_q.mean()) - 1.0) < 4 * float(ratio_q.std()) / np.sqrt(n)
    # q samples collisions far more often ...
    assert float(hit_q.mean()) > 5.0 * float(hit_p.mean()) + 0.01
    # ... while the weighted estimate of P(collision) agrees with plain Monte Carlo.
    p_mc = float(hit_p.mean())
    p_is = float((hit_q * ratio_q).mean())
    se = np.sqrt(p_mc * (1 - p_mc) / n + float((hit_q * ratio_q).var()) / n)
    assert abs(p_is - p_mc) < 4 * se, (p_is, p_mc, se)


def test_one_step_weights_average_to_one_under_q(close_erratic):
    params, root = close_erratic
    keys = jax.random.split(jax.random.key(2), 8192)
    out = jax.vmap(lambda k: model.step(CFG, params, k, root, Action.LANE_KEEP, True))(keys)
    ratio = np.asarray(out.weight_ratio, np.float64)
    mu_x, mu_y = model.noise_shift(CFG, params, root)
    assert float(mu_x[1]) < 0 and float(mu_y[2]) < 0  # braking in front, swerving right
    assert ratio.std() > 0.1
    assert abs(ratio.mean() - 1.0) < 4 * ratio.std() / np.sqrt(ratio.size)


def test_root_scenarios_weights_and_style_proposal():
    styles = [N, [0.9, 0.1, 0.0, 0.0], [0.5, 0.2, 0.2, 0.1]]
    inputs = scene([(50.0, 1.5, 10.0), (70.0, 1.5, 8.0), (60.0, 4.5, 9.0)], styles=styles)
    params = belief.make_params(CFG, inputs, inputs.style_probs)
    cfg = with_settings(CFG, dict(num_scenarios=4096))
    states, w = belief.sample_scenarios(
        jax.random.key(5), cfg, inputs, params, inputs.intent_probs, inputs.style_probs, True
    )
    assert states.x.shape == (4096, 3)
    np.testing.assert_allclose(float(w.sum()), 1.0, atol=0.05)
    erratic = np.asarray(states.style[:, 1] > 0)
    assert erratic.mean() > 0.2  # q: 0.1 * 0.7 + 0.3 = 0.37 instead of p = 0.1
    weighted = float(np.sum(np.asarray(w) * erratic))  # estimate of p = 0.1
    assert abs(weighted - 0.1) < 0.03
    assert np.all(np.asarray(states.style[:, 0]) == 0)
    _, w_plain = belief.sample_scenarios(
        jax.random.key(5), cfg, inputs, params, inputs.intent_probs, inputs.style_probs, False
    )
    np.testing.assert_allclose(w_plain, 1.0 / 4096)


def test_config_validation_and_loading():
    with pytest.raises(ValueError, match="num_scenarios must be an int >= 1"):
        config_from_dict(dict(num_scenarios=0))
    with pytest.raises(ValueError, match="num_scenarios"):
        load_config("cid", num_scenarios=-3)
    with pytest.raises(ValueError, match="unknown CID setting.*bogus"):
        config_from_dict({"bogus": 1})
    with pytest.raises(ValueError, match="sigma_lat must be 4 numbers"):
        config_from_dict(dict(sigma_lat=(0.1, 0.2)))
    with pytest.raises(FileNotFoundError, match="not found"):
        load_config("no-such-planner")
    with pytest.raises(ValueError, match="leaf_conflict_steps .* at most depth"):
        config_from_dict(dict(depth=4, leaf_conflict_steps=8))
    with pytest.raises(ValueError, match="leaf_conflict_steps must be an integer >= 0"):
        config_from_dict(dict(leaf_conflict_steps=-1))
    with pytest.raises(ValueError, match="lane_change_front_decel must be a finite number > 0"):
        config_from_dict(dict(lane_change_front_decel=0.0))
    shipped = load_config("cid")
    assert shipped.search.num_scenarios >= 100 and shipped.depth * STEP_SECONDS >= 5.0


def test_the_planner_models_the_nearest_vehicles_only():
    far_near = [(50.0, 1.5, 10.0), (200.0, 1.5, 8.0), (60.0, 4.5, 9.0), (45.0, 1.5, 10.0)]
    inputs = scene(far_near, styles=[N, LON, LAT, BOTH], num_vehicles=6)
    sub = belief.nearest_vehicles(inputs, 2)
    np.testing.assert_allclose(sub.obs.x, [50.0, 45.0, 60.0])
    np.testing.assert_allclose(sub.style_probs[1], BOTH)
    np.testing.assert_allclose(sub.history_x[:, 2], inputs.history_x[:, 2])
    assert belief.nearest_vehicles(inputs, 5) is inputs
    # Fewer valid vehicles than slots: the padding stays invalid.
    sub = belief.nearest_vehicles(inputs, 4)
    assert sub.obs.valid.tolist() == [True, True, True, True, False]


def test_a_nearer_lateral_threat_does_not_hide_a_slower_leader_in_the_lane():
    """The ego's end speed is the lower of eq. 3 behind its lane leader and behind its
    nearest lateral threat: a fast car believed laterally erratic in the next lane, 10 m
    ahead, must not hide a near-stopped car 30 m ahead in the ego's lane (highway-env
    merge-dense episode 14: a crashed car ahead, CID followed the threat into it)."""
    inputs = scene([(50.0, 1.5, 12.0), (80.0, 1.5, 1.0), (60.0, 4.5, 12.0)], styles=[N, N, LAT])
    params, root = _root(inputs)
    v1, leader, d_safe = model.end_speeds(CFG, params, root)
    behind_leader = np.sqrt(1.0 + 2 * CFG.ego.a_max * (30.0 - 4.5 - CFG.ego.d_safe))
    assert int(leader.index[0]) == 1
    np.testing.assert_allclose(v1[0], min(behind_leader, 13.0), rtol=1e-5)
    np.testing.assert_allclose(d_safe[0], CFG.ego.d_safe)
    # With the threat slower than what the leader allows, the threat sets the speed
    # (eq. 3 behind it, with the d_safe of a laterally erratic leader).
    slow = scene([(50.0, 1.5, 12.0), (80.0, 1.5, 12.0), (75.0, 4.5, 2.0)], styles=[N, N, LAT])
    params, root = _root(slow)
    v1, leader, d_safe = model.end_speeds(CFG, params, root)
    threat_d_safe = CFG.ego.d_safe + CFG.ego.d_safe_lat_erratic
    behind_threat = np.sqrt(4.0 + 2 * CFG.ego.a_max * (25.0 - 4.5 - threat_d_safe))
    assert int(leader.index[0]) == 2
    np.testing.assert_allclose(d_safe[0], threat_d_safe)
    np.testing.assert_allclose(v1[0], behind_threat, rtol=1e-5)


def test_a_car_changing_into_the_ego_lane_leads_the_ego():
    """A stopped car in the next lane, 30 m ahead, is the ego's leader when it changes
    into the ego's lane (intent RIGHT), not when it keeps its lane; and a car changing
    into its own lane's neighbour away from the ego is not (normal-dense episodes 4 and
    52: the ego drove up to a car merging in ahead until it crossed the line)."""
    vehicles = [(50.0, 1.5, 10.0), (80.0, 4.5, 0.0)]
    merging = scene(vehicles, intents=[[1, 0, 0], [0, 0, 1]], num_lanes=3)
    params, root = _root(merging)
    v1, leader, d_safe = model.end_speeds(CFG, params, root)
    assert int(leader.index[0]) == 1
    np.testing.assert_allclose(leader.gap[0], 30.0 - 4.5, rtol=1e-5)
    behind = np.sqrt(2 * CFG.ego.a_max * (30.0 - 4.5 - float(d_safe[0])))
    assert behind < 10.0
    np.testing.assert_allclose(v1[0], behind, rtol=1e-5)
    for intent in ([1, 0, 0], [0, 1, 0]):
        params, root = _root(scene(vehicles, intents=[[1, 0, 0], intent], num_lanes=3))
        _, leader, _ = model.end_speeds(CFG, params, root)
        assert int(leader.index[0]) == -1, intent
    # Less than MERGE_YIELD_GAP ahead of the ego's front, the changing car waits for the
    # ego (MOBIL's gap), so the ego does not wait for it.
    near = [(50.0, 1.5, 1.0), (50.0 + 4.5 + model.MERGE_YIELD_GAP - 0.5, 4.5, 0.0)]
    inputs = scene(near, intents=[[1, 0, 0], [0, 0, 1]], num_lanes=3)
    params, root = _root(inputs)
    _, leader, _ = model.end_speeds(CFG, params, root)
    assert int(leader.index[0]) == -1
    # ... unless it is already moving toward the ego's lane: then it leads at any gap.
    history_y = inputs.history_y.at[:, 1].add(jnp.asarray([0.3, 0.25, 0.15, 0.0]))
    params, root = _root(inputs.replace(history_y=history_y))
    _, leader, _ = model.end_speeds(CFG, params, root)
    assert int(leader.index[0]) == 1
