"""Host-side evaluation pieces: intervals, the episode store's resume and refusal, the report."""

import json

import pytest

from cidjax.evaluation.metrics import (
    mean_interval,
    summarize_by_scenario,
    summarize_planner,
    wilson_interval,
)
from cidjax.evaluation.report import markdown_table, write_report
from cidjax.evaluation.store import EpisodeStore


def test_wilson_interval_known_values():
    # 0 of 100: the "rule of three"-like upper bound 0.0370 of the Wilson interval.
    low, high = wilson_interval(0, 100)
    assert low == 0.0
    assert high == pytest.approx(0.03699, abs=1e-4)
    # 12 of 100 (the paper's optimistic planner): Wilson interval [0.0700, 0.1981] by hand.
    low, high = wilson_interval(12, 100)
    assert low == pytest.approx(0.0700, abs=2e-4)
    assert high == pytest.approx(0.1981, abs=2e-4)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    assert wilson_interval(7, 7)[1] == 1.0
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(5, 3)


def test_mean_interval_matches_t_distribution():
    mean, (low, high) = mean_interval([1.0, 2.0, 3.0, 4.0])
    # t_{0.975, 3} = 3.182, s = 1.29099, n = 4 -> half width 2.054
    assert mean == 2.5
    assert high - mean == pytest.approx(3.182 * 1.29099 / 2, rel=1e-3)
    assert low == pytest.approx(2 * mean - high)
    assert mean_interval([]) == (None, None)


def _record(planner, episode, outcome, travel=60.0, scenario="adversarial/scenario-1"):
    return {
        "planner": planner,
        "episode": episode,
        "outcome": outcome,
        "travel_time_s": travel,
        "decision_latency_ms": 10.0,
        "scenario": scenario,
    }


def test_summary_counts_outcomes():
    records = [
        _record("a", 0, "success", 50.0),
        _record("a", 1, "collision", 12.0),
        _record("a", 2, "success", 70.0),
        _record("a", 3, "timeout", 200.0),
    ]
    s = summarize_planner(records)
    assert s["episodes"] == 4
    assert s["collision_rate"] == 0.25
    assert s["successes"] == 2 and s["timeouts"] == 1 and s["missed_destination"] == 0
    assert s["travel_time_mean_s"] == 60.0  # successful episodes only
    with pytest.raises(ValueError, match="unknown outcome"):
        summarize_planner([_record("a", 0, "exploded")])


def test_store_resumes_and_drops_cut_line(tmp_path):
    fingerprint = {"suite": "adversarial", "seed": 0, "episodes": 4, "planners": ["a"]}
    store = EpisodeStore(tmp_path, fingerprint)
    store.append([_record("a", 0, "success"), _record("a", 1, "collision")])
    with open(tmp_path / "episodes.jsonl", "a") as handle:
        handle.write('{"planner": "a", "episode": 2, "outc')  # interrupted mid-write
    resumed = EpisodeStore(tmp_path, fingerprint)
    assert resumed.done("a", 0) and resumed.done("a", 1) and not resumed.done("a", 2)
    resumed.append([_record("a", 2, "success")])
    lines = (tmp_path / "episodes.jsonl").read_text().splitlines()
    assert [json.loads(line)["episode"] for line in lines] == [0, 1, 2]


def test_store_refuses_other_configuration(tmp_path):
    EpisodeStore(tmp_path, {"suite": "adversarial", "seed": 0, "episodes": 4, "planners": ["a"]})
    # More episodes and more planners extend the run ...
    EpisodeStore(tmp_path, {"suite": "adversarial", "seed": 0, "episodes": 8, "planners": ["b"]})
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["episodes"] == 8 and run["planners"] == ["a", "b"]
    # ... another seed would mix results: refused, naming the field.
    with pytest.raises(ValueError, match="different configuration.*seed"):
        EpisodeStore(
            tmp_path, {"suite": "adversarial", "seed": 1, "episodes": 4, "planners": ["a"]}
        )


def test_store_refuses_other_planner_settings(tmp_path):
    base = {"suite": "adversarial", "seed": 0, "episodes": 4, "planners": ["a"]}
    EpisodeStore(tmp_path, {**base, "planner_settings": {"a": "A(k=1)"}})
    # A new planner joins; the settings of both are kept.
    EpisodeStore(tmp_path, {**base, "planners": ["b"], "planner_settings": {"b": "B()"}})
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["planner_settings"] == {"a": "A(k=1)", "b": "B()"}
    # Planner a with other settings (e.g. an edited config) would mix results.
    with pytest.raises(ValueError, match="other settings of planner\\(s\\) a"):
        EpisodeStore(tmp_path, {**base, "planner_settings": {"a": "A(k=2)"}})


def test_report_files(tmp_path):
    planners = {
        "cid": summarize_planner([_record("cid", i, "success", 60.0 + i) for i in range(100)]),
        "optimistic": summarize_planner(
            [_record("optimistic", i, "collision" if i == 0 else "success") for i in range(5)]
        ),
    }
    paths = write_report(tmp_path, planners, {"suite": "adversarial", "seed": 3})
    summary = json.loads(paths["summary"].read_text())
    keys = {
        "episodes", "collision_rate", "collision_rate_ci", "travel_time_mean_s",
        "travel_time_ci_s", "successes", "timeouts", "missed_destination", "decision_latency_ms",
    }  # fmt: skip
    assert keys <= set(summary["planners"]["cid"])
    assert summary["planners"]["optimistic"]["collision_rate"] == 0.2
    table = paths["table_md"].read_text()
    assert "| cid | 100 | 0.00 |" in table
    assert paths["plot"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert markdown_table(planners).count("\n") == 4
    csv_lines = paths["table_csv"].read_text().splitlines()
    assert csv_lines[0].startswith("planner,episodes,collision_rate") and len(csv_lines) == 3


def test_by_scenario_splits_each_planners_episodes():
    labels = ["adversarial/scenario-4", "adversarial/scenario-1", "adversarial/scenario-4"]
    records = {
        "slow": [_record("slow", i, "success", 100.0 + i, labels[i]) for i in range(3)],
        "fast": [
            _record("fast", 0, "collision", 20.0, labels[0]),
            _record("fast", 1, "success", 50.0, labels[1]),
            _record("fast", 2, "success", 55.0, labels[2]),
        ],
    }
    by = summarize_by_scenario(records)
    assert list(by) == ["adversarial/scenario-1", "adversarial/scenario-4"]
    assert list(by["adversarial/scenario-4"]) == ["slow", "fast"]
    four = by["adversarial/scenario-4"]
    assert four["slow"]["episodes"] == 2 and four["slow"]["travel_time_mean_s"] == 101.0
    assert four["fast"]["collisions"] == 1 and four["fast"]["travel_time_mean_s"] == 55.0
    assert by["adversarial/scenario-1"]["fast"]["travel_time_mean_s"] == 50.0
    # The scenarios partition each planner's episodes.
    for name in records:
        assert sum(by[label][name]["episodes"] for label in by) == 3


def test_report_per_scenario_table_and_plot(tmp_path):
    records = {
        "cid": [_record("cid", 0, "success", 70.0), _record("cid", 1, "success", 90.0)],
        "optimistic": [
            _record("optimistic", 0, "collision", 10.0),
            _record("optimistic", 1, "success", 50.0, "adversarial/scenario-2"),
        ],
    }
    records["cid"][1]["scenario"] = "adversarial/scenario-2"
    planners = {name: summarize_planner(r) for name, r in records.items()}
    paths = write_report(
        tmp_path,
        planners,
        {"suite": "adversarial", "seed": 0},
        planner_order=["optimistic", "cid"],
        per_scenario=summarize_by_scenario(records),
    )
    table = paths["table_md"].read_text()
    assert "| Planner | scenario-1 | scenario-2 |" in table
    assert "| optimistic | 1/1, - | 0/1, 50.0 |" in table
    assert table.index("| optimistic | 1/1") < table.index("| cid | 0/1, 70.0 | 0/1, 90.0 |")
    summary = json.loads(paths["summary"].read_text())
    assert summary["per_scenario"]["adversarial/scenario-1"]["optimistic"]["collisions"] == 1
    assert paths["scenario_plot"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_tradeoff_labels_of_nearby_points_stack():
    from cidjax.evaluation.report import _label_offsets

    # cid and cid-despot 0.1 s apart at rate 0 stack; pessimistic far right and optimistic
    # high up keep the default offset.
    points = [(76.9, 0.0), (77.0, 0.0), (114.8, 0.0), (53.1, 0.36)]
    assert _label_offsets(points) == [5.0, 15.0, 5.0, 5.0]
    assert _label_offsets([]) == []
