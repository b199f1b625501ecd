"""`cidjax pool`: one table from several evaluation runs (other seeds or planner groups)."""

from __future__ import annotations

import argparse
from pathlib import Path

from cidjax.commands import split_names, user_input


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "pool",
        help="pool the episodes of several `cidjax evaluate` folders into one table",
        description=(
            "Pool evaluation folders of the same configuration (other seeds, other groups "
            "of planners) into one table: summary.json (with each seed's own table under "
            "per_seed), table.md (also per scenario), table.csv, tradeoff.png, scenarios.png "
            "and pool.json in --out. Every pooled planner must have run the same (seed, "
            "episode) pairs."
        ),
    )
    parser.add_argument("runs", nargs="+", help="folders written by `cidjax evaluate --out`")
    parser.add_argument("--out", required=True, help="folder for the pooled table")
    parser.add_argument("--planners", help="comma-separated planners to pool (default: all)")
    parser.add_argument(
        "--paired-with",
        metavar="PLANNER",
        help="also compare PLANNER's travel time with each other planner's on the episodes "
        "both finished successfully",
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
