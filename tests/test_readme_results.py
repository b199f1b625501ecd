"""The README's table of record is the one `scripts/readme_results.py` makes from the
tracked `results/` folders (no figure in the README that the results do not hold)."""

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("readme_results", ROOT / "scripts/readme_results.py")
readme_results = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(readme_results)


def test_the_readme_table_is_made_from_results():
    assert readme_results.main(["--check"]) == 0


def _summary(collisions: int, travel: float) -> dict:
    planner = {
        "collisions": collisions,
        "episodes": 10,
        "collision_rate_ci": [0.0, 0.3],
        "travel_time_mean_s": travel,
        "travel_time_ci_s": [travel - 1.0, travel + 1.0],
        "timeouts": 1,
    }
    return {
        "cidjax_version": "9.9.9",
        "source_sha256": "ab" * 32,
        "seed": 3,
        "episodes_per_planner": 10,
        "planner_order": ["cid"],
        "planners": {"cid": planner},
    }


def test_a_table_from_two_summaries_replaces_only_the_marked_block(tmp_path):
    for suite, (hits, travel) in {
        "adversarial": (2, 70.0),
        "normal": (0, 40.0),
        "normal-dense": (0, 60.0),
        "normal-queue": (0, 36.0),
    }.items():
        (tmp_path / suite).mkdir()
        (tmp_path / suite / "summary.json").write_text(json.dumps(_summary(hits, travel)))
    readme = tmp_path / "README.md"
    readme.write_text("top\n<!-- results:begin -->\nold\n<!-- results:end -->\nbottom\n")
    args = ["--results", str(tmp_path), "--readme", str(readme)]
    assert readme_results.main([*args, "--check"]) == 1
    assert readme_results.main(args) == 0
    text = readme.read_text()
    assert text.startswith("top\n<!-- results:begin -->\nMade by **cidjax 9.9.9 (source abab")
    row = (
        "| cid | 2 / 10 [0.00, 0.30] | 70.0 [69.0, 71.0] | 0 / 10 [0.00, 0.30] | 40.0 [39.0, 41.0]"
    )
    dense = " | 0 / 10 [0.00, 0.30] | 60.0 [59.0, 61.0] | 1"
    assert row + dense + " | 0 / 10 [0.00, 0.30] | 36.0 [35.0, 37.0] |" in text
    assert text.endswith("<!-- results:end -->\nbottom\n")
    assert readme_results.main([*args, "--check"]) == 0


def test_missing_results_and_markers_are_named(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text("no markers\n")
    with pytest.raises(SystemExit, match="adversarial/summary.json is missing"):
        readme_results.main(["--results", str(tmp_path), "--readme", str(readme)])
    for suite in readme_results.SUITES:
        (tmp_path / suite).mkdir()
        (tmp_path / suite / "summary.json").write_text(json.dumps(_summary(0, 1.0)))
    with pytest.raises(SystemExit, match="lacks the markers"):
        readme_results.main(["--results", str(tmp_path), "--readme", str(readme)])
