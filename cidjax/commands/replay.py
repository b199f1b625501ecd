"""`cidjax replay`: simulate one episode of an evaluation again and animate it."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cidjax.commands import add_command, check_output_file, user_input
from cidjax.errors import UserError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = add_command(
        subparsers,
        "replay",
        help="re-run one episode of an `evaluate` folder; GIF, JSON",
        description=(
            "Simulate episode EPISODE of PLANNER from the evaluation folder RUN again, alone "
            "(an episode does not depend on the batch it ran in), check that it reproduces "
            "the run's record, and animate it with the beliefs the planner was given. Prints "
            "a one-line summary of the episode. The GIF goes to RUN/gifs/ unless --gif names "
            "a file; --json writes the per-step record and beliefs. Exit code 1 if the "
            "replay differs from the run's record."
        ),
        examples=(
            "# after `cidjax evaluate --suite adversarial --episodes 100 --seed 0 "
            "--out results/adversarial`",
            "cidjax replay results/adversarial --planner cid --episode 5 --gif ep5.gif "
            "--json ep5.json",
            "# after the default `cidjax evaluate`: check an episode, no animation",
            "cidjax replay results/evaluate --planner reactive --episode 0 --no-gif",
        ),
    )
    parser.add_argument("run", help="folder written by `cidjax evaluate --out`")
    parser.add_argument(
        "--planner", required=True, help="planner of the episode, as named in the run (e.g. cid)"
    )
    parser.add_argument(
        "--episode",
        type=int,
        required=True,
        help="episode index in the run, 0 .. (the run's episodes - 1)",
    )
    parser.add_argument(
        "--gif",
        metavar="FILE.gif",
        help="where to write the animation (default: "
        "RUN/gifs/<planner>_<scenario>_ep<episode>_<outcome>.gif)",
    )
    parser.add_argument("--no-gif", action="store_true", help="skip the animation")
    parser.add_argument(
        "--json", metavar="FILE.json", help="write the per-step record and beliefs to this file"
    )
    parser.add_argument(
        "--stride", type=int, default=2, metavar="N", help="simulation steps per GIF frame, >= 1"
    )
    parser.add_argument(
        "--classifiers",
        metavar="DIR",
        help="folder of the intent.npz and style.npz the run used, as its `cidjax evaluate "
        "--classifiers` (default: the shipped ones)",
    )
    parser.add_argument(
        "--plugin",
        action="append",
        default=[],
        metavar="FILE.py|MODULE",
        help="import this first (repeatable), as the run's `cidjax evaluate --plugin` did",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.stride < 1:
        raise UserError(f"--stride must be >= 1, got {args.stride}")
    check_output_file("--gif", args.gif, (".gif",))
    check_output_file("--json", args.json, (".json",))

    from cidjax.commands.evaluate import classifiers_from_args
    from cidjax.evaluation.animate import gif_name, write_episode_gif, write_episode_json
    from cidjax.evaluation.replay import read_run, replay_episode, run_settings
    from cidjax.evaluation.store import MEASURED_KEYS
    from cidjax.plugins import import_plugins

    import_plugins(args.plugin)
    with user_input():
        episodes = run_settings(read_run(args.run), args.run, args.planner).episodes
        classifiers = classifiers_from_args(args, {})
    if not 0 <= args.episode < episodes:
        raise UserError(
            f"--episode must be in 0..{episodes - 1} (the run's episodes), got {args.episode}"
        )
    print(f"replaying {args.planner} episode {args.episode} of {args.run} ...", file=sys.stderr)
    replay = replay_episode(args.run, args.planner, args.episode, classifiers=classifiers)
    record = replay.result.as_dict()
    print(
        f"{record['planner']} episode {record['episode']} ({record['scenario']}, scenario seed "
        f"{record['scenario_seed']}): {record['outcome']}, travel time "
        f"{record['travel_time_s']:.2f} s, {record['decisions']} decisions, "
        f"{record['lane_changes']} lane changes"
    )
    if args.json:
        write_episode_json(args.json, replay.trace)
        print(f"wrote {args.json}", file=sys.stderr)
    if not args.no_gif:
        path = args.gif or Path(args.run) / "gifs" / gif_name(replay.result)
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        write_episode_gif(path, replay.trace, stride=args.stride)
        print(f"wrote {path}", file=sys.stderr)
    if replay.stored is None:
        print("the run has no record of this episode yet; nothing to compare", file=sys.stderr)
    elif replay.mismatches:
        for field in replay.mismatches:
            print(
                f"differs from the run's record in {field}: run {replay.stored.get(field)!r}, "
                f"replay {record.get(field)!r}",
                file=sys.stderr,
            )
        return 1
    else:
        print(
            f"matches the run's record (every field but {', '.join(MEASURED_KEYS)})",
            file=sys.stderr,
        )
    return 0
