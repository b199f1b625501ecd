"""`cidjax pool`: one table from several evaluation runs (other seeds or planner groups)."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "pool",
        help="pool the episodes of several `cidjax evaluate` folders into one table",
        description=(
            "Pool evaluation folders of the same configuration (other seeds, other groups "
            "of planners) into one table: summary.json (with each seed's own table under "
            "per_seed), table.md, table.csv, tradeoff.png and pool.json in --out. Every "
            "pooled planner must have run the same (seed, episode) pairs."
        ),
    )
    parser.add_argument("runs", nargs="+", help="folders written by `cidjax evaluate --out`")
    parser.add_argument("--out", required=True, help="folder for the pooled table")
    parser.add_argument("--planners", help="comma-separated planners to pool (default: all)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from cidjax.evaluation.pool import pool_runs
    from cidjax.evaluation.report import markdown_table

    planners = [p.strip() for p in args.planners.split(",") if p.strip()] if args.planners else None
    summary = pool_runs(args.runs, args.out, planners)
    seeds = ", ".join(map(str, summary["seeds"]))
    title = f"{summary['suite']} suite, seeds {seeds}, {summary['episodes_per_planner']} episodes"
    print(markdown_table(summary["planners"], title))
    print(f"pooled table in {args.out}/ (summary.json, table.md, table.csv, tradeoff.png)")
    return 0
