"""`DrivingEnv`, the world behind Brax's `Env`: features, rewards, frozen ends, batching
through Brax's own training wrappers, bad input."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("brax")

from brax.envs.wrappers import training  # noqa: E402

import cidjax.world as world  # noqa: E402
from cidjax.interface import SpeedMode, lane_keep_policy  # noqa: E402
from cidjax.types import Action  # noqa: E402
from cidjax.world import env as world_env  # noqa: E402
from cidjax.world.brax_env import EGO_FEATURES, EXO_FEATURES, DrivingEnv  # noqa: E402
from cidjax.world.config import default_world_config  # noqa: E402
from cidjax.world.types import Outcome  # noqa: E402

# A short time limit keeps the episodes (and so the loops below) short.
WORLD = dataclasses.replace(default_world_config(), time_limit_s=8.0)


@pytest.fixture(scope="module")
def env():
    return DrivingEnv("adversarial", num_scenarios=4, seed=0, config=WORLD, max_exo=3)


@pytest.fixture(scope="module")
def jitted(env):
    return jax.jit(env.reset), jax.jit(env.step)


def test_observation_features(env):
    state = env.reset(jax.random.PRNGKey(1))
    world = state.pipeline_state
    obs = np.asarray(state.obs)
    assert obs.shape == (env.observation_size,) == (len(EGO_FEATURES) + 3 * len(EXO_FEATURES),)
    assert state.obs.dtype == jnp.float32
    road = world.road
    assert obs[0] == pytest.approx(float(world.speed[0] / road.speed_limit))
    assert obs[4] == pytest.approx(float((road.goal_x - world.x[0]) / road.length))
    exo = obs[len(EGO_FEATURES) :].reshape(3, len(EXO_FEATURES))
    # Slots hold the nearest valid exo-vehicles, nearest first; empty slots are zeros.
    x, y, valid = (np.asarray(a) for a in (world.x, world.y, world.valid))
    dist = np.hypot(x[1:] - x[0], y[1:] - y[0])[valid[1:]]
    expected = np.sort(dist)[:3]
    n = len(expected)
    got = np.hypot(exo[:n, 0] * 50.0, exo[:n, 1] * float(road.lane_width))
    np.testing.assert_allclose(got, expected, rtol=1e-5)
    assert (exo[:n, 5] == 1.0).all() and (exo[n:] == 0.0).all()


def test_action_to_command(env):
    world = env.reset(jax.random.PRNGKey(0)).pipeline_state
    for value, lane in ((0.9, Action.LEFT_LANE_CHANGE), (-0.5, Action.RIGHT_LANE_CHANGE),
                        (0.2, Action.LANE_KEEP)):  # fmt: skip
        command = env.command(jnp.array([value]), world.road)
        assert int(command.action) == lane
        assert int(command.speed_mode) == SpeedMode.TTC_DEFAULT
    fast = DrivingEnv("scenario-2", num_scenarios=1, config=WORLD, speed_control=True)
    assert fast.action_size == 2
    command = fast.command(jnp.array([0.0, 0.5]), world.road)
    assert int(command.speed_mode) == SpeedMode.TARGET_SPEED
    assert float(command.speed_value) == pytest.approx(0.75 * float(world.road.speed_limit))


def test_episode_rewards_and_frozen_end(env, jitted):
    reset, step = jitted
    state = reset(jax.random.PRNGKey(3))
    keep = jnp.zeros(1)
    speed_limit = float(state.pipeline_state.road.speed_limit)
    total, progress = 0.0, 0.0
    for _ in range(int(WORLD.time_limit_s / WORLD.step_s) + 2):
        state = step(state, keep)
        total += float(state.reward)
        progress += float(state.metrics["progress_m"])
        if float(state.done):
            break
    assert float(state.done) == 1.0
    outcome = int(state.pipeline_state.outcome)
    terminal = {
        Outcome.COLLISION: env.rewards.collision,
        Outcome.SUCCESS: env.rewards.success,
        Outcome.MISSED_DESTINATION: env.rewards.missed_destination,
        Outcome.TIMEOUT: env.rewards.timeout,
    }[outcome]
    # Lane keeping: no lane-change cost, so the return is progress plus the terminal term.
    assert total == pytest.approx(progress / (speed_limit * WORLD.step_s) + terminal, abs=1e-3)
    assert float(state.metrics["collision"]) == float(outcome == Outcome.COLLISION)
    # A finished episode stays as it is and earns nothing.
    after = step(state, jnp.ones(1))
    assert float(after.reward) == 0.0 and float(after.done) == 1.0
    jax.tree.map(np.testing.assert_array_equal, after.pipeline_state, state.pipeline_state)


def test_brax_training_wrappers_batch_like_single_episodes(env, jitted):
    """Brax's `wrap` (vmap, episode length, auto-reset) runs the env, and each row of the
    batch equals the same episode run alone."""
    reset, step = jitted
    wrapped = training.wrap(env, episode_length=100, action_repeat=1)
    keys = jax.random.split(jax.random.PRNGKey(5), 3)
    actions = jnp.array([[0.0], [0.9], [-0.9]])
    batch = jax.jit(wrapped.reset)(keys)
    batch_step = jax.jit(wrapped.step)
    singles = [reset(k) for k in keys]
    for _ in range(4):
        batch = batch_step(batch, actions)
        singles = [step(s, a) for s, a in zip(singles, actions, strict=True)]
    for i, single in enumerate(singles):
        np.testing.assert_allclose(batch.obs[i], single.obs, rtol=1e-5, atol=1e-6)
        assert float(batch.reward[i]) == pytest.approx(float(single.reward), abs=1e-5)
    assert batch.info["steps"].tolist() == [4.0, 4.0, 4.0]
    # Brax's evaluator adds a metric of its own; a step must keep it (the carry of its scan).
    evaluated = training.EvalWrapper(wrapped)
    state = jax.jit(evaluated.reset)(keys)
    assert set(jax.jit(evaluated.step)(state, actions).metrics) == set(state.metrics)


def test_bad_input(env):
    with pytest.raises(ValueError, match=r"action must have shape \(1,\)"):
        env.step(env.reset(jax.random.PRNGKey(0)), jnp.zeros(2))
    with pytest.raises(ValueError, match="max_exo must be in 1.."):
        DrivingEnv("scenario-1", num_scenarios=1, config=WORLD, max_exo=WORLD.max_vehicles)
    with pytest.raises(ValueError, match="num_scenarios must be >= 1"):
        DrivingEnv("scenario-1", num_scenarios=0)
    with pytest.raises(ValueError, match="no-such-scenario"):
        DrivingEnv("no-such-scenario", num_scenarios=1, config=WORLD)


def test_same_seed_same_bank():
    a = DrivingEnv("adversarial", num_scenarios=3, seed=2, config=WORLD)
    b = DrivingEnv("adversarial", num_scenarios=3, seed=2, config=WORLD)
    jax.tree.map(np.testing.assert_array_equal, a.bank, b.bank)


def test_world_policy_records_the_episode_the_env_plays(env):
    """`world_policy` turns an env-level policy into a world `PolicyFn`: a policy that
    always answers lane keep records the same episode as the world's lane keeping."""
    scenario = jax.tree.map(lambda leaf: leaf[1], env.bank)
    key = jax.random.PRNGKey(4)
    keep = env.world_policy(lambda obs, key: jnp.zeros(1))
    ours = world.rollout(key, scenario, WORLD, keep, num_steps=12)
    theirs = world.rollout(key, scenario, WORLD, lane_keep_policy, num_steps=12)
    jax.tree.map(np.testing.assert_array_equal, ours, theirs)
    # The policy sees the env's observation vector.
    seen = []
    env.world_policy(lambda obs, key: seen.append(obs.shape) or jnp.zeros(1))(
        key, world_env.observe(env.reset(key).pipeline_state)
    )
    assert seen == [(env.observation_size,)]
