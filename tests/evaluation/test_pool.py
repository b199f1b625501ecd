"""`cidjax pool`: runs of several seeds and planner groups pooled into one table."""

import json

import pytest

from cidjax.cli import main
from cidjax.evaluation.metrics import summarize_planner
from cidjax.evaluation.pool import pool_runs
from cidjax.evaluation.store import EpisodeStore

SETTINGS = {"a": "A(k=1)", "b": "B()"}


def _run(path, seed, planners, outcomes, settings=SETTINGS, suite="adversarial"):
    """An evaluation folder as `cidjax evaluate` writes it: outcomes[planner][episode]."""
    fingerprint = {
        "suite": suite,
        "seed": seed,
        "episodes": max(len(v) for v in outcomes.values()),
        "planners": sorted(planners),
        "planner_settings": {p: settings[p] for p in planners},
        "world_config": "WorldConfig()",
    }
    store = EpisodeStore(path, fingerprint)
    store.append(
        {
            "planner": p,
            "episode": e,
            "outcome": outcome,
            "travel_time_s": 50.0 + 10 * seed + e + (5.0 if p == "b" else 0.0),
            "decision_latency_ms": 7.0 + seed,
            "batch_size": 2,
            "scenario": f"{suite}/scenario-{1 + e % 2}",
        }
        for p in planners
        for e, outcome in enumerate(outcomes[p])
    )
    return path


@pytest.fixture
def runs(tmp_path):
    # Seed 0 run in two planner groups, seed 1 with both planners at once.
    s0a = _run(tmp_path / "s0a", 0, ["a"], {"a": ["success", "collision"]})
    s0b = _run(tmp_path / "s0b", 0, ["b"], {"b": ["success", "success"]})
    s1 = _run(tmp_path / "s1", 1, ["a", "b"], {"a": ["success"] * 2, "b": ["timeout", "success"]})
    return tmp_path, [s0a, s0b, s1]


def test_pool_is_the_table_of_all_episodes(runs):
    root, dirs = runs
    summary = pool_runs(dirs, root / "pooled")
    assert summary["seeds"] == [0, 1] and summary["episodes_per_planner"] == 4
    written = json.loads((root / "pooled" / "summary.json").read_text())
    lines = [
        json.loads(line) for d in dirs for line in (d / "episodes.jsonl").read_text().splitlines()
    ]
    records = {p: [r for r in lines if r["planner"] == p] for p in ("a", "b")}
    for p in ("a", "b"):
        assert written["planners"][p] == summarize_planner(records[p])
    assert written["planners"]["a"]["collision_rate"] == 0.25
    assert written["per_seed"]["1"]["b"]["timeouts"] == 1
    assert written["per_seed"]["0"]["a"]["episodes"] == 2
    # Episode 1 of each seed is scenario-2; a's collision is seed 0's episode 1.
    assert written["per_scenario"]["adversarial/scenario-2"]["a"]["collisions"] == 1
    assert written["per_scenario"]["adversarial/scenario-1"]["b"]["timeouts"] == 1
    assert (root / "pooled" / "scenarios.png").exists()
    table = (root / "pooled" / "table.md").read_text()
    assert "seeds 0, 1, 4 episodes" in table and "| a | 4 | 0.25 |" in table
    assert "| a | 0/2, 55.0 | 1/2, 61.0 |" in table
    pool = json.loads((root / "pooled" / "pool.json").read_text())
    assert [r["planners"] for r in pool["runs"]] == [["a"], ["b"], ["a", "b"]]
    assert pool["planner_settings"] == SETTINGS


def test_an_episode_held_twice_counts_once(runs, tmp_path):
    root, dirs = runs
    again = _run(
        tmp_path / "again", 1, ["a", "b"], {"a": ["success"] * 2, "b": ["timeout", "success"]}
    )
    once = pool_runs(dirs, root / "once")
    twice = pool_runs([*dirs, again], root / "twice")
    assert once["planners"] == twice["planners"]  # the latency differs by seed, not by folder


def test_pool_refuses_what_does_not_belong_together(runs, tmp_path):
    root, dirs = runs
    other_suite = _run(tmp_path / "normal", 2, ["a"], {"a": ["success"]}, suite="normal")
    with pytest.raises(ValueError, match="different configuration.*suite"):
        pool_runs([dirs[0], other_suite], root / "x")
    other_settings = _run(tmp_path / "k2", 2, ["a"], {"a": ["success"]}, {"a": "A(k=2)"})
    with pytest.raises(ValueError, match="other settings of planner\\(s\\) a"):
        pool_runs([dirs[0], other_settings], root / "x")
    # b has only seed 0: the planners would be compared on different episodes.
    with pytest.raises(ValueError, match="b and a ran different episodes"):
        only_a = _run(tmp_path / "s3", 3, ["a"], {"a": ["success"]})
        pool_runs([dirs[0], dirs[1], only_a], root / "x")
    disagree = _run(tmp_path / "bad", 1, ["a"], {"a": ["collision", "success"]})
    with pytest.raises(ValueError, match="disagree on a's episode 0 of seed 1"):
        pool_runs([dirs[2], disagree], root / "x")
    with pytest.raises(ValueError, match="no episodes of planner\\(s\\) \\['c'\\]"):
        pool_runs(dirs, root / "x", planners=["a", "c"])
    with pytest.raises(ValueError, match="is one of the runs"):
        pool_runs(dirs, dirs[0])
    with pytest.raises(ValueError, match="holds an evaluation run"):
        pool_runs(dirs[:1], dirs[2])
    with pytest.raises(FileNotFoundError, match="not an evaluation folder"):
        pool_runs([tmp_path / "missing"], root / "x")
    assert not (root / "x").exists()  # nothing written by a refused pool


def test_pool_command(runs, capsys):
    root, dirs = runs
    assert main(["pool", *map(str, dirs), "--out", str(root / "cli"), "--planners", "b"]) == 0
    out = capsys.readouterr().out
    assert "| b | 4 |" in out and "| a |" not in out
    assert main(["pool", str(dirs[0]), "--out", str(dirs[0])]) == 2
    assert "is one of the runs" in capsys.readouterr().err


def test_paired_travel_times_use_the_episodes_both_finished(runs):
    root, dirs = runs
    summary = pool_runs(dirs, root / "paired", paired_with="a")
    # Both succeed in (seed 0, episode 0): a 50 s, b 55 s; (1, 1): a 61 s, b 66 s.
    b = summary["paired"]["b"]
    assert b["episodes"] == 2
    assert b["a_travel_time_mean_s"] == pytest.approx(55.5)
    assert b["travel_time_mean_s"] == pytest.approx(60.5)
    assert b["ratio"] == pytest.approx(55.5 / 60.5)
    assert "a" not in summary["paired"]
    with pytest.raises(ValueError, match="--paired-with 'c' is not pooled"):
        pool_runs(dirs, root / "x", paired_with="c")


def test_pooling_some_planners_ignores_the_others_settings(runs, tmp_path):
    root, dirs = runs
    # b's settings changed in a later run: a alone still pools across both.
    later = _run(tmp_path / "later", 2, ["a", "b"], {"a": ["success"], "b": ["success"]},
                 {"a": "A(k=1)", "b": "B(new=True)"})  # fmt: skip
    with pytest.raises(ValueError, match="other settings of planner\\(s\\) b"):
        pool_runs([dirs[0], dirs[2], later], root / "x")
    summary = pool_runs([dirs[0], dirs[2], later], root / "a-only", planners=["a"])
    assert summary["seeds"] == [0, 1, 2] and summary["planners"]["a"]["episodes"] == 5
