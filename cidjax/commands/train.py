"""`cidjax train CONFIG [--workdir DIR]`: train (or resume) an intent or style LSTM."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from cidjax.commands import add_command, check_output_dir
from cidjax.errors import UserError


def register(subparsers) -> None:
    parser = add_command(
        subparsers,
        "train",
        help="train the intent or style LSTM from a YAML config",
        description=(
            "Train the LSTM classifier (intent or style) a YAML config describes "
            "(configs/inference/intent.yaml, configs/inference/style.yaml). Its dataset is "
            "simulated on first use and cached (--cache-dir). Shows progress and validation "
            "metrics per epoch and prints the test metrics at the end; writes Orbax "
            "checkpoints, metrics.json and classifier.npz into --workdir. Rerun the same "
            "command to resume an interrupted run."
        ),
        examples=(
            "# reproduces the shipped style LSTM, into runs/style",
            "cidjax train configs/inference/style.yaml",
            "cidjax train configs/inference/intent.yaml --workdir runs/intent-2",
            "# retrain the shipped weights (docs/inference.md)",
            "cidjax train configs/inference/style.yaml --export cidjax/inference/weights/style.npz",
        ),
    )
    parser.add_argument("config", help="training config YAML, e.g. configs/inference/style.yaml")
    parser.add_argument(
        "--workdir",
        default=None,
        metavar="DIR",
        help="run folder; must not hold a run of another config (default: runs/<config file "
        "name without .yaml>, e.g. runs/style)",
    )
    parser.add_argument(
        "--cache-dir",
        default=None,
        metavar="DIR",
        help="folder of the cached datasets (default: $CIDJAX_CACHE_DIR/datasets, else "
        "~/.cache/cidjax/datasets)",
    )
    parser.add_argument(
        "--export",
        default=None,
        metavar="FILE.npz",
        help="also copy the trained classifier.npz to this file, e.g. "
        "cidjax/inference/weights/style.npz (the shipped weights)",
    )
    parser.set_defaults(func=run)


def check_workdir(workdir: Path, fingerprint: str) -> None:
    """Refuse a --workdir that is a file or holds the run of another config."""
    check_output_dir("--workdir", workdir)
    metrics = workdir / "metrics.json"
    previous = json.loads(metrics.read_text()).get("fingerprint") if metrics.is_file() else None
    if previous not in (None, fingerprint):
        raise UserError(
            f"--workdir {workdir} holds a run of another config (fingerprint {previous} != "
            f"{fingerprint}); use a fresh --workdir"
        )


def run(args: argparse.Namespace) -> int:
    import shutil

    from cidjax.inference.config import load_config
    from cidjax.inference.train import train_and_evaluate

    config = load_config(args.config)
    workdir = Path(args.workdir or Path("runs") / Path(args.config).stem)
    check_workdir(workdir, config.fingerprint())
    if args.export is not None and Path(args.export).suffix != ".npz":
        raise UserError(f"--export must end in .npz, got {args.export!r}")
    result = train_and_evaluate(config, workdir, cache_dir=args.cache_dir)
    test = result["test"]
    print(
        f"{config.task} LSTM test: accuracy {test['accuracy']:.3f}  precision "
        f"{test['precision']:.3f}  recall {test['recall']:.3f}  F1 {test['f1']:.3f}  "
        f"(n={test['n']}); workdir {workdir}"
    )
    if args.export:
        dest = Path(args.export)
        dest.parent.mkdir(parents=True, exist_ok=True)
        tmp = dest.with_suffix(".tmp")
        shutil.copyfile(workdir / "classifier.npz", tmp)
        tmp.replace(dest)
        print(f"exported {dest}")
    return 0
