"""Animated GIFs of evaluated episodes, with the beliefs the planner was given drawn
beside each exo-vehicle. Host-side (matplotlib through `cidjax.world.render`)."""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from cidjax.world.types import EpisodeRecord, Outcome

if TYPE_CHECKING:
    from cidjax.evaluation.runner import EpisodeTrace


def trace_to_record(trace: EpisodeTrace) -> tuple[EpisodeRecord, np.ndarray, np.ndarray]:
    """An `EpisodeRecord` (row t = the state after loop step t) and the beliefs
    `intent_probs [T, V, 3]`, `style_probs [T, V, 4]` the planner saw at each row.

    Rows after the end are cut, but for the one terminal row.
    """
    f = trace.frames
    alive = np.asarray(f.alive, bool)
    end = int(alive.sum()) if alive.any() else 1
    cut = slice(0, end)
    scenario = trace.scenario
    record = EpisodeRecord(
        road=scenario.road,
        time_s=np.asarray(f.time_s[cut]),
        x=np.asarray(f.x[cut]),
        y=np.asarray(f.y[cut]),
        heading=np.asarray(f.heading[cut]),
        speed=np.asarray(f.speed[cut]),
        accel=np.asarray(f.accel[cut]),
        length=np.asarray(scenario.length),
        width=np.asarray(scenario.width),
        valid=np.asarray(f.valid[cut]),
        alive=np.concatenate([alive[: end - 1], [False]]),
        intent=np.asarray(f.intent[cut]),
        style=np.asarray(f.style[cut]),
        ego_action=np.asarray(f.action[cut]),
        action_executed=np.asarray(f.executed[cut]),
        ego_collision=np.asarray(f.ego_collision[cut]),
        exo_collision=np.asarray(f.exo_collision[cut]),
        outcome=np.int32(Outcome[str(trace.record["outcome"]).upper()]),
        travel_time_s=np.float32(trace.record["travel_time_s"]),
    )
    return record, np.asarray(f.intent_probs[cut]), np.asarray(f.style_probs[cut])


def gif_name(record: dict) -> str:
    """File name of an episode's GIF: planner, scenario, episode and outcome."""
    scenario = re.sub(r"[^A-Za-z0-9_.-]+", "_", str(record["scenario"]))
    return f"{record['planner']}_{scenario}_ep{record['episode']:03d}_{record['outcome']}.gif"


def write_episode_gif(path: Path | str, trace: EpisodeTrace, stride: int = 2) -> Path:
    """Render one trace, with the planner's beliefs beside each exo-vehicle, to `path`
    (an atomic write); returns the path."""
    from cidjax.world import render

    record, intent_p, style_p = trace_to_record(trace)
    title = f"{trace.record['planner']} · {trace.record['scenario']} · {trace.record['outcome']}"
    annotations = render.RenderAnnotations(intent_probs=intent_p, style_probs=style_p, title=title)
    render.render_gif(record, path, annotations=annotations, stride=stride, progress=False)
    return Path(path)


def write_episode_gifs(
    out_dir: Path, traces: Sequence[EpisodeTrace], stride: int = 2
) -> list[Path]:
    """Render each trace to `out_dir/gifs/<gif_name>` (atomic writes); returns the paths."""
    folder = Path(out_dir) / "gifs"
    folder.mkdir(parents=True, exist_ok=True)
    return [write_episode_gif(folder / gif_name(t.record), t, stride) for t in traces]


def write_episode_json(path: Path | str, trace: EpisodeTrace) -> None:
    """Write a trace's per-step record (`world.export.write_record_json`), its episode
    record under `meta` and the beliefs the planner saw (`intent_probs [T, V, 3]`,
    `style_probs [T, V, 4]`) to `path` as JSON (an atomic write)."""
    from cidjax.world.export import write_record_json

    record, intent_p, style_p = trace_to_record(trace)
    beliefs = {"intent_probs": intent_p, "style_probs": style_p}
    write_record_json(record, path, meta=trace.record, arrays=beliefs)
