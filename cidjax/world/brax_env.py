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
from cidjax.interface import EgoCommand, Observation, PolicyFn, SpeedMode
from cidjax.types import Action
from cidjax.world import env as world_env
from cidjax.world import scenarios
from cidjax.world.config import WorldConfig, default_world_config
from cidjax.world.features import (
    DEFAULT_REWARDS,
    EGO_FEATURES,
    EXO_FEATURES,
    LANE_THRESHOLD,
    DrivingRewards,
    observation_features,
    step_reward,
)
from cidjax.world.types import Outcome, WorldState

__all__ = [
    "EGO_FEATURES",
    "EXO_FEATURES",
    "LANE_THRESHOLD",
    "DrivingEnv",
    "DrivingRewards",
    "observation_features",
]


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
        rewards: DrivingRewards = DEFAULT_REWARDS,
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
        reward, progress, lane_change, ended = step_reward(
            self.rewards, world, new, out, command, self.config.step_s
        )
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
