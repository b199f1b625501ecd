"""The batched traffic world the ego drives in (see docs/world.md).

Pure, unbatched functions over `WorldState` pytrees; `jax.vmap` them for batches
(`rollout` / `rollout_batch` run whole episodes with an agent driving the ego).
Rendering lives in `cidjax.world.render` (not imported here, so that this package does
not pull in matplotlib).
"""

from cidjax.interface import EgoCommand, Observation, SpeedMode, apply_ego_action
from cidjax.world.config import (
    WorldConfig,
    default_world_config,
    load_world_config,
    world_config_from_dict,
)
from cidjax.world.ego import plan_ego
from cidjax.world.env import observe, reset, step
from cidjax.world.loop import EpisodeState, Frame, rollout, rollout_batch
from cidjax.world.scenarios import (
    build_scenario_params,
    episode_key,
    episode_keys,
    get_scenario,
    list_scenarios,
    sample_scenario,
    sample_suite,
)
from cidjax.world.types import (
    DriverParams,
    EpisodeRecord,
    Outcome,
    ScenarioParams,
    StepReport,
    WorldState,
)

__all__ = [
    "DriverParams",
    "EgoCommand",
    "EpisodeRecord",
    "EpisodeState",
    "Frame",
    "Observation",
    "Outcome",
    "PolicyAgent",
    "PolicyFn",
    "ScenarioParams",
    "SpeedMode",
    "StepReport",
    "WorldConfig",
    "WorldState",
    "apply_ego_action",
    "build_scenario_params",
    "default_world_config",
    "episode_key",
    "episode_keys",
    "get_scenario",
    "lane_keep_policy",
    "list_scenarios",
    "load_world_config",
    "observe",
    "plan_ego",
    "reset",
    "rollout",
    "rollout_batch",
    "sample_scenario",
    "sample_suite",
    "step",
    "world_config_from_dict",
]
