"""Batch evaluation of planners on scenario suites: the paper's Tables II and III.

The closed loop itself is `cidjax.world.loop` (an `Agent` driving the ego); this package
does the host work around it: which episodes to run (`EvalSettings`, `evaluate`), the
resumable result folder (`store`), metrics and tables (`metrics`, `report`), pooling
runs (`pool_runs`), replaying one episode (`replay_episode`) and animations (`animate`).
"""

from cidjax.evaluation.pool import pool_runs
from cidjax.evaluation.replay import Replay, replay_episode
from cidjax.evaluation.runner import (
    SUITES,
    EpisodeResult,
    EpisodeTrace,
    EvalSettings,
    episode_key,
    episode_seed,
    evaluate,
    run_episodes,
)

__all__ = [
    "SUITES",
    "EpisodeResult",
    "EpisodeTrace",
    "EvalSettings",
    "Replay",
    "episode_key",
    "episode_seed",
    "evaluate",
    "pool_runs",
    "replay_episode",
    "run_episodes",
]
