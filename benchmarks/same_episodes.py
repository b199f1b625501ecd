"""Are the episodes of this code the episodes of another version? (a regression check)

Runs `cidjax evaluate` with this code on the given suites and compares every planner's
episodes, field by field, with the `episodes.jsonl` of reference folders written the
same way by another version (the results, not the measurements: outcome, travel time,
decisions, lane changes, mean speed, scenario). Prints one row per suite and planner and
exits 1 on any difference.

Make the reference with the other version (e.g. a `git worktree` of it), then compare:

    cidjax evaluate --suite adversarial --episodes 10 --batch-size 5 --seed 0 --no-gifs \\
        --quiet --out REF/adversarial          # likewise --suite normal, REF/normal
    python benchmarks/same_episodes.py --reference REF --out results/same-episodes

Every other flag of `cidjax evaluate` keeps its default (configs/evaluation/default.yaml:
all seven planners, the CID variants at K = 32 and 2 trials).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

RESULT_FIELDS = (
    "outcome",
    "travel_time_s",
    "decisions",
    "lane_changes",
    "mean_speed_mps",
    "scenario",
    "scenario_seed",
)
"""The fields two versions must agree on (the rest are measurements)."""


def read_episodes(folder: Path) -> dict[tuple[str, int], dict]:
    path = folder / "episodes.jsonl"
    if not path.is_file():
        raise SystemExit(f"{path} does not exist: write the reference first (see --help)")
    lines = path.read_text().splitlines()
    return {(r["planner"], int(r["episode"])): r for r in map(json.loads, filter(None, lines))}


def compare(reference: dict, ours: dict) -> dict[str, dict[str, object]]:
    """Per planner: episodes compared, equal, and the first differences."""
    rows: dict[str, dict[str, object]] = {}
    for key in sorted(reference.keys() | ours.keys()):
        planner = key[0]
        row = rows.setdefault(planner, {"episodes": 0, "equal": 0, "differences": []})
        row["episodes"] += 1
        theirs, mine = reference.get(key), ours.get(key)
        if theirs is None or mine is None:
            row["differences"].append(
                f"episode {key[1]} only in {'ours' if theirs is None else 'ref'}"
            )
            continue
        fields = [f for f in RESULT_FIELDS if theirs.get(f) != mine.get(f)]
        if fields:
            row["differences"].append(
                f"episode {key[1]}: "
                + ", ".join(f"{f} {theirs[f]!r} -> {mine[f]!r}" for f in fields)
            )
        else:
            row["equal"] += 1
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reference", type=Path, required=True, help="folder of SUITE/ runs")
    parser.add_argument("--out", type=Path, default=Path("results/same-episodes"))
    parser.add_argument("--suites", nargs="+", default=["adversarial", "normal"])
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--batch-size", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--planners", default=None, help="comma-separated planners (default: all seven)"
    )
    args = parser.parse_args()

    from cidjax.cli import main as cidjax_main

    failed = False
    print("| suite | planner | episodes | equal | first difference |")
    print("|---|---|---:|---:|---|")
    for suite in args.suites:
        reference = read_episodes(args.reference / suite)
        out = args.out / suite
        t0 = time.perf_counter()
        status = cidjax_main(
            [
                "evaluate", "--suite", suite, "--episodes", str(args.episodes),
                "--batch-size", str(args.batch_size), "--seed", str(args.seed),
                "--no-gifs", "--quiet", "--out", str(out),
                *(["--planners", args.planners] if args.planners else []),
            ]
        )  # fmt: skip
        if status:
            return status
        wall = time.perf_counter() - t0
        for planner, row in compare(reference, read_episodes(out)).items():
            diffs = row["differences"]
            failed |= bool(diffs)
            first = diffs[0] if diffs else "-"
            print(f"| {suite} | {planner} | {row['episodes']} | {row['equal']} | {first} |")
        print(f"({suite}: this code's run took {wall:.0f} s wall)", file=sys.stderr)
    print("SAME EPISODES" if not failed else "EPISODES DIFFER")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
