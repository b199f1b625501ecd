"""`cidjax simulate`: run one world episode with the built-in lane-keeping ego (in cidjax's
world, or in SUMO with `--world sumo`)."""

from __future__ import annotations

import argparse

from cidjax.commands import add_command, check_output_file, user_input
from cidjax.errors import UserError


def register(subparsers) -> None:
    parser = add_command(
        subparsers,
        "simulate",
        help="one episode with a lane-keeping ego; summary, JSON, GIF",
        description=(
            "Run one episode of a scenario (see `cidjax scenarios`) with the built-in ego "
            "policy (keep the lane, speed from a time-to-collision rule; no planner); the "
            "episode is fully determined by (scenario, seed). Prints a one-line summary "
            "(outcome, travel time); --json, --render and --strip write the per-step "
            "record, an animated GIF and a strip of frames like the paper's Fig. 1 to the "
            "files they name (their folder must exist)."
        ),
        examples=(
            "cidjax simulate --scenario scenario-1 --seed 0 --render out.gif --json out.json",
            "# the first 30 s (120 steps of 0.25 s) of a random adversarial episode, as a strip",
            "cidjax simulate --scenario adversarial --seed 7 --steps 120 --strip adv7.png",
            "# the same scenario in SUMO (extra sumo), drawn by cidjax's renderer",
            "cidjax simulate --world sumo --scenario scenario-1 --seed 0 --render sumo.gif",
        ),
    )
    parser.add_argument(
        "--scenario", default="scenario-1", help="scenario name, see `cidjax scenarios`"
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=0,
        help="episode seed, >= 0; the same seed gives the same episode",
    )
    parser.add_argument(
        "--steps",
        type=int,
        default=None,
        metavar="N",
        help="steps to simulate, 1..100000; a step is the world's step_s, 0.25 s in the "
        "shipped world (default: up to the time limit: 800 steps = 200 s in the shipped world)",
    )
    parser.add_argument(
        "--json", default=None, metavar="FILE.json", help="write the per-step record as JSON"
    )
    parser.add_argument(
        "--render", default=None, metavar="FILE.gif", help="write an animated GIF of the episode"
    )
    parser.add_argument(
        "--strip",
        default=None,
        metavar="FILE.png",
        help="write a strip of frames of the episode (.png, .pdf or .svg)",
    )
    parser.add_argument(
        "--config",
        default=None,
        metavar="WORLD.yaml",
        help="world config YAML (default: the shipped configs/world/default.yaml)",
    )
    parser.add_argument(
        "--world",
        default=None,
        choices=["sumo"],
        help="sumo: run the scenario in Eclipse SUMO (pip install 'cidjax[sumo]'; SUMO's "
        "drivers, cidjax's ego controller; see docs/sumo.md) instead of cidjax's world",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import sys

    import jax

    from cidjax.world import rollout, scenarios
    from cidjax.world.config import default_world_config, load_world_config
    from cidjax.world.export import episode_summary, write_record_json

    if args.seed < 0:
        raise UserError(f"--seed must be >= 0, got {args.seed}")
    config = load_world_config(args.config) if args.config else default_world_config()
    if args.steps is not None and not 1 <= args.steps <= 100_000:
        raise UserError(f"--steps must be in 1..100000, got {args.steps}")
    check_output_file("--json", args.json, (".json",))
    check_output_file("--render", args.render, (".gif",))
    check_output_file("--strip", args.strip, (".png", ".pdf", ".svg"))
    num_steps = args.steps if args.steps is not None else config.max_steps
    if args.world == "sumo":
        from cidjax.external.sumo.evaluate import simulate

        print(
            f"simulating {args.scenario} seed {args.seed} in SUMO ({num_steps} steps)...",
            file=sys.stderr,
        )
        with user_input():
            scenarios.get_scenario(args.scenario)
        _, trace = simulate(args.scenario, args.seed, num_steps=num_steps, config=config)
        record = trace.record
    else:
        with user_input():
            params = scenarios.sample_scenario(args.scenario, args.seed, config)
        print(
            f"simulating {args.scenario} seed {args.seed} ({num_steps} steps)...", file=sys.stderr
        )
        record = rollout(scenarios.episode_key(args.seed), params, config, num_steps=num_steps)
        record = jax.device_get(record)
    print(episode_summary(record, f"{args.scenario} seed {args.seed}"))
    if args.json:
        write_record_json(record, args.json, meta={"scenario": args.scenario, "seed": args.seed})
        print(f"wrote {args.json}", file=sys.stderr)
    if args.render or args.strip:
        from cidjax.world import render

        if args.render:
            frames = render.render_gif(record, args.render)
            print(f"wrote {args.render} ({frames} frames)", file=sys.stderr)
        if args.strip:
            render.render_strip(record, args.strip)
            print(f"wrote {args.strip}", file=sys.stderr)
    return 0
