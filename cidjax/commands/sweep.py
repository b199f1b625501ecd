"""`cidjax sweep`: one evaluation per point of a grid over planner settings, plotted."""

from __future__ import annotations

import argparse
from pathlib import Path

from cidjax.commands import add_command, check_output_dir, user_input
from cidjax.commands.evaluate import (
    add_executor_arguments,
    executor_from_args,
    load_eval_config,
    settings_from_args,
)
from cidjax.errors import UserError

GRID_KEY = "grid"


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = add_command(
        subparsers,
        "sweep",
        help="evaluate planners over a grid of their settings; table and plot",
        description=(
            "Run `cidjax evaluate` once per point of the grid in CONFIG (an evaluation "
            "config with a `grid:` mapping of planner settings to lists of values, set on "
            "every planner of the config), on the same episodes and executor, each point "
            "into OUT/<setting=value,...>/ (rerun to resume). Writes OUT/sweep.json, "
            "sweep.csv and sweep.png (collision rate and travel time against the grid's "
            "first setting) and prints the table. configs/evaluation/is_ablation.yaml is "
            "the importance-sampling ablation: cid and cid-despot (no IS) over K."
        ),
        examples=(
            "cidjax sweep configs/evaluation/is_ablation.yaml --out results/sweep-is",
            "cidjax sweep configs/evaluation/is_ablation.yaml --episodes 10 --seed 1 "
            "--executor serial --out results/sweep-is-s1",
        ),
    )
    parser.add_argument("config", metavar="SWEEP.yaml", help="evaluation config with a grid")
    parser.add_argument("--episodes", type=int, metavar="N", help="episodes per point, > 0")
    parser.add_argument("--seed", type=int, help="seed of every point, >= 0")
    parser.add_argument("--out", metavar="DIR", help="output folder (default: the config's)")
    add_executor_arguments(parser)
    parser.add_argument("--quiet", action="store_true", help="no progress")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from cidjax.evaluation.sweep import sweep
    from cidjax.plugins import import_plugins

    config = load_eval_config(args.config, extra_keys={GRID_KEY: dict})
    if GRID_KEY not in config:
        raise UserError(f"{args.config}: a sweep config needs `{GRID_KEY}:` (setting: [values])")
    grid = config.pop(GRID_KEY)
    plugins = list(config.get("plugins", []))
    import_plugins(plugins)
    evaluate_flags = argparse.Namespace(
        suite=None,
        planners=None,
        episodes=args.episodes,
        seed=args.seed,
        out=args.out,
        batch_size=None,
        no_gifs=True,
    )
    with user_input():
        base = settings_from_args(evaluate_flags, config)
        executor = executor_from_args(args, config, plugins)
    out = Path(args.out or config.get("out", "results/sweep"))
    check_output_dir("--out", str(out))
    result = sweep(base, grid, out, executor=executor, show_progress=not args.quiet)
    print("| point | planner | collisions | travel time (s) |\n|---|---|---:|---:|")
    for row in result["rows"]:
        travel = row["travel_time_mean_s"]
        print(
            f"| {row['point']} | {row['planner']} | {row['collisions']}/{row['episodes']} | "
            f"{'-' if travel is None else f'{travel:.1f}'} |"
        )
    print(f"sweep in {out}/ (sweep.json, sweep.csv, sweep.png and one folder per point)")
    return 0
