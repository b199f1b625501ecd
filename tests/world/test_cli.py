"""`cidjax simulate` and `cidjax scenarios` end to end (in-process)."""

import json

import pytest

from cidjax.cli import main

STEPS = 200  # = conftest.STEPS: shares the compiled rollout with the other tests


def test_scenarios_lists_names_and_descriptions(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    for name in ("scenario-1", "scenario-5", "adversarial", "normal"):
        assert name in out
    assert "laterally erratic" in out


def _simulate_scenario_2(path) -> int:
    """`cidjax simulate` of scenario-2, seed 3, STEPS steps, written to `path`."""
    args = ["simulate", "--scenario", "scenario-2", "--seed", "3", "--steps", str(STEPS)]
    return main([*args, "--json", str(path)])


def test_simulate_summary_and_json(tmp_path, capsys, config):
    path = tmp_path / "episode.json"
    assert _simulate_scenario_2(path) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert line.startswith("scenario-2 seed 3:") and "travel time" in line
    data = json.loads(path.read_text())
    assert data["meta"] == {"scenario": "scenario-2", "seed": 3}
    assert len(data["steps"]["x"]) == STEPS + 1
    assert len(data["steps"]["x"][0]) == config.max_vehicles
    assert data["outcome"] in line
    assert not list(tmp_path.glob(".*tmp"))  # no temp file left behind
    # Same seed, same numbers.
    again = tmp_path / "again.json"
    _simulate_scenario_2(again)
    assert json.loads(again.read_text())["steps"] == data["steps"]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["simulate", "--scenario", "scenario-9"], "known scenarios"),
        (["simulate", "--seed", "-1"], "--seed"),
        (["simulate", "--steps", "0"], "--steps"),
        (["simulate", "--json", "out.txt"], "--json must end in .json"),
        (["simulate", "--render", "/nonexistent/dir/out.gif"], "does not exist"),
    ],
)
def test_simulate_bad_input_is_a_clean_error(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "cidjax simulate: error:" in err and message in err
