"""`cidjax classify FILE`: intent and style of the vehicles of a recorded trajectory file."""

from __future__ import annotations

import argparse

from cidjax.commands import add_command, check_output_dir
from cidjax.errors import UserError


def register(subparsers) -> None:
    parser = add_command(
        subparsers,
        "classify",
        help="intent and driving style of the vehicles of an NGSIM trajectory file",
        description=(
            "Run the intent and style classifiers on every window (1 s, or the classifiers' "
            "own length) of a trajectory file "
            "in the NGSIM schema (the data.gov CSV export in any letter case, the original "
            "headerless .txt, or the combined file with several Locations), and each "
            "vehicle's style through the Bayes filter of eq. 1 over its windows in time "
            "order. Writes <--out>/windows.csv (per window: vehicle, time, frame, lane, "
            "label, beliefs), vehicles.csv (per vehicle: final filtered style, share of its "
            "lane-keeping windows called keep), beliefs.json (all of it plus a summary) and "
            "beliefs.png (each vehicle's filtered style over time), and prints the summary."
        ),
        examples=(
            "cidjax classify trajectories-0750am-0805am.txt --out us101",
            "# a file converted to metres, your own weights",
            "cidjax classify tracks.csv --units m --style-weights runs/style --out mine",
            "# the classifiers trained on the human-like world (2 s windows)",
            "cidjax classify tracks.csv --intent-weights cidjax/inference/weights/human/intent.npz "
            "--style-weights cidjax/inference/weights/human/style.npz --out human",
        ),
    )
    parser.add_argument("file", metavar="FILE", help="NGSIM trajectory file (.csv or .txt)")
    parser.add_argument("--out", default="classify", metavar="DIR", help="output folder")
    parser.add_argument(
        "--units",
        choices=["ft", "m"],
        default="ft",
        help="length unit of the file: ft (NGSIM's own) or m",
    )
    parser.add_argument(
        "--lane-width",
        type=float,
        default=None,
        metavar="M",
        help="lane width in metres (default: the median spacing of the lane centres)",
    )
    parser.add_argument(
        "--intent-weights",
        default=None,
        metavar="FILE.npz|DIR",
        help="intent classifier (default: the shipped weights)",
    )
    parser.add_argument(
        "--style-weights",
        default=None,
        metavar="FILE.npz|DIR",
        help="style classifier (default: the shipped weights)",
    )
    parser.add_argument(
        "--plot-vehicles",
        type=int,
        default=12,
        metavar="N",
        help="vehicles drawn in beliefs.png, >= 1",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import json

    from cidjax.inference.checkpoints import WEIGHTS_DIR
    from cidjax.inference.classify import classify_trajectories, write_beliefs
    from cidjax.inference.online import load_classifiers

    if args.plot_vehicles < 1:
        raise UserError(f"--plot-vehicles must be >= 1; got {args.plot_vehicles}")
    check_output_dir("--out", args.out)
    classifiers = load_classifiers(
        args.intent_weights or WEIGHTS_DIR / "intent.npz",
        args.style_weights or WEIGHTS_DIR / "style.npz",
    )
    beliefs = classify_trajectories(
        args.file, classifiers, units=args.units, lane_width=args.lane_width
    )
    paths = write_beliefs(beliefs, args.out, max_plot_vehicles=args.plot_vehicles)
    print(json.dumps(beliefs.summary(), indent=2))
    for path in paths.values():
        print(f"wrote {path}")
    return 0
