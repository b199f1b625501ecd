"""The agent (inference plus planner) driven from outside cidjax's world."""

import subprocess
import sys
import textwrap

import jax.numpy as jnp
import pytest

from cidjax.interface import Observation
from cidjax.planning import make_agent
from cidjax.road import make_road

# A plain Python loop, as a simulator or a car's perception would call the agent: it
# builds the observations by hand (a slow car swerving ahead of the ego) and never
# imports cidjax.world.
OUTSIDE_LOOP = textwrap.dedent(
    """
    import sys
    import jax
    import numpy as np
    from cidjax.interface import EgoCommand, Observation
    from cidjax.planning import make_agent
    from cidjax.road import make_road
    from cidjax.types import Action

    road = make_road(2, length=400.0, goal_x=350.0, dest_lane=0)
    agent = make_agent("cid", num_vehicles=4, num_scenarios=8, num_trials=2)
    act = jax.jit(agent.act)
    state = agent.init(road, jax.random.PRNGKey(0))
    ego_x, ego_v = 0.0, 10.0
    commands = []
    for t in range(6):
        exo_x = 30.0 + 5.0 * 0.25 * t
        exo_y = 1.5 + 0.6 * np.sin(2.0 * t)            # laterally erratic
        obs = Observation.of_vehicles(
            road, x=[ego_x, exo_x, 0.0, 0.0], y=[1.5, exo_y, 0.0, 0.0],
            speed=[ego_v, 5.0, 0.0, 0.0], valid=[True, True, False, False], time_s=0.25 * t,
        )
        command, state, info = act(jax.random.PRNGKey(t), state, obs)
        assert isinstance(command, EgoCommand)
        assert int(command.action) in [int(a) for a in Action], command
        np.testing.assert_allclose(np.asarray(info["style_probs"])[1].sum(), 1.0, atol=1e-4)
        commands.append((int(command.action), int(command.speed_mode), float(command.speed_value)))
        ego_x += ego_v * 0.25
    # The history holds the last five observed positions of the exo-vehicle.
    np.testing.assert_allclose(
        np.asarray(state.history_x)[:, 1], [30.0 + 1.25 * t for t in range(1, 6)], rtol=1e-6
    )
    # Same keys, same observations: the same commands.
    state = agent.init(road, jax.random.PRNGKey(0))
    ego_x = 0.0
    for t in range(6):
        exo_x = 30.0 + 5.0 * 0.25 * t
        exo_y = 1.5 + 0.6 * np.sin(2.0 * t)
        obs = Observation.of_vehicles(
            road, x=[ego_x, exo_x, 0.0, 0.0], y=[1.5, exo_y, 0.0, 0.0],
            speed=[ego_v, 5.0, 0.0, 0.0], valid=[True, True, False, False], time_s=0.25 * t,
        )
        command, state, _ = act(jax.random.PRNGKey(t), state, obs)
        got = (int(command.action), int(command.speed_mode), float(command.speed_value))
        assert got == commands[t], (t, got, commands[t])
        ego_x += ego_v * 0.25
    world = sorted(m for m in sys.modules if m.startswith("cidjax.world"))
    assert not world, world
    print("commands", commands)
    """
)


def test_cid_agent_driven_by_a_plain_python_loop_without_the_world():
    done = subprocess.run(
        [sys.executable, "-c", OUTSIDE_LOOP], capture_output=True, text=True, timeout=900
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert "commands" in done.stdout


@pytest.fixture(scope="module")
def reactive_agent():
    return make_agent("reactive", num_vehicles=3)


def test_first_observation_fills_the_history_at_constant_speed(reactive_agent):
    road = make_road(2)
    obs = Observation.of_vehicles(road, x=[0.0, 20.0, 40.0], y=[1.5, 4.5, 1.5], speed=[8, 4, 0])
    state = reactive_agent.observe(reactive_agent.init(road), obs)
    assert state.history_x.shape == (5, 3)
    assert jnp.allclose(state.history_x[:, 1], 20.0 - 4.0 * 0.25 * jnp.arange(4, -1, -1))
    assert jnp.all(state.history_y[:, 2] == 1.5) and jnp.all(state.history_valid)
    later = reactive_agent.observe(state, obs.replace(x=obs.x + 1.0))
    assert jnp.allclose(later.history_x[-1], obs.x + 1.0)
    assert jnp.allclose(later.history_x[:-1], state.history_x[1:])


def test_agent_rejects_observations_of_another_size(reactive_agent):
    road = make_road(2)
    obs = Observation.of_vehicles(road, x=[0.0, 20.0], y=[1.5, 1.5], speed=[8.0, 4.0])
    with pytest.raises(ValueError, match=r"shape \(2,\).*V=3 vehicle slots"):
        reactive_agent.act(None, reactive_agent.init(road), obs)


def test_make_agent_bad_input():
    with pytest.raises(ValueError, match="unknown planner 'nope'"):
        make_agent("nope")
    with pytest.raises(ValueError, match="num_vehicles must be a positive integer"):
        make_agent("reactive", num_vehicles=0)


def test_an_agent_with_two_second_style_windows_remembers_nine_poses():
    """The agent keeps the poses its classifiers' longest window needs (8 steps: 9 poses),
    fills them at constant speed, and hands the planner its usual 4-pose history."""
    import dataclasses

    import jax
    from flax import nnx

    from cidjax.inference.checkpoints import Classifier
    from cidjax.inference.models import ModelConfig, make_model
    from cidjax.inference.online import Classifiers

    config = ModelConfig(3, 4, hidden=8, head=8, window_steps=8)
    graphdef, weights = nnx.split(make_model(config, 0))
    style = Classifier(graphdef, weights, jnp.full(4, 0.25), jnp.float32(0.8), "style", 8)
    base = make_agent("reactive", num_vehicles=3)
    agent = dataclasses.replace(
        base, classifiers=Classifiers(intent=base.classifiers.intent, style=style)
    )
    assert agent.history_poses == 9 and base.history_poses == 5
    road = make_road(2)
    obs = Observation.of_vehicles(road, x=[0.0, 20.0, 40.0], y=[1.5, 4.5, 1.5], speed=[8, 4, 0])
    command, state, info = jax.jit(agent.act)(jax.random.key(0), agent.init(road), obs)
    assert state.history_x.shape == (9, 3)
    assert jnp.allclose(state.history_x[:, 1], 20.0 - 4.0 * 0.25 * jnp.arange(8, -1, -1))
    assert info["style_probs"].shape == (3, 4) and bool(jnp.isfinite(command.speed_value))
