"""Determinism (issue 25): the same seed gives the same `summary.json` and episode records
in two runs and at every batch size (`lax.map` batches: each episode's computation is
the same program whatever the batch, so the floats are equal, not merely close)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from cidjax.evaluation.runner import EvalSettings, evaluate
from cidjax.evaluation.store import episode_result
from cidjax.world.config import default_world_config

WORLD = dataclasses.replace(default_world_config(), time_limit_s=8.0)
MEASURED = ("decision_latency_ms", "compile_s", "run_s")
"""summary.json figures that are measurements (wall time), not results."""


def _settings(out: Path, batch_size: int, **kw) -> EvalSettings:
    base = dict(
        suite="adversarial",
        planners=("reactive",),
        episodes=4,
        seed=5,
        out_dir=str(out),
        batch_size=batch_size,
        chunk_steps=8,
        gifs=False,
    )
    return EvalSettings(**{**base, **kw})


def results(out: Path) -> tuple[dict, list[dict]]:
    """summary.json without measurements and the run's batch size, and the records
    without their measurements, in (planner, episode) order."""
    summary = json.loads((out / "summary.json").read_text())
    summary.pop("batch_size")
    summary.pop("paths", None)
    for stats in summary["planners"].values():
        for key in MEASURED:
            stats.pop(key, None)
    for per_planner in summary["per_scenario"].values():
        for stats in per_planner.values():
            for key in MEASURED:
                stats.pop(key, None)
    lines = (out / "episodes.jsonl").read_text().splitlines()
    records = sorted(
        (episode_result(json.loads(line)) for line in lines),
        key=lambda r: (r["planner"], r["episode"]),
    )
    return summary, records


def run(out: Path, batch_size: int, **kw) -> tuple[dict, list[dict]]:
    evaluate(_settings(out, batch_size, **kw), world_config=WORLD, show_progress=False)
    return results(out)


def test_same_seed_same_summary_in_three_runs_at_batch_sizes_1_2_4(tmp_path):
    """Three runs of one seed (each its own compile and its own folder) agree."""
    first = run(tmp_path / "b2", 2)
    assert len(first[1]) == 4
    for batch in (1, 4):
        assert run(tmp_path / f"b{batch}", batch) == first, f"batch size {batch}"
