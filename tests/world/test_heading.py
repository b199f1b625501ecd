"""A (nearly) stopped ego that still moves sideways must not turn its body across lanes."""

import jax
import jax.numpy as jnp
import numpy as np

from cidjax import road as rd
from cidjax.geometry import MAX_SLIP_HEADING
from cidjax.types import Action
from cidjax.world import EgoCommand, SpeedMode, env
from cidjax.world.scenarios import build_scenario_params


def test_stopped_ego_changing_lane_keeps_a_bounded_heading(config, step_fn):
    road = rd.make_road(num_lanes=2, dest_lane=0)
    vehicles = [{"x": 100.0, "lane": 0, "speed": 0.0}]
    scenario = build_scenario_params(road, vehicles, config, name="heading")
    state = env.reset(jax.random.PRNGKey(0), scenario, config)

    def hold_still(action):  # a planner's command: this lane action at 0 m/s
        return EgoCommand(
            action=jnp.int32(action),
            speed_mode=jnp.int32(SpeedMode.TARGET_SPEED),
            speed_value=jnp.float32(0.0),
        )

    command = hold_still(Action.LEFT_LANE_CHANGE)
    headings = []
    for t in range(6):
        state, _ = step_fn(jax.random.PRNGKey(t), state, command)
        command = hold_still(Action.LANE_KEEP)
        headings.append(float(state.heading[0]))
    assert float(state.speed[0]) < 0.1
    assert float(state.y[0]) > 0.5 * float(road.lane_width) + 0.1  # it did move sideways
    assert np.all(np.abs(headings) <= MAX_SLIP_HEADING + 1e-6), headings
