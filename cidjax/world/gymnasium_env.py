"""cidjax's traffic world as gymnasium environments: `gymnasium.make("cidjax/Adversarial-v0")`.

Importing this module registers one id per suite and scenario (`ENV_IDS`):
`cidjax/Adversarial-v0`, `cidjax/Normal-v0` and `cidjax/Scenario1-v0` ..
`cidjax/Scenario5-v0` (the suites and paper scenarios of `cidjax scenarios`). Without an
import, gymnasium's `module:id` form loads it: ::

    env = gymnasium.make("cidjax.world.gymnasium_env:cidjax/Adversarial-v0")

(gymnasium 1.x dropped the plugin entry points, and `import cidjax` does not import
gymnasium, which costs ~0.8 s.) Needs the `gymnasium` extra.

- **Observation** `Box(-OBS_BOUND, OBS_BOUND, (9 + 6 * max_exo,), float32)` (bound 100,
  values clipped to it, which only a vehicle more than 5 km away would reach): the ego's features
  (`features.EGO_FEATURES`: speed / limit, offset from the lane centre / lane width, lane /
  lanes, lanes to the destination, distance to the goal / road length, whether a left and
  a right lane exist, a lane change under way, lateral speed m/s), then for the `max_exo`
  (default 6) nearest other vehicles, nearest first, `features.EXO_FEATURES` relative to
  the ego (dx / 50 m, dy / lane width, relative speed / limit, heading rad,
  acceleration / 3 m/s^2, valid), zeros in empty slots. The same vector as the Brax env.
- **Action** `Discrete(3)`: a `cidjax.types.Action`, 0 lane keep, 1 left lane change,
  2 right lane change, every 0.25 s; the speed follows the paper's TTC rule (eq. 3/4), as
  for every planner.
- **Reward** (`features.DrivingRewards`): 1 per step at the speed limit (progress), -0.1
  per lane-change command the road allows, -100 on a collision, +20 on reaching the goal
  in the destination lane, -20 for a missed destination.
- `terminated`: a collision, success or missed destination; `truncated`: the world's
  own time limit (`time_limit_s`, 200 s). `info`: `outcome` (name), `scenario` (label),
  `progress_m`, `collision`.

Seeding: `reset(seed=s)` seeds the env's generator, from which each reset draws the
scenario seed (the traffic) and the PRNG key of the drivers; `options={"scenario_seed":
n}` picks scenario `n` of the suite directly. Same seed, same episode.
"""

from __future__ import annotations

import functools
from typing import Any

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces

from cidjax.interface import EgoCommand
from cidjax.world import env as world_env
from cidjax.world import scenarios
from cidjax.world.config import WorldConfig, default_world_config
from cidjax.world.features import (
    DEFAULT_REWARDS,
    EGO_FEATURES,
    EXO_FEATURES,
    DrivingRewards,
    observation_features,
    step_reward,
)
from cidjax.world.types import Outcome, WorldState

SUITES = {
    "Adversarial": "adversarial",
    "Normal": "normal",
    **{f"Scenario{i}": f"scenario-{i}" for i in range(1, 6)},
}
"""gymnasium name -> cidjax suite or scenario."""

ENV_IDS = tuple(f"cidjax/{name}-v0" for name in SUITES)
"""The registered ids."""

OBS_BOUND = 100.0
"""The observation space's bound (every feature is O(1); dx / 50 m reaches 14 on a 700 m road)."""

OUTCOME_NAMES = {int(o): o.name.lower() for o in Outcome}


@functools.partial(jax.jit, static_argnames="config")
def _reset(key, scenario, config: WorldConfig):
    return world_env.reset(key, scenario, config)


@functools.partial(jax.jit, static_argnames=("config", "max_exo", "rewards"))
def _step(key, state: WorldState, action, config: WorldConfig, max_exo: int, rewards):
    command = EgoCommand.lane(action)
    new, out = world_env.step(key, state, command, config)
    reward, progress, _, _ = step_reward(rewards, state, new, out, command, config.step_s)
    features = observation_features(world_env.observe(new), max_exo)
    return new, out, reward, progress, features


@functools.partial(jax.jit, static_argnames="max_exo")
def _features(state: WorldState, max_exo: int):
    return observation_features(world_env.observe(state), max_exo)


class CidjaxEnv(gymnasium.Env):
    """One cidjax world episode at a time behind gymnasium's `Env` (module docstring).

    Args:
      suite: a suite or scenario of `cidjax scenarios` (adversarial, normal, scenario-1 ..).
      config: the world's `WorldConfig` (default: the shipped one).
      rewards: the reward terms.
      max_exo: other-vehicle slots in the observation, 1 .. max_vehicles - 1.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        suite: str = "adversarial",
        config: WorldConfig | None = None,
        rewards: DrivingRewards = DEFAULT_REWARDS,
        max_exo: int = 6,
    ):
        from cidjax.errors import UserError

        self.config = config or default_world_config()
        known = scenarios.list_scenarios()
        if suite not in known:
            raise UserError(f"unknown suite {suite!r}; allowed: {', '.join(known)}")
        if isinstance(max_exo, bool) or not 1 <= int(max_exo) <= self.config.max_vehicles - 1:
            raise UserError(
                f"max_exo must be in 1..{self.config.max_vehicles - 1}, got {max_exo!r}"
            )
        self.suite = suite
        self.rewards = rewards
        self.max_exo = int(max_exo)
        size = len(EGO_FEATURES) + self.max_exo * len(EXO_FEATURES)
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (size,), np.float32)
        self.action_space = spaces.Discrete(3)
        self._state: WorldState | None = None
        self._key: jax.Array | None = None
        self._steps = 0
        self._label = ""

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        options = options or {}
        scenario_seed = options.get("scenario_seed")
        if scenario_seed is None:
            scenario_seed = int(self.np_random.integers(0, 2**31 - 1))
        scenario_seed = int(scenario_seed)
        key_seed = int(self.np_random.integers(0, 2**31 - 1))
        scenario = jax.tree.map(
            lambda a: a[0], scenarios.sample_suite(self.suite, [scenario_seed], self.config)
        )
        self._key = jax.random.PRNGKey(key_seed)
        self._state = _reset(jax.random.fold_in(self._key, 0), scenario, self.config)
        self._steps = 0
        self._label = scenarios.scenario_label(self.suite, scenario_seed)
        obs = np.clip(np.asarray(_features(self._state, self.max_exo)), -OBS_BOUND, OBS_BOUND)
        return obs.astype(np.float32), {"scenario": self._label, "scenario_seed": scenario_seed}

    def step(self, action) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._state is None or self._key is None:
            raise RuntimeError("call reset() before step()")
        if not self.action_space.contains(action):
            from cidjax.errors import UserError

            raise UserError(
                f"action must be 0 (lane keep), 1 (left) or 2 (right) (Discrete(3)), got {action!r}"
            )
        self._steps += 1
        key = jax.random.fold_in(self._key, self._steps)
        state, out, reward, progress, features = _step(
            key, self._state, jnp.int32(int(action)), self.config, self.max_exo, self.rewards
        )
        self._state = state
        outcome = int(state.outcome)
        done = bool(state.done)
        truncated = done and outcome == int(Outcome.TIMEOUT)
        info = {
            "outcome": OUTCOME_NAMES.get(outcome, "running"),
            "scenario": self._label,
            "progress_m": float(progress),
            "collision": bool(out.ego_collision),
        }
        obs = np.clip(np.asarray(features), -OBS_BOUND, OBS_BOUND).astype(np.float32)
        return obs, float(reward), done and not truncated, truncated, info


def register_envs() -> None:
    """Register `ENV_IDS` with gymnasium (idempotent)."""
    for name, suite in SUITES.items():
        env_id = f"cidjax/{name}-v0"
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id,
                entry_point="cidjax.world.gymnasium_env:CidjaxEnv",
                kwargs={"suite": suite},
            )


register_envs()
