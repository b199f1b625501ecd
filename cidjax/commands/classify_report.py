"""`cidjax classify-report --task style|intent`: paper Table I on the held-out test set."""

from __future__ import annotations

import argparse

from cidjax.commands import add_command, check_output_dir, check_output_file
from cidjax.errors import UserError


def register(subparsers) -> None:
    parser = add_command(
        subparsers,
        "classify-report",
        help="Table I: LSTM vs rule-based vs TSF classifiers",
        description=(
            "The paper's Table I for one task: the LSTM classifier, the rule-based baseline "
            "and the time series forest (TSF) on the held-out test split of the config's "
            "dataset (simulated and cached on first use). Prints accuracy and weighted "
            "precision/recall/F1 and, for style, the Bayes filter over 2 s against a single "
            "1 s window; writes one confusion-matrix plot per method "
            "(<--out>/confusion_<task>_<method>.png) and, with --json, all the numbers."
        ),
        examples=(
            "cidjax classify-report --task style --json style.json",
            "# without the slow TSF baseline",
            "cidjax classify-report --task intent --no-tsf --out reports/intent",
            "# your own weights, after `cidjax train configs/inference/style.yaml`",
            "cidjax classify-report --task style --weights runs/style --json runs/style/table.json",
        ),
    )
    parser.add_argument(
        "--task",
        required=True,
        choices=["style", "intent"],
        help="which classifier: style (the driver's driving style) or intent (the "
        "manoeuvre: keep the lane or change left / right)",
    )
    parser.add_argument(
        "--config",
        default=None,
        metavar="CONFIG.yaml",
        help="training config whose dataset and seed are used (default: the shipped "
        "configs/inference/<task>.yaml)",
    )
    parser.add_argument(
        "--weights",
        default=None,
        metavar="FILE.npz|DIR",
        help="the LSTM to evaluate: a classifier.npz or a `cidjax train` workdir (default: "
        "the shipped weights of --task)",
    )
    parser.add_argument(
        "--json", default=None, metavar="FILE.json", help="also write all numbers to this file"
    )
    parser.add_argument(
        "--out", default="reports", metavar="DIR", help="folder of the confusion-matrix plots"
    )
    parser.add_argument(
        "--cache-dir",
        default=None,
        metavar="DIR",
        help="folder of the cached datasets (default: $CIDJAX_CACHE_DIR/datasets, else "
        "~/.cache/cidjax/datasets)",
    )
    parser.add_argument("--no-tsf", action="store_true", help="skip the (slow) TSF baseline")
    parser.add_argument(
        "--tsf-max-train",
        type=int,
        default=5000,
        metavar="N",
        help="TSF trains on at most N training windows (a subsample; >= 10)",
    )
    parser.add_argument(
        "--tsf-trees",
        type=int,
        default=500,
        metavar="N",
        help="number of TSF trees, >= 1 (the paper: 500, of depth 10)",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from cidjax.inference import report
    from cidjax.inference.checkpoints import WEIGHTS_DIR, load_classifier
    from cidjax.inference.config import load_config
    from cidjax.inference.datasets import load_dataset
    from cidjax.io import atomic_write_json

    if args.tsf_max_train < 10:
        raise UserError(f"--tsf-max-train must be >= 10; got {args.tsf_max_train}")
    if args.tsf_trees < 1:
        raise UserError(f"--tsf-trees must be >= 1; got {args.tsf_trees}")
    check_output_file("--json", args.json, (".json",))
    check_output_dir("--out", args.out)
    config_path = args.config or Path(__file__).parents[1] / "configs" / "inference" / (
        f"{args.task}.yaml"
    )
    config = load_config(config_path)
    if config.task != args.task:
        raise UserError(f"--config {config_path} is a {config.task!r} config, not {args.task!r}")
    weights = args.weights or WEIGHTS_DIR / f"{args.task}.npz"
    classifier = load_classifier(weights)
    if classifier.task != args.task:
        raise UserError(
            f"--weights {weights} is a {classifier.task!r} classifier, not {args.task!r}"
        )
    data = load_dataset(config.dataset, args.cache_dir)
    table = report.classification_table(
        args.task,
        classifier,
        data,
        tsf=not args.no_tsf,
        tsf_max_train=args.tsf_max_train,
        tsf_trees=args.tsf_trees,
        seed=config.seed,
    )
    print(
        f"{args.task} classification on the held-out test set "
        f"(n={table['lstm']['n']} windows, split by episode)"
    )
    print(report.format_table(table))
    out = Path(args.out)
    for method, rep in table.items():
        path = out / f"confusion_{args.task}_{method}.png"
        report.plot_confusion(rep, report.class_names(args.task), f"{args.task}: {method}", path)
        print(f"wrote {path}")
    result = {"task": args.task, "dataset_key": config.dataset.key(), "table": table}
    if args.task == "style":
        gains = [report.filter_vs_single_window(classifier, data)]
        if gains[0]["forgetting"] != 1.0:
            gains.append(report.filter_vs_single_window(classifier, data, forgetting=1.0))
        for g in gains:
            print(
                f"Bayes filter over {g['history_s']:g} s ({g['windows']} windows, forgetting "
                f"{g['forgetting']:g}, n={g['n']}): accuracy {g['filter_accuracy']:.3f} vs "
                f"single {g['window_s']:g} s window {g['single_window_accuracy']:.3f}"
            )
        result["bayes_filter"] = gains
    if args.json:
        atomic_write_json(args.json, result, sort_keys=False)
        print(f"wrote {args.json}")
    return 0
