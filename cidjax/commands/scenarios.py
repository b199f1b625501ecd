"""`cidjax scenarios`: list the shipped scenarios with a one-line description each."""

from __future__ import annotations

import argparse

from cidjax.commands import add_command


def register(subparsers) -> None:
    parser = add_command(
        subparsers,
        "scenarios",
        help="list the scenarios and suites (configs/scenarios/)",
        description=(
            "List every scenario the world ships (configs/scenarios/), one line each: its "
            "name, its kind ([fixed] one of the paper's scenarios 1-5, [mixture] a random "
            "one of them per seed, [traffic] normal traffic) and what happens in it. The "
            "names are what `cidjax simulate --scenario` and `cidjax evaluate --suite` "
            "accept. Prints to stdout; writes no file."
        ),
        examples=("cidjax scenarios",),
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    del args
    from cidjax.world import scenarios

    names = scenarios.list_scenarios()
    width = max(len(n) for n in names)
    for name in names:
        scenario = scenarios.get_scenario(name)
        print(f"{name:<{width}}  [{scenario.kind}] {scenario.description}")
    return 0
