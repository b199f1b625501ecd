"""`cidjax sweep`: one evaluation per grid point, the same as `evaluate` at that point,
and bad grids refused before anything runs."""

from __future__ import annotations

import csv
import dataclasses
import json
import re

import pytest

from cidjax.cli import main
from cidjax.evaluation.runner import EvalSettings, evaluate
from cidjax.evaluation.store import episode_result, read_episode_records
from cidjax.evaluation.sweep import grid_points, point_name, point_settings, sweep
from cidjax.world.config import default_world_config

WORLD = dataclasses.replace(default_world_config(), time_limit_s=6.0)
BASE = EvalSettings(
    suite="scenario-2", planners=("reactive",), episodes=2, seed=1, batch_size=2, gifs=False
)


def test_grid_points_are_every_combination_first_setting_slowest():
    points = grid_points({"a": [1, 2], "b": ["x", "y"]})
    assert [point_name(p) for p in points] == ["a=1,b=x", "a=1,b=y", "a=2,b=x", "a=2,b=y"]


def test_each_point_is_the_evaluation_with_its_settings(tmp_path):
    grid = {"accel": [1.0, 2.5]}
    result = sweep(BASE, grid, tmp_path / "sweep", show_progress=False, world_config=WORLD)
    assert [(r["point"], r["planner"]) for r in result["rows"]] == [
        ("accel=1.0", "reactive"),
        ("accel=2.5", "reactive"),
    ]
    for name in ("sweep.json", "sweep.csv", "sweep.png"):
        assert (tmp_path / "sweep" / name).stat().st_size > 0
    rows = list(csv.DictReader((tmp_path / "sweep" / "sweep.csv").read_text().splitlines()))
    assert [row["setting.accel"] for row in rows] == ["1.0", "2.5"]
    # a point is `evaluate` with the setting as a planner override
    alone = dataclasses.replace(
        BASE, out_dir=str(tmp_path / "alone"), planner_overrides=(("reactive", (("accel", 2.5),)),)
    )
    evaluate(alone, world_config=WORLD, show_progress=False)
    point = point_settings(BASE, {"accel": 2.5}, tmp_path / "sweep")

    def records(folder):
        return {
            k: episode_result(r) for k, r in read_episode_records(folder / "episodes.jsonl").items()
        }

    assert records(tmp_path / "alone") == records(tmp_path / "sweep" / "accel=2.5")
    assert point.out_dir == str(tmp_path / "sweep" / "accel=2.5")
    assert json.loads((tmp_path / "sweep" / "sweep.json").read_text())["grid"] == grid


@pytest.mark.parametrize(
    "yaml_text, message",
    [
        ("planners: [reactive]\n", r"a sweep config needs `grid:`"),
        ("planners: [reactive]\ngrid: {accel: 3}\n", r"grid.accel must be a non-empty list"),
        ("planners: [reactive]\ngrid: {}\n", r"grid must name at least one planner setting"),
        (
            "planners: [reactive]\ngrid: {num_scenarios: [4]}\n",
            r"planner reactive at num_scenarios=4: .*unknown ReactiveConfig setting",
        ),
        ("planners: [reactive]\ngrid: [4]\n", r"grid must be dict"),
    ],
)
def test_bad_sweep_configs_are_refused_before_anything_runs(tmp_path, capsys, yaml_text, message):
    config = tmp_path / "sweep.yaml"
    config.write_text(yaml_text)
    out = tmp_path / "out"
    assert main(["sweep", str(config), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cidjax sweep: error:")
    assert re.search(message, err), err
    assert not out.exists()
