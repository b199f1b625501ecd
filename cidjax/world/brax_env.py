"""The traffic world as a Brax environment (`brax.envs.base.Env`), for reinforcement learning.

`DrivingEnv` wraps the pure `cidjax.world.env` functions: `reset(rng)` draws one episode
from a bank of scenarios sampled once on the host (suites mix the paper's scenarios), and
`step(state, action)` advances the world 0.25 s. Both jit and vmap, so Brax's training
wrappers (`brax.envs.wrappers.training.wrap`) and agents (PPO, SAC) run on it unchanged.

- Action `f32[action_size]` in [-1, 1] (Brax's convention for continuous actions):
  `action[0]` picks the lane command by thirds (below -1/3 a right lane change, above
  1/3 a left one, else lane keep); with `speed_control`, `action[1]` sets the target
  speed `(action[1] + 1) / 2 * speed_limit`, otherwise the ego keeps the paper's TTC
  speed rule (eq. 3/4), as every planner of the paper does.
- Observation `f32[observation_size]`: the ego's features (`EGO_FEATURES`) then, for the
  `max_exo` nearest exo-vehicles, `EXO_FEATURES` relative to the ego (zeros for empty
  slots, with `valid` 0). Kinematics only: styles and intents stay hidden, as they are
  from the ego.
- Reward (`DrivingRewards`): progress along the road, 1 per step at the speed limit, a
  cost per lane-change command the road allows, and a terminal bonus or penalty by
  outcome (collision, success, missed destination, timeout).
- `done` is 1.0 once the world's episode ended (collision, goal, missed destination,
  its own time limit); a finished episode stays frozen and earns nothing.

`DrivingEnv.world_policy(policy)` turns a policy over these observations and actions back
into a world `PolicyFn`, so that `cidjax.world.rollout` records its episodes and
`cidjax.world.render.render_gif` animates them.

Needs the `rl` extra: `pip install "cidjax[rl]"`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

try:
    from brax.envs.base import Env, State
except ImportError as error:  # pragma: no cover - exercised only without the extra
    raise ImportError(
        'cidjax.world.brax_env needs Brax: pip install "cidjax[rl]" (or pip install brax)'
    ) from error

from cidjax import road as rd
from cidjax.interface import (
    EgoCommand,
    Observation,
    PolicyFn,
    SpeedMode,
    nearest_vehicle_indices,
)
from cidjax.types import Action
from cidjax.world import env as world_env
from cidjax.world import scenarios
from cidjax.world.config import WorldConfig, default_world_config
from cidjax.world.types import Outcome, WorldState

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


class DrivingEnv(Env):
    """The cidjax traffic world behind Brax's `Env` interface (see the module docstring).

    Args:
        scenario: a scenario or suite name (`cidjax scenarios`), e.g. `adversarial`,
            `normal`, `scenario-2`.
        num_scenarios: size of the scenario bank `reset` draws from (sampled once, on
            the host, with seeds `seed * num_scenarios + i`).
        seed: seed of the bank (the same seed, the same bank).
        config: the world's `WorldConfig` (default: `default_world_config()`).
        rewards: the reward terms.
        max_exo: exo-vehicle slots in the observation (nearest first).
        speed_control: add `action[1]`, a target speed, instead of the TTC speed rule.
    """

    def __init__(
        self,
        scenario: str = "adversarial",
        num_scenarios: int = 64,
        seed: int = 0,
        config: WorldConfig | None = None,
        rewards: DrivingRewards = DrivingRewards(),
        max_exo: int = 6,
        speed_control: bool = False,
    ):
        if num_scenarios < 1:
            raise ValueError(f"num_scenarios must be >= 1, got {num_scenarios}")
        self.config = config or default_world_config()
        if not 1 <= max_exo <= self.config.max_vehicles - 1:
            raise ValueError(
                f"max_exo must be in 1..{self.config.max_vehicles - 1} (the world's "
                f"max_vehicles - 1), got {max_exo}"
            )
        self.scenario = scenario
        self.rewards = rewards
        self.max_exo = max_exo
        self.speed_control = speed_control
        seeds = seed * num_scenarios + np.arange(num_scenarios)
        self.bank = scenarios.sample_suite(scenario, seeds, self.config)
        self.num_scenarios = num_scenarios

    @property
    def observation_size(self) -> int:
        return len(EGO_FEATURES) + self.max_exo * len(EXO_FEATURES)

    @property
    def action_size(self) -> int:
        return 2 if self.speed_control else 1

    @property
    def backend(self) -> str:
        return "cidjax"

    def reset(self, rng: jax.Array) -> State:
        """A new episode: a scenario drawn from the bank, driver parameters from `rng`."""
        k_pick, k_reset, k_next = jax.random.split(rng, 3)
        pick = jax.random.randint(k_pick, (), 0, self.num_scenarios)
        scenario = jax.tree.map(lambda leaf: leaf[pick], self.bank)
        world = world_env.reset(k_reset, scenario, self.config)
        zero = jnp.float32(0.0)
        metrics = {
            "progress_m": zero,
            "collision": zero,
            "success": zero,
            "lane_changes": zero,
        }
        info = {"rng": k_next, "scenario_index": pick}
        return State(world, self._features(world), zero, zero, metrics, info)

    def _features(self, world: WorldState) -> jax.Array:
        return observation_features(world_env.observe(world), self.max_exo)

    def command(self, action: jax.Array, road: rd.Road) -> EgoCommand:
        """The world's `EgoCommand` for a Brax action (see the module docstring)."""
        if action.shape[-1:] != (self.action_size,):
            raise ValueError(
                f"DrivingEnv: action must have shape ({self.action_size},) (speed_control="
                f"{self.speed_control}), got {action.shape}"
            )
        lane = jnp.where(
            action[0] > LANE_THRESHOLD,
            Action.LEFT_LANE_CHANGE,
            jnp.where(action[0] < -LANE_THRESHOLD, Action.RIGHT_LANE_CHANGE, Action.LANE_KEEP),
        ).astype(jnp.int32)
        command = EgoCommand.lane(lane)
        if self.speed_control:
            target = (jnp.clip(action[1], -1.0, 1.0) + 1.0) / 2.0 * road.speed_limit
            command = command.replace(
                speed_mode=jnp.int32(SpeedMode.TARGET_SPEED), speed_value=target
            )
        return command

    def world_policy(self, policy: Callable[[jax.Array, jax.Array], jax.Array]) -> PolicyFn:
        """A world `PolicyFn` from a policy over this env's observations and actions,
        `policy(obs_vector, key) -> action` (Brax's inference functions have this form,
        less their extras). With it `cidjax.world.rollout` records an episode that
        `cidjax.world.render.render_gif` animates."""

        def policy_fn(key: jax.Array, obs: Observation) -> EgoCommand:
            action = policy(observation_features(obs, self.max_exo), key)
            return self.command(jnp.asarray(action, jnp.float32), obs.road)

        return policy_fn

    def step(self, state: State, action: jax.Array) -> State:
        """Advance 0.25 s; a finished episode is returned frozen with reward 0."""
        world: WorldState = state.pipeline_state
        key, k_next = jax.random.split(state.info["rng"])
        command = self.command(jnp.asarray(action, jnp.float32), world.road)
        new, out = world_env.step(key, world, command, self.config)
        r = self.rewards
        progress = new.x[0] - world.x[0]
        lane_change = out.action_executed & (command.action != Action.LANE_KEEP)
        ended = out.alive & out.done
        outcomes = (Outcome.COLLISION, Outcome.SUCCESS, Outcome.MISSED_DESTINATION, Outcome.TIMEOUT)
        terminal = jnp.select(
            [new.outcome == o for o in outcomes],
            [r.collision, r.success, r.missed_destination, r.timeout],
            0.0,
        )
        reward = (
            r.progress * progress / (world.road.speed_limit * self.config.step_s)
            + r.lane_change * lane_change
            + jnp.where(ended, terminal, 0.0)
        ).astype(jnp.float32)
        metrics = {  # wrappers add their own metrics (Brax's evaluator: `reward`); keep them
            **state.metrics,
            "progress_m": progress.astype(jnp.float32),
            "collision": (ended & (new.outcome == Outcome.COLLISION)).astype(jnp.float32),
            "success": (ended & (new.outcome == Outcome.SUCCESS)).astype(jnp.float32),
            "lane_changes": lane_change.astype(jnp.float32),
        }
        info = {**state.info, "rng": k_next}
        return state.replace(
            pipeline_state=new,
            obs=self._features(new),
            reward=reward,
            done=new.done.astype(jnp.float32),
            metrics=metrics,
            info=info,
        )
