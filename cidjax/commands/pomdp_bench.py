"""`cidjax pomdp-bench`: run the IS-DESPOT solver on a classic POMDP (Tiger, RockSample, Tag)
or on your own (`--problem path/to/file.py:NAME` or `--problem package.module:NAME`, a
`cidjax.despot.problems.Problem`; see examples/custom_pomdp.py).

Runs N full episodes (batched B at a time) and prints the mean total discounted return
with its standard error, the time per move, trials per move and scenario-steps per second.
"""

from __future__ import annotations

import argparse
import os

from cidjax.commands import add_command
from cidjax.io import atomic_write_json

PROBLEMS = (
    "tiger",
    "rocksample-7-8",
    "rocksample-11-11",
    "rocksample-15-15",
    "tag",
    "tag-shr",
)  # = cidjax.despot.problems.PROBLEM_NAMES (kept literal: no jax import for --help)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the `pomdp-bench` parser."""
    parser = add_command(
        subparsers,
        "pomdp-bench",
        help="benchmark DESPOT on Tiger/RockSample/Tag or your POMDP",
        description=(
            "Run the IS-DESPOT solver on N full episodes (batched B at a time) of a classic "
            "POMDP (Tiger, RockSample, Tag) or of your own (--problem FILE.py:NAME or "
            "MODULE:NAME, a cidjax.despot.problems.Problem; see examples/custom_pomdp.py). "
            "Give one search budget per move: --trials or --time-per-move. Prints the mean "
            "total discounted return with its standard error, the time per move, trials per "
            "move and scenario-steps per second; --json writes them with the settings and "
            "every episode's return."
        ),
        examples=(
            "cidjax pomdp-bench --problem rocksample-7-8 --episodes 100 --scenarios 500 "
            "--time-per-move 0.1 --seed 0",
            "# your own POMDP, with a fixed (deterministic) budget of 50 trials per move",
            "cidjax pomdp-bench --problem examples/custom_pomdp.py:PROBLEM --episodes 100 "
            "--trials 50 --depth 30 --seed 0",
            "# Tag on one CPU, results to a file",
            "cidjax pomdp-bench --problem tag --episodes 20 --trials 20 --cpus 1 --json tag.json",
        ),
    )
    parser.add_argument(
        "--problem",
        required=True,
        metavar="PROBLEM",
        help=f"one of {', '.join(PROBLEMS)}, or FILE.py:NAME / MODULE:NAME (your own Problem)",
    )
    parser.add_argument(
        "--episodes", type=int, default=100, metavar="N", help="number of full episodes, >= 1"
    )
    parser.add_argument(
        "--scenarios",
        type=int,
        default=500,
        metavar="K",
        help="sampled scenarios per search, >= 1 (DESPOT: 500)",
    )
    budget = parser.add_mutually_exclusive_group(required=True)
    budget.add_argument(
        "--trials",
        type=int,
        metavar="T",
        help="search trials per move, >= 1 (a deterministic budget)",
    )
    budget.add_argument(
        "--time-per-move",
        type=float,
        metavar="SECONDS",
        help="wall-clock search time per move, in seconds, > 0",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the episodes")
    parser.add_argument(
        "--batch",
        type=int,
        default=1,
        metavar="B",
        help="episodes run together, >= 1; with B > 1 the times are per episode-move, "
        "amortised over the batch",
    )
    parser.add_argument(
        "--depth",
        type=int,
        default=90,
        metavar="D",
        help="search depth D, also the rollout length (DESPOT: 90)",
    )
    parser.add_argument(
        "--nodes",
        type=int,
        default=16384,
        metavar="N",
        help="belief-node capacity of a search tree (raise it when a warning says it ran out)",
    )
    parser.add_argument(
        "--xi", type=float, default=0.95, help="gap constant xi of DESPOT (DESPOT: 0.95)"
    )
    parser.add_argument(
        "--pruning-constant",
        type=float,
        default=0.0,
        metavar="LAMBDA",
        help="pruning constant lambda, >= 0 (DESPOT: 0; its Tag example: 0.01)",
    )
    parser.add_argument(
        "--max-steps",
        type=int,
        default=None,
        metavar="N",
        help="episode length limit in moves (default: the problem's own; 90 for the built-in ones)",
    )
    parser.add_argument(
        "--lockstep",
        action="store_true",
        help="run a batch's searches side by side (vmap in lockstep) instead of one after "
        "another (lax.map); same results, for accelerators",
    )
    parser.add_argument(
        "--rollout-levels",
        type=int,
        default=7,
        metavar="N",
        help="rollout compaction widths (SearchParams.rollout_compaction_levels; results "
        "do not change; 7 made 20-trial Tag searches 1.4x faster than 4)",
    )
    parser.add_argument(
        "--json",
        metavar="FILE.json",
        help="write the settings, results and every episode's return to this file",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--cpus",
        type=int,
        default=None,
        metavar="N",
        help="run on this many CPUs (pins the process before JAX starts; XLA:CPU then "
        "splits its operations over that many threads; default: all allowed CPUs)",
    )
    parser.set_defaults(func=run)


def pin_cpus(count: int) -> list[int]:
    """Restrict this process to the first `count` CPUs it may run on (Linux affinity).

    Must run before JAX creates its CPU backend: XLA:CPU sizes its intra-op thread pool
    (and splits loop operations into that many parallel parts) from the affinity mask
    then. On a small, shared machine one thread avoids waiting for a busy second core
    inside every small operation (docs/despot.md, Measured). Returns the CPUs used.
    """
    if count < 1:
        raise ValueError(f"--cpus must be >= 1, got {count}")
    import jax.extend

    # `jax.extend.backend.get_backend` is memoised: an entry means a backend was created
    # (every array creation and device query goes through it); the check creates none.
    if jax.extend.backend.get_backend.cache_info().currsize > 0:
        raise RuntimeError("pin_cpus: the JAX backend already exists; pin before using JAX")
    allowed = sorted(os.sched_getaffinity(0))
    cpus = allowed[:count]
    os.sched_setaffinity(0, cpus)
    return cpus


def _write_json(path: str, payload: dict) -> None:
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise FileNotFoundError(f"--json: directory {directory} does not exist")
    atomic_write_json(path, payload, sort_keys=False)


def run(args: argparse.Namespace) -> int:
    """Run the benchmark; returns the exit code."""
    for name in ("episodes", "scenarios", "batch", "depth", "nodes", "max_steps", "rollout_levels"):
        if getattr(args, name) is not None and getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.trials is not None and args.trials < 1:
        raise ValueError(f"--trials must be >= 1, got {args.trials}")
    if args.time_per_move is not None and args.time_per_move <= 0:
        raise ValueError(f"--time-per-move must be > 0 seconds, got {args.time_per_move}")
    cpus = pin_cpus(args.cpus) if args.cpus is not None else sorted(os.sched_getaffinity(0))

    import dataclasses

    from cidjax.despot.base import SearchParams
    from cidjax.despot.episodes import run_episodes
    from cidjax.despot.problems import load_problem

    problem = load_problem(args.problem)
    if args.max_steps is not None:
        problem = dataclasses.replace(problem, max_steps=args.max_steps)
    params = SearchParams(
        num_scenarios=args.scenarios,
        max_depth=args.depth,
        xi=args.xi,
        pruning_constant=args.pruning_constant,
        num_nodes=args.nodes,
        num_trials=args.trials if args.trials is not None else 1,
        max_policy_sim_len=args.depth,
        rollout_compaction_levels=args.rollout_levels,
    )
    res = run_episodes(
        problem,
        params,
        seed=args.seed,
        num_episodes=args.episodes,
        batch=args.batch,
        time_per_move=args.time_per_move,
        progress=not args.no_progress,
        lockstep=args.lockstep,
    )
    budget = f"{args.trials} trials" if args.trials else f"{args.time_per_move} s"
    timing = "per move" if args.batch == 1 else f"amortised per episode-move, batch {args.batch}"
    if args.batch > 1 and args.lockstep:
        timing += ", lockstep"
    print(
        f"{args.problem}: K={args.scenarios}, {budget} per move, {args.episodes} episodes, "
        f"seed {args.seed}, CPUs {cpus}"
    )
    print(f"  mean discounted return: {res.mean:.3f} +- {res.stderr:.3f} (standard error)")
    print(
        f"  time: {res.time_per_move * 1e3:.2f} ms ({timing}); compile {res.compile_seconds:.1f} s"
    )
    print(f"  trials per move: {res.trials_per_move:.1f}")
    print(f"  scenario-steps per second: {res.scenario_steps_per_s:.3e}")
    if res.capacity_exhausted:
        print(
            f"  warning: node capacity ({args.nodes}) ran out in {res.capacity_exhausted} of "
            f"{res.episode_moves} searches; raise --nodes"
        )
    if args.json:
        _write_json(
            args.json,
            {
                "problem": args.problem,
                "episodes": args.episodes,
                "mean_discounted_return": res.mean,
                "stderr": res.stderr,
                "time_per_move_s": res.time_per_move,
                "time_per_move_is_amortised": args.batch > 1,
                "trials_per_move": res.trials_per_move,
                "scenario_steps_per_s": res.scenario_steps_per_s,
                "scenarios": args.scenarios,
                "trials": args.trials,
                "time_budget_per_move_s": args.time_per_move,
                "batch": args.batch,
                "lockstep": args.lockstep,
                "rollout_levels": args.rollout_levels,
                "seed": args.seed,
                "depth": args.depth,
                "nodes": args.nodes,
                "xi": args.xi,
                "pruning_constant": args.pruning_constant,
                "compile_s": res.compile_seconds,
                "capacity_exhausted_moves": res.capacity_exhausted,
                "moves": res.episode_moves,
                "cpus": cpus,
                "returns": res.returns.tolist(),
            },
        )
        print(f"  wrote {args.json}")
    return 0
