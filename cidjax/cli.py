"""The `cidjax` command line.

Every sub-command lives in its own module under `cidjax/commands/` and exposes
`register(subparsers)`, which adds its parser and sets `func` (a callable taking the
parsed arguments and returning an exit code). Modules are discovered, so adding a
command never touches this file. Heavy imports (JAX, Flax) stay inside each command's
`func` so that `cidjax --help` is instant. Every command runs with JAX's persistent
compilation cache on (`cidjax.compile_cache`; `CIDJAX_COMPILE_CACHE=off` turns it off).

A `cidjax.errors.UserError` (bad input) is printed as `cidjax <command>: error: <message>`
with exit code 2 and no traceback; any other exception is a bug and shows its traceback.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from cidjax import __version__, commands, compile_cache
from cidjax.errors import UserError

LEGACY_USER_ERRORS: dict[str, tuple[type[Exception], ...]] = {
    "pomdp-bench": (ValueError, FileNotFoundError),
}
"""Commands whose code still raises plain ValueError / FileNotFoundError for bad input
(their owner has not switched to `UserError` yet): those count as user errors there."""


START_HERE = """start here:
  # a short comparison of all planners on adversarial episodes, into results/evaluate
  cidjax evaluate
  # one episode of the paper's scenario 1, animated
  cidjax simulate --scenario scenario-1 --seed 0 --render out.gif"""
"""The epilog of `cidjax --help` (tests/test_entry_point.py parses its invocations)."""


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser with every discovered sub-command."""
    parser = argparse.ArgumentParser(
        prog="cidjax",
        description=(
            "CID planning (IS-DESPOT) for adversarial urban driving, in JAX: simulate "
            "scenarios, train and report the intent / style classifiers, evaluate and "
            "compare planners, benchmark the POMDP solver. `cidjax COMMAND --help` shows "
            "what a command writes, its flags and examples."
        ),
        epilog=START_HERE,
        formatter_class=commands.HelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"cidjax {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", title="commands")
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"cidjax.commands.{info.name}")
        module.register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `cidjax` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        compile_cache.enable()
    except OSError as error:
        print(f"cidjax: compilation cache off ({error})", file=sys.stderr)
    user_errors = (UserError, *LEGACY_USER_ERRORS.get(args.command, ()))
    try:
        return int(args.func(args) or 0)
    except user_errors as error:
        message = " ".join(str(error).split())
        print(f"cidjax {args.command}: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
