"""`cidjax pool`: one table from several evaluation runs (other seeds or planner groups)."""

from __future__ import annotations

import argparse
from pathlib import Path

from cidjax.commands import add_command, split_names, user_input


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = add_command(
        subparsers,
        "pool",
        help="merge several `evaluate` folders into one table",
        description=(
            "Pool the episodes of several `cidjax evaluate` folders of the same "
            "configuration (other seeds, other groups of planners; refused unless their "
            "configurations agree) into one table. Writes into --out: summary.json (each "
            "seed's own table under per_seed), table.md (also per scenario), table.csv, "
            "tradeoff.png, scenarios.png and pool.json; prints the table. Every pooled "
            "planner must have run the same (seed, episode) pairs."
        ),
        examples=(
            "# after `cidjax evaluate --seed 0 --out results/adv-seed0` and the same with "
            "--seed 1 --out results/adv-seed1",
            "cidjax pool results/adv-seed0 results/adv-seed1 --out results/adv-pooled "
            "--paired-with cid",
            "cidjax pool results/adv-seed0 results/adv-seed1 --out results/adv-two "
            "--planners cid,reactive",
        ),
    )
    parser.add_argument("runs", nargs="+", help="folders written by `cidjax evaluate --out`")
    parser.add_argument(
        "--out", required=True, metavar="DIR", help="folder to write the pooled table into"
    )
    parser.add_argument(
        "--planners",
        metavar="NAME,NAME",
        help="comma-separated planners to pool (default: every planner of the runs)",
    )
    parser.add_argument(
        "--paired-with",
        metavar="PLANNER",
        help="also compare PLANNER's travel time (e.g. cid) with each other planner's on the "
        "episodes both finished successfully",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from cidjax.evaluation.pool import pool_runs
    from cidjax.evaluation.report import report_markdown

    planners = split_names(args.planners) if args.planners else None
    with user_input():  # pool_runs checks the runs before it writes the pooled table
        summary = pool_runs(args.runs, args.out, planners, args.paired_with)
    print(report_markdown(summary["planners"], summary["title"], summary["per_scenario"]))
    if "paired" in summary:
        ref = summary["paired_with"]
        print(f"travel time on the episodes both finished ({ref} / planner):")
        for name, p in summary["paired"].items():
            if p["episodes"]:
                own, theirs = p[f"{ref}_travel_time_mean_s"], p["travel_time_mean_s"]
                print(
                    f"  {name}: {p['episodes']} episodes, {ref} {own:.1f} s, "
                    f"{name} {theirs:.1f} s, ratio {p['ratio']:.2f}"
                )
            else:
                print(f"  {name}: no episode both finished")
    names = ", ".join(Path(path).name for path in summary["paths"].values())
    print(f"pooled table in {args.out}/ ({names}, pool.json)")
    return 0
