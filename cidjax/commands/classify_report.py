"""`cidjax classify-report --task style|intent`: paper Table I on the held-out test set."""

from __future__ import annotations

import argparse

from cidjax.commands import check_output_dir, check_output_file
from cidjax.errors import UserError


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "classify-report",
        help="Table I: LSTM vs rule-based vs TSF on the test set, confusion matrices",
        description=(
            "Evaluate the LSTM classifier, the rule-based baseline and the time series "
            "forest on the held-out test split of the config's dataset; print accuracy and "
            "weighted precision/recall/F1, write one confusion-matrix plot per method, and "
            "(style) the Bayes filter over 2 s against a single 1 s window."
        ),
    )
    parser.add_argument("--task", required=True, choices=["style", "intent"])
    parser.add_argument(
        "--config", default=None, help="training config (default configs/inference/<task>.yaml)"
    )
    parser.add_argument(
        "--weights", default=None, help="classifier.npz or workdir (default: shipped weights)"
    )
    parser.add_argument("--json", default=None, help="write all figures to this JSON file")
    parser.add_argument("--out", default="reports", help="directory of the confusion plots")
    parser.add_argument("--cache-dir", default=None, help="dataset cache directory")
    parser.add_argument("--no-tsf", action="store_true", help="skip the (slow) TSF baseline")
    parser.add_argument(
        "--tsf-max-train", type=int, default=5000, help="training windows for TSF (subsample)"
    )
    parser.add_argument(
        "--tsf-trees", type=int, default=500, help="TSF trees (the paper: 500, depth 10)"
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
                f"Bayes filter over 2 s (forgetting {g['forgetting']:g}, n={g['n']}): accuracy "
                f"{g['filter_accuracy']:.3f} vs single 1 s window {g['single_window_accuracy']:.3f}"
            )
        result["bayes_filter"] = gains
    if args.json:
        atomic_write_json(args.json, result, sort_keys=False)
        print(f"wrote {args.json}")
    return 0
