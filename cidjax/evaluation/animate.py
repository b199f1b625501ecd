"""Animated GIFs and JSON exports of evaluated episodes, with the beliefs the planner was
given drawn beside each exo-vehicle. Host-side (matplotlib through `cidjax.world.render`)."""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from cidjax.evaluation.runner import EpisodeResult, EpisodeTrace


def beliefs(trace: EpisodeTrace) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The beliefs the agent decided on at each row of the trace's record,
    `intent_probs [T, V, 3]` and `style_probs [T, V, 4]` (None for agents without)."""
    info = trace.record.info
    return info.get("intent_probs"), info.get("style_probs")


def gif_name(result: EpisodeResult) -> str:
    """File name of an episode's GIF: planner, scenario, episode and outcome."""
    scenario = re.sub(r"[^A-Za-z0-9_.-]+", "_", str(result.scenario))
    return f"{result.planner}_{scenario}_ep{result.episode:03d}_{result.outcome}.gif"


def write_episode_gif(path: Path | str, trace: EpisodeTrace, stride: int = 2) -> Path:
    """Render one trace, with the planner's beliefs beside each exo-vehicle, to `path`
    (an atomic write); returns the path."""
    from cidjax.world import render

    intent_p, style_p = beliefs(trace)
    result = trace.result
    title = f"{result.planner} · {result.scenario} · {result.outcome}"
    annotations = render.RenderAnnotations(intent_probs=intent_p, style_probs=style_p, title=title)
    render.render_gif(trace.record, path, annotations=annotations, stride=stride, progress=False)
    return Path(path)


def write_episode_gifs(
    out_dir: Path, traces: Sequence[EpisodeTrace], stride: int = 2
) -> list[Path]:
    """Render each trace to `out_dir/gifs/<gif_name>` (atomic writes); returns the paths."""
    folder = Path(out_dir) / "gifs"
    folder.mkdir(parents=True, exist_ok=True)
    return [write_episode_gif(folder / gif_name(t.result), t, stride) for t in traces]


def write_episode_json(path: Path | str, trace: EpisodeTrace) -> None:
    """Write a trace's per-step record (`world.export.write_record_json`), its episode
    result under `meta` and the beliefs the planner saw (`intent_probs [T, V, 3]`,
    `style_probs [T, V, 4]`) to `path` as JSON (an atomic write)."""
    from cidjax.world.export import write_record_json

    intent_p, style_p = beliefs(trace)
    arrays = {"intent_probs": intent_p, "style_probs": style_p}
    arrays = {name: a for name, a in arrays.items() if a is not None}
    write_record_json(trace.record, path, meta=trace.result.as_dict(), arrays=arrays)
