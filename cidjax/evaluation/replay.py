"""Run one episode of an evaluation again, alone, to look at it.

An episode's result depends only on (suite, seed, episode, planner settings, world,
classifier weights), not on the batch it ran in, so any episode of a result folder can be
simulated again with batch size 1 and rendered, e.g. the one collision among a hundred.
`replay_episode` rebuilds the run's settings from `DIR/run.json`, refuses when this code
would not give the same episode (other planner settings, world or classifier weights),
and compares the replay with the record in `DIR/episodes.jsonl`.
"""

from __future__ import annotations

import ast
import dataclasses
import json
from pathlib import Path
from typing import Any

from cidjax.evaluation.runner import (
    EpisodeResult,
    EpisodeTrace,
    EvalSettings,
    fingerprint,
    run_episodes,
)
from cidjax.evaluation.store import (
    EPISODES_FILE,
    RESUMABLE_KEYS,
    RUN_FILE,
    WORLD_FILE,
    check_same_configuration,
    episode_result,
    read_episode_records,
)
from cidjax.world.config import WorldConfig, default_world_config, load_world_config


@dataclasses.dataclass(frozen=True)
class Replay:
    """One replayed episode.

    Attributes:
      result: the replay's episode result.
      stored: the run's own line of the episode, or None if the run has not reached it.
      trace: the replay's record and beliefs, for `animate.write_episode_gif`.
      mismatches: the fields of `store.episode_result` in which `result` and
        `stored` differ (sorted).
    """

    result: EpisodeResult
    stored: dict[str, Any] | None
    trace: EpisodeTrace
    mismatches: tuple[str, ...]


OTHER_WORLD_EPISODES = {
    "sumo": "rerun `cidjax evaluate --world sumo` without --no-gifs",
    "highway-env": "cidjax.external.highway_env.evaluate.record_gif(path, planner, "
    "scenario, traffic, seed=S, episode=I, duration_s=D)",
}
"""How to look at an episode of a run in a world that `replay` cannot simulate."""


def read_run(run_dir: Path | str) -> dict[str, Any]:
    """The `run.json` of an evaluation folder in cidjax's world (FileNotFoundError naming
    it if absent; ValueError for a run in another world, which replay cannot simulate)."""
    run_path = Path(run_dir) / RUN_FILE
    if not run_path.is_file():
        raise FileNotFoundError(
            f"{run_path} does not exist; pass a folder written by `cidjax evaluate --out`"
        )
    run = json.loads(run_path.read_text())
    world = run.get("world")
    if world is not None:
        how = OTHER_WORLD_EPISODES.get(world, f"rerun `cidjax evaluate --world {world}`")
        raise ValueError(
            f"{run_dir} is a run in the {world!r} world; replay simulates runs in cidjax's "
            f"own world only (to see an episode there: {how})"
        )
    return run


def run_world_config(run_dir: Path | str) -> WorldConfig:
    """The world an evaluation folder ran in: its `world.yaml`, or the shipped default
    world for folders written before runs saved it."""
    path = Path(run_dir) / WORLD_FILE
    return load_world_config(path) if path.is_file() else default_world_config()


def run_settings(run: dict[str, Any], run_dir: Path | str, planner: str) -> EvalSettings:
    """The `EvalSettings` of the run `run` (its `run.json`) in `run_dir`, for planner
    `planner` alone, batch size 1."""
    if planner not in run["planners"]:
        raise ValueError(
            f"planner {planner!r} is not in the run {run_dir}; it ran: {', '.join(run['planners'])}"
        )
    overrides = {}
    for key, text in run.get("planner_overrides", {}).get(planner, {}).items():
        try:
            overrides[key] = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            raise ValueError(
                f"{Path(run_dir) / RUN_FILE}: override {planner}.{key} = {text} is not a "
                "Python literal"
            ) from None
    return EvalSettings(
        suite=run["suite"],
        planners=(planner,),
        episodes=run["episodes"],
        seed=run["seed"],
        out_dir=str(run_dir),
        batch_size=1,
        planner_overrides=((planner, tuple(sorted(overrides.items()))),) if overrides else (),
        gifs=False,
    )


def replay_episode(
    run_dir: Path | str,
    planner: str,
    episode: int,
    world_config: WorldConfig | None = None,
    classifiers=None,
) -> Replay:
    """Simulate episode `episode` of planner `planner` of the run in `run_dir` again.

    `world_config` defaults to the run's `world.yaml` (the shipped world for folders
    without one) and `classifiers` to the shipped ones; they must be the run's, or a
    ValueError says which part of the configuration differs. Nothing in `run_dir` is
    written.
    """
    from cidjax.inference.online import load_default_classifiers

    run = read_run(run_dir)
    settings = run_settings(run, run_dir, planner)
    if isinstance(episode, bool) or int(episode) != episode or not 0 <= episode < settings.episodes:
        raise ValueError(
            f"episode must be an integer in 0..{settings.episodes - 1} (the run has "
            f"{settings.episodes} episodes per planner), got {episode!r}"
        )
    world_config = world_config or run_world_config(run_dir)
    classifiers = classifiers if classifiers is not None else load_default_classifiers()
    own_overrides = {p: v for p, v in run.get("planner_overrides", {}).items() if p == planner}
    check_same_configuration(
        {**run, "planner_overrides": own_overrides},
        fingerprint(settings, world_config, classifiers),
        RESUMABLE_KEYS,
        f"run folder {run_dir}",
        hint="replay it with the code, world and classifiers that wrote it",
    )
    results, traces, _ = run_episodes(
        planner, settings, [int(episode)], world_config, classifiers, keep_trace=lambda r: True
    )
    episodes_path = Path(run_dir) / EPISODES_FILE
    stored = None
    if episodes_path.exists():
        stored = read_episode_records(episodes_path).get((planner, int(episode)))
    result = results[0]
    mismatches = ()
    if stored is not None:
        ours, theirs = episode_result(result.as_dict()), episode_result(stored)
        mismatches = tuple(
            sorted(f for f in ours.keys() | theirs.keys() if ours.get(f) != theirs.get(f))
        )
    return Replay(result=result, stored=stored, trace=traces[0], mismatches=mismatches)
