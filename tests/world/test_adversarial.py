"""The adversarial scenarios are dangerous for naive egos and survivable by a careful one.

Two reference policies written against `Observation` only (not the planners' baselines):
- `overtaking`: leaves its lane for an adjacent one when a slower vehicle is close ahead,
  returns to the destination lane when that lane is clear beside it (optimistic).
- `careful`: never passes: every vehicle ahead within 60 m in its own or an adjacent lane
  is followed with a 20 m safe distance (pessimistic).
"""

import functools

import jax.numpy as jnp
import numpy as np
import pytest

import cidjax.world as world
from cidjax import road as rd
from cidjax import trajectory as tj
from cidjax.interface import lane_keep_policy
from cidjax.types import Action
from cidjax.world import EgoCommand, Outcome, SpeedMode
from cidjax.world import scenarios as sc

EPISODES = 64


def _others(obs):
    return obs.valid & (jnp.arange(obs.x.shape[-1]) != 0)


def overtaking(key, obs):
    del key
    road = obs.road
    lanes = rd.lane_index(road, obs.y)
    me = lanes[0]
    gap_ahead = obs.x - obs.x[0]
    lead = tj.find_leader_in_lane(
        obs.x[0], obs.length[0], me, obs.x, obs.length, lanes, obs.speed, _others(obs)
    )
    blocked = (lead.gap < 30.0) & (lead.speed < 0.8 * road.speed_limit)
    left_ok = rd.left_lane_exists(road, obs.x[0], obs.y[0])
    go = jnp.where(left_ok, Action.LEFT_LANE_CHANGE, Action.RIGHT_LANE_CHANGE)
    dest_side = jnp.where(road.dest_lane > me, Action.LEFT_LANE_CHANGE, Action.RIGHT_LANE_CHANGE)
    dest_lane = me + jnp.where(road.dest_lane > me, 1, -1)
    beside = _others(obs) & (lanes == dest_lane) & (gap_ahead > -10.0) & (gap_ahead < 15.0)
    back = (me != road.dest_lane) & ~jnp.any(beside)
    settled = jnp.abs(rd.lane_center_y(road, obs.ego_target_lane) - obs.y[0]) < 0.3
    action = jnp.where(
        settled & back, dest_side, jnp.where(settled & blocked, go, Action.LANE_KEEP)
    )
    return EgoCommand.lane(action)


def careful(key, obs):
    del key
    road = obs.road
    lanes = rd.lane_index(road, obs.y)
    near = jnp.abs(lanes - lanes[0]) <= 1
    candidate = _others(obs) & near & (obs.x - obs.x[0] < 60.0)
    lead = tj.find_leader(obs.x[0], obs.length[0], obs.x, obs.length, obs.speed, candidate)
    speed = tj.ttc_end_speed(lead.speed, lead.gap, 2.0, 20.0, road.speed_limit)
    return EgoCommand(
        jnp.int32(Action.LANE_KEEP), jnp.int32(SpeedMode.TARGET_SPEED), speed.astype(jnp.float32)
    )


def _rates(config, policy, name):
    seeds = list(range(EPISODES))
    run = functools.partial(world.rollout_batch, config=config, agent=policy)
    rec = run(sc.episode_keys(seeds), sc.sample_suite(name, seeds, config))
    outcome = np.asarray(rec.outcome)
    return {
        "collision": float(np.mean(outcome == Outcome.COLLISION)),
        "success": float(np.mean(outcome == Outcome.SUCCESS)),
        "travel_time": float(np.mean(np.asarray(rec.travel_time_s)[outcome == Outcome.SUCCESS]))
        if np.any(outcome == Outcome.SUCCESS)
        else float("nan"),
    }


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "naive_collides"),
    [
        ("scenario-1", True),
        # Known shortfall (docs/world.md): neither naive policy collides with a single
        # longitudinally erratic vehicle; the ego's 20 Hz TTC loop brakes in time.
        ("scenario-2", False),
        ("scenario-3", True),
        ("scenario-4", True),
        ("scenario-5", True),
        ("adversarial", True),
    ],
)
def test_naive_egos_collide_and_careful_survives(config, name, naive_collides):
    naive = [_rates(config, p, name) for p in (lane_keep_policy, overtaking)]
    safe = _rates(config, careful, name)
    print(name, "lane-keep", naive[0], "overtaking", naive[1], "careful", safe)
    if naive_collides:
        assert max(r["collision"] for r in naive) >= 0.05, naive
    assert safe["collision"] <= 0.02, safe
    # Surviving by standing still does not count: the careful ego reaches the goal in its
    # destination lane (2026-12-18: 63 to 64 of 64 episodes in every suite).
    assert safe["success"] >= 0.95, safe
