"""The world's episodes: determinism, batching, ego control, episode ends, style data."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cidjax.world as world
from cidjax import road as rd
from cidjax.types import Action, Style
from cidjax.world import EgoCommand, Outcome, SpeedMode, env
from cidjax.world import scenarios as sc

BATCH = 64  # = conftest.BATCH (the jitted batch size)
STEPS = 200  # = conftest.STEPS


@pytest.fixture(scope="module")
def adversarial(run_batch):
    seeds = list(range(BATCH))
    suite = sc.sample_suite("adversarial", seeds)
    return seeds, suite, run_batch(sc.episode_keys(seeds), suite)


def test_record_shapes_and_contract(adversarial, config):
    _, _, rec = adversarial
    V, T = config.max_vehicles, STEPS + 1
    assert rec.x.shape == (BATCH, T, V) and rec.length.shape == (BATCH, V)
    assert rec.alive.shape == (BATCH, T) and rec.outcome.shape == (BATCH,)
    assert bool(jnp.all(rec.alive[:, 0])) and bool(jnp.all(rec.time_s[:, 0] == 0.0))
    assert bool(jnp.all(jnp.isfinite(rec.x))) and bool(jnp.all(jnp.isfinite(rec.y)))
    np.testing.assert_allclose(rec.time_s[0, 1], 0.25)
    # Once not alive, stays not alive and every field keeps its last value.
    alive = np.asarray(rec.alive)
    assert np.all(np.diff(alive.astype(int), axis=1) <= 0)
    for b in np.flatnonzero(~alive[:, -1]):
        last = int(alive[b].sum()) - 1
        np.testing.assert_array_equal(
            rec.x[b, last:], np.broadcast_to(rec.x[b, last], rec.x[b, last:].shape)
        )
        assert int(rec.outcome[b]) != Outcome.RUNNING
        np.testing.assert_allclose(rec.travel_time_s[b], rec.time_s[b, last])
    collided = np.asarray(rec.outcome) == Outcome.COLLISION
    assert np.all(np.asarray(rec.ego_collision).any(1) == collided)


def test_vmap_equals_single_runs(adversarial, run_single):
    seeds, suite, rec = adversarial
    keys = sc.episode_keys(seeds)
    for b in range(BATCH):
        one = run_single(keys[b], jax.tree.map(lambda a, i=b: a[i], suite))
        for name in ("x", "y", "speed", "intent", "style", "valid", "ego_collision", "outcome"):
            np.testing.assert_allclose(
                getattr(one, name), getattr(rec, name)[b], rtol=1e-5, atol=1e-4, err_msg=name
            )


def test_same_seed_same_episode_and_different_seed_differs(adversarial, run_single):
    seeds, suite, rec = adversarial
    again = sc.sample_scenario("adversarial", seeds[3])
    np.testing.assert_array_equal(again.x, suite.x[3])
    one = run_single(sc.episode_key(seeds[3]), again)
    two = run_single(sc.episode_key(seeds[3]), again)
    np.testing.assert_array_equal(one.x, two.x)
    np.testing.assert_array_equal(one.y, two.y)
    other = run_single(sc.episode_key(seeds[3] + 1000), again)
    assert not np.array_equal(one.y, other.y)


def test_lane_keeping_ego_is_challenged(adversarial):
    # Adversarial episodes must be dangerous for a naive ego: some collide within 60 s.
    _, _, rec = adversarial
    outcomes = np.asarray(rec.outcome)
    assert 1 <= np.sum(outcomes == Outcome.COLLISION) < BATCH


def _straight_state(config, step_fn, lanes=2, ego_lane=0, others=(), road=None):
    road = road or rd.make_road(lanes, length=700.0, goal_x=650.0, dest_lane=0)
    vehicles = [{"x": 20.0, "lane": ego_lane, "speed": 10.0}] + list(others)
    params = sc.build_scenario_params(road, vehicles, config)
    return env.reset(jax.random.PRNGKey(0), params, config)


def _run(step_fn, state, command, steps, key=0):
    outs = []
    for t in range(steps):
        state, out = step_fn(jax.random.fold_in(jax.random.PRNGKey(key), t), state, command)
        outs.append(out)
    return state, outs


def test_ego_lane_change_completes_under_lane_keep(config, step_fn):
    state = _straight_state(config, step_fn)
    state, out = step_fn(jax.random.PRNGKey(1), state, EgoCommand.lane(Action.LEFT_LANE_CHANGE))
    assert bool(out.action_executed) and int(state.ego_target_lane) == 1
    assert int(state.intent[0]) == Action.LEFT_LANE_CHANGE
    state, _ = _run(step_fn, state, EgoCommand.lane(Action.LANE_KEEP), 16)
    np.testing.assert_allclose(state.y[0], 4.5, atol=0.02)
    assert abs(float(state.lat_speed[0])) < 0.05
    assert int(state.intent[0]) == Action.LANE_KEEP


def test_forbidden_action_is_not_executed(config, step_fn):
    state = _straight_state(config, step_fn, lanes=1)
    for action in (Action.LEFT_LANE_CHANGE, Action.RIGHT_LANE_CHANGE):
        new, out = step_fn(jax.random.PRNGKey(1), state, EgoCommand.lane(action))
        assert not bool(out.action_executed)
        assert int(new.ego_target_lane) == 0
    _, out = step_fn(jax.random.PRNGKey(1), state, EgoCommand.lane(Action.LANE_KEEP))
    assert bool(out.action_executed)
    # A lane that has not begun yet is not there either.
    road = rd.make_road(2, lane_start_x=[0.0, 300.0], lane_end_x=[700.0, 700.0])
    state = _straight_state(config, step_fn, road=road)
    _, out = step_fn(jax.random.PRNGKey(1), state, EgoCommand.lane(Action.LEFT_LANE_CHANGE))
    assert not bool(out.action_executed)


def test_ttc_speed_rule_and_speed_modes(config, step_fn):
    # Free road: the ego speeds up to v_max (speed limit) and holds it.
    state = _straight_state(config, step_fn)
    free, _ = _run(step_fn, state, EgoCommand.lane(Action.LANE_KEEP), 40)
    np.testing.assert_allclose(free.speed[0], 13.0, atol=0.05)
    # TARGET_SPEED: converges to the commanded speed.
    slow = EgoCommand(jnp.int32(0), jnp.int32(SpeedMode.TARGET_SPEED), jnp.float32(5.0))
    target, _ = _run(step_fn, state, slow, 40)
    np.testing.assert_allclose(target.speed[0], 5.0, atol=0.05)
    # Behind a stopped car, eq. 3 stops the ego about d_safe behind it.
    stopped = {"x": 80.0, "lane": 0, "speed": 0.0, "desired_speed": 0.01}
    state = _straight_state(config, step_fn, others=[stopped])
    for d_safe, mode in (
        (config.ego.d_safe, SpeedMode.TTC_DEFAULT),
        (15.0, SpeedMode.SAFE_DISTANCE),
    ):
        command = EgoCommand(jnp.int32(0), jnp.int32(mode), jnp.float32(d_safe))
        end, outs = _run(step_fn, state, command, 120)
        gap = float(end.x[1] - end.x[0]) - 4.5
        assert not any(bool(o.ego_collision) for o in outs)
        # Eq. 3 approaches d_safe asymptotically (v1 = sqrt(2 a_max (gap - d_safe))).
        assert float(end.speed[0]) < 0.5 and d_safe - 1.0 < gap < d_safe + 1.0, (d_safe, gap)


def test_episode_ends(config, step_fn):
    road = rd.make_road(2, length=120.0, goal_x=60.0, dest_lane=0)
    state = sc.build_scenario_params(road, [{"x": 40.0, "lane": 0, "speed": 12.0}], config)
    state = env.reset(jax.random.PRNGKey(0), state, config)
    end, outs = _run(step_fn, state, EgoCommand.lane(Action.LANE_KEEP), 12)
    assert int(end.outcome) == Outcome.SUCCESS and 1.0 < float(end.travel_time_s) < 2.5
    assert not bool(outs[-1].alive)  # frozen afterwards
    road = rd.make_road(2, length=120.0, goal_x=60.0, dest_lane=1)
    state = sc.build_scenario_params(road, [{"x": 40.0, "lane": 0, "speed": 12.0}], config)
    end, _ = _run(step_fn, env.reset(jax.random.PRNGKey(0), state, config), EgoCommand.lane(0), 12)
    assert int(end.outcome) == Outcome.MISSED_DESTINATION
    # Rear-ending a stopped car is a collision.
    crash = [{"x": 20.0, "lane": 0, "speed": 12.0}, {"x": 30.0, "lane": 0, "speed": 0.0}]
    road = rd.make_road(2)
    state = env.reset(jax.random.PRNGKey(0), sc.build_scenario_params(road, crash, config), config)
    end, outs = _run(step_fn, state, EgoCommand.lane(0), 8)
    assert int(end.outcome) == Outcome.COLLISION and any(bool(o.ego_collision) for o in outs)


def test_style_switch_time(config, step_fn):
    erratic = {
        "x": 100.0,
        "lane": 1,
        "speed": 6.0,
        "style": "LATERALLY_ERRATIC",
        "style_after": "NORMAL",
        "switch_time_s": 2.0,
    }
    state = _straight_state(config, step_fn, others=[erratic])
    mid, _ = _run(step_fn, state, EgoCommand.lane(0), 4)
    assert int(mid.style[1]) == Style.LATERALLY_ERRATIC
    end, _ = _run(step_fn, mid, EgoCommand.lane(0), 6)
    assert int(end.style[1]) == Style.NORMAL


@pytest.mark.slow
def test_chunked_batch_equals_vmapped(adversarial, config):
    seeds, suite, rec = adversarial
    chunked = world.rollout_batch(
        sc.episode_keys(seeds), suite, config, num_steps=STEPS, chunk_size=16
    )
    np.testing.assert_allclose(chunked.x, rec.x, rtol=1e-5, atol=1e-4)
    np.testing.assert_array_equal(chunked.outcome, rec.outcome)


def test_a_car_swerving_toward_the_edge_stays_on_the_road(config, step_fn):
    """A normal car 0.6 m from the right edge moving toward it at 2.5 m/s (as after a
    laterally erratic swerve that switched to normal) would overshoot by about 1 m at the
    normal lateral limit; it stops at the edge and returns to its lane."""
    road = rd.make_road(1, length=700.0, goal_x=650.0, dest_lane=0)
    car = {"x": 80.0, "lane": 0, "speed": 8.0}
    state = _straight_state(config, step_fn, others=[car], road=road)
    state = state.replace(
        y=state.y.at[1].set(0.6),
        lat_speed=state.lat_speed.at[1].set(-2.5),
        lc_from_y=state.lc_from_y.at[1].set(1.5),
        lc_to_y=state.lc_to_y.at[1].set(1.5),
    )
    ys = []
    for t in range(16):
        state, _ = step_fn(jax.random.PRNGKey(t), state, EgoCommand.lane(Action.LANE_KEEP))
        ys.append(float(state.y[1]))
    assert min(ys) >= 0.0, ys
    np.testing.assert_allclose(ys[-1], 1.5, atol=0.1)


def test_a_car_stopped_at_its_lane_end_merges_into_a_free_lane(config, step_fn):
    """A normal car stopped 3 m before the end of its lane, with the next lane free, merges
    and drives on (it used to stay at the lane end, half in the next lane, for good)."""
    road = rd.make_road(2, length=700.0, lane_end_x=[200.0, 700.0], goal_x=650.0, dest_lane=1)
    stopped = {"x": 195.0, "lane": 0, "speed": 0.0}
    state = _straight_state(config, step_fn, ego_lane=1, others=[stopped], road=road)
    state = state.replace(x=state.x.at[0].set(20.0))
    state, _ = _run(step_fn, state, EgoCommand.lane(Action.LANE_KEEP), 60)
    assert float(state.y[1]) > 4.0, float(state.y[1])
    assert float(state.x[1]) > 205.0 and float(state.speed[1]) > 2.0
