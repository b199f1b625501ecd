"""What an RL agent sees of cidjax's world and what it earns: the observation vector and
the reward terms shared by the Brax env (`cidjax.world.brax_env`) and the gymnasium env
(`cidjax.world.gymnasium_env`). Pure JAX, unbatched; no RL library needed.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from cidjax import road as rd
from cidjax.interface import EgoCommand, Observation, nearest_vehicle_indices
from cidjax.types import Action
from cidjax.world.types import Outcome, StepReport, WorldState

EGO_FEATURES = (
    "speed / speed_limit",
    "distance to lane centre / lane_width",
    "lane / num_lanes",
    "destination lane - lane",
    "(goal_x - x) / road length",
    "left lane exists",
    "right lane exists",
    "target lane - lane (a lane change under way)",
    "lateral speed (m/s)",
)
"""The ego's part of the observation, in order."""
EXO_FEATURES = (
    "dx / 50 m",
    "dy / lane_width",
    "(speed - ego speed) / speed_limit",
    "heading (rad)",
    "acceleration / 3 m/s^2",
    "valid",
)
"""Each exo-vehicle slot of the observation, in order (nearest first)."""
LANE_THRESHOLD = 1.0 / 3.0
"""|action[0]| above this commands a lane change (left if positive)."""


@dataclasses.dataclass(frozen=True)
class DrivingRewards:
    """Reward terms of `DrivingEnv` (per 0.25 s step unless said otherwise).

    Attributes:
        progress: times the ego's advance in x over `speed_limit * step_s` (1 per step
            at the speed limit).
        lane_change: for each lane-change command the road allowed (usually negative).
        collision, success, missed_destination, timeout: once, on the step that ends
            the episode with that outcome.
    """

    progress: float = 1.0
    lane_change: float = -0.1
    collision: float = -100.0
    success: float = 20.0
    missed_destination: float = -20.0
    timeout: float = 0.0


DEFAULT_REWARDS = DrivingRewards()
"""The reward terms the envs use unless given others."""


def observation_features(obs: Observation, max_exo: int) -> jax.Array:
    """f32[len(EGO_FEATURES) + max_exo * len(EXO_FEATURES)]: what the ego sees (the world's
    `Observation`, unbatched) as `DrivingEnv`'s observation vector."""
    road = obs.road
    x, y, v = obs.x[0], obs.y[0], obs.speed[0]
    lane = rd.lane_index(road, y)
    ego = jnp.stack(
        [
            v / road.speed_limit,
            rd.distance_to_lane_center(road, y) / road.lane_width,
            lane / road.num_lanes,
            (road.dest_lane - lane).astype(jnp.float32),
            (road.goal_x - x) / road.length,
            rd.left_lane_exists(road, x, y).astype(jnp.float32),
            rd.right_lane_exists(road, x, y).astype(jnp.float32),
            (obs.ego_target_lane - lane).astype(jnp.float32),
            obs.ego_lateral_speed,
        ]
    ).astype(jnp.float32)
    i = nearest_vehicle_indices(obs, max_exo + 1)[1:]
    valid = obs.valid[i]
    exo = jnp.stack(
        [
            (obs.x[i] - x) / 50.0,
            (obs.y[i] - y) / road.lane_width,
            (obs.speed[i] - v) / road.speed_limit,
            obs.heading[i],
            obs.accel[i] / 3.0,
            jnp.ones_like(obs.x[i]),
        ],
        axis=-1,
    )
    exo = jnp.where(valid[:, None], exo, 0.0).astype(jnp.float32)
    return jnp.concatenate([ego, exo.reshape(-1)])


def step_reward(
    rewards: DrivingRewards,
    before: WorldState,
    after: WorldState,
    out: StepReport,
    command: EgoCommand,
    step_s: float,
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """(reward f32[], progress m f32[], lane change bool[], ended bool[]) of one 0.25 s
    step from `before` to `after` (`cidjax.world.env.step`'s state and report)."""
    r = rewards
    progress = after.x[0] - before.x[0]
    lane_change = out.action_executed & (command.action != Action.LANE_KEEP)
    ended = out.alive & out.done
    outcomes = (Outcome.COLLISION, Outcome.SUCCESS, Outcome.MISSED_DESTINATION, Outcome.TIMEOUT)
    terminal = jnp.select(
        [after.outcome == o for o in outcomes],
        [r.collision, r.success, r.missed_destination, r.timeout],
        0.0,
    )
    reward = (
        r.progress * progress / (before.road.speed_limit * step_s)
        + r.lane_change * lane_change
        + jnp.where(ended, terminal, 0.0)
    ).astype(jnp.float32)
    return reward, progress, lane_change, ended
